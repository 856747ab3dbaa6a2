"""Where a run's start-up goes before its first program: imports and JAX's backend, each in a fresh
process (issue 8's warm bar, where start-up is 6 s of 42 s on one H100).

    python bench/startup.py [--repeats 3] [--out startup.json]

Three fresh processes per repeat:
- ``imports``: ``python -X importtime`` of what ``train.py`` imports (jax, the experiment, the
  loggers with tensorboardX), the 15 costliest top-level packages by cumulative time;
- ``serial``: ``import jax``, then ``jax.devices()`` (the backend), then the rest of the imports;
- ``overlapped``: the same with ``jax.devices()`` in a thread while the main thread imports the
  rest (does the backend's start give up the GIL?).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REST = ("from jumpjax.grl.experiment import Experiment; from jumpjax.grl import run_logs; "
        "run_logs.summary_writer_class(); import train")

SERIAL = f"""
import time; t0 = time.perf_counter()
import jax; t1 = time.perf_counter()
jax.devices(); t2 = time.perf_counter()
{REST}; t3 = time.perf_counter()
print(dict(import_jax=t1 - t0, backend=t2 - t1, rest=t3 - t2, total=t3 - t0))
"""

OVERLAPPED = f"""
import time; t0 = time.perf_counter()
import threading
import jax; t1 = time.perf_counter()
done = {{}}
thread = threading.Thread(target=lambda: (jax.devices(), done.setdefault("backend", time.perf_counter() - t1)))
thread.start()
{REST}; t2 = time.perf_counter()
thread.join(); t3 = time.perf_counter()
print(dict(import_jax=t1 - t0, backend_in_thread=done["backend"], rest=t2 - t1, total=t3 - t0))
"""


def _python(code: str, *flags: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [ROOT, os.environ.get("PYTHONPATH")])))
    return subprocess.run([sys.executable, *flags, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT,
                          check=True)


def import_profile(top: int = 15) -> list:
    """(top-level package, cumulative seconds) of ``-X importtime``, costliest first."""
    stderr = _python(f"import jax; {REST}", "-X", "importtime").stderr
    totals = collections.Counter()
    for line in stderr.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        _, cumulative, raw = line.split("|")
        if cumulative.strip().isdigit() and not raw[1:].startswith(" "):  # top-level imports only (no indent)
            totals[raw.strip().split(".")[0]] += int(cumulative) / 1e6
    return [(name, round(seconds, 3)) for name, seconds in totals.most_common(top)]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    result = dict(imports=import_profile(), serial=[], overlapped=[])
    for _ in range(args.repeats):  # in turn, so that both see the same machine
        for name, code in (("serial", SERIAL), ("overlapped", OVERLAPPED)):
            result[name].append({k: round(v, 3) for k, v in eval(_python(code).stdout.strip().splitlines()[-1]).items()})
    print("imports (s, cumulative):", ", ".join(f"{n} {s}" for n, s in result["imports"]))
    for name in ("serial", "overlapped"):
        for row in result[name]:
            print(name, " ".join(f"{k} {v:.2f}" for k, v in row.items()))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
