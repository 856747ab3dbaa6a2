"""E2E training with jumpjax's TD3 (twin critic, bootstrapped targets) as one compiled loop.

Each iteration steps all N envs once (uniform random actions for the first ``random_steps`` env
steps, then actor + Gaussian noise whose std falls by 0.0002 per new target of the run, from 0.3
to 0.1), writes the N transitions into the device replay buffer with ``done`` masks, and runs the
gradient steps due (``updates_per_step`` per transition, in blocks every ``train_every``
transitions, after the warm-up). ``td3.update`` bootstraps y = r + gamma (1 - done) min Q'(s', a')
(GRL stores done = 1, so there y = r). ``train_chunk`` loops to an exact env-step count inside
one ``lax.while_loop``; the host sees the state only between chunks.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.wrappers.training import VmapWrapper
from flax import struct

from jumpjax.agents import replay, td3
from jumpjax.e2e import control
from jumpjax.e2e.config import E2EConfig
from jumpjax.e2e.env import JumpEnv


@struct.dataclass
class TD3RunState:
    """Everything the loop needs to continue exactly where it stopped."""

    agent: td3.TD3State
    buffer: replay.ReplayBuffer
    env_state: object  # brax State of the N envs
    key: jax.Array
    env_steps: jax.Array  # int32: transitions collected (over all envs)


def batched(env: JumpEnv):
    return VmapWrapper(env)


def hparams(cfg: E2EConfig) -> td3.TD3Hparams:
    return jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), cfg.td3_hparams)


def init(env: JumpEnv, cfg: E2EConfig, seed: int) -> TD3RunState:
    key = jax.random.PRNGKey(seed)
    agent_key, env_key, key = jax.random.split(key, 3)
    obs = jnp.zeros(control.OBS_DIM, jnp.float32)
    example = dict(obs=obs, action=jnp.zeros(control.ACT_DIM, jnp.float32), reward=jnp.zeros((), jnp.float32),
                   next_obs=obs, done=jnp.zeros((), jnp.float32))
    capacity = min(cfg.offpolicy.buffer_capacity, cfg.train.env_steps + cfg.train.num_envs)
    env_state = batched(env).reset(jax.random.split(env_key, cfg.train.num_envs))
    return TD3RunState(agent=td3.init(agent_key, cfg.td3, control.OBS_DIM, control.ACT_DIM),
                       buffer=replay.init_buffer(capacity, example), env_state=env_state, key=key,
                       env_steps=jnp.zeros((), jnp.int32))


def exploration_std(cfg: E2EConfig, targets_drawn):
    """0.3 - 0.0002 per new target of the run (beyond each env's first), floored at 0.1."""
    o = cfg.offpolicy
    new = jnp.maximum(targets_drawn - cfg.train.num_envs, 0).astype(jnp.float32)
    return jnp.maximum(o.noise_final, o.noise_start - o.noise_decay * new)


def updates_due(cfg: E2EConfig, env_steps):
    """Gradient steps due after ``env_steps`` transitions: ``updates_per_step`` per transition past
    the warm-up, counted in whole blocks of ``train_every`` transitions."""
    o = cfg.offpolicy
    blocks = (env_steps // o.train_every) * o.train_every
    return jnp.floor(jnp.maximum(blocks - o.random_steps, 0) * o.updates_per_step).astype(jnp.int32)


STAT_KEYS = ("episodes", "rpe", "feasible", "touchdown", "fall", "timeout", "ret", "length", "distance")


def _iteration(env: JumpEnv, cfg: E2EConfig, hp: td3.TD3Hparams, state: TD3RunState, losses):
    key, act_key, random_key, update_key = jax.random.split(state.key, 4)
    env_state, n = state.env_state, cfg.train.num_envs
    obs = env_state.obs.astype(jnp.float32)
    std = exploration_std(cfg, jnp.sum(env_state.info["targets"]))
    explored = td3.explore_action(act_key, state.agent.actor_params, obs, std, cfg.td3)
    uniform = td3.random_action(random_key, explored.shape)
    action = jnp.where(state.env_steps < cfg.offpolicy.random_steps, uniform, explored)
    new = batched(env).step(env_state, action.astype(env.sim.dtype))
    transitions = dict(obs=obs, action=action, reward=new.reward.astype(jnp.float32) * cfg.offpolicy.reward_scale,
                       next_obs=new.obs.astype(jnp.float32), done=new.done.astype(jnp.float32))
    buffer = replay.insert(state.buffer, transitions)
    env_steps = state.env_steps + n
    n_updates = updates_due(cfg, env_steps) - updates_due(cfg, state.env_steps)

    def update(i, carry):
        sample_key, step_key = jax.random.split(jax.random.fold_in(update_key, i))
        batch = replay.sample(buffer, sample_key, cfg.td3.batch_size)
        return td3.update(carry[0], batch, step_key, cfg.td3, hp)

    agent, losses = jax.lax.fori_loop(0, n_updates, update, (state.agent, losses))
    return TD3RunState(agent=agent, buffer=buffer, env_state=new, key=key, env_steps=env_steps), losses, n_updates


def train_chunk(env: JumpEnv, cfg: E2EConfig, hp: td3.TD3Hparams, state: TD3RunState, end):
    """Steps and learns until ``env_steps >= end`` (traced: one program for every chunk).
    Returns (state, logs): the last losses and the gradient steps taken."""
    nan = jnp.float32(jnp.nan)
    losses = dict(critic_loss=nan, actor_loss=nan, q_mean=nan)

    def body(carry):
        s, losses, updates = carry
        s, losses, n = _iteration(env, cfg, hp, s, losses)
        return s, losses, updates + n

    state, losses, updates = jax.lax.while_loop(lambda c: c[0].env_steps < end, body,
                                                (state, losses, jnp.int32(0)))
    return state, dict(losses, updates=updates,
                       noise_std=exploration_std(cfg, jnp.sum(state.env_state.info["targets"])))


def policy_fn(cfg: E2EConfig):
    """(actor_params, obs) -> deterministic action."""
    return lambda params, obs: td3.policy(params, obs.astype(jnp.float32), cfg.td3)
