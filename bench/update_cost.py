"""Where a GRL training run spends its time: the physics and the pool, or the TD3 updates.

Trains a preset twice in one process with one compiled program (``train.updates_per_episode`` is
traced): once as configured, then with no updates. Only chunks without an evaluation are timed.
The update-free run gives the time per computed physics step (the pool's refill and harvest
included); what the configured run takes beyond its own steps at that rate is the updates' time.
The two runs' episodes differ (the update-free actor never learns), which is why the split goes
through the time per step and not per episode.

  python bench/update_cost.py --preset cpu_study --episodes 4000
  python3 bench/update_cost.py --preset fast --episodes 30000 --out $OUT/update_cost.json   # a GPU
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
from jumpjax.runs import xla_cache  # noqa: E402
from jumpjax.runs.run_config import apply_overrides, make_config, sweep_grid  # noqa: E402


class ChunkTimes:
    """A logger that keeps each chunk's wall time, steps and updates (chunks with an evaluation apart)."""

    def __init__(self):
        self.rows, self.last = [], 0.0

    def __call__(self, row):
        if row.late:  # a deferred evaluation's numbers for an earlier chunk (train.eval_deferred)
            return
        dt, self.last = row.wall_s - self.last, row.wall_s
        self.rows.append(dict(episodes=row.episodes, seconds=dt, evaluated=row.evals is not None,
                              computed_steps=int(np.sum(row.logs["computed_steps"])), updates=int(np.sum(row.logs["updates"]))))

    def close(self):
        pass


def timed_run(cfg, run_dir):
    times = ChunkTimes()
    result = Experiment.create(cfg, run_dir, [0], sweep_grid([])).train(progress=False, loggers=[times])
    timed = [r for r in times.rows if not r["evaluated"]]
    total = lambda k: sum(r[k] for r in timed)
    return dict(compile_s=result["compile_s"], train_s=result["train_s"], chunks=times.rows, timed_s=total("seconds"),
                computed_steps=total("computed_steps"), updates=total("updates"))


def split(configured: dict, no_updates: dict) -> dict:
    """Seconds per physics step (update-free run) and per update (the rest of the configured run)."""
    per_step = no_updates["timed_s"] / max(no_updates["computed_steps"], 1)
    physics_s = configured["computed_steps"] * per_step
    updates_s = configured["timed_s"] - physics_s
    return dict(us_per_computed_step=per_step * 1e6, physics_and_pool_s=physics_s, updates_s=updates_s,
                ms_per_update=updates_s / max(configured["updates"], 1) * 1e3,
                update_share=updates_s / max(configured["timed_s"], 1e-9))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="cpu_study")
    parser.add_argument("--episodes", type=int, default=4000, help="per run; chunks of the preset's chunk_episodes")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    parser.add_argument("--cache-dir", default=None, help="XLA cache (default: a new temporary folder)")
    parser.add_argument("--out", default=None, help="JSON of both runs and the split")
    args = parser.parse_args(argv)
    base = [f"train.episodes={args.episodes}", f"train.eval_every={10 * args.episodes}",
            f"train.checkpoint_episodes={args.episodes}"] + args.set
    cfg = make_config(args.preset, base, backend=jax.default_backend())
    if cfg.train_params.updates_per_episode == 0:
        parser.error("the configured run must make updates (train.updates_per_episode > 0)")
    if args.episodes < 2 * cfg.train.chunk_episodes + cfg.train.random_episodes:
        parser.error(f"--episodes must leave at least two learned chunks after the warm-up "
                     f"(>= {2 * cfg.train.chunk_episodes + cfg.train.random_episodes})")
    cache = args.cache_dir or tempfile.mkdtemp(prefix="jumpjax-xla-")
    xla_cache.enable(cache)
    print(f"jax {jax.__version__}, {jax.devices()[0].device_kind}; preset {args.preset}, {args.episodes} episodes, "
          f"B {cfg.train.batch_jumps}, K {cfg.train.pool_steps}, {cfg.train_params.updates_per_episode} updates/episode",
          flush=True)
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, ratio in (("configured", cfg.train_params.updates_per_episode), ("no_updates", 0.0)):
            t = time.perf_counter()
            runs[name] = timed_run(apply_overrides(cfg, {"train.updates_per_episode": ratio}), os.path.join(tmp, name))
            print(f"{name}: compile {runs[name]['compile_s']:.1f} s, training {runs[name]['train_s']:.1f} s "
                  f"(timed chunks {runs[name]['timed_s']:.1f} s, {runs[name]['computed_steps']} computed steps, "
                  f"{runs[name]['updates']} updates); {time.perf_counter() - t:.1f} s in all", flush=True)
    result = dict(preset=args.preset, episodes=args.episodes, overrides=args.set, device=jax.devices()[0].device_kind,
                  jax=jax.__version__, runs=runs, split=split(runs["configured"], runs["no_updates"]))
    s = result["split"]
    print(f"physics + pool {s['us_per_computed_step']:.3f} us per computed step; "
          f"updates {s['ms_per_update']:.3f} ms each, {100 * s['update_share']:.0f} % of the configured run's timed chunks")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
