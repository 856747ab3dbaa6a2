"""MJX against MuJoCo C: the same MJCF, controller and episode logic, the same actions.

MuJoCo C runs the MJCF's accurate solver (Newton, 100 iterations); MJX runs the accurate
settings of ``SimConfig`` (4 Newton and 4 line-search iterations, float64). Over 24 front, back
and vertical jumps with random (non-aborting) actions:

* where the reference's numeric IK ends on the closed-form branch at every tick (``ik_clipped``
  false in both engines), the engines agree to round-off (a thrust in which the foot hops and
  slides may amplify solver differences into millimetres: at most one such jump is allowed);
* where it does not, its 200 DLS steps wander over far branches and are chaotic in round-off
  (XLA and numpy order the same float64 operations differently), so those jumps are not
  reproducible jump by jump; they are counted, not compared (seen: 15 of 24 here).
"""

import numpy as np

from conftest import diverse_targets, feasible_actions
from jumpjax import SimParams
from jumpjax.jump import mujoco_c

N_PER_KIND = 8  # front, back, vertical: 24 jumps


def test_mjx_matches_mujoco_c(rollout):
    targets = diverse_targets(N_PER_KIND, seed=0)
    actions = feasible_actions(np.random.default_rng(0), targets)
    mjx_rec = rollout(targets, actions).records
    c_rec = mujoco_c.rollout(SimParams(), targets, actions)
    np.testing.assert_array_equal(np.asarray(mjx_rec.ik_clipped), c_rec.ik_clipped)
    regular = ~c_rec.ik_clipped
    assert regular.sum() >= 8  # seen: 9 of 24
    for flag in ("touchdown", "singular", "aborted", "timeout", "nonfinite"):
        np.testing.assert_array_equal(np.asarray(getattr(mjx_rec, flag))[regular], getattr(c_rec, flag)[regular],
                                      err_msg=flag)
    error = np.linalg.norm(np.asarray(mjx_rec.c_end) - c_rec.c_end, axis=1)[regular]
    assert np.sum(error > 5e-3) <= 1, f"touchdown CoM errors [mm]: {np.round(error * 1e3, 2)}"
    assert np.median(error) < 1e-5 and np.max(error) < 2e-2
    liftoff = np.linalg.norm(np.asarray(mjx_rec.c_lo_actual) - c_rec.c_lo_actual, axis=1)[regular]
    assert np.sum(liftoff < 1e-3) >= regular.sum() - 1
