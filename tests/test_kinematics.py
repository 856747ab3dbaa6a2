"""Closed-form kinematics against MuJoCo's own FK, CoM and Jacobians."""

import mujoco
import numpy as np
import pytest

from jumpjax.robot import kinematics as kin
from jumpjax.jump.model import MJCF_PATH, Q0, load


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(MJCF_PATH)


def test_total_mass_and_link_lengths(model):
    geo = kin.LegGeometry.from_model(model)
    assert geo.total_mass == pytest.approx(1.49588388, abs=1e-8)
    assert geo.thigh == pytest.approx(0.16) and geo.shank == pytest.approx(0.16)
    assert geo.lateral == pytest.approx(0.05945)
    straight = kin.foot_position(np, geo, np.zeros(3))
    assert np.linalg.norm(straight) == pytest.approx(np.hypot(0.32, 0.05945), abs=1e-12)


def test_foot_straight_below_base_at_q0(model):
    geo = kin.LegGeometry.from_model(model)
    np.testing.assert_allclose(kin.foot_position(np, geo, Q0[3:]), [0, 0, -0.25], atol=1e-5)


def test_fk_com_and_jacobians_match_mujoco(model):
    geo = kin.LegGeometry.from_model(model)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    for _ in range(20):
        qpos = np.r_[rng.normal(size=3) * 0.2, rng.uniform(-1.3, 1.3, 3)]
        qvel = rng.normal(size=6)
        data.qpos[:], data.qvel[:] = qpos, qvel
        mujoco.mj_forward(model, data)
        mujoco.mj_subtreeVel(model, data)
        jac_foot = np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jac_foot, None, model.site("foot").id)
        np.testing.assert_allclose(qpos[:3] + kin.foot_position(np, geo, qpos[3:]), data.site("foot").xpos, atol=1e-12)
        np.testing.assert_allclose(kin.foot_jacobian(np, geo, qpos[3:]), jac_foot[:, 3:], atol=1e-12)
        com_p, com_v = kin.com(np, geo, qpos, qvel)
        np.testing.assert_allclose(com_p, data.subtree_com[1], atol=1e-12)
        np.testing.assert_allclose(com_v, data.subtree_linvel[1], atol=1e-12)


def test_ik_then_fk_returns_the_point(model):
    geo = kin.LegGeometry.from_model(model)
    rng = np.random.default_rng(2)
    for _ in range(200):
        q = np.array([rng.uniform(-1.2, 1.2), rng.uniform(-1.4, 1.4), rng.uniform(-2.8, -0.05)])
        if np.cos(q[1]) + np.cos(q[1] + q[2]) <= 0.05:
            continue  # foot above the hip plane: the other IK branch, never used by the planner
        p = kin.foot_position(np, geo, q)
        ik = kin.inverse_kinematics(np, geo, p)
        assert not ik.clipped
        np.testing.assert_allclose(kin.foot_position(np, geo, ik.q), p, atol=1e-9)
        np.testing.assert_allclose(ik.q, q, atol=1e-7)


def test_unreachable_points_are_clipped_and_finite(model):
    geo = kin.LegGeometry.from_model(model)
    for p in ([0.0, 0.0, -0.5], [0.4, 0.1, -0.2], [0.0, 0.0, 0.0], [0.0, 0.01, -0.02]):
        ik = kin.inverse_kinematics(np, geo, np.asarray(p))
        assert ik.clipped and np.all(np.isfinite(ik.q))
    far = kin.inverse_kinematics(np, geo, np.array([0.0, 0.0, -0.5]))
    # projected onto the boundary: a straight leg pointing at the point
    assert far.q[2] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(np.linalg.norm(kin.foot_position(np, geo, far.q)), np.hypot(0.32, 0.05945), atol=1e-9)


def test_settled_initial_state_is_near_the_reference_c0():
    monopod = load()
    # measured: (-0.0162, 0.0036, 0.2528), the base settles 2.4 mm behind the foot in x
    assert np.all(np.abs(monopod.c0 - [-0.01303, 0.00229, 0.25252]) < [3.5e-3, 1.5e-3, 5e-4])
    assert np.all(np.abs(monopod.cd0) < 0.02)  # nearly at rest when released
    foot = monopod.initial_data.site("foot").xpos
    assert abs(foot[2] - monopod.foot_radius) < 2e-4  # standing on the ground


@pytest.mark.parametrize("unroll", [1, 20])  # the CPU's and the GPU's kinematics.IK_UNROLL
def test_numeric_ik_leaving_early_changes_nothing(model, monkeypatch, unroll):
    """The numeric IK's three loops agree: numpy's (leaves once converged), jax's fixed count (a
    converged solve stays frozen; rolled or unrolled) and jax's ``stop_early`` while-loop, on
    reachable points (a few steps) and on the straight-leg singularity. An unreachable point runs
    all 200 steps unconverged under each; those steps are chaotic in round-off, so only its flag
    is compared."""
    import jax
    import jax.numpy as jnp

    monkeypatch.setattr(kin, "IK_UNROLL", {jax.default_backend(): unroll})
    geo = kin.LegGeometry.from_model(model)
    q0 = Q0[3:]
    rng = np.random.default_rng(3)
    reachable = [kin.foot_position(np, geo, q0 + rng.uniform(-0.3, 0.3, 3)) for _ in range(4)]
    reachable.append(kin.foot_position(np, geo, np.zeros(3)))
    solve = {early: jax.jit(lambda p, early=early: kin.numeric_inverse_kinematics(jnp, geo, p, jnp.asarray(q0), stop_early=early))
             for early in (False, True)}
    for p in reachable:
        ref = kin.numeric_inverse_kinematics(np, geo, p, q0)
        assert not ref.clipped
        for early in (False, True):
            got = solve[early](jnp.asarray(p))
            np.testing.assert_allclose(np.asarray(got.q), ref.q, rtol=0, atol=1e-12, err_msg=f"{p}, early={early}")
            assert not bool(got.clipped)
    far = np.array([0.0, 0.0, -0.5])
    assert kin.numeric_inverse_kinematics(np, geo, far, q0).clipped
    assert bool(solve[False](jnp.asarray(far)).clipped) and bool(solve[True](jnp.asarray(far)).clipped)
