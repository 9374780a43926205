"""Lightning callbacks of the project. ``SimRollout``: closed-loop rollouts in the Baxter simulator;
``ClosedLoopSelection``: m's checkpoint chosen by closed-loop episodes of seeds no evaluation uses;
``RunConfigInCheckpoint``: the resolved run config and the stage in every checkpoint."""

from ego_lightning.callbacks.run_config import RunConfigInCheckpoint
from ego_lightning.callbacks.sim_rollout import SimRollout
from ego_lightning.callbacks.sim_select import ClosedLoopSelection

__all__ = ["ClosedLoopSelection", "RunConfigInCheckpoint", "SimRollout"]
