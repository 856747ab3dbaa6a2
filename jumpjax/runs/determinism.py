"""XLA's deterministic GPU ops (``--xla_gpu_deterministic_ops=true``), for run-to-run reproducible
training on a GPU.

Why: on a GPU, XLA's scatters (the replay buffer's masked insert, the pool's refill) and some
reductions accumulate in an order that changes from run to run, so the same seed can train two
different policies (results/h100_pool_fast_seed0). The flag makes XLA pick deterministic
implementations, at some cost in speed. The CPU backend is deterministic without it.

XLA reads ``XLA_FLAGS`` once, when JAX starts its backend, so ``enable`` must run before the first
computation (``train.py --deterministic`` calls it before anything touches a device).
"""

from __future__ import annotations

import os
import sys

FLAG_NAME = "xla_gpu_deterministic_ops"
FLAG = f"--{FLAG_NAME}=true"


def enabled(xla_flags: str | None = None) -> bool:
    """Whether ``XLA_FLAGS`` (or the given string) turns the deterministic ops on (its last mention wins)."""
    flags = os.environ.get("XLA_FLAGS", "") if xla_flags is None else xla_flags
    value = None
    for item in flags.split():
        name, _, setting = item.lstrip("-").partition("=")
        if name == FLAG_NAME:
            value = setting.lower() in ("", "true", "1")
    return bool(value)


def _backend_started() -> bool:
    if "jax" not in sys.modules:
        return False
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # a JAX without this helper: assume not started
        return False


def enable() -> None:
    """Adds the flag to ``XLA_FLAGS``; raises RuntimeError if JAX's backend already started without it."""
    if enabled():
        return
    if _backend_started():
        raise RuntimeError(f"JAX's backend has already started, so {FLAG} would have no effect; "
                           "set it before the first JAX computation (e.g. XLA_FLAGS in the environment)")
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {FLAG}".strip()
