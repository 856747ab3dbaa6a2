"""The E2E episode logic of one jump (reference §7), for numpy and jax.numpy.

Shared by the MJX environment (``env``, xp = jax.numpy, vmapped) and the MuJoCo C stepping
(``evaluate``, xp = numpy), so the two engines differ only in the physics. Per env step the agent
sends a in [-1, 1]^3; ``step_action`` turns it into joint offsets q~ = (pi/2) a (0 once the apex
is reached) and the smoothness cost; then, at each of the 5 physics steps, ``ms_control`` checks
the phases on the current state, computes the per-ms reward and the PD torque.

Choices where the reference is silent (documented in README): the smoothness cost, computed once
per env step on the applied offsets, is charged at each of its 5 ms (it is one of the per-ms
terms); the action history holds the *applied* offsets (0 after apex); the costs are those of the
state the controller sees at the start of the ms (the contact force of the previous physics step,
as in GRL); the ms that ends the episode earns its reward (R_lt at the end and the terminal cost).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jumpjax.e2e.config import EnvConfig
from jumpjax.jump import controller, reward
from jumpjax.robot import kinematics
from jumpjax.robot.description import DT

OBS_DIM, ACT_DIM = 25, 3
QD_SCALE = 20.0  # observation: qd_leg / 20


class Phase(NamedTuple):
    """Per-episode flags and the CoM at the end (every field is cleared by a reset)."""

    ms: object  # physics steps since release
    apex: object
    done: object
    touchdown: object
    fall: object
    timeout: object
    nonfinite: object
    c_end: object  # CoM when the episode ended (the latest finite value while running)


class MsCosts(NamedTuple):
    """The unweighted per-ms cost terms, in the order of ``E2EWeights``."""

    unilateral: object
    friction: object
    fall: object
    joint_range: object
    joint_torque: object
    no_touchdown: object
    smoothness: object


def new_phase(xp, com_now, dtype) -> Phase:
    false = xp.zeros((), dtype=bool)
    return Phase(ms=xp.zeros((), dtype=xp.int32), apex=false, done=false, touchdown=false, fall=false,
                 timeout=false, nonfinite=false, c_end=xp.asarray(com_now, dtype=dtype))


def new_history(xp, dtype):
    """The last 3 applied offsets (rad), most recent first; zeros at release."""
    return xp.zeros((3, ACT_DIM), dtype=dtype)


def step_action(xp, ecfg: EnvConfig, action, apex, history):
    """Applied offsets q~ (rad; 0 after apex), the smoothness cost and the new history."""
    a = xp.clip(xp.nan_to_num(xp.asarray(action, dtype=history.dtype)), -1.0, 1.0)
    q_tilde = xp.where(apex, 0.0, ecfg.action_scale * a)
    first = q_tilde - history[0]
    second = q_tilde - 2.0 * history[0] + history[1]
    smooth = ecfg.smooth_first * xp.sum(first**2) + ecfg.smooth_second * xp.sum(second**2)
    return q_tilde, smooth, xp.concatenate([q_tilde[None], history[:2]], axis=0)


def observation(xp, robot, ecfg: EnvConfig, qpos, qvel, target, history):
    """The 25-D state of §7: c, c', q_leg/pi, qd_leg/20, c_tg, |c - c_tg|, last 3 actions/(pi/2)."""
    c, cd = kinematics.com(xp, robot.geometry, qpos, qvel)
    distance = xp.sqrt(xp.sum((c - target) ** 2))
    obs = xp.concatenate([c, cd, qpos[3:] / np.pi, qvel[3:] / QD_SCALE, target, distance[None],
                          history.reshape(-1) / ecfg.action_scale])
    return xp.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)


def ms_control(xp, robot, params, ecfg: EnvConfig, timeout: float, phase: Phase, qpos, qvel, force, q_tilde, smooth,
               target):
    """One 1 ms step on the current state. Returns (phase, torque, apex_now, reward, costs).

    Apex: foot above ``params.apex_foot_z``, base descending, com_z > 0.26; from then on the
    action is 0 (q_des = q0) and the gravity feed-forward is off. Touchdown: F_z > 1 N after apex;
    fall: com_z < 0.05; timeout 2 s. Once ``done`` the state is frozen and the reward is 0.
    """
    geo, cfg, dtype = robot.geometry, robot.cfg, qpos.dtype
    w = ecfg.weights
    active = ~phase.done
    finite = xp.all(xp.isfinite(qpos)) & xp.all(xp.isfinite(qvel)) & xp.all(xp.isfinite(force))
    qpos, qvel, force = xp.nan_to_num(qpos), xp.nan_to_num(qvel), xp.nan_to_num(force)
    q, qd = qpos[3:], qvel[3:]
    com_p, _ = kinematics.com(xp, geo, qpos, qvel)
    foot = qpos[:3] + kinematics.foot_position(xp, geo, q)
    t = phase.ms * DT

    apex_now = active & ~phase.apex & (foot[2] > params.apex_foot_z) & (qvel[2] < 0.0) & (com_p[2] > ecfg.apex_com_z)
    apex = phase.apex | apex_now
    touchdown_now = active & phase.apex & (force[2] > ecfg.touchdown_force)
    fall_now = active & (com_p[2] < ecfg.fall_com_z)
    timeout_now = active & (t > timeout)
    nonfinite_now = active & ~finite
    done_now = touchdown_now | fall_now | timeout_now | nonfinite_now

    q0 = xp.asarray(robot.q0_leg, dtype=dtype)
    q_des = q0 + xp.where(apex, 0.0, q_tilde)
    tau_ff = xp.where(apex, 0.0, controller.gravity_feedforward(xp, geo, q, cfg.full_gravity_compensation))
    tau, _ = controller.pd_torque(xp, params, q, qd, q_des, xp.zeros_like(q_des), tau_ff, cfg.soft_limits)
    tau = xp.where(active & ~done_now, tau, 0.0)

    lo, hi = robot.joint_range[:, 0], robot.joint_range[:, 1]
    costs = MsCosts(
        unilateral=reward.activation(xp, force[2], 0.0, np.inf),
        friction=reward.activation(xp, xp.sqrt(force[0] ** 2 + force[1] ** 2) - params.mu * force[2], -np.inf, 0.0),
        fall=xp.where(fall_now, ecfg.fall_cost, 0.0),
        joint_range=xp.sum(reward.activation(xp, q_des, lo, hi)),
        joint_torque=xp.sum(reward.activation(xp, tau_ff, -params.tau_max, params.tau_max)),
        no_touchdown=xp.where(timeout_now & ~touchdown_now, ecfg.no_touchdown_cost, 0.0),
        smoothness=smooth,
    )
    distance = xp.sqrt(xp.sum((com_p - target) ** 2))
    landing = reward.landing_reward(xp, distance, params.landing_k, params.landing_eps, params.landing_scale)
    penalty = sum(wi * ci for wi, ci in zip(w, costs))
    r = xp.where(active & finite, xp.maximum(0.0, landing - penalty), 0.0)
    new = Phase(
        ms=phase.ms + (active & ~done_now).astype(phase.ms.dtype),
        apex=phase.apex | (apex_now & ~done_now),
        done=phase.done | done_now,
        touchdown=phase.touchdown | touchdown_now,
        fall=phase.fall | fall_now,
        timeout=phase.timeout | timeout_now,
        nonfinite=phase.nonfinite | nonfinite_now,
        c_end=xp.where(active & finite, com_p, phase.c_end),
    )
    return new, tau, apex_now & ~done_now, r, costs
