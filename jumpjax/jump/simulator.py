"""Jumps in MJX: a steppable core (reset, step, record) and a fixed batch run to its end.

Each 1 ms step runs the shared episode logic (``episode.control``) and one ``mjx.step``. The
core is written for one jump and vmapped: ``rollout`` advances a batch inside a single
``lax.while_loop`` that stops once every jump has ended (ended jumps keep stepping, SIMD, with
their records frozen); the training pool (``jumpjax.pool``) refills ended slots instead.
"""

from __future__ import annotations

import contextlib
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from jumpjax.robot import kinematics
from jumpjax.jump import episode, perturbation as perturbation_mod, small_linalg
from jumpjax.jump.config import SimConfig, SimParams
from jumpjax.jump.model import Monopod, load
from jumpjax.jump.inputs import check_targets


class Rollout(NamedTuple):
    records: episode.JumpRecord  # batched, one entry per jump
    loop_steps: jax.Array  # iterations of the batch loop (physics steps computed per env)


class Physics(NamedTuple):
    """The part of ``mjx.Data`` that carries over from one 1 ms step to the next.

    Everything else in ``mjx.Data`` is recomputed by ``mjx.step`` from these; ``qfrc_constraint``
    is kept because the controller reads the contact force of the previous step from it.
    """

    qpos: jax.Array
    qvel: jax.Array
    qacc_warmstart: jax.Array
    qfrc_constraint: jax.Array
    mocap_pos: jax.Array
    time: jax.Array


class JumpState(NamedTuple):
    """One jump in flight: its physics, its plan and target, and the episode bookkeeping."""

    physics: Physics
    plan: object  # planner.Plan
    target: jax.Array
    platform: jax.Array  # where the platform appears at apex
    ep: episode.EpisodeState
    perturbation: object  # Perturbation: the simulated robot's deviation from the model, or None (nominal)
    torque_queue: jax.Array  # (MAX_DELAY, 3) the torques set in the last steps (actuation delay)

    @property
    def done(self):
        return self.ep.done


def contact_force(data):
    """Net contact force on the foot, world frame, from the last physics step.

    The base translates on x/y/z sliders, so the constraint force on those three joints is
    exactly the net external contact force (joint-limit forces act only on the leg joints).
    """
    return data.qfrc_constraint[..., :3]


def params_per_jump(params: SimParams, agents: int, jumps_per_agent: int) -> SimParams:
    """The ``SimParams`` of ``agents`` agents (leading axis A) for their A x n jumps in agent-major
    order, a batch that ``Simulator.rollout`` and ``step`` take; one agent's set stays one set
    (scalars), shared by all its jumps."""
    if agents == 1:
        return jax.tree.map(lambda x: x[0], params)
    return jax.tree.map(lambda x: jnp.repeat(x, jumps_per_agent, axis=0), params)


def params_axis(params: SimParams):
    """``vmap`` axis of ``params`` over a batch of jumps: 0 for one set per jump, None for one set."""
    return 0 if jnp.ndim(params.kp) == 1 else None


# ``mjx.step`` as a jitted function of its own, the model one of its arguments: every program that
# steps the physics (a training chunk, an evaluation's rollout, the E2E env) traces MJX's Python
# once per model structure and process and reuses the jaxpr, and its batched form, afterwards.
# The call boundary changes the compiled program's round-off, not its arithmetic (BENCHMARKS.md,
# "The test suite's traces and the initial state's compile"). One per ``SimConfig.linalg``: MJX's
# Cholesky factorisations and solves by the library, or unrolled into fusible arithmetic.
def _mjx_step_unrolled(model, data):
    with small_linalg.mjx_linalg():
        return mjx.step(model, data)


_MJX_STEP = {"unrolled": jax.jit(_mjx_step_unrolled), "library": jax.jit(mjx.step)}


def mjx_step(cfg: SimConfig):
    """``mjx.step(model, data)``, jitted, with ``cfg.linalg``'s factorisations: the physics step of
    every MJX program here (the jump core, the E2E env through it, the FDDP replay)."""
    return _MJX_STEP[cfg.linalg]


class Simulator:
    """MJX engine for a ``SimConfig``.

    ``reset``/``step``/``record`` are the steppable core, written for one jump and vmappable:
    the training pool (``jumpjax.pool``) and ``rollout`` (a fixed batch run to its end) both
    loop over them. Everything is pure and can be jitted, vmapped and sharded.
    """

    def __init__(self, cfg: SimConfig = SimConfig()):
        if cfg.float64 and not jax.config.jax_enable_x64:
            raise ValueError(
                "SimConfig(float64=True) needs 64-bit JAX: call jax.config.update('jax_enable_x64', True) "
                "before creating arrays (or set JAX_ENABLE_X64=1), or pass SimConfig(float64=False)")
        self.cfg = cfg
        self.monopod: Monopod = load(cfg)
        # a batch on the CPU leaves the numeric IK's loop once each of its solves is done
        self.robot = self.monopod.robot._replace(ik_stop_early=kinematics.batched_ik_leaves_early())
        with self._precision():
            self.model = self.monopod.mjx_model()
            self.data0 = mjx.put_data(self.monopod.model, self.monopod.initial_data)
        d = self.data0
        self.physics0 = Physics(d.qpos, d.qvel, d.qacc_warmstart, d.qfrc_constraint, d.mocap_pos, d.time)
        self.dtype = d.qpos.dtype
        self._nominal_fields = {f: getattr(self.model, f) for f in perturbation_mod.MODEL_FIELDS}
        self._links = perturbation_mod.body_links(self.monopod.model)
        # before release the leg holds q0 with the freeze PD: a delayed actuator still applies that
        # (a host array: made with jnp, it would compile three small programs at start-up)
        self._queue0 = np.tile(np.asarray(self.monopod.initial_data.ctrl, self.dtype), (perturbation_mod.MAX_DELAY, 1))

    def _precision(self):
        """``SimConfig.float64`` decides the simulator's precision: a float32 simulator is traced
        with 64-bit types off, even inside a float64 program (e.g. a float32 training run's
        evaluation, or the fast mode)."""
        return contextlib.nullcontext() if self.cfg.float64 else jax.enable_x64(False)

    def _params(self, params: SimParams) -> SimParams:
        return params.cast(self.dtype)

    # ---- the steppable core (one jump) -------------------------------------------------
    def reset(self, params: SimParams, target, action, perturbation=None) -> JumpState:
        """A jump at release from the settled start: plan, ballistic check, platform hidden.
        ``perturbation`` (default nominal) is the simulated robot's deviation from the model."""
        del params  # the plan depends on the action ranges (static) only
        with self._precision():
            physics = self.physics0
            target, action = jnp.asarray(target, self.dtype), jnp.asarray(action, self.dtype)
            plan, target, ep = episode.start(jnp, self.robot, action, target, physics.qpos, physics.qvel)
            pert = None if perturbation is None else perturbation.cast(self.dtype)
            return JumpState(physics, plan, target, episode.platform_position(jnp, self.robot, target), ep,
                             pert, self._queue0)

    def perturbed_model(self, pert: perturbation_mod.Perturbation):
        """The MJX model of the robot that ``pert`` describes (fields traced: one per jump in a batch)."""
        return self.model.replace(**perturbation_mod.model_fields(jnp, self._nominal_fields, self._links, pert))

    def step(self, params: SimParams, state: JumpState) -> JumpState:
        """One 1 ms control and physics step; an ended jump keeps stepping with its record frozen."""
        with self._precision():
            params, p, pert = self._params(params), state.physics, state.perturbation
            actuator = None if pert is None else perturbation_mod.actuator(params, pert)
            ep, tau, apex_now = episode.control(jnp, self.robot, params, state.plan, state.target, state.ep,
                                                p.qpos, p.qvel, contact_force(p), actuator=actuator)
            tau, queue = tau.astype(p.qpos.dtype), state.torque_queue
            if pert is not None:  # a static choice: nominal jumps trace exactly the unperturbed program
                tau, queue = perturbation_mod.delayed_torque(jnp, queue, tau, pert.delay)
            mocap = jnp.where(apex_now, state.platform[None, :], p.mocap_pos)
            return state._replace(physics=self.advance(p, tau, mocap, pert), ep=ep, torque_queue=queue)

    def advance(self, physics: Physics, ctrl, mocap_pos, perturbation=None) -> Physics:
        """One ``mjx.step`` of the physics with the leg torques ``ctrl`` and the platform at
        ``mocap_pos``, on the robot ``perturbation`` describes (default nominal): the physics part
        of ``step``, shared with other controllers (E2E)."""
        with self._precision():
            p = physics
            data = self.data0.replace(qpos=p.qpos, qvel=p.qvel, qacc_warmstart=p.qacc_warmstart, mocap_pos=mocap_pos,
                                      time=p.time, ctrl=ctrl.astype(p.qpos.dtype))
            model = self.model if perturbation is None else self.perturbed_model(perturbation)
            new = mjx_step(self.cfg)(model, data)
            return Physics(*(x.astype(old.dtype) for x, old in zip(
                (new.qpos, new.qvel, new.qacc_warmstart, new.qfrc_constraint, new.mocap_pos, new.time), p)))

    def record(self, params: SimParams, state: JumpState) -> episode.JumpRecord:
        """The jump's outcome so far (final once ``state.done``)."""
        with self._precision():
            return episode.finish(jnp, self.robot, self._params(params), state.plan, state.target, state.ep)

    # ---- a fixed batch -------------------------------------------------------------------
    def rollout(self, params: SimParams, targets, actions, perturbation=None) -> Rollout:
        """Runs a batch of jumps to their end: targets (B, 3) and actions (B, 5) in [-1, 1];
        ``params`` and ``perturbation``: one for every jump, or a batch of B (leading axis; e.g.
        the agents of a sweep, each with its own parameters, evaluated as one flat batch);
        ``perturbation`` None is the nominal robot."""
        targets, actions = _check_batch(targets, actions)
        with self._precision():
            return self._rollout(params, targets, actions, perturbation)

    def _rollout(self, params, targets, actions, perturbation=None) -> Rollout:
        batched = perturbation is not None and jnp.ndim(perturbation.kp) == 1
        if batched and perturbation.kp.shape[0] != targets.shape[0]:
            raise ValueError(f"a batch of {perturbation.kp.shape[0]} perturbations for {targets.shape[0]} jumps")
        p_axis = params_axis(params)
        if p_axis == 0 and params.kp.shape[0] != targets.shape[0]:
            raise ValueError(f"a batch of {params.kp.shape[0]} parameter sets for {targets.shape[0]} jumps")
        state = jax.vmap(self.reset, in_axes=(p_axis, 0, 0, 0 if batched else None))(params, targets, actions, perturbation)
        step = jax.vmap(self.step, in_axes=(p_axis, 0))

        def not_finished(carry):
            state, k = carry
            return (k < self.cfg.max_steps) & ~jnp.all(state.done)

        def advance(carry):
            state, k = carry
            return step(params, state), k + 1

        state, loop_steps = jax.lax.while_loop(not_finished, advance, (state, jnp.int32(0)))
        records = jax.vmap(self.record, in_axes=(p_axis, 0))(params, state)
        return Rollout(records, loop_steps)


@functools.lru_cache(maxsize=8)
def jitted_rollout(cfg: SimConfig = SimConfig()):
    """``jax.jit(Simulator(cfg).rollout)``, one per configuration and process: its callers (the
    evaluation, the robustness sweep, the reference replay, the tests) share its compiled
    programs, one per batch shape. A fresh ``jit`` traces and lowers again, and its module can
    differ from an earlier one in the names of outlined helpers alone, which misses the persistent
    cache too."""
    return jax.jit(Simulator(cfg).rollout)


def rollout_in_batches(rollout_fn, targets, actions, batch: int) -> Rollout:
    """``rollout_fn(targets, actions)`` (e.g. ``partial(jax.jit(sim.rollout), params)``) over any
    number of jumps, ``batch`` at a time, the last batch padded with copies of its last jump: one
    compiled program serves every count. The records come back on the host, one per jump;
    ``loop_steps`` is the longest batch's (what one batch of all the jumps would have run)."""
    targets, actions = np.asarray(targets), np.asarray(actions)
    if batch < 1 or len(targets) == 0 or len(targets) != len(actions):
        raise ValueError(f"need batch >= 1 and as many targets as actions (>= 1), got {batch}, "
                         f"{len(targets)} and {len(actions)}")
    n, pad = len(targets), -len(targets) % batch
    targets = np.concatenate([targets, np.repeat(targets[-1:], pad, 0)])
    actions = np.concatenate([actions, np.repeat(actions[-1:], pad, 0)])
    parts = [jax.device_get(rollout_fn(targets[i:i + batch], actions[i:i + batch])) for i in range(0, n + pad, batch)]
    records = jax.tree.map(lambda *xs: np.concatenate(xs)[:n], *[p.records for p in parts])
    return Rollout(records, max(np.asarray(p.loop_steps) for p in parts))


def _check_batch(targets, actions):
    """Clear errors at the API boundary instead of a shape error deep inside XLA."""
    targets, actions = check_targets(jnp.asarray(targets)), jnp.asarray(actions)
    if actions.ndim != 2 or actions.shape[-1] != 5:
        raise ValueError(f"actions must have shape (B, 5), got {actions.shape}")
    if targets.shape[0] != actions.shape[0]:
        raise ValueError(f"targets and actions disagree on the batch size: {targets.shape[0]} vs {actions.shape[0]}")
    if not (jnp.issubdtype(targets.dtype, jnp.floating) and jnp.issubdtype(actions.dtype, jnp.floating)):
        raise ValueError(f"targets and actions must be floating point, got {targets.dtype} and {actions.dtype}")
    return targets, actions
