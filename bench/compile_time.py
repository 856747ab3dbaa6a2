"""Where a training run's start-up goes: tracing, lowering and XLA compile of its two programs.

A run compiles two programs (``Experiment._programs``): the training chunk and the evaluation.
Each is traced (Python), lowered (StableHLO) and compiled (XLA), here one phase at a time with
the persistent compilation cache off, so every figure is a cold start. Tracing is paid again
by every new process even when the persistent cache has the compiled program, which is why it
is reported apart. Prints the versions and the device first, one line per program last.

  python bench/compile_time.py --preset tiny --seeds 1 4
  python bench/compile_time.py --preset cpu_study --seeds 1 --out results/compile_time_quick.json
  python3 bench/compile_time.py --preset fast --seeds 1 8 --out $OUT/compile_time.json   # a GPU
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from jumpjax.grl.experiment import Experiment  # noqa: E402
from jumpjax.runs.run_config import make_config, sweep_grid  # noqa: E402


def phases(jitted, *args) -> dict:
    """Seconds of trace, lower and compile of ``jitted`` at ``args``, and the StableHLO's size."""
    t0 = time.perf_counter()
    traced = jitted.trace(*args)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    lowered.compile()
    t3 = time.perf_counter()
    return dict(trace_s=t1 - t0, lower_s=t2 - t1, compile_s=t3 - t2, total_s=t3 - t0, hlo_chars=len(lowered.as_text()))


def measure(preset: str, overrides: list[str], seeds: int) -> dict:
    cfg = make_config(preset, overrides, backend=jax.default_backend())
    experiment = Experiment.create(cfg, tempfile.mkdtemp(prefix="jumpjax-compile-"), list(range(seeds)), sweep_grid([]))
    state = experiment.initial_state()
    chunk = phases(experiment._chunk, state, experiment.hparams, np.int32(0), experiment.demos)
    evaluate = phases(experiment._eval, state.agent.actor_params, experiment.hparams)
    return dict(preset=preset, overrides=overrides, agents=seeds, chunk=chunk, evaluate=evaluate)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="tiny")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1], help="agents per program, one program each")
    parser.add_argument("--out", default=None, help="JSON file for the full numbers")
    args = parser.parse_args(argv)
    jax.config.update("jax_enable_compilation_cache", False)
    device = jax.devices()[0].device_kind
    print(f"jax {jax.__version__}, mujoco {__import__('mujoco').__version__}, {device}, "
          f"{os.cpu_count()} CPU(s)", flush=True)
    rows = [measure(args.preset, args.set, n) for n in args.seeds]
    print(f"{'program':<22} {'trace s':>8} {'lower s':>8} {'compile s':>10} {'total s':>8}")
    for row in rows:
        for name in ("chunk", "evaluate"):
            p = row[name]
            print(f"{args.preset} x{row['agents']} {name:<12} {p['trace_s']:8.1f} {p['lower_s']:8.1f} "
                  f"{p['compile_s']:10.1f} {p['total_s']:8.1f}")
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(dict(jax=jax.__version__, device=device, rows=rows), f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
