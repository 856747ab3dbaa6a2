"""Issue 8's statistical fast-mode check: policies trained in fast mode against policies trained
with the accurate settings, every one evaluated accurately (MJX float64, Newton 4/4) and in
MuJoCo C.

Reads study run directories (``bench/sweep.py``'s: ``result.json`` for the grid in accurate MJX,
``eval_random.json`` for ``random:500:<seed>``, ``eval_mujoco/summary.json`` for the grid in
MuJoCo C), pools the agents of each side, and prints per target set and metric the mean ± sample
SD of each side and fast − accurate with its Welch 95 % interval. The issue's bar: within 1 point
of mean RPE and within 2 % of the accurate side's feasible count. "inside" means the whole
interval lies within the bar (equivalence shown); "point" means only the difference does;
"outside" says which side the difference favours (lower RPE, more feasible targets is better).

  python bench/fast_check.py --fast results/h100_best_fast_vs_accurate/layernorm_noise_decay \\
      --accurate results/h100_best_fast_vs_accurate/layernorm_noise_decay_accurate
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys

from scipy import stats

SOURCES = {  # target set -> (file under the run dir, how to reach its per-agent summaries)
    "grid, accurate MJX": "result.json",
    "random (accurate MJX)": "eval_random.json",
    "grid, MuJoCo C": os.path.join("eval_mujoco", "summary.json"),
}
METRICS = (("front_mean_rpe", "front RPE %"), ("back_mean_rpe", "back RPE %"), ("n_feasible", "≤ 10 %"))


def per_agent(run_dir: str, source: str) -> dict[str, list[float]] | None:
    """metric -> one value per agent of ``run_dir`` from ``source`` (None where the file is absent)."""
    path = os.path.join(run_dir, SOURCES[source])
    if not os.path.exists(path):
        return None
    with open(path) as f:
        data = json.load(f)
    if "evaluations" in data:  # eval.py's summary: one entry per (step, agent); the last step's
        last = max(e["step"] for e in data["evaluations"])
        rows = sorted((e for e in data["evaluations"] if e["step"] == last), key=lambda e: e["agent"])
        return {m: [float(e["summary"][m]) for e in rows] for m, _ in METRICS}
    return {m: [float(v) for v in data["eval"][m]] for m, _ in METRICS}


def pooled(run_dirs: list[str], source: str) -> dict[str, list[float]] | None:
    parts = [per_agent(d, source) for d in run_dirs]
    if any(p is None for p in parts):
        return None
    return {m: [v for p in parts for v in p[m]] for m, _ in METRICS}


def welch(a: list[float], b: list[float]) -> tuple[float, float, float]:
    """mean(a) - mean(b) and its Welch 95 % interval."""
    diff = statistics.fmean(a) - statistics.fmean(b)
    ci = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    return diff, float(ci.low), float(ci.high)


def table(fast: list[str], accurate: list[str]) -> str:
    lines = ["| target set | metric | trained fast | trained accurate | fast − accurate [95 % CI] | bar | verdict |",
             "|---|---|---|---|---|---|---|"]
    for source in SOURCES:
        f, a = pooled(fast, source), pooled(accurate, source)
        if f is None or a is None:
            lines.append(f"| {source} | (missing) | | | | | |")
            continue
        for metric, label in METRICS:
            diff, low, high = welch(f[metric], a[metric])
            bar = 1.0 if metric != "n_feasible" else 0.02 * statistics.fmean(a[metric])
            better = diff > 0 if metric == "n_feasible" else diff < 0
            verdict = ("inside" if -bar <= low and high <= bar else "point" if abs(diff) <= bar
                       else f"outside, fast {'better' if better else 'worse'}")
            show = lambda v: f"{statistics.fmean(v):.1f} ± {statistics.stdev(v):.1f} (n {len(v)})"
            lines.append(f"| {source} | {label} | {show(f[metric])} | {show(a[metric])} | "
                         f"{diff:+.1f} [{low:+.1f}, {high:+.1f}] | ±{bar:.1f} | {verdict} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fast", nargs="+", required=True, help="run dirs of policies trained in fast mode")
    parser.add_argument("--accurate", nargs="+", required=True, help="run dirs of policies trained accurately")
    args = parser.parse_args(argv)
    for d in args.fast + args.accurate:
        if not os.path.exists(os.path.join(d, "result.json")):
            parser.error(f"{d} is not a finished run directory (no result.json)")
    print(table(args.fast, args.accurate))
    return 0


if __name__ == "__main__":
    sys.exit(main())
