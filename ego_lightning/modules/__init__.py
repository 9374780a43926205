"""LightningModules, one per stage. ``HandNetModule``: the hand representation network (stage ``hand_net``)."""

from ego_lightning.modules.hand_net import HandNetModule, load_hand_net

__all__ = ["HandNetModule", "load_hand_net"]
