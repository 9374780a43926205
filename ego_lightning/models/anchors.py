"""SSD default boxes for any image size, from torchvision's ``DefaultBoxGenerator``.

torchvision's generator (with ``steps=None``) centres the boxes of each feature map on its grid cells,
``((j + 0.5) / W_k · W, (i + 0.5) / H_k · H)``, so every centre lies inside the image whatever its aspect, and
sizes them as fractions of the image *width* and *height*: on a 16:9 image its "square" box is 16:9 in pixels.
The one thing added here, ``square_pixels=True``, rescales each box about its centre so that its size is the
same fraction of the geometric-mean side ``sqrt(W·H)`` in both directions (same area, the nominal aspect ratio
in pixels), then clips its width / height to the image's. ``square_pixels=False`` is torchvision's behaviour.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor
from torchvision.models.detection.anchor_utils import DefaultBoxGenerator
from torchvision.models.detection.image_list import ImageList
from torchvision.ops import box_convert


class HandDefaultBoxes(DefaultBoxGenerator):
    """``DefaultBoxGenerator`` (same arguments) plus ``square_pixels``.

    ``forward(image_list, feature_maps)`` returns, per image, ``Tensor[A, 4]`` xyxy pixels with
    ``A = Σ_k H_k · W_k · n_k`` (``n_k = 2 + 2·len(aspect_ratios[k])``), grouped by feature map in order, then by
    cell (row-major), then by box shape, matching the order of torchvision's SSD heads.
    """

    def __init__(
        self,
        aspect_ratios: Sequence[Sequence[int]],
        min_ratio: float = 0.15,
        max_ratio: float = 0.9,
        scales: Sequence[float] | None = None,
        square_pixels: bool = True,
    ):
        super().__init__(
            [list(a) for a in aspect_ratios],
            min_ratio=min_ratio,
            max_ratio=max_ratio,
            scales=list(scales) if scales is not None else None,
            steps=None,
            clip=True,
        )
        self.square_pixels = bool(square_pixels)

    def forward(self, image_list: ImageList, feature_maps: list[Tensor]) -> list[Tensor]:
        boxes = super().forward(image_list, feature_maps)
        if not self.square_pixels:
            return boxes
        h, w = (int(v) for v in image_list.tensors.shape[-2:])
        fx, fy = math.sqrt(h / w), math.sqrt(w / h)
        out = []
        for b in boxes:
            c = box_convert(b, "xyxy", "cxcywh")
            bw = (c[:, 2] * fx).clamp(max=w)
            bh = (c[:, 3] * fy).clamp(max=h)
            out.append(box_convert(torch.stack([c[:, 0], c[:, 1], bw, bh], dim=1), "cxcywh", "xyxy"))
        return out

    def for_size(self, image_hw: Sequence[int], grid_sizes: Sequence[Sequence[int]], batch: int = 1,
                 device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32) -> list[Tensor]:
        """Default boxes for ``batch`` images of size (H, W) and feature maps of ``grid_sizes`` [(H_k, W_k)],
        without any image or feature tensor (``[batch]`` × ``Tensor[A, 4]`` xyxy pixels)."""
        h, w = int(image_hw[0]), int(image_hw[1])
        dummy = torch.zeros((1, 1, 1, 1), device=device, dtype=dtype).expand(batch, 1, h, w)
        maps = [torch.zeros((1, 1, 1, 1), device=device, dtype=dtype).expand(1, 1, int(a), int(b))
                for a, b in grid_sizes]
        return self(ImageList(dummy, [(h, w)] * batch), maps)
