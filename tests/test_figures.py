"""Report figures: exact per-column feasibility counts on a synthetic grid, and both figures
written as non-empty PNG and PDF from synthetic data, with and without the paper's data."""

import numpy as np
import pytest

from jumpjax.evaluation import figures, paper_results
from jumpjax.task import targets

HEIGHTS = targets.TEST_HEIGHTS


def synthetic_columns():
    """Three columns of 6 heights, plus a copy of the first column at y = -1e-17 (as the
    grid's ring ends at -pi and pi), shuffled; returns targets, rpe and expected counts."""
    xy = np.array([[0.3, 1e-17], [-0.2, 0.1], [0.0, 0.0], [0.3, -1e-17]])
    rpe = np.array([
        [0.05, 0.10, 0.2, 0.01, np.inf, 0.5],  # heights 0, 1, 3 feasible (10 % is feasible)
        [0.9, 0.8, 0.7, 0.6, 0.5, 0.4],  # none
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # all six
        [0.05, 0.3, 0.2, 0.01, 0.05, np.nan],  # copy of column 0: height 1 now fails, 4 and 5 still fail
    ])
    points = np.column_stack([np.repeat(xy, 6, axis=0), np.tile(HEIGHTS, 4)])
    order = np.random.default_rng(0).permutation(len(points))
    expected = {(0.3, 0.0): 2, (-0.2, 0.1): 0, (0.0, 0.0): 6}
    return points[order], rpe.ravel()[order], expected


def test_feasible_columns_exact():
    points, rpe, expected = synthetic_columns()
    xy, n_feasible, n_heights = figures.feasible_columns(points, rpe)
    assert {tuple(p): int(n) for p, n in zip(xy, n_feasible)} == expected
    np.testing.assert_array_equal(n_heights, [6, 6, 6])


def test_feasible_columns_on_the_test_grid():
    """The grid's 121 listed columns are 116 distinct ones, each of 6 heights."""
    grid = targets.test_grid()
    rpe = np.where(grid[:, 2] <= 0.39, 0.05, 0.5)  # the three lowest heights feasible
    xy, n_feasible, n_heights = figures.feasible_columns(grid, rpe)
    assert len(xy) == 116
    np.testing.assert_array_equal(n_heights, 6)
    np.testing.assert_array_equal(n_feasible, 3)


def test_feasible_columns_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="expected rpe"):
        figures.feasible_columns(np.zeros((4, 3)), np.zeros(3))
    with pytest.raises(ValueError, match=r"targets must have shape \(N, 3\)"):
        figures.feasible_columns(np.zeros((4, 2)), np.zeros(4))


def curves(rng, episodes, n_seeds):
    return [(episodes, 40 - 0.2 * episodes / 1e3 + rng.normal(0, 2, len(episodes)),
             50 - 0.3 * episodes / 1e3 + rng.normal(0, 2, len(episodes)),
             rng.integers(0, 300, len(episodes))) for _ in range(n_seeds)]


def assert_written(paths):
    assert [p.suffix for p in paths] == [".png", ".pdf"]
    for path in paths:
        assert path.stat().st_size > 1000
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and paths[1].read_bytes()[:5] == b"%PDF-"


@pytest.mark.parametrize("data_dir", ["paper", "missing"])
def test_learning_curve_written(tmp_path, monkeypatch, data_dir):
    directory = paper_results.paper_results_dir() if data_dir == "paper" else tmp_path / "nowhere"
    monkeypatch.setenv(paper_results.PAPER_RESULTS_ENV_VAR, str(directory))
    rng = np.random.default_rng(0)
    episodes = np.array([12e3, 25e3, 50e3, 100e3])
    runs = {"grl": curves(rng, episodes, 3), "single": curves(rng, episodes[:2], 1)}
    assert_written(figures.learning_curve(runs, tmp_path / "sub" / "curve.png"))


def test_learning_curve_rejects_misaligned_seeds(tmp_path):
    rng = np.random.default_rng(0)
    runs = {"grl": curves(rng, np.array([1e3, 2e3]), 1) + curves(rng, np.array([1e3, 3e3]), 1)}
    with pytest.raises(ValueError, match="same episodes"):
        figures.learning_curve(runs, tmp_path / "curve", paper=False)


def test_feasibility_map_written(tmp_path):
    grid = targets.test_grid()
    rng = np.random.default_rng(0)
    rpe = {"12k": rng.uniform(0, 1, len(grid)), "100k": rng.uniform(0, 0.2, len(grid))}
    assert_written(figures.feasibility_map(grid, rpe, tmp_path / "map"))
