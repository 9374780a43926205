"""Interaction videos as K-frame windows with their t+Δ target: the Dataset and LightningDataModule (SPEC §2.2).

The format itself (``index.csv``, clip decoding, ``boxes/*.csv``, window indices, the seeded split) is read and
written by :mod:`ego_lightning.data.formats.videos`; its public names are re-exported here.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from ego_lightning.data.cached import SyntheticOrRoot
from ego_lightning.data.formats.videos import (
    BOX_COLUMNS,
    CLIP_FRAME_NAME,
    INDEX_COLUMNS,
    ClipFrames,
    ClipInfo,
    InteractionVideos,
    clip_source,
    frames_needed,
    read_boxes,
    read_index,
    split_clips,
    window_indices,
    write_boxes,
    write_index,
)
from ego_lightning.utils.errors import UserError

log = logging.getLogger(__name__)

__all__ = [
    "BOX_COLUMNS",
    "CLIP_FRAME_NAME",
    "INDEX_COLUMNS",
    "ClipFrames",
    "ClipInfo",
    "FrameWindows",
    "InteractionVideoDataModule",
    "InteractionVideos",
    "clip_source",
    "frames_needed",
    "read_boxes",
    "report_short_clips",
    "read_index",
    "split_clips",
    "window_indices",
    "write_boxes",
    "write_index",
]


def report_short_clips(skipped: Sequence[str], lengths: dict[str, int], clip_ids: Sequence[str], has_windows: bool,
                       k: int, delta: int, delta_from: str, first_frame: int, split: str = "") -> None:
    """Warn of the clips in ``skipped`` (too short for a window), and raise a :class:`UserError` naming the frames a
    window needs when no clip gave one (``has_windows`` False); ``lengths``: frames per clip id."""
    need = frames_needed(k, delta, delta_from, first_frame)
    if skipped:
        log.warning("%s: skipped %d of %d clips shorter than the %d frames a window needs (K=%d, Δ=%d, first frame "
                    "%d): %s", split or "windows", len(skipped), len(clip_ids), need, k, delta, first_frame,
                    ", ".join(skipped))
    if not has_windows:
        longest = max((lengths[c] for c in clip_ids), default=0)
        raise UserError(f"data.k={k}: no {split + ' ' if split else ''}clip has the {need} frames a window needs "
                        f"(K={k}, Δ={delta}, data.first_frame={first_frame}; clips: {', '.join(clip_ids)}; the "
                        f"longest has {longest} frames)")


class FrameWindows(Dataset):
    """K-frame windows with their t+Δ target over a set of clips.

    Item: {"frames": uint8 Tensor[K, 3, H, W] (oldest first), "target": uint8 Tensor[3, H, W],
    "clip_id": str, "frame": int (t, the newest input), "target_frame": int (t+Δ)}.
    """

    def __init__(self, videos: InteractionVideos, clip_ids: Sequence[str], k: int, delta: int, stride: int = 1,
                 delta_from: str = "window_end", first_frame: int = 0):
        self.videos = videos
        self.k, self.delta = k, delta
        ok, short = videos.usable(clip_ids, k, delta, delta_from, first_frame)
        need = frames_needed(k, delta, delta_from, first_frame)
        if short:
            log.warning("skipped %d of %d clips shorter than the %d frames a window needs: %s", len(short),
                        len(clip_ids), need, ", ".join(short))
        if not ok:
            raise ValueError(f"no clip of {videos.root} has the {need} frames a window needs (K={k}, Δ={delta}, "
                             f"first frame {first_frame})")
        self.skipped = short
        self.windows: list[tuple[str, list[int], int]] = []
        for c in ok:
            for inputs, target in window_indices(videos.clips[c].num_frames, k, delta, stride, delta_from,
                                                 first_frame):
                self.windows.append((c, inputs, target))
        self._readers: dict[str, ClipFrames] = {}

    def _reader(self, clip_id: str) -> ClipFrames:
        if clip_id not in self._readers:
            self._readers[clip_id] = self.videos.frames(clip_id)
        return self._readers[clip_id]

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, i: int) -> dict:
        clip_id, inputs, target = self.windows[i]
        r = self._reader(clip_id)
        frames = np.stack([r[t] for t in inputs])
        return {
            "frames": torch.from_numpy(frames).permute(0, 3, 1, 2).contiguous(),
            "target": torch.from_numpy(np.ascontiguousarray(r[target])).permute(2, 0, 1).contiguous(),
            "clip_id": clip_id,
            "frame": inputs[-1],
            "target_frame": target,
        }


class InteractionVideoDataModule(SyntheticOrRoot, L.LightningDataModule):
    """Interaction videos as K-frame windows (train / val / test clips of a seeded split, SPEC §2.2).

    Batches: dicts of :class:`FrameWindows` items, stacked. With ``root`` unset, the synthetic interaction
    clips are generated once into the data cache and reused.
    """

    synthetic_kind = "videos"

    def __init__(
        self,
        root: str | None = None,
        k: int = 10,
        delta: int = 30,
        delta_from: str = "window_end",
        stride: int = 1,
        first_frame: int = 0,
        image_size: Sequence[int] | None = (256, 144),
        n_test: int = 15,
        n_val: int = 4,
        split_seed: int = 0,
        batch_size: int = 8,
        num_workers: int = 0,
        cache_dir: str | None = None,
        skip_bad: bool = False,
        synthetic: dict | None = None,
    ):
        super().__init__()
        self.save_hyperparameters(ignore=["synthetic"])
        self.root = root
        self.synthetic = dict(synthetic or {})
        self.videos: InteractionVideos | None = None
        self.generation_s = 0.0

    def setup(self, stage: str | None = None) -> None:
        if self.videos is not None:
            return
        hp = self.hparams
        root = self.data_root()
        cache = Path(hp.cache_dir) if hp.cache_dir else root.parent / ".decoded"
        self.videos = InteractionVideos(root, hp.image_size, cache, hp.skip_bad)
        self.split = split_clips(list(self.videos.clips), hp.n_test, hp.n_val, hp.split_seed)
        self.datasets = {
            s: FrameWindows(self.videos, ids, hp.k, hp.delta, hp.stride, hp.delta_from, hp.first_frame)
            for s, ids in self.split.items()
        }

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        return DataLoader(self.datasets[split], batch_size=self.hparams.batch_size, shuffle=shuffle,
                          num_workers=self.hparams.num_workers)
