"""Throughput of batched jumps in MJX against batch size, and MuJoCo C one jump at a time.

Prints versions and device first, a table last, and writes every number to --out (JSON).
Actions are uniform in [-1, 1]^5 (the exploration phase), targets from the training cylinder.
  python bench/throughput.py --batches 64,256,1024,4096 --c-jumps 32 --out bench.json
The batch is sharded over all local devices; on CPU, --host-devices N (or
XLA_FLAGS=--xla_force_host_platform_device_count=N) splits it over N host devices.
"first call" is compile + first run; "compile" (JSON compile_s) is the ahead-of-time
lower + compile alone. --out is rewritten after every row, so a run cut short keeps its rows.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax

jax.config.update("jax_enable_x64", True)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh, NamedSharding, PartitionSpec  # noqa: E402

from jumpjax import SimConfig, SimParams, Simulator, mujoco_c  # noqa: E402
from jumpjax.model import load  # noqa: E402
from jumpjax.targets import sample_training_targets  # noqa: E402


def inputs(batch, seed=0):
    key_t, key_a = jax.random.split(jax.random.key(seed))
    targets = np.asarray(sample_training_targets(key_t, batch))
    actions = np.asarray(jax.random.uniform(key_a, (batch, 5), minval=-1.0, maxval=1.0))
    return targets, actions


def bench_mjx(cfg, batches, repeats, on_row=None):
    sim = Simulator(cfg)
    params = SimParams.default()
    mesh = Mesh(np.array(jax.devices()), ("batch",))
    sharding = NamedSharding(mesh, PartitionSpec("batch"))
    rollout = jax.jit(sim.rollout)
    rows = []
    for batch in batches:
        targets, actions = (jax.device_put(x, sharding) for x in inputs(batch))
        t = time.perf_counter()
        compiled = rollout.lower(params, targets, actions).compile()
        compile_s = time.perf_counter() - t
        out = jax.block_until_ready(compiled(params, targets, actions))
        first = time.perf_counter() - t
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            out = jax.block_until_ready(compiled(params, targets, actions))
            times.append(time.perf_counter() - t)
        best = min(times)
        useful = int(np.sum(np.asarray(out.records.steps)))
        computed = int(out.loop_steps) * batch
        rows.append(dict(
            batch=batch, seconds=best, compile_and_first=first, compile_s=compile_s, jumps_per_s=batch / best,
            useful_steps_per_s=useful / best, computed_steps_per_s=computed / best,
            loop_steps=int(out.loop_steps), mean_episode_steps=useful / batch,
            aborted_fraction=float(np.mean(np.asarray(out.records.aborted))),
        ))
        print(f"mjx batch {batch:>7}: {best:8.3f} s  {batch / best:10.0f} jumps/s  "
              f"{useful / best / 1e6:7.3f} M useful steps/s  {computed / best / 1e6:7.3f} M computed steps/s  "
              f"(first call {first:.1f} s, compile {compile_s:.1f} s)", flush=True)
        if on_row:
            on_row(rows[-1])
    return rows


def bench_c(n_jumps):
    """MuJoCo C with the same numpy episode logic, one jump at a time, and its physics alone."""
    params = SimParams()
    targets, actions = inputs(n_jumps)
    t = time.perf_counter()
    records = mujoco_c.rollout(params, targets, actions)
    seconds = time.perf_counter() - t
    steps = int(np.sum(records.steps))
    monopod = load(SimConfig())
    data = monopod.new_data()
    n = 5000
    t = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(monopod.model, data)
    physics = (time.perf_counter() - t) / n
    row = dict(jumps=n_jumps, seconds=seconds, jumps_per_s=n_jumps / seconds, steps_per_s=steps / seconds,
               mean_episode_steps=steps / n_jumps, physics_only_us_per_step=physics * 1e6,
               physics_only_jumps_per_s=1.0 / (physics * steps / n_jumps))
    print(f"mujoco C, one at a time: {n_jumps / seconds:8.1f} jumps/s  {steps / seconds:10.0f} steps/s; "
          f"mj_step alone {physics * 1e6:.1f} us/step = {row['physics_only_jumps_per_s']:.0f} jumps/s", flush=True)
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batches", default="64,256,1024,4096")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--c-jumps", type=int, default=32, help="0 skips the MuJoCo C baseline")
    parser.add_argument("--float32", action="store_true", help="also measure MJX in float32")
    parser.add_argument("--float32-batches", default=None,
                        help="comma list of batches for float32 (default: --batches)")
    parser.add_argument("--float32-only", action="store_true", help="measure MJX in float32 only")
    parser.add_argument("--iterations", default="4", help="comma list of MJX Newton iterations")
    parser.add_argument("--host-devices", type=int, default=0,
                        help="split the batch over N CPU host devices (sets XLA_FLAGS before JAX starts)")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    if args.host_devices:
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") +
                                   f" --xla_force_host_platform_device_count={args.host_devices}").strip()
    header = dict(jax=jax.__version__, mujoco=mujoco.__version__, backend=jax.default_backend(),
                  devices=[str(d) for d in jax.devices()],
                  device_kind=jax.devices()[0].device_kind)
    header.update(xla_flags=os.environ.get("XLA_FLAGS", ""), cpu_count=os.cpu_count())
    print(json.dumps(header), flush=True)
    batches = [int(b) for b in args.batches.split(",")]
    batches32 = [int(b) for b in args.float32_batches.split(",")] if args.float32_batches else batches
    results = dict(header=header, args=vars(args), mjx=[])

    def save():
        if args.out:
            with open(args.out, "w") as f:
                json.dump(results, f, indent=1)

    dtypes = [False] if args.float32_only else ([True, False] if args.float32 else [True])
    for iterations in (int(i) for i in args.iterations.split(",")):
        for float64 in dtypes:
            if not float64:
                jax.config.update("jax_enable_x64", False)
            cfg = SimConfig(solver_iterations=iterations, float64=float64)
            print(f"-- MJX, Newton iterations {iterations}, {'float64' if float64 else 'float32'}", flush=True)

            def on_row(row, iterations=iterations, float64=float64):
                results["mjx"].append(dict(row, iterations=iterations, float64=float64))
                save()

            bench_mjx(cfg, batches if float64 else batches32, args.repeats, on_row)
            jax.config.update("jax_enable_x64", True)
    if args.c_jumps:
        results["mujoco_c"] = bench_c(args.c_jumps)
    save()
    print("\nbatch  iters  dtype    jumps/s   useful Msteps/s  computed Msteps/s  first call [s]")
    for r in results["mjx"]:
        print(f"{r['batch']:>7} {r['iterations']:>4} {'f64' if r['float64'] else 'f32':>6} {r['jumps_per_s']:>10.0f} "
              f"{r['useful_steps_per_s'] / 1e6:>12.3f} {r['computed_steps_per_s'] / 1e6:>16.3f} {r['compile_and_first']:>12.1f}")


if __name__ == "__main__":
    main()
