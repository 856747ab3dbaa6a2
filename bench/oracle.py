"""The per-target CEM oracle on the 726-point test grid: the ceiling of the GRL action space.

  python bench/oracle.py --iterations 10 --population 64 --out oracle.npz

Prints versions and device, then the oracle's front/back mean RPE, feasible count and time.
"""

from __future__ import annotations

import argparse
import functools
import json
import time

import jax

jax.config.update("jax_enable_x64", True)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from jumpjax import SimConfig, SimParams, Simulator  # noqa: E402
from jumpjax.evaluation import oracle
from jumpjax.task import metrics
from jumpjax.task.targets import test_grid  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--population", type=int, default=64)
    parser.add_argument("--out", default=None, help="npz with per-target actions, c_end and RPE")
    args = parser.parse_args()
    print(json.dumps(dict(jax=jax.__version__, mujoco=mujoco.__version__, device=jax.devices()[0].device_kind)))
    targets = test_grid()
    sim, params = Simulator(SimConfig()), SimParams.default()
    batch = len(targets) * args.population
    t = time.perf_counter()
    compiled = jax.jit(sim.rollout).lower(params, jax.ShapeDtypeStruct((batch, 3), np.float64),
                                          jax.ShapeDtypeStruct((batch, 5), np.float64)).compile()
    compile_s = time.perf_counter() - t
    t = time.perf_counter()
    result = oracle.cem_oracle(functools.partial(compiled, params), targets, jax.random.key(0),
                               iterations=args.iterations, population=args.population,
                               elites=max(1, args.population // 8))
    seconds = time.perf_counter() - t
    summary = metrics.summarize(result["rpe"], targets)
    print(json.dumps(dict(summary, compile_s=compile_s, seconds=seconds, seconds_per_target=seconds / len(targets),
                          episodes_per_target=args.iterations * args.population,
                          best_rpe_median_per_iteration=np.median(result["history"], axis=1).round(4).tolist())))
    if args.out:
        np.savez(args.out, targets=targets, actions=result["actions"], c_end=result["c_end"], rpe=result["rpe"])


if __name__ == "__main__":
    main()
