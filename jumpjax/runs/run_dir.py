"""A run directory on disk, read without building anything: its configuration, agents and checkpoints.

Layout: ``config.json`` (the ``RunConfig``, the agents, the environment it ran in) and one
``agent_XXX/`` per agent with ``metrics.csv``, ``tensorboard/`` and ``checkpoints/``. The host
loop (``Experiment``) writes it; ``Policy.load`` reads an actor from it in a fresh process, with
no Simulator and no 64-bit JAX.
"""

from __future__ import annotations

import dataclasses
import json
import os

from jumpjax.runs import checkpoint
from jumpjax.runs.run_config import RunConfig, apply_overrides, dumps, from_dict


@dataclasses.dataclass(frozen=True)
class Agent:
    """One agent of a run: its seed and the traced values of its sweep combination."""

    seed: int
    overrides: dict


class RunFiles:
    """What every kind of run directory shares (GRL's ``RunDir``, E2E's ``E2ERunDir``):
    ``config.json`` with its agents and environment, and one folder per agent."""

    def __init__(self, path: str, parse, what: str):
        config_path = os.path.join(path, "config.json")
        if not os.path.exists(config_path):
            raise FileNotFoundError(f"{path} has no config.json: not a jumpjax run directory")
        try:
            with open(config_path) as f:
                data = json.load(f)
            agents = [Agent(int(a["seed"]), dict(a["overrides"])) for a in data["agents"]]
            cfg = parse(data)
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
            raise ValueError(f"{config_path} is not a valid {what}: {err}") from err
        if not agents:
            raise ValueError(f"{config_path} lists no agents")
        self.path, self.cfg, self.agents = path, cfg, agents
        self.environment = data.get("environment", {})

    @staticmethod
    def write_config(path: str, text: str) -> None:
        """Writes a new run's config.json; refuses a directory that already holds a run."""
        if os.path.exists(os.path.join(path, "config.json")):
            raise FileExistsError(f"{path} already holds a run; use --resume {path} or another --run-dir")
        os.makedirs(path, exist_ok=True)
        with open(os.path.join(path, "config.json"), "w") as f:
            f.write(text)

    def agent_dir(self, agent: int) -> str:
        return os.path.join(self.path, f"agent_{agent:03d}")

    def checkpoint_dir(self, agent: int) -> str:
        return os.path.join(self.agent_dir(agent), "checkpoints")


# The actors a checkpoint holds, by the name a user picks them with. Every GRL transition ends its
# episode, so TD3's target networks never enter a target value (td3.update(terminal=True)); the
# target actor is still kept as the reference keeps it, an exponential moving average of the
# online actor (td3.tau per actor step), and so is a second policy at no training cost.
ACTORS = {"online": "actor_params", "polyak": "target_actor_params"}


class RunDir(RunFiles):
    """The files of one GRL run; every reader of a run goes through here."""

    def __init__(self, path: str):
        super().__init__(path, from_dict, "run configuration")

    @staticmethod
    def create(path: str, cfg: RunConfig, agents: list[Agent], environment: dict) -> "RunDir":
        if not agents:
            raise ValueError("a run needs at least one agent")
        RunFiles.write_config(path, dumps(cfg, agents=[dataclasses.asdict(a) for a in agents], environment=environment))
        return RunDir(path)

    def agent_config(self, agent: int) -> RunConfig:
        """The run configuration with agent ``agent``'s sweep values applied."""
        return apply_overrides(self.cfg, self.agents[self._check(agent)].overrides)

    def checkpoint_steps(self) -> list[int]:
        """Episode counts saved for every agent, ascending."""
        per_agent = [checkpoint.steps(self.checkpoint_dir(i)) for i in range(len(self.agents))]
        return sorted(set(per_agent[0]).intersection(*per_agent[1:]))

    def latest_checkpoint(self) -> int:
        common = self.checkpoint_steps()
        if not common:
            raise checkpoint.CheckpointError(f"{self.path} has no checkpoint common to all agents")
        return common[-1]

    def restore_actor(self, step: int, agent: int, actor: str = "online"):
        """Agent ``agent``'s actor parameters (numpy) at checkpoint ``step``: only that part of the
        training state is read. ``actor`` is ``"online"`` (the actor TD3 trains and explores with)
        or ``"polyak"`` (TD3's target actor, its Polyak average: ``ACTORS``)."""
        if actor not in ACTORS:
            raise ValueError(f"unknown actor {actor!r}; expected one of {tuple(ACTORS)}")
        directory = self.checkpoint_dir(self._check(agent))
        part = checkpoint.restore_part(directory, step, (("agent", ACTORS[actor]), ("episodes",)))
        if int(part["episodes"]) != step:
            raise checkpoint.CheckpointError(f"{directory}/{step} holds episode counter {int(part['episodes'])}")
        return part["agent"][ACTORS[actor]]

    def _check(self, agent: int) -> int:
        if not 0 <= agent < len(self.agents):
            raise ValueError(f"agent {agent} out of range: {self.path} has {len(self.agents)} agent(s)")
        return agent
