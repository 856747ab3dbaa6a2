"""Several agents in one training program: the updates' loop of agents due different counts (vmapped
or in turn), a sweep against separate runs, behaviour cloning swept, sharding over devices, and
batch against unbatched. The single-agent training loop is test_trainer.py's."""

import csv
import dataclasses
import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jumpjax.agents import td3
from jumpjax.grl import trainer
from jumpjax.grl import experiment as experiment_module
from jumpjax.grl.experiment import Experiment
from jumpjax.runs.run_config import make_config, sweep_grid
from tiny_runs import leaves, run_tiny

pytestmark = pytest.mark.cpu_seconds(400)  # scheduling only (conftest.py)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _three_agents(cfg, fills, seed):
    """Three agents' stacked TD3 states (seeds 0-2), buffers of 64 slots holding ``fills``
    transitions drawn with ``default_rng(seed)``, hyperparameters, update keys and NaN losses: the
    inputs of ``trainer._learn``."""
    rng = np.random.default_rng(seed)
    example = trainer._example_transition(cfg)

    def buffer(n):
        data = {k: rng.uniform(-1, 1, (n,) + v.shape).astype(np.float32) for k, v in example.items()}
        return trainer.replay.insert(trainer.replay.init_buffer(64, example), dict(data, done=np.ones(n, np.float32)))

    stack = lambda trees: jax.tree.map(lambda *xs: jnp.stack(xs), *trees)
    init = jax.jit(jax.vmap(lambda key: td3.init(key, cfg.td3, trainer.OBS_DIM, trainer.ACT_DIM)))
    seeds = jnp.stack([jax.random.PRNGKey(s) for s in range(3)])
    agents = init.lower(seeds).compile(experiment_module.init_compile_options(jax.default_backend()))(seeds)
    nan = jnp.full(3, jnp.nan, jnp.float32)
    return (agents, stack([buffer(n) for n in fills]), stack([trainer.make_hparams(cfg)] * 3),
            jnp.stack([jax.random.PRNGKey(10 + k) for k in range(3)]), dict(critic_loss=nan, actor_loss=nan, q_mean=nan))


def _own_loop(cfg):
    """One agent's update loop of its own count, unbatched (a single-agent run's)."""
    def own_loop(agent, buffer, hp, n, key, loss):
        step = lambda i, c: trainer.gradient_step(c[0], buffer, jax.random.fold_in(key, i), cfg, hp)
        return jax.lax.fori_loop(0, n, step, (agent, loss))
    return own_loop


def test_agents_due_different_update_counts_make_exactly_their_own_steps():
    """The updates' loop of A agents (``trainer._learn``: the steps that every agent is due as a
    plain loop of vmapped steps, the rest masked) equals ``vmap`` of each agent's own loop of its
    own count, bit for bit, and to round-off each agent's steps made alone, one by one: step i with
    the key fold_in(update_key, i). An agent due no step keeps its state and its losses (NaN here).
    The loop ran as many steps as the most due."""
    cfg = make_config("tiny", ["td3.hidden=8", "td3.batch_size=16"])
    counts = np.array([3, 0, 5], np.int32)
    agents, buffers, hps, keys, losses = _three_agents(cfg, (40, 40, 40), seed=0)
    learn = jax.jit(lambda *a: trainer._learn(cfg, *a))
    *got, ran = learn(agents, buffers, hps, jnp.asarray(counts), keys, losses)
    assert int(ran) == 5

    expected = jax.jit(jax.vmap(_own_loop(cfg)))(agents, buffers, hps, jnp.asarray(counts), keys, losses)
    for (path, a), b in zip(jax.tree_util.tree_flatten_with_path(expected)[0], jax.tree.leaves(got), strict=True):
        np.testing.assert_array_equal(np.asarray(b), np.asarray(a), err_msg=jax.tree_util.keystr(path))

    one_step = jax.jit(lambda a, b, k, h: trainer.gradient_step(a, b, k, cfg, h))
    for k, n in enumerate(counts):
        take = lambda tree: jax.tree.map(lambda x: x[k], tree)
        agent, loss = take(agents), take(losses)
        for i in range(n):
            agent, loss = one_step(agent, take(buffers), jax.random.fold_in(keys[k], i), take(hps))
        for a, b in zip(jax.tree.leaves((agent, loss)), jax.tree.leaves(take(got)), strict=True):
            np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-5, atol=1e-6)
        assert int(take(got)[0].step) == n
    assert np.isnan(float(got[1]["critic_loss"][1])) and np.isfinite(float(got[1]["critic_loss"][2]))
    # one agent: its loop alone, without vmap (per_agent's rule)
    *alone, ran = learn(*jax.tree.map(lambda x: x[2:], (agents, buffers, hps, jnp.asarray(counts), keys, losses)))
    assert int(ran) == 5
    for a, b in zip(jax.tree.leaves(alone), jax.tree.leaves(got), strict=True):
        np.testing.assert_allclose(np.asarray(a)[0], np.asarray(b)[2], rtol=1e-5, atol=1e-6)


def test_sequential_agent_updates_make_each_agents_own_steps_unbatched():
    """``train.agent_updates = "sequential"`` (the CPU's default): each agent's steps in turn, on its
    own buffer gathered from the stack, are what that agent's own loop makes unbatched, bit for bit,
    and what the vmapped loop makes to round-off; an agent due no step keeps its state, and the loop
    ran every agent's steps. A value other than the two is refused."""
    cfg = make_config("tiny", ["td3.hidden=8", "td3.batch_size=16", "train.agent_updates=sequential"])
    counts = np.array([3, 0, 5], np.int32)
    agents, buffers, hps, keys, losses = _three_agents(cfg, (40, 20, 64), seed=1)  # the buffers fill differently
    *got, ran = jax.jit(lambda *a: trainer._learn(cfg, *a))(agents, buffers, hps, jnp.asarray(counts), keys, losses)
    assert int(ran) == 8

    own = jax.jit(_own_loop(cfg))
    for k, n in enumerate(counts):
        take = lambda tree: jax.tree.map(lambda x: x[k], tree)
        expected = own(take(agents), take(buffers), take(hps), n, keys[k], take(losses))
        for (path, a), b in zip(jax.tree_util.tree_flatten_with_path(expected)[0], jax.tree.leaves(take(got)), strict=True):
            np.testing.assert_array_equal(np.asarray(b), np.asarray(a), err_msg=f"agent {k} {jax.tree_util.keystr(path)}")
        assert int(take(got)[0].step) == n
    assert np.isnan(float(got[1]["critic_loss"][1]))
    for a, b in zip(jax.tree.leaves(jax.tree.map(lambda x: x[1], agents)), jax.tree.leaves(jax.tree.map(lambda x: x[1], got[0]))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    vmapped = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, agent_updates="vmapped"))
    *batched, ran = jax.jit(lambda *a: trainer._learn(vmapped, *a))(agents, buffers, hps, jnp.asarray(counts), keys, losses)
    assert int(ran) == 5
    for a, b in zip(jax.tree.leaves(batched), jax.tree.leaves(got), strict=True):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="agent_updates must be 'vmapped' or 'sequential'"):
        make_config("tiny", ["train.agent_updates=serial"])


def test_two_agents_updating_in_turn_resume_bit_identically(tmp_path):
    """``train.agent_updates = "sequential"`` (the CPU's multi-seed default) in the whole training
    loop: two seeds stopped at 96 episodes and resumed end with the state of the run straight
    through, and the program's update steps are the two agents' own together."""
    overrides = ["train.agent_updates=sequential"]
    straight, _ = run_tiny(tmp_path, "straight", overrides=overrides, seeds=(0, 1))
    run_tiny(tmp_path, "split", overrides=overrides, seeds=(0, 1), stop_after=96)
    resumed, _ = run_tiny(tmp_path, "split", resume=True)
    assert resumed.cfg.train.agent_updates == "sequential"
    for a, b in zip(leaves(straight.state), leaves(resumed.state), strict=True):
        np.testing.assert_array_equal(a, b)
    rows = [list(csv.DictReader(open(os.path.join(straight.run_dir, f"agent_{i:03d}", "metrics.csv")))) for i in range(2)]
    for first, second in zip(*rows, strict=True):
        assert int(first["program_update_steps"]) == int(first["updates"]) + int(second["updates"])
    assert int(rows[0][-1]["updates"]) > 0
    actor = lambda i: np.asarray(jax.tree.leaves(straight.state.agent.actor_params)[0][i])
    assert not np.allclose(actor(0), actor(1))


SHOWN = np.array([0.5, -0.5, 0.3, 0.0, -0.3])  # the hand-made demonstrations' one action
SWEPT = ["td3.lr=1e-3", "td3.bc_weight=0,100"]  # the two-agent run: plain GRL, and cloning the demonstrations


@pytest.fixture(scope="module")
def demos_path(tmp_path_factory):
    """Hand-made demonstrations: one fixed action on 64 training targets."""
    from jumpjax.grl import demonstrations
    from jumpjax.task.targets import sample_training_targets

    targets = np.asarray(sample_training_targets(jax.random.PRNGKey(5), 64), np.float64)
    path = str(tmp_path_factory.mktemp("demos") / "demos.npz")
    demonstrations.save(path, dict(targets=targets, actions=np.tile(SHOWN, (64, 1)), rpe=np.zeros(64), c_end=targets,
                                   episodes=0, seconds=0.0), {})
    return path


@pytest.fixture(scope="module")
def swept(tmp_path_factory, demos_path):
    """The tiny preset's two-agent program, the one compiled two-agent training program of this
    file: td3.bc_weight swept over 0 and 100 with the hand-made demonstrations, stopped at 96
    episodes. The sweep, behaviour-cloning, sharding and batch-vs-unbatched tests compare against it."""
    return run_tiny(tmp_path_factory.mktemp("runs"), "sweep", overrides=[f"train.demonstrations={demos_path}"],
                sweep=SWEPT, stop_after=96)[0]


def test_sweep_equals_separate_runs(tmp_path, swept):
    """Agent 0 of the two-agent program (bc_weight 0, so the demonstrations change nothing) trains
    as the one-agent run of plain GRL with its settings does: sweeping is running separately, and
    a zero cloning weight is plain GRL."""
    # the tiny preset's one-agent program (stopped at 96 episodes): the resume test's
    single, _ = run_tiny(tmp_path, "single", overrides=["td3.lr=1e-3"], stop_after=96)
    # a jump whose foot hops amplifies the round-off between the vmapped and the single
    # compilation (seen: 2 of 144 jumps, <= 3 mm): nearly every learned and stored number must
    # agree, and the episode schedule exactly; the jumps still in flight are not compared
    learned = lambda e: jax.tree.leaves(jax.device_get((e.state.agent, e.state.buffer)))
    for a, b in zip(learned(single), learned(swept), strict=True):
        close = np.isclose(np.asarray(a[0], float), np.asarray(b[0], float), rtol=1e-5, atol=1e-6)
        assert close.mean() >= 0.95, (close.mean(), a.shape)
    for name in ("episodes", "started"):
        assert int(getattr(single.state, name)[0]) == int(getattr(swept.state, name)[0])
    np.testing.assert_array_equal(single.state.slots.index[0], swept.state.slots.index[0])
    actor = lambda e, i: np.asarray(jax.tree.leaves(e.state.agent.actor_params)[0][i])
    assert not np.allclose(actor(swept, 0), actor(swept, 1))
    # the two-agent evaluation (one flat batch of 2 x 24 jumps) scores each agent as the one-agent
    # program scores that agent alone
    both = jax.device_get(swept._programs(swept.state)[1](swept.state.agent.actor_params, swept.hparams))
    alone = single._programs(single.state)[1]
    for i in range(2):
        pick = lambda tree: jax.tree.map(lambda x: x[i:i + 1], tree)
        one = jax.device_get(alone(pick(swept.state.agent.actor_params), pick(swept.hparams)))
        np.testing.assert_allclose(both["mean_reward"][i], one["mean_reward"][0], rtol=1e-4)
    assert abs(both["mean_reward"][0] - both["mean_reward"][1]) > 1e-3 * abs(both["mean_reward"][1])


def test_the_logs_count_the_update_steps_the_program_ran(swept, full_run):
    """``program_update_steps``: the update steps of a chunk's loop, which runs as many per
    iteration as the agent with the most due. One agent runs exactly its own; two agents run at
    least the larger count, and fewer than both counts together whenever they update in the same
    iterations (every chunk after the warm-up here), the same figure in both agents' rows."""
    rows = [list(csv.DictReader(open(os.path.join(swept.run_dir, f"agent_{a:03d}", "metrics.csv")))) for a in range(2)]
    learned = 0
    for first, second in zip(*rows, strict=True):
        ran, due = int(first["program_update_steps"]), (int(first["updates"]), int(second["updates"]))
        assert ran == int(second["program_update_steps"]) and max(due) <= ran <= sum(due)
        if min(due) > 0:
            assert ran < sum(due), (ran, due)
            learned += 1
    assert learned >= 1
    one = list(csv.DictReader(open(os.path.join(full_run[0].run_dir, "agent_000", "metrics.csv"))))
    assert [int(r["program_update_steps"]) for r in one] == [int(r["updates"]) for r in one]
    assert sum(int(r["updates"]) for r in one) > 0


def test_behaviour_cloning_pulls_the_actor_to_the_demonstrations(swept, demos_path):
    """td3.bc_weight swept in one program: a large weight pulls the actor's actions towards the
    demonstrated one (weight 0 is plain GRL: the sweep test). The logged gap is the one recomputed
    from the actor, and the run keeps a copy of the file, so it loads without the original."""
    with np.load(demos_path) as data:  # the demonstrated targets, as the fixture wrote them
        targets = np.asarray(data["targets"], np.float64)
    gaps = []
    for agent in range(2):
        rows = list(csv.DictReader(open(os.path.join(swept.run_dir, f"agent_{agent:03d}", "metrics.csv"))))
        actor = jax.tree.map(lambda x: x[agent], swept.state.agent.actor_params)
        actions = np.asarray(td3.policy(actor, jnp.asarray(np.concatenate(
            [np.broadcast_to(swept.cfg.sim.c0, targets.shape), targets], -1), jnp.float32), swept.cfg.td3))
        gaps.append(np.mean((actions - SHOWN) ** 2))  # recomputed here from the actor
        assert float(rows[-1]["demo_gap"]) == pytest.approx(gaps[-1], rel=1e-4)
    assert gaps[1] < 0.7 * gaps[0], gaps
    away = demos_path + ".away"
    os.rename(demos_path, away)  # the sharding and batch tests use the file again
    try:
        again = Experiment.load(swept.run_dir)
    finally:
        os.rename(away, demos_path)
    np.testing.assert_array_equal(np.asarray(again.demos.actions), np.tile(SHOWN, (64, 1)).astype(np.float32))


def test_sharded_agents_equal_the_single_devicerun_tiny(tmp_path, swept, demos_path):
    """Two agents on two forced host devices give the per-agent results of the unsharded run; the
    sharded run defers its evaluations (a multi-GPU host's default), the unsharded one does not."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", PYTHONPATH=ROOT)
    argv = [sys.executable, os.path.join(ROOT, "train.py"), "--preset", "tiny", "--set", f"train.demonstrations={demos_path}",
            "--set", "train.eval_deferred=true"]
    for spec in SWEPT:
        argv += ["--sweep", spec]
    out = subprocess.run(argv + ["--stop-after", "96", "--run-dir", str(tmp_path / "sharded"), "--no-progress"],
                         env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.load(open(tmp_path / "sharded" / "config.json"))["environment"]["device_count"] == 2
    a = json.load(open(os.path.join(swept.run_dir, "result.json")))["eval"]
    result = json.load(open(tmp_path / "sharded" / "result.json"))
    b = result["eval"]
    assert result["eval_deferred"] and not json.load(open(os.path.join(swept.run_dir, "result.json")))["eval_deferred"]
    for key in ("front_mean_rpe", "back_mean_rpe", "n_feasible"):
        np.testing.assert_allclose(a[key], b[key], rtol=1e-4, err_msg=key)


def test_initial_state_is_each_seeds_own_agent_built_alone(tmp_path):
    """The agents' fresh states come from one compiled vmap over their keys; each must equal the
    agent built op by op from its seed alone (any Python int seed: one beyond 32 bits too). The
    empty slots' settled physics may differ in round-off only (it is replaced at the first refill)."""
    seeds = [3, 2**40 + 7]  # two agents of the tiny preset: the init program of the sweep fixture's run
    experiment = Experiment.create(make_config("tiny"), str(tmp_path / "init"), seeds, sweep_grid([]))
    state = jax.device_get(experiment.initial_state())
    learned = lambda s: (s.agent, s.buffer, s.key, s.target_key)  # everything but the empty slots
    for i, seed in enumerate(seeds):
        alone = jax.device_get(trainer.init_agent(experiment.sim, seed, experiment.cfg))
        for (path, a), b in zip(jax.tree_util.tree_flatten_with_path(learned(alone))[0], jax.tree.leaves(learned(state))):
            np.testing.assert_array_equal(np.asarray(b)[i], np.asarray(a), err_msg=jax.tree_util.keystr(path))
        for a, b in zip(jax.tree.leaves(alone.slots), jax.tree.leaves(state.slots)):
            np.testing.assert_allclose(np.asarray(b)[i], np.asarray(a), rtol=0, atol=1e-12)
    assert not np.array_equal(np.asarray(state.key[0]), np.asarray(state.key[1]))


def test_one_agent_program_matches_agent_0_of_two_to_round_off(tmp_path, demos_path):
    """Batch equals unbatched, in the accurate float64 mode: the 48 warm-up jumps of seed 0 alone
    and of seed 0 beside seed 1 are the same (target, action) pairs and land to round-off (a
    one-agent program compiles with other round-off, so over a long run the two diverge)."""
    one, _ = run_tiny(tmp_path, "one", seeds=(0,), stop_after=48)
    # two seeds with the sweep fixture's demonstrations (unused at bc_weight 0): its compiled program
    two, _ = run_tiny(tmp_path, "two", overrides=[f"train.demonstrations={demos_path}"], seeds=(0, 1), stop_after=48)

    def jumps(experiment):
        data = {k: np.asarray(v[0, :48], np.float64) for k, v in experiment.state.buffer.data.items()}
        order = np.lexsort(np.concatenate([data["obs"], data["action"]], 1).T)
        return {k: v[order] for k, v in data.items()}

    a, b = jumps(one), jumps(two)
    np.testing.assert_array_equal(a["obs"], b["obs"])
    np.testing.assert_array_equal(a["action"], b["action"])
    np.testing.assert_allclose(a["reward"], b["reward"], rtol=1e-9, atol=1e-9)
    assert np.ptp(a["reward"]) > 1.0  # 48 different jumps, not one repeated
