"""SPEC §8's ``predictions/test.jsonl``: the exact boxes the metrics counted, one line per test frame.

Line format: ``{"clip_id", "frame" (t), "target_frame" (t+Δ), "image_size": [w, h],
"method": [{"hand", "box": [x1, y1, x2, y2], "score"}, …], "no_motion": [same]}``, boxes in pixels of the
clip's frames, after the score threshold and the one-box-per-class rule. Ground truth is not stored; pass it to
:func:`recompute_metrics` to get the metrics back.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from ego_lightning.classes import HAND_CLASSES
from ego_lightning.evaluation.metrics import FrameRecord, evaluate
from ego_lightning.utils.io import atomic_path

PREDICTION_KEYS: tuple[str, ...] = ("method", "no_motion")

GtLoader = Callable[[str, int], list] | Mapping
"""``gt_loader(clip_id, frame) -> list of {"hand", "box"}`` or a mapping ``{(clip_id, frame): [...]}``."""


def _box_list(items: Sequence[dict]) -> list[dict]:
    return [{"hand": d["hand"], "box": [float(v) for v in d["box"]], "score": float(d["score"])} for d in items]


def prediction_lines(method: Sequence[FrameRecord], no_motion: Sequence[FrameRecord] | None = None) -> list[dict]:
    """One JSON-ready dict per frame of ``method``; ``no_motion`` (same frames, any order) fills ``no_motion``.

    Raises ValueError when a ``no_motion`` record is missing for a method frame or the two disagree on
    target frame / image size.
    """
    nm = {}
    if no_motion is not None:
        nm = {(r.clip_id, int(r.frame)): r for r in no_motion}
    lines = []
    for r in method:
        key = (r.clip_id, int(r.frame))
        line = {
            "clip_id": str(r.clip_id),
            "frame": int(r.frame),
            "target_frame": int(r.target_frame),
            "image_size": [int(r.image_size[0]), int(r.image_size[1])],
            "method": _box_list(r.pred),
            "no_motion": [],
        }
        if no_motion is not None:
            if key not in nm:
                raise ValueError(f"prediction_lines: no no_motion record for clip {r.clip_id!r} frame {r.frame}")
            o = nm[key]
            if int(o.target_frame) != int(r.target_frame) or tuple(o.image_size) != tuple(r.image_size):
                raise ValueError(f"prediction_lines: no_motion record for clip {r.clip_id!r} frame {r.frame} "
                                 "has a different target_frame or image_size")
            line["no_motion"] = _box_list(o.pred)
        lines.append(line)
    return lines


def write_predictions(
    path: str | os.PathLike, method: Sequence[FrameRecord], no_motion: Sequence[FrameRecord] | None = None
) -> Path:
    """Write ``predictions/test.jsonl`` atomically (see :func:`prediction_lines`); returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        f.writelines(json.dumps(line, allow_nan=False) + "\n" for line in prediction_lines(method, no_motion))
    return path


def _validate_line(d: object, where: str) -> dict:
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a JSON object")
    for k in ("clip_id", "frame", "target_frame", "image_size", *PREDICTION_KEYS):
        if k not in d:
            raise ValueError(f"{where}: missing field {k!r}")
    size = d["image_size"]
    if not (isinstance(size, list) and len(size) == 2 and all(isinstance(v, int) and v > 0 for v in size)):
        raise ValueError(f"{where}: field 'image_size' must be [w, h] positive ints, got {size!r}")
    for k in PREDICTION_KEYS:
        if not isinstance(d[k], list):
            raise ValueError(f"{where}: field {k!r} must be a list")
        for i, b in enumerate(d[k]):
            if not isinstance(b, dict) or set(b) != {"hand", "box", "score"}:
                raise ValueError(f"{where}: {k}[{i}] must be {{'hand', 'box', 'score'}}, got {b!r}")
            if b["hand"] not in HAND_CLASSES:
                raise ValueError(f"{where}: {k}[{i}].hand {b['hand']!r} is not one of {HAND_CLASSES}")
            if not (isinstance(b["box"], list) and len(b["box"]) == 4):
                raise ValueError(f"{where}: {k}[{i}].box must be [x1, y1, x2, y2], got {b['box']!r}")
    return d


def read_predictions(path: str | os.PathLike) -> list[dict]:
    """Read and validate a predictions jsonl; errors name the file, line and field."""
    path = Path(path)
    out = []
    with open(path) as f:
        for n, text in enumerate(f, start=1):
            if not text.strip():
                continue
            where = f"{path}:{n}"
            try:
                d = json.loads(text)
            except json.JSONDecodeError as e:
                raise ValueError(f"{where}: not valid JSON ({e})") from e
            out.append(_validate_line(d, where))
    return out


def _gt_of(gt_loader: GtLoader, clip_id: str, frame: int) -> list:
    if isinstance(gt_loader, Mapping):
        if (clip_id, frame) not in gt_loader:
            raise KeyError(f"no ground truth for clip {clip_id!r} frame {frame}")
        return list(gt_loader[(clip_id, frame)])
    return list(gt_loader(clip_id, frame))


def records_from_lines(lines: Sequence[dict], gt_loader: GtLoader, key: str = "method") -> list[FrameRecord]:
    """:class:`FrameRecord` per line with ``pred = line[key]`` and ``gt`` of the line's ``target_frame``."""
    if key not in PREDICTION_KEYS:
        raise ValueError(f"records_from_lines: key must be one of {PREDICTION_KEYS}, got {key!r}")
    return [
        FrameRecord(
            clip_id=d["clip_id"],
            frame=int(d["frame"]),
            target_frame=int(d["target_frame"]),
            image_size=(int(d["image_size"][0]), int(d["image_size"][1])),
            pred=list(d[key]),
            gt=_gt_of(gt_loader, d["clip_id"], int(d["target_frame"])),
        )
        for d in lines
    ]


def recompute_metrics(path: str | os.PathLike, gt_loader: GtLoader, iou_threshold: float = 0.5) -> dict:
    """Recompute the metrics from a predictions jsonl: ``{"method": evaluate(...), "no_motion": evaluate(...)}``.

    ``gt_loader(clip_id, frame)`` (or a mapping keyed ``(clip_id, frame)``) gives the ground-truth box dicts of
    a frame in pixels of that clip's frames; it is asked for each line's ``target_frame``.
    """
    lines = read_predictions(path)
    return {k: evaluate(records_from_lines(lines, gt_loader, k), iou_threshold) for k in PREDICTION_KEYS}
