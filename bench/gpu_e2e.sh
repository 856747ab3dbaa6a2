#!/usr/bin/env bash
# The E2E baseline (issue 9) on one GPU, in stages that each fit one device command:
#   bench/gpu_e2e.sh throughput                       # env steps/s at N = 4096 and 8192
#   bench/gpu_e2e.sh ppo  ENV_STEPS TIMEOUT_S [train.py args...]   # brax PPO, N = 4096 (resumes RUN if it exists)
#   bench/gpu_e2e.sh td3  ENV_STEPS TIMEOUT_S [train.py args...]   # jumpjax TD3, N = 4096 (resumes likewise)
#   bench/gpu_e2e.sh eval ppo|td3                     # the latest checkpoint on the 726 grid, MJX and MuJoCo C
#   bench/gpu_e2e.sh compare GRL_RUN_DIR              # the table and figure: GRL, E2E-TD3, E2E-PPO
# e.g. ppo 100000000 540 (creates the run with a 100M-step budget; checkpoints every 200k steps, the
# 1M milestone kept), repeated: each later call resumes from the last checkpoint until its timeout;
# td3 1000000 540 --set offpolicy.updates_per_step=0.05 (1 update per step at N = 4,096 is 4,096
# updates per env step of all envs); then eval ppo, eval td3. The run directories live in /tmp/runs,
# so all calls must land on the same warm machine.
# Writes logs, metrics and evaluations under $OUT/e2e_<algo> (checkpoints stay in /tmp/runs).
set -u
stage=$1; shift
out=${OUT:-/tmp/out}; mkdir -p "$out"
python3 -c "import jax, mujoco, brax; print('jax', jax.__version__, 'mujoco', mujoco.__version__, 'brax', brax.__version__, jax.devices()[0].device_kind)" | tee "$out/versions.txt"
case "$stage" in
  throughput)
    python3 bench/e2e_throughput.py --envs 4096 8192 --steps 200 --json "$out/e2e_throughput.json" 2>&1 | grep -v Warning | tee "$out/e2e_throughput.log"
    ;;
  ppo|td3)
    steps=$1; limit=$2; shift 2
    run=/tmp/runs/e2e_$stage; dest=$out/e2e_$stage; mkdir -p "$dest"
    if [ -f "$run/config.json" ]; then
      args=(--resume "$run")  # the saved env_steps budget holds; raise it with a new run
    else
      args=(--method e2e --algo "$stage" --preset e2e --run-dir "$run" --set "train.env_steps=$steps" "$@")
    fi
    start=$(date +%s.%N)
    timeout --signal=INT "$limit" python3 train.py "${args[@]}" --cache-dir "/tmp/xla-e2e-$stage" --no-progress 2>&1 | grep -v Warning | tee -a "$dest/train.log"
    end=$(date +%s.%N)
    python3 -c "print('wall clock of train.py: %.1f s' % ($end - $start))" | tee -a "$dest/train.log"
    (cd "$run" && find . \( -name "*.csv" -o -name "*.json" \) -not -path "*checkpoints*" | tar cf - -T - | tar xf - -C "$dest") || true
    ;;
  eval)
    algo=$1; run=/tmp/runs/e2e_$algo; dest=$out/e2e_$algo; mkdir -p "$dest"
    # every kept checkpoint in MJX (the learning curve against env steps), the latest also in MuJoCo C
    timeout "${EVAL_TIMEOUT:-300}" python3 eval.py "$run" --all --engine mjx --accurate --out "$dest/eval_mjx" --no-progress 2>&1 | grep -v Warning | tee "$dest/eval_mjx.log"
    timeout "${EVAL_TIMEOUT:-300}" python3 eval.py "$run" --engine both --accurate --workers 16 --out "$dest/eval_both" --no-progress 2>&1 | grep -v Warning | tee "$dest/eval_both.log"
    ;;
  compare)
    grl=$1  # a GRL run directory trained on the same card (e.g. train.py --preset fast)
    device=$(python3 -c "import jax; print(jax.devices()[0].device_kind)")
    python3 bench/e2e_compare.py "$grl" /tmp/runs/e2e_td3 /tmp/runs/e2e_ppo --out "$out/e2e_comparison" --device "$device" 2>&1 | tee "$out/e2e_comparison.log"
    ;;
  *)
    echo "unknown stage $stage: throughput, ppo, td3, eval or compare" >&2; exit 2
    ;;
esac
