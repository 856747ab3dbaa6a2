"""eval.py and its library on one tiny trained run: the inference API is the trainer's policy,
the outputs have the right rows and keys, MJX and MuJoCo C both run, bad inputs exit with 2,
--all draws the learning curve, and the paper's published summary is recomputed."""

import csv
import json

import jax
import numpy as np
import pytest

import eval as eval_cli
from jumpjax.evaluation import evaluate, paper_results
from jumpjax.task import metrics
from jumpjax.jump import model, planner
from jumpjax.robot import kinematics
from jumpjax.grl.experiment import Experiment
from jumpjax.evaluation.policy import Policy
from jumpjax.runs.run_config import make_config
from jumpjax.task.targets import load_targets

pytestmark = pytest.mark.cpu_seconds(90)  # scheduling only (conftest.py)

TARGETS = "random:6:0"  # one small batch shape, compiled once for every MJX evaluation here


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A tiny run with checkpoints at 48 and 96 episodes."""
    run_dir = str(tmp_path_factory.mktemp("eval") / "run")
    experiment = Experiment.create(make_config("tiny"), run_dir, [0], [{}])
    experiment.train(progress=False, stop_after=96)  # the tiny preset's program (shared with other tests)
    return experiment


def _read_csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def _numpy_actor(params, obs):
    """The actor written out: 6 -> L -> 2L -> L -> 5, ReLU, tanh (reference TD3 actor)."""
    x = np.asarray(obs, dtype=np.float64)
    layers = params["params"]
    for i in range(4):
        x = x @ np.asarray(layers[f"Dense_{i}"]["kernel"], np.float64) + np.asarray(layers[f"Dense_{i}"]["bias"], np.float64)
        x = np.maximum(x, 0.0) if i < 3 else np.tanh(x)
    return x


def test_policy_act_is_the_trained_actor_on_c0_and_target(run):
    targets = load_targets(TARGETS)
    cfg = run.cfg
    assert not cfg.train.normalize_obs  # the observation is the raw (c0, c_tg)
    params = jax.tree.map(lambda x: np.asarray(x[0]), run.state.agent.actor_params)  # the trainer's final actor
    obs = np.concatenate([np.broadcast_to(cfg.sim.c0, targets.shape), targets], axis=1)
    expected = _numpy_actor(params, obs)
    policy = Policy.load(run.run_dir)
    assert policy.step == 96 and policy.agent == 0
    batch = np.asarray(policy.act(targets))
    np.testing.assert_allclose(batch, expected, atol=1e-5)
    np.testing.assert_allclose(np.asarray(policy.act(targets[2])), expected[2], atol=1e-5)
    assert np.all(np.abs(batch) <= 1.0)
    earlier = np.asarray(Policy.load(run.run_dir, step=48).act(targets))
    assert not np.allclose(earlier, batch)  # the step is honoured: 48 episodes of learning changed the actor


def test_polyak_actor_is_the_checkpoints_target_actor(run):
    """--actor polyak loads TD3's target actor (the online actor's moving average), not the online one."""
    targets = load_targets(TARGETS)
    cfg = run.cfg
    obs = np.concatenate([np.broadcast_to(cfg.sim.c0, targets.shape), targets], axis=1)
    target_actor = jax.tree.map(lambda x: np.asarray(x[0]), run.state.agent.target_actor_params)
    policy = Policy.load(run.run_dir, actor="polyak")
    assert (policy.step, policy.actor) == (96, "polyak")
    np.testing.assert_allclose(np.asarray(policy.act(targets)), _numpy_actor(target_actor, obs), atol=1e-5)
    online = np.asarray(Policy.load(run.run_dir).act(targets))
    assert np.abs(online - np.asarray(policy.act(targets))).max() > 1e-3  # a different actor, not a copy
    with pytest.raises(ValueError, match="unknown actor 'target'.*'online', 'polyak'"):
        Policy.load(run.run_dir, actor="target")


def test_eval_cli_actor_polyak_tags_its_files_and_report(run, tmp_path, capsys):
    out = tmp_path / "polyak"
    # MuJoCo C: no MJX rollout to compile here (test_eval_writes_csv_json_markdown_for_both_engines compiles it)
    assert eval_cli.main([run.run_dir, "--actor", "polyak", "--engine", "mujoco", "--targets", TARGETS,
                          "--out", str(out), "--no-progress"]) == 0
    assert "agent 0 (polyak actor)" in capsys.readouterr().out
    rows = _read_csv(out / "targets_ep96_agent000_polyak_mujoco.csv")
    expected = np.asarray(Policy.load(run.run_dir, actor="polyak").act(load_targets(TARGETS)))
    names = [f"action_{name}" for name in planner.ACTION_NAMES]
    np.testing.assert_allclose([[float(r[n]) for n in names] for r in rows], expected, atol=1e-6)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["actors"] == ["polyak"] and "Actor: polyak" in (out / "report.md").read_text()
    with pytest.raises(SystemExit) as exc:
        eval_cli.parse_args(["--baseline", "fddp", "--actor", "polyak"])
    assert exc.value.code == 2
    from jumpjax.runs.run_dir import ACTORS  # the CLI offers exactly the actors a checkpoint holds

    assert [eval_cli.parse_args([run.run_dir, "--actor", name]).actor for name in ACTORS] == list(ACTORS)
    with pytest.raises(SystemExit):
        eval_cli.parse_args([run.run_dir, "--actor", "target"])


def test_policy_loads_in_a_fresh_process_without_x64_or_a_simulator(run):
    """Inference reads only the actor: no 64-bit JAX, no MuJoCo model, no mjx.put_model."""
    import subprocess
    import sys

    code = (
        "import sys, jax, numpy as np\n"
        "from mujoco import mjx\n"
        "from jumpjax.evaluation.policy import Policy\n"
        "from jumpjax.jump import model\n"
        "puts = []\n"
        "mjx.put_model = lambda *a, **k: puts.append(1)\n"
        f"p = Policy.load({run.run_dir!r})\n"
        "a = np.asarray(p.act(np.array([[0.2, 0.1, 0.3], [-0.1, 0.2, 0.4]])))\n"
        "assert not jax.config.jax_enable_x64\n"
        "assert model.load.cache_info().currsize == 0 and not puts, 'a simulator was built'\n"
        "print(repr(a.tolist()))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    actions = np.array(eval(out.stdout.strip().splitlines()[-1]))
    params = jax.tree.map(lambda x: np.asarray(x[0]), run.state.agent.actor_params)
    c0 = np.asarray(run.cfg.sim.c0)
    targets = np.array([[0.2, 0.1, 0.3], [-0.1, 0.2, 0.4]])
    np.testing.assert_allclose(actions, _numpy_actor(params, np.hstack([np.tile(c0, (2, 1)), targets])), atol=1e-5)


def test_plan_is_the_episodes_reference(run):
    policy = Policy.load(run.run_dir)
    target = np.array([0.3, -0.1, 0.35])
    out = policy.plan(target)
    t_th = out["physical"][0]
    np.testing.assert_allclose(out["physical"], planner.action_to_physical(np, out["action"].astype(float)))
    assert out["t"][0] == 0.0 and out["t"][-1] <= t_th < out["t"][-1] + 1e-3
    np.testing.assert_allclose(np.diff(out["t"]), 1e-3, atol=1e-12)
    c0 = np.asarray(run.cfg.sim.c0)
    plan = planner.make_plan(np, out["action"].astype(float), target, c0)
    np.testing.assert_allclose(out["c_lo"], plan.c_lo)
    np.testing.assert_allclose(out["cd_lo"], plan.cd_lo)
    np.testing.assert_allclose(out["com"][0], c0)
    np.testing.assert_allclose(out["com_velocity"][0], 0.0, atol=1e-12)  # P1 = P0: the thrust starts at rest
    pos, vel = planner.bezier(np, plan, out["t"][-1])
    np.testing.assert_allclose(out["com"][-1], pos)
    np.testing.assert_allclose(out["com_velocity"][-1], vel)
    # the joint reference puts the foot at the origin under the CoM reference (the reference's IK,
    # which stops at |J^T e| < 1e-6: a residual of some micrometres)
    geo = model.load(run.cfg.sim).geometry
    reached = ~out["ik_clipped"]
    assert reached.sum() > len(reached) // 2
    foot = np.array([kinematics.foot_position(np, geo, q) for q in out["q"][reached]])
    np.testing.assert_allclose(foot, -out["com"][reached], atol=2e-5)


def test_eval_writes_csv_json_markdown_for_both_engines(run, tmp_path):
    out = tmp_path / "out"
    assert eval_cli.main([run.run_dir, "--targets", TARGETS, "--engine", "both", "--out", str(out), "--no-progress"]) == 0
    rows = {engine: _read_csv(out / f"targets_ep96_agent000_{engine}.csv") for engine in ("mjx", "mujoco")}
    targets = load_targets(TARGETS)
    for engine, table in rows.items():
        assert len(table) == 6
        column = lambda name: np.array([float(r[name]) for r in table])
        got = np.column_stack([column(f"target_{a}") for a in "xyz"])
        np.testing.assert_array_equal(got, targets)
        c_end = np.column_stack([column(f"c_end_{a}") for a in "xyz"])
        np.testing.assert_allclose(column("rpe"), metrics.rpe(c_end, targets), rtol=1e-12)
        assert {"costs_ballistic", "physical_T_th", "reward", "touchdown", "aborted"} <= set(table[0])
    # the same actions and plans: the ballistic abort decision cannot differ between the engines
    assert [r["action_r"] for r in rows["mjx"]] == [r["action_r"] for r in rows["mujoco"]]
    assert [r["aborted"] for r in rows["mjx"]] == [r["aborted"] for r in rows["mujoco"]]
    summary = json.loads((out / "summary.json").read_text())
    assert [(e["step"], e["engine"]) for e in summary["evaluations"]] == [(96, "mjx"), (96, "mujoco")]
    keys = {"front_mean_rpe", "back_mean_rpe", "mean_rpe", "median_rpe", "n_feasible", "t_th_median",
            "theta_median_deg", "r_at_upper_fraction", "theta_v_median_deg", "r_v_median", "reward_mean",
            "n_zero_reward", "n_touchdown", "n_targets"}
    assert keys <= set(summary["evaluations"][0]["summary"])
    assert summary["evaluations"][0]["summary"]["n_targets"] == 6
    assert len(summary["engines"]) == 1
    report = (out / "report.md").read_text()
    assert "MJX and MuJoCo C: checkpoint 96" in report
    if evaluate.paper_checkpoints():
        assert summary["evaluations"][0]["paper_episodes"] == 12_000
        assert "| 96 / 12000 | 0 | MJX |" in report


def test_all_draws_the_learning_curve(run, tmp_path):
    out = tmp_path / "all"
    assert eval_cli.main([run.run_dir, "--all", "--targets", TARGETS, "--out", str(out), "--no-progress"]) == 0
    assert (out / "learning_curve_mjx.png").stat().st_size > 10_000
    summary = json.loads((out / "summary.json").read_text())
    assert [e["step"] for e in summary["evaluations"]] == [48, 96]
    assert not (out / "feasibility_agent_000.png").exists()  # the map needs the 726-target grid


@pytest.mark.parametrize("make_args, message", [
    (lambda run, bad: [run.run_dir, "--targets", bad], "expected 3 values"),
    (lambda run, bad: [run.run_dir + "-missing"], "not found"),
    (lambda run, bad: [run.run_dir, "--step", "7"], "no checkpoint at step 7"),
    (lambda run, bad: [run.run_dir, "--agent", "3"], "has 1 agent"),
])
def test_bad_inputs_exit_with_2(run, tmp_path, capsys, make_args, message):
    bad = tmp_path / "targets.csv"
    bad.write_text("x,y,z\n0.1,0.2,0.3\n0.1,0.2\n")
    assert eval_cli.main(make_args(run, str(bad)) + ["--out", str(tmp_path / "out")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_summaries_and_oracle_gap_on_a_synthetic_result(tmp_path):
    grid = np.array([[0.3, 0.0, 0.3], [-0.3, 0.0, 0.3], [0.0, 0.3, 0.4]])
    policy_rpe, oracle_rpe = np.array([0.5, 0.2, 0.05]), np.array([0.12, 0.08, 0.04])
    c0 = np.asarray(make_config("tiny").sim.c0)
    c_end = grid + policy_rpe[:, None] * np.linalg.norm(grid - c0, axis=1, keepdims=True) * np.array([0.0, 0.0, 1.0])
    physical = planner.action_to_physical(np, np.zeros((3, 5)))
    summary = evaluate.summarize_jumps(grid, c_end, physical, np.array([0.0, 10.0, 20.0]), c0)
    assert (summary["n_zero_reward"], summary["reward_mean"]) == (1, 10.0)
    assert summary["t_th_median"] == pytest.approx(0.6) and summary["front_mean_rpe"] == pytest.approx(27.5)
    per_target = dict(target=grid, rpe=metrics.rpe(c_end, grid, c0))
    result = dict(step=96, agent=0, engine="mjx", seconds=1.0, per_target=per_target, summary=summary)
    oracle_result = dict(summary=metrics.summarize(oracle_rpe, grid), seconds=2.0, compile_s=1.0, device="cpu", budget=16)
    report = evaluate.build_report("run", "file", [result], oracle_result)
    gap = report["oracle"]["gaps"][0]
    assert gap["front_mean_rpe"] == pytest.approx(100 * (0.5 + 0.05) / 2 - 100 * (0.12 + 0.04) / 2)
    assert gap["back_mean_rpe"] == pytest.approx(100 * (0.2 + 0.05) / 2 - 100 * (0.08 + 0.04) / 2)
    assert gap["n_feasible"] == 1 - 2
    text = evaluate.write_markdown(report, tmp_path / "report.md").read_text()
    assert "Policy minus oracle" in text and "| 96 | 0 | MJX | +" in text


def test_paper_summary_recomputes_the_published_numbers():
    if not evaluate.paper_checkpoints():
        pytest.skip(f"paper results not found in {paper_results.paper_results_dir()}")
    assert evaluate.paper_checkpoints() == [12_000, 25_000, 50_000, 75_000, 100_000]
    s = evaluate.paper_summary(100_000)
    assert s["front_mean_rpe"] == pytest.approx(16.99, abs=0.005)
    assert s["back_mean_rpe"] == pytest.approx(19.25, abs=0.005)
    assert (s["n_feasible"], s["n_zero_reward"], s["n_targets"]) == (316, 188, 726)
    assert s["reward_mean"] == pytest.approx(294, abs=0.5)
    assert s["t_th_median"] == pytest.approx(0.54, abs=0.005)
    assert evaluate.nearest(96, evaluate.paper_checkpoints()) == 12_000
    assert evaluate.nearest(40_000, evaluate.paper_checkpoints()) == 50_000
