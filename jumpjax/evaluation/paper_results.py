"""Readers for the per-target results the paper's authors published (GRL
checkpoints and the FDDP baseline), and the paper's learning curve recomputed
from them, so that reports can draw the paper's numbers beside ours.

The files live in PAPER_RESULTS_DIR (the shared reference folder next to the
repository) unless the environment variable JUMPJAX_PAPER_RESULTS names
another directory. See that folder's README for the column meanings.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from jumpjax.task.metrics import rpe, summarize

PAPER_RESULTS_ENV_VAR = "JUMPJAX_PAPER_RESULTS"
PAPER_RESULTS_DIR = Path(__file__).resolve().parents[3] / "shared" / "reference" / "paper-results"

GRL_HEADER = "state,action,next_state,reward,done"
FDDP_HEADER = "test_nr,n_iter,target,error_log,landing_position,elapsed_time"
_GRL_NAME = re.compile(r"grl_L(\d+)_ep(\d+)\.csv")


def paper_results_dir():
    """The directory named by JUMPJAX_PAPER_RESULTS, else PAPER_RESULTS_DIR."""
    return Path(os.environ.get(PAPER_RESULTS_ENV_VAR) or PAPER_RESULTS_DIR)


def grl_path(layer, episodes, directory=None):
    """The authors' GRL results file of one network width and checkpoint."""
    return Path(directory if directory is not None else paper_results_dir()) / f"grl_L{layer}_ep{episodes}.csv"


def load_grl(path):
    """One GRL checkpoint's test results, one row per test target.

    Returns c0 (N, 3) initial CoM, target (N, 3), action (N, 5) normalised to
    [-1, 1] in code order (T_th, theta, r, theta_v, r_v), c_end (N, 3) CoM at
    touchdown, and reward (N,).
    """
    state, action, next_state, reward, _done = _read_columns(path, GRL_HEADER)
    return {
        "c0": state[:, :3],
        "target": state[:, 3:],
        "action": action,
        "c_end": next_state[:, :3],
        "reward": reward[:, 0],
    }


def load_fddp(path):
    """The FDDP baseline's results, one row per test target.

    Returns test_nr (N,), n_iter (N,) solver iterations, target (N, 3)
    (printed to 5 decimals), rpe (N,) the authors' foot-based error as a
    fraction (inf for the in-place target), foot_landing (N, 3) and
    solve_time (N,) in seconds.
    """
    test_nr, n_iter, target, error, foot, elapsed = _read_columns(path, FDDP_HEADER)
    return {
        "test_nr": test_nr[:, 0].astype(int),
        "n_iter": n_iter[:, 0].astype(int),
        "target": target,
        "rpe": error[:, 0],
        "foot_landing": foot,
        "solve_time": elapsed[:, 0],
    }


def paper_curve(layer=256, directory=None):
    """The paper's learning curve for a network width (256 default, 128 half).

    Summarizes every grl_L{layer}_ep*.csv in directory (default
    paper_results_dir()) and returns arrays ordered by episodes: episodes,
    front_mean_rpe, back_mean_rpe, n_feasible, mean_rpe, median_rpe.
    """
    directory = Path(directory) if directory is not None else paper_results_dir()
    if not directory.is_dir():
        raise FileNotFoundError(
            f"paper results directory {directory} not found; set {PAPER_RESULTS_ENV_VAR} to it"
        )
    checkpoints = sorted(
        (int(match[2]), directory / match[0])
        for match in map(_GRL_NAME.fullmatch, os.listdir(directory))
        if match and int(match[1]) == layer
    )
    if not checkpoints:
        raise FileNotFoundError(f"no grl_L{layer}_ep*.csv files in {directory}")
    summaries = []
    for _episodes, path in checkpoints:
        run = load_grl(path)
        summaries.append(summarize(rpe(run["c_end"], run["target"], run["c0"]), run["target"]))
    curve = {"episodes": np.array([episodes for episodes, _ in checkpoints])}
    for name in ("front_mean_rpe", "back_mean_rpe", "n_feasible", "mean_rpe", "median_rpe"):
        curve[name] = np.array([summary[name] for summary in summaries])
    return curve


def _read_columns(path, expected_header):
    """Columns of a numpy-print CSV as 2-D float arrays (one row per record).

    A record may wrap over lines inside a bracketed array, quoted or not, so
    lines are joined until the brackets close; commas split fields only
    outside brackets.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"paper results file {path} not found; set {PAPER_RESULTS_ENV_VAR} to the directory holding it"
        )
    with path.open() as file:
        header = file.readline().strip()
        if header != expected_header:
            raise ValueError(f"{path}: header {header!r}, expected {expected_header!r}")
        records = list(_records(path, file))
    if not records:
        raise ValueError(f"{path}: no data rows")
    n_columns = expected_header.count(",") + 1
    rows = []
    for line_number, record in records:
        fields = _split_outside_brackets(record)
        if len(fields) != n_columns:
            raise ValueError(f"{path}, line {line_number}: {len(fields)} fields, expected {n_columns}")
        rows.append([_parse_field(path, line_number, field) for field in fields])
    try:
        return [np.stack(column) for column in zip(*rows)]
    except ValueError:
        raise ValueError(f"{path}: rows have arrays of different lengths") from None


def _records(path, file):
    """(first line number, text) of each record, joining lines until brackets close."""
    pending, start = "", None
    for line_number, line in enumerate(file, start=2):
        if not pending and not line.strip():
            continue
        pending += line
        start = start or line_number
        if pending.count("[") == pending.count("]"):
            yield start, pending.replace("\n", " ").strip()
            pending, start = "", None
    if pending:
        raise ValueError(f"{path}, line {start}: unclosed bracket at end of file")


def _parse_field(path, line_number, field):
    """A scalar or a bracketed, space-separated array (optionally quoted) as a 1-D array."""
    try:
        values = np.array(field.strip('"').strip("[]").split(), dtype=np.float64)
    except ValueError:
        raise ValueError(f"{path}, line {line_number}: non-numeric field {field!r}") from None
    if values.size == 0:
        raise ValueError(f"{path}, line {line_number}: empty field")
    return values


def _split_outside_brackets(record):
    fields, depth, current = [], 0, []
    for char in record:
        depth += (char == "[") - (char == "]")
        if char == "," and depth == 0:
            fields.append("".join(current))
            current = []
        else:
            current.append(char)
    fields.append("".join(current))
    return [field.strip() for field in fields]
