"""The 1 kHz joint PD with gravity feed-forward, and Gazebo's soft-limit effort envelope."""

from __future__ import annotations

import numpy as np

from jumpjax.kinematics import LegGeometry, foot_jacobian

# gazebo_ros_control enforces the URDF <safety_controller> tags (reference §2).
SOFT_LIMITS = np.array([[-1.25, 2.43], [-1.45, 1.45], [-6.4577, 6.4577]])
SOFT_K_POSITION = 10.0
SOFT_K_VELOCITY = 1.0
VELOCITY_LIMIT = 58.17764173
GRAVITY = 9.81


def gravity_feedforward(xp, geo: LegGeometry, q):
    """tau_ff = -J_foot^T (0, 0, m g): carries the whole weight through the foot."""
    weight = xp.asarray([0.0, 0.0, geo.total_mass * GRAVITY], dtype=q.dtype)
    return -foot_jacobian(xp, geo, q).T @ weight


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
