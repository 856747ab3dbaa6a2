"""Replays the authors' published GRL jumps and compares where they land with where Gazebo landed them.

The authors' per-target test results (``paper_results.load_grl``) hold, for each of the 726
test targets, the action their policy took and the CoM at touchdown in Gazebo. That is ground
truth from outside this project: running the same actions here and measuring the landing gap
checks our robot, controller and episode logic against the reference, which the MJX-vs-MuJoCo C
parity test cannot do.
"""

from __future__ import annotations

import functools

import numpy as np

from jumpjax.evaluation import paper_results
from jumpjax.task import metrics
from jumpjax.jump.config import SimConfig, SimParams

GAZEBO_REST_COM = np.array([-0.01825, 0.00275, 0.26161])
"""Gazebo's CoM at release: the median c_end of the 38 rows of the 100k file whose ballistic
check fails (the episode ends at release), spread 0.07 mm. It is 8.8 mm above the hard-coded c0."""

ABORT_RADIUS = 1e-3  # a Gazebo row whose CoM ended this close to GAZEBO_REST_COM never moved [m]


def load(episodes: int, layer: int = 256) -> dict:
    """The authors' test results of one checkpoint (targets, actions, Gazebo c_end, reward)."""
    return paper_results.load_grl(paper_results.grl_path(layer, episodes))


def gazebo_aborted(c_end) -> np.ndarray:
    """Rows in which Gazebo's robot never left its resting state (the ballistic abort)."""
    return np.linalg.norm(np.asarray(c_end) - GAZEBO_REST_COM, axis=-1) <= ABORT_RADIUS


def run(reference: dict, engine: str = "mjx", cfg: SimConfig = SimConfig(), params: SimParams | None = None,
        subset=None, workers: int = 1, batch: int | None = None) -> dict:
    """Our landing (c_end) and abort flags for the reference's actions, in MJX or MuJoCo C.

    ``batch``: MJX jumps per compiled batch (default: all in one), so that one program serves
    any subset."""
    targets, actions = reference["target"], reference["action"]
    if subset is not None:
        targets, actions = targets[subset], actions[subset]
    params = params if params is not None else SimParams.default(np.float64)
    if engine == "mjx":
        from jumpjax.jump.simulator import jitted_rollout, rollout_in_batches

        rollout = functools.partial(jitted_rollout(cfg), params)
        records = rollout_in_batches(rollout, targets, actions, batch or len(targets)).records
    elif engine == "mujoco":
        from jumpjax.jump import mujoco_c

        records = mujoco_c.rollout(params, targets, actions, cfg, workers=workers)
    else:
        raise ValueError(f"engine must be 'mjx' or 'mujoco', got {engine!r}")
    return dict(c_end=np.asarray(records.c_end, dtype=np.float64), aborted=np.asarray(records.aborted),
                reward=np.asarray(records.reward, dtype=np.float64), records=records)


def compare(reference: dict, ours: dict, subset=None) -> dict:
    """Landing gap to Gazebo, abort-set match, and both paper summaries side by side."""
    target, gz_end, c0 = reference["target"], reference["c_end"], reference["c0"]
    if subset is not None:
        target, gz_end, c0 = target[subset], gz_end[subset], c0[subset]
    gap = np.linalg.norm(ours["c_end"] - gz_end, axis=-1)
    gz_abort, our_abort = gazebo_aborted(gz_end), ours["aborted"].astype(bool)
    moved = ~gz_abort & ~our_abort
    # the gap along the jump direction (ours - Gazebo): > 0 means we land further out
    heading = np.arctan2(target[:, 1], target[:, 0])
    along = np.sum((ours["c_end"] - gz_end)[:, :2] * np.stack([np.cos(heading), np.sin(heading)], 1), axis=1)
    rpe_gz = metrics.rpe(gz_end, target, c0)
    rpe_ours = metrics.rpe(ours["c_end"], target, c0)
    accurate_gz, accurate_ours = rpe_gz <= metrics.FEASIBLE_RPE, rpe_ours <= metrics.FEASIBLE_RPE
    return dict(
        n=int(len(target)),
        gap_median_cm=100 * float(np.median(gap[moved])),
        gap_p75_cm=100 * float(np.percentile(gap[moved], 75)),
        gap_p90_cm=100 * float(np.percentile(gap[moved], 90)),
        along_median_cm=100 * float(np.median(along[moved])),
        aborts_gazebo=int(gz_abort.sum()), aborts_ours=int(our_abort.sum()),
        aborts_matched=int((gz_abort & our_abort).sum()),
        aborts_identical=bool(np.array_equal(gz_abort, our_abort)),
        rpe_correlation=float(np.corrcoef(rpe_gz, rpe_ours)[0, 1]),
        accurate_gazebo=int(accurate_gz.sum()), accurate_ours=int(accurate_ours.sum()),
        accurate_both=int((accurate_gz & accurate_ours).sum()),
        gazebo=metrics.summarize(rpe_gz, target), ours=metrics.summarize(rpe_ours, target),
    )
