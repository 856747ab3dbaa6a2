"""The cost of one TD3 update, plain, under ``vmap`` over one agent, and through ``trainer.per_agent``.

Why: under ``vmap`` the delayed actor step's ``lax.cond`` (``td3.update``) becomes a ``select`` of
both branches, so a vmapped agent computes the actor step on every update. ``per_agent`` runs a
single agent without ``vmap``. Each variant runs ``--updates`` updates in one ``fori_loop`` on a
filled buffer of ``--buffer`` transitions; the variants are timed interleaved, ``--repeats``
times, and the best is reported (this machine is noisy). Prints the versions first, a table last.

  python bench/td3_update.py                      # the quick preset's TD3 (hidden 256, batch 256, LayerNorm critic), 4 agents last
  python bench/td3_update.py --preset best --out results/td3_update_cpu.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from jumpjax.agents import replay, td3  # noqa: E402
from jumpjax.grl import trainer  # noqa: E402
from jumpjax.runs.run_config import make_config  # noqa: E402


def variants(cfg, n_updates: int, capacity: int, agents: int):
    """name -> (jitted function, its arguments, agents it updates): the same n_updates updates,
    four ways (the last for ``agents`` agents at once)."""
    tc, hp = cfg.td3, cfg.td3_hparams
    obs_dim, act_dim = 6, 5
    rng = np.random.default_rng(0)
    example = dict(obs=np.zeros(obs_dim), action=np.zeros(act_dim), reward=np.zeros(()), next_obs=np.zeros(obs_dim),
                   done=np.zeros(()))
    buffer = replay.init_buffer(capacity, {k: jnp.asarray(v, jnp.float32) for k, v in example.items()})
    buffer = replay.insert(buffer, {k: jnp.asarray(rng.standard_normal((capacity,) + v.shape), jnp.float32)
                                    for k, v in example.items()})
    state = td3.init(jax.random.PRNGKey(0), tc, obs_dim, act_dim)
    losses = dict(critic_loss=jnp.float32(0), actor_loss=jnp.float32(0), q_mean=jnp.float32(0))

    def updates(agent, key, buf):
        def body(i, carry):
            sample_key, step_key = jax.random.split(jax.random.fold_in(key, i))
            return td3.update(carry[0], replay.sample(buf, sample_key, tc.batch_size), step_key, tc, hp)
        return jax.lax.fori_loop(0, n_updates, body, (agent, losses))

    stack = lambda tree, n: jax.tree.map(lambda x: jnp.stack([x] * n), tree)
    key = jax.random.PRNGKey(1)
    stacked = lambda n: (stack(state, n), jax.random.split(key, n), stack(buffer, n))
    return {
        "plain": (jax.jit(updates), (state, key, buffer), 1),
        "vmap over 1 agent": (jax.jit(jax.vmap(updates)), stacked(1), 1),
        "trainer.per_agent, 1 agent": (jax.jit(lambda *a: trainer.per_agent(updates, *a)), stacked(1), 1),
        f"trainer.per_agent, {agents} agents (vmap), per agent": (
            jax.jit(lambda *a: trainer.per_agent(updates, *a)), stacked(agents), agents),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--updates", type=int, default=100)
    parser.add_argument("--buffer", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=4)
    parser.add_argument("--agents", type=int, default=4, help="agents of the last variant (one vmapped program)")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    if min(args.updates, args.buffer, args.repeats, args.agents) < 1:
        parser.error("--updates, --buffer, --repeats and --agents must be >= 1")
    device = jax.devices()[0]
    print("jax", jax.__version__, device.platform, device.device_kind)
    cfg = make_config(args.preset, backend=device.platform)
    print(cfg.td3)
    runs = variants(cfg, args.updates, args.buffer, args.agents)
    for f, a, _ in runs.values():
        jax.block_until_ready(f(*a))  # compile
    ms = {name: [] for name in runs}
    for _ in range(args.repeats):
        for name, (f, a, n_agents) in runs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(*a))
            ms[name].append((time.perf_counter() - t0) / args.updates / n_agents * 1e3)
    print("\n| variant | ms per update (best) | all repeats |\n|---|---|---|")
    for name, values in ms.items():
        print(f"| {name} | {min(values):.2f} | {' '.join(f'{v:.2f}' for v in values)} |")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(dict(jax=jax.__version__, device=device.device_kind, preset=args.preset, td3=str(cfg.td3),
                           updates=args.updates, buffer=args.buffer, agents=args.agents,
                           ms_per_update=ms), f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
