"""h's post-processing in numpy: SSD box decoding, per-class top-k, non-maximum suppression (no torch).

The same steps, in the same order and with the same constants, as torchvision's
``SSD.postprocess_detections`` that :meth:`ego_lightning.models.hand_net.HandNet.h` runs:

    cls_logits [A, 1 + C], bbox_regression [A, 4], default boxes [A, 4] xyxy
      → softmax → decode (weights 10, 10, 5, 5; log-size clamp log(1000/16)) → clip to the image
      → per class: score > score_thresh, top ``topk_candidates`` → per-class NMS at ``nms_thresh``
      → the ``detections_per_img`` best, by score.

Boxes: xyxy pixels of the plane the default boxes were made for. Labels: 1..C (0 is background).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

BBOX_XFORM_CLIP = math.log(1000.0 / 16)


@dataclass(frozen=True)
class PostProcess:
    """The detector's post-processing settings (torchvision ``SSD`` arguments of the trained hand network)."""

    score_thresh: float = 0.01
    nms_thresh: float = 0.45
    topk_candidates: int = 400
    detections_per_img: int = 200
    weights: tuple[float, float, float, float] = (10.0, 10.0, 5.0, 5.0)


def softmax(logits: np.ndarray) -> np.ndarray:
    z = logits - logits.max(-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(-1, keepdims=True)


def decode(rel_codes: np.ndarray, anchors: np.ndarray, weights=(10.0, 10.0, 5.0, 5.0)) -> np.ndarray:
    """``[A, 4]`` box regressions against ``[A, 4]`` default boxes (xyxy) → ``[A, 4]`` xyxy boxes."""
    rel = rel_codes.astype(np.float32, copy=False)
    a = anchors.astype(np.float32, copy=False)
    w, h = a[:, 2] - a[:, 0], a[:, 3] - a[:, 1]
    cx, cy = a[:, 0] + 0.5 * w, a[:, 1] + 0.5 * h
    wx, wy, ww, wh = (np.float32(v) for v in weights)
    dx, dy = rel[:, 0] / wx, rel[:, 1] / wy
    dw = np.minimum(rel[:, 2] / ww, np.float32(BBOX_XFORM_CLIP))
    dh = np.minimum(rel[:, 3] / wh, np.float32(BBOX_XFORM_CLIP))
    px, py = dx * w + cx, dy * h + cy
    half_w, half_h = np.float32(0.5) * (np.exp(dw) * w), np.float32(0.5) * (np.exp(dh) * h)
    return np.stack([px - half_w, py - half_h, px + half_w, py + half_h], axis=1)


def clip(boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    out = boxes.copy()
    out[:, 0::2] = out[:, 0::2].clip(0, width)
    out[:, 1::2] = out[:, 1::2].clip(0, height)
    return out


def _iou_matrix(boxes: np.ndarray) -> np.ndarray:
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    lt = np.maximum(boxes[:, None, :2], boxes[None, :, :2])
    rb = np.minimum(boxes[:, None, 2:], boxes[None, :, 2:])
    inter = (rb - lt).clip(0).prod(-1)
    return inter / (area[:, None] + area[None, :] - inter)


def nms(boxes: np.ndarray, scores: np.ndarray, iou_thresh: float) -> np.ndarray:
    """Greedy non-maximum suppression: indices kept, by decreasing score (a box is dropped when its IoU with a
    kept, higher-scoring box is above ``iou_thresh``), as ``torchvision.ops.nms``."""
    order = np.argsort(-scores, kind="stable")
    over = _iou_matrix(boxes[order]) > iou_thresh
    dropped = np.zeros(len(order), dtype=bool)
    keep = []
    for i in range(len(order)):
        if not dropped[i]:
            keep.append(i)
            dropped |= over[i]
    return order[np.asarray(keep, dtype=np.int64)]


def postprocess(cls_logits: np.ndarray, bbox_regression: np.ndarray, anchors: np.ndarray, image_size,
                settings: PostProcess = PostProcess()) -> dict[str, np.ndarray]:
    """One image's detections from h's raw outputs: ``{"boxes" [N, 4], "scores" [N], "labels" [N]}`` in pixels of
    ``image_size`` (W, H), the plane of ``anchors``."""
    scores = softmax(cls_logits.astype(np.float32, copy=False))
    boxes = clip(decode(bbox_regression, anchors, settings.weights), int(image_size[0]), int(image_size[1]))
    all_boxes, all_scores, all_labels = [], [], []
    for label in range(1, scores.shape[1]):
        s = scores[:, label]
        idx = np.flatnonzero(s > settings.score_thresh)
        top = idx[np.argsort(-s[idx], kind="stable")[: settings.topk_candidates]]
        all_boxes.append(boxes[top])
        all_scores.append(s[top])
        all_labels.append(np.full(len(top), label, dtype=np.int64))
    b, s, lab = np.concatenate(all_boxes), np.concatenate(all_scores), np.concatenate(all_labels)
    # per-class NMS (classes never suppress each other), then the best detections_per_img over all classes
    keep = np.concatenate([np.flatnonzero(lab == c)[nms(b[lab == c], s[lab == c], settings.nms_thresh)]
                           for c in np.unique(lab)]) if len(s) else np.zeros(0, dtype=np.int64)
    keep = keep[np.argsort(-s[keep], kind="stable")][: settings.detections_per_img]
    return {"boxes": b[keep].reshape(-1, 4), "scores": s[keep], "labels": lab[keep]}


def top_boxes(cls_logits: np.ndarray, bbox_regression: np.ndarray, anchors: np.ndarray, image_size,
              settings: PostProcess = PostProcess(), class_names=None) -> dict[str, tuple[list[float], float]]:
    """The top-scoring box of each class from h's raw outputs, without NMS (it never removes a class's best box):
    one argmax per class and one decode each, ``{class name: (xyxy, score)}`` for the classes whose best score is
    above ``score_thresh``: the first box of each class in :func:`postprocess`'s output."""
    scores = softmax(cls_logits.astype(np.float32, copy=False))[:, 1:]
    idx = scores.argmax(0)
    best = scores[idx, np.arange(scores.shape[1])]
    boxes = clip(decode(bbox_regression[idx], anchors[idx], settings.weights), int(image_size[0]), int(image_size[1]))
    names = class_names or [str(i + 1) for i in range(scores.shape[1])]
    return {names[c]: ([float(v) for v in boxes[c]], float(best[c])) for c in range(scores.shape[1])
            if best[c] > settings.score_thresh}


def top_per_class(det: dict[str, np.ndarray], class_names) -> dict[str, tuple[list[float], float]]:
    """The top-scoring box of each class: ``{class name: (xyxy, score)}`` (classes without a box omitted)."""
    out: dict[str, tuple[list[float], float]] = {}
    for box, score, label in zip(det["boxes"], det["scores"], det["labels"]):
        name = class_names[int(label) - 1]
        if name not in out or float(score) > out[name][1]:
            out[name] = ([float(v) for v in box], float(score))
    return out


def rescale(det: dict[str, np.ndarray], from_size, to_size) -> dict[str, np.ndarray]:
    """``det`` with its boxes mapped from pixels of ``from_size`` (W, H) to pixels of ``to_size``."""
    (fw, fh), (tw, th) = from_size, to_size
    if (int(fw), int(fh)) == (int(tw), int(th)):
        return det
    s = np.array([tw / fw, th / fh, tw / fw, th / fh], dtype=np.float32)
    return {**det, "boxes": det["boxes"] * s}


def rescale_top(top: dict[str, tuple[list[float], float]], from_size, to_size) -> dict[str, tuple[list[float], float]]:
    """``{class: (xyxy, score)}`` with each box mapped from pixels of ``from_size`` (W, H) to ``to_size``."""
    (fw, fh), (tw, th) = from_size, to_size
    f = (tw / fw, th / fh, tw / fw, th / fh)
    return {name: ([v * k for v, k in zip(box, f)], score) for name, (box, score) in top.items()}


__all__ = ["PostProcess", "clip", "decode", "nms", "postprocess", "rescale", "rescale_top", "softmax", "top_boxes",
           "top_per_class"]
