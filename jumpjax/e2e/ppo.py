"""E2E training with brax PPO (``brax.training.agents.ppo.train``) on ``JumpEnv``.

brax wraps the env with ``VmapWrapper`` only (``wrap_env_fn``): no ``AutoResetWrapper``, the env
resets itself. ``ppo.train`` returns only the network parameters, and its ``restore_params``
drops the optimiser state (brax#655). ``TrainingStateHook`` therefore sees brax's full
``TrainingState`` and env state where brax passes them through ``_strip_weak_type`` before and
after every training epoch: it keeps the latest pair (a checkpoint saves it: optimiser state,
normaliser, parameters, env-step count, and the envs with their curriculum) and, on resume, swaps
the restored pair in before the first epoch. Nothing crosses to the host inside an epoch.
"""

from __future__ import annotations

import contextlib
import functools

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.wrappers.training import VmapWrapper
from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as ppo_train

from jumpjax.e2e import compat, control
from jumpjax.e2e.config import E2EConfig
from jumpjax.e2e.env import JumpEnv


def network_factory(cfg: E2EConfig):
    return functools.partial(ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=tuple(cfg.ppo.policy_hidden),
                             value_hidden_layer_sizes=tuple(cfg.ppo.value_hidden))


def episode_steps(cfg: E2EConfig) -> int:
    """Env steps of the longest episode (the timeout), brax's ``episode_length``."""
    return int(np.ceil(cfg.sim.timeout / (cfg.env.hold_steps * 1e-3))) + 2


def _unreplicate(tree):
    return jax.tree.map(lambda x: x[0], tree)


class TrainingStateHook:
    """Sees brax PPO's (TrainingState, env state) at every epoch boundary (see the module doc).

    ``latest``: the pair after the last epoch (TrainingState unreplicated, env state with brax's
    device axis). ``restore``: None, or a function of the fresh pair (a template) that returns the
    pair to train from instead.
    """

    def __init__(self, restore=None):
        self.restore, self.latest, self._first = restore, None, True

    @contextlib.contextmanager
    def installed(self):
        original = getattr(ppo_train, "_strip_weak_type", None)
        if original is None:
            raise RuntimeError("brax.training.agents.ppo.train has no _strip_weak_type: this brax version is not the "
                               "0.14.2 that jumpjax.e2e.ppo was written for")

        def hooked(tree):
            out = original(tree)
            if len(out) == 2 and self._first:  # before the first epoch
                self._first = False
                training_state, env_state = out
                if self.restore is not None:  # a resumed run
                    restored, env_state = self.restore((_unreplicate(training_state), env_state))
                    n = jax.tree.leaves(training_state)[0].shape[0]
                    training_state = jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + jnp.shape(x)), restored)
                # the epoch's outputs carry the env's (pmap) sharding; brax's replicated state carries
                # another mesh axis name, which compiles the epoch a second time: one sharding for both
                sharding = jax.tree.leaves(out[1])[0].sharding
                out = jax.tree.map(lambda x: jax.device_put(x, sharding), (training_state, env_state))
            elif len(out) == 3:  # after an epoch
                self.latest = (_unreplicate(out[0]), out[1])
            return out

        ppo_train._strip_weak_type = hooked
        try:
            yield self
        finally:
            ppo_train._strip_weak_type = original


def train(env: JumpEnv, cfg: E2EConfig, num_timesteps: int, num_evals: int, seed: int, progress_fn, hook):
    """``ppo.train`` for ``num_timesteps`` env steps with ``num_evals - 1`` progress calls after the
    epochs; brax's own evaluation is off (``eval.py`` evaluates on the grid)."""
    compat.ensure_device_put_replicated()
    p, n = cfg.ppo, cfg.train.num_envs
    with hook.installed():
        return ppo_train.train(
            environment=env, num_timesteps=num_timesteps, num_envs=n, episode_length=episode_steps(cfg),
            wrap_env=True, wrap_env_fn=lambda e, **_: VmapWrapper(e), action_repeat=1,
            network_factory=network_factory(cfg), seed=seed, num_evals=num_evals, run_evals=False,
            log_training_metrics=False, num_eval_envs=n, progress_fn=progress_fn, **p.kwargs())


def policy_fn(cfg: E2EConfig):
    """(actor, obs) -> the deterministic action, with actor = {"normalizer": mean/std, "policy": params}."""
    nets = network_factory(cfg)(control.OBS_DIM, control.ACT_DIM,
                                preprocess_observations_fn=running_statistics.normalize)

    def act(actor, obs):
        norm = actor["normalizer"]
        stats = running_statistics.RunningStatisticsState(mean=norm["mean"], std=norm["std"], count=jnp.zeros(()),
                                                          summed_variance=norm["std"], std_eps=norm["std_eps"])
        logits = nets.policy_network.apply(stats, actor["policy"], obs.astype(jnp.float32))
        return nets.parametric_action_distribution.mode(logits)

    return act


def actor_of(training_state) -> dict:
    """The inference part of brax's TrainingState, in ``policy_fn``'s form."""
    norm = training_state.normalizer_params
    return dict(normalizer=dict(mean=norm.mean, std=norm.std, std_eps=jnp.asarray(norm.std_eps, jnp.float32)),
                policy=training_state.params.policy)
