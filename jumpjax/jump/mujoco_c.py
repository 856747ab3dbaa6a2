"""The same jumps in MuJoCo C (``mujoco.mj_step``), one at a time: the fidelity reference.

It runs the very episode logic of the MJX engine (``episode`` with ``xp=numpy``) on the MJCF's
accurate solver settings, so any difference from MJX is the physics, not the controller.
"""

from __future__ import annotations

import mujoco
import jax
import numpy as np

from jumpjax.jump import episode
from jumpjax.jump.config import SimConfig, SimParams
from jumpjax.jump.model import load
from jumpjax.jump.inputs import check_targets


def numpy_params(params: SimParams) -> SimParams:
    """SimParams as float64 numpy scalars/arrays, for the numpy episode logic."""
    return params.cast(np.float64, np)


def steps(monopod, params: SimParams, target, action, every: int = 1):
    """Steps one jump in MuJoCo C; yields the live MjData before every ``every``-th step and at the end.

    The generator's return value (``StopIteration.value``) is the episode's ``JumpRecord``.
    """
    robot, model = monopod.robot, monopod.model
    data = monopod.new_data()
    target = np.asarray(target, dtype=np.float64)
    plan, target, ep = episode.start(np, robot, np.asarray(action, dtype=np.float64), target,
                                     data.qpos.copy(), data.qvel.copy())
    platform = episode.platform_position(np, robot, target)
    for k in range(robot.cfg.max_steps):
        if ep.done:
            break
        if k % every == 0:
            yield data
        force = data.qfrc_constraint[:3].copy()  # net contact force, as in the MJX engine
        ep, tau, apex_now = episode.control(np, robot, params, plan, target, ep,
                                            data.qpos.copy(), data.qvel.copy(), force)
        if ep.done:
            break
        if apex_now:
            data.mocap_pos[0] = platform
        data.ctrl[:] = tau
        mujoco.mj_step(model, data)
    yield data
    return episode.finish(np, robot, params, plan, target, ep)


def jump(monopod, params: SimParams, target, action) -> episode.JumpRecord:
    """One jump in MuJoCo C; returns a record with numpy fields."""
    stepper = steps(monopod, params, target, action, every=monopod.robot.cfg.max_steps + 1)
    try:
        while True:
            next(stepper)
    except StopIteration as stop:
        return stop.value


def _jumps(args):
    params, targets, actions, cfg = args
    monopod = load(cfg)
    return [jump(monopod, params, g, a) for g, a in zip(targets, actions)]


def rollout(params: SimParams, targets, actions, cfg: SimConfig = SimConfig(), workers: int = 1) -> episode.JumpRecord:
    """Jumps one after another (or split over ``workers`` processes); returns the records
    stacked like the MJX engine's, in the order of the targets."""
    targets, actions = np.asarray(targets, dtype=np.float64), np.asarray(actions, dtype=np.float64)
    if actions.shape != (check_targets(targets).shape[0], 5):
        raise ValueError(f"expected actions (N, 5) for targets (N, 3), got {actions.shape} for {targets.shape}")
    params = numpy_params(params)
    if workers > 1 and len(targets) > 1:
        import multiprocessing

        parts = [(params, t, a, cfg) for t, a in zip(np.array_split(targets, workers), np.array_split(actions, workers))]
        with multiprocessing.get_context("spawn").Pool(workers) as processes:
            records = [r for part in processes.map(_jumps, parts) for r in part]
    else:
        records = _jumps((params, targets, actions, cfg))
    return jax.tree.map(lambda *fields: np.stack(fields), *records)  # cost terms stay named
