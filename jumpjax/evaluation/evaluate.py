"""The paper's evaluation of saved policies: per-target jumps, summaries, oracle gap and outputs.

``evaluate_policy`` jumps a policy to every target of a set in MJX or in MuJoCo C (the same
actions, the same episode logic) and keeps per-target arrays and the paper's summaries
(reference §6 and §9). ``paper_summary`` applies the same summary to the authors' published
results, so a report can put both side by side. The writers produce what ``eval.py`` leaves in
its output directory: a CSV per evaluation, a JSON summary, a Markdown report and figures.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import time
from pathlib import Path

import jax
import numpy as np

from jumpjax.evaluation import figures, oracle, paper_results
from jumpjax.task import metrics, targets as targets_mod
from jumpjax.jump import mujoco_c, planner
from jumpjax.evaluation.policy import Policy
from jumpjax.jump.reward import COST_NAMES
from jumpjax.jump.simulator import jitted_rollout
from jumpjax.jump.inputs import check_targets

ENGINES = ("mjx", "mujoco")
ENGINE_NAMES = {"mjx": "MJX", "mujoco": "MuJoCo C"}
FLAGS = ("aborted", "singular", "touchdown", "timeout", "ik_clipped", "nonfinite", "late_contact")
PAPER_LAYER = 256  # the paper's default network
_COLUMNS = {"action": planner.ACTION_NAMES, "physical": planner.ACTION_NAMES, "costs": COST_NAMES}


def summarize_jumps(targets, c_end, physical, reward, c0) -> dict:
    """metrics.summarize and action_stats, with the reward's mean and max and its zero count."""
    reward = np.asarray(reward, dtype=float)
    rpe = metrics.rpe(np.asarray(c_end, dtype=float), np.asarray(targets, dtype=float), np.asarray(c0, dtype=float))
    return {**metrics.summarize(rpe, np.asarray(targets, dtype=float)), **metrics.action_stats(physical),
            "reward_mean": float(reward.mean()), "reward_max": float(reward.max()),
            "n_zero_reward": int(np.sum(reward == 0.0)), "n_targets": len(reward)}


def evaluate_policy(policy: Policy, targets, engine: str = "mjx", workers: int = 1) -> dict:
    """Deterministic jumps of ``policy`` to targets (N, 3) in engine 'mjx' or 'mujoco'.

    Returns step, agent, engine, seconds (actions and jumps; the first MJX call of a batch
    shape includes its compile), per_target (target, action, physical, rpe and every JumpRecord
    field: c_end, costs, reward, flags, ...) and summary (``summarize_jumps`` plus n_<flag>
    counts). Both engines jump the same actions, so their difference is the physics alone.
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; expected one of {ENGINES}")
    targets = check_targets(np.asarray(targets, dtype=np.float64))
    start = time.perf_counter()
    actions = np.asarray(policy.act(targets))
    if engine == "mjx":
        records = jitted_rollout(policy.cfg.sim)(policy.hparams.sim, targets, actions).records
    else:
        records = mujoco_c.rollout(policy.hparams.sim, targets, actions, policy.cfg.sim, workers=workers)
    records = jax.device_get(records)
    records = dict({k: np.asarray(v) for k, v in records._asdict().items()},
                   costs=np.stack(records.costs, axis=-1))  # (N, 9), columns costs_<term>
    seconds = time.perf_counter() - start
    physical = planner.action_to_physical(np, actions.astype(np.float64), policy.cfg.sim.action_ranges)
    c0 = np.asarray(policy.cfg.sim.c0)
    per_target = dict(target=targets, action=actions, physical=physical,
                      rpe=metrics.rpe(records["c_end"], targets, c0), **records)
    summary = summarize_jumps(targets, records["c_end"], physical, records["reward"], c0)
    summary.update({f"n_{flag}": int(records[flag].sum()) for flag in FLAGS})
    return dict(step=policy.step, agent=policy.agent, actor=policy.actor, engine=engine, seconds=seconds,
                per_target=per_target, summary=summary)


def evaluate_checkpoint(run_dir, step, agent, targets, engine: str = "mjx") -> dict:
    """``evaluate_policy`` of agent ``agent`` of a run at checkpoint ``step`` (None: the latest)."""
    return evaluate_policy(Policy.load(run_dir, step, agent), targets, engine)


def run_oracle(policy: Policy, targets, iterations=10, population=64, seed=0) -> dict:
    """``oracle.cem_oracle`` in MJX with the policy's simulator parameters, with its summary;
    compile_s (the one compile of its batch shape) is kept apart from seconds (the search)."""
    targets = np.asarray(targets, dtype=np.float64)
    batch = len(targets) * population
    start = time.perf_counter()
    compiled = jitted_rollout(policy.cfg.sim).lower(
        policy.hparams.sim, jax.ShapeDtypeStruct((batch, 3), np.float64), jax.ShapeDtypeStruct((batch, 5), np.float64)
    ).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    result = oracle.cem_oracle(functools.partial(compiled, policy.hparams.sim), targets, jax.random.key(seed),
                               iterations=iterations, population=population, elites=max(1, population // 8))
    result.update(seconds=time.perf_counter() - start, compile_s=compile_s, device=jax.devices()[0].device_kind,
                  summary=metrics.summarize(result["rpe"], targets))
    return result


# ---- the paper's numbers ----------------------------------------------------------------
def paper_summary(episodes: int, layer: int = PAPER_LAYER) -> dict:
    """``summarize_jumps`` of the authors' published test results at a checkpoint."""
    run = paper_results.load_grl(paper_results.grl_path(layer, episodes))
    return summarize_jumps(run["target"], run["c_end"], planner.action_to_physical(np, run["action"]),
                           run["reward"], run["c0"])


def paper_checkpoints(layer: int = PAPER_LAYER) -> list[int]:
    """Episode counts of the published checkpoints; [] when the data directory is missing."""
    try:
        return [int(e) for e in paper_results.paper_curve(layer)["episodes"]]
    except FileNotFoundError:
        return []


def nearest(episodes: int, available: list[int]) -> int:
    return min(available, key=lambda e: (abs(e - episodes), e))


# ---- writers ------------------------------------------------------------------------------
def write_csv(result: dict, path) -> Path:
    """One row per target; vector fields get one column per component, flags are 0/1."""
    columns = {}
    for name, values in result["per_target"].items():
        values = values.astype(int) if values.dtype == bool else values
        if values.ndim == 1:
            columns[name] = values
        else:
            columns.update({f"{name}_{label}": values[:, i] for i, label in enumerate(_COLUMNS.get(name, "xyz"))})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        writer.writerows(zip(*(column.tolist() for column in columns.values())))
    return path


def _finite_or_none(x):
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_or_none(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_json(report: dict, path) -> Path:
    """The report's data (see ``build_report``) as strict JSON (non-finite numbers become null)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_finite_or_none(report), indent=2))
    return path


def build_report(run_dir, targets_spec, results: list[dict], oracle_result: dict | None = None) -> dict:
    """Summaries of every evaluation with the paper's at the nearest published checkpoint, the
    MJX-vs-MuJoCo-C comparison of jumps evaluated in both engines, and the oracle gap. ``actors``
    lists which of the checkpoints' actors were evaluated (``Policy.actor``)."""
    available = paper_checkpoints()
    paper = {e: paper_summary(e) for e in {nearest(r["step"], available) for r in results}} if available else {}
    evaluations = [dict(step=r["step"], agent=r["agent"], engine=r["engine"], seconds=r["seconds"],
                        summary=r["summary"], paper_episodes=nearest(r["step"], available) if available else None)
                   for r in results]
    by_key = {(r["step"], r["agent"], r["engine"]): r for r in results}
    engines = []
    for (step, agent, engine), r in by_key.items():
        other = by_key.get((step, agent, "mujoco"))
        if engine == "mjx" and other is not None:
            a, b = r["per_target"], other["per_target"]
            engines.append(dict(step=step, agent=agent, mjx=r["summary"], mujoco=other["summary"],
                                max_c_end_difference=float(np.abs(a["c_end"] - b["c_end"]).max()),
                                mean_abs_rpe_difference=float(np.abs(a["rpe"] - b["rpe"]).mean())))
    report = dict(run_dir=str(run_dir), targets=targets_spec, n_targets=len(results[0]["per_target"]["rpe"]),
                  jax=jax.__version__, device=jax.devices()[0].device_kind, evaluations=evaluations,
                  paper={str(e): s for e, s in paper.items()}, engines=engines,
                  actors=sorted({r.get("actor", "online") for r in results}))
    if oracle_result is not None:
        gap_keys = ("front_mean_rpe", "back_mean_rpe", "mean_rpe", "median_rpe", "n_feasible")
        report["oracle"] = dict(
            summary=oracle_result["summary"], seconds=oracle_result["seconds"], compile_s=oracle_result["compile_s"],
            device=oracle_result["device"],
            episodes_per_target=oracle_result["budget"],
            gaps=[dict(step=r["step"], agent=r["agent"], engine=r["engine"],
                       **{k: r["summary"][k] - oracle_result["summary"][k] for k in gap_keys}) for r in results])
    return report


def _cell(value, fmt):
    return "n/a" if value is None or (isinstance(value, float) and not math.isfinite(value)) else format(value, fmt)


def _pair(ours, paper, fmt):
    return f"{_cell(ours, fmt)} / {_cell(paper, fmt)}" if paper is not None else _cell(ours, fmt)


_PAPER_COLUMNS = (("front RPE %", "front_mean_rpe", ".2f"), ("back RPE %", "back_mean_rpe", ".2f"),
                  ("mean RPE %", "mean_rpe", ".1f"), ("median RPE %", "median_rpe", ".1f"),
                  ("RPE <= 10 %", "n_feasible", "d"), ("reward mean", "reward_mean", ".0f"),
                  ("zero reward", "n_zero_reward", "d"))
_ACTION_COLUMNS = (("T_th median s", "t_th_median", ".2f"), ("theta median deg", "theta_median_deg", ".0f"),
                   ("r at upper", "r_at_upper_fraction", ".0%"), ("theta_v median deg", "theta_v_median_deg", ".0f"),
                   ("r_v median m/s", "r_v_median", ".2f"))
_ENGINE_ROWS = _PAPER_COLUMNS[:5] + (("reward mean", "reward_mean", ".1f"), ("zero reward", "n_zero_reward", "d"),
                                     ("touchdowns", "n_touchdown", "d"), ("aborted", "n_aborted", "d"))


def _table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def write_markdown(report: dict, path) -> Path:
    """A short report: our numbers beside the paper's, MJX beside MuJoCo C, the oracle gap."""
    paper = {int(e): s for e, s in report["paper"].items()}
    lines = [f"# Evaluation of `{report['run_dir']}`", "",
             f"Targets: `{report['targets']}` ({report['n_targets']} targets); jax {report['jax']} on {report['device']}.",
             ""]
    if report["actors"] != ["online"]:
        lines += [f"Actor: {', '.join(report['actors'])} (TD3's target actor is the Polyak average of the online one).", ""]
    for title, columns in (("Against the paper", _PAPER_COLUMNS), ("Learned actions (§9)", _ACTION_COLUMNS)):
        lines += [f"## {title}", ""]
        if paper:
            lines += [f"Each cell is ours / the paper's (GRL, {PAPER_LAYER} units) at the published checkpoint "
                      "nearest ours; the paper's numbers are over its 726-target grid.", ""]
        else:
            lines += ["The paper's results were not found (see `paper_results.paper_results_dir`).", ""]
        rows = []
        for e in report["evaluations"]:
            theirs = paper.get(e["paper_episodes"])
            episodes = f"{e['step']} / {e['paper_episodes']}" if theirs is not None else str(e["step"])
            rows.append([episodes, str(e["agent"]), ENGINE_NAMES[e["engine"]]] +
                        [_pair(e["summary"][k], theirs[k] if theirs else None, fmt) for _, k, fmt in columns])
        lines += _table(["episodes", "agent", "engine"] + [c for c, _, _ in columns], rows) + [""]
    for e in report["engines"]:
        lines += [f"## MJX and MuJoCo C: checkpoint {e['step']}, agent {e['agent']}", "",
                  f"The same actions in both engines; largest touchdown CoM difference "
                  f"{e['max_c_end_difference'] * 1000:.1f} mm, mean |RPE difference| "
                  f"{100 * e['mean_abs_rpe_difference']:.2f} points.", ""]
        lines += _table(["metric", "MJX", "MuJoCo C"], [[name, _cell(e["mjx"][k], fmt), _cell(e["mujoco"][k], fmt)]
                                                        for name, k, fmt in _ENGINE_ROWS]) + [""]
    if "oracle" in report:
        o = report["oracle"]
        s = o["summary"]
        lines += ["## Oracle: the best of the action space", "",
                  f"CEM on each target, {o['episodes_per_target']} MJX episodes per target, "
                  f"{o['seconds']:.1f} s on {o['device']} ({o['seconds'] / report['n_targets']:.2f} s per target, "
                  f"after a compile of {o['compile_s']:.0f} s; the paper's FDDP takes 7.6 to 17 s per target).", "",
                  f"Oracle: front {_cell(s['front_mean_rpe'], '.2f')} %, back {_cell(s['back_mean_rpe'], '.2f')} %, "
                  f"mean {_cell(s['mean_rpe'], '.1f')} %, targets with RPE <= 10 %: {s['n_feasible']}.", "",
                  "Policy minus oracle (RPE in percentage points, feasible targets as a count):", ""]
        lines += _table(["episodes", "agent", "engine", "front", "back", "mean", "median", "RPE <= 10 %"],
                        [[str(g["step"]), str(g["agent"]), ENGINE_NAMES[g["engine"]]] +
                         [_cell(g[k], "+.2f") for k in ("front_mean_rpe", "back_mean_rpe", "mean_rpe", "median_rpe")] +
                         [_cell(g["n_feasible"], "+d")] for g in o["gaps"]]) + [""]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))
    return path


def _by_agent(results, agent, engine):
    return sorted((r for r in results if r["agent"] == agent and r["engine"] == engine), key=lambda r: r["step"])


def write_learning_curves(results: list[dict], name: str, out_dir) -> list[Path]:
    """``figures.learning_curve`` of the evaluated checkpoints, one figure per engine, the agents
    drawn as the seeds of one run (mean and spread)."""
    agents = sorted({r["agent"] for r in results})
    paths = []
    for engine in sorted({r["engine"] for r in results}):
        seeds = []
        for agent in agents:
            mine = _by_agent(results, agent, engine)
            seeds.append(([r["step"] for r in mine], *([r["summary"][k] for r in mine]
                                                       for k in ("front_mean_rpe", "back_mean_rpe", "n_feasible"))))
        paths += figures.learning_curve({f"{name} ({ENGINE_NAMES[engine]})": seeds},
                                        Path(out_dir) / f"learning_curve_{engine}")
    return paths


def write_feasibility_maps(results: list[dict], out_dir) -> list[Path]:
    """``figures.feasibility_map`` per agent, one panel per checkpoint, for evaluations on the
    726-target grid (others are skipped: the map needs its columns of 6 heights)."""
    grid, engine = targets_mod.test_grid(), results[0]["engine"]
    paths = []
    for agent in sorted({r["agent"] for r in results}):
        mine = _by_agent(results, agent, engine)
        if np.array_equal(mine[0]["per_target"]["target"], grid):
            paths += figures.feasibility_map(grid, {f"{r['step']} episodes": r["per_target"]["rpe"] for r in mine},
                                             Path(out_dir) / f"feasibility_agent_{agent:03d}")
    return paths
