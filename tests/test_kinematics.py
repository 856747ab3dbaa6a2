"""Closed-form kinematics against MuJoCo's own FK, CoM and Jacobians."""

import os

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


@pytest.mark.parametrize("float64", [True, False])
def test_ik_kernel_runs_the_xla_loop_s_arithmetic(model, float64):
    """The numeric IK's Pallas kernel (``ik_kernel``, through the Pallas interpreter) gives the XLA
    loop's angles and flags bit for bit on 300 points (a batch that is not a multiple of the
    kernel's block): reachable ones, unreachable ones (all 200 steps, chaotic in round-off: the same
    arithmetic must still give the same bits), and a non-finite one, which stays at its start."""
    import jax
    import jax.numpy as jnp
    from jumpjax.robot import ik_kernel

    geo = kin.LegGeometry.from_model(model)
    rng = np.random.default_rng(5)
    points = rng.uniform([-0.3, -0.3, -0.45], [0.3, 0.3, -0.05], (300, 3))
    points[7] = np.nan
    starts = np.tile(Q0[3:], (300, 1)) + rng.normal(0, 0.05, (300, 3))
    with jax.enable_x64(float64):
        dtype = jnp.float64 if float64 else jnp.float32
        p, q_init = jnp.asarray(points, dtype), jnp.asarray(starts, dtype)
        loop = jax.jit(jax.vmap(lambda a, b: kin.dls_solve(jnp, geo, a, b, 200, 1e-7, 1e-6)))(p, q_init)
        kernel = jax.jit(lambda a, b: ik_kernel.solve_batch(geo, a, b, 200, 1e-7, 1e-6, interpret=True))(p, q_init)
    assert kernel[0].dtype == loop[0].dtype == dtype and kernel[0].shape == (300, 3)
    np.testing.assert_array_equal(np.asarray(kernel[0]), np.asarray(loop[0]))
    np.testing.assert_array_equal(np.asarray(kernel[1]), np.asarray(loop[1]))
    done = np.asarray(loop[1])
    assert 0.2 < done.mean() < 0.9  # both kinds of solve are in the sample
    np.testing.assert_array_equal(np.asarray(kernel[0])[7], np.asarray(q_init)[7])  # NaN target: never stepped


def test_the_batched_numeric_ik_is_the_kernel_where_the_backend_asks(model, monkeypatch):
    """Under ``vmap`` ``numeric_inverse_kinematics`` runs one Pallas call for the whole batch where
    ``kinematics.ik_kernel_backend`` names a kernel (a single solve keeps the XLA loop), with the
    same results as the XLA loop; $JUMPJAX_IK_KERNEL overrides the backend's choice and is checked."""
    import jax
    import jax.numpy as jnp

    geo = kin.LegGeometry.from_model(model)
    q0 = jnp.asarray(Q0[3:])
    points = jnp.asarray(np.random.default_rng(6).uniform([-0.2, -0.2, -0.4], [0.2, 0.2, -0.1], (40, 3)))
    active = jnp.asarray(np.arange(40) % 4 != 1)  # skipped solves too
    solve = lambda p, a: kin.numeric_inverse_kinematics(jnp, geo, p, q0, active=a)
    calls = lambda f, *a: str(jax.make_jaxpr(f)(*a)).count("pallas_call")

    monkeypatch.setenv("JUMPJAX_IK_KERNEL", "interpret")
    assert calls(jax.vmap(solve), points, active) == 1 and calls(solve, points[0], active[0]) == 0
    kernel = jax.jit(jax.vmap(solve))(points, active)
    monkeypatch.setenv("JUMPJAX_IK_KERNEL", "xla")
    assert calls(jax.vmap(solve), points, active) == 0
    loop = jax.jit(jax.vmap(solve))(points, active)
    assert not np.asarray(kernel.clipped)[1::4].any() and np.asarray(kernel.clipped).any()
    np.testing.assert_array_equal(np.asarray(kernel.q), np.asarray(loop.q))
    np.testing.assert_array_equal(np.asarray(kernel.clipped), np.asarray(loop.clipped))
    monkeypatch.setenv("JUMPJAX_IK_KERNEL", "cuda")
    with pytest.raises(ValueError, match="JUMPJAX_IK_KERNEL must be one of"):
        kin.ik_kernel_backend()
    monkeypatch.delenv("JUMPJAX_IK_KERNEL")
    assert kin.ik_kernel_backend() == kin.IK_KERNEL.get(jax.default_backend())  # None on the CPU: the XLA loop


@pytest.mark.parametrize("float64", [True, False])
def test_ik_kernel_lowers_to_one_triton_call_for_a_cuda_gpu(model, float64):
    """The kernel's program lowers for a CUDA GPU on this CPU (Pallas' Triton lowering needs no
    GPU): every primitive of ``dls_step`` has a Triton lowering, in both precisions."""
    import jax
    import jax.numpy as jnp
    from jumpjax.robot import ik_kernel

    geo = kin.LegGeometry.from_model(model)
    with jax.enable_x64(float64):
        p = jnp.zeros((1000, 3), jnp.float64 if float64 else jnp.float32)
        solve = jax.jit(lambda a: ik_kernel.solve_batch(geo, a, a, 200, 1e-7, 1e-6, interpret=False))
        text = solve.trace(p).lower(lowering_platforms=("cuda",)).as_text()
    assert text.count("__gpu$xla.gpu.triton") == 1 and "numeric_ik" in text


def test_batched_leaving_loop_and_skipped_solves(model):
    """Under ``vmap`` the leaving loop (``stop_early``: the CPU engine's, until every solve of the
    batch is done) gives the fixed count's angles and flags bit for bit; a solve that is not
    ``active`` (a jump out of its thrust) stays at q_init unflagged, and the others are unchanged
    by it."""
    import jax
    import jax.numpy as jnp

    geo = kin.LegGeometry.from_model(model)
    q0 = jnp.asarray(Q0[3:])
    points = jnp.asarray(np.random.default_rng(8).uniform([-0.3, -0.3, -0.45], [0.3, 0.3, -0.05], (64, 3)))
    active = jnp.asarray(np.arange(64) % 3 != 0)
    solve = lambda early: jax.jit(jax.vmap(lambda p, a: kin.numeric_inverse_kinematics(jnp, geo, p, q0, stop_early=early, active=a)))
    fixed, leaving = solve(False)(points, jnp.ones(64, bool)), solve(True)(points, jnp.ones(64, bool))
    np.testing.assert_array_equal(np.asarray(fixed.q), np.asarray(leaving.q))
    np.testing.assert_array_equal(np.asarray(fixed.clipped), np.asarray(leaving.clipped))
    assert 0 < np.asarray(fixed.clipped).sum() < 64  # some solves run all 200 steps
    for early in (False, True):
        masked = solve(early)(points, active)
        on = np.asarray(active)
        np.testing.assert_array_equal(np.asarray(masked.q)[on], np.asarray(fixed.q)[on])
        np.testing.assert_array_equal(np.asarray(masked.clipped)[on], np.asarray(fixed.clipped)[on])
        np.testing.assert_array_equal(np.asarray(masked.q)[~on], np.tile(Q0[3:], (int((~on).sum()), 1)))
        assert not np.asarray(masked.clipped)[~on].any()
    if jax.default_backend() == "cpu":  # the CPU's engine leaves early only where it runs the XLA loop
        assert not kin.batched_ik_leaves_early()  # "compact"
        os.environ["JUMPJAX_IK_KERNEL"] = "xla"
        try:
            assert kin.batched_ik_leaves_early()
        finally:
            del os.environ["JUMPJAX_IK_KERNEL"]


def test_compact_batches_take_the_loop_s_steps(model):
    """The CPU's compacted batch (``ik_kernel.solve_compact``: 12 steps for all, then the solves
    still running 16 at a time, in rounds) gives the XLA loop's angles and flags bit for bit on 300
    points, two thirds of them unreachable (11 rounds), with skipped and NaN solves among them; and
    with fewer steps than its first phase. Under ``vmap`` on the CPU it is what runs."""
    import jax
    import jax.numpy as jnp
    from jumpjax.robot import ik_kernel

    geo = kin.LegGeometry.from_model(model)
    rng = np.random.default_rng(5)
    points = rng.uniform([-0.3, -0.3, -0.45], [0.3, 0.3, -0.05], (300, 3))
    points[7] = np.nan
    p = jnp.asarray(points)
    q_init = jnp.asarray(np.tile(Q0[3:], (300, 1)) + rng.normal(0, 0.05, (300, 3)))
    skip = jnp.asarray(np.arange(300) % 7 == 3)
    for steps in (200, 5):
        loop = jax.jit(jax.vmap(lambda a, b, d: kin.dls_solve(jnp, geo, a, b, steps, 1e-7, 1e-6, done=d)))(p, q_init, skip)
        compact = jax.jit(lambda a, b, d: ik_kernel.solve_compact(geo, a, b, steps, 1e-7, 1e-6, done=d))(p, q_init, skip)
        np.testing.assert_array_equal(np.asarray(compact[0]), np.asarray(loop[0]))
        np.testing.assert_array_equal(np.asarray(compact[1]), np.asarray(loop[1]))
        if steps == 200:
            assert (~np.asarray(loop[1])).sum() > 10 * ik_kernel.COMPACT_WIDTH  # 11 rounds or more ran
    if jax.default_backend() == "cpu":
        solve = lambda a: kin.numeric_inverse_kinematics(jnp, geo, a, jnp.asarray(Q0[3:]))
        assert kin.ik_kernel_backend() == "compact" and "while" in str(jax.make_jaxpr(jax.vmap(solve))(p))
