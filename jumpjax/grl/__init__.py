"""Guided-RL training: the compiled training loop and the host loop (Experiment)."""
