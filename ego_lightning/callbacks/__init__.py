"""Lightning callbacks of the project. ``SimRollout``: closed-loop rollouts in the Baxter simulator."""

from ego_lightning.callbacks.sim_rollout import SimRollout

__all__ = ["SimRollout"]
