"""The continuous jump pool: the same jumps as a fixed batch, none lost or duplicated."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import diverse_targets, feasible_actions
from jumpjax import SimParams
from jumpjax.agents import replay
from jumpjax.jump import pool


@pytest.fixture(scope="module")
def jumps():
    """Two front, one back and one vertical jump: four, the batch of test_simulator.py's rollouts,
    so that the expected records come from a program the persistent cache already holds."""
    targets = diverse_targets(3, seed=4)[[0, 1, 3, 6]]
    return targets, feasible_actions(np.random.default_rng(4), targets)


@pytest.mark.parametrize("slots, steps", [(3, 1)])  # K = 1 and immediate refill
def test_pool_yields_exactly_the_rollout_jumps(sim, rollout, jumps, slots, steps):
    targets, actions = jumps
    params = SimParams.default()
    records, iterations, useful, computed, harvested = jax.jit(
        lambda t, a: pool.collect(sim, params, t, a, slots, steps))(targets, actions)
    expected = rollout(targets, actions).records
    for name, value in expected.flat().items():
        np.testing.assert_allclose(np.asarray(records.flat()[name]), np.asarray(value), rtol=1e-8, atol=1e-8,
                                   err_msg=name)
    # every useful step is a step of a jump that had not ended: their count is the jumps' steps
    assert int(useful) == int(np.sum(np.asarray(expected.steps) + 1))
    assert int(computed) == int(iterations) * slots * steps and int(useful) <= int(computed)
    assert int(harvested) == len(targets)


def test_harvest_takes_the_first_ended_slots_up_to_the_cap(sim):
    slots = pool.empty(sim, SimParams.default(), 6)
    done = jnp.array([True, False, True, True, False, True])
    slots = slots._replace(index=jnp.array([4, 5, pool.EMPTY, 7, 8, 9]),
                           jumps=slots.jumps._replace(ep=slots.jumps.ep._replace(done=done)))
    np.testing.assert_array_equal(pool.harvest_mask(slots, 2), [True, False, False, True, False, False])
    np.testing.assert_array_equal(pool.harvest_mask(slots, 10), [True, False, False, True, False, True])
    free, rank = pool.free_ranks(slots)
    assert free.tolist() == [False, False, True, False, False, False] and int(rank[2]) == 0


@pytest.mark.parametrize("capacity, start", [(10, 0), (10, 8), (3, 1)])
def test_masked_insert_equals_inserting_the_masked_ones_in_order(capacity, start):
    example = dict(x=jnp.zeros(2), r=jnp.zeros(()))
    buffer = replay.init_buffer(capacity, example)
    buffer = replay.insert(buffer, dict(x=jnp.ones((start, 2)), r=-jnp.ones(start)))
    batch = dict(x=jnp.arange(14.0).reshape(7, 2), r=jnp.arange(7.0))
    mask = jnp.array([True, False, True, True, False, True, True])
    masked = replay.insert_masked(buffer, batch, mask)
    idx = np.nonzero(np.asarray(mask))[0]
    expected = replay.insert(buffer, jax.tree.map(lambda v: v[idx], batch))
    for a, b in zip(jax.tree.leaves(masked), jax.tree.leaves(expected)):
        np.testing.assert_array_equal(a, b)
    none = replay.insert_masked(buffer, batch, jnp.zeros(7, bool))
    for a, b in zip(jax.tree.leaves(none), jax.tree.leaves(buffer)):
        np.testing.assert_array_equal(a, b)
