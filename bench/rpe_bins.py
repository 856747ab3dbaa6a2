"""Per-target RPE of an evaluation, binned by side and ring radius (or height), over its agents (issue 12).

  python bench/rpe_bins.py EVAL_DIR [EVAL_DIR ...] [--radii 0,0.2,0.4,0.55,0.65,0.8] [--out bins.json]
  python bench/rpe_bins.py EVAL_DIR [EVAL_DIR ...] --heights 0.2,0.28,0.35,0.42,0.5,0.56   # by target height instead

Reads the per-target CSVs that ``eval.py --out EVAL_DIR`` writes (``targets_*_agentNNN_*.csv[.gz]``;
any target set) and prints, per side (the evaluation's front and back masks: x >= 0 or x <= 0, r <= 0.63 m, z <= 0.53 m) and
band of radius (or of height, with ``--heights``): the share of the set's targets in the band, the mean RPE (mean +- sample SD over
agents of each agent's band mean), the median over all agents' jumps and the fraction within
10 %. A mean RPE is dominated by short jumps, whose error is divided by a short distance: this
says whether a set's mean is set by where its targets lie or by how well they are reached. By
height, it shows the share of the split's top layer (z = 0.53 m on the grid), which lies above the
reference's training cylinder (z <= 0.5 m).
"""

from __future__ import annotations

import argparse
import csv
import glob
import gzip
import json
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


def load_agents(eval_dir: str) -> list[dict[str, np.ndarray]]:
    """One dict of per-target columns (target_x, target_y, target_z, rpe) per agent CSV."""
    paths = sorted(glob.glob(os.path.join(eval_dir, "targets_*agent*.csv*")))
    if not paths:
        raise SystemExit(f"{eval_dir}: no per-target CSVs (targets_*agent*.csv[.gz]) of eval.py there")
    agents = []
    for path in paths:
        with (gzip.open(path, "rt") if path.endswith(".gz") else open(path)) as f:
            rows = list(csv.DictReader(f))
        agents.append({k: np.array([float(r[k]) for r in rows]) for k in ("target_x", "target_y", "target_z", "rpe")})
    return agents


KEYS = {"radius": "r", "height": "z"}  # what a band is of -> its rows' keys (r_lo / r_hi, z_lo / z_hi)


def bins(agents: list[dict[str, np.ndarray]], edges: list[float], by: str = "radius") -> list[dict]:
    """The table's rows: side x band of ``by`` ("radius": the ring radius; "height": the target's
    z), between ``edges``, with the band's share of its side's targets."""
    from jumpjax.task.targets import back_mask, front_mask

    if by not in KEYS:
        raise ValueError(f"bins by 'radius' or 'height', not {by!r}")
    prefix = KEYS[by]
    coordinate = [np.hypot(a["target_x"], a["target_y"]) if by == "radius" else a["target_z"] for a in agents]
    targets = [np.stack([a["target_x"], a["target_y"], a["target_z"]], 1) for a in agents]
    rows = []
    for side, mask_of in (("front", front_mask), ("back", back_mask)):
        side_masks = [np.asarray(mask_of(t)) for t in targets]
        for lo, hi in [(None, None)] + list(zip(edges[:-1], edges[1:])):
            means, pooled, shares = [], [], []
            for a, r, side_mask in zip(agents, coordinate, side_masks):
                band = side_mask if lo is None else side_mask & (r >= lo) & (r < hi)
                shares.append(band.sum() / max(side_mask.sum(), 1))
                if band.any():
                    means.append(100 * a["rpe"][band].mean())
                    pooled.append(a["rpe"][band])
            pooled = np.concatenate(pooled) if pooled else np.zeros(0)
            rows.append(dict(side=side, **{f"{prefix}_lo": lo, f"{prefix}_hi": hi}, share=float(np.mean(shares)), n=int(pooled.size),
                             mean=float(np.mean(means)) if means else float("nan"),
                             sd=float(np.std(means, ddof=1)) if len(means) > 1 else float("nan"),
                             median=float(100 * np.median(pooled)) if pooled.size else float("nan"),
                             within10=float(np.mean(pooled <= 0.1)) if pooled.size else float("nan")))
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("eval_dirs", nargs="+")
    parser.add_argument("--radii", default="0,0.2,0.4,0.55,0.65,0.8", help="band edges in m, ascending")
    parser.add_argument("--heights", help="band edges of the target height z in m, ascending: bin by height instead")
    parser.add_argument("--out", help="write the rows of every evaluation as JSON")
    args = parser.parse_args(argv)
    by, option, text = ("height", "--heights", args.heights) if args.heights else ("radius", "--radii", args.radii)
    try:
        edges = [float(x) for x in text.split(",")]
    except ValueError:
        parser.error(f"{option} needs comma-separated numbers, got {text!r}")
    if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:])):
        parser.error(f"{option} needs >= 2 ascending edges, got {text!r}")
    prefix = KEYS[by]
    report = {}
    for eval_dir in args.eval_dirs:
        agents = load_agents(eval_dir)
        report[eval_dir] = rows = bins(agents, edges, by)
        print(f"\n{eval_dir}: {len(agents)} agent(s), {agents[0]['rpe'].size} targets each")
        print(f"| side | {prefix} band (m) | share of side | jumps | mean RPE % (sd over agents) | median % | within 10 % |")
        print("|---|---|---|---|---|---|---|")
        for row in rows:
            if row["n"] == 0:  # a band outside the side's mask (the masks stop at r = 0.63 m)
                continue
            lo, hi = row[f"{prefix}_lo"], row[f"{prefix}_hi"]
            band = "all" if lo is None else f"{lo:.2f}-{hi:.2f}"
            print(f"| {row['side']} | {band} | {row['share']:.2f} | {row['n']} | {row['mean']:.1f} +- {row['sd']:.1f} "
                  f"| {row['median']:.1f} | {row['within10']:.2f} |")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
