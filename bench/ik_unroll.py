"""Compile and run time of one accurate rollout program at a given unroll of the numeric IK loop.

    python bench/ik_unroll.py --unroll 1     # the CPU default (kinematics.IK_UNROLL)
    python bench/ik_unroll.py --unroll 20    # the GPU default, which the CPU used before

Lowers and compiles ``jit(Simulator(SimConfig()).rollout)`` for the four ``GOOD_JUMPS`` of
tests/test_simulator.py (persistent cache off), calls it twice and prints the times and the first
landing, which must not depend on the unroll. Time whole processes of it in turn to compare.
"""

import argparse
import time

import jax
import numpy as np

JUMPS = np.array([[0.30, 0.00, 0.30, 0.7898, 0.0515, 0.5233, -0.3584, -0.2423],
                  [-0.25, 0.10, 0.28, 0.2736, -0.1126, -0.0317, -0.8787, -0.2611],
                  [0.00, 0.00, 0.45, -0.8108, -0.1373, 0.1087, 0.2932, 0.1295],
                  [0.20, -0.20, 0.40, -0.1041, 0.4494, 0.1002, -0.5846, 0.1558]])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--unroll", type=int, required=True, help="fori_loop unroll of the numeric IK")
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", True)
    from jumpjax import SimConfig, SimParams, Simulator
    from jumpjax.robot import kinematics

    kinematics.IK_UNROLL = {jax.default_backend(): args.unroll}
    sim, params = Simulator(SimConfig()), SimParams.default()
    targets, actions = JUMPS[:, :3], JUMPS[:, 3:]
    t0 = time.perf_counter()
    program = jax.jit(sim.rollout).lower(params, targets, actions).compile()
    t1 = time.perf_counter()
    calls = []
    for _ in range(2):
        start = time.perf_counter()
        records = jax.block_until_ready(program(params, targets, actions)).records
        calls.append(time.perf_counter() - start)
    print(f"{jax.default_backend()} unroll {args.unroll}: lower + compile {t1 - t0:.1f} s, calls "
          f"{calls[0]:.2f} / {calls[1]:.2f} s, first landing {np.asarray(records.c_end)[0]}")


if __name__ == "__main__":
    main()
