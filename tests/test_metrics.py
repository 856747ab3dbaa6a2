"""Metrics (RPE, summaries, action statistics) and the paper's published results.

The paper figures below come from reference-implementation.md sections 8-9 and
the paper-results README; the files are copied into tests/data/paper_results
so these tests run without the shared reference folder.
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jumpjax.evaluation import paper_results
from jumpjax.task import metrics, targets
from jumpjax.jump import planner

PAPER_DATA = Path(__file__).parent / "data" / "paper_results"

# episodes: (front %, back %, feasible, mean %, median %), default network (256-512-256).
PAPER_CURVE_256 = {
    12000: (42.97, 42.92, 125, 51.3, 39.4),
    25000: (27.42, 31.21, 191, 40.1, 25.8),
    50000: (20.66, 25.64, 249, 34.0, 17.1),
    75000: (18.74, 24.38, 261, 33.3, 15.2),
    100000: (16.99, 19.25, 316, 31.2, 11.9),
}
# episodes: (front %, back %, feasible), half network (128-256-128).
PAPER_CURVE_128 = {
    12000: (45.98, 41.70, 74),
    25000: (28.08, 32.23, 222),
    50000: (28.20, 21.69, 274),
    75000: (18.83, 18.33, 356),
    100000: (18.91, 16.68, 350),
}


def test_rpe_is_landing_error_over_jump_length():
    c0 = np.zeros(3)
    c_tg = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 2.0]])
    c_end = np.array([[3.0, 4.0, 1.0], [0.0, 0.0, 2.0]])
    np.testing.assert_allclose(metrics.rpe(c_end, c_tg, c0), [0.2, 0.0])


def test_rpe_defaults_to_the_reference_initial_com():
    c_tg = targets.C0_REFERENCE + np.array([0.6, 0.0, 0.8])  # jump length 1.0
    c_end = c_tg + np.array([0.0, 0.05, 0.0])
    np.testing.assert_allclose(metrics.rpe(c_end, c_tg), 0.05)
    np.testing.assert_allclose(targets.C0_REFERENCE, [-0.01303, 0.00229, 0.25252])


def test_rpe_runs_jitted_on_jax_arrays():
    c_tg = np.array([[0.5, 0.1, 0.3], [-0.2, 0.3, 0.45]])
    c_end = c_tg + 0.01
    expected = metrics.rpe(c_end, c_tg)
    jitted = jax.jit(metrics.rpe)(jnp.asarray(c_end), jnp.asarray(c_tg))
    assert isinstance(jitted, jax.Array)
    np.testing.assert_allclose(jitted, expected, rtol=1e-5)


# front (x > 0), back (x < 0), centre (both), outside the ring, above the top height
SYNTHETIC_TARGETS = np.array(
    [[0.3, 0.1, 0.3], [-0.3, 0.1, 0.3], [0.0, 0.0, 0.4], [0.7, 0.0, 0.3], [-0.2, 0.0, 0.6]]
)
SYNTHETIC_RPE = np.array([0.10, 0.30, 0.05, 0.02, 0.50])


def test_summarize_hand_computed_example():
    summary = metrics.summarize(SYNTHETIC_RPE, SYNTHETIC_TARGETS)
    assert summary == pytest.approx(
        {
            "front_mean_rpe": 7.5,  # (10 + 5) / 2
            "back_mean_rpe": 17.5,  # (30 + 5) / 2
            "mean_rpe": 19.4,
            "median_rpe": 10.0,
            "n_feasible": 3,  # 0.10 counts (<=), 0.05, 0.02
            "n_front": 2,
            "n_back": 2,
            "n_nonfinite": 0,
        }
    )
    assert isinstance(summary["n_feasible"], int) and isinstance(summary["mean_rpe"], float)


def test_summarize_leaves_infinite_errors_out_of_means():
    rpe = SYNTHETIC_RPE.copy()
    rpe[2] = np.inf
    summary = metrics.summarize(rpe, SYNTHETIC_TARGETS)
    assert summary["front_mean_rpe"] == pytest.approx(10.0)
    assert summary["back_mean_rpe"] == pytest.approx(30.0)
    assert summary["mean_rpe"] == pytest.approx(23.0)
    assert summary["median_rpe"] == pytest.approx(20.0)
    assert (summary["n_feasible"], summary["n_nonfinite"]) == (2, 1)


def test_summarize_jitted_matches_numpy():
    expected = metrics.summarize(SYNTHETIC_RPE, SYNTHETIC_TARGETS)
    summary = jax.jit(metrics.summarize)(jnp.asarray(SYNTHETIC_RPE), jnp.asarray(SYNTHETIC_TARGETS))
    assert all(isinstance(value, jax.Array) for value in summary.values())
    assert {name: float(value) for name, value in summary.items()} == pytest.approx(expected, rel=1e-5)


def test_summarize_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="does not match"):
        metrics.summarize(SYNTHETIC_RPE[:4], SYNTHETIC_TARGETS)


def test_action_stats_hand_computed():
    actions = np.array(
        [
            [0.3, np.pi / 4, 0.32, np.pi / 6, 1.0],
            [0.5, np.pi / 3, 0.3195, np.pi / 4, 2.0],
            [0.9, np.pi / 2, 0.28, np.pi / 3, 3.0],
        ]
    )
    stats = metrics.action_stats(actions)
    assert stats == pytest.approx(
        {
            "t_th_median": 0.5,
            "t_th_min": 0.3,
            "t_th_max": 0.9,
            "theta_median_deg": 60.0,
            "r_at_upper_fraction": 2 / 3,
            "theta_v_median_deg": 45.0,
            "r_v_median": 2.0,
            "r_v_min": 1.0,
            "r_v_max": 3.0,
        }
    )
    assert metrics.action_stats(actions, r_tol=1e-4)["r_at_upper_fraction"] == pytest.approx(1 / 3)
    with pytest.raises(ValueError, match=r"\(N, 5\)"):
        metrics.action_stats(actions[:, :4])


@pytest.fixture(scope="module")
def grl_100k():
    return paper_results.load_grl(PAPER_DATA / "grl_L256_ep100000.csv")


def test_load_grl_parses_every_row_including_wrapped_ones(grl_100k):
    assert {name: value.shape for name, value in grl_100k.items()} == {
        "c0": (726, 3),
        "target": (726, 3),
        "action": (726, 5),
        "c_end": (726, 3),
        "reward": (726,),
    }
    np.testing.assert_allclose(grl_100k["target"], targets.test_grid(), atol=1e-8)
    np.testing.assert_array_equal(grl_100k["c0"], np.broadcast_to(targets.C0_REFERENCE, (726, 3)))
    assert np.all(np.abs(grl_100k["action"]) <= 1.0)
    # Section 9: mean reward 294, 188 zero-reward episodes, best 1968.
    assert round(grl_100k["reward"].mean()) == 294
    assert np.sum(grl_100k["reward"] == 0) == 188
    assert round(grl_100k["reward"].max()) == 1968


def test_load_grl_joins_wrapped_rows_quoted_or_not(tmp_path):
    path = tmp_path / "wrapped.csv"
    path.write_text(
        "state,action,next_state,reward,done\n"
        '"[1. 2. 3.\n 4. 5. 6.]",[0.1 0.2 0.3 0.4 0.5],"[7. 8. 9.\n 4. 5. 6.]",[10.5],[1.]\n'
        "[1. 2. 3. 4.\n 5. 6.],[0.1 0.2 0.3\n 0.4 0.5],[7. 8. 9. 4. 5. 6.],[-1e+01],[1.]\n"
    )
    run = paper_results.load_grl(path)
    np.testing.assert_array_equal(run["target"], [[4, 5, 6], [4, 5, 6]])
    np.testing.assert_array_equal(run["c_end"], [[7, 8, 9], [7, 8, 9]])
    np.testing.assert_array_equal(run["action"][1], [0.1, 0.2, 0.3, 0.4, 0.5])
    np.testing.assert_array_equal(run["reward"], [10.5, -10.0])


@pytest.mark.parametrize(
    "body, problem",
    [
        ("[1. 2. 3. 4. 5. 6.],[1. 2. 3. 4. 5.],[1. 2. 3. 4. 5. 6.],[0.]\n", "line 2: 4 fields, expected 5"),
        ("[1. 2. 3. 4. 5. 6.],[1. 2. 3. 4. 5.],[1. 2. 3. 4. 5. 6.],[x],[1.]\n", "line 2: non-numeric field '[x]'"),
        ("[1. 2. 3. 4. 5. 6.],[1. 2. 3. 4. 5.],[1. 2. 3.\n", "line 2: unclosed bracket"),
        ("", "no data rows"),
    ],
)
def test_load_grl_rejects_malformed_files(tmp_path, body, problem):
    path = tmp_path / "bad.csv"
    path.write_text("state,action,next_state,reward,done\n" + body)
    with pytest.raises(ValueError, match="bad.csv") as error:
        paper_results.load_grl(path)
    assert problem in str(error.value)


def test_load_grl_rejects_another_files_header():
    with pytest.raises(ValueError, match="header"):
        paper_results.load_grl(PAPER_DATA / "fddp_test_optim.csv")


def test_paper_summary_at_100k_episodes(grl_100k):
    errors = metrics.rpe(grl_100k["c_end"], grl_100k["target"])
    summary = metrics.summarize(errors, grl_100k["target"])
    assert round(summary["front_mean_rpe"], 2) == 16.99
    assert round(summary["back_mean_rpe"], 2) == 19.25
    assert summary["n_feasible"] == 316
    assert (summary["n_front"], summary["n_back"]) == (205, 205)


def test_paper_curve_of_the_default_network_matches_the_readme_table():
    curve = paper_results.paper_curve(256, directory=PAPER_DATA)
    np.testing.assert_array_equal(curve["episodes"], list(PAPER_CURVE_256))
    for i, (front, back, feasible, mean, median) in enumerate(PAPER_CURVE_256.values()):
        assert round(curve["front_mean_rpe"][i], 2) == front
        assert round(curve["back_mean_rpe"][i], 2) == back
        assert curve["n_feasible"][i] == feasible
        assert (round(curve["mean_rpe"][i], 1), round(curve["median_rpe"][i], 1)) == (mean, median)


def test_paper_curve_of_the_half_network_from_the_shared_folder():
    if not (paper_results.paper_results_dir() / "grl_L128_ep100000.csv").is_file():
        pytest.skip(f"half-network results absent from {paper_results.paper_results_dir()} (not copied to tests/data)")
    curve = paper_results.paper_curve(128)
    np.testing.assert_array_equal(curve["episodes"], list(PAPER_CURVE_128))
    for i, (front, back, feasible) in enumerate(PAPER_CURVE_128.values()):
        assert (round(curve["front_mean_rpe"][i], 2), round(curve["back_mean_rpe"][i], 2)) == (front, back)
        assert curve["n_feasible"][i] == feasible


def test_paper_results_dir_follows_the_environment_variable(tmp_path, monkeypatch):
    monkeypatch.setenv(paper_results.PAPER_RESULTS_ENV_VAR, str(tmp_path))
    assert paper_results.paper_results_dir() == tmp_path
    with pytest.raises(FileNotFoundError, match="grl_L256_ep"):
        paper_results.paper_curve()
    monkeypatch.setenv(paper_results.PAPER_RESULTS_ENV_VAR, str(tmp_path / "absent"))
    with pytest.raises(FileNotFoundError, match="JUMPJAX_PAPER_RESULTS"):
        paper_results.paper_curve()
    with pytest.raises(FileNotFoundError, match="JUMPJAX_PAPER_RESULTS"):
        paper_results.load_fddp(tmp_path / "absent" / "fddp_test_optim.csv")
    monkeypatch.delenv(paper_results.PAPER_RESULTS_ENV_VAR)
    assert paper_results.paper_results_dir() == paper_results.PAPER_RESULTS_DIR


def test_learned_action_statistics_at_100k_episodes(grl_100k):
    physical = planner.action_to_physical(np, grl_100k["action"])
    stats = metrics.action_stats(physical)
    assert round(stats["t_th_median"], 2) == 0.54
    assert (round(stats["t_th_min"], 2), round(stats["t_th_max"], 2)) == (0.31, 1.0)
    assert round(stats["theta_median_deg"]) == 67
    assert round(stats["theta_v_median_deg"]) == 60
    assert round(stats["r_v_median"], 2) == 2.39
    assert (round(stats["r_v_min"], 2), round(stats["r_v_max"], 2)) == (0.27, 3.64)
    # Section 9 "r at 0.32 for 46 %" means normalised action >= 0.99, i.e. r within 0.35 mm.
    assert round(metrics.action_stats(physical, r_tol=3.5e-4)["r_at_upper_fraction"], 2) == 0.46
    assert stats["r_at_upper_fraction"] == pytest.approx(374 / 726)


@pytest.fixture(scope="module")
def fddp():
    return paper_results.load_fddp(PAPER_DATA / "fddp_test_optim.csv")


def test_fddp_summary_matches_the_reference(fddp):
    grid = targets.test_grid()
    np.testing.assert_array_equal(fddp["test_nr"], np.arange(726))
    np.testing.assert_allclose(fddp["target"], grid, atol=5e-6)
    summary = metrics.summarize(fddp["rpe"], grid)
    assert (round(summary["back_mean_rpe"], 1), round(summary["front_mean_rpe"], 1)) == (51.7, 16.0)
    assert summary["n_feasible"] == 165
    assert summary["n_nonfinite"] == 1 and np.isinf(fddp["rpe"][360])
    feasible = fddp["rpe"] <= metrics.FEASIBLE_RPE
    assert np.all(grid[feasible, 0] > 0)  # all of FDDP's reached targets lie in front
    assert round(fddp["solve_time"][targets.back_mask(grid)].mean(), 2) == 16.99
    assert round(fddp["solve_time"][targets.front_mask(grid)].mean(), 2) == 7.59
    assert round(np.mean(fddp["n_iter"] == 250), 3) == 0.147


def test_fddp_error_is_foot_based_except_rows_repeating_the_previous_one(fddp):
    grid = targets.test_grid()
    jump = grid - np.array([0.0, 0.0, 0.25])  # from the initial foot at the origin
    with np.errstate(divide="ignore", invalid="ignore"):
        foot_error = np.linalg.norm(fddp["foot_landing"] - jump, axis=1) / np.linalg.norm(jump, axis=1)
    repeats_previous = np.r_[False, fddp["rpe"][1:] == fddp["rpe"][:-1]]
    consistent = np.isfinite(fddp["rpe"]) & ~repeats_previous
    # landing positions are printed to 5 decimals, jump lengths are >= 0.07 m
    np.testing.assert_allclose(foot_error[consistent], fddp["rpe"][consistent], atol=2e-4)
    # 114 rows repeat the previous row's error and landing (stale log entries in the authors' file)
    assert repeats_previous.sum() == 114
    previous_row = np.flatnonzero(repeats_previous) - 1
    np.testing.assert_array_equal(fddp["foot_landing"][repeats_previous], fddp["foot_landing"][previous_row])
