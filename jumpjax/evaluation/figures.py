"""Report figures: the learning curve against the paper and FDDP, and the top-view feasibility map.

Figures are drawn on ``matplotlib.figure.Figure`` objects (no pyplot, so no global backend
state and no display needed); PNG goes through Agg. Each figure is written as PNG and PDF.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.colors import BoundaryNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from jumpjax.evaluation import paper_results
from jumpjax.task.metrics import FEASIBLE_RPE
from jumpjax.task.targets import TEST_RADII, TRAINING_R_MAX
from jumpjax.jump.inputs import check_targets

# FDDP baseline over the 726 test targets (reference-implementation.md §8, recomputed from the
# authors' test_optim.csv with the §6 masks; the paper gives 16.5 / 52 and 165).
FDDP_FRONT_RPE = 16.0  # mean RPE in front [%]
FDDP_BACK_RPE = 51.7  # mean RPE behind [%]
FDDP_N_FEASIBLE = 165  # test targets with RPE <= 10 %

TEST_R_MAX = float(TEST_RADII[-1])  # 0.78, the outer ring of the test grid


def _save(fig, out_path):
    """Writes fig as out_path.png and out_path.pdf; returns both paths."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    paths = [out_path.with_suffix(".png"), out_path.with_suffix(".pdf")]
    for path in paths:
        fig.savefig(path, dpi=150, bbox_inches="tight")
    return paths


def _stack_seeds(name, seeds):
    """(episodes (K,), values (S, 3, K)) of a run's seeds, which must share their checkpoints."""
    episodes = np.asarray(seeds[0][0], dtype=float)
    values = []
    for seed in seeds:
        if not np.array_equal(np.asarray(seed[0], dtype=float), episodes):
            raise ValueError(f"run {name!r}: all seeds must be evaluated at the same episodes")
        values.append([np.asarray(v, dtype=float) for v in seed[1:]])
    return episodes, np.asarray(values)


AUTHORS_FDDP = {"front_mean_rpe": FDDP_FRONT_RPE, "back_mean_rpe": FDDP_BACK_RPE, "n_feasible": FDDP_N_FEASIBLE}
_FDDP_COLOURS = ("tab:purple", "tab:brown", "tab:olive", "tab:cyan")


def learning_curve(runs, out_path, paper=True, fddp=None):
    """Front/back mean RPE and feasible-target count vs training episodes.

    runs maps a name to a list of seeds, each (episodes, front_rpe [%], back_rpe [%],
    n_feasible) as equal-length sequences over checkpoints; several seeds are drawn as their
    mean with a min-max band. Left panel: front (solid) and back (dashed) RPE, with the FDDP
    levels; right panel: the number of test targets with RPE <= 10 %, with FDDP's. With paper
    True the paper's default-network curve (``paper_results.paper_curve``) is added in black when
    its data directory is available, else the legend says it was not found. The authors' FDDP
    levels are drawn in grey; ``fddp`` maps a label (e.g. "FDDP (ours)") to further levels
    {front_mean_rpe, back_mean_rpe, n_feasible}, drawn in colour (front dotted, back dash-dotted).
    """
    fig = Figure(figsize=(11, 4.2))
    ax_rpe, ax_feasible = fig.subplots(1, 2)
    colours = [f"C{i % 10}" for i in range(len(runs))]
    for colour, (name, seeds) in zip(colours, runs.items()):
        episodes, values = _stack_seeds(name, seeds)
        for ax, index, style in ((ax_rpe, 0, "-"), (ax_rpe, 1, "--"), (ax_feasible, 2, "-")):
            ax.plot(episodes, values[:, index].mean(axis=0), style, color=colour, marker="o", markersize=3)
            if len(seeds) > 1:
                ax.fill_between(episodes, values[:, index].min(axis=0), values[:, index].max(axis=0),
                                color=colour, alpha=0.2, linewidth=0)
    handles = [Line2D([], [], color=colour, label=f"{name} (seeds: {len(seeds)})")
               for colour, (name, seeds) in zip(colours, runs.items())]
    if paper:
        try:
            curve = paper_results.paper_curve(layer=256)
        except FileNotFoundError:
            handles.append(Line2D([], [], linestyle="none", label="paper curve: data not found"))
        else:
            ax_rpe.plot(curve["episodes"], curve["front_mean_rpe"], "k-", marker="s", markersize=3)
            ax_rpe.plot(curve["episodes"], curve["back_mean_rpe"], "k--", marker="s", markersize=3)
            ax_feasible.plot(curve["episodes"], curve["n_feasible"], "k-", marker="s", markersize=3)
            handles.append(Line2D([], [], color="k", marker="s", markersize=3, label="paper (GRL, 256)"))
    handles += [
        Line2D([], [], color="grey", linestyle="-", label="front (solid)"),
        Line2D([], [], color="grey", linestyle="--", label="back (dashed)"),
    ]
    levels = [("FDDP (the authors')", AUTHORS_FDDP, "grey")]
    levels += [(label, level, colour) for (label, level), colour in zip((fddp or {}).items(), _FDDP_COLOURS)]
    for label, level, colour in levels:
        ax_rpe.axhline(level["front_mean_rpe"], color=colour, linestyle=":")
        ax_rpe.axhline(level["back_mean_rpe"], color=colour, linestyle="-.")
        ax_feasible.axhline(level["n_feasible"], color=colour, linestyle=":")
        handles += [
            Line2D([], [], color=colour, linestyle=":",
                   label=f"{label}: front {level['front_mean_rpe']:.1f} % / {level['n_feasible']:.0f} feasible"),
            Line2D([], [], color=colour, linestyle="-.", label=f"{label}: back {level['back_mean_rpe']:.1f} %"),
        ]
    ax_rpe.set(xlabel="training episodes", ylabel="mean RPE [%]", title="mean RPE (front / back)")
    ax_feasible.set(xlabel="training episodes", ylabel="test targets", title=f"RPE <= {FEASIBLE_RPE:.0%} (of 726)")
    for ax in (ax_rpe, ax_feasible):
        ax.grid(alpha=0.3)
    ax_feasible.legend(handles=handles, loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8)
    return _save(fig, out_path)


def feasible_columns(targets, rpe, threshold=FEASIBLE_RPE, decimals=6):
    """Per (x, y) column of a target set: how many of its heights have RPE <= threshold.

    Coordinates are rounded to `decimals` to group points, so the test grid's duplicated ring
    ends (angles -pi and pi, y = -+1e-17) form one column and its repeated targets one height;
    a repeated target counts as feasible only if every copy is (non-finite RPE is never
    feasible). Returns xy (M, 2), n_feasible (M,) and n_heights (M,) (distinct heights, 6 on
    the test grid), columns sorted by (x, y).
    """
    targets, rpe = check_targets(np.asarray(targets, dtype=float)), np.asarray(rpe, dtype=float)
    if rpe.shape != targets.shape[:1]:
        raise ValueError(f"expected rpe (N,) for targets (N, 3), got {rpe.shape} for {targets.shape}")
    keys = np.round(targets, decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
    points, point_of = np.unique(keys, axis=0, return_inverse=True)
    worst = np.full(len(points), -np.inf)
    np.maximum.at(worst, point_of.ravel(), np.where(np.isfinite(rpe), rpe, np.inf))
    xy, column_of = np.unique(points[:, :2], axis=0, return_inverse=True)
    column_of = column_of.ravel()
    n_feasible = np.bincount(column_of, weights=worst <= threshold, minlength=len(xy)).astype(int)
    n_heights = np.bincount(column_of, minlength=len(xy))
    return xy, n_feasible, n_heights


def feasibility_map(targets, rpe_by_checkpoint, out_path):
    """Top view, one panel per checkpoint: feasible heights (0..6) of every test-grid column.

    rpe_by_checkpoint maps a label to the (N,) RPEs over targets (N, 3). The training cylinder
    (r = 0.65, dashed) and the test cylinder (r = 0.78, solid) are outlined; the initial foot
    is at the origin. Returns the written paths.
    """
    n = len(rpe_by_checkpoint)
    fig = Figure(figsize=(3.6 * n + 1.0, 3.8))
    axes = np.atleast_1d(fig.subplots(1, n, sharey=True))
    max_count = 6
    norm = BoundaryNorm(np.arange(-0.5, max_count + 1), 256)
    for ax, (label, rpe) in zip(axes, rpe_by_checkpoint.items()):
        xy, n_feasible, _ = feasible_columns(targets, rpe)
        image = ax.scatter(xy[:, 0], xy[:, 1], c=n_feasible, cmap="viridis", norm=norm, s=40,
                           edgecolors="k", linewidths=0.3)
        for radius, style in ((TRAINING_R_MAX, "--"), (TEST_R_MAX, "-")):
            ax.add_patch(Circle((0, 0), radius, fill=False, linestyle=style, color="k", linewidth=0.8))
        ax.plot(0, 0, "r+", markersize=8)
        n_targets = int((np.asarray(rpe) <= FEASIBLE_RPE).sum())  # every test point, as summarize counts
        ax.set(title=f"{label}: {n_targets} feasible", xlabel="x [m]", aspect="equal",
               xlim=(-0.85, 0.85), ylim=(-0.85, 0.85))
    axes[0].set_ylabel("y [m]")
    fig.colorbar(image, ax=list(axes), ticks=range(max_count + 1), label=f"heights with RPE <= {FEASIBLE_RPE:.0%}")
    return _save(fig, out_path)
