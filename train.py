"""Train guided-RL jumping policies (TD3 + Bezier planner) on batched MJX jumps.

  python train.py --preset quick                        # a few minutes on a CPU
  python train.py --preset paper                        # the reference settings, 100k episodes
  python train.py --preset paper --seeds 8              # 8 agents in one compiled program
  python train.py --sweep td3.lr=1e-4,3e-4 --set train.episodes=20000
  python train.py --resume runs/quick-20261212-101500
  python train.py --method e2e --algo ppo --preset e2e  # the E2E baseline (brax PPO or --algo td3)
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--method", choices=("grl", "e2e"), default="grl",
                        help="grl (default) or e2e: the end-to-end baseline (reference §7)")
    parser.add_argument("--algo", choices=("td3", "ppo"), default=None, help="E2E trainer (default: the preset's, td3)")
    parser.add_argument("--preset", default="quick", help="paper, fast, best, dr, quick or tiny (default quick); E2E: e2e, e2e_quick, e2e_tiny")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                        help="override a config field, e.g. --set td3.lr=3e-4 (repeatable)")
    parser.add_argument("--seeds", type=int, default=1, help="independent agents per sweep combination")
    parser.add_argument("--seed", type=int, default=None, help="first seed (default: train.seed)")
    parser.add_argument("--sweep", action="append", default=[], metavar="SECTION.FIELD=V1,V2",
                        help="traced hyperparameter values to vmap over (repeatable: Cartesian product)")
    parser.add_argument("--run-dir", default=None, help="default: runs/<preset>-<time>")
    parser.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue a run from its last checkpoint")
    parser.add_argument("--stop-after", type=int, default=None, metavar="EPISODES",
                        help="stop (with a checkpoint) once this many episodes are done")
    parser.add_argument("--float32", action="store_true", help="simulate in float32 (faster on GPU, less faithful)")
    parser.add_argument("--cache-dir", default=None,
                        help="persistent XLA compilation cache (default $JUMPJAX_CACHE_DIR or ~/.cache/jumpjax/xla; 'none': off)")
    parser.add_argument("--deterministic", action="store_true",
                        help="XLA's deterministic GPU ops (run-to-run reproducible on a GPU, slower; recorded as "
                             "train.deterministic; the CPU is deterministic anyway)")
    parser.add_argument("--no-progress", action="store_true")
    return parser.parse_args(argv)


def _saved_deterministic(run_dir: str) -> bool:
    """Whether a saved run trained with XLA's deterministic ops (so a resumed run keeps them)."""
    import json

    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            return json.load(f)["train"].get("deterministic") is True
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False


def _saved_float32(run_dir: str) -> bool:
    """Whether a saved run simulates in float32 (so a resumed run keeps its precision)."""
    import json

    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            return json.load(f)["sim"]["float64"] is False
    except (OSError, ValueError, KeyError, TypeError):
        return False  # Experiment.load reports the problem clearly


def _saved_method(run_dir) -> str:
    """``e2e`` for a saved E2E run directory, else ``grl``."""
    import json

    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            return "e2e" if json.load(f).get("method") == "e2e" else "grl"
    except (OSError, ValueError, TypeError, AttributeError):
        return "grl"


def main(argv=None):
    started = time.perf_counter()  # before the heavy imports, which main makes (and per call, in-process)
    args = parse_args(argv)
    from jumpjax.runs.xla_cache import quiet_native_noise

    quiet_native_noise()  # XLA:CPU's harmless cache-loader errors
    if args.algo and args.method != "e2e" and not args.resume:
        print("error: --algo needs --method e2e", file=sys.stderr)
        return 2
    if args.deterministic or (args.resume and _saved_deterministic(args.resume)):
        from jumpjax.runs import determinism

        try:  # before JAX starts its backend (GRL and E2E alike): XLA reads XLA_FLAGS only then
            determinism.enable()
        except RuntimeError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        print(f"deterministic GPU ops: {determinism.FLAG}")
    if args.method == "e2e" or (args.resume and _saved_method(args.resume) == "e2e"):
        from jumpjax.e2e.run import main as e2e_main

        return e2e_main(args)
    import jax

    if not (_saved_float32(args.resume) if args.resume else args.float32):
        jax.config.update("jax_enable_x64", True)
    if args.deterministic or (args.resume and _saved_deterministic(args.resume)):
        from jumpjax.runs import determinism

        try:
            determinism.check_scatter()
        except RuntimeError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    from jumpjax.grl.experiment import Experiment
    from jumpjax.runs.run_config import make_config, sweep_grid
    from jumpjax.runs import xla_cache

    cache = xla_cache.enable(args.cache_dir)
    programs = os.path.join(cache, "programs") if cache else None  # the chunk's traced program (program_cache)
    print(f"XLA compilation cache: {cache or 'off'}" + (f"; traced programs: {programs}" if programs else ""))

    try:
        if args.resume:
            if args.overrides or args.sweep or args.seeds != 1:
                raise ValueError("--resume continues a run with its saved configuration; drop --set/--sweep/--seeds")
            experiment = Experiment.load(args.resume)
        else:
            overrides = list(args.overrides) + (["sim.float64=false"] if args.float32 else []) \
                + (["train.deterministic=true"] if args.deterministic else [])
            cfg = make_config(args.preset, overrides, backend=jax.default_backend())
            if args.seeds < 1:
                raise ValueError("--seeds must be >= 1")
            first = cfg.train.seed if args.seed is None else args.seed
            run_dir = args.run_dir or os.path.join("runs", f"{args.preset}-{time.strftime('%Y%m%d-%H%M%S')}")
            experiment = Experiment.create(cfg, run_dir, list(range(first, first + args.seeds)), sweep_grid(args.sweep))
    except (ValueError, FileExistsError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"run directory: {experiment.run_dir}")
    if experiment.demos is not None:
        meta = experiment.demo_meta
        print(f"demonstrations: {experiment.demos.size} targets, cloned with td3.bc_weight; solving them cost "
              f"{meta.get('episodes', '?')} episodes and {meta.get('seconds', float('nan')):.0f} s")
    setup_s = time.perf_counter() - started
    from jumpjax.runs import program_cache

    # the chunk's traced program, by what its trace depends on: a warm run skips tracing it too
    with program_cache.enabled(programs):
        result = experiment.train(resume=bool(args.resume), stop_after=args.stop_after, progress=not args.no_progress)
    if result["eval_compiled_in_background"]:
        evaluation = f"+ {result['eval_compile_s']:.1f} s for the evaluation, in the background"
    elif result.get("eval_deferred"):
        evaluation = f"+ {result['eval_compile_s']:.1f} s for the evaluation, after the last chunk"
    else:
        evaluation = f"the evaluation's {result['eval_compile_s']:.1f} s beside it"
    print(f"compile {result['compile_s']:.1f} s ({evaluation}), training {result['train_s']:.1f} s "
          f"({result['episodes_per_s']:.0f} episodes/s), {result['episodes']} episodes"
          + ("; the chunk's traced program loaded from the program cache" if result.get("chunk_loaded") else ""))
    if result["eval"]:
        ev = result["eval"]
        for i in range(len(ev["front_mean_rpe"])):
            print(f"agent {i}: front RPE {ev['front_mean_rpe'][i]:.1f}%  back RPE {ev['back_mean_rpe'][i]:.1f}%  "
                  f"RPE<=10%: {ev['n_feasible'][i]:.0f} (eval targets: {experiment.cfg.train.eval_targets})")
    print(time_line(time.perf_counter() - started, setup_s, result))
    return 0


def time_line(wall_s: float, setup_s: float, result: dict) -> str:
    """Where the process's wall clock went: start-up (imports, the backend, the simulator's settle,
    the run directory), the initial state, compile, training (its evaluations apart), checkpoints,
    the loggers (their set-up and closing; a writer thread writes their rows), and the rest (the
    printing, result.json)."""
    chunks = result["train_s"] - result["eval_s"]
    rest = wall_s - setup_s - sum(result[k] for k in ("init_s", "compile_s", "train_s", "checkpoint_s", "log_s"))
    return (f"wall {wall_s:.1f} s: start-up {setup_s:.1f} s, initial state {result['init_s']:.1f} s, compile "
            f"{result['compile_s']:.1f} s, training {chunks:.1f} s + evaluations {result['eval_s']:.1f} s, "
            f"checkpoints {result['checkpoint_s']:.1f} s, logs {result['log_s']:.1f} s, other {rest:.1f} s")


if __name__ == "__main__":
    code = main()
    from jumpjax.runs.process_exit import exit_now  # after main (its start-up is timed), which imports jumpjax

    exit_now(code)  # without the interpreter's teardown (about 1 s after a GPU run)
