"""CEM oracle on a few test-grid targets with a tiny budget: it beats random actions clearly,
its best-ever RPE never gets worse, and its reported landings are those of its actions."""

import jax
import numpy as np
import pytest

from jumpjax.evaluation import oracle
from jumpjax.task import metrics, targets

pytestmark = pytest.mark.cpu_seconds(160)  # scheduling only (conftest.py)

POPULATION, ITERATIONS, ELITES = 4, 3, 2


@pytest.fixture(scope="module")
def grid_targets():
    """Six targets of the test grid, front, side and back, on the r = 0.312 ring at z = 0.39."""
    grid = targets.test_grid()
    ring = np.isclose(np.hypot(grid[:, 0], grid[:, 1]), 0.312) & np.isclose(grid[:, 2], 0.39)
    return grid[ring][::3][:6]


@pytest.fixture(scope="module")
def result(rollout, grid_targets):
    return oracle.cem_oracle(rollout, grid_targets, jax.random.key(0), iterations=ITERATIONS,
                             population=POPULATION, elites=ELITES)


def test_shapes_and_budget(result, grid_targets):
    n = len(grid_targets)
    assert result["actions"].shape == (n, 5) and result["c_end"].shape == (n, 3)
    assert result["rpe"].shape == result["distance"].shape == (n,)
    assert result["history"].shape == (ITERATIONS, n)
    assert result["budget"] == ITERATIONS * POPULATION
    assert np.all(np.abs(result["actions"]) <= 1.0)


def test_best_ever_is_monotone(result):
    history = result["history"]
    assert np.all(np.diff(history, axis=0) <= 0.0)
    np.testing.assert_array_equal(history[-1], result["rpe"])
    assert np.all(np.isfinite(result["rpe"]))


def test_beats_random_actions(rollout, result, grid_targets):
    """Mean best RPE well below the mean RPE of uniform random actions (same batch shape)."""
    repeated = np.repeat(grid_targets, POPULATION, axis=0)
    random_actions = np.random.default_rng(0).uniform(-1, 1, (len(repeated), 5))
    records = rollout(repeated, random_actions).records
    random_rpe = metrics.rpe(np.asarray(records.c_end), repeated)
    assert result["rpe"].mean() < 0.7 * random_rpe.mean()


def test_reported_landings_replay(rollout, result, grid_targets):
    """Re-running the returned actions lands exactly where the oracle says (same batch shape)."""
    repeated = np.repeat(grid_targets, POPULATION, axis=0)
    records = rollout(repeated, np.repeat(result["actions"], POPULATION, axis=0)).records
    c_end = np.asarray(records.c_end)[::POPULATION]
    np.testing.assert_array_equal(c_end, result["c_end"])
    np.testing.assert_allclose(metrics.rpe(c_end, grid_targets), result["rpe"], rtol=1e-12)


def test_refit_takes_the_elites_by_distance():
    """Hand-made: 4 candidates of one target, distances 3, 1, 4, 2; the 2 elites are candidates
    1 and 3, so the mean is their average and the std their half-difference (floored at 0.05)."""
    candidates = np.array([[[0.9, 0.0, 0.0, 0.0, 0.0], [0.2, 0.4, 0.0, 0.0, 0.0],
                            [-0.9, 0.0, 0.0, 0.0, 0.0], [0.6, 0.0, 0.0, 0.0, 0.0]]])
    distance = np.array([[3.0, 1.0, 4.0, 2.0]])
    mean, std = oracle._refit(candidates, distance, 2, 0.05)
    np.testing.assert_allclose(mean, [[0.4, 0.2, 0.0, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(std, [[0.2, 0.2, 0.05, 0.05, 0.05]], atol=1e-12)


def test_rejects_bad_arguments(rollout, grid_targets):
    with pytest.raises(ValueError, match="elites"):
        oracle.cem_oracle(rollout, grid_targets, jax.random.key(0), population=4, elites=5)
    with pytest.raises(ValueError, match="iterations"):
        oracle.cem_oracle(rollout, grid_targets, jax.random.key(0), iterations=0)
    with pytest.raises(ValueError, match="targets"):
        oracle.cem_oracle(rollout, grid_targets[:, :2], jax.random.key(0))


def test_demonstrations_are_solved_on_training_targets_and_round_trip(rollout, tmp_path):
    """``demonstrations.solve`` draws its targets from the training cylinder (never the test grid),
    spends iterations x population episodes on each, and its file loads back unchanged."""
    from jumpjax.grl import demonstrations

    r_max, z_range = 0.5, (0.3, 0.45)  # a cylinder of its own, to see that it is honoured
    result = demonstrations.solve(rollout, 6, seed=3, r_max=r_max, z_range=z_range, iterations=ITERATIONS,
                                  population=POPULATION, group=6)
    t = result["targets"]
    assert t.shape == (6, 3) and np.all(np.hypot(t[:, 0], t[:, 1]) <= r_max) and np.all((t[:, 2] >= 0.3) & (t[:, 2] <= 0.45))
    grid = targets.test_grid()
    assert np.min(np.linalg.norm(t[:, None] - grid[None], axis=-1)) > 1e-6
    assert result["episodes"] == 6 * ITERATIONS * POPULATION and np.all(np.abs(result["actions"]) <= 1)
    # a target all of whose candidates aborted has rpe inf and no landing; the file keeps it, the
    # loader drops it (its action is no demonstration)
    landed = np.isfinite(result["rpe"])
    assert landed.sum() >= 3 and np.all(np.isnan(result["c_end"][~landed]))
    np.testing.assert_allclose(metrics.rpe(result["c_end"][landed], t[landed]), result["rpe"][landed], rtol=1e-12)
    path = str(tmp_path / "demos.npz")
    demonstrations.save(path, result, dict(seed=3))
    demos, meta = demonstrations.load(path)
    np.testing.assert_array_equal(np.asarray(demos.targets), t[landed])
    np.testing.assert_array_equal(np.asarray(demos.actions), result["actions"][landed].astype(np.float32))
    assert meta["episodes"] == 6 * ITERATIONS * POPULATION and meta["seed"] == 3


def test_warm_start_is_never_worse_than_its_start_and_stays_near_it(rollout, grid_targets):
    """CEM warm-started at given actions (a policy's) tries them first, so the best it reports is
    at most their RPE; with a small std it refines them locally instead of searching the box."""
    start = np.random.default_rng(1).uniform(-0.6, 0.6, (len(grid_targets), 5))
    result = oracle.cem_oracle(rollout, grid_targets, jax.random.key(4), iterations=1, population=POPULATION,
                               elites=ELITES, init_std=0.05, min_std=0.05, init_mean=start)
    records = rollout(np.repeat(grid_targets, POPULATION, axis=0), np.repeat(start, POPULATION, axis=0)).records
    valid = ~np.asarray(records.aborted | records.nonfinite)[::POPULATION]
    start_rpe = metrics.rpe(np.asarray(records.c_end)[::POPULATION], grid_targets)
    assert np.all(result["rpe"][valid] <= start_rpe[valid] + 1e-12)
    found = np.isfinite(result["rpe"])  # a target all of whose candidates abort keeps no action
    assert found.sum() >= 3 and np.all(np.abs(result["actions"][found] - start[found]) <= 0.05 * 5)  # within 5 sigma
    with pytest.raises(ValueError, match="init_mean"):
        oracle.cem_oracle(rollout, grid_targets, jax.random.key(0), init_mean=start[:2])
