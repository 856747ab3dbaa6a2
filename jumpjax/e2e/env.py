"""The E2E jump as a brax environment on the GRL simulator's MJX model (reference §7).

One env step holds the action's joint offsets for ``hold_steps`` (5) physics steps of 1 ms, each
running ``control.ms_control`` and ``Simulator.advance`` (the same MJX model, contact-force
readout and platform mocap as GRL), and returns the sum of the per-ms rewards. The env resets
itself when an episode ends (touchdown, fall, timeout): the returned state is the new episode's
first one (``done`` = 1 and the terminal reward and metrics kept), its target the same for
``episodes_per_target`` episodes, then the next draw of the curriculum. brax's
``AutoResetWrapper`` is not usable here: it restores the cached first state, so every env would
keep its first target and the phase flags would leak. ``pipeline_state`` is the simulator's
``Physics``; RPE and the other outcomes are metrics of the terminal step only (0 elsewhere).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State

from jumpjax.e2e import control
from jumpjax.e2e.config import E2EConfig
from jumpjax.jump import episode
from jumpjax.jump.simulator import Physics, Simulator, contact_force
from jumpjax.task import metrics as task_metrics
from jumpjax.task.targets import TRAINING_R_MAX, TRAINING_Z_RANGE, sample_training_targets

METRICS = ("rpe", "feasible", "touchdown", "fall", "timeout", "episode_end")
STATS = ("episodes", "rpe", "feasible", "touchdown", "fall", "timeout", "ret", "length", "distance")


def curriculum_scale(cfg: E2EConfig, target_index):
    """s = min(1, 0.5 + 0.004 k) for the run's k-th target; an env's k-th target counts as the
    run's k * curriculum_envs-th (all envs draw at about the same rate)."""
    e = cfg.env
    return jnp.minimum(1.0, e.curriculum_start + e.curriculum_step * target_index * cfg.curriculum_envs)


def draw_target(cfg: E2EConfig, key, target_index):
    """A training target in the curriculum's region: r <= 0.65 s, z in [0.25, 0.5 s]."""
    s = curriculum_scale(cfg, target_index)
    z_lo = TRAINING_Z_RANGE[0]
    return sample_training_targets(key, 1, TRAINING_R_MAX * s, (z_lo, jnp.maximum(z_lo, TRAINING_Z_RANGE[1] * s)))[0]


class JumpEnv(Env):
    """The E2E jump, one env (vmap it, e.g. with brax's ``VmapWrapper``)."""

    def __init__(self, cfg: E2EConfig = E2EConfig(), sim: Simulator | None = None):
        self.cfg = cfg
        self.sim = sim or Simulator(cfg.sim)
        if self.sim.cfg != cfg.sim:
            raise ValueError("the simulator's SimConfig differs from cfg.sim")
        self.robot = self.sim.robot
        self.params = cfg.sim_params.cast(self.sim.dtype)
        self.c0 = np.asarray(cfg.sim.c0)

    # ---- brax's interface ---------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return control.OBS_DIM

    @property
    def action_size(self) -> int:
        return control.ACT_DIM

    @property
    def backend(self) -> str:
        return "mjx"

    def reset(self, rng: jax.Array) -> State:
        """A new env: the first target of its curriculum (scale 0.5), all counters at 0."""
        with self.sim._precision():
            rng, key = jax.random.split(rng)
            return self._first_state(draw_target(self.cfg, key, 0), rng)

    def reset_to(self, target, rng=None) -> State:
        """An env jumping to ``target`` (3,): evaluation on fixed targets."""
        with self.sim._precision():
            rng = jax.random.PRNGKey(0) if rng is None else rng
            return self._first_state(jnp.asarray(target, self.sim.dtype), rng)

    def step(self, state: State, action: jax.Array) -> State:
        return self.step_trace(state, action)[0]

    # ---- the work ------------------------------------------------------------------------
    def step_trace(self, state: State, action: jax.Array):
        """``step`` and the per-ms record of what the controller saw (for tests and analysis):
        qpos, qvel, force (of the previous physics step), active (episode running), reward."""
        with self.sim._precision():
            cfg, info, dtype = self.cfg, state.info, self.sim.dtype
            target = info["target"]
            q_tilde, smooth, history = control.step_action(jnp, cfg.env, action, info["phase"].apex, info["history"])

            def ms(carry, _):
                physics, phase = carry
                force = contact_force(physics)
                new, tau, apex_now, r, _ = control.ms_control(
                    jnp, self.robot, self.params, cfg.env, cfg.sim.timeout, phase, physics.qpos, physics.qvel, force,
                    q_tilde, smooth, target)
                mocap = jnp.where(apex_now, info["platform"][None, :], physics.mocap_pos)
                trace = dict(qpos=physics.qpos, qvel=physics.qvel, force=force, active=~phase.done, reward=r)
                return (self.sim.advance(physics, tau, mocap), new), trace

            (physics, phase), trace = jax.lax.scan(ms, (state.pipeline_state, info["phase"]), None,
                                                   length=cfg.env.hold_steps)
            reward = jnp.sum(trace["reward"]).astype(dtype)
            done = phase.done
            ret = info["ep_return"] + reward
            length = info["steps"] + 1.0
            rpe = task_metrics.rpe(phase.c_end, target, jnp.asarray(self.c0, dtype))
            distance = jnp.sqrt(jnp.sum((phase.c_end - target) ** 2))
            end = done.astype(dtype)
            outcome = dict(rpe=rpe, feasible=rpe <= task_metrics.FEASIBLE_RPE, touchdown=phase.touchdown,
                           fall=phase.fall, timeout=phase.timeout, episode_end=done)
            step_metrics = {k: jnp.where(done, v, 0).astype(dtype) for k, v in outcome.items()}
            stats = {k: info["stats"][k] + end * v for k, v in
                     dict(episodes=1.0, rpe=rpe, feasible=outcome["feasible"], touchdown=phase.touchdown,
                          fall=phase.fall, timeout=phase.timeout, ret=ret, length=length, distance=distance).items()}
            last = jax.tree.map(lambda new, old: jnp.where(done, new, old), dict(
                c_end=phase.c_end, target=target, rpe=rpe, distance=distance, touchdown=phase.touchdown,
                fall=phase.fall, timeout=phase.timeout, nonfinite=phase.nonfinite, ret=ret, length=length),
                info["last"])

            # brax's training fields (EpisodeWrapper's): sums over the episode, restarted after it ends
            prev_done = info["episode_done"]
            episode_metrics = {k: v * (1.0 - prev_done) + add for k, v, add in
                               ((k, info["episode_metrics"][k], a) for k, a in
                                dict(sum_reward=reward, length=1.0, **step_metrics).items())}

            # the full reset of an ended episode: same target up to episodes_per_target, then the next
            on_target = info["ep_on_target"] + done.astype(jnp.int32)
            new_target = done & (on_target >= cfg.env.episodes_per_target)
            rng, key = jax.random.split(info["rng"])
            target_next = jnp.where(new_target, draw_target(cfg, key, info["targets"]).astype(dtype), target)
            fresh = self._first_state(target_next, rng)
            running = State(
                pipeline_state=physics, obs=control.observation(jnp, self.robot, cfg.env, physics.qpos, physics.qvel,
                                                                target, history),
                reward=reward, done=end, metrics=step_metrics,
                info=dict(fresh.info, phase=phase, history=history, target=target, platform=info["platform"],
                          rng=rng, ep_return=ret, steps=length))
            out = jax.tree.map(lambda f, r: jnp.where(done, f, r), fresh, running)
            out.info.update(
                ep_on_target=jnp.where(new_target, 0, on_target), targets=info["targets"] + new_target,
                stats=stats, last=last, episode_metrics=episode_metrics, episode_done=end, truncation=jnp.zeros((), dtype))
            return out.replace(reward=reward, done=end, metrics=step_metrics), trace

    def _first_state(self, target, rng) -> State:
        """The settled start jumping to ``target``: cleared phase flags and action history."""
        dtype = self.sim.dtype
        p = self.sim.physics0
        physics = Physics(p.qpos, p.qvel, p.qacc_warmstart, p.qfrc_constraint, p.mocap_pos, p.time)
        history = control.new_history(jnp, dtype)
        com0 = jnp.asarray(self.sim.monopod.c0, dtype)
        zero = jnp.zeros((), dtype)
        false = jnp.zeros((), bool)
        info = dict(
            phase=control.new_phase(jnp, com0, dtype), history=history, target=target,
            platform=episode.platform_position(jnp, self.robot, target).astype(dtype), rng=rng,
            ep_on_target=jnp.zeros((), jnp.int32), targets=jnp.ones((), jnp.int32), ep_return=zero, steps=zero,
            stats={k: zero for k in STATS},
            last=dict(c_end=jnp.zeros(3, dtype), target=jnp.zeros(3, dtype), rpe=zero, distance=zero, touchdown=false,
                      fall=false, timeout=false, nonfinite=false, ret=zero, length=zero),
            truncation=zero, episode_done=zero,
            episode_metrics={k: zero for k in ("sum_reward", "length") + METRICS},
        )
        obs = control.observation(jnp, self.robot, self.cfg.env, physics.qpos, physics.qvel, target, history)
        return State(pipeline_state=physics, obs=obs, reward=zero, done=zero,
                     metrics={k: zero for k in METRICS}, info=info)
