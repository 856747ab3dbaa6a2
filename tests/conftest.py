"""Shared fixtures: float64 JAX (the simulator's default), one compiled rollout of ROLLOUT_BATCH jumps,
and the test files' order (costliest first, for xdist's loadfile)."""

import functools
import os
import tempfile

import jax

jax.config.update("jax_enable_x64", True)
# identical programs compiled by several tests (e.g. resumed runs, the tiny runs of several files)
# are loaded from disk; the xdist workers of one run share the directory
_run_id = os.environ.get("PYTEST_XDIST_TESTRUNUID")
_cache = os.path.join(tempfile.gettempdir(), f"jumpjax-xla-{_run_id}") if _run_id else tempfile.mkdtemp(prefix="jumpjax-xla-")
# the CLIs' subprocesses (train.py in the sharding test) share it; in-process calls of their main
# keep it (xla_cache.enable), and the per-user cache stays untouched
os.environ["JUMPJAX_CACHE_DIR"] = _cache

from jumpjax.runs import xla_cache  # noqa: E402

xla_cache.enable(_cache)

from jumpjax.evaluation import paper_results  # noqa: E402

# on a clean clone (CI) the shared reference folder is absent: use the copy kept under tests/
if not paper_results.paper_results_dir().is_dir():
    os.environ.setdefault(paper_results.PAPER_RESULTS_ENV_VAR,
                          os.path.join(os.path.dirname(__file__), "data", "paper_results"))

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from jumpjax import SimConfig, SimParams, Simulator  # noqa: E402
from jumpjax.jump import simulator  # noqa: E402
from jumpjax.jump.simulator import rollout_in_batches  # noqa: E402
from jumpjax.jump import planner, reward  # noqa: E402


def pytest_configure(config):
    config.addinivalue_line("markers", "cpu_seconds(n): a test file's rough CPU cost on CI (scheduling only)")
    # xdist's loadfile sends whole files to the workers, by default those with the most tests first;
    # on two workers a long file sent last decides the wall clock, so the costliest start first
    if getattr(config.option, "loadscopereorder", False):
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(config, items):
    """Files marked ``cpu_seconds`` first, costliest first; each file's tests keep their order."""
    def cost(item):
        marker = item.get_closest_marker("cpu_seconds")
        return -marker.args[0] if marker else 0
    items.sort(key=cost)


@pytest.fixture(scope="session")
def sim():
    return Simulator(SimConfig())


@pytest.fixture(scope="session")
def jitted_rollout():
    """The library's jit(Simulator(SimConfig()).rollout), parameters first, which the evaluation and
    the reference replay use too: compiled once per batch shape (and parameter batching)."""
    return simulator.jitted_rollout(SimConfig())


# Every test that runs jumps with the reference parameters through ``rollout`` runs them ROLLOUT_BATCH
# at a time (padded), so one compiled program serves the simulator, pool, oracle and replay tests
# (each other batch size is 20-40 s of XLA compile on CI's CPU; batches of 4 cost about 20 % more
# run time than one batch of 48)
ROLLOUT_BATCH = 4


@pytest.fixture(scope="session")
def rollout(jitted_rollout):
    """The reference parameters' jumps, ROLLOUT_BATCH at a time through one compiled program."""
    one_batch = functools.partial(jitted_rollout, SimParams.default())
    return lambda targets, actions: rollout_in_batches(one_batch, targets, actions, ROLLOUT_BATCH)


def feasible_actions(rng, targets, c0=(-0.01303, 0.00229, 0.25252)):
    """Uniform random actions, redrawn until the ballistic check passes (no trivial aborts)."""
    actions = []
    for target in targets:
        while True:
            a = rng.uniform(-1, 1, 5)
            plan = planner.make_plan(np, a, target, np.asarray(c0))
            if reward.ballistic_check(np, plan.c_lo, plan.cd_lo, target, 9.81)[0]:
                actions.append(a)
                break
    return np.array(actions)


def diverse_targets(n_per_kind=8, seed=0):
    """Front (x > 0), back (x < 0) and vertical (x = y = 0) targets in the training cylinder."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.15, 0.6, 2 * n_per_kind)
    ang = rng.uniform(-np.pi / 3, np.pi / 3, 2 * n_per_kind)
    ang[n_per_kind:] += np.pi
    z = rng.uniform(0.25, 0.5, 3 * n_per_kind)
    xy = np.concatenate([np.stack([r * np.cos(ang), r * np.sin(ang)], 1), np.zeros((n_per_kind, 2))])
    return np.column_stack([xy, z])


def load_bench(name):
    """bench/<name>.py as the module ``bench_<name>`` (the bench scripts are not a package); it is
    registered in ``sys.modules``, where dataclasses look their module up."""
    import importlib.util
    import sys

    path = os.path.join(os.path.dirname(__file__), "..", "bench", f"{name}.py")
    spec = importlib.util.spec_from_file_location(f"bench_{name}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def full_run(tmp_path_factory):
    """The tiny preset's one-agent run straight through (144 episodes): what the resume, program-cache,
    logging and multi-agent tests compare against."""
    from tiny_runs import run_tiny

    return run_tiny(tmp_path_factory.mktemp("runs"), "full")
