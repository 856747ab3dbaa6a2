"""Whole training runs at CI size, in a file of their own so that the two CI workers share the
trainer's tests: a sweep equals its separate runs, sharded agents equal the unsharded run, and a
short run learns over random actions."""

import json
import os
import subprocess
import sys

import jax
import numpy as np

from jumpjax.agents import td3
from jumpjax.grl import trainer
from test_trainer import ROOT, _run


def test_sweep_equals_separate_runs(tmp_path):
    # the tiny preset throughout (stopped at 96 episodes), so that the two-agent program is the one
    # the sharded test's unsharded run uses, and the single run's is test_trainer's
    swept, _ = _run(tmp_path, "sweep", sweep=["td3.lr=1e-4,1e-3"], stop_after=96)
    for i, lr in [(1, "1e-3")]:  # the second member (the first shares every default, so it says less)
        single, _ = _run(tmp_path, f"single{i}", overrides=[f"td3.lr={lr}"], stop_after=96)
        # a jump whose foot hops amplifies the round-off between the vmapped and the single
        # compilation (seen: 2 of 144 jumps, <= 3 mm): nearly every learned and stored number must
        # agree, and the episode schedule exactly; the jumps still in flight are not compared
        learned = lambda e: jax.tree.leaves(jax.device_get((e.state.agent, e.state.buffer)))
        for a, b in zip(learned(single), learned(swept)):
            close = np.isclose(np.asarray(a[0], float), np.asarray(b[i], float), rtol=1e-5, atol=1e-6)
            assert close.mean() >= 0.95, (close.mean(), a.shape)
        for name in ("episodes", "started"):
            assert int(getattr(single.state, name)[0]) == int(getattr(swept.state, name)[i])
        np.testing.assert_array_equal(single.state.slots.index[0], swept.state.slots.index[i])
    actor = lambda e, i: np.asarray(jax.tree.leaves(e.state.agent.actor_params)[0][i])
    assert not np.allclose(actor(swept, 0), actor(swept, 1))


def test_sharded_seeds_equal_the_single_device_run(tmp_path):
    """Two agents on two forced host devices give the per-agent results of the unsharded run."""
    _run(tmp_path, "unsharded", seeds=(0, 1))
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", PYTHONPATH=ROOT)
    out = subprocess.run([sys.executable, os.path.join(ROOT, "train.py"), "--preset", "tiny", "--seeds", "2",
                          "--run-dir", str(tmp_path / "sharded"), "--no-progress"],
                         env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.load(open(tmp_path / "sharded" / "config.json"))["environment"]["device_count"] == 2
    a = json.load(open(tmp_path / "unsharded" / "result.json"))["eval"]
    b = json.load(open(tmp_path / "sharded" / "result.json"))["eval"]
    for key in ("front_mean_rpe", "back_mean_rpe", "n_feasible"):
        np.testing.assert_allclose(a[key], b[key], rtol=1e-4, err_msg=key)


def test_short_run_learns_over_the_random_policy(tmp_path):
    """A real learning signal at CI size: after 1,500 episodes the deterministic policy earns
    more than twice the reward of uniform random actions on held-out training-cylinder targets."""
    experiment, _ = _run(tmp_path, "learn", preset="quick", overrides=[
        "train.episodes=1500", "train.batch_jumps=250", "train.chunk_episodes=500", "train.eval_every=1500",
        "train.random_episodes=500", "td3.hidden=64", "td3.lr=1e-3", "train.checkpoint_episodes=1500",
        "train.eval_targets=random:24:1"])
    cfg, sim = experiment.cfg, experiment.sim
    targets = trainer.sample_training_targets(jax.random.PRNGKey(123), 120)
    hp = jax.tree.map(lambda x: x[0], experiment.hparams)
    learned = trainer.evaluate(sim, cfg, jax.tree.map(lambda x: x[0], experiment.state.agent.actor_params), hp, targets)
    random_actions = td3.random_action(jax.random.PRNGKey(7), (120, 5))
    random_rec = sim.rollout(hp.sim, targets, random_actions).records
    # the reward is the objective; RPE needs more episodes (after 1,500 many targets still abort)
    assert np.mean(learned["records"].reward) > 2 * np.mean(random_rec.reward)
