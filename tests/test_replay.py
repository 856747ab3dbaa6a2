"""Replay ring buffer: exact wrap-around contents, size saturation, sampling
restricted to filled slots, and use under jit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jumpjax.agents import replay

EXAMPLE = {"obs": jnp.zeros(2, jnp.float32), "reward": jnp.zeros((), jnp.float32), "flag": jnp.zeros((), jnp.int32)}


def transitions(ids):
    """Transitions tagged by id: obs = [id, -id], reward = 10 * id, flag = id."""
    ids = np.asarray(ids)
    return {
        "obs": jnp.asarray(np.stack([ids, -ids], axis=-1), jnp.float32),
        "reward": jnp.asarray(10.0 * ids, jnp.float32),
        "flag": jnp.asarray(ids, jnp.int32),
    }


def stored_ids(buffer):
    return np.asarray(buffer.data["flag"]).tolist()


def assert_rows_consistent(data):
    """Each row's fields come from the same transition."""
    ids = np.asarray(data["flag"], np.float32)
    np.testing.assert_array_equal(data["obs"], np.stack([ids, -ids], axis=-1))
    np.testing.assert_array_equal(data["reward"], 10.0 * ids)


def test_init_buffer_shapes_and_dtypes():
    buffer = replay.init_buffer(5, EXAMPLE)
    assert buffer.capacity == 5
    assert buffer.data["obs"].shape == (5, 2) and buffer.data["reward"].shape == (5,)
    assert buffer.data["flag"].dtype == jnp.int32 and buffer.data["obs"].dtype == jnp.float32
    assert int(buffer.size) == 0 and int(buffer.insert_pos) == 0
    assert buffer.size.dtype == jnp.int32 and buffer.insert_pos.dtype == jnp.int32


@pytest.mark.parametrize("capacity", [0, -3, 2.0])
def test_init_buffer_rejects_bad_capacity(capacity):
    with pytest.raises(ValueError, match="capacity"):
        replay.init_buffer(capacity, EXAMPLE)


def test_insert_wraps_around_in_batches_of_three():
    buffer = replay.init_buffer(5, EXAMPLE)
    buffer = replay.insert(buffer, transitions([1, 2, 3]))
    assert stored_ids(buffer) == [1, 2, 3, 0, 0]
    assert (int(buffer.insert_pos), int(buffer.size)) == (3, 3)

    buffer = replay.insert(buffer, transitions([4, 5, 6]))  # only 2 slots left: 6 overwrites slot 0
    assert stored_ids(buffer) == [6, 2, 3, 4, 5]
    assert (int(buffer.insert_pos), int(buffer.size)) == (1, 5)

    buffer = replay.insert(buffer, transitions([7]))
    assert stored_ids(buffer) == [6, 7, 3, 4, 5]
    assert (int(buffer.insert_pos), int(buffer.size)) == (2, 5)
    assert_rows_consistent(buffer.data)


def test_insert_more_than_capacity_keeps_the_last_ones():
    one_shot = replay.insert(replay.init_buffer(5, EXAMPLE), transitions(range(1, 8)))
    one_by_one = replay.init_buffer(5, EXAMPLE)
    for i in range(1, 8):
        one_by_one = replay.insert(one_by_one, transitions([i]))
    assert stored_ids(one_shot) == stored_ids(one_by_one) == [6, 7, 3, 4, 5]
    assert (int(one_shot.insert_pos), int(one_shot.size)) == (int(one_by_one.insert_pos), 5) == (2, 5)
    assert_rows_consistent(one_shot.data)

    # Also from a non-zero write position: 12 transitions into capacity 5, starting at slot 2.
    start = replay.insert(replay.init_buffer(5, EXAMPLE), transitions([1, 2]))
    wrapped = replay.insert(start, transitions(range(3, 15)))
    assert stored_ids(wrapped) == [11, 12, 13, 14, 10]
    assert (int(wrapped.insert_pos), int(wrapped.size)) == (4, 5)


def test_size_saturates_at_capacity():
    buffer = replay.init_buffer(4, EXAMPLE)
    sizes = []
    for start in range(1, 12, 3):
        buffer = replay.insert(buffer, transitions(range(start, start + 3)))
        sizes.append(int(buffer.size))
    assert sizes == [3, 4, 4, 4]


def test_sample_draws_uniformly_from_filled_slots_only():
    buffer = replay.insert(replay.init_buffer(100, EXAMPLE), transitions(range(1, 11)))
    batch = replay.sample(buffer, jax.random.key(0), 5000)
    assert batch["obs"].shape == (5000, 2) and batch["reward"].shape == (5000,)
    counts = np.bincount(np.asarray(batch["flag"]), minlength=11)
    assert counts[0] == 0  # never an empty slot
    np.testing.assert_allclose(counts[1:] / 5000, 0.1, atol=0.02)  # uniform over the 10 filled slots
    assert_rows_consistent(batch)

    other = replay.sample(buffer, jax.random.key(1), 5000)
    assert not np.array_equal(other["flag"], batch["flag"])


def test_insert_and_sample_under_jit_match_eager():
    insert = jax.jit(replay.insert)
    sample = jax.jit(replay.sample, static_argnums=2)
    eager = jitted = replay.init_buffer(5, EXAMPLE)
    for ids in ([1, 2, 3], [4, 5, 6], [7, 8, 9]):  # same shapes: one compilation, different positions
        eager = replay.insert(eager, transitions(ids))
        jitted = insert(jitted, transitions(ids))
        assert stored_ids(jitted) == stored_ids(eager)
        assert int(jitted.insert_pos) == int(eager.insert_pos) and int(jitted.size) == int(eager.size)
    key = jax.random.key(3)
    for field, value in sample(jitted, key, 8).items():
        np.testing.assert_array_equal(value, replay.sample(eager, key, 8)[field])
