"""The numeric IK's fused kernel against its XLA loop, on the device at hand (issue 8).

  python bench/ik_kernel.py --out ik_kernel.json

1. Batches of solves (points from a box around the leg's workspace, from q0): the kernel's angles
   and flags against the XLA loop's, and the time of one batch each (float64 and float32).
2. Whole jumps: the 726-point grid with seeded uniform actions through ``Simulator.rollout`` in
   the accurate engine, once with each IK; how far the landings differ, and the time of a rollout.
On a GPU the kernel is Triton's; elsewhere the Pallas interpreter's (a correctness check only).
Exits 1 if the angles of converged solves differ by more than 1e-9 rad (float64).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from jumpjax import SimConfig, SimParams, Simulator  # noqa: E402
from jumpjax.robot import ik_kernel, kinematics  # noqa: E402
from jumpjax.task.targets import test_grid  # noqa: E402


def best_time(fn, *args, repeats=10):
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t)
    return min(times)


def solves(sim: Simulator, n: int, repeats: int) -> dict:
    geo, q0 = sim.robot.geometry, sim.robot.q0_leg
    points = np.random.default_rng(0).uniform([-0.3, -0.3, -0.45], [0.3, 0.3, -0.05], (n, 3))
    with sim._precision():
        p = jnp.asarray(points, sim.dtype)
        q_init = jnp.broadcast_to(jnp.asarray(q0, sim.dtype), p.shape)
        loop = jax.jit(jax.vmap(lambda a, b: kinematics.dls_solve(jnp, geo, a, b, 200, 1e-7, 1e-6)))
        interpret = kinematics.ik_kernel_backend() != "triton"
        kernel = jax.jit(lambda a, b: ik_kernel.solve_batch(geo, a, b, 200, 1e-7, 1e-6, interpret=interpret))
        (q_l, done_l), (q_k, done_k) = loop(p, q_init), kernel(p, q_init)
        t_loop, t_kernel = best_time(loop, p, q_init, repeats=repeats), best_time(kernel, p, q_init, repeats=repeats)
    q_l, q_k, done_l, done_k = map(np.asarray, (q_l, q_k, done_l, done_k))
    both = done_l & done_k
    return dict(n=n, dtype=str(sim.dtype), converged=float(done_l.mean()), flag_mismatches=int((done_l != done_k).sum()),
                max_dq_converged=float(np.abs(q_l - q_k)[both].max()), bitwise_equal=float(np.mean(np.all(q_l == q_k, axis=1))),
                loop_ms=1e3 * t_loop, kernel_ms=1e3 * t_kernel)


def jumps(repeats: int) -> dict:
    targets = np.asarray(test_grid())
    actions = np.random.default_rng(1).uniform(-1, 1, (len(targets), 5))
    out, caller = {}, os.environ.get("JUMPJAX_IK_KERNEL")
    for mode in ("xla", "kernel"):
        os.environ["JUMPJAX_IK_KERNEL"] = "xla" if mode == "xla" else ("triton" if jax.default_backend() == "gpu" else "interpret")
        sim = Simulator(SimConfig())  # accurate: float64, Newton 4/4, the numeric IK
        rollout = jax.jit(lambda t, a, sim=sim: sim.rollout(SimParams.default(), t, a).records)
        t = time.perf_counter()
        records = jax.block_until_ready(rollout(targets, actions))
        first = time.perf_counter() - t
        out[mode] = dict(records=jax.tree.map(np.asarray, records), first_s=first,
                         run_s=best_time(rollout, targets, actions, repeats=repeats))
    if caller is None:
        os.environ.pop("JUMPJAX_IK_KERNEL")
    else:
        os.environ["JUMPJAX_IK_KERNEL"] = caller
    a, b = out["xla"]["records"], out["kernel"]["records"]
    dc = np.linalg.norm(a.c_end - b.c_end, axis=1)
    return dict(n=len(targets), max_dc_end=float(dc.max()), median_dc_end=float(np.median(dc)),
                jumps_over_1mm=int((dc > 1e-3).sum()), jumps_over_1um=int((dc > 1e-6).sum()),
                ik_flag_mismatches=int((a.ik_clipped != b.ik_clipped).sum()),
                steps_mismatches=int((a.steps != b.steps).sum()),
                **{f"{m}_{k}": out[m][k] for m in out for k in ("first_s", "run_s")})


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", default="5000")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    print("jax", jax.__version__, "mujoco", mujoco.__version__, jax.devices()[0].device_kind, flush=True)
    result = dict(jax=jax.__version__, mujoco=mujoco.__version__, device=jax.devices()[0].device_kind, solves=[])
    for float64 in (True, False):
        sim = Simulator(SimConfig(float64=float64))
        for n in (int(s) for s in args.sizes.split(",")):
            row = solves(sim, n, args.repeats)
            result["solves"].append(row)
            print(json.dumps(row), flush=True)
    result["jumps"] = jumps(max(1, args.repeats // 5))
    print(json.dumps(result["jumps"]), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)
    print("| solves | dtype | loop ms | kernel ms | max |dq| (converged) | flag mismatches |")
    for r in result["solves"]:
        print(f"| {r['n']} | {r['dtype']} | {r['loop_ms']:.3f} | {r['kernel_ms']:.3f} | {r['max_dq_converged']:.1e} | {r['flag_mismatches']} |")
    j = result["jumps"]
    print(f"726 jumps, accurate: rollout {j['xla_run_s']:.2f} s (XLA loop) vs {j['kernel_run_s']:.2f} s (kernel); "
          f"landings differ by max {j['max_dc_end']:.1e} m, {j['jumps_over_1mm']} over 1 mm")
    worst = max(r["max_dq_converged"] for r in result["solves"] if r["dtype"] == "float64")
    return 0 if worst <= 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main())
