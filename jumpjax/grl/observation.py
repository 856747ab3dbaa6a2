"""What the GRL actor sees, (c0, c_tg), and its deterministic action: shared by training and inference.

Functions here get the two facts they use (the start CoM and whether to normalise), not the
whole run configuration: ``Observation.of(cfg)`` picks them out once.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from jumpjax.agents import td3
from jumpjax.jump.planner import ACTION_NAMES

OBS_DIM = 6  # (c0, c_tg)
ACT_DIM = len(ACTION_NAMES)  # (T_th, theta, r, theta_v, r_v), each in [-1, 1]
TARGET_CENTER = (0.0, 0.0, 0.375)  # middle of the training cylinder (z in [0.25, 0.5])
OBS_SCALE = np.array([1.0, 1.0, 1.0, 0.65, 0.65, 0.125], dtype=np.float32)  # c0 is constant; targets span the cylinder


@dataclasses.dataclass(frozen=True)
class Observation:
    """How a run observes: from ``c0``, optionally mapped onto roughly [-1, 1] around (c0, the
    cylinder's centre). Hashable: a static argument of jitted functions."""

    c0: tuple[float, float, float]
    normalize: bool = False

    @staticmethod
    def of(cfg) -> "Observation":
        """The observation of a ``RunConfig``."""
        return Observation(tuple(cfg.sim.c0), cfg.train.normalize_obs)

    def __call__(self, c, targets):
        """Observation (c, c_tg) in float32 for targets (..., 3) and CoM ``c`` (3,) or (..., 3)."""
        obs = jnp.concatenate([jnp.broadcast_to(c, targets.shape), targets], axis=-1).astype(jnp.float32)
        if self.normalize:
            obs = (obs - np.array([*self.c0, *TARGET_CENTER], dtype=np.float32)) / OBS_SCALE
        return obs

    def at_start(self, targets):
        """The observation before a jump: from c0."""
        return self(jnp.asarray(self.c0, dtype=targets.dtype), targets)


def greedy_actions(observation: Observation, agent: td3.TD3Config, actor_params, targets):
    """The deterministic policy's actions for targets (..., 3), observed from c0."""
    return td3.policy(actor_params, observation.at_start(targets), agent)
