"""Simulator configuration: static fields (shapes, modes) apart from traced ones (gains, weights).

``SimConfig`` is hashable and enters ``jax.jit`` as a static argument; changing it recompiles.
``SimParams`` is a pytree of arrays, so sweeps can ``vmap`` over gains and reward weights.
Defaults follow the authors' code (reference-implementation.md); paper variants are flags.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from jumpjax.jump import perturbation
from jumpjax.jump.planner import ACTION_RANGES
from jumpjax.jump.reward import REFERENCE_WEIGHTS, Costs
from jumpjax.robot.description import DT

C0_REFERENCE = (-0.01303, 0.00229, 0.25252)  # the reference's hard-coded initial CoM
PAPER_PLATFORM = (0.05, 0.05, 0.01)  # the paper's 5 cm platform (the code's is 10 cm)


# Solver settings, named once. ACCURATE: evaluation and the MJX-vs-MuJoCo C parity. FAST: the
# cheapest training setting whose physics matches ACCURATE on the authors' 100k actions
# (BENCHMARKS.md, "Fast-mode solver settings"): float32 is harmless, one Newton iteration is not
# (median landing gap to Gazebo 5.0 cm against 2.7, 128 feasible against 184 on every 2nd target).
ACCURATE_SOLVER = dict(float64=True, solver="newton", solver_iterations=4, ls_iterations=4)
FAST_SOLVER = dict(float64=False, solver="newton", solver_iterations=3, ls_iterations=1)

# Fields added after run directories were first recorded, with the value that reproduces how those
# runs ran: a saved ``sim`` section without them loads with these (run_config / e2e config ``from_dict``).
RECORDED_BEFORE = dict(linalg="library")


def as_recorded(section: dict) -> dict:
    """A saved ``sim`` section, with ``RECORDED_BEFORE``'s value for each field it predates."""
    return {**RECORDED_BEFORE, **section}


CHOICES = dict(solver=("newton", "cg"), ik=("numeric", "closed_form"), friction_cone=("elliptic", "pyramidal"),
               platform_anchor=("centre", "top"), start=("reference", "touching"),
               liftoff_velocity=("base", "com"), linalg=("unrolled", "library"))


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static simulator settings."""

    platform_size: tuple[float, float, float] = (0.10, 0.10, 0.01)  # full x, y, z size [m]
    ik_com_offset: bool = False  # False: the IK treats the CoM as the base origin (reference)
    costs_on_measured: bool = False  # joint-range / torque costs on measured q, applied tau
    full_gravity_compensation: bool = False  # also compensate the leg links' own weight
    soft_limits: bool = True  # Gazebo's safety-controller effort envelope (reference §2)
    # MJX's constraint solver: "newton" (the MJCF's, and MuJoCo C's); "cg" needs no Cholesky factorisation per
    # iteration (on a GPU one cuSOLVER call per Newton step: BENCHMARKS.md, "The chunk's profile on one H100").
    # An experiment for the fast mode, not validated for training
    solver: str = "newton"
    # how MJX factorises its 6 x 6 mass matrix and Newton Hessian: "unrolled", element-wise arithmetic
    # that XLA fuses (jumpjax.jump.small_linalg); "library", jax.scipy's cho_factor / cho_solve (a
    # LAPACK or cuSOLVER call each; run directories recorded before the field load with it)
    linalg: str = "unrolled"
    solver_iterations: int = 4  # MJX solver iterations (MuJoCo C keeps the MJCF's 100)
    ls_iterations: int = 4  # MJX line-search iterations
    float64: bool = True  # MJX in float64 (needs jax_enable_x64); float32 diverges on some jumps
    timeout: float = 2.0  # episode timeout after release [s]
    action_ranges: tuple = ACTION_RANGES
    c0: tuple[float, float, float] = C0_REFERENCE  # Bezier start and observation
    # --- fidelity to the reference (bench/replay_reference.py measures each against Gazebo) ---
    ik: str = "numeric"  # "numeric": the reference's 200-step DLS from q0; "closed_form": knee-backward branch
    friction_cone: str = "elliptic"  # isotropic Coulomb cone; "pyramidal" is MuJoCo's 4-edge diamond
    platform_anchor: str = "centre"  # "centre": box centre at z_tg - c0_z (the reference's SDF pose); "top"
    start: str = "touching"  # "touching": foot one radius up, 0.2 s freeze; "reference": reset to q_0 (foot 16 mm deep)
    stale_contact_force: bool = True  # the reference keeps the last contact force through airborne ticks
    foot_friction: float = 1.0  # Coulomb friction of the foot pairs (Gazebo's mu1 = mu2 = 1)
    contact_solref: tuple[float, float] = (0.003, 1.0)  # MuJoCo (timeconst, dampratio) of the foot pairs
    liftoff_velocity: str = "base"  # C5 on the base velocity (reference code) or on the CoM velocity ("com")
    # domain randomisation: "NAME=LOW:HIGH,..." (jumpjax.jump.perturbation names), one draw per
    # training jump; "" trains the nominal robot. Evaluation is always nominal unless asked.
    randomize: str = ""

    def __post_init__(self):
        if len(self.platform_size) != 3 or min(self.platform_size) <= 0:
            raise ValueError(f"platform_size must be 3 positive lengths, got {self.platform_size}")
        if self.solver_iterations < 1 or self.ls_iterations < 1:
            raise ValueError("solver_iterations and ls_iterations must be >= 1")
        if not self.timeout > 0:
            raise ValueError(f"timeout must be positive, got {self.timeout}")
        if len(self.action_ranges) != 5 or any(lo >= hi for lo, hi in self.action_ranges):
            raise ValueError(f"action_ranges must be 5 (lo, hi) pairs with lo < hi, got {self.action_ranges}")
        if len(self.c0) != 3:
            raise ValueError(f"c0 must have 3 coordinates, got {self.c0}")
        perturbation.parse_ranges(self.randomize)  # a clear error for a bad spec
        for name, allowed in CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"sim.{name} must be one of {allowed}, got {getattr(self, name)!r}")

    @property
    def randomization(self) -> dict[str, tuple[float, float]]:
        """``randomize`` parsed: {perturbation name: (low, high)}."""
        return perturbation.parse_ranges(self.randomize)

    def accurate(self) -> "SimConfig":
        """The same robot with the accurate solver settings (float64, Newton 4/4, whatever ``solver``
        says): evaluation and the MJX-vs-MuJoCo C parity use these, whatever a fast training mode
        trains with."""
        return dataclasses.replace(self, **ACCURATE_SOLVER)

    def fast(self) -> "SimConfig":
        """The same robot with the fast training settings (float32, Newton 3, line search 1)."""
        return dataclasses.replace(self, **FAST_SOLVER)

    @property
    def max_steps(self) -> int:
        return int(round(self.timeout / DT)) + 2


@struct.dataclass
class SimParams:
    """Traced simulator parameters (controller and reward)."""

    kp: jnp.ndarray = 10.0  # leg PD stiffness [Nm/rad]
    kd: jnp.ndarray = 0.2  # leg PD damping [Nm s/rad]
    tau_max: jnp.ndarray = 8.0  # torque limit [Nm]
    weights: Costs = REFERENCE_WEIGHTS  # the penalty weights, by term
    mu: jnp.ndarray = 0.8  # friction coefficient assumed by the reward
    touchdown_force: jnp.ndarray = 1.0  # contact-force norm that counts as touchdown [N]
    apex_foot_z: jnp.ndarray = 0.017  # the foot counts as airborne above this height [m]
    singular_distance: jnp.ndarray = 0.32  # foot-base distance that interrupts the thrust [m]
    landing_k: jnp.ndarray = 50.0
    landing_eps: jnp.ndarray = 1e-15
    landing_scale: jnp.ndarray = 1000.0

    def cast(self, dtype=None, xp=jnp) -> "SimParams":
        """Every value as an array of ``dtype`` (default: JAX's default float) in namespace ``xp``:
        the one converter (the trainer's traced values, MuJoCo C's float64 numpy)."""
        dtype = dtype or jnp.result_type(float)
        return jax.tree.map(lambda x: xp.asarray(x, dtype=dtype), self)

    @staticmethod
    def default(dtype=None) -> "SimParams":
        """Reference values as arrays of the default float type."""
        return SimParams().cast(dtype)
