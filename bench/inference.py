"""Latency of ``Policy.act`` for one target and its throughput on the 726 test targets.

  python bench/inference.py                          # an untrained actor of the paper's size (256)
  python bench/inference.py --run-dir RUN --out inference.json
  python bench/inference.py --platform cpu           # force the CPU on a GPU machine

Each number is the median of --calls jitted calls after warm-up, each ended by
``block_until_ready``. "numpy in" passes numpy targets (so the time includes the transfer to the
device); "on device" passes targets already there. The paper reports 0.7 ms per inference. The weights do not change the cost, so an
untrained actor times the same as a trained one of its size.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np


def _median_seconds(fn, calls):
    for _ in range(10):
        jax.block_until_ready(fn())
    times = np.empty(calls)
    for i in range(calls):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        times[i] = time.perf_counter() - t
    return float(np.median(times)), float(np.percentile(times, 90))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", default=None, help="default: an untrained actor of the paper preset")
    parser.add_argument("--calls", type=int, default=1000)
    parser.add_argument("--platform", default=None, help="cpu or gpu (default: JAX's default backend)")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    if args.platform:
        jax.config.update("jax_platforms", args.platform)
    jax.config.update("jax_enable_x64", True)  # as eval.py: targets in float64, the actor in float32
    import jax.numpy as jnp

    from jumpjax.evaluation.policy import Policy
    from jumpjax.runs.run_config import make_config
    from jumpjax.task.targets import test_grid

    policy = Policy.load(args.run_dir) if args.run_dir else Policy.untrained(make_config("paper"))
    grid = test_grid()
    one, device_one, device_grid = grid[400], jnp.asarray(grid[400]), jnp.asarray(grid)
    header = dict(jax=jax.__version__, backend=jax.default_backend(), device=jax.devices()[0].device_kind,
                  hidden=policy.cfg.td3.hidden, weights=args.run_dir or "untrained", calls=args.calls)
    print(json.dumps(header), flush=True)
    rows = {}
    for name, n, targets in (("1 target, numpy in", 1, one), ("1 target, on device", 1, device_one),
                             ("726 targets, numpy in", 726, grid), ("726 targets, on device", 726, device_grid)):
        median, p90 = _median_seconds(lambda: policy.act(targets), args.calls)
        rows[name] = dict(median_ms=median * 1e3, p90_ms=p90 * 1e3, targets_per_s=n / median)
        print(f"{name:<23} median {median * 1e3:8.4f} ms  p90 {p90 * 1e3:8.4f} ms  {n / median:11.0f} targets/s  "
              f"per target {0.7e-3 / (median / n):,.0f}x faster than the paper's 0.7 ms", flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(dict(header=header, rows=rows), f, indent=1)


if __name__ == "__main__":
    main()
