"""Jump targets: the training distribution, the paper's 726-point test grid,
the front/back split used for the paper's mean errors, and loading target
sets from a command-line spec.

World frame: origin at the initial foot, ground at z = 0; a target is the CoM
position at touchdown. Targets are drawn in polar form around the foot and
mapped with the reference convention (x, y) = (-r cos rho, r sin rho)
(reference-implementation.md, section 6).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jumpjax.jump import config

C0_REFERENCE = np.array(config.C0_REFERENCE)
"""Initial CoM hard-coded in the reference agent's state; the RPE denominator."""

TRAINING_R_MAX = 0.65
TRAINING_Z_RANGE = (0.25, 0.5)

TEST_RADII = np.linspace(0.0, 0.78, 6)
TEST_RING_SIZES = (1, 8, 16, 24, 32, 40)
TEST_HEIGHTS = np.linspace(0.25, 0.60, 6)

MASK_R_MAX = 0.63
MASK_Z_MAX = 0.53


def _target_from_polar(xp, rho, r, z):
    """Stack (-r cos rho, r sin rho, z); xp is numpy or jax.numpy."""
    return xp.stack([-(r * xp.cos(rho)), r * xp.sin(rho), z], axis=-1)


def sample_training_targets(key, n, r_max=TRAINING_R_MAX, z_range=TRAINING_Z_RANGE):
    """Draw n training targets, shape (n, 3).

    rho ~ U[-pi, pi], r ~ U[0, r_max] (uniform in radius, so denser near the
    foot, as in the reference), z ~ U[z_range]. Pure and jittable with n
    static; r_max and z_range may be traced (e.g. a curriculum scale).
    """
    key_rho, key_r, key_z = jax.random.split(key, 3)
    rho = jax.random.uniform(key_rho, (n,), minval=-jnp.pi, maxval=jnp.pi)
    r = jax.random.uniform(key_r, (n,), minval=0.0, maxval=r_max)
    z = jax.random.uniform(key_z, (n,), minval=z_range[0], maxval=z_range[1])
    return _target_from_polar(jnp, rho, r, z)


def test_grid():
    """The paper's 726 test targets, float64 (726, 3), in the published order.

    Rings of TEST_RING_SIZES points at angles linspace(-pi, pi, n) (both ends,
    so +-pi appear twice) on TEST_RADII, times TEST_HEIGHTS. The authors'
    notebook passed the points through np.unique(axis=0), so the file (and
    every published per-target CSV) is sorted lexicographically by (x, y, z).
    Symmetric points (+-y) have x equal up to rounding, so their order is
    decided by the last bit of numpy's cos: computing the same way in float64
    reproduces the file bit for bit.
    """
    rho = np.concatenate([np.linspace(-np.pi, np.pi, n) for n in TEST_RING_SIZES])
    r = np.repeat(TEST_RADII, TEST_RING_SIZES)
    columns = _target_from_polar(np, rho, r, np.zeros_like(r))
    n_heights = len(TEST_HEIGHTS)
    points = np.repeat(columns, n_heights, axis=0)
    points[:, 2] = np.tile(TEST_HEIGHTS, len(columns))
    order = np.lexsort((points[:, 2], points[:, 1], points[:, 0]))
    return points[order]


def _as_array(targets):
    return targets if isinstance(targets, jax.Array) else np.asarray(targets, dtype=float)


def _within_split_bounds(targets):
    x, y, z = targets[..., 0], targets[..., 1], targets[..., 2]
    return (x * x + y * y <= MASK_R_MAX**2) & (z <= MASK_Z_MAX)


def front_mask(targets):
    """Targets in front (x >= 0) within |xy| <= 0.63 and z <= 0.53.

    This is the paper's split for its mean-error figure: it drops the outer
    ring and the top height. Works on numpy and jax arrays (jittable).
    """
    targets = _as_array(targets)
    return (targets[..., 0] >= 0) & _within_split_bounds(targets)


def back_mask(targets):
    """Targets behind (x <= 0) with the same bounds as front_mask; the centre
    column (x = 0) belongs to both."""
    targets = _as_array(targets)
    return (targets[..., 0] <= 0) & _within_split_bounds(targets)


def load_targets(spec):
    """Targets for a spec, float64 (N, 3).

    spec is 'grid' (the test grid), 'random:N:SEED' (N training-distribution
    targets drawn with jax.random.key(SEED)), or a path to a file of x, y, z
    rows separated by commas or whitespace, with an optional header line and
    '#' comments.
    """
    spec = os.fspath(spec)
    if spec == "grid":
        return test_grid()
    if spec.startswith("random:"):
        n, seed = _parse_random_spec(spec)
        return np.asarray(sample_training_targets(jax.random.key(seed), n), dtype=np.float64)
    return _read_target_file(Path(spec))


def _parse_random_spec(spec):
    try:
        _, n, seed = spec.split(":")
        n, seed = int(n), int(seed)
    except ValueError:
        raise ValueError(f"target spec {spec!r}: expected 'random:N:SEED' with integers N and SEED") from None
    if n < 1 or seed < 0:
        raise ValueError(f"target spec {spec!r}: N must be positive and SEED non-negative")
    return n, seed


def _parse_float(field):
    try:
        return float(field)
    except ValueError:
        return None


def _read_target_file(path):
    if not path.is_file():
        raise FileNotFoundError(
            f"target file {path} not found (a target spec is 'grid', 'random:N:SEED' or a file path)"
        )
    rows = []
    header_allowed = True
    try:
        with path.open(encoding="utf-8-sig") as file:
            for line_number, line in enumerate(file, start=1):
                text = line.split("#", 1)[0].strip()
                if not text:
                    continue
                fields = [f.strip() for f in text.split(",")] if "," in text else text.split()
                values = [_parse_float(f) for f in fields]
                is_header = header_allowed and all(v is None for v in values)
                header_allowed = False
                if not is_header:
                    rows.append(_check_row(path, line_number, fields, values))
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file of x, y, z rows") from None
    if not rows:
        raise ValueError(f"{path}: no target rows (expected x, y, z per line)")
    return np.array(rows, dtype=np.float64)


def _check_row(path, line_number, fields, values):
    where = f"{path}, line {line_number}"
    if len(fields) != 3:
        raise ValueError(f"{where}: expected 3 values (x, y, z), found {len(fields)}")
    for field, value in zip(fields, values):
        if value is None:
            raise ValueError(f"{where}: {field!r} is not a number")
        if not math.isfinite(value):
            raise ValueError(f"{where}: non-finite value {field!r}")
    return values
