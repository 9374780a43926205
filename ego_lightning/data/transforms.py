"""SSD-style training augmentation on ``torchvision.transforms.v2`` (Liu et al. 2016, §2.2 "Data augmentation").

:class:`SSDTrainTransform` is the EgoHands DataModule's ``train_transform``: a callable
``(image: tv_tensors.Image uint8 [3, H, W], target: {"boxes": tv_tensors.BoundingBoxes XYXY, "labels": [N], ...})
→ (image [3, size_h, size_w], target)``. Steps, each from torchvision except the flip:

1. photometric distortion: ``photometric="jitter"`` (default) is ``ColorJitter`` (brightness, contrast,
   saturation, hue) applied with probability ``photometric_p``; ``"ssd"`` is SSD's full
   ``RandomPhotometricDistort``, which also permutes the colour channels — it turns skin green or blue and so
   removes the main cue for hands, which slows learning on a short CPU schedule; ``"none"`` skips it;
2. expand (``RandomZoomOut``: the image on a canvas up to ``expand_max`` × its size, filled with the mean colour);
3. SSD's IoU crop (``RandomIoUCrop``; skipped for an image without hands, which it cannot constrain), with
   aspect limits relative to the image's own aspect so a 16:9 frame is not squeezed more than 2×. Its sampler is
   :class:`IoUCrop`: torchvision's, with the same random draws and the same result, but its per-trial checks on
   plain floats (torchvision's took most of a training batch's data time, ``benchmarks/bench_data.py``: a hand is
   small against the smallest crop, so the high-IoU options fail all 40 trials, each a dozen tiny tensor ops);
4. horizontal flip that also swaps left and right (:class:`HorizontalFlipSwap`, ``FLIP_SWAP``): a mirrored left
   hand looks like a right hand, so keeping the label would teach the wrong class;
5. resize back to ``size`` (W, H), then ``SanitizeBoundingBoxes`` drops boxes the crop cut below 1 px.
Other keys of ``target`` (``image_id``, ``video_id``, ``frame_num``) pass through.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torchvision import tv_tensors
from torchvision.transforms import v2
from torchvision.transforms.v2 import functional as TF

from ego_lightning.classes import FLIP_SWAP, HAND_CLASSES

MEAN_FILL = (123, 117, 104)  # ImageNet mean colour (uint8 RGB), SSD's expand fill


def flip_label_table() -> torch.Tensor:
    """``table[label]`` = the label after a horizontal flip (0 background stays 0; my_left ↔ my_right, ...)."""
    table = torch.arange(len(HAND_CLASSES) + 1)
    for i, name in enumerate(HAND_CLASSES):
        table[i + 1] = HAND_CLASSES.index(FLIP_SWAP[name]) + 1
    return table


class HorizontalFlipSwap:
    """Horizontal flip with probability ``p`` of the image and its boxes, swapping left/right labels with them."""

    def __init__(self, p: float = 0.5):
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"flip probability must be in [0, 1], got {p}")
        self.p = float(p)
        self.table = flip_label_table()

    def __call__(self, image, target: dict[str, Any]):
        if self.p == 0.0 or torch.rand(()) >= self.p:
            return image, target
        return self.flip(image, target)

    def flip(self, image, target: dict[str, Any]):
        """Always flip (the deterministic part, used by tests)."""
        out = dict(target)
        out["boxes"] = TF.horizontal_flip(target["boxes"])
        labels = torch.as_tensor(target["labels"]).long()
        out["labels"] = self.table[labels] if labels.numel() else labels
        return TF.horizontal_flip(image), out


class IoUCrop(v2.RandomIoUCrop):
    """``v2.RandomIoUCrop`` whose :meth:`make_params` draws the same random numbers in the same order and returns
    the same crop, with each trial's checks (box centres inside, the best IoU against the option) on numpy float32
    instead of tensors: the draws stay torchvision's, the arithmetic is the same float32 operations."""

    def make_params(self, flat_inputs: list[Any]) -> dict[str, Any]:
        from torchvision.transforms.v2._utils import get_bounding_boxes, query_size

        orig_h, orig_w = query_size(flat_inputs)
        bboxes = get_bounding_boxes(flat_inputs)
        xyxy = TF.convert_bounding_box_format(bboxes.as_subclass(torch.Tensor), bboxes.format,
                                              tv_tensors.BoundingBoxFormat.XYXY)
        boxes = xyxy.reshape(-1, 4).numpy().astype(np.float32, copy=False)
        half = np.float32(0.5)
        cx, cy = half * (boxes[:, 0] + boxes[:, 2]), half * (boxes[:, 1] + boxes[:, 3])
        area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
        lo, span = np.float32(self.min_scale), np.float32(self.max_scale - self.min_scale)
        w32, h32 = np.float32(orig_w), np.float32(orig_h)
        while True:
            idx = int(torch.randint(low=0, high=len(self.options), size=(1,)))
            min_jaccard_overlap = self.options[idx]
            if min_jaccard_overlap >= 1.0:  # leave the image as it is
                return dict()
            for _ in range(self.trials):
                r = lo + span * torch.rand(2).numpy()
                new_w, new_h = int(w32 * r[0]), int(h32 * r[1])
                if not (self.min_aspect_ratio <= new_w / new_h <= self.max_aspect_ratio):
                    continue
                r = torch.rand(2).numpy()
                left, top = int(np.float32(orig_w - new_w) * r[0]), int(np.float32(orig_h - new_h) * r[1])
                right, bottom = left + new_w, top + new_h
                if left == right or top == bottom:
                    continue
                inside = (left < cx) & (cx < right) & (top < cy) & (cy < bottom)
                if not inside.any():
                    continue
                b = boxes[inside]
                crop = np.array([left, top, right, bottom], dtype=np.float32)
                wh = np.clip(np.minimum(b[:, 2:], crop[2:]) - np.maximum(b[:, :2], crop[:2]), 0, None)
                inter = wh[:, 0] * wh[:, 1]
                ious = inter / (area[inside] + (crop[2] - crop[0]) * (crop[3] - crop[1]) - inter)
                if float(ious.max()) < min_jaccard_overlap:
                    continue
                return dict(top=top, left=left, height=new_h, width=new_w,
                            is_within_crop_area=torch.from_numpy(inside).reshape(xyxy.shape[:-1]))


class SSDTrainTransform:
    """SSD augmentation returning images of exactly ``size`` (W, H); see the module docstring.

    Args:
        size: (W, H) of the network input (``${scale.image_size}``).
        photometric: "jitter" | "ssd" | "none" (see the module docstring).
        photometric_p: probability of the photometric distortion (for "ssd": of each of its steps).
        brightness, contrast, saturation, hue: ``ColorJitter`` ranges of "jitter".
        expand_p, expand_max: probability and largest canvas factor of the zoom-out (SSD: 0.5, 4).
        crop_p: probability of trying SSD's IoU crop (SSD: always; a sampled "no crop" option is included).
        crop_min_scale: smallest crop side as a fraction of the image side.
        flip_p: probability of the label-swapping horizontal flip.
    """

    def __init__(
        self,
        size: Sequence[int],
        photometric: str = "jitter",
        photometric_p: float = 0.5,
        brightness: float = 0.125,
        contrast: float = 0.5,
        saturation: float = 0.5,
        hue: float = 0.0,
        expand_p: float = 0.5,
        expand_max: float = 2.0,
        crop_p: float = 1.0,
        crop_min_scale: float = 0.3,
        flip_p: float = 0.5,
    ):
        if len(size) != 2 or min(int(s) for s in size) < 1:
            raise ValueError(f"SSDTrainTransform.size must be (W, H) > 0, got {size!r}")
        self.size = (int(size[0]), int(size[1]))
        aspect = self.size[0] / self.size[1]
        if photometric == "ssd":
            self.photometric = v2.RandomPhotometricDistort(p=photometric_p)
        elif photometric == "jitter":
            self.photometric = v2.RandomApply(
                [v2.ColorJitter(brightness=brightness, contrast=contrast, saturation=saturation, hue=hue)],
                p=photometric_p,
            )
        elif photometric == "none":
            self.photometric = None
        else:
            raise ValueError(f"SSDTrainTransform.photometric: {photometric!r} is not one of jitter, ssd, none")
        self.expand = (
            v2.RandomZoomOut(fill={tv_tensors.Image: MEAN_FILL, "others": 0}, side_range=(1.0, float(expand_max)),
                             p=expand_p)
            if expand_p > 0 and expand_max > 1.0
            else None
        )
        self.crop_p = float(crop_p)
        self.crop = IoUCrop(min_scale=crop_min_scale, min_aspect_ratio=0.5 * aspect,
                            max_aspect_ratio=2.0 * aspect)
        self.flip = HorizontalFlipSwap(flip_p)
        self.resize = v2.Resize((self.size[1], self.size[0]), antialias=True)
        self.sanitize = v2.SanitizeBoundingBoxes(min_size=1.0)

    def __call__(self, image, target: dict[str, Any]):
        if not isinstance(target.get("boxes"), tv_tensors.BoundingBoxes):
            raise TypeError("SSDTrainTransform: target['boxes'] must be tv_tensors.BoundingBoxes (XYXY)")
        target = dict(target)
        target["labels"] = torch.as_tensor(target["labels"]).long()
        if self.photometric is not None:
            image, target = self.photometric(image, target)
        if self.expand is not None:
            image, target = self.expand(image, target)
        if len(target["boxes"]) and self.crop_p > 0 and torch.rand(()) < self.crop_p:
            image, target = self.crop(image, target)
            image, target = self.sanitize(image, target)
        image, target = self.flip(image, target)
        image, target = self.resize(image, target)
        image, target = self.sanitize(image, target)
        return image, target

    def __repr__(self) -> str:
        return f"SSDTrainTransform(size={self.size}, crop_p={self.crop_p}, flip_p={self.flip.p})"
