"""Batched jumps in MJX: one pure function from (targets, actions) to one record per jump.

Every episode of a batch advances inside a single ``lax.while_loop`` that stops as soon as
all of them have ended; each iteration runs the shared episode logic (``episode.control``)
vmapped over the batch, then one vmapped ``mjx.step``. Ended episodes keep stepping (SIMD) but
their records are frozen.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from mujoco import mjx

from jumpjax import episode
from jumpjax.config import SimConfig, SimParams
from jumpjax.model import Monopod, load


class Rollout(NamedTuple):
    records: episode.JumpRecord  # batched, one entry per jump
    loop_steps: jax.Array  # iterations of the batch loop (physics steps computed per env)


def contact_force(data):
    """Net contact force on the foot, world frame, from the last physics step.

    The base translates on x/y/z sliders, so the constraint force on those three joints is
    exactly the net external contact force (joint-limit forces act only on the leg joints).
    """
    return data.qfrc_constraint[..., :3]


class Simulator:
    """MJX engine for a ``SimConfig``; ``rollout`` is pure and can be jitted/vmapped/sharded."""

    def __init__(self, cfg: SimConfig = SimConfig()):
        if cfg.float64 and not jax.config.jax_enable_x64:
            raise ValueError(
                "SimConfig(float64=True) needs 64-bit JAX: call jax.config.update('jax_enable_x64', True) "
                "before creating arrays (or set JAX_ENABLE_X64=1), or pass SimConfig(float64=False)")
        self.cfg = cfg
        self.monopod: Monopod = load(cfg)
        self.robot = self.monopod.robot
        self.model = self.monopod.mjx_model()
        self.data0 = mjx.put_data(self.monopod.model, self.monopod.initial_data)

    def rollout(self, params: SimParams, targets, actions) -> Rollout:
        """Runs a batch of jumps: targets (B, 3) and actions (B, 5) in [-1, 1]."""
        targets, actions = _check_batch(targets, actions)
        batch = targets.shape[0]
        robot, model = self.robot, self.model
        data = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), self.data0)
        dtype = data.qpos.dtype
        targets, actions = targets.astype(dtype), actions.astype(dtype)
        plans, targets, ep = jax.vmap(lambda a, g, q, v: episode.start(jnp, robot, a, g, q, v))(
            actions, targets, data.qpos, data.qvel)
        platform = jax.vmap(lambda g: episode.platform_position(jnp, robot, g))(targets)
        control = jax.vmap(lambda p, g, e, q, v, f: episode.control(jnp, robot, params, p, g, e, q, v, f))
        step = jax.vmap(mjx.step, in_axes=(None, 0))

        def not_finished(carry):
            _, ep, k = carry
            return (k < self.cfg.max_steps) & ~jnp.all(ep.done)

        def advance(carry):
            data, ep, k = carry
            ep, tau, apex_now = control(plans, targets, ep, data.qpos, data.qvel, contact_force(data))
            mocap = jnp.where(apex_now[:, None, None], platform[:, None, :], data.mocap_pos)
            stepped = step(model, data.replace(ctrl=tau, mocap_pos=mocap))
            # mjx.step may widen some integer fields under x64; keep the carry's dtypes fixed
            data = jax.tree.map(lambda new, old: new.astype(old.dtype), stepped, data)
            return data, ep, k + 1

        _, ep, loop_steps = jax.lax.while_loop(not_finished, advance, (data, ep, jnp.int32(0)))
        records = jax.vmap(lambda p, g, e: episode.finish(jnp, robot, params, p, g, e))(plans, targets, ep)
        return Rollout(records, loop_steps)


def _check_batch(targets, actions):
    """Clear errors at the API boundary instead of a shape error deep inside XLA."""
    targets, actions = jnp.asarray(targets), jnp.asarray(actions)
    if targets.ndim != 2 or targets.shape[-1] != 3:
        raise ValueError(f"targets must have shape (B, 3), got {targets.shape}")
    if actions.ndim != 2 or actions.shape[-1] != 5:
        raise ValueError(f"actions must have shape (B, 5), got {actions.shape}")
    if targets.shape[0] != actions.shape[0]:
        raise ValueError(f"targets and actions disagree on the batch size: {targets.shape[0]} vs {actions.shape[0]}")
    if not (jnp.issubdtype(targets.dtype, jnp.floating) and jnp.issubdtype(actions.dtype, jnp.floating)):
        raise ValueError(f"targets and actions must be floating point, got {targets.dtype} and {actions.dtype}")
    return targets, actions
