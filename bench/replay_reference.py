"""Replays the authors' published GRL actions in our simulator and reports the gap to Gazebo.

    python bench/replay_reference.py                       # 100k and 50k, MJX, today's defaults
    python bench/replay_reference.py --episodes 12000 25000 50000 75000 100000 --engine both
    python bench/replay_reference.py --set sim.ik=closed_form --out replay.json

Per checkpoint: the landing gap to Gazebo's touchdown CoM (median, p75, p90, over the jumps
that moved in both), the abort-set match, the correlation of per-target RPE, the targets
accurate in both, and the two paper summaries side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from jumpjax.evaluation import reference_replay  # noqa: E402
from jumpjax.runs.run_config import apply_overrides, RunConfig  # noqa: E402


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, nargs="+", default=[100_000, 50_000])
    parser.add_argument("--layer", type=int, default=256, help="256: the default network, 128: the half one")
    parser.add_argument("--engine", choices=("mjx", "mujoco", "both"), default="mjx")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="sim.FIELD=VALUE")
    parser.add_argument("--every", type=int, default=1, help="replay every k-th target only")
    parser.add_argument("--workers", type=int, default=1, help="processes for the MuJoCo C engine")
    parser.add_argument("--out", help="write the full comparison as JSON")
    args = parser.parse_args(argv)
    cfg = apply_overrides(RunConfig(), args.overrides)
    engines = ("mjx", "mujoco") if args.engine == "both" else (args.engine,)
    rows = []
    print(f"jax {jax.__version__}, device {jax.devices()[0].device_kind}; overrides {args.overrides or 'none'}")
    for episodes in args.episodes:
        reference = reference_replay.load(episodes, args.layer)
        subset = slice(None, None, args.every) if args.every > 1 else None
        for engine in engines:
            t = time.perf_counter()
            ours = reference_replay.run(reference, engine, cfg.sim, subset=subset, workers=args.workers)
            result = reference_replay.compare(reference, ours, subset)
            result.update(episodes=episodes, engine=engine, seconds=round(time.perf_counter() - t, 1))
            rows.append(result)
            g, o = result["gazebo"], result["ours"]
            print(f"{episodes:>6} {engine:>6}  gap median {result['gap_median_cm']:.2f} cm  p75 "
                  f"{result['gap_p75_cm']:.2f}  p90 {result['gap_p90_cm']:.2f} along {result['along_median_cm']:+.2f} | aborts "
                  f"{result['aborts_matched']}/{result['aborts_gazebo']} (ours {result['aborts_ours']})  | "
                  f"front {o['front_mean_rpe']:.2f} ({g['front_mean_rpe']:.2f})  back {o['back_mean_rpe']:.2f} "
                  f"({g['back_mean_rpe']:.2f})  feasible {o['n_feasible']} ({g['n_feasible']})  both "
                  f"{result['accurate_both']}  r {result['rpe_correlation']:.3f}  [{result['seconds']} s]",
                  flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(dict(overrides=args.overrides, rows=rows), f, indent=2)


if __name__ == "__main__":
    main()
