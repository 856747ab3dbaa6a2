"""Where the robot is described (the MJCF) and the reference constants that name its joints and pose."""

from __future__ import annotations

from importlib import resources

import numpy as np

MJCF_PATH = str(resources.files("jumpjax.robot") / "assets" / "monopod.xml")
Q0 = np.array([0.0, 0.0, 0.25, -0.24010055, 0.70927762, -1.41852924])  # reference q_0 (base x, y, z; leg)
LEG_JOINTS = ("lf_haa_joint", "lf_hfe_joint", "lf_kfe_joint")
DT = 0.001  # the MJCF timestep: the physics and the 1 kHz control period [s]
GRAVITY = 9.81  # |g| of the MJCF's opt.gravity [m/s^2]
