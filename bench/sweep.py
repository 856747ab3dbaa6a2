"""The accuracy study of issue 12 as one command: cells of `--set` overrides, seeds vmapped, a table.

  python bench/sweep.py list                                            # the cells and their programs
  python bench/sweep.py run --study runs/study --cells reference,twin --budget 25k --seeds 4
  python bench/sweep.py run --study runs/study --cells reference,twin --budget 25k --resume  # after a kill
  python bench/sweep.py summarise runs/study                            # the table, from the run dirs

A cell is a set of config overrides (``STUDY``). Cells whose static overrides (those that change
shapes or the program: critic mode, widths, batch size, updates per episode, ...) are the same
form one *program*: one run directory where every cell's traced overrides (learning rates,
noise) are agents next to the seeds, all vmapped in one compiled program. Each program runs in
its own process (``_train``: ``Experiment`` as ``train.py`` uses it), then its final actors are
evaluated on ``random:N:SEED`` too. ``summarise`` reads only the run directories (config.json,
result.json, eval_random.json, study.json) and writes mean ± sample SD over the seeds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

RUN = "run"  # = jumpjax.runs.run_config.RUN (imported late, see _train): the run's learned episodes


@dataclasses.dataclass(frozen=True)
class Cell:
    """One point of the study: a name and its overrides (``section.field`` -> value)."""

    name: str
    overrides: dict
    note: str = ""


# Exploration std 0.4 -> 0.1 linearly over the run's learned episodes.
NOISE_DECAY = {"td3.expl_noise_final": 0.1, "td3.expl_noise_decay": RUN}
# The previous `best` preset's schedule: the decaying noise with 2 updates per episode.
NOISE_DECAY_UPDATES2 = {**NOISE_DECAY, "train.updates_per_episode": 2.0}
# The `best` preset on top of `fast` (run_config.PRESETS): LayerNorm in the critic, the decaying noise.
BEST = {"td3.critic_layernorm": True, **NOISE_DECAY}

# The accurate solver settings (= jumpjax.jump.config.ACCURATE_SOLVER): float64, Newton 4, line search 4.
ACCURATE = {"sim.float64": True, "sim.solver": "newton", "sim.solver_iterations": 4, "sim.ls_iterations": 4}

# Training targets over the test grid's extent (the reference's cylinder is r <= 0.65, z <= 0.5).
GRID_EXTENT = {"train.target_r_max": 0.78, "train.target_z_range": (0.25, 0.6)}

# The study's cells (issue 12): one axis at a time away from the reference (the paper preset).
STUDY = (
    Cell("reference", {}, "the paper preset"),
    Cell("twin", {"td3.critic": "twin"}, "clipped double-Q, target smoothing, grad clip 5"),
    Cell("updates2", {"train.updates_per_episode": 2.0}),
    Cell("layernorm", {"td3.critic_layernorm": True}, "LayerNorm in the critic's hidden layers"),
    Cell("updates4", {"train.updates_per_episode": 4.0}),
    Cell("normalize", {"train.normalize_obs": True}),
    Cell("lr3e-4", {"td3.lr": 3e-4}, "both learning rates"),
    Cell("noise0.2", {"td3.expl_noise": 0.2}),
    Cell("noise_decay", NOISE_DECAY, "0.4 -> 0.1 over the run"),
    Cell("noise_decay_updates2", NOISE_DECAY_UPDATES2,
         "noise_decay with 2 updates per episode, the previous best (all traced: the reference's program)"),
    Cell("noise_decay_updates2_lr3e-4", {**NOISE_DECAY_UPDATES2, "td3.lr": 3e-4},
         "the previous best's schedule with both learning rates at 3e-4 (traced)"),
    Cell("layernorm_noise_decay", BEST, "layernorm with noise_decay's schedule, the best preset: one program with layernorm"),
    Cell("layernorm_noise_decay_updates2", {**BEST, "train.updates_per_episode": 2.0},
         "the best preset with 2 updates per episode: one program with layernorm"),
    Cell("reward_scale0.01", {"td3.reward_scale": 0.01},
         "the critic regresses rewards / 100 (traced): does a well-scaled target do what LayerNorm does?"),
    Cell("batch1024", {"td3.batch_size": 1024}),
    Cell("repeat1", {"train.target_repeat": 1}),
    Cell("width128", {"td3.hidden": 128}),
    Cell("width512", {"td3.hidden": 512}),
    Cell("cylinder", GRID_EXTENT, "training targets over the test grid's extent (r <= 0.78, z <= 0.6)"),
    Cell("layernorm_noise_decay_cylinder", {**BEST, **GRID_EXTENT},
         "the best preset trained over the grid's extent: one program with layernorm"),
    Cell("accurate", ACCURATE,
         "trained with the accurate settings (float64, Newton 4/4): the check of a fast preset (a no-op on paper)"),
    Cell("slots1000", {"train.batch_jumps": 1000}, "B = 1000 pool slots (GPU default 5000): actions ~1000 updates old"),
    Cell("slots1000_cylinder", {"train.batch_jumps": 1000, **GRID_EXTENT},
         "B = 1000 and the wider training cylinder: one program with slots1000"),
    Cell("layernorm_noise_decay_slots1000", {**BEST, "train.batch_jumps": 1000},
         "the best preset with B = 1000 pool slots (GPU default 5000): fresher actions, more pool iterations"),
    Cell("layernorm_noise_decay_slots250", {**BEST, "train.batch_jumps": 250},
         "the best preset with B = 250 pool slots: nearer the CPU's 125, whose best met the paper within 25k"),
    Cell("layernorm_noise_decay_closed_form", {**BEST, "sim.ik": "closed_form"},
         "the best preset with the CPU presets' closed-form IK (GPU: B 5000): the IK's share of the CPU's 25k result"),
    Cell("layernorm_noise_decay_accurate", {**BEST, **ACCURATE},
         "the best preset trained with the accurate settings: issue 8's fast-mode check on the preset users train"),
    Cell("layernorm_noise_decay_newton2", {**BEST, "sim.solver_iterations": 2},
         "the best preset trained with 2 Newton iterations (fast: 3): issue 8's check of a cheaper step"),
    Cell("layernorm_noise_decay_newton1", {**BEST, "sim.solver_iterations": 1},
         "the best preset trained with 1 Newton iteration (the old fast mode): issue 8's check of the cheapest step"),
    Cell("layernorm_noise_decay_lr_decay", {**BEST, "td3.lr_final_scale": 0.1, "td3.lr_decay": RUN},
         "the best preset with both learning rates decaying linearly to 0.1x over the run's updates (traced)"),
    Cell("layernorm_noise_decay_batch1024", {**BEST, "td3.batch_size": 1024},
         "the best preset with 1024 transitions per update (256 in the reference): a less noisy gradient"),
    Cell("layernorm_noise_decay_twin", {**BEST, "td3.critic": "twin"},
         "the best preset with the clipped double-Q critic: the CPU study's open question (does it pay at 100k?)"),
    Cell("layernorm_noise_decay_repeat1", {**BEST, "train.target_repeat": 1},
         "the best preset with a new target every episode (the reference repeats each 6 times)"),
)
FIRST = ("reference", "twin", "updates2", "layernorm")  # bench/gpu_sweep.sh's default

# budget -> (preset, overrides, random evaluation targets); an integer budget is the paper preset
# with that many episodes. "smoke" is a CPU check of the machinery, not a measurement.
BUDGETS = {
    "smoke": ("tiny", ["train.episodes=96"], 24),
    "25k": ("paper", ["train.episodes=25000"], 500),
    "100k": ("paper", [], 500),
}


def budget_config(budget: str, preset: str | None = None):
    """(preset, overrides, random-target count) of a budget name or an episode count."""
    from jumpjax.runs.run_config import BEST_LEARNING, PRESETS

    if preset and set(PRESETS.get(preset, {})) & set(BEST_LEARNING):
        raise ValueError(f"the {preset} preset carries best's learning settings (LayerNorm, the decaying noise), so "
                         "the study's cells would not move away from the reference: use --preset fast on a GPU "
                         "or --preset cpu_study on a CPU")
    if budget in BUDGETS:
        name, overrides, n_random = BUDGETS[budget]
        return preset or name, list(overrides), n_random
    text = budget.lower().replace("k", "000")
    if not text.isdigit() or int(text) < 1:
        raise ValueError(f"unknown budget {budget!r}: one of {sorted(BUDGETS)} or a number of episodes (e.g. 50k)")
    return preset or "paper", [f"train.episodes={int(text)}"], 500


def find_cells(names: str | list[str] | None) -> list[Cell]:
    """The named cells of ``STUDY`` in the order given (default: all)."""
    if names is None:
        return list(STUDY)
    names = [n.strip() for n in names.split(",")] if isinstance(names, str) else list(names)
    known = {c.name: c for c in STUDY}
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise ValueError(f"unknown cells {unknown}; cells are: {', '.join(known)}")
    if len(set(names)) != len(names):
        raise ValueError(f"cells named twice: {names}")
    return [known[n] for n in names]


def is_traced(key: str) -> bool:
    """Whether an override names a traced field (vmappable) rather than a static one."""
    from jumpjax.runs.run_config import TRACED, _resolve, _split_override

    section, name, _ = _split_override(f"{key}=x")
    return all(attr in TRACED for attr, _, _ in _resolve(section, name))


def split(cell: Cell) -> tuple[dict, dict]:
    """(static, traced) overrides of a cell."""
    static = {k: v for k, v in cell.overrides.items() if not is_traced(k)}
    return static, {k: v for k, v in cell.overrides.items() if k not in static}


def programs(cells: list[Cell]) -> list[dict]:
    """Cells grouped by their static overrides, in first-appearance order: one program each."""
    groups: dict[str, dict] = {}
    for cell in cells:
        static, traced = split(cell)
        key = json.dumps(static, sort_keys=True)
        group = groups.setdefault(key, dict(static=static, cells=[]))
        if any(json.dumps(traced, sort_keys=True) == json.dumps(t, sort_keys=True) for _, t in group["cells"]):
            raise ValueError(f"cell {cell.name!r} has the same overrides as another cell of its program")
        group["cells"].append((cell.name, traced))
    return [dict(g, name="+".join(n for n, _ in g["cells"])) for g in groups.values()]


def _override_strings(overrides: dict) -> list[str]:
    text = lambda v: json.dumps(v) if isinstance(v, bool) else ",".join(map(str, v)) if isinstance(v, (tuple, list)) else v
    return [f"{k}={text(v)}" for k, v in overrides.items()]


def _resolve_run(overrides: dict, cfg) -> dict:
    """Replaces the ``RUN`` token (of a traced cell) by what it stands for in its field, as make_config
    does (``run_horizon``; the learning-rate decay's with the cell's own updates per episode)."""
    from jumpjax.runs.run_config import run_horizon

    upe = overrides.get("train.updates_per_episode")
    return {k: (run_horizon(k, cfg, upe) if v == RUN else v) for k, v in overrides.items()}


# ---- running ------------------------------------------------------------------------------
def run_study(study: str, cells: list[Cell], budget: str, seeds: int, preset: str | None = None,
              deterministic: bool = False, tag: str = "", random_seed: int = 1, deadline_s: float | None = None,
              min_program_s: float = 120.0, cache_dir: str | None = None, python: str = sys.executable,
              resume: bool = False) -> list[dict]:
    """Trains every program of ``cells`` (one subprocess each) under ``study``; returns their records.

    A program that is already complete (its result.json exists) is skipped; with ``deadline_s``
    a program starts only if ``min_program_s`` remain and is stopped at the deadline. An
    unfinished program (a killed or timed-out process) is an error unless ``resume``: then it
    continues from its last checkpoint (``train.py --resume``; bit for bit on the CPU), with the
    configuration it was started with.
    """
    if seeds < 1:
        raise ValueError("--seeds must be >= 1")
    preset_name, budget_overrides, n_random = budget_config(budget, preset)
    start, records = time.monotonic(), []
    cache_dir = cache_dir or os.path.join(tempfile.gettempdir(), "jumpjax-sweep-xla")
    for group in programs(cells):
        run_dir = os.path.join(study, group["name"] + (f"-{tag}" if tag else ""))
        record = dict(program=group["name"], run_dir=run_dir)
        if os.path.exists(os.path.join(run_dir, "result.json")):
            print(f"[sweep] {run_dir}: complete, skipped", flush=True)
            records.append(dict(record, status="skipped"))
            continue
        resuming = os.path.exists(os.path.join(run_dir, "config.json"))
        if resuming and not resume:
            raise FileExistsError(f"{run_dir} holds an unfinished run; pass --resume to continue it from its last "
                                  "checkpoint, or remove it to run the program again")
        if resuming:
            with open(os.path.join(run_dir, "study.json")) as f:
                started = json.load(f)
            if (started.get("seeds"), [c["name"] for c in started.get("cells", [])], started.get("budget")) != \
                    (seeds, [n for n, _ in group["cells"]], budget):
                raise ValueError(f"{run_dir} was started with other cells, seeds or budget "
                                 f"({started.get('cells')}, {started.get('seeds')} seeds, {started.get('budget')}); "
                                 "remove it to run this program")
            checkpoints = os.path.join(run_dir, "agent_000", "checkpoints")
            if not (os.path.isdir(checkpoints) and os.listdir(checkpoints)):
                raise FileNotFoundError(f"{run_dir} was stopped before its first checkpoint: nothing to resume; "
                                        "remove it to run the program again")
        left = None if deadline_s is None else deadline_s - (time.monotonic() - start)
        spec = dict(preset=preset_name, overrides=budget_overrides + _override_strings(group["static"]),
                    cells=[dict(name=n, traced=t) for n, t in group["cells"]], seeds=seeds,
                    budget=budget, deterministic=deterministic, random_targets=f"random:{n_random}:{random_seed}",
                    cache_dir=cache_dir, run_dir=run_dir, resume=resuming)
        os.makedirs(run_dir, exist_ok=True)
        if left is not None and left < min_program_s:
            print(f"[sweep] {run_dir}: not started, {left:.0f} s left before the deadline", flush=True)
            with open(os.path.join(run_dir, "study.json"), "w") as f:
                json.dump(dict(spec, status="not started"), f, indent=2)
            records.append(dict(record, status="not started"))
            continue
        with open(os.path.join(run_dir, "study.json"), "w") as f:
            json.dump(dict(spec, status="started"), f, indent=2)
        print(f"[sweep] {run_dir}: {len(group['cells'])} cell(s) x {seeds} seeds, budget {budget}"
              + (", resumed" if resuming else ""), flush=True)
        t = time.monotonic()
        with open(os.path.join(run_dir, "train.log"), "a" if resuming else "w") as log:
            try:
                rc = subprocess.run([python, os.path.abspath(__file__), "_train", run_dir], stdout=log,
                                    stderr=subprocess.STDOUT, timeout=left, cwd=ROOT).returncode
            except subprocess.TimeoutExpired:
                rc = "timeout"
        wall = time.monotonic() - t
        status = "done" if rc == 0 else f"failed ({rc})"
        with open(os.path.join(run_dir, "study.json"), "w") as f:
            json.dump(dict(spec, status=status, wall_s=wall), f, indent=2)
        print(f"[sweep] {run_dir}: {status} after {wall:.0f} s", flush=True)
        records.append(dict(record, status=status, wall_s=wall))
    return records


def _train(run_dir: str) -> int:
    """One program: the child process of ``run_study`` (reads run_dir/study.json)."""
    with open(os.path.join(run_dir, "study.json")) as f:
        spec = json.load(f)
    from jumpjax.runs import determinism, xla_cache

    xla_cache.quiet_native_noise()  # XLA:CPU's cache-loader lines, as the CLIs drop them from the run's log
    if spec["deterministic"]:
        determinism.enable()  # before JAX starts its backend
    import jax

    jax.config.update("jax_enable_x64", True)
    if spec["deterministic"]:
        determinism.check_scatter()
    import numpy as np

    from jumpjax.grl import trainer
    from jumpjax.grl.experiment import Experiment
    from jumpjax.runs.run_config import make_config
    from jumpjax.runs.run_dir import ACTORS
    from jumpjax.task.targets import load_targets

    xla_cache.enable(spec["cache_dir"])
    if spec.get("resume"):  # the configuration it was started with, from its config.json
        experiment = Experiment.load(run_dir)
        cfg = experiment.cfg
        print(f"resuming from the checkpoint at {experiment.run.latest_checkpoint()} episodes", flush=True)
    else:
        overrides = spec["overrides"] + (["train.deterministic=true"] if spec["deterministic"] else [])
        cfg = make_config(spec["preset"], overrides, backend=jax.default_backend())
        combos = [_resolve_run(c["traced"], cfg) for c in spec["cells"]]
        experiment = Experiment.create(cfg, run_dir, list(range(spec["seeds"])), combos)
    result = experiment.train(resume=bool(spec.get("resume")), progress=False)
    print(f"compile {result['compile_s']:.1f} s, training {result['train_s']:.1f} s", flush=True)
    targets = load_targets(spec["random_targets"])
    evaluate = jax.jit(lambda p, h: trainer.evaluate(experiment.eval_sim, cfg, p, h, targets)["summary"])
    report = dict(targets=spec["random_targets"])
    # every actor of the final state (run_dir.ACTORS): the online one ("eval", "seconds"), and TD3's
    # target actor, its Polyak average, which an all-terminal update never uses ("eval_polyak",
    # "seconds_polyak"); one compiled program serves both
    actors = {name: getattr(experiment.state.agent, field) for name, field in ACTORS.items()}
    for name, params in actors.items():
        suffix = "" if name == "online" else f"_{name}"
        t = time.perf_counter()
        summary = jax.device_get(evaluate(params, experiment.hparams))
        report.update({f"eval{suffix}": {k: np.asarray(v).tolist() for k, v in summary.items()},
                       f"seconds{suffix}": time.perf_counter() - t})
    with open(os.path.join(run_dir, "eval_random.json"), "w") as f:
        json.dump(report, f, indent=2)
    from flax import serialization  # both final actors of every agent, small enough to bring back from a device

    with open(os.path.join(run_dir, "actors.msgpack"), "wb") as f:
        f.write(serialization.msgpack_serialize(jax.tree.map(np.asarray, jax.device_get(actors))))
    return 0


# ---- summarising ----------------------------------------------------------------------------
METRICS = ("front_mean_rpe", "back_mean_rpe", "n_feasible")


def _mean_sd(values: list[float]) -> tuple[float, float]:
    """Mean and sample SD (n - 1; NaN for one value)."""
    values = [float(v) for v in values]
    return statistics.fmean(values), (statistics.stdev(values) if len(values) > 1 else math.nan)


def _read_json(path):
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def _mujoco_c(path: str, folder: str = "eval_mujoco") -> tuple[str, dict[int, dict]] | None:
    """A run dir's MuJoCo C evaluation (``eval.py RUN --all-agents --engine mujoco --out
    RUN/eval_mujoco``, as ``bench/gpu_sweep.sh`` runs it; ``RUN/eval_mujoco_polyak`` with
    ``--actor polyak``): (its target set, each agent's summary at the latest step evaluated), or None."""
    summary = _read_json(os.path.join(path, folder, "summary.json"))
    if not summary:
        return None
    latest: dict[int, tuple[int, dict]] = {}
    for e in summary.get("evaluations", []):
        if e.get("engine") == "mujoco" and e["step"] >= latest.get(e["agent"], (-1, None))[0]:
            latest[e["agent"]] = (e["step"], e["summary"])
    return (summary.get("targets") or "grid"), {agent: s for agent, (_, s) in latest.items()}


def _cells_of(run, study: dict | None) -> list[tuple[str, list[int]]]:
    """(cell name, agent indices) of a run dir: from study.json, else one cell per distinct overrides."""
    names, members = [], {}
    for i, agent in enumerate(run.agents):
        key = json.dumps(agent.overrides, sort_keys=True)
        if key not in members:
            members[key] = []
            names.append(key)
        members[key].append(i)
    if study is not None:
        out = []
        for cell in study["cells"]:
            traced = _resolve_run(cell["traced"], run.cfg)
            key = json.dumps({k: v for k, v in traced.items()}, sort_keys=True)
            if key not in members:
                raise ValueError(f"{run.path}: no agents with the overrides of cell {cell['name']!r} ({key})")
            out.append((cell["name"], members[key]))
        return out
    base = os.path.basename(os.path.normpath(run.path))
    return [(base if key == "{}" else f"{base} {key}", members[key]) for key in names]


def collect(study: str) -> list[dict]:
    """One row per (run dir, cell) under ``study`` (or ``study`` itself if it is a run dir)."""
    from jumpjax.runs.run_config import to_dict
    from jumpjax.runs.run_dir import RunDir

    if not os.path.isdir(study):
        raise FileNotFoundError(f"{study} is not a directory")
    dirs = [study] if os.path.exists(os.path.join(study, "config.json")) else sorted(
        os.path.join(study, d) for d in os.listdir(study)
        if os.path.exists(os.path.join(study, d, "config.json")) or os.path.exists(os.path.join(study, d, "study.json")))
    if not dirs:
        raise ValueError(f"{study} holds no run directories (no */config.json)")
    order = {c.name: i for i, c in enumerate(STUDY)}
    first_cell = lambda path: (_read_json(os.path.join(path, "study.json")) or {}).get("cells", [{}])[0].get("name")
    dirs.sort(key=lambda path: (order.get(first_cell(path), len(order)), path))  # the study's order
    rows = []
    for path in dirs:
        spec = _read_json(os.path.join(path, "study.json"))
        if not os.path.exists(os.path.join(path, "config.json")):
            for cell in spec["cells"]:
                rows.append(dict(cell=cell["name"], run_dir=path, status=spec.get("status", "not started"), seeds=0))
            continue
        run = RunDir(path)
        fingerprint = json.dumps(to_dict(run.cfg), sort_keys=True)
        result = _read_json(os.path.join(path, "result.json"))
        random = _read_json(os.path.join(path, "eval_random.json"))
        status = (spec or {}).get("status", "done" if result else "incomplete")
        if result is None or not result.get("eval"):
            status = status if status != "done" else "incomplete"
        # the online actor's row, then the Polyak actor's where it was evaluated (sweep.py's own
        # random-set evaluation, eval.py --actor polyak into eval_mujoco_polyak); the run's in-run
        # grid evaluation is the online actor's alone
        actors = [("online", result, random and random.get("eval"), _mujoco_c(path))]
        polyak = (random and random.get("eval_polyak"), _mujoco_c(path, "eval_mujoco_polyak"))
        if any(polyak):
            actors.append(("polyak", None, *polyak))
        for name, agents in _cells_of(run, spec):
            for actor, grid, random_eval, mujoco in actors:
                row = dict(cell=name + (" [polyak actor]" if actor == "polyak" else ""), actor=actor, run_dir=path,
                           status=status, seeds=len(agents), agents=list(agents), config=fingerprint,
                           agent_seeds=[run.agents[i].seed for i in agents],
                           episodes=result["episodes"] if result else None, eval_targets=run.cfg.train.eval_targets,
                           compile_s=result["compile_s"] if result else None, train_s=result["train_s"] if result else None,
                           wall_s=(spec or {}).get("wall_s"), cells_in_program=len(_cells_of(run, spec)),
                           device=run.environment.get("device"), deterministic=run.cfg.train.deterministic,
                           random_targets=random["targets"] if random_eval else None)
                for prefix, source in (("grid", grid and grid.get("eval")), ("random", random_eval)):
                    for metric in METRICS:
                        if source:
                            values = [source[metric][i] for i in agents]
                            row[f"{prefix}_{metric}"] = _mean_sd(values)
                            row[f"{prefix}_{metric}_values"] = values
                if mujoco is not None and any(i in mujoco[1] for i in agents):  # the agents it reached, if not all
                    done = [i for i in agents if i in mujoco[1]]
                    row.update(mujoco_targets=mujoco[0], mujoco_agents=len(done))
                    for metric in METRICS:
                        values = [mujoco[1][i][metric] for i in done]
                        row[f"mujoco_{metric}"], row[f"mujoco_{metric}_values"] = _mean_sd(values), values
                rows.append(row)
    return rows


def _pm(pair, digits):
    if pair is None:
        return "–"
    mean, sd = pair
    return f"{mean:.{digits}f} ± {sd:.{digits}f}" if math.isfinite(sd) else f"{mean:.{digits}f}"


def _seconds(x):
    return "–" if x is None else f"{x:.0f}"


def markdown(rows: list[dict]) -> str:
    """The study table (mean ± sample SD over seeds)."""
    grid = rows[0].get("eval_targets") or "grid"
    random = next((r["random_targets"] for r in rows if r.get("random_targets")), "random")
    c_targets = next((r["mujoco_targets"] for r in rows if r.get("mujoco_targets")), None)
    c_head = [f"front % ({c_targets}, MuJoCo C)", f"back % ({c_targets}, MuJoCo C)", f"≤ 10 % ({c_targets}, MuJoCo C)"]
    head = ["cell", "seeds", "episodes", f"front % ({grid})", f"back % ({grid})", f"≤ 10 % ({grid})",
            f"front % ({random})", f"back % ({random})", f"≤ 10 % ({random})", *(c_head if c_targets else []),
            "compile s", "train s", "program wall s", "status"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    repeated = {name for name in (r["cell"] for r in rows) if sum(q["cell"] == name for q in rows) > 1}
    for r in rows:
        shared = f" ({r['cells_in_program']} cells)" if r.get("cells_in_program", 1) > 1 else ""
        name = r["cell"] + (f" ({os.path.basename(os.path.normpath(r['run_dir']))})" if r["cell"] in repeated else "")
        cells = [name + (" [det]" if r.get("deterministic") else ""), str(r["seeds"]), str(r.get("episodes") or "–")]
        for prefix in ("grid", "random") + (("mujoco",) if c_targets else ()):
            cells += [_pm(r.get(f"{prefix}_front_mean_rpe"), 1), _pm(r.get(f"{prefix}_back_mean_rpe"), 1),
                      _pm(r.get(f"{prefix}_n_feasible"), 0)]
        if c_targets and r.get("mujoco_agents", r["seeds"]) < r["seeds"]:  # the deadline stopped it early
            cells[-1] += f" ({r['mujoco_agents']} of {r['seeds']} seeds)"
        cells += [_seconds(r.get("compile_s")), _seconds(r.get("train_s")), _seconds(r.get("wall_s")) + shared,
                  r["status"]]
        lines.append("| " + " | ".join(cells) + " |")
    devices = sorted({r["device"] for r in rows if r.get("device")})
    lines += ["", f"Mean ± sample SD over seeds; device: {', '.join(devices) or 'unknown'}. Cells of one program "
              "share its compile, training and wall clock (the whole process, evaluations included)."
              + (" The first grid columns are the run's own evaluation (accurate MJX); the MuJoCo C columns are "
                 "`eval.py --engine mujoco` of the last checkpoint, '–' where it did not run." if c_targets else "")]
    return "\n".join(lines) + "\n"


def repeats(rows: list[dict]) -> list[dict]:
    """Run-to-run differences: cells run more than once with the same configuration (e.g. ``--tag a``
    and ``--tag b``, or one seed alone and the same seed among several); the largest |difference|
    of each grid metric over the seeds the runs share, first run against each other run."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        if r.get("grid_n_feasible") is not None:
            groups.setdefault((r["cell"], r["config"]), []).append(r)
    out = []
    for (cell, _), members in groups.items():
        first = members[0]
        for other in members[1:]:
            common = sorted(set(first["agent_seeds"]) & set(other["agent_seeds"]))
            if not common:
                continue
            pick = lambda r, m: [r[f"grid_{m}_values"][r["agent_seeds"].index(seed)] for seed in common]
            diffs = {m: max(abs(a - b) for a, b in zip(pick(first, m), pick(other, m))) for m in METRICS}
            out.append(dict(cell=cell, deterministic=first["deterministic"], seeds=common,
                            run_dirs=[os.path.basename(first["run_dir"]), os.path.basename(other["run_dir"])],
                            agents=[first["seeds"], other["seeds"]], **diffs))
    return out


def _diff(x: float) -> str:
    """0 when bit-identical, tiny differences visible, others to 0.01."""
    return "0" if x == 0 else f"{x:.2g}" if x < 0.01 else f"{x:.2f}"


def _repeats_markdown(spread: list[dict]) -> str:
    if not spread:
        return ""
    lines = ["", "Run-to-run differences (same cell and configuration; largest |difference| over the shared seeds, grid):", "",
             "| cell | deterministic | runs (seeds of the cell in each) | seeds compared | front points | back points | "
             "≤ 10 % targets |", "|---|---|---|---|---|---|---|"]
    for s in spread:
        runs = ", ".join(f"{d} ({n})" for d, n in zip(s["run_dirs"], s["agents"]))
        lines.append(f"| {s['cell']} | {'yes' if s['deterministic'] else 'no'} | {runs} | {len(s['seeds'])} | "
                     f"{_diff(s['front_mean_rpe'])} | {_diff(s['back_mean_rpe'])} | {s['n_feasible']:.0f} |")
    return "\n".join(lines) + "\n"


def summarise(study: str, out: str | None = None) -> str:
    rows = collect(study)
    text = markdown(rows) + _repeats_markdown(repeats(rows))
    if out:
        with open(out, "w") as f:
            f.write(text)
    return text


# ---- CLI ------------------------------------------------------------------------------------
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="the study's cells and their programs")
    run = sub.add_parser("run", help="train the cells' programs under a study directory")
    run.add_argument("--study", required=True, help="the study directory (one run dir per program)")
    run.add_argument("--cells", default=",".join(FIRST), help=f"comma-separated cell names (default {','.join(FIRST)})")
    run.add_argument("--budget", default="25k", help=f"{', '.join(BUDGETS)} or a number of episodes (default 25k)")
    run.add_argument("--seeds", type=int, default=4)
    run.add_argument("--preset", default=None, help="override the budget's preset (e.g. fast)")
    run.add_argument("--deterministic", action="store_true", help="XLA's deterministic GPU ops in every program")
    run.add_argument("--tag", default="", help="suffix of the run dirs (repeats of the same cells)")
    run.add_argument("--random-seed", type=int, default=1, help="seed of the random:N:SEED evaluation targets")
    run.add_argument("--deadline-s", type=float, default=None, help="stop starting or running programs after this")
    run.add_argument("--cache-dir", default=None, help="XLA compilation cache shared by the programs")
    run.add_argument("--resume", action="store_true",
                     help="continue unfinished programs (killed, timed out) from their last checkpoint")
    summ = sub.add_parser("summarise", help="the table, from the run directories")
    summ.add_argument("study")
    summ.add_argument("--out", default=None, help="also write the markdown here")
    train = sub.add_parser("_train", help=argparse.SUPPRESS)
    train.add_argument("run_dir")
    args = parser.parse_args(argv)
    try:
        if args.command == "list":
            for group in programs(list(STUDY)):
                static = " ".join(_override_strings(group["static"])) or "(reference statics)"
                print(f"program {group['name']}: {static}")
                for name, traced in group["cells"]:
                    note = next(c.note for c in STUDY if c.name == name)
                    print(f"  cell {name}: {' '.join(_override_strings(traced)) or '-'}" + (f"  # {note}" if note else ""))
        elif args.command == "run":
            records = run_study(args.study, find_cells(args.cells), args.budget, args.seeds, args.preset,
                                args.deterministic, args.tag, args.random_seed, args.deadline_s, cache_dir=args.cache_dir,
                                resume=args.resume)
            return 0 if all(r["status"] in ("done", "skipped") for r in records) else 1
        elif args.command == "summarise":
            print(summarise(args.study, args.out), end="")
        else:
            return _train(args.run_dir)
    except (ValueError, FileNotFoundError, FileExistsError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
