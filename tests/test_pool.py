"""The continuous jump pool: the same jumps as a fixed batch, none lost or duplicated."""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import diverse_targets, feasible_actions
from jumpjax import SimParams
from jumpjax.agents import replay
from jumpjax.jump import pool

pytestmark = pytest.mark.cpu_seconds(70)  # scheduling only (conftest.py)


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


class _Counter(NamedTuple):
    """A stand-in for a jump: ``value`` grows by the jump's kp each step until ``done``."""
    value: jax.Array
    left: jax.Array  # steps until the jump ends

    @property
    def done(self):
        return self.left <= 0


class _CountingSim:
    def step(self, params, jump):
        return _Counter(jnp.where(jump.done, jump.value, jump.value + params.kp), jump.left - 1)


@pytest.mark.parametrize("agents", [1, 3])
def test_advance_gives_each_agents_slots_that_agents_parameters(agents):
    """Slots (A, B) step as one flat batch of A x B jumps: each jump gets its own agent's SimParams,
    and the useful steps are counted per agent (those taken before a jump ended)."""
    left = np.array([[0, 2, 5, 9], [3, 3, 1, 0], [7, 0, 4, 2]])[:agents]
    slots = pool.Slots(_Counter(jnp.zeros(left.shape), jnp.asarray(left)), jnp.zeros(left.shape, jnp.int32))
    kp = np.array([10.0, 8.0, 0.5])[:agents]
    params = jax.tree.map(lambda x: jnp.full(agents, x), SimParams.default()).replace(kp=jnp.asarray(kp))  # stacked per agent
    out, useful = pool.advance(_CountingSim(), params, slots, 4)
    taken = np.minimum(left, 4)  # steps a jump takes before it ends, within the K = 4
    np.testing.assert_allclose(np.asarray(out.jumps.value), taken * kp[:, None])
    np.testing.assert_array_equal(np.asarray(useful), taken.sum(axis=1))
    np.testing.assert_array_equal(np.asarray(out.jumps.left), left - 4)
