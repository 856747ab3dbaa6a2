"""Per-target ceiling of the action space: cross-entropy search over the 5 GRL action numbers.

A trained policy maps a target to one action; the best action any policy could pick for that
target bounds what it can reach. ``cem_oracle`` estimates that bound for a whole target grid by
the cross-entropy method, each target with its own Gaussian (mean, std) in [-1, 1]^5, all of
them advanced together: one CEM iteration is one batched rollout of N * population jumps.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jumpjax.task.metrics import rpe
from jumpjax.jump.inputs import check_targets


@functools.partial(jax.jit, static_argnames="population")
def _sample(key, mean, std, population):
    """(N, population, 5) Gaussian candidates around each target's mean, clipped to [-1, 1]."""
    noise = jax.random.normal(key, (mean.shape[0], population, mean.shape[1]), dtype=mean.dtype)
    return jnp.clip(mean[:, None] + std[:, None] * noise, -1.0, 1.0)


@functools.partial(jax.jit, static_argnames="elites")
def _refit(candidates, distance, elites, min_std):
    """New mean and std per target from its `elites` closest landings (std floored at min_std)."""
    order = jnp.argsort(distance, axis=1)[:, :elites]
    best = jnp.take_along_axis(candidates, order[..., None], axis=1)
    return best.mean(axis=1), jnp.maximum(best.std(axis=1), min_std)


def cem_oracle(rollout_fn, targets, key, iterations=10, population=64, elites=8, init_std=0.6, min_std=0.05,
               init_mean=None):
    """Best action found per target by CEM within iterations * population episodes each.

    rollout_fn(targets (B, 3), actions (B, 5)) -> Rollout is the jitted simulator with its
    parameters bound (e.g. ``partial(jax.jit(sim.rollout), params)``). Candidates are ranked by
    the landing distance ||c_end - target||, with aborted or non-finite jumps at +inf; since the
    RPE divides that distance by a per-target constant, the closest landing is also the lowest RPE.
    The search starts from the centre of the action box (mean 0, std init_std), or, warm-started,
    from ``init_mean`` (N, 5), e.g. a policy's own actions: then the first iteration's first
    candidate of each target is ``init_mean`` itself, so the result is never worse than it.

    The loop over iterations is a Python loop around the caller's compiled rollout rather than a
    ``lax.fori_loop``: the batch shape is the same every iteration, so the rollout compiles once
    (and is shared with any other evaluation of that shape), whereas a fori_loop would trace and
    compile the whole simulator again inside a new program; the per-iteration host overhead is
    negligible next to N * population jumps of up to 2000 physics steps, and the loop can report
    progress.

    Returns numpy arrays: actions (N, 5) best-ever action, c_end (N, 3) and distance (N,) of its
    jump, rpe (N,), history (iterations, N) best-ever RPE after each iteration, and budget, the
    episodes spent per target.
    """
    targets = check_targets(np.asarray(targets, dtype=np.float64))
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    if not 1 <= elites <= population:
        raise ValueError(f"need 1 <= elites <= population, got elites={elites}, population={population}")
    n = targets.shape[0]
    repeated = jnp.asarray(np.repeat(targets, population, axis=0))
    if init_mean is not None:
        init_mean = np.asarray(init_mean, dtype=np.float64)
        if init_mean.shape != (n, 5) or not np.all(np.isfinite(init_mean)):
            raise ValueError(f"init_mean must be finite with shape ({n}, 5), got {init_mean.shape}")
    mean = jnp.zeros((n, 5), dtype=repeated.dtype) if init_mean is None else jnp.asarray(np.clip(init_mean, -1, 1), repeated.dtype)
    std = jnp.full((n, 5), init_std, dtype=repeated.dtype)
    best_distance = np.full(n, np.inf)
    best_action = np.zeros((n, 5))
    best_c_end = np.full((n, 3), np.nan)
    history = []
    for i, key_i in enumerate(jax.random.split(key, iterations)):
        candidates = _sample(key_i, mean, std, population)
        if i == 0 and init_mean is not None:
            candidates = candidates.at[:, 0].set(mean)
        records = rollout_fn(repeated, candidates.reshape(n * population, 5)).records
        valid = ~(records.aborted | records.nonfinite) & jnp.isfinite(records.distance)
        distance = jnp.where(valid, records.distance, jnp.inf).reshape(n, population)
        mean, std = _refit(candidates, distance, elites, min_std)
        # best-ever bookkeeping on the host
        rows, winner = np.arange(n), np.asarray(distance).argmin(axis=1)
        winner_distance = np.asarray(distance)[rows, winner]
        improved = winner_distance < best_distance
        best_distance = np.where(improved, winner_distance, best_distance)
        best_action[improved] = np.asarray(candidates)[rows, winner][improved]
        best_c_end[improved] = np.asarray(records.c_end).reshape(n, population, 3)[rows, winner][improved]
        history.append(np.where(np.isfinite(best_distance), rpe(best_c_end, targets), np.inf))
    return {
        "actions": best_action,
        "c_end": best_c_end,
        "distance": best_distance,
        "rpe": history[-1],
        "history": np.stack(history),
        "budget": iterations * population,
    }
