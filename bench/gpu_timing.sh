#!/usr/bin/env bash
# Issue 8's wall-clock bars on one GPU machine, in one device call (run after the wheel install):
#
#   bench/gpu_timing.sh [PARTS]      # PARTS: comma list of cold_warm, flags_ab, throughput, throughput_flags, ik_ab, chunk_profile, seeds8
#                                    # (default cold_warm,throughput,seeds8)
#
#   cold_warm   `train.py --preset $PRESET` (default fast), one seed, 100k episodes: first with a new
#               XLA cache folder (cold), then again with the same folder (warm); wall clock of each
#               process from the shell, plus train.py's own compile / training split (result.json);
#               WARM_RUNS=n makes n warm runs (default 1), then a bare interpreter's start and exit;
#               PROFILE=1 adds a third, warm run under cProfile (profile_cumulative.txt).
#   flags_ab    one cold `train.py --preset $PRESET` per entry of $FLAG_SETS ('|'-separated XLA_FLAGS
#               values, default '--xla_gpu_autotune_level=0'), each with a new cache folder: what the
#               flags do to the cold compile and to the training (compare with cold_warm's cold run)
#   throughput  bench/throughput.py's pool at steady state, $MODES (default fast,accurate) over $POOL
#               (default 32768:10,8192:10), no MuJoCo C baseline.
#   throughput_flags  the pool in fast mode over $POOL once per entry of $FLAG_SETS (as flags_ab), one
#               process each: what XLA flags (e.g. command buffers with WHILE,CONDITIONAL) do to the step
#   ik_ab       the pool in fast mode over $POOL (default 32768:10,5000:10) with the numeric IK as one
#               Pallas kernel (JUMPJAX_IK_KERNEL=triton, the GPU default) and as the XLA loop (xla),
#               one process each, in turn on the same machine
#   chunk_profile  bench/chunk_profile.py for $PRESET: agents $PROFILE_AGENTS (default 1,8) from
#               $PROFILE_START (default 5000) episodes over a window of $PROFILE_WINDOW (default 1000;
#               on an H100 1,000 took about 170 s with both cold compiles, 5,000 did not finish in 400 s)
#   seeds8      8 seeds in one program against 8 single runs one after another (the ratio printed last), all with
#               $SEEDS8_EPISODES episodes (default 12000) and one warm cache (the singles share it
#               from the first); wall clock of each process.
#
# Each part stops at DEADLINE_S (default 540) from the start. Everything comes back as
# $OUT/timing.tar.gz (the device returns 8 files), with $OUT/timing.md, the table, beside it.
set -u
OUT=${OUT:-/tmp/out}; out=$OUT/timing; mkdir -p "$out"; end=$(( $(date +%s) + ${DEADLINE_S:-540} ))
parts=${1:-cold_warm,throughput,seeds8}; preset=${PRESET:-fast}; table=$OUT/timing.md
python3 -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices()[0].device_kind)" 2>&1 \
  | grep -v -i warp | tee "$out/versions.txt" "$table"
left() { echo $(( end - $(date +%s) )); }
timed() {  # timed NAME CMD...: runs CMD within the deadline, logs it, appends its wall clock to the table
  local name=$1; shift; local t0 t1 rc
  if [ "$(left)" -lt 1 ]; then echo "| $name | not run (deadline) | |" | tee -a "$table"; return; fi  # timeout 0 would not limit it
  t0=$(date +%s.%N); timeout "$(left)" "$@" > "$out/$name.log" 2>&1; rc=$?; t1=$(date +%s.%N)
  python3 -c "import sys; print('| %s | %.1f s | rc %s |' % (sys.argv[1], float(sys.argv[3]) - float(sys.argv[2]), sys.argv[4]))" \
    "$name" "$t0" "$t1" "$rc" | tee -a "$table"
  grep -v -i warp "$out/$name.log" | tail -4
}
train="python3 train.py --preset $preset --no-progress"
case ",$parts," in *,cold_warm,*)
  echo "| $preset, 1 seed, the preset's episodes | process wall | |" >> "$table"
  timed cold $train --run-dir /tmp/t_cold --cache-dir /tmp/xla-timing
  timed warm $train --run-dir /tmp/t_warm --cache-dir /tmp/xla-timing
  for i in $(seq 2 "${WARM_RUNS:-1}"); do  # more warm runs: their spread on one machine
    timed "warm$i" $train --run-dir "/tmp/t_warm$i" --cache-dir /tmp/xla-timing
    cp "/tmp/t_warm$i/result.json" "$out/result_warm$i.json" 2>/dev/null
  done
  timed python_start python3 -c "import argparse, json, os, sys, time"  # the interpreter's own start and exit
  if [ -n "${PROFILE:-}" ]; then  # a third run, warm, under cProfile: where the host's wall clock goes
    timed profiled python3 -m cProfile -o "$out/profile.out" train.py --preset "$preset" --no-progress \
      --run-dir /tmp/t_prof --cache-dir /tmp/xla-timing
    python3 -c "import pstats, sys; pstats.Stats(sys.argv[1]).sort_stats('cumulative').print_stats(60)" \
      "$out/profile.out" > "$out/profile_cumulative.txt" 2>&1
  fi
  for r in cold warm; do cp "/tmp/t_$r/result.json" "$out/result_$r.json" 2>/dev/null
    cp "/tmp/t_$r/agent_000/metrics.csv" "$out/metrics_$r.csv" 2>/dev/null; done ;;
esac
case ",$parts," in *,flags_ab,*)
  IFS='|' read -r -a flag_sets <<< "${FLAG_SETS:---xla_gpu_autotune_level=0}"
  i=0
  for flags in "${flag_sets[@]}"; do
    echo "| cold, XLA_FLAGS=$flags | process wall | |" >> "$table"
    timed "flags$i" env XLA_FLAGS="$flags" $train --run-dir "/tmp/t_flags$i" --cache-dir "/tmp/xla-flags$i"
    cp "/tmp/t_flags$i/result.json" "$out/result_flags$i.json" 2>/dev/null
    cp "/tmp/t_flags$i/agent_000/metrics.csv" "$out/metrics_flags$i.csv" 2>/dev/null
    i=$((i + 1))
  done ;;
esac
case ",$parts," in *,throughput,*)
  timed throughput python3 bench/throughput.py --modes "${MODES:-fast,accurate}" --pool "${POOL:-32768:10,8192:10}" --c-jumps 0 \
    --repeats 3 --out "$out/throughput.json" ;;
esac
case ",$parts," in *,throughput_flags,*)
  IFS='|' read -r -a flag_sets <<< "${FLAG_SETS:---xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE}"
  i=0
  for flags in "${flag_sets[@]}"; do
    echo "| throughput, XLA_FLAGS=$flags | process wall | |" >> "$table"
    timed "throughput_flags$i" env XLA_FLAGS="$flags" python3 bench/throughput.py --modes fast --pool "${POOL:-32768:10,8192:10}" \
      --c-jumps 0 --repeats 3 --out "$out/throughput_flags$i.json"
    i=$((i + 1))
  done ;;
esac
case ",$parts," in *,ik_ab,*)
  for k in triton xla; do
    timed "throughput_$k" env JUMPJAX_IK_KERNEL=$k python3 bench/throughput.py --modes fast --pool "${POOL:-32768:10,5000:10}" \
      --c-jumps 0 --repeats 3 --out "$out/throughput_$k.json"
  done ;;
esac
case ",$parts," in *,chunk_profile,*)
  timed chunk_profile python3 -u bench/chunk_profile.py --preset "$preset" --agents "${PROFILE_AGENTS:-1,8}" \
    --start "${PROFILE_START:-5000}" --window "${PROFILE_WINDOW:-1000}" --cache-dir /tmp/xla-prof --out "$out/profile.json" ;;
esac
case ",$parts," in *,seeds8,*)
  n=${SEEDS8_EPISODES:-12000}
  echo "| 8 seeds vs 8 single runs, $n episodes each | process wall | |" >> "$table"
  timed seeds8_warmup $train --seeds 8 --set "train.episodes=$n" --run-dir /tmp/s8_w --cache-dir /tmp/xla-s8
  timed seeds8 $train --seeds 8 --set "train.episodes=$n" --run-dir /tmp/s8 --cache-dir /tmp/xla-s8
  timed single_warmup $train --set "train.episodes=$n" --run-dir /tmp/s1_w --cache-dir /tmp/xla-s8
  for s in 0 1 2 3 4 5 6 7; do
    timed "single_seed$s" $train --seed "$s" --set "train.episodes=$n" --run-dir "/tmp/s1_$s" --cache-dir /tmp/xla-s8
  done
  for d in /tmp/s8 /tmp/s1_*; do [ -e "$d/result.json" ] && cp "$d/result.json" "$out/result_$(basename "$d").json"
    [ -e "$d/agent_000/metrics.csv" ] && cp "$d/agent_000/metrics.csv" "$out/metrics_$(basename "$d").csv"; done  # per chunk: iterations, updates
  python3 - "$table" <<'RATIO' | tee -a "$table"  # the ratio, from the warm rows that finished (rc 0)
import re, statistics, sys
walls = {m[1]: float(m[2]) for m in re.finditer(r"^\| (\w+) \| ([\d.]+) s \| rc 0 \|$", open(sys.argv[1]).read(), re.M)}
singles = [w for name, w in walls.items() if name.startswith("single_seed")]
if "seeds8" in walls and singles:
    eight = 8 * statistics.fmean(singles)
    print(f"| 8 single runs, from the mean of {len(singles)} finished | {eight:.1f} s | {walls['seeds8']:.1f} s in one program: "
          f"{eight / walls['seeds8']:.2f}x |")
RATIO
  ;;
esac
tar czf "$OUT/timing.tar.gz" -C "$out" . && rm -rf "$out"
cat "$table"
