"""``RunConfigInCheckpoint``: the resolved run config and the stage in every checkpoint (SPEC §8).

It lives among the callbacks, not in :mod:`ego_lightning.utils.run`, so that the entry points that do not train
(predict, export, tables, data) import no Lightning through the run bookkeeping.
"""

from __future__ import annotations

from lightning.pytorch.callbacks import Callback
from omegaconf import DictConfig

from ego_lightning.utils.run import run_config_dict


class RunConfigInCheckpoint(Callback):
    """Store the resolved run config and the stage in every checkpoint.

    ``checkpoint["ego_lightning"] = {"stage", "run_config"}`` lets ``ego_lightning.eval`` and chained stages rebuild
    the module and its data from the checkpoint alone, and refuse a checkpoint of the wrong kind.
    """

    def __init__(self, cfg: DictConfig, stage: str):
        self.run_cfg = run_config_dict(cfg)
        self.stage = stage

    def on_save_checkpoint(self, trainer, pl_module, checkpoint) -> None:
        meta = checkpoint.setdefault("ego_lightning", {})
        meta.setdefault("stage", self.stage)
        meta["run_config"] = self.run_cfg
