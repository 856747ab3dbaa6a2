"""The same jumps in MuJoCo C (``mujoco.mj_step``), one at a time: the fidelity reference.

It runs the very episode logic of the MJX engine (``episode`` with ``xp=numpy``) on the MJCF's
accurate solver settings, so any difference from MJX is the physics, not the controller.
"""

from __future__ import annotations

import copy

import mujoco
import jax
import numpy as np

from jumpjax.jump import episode, perturbation as perturbation_mod
from jumpjax.jump.config import SimConfig, SimParams
from jumpjax.jump.model import load
from jumpjax.jump.inputs import check_targets


def numpy_params(params: SimParams) -> SimParams:
    """SimParams as float64 numpy scalars/arrays, for the numpy episode logic."""
    return params.cast(np.float64, np)


def perturbed_model(monopod, pert: perturbation_mod.Perturbation) -> mujoco.MjModel:
    """A copy of the MuJoCo C model with ``pert``'s fields (the same arithmetic as the MJX engine;
    no ``mj_setConst``, as there)."""
    model = copy.copy(monopod.model)  # MjModel copies are deep
    nominal = {f: getattr(monopod.model, f).copy() for f in perturbation_mod.MODEL_FIELDS}
    for name, value in perturbation_mod.model_fields(np, nominal, perturbation_mod.body_links(model), pert).items():
        getattr(model, name)[...] = value
    return model


def steps(monopod, params: SimParams, target, action, every: int = 1, perturbation=None):
    """Steps one jump in MuJoCo C; yields the live MjData before every ``every``-th step and at the end.

    ``perturbation`` (a ``Perturbation``, default nominal) changes the simulated robot as in MJX.
    The generator's return value (``StopIteration.value``) is the episode's ``JumpRecord``.
    """
    robot = monopod.robot
    pert = None if perturbation is None else perturbation.cast(np.float64, np)
    model = monopod.model if pert is None else perturbed_model(monopod, pert)
    actuator = None if pert is None else perturbation_mod.actuator(params, pert)
    data = monopod.new_data()
    queue = np.tile(data.ctrl, (perturbation_mod.MAX_DELAY, 1))  # the settled hold torque, as in MJX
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
                                            data.qpos.copy(), data.qvel.copy(), force, actuator=actuator)
        if ep.done:
            break
        if apex_now:
            data.mocap_pos[0] = platform
        if pert is None:
            data.ctrl[:] = tau
        else:
            data.ctrl[:], queue = perturbation_mod.delayed_torque(np, queue, tau, int(pert.delay))
        mujoco.mj_step(model, data)
    yield data
    return episode.finish(np, robot, params, plan, target, ep)


def jump(monopod, params: SimParams, target, action, perturbation=None) -> episode.JumpRecord:
    """One jump in MuJoCo C; returns a record with numpy fields."""
    stepper = steps(monopod, params, target, action, every=monopod.robot.cfg.max_steps + 1, perturbation=perturbation)
    try:
        while True:
            next(stepper)
    except StopIteration as stop:
        return stop.value


def _jumps(args):
    params, targets, actions, cfg, perts = args
    monopod = load(cfg)
    return [jump(monopod, params, g, a, p) for g, a, p in zip(targets, actions, perts)]


def map_in_processes(fn, parts: list, jax_on_cpu: bool = False) -> list:
    """``[fn(part) for part in parts]``, one spawned process per part, in order. ``jax_on_cpu``:
    the workers run JAX on the CPU (``JAX_PLATFORMS=cpu``, inherited), so that a policy queried
    there never claims the GPU."""
    import multiprocessing
    import os

    before = os.environ.get("JAX_PLATFORMS")
    if jax_on_cpu:
        os.environ["JAX_PLATFORMS"] = "cpu"
    try:
        with multiprocessing.get_context("spawn").Pool(len(parts)) as processes:
            return processes.map(fn, parts)
    finally:
        if before is None:
            os.environ.pop("JAX_PLATFORMS", None)
        else:
            os.environ["JAX_PLATFORMS"] = before


def rollout(params: SimParams, targets, actions, cfg: SimConfig = SimConfig(), workers: int = 1,
            perturbation=None) -> episode.JumpRecord:
    """Jumps one after another (or split over ``workers`` processes); returns the records
    stacked like the MJX engine's, in the order of the targets. ``perturbation``: None (nominal),
    one for every jump, or a batch with one per jump (leading axis), as in ``Simulator.rollout``."""
    targets, actions = np.asarray(targets, dtype=np.float64), np.asarray(actions, dtype=np.float64)
    if actions.shape != (check_targets(targets).shape[0], 5):
        raise ValueError(f"expected actions (N, 5) for targets (N, 3), got {actions.shape} for {targets.shape}")
    params = numpy_params(params)
    n = len(targets)
    if perturbation is None:
        perts = [None] * n
    elif np.ndim(perturbation.kp) == 0:
        perts = [perturbation] * n
    else:
        if np.shape(perturbation.kp)[0] != n:
            raise ValueError(f"a batch of {np.shape(perturbation.kp)[0]} perturbations for {n} jumps")
        perts = [jax.tree.map(lambda x, i=i: np.asarray(x)[i], perturbation) for i in range(n)]
    if workers > 1 and n > 1:
        chunks = np.array_split(np.arange(n), workers)
        parts = [(params, targets[c], actions[c], cfg, [perts[i] for i in c]) for c in chunks]
        records = [r for part in map_in_processes(_jumps, parts) for r in part]
    else:
        records = _jumps((params, targets, actions, cfg, perts))
    return jax.tree.map(lambda *fields: np.stack(fields), *records)  # cost terms stay named
