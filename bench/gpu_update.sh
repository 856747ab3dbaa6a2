#!/usr/bin/env bash
# Issue 8: what one TD3 update costs on a GPU (bench/td3_update.py: its variants, a profile of the
# trainer's, and three XLA command-buffer settings), then `train.py --preset best` cold and warm
# (bench/gpu_timing.sh cold_warm). One device call; results under $OUT/td3 and $OUT/timing.tar.gz.
set -u
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
t=$OUT/td3; mkdir -p $t
timeout 150 python3 bench/td3_update.py --preset best --updates 1000 --repeats 3 --agents 8 --trace /tmp/tr --out $t/td3_update_gpu.json 2>&1 | grep -v -i warp | tail -22
i=0; for f in "--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE" "--xla_gpu_enable_command_buffer=" "--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE --xla_gpu_graph_min_graph_size=1"; do i=$((i+1))
  XLA_FLAGS="$f" timeout 60 python3 bench/td3_update.py --preset best --updates 1000 --repeats 3 --only 'per_agent, 1 agent$' --out $t/td3_flags_$i.json 2>&1 | grep -v -i warp | tail -3; done
PRESET=best DEADLINE_S=330 bash bench/gpu_timing.sh cold_warm 2>&1 | tail -12
