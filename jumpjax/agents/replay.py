"""Ring-buffer replay memory that lives in device memory as a pytree.

Pure functions only, so insertion and sampling can sit inside jitted (and
vmapped-over-seeds) training loops without host round trips. The capacity is
static: it is the leading dimension of every array in ``data``.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

DEFAULT_CAPACITY = 1_000_000  # reference capacity (1e6 transitions)


@struct.dataclass
class ReplayBuffer:
    """data: pytree (normally a dict) of arrays shaped (capacity, ...).
    insert_pos: next slot to write (int32). size: number of filled slots (int32).
    Slots [0, size) are always the filled ones, since writing starts at 0."""

    data: Any
    insert_pos: jax.Array
    size: jax.Array

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.data)[0].shape[0]


def init_buffer(capacity: int, example_transition: Any) -> ReplayBuffer:
    """Empty buffer whose fields have the shapes/dtypes of one transition
    (e.g. ``{"obs": zeros(6), "action": zeros(5), "reward": 0.0, ...}``)."""
    if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
        raise ValueError(f"capacity must be a positive int, got {capacity!r}")

    def storage(x):
        x = jnp.asarray(x)
        return jnp.zeros((capacity, *x.shape), x.dtype)

    return ReplayBuffer(
        data=jax.tree.map(storage, example_transition),
        insert_pos=jnp.zeros((), jnp.int32),
        size=jnp.zeros((), jnp.int32),
    )


def insert(buffer: ReplayBuffer, transitions: Any) -> ReplayBuffer:
    """Write a batch of N transitions (leading axis N, same structure as
    ``data``), wrapping around and overwriting the oldest entries.

    The result equals inserting the transitions one by one: if N > capacity,
    only the last ``capacity`` transitions are kept, and ``insert_pos`` still
    advances by N (mod capacity).
    """
    capacity = buffer.capacity
    n = jax.tree.leaves(transitions)[0].shape[0]
    dropped = max(n - capacity, 0)
    slots = (buffer.insert_pos + dropped + jnp.arange(n - dropped, dtype=jnp.int32)) % capacity
    data = jax.tree.map(
        lambda store, x: store.at[slots].set(x[dropped:], unique_indices=True),
        buffer.data,
        transitions,
    )
    return ReplayBuffer(
        data=data,
        insert_pos=((buffer.insert_pos + n) % capacity).astype(jnp.int32),
        size=jnp.minimum(buffer.size + n, capacity).astype(jnp.int32),
    )


def insert_masked(buffer: ReplayBuffer, transitions: Any, mask) -> ReplayBuffer:
    """Writes the transitions where ``mask`` holds, in order, as if inserted one by one; the
    others are dropped. The shapes are fixed whatever the count, so it jits and vmaps."""
    capacity = buffer.capacity
    mask = jnp.asarray(mask, bool)
    rank = jnp.cumsum(mask, dtype=jnp.int32) - 1
    count = jnp.sum(mask, dtype=jnp.int32)
    # of more than `capacity` masked transitions only the last `capacity` survive
    keep = mask & (rank >= count - capacity)
    slots = jnp.where(keep, (buffer.insert_pos + rank) % capacity, capacity)  # capacity: out of range
    data = jax.tree.map(lambda store, x: store.at[slots].set(x, mode="drop"), buffer.data, transitions)
    return ReplayBuffer(
        data=data,
        insert_pos=((buffer.insert_pos + count) % capacity).astype(jnp.int32),
        size=jnp.minimum(buffer.size + count, capacity).astype(jnp.int32),
    )


def sample(buffer: ReplayBuffer, key: jax.Array, batch_size: int) -> Any:
    """``batch_size`` transitions drawn uniformly with replacement from the
    filled slots. The buffer must be non-empty (an empty one yields slot 0,
    i.e. zeros)."""
    idx = jax.random.randint(key, (batch_size,), 0, buffer.size)
    return jax.tree.map(lambda x: x[idx], buffer.data)


def sample_of(buffers: ReplayBuffer, agent, key: jax.Array, batch_size: int) -> Any:
    """``sample`` of buffer ``agent`` of a stack of buffers (every leaf with a leading agents axis):
    the same draws and transitions, gathered from the stack in place, since slicing one buffer out
    would copy it whole."""
    idx = jax.random.randint(key, (batch_size,), 0, buffers.size[agent])
    return jax.tree.map(lambda x: x[agent, idx], buffers.data)
