"""GRL beside the FDDP baseline: our FDDP (``bench/fddp.py``) and the authors' FDDP, side by side.

``eval.py --baseline fddp`` uses this module. The computation and the formatting are apart:

* ``load_results`` reads a ``bench/fddp.py`` results directory (its per-target ``targets.csv``);
  ``authors_method`` and ``paper_grl_method`` read the authors' published per-target results;
  ``grl_method`` turns an ``evaluate.evaluate_policy`` result of a trained run into the same form.
* ``build_comparison`` computes, from those per-target tables alone, every number of the report:
  front / back mean RPE, feasible count and mean solve time per method, and the per-target
  comparison of each pair of methods on their common targets.
* ``format_markdown`` turns that dict into ``report.md``; ``write_figures`` draws it.

Each method's RPE is the metric its numbers are published in: the project's CoM metric for GRL,
the reference's foot metric for FDDP (ours are given in both). Reading results needs neither
Crocoddyl nor JAX compilation; only ``solve_targets`` (running the solver) needs the fddp extra.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import time
from pathlib import Path

import numpy as np

from jumpjax.evaluation import evaluate, figures, paper_results
from jumpjax.task import metrics
from jumpjax.task.targets import back_mask, front_mask, load_targets, test_grid

DEFAULT_RESULTS = "results/fddp_grid"
DEFAULT_OUT = "eval_fddp"
REQUIRED_COLUMNS = ("index", "x", "y", "z", "elapsed", "iterations", "rpe_foot", "rpe_com")
AUTHORS_QUOTED = {"front_mean_rpe": 16.0, "back_mean_rpe": 51.7, "n_feasible": 165,
                  "front_mean_time": 7.6, "back_mean_time": 17.0}  # reference-implementation.md §8
PAPER_GRL_EPISODES = 100_000
PAPER_GRL_LAYER = 256
PAPER_GRL_INFERENCE_S = 0.7e-3  # the paper's NN inference time per target
COLUMNS = ("grl", "fddp_ours", "fddp_authors")
PAIRS = (("fddp_ours", "fddp_authors"), ("grl", "fddp_ours"), ("grl", "fddp_authors"))
SHORT = {"grl": "GRL", "fddp_ours": "FDDP (ours)", "fddp_authors": "FDDP (authors)"}  # figure labels
_REPO = Path(__file__).resolve().parents[2]


# ---- inputs: per-target tables ("methods") ------------------------------------------------
def method(label, metric, target, rpe, time_s=None, index=None, time_note="", **extra):
    """One method's per-target table: targets (N, 3), RPE (N,) as fractions, solve time (N,) [s]
    or None, and the targets' indices into the test grid (None when not on the grid)."""
    target = np.asarray(target, dtype=float).reshape(-1, 3)
    rpe = np.asarray(rpe, dtype=float).reshape(-1)
    if len(rpe) != len(target):
        raise ValueError(f"{label}: {len(rpe)} RPEs for {len(target)} targets")
    time_s = None if time_s is None else np.broadcast_to(np.asarray(time_s, dtype=float), rpe.shape).copy()
    index = None if index is None else np.asarray(index, dtype=int).reshape(-1)
    return dict(label=label, metric=metric, target=target, rpe=rpe, time=time_s, index=index,
                time_note=time_note, **extra)


def load_results(directory, targets_spec="grid"):
    """A ``bench/fddp.py`` results directory as ``{"ours": foot-metric method, "ours_com": CoM-metric
    method, "info": settings}``.

    ``targets.csv`` must hold the REQUIRED_COLUMNS, one numeric row per target, each target the
    one of ``targets_spec`` at its index. FileNotFoundError / ValueError say what is wrong.
    """
    directory = Path(directory)
    hint = (f"run `python bench/fddp.py --targets {targets_spec} --out {directory}` first, "
            "or pass --fddp-solve to run the solver")
    if not directory.is_dir():
        raise FileNotFoundError(f"FDDP results directory {directory} not found; {hint}")
    path = directory / "targets.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: {directory} is not a bench/fddp.py results directory; {hint}")
    with path.open(newline="") as file:
        reader = csv.reader(file)
        header = next(reader, None)
        if not header:
            raise ValueError(f"{path} is empty")
        missing = [c for c in REQUIRED_COLUMNS if c not in header]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)}; expected bench/fddp.py's per-target CSV")
        rows = []
        for line, fields in enumerate(reader, start=2):
            if not fields:
                continue
            if len(fields) != len(header):
                raise ValueError(f"{path}, line {line}: {len(fields)} fields, expected {len(header)} "
                                 "(an interrupted write? resuming bench/fddp.py repairs it)")
            try:
                rows.append({c: _number(fields[header.index(c)]) for c in header})
            except ValueError as error:
                raise ValueError(f"{path}, line {line}: {error}") from None
    if not rows:
        raise ValueError(f"{path}: no targets evaluated yet; {hint}")
    rows.sort(key=lambda r: r["index"])
    index = np.array([r["index"] for r in rows])
    if np.any(index != np.round(index)) or len(set(index.tolist())) != len(index):
        raise ValueError(f"{path}: the index column must hold distinct integers")
    index = index.astype(int)
    expected = np.asarray(load_targets(targets_spec), dtype=float)
    target = np.array([[r["x"], r["y"], r["z"]] for r in rows])
    if index.min() < 0 or index.max() >= len(expected) or not np.allclose(target, expected[index], atol=1e-6):
        raise ValueError(f"{path}: its targets are not those of --targets {targets_spec!r} at their indices")
    column = lambda name: np.array([r[name] for r in rows])
    info = {"directory": str(directory), "targets": targets_spec, "n_targets": len(rows),
            "n_requested": len(expected),
            "mean_iterations": float(column("iterations").mean()),
            "n_hit_cap": int(column("hit_cap").sum()) if "hit_cap" in header else None}
    for name in ("run.json", "summary.json"):
        try:
            data = json.loads((directory / name).read_text())
        except (OSError, ValueError):
            continue
        if name == "run.json":
            info["settings"] = data
        else:
            info.update(wall_clock_s=data.get("wall_clock_s"), workers=data.get("workers"),
                        cores=(data.get("hardware") or {}).get("cores"))
    grid_index = index if targets_spec == "grid" else None
    ours = method("FDDP (ours)", "foot", expected[index], column("rpe_foot"), column("elapsed"), grid_index,
                  "wall clock of problem construction and solve, one core")
    ours_com = method("FDDP (ours), CoM metric", "CoM", expected[index], column("rpe_com"), column("elapsed"),
                      grid_index)
    return {"ours": ours, "ours_com": ours_com, "info": info}


def _number(text):
    if text in ("True", "False"):
        return float(text == "True")
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"non-numeric field {text!r}") from None


def authors_method(directory=None):
    """The authors' FDDP (their ``test_optim.csv``, foot metric) on the 726-target grid."""
    directory = Path(directory) if directory is not None else paper_results.paper_results_dir()
    run = paper_results.load_fddp(directory / "fddp_test_optim.csv")
    grid = test_grid()
    if len(run["target"]) != len(grid) or not np.allclose(run["target"], grid, atol=1e-5):
        raise ValueError(f"{directory / 'fddp_test_optim.csv'}: its targets are not the 726-target grid")
    return method("FDDP (the authors')", "foot", grid, run["rpe"], run["solve_time"], np.arange(len(grid)),
                  "as published (their machine)", iterations=run["n_iter"])


def paper_grl_method(episodes=PAPER_GRL_EPISODES, layer=PAPER_GRL_LAYER, directory=None):
    """The authors' GRL at a checkpoint (CoM metric), with the paper's quoted inference time."""
    run = paper_results.load_grl(paper_results.grl_path(layer, episodes, directory))
    grid = test_grid()
    index = np.arange(len(grid)) if np.allclose(run["target"], grid, atol=1e-5) else None
    return method(f"GRL (the paper, {episodes // 1000}k episodes)", "CoM", run["target"],
                  metrics.rpe(run["c_end"], run["target"], run["c0"]), PAPER_GRL_INFERENCE_S, index,
                  "the paper's NN inference time (quoted)")


def grl_method(result, inference_s, label, index=None):
    """An ``evaluate.evaluate_policy`` result as a method; ``inference_s`` is the batched policy
    inference time per target, ``index`` the targets' grid indices (None: not on the grid)."""
    per_target = result["per_target"]
    return method(label, "CoM", per_target["target"], per_target["rpe"], inference_s, index,
                  "batched policy inference per target (without the jump's simulation)")


def evaluate_grl(run_dir, targets, index=None, step=None, agent=0, engine="mjx", sim_changes=(), workers=1):
    """Evaluates agent ``agent`` of a trained run at ``step`` (default the latest) on ``targets``
    (grid indices ``index``) as ``eval.py`` does, and times its batched inference; returns
    (method, the ``evaluate_policy`` result)."""
    import dataclasses

    import jax

    from jumpjax.evaluation.policy import Policy
    from jumpjax.runs.run_config import apply_overrides
    from jumpjax.runs.run_dir import RunDir

    if not Path(run_dir).is_dir():
        raise FileNotFoundError(f"run directory {run_dir} not found")
    run = RunDir(str(run_dir))
    saved = run.checkpoint_steps()
    if not saved:
        raise ValueError(f"{run_dir} has no checkpoint common to all agents")
    step = saved[-1] if step is None else step
    if step not in saved:
        raise ValueError(f"no checkpoint at step {step} in {run_dir}; saved: {saved}")
    eval_cfg = apply_overrides(run.cfg, list(sim_changes))
    policy = Policy.load(run, step, agent)
    policy = dataclasses.replace(policy, cfg=dataclasses.replace(policy.cfg, sim=eval_cfg.sim))
    result = evaluate.evaluate_policy(policy, targets, engine, workers=workers)
    jax.block_until_ready(policy.act(targets))  # compiled by the evaluation already; warm
    start = time.perf_counter()
    jax.block_until_ready(policy.act(targets))
    inference_s = (time.perf_counter() - start) / len(targets)
    name = Path(run_dir).resolve().name
    label = f"GRL ({name}, {step} episodes, agent {agent}, {evaluate.ENGINE_NAMES[engine]})"
    return grl_method(result, inference_s, label, index), result


def solve_targets(targets_spec, out, workers=1, every=1, max_iterations=None):
    """Runs ``bench/fddp.py``'s solver into ``out``; returns ``out``. Resumable: the targets already
    in ``out/targets.csv`` are kept, and a run begun there (``out/run.json``) goes on with its own
    solver settings. ValueError with the solver's message on failure."""
    path = _REPO / "bench" / "fddp.py"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found (the solver runs from a source checkout)")
    spec = importlib.util.spec_from_file_location("bench_fddp", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    argv = ["--targets", str(targets_spec), "--workers", str(workers), "--out", str(out), "--every", str(every)]
    try:  # resume an existing run with its own solver and physics settings
        started = json.loads((Path(out) / "run.json").read_text())
    except (OSError, ValueError):
        started = {}
    max_iterations = max_iterations or started.get("max_iterations")
    argv += ["--max-iterations", str(max_iterations)] if max_iterations else []
    argv += ["--stop-threshold", repr(started["stop_threshold"])] if started.get("stop_threshold") else []
    argv += [f"--sim={item}" for item in started.get("sim", [])]
    try:
        bench.main(argv)
    except SystemExit as stop:
        if isinstance(stop.code, str):
            raise ValueError(f"FDDP solver: {stop.code}") from None
        if stop.code not in (None, 0):
            raise ValueError(f"FDDP solver stopped (exit {stop.code}); the same command resumes it") from None
    return Path(out)


# ---- computation ---------------------------------------------------------------------------
def _mean(values, mask):
    return float(values[mask].mean()) if values is not None and mask.any() else math.nan


def summarize_method(m):
    """Front / back mean RPE [%], feasible count and front / back mean time [s] of one method."""
    s = metrics.summarize(m["rpe"], m["target"])
    front, back = front_mask(m["target"]), back_mask(m["target"])
    return {"label": m["label"], "metric": m["metric"], "n_targets": len(m["rpe"]),
            "front_mean_rpe": s["front_mean_rpe"], "back_mean_rpe": s["back_mean_rpe"],
            "mean_rpe": s["mean_rpe"], "median_rpe": s["median_rpe"], "n_feasible": s["n_feasible"],
            "n_front": s["n_front"], "n_back": s["n_back"], "n_nonfinite": s["n_nonfinite"],
            "front_mean_time": _mean(m["time"], front), "back_mean_time": _mean(m["time"], back),
            "mean_time": _mean(m["time"], np.ones(len(m["rpe"]), dtype=bool)), "time_note": m["time_note"]}


def _restrict(m, index):
    """The method on the grid indices ``index`` (which it must all have)."""
    position = {i: k for k, i in enumerate(m["index"].tolist())}
    keep = np.array([position[i] for i in index.tolist()], dtype=int)
    return dict(m, target=m["target"][keep], rpe=m["rpe"][keep], index=m["index"][keep],
                time=None if m["time"] is None else m["time"][keep])


def compare_pair(a, b):
    """Per-target comparison of methods a and b on their common grid targets (None if not on the grid)."""
    if a["index"] is None or b["index"] is None:
        return None
    common = np.intersect1d(a["index"], b["index"])
    if not len(common):
        return None
    a, b = _restrict(a, common), _restrict(b, common)
    ra, rb = a["rpe"], b["rpe"]
    finite = np.isfinite(ra) & np.isfinite(rb)
    fa, fb = ra <= metrics.FEASIBLE_RPE, rb <= metrics.FEASIBLE_RPE
    out = {"a": a["label"], "b": b["label"], "metrics": f"{a['metric']} / {b['metric']}",
           "n_common": int(len(common)), "n_finite": int(finite.sum()),
           "n_a_better": int(np.sum(finite & (ra < rb))), "n_b_better": int(np.sum(finite & (rb < ra))),
           "median_difference": float(100 * np.median(ra[finite] - rb[finite])) if finite.any() else math.nan,
           "n_feasible_both": int(np.sum(fa & fb)), "n_feasible_only_a": int(np.sum(fa & ~fb)),
           "n_feasible_only_b": int(np.sum(~fa & fb)), "n_feasible_neither": int(np.sum(~fa & ~fb))}
    if a["time"] is not None and b["time"] is not None:
        ratio = b["time"] / a["time"]
        front, back = front_mask(a["target"]), back_mask(a["target"])
        out.update(median_time_ratio_front=float(np.median(ratio[front])) if front.any() else math.nan,
                   median_time_ratio_back=float(np.median(ratio[back])) if back.any() else math.nan)
    return out


def build_comparison(ours, authors=None, grl=None, ours_com=None, info=None):
    """Every number of the report, computed from the per-target tables (``method`` dicts).

    GRL and the authors' FDDP are summarised on the targets ours has (all of them for the full grid); when
    their per-target results are missing (``authors=None``) the §8 numbers are quoted instead.
    Returns a dict: ``columns`` (COLUMNS order; None where absent), ``ours_com``, ``authors_quoted``,
    ``pairs`` (``compare_pair`` of PAIRS), ``per_target`` (columns of one row per target of ours)
    and ``info``.
    """
    methods = {"grl": grl, "fddp_ours": ours, "fddp_authors": authors}
    for name in ("grl", "fddp_authors"):  # on the targets ours has, where they have them all
        other = methods[name]
        if other is not None and other["index"] is not None and ours["index"] is not None:
            if not len(np.setdiff1d(ours["index"], other["index"])):
                methods[name] = _restrict(other, ours["index"])
    columns = {name: summarize_method(m) if m is not None else None for name, m in methods.items()}
    if authors is None:
        columns["fddp_authors"] = dict(label="FDDP (the authors', quoted)", metric="foot", n_targets=726,
                                       time_note="as published (their machine)", **AUTHORS_QUOTED)
    pairs = [p for p in (compare_pair(methods[a], methods[b]) for a, b in PAIRS
                         if methods[a] is not None and methods[b] is not None) if p is not None]
    per_target = {"index": ours["index"].tolist() if ours["index"] is not None else list(range(len(ours["rpe"]))),
                  "x": ours["target"][:, 0].tolist(), "y": ours["target"][:, 1].tolist(),
                  "z": ours["target"][:, 2].tolist(),
                  "front": front_mask(ours["target"]).tolist(), "back": back_mask(ours["target"]).tolist()}
    n = len(ours["rpe"])
    for name, m in methods.items():
        rpe, times = np.full(n, math.nan), np.full(n, math.nan)
        if m is ours:
            rpe, times = m["rpe"], m["time"] if m["time"] is not None else times
        elif m is not None and m["index"] is not None and ours["index"] is not None:
            position = {i: k for k, i in enumerate(m["index"].tolist())}
            for k, i in enumerate(ours["index"].tolist()):
                if i in position:
                    rpe[k] = m["rpe"][position[i]]
                    times[k] = m["time"][position[i]] if m["time"] is not None else math.nan
        per_target[f"{name}_rpe"] = (100 * np.asarray(rpe, dtype=float)).tolist()
        per_target[f"{name}_time"] = np.asarray(times, dtype=float).tolist()
    if ours_com is not None:
        per_target["fddp_ours_com_rpe"] = (100 * ours_com["rpe"]).tolist()
    return {"columns": columns, "ours_com": summarize_method(ours_com) if ours_com is not None else None,
            "authors_quoted": AUTHORS_QUOTED, "pairs": pairs, "per_target": per_target, "info": info or {}}


# ---- formatting ----------------------------------------------------------------------------
def _f(value, spec=".1f"):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return format(value, spec)


def _seconds(value):
    if value is None or not math.isfinite(value):
        return "n/a"
    if value < 1e-4:
        return f"{1e6 * value:.3g} µs"
    return f"{1e3 * value:.3g} ms" if value < 0.1 else f"{value:.2f} s"


def format_markdown(comparison):
    """report.md of a ``build_comparison`` dict."""
    cols = [comparison["columns"][name] for name in COLUMNS]
    info = comparison["info"]
    header = "| | " + " | ".join(c["label"] if c else "GRL (not evaluated)" for c in cols) + " |"
    rows = [("metric", lambda c: c["metric"]),
            ("targets", lambda c: str(c["n_targets"])),
            ("front mean RPE %", lambda c: _f(c["front_mean_rpe"])),
            ("back mean RPE %", lambda c: _f(c["back_mean_rpe"])),
            ("feasible (RPE ≤ 10 %)", lambda c: str(c["n_feasible"])),
            ("mean time per target, front", lambda c: _seconds(c["front_mean_time"])),
            ("mean time per target, back", lambda c: _seconds(c["back_mean_time"]))]
    lines = ["# GRL beside the FDDP baseline", "",
             f"FDDP (ours): `{info.get('directory', '?')}`, {info.get('n_targets', '?')} of "
             f"{info.get('n_requested', '?')} targets of `{info.get('targets', '?')}`"
             + (f", solver settings {json.dumps(info['settings'])}" if info.get("settings") else "") + ".",
             "RPE is each method's published metric: the CoM at touchdown for GRL (the project's "
             "`metrics.rpe`), the foot at touchdown for FDDP (reference §6; the in-place target's is "
             "infinite and left out of the means). Front and back use the paper's masks.", "",
             header, "|---" * (len(cols) + 1) + "|"]
    for name, cell in rows:
        lines.append(f"| {name} | " + " | ".join(cell(c) if c else "n/a" for c in cols) + " |")
    lines.append("")
    for c in cols:
        if c and c.get("time_note"):
            lines.append(f"- {c['label']}: time is {c['time_note']}.")
    com = comparison.get("ours_com")
    if com:
        lines.append(f"- FDDP (ours) with the project's CoM metric: front {_f(com['front_mean_rpe'])} %, back "
                     f"{_f(com['back_mean_rpe'])} %, {com['n_feasible']} feasible.")
    q = comparison["authors_quoted"]
    lines.append(f"- The authors' FDDP as quoted (§8, full grid): front {q['front_mean_rpe']} %, back "
                 f"{q['back_mean_rpe']} %, {q['n_feasible']} feasible, {q['front_mean_time']} s front, "
                 f"{q['back_mean_time']} s back.")
    if info.get("mean_iterations") is not None:
        lines.append(f"- FDDP (ours): mean {_f(info['mean_iterations'])} iterations"
                     + (f", {info['n_hit_cap']} stopped at the cap" if info.get("n_hit_cap") is not None else "")
                     + (f"; wall clock of the whole run {_f(info['wall_clock_s'] / 60)} min with "
                        f"{info.get('workers')} worker(s) on {info.get('cores')} cores"
                        if info.get("wall_clock_s") else "") + ".")
    lines += ["", "## Per target", ""]
    if comparison["pairs"]:
        lines += ["On the targets both methods have (a / b: lower RPE wins; RPE differences in points; time "
                  "ratio b / a of the two methods' times per target):", "",
                  "| a | b | targets | a better | b better | median RPE a − b | feasible both | only a | "
                  "only b | neither | time b / a front | time b / a back |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for p in comparison["pairs"]:
            lines.append(f"| {p['a']} | {p['b']} | {p['n_common']} | {p['n_a_better']} | {p['n_b_better']} | "
                         f"{_f(p['median_difference'], '+.1f')} | {p['n_feasible_both']} | {p['n_feasible_only_a']} | "
                         f"{p['n_feasible_only_b']} | {p['n_feasible_neither']} | "
                         f"{_f(p.get('median_time_ratio_front'), '.3g')} | {_f(p.get('median_time_ratio_back'), '.3g')} |")
        lines += ["", "GRL is compared in its CoM metric with FDDP's foot metric, as the paper does. "
                  "`comparison.csv` has every target's RPE [%] and time [s] per method."]
    else:
        lines.append("No per-target comparison: the targets are not on the test grid, or only one method has them.")
    return "\n".join(lines) + "\n"


# ---- outputs -------------------------------------------------------------------------------
def write_csv(comparison, path):
    """comparison.csv: one row per target, RPE [%] and time [s] of each method."""
    columns = comparison["per_target"]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(columns)
        writer.writerows(zip(*columns.values()))
    return path


def write_figures(comparison, out_dir):
    """fddp_summary (bars of the side-by-side table), fddp_per_target (scatter of each pair's
    per-target RPEs and times) and, on the full grid, fddp_feasibility (feasibility maps)."""
    from matplotlib.figure import Figure

    out_dir = Path(out_dir)
    names = [n for n in COLUMNS if comparison["columns"][n] is not None]
    cols = [comparison["columns"][n] for n in names]
    colours = {"grl": "C0", "fddp_ours": "C4", "fddp_authors": "0.45"}
    fig = Figure(figsize=(13, 3.8))
    ax_rpe, ax_feasible, ax_time = fig.subplots(1, 3)
    width = 0.8 / len(cols)
    for k, (name, c) in enumerate(zip(names, cols)):
        x = np.arange(2) + (k - (len(cols) - 1) / 2) * width
        ax_rpe.bar(x, [c["front_mean_rpe"], c["back_mean_rpe"]], width, color=colours[name], label=c["label"])
        ax_feasible.bar(k, c["n_feasible"], 0.6, color=colours[name])
        ax_time.bar(x, [c["front_mean_time"], c["back_mean_time"]], width, color=colours[name])
    ax_rpe.set(xticks=[0, 1], xticklabels=["front", "back"], ylabel="mean RPE [%]", title="mean RPE")
    ax_feasible.set(xticks=range(len(cols)), xticklabels=[c["label"].split(" (")[0] + "\n(" + c["label"].split(" (", 1)[1]
                                                          if " (" in c["label"] else c["label"] for c in cols],
                    ylabel="targets", title=f"RPE <= {metrics.FEASIBLE_RPE:.0%}")
    ax_feasible.tick_params(axis="x", labelsize=6)
    ax_time.set(xticks=[0, 1], xticklabels=["front", "back"], ylabel="mean time per target [s]", yscale="log",
                title="time per target")
    for ax in (ax_rpe, ax_feasible, ax_time):
        ax.grid(alpha=0.3, axis="y")
    ax_rpe.legend(fontsize=7)
    paths = figures._save(fig, out_dir / "fddp_summary")

    pt = comparison["per_target"]
    pairs = [(a, b) for a, b in PAIRS if comparison["columns"][a] is not None and comparison["columns"][b] is not None
             and np.isfinite(np.asarray(pt[f"{b}_rpe"], dtype=float)).any()]
    if pairs:
        front, back = np.asarray(pt["front"]), np.asarray(pt["back"])
        region = np.where(front & ~back, "front", np.where(back & ~front, "back", "other"))
        panels = [(a, b, "rpe", "RPE [%]") for a, b in pairs]
        if ("fddp_ours", "fddp_authors") in pairs:
            panels.append(("fddp_ours", "fddp_authors", "time", "solve time per target [s]"))
        fig = Figure(figsize=(4.2 * len(panels), 4.2))
        axes = np.atleast_1d(fig.subplots(1, len(panels)))
        for ax, (a, b, kind, unit) in zip(axes, panels):
            va, vb = np.asarray(pt[f"{a}_{kind}"], dtype=float), np.asarray(pt[f"{b}_{kind}"], dtype=float)
            ok = np.isfinite(va) & np.isfinite(vb) & (va > 0) & (vb > 0)
            for name, colour, legend in (("front", "C1", "front"), ("back", "C2", "back"),
                                         ("other", "0.6", "x = 0 or outside the masks")):
                mask = ok & (region == name)
                ax.scatter(vb[mask], va[mask], s=6, color=colour, label=f"{legend} ({mask.sum()})", alpha=0.7)
            if ok.any():
                lo, hi = min(va[ok].min(), vb[ok].min()), max(va[ok].max(), vb[ok].max())
                ax.plot([lo, hi], [lo, hi], "k-", linewidth=0.6)
            if kind == "rpe":
                ax.axhline(100 * metrics.FEASIBLE_RPE, color="r", linewidth=0.5, linestyle=":")
                ax.axvline(100 * metrics.FEASIBLE_RPE, color="r", linewidth=0.5, linestyle=":")
            ax.set(xscale="log", yscale="log", xlabel=f"{SHORT[b]}: {unit}", ylabel=f"{SHORT[a]}: {unit}",
                   title=f"{SHORT[a]} vs {SHORT[b]}, per target")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, title="region (targets)", title_fontsize=7)
        paths += figures._save(fig, out_dir / "fddp_per_target")

    grid = test_grid()
    target = np.column_stack([pt["x"], pt["y"], pt["z"]])
    if len(target) == len(grid) and np.allclose(target, grid, atol=1e-6):
        maps = {SHORT[n]: np.asarray(pt[f"{n}_rpe"], dtype=float) / 100 for n in names
                if np.isfinite(np.asarray(pt[f"{n}_rpe"], dtype=float)).any()}
        paths += figures.feasibility_map(grid, maps, out_dir / "fddp_feasibility")
    return paths


def write_report(comparison, out_dir):
    """report.md, summary.json (without the per-target columns), comparison.csv and the figures."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "report.md").write_text(format_markdown(comparison))
    summary = {k: v for k, v in comparison.items() if k != "per_target"}
    evaluate.write_json(summary, out_dir / "summary.json")
    paths = [out_dir / "report.md", out_dir / "summary.json", write_csv(comparison, out_dir / "comparison.csv")]
    return paths + write_figures(comparison, out_dir)


def fddp_level(summary_path, metric="rpe_foot"):
    """FDDP's levels for ``figures.learning_curve`` from a ``bench/fddp.py`` summary.json:
    front / back mean RPE [%] and the feasible count in ``metric`` (the foot metric by default)."""
    summary = json.loads(Path(summary_path).read_text())
    s = summary["ours"][metric]
    return {"front_mean_rpe": s["front_mean_rpe"], "back_mean_rpe": s["back_mean_rpe"], "n_feasible": s["n_feasible"]}
