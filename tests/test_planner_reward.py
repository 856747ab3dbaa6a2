"""Bezier boundary conditions, action mapping, reward closed forms and the ballistic check."""

import jax.numpy as jnp
import numpy as np
import pytest

from jumpjax.jump import planner, reward
from jumpjax.jump.config import C0_REFERENCE

C0 = np.asarray(C0_REFERENCE)


def test_action_mapping_endpoints_and_inverse():
    lo = planner.action_to_physical(np, -np.ones(5))
    hi = planner.action_to_physical(np, np.ones(5))
    np.testing.assert_allclose(lo, [r[0] for r in planner.ACTION_RANGES])
    np.testing.assert_allclose(hi, [r[1] for r in planner.ACTION_RANGES])
    a = np.array([0.3, -0.7, 0.1, 0.9, -0.2])
    np.testing.assert_allclose(planner.physical_to_action(np, planner.action_to_physical(np, a)), a, atol=1e-12)


def test_liftoff_state_spherical_formulas():
    a = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    target = np.array([-0.3, 0.3, 0.4])
    plan = planner.make_plan(np, a, target, C0)
    t_th, theta, r, theta_v, r_v = planner.action_to_physical(np, a)
    yaw = np.arctan2(0.3, -0.3)
    np.testing.assert_allclose(plan.c_lo, r * np.array([np.cos(theta) * np.cos(yaw), np.cos(theta) * np.sin(yaw), np.sin(theta)]))
    np.testing.assert_allclose(plan.cd_lo, r_v * np.array([np.cos(theta_v) * np.cos(yaw), np.cos(theta_v) * np.sin(yaw), np.sin(theta_v)]))
    assert plan.t_thrust == pytest.approx(t_th)


@pytest.mark.parametrize("xp", [np, jnp])
def test_bezier_boundary_conditions(xp):
    a = xp.asarray([0.2, -0.4, 0.5, 0.1, 0.3])
    plan = planner.make_plan(xp, a, xp.asarray([0.4, 0.2, 0.35]), xp.asarray(C0))
    c_start, cd_start = planner.bezier(xp, plan, 0.0)
    c_end, cd_end = planner.bezier(xp, plan, plan.t_thrust)
    np.testing.assert_allclose(c_start, C0, atol=1e-6)
    np.testing.assert_allclose(cd_start, 0.0, atol=1e-6)
    np.testing.assert_allclose(c_end, plan.c_lo, atol=1e-6)
    np.testing.assert_allclose(cd_end, plan.cd_lo, atol=1e-5)


def test_bezier_velocity_is_the_derivative():
    plan = planner.make_plan(np, np.array([0.1, 0.2, -0.3, 0.4, 0.5]), np.array([0.3, -0.1, 0.3]), C0)
    h = 1e-6
    for t in np.linspace(0.05, 0.9 * plan.t_thrust, 5):
        numeric = (planner.bezier(np, plan, t + h)[0] - planner.bezier(np, plan, t - h)[0]) / (2 * h)
        np.testing.assert_allclose(planner.bezier(np, plan, t)[1], numeric, atol=1e-6)


def test_landing_reward_table():
    # reference §4: d -> R_lt
    for d, expected in [(0.01, 1099), (0.02, 693), (0.05, 336), (0.10, 182), (0.20, 95)]:
        assert reward.landing_reward(np, d) == pytest.approx(expected, abs=1.0)
    assert reward.landing_reward(np, 0.0) == pytest.approx(1000 * np.log1p(1e15), rel=1e-12)
    d = 0.037
    assert reward.landing_reward(np, d) == pytest.approx(1000 * np.log(1 + 1 / (50 * d + 1e-15)), rel=1e-12)


def test_activation():
    assert reward.activation(np, 1.5, 0.0, 1.0) == pytest.approx(0.5)
    assert reward.activation(np, -0.25, 0.0, 1.0) == pytest.approx(0.25)
    assert reward.activation(np, 0.5, 0.0, 1.0) == 0.0
    assert reward.activation(np, -3.0, 0.0, np.inf) == pytest.approx(3.0)
    assert reward.activation(np, 2.0, -np.inf, 0.0) == pytest.approx(2.0)


def test_total_reward_is_clamped_weighted_sum():
    costs = np.arange(9, dtype=float)
    w = np.asarray(reward.REFERENCE_WEIGHTS)
    assert reward.total_reward(np, 5000.0, costs * 0.001, w) == pytest.approx(5000.0 - np.dot(w, costs * 0.001))
    assert reward.total_reward(np, 100.0, costs, w) == 0.0


def test_ballistic_check():
    c_lo, target = np.array([0.0, 0.0, 0.3]), np.array([0.5, 0.0, 0.3])
    # launched at 45 deg with speed v: range v^2/g on the same height
    v = np.sqrt(0.5 * 9.81)
    cd_lo = v * np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4)])
    ok, cost = reward.ballistic_check(np, c_lo, cd_lo, target, 9.81)
    assert ok and cost == pytest.approx(0.0, abs=1e-12)
    ok, cost = reward.ballistic_check(np, c_lo, cd_lo, np.array([0.2, 0.1, 0.3]), 9.81)
    assert ok and cost == pytest.approx(np.hypot(0.3, 0.1), abs=1e-12)
    ok, cost = reward.ballistic_check(np, c_lo, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.9]), 9.81)
    assert not ok and cost == reward.BALLISTIC_ABORT_COST  # apex at 0.35 < 0.9
