"""Issue 8's statistical fast-mode check: policies trained in fast mode against policies trained
with the accurate settings, every one evaluated accurately (MJX float64, Newton 4/4) and in
MuJoCo C.

Reads study run directories, one cell each (through ``bench/sweep.py``'s reader: ``result.json``
for the grid in accurate MJX, ``eval_random.json`` for ``random:500:<seed>``; and
``eval_mujoco/summary.json`` for the grid in MuJoCo C), pools the agents of each side, and prints per target set and metric the mean ± sample
SD of each side and fast − accurate with its Welch 95 % interval. The issue's bar: within 1 point
of mean RPE and within 2 % of the accurate side's feasible count. "inside" means the whole
interval lies within the bar (equivalence shown); "point" means only the difference does;
"outside" says which side the difference favours (lower RPE, more feasible targets is better).

  python bench/fast_check.py --fast results/h100_best_fast_vs_accurate/layernorm_noise_decay \\
      --accurate results/h100_best_fast_vs_accurate/layernorm_noise_decay_accurate
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys

from scipy import stats

import sweep  # bench/sweep.py: the study's reader of run directories

# target set -> the prefix of bench/sweep.py's row for it (None: eval.py's MuJoCo C summary)
SOURCES = {"grid, accurate MJX": "grid", "random (accurate MJX)": "random", "grid, MuJoCo C": None}
METRICS = tuple(zip(sweep.METRICS, ("front RPE %", "back RPE %", "≤ 10 %")))


def cell_of(run_dir: str) -> dict:
    """``bench/sweep.py``'s row of the one study cell in ``run_dir`` (its agents, grid and random
    figures); a program of several cells is refused, since its agents are not one side. The check
    is of the online actors, which the evaluations score by default: the rows of TD3's Polyak
    actors (``eval_polyak``, ``eval_mujoco_polyak``) are left out."""
    rows = [r for r in sweep.collect(run_dir) if r["actor"] == "online"]
    if len(rows) != 1:
        raise ValueError(f"{run_dir} holds {len(rows)} cells ({', '.join(r['cell'] for r in rows)}); "
                         "give one run directory per cell")
    return rows[0]


def per_agent(row: dict, source: str) -> dict[str, list[float]] | None:
    """metric -> one value per agent of the cell ``row`` on ``source`` (None where it was not evaluated)."""
    prefix = SOURCES[source]
    if prefix is not None:
        if f"{prefix}_{sweep.METRICS[0]}_values" not in row:
            return None
        return {m: [float(v) for v in row[f"{prefix}_{m}_values"]] for m, _ in METRICS}
    data = sweep._read_json(os.path.join(row["run_dir"], "eval_mujoco", "summary.json"))
    if data is None:
        return None
    last = max(e["step"] for e in data["evaluations"])  # eval.py's summary: one entry per (step, agent)
    by_agent = {e["agent"]: e["summary"] for e in data["evaluations"] if e["step"] == last}
    if any(i not in by_agent for i in row["agents"]):
        return None
    return {m: [float(by_agent[i][m]) for i in row["agents"]] for m, _ in METRICS}


def pooled(cells: list[dict], source: str) -> dict[str, list[float]] | None:
    parts = [per_agent(c, source) for c in cells]
    if any(p is None for p in parts):
        return None
    return {m: [v for p in parts for v in p[m]] for m, _ in METRICS}


def welch(a: list[float], b: list[float]) -> tuple[float, float, float]:
    """mean(a) - mean(b) and its Welch 95 % interval."""
    diff = statistics.fmean(a) - statistics.fmean(b)
    ci = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    return diff, float(ci.low), float(ci.high)


def table(fast: list[str], accurate: list[str]) -> str:
    """The Markdown table for the run directories of each side (one cell each)."""
    fast, accurate = [cell_of(d) for d in fast], [cell_of(d) for d in accurate]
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
    try:
        print(table(args.fast, args.accurate))
    except (ValueError, FileNotFoundError) as err:
        parser.error(str(err))
    return 0


if __name__ == "__main__":
    sys.exit(main())
