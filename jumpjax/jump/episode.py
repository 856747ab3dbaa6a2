"""One GRL jump as per-step bookkeeping, shared by the MJX and the MuJoCo C engines.

An engine calls ``start`` once, then, at every 1 ms step, ``control`` on the current state
(and the contact force of the last physics step) and, unless the episode has ended, applies
the torque and steps the physics; ``finish`` turns the final state into a ``JumpRecord``.
All three are written for one episode and for any array namespace ``xp``; the MJX engine
vmaps them. The phases follow the reference (§2): time-based lift-off at T_th, apex when the
foot is above 1.7 cm with the base descending (the platform appears), touchdown at the first
contact force above 1 N after apex, timeout 2 s after release, singularity during thrust.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jumpjax.jump import controller, planner, reward
from jumpjax.robot import kinematics
from jumpjax.jump.config import SimConfig, SimParams
from jumpjax.robot.description import DT



class Robot(NamedTuple):
    """Constants of the robot that the episode logic needs (numpy, shared by both engines)."""

    geometry: kinematics.LegGeometry
    q0_leg: np.ndarray  # nominal leg configuration (reference q_0)
    joint_range: np.ndarray  # (3, 2) URDF position limits of the leg joints
    platform_half_height: float
    cfg: SimConfig
    # the numeric IK leaves its loop once converged (the result is the same): for an engine that
    # steps one jump at a time, and for a batch on the CPU that runs the XLA loop (once every solve
    # of the batch is done); otherwise a batch runs as kinematics.ik_kernel_backend says
    ik_stop_early: bool = False


class ThrustCosts(NamedTuple):
    """The running cost terms, summed over the thrust's 1 ms steps."""

    unilateral: object
    friction: object
    joint_range: object
    joint_torque: object


class EpisodeState(NamedTuple):
    step: object  # physics steps simulated so far
    lifted: object
    apex: object
    done: object
    aborted: object  # apex below the target: no motion at all
    singular: object
    touchdown: object
    timeout: object
    ik_clipped: object
    nonfinite: object
    late_contact: object  # ground contact after the time-based lift-off, before apex
    c_lo: object  # actual CoM at lift-off (or at the end if it never lifted off)
    cd_lo: object
    c_end: object  # CoM at the end of the episode (latest finite value while running)
    running: ThrustCosts  # costs summed over the thrust
    base_vel_lo: object  # base velocity at lift-off (the reference code's C5 compares it with cd_lo)
    force: object  # contact force the costs see (with stale_contact_force, the last non-zero one)


class JumpRecord(NamedTuple):
    """The outcome of one jump (every field finite, whatever the input)."""

    c_end: object  # CoM at touchdown / timeout / interruption
    c_lo_actual: object
    cd_lo_actual: object
    c_lo_cmd: object
    cd_lo_cmd: object
    costs: reward.Costs  # unweighted terms
    landing: object  # R_lt
    reward: object
    distance: object  # ||c_end - c_tg||
    aborted: object
    singular: object
    touchdown: object
    timeout: object
    ik_clipped: object
    nonfinite: object
    late_contact: object  # the foot still pushed after T_th: the flight was not ballistic from c_lo
    steps: object

    def flat(self) -> dict:
        """Every field by name, with the cost terms as ``costs.<term>``."""
        out = {}
        for name, value in self._asdict().items():
            out.update({f"costs.{k}": v for k, v in value._asdict().items()} if name == "costs" else {name: value})
        return out


def _finite(xp, *arrays):
    ok = True
    for a in arrays:
        ok = ok & xp.all(xp.isfinite(a))
    return ok


def start(xp, robot: Robot, action, target, qpos, qvel):
    """Sanitises the inputs, plans the thrust and runs the ballistic feasibility check."""
    dtype = qpos.dtype
    c0 = xp.asarray(robot.cfg.c0, dtype=dtype)
    finite_input = _finite(xp, action, target)
    action = xp.where(finite_input, xp.clip(xp.nan_to_num(action), -1.0, 1.0), 0.0)
    target = xp.where(finite_input, xp.nan_to_num(target), c0)
    plan = planner.make_plan(xp, action, target, c0, robot.cfg.action_ranges)
    reachable, _ = reward.ballistic_check(xp, plan.c_lo, plan.cd_lo, target, controller.GRAVITY)
    c_now, cd_now = kinematics.com(xp, robot.geometry, qpos, qvel)
    false = xp.zeros((), dtype=bool)
    ep = EpisodeState(
        step=xp.zeros((), dtype=xp.int32), lifted=false, apex=false,
        done=~reachable | ~finite_input, aborted=~reachable & finite_input,
        singular=false, touchdown=false, timeout=false, ik_clipped=false, nonfinite=~finite_input,
        late_contact=false,
        c_lo=c_now, cd_lo=cd_now, c_end=c_now,
        running=ThrustCosts(*(xp.zeros((), dtype=dtype) for _ in ThrustCosts._fields)), base_vel_lo=qvel[:3], force=xp.zeros(3, dtype=dtype),
    )
    return plan, target, ep


def _solve_ik(xp, robot: Robot, p, active=True):
    """The configured IK. The numeric one is flagged (``clipped``) wherever it does not end on the
    closed-form knee-backward solution: unconverged, or converged after wandering onto another
    branch. There the 200 DLS steps are chaotic in round-off, so such jumps are not reproducible
    jump by jump across engines or compilations (nor, presumably, against Gazebo)."""
    closed = kinematics.inverse_kinematics(xp, robot.geometry, p)
    if robot.cfg.ik == "numeric":
        ik = kinematics.numeric_inverse_kinematics(xp, robot.geometry, p, xp.asarray(robot.q0_leg, dtype=p.dtype),
                                                   stop_early=robot.ik_stop_early, active=active)
        off_branch = xp.max(xp.abs(ik.q - closed.q)) > 1e-2  # another branch, not the 1e-6 stopping residual
        return kinematics.IKResult(ik.q, (ik.clipped | off_branch | closed.clipped) & active)
    return closed


def thrust_reference(xp, robot: Robot, plan, t, active=True):
    """Joint references along the Bezier: IK of the CoM curve, velocities through the Jacobian.
    ``active`` False (a jump not in its thrust, whose references are not used) skips the numeric
    IK's solve: q_init, not flagged."""
    geo = robot.geometry
    c_ref, cd_ref = planner.bezier(xp, plan, t)
    # the foot stays at the world origin; the reference treats the CoM as the base origin
    ik = _solve_ik(xp, robot, -c_ref, active)
    if robot.cfg.ik_com_offset:
        for _ in range(3):  # fixed point: base = c - offset(q)
            offset, _ = kinematics.com_offset_and_jacobian(xp, geo, ik.q)
            ik = _solve_ik(xp, robot, -c_ref + offset, active)
    jac = kinematics.foot_jacobian(xp, geo, ik.q)
    qd_des = kinematics.damped_pinv_apply(xp, jac, -cd_ref)
    return ik.q, qd_des, ik.clipped


def platform_position(xp, robot: Robot, target):
    """Platform centre under the target at apex.

    ``platform_anchor="centre"``: the reference moves the platform model to z_tg - c0_z, and its
    SDF box is centred on the model pose, so the top lies half a thickness higher.
    ``"top"``: the top surface at z_tg - c0_z.
    """
    z = target[2] - robot.cfg.c0[2]
    if robot.cfg.platform_anchor == "top":
        z = z - robot.platform_half_height
    return xp.stack([target[0], target[1], z])


def control(xp, robot: Robot, params: SimParams, plan, target, ep: EpisodeState, qpos, qvel, force, actuator=None):
    """One 1 ms control step: phase bookkeeping, costs and the torque to apply.

    ``actuator`` (default ``params``) holds the gains and torque limit the actuators realise,
    which a perturbed robot may not share with the costs' nominal ones.
    Returns (new episode state, torque, apex_now). Once ``done`` is set the state is frozen.
    """
    geo, cfg = robot.geometry, robot.cfg
    dtype = qpos.dtype
    t = ep.step.astype(dtype) * DT
    q, qd = qpos[3:], qvel[3:]
    finite_state = _finite(xp, qpos, qvel)
    active = ~ep.done
    com_p, com_v = kinematics.com(xp, geo, xp.nan_to_num(qpos), xp.nan_to_num(qvel))

    liftoff_now = active & ~ep.lifted & (t > plan.t_thrust)
    lifted = ep.lifted | liftoff_now
    thrust = active & ~lifted

    q_ref, qd_ref, clipped = thrust_reference(xp, robot, plan, t, active=thrust)
    tau_ff_thrust = controller.gravity_feedforward(xp, geo, q, cfg.full_gravity_compensation)
    q0 = xp.asarray(robot.q0_leg, dtype=dtype)
    q_des = xp.where(thrust, q_ref, q0)
    qd_des = xp.where(thrust, qd_ref, 0.0)
    tau_ff = xp.where(thrust, tau_ff_thrust, 0.0)
    tau, tau_cmd = controller.pd_torque(xp, params if actuator is None else actuator, q, qd, q_des, qd_des, tau_ff, cfg.soft_limits)

    # the reference's bumper callback updates the force only when a contact message arrives, so
    # an airborne thrust tick keeps the last value (the apex clears it)
    measured = force
    if cfg.stale_contact_force:
        force = xp.where(xp.sum(force**2) > 0.0, force, ep.force)
    # running costs of the thrust (reference §4, terms 0, 1, 3, 4)
    lo, hi = robot.joint_range[:, 0], robot.joint_range[:, 1]
    range_arg = q if cfg.costs_on_measured else q_des
    torque_arg = tau_cmd if cfg.costs_on_measured else tau_ff
    step_costs = ThrustCosts(
        unilateral=reward.activation(xp, force[2], 0.0, np.inf),
        friction=reward.activation(xp, xp.sqrt(force[0] ** 2 + force[1] ** 2) - params.mu * force[2], -np.inf, 0.0),
        joint_range=xp.sum(reward.activation(xp, range_arg, lo, hi)),
        joint_torque=xp.sum(reward.activation(xp, torque_arg, -params.tau_max, params.tau_max)),
    )
    counted = thrust & finite_state
    running = ThrustCosts(*(total + xp.where(counted, xp.nan_to_num(step), 0.0)
                            for total, step in zip(ep.running, step_costs)))

    foot = qpos[:3] + kinematics.foot_position(xp, geo, q)
    singular_now = thrust & (xp.sqrt(xp.sum((foot - qpos[:3]) ** 2)) > params.singular_distance)
    apex_now = active & lifted & ~ep.apex & (foot[2] > params.apex_foot_z) & (qvel[2] < 0.0)
    in_contact = xp.sqrt(xp.sum(measured**2)) > params.touchdown_force
    touchdown_now = active & ep.apex & in_contact
    # the force is that of the last physics step, so the lift-off step itself is excluded
    late_contact_now = active & ep.lifted & ~ep.apex & in_contact
    timeout_now = active & (t > cfg.timeout)
    nonfinite_now = active & ~finite_state
    done_now = singular_now | touchdown_now | timeout_now | nonfinite_now
    keep = active & finite_state
    new = EpisodeState(
        step=ep.step + (active & ~done_now).astype(ep.step.dtype),
        lifted=lifted,
        apex=ep.apex | (apex_now & ~done_now),
        done=ep.done | done_now,
        aborted=ep.aborted,
        singular=ep.singular | singular_now,
        touchdown=ep.touchdown | touchdown_now,
        timeout=ep.timeout | timeout_now,
        ik_clipped=ep.ik_clipped | (thrust & clipped),
        nonfinite=ep.nonfinite | nonfinite_now,
        late_contact=ep.late_contact | late_contact_now,
        # tracks the CoM through the thrust and freezes at lift-off
        c_lo=xp.where((liftoff_now | thrust) & finite_state, com_p, ep.c_lo),
        cd_lo=xp.where((liftoff_now | thrust) & finite_state, com_v, ep.cd_lo),
        c_end=xp.where(keep, com_p, ep.c_end),
        running=running,
        base_vel_lo=xp.where((liftoff_now | thrust) & finite_state, qvel[:3], ep.base_vel_lo),
        force=xp.where(apex_now, 0.0, force),
    )
    tau = xp.where(active & ~done_now & finite_state, tau, 0.0)
    return new, tau, apex_now & ~done_now


def finish(xp, robot: Robot, params: SimParams, plan, target, ep: EpisodeState) -> JumpRecord:
    """Cost terms and reward of a finished episode (reward 0 for non-finite episodes)."""
    _, ballistic = reward.ballistic_check(xp, plan.c_lo, plan.cd_lo, target, controller.GRAVITY)
    liftoff_velocity = ep.base_vel_lo if robot.cfg.liftoff_velocity == "base" else ep.cd_lo
    costs = reward.Costs(
        unilateral=ep.running.unilateral,
        friction=ep.running.friction,
        singularity=xp.where(ep.singular, 100.0, 0.0),
        joint_range=ep.running.joint_range,
        joint_torque=ep.running.joint_torque,
        liftoff_velocity=xp.sqrt(xp.sum((liftoff_velocity - plan.cd_lo) ** 2)),
        liftoff_position=xp.sqrt(xp.sum((ep.c_lo - plan.c_lo) ** 2)),
        ballistic=ballistic,
        no_touchdown=xp.where(ep.touchdown, 0.0, 100.0),
    )
    distance = xp.sqrt(xp.sum((ep.c_end - target) ** 2))
    landing = reward.landing_reward(xp, distance, params.landing_k, params.landing_eps, params.landing_scale)
    total = reward.total_reward(xp, landing, costs, params.weights)
    valid = ~ep.nonfinite
    return JumpRecord(
        c_end=ep.c_end, c_lo_actual=ep.c_lo, cd_lo_actual=ep.cd_lo,
        c_lo_cmd=plan.c_lo, cd_lo_cmd=plan.cd_lo,
        costs=reward.Costs(*(xp.where(valid, c, 0.0) for c in costs)), landing=xp.where(valid, landing, 0.0),
        reward=xp.where(valid, total, 0.0), distance=distance,
        aborted=ep.aborted, singular=ep.singular, touchdown=ep.touchdown, timeout=ep.timeout,
        ik_clipped=ep.ik_clipped, nonfinite=ep.nonfinite, late_contact=ep.late_contact, steps=ep.step,
    )
