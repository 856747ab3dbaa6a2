"""XLA:CPU's fusion emitters on and off: compile time, pool throughput and training speed on the CPU.

jumpjax sets ``--xla_cpu_use_fusion_emitters=false`` (jumpjax/runs/cpu_codegen.py). This script
measures that choice against XLA's default (``=true``), each setting in fresh processes with the
persistent compilation cache off, the settings taking turns (``--repeats`` rounds):
  1. ``bench/compile_time.py``: trace, lower and compile of the preset's two training programs;
  2. ``bench/throughput.py``: the fast-mode pool (closed-form IK) at steady state, and bare ``mj_step``;
  3. ``train.py``: the preset's run stopped after ``--episodes`` (compile, training, episodes/s).
Every child's JSON lands in --out-dir, with a summary (summary.json) and the table printed last.
bare ``mj_step`` (MuJoCo C, no XLA) is the control: it moves only with the machine's own speed.

  python bench/cpu_codegen.py --out-dir results/cpu_codegen
  python bench/cpu_codegen.py --preset cpu_study --episodes 2000 --pool 125:10 --repeats 2 --out-dir /tmp/cg
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from jumpjax.runs import cpu_codegen  # noqa: E402

SETTINGS = {"off (jumpjax)": cpu_codegen.FLAG, "on (XLA's default)": f"--{cpu_codegen.FLAG_NAME}=true"}


def _child(argv, flag, log):
    env = dict(os.environ, XLA_FLAGS=flag, JUMPJAX_CACHE_DIR="none", PYTHONPATH=ROOT, PYTHONUNBUFFERED="1")
    t = time.perf_counter()
    with open(log, "w") as f:
        code = subprocess.run([sys.executable] + argv, cwd=ROOT, env=env, stdout=f, stderr=subprocess.STDOUT).returncode
    if code != 0:
        raise RuntimeError(f"{' '.join(argv)} failed with {code}: see {log}")
    return time.perf_counter() - t


def run_setting(name, flag, args, out_dir, round_):
    tag = f"{'off' if flag == cpu_codegen.FLAG else 'on'}_r{round_}"
    row = dict(setting=name, xla_flags=flag, round=round_)
    compile_json = os.path.join(out_dir, f"compile_{tag}.json")
    _child(["bench/compile_time.py", "--preset", args.preset, "--seeds", "1", "--out", compile_json],
           flag, os.path.join(out_dir, f"compile_{tag}.log"))
    program = json.load(open(compile_json))["rows"][0]
    row["compile_s"] = {name: round(program[name]["compile_s"], 1) for name in ("chunk", "evaluate")}
    row["trace_lower_s"] = {name: round(program[name]["trace_s"] + program[name]["lower_s"], 1) for name in ("chunk", "evaluate")}
    throughput_json = os.path.join(out_dir, f"throughput_{tag}.json")
    _child(["bench/throughput.py", "--modes", "fast-closed", "--pool", args.pool, "--repeats", "1",
            "--c-jumps", str(args.c_jumps), "--out", throughput_json], flag, os.path.join(out_dir, f"throughput_{tag}.log"))
    result = json.load(open(throughput_json))
    row["pool_jumps_per_s"] = [round(r["jumps_per_s"], 1) for r in result["pool"]]
    row["pool_compile_s"] = [round(r["compile_s"], 1) for r in result["pool"]]
    c = result.get("mujoco_c", {})
    row["mj_step_us"] = round(c["physics_only_us_per_step"], 2) if c else None
    row["mj_step_jumps_per_s"] = round(c["physics_only_jumps_per_s"], 1) if c else None
    with tempfile.TemporaryDirectory() as run_dir:
        wall = _child(["train.py", "--preset", args.preset, "--stop-after", str(args.episodes), "--run-dir",
                       os.path.join(run_dir, "run"), "--cache-dir", "none", "--no-progress"],
                      flag, os.path.join(out_dir, f"train_{tag}.log"))
        trained = json.load(open(os.path.join(run_dir, "run", "result.json")))
    row["train"] = dict(episodes=trained["episodes"], wall_s=round(wall, 1), compile_s=round(trained["compile_s"], 1),
                        train_s=round(trained["train_s"], 1), episodes_per_s=round(trained["episodes_per_s"], 1),
                        eval=trained["eval"])
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="cpu_study")
    parser.add_argument("--episodes", type=int, default=2000, help="train.py --stop-after")
    parser.add_argument("--pool", default="125:10", help="bench/throughput.py --pool")
    parser.add_argument("--c-jumps", type=int, default=16, help="bench/throughput.py --c-jumps")
    parser.add_argument("--repeats", type=int, default=1, help="rounds; the settings alternate within each")
    parser.add_argument("--out-dir", required=True, help="an existing directory's summary.json gains the new rounds")
    args = parser.parse_args(argv)
    os.makedirs(args.out_dir, exist_ok=True)
    summary = os.path.join(args.out_dir, "summary.json")
    rows = json.load(open(summary))["rows"] if os.path.exists(summary) else []
    first = 1 + max((row["round"] for row in rows), default=-1)
    for r in range(first, first + args.repeats):
        order = list(SETTINGS.items()) if r % 2 == 0 else list(SETTINGS.items())[::-1]
        for name, flag in order:
            rows.append(run_setting(name, flag, args, args.out_dir, r))
            with open(summary, "w") as f:
                json.dump(dict(args=vars(args), rows=rows), f, indent=1)
    print("| fusion emitters | round | compile s (per program) | pool jumps/s | mj_step us | train.py compile / train s | episodes/s |")
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        t = row["train"]
        print(f"| {row['setting']} | {row['round']} | {row['compile_s']} | {row['pool_jumps_per_s']} | {row['mj_step_us']} "
              f"| {t['compile_s']} / {t['train_s']} | {t['episodes_per_s']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
