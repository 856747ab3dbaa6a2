"""The continuous jump pool: B slots, each a jump in flight; no batch waits for its slowest jump.

An iteration advances every slot by K physics steps (``advance``), then the jumps that ended are
harvested (``harvest_mask``: the first ``cap`` ended slots, so a chunk can stop at an exact
episode count) and their slots restarted with new jumps (``refill``). Slots are marked by the
episode index of the jump they hold, or ``EMPTY``. The functions are pure and work on the
batched ``JumpState`` of ``Simulator``; the trainer decides which targets and actions refill.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jumpjax.jump import perturbation
from jumpjax.jump.simulator import JumpState, Simulator, params_axis, params_per_jump

EMPTY = -1  # slot index of a slot that holds no jump


class Slots(NamedTuple):
    jumps: JumpState  # batched over the B slots
    index: jax.Array  # (B,) int32 episode index of each slot's jump, or EMPTY


def empty(sim: Simulator, params, slots: int, dtype=None, perturbed: bool = False) -> Slots:
    """B empty slots (their physics is the settled start, stepping harmlessly). ``perturbed``: the
    slots will hold perturbed robots (domain randomisation), so they carry a nominal perturbation."""
    dtype = dtype or sim.physics0.qpos.dtype
    nominal = perturbation.Perturbation.nominal(dtype) if perturbed else None
    jumps = jax.vmap(sim.reset, in_axes=(None, 0, 0, None))(
        params, jnp.zeros((slots, 3), dtype), jnp.zeros((slots, 5), dtype), nominal)
    jumps = jumps._replace(ep=jumps.ep._replace(done=jnp.ones(slots, bool)))
    return Slots(jumps, jnp.full(slots, EMPTY, jnp.int32))


def advance(sim: Simulator, params, slots: Slots, steps: int):
    """K physics steps of every slot; returns (slots, useful steps: those of jumps not yet ended).

    ``slots`` may carry a leading agents axis, (A, B) slots with one ``params`` per agent (leading
    axis A), useful steps then per agent. The A x B jumps are stepped as one flat batch: a step
    traced under one ``vmap`` costs less tracing than under two, or than a scan vmapped over
    agents (BENCHMARKS.md "Start-up": the tiny chunk's trace 10-11 s before, 6-9 s after).
    """
    lead = slots.index.shape
    n = slots.index.size
    flat = jax.tree.map(lambda x: x.reshape((n,) + x.shape[len(lead):]), slots.jumps)
    if len(lead) == 2:  # each agent's parameters for its B jumps
        params = params_per_jump(params, *lead)
    step = jax.vmap(sim.step, in_axes=(params_axis(params), 0))

    def one(jumps, _):
        return step(params, jumps), ~jumps.done

    jumps, running = jax.lax.scan(one, flat, None, length=steps)
    jumps = jax.tree.map(lambda x: x.reshape(lead + x.shape[1:]), jumps)
    useful = jnp.sum(running.reshape((steps,) + lead), axis=(0, len(lead)), dtype=jnp.int32)
    return slots._replace(jumps=jumps), useful


def harvest_mask(slots: Slots, cap):
    """Slots holding an ended jump, the first ``cap`` of them in slot order (the rest wait)."""
    ended = (slots.index != EMPTY) & slots.jumps.done
    return ended & (jnp.cumsum(ended, dtype=jnp.int32) <= cap)


def free_ranks(slots: Slots):
    """(free mask, rank of each free slot among the free ones): the order in which slots refill."""
    free = slots.index == EMPTY
    return free, jnp.cumsum(free, dtype=jnp.int32) - 1


def select(mask, new, old):
    """``new`` where ``mask`` holds, else ``old``, leaf by leaf over two pytrees whose leaves have
    ``mask``'s shape as their leading axes (slots of a pool, agents of a program)."""
    return jax.tree.map(lambda n, o: jnp.where(mask.reshape(mask.shape + (1,) * (n.ndim - mask.ndim)), n, o), new, old)


def refill(sim: Simulator, params, slots: Slots, start, index, targets, actions, perturbations=None) -> Slots:
    """Restarts the slots where ``start`` holds, with episode ``index`` and its target and action
    (and, for domain randomisation, a batch of ``perturbations``; default nominal)."""
    fresh = jax.vmap(sim.reset, in_axes=(None, 0, 0, None if perturbations is None else 0))(
        params, targets, actions, perturbations)
    return Slots(select(start, fresh, slots.jumps), jnp.where(start, index, slots.index))


def collect(sim: Simulator, params, targets, actions, slots: int, steps: int, stop=None):
    """Runs a fixed list of jumps through a pool of ``slots`` slots, K = ``steps`` per iteration.

    Returns (records in episode order, loop iterations, useful steps, computed steps, harvested).
    With any B and K the records equal ``rollout``'s for the same targets and actions; it is how
    the tests and the throughput benchmark drive the pool without a learner. ``stop`` ends the
    loop once that many jumps were harvested (the benchmark stops before the final drain).
    """
    n = targets.shape[0]
    stop = n if stop is None else stop
    pool = empty(sim, params, slots, targets.dtype)
    example = jax.vmap(sim.record, in_axes=(None, 0))(params, pool.jumps)
    records = jax.tree.map(lambda x: jnp.zeros((n,) + x.shape[1:], x.dtype), example)

    def cond(carry):
        return carry[2] < stop

    def body(carry):
        pool, records, harvested, started, iterations, useful = carry
        free, rank = free_ranks(pool)
        index = started + rank
        start = free & (index < n)
        safe = jnp.minimum(index, n - 1)
        pool = refill(sim, params, pool, start, index, targets[safe], actions[safe])
        started = started + jnp.sum(start, dtype=jnp.int32)
        pool, used = advance(sim, params, pool, steps)
        take = harvest_mask(pool, n)
        done = jax.vmap(sim.record, in_axes=(None, 0))(params, pool.jumps)
        where = jnp.where(take, pool.index, n)  # out of range: dropped
        records = jax.tree.map(lambda r, d: r.at[where].set(d, mode="drop"), records, done)
        pool = pool._replace(index=jnp.where(take, EMPTY, pool.index))
        return pool, records, harvested + jnp.sum(take, dtype=jnp.int32), started, iterations + 1, useful + used

    zero = jnp.int32(0)
    _, records, harvested, _, iterations, useful = jax.lax.while_loop(
        cond, body, (pool, records, zero, zero, zero, zero))
    return records, iterations, useful, iterations * steps * slots, harvested
