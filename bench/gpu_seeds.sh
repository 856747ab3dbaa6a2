#!/usr/bin/env bash
# One GPU measurement of a preset over several seeds in one program, then its evaluations.
#   bench/gpu_seeds.sh PRESET SEEDS TRAIN_TIMEOUT_S [train.py args...]
# Run on the device machine after the wheel install; writes logs, metrics and the evaluations under
# $OUT/PRESET (checkpoints stay behind). The cache directory is fresh, so the compile is cold.
# Environment: EVAL_TIMEOUT (s, MuJoCo C grid evaluation; 0 skips it), ROBUSTNESS=1 adds
# eval.py --robustness in MJX (accurate, all agents, the grid) and in MuJoCo C on every
# C_EVERY-th target (default 22; ROBUSTNESS_C=0 skips it), each within ROBUSTNESS_TIMEOUT s (default 150).
# TAG names the output folder (default PRESET); HELD_OUT="random:300:7 random:500:1" adds an MJX
# accurate evaluation of every agent's last checkpoint on each of those target sets.
set -u
preset=$1; seeds=$2; limit=$3; shift 3
tag=${TAG:-$preset}
dest=${OUT:-/tmp/out}/$tag; mkdir -p "$dest"; run=/tmp/runs/$tag
python3 -c "import jax, mujoco; print('jax', jax.__version__, 'mujoco', mujoco.__version__, jax.devices()[0].device_kind)" | tee "$dest/versions.txt"
start=$(date +%s.%N)
timeout "$limit" python3 train.py --preset "$preset" --seeds "$seeds" --run-dir "$run" --cache-dir "/tmp/xla-$tag" --no-progress "$@" 2>&1 | grep -v Warning | tee "$dest/train.log"
end=$(date +%s.%N)
python3 -c "print('wall clock of train.py: %.1f s' % ($end - $start))" | tee -a "$dest/train.log"
(cd "$run" && find . \( -name "*.csv" -o -name "*.json" -o -name "*.md" \) -not -path "*checkpoints*" | tar cf - -T - | tar xf - -C "$dest") || true
if [ "${ROBUSTNESS:-0}" = 1 ]; then
  timeout "${ROBUSTNESS_TIMEOUT:-150}" python3 eval.py "$run" --robustness --all-agents --accurate --engine mjx \
    --out "$dest/robustness_mjx" --cache-dir "/tmp/xla-$tag" --no-progress 2>&1 | grep -v Warning | tee "$dest/robustness_mjx.log"
fi
for targets in ${HELD_OUT:-}; do
  timeout "${HELD_OUT_TIMEOUT:-90}" python3 eval.py "$run" --all-agents --accurate --engine mjx --targets "$targets" \
    --out "$dest/eval_${targets//:/_}" --cache-dir "/tmp/xla-$tag" --no-progress 2>&1 | grep -v Warning | tee "$dest/eval_${targets//:/_}.log"
done
if [ "${EVAL_TIMEOUT:-200}" != 0 ]; then
  timeout "${EVAL_TIMEOUT:-200}" python3 eval.py "$run" --all-agents --engine mujoco --workers 16 --out "$dest/eval" \
    --no-progress 2>&1 | grep -v Warning | tee "$dest/eval_mujoco.log"
fi
if [ "${ROBUSTNESS:-0}" = 1 ] && [ "${ROBUSTNESS_C:-1}" = 1 ]; then
  timeout "${ROBUSTNESS_TIMEOUT:-150}" python3 eval.py "$run" --robustness --all-agents --engine mujoco --workers 16 \
    --c-every "${C_EVERY:-22}" --out "$dest/robustness_mujoco" --no-progress 2>&1 | grep -v Warning | tee "$dest/robustness_mujoco.log"
fi
