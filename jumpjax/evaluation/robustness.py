"""Robustness: a policy's accuracy on robots that differ from its model (``eval.py --perturb``).

Each *condition* is a set of named perturbations (``jumpjax.jump.perturbation``) applied to the
simulated robot while the controller keeps the nominal model. MJX jumps every condition on every
target in one batch (the perturbation travels with each jump); MuJoCo C, the cross-check, runs
them one jump at a time, usually on a subset of the targets. The table gives front and back mean
RPE and the feasible count (RPE <= 10 %) per condition, beside nominal.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import jax
import numpy as np

from jumpjax.evaluation import evaluate
from jumpjax.jump import mujoco_c, perturbation
from jumpjax.jump.simulator import jitted_rollout
from jumpjax.task import metrics

# eval.py --robustness: the standard sweep (one perturbation at a time)
STANDARD_SWEEP = ("mass=0.8", "mass=0.9", "mass=1.1", "mass=1.2", "friction=0.6", "friction=0.8",
                  "kp=0.8", "kp=1.2", "kd=0.8", "kd=1.2", "delay=2", "delay=5", "tau_max=7")
SUMMARY_KEYS = ("front_mean_rpe", "back_mean_rpe", "n_feasible")


def conditions(specs) -> list[tuple[str, dict]]:
    """(label, {name: value}) for nominal and each ``NAME=VALUE[,...]`` spec (checked)."""
    out = [("nominal", {})]
    for spec in specs:
        values = perturbation.parse(spec)
        label = perturbation.describe(values)
        if label != "nominal" and label not in [c[0] for c in out]:
            out.append((label, values))
    return out


def evaluate_conditions(policy, targets, conds, engine: str = "mjx", workers: int = 1) -> dict:
    """Jumps of ``policy`` to ``targets`` under each condition; returns {label: summary} plus
    seconds. In MJX all conditions go in one batch (one compile for the shape)."""
    sim_cfg = dataclasses.replace(policy.cfg.sim, randomize="")  # training-time DR plays no part here
    targets = np.asarray(targets, dtype=np.float64)
    actions = np.asarray(policy.act(targets), dtype=np.float64)
    perts = [perturbation.make(values, sim_cfg) for _, values in conds]
    n = len(targets)
    batch = perturbation.stack([p for p in perts for _ in range(n)])
    all_targets, all_actions = np.tile(targets, (len(conds), 1)), np.tile(actions, (len(conds), 1))
    start = time.perf_counter()
    if engine == "mjx":
        records = jax.device_get(jitted_rollout(sim_cfg)(policy.hparams.sim, all_targets, all_actions, batch).records)
    elif engine == "mujoco":
        records = mujoco_c.rollout(policy.hparams.sim, all_targets, all_actions, sim_cfg, workers=workers,
                                   perturbation=batch)
    else:
        raise ValueError(f"unknown engine {engine!r}; expected one of {evaluate.ENGINES}")
    seconds = time.perf_counter() - start
    c0 = np.asarray(sim_cfg.c0)
    summaries, rpe = {}, {}
    for k, (label, _) in enumerate(conds):
        part = slice(k * n, (k + 1) * n)
        c_end = np.asarray(records.c_end)[part]
        rpe[label] = metrics.rpe(c_end, targets, c0)
        s = metrics.summarize(rpe[label], targets)
        summaries[label] = {key: s[key] for key in SUMMARY_KEYS}
    return dict(engine=engine, n_targets=n, seconds=seconds, summary=summaries, rpe=rpe)


def aggregate(results: list[dict]) -> dict:
    """Mean and sample SD over agents (results of ``evaluate_conditions``, one per agent) of each
    condition's summary and of its change from nominal."""
    labels = list(results[0]["summary"])
    table = {}
    for label in labels:
        row = {}
        for key in SUMMARY_KEYS:
            values = np.array([r["summary"][label][key] for r in results], dtype=float)
            deltas = values - np.array([r["summary"]["nominal"][key] for r in results], dtype=float)
            sd = lambda x: float(np.std(x, ddof=1)) if len(x) > 1 else float("nan")
            row[key] = dict(mean=float(values.mean()), sd=sd(values), delta=float(deltas.mean()), delta_sd=sd(deltas))
        table[label] = row
    return table


def markdown(table: dict, title: str) -> str:
    def cell(entry, digits):
        sd = "" if np.isnan(entry["sd"]) else f" ± {entry['sd']:.{digits}f}"
        return f"{entry['mean']:.{digits}f}{sd} ({entry['delta']:+.{digits}f})"

    lines = [f"### {title}", "", "| condition | front RPE % (change) | back RPE % (change) | RPE ≤ 10 % (change) |",
             "|---|---|---|---|"]
    for label, row in table.items():
        lines.append(f"| {label} | {cell(row['front_mean_rpe'], 1)} | {cell(row['back_mean_rpe'], 1)} | "
                     f"{cell(row['n_feasible'], 0)} |")
    return "\n".join(lines) + "\n"


def figure(tables: dict[str, dict], path) -> Path:
    """Change of front RPE, back RPE and feasible count from nominal per condition, one bar group
    per table (e.g. per engine or per policy)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [lab for lab in next(iter(tables.values())) if lab != "nominal"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 0.35 * len(labels) + 1.6), sharey=True)
    width = 0.8 / len(tables)
    y = np.arange(len(labels))
    for i, (name, table) in enumerate(tables.items()):
        for ax, key in zip(axes, SUMMARY_KEYS):
            ax.barh(y + i * width, [table[lab][key]["delta"] for lab in labels], width,
                    xerr=[np.nan_to_num(table[lab][key]["delta_sd"]) for lab in labels], label=name)
    for ax, title in zip(axes, ("front RPE change [points]", "back RPE change [points]", "feasible change [targets]")):
        ax.axvline(0, color="k", lw=0.8)
        ax.set_title(title, fontsize=10)
    axes[0].set_yticks(y + 0.4 - width / 2, labels)
    axes[0].invert_yaxis()
    axes[-1].legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write(tables: dict[str, dict], raw: dict, out) -> list[Path]:
    """robustness.json (tables and per-agent summaries), robustness.md and robustness.png."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    json_path = out / "robustness.json"
    json_path.write_text(json.dumps(dict(tables=tables, runs=raw), indent=1))
    md_path = out / "robustness.md"
    md_path.write_text("\n".join(markdown(t, name) for name, t in tables.items()))
    return [json_path, md_path, figure(tables, out / "robustness.png")]
