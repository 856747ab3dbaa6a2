"""The monopod model: MJCF loading, the settled initial state, and the MJX model for speed.

The MuJoCo C model keeps the MJCF's accurate solver settings (Newton, 100 iterations); the
MJX model copies it with the few-iteration settings of ``SimConfig``. The reference's 0.2 s
freeze phase (base held by a PD, leg held at q0) is simulated once, here, in MuJoCo C, and its
final state starts every episode of both engines.
"""

from __future__ import annotations

import copy
import functools
import mujoco
import numpy as np

from jumpjax.jump.config import SimConfig
from jumpjax.jump.episode import Robot
from jumpjax.robot.description import GRAVITY, LEG_JOINTS, MJCF_PATH, Q0
from jumpjax.robot.kinematics import LegGeometry, com

FREEZE_TIME = 0.2  # reference startTrust [s]
FREEZE_BASE_KP, FREEZE_BASE_KD = 100.0, 10.0
FREEZE_LEG_KP, FREEZE_LEG_KD = 10.0, 0.2
FRICTION_CONES = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}


class Monopod:
    """MuJoCo C model, its settled initial state and the constants of the episode logic."""

    def __init__(self, cfg: SimConfig = SimConfig()):
        self.cfg = cfg
        self.model = mujoco.MjModel.from_xml_path(MJCF_PATH)
        self.model.opt.cone = FRICTION_CONES[cfg.friction_cone]
        self.model.pair_friction[:, :2] = cfg.foot_friction
        self.model.pair_solref[:] = cfg.contact_solref
        platform = self.model.geom("platform").id
        self.model.geom_size[platform] = np.asarray(cfg.platform_size) / 2
        self.geometry = LegGeometry.from_model(self.model)
        self.foot_radius = float(self.model.geom_size[self.model.geom("foot").id, 0])
        self.robot = Robot(
            geometry=self.geometry,
            q0_leg=Q0[3:].copy(),
            joint_range=np.array([self.model.joint(j).range for j in LEG_JOINTS]),
            platform_half_height=cfg.platform_size[2] / 2,
            cfg=cfg,
        )
        self.hidden_platform = np.asarray(cfg.c0) - np.array([0.0, 0.0, 0.3])
        self.initial_data = self._settle()
        self.c0, self.cd0 = com(np, self.geometry, self.initial_data.qpos, self.initial_data.qvel)

    def new_data(self) -> mujoco.MjData:
        """A fresh copy of the settled state at release."""
        return _copy_data(self.model, self.initial_data)

    def _settle(self) -> mujoco.MjData:
        """The reference freeze phase: the base PD pulls towards q_0 with the weight as
        feed-forward, the leg PD holds q_0, for 0.2 s.

        ``start="reference"`` resets to q_0 exactly as the reference does (Gazebo
        ``set_model_configuration``): the foot frame at the ground, so the 16 mm foot sphere starts
        buried and the contact pops the robot up; at release it is still moving, as in Gazebo.
        ``start="touching"`` starts the foot one radius higher and releases a nearly static robot.
        """
        m, d = self.model, mujoco.MjData(self.model)
        d.qpos[:] = Q0
        if self.cfg.start == "touching":
            d.qpos[2] += self.foot_radius
        d.mocap_pos[0] = self.hidden_platform
        weight = self.geometry.total_mass * GRAVITY
        for _ in range(int(round(FREEZE_TIME / m.opt.timestep))):
            mujoco.mj_step1(m, d)
            d.qfrc_applied[:3] = FREEZE_BASE_KP * (Q0[:3] - d.qpos[:3]) - FREEZE_BASE_KD * d.qvel[:3]
            d.qfrc_applied[2] += weight
            d.ctrl[:] = FREEZE_LEG_KP * (Q0[3:] - d.qpos[3:]) - FREEZE_LEG_KD * d.qvel[3:]
            mujoco.mj_step2(m, d)
        d.qfrc_applied[:] = 0.0
        d.time = 0.0
        return d

    def mjx_model(self):
        """The MJX model with the solver settings of ``cfg`` (solver, iterations, line search)."""
        from mujoco import mjx

        fast = copy.copy(self.model)  # MjModel copies are deep
        fast.opt.solver = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}[self.cfg.solver]
        fast.opt.iterations = self.cfg.solver_iterations
        fast.opt.ls_iterations = self.cfg.ls_iterations
        return mjx.put_model(fast)


def _copy_data(model, data):
    new = mujoco.MjData(model)
    mujoco.mj_copyData(new, model, data)
    return new


@functools.lru_cache(maxsize=8)
def load(cfg: SimConfig = SimConfig()) -> Monopod:
    """A cached ``Monopod`` per configuration (the freeze is simulated once)."""
    return Monopod(cfg)
