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
#
# Environment: MUJOCO_C=1 evaluates each program's agents on the 726 grid in MuJoCo C
# (eval.py --engine mujoco, C_WORKERS processes, default 12) in the background as soon as the
# program ends, while the next one trains; it is stopped at the deadline. EVAL_SIM="ik=numeric"
# (space-separated FIELD=VALUE items) evaluates there with those SimConfig fields changed: a cell
# trained on the closed-form IK, evaluated on the reference's numeric one; POLYAK=1 evaluates there
# TD3's target actor too (eval.py --actor polyak, into eval_mujoco_polyak). MJX_TARGETS (space-separated
# target specs, e.g. results/cpu_quick_study/heldout_wide.csv) evaluates every finished program on each, in
# accurate MJX on the GPU after the sweep (eval.py --accurate, into eval_<name>). CKPT=1 packs each agent's
# last checkpoint into $OUT/checkpoints.tar. The device returns at most 8 files, so the study
# comes back packed as $OUT/study.tar.gz, with table.md and versions.txt beside it, and the final
# actors (actors.msgpack of each program) as $OUT/actors.tar.
set -u
out=${OUT:-/tmp/out}/study; study=/tmp/study; mkdir -p "$out" "$study"
rm -f "$study/.sweep_done"  # a machine kept warm keeps /tmp: an earlier call's mark would stop the MuJoCo C watcher at once
end=$(( $(date +%s) + ${DEADLINE_S:-530} ))
python3 -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices()[0].device_kind)" 2>&1 \
  | grep --line-buffered -v -i warp | tee "$out/versions.txt"
sweep() { python3 bench/sweep.py run --study "$study" --deadline-s $(( end - $(date +%s) )) "$@" 2>&1 | grep --line-buffered -v -i warp; }
mujoco_c() {  # evaluate every finished program in MuJoCo C once, in the background, until the deadline
  while :; do
    for r in "$study"/*/result.json; do
      d=$(dirname "$r"); [ -e "$r" ] && [ ! -e "$d/.c_started" ] && [ $(( end - $(date +%s) )) -ge 1 ] || continue
      touch "$d/.c_started"; echo "[gpu_sweep] MuJoCo C evaluation of $d started"
      sims=(); for item in ${EVAL_SIM:-}; do sims+=(--sim "$item"); done
      actors=(online); [ "${POLYAK:-0}" = 1 ] && actors+=(polyak)
      (for actor in "${actors[@]}"; do
        folder=eval_mujoco; [ "$actor" = online ] || folder=eval_mujoco_$actor
        timeout $(( end - $(date +%s) )) python3 eval.py "$d" --all-agents --engine mujoco --workers "${C_WORKERS:-12}" \
          --actor "$actor" ${sims[@]+"${sims[@]}"} --out "$d/$folder" --no-progress > "$d/$folder.log" 2>&1
      done) &
    done
    [ -e "$study/.sweep_done" ] && break; sleep 5
  done
  wait
}
if [ "${MUJOCO_C:-0}" = 1 ]; then mujoco_c & watcher=$!; fi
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
touch "$study/.sweep_done"
for spec in ${MJX_TARGETS:-}; do  # more validation sets, accurate MJX on the GPU, while MuJoCo C runs on the CPUs
  name=$(basename "$spec" .csv | tr ':' '_')
  for r in "$study"/*/result.json; do
    d=$(dirname "$r"); [ -e "$r" ] && [ $(( end - $(date +%s) )) -ge 1 ] || continue
    echo "[gpu_sweep] accurate MJX evaluation of $d on $spec"
    timeout $(( end - $(date +%s) )) python3 eval.py "$d" --all-agents --accurate --engine mjx --targets "$spec" \
      --out "$d/eval_$name" --no-progress > "$d/eval_$name.log" 2>&1
    grep -v -i warp "$d/eval_$name.log" | tail -3
  done
done
if [ -n "${watcher:-}" ]; then echo "[gpu_sweep] waiting for the MuJoCo C evaluations"; wait "$watcher"; fi
(cd "$study" && find . \( -name "*.csv" -o -name "*.json" -o -name "*.log" \) -not -path "*checkpoints*" | tar cf - -T - | tar xf - -C "$out") || true
# the final actors (8.5 MB per 8 agents) in a tar of their own: a study.tar.gz with them went over the
# device's return limit (2026-12-24), and a file over it is left out whole
(cd "$study" && find . -name actors.msgpack | tar cf "${OUT:-/tmp/out}/actors.tar" -T -) || true
python3 bench/sweep.py summarise "$out" --out "$out/table.md" 2>&1 | grep --line-buffered -v -i warp
if [ "${CKPT:-0}" = 1 ]; then
  (cd "$study" && for a in */agent_*/checkpoints; do ls -d "$a"/* | sort -t/ -k4 -n | tail -1; done | tar cf "${OUT:-/tmp/out}/checkpoints.tar" -T -) || true
fi
cp "$out/table.md" "$out/versions.txt" "${OUT:-/tmp/out}/" 2>/dev/null
tar czf "${OUT:-/tmp/out}/study.tar.gz" -C "$out" . && rm -rf "$out"
