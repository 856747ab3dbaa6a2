"""Cholesky factorisation and solve of small dense matrices as element-wise arithmetic.

MJX factorises the 6 x 6 mass matrix and, at every Newton iteration, the 6 x 6 Hessian of its
constraint solver with ``jax.scipy.linalg.cho_factor`` / ``cho_solve``. Batched over thousands of
jumps these lower to library calls (cuSOLVER / cuBLAS on a GPU, LAPACK on the CPU) that cannot
fuse with the arithmetic around them: on a GPU each is a kernel launch of its own, and the
Newton steps dominate the physics step (BENCHMARKS.md, "The chunk's profile on one H100").

Here the same factorisation is written out entry by entry for a static size n <= ``MAX_N``,
L_ij = (a_ij - sum_{k<j} L_ik L_jk) / L_jj row by row, so XLA fuses it with its neighbours. It
reads the lower triangle: the matrix is taken to be symmetric, as MJX's are (it symmetrises its
Hessian first). ``mjx_linalg`` swaps these in while MJX's Python is traced. The factor has the
layout ``jax.scipy.linalg.cho_factor`` returns (the chosen triangle, zeros in the other), so
MJX's ``Data.qLD`` keeps its meaning. The round-off differs from the library's in the last bits,
as one library's from another's.
"""

from __future__ import annotations

import contextlib
import threading

import jax
import jax.numpy as jnp

MAX_N = 8  # larger systems keep the library's factorisation (the unrolled code grows as n^3)

_library_cho_factor, _library_cho_solve = jax.scipy.linalg.cho_factor, jax.scipy.linalg.cho_solve
_lock = threading.RLock()


def _lower_factor(a):
    """Entries L[i][j] (i >= j) of the lower Cholesky factor of a[..., n, n], as a nested list."""
    n = a.shape[-1]
    low = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = a[..., i, j]
            for k in range(j):
                s = s - low[i][k] * low[j][k]
            low[i][j] = jnp.sqrt(s) if i == j else s / low[j][j]
    return low


def _assemble(low, lower, like):
    """The factor as a matrix: L (zeros above) if ``lower``, else its transpose (zeros below)."""
    zero = jnp.zeros_like(like[..., 0, 0])
    rows = [[low[i][j] if j <= i else zero for j in range(len(low))] for i in range(len(low))]
    factor = jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)
    return factor if lower else jnp.swapaxes(factor, -1, -2)


def cho_factor(a, lower=False, overwrite_a=False, check_finite=True):
    """``jax.scipy.linalg.cho_factor`` for a[..., n, n] with n <= MAX_N, element-wise; the
    library's call for larger n. A matrix that is not positive definite gives NaNs, as the
    library's does."""
    a = jnp.asarray(a)
    n = a.shape[-1]
    if a.ndim < 2 or a.shape[-2] != n or n > MAX_N or not jnp.issubdtype(a.dtype, jnp.floating):
        return _library_cho_factor(a, lower=lower, overwrite_a=overwrite_a, check_finite=check_finite)
    return _assemble(_lower_factor(a), lower, a), lower


def cho_solve(c_and_lower, b, overwrite_b=False, check_finite=True):
    """``jax.scipy.linalg.cho_solve`` for a factor from ``cho_factor`` (n <= MAX_N) and b of
    shape (..., n) or (..., n, k): forward then back substitution, element-wise."""
    c, lower = c_and_lower
    c, b = jnp.asarray(c), jnp.asarray(b)
    n = c.shape[-1]
    if c.ndim != 2 or n > MAX_N or b.ndim not in (1, 2) or b.shape[0] != n:
        return _library_cho_solve((c, lower), b, overwrite_b=overwrite_b, check_finite=check_finite)
    low = (lambda i, j: c[i, j]) if lower else (lambda i, j: c[j, i])
    y = [None] * n
    for i in range(n):  # L y = b
        s = b[i]
        for k in range(i):
            s = s - low(i, k) * y[k]
        y[i] = s / low(i, i)
    x = [None] * n
    for i in reversed(range(n)):  # L^T x = y
        s = y[i]
        for k in range(i + 1, n):
            s = s - low(k, i) * x[k]
        x[i] = s / low(i, i)
    return jnp.stack(x, axis=0)


@contextlib.contextmanager
def mjx_linalg():
    """Within the block, ``jax.scipy.linalg.cho_factor`` / ``cho_solve`` are this module's: wrap
    the trace of an MJX function in it. One thread at a time (a lock), so that a concurrent trace
    never restores the swap halfway; the library's functions come back on exit."""
    with _lock:
        linalg = jax.scipy.linalg
        saved = (linalg.cho_factor, linalg.cho_solve)
        linalg.cho_factor, linalg.cho_solve = cho_factor, cho_solve
        try:
            yield
        finally:
            linalg.cho_factor, linalg.cho_solve = saved
