"""The FDDP baseline on a target set: solve, replay in MuJoCo C, and compare with the authors' FDDP.

  python bench/fddp.py --targets grid --workers 2 --out results/fddp_grid
  python bench/fddp.py --targets random:20:0 --out /tmp/fddp_random
  python bench/fddp.py --targets grid --every 6 --out results/fddp_grid   # a stratified subset

Targets run in parallel worker processes; each finished target is appended to OUT/targets.csv at
once, so an interrupted run resumes from it (same command). OUT/summary.json and OUT/report.md
hold the front/back mean RPE (the project's CoM metric and the reference's foot metric), the
feasible count and the mean solve time, beside the authors' published FDDP results (computed on
the same targets when the set is the grid or a subset of it). Needs the extra: pip install -e ".[fddp]".
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import multiprocessing
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

DEFAULT_OUT = "results/fddp_grid"
PAPER_QUOTED = {"front_mean_rpe": 16.0, "back_mean_rpe": 51.7, "n_feasible": 165,
                "front_mean_solve_time": 7.6, "back_mean_solve_time": 17.0}


def select_targets(spec, every=1, cfg=None):
    """(indices into the spec's target list, targets), every ``every``-th one; ValueError if malformed."""
    from jumpjax.baselines import fddp
    from jumpjax.task.targets import load_targets

    if every < 1:
        raise ValueError(f"--every must be a positive integer, got {every}")
    targets = np.asarray(load_targets(spec), dtype=float)
    if targets.ndim != 2 or targets.shape[1] != 3:
        raise ValueError(f"targets {spec!r}: expected (N, 3) x, y, z rows, got shape {targets.shape}")
    indices = np.arange(0, len(targets), every)
    from jumpjax.jump.config import SimConfig

    cfg = cfg or SimConfig()
    robot = fddp.PinocchioMonopod()
    x0 = fddp.start_state(robot, cfg)
    for i in indices:
        try:
            fddp.plan_jump(robot, x0, targets[i], cfg)
        except ValueError as error:
            raise ValueError(f"target #{i} of {spec!r}: {error}") from None
    return indices, targets[indices]


def repair_tail(path):
    """Drops a last line cut short by an interrupted write (no final newline), so that a resumed
    run appends whole rows; returns whether it did. That target is simply evaluated again."""
    if not path.is_file() or path.stat().st_size == 0:
        return False
    with path.open("rb+") as file:
        data = file.read()
        if data.endswith(b"\n"):
            return False
        file.truncate(data.rfind(b"\n") + 1)
    return True


def read_rows(path):
    """Rows of an existing per-target CSV, as dicts of floats (booleans as 0/1)."""
    if not path.is_file():
        return []
    with path.open() as file:
        reader = csv.DictReader(file)
        return [{k: _number(v) for k, v in row.items()} for row in reader]


def _number(text):
    if text in ("True", "False"):
        return float(text == "True")
    return float(text)


def evaluation_order(n, stride=11):
    """0, k, 2k, ..., then 1, 1 + k, ...: every prefix is spread over the whole (sorted) target list,
    so the ETA is representative and a run stopped early leaves a stratified subset."""
    return sorted(range(n), key=lambda i: (i % stride, i))


def run(indices, targets, out, workers, job_options, max_minutes=None):
    """Evaluates the targets not yet in OUT/targets.csv, in ``evaluation_order``.

    Stops launching targets after ``max_minutes``. Returns (rows of the evaluated targets, in
    ``indices`` order, with their positions in ``indices``; this session's wall clock [s]).
    """
    from tqdm import tqdm

    from jumpjax.baselines import fddp

    out.mkdir(parents=True, exist_ok=True)
    if job_options.get("keep_references"):
        (out / "references").mkdir(exist_ok=True)
    path = out / "targets.csv"
    if repair_tail(path):
        print(f"{path}: dropped a row cut short by an interrupted write", file=sys.stderr)
    wanted = dict(zip(indices.tolist(), targets))
    done = {}
    for row in read_rows(path):
        index = int(row["index"])
        if index in wanted:
            if not np.allclose([row["x"], row["y"], row["z"]], wanted[index], atol=1e-6):
                raise ValueError(f"{path}: target #{index} differs from this target set's; use another --out")
            done[index] = row
    order = [indices[k] for k in evaluation_order(len(indices))]
    jobs = [(int(i), wanted[int(i)], job_options) for i in order if int(i) not in done]
    if jobs and path.is_file() and path.stat().st_size:
        with path.open() as file:
            header = file.readline().strip().split(",")
        if header != list(fddp.RESULT_FIELDS):
            raise ValueError(f"{path} has other columns than this version writes; use another --out")
    start = time.perf_counter()
    new_file = not path.is_file() or not path.stat().st_size
    with path.open("a", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=fddp.RESULT_FIELDS)
        if new_file:
            writer.writeheader()
        bar = tqdm(total=len(indices), initial=len(done), desc="FDDP", unit="target", dynamic_ncols=True)
        pool = None  # no process is started when nothing is left to evaluate
        if jobs:
            pool = multiprocessing.get_context("spawn").Pool(min(workers, len(jobs)), initializer=fddp.init_worker)
        try:
            for result in pool.imap_unordered(fddp.evaluate_job, jobs) if pool else ():
                row = result
                if job_options.get("keep_references"):
                    row, references = result
                    if references is not None:
                        np.savez_compressed(out / "references" / f"{row['index']}.npz", **references._asdict())
                writer.writerow({k: f"{v:.7g}" if isinstance(v, float) else v for k, v in row.items()})
                file.flush()
                done[int(row["index"])] = {k: float(v) for k, v in row.items()}
                bar.set_postfix(solve=f"{row['elapsed']:.1f}s", it=row["iterations"],
                                rpe=f"{100 * row['rpe_foot']:.0f}%")
                bar.update()
                if max_minutes is not None and time.perf_counter() - start > 60 * max_minutes:
                    bar.write(f"--max-minutes {max_minutes} reached: stopping with {len(done)} targets done")
                    break
        finally:
            if pool:
                pool.terminate()
                pool.join()
            bar.close()
    positions = [k for k, i in enumerate(indices.tolist()) if i in done]
    return [done[int(indices[k])] for k in positions], np.array(positions, dtype=int), time.perf_counter() - start


def replay_all_in_mjx(out, rows, targets, cfg, chunk=64):
    """Replays every saved solution in MJX (both starts); writes OUT/mjx.csv, returns its summary."""
    import jax

    jax.config.update("jax_enable_x64", cfg.float64)
    from jumpjax.task import metrics
    from jumpjax.baselines import fddp

    saved = [(k, out / "references" / f"{int(row['index'])}.npz") for k, row in enumerate(rows)]
    saved = [(k, path) for k, path in saved if path.is_file()]
    if not saved:
        return None
    load = lambda path: fddp.References(**{name: value[()] if value.ndim == 0 else value
                                           for name, value in np.load(path).items()})
    start = time.perf_counter()
    results = {}
    for replay_start in fddp.REPLAY_STARTS:
        replays = []
        for first in range(0, len(saved), chunk):
            part = [load(path) for _, path in saved[first:first + chunk]]
            padded = part + [part[-1]] * (chunk - len(part))  # one compiled batch size
            replays += fddp.replay_mjx(padded, cfg, start=replay_start)[:len(part)]
        results[replay_start] = replays
    seconds = time.perf_counter() - start
    fields = ["index", "touchdown", "com_x", "com_y", "com_z", "foot_x", "foot_y", "foot_z", "rpe_com", "rpe_foot",
              "gap_to_mujoco_c", "plan_start_rpe_com", "plan_start_rpe_foot"]
    table = []
    for (k, _), replay, plan_replay in zip(saved, results["simulator"], results["plan"]):
        row, target = rows[k], targets[k]
        c_foot = np.array([row["foot_x"], row["foot_y"], row["foot_z"]])
        table.append({
            "index": int(row["index"]), "touchdown": replay.touchdown,
            **{f"com_{a}": v for a, v in zip("xyz", replay.com)}, **{f"foot_{a}": v for a, v in zip("xyz", replay.foot)},
            "rpe_com": float(metrics.rpe(replay.com, target, np.asarray(cfg.c0))),
            "rpe_foot": float(fddp.foot_rpe(replay.foot, target)),
            "gap_to_mujoco_c": float(np.linalg.norm(replay.foot - c_foot)),
            "plan_start_rpe_com": float(metrics.rpe(plan_replay.com, target, np.asarray(cfg.c0))),
            "plan_start_rpe_foot": float(fddp.foot_rpe(plan_replay.foot, target)),
        })
    with (out / "mjx.csv").open("w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=fields)
        writer.writeheader()
        writer.writerows({k: f"{v:.7g}" if isinstance(v, float) else v for k, v in r.items()} for r in table)
    positions = [k for k, _ in saved]
    column = lambda name: np.array([r[name] for r in table])
    subset = targets[positions]
    pick = lambda s: {k: s[k] for k in ("front_mean_rpe", "back_mean_rpe", "n_feasible")}
    gaps = column("gap_to_mujoco_c")
    return {"n_targets": len(table), "seconds": seconds, "solver_iterations": cfg.solver_iterations,
            "rpe_foot": pick(metrics.summarize(column("rpe_foot"), subset)),
            "rpe_com": pick(metrics.summarize(column("rpe_com"), subset)),
            "plan_start_rpe_foot": pick(metrics.summarize(column("plan_start_rpe_foot"), subset)),
            "median_gap_to_mujoco_c": float(np.median(gaps)), "n_gap_over_1cm": int(np.sum(gaps > 0.01))}


def check_run_settings(out, settings):
    """OUT/run.json records the settings of the first session; a resumed run must use the same."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "run.json"
    if path.is_file():
        previous = json.loads(path.read_text())
        if previous != settings:
            raise ValueError(f"{out} was started with {previous}, not {settings}; resume with those or use another --out")
    else:
        path.write_text(json.dumps(settings, indent=2) + "\n")


def provenance(cfg):
    """Code version, the replay physics and its release state (the physics may change between commits)."""
    import subprocess

    import mujoco

    from jumpjax.jump.model import load

    root = Path(__file__).resolve().parents[1]

    def git(*command):
        try:
            return subprocess.run(["git", *command], cwd=root, capture_output=True, text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return "unknown"

    data = load(cfg).new_data()
    return {"git_head": git("rev-parse", "HEAD"),
            "uncommitted_jumpjax_files": git("status", "--porcelain", "--", "jumpjax").splitlines(),
            "sim_config": repr(cfg), "mujoco": mujoco.__version__,
            "release_qpos": data.qpos.round(6).tolist(), "release_qvel": data.qvel.round(6).tolist()}


def log_session(out, wall_clock, args):
    """Appends this invocation to OUT/sessions.jsonl; returns the wall clock summed over all of them."""
    path = out / "sessions.jsonl"
    entry = {"end": time.strftime("%Y-%m-%d %H:%M:%S"), "wall_clock_s": wall_clock, "workers": args.workers,
             "load_average": list(os.getloadavg())}
    with path.open("a") as file:
        file.write(json.dumps(entry) + "\n")
    return sum(json.loads(line)["wall_clock_s"] for line in path.read_text().splitlines() if line.strip())


def summarize(rows, targets, indices, spec, wall_clock, workers, max_iterations):
    """Our summary beside the authors' (recomputed on the same grid targets when available)."""
    from jumpjax.task import metrics
    from jumpjax.evaluation.paper_results import load_fddp, paper_results_dir
    from jumpjax.task.targets import back_mask, front_mask

    column = lambda name: np.array([row[name] for row in rows])
    front, back = front_mask(targets), back_mask(targets)

    def ours(rpe_name):
        s = metrics.summarize(column(rpe_name), targets)
        return {k: s[k] for k in ("front_mean_rpe", "back_mean_rpe", "mean_rpe", "median_rpe", "n_feasible",
                                  "n_nonfinite")}

    elapsed, iterations = column("elapsed"), column("iterations")
    cpu = column("cpu_time") if rows and "cpu_time" in rows[0] else np.full(len(rows), math.nan)
    summary = {
        "targets": spec, "n_targets": len(rows), "n_front": int(front.sum()), "n_back": int(back.sum()),
        "ours": {
            "rpe_foot": ours("rpe_foot"),  # the reference's FDDP metric (the paper's numbers)
            "rpe_com": ours("rpe_com"),  # the project's metric (GRL)
            "plan_start_rpe_foot": ours("plan_start_rpe_foot"),
            "plan_start_rpe_com": ours("plan_start_rpe_com"),
            "front_mean_solve_time": float(elapsed[front].mean()) if front.any() else math.nan,
            "back_mean_solve_time": float(elapsed[back].mean()) if back.any() else math.nan,
            "front_mean_cpu_time": float(cpu[front].mean()) if front.any() else math.nan,
            "back_mean_cpu_time": float(cpu[back].mean()) if back.any() else math.nan,
            "mean_solve_time": float(elapsed.mean()),
            "median_solve_time": float(np.median(elapsed)),
            "mean_iterations": float(iterations.mean()),
            "n_converged": int(column("converged").sum()),
            "n_hit_cap": int(column("hit_cap").sum()),
            "n_touchdown": int(column("touchdown").sum()),
            "median_touchdown_gap": float(np.nanmedian(column("touchdown_gap"))),
            "n_touchdown_gap_over_5cm": int(np.sum(column("touchdown_gap") > 0.05)),
            "plan_start_median_touchdown_gap": float(np.nanmedian(column("plan_start_touchdown_gap"))),
            "plan_start_n_touchdown_gap_over_5cm": int(np.sum(column("plan_start_touchdown_gap") > 0.05)),
        },
        "max_iterations": max_iterations,
        "wall_clock_s": wall_clock,
        "workers": workers,
        "hardware": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                     "load_average": list(os.getloadavg()), "python": sys.version.split()[0]},
        "paper_quoted": PAPER_QUOTED,
    }
    try:
        paper = load_fddp(paper_results_dir() / "fddp_test_optim.csv")
    except (FileNotFoundError, ValueError) as error:
        summary["paper_same_targets"] = f"unavailable: {error}"
        return summary
    if spec == "grid" and len(paper["target"]) == 726:
        matched = np.allclose(paper["target"][indices], targets, atol=1e-5)
        if matched:
            s = metrics.summarize(paper["rpe"][indices], targets)
            t = paper["solve_time"][indices]
            summary["paper_same_targets"] = {
                "front_mean_rpe": s["front_mean_rpe"], "back_mean_rpe": s["back_mean_rpe"],
                "n_feasible": s["n_feasible"], "mean_iterations": float(paper["n_iter"][indices].mean()),
                "n_hit_cap": int(np.sum(paper["n_iter"][indices] >= 250)),
                "front_mean_solve_time": float(t[front].mean()) if front.any() else math.nan,
                "back_mean_solve_time": float(t[back].mean()) if back.any() else math.nan,
            }
    return summary


def report(summary):
    """report.md: our FDDP beside the authors' FDDP."""
    o, p = summary["ours"], summary.get("paper_same_targets")
    p = p if isinstance(p, dict) else None
    q = summary["paper_quoted"]
    f = lambda v, spec=".1f": "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)
    lines = [
        "# FDDP baseline: ours (Crocoddyl on monopod.xml, replayed in MuJoCo C) vs the authors'",
        "",
        f"Targets: `{summary['targets']}`, {summary['n_targets']} of {summary['n_requested']} evaluated ({summary['n_front']} front, "
        f"{summary['n_back']} back under the paper's masks). FDDP: at most {summary['max_iterations']} iterations, "
        f"th_stop {summary['stop_threshold']:g}.",
        "",
        "Replay in MuJoCo C from the simulator's release state (as GRL), and, in the last rows, from the "
        "optimiser's own x0" + (f"; SimConfig overrides {summary['sim_overrides']}" if summary["sim_overrides"]
                                else "; default SimConfig") + ".",
        "RPE in %, solve time in s per target (problem construction + FDDP solve, wall clock; the CPU time of "
        f"the solving process was front {f(summary['ours']['front_mean_cpu_time'], '.2f')} s, back "
        f"{f(summary['ours']['back_mean_cpu_time'], '.2f')} s).",
        "",
        "| | front RPE | back RPE | feasible (RPE ≤ 10 %) | front solve time | back solve time |",
        "|---|---|---|---|---|---|",
        f"| ours, foot metric (the paper's FDDP metric) | {f(o['rpe_foot']['front_mean_rpe'])} | "
        f"{f(o['rpe_foot']['back_mean_rpe'])} | {o['rpe_foot']['n_feasible']} | "
        f"{f(o['front_mean_solve_time'], '.2f')} | {f(o['back_mean_solve_time'], '.2f')} |",
        f"| ours, CoM metric (the project's GRL metric) | {f(o['rpe_com']['front_mean_rpe'])} | "
        f"{f(o['rpe_com']['back_mean_rpe'])} | {o['rpe_com']['n_feasible']} | | |",
    ]
    if p:
        lines.append(f"| authors, same targets (foot metric) | {f(p['front_mean_rpe'])} | {f(p['back_mean_rpe'])} | "
                     f"{p['n_feasible']} | {f(p['front_mean_solve_time'], '.2f')} | "
                     f"{f(p['back_mean_solve_time'], '.2f')} |")
    lines += [
        f"| ours, foot metric, replay from the optimiser's x0 | {f(o['plan_start_rpe_foot']['front_mean_rpe'])} | "
        f"{f(o['plan_start_rpe_foot']['back_mean_rpe'])} | {o['plan_start_rpe_foot']['n_feasible']} | | |",
        f"| ours, CoM metric, replay from the optimiser's x0 | {f(o['plan_start_rpe_com']['front_mean_rpe'])} | "
        f"{f(o['plan_start_rpe_com']['back_mean_rpe'])} | {o['plan_start_rpe_com']['n_feasible']} | | |",
        f"| authors, full grid as published | {q['front_mean_rpe']} | {q['back_mean_rpe']} | {q['n_feasible']} | "
        f"{q['front_mean_solve_time']} | {q['back_mean_solve_time']} |",
        "",
        f"Solver: mean {f(o['mean_iterations'])} iterations, {o['n_converged']} converged, {o['n_hit_cap']} stopped "
        f"at the cap" + (f" (authors on the same targets: mean {f(p['mean_iterations'])}, {p['n_hit_cap']} at the cap)"
                         if p else "") + ".",
        f"Replay: {o['n_touchdown']} touchdowns; median distance between the replayed and the optimiser's touchdown "
        f"foot {f(100 * o['median_touchdown_gap'])} cm, {o['n_touchdown_gap_over_5cm']} above 5 cm (from the optimiser's x0: "
        f"{f(100 * o['plan_start_median_touchdown_gap'])} cm, {o['plan_start_n_touchdown_gap_over_5cm']} above 5 cm).",
    ]
    m = summary.get("mjx")
    if m:
        lines += [
            "",
            f"MJX replay ({m['n_targets']} solutions, {m['solver_iterations']} Newton iterations, {f(m['seconds'], '.0f')} s): "
            f"foot RPE front {f(m['rpe_foot']['front_mean_rpe'])} / back {f(m['rpe_foot']['back_mean_rpe'])} %, "
            f"{m['rpe_foot']['n_feasible']} feasible; CoM RPE front {f(m['rpe_com']['front_mean_rpe'])} / back "
            f"{f(m['rpe_com']['back_mean_rpe'])} %; touchdown foot vs MuJoCo C: median "
            f"{f(100 * m['median_gap_to_mujoco_c'], '.2f')} cm, {m['n_gap_over_1cm']} above 1 cm.",
        ]
    lines += [
        "",
        f"Wall clock of the whole run (all resumed sessions): {f(summary['wall_clock_s'] / 60)} min with {summary['workers']} worker(s) on "
        f"{summary['hardware']['cores']} cores ({summary['hardware']['cpu']}), load average at the end "
        f"{', '.join(f'{x:.2f}' for x in summary['hardware']['load_average'])}.",
        "",
        "The foot metric is ||p_foot,TD - (c_tg - (0, 0, 0.25))|| / ||c_tg - (0, 0, 0.25)|| (reference §6): the in-place "
        "target is infinite and left out of the means. The CoM metric is `jumpjax.task.metrics.rpe` of the CoM at "
        "touchdown, as for GRL.",
    ]
    return "\n".join(lines) + "\n"


def sim_config(assignments):
    """SimConfig with ``KEY=VALUE`` overrides (VALUE a Python literal, else a string)."""
    import ast
    import dataclasses

    from jumpjax.jump.config import SimConfig

    fields = {f.name for f in dataclasses.fields(SimConfig)}
    changes = {}
    for assignment in assignments:
        key, sep, text = assignment.partition("=")
        if not sep or key not in fields:
            raise ValueError(f"--sim {assignment!r}: expected KEY=VALUE with KEY one of {sorted(fields)}")
        try:
            changes[key] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            changes[key] = text
    return SimConfig(**changes)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--targets", default="grid", help="grid, random:N:SEED or a file of x, y, z rows")
    parser.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    parser.add_argument("--out", default=DEFAULT_OUT, help="output directory (targets.csv, summary.json, report.md)")
    parser.add_argument("--every", type=int, default=1, help="evaluate every k-th target only (stratified subset)")
    parser.add_argument("--max-iterations", type=int, default=None, help="FDDP iteration cap (default 250)")
    parser.add_argument("--stop-threshold", type=float, default=None,
                        help="FDDP th_stop (default Crocoddyl's 1e-9, as the authors)")
    parser.add_argument("--max-minutes", type=float, default=None,
                        help="stop after this long; the targets done so far are a stratified subset")
    parser.add_argument("--mjx", action="store_true",
                        help="also replay every solution in MJX (saves OUT/references/*.npz, writes OUT/mjx.csv)")
    parser.add_argument("--sim", action="append", default=[], metavar="KEY=VALUE",
                        help="SimConfig override for the replay physics (repeatable)")
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        from jumpjax.baselines import fddp
    except ImportError as error:
        sys.exit(f"bench/fddp.py needs the fddp extra (pip install -e '.[fddp]'): {error}")
    try:
        cfg = sim_config(args.sim)
        indices, targets = select_targets(args.targets, args.every, cfg)
    except (ValueError, TypeError, FileNotFoundError) as error:
        sys.exit(f"error: {error}")
    options = {"cfg": cfg, "max_iterations": args.max_iterations or fddp.MAX_ITERATIONS,
               "stop_threshold": args.stop_threshold or fddp.STOP_THRESHOLD, "keep_references": args.mjx}
    out = Path(args.out)
    try:
        check_run_settings(out, {"targets": args.targets, "every": args.every, "sim": args.sim,
                                 "max_iterations": options["max_iterations"],
                                 "stop_threshold": options["stop_threshold"]})
    except ValueError as error:
        sys.exit(f"error: {error}")
    session_start = time.perf_counter()
    try:
        rows, positions, wall_clock = run(indices, targets, out, args.workers, options, args.max_minutes)
    except ValueError as error:  # an OUT/targets.csv of another target set or version
        sys.exit(f"error: {error}")
    except KeyboardInterrupt:  # the finished targets are in OUT/targets.csv; count this session's time
        log_session(out, time.perf_counter() - session_start, args)
        print(f"\ninterrupted: {len(read_rows(out / 'targets.csv'))} of {len(indices)} targets saved in "
              f"{out / 'targets.csv'}; the same command resumes", file=sys.stderr)
        sys.exit(130)
    if not rows:
        sys.exit("no target evaluated")
    wall_clock = log_session(out, wall_clock, args)
    summary = summarize(rows, targets[positions], indices[positions], args.targets, wall_clock, args.workers,
                        options["max_iterations"])
    summary.update(stop_threshold=options["stop_threshold"], n_requested=len(indices), every=args.every, sim_overrides=args.sim, provenance=provenance(cfg))
    if args.mjx:
        summary["mjx"] = replay_all_in_mjx(out, rows, targets[positions], cfg)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "report.md").write_text(report(summary))
    print(report(summary))


if __name__ == "__main__":
    main()
