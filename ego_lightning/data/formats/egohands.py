"""EgoHands (Bambach et al., ICCV 2015) exactly as the official ``egohands_data.zip`` unpacks (SPEC §2.1).

Layout::

    ROOT/metadata.mat                                   struct array `video` (1, 48)
    ROOT/_LABELLED_SAMPLES/<video_id>/frame_%04d.jpg    the labelled frames (number = frame_num)
    ROOT/_LABELLED_SAMPLES/<video_id>/polygons.mat      `polygons` (1, 100), fields myleft ... yourright
    ALL_FRAMES/<video_id>/frame_%04d.jpg                optional: every frame (future annotations)

This module reads and writes that layout, converts polygons to boxes, applies the official MainSplit and lists
the labelled (or future-annotated) frames of a split (:class:`EgoHandsIndex`). The Dataset and DataModule are
in :mod:`ego_lightning.data.egohands`.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from ego_lightning.classes import EGOHANDS_FIELDS, HAND_CLASSES
from ego_lightning.data.errors import BadItems, DataFormatError
from ego_lightning.utils.io import atomic_path

log = logging.getLogger(__name__)

VIDEO_FIELDS = (
    "video_id",
    "partner_video_id",
    "ego_viewer_id",
    "partner_id",
    "location_id",
    "activity_id",
    "labelled_frames",
)
FRAME_FIELDS = ("frame_num",) + EGOHANDS_FIELDS
LABELLED_DIR = "_LABELLED_SAMPLES"
FRAME_NAME = "frame_{:04d}.jpg"

# "MainSplit" of the dataset's getMetaBy.m: 1-based positions in metadata.mat order.
MAIN_SPLIT_TEST = (1, 11, 13, 20, 31, 34, 38, 44)
MAIN_SPLIT_VAL = (7, 14, 28, 47)
MIN_BOX_SIDE = 1.0  # pixels; smaller boxes (after clipping) are dropped with a warning


@dataclass
class LabelledFrame:
    frame_num: int  # original video frame index, 1-based
    boxes: np.ndarray  # (N, 4) float32 xyxy, 0-based pixels of the image, clipped
    labels: np.ndarray  # (N,) int64 in 1..4 (label i+1 = HAND_CLASSES[i])
    polygons: dict[str, np.ndarray] = field(default_factory=dict)  # class -> (M, 2) 0-based (x, y)


@dataclass
class VideoRecord:
    video_id: str
    partner_video_id: str
    ego_viewer_id: str
    partner_id: str
    location_id: str
    activity_id: str
    frames: list[LabelledFrame]
    image_size: tuple[int, int] | None = None  # (W, H), read from the first frame when images are checked


# ----------------------------------------------------------------------------------------------------- reading
def _as_str(value: np.ndarray | str, path: Path, fld: str) -> str:
    arr = np.asarray(value)
    if arr.dtype.kind in "US":
        return str(arr.reshape(-1)[0]) if arr.size else ""
    raise DataFormatError(path, f"expected a string, got {arr.dtype} array of shape {arr.shape}", fld)


def polygon_to_box(poly: np.ndarray, image_size: tuple[int, int] | None) -> np.ndarray | None:
    """Min/max extents of a 0-based (M, 2) polygon, clipped to ``image_size`` (W, H); None when degenerate."""
    x1, y1 = poly.min(axis=0)
    x2, y2 = poly.max(axis=0)
    if image_size is not None:
        w, h = image_size
        x1, x2 = np.clip([x1, x2], 0, w)
        y1, y2 = np.clip([y1, y2], 0, h)
    if x2 - x1 < MIN_BOX_SIDE or y2 - y1 < MIN_BOX_SIDE:
        return None
    return np.array([x1, y1, x2, y2], dtype=np.float32)


def _read_polygon(value, path: Path, fld: str) -> np.ndarray | None:
    arr = np.asarray(value, dtype=np.float64) if np.asarray(value).dtype != object else None
    if arr is None:
        raise DataFormatError(path, "polygon is not a numeric array", fld)
    if arr.size == 0:
        return None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise DataFormatError(path, f"polygon must be an N x 2 array of (x, y), got shape {arr.shape}", fld)
    if not np.all(np.isfinite(arr)):
        raise DataFormatError(path, "polygon holds NaN or inf", fld)
    return (arr - 1.0).astype(np.float32)  # MATLAB 1-based -> 0-based pixels


def load_metadata(root: str | Path) -> list[VideoRecord]:
    """Parse ``ROOT/metadata.mat`` into videos with their labelled frames (boxes not yet clipped to the image)."""
    root = Path(root)
    path = root / "metadata.mat"
    if not path.is_file():
        raise DataFormatError(path, "missing: an EgoHands folder must hold metadata.mat (SPEC §2.1)")
    try:
        mat = scipy.io.loadmat(str(path))
    except Exception as e:  # scipy raises several types for corrupt files
        raise DataFormatError(path, f"not a readable MATLAB file ({type(e).__name__}: {e})") from None
    if "video" not in mat:
        raise DataFormatError(path, "no struct array named 'video'", "video")
    video = mat["video"]
    names = video.dtype.names or ()
    missing = [f for f in VIDEO_FIELDS if f not in names]
    if missing:
        raise DataFormatError(path, f"struct lacks fields {missing} (has {list(names)})", "video")
    videos: list[VideoRecord] = []
    for i, v in enumerate(video.reshape(-1)):
        vid = _as_str(v["video_id"], path, f"video({i + 1}).video_id")
        lf = v["labelled_frames"]
        lf_names = lf.dtype.names or ()
        lf_missing = [f for f in FRAME_FIELDS if f not in lf_names]
        if lf_missing:
            raise DataFormatError(path, f"labelled_frames lacks fields {lf_missing}", f"video({i + 1}).labelled_frames")
        frames = []
        for j, fr in enumerate(lf.reshape(-1)):
            where = f"video({i + 1}).labelled_frames({j + 1})"
            fn = np.asarray(fr["frame_num"]).reshape(-1)
            if fn.size != 1 or not np.isfinite(fn[0]):
                raise DataFormatError(path, "frame_num must be one number", f"{where}.frame_num")
            polys = {}
            for cls, fld in zip(HAND_CLASSES, EGOHANDS_FIELDS):
                p = _read_polygon(fr[fld], path, f"{where}.{fld}")
                if p is not None:
                    polys[cls] = p
            frames.append(LabelledFrame(int(fn[0]), np.zeros((0, 4), np.float32), np.zeros(0, np.int64), polys))
        videos.append(
            VideoRecord(
                video_id=vid,
                partner_video_id=_as_str(v["partner_video_id"], path, f"video({i + 1}).partner_video_id"),
                ego_viewer_id=_as_str(v["ego_viewer_id"], path, f"video({i + 1}).ego_viewer_id"),
                partner_id=_as_str(v["partner_id"], path, f"video({i + 1}).partner_id"),
                location_id=_as_str(v["location_id"], path, f"video({i + 1}).location_id"),
                activity_id=_as_str(v["activity_id"], path, f"video({i + 1}).activity_id"),
                frames=frames,
            )
        )
    if not videos:
        raise DataFormatError(path, "the 'video' struct array is empty", "video")
    return videos


def frame_path(root: Path, video_id: str, frame_num: int) -> Path:
    return root / LABELLED_DIR / video_id / FRAME_NAME.format(frame_num)


def image_size_of(path: Path) -> tuple[int, int]:
    """(W, H) of an image file; DataFormatError when it does not decode."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DataFormatError(path, "image does not decode")
    return int(img.shape[1]), int(img.shape[0])


def resolve_boxes(videos: list[VideoRecord], root: Path, bad: BadItems) -> tuple[list[VideoRecord], dict]:
    """Check every listed frame exists, read each video's image size, and turn polygons into clipped boxes.

    Returns the videos (bad frames removed when skipping) and a report of problems for ``stats``.
    """
    report = {"missing_frames": [], "unreadable": [], "dropped_boxes": 0}
    out = []
    for v in videos:
        kept = []
        for fr in v.frames:
            p = frame_path(root, v.video_id, fr.frame_num)
            if not p.is_file():
                report["missing_frames"].append(str(p))
                bad.add(DataFormatError(p, f"frame listed in metadata.mat (video {v.video_id}) is missing on disk"))
                continue
            if v.image_size is None:
                try:
                    v.image_size = image_size_of(p)
                except DataFormatError as e:
                    report["unreadable"].append(str(p))
                    bad.add(e)
                    continue
            boxes, labels = [], []
            for cls, poly in fr.polygons.items():
                box = polygon_to_box(poly, v.image_size)
                if box is None:
                    report["dropped_boxes"] += 1
                    log.warning("%s: %s polygon is degenerate or outside the image; dropped", p, cls)
                    continue
                boxes.append(box)
                labels.append(HAND_CLASSES.index(cls) + 1)
            fr.boxes = np.stack(boxes) if boxes else np.zeros((0, 4), np.float32)
            fr.labels = np.asarray(labels, dtype=np.int64)
            kept.append(fr)
        v.frames = kept
        out.append(v)
    return out, report


def split_videos(num_videos: int, seed: int) -> dict[str, list[int]]:
    """0-based video positions of the train/val/test split.

    48 videos: the official MainSplit. Any other count: a seeded split in MainSplit's proportions (8/4/36).
    """
    if num_videos == 48:
        test = [i - 1 for i in MAIN_SPLIT_TEST]
        val = [i - 1 for i in MAIN_SPLIT_VAL]
    else:
        rng = np.random.default_rng(seed)
        perm = rng.permutation(num_videos).tolist()
        n_test = max(1, round(num_videos * 8 / 48)) if num_videos >= 3 else 0
        n_val = max(1, round(num_videos * 4 / 48)) if num_videos >= 3 else 0
        test, val = sorted(perm[:n_test]), sorted(perm[n_test : n_test + n_val])
        log.info("%d EgoHands videos (not 48): seeded split (seed %d), %d test / %d val",
                 num_videos, seed, n_test, n_val)
    rest = [i for i in range(num_videos) if i not in set(test) | set(val)]
    return {"train": rest, "val": val, "test": test}


# ----------------------------------------------------------------------------------------------------- writing
def _poly_cell(poly: np.ndarray | None) -> np.ndarray:
    if poly is None or len(poly) == 0:
        return np.zeros((0, 0))
    return np.asarray(poly, dtype=np.float64) + 1.0  # 0-based -> MATLAB 1-based


def write_metadata(path: Path, videos: Sequence[dict]) -> None:
    """Write ``metadata.mat`` in the official layout.

    ``videos``: dicts with the six id fields and ``frames``: a list of ``(frame_num, {class: (M, 2) 0-based poly})``.
    """
    vdtype = [(f, object) for f in VIDEO_FIELDS]
    fdtype = [(f, object) for f in FRAME_FIELDS]
    varr = np.zeros((1, len(videos)), dtype=vdtype)
    for i, v in enumerate(videos):
        for f in VIDEO_FIELDS[:-1]:
            varr[0, i][f] = v[f]
        farr = np.zeros((1, len(v["frames"])), dtype=fdtype)
        for j, (num, polys) in enumerate(v["frames"]):
            farr[0, j]["frame_num"] = np.array([[float(num)]])
            for cls, fld in zip(HAND_CLASSES, EGOHANDS_FIELDS):
                farr[0, j][fld] = _poly_cell(polys.get(cls))
        varr[0, i]["labelled_frames"] = farr
    with atomic_path(path) as tmp:
        scipy.io.savemat(str(tmp), {"video": varr}, do_compression=True)


def write_polygons(path: Path, frames: Sequence[tuple[int, dict]]) -> None:
    """Write a video folder's ``polygons.mat`` (variable ``polygons`` (1, N), fields myleft ... yourright)."""
    parr = np.zeros((1, len(frames)), dtype=[(f, object) for f in EGOHANDS_FIELDS])
    for j, (_, polys) in enumerate(frames):
        for cls, fld in zip(HAND_CLASSES, EGOHANDS_FIELDS):
            parr[0, j][fld] = _poly_cell(polys.get(cls))
    with atomic_path(path) as tmp:
        scipy.io.savemat(str(tmp), {"polygons": parr}, do_compression=True)


# ----------------------------------------------------------------------------------------------------- images
def read_rgb(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB; DataFormatError naming the file when it does not decode."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise DataFormatError(path, "image does not decode")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def resize_with_boxes(img: np.ndarray, boxes: np.ndarray, size: tuple[int, int] | None):
    """Resize (H, W, 3) ``img`` to ``size`` (W, H) and scale xyxy ``boxes`` (N, 4) with it.

    Any input size and aspect is accepted and resized (no letterboxing: the network input has the configured
    aspect, boxes follow). Grayscale or 4-channel images are converted to 3 channels by OpenCV on read.
    """
    if size is None or (img.shape[1], img.shape[0]) == tuple(size):
        return img, boxes
    w0, h0 = img.shape[1], img.shape[0]
    w, h = size
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if w < w0 else cv2.INTER_LINEAR)
    scale = np.array([w / w0, h / h0, w / w0, h / h0], dtype=np.float32)
    return img, boxes * scale


# ----------------------------------------------------------------------------------------------------- index
@dataclass
class FrameItem:
    """One sample: the image to read and the labels it carries (``boxes`` (N, 4) xyxy pixels of that image,
    ``labels`` (N,) in 1..4). For a future annotation the image is frame f-Δ and the labels are frame f's."""

    video_id: str
    frame_num: int
    image_path: Path
    boxes: np.ndarray
    labels: np.ndarray


class EgoHandsIndex:
    """A parsed and checked EgoHands folder: videos, split, and frame items for any split."""

    def __init__(
        self,
        root: str | Path,
        all_frames_dir: str | Path | None = None,
        skip_bad: bool = False,
        split_seed: int = 0,
    ):
        self.root = Path(root)
        self.all_frames_dir = Path(all_frames_dir) if all_frames_dir else None
        bad = BadItems(skip_bad, "EgoHands frames")
        self.videos, self.report = resolve_boxes(load_metadata(self.root), self.root, bad)
        bad.report()
        self.split = split_videos(len(self.videos), split_seed)

    def items(self, split: str, future_offset: int = 0) -> list[FrameItem]:
        """The frames of ``split``; with ``future_offset`` = Δ > 0 the image of frame f-Δ from ``all_frames_dir``
        paired with the labels of labelled frame f (the paper's "future annotations")."""
        out = []
        for vi in self.split[split]:
            v = self.videos[vi]
            for fr in v.frames:
                if future_offset:
                    if self.all_frames_dir is None:
                        raise ValueError("future annotations need all_frames_dir (the all-frames folder)")
                    src = fr.frame_num - future_offset
                    if src < 1:
                        continue
                    path = self.all_frames_dir / v.video_id / FRAME_NAME.format(src)
                    if not path.is_file():
                        raise DataFormatError(path, f"all-frames image for frame {fr.frame_num} - {future_offset} "
                                                    "is missing")
                else:
                    path = frame_path(self.root, v.video_id, fr.frame_num)
                out.append(FrameItem(v.video_id, fr.frame_num, path, fr.boxes, fr.labels))
        return out
