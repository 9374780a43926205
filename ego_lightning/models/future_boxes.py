"""Box-level future predictors of the paper's baselines (§IV-B): small fully connected nets on detection codes.

A frame's hands are a ``[4, 5]`` code (per class ``cx/W, cy/H, w/W, h/H, score``;
:func:`ego_lightning.data.detections.encode_frame`). Both nets predict a ``[4, 5]`` future code whose last column
is a presence logit:

- :class:`BoxMLP` of the **hands-only** baseline: the last K frames' codes ``[B, K, 4, 5]`` flattened, through
  fully connected layers with the manipulation network's widths (32, 32, 32, 16, 16, 16, then 20 outputs);
- the **hand-crafted** baseline's net (a :class:`BoxMLP` with five layers) on :func:`hand_object_state`, a
  20-dimensional state of relative distances between the hands and the task objects a KAZE matcher found
  (:class:`ego_lightning.models.kaze.KazeObjectFinder`); its centres are offsets from the first object.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F

NUM_CLASSES, BOX_DIM = 4, 5
STATE_DIM = 20
NO_OBJECT = (0.5, 0.6)
"""Where the state's objects are taken to be when the matcher finds none (the table's centre, as fractions)."""


class BoxMLP(nn.Module):
    """Fully connected ReLU layers ``in_dim → widths… → 20``, read as a ``[B, 4, 5]`` future code (xywh, logit).

    Args:
        in_dim: input features per sample (the flattened ``[K, 4, 5]`` window, or the 20-d state).
        widths: hidden widths; the output layer (20) is added, so ``len(widths) + 1`` layers in all.
    """

    def __init__(self, in_dim: int, widths: Sequence[int] = (32, 32, 32, 16, 16, 16)):
        super().__init__()
        layers: list[nn.Module] = []
        d = int(in_dim)
        for w in widths:
            layers += [nn.Linear(d, int(w)), nn.ReLU(inplace=True)]
            d = int(w)
        layers.append(nn.Linear(d, NUM_CLASSES * BOX_DIM))
        self.net = nn.Sequential(*layers)
        self.in_dim, self.widths = int(in_dim), [int(w) for w in widths]

    def forward(self, x: Tensor) -> Tensor:
        """``[B, ...]`` (flattened to ``in_dim``) → ``[B, 4, 5]``."""
        return self.net(x.flatten(1)).view(-1, NUM_CLASSES, BOX_DIM)


def box_loss(pred: Tensor, target: Tensor, presence_threshold: float) -> tuple[Tensor, Tensor, Tensor]:
    """``(total, presence BCE, box smooth-L1)`` of a predicted code ``[B, 4, 5]`` (logit last) against a target code
    (score last): a class counts as present in the target when its score ≥ ``presence_threshold``; boxes are
    compared only where present."""
    present = (target[..., 4] >= presence_threshold).to(pred.dtype)
    bce = F.binary_cross_entropy_with_logits(pred[..., 4], present)
    per = F.smooth_l1_loss(pred[..., :4], target[..., :4], beta=0.05, reduction="none").sum(-1)
    box = (per * present).sum() / present.sum().clamp(min=1.0)
    return bce + box, bce, box


def to_scores(pred: Tensor) -> Tensor:
    """The predicted code with its logit column turned into a probability (what the evaluation thresholds)."""
    return torch.cat([pred[..., :4], pred[..., 4:].sigmoid()], -1)


# ----------------------------------------------------------------------------------------------- hand-crafted
def pick_objects(found: Sequence[Mapping], image_size: Sequence[int]) -> np.ndarray:
    """The two objects of the state, as ``[2, 2]`` centres in fractions of the image: the best-scoring found
    object first (a trivet before any other kind, since push_trivet has one), then the next best; missing ones
    are :data:`NO_OBJECT` (the second repeats the first when only one is found)."""
    w, h = float(image_size[0]), float(image_size[1])
    ranked = sorted(found, key=lambda o: (o.get("kind") != "trivet", -float(o.get("score", 0))))
    pts = [(float(o["centre"][0]) / w, float(o["centre"][1]) / h) for o in ranked[:2]]
    if not pts:
        pts = [NO_OBJECT]
    if len(pts) == 1:
        pts.append(pts[0])
    return np.asarray(pts, np.float32)


def hand_object_state(hands: np.ndarray, objects: np.ndarray, presence_threshold: float) -> np.ndarray:
    """The 20-d state of the hand-crafted representation: per hand class (4), whether it is seen now (score ≥
    ``presence_threshold``) and its centre's offset (dx, dy, fractions of the image) from each of the two objects
    (``objects`` ``[2, 2]``, :func:`pick_objects`); an unseen hand's offsets are 0. Batched too: ``hands``
    ``[B, 4, 5]`` and ``objects`` ``[B, 2, 2]`` give ``[B, 20]``."""
    hands, objects = np.asarray(hands), np.asarray(objects)
    seen = (hands[..., 4] >= presence_threshold).astype(np.float32)[..., None]
    d1 = (hands[..., :2] - objects[..., None, 0, :]) * seen
    d2 = (hands[..., :2] - objects[..., None, 1, :]) * seen
    state = np.concatenate([seen, d1, d2], -1)
    return state.reshape(*state.shape[:-2], STATE_DIM).astype(np.float32)


__all__ = ["BOX_DIM", "NO_OBJECT", "NUM_CLASSES", "STATE_DIM", "BoxMLP", "box_loss", "hand_object_state",
           "pick_objects", "to_scores"]
