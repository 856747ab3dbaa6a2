"""E2E environment throughput: env steps/s of the batched brax env (each env step = 5 physics steps).

  python bench/e2e_throughput.py --envs 4 16 64            # CPU
  python bench/e2e_throughput.py --envs 4096 8192 --steps 200  # GPU

Steps N envs with uniform random actions inside one jitted ``lax.scan`` of ``--steps`` env steps
(self-resets included) and reports env steps/s and physics steps/s after a warm-up call; the
compile time is reported apart. Prints the versions and the device first.
"""

from __future__ import annotations

import argparse
import json
import platform
import time


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", type=int, nargs="+", default=[4, 16, 64], help="N values")
    parser.add_argument("--steps", type=int, default=100, help="env steps per timed call")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls (the best is reported)")
    parser.add_argument("--preset", default="e2e", help="E2E preset (its sim settings: fast mode by default)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    parser.add_argument("--json", default=None, help="also write the results here")
    args = parser.parse_args(argv)
    if min(args.envs) < 1 or args.steps < 1 or args.repeats < 1:
        parser.error("--envs, --steps and --repeats must be positive")

    import jax
    import jax.numpy as jnp
    import mujoco

    from jumpjax.e2e.config import make_config
    from jumpjax.e2e.env import JumpEnv

    device = jax.devices()[0]
    print(f"jax {jax.__version__}, mujoco/mjx {mujoco.__version__}, python {platform.python_version()}, "
          f"backend {jax.default_backend()}, device {device.device_kind} x {jax.device_count()}", flush=True)
    cfg = make_config(args.preset, args.overrides, jax.default_backend())
    env = JumpEnv(cfg)
    print(f"sim: float64={cfg.sim.float64}, solver {cfg.sim.solver_iterations}/{cfg.sim.ls_iterations}, "
          f"hold {cfg.env.hold_steps} physics steps per env step", flush=True)
    results = []
    with env.sim._precision():
        reset, step = jax.vmap(env.reset), jax.vmap(env.step)

        def run(state, key):
            def body(carry, k):
                s, ended = carry
                a = jax.random.uniform(k, (s.obs.shape[0], 3), s.obs.dtype, -1.0, 1.0)
                s = step(s, a)
                return (s, ended + jnp.sum(s.done)), None

            (state, ended), _ = jax.lax.scan(body, (state, jnp.zeros((), state.obs.dtype)),
                                             jax.random.split(key, args.steps))
            return state, ended

        run = jax.jit(run)
        for n in args.envs:
            state = jax.jit(reset)(jax.random.split(jax.random.PRNGKey(0), n))
            t = time.perf_counter()
            compiled = run.lower(state, jax.random.PRNGKey(1)).compile()
            compile_s = time.perf_counter() - t
            state, _ = compiled(state, jax.random.PRNGKey(1))  # warm-up
            jax.block_until_ready(state.obs)
            best, episodes = float("inf"), 0.0
            for r in range(args.repeats):
                t = time.perf_counter()
                state, ended = compiled(state, jax.random.PRNGKey(2 + r))
                jax.block_until_ready(state.obs)
                best, episodes = min(best, time.perf_counter() - t), episodes + float(ended)
            sps = n * args.steps / best
            row = dict(envs=n, steps=args.steps, seconds=best, env_steps_per_s=sps,
                       physics_steps_per_s=sps * cfg.env.hold_steps, compile_s=compile_s,
                       episodes_per_call=episodes / args.repeats)
            results.append(row)
            print(f"N = {n:6d}: {sps:12,.0f} env steps/s ({sps * cfg.env.hold_steps:12,.0f} physics steps/s), "
                  f"{best:.3f} s per {args.steps} steps, compile {compile_s:.1f} s, "
                  f"{episodes / args.repeats:.0f} episodes ended per call", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(jax=jax.__version__, mujoco=mujoco.__version__, device=device.device_kind,
                           backend=jax.default_backend(), results=results), f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
