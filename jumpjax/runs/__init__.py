"""Run configuration, presets and overrides, run directories, checkpoints, the XLA cache and XLA flags."""
