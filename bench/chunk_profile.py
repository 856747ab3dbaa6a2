"""Where one training chunk's time goes, by part, for 1 agent and for A agents in one program.

For each agent count the preset trains (untimed) to ``--start`` episodes, past the warm-up, then
runs the same window of ``--window`` episodes three times from copies of that state:
  - as configured (wall clock, pool iterations, updates);
  - with no updates (``train.updates_per_episode`` is traced: the same program), so the rest is the
    updates' time;
  - as configured under ``jax.profiler``: the device time of every XLA op, summed by the named scope
    it comes from (``trainer._iteration``: refill, physics, harvest, updates; the rest is the
    chunk's loop), with the device's busy time beside the wall clock (the gap is launch and
    host-synchronisation time) and the costliest ops with their JAX names.

  python bench/chunk_profile.py --preset tiny --agents 1,2 --start 96 --window 48   # the CPU, a smoke run
  python3 bench/chunk_profile.py --preset fast --agents 1,8 --start 5000 --window 2000 --out $OUT/profile.json   # a GPU
"""

from __future__ import annotations

import argparse
import collections
import glob
import json
import os
import re
import sys
import tempfile
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

BENCH = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(BENCH)
for path in (ROOT, BENCH):  # jumpjax, and bench/update_cost.py (also when loaded by path, as the tests do)
    if path not in sys.path:
        sys.path.insert(0, path)

from jumpjax.grl import trainer  # noqa: E402
from jumpjax.grl.experiment import Experiment, _device_copy  # noqa: E402
from jumpjax.runs import xla_cache  # noqa: E402
from jumpjax.runs.run_config import make_config, sweep_grid  # noqa: E402
from update_cost import split  # noqa: E402  the updates' time from a run without them

PARTS = ("updates", "refill", "physics", "harvest")  # the named scopes (checked in this order: "updates" was inside "harvest" before 2026-12-24)


def op_names(hlo_text: str) -> dict[str, str]:
    """{HLO instruction name: the JAX name (``op_name`` metadata) it was lowered from}. An
    instruction that XLA added (a layout ``copy`` in a loop body has no metadata) takes the name
    of the first named instruction of its computation, so that it counts in that part."""
    names, unnamed, first = {}, [], None
    for line in hlo_text.splitlines():
        if re.match(r"^(ENTRY )?%?[\w.\-]+ .*\{$", line):  # a computation's header
            names.update({op: first for op in unnamed if first is not None})
            unnamed, first = [], None
            continue
        m = re.match(r"^\s*(?:ROOT )?%?([\w.\-]+) = ", line)
        if not m or " parameter(" in line:  # a parameter runs nothing
            continue
        named = re.search(r"metadata=\{[^}]*op_name=\"([^\"]*)\"", line)
        if named:
            names[m[1]] = named[1]
            first = first or named[1]
        else:
            unnamed.append(m[1])
    names.update({op: first for op in unnamed if first is not None})
    return names


def part_of(op_name: str) -> str:
    """The named scope an op comes from, or ``loop`` (the chunk's while loop and its bookkeeping)."""
    for part in PARTS:  # a scope inside a transform reads "vmap(updates)"
        if re.search(rf"(^|[/(]){part}($|[/)])", op_name):
            return part
    return "loop"


def busy_ns(intervals) -> float:
    """Length of the union of (start, end) intervals: the time at least one op ran."""
    total, reach = 0.0, -np.inf
    for start, end in sorted(intervals):
        if end > reach:
            total += end - max(start, reach)
            reach = end
    return total


def self_times(events):
    """(event, its duration less that of the events nested in it) for the events of one timeline
    (the CPU's ops nest: a while op's event holds its body's; a GPU's kernels do not)."""
    out, stack = [], []  # stack: [end, index into out] of the open events
    for event in sorted(events, key=lambda e: (e.start_ns, -e.duration_ns)):
        end = event.start_ns + event.duration_ns
        while stack and stack[-1][0] <= event.start_ns:
            stack.pop()
        if stack:
            out[stack[-1][1]][1] -= event.duration_ns
        out.append([event, event.duration_ns])
        stack.append((end, len(out) - 1))
    return out


def device_time(xplane: str, module: str, names: dict[str, str], top: int = 25) -> dict:
    """Sums the self time of ``module``'s ops in a profile by part; the device planes' events if
    any (a GPU's kernels), else the host's (the CPU runs the ops on its threads)."""
    data = jax.profiler.ProfileData.from_file(xplane)
    planes = [p for p in data.planes if p.name.startswith("/device:")] or [p for p in data.planes if p.name == "/host:CPU"]
    events = [(plane.name, [(e, dict(e.stats)) for e in line.events]) for plane in planes for line in plane.lines]
    modules = collections.Counter(st.get("hlo_module") for _, evs in events for _, st in evs if "hlo_op" in st)
    matched = module in modules  # else (a module renamed on the way) every op of the program's names counts
    by_op, count, intervals, other = collections.Counter(), collections.Counter(), [], collections.Counter()
    for plane_name, evs in events:  # one timeline each (a thread, a stream)
        ops = []
        for event, stats in evs:
            if "hlo_op" in stats and (stats.get("hlo_module") == module if matched else stats["hlo_op"] in names):
                ops.append((event, stats["hlo_op"]))
            elif plane_name.startswith("/device:"):
                other[event.name[:60]] += event.duration_ns
        op_of = {id(event): op for event, op in ops}
        for event, ns in self_times([event for event, _ in ops]):
            by_op[op_of[id(event)]] += ns
            count[op_of[id(event)]] += 1
            intervals.append((event.start_ns, event.start_ns + event.duration_ns))
    parts = collections.Counter()
    for op, ns in by_op.items():
        parts[part_of(names.get(op, ""))] += ns
    costly = [dict(op=op, ms=ns / 1e6, launches=count[op], part=part_of(names.get(op, "")), name=names.get(op, "")[-160:])
              for op, ns in by_op.most_common(top)]
    return dict(planes=[p.name for p in planes], module=module, module_matched=matched,
                modules_seen={str(k): v for k, v in modules.most_common(5)}, op_ms=sum(by_op.values()) / 1e6, busy_ms=busy_ns(intervals) / 1e6,
                launches=sum(count.values()), parts_ms={k: v / 1e6 for k, v in parts.most_common()},
                other_device_events_ms={k: v / 1e6 for k, v in other.most_common(8)}, costliest=costly)


def window(chunk, state, hparams, end, demos):
    """One chunk from a copy of ``state`` to ``end`` episodes: (wall seconds, its logs summed over agents)."""
    start = jax.block_until_ready(_device_copy(state))  # the chunk donates its state: a copy, made before the clock starts
    t = time.perf_counter()
    out, sums = chunk(start, hparams, np.int32(end), demos)
    jax.block_until_ready(out)
    wall = time.perf_counter() - t
    logs = trainer.summarize_logs(jax.device_get(sums))
    return wall, dict(iterations_max=int(np.max(logs["iterations"])), iterations=np.asarray(logs["iterations"]).tolist(),
                      updates=int(np.sum(logs["updates"])), updates_per_agent=np.asarray(logs["updates"]).tolist(),
                      computed_steps=int(np.sum(logs["computed_steps"])), useful_steps=int(np.sum(logs["useful_steps"])))


def profile_agents(preset: str, agents: int, start: int, length: int, overrides: list[str], trace: bool, tmp: str) -> dict:
    end = start + length
    cfg = make_config(preset, [f"train.episodes={end}", f"train.eval_every={10 * end}", f"train.checkpoint_episodes={end}"]
                      + overrides, backend=jax.default_backend())
    boundaries = [b for b in cfg.train.boundaries(0) if b <= start]
    if start not in boundaries:
        raise ValueError(f"--start {start} is not a chunk boundary of the preset: {cfg.train.boundaries(0)[:8]} ...")
    exp = Experiment.create(cfg, os.path.join(tmp, f"a{agents}"), list(range(agents)), sweep_grid([]))
    state = exp.initial_state()
    t = time.perf_counter()
    chunk = exp._chunk.lower(state, exp.hparams, np.int32(0), exp.demos).compile()
    compile_s = time.perf_counter() - t
    t = time.perf_counter()
    for boundary in boundaries:  # the run's own chunks up to the window
        state, _ = chunk(state, exp.hparams, np.int32(boundary), exp.demos)
    jax.block_until_ready(state)
    result = dict(agents=agents, slots_per_agent=cfg.train.batch_jumps, pool_steps=cfg.train.pool_steps,
                  compile_s=compile_s, to_start_s=time.perf_counter() - t)
    no_updates = exp.hparams.replace(train=exp.hparams.train.replace(
        updates_per_episode=np.zeros_like(np.asarray(exp.hparams.train.updates_per_episode))))
    window(chunk, state, exp.hparams, end, exp.demos)  # once untimed: the first run of a window allocates
    result["configured_s"], result["configured"] = window(chunk, state, exp.hparams, end, exp.demos)
    result["no_updates_s"], result["no_updates"] = window(chunk, state, no_updates, end, exp.demos)
    result["updates_s"] = split(dict(result["configured"], timed_s=result["configured_s"]),
                                dict(result["no_updates"], timed_s=result["no_updates_s"]))["updates_s"]
    result["ms_per_iteration"] = 1e3 * result["configured_s"] / max(result["configured"]["iterations_max"], 1)
    if trace:
        folder = os.path.join(tmp, f"trace_a{agents}")
        with jax.profiler.trace(folder):
            result["profiled_s"], _ = window(chunk, state, exp.hparams, end, exp.demos)
        text = chunk.as_text()
        module = re.match(r"HloModule ([\w.\-]+)", text)[1]
        xplane = glob.glob(os.path.join(folder, "**", "*.xplane.pb"), recursive=True)[0]
        result["profile"] = device_time(xplane, module, op_names(text))
    return result


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="fast")
    parser.add_argument("--agents", default="1,8", help="comma list of agent counts (seeds 0..A-1 in one program)")
    parser.add_argument("--start", type=int, default=5000, help="episodes trained before the window (a chunk boundary)")
    parser.add_argument("--window", type=int, default=2000, help="episodes of the timed and profiled window")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    parser.add_argument("--no-trace", action="store_true", help="time the window without the profiler")
    parser.add_argument("--cache-dir", default=None, help="XLA cache (default: a new temporary folder)")
    parser.add_argument("--out", default=None, help="JSON of every agent count")
    args = parser.parse_args(argv)
    xla_cache.enable(args.cache_dir or tempfile.mkdtemp(prefix="jumpjax-xla-"))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for agents in (int(a) for a in args.agents.split(",")):
            row = profile_agents(args.preset, agents, args.start, args.window, args.set, not args.no_trace, tmp)
            rows.append(row)
            parts = row.get("profile", {}).get("parts_ms", {})
            print(f"{agents} agent(s): window {row['configured_s']:.2f} s ({row['configured']['iterations_max']} iterations, "
                  f"{row['ms_per_iteration']:.1f} ms each, {row['configured']['updates']} updates), no updates "
                  f"{row['no_updates_s']:.2f} s; device ops {row.get('profile', {}).get('op_ms', 0):.0f} ms, busy "
                  f"{row.get('profile', {}).get('busy_ms', 0):.0f} ms of {1e3 * row.get('profiled_s', 0):.0f}; "
                  + ", ".join(f"{k} {v:.0f} ms" for k, v in parts.items()), flush=True)
            if args.out:  # after every agent count: a run cut short keeps the rows it finished
                with open(args.out, "w") as f:
                    json.dump(dict(preset=args.preset, start=args.start, window=args.window, overrides=args.set,
                                   device=jax.devices()[0].device_kind, jax=jax.__version__, rows=rows), f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
