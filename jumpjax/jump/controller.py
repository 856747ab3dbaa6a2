"""The 1 kHz joint PD with gravity feed-forward, and Gazebo's soft-limit effort envelope."""

from __future__ import annotations

import numpy as np

from jumpjax.robot.description import GRAVITY
from jumpjax.robot.kinematics import LegGeometry, com_offset_and_jacobian, foot_jacobian

# gazebo_ros_control enforces the URDF <safety_controller> tags (reference §2).
SOFT_LIMITS = np.array([[-1.25, 2.43], [-1.45, 1.45], [-6.4577, 6.4577]])
SOFT_K_POSITION = 10.0
SOFT_K_VELOCITY = 1.0
VELOCITY_LIMIT = 58.17764173


def gravity_feedforward(xp, geo: LegGeometry, q, full: bool = False):
    """tau_ff = -J_foot^T (0, 0, m g): carries the whole weight through the foot (reference).

    ``full`` adds the gravity torques of the leg links themselves, m g dz_com/dq, which the
    reference leaves to the PD; with it the standing pose is an exact static equilibrium.
    """
    weight = geo.total_mass * GRAVITY
    tau = -weight * foot_jacobian(xp, geo, q)[2]
    if full:
        tau = tau + weight * com_offset_and_jacobian(xp, geo, q)[1][2]
    return tau


def soft_limit_bounds(xp, q, qd, tau_max):
    """Effort bounds of Gazebo's EffortJointSoftLimitsHandle (k_pos 10, k_vel 1)."""
    v_min = xp.clip(-SOFT_K_POSITION * (q - SOFT_LIMITS[:, 0]), -VELOCITY_LIMIT, VELOCITY_LIMIT)
    v_max = xp.clip(-SOFT_K_POSITION * (q - SOFT_LIMITS[:, 1]), -VELOCITY_LIMIT, VELOCITY_LIMIT)
    lower = xp.clip(-SOFT_K_VELOCITY * (qd - v_min), -tau_max, tau_max)
    upper = xp.clip(-SOFT_K_VELOCITY * (qd - v_max), -tau_max, tau_max)
    return lower, upper


def pd_torque(xp, params, q, qd, q_des, qd_des, tau_ff, soft_limits: bool):
    """Returns (applied torque, commanded torque before saturation)."""
    command = params.kp * (q_des - q) + params.kd * (qd_des - qd) + tau_ff
    applied = xp.clip(command, -params.tau_max, params.tau_max)
    if soft_limits:
        lower, upper = soft_limit_bounds(xp, q, qd, params.tau_max)
        applied = xp.minimum(xp.maximum(applied, lower), upper)
    return applied, command
