"""The physics-informed GRL reward of the reference (ref. §4), for numpy and jax.numpy."""

from __future__ import annotations

from typing import NamedTuple

class Costs(NamedTuple):
    """The nine penalty terms of the reference reward (§4), by name. The same type holds their
    weights (``SimParams.weights``), so ``--set sim.weights.ballistic=50`` names what it changes."""

    unilateral: object  # sum of negative normal forces during thrust
    friction: object  # sum of friction-cone violations during thrust
    singularity: object  # 100 if the foot-base distance exceeded its limit during thrust
    joint_range: object  # sum of joint-range violations during thrust
    joint_torque: object  # sum of torque-limit violations during thrust
    liftoff_velocity: object  # ||actual - commanded lift-off CoM velocity||
    liftoff_position: object  # ||actual - commanded lift-off CoM position||
    ballistic: object  # 100 if the apex is too low, else the ideal-ballistic landing error
    no_touchdown: object  # 100 unless the foot touched down


COST_NAMES = Costs._fields
REFERENCE_WEIGHTS = Costs(unilateral=1000.0, friction=0.1, singularity=10.0, joint_range=0.01, joint_torque=1000.0,
                          liftoff_velocity=30.0, liftoff_position=100.0, ballistic=100.0, no_touchdown=10.0)
BALLISTIC_ABORT_COST = 100.0


def activation(xp, x, lo, hi):
    """A(x, lo, hi) = |min(x - lo, 0) + max(x - hi, 0)|: how far x lies outside [lo, hi]."""
    return xp.abs(xp.minimum(x - lo, 0.0) + xp.maximum(x - hi, 0.0))


def landing_reward(xp, distance, k=50.0, eps=1e-15, scale=1000.0):
    """R_lt = 1000 ln(1 + 1/(50 d + 1e-15)): the reference's landing term."""
    return scale * xp.log1p(1.0 / (k * distance + eps))


def ballistic_check(xp, c_lo, cd_lo, target, gravity):
    """Ideal ballistic flight from the commanded lift-off state to the target height.

    Returns (reachable, cost): unreachable when the apex stays below the target height
    (D < 0); otherwise the cost is the distance between the ideal landing point, on the
    descending branch, and the target.
    """
    disc = cd_lo[2] ** 2 - 2.0 * gravity * (target[2] - c_lo[2])
    reachable = disc >= 0.0
    t_flight = (cd_lo[2] + xp.sqrt(xp.maximum(disc, 0.0))) / gravity
    landing_xy = c_lo[:2] + t_flight * cd_lo[:2]
    error = xp.sqrt(xp.sum((landing_xy - target[:2]) ** 2))
    return reachable, xp.where(reachable, error, BALLISTIC_ABORT_COST)


def weighted(costs: Costs, weights: Costs) -> Costs:
    """w_i C_i, term by term."""
    return Costs(*(w * c for w, c in zip(weights, costs)))


def total_reward(xp, landing, costs: Costs, weights: Costs):
    """max(0, R_lt - sum_i w_i C_i)."""
    return xp.maximum(0.0, landing - sum(weighted(costs, weights)))
