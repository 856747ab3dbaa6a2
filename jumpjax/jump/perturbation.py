"""Named perturbations of the simulated robot: model error, as a traced pytree that batches.

A ``Perturbation`` changes the *simulated* robot only. The planner, the IK, the gravity
feed-forward and the CoM estimate keep the nominal model, as a controller does on hardware whose
model is wrong. Every field is stored relative to the nominal robot (a scale of 1, an offset of
0, a delay of 0), so the identity perturbation reproduces the nominal jump bit for bit, and a
batch of jumps can carry a batch of perturbations (``Simulator.reset(..., perturbation)``).

Users name them in physical units (``parse("mass=1.1,friction=0.6,delay=2")``):

======================  =========================================================  ==============
name                    what it changes                                            unit, range
======================  =========================================================  ==============
mass                    every link's mass and inertia (scale)                      x, 0.5..2
mass.<link>             one link: base, hip, upper_leg, lower_leg, foot (scale)    x, 0.5..2
com.x / com.y / com.z   the base link's CoM (offset)                               m, -0.05..0.05
friction                Coulomb friction of the foot contacts (both pairs)         mu, 0.05..2
solref.timeconst        contact stiffness: MuJoCo solref time constant             s, 0.002..0.05
solref.dampratio        contact damping ratio                                      1, 0.1..5
kp / kd                 the joint PD gains the actuators realise (scale)           x, 0.25..4
tau_max                 the actuators' torque limit                                Nm, 0.5..8
delay                   actuation delay: the torque applied d ms after it was set  ms, 0..5 int
damping                 viscous damping of the three leg joints                    Nm s/rad, 0..0.5
armature                reflected rotor inertia of the three leg joints            kg m^2, 0..0.01
======================  =========================================================  ==============

Both engines apply the same arithmetic (``model_fields`` on jnp in MJX, on numpy in MuJoCo C).
Neither recomputes MuJoCo's derived constants (``mj_setConst``: invweight0, subtree masses),
so the two engines stay comparable jump by jump; those constants set the contact softness
scaling, not the dynamics. The tau_max limit above 8 Nm is not offered: the MJCF's motors clip
at 8 Nm (ctrlrange).
"""

from __future__ import annotations

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

LINKS = {"base": "base_link", "hip": "lf_hip_assembly", "upper_leg": "lf_upper_leg",
         "lower_leg": "lf_lower_leg", "foot": "lf_foot"}
LEG_DOFS = slice(3, 6)  # the three leg joints (after the base's x, y, z sliders)
MAX_DELAY = 5  # [ms] = physics steps
NOMINAL_TAU_MAX = 8.0  # SimParams.tau_max: the reference torque limit (absolute tau_max is relative to it)
MODEL_FIELDS = ("body_mass", "body_inertia", "body_ipos", "pair_friction", "pair_solref", "dof_damping", "dof_armature")


@struct.dataclass
class Perturbation:
    """One simulated robot's deviation from the nominal model (identity: ``nominal()``)."""

    link_mass: jax.Array  # (5,) mass and inertia scale of base, hip, upper_leg, lower_leg, foot
    base_com: jax.Array  # (3,) offset of the base link's CoM [m]
    friction: jax.Array  # scale of the foot pairs' sliding friction
    solref: jax.Array  # (2,) scale of the foot pairs' (timeconst, dampratio)
    kp: jax.Array  # scale of the realised PD stiffness
    kd: jax.Array  # scale of the realised PD damping
    tau_max: jax.Array  # scale of the actuator torque limit
    delay: jax.Array  # int32 actuation delay [physics steps = ms]
    damping: jax.Array  # (3,) leg joint damping [Nm s/rad] (nominal 0)
    armature: jax.Array  # (3,) leg joint armature [kg m^2] (nominal 0)

    @staticmethod
    def nominal(dtype=None, xp=jnp) -> "Perturbation":
        dtype = dtype or jnp.result_type(float)
        one, zero = (lambda *s: xp.ones(s, dtype)), (lambda *s: xp.zeros(s, dtype))
        return Perturbation(link_mass=one(len(LINKS)), base_com=zero(3), friction=one(), solref=one(2),
                            kp=one(), kd=one(), tau_max=one(), delay=xp.zeros((), xp.int32),
                            damping=zero(3), armature=zero(3))

    def cast(self, dtype, xp=jnp) -> "Perturbation":
        """Float fields as ``dtype``, the delay as int32 (the engines' precision)."""
        return jax.tree.map(lambda x: xp.asarray(x, dtype=xp.int32 if jnp.issubdtype(x.dtype, jnp.integer)
                                                 else dtype), self)


@dataclasses.dataclass(frozen=True)
class Name:
    """A user-facing perturbation: field, component, how a value maps to the field, and its range."""

    field: str
    index: object  # component(s) of the field, or None for the whole field
    kind: str  # "scale" (the value is the field), "offset", "relative:<nominal>" (value / nominal), "int"
    low: float
    high: float
    unit: str


def _names() -> dict[str, Name]:
    names = {"mass": Name("link_mass", None, "scale", 0.5, 2.0, "x")}
    names.update({f"mass.{link}": Name("link_mass", i, "scale", 0.5, 2.0, "x") for i, link in enumerate(LINKS)})
    names.update({f"com.{axis}": Name("base_com", i, "offset", -0.05, 0.05, "m") for i, axis in enumerate("xyz")})
    names.update({
        "friction": Name("friction", None, "relative:foot_friction", 0.05, 2.0, "mu"),
        "solref.timeconst": Name("solref", 0, "relative:timeconst", 0.002, 0.05, "s"),
        "solref.dampratio": Name("solref", 1, "relative:dampratio", 0.1, 5.0, ""),
        "kp": Name("kp", None, "scale", 0.25, 4.0, "x"),
        "kd": Name("kd", None, "scale", 0.25, 4.0, "x"),
        "tau_max": Name("tau_max", None, "relative:tau_max", 0.5, NOMINAL_TAU_MAX, "Nm"),
        "delay": Name("delay", None, "int", 0, MAX_DELAY, "ms"),
        "damping": Name("damping", None, "offset", 0.0, 0.5, "Nm s/rad"),
        "armature": Name("armature", None, "offset", 0.0, 0.01, "kg m^2"),
    })
    return names


NAMES = _names()


def _nominal_values(cfg) -> dict[str, float]:
    return {"foot_friction": cfg.foot_friction, "timeconst": cfg.contact_solref[0],
            "dampratio": cfg.contact_solref[1], "tau_max": NOMINAL_TAU_MAX}


def parse(text: str) -> dict[str, float]:
    """``"mass=1.1,friction=0.6"`` -> {name: value}, checked against ``NAMES`` and their ranges."""
    values = {}
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        if "=" not in item:
            raise ValueError(f"perturbation {item!r} is not NAME=VALUE; names are {sorted(NAMES)}")
        name, value = (s.strip() for s in item.split("=", 1))
        try:
            values[name] = float(value)
        except ValueError:
            raise ValueError(f"perturbation {name}: {value!r} is not a number") from None
    check(values)
    return values


def check(values: dict[str, float]) -> None:
    for name, value in values.items():
        if name not in NAMES:
            raise ValueError(f"unknown perturbation {name!r}; names are {sorted(NAMES)}")
        spec = NAMES[name]
        if not (np.isfinite(value) and spec.low <= value <= spec.high):
            raise ValueError(f"perturbation {name}={value} is out of range [{spec.low}, {spec.high}] {spec.unit}")
        if spec.kind == "int" and value != int(value):
            raise ValueError(f"perturbation {name} must be a whole number of {spec.unit}, got {value}")


def _field_value(spec: Name, value, cfg):
    if spec.kind.startswith("relative:"):
        return value / _nominal_values(cfg)[spec.kind.split(":", 1)[1]]
    return value


def make(values: dict[str, float], cfg, dtype=np.float64) -> Perturbation:
    """A (numpy) ``Perturbation`` from named values in physical units; ``cfg`` (a SimConfig) gives
    the nominal friction and contact parameters. Unnamed fields stay nominal."""
    check(values)
    fields = {k: np.array(v) for k, v in Perturbation.nominal(dtype, np).__dict__.items()}
    for name in sorted(values, key=lambda n: (n != "mass", n)):  # "mass" first, then one link on top
        spec, value = NAMES[name], _field_value(NAMES[name], values[name], cfg)
        target = fields[spec.field]
        index = Ellipsis if spec.index is None else spec.index
        if spec.kind == "int":
            target[...] = int(value)
        elif name.startswith("mass."):
            target[index] = target[index] * value
        else:
            target[index] = value
    return Perturbation(**fields)


def stack(perturbations) -> Perturbation:
    """A batch (leading axis) of perturbations."""
    return jax.tree.map(lambda *xs: np.stack(xs), *perturbations)


# ---- domain randomisation -----------------------------------------------------------------
_RANGE = re.compile(r"^\s*([\w.]+)\s*=\s*([^:]+?)\s*(?::\s*(.+?))?\s*$")


def parse_ranges(text: str) -> dict[str, tuple[float, float]]:
    """``"mass=0.9:1.1,friction=0.6:1.0,delay=0:3"`` -> {name: (low, high)} (a single value: fixed)."""
    ranges = {}
    for item in (s for s in text.split(",") if s.strip()):
        match = _RANGE.match(item)
        if not match:
            raise ValueError(f"randomisation {item!r} is not NAME=LOW:HIGH; names are {sorted(NAMES)}")
        name, low, high = match.group(1), match.group(2), match.group(3) or match.group(2)
        try:
            low, high = float(low), float(high)
        except ValueError:
            raise ValueError(f"randomisation {item!r}: bounds must be numbers") from None
        if low > high:
            raise ValueError(f"randomisation {name}: low {low} > high {high}")
        check({name: low})
        check({name: high})
        ranges[name] = (low, high)
    return ranges


def sample(key, ranges: dict[str, tuple[float, float]], cfg, dtype) -> Perturbation:
    """One perturbation drawn uniformly from ``ranges`` (integers uniformly among whole values);
    names left out stay nominal. Pure and jittable; vmap over keys for a batch."""
    pert = Perturbation.nominal(dtype)
    fields = dict(pert.__dict__)
    keys = jax.random.split(key, max(len(ranges), 1))
    for k, name in zip(keys, sorted(ranges, key=lambda n: (n != "mass", n))):
        spec, (low, high) = NAMES[name], ranges[name]
        index = Ellipsis if spec.index is None else spec.index
        if spec.kind == "int":
            value = jax.random.randint(k, (), int(low), int(high) + 1, dtype=jnp.int32)
        else:
            lo, hi = _field_value(spec, low, cfg), _field_value(spec, high, cfg)
            value = jax.random.uniform(k, (), dtype, lo, hi)
        target = fields[spec.field]
        if spec.kind == "int":
            fields[spec.field] = value
        elif name.startswith("mass."):
            fields[spec.field] = target.at[index].multiply(value)
        else:
            fields[spec.field] = target.at[index].set(value) if target.ndim else value.astype(target.dtype)
    return Perturbation(**fields)


# ---- applying it --------------------------------------------------------------------------
def body_links(model) -> np.ndarray:
    """For every body of an ``MjModel``, its index in ``LINKS``, or -1."""
    import mujoco

    out = np.full(model.nbody, -1)
    for i, body in enumerate(LINKS.values()):
        out[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)] = i
    return out


def model_fields(xp, nominal: dict, links: np.ndarray, pert: Perturbation) -> dict:
    """The perturbed values of ``MODEL_FIELDS`` from their nominal ones (arrays of namespace ``xp``).

    Scales multiply, offsets add, so the identity perturbation returns the nominal values exactly.
    """
    is_link = links >= 0
    body_scale = xp.where(xp.asarray(is_link), pert.link_mass[np.maximum(links, 0)], 1.0)
    is_base = (links == 0)[:, None]
    pf = nominal["pair_friction"]
    zeros3 = xp.zeros(3, dtype=nominal["dof_damping"].dtype)
    return dict(
        body_mass=nominal["body_mass"] * body_scale,
        body_inertia=nominal["body_inertia"] * body_scale[:, None],
        body_ipos=nominal["body_ipos"] + xp.where(xp.asarray(is_base), pert.base_com[None, :], 0.0),
        pair_friction=xp.concatenate([pf[:, :2] * pert.friction, pf[:, 2:]], axis=1),
        pair_solref=nominal["pair_solref"] * pert.solref[None, :],
        dof_damping=nominal["dof_damping"] + xp.concatenate([zeros3, pert.damping]),
        dof_armature=nominal["dof_armature"] + xp.concatenate([zeros3, pert.armature]),
    )


def actuator(params, pert: Perturbation):
    """The SimParams the actuators realise: scaled gains and torque limit (the costs keep ``params``)."""
    return params.replace(kp=params.kp * pert.kp, kd=params.kd * pert.kd, tau_max=params.tau_max * pert.tau_max)


def delayed_torque(xp, queue, tau, delay):
    """(torque applied now, next queue): ``queue[i]`` holds the torque set i + 1 steps ago."""
    applied = xp.where(delay == 0, tau, queue[xp.clip(delay - 1, 0, MAX_DELAY - 1)])
    return applied, xp.concatenate([tau[None, :], queue[:-1]], axis=0)


def describe(values: dict[str, float]) -> str:
    """A short label such as ``mass=1.1,friction=0.6`` (``nominal`` for none)."""
    return ",".join(f"{k}={v:g}" for k, v in values.items()) or "nominal"
