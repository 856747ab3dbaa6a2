"""The cost of one TD3 update: plain, under ``vmap`` over one agent, through ``trainer.per_agent``,
with and without the bootstrap's forward passes, and with Adam on one flat vector.

Why: under ``vmap`` the delayed actor step's ``lax.cond`` (``td3.update``) becomes a ``select`` of
both branches, so a vmapped agent computes the actor step on every update. ``per_agent`` runs a
single agent without ``vmap``. The trainer's updates are ``terminal`` (every GRL transition has
done == 1, so the target networks are not evaluated); "full bootstrap" is the update before that.
"flat Adam" is a what-if, not the code: ``optax.flatten`` around each Adam, which on a GPU may
turn the per-leaf optimiser kernels into a few (the update chain is latency-bound there). Each
variant runs ``--updates`` updates in one ``fori_loop`` on a filled buffer of ``--buffer``
transitions; the variants are timed interleaved, ``--repeats`` times, and the best is reported
(this machine is noisy). ``--trace DIR`` also profiles the trainer's variant and prints, from the
trace, the device kernels per update and their busy time against the wall time. Prints the
versions first, a table last.

  python bench/td3_update.py                      # the quick preset's TD3 (hidden 256, batch 256, LayerNorm critic), 4 agents last
  python bench/td3_update.py --preset best --out results/td3_update_cpu.json
  python bench/td3_update.py --preset best --agents 8 --updates 1000 --trace /tmp/trace   # on a GPU
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import gzip
import json
import os
import re
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

jax.config.update("jax_enable_x64", True)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from jumpjax.agents import replay, td3  # noqa: E402
from jumpjax.grl import trainer  # noqa: E402
from jumpjax.runs.run_config import make_config  # noqa: E402


@contextlib.contextmanager
def flat_adam():
    """While tracing: td3's optimisers wrapped in ``optax.flatten`` (one vector per network)."""
    actor, critic = td3._actor_optimizer, td3._critic_optimizer
    td3._actor_optimizer = lambda: optax.flatten(actor())
    td3._critic_optimizer = lambda cfg: optax.flatten(critic(cfg))
    try:
        yield
    finally:
        td3._actor_optimizer, td3._critic_optimizer = actor, critic


TRAINER = "trainer.per_agent, 1 agent"  # what a single-seed run executes (and --trace profiles)


def variants(cfg, n_updates: int, capacity: int, agents: int):
    """name -> (jitted function, its arguments, agents it updates, context to compile it in): the
    same n_updates updates, several ways."""
    tc, hp = cfg.td3, cfg.td3_hparams
    obs_dim, act_dim = 6, 5
    rng = np.random.default_rng(0)
    example = dict(obs=np.zeros(obs_dim), action=np.zeros(act_dim), reward=np.zeros(()), next_obs=np.zeros(obs_dim),
                   done=np.zeros(()))
    buffer = replay.init_buffer(capacity, {k: jnp.asarray(v, jnp.float32) for k, v in example.items()})
    fill = {k: jnp.asarray(rng.standard_normal((capacity,) + v.shape), jnp.float32) for k, v in example.items()}
    buffer = replay.insert(buffer, dict(fill, done=jnp.ones(capacity, jnp.float32)))  # GRL: every jump is terminal
    # a new function each time: JAX caches a trace by its function, and flat_adam changes the states
    init = lambda: jax.jit(lambda k: td3.init.__wrapped__(k, tc, obs_dim, act_dim))(jax.random.PRNGKey(0))
    state = init()
    with flat_adam():
        flat_state = init()
    losses = dict(critic_loss=jnp.float32(0), actor_loss=jnp.float32(0), q_mean=jnp.float32(0))

    def updates_of(terminal):
        def updates(agent, key, buf):
            def body(i, carry):
                sample_key, step_key = jax.random.split(jax.random.fold_in(key, i))
                return td3.update(carry[0], replay.sample(buf, sample_key, tc.batch_size), step_key, tc, hp,
                                  terminal=terminal)
            return jax.lax.fori_loop(0, n_updates, body, (agent, losses))
        return updates

    stack = lambda tree, n: jax.tree.map(lambda x: jnp.stack([x] * n), tree)
    key = jax.random.PRNGKey(1)
    stacked = lambda n, s=state: (stack(s, n), jax.random.split(key, n), stack(buffer, n))
    per_agent = lambda f: jax.jit(lambda *a: trainer.per_agent(f, *a))
    full, terminal, none = updates_of(False), updates_of(True), contextlib.nullcontext
    return {
        "plain, full bootstrap": (jax.jit(full), (state, key, buffer), 1, none),
        "vmap over 1 agent, full bootstrap": (jax.jit(jax.vmap(full)), stacked(1), 1, none),
        "trainer.per_agent, 1 agent, full bootstrap": (per_agent(full), stacked(1), 1, none),
        TRAINER: (per_agent(terminal), stacked(1), 1, none),
        "trainer.per_agent, 1 agent, flat Adam (what-if)": (per_agent(terminal), stacked(1, flat_state), 1, flat_adam),
        f"trainer.per_agent, {agents} agents (vmap), per agent, full bootstrap": (per_agent(full), stacked(agents), agents, none),
        f"trainer.per_agent, {agents} agents (vmap), per agent": (per_agent(terminal), stacked(agents), agents, none),
    }


def trace_summary(directory: str, n_updates: int) -> dict:
    """Device kernels per update and their summed duration, from the newest perfetto trace in
    ``directory`` (events of processes whose name mentions a GPU or a stream)."""
    path = sorted(glob.glob(os.path.join(directory, "**", "*.trace.json.gz"), recursive=True), key=os.path.getmtime)[-1]
    with gzip.open(path) as f:
        events = json.load(f)["traceEvents"]
    names = {e["pid"]: e["args"].get("name", "") for e in events if e.get("ph") == "M" and e.get("name") == "process_name"}
    device = {pid for pid, name in names.items() if "/device:GPU" in name or "stream" in name.lower()}
    kernels = [e for e in events if e.get("ph") == "X" and e.get("pid") in device]
    if not kernels:
        return dict(trace=path, kernels=0, processes=sorted(set(names.values())))
    busy_us = sum(e.get("dur", 0) for e in kernels)
    span_us = max(e["ts"] + e.get("dur", 0) for e in kernels) - min(e["ts"] for e in kernels)
    top = {}
    for e in kernels:
        top[e["name"]] = top.get(e["name"], 0) + e.get("dur", 0)
    return dict(trace=path, kernels_per_update=len(kernels) / n_updates, busy_us_per_update=busy_us / n_updates,
                span_us_per_update=span_us / n_updates,
                top_kernels_us_per_update={k: v / n_updates for k, v in sorted(top.items(), key=lambda kv: -kv[1])[:15]})


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--updates", type=int, default=100)
    parser.add_argument("--buffer", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=4)
    parser.add_argument("--agents", type=int, default=4, help="agents of the last variant (one vmapped program)")
    parser.add_argument("--out", default=None)
    parser.add_argument("--only", default=None, metavar="REGEX", help="time only the variants whose name matches")
    parser.add_argument("--trace", default=None, metavar="DIR", help="also profile the trainer's variant into DIR")
    args = parser.parse_args(argv)
    if min(args.updates, args.buffer, args.repeats, args.agents) < 1:
        parser.error("--updates, --buffer, --repeats and --agents must be >= 1")
    device = jax.devices()[0]
    print("jax", jax.__version__, device.platform, device.device_kind)
    cfg = make_config(args.preset, backend=device.platform)
    print(cfg.td3)
    runs = variants(cfg, args.updates, args.buffer, args.agents)
    if args.only:
        runs = {name: run for name, run in runs.items() if re.search(args.only, name) or (args.trace and name == TRAINER)}
    print("XLA_FLAGS:", os.environ.get("XLA_FLAGS", ""))
    for f, a, _, context in runs.values():
        with context():
            jax.block_until_ready(f(*a))  # compile
    ms = {name: [] for name in runs}
    for _ in range(args.repeats):
        for name, (f, a, n_agents, _) in runs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(*a))
            ms[name].append((time.perf_counter() - t0) / args.updates / n_agents * 1e3)
    print("\n| variant | ms per update (best) | all repeats |\n|---|---|---|")
    for name, values in ms.items():
        print(f"| {name} | {min(values):.2f} | {' '.join(f'{v:.2f}' for v in values)} |")
    trace = None
    if args.trace:
        f, a, _, _ = runs[TRAINER]
        with jax.profiler.trace(args.trace, create_perfetto_trace=True):
            jax.block_until_ready(f(*a))
        trace = trace_summary(args.trace, args.updates)
        print(json.dumps(trace, indent=1))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(dict(jax=jax.__version__, device=device.device_kind, preset=args.preset, td3=str(cfg.td3),
                           updates=args.updates, buffer=args.buffer, agents=args.agents,
                           xla_flags=os.environ.get("XLA_FLAGS", ""),
                           ms_per_update=ms, trace=trace), f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
