"""Oracle demonstrations for guided RL: CEM-solved actions on training targets, and their loading.

The per-target CEM oracle (``jumpjax.evaluation.oracle``) finds, by search, an action that lands
each target far closer than any trained policy does (issue 12). ``solve`` runs it beforehand on
targets drawn from the *training* cylinder with a stream of their own, never on the test grid, in
the run's own training simulator; ``train.demonstrations=FILE`` then gives the actor a behaviour
cloning term towards those actions (``td3.bc_weight``, see ``jumpjax.agents.td3``). The file
records what the demonstrations cost (episodes and seconds), so a comparison with plain GRL can
count them, per episode and per wall clock.

  python -m jumpjax.grl.demonstrations --preset fast --targets 2000 --iterations 4 --population 32 --out demos.npz
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jumpjax.jump.inputs import check_targets

DEMO_STREAM = 0xDE70  # the demonstration targets: sample_training_targets(fold_in(PRNGKey(seed), DEMO_STREAM), n)
FIELDS = ("targets", "actions", "rpe")


@struct.dataclass
class Demonstrations:
    """N solved targets: ``targets`` (N, 3) and the oracle's best ``actions`` (N, 5) in [-1, 1]."""

    targets: jax.Array
    actions: jax.Array

    @property
    def size(self) -> int:
        return self.targets.shape[0]

    def sample(self, key, n: int, observe):
        """A behaviour-cloning batch: ``obs`` (n, 6) of the targets seen from c0 and their ``action``."""
        index = jax.random.randint(key, (n,), 0, self.size)
        targets = self.targets[index]
        return dict(obs=observe.at_start(targets), action=self.actions[index].astype(jnp.float32))


def load(path: str) -> tuple[Demonstrations, dict]:
    """A demonstration file (``solve``'s output) as ``Demonstrations`` and its metadata; a missing
    or malformed file gets a ValueError that names the problem. Targets the search never landed
    (non-finite ``rpe``: every candidate aborted) are left out; their action is no demonstration."""
    if not os.path.exists(path):
        raise ValueError(f"demonstration file {path} does not exist (make one with python -m jumpjax.grl.demonstrations)")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: np.asarray(data[k]) for k in FIELDS if k in data}
            meta = json.loads(str(data["meta"])) if "meta" in data else {}
    except (OSError, ValueError, json.JSONDecodeError) as err:
        raise ValueError(f"{path} is not a demonstration file: {err}") from err
    missing = [k for k in FIELDS if k not in arrays]
    if missing:
        raise ValueError(f"{path} lacks {', '.join(missing)} (a demonstration file holds {', '.join(FIELDS)} and meta)")
    targets, actions, rpe = arrays["targets"], arrays["actions"], arrays["rpe"]
    n = targets.shape[0] if targets.ndim == 2 else -1
    if n < 1 or actions.shape != (n, 5) or rpe.shape != (n,):
        raise ValueError(f"{path}: need targets (N, 3), actions (N, 5) and rpe (N,) with N >= 1, got "
                         f"{targets.shape}, {actions.shape} and {rpe.shape}")
    try:
        check_targets(targets)
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None
    if not np.all(np.isfinite(targets)) or np.any(targets[:, 2] <= 0):
        raise ValueError(f"{path}: targets must be finite and above the ground (z > 0)")
    if not np.all(np.isfinite(actions)) or np.abs(actions).max() > 1.0:
        raise ValueError(f"{path}: actions must be finite and in [-1, 1]")
    landed = np.isfinite(rpe)
    if not landed.any():
        raise ValueError(f"{path}: no target was landed (every rpe is non-finite)")
    targets, actions = targets[landed], actions[landed]
    return Demonstrations(targets=jnp.asarray(targets), actions=jnp.asarray(actions, jnp.float32)), meta


def solve(rollout_fn, n_targets: int, seed: int, r_max: float, z_range, iterations: int = 4,
          population: int = 32, group: int = 1024, progress=None, policy=None, init_std: float = 0.6) -> dict:
    """CEM solutions of ``n_targets`` training targets (r <= r_max, z in z_range), ``group`` targets
    per batched rollout of ``group * population`` jumps; returns targets, actions, rpe, c_end and
    the cost (``episodes``, every jump simulated, and ``seconds``, compile included).

    rollout_fn(targets, actions) -> Rollout is the training simulator with its parameters bound,
    as for ``oracle.cem_oracle``. With ``policy`` (targets (N, 3) -> actions (N, 5), e.g. a trained
    ``Policy.act``) each search is warm-started at the policy's action with std ``init_std``:
    demonstrations that improve on the policy near its own (smooth) map, instead of independent
    searches that land anywhere on each target's 2-D family of solutions."""
    from jumpjax.evaluation import oracle
    from jumpjax.task.targets import sample_training_targets

    if n_targets < 1 or group < 1:
        raise ValueError(f"need n_targets >= 1 and group >= 1, got {n_targets} and {group}")
    key = jax.random.fold_in(jax.random.PRNGKey(seed), DEMO_STREAM)
    targets = np.asarray(sample_training_targets(key, n_targets, r_max, z_range), dtype=np.float64)
    start = time.perf_counter()
    parts = []
    for i, lo in enumerate(range(0, n_targets, group)):
        part = targets[lo:lo + group]
        if len(part) < group and n_targets > group:  # one batch shape: pad the last group with its first target
            part = np.concatenate([part, np.repeat(part[:1], group - len(part), axis=0)])
        warm = None if policy is None else np.asarray(policy(part), np.float64)
        result = oracle.cem_oracle(rollout_fn, part, jax.random.fold_in(key, i), iterations=iterations,
                                   population=population, elites=max(1, population // 8), init_std=init_std,
                                   init_mean=warm)
        parts.append({k: result[k][:min(group, n_targets - lo)] for k in ("actions", "c_end", "rpe")})
        if progress:
            progress(min(lo + group, n_targets), n_targets)
    out = {k: np.concatenate([p[k] for p in parts]) for k in ("actions", "c_end", "rpe")}
    searched = len(parts) * group if n_targets > group else n_targets  # the padded last group counts too
    return dict(targets=targets, **out, episodes=searched * iterations * population,
                seconds=time.perf_counter() - start)


def save(path: str, result: dict, meta: dict) -> None:
    meta = dict(meta, episodes=int(result["episodes"]), seconds=float(result["seconds"]))
    np.savez(path, targets=result["targets"], actions=result["actions"], rpe=result["rpe"], c_end=result["c_end"],
             meta=np.asarray(json.dumps(meta)))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="quick", help="the run preset whose training simulator and cylinder to use")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    parser.add_argument("--targets", type=int, default=1000, help="training targets to solve")
    parser.add_argument("--seed", type=int, default=1, help="the targets' stream (fold_in(PRNGKey(seed), DEMO_STREAM))")
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--population", type=int, default=32)
    parser.add_argument("--group", type=int, default=1024, help="targets per batched rollout")
    parser.add_argument("--from-run", default=None, metavar="RUN_DIR",
                        help="warm-start every search at this run's policy (its simulator and cylinder are used)")
    parser.add_argument("--agent", type=int, default=0, help="the agent of --from-run")
    parser.add_argument("--init-std", type=float, default=None, help="the search's initial std (default 0.6; 0.2 warm-started)")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    from jumpjax.runs.run_config import make_config, to_dict

    from jumpjax.runs.run_dir import RunDir

    run = RunDir(args.from_run) if args.from_run else None
    cfg = run.agent_config(args.agent) if run else make_config(args.preset, args.overrides, backend=jax.default_backend())
    if cfg.sim.float64:  # before any array is made: the policy's parameters and the simulator follow it
        jax.config.update("jax_enable_x64", True)
    from jumpjax.evaluation.policy import Policy

    policy = Policy.load(run, agent=args.agent) if run else None
    from jumpjax.jump.simulator import Simulator
    from jumpjax.grl.experiment import environment
    from jumpjax.task import metrics

    sim = Simulator(cfg.sim)
    tp = cfg.train_params
    rollout = functools.partial(jax.jit(sim.rollout), cfg.sim_params)
    result = solve(rollout, args.targets, args.seed, tp.target_r_max, tp.target_z_range,
                   args.iterations, args.population, args.group,
                   progress=lambda done, total: print(f"solved {done}/{total} targets", flush=True),
                   policy=None if policy is None else policy.act,
                   init_std=args.init_std if args.init_std is not None else (0.2 if policy else 0.6))
    meta = dict(preset=args.preset, overrides=args.overrides, seed=args.seed, iterations=args.iterations,
                population=args.population, from_run=args.from_run, agent=args.agent, sim=to_dict(cfg)["sim"], environment=environment())
    save(args.out, result, meta)
    rpe = result["rpe"]
    print(json.dumps(dict(targets=args.targets, episodes=result["episodes"], seconds=round(result["seconds"], 1),
                          median_rpe=float(np.median(rpe)), within_10=int(np.sum(rpe <= metrics.FEASIBLE_RPE)),
                          out=args.out)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
