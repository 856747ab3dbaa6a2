"""E2E evaluation (issue 9): the same policy jumped in MJX and in MuJoCo C (the same control logic,
two physics engines), the RPE and masks of GRL, and ``eval.py``'s E2E path (CSV, summary, report).

A freshly initialised TD3 actor acts (the check is the engines' agreement, not the policy's skill).
"""

import argparse
import json
import os

import jax
import numpy as np
import pytest

from jumpjax.agents import td3
from jumpjax.e2e import config as e2e_config, evaluate
from jumpjax.e2e.run import E2ERunDir, is_e2e_run
from jumpjax.runs import checkpoint

pytestmark = pytest.mark.cpu_seconds(100)  # scheduling only (conftest.py)

TARGETS = np.array([[0.1, 0.0, 0.25], [-0.05, 0.05, 0.3]])


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """An E2E run directory whose one checkpoint (step 0) holds a fresh actor."""
    cfg = e2e_config.make_config("e2e_tiny")
    path = str(tmp_path_factory.mktemp("e2e_eval") / "run")
    run = E2ERunDir.create(path, cfg, [0], {})
    with jax.enable_x64(False):  # the actor alone (the whole agent's init compiles for 12 s in the suite)
        actor = td3.init_actor(jax.random.PRNGKey(1), cfg.td3, 25, 3)
    checkpoint.save(run.checkpoint_dir(0), 0, dict(agent=dict(actor_params=jax.device_get(actor))), set())
    return run


@pytest.fixture(scope="module")
def both(run):
    act, actor, step = run.load_actor()
    assert step == 0
    return {engine: evaluate.evaluate(run.cfg, act, actor, TARGETS, engine) for engine in evaluate.ENGINES}


def test_mjx_and_mujoco_c_agree(run, both):
    mjx, c = both["mjx"]["per_target"], both["mujoco"]["per_target"]
    assert mjx["ended"].all() and c["ended"].all()
    for key in ("touchdown", "fall", "timeout"):
        np.testing.assert_array_equal(mjx[key], c[key])
    np.testing.assert_allclose(mjx["c_end"], c["c_end"], atol=0.01)
    np.testing.assert_allclose(mjx["rpe"], c["rpe"], atol=0.02)
    expected = np.linalg.norm(c["c_end"] - TARGETS, axis=1) / np.linalg.norm(TARGETS - run.cfg.sim.c0, axis=1)
    np.testing.assert_allclose(c["rpe"], expected)
    assert both["mjx"]["summary"]["n_targets"] == 2 and both["mjx"]["summary"]["n_front"] == 1


def test_eval_cli_path(run, both, tmp_path):
    assert is_e2e_run(run.path)
    targets = tmp_path / "targets.csv"
    np.savetxt(targets, TARGETS, delimiter=",", header="x,y,z", comments="")
    out = tmp_path / "eval"
    args = argparse.Namespace(run_dir=run.path, targets=str(targets), all_agents=False, agent=0, all=False, step=None,
                              engine="mujoco", accurate=False, sim=[], out=str(out), oracle=False, video=0,
                              baseline=None, workers=2)
    assert evaluate.evaluate_run(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert [s["engine"] for s in summary] == ["mujoco"] and summary[0]["n_targets"] == 2
    rows = (out / "targets_step0_agent000_mujoco.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[0].startswith("target_x,target_y,target_z,rpe")
    # two worker processes, one target each, land exactly where the one-process run did
    header = rows[0].split(",")
    one = both["mujoco"]["per_target"]
    for row, rpe, c_end in zip(rows[1:], one["rpe"], one["c_end"]):
        values = dict(zip(header, row.split(",")))
        assert float(values["rpe"]) == pytest.approx(rpe, rel=1e-7)
        assert [float(values[f"c_end_{a}"]) for a in "xyz"] == pytest.approx(list(c_end), rel=1e-7)
    assert "| 0 | 0 | mujoco |" in (out / "report.md").read_text()
    bad = argparse.Namespace(**{**vars(args), "step": 5})
    assert evaluate.evaluate_run(bad) == 2
    with pytest.raises(ValueError, match="targets must have shape"):
        evaluate.evaluate(run.cfg, *run.load_actor()[:2], TARGETS[0], "mujoco")


def test_eval_cli_refuses_a_polyak_actor_for_an_e2e_run(run, tmp_path, capsys):
    """--actor picks one of a GRL checkpoint's two actors; an E2E run gets a clear error, not its online actor."""
    import eval as eval_cli

    assert eval_cli.main([run.path, "--actor", "polyak", "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    assert "is an E2E run" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def _fake_run(path, config, rows):
    os.makedirs(path / "agent_000")
    (path / "config.json").write_text(json.dumps(config))
    keys = list(rows[0])
    lines = [",".join(keys)] + [",".join(str(r[k]) for k in keys) for r in rows]
    (path / "agent_000" / "metrics.csv").write_text("\n".join(lines) + "\n")


def test_comparison_table_and_figure(tmp_path):
    from jumpjax.e2e import compare

    ev = lambda n, f, b: dict(eval_n_feasible=n, eval_front_mean_rpe=f, eval_back_mean_rpe=b)
    _fake_run(tmp_path / "grl", {"train": {"episodes": 2000}},
              [dict(episodes=1000, wall_s=10.0, reward=1, **ev(100, 40.0, 45.0)),
               dict(episodes=1500, wall_s=15.0, reward=1, **{k: "" for k in ev(0, 0, 0)}),
               dict(episodes=2000, wall_s=20.0, reward=2, **ev(250, 20.5, 25.25))])
    _fake_run(tmp_path / "ppo", {"method": "e2e", "train": {"algo": "ppo"}},
              [dict(env_steps=5000, wall_s=3.0, episodes=40, **ev(0, 150.0, 160.0)),
               dict(env_steps=10000, wall_s=6.5, episodes=90, **ev(2, 120.0, 130.0))])
    grl, ppo = compare.load_curve(str(tmp_path / "grl")), compare.load_curve(str(tmp_path / "ppo"))
    assert (grl["label"], ppo["label"]) == ("GRL", "E2E-PPO")
    np.testing.assert_array_equal(grl["env_steps"], [1000, 2000])  # one decision per GRL episode; eval rows only
    np.testing.assert_array_equal(ppo["episodes"], [40, 90])
    table = compare.markdown([grl, ppo], "CPU")
    assert "| GRL | 2,000 | 2,000 | 20 | 250 | 20.5 | 25.2 |" in table
    assert "| E2E-PPO | 10,000 | 90 | 6 | 2 | 120.0 | 130.0 |" in table and table.startswith("Device: CPU")
    assert os.path.getsize(compare.figure([grl, ppo], str(tmp_path / "out" / "c.png"))) > 10_000
    _fake_run(tmp_path / "none", {"train": {}}, [dict(episodes=1, wall_s=1.0, eval_n_feasible="")])
    with pytest.raises(ValueError, match="no evaluation rows"):
        compare.load_curve(str(tmp_path / "none"))


def test_comparison_reads_checkpoint_evaluations_of_eval_all(tmp_path):
    """RUN:SUMMARY takes the metrics from eval.py --all and each step's clock from metrics.csv."""
    from jumpjax.e2e import compare

    _fake_run(tmp_path / "td3", {"method": "e2e", "train": {"algo": "td3"}},
              [dict(env_steps=5000, wall_s=3.0, episodes=40, eval_n_feasible=""),
               dict(env_steps=10000, wall_s=6.5, episodes=90, eval_n_feasible="")])
    summary = [dict(step=10000, agent=0, front_mean_rpe=80.0, back_mean_rpe=90.5, n_feasible=3),
               dict(step=10000, agent=1, front_mean_rpe=1.0, back_mean_rpe=1.0, n_feasible=700),
               dict(step=5000, agent=0, front_mean_rpe=150.0, back_mean_rpe=160.0, n_feasible=0)]
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    curve = compare.load_curve(str(tmp_path / "td3"), evals=str(tmp_path / "summary.json"))
    np.testing.assert_array_equal(curve["env_steps"], [5000, 10000])  # sorted by step, agent 0 only
    np.testing.assert_array_equal(curve["eval_n_feasible"], [0, 3])
    np.testing.assert_array_equal(curve["wall_s"], [3.0, 6.5])
    np.testing.assert_array_equal(curve["episodes"], [40, 90])
    assert "| E2E-TD3 | 10,000 | 90 | 6 | 3 | 80.0 | 90.5 |" in compare.markdown([curve])
    (tmp_path / "other.json").write_text(json.dumps([dict(summary[0], step=7000)]))
    with pytest.raises(ValueError, match=r"no row .* step\(s\) \[7000\]"):
        compare.load_curve(str(tmp_path / "td3"), evals=str(tmp_path / "other.json"))


def test_comparison_reads_grl_reports_and_one_engine(tmp_path):
    """eval.py --all writes GRL's summary.json as a report with nested summaries, and with
    --engine both a row per engine: the curve takes agent 0's MJX rows, one per step."""
    from jumpjax.e2e import compare

    _fake_run(tmp_path / "grl", {"train": {"episodes": 2000}},
              [dict(episodes=1000, wall_s=10.0, eval_n_feasible=""), dict(episodes=2000, wall_s=20.0, eval_n_feasible="")])
    metrics = lambda n, f, b: dict(front_mean_rpe=f, back_mean_rpe=b, n_feasible=n)
    report = dict(run_dir="x", evaluations=[
        dict(step=2000, agent=0, engine="mujoco", summary=metrics(9, 9.0, 9.0)),
        dict(step=2000, agent=0, engine="mjx", summary=metrics(250, 20.5, 25.25)),
        dict(step=1000, agent=0, engine="mjx", summary=metrics(100, 40.0, 45.0))])
    (tmp_path / "report.json").write_text(json.dumps(report))
    curve = compare.load_curve(str(tmp_path / "grl"), evals=str(tmp_path / "report.json"))
    np.testing.assert_array_equal(curve["env_steps"], [1000, 2000])
    np.testing.assert_array_equal(curve["eval_n_feasible"], [100, 250])
    np.testing.assert_array_equal(curve["wall_s"], [10.0, 20.0])
    (tmp_path / "c_only.json").write_text(json.dumps([dict(step=1000, agent=0, engine="mujoco", **metrics(7, 1.0, 2.0))]))
    np.testing.assert_array_equal(
        compare.load_curve(str(tmp_path / "grl"), evals=str(tmp_path / "c_only.json"))["eval_n_feasible"], [7])
    (tmp_path / "bad.json").write_text(json.dumps({"step": 1}))
    with pytest.raises(ValueError, match="not the summary.json"):
        compare.load_curve(str(tmp_path / "grl"), evals=str(tmp_path / "bad.json"))
