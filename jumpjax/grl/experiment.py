"""The host side of training: agents, sharding, evaluation, logs, checkpoints and resume.

Several agents (seeds x sweep combinations) train in one compiled program: their states and
hyperparameters are stacked on a leading axis that ``train_chunk`` and ``evaluate`` take; with
several local devices that axis is sharded across them. Between chunks the host evaluates,
logs (CSV, TensorBoard, a progress bar) and saves per-agent checkpoints.
"""

from __future__ import annotations

import collections
import concurrent.futures
import json
import os
import platform
import shutil
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jumpjax import __version__
from jumpjax.grl import demonstrations, run_logs, trainer
from jumpjax.runs import checkpoint, determinism, program_cache
from jumpjax.runs.run_config import RunConfig, apply_overrides, to_dict
from jumpjax.runs.run_dir import Agent, RunDir
from jumpjax.jump.simulator import Simulator
from jumpjax.task.targets import load_targets



def environment() -> dict:
    device = jax.devices()[0]
    return dict(jumpjax=__version__, jax=jax.__version__, mujoco=mujoco.__version__,
                mjx=mujoco.__version__, python=platform.python_version(), backend=jax.default_backend(),
                device=device.device_kind, device_count=jax.device_count(), xla_flags=os.environ.get("XLA_FLAGS", ""))


def _check_deterministic(cfg: RunConfig):
    if cfg.train.deterministic and not determinism.enabled():
        raise ValueError(f"train.deterministic is set but XLA_FLAGS lacks {determinism.FLAG}: use train.py "
                         "--deterministic (or set the flag before JAX starts)")


# The compiled (chunk, evaluate) programs of this process, by everything they depend on. A second
# Experiment of the same configuration (a resumed run, a rerun in a notebook, the tests) reuses
# them instead of tracing and compiling again; the persistent XLA cache serves later processes.
_PROGRAMS: "collections.OrderedDict[tuple, tuple]" = collections.OrderedDict()
_PROGRAMS_KEPT = 4


def _remember(key, programs) -> None:
    """Keeps ``programs`` under ``key``, the least recently used beyond ``_PROGRAMS_KEPT`` dropped."""
    _PROGRAMS[key] = programs
    while len(_PROGRAMS) > _PROGRAMS_KEPT:
        _PROGRAMS.popitem(last=False)


class _Compiling:
    """A compiled program that may still be compiling: the first call waits for it.

    ``when`` is ``"now"`` (compiled here), ``"background"`` (in a thread, while the caller goes on:
    its time is not the caller's), ``"beside"`` (in a thread, beside other compiles that the caller
    then waits with: its time is part of the caller's) or ``"lazy"`` (at the first call or
    ``compile_s``, so a program that is never called is never compiled)."""

    def __init__(self, compile_fn, when: str):
        def timed():
            t = time.perf_counter()
            program = compile_fn()
            return program, time.perf_counter() - t
        if when not in ("now", "background", "beside", "lazy"):
            raise ValueError(f"when must be now, background, beside or lazy, got {when!r}")
        self.background = when == "background"
        self._timed, self._future = timed, None
        if when in ("background", "beside"):
            pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="jumpjax-compile")
            self._future = pool.submit(timed)
            pool.shutdown(wait=False)
        elif when == "now":
            self._start()

    def _start(self):
        if self._future is None:
            self._future = concurrent.futures.Future()
            self._future.set_result(self._timed())
        return self._future

    @property
    def compiled(self) -> bool:
        """Whether the compile has started (``lazy`` ones start at their first use)."""
        return self._future is not None

    @property
    def compile_s(self) -> float:
        """Seconds the compile took (waits for it)."""
        return self._start().result()[1]

    def __call__(self, *args):
        return self._start().result()[0](*args)


def _abstract(x):
    """The shape of an input (a program compiles from shapes: the chunk donates the state's
    buffers); a sharded input keeps its sharding."""
    sharding = getattr(x, "sharding", None)
    return jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding if isinstance(sharding, NamedSharding) else None)


def quick_compile_options(backend: str) -> dict | None:
    """XLA options for the programs that run for little time beside their compile: the initial
    state (once) and the evaluations (one rollout each, latency-bound). On a GPU they skip XLA's
    autotuning: on one H100 the deferred evaluation then compiled in 15.9 s instead of 35.9 s and
    ran as fast (BENCHMARKS.md, "A cache of the chunk's traced program"). The training chunk keeps
    XLA's defaults: with no autotuning its training took 38 s instead of 30 s."""
    return {"xla_gpu_autotune_level": 0} if backend in ("gpu", "cuda", "rocm") else None


def init_compile_options(backend: str) -> dict | None:
    """XLA options for the initial state's program, which runs once: ``quick_compile_options``,
    and on the CPU LLVM's -O1. At the default -O2 LLVM spends 6-12 s on the networks' random
    initialisers (threefry and the truncated normal), at -O1 1.5-2 s, and the agents' networks,
    buffers and keys come out bit for bit the same, the empty slots' placeholder plans to round-off
    (tests/test_trainer.py checks both against the agents built op by op; BENCHMARKS.md, "The test
    suite's traces and the initial state's compile")."""
    return {"xla_backend_optimization_level": 1} if backend == "cpu" else quick_compile_options(backend)


# a copy of a tree on its device, in one program (op by op, each leaf shape compiled its own)
_device_copy = jax.jit(lambda tree: jax.tree.map(jnp.copy, tree))


_STALE_SHAPES = ("the program cache's shapes of the initial state are not the state's: the entry is removed; "
                 "run again (or with --cache-dir none)")


def _shapes_of(tree):
    return jax.tree.structure(tree), [(tuple(x.shape), str(x.dtype)) for x in jax.tree.leaves(tree)]


def _stack(trees):
    """Stacks the agents' trees on the host (jnp.stack would compile one program per leaf shape)."""
    return jax.tree.map(lambda *xs: jnp.asarray(np.stack([np.asarray(x) for x in xs])), *trees)


class Experiment:
    """One run directory: ``config.json``, and ``agent_XXX/`` with metrics, events, checkpoints."""

    def __init__(self, run: RunDir):
        self.run = run
        cfg, agents = run.cfg, run.agents
        _check_deterministic(cfg)
        self.cfg, self.run_dir, self.agents = cfg, run.path, agents
        self.sim = Simulator(cfg.sim)
        accurate = cfg.train.eval_accurate and jax.config.jax_enable_x64 and cfg.sim.accurate() != cfg.sim
        self.eval_sim = Simulator(cfg.sim.accurate()) if accurate else self.sim
        self.hparams = _stack([trainer.make_hparams(apply_overrides(cfg, a.overrides)) for a in agents])
        self.mesh = self._mesh(len(agents))
        self.demos, self.demo_meta = self._demonstrations()
        self._train_chunk = lambda s, h, end, d: trainer.train_chunk(self.sim, cfg, s, h, end, d)
        self._chunk = jax.jit(self._train_chunk, donate_argnums=0)
        self.chunk_loaded = False  # the chunk's traced program came from program_cache (not traced here)
        self.eval_targets = load_targets(cfg.train.eval_targets)
        self._eval = jax.jit(lambda p, h: trainer.evaluate(self.eval_sim, cfg, p, h, self.eval_targets)["summary"])

    # ---- construction -------------------------------------------------------------------
    DEMONSTRATIONS = "demonstrations.npz"  # a run's copy of its train.demonstrations file

    @staticmethod
    def create(cfg: RunConfig, run_dir: str, seeds: list[int], sweep: list[dict]) -> "Experiment":
        _check_deterministic(cfg)
        agents = [Agent(seed, combo) for combo in sweep for seed in seeds]
        for combo in sweep:  # each agent's configuration is checked before the run directory exists
            apply_overrides(cfg, combo)
        if cfg.train.demonstrations:
            demonstrations.load(cfg.train.demonstrations)  # a bad file fails here, not in a half-made run
        run = RunDir.create(run_dir, cfg, agents, environment())
        if cfg.train.demonstrations:  # the run keeps its own copy, so that --resume needs nothing else
            shutil.copyfile(cfg.train.demonstrations, os.path.join(run_dir, Experiment.DEMONSTRATIONS))
        return Experiment(run)

    @staticmethod
    def load(run_dir: str) -> "Experiment":
        return Experiment(RunDir(run_dir))

    def _demonstrations(self):
        """The run's oracle demonstrations (its copy of ``train.demonstrations``) and their
        metadata, or (None, None)."""
        if not self.cfg.train.demonstrations:
            return None, None
        copy = os.path.join(self.run_dir, self.DEMONSTRATIONS)
        return demonstrations.load(copy if os.path.exists(copy) else self.cfg.train.demonstrations)

    def _mesh(self, n_agents: int):
        devices = jax.devices()
        if len(devices) > 1 and n_agents % len(devices) == 0:
            return Mesh(np.array(devices), ("agents",))
        return None

    def _place(self, tree):
        if self.mesh is None:
            return tree
        return jax.device_put(tree, NamedSharding(self.mesh, PartitionSpec("agents")))

    # ---- state and checkpoints ---------------------------------------------------------
    def initial_state(self):
        """The agents' fresh states, stacked, from one compiled program. Run op by op, the flax and
        MJX initialisers compiled dozens of small programs, and a tiny run started about 7 s later."""
        keys = self._keys()
        return self._built(self._init_lowered(keys), keys)

    def _init_lowered(self, keys):
        """The initial state's program, traced and lowered (``.out_info``: the state's shapes)."""
        return jax.jit(self._init).lower(keys)

    def _state_key(self, keys) -> tuple:
        """What the initial state's shapes depend on (``program_cache.shapes``): the whole
        configuration, the agents' keys and the precision flag."""
        return (json.dumps(to_dict(self.cfg), sort_keys=True), np.shape(keys), bool(jax.config.jax_enable_x64),
                jax.default_backend())

    def _state_beside(self, keys):
        """(the fresh state's shapes, whether they came from the program cache, a future of (the
        state, when it was built)). The state is compiled and run in a thread; its program is traced
        here, for its shapes, or on a warm run in that thread, the shapes read from the cache."""
        lowered = {}

        def trace():
            lowered["init"] = self._init_lowered(keys)
            return lowered["init"].out_info

        def build():
            program = lowered["init"] if "init" in lowered else self._init_lowered(keys)
            return jax.block_until_ready(self._built(program, keys)), time.perf_counter()

        shapes, loaded = program_cache.shapes("state", self._state_key(keys), trace)
        pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="jumpjax-init")
        building = pool.submit(build)
        pool.shutdown(wait=False)
        return shapes, loaded, building

    def _stale_shapes(self, keys) -> RuntimeError:
        """Removes the program cache's entry of the state's shapes (they proved wrong); the error to raise."""
        program_cache.forget("state", self._state_key(keys))
        return RuntimeError(_STALE_SHAPES)

    def _built(self, lowered, keys):
        """The state that ``lowered`` (``_init_lowered(keys)``) computes: compiled, run, placed."""
        return self._place(lowered.compile(init_compile_options(jax.default_backend()))(keys))

    def state_shapes(self):
        """The shapes and dtypes of ``initial_state()``, traced but not compiled or run."""
        return jax.eval_shape(self._init, self._keys())

    def _abstract_state(self, shapes):
        """A state's ``shapes`` as the programs compile from them: on the agents' sharding, if any."""
        sharding = None if self.mesh is None else NamedSharding(self.mesh, PartitionSpec("agents"))
        return jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding), shapes)

    def _keys(self):
        return np.stack([np.asarray(jax.random.PRNGKey(a.seed)) for a in self.agents])  # any int seed, as before

    def _init(self, keys):
        return jax.vmap(lambda key: trainer.init_agent_from_key(self.sim, key, self.cfg))(keys)

    def checkpoint_steps(self) -> list[int]:
        return self.run.checkpoint_steps()

    def latest_checkpoint(self) -> int:
        return self.run.latest_checkpoint()

    def restore(self, step: int):
        like = jax.eval_shape(lambda: trainer.init_agent(self.sim, 0, self.cfg))  # shapes only
        states = [checkpoint.restore(self.run.checkpoint_dir(i), step, like)
                  for i in range(len(self.agents))]
        state = _stack(states)
        if int(np.asarray(state.episodes).min()) != step or int(np.asarray(state.episodes).max()) != step:
            raise checkpoint.CheckpointError(f"checkpoint {step} holds episode counters {np.asarray(state.episodes)}")
        return self._place(state)

    def _save(self, state, episodes: int, writer: concurrent.futures.Executor) -> concurrent.futures.Future:
        """Checkpoints every agent at ``episodes``. A copy of the state is taken here, on the device
        (the next chunk donates the state's buffers), and ``writer`` brings it to the host and
        writes the files (one at a time, in order) while training goes on: the device does not
        wait for the host copy. The returned future says when (and whether) they are on disk."""
        keep = set(self._milestone_steps())
        copy = _device_copy(state)

        def write():
            host = jax.device_get(copy)
            for i in range(len(self.agents)):
                agent_state = jax.tree.map(lambda x: x[i], host)
                checkpoint.save(self.run.checkpoint_dir(i), episodes, agent_state, keep)

        return writer.submit(write)

    def _milestone_steps(self) -> list[int]:
        """The kept checkpoints: exactly the milestones (chunks end there), and the end."""
        total = self.cfg.train.episodes
        return sorted({m for m in self.cfg.train.checkpoint_episodes if m <= total} | {total})

    def _program_key(self, state) -> tuple:
        """What the compiled programs depend on: the static configuration sections (the traced ones,
        ``td3_hparams`` and ``sim_params``, reach them as arguments, as in a sweep), the eval
        targets, the shapes, shardings and dtypes of their inputs, and the precision flag."""
        def signature(tree):  # a state and its abstract shapes give one key (a device's default sharding: None)
            return tuple((x.shape, str(x.dtype), str(_abstract(x).sharding)) for x in jax.tree.leaves(tree))
        static = {k: v for k, v in to_dict(self.cfg).items() if k in ("train", "td3", "sim")}
        static["train"] = {k: v for k, v in static["train"].items() if k != "eval_deferred"}  # when, not what
        return (json.dumps(static, sort_keys=True), np.asarray(self.eval_targets).tobytes(),
                str(jax.tree.structure((state, self.hparams, self.demos))), signature((state, self.hparams, self.demos)),
                bool(jax.config.jax_enable_x64), jax.default_backend())

    def _programs(self, state):
        """The compiled chunk and evaluation programs for ``state``, compiled once per process.

        On an accelerator the chunk is compiled first, then the evaluation is traced and compiled
        in a background thread while the first chunks train (awaited at the first evaluation). On
        the CPU a compile during training takes the training's cores (the README's quick run, 2
        cores: 452 s in the background against 406 s at once), so both compile before training, in
        two threads: one XLA:CPU compile keeps about 1.45 of 2 cores busy, and the tiny preset's two
        compiled in 23.8 s side by side against 30.1 s one after the other. With
        ``train.eval_deferred`` the evaluation is compiled only if it is called
        (``_deferred_program`` scores the run)."""
        key = self._program_key(state)
        self._compiled_here = key not in _PROGRAMS
        if key in _PROGRAMS:
            _PROGRAMS.move_to_end(key)
            return _PROGRAMS[key]
        params = jax.tree.map(_abstract, (state.agent.actor_params, self.hparams))
        when = "lazy" if self.cfg.train.eval_deferred else "background" if jax.default_backend() != "cpu" else "beside"
        options = quick_compile_options(jax.default_backend())
        compile_eval = lambda: _Compiling(lambda: self._eval.lower(*params).compile(options), when)
        evaluate = compile_eval() if when == "beside" else None  # it starts before the chunk
        args = (state, self.hparams, np.int32(0), self.demos)
        if self.mesh is None:  # one device: the traced program may come from disk (program_cache)
            chunk, self.chunk_loaded = program_cache.load_or_compile("chunk", key, self._train_chunk, args, donate_first=True)
        else:
            chunk = self._chunk.lower(*args).compile()
        if evaluate is None:
            evaluate = compile_eval()
        else:
            evaluate.compile_s  # noqa: B018 - waits: the CPU trains once both are compiled
        _remember(key, (chunk, evaluate))
        return chunk, evaluate

    def _deferred_program(self, state, n: int) -> _Compiling:
        """The evaluation of ``n`` snapshots of the agents' actors in one rollout (n x agents x
        targets jumps), compiled once per process: on an accelerator in a background thread while
        training runs, on the CPU (whose cores train meanwhile) after the last chunk.
        It takes the snapshots as a tuple and returns each summary with leading axes (n, agents)."""
        key = (self._program_key(state), "deferred", n)
        self._deferred_compiled_here = key not in _PROGRAMS
        if key not in _PROGRAMS:
            cfg, targets = self.cfg, self.eval_targets

            def evaluate(snapshots, hps):
                params = jax.tree.map(lambda *xs: jnp.concatenate(xs), *snapshots)
                tiled = jax.tree.map(lambda x: jnp.concatenate([x] * n), hps)
                summary = trainer.evaluate(self.eval_sim, cfg, params, tiled, targets)["summary"]
                return jax.tree.map(lambda x: x.reshape((n, -1) + x.shape[1:]), summary)

            like = jax.tree.map(_abstract, (tuple([state.agent.actor_params] * n), self.hparams))
            when = "background" if jax.default_backend() != "cpu" else "lazy"  # the CPU's cores train meanwhile
            options = quick_compile_options(jax.default_backend())
            _remember(key, _Compiling(lambda: jax.jit(evaluate).lower(*like).compile(options), when))
        _PROGRAMS.move_to_end(key)
        return _PROGRAMS[key]

    def evaluation_plan(self, start: int, end: int) -> list[int]:
        """The chunk boundaries in (start, end] after which an evaluation is due: every
        ``eval_every`` episodes, every kept milestone, and the end."""
        tc, milestones = self.cfg.train, set(self._milestone_steps())
        plan, previous = [], start
        for boundary in (b for b in tc.boundaries(start) if b <= end):
            if run_logs.due(previous, boundary, tc.eval_every, milestones, end):
                plan.append(boundary)
            previous = boundary
        return plan

    # ---- the loop -----------------------------------------------------------------------
    def train(self, resume: bool = False, stop_after: int | None = None, progress: bool = True,
              loggers: list | None = None) -> dict:
        """Trains to ``cfg.train.episodes`` (or ``stop_after``); returns timings and the last evaluation.

        ``train_s`` counts the chunks and their evaluations (``eval_s`` of it, with any wait for the
        evaluation's background compile; with ``train.eval_deferred``, the one rollout at the end),
        not the checkpoints (``checkpoint_s``: their device copies, and the wait at the end for the
        writer thread, which writes the checkpoints and the log rows). ``init_s`` is the initial (or
        restored) state where it adds to the wall clock: a fresh state is built in a thread while the
        programs compile, so ``init_s`` is only the wait for it after them (``init_total_s`` its own
        time); ``log_s`` is the handing over of rows and the loggers' closing (they are set up in the
        writer thread).

        Every chunk's ``LogRow`` goes to ``loggers`` (default: CSV, TensorBoard, the progress line),
        called in order by one writer thread; all have run when ``train`` returns, and a logger's
        error is raised then.
        """
        tc = self.cfg.train
        start = self.latest_checkpoint() if resume else 0
        end = tc.episodes if stop_after is None else min(stop_after, tc.episodes)
        t, building = time.perf_counter(), None
        if resume:  # restored first: a checkpoint that does not fit fails before any compile
            state = jax.block_until_ready(self.restore(start))
        else:  # built in a thread while the run's programs compile from its shapes
            keys = self._keys()
            shapes, shapes_loaded, building = self._state_beside(keys)
        restored_s = time.perf_counter() - t
        t_compile = time.perf_counter()
        try:
            chunk, evaluate = self._programs(state if building is None else self._abstract_state(shapes))
        except Exception as err:
            if building is not None and shapes_loaded:  # the programs could not take the cached shapes
                raise self._stale_shapes(keys) from err
            raise
        compile_s = time.perf_counter() - t_compile
        t_wait = time.perf_counter()
        if building is not None:
            state, built_at = building.result()
            if shapes_loaded and _shapes_of(state) != _shapes_of(shapes):
                raise self._stale_shapes(keys)
        init_s = restored_s + time.perf_counter() - t_wait  # the wall clock the state added
        init_total_s = restored_s if building is None else built_at - t
        milestones = set(self._milestone_steps())
        plan = self.evaluation_plan(start, end)
        # deferred: each due evaluation keeps a copy of the actors, and one rollout scores them all
        # after the last chunk (its program compiles in the background meanwhile)
        deferred = self._deferred_program(state, len(plan)) if tc.eval_deferred and plan else None
        snapshots = []
        t_log = time.perf_counter()
        bar = run_logs.ProgressLogger(end, start, progress)
        bar.write(f"compiled in {compile_s:.1f} s ({len(self.agents)} agent(s), {jax.device_count()} device(s))")
        episodes, train_s, eval_s, save_s, last_eval = start, 0.0, 0.0, 0.0, None
        # checkpoints and log rows are written by one thread, in order, while the next chunks train:
        # the device does not wait for the host's files (nor the loop for a GIL that a background
        # compile holds). The default loggers are made there too, first (tensorboardX's import and
        # its event files), while the first chunk trains.
        writer, written = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="jumpjax-writer"), []
        made = writer.submit(lambda: [run_logs.CsvLogger(self.run, start), run_logs.TensorBoardLogger(self.run, start),
                                      bar] if loggers is None else loggers)
        written.append(made)
        log_s = time.perf_counter() - t_log

        def log_row(row):
            written.append(writer.submit(lambda: [log(row) for log in made.result()]))
        try:
            for boundary in (b for b in tc.boundaries(start) if b <= end):
                t = time.perf_counter()
                state, sums = chunk(state, self.hparams, np.int32(boundary), self.demos)
                logs = trainer.summarize_logs(jax.device_get(sums))
                done = int(np.asarray(jax.device_get(state.episodes)).min())
                if done != boundary:
                    raise RuntimeError(f"chunk ended at {done} episodes instead of {boundary}")
                if np.any(logs["nonfinite"]):
                    raise FloatingPointError(f"non-finite actions or states before episode {boundary} "
                                             f"(agents {np.nonzero(logs['nonfinite'])[0].tolist()})")
                evals = None
                if boundary in plan and deferred is not None:
                    snapshots.append(_device_copy(state.agent.actor_params))  # the next chunk donates them
                elif boundary in plan:
                    t_eval = time.perf_counter()
                    evals = jax.device_get(evaluate(state.agent.actor_params, self.hparams))
                    eval_s += time.perf_counter() - t_eval
                save = run_logs.due(episodes, boundary, tc.checkpoint_every, milestones, end)
                episodes = boundary
                train_s += time.perf_counter() - t
                t_log = time.perf_counter()
                log_row(run_logs.LogRow(episodes, train_s, logs, evals))
                log_s += time.perf_counter() - t_log
                if save:
                    t_save = time.perf_counter()
                    written.append(self._save(state, episodes, writer))
                    save_s += time.perf_counter() - t_save
                last_eval = evals if evals is not None else last_eval
            if snapshots:
                t_eval = time.perf_counter()
                late = jax.device_get(deferred(tuple(snapshots), self.hparams))
                eval_s += time.perf_counter() - t_eval
                train_s += time.perf_counter() - t_eval
                for m, boundary in enumerate(plan):
                    last_eval = jax.tree.map(lambda x: x[m], late)
                    t_log = time.perf_counter()
                    log_row(run_logs.LogRow(boundary, train_s, {}, last_eval, late=True))
                    log_s += time.perf_counter() - t_log
        finally:
            t_save = time.perf_counter()
            writer.shutdown(wait=True)  # every checkpoint and row on disk before train returns (or raises)
            save_s += time.perf_counter() - t_save
            t_log = time.perf_counter()
            for log in made.result() if made.exception() is None else []:
                log.close()
            bar.close()
            log_s += time.perf_counter() - t_log
        for future in written:
            future.result()  # a failed write (a checkpoint, a logger's row) raises here
        used = deferred if deferred is not None else evaluate
        here = self._deferred_compiled_here if deferred is not None else self._compiled_here
        result = dict(episodes=episodes, compile_s=compile_s, eval_deferred=deferred is not None,
                      eval_compile_s=used.compile_s if here and used.compiled else 0.0,
                      eval_compiled_in_background=used.background, train_s=train_s, eval_s=eval_s,
                      checkpoint_s=save_s, init_s=init_s, init_total_s=init_total_s, log_s=log_s,
                      chunk_loaded=self.chunk_loaded,
                      episodes_per_s=(episodes - start) / max(train_s, 1e-9),
                      eval=jax.tree.map(lambda x: np.asarray(x).tolist(), last_eval))
        with open(os.path.join(self.run_dir, "result.json"), "w") as f:
            json.dump(result, f, indent=2)
        self.state = state
        return result
