"""Physics invariants and API behaviour of the batched MJX jump, and its parity with MuJoCo C."""

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from conftest import diverse_targets, feasible_actions
from jumpjax import SimConfig, SimParams, Simulator
from jumpjax.jump import controller, episode, mujoco_c
from jumpjax.jump.model import Q0, load
from jumpjax.jump import simulator
from jumpjax.jump.simulator import rollout_in_batches

pytestmark = pytest.mark.cpu_seconds(300)  # scheduling only (conftest.py)

GOOD_JUMPS = np.array([  # (target, action) pairs found by CEM on the batched simulator (landing gap in mm)
    [0.30, 0.00, 0.30, 0.7898, 0.0515, 0.5233, -0.3584, -0.2423],  # 4.3
    [-0.25, 0.10, 0.28, 0.2736, -0.1126, -0.0317, -0.8787, -0.2611],  # 6.1
    [0.00, 0.00, 0.45, -0.8108, -0.1373, 0.1087, 0.2932, 0.1295],  # 65: on the platform, off centre
    [0.20, -0.20, 0.40, -0.1041, 0.4494, 0.1002, -0.5846, 0.1558],  # 40
])


def _stand(full_compensation, seconds=1.0):
    """Max base displacement while the leg PD holds q0 with the foot on the ground, base free."""
    monopod = load()
    model, robot = monopod.model, monopod.robot
    data = mujoco.MjData(model)
    data.qpos[:] = Q0
    data.qpos[2] += monopod.foot_radius
    data.mocap_pos[0] = monopod.hidden_platform
    mujoco.mj_forward(model, data)
    start = data.qpos[:3].copy()
    params, drift = SimParams(), 0.0
    for _ in range(int(seconds / episode.DT)):
        q, qd = data.qpos[3:], data.qvel[3:]
        tau_ff = controller.gravity_feedforward(np, robot.geometry, q, full_compensation)
        data.ctrl[:], _ = controller.pd_torque(np, params, q, qd, robot.q0_leg, np.zeros(3), tau_ff, True)
        mujoco.mj_step(model, data)
        drift = max(drift, np.max(np.abs(data.qpos[:3] - start)))
    return drift


def test_pd_with_gravity_compensation_holds_the_standing_pose():
    """With the links' weight compensated too, the robot stands still for 1 s within 1 mm.

    The reference feed-forward (weight through the foot only) leaves the links' weight to the
    PD (Kp = 10), which lets the base shift by a few millimetres before it settles.
    """
    full, reference = _stand(True), _stand(False)
    assert full < 1e-3
    assert full < reference < 5e-3


def test_one_jitted_rollout_per_configuration(jitted_rollout):
    """The tests' rollout is the library's (evaluation, reference replay): one jit per configuration,
    so that its compiled programs are shared, and another configuration gets its own."""
    assert simulator.jitted_rollout(SimConfig()) is jitted_rollout
    assert simulator.jitted_rollout(SimConfig().accurate()) is jitted_rollout  # the defaults are the accurate settings
    assert simulator.jitted_rollout(SimConfig().fast()) is not jitted_rollout


def test_batched_equals_unbatched(jitted_rollout):
    """One batch of 4 jumps, the jumps one at a time (a program of batch 1), and 3 of them in a
    padded batch of 4 (how the tests' ``rollout`` runs any count) give every jump the same record."""
    targets, actions = GOOD_JUMPS[:, :3], GOOD_JUMPS[:, 3:]
    one_batch = functools.partial(jitted_rollout, SimParams.default())
    batched = jax.device_get(one_batch(targets, actions))
    singles = rollout_in_batches(one_batch, targets, actions, 1)
    padded = rollout_in_batches(one_batch, targets[:3], actions[:3], 4)
    assert int(singles.loop_steps) == int(batched.loop_steps) == int(np.max(batched.records.steps)) + 1
    for name, value in batched.records.flat().items():
        np.testing.assert_allclose(np.asarray(singles.records.flat()[name]), np.asarray(value), rtol=1e-9, atol=1e-9,
                                   err_msg=name)
        np.testing.assert_array_equal(np.asarray(padded.records.flat()[name]), np.asarray(value)[:3], err_msg=name)
    with pytest.raises(ValueError, match="batch >= 1"):
        rollout_in_batches(one_batch, targets, actions, 0)


def test_per_jump_parameters_equal_one_batch_per_parameter_set(jitted_rollout):
    """A batch of SimParams (one per jump: the agents of a sweep, evaluated as one flat batch)
    gives each jump the records of a batch that shares its parameter set; a weaker leg and another
    landing scale change the outcome (so the comparison can fail), and a batch of the wrong size
    gets a clear error."""
    targets, actions = GOOD_JUMPS[:, :3], GOOD_JUMPS[:, 3:]
    nominal, weak = SimParams.default(), SimParams(kp=7.0, tau_max=6.0, landing_scale=500.0).cast()
    sets = [nominal, weak, weak, nominal]
    mixed = jax.tree.map(lambda *xs: jnp.stack(xs), *sets)
    got = jitted_rollout(mixed, targets, actions).records.flat()
    shared = {id(p): jitted_rollout(p, targets, actions).records.flat() for p in (nominal, weak)}
    for i, p in enumerate(sets):
        for name, value in shared[id(p)].items():
            np.testing.assert_allclose(np.asarray(got[name])[i], np.asarray(value)[i], rtol=1e-9, atol=1e-9,
                                       err_msg=f"{name}, jump {i}")
    assert not np.allclose(shared[id(weak)]["reward"], shared[id(nominal)]["reward"], rtol=1e-3)
    with pytest.raises(ValueError, match="3 parameter sets for 4 jumps"):
        jitted_rollout(jax.tree.map(lambda x: jnp.stack([x] * 3), nominal), targets, actions)


def test_good_jumps_touch_down_near_their_targets(rollout):
    rec = rollout(GOOD_JUMPS[:, :3], GOOD_JUMPS[:, 3:]).records
    assert np.all(rec.touchdown) and not np.any(rec.aborted | rec.singular | rec.nonfinite | rec.timeout)
    assert np.all(np.asarray(rec.distance)[:2] < 7e-3) and np.all(np.asarray(rec.reward)[:2] > 1000)
    w = SimParams().weights
    penalty = sum(getattr(w, name) * np.asarray(getattr(rec.costs, name)) for name in w._fields)
    np.testing.assert_allclose(rec.reward, np.maximum(0, rec.landing - penalty), rtol=1e-12)


def test_touchdown_agrees_with_ballistic_flight(rollout):
    """From the actual lift-off state, the CoM flies a parabola until touchdown."""
    rec = rollout(GOOD_JUMPS[:, :3], GOOD_JUMPS[:, 3:]).records
    t_thrust = np.asarray([kinematics_free_t_th(a) for a in GOOD_JUMPS[:, 3:]])
    liftoff_step = np.floor(t_thrust / episode.DT) + 1
    n = np.asarray(rec.steps) - liftoff_step  # flight steps
    c_lo, cd_lo = np.asarray(rec.c_lo_actual), np.asarray(rec.cd_lo_actual)
    # MuJoCo's (semi-implicit) Euler: v += a dt, then x += v dt
    predicted = c_lo + cd_lo * (n * episode.DT)[:, None]
    predicted[:, 2] -= 9.81 * episode.DT**2 * n * (n + 1) / 2
    error = np.linalg.norm(predicted - np.asarray(rec.c_end), axis=1)
    clean = ~np.asarray(rec.late_contact)
    assert np.sum(clean) >= 2 and np.max(error[clean]) < 1e-3
    # jumps 0 and 2 have the foot still pushing after T_th: that bends the flight (both branches
    # of the check must be exercised, or it says nothing)
    np.testing.assert_array_equal(~clean, [True, False, True, False])
    assert np.all(error[~clean] > 1e-3)


def kinematics_free_t_th(action):
    from jumpjax.jump import planner

    return planner.action_to_physical(np, np.asarray(action))[0]


def test_elevated_target_lands_on_the_platform(rollout):
    rec = rollout(GOOD_JUMPS[2:3, :3], GOOD_JUMPS[2:3, 3:]).records
    # the platform top is at z_tg - c0_z = 0.197: the CoM ends far above ground standing height
    assert rec.touchdown[0] and rec.c_end[0, 2] > 0.40


def test_bad_values_give_flagged_finite_episodes(rollout):
    targets = np.array([[0.3, 0.0, 0.3], [np.nan, 0.0, 0.3], [0.3, 0.0, 0.3], [0.2, np.inf, 0.3]])
    actions = np.array([[0.0, 0.0, 0.0, 0.0, 0.0], [0.0] * 5, [np.nan, 0, 0, 0, 0], [-np.inf, 0, 0, 0, 0]])
    rec = rollout(targets, actions).records
    np.testing.assert_array_equal(rec.nonfinite, [False, True, True, True])
    assert np.all(np.asarray(rec.reward)[1:] == 0.0)
    for name, value in rec.flat().items():
        assert np.all(np.isfinite(np.asarray(value, dtype=float))), name


def test_unreachable_apex_aborts_before_motion(rollout):
    # slowest, flattest launch towards a high target: the apex stays below it
    rec = rollout(np.array([[0.4, 0.0, 0.5]]), np.array([[-1.0, -1.0, -1.0, -1.0, -1.0]])).records
    assert rec.aborted[0] and rec.steps[0] == 0 and rec.reward[0] == 0.0
    assert rec.costs.ballistic[0] == 100.0 and rec.costs.no_touchdown[0] == 100.0


def test_straight_leg_plan_is_flagged_singular(rollout):
    # r = 0.32 m (the full extension) with a slow lift-off speed: the leg overshoots 0.32 m
    rec = rollout(np.array([[0.0, 0.0, 0.3]]), np.array([[-0.04, 0.1, 1.0, -0.09, -0.91]])).records
    assert rec.singular[0] and rec.costs.singularity[0] == 100.0 and not rec.touchdown[0]


@pytest.mark.parametrize("targets, actions, message", [
    (np.zeros((4, 2)), np.zeros((4, 5)), "targets must have shape"),
    (np.zeros((4, 3)), np.zeros((4, 4)), "actions must have shape"),
    (np.zeros((4, 3)), np.zeros((3, 5)), "disagree on the batch size"),
    (np.zeros(3), np.zeros(5), "targets must have shape"),
    (np.zeros((2, 3), dtype=np.int32), np.zeros((2, 5)), "floating point"),
])
def test_wrong_shapes_are_rejected_at_the_boundary(sim, targets, actions, message):
    with pytest.raises(ValueError, match=message):
        sim.rollout(SimParams.default(), targets, actions)


def test_float64_config_needs_x64():
    jax.config.update("jax_enable_x64", False)
    try:
        with pytest.raises(ValueError, match="jax_enable_x64"):
            Simulator(SimConfig())
    finally:
        jax.config.update("jax_enable_x64", True)


def test_platform_size_and_invalid_config():
    assert load(SimConfig(platform_size=(0.05, 0.05, 0.01))).model.geom("platform").size[0] == pytest.approx(0.025)
    with pytest.raises(ValueError, match="platform_size"):
        SimConfig(platform_size=(0.1, 0.1))
    with pytest.raises(ValueError, match="action_ranges"):
        SimConfig(action_ranges=((1.0, 0.2),) * 5)



def test_solver_choice_reaches_the_mjx_model_only_and_the_accurate_settings_reset_it():
    """``sim.solver`` picks MJX's constraint solver (an experiment for the fast mode); MuJoCo C keeps
    the MJCF's Newton, the accurate settings (evaluation, parity) are Newton whatever it says, and a
    solver MJX does not have gets a clear error."""
    newton, cg = mujoco.mjtSolver.mjSOL_NEWTON, mujoco.mjtSolver.mjSOL_CG
    monopod = load(SimConfig(solver="cg", solver_iterations=6, ls_iterations=2))
    model = monopod.mjx_model()
    assert (int(model.opt.solver), int(model.opt.iterations), int(model.opt.ls_iterations)) == (int(cg), 6, 2)
    assert monopod.model.opt.solver == newton and monopod.model.opt.iterations == 100  # MuJoCo C's model
    assert int(load(SimConfig()).mjx_model().opt.solver) == int(newton)
    accurate = SimConfig(solver="cg", float64=False).accurate()
    assert (accurate.solver, accurate.float64, accurate.solver_iterations) == ("newton", True, 4)
    with pytest.raises(ValueError, match="sim.solver must be one of"):
        SimConfig(solver="pgs")
    # the throughput bench's CG mode is the setting that replays the authors' jumps as the fast mode (BENCHMARKS.md)
    from conftest import load_bench
    from jumpjax.jump.config import FAST_SOLVER
    modes = load_bench("throughput").MODES
    assert modes["fast-cg"] == dict(FAST_SOLVER, solver="cg", solver_iterations=6, ls_iterations=3)
    # the comparison modes are the fast mode with 2 and 1 Newton iterations (the trained check of BENCHMARKS.md)
    for n in (2, 1):
        assert SimConfig(**modes[f"newton{n}"]) == SimConfig(**dict(FAST_SOLVER, solver_iterations=n))

# MJX against MuJoCo C: the same MJCF, controller and episode logic, the same actions.
#
# MuJoCo C runs the MJCF's accurate solver (Newton, 100 iterations); MJX runs the accurate
# settings of ``SimConfig`` (4 Newton and 4 line-search iterations, float64). Over 24 front, back
# and vertical jumps with random (non-aborting) actions:
#
# * where the reference's numeric IK ends on the closed-form branch at every tick (``ik_clipped``
#   false in both engines), the engines agree to round-off (a thrust in which the foot hops and
#   slides may amplify solver differences into millimetres: at most one such jump is allowed);
# * where it does not, its 200 DLS steps wander over far branches and are chaotic in round-off
#   (XLA and numpy order the same float64 operations differently), so those jumps are not
#   reproducible jump by jump; they are counted, not compared (seen: 15 of 24 here).
N_PER_KIND = 8  # front, back, vertical: 24 jumps


def test_mjx_matches_mujoco_c(rollout):
    targets = diverse_targets(N_PER_KIND, seed=0)
    actions = feasible_actions(np.random.default_rng(0), targets)
    mjx_rec = rollout(targets, actions).records
    c_rec = mujoco_c.rollout(SimParams(), targets, actions)
    np.testing.assert_array_equal(np.asarray(mjx_rec.ik_clipped), c_rec.ik_clipped)
    regular = ~c_rec.ik_clipped
    assert regular.sum() >= 8  # seen: 9 of 24
    for flag in ("touchdown", "singular", "aborted", "timeout", "nonfinite"):
        np.testing.assert_array_equal(np.asarray(getattr(mjx_rec, flag))[regular], getattr(c_rec, flag)[regular],
                                      err_msg=flag)
    error = np.linalg.norm(np.asarray(mjx_rec.c_end) - c_rec.c_end, axis=1)[regular]
    assert np.sum(error > 5e-3) <= 1, f"touchdown CoM errors [mm]: {np.round(error * 1e3, 2)}"
    assert np.median(error) < 1e-5 and np.max(error) < 2e-2
    liftoff = np.linalg.norm(np.asarray(mjx_rec.c_lo_actual) - c_rec.c_lo_actual, axis=1)[regular]
    assert np.sum(liftoff < 1e-3) >= regular.sum() - 1


def test_compiled_controller_equals_the_numpy_controller():
    """The MuJoCo C engine's control step compiled by XLA (float64 on the CPU, whatever the global
    x64 flag; the numeric IK leaving once converged) gives the numpy controller's jumps, nominal
    and with a delayed, weaker actuator, and any other name gets a clear error."""
    from jumpjax.jump import perturbation

    targets, actions = GOOD_JUMPS[:2, :3], GOOD_JUMPS[:2, 3:]
    weak = perturbation.make({"kp": 0.8, "delay": 2}, SimConfig())
    for pert in (None, weak):
        numpy_rec = mujoco_c.rollout(SimParams(), targets, actions, controller="numpy", perturbation=pert)
        with jax.enable_x64(False):
            xla_rec = mujoco_c.rollout(SimParams(), targets, actions, perturbation=pert)
        assert not np.any(numpy_rec.ik_clipped)  # converging solves: no chaotic branch to compare
        for name, value in numpy_rec.flat().items():
            np.testing.assert_allclose(np.asarray(xla_rec.flat()[name], np.float64), value, rtol=1e-9, atol=1e-9,
                                       err_msg=f"{name}, perturbation {pert is not None}")
        assert np.asarray(xla_rec.c_end).dtype == np.float64
    assert not np.allclose(numpy_rec.c_end, mujoco_c.rollout(SimParams(), targets, actions).c_end, atol=1e-3)
    with pytest.raises(ValueError, match="controller must be one of"):
        mujoco_c.rollout(SimParams(), targets, actions, controller="jax")


def test_mujoco_c_over_worker_processes_equals_one_process():
    """``mujoco_c.rollout(..., workers=2)`` (one spawned process per share) returns the records of
    the in-process run, in the targets' order."""
    targets, actions = GOOD_JUMPS[:2, :3], GOOD_JUMPS[:2, 3:]
    one = mujoco_c.rollout(SimParams(), targets, actions)
    two = mujoco_c.rollout(SimParams(), targets, actions, workers=2)
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(two)):
        np.testing.assert_array_equal(a, b)
