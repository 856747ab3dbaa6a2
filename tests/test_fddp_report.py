"""GRL beside the FDDP baseline (``eval.py --baseline fddp``): the report's numbers recomputed by
hand on a 2-target table, the CLI on a tiny hand-made results directory, clear errors for
malformed results, the FDDP levels of the learning curve, and the solver's resume. Only the
solver test needs Crocoddyl."""

import csv
import json
import math

import numpy as np
import pytest

import eval as eval_cli
from jumpjax.evaluation import fddp_report, figures
from jumpjax.task.targets import back_mask, front_mask
from jumpjax.task.targets import test_grid as grid_targets
from conftest import load_bench

FRONT, BACK = (0.3, 0.0, 0.35), (-0.3, 0.1, 0.4)  # one target in each of the paper's masks
THIRD = (0.5, 0.2, 0.3)  # a target only the authors have


def two_target_methods():
    ours = fddp_report.method("FDDP (ours)", "foot", [FRONT, BACK], [0.05, 0.30], [2.0, 3.0], [10, 20])
    authors = fddp_report.method("FDDP (the authors')", "foot", [FRONT, BACK, THIRD], [0.08, 0.60, 0.01],
                                 [8.0, 20.0, 1.0], [10, 20, 30])
    grl = fddp_report.method("GRL", "CoM", [FRONT, BACK], [0.12, 0.04], 0.001, [10, 20])
    return ours, authors, grl


def test_masks_of_the_hand_made_targets():
    targets = np.array([FRONT, BACK])
    np.testing.assert_array_equal(front_mask(targets), [True, False])
    np.testing.assert_array_equal(back_mask(targets), [False, True])


def test_build_comparison_recomputes_a_two_target_table():
    ours, authors, grl = two_target_methods()
    c = fddp_report.build_comparison(ours, authors, grl)
    expected = {  # by hand: one front and one back target each, so the means are the values
        "grl": (12.0, 4.0, 1, 0.001, 0.001),
        "fddp_ours": (5.0, 30.0, 1, 2.0, 3.0),
        "fddp_authors": (8.0, 60.0, 1, 8.0, 20.0),  # on ours' two targets only: target 30 left out
    }
    for name, (front, back, feasible, t_front, t_back) in expected.items():
        col = c["columns"][name]
        assert col["front_mean_rpe"] == pytest.approx(front)
        assert col["back_mean_rpe"] == pytest.approx(back)
        assert col["n_feasible"] == feasible and col["n_targets"] == 2
        assert col["front_mean_time"] == pytest.approx(t_front)
        assert col["back_mean_time"] == pytest.approx(t_back)
    pairs = {(p["a"], p["b"]): p for p in c["pairs"]}
    p = pairs["FDDP (ours)", "FDDP (the authors')"]
    assert (p["n_common"], p["n_a_better"], p["n_b_better"]) == (2, 2, 0)
    assert p["median_difference"] == pytest.approx(-16.5)  # median of -3 and -30 points
    assert (p["n_feasible_both"], p["n_feasible_only_a"], p["n_feasible_only_b"], p["n_feasible_neither"]) == (1, 0, 0, 1)
    assert p["median_time_ratio_front"] == pytest.approx(4.0)
    assert p["median_time_ratio_back"] == pytest.approx(20.0 / 3.0)
    p = pairs["GRL", "FDDP (ours)"]
    assert (p["n_a_better"], p["n_b_better"]) == (1, 1)
    assert p["median_difference"] == pytest.approx(-9.5)  # median of +7 and -26 points
    assert (p["n_feasible_both"], p["n_feasible_only_a"], p["n_feasible_only_b"], p["n_feasible_neither"]) == (0, 1, 1, 0)
    assert c["per_target"]["fddp_authors_rpe"] == pytest.approx([8.0, 60.0])
    assert c["per_target"]["grl_time"] == pytest.approx([0.001, 0.001])

    text = fddp_report.format_markdown(c)
    assert "| | GRL | FDDP (ours) | FDDP (the authors') |" in text
    assert "| front mean RPE % | 12.0 | 5.0 | 8.0 |" in text
    assert "| back mean RPE % | 4.0 | 30.0 | 60.0 |" in text
    assert "| feasible (RPE ≤ 10 %) | 1 | 1 | 1 |" in text
    assert "| mean time per target, back | 1 ms | 3.00 s | 20.00 s |" in text


def test_without_the_authors_per_target_results_the_quoted_numbers_stand():
    ours, _, _ = two_target_methods()
    c = fddp_report.build_comparison(ours)
    q = c["columns"]["fddp_authors"]
    assert (q["front_mean_rpe"], q["back_mean_rpe"], q["n_feasible"]) == (16.0, 51.7, 165)
    assert (q["front_mean_time"], q["back_mean_time"]) == (7.6, 17.0)
    assert c["columns"]["grl"] is None and c["pairs"] == []
    text = fddp_report.format_markdown(c)
    assert "| front mean RPE % | n/a | 5.0 | 16.0 |" in text and "No per-target comparison" in text


FIELDS = ("index", "x", "y", "z", "iterations", "converged", "hit_cap", "elapsed", "rpe_com", "rpe_foot")


def write_results(directory, rows, fields=FIELDS):
    directory.mkdir(parents=True, exist_ok=True)
    with (directory / "targets.csv").open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(fields)
        writer.writerows(rows)
    return directory


def grid_rows():
    """Two grid targets, one front and one back, with hand-made results."""
    grid = grid_targets()
    front = int(np.flatnonzero(front_mask(grid) & ~back_mask(grid))[0])
    back = int(np.flatnonzero(back_mask(grid) & ~front_mask(grid))[0])
    return [[back, *grid[back], 40, "True", "False", 3.0, 0.5, 0.30],
            [front, *grid[front], 30, "True", "False", 2.0, 0.2, 0.05]]


def test_eval_cli_reads_a_results_directory(tmp_path, capsys):
    results = write_results(tmp_path / "fddp", grid_rows())
    out = tmp_path / "report"
    assert eval_cli.main(["--baseline", "fddp", "--targets", "grid", "--fddp-results", str(results),
                          "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    header = next(line for line in text.splitlines() if line.startswith("| | "))
    assert header == "| | GRL (the paper, 100k episodes) | FDDP (ours) | FDDP (the authors') |"
    assert "| front mean RPE % |" in text and "| 5.0 |" in text.split("| front mean RPE % |")[1].splitlines()[0]
    assert "| targets | 2 | 2 | 2 |" in text
    assert "mean 35.0 iterations, 0 stopped at the cap" in text
    with (out / "comparison.csv").open() as file:
        rows = list(csv.DictReader(file))
    assert len(rows) == 2 and {r["fddp_ours_rpe"] for r in rows} == {"30.0", "5.0"}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["columns"]["fddp_ours"]["back_mean_rpe"] == pytest.approx(30.0)
    for name in ("fddp_summary", "fddp_per_target"):
        assert (out / f"{name}.png").stat().st_size > 1000


@pytest.mark.parametrize("case, message", [
    ("missing", "not found"),
    ("no_csv", "is not a bench/fddp.py results directory"),
    ("missing_column", "missing column(s) rpe_foot"),
    ("non_numeric", "line 3: non-numeric field 'abc'"),
    ("short_row", "line 2: 3 fields"),
    ("empty", "no targets evaluated yet"),
    ("other_targets", "not those of --targets 'grid'"),
    ("duplicate", "distinct integers"),
])
def test_malformed_results_give_a_clear_error(tmp_path, capsys, case, message):
    results = tmp_path / "fddp"
    rows = grid_rows()
    if case == "no_csv":
        results.mkdir()
    elif case == "missing_column":
        write_results(results, [r[:-1] for r in rows], FIELDS[:-1])
    elif case == "non_numeric":
        rows[1][-1] = "abc"
        write_results(results, rows)
    elif case == "short_row":
        write_results(results, [rows[0][:3]])
    elif case == "empty":
        write_results(results, [])
    elif case == "other_targets":
        rows[0][1] += 0.01
        write_results(results, rows)
    elif case == "duplicate":
        write_results(results, [rows[0], rows[0]])
    code = eval_cli.main(["--baseline", "fddp", "--fddp-results", str(results), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ") and message in err and "Traceback" not in err
    assert not (tmp_path / "out" / "report.md").exists()


def test_run_dir_is_required_without_the_baseline(capsys):
    with pytest.raises(SystemExit) as stop:
        eval_cli.parse_args([])
    assert stop.value.code == 2 and "RUN_DIR is required" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        eval_cli.parse_args(["--baseline", "fddp", "--all"])


def test_learning_curve_draws_fddp_levels(tmp_path):
    summary = {"ours": {"rpe_foot": {"front_mean_rpe": 16.2, "back_mean_rpe": 34.0, "n_feasible": 103}}}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    level = fddp_report.fddp_level(tmp_path / "summary.json")
    assert level == {"front_mean_rpe": 16.2, "back_mean_rpe": 34.0, "n_feasible": 103}
    runs = {"grl": [([1e3, 2e3], [40.0, 30.0], [45.0, 35.0], [10, 50])]}
    drawn = []
    original = figures._save

    def capture(fig, out_path):
        drawn.extend(line.get_ydata()[0] for ax in fig.axes for line in ax.get_lines() if len(line.get_ydata()) == 2
                     and line.get_ydata()[0] == line.get_ydata()[1])
        return original(fig, out_path)

    figures._save, saved = capture, figures._save
    try:
        paths = figures.learning_curve(runs, tmp_path / "curve", paper=False, fddp={"FDDP (ours)": level})
    finally:
        figures._save = saved
    assert [p.suffix for p in paths] == [".png", ".pdf"]
    assert sorted(drawn) == sorted([16.0, 51.7, 165, 16.2, 34.0, 103])  # the authors' and ours, both panels




def test_resume_drops_a_row_cut_short(tmp_path):
    path = tmp_path / "targets.csv"
    path.write_text("index,x\n0,0.1\n1,0.")
    bench = load_bench("fddp")
    assert bench.repair_tail(path) and path.read_text() == "index,x\n0,0.1\n"
    assert not bench.repair_tail(path)
    assert [row["index"] for row in bench.read_rows(path)] == [0.0]


def test_eval_cli_solves_and_resumes(tmp_path):
    pytest.importorskip("crocoddyl", reason="solving needs the fddp extra: pip install -e '.[fddp]'")
    targets = tmp_path / "targets.csv"
    targets.write_text("x,y,z\n0.2,0.0,0.3\n")
    out = tmp_path / "out"
    solved = fddp_report.solve_targets(str(targets), out / "fddp", max_iterations=2)  # a 2-iteration solve
    first = (solved / "targets.csv").read_text()
    assert len(fddp_report.load_results(solved, str(targets))["ours"]["rpe"]) == 1
    # eval.py --fddp-solve resumes that run (its settings, nothing left to solve) and writes the report
    assert eval_cli.main(["--baseline", "fddp", "--fddp-solve", "--targets", str(targets), "--out", str(out)]) == 0
    assert (solved / "targets.csv").read_text() == first
    assert len((solved / "sessions.jsonl").read_text().splitlines()) == 2
    text = (out / "report.md").read_text()
    assert '"max_iterations": 2' in text and "| targets | 726 | 1 | 726 |" in text
    assert "| FDDP (ours) | FDDP (the authors') | 1 |" not in text  # not grid targets: no per-target pairing
    assert not math.isnan(json.loads((out / "summary.json").read_text())["columns"]["fddp_ours"]["front_mean_time"])
