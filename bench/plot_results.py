"""Learning curves of the recorded runs in results/ beside the paper's (figures.learning_curve),
with the FDDP levels: the authors' and ours (bench/fddp.py's summary.json, foot metric).

  python bench/plot_results.py --out results/learning_curve
  python bench/plot_results.py --fddp results/fddp_grid_fast/summary.json   # another FDDP run's level
"""

from __future__ import annotations

import argparse
import csv
import glob
import os

from jumpjax.evaluation import fddp_report, figures

RUNS = {
    "H100, batch 5000": ["results/h100_paper_b5000/metrics.csv"],
    "H100, batch 1000": ["results/h100_paper_b1000/metrics.csv"],
    "H100, 8 seeds in one program (6 logs kept)": sorted(glob.glob("results/h100_paper_8seeds/metrics_agent_*.csv")),
    "CPU quick": ["results/cpu_quick/metrics.csv"],
}


def evaluations(path):
    """(episodes, front, back, n_feasible) at the rows of metrics.csv that hold an evaluation."""
    rows = list(csv.DictReader(open(path)))
    # eval_<summary key> since the logger seam; runs recorded before it wrote eval_front_rpe, ...
    names = ("eval_front_mean_rpe", "eval_back_mean_rpe") if "eval_front_mean_rpe" in rows[0] else ("eval_front_rpe", "eval_back_rpe")
    rows = [r for r in rows if r[names[0]]]
    return tuple([float(r[k]) for r in rows] for k in ("episodes", *names, "eval_n_feasible"))


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="results/learning_curve")
    parser.add_argument("--fddp", default="results/fddp_grid/summary.json",
                        help="our FDDP's bench/fddp.py summary.json ('none': leave our level out)")
    args = parser.parse_args()
    runs = {name: [evaluations(p) for p in paths] for name, paths in RUNS.items() if paths and all(map(os.path.exists, paths))}
    fddp = None
    if args.fddp != "none":
        if not os.path.exists(args.fddp):
            parser.error(f"--fddp {args.fddp} not found (run bench/fddp.py, or pass --fddp none)")
        fddp = {"FDDP (ours, MuJoCo C)": fddp_report.fddp_level(args.fddp)}
    print("\n".join(map(str, figures.learning_curve(runs, args.out, fddp=fddp))))


if __name__ == "__main__":
    main()
