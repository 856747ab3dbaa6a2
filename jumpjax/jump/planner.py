"""GRL action -> lift-off state -> cubic Bezier CoM reference for the thrust (ref. §3).

Written for any array namespace ``xp`` (numpy or jax.numpy), one episode at a time.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# (lo, hi) of each action component, in the code's order: T_th, theta, r, theta_v, r_v.
ACTION_NAMES = ("T_th", "theta", "r", "theta_v", "r_v")
ACTION_RANGES = ((0.2, 1.0), (np.pi / 4, np.pi / 2), (0.25, 0.32), (np.pi / 6, np.pi / 2), (0.1, 4.0))


class Plan(NamedTuple):
    """Everything the thrust phase needs, fixed at release."""

    t_thrust: object  # thrust duration T_th [s]
    points: object  # (4, 3) Bezier control points P0..P3 (world)
    c_lo: object  # commanded lift-off CoM position (world, origin at the initial foot)
    cd_lo: object  # commanded lift-off CoM velocity


def action_to_physical(xp, action, ranges=ACTION_RANGES):
    """Maps a in [-1, 1]^5 linearly onto the physical ranges (lo + (hi - lo)(a + 1)/2)."""
    lo = xp.asarray([r[0] for r in ranges], dtype=action.dtype)
    hi = xp.asarray([r[1] for r in ranges], dtype=action.dtype)
    return lo + (hi - lo) * (action + 1.0) / 2.0


def physical_to_action(xp, physical, ranges=ACTION_RANGES):
    """Inverse of ``action_to_physical``."""
    lo = xp.asarray([r[0] for r in ranges], dtype=physical.dtype)
    hi = xp.asarray([r[1] for r in ranges], dtype=physical.dtype)
    return 2.0 * (physical - lo) / (hi - lo) - 1.0


def _spherical(xp, radius, pitch, yaw):
    return radius * xp.stack([xp.cos(pitch) * xp.cos(yaw), xp.cos(pitch) * xp.sin(yaw), xp.sin(pitch)])


def make_plan(xp, action, target, c0, ranges=ACTION_RANGES) -> Plan:
    """Lift-off state from the action; the yaw points from the initial foot (origin) to the target."""
    t_th, theta, r, theta_v, r_v = action_to_physical(xp, action, ranges)
    yaw = xp.arctan2(target[1], target[0])
    c_lo = _spherical(xp, r, theta, yaw)
    cd_lo = _spherical(xp, r_v, theta_v, yaw)
    points = xp.stack([c0, c0, c_lo - (t_th / 3.0) * cd_lo, c_lo])
    return Plan(t_th, points, c_lo, cd_lo)


def bezier(xp, plan: Plan, t):
    """CoM reference c(t) and its velocity at time t after release (s clipped to [0, 1])."""
    s = xp.clip(t / plan.t_thrust, 0.0, 1.0)
    p = plan.points
    u = 1.0 - s
    pos = u**3 * p[0] + 3 * u**2 * s * p[1] + 3 * u * s**2 * p[2] + s**3 * p[3]
    vel = (3.0 / plan.t_thrust) * (u**2 * (p[1] - p[0]) + 2 * u * s * (p[2] - p[1]) + s**2 * (p[3] - p[2]))
    return pos, vel
