"""Paired A/B of the jump pool's steady-state speed between simulator modes, in one process.

bench/throughput.py times each mode once after the other, so on a shared machine whose speed
drifts (this CPU) two modes measured minutes apart are not comparable. Here every mode's pool
program is compiled first; then each repeat times every mode in turn (A B A B ...), and the
table gives each mode's median and the per-repeat ratio to the first mode, with its range.
  python bench/pool_ab.py --modes fast-closed,fast-closed-library --pool 125:10 --repeats 7
The steady-state estimate is throughput.py's: two collects over 3 B and 8 B jumps, each stopped
before any slot empties, differenced.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

sys.path.insert(0, __file__.rsplit("/", 1)[0])
import throughput  # noqa: E402  (it turns on 64-bit JAX, as the accurate modes need)

from jumpjax import SimConfig  # noqa: E402


def steady_useful_steps_per_s(programs):
    """Useful physics steps per second between ``throughput.pool_programs``' two rounds, each timed
    once now (``throughput.steady_rates``: the common ramp-up removed)."""
    return throughput.steady_rates(*(throughput.timed_round(p) for p in programs))["useful_steps_per_s"]


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--modes", default="fast-closed,fast-closed-library", help=f"comma list of {', '.join(throughput.MODES)}")
    parser.add_argument("--pool", default="125:10", help="SLOTS:K")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    modes = args.modes.split(",")
    unknown = [m for m in modes if m not in throughput.MODES]
    if unknown or len(modes) < 2:
        parser.error(f"give two or more modes of {sorted(throughput.MODES)}; unknown: {unknown}")
    slots, steps = (int(x) for x in args.pool.split(":"))
    print(json.dumps(throughput.header()), flush=True)
    programs = {m: throughput.pool_programs(SimConfig(**throughput.MODES[m]), slots, steps) for m in modes}
    rates = {m: [] for m in modes}
    for i in range(args.repeats):
        for m in modes:
            rates[m].append(steady_useful_steps_per_s(programs[m]))
        print(f"repeat {i}: " + "  ".join(f"{m} {rates[m][-1] / 1e6:.4f} M" for m in modes), flush=True)
    base = modes[0]
    print(f"\npool B {slots} K {steps}, {args.repeats} repeats in turn; useful M steps/s, median (min-max); "
          f"ratio to {base} per repeat, median (min-max)")
    result = dict(header=throughput.header(), slots=slots, pool_steps=steps, repeats=args.repeats, modes={})
    for m in modes:
        ratios = [a / b for a, b in zip(rates[m], rates[base])]
        print(f"{m:<22} {statistics.median(rates[m]) / 1e6:.4f} ({min(rates[m]) / 1e6:.4f}-{max(rates[m]) / 1e6:.4f})   "
              f"{statistics.median(ratios):.3f} ({min(ratios):.3f}-{max(ratios):.3f})")
        result["modes"][m] = dict(sim=throughput.MODES[m], useful_steps_per_s=rates[m], ratio_to_first=ratios)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
