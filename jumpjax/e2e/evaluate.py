"""E2E policies on a target set (the 726 grid by default), with GRL's masks and RPE.

``rollout_mjx`` jumps every target once with the deterministic policy in one compiled
``lax.while_loop`` over env steps (each env's first episode is recorded); ``rollout_mujoco`` runs
the same control logic (``control``, xp = numpy) on MuJoCo C's ``mj_step`` with the MJCF's
accurate solver, all targets in lockstep so the policy is called once per env step on the
batch. ``evaluate`` adds RPE and the paper's summary; ``evaluate_run`` is what ``eval.py`` calls
for an E2E run directory.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jumpjax.e2e import control
from jumpjax.e2e.config import E2EConfig
from jumpjax.e2e.env import JumpEnv
from jumpjax.jump import episode
from jumpjax.jump.config import ACCURATE_SOLVER
from jumpjax.jump.inputs import check_targets
from jumpjax.jump.mujoco_c import map_in_processes, numpy_params
from jumpjax.jump.model import load
from jumpjax.jump.pool import select
from jumpjax.task import metrics

ENGINES = ("mjx", "mujoco")
OUTCOMES = ("c_end", "touchdown", "fall", "timeout", "nonfinite", "ret", "length")


def max_env_steps(cfg: E2EConfig) -> int:
    return int(np.ceil(cfg.sim.timeout / (cfg.env.hold_steps * 1e-3))) + 2


def rollout_mjx(env: JumpEnv, act, actor, targets):
    """The first episode of each target (N, 3), deterministic policy ``act(actor, obs)``; jittable.
    Returns the terminal outcomes (``OUTCOMES``), each (N, ...)."""
    vstep = jax.vmap(env.step)
    state = jax.vmap(env.reset_to)(targets)
    record = {k: state.info["last"][k] for k in OUTCOMES}
    limit = max_env_steps(env.cfg)

    def cond(carry):
        _, _, recorded, k = carry
        return (k < limit) & ~jnp.all(recorded)

    def body(carry):
        state, record, recorded, k = carry
        state = vstep(state, act(actor, state.obs).astype(state.obs.dtype))
        first = (state.done > 0) & ~recorded
        record = select(first, {key: state.info["last"][key] for key in record}, record)
        return state, record, recorded | first, k + 1

    _, record, recorded, _ = jax.lax.while_loop(cond, body, (state, record, jnp.zeros(targets.shape[0], bool), 0))
    return dict(record, ended=recorded)


def rollout_mujoco(cfg: E2EConfig, act, actor, targets) -> dict:
    """The same jumps in MuJoCo C: numpy control logic, ``mj_step`` physics, float64."""
    monopod = load(cfg.sim)
    robot, model, ecfg = monopod.robot, monopod.model, cfg.env
    params = numpy_params(cfg.sim_params)
    targets = np.asarray(targets, dtype=np.float64)
    n = len(targets)
    datas = [monopod.new_data() for _ in range(n)]
    phases = [control.new_phase(np, monopod.c0, np.float64) for _ in range(n)]
    histories = [control.new_history(np, np.float64) for _ in range(n)]
    platforms = [episode.platform_position(np, robot, t) for t in targets]
    returns, lengths = np.zeros(n), np.zeros(n)
    act = jax.jit(act)
    for _ in range(max_env_steps(cfg)):
        running = [i for i in range(n) if not phases[i].done]
        if not running:
            break
        obs = np.stack([control.observation(np, robot, ecfg, d.qpos, d.qvel, t, h)
                        for d, t, h in zip(datas, targets, histories)]).astype(np.float32)
        actions = np.asarray(act(actor, obs), dtype=np.float64)
        for i in running:
            d, phase = datas[i], phases[i]
            q_tilde, smooth, histories[i] = control.step_action(np, ecfg, actions[i], phase.apex, histories[i])
            for _ in range(ecfg.hold_steps):
                force = d.qfrc_constraint[:3].copy()
                phase, tau, apex_now, r, _ = control.ms_control(np, robot, params, ecfg, cfg.sim.timeout, phase,
                                                                d.qpos.copy(), d.qvel.copy(), force, q_tilde, smooth,
                                                                targets[i])
                returns[i] += r
                if phase.done:
                    break
                if apex_now:
                    d.mocap_pos[0] = platforms[i]
                d.ctrl[:] = tau
                mujoco.mj_step(model, d)
            phases[i] = phase
            lengths[i] += 1
    out = {k: np.array([getattr(p, k) for p in phases]) for k in ("c_end", "touchdown", "fall", "timeout", "nonfinite")}
    return dict(out, ret=returns, length=lengths, ended=np.array([bool(p.done) for p in phases]))


def policy_fn(cfg: E2EConfig):
    """The deterministic policy ``(actor, obs) -> action`` of the run's algorithm."""
    from jumpjax.e2e import ppo, td3  # brax's PPO is imported only where needed

    return (td3 if cfg.train.algo == "td3" else ppo).policy_fn(cfg)


def _mujoco_share(args) -> dict:
    """One worker's targets of ``rollout_mujoco_parallel`` (the policy rebuilt from the config)."""
    cfg, actor, targets = args
    return rollout_mujoco(cfg, policy_fn(cfg), actor, targets)


def rollout_mujoco_parallel(cfg: E2EConfig, actor, targets, workers: int) -> dict:
    """``rollout_mujoco`` with the targets split over ``workers`` processes, in target order.
    The workers query the policy on the CPU (JAX_PLATFORMS=cpu), so they never claim a GPU."""
    targets = np.asarray(targets, dtype=np.float64)
    chunks = [c for c in np.array_split(np.arange(len(targets)), workers) if len(c)]
    shares = [(cfg, jax.device_get(actor), targets[c]) for c in chunks]
    parts = map_in_processes(_mujoco_share, shares, jax_on_cpu=True)
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def evaluate(cfg: E2EConfig, act, actor, targets, engine: str = "mjx", env: JumpEnv | None = None,
             compiled=None, workers: int = 1) -> dict:
    """Per-target outcomes and RPE, and the paper's summary (front/back means, feasible count).
    ``compiled``: a jitted ``rollout_mjx`` to reuse across checkpoints; ``workers``: processes for
    MuJoCo C (each runs the run's own policy function, ``policy_fn(cfg)``, on its share)."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; expected one of {ENGINES}")
    targets = check_targets(np.asarray(targets, dtype=np.float64))
    start = time.perf_counter()
    if engine == "mjx":
        env = env or JumpEnv(cfg)
        run = compiled or jax.jit(lambda a, t: rollout_mjx(env, act, a, t))
        record = jax.device_get(run(actor, jnp.asarray(targets, env.sim.dtype)))
    elif workers > 1 and len(targets) > 1:
        record = rollout_mujoco_parallel(cfg, actor, targets, workers)
    else:
        record = rollout_mujoco(cfg, act, actor, targets)
    record = {k: np.asarray(v) for k, v in record.items()}
    rpe = metrics.rpe(record["c_end"].astype(np.float64), targets, np.asarray(cfg.sim.c0))
    summary = metrics.summarize(rpe, targets)
    summary.update({f"n_{k}": int(record[k].sum()) for k in ("touchdown", "fall", "timeout", "nonfinite")},
                   n_unfinished=int((~record["ended"]).sum()), return_mean=float(record["ret"].mean()),
                   n_targets=len(targets))
    return dict(engine=engine, seconds=time.perf_counter() - start, per_target=dict(target=targets, rpe=rpe, **record),
                summary=summary)


def eval_config(cfg: E2EConfig, accurate: bool = False, sim_changes=()) -> E2EConfig:
    """The run's configuration with the evaluation's simulator settings."""
    from jumpjax.e2e.config import apply_overrides

    if accurate:
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, **ACCURATE_SOLVER))
    return apply_overrides(cfg, list(sim_changes))


def write_csv(result: dict, path: str) -> str:
    """One row per target: target, rpe, c_end and the outcome flags."""
    per = result["per_target"]
    columns = {"target_x": per["target"][:, 0], "target_y": per["target"][:, 1], "target_z": per["target"][:, 2],
               "rpe": per["rpe"], "c_end_x": per["c_end"][:, 0], "c_end_y": per["c_end"][:, 1],
               "c_end_z": per["c_end"][:, 2], **{k: per[k].astype(float) for k in
                                                  ("touchdown", "fall", "timeout", "nonfinite", "ret", "length", "ended")}}
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with open(path, "w") as f:
        f.write(",".join(columns) + "\n")
        for row in zip(*columns.values()):
            f.write(",".join(f"{float(v):.9g}" for v in row) + "\n")
    return path


def write_summary(results: list[dict], path: str) -> str:
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    rows = [dict(step=r.get("step"), agent=r.get("agent"), engine=r["engine"], seconds=r["seconds"], **r["summary"])
            for r in results]
    clean = lambda v: None if isinstance(v, float) and not np.isfinite(v) else v
    with open(path, "w") as f:
        json.dump([{k: clean(v) for k, v in row.items()} for row in rows], f, indent=2)
    return path


def write_report(results: list[dict], run_dir: str, targets_spec: str, path: str) -> str:
    """A Markdown table of the evaluations, with the MJX - MuJoCo C gap where both ran."""
    lines = [f"# E2E evaluation of {run_dir}", "", f"targets: {targets_spec}", "",
             "| env steps | agent | engine | front RPE % | back RPE % | RPE <= 10 % | touchdown | fall | timeout |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        s = r["summary"]
        lines.append(f"| {r['step']} | {r['agent']} | {r['engine']} | {s['front_mean_rpe']:.1f} | {s['back_mean_rpe']:.1f} "
                     f"| {s['n_feasible']} | {s['n_touchdown']} | {s['n_fall']} | {s['n_timeout']} |")
    pairs = {}
    for r in results:
        pairs.setdefault((r["step"], r["agent"]), {})[r["engine"]] = r["summary"]
    gaps = [(k, v) for k, v in pairs.items() if len(v) == 2]
    if gaps:
        lines += ["", "MJX - MuJoCo C (RPE points): " + "; ".join(
            f"{step} steps, agent {agent}: front {v['mjx']['front_mean_rpe'] - v['mujoco']['front_mean_rpe']:+.2f}, "
            f"back {v['mjx']['back_mean_rpe'] - v['mujoco']['back_mean_rpe']:+.2f}" for (step, agent), v in gaps)]
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    return path


def evaluate_run(args) -> int:
    """``eval.py RUN_DIR`` for an E2E run: its checkpoints (--step / --all), agents (--agent /
    --all-agents) and engines (--engine mjx|mujoco|both) on --targets; --accurate and --sim change
    the simulator. Writes RUN/eval (or --out): a CSV per evaluation, summary.json, report.md."""
    import sys

    from jumpjax.e2e.run import E2ERunDir
    from jumpjax.task.targets import load_targets

    try:
        run = E2ERunDir(args.run_dir)
        targets = load_targets(args.targets)
        agents = list(range(len(run.agents))) if args.all_agents else [args.agent]
        if not 0 <= agents[0] < len(run.agents):
            raise ValueError(f"--agent {args.agent}: {args.run_dir} has {len(run.agents)} agent(s)")
        saved = run.checkpoint_steps(agents[0])
        if not saved:
            raise ValueError(f"{args.run_dir} has no checkpoint")
        steps = saved if args.all else [saved[-1] if args.step is None else args.step]
        if steps[0] not in saved:
            raise ValueError(f"no checkpoint at step {steps[0]} in {args.run_dir}; saved: {saved}")
        unsupported = [name for name in ("oracle", "video", "baseline", "perturb", "robustness")
                       if getattr(args, name, None)]
        if unsupported:
            raise ValueError(f"--{unsupported[0]} is not available for an E2E run")
        cfg = eval_config(run.cfg, args.accurate, [f"sim.{item}" for item in args.sim])
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    engines = ENGINES if args.engine == "both" else (args.engine,)
    out = args.out or os.path.join(args.run_dir, "eval")
    env = JumpEnv(cfg) if "mjx" in engines else None
    compiled, results = None, []
    for step in steps:
        for agent in agents:
            act, actor, _ = run.load_actor(step, agent)
            for engine in engines:
                if engine == "mjx":
                    with env.sim._precision():
                        compiled = compiled or jax.jit(lambda a, t: rollout_mjx(env, act, a, t))
                        result = evaluate(cfg, act, actor, targets, engine, env, compiled)
                else:
                    result = evaluate(cfg, act, actor, targets, engine, workers=getattr(args, "workers", 1))
                result.update(step=step, agent=agent)
                write_csv(result, os.path.join(out, f"targets_step{step}_agent{agent:03d}_{engine}.csv"))
                results.append(result)
                s = result["summary"]
                print(f"{step} env steps, agent {agent}, {engine}: front {s['front_mean_rpe']:.1f} %, "
                      f"back {s['back_mean_rpe']:.1f} %, RPE <= 10 %: {s['n_feasible']}/{len(targets)} "
                      f"({result['seconds']:.1f} s)", flush=True)
    written = [write_summary(results, os.path.join(out, "summary.json")),
               write_report(results, args.run_dir, args.targets, os.path.join(out, "report.md"))]
    print("\n".join(["wrote:"] + [f"  {p}" for p in written]))
    return 0
