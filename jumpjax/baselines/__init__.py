"""Baselines the GRL agent is compared against (trajectory optimisation), on the same robot and physics."""
