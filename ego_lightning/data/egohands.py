"""EgoHands labelled frames as detector samples: the Dataset and LightningDataModule (SPEC §2.1).

The format itself (``metadata.mat``, ``polygons.mat``, polygons -> boxes, MainSplit) is read and written by
:mod:`ego_lightning.data.formats.egohands`; its public names are re-exported here.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from ego_lightning.data.cached import SyntheticOrRoot
from ego_lightning.data.formats.egohands import (
    FRAME_FIELDS,
    FRAME_NAME,
    LABELLED_DIR,
    MAIN_SPLIT_TEST,
    MAIN_SPLIT_VAL,
    MIN_BOX_SIDE,
    VIDEO_FIELDS,
    EgoHandsIndex,
    FrameItem,
    LabelledFrame,
    VideoRecord,
    frame_path,
    image_size_of,
    load_metadata,
    polygon_to_box,
    read_rgb,
    resize_with_boxes,
    resolve_boxes,
    split_videos,
    write_metadata,
    write_polygons,
)

log = logging.getLogger(__name__)

__all__ = [
    "FRAME_FIELDS",
    "FRAME_NAME",
    "LABELLED_DIR",
    "MAIN_SPLIT_TEST",
    "MAIN_SPLIT_VAL",
    "MIN_BOX_SIDE",
    "VIDEO_FIELDS",
    "EgoHandsDataModule",
    "EgoHandsFrames",
    "EgoHandsIndex",
    "FrameItem",
    "LabelledFrame",
    "VideoRecord",
    "detection_collate",
    "frame_path",
    "image_size_of",
    "load_metadata",
    "polygon_to_box",
    "read_rgb",
    "resize_with_boxes",
    "resolve_boxes",
    "split_videos",
    "write_metadata",
    "write_polygons",
]


class EgoHandsFrames(Dataset):
    """Labelled EgoHands frames as detector samples.

    Each item is ``(image, target)``: ``image`` uint8 Tensor[3, H, W] (``image_size`` = (W, H) when given), and
    ``target`` = {"boxes": FloatTensor[N, 4] xyxy pixels of that image, "labels": LongTensor[N] in 1..4,
    "image_id": str, "video_id": str, "frame_num": int}. With ``transform`` (torchvision v2 style
    ``(tv_tensors.Image, target with tv_tensors.BoundingBoxes) -> same``) applied after the resize.

    ``future_offset`` = Δ > 0 gives the paper's "future annotations": the image of frame f−Δ from
    ``all_frames_dir`` paired with the labels of labelled frame f.
    """

    def __init__(
        self,
        items: list[FrameItem],
        image_size: tuple[int, int] | None = None,
        transform: Callable | None = None,
    ):
        self.items = items
        self.image_size = tuple(image_size) if image_size is not None else None
        self.transform = transform

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int):
        it = self.items[i]
        img = read_rgb(it.image_path)
        img, boxes = resize_with_boxes(img, it.boxes, self.image_size)
        image = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)
        target = {
            "boxes": torch.as_tensor(boxes, dtype=torch.float32).reshape(-1, 4),
            "labels": torch.as_tensor(it.labels, dtype=torch.int64),
            "image_id": f"{it.video_id}/{it.frame_num}",
            "video_id": it.video_id,
            "frame_num": it.frame_num,
        }
        if self.transform is not None:
            from torchvision import tv_tensors

            h, w = image.shape[-2:]
            target["boxes"] = tv_tensors.BoundingBoxes(target["boxes"], format="XYXY", canvas_size=(h, w))
            image, target = self.transform(tv_tensors.Image(image), target)
            target["boxes"] = torch.as_tensor(target["boxes"]).reshape(-1, 4).float()
            image = torch.as_tensor(image)
        return image, target


def detection_collate(batch):
    """Stack images (uint8 -> float32 in [0, 1]) and keep the targets as a list."""
    images = torch.stack([img if img.is_floating_point() else img.float() / 255.0 for img, _ in batch])
    return images, [t for _, t in batch]


class EgoHandsDataModule(SyntheticOrRoot, L.LightningDataModule):
    """EgoHands train/val/test loaders (MainSplit). With ``root`` unset, synthetic EgoHands is generated
    once into the data cache (SPEC §3) and reused.

    Batches: ``(images Tensor[B, 3, H, W] float in [0, 1], targets list[dict])`` — see :class:`EgoHandsFrames`.
    ``extra_roots`` (folders in the same layout, e.g. the paper's 466 extra frames) are added to training, and with
    ``robot_frames`` the simulator's labelled robot-camera frames (synthetic kind ``robot_frames``, generated once
    into the data cache from episode seeds no evaluation uses), as the paper added frames "to cover more hand
    postures": the robot's grippers are the ``my_*`` hands of the closed loop.
    """

    synthetic_kind = "egohands"

    def __init__(
        self,
        root: str | None = None,
        all_frames_dir: str | None = None,
        extra_roots: Sequence[str] = (),
        robot_frames: bool = False,
        image_size: Sequence[int] | None = (256, 144),
        batch_size: int = 16,
        num_workers: int = 0,
        train_transform: Callable | None = None,
        future_offset: int = 0,
        skip_bad: bool = False,
        split_seed: int = 0,
        synthetic: dict | None = None,
    ):
        super().__init__()
        self.root = root
        self.all_frames_dir = all_frames_dir
        self.extra_roots = list(extra_roots or [])
        self.robot_frames = bool(robot_frames)
        self.image_size = tuple(image_size) if image_size is not None else None
        self.batch_size = batch_size
        self.num_workers = num_workers
        self.train_transform = train_transform
        self.future_offset = future_offset
        self.skip_bad = skip_bad
        self.split_seed = split_seed
        self.synthetic = dict(synthetic or {})
        self.index: EgoHandsIndex | None = None
        self.generation_s = 0.0

    def _resolve_root(self) -> tuple[Path, Path | None]:
        root = self.data_root()
        if self.all_frames_dir:
            return root, Path(self.all_frames_dir)
        return root, (root / "all_frames" if self.root is None else None)

    def setup(self, stage: str | None = None) -> None:
        if self.index is not None:
            return
        root, all_frames = self._resolve_root()
        self.index = EgoHandsIndex(root, all_frames, self.skip_bad, self.split_seed)
        extra_items: list[FrameItem] = []
        extras = list(self.extra_roots)
        if self.robot_frames:
            from ego_lightning.data.synthetic import ensure_synthetic

            synth = {k: v for k, v in self.synthetic.items() if k in ("scale", "seed", "data_dir")}
            out, secs = ensure_synthetic("robot_frames", return_seconds=True, **synth)
            self.generation_s += secs
            extras.append(str(out))
        for extra in extras:
            ex = EgoHandsIndex(extra, None, self.skip_bad, self.split_seed)
            extra_items += [it for s in ("train", "val", "test") for it in ex.items(s)]
        self.datasets = {}
        for split in ("train", "val", "test"):
            items = self.index.items(split, self.future_offset)
            if split == "train":
                items = items + extra_items
            if not items:
                raise ValueError(f"EgoHands {split} split of {root} has no usable frames")
            self.datasets[split] = EgoHandsFrames(
                items, self.image_size, self.train_transform if split == "train" else None
            )
        log.info(
            "EgoHands %s: %s frames (train/val/test)",
            root,
            "/".join(str(len(self.datasets[s])) for s in ("train", "val", "test")),
        )

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        return DataLoader(
            self.datasets[split],
            batch_size=self.batch_size,
            shuffle=shuffle,
            num_workers=self.num_workers,
            collate_fn=detection_collate,
            persistent_workers=self.num_workers > 0,
        )
