"""The end-to-end (E2E) baseline (reference §7): joint-space RL on the same batched MJX jumps.

``env`` is a brax environment (3 joint offsets held 5 ms, a 1 kHz PD, the dense per-ms reward);
``td3`` trains it with jumpjax's TD3 (bootstrapping), ``ppo`` with brax PPO; ``evaluate`` jumps a
trained policy to the 726-target grid in MJX and in MuJoCo C; ``run`` is the host side
(run directory, logs, checkpoints) behind ``train.py --method e2e``.
"""
