"""GRL against E2E: learning curves and a table from the runs' in-training evaluations.

Each run's ``agent_000/metrics.csv`` holds, on its evaluation rows, ``eval_n_feasible``,
``eval_front_mean_rpe`` and ``eval_back_mean_rpe`` (the 726 grid when ``train.eval_targets`` is
``grid``) beside its clock (``wall_s``) and its counts: GRL counts ``episodes`` (one decision each,
so its env steps are its episodes), E2E ``env_steps`` and ``episodes``. ``bench/e2e_compare.py``
is the command line.
"""

from __future__ import annotations

import csv
import json
import os

import numpy as np

METRICS = (("eval_n_feasible", "targets with RPE <= 10 %"), ("eval_front_mean_rpe", "front RPE %"),
           ("eval_back_mean_rpe", "back RPE %"))
AXES = (("env_steps", "environment steps (GRL: one per episode)"), ("episodes", "episodes"),
        ("wall_s", "training wall clock [s]"))


def label_of(run_dir: str) -> str:
    """GRL, E2E-TD3 or E2E-PPO, from the run's config.json."""
    with open(os.path.join(run_dir, "config.json")) as f:
        data = json.load(f)
    if data.get("method") == "e2e":
        return f"E2E-{data['train']['algo'].upper()}"
    return "GRL"


def load_curve(run_dir: str, label: str | None = None, evals: str | None = None) -> dict:
    """The evaluation rows of agent 0: every axis and metric as float arrays.

    ``evals``: instead of the in-training evaluations, the ``summary.json`` of ``eval.py RUN --all``
    (every kept checkpoint on the same targets, e.g. the grid); each checkpoint's episodes and
    wall clock come from the ``metrics.csv`` row logged at its step.
    """
    path = os.path.join(run_dir, "agent_000", "metrics.csv")
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path} not found: not a trained run directory")
    with open(path) as f:
        rows = list(csv.DictReader(f))
    step_key = "env_steps" if rows and "env_steps" in rows[0] else "episodes"
    label = label or label_of(run_dir)
    if evals is not None:
        summary = _checkpoint_evaluations(evals)
        by_step = {int(float(r[step_key])): r for r in rows}
        missing = [e["step"] for e in summary if int(e["step"]) not in by_step]
        if missing:
            raise ValueError(f"{evals}: no row of {path} was logged at step(s) {missing}: not this run's evaluations")
        logged = [by_step[int(e["step"])] for e in summary]
        curve = {name: np.array([float(e[name.removeprefix("eval_")]) for e in summary]) for name, _ in METRICS}
        curve.update(episodes=np.array([float(r["episodes"]) for r in logged]),
                     wall_s=np.array([float(r["wall_s"]) for r in logged]),
                     env_steps=np.array([float(e["step"]) for e in summary]))
        return dict(curve, label=label, run_dir=run_dir)
    rows = [r for r in rows if r.get("eval_n_feasible", "") != ""]
    if not rows:
        raise ValueError(f"{path} has no evaluation rows (train.eval_every 0?)")
    column = lambda name: np.array([float(r[name]) for r in rows])
    curve = {name: column(name) for name, _ in METRICS}
    curve.update(episodes=column("episodes"), wall_s=column("wall_s"), env_steps=column(step_key))
    return dict(curve, label=label, run_dir=run_dir)


def _checkpoint_evaluations(path: str) -> list[dict]:
    """Agent 0's evaluations in an ``eval.py --all`` summary.json, one engine (MJX where it ran),
    sorted by step, each a flat dict. GRL's file is a report (``{"evaluations": [{..., "summary":
    {metrics}}]}``), E2E's a list of flat rows."""
    with open(path) as f:
        data = json.load(f)
    rows = ([dict(e, **e["summary"]) for e in data["evaluations"]] if isinstance(data, dict) and "evaluations" in data
            else data)
    if not isinstance(rows, list) or not all(isinstance(e, dict) and "step" in e for e in rows):
        raise ValueError(f"{path} is not the summary.json of `eval.py RUN --all`")
    rows = [e for e in rows if e.get("agent", 0) == 0]
    engines = {e.get("engine", "mjx") for e in rows}
    engine = "mjx" if "mjx" in engines else min(engines, default=None)
    rows = sorted((e for e in rows if e.get("engine", "mjx") == engine), key=lambda e: e["step"])
    if not rows:
        raise ValueError(f"{path} holds no evaluation of agent 0")
    return rows


def markdown(curves: list[dict], device: str = "") -> str:
    """One row per run: its last evaluation and what it cost."""
    lines = ["| method | env steps | episodes | wall clock s | RPE <= 10 % | front RPE % | back RPE % |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for c in curves:
        lines.append(f"| {c['label']} | {c['env_steps'][-1]:,.0f} | {c['episodes'][-1]:,.0f} | {c['wall_s'][-1]:,.0f} "
                     f"| {c['eval_n_feasible'][-1]:.0f} | {c['eval_front_mean_rpe'][-1]:.1f} "
                     f"| {c['eval_back_mean_rpe'][-1]:.1f} |")
    return (f"Device: {device}\n\n" if device else "") + "\n".join(lines) + "\n"


def figure(curves: list[dict], path: str) -> str:
    """3 metrics (rows) against env steps, episodes and wall clock (columns), log x."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(len(METRICS), len(AXES), figsize=(13, 9), squeeze=False)
    for i, (metric, metric_label) in enumerate(METRICS):
        for j, (axis, axis_label) in enumerate(AXES):
            ax = axes[i][j]
            for c in curves:
                ax.plot(np.maximum(c[axis], 1), c[metric], marker="o", ms=3, label=c["label"])
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # decades only: no overlapping labels
            ax.set_xlabel(axis_label)
            ax.set_ylabel(metric_label)
            ax.grid(alpha=0.3)
    axes[0][0].legend()
    fig.tight_layout()
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
