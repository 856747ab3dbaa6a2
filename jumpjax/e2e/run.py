"""The host side of E2E training: run directory, chunks, logs, evaluation, checkpoints, resume.

Layout (as GRL's): ``config.json`` (``"method": "e2e"``, the ``E2EConfig``, agents, environment)
and ``agent_XXX/`` with ``metrics.csv``, ``tensorboard/`` and ``checkpoints/<env steps>``. TD3
checkpoints hold the whole loop state (agent, replay buffer, envs, key), so a resumed run
continues bit for bit; PPO checkpoints hold brax's TrainingState (optimiser state included) and
the envs (their curriculum), and a resumed run draws a new brax key stream (brax keeps its key
in ``train``'s locals). Agents of several seeds train one after another.
"""

from __future__ import annotations

import functools
import json
import math
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from jumpjax.e2e import config as e2e_config
from jumpjax.e2e.config import is_e2e_run
from jumpjax.e2e import evaluate as e2e_evaluate
from jumpjax.e2e import ppo as e2e_ppo
from jumpjax.e2e import td3 as e2e_td3
from jumpjax.e2e.env import JumpEnv
from jumpjax.grl import run_logs
from jumpjax.runs import checkpoint
from jumpjax.runs.run_dir import RunFiles
from jumpjax.task.targets import load_targets

STEP_KEY = "env_steps"


class E2ERunDir(RunFiles):
    """The files of one E2E run (GRL's layout; checkpoint steps are env steps)."""

    def __init__(self, path: str):
        super().__init__(path, e2e_config.from_dict, "E2E run configuration")

    @staticmethod
    def create(path: str, cfg: e2e_config.E2EConfig, seeds: list[int], environment: dict) -> "E2ERunDir":
        if not seeds:
            raise ValueError("a run needs at least one seed")
        agents = [dict(seed=s, overrides={}) for s in seeds]
        RunFiles.write_config(path, e2e_config.dumps(cfg, agents=agents, environment=environment))
        return E2ERunDir(path)

    def checkpoint_steps(self, agent: int = 0) -> list[int]:
        return checkpoint.steps(self.checkpoint_dir(agent))

    def load_actor(self, step: int | None = None, agent: int = 0):
        """(act, actor) of agent ``agent`` at checkpoint ``step`` (default the latest): only the
        actor's part of the checkpoint is read."""
        if not 0 <= agent < len(self.agents):
            raise ValueError(f"agent {agent} out of range: {self.path} has {len(self.agents)} agent(s)")
        saved = self.checkpoint_steps(agent)
        if not saved:
            raise checkpoint.CheckpointError(f"{self.checkpoint_dir(agent)} holds no checkpoint")
        step = saved[-1] if step is None else step
        directory = self.checkpoint_dir(agent)
        if self.cfg.train.algo == "td3":
            part = checkpoint.restore_part(directory, step, (("agent", "actor_params"),))
            return e2e_td3.policy_fn(self.cfg), part["agent"]["actor_params"], step
        part = checkpoint.restore_part(directory, step, (("training_state", "normalizer_params"),
                                                         ("training_state", "params", "policy")))
        norm = part["training_state"]["normalizer_params"]
        actor = dict(normalizer=dict(mean=norm["mean"], std=norm["std"], std_eps=np.float32(norm["std_eps"])),
                     policy=part["training_state"]["params"]["policy"])
        return e2e_ppo.policy_fn(self.cfg), actor, step


class _One:
    """A one-agent view of a run for GRL's CSV and TensorBoard loggers (they need agents and agent_dir)."""

    def __init__(self, run: E2ERunDir, agent: int):
        self.agents, self._dir = [run.agents[agent]], run.agent_dir(agent)

    def agent_dir(self, i: int) -> str:
        return self._dir


class Progress:
    """The progress line: env steps, episodes, return, RPE and the latest evaluation."""

    def __init__(self, total: int, start: int, enabled: bool = True):
        from tqdm.auto import tqdm

        self.bar = tqdm(total=total, initial=start, unit="step", unit_scale=True, disable=not enabled,
                        dynamic_ncols=True)
        self._steps, self._eval = start, None

    def write(self, text: str):
        self.bar.write(text)

    def __call__(self, row: run_logs.LogRow):
        logs = row.logs
        self.bar.update(row.episodes - self._steps)
        self._steps = row.episodes
        self._eval = row.evals or self._eval
        postfix = dict(episodes=int(logs["episodes"][0]), ret=f"{logs['return'][0]:.0f}", rpe=f"{logs['rpe'][0]:.0f}%",
                       td=f"{logs['touchdown'][0]:.2f}", sps=f"{logs['sps'][0]:.0f}")
        if self._eval:
            postfix.update(front=f"{self._eval['front_mean_rpe'][0]:.1f}%", back=f"{self._eval['back_mean_rpe'][0]:.1f}%",
                           feasible=f"{self._eval['n_feasible'][0]:.0f}")
        self.bar.set_postfix(postfix, refresh=False)

    def close(self):
        self.bar.close()


def stats_of(env_state) -> dict:
    """Run-long sums of the episodes' outcomes over all envs (host numpy)."""
    return {k: float(np.sum(np.asarray(v, dtype=np.float64))) for k, v in env_state.info["stats"].items()}


def kept_steps(saved: list[int], milestones) -> set[int]:
    """The checkpoints to keep besides the latest: the first saved at or after each milestone."""
    saved = sorted(saved)
    return {next(s for s in saved if s >= m) for m in milestones if saved and saved[-1] >= m}


def save_checkpoint(directory: str, step: int, state, milestones) -> None:
    """Saves ``state`` at ``step``; of the earlier ones only the milestones' stay."""
    checkpoint.save(directory, step, jax.device_get(state), kept_steps(checkpoint.steps(directory) + [step], milestones))


def canonical(tree):
    """A fresh and a restored state with the same types, weak or not, and both committed to the
    first device (restored arrays are, fresh ones not): one compiled program runs both."""
    return jax.device_put(jax.tree.map(lambda x: jnp.astype(jnp.asarray(x), jnp.asarray(x).dtype), tree),
                          jax.devices()[0])


def chunk_logs(now: dict, before: dict, seconds: float, steps: int, extra: dict) -> dict:
    """Means over the episodes that ended in the chunk (RPE in %), and the chunk's env steps/s."""
    n = now["episodes"] - before["episodes"]
    mean = lambda k: (now[k] - before[k]) / n if n > 0 else float("nan")
    logs = dict(episodes=now["episodes"], episodes_chunk=n, rpe=100.0 * mean("rpe"), feasible=mean("feasible"),
                touchdown=mean("touchdown"), fall=mean("fall"), timeout=mean("timeout"), distance=mean("distance"),
                length=mean("length"), sps=steps / max(seconds, 1e-9), **{"return": mean("ret")})
    logs.update({k: float(np.asarray(v)) for k, v in extra.items()})
    return {k: np.asarray([v]) for k, v in logs.items()}


class _Programs:
    """The env and the TD3 chunk of a configuration, compiled once per process: the trainers of one
    configuration (a resumed run in the same process, the tests) share them."""

    def __init__(self, cfg: e2e_config.E2EConfig):
        self.env = JumpEnv(cfg)
        hp = e2e_td3.hparams(cfg)
        self.jitted = jax.jit(lambda s, e: e2e_td3.train_chunk(self.env, cfg, hp, s, e), donate_argnums=0)
        self.init = jax.jit(lambda seed: e2e_td3.init(self.env, cfg, seed))  # a fresh TD3 state
        self.compiled = None

    def td3_chunk(self, state):
        if self.compiled is None:
            self.compiled = self.jitted.lower(state, np.int32(0)).compile()
        return self.compiled


_programs = functools.lru_cache(maxsize=4)(_Programs)


class Trainer:
    """Trains the agents of an E2E run (``train.algo``: td3 or ppo)."""

    def __init__(self, run: E2ERunDir):
        self.run, self.cfg = run, run.cfg
        self._programs = _programs(self.cfg)
        self.env = self._programs.env
        self.eval_targets = load_targets(self.cfg.train.eval_targets)
        self._eval = None

    @staticmethod
    def create(cfg, run_dir: str, seeds: list[int], environment: dict) -> "Trainer":
        return Trainer(E2ERunDir.create(run_dir, cfg, seeds, environment))

    def total_steps(self) -> int:
        n = self.cfg.train.num_envs
        return math.ceil(self.cfg.train.env_steps / n) * n

    def evaluate(self, act, actor) -> dict:
        """The in-training evaluation: the deterministic policy on eval_targets, training simulator."""
        if self._eval is None:
            self._eval = jax.jit(lambda a, t: e2e_evaluate.rollout_mjx(self.env, act, a, t))
        result = e2e_evaluate.evaluate(self.cfg, act, actor, self.eval_targets, "mjx", self.env, self._eval)
        return {k: np.asarray([v]) for k, v in result["summary"].items()}

    @staticmethod
    def _due(previous: int, now: int, every: int, end: int) -> bool:
        """A multiple of ``every`` crossed since ``previous``, or the end; never when ``every`` is 0."""
        return every > 0 and (now // every > previous // every or now >= end)

    def train(self, resume: bool = False, stop_after: int | None = None, progress: bool = True) -> list[dict]:
        results = []
        for i in range(len(self.run.agents)):
            with self.env.sim._precision():
                fn = self._train_td3 if self.cfg.train.algo == "td3" else self._train_ppo
                results.append(fn(i, resume, stop_after, progress))
        with open(os.path.join(self.run.path, "result.json"), "w") as f:
            json.dump(results, f, indent=2)
        return results

    def _loggers(self, agent: int, start: int, total: int, progress: bool):
        view = _One(self.run, agent)
        return [run_logs.CsvLogger(view, start, STEP_KEY), run_logs.TensorBoardLogger(view, start),
                Progress(total, start, progress)]

    # ---- TD3 -----------------------------------------------------------------------------
    def _train_td3(self, agent: int, resume: bool, stop_after, progress: bool) -> dict:
        cfg, tc = self.cfg, self.cfg.train
        seed, directory = self.run.agents[agent].seed, self.run.checkpoint_dir(agent)
        like = self._programs.init(np.int32(seed))
        start = (self.run.checkpoint_steps(agent) or [0])[-1] if resume else 0
        state = canonical(checkpoint.restore(directory, start, like) if start else like)
        if int(state.env_steps) != start:
            raise checkpoint.CheckpointError(f"{directory}/{start} holds env step count {int(state.env_steps)}")
        end = self.total_steps() if stop_after is None else min(stop_after, self.total_steps())
        t = time.perf_counter()
        chunk = self._programs.td3_chunk(state)
        compile_s = time.perf_counter() - t
        act = e2e_td3.policy_fn(cfg)
        loggers = self._loggers(agent, start, end, progress)
        loggers[-1].write(f"agent {agent} (seed {seed}): TD3 compiled in {compile_s:.1f} s, N = {tc.num_envs}")
        steps, before, train_s, last_eval = start, stats_of(state.env_state), 0.0, None
        per_chunk = max(tc.num_envs, (tc.log_every // tc.num_envs) * tc.num_envs)
        try:
            while steps < end:
                target = min(end, steps + per_chunk)
                t = time.perf_counter()
                state, logs = chunk(state, np.int32(target))
                now_steps = int(state.env_steps)
                seconds = time.perf_counter() - t
                train_s += seconds
                now = stats_of(state.env_state)
                row_logs = chunk_logs(now, before, seconds, now_steps - steps, jax.device_get(logs))
                evals = None
                if self._due(steps, now_steps, tc.eval_every, end):
                    evals = self.evaluate(act, state.agent.actor_params)
                    last_eval = evals
                save = self._due(steps, now_steps, tc.checkpoint_every, end)
                for log in loggers:
                    log(run_logs.LogRow(now_steps, train_s, row_logs, evals, STEP_KEY))
                if save:
                    save_checkpoint(directory, now_steps, state, tc.checkpoint_milestones)
                steps, before = now_steps, now
        finally:
            for log in loggers:
                log.close()
        self.state = state
        return dict(agent=agent, algo="td3", env_steps=steps, episodes=before["episodes"], compile_s=compile_s,
                    train_s=train_s, env_steps_per_s=(steps - start) / max(train_s, 1e-9),
                    eval=None if last_eval is None else {k: float(v[0]) for k, v in last_eval.items()})

    # ---- PPO -----------------------------------------------------------------------------
    def _train_ppo(self, agent: int, resume: bool, stop_after, progress: bool) -> dict:
        cfg, env, tc = self.cfg, self.env, self.cfg.train
        seed, directory = self.run.agents[agent].seed, self.run.checkpoint_dir(agent)
        start = (self.run.checkpoint_steps(agent) or [0])[-1] if resume else 0
        end = self.total_steps() if stop_after is None else min(stop_after, self.total_steps())
        if end <= start:
            return dict(agent=agent, algo="ppo", env_steps=start)

        def restore(fresh):
            like = dict(training_state=fresh[0], env_state=fresh[1])
            saved = checkpoint.restore(directory, start, like)
            steps = int(saved["training_state"].env_steps.lo) + (int(saved["training_state"].env_steps.hi) << 32)
            if steps != start:
                raise checkpoint.CheckpointError(f"{directory}/{start} holds env step count {steps}")
            box["before"] = stats_of(saved["env_state"])  # the stats continue from the checkpoint's envs
            return saved["training_state"], saved["env_state"]

        hook = e2e_ppo.TrainingStateHook(restore if start else None)
        act = e2e_ppo.policy_fn(cfg)
        loggers = self._loggers(agent, start, end, progress)
        p = cfg.ppo
        per_epoch = p.batch_size * p.num_minibatches * p.unroll_length
        num_evals = max(1, math.ceil((end - start) / max(tc.log_every, per_epoch))) + 1
        box = dict(steps=start, before=None, t=time.perf_counter(), train_s=0.0, last_eval=None)

        def progress_fn(step, brax_metrics):
            training_state, env_state = hook.latest
            seconds = time.perf_counter() - box["t"]
            box["train_s"] += seconds
            now = stats_of(env_state)
            before = box["before"] or {k: 0.0 for k in now}
            extra = {k.split("/", 1)[1]: v for k, v in brax_metrics.items()
                     if k.startswith("training/") and k not in ("training/sps", "training/walltime")}
            row_logs = chunk_logs(now, before, seconds, step - box["steps"], extra)
            evals = None
            if self._due(box["steps"], step, tc.eval_every, end):
                evals = self.evaluate(act, e2e_ppo.actor_of(training_state))
                box["last_eval"] = evals
            for log in loggers:
                log(run_logs.LogRow(step, box["train_s"], row_logs, evals, STEP_KEY))
            if self._due(box["steps"], step, tc.checkpoint_every, end):
                save_checkpoint(directory, step, dict(training_state=training_state, env_state=env_state),
                                tc.checkpoint_milestones)
            box.update(steps=step, before=now, t=time.perf_counter())

        try:
            loggers[-1].write(f"agent {agent} (seed {seed}): brax PPO, N = {tc.num_envs}, {per_epoch} env steps per "
                              f"training step, {num_evals - 1} epochs")
            e2e_ppo.train(env, cfg, end - start, num_evals, seed + start, progress_fn, hook)
        finally:
            for log in loggers:
                log.close()
        self.hook = hook
        return dict(agent=agent, algo="ppo", env_steps=box["steps"], train_s=box["train_s"],
                    env_steps_per_s=(box["steps"] - start) / max(box["train_s"], 1e-9),
                    eval=None if box["last_eval"] is None else {k: float(v[0]) for k, v in box["last_eval"].items()})


def environment() -> dict:
    from jumpjax.grl.experiment import environment as grl_environment

    return grl_environment()


def main(args) -> int:
    """``train.py --method e2e``: parse the preset and overrides, create or resume, train."""
    import sys

    from jumpjax.runs import xla_cache

    # train.py has already set XLA's deterministic GPU ops for --deterministic (not recorded in an E2E config)
    cache = xla_cache.enable(args.cache_dir)
    print(f"XLA compilation cache: {cache or 'off'}")

    try:
        if args.resume:
            if args.overrides or args.sweep or args.seeds != 1:
                raise ValueError("--resume continues a run with its saved configuration; drop --set/--sweep/--seeds")
            if not is_e2e_run(args.resume):
                raise ValueError(f"{args.resume} is not an E2E run")
            run = E2ERunDir(args.resume)
        else:
            if args.sweep:
                raise ValueError("--sweep is not supported with --method e2e")
            if args.seeds < 1:
                raise ValueError("--seeds must be >= 1")
            preset = args.preset if args.preset.startswith("e2e") else "e2e"
            if args.preset not in ("quick", preset):  # "quick" is train.py's default preset
                raise ValueError(f"preset {args.preset!r} is not an E2E preset; E2E presets are "
                                 f"{sorted(e2e_config.PRESETS)}")
            overrides = list(args.overrides) + (["sim.float64=false"] if args.float32 else [])
            cfg = e2e_config.make_config(preset, overrides, jax.default_backend(), args.algo)
            if cfg.sim.float64 and not jax.config.jax_enable_x64:
                jax.config.update("jax_enable_x64", True)
            first = cfg.train.seed if args.seed is None else args.seed
            run_dir = args.run_dir or os.path.join("runs", f"{preset}-{cfg.train.algo}-{time.strftime('%Y%m%d-%H%M%S')}")
            run = E2ERunDir.create(run_dir, cfg, list(range(first, first + args.seeds)), environment())
        if run.cfg.sim.float64 and not jax.config.jax_enable_x64:
            jax.config.update("jax_enable_x64", True)
        trainer = Trainer(run)
    except (ValueError, FileExistsError, FileNotFoundError, checkpoint.CheckpointError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"run directory: {run.path}")
    for result in trainer.train(resume=bool(args.resume), stop_after=args.stop_after, progress=not args.no_progress):
        line = (f"agent {result['agent']} ({result['algo']}): {result['env_steps']} env steps, "
                f"{result.get('env_steps_per_s', float('nan')):.0f} env steps/s")
        if result.get("eval"):
            ev = result["eval"]
            line += (f"; front RPE {ev['front_mean_rpe']:.1f}%  back RPE {ev['back_mean_rpe']:.1f}%  "
                     f"RPE<=10%: {ev['n_feasible']:.0f} (eval targets: {run.cfg.train.eval_targets})")
        print(line)
    return 0
