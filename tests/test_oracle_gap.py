"""bench/oracle_gap.py's bookkeeping on made-up per-target numbers: the gap bins and the reward check."""

import os

import numpy as np
import pytest

from jumpjax.task import targets as target_sets
from jumpjax.task.targets import TEST_HEIGHTS, TEST_RADII, back_mask, front_mask

from conftest import load_bench

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
gap = load_bench("oracle_gap")


def test_bins_recover_a_gap_that_grows_with_height_and_the_saturated_actions():
    targets = target_sets.test_grid()
    rng = np.random.default_rng(0)
    oracle = rng.uniform(0.0, 0.08, len(targets))
    height_gap = {z: 0.1 * i for i, z in enumerate(TEST_HEIGHTS)}  # 0, 10, 20, ... points by height
    policy = oracle + np.array([height_gap[min(TEST_HEIGHTS, key=lambda h: abs(h - z))] for z in targets[:, 2]])
    actions = rng.uniform(-0.9, 0.9, (len(targets), 5))
    actions[::7, 2] = 0.99  # r at its upper bound on every 7th target
    out = gap.bins(targets, policy, oracle, actions, c0=None)
    for i, z in enumerate(TEST_HEIGHTS):
        b = out["height"][f"{z:.2f}"]
        assert b["n"] == 121 and abs(b["gap_mean"] - 10.0 * i) < 1e-9
        assert b["oracle_feasible"] == 121 and b["policy_feasible"] == (121 if i == 0 else 0)
    assert sum(b["n"] for b in out["radius"].values()) == 726 and out["radius"][f"{TEST_RADII[0]:.3f}"]["n"] == 6
    centre = np.hypot(targets[:, 0], targets[:, 1]) < 1e-9
    assert out["direction"]["front"]["n"] == int((front_mask(targets) & ~centre).sum())
    assert out["direction"]["back"]["n"] == int((back_mask(targets) & ~centre).sum())
    n_saturated = len(range(0, 726, 7))
    assert out["saturation"]["some |a| > 0.95"]["n"] == n_saturated
    assert out["saturated_dim"]["r"] == {"policy": n_saturated, "policy_at_-1": 0, "policy_at_+1": n_saturated}


def test_reward_check_counts_where_the_reward_ranks_the_accurate_jump_lower():
    policy_rpe = np.array([0.5, 0.5, 0.5, 0.05])
    oracle_rpe = np.array([0.02, 0.02, 0.6, 0.01])
    jumps = lambda reward, landing: dict(reward=np.array(reward, float), landing=np.array(landing, float))
    policy = jumps([10.0, 300.0, 0.0, 900.0], [20.0, 310.0, 5.0, 950.0])
    oracle = jumps([800.0, 200.0, 0.0, 1000.0], [850.0, 260.0, 0.0, 1020.0])
    check = gap.reward_check(policy, oracle, policy_rpe, oracle_rpe)
    assert check["n_oracle_more_accurate"] == 3  # targets 0, 1, 3
    assert check["n_reward_agrees"] == 2 and check["n_reward_prefers_less_accurate_policy_jump"] == 1  # target 1
    assert check["n_oracle_reward_zero"] == 1 and check["n_policy_reward_zero"] == 1
    assert check["penalty_median"]["oracle"] == np.median([50.0, 60.0, 0.0, 20.0])


RUN_25K = os.path.join(ROOT, "results", "cpu_quick_study_25k", "layernorm_noise_decay")
EVAL_25K = os.path.join(ROOT, "results", "cpu_quick_study_25k", "eval_grid_c_layernorm_noise_decay")


def test_actions_csv_gives_the_grid_actions_and_the_runs_robot(tmp_path):
    """--actions-csv: a committed run (config.json, no checkpoint) with its committed per-target
    evaluation stands in for a checkpoint; the actions are the CSV's, row by row, and the robot
    and hyperparameters are the agent's."""
    import csv
    import gzip

    path = os.path.join(EVAL_25K, "targets_ep25000_agent002_mujoco.csv.gz")
    with gzip.open(path, "rt") as f:
        rows = list(csv.DictReader(f))
    source = gap._ActionsFromCsv(RUN_25K, path, agent=2)
    grid = target_sets.test_grid()
    actions = source.act(grid)
    assert actions.shape == (726, 5)
    assert actions[17, 2] == float(rows[17]["action_r"]) and actions[725, 0] == float(rows[725]["action_T_th"])
    assert source.cfg.td3.critic_layernorm is True and source.cfg.sim.ik == "closed_form"
    assert np.isclose(float(source.hparams.td3.expl_noise_final), 0.1) and float(source.hparams.td3.expl_noise_decay) == 23_720
    with pytest.raises(ValueError, match="726-target grid in its order"):
        source.act(grid[::-1])
    bad = tmp_path / "bad.csv"
    bad.write_text("target_x,target_y,target_z,action_T_th\n0,0,0.3,0.1\n")
    with pytest.raises(ValueError, match="action_theta"):
        gap._ActionsFromCsv(RUN_25K, str(bad), agent=0)
