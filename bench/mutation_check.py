"""Mutation check: does the test suite notice when a reference constant or cost term changes?

Each mutation replaces one exact piece of source text in a scratch copy of the repository, runs
the tests that guard the reference (``TESTS``), and counts the mutation as killed when at least
one of them fails. Prints every mutation's verdict and the kill rate; writes JSON with --out.

    python bench/mutation_check.py [--out results/mutation_check.json] [--only NAME ...]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TESTS = ["tests/test_reference.py", "tests/test_planner_reward.py", "tests/test_td3.py"]

# name: (file, exact source text, replacement). The list first, then ours.
MUTATIONS = {
    "mu 0.8 -> 8": ("jumpjax/jump/config.py", "mu: jnp.ndarray = 0.8", "mu: jnp.ndarray = 8.0"),
    "swap w5 and w6": ("jumpjax/jump/reward.py", "liftoff_velocity=30.0, liftoff_position=100.0",
                       "liftoff_velocity=100.0, liftoff_position=30.0"),
    "zero the joint-range cost": ("jumpjax/jump/episode.py", "joint_range=xp.sum(reward.activation(xp, range_arg, lo, hi)),",
                                  "joint_range=0.0 * xp.sum(reward.activation(xp, range_arg, lo, hi)),"),
    "zero the lift-off velocity cost": ("jumpjax/jump/episode.py", "liftoff_velocity=xp.sqrt(xp.sum((liftoff_velocity",
                                        "liftoff_velocity=0.0 * xp.sqrt(xp.sum((liftoff_velocity"),
    "exploration noise 0.4 -> 0.04": ("jumpjax/agents/td3.py", "expl_noise: jax.Array | float = 0.4",
                                      "expl_noise: jax.Array | float = 0.04"),
    "warm-up 1280 -> 128": ("jumpjax/runs/run_config.py", "random_episodes: int = 1280", "random_episodes: int = 128"),
    "actor lr 1e-4 -> 1e-3": ("jumpjax/agents/td3.py", "actor_lr: jax.Array | float = 1e-4", "actor_lr: jax.Array | float = 1e-3"),
    "Kp 10 -> 12": ("jumpjax/jump/config.py", "kp: jnp.ndarray = 10.0", "kp: jnp.ndarray = 12.0"),
    "Kd 0.2 -> 0.3": ("jumpjax/jump/config.py", "kd: jnp.ndarray = 0.2", "kd: jnp.ndarray = 0.3"),
    "torque limit 8 -> 7": ("jumpjax/jump/config.py", "tau_max: jnp.ndarray = 8.0", "tau_max: jnp.ndarray = 7.0"),
    "timeout 2.0 -> 2.5": ("jumpjax/jump/config.py", "timeout: float = 2.0", "timeout: float = 2.5"),
    "apex foot height 0.017 -> 0.02": ("jumpjax/jump/config.py", "apex_foot_z: jnp.ndarray = 0.017",
                                       "apex_foot_z: jnp.ndarray = 0.02"),
    "touchdown force 1 -> 2": ("jumpjax/jump/config.py", "touchdown_force: jnp.ndarray = 1.0",
                               "touchdown_force: jnp.ndarray = 2.0"),
    "landing k 50 -> 40": ("jumpjax/jump/config.py", "landing_k: jnp.ndarray = 50.0", "landing_k: jnp.ndarray = 40.0"),
    "T_th upper bound 1.0 -> 0.9": ("jumpjax/jump/planner.py", "ACTION_RANGES = ((0.2, 1.0)", "ACTION_RANGES = ((0.2, 0.9)"),
    "target repeat 6 -> 5": ("jumpjax/runs/run_config.py", "target_repeat: int = 6", "target_repeat: int = 5"),
    "TD3 batch 256 -> 128": ("jumpjax/agents/td3.py", "batch_size: int = 256", "batch_size: int = 128"),
    "policy delay 2 -> 1": ("jumpjax/agents/td3.py", "policy_delay: int = 2", "policy_delay: int = 1"),
    "target tau 0.005 -> 0.01": ("jumpjax/agents/td3.py", "tau: jax.Array | float = 0.005", "tau: jax.Array | float = 0.01"),
    "pyramidal friction cone": ("jumpjax/jump/config.py", 'friction_cone: str = "elliptic"', 'friction_cone: str = "pyramidal"'),
    "platform top at the target": ("jumpjax/jump/config.py", 'platform_anchor: str = "centre"', 'platform_anchor: str = "top"'),
    "freeze 0.2 s -> 0.1 s": ("jumpjax/jump/model.py", "FREEZE_TIME = 0.2", "FREEZE_TIME = 0.1"),
    "foot radius 16 -> 15 mm": ("jumpjax/robot/assets/monopod.xml", 'type="sphere" size="0.016"', 'type="sphere" size="0.015"'),
    "singularity distance 0.32 -> 0.33": ("jumpjax/jump/config.py", "singular_distance: jnp.ndarray = 0.32",
                                          "singular_distance: jnp.ndarray = 0.33"),
}


def run_one(name, path, old, new, tests, timeout):
    with tempfile.TemporaryDirectory(prefix="jumpjax-mutant-") as scratch:
        copy = os.path.join(scratch, "repo")
        shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns(".venv", ".git", "runs", "results", "__pycache__",
                                                                     ".whl", ".site", "notebooks"))
        source = os.path.join(copy, path)
        text = open(source).read()
        if text.count(old) != 1:
            return dict(name=name, killed=None, error=f"{old!r} occurs {text.count(old)} times in {path}")
        open(source, "w").write(text.replace(old, new))
        env = dict(os.environ, PYTHONPATH=copy, JUMPJAX_PAPER_RESULTS=os.environ.get(
            "JUMPJAX_PAPER_RESULTS", os.path.join(os.path.dirname(ROOT), "shared", "reference", "paper-results")))
        start = time.perf_counter()
        try:
            proc = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                                   "-k", "not replay_of_the_authors", *tests],
                                  cwd=copy, env=env, capture_output=True, text=True, timeout=timeout)
            killed, tail = proc.returncode != 0, proc.stdout.strip().splitlines()[-1:]
        except subprocess.TimeoutExpired:
            killed, tail = True, ["timeout"]
        return dict(name=name, killed=killed, seconds=round(time.perf_counter() - start, 1), pytest=tail)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", nargs="+", help="mutation names to run (default: all)")
    parser.add_argument("--timeout", type=float, default=600)
    parser.add_argument("--out")
    args = parser.parse_args(argv)
    names = args.only or list(MUTATIONS)
    rows = []
    for name in names:
        row = run_one(name, *MUTATIONS[name], TESTS, args.timeout)
        rows.append(row)
        verdict = {True: "killed", False: "SURVIVED", None: "not applied"}[row["killed"]]
        print(f"{verdict:>11}  {name}  {row.get('pytest') or row.get('error')}", flush=True)
    applied = [r for r in rows if r["killed"] is not None]
    rate = sum(r["killed"] for r in applied) / max(len(applied), 1)
    print(f"kill rate {rate:.0%} ({sum(r['killed'] for r in applied)} of {len(applied)})")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(dict(tests=TESTS, kill_rate=rate, mutations=rows), f, indent=2)


if __name__ == "__main__":
    main()
