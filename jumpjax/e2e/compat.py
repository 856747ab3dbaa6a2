"""The one compatibility patch brax 0.14.2 needs on newer JAX.

brax 0.14.2's PPO calls ``jax.device_put_replicated``, which JAX 0.10 removed (brax's main
branch replaced the call in 303d89d, unreleased). ``ensure_device_put_replicated`` installs an
equivalent only where the attribute is missing; on a JAX that still has it, nothing changes.
"""

from __future__ import annotations

import jax
import numpy as np


def device_put_replicated(x, devices):
    """Stacks ``x`` on a new leading axis of ``len(devices)`` and puts copy i on ``devices[i]``
    (what ``jax.device_put_replicated`` did, for a pmap over those devices)."""
    devices = list(devices)
    if not devices:
        raise ValueError("device_put_replicated needs at least one device")

    sharding = jax.sharding.NamedSharding(jax.sharding.Mesh(np.array(devices), ("replica",)),
                                          jax.sharding.PartitionSpec("replica"))

    def put(leaf):
        leaf = jax.numpy.asarray(leaf)
        shards = [jax.device_put(leaf[None], d) for d in devices]
        return jax.make_array_from_single_device_arrays((len(devices),) + leaf.shape, sharding, shards)

    return jax.tree.map(put, x)


def ensure_device_put_replicated() -> bool:
    """Installs ``device_put_replicated`` as ``jax.device_put_replicated`` if JAX lacks it;
    returns whether it did."""
    if hasattr(jax, "device_put_replicated"):
        return False
    jax.device_put_replicated = device_put_replicated
    return True
