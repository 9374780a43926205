"""Networks of the project. The hand network f = h ∘ g: :class:`ego_lightning.models.hand_net.HandNet`."""

from ego_lightning.models.anchors import HandDefaultBoxes
from ego_lightning.models.autoencoder import ConvAutoEncoder
from ego_lightning.models.backbones import Backbone, build_backbone
from ego_lightning.models.hand_net import HandNet, sanitize_targets

__all__ = ["Backbone", "ConvAutoEncoder", "HandDefaultBoxes", "HandNet", "build_backbone", "sanitize_targets"]
