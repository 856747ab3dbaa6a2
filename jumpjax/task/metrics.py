"""Evaluation metrics of the paper: relative position error (RPE), its summary
over a target set (front/back means, feasible count), and statistics of the
learned actions (reference-implementation.md, sections 6 and 9).

rpe and summarize accept numpy or jax arrays: numpy in gives float64 results
and plain Python numbers; jax in (or traced under jit) gives jax arrays, so
they can run inside a compiled training loop.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jumpjax.jump.planner import ACTION_RANGES
from jumpjax.task.targets import C0_REFERENCE, back_mask, front_mask

R_UPPER = ACTION_RANGES[2][1]
"""Upper bound of the leg extension r at lift-off [m] (0.32 in the reference)."""

FEASIBLE_RPE = 0.10
"""A target counts as reached when its RPE is at most 10 %."""


def _namespace(*arrays):
    """jax.numpy if any argument is a jax array or tracer, else numpy."""
    return jnp if any(isinstance(a, jax.Array) for a in arrays) else np


def rpe(c_end, c_tg, c0=C0_REFERENCE):
    """Relative position error ||c_end - c_tg|| / ||c_tg - c0|| over the last axis.

    c_end is the CoM at touchdown (or timeout), c_tg the target, c0 the initial
    CoM; the error is relative to the jump length, so 0.1 means 10 %.
    """
    xp = _namespace(c_end, c_tg, c0)
    c_end, c_tg, c0 = xp.asarray(c_end), xp.asarray(c_tg), xp.asarray(c0)
    return xp.linalg.norm(c_end - c_tg, axis=-1) / xp.linalg.norm(c_tg - c0, axis=-1)


def summarize(rpe, targets):
    """Paper summary of per-target RPEs (N,) for targets (N, 3).

    Returns front_mean_rpe, back_mean_rpe, mean_rpe, median_rpe (all in %),
    n_feasible (RPE <= 10 %), n_front, n_back and n_nonfinite. Non-finite
    RPEs (FDDP's in-place target has a zero denominator) are left out of the
    means and the median and are never feasible.
    """
    xp = _namespace(rpe, targets)
    rpe, targets = xp.asarray(rpe), xp.asarray(targets)
    if rpe.shape != targets.shape[:-1] or targets.shape[-1] != 3:
        raise ValueError(f"rpe shape {rpe.shape} does not match targets shape {targets.shape}")
    finite = xp.isfinite(rpe)
    front, back = front_mask(targets), back_mask(targets)

    def mean_percent(mask):
        counted = mask & finite
        n = counted.sum()
        total = xp.where(counted, rpe, 0.0).sum()
        return xp.where(n > 0, 100.0 * total / xp.maximum(n, 1), xp.nan)

    summary = {
        "front_mean_rpe": mean_percent(front),
        "back_mean_rpe": mean_percent(back),
        "mean_rpe": mean_percent(xp.ones_like(finite)),
        "median_rpe": 100.0 * xp.nanmedian(xp.where(finite, rpe, xp.nan)),
        "n_feasible": (rpe <= FEASIBLE_RPE).sum(),
        "n_front": front.sum(),
        "n_back": back.sum(),
        "n_nonfinite": (~finite).sum(),
    }
    if xp is np:
        return {name: value.item() for name, value in summary.items()}
    return summary


def action_stats(physical_actions, r_upper=R_UPPER, r_tol=1e-3):
    """Section 9 statistics of learned actions over a target set.

    physical_actions: (N, 5) denormalised actions in code order
    (T_th [s], theta [rad], r [m], theta_v [rad], r_v [m/s]).
    r_at_upper_fraction counts r within r_tol of its upper bound r_upper; the
    46 % of section 9 corresponds to r_tol = 3.5e-4 (normalised action >= 0.99).
    """
    actions = np.asarray(physical_actions, dtype=np.float64)
    if actions.ndim != 2 or actions.shape[1] != 5:
        raise ValueError(f"expected actions of shape (N, 5), got {actions.shape}")
    t_th, theta, r, theta_v, r_v = actions.T
    return {
        "t_th_median": float(np.median(t_th)),
        "t_th_min": float(t_th.min()),
        "t_th_max": float(t_th.max()),
        "theta_median_deg": float(np.degrees(np.median(theta))),
        "r_at_upper_fraction": float(np.mean(np.abs(r - r_upper) <= r_tol)),
        "theta_v_median_deg": float(np.degrees(np.median(theta_v))),
        "r_v_median": float(np.median(r_v)),
        "r_v_min": float(r_v.min()),
        "r_v_max": float(r_v.max()),
    }
