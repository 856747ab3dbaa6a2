"""FDDP baseline: the Pinocchio model equals MuJoCo's robot, solves converge, replays land on the plan."""


import mujoco
import numpy as np
import pytest

pytest.importorskip("crocoddyl", reason="the FDDP baseline needs the fddp extra: pip install -e '.[fddp]'")

from jumpjax.baselines import fddp  # noqa: E402
from jumpjax.jump.model import MJCF_PATH, Q0, load  # noqa: E402
from conftest import load_bench

pytestmark = pytest.mark.cpu_seconds(45)  # scheduling only (conftest.py)


@pytest.fixture(scope="module")
def robot():
    return fddp.PinocchioMonopod()


@pytest.fixture(scope="module")
def jump(robot):
    """A full-horizon solve of a short forward jump (about 3 s on one CPU core)."""
    return fddp.solve((0.156, 0.0, 0.32), robot)


def test_model_matches_mujoco(robot):
    mj = load().model
    data = mujoco.MjData(mj)
    data.qpos[:] = Q0
    mujoco.mj_kinematics(mj, data)
    mujoco.mj_comPos(mj, data)
    assert robot.model.nq == robot.model.nv == 6 and robot.actuation.nu == 3
    assert robot.mass == pytest.approx(mj.body_subtreemass[mj.body("fake_link1").id], abs=1e-12)
    assert robot.mass == pytest.approx(1.49588, abs=5e-6)
    np.testing.assert_allclose(robot.foot(Q0).translation, data.site("foot").xpos, atol=1e-12)
    np.testing.assert_allclose(robot.foot(Q0).translation, [0.0, 0.0, 0.0], atol=1e-5)  # the foot at the origin (q_0 has 8 decimals)
    # the sliders' 2e-5 kg links stay at z = 0 in MuJoCo but ride on the base here: 3 µm of CoM height
    np.testing.assert_allclose(robot.com(Q0), data.subtree_com[mj.body("fake_link1").id], atol=5e-6)
    np.testing.assert_array_equal(robot.model.effortLimit[3:], [8.0, 8.0, 8.0])


def test_slider_free_copy_is_generated_from_the_mjcf():
    text = fddp.slider_free_mjcf(MJCF_PATH)
    copy = mujoco.MjModel.from_xml_string(text)
    assert 'type="slide"' not in text and copy.nq == 3  # only the leg joints: the base is welded in MuJoCo
    assert copy.body("lf_foot").mass[0] == pytest.approx(load().model.body("lf_foot").mass[0])


def test_start_state_rests_on_the_ground(robot):
    x0 = fddp.start_state(robot)
    assert robot.foot(x0[:6]).translation[2] == pytest.approx(load().foot_radius, abs=1e-12)
    np.testing.assert_array_equal(x0[6:], 0.0)


def test_short_horizon_solve_converges(robot):
    solution = fddp.solve((0.05, 0.0, 0.28), robot, thrust_time=0.1, landed_time=0.05)
    assert solution.converged and not solution.hit_cap and solution.iterations < fddp.MAX_ITERATIONS
    assert solution.finite
    assert np.all(np.abs(solution.us) < fddp.TAU_MAX + 0.1)  # bounds are barrier costs: nearly respected
    foot, _ = solution.planned_touchdown(robot)
    np.testing.assert_allclose(foot, solution.plan.foot_final.translation, atol=0.01)


def test_replay_lands_near_the_optimisers_touchdown(robot, jump):
    assert jump.converged
    planned, _ = jump.planned_touchdown(robot)
    from_plan = fddp.replay_mujoco(jump, start="plan")
    assert from_plan.apex and from_plan.touchdown
    assert np.linalg.norm(from_plan.foot - planned) < 0.05
    from_release = fddp.replay_mujoco(jump)  # the simulator's release state, as GRL episodes start
    assert from_release.apex and from_release.touchdown
    assert 0.3 < from_release.time < 1.0


def test_mjx_replay_lands_where_mujoco_c_does(jump):
    mujoco_c = fddp.replay_mujoco(jump)
    (mjx_replay,) = fddp.replay_mjx([fddp.References.of(jump)])
    assert mjx_replay.touchdown and abs(mjx_replay.time - mujoco_c.time) <= 0.002
    assert np.linalg.norm(mjx_replay.foot - mujoco_c.foot) < 0.01


def test_foot_rpe_is_the_references_metric():
    target = np.array([0.3, 0.0, 0.35])
    jump = target - [0.0, 0.0, 0.25]
    assert fddp.foot_rpe(jump, target) == 0.0
    assert fddp.foot_rpe(jump + [0.0, 0.0, 0.1 * np.linalg.norm(jump)], target) == pytest.approx(0.1)
    assert fddp.foot_rpe([0.0, 0.0, 0.0], [0.0, 0.0, 0.25]) == np.inf  # the in-place target


@pytest.mark.parametrize("target, message", [
    ((0.1, 0.2), "shape"),
    ((0.1, np.nan, 0.3), "non-finite"),
    ("far", "numeric"),
    ((0.0, 0.0, -0.5), "below the start"),
])
def test_malformed_target_is_rejected(robot, target, message):
    with pytest.raises(ValueError, match=message):
        fddp.solve(target, robot)




def test_bench_rejects_a_malformed_target_file(tmp_path):
    targets = tmp_path / "targets.csv"
    targets.write_text("x,y,z\n0.2,0.0,0.3\n0.0,0.0,-0.5\n")
    with pytest.raises(ValueError, match="target #1"):
        load_bench("fddp").select_targets(str(targets))


def test_bench_runs_and_resumes(tmp_path):
    bench = load_bench("fddp")
    targets = tmp_path / "targets.csv"
    targets.write_text("x,y,z\n0.2,0.0,0.3\n-0.1,0.1,0.35\n")
    out = tmp_path / "out"
    argv = ["--targets", str(targets), "--out", str(out), "--max-iterations", "2"]
    bench.main(argv)
    rows = bench.read_rows(out / "targets.csv")
    assert sorted(int(row["index"]) for row in rows) == [0, 1]
    bench.main(argv)  # resumed: nothing left to do
    assert len(bench.read_rows(out / "targets.csv")) == 2
    assert "front RPE" in (out / "report.md").read_text()
    with pytest.raises(SystemExit):
        bench.main(argv[:-1] + ["3"])  # other settings than the run being resumed
