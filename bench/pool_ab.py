"""Paired A/B of the jump pool's steady-state speed between simulator modes, in one process.

bench/throughput.py times each mode once after the other, so on a shared machine whose speed
drifts (this CPU) two modes measured minutes apart are not comparable. Here every mode's pool
program is compiled first; then each repeat times every mode in turn (A B A B ...), and the
table gives each mode's median and the per-repeat ratio to the first mode, with its range.
  python bench/pool_ab.py --modes fast-closed,fast-closed-library --pool 125:10 --repeats 7
The steady-state estimate is throughput.py's: two collects over 3 B and 8 B jumps, each stopped
before any slot empties, differenced.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, __file__.rsplit("/", 1)[0])
import throughput  # noqa: E402

from jumpjax import SimConfig, SimParams, Simulator  # noqa: E402
from jumpjax.jump import pool  # noqa: E402

ROUNDS = (3, 8)


def compiled_pool(cfg, slots, steps):
    """Per round r: (compiled collect, its inputs), for ``throughput.bench_pool``'s two runs."""
    sim, params = Simulator(cfg), SimParams.default()
    fn = jax.jit(lambda t, a, stop: pool.collect(sim, params, t, a, slots, steps, stop))
    out = []
    for r in ROUNDS:
        targets, actions = throughput.inputs(r * slots, seed=r)
        stop = np.int32((r - 2) * slots)
        compiled = fn.lower(targets, actions, stop).compile()
        jax.block_until_ready(compiled(targets, actions, stop))  # a first run, not timed
        out.append((compiled, (targets, actions, stop)))
    return out


def steady_useful_steps_per_s(programs):
    """Useful physics steps per second between the two rounds (the common ramp-up removed)."""
    runs = []
    for compiled, args in programs:
        t = time.perf_counter()
        _, _, useful, _, _ = jax.block_until_ready(compiled(*args))
        runs.append((time.perf_counter() - t, int(useful)))
    (t3, u3), (t8, u8) = runs
    return (u8 - u3) / (t8 - t3)


def versions():
    return dict(jax=jax.__version__, mujoco=mujoco.__version__, backend=jax.default_backend(),
                device_kind=jax.devices()[0].device_kind)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--modes", default="fast-closed,fast-closed-library", help=f"comma list of {', '.join(throughput.MODES)}")
    parser.add_argument("--pool", default="125:10", help="SLOTS:K")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    modes = args.modes.split(",")
    unknown = [m for m in modes if m not in throughput.MODES]
    if unknown or len(modes) < 2:
        parser.error(f"give two or more modes of {sorted(throughput.MODES)}; unknown: {unknown}")
    slots, steps = (int(x) for x in args.pool.split(":"))
    print(json.dumps(versions()), flush=True)
    programs = {m: compiled_pool(SimConfig(**throughput.MODES[m]), slots, steps) for m in modes}
    rates = {m: [] for m in modes}
    for i in range(args.repeats):
        for m in modes:
            rates[m].append(steady_useful_steps_per_s(programs[m]))
        print(f"repeat {i}: " + "  ".join(f"{m} {rates[m][-1] / 1e6:.4f} M" for m in modes), flush=True)
    base = modes[0]
    print(f"\npool B {slots} K {steps}, {args.repeats} repeats in turn; useful M steps/s, median (min-max); "
          f"ratio to {base} per repeat, median (min-max)")
    result = dict(versions=versions(), slots=slots, pool_steps=steps, repeats=args.repeats, modes={})
    for m in modes:
        ratios = [a / b for a, b in zip(rates[m], rates[base])]
        print(f"{m:<22} {statistics.median(rates[m]) / 1e6:.4f} ({min(rates[m]) / 1e6:.4f}-{max(rates[m]) / 1e6:.4f})   "
              f"{statistics.median(ratios):.3f} ({min(ratios):.3f}-{max(ratios):.3f})")
        result["modes"][m] = dict(sim=throughput.MODES[m], useful_steps_per_s=rates[m], ratio_to_first=ratios)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
