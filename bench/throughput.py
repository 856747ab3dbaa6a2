"""Throughput of the MJX jump pool at steady state per simulator mode, and MuJoCo C one jump at a time.

Prints versions and device first, a table last, and writes every number to --out (JSON).
Actions are uniform in [-1, 1]^5 (the exploration phase), targets from the training cylinder.
  python bench/throughput.py --modes accurate,fast --pool 1024:10,4096:10 --c-jumps 32 --out bench.json
(--batches adds the old fixed-batch rollout, which waits for each batch's slowest jump.)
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

from jumpjax import SimConfig, SimParams, Simulator  # noqa: E402
from jumpjax.jump import mujoco_c, pool
from jumpjax.jump.config import FAST_SOLVER  # noqa: E402
from jumpjax.jump.model import load  # noqa: E402
from jumpjax.task.targets import sample_training_targets  # noqa: E402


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


def bench_c(n_jumps, controller="xla"):
    """MuJoCo C with the same episode logic (``controller``: compiled by XLA, or numpy), one jump at
    a time, and its physics alone. The compiled controller is compiled before the clock starts."""
    params = SimParams()
    targets, actions = inputs(n_jumps)
    if controller == "xla":
        mujoco_c.rollout(params, targets[:1], actions[:1], controller=controller)
    t = time.perf_counter()
    records = mujoco_c.rollout(params, targets, actions, controller=controller)
    seconds = time.perf_counter() - t
    steps = int(np.sum(records.steps))
    monopod = load(SimConfig())
    data = monopod.new_data()
    n = 5000
    t = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(monopod.model, data)
    physics = (time.perf_counter() - t) / n
    row = dict(jumps=n_jumps, controller=controller, seconds=seconds, jumps_per_s=n_jumps / seconds,
               steps_per_s=steps / seconds, mean_episode_steps=steps / n_jumps, physics_only_us_per_step=physics * 1e6,
               physics_only_jumps_per_s=1.0 / (physics * steps / n_jumps))
    print(f"mujoco C, {controller} controller, one at a time: {n_jumps / seconds:8.1f} jumps/s  {steps / seconds:10.0f} "
          f"steps/s; mj_step alone {physics * 1e6:.1f} us/step = {row['physics_only_jumps_per_s']:.0f} jumps/s", flush=True)
    return row


MODES = {  # name: SimConfig overrides
    "accurate": {},  # float64, Newton 4/4, the reference's numeric IK: evaluation and parity
    "accurate-closed": {"ik": "closed_form"},
    "fast": FAST_SOLVER,  # float32, Newton 3, line search 1: the training mode
    "fast-closed": {**FAST_SOLVER, "ik": "closed_form"},
    # MJX's CG solver, no Cholesky per iteration: at 6 / 3 iterations it replays the authors' jumps as the fast mode
    # does (BENCHMARKS.md, "MJX's CG solver"), and on an H100 it is 4.5 % slower than it; not validated for training
    "fast-cg": {**FAST_SOLVER, "solver": "cg", "solver_iterations": 6, "ls_iterations": 3},
    # fewer Newton iterations: the contact solve is not converged, and `best` trained so scores 9 (2) and 17 (1) points
    # worse front RPE in the accurate engine (BENCHMARKS.md, "The step's candidates"): for comparison only
    "newton2": {"float64": False, "solver_iterations": 2, "ls_iterations": 1},
    "newton1": {"float64": False, "solver_iterations": 1, "ls_iterations": 1},
    # MJX's Cholesky factorisations by the library (a LAPACK / cuSOLVER call each) instead of the
    # default element-wise code (SimConfig.linalg): the A/B of that default
    "fast-library": {**FAST_SOLVER, "linalg": "library"},
    "fast-closed-library": {**FAST_SOLVER, "ik": "closed_form", "linalg": "library"},
    "accurate-library": {"linalg": "library"},
}


def pool_programs(cfg, slots, steps, rounds=(3, 8)):
    """The steady-state measurement's programs: per round r, ``pool.collect`` over r * B jumps,
    stopped once (r - 2) * B are harvested (so no slot ever empties), compiled and run once
    untimed. Returns [(compiled, its inputs, compile seconds)] in the order of ``rounds``."""
    sim = Simulator(cfg)
    params = SimParams.default()
    fn = jax.jit(lambda t, a, stop: pool.collect(sim, params, t, a, slots, steps, stop))
    programs = []
    for r in rounds:
        targets, actions = inputs(r * slots, seed=r)
        t = time.perf_counter()
        stop = np.int32((r - 2) * slots)
        compiled = fn.lower(targets, actions, stop).compile()
        compile_s = time.perf_counter() - t
        jax.block_until_ready(compiled(targets, actions, stop))
        programs.append((compiled, (targets, actions, stop), compile_s))
    return programs


def timed_round(program) -> dict:
    """One timed run of a ``pool_programs`` entry: seconds, jumps harvested, useful and computed steps."""
    compiled, args, compile_s = program
    t = time.perf_counter()
    _, iterations, useful, computed, harvested = jax.block_until_ready(compiled(*args))
    return dict(seconds=time.perf_counter() - t, jumps=int(harvested), useful=int(useful), computed=int(computed),
                compile_s=compile_s)


def header() -> dict:
    """The versions, devices and flags a benchmark prints first."""
    return dict(jax=jax.__version__, mujoco=mujoco.__version__, backend=jax.default_backend(),
                devices=[str(d) for d in jax.devices()], device_kind=jax.devices()[0].device_kind,
                xla_flags=os.environ.get("XLA_FLAGS", ""), cpu_count=os.cpu_count())


def steady_rates(short: dict, long: dict) -> dict:
    """The steady state between two ``timed_round``s of ``pool_programs`` (the shorter first): their
    difference removes the common ramp-up. Seconds, jumps and useful / computed steps per second,
    and useful / computed."""
    dt = long["seconds"] - short["seconds"]
    useful, computed = long["useful"] - short["useful"], long["computed"] - short["computed"]
    return dict(seconds=dt, jumps_per_s=(long["jumps"] - short["jumps"]) / dt, useful_steps_per_s=useful / dt,
                computed_steps_per_s=computed / dt, useful_fraction=useful / computed)


def bench_pool(cfg, slots, steps, rounds=(3, 8)):
    """The pool at steady state: two runs of ``pool.collect`` over r * B jumps (``pool_programs``),
    differenced (``steady_rates``)."""
    runs = [timed_round(p) for p in pool_programs(cfg, slots, steps, rounds)]
    a, b = runs
    row = dict(slots=slots, pool_steps=steps, **steady_rates(a, b), compile_s=a["compile_s"], runs=runs)
    print(f"pool B {slots:>6} K {steps:>3}: {row['jumps_per_s']:9.0f} jumps/s  {row['useful_steps_per_s'] / 1e6:7.3f} M useful"
          f" / {row['computed_steps_per_s'] / 1e6:7.3f} M computed steps/s (useful {row['useful_fraction']:.2f}; "
          f"compile {a['compile_s']:.1f} s)", flush=True)
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--modes", default="accurate,fast", help=f"comma list of {', '.join(MODES)}")
    parser.add_argument("--pool", default="1024:10,4096:10", help="comma list of SLOTS:K for the pool at steady state")
    parser.add_argument("--batches", default="", help="comma list of fixed-batch rollout sizes (the old engine)")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--c-jumps", type=int, default=32, help="0 skips the MuJoCo C baseline")
    parser.add_argument("--c-numpy-jumps", type=int, default=0,
                        help="also time MuJoCo C with the numpy controller on this many jumps (about 2 s each)")
    parser.add_argument("--host-devices", type=int, default=0,
                        help="split the batch over N CPU host devices (sets XLA_FLAGS before JAX starts)")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    if args.host_devices:
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") +
                                   f" --xla_force_host_platform_device_count={args.host_devices}").strip()
    info = header()
    print(json.dumps(info), flush=True)
    results = dict(header=info, args=vars(args), mjx=[], pool=[])

    def save():
        if args.out:
            with open(args.out, "w") as f:
                json.dump(results, f, indent=1)

    for mode in args.modes.split(","):
        cfg = SimConfig(**MODES[mode])
        print(f"-- MJX, mode {mode}: {MODES[mode] or 'defaults'}", flush=True)
        for spec in (s for s in args.pool.split(",") if s):
            slots, steps = (int(x) for x in spec.split(":"))
            results["pool"].append(dict(bench_pool(cfg, slots, steps), mode=mode))
            save()
        if args.batches:
            def on_row(row, mode=mode):
                results["mjx"].append(dict(row, mode=mode))
                save()

            bench_mjx(cfg, [int(b) for b in args.batches.split(",")], args.repeats, on_row)
    if args.c_jumps:
        results["mujoco_c"] = bench_c(args.c_jumps)
        if args.c_numpy_jumps:
            results["mujoco_c_numpy"] = bench_c(args.c_numpy_jumps, controller="numpy")
    save()
    print("\nmode              slots   K   jumps/s  useful Msteps/s  computed Msteps/s  useful/computed")
    for r in results["pool"]:
        print(f"{r['mode']:<16} {r['slots']:>6} {r['pool_steps']:>3} {r['jumps_per_s']:>9.0f} {r['useful_steps_per_s'] / 1e6:>12.3f}"
              f" {r['computed_steps_per_s'] / 1e6:>16.3f} {r['useful_fraction']:>12.2f}")
    for r in results["mjx"]:
        print(f"fixed batch {r['mode']:<12} {r['batch']:>7} {r['jumps_per_s']:>10.0f} jumps/s "
              f"{r['useful_steps_per_s'] / 1e6:>8.3f} useful / {r['computed_steps_per_s'] / 1e6:.3f} computed Msteps/s")


if __name__ == "__main__":
    main()
