"""Where the host loop's numbers go: CSV, TensorBoard and the progress line, behind one callback.

``Experiment.train`` builds one ``LogRow`` per chunk and hands it to its loggers; each logger
decides what to do with it. The CSV's columns are the row's keys (a new log key is a new column),
evaluation results arrive as ``eval_<summary key>``. A *late* row carries only the evaluation of
an earlier row (``train.eval_deferred``: the milestone evaluations run together after the last
chunk); each logger adds it to the row it belongs to.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import sys

import numpy as np
from tqdm.auto import tqdm

from jumpjax.runs import imports
from jumpjax.runs.run_dir import RunDir


def due(previous: int, boundary: int, every: int, marks=(), end: int | None = None) -> bool:
    """Whether a periodic action (evaluation, checkpoint) is due at ``boundary`` after ``previous``:
    a multiple of ``every`` was crossed, ``boundary`` is one of ``marks``, or it is the ``end``."""
    return boundary // every > previous // every or boundary in marks or boundary == end


@dataclasses.dataclass
class LogRow:
    """One chunk's numbers, per agent (leading axis)."""

    episodes: int
    wall_s: float
    logs: dict  # name -> (n_agents,) means over the chunk (trainer.summarize_logs)
    evals: dict | None = None  # summary name -> (n_agents,), when an evaluation ran
    step_key: str = "episodes"  # the name of the x axis (``episodes``; E2E runs count ``env_steps``)
    late: bool = False  # only ``evals``, for the earlier row at ``episodes`` (a deferred evaluation)

    def agent(self, i: int) -> dict:
        """The flat row of agent ``i``: the step (episodes), wall_s, the logs, then eval_<key>."""
        row = {self.step_key: self.episodes, "wall_s": round(self.wall_s, 3)}
        row.update({k: _scalar(v[i]) for k, v in self.logs.items()})
        row.update({f"eval_{k}": _scalar(v[i]) for k, v in (self.evals or {}).items()})
        return row


def _scalar(x):
    x = np.asarray(x)
    return int(x) if np.issubdtype(x.dtype, np.integer) or x.dtype == bool else float(x)


class CsvLogger:
    """``agent_XXX/metrics.csv``; on resume, the rows up to the resumed checkpoint are kept."""

    def __init__(self, run: RunDir, start: int, step_key: str = "episodes"):
        self._files = []
        for i in range(len(run.agents)):
            os.makedirs(run.agent_dir(i), exist_ok=True)
            path = os.path.join(run.agent_dir(i), "metrics.csv")
            rows = []
            if os.path.exists(path):
                with open(path) as f:
                    rows = [r for r in csv.DictReader(f) if int(r[step_key]) <= start]
            self._files.append((path, rows))

    def __call__(self, row: LogRow):
        for i, (path, rows) in enumerate(self._files):
            if row.late:
                earlier = [r for r in rows if int(r[row.step_key]) == row.episodes]
                if not earlier:
                    raise ValueError(f"a late evaluation for {row.step_key} {row.episodes}, which has no row")
                earlier[-1].update({k: v for k, v in row.agent(i).items() if k.startswith("eval_")})
            else:
                rows.append(row.agent(i))
            fields = list(dict.fromkeys(k for r in rows for k in r))
            with open(path, "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=fields, restval="")
                writer.writeheader()
                writer.writerows(rows)

    def close(self):
        pass


def summary_writer_class():
    """tensorboardX's ``SummaryWriter``, imported without torch.

    tensorboardX imports torch at its own import whenever torch is installed (to accept torch
    tensors, which jumpjax never logs). On a GPU image that has torch, that import took about 10 s
    of a 64 s training run (H200, BENCHMARKS.md). While tensorboardX imports, ``import torch``
    raises ImportError, which tensorboardX takes as "no torch"; a process that already imported
    torch keeps it, and later imports of torch work as before."""
    with imports.without(*(() if "tensorboardX" in sys.modules else ("torch",))):
        from tensorboardX import SummaryWriter
    return SummaryWriter


class TensorBoardLogger:
    """``agent_XXX/tensorboard``: training logs under ``train/``, evaluations under ``eval_``."""

    def __init__(self, run: RunDir, start: int):
        SummaryWriter = summary_writer_class()
        self._writers = [SummaryWriter(os.path.join(run.agent_dir(i), "tensorboard"), purge_step=start + 1)
                         for i in range(len(run.agents))]

    def __call__(self, row: LogRow):
        for i, writer in enumerate(self._writers):
            for k, v in row.agent(i).items():
                if k != row.step_key and np.isfinite(v) and (k.startswith("eval_") or not row.late):
                    writer.add_scalar(k if k.startswith("eval_") else f"train/{k}", v, row.episodes)
            writer.flush()

    def close(self):
        for writer in self._writers:
            writer.close()


class ProgressLogger:
    """The progress line: episodes, reward, landing distance, useful-step fraction and the latest
    evaluation (mean over agents)."""

    def __init__(self, total: int, start: int, enabled: bool = True):
        self.bar = tqdm(total=total, initial=start, unit="ep", disable=not enabled, dynamic_ncols=True)
        self._episodes, self._last_eval = start, None

    def write(self, text: str):
        self.bar.write(text)

    def __call__(self, row: LogRow):
        if row.late:
            ev = row.evals
            self.write(f"evaluation at {row.episodes} {row.step_key}: front RPE {np.mean(ev['front_mean_rpe']):.1f}%  "
                       f"back RPE {np.mean(ev['back_mean_rpe']):.1f}%  RPE<=10%: {np.mean(ev['n_feasible']):.0f}"
                       + (" (mean over agents)" if np.size(ev["n_feasible"]) > 1 else ""))
            return
        logs = row.logs
        self.bar.update(row.episodes - self._episodes)
        self._episodes = row.episodes
        self._last_eval = row.evals if row.evals is not None else self._last_eval
        postfix = dict(reward=f"{np.mean(logs['reward']):.0f}", dist=f"{np.mean(logs['distance']):.3f}",
                       useful=f"{np.sum(logs['useful_steps']) / max(np.sum(logs['computed_steps']), 1):.2f}")
        if self._last_eval is not None:
            postfix.update(front=f"{np.mean(self._last_eval['front_mean_rpe']):.1f}%",
                           back=f"{np.mean(self._last_eval['back_mean_rpe']):.1f}%",
                           feasible=f"{np.mean(self._last_eval['n_feasible']):.0f}")
        self.bar.set_postfix(postfix, refresh=False)

    def close(self):
        self.bar.close()
