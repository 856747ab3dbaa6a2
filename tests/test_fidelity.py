"""MJX against MuJoCo C: the same MJCF, controller and episode logic, the same actions.

MuJoCo C runs the MJCF's accurate solver (Newton, 100 iterations); MJX runs the fast settings
of ``SimConfig`` (4 Newton and 4 line-search iterations, float64). Over 24 front, back and
vertical jumps with random (non-aborting) actions, the engines agree to round-off on most; a
thrust in which the foot hops and slides amplifies 1e-11 solver differences into millimetres
(seen: one jump of 24 at 7 mm), so the bar is: at least 22 within 5 mm, none beyond 2 cm.
"""

import numpy as np

from conftest import diverse_targets, feasible_actions
from jumpjax import SimParams, mujoco_c

N_PER_KIND = 8  # front, back, vertical: 24 jumps


def test_mjx_matches_mujoco_c(rollout):
    targets = diverse_targets(N_PER_KIND, seed=0)
    actions = feasible_actions(np.random.default_rng(0), targets)
    mjx_rec = rollout(targets, actions).records
    c_rec = mujoco_c.rollout(SimParams(), targets, actions)
    for flag in ("touchdown", "singular", "aborted", "timeout", "nonfinite"):
        np.testing.assert_array_equal(np.asarray(getattr(mjx_rec, flag)), getattr(c_rec, flag), err_msg=flag)
    assert np.sum(c_rec.touchdown) >= 20
    error = np.linalg.norm(np.asarray(mjx_rec.c_end) - c_rec.c_end, axis=1)
    assert np.sum(error < 5e-3) >= 22, f"touchdown CoM errors [mm]: {np.round(error * 1e3, 2)}"
    assert np.max(error) < 2e-2 and np.median(error) < 1e-5
    liftoff = np.linalg.norm(np.asarray(mjx_rec.c_lo_actual) - c_rec.c_lo_actual, axis=1)
    assert np.sum(liftoff < 1e-3) >= 22
