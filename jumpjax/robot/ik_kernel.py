"""The reference's numeric IK for a batch of solves, scheduled for the device at hand.

Why: batched, the XLA loop of the numeric IK runs about one small kernel per damped-least-squares
step, 200 of them in every 1 ms physics step, and on an H100 that was half of a training pool step
(BENCHMARKS.md "Where a single-seed `best` run's time goes"). On a GPU, ``solve_batch`` is one
Pallas (Triton) kernel that keeps each solve's three angles in registers through all its steps.
On a CPU, where a vectorised loop costs the batch's width at every step, ``solve_compact`` runs
the few solves that need many steps apart from the rest. Both run ``kinematics.dls_step``, the
XLA loop's own arithmetic, so the angles are the same bit for bit; only the scheduling differs.

``solve`` is one solve (the XLA loop) whose ``vmap`` is the batch schedule of
``kinematics.ik_kernel_backend`` (``jax.custom_batching.custom_vmap``), so that the episode code
stays written for one jump.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jumpjax.robot import kinematics

BLOCK = 128  # solves per kernel program (a power of two, as Triton asks)
NUM_WARPS = 4  # 32 threads a warp: one solve per thread


class _Offsets(NamedTuple):
    """The leg geometry the foot position needs, as Python floats: hashable, and literals in a kernel."""

    hfe_offset: tuple
    kfe_offset: tuple
    foot_offset: tuple


def _offsets(geo) -> _Offsets:
    return _Offsets(*(tuple(float(x) for x in getattr(geo, f)) for f in _Offsets._fields))


def solve(geo, p, q_init, done, iterations: int, damping: float, tolerance: float):
    """(q, done) of the numeric IK of ``p`` from ``q_init`` (skipped if ``done``), as
    ``kinematics.dls_solve``; under ``vmap`` the batch runs as ``kinematics.ik_kernel_backend``
    says (one kernel, or compacted)."""
    return _solver(_offsets(geo), int(iterations), float(damping), float(tolerance))(p, q_init, done)


@functools.lru_cache(maxsize=None)
def _solver(geo: _Offsets, iterations: int, damping: float, tolerance: float):
    @jax.custom_batching.custom_vmap
    def one(p, q_init, done):
        return kinematics.dls_solve(jnp, geo, p, q_init, iterations, damping, tolerance, done=done)

    @one.def_vmap
    def batch(axis_size, in_batched, p, q_init, done):
        p, q_init, done = (x if b else jnp.broadcast_to(x, (axis_size,) + x.shape)
                           for x, b in zip((p, q_init, done), in_batched))
        run = solve_compact if kinematics.ik_kernel_backend() == "compact" else solve_batch
        return run(geo, p, q_init, iterations, damping, tolerance, done=done), (True, True)

    return one


def solve_batch(geo, p, q_init, iterations: int, damping: float, tolerance: float, interpret: bool | None = None,
                done=None):
    """(q, done) of N solves (``p`` and ``q_init`` of shape (N, 3); ``done`` (N,) skips solves) in
    one Pallas kernel. ``interpret`` (default: whether the backend asks for it) runs the kernel's
    program through the Pallas interpreter instead of Triton."""
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as pltriton

    geo = geo if isinstance(geo, _Offsets) else _offsets(geo)
    if interpret is None:
        interpret = kinematics.ik_kernel_backend() == "interpret"
    n, dtype = p.shape[0], p.dtype
    padded = -(-n // BLOCK) * BLOCK
    # one column per coordinate (Triton's blocks are powers of two); the padding's solves are dropped
    columns = [jnp.pad(x[:, i].astype(dtype), (0, padded - n), constant_values=1.0) for x in (p, q_init) for i in range(3)]
    skip = jnp.zeros(n, bool) if done is None else jnp.asarray(done, bool)
    columns.append(jnp.pad(jnp.where(skip, 1, 0).astype(jnp.int32), (0, padded - n)))  # Triton loads no bools

    def kernel(p0, p1, p2, a0, a1, a2, skip_in, q0_out, q1_out, q2_out, done_out):
        target = (p0[...], p1[...], p2[...])

        def body(_, carry):
            q, done = kinematics.dls_step(jnp, geo, target, carry[:3], carry[3], damping, tolerance)
            return (*q, done)

        start = (a0[...], a1[...], a2[...], skip_in[...] != 0)
        q0, q1, q2, done = jax.lax.fori_loop(0, iterations, body, start)
        q0_out[...], q1_out[...], q2_out[...] = q0, q1, q2
        done_out[...] = jnp.where(done, 1, 0).astype(jnp.int32)

    spec = pl.BlockSpec((BLOCK,), lambda i: (i,))
    out_shape = [jax.ShapeDtypeStruct((padded,), dtype)] * 3 + [jax.ShapeDtypeStruct((padded,), jnp.int32)]
    q0, q1, q2, done = pl.pallas_call(kernel, out_shape=out_shape, grid=(padded // BLOCK,), in_specs=[spec] * 7,
                                      out_specs=[spec] * 4, interpret=interpret, name="numeric_ik",
                                      compiler_params=pltriton.CompilerParams(num_warps=NUM_WARPS))(*columns)
    return jnp.stack([q0, q1, q2], axis=-1)[:n], done[:n] != 0


COMPACT_FIRST = 12  # steps every solve of a batch takes together (a solve from q0 that converges takes 3-8)
COMPACT_WIDTH = 16  # solves that then continue together, as many rounds as there are left


def solve_compact(geo, p, q_init, iterations: int, damping: float, tolerance: float, done=None,
                  first: int = COMPACT_FIRST, width: int = COMPACT_WIDTH):
    """(q, done) of N solves as ``kinematics.dls_solve`` gives them, for a CPU: every solve takes
    its first ``first`` steps together (a loop that leaves once all are done); the solves still
    running then continue ``width`` at a time, in rounds, each to its end. A vectorised loop costs
    the batch's width at every step, and on the CPU that is arithmetic: a batch in which a few
    solves run all 200 steps (unreachable points) would otherwise pay 200 steps for every solve.
    Each solve takes the same steps in the same order as in one loop, so the angles are the same."""
    geo = geo if isinstance(geo, _Offsets) else _offsets(geo)
    n = p.shape[0]
    done = jnp.zeros(n, bool) if done is None else jnp.asarray(done, bool)
    loop = lambda steps: jax.vmap(lambda a, q, d: kinematics.dls_solve(jnp, geo, a, q, steps, damping, tolerance,
                                                                       stop_early=True, done=d))
    head = min(first, iterations)
    q, done = loop(head)(p, q_init, done)
    if head == iterations:
        return q, done
    tail = loop(iterations - head)

    def one_round(carry):
        q, done, left = carry
        index = jnp.nonzero(left, size=width, fill_value=n)[0]  # n: a padding entry, dropped below
        safe = jnp.minimum(index, n - 1)
        q_round, done_round = tail(p[safe], q[safe], done[safe] | (index == n))
        return (q.at[index].set(q_round, mode="drop"), done.at[index].set(done_round, mode="drop"),
                left.at[index].set(False, mode="drop"))

    q, done, _ = jax.lax.while_loop(lambda carry: jnp.any(carry[2]), one_round, (q, done, ~done))
    return q, done
