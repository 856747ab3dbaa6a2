"""The E2E run configuration: sections, presets, ``--set`` overrides and JSON (reference §7 defaults).

Sections: ``train`` (``E2ETrainConfig``: algorithm, N, budget, cadences), ``env``
(``EnvConfig``: action hold, curriculum, reward weights), ``td3`` (``TD3Config`` and
``TD3Hparams``, as in GRL), ``offpolicy`` (``OffPolicyConfig``: the TD3 loop), ``ppo``
(``PPOConfig``: brax PPO's arguments) and ``sim`` (``SimConfig`` and ``SimParams``, as in GRL:
the same robot, PD gains, contact and solver settings). Overrides are ``section.field=value``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any, NamedTuple

from jumpjax.agents.td3 import TD3Config, TD3Hparams
from jumpjax.jump.config import FAST_SOLVER, SimConfig, SimParams, as_recorded
from jumpjax.runs.run_config import _parse_value, _replace, _split_override

ALGOS = ("td3", "ppo")


class E2EWeights(NamedTuple):
    """Weights of the per-ms E2E cost terms (reference §7); ``--set env.weights.smoothness=1``."""

    unilateral: float = 1000.0
    friction: float = 0.1
    fall: float = 10.0  # the reference's "singularity" slot, used for the fall
    joint_range: float = 0.01
    joint_torque: float = 1000.0
    no_touchdown: float = 10.0
    smoothness: float = 0.5


COST_NAMES = E2EWeights._fields


def _positive_int(section: str, obj, names, minimum=1):
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise ValueError(f"{section}.{name} must be an int >= {minimum}, got {value!r}")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Static settings of the E2E environment (reference §7)."""

    hold_steps: int = 5  # physics steps (1 ms) per env step: the agent acts at 200 Hz
    action_scale: float = math.pi / 2  # q_des = q0 + action_scale * a
    episodes_per_target: int = 21  # the reference's counter > 20
    curriculum_start: float = 0.5  # scale s of the target region at the first target
    curriculum_step: float = 0.004  # added to s per new target, up to 1
    curriculum_envs: int = 0  # envs whose targets the curriculum counts (0: all of the run's N)
    apex_com_z: float = 0.26  # apex also needs com_z above this [m]
    fall_com_z: float = 0.05  # com_z below this ends the episode (fall) [m]
    touchdown_force: float = 1.0  # F_z above this after apex is touchdown [N]
    fall_cost: float = 100.0
    no_touchdown_cost: float = 100.0  # charged at the timeout step
    smooth_first: float = 2.5  # smoothness = 2.5 |a_j - a_j-1|^2 + 1.5 |a_j - 2 a_j-1 + a_j-2|^2
    smooth_second: float = 1.5
    weights: E2EWeights = E2EWeights()

    def __post_init__(self):
        _positive_int("env", self, ("hold_steps", "episodes_per_target"))
        _positive_int("env", self, ("curriculum_envs",), minimum=0)
        if not 0 < self.curriculum_start <= 1 or self.curriculum_step < 0:
            raise ValueError(f"env.curriculum_start must be in (0, 1] and env.curriculum_step >= 0, got "
                             f"{self.curriculum_start}, {self.curriculum_step}")
        if not self.action_scale > 0:
            raise ValueError(f"env.action_scale must be positive, got {self.action_scale}")


@dataclasses.dataclass(frozen=True)
class E2ETrainConfig:
    """What to train, with how many parallel environments, for how long, and when to look."""

    algo: str = "td3"
    num_envs: int = 256  # N, the same for both trainers
    env_steps: int = 1_000_000  # the paper's budget; each env step is 5 physics steps
    log_every: int = 20_000  # env steps per chunk (the host sees the state only then)
    eval_every: int = 200_000  # env steps between evaluations on eval_targets (and at the end); 0: none
    checkpoint_every: int = 200_000  # env steps between checkpoints (and at the end); 0: none
    eval_targets: str = "grid"
    seed: int = 0
    # checkpoints kept for the learning curve (the first at or after each), besides the latest
    checkpoint_milestones: tuple[int, ...] = (100_000, 200_000, 500_000, 1_000_000, 2_000_000, 5_000_000,
                                              10_000_000, 20_000_000, 50_000_000, 100_000_000)

    def __post_init__(self):
        if self.algo not in ALGOS:
            raise ValueError(f"train.algo must be one of {ALGOS}, got {self.algo!r}")
        _positive_int("train", self, ("num_envs", "env_steps", "log_every"))
        _positive_int("train", self, ("eval_every", "checkpoint_every"), minimum=0)


@dataclasses.dataclass(frozen=True)
class OffPolicyConfig:
    """The E2E TD3 loop (reference §7): warm-up, exploration schedule, update ratio, buffer."""

    random_steps: int = 10_000  # env steps (over all envs) of uniform random actions first
    noise_start: float = 0.3  # exploration std at the first target
    noise_final: float = 0.1
    noise_decay: float = 0.0002  # std decrease per new target (over all envs)
    updates_per_step: float = 1.0  # gradient steps per collected transition (reference: 100 per 100)
    train_every: int = 100  # transitions between blocks of gradient steps (the reference's 100)
    buffer_capacity: int = 1_000_000
    reward_scale: float = 1.0  # the critic learns scaled rewards (reference: raw)

    def __post_init__(self):
        _positive_int("offpolicy", self, ("random_steps",), minimum=0)
        _positive_int("offpolicy", self, ("train_every", "buffer_capacity"))
        if not self.updates_per_step >= 0 or not self.reward_scale > 0:
            raise ValueError("offpolicy.updates_per_step must be >= 0 and offpolicy.reward_scale > 0")


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Arguments of ``brax.training.agents.ppo.train`` (brax's locomotion settings, sized for N)."""

    learning_rate: float = 3e-4
    entropy_cost: float = 1e-2
    discounting: float = 0.99
    unroll_length: int = 20
    batch_size: int = 256
    num_minibatches: int = 8
    num_updates_per_batch: int = 4
    normalize_observations: bool = True
    reward_scaling: float = 1e-3  # a ms near the target earns up to 34,539
    clipping_epsilon: float = 0.2
    gae_lambda: float = 0.95
    max_grad_norm: float = 1.0
    policy_hidden: tuple[int, ...] = (256, 512, 256)  # the TD3 networks' sizes
    value_hidden: tuple[int, ...] = (256, 512, 256)

    def __post_init__(self):
        _positive_int("ppo", self, ("unroll_length", "batch_size", "num_minibatches", "num_updates_per_batch"))
        if not self.policy_hidden or not self.value_hidden or min(self.policy_hidden + self.value_hidden) < 1:
            raise ValueError("ppo.policy_hidden and ppo.value_hidden must be positive layer sizes")

    def kwargs(self) -> dict:
        """The fields that ``ppo.train`` takes as they are."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name not in ("policy_hidden", "value_hidden")}


E2E_TD3 = TD3Config(hidden=256, critic="twin", batch_size=512, policy_delay=2, twin_grad_clip=5.0)
E2E_TD3_HPARAMS = TD3Hparams(actor_lr=1e-4, critic_lr=1e-4, tau=0.005, discount=0.99, expl_noise=0.3,
                             policy_noise=0.2, noise_clip=0.5)
E2E_SIM = dataclasses.replace(SimConfig(), **FAST_SOLVER)  # float32, Newton 3 / line search 1


@dataclasses.dataclass(frozen=True)
class E2EConfig:
    train: E2ETrainConfig = E2ETrainConfig()
    env: EnvConfig = EnvConfig()
    td3: TD3Config = E2E_TD3
    td3_hparams: TD3Hparams = E2E_TD3_HPARAMS
    offpolicy: OffPolicyConfig = OffPolicyConfig()
    ppo: PPOConfig = PPOConfig()
    sim: SimConfig = E2E_SIM
    sim_params: SimParams = SimParams()

    def __post_init__(self):
        n, p = self.train.num_envs, self.ppo
        if self.train.algo == "ppo" and (p.batch_size * p.num_minibatches) % n:
            raise ValueError(f"ppo.batch_size * ppo.num_minibatches ({p.batch_size * p.num_minibatches}) must be a "
                             f"multiple of train.num_envs ({n}): brax unrolls every env the same number of times")

    @property
    def curriculum_envs(self) -> int:
        return self.env.curriculum_envs or self.train.num_envs


_ATTRS = {"train": ("train",), "env": ("env",), "td3": ("td3", "td3_hparams"), "offpolicy": ("offpolicy",),
          "ppo": ("ppo",), "sim": ("sim", "sim_params")}

PRESETS: dict[str, dict[str, Any]] = {
    # the reference §7 settings; 1M env steps (the paper's budget)
    "e2e": {},
    # a CPU run of a few minutes
    "e2e_quick": {"train.num_envs": 32, "train.env_steps": 40_000, "train.log_every": 4000, "train.eval_every": 20_000,
                  "train.checkpoint_every": 20_000, "train.checkpoint_milestones": (20_000,),
                  "train.eval_targets": "random:32:0", "sim.ik": "closed_form",
                  "offpolicy.buffer_capacity": 100_000, "offpolicy.updates_per_step": 0.05,
                  "ppo.batch_size": 64, "ppo.num_minibatches": 4, "ppo.unroll_length": 10},
    # CI-sized smoke run
    "e2e_tiny": {"train.num_envs": 4, "train.env_steps": 160, "train.log_every": 40, "train.eval_every": 80,
                 "train.checkpoint_every": 80, "train.checkpoint_milestones": (80,), "train.eval_targets": "random:4:0", "sim.ik": "closed_form",
                 "offpolicy.random_steps": 40, "offpolicy.buffer_capacity": 1000, "offpolicy.train_every": 8,
                 "offpolicy.updates_per_step": 0.25, "td3.hidden": 8, "td3.batch_size": 16,
                 "ppo.batch_size": 4, "ppo.num_minibatches": 2, "ppo.unroll_length": 5, "ppo.num_updates_per_batch": 1,
                 "ppo.policy_hidden": (8,), "ppo.value_hidden": (8,)},
}
BACKEND_DEFAULTS = {"gpu": {"train.num_envs": 4096, "ppo.batch_size": 1024, "ppo.num_minibatches": 32}}


def _fields(section: str) -> dict[str, tuple[str, Any]]:
    if section not in _ATTRS:
        raise ValueError(f"unknown config section {section!r}; sections are {sorted(_ATTRS)}")
    out = {}
    for attr in _ATTRS[section]:
        value = getattr(E2EConfig(), attr)
        out.update({f.name: (attr, getattr(value, f.name)) for f in dataclasses.fields(value)})
    return out


def apply_overrides(cfg: E2EConfig, overrides) -> E2EConfig:
    """``cfg`` with ``section.field=value`` items (strings or a dict) applied; ``td3.lr`` sets both
    learning rates, ``env.weights.<term>`` one weight. Unknown names are a ValueError."""
    if isinstance(overrides, dict):
        items = list(overrides.items())
    else:
        items = [(f"{s}.{n}", v) for s, n, v in map(_split_override, overrides)]
    changes: dict[str, dict[str, Any]] = {}
    for key, value in items:
        section, name, _ = _split_override(f"{key}=x")
        fields = _fields(section)
        field, _, term = name.partition(".")
        names = ["actor_lr", "critic_lr"] if (section, name) == ("td3", "lr") else [field]
        for n in names:
            if n not in fields:
                raise ValueError(f"unknown config field {section}.{name}; {section} has: {', '.join(sorted(fields))}")
            attr, default = fields[n]
            if term:
                if not hasattr(default, "_fields") or term not in default._fields:
                    raise ValueError(f"{section}.{field} has no term {term!r}")
                default, n = getattr(default, term), f"{n}.{term}"
            parsed = _parse_value(key, value, default) if isinstance(value, str) else value
            changes.setdefault(attr, {})[n] = parsed
    return dataclasses.replace(cfg, **{a: _replace(getattr(cfg, a), f) for a, f in changes.items()})


def make_config(preset: str = "e2e", overrides=(), backend: str = "cpu", algo: str | None = None) -> E2EConfig:
    """A preset (with the backend's defaults for ``e2e``), ``algo`` and then ``overrides``."""
    if preset not in PRESETS:
        raise ValueError(f"unknown E2E preset {preset!r}; presets are {sorted(PRESETS)}")
    defaults = BACKEND_DEFAULTS.get(backend, {}) if preset == "e2e" else {}
    cfg = apply_overrides(E2EConfig(), {**defaults, **PRESETS[preset], **({"train.algo": algo} if algo else {})})
    return apply_overrides(cfg, list(overrides))


def to_dict(cfg: E2EConfig) -> dict:
    def plain(x):
        if dataclasses.is_dataclass(x):
            return {f.name: plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
        if hasattr(x, "_asdict"):
            return {k: plain(v) for k, v in x._asdict().items()}
        if isinstance(x, (tuple, list)):
            return [plain(v) for v in x]
        return x.tolist() if hasattr(x, "tolist") else x
    return {"method": "e2e", **{f.name: plain(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}}


def from_dict(data: dict) -> E2EConfig:
    """Inverse of ``to_dict``; a ValueError names what does not fit."""
    if data.get("method") != "e2e":
        raise ValueError("not an E2E configuration (no \"method\": \"e2e\")")

    def tuples(x):
        return tuple(tuples(v) for v in x) if isinstance(x, list) else x
    parts = {}
    for f in dataclasses.fields(E2EConfig):
        section = data.get(f.name)
        if not isinstance(section, dict):
            raise ValueError(f"E2E config has no section {f.name!r}")
        default = getattr(E2EConfig(), f.name)
        unknown = set(section) - {g.name for g in dataclasses.fields(default)}
        if unknown:
            raise ValueError(f"E2E config section {f.name!r} has unknown fields {sorted(unknown)}")
        if f.name == "sim":  # fields a run recorded before them lacks
            section = as_recorded(section)
        parts[f.name] = _replace(default, {k: tuples(v) for k, v in section.items()})
    return E2EConfig(**parts)


def is_e2e_run(path: str) -> bool:
    """Whether the run directory ``path`` holds an E2E run (config.json says ``"method": "e2e"``)."""
    import os

    try:
        with open(os.path.join(path, "config.json")) as f:
            return json.load(f).get("method") == "e2e"
    except (OSError, ValueError, AttributeError, TypeError):
        return False


def dumps(cfg: E2EConfig, **extra) -> str:
    return json.dumps(dict(to_dict(cfg), **extra), indent=2)
