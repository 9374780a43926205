"""A qualitative figure like the paper's Fig. 5: input frames, predicted future boxes, and the real future.

One row per example: a few of the K input frames (oldest → newest), the predicted future boxes drawn on the
newest input frame, and the same predictions overlaid on the real frame t+Δ with its ground truth (thin white).
Boxes are drawn in the class colours of ``HAND_COLORS_RGB``. Everything is ``uint8 [H, W, 3]`` RGB (OpenCV drawing).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from ego_lightning.classes import HAND_COLORS_RGB

PANEL_TITLES = ("input", "predicted t+D", "on real t+D")


def draw_boxes(image: np.ndarray, boxes: Sequence[dict], scale: tuple[float, float] = (1.0, 1.0),
               thickness: int = 2, color: tuple[int, int, int] | None = None, label: bool = True) -> np.ndarray:
    """A copy of ``image`` ``[H, W, 3]`` uint8 RGB with box dicts drawn (boxes scaled by ``scale`` = (sx, sy))."""
    out = np.ascontiguousarray(image.copy())
    for b in boxes:
        x1, y1, x2, y2 = b["box"]
        p1 = (round(x1 * scale[0]), round(y1 * scale[1]))
        p2 = (round(x2 * scale[0]), round(y2 * scale[1]))
        col = color or HAND_COLORS_RGB[b["hand"]]
        cv2.rectangle(out, p1, p2, col, thickness)
        if label and "score" in b:
            cv2.putText(out, f"{b['score']:.2f}", (p1[0] + 1, max(8, p1[1] - 2)), cv2.FONT_HERSHEY_SIMPLEX, 0.3, col, 1,
                        cv2.LINE_AA)
    return out


def _titled(img: np.ndarray, title: str) -> np.ndarray:
    bar = np.full((14, img.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, title, (2, 10), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([bar, img], axis=0)


def future_row(inputs: Sequence[np.ndarray], input_frames: Sequence[int], future: np.ndarray, target_frame: int,
               pred: Sequence[dict], gt: Sequence[dict], box_scale: tuple[float, float] = (1.0, 1.0)) -> np.ndarray:
    """One row: ``inputs`` (frames, oldest first), prediction on the newest input, prediction on ``future``.

    ``pred`` / ``gt`` are box dicts in pixels of the clip's frames; ``box_scale`` maps them to these images.
    """
    panels = [_titled(f, f"{PANEL_TITLES[0]} t={n}") for f, n in zip(inputs, input_frames)]
    panels.append(_titled(draw_boxes(inputs[-1], pred, box_scale), PANEL_TITLES[1]))
    real = draw_boxes(future, gt, box_scale, thickness=1, color=(255, 255, 255), label=False)
    panels.append(_titled(draw_boxes(real, pred, box_scale), f"{PANEL_TITLES[2]}={target_frame}"))
    gap = np.full((panels[0].shape[0], 3, 3), 255, np.uint8)
    row = [panels[0]]
    for p in panels[1:]:
        row += [gap, p]
    return np.concatenate(row, axis=1)


def stack_rows(rows: Sequence[np.ndarray]) -> np.ndarray:
    """Rows of possibly different widths, padded white on the right and stacked with a 3-px gap."""
    if not rows:
        raise ValueError("stack_rows: no rows")
    w = max(r.shape[1] for r in rows)
    out = []
    for i, r in enumerate(rows):
        if r.shape[1] < w:
            r = np.concatenate([r, np.full((r.shape[0], w - r.shape[1], 3), 255, np.uint8)], axis=1)
        if i:
            out.append(np.full((3, w, 3), 255, np.uint8))
        out.append(r)
    return np.concatenate(out, axis=0)


def save_png(path: str | Path, image: np.ndarray) -> Path:
    """Write an RGB ``[H, W, 3]`` uint8 image as PNG (atomically)."""
    from ego_lightning.utils.io import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
            raise OSError(f"cannot write {path}")
    return path


def pick_examples(records: Sequence, n: int) -> list:
    """Up to ``n`` records from different clips, each its clip's frame where the ground truth moves most
    between t and t+Δ (``records`` carry ``gt`` of t+Δ and ``gt_now`` of t as attributes or dict keys)."""
    def motion(r) -> float:
        now = {b["hand"]: b["box"] for b in r["gt_now"]}
        d = 0.0
        for b in r["gt"]:
            if b["hand"] in now:
                a = now[b["hand"]]
                d += abs((a[0] + a[2]) - (b["box"][0] + b["box"][2])) + abs((a[1] + a[3]) - (b["box"][1] + b["box"][3]))
            else:
                d += 100.0  # a hand that appears is the most informative case
        return d

    best: dict[str, tuple[float, int]] = {}
    for i, r in enumerate(records):
        m = motion(r)
        if r["clip_id"] not in best or m > best[r["clip_id"]][0]:
            best[r["clip_id"]] = (m, i)
    order = sorted(best.values(), key=lambda t: -t[0])[:n]
    return [records[i] for _, i in sorted(order, key=lambda t: records[t[1]]["clip_id"])]
