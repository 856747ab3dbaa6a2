"""Orbax checkpoints of an agent's full training state, one manager per agent directory.

orbax is imported at the first use (``_ocp``), not with this module: a run's first checkpoint is
written by its writer thread while training goes on, so the import (about 0.3 s on this CPU, about
1 s on a GPU host) leaves a run's start-up."""

from __future__ import annotations

import logging
import os

import jax
import numpy as np


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, or does not fit the run's configuration."""


def _ocp():
    import orbax.checkpoint

    return orbax.checkpoint


def _manager(directory: str):
    ocp = _ocp()
    options = ocp.CheckpointManagerOptions(max_to_keep=None, create=True, enable_async_checkpointing=False)
    return ocp.CheckpointManager(os.path.abspath(directory), options=options)


def save(directory: str, step: int, state, keep: set[int]) -> None:
    """Saves ``state`` at ``step``; earlier checkpoints not in ``keep`` are deleted."""
    ocp = _ocp()
    with _manager(directory) as manager:
        manager.save(step, args=ocp.args.StandardSave(state), force=True)
        manager.wait_until_finished()
        for old in manager.all_steps():
            if old < step and old not in keep:
                manager.delete(old)


def steps(directory: str) -> list[int]:
    if not os.path.isdir(directory):
        return []
    with _manager(directory) as manager:
        return sorted(manager.all_steps())


def restore(directory: str, step: int, like):
    """Restores the checkpoint at ``step`` into the structure, shapes and dtypes of ``like``."""
    if step not in steps(directory):
        raise CheckpointError(f"no checkpoint at step {step} in {directory} (found {steps(directory)})")
    ocp = _ocp()
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
    try:
        with _manager(directory) as manager:
            restored = manager.restore(step, args=ocp.args.StandardRestore(abstract))
    except Exception as err:  # orbax raises many types for unreadable or mismatched files
        raise CheckpointError(f"checkpoint {directory}/{step} is corrupt or incompatible with this run's "
                              f"configuration: {type(err).__name__}: {err}") from err
    mismatch = [(a.shape, a.dtype, b.shape, b.dtype) for a, b in
                zip(jax.tree.leaves(abstract), jax.tree.leaves(restored)) if (a.shape, a.dtype) != (b.shape, b.dtype)]
    if mismatch or jax.tree.structure(abstract) != jax.tree.structure(restored):
        raise CheckpointError(f"checkpoint {directory}/{step} does not match this run's configuration "
                              f"(first mismatches: {mismatch[:3]})")
    return restored


def restore_part(directory: str, step: int, paths):
    """Restores only the subtrees at ``paths`` (tuples of keys) of the checkpoint at ``step``, as
    numpy arrays in their saved dtypes: no template of the whole state is needed, so the reader
    builds no simulator and needs no 64-bit JAX."""
    if step not in steps(directory):
        raise CheckpointError(f"no checkpoint at step {step} in {directory} (found {steps(directory)})")
    item_dir = os.path.join(os.path.abspath(directory), str(step), "default")
    ocp = _ocp()
    checkpointer = ocp.PyTreeCheckpointer()
    absl = logging.getLogger("absl")
    level = absl.level
    absl.setLevel(logging.ERROR)  # orbax warns that the step's (manager-level) metadata is elsewhere
    try:
        meta = checkpointer.metadata(item_dir)
        tree = getattr(meta, "item_metadata", meta)
        tree = getattr(tree, "tree", tree)
        item = {}
        for path in paths:
            source, dest = tree, item
            for key in path[:-1]:
                source, dest = source[key], dest.setdefault(key, {})
            dest[path[-1]] = jax.tree.map(lambda m: np.zeros(m.shape, m.dtype), source[path[-1]])
        restore_args = jax.tree.map(lambda _: ocp.RestoreArgs(restore_type=np.ndarray), item)
        return checkpointer.restore(item_dir, args=ocp.args.PyTreeRestore(
            item=item, restore_args=restore_args, partial_restore=True))
    except CheckpointError:
        raise
    except Exception as err:  # orbax raises many types for unreadable files
        raise CheckpointError(f"checkpoint {directory}/{step} is corrupt or unreadable: "
                              f"{type(err).__name__}: {err}") from err
    finally:
        absl.setLevel(level)
