"""The pretraining head of g: where each kind of thing in the scene is (the ImageNet stand-in of ``pretrain_g``).

The paper's SSD trunk came from ImageNet; ours cannot be downloaded, and trained from scratch on hands alone it
hardly places the trivet (docs/figures.md, "The push is in the world, not in F"). So g is first taught where the scene's
things are, CenterNet style: for every object kind and hand class a heat map of the things' centres on g's grid,
and their sizes. Shapes: a map ``[B, C, H_g, W_g]`` → heat logits ``[B, len(SCENE_CLASSES), H_g, W_g]`` and log
sizes ``[B, 2, H_g, W_g]`` (in grid cells).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ego_lightning.classes import HAND_CLASSES, REFERENCE_SIZE
from ego_lightning.world.state import OBJECT_KINDS

SCENE_CLASSES: tuple[str, ...] = tuple(OBJECT_KINDS) + tuple(HAND_CLASSES)
"""The heat maps' classes: the world's object kinds, then the four hand classes."""

SIZE_WEIGHT = 0.1
"""The size regression's weight beside the focal loss (CenterNet's)."""

Label = tuple[str, float, float, float, float]
"""(a name of :data:`SCENE_CLASSES`, x1, y1, x2, y2) in the frame's pixels."""


class SceneHeatHead(nn.Module):
    """``[B, C, H_g, W_g]`` → ``(heat logits [B, num_classes, H_g, W_g], log sizes [B, 2, H_g, W_g])``: one 3×3
    convolution, then a 1×1 per output; the heat starts at p = 0.1 (CenterNet's bias)."""

    def __init__(self, channels: int, num_classes: int = len(SCENE_CLASSES)):
        super().__init__()
        self.body = nn.Sequential(nn.Conv2d(channels, channels, 3, padding=1), nn.ReLU(inplace=True))
        self.heat = nn.Conv2d(channels, num_classes, 1)
        self.size = nn.Conv2d(channels, 2, 1)
        nn.init.constant_(self.heat.bias, -2.19)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        x = self.body(x)
        return self.heat(x), self.size(x)


def heat_targets(labels: Sequence[Sequence[Label]], grid_hw: tuple[int, int], stride: float
                 ) -> tuple[Tensor, Tensor, Tensor]:
    """Targets of a batch: heat ``[N, len(SCENE_CLASSES), H_g, W_g]`` (a Gaussian per thing, 1 at its centre cell), log
    sizes ``[N, 2, H_g, W_g]`` (width and height in cells) and ``[N, 1, H_g, W_g]``, the cells that carry a size.
    ``stride``: frame pixels per grid cell."""
    hg, wg = grid_hw
    n = len(labels)
    heat = np.zeros((n, len(SCENE_CLASSES), hg, wg), np.float32)
    wh = np.zeros((n, 2, hg, wg), np.float32)
    mask = np.zeros((n, 1, hg, wg), np.float32)
    ys, xs = np.mgrid[0:hg, 0:wg].astype(np.float32)
    for i, rows in enumerate(labels):
        for name, x1, y1, x2, y2 in rows:
            if name not in SCENE_CLASSES:
                raise ValueError(f"heat_targets: unknown kind {name!r}; expected one of {SCENE_CLASSES}")
            c = SCENE_CLASSES.index(name)
            cx, cy = (x1 + x2) / 2 / stride - 0.5, (y1 + y2) / 2 / stride - 0.5
            bw, bh = max(x2 - x1, 1.0) / stride, max(y2 - y1, 1.0) / stride
            sx, sy = max(0.5, bw / 6), max(0.5, bh / 6)
            g = np.exp(-((xs - cx) ** 2 / (2 * sx**2) + (ys - cy) ** 2 / (2 * sy**2)))
            heat[i, c] = np.maximum(heat[i, c], g)
            ix, iy = int(np.clip(round(cx), 0, wg - 1)), int(np.clip(round(cy), 0, hg - 1))
            heat[i, c, iy, ix] = 1.0
            wh[i, :, iy, ix] = (math.log(bw), math.log(bh))
            mask[i, 0, iy, ix] = 1.0
    return torch.from_numpy(heat), torch.from_numpy(wh), torch.from_numpy(mask)


def focal_loss(logits: Tensor, heat: Tensor) -> Tensor:
    """CenterNet's penalty-reduced focal loss of heat logits against :func:`heat_targets`' heat, per thing."""
    p = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    pos = heat.eq(1).float()
    pos_loss = -(torch.log(p) * (1 - p) ** 2 * pos).sum()
    neg_loss = -(torch.log(1 - p) * p**2 * (1 - heat) ** 4 * (1 - pos)).sum()
    return (pos_loss + neg_loss) / pos.sum().clamp(min=1)


def scene_loss(logits: Tensor, size: Tensor, heat: Tensor, wh: Tensor, mask: Tensor) -> Tensor:
    """The pretraining loss of :class:`SceneHeatHead`'s outputs against :func:`heat_targets`: the focal loss plus
    :data:`SIZE_WEIGHT` × the L1 error of the log sizes at the things' centre cells."""
    return focal_loss(logits, heat) + SIZE_WEIGHT * (F.l1_loss(size * mask, wh * mask, reduction="sum")
                                                     / mask.sum().clamp(min=1))


def peak_errors(logits: Tensor, labels: Sequence[Sequence[Label]], stride: float,
                image_size: Sequence[int]) -> dict[str, list[float]]:
    """Per class present in a frame: how far (1280×720 px) its map's strongest cell lies from the nearest such
    thing. ``image_size``: (W, H) of the frames the labels are in."""
    sx, sy = REFERENCE_SIZE[0] / image_size[0], REFERENCE_SIZE[1] / image_size[1]
    out: dict[str, list[float]] = {}
    wg = logits.shape[-1]
    for i, rows in enumerate(labels):
        for name in sorted({r[0] for r in rows}):
            k = int(logits[i, SCENE_CLASSES.index(name)].flatten().argmax())
            px, py = ((k % wg) + 0.5) * stride, ((k // wg) + 0.5) * stride
            d = min(math.hypot(((x1 + x2) / 2 - px) * sx, ((y1 + y2) / 2 - py) * sy)
                    for other, x1, y1, x2, y2 in rows if other == name)
            out.setdefault(name, []).append(d)
    return out


__all__ = ["SCENE_CLASSES", "SIZE_WEIGHT", "SceneHeatHead", "focal_loss", "heat_targets", "peak_errors", "scene_loss"]
