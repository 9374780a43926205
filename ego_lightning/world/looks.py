"""Random appearance: rooms, tables, skin tones, clothes, object colours; and the shared camera/light
motion of a clip."""

from __future__ import annotations

import numpy as np

from .motion import Wobble
from .state import CameraState, TableLook

ACTIVITIES: tuple[str, ...] = ("CARDS", "CHESS", "JENGA", "PUZZLE")
LOCATIONS: tuple[str, ...] = ("COURTYARD", "LIVINGROOM", "OFFICE")

SKIN_TONES = np.array([
    [236, 200, 175], [226, 180, 150], [214, 160, 126], [198, 140, 105],
    [176, 118, 84], [150, 98, 68], [120, 78, 54], [92, 60, 42],
], dtype=np.float64)
_TEXTURES = {"COURTYARD": ("stone", "wood", "plain"), "LIVINGROOM": ("wood", "cloth", "wood"),
             "OFFICE": ("plain", "wood", "plain")}
_TABLE_RGB = {
    "wood": [[150, 105, 70], [120, 80, 50], [180, 140, 100], [95, 65, 45]],
    "cloth": [[170, 40, 45], [40, 80, 150], [60, 120, 70], [200, 170, 60]],
    "stone": [[160, 158, 150], [140, 135, 125], [185, 180, 170]],
    "plain": [[215, 215, 210], [170, 175, 180], [225, 220, 200], [120, 125, 130]],
}
_WALL_RGB = {"COURTYARD": [[175, 165, 150], [190, 180, 160]],
             "LIVINGROOM": [[225, 210, 180], [200, 185, 200], [230, 225, 210]],
             "OFFICE": [[205, 210, 215], [225, 225, 220], [190, 200, 205]]}


def _jitter(rng: np.random.Generator, rgb, amount: float = 12.0) -> tuple[int, int, int]:
    c = np.asarray(rgb, dtype=np.float64) + rng.uniform(-amount, amount, 3)
    return tuple(int(v) for v in np.clip(c, 0, 255))


def random_look(rng: np.random.Generator, location: str) -> TableLook:
    """A table and room for ``location`` (one of ``LOCATIONS``)."""
    if location not in LOCATIONS:
        raise ValueError(f"location {location!r} not in {LOCATIONS}")
    texture = str(rng.choice(_TEXTURES[location]))
    table = _TABLE_RGB[texture][int(rng.integers(len(_TABLE_RGB[texture])))]
    wall = _WALL_RGB[location][int(rng.integers(len(_WALL_RGB[location])))]
    return TableLook(
        location=location, table_rgb=_jitter(rng, table), texture=texture, wall_rgb=_jitter(rng, wall, 10),
        far_y=float(rng.uniform(0.32, 0.40)), far_half_width=float(rng.uniform(0.34, 0.44)),
        near_half_width=float(rng.uniform(0.8, 1.0)), centre_x=float(rng.uniform(0.46, 0.54)),
        texture_seed=int(rng.integers(0, 2**31 - 1)),
    )


def random_skin(rng: np.random.Generator) -> tuple[int, int, int]:
    a = rng.uniform(0, len(SKIN_TONES) - 1)
    i = int(a)
    c = SKIN_TONES[i] + (SKIN_TONES[min(i + 1, len(SKIN_TONES) - 1)] - SKIN_TONES[i]) * (a - i)
    return _jitter(rng, c, 6)


def random_cloth(rng: np.random.Generator) -> tuple[int, int, int]:
    """A clothing colour, kept away from skin tones (blue, green, grey, black, white, red, purple)."""
    pal = [[40, 60, 140], [30, 110, 70], [90, 90, 95], [30, 30, 35], [230, 230, 235], [170, 30, 40], [100, 50, 130],
           [20, 120, 150]]
    return _jitter(rng, pal[int(rng.integers(len(pal)))], 15)


def random_object_rgb(rng: np.random.Generator) -> tuple[int, int, int]:
    pal = [[200, 40, 40], [40, 90, 200], [240, 200, 40], [40, 160, 80], [240, 240, 240], [230, 120, 30], [130, 60, 160],
           [40, 40, 45]]
    return _jitter(rng, pal[int(rng.integers(len(pal)))], 15)


class CameraAndLight:
    """Ego-motion, lighting, blur and noise of a clip as functions of the frame index."""

    def __init__(self, rng: np.random.Generator, fps: float) -> None:
        self.cam = Wobble(rng, [0.008, 0.007, 0.010, 0.006], fps, freq=(0.1, 0.6))
        self.light = Wobble(rng, [0.10, 0.04, 0.04], fps, freq=(0.03, 0.25))
        self.gain = float(rng.uniform(0.85, 1.1))
        self.tint = rng.uniform(0.94, 1.06, 3)
        self.blur = float(rng.uniform(0.2, 0.6))
        self.noise = float(rng.uniform(1.5, 5.0))
        self.zoom = float(rng.uniform(1.035, 1.05))
        self.fps = fps

    def camera(self, t: float) -> CameraState:
        dx, dy, roll, dz = self.cam(t)
        return CameraState(dx=float(dx), dy=float(dy), roll=float(roll), zoom=float(self.zoom + dz * 0.3))

    def lighting(self, t: float) -> tuple[float, tuple[float, float, float]]:
        g, r, b = self.light(t)
        tint = (float(self.tint[0] + r), float(self.tint[1]), float(self.tint[2] + b))
        return float(self.gain * (1 + g)), tint

    def blur_at(self, t: float) -> float:
        """Blur grows with the camera's speed (motion blur stand-in)."""
        v = np.abs(self.cam(t + 1) - self.cam(t))[:3].sum() * 144.0
        return float(self.blur + min(0.6, 1.5 * v))
