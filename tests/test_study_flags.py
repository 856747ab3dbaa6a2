"""The accuracy study's flags (issue 12) change what they name and nothing else: LayerNorm in the
critic (off: today's critic, bit for bit) and the decaying exploration noise (off: today's
constant std, bit for bit), each checked against a recomputation written out here."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jumpjax.agents import td3
from jumpjax.grl.experiment import init_compile_options
from jumpjax.grl import trainer
from jumpjax.runs.run_config import apply_overrides, from_dict, make_config, to_dict

pytestmark = pytest.mark.cpu_seconds(40)  # scheduling only (conftest.py)

OBS_DIM, ACT_DIM, HIDDEN, BATCH = 6, 5, 4, 16
PLAIN = td3.TD3Config(hidden=HIDDEN)
NORMED = td3.TD3Config(hidden=HIDDEN, critic_layernorm=True)


def _batch(seed):
    rng = np.random.default_rng(seed)
    batch = dict(obs=rng.normal(size=(BATCH, OBS_DIM)), action=rng.uniform(-1, 1, (BATCH, ACT_DIM)),
                 reward=rng.normal(size=BATCH), next_obs=rng.normal(size=(BATCH, OBS_DIM)), done=np.ones(BATCH))
    return {k: jnp.asarray(v, jnp.float32) for k, v in batch.items()}


def _dense_layers(params):
    p = params["params"]
    return [(p[f"Dense_{i}"]["kernel"], p[f"Dense_{i}"]["bias"]) for i in range(4)]


def reference_q(params, obs, action):
    """Today's critic written out: 4 Dense layers, ReLU after the first three (jnp, float32)."""
    x = jnp.concatenate([obs, action], axis=-1)
    for i, (w, b) in enumerate(_dense_layers(params)):
        x = x @ w + b
        x = jnp.maximum(x, 0.0) if i < 3 else x
    return x[..., 0]


def numpy_layernorm_q(params, obs, action, eps=1e-6):
    """The LayerNorm critic in float64 numpy: Dense -> (x - mean) / sqrt(var + eps) * scale + bias -> ReLU."""
    p = jax.tree.map(lambda a: np.asarray(a, np.float64), params)["params"]
    x = np.concatenate([np.asarray(obs, np.float64), np.asarray(action, np.float64)], axis=-1)
    for i in range(4):
        x = x @ p[f"Dense_{i}"]["kernel"] + p[f"Dense_{i}"]["bias"]
        if i < 3:
            ln = p[f"LayerNorm_{i}"]
            x = (x - x.mean(-1, keepdims=True)) / np.sqrt(x.var(-1, keepdims=True) + eps) * ln["scale"] + ln["bias"]
            x = np.maximum(x, 0.0)
    return x[..., 0]


def first(tree):
    return jax.tree.map(lambda a: a[0], tree)


@jax.jit
def reference_critic_step(state, batch, lr, discount):
    """Today's single-critic TD3 step written out: y = r + discount (1 - done) Q'(s', pi'(s')),
    MSE, Adam direction, p - lr d (step 0: no actor update)."""
    critic, target = first(state.critic_params), first(state.target_critic_params)
    next_action = td3.Actor(HIDDEN, ACT_DIM).apply(state.target_actor_params, batch["next_obs"])
    y = batch["reward"] + discount * (1.0 - batch["done"]) * reference_q(target, batch["next_obs"], next_action)
    loss = lambda c: jnp.mean((reference_q(c, batch["obs"], batch["action"]) - y) ** 2)
    grads = jax.grad(loss)(critic)
    direction, _ = optax.scale_by_adam().update(grads, optax.scale_by_adam().init(critic), critic)
    return jax.tree.map(lambda p, d: p - lr * d, critic, direction)


# compiled as the trainer compiles its initial state (LLVM -O1 on the CPU: the same bits, 4-6x faster to compile)
_init = jax.jit(td3.init, static_argnums=(1, 2, 3), compiler_options=init_compile_options(jax.default_backend()))
_values = jax.jit(td3.critic_values, static_argnums=3)
_update = jax.jit(td3.update, static_argnums=3)


def test_layernorm_off_is_todays_critic_bit_for_bit():
    """Default config: the critic's parameters are the 4 Dense layers only, its values equal the
    written-out reference critic exactly, and one update step equals the written-out step."""
    assert td3.TD3Config().critic_layernorm is False
    state = _init(jax.random.key(0), PLAIN, OBS_DIM, ACT_DIM)
    assert sorted(first(state.critic_params)["params"]) == [f"Dense_{i}" for i in range(4)]
    batch = _batch(1)
    q = _values(state.critic_params, batch["obs"], batch["action"], PLAIN)
    np.testing.assert_array_equal(q[0], jax.jit(reference_q)(first(state.critic_params), batch["obs"], batch["action"]))
    hp = td3.TD3Hparams(critic_lr=1e-2)  # large enough that every parameter moves
    batch = dict(batch, done=jnp.asarray(np.arange(BATCH) % 2, jnp.float32))  # the bootstrap term too
    new, _ = _update(state, batch, jax.random.key(2), PLAIN, hp)
    expected = reference_critic_step(state, batch, jnp.float32(1e-2), jnp.float32(0.99))
    # the two programs fuse differently, so the step agrees to float32 round-off (seen: 1 ulp)
    for a, b in zip(jax.tree.leaves(first(new.critic_params)), jax.tree.leaves(expected), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-8)
    assert not np.allclose(first(new.critic_params)["params"]["Dense_0"]["kernel"],
                           first(state.critic_params)["params"]["Dense_0"]["kernel"])


def test_layernorm_on_normalises_the_critic_only():
    """LayerNorm adds scale/bias after each hidden layer of the critic: the Dense weights, the actor
    and its targets start the same as without it; the values follow the written-out LayerNorm MLP."""
    key = jax.random.key(3)
    plain, normed = _init(key, PLAIN, OBS_DIM, ACT_DIM), _init(key, NORMED, OBS_DIM, ACT_DIM)
    p = first(normed.critic_params)["params"]
    assert sorted(p) == [f"Dense_{i}" for i in range(4)] + [f"LayerNorm_{i}" for i in range(3)]
    for i, width in enumerate((HIDDEN, 2 * HIDDEN, HIDDEN)):
        np.testing.assert_array_equal(p[f"LayerNorm_{i}"]["scale"], np.ones(width))
        np.testing.assert_array_equal(p[f"LayerNorm_{i}"]["bias"], np.zeros(width))
    for i in range(4):
        for leaf in ("kernel", "bias"):
            np.testing.assert_array_equal(p[f"Dense_{i}"][leaf], first(plain.critic_params)["params"][f"Dense_{i}"][leaf])
    for a, b in zip(jax.tree.leaves((plain.actor_params, plain.target_actor_params)),
                    jax.tree.leaves((normed.actor_params, normed.target_actor_params)), strict=True):
        np.testing.assert_array_equal(a, b)
    # perturbed LayerNorm parameters, so that scale and bias are exercised
    rng = np.random.default_rng(4)
    critic = jax.tree.map(lambda a: a + 0.3 * rng.normal(size=a.shape).astype(a.dtype), first(normed.critic_params))
    batch = _batch(5)
    q = _values(jax.tree.map(lambda a: a[None], critic), batch["obs"], batch["action"], NORMED)[0]
    np.testing.assert_allclose(q, numpy_layernorm_q(critic, batch["obs"], batch["action"]), rtol=1e-5, atol=1e-6)
    assert not np.allclose(q, jax.jit(reference_q)(critic, batch["obs"], batch["action"]), atol=1e-3)
    new, _ = _update(normed, batch, jax.random.key(6), NORMED, td3.TD3Hparams(critic_lr=1e-2))
    moved = first(new.critic_params)["params"]["LayerNorm_1"]["scale"]
    assert np.all(np.isfinite(moved)) and not np.array_equal(moved, np.ones(2 * HIDDEN))


def test_layernorm_is_a_config_field_and_checked():
    cfg = make_config("tiny", ["td3.critic_layernorm=true"])
    assert cfg.td3.critic_layernorm is True and make_config("tiny").td3.critic_layernorm is False
    with pytest.raises(ValueError, match="critic_layernorm must be a bool"):
        td3.TD3Config(critic_layernorm=1)
    with pytest.raises(ValueError, match="bad value for td3.critic_layernorm"):
        make_config("tiny", ["td3.critic_layernorm=maybe"])


def test_reward_scale_multiplies_the_reward_of_the_critic_target_only():
    """td3.reward_scale = s: one critic step equals the written-out step on rewards s * r, with the
    bootstrap term unscaled (half the batch not done); the default, 1, is the reference's step."""
    assert td3.TD3Hparams().reward_scale == 1.0
    state = _init(jax.random.key(0), PLAIN, OBS_DIM, ACT_DIM)
    batch = dict(_batch(7), done=jnp.asarray(np.arange(BATCH) % 2, jnp.float32))
    new, _ = _update(state, batch, jax.random.key(2), PLAIN, td3.TD3Hparams(critic_lr=1e-2, reward_scale=0.01))
    expected = reference_critic_step(state, dict(batch, reward=0.01 * batch["reward"]), jnp.float32(1e-2), jnp.float32(0.99))
    for a, b in zip(jax.tree.leaves(first(new.critic_params)), jax.tree.leaves(expected), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-8)
    # Adam's first step is about sign(gradient), so the rewards are of the critic's own scale here
    # (N(0, 1)), where scaling them flips some signs and the step moves elsewhere
    unscaled = reference_critic_step(state, batch, jnp.float32(1e-2), jnp.float32(0.99))
    assert not all(np.allclose(a, b) for a, b in zip(jax.tree.leaves(first(new.critic_params)), jax.tree.leaves(unscaled)))
    batch["reward"] = 300.0 + 500.0 * batch["reward"]  # the reference's scale of rewards
    y = td3.td_target(state, batch, jax.random.key(2), PLAIN, td3.TD3Hparams(reward_scale=0.01))
    y1 = td3.td_target(state, batch, jax.random.key(2), PLAIN, td3.TD3Hparams())
    np.testing.assert_allclose(y - y1, -0.99 * batch["reward"], rtol=1e-5, atol=1e-3)  # only r moved: (0.01 - 1) r


def expected_lr_scale(step, final, decay):
    """Linear from 1 at update 0 to ``final`` at update ``decay``, then constant; 1 without a decay."""
    return np.ones(np.shape(step)) if decay == 0 else 1.0 + (final - 1.0) * np.clip(np.asarray(step) / decay, 0.0, 1.0)


def test_learning_rate_schedule():
    step = jnp.arange(0, 3000, 13, dtype=jnp.int32)
    assert (td3.TD3Hparams().lr_final_scale, td3.TD3Hparams().lr_decay) == (1.0, 0.0)  # the reference: constant
    for final, decay in [(1.0, 0.0), (0.1, 0.0), (0.1, 2000.0), (0.5, 700.0), (0.0, 1.0)]:
        hp = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), td3.TD3Hparams(lr_final_scale=final, lr_decay=decay))
        scale = np.asarray(td3.learning_rate_scale(step, hp))
        np.testing.assert_allclose(scale, expected_lr_scale(step, final, decay), rtol=1e-6, atol=1e-7)
        if decay == 0:  # no decay: exactly 1, whatever lr_final_scale says
            assert np.all(scale == 1.0)


def test_lr_decay_scales_the_step_of_both_networks():
    """At update s of a decay, the critic's step is the written-out step with lr x scale(s), and both
    networks move as under the constant rates lr x scale(s); without a decay, lr_final_scale is unused."""
    lr, final, decay, s = 1e-2, 0.1, 40.0, 29  # (s + 1) % policy_delay == 0: the actor steps too
    state = _init(jax.random.key(0), PLAIN, OBS_DIM, ACT_DIM).replace(step=jnp.int32(s))
    batch = _batch(8)
    decayed, _ = _update(state, batch, jax.random.key(2), PLAIN,
                         td3.TD3Hparams(actor_lr=lr, critic_lr=lr, lr_final_scale=final, lr_decay=decay))
    factor = float(expected_lr_scale(s, final, decay))
    assert np.isclose(factor, 1 - 0.9 * 29 / 40)
    expected = reference_critic_step(state, batch, jnp.float32(lr * factor), jnp.float32(0.99))
    for a, b in zip(jax.tree.leaves(first(decayed.critic_params)), jax.tree.leaves(expected), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-8)
    constant, _ = _update(state, batch, jax.random.key(2), PLAIN, td3.TD3Hparams(actor_lr=lr * factor, critic_lr=lr * factor))
    for a, b in zip(jax.tree.leaves(decayed.actor_params), jax.tree.leaves(constant.actor_params), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-8)
    moved = lambda new: np.abs(np.asarray(new.actor_params["params"]["Dense_0"]["kernel"])
                               - np.asarray(state.actor_params["params"]["Dense_0"]["kernel"])).max()
    plain, _ = _update(state, batch, jax.random.key(2), PLAIN, td3.TD3Hparams(actor_lr=lr, critic_lr=lr))
    assert moved(decayed) < 0.5 * moved(plain)  # the actor's step shrank with the rate
    unused, _ = _update(state, batch, jax.random.key(2), PLAIN, td3.TD3Hparams(actor_lr=lr, critic_lr=lr, lr_final_scale=0.1))
    for a, b in zip(jax.tree.leaves(unused), jax.tree.leaves(plain), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("overrides, horizon", [
    (["td3.lr_decay=run"], 98_720.0),  # the run's updates: one per learned episode
    (["td3.lr_decay=run", "train.updates_per_episode=2"], 197_440.0),  # two per episode
    (["td3.lr_decay=run", "train.updates_per_episode=0.5", "train.episodes=10001"], 4_360.0),  # floor(8,721 / 2)
    (["td3.lr_decay=run", "td3.lr_decay=5"], 5.0),  # the last one wins
])
def test_lr_decay_over_the_run_counts_the_runs_updates(overrides, horizon):
    cfg = make_config("fast", overrides)
    assert cfg.td3_hparams.lr_decay == horizon and cfg.td3_hparams.expl_noise_decay == 0.0


@pytest.mark.parametrize("override", ["td3.lr_decay=-1", "td3.lr_final_scale=nan", "td3.lr_final_scale=-0.5",
                                      "td3.lr_decay=inf"])
def test_bad_lr_schedule_is_rejected(override):
    with pytest.raises(ValueError, match="must be a finite number >= 0"):
        make_config("tiny", [override])


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_bad_reward_scale_is_rejected(value):
    assert make_config("tiny", ["td3.reward_scale=0.01"]).td3_hparams.reward_scale == 0.01
    with pytest.raises(ValueError, match="td3.reward_scale must be a finite number > 0"):
        make_config("tiny", [f"td3.reward_scale={value}"])


def expected_std(index, warm, start, final, decay):
    """Linear schedule from ``start`` at the end of the warm-up to ``final`` ``decay`` episodes later."""
    if decay == 0:
        return np.full(index.shape, start)
    return start + (final - start) * np.clip((index - warm) / decay, 0.0, 1.0)


def test_exploration_std_schedule():
    index = jnp.arange(0, 5000, 7)
    warm = 1000
    for overrides, (start, final, decay) in [([], (0.4, 0.0, 0.0)),
                                             (["td3.expl_noise_final=0.05"], (0.4, 0.05, 0.0)),
                                             (["td3.expl_noise_final=0.1", "td3.expl_noise_decay=2000"], (0.4, 0.1, 2000)),
                                             (["td3.expl_noise=0.2", "td3.expl_noise_decay=3000"], (0.2, 0.0, 3000))]:
        cfg = make_config("tiny", [f"train.random_episodes={warm}", *overrides])
        std = np.asarray(trainer.exploration_std(index, cfg, trainer.make_hparams(cfg)))
        np.testing.assert_allclose(std, expected_std(np.asarray(index), warm, start, final, decay), rtol=1e-6, atol=1e-7)
        if decay == 0:  # no decay: exactly the constant std, whatever expl_noise_final says
            assert np.all(std == np.float32(start))


def test_decaying_noise_changes_only_the_noise_of_learned_episodes():
    warm, n = 600, 3000
    base = make_config("tiny", [f"train.random_episodes={warm}"])
    obs = trainer.Observation.of(base).at_start(jnp.tile(jnp.array([[0.2, 0.1, 0.3]]), (n, 1)))
    index = jnp.arange(n)
    actor = td3.init(jax.random.PRNGKey(0), base.td3, trainer.OBS_DIM, trainer.ACT_DIM).actor_params
    key = jax.random.PRNGKey(7)

    def act(*overrides):
        cfg = make_config("tiny", [f"train.random_episodes={warm}", *overrides])
        return np.asarray(trainer.choose_actions(key, actor, index, cfg, trainer.make_hparams(cfg), obs))

    default = act()
    np.testing.assert_array_equal(act("td3.expl_noise_final=0.05"), default)  # no decay: final is unused
    decayed = act("td3.expl_noise_final=0.1", "td3.expl_noise_decay=1500")
    np.testing.assert_array_equal(decayed[:warm], default[:warm])  # the uniform warm-up is untouched
    pi = np.asarray(td3.policy(actor, obs, base.td3))
    ratio = expected_std(np.arange(n), warm, 0.4, 0.1, 1500)[:, None] / 0.4
    inside = (np.abs(default) < 1) & (np.abs(decayed) < 1)
    inside[:warm] = False
    # the same normal draws, scaled by std(j) / 0.4 (clipping aside)
    np.testing.assert_allclose((decayed - pi)[inside], ((default - pi) * ratio)[inside], atol=2e-6)
    late = np.arange(n) >= warm + 1500
    assert 0.08 < np.std((decayed - pi)[late & inside.all(1)]) < 0.12


@pytest.mark.parametrize("override", ["td3.expl_noise_decay=-1", "td3.expl_noise_final=nan", "td3.expl_noise=-0.1"])
def test_bad_noise_schedule_is_rejected(override):
    with pytest.raises(ValueError, match=f"td3.{override.split('=')[0][4:]} must be a finite number >= 0"):
        make_config("tiny", [override])  # with the configuration, before any run directory exists


# ---- deterministic GPU ops ------------------------------------------------------------------
def test_deterministic_flag_is_read_from_xla_flags():
    from jumpjax.runs import determinism

    assert determinism.FLAG == "--xla_gpu_deterministic_ops=true"
    assert determinism.enabled("--xla_gpu_deterministic_ops=true")
    assert determinism.enabled("--xla_force_host_platform_device_count=2 --xla_gpu_deterministic_ops=1")
    assert not determinism.enabled("")
    assert not determinism.enabled("--xla_gpu_deterministic_ops=true --xla_gpu_deterministic_ops=false")  # last wins
    assert not determinism.enabled("--xla_gpu_exclude_nondeterministic_ops=true")


def test_enable_appends_the_flag_once_or_refuses_after_the_backend_started(monkeypatch):
    from jumpjax.runs import determinism

    jax.devices()  # the test process's backend has started
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_thunk_runtime=true")
    with pytest.raises(RuntimeError, match="already started"):
        determinism.enable()
    monkeypatch.setattr(determinism, "backend_started", lambda: False)
    determinism.enable()
    determinism.enable()
    import os

    assert os.environ["XLA_FLAGS"] == "--xla_cpu_use_thunk_runtime=true --xla_gpu_deterministic_ops=true"


def test_deterministic_runs_are_recorded_and_need_the_flag(tmp_path, monkeypatch, capsys):
    import json

    import train as train_cli
    from jumpjax.grl.experiment import Experiment
    from jumpjax.runs import determinism

    from jumpjax.runs import xla_cache

    monkeypatch.setattr(xla_cache, "quiet_native_noise", lambda *a: None)  # keeps sys.stderr capturable
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    jax.devices()  # the backend has started
    # train.py --deterministic in a process whose backend already runs: a clear error, nothing written
    assert train_cli.main(["--preset", "tiny", "--deterministic", "--run-dir", str(tmp_path / "a")]) == 2
    assert "already started" in capsys.readouterr().err and not (tmp_path / "a").exists()
    cfg = make_config("tiny", ["train.deterministic=true"])
    with pytest.raises(ValueError, match="XLA_FLAGS lacks --xla_gpu_deterministic_ops=true"):
        Experiment.create(cfg, str(tmp_path / "b"), [0], [{}])
    assert not (tmp_path / "b").exists()
    monkeypatch.setenv("XLA_FLAGS", determinism.FLAG)
    Experiment.create(cfg, str(tmp_path / "c"), [0], [{}])
    saved = json.loads((tmp_path / "c" / "config.json").read_text())
    assert saved["train"]["deterministic"] is True and saved["environment"]["xla_flags"] == determinism.FLAG
    assert train_cli._saved_deterministic(str(tmp_path / "c")) and not make_config("tiny").train.deterministic


def test_twin_critic_update_stays_float32_under_64_bit_jax():
    """The trainer's update loop needs the update to keep its dtypes; the twin critic's target
    smoothing noise once came out float64 under 64-bit JAX (the study's twin cell failed to trace)."""
    assert jax.config.jax_enable_x64
    cfg = make_config("tiny", ["td3.critic=twin"])
    hp = trainer.make_hparams(cfg).td3
    state = _init(jax.random.key(0), cfg.td3, OBS_DIM, ACT_DIM)
    new, metrics = jax.eval_shape(lambda s, b, k: td3.update(s, b, k, cfg.td3, hp), state, _batch(0), jax.random.key(1))
    assert {m.dtype for m in jax.tree.leaves(metrics)} == {jnp.dtype(jnp.float32)}
    for before, after in zip(jax.tree.leaves(state), jax.tree.leaves(new), strict=True):
        assert before.dtype == after.dtype and before.shape == after.shape


def test_scatter_check_passes_here_and_catches_dropped_updates():
    from jumpjax.runs import determinism

    determinism.check_scatter()
    dropping = lambda zeros, index, values: zeros.at[index[1:]].set(values[1:])  # the bug of jax issue 27796
    with pytest.raises(RuntimeError, match="scatter gives wrong results"):
        determinism.check_scatter(dropping)


def test_training_cylinder_defaults_are_the_references_and_a_wider_one_scales_r_and_z():
    from jumpjax.task import targets as target_sets

    base = make_config("tiny")
    assert (base.train_params.target_r_max, base.train_params.target_z_range) == (target_sets.TRAINING_R_MAX,
                                                                                  target_sets.TRAINING_Z_RANGE)
    key, index = jax.random.PRNGKey(3), jnp.arange(600)
    default = np.asarray(trainer.targets_of(index, key, base))
    draw = lambda j: target_sets.sample_training_targets(jax.random.fold_in(key, j // 6), 1)[0]
    np.testing.assert_array_equal(default, np.asarray(jax.vmap(draw)(index)))  # today's stream, bit for bit
    # the training loop's traced cylinder (float64 under x64) draws the same stream bit for bit
    traced = jax.jit(lambda i, tp: trainer.targets_of(i, key, base, tp))
    np.testing.assert_array_equal(np.asarray(traced(index, trainer.make_hparams(base).train)), default)
    wide_cfg = make_config("tiny", ["train.target_r_max=0.78", "train.target_z_range=0.25,0.6"])
    wide = np.asarray(trainer.targets_of(index, key, wide_cfg))
    # traced: one compiled program serves both cylinders
    np.testing.assert_array_equal(np.asarray(traced(index, trainer.make_hparams(wide_cfg).train)), wide)
    assert traced._cache_size() == 1
    # the same uniform draws: the angle is kept, r scales by 0.78 / 0.65, z - 0.25 by 0.35 / 0.25
    np.testing.assert_allclose(np.arctan2(wide[:, 1], wide[:, 0]), np.arctan2(default[:, 1], default[:, 0]), atol=1e-9)
    np.testing.assert_allclose(np.hypot(wide[:, 0], wide[:, 1]), np.hypot(default[:, 0], default[:, 1]) * 0.78 / 0.65,
                               rtol=1e-6)
    np.testing.assert_allclose(wide[:, 2] - 0.25, (default[:, 2] - 0.25) * 0.35 / 0.25, rtol=1e-6, atol=1e-9)
    # a run recorded when the cylinder was a static train field loads into train_params
    old = to_dict(wide_cfg)
    old["train"].update(old.pop("train_params"))
    assert from_dict(old) == wide_cfg
    mid = to_dict(apply_overrides(wide_cfg, {"train.updates_per_episode": 2.0}))  # ...and one recorded while
    mid["train"]["updates_per_episode"] = mid["train_params"].pop("updates_per_episode")  # the ratio was static
    assert from_dict(mid) == apply_overrides(wide_cfg, {"train.updates_per_episode": 2.0})
    with pytest.raises(ValueError, match="target_z_range two heights"):
        make_config("tiny", ["train.target_z_range=0.5,0.25"])
    with pytest.raises(ValueError, match="target_r_max must be > 0"):
        make_config("tiny", ["train.target_r_max=0"])


def test_best_preset_is_fast_with_layernorm_and_the_noise_decaying():
    """``best`` differs from ``fast`` in the critic's LayerNorm and the exploration schedule alone (on
    either backend): 0.4 -> 0.1 over the 100k run's 98,720 learned episodes, one gradient step per
    episode as in the reference. LayerNorm is static, so best's settings compile their own program (their
    run, on the quick preset: tests/test_trainer.py::test_quick_preset_learns_over_the_random_policy_...)."""
    for backend in ("cpu", "gpu"):
        best, fast = to_dict(make_config("best", backend=backend)), to_dict(make_config("fast", backend=backend))
        assert (best["td3"].pop("critic_layernorm"), fast["td3"].pop("critic_layernorm")) == (True, False)
        assert (best["td3_hparams"].pop("expl_noise_final"), best["td3_hparams"].pop("expl_noise_decay")) == (0.1, 98_720.0)
        assert (fast["td3_hparams"].pop("expl_noise_final"), fast["td3_hparams"].pop("expl_noise_decay")) == (0.0, 0.0)
        assert best == fast
    cfg = make_config("best")
    assert cfg.train.episodes - cfg.train.random_episodes == 98_720 and cfg.td3_hparams.expl_noise == 0.4
    assert cfg.train_params.updates_per_episode == 1.0


@pytest.mark.parametrize("preset, overrides, horizon", [
    ("best", ["train.episodes=50000"], 48_720.0),  # the horizon follows the budget...
    ("best", ["train.random_episodes=2000", "train.episodes=30000"], 28_000.0),  # ...and the warm-up
    ("best", ["td3.expl_noise_decay=5000"], 5_000.0),  # a number overrides the preset's "run"
    ("fast", ["td3.expl_noise_decay=RUN", "train.episodes=20000"], 18_720.0),  # "run" works on any preset
    ("best", ["td3.expl_noise_decay=run", "td3.expl_noise_decay=7"], 7.0),  # the last one wins
])
def test_noise_decay_over_the_run_resolves_after_every_override(preset, overrides, horizon):
    assert make_config(preset, overrides).td3_hparams.expl_noise_decay == horizon
