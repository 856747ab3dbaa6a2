#!/usr/bin/env bash
# One GPU measurement of a preset over several seeds in one program, then its MuJoCo C evaluation.
#   bench/gpu_seeds.sh PRESET SEEDS TRAIN_TIMEOUT_S [train.py args...]
# Run on the device machine after the wheel install; writes logs, metrics and the evaluation under
# $OUT/PRESET (checkpoints stay behind). The cache directory is fresh, so the compile is cold.
set -u
preset=$1; seeds=$2; limit=$3; shift 3
dest=${OUT:-/tmp/out}/$preset; mkdir -p "$dest"; run=/tmp/runs/$preset
python3 -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices()[0].device_kind)" | tee "$dest/versions.txt"
start=$(date +%s.%N)
timeout "$limit" python3 train.py --preset "$preset" --seeds "$seeds" --run-dir "$run" --cache-dir "/tmp/xla-$preset" --no-progress "$@" 2>&1 | grep -v Warning | tee "$dest/train.log"
end=$(date +%s.%N)
python3 -c "print('wall clock of train.py: %.1f s' % ($end - $start))" | tee -a "$dest/train.log"
timeout "${EVAL_TIMEOUT:-200}" python3 eval.py "$run" --all-agents --engine mujoco --workers 16 --no-progress 2>&1 | grep -v Warning | tee "$dest/eval_mujoco.log"
(cd "$run" && find . \( -name "*.csv" -o -name "*.json" -o -name "*.md" \) -not -path "*checkpoints*" | tar cf - -T - | tar xf - -C "$dest") || true
