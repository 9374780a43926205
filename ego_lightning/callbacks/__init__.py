"""Lightning callbacks of the project. ``SimRollout``: closed-loop rollouts in the Baxter simulator;
``RunConfigInCheckpoint``: the resolved run config and the stage in every checkpoint."""

from ego_lightning.callbacks.run_config import RunConfigInCheckpoint
from ego_lightning.callbacks.sim_rollout import SimRollout

__all__ = ["RunConfigInCheckpoint", "SimRollout"]
