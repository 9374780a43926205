"""Detection logs of the interaction videos, and K-windows of them: the input of the box-level baselines.

The paper's hands-only baseline ran the hand network on every frame of the training videos and kept "logs of
frame numbers and boxes"; the other future-box baselines (hand-crafted, SSD with future annotations) read the same
kind of log. A log is one CSV per clip (``frame,hand,x1,y1,x2,y2,score``, the top box of each class at any score,
in the pixels of the clip's own frames: :func:`ego_lightning.data.formats.videos.read_detections`) in a folder
with ``DETECTIONS.json`` (what made it, the clips and their frame counts)::

    <folder>/DETECTIONS.json
    <folder>/<clip_id>.csv

:func:`ensure_detection_logs` builds one from any per-frame detector (the pipeline passes the hand network: h on the
cached features, or a whole SSD on the decoded frames), atomically and under a lock. The DataModule only reads
finished folders: ``logs_dir`` (the stage-1 hand network: the baselines' hands of the present and the no-motion
reference) and, optionally, ``method_logs_dir`` (a detector whose boxes *are* the method's future, e.g. the SSD
trained on future annotations).

A box is encoded per class as ``(cx / W, cy / H, w / W, h / H, score)`` (0s where the class has no box), so a frame
is ``[4, 5]`` and a window ``[K, 4, 5]``, oldest first (:func:`encode_frame`).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from filelock import FileLock
from torch.utils.data import DataLoader, Dataset
from tqdm.auto import tqdm

from ego_lightning.classes import HAND_CLASSES
from ego_lightning.data.cached import SyntheticOrRoot
from ego_lightning.data.features import data_fingerprint, native_size
from ego_lightning.data.formats import videos as vd
from ego_lightning.data.videos import (
    ClipFrames,
    InteractionVideos,
    report_short_clips,
    split_clips,
    window_indices,
)
from ego_lightning.utils.errors import UserError
from ego_lightning.utils.io import atomic_dir, atomic_write_json

log = logging.getLogger(__name__)

META_NAME = "DETECTIONS.json"
BOX_DIM = 5
"""Per class: cx/W, cy/H, w/W, h/H, score."""

TopFn = Callable[[Any], list[dict[str, tuple[list[float], float]]]]
"""A batch of inputs → per frame ``{class: (xyxy box in the network's plane, score)}`` (``HandNet.top_per_class``)."""


# ----------------------------------------------------------------------------------------------- encoding
def encode_frame(dets: Sequence[Mapping], image_size: Sequence[int]) -> np.ndarray:
    """``[4, 5]`` float32 of one frame's box dicts (``hand``, ``box``, ``score``; the top one per class kept)."""
    w, h = float(image_size[0]), float(image_size[1])
    out = np.zeros((len(HAND_CLASSES), BOX_DIM), np.float32)
    for d in dets:
        c = HAND_CLASSES.index(d["hand"])
        s = float(d.get("score", 1.0))
        if s < out[c, 4]:
            continue
        x1, y1, x2, y2 = d["box"]
        out[c] = ((x1 + x2) / 2 / w, (y1 + y2) / 2 / h, (x2 - x1) / w, (y2 - y1) / h, s)
    return out


def decode_frame(code: np.ndarray, image_size: Sequence[int]) -> list[dict]:
    """Box dicts (every class, score = the code's last column) of a ``[4, 5]`` code in pixels of ``image_size``."""
    w, h = float(image_size[0]), float(image_size[1])
    out = []
    for c, hand in enumerate(HAND_CLASSES):
        cx, cy, bw, bh, s = (float(v) for v in code[c])
        bw, bh = max(bw, 1e-3) * w, max(bh, 1e-3) * h
        x1, y1 = np.clip(cx * w - bw / 2, 0, w), np.clip(cy * h - bh / 2, 0, h)
        x2, y2 = np.clip(cx * w + bw / 2, 0, w), np.clip(cy * h + bh / 2, 0, h)
        if x2 - x1 > 0 and y2 - y1 > 0:
            out.append({"hand": hand, "box": [float(x1), float(y1), float(x2), float(y2)], "score": s})
    return out


# ----------------------------------------------------------------------------------------------- the logs
class DetectionLogs:
    """A finished detection-log folder: ``detections(clip_id)`` → {frame: [box dicts]}, ``array(clip_id)`` →
    ``[T, 4, 5]`` codes in the clip's pixels."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        meta_path = self.folder / META_NAME
        if not meta_path.is_file():
            raise FileNotFoundError(f"{self.folder} is not a complete detection-log folder (no {META_NAME})")
        self.meta: dict = json.loads(meta_path.read_text())
        self.clips: dict[str, int] = {k: int(v) for k, v in self.meta["clips"].items()}
        self.sizes: dict[str, tuple[int, int]] = {k: tuple(v) for k, v in self.meta["sizes"].items()}
        self._logs: dict[str, dict[int, list[dict]]] = {}
        self._arrays: dict[str, np.ndarray] = {}

    def detections(self, clip_id: str) -> dict[int, list[dict]]:
        if clip_id not in self._logs:
            if clip_id not in self.clips:
                raise KeyError(f"clip {clip_id!r} is not in the detection logs {self.folder}")
            self._logs[clip_id] = vd.read_detections(self.folder / f"{clip_id}.csv")
        return self._logs[clip_id]

    def array(self, clip_id: str) -> np.ndarray:
        if clip_id not in self._arrays:
            logs, size = self.detections(clip_id), self.sizes[clip_id]
            self._arrays[clip_id] = np.stack([encode_frame(logs.get(t, []), size) for t in range(self.clips[clip_id])])
        return self._arrays[clip_id]


def ensure_detection_logs(
    folder: str | Path,
    clip_ids: Sequence[str],
    batches_of: Callable[[str], Iterable[Any]],
    top: TopFn,
    net_size: Sequence[int],
    sizes: Mapping[str, Sequence[int]],
    meta: Mapping[str, Any],
) -> tuple[DetectionLogs, float, bool]:
    """The detection logs in ``folder``, built on first use: for each clip, ``top`` over each batch
    ``batches_of(clip_id)`` yields (frames in order), boxes rescaled from ``net_size`` to the clip's ``sizes``.
    ``meta`` (what made the logs) goes into ``DETECTIONS.json``. Returns ``(logs, seconds spent, reused)``."""
    folder = Path(folder)
    if (folder / META_NAME).is_file():
        return DetectionLogs(folder), 0.0, True
    folder.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(folder.parent / f".{folder.name}.lock")):
        if (folder / META_NAME).is_file():
            return DetectionLogs(folder), 0.0, True
        t0 = time.perf_counter()
        nw, nh = float(net_size[0]), float(net_size[1])
        clips = {}
        with atomic_dir(folder) as tmp, torch.no_grad():
            for clip_id in tqdm(list(clip_ids), desc="detection logs", leave=False):
                sw, sh = (float(v) for v in sizes[clip_id])
                fx, fy = sw / nw, sh / nh
                per_frame: dict[int, list[dict]] = {}
                t = 0
                for batch in batches_of(clip_id):
                    for frame_top in top(batch):
                        per_frame[t] = [{"hand": c, "box": [b[0] * fx, b[1] * fy, b[2] * fx, b[3] * fy], "score": s}
                                        for c, (b, s) in frame_top.items()]
                        t += 1
                vd.write_detections(tmp / f"{clip_id}.csv", per_frame)
                clips[clip_id] = t
            atomic_write_json(tmp / META_NAME, {**dict(meta), "net_size": [int(nw), int(nh)], "clips": clips,
                                                "sizes": {c: [int(v) for v in sizes[c]] for c in clips}})
        secs = time.perf_counter() - t0
        log.info("detection logs of %d clips built in %.1f s: %s", len(clips), secs, folder)
    return DetectionLogs(folder), secs, False


# ----------------------------------------------------------------------------------------------- windows
class DetectionWindows(Dataset):
    """K-windows of detection logs with their t+Δ target.

    Item: ``{"inputs": float32 [K, 4, 5] (oldest first), "target": float32 [4, 5] (the log at t+Δ: the unlabelled
    training target), "clip_id", "task", "frame": t, "target_frame": t+Δ, "image_size": (W, H) of the clip}``,
    and when ``gt`` is given (evaluation): ``"gt"`` / ``"gt_now"`` (boxes of t+Δ and t), ``"now"`` (the log's box
    dicts of t: the no-motion reference) and, with ``method``, ``"method"`` (box dicts of t in the method's logs).
    """

    def __init__(self, logs: DetectionLogs, clip_ids: Sequence[str], k: int, delta: int, stride: int = 1,
                 delta_from: str = "window_end", tasks: Mapping[str, str] | None = None,
                 gt: Mapping[str, Mapping[int, list]] | None = None, method: DetectionLogs | None = None,
                 split: str = "", first_frame: int = 0):
        self.logs, self.method, self.gt, self.tasks = logs, method, gt, dict(tasks or {})
        self.k, self.delta = int(k), int(delta)
        self.windows: list[tuple[str, int, int]] = []
        skipped = []
        for c in clip_ids:
            win = window_indices(logs.clips[c], self.k, self.delta, stride, delta_from, first_frame)
            if not win:
                skipped.append(c)
            self.windows += [(c, inputs[-1], target) for inputs, target in win]
        report_short_clips(skipped, logs.clips, clip_ids, bool(self.windows), self.k, self.delta, delta_from,
                           first_frame, split)

    def __len__(self) -> int:
        return len(self.windows)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """All windows at once: inputs ``[N, K, 4, 5]`` and targets ``[N, 4, 5]`` (e.g. for a closed-form fit)."""
        x = np.stack([self.logs.array(c)[t - self.k + 1 : t + 1] for c, t, _ in self.windows])
        y = np.stack([self.logs.array(c)[tf] for c, _, tf in self.windows])
        return x, y

    def __getitem__(self, i: int) -> dict[str, Any]:
        clip_id, t, tf = self.windows[i]
        arr = self.logs.array(clip_id)
        item = {
            "inputs": torch.from_numpy(arr[t - self.k + 1 : t + 1]),
            "target": torch.from_numpy(arr[tf]),
            "clip_id": clip_id,
            "task": self.tasks.get(clip_id, ""),
            "frame": t,
            "target_frame": tf,
            "image_size": tuple(self.logs.sizes[clip_id]),
        }
        if self.gt is None:  # training: the codes only (Lightning walks every nested box dict of a batch)
            return item
        boxes = self.gt.get(clip_id) or {}
        item["gt"], item["gt_now"] = list(boxes.get(tf, [])), list(boxes.get(t, []))
        item["now"] = list(self.logs.detections(clip_id).get(t, []))
        if self.method is not None:
            item["method"] = list(self.method.detections(clip_id).get(t, []))
        return item


def collate_logs(items: list[dict]) -> dict[str, Any]:
    """Stack ``inputs`` / ``target`` into ``[B, K, 4, 5]`` / ``[B, 4, 5]``; other fields become lists."""
    out: dict[str, Any] = {"inputs": torch.stack([d["inputs"] for d in items]),
                           "target": torch.stack([d["target"] for d in items])}
    for key in items[0]:
        if key not in out:
            out[key] = [d[key] for d in items]
    return out


class DetectionWindowDataModule(SyntheticOrRoot, L.LightningDataModule):
    """The interaction videos (SPEC §2.2) as K-windows of detection logs (module docstring).

    Args:
        logs_dir: the stage-1 hand network's detection logs (the pipeline builds them and sets this).
        method_logs_dir: optional logs whose boxes of t are the method's prediction of t+Δ (an SSD trained on
            future annotations); the pipeline builds them for the validation and test clips.
        features_dir: the feature cache the stage-1 logs are computed from (set by the pipeline).
        root, k, delta, delta_from, train_stride, eval_stride, first_frame, n_test, n_val, split_seed: as
            :class:`ego_lightning.data.features.FeatureWindowDataModule`, so both see the same clips and frames.
    """

    synthetic_kind = "videos"

    def __init__(
        self,
        logs_dir: str | None = None,
        method_logs_dir: str | None = None,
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
        batch_size: int = 256,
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
        self.logs: DetectionLogs | None = None
        self.generation_s = 0.0

    def setup(self, stage: str | None = None) -> None:
        if self.logs is not None:
            return
        hp = self.hparams
        if not hp.logs_dir:
            raise UserError("data.logs_dir is not set: the detection windows read logs that the pipeline builds "
                            "(`python -m ego_lightning.train +experiment=hands_only`)")
        try:
            self.logs = DetectionLogs(hp.logs_dir)
            method = DetectionLogs(hp.method_logs_dir) if hp.method_logs_dir else None
        except FileNotFoundError as e:
            raise UserError(f"data.logs_dir / data.method_logs_dir: {e}") from None
        self.videos = InteractionVideos(self.data_root(), None, None, hp.skip_bad)
        if self.logs.meta.get("data_sha1") != data_fingerprint(self.videos):
            raise UserError(f"data.logs_dir={hp.logs_dir}: the logs were made from other videos than "
                            f"{self.videos.root}; let the pipeline rebuild them (leave data.logs_dir unset)")
        self.split = split_clips(list(self.videos.clips), hp.n_test, hp.n_val, hp.split_seed)
        tasks = {c.clip_id: c.task for c in vd.read_index(self.videos.root)}
        self.datasets: dict[str, DetectionWindows] = {}
        for name, ids in self.split.items():
            stride = hp.train_stride if name == "train" else hp.eval_stride
            gt = None if name == "train" else {c: (self.videos.boxes(c) or {}) for c in ids}
            m = method if (method is not None and name != "train") else None
            if m is not None and (missing := [c for c in ids if c not in m.clips]):
                raise UserError(f"data.method_logs_dir={hp.method_logs_dir} lacks the {name} clips {missing[:5]}")
            self.datasets[name] = DetectionWindows(self.logs, ids, hp.k, hp.delta, stride, hp.delta_from, tasks,
                                                   gt=gt, method=m, split=name, first_frame=hp.first_frame)
        log.info("detection windows (K=%d, Δ=%d): %s", hp.k, hp.delta,
                 ", ".join(f"{s} {len(d)} from {len(self.split[s])} clips" for s, d in self.datasets.items()))

    # -------------------------------------------------------------------------------------------- access
    def clip_frames(self, clip_id: str, size: Sequence[int] | None = None) -> ClipFrames:
        """Decoded frames of a clip (at ``size``, default its own)."""
        return InteractionVideos(self.videos.root, tuple(size) if size else None, None, skip_bad=True).frames(clip_id)

    def objects(self, clip_id: str) -> dict[int, list[dict]]:
        """The clip's ``objects/<clip_id>.csv`` (training frames only: it teaches an object detector its looks)."""
        path = self.videos.root / "objects" / f"{clip_id}.csv"
        if not path.is_file():
            raise UserError(f"{path}: no object boxes; the hand-crafted baseline learns the objects' looks from them")
        return vd.read_objects(path)

    def _loader(self, split: str, shuffle: bool) -> DataLoader:
        return DataLoader(self.datasets[split], batch_size=self.hparams.batch_size, shuffle=shuffle,
                          num_workers=self.hparams.num_workers, collate_fn=collate_logs,
                          persistent_workers=self.hparams.num_workers > 0)


__all__ = ["BOX_DIM", "DetectionLogs", "DetectionWindowDataModule", "DetectionWindows", "collate_logs",
           "decode_frame", "encode_frame", "ensure_detection_logs", "native_size"]
