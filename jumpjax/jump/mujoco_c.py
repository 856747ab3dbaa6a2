"""The same jumps in MuJoCo C (``mujoco.mj_step``), one at a time: the fidelity reference.

It runs the very episode logic of the MJX engine (``episode``) on the MJCF's accurate solver
settings, so any difference from MJX is the physics, not the controller. The 1 kHz control step
runs either compiled by XLA for one jump on the CPU in float64 (``controller="xla"``, the
default: about 0.12 ms a step on a 2-core EPYC) or in numpy (``"numpy"``: the same code, 2 to 5 ms a step, since
the numeric IK's 3x3 algebra is op-by-op there). The two agree to round-off (tested).
"""

from __future__ import annotations

import contextlib
import copy

import mujoco
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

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


CONTROLLERS = ("xla", "numpy")


def _cpu_float64():
    """The compiled controller's context: float64, on the CPU (never the accelerator)."""
    stack = contextlib.ExitStack()
    stack.enter_context(jax.enable_x64(True))
    stack.enter_context(jax.default_device(jax.devices("cpu")[0]))
    return stack


_COMPILED: dict = {}


def _compiled_control(robot, nq: int, nv: int, constants, ep, unravel_constants, unravel_ep):
    """``episode.control`` for one jump, jitted once per robot and input structure (kept), on
    inputs packed into flat float64 vectors (``ravel_pytree``: bools and ints are exact), so that a
    step's call carries three arrays, not seventy leaves: the jump's constants (params, actuator,
    plan, target), the episode state (which stays on the device between steps) and the sensed
    state (qpos, qvel, contact force). Torque and the done / apex flags come out as one array.
    The numeric IK leaves its loop once converged (``Robot.ik_stop_early``: the same result).
    ``unravel_*`` undo the packing of ``constants`` and ``ep``, whose structure keys the cache."""
    geometry = [*robot.geometry, robot.q0_leg, robot.joint_range, robot.platform_half_height]
    structure = jax.tree.map(lambda x: (np.shape(x), np.result_type(x).str), (constants, ep))
    key = (robot.cfg, nq, nv, b"".join(np.asarray(c, np.float64).tobytes() for c in geometry),
           str(jax.tree.structure(structure)), str(jax.tree.leaves(structure)))
    if key not in _COMPILED:
        stepping = robot._replace(ik_stop_early=True)

        def control(flat_constants, flat_ep, sensed):
            params, actuator, plan, target = unravel_constants(flat_constants)
            qpos, qvel, force = sensed[:nq], sensed[nq:nq + nv], sensed[nq + nv:]
            new, tau, apex_now = episode.control(jnp, stepping, params, plan, target, unravel_ep(flat_ep), qpos, qvel,
                                                 force, actuator=actuator)
            return ravel_pytree(new)[0], jnp.concatenate([tau, jnp.stack([new.done, apex_now]).astype(tau.dtype)])

        _COMPILED[key] = jax.jit(control)
    return _COMPILED[key]


def _check_controller(kind: str):
    if kind not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {kind!r}")


def _controller(monopod, params, plan, target, ep, actuator, kind):
    """A ``step(qpos, qvel, force) -> (torque, done, apex_now)`` closure over the episode state, and
    a ``state()`` that returns the episode state as numpy arrays."""
    _check_controller(kind)
    if kind == "numpy":
        box = [ep]

        def step(qpos, qvel, force):
            box[0], tau, apex_now = episode.control(np, monopod.robot, params, plan, target, box[0], qpos, qvel, force,
                                                    actuator=actuator)
            return tau, bool(box[0].done), bool(apex_now)

        return step, lambda: box[0]
    constants = (params, actuator, plan, target)
    with _cpu_float64():
        flat_constants, unravel_constants = ravel_pytree(constants)
        flat_ep, unravel_ep = ravel_pytree(ep)
        compiled = _compiled_control(monopod.robot, monopod.model.nq, monopod.model.nv, constants, ep,
                                     unravel_constants, unravel_ep)
        flat_constants, box = jax.device_put((flat_constants, [flat_ep]))

    def step(qpos, qvel, force):
        with _cpu_float64():
            box[0], out = compiled(flat_constants, box[0], np.concatenate([qpos, qvel, force]))
            out = np.asarray(out)
        return out[:-2], bool(out[-2]), bool(out[-1])

    def state():
        with _cpu_float64():
            return jax.device_get(unravel_ep(box[0]))

    return step, state


def steps(monopod, params: SimParams, target, action, every: int = 1, perturbation=None, controller: str = "xla"):
    """Steps one jump in MuJoCo C; yields the live MjData before every ``every``-th step and at the end.

    ``perturbation`` (a ``Perturbation``, default nominal) changes the simulated robot as in MJX.
    ``controller``: ``"xla"`` (compiled, the default) or ``"numpy"`` (see the module's docstring).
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
    done = bool(ep.done)
    control, final_state = _controller(monopod, params, plan, target, ep, actuator, controller)
    for k in range(robot.cfg.max_steps):
        if done:
            break
        if k % every == 0:
            yield data
        force = data.qfrc_constraint[:3].copy()  # net contact force, as in the MJX engine
        tau, done, apex_now = control(data.qpos.copy(), data.qvel.copy(), force)
        if done:
            break
        if apex_now:
            data.mocap_pos[0] = platform
        if pert is None:
            data.ctrl[:] = tau
        else:
            data.ctrl[:], queue = perturbation_mod.delayed_torque(np, queue, tau, int(pert.delay))
        mujoco.mj_step(model, data)
    yield data
    return episode.finish(np, robot, params, plan, target, final_state())


def jump(monopod, params: SimParams, target, action, perturbation=None, controller: str = "xla") -> episode.JumpRecord:
    """One jump in MuJoCo C; returns a record with numpy fields."""
    stepper = steps(monopod, params, target, action, every=monopod.robot.cfg.max_steps + 1, perturbation=perturbation,
                    controller=controller)
    try:
        while True:
            next(stepper)
    except StopIteration as stop:
        return stop.value


def _jumps(args):
    params, targets, actions, cfg, perts, controller = args
    monopod = load(cfg)
    return [jump(monopod, params, g, a, p, controller) for g, a, p in zip(targets, actions, perts)]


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
            perturbation=None, controller: str = "xla") -> episode.JumpRecord:
    """Jumps one after another (or split over ``workers`` processes, whose JAX runs on the CPU);
    returns the records stacked like the MJX engine's, in the order of the targets.
    ``perturbation``: None (nominal), one for every jump, or a batch with one per jump (leading
    axis), as in ``Simulator.rollout``. ``controller``: see ``steps``."""
    targets, actions = np.asarray(targets, dtype=np.float64), np.asarray(actions, dtype=np.float64)
    if actions.shape != (check_targets(targets).shape[0], 5):
        raise ValueError(f"expected actions (N, 5) for targets (N, 3), got {actions.shape} for {targets.shape}")
    _check_controller(controller)  # here, before any worker starts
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
        parts = [(params, targets[c], actions[c], cfg, [perts[i] for i in c], controller) for c in chunks]
        records = [r for part in map_in_processes(_jumps, parts, jax_on_cpu=True) for r in part]
    else:
        records = _jumps((params, targets, actions, cfg, perts, controller))
    return jax.tree.map(lambda *fields: np.stack(fields), *records)  # cost terms stay named
