"""Guided RL training as one compiled program: collect, insert, sample and update.

One iteration samples targets (each used for ``target_repeat`` consecutive episodes), picks
actions (uniform while exploring, then actor + Gaussian noise), simulates the batch of jumps in
MJX, inserts them into the device replay buffer and runs one TD3 update per collected episode.
``train_chunk`` scans many iterations; the host sees the state only between chunks. Every
function is pure in (``AgentState``, ``Hparams``), so seeds and sweeps are a ``vmap`` away.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jumpjax import metrics, replay, td3
from jumpjax.config import SimParams
from jumpjax.run_config import RunConfig
from jumpjax.simulator import Simulator
from jumpjax.targets import C0_REFERENCE, sample_training_targets, test_grid

# (c0, c_tg) -> roughly [-1, 1]: c0 is constant, the targets span the training cylinder
OBS_CENTER = np.array([*C0_REFERENCE, 0.0, 0.0, 0.375], dtype=np.float32)
OBS_SCALE = np.array([1.0, 1.0, 1.0, 0.65, 0.65, 0.125], dtype=np.float32)


@struct.dataclass
class Hparams:
    """Traced hyperparameters of one agent (a sweep stacks several)."""

    td3: td3.TD3Hparams
    sim: SimParams


@struct.dataclass
class AgentState:
    """Everything one agent needs to continue training exactly where it stopped."""

    agent: td3.TD3State
    buffer: replay.ReplayBuffer
    key: jax.Array  # uint32[2]: the stream of exploration and sampling randomness
    target_key: jax.Array  # uint32[2]: target j of the run is drawn from fold_in(target_key, j)
    episodes: jax.Array  # int32: episodes collected so far


def make_hparams(cfg: RunConfig) -> Hparams:
    as_array = lambda tree: jax.tree.map(lambda x: jnp.asarray(x, dtype=jnp.float32), tree)
    return Hparams(td3=as_array(cfg.td3_hparams), sim=SimParams.default().replace(
        **{k: jnp.asarray(v, dtype=jnp.result_type(float)) for k, v in vars(cfg.sim_params).items()}))


def observe(cfg: RunConfig, c, targets):
    """Agent observation (c, c_tg) in float32, optionally normalised."""
    obs = jnp.concatenate([jnp.broadcast_to(c, targets.shape), targets], axis=-1).astype(jnp.float32)
    if cfg.train.normalize_obs:
        obs = (obs - OBS_CENTER) / OBS_SCALE
    return obs


def _example_transition(cfg: RunConfig):
    obs = jnp.zeros(cfg.td3.obs_dim, jnp.float32)
    return dict(obs=obs, action=jnp.zeros(cfg.td3.act_dim, jnp.float32), reward=jnp.zeros((), jnp.float32),
                next_obs=obs, done=jnp.zeros((), jnp.float32))


def buffer_capacity(cfg: RunConfig) -> int:
    """A buffer larger than the run is never filled, so allocate at most the run's episodes."""
    return min(cfg.train.buffer_capacity, cfg.train.episodes)


def init_agent(seed: int, cfg: RunConfig) -> AgentState:
    key = jax.random.PRNGKey(seed)
    agent_key, target_key, key = jax.random.split(key, 3)
    return AgentState(
        agent=td3.init(agent_key, cfg.td3),
        buffer=replay.init_buffer(buffer_capacity(cfg), _example_transition(cfg)),
        key=key, target_key=target_key, episodes=jnp.zeros((), jnp.int32),
    )


def episode_targets(state: AgentState, cfg: RunConfig):
    """Targets of the next ``batch_jumps`` episodes of the run's target stream."""
    index = (state.episodes + jnp.arange(cfg.train.batch_jumps)) // cfg.train.target_repeat
    draw = lambda j: sample_training_targets(jax.random.fold_in(state.target_key, j), 1)[0]
    return jax.vmap(draw)(index)


def choose_actions(key, state: AgentState, cfg: RunConfig, hp: Hparams, obs):
    """Uniform random for the run's first ``random_episodes`` episodes, then actor + noise."""
    act_key, random_key = jax.random.split(key)
    explored = td3.explore_action(act_key, state.agent.actor_params, obs, hp.td3.expl_noise, cfg.td3)
    uniform = td3.random_action(random_key, explored.shape)
    is_random = (state.episodes + jnp.arange(obs.shape[0])) < cfg.train.random_episodes
    return jnp.where(is_random[:, None], uniform, explored)


def updates_due(episodes_before, cfg: RunConfig):
    """Gradient steps after a batch: one per episode collected beyond the random warm-up."""
    tc = cfg.train
    after = episodes_before + tc.batch_jumps
    learning = jnp.clip(after - jnp.maximum(episodes_before, tc.random_episodes), 0, tc.batch_jumps)
    return jnp.floor(learning * tc.updates_per_episode).astype(jnp.int32)


def _iteration(sim: Simulator, cfg: RunConfig, state: AgentState, hp: Hparams):
    tc = cfg.train
    key, act_key, update_key = jax.random.split(state.key, 3)
    targets = episode_targets(state, cfg)
    c0 = jnp.asarray(cfg.sim.c0, dtype=targets.dtype)
    obs = observe(cfg, c0, targets)
    actions = choose_actions(act_key, state, cfg, hp, obs)
    records = sim.rollout(hp.sim, targets, actions).records
    valid_action = jnp.all(jnp.isfinite(actions), axis=-1)
    transitions = dict(
        obs=obs, action=jnp.where(valid_action[:, None], actions, 0.0).astype(jnp.float32),
        reward=records.reward.astype(jnp.float32), next_obs=observe(cfg, records.c_end, targets),
        done=jnp.ones(tc.batch_jumps, jnp.float32))
    buffer = replay.insert(state.buffer, transitions)
    episodes = state.episodes + tc.batch_jumps
    n_updates = updates_due(state.episodes, cfg)

    def update(i, carry):
        agent, _ = carry
        sample_key, step_key = jax.random.split(jax.random.fold_in(update_key, i))
        batch = replay.sample(buffer, sample_key, cfg.td3.batch_size)
        return td3.update(agent, batch, step_key, cfg.td3, hp.td3)

    zero = dict(critic_loss=jnp.float32(jnp.nan), actor_loss=jnp.float32(jnp.nan), q_mean=jnp.float32(jnp.nan))
    agent, losses = jax.lax.fori_loop(0, n_updates, update, (state.agent, zero))
    rpe = metrics.rpe(records.c_end, targets, c0)
    logs = dict(
        reward=jnp.mean(records.reward), distance=jnp.mean(records.distance), rpe=jnp.mean(rpe),
        feasible=jnp.mean(rpe <= metrics.FEASIBLE_RPE), touchdown=jnp.mean(records.touchdown),
        aborted=jnp.mean(records.aborted), singular=jnp.mean(records.singular),
        nonfinite=jnp.sum(records.nonfinite | ~valid_action), updates=n_updates,
        physics_steps=jnp.sum(records.steps), **losses)
    return AgentState(agent=agent, buffer=buffer, key=key, target_key=state.target_key, episodes=episodes), logs


def train_chunk(sim: Simulator, cfg: RunConfig, state: AgentState, hp: Hparams):
    """``chunk_episodes`` episodes of training; logs have a leading iteration axis."""
    return jax.lax.scan(lambda s, _: _iteration(sim, cfg, s, hp), state, None,
                        length=cfg.train.iterations_per_chunk)


def greedy_actions(cfg: RunConfig, actor_params, targets):
    """The deterministic policy's actions for targets (..., 3), observed from c0."""
    c0 = jnp.asarray(cfg.sim.c0, dtype=targets.dtype)
    return td3.policy(actor_params, observe(cfg, c0, targets), cfg.td3)


def evaluate(sim: Simulator, cfg: RunConfig, actor_params, hp: Hparams, targets=None):
    """Deterministic policy on a target set (default: the 726-point test grid)."""
    targets = jnp.asarray(test_grid() if targets is None else targets, dtype=jnp.result_type(float))
    c0 = jnp.asarray(cfg.sim.c0, dtype=targets.dtype)
    actions = greedy_actions(cfg, actor_params, targets)
    records = sim.rollout(hp.sim, targets, actions).records
    rpe = metrics.rpe(records.c_end, targets, c0)
    return dict(actions=actions, records=records, rpe=rpe, summary=metrics.summarize(rpe, targets))
