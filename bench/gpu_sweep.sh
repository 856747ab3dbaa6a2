#!/usr/bin/env bash
# The accuracy study of issue 12 on one GPU machine, within one call of the device (< 10 min); the
# table is printed last. Run from the repository root after the wheel install:
#
#   bench/gpu_sweep.sh                       # cells reference, twin, updates2, layernorm; 25k episodes, 4 seeds
#   bench/gpu_sweep.sh --cells lr3e-4,noise0.2,noise_decay,updates4 --budget 25k
#   bench/gpu_sweep.sh --cells reference,twin --budget 100k     # one 4-seed 100k program fits a call, two only on a fast card
#   bench/gpu_sweep.sh determinism           # issue 12 part 3: the reference cell at 12k episodes, 4 seeds, run
#                                            # twice plain and twice with --deterministic, then seed 0 alone
#                                            # (deterministic); the table's last section lists the differences
#
# Options go to `bench/sweep.py run` (see `python3 bench/sweep.py list` for the cells). Programs
# run in order; one starts only while >= 120 s of DEADLINE_S (default 530) remain and is stopped
# at the deadline, so the call ends in time and the table lists what finished. Checkpoints stay in
# /tmp; $OUT/study gets every run dir's config, logs, metrics, result.json, eval_random.json and
# study.json, and $OUT/study/table.md the table (`python3 bench/sweep.py summarise $OUT/study`
# regenerates it from those files).
set -u
out=${OUT:-/tmp/out}/study; study=/tmp/study; mkdir -p "$out" "$study"
end=$(( $(date +%s) + ${DEADLINE_S:-530} ))
python3 -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices()[0].device_kind)" 2>&1 \
  | grep --line-buffered -v -i warp | tee "$out/versions.txt"
sweep() { python3 bench/sweep.py run --study "$study" --deadline-s $(( end - $(date +%s) )) "$@" 2>&1 | grep --line-buffered -v -i warp; }
if [ "${1:-}" = determinism ]; then
  shift
  sweep --cells reference --budget 12k --seeds 4 --tag a "$@"
  sweep --cells reference --budget 12k --seeds 4 --tag det-a --deterministic "$@"
  sweep --cells reference --budget 12k --seeds 4 --tag det-b --deterministic "$@"
  sweep --cells reference --budget 12k --seeds 4 --tag b "$@"
  sweep --cells reference --budget 12k --seeds 1 --tag det-alone --deterministic "$@"
elif [ $# -eq 0 ]; then
  sweep --cells reference,twin,updates2,layernorm --budget 25k --seeds 4
else
  sweep "$@"
fi
(cd "$study" && find . \( -name "*.csv" -o -name "*.json" -o -name "*.log" \) -not -path "*checkpoints*" | tar cf - -T - | tar xf - -C "$out") || true
python3 bench/sweep.py summarise "$out" --out "$out/table.md" 2>&1 | grep --line-buffered -v -i warp
