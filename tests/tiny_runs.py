"""Helpers of the training-loop tests (test_trainer.py, test_agents.py): a run of a preset (tiny by
default) trained in this process, and a state's leaves on the host."""

import jax

from jumpjax.grl.experiment import Experiment
from jumpjax.runs.run_config import make_config, sweep_grid


def leaves(state):
    return jax.tree.leaves(jax.device_get(state))


def run_tiny(tmp_path, name, preset="tiny", overrides=(), seeds=(0,), sweep=(), stop_after=None, resume=False):
    """(Experiment, result) of a run in ``tmp_path / name``, created, or loaded and resumed."""
    run_dir = str(tmp_path / name)
    if resume:
        experiment = Experiment.load(run_dir)
    else:
        experiment = Experiment.create(make_config(preset, list(overrides)), run_dir, list(seeds), sweep_grid(list(sweep)))
    result = experiment.train(resume=resume, stop_after=stop_after, progress=False)
    return experiment, result
