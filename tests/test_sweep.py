"""bench/sweep.py: the study's grouping into programs, and the summariser recomputing a hand-made
table from fake run directories (numbers written by the test, statistics computed here)."""

import json
import os
import re

import numpy as np
import pytest

from jumpjax.runs import run_config
from jumpjax.runs.run_config import make_config
from jumpjax.runs.run_dir import Agent, RunDir

from conftest import load_bench

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


sweep = load_bench("sweep")

# per agent: front, back, feasible on the grid, then on the random targets
REFERENCE = dict(grid=[(18.8, 16.8, 327), (20.1, 15.2, 301), (23.7, 19.0, 290)],
                 random=[(17.0, 18.0, 250), (19.5, 16.5, 240), (22.0, 20.5, 231)])
LR = dict(grid=[(15.0, 14.0, 350), (16.5, 13.1, 362), (14.2, 15.5, 371)],
          random=[(14.0, 15.0, 280), (15.5, 14.5, 275), (16.0, 13.0, 290)])
TWIN = dict(grid=[(30.0, 25.0, 200), (28.0, 27.5, 210)])


def _write_program(path, cfg, cells, numbers, wall_s, random_spec="random:500:1"):
    """A finished run dir as bench/sweep.py leaves it: config.json, result.json, eval_random.json, study.json."""
    agents = [Agent(seed, traced) for _, traced in cells for seed in range(len(numbers[0]["grid"]))]
    RunDir.create(str(path), cfg, agents, dict(device="Fake GPU"))
    ev = {k: [] for k in sweep.METRICS}
    rv = {k: [] for k in sweep.METRICS}
    for cell in numbers:
        for (f, b, n) in cell["grid"]:
            ev["front_mean_rpe"].append(f), ev["back_mean_rpe"].append(b), ev["n_feasible"].append(n)
        for (f, b, n) in cell.get("random", []):
            rv["front_mean_rpe"].append(f), rv["back_mean_rpe"].append(b), rv["n_feasible"].append(n)
    with open(path / "result.json", "w") as f:
        json.dump(dict(episodes=cfg.train.episodes, compile_s=55.0, train_s=150.0, episodes_per_s=1.0, eval=ev), f)
    if rv["n_feasible"]:
        with open(path / "eval_random.json", "w") as f:
            json.dump(dict(targets=random_spec, seconds=3.0, eval=rv), f)
    with open(path / "study.json", "w") as f:
        json.dump(dict(cells=[dict(name=n, traced=t) for n, t in cells], status="done", wall_s=wall_s), f)


def _expected(values):
    values = np.asarray(values, float)
    return values.mean(), values.std(ddof=1)


def _table(text):
    """cell name -> list of the row's cells, from the markdown table."""
    rows = {}
    for line in text.splitlines():
        if line.startswith("| ") and not line.startswith("| cell"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows[cells[0]] = cells
    return rows


def test_summariser_recomputes_a_hand_made_two_cell_table(tmp_path, capsys):
    study = tmp_path / "study"
    study.mkdir()
    cfg = make_config("tiny")
    _write_program(study / "reference+lr3e-4", cfg, [("reference", {}), ("lr3e-4", {"td3.lr": 3e-4})],
                   [REFERENCE, LR], wall_s=312.4)
    assert sweep.main(["summarise", str(study), "--out", str(tmp_path / "table.md")]) == 0
    text = capsys.readouterr().out
    assert (tmp_path / "table.md").read_text() == text
    rows = _table(text)
    assert set(rows) == {"reference", "lr3e-4"}
    for name, numbers in (("reference", REFERENCE), ("lr3e-4", LR)):
        row = rows[name]
        assert row[1] == "3" and row[2] == str(cfg.train.episodes)
        for offset, source in ((3, "grid"), (6, "random")):
            for k, digits in enumerate((1, 1, 0)):
                mean, sd = _expected([agent[k] for agent in numbers[source]])
                assert row[offset + k] == f"{mean:.{digits}f} ± {sd:.{digits}f}", (name, source, k, row)
        assert row[-4:] == ["55", "150", "312 (2 cells)", "done"]
    # the numbers behind the table, unrounded
    collected = {r["cell"]: r for r in sweep.collect(str(study))}
    mean, sd = _expected([a[0] for a in LR["grid"]])
    np.testing.assert_allclose(collected["lr3e-4"]["grid_front_mean_rpe"], (mean, sd), rtol=1e-12)
    assert "random:500:1" in text and "Fake GPU" in text


def test_summariser_rows_per_program_single_seed_and_unfinished(tmp_path):
    study = tmp_path / "study"
    study.mkdir()
    _write_program(study / "twin", make_config("tiny", ["td3.critic=twin"]), [("twin", {})], [TWIN], wall_s=99.0)
    _write_program(study / "width128", make_config("tiny", ["td3.hidden=128"]), [("width128", {})],
                   [dict(grid=[(40.0, 41.0, 100)])], wall_s=50.0)
    (study / "layernorm").mkdir()  # a program the deadline left out
    (study / "layernorm" / "study.json").write_text(json.dumps(dict(cells=[dict(name="layernorm", traced={})],
                                                                     status="not started")))
    rows = _table(sweep.summarise(str(study)))
    mean, sd = _expected([a[1] for a in TWIN["grid"]])
    assert rows["twin"][4] == f"{mean:.1f} ± {sd:.1f}" and rows["twin"][6] == "–"  # no random evaluation
    assert rows["width128"][3] == "40.0"  # one seed: no SD
    assert rows["layernorm"][-1] == "not started" and rows["layernorm"][1] == "0"


def _write_mujoco_c(path, per_agent, steps=(100,)):
    """eval_mujoco/summary.json as ``eval.py RUN --all-agents --engine mujoco`` writes it: one entry
    per (step, agent); an earlier step's numbers are 1000 % (they must not be read)."""
    evaluations = []
    for step in steps:
        for agent, (f, b, n) in per_agent.items():
            late = step == max(steps)
            evaluations.append(dict(step=step, agent=agent, engine="mujoco", seconds=1.0, summary=dict(
                front_mean_rpe=f if late else 1000.0, back_mean_rpe=b if late else 1000.0, n_feasible=n if late else 0)))
    (path / "eval_mujoco").mkdir()
    (path / "eval_mujoco" / "summary.json").write_text(json.dumps(dict(targets="grid", n_targets=726, evaluations=evaluations)))


def test_summariser_adds_the_mujoco_c_columns_of_the_agents_evaluated(tmp_path):
    """A program's MuJoCo C evaluation (bench/gpu_sweep.sh's MUJOCO_C=1) adds its own three columns,
    mean ± SD over each cell's agents at their latest step; a cell the deadline cut says how many
    seeds it covers, and a program without one shows '–'."""
    study = tmp_path / "study"
    study.mkdir()
    cfg = make_config("tiny")
    _write_program(study / "reference+lr3e-4", cfg, [("reference", {}), ("lr3e-4", {"td3.lr": 3e-4})],
                   [REFERENCE, LR], wall_s=312.4)
    c_reference = [(19.0, 17.0, 320), (21.0, 15.5, 300), (23.0, 18.5, 295)]  # agents 0-2
    c_lr = [(15.5, 14.2, 349), (16.0, 13.0, 360)]  # agents 3-4; agent 5 was not reached
    _write_mujoco_c(study / "reference+lr3e-4", dict(enumerate(c_reference + c_lr)), steps=(48, 100))
    _write_program(study / "twin", make_config("tiny", ["td3.critic=twin"]), [("twin", {})], [TWIN], wall_s=99.0)
    text = sweep.summarise(str(study))
    header = next(line for line in text.splitlines() if line.startswith("| cell"))
    assert "front % (grid, MuJoCo C)" in header and "≤ 10 % (grid, MuJoCo C)" in header
    rows = _table(text)
    for name, numbers in (("reference", c_reference), ("lr3e-4", c_lr)):
        for k, digits in enumerate((1, 1, 0)):
            mean, sd = _expected([agent[k] for agent in numbers])
            assert rows[name][9 + k].startswith(f"{mean:.{digits}f} ± {sd:.{digits}f}"), (name, k, rows[name])
        mean, sd = _expected([a[0] for a in (REFERENCE if name == "reference" else LR)["grid"]])
        assert rows[name][3] == f"{mean:.1f} ± {sd:.1f}"  # the run's own grid columns are unchanged
    assert rows["lr3e-4"][11].endswith("(2 of 3 seeds)") and "seeds)" not in rows["reference"][11]
    assert rows["twin"][9:12] == ["–", "–", "–"] and rows["twin"][-1] == "done"
    collected = {r["cell"]: r for r in sweep.collect(str(study))}
    assert collected["lr3e-4"]["mujoco_front_mean_rpe_values"] == [15.5, 16.0]
    # without any MuJoCo C evaluation the table keeps its columns
    (study / "reference+lr3e-4" / "eval_mujoco" / "summary.json").unlink()
    assert "MuJoCo C" not in sweep.summarise(str(study))


def test_summariser_reads_a_plain_train_py_run_dir(tmp_path):
    """A run of train.py --sweep (no study.json): one cell per distinct agent overrides."""
    run = tmp_path / "plain"
    cfg = make_config("tiny")
    RunDir.create(str(run), cfg, [Agent(0, {}), Agent(1, {}), Agent(0, {"td3.tau": 0.01}), Agent(1, {"td3.tau": 0.01})], {})
    (run / "result.json").write_text(json.dumps(dict(episodes=144, compile_s=1.0, train_s=2.0, eval=dict(
        front_mean_rpe=[10.0, 12.0, 30.0, 34.0], back_mean_rpe=[1.0, 2.0, 3.0, 4.0], n_feasible=[5, 7, 9, 13]))))
    rows = {r["cell"]: r for r in sweep.collect(str(run))}
    assert set(rows) == {"plain", 'plain {"td3.tau": 0.01}'}
    np.testing.assert_allclose(rows["plain"]["grid_front_mean_rpe"], (11.0, np.sqrt(2.0)))
    np.testing.assert_allclose(rows['plain {"td3.tau": 0.01}']["grid_n_feasible"], (11.0, np.sqrt(8.0)))


def test_cells_group_into_programs_by_their_static_overrides():
    groups = sweep.programs(sweep.find_cells("reference,twin,lr3e-4,noise_decay,layernorm"))
    assert [g["name"] for g in groups] == ["reference+lr3e-4+noise_decay", "twin", "layernorm"]
    assert groups[0]["static"] == {} and groups[0]["cells"][1] == ("lr3e-4", {"td3.lr": 3e-4})
    assert groups[1]["static"] == {"td3.critic": "twin"} and groups[2]["static"] == {"td3.critic_layernorm": True}
    assert sweep.is_traced("td3.lr") and sweep.is_traced("sim.kp") and sweep.is_traced("train.updates_per_episode")
    assert not sweep.is_traced("train.batch_jumps") and not sweep.is_traced("td3.critic")
    # the update ratio is traced, so its cells share the reference's program
    assert [g["name"] for g in sweep.programs(sweep.find_cells("reference,updates2,updates4,slots1000"))] == [
        "reference+updates2+updates4", "slots1000"]
    assert sweep.RUN == run_config.RUN
    # the study's layernorm_noise_decay cell is the best preset on top of fast
    assert run_config.PRESETS["best"] == {**run_config.FAST_SIM, **dict(
        (c.name, c.overrides) for c in sweep.STUDY)["layernorm_noise_decay"]}
    # each layernorm_noise_decay_* cell is best plus exactly the one change its name says
    cells = dict((c.name, c.overrides) for c in sweep.STUDY)
    best = cells["layernorm_noise_decay"]
    changes = {"slots1000": {"train.batch_jumps": 1000}, "slots250": {"train.batch_jumps": 250},
               "closed_form": {"sim.ik": "closed_form"}, "repeat1": {"train.target_repeat": 1},
               "updates2": {"train.updates_per_episode": 2.0}, "accurate": cells["accurate"],
               "lr_decay": {"td3.lr_final_scale": 0.1, "td3.lr_decay": sweep.RUN}, "batch1024": {"td3.batch_size": 1024},
               "twin": {"td3.critic": "twin"}, "newton2": {"sim.solver_iterations": 2},
               "newton1": {"sim.solver_iterations": 1},
               "cylinder": {"train.target_r_max": 0.78, "train.target_z_range": (0.25, 0.6)}}
    assert sorted(n for n in cells if n.startswith("layernorm_noise_decay_")) == sorted(
        f"layernorm_noise_decay_{k}" for k in changes)
    for suffix, change in changes.items():
        assert cells[f"layernorm_noise_decay_{suffix}"] == {**best, **change}, suffix
    from jumpjax.jump.config import ACCURATE_SOLVER
    assert cells["accurate"] == {f"sim.{k}": v for k, v in ACCURATE_SOLVER.items()}
    # every cell's overrides are valid config fields
    for cell in sweep.STUDY:
        cfg = make_config("tiny", sweep._override_strings({k: 1.0 if v == sweep.RUN else v for k, v in cell.overrides.items()}))
        static, _ = sweep.split(cell)
        for key, value in static.items():  # the static overrides reach the config as given
            section, name = key.split(".")
            assert getattr(getattr(cfg, section), name) == value, (cell.name, key)


def test_run_horizons_of_traced_cells_resolve_as_make_config_does():
    """A cell's ``run`` becomes what make_config makes of it: episodes for the exploration decay, the
    updates of the cell's own updates_per_episode for the learning-rate decay; numbers stay."""
    base = make_config("fast")
    cell = {"td3.expl_noise_decay": sweep.RUN, "td3.lr_decay": sweep.RUN, "train.updates_per_episode": 2.0}
    assert sweep._resolve_run(cell, base) == {"td3.expl_noise_decay": 98_720.0, "td3.lr_decay": 197_440.0,
                                              "train.updates_per_episode": 2.0}
    assert sweep._resolve_run({"td3.lr_decay": sweep.RUN, "td3.lr": 3e-4}, base) == {"td3.lr_decay": 98_720.0, "td3.lr": 3e-4}
    for overrides in ({"td3.lr_decay": sweep.RUN}, cell):
        made = make_config("fast", sweep._override_strings(overrides)).td3_hparams
        resolved = sweep._resolve_run(overrides, base)
        assert made.lr_decay == resolved["td3.lr_decay"]
    with pytest.raises(ValueError, match="takes no 'run'"):
        sweep._resolve_run({"td3.lr": sweep.RUN}, base)


def test_budgets_and_bad_input():
    assert sweep.budget_config("100k") == ("paper", [], 500)
    assert sweep.budget_config("50k", "fast") == ("fast", ["train.episodes=50000"], 500)
    assert sweep.budget_config("smoke")[0] == "tiny"
    with pytest.raises(ValueError, match="unknown budget"):
        sweep.budget_config("lots")
    for preset in ("quick", "best"):  # their learning settings are not the reference's
        with pytest.raises(ValueError, match=f"the {preset} preset carries best's .* --preset cpu_study on a CPU"):
            sweep.budget_config("12000", preset)
    with pytest.raises(ValueError, match="unknown cells"):
        sweep.find_cells("reference,bogus")
    with pytest.raises(ValueError, match="no run directories"):
        sweep.collect(str(ROOT + "/bench"))
    assert re.search("unknown cells", _cli_error(["run", "--study", "/tmp/x", "--cells", "nope"]))


def _cli_error(argv):
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert sweep.main(argv) == 2
    return err.getvalue()


def test_repeated_cells_report_their_run_to_run_difference(tmp_path):
    study = tmp_path / "study"
    study.mkdir()
    cfg = make_config("tiny", ["td3.critic=twin"])
    again = dict(grid=[(31.5, 24.0, 203), (28.0, 27.5, 190)])
    _write_program(study / "twin-a", cfg, [("twin", {})], [TWIN], wall_s=99.0)
    _write_program(study / "twin-b", cfg, [("twin", {})], [again], wall_s=98.0)
    _write_program(study / "other", make_config("tiny"), [("twin", {})], [again], wall_s=1.0)  # another config
    # seed 1 alone, as in a one-seed run of the same configuration
    RunDir.create(str(study / "twin-seed1"), cfg, [Agent(1, {})], {})
    (study / "twin-seed1" / "result.json").write_text(json.dumps(dict(episodes=144, compile_s=1.0, train_s=2.0, eval=dict(
        front_mean_rpe=[27.0], back_mean_rpe=[27.5], n_feasible=[215]))))
    (study / "twin-seed1" / "study.json").write_text(json.dumps(dict(cells=[dict(name="twin", traced={})], status="done")))
    pairs = sweep.repeats(sweep.collect(str(study)))
    assert [p["run_dirs"] for p in pairs] == [["twin-a", "twin-b"], ["twin-a", "twin-seed1"]]
    for k, metric in enumerate(sweep.METRICS):
        expected = max(abs(a[k] - b[k]) for a, b in zip(TWIN["grid"], again["grid"]))
        assert pairs[0][metric] == pytest.approx(expected)
    assert pairs[1]["seeds"] == [1] and pairs[1]["front_mean_rpe"] == pytest.approx(1.0)  # 28.0 against 27.0
    assert pairs[1]["n_feasible"] == pytest.approx(5.0)
    assert "| twin | no | twin-a (2), twin-b (2) | 2 | 1.50 | 1.00 | 20 |" in sweep.summarise(str(study))


def test_an_unfinished_program_is_refused_or_resumed_with_its_own_spec(tmp_path, monkeypatch):
    """A killed program (config.json, no result.json) stops a new sweep with a clear error; with
    resume it runs again as a resumed child (its spec says so, its log is appended to), and only
    with the cells, seeds and budget it was started with."""
    study = tmp_path / "study"
    cells = sweep.find_cells("reward_scale0.01")
    calls = []

    def fake_child(argv, stdout, **kwargs):
        spec = json.load(open(os.path.join(argv[-1], "study.json")))
        calls.append((argv[-2:], spec["resume"]))
        stdout.write("child ran\n")
        return type("Done", (), {"returncode": 0})()

    monkeypatch.setattr(sweep.subprocess, "run", fake_child)
    assert sweep.run_study(str(study), cells, "12000", 4, "cpu_study")[0]["status"] == "done"
    run_dir = study / "reward_scale0.01"
    assert calls == [(["_train", str(run_dir)], False)]
    RunDir.create(str(run_dir), make_config("tiny"), [Agent(s, {}) for s in range(4)], {})  # what the child writes first
    with pytest.raises(FileExistsError, match="pass --resume"):
        sweep.run_study(str(study), cells, "12000", 4, "cpu_study")
    for seeds, budget in ((2, "12000"), (4, "25k")):
        with pytest.raises(ValueError, match="started with other cells, seeds or budget"):
            sweep.run_study(str(study), cells, budget, seeds, "cpu_study", resume=True)
    with pytest.raises(FileNotFoundError, match="before its first checkpoint"):
        sweep.run_study(str(study), cells, "12000", 4, "cpu_study", resume=True)
    (run_dir / "agent_000" / "checkpoints" / "4000").mkdir(parents=True)
    records = sweep.run_study(str(study), cells, "12000", 4, "cpu_study", resume=True)
    assert records[0]["status"] == "done" and calls[-1] == (["_train", str(run_dir)], True)
    assert (run_dir / "train.log").read_text() == "child ran\nchild ran\n"
    assert "unfinished run; pass --resume" in _cli_error(["run", "--study", str(study), "--cells", "reward_scale0.01",
                                                          "--budget", "12000", "--preset", "cpu_study"])


def test_summariser_adds_a_row_for_the_polyak_actor(tmp_path):
    """With the Polyak actor evaluated (sweep.py's eval_random.json 'eval_polyak', eval.py --actor polyak
    into eval_mujoco_polyak), a cell gets a second row with those numbers; its in-run grid columns are
    '–' (the run evaluates only the online actor), and a program without them gets no such row."""
    study = tmp_path / "study"
    study.mkdir()
    cfg = make_config("tiny")
    path = study / "reference"
    _write_program(path, cfg, [("reference", {})], [REFERENCE], wall_s=100.0)
    polyak_random = [(16.0, 17.5, 260), (18.5, 16.0, 251), (20.0, 19.5, 240)]
    data = json.loads((path / "eval_random.json").read_text())
    data["eval_polyak"] = {m: [agent[k] for agent in polyak_random] for k, m in enumerate(sweep.METRICS)}
    (path / "eval_random.json").write_text(json.dumps(data))
    polyak_c = [(18.0, 16.0, 330), (19.5, 14.0, 311), (22.0, 18.0, 300)]
    _write_mujoco_c(path, dict(enumerate(polyak_c)))
    (path / "eval_mujoco").rename(path / "eval_mujoco_polyak")
    _write_program(study / "twin", make_config("tiny", ["td3.critic=twin"]), [("twin", {})], [TWIN], wall_s=99.0)
    rows = _table(sweep.summarise(str(study)))
    assert set(rows) == {"reference", "reference [polyak actor]", "twin"}
    online, polyak = rows["reference"], rows["reference [polyak actor]"]
    assert polyak[3:6] == ["–", "–", "–"]
    for k, digits in enumerate((1, 1, 0)):
        for row, numbers, offset in ((polyak, polyak_random, 6), (polyak, polyak_c, 9),
                                     (online, REFERENCE["random"], 6)):
            mean, sd = _expected([agent[k] for agent in numbers])
            assert row[offset + k] == f"{mean:.{digits}f} ± {sd:.{digits}f}", (k, row)
    assert online[9:12] == ["–", "–", "–"]  # the online actor has no MuJoCo C evaluation here
