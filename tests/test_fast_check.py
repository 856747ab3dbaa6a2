"""bench/fast_check.py: the fast-against-accurate table recomputed by hand from made-up run dirs."""

import json
import math
import os
import subprocess
import sys

import pytest
from scipy import stats

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "bench"))
import fast_check  # noqa: E402
from jumpjax.runs.run_config import make_config  # noqa: E402
from jumpjax.runs.run_dir import Agent, RunDir  # noqa: E402

pytestmark = pytest.mark.cpu_seconds(3)  # scheduling only (conftest.py)

FAST = dict(front_mean_rpe=[9.0, 10.0, 11.0], back_mean_rpe=[10.0, 10.2, 10.4], n_feasible=[480, 490, 500])
ACCURATE = dict(front_mean_rpe=[12.0, 14.0], back_mean_rpe=[10.1, 10.3], n_feasible=[470, 490])


def make_run(path, values, mujoco=True, overrides=None):
    """A finished run dir of one cell: config.json with one agent per value (``overrides``: the
    agents' sweep values, default none), the evaluations of bench/sweep.py and eval.py."""
    agents = [Agent(i, (overrides or {}).get(i, {})) for i in range(len(values["n_feasible"]))]
    RunDir.create(str(path), make_config("tiny"), agents, {})
    with open(os.path.join(path, "result.json"), "w") as f:
        json.dump(dict(episodes=100000, compile_s=1.0, train_s=2.0, eval=values), f)
    with open(os.path.join(path, "eval_random.json"), "w") as f:
        json.dump(dict(targets="random:500:1", eval=values), f)
    if mujoco:  # eval.py's summary: the last step's entries count, in agent order
        evaluations = [dict(step=step, agent=i, summary={k: v[i] + (step < 100000) * 50 for k, v in values.items()})
                       for step in (50000, 100000) for i in reversed(range(len(values["n_feasible"])))]
        os.makedirs(os.path.join(path, "eval_mujoco"))
        with open(os.path.join(path, "eval_mujoco", "summary.json"), "w") as f:
            json.dump(dict(evaluations=evaluations), f)
    return str(path)


def welch_by_hand(a, b):
    """mean(a) - mean(b) and its 95 % interval from the Welch-Satterthwaite formula."""
    va, vb = (sum((x - sum(v) / len(v)) ** 2 for x in v) / (len(v) - 1) / len(v) for v in (a, b))
    dof = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    diff = sum(a) / len(a) - sum(b) / len(b)
    half = stats.t.ppf(0.975, dof) * math.sqrt(va + vb)
    return diff, diff - half, diff + half


def test_table_rows_are_welch_intervals_and_verdicts_against_the_bar(tmp_path):
    fast = make_run(tmp_path / "fast", FAST)
    accurate = make_run(tmp_path / "acc", ACCURATE)
    rows = {tuple(c.strip() for c in line.split("|")[1:3]): [c.strip() for c in line.split("|")[3:-1]]
            for line in fast_check.table([fast], [accurate]).splitlines()[2:]}
    assert len(rows) == 9  # 3 target sets x 3 metrics
    for source in fast_check.SOURCES:
        front = rows[(source, "front RPE %")]
        diff, low, high = welch_by_hand(FAST["front_mean_rpe"], ACCURATE["front_mean_rpe"])
        assert front[0] == "10.0 ± 1.0 (n 3)" and front[1] == "13.0 ± 1.4 (n 2)"
        assert front[2] == f"{diff:+.1f} [{low:+.1f}, {high:+.1f}]"
        assert front[3:] == ["±1.0", "outside, fast better"]  # 3 points lower RPE
        back = rows[(source, "back RPE %")]
        diff, low, high = welch_by_hand(FAST["back_mean_rpe"], ACCURATE["back_mean_rpe"])
        assert back[2] == f"{diff:+.1f} [{low:+.1f}, {high:+.1f}]" and -1 <= low and high <= 1
        assert back[3:] == ["±1.0", "inside"]
        count = rows[(source, "≤ 10 %")]
        assert count[2].startswith("+10.0 [") and count[3] == "±9.6"  # the bar: 2 % of the accurate mean, 480
        assert count[4] == "outside, fast better"


def test_count_outside_the_bar_is_flagged_and_missing_sources_are_listed(tmp_path):
    accurate = make_run(tmp_path / "acc", ACCURATE, mujoco=False)
    for name, counts, verdict in (("worse", [460, 461, 462], "outside, fast worse"),  # 19 fewer, bar 9.6
                                  ("level", [470, 471, 472], "point")):  # 9 fewer: the difference within the bar
        fast = make_run(tmp_path / name, dict(FAST, n_feasible=counts), mujoco=False)
        text = fast_check.table([fast], [accurate])
        assert "| grid, MuJoCo C | (missing) |" in text
        count = [line for line in text.splitlines() if line.startswith("| grid, accurate MJX | ≤ 10 %")][0]
        assert count.endswith(f"| {verdict} |"), count


def test_agents_of_several_directories_are_pooled(tmp_path):
    halves = [make_run(tmp_path / f"f{i}", {k: v[i:i + 1] * 2 for k, v in FAST.items()}) for i in range(2)]
    accurate = make_run(tmp_path / "acc", ACCURATE)
    pooled = fast_check.pooled([fast_check.cell_of(h) for h in halves], "grid, MuJoCo C")
    assert pooled["front_mean_rpe"] == [9.0, 9.0, 10.0, 10.0] and pooled["n_feasible"] == [480, 480, 490, 490]
    assert "(n 4)" in fast_check.table(halves, [accurate])


def test_a_program_of_several_cells_is_refused(tmp_path):
    """Its agents are not one side: a sweep's run dir holds a cell per distinct sweep value."""
    swept = make_run(tmp_path / "swept", FAST, overrides={2: {"td3.tau": 0.01}})
    accurate = make_run(tmp_path / "acc", ACCURATE)
    with pytest.raises(ValueError, match="holds 2 cells .* one run directory per cell"):
        fast_check.table([swept], [accurate])


def test_the_polyak_actors_rows_are_not_a_second_cell(tmp_path):
    """bench/gpu_sweep.sh's random-set evaluation also scores TD3's Polyak actors (eval_polyak):
    the check reads the online actors' figures, not those."""
    fast = make_run(tmp_path / "fast", FAST)
    with open(os.path.join(fast, "eval_random.json")) as f:
        random = json.load(f)
    random["eval_polyak"] = dict(front_mean_rpe=[50.0] * 3, back_mean_rpe=[50.0] * 3, n_feasible=[1] * 3)
    with open(os.path.join(fast, "eval_random.json"), "w") as f:
        json.dump(random, f)
    row = fast_check.cell_of(fast)
    assert row["actor"] == "online" and fast_check.per_agent(row, "random (accurate MJX)") == FAST


def test_a_directory_without_result_json_is_refused(tmp_path):
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "bench", "fast_check.py"), "--fast", str(tmp_path),
                           "--accurate", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 2 and "is not a finished run directory" in proc.stderr
