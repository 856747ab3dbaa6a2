"""A training run's configuration: static sections, traced sections, presets, CLI overrides, JSON.

Sections and their classes (static first, traced second):
  ``train``: ``TrainConfig`` (sizes, schedule) and ``TrainParams`` (the training targets' cylinder)
  ``td3``:   ``TD3Config`` (sizes, critic mode) and ``TD3Hparams`` (learning rates, noise, tau)
  ``sim``:   ``SimConfig`` (platform, modes, solver) and ``SimParams`` (gains, reward weights)
Overrides are ``section.field=value`` (``td3.lr`` sets both learning rates). Only traced fields
can be swept, because a sweep vmaps one compiled program over them.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from typing import Any

from flax import struct

from jumpjax.jump.config import FAST_SOLVER, SimConfig, SimParams, as_recorded
from jumpjax.agents.td3 import TD3Config, TD3Hparams

MILESTONES = (12_000, 25_000, 50_000, 75_000, 100_000)  # the paper's tested checkpoints


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Static settings of the GRL training loop (reference §5 defaults)."""

    episodes: int = 100_000
    batch_jumps: int = 1000  # B: pool slots, the jumps in flight at once
    pool_steps: int = 10  # K: physics steps per pool iteration (harvest, refill and updates between)
    random_episodes: int = 1280  # uniform random actions first; updates start after them
    target_repeat: int = 6  # consecutive episodes per target (reference tg_rep = 5 -> 6)
    buffer_capacity: int = 1_000_000
    chunk_episodes: int = 1000  # episodes per chunk: the host sees the state (logs, eval) only then
    eval_every: int = 25_000  # episodes between evaluations on the 726-target grid (and at every milestone)
    checkpoint_episodes: tuple[int, ...] = MILESTONES  # kept checkpoints (first chunk at or after)
    checkpoint_every: int = 10_000  # also a rolling 'latest' checkpoint for --resume
    normalize_obs: bool = False  # affine map of (c0, c_tg) onto roughly [-1, 1]
    eval_accurate: bool = True  # evaluate with sim.accurate() (needs 64-bit JAX), whatever trains
    eval_deferred: bool = False  # the due evaluations run together after the last chunk (one rollout), not between chunks
    eval_targets: str = "grid"  # the 726-point test grid, 'random:N:SEED' or a CSV file of x, y, z
    seed: int = 0
    deterministic: bool = False  # XLA's deterministic GPU ops (jumpjax/runs/determinism.py; train.py --deterministic)
    demonstrations: str = ""  # an oracle demonstration file (jumpjax/grl/demonstrations.py) for td3.bc_weight; "" none
    # several agents' update steps (trainer._learn): "vmapped", all agents' steps in one batched loop that runs the
    # most due of any agent (a GPU, launch-bound, runs 8 agents' steps in about 2.5 single ones); or "sequential",
    # each agent's own steps in turn (a CPU computes a vmapped step of A agents at about A single ones' cost, masked
    # or not, so it saves the steps the lockstep wastes). One agent runs its own loop either way. The CPU's
    # presets and backend default: "sequential".
    agent_updates: str = "vmapped"

    def __post_init__(self):
        for name in ("episodes", "batch_jumps", "pool_steps", "random_episodes", "target_repeat", "buffer_capacity",
                     "chunk_episodes", "eval_every", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < (0 if name == "random_episodes" else 1):
                raise ValueError(f"train.{name} must be a positive int, got {value!r}")
        for name in ("deterministic", "eval_deferred"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"train.{name} must be a bool, got {getattr(self, name)!r}")
        if self.agent_updates not in ("vmapped", "sequential"):
            raise ValueError(f"train.agent_updates must be 'vmapped' or 'sequential', got {self.agent_updates!r}")
        if not isinstance(self.demonstrations, str):
            raise ValueError(f"train.demonstrations must be a file path or '', got {self.demonstrations!r}")

    def boundaries(self, start: int = 0) -> list[int]:
        """Episode counts after ``start`` where the host logs: every ``chunk_episodes``, every
        checkpoint milestone exactly, and the end."""
        marks = set(range(self.chunk_episodes, self.episodes, self.chunk_episodes))
        marks |= {m for m in self.checkpoint_episodes if m < self.episodes} | {self.episodes}
        return sorted(m for m in marks if m > start)


def _check_number(field: str, value, positive: bool = False) -> None:
    """A traced hyperparameter must be a finite number >= 0 (``positive``: > 0); bools and strings
    (a mistyped --set) are refused too."""
    if isinstance(value, (bool, str)) or not (math.isfinite(value) and (value > 0 if positive else value >= 0)):
        raise ValueError(f"{field} must be a finite number {'>' if positive else '>='} 0, got {value!r}")


@struct.dataclass
class TrainParams:
    """Traced settings of the GRL training loop: values, not shapes, so a sweep vmaps over them."""

    target_r_max: float = 0.65  # training targets: r ~ U[0, r_max] around the foot (the reference's cylinder)
    target_z_range: tuple[float, float] = (0.25, 0.5)  # and z ~ U[z_range] (the test grid spans r <= 0.78, z <= 0.6)
    updates_per_episode: float = 1.0  # gradient steps per harvested episode after the warm-up (reference: 1)

    def check(self):
        _check_number("train.updates_per_episode", self.updates_per_episode)
        z = self.target_z_range
        if not (isinstance(self.target_r_max, (int, float)) and self.target_r_max > 0 and len(z) == 2 and 0 < z[0] < z[1]):
            raise ValueError(f"train.target_r_max must be > 0 and train.target_z_range two heights 0 < lo < hi, "
                             f"got {self.target_r_max!r} and {z!r}")


@dataclasses.dataclass(frozen=True)
class RunConfig:
    train: TrainConfig = TrainConfig()
    train_params: TrainParams = TrainParams()
    td3: TD3Config = TD3Config()
    td3_hparams: TD3Hparams = TD3Hparams()
    sim: SimConfig = SimConfig()
    sim_params: SimParams = SimParams()

    def __post_init__(self):
        self.train_params.check()
        for name in ("bc_weight", "expl_noise", "expl_noise_final", "expl_noise_decay", "lr_final_scale", "lr_decay"):
            _check_number(f"td3.{name}", getattr(self.td3_hparams, name))
        _check_number("td3.reward_scale", self.td3_hparams.reward_scale, positive=True)
        if self.td3_hparams.bc_weight > 0 and not self.train.demonstrations:
            raise ValueError("td3.bc_weight > 0 clones demonstrations: set train.demonstrations=FILE "
                             "(python -m jumpjax.grl.demonstrations makes one)")


RUN = "run"  # the value of a decay's horizon that means "over the whole run" (make_config, run_horizon)
RUN_HORIZONS = ("td3.expl_noise_decay", "td3.lr_decay")  # the fields that take RUN
FAST_SIM = {f"sim.{name}": value for name, value in FAST_SOLVER.items()}
# Domain randomisation of the "dr" preset, chosen a priori to span the robustness sweep of
# eval.py --robustness (mass +-20 %, mu 0.6..0.8, gains +-20 %, delay to 5 ms, 7 Nm), not tuned on it.
DR_RANGES = "mass=0.8:1.2,friction=0.5:1.0,kp=0.75:1.25,kd=0.75:1.25,delay=0:5,tau_max=6.5:8"

# The CPU presets' statics: fast mode, the closed-form IK (the numeric IK's 200-step loop is the
# costliest part of a CPU jump) and B = 125 pool slots: at 12k episodes 61.5 +- 2.1 of 300 held-out
# random targets within 10 % against 23.5 +- 0.7 at B = 500 and 19 +- 2.8 at B = 2000 (2 seeds
# each, BENCHMARKS.md "Pool slots"), for 13 % more CPU time with 2 agents: fresher actions.
CPU_STATICS = {"train.batch_jumps": 125, "train.chunk_episodes": 1000, "train.agent_updates": "sequential",
               "sim.ik": "closed_form", **FAST_SIM}
# best's learning settings (the "best" and "quick" presets): LayerNorm in the critic, the exploration
# std decaying linearly from 0.4 to 0.1 over the run's learned episodes.
BEST_LEARNING = {"td3.critic_layernorm": True, "td3.expl_noise_final": 0.1, "td3.expl_noise_decay": RUN}

PRESETS: dict[str, dict[str, Any]] = {
    # the reference settings, 100k episodes (batch size per backend: BACKEND_DEFAULTS)
    "paper": {},
    # the reference settings, trained in the fast simulator mode (float32, Newton 3, line search 1)
    "fast": FAST_SIM,
    # "fast" with LayerNorm in the critic's hidden layers and the exploration std decaying linearly
    # from 0.4 to 0.1 over the run's learned episodes (train.episodes - train.random_episodes, "run":
    # 98,720 at 100k): the best cell of the CPU study on its two validation sets (cpu_study preset, 12k
    # episodes, 4 seeds each; random:500:1 within 10 %: 294 +- 35 against 225 +- 30 for LayerNorm alone,
    # 184 +- 26 for the previous best (the decaying noise with 2 updates per episode) and 98 +- 16 for
    # the reference; BENCHMARKS.md "The critic's architecture on the CPU"). LayerNorm is static, so
    # best compiles its own program. At 100k on one H100 (4 seeds, MuJoCo C): 9.9 / 11.5 / 486 on the
    # grid (BENCHMARKS.md "`best` at 100k on one H100").
    "best": {**FAST_SIM, **BEST_LEARNING},
    # "fast" on a domain-randomised robot: one perturbation per training jump (DR_RANGES)
    "dr": {**FAST_SIM, "sim.randomize": DR_RANGES},
    # the README's CPU run: best's learning settings (LayerNorm in the critic, the decaying noise) on
    # the CPU statics, 5000 episodes, one accurate grid evaluation at the end. On 2 CPU cores train.py
    # took 3 min 35 s with a cold cache (5 min 14 s in a slower sitting of the same machine) and
    # reached 24.9 / 25.9 / 273 on the grid (one seed; 4 seeds: 31.1 / 24.0 / 177; BENCHMARKS.md
    # "The quick preset"). The episode count was chosen by the 4-minute goal, not by a score.
    "quick": {**CPU_STATICS, **BEST_LEARNING, "train.episodes": 5000, "train.eval_every": 5000,
              "train.checkpoint_episodes": (5000,), "train.checkpoint_every": 2000},
    # the CPU study's base (called "quick" until 2026-12-21): the reference's learning settings on
    # the CPU statics, 12k episodes, one accurate grid evaluation at the end, a rolling checkpoint
    # every 4000 episodes. bench/sweep.py --preset cpu_study runs the study's cells on it.
    "cpu_study": {**CPU_STATICS, "train.episodes": 12_000, "train.eval_every": 12_000,
                  "train.checkpoint_episodes": (12_000,), "train.checkpoint_every": 4000},
    # CI-sized smoke run (the closed-form IK: the tests of the training machinery need no numeric IK)
    "tiny": {"sim.ik": "closed_form", "train.episodes": 144, "train.batch_jumps": 24, "train.chunk_episodes": 48,
             "train.random_episodes": 48, "train.eval_every": 48, "train.checkpoint_episodes": (48, 96),
             "train.checkpoint_every": 48, "train.buffer_capacity": 1000, "train.eval_targets": "random:24:0", "td3.hidden": 16, "td3.batch_size": 16},
}

# Jumps per batch where the preset leaves it open. A GPU runs 5000 jumps in about the time of
# 1000 (the batch loop is latency-bound there), and on one H100 the paper preset reached better
# RPE with 5000 (results/h100_paper_b5000) than with 1000 (results/h100_paper_b1000). A GPU also
# defers the milestone evaluations: one accurate 726-jump rollout is latency-bound there, so five
# of them together cost about what one costs. A CPU makes several agents' updates one agent after another
# (train.agent_updates): it pays for a masked vmapped step in full (BENCHMARKS.md, "the 8-seed program part by part").
BACKEND_DEFAULTS = {"gpu": {"train.batch_jumps": 5000, "train.chunk_episodes": 5000, "train.eval_deferred": True},
                    "cpu": {"train.agent_updates": "sequential"}}

_SECTIONS = {"train": ("train", "train_params"), "td3": ("td3", "td3_hparams"), "sim": ("sim", "sim_params")}


def _section_fields(section: str) -> dict[str, tuple[str, Any]]:
    """field name -> (RunConfig attribute, default value) for one section."""
    if section not in _SECTIONS:
        raise ValueError(f"unknown config section {section!r}; sections are {sorted(_SECTIONS)}")
    fields = {}
    for attr in _SECTIONS[section]:
        if attr is None:
            continue
        cls = type(getattr(RunConfig(), attr))
        for f in dataclasses.fields(cls):
            fields[f.name] = (attr, getattr(cls(), f.name))
    return fields


def _parse_value(key: str, text: str, default: Any) -> Any:
    try:
        if isinstance(default, bool):
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError("expected true or false")
            return text.lower() in ("true", "1")
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            return float(text)
        if isinstance(default, tuple):
            items = [s for s in text.replace("(", "").replace(")", "").split(",") if s.strip()]
            kind = type(default[0]) if default and not isinstance(default[0], tuple) else float
            return tuple(kind(s) for s in items)
        if default is None:
            return None if text.lower() == "none" else float(text)
        return text
    except ValueError as err:
        raise ValueError(f"bad value for {key}: {text!r} ({err})") from None


def _split_override(item: str) -> tuple[str, str, str]:
    if "=" not in item or "." not in item.split("=", 1)[0]:
        raise ValueError(f"override {item!r} is not of the form section.field=value")
    key, value = item.split("=", 1)
    section, name = key.strip().split(".", 1)
    return section, name, value.strip()


def _resolve(section: str, name: str) -> list[tuple[str, str, Any]]:
    """(attribute, field, default) targets of one override key, with the td3.lr alias; a named
    term of a NamedTuple field (``sim.weights.ballistic``) resolves to (attribute, "weights.ballistic", default)."""
    fields = _section_fields(section)
    if "." in name:
        field, term = name.split(".", 1)
        value = fields.get(field, (None, None))[1]
        if not hasattr(value, "_fields"):
            raise ValueError(f"{section}.{field} has no named terms; cannot set {section}.{name}")
        if term not in value._fields:
            raise ValueError(f"unknown term {term!r} of {section}.{field}; terms are: {', '.join(value._fields)}")
        return [(fields[field][0], name, getattr(value, term))]
    names = ["actor_lr", "critic_lr"] if (section, name) == ("td3", "lr") else [name]
    for n in names:
        if n not in fields:
            raise ValueError(f"unknown config field {section}.{name}; {section} has: {', '.join(sorted(fields))}"
                             + (", lr" if section == "td3" else ""))
    return [(fields[n][0], n, fields[n][1]) for n in names]


def apply_overrides(cfg: RunConfig, overrides: dict[str, Any] | list[str]) -> RunConfig:
    """Returns cfg with ``section.field`` values replaced (strings are parsed by field type).

    All changes to one section are applied together, so that cross-field checks see the result.
    """
    items = overrides.items() if isinstance(overrides, dict) else [(k, v) for k, _, v in
                                                                    (i.partition("=") for i in overrides)]
    changes: dict[str, dict[str, Any]] = {}
    for key, value in items:
        section, name, _ = _split_override(f"{key}=x")
        for attr, field, default in _resolve(section, name):
            parsed = _parse_value(key, value, default) if isinstance(value, str) else value
            if attr.startswith("sim") and isinstance(default, tuple) and len(parsed) != len(default):
                raise ValueError(f"bad value for {key}: expected {len(default)} numbers, got {len(parsed)}")
            changes.setdefault(attr, {})[field] = parsed
    return dataclasses.replace(cfg, **{attr: _replace(getattr(cfg, attr), fields) for attr, fields in changes.items()})


def _replace(section, fields: dict):
    """``dataclasses.replace`` that also sets named terms (``weights.ballistic``) and keeps
    NamedTuple fields NamedTuples when given as plain sequences."""
    whole, terms = {}, {}
    for name, value in fields.items():
        if "." in name:
            field, term = name.split(".", 1)
            terms.setdefault(field, {})[term] = value
        else:
            whole[name] = value
    for name, value in list(whole.items()):
        kind = type(getattr(section, name))
        if hasattr(kind, "_fields") and not isinstance(value, kind):
            whole[name] = _named(kind, value, name)
    for name, changed in terms.items():
        whole[name] = whole.get(name, getattr(section, name))._replace(**changed)
    return dataclasses.replace(section, **whole)


def _named(kind, value, name: str):
    """A NamedTuple of ``kind`` from a dict of its terms or a sequence in its order."""
    if isinstance(value, dict):
        unknown = set(value) - set(kind._fields)
        if unknown or len(value) != len(kind._fields):
            raise ValueError(f"{name} must name every term of {', '.join(kind._fields)}; got {sorted(value)}")
        return kind(**{k: float(v) for k, v in value.items()})
    if len(value) != len(kind._fields):
        raise ValueError(f"{name} needs {len(kind._fields)} values ({', '.join(kind._fields)}), got {len(value)}")
    return kind(*(float(v) for v in value))


TRACED = ("train_params", "td3_hparams", "sim_params")  # the RunConfig attributes a sweep may vary


def sweep_grid(specs: list[str]) -> list[dict[str, float]]:
    """``td3.actor_lr=1e-4,3e-4 sim.kp=8,10`` -> the Cartesian product as override dicts."""
    axes = []
    for spec in specs:
        section, name, values = _split_override(spec)
        for attr, _, _ in _resolve(section, name):
            if attr not in TRACED:
                raise ValueError(f"{section}.{name} is static (it changes shapes or the program); "
                                 "only traced fields can be swept")
        try:
            numbers = [float(v) for v in values.split(",") if v.strip()]
        except ValueError:
            raise ValueError(f"bad sweep values for {section}.{name}: {values!r}") from None
        if not numbers:
            raise ValueError(f"no sweep values for {section}.{name}")
        axes.append([(f"{section}.{name}", v) for v in numbers])
    return [dict(combo) for combo in itertools.product(*axes)] if axes else [{}]


def learned_episodes(cfg: RunConfig) -> float:
    """Episodes after the random warm-up: the horizon that ``td3.expl_noise_decay=run`` stands for."""
    return float(max(cfg.train.episodes - cfg.train.random_episodes, 1))


def run_horizon(key: str, cfg: RunConfig, updates_per_episode: float | None = None) -> float:
    """What ``RUN`` stands for in ``key`` (one of ``RUN_HORIZONS``): the run's learned episodes for
    the exploration decay (counted in episodes), the updates they make for the learning-rate decay
    (counted in updates: learned episodes x ``train.updates_per_episode``, or the value given)."""
    if key not in RUN_HORIZONS:
        raise ValueError(f"{key} takes no {RUN!r}; the fields that do are {RUN_HORIZONS}")
    if key == "td3.expl_noise_decay":
        return learned_episodes(cfg)
    upe = cfg.train_params.updates_per_episode if updates_per_episode is None else float(updates_per_episode)
    return float(max(math.floor(learned_episodes(cfg) * upe), 1))


def make_config(preset: str = "paper", overrides: list[str] = (), backend: str = "cpu") -> RunConfig:
    """The preset, the backend's defaults where the preset leaves them open, then ``overrides``.

    A ``RUN_HORIZONS`` field set to ``run`` (a preset's or an override's, whichever comes last) is
    resolved after everything else (``run_horizon``), so that it follows ``train.episodes``.
    """
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; presets are {sorted(PRESETS)}")
    defaults = {k: v for k, v in BACKEND_DEFAULTS.get(backend, {}).items()
                if preset in ("paper", "fast", "best", "dr") and k not in PRESETS[preset]}
    items = list({**defaults, **PRESETS[preset]}.items())
    for item in overrides:
        section, name, value = _split_override(item)
        items.append((f"{section}.{name}", value))
    last = dict(items)
    over_run = [k for k in RUN_HORIZONS if isinstance(last.get(k), str) and last[k].lower() == RUN]
    cfg = apply_overrides(RunConfig(), {k: v for k, v in last.items() if k not in over_run})
    return apply_overrides(cfg, {k: run_horizon(k, cfg) for k in over_run}) if over_run else cfg


_ATTRS = {"train": TrainConfig, "train_params": TrainParams, "td3": TD3Config, "td3_hparams": TD3Hparams,
          "sim": SimConfig, "sim_params": SimParams}


def to_dict(cfg: RunConfig) -> dict:
    def plain(x):
        if dataclasses.is_dataclass(x):
            return {f.name: plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
        if hasattr(x, "_asdict"):  # named terms (reward weights) by name
            return {k: plain(v) for k, v in x._asdict().items()}
        if isinstance(x, (tuple, list)):
            return [plain(v) for v in x]
        if hasattr(x, "tolist"):
            return x.tolist()
        return x
    return {attr: plain(getattr(cfg, attr)) for attr in _ATTRS}


def from_dict(data: dict) -> RunConfig:
    """Inverse of ``to_dict``; raises ValueError naming the offending field."""
    def tuples(x):
        return tuple(tuples(v) for v in x) if isinstance(x, list) else x
    parts = {}
    data = dict(data)
    if isinstance(data.get("train"), dict):  # runs recorded while these were static train fields
        train, params = dict(data["train"]), dict(data.get("train_params", {}))
        params.update({k: train.pop(k) for k in ("target_r_max", "target_z_range", "updates_per_episode") if k in train})
        data["train"], data["train_params"] = train, params
    for attr, cls in _ATTRS.items():
        section = data.get(attr)
        if not isinstance(section, dict):
            raise ValueError(f"config has no section {attr!r}")
        known = {f.name for f in dataclasses.fields(cls)}
        if attr == "sim":  # fields a run recorded before them lacks
            section = as_recorded(section)
        if attr == "td3":  # runs recorded before the task's sizes left TD3Config
            section = {k: v for k, v in section.items() if (k, v) not in (("obs_dim", 6), ("act_dim", 5))}
        unknown = set(section) - known
        if unknown:
            raise ValueError(f"config section {attr!r} has unknown fields {sorted(unknown)}")
        parts[attr] = _replace(cls(), {k: tuples(v) for k, v in section.items()})
    return RunConfig(**parts)


def dumps(cfg: RunConfig, **extra) -> str:
    return json.dumps(dict(to_dict(cfg), **extra), indent=2)
