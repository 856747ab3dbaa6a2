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


def flag_setting(flag_name: str, xla_flags: str | None = None) -> str | None:
    """The value ``XLA_FLAGS`` (or the given string) gives ``flag_name`` (its last mention wins;
    "" for a bare flag), or None where it is not named."""
    flags = os.environ.get("XLA_FLAGS", "") if xla_flags is None else xla_flags
    value = None
    for item in flags.split():
        name, _, setting = item.lstrip("-").partition("=")
        if name == flag_name:
            value = setting
    return value


def enabled(xla_flags: str | None = None) -> bool:
    """Whether ``XLA_FLAGS`` (or the given string) turns the deterministic ops on (its last mention wins)."""
    value = flag_setting(FLAG_NAME, xla_flags)
    return value is not None and value.lower() in ("", "true", "1")


def backend_started() -> bool:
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
    if backend_started():
        raise RuntimeError(f"JAX's backend has already started, so {FLAG} would have no effect; "
                           "set it before the first JAX computation (e.g. XLA_FLAGS in the environment)")
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {FLAG}".strip()


def _scatter_set(zeros, index, values):
    return zeros.at[index].set(values)


def check_scatter(scatter=_scatter_set) -> None:
    """Raises RuntimeError unless a plain and a vmapped ``.at[].set`` give numpy's answer: the
    deterministic ops rewrite scatters, and that rewrite once dropped updates
    (github.com/jax-ml/jax/issues/27796); the replay buffer and the pool are batched scatters."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    values = np.arange(1.0, 13.0).reshape(3, 4)
    index = np.array([[0, 2, 4, 5], [1, 2, 3, 4], [5, 4, 3, 0]])
    expected = np.zeros((3, 6))
    for row in range(3):
        expected[row, index[row]] = values[row]
    plain = jax.jit(scatter)(jnp.zeros(6), jnp.asarray(index[0]), jnp.asarray(values[0]))
    batched = jax.jit(jax.vmap(scatter))(jnp.zeros((3, 6)), jnp.asarray(index), jnp.asarray(values))
    if not (np.array_equal(np.asarray(plain), expected[0]) and np.array_equal(np.asarray(batched), expected)):
        raise RuntimeError(f"scatter gives wrong results on {jax.devices()[0].device_kind} with XLA_FLAGS="
                           f"{os.environ.get('XLA_FLAGS', '')!r}: this JAX's deterministic ops are unusable here")
