"""A model of the 8-agent program's update loop (BENCHMARKS.md, "The 8-seed program's training, part by part").

Not a tool and not tested: the provenance of one figure. It was checked once against
`metrics.csv`'s `program_update_steps` (results/cpu_quick_4seeds_update_steps/: 4 `quick` agents, B 125). Each agent's pool is simulated as the
trainer runs it (B slots, K steps per iteration, the 1,280 warm-up episodes first, learned episodes
only once those are harvested, harvests capped at the chunk's end, chunks in lockstep), with jump
durations drawn from each agent's own `steps` column of a 100k `best` evaluation (MuJoCo C, the
726 grid: final policies, so the durations are less spread than in early training). Under `vmap`
the program runs, per iteration, as many update steps as the agent with the most due; this prints
those executed steps against one agent's count, per chunk.

  python results/h100_seeds8_12k_split/update_waves.py [B] [milestones] [agents]
"""
import csv
import glob
import gzip
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
files = sorted(glob.glob(os.path.join(HERE, "..", "h200_best_cylinder_1224", "*", "eval_mujoco", "targets_ep100000_agent00[0-3]_mujoco.csv.gz")))
durations = [np.array([int(r["steps"]) for r in csv.DictReader(gzip.open(f, "rt"))]) for f in files]
B = int(sys.argv[1]) if len(sys.argv) > 1 else 5000
milestones = [int(x) for x in (sys.argv[2] if len(sys.argv) > 2 else "5000,10000,12000").split(",")]
K, WARM_UP = 10, 1280
AGENTS = int(sys.argv[3]) if len(sys.argv) > 3 else 8
rng = np.random.default_rng(0)


class Pool:
    def __init__(self, steps):
        self.steps, self.ends, self.index = steps, np.zeros(B, int), np.full(B, -1)
        self.started = self.episodes = 0

    def refill(self, t):
        free = np.flatnonzero(self.index < 0)
        n = len(free) if self.episodes >= WARM_UP else max(0, min(len(free), WARM_UP - self.started))
        self.index[free[:n]] = np.arange(self.started, self.started + n)
        self.ends[free[:n]] = t + rng.choice(self.steps, n)
        self.started += n

    def harvest(self, t, end):
        ended = np.flatnonzero((self.index >= 0) & (self.ends <= t))[:max(0, end - self.episodes)]
        before, self.episodes = self.episodes, self.episodes + len(ended)
        self.index[ended] = -1
        return max(0, self.episodes - WARM_UP) - max(0, before - WARM_UP)  # updates due (1 per learned episode)


pools = [Pool(durations[i % len(durations)]) for i in range(AGENTS)]
t = 0
print(f"B {B}, K {K}, {AGENTS} agents, durations from {len(files)} agents' grid evaluations")
for end in milestones:
    executed = own = iterations = 0
    while any(p.episodes < end for p in pools):
        running = [p for p in pools if p.episodes < end]
        for p in running:
            p.refill(t)
        t += K
        due = [p.harvest(t, end) for p in running]
        executed, own, iterations = executed + max(due), own + sum(due) / AGENTS, iterations + 1
    print(f"chunk to {end:6d}: {iterations:4d} iterations, update steps executed {executed:6d}, "
          f"one agent's {own:6.0f}, ratio {executed / max(own, 1):.2f}")
