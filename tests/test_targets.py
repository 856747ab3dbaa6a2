"""Targets: training sampler, the paper's test grid and its order, masks, load_targets."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jumpjax.task import targets

PAPER_DATA = Path(__file__).parent / "data" / "paper_results"


@pytest.fixture(scope="module")
def grid():
    return targets.test_grid()


def test_grid_reproduces_published_file_and_order(grid):
    published = np.loadtxt(PAPER_DATA / "test_points.txt")
    assert grid.dtype == np.float64
    np.testing.assert_allclose(grid, published, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(grid[0], [-0.7774707003446839, 0.06276392359904591, 0.25])


def test_grid_has_six_heights_per_column_and_the_ring_sizes(grid):
    assert grid.shape == (726, 3)
    columns, per_column = np.unique(grid[:, :2], axis=0, return_counts=True)
    assert len(columns) == 121 and set(per_column) == {6}
    np.testing.assert_allclose(np.unique(grid[:, 2]), [0.25, 0.32, 0.39, 0.46, 0.53, 0.60], atol=1e-15)
    radii, per_ring = np.unique(np.round(np.hypot(columns[:, 0], columns[:, 1]), 9), return_counts=True)
    np.testing.assert_allclose(radii, [0.0, 0.156, 0.312, 0.468, 0.624, 0.78])
    np.testing.assert_array_equal(per_ring, [1, 8, 16, 24, 32, 40])


def test_masks_select_205_each_sharing_the_centre_column(grid):
    front, back = targets.front_mask(grid), targets.back_mask(grid)
    assert front.sum() == 205 and back.sum() == 205
    shared = grid[front & back]
    np.testing.assert_array_equal(shared[:, :2], 0.0)
    np.testing.assert_allclose(shared[:, 2], [0.25, 0.32, 0.39, 0.46, 0.53])
    assert not np.any((front | back) & (grid[:, 2] > 0.55))
    assert not np.any((front | back) & (np.hypot(grid[:, 0], grid[:, 1]) > 0.7))


def test_masks_match_on_jitted_float32_jax_arrays(grid):
    jax_grid = jnp.asarray(grid, dtype=jnp.float32)
    front = jax.jit(targets.front_mask)(jax_grid)
    back = jax.jit(targets.back_mask)(jax_grid)
    np.testing.assert_array_equal(np.asarray(front), targets.front_mask(grid))
    np.testing.assert_array_equal(np.asarray(back), targets.back_mask(grid))


@pytest.fixture(scope="module")
def training_sample():
    return np.asarray(targets.sample_training_targets(jax.random.key(0), 20000))


def test_training_targets_lie_in_the_cylinder(training_sample):
    x, y, z = training_sample.T
    assert training_sample.shape == (20000, 3)
    assert np.all(np.hypot(x, y) <= 0.65 + 1e-6)
    assert np.all((z >= 0.25) & (z <= 0.5))
    assert np.hypot(x, y).max() > 0.64 and z.min() < 0.26 and z.max() > 0.49


def test_training_radius_is_uniform_in_radius_not_in_area(training_sample):
    radius = np.sort(np.hypot(training_sample[:, 0], training_sample[:, 1]))
    # Uniform radius: median 0.325 (standard error ~0.0023 at n = 20000);
    # area-uniform would give 0.65 / sqrt(2) = 0.46.
    assert abs(np.median(radius) - 0.325) < 0.01
    empirical_cdf = np.arange(1, len(radius) + 1) / len(radius)
    assert np.max(np.abs(empirical_cdf - radius / 0.65)) < 0.02  # KS statistic; 99 % bound is 0.0115


def test_training_angles_cover_all_directions(training_sample):
    angle = np.arctan2(training_sample[:, 1], training_sample[:, 0])
    per_quadrant = np.histogram(angle, bins=4, range=(-np.pi, np.pi))[0] / len(angle)
    np.testing.assert_allclose(per_quadrant, 0.25, atol=0.02)


def test_sampler_is_pure_and_jittable_with_traced_bounds():
    key = jax.random.key(3)
    eager = targets.sample_training_targets(key, 64)
    np.testing.assert_array_equal(targets.sample_training_targets(key, 64), eager)
    assert not np.array_equal(targets.sample_training_targets(jax.random.key(4), 64), eager)

    jitted = jax.jit(targets.sample_training_targets, static_argnums=1)
    np.testing.assert_allclose(jitted(key, 64), eager, atol=1e-6)
    small = jitted(key, 500, 0.3, (jnp.float32(0.25), jnp.float32(0.3)))
    assert np.all(jnp.hypot(small[:, 0], small[:, 1]) <= 0.3 + 1e-6)
    assert np.all((small[:, 2] >= 0.25) & (small[:, 2] <= 0.3))


def test_load_targets_grid_and_random_specs(grid):
    np.testing.assert_array_equal(targets.load_targets("grid"), grid)
    sample = targets.load_targets("random:100:7")
    assert sample.shape == (100, 3) and sample.dtype == np.float64
    np.testing.assert_array_equal(targets.load_targets("random:100:7"), sample)
    assert not np.array_equal(targets.load_targets("random:100:8"), sample)
    assert np.all(np.hypot(sample[:, 0], sample[:, 1]) <= 0.65 + 1e-6)


@pytest.mark.parametrize("spec", ["random:0:1", "random:x:1", "random:5", "random:5:1:2", "random:5:-1"])
def test_load_targets_rejects_bad_random_specs(spec):
    with pytest.raises(ValueError, match="random:N:SEED|N must be positive"):
        targets.load_targets(spec)


def test_load_targets_reads_csv_with_header_and_whitespace_files(tmp_path, grid):
    csv_file = tmp_path / "targets.csv"
    csv_file.write_text("x,y,z\n0.1, 0.2, 0.3\n\n-0.4,0.5,0.45  # a comment\n")
    np.testing.assert_array_equal(targets.load_targets(csv_file), [[0.1, 0.2, 0.3], [-0.4, 0.5, 0.45]])

    text_file = tmp_path / "grid.txt"
    np.savetxt(text_file, grid)
    np.testing.assert_array_equal(targets.load_targets(str(text_file)), grid)


@pytest.mark.parametrize(
    "content, problem",
    [
        ("x,y,z\n0.1,0.2,0.3\n0.1,0.2\n", "line 3: expected 3 values (x, y, z), found 2"),
        ("0.1 0.2 0.3 0.4\n", "line 1: expected 3 values (x, y, z), found 4"),
        ("0.1,0.2,0.3\n0.1,abc,0.3\n", "line 2: 'abc' is not a number"),
        ("0.1,0.2,0.3\n0.1,,0.3\n", "line 2: '' is not a number"),
        ("x y z\n0.1 nan 0.3\n", "line 2: non-finite value 'nan'"),
        ("0.1,0.2,inf\n", "line 1: non-finite value 'inf'"),
        ("", "no target rows"),
        ("x,y,z\n# only a header\n", "no target rows"),
    ],
)
def test_load_targets_rejects_malformed_files(tmp_path, content, problem):
    path = tmp_path / "bad_targets.csv"
    path.write_text(content)
    with pytest.raises(ValueError) as error:
        targets.load_targets(path)
    assert str(path) in str(error.value)
    assert problem in str(error.value)


def test_load_targets_reports_a_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="no_such_file.csv"):
        targets.load_targets(tmp_path / "no_such_file.csv")
