"""TD3 agent tests: losses and optimiser steps against a float64 numpy
re-implementation on tiny networks, policy delay, target computations,
output bounds, vmap over seeds/hparams, and config validation."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jumpjax.agents import td3
from jumpjax.grl.experiment import init_compile_options

pytestmark = pytest.mark.cpu_seconds(65)  # scheduling only (conftest.py)

HIDDEN = 4
BATCH = 16
ADAM_B1, ADAM_B2, ADAM_EPS = 0.9, 0.999, 1e-8
SINGLE = td3.TD3Config(hidden=HIDDEN, critic="single")
TWIN = td3.TD3Config(hidden=HIDDEN, critic="twin")

# Compiling (rather than dispatching op by op) and caching keeps the file fast on CPU.
OBS_DIM, ACT_DIM = 6, 5  # the GRL task's sizes: (c0, c_tg) -> 5 numbers

# Compiling (rather than dispatching op by op) and caching keeps the file fast on CPU; the
# TD3Config is a static argument, like every static config section.
update = jax.jit(td3.update, static_argnums=3)
td_target = jax.jit(td3.td_target, static_argnums=3)
# compiled as the trainer compiles its initial state (LLVM -O1 on the CPU: the same bits, 4-6x faster to compile)
_init = jax.jit(td3.init, static_argnums=(1, 2, 3), compiler_options=init_compile_options(jax.default_backend()))


@functools.cache
def fresh_state(cfg, seed):
    """Initial state for SINGLE or TWIN (policy_delay does not affect init)."""
    return _init(jax.random.key(seed), cfg, OBS_DIM, ACT_DIM)


def random_obs(seed, n):
    return jnp.asarray(np.random.default_rng(seed).normal(size=(n, 6)), jnp.float32)


def same(a, b):
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def test_init_actor_is_the_agents_fresh_actor():
    """td3.init_actor (an untrained policy, without the critics' compile) gives init's actor, leaf
    by leaf, from the same key; another key gives other weights."""
    for cfg in (SINGLE, TWIN):
        assert same(td3.init_actor(jax.random.key(3), cfg, OBS_DIM, ACT_DIM), fresh_state(cfg, 3).actor_params)
    assert not same(td3.init_actor(jax.random.key(4), SINGLE, OBS_DIM, ACT_DIM), fresh_state(SINGLE, 3).actor_params)


def make_batch(seed, batch_size=BATCH, done=None):
    rng = np.random.default_rng(seed)
    if done is None:  # mix terminal and non-terminal so the bootstrap term is exercised
        done = np.arange(batch_size) % 2
    batch = {
        "obs": rng.normal(size=(batch_size, 6)),
        "action": rng.uniform(-1.0, 1.0, size=(batch_size, 5)),
        "reward": rng.normal(size=batch_size),
        "next_obs": rng.normal(size=(batch_size, 6)),
        "done": np.broadcast_to(done, (batch_size,)),
    }
    return {k: jnp.asarray(v, jnp.float32) for k, v in batch.items()}


# ---------- float64 numpy reference ----------


def np_layers(params):
    """[(W, b)] float64 for the four Dense layers of one network."""
    p = params["params"]
    return [
        (np.asarray(p[f"Dense_{i}"]["kernel"], np.float64), np.asarray(p[f"Dense_{i}"]["bias"], np.float64))
        for i in range(4)
    ]


def critic_layers(critic_params, k):
    return np_layers(jax.tree.map(lambda x: x[k], critic_params))


def np_forward(layers, x):
    """Activations [input, h1, h2, h3, linear output] of the ReLU MLP."""
    acts = [np.asarray(x, np.float64)]
    for i, (w, b) in enumerate(layers):
        z = acts[-1] @ w + b
        acts.append(np.maximum(z, 0.0) if i < 3 else z)
    return acts


def np_backward(layers, acts, d_out):
    """Gradients [(dW, db)] and d_input, given d loss / d linear output."""
    grads, d = [], d_out
    for i in reversed(range(4)):
        w, _ = layers[i]
        if i < 3:
            d = d * (acts[i + 1] > 0)
        grads.append((acts[i].T @ d, d.sum(axis=0)))
        d = d @ w.T
    return grads[::-1], d


def np_actor(layers, obs):
    return np.tanh(np_forward(layers, obs)[-1])


def np_q(layers, obs, action):
    return np_forward(layers, np.concatenate([obs, action], axis=-1))[-1][:, 0]


def np_first_adam_step(layers, grads, lr):
    """Adam step 1 from zero moments: theta - lr * m_hat / (sqrt(v_hat) + eps)."""
    out = []
    for (w, b), (gw, gb) in zip(layers, grads):
        new = []
        for theta, g in ((w, gw), (b, gb)):
            m_hat = (1 - ADAM_B1) * g / (1 - ADAM_B1)
            v_hat = (1 - ADAM_B2) * g**2 / (1 - ADAM_B2)
            new.append(theta - lr * m_hat / (np.sqrt(v_hat) + ADAM_EPS))
        out.append(tuple(new))
    return out


def assert_layers_close(params, expected, atol=1e-6):
    for (w, b), (ew, eb) in zip(np_layers(params), expected):
        np.testing.assert_allclose(w, ew, rtol=0, atol=atol)
        np.testing.assert_allclose(b, eb, rtol=0, atol=atol)


def np_batch(batch):
    return {k: np.asarray(v, np.float64) for k, v in batch.items()}


# ---------- networks ----------


def test_param_shapes_follow_reference_architecture():
    state = jax.eval_shape(lambda k: td3.init(k, td3.TD3Config(critic="twin"), OBS_DIM, ACT_DIM), jax.random.key(0))  # L = 256
    actor = state.actor_params["params"]
    assert [actor[f"Dense_{i}"]["kernel"].shape for i in range(4)] == [(6, 256), (256, 512), (512, 256), (256, 5)]
    critic = state.critic_params["params"]
    assert [critic[f"Dense_{i}"]["kernel"].shape for i in range(4)] == [
        (2, 11, 256), (2, 256, 512), (2, 512, 256), (2, 256, 1)
    ]
    single = jax.eval_shape(lambda k: td3.init(k, td3.TD3Config(hidden=128), OBS_DIM, ACT_DIM), jax.random.key(0))
    assert single.critic_params["params"]["Dense_0"]["kernel"].shape == (1, 11, 128)


def test_actor_output_is_tanh_bounded():
    state = fresh_state(SINGLE, 0)
    big_params = jax.tree.map(lambda p: 50.0 * p, state.actor_params)
    obs = 100.0 * random_obs(1, 64)
    action = td3.policy(big_params, obs, SINGLE)
    assert action.shape == (64, 5)
    assert float(jnp.max(jnp.abs(action))) <= 1.0
    assert float(jnp.max(jnp.abs(action))) > 0.99  # saturated, i.e. the pre-activation was large
    np.testing.assert_allclose(action, np_actor(np_layers(big_params), np.asarray(obs)), rtol=0, atol=1e-5)


def test_critic_values_shape_and_independent_twins():
    state = fresh_state(TWIN, 0)
    batch = make_batch(1)
    q = td3.critic_values(state.critic_params, batch["obs"], batch["action"], TWIN)
    assert q.shape == (2, BATCH)
    for k in range(2):
        expected = np_q(critic_layers(state.critic_params, k), np.asarray(batch["obs"]), np.asarray(batch["action"]))
        np.testing.assert_allclose(q[k], expected, rtol=0, atol=1e-6)
    assert not np.allclose(q[0], q[1])  # two independently initialised networks


# ---------- hand-computed losses and steps ----------


def test_single_critic_loss_and_adam_step_match_numpy():
    hp = td3.TD3Hparams(critic_lr=1e-3, discount=0.9)
    state = fresh_state(SINGLE, 0)
    batch = make_batch(1)
    new_state, metrics = update(state, batch, jax.random.key(2), SINGLE, hp)

    b = np_batch(batch)
    critic = critic_layers(state.critic_params, 0)
    next_action = np_actor(np_layers(state.target_actor_params), b["next_obs"])
    y = b["reward"] + 0.9 * (1 - b["done"]) * np_q(critic_layers(state.target_critic_params, 0), b["next_obs"], next_action)
    acts = np_forward(critic, np.concatenate([b["obs"], b["action"]], axis=-1))
    q = acts[-1][:, 0]
    np.testing.assert_allclose(metrics["critic_loss"], np.mean((q - y) ** 2), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(metrics["q_mean"], q.mean(), rtol=0, atol=1e-6)

    grads, _ = np_backward(critic, acts, (2.0 * (q - y) / BATCH)[:, None])
    assert any(np.any(gw != 0) for gw, _ in grads)
    expected = np_first_adam_step(critic, grads, lr=1e-3)
    assert_layers_close(jax.tree.map(lambda p: p[0], new_state.critic_params), expected)


def test_single_step_episodes_regress_onto_reward():
    batch = make_batch(1, done=1.0)
    y = td_target(fresh_state(SINGLE, 0), batch, jax.random.key(2), SINGLE, td3.TD3Hparams(discount=0.99))
    np.testing.assert_array_equal(y, batch["reward"])


@pytest.mark.parametrize("cfg", [SINGLE, TWIN], ids=["single", "twin"])
def test_terminal_update_is_the_bootstrapped_update_of_an_all_done_batch(cfg):
    """``terminal=True`` (GRL's trainer: every jump ends its episode) skips the target networks, so
    it must give the same state as the full target on a batch with done == 1, over two updates (the
    second runs the delayed actor step and the soft updates): the same target y bit for bit, and
    the same parameters up to the round-off of a differently fused gradient (about 1e-9 here)."""
    hp = td3.TD3Hparams(actor_lr=1e-2, critic_lr=1e-2, tau=0.5, reward_scale=0.5)
    batch = make_batch(1, done=1.0)
    terminal = jax.jit(functools.partial(td3.update, terminal=True), static_argnums=3)
    full, fast = fresh_state(cfg, 0), fresh_state(cfg, 0)
    for i in range(2):
        full, full_metrics = update(full, batch, jax.random.key(i), cfg, hp)
        fast, fast_metrics = terminal(fast, batch, jax.random.key(i), cfg, hp)
        for a, b in zip(jax.tree.leaves((full, full_metrics)), jax.tree.leaves((fast, fast_metrics)), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-8)
    y = jax.jit(functools.partial(td3.td_target, terminal=True), static_argnums=3)(
        full, batch, jax.random.key(0), cfg, hp)
    np.testing.assert_array_equal(y, np.float32(0.5) * batch["reward"])
    # the target networks are not read: poisoning them changes nothing
    poisoned = full.replace(target_critic_params=jax.tree.map(lambda p: p * np.nan, full.target_critic_params))
    assert same(terminal(poisoned, batch, jax.random.key(5), cfg, hp)[0].critic_params,
                terminal(full, batch, jax.random.key(5), cfg, hp)[0].critic_params)


def test_actor_loss_adam_step_and_soft_update_match_numpy():
    cfg = dataclasses.replace(SINGLE, policy_delay=1)
    hp = td3.TD3Hparams(actor_lr=1e-3, critic_lr=1e-3, tau=0.1)
    state = fresh_state(SINGLE, 3)
    batch = make_batch(4, done=1.0)
    new_state, metrics = update(state, batch, jax.random.key(5), cfg, hp)

    b = np_batch(batch)
    # Critic step (done = 1 everywhere, so y = r).
    critic = critic_layers(state.critic_params, 0)
    acts = np_forward(critic, np.concatenate([b["obs"], b["action"]], axis=-1))
    critic_grads, _ = np_backward(critic, acts, (2.0 * (acts[-1][:, 0] - b["reward"]) / BATCH)[:, None])
    new_critic = np_first_adam_step(critic, critic_grads, lr=1e-3)
    assert_layers_close(jax.tree.map(lambda p: p[0], new_state.critic_params), new_critic)

    # Actor step against the updated critic: loss = -mean Q(s, tanh(f(s))).
    actor = np_layers(state.actor_params)
    actor_acts = np_forward(actor, b["obs"])
    action = np.tanh(actor_acts[-1])
    q_acts = np_forward(new_critic, np.concatenate([b["obs"], action], axis=-1))
    np.testing.assert_allclose(metrics["actor_loss"], -q_acts[-1].mean(), rtol=1e-6, atol=1e-6)
    _, d_input = np_backward(new_critic, q_acts, np.full((BATCH, 1), -1.0 / BATCH))
    actor_grads, _ = np_backward(actor, actor_acts, d_input[:, 6:] * (1 - action**2))
    assert any(np.any(gw != 0) for gw, _ in actor_grads)
    new_actor = np_first_adam_step(actor, actor_grads, lr=1e-3)
    assert_layers_close(new_state.actor_params, new_actor)

    # Targets start equal to the online nets and move by tau * (online - target).
    soft = lambda old, new: [(w + 0.1 * (nw - w), c + 0.1 * (nc - c)) for (w, c), (nw, nc) in zip(old, new)]
    assert_layers_close(new_state.target_actor_params, soft(actor, new_actor))
    assert_layers_close(jax.tree.map(lambda p: p[0], new_state.target_critic_params), soft(critic, new_critic))


def test_behaviour_cloning_term_and_its_actor_step_match_numpy():
    """With demonstrations, the actor loss is TD3+BC's: -mean Q + w mean|Q| mean (pi(s_d) - a_d)^2,
    mean|Q| held constant; its Adam step is the numpy gradient of both terms. The critic step is
    the plain one (the demonstrations are for the actor only)."""
    cfg = dataclasses.replace(SINGLE, policy_delay=1)
    hp = td3.TD3Hparams(actor_lr=1e-3, critic_lr=1e-3, bc_weight=0.7)
    state = fresh_state(SINGLE, 3)
    batch = make_batch(4, done=1.0)
    rng = np.random.default_rng(8)
    demo = dict(obs=jnp.asarray(rng.normal(size=(8, 6)), jnp.float32),
                action=jnp.asarray(rng.uniform(-1, 1, size=(8, 5)), jnp.float32))
    new_state, metrics = update(state, batch, jax.random.key(5), cfg, hp, demo)
    plain_state, _ = update(state, batch, jax.random.key(5), cfg, hp)
    assert same(new_state.critic_params, plain_state.critic_params)

    b, d = np_batch(batch), np_batch(demo)
    new_critic = np_layers(jax.tree.map(lambda p: p[0], new_state.critic_params))
    actor = np_layers(state.actor_params)
    actor_acts = np_forward(actor, b["obs"])
    action = np.tanh(actor_acts[-1])
    q_acts = np_forward(new_critic, np.concatenate([b["obs"], action], axis=-1))
    q = q_acts[-1][:, 0]
    demo_acts = np_forward(actor, d["obs"])
    demo_action = np.tanh(demo_acts[-1])
    scale = 0.7 * np.abs(q).mean()
    expected_loss = -q.mean() + scale * np.mean((demo_action - d["action"]) ** 2)
    np.testing.assert_allclose(metrics["actor_loss"], expected_loss, rtol=1e-5, atol=1e-6)
    _, d_input = np_backward(new_critic, q_acts, np.full((BATCH, 1), -1.0 / BATCH))
    q_grads, _ = np_backward(actor, actor_acts, d_input[:, 6:] * (1 - action**2))
    d_demo = scale * 2.0 * (demo_action - d["action"]) / demo_action.size
    bc_grads, _ = np_backward(actor, demo_acts, d_demo * (1 - demo_action**2))
    grads = [(qw + bw, qb + bb) for (qw, qb), (bw, bb) in zip(q_grads, bc_grads)]
    assert_layers_close(new_state.actor_params, np_first_adam_step(actor, grads, lr=1e-3))
    # and the cloning term moved the actor: it is not the plain step
    assert not same(new_state.actor_params, plain_state.actor_params)


def test_zero_behaviour_cloning_weight_is_the_plain_actor_step():
    cfg = dataclasses.replace(SINGLE, policy_delay=1)
    hp = td3.TD3Hparams(actor_lr=1e-3, critic_lr=1e-3)
    state, batch = fresh_state(SINGLE, 3), make_batch(4, done=1.0)
    demo = dict(obs=random_obs(9, 8), action=jnp.full((8, 5), 0.5, jnp.float32))
    cloned, _ = update(state, batch, jax.random.key(5), cfg, hp, demo)
    plain, _ = update(state, batch, jax.random.key(5), cfg, hp)
    for a, b in zip(jax.tree.leaves(cloned.actor_params), jax.tree.leaves(plain.actor_params)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-7)


# ---------- policy delay ----------


def test_policy_delay_updates_actor_and_targets_every_second_step():
    hp = td3.TD3Hparams(actor_lr=1e-2, critic_lr=1e-2, tau=0.5)  # large moves, small float32 error
    state0 = fresh_state(SINGLE, 0)
    batch = make_batch(1)

    state1, metrics1 = update(state0, batch, jax.random.key(2), SINGLE, hp)
    assert int(state1.step) == 1
    assert not same(state1.critic_params, state0.critic_params)
    assert same(state1.actor_params, state0.actor_params)
    assert same(state1.target_actor_params, state0.target_actor_params)
    assert same(state1.target_critic_params, state0.target_critic_params)
    assert np.isnan(metrics1["actor_loss"])

    state2, metrics2 = update(state1, batch, jax.random.key(3), SINGLE, hp)
    assert int(state2.step) == 2
    assert not same(state2.actor_params, state1.actor_params)
    assert np.isfinite(metrics2["actor_loss"])
    for target, old_target, online in (
        (state2.target_actor_params, state1.target_actor_params, state2.actor_params),
        (state2.target_critic_params, state1.target_critic_params, state2.critic_params),
    ):
        for t, t_old, o in zip(jax.tree.leaves(target), jax.tree.leaves(old_target), jax.tree.leaves(online)):
            np.testing.assert_allclose(t - t_old, 0.5 * (o - t_old), rtol=0, atol=1e-6)
        assert not same(target, old_target)

    state3, metrics3 = update(state2, batch, jax.random.key(4), SINGLE, hp)
    assert same(state3.actor_params, state2.actor_params)
    assert metrics3["actor_loss"] == metrics2["actor_loss"]  # reports the last actor update


# ---------- single vs twin targets ----------


def test_twin_target_is_min_of_two_target_critics_and_loss_sums_both():
    hp = td3.TD3Hparams(policy_noise=0.0, discount=0.9)  # no smoothing: target is deterministic
    state = fresh_state(TWIN, 7)
    batch = make_batch(8, batch_size=32)
    b = np_batch(batch)
    next_action = np_actor(np_layers(state.target_actor_params), b["next_obs"])
    target_q = lambda s, k: np_q(critic_layers(s.target_critic_params, k), b["next_obs"], next_action)

    # Shift target critic 2 so that neither target critic is below the other everywhere.
    offset = np.median(target_q(state, 0) - target_q(state, 1))
    shifted = jax.tree.map(lambda x: x, state.target_critic_params)
    shifted["params"]["Dense_3"]["bias"] = shifted["params"]["Dense_3"]["bias"].at[1].add(np.float32(offset))
    state = state.replace(target_critic_params=shifted)
    q1, q2 = target_q(state, 0), target_q(state, 1)
    assert np.any(q1 < q2) and np.any(q2 < q1)

    expected_y = b["reward"] + 0.9 * (1 - b["done"]) * np.minimum(q1, q2)
    y = td_target(state, batch, jax.random.key(9), TWIN, hp)
    np.testing.assert_allclose(y, expected_y, rtol=0, atol=1e-6)

    _, metrics = update(state, batch, jax.random.key(9), TWIN, hp)
    online = [np_q(critic_layers(state.critic_params, k), b["obs"], b["action"]) for k in range(2)]
    expected_loss = sum(np.mean((q - expected_y) ** 2) for q in online)
    np.testing.assert_allclose(metrics["critic_loss"], expected_loss, rtol=1e-6, atol=1e-6)


def constant_actor(params, pre_tanh):
    """Copy of ``params`` whose pre-tanh output is the constant ``pre_tanh``."""
    last = params["params"]["Dense_3"]
    last = {"kernel": jnp.zeros_like(last["kernel"]), "bias": jnp.full_like(last["bias"], pre_tanh)}
    return {"params": {**params["params"], "Dense_3": last}}


def test_twin_target_smoothing_noise_is_clipped():
    actor = fresh_state(TWIN, 0).target_actor_params
    next_obs = random_obs(1, 2000)
    key = jax.random.key(2)
    smoothed = lambda params, **hp: td3.target_policy_action(key, params, next_obs, TWIN, td3.TD3Hparams(**hp))

    wide = smoothed(constant_actor(actor, 0.0), policy_noise=10.0, noise_clip=0.5)  # pi(s') = 0
    assert float(jnp.max(jnp.abs(wide))) <= 0.5
    assert float(jnp.mean(jnp.abs(wide) == 0.5)) > 0.9

    unclipped = smoothed(constant_actor(actor, 0.0), policy_noise=0.2, noise_clip=100.0)
    np.testing.assert_allclose(jnp.std(unclipped), 0.2, atol=0.01)

    pushed = smoothed(constant_actor(actor, 20.0), policy_noise=10.0, noise_clip=0.5)  # pi(s') = 1
    assert float(jnp.max(pushed)) <= 1.0 and float(jnp.min(pushed)) >= 0.5 - 1e-6


def test_single_critic_target_has_no_smoothing_noise():
    actor = fresh_state(SINGLE, 0).target_actor_params
    next_obs = random_obs(1, 32)
    action = td3.target_policy_action(jax.random.key(2), actor, next_obs, SINGLE, td3.TD3Hparams(policy_noise=10.0))
    np.testing.assert_array_equal(action, td3.policy(actor, next_obs, SINGLE))


def test_twin_critic_gradients_are_clipped_to_global_norm():
    batch = make_batch(1)
    batch["reward"] = 1e4 * batch["reward"]  # gradients far above norm 5

    def first_moment_norm(cfg):
        """(1 - b1) * ||gradient after clipping|| after one step."""
        new_state, _ = update(fresh_state(cfg, 0), batch, jax.random.key(2), cfg, td3.TD3Hparams(policy_noise=0.0))
        is_adam = lambda x: isinstance(x, optax.ScaleByAdamState)
        (adam,) = [s for s in jax.tree.leaves(new_state.critic_opt_state, is_leaf=is_adam) if is_adam(s)]
        return float(np.sqrt(sum(np.sum(np.square(m)) for m in jax.tree.leaves(adam.mu))))

    np.testing.assert_allclose(first_moment_norm(TWIN), 0.1 * 5.0, rtol=1e-5)
    assert first_moment_norm(SINGLE) > 10.0


# ---------- exploration ----------


def test_explore_and_random_actions_stay_in_bounds():
    actor = fresh_state(SINGLE, 0).actor_params
    obs = random_obs(1, 2000)
    mean_action = td3.policy(actor, obs, SINGLE)

    noisy = td3.explore_action(jax.random.key(2), actor, obs, 0.4, SINGLE)
    assert noisy.shape == (2000, 5)
    assert float(jnp.max(jnp.abs(noisy))) <= 1.0
    assert float(jnp.mean(jnp.abs(noisy) == 1.0)) > 0.0  # clipping was needed
    small = td3.explore_action(jax.random.key(2), actor, obs, 0.05, SINGLE) - mean_action
    np.testing.assert_allclose(jnp.std(small), 0.05, atol=0.005)
    np.testing.assert_allclose(jnp.mean(small), 0.0, atol=0.005)

    uniform = td3.random_action(jax.random.key(3), (2000, 5))
    assert uniform.shape == (2000, 5)
    assert float(jnp.min(uniform)) >= -1.0 and float(jnp.max(uniform)) <= 1.0
    np.testing.assert_allclose(jnp.mean(uniform), 0.0, atol=0.02)
    np.testing.assert_allclose(jnp.var(uniform), 1 / 3, atol=0.02)


# ---------- vmap over seeds and sweeps ----------


def test_vmap_over_seeds_and_hparams_matches_separate_runs():
    sweep = [td3.TD3Hparams(), td3.TD3Hparams(actor_lr=1e-2, critic_lr=3e-3, tau=0.05, policy_noise=0.3)]
    seeds = [0, 1]
    batches = [make_batch(10), make_batch(11)]
    step_keys = [jax.random.key(20), jax.random.key(21)]
    stack = lambda trees: jax.tree.map(lambda *xs: jnp.stack(xs), *trees)

    def init_and_train(seed, batch, key, hp):
        """Two updates in a scan, as a trainer would; the second includes the actor step."""
        train_step = lambda state, k: td3.update(state, batch, k, TWIN, hp)
        return jax.lax.scan(train_step, td3.init(jax.random.key(seed), TWIN, OBS_DIM, ACT_DIM), jax.random.split(key, 2))

    vmapped_state, vmapped_metrics = jax.jit(jax.vmap(init_and_train))(
        jnp.array(seeds), stack(batches), stack(step_keys), stack(sweep)
    )

    for i in range(2):
        state = fresh_state(TWIN, seeds[i])
        metrics = []
        for k in jax.random.split(step_keys[i], 2):
            state, step_metrics = update(state, batches[i], k, TWIN, sweep[i])
            metrics.append(step_metrics)
        expected = jax.tree.leaves((state, stack(metrics)))
        for x, y in zip(jax.tree.leaves((vmapped_state, vmapped_metrics)), expected, strict=True):
            np.testing.assert_allclose(x[i], y, rtol=1e-5, atol=1e-6)
    kernels = vmapped_state.actor_params["params"]["Dense_0"]["kernel"]
    assert not np.allclose(kernels[0], kernels[1])


# ---------- config validation ----------


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"critic": "triple"}, "critic"),
        ({"hidden": 0}, "hidden"),
        ({"hidden": 2.5}, "hidden"),
        ({"batch_size": -1}, "batch_size"),
        ({"policy_delay": 0}, "policy_delay"),
        ({"policy_delay": True}, "policy_delay"),
        ({"twin_grad_clip": 0.0}, "twin_grad_clip"),
        ({"twin_grad_clip": "5"}, "twin_grad_clip"),
    ],
)
def test_invalid_config_raises(kwargs, message):
    with pytest.raises(ValueError, match=message):
        td3.TD3Config(**kwargs)


def test_valid_config_is_static_and_hashable():
    cfg = td3.TD3Config(hidden=128, critic="twin", twin_grad_clip=None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.hidden = 64
    assert hash(cfg) == hash(td3.TD3Config(hidden=128, critic="twin", twin_grad_clip=None))
    assert cfg != td3.TD3Config(hidden=128, critic="single")
