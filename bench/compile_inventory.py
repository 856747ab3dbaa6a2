"""Where the test suite's CPU time goes: JAX's tracing, lowering and XLA compile events per test.

As a pytest plugin it records every such event of every process (the xdist workers included) with
the test that was running, one JSON line each, under ``$COMPILE_INVENTORY_DIR`` (default
/tmp/compile_inventory); run as a script it sums them per event and lists the largest compiles
per test:

    COMPILE_INVENTORY_DIR=/tmp/inv PYTHONPATH=bench pytest -q -n 2 --dist loadfile -p compile_inventory
    python bench/compile_inventory.py /tmp/inv            # the summary (--min-s: the compiles listed)

The events are JAX's own (``jax._src.monitoring``): ``jaxpr_trace_duration``,
``jaxpr_to_mlir_module_duration``, ``backend_compile_duration`` (with the function's name) and the
persistent cache's ``compile_time_saved_sec``.
"""

import argparse
import collections
import glob
import json
import os

EVENT_DIR_ENV = "COMPILE_INVENTORY_DIR"


def _register():
    from jax._src import monitoring

    directory = os.environ.get(EVENT_DIR_ENV, "/tmp/compile_inventory")
    os.makedirs(directory, exist_ok=True)
    out = open(os.path.join(directory, f"events-{os.getpid()}.jsonl"), "a", buffering=1)

    def listener(event, duration, **kwargs):
        if any(word in event for word in ("compile", "trace", "cache")):
            out.write(json.dumps(dict(test=os.environ.get("PYTEST_CURRENT_TEST", "-").split(" ")[0],
                                      event=event.rsplit("/", 1)[-1], fun=kwargs.get("fun_name", "-"),
                                      s=round(duration, 3))) + "\n")

    monitoring.register_event_duration_secs_listener(listener)


def pytest_configure(config):  # loaded with `-p compile_inventory`, in every xdist worker too
    _register()


def summarise(directory: str, min_s: float = 3.0) -> dict:
    rows = [json.loads(line) for path in glob.glob(os.path.join(directory, "events-*.jsonl")) for line in open(path)]
    if not rows:
        raise SystemExit(f"no events-*.jsonl under {directory}")
    totals = collections.Counter()
    for r in rows:
        totals[r["event"]] += r["s"]
    compiles = [r for r in rows if r["event"] == "backend_compile_duration"]
    big = [r for r in compiles if r["s"] > min_s]
    per_test = collections.defaultdict(list)
    for r in big:
        per_test[r["test"]].append((r["fun"], r["s"]))
    return dict(
        seconds_per_event={k: round(v, 1) for k, v in totals.items()},
        large_compiles=dict(count=len(big), seconds=round(sum(r["s"] for r in big), 1), min_s=min_s),
        small_compiles=dict(count=len(compiles) - len(big), seconds=round(sum(r["s"] for r in compiles if r["s"] <= min_s), 1)),
        per_test={t: [[f, round(s, 1)] for f, s in v]
                  for t, v in sorted(per_test.items(), key=lambda kv: -sum(s for _, s in kv[1]))},
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("directory")
    parser.add_argument("--min-s", type=float, default=3.0, help="compiles longer than this are listed one by one")
    parser.add_argument("--out", help="also write the summary as JSON")
    args = parser.parse_args()
    summary = summarise(args.directory, args.min_s)
    print(json.dumps({k: v for k, v in summary.items() if k != "per_test"}, indent=1))
    for test, items in summary["per_test"].items():
        print(f"{sum(s for _, s in items):7.1f} s  {test}  " + ", ".join(f"{f} {s:.0f}" for f, s in items))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(summary, f, indent=1)


if __name__ == "__main__":
    main()
