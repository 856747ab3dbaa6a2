"""A trained policy for inference: target -> action, lift-off state and thrust references.

``Policy.load`` reads one agent's actor from a run directory (``RunDir``): no simulator is built
and 64-bit JAX is not needed, so inference starts in a fresh process in about a second. ``act``
is the trainer's deterministic policy (``observation.greedy_actions``), jitted for one target
(3,) or a batch (N, 3).
``plan`` adds what the robot would execute: the physical action, the commanded lift-off state,
the Bezier CoM reference and the joint references of the thrust, computed by the very planner
and episode functions the simulator runs.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from jumpjax.agents import td3
from jumpjax.grl import observation, trainer
from jumpjax.jump import episode, model, planner
from jumpjax.runs.run_config import RunConfig
from jumpjax.runs.run_dir import RunDir
from jumpjax.jump.inputs import check_targets


_greedy = jax.jit(observation.greedy_actions, static_argnums=(0, 1))


def _act(cfg: RunConfig, actor_params, targets):
    """The trainer's deterministic action."""
    return _greedy(observation.Observation.of(cfg), cfg.td3, actor_params, targets)


@functools.lru_cache(maxsize=8)
def _planner(cfg: RunConfig):
    """Jitted (actor_params, target) -> references on a fixed 1 ms grid up to the longest thrust."""
    robot = model.load(cfg.sim).robot
    ranges = cfg.sim.action_ranges
    n_steps = round(ranges[0][1] / episode.DT) + 1

    def plan(actor_params, target):
        action = _act(cfg, actor_params, target)
        sim_action = action.astype(target.dtype)  # the simulator plans in its own dtype
        plan = planner.make_plan(jnp, sim_action, target, jnp.asarray(cfg.sim.c0, dtype=target.dtype), ranges)
        t = jnp.arange(n_steps, dtype=target.dtype) * episode.DT
        com, com_velocity = jax.vmap(lambda s: planner.bezier(jnp, plan, s))(t)
        q, qd, clipped = jax.vmap(lambda s: episode.thrust_reference(jnp, robot, plan, s))(t)
        return dict(action=action, physical=planner.action_to_physical(jnp, sim_action, ranges),
                    c_lo=plan.c_lo, cd_lo=plan.cd_lo, bezier_points=plan.points, t=t, com=com,
                    com_velocity=com_velocity, q=q, qd=qd, ik_clipped=clipped, thrust=t <= plan.t_thrust)

    return jax.jit(plan)


@dataclasses.dataclass(frozen=True, eq=False)
class Policy:
    """One agent's actor with the run configuration and traced parameters it was trained with."""

    cfg: RunConfig  # the run's configuration (static parts are shared by its agents)
    actor_params: object
    hparams: trainer.Hparams  # this agent's traced values (a sweep's overrides included)
    step: int | None = None  # training episodes of the checkpoint (None: untrained)
    agent: int = 0
    actor: str = "online"  # which of the checkpoint's actors (run_dir.ACTORS)

    @staticmethod
    def load(run, step: int | None = None, agent: int = 0, actor: str = "online") -> "Policy":
        """Agent ``agent`` of a run (a directory path, a ``RunDir`` or an ``Experiment``) at
        checkpoint ``step`` (default: the latest checkpoint common to all agents). ``actor``:
        ``"online"`` (default, the reference's policy) or ``"polyak"``, TD3's target actor, the
        moving average of the online one (``run_dir.ACTORS``)."""
        run = run if isinstance(run, RunDir) else getattr(run, "run", None) or RunDir(run)
        step = run.latest_checkpoint() if step is None else step
        actor_params = jax.tree.map(jnp.asarray, run.restore_actor(step, agent, actor))
        return Policy(run.cfg, actor_params, trainer.make_hparams(run.agent_config(agent)), step, agent, actor)

    @staticmethod
    def untrained(cfg: RunConfig, seed: int = 0) -> "Policy":
        """A freshly initialised actor (for timing and tests: the cost does not depend on weights)."""
        return Policy(cfg, td3.init_actor(jax.random.PRNGKey(seed), cfg.td3, observation.OBS_DIM, observation.ACT_DIM), trainer.make_hparams(cfg))

    def act(self, targets):
        """Actions in [-1, 1]^5, float32: (5,) for a target (3,), (N, 5) for targets (N, 3)."""
        targets = check_targets(jnp.asarray(targets, dtype=jnp.result_type(float)), allow_single=True)
        return _act(self.cfg, self.actor_params, targets)

    def plan(self, target) -> dict:
        """The jump the policy commands for one target, as numpy arrays.

        action (5,) in [-1, 1]; physical (5,) = (T_th [s], theta, r [m], theta_v, r_v [m/s]);
        c_lo, cd_lo the commanded lift-off CoM position and velocity; bezier_points (4, 3);
        and, at the 1 ms control steps of the thrust (t in [0, T_th]): com and com_velocity,
        the Bezier CoM reference, and q, qd, ik_clipped, the joint references that the
        episode's PD tracks (IK of the CoM reference, velocities through the foot Jacobian).
        """
        target = jnp.asarray(target, dtype=jnp.result_type(float))
        if target.shape != (3,):
            raise ValueError(f"plan takes one target of shape (3,), got {target.shape}")
        out = jax.device_get(_planner(self.cfg)(self.actor_params, target))
        thrust = out.pop("thrust")
        for name in ("t", "com", "com_velocity", "q", "qd", "ik_clipped"):
            out[name] = out[name][thrust]
        return out
