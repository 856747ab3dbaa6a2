"""jumpjax: guided reinforcement learning for a jumping monopod, batched on MuJoCo MJX."""

import contextlib
import io

from jumpjax.runs import cpu_codegen, imports

# before anything starts JAX's backend: XLA reads XLA_FLAGS only then (jumpjax/runs/cpu_codegen.py)
cpu_codegen.apply()

# mujoco.mjx prints "Failed to import warp" when its optional Warp backend is absent (always, on
# CPU and with JAX's own GPU backend): import it once, quietly, before anything else does; and
# without networkx, which its trimesh would import (1 s of a GPU run's start; jumpjax/runs/imports.py)
with contextlib.redirect_stdout(io.StringIO()), imports.without("networkx"):
    from mujoco import mjx  # noqa: F401

from jumpjax.jump.config import SimConfig, SimParams
from jumpjax.jump.simulator import Rollout, Simulator

__version__ = "0.1.0"
__all__ = ["SimConfig", "SimParams", "Simulator", "Rollout", "__version__"]
