"""Guided RL training as one compiled program: a continuous jump pool feeding TD3.

B slots each hold a jump in flight (``jumpjax.pool``). One iteration restarts the free slots with
the next episodes of the run's target stream (each target for ``target_repeat`` consecutive
episodes; uniform actions during the warm-up, then the *current* actor + Gaussian noise),
advances every slot by K physics steps, harvests the jumps that ended into the device replay
buffer and runs the gradient steps due (``updates_per_episode`` per harvested episode beyond the
warm-up). ``train_chunk`` loops until an exact episode count; the host sees the state only
between chunks. With oracle demonstrations (``train.demonstrations``) every actor step also
clones a batch of them (``td3.bc_weight``). Every function is pure in (``AgentState``, ``Hparams``).
Seeds and sweeps stack agents on a leading axis: the per-agent steps are vmapped over it, and
the physics of all agents' slots runs as one flat batch (``pool.advance``), which shortens the
tracing of a program (BENCHMARKS.md "Start-up").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jumpjax.agents import replay, td3
from jumpjax.task import metrics
from jumpjax.jump import perturbation, pool, reward
from jumpjax.jump.config import SimParams
from jumpjax.runs.run_config import RunConfig, TrainParams
from jumpjax.jump.simulator import Simulator, params_per_jump
from jumpjax.grl.demonstrations import DEMO_STREAM, Demonstrations
from jumpjax.grl.observation import ACT_DIM, OBS_DIM, Observation, greedy_actions
from jumpjax.task.targets import sample_training_targets, test_grid



@struct.dataclass
class Hparams:
    """Traced hyperparameters of one agent (a sweep stacks several)."""

    td3: td3.TD3Hparams
    sim: SimParams
    train: TrainParams  # the training targets' cylinder and the update ratio, in JAX's default float (the stream is float64 under x64)


@struct.dataclass
class AgentState:
    """Everything one agent needs to continue training exactly where it stopped."""

    agent: td3.TD3State
    buffer: replay.ReplayBuffer
    key: jax.Array  # uint32[2]: the stream of exploration and sampling randomness
    target_key: jax.Array  # uint32[2]: target j of the run is drawn from fold_in(target_key, j)
    episodes: jax.Array  # int32: episodes harvested (ended, in the buffer) so far
    started: jax.Array  # int32: episodes started so far (the next one's index)
    slots: pool.Slots  # the jumps in flight
    slot_obs: jax.Array  # (B, 6) observation each slot's jump was chosen from
    slot_action: jax.Array  # (B, 5) the action it took


def make_hparams(cfg: RunConfig) -> Hparams:
    # host arrays: jnp.asarray would compile a conversion program per dtype at start-up
    as_array = lambda tree: jax.tree.map(lambda x: np.asarray(x, dtype=np.float32), tree)
    tp, real = cfg.train_params, lambda x: np.asarray(x, dtype=jnp.result_type(float))
    train = TrainParams(target_r_max=real(tp.target_r_max), target_z_range=tuple(real(z) for z in tp.target_z_range),
                        updates_per_episode=real(tp.updates_per_episode))
    return Hparams(td3=as_array(cfg.td3_hparams), sim=cfg.sim_params.cast(xp=np), train=train)


def _example_transition(cfg: RunConfig):
    obs = jnp.zeros(OBS_DIM, jnp.float32)
    return dict(obs=obs, action=jnp.zeros(ACT_DIM, jnp.float32), reward=jnp.zeros((), jnp.float32),
                next_obs=obs, done=jnp.zeros((), jnp.float32))


def buffer_capacity(cfg: RunConfig) -> int:
    """A buffer larger than the run is never filled, so allocate at most the run's episodes."""
    return min(cfg.train.buffer_capacity, cfg.train.episodes)


def init_agent(sim: Simulator, seed: int, cfg: RunConfig) -> AgentState:
    return init_agent_from_key(sim, jax.random.PRNGKey(seed), cfg)


def init_agent_from_key(sim: Simulator, key: jax.Array, cfg: RunConfig) -> AgentState:
    """The fresh state of the agent of ``key`` (``jax.random.PRNGKey(seed)``): traceable, so that
    several agents are built by one compiled ``vmap``."""
    agent_key, target_key, key = jax.random.split(key, 3)
    slots = cfg.train.batch_jumps
    return AgentState(
        agent=td3.init(agent_key, cfg.td3, OBS_DIM, ACT_DIM),
        buffer=replay.init_buffer(buffer_capacity(cfg), _example_transition(cfg)),
        key=key, target_key=target_key, episodes=jnp.zeros((), jnp.int32), started=jnp.zeros((), jnp.int32),
        slots=pool.empty(sim, SimParams.default(), slots, perturbed=bool(cfg.sim.randomization)),
        slot_obs=jnp.zeros((slots, OBS_DIM), jnp.float32),
        slot_action=jnp.zeros((slots, ACT_DIM), jnp.float32),
    )


def targets_of(index, target_key, cfg: RunConfig, params: TrainParams | None = None):
    """Targets of episodes ``index`` (any shape): episode j uses target j // target_repeat of the
    run's target stream, in the cylinder ``train.target_r_max``, ``train.target_z_range`` (traced:
    ``params``, default ``cfg.train_params``)."""
    tp = cfg.train_params if params is None else params
    draw = lambda j: sample_training_targets(jax.random.fold_in(target_key, j // cfg.train.target_repeat), 1,
                                             tp.target_r_max, tp.target_z_range)[0]
    return jax.vmap(draw)(index.reshape(-1)).reshape(index.shape + (3,))


DR_STREAM = 0x5EED_D0  # the domain-randomisation draws: fold_in(fold_in(target_key, DR_STREAM), episode)


def randomized_robots(index, state: "AgentState", cfg: RunConfig, sim: Simulator):
    """Per-slot perturbations of episodes ``index`` for domain randomisation (None: nominal).
    Each episode's robot depends on its index only, so a resumed run draws the same robots."""
    ranges = cfg.sim.randomization
    if not ranges:
        return None
    key = jax.random.fold_in(state.target_key, DR_STREAM)
    draw = lambda j: perturbation.sample(jax.random.fold_in(key, j), ranges, cfg.sim, sim.dtype)
    return jax.vmap(draw)(index)


def exploration_std(index, cfg: RunConfig, hp: Hparams):
    """Exploration std of episodes ``index``: ``expl_noise``; with ``expl_noise_decay`` > 0 it moves
    linearly to ``expl_noise_final`` over that many episodes after the warm-up, then stays there."""
    h = hp.td3
    progress = (index - cfg.train.random_episodes) / jnp.maximum(h.expl_noise_decay, 1.0)
    progress = jnp.where(h.expl_noise_decay > 0, jnp.clip(progress, 0.0, 1.0), 0.0)
    return h.expl_noise + (h.expl_noise_final - h.expl_noise) * progress.astype(jnp.result_type(h.expl_noise))


def choose_actions(key, actor_params, index, cfg: RunConfig, hp: Hparams, obs):
    """Uniform random for the run's first ``random_episodes`` episodes, then actor + noise
    (std ``exploration_std``)."""
    act_key, random_key = jax.random.split(key)
    noise_std = exploration_std(index, cfg, hp)[..., None]
    explored = td3.explore_action(act_key, actor_params, obs, noise_std, cfg.td3)
    uniform = td3.random_action(random_key, explored.shape)
    return jnp.where((index < cfg.train.random_episodes)[:, None], uniform, explored)


def updates_due(episodes, cfg: RunConfig, params: TrainParams):
    """Gradient steps due once ``episodes`` have been harvested: ``updates_per_episode`` (traced)
    per episode beyond the random warm-up (the reference: one per episode after episode 1280)."""
    learned = jnp.maximum(episodes - cfg.train.random_episodes, 0)
    return jnp.floor(learned * params.updates_per_episode).astype(jnp.int32)


# per-episode logs, summed over a chunk (means in summarize_logs); cost_<term> is w_i C_i, so the
# terms add up to the penalty the reward subtracts (MuJoCo Playground logs its reward terms so too)
COST_LOGS = tuple(f"cost_{name}" for name in reward.COST_NAMES)
LOG_SUMS = ("reward", "landing", "distance", "rpe", "feasible", "touchdown", "aborted", "singular", "nonfinite") + COST_LOGS


def _refill(sim: Simulator, cfg: RunConfig, state: AgentState, hp: Hparams):
    """Step 1 of an iteration, for one agent: restart the free slots. Episode j may start during
    the warm-up (j < random_episodes) or once the warm-up has been harvested, so that the first
    update's buffer holds the whole warm-up, as the reference's does (its episodes run one after
    another). The first learned actions still come from the untrained actor: no update is due
    before a learned episode is harvested. Returns (state, the iteration's update key)."""
    tc = cfg.train
    key, act_key, update_key = jax.random.split(state.key, 3)
    c0 = jnp.asarray(cfg.sim.c0, dtype=jnp.result_type(float))
    free, rank = pool.free_ranks(state.slots)
    index = state.started + rank
    start = free & ((index < tc.random_episodes) | (state.episodes >= tc.random_episodes))
    targets = targets_of(index, state.target_key, cfg, hp.train).astype(c0.dtype)
    obs = Observation.of(cfg)(c0, targets)
    actions = choose_actions(act_key, state.agent.actor_params, index, cfg, hp, obs).astype(jnp.float32)
    slots = pool.refill(sim, hp.sim, state.slots, start, index, targets, actions, randomized_robots(index, state, cfg, sim))
    state = state.replace(key=key, started=state.started + jnp.sum(start, dtype=jnp.int32), slots=slots,
                          slot_obs=jnp.where(start[:, None], obs, state.slot_obs),
                          slot_action=jnp.where(start[:, None], actions, state.slot_action))
    return state, update_key


def _harvest(sim: Simulator, cfg: RunConfig, state: AgentState, hp: Hparams, end, sums: dict, useful):
    """Step 3 of an iteration, for one agent, after the physics (``useful`` of its steps): harvest
    up to ``end`` episodes into the buffer (a masked insert of a variable count, fixed shape).
    Returns (state, sums, the gradient steps now due)."""
    tc = cfg.train
    c0 = jnp.asarray(cfg.sim.c0, dtype=jnp.result_type(float))
    observe = Observation.of(cfg)
    slots, slot_action = state.slots, state.slot_action
    take = pool.harvest_mask(slots, end - state.episodes)
    records = jax.vmap(sim.record, in_axes=(None, 0))(hp.sim, slots.jumps)
    jump_targets = slots.jumps.target
    valid_action = jnp.all(jnp.isfinite(slot_action), axis=-1)
    transitions = dict(
        obs=state.slot_obs, action=jnp.where(valid_action[:, None], slot_action, 0.0).astype(jnp.float32),
        reward=records.reward.astype(jnp.float32), next_obs=observe(records.c_end, jump_targets),
        done=jnp.ones(take.shape, jnp.float32))
    buffer = replay.insert_masked(state.buffer, transitions, take)
    episodes = state.episodes + jnp.sum(take, dtype=jnp.int32)
    slots = slots._replace(index=jnp.where(take, pool.EMPTY, slots.index))
    n_updates = updates_due(episodes, cfg, hp.train) - updates_due(state.episodes, cfg, hp.train)
    rpe = metrics.rpe(records.c_end, jump_targets, c0)
    per_jump = dict(reward=records.reward, distance=records.distance, rpe=rpe, feasible=rpe <= metrics.FEASIBLE_RPE,
                    touchdown=records.touchdown, aborted=records.aborted, singular=records.singular,
                    nonfinite=records.nonfinite | ~valid_action, landing=records.landing,
                    **dict(zip(COST_LOGS, reward.weighted(records.costs, hp.sim.weights))))
    sums = dict(
        sums, **{k: sums[k] + jnp.sum(jnp.where(take, v, 0), dtype=jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)
                 for k, v in per_jump.items()},
        harvested=sums["harvested"] + jnp.sum(take, dtype=jnp.int32), updates=sums["updates"] + n_updates,
        useful_steps=sums["useful_steps"] + useful, computed_steps=sums["computed_steps"] + take.shape[0] * tc.pool_steps,
        iterations=sums["iterations"] + 1)
    return state.replace(buffer=buffer, episodes=episodes, slots=slots), sums, n_updates


def _learn(cfg: RunConfig, agents: td3.TD3State, buffers: replay.ReplayBuffer, hps: Hparams, n_updates,
           update_keys, losses, demos: Demonstrations | None = None):
    """Step 4 of an iteration: each agent's ``n_updates`` gradient steps (everything stacked on a
    leading axis A), its step i on a batch of its buffer with the key ``fold_in(update_key, i)``.
    Returns (the agents' TD3 states, their last losses: ``losses`` where an agent made no step, the
    steps the loop ran: in turn or alone every agent's own, vmapped the most due of any agent).

    One agent runs its loop without ``vmap``. For A agents, ``vmap`` of a loop whose trip count
    differs per agent is a loop whose every step selects each leaf of every agent's state by a
    per-agent flag; so the steps that all agents are due run as a plain loop of vmapped steps, and
    only the rest (up to the most due) with that mask. Each agent makes the same steps with the
    same keys either way."""
    def step(agent, buffer, key, hp, i):
        return gradient_step(agent, buffer, jax.random.fold_in(key, i), cfg, hp, demos)

    if n_updates.shape[0] == 1:  # per_agent runs one agent as itself
        own_loop = lambda a, b, k, h, n, l: jax.lax.fori_loop(0, n, lambda i, c: step(c[0], b, k, h, i), (a, l))
        return (*per_agent(own_loop, agents, buffers, update_keys, hps, n_updates, losses),
                jnp.sum(n_updates, dtype=jnp.int32))
    if cfg.train.agent_updates == "sequential":
        return (*_learn_in_turn(cfg, agents, buffers, hps, n_updates, update_keys, losses, demos),
                jnp.sum(n_updates, dtype=jnp.int32))
    steps = jax.vmap(step, in_axes=(0, 0, 0, 0, None))
    everyone = lambda i, c: steps(c[0], buffers, update_keys, hps, i)

    def some(i, carry):
        return pool.select(i < n_updates, steps(carry[0], buffers, update_keys, hps, i), carry)
    carry = jax.lax.fori_loop(0, jnp.min(n_updates), everyone, (agents, losses))
    return (*jax.lax.fori_loop(jnp.min(n_updates), jnp.max(n_updates), some, carry), jnp.max(n_updates))


def _learn_in_turn(cfg: RunConfig, agents: td3.TD3State, buffers: replay.ReplayBuffer, hps: Hparams, n_updates,
                   update_keys, losses, demos: Demonstrations | None = None):
    """``_learn`` with ``train.agent_updates = "sequential"``: agent a's ``n_updates[a]`` steps, then
    the next agent's, each agent unbatched as a single-agent run makes them (its delayed actor step
    skipped when not due), on batches gathered from the stacked buffers in place."""
    pick = lambda tree, a: jax.tree.map(lambda x: x[a], tree)
    put = lambda tree, a, new: jax.tree.map(lambda x, y: x.at[a].set(y), tree, new)

    def agent_steps(a, carry):
        def step(i, c):
            return gradient_step(c[0], buffers, jax.random.fold_in(update_keys[a], i), cfg, pick(hps, a), demos, agent_index=a)
        agent, loss = jax.lax.fori_loop(0, n_updates[a], step, (pick(carry[0], a), pick(carry[1], a)))
        return put(carry[0], a, agent), put(carry[1], a, loss)
    return jax.lax.fori_loop(0, n_updates.shape[0], agent_steps, (agents, losses))


def gradient_step(agent: td3.TD3State, buffer: replay.ReplayBuffer, key, cfg: RunConfig, hp: Hparams,
                  demos: Demonstrations | None = None, agent_index=None):
    """One TD3 update on a batch sampled from ``buffer`` (and, with ``demos``, a behaviour-cloning
    batch). Every GRL transition ends its episode (done = 1), so the update is ``terminal``: the
    target is the scaled reward, and the target networks are not evaluated. With ``agent_index``,
    ``buffer`` is a stack of buffers and the batch is that agent's. Returns (agent, losses)."""
    sample_key, step_key = jax.random.split(key)
    batch = replay.sample(buffer, sample_key, cfg.td3.batch_size) if agent_index is None else \
        replay.sample_of(buffer, agent_index, sample_key, cfg.td3.batch_size)
    demo = None if demos is None else demos.sample(  # the key stream of plain GRL is untouched
        jax.random.fold_in(step_key, DEMO_STREAM), cfg.td3.batch_size, Observation.of(cfg))
    return td3.update(agent, batch, step_key, cfg.td3, hp.td3, demo, terminal=True)


def _iteration(sim: Simulator, cfg: RunConfig, states: AgentState, hps: Hparams, end, sums: dict,
               demos: Demonstrations | None = None):
    """One pool iteration of every agent (leading axis A): refill the free slots, advance all
    A x B slots K steps as one flat batch of jumps, harvest up to ``end`` episodes, run the updates
    due. The per-agent steps are vmapped (``per_agent``: one agent is not); the physics is not vmapped
    over agents (``pool.advance``), nor is the updates' loop (``_learn``)."""
    with jax.named_scope("refill"):  # the scopes name the parts of a profile (bench/chunk_profile.py)
        states, update_keys = per_agent(lambda s, h: _refill(sim, cfg, s, h), states, hps)
    with jax.named_scope("physics"):
        slots, useful = pool.advance(sim, hps.sim, states.slots, cfg.train.pool_steps)
    with jax.named_scope("harvest"):
        states, sums, n_updates = per_agent(lambda s, h, sm, u: _harvest(sim, cfg, s, h, end, sm, u),
                                            states.replace(slots=slots), hps, sums, useful)
    with jax.named_scope("updates"):
        agents, losses, ran = _learn(cfg, states.agent, states.buffer, hps, n_updates, update_keys, sums["losses"], demos)
    sums = dict(sums, losses=losses, update_steps=sums["update_steps"] + ran)
    if demos is not None:
        sums["demo_gap"] = per_agent(lambda a: demo_gap(a.actor_params, demos, cfg), agents)
    return states.replace(agent=agents), sums


def per_agent(f, *stacked):
    """``jax.vmap(f)`` over the agents' leading axis; with one agent, ``f`` on the agent itself.

    Why: under ``vmap`` a ``lax.cond`` on a per-agent value becomes a ``select`` that runs both
    branches, so TD3's delayed actor step (``td3.update``) would run on every update. With one
    agent (a single-seed run) nothing needs batching, and the cond skips it (BENCHMARKS.md,
    "One agent without vmap")."""
    if jax.tree.leaves(stacked)[0].shape[0] != 1:
        return jax.vmap(f)(*stacked)
    out = f(*jax.tree.map(lambda x: x[0], stacked))
    return jax.tree.map(lambda x: jnp.expand_dims(x, 0), out)


def demo_gap(actor_params, demos: Demonstrations, cfg: RunConfig):
    """Mean squared distance of the actor's actions from the demonstrated ones, over (at most) the
    first 256 demonstrations: how closely the policy follows the oracle on its targets."""
    actions = greedy_actions(Observation.of(cfg), cfg.td3, actor_params, demos.targets[:256])
    return jnp.mean((actions - demos.actions[:256]) ** 2)


def train_chunk(sim: Simulator, cfg: RunConfig, states: AgentState, hps: Hparams, end,
                demos: Demonstrations | None = None):
    """Trains every agent (states and hparams stacked on a leading axis A) until exactly ``end``
    episodes have been harvested; returns (states, logs), both per agent.

    ``end`` is traced, so one compiled program serves every chunk of a run. An agent that has
    reached ``end`` keeps its state while the others finish (what ``vmap`` of a while loop does,
    written out so that the physics is traced once for all agents). Logs are summed over the
    chunk's episodes and iterations (``summarize_logs`` turns them into means). ``demos`` (shared
    by every agent) adds behaviour cloning to the actor steps and ``demo_gap`` to the logs.
    """
    wide = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    nan = jnp.float32(jnp.nan)
    sums = dict({k: jnp.zeros((), wide) for k in LOG_SUMS}, harvested=jnp.int32(0), updates=jnp.int32(0),
                update_steps=jnp.int32(0), useful_steps=jnp.int32(0), computed_steps=jnp.int32(0), iterations=jnp.int32(0),
                losses=dict(critic_loss=nan, actor_loss=nan, q_mean=nan),
                **({} if demos is None else dict(demo_gap=nan)))
    sums = jax.tree.map(lambda x: jnp.broadcast_to(x, states.episodes.shape), sums)  # one set per agent
    end = jnp.minimum(jnp.asarray(end, jnp.int32), cfg.train.episodes)

    def cond(carry):
        return jnp.any(carry[0].episodes < end)

    def body(carry):
        running = carry[0].episodes < end
        return pool.select(running, _iteration(sim, cfg, carry[0], hps, end, carry[1], demos), carry)

    return jax.lax.while_loop(cond, body, (states, sums))


def summarize_logs(sums) -> dict:
    """Host-side means of a chunk's summed logs (per episode; losses are the last update's)."""
    n = np.maximum(np.asarray(sums["harvested"]), 1)
    logs = {k: np.asarray(sums[k]) / n for k in LOG_SUMS if k != "nonfinite"}
    logs.update(nonfinite=np.asarray(sums["nonfinite"]), updates=np.asarray(sums["updates"]),
                episodes_harvested=np.asarray(sums["harvested"]), useful_steps=np.asarray(sums["useful_steps"]),
                computed_steps=np.asarray(sums["computed_steps"]), iterations=np.asarray(sums["iterations"]),
                **{k: np.asarray(v) for k, v in sums["losses"].items()})
    # the program's update steps, the same for every agent (the agent that ran every iteration of the
    # chunk counted them all). Vmapped, its loop runs the most due of any agent each iteration, so
    # ÷ updates is what running the agents in lockstep costs (1 for one agent); sequential, it is the
    # agents' updates together
    steps = np.asarray(sums["update_steps"])
    logs["program_update_steps"] = np.full(steps.shape, steps.max(initial=0))
    if "demo_gap" in sums:  # the last iteration's
        logs["demo_gap"] = np.asarray(sums["demo_gap"])
    return logs


def evaluate(sim: Simulator, cfg: RunConfig, actor_params, hps: Hparams, targets=None):
    """Deterministic policies of A agents (``actor_params`` and ``hps`` stacked on a leading axis)
    on a target set (default: the 726-point test grid); every result has the leading axis A.
    The A x N jumps run as one flat batch, each with its agent's simulator parameters."""
    targets = jnp.asarray(test_grid() if targets is None else targets, dtype=jnp.result_type(float))
    c0 = jnp.asarray(cfg.sim.c0, dtype=targets.dtype)
    actions = jax.vmap(lambda p: greedy_actions(Observation.of(cfg), cfg.td3, p, targets))(actor_params)
    a, n = actions.shape[:2]
    records = sim.rollout(params_per_jump(hps.sim, a, n), jnp.tile(targets, (a, 1)), actions.reshape(a * n, -1)).records
    records = jax.tree.map(lambda x: x.reshape((a, n) + x.shape[1:]), records)
    rpe = jax.vmap(lambda c: metrics.rpe(c, targets, c0))(records.c_end)
    summary = dict(jax.vmap(lambda r: metrics.summarize(r, targets))(rpe), mean_reward=jnp.mean(records.reward, axis=1))
    return dict(actions=actions, records=records, rpe=rpe, summary=summary)
