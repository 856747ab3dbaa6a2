"""Run configuration, presets and overrides, run directories, checkpoints and the XLA cache."""
