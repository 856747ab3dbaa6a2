"""The paper's trajectory-optimisation baseline: Crocoddyl's FDDP on the same robot, replayed in MuJoCo.

The authors solved one optimal-control problem per target with Crocoddyl (reference-implementation.md
§8) and replayed the optimised torques and states through the 1 kHz joint PD in Gazebo. This
module does the same on this project's robot and physics:

* ``PinocchioMonopod``: the Pinocchio model, built from ``monopod.xml`` itself. A slider-free copy
  of the MJCF is generated in code and loaded with one 3-D translation root joint, so that
  Crocoddyl's floating-base actuation leaves exactly the three leg torques as controls.
* ``plan_jump`` / ``build_problem``: the authors' phase pattern, thrust in 3-D contact, free
  flight up and down with CoM tracking towards the §8 apex, impulse landing, landed phase, with
  the §8 weights.
* ``solve``: ``SolverFDDP``, warm-started from x0 repeated and quasi-static controls.
* ``replay_mujoco``: the optimised torques as feed-forward plus the optimised states as PD
  references, at 1 kHz in MuJoCo C, with the platform appearing under the target at the apex and
  touchdown detected as in the GRL episode; ``replay_mjx`` does the same for a batch in MJX.
* ``foot_rpe``: the reference's foot-based FDDP error (the metric of the paper's FDDP numbers);
  ``jumpjax.metrics.rpe`` gives the project's CoM-based one.
* ``evaluate``: one target, solved and replayed, as one results row (``bench/fddp.py`` runs grids).

Crocoddyl and Pinocchio are an optional extra (``pip install -e ".[fddp]"``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
import time
import xml.etree.ElementTree as ET
from typing import NamedTuple

import crocoddyl
import mujoco
import numpy as np
import pinocchio as pin

from jumpjax.jump import controller, episode
from jumpjax.jump.config import SimConfig, SimParams
from jumpjax.task.metrics import rpe as com_rpe
from jumpjax.jump.model import MJCF_PATH, load
from jumpjax.robot.description import DT  # the optimal-control step equals the simulator's

THRUST_TIME = 0.3  # fixed thrust duration (301 knots) [s]
LANDED_TIME = 0.6  # landed phase after the impulse (601 knots) [s]
APEX_CLEARANCE = 0.1  # apex offset normal to the jump line [m]
REFERENCE_HEIGHT = 0.25  # the reference's jump vector is L = (x_tg, y_tg, z_tg - 0.25)
MU = 0.8  # friction coefficient of the cone cost
BAUMGARTE_GAINS = np.array([0.0, 50.0])
MAX_ITERATIONS = 250
INITIAL_REGULARIZATION = 0.1
STOP_THRESHOLD = 1e-9  # Crocoddyl's default th_stop, which the authors kept
TAU_MAX = 8.0  # leg effort limit [Nm]; the MJCF parser reads it as infinite
BASE_RANGE = 100.0  # base translation limits of the reference URDF [m]
BASE_VELOCITY_LIMIT = 100.0  # not given by the reference; far above any jump [m/s]
LEG_STATE_PENALTY = (2.0, 0.3, 0.3)  # HAA, HFE, KFE, on positions and velocities (our reading of §8)
ROOT_JOINT = "root_joint"  # Crocoddyl's floating-base actuation recognises the root by this name
FOOT_FRAME = "lf_foot"


@dataclasses.dataclass(frozen=True)
class PhaseWeights:
    """Cost weights of one phase (0 leaves the term out)."""

    friction: float = 0.0
    foot: float = 0.0  # foot placement (translation and the foot frame's initial orientation)
    com: float = 0.0
    state_regularization: float = 0.0
    state_bounds: float = 0.0
    actuation_regularization: float = 0.0
    actuation_bounds: float = 0.0


@dataclasses.dataclass(frozen=True)
class JumpWeights:
    """The §8 weights of the authors' jumping_jumpleg.yaml, per phase.

    The yaml gives the impulse phase friction 1 and foot velocity 10, but an impulse model has no
    contact force to put in a cone and its post-impulse foot velocity is zero by construction, so
    only its foot placement and a state regularisation act; the latter's weight is not in §8 and
    takes the landed phase's 0.1.
    """

    thrust: PhaseWeights = PhaseWeights(friction=1.0, foot=10.0, state_bounds=100.0,
                                        actuation_regularization=1.0, actuation_bounds=100.0)
    flight: PhaseWeights = PhaseWeights(com=5.0, foot=10.0, state_bounds=1000.0,
                                        actuation_regularization=0.1, actuation_bounds=1000.0)
    impulse: PhaseWeights = PhaseWeights(foot=100.0, state_regularization=0.1)
    landed: PhaseWeights = PhaseWeights(friction=1.0, foot=100.0, com=100.0, state_regularization=0.1,
                                        state_bounds=1000.0, actuation_regularization=0.1,
                                        actuation_bounds=1000.0)


def slider_free_mjcf(mjcf_path=MJCF_PATH) -> str:
    """The MJCF text of the robot alone, its base no longer on the three slider joints.

    The sliders' two massless-in-practice links (1e-5 kg each) are lumped into the base, so the
    total mass stays the MJCF's; their rotational inertia is irrelevant because the base only
    translates. Ground, platform, lights, contact pairs and actuators are dropped: the optimiser
    models contacts itself.
    """
    root = ET.parse(mjcf_path).getroot()
    world = root.find("worldbody")
    fake1 = world.find("body[@name='fake_link1']")
    fake2 = fake1.find("body[@name='fake_link2']") if fake1 is not None else None
    base = fake2.find("body[@name='base_link']") if fake2 is not None else None
    if base is None:
        raise ValueError(f"{mjcf_path}: expected worldbody/fake_link1/fake_link2/base_link")
    joint = base.find("joint")
    if joint is None or joint.get("type") != "slide":
        raise ValueError(f"{mjcf_path}: base_link must carry the z slider")
    base.remove(joint)
    inertial = base.find("inertial")
    lumped = sum(float(body.find("inertial").get("mass")) for body in (fake1, fake2))
    inertial.set("mass", repr(float(inertial.get("mass")) + lumped))
    for child in list(world):
        world.remove(child)
    world.append(base)
    for tag in ("contact", "actuator", "sensor"):
        for element in root.findall(tag):
            root.remove(element)
    return ET.tostring(root, encoding="unicode")


def build_model(mjcf_path=MJCF_PATH) -> pin.Model:
    """Pinocchio model of the slider-free MJCF on a translation root joint (nq = nv = 6)."""
    with tempfile.TemporaryDirectory() as directory:
        path = os.path.join(directory, "monopod_translation.xml")
        with open(path, "w") as file:
            file.write(slider_free_mjcf(mjcf_path))
        built = pin.buildModelFromMJCF(path, pin.JointModel(pin.JointModelTranslation()), ROOT_JOINT)
    model = built[0] if isinstance(built, tuple) else built  # pinocchio 4 also returns constraints
    if (model.nq, model.nv) != (6, 6):
        raise ValueError(f"expected nq = nv = 6, got nq={model.nq}, nv={model.nv}")
    model.effortLimit = np.array([0.0, 0.0, 0.0, TAU_MAX, TAU_MAX, TAU_MAX])
    model.lowerPositionLimit[:3] = -BASE_RANGE
    model.upperPositionLimit[:3] = BASE_RANGE
    model.velocityLimit = np.r_[np.full(3, BASE_VELOCITY_LIMIT), np.full(3, controller.VELOCITY_LIMIT)]
    model.gravity.linear = np.array([0.0, 0.0, -controller.GRAVITY])
    return model


class PinocchioMonopod:
    """The Pinocchio model with its Crocoddyl state and floating-base actuation (nu = 3)."""

    def __init__(self, mjcf_path=MJCF_PATH):
        self.model = build_model(mjcf_path)
        self.data = self.model.createData()
        self.foot_id = self.model.getFrameId(FOOT_FRAME)
        self.state = crocoddyl.StateMultibody(self.model)
        self.actuation = crocoddyl.ActuationModelFloatingBase(self.state)
        if self.actuation.nu != 3:
            raise ValueError(f"expected 3 actuated joints, got nu={self.actuation.nu}")

    @property
    def mass(self) -> float:
        return float(pin.computeTotalMass(self.model))

    def foot(self, q) -> pin.SE3:
        """World placement of the foot frame (the centre of the foot sphere)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self.data.oMf[self.foot_id].copy()

    def com(self, q) -> np.ndarray:
        return pin.centerOfMass(self.model, self.data, np.asarray(q, dtype=float)).copy()


def start_state(robot: PinocchioMonopod, cfg: SimConfig = SimConfig()) -> np.ndarray:
    """x0 of the problem: the simulator's start posture, at rest, with the foot sphere on the ground.

    The leg joints and the base x, y are those of the state the replay starts from
    (``Monopod.new_data()``; both models order the dofs alike); the base height puts the foot
    sphere's bottom at z = 0, and the velocities are zero. So the thrust's contact constraint
    holds from the first knot, as in the authors' problem (their x0 is q_0 at rest), whatever
    the simulator's start: if that start is still settling (a reset that buries the foot pops the
    robot up), the replay meets the difference as the authors' Gazebo replay did.
    """
    monopod = load(cfg)
    data = monopod.new_data()
    q = data.qpos.copy()
    q[2] += monopod.foot_radius - robot.foot(q).translation[2]
    return np.concatenate([q, np.zeros(6)])


def landing_height(target, cfg: SimConfig = SimConfig()) -> float:
    """Height of the surface the foot lands on: the platform top under the target, or the ground.

    The platform is where the simulator puts it at the apex (``episode.platform_position``) and
    as thick as the MJCF's platform geom under ``cfg``.
    """
    monopod = load(cfg)
    centre = episode.platform_position(np, monopod.robot, np.asarray(target, dtype=float))
    half_height = monopod.model.geom_size[monopod.model.geom("platform").id, 2]
    return max(0.0, float(centre[2] + half_height))


def check_target(target) -> np.ndarray:
    """The target CoM as a float (3,) array; ValueError naming what is wrong with it otherwise."""
    try:
        array = np.asarray(target, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"target {target!r} is not a numeric (x, y, z) CoM position") from None
    if array.shape != (3,):
        raise ValueError(f"target must be one (x, y, z) CoM position, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"target {array.tolist()} has non-finite coordinates")
    return array


class JumpPlan(NamedTuple):
    """Geometry and timing of one jump's problem (world frame, metres and seconds)."""

    target: np.ndarray  # target CoM
    jump: np.ndarray  # L = (x_tg, y_tg, z_tg - 0.25), the reference's jump vector
    com_init: np.ndarray
    com_apex: np.ndarray
    com_final: np.ndarray  # com_init translated by the foot's displacement
    foot_init: pin.SE3
    foot_final: pin.SE3  # on the platform top under the target
    flight_knots: int  # knots of the flight up (and as many down)

    @property
    def flight_time(self) -> float:
        return 2 * self.flight_knots * DT


def plan_jump(robot: PinocchioMonopod, x0, target, cfg: SimConfig = SimConfig()) -> JumpPlan:
    """Apex, flight time and landing references of §8 for one target.

    Apex = c_init + L̂|L|/2 + 0.1 n̂, with n̂ normal to L in the vertical plane (straight up for
    vertical jumps); T_up = sqrt(2 Δz / g) = T_down. The foot lands on the platform top, which
    the GRL episode puts at z_tg - c0_z (``episode.platform_position``), straight under
    (x_tg, y_tg); the landed CoM reference is the initial CoM moved by the same displacement
    (the start posture, translated), as in the authors' code.
    """
    target = check_target(target)
    x0 = np.asarray(x0, dtype=float)
    q0 = x0[:6]
    com_init = robot.com(q0)
    foot_init = robot.foot(q0)
    jump = target - np.array([0.0, 0.0, REFERENCE_HEIGHT])
    length = float(np.linalg.norm(jump))
    if np.linalg.norm(jump[:2]) == 0.0:
        com_apex = com_init + np.array([0.0, 0.0, jump[2] + APEX_CLEARANCE])
    else:
        line = jump / length
        normal = np.cross(np.cross(line, [0.0, 0.0, 1.0]), line)
        com_apex = com_init + line * length / 2 + APEX_CLEARANCE * normal / np.linalg.norm(normal)
    rise = com_apex[2] - com_init[2]
    if not rise > 0:
        raise ValueError(
            f"target {target.tolist()}: the §8 apex is {-rise:.3f} m below the start, so the jump has no "
            "upward flight (targets must not lie far below the start CoM)"
        )
    flight_knots = int(math.sqrt(2 * rise / controller.GRAVITY) / DT)
    foot_radius = load(cfg).foot_radius
    foot_landing = np.array([target[0], target[1], landing_height(target, cfg) + foot_radius])
    foot_final = pin.SE3(foot_init.rotation, foot_landing)
    com_final = com_init + (foot_landing - foot_init.translation)
    return JumpPlan(target, jump, com_init, com_apex, com_final, foot_init, foot_final, flight_knots)


class _Phases:
    """Factory of the action models of one problem's phases (one model per knot)."""

    def __init__(self, robot: PinocchioMonopod, x0):
        self.robot, self.state, self.actuation = robot, robot.state, robot.actuation
        self.nu = robot.actuation.nu
        self.x0 = np.asarray(x0, dtype=float)
        penalty = np.r_[np.zeros(3), LEG_STATE_PENALTY, np.zeros(3), LEG_STATE_PENALTY]
        self.state_activation = crocoddyl.ActivationModelWeightedQuad(penalty**2)
        limits = (
            np.r_[robot.model.lowerPositionLimit, -robot.model.velocityLimit],
            np.r_[robot.model.upperPositionLimit, robot.model.velocityLimit],
        )
        self.state_bounds = crocoddyl.ActivationBounds(*limits)
        effort = robot.model.effortLimit[3:]
        self.actuation_bounds = crocoddyl.ActivationBounds(-effort, effort)
        self.cone = crocoddyl.FrictionCone(np.eye(3), MU, 4, True)

    def _costs(self, w: PhaseWeights, nu, foot=None, com=None, contact=False):
        state, costs = self.state, crocoddyl.CostModelSum(self.state, nu)
        foot_id = self.robot.foot_id
        if contact and w.friction:
            residual = crocoddyl.ResidualModelContactFrictionCone(state, foot_id, self.cone, nu)
            activation = crocoddyl.ActivationModelQuadraticBarrier(
                crocoddyl.ActivationBounds(self.cone.lb, self.cone.ub))
            costs.addCost("friction", crocoddyl.CostModelResidual(state, activation, residual), w.friction)
        if foot is not None and w.foot:
            residual = crocoddyl.ResidualModelFramePlacement(state, foot_id, foot, nu)
            costs.addCost("foot", crocoddyl.CostModelResidual(state, residual), w.foot)
        if com is not None and w.com:
            residual = crocoddyl.ResidualModelCoMPosition(state, np.asarray(com, dtype=float), nu)
            costs.addCost("com", crocoddyl.CostModelResidual(state, residual), w.com)
        if w.state_regularization:
            residual = crocoddyl.ResidualModelState(state, self.x0, nu)
            costs.addCost("state_regularization",
                          crocoddyl.CostModelResidual(state, self.state_activation, residual),
                          w.state_regularization)
        if w.state_bounds:
            residual = crocoddyl.ResidualModelState(state, nu)
            activation = crocoddyl.ActivationModelQuadraticBarrier(self.state_bounds)
            costs.addCost("state_bounds", crocoddyl.CostModelResidual(state, activation, residual), w.state_bounds)
        if nu and w.actuation_regularization:
            residual = crocoddyl.ResidualModelControl(state, nu)
            costs.addCost("actuation_regularization", crocoddyl.CostModelResidual(state, residual),
                          w.actuation_regularization)
        if nu and w.actuation_bounds:
            residual = crocoddyl.ResidualModelControl(state, nu)
            activation = crocoddyl.ActivationModelQuadraticBarrier(self.actuation_bounds)
            costs.addCost("actuation_bounds", crocoddyl.CostModelResidual(state, activation, residual),
                          w.actuation_bounds)
        return costs

    def contact(self, w: PhaseWeights, foot: pin.SE3, com=None):
        """Foot held at ``foot`` by a 3-D contact (Baumgarte-stabilised), Euler step DT."""
        contacts = crocoddyl.ContactModelMultiple(self.state, self.nu)
        point = crocoddyl.ContactModel3D(self.state, self.robot.foot_id, foot.translation,
                                         pin.LOCAL_WORLD_ALIGNED, self.nu, BAUMGARTE_GAINS)
        contacts.addContact("foot", point)
        costs = self._costs(w, self.nu, foot=foot, com=com, contact=True)
        dynamics = crocoddyl.DifferentialActionModelContactFwdDynamics(
            self.state, self.actuation, contacts, costs, 0.0, True)
        return crocoddyl.IntegratedActionModelEuler(dynamics, DT)

    def flight(self, w: PhaseWeights, foot: pin.SE3, com):
        costs = self._costs(w, self.nu, foot=foot, com=com)
        dynamics = crocoddyl.DifferentialActionModelFreeFwdDynamics(self.state, self.actuation, costs)
        return crocoddyl.IntegratedActionModelEuler(dynamics, DT)

    def impulse(self, w: PhaseWeights, foot: pin.SE3):
        """Touchdown: an instantaneous impulse that stops the foot (no control, no time)."""
        impulses = crocoddyl.ImpulseModelMultiple(self.state)
        impulses.addImpulse("foot", crocoddyl.ImpulseModel3D(self.state, self.robot.foot_id))
        costs = self._costs(w, 0, foot=foot)
        model = crocoddyl.ActionModelImpulseFwdDynamics(self.state, impulses, costs)
        model.JMinvJt_damping = 1e-12
        model.r_coeff = 0.0
        return model


class ProblemLayout(NamedTuple):
    """Where the phases sit among the problem's T running knots."""

    thrust_knots: int  # contact knots before lift-off
    flight_knots: int  # free knots, up and down together
    impulse_index: int  # running-model index of the impulse
    landed_knots: int  # contact knots after the impulse, the terminal one included

    @property
    def lift_off_time(self) -> float:
        return self.thrust_knots * DT


def build_problem(robot: PinocchioMonopod, x0, plan: JumpPlan, weights: JumpWeights = JumpWeights(),
                  thrust_time: float = THRUST_TIME, landed_time: float = LANDED_TIME):
    """The shooting problem of one jump; returns (crocoddyl.ShootingProblem, ProblemLayout).

    Knots: thrust (thrust_time/DT + 1, foot in contact at its initial place), flight up
    (flight_knots + 1, CoM reference moving linearly to the apex, the foot reference following it
    rigidly), flight down (flight_knots, on to the landing), the impulse, landed
    (landed_time/DT + 1, contact on the landing point, CoM reference at the landing CoM); the last
    landed knot is the terminal model.
    """
    phases = _Phases(robot, x0)
    n_thrust, n_landed, n_up = int(round(thrust_time / DT)) + 1, int(round(landed_time / DT)) + 1, plan.flight_knots
    if n_up < 1:
        raise ValueError(f"target {plan.target.tolist()}: flight shorter than one knot")
    foot_offset = plan.foot_init.translation - plan.com_init

    def foot_at(com):
        return pin.SE3(plan.foot_init.rotation, com + foot_offset)

    models = [phases.contact(weights.thrust, plan.foot_init) for _ in range(n_thrust)]
    for k in range(n_up + 1):
        com = plan.com_init + (plan.com_apex - plan.com_init) * k / n_up
        models.append(phases.flight(weights.flight, foot_at(com), com))
    for k in range(1, n_up + 1):
        com = plan.com_apex + (plan.com_final - plan.com_apex) * k / n_up
        models.append(phases.flight(weights.flight, foot_at(com), com))
    impulse_index = len(models)
    models.append(phases.impulse(weights.impulse, plan.foot_final))
    models += [phases.contact(weights.landed, plan.foot_final, plan.com_final) for _ in range(n_landed)]
    problem = crocoddyl.ShootingProblem(np.asarray(x0, dtype=float), models[:-1], models[-1])
    return problem, ProblemLayout(n_thrust, 2 * n_up + 1, impulse_index, n_landed)


class Solution(NamedTuple):
    """One target's optimised trajectory and the solver's statistics."""

    plan: JumpPlan
    layout: ProblemLayout
    xs: np.ndarray  # (T + 1, 12) states at the knots
    us: np.ndarray  # (T, 3) leg torques (zeros at the impulse, which has no control)
    timed: np.ndarray  # (T,) True for knots that take DT (all but the impulse)
    iterations: int
    converged: bool
    hit_cap: bool  # stopped at max_iterations without converging
    cost: float
    build_time: float  # problem construction, wall clock [s]
    solve_time: float  # FDDP iterations, wall clock [s]
    cpu_time: float  # construction plus solve, CPU time of this process [s] (insensitive to other load)

    @property
    def elapsed(self) -> float:
        """Construction plus solve, what the authors' elapsed_time measured."""
        return self.build_time + self.solve_time

    @property
    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.xs)) and np.all(np.isfinite(self.us)))

    def planned_touchdown(self, robot: PinocchioMonopod):
        """(foot, CoM) of the optimiser at the impulse, i.e. its own touchdown point."""
        q = self.xs[self.layout.impulse_index, :6]
        return robot.foot(q).translation.copy(), robot.com(q)

    def references(self):
        """Per-1 ms-step (q_ref (N, 6), v_ref (N, 6), tau_ff (N, 3)) for the replay."""
        xs = self.xs[:-1][self.timed]
        return xs[:, :6], xs[:, 6:], self.us[self.timed]


def solve(target, robot: PinocchioMonopod | None = None, x0=None, cfg: SimConfig = SimConfig(),
          weights: JumpWeights = JumpWeights(), max_iterations: int = MAX_ITERATIONS,
          thrust_time: float = THRUST_TIME, landed_time: float = LANDED_TIME,
          stop_threshold: float = STOP_THRESHOLD) -> Solution:
    """Builds and solves one target's problem with FDDP (warm start: x0 repeated, quasi-static u).

    ``stop_threshold`` is the solver's ``th_stop`` (its stopping criterion on the expected
    improvement); a looser one ends the long tails of tiny improvements sooner.
    """
    target = check_target(target)
    robot = robot or PinocchioMonopod()
    x0 = start_state(robot, cfg) if x0 is None else np.asarray(x0, dtype=float)
    start, cpu_start = time.perf_counter(), time.process_time()
    plan = plan_jump(robot, x0, target, cfg)
    problem, layout = build_problem(robot, x0, plan, weights, thrust_time, landed_time)
    problem.nthreads = 1  # one process, one core
    solver = crocoddyl.SolverFDDP(problem)
    solver.th_stop = stop_threshold
    built = time.perf_counter()
    xs_init = [x0] * (problem.T + 1)
    us_init = problem.quasiStatic([x0] * problem.T)
    converged = bool(solver.solve(xs_init, us_init, max_iterations, False, INITIAL_REGULARIZATION))
    solved, cpu_solved = time.perf_counter(), time.process_time()
    timed = np.array([model.nu > 0 for model in problem.runningModels])
    us = np.zeros((problem.T, 3))
    for k, u in enumerate(solver.us):
        if timed[k]:
            us[k] = u
    return Solution(
        plan=plan, layout=layout, xs=np.array(solver.xs), us=us, timed=timed,
        iterations=int(solver.iter), converged=converged,
        hit_cap=(not converged) and int(solver.iter) >= max_iterations, cost=float(solver.cost),
        build_time=built - start, solve_time=solved - built, cpu_time=cpu_solved - cpu_start,
    )


class Replay(NamedTuple):
    """Outcome of replaying a solution in the simulator."""

    apex: bool
    touchdown: bool  # contact force above the threshold after the apex
    time: float  # time of touchdown (or of the timeout) after release [s]
    com: np.ndarray  # CoM at touchdown (or at the timeout)
    foot: np.ndarray  # foot frame (sphere centre) at the same instant


REPLAY_STARTS = ("simulator", "plan")


def replay_mujoco(solution: Solution, cfg: SimConfig = SimConfig(), params: SimParams = SimParams(),
                  start: str = "simulator") -> Replay:
    """Replays the optimised torques and states through the 1 kHz PD in MuJoCo C.

    ``start="simulator"`` starts from the simulator's release state (``Monopod.new_data()``, as
    every GRL episode does); ``"plan"`` from the optimiser's own x0, which isolates how well the
    plan survives the simulator's contact and the PD from how the start state differs.

    τ = τ_opt + Kp (q_ref - q) + Kd (qd_ref - qd) on the leg, clipped to ±τ_max and to Gazebo's
    soft-limit envelope (``controller.pd_torque``), as the authors replayed in Gazebo. After the
    trajectory the last reference is held. Apex and touchdown follow the GRL episode: after the
    thrust, the foot above ``apex_foot_z`` with the base descending moves the platform under the
    target; the first contact-force norm (``qfrc_constraint[:3]``) above ``touchdown_force`` after
    the apex ends the jump, otherwise the episode times out ``cfg.timeout`` after release.
    """
    if start not in REPLAY_STARTS:
        raise ValueError(f"start must be one of {REPLAY_STARTS}, got {start!r}")
    monopod = load(cfg)
    model, data = monopod.model, monopod.new_data()
    if start == "plan":
        data.qpos[:], data.qvel[:] = solution.xs[0, :6], solution.xs[0, 6:]
        mujoco.mj_forward(model, data)
    params = params.cast(np.float64, np)
    q_refs, v_refs, taus = solution.references()
    target = solution.plan.target
    platform = episode.platform_position(np, monopod.robot, target)
    foot_site = model.site("foot").id
    root = model.body("fake_link1").id
    lift_off = solution.layout.lift_off_time
    apex = False
    max_steps = int(round(cfg.timeout / DT))
    for step in range(max_steps + 1):
        mujoco.mj_kinematics(model, data)
        t = step * DT
        if apex and np.linalg.norm(data.qfrc_constraint[:3]) > params.touchdown_force:
            return Replay(True, True, t, _com(model, data, root), data.site_xpos[foot_site].copy())
        foot_z = data.site_xpos[foot_site, 2]
        if not apex and t > lift_off and foot_z > params.apex_foot_z and data.qvel[2] < 0.0:
            apex = True
            data.mocap_pos[0] = platform
        if step == max_steps:
            break
        k = min(step, len(taus) - 1)
        tau, _ = controller.pd_torque(np, params, data.qpos[3:], data.qvel[3:], q_refs[k, 3:], v_refs[k, 3:],
                                      taus[k], cfg.soft_limits)
        data.ctrl[:] = tau
        mujoco.mj_step(model, data)
    return Replay(apex, False, max_steps * DT, _com(model, data, root), data.site_xpos[foot_site].copy())


def _com(model, data, root):
    mujoco.mj_comPos(model, data)
    return data.subtree_com[root].copy()


class References(NamedTuple):
    """What a replay needs of a solution, padded to a common length so solutions can be batched."""

    q: np.ndarray  # (N, 6) state references per 1 ms step
    v: np.ndarray  # (N, 6)
    tau: np.ndarray  # (N, 3) optimised torques
    lift_off_time: float
    x0: np.ndarray  # (12,) the optimiser's start state
    target: np.ndarray

    @staticmethod
    def of(solution: Solution) -> "References":
        q, v, tau = solution.references()
        return References(q, v, tau, solution.layout.lift_off_time, solution.xs[0].copy(), solution.plan.target)


def replay_mjx(references, cfg: SimConfig = SimConfig(), params: SimParams = SimParams(),
               start: str = "simulator") -> list[Replay]:
    """The replay of ``replay_mujoco`` for many solutions at once, vmapped in MJX.

    ``references`` is a sequence of ``References``; MJX runs with ``cfg``'s few-iteration
    solver settings (``Monopod.mjx_model``), in float64 when ``cfg.float64`` (which needs
    ``jax_enable_x64``). The loop stops when every replay has touched down or timed out.
    """
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    from jumpjax.jump import simulator

    if start not in REPLAY_STARTS:
        raise ValueError(f"start must be one of {REPLAY_STARTS}, got {start!r}")
    if cfg.float64 and not jax.config.jax_enable_x64:
        raise ValueError("SimConfig(float64=True) needs jax.config.update('jax_enable_x64', True) first")
    references = list(references)
    if not references:
        return []
    monopod = load(cfg)
    model = monopod.mjx_model()
    length = max(len(r.tau) for r in references)
    pad = lambda a: np.concatenate([a, np.repeat(a[-1:], length - len(a), axis=0)])
    q_ref = jnp.asarray(np.stack([pad(r.q[:, 3:]) for r in references]))
    v_ref = jnp.asarray(np.stack([pad(r.v[:, 3:]) for r in references]))
    tau_ff = jnp.asarray(np.stack([pad(r.tau) for r in references]))
    lift_off = jnp.asarray([r.lift_off_time for r in references])
    platform = jnp.asarray(np.stack([episode.platform_position(np, monopod.robot, r.target) for r in references]))
    batch = len(references)
    data = mjx.put_data(monopod.model, monopod.new_data())
    data = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), data)
    if start == "plan":
        x0 = jnp.asarray(np.stack([r.x0 for r in references]))
        data = data.replace(qpos=x0[:, :6], qvel=x0[:, 6:])
    dtype = data.qpos.dtype
    params = jax.tree.map(lambda x: jnp.asarray(x, dtype=dtype), params)
    foot_site, root = monopod.model.site("foot").id, monopod.model.body("fake_link1").id
    max_steps = int(round(cfg.timeout / DT))

    def observe(d):
        d = mjx.com_pos(model, mjx.kinematics(model, d))
        return d.site_xpos[foot_site], d.subtree_com[root]

    def control(d, k, q_r, v_r, u, lift, plat, apex, done, end):
        foot, com = observe(d)
        t = k * DT
        touchdown = ~done & apex & (jnp.linalg.norm(d.qfrc_constraint[:3]) > params.touchdown_force)
        apex_now = ~done & ~apex & (t > lift) & (foot[2] > params.apex_foot_z) & (d.qvel[2] < 0.0)
        timeout = ~done & ~touchdown & (k >= max_steps)
        finished = touchdown | timeout
        end = jax.tree.map(lambda new, old: jnp.where(finished, new, old),
                           (t, com, foot, touchdown), end)
        i = jnp.minimum(k, length - 1)
        tau, _ = controller.pd_torque(jnp, params, d.qpos[3:], d.qvel[3:], q_r[i], v_r[i], u[i], cfg.soft_limits)
        mocap = jnp.where(apex_now, plat[None, :], d.mocap_pos)
        return d.replace(ctrl=tau, mocap_pos=mocap), apex | apex_now, done | finished, end

    control = jax.vmap(control, in_axes=(0, None, 0, 0, 0, 0, 0, 0, 0, 0))
    step = jax.vmap(simulator.mjx_step(cfg), in_axes=(None, 0))

    def not_finished(carry):
        return ~jnp.all(carry[3])

    def advance(carry):
        d, k, apex, done, end = carry
        d, apex, done, end = control(d, k, q_ref, v_ref, tau_ff, lift_off, platform, apex, done, end)
        stepped = step(model, d)
        d = jax.tree.map(lambda new, old: new.astype(old.dtype), stepped, d)
        return d, k + 1, apex, done, end

    false = jnp.zeros(batch, dtype=bool)
    end = (jnp.zeros(batch, dtype=dtype), jnp.zeros((batch, 3), dtype=dtype), jnp.zeros((batch, 3), dtype=dtype), false)
    run = jax.jit(lambda d, e: jax.lax.while_loop(not_finished, advance, (d, jnp.int32(0), false, false, e)))
    _, _, apex, _, (t, com, foot, touchdown) = run(data, end)
    apex, t, com, foot, touchdown = (np.asarray(a) for a in (apex, t, com, foot, touchdown))
    return [Replay(bool(apex[b]), bool(touchdown[b]), float(t[b]), com[b].astype(float), foot[b].astype(float))
            for b in range(batch)]


def foot_rpe(foot, target):
    """The reference's FDDP error ||p_foot - L|| / ||L||, L = c_tg - (0, 0, 0.25) (§6).

    Foot-based and measured from the initial foot at the origin; this is the metric of the
    paper's FDDP numbers. Infinite for the in-place target (L = 0).
    """
    foot, target = np.asarray(foot, dtype=float), np.asarray(target, dtype=float)
    jump = target - np.array([0.0, 0.0, REFERENCE_HEIGHT])
    length = np.linalg.norm(jump, axis=-1)
    error = np.linalg.norm(foot - jump, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(length > 0, error / np.where(length > 0, length, 1.0), np.inf)


RESULT_FIELDS = (
    "index", "x", "y", "z", "iterations", "converged", "hit_cap", "build_time", "solve_time", "elapsed",
    "cpu_time", "cost", "planned_foot_x", "planned_foot_y", "planned_foot_z", "apex", "touchdown", "touchdown_time",
    "com_x", "com_y", "com_z", "foot_x", "foot_y", "foot_z", "touchdown_gap", "rpe_com", "rpe_foot",
    "plan_start_touchdown", "plan_start_touchdown_gap", "plan_start_rpe_com", "plan_start_rpe_foot",
)


def evaluate(index: int, target, robot: PinocchioMonopod | None = None, x0=None,
             cfg: SimConfig = SimConfig(), max_iterations: int = MAX_ITERATIONS,
             stop_threshold: float = STOP_THRESHOLD, keep_references: bool = False):
    """Solves one target and replays it from both starts; returns one results row (``RESULT_FIELDS``),
    and with ``keep_references`` also the solution's ``References`` (for ``replay_mjx``).

    The main columns are the replay from the simulator's release state; ``plan_start_*`` those of
    the replay from the optimiser's x0. ``touchdown_gap`` is the distance between the replay's
    foot at touchdown and the optimiser's own touchdown foot; ``rpe_com`` is
    ``jumpjax.metrics.rpe`` of the CoM at touchdown, ``rpe_foot`` the reference's ``foot_rpe``.
    A solution with non-finite values is not replayed and gets infinite errors (never feasible).
    """
    target = check_target(target)
    robot = robot or PinocchioMonopod()
    solution = solve(target, robot, x0, cfg, max_iterations=max_iterations, stop_threshold=stop_threshold)
    row = {"index": int(index), "x": target[0], "y": target[1], "z": target[2],
           "iterations": solution.iterations, "converged": solution.converged, "hit_cap": solution.hit_cap,
           "build_time": solution.build_time, "solve_time": solution.solve_time,
           "elapsed": solution.elapsed, "cpu_time": solution.cpu_time, "cost": solution.cost}
    nan3 = np.full(3, math.nan)
    planned = solution.planned_touchdown(robot)[0] if solution.finite else nan3
    outcomes = {}
    for start in REPLAY_STARTS:
        if solution.finite:
            replay = replay_mujoco(solution, cfg, start=start)
            gap = float(np.linalg.norm(replay.foot - planned))
            rpe_c = float(com_rpe(replay.com, target, np.asarray(cfg.c0)))
            outcomes[start] = replay, gap, rpe_c, float(foot_rpe(replay.foot, target))
        else:
            outcomes[start] = Replay(False, False, math.nan, nan3, nan3), math.nan, math.inf, math.inf
    replay, gap, rpe_c, rpe_f = outcomes["simulator"]
    plan_replay, plan_gap, plan_rpe_c, plan_rpe_f = outcomes["plan"]
    row.update({
        "planned_foot_x": planned[0], "planned_foot_y": planned[1], "planned_foot_z": planned[2],
        "apex": replay.apex, "touchdown": replay.touchdown, "touchdown_time": replay.time,
        "com_x": replay.com[0], "com_y": replay.com[1], "com_z": replay.com[2],
        "foot_x": replay.foot[0], "foot_y": replay.foot[1], "foot_z": replay.foot[2],
        "touchdown_gap": gap, "rpe_com": rpe_c, "rpe_foot": rpe_f,
        "plan_start_touchdown": plan_replay.touchdown, "plan_start_touchdown_gap": plan_gap,
        "plan_start_rpe_com": plan_rpe_c, "plan_start_rpe_foot": plan_rpe_f,
    })
    if keep_references:
        return row, (References.of(solution) if solution.finite else None)
    return row


_WORKER_ROBOT = None  # one PinocchioMonopod per worker process


def init_worker():
    """Pool initializer for parallel evaluation: builds this process's Pinocchio model once."""
    global _WORKER_ROBOT
    _WORKER_ROBOT = PinocchioMonopod()


def evaluate_job(job):
    """``evaluate(index, target, **options)`` for a ``(index, target, options)`` job, in a worker."""
    index, target, options = job
    return evaluate(index, target, _WORKER_ROBOT, **options)
