"""Frames of the synthetic world labelled with every thing in them: the object set of g's pretraining.

The world's renderer draws interaction clips from clip seeds that no dataset uses (``seed_base``, 2**31 and up; the
datasets' clip seeds are below 2**31), and of each clip a few frames are kept with the boxes of its objects (the
``objects`` of the frame's context, SPEC §3) and of its hands. The set lives in memory: it is drawn in
``setup``, the same bytes for the same arguments.
"""

from __future__ import annotations

import logging
import time

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset
from tqdm.auto import tqdm

from ego_lightning.classes import TASKS
from ego_lightning.data.cached import SplitLoaders

log = logging.getLogger(__name__)

SPLIT_SEED_OFFSETS = {"train": 0, "val": 10_000_000, "test": 20_000_000}
"""Each split's clips start at ``seed_base`` + this, so no clip is in two splits."""


def render_scene_set(n_clips: int, per_clip: int, seed_base: int, image_size: tuple[int, int],
                     clip_frames: tuple[int, int] = (120, 240), hands: bool = True, progress: bool = False
                     ) -> tuple[np.ndarray, list[list[tuple]]]:
    """``n_clips`` interaction clips (tasks alternating, lengths drawn in ``clip_frames``) from clip seeds
    ``seed_base + i``, ``per_clip`` frames of each at distinct random times: images ``[N, H, W, 3]`` uint8 and per
    frame its labels ``(kind or hand class, x1, y1, x2, y2)`` in the image's pixels (objects, then hands when
    ``hands``). ``image_size``: (W, H)."""
    from ego_lightning.world import make_interaction_clip

    lo, hi = int(clip_frames[0]), int(clip_frames[1])
    if n_clips < 1 or not 1 <= per_clip <= lo:
        raise ValueError(f"the object set needs clips >= 1 and 1 <= frames per clip <= the shortest clip "
                         f"({lo} frames), got {n_clips} clips of {per_clip} frames")
    rng = np.random.default_rng(seed_base)
    size = (int(image_size[0]), int(image_size[1]))
    images, labels = [], []
    for i in tqdm(range(n_clips), desc="object set", unit="clip", disable=not progress, leave=False):
        n = int(rng.integers(lo, hi + 1))
        ep = make_interaction_clip(seed_base + i, TASKS[i % len(TASKS)], n, size)
        for t in np.sort(rng.choice(n, size=per_clip, replace=False)):
            fr = ep.frame(int(t))
            rows = [(str(o["kind"]), *map(float, o["box"])) for o in fr.context["objects"] if o.get("box") is not None]
            if hands:
                rows += [(str(k), *map(float, b)) for k, b in fr.boxes(size).items() if b[2] > b[0] and b[3] > b[1]]
            images.append(fr.image)
            labels.append(rows)
    return np.stack(images), labels


class SceneFrames(Dataset):
    """``(image [3, H, W] uint8, labels, index)`` of a rendered object set (the index names the frame when the
    processes of a DDP run gather what they scored)."""

    def __init__(self, images: np.ndarray, labels: list[list[tuple]]):
        self.images, self.labels = images, labels

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int):
        return torch.from_numpy(self.images[i]).permute(2, 0, 1).contiguous(), self.labels[i], int(i)


def collate_scene(batch):
    """Images ``[B, 3, H, W]`` uint8, the list of their label lists and their indices in the set."""
    return torch.stack([b[0] for b in batch]), [b[1] for b in batch], [b[2] for b in batch]


class SceneObjectsDataModule(SplitLoaders, L.LightningDataModule):
    """The object set of ``pretrain_g`` (:func:`render_scene_set`): ``clips`` training clips, ``val_clips`` and
    ``test_clips`` held-out ones (their own seeds, :data:`SPLIT_SEED_OFFSETS`), ``per_clip`` frames each (4 of
    each held-out clip). Drawn by the interaction clips' generator, so the store key counts its version."""

    generator_versions = ("videos",)  # the world generator whose drawing this set is (ego_lightning.pipeline)

    def __init__(self, image_size=(256, 144), clips: int = 1000, per_clip: int = 8, val_clips: int = 60,
                 test_clips: int = 60, clip_frames=(120, 240), seed_base: int = 2**31, hands: bool = True,
                 batch_size: int = 32, num_workers: int = 0):
        super().__init__()
        self.save_hyperparameters(ignore=["image_size", "clip_frames"])  # the model's hparams hold the image size
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.clip_frames = (int(clip_frames[0]), int(clip_frames[1]))
        self.datasets: dict[str, SceneFrames] = {}
        self.generation_s = 0.0

    def setup(self, stage: str | None = None) -> None:
        if self.datasets:
            return
        hp = self.hparams
        for field in ("clips", "val_clips", "test_clips"):
            if int(hp[field]) < 1:
                raise ValueError(f"data.{field} (scale.scene_pretrain.{field}) must be >= 1, got {hp[field]}")
        if not (4 <= self.clip_frames[0] and 1 <= int(hp.per_clip) <= self.clip_frames[0]):
            raise ValueError(f"data.per_clip={hp.per_clip} (scale.scene_pretrain.per_clip) and the 4 held-out frames "
                             f"per clip must fit the shortest clip, data.clip_frames={list(self.clip_frames)}")
        t0 = time.perf_counter()
        for split, n, per in (("train", hp.clips, hp.per_clip), ("val", hp.val_clips, 4), ("test", hp.test_clips, 4)):
            imgs, labels = render_scene_set(int(n), int(per), int(hp.seed_base) + SPLIT_SEED_OFFSETS[split],
                                            self.image_size, self.clip_frames,
                                            hands=bool(hp.hands) or split != "train", progress=True)
            self.datasets[split] = SceneFrames(imgs, labels)
        self.generation_s = time.perf_counter() - t0
        log.info("object set: %s frames drawn in %.0f s",
                 " / ".join(f"{k} {len(v)}" for k, v in self.datasets.items()), self.generation_s)

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        return DataLoader(self.datasets[split], batch_size=int(self.hparams.batch_size), shuffle=shuffle,
                          num_workers=int(self.hparams.num_workers), collate_fn=collate_scene)


__all__ = ["SceneFrames", "SceneObjectsDataModule", "collate_scene", "render_scene_set"]
