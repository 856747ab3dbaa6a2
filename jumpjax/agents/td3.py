"""Functional TD3 agent for the single-step jumping task.

Everything is a pure function of pytrees, so the agent can be jitted and
vmapped over seeds (``TD3State``) and hyperparameter sweeps (``TD3Hparams``).
Static choices (network size, critic mode, ...) live in ``TD3Config``.

Critic parameters always carry a leading axis of length ``num_critics``
(1 for ``single``, 2 for ``twin``); the networks are applied with ``jax.vmap``
over that axis, so both modes share one code path.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Literal

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

Params = Any
Batch = dict[str, jax.Array]

CRITIC_MODES = ("single", "twin")


@dataclasses.dataclass(frozen=True)
class TD3Config:
    """Static agent settings (hashable: a static argument of jitted functions, like every
    static config section). The observation and action sizes are the task's, not the agent's:
    ``init`` takes them, and the networks read them off their parameters.

    critic: ``single`` is the reference default (one Q network regressed onto
    the reward, no target smoothing, no gradient clipping); ``twin`` is TD3
    proper (clipped double-Q, target policy smoothing, critic gradients clipped
    to global norm ``twin_grad_clip``; ``None`` disables the clipping).
    batch_size is the number of replay transitions the trainer samples per update.
    critic_layernorm: LayerNorm after each hidden Dense layer of the critic, before its ReLU
    (off: the reference critic, unchanged).
    """

    hidden: int = 256
    critic: Literal["single", "twin"] = "single"
    batch_size: int = 256
    policy_delay: int = 2
    twin_grad_clip: float | None = 5.0
    critic_layernorm: bool = False

    def __post_init__(self):
        for name in ("hidden", "batch_size", "policy_delay"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"TD3Config.{name} must be a positive int, got {value!r}")
        if self.critic not in CRITIC_MODES:
            raise ValueError(f"TD3Config.critic must be one of {CRITIC_MODES}, got {self.critic!r}")
        if not isinstance(self.critic_layernorm, bool):
            raise ValueError(f"TD3Config.critic_layernorm must be a bool, got {self.critic_layernorm!r}")
        clip = self.twin_grad_clip
        if clip is not None and (isinstance(clip, bool) or not isinstance(clip, (int, float)) or not clip > 0):
            raise ValueError(f"TD3Config.twin_grad_clip must be a positive number or None, got {clip!r}")

    @property
    def num_critics(self) -> int:
        return 2 if self.critic == "twin" else 1


@struct.dataclass
class TD3Hparams:
    """Traced hyperparameters: every field is a scalar leaf, so a sweep can
    stack several instances and vmap over them without recompiling.

    ``discount`` only matters for non-terminal transitions; in the single-step
    jumping task every transition has ``done == 1``, so the target is the reward.
    ``expl_noise`` is the std of the Gaussian exploration noise (used by the
    trainer via ``explore_action``); ``policy_noise``/``noise_clip`` are the
    target policy smoothing of the twin critic. ``expl_noise_decay`` > 0 moves the
    exploration std linearly from ``expl_noise`` to ``expl_noise_final`` over that many
    episodes after the warm-up (the trainer's ``exploration_std``); 0 keeps it constant.
    ``bc_weight`` scales the behaviour-cloning term of the actor loss when the update gets
    demonstrations (``_actor_loss``); without them it is unused. ``reward_scale`` multiplies
    the reward in the critic's target (``td_target``), so the critic regresses rewards of that
    scale (the reference's span 0 to about 1,600); 1 is the reference. ``lr_decay`` > 0 scales
    both learning rates linearly from 1 to ``lr_final_scale`` over that many updates
    (``learning_rate_scale``), then keeps them there; 0 keeps them constant (the reference).
    """

    actor_lr: jax.Array | float = 1e-4
    critic_lr: jax.Array | float = 1e-4
    tau: jax.Array | float = 0.005
    discount: jax.Array | float = 0.99
    expl_noise: jax.Array | float = 0.4
    policy_noise: jax.Array | float = 0.2
    noise_clip: jax.Array | float = 0.5
    expl_noise_final: jax.Array | float = 0.0
    expl_noise_decay: jax.Array | float = 0.0
    bc_weight: jax.Array | float = 0.0
    reward_scale: jax.Array | float = 1.0
    lr_final_scale: jax.Array | float = 1.0
    lr_decay: jax.Array | float = 0.0


def _torch_linear_init(fan_in: int):
    """U(-1/sqrt(fan_in), 1/sqrt(fan_in)): torch.nn.Linear's default init for
    weights and biases, matching the PyTorch reference implementation."""
    bound = fan_in**-0.5

    def init(key, shape, dtype=jnp.float32):
        return jax.random.uniform(key, shape, dtype, -bound, bound)

    return init


def _mlp(x: jax.Array, hidden: int, out_dim: int, layernorm: bool = False) -> jax.Array:
    """in -> L -> 2L -> L -> out with ReLU; layers are named Dense_0..Dense_3 (with
    ``layernorm``, LayerNorm_0..2 between each hidden Dense and its ReLU).
    Must be called inside a compact method."""
    for i, width in enumerate((hidden, 2 * hidden, hidden, out_dim)):
        init = _torch_linear_init(x.shape[-1])
        x = nn.Dense(width, kernel_init=init, bias_init=init)(x)
        if i < 3:
            x = nn.relu(nn.LayerNorm()(x) if layernorm else x)
    return x


class Actor(nn.Module):
    """Deterministic policy obs -> action in [-1, 1]^act_dim."""

    hidden: int
    act_dim: int

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return jnp.tanh(_mlp(obs, self.hidden, self.act_dim))


class Critic(nn.Module):
    """Q(obs, action) -> shape ``obs.shape[:-1]`` (no trailing singleton)."""

    hidden: int
    layernorm: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        return _mlp(jnp.concatenate([obs, action], axis=-1), self.hidden, 1, self.layernorm)[..., 0]


@struct.dataclass
class TD3State:
    """All learnable and optimiser state of one agent (arrays only).

    ``critic_params`` and ``target_critic_params`` have a leading
    ``num_critics`` axis. ``last_actor_loss`` is the loss of the most recent
    actor update (NaN before the first one) so every ``update`` can report it.
    """

    actor_params: Params
    critic_params: Params
    target_actor_params: Params
    target_critic_params: Params
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    step: jax.Array
    last_actor_loss: jax.Array


def _actor_optimizer() -> optax.GradientTransformation:
    # Learning rate is applied by ``_descend`` so it stays a traced argument.
    return optax.scale_by_adam()


def _critic_optimizer(cfg: TD3Config) -> optax.GradientTransformation:
    if cfg.critic == "twin" and cfg.twin_grad_clip is not None:
        return optax.chain(optax.clip_by_global_norm(cfg.twin_grad_clip), optax.scale_by_adam())
    return optax.scale_by_adam()


def _descend(tx, grads, opt_state, params, lr):
    """One optimiser step with a traced learning rate: params - lr * direction."""
    direction, opt_state = tx.update(grads, opt_state, params)
    params = jax.tree.map(lambda p, d: p - lr * d, params, direction)
    return params, opt_state


def learning_rate_scale(step: jax.Array, hp: TD3Hparams) -> jax.Array:
    """Factor on both learning rates for the update after ``step`` updates: 1 without a decay,
    else linear from 1 (step 0) to ``lr_final_scale`` (step ``lr_decay`` and after)."""
    progress = jnp.clip(step / jnp.maximum(hp.lr_decay, 1.0), 0.0, 1.0)
    return jnp.where(hp.lr_decay > 0, 1.0 + (hp.lr_final_scale - 1.0) * progress, 1.0)


def _actor_params(key: jax.Array, cfg: TD3Config, obs_dim: int, act_dim: int) -> Params:
    """The fresh actor of ``init(key, ...)``: from the first half of its key split."""
    actor_key, _ = jax.random.split(key)
    return Actor(cfg.hidden, act_dim).init(actor_key, jnp.zeros((obs_dim,)))


# ``init(key, ...).actor_params`` alone, without compiling the critics and optimiser states
# (a policy to time or to save untrained).
init_actor = jax.jit(_actor_params, static_argnames=("cfg", "obs_dim", "act_dim"))


@functools.partial(jax.jit, static_argnames=("cfg", "obs_dim", "act_dim"))
def init(key: jax.Array, cfg: TD3Config, obs_dim: int, act_dim: int) -> TD3State:
    """Fresh agent; target networks start as copies of the online networks. Compiled as one
    program: op by op, flax's initialisers compile a small program per layer shape."""
    _, critic_key = jax.random.split(key)
    obs = jnp.zeros((obs_dim,))
    action = jnp.zeros((act_dim,))
    actor_params = _actor_params(key, cfg, obs_dim, act_dim)
    critic_keys = jax.random.split(critic_key, cfg.num_critics)
    critic_params = jax.vmap(Critic(cfg.hidden, cfg.critic_layernorm).init, in_axes=(0, None, None))(critic_keys, obs, action)
    # jnp.array copies, so online and target never share a buffer (safe to donate).
    copy = lambda tree: jax.tree.map(jnp.array, tree)
    return TD3State(
        actor_params=actor_params,
        critic_params=critic_params,
        target_actor_params=copy(actor_params),
        target_critic_params=copy(critic_params),
        actor_opt_state=_actor_optimizer().init(actor_params),
        critic_opt_state=_critic_optimizer(cfg).init(critic_params),
        step=jnp.zeros((), jnp.int32),
        last_actor_loss=jnp.full((), jnp.nan, jnp.float32),
    )


def policy(actor_params: Params, obs: jax.Array, cfg: TD3Config) -> jax.Array:
    """Deterministic action for ``obs`` of shape (..., obs_dim)."""
    return Actor(cfg.hidden, action_size(actor_params)).apply(actor_params, obs)


def action_size(actor_params: Params) -> int:
    """The actor's output size, from its last layer (a static shape)."""
    return actor_params["params"]["Dense_3"]["bias"].shape[-1]


def explore_action(key, actor_params: Params, obs: jax.Array, noise_std, cfg: TD3Config) -> jax.Array:
    """Policy action plus N(0, noise_std^2), clipped to the action bounds."""
    action = policy(actor_params, obs, cfg)
    return jnp.clip(action + noise_std * jax.random.normal(key, action.shape), -1.0, 1.0)


def random_action(key: jax.Array, shape) -> jax.Array:
    """Uniform action in [-1, 1] (warm-up exploration)."""
    return jax.random.uniform(key, shape, minval=-1.0, maxval=1.0)


def critic_values(critic_params: Params, obs: jax.Array, action: jax.Array, cfg: TD3Config) -> jax.Array:
    """Q values of every critic, shape (num_critics, *obs.shape[:-1])."""
    apply = Critic(cfg.hidden, cfg.critic_layernorm).apply
    return jax.vmap(apply, in_axes=(0, None, None))(critic_params, obs, action)


def target_policy_action(key, target_actor_params: Params, next_obs: jax.Array, cfg: TD3Config, hp: TD3Hparams):
    """Target-policy action for the bootstrap; the twin critic adds clipped
    Gaussian smoothing noise (TD3), the single critic uses it as is."""
    action = policy(target_actor_params, next_obs, cfg)
    if cfg.critic == "single":
        return action
    noise = hp.policy_noise * jax.random.normal(key, action.shape, action.dtype)  # float32 under 64-bit JAX too
    return jnp.clip(action + jnp.clip(noise, -hp.noise_clip, hp.noise_clip), -1.0, 1.0)


def td_target(state: TD3State, batch: Batch, key, cfg: TD3Config, hp: TD3Hparams, terminal: bool = False
              ) -> jax.Array:
    """y = reward_scale * r + discount * (1 - done) * min_k Q_target_k(s', a'), shape (B,).
    With one critic the min is that critic's value. ``terminal`` (static): the caller guarantees
    done == 1 for the whole batch, so y = reward_scale * r, the same value, without evaluating the
    target networks (GRL's single-step jumps: a third of an update's forward passes)."""
    if terminal:
        return jax.lax.stop_gradient(hp.reward_scale * batch["reward"])
    next_action = target_policy_action(key, state.target_actor_params, batch["next_obs"], cfg, hp)
    next_q = critic_values(state.target_critic_params, batch["next_obs"], next_action, cfg).min(axis=0)
    y = hp.reward_scale * batch["reward"] + hp.discount * (1.0 - batch["done"]) * next_q
    return jax.lax.stop_gradient(y)


def _critic_loss(critic_params, batch, y, cfg):
    """Sum over critics of the MSE to the shared target (plain MSE if single)."""
    q = critic_values(critic_params, batch["obs"], batch["action"], cfg)
    return jnp.sum(jnp.mean((q - y) ** 2, axis=-1)), q


def _actor_loss(actor_params, critic_params, obs, cfg, demo=None, bc_weight=0.0):
    """-mean Q_1(s, pi(s)); only the first critic drives the actor.

    With ``demo`` (obs, action), TD3+BC's behaviour cloning (Fujimoto & Gu, 2021) is added:
    bc_weight * mean|Q_1| * mean_ij (pi(s_i)_j - a_ij)^2, the Q scale held constant (no gradient),
    so that the weight does not depend on the reward's scale (TD3+BC's alpha = 2.5 is
    bc_weight = 0.4); bc_weight = 0 leaves the loss at -mean Q_1."""
    first_critic = jax.tree.map(lambda p: p[0], critic_params)
    q = Critic(cfg.hidden, cfg.critic_layernorm).apply(first_critic, obs, policy(actor_params, obs, cfg))
    if demo is None:
        return -jnp.mean(q)
    gap = jnp.mean((policy(actor_params, demo["obs"], cfg) - demo["action"]) ** 2)
    return -jnp.mean(q) + bc_weight * jax.lax.stop_gradient(jnp.mean(jnp.abs(q))) * gap


def _soft_update(target, online, tau):
    return jax.tree.map(lambda t, o: t + tau * (o - t), target, online)


def _delayed_update(state: TD3State, obs, cfg: TD3Config, hp: TD3Hparams, demo=None) -> TD3State:
    """Actor step against the (already updated) critic, then Polyak-average
    both target networks towards the online ones."""
    actor_loss, grads = jax.value_and_grad(_actor_loss)(state.actor_params, state.critic_params, obs, cfg,
                                                        demo, hp.bc_weight)
    actor_params, actor_opt_state = _descend(
        _actor_optimizer(), grads, state.actor_opt_state, state.actor_params,
        hp.actor_lr * learning_rate_scale(state.step, hp)
    )
    return state.replace(
        actor_params=actor_params,
        actor_opt_state=actor_opt_state,
        target_actor_params=_soft_update(state.target_actor_params, actor_params, hp.tau),
        target_critic_params=_soft_update(state.target_critic_params, state.critic_params, hp.tau),
        last_actor_loss=actor_loss.astype(state.last_actor_loss.dtype),
    )


def update(state: TD3State, batch: Batch, key, cfg: TD3Config, hp: TD3Hparams, demo: Batch | None = None,
           terminal: bool = False) -> tuple[TD3State, dict]:
    """One critic gradient step; on every ``policy_delay``-th call also the
    actor step and soft target updates.

    batch: obs (B, obs_dim), action (B, act_dim), reward (B,), next_obs (B, obs_dim), done (B,).
    key: only used for the twin critic's target smoothing noise.
    demo: an optional behaviour-cloning batch, obs (D, obs_dim) and action (D, act_dim), for the
    actor step (``_actor_loss``); None is plain TD3.
    terminal (static): every transition of ``batch`` has done == 1 (``td_target``); the update is
    the same, without the bootstrap's forward passes.
    metrics: critic_loss (before the step), actor_loss (most recent actor
    update, NaN before the first), q_mean (mean Q_1 on the batch before the step).
    """
    y = td_target(state, batch, key, cfg, hp, terminal)
    (critic_loss, q), grads = jax.value_and_grad(_critic_loss, has_aux=True)(state.critic_params, batch, y, cfg)
    critic_params, critic_opt_state = _descend(
        _critic_optimizer(cfg), grads, state.critic_opt_state, state.critic_params,
        hp.critic_lr * learning_rate_scale(state.step, hp)
    )
    state = state.replace(critic_params=critic_params, critic_opt_state=critic_opt_state)
    state = jax.lax.cond(
        (state.step + 1) % cfg.policy_delay == 0,
        lambda s: _delayed_update(s, batch["obs"], cfg, hp, demo),
        lambda s: s,
        state,
    )
    state = state.replace(step=state.step + 1)
    metrics = {"critic_loss": critic_loss, "actor_loss": state.last_actor_loss, "q_mean": jnp.mean(q[0])}
    return state, metrics
