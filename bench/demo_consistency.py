"""How much of a demonstration file's actions is a function of the target (issue 12 part 5).

  python bench/demo_consistency.py results/cpu_quick_guided/demos.npz

Among the demonstrations within 10 % RPE: the mean squared action difference per dimension of
nearest-neighbour target pairs against random pairs (equal if the action ignores the target), and
the R² of a linear map target -> action per dimension. A policy can clone only the part of the
demonstrations that the target determines.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from jumpjax.grl import demonstrations
from jumpjax.task import metrics


def consistency(targets, actions, rpe, seed=0) -> dict:
    good = rpe <= metrics.FEASIBLE_RPE
    t, a = targets[good], actions[good]
    if len(t) < 3:
        raise ValueError(f"need at least 3 demonstrations within {metrics.FEASIBLE_RPE:.0%}, got {len(t)}")
    distance = np.linalg.norm(t[:, None] - t[None], axis=-1)
    np.fill_diagonal(distance, np.inf)
    nearest = distance.argmin(axis=1)
    shuffled = np.random.default_rng(seed).permutation(len(t))
    design = np.c_[t, np.ones(len(t))]
    coef, *_ = np.linalg.lstsq(design, a, rcond=None)
    r2 = 1.0 - ((design @ coef - a) ** 2).mean(axis=0) / a.var(axis=0)
    return dict(demonstrations=int(len(targets)), within_10=int(good.sum()),
                nearest_distance_median_m=float(np.median(distance[np.arange(len(t)), nearest])),
                nearest_pair_sq_diff=float(np.mean((a - a[nearest]) ** 2)),
                random_pair_sq_diff=float(np.mean((a - a[shuffled]) ** 2)),
                linear_r2=np.round(r2, 3).tolist())


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file")
    args = parser.parse_args()
    demonstrations.load(args.file)  # a malformed file gets its clear error
    with np.load(args.file) as data:  # every row: load() leaves out the unlanded ones, which have no rpe to filter on
        targets, actions, rpe = (np.asarray(data[k], np.float64) for k in ("targets", "actions", "rpe"))
    print(json.dumps(consistency(targets, actions, rpe)))


if __name__ == "__main__":
    main()
