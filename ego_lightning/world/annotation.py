"""What the world hands out per frame: the labels (cheap) and, when asked, the picture."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ego_lightning.classes import HAND_CLASSES


@dataclass
class Annotation:
    """Labels of one frame, computed without drawing.

    ``polygons``: hand class name -> ``(N, 2)`` float32 (x, y) vertices in 0-based pixels of the ``(W, H)``
    image, for the hands at least partly in view only (a polygon may extend past the border); the polygon
    is the visible hand including a bit of wrist. ``context``: JSON-able scene facts, pixels of the same
    image: ``{"phase": str, "partner": {"x", "y", "scale", "carry"} | None, "objects": [{"kind", "x", "y",
    "size", "box": [x1, y1, x2, y2] | None}], "camera": {...}, ...}`` plus the episode's ``info`` (task,
    activity, cue frame, ...).
    """

    polygons: dict[str, np.ndarray]
    context: dict

    def boxes(self, size: tuple[int, int] | None = None) -> dict[str, np.ndarray]:
        """xyxy float32 box of each polygon; clipped to the image when ``size = (W, H)`` is given."""
        out = {}
        for name in HAND_CLASSES:
            poly = self.polygons.get(name)
            if poly is None:
                continue
            box = np.concatenate([poly.min(axis=0), poly.max(axis=0)]).astype(np.float32)
            if size is not None:
                box = np.clip(box, 0, [size[0], size[1], size[0], size[1]]).astype(np.float32)
            out[name] = box
        return out


@dataclass
class RenderedFrame(Annotation):
    """An :class:`Annotation` plus ``image``: ``(H, W, 3)`` uint8 RGB."""

    image: np.ndarray = None  # type: ignore[assignment]
