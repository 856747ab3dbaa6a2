"""Shape checks of what enters the engines and the evaluation: a clear error at the API boundary
instead of a shape error deep inside XLA."""

from __future__ import annotations


def check_targets(targets, allow_single: bool = False):
    """Returns ``targets`` if it is (N, 3) (or (3,) with ``allow_single``); else a ValueError."""
    shape = tuple(targets.shape)
    if not (len(shape) == 2 and shape[1] == 3 or allow_single and shape == (3,)):
        raise ValueError(f"targets must have shape {'(3,) or ' if allow_single else ''}(N, 3), got {shape}")
    return targets
