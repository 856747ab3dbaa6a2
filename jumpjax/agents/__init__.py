"""Learning algorithms as pure functions: TD3 and the device replay buffer."""
