"""Unlabelled first-person interaction videos (SPEC §2.2): index, boxes, clip decoding, window indices.

Layout::

    ROOT/index.csv                     clip_id,task,fps,num_frames
    ROOT/clips/<clip_id>.mp4           any codec OpenCV decodes, or
    ROOT/clips/<clip_id>/frame_%06d.jpg  a frame folder counting from frame_000000.jpg
    ROOT/boxes/<clip_id>.csv           optional, evaluation only: frame,hand,x1,y1,x2,y2
    ROOT/objects/<clip_id>.csv         optional, probes and evaluation only: frame,object_id,kind,x1,y1,x2,y2

A window for frame t holds frames t-K+1 ... t (oldest first) and the target frame t+Δ (SPEC §1). The authors'
later code counts Δ from the window's first frame: ``delta_from="window_start"`` selects that reading.
The Dataset and DataModule are in :mod:`ego_lightning.data.videos`.
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ego_lightning.classes import HAND_CLASSES, TASKS
from ego_lightning.data.errors import BadItems, DataFormatError
from ego_lightning.utils.io import atomic_path, atomic_write_json

log = logging.getLogger(__name__)

INDEX_COLUMNS = ("clip_id", "task", "fps", "num_frames")
BOX_COLUMNS = ("frame", "hand", "x1", "y1", "x2", "y2")
OBJECT_COLUMNS = ("frame", "object_id", "kind", "x1", "y1", "x2", "y2")
DETECTION_COLUMNS = ("frame", "hand", "x1", "y1", "x2", "y2", "score")
CLIP_FRAME_NAME = "frame_{:06d}.jpg"


@dataclass
class ClipInfo:
    clip_id: str
    task: str
    fps: float
    num_frames: int


# ----------------------------------------------------------------------------------------------------- index / boxes
def _checked_reader(f, path: Path, columns: Sequence[str]) -> csv.DictReader:
    """A ``csv.DictReader`` over ``f`` whose header holds every one of ``columns`` (else a DataFormatError)."""
    reader = csv.DictReader(f)
    cols = reader.fieldnames or []
    missing = [c for c in columns if c not in cols]
    if missing:
        raise DataFormatError(path, f"missing columns {missing} (has {cols})", ",".join(missing))
    return reader


def read_index(root: str | Path) -> list[ClipInfo]:
    path = Path(root) / "index.csv"
    if not path.is_file():
        raise DataFormatError(path, "missing: an interaction-video folder must hold index.csv (SPEC §2.2)")
    with open(path, newline="") as f:
        reader = _checked_reader(f, path, INDEX_COLUMNS)
        clips = []
        for row_no, row in enumerate(reader, start=2):
            try:
                fps, n = float(row["fps"]), int(row["num_frames"])
            except (TypeError, ValueError):
                raise DataFormatError(path, f"fps/num_frames not numbers: {row}", f"row {row_no}") from None
            if not np.isfinite(fps) or fps <= 0 or n < 0:
                raise DataFormatError(path, f"fps must be > 0 and num_frames >= 0: {row}", f"row {row_no}")
            if row["task"] not in TASKS:
                log.warning("%s row %d: task %r is not one of %s", path, row_no, row["task"], TASKS)
            clips.append(ClipInfo(row["clip_id"], row["task"], fps, n))
    if len({c.clip_id for c in clips}) != len(clips):
        raise DataFormatError(path, "clip_id values are not unique", "clip_id")
    return clips


def write_index(root: Path, clips: Sequence[ClipInfo]) -> None:
    with atomic_path(root / "index.csv") as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(INDEX_COLUMNS)
        for c in clips:
            w.writerow([c.clip_id, c.task, f"{c.fps:g}", c.num_frames])


VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")


def _task_of(name: str, pattern, task: str | None, where: Path) -> str:
    import re

    if pattern is not None:
        m = re.search(pattern, name)
        if not m:
            raise DataFormatError(where, f"--task-from {pattern!r} does not match the file name {name!r}")
        got = m.group(1) if m.groups() else m.group(0)
    elif task is not None:
        got = task
    else:
        found = [t for t in TASKS if t in name]
        if len(found) != 1:
            raise DataFormatError(where, f"no task in the name {name!r}: give --task-from REGEX (its first group, "
                                         f"or the match, one of {TASKS}) or --task")
        got = found[0]
    if got not in TASKS:
        raise DataFormatError(where, f"task {got!r} (from the name {name!r}) is not one of {TASKS}", "task")
    return got


def scan_clips(root: str | Path, task_from: str | None = None, task: str | None = None,
               folder_fps: float = 30.0) -> list[ClipInfo]:
    """The :class:`ClipInfo` of every clip under ``ROOT/clips/``: videos (fps from the file, frames counted by
    decoding, so the count is what the loader will read) and frame folders (``frame_%06d.jpg`` from 0, their fps
    ``folder_fps``). The task comes from each name: ``task_from``'s first group (or its match), else ``task``, else
    the one task name the file name holds. Files that do not decode raise the loader's errors."""
    root = Path(root).expanduser()
    clips_dir = root / "clips"
    if not clips_dir.is_dir():
        loose = [p.name for p in root.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES] if root.is_dir() else []
        hint = f" ({len(loose)} videos lie in {root} itself: move them there)" if loose else ""
        raise DataFormatError(clips_dir, "missing: the clips go in ROOT/clips/ as <clip_id>.mp4 or "
                                         f"<clip_id>/frame_%06d.jpg (SPEC §2.2){hint}")
    out = []
    for p in sorted(clips_dir.iterdir()):
        if p.is_dir():
            n = 0
            while (p / CLIP_FRAME_NAME.format(n)).is_file():
                n += 1
            if n == 0:
                raise DataFormatError(p / CLIP_FRAME_NAME.format(0), "a frame folder must count from "
                                                                     "frame_000000.jpg (SPEC §2.2)")
            if cv2.imread(str(p / CLIP_FRAME_NAME.format(0)), cv2.IMREAD_COLOR) is None:
                raise DataFormatError(p / CLIP_FRAME_NAME.format(0), "frame missing or does not decode")
            out.append(ClipInfo(p.name, _task_of(p.name, task_from, task, p), float(folder_fps), n))
        elif p.suffix.lower() in VIDEO_SUFFIXES:
            cap = cv2.VideoCapture(str(p))
            if not cap.isOpened():
                raise DataFormatError(p, "video does not open with OpenCV (unknown codec or corrupt file)")
            fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
            n = 0
            while cap.grab():
                n += 1
            cap.release()
            if n == 0:
                raise DataFormatError(p, "video decodes to zero frames")
            if not fps > 0:
                raise DataFormatError(p, "the video gives no frame rate", "fps")
            out.append(ClipInfo(p.stem, _task_of(p.name, task_from, task, p), fps, n))
    if not out:
        raise DataFormatError(clips_dir, f"no videos ({', '.join(VIDEO_SUFFIXES)}) or frame folders")
    ids = [c.clip_id for c in out]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise DataFormatError(clips_dir, f"two clips share an id (file name without its suffix): {dup}", "clip_id")
    return out


def _box_row(row: dict, path: Path, row_no: int, ints: Sequence[str]) -> tuple[list[float], list[int]]:
    """The ``x1, y1, x2, y2`` floats and the ``ints`` columns of one CSV row, or a DataFormatError naming the row."""
    try:
        box = [float(row[k]) for k in ("x1", "y1", "x2", "y2")]
        whole = [int(row[k]) for k in ints]
    except (TypeError, ValueError):
        raise DataFormatError(path, f"non-numeric value: {row}", f"row {row_no}") from None
    if not all(np.isfinite(box)):
        raise DataFormatError(path, "NaN/inf coordinate", f"row {row_no}")
    return box, whole


def _read_hand_rows(path: str | Path, columns: Sequence[str], extra=None) -> dict[int, list[dict]]:
    """{frame: [{"hand", "box", **extra(row, row_no)}]} of a CSV with ``columns`` (a hand class, a frame, a box)."""
    path = Path(path)
    out: dict[int, list[dict]] = {}
    with open(path, newline="") as f:
        reader = _checked_reader(f, path, columns)
        for row_no, row in enumerate(reader, start=2):
            if row["hand"] not in HAND_CLASSES:
                raise DataFormatError(path, f"hand {row['hand']!r} is not one of {HAND_CLASSES}", f"row {row_no}")
            box, (frame,) = _box_row(row, path, row_no, ("frame",))
            out.setdefault(frame, []).append({"hand": row["hand"], "box": box,
                                              **(extra(row, row_no) if extra else {})})
    return out


def read_boxes(path: str | Path) -> dict[int, list[dict]]:
    """``boxes/<clip_id>.csv`` -> {frame: [{"hand", "box": [x1, y1, x2, y2]}]}."""
    return _read_hand_rows(path, BOX_COLUMNS)


def _write_box_rows(path: Path, columns: Sequence[str], per_frame: dict[int, list[dict]], fields: Sequence[str],
                    tail=()):
    """Write ``columns`` atomically: per frame and item, the frame, the item's ``fields``, its box (2 decimals) and
    its ``tail`` fields (``(key, format)`` pairs)."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for frame in sorted(per_frame):
            for item in per_frame[frame]:
                w.writerow([frame, *(item[k] for k in fields), *(f"{v:.2f}" for v in item["box"]),
                            *(format(item[k], fmt) for k, fmt in tail)])


def write_boxes(path: Path, per_frame: dict[int, list[dict]]) -> None:
    _write_box_rows(path, BOX_COLUMNS, per_frame, ("hand",))


def read_detections(path: str | Path) -> dict[int, list[dict]]:
    """A detection log (the hand network run on every frame of a clip, as the paper logged its hands for the
    hands-only baseline): ``frame,hand,x1,y1,x2,y2,score`` -> {frame: [{"hand", "box", "score"}]}."""
    def score_of(row: dict, row_no: int) -> dict:
        try:
            score = float(row["score"])
        except (TypeError, ValueError):
            raise DataFormatError(path, f"non-numeric score {row['score']!r}", f"row {row_no}") from None
        if not 0.0 <= score <= 1.0:
            raise DataFormatError(path, f"score {score} outside [0, 1]", f"row {row_no}")
        return {"score": score}

    return _read_hand_rows(path, DETECTION_COLUMNS, score_of)


def write_detections(path: Path, per_frame: dict[int, list[dict]]) -> None:
    """Write a detection log atomically (boxes to 2 decimals, scores to 5)."""
    _write_box_rows(path, DETECTION_COLUMNS, per_frame, ("hand",), tail=(("score", ".5f"),))


def read_objects(path: str | Path) -> dict[int, list[dict]]:
    """``objects/<clip_id>.csv`` -> {frame: [{"object_id": int, "kind": str, "box": [x1, y1, x2, y2]}]}."""
    path = Path(path)
    out: dict[int, list[dict]] = {}
    with open(path, newline="") as f:
        reader = _checked_reader(f, path, OBJECT_COLUMNS)
        for row_no, row in enumerate(reader, start=2):
            box, (frame, oid) = _box_row(row, path, row_no, ("frame", "object_id"))
            if not row["kind"]:
                raise DataFormatError(path, "empty kind", f"row {row_no}")
            out.setdefault(frame, []).append({"object_id": oid, "kind": row["kind"], "box": box})
    return out


def write_objects(path: Path, per_frame: dict[int, list[dict]]) -> None:
    _write_box_rows(path, OBJECT_COLUMNS, per_frame, ("object_id", "kind"))


# ----------------------------------------------------------------------------------------------------- decoding
def clip_source(root: Path, clip_id: str) -> Path:
    """The clip's mp4 (or any file ``clips/<clip_id>.*``) or its frame folder."""
    folder = root / "clips" / clip_id
    if folder.is_dir():
        return folder
    for ext in (".mp4", ".avi", ".mov", ".mkv", ".webm"):
        p = root / "clips" / f"{clip_id}{ext}"
        if p.is_file():
            return p
    raise DataFormatError(root / "clips" / f"{clip_id}.mp4",
                          "clip listed in index.csv has no video file or frame folder")


class ClipFrames:
    """Random access to one clip's frames as (H, W, 3) uint8 RGB at ``size`` (W, H).

    A frame folder is read frame by frame on demand. A video file is decoded once, sequentially, frame by frame, into a
    raw uint8 cache under ``cache_dir`` (written atomically, completed by a JSON sidecar) and then memory-mapped, so a
    dataset over many long clips never holds every frame in memory; the OS pages in what a window needs.
    """

    def __init__(self, source: Path, size: tuple[int, int] | None, cache_dir: Path | None,
                 num_frames: int | None = None):
        self.source = Path(source)
        self.size = tuple(size) if size is not None else None
        self.cache_dir = Path(cache_dir) if cache_dir else None
        self._frames: np.ndarray | None = None
        if self.source.is_dir():
            self.num_frames = num_frames if num_frames is not None else len(list(self.source.glob("frame_*.jpg")))
        else:
            self.num_frames = num_frames if num_frames is not None else self._probe_count()

    def _probe_count(self) -> int:
        cap = cv2.VideoCapture(str(self.source))
        if not cap.isOpened():
            raise DataFormatError(self.source, "video does not open with OpenCV (unknown codec or corrupt file)")
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        cap.release()
        return n

    def _resize(self, img: np.ndarray) -> np.ndarray:
        if self.size is None or (img.shape[1], img.shape[0]) == self.size:
            return img
        return cv2.resize(img, self.size, interpolation=cv2.INTER_AREA)

    def _cache_path(self) -> Path:
        st = self.source.stat()
        key = f"{self.source.resolve()}|{st.st_size}|{st.st_mtime_ns}|{self.size}"
        return self.cache_dir / f"{self.source.stem}-{hashlib.sha1(key.encode()).hexdigest()[:12]}.u8"

    def _open(self) -> cv2.VideoCapture:
        cap = cv2.VideoCapture(str(self.source))
        if not cap.isOpened():
            raise DataFormatError(self.source, "video does not open with OpenCV (unknown codec or corrupt file)")
        return cap

    def iter_decode(self):
        """Yield every frame of a video file in order, as (H, W, 3) uint8 RGB at ``size``."""
        cap = self._open()
        try:
            while True:
                ok, bgr = cap.read()
                if not ok:
                    break
                yield self._resize(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        finally:
            cap.release()

    def decode_all(self) -> np.ndarray:
        """(T, H, W, 3) uint8, all frames of a video file (in memory: for small clips and tests)."""
        frames = list(self.iter_decode())
        if not frames:
            raise DataFormatError(self.source, "video decodes to zero frames")
        return np.stack(frames)

    def _decode_to_cache(self, path: Path) -> tuple[int, int, int, int]:
        """Stream the decoded frames into a raw uint8 file, one frame at a time (never the whole clip in
        memory); the shape goes to a JSON sidecar written last, which marks the cache complete."""
        n, shape = 0, None
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            for img in self.iter_decode():
                if shape is None:
                    shape = img.shape
                f.write(np.ascontiguousarray(img).tobytes())
                n += 1
            f.flush()
        if n == 0:
            path.unlink(missing_ok=True)
            raise DataFormatError(self.source, "video decodes to zero frames")
        atomic_write_json(path.with_suffix(".json"), {"shape": [n, *shape], "source": str(self.source)})
        return (n, *shape)

    def _video_frames(self) -> np.ndarray:
        if self._frames is None:
            if self.cache_dir is None:
                self._frames = self.decode_all()
            else:
                path = self._cache_path()
                meta = path.with_suffix(".json")
                if path.is_file() and meta.is_file():
                    shape = tuple(json.loads(meta.read_text())["shape"])
                else:
                    shape = self._decode_to_cache(path)
                self._frames = np.memmap(path, dtype=np.uint8, mode="r", shape=shape)
            if len(self._frames) < self.num_frames:
                raise DataFormatError(
                    self.source, f"decodes to {len(self._frames)} frames but index.csv says {self.num_frames}",
                    "num_frames"
                )
        return self._frames

    def __len__(self) -> int:
        return self.num_frames

    def __getitem__(self, t: int) -> np.ndarray:
        if not 0 <= t < self.num_frames:
            raise IndexError(f"{self.source}: frame {t} outside 0..{self.num_frames - 1}")
        if self.source.is_dir():
            p = self.source / CLIP_FRAME_NAME.format(t)
            img = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if img is None:
                raise DataFormatError(p, "frame missing or does not decode")
            return self._resize(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
        return np.array(self._video_frames()[t])  # a copy: memmap pages are read-only

    def release(self) -> None:
        self._frames = None


# ----------------------------------------------------------------------------------------------------- windows
def window_indices(
    num_frames: int, k: int, delta: int, stride: int = 1, delta_from: str = "window_end", first_frame: int = 0
) -> list[tuple[list[int], int]]:
    """All (input frames oldest first, target frame) pairs of a clip.

    ``delta_from="window_end"`` (the paper, default): inputs t-K+1 ... t, target t+Δ.
    ``delta_from="window_start"`` (the authors' Caffe code): inputs s ... s+K-1, target s+Δ.
    ``first_frame``: the newest input of the first window is at least this frame (and at least K-1, where the first
    full window ends), so runs of different K given the same ``first_frame`` >= K-1 have the same windows' targets:
    their scores are paired. An empty list when the clip is too short.
    """
    if k < 1 or delta < 0:
        raise ValueError(f"K must be >= 1 and delta >= 0 (got K={k}, delta={delta})")
    if first_frame < 0:
        raise ValueError(f"first_frame must be >= 0, got {first_frame}")
    if delta_from == "window_end":
        return [(list(range(t - k + 1, t + 1)), t + delta)
                for t in range(max(k - 1, first_frame), num_frames - delta, stride)]
    if delta_from == "window_start":
        last = max(k - 1, delta)
        return [(list(range(s, s + k)), s + delta)
                for s in range(max(0, first_frame - k + 1), num_frames - last, stride)]
    raise ValueError(f"delta_from must be 'window_end' or 'window_start', got {delta_from!r}")


def frames_needed(k: int, delta: int, delta_from: str = "window_end", first_frame: int = 0) -> int:
    """The fewest frames a clip needs for one window of :func:`window_indices` with these arguments."""
    if delta_from == "window_start":
        return max(0, first_frame - k + 1) + max(k - 1, delta) + 1
    return max(k - 1, first_frame) + delta + 1


def split_clips(clip_ids: Sequence[str], n_test: int, n_val: int, seed: int) -> dict[str, list[str]]:
    """Seeded split of clips: ``n_test`` test clips, then ``n_val`` validation clips drawn from the rest (SPEC §2.2)."""
    ids = sorted(clip_ids)
    if n_test + n_val >= len(ids):
        raise ValueError(f"{len(ids)} clips cannot give {n_test} test + {n_val} val clips and leave any for training")
    perm = np.random.default_rng(seed).permutation(len(ids))
    test = sorted(ids[i] for i in perm[:n_test])
    val = sorted(ids[i] for i in perm[n_test : n_test + n_val])
    train = sorted(ids[i] for i in perm[n_test + n_val :])
    return {"train": train, "val": val, "test": test}


class InteractionVideos:
    """A checked interaction-video folder: its clips, their frame sources and (optional) boxes."""

    def __init__(self, root: str | Path, image_size=None, cache_dir=None, skip_bad: bool = False):
        self.root = Path(root)
        self.image_size = tuple(image_size) if image_size is not None else None
        self.cache_dir = Path(cache_dir) if cache_dir else None
        bad = BadItems(skip_bad, "interaction clips")
        self.clips: dict[str, ClipInfo] = {}
        self.sources: dict[str, Path] = {}
        self.bad: list[str] = []
        for c in read_index(self.root):
            try:
                self.sources[c.clip_id] = clip_source(self.root, c.clip_id)
                self.clips[c.clip_id] = c
            except DataFormatError as e:
                self.bad.append(c.clip_id)
                bad.add(e)
        bad.report()

    def frames(self, clip_id: str) -> ClipFrames:
        return ClipFrames(self.sources[clip_id], self.image_size, self.cache_dir, self.clips[clip_id].num_frames)

    def boxes(self, clip_id: str) -> dict[int, list[dict]] | None:
        p = self.root / "boxes" / f"{clip_id}.csv"
        return read_boxes(p) if p.is_file() else None

    def usable(self, clip_ids: Sequence[str], k: int, delta: int, delta_from: str = "window_end",
               first_frame: int = 0) -> tuple[list[str], list[str]]:
        """(clips with a window, clips too short: under :func:`frames_needed`) — short clips are skipped, not errors
        (SPEC)."""
        need = frames_needed(k, delta, delta_from, first_frame)
        ok = [c for c in clip_ids if self.clips[c].num_frames >= need]
        short = [c for c in clip_ids if self.clips[c].num_frames < need]
        return ok, short
