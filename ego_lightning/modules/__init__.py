"""LightningModules, one per stage: ``HandNetModule`` (stage ``hand_net``), ``FutureRegressorModule``
(``regressor``), ``ManipulationModule`` (``manipulation``). Trained networks are read back with
:mod:`ego_lightning.checkpoints`."""

from ego_lightning.modules.hand_net import HandNetModule

__all__ = ["HandNetModule"]
