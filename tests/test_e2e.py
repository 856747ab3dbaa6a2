"""E2E baseline (issue 9): the brax environment, its reward against a numpy recomputation of the
§7 formula, the full reset, the TD3 loop (resume = uninterrupted), brax PPO (2 iterations, the
optimiser state restored), the device_put_replicated shim, and the MJX/MuJoCo C evaluation.

CPU-sized: N = 4 envs, 8-unit networks; every compiled program is built once per module
(fixtures) and shared through the session's XLA cache.
"""

import dataclasses
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as ppo_networks

from jumpjax.e2e import compat, config as e2e_config, ppo as e2e_ppo
from jumpjax.e2e.env import JumpEnv
from jumpjax.e2e.run import E2ERunDir, Trainer, is_e2e_run
from jumpjax.robot.description import MJCF_PATH, Q0
from jumpjax.runs import checkpoint

pytestmark = pytest.mark.cpu_seconds(250)  # scheduling only (conftest.py)

N = 4
# §7, written out here independently of the package's constants
W_UNILATERAL, W_FRICTION, W_FALL, W_RANGE, W_TORQUE, W_NO_TD, W_SMOOTH = 1000, 0.1, 10, 0.01, 1000, 10, 0.5
MU, MASS_G = 0.8, 1.49588 * 9.81


def tiny(**changes):
    overrides = {"train.eval_every": 0, "train.checkpoint_every": 40, "train.checkpoint_milestones": "(40, 80)",
                 **changes}
    return e2e_config.make_config("e2e_tiny", [f"{k}={v}" for k, v in overrides.items()])


@pytest.fixture(scope="module")
def env():
    return JumpEnv(tiny())


@pytest.fixture(scope="module")
def fns(env):
    with env.sim._precision():
        return dict(reset=jax.jit(jax.vmap(env.reset)), step=jax.jit(jax.vmap(env.step_trace)))


@pytest.fixture(scope="module")
def started(env, fns):
    """N envs after 6 steps of large actions (history and joint-range costs non-zero)."""
    with env.sim._precision():
        state = fns["reset"](jax.random.split(jax.random.PRNGKey(0), N))
        actions = jnp.tile(jnp.array([[0.3, 1.0, -0.6]], env.sim.dtype), (N, 1))
        for k in range(6):
            state, _ = fns["step"](state, actions * (-1) ** k)
        return state


def leaves_equal(a, b):
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in
               zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def test_reset_and_step_are_pure(env, fns, started):
    with env.sim._precision():
        keys = jax.random.split(jax.random.PRNGKey(3), N)
        first, again = fns["reset"](keys), fns["reset"](keys)
        assert leaves_equal(first, again)
        assert first.obs.shape == (N, env.observation_size) == (N, 25) and env.action_size == 3
        action = jnp.full((N, 3), 0.5, env.sim.dtype)
        before = jax.tree.map(np.asarray, started)
        out1, out2 = fns["step"](started, action), fns["step"](started, action)
    assert leaves_equal(out1, out2) and leaves_equal(before, started)  # same input, same output; input untouched
    obs, target = np.asarray(out1[0].obs), np.asarray(out1[0].info["target"])
    np.testing.assert_allclose(obs[:, 12:15], target)
    np.testing.assert_allclose(obs[:, 15], np.linalg.norm(obs[:, :3] - target, axis=1), rtol=1e-5)
    np.testing.assert_allclose(obs[:, 16:19], 0.5)  # the latest action / (pi/2)
    np.testing.assert_allclose(obs[:, 19:22], np.tile([-0.3, -1.0, 0.6], (N, 1)), rtol=1e-6)  # the one before
    assert np.all(np.asarray(first.obs)[:, 16:] == 0)  # no action history at release


def _com(model, data, qpos):
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    return data.subtree_com[model.body("fake_link1").id].copy()


def _foot(model, data, qpos):
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    return data.xpos[model.body("lf_foot").id].copy()


def recompute_reward(trace, target, action, history, apex=False, timeout_at=None):
    """§7 per-ms reward from the recorded per-ms inputs, in numpy float64 with MuJoCo C kinematics."""
    model = mujoco.MjModel.from_xml_path(MJCF_PATH)
    data = mujoco.MjData(model)
    lo, hi = model.jnt_range[3:, 0], model.jnt_range[3:, 1]
    q_tilde = np.zeros(3) if apex else np.pi / 2 * np.clip(action, -1, 1)
    smooth = 2.5 * np.sum((q_tilde - history[0]) ** 2) + 1.5 * np.sum((q_tilde - 2 * history[0] + history[1]) ** 2)
    total = 0.0
    for k in range(len(trace["reward"])):
        if not trace["active"][k]:
            continue
        qpos = np.asarray(trace["qpos"][k], np.float64)
        force = np.asarray(trace["force"][k], np.float64)
        c = _com(model, data, qpos)
        jac = np.zeros((3, 3))  # foot Jacobian by central differences
        for j in range(3):
            step = np.zeros(6)
            step[3 + j] = 1e-6
            jac[:, j] = (_foot(model, data, qpos + step) - _foot(model, data, qpos - step)) / 2e-6
        tau_ff = np.zeros(3) if apex else -jac.T @ np.array([0, 0, MASS_G])
        q_des = Q0[3:] + q_tilde
        costs = (W_UNILATERAL * max(0.0, -force[2])
                 + W_FRICTION * max(0.0, np.hypot(force[0], force[1]) - MU * force[2])
                 + W_FALL * (100.0 if c[2] < 0.05 else 0.0)
                 + W_RANGE * np.sum(np.maximum(lo - q_des, 0) + np.maximum(q_des - hi, 0))
                 + W_TORQUE * np.sum(np.maximum(np.abs(tau_ff) - 8.0, 0))
                 + W_NO_TD * (100.0 if k == timeout_at and not (apex and force[2] > 1.0) else 0.0)
                 + W_SMOOTH * smooth)
        landing = 1000.0 * np.log(1.0 + 1.0 / (50.0 * np.linalg.norm(c - target) + 1e-15))
        total += max(0.0, landing - costs)
    return total


def test_reward_is_the_reference_formula(env, fns, started):
    history = np.asarray(started.info["history"])
    action = np.array([0.2, 0.9, -0.4])
    with env.sim._precision():
        new, trace = fns["step"](started, jnp.tile(jnp.asarray(action, env.sim.dtype), (N, 1)))
    assert np.any(np.asarray(trace["force"])[:, :, 2] > 1.0)  # stance: the contact terms are live
    for i in range(N):
        one = {k: np.asarray(v[i]) for k, v in trace.items()}
        assert one["active"].all() and not bool(new.done[i])
        target = np.asarray(started.info["target"][i], np.float64)
        expected = recompute_reward(one, target, action, history[i])
        np.testing.assert_allclose(float(new.reward[i]), expected, rtol=2e-5)
        np.testing.assert_allclose(one["reward"].sum(), expected, rtol=2e-5)
        # the smoothness term matters: without it the sum is visibly different
        assert abs(expected - recompute_reward(one, target, action, np.tile(np.pi / 2 * action, (3, 1)))) > 1.0
        assert not bool(new.metrics["episode_end"][i]) and float(new.metrics["rpe"][i]) == 0.0  # RPE: terminal only


def _force_end(state, on_target, apex=True):
    """The same envs one step before the timeout, with the apex flag set and ``on_target`` episodes done."""
    info = dict(state.info)
    info["phase"] = info["phase"]._replace(ms=jnp.full_like(info["phase"].ms, 2001), apex=jnp.full_like(info["phase"].apex, apex))
    info["ep_on_target"] = jnp.full_like(info["ep_on_target"], on_target)
    return state.replace(info=info)


def test_full_reset_clears_the_episode_and_draws_a_new_target(env, fns, started):
    cfg = env.cfg
    with env.sim._precision():
        fresh = fns["reset"](jax.random.split(jax.random.PRNGKey(0), N))
        ended = _force_end(started, cfg.env.episodes_per_target - 1)
        new, trace = fns["step"](ended, jnp.zeros((N, 3), env.sim.dtype))
        same, _ = fns["step"](_force_end(started, 0), jnp.zeros((N, 3), env.sim.dtype))
    assert np.all(np.asarray(new.done) == 1) and np.all(np.asarray(new.metrics["timeout"]) == 1)
    # the terminal step's reward: one active ms carrying the no-touchdown cost
    assert np.all(np.asarray(trace["active"])[:, 0]) and not np.any(np.asarray(trace["active"])[:, 1:])
    for i in range(N):
        one = {k: np.asarray(v[i]) for k, v in trace.items()}
        expected = recompute_reward(one, np.asarray(started.info["target"][i], np.float64), np.zeros(3),
                                    np.asarray(started.info["history"][i]), apex=True, timeout_at=0)
        np.testing.assert_allclose(float(new.reward[i]), expected, rtol=2e-5, atol=1e-3)
    # every per-episode field is back at its release value
    for name, value in new.info["phase"]._asdict().items():
        if name != "c_end":
            assert not np.any(np.asarray(value)), name
    np.testing.assert_array_equal(np.asarray(new.info["phase"].c_end), np.asarray(fresh.info["phase"].c_end))
    assert np.all(np.asarray(new.info["history"]) == 0)
    assert np.all(np.asarray(new.info["ep_return"]) == 0) and np.all(np.asarray(new.info["steps"]) == 0)
    assert leaves_equal(new.pipeline_state, fresh.pipeline_state)  # the settled start, platform hidden
    assert np.all(np.asarray(new.obs)[:, 16:] == 0)
    # the 21st episode of a target draws the next one from the curriculum; earlier ones keep it
    old, drawn = np.asarray(started.info["target"]), np.asarray(new.info["target"])
    assert np.all(np.any(drawn != old, axis=1)) and np.all(np.asarray(same.info["target"]) == old)
    assert np.all(np.asarray(new.info["targets"]) == np.asarray(started.info["targets"]) + 1)
    assert np.all(np.asarray(new.info["ep_on_target"]) == 0) and np.all(np.asarray(same.info["ep_on_target"]) == 1)
    s = min(1.0, 0.5 + 0.004 * 1 * N)  # the second target of each of the N envs
    assert np.all(np.hypot(drawn[:, 0], drawn[:, 1]) <= 0.65 * s + 1e-6)
    assert np.all((drawn[:, 2] >= 0.25 - 1e-6) & (drawn[:, 2] <= 0.5 * s + 1e-6))
    np.testing.assert_allclose(np.asarray(new.obs)[:, 12:15], drawn)
    np.testing.assert_allclose(np.asarray(new.info["stats"]["episodes"]), np.asarray(started.info["stats"]["episodes"]) + 1)
    assert np.all(np.asarray(new.info["last"]["timeout"]))


# ---- trainers ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def td3_runs(tmp_path_factory):
    """Uninterrupted 160 env steps, and 80 + a resumed 80, of the tiny TD3 preset."""
    cfg = tiny(**{"train.env_steps": 160})
    base = tmp_path_factory.mktemp("e2e_td3")
    whole = Trainer.create(cfg, str(base / "whole"), [0], {})
    whole.train(progress=False)
    half = Trainer.create(cfg, str(base / "half"), [0], {})
    half.train(stop_after=80, progress=False)
    resumed = Trainer(E2ERunDir(str(base / "half")))
    resumed.train(resume=True, progress=False)
    return whole, half, resumed


def test_td3_learns_and_resume_equals_uninterrupted(td3_runs):
    whole, half, resumed = td3_runs
    state = whole.state
    assert int(state.env_steps) == 160 and int(state.agent.step) > 0
    # no update before the warm-up's 40 steps: checkpoint 40 holds the initial actor, 160 a trained one
    before = checkpoint.restore_part(whole.run.checkpoint_dir(0), 40, (("agent", "actor_params"),))
    assert not leaves_equal(state.agent.actor_params, before["agent"]["actor_params"])
    buffer = state.buffer
    assert int(buffer.size) == 160
    done = np.asarray(buffer.data["done"][:160])
    # bootstrapping: transitions inside an episode carry done = 0, the episode ends done = 1
    assert done.sum() == sum(np.asarray(state.env_state.info["stats"]["episodes"])) and (done == 0).sum() > 100
    assert int(half.state.env_steps) == 80
    assert leaves_equal(resumed.state, state)  # bit for bit
    rows = open(os.path.join(whole.run.agent_dir(0), "metrics.csv")).read().splitlines()
    assert rows[0].startswith("env_steps,") and [r.split(",")[0] for r in rows[1:]] == ["40", "80", "120", "160"]
    assert whole.run.checkpoint_steps() == [40, 80, 160] and is_e2e_run(whole.run.path)  # milestones and the latest


def remove_device_put_replicated(patch):
    """Makes ``jax.device_put_replicated`` absent, as on jax >= 0.10 (here it is a deprecated name
    that jax's module __getattr__ serves); the patch's undo restores it and removes the shim."""
    served = getattr(jax, "__getattr__", None)

    def getattr_without(name):
        if name == "device_put_replicated" or served is None:
            raise AttributeError(f"module 'jax' has no attribute {name!r}")
        return served(name)

    patch.setattr(jax, "__getattr__", getattr_without, raising=False)
    patch.setattr(jax, "device_put_replicated", None, raising=False)
    patch.delattr(jax, "device_put_replicated")


@pytest.fixture(scope="module")
def ppo_runs(tmp_path_factory):
    """brax PPO, 2 iterations (80 env steps), with jax.device_put_replicated removed (as on
    jax >= 0.10); then a copy of the run cut back to its first checkpoint (40), resumed to 80."""
    import shutil

    cfg = tiny(**{"train.algo": "ppo", "train.env_steps": 80})
    base = tmp_path_factory.mktemp("e2e_ppo")
    with pytest.MonkeyPatch.context() as patch:
        remove_device_put_replicated(patch)
        whole = Trainer.create(cfg, str(base / "whole"), [0], {})
        whole.train(progress=False)
        installed = getattr(jax, "device_put_replicated", None) is compat.device_put_replicated
        shutil.copytree(base / "whole", base / "half")
        shutil.rmtree(base / "half" / "agent_000" / "checkpoints" / "80")
        half = E2ERunDir(str(base / "half"))
        at_40 = e2e_ppo_checkpoint(whole, half, 40)
        resumed = Trainer(half)
        resumed.train(resume=True, progress=False)
    return whole, at_40, resumed, installed


def _adam_count(training_state):
    counts = [np.asarray(x) for x in jax.tree.leaves(training_state.optimizer_state) if np.asarray(x).dtype == np.int32]
    return int(counts[0])


def test_ppo_two_iterations_with_the_shim(ppo_runs):
    whole, _, _, installed = ppo_runs
    assert installed
    training_state, env_state = whole.hook.latest
    assert int(training_state.env_steps.lo) == 80
    assert whole.run.checkpoint_steps() == [40, 80]
    rows = open(os.path.join(whole.run.agent_dir(0), "metrics.csv")).read().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["40", "80"]
    assert _adam_count(training_state) == 2 * 2  # 2 iterations x 2 minibatches x 1 epoch
    assert np.asarray(env_state.obs).shape == (1, N, 25)
    # the evaluation's actor, read back from the checkpoint, acts as brax's deterministic policy
    act, actor, step = E2ERunDir(whole.run.path).load_actor()
    assert step == 80
    obs = np.asarray(env_state.obs[0])
    nets = e2e_ppo.network_factory(whole.cfg)(25, 3, preprocess_observations_fn=running_statistics.normalize)
    brax_policy = ppo_networks.make_inference_fn(nets)(
        (training_state.normalizer_params, training_state.params.policy), deterministic=True)
    expected = np.asarray(brax_policy(jnp.asarray(obs), jax.random.PRNGKey(0))[0])
    np.testing.assert_allclose(np.asarray(act(actor, jnp.asarray(obs))), expected, rtol=1e-5, atol=1e-6)
    assert np.abs(expected).max() > 1e-3


def test_ppo_resume_restores_the_optimiser_state(ppo_runs):
    whole, at_40, resumed, _ = ppo_runs
    saved = at_40["training_state"]
    state, env_state = resumed.hook.latest
    assert int(saved.env_steps.lo) == 40 and _adam_count(saved) == 2
    assert _adam_count(state) == 4 and int(state.env_steps.lo) == 80  # brax alone would restart Adam at 0
    assert not leaves_equal(saved.optimizer_state, whole.hook.latest[0].optimizer_state)
    # the envs (their curriculum and statistics) continue from the checkpoint's
    assert np.all(np.asarray(env_state.info["stats"]["length"]) >= np.asarray(at_40["env_state"].info["stats"]["length"]))
    assert resumed.run.checkpoint_steps() == [40, 80]


def e2e_ppo_checkpoint(trainer, run, step):
    like = dict(training_state=trainer.hook.latest[0], env_state=trainer.hook.latest[1])
    return checkpoint.restore(run.checkpoint_dir(0), step, like)


def test_device_put_replicated_shim(monkeypatch):
    assert compat.ensure_device_put_replicated() is False  # this jax has it: untouched
    original = jax.device_put_replicated
    tree = {"a": jnp.arange(6.0).reshape(2, 3), "b": jnp.int32(7)}
    devices = jax.local_devices()
    ours = compat.device_put_replicated(tree, devices)
    for x, y in zip(jax.tree.leaves(ours), jax.tree.leaves(original(tree, devices)), strict=True):
        assert x.shape == y.shape and x.dtype == y.dtype
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    np.testing.assert_array_equal(np.asarray(jax.pmap(lambda t: t["a"] * t["b"])(ours)), 7 * np.asarray(tree["a"])[None])
    remove_device_put_replicated(monkeypatch)
    assert not hasattr(jax, "device_put_replicated")
    assert compat.ensure_device_put_replicated() is True and jax.device_put_replicated is compat.device_put_replicated
    with pytest.raises(ValueError, match="at least one device"):
        compat.device_put_replicated(tree, [])


def test_bad_configuration_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown config field env.nope"):
        e2e_config.make_config("e2e_tiny", ["env.nope=1"])
    with pytest.raises(ValueError, match="multiple of train.num_envs"):
        e2e_config.make_config("e2e_tiny", ["train.algo=ppo", "train.num_envs=3"])
    with pytest.raises(ValueError, match="train.algo"):
        e2e_config.make_config("e2e_tiny", ["train.algo=sac"])
    with pytest.raises(ValueError, match="unknown E2E preset"):
        e2e_config.make_config("paper")
    cfg = e2e_config.make_config("e2e_tiny", ["env.weights.smoothness=2", "td3.lr=3e-4"])
    assert cfg.env.weights.smoothness == 2 and cfg.td3_hparams.critic_lr == 3e-4
    assert e2e_config.from_dict(e2e_config.to_dict(cfg)) == cfg
    with pytest.raises(ValueError, match="not an E2E configuration"):
        e2e_config.from_dict({"train": {}})
    assert dataclasses.replace(cfg.env) == cfg.env
