"""GRL against E2E-TD3 and E2E-PPO: one table and one figure from their run directories.

  python bench/e2e_compare.py runs/paper-... runs/e2e-td3-... runs/e2e-ppo-... --out results/e2e --device "H100"
  python bench/e2e_compare.py GRL_RUN E2E_RUN:EVAL_DIR/summary.json ...   # curves from eval.py RUN --all

Reads each run's in-training evaluations (``agent_000/metrics.csv``; train with
``train.eval_targets=grid``), or those of ``eval.py RUN --all`` where a summary.json is named,
and writes OUT/comparison.md and OUT/comparison.png (feasible count, front and back RPE against
env steps, episodes and wall clock).
"""

from __future__ import annotations

import argparse
import os
import sys


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", metavar="RUN_DIR[:SUMMARY_JSON]",
                        help="a run directory, or RUN_DIR:SUMMARY_JSON to read its evaluations from the "
                             "summary.json of `eval.py RUN_DIR --all` instead of metrics.csv")
    parser.add_argument("--out", default="results/e2e_comparison")
    parser.add_argument("--device", default="", help="the card the runs trained on (named in the table)")
    args = parser.parse_args(argv)
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
    from jumpjax.e2e import compare

    try:
        curves = [compare.load_curve(run, evals=evals or None) for run, _, evals in (r.partition(":") for r in args.runs)]
    except (OSError, ValueError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    table = compare.markdown(curves, args.device)
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "comparison.md"), "w") as f:
        f.write(table)
    print(table)
    print("wrote", os.path.join(args.out, "comparison.md"), compare.figure(curves, os.path.join(args.out, "comparison.png")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
