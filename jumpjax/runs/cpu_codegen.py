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
"""

from __future__ import annotations

import os

from jumpjax.runs import determinism

FLAG_NAME = "xla_cpu_use_fusion_emitters"
FLAG = f"--{FLAG_NAME}=false"


def named(xla_flags: str) -> bool:
    """Whether ``xla_flags`` sets the fusion-emitter flag at all (to any value)."""
    return determinism.flag_setting(FLAG_NAME, xla_flags) is not None


def apply() -> bool:
    """Adds ``FLAG`` to ``XLA_FLAGS`` unless the user set the flag or JAX's backend has started.

    Returns whether the flag was added.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if named(flags) or determinism.backend_started():
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {FLAG}".strip()
    return True
