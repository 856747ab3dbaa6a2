"""The GRL training loop: exploration schedule, target stream, learning, resume, sweeps, CLI."""

import collections
import csv
import json
import os
import pickle
import subprocess
import sys
import threading

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import train as train_cli
from jumpjax.agents import td3
from jumpjax.grl import run_logs, trainer
from jumpjax.jump import reward
from jumpjax.runs import checkpoint, program_cache
from jumpjax.grl import experiment as experiment_module
from jumpjax.grl.experiment import Experiment
from jumpjax.runs.run_config import apply_overrides, make_config, sweep_grid
from tiny_runs import leaves, run_tiny

pytestmark = pytest.mark.cpu_seconds(420)  # scheduling only (conftest.py)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_each_target_is_used_for_six_consecutive_episodes():
    cfg = make_config("tiny")
    key = jax.random.PRNGKey(3)
    first = np.asarray(trainer.targets_of(jnp.arange(24), key, cfg))
    second = np.asarray(trainer.targets_of(21 + jnp.arange(24), key, cfg))
    for block in range(4):
        assert np.all(first[6 * block:6 * block + 6] == first[6 * block])
    assert len({tuple(t) for t in first}) == 4
    np.testing.assert_array_equal(second[:3], first[21:24])  # episode j always gets the same target
    assert np.all(second[3] != second[2])
    assert np.all(second[3:9] == second[3])


def test_normalised_observation_is_centred_on_the_configured_c0():
    cfg = make_config("tiny", ["train.normalize_obs=true", "sim.c0=0.01,-0.02,0.26"])
    obs = np.asarray(trainer.Observation.of(cfg).at_start(jnp.array([[0.325, -0.13, 0.5]])))
    # c0 maps to 0 whatever it is; the target by the cylinder's half-ranges (0.65, 0.65, 0.125) around (0, 0, 0.375)
    np.testing.assert_allclose(obs, [[0.0, 0.0, 0.0, 0.5, -0.2, 1.0]], atol=1e-6)
    raw = np.asarray(trainer.Observation.of(make_config("tiny")).at_start(jnp.array([0.325, -0.13, 0.5])))
    np.testing.assert_allclose(raw, [-0.01303, 0.00229, 0.25252, 0.325, -0.13, 0.5], rtol=1e-6)


def test_uniform_warm_up_then_actor_plus_gaussian_noise():
    """Episodes before ``random_episodes`` act uniformly, whatever the actor; later ones act
    around the actor's output with the exploration std 0.4 of the reference."""
    cfg = make_config("tiny", ["train.random_episodes=2000"])
    hp = trainer.make_hparams(cfg)
    obs = trainer.Observation.of(cfg).at_start(jnp.tile(jnp.array([[0.2, 0.1, 0.3]]), (4000, 1)))
    index = jnp.arange(4000)
    actors = [td3.init(jax.random.PRNGKey(s), cfg.td3, trainer.OBS_DIM, trainer.ACT_DIM).actor_params for s in (0, 1)]
    key = jax.random.PRNGKey(5)
    a0, a1 = (np.asarray(trainer.choose_actions(key, p, index, cfg, hp, obs)) for p in actors)
    np.testing.assert_array_equal(a0[:2000], a1[:2000])
    assert np.all(np.abs(a0[:2000]) <= 1) and abs(np.std(a0[:2000]) - 1 / np.sqrt(3)) < 0.02
    assert np.mean(a0[:2000]) == pytest.approx(0.0, abs=0.03)
    residual = a0[2000:] - np.asarray(td3.policy(actors[0], obs[2000:], cfg.td3))
    inside = np.abs(a0[2000:]) < 1
    assert 0.37 < np.std(residual[inside]) < 0.42 and abs(np.mean(residual[inside])) < 0.02
    assert not np.array_equal(a0[2000:], a1[2000:])


@pytest.mark.parametrize("harvested, expected", [(0, 0), (59, 0), (60, 0), (61, 1), (100, 40)])
def test_one_update_per_episode_after_the_warm_up(harvested, expected):
    cfg = make_config("tiny", ["train.random_episodes=60"])
    assert int(trainer.updates_due(jnp.int32(harvested), cfg, cfg.train_params)) == expected


def test_one_agent_runs_without_vmap_so_its_per_agent_cond_stays_a_cond():
    """``per_agent`` is ``vmap`` over the agents' leading axis, except that one agent is run as
    itself: a ``lax.cond`` on an agent's own value (TD3's delayed actor step) then skips the branch
    not taken, where under ``vmap`` it becomes a ``select`` that computes both. Same values either way."""
    def f(x, scale):
        return jax.lax.cond(x[0] > 0, lambda v: v * scale, lambda v: v - 1.0, x), scale + 1.0

    for agents in (1, 3):
        x = (jnp.arange(agents * 2.0).reshape(agents, 2) + 1.0).at[1:2].multiply(-1.0)  # agent 1 takes the other branch
        scale = jnp.arange(agents, dtype=x.dtype) + 2.0
        got = trainer.per_agent(f, x, scale)
        expected = [np.where(np.asarray(x)[:, :1] > 0, np.asarray(x) * np.asarray(scale)[:, None], np.asarray(x) - 1.0),
                    np.asarray(scale) + 1.0]  # by hand
        for g, e in zip(got, expected, strict=True):
            assert g.shape == e.shape
            np.testing.assert_array_equal(g, e)
        primitives = {e.primitive.name for e in jax.make_jaxpr(lambda x, s: trainer.per_agent(f, x, s))(x, scale).jaxpr.eqns}
        assert ("cond" in primitives) == (agents == 1), primitives


def test_training_updates_never_read_the_target_networks():
    """GRL's transitions are all terminal, so ``trainer.gradient_step`` regresses the critic onto
    the reward alone: target networks poisoned with NaN change nothing, and the critic's first
    step is the one towards y = r (recomputed here from the sampled batch)."""
    from jumpjax.agents import replay

    cfg = make_config("tiny")
    hp = trainer.make_hparams(cfg)
    agent = td3.init(jax.random.PRNGKey(0), cfg.td3, trainer.OBS_DIM, trainer.ACT_DIM)
    rng = np.random.default_rng(0)
    example = trainer._example_transition(cfg)
    buffer = replay.insert(replay.init_buffer(64, example), {
        k: jnp.asarray(rng.normal(size=(64,) + v.shape), jnp.float32) for k, v in example.items()})
    key = jax.random.PRNGKey(1)
    step = jax.jit(lambda a: trainer.gradient_step(a, buffer, key, cfg, hp))
    clean, losses = step(agent)
    nan = lambda tree: jax.tree.map(lambda p: p * np.nan, tree)
    poisoned, poisoned_losses = step(agent.replace(target_actor_params=nan(agent.target_actor_params),
                                                   target_critic_params=nan(agent.target_critic_params)))
    for a, b in zip(jax.tree.leaves(clean.critic_params), jax.tree.leaves(poisoned.critic_params), strict=True):
        np.testing.assert_array_equal(a, b)
    # the loss is the MSE to the sampled rewards themselves (done is random here, and ignored)
    batch = replay.sample(buffer, jax.random.split(key)[0], cfg.td3.batch_size)
    q = td3.critic_values(agent.critic_params, batch["obs"], batch["action"], cfg.td3)[0]
    np.testing.assert_allclose(losses["critic_loss"], np.mean((np.asarray(q) - np.asarray(batch["reward"])) ** 2),
                               rtol=1e-5)
    assert poisoned_losses["critic_loss"] == losses["critic_loss"]


def test_update_ratio_is_traced_per_agent():
    """``train.updates_per_episode`` is a traced field: agents of one program may differ in it
    (floor((harvested - warm-up) * ratio), here 40 beyond the warm-up)."""
    cfg = make_config("tiny", ["train.random_episodes=60"])
    ratios = [0.5, 1.0, 2.0, 4.0, 0.05]
    hps = [trainer.make_hparams(apply_overrides(cfg, {"train.updates_per_episode": r})) for r in ratios]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *[h.train for h in hps])
    due = jax.jit(jax.vmap(lambda p: trainer.updates_due(jnp.int32(100), cfg, p)))(stacked)
    np.testing.assert_array_equal(np.asarray(due), [20, 40, 80, 160, 2])
    with pytest.raises(ValueError, match="updates_per_episode"):
        make_config("tiny", ["train.updates_per_episode=-1"])


def _evaluations_and_saves(tc):
    bounds, previous, evals, saves = tc.boundaries(), 0, [], []
    milestones = {m for m in tc.checkpoint_episodes if m <= tc.episodes} | {tc.episodes}
    for b in bounds:
        if run_logs.due(previous, b, tc.eval_every, milestones, tc.episodes):
            evals.append(b)
        if run_logs.due(previous, b, tc.checkpoint_every, milestones, tc.episodes):
            saves.append(b)
        previous = b
    return evals, saves, milestones


@pytest.mark.parametrize("preset, episodes, saves", [("quick", 5000, [2000, 4000, 5000]),
                                                     ("cpu_study", 12_000, [4000, 8000, 12_000])])
def test_cpu_presets_keep_125_slots_and_evaluate_the_grid_once_at_the_end(preset, episodes, saves):
    """The CPU presets' pool size (chosen on held-out targets, BENCHMARKS.md "Pool slots"), fast
    mode with the closed-form IK, and one grid evaluation at the end, with rolling checkpoints."""
    cfg = make_config(preset)
    tc = cfg.train
    assert (tc.batch_jumps, tc.episodes, tc.eval_targets, cfg.sim.ik) == (125, episodes, "grid", "closed_form")
    assert (cfg.sim.float64, cfg.sim.solver_iterations) == (False, 3)
    evals, rolling, milestones = _evaluations_and_saves(tc)
    assert evals == [episodes] and rolling == saves and milestones == {episodes}


@pytest.mark.parametrize("preset", ["paper", "fast", "best", "dr"])
def test_gpu_presets_take_5000_slots_and_defer_their_evaluations_where_the_cpu_does_not(preset):
    """The backend's defaults (run_config.BACKEND_DEFAULTS) fill what the GPU presets leave open:
    B 5000, 5000-episode chunks and the milestone evaluations deferred to one rollout at the end;
    the CPU keeps the preset's own values, and an override wins on either."""
    gpu, cpu = make_config(preset, backend="gpu").train, make_config(preset, backend="cpu").train
    assert (gpu.batch_jumps, gpu.chunk_episodes, gpu.eval_deferred) == (5000, 5000, True)
    assert (cpu.batch_jumps, cpu.chunk_episodes, cpu.eval_deferred) == (1000, 1000, False)
    assert not make_config(preset, ["train.eval_deferred=false"], backend="gpu").train.eval_deferred
    assert not make_config("quick", backend="gpu").train.eval_deferred  # a CPU preset keeps its own
    # several agents' updates: vmapped on a GPU, in turn on a CPU (the CPU presets too, on either)
    assert (gpu.agent_updates, cpu.agent_updates) == ("vmapped", "sequential")
    assert make_config("quick", backend="gpu").train.agent_updates == "sequential"
    assert make_config("tiny").train.agent_updates == "vmapped"  # the dataclass's default, which old run dirs load
    with pytest.raises(ValueError, match="eval_deferred"):
        make_config(preset, ["train.eval_deferred=maybe"])


def test_quick_preset_is_cpu_study_with_bests_learning_settings():
    """quick = cpu_study's simulator and pool with best's learning settings (LayerNorm, the noise
    decaying to 0.1 over quick's own learned episodes); cpu_study keeps the reference's."""
    quick, study, best = make_config("quick"), make_config("cpu_study"), make_config("best")
    assert quick.sim == study.sim and quick.sim_params == study.sim_params
    assert quick.td3 == best.td3 and quick.td3.critic_layernorm and not study.td3.critic_layernorm
    assert quick.td3_hparams.expl_noise_final == best.td3_hparams.expl_noise_final == 0.1
    assert quick.td3_hparams.expl_noise_decay == 5000 - quick.train.random_episodes == 3720
    assert study.td3_hparams == make_config("paper").td3_hparams


def test_pool_chunk_stops_at_exact_counts_and_holds_the_warm_up(tmp_path):
    """A chunk ends at exactly its episode count; no learned episode starts before the whole
    warm-up has been harvested; the buffer holds each harvested episode once. (The tiny preset:
    48 warm-up episodes, 24 slots, K = 10; the run's own compiled program.)"""
    cfg = make_config("tiny")
    assert (cfg.train.random_episodes, cfg.train.batch_jumps, cfg.train.pool_steps) == (48, 24, 10)
    experiment = Experiment.create(cfg, str(tmp_path / "chunks"), [0], sweep_grid([]))
    state = experiment.initial_state()
    chunk, _ = experiment._programs(state)
    state, sums = chunk(state, experiment.hparams, np.int32(48), experiment.demos)
    assert int(state.episodes[0]) == 48 and int(sums["harvested"][0]) == 48
    assert int(state.started[0]) == 48  # 24 slots, but episode 48 waits for the warm-up to end
    assert int(state.buffer.size[0]) == 48 and int(sums["updates"][0]) == 0
    state, sums = chunk(state, experiment.hparams, np.int32(55), experiment.demos)
    assert int(state.episodes[0]) == 55 and int(state.buffer.size[0]) == 55 and int(sums["updates"][0]) == 7
    assert int(state.started[0]) >= 55
    rewards = np.asarray(state.buffer.data["reward"][0, :55])
    assert np.all(np.isfinite(rewards)) and np.all(rewards >= 0)
    assert int(sums["useful_steps"][0]) <= int(sums["computed_steps"][0])


@pytest.mark.parametrize("previous, boundary, due", [(0, 48, False), (48, 100, True), (100, 150, False),
                                                    (150, 200, True), (200, 220, True), (220, 230, True)])
def test_cadence_every_multiple_every_mark_and_the_end(previous, boundary, due):
    # every 100 episodes, at the mark 220, and at the end 230
    assert run_logs.due(previous, boundary, 100, marks={220}, end=230) is due


def test_run_directory_contents(full_run):
    experiment, result = full_run
    config = json.load(open(os.path.join(experiment.run_dir, "config.json")))
    assert {"jax", "mujoco", "mjx", "jumpjax", "device"} <= set(config["environment"])
    agent_dir = os.path.join(experiment.run_dir, "agent_000")
    rows = list(csv.DictReader(open(os.path.join(agent_dir, "metrics.csv"))))
    assert len(rows) == 144 // 48
    # the columns are the logs' keys: every weighted cost term, and the evaluation's summary
    assert {f"cost_{name}" for name in reward.COST_NAMES} | {"landing", "eval_front_mean_rpe", "eval_n_feasible"} <= set(rows[0])
    for row in rows:  # reward = max(0, R_lt - sum of the weighted terms), so on means: L - P <= reward <= L
        landing, penalty = float(row["landing"]), sum(float(row[f"cost_{n}"]) for n in reward.COST_NAMES)
        assert landing - penalty - 1e-6 <= float(row["reward"]) <= landing + 1e-6
        assert float(row["cost_no_touchdown"]) == pytest.approx(10.0 * 100.0 * (1 - float(row["touchdown"])), rel=1e-5)
    assert checkpoint.steps(os.path.join(agent_dir, "checkpoints")) == [48, 96, 144]
    assert any(f.startswith("events") for f in os.listdir(os.path.join(agent_dir, "tensorboard")))
    assert result["episodes"] == 144 and result["compile_s"] > 0
    # 3 evaluations (every 48 episodes) and 3 checkpoints: timed apart, evaluations inside train_s
    assert 0 < result["eval_s"] < result["train_s"] and result["checkpoint_s"] > 0
    assert result["init_s"] > 0 and result["log_s"] > 0


def test_tensorboard_logger_does_not_import_torch_but_leaves_it_importable(tmp_path):
    """tensorboardX imports torch when it can (10 s on the GPU image): the logger's import blocks
    it, and torch stays importable afterwards. A fake torch on the path records any import."""
    fake = tmp_path / "torch"
    fake.mkdir()
    (fake / "__init__.py").write_text(f"open({str(tmp_path / 'imported')!r}, 'a').write('x')\nTensor = object\n")
    code = ("import sys; from jumpjax.grl import run_logs; W = run_logs.summary_writer_class(); "
            "assert W.__name__ == 'SummaryWriter'; assert 'torch' not in sys.modules; "
            "import os, torch; print(os.path.exists(sys.argv[1]))")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), os.getcwd(), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "imported")], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "True"  # imported by us afterwards, not by tensorboardX
    assert (tmp_path / "imported").read_text() == "x"  # once


def test_jumpjax_imports_mjx_without_networkx_but_leaves_it_importable(tmp_path):
    """trimesh (mujoco.mjx's mesh code) imports networkx when it can (1 s on the GPU image):
    jumpjax's import blocks it, the simulator still builds, and networkx imports afterwards."""
    fake = tmp_path / "networkx"
    fake.mkdir()
    (fake / "__init__.py").write_text(f"open({str(tmp_path / 'imported')!r}, 'a').write('x')\n")
    code = ("import sys, jumpjax, trimesh; assert 'networkx' not in sys.modules; "
            "jumpjax.Simulator(jumpjax.SimConfig(float64=False)); import os, networkx; print(os.path.exists(sys.argv[1]))")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), os.getcwd(), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "imported")], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "True"  # imported by us afterwards, not by trimesh
    assert (tmp_path / "imported").read_text() == "x"


def test_imports_without_blocks_only_in_the_block_and_only_what_is_not_imported():
    from jumpjax.runs import imports

    with imports.without("jumpjax_no_such_module", "json"):
        with pytest.raises(ImportError):
            import jumpjax_no_such_module  # noqa: F401
        import json  # already imported: untouched
        assert json.dumps([1]) == "[1]"
    assert "jumpjax_no_such_module" not in sys.modules  # the marker is gone again


def test_time_line_splits_the_wall_clock_into_its_phases():
    result = dict(init_s=3.5, compile_s=8.0, train_s=60.0, eval_s=11.5, checkpoint_s=2.25, log_s=0.5)
    line = train_cli.time_line(91.0, 9.0, result)
    # other = 91 - 9 - 3.5 - 8 - 60 - 2.25 - 0.5; training without its evaluations = 60 - 11.5
    assert line == ("wall 91.0 s: start-up 9.0 s, initial state 3.5 s, compile 8.0 s, training 48.5 s + "
                    "evaluations 11.5 s, checkpoints 2.2 s, logs 0.5 s, other 7.8 s")


def test_deferred_evaluations_score_each_milestone_as_the_inline_ones(tmp_path, full_run):
    """train.eval_deferred keeps a copy of the actors at each due evaluation and scores them all in
    one rollout after the last chunk: the same training rows, and each row's evaluation equal to
    the one run between chunks (full_run: at 48, 96 and 144 episodes)."""
    experiment, result = run_tiny(tmp_path, "deferred", overrides=["train.eval_deferred=true"])
    assert experiment.evaluation_plan(0, 144) == [48, 96, 144] and result["eval_deferred"]
    read = lambda e: list(csv.DictReader(open(os.path.join(e.run_dir, "agent_000", "metrics.csv"))))
    inline, deferred = read(full_run[0]), read(experiment)
    assert [r["episodes"] for r in deferred] == ["48", "96", "144"]
    for a, b in zip(inline, deferred, strict=True):
        assert set(a) == set(b)
        for key in a:
            if key.startswith("eval_"):
                np.testing.assert_allclose(float(b[key]), float(a[key]), rtol=1e-9, err_msg=key)
            elif key != "wall_s":
                assert a[key] == b[key], key
    assert len({r["eval_front_mean_rpe"] for r in deferred}) == 3  # three snapshots, not one thrice
    np.testing.assert_allclose(result["eval"]["front_mean_rpe"], full_run[1]["eval"]["front_mean_rpe"], rtol=1e-9)
    with pytest.raises(ValueError, match="no row"):  # a late evaluation needs the row it belongs to
        logger = run_logs.CsvLogger(experiment.run, 0)
        logger(run_logs.LogRow(48, 0.0, {}, {"n_feasible": np.array([1])}, late=True))


class _RowRecorder:
    """A logger that records each row's (episodes, late) and the thread that handed it over."""

    def __init__(self):
        self.rows, self.threads = [], set()

    def __call__(self, row):
        self.rows.append((row.episodes, row.late))
        self.threads.add(threading.current_thread().name)

    def close(self):
        pass


def test_log_rows_reach_the_loggers_in_order_from_the_writer_thread_and_their_errors_surface(tmp_path, full_run):
    """Rows go to the loggers in order, from the writer thread (with the checkpoints), late rows
    last; a logger that fails makes train raise once the run's files are written."""
    recorder = _RowRecorder()
    cfg = make_config("tiny", ["train.eval_deferred=true"])
    Experiment.create(cfg, str(tmp_path / "rows"), [0], sweep_grid([])).train(progress=False, loggers=[recorder])
    assert recorder.rows == [(48, False), (96, False), (144, False), (48, True), (96, True), (144, True)]
    assert recorder.threads and all(name.startswith("jumpjax-writer") for name in recorder.threads)

    class Failing(_RowRecorder):
        def __call__(self, row):
            raise OSError("disk full")

    bad = Experiment.create(make_config("tiny"), str(tmp_path / "bad"), [0], sweep_grid([]))
    with pytest.raises(OSError, match="disk full"):
        bad.train(progress=False, loggers=[Failing()])
    assert checkpoint.steps(os.path.join(bad.run_dir, "agent_000", "checkpoints")) == [48, 96, 144]


def test_resume_is_bit_identical(tmp_path, full_run):
    _, result = run_tiny(tmp_path, "split", stop_after=96)
    assert result["episodes"] == 96
    resumed, _ = run_tiny(tmp_path, "split", resume=True)
    straight, _ = full_run
    for a, b in zip(leaves(straight.state), leaves(resumed.state)):
        np.testing.assert_array_equal(a, b)
    rows = open(os.path.join(resumed.run_dir, "agent_000", "metrics.csv")).read().strip().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["48", "96", "144"]


def test_a_run_resumed_on_a_chunk_loaded_from_the_program_cache_is_bit_identical(tmp_path, full_run, monkeypatch):
    """The training chunk traced, exported and stored, then loaded into a fresh program table
    (``program_cache``, what a warm ``train.py`` does) and resumed from a checkpoint, trains the
    same bits as the traced program run straight through."""
    split, result = run_tiny(tmp_path, "split", stop_after=96)
    assert result["chunk_loaded"] is False  # the cache is off unless a caller turns it on
    with program_cache.enabled(str(tmp_path / "programs")) as where:
        monkeypatch.setattr(experiment_module, "_PROGRAMS", collections.OrderedDict())
        stored = Experiment.load(split.run_dir)
        stored._programs(stored.restore(96))  # traced, exported and stored
        assert not stored.chunk_loaded and len(os.listdir(where)) == 1
        monkeypatch.setattr(experiment_module, "_PROGRAMS", collections.OrderedDict())
        resumed, result = run_tiny(tmp_path, "split", resume=True)
    assert result["chunk_loaded"] is True and result["episodes"] == 144
    straight, _ = full_run
    for a, b in zip(leaves(straight.state), leaves(resumed.state)):
        np.testing.assert_array_equal(a, b)
    rows = lambda e: [r.split(",")[:1] + r.split(",")[2:] for r in  # every column but the wall clock
                      open(os.path.join(e.run_dir, "agent_000", "metrics.csv")).read().strip().splitlines()]
    assert rows(resumed) == rows(straight)


def test_a_fresh_run_on_the_cached_shapes_of_its_state_is_bit_identical(tmp_path, full_run):
    """A warm run reads the initial state's shapes from the program cache (``program_cache.shapes``)
    and traces the state in its thread: it trains the same bits as a run that traced it first. A
    cached entry that the programs cannot take is removed, with a clear error."""
    with program_cache.enabled(str(tmp_path / "programs")) as where:
        first, _ = run_tiny(tmp_path, "first")  # stores the shapes
        assert any(name.startswith("state-") for name in os.listdir(where))
        calls = []
        real = program_cache.shapes
        def spy(*args):
            out = real(*args)
            calls.append(out[1])
            return out
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(program_cache, "shapes", spy)
            warm, result = run_tiny(tmp_path, "warm")
        assert calls == [True] and result["init_total_s"] > 0
        straight, _ = full_run
        for a, b in zip(leaves(straight.state), leaves(warm.state), strict=True):
            np.testing.assert_array_equal(a, b)
        rows = lambda e: [r.split(",")[:1] + r.split(",")[2:] for r in
                          open(os.path.join(e.run_dir, "agent_000", "metrics.csv")).read().strip().splitlines()]
        assert rows(warm) == rows(straight) == rows(first)
        # a stale entry is removed, with a clear error, when the programs cannot take its shapes...
        path = program_cache.entry_path("state", warm._state_key(warm._keys()))
        real_programs = Experiment._programs

        def cannot_take(self, state):
            raise TypeError("the programs' inputs are not these")
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(Experiment, "_programs", cannot_take)
            with pytest.raises(RuntimeError, match="shapes of the initial state are not the state's: the entry is removed"):
                run_tiny(tmp_path, "stale")
        assert not os.path.exists(path)
        # ...and when the state built does not have them (here the programs get the true shapes)
        true = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), warm.state)
        program_cache.shapes("state", warm._state_key(warm._keys()),
                             lambda: true.replace(episodes=jax.ShapeDtypeStruct(true.episodes.shape, jnp.float32)))
        assert os.path.exists(path)
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(Experiment, "_programs", lambda self, state: real_programs(self, self._abstract_state(true)))
            with pytest.raises(RuntimeError, match="shapes of the initial state are not the state's: the entry is removed"):
                run_tiny(tmp_path, "stale2")
        assert not os.path.exists(path)


def test_one_compiled_program_per_configuration_and_process(tmp_path):
    """Experiments share compiled programs only where nothing they depend on differs: other traced
    values (sweep members, a learning rate, a reward weight) share them; another network width,
    other eval targets or more agents do not. (That sharing is correct is what the resume and the
    sweep tests check: they run on shared programs.)"""
    def key(name, overrides=(), sweep=("td3.lr=1e-4,1e-3",)):
        e = Experiment.create(make_config("tiny", list(overrides)), str(tmp_path / name), [0], sweep_grid(list(sweep)))
        return e._program_key(e.state_shapes())
    base = key("a")
    assert key("b", sweep=("td3.lr=3e-4,1e-2",)) == base
    assert key("b2", ["td3.lr=1e-3", "sim.kp=12"]) == base
    assert key("c", ["td3.hidden=32"]) != base
    assert key("d", ["train.eval_targets=random:24:1"]) != base
    assert key("e", sweep=("td3.lr=1e-4,1e-3,1e-2",)) != base


def test_corrupt_and_incompatible_checkpoints_get_clear_errors(tmp_path):
    experiment, _ = run_tiny(tmp_path, "broken", stop_after=48)
    step_dir = os.path.join(experiment.run_dir, "agent_000", "checkpoints", "48")
    config_path = os.path.join(experiment.run_dir, "config.json")
    config = json.load(open(config_path))
    config["td3"]["hidden"] = 32  # a network of another size than the one saved
    json.dump(config, open(config_path, "w"))
    with pytest.raises(checkpoint.CheckpointError, match="incompatible|does not match"):
        Experiment.load(experiment.run_dir).train(resume=True, progress=False)
    config["td3"]["hidden"] = 16
    json.dump(config, open(config_path, "w"))
    for root, _, files in os.walk(step_dir):
        for name in files:
            with open(os.path.join(root, name), "wb") as f:
                f.write(b"garbage")
    with pytest.raises(checkpoint.CheckpointError, match="corrupt"):
        Experiment.load(experiment.run_dir).train(resume=True, progress=False)


@pytest.mark.parametrize("argv, message", [
    (["--set", "td3.lrr=1e-4"], "unknown config field td3.lrr"),
    (["--set", "td3.lr=fast"], "bad value for td3.lr"),
    (["--set", "lr=1e-4"], "section.field=value"),
    (["--sweep", "td3.hidden=64,128"], "static"),
    (["--preset", "huge"], "unknown preset"),
    (["--set", "train.pool_steps=0"], "train.pool_steps must be a positive int"),
])
def test_cli_rejects_bad_overrides(tmp_path, capsys, argv, message):
    assert train_cli.main(argv + ["--run-dir", str(tmp_path / "x")]) == 2
    assert message in capsys.readouterr().err


def test_resume_keeps_the_saved_precision(tmp_path):
    (tmp_path / "config.json").write_text(json.dumps({"sim": {"float64": False}}))
    assert train_cli._saved_float32(str(tmp_path))
    (tmp_path / "config.json").write_text(json.dumps({"sim": {"float64": True}}))
    assert not train_cli._saved_float32(str(tmp_path))
    assert not train_cli._saved_float32(str(tmp_path / "missing"))


LEARN_OVERRIDES = ["train.episodes=1500", "train.batch_jumps=250", "train.chunk_episodes=500", "train.eval_every=1500",
                   "train.random_episodes=500", "td3.hidden=64", "td3.lr=1e-3", "train.checkpoint_episodes=1500",
                   "train.eval_targets=random:120:123", "train.eval_accurate=false"]


def test_quick_preset_learns_over_the_random_policy_with_layernorm_and_its_schedule(tmp_path):
    """A real learning signal at CI size, on the README's ``quick`` preset (the cpu_study statics with
    best's learning settings) shrunk by LEARN_OVERRIDES: after 1,500 episodes the deterministic policy
    earns, on 120 held-out training-cylinder targets (the run's own evaluation), more than three times
    the mean reward of the 500 uniform-random warm-up jumps that the buffer holds (measured: 146.8
    against 16.7, 8.8 times, with the unrolled Cholesky; 98.3, 5.9 times, with the library's; at 1,000
    episodes 4.5 times, and with a 250-episode warm-up 1.6 times). The same run trains with
    one update per learned episode and finite losses, its critic carries LayerNorm scale and bias that
    training moved from their init (1, 0), the actor none, and the run records best's schedule
    rescaled to its own 1,000 learned episodes. (One program for both checks: LayerNorm is static.)"""
    experiment, result = run_tiny(tmp_path, "learn", preset="quick", overrides=LEARN_OVERRIDES)
    buffer = experiment.state.buffer
    assert int(buffer.size[0]) == 1500
    # the warm-up episodes come first in the buffer (no learned episode starts before they end)
    random_reward = float(np.mean(np.asarray(buffer.data["reward"][0, :500])))
    learned_reward = result["eval"]["mean_reward"][0]
    # the reward is the objective; RPE needs more episodes (after 1,500 many targets still abort)
    assert learned_reward > 3 * random_reward > 0, (learned_reward, random_reward)
    with open(tmp_path / "learn" / "agent_000" / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert int(rows[-1]["episodes"]) == 1500
    assert sum(int(r["updates"]) for r in rows) == 1500 - 500
    assert all(np.isfinite(float(r["critic_loss"])) for r in rows if int(r["updates"]) > 0)
    agent = experiment.state.agent
    critic, actor = agent.critic_params["params"], agent.actor_params["params"]
    assert sorted(k for k in critic if k.startswith("LayerNorm")) == ["LayerNorm_0", "LayerNorm_1", "LayerNorm_2"]
    assert not any(k.startswith("LayerNorm") for k in actor)
    scale, bias = np.asarray(critic["LayerNorm_1"]["scale"]), np.asarray(critic["LayerNorm_1"]["bias"])
    assert np.all(np.isfinite(scale)) and not np.allclose(scale, 1.0) and not np.allclose(bias, 0.0)
    saved = json.load(open(tmp_path / "learn" / "config.json"))
    assert saved["td3"]["critic_layernorm"] is True
    assert (saved["td3_hparams"]["expl_noise"], saved["td3_hparams"]["expl_noise_final"],
            saved["td3_hparams"]["expl_noise_decay"], saved["train_params"]["updates_per_episode"]) == (0.4, 0.1, 1000.0, 1.0)


@pytest.mark.parametrize("when", ["now", "background", "beside", "lazy"])
def test_evaluation_program_compiled_in_the_background_gives_the_same_answers_and_errors(when):
    """The evaluation program of an accelerator run compiles in a thread (a CPU run's in a thread
    beside the chunk's compile, awaited before training; a deferred run's per-chunk one only if
    called); either way the first call returns the compiled program's result, and a compile error
    surfaces there, not silently."""
    from jumpjax.grl.experiment import _Compiling

    f = jax.jit(lambda x, y: jnp.sin(x) @ y)
    x, y = jnp.arange(6.0).reshape(2, 3), jnp.ones((3, 4))
    shapes = [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in (x, y)]
    calls = []
    program = _Compiling(lambda: calls.append(1) or f.lower(*shapes).compile(), when)
    assert program.background is (when == "background")
    if when == "lazy":
        assert not program.compiled and not calls  # nothing compiled until it is used
    np.testing.assert_array_equal(np.asarray(program(x, y)), np.asarray(jnp.sin(x) @ y))
    assert program.compile_s > 0 and program.compiled and calls == [1]  # compiled once
    bad = lambda: f.lower(jax.ShapeDtypeStruct((2, 3), jnp.float32), jax.ShapeDtypeStruct((4, 4), jnp.float32)).compile()
    if when == "now":
        with pytest.raises(TypeError, match="dot_general"):
            _Compiling(bad, when)  # at once
    else:
        program = _Compiling(bad, when)
        with pytest.raises(TypeError, match="dot_general"):
            program(x, y)  # at the call
    with pytest.raises(ValueError, match="when must be"):
        _Compiling(bad, "soon")


def test_only_the_gpu_compiles_the_initial_state_and_the_evaluations_without_autotuning():
    from jumpjax.grl.experiment import quick_compile_options

    assert quick_compile_options("gpu") == {"xla_gpu_autotune_level": 0}
    assert quick_compile_options("cpu") is None  # the CPU's programs are compiled as before
    jax.jit(lambda x: x + 1).lower(1.0).compile(quick_compile_options("cpu"))  # accepted as it is
    # a real XLA debug option (a misspelt one is refused at compile time, on any backend)
    jax.jit(lambda x: x + 2).lower(1.0).compile(quick_compile_options("gpu"))
    with pytest.raises(Exception, match="xla_gpu_autotune_levl"):
        jax.jit(lambda x: x + 3).lower(1.0).compile({"xla_gpu_autotune_levl": 0})


def test_a_run_starts_without_importing_orbax():
    """orbax loads at the first checkpoint, in the writer thread, not in a run's start-up."""
    code = ("import sys, train; from jumpjax.grl.experiment import Experiment; from jumpjax.grl import run_logs; "
            "from jumpjax.runs import checkpoint; print(sorted(m for m in sys.modules if m.startswith('orbax')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
    assert checkpoint.steps(os.path.join(ROOT, "no such folder")) == []  # needs no orbax either
