"""The reference's constants and formulas, pinned from reference-implementation.md and checked
independently of the code under test.

* every constant the reference publishes, as it reaches a ``paper`` run;
* every cost term of the §4 reward recomputed from a raw MuJoCo C trace (MjData fields, MuJoCo's
  own kinematics and contact forces), never from the record's own fields;
* the friction cone is isotropic: a push at 45 degrees slides at the force ratio of one at 0;
* the authors' published actions, replayed, land where Gazebo landed them (a subset of the grid).
"""

import mujoco
import numpy as np
import pytest

from conftest import ROLLOUT_BATCH
from jumpjax import SimConfig, SimParams
from jumpjax.evaluation import reference_replay
from jumpjax.jump import mujoco_c
from jumpjax.jump.model import load
from jumpjax.runs.run_config import make_config

pytestmark = pytest.mark.cpu_seconds(140)  # scheduling only (conftest.py)

# reference-implementation.md, §2-§6 (values of the authors' code)
WEIGHTS = [1000.0, 0.1, 10.0, 0.01, 1000.0, 30.0, 100.0, 100.0, 10.0]
MU = 0.8
ACTION_RANGES = [(0.2, 1.0), (np.pi / 4, np.pi / 2), (0.25, 0.32), (np.pi / 6, np.pi / 2), (0.1, 4.0)]
Q0 = [0.0, 0.0, 0.25, -0.24010055, 0.70927762, -1.41852924]
C0 = [-0.01303, 0.00229, 0.25252]
JOINT_RANGE = [(-1.30899694, 2.44346095), (-1.5, 1.5), (-6.45771823, 6.45771823)]
GRAVITY = 9.81
DT = 0.001


def test_reference_constants_reach_a_paper_run():
    cfg = make_config("paper", backend="cpu")
    p, s, t, h, tr = cfg.sim_params, cfg.sim, cfg.td3, cfg.td3_hparams, cfg.train
    assert list(p.weights) == WEIGHTS
    assert (p.mu, p.kp, p.kd, p.tau_max) == (MU, 10.0, 0.2, 8.0)
    assert (p.touchdown_force, p.apex_foot_z, p.singular_distance) == (1.0, 0.017, 0.32)
    assert (p.landing_k, p.landing_eps, p.landing_scale) == (50.0, 1e-15, 1000.0)
    np.testing.assert_allclose(s.action_ranges, ACTION_RANGES, rtol=0, atol=0)
    assert s.timeout == 2.0 and list(s.c0) == C0 and s.platform_size == (0.10, 0.10, 0.01)
    assert (t.hidden, t.critic, t.batch_size, t.policy_delay) == (256, "single", 256, 2)
    assert (h.actor_lr, h.critic_lr, h.tau, h.expl_noise) == (1e-4, 1e-4, 0.005, 0.4)
    assert (tr.random_episodes, tr.target_repeat, tr.buffer_capacity) == (1280, 6, 10**6)
    assert cfg.train_params.updates_per_episode == 1.0
    assert tr.episodes == 100_000


def test_robot_constants_of_the_model():
    from jumpjax.task import targets
    from jumpjax.jump import controller, model

    monopod = load(SimConfig())
    m = monopod.model
    assert model.Q0.tolist() == Q0
    assert (model.FREEZE_TIME, model.FREEZE_BASE_KP, model.FREEZE_BASE_KD) == (0.2, 100.0, 10.0)
    np.testing.assert_array_equal([m.joint(j).range for j in model.LEG_JOINTS], JOINT_RANGE)
    assert m.body_subtreemass[m.body("fake_link1").id] == pytest.approx(1.49588, abs=1e-5)
    assert m.geom_size[m.geom("foot").id, 0] == 0.016 and m.opt.timestep == DT
    from jumpjax.robot import description  # the episode's period and g are the MJCF's
    assert description.DT == DT and description.GRAVITY == GRAVITY
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, -GRAVITY])
    np.testing.assert_array_equal(m.actuator_ctrlrange, [[-8, 8]] * 3)
    np.testing.assert_array_equal(m.pair_friction[:, :2], 1.0)  # Gazebo's mu1 = mu2 = 1
    np.testing.assert_array_equal(controller.SOFT_LIMITS, [[-1.25, 2.43], [-1.45, 1.45], [-6.4577, 6.4577]])
    assert (controller.SOFT_K_POSITION, controller.SOFT_K_VELOCITY, controller.GRAVITY) == (10.0, 1.0, GRAVITY)
    assert controller.VELOCITY_LIMIT == 58.17764173
    assert targets.TRAINING_R_MAX == 0.65 and targets.TRAINING_Z_RANGE == (0.25, 0.5)


# ---- every cost term from a raw MuJoCo C trace ------------------------------------------
JUMPS = {  # target, action: chosen so that the terms are non-zero and the numeric IK converges
    "back, friction and joint-range violations": ([-0.275, -0.16, 0.417], [0.232, 0.804, 0.765, -0.731, 0.25]),
    "vertical, accurate": ([0.0, 0.0, 0.374], [-0.03, 0.641, -0.581, 0.756, -0.072]),
    "singular thrust": ([-0.207, -0.186, 0.282], [0.769, 1.0, -0.713, 0.075, 0.762]),
}


def _physical(action):
    return [lo + (hi - lo) * (a + 1) / 2 for a, (lo, hi) in zip(action, ACTION_RANGES)]


def _activation(x, lo, hi):
    return abs(min(x - lo, 0.0) + max(x - hi, 0.0))


class _Kinematics:
    """MuJoCo's own kinematics on a scratch MjData: foot position, foot Jacobian, CoM."""

    def __init__(self, model):
        self.m, self.d = model, mujoco.MjData(model)
        self.foot = model.site("foot").id
        self.root = model.body("fake_link1").id

    def forward(self, qpos, qvel=None):
        self.d.qpos[:] = qpos
        self.d.qvel[:] = 0.0 if qvel is None else qvel
        mujoco.mj_forward(self.m, self.d)

    def foot_and_jacobian(self, q_leg):
        self.forward(np.r_[0.0, 0.0, 0.0, q_leg])
        jac = np.zeros((3, self.m.nv))
        mujoco.mj_jacSite(self.m, self.d, jac, None, self.foot)
        return self.d.site_xpos[self.foot].copy(), jac[:, 3:]

    def numeric_ik(self, p):
        """The reference's invKinFoot: DLS from q0, full steps, lambda 1e-7, |J^T e| < 1e-6, <= 200."""
        q = np.array(Q0[3:])
        for _ in range(200):
            foot, jac = self.foot_and_jacobian(q)
            e = p - foot
            if np.linalg.norm(jac.T @ e) < 1e-6:
                break
            q = q + np.linalg.solve(jac.T @ jac + 1e-7 * np.eye(3), jac.T @ e)
        return q

    def com(self, qpos, qvel):
        self.forward(qpos, qvel)
        return self.d.subtree_com[self.root].copy()


def _contact_force(model, data):
    """Net world-frame force on the foot from MuJoCo's contact list (mj_contactForce)."""
    total = np.zeros(3)
    foot = model.geom("foot").id
    for i in range(data.ncon):
        contact = data.contact[i]
        local = np.zeros(6)
        mujoco.mj_contactForce(model, data, i, local)
        world = contact.frame.reshape(3, 3).T @ local[:3]  # force of geom1 on geom2 (MuJoCo convention)
        total += -world if contact.geom1 == foot else world
    return total


def _trace(monopod, target, action):
    """(qpos, qvel, contact force of the previous step) before every step, and the record."""
    rows, stepper = [], mujoco_c.steps(monopod, mujoco_c.numpy_params(SimParams()), target, action, every=1)
    try:
        while True:
            data = next(stepper)
            rows.append((data.qpos.copy(), data.qvel.copy(), _contact_force(monopod.model, data)))
    except StopIteration as stop:
        return rows, stop.value


def _independent_costs(monopod, target, action, rows):
    """Section 4, term by term, from the trace; the reference's tick and lift-off conventions."""
    kin = _Kinematics(monopod.model)
    t_th, theta, r, theta_v, r_v = _physical(action)
    yaw = np.arctan2(target[1], target[0])
    c_lo = r * np.array([np.cos(theta) * np.cos(yaw), np.cos(theta) * np.sin(yaw), np.sin(theta)])
    cd_lo = r_v * np.array([np.cos(theta_v) * np.cos(yaw), np.cos(theta_v) * np.sin(yaw), np.sin(theta_v)])
    points = [np.array(C0), np.array(C0), c_lo - t_th / 3 * cd_lo, c_lo]
    mass = monopod.model.body_subtreemass[kin.root]
    unilateral = friction = joint_range = joint_torque = 0.0
    singular, stale, lifted = False, np.zeros(3), None
    for k, (qpos, qvel, force) in enumerate(rows[:-1] if len(rows) > 1 else rows):
        t = k * DT
        if t > t_th:
            lifted = k
            break
        stale = force if np.any(force != 0.0) else stale  # the bumper keeps its last message
        unilateral += _activation(stale[2], 0.0, np.inf)
        friction += _activation(np.hypot(stale[0], stale[1]) - MU * stale[2], -np.inf, 0.0)
        s = t / t_th
        c_ref = ((1 - s) ** 3 * points[0] + 3 * (1 - s) ** 2 * s * points[1] + 3 * (1 - s) * s**2 * points[2]
                 + s**3 * points[3])
        q_des = kin.numeric_ik(-c_ref)
        joint_range += sum(_activation(q_des[j], *JOINT_RANGE[j]) for j in range(3))
        foot, jac = kin.foot_and_jacobian(qpos[3:])
        tau_ff = -jac.T @ np.array([0.0, 0.0, mass * GRAVITY])
        joint_torque += sum(_activation(x, -8.0, 8.0) for x in tau_ff)
        if np.linalg.norm(foot) > 0.32:  # foot - base with the base at the origin
            singular = True
            break
    end_q, end_v, _ = rows[-1]
    lo_q, lo_v = (rows[lifted][0], rows[lifted][1]) if lifted is not None else (end_q, end_v)
    disc = cd_lo[2] ** 2 - 2 * GRAVITY * (target[2] - c_lo[2])
    t_fl = (cd_lo[2] + np.sqrt(disc)) / GRAVITY
    ballistic = np.linalg.norm(c_lo[:2] + t_fl * cd_lo[:2] - np.asarray(target[:2]))
    # touchdown: after the apex (foot above 1.7 cm, base descending), a contact force above 1 N
    apex, touchdown = False, False
    for qpos, qvel, force in rows[lifted:] if lifted is not None else []:
        if apex and np.linalg.norm(force) > 1.0:
            touchdown = True
        foot, _ = kin.foot_and_jacobian(qpos[3:])
        apex = apex or (qpos[2] + foot[2] > 0.017 and qvel[2] < 0.0)
    costs = [unilateral, friction, 100.0 * singular, joint_range, joint_torque,
             np.linalg.norm(lo_v[:3] - cd_lo), np.linalg.norm(kin.com(lo_q, lo_v) - c_lo), ballistic,
             0.0 if touchdown else 100.0]
    c_end = kin.com(end_q, end_v)
    landing = 1000.0 * np.log(1.0 + 1.0 / (50.0 * np.linalg.norm(c_end - target) + 1e-15))
    return np.array(costs), c_end, max(0.0, landing - np.dot(WEIGHTS, costs))


@pytest.mark.parametrize("name", list(JUMPS))
def test_every_cost_term_recomputed_from_a_mujoco_trace(name):
    target, action = map(np.asarray, JUMPS[name])
    monopod = load(SimConfig())
    rows, record = _trace(monopod, target, action)
    costs, c_end, total = _independent_costs(monopod, target, action, rows)
    np.testing.assert_allclose(record.c_end, c_end, atol=1e-9)
    for i, term in enumerate(("unilateral", "friction", "singularity", "joint_range", "joint_torque",
                              "liftoff_velocity", "liftoff_position", "ballistic", "no_touchdown")):
        ours = getattr(record.costs, term)
        if term == "joint_range" and name == "singular thrust":
            # near the straight leg the DLS wanders over far branches before it converges, and
            # round-off picks the branch: both sums are large, not equal
            assert ours > 1000 and costs[i] > 1000
            continue
        assert ours == pytest.approx(costs[i], rel=1e-6, abs=1e-9), term
    assert record.reward == pytest.approx(total, rel=1e-6, abs=1e-9)
    assert bool(record.singular) == (name == "singular thrust")
    if name.startswith("back"):  # the violation terms are exercised
        assert costs[1] > 0 and costs[3] > 0 and total > 0
    if name.startswith("vertical"):
        assert bool(record.touchdown) and total > 500


# ---- friction cone ------------------------------------------------------------------------
def _slides(monopod, angle, ratio, seconds=0.2):
    """A foot-sized sphere on the ground (same pair and cone as the monopod) pushed horizontally
    at ``ratio`` times its weight: does it slide?"""
    m = monopod.model
    radius, pair = m.geom_size[m.geom("foot").id, 0], 0
    xml = f"""<mujoco><option timestep="{m.opt.timestep}" cone="{'elliptic' if m.opt.cone else 'pyramidal'}"/>
      <worldbody><geom name="ground" type="plane" size="1 1 0.1" contype="0" conaffinity="0"/>
        <body name="ball" pos="0 0 {radius}"><joint type="slide" axis="1 0 0"/><joint type="slide" axis="0 1 0"/>
          <joint type="slide" axis="0 0 1"/><geom name="foot" type="sphere" size="{radius}" mass="1"
          contype="0" conaffinity="0"/></body></worldbody>
      <contact><pair geom1="foot" geom2="ground" condim="3" friction="{m.pair_friction[pair, 0]} {m.pair_friction[pair, 1]}"
        solref="{m.pair_solref[pair, 0]} {m.pair_solref[pair, 1]}"/></contact></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    weight = 9.81 * model.body_mass[1]
    push = ratio * weight * np.array([np.cos(angle), np.sin(angle)])
    for _ in range(int(seconds / model.opt.timestep)):
        data.qfrc_applied[:2] = push
        mujoco.mj_step(model, data)
    return np.linalg.norm(data.qpos[:2]) > 1e-3


def test_friction_cone_is_isotropic():
    monopod = load(SimConfig())
    mu = monopod.model.pair_friction[0, 0]
    for angle in (0.0, np.pi / 4, np.pi / 6):
        assert not _slides(monopod, angle, 0.9 * mu), angle
        assert _slides(monopod, angle, 1.1 * mu), angle


# ---- the authors' jumps ---------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["accurate", "fast"])
def test_replay_of_the_authors_100k_jumps_lands_near_gazebo(mode):
    """MJX with the accurate settings, and with the fast training settings, on 80 grid targets:
    every ballistic abort of the authors' run aborts here, no other jump does, and the landing
    gap to Gazebo stays small.

    Measured on the whole grid (bench/replay_reference.py, BENCHMARKS.md): median 3.0 cm; the
    pyramidal cone, the top-anchored platform and the closed-form IK together gave 4.0 cm. With
    one Newton iteration (the old fast mode) the median on every 2nd target is 5.0 cm.
    """
    reference = reference_replay.load(100_000)
    aborted = reference_replay.gazebo_aborted(reference["c_end"])
    subset = np.sort(np.r_[np.nonzero(aborted)[0][::4], np.nonzero(~aborted)[0][::10]])
    assert len(subset) >= 60
    cfg = SimConfig().accurate() if mode == "accurate" else SimConfig().fast()
    # batches of 4: the accurate mode's program is the other test files' (conftest.ROLLOUT_BATCH)
    ours = reference_replay.run(reference, "mjx", cfg, SimParams.default(np.float64), subset, batch=ROLLOUT_BATCH)
    result = reference_replay.compare(reference, ours, subset)
    np.testing.assert_array_equal(ours["aborted"], aborted[subset])
    assert result["gap_median_cm"] < 3.5, result
    assert result["gap_p75_cm"] < 9.0, result  # 10.9 with the pyramidal cone


def test_platform_centre_sits_where_the_reference_moves_its_model():
    """The reference moves the platform model to (x_tg, y_tg, z_tg - 0.25252); its SDF box is
    centred on that pose, so the top lies half a thickness (5 mm) higher."""
    from jumpjax.jump import episode

    monopod = load(SimConfig())
    target = np.array([0.3, -0.2, 0.46])
    np.testing.assert_allclose(episode.platform_position(np, monopod.robot, target), [0.3, -0.2, 0.46 - C0[2]])
    assert monopod.model.geom_size[monopod.model.geom("platform").id, 2] == 0.005
