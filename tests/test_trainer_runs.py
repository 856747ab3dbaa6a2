"""A short training run learns over random actions: a program of its own (the quick preset's
fast simulator), in a file of its own so that the two CI workers share the trainer's tests."""

import jax
import jax.numpy as jnp
import numpy as np

from jumpjax.agents import td3
from jumpjax.grl import trainer
from jumpjax.grl.observation import Observation
from test_trainer import _run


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
    actor = jax.tree.map(lambda x: x[0], experiment.state.agent.actor_params)
    learned_actions = trainer.greedy_actions(Observation.of(cfg), cfg.td3, actor, targets)
    random_actions = td3.random_action(jax.random.PRNGKey(7), (120, 5))
    # both policies' jumps in one batch (one compiled rollout)
    reward = np.asarray(jax.jit(sim.rollout)(hp.sim, jnp.concatenate([targets, targets]),
                                             jnp.concatenate([learned_actions, random_actions])).records.reward)
    # the reward is the objective; RPE needs more episodes (after 1,500 many targets still abort)
    assert np.mean(reward[:120]) > 2 * np.mean(reward[120:])
