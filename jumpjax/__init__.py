"""jumpjax: guided reinforcement learning for a jumping monopod, batched on MuJoCo MJX."""

from jumpjax.config import SimConfig, SimParams
from jumpjax.simulator import Rollout, Simulator

__version__ = "0.1.0"
__all__ = ["SimConfig", "SimParams", "Simulator", "Rollout", "__version__"]
