"""The :class:`Episode`: a deterministic, randomly accessible clip, plus the pieces scripts share
(my hands' rig, object placement, seeding)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .annotation import Annotation, RenderedFrame
from .geometry import depth_scale
from .looks import random_cloth, random_skin
from .motion import Wobble, clamp
from .render import _check_size, annotate_state, render_state
from .state import HandPose, SceneObject, SceneState, TableLook


def rng_for(*keys: int | str) -> np.random.Generator:
    """A numpy Generator seeded from a tuple of ints/strings (strings hashed stably, not with ``hash``)."""
    ints = []
    for k in keys:
        if isinstance(k, str):
            ints.append(int.from_bytes(k.encode()[:8].ljust(8, b"\0"), "little") ^ len(k))
        else:
            ints.append(int(k) & 0xFFFFFFFFFFFF)
    return np.random.default_rng(ints)


class Episode:
    """A clip of ``num_frames`` frames of ``size = (W, H)`` pixels whose frame ``t`` is a pure function of
    ``t``: :meth:`annotation` (no drawing) and :meth:`frame` can be called for any ``t`` in any order.
    :meth:`state` exposes the :class:`SceneState` of a frame."""

    def __init__(self, state_fn: Callable[[int], SceneState], num_frames: int, size: tuple[int, int],
                 seed: int, fps: int, info: dict | None = None) -> None:
        self._state_fn = state_fn
        self.num_frames = int(num_frames)
        self.size = _check_size(size)
        self.seed = int(seed)
        self.fps = int(fps)
        self.info = dict(info or {})

    def __len__(self) -> int:
        return self.num_frames

    def _check_t(self, t: int) -> int:
        if not isinstance(t, (int, np.integer)) or not 0 <= int(t) < self.num_frames:
            raise IndexError(f"frame index {t!r} outside 0..{self.num_frames - 1}")
        return int(t)

    def state(self, t: int) -> SceneState:
        return self._state_fn(self._check_t(t))

    def annotation(self, t: int) -> Annotation:
        return annotate_state(self.state(t), self.size)

    def frame(self, t: int) -> RenderedFrame:
        t = self._check_t(t)
        return render_state(self._state_fn(t), self.size, seed=int(rng_for(self.seed, t, 99).integers(2**62)))


def check_clip_args(num_frames: int, fps: int, minimum: int = 30) -> None:
    if int(num_frames) < minimum:
        raise ValueError(f"num_frames must be at least {minimum}, got {num_frames}")
    if int(fps) <= 0:
        raise ValueError(f"fps must be positive, got {fps}")


MY_ARM_ORIGIN = {"my_left": (0.2, 1.45), "my_right": (0.8, 1.45)}
"""Where my forearms come from (normalised image coordinates, below the picture): my hands point away from it."""


def arm_angle(x: float, y: float, origin: tuple[float, float], size: tuple[int, int]) -> float:
    """Finger direction of a hand at (x, y) whose arm comes from ``origin`` (normalised), in pixel space."""
    w, h = size
    return math.atan2((x - origin[0]) * w, -(y - origin[1]) * h)


class Person:
    """Appearance and idle motion of one person's two hands."""

    def __init__(self, rng: np.random.Generator, fps: float, length: float, skin=None) -> None:
        self.skin = skin if skin is not None else random_skin(rng)
        self.sleeve = random_cloth(rng)
        self.bare = float(rng.uniform(0.25, 1.1))
        self.length = length
        # per hand: dx, dy (normalised), angle (rad), spread
        self.wobble = {side: Wobble(rng, [0.012, 0.010, 0.10, 0.15], fps, freq=(0.2, 1.0))
                       for side in ("left", "right")}

    def pose(self, side: str, x: float, y: float, angle: float, spread: float, t: float, scale: float,
             wobble: float = 1.0) -> HandPose:
        dx, dy, da, ds = self.wobble[side](t) * wobble
        return HandPose(x=float(x + dx), y=float(y + dy), angle=float(angle + da), scale=float(scale),
                        spread=clamp(spread + ds, 0.0, 1.0), skin=self.skin, sleeve=self.sleeve,
                        bare_forearm=self.bare)


def my_scale(look: TableLook, person: Person, y: float) -> float:
    """My hand's length at depth y: full size near the camera, smaller when reaching across the table."""
    return person.length * clamp(depth_scale(look, y) / depth_scale(look, 0.88), 0.55, 1.1)


def place_objects(rng: np.random.Generator, n: int, region, min_dist: float, taken: list, size,
                  tries: int = 60) -> list[tuple[float, float]]:
    """Up to ``n`` points in ``region = (x0, x1, y0, y1)`` at least ``min_dist`` (in pixel-aspect normalised
    units of the width) from each other and from ``taken``."""
    w, h = size
    out = []
    for _ in range(n):
        for _ in range(tries):
            p = (float(rng.uniform(region[0], region[1])), float(rng.uniform(region[2], region[3])))
            if all(math.hypot((p[0] - q[0]), (p[1] - q[1]) * h / w) >= min_dist for q in taken + out):
                out.append(p)
                break
    return out


def random_table_object(rng: np.random.Generator, kind: str, x: float, y: float, rgb) -> SceneObject:
    size = {"cup": (0.11, 0.14), "book": (0.19, 0.25), "box": (0.15, 0.21), "trivet": (0.19, 0.24)}[kind]
    return SceneObject(kind=kind, x=x, y=y, size=float(rng.uniform(*size)), angle=float(rng.uniform(-0.6, 0.6)),
                       rgb=rgb, height=float(rng.uniform(0.05, 0.1)) if kind == "box" else 0.0)
