"""What the GRL actor sees, (c0, c_tg), and its deterministic action: shared by training and inference."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jumpjax.agents import td3
from jumpjax.jump.planner import ACTION_NAMES

OBS_DIM = 6  # (c0, c_tg)
ACT_DIM = len(ACTION_NAMES)  # (T_th, theta, r, theta_v, r_v), each in [-1, 1]
TARGET_CENTER = (0.0, 0.0, 0.375)  # middle of the training cylinder (z in [0.25, 0.5])
OBS_SCALE = np.array([1.0, 1.0, 1.0, 0.65, 0.65, 0.125], dtype=np.float32)  # c0 is constant; targets span the cylinder


def observe(cfg, c, targets):
    """Observation (c, c_tg) in float32; with ``train.normalize_obs`` mapped onto roughly [-1, 1]
    around (c0, the cylinder's centre)."""
    obs = jnp.concatenate([jnp.broadcast_to(c, targets.shape), targets], axis=-1).astype(jnp.float32)
    if cfg.train.normalize_obs:
        center = np.array([*cfg.sim.c0, *TARGET_CENTER], dtype=np.float32)
        obs = (obs - center) / OBS_SCALE
    return obs


def greedy_actions(cfg, actor_params, targets):
    """The deterministic policy's actions for targets (..., 3), observed from c0."""
    c0 = jnp.asarray(cfg.sim.c0, dtype=targets.dtype)
    return td3.policy(actor_params, observe(cfg, c0, targets), cfg.td3)
