"""XLA:CPU code generation: jumpjax turns off XLA's newer (MLIR) fusion emitters on the CPU.

Why: on the CPU the MJX jump compiles faster and runs faster with XLA's older emitters
(``--xla_cpu_use_fusion_emitters=false``). On a 2-core AMD EPYC (jax 0.9.2), the 4-jump accurate
rollout compiles in 10.3 s instead of 15.6 s. The quick preset's two programs compile in 0.65-0.83x
of the time, and its pool runs 1.2-1.7x as many jumps per second. Over 6,000 episodes, where the
TD3 updates weigh more, training takes 0.94x of the time (BENCHMARKS.md "XLA:CPU's fusion emitters";
``bench/cpu_codegen.py``). The flag touches only the CPU backend: a GPU's programs are unchanged.

XLA reads ``XLA_FLAGS`` once, when JAX starts its backend, so ``apply`` runs when jumpjax is
imported. It keeps whatever the user set: ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=true``
restores XLA's default. In a process whose backend has already started, it changes nothing.
Nor with a jaxlib of 0.10 or later: their XLA dropped the older emitters, and an unknown flag in
``XLA_FLAGS`` aborts the process (seen with jaxlib 0.11.2 on the GPU image).
"""

from __future__ import annotations

import importlib.metadata
import os
import re

from jumpjax.runs import determinism

FLAG_NAME = "xla_cpu_use_fusion_emitters"
FLAG = f"--{FLAG_NAME}=false"
# the first jaxlib whose XLA no longer knows the flag (jaxlib 0.9.2 has it; 0.11.2 aborts on it)
DROPPED_IN = (0, 10)


def known_to(jaxlib_version: str | None) -> bool:
    """Whether the XLA of this jaxlib version (a version string; None: not installed) knows the flag."""
    match = re.match(r"(\d+)\.(\d+)", jaxlib_version or "")
    return bool(match) and (int(match[1]), int(match[2])) < DROPPED_IN


def _jaxlib_version() -> str | None:
    try:
        return importlib.metadata.version("jaxlib")
    except importlib.metadata.PackageNotFoundError:
        return None


def named(xla_flags: str) -> bool:
    """Whether ``xla_flags`` sets the fusion-emitter flag at all (to any value)."""
    return determinism.flag_setting(FLAG_NAME, xla_flags) is not None


def apply() -> bool:
    """Adds ``FLAG`` to ``XLA_FLAGS`` unless the user set the flag, JAX's backend has started or
    the installed jaxlib's XLA no longer knows the flag.

    Returns whether the flag was added.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if named(flags) or determinism.backend_started() or not known_to(_jaxlib_version()):
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {FLAG}".strip()
    return True
