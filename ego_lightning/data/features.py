"""Hand-network features of every interaction-video frame, cached once per g, as K-window datasets.

The regressor r never sees pixels: it reads F = g(X) of each frame (SPEC §4). g is frozen, so F is computed once
per (g's weights, data, frame size) and kept on disk, shared by every K and every regressor run on that g::

    <cache_dir>/<key>/FEATURES.json     what the cache holds (key inputs, shape, clips)
    <cache_dir>/<key>/<clip_id>.npy     float16 (or float32) [T, C_F, H_F, W_F], frame t at index t

``key`` hashes g's weights (:func:`ego_lightning.utils.hashing.state_digest`, so a checkpoint that holds g is
enough to rebuild it), the data folder's fingerprint (index.csv, each clip's size and mtime, the generator's
stamp), the frame size and the storage dtype: a new g or changed data gives a new key, so a stale cache is never
read. :func:`ensure_feature_cache` is a step of the pipeline (``ego_lightning.pipeline``), which has g; it builds
under a file lock (parallel sweep jobs build it once) into a temporary folder renamed when complete. The
DataModule here only reads a finished cache folder (``features_dir``).

A window item (:class:`FeatureWindows`) for frame t holds the features of t-K+1 … t (oldest first) and the target
t+Δ (``delta_from="window_start"``: the authors' reading, see :func:`ego_lightning.data.videos.window_indices`).
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import cv2
import lightning as L
import numpy as np
import torch
from filelock import FileLock
from torch.utils.data import DataLoader, Dataset
from tqdm.auto import tqdm

from ego_lightning.data.cached import SyntheticOrRoot
from ego_lightning.data.errors import DataFormatError
from ego_lightning.data.videos import (
    ClipFrames,
    InteractionVideos,
    report_short_clips,
    split_clips,
    window_indices,
)
from ego_lightning.utils.errors import UserError
from ego_lightning.utils.io import atomic_dir, atomic_path, atomic_write_json

log = logging.getLogger(__name__)

CACHE_FORMAT = "2"  # bump when the cache layout or feature computation changes
META_NAME = "FEATURES.json"
DTYPES = {"float16": np.float16, "float32": np.float32}


# ----------------------------------------------------------------------------------------------- fingerprints
def data_fingerprint(videos: InteractionVideos) -> str:
    """sha1 of what decides the frames: index.csv, the generator stamp, and each clip source's size / mtime."""
    h = hashlib.sha1()
    root = videos.root
    for name in ("index.csv", "GENERATED.json"):
        p = root / name
        if p.is_file():
            h.update(name.encode() + p.read_bytes())
    for clip_id in sorted(videos.sources):
        src = videos.sources[clip_id]
        if src.is_dir():
            files = sorted(src.glob("frame_*.jpg"))
            stamp = (len(files), sum(f.stat().st_size for f in files), max((f.stat().st_mtime_ns for f in files),
                                                                            default=0))
        else:
            st = src.stat()
            stamp = (st.st_size, st.st_mtime_ns)
        h.update(f"{clip_id}|{src.name}|{stamp}".encode())
    return h.hexdigest()


def feature_cache_key(g_digest: str, data_sha1: str, image_size: Sequence[int], dtype: str) -> str:
    text = json.dumps({"format": CACHE_FORMAT, "g": g_digest, "data": data_sha1,
                       "image_size": [int(v) for v in image_size], "dtype": dtype}, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------------------------- frames
def clip_array(frames: ClipFrames) -> np.ndarray:
    """All ``num_frames`` frames of a clip, ``[T, H, W, 3]`` uint8 RGB at the reader's size."""
    if frames.source.is_dir():
        return np.stack([frames[t] for t in range(len(frames))])
    arr = frames.decode_all()
    if len(arr) < frames.num_frames:
        raise DataFormatError(frames.source, f"decodes to {len(arr)} frames but index.csv says {frames.num_frames}",
                              "num_frames")
    return arr[: frames.num_frames]


def native_size(source: Path) -> tuple[int, int]:
    """(W, H) of a clip's own frames (the pixels its boxes CSV uses)."""
    source = Path(source)
    if source.is_dir():
        first = sorted(source.glob("frame_*.jpg"))
        img = cv2.imread(str(first[0])) if first else None
        if img is None:
            raise DataFormatError(source, "frame folder has no readable frame_*.jpg")
        return int(img.shape[1]), int(img.shape[0])
    cap = cv2.VideoCapture(str(source))
    try:
        if not cap.isOpened():
            raise DataFormatError(source, "video does not open with OpenCV (unknown codec or corrupt file)")
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    finally:
        cap.release()
    if w <= 0 or h <= 0:
        raise DataFormatError(source, "video reports no frame size")
    return w, h


# ----------------------------------------------------------------------------------------------- the cache
@torch.no_grad()
def compute_clip_features(g, frames: np.ndarray, batch_size: int = 32) -> np.ndarray:
    """``g`` over ``frames`` ``[T, H, W, 3]`` uint8 → ``[T, C_F, H_F, W_F]`` float32."""
    out = []
    for i in range(0, len(frames), batch_size):
        x = torch.from_numpy(np.ascontiguousarray(frames[i : i + batch_size])).permute(0, 3, 1, 2)
        out.append(g(x).float().cpu().numpy())
    return np.concatenate(out)


class FeatureCache:
    """A complete feature cache folder: ``features(clip_id)`` → memory-mapped ``[T, C_F, H_F, W_F]``."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        meta_path = self.folder / META_NAME
        if not meta_path.is_file():
            raise FileNotFoundError(f"{self.folder} is not a complete feature cache (no {META_NAME})")
        self.meta: dict = json.loads(meta_path.read_text())
        self.clips: dict[str, int] = {k: int(v) for k, v in self.meta["clips"].items()}
        self.feature_shape: tuple[int, int, int] = tuple(self.meta["feature_shape"])
        self._arrays: dict[str, np.ndarray] = {}

    @property
    def key(self) -> str:
        return self.meta["key"]

    def features(self, clip_id: str) -> np.ndarray:
        if clip_id not in self._arrays:
            if clip_id not in self.clips:
                raise KeyError(f"clip {clip_id!r} is not in the feature cache {self.folder}")
            self._arrays[clip_id] = np.load(self.folder / f"{clip_id}.npy", mmap_mode="r")
        return self._arrays[clip_id]


def ensure_feature_cache(
    videos: InteractionVideos,
    g: Callable[[torch.Tensor], torch.Tensor],
    g_digest: str,
    cache_dir: str | Path,
    image_size: Sequence[int],
    dtype: str = "float16",
    batch_size: int = 32,
) -> tuple[FeatureCache, float, bool]:
    """The feature cache of ``videos`` under ``g`` (frozen; ``g_digest`` identifies its weights), built on first use.

    ``image_size`` (W, H): the frame size g runs at (the hand network's). Returns ``(cache, seconds spent
    building, reused)``.
    """
    if dtype not in DTYPES:
        raise UserError(f"data.feature_dtype must be one of {sorted(DTYPES)}, got {dtype!r}")
    data_sha1 = data_fingerprint(videos)
    key = feature_cache_key(g_digest, data_sha1, image_size, dtype)
    folder = Path(cache_dir) / key
    if (folder / META_NAME).is_file():
        log.info("feature cache reused: %s", folder)
        return FeatureCache(folder), 0.0, True
    folder.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(folder.parent / f".{key}.lock")):
        if (folder / META_NAME).is_file():  # another job built it while we waited
            return FeatureCache(folder), 0.0, True
        t0 = time.perf_counter()
        size = (int(image_size[0]), int(image_size[1]))
        reader_videos = InteractionVideos(videos.root, size, None, skip_bad=True)
        clips, shape = {}, None
        log.info("computing hand-network features of %d clips into %s", len(videos.clips), folder)
        with atomic_dir(folder) as tmp:
            for clip_id in tqdm(sorted(videos.clips), desc="feature cache", leave=False):
                frames = clip_array(reader_videos.frames(clip_id))
                feats = compute_clip_features(g, frames, batch_size)
                shape = list(feats.shape[1:])
                with atomic_path(tmp / f"{clip_id}.npy") as p:
                    np.save(p, feats.astype(DTYPES[dtype]))
                clips[clip_id] = len(feats)
            atomic_write_json(tmp / META_NAME, {
                "format": CACHE_FORMAT, "key": key, "g_digest": g_digest,
                "data_root": str(videos.root.resolve()), "data_sha1": data_sha1,
                "image_size": list(size), "dtype": dtype, "feature_shape": shape, "clips": clips,
            })
        secs = time.perf_counter() - t0
        log.info("feature cache built in %.1f s: %s", secs, folder)
    return FeatureCache(folder), secs, False


# ----------------------------------------------------------------------------------------------- windows
class FeatureWindows(Dataset):
    """K-windows of cached features with their t+Δ target.

    Item: ``{"inputs": float32 [K, C_F, H_F, W_F] (oldest first), "target": float32 [C_F, H_F, W_F],
    "clip_id": str, "frame": t (newest input), "target_frame": t+Δ}``, plus, when ``gt`` is given,
    ``"gt"`` (box dicts of t+Δ), ``"gt_now"`` (of t) and ``"image_size"`` (W, H of the clip's own frames).
    Clips shorter than K+Δ (window_end) are skipped with a warning saying how many.
    """

    def __init__(self, cache: FeatureCache, clip_ids: Sequence[str], k: int, delta: int, stride: int = 1,
                 delta_from: str = "window_end", gt: dict[str, dict[int, list]] | None = None,
                 sizes: dict[str, tuple[int, int]] | None = None, split: str = "", first_frame: int = 0):
        self.cache, self.k, self.delta = cache, int(k), int(delta)
        self.gt, self.sizes = gt, sizes or {}
        self.windows: list[tuple[str, list[int], int]] = []
        self.skipped: list[str] = []
        for c in clip_ids:
            win = window_indices(cache.clips[c], self.k, self.delta, stride, delta_from, first_frame)
            if not win:
                self.skipped.append(c)
            self.windows += [(c, inputs, target) for inputs, target in win]
        report_short_clips(self.skipped, cache.clips, clip_ids, bool(self.windows), self.k, self.delta, delta_from,
                           first_frame, split)

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, i: int) -> dict[str, Any]:
        clip_id, inputs, target = self.windows[i]
        f = self.cache.features(clip_id)
        item = {
            "inputs": torch.from_numpy(np.asarray(f[inputs[0] : inputs[-1] + 1], dtype=np.float32)),
            "target": torch.from_numpy(np.asarray(f[target], dtype=np.float32)),
            "clip_id": clip_id,
            "frame": inputs[-1],
            "target_frame": target,
        }
        if self.gt is not None:
            boxes = self.gt.get(clip_id) or {}
            item["gt"] = list(boxes.get(target, []))
            item["gt_now"] = list(boxes.get(inputs[-1], []))
            item["image_size"] = tuple(self.sizes[clip_id])
        return item


def collate_windows(items: list[dict]) -> dict[str, Any]:
    """Stack ``inputs`` / ``target`` into ``[B, K, C, H, W]`` / ``[B, C, H, W]``; other fields become lists."""
    out: dict[str, Any] = {"inputs": torch.stack([d["inputs"] for d in items]),
                           "target": torch.stack([d["target"] for d in items])}
    for key in items[0]:
        if key not in out:
            out[key] = [d[key] for d in items]
    return out


# ----------------------------------------------------------------------------------------------- datamodule
class FeatureWindowDataModule(SyntheticOrRoot, L.LightningDataModule):
    """The interaction videos (SPEC §2.2) as K-windows of cached hand-network features.

    Args:
        features_dir: a finished feature cache folder (:func:`ensure_feature_cache`; the pipeline builds it and
            sets this). Its fingerprint must match the videos' (else: a clear error, never stale features).
        root: the interaction-video folder (boxes, frame sizes); null = the synthetic clips (``synthetic``:
            ensure_synthetic kwargs).
        k, delta, delta_from: window and target (SPEC §1). train_stride / eval_stride: window steps.
        first_frame: the newest input frame of each clip's first window, in every split (at least K-1): one value
            for the runs of a K sweep gives them the same target frames, so K=1 is not scored on the clip's first
            frames, which K=10 cannot see (``window_indices``).
        n_test, n_val, split_seed: the seeded clip split (``split_clips``).
        cache_dir: where the pipeline keeps feature caches. feature_dtype: ``float16`` | ``float32`` on disk.

    Attributes after ``setup``: ``videos``, ``split``, ``datasets``, ``cache``, ``generation_s``.
    """

    synthetic_kind = "videos"

    def __init__(
        self,
        features_dir: str | None = None,
        root: str | None = None,
        k: int = 10,
        delta: int = 30,
        delta_from: str = "window_end",
        train_stride: int = 1,
        eval_stride: int = 1,
        first_frame: int = 0,
        n_test: int = 15,
        n_val: int = 4,
        split_seed: int = 0,
        batch_size: int = 16,
        num_workers: int = 0,
        cache_dir: str | None = None,
        feature_dtype: str = "float16",
        feature_batch_size: int = 32,
        skip_bad: bool = False,
        synthetic: dict | None = None,
    ):
        super().__init__()
        self.save_hyperparameters(ignore=["synthetic"])
        self.synthetic = dict(synthetic or {})
        self.root = root
        self.videos: InteractionVideos | None = None
        self.cache: FeatureCache | None = None
        self.generation_s = 0.0
        self._image_size: tuple[int, int] | None = None

    def setup(self, stage: str | None = None) -> None:
        if self.cache is not None:
            return
        hp = self.hparams
        if not hp.features_dir:
            raise UserError("data.features_dir is not set: the feature windows read a feature cache that the "
                            "pipeline builds (`python -m ego_lightning.train +experiment=k10`)")
        try:
            self.cache = FeatureCache(hp.features_dir)
        except FileNotFoundError as e:
            raise UserError(f"data.features_dir={hp.features_dir}: {e}") from None
        self._image_size = tuple(int(v) for v in self.cache.meta["image_size"])
        self.videos = InteractionVideos(self.data_root(), None, None, hp.skip_bad)
        if self.cache.meta.get("data_sha1") != data_fingerprint(self.videos):
            raise UserError(f"data.features_dir={hp.features_dir}: the feature cache was built from other videos "
                            f"than {self.videos.root} (its FEATURES.json data_sha1 differs); let the pipeline "
                            "rebuild it (leave data.features_dir unset)")
        self.split = split_clips(list(self.videos.clips), hp.n_test, hp.n_val, hp.split_seed)
        self.datasets: dict[str, FeatureWindows] = {}
        for name, ids in self.split.items():
            if name == "train":
                self.datasets[name] = FeatureWindows(self.cache, ids, hp.k, hp.delta, hp.train_stride, hp.delta_from,
                                                     split=name, first_frame=hp.first_frame)
            else:
                gt = {c: (self.videos.boxes(c) or {}) for c in ids}
                missing = [c for c in ids if self.videos.boxes(c) is None]
                if missing:
                    log.warning("%s clips without boxes/<clip_id>.csv (not evaluated): %s", name, ", ".join(missing))
                sizes = {c: native_size(self.videos.sources[c]) for c in ids}
                self.datasets[name] = FeatureWindows(self.cache, ids, hp.k, hp.delta, hp.eval_stride, hp.delta_from,
                                                     gt=gt, sizes=sizes, split=name, first_frame=hp.first_frame)
        log.info("feature windows (K=%d, Δ=%d): %s", hp.k, hp.delta,
                 ", ".join(f"{s} {len(d)} from {len(self.split[s])} clips" for s, d in self.datasets.items()))

    # -------------------------------------------------------------------------------------------- access
    @property
    def network_size(self) -> tuple[int, int]:
        """(W, H) the hand network (and so every feature map) works at."""
        if self._image_size is None:
            raise RuntimeError("setup() has not run")
        return self._image_size

    def clip_frames(self, clip_id: str) -> ClipFrames:
        """Decoded frames of a clip at the hand network's size (for figures)."""
        return InteractionVideos(self.videos.root, self.network_size, None, skip_bad=True).frames(clip_id)

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        return DataLoader(self.datasets[split], batch_size=self.hparams.batch_size, shuffle=shuffle,
                          num_workers=self.hparams.num_workers, collate_fn=collate_windows,
                          persistent_workers=self.hparams.num_workers > 0)
