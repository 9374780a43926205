"""The static layer of a scene: room background and the textured table in perspective.

Drawn once per (look, size) and cached; each frame warps it by the camera's ego-motion.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from .state import TableLook


def _shade(rgb, f: float) -> tuple[int, int, int]:
    return tuple(int(np.clip(c * f, 0, 255)) for c in rgb)


def _lowfreq(rng: np.random.Generator, shape: tuple[int, int], cells: int) -> np.ndarray:
    """Smooth noise in [-1, 1] of ``shape`` (H, W) from a ``cells``-sized random grid."""
    small = rng.uniform(-1, 1, (cells, cells)).astype(np.float32)
    return cv2.resize(small, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)


def flat_texture(look: TableLook, n: int) -> np.ndarray:
    """``(n, n, 3)`` uint8 texture of the table top seen from straight above (rows run away from the viewer)."""
    rng = np.random.default_rng([look.texture_seed, 11])
    base = np.array(look.table_rgb, np.float32)
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float32) / n
    if look.texture == "wood":
        planks = int(rng.integers(4, 8))
        pid = np.minimum((xx * planks).astype(int), planks - 1)
        plank_shade = rng.uniform(0.85, 1.12, planks)[pid]
        wob = _lowfreq(rng, (n, n), 5) * 0.6
        grain = 0.5 + 0.5 * np.sin(2 * np.pi * (xx * planks * 6.0 + wob + 0.5 * yy))
        f = plank_shade * (0.9 + 0.12 * grain)
        edge = np.abs(xx * planks - np.round(xx * planks)) < 0.012 * planks
        f = np.where(edge, f * 0.6, f)
    elif look.texture == "cloth":
        checks = int(rng.integers(6, 12))
        chk = ((xx * checks).astype(int) + (yy * checks).astype(int)) % 2
        other = np.array([235, 232, 225], np.float32)
        img = np.where(chk[..., None] == 1, base, other) * (0.96 + 0.04 * np.sin(xx * n * 1.3)[..., None])
        return np.clip(img, 0, 255).astype(np.uint8)
    elif look.texture == "stone":
        tiles = int(rng.integers(3, 6))
        tid = (xx * tiles).astype(int) * 7 + (yy * tiles).astype(int)
        f = rng.uniform(0.85, 1.1, tiles * 8)[tid % (tiles * 8)] * (1 + 0.06 * rng.standard_normal((n, n)))
        grout = (np.abs(xx * tiles - np.round(xx * tiles)) < 0.02 * tiles) | (
            np.abs(yy * tiles - np.round(yy * tiles)) < 0.02 * tiles)
        f = np.where(grout, 0.7, f)
    else:  # plain laminate
        f = 1.0 + 0.05 * _lowfreq(rng, (n, n), 4)
    img = base[None, None, :] * f[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def _room(look: TableLook, size: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """Background above the table for the look's location: ``(H, W, 3)`` uint8."""
    w, h = size
    wall = np.array(look.wall_rgb, np.float32)
    ys = np.linspace(0, 1, h, dtype=np.float32)[:, None, None]
    img = np.broadcast_to(wall * (0.82 + 0.25 * ys), (h, w, 3)).copy()
    img = np.clip(img, 0, 255).astype(np.uint8)
    hz = look.far_y * h
    aa = cv2.LINE_AA

    def rect(x0, y0, x1, y1, col):
        cv2.rectangle(img, (int(x0 * w), int(y0)), (int(x1 * w), int(y1)), col, -1, aa)

    if look.location == "COURTYARD":
        sky_h = int(hz * rng.uniform(0.35, 0.6))
        sky = np.linspace(0, 1, max(sky_h, 1), dtype=np.float32)[:, None, None]
        top, low = np.array([120, 170, 230], np.float32), np.array([200, 225, 245], np.float32)
        img[:sky_h] = np.clip(top + (low - top) * sky, 0, 255).astype(np.uint8)
        for _ in range(int(rng.integers(4, 9))):
            cx, r = rng.uniform(0, 1), rng.uniform(0.05, 0.14)
            g = (int(rng.integers(40, 90)), int(rng.integers(100, 150)), int(rng.integers(40, 80)))
            cv2.ellipse(img, (int(cx * w), int(sky_h)), (int(r * w), int(r * w * 0.8)), 0, 180, 360, g, -1, aa)
        rect(0, sky_h, 1, hz, (150, 145, 135))
        for i in range(12):  # paving joints
            x = i / 11
            cv2.line(img, (int(x * w), sky_h), (int((0.5 + (x - 0.5) * 1.6) * w), int(hz)), (125, 120, 112), 1, aa)
    elif look.location == "LIVINGROOM":
        sofa = tuple(int(c) for c in rng.choice([[70, 60, 110], [110, 70, 50], [60, 100, 80], [130, 120, 110]]))
        sx0, sx1 = rng.uniform(-0.1, 0.25), rng.uniform(0.75, 1.1)
        rect(sx0, hz - 0.30 * h, sx1, hz, _shade(sofa, 0.85))
        rect(sx0 + 0.04, hz - 0.18 * h, sx1 - 0.04, hz, sofa)
        fx = rng.uniform(0.15, 0.7)
        rect(fx, 0.05 * h, fx + 0.18, hz - 0.36 * h, (90, 70, 50))
        rect(fx + 0.01, 0.05 * h + 0.02 * h, fx + 0.17, hz - 0.38 * h, tuple(int(c) for c in rng.integers(60, 200, 3)))
    else:  # OFFICE
        bx = rng.uniform(0.05, 0.5)
        rect(bx, 0.04 * h, bx + 0.38, hz - 0.1 * h, (150, 150, 155))
        rect(bx + 0.008, 0.04 * h + 3, bx + 0.372, hz - 0.1 * h - 3, (238, 240, 242))
        sx = rng.uniform(0.6, 0.8)
        for i in range(int(rng.integers(6, 12))):  # book spines on a shelf
            col = tuple(int(c) for c in rng.integers(40, 220, 3))
            x0 = sx + i * 0.022
            rect(x0, hz - 0.28 * h, x0 + 0.018, hz - 0.08 * h, col)
        rect(sx - 0.01, hz - 0.08 * h, min(1.0, sx + 0.3), hz - 0.06 * h, (120, 100, 80))
    return img


@functools.lru_cache(maxsize=32)
def background(look: TableLook, size: tuple[int, int]) -> np.ndarray:
    """Room + textured table in perspective, ``(H, W, 3)`` uint8 RGB, read-only (cached)."""
    w, h = size
    rng = np.random.default_rng([look.texture_seed, 7])
    img = _room(look, size, rng)
    n = 256 if max(w, h) <= 480 else 512
    tex = flat_texture(look, n)
    cx = look.centre_x
    dst = np.float32([
        [(cx - look.far_half_width) * w, look.far_y * h], [(cx + look.far_half_width) * w, look.far_y * h],
        [(cx + look.near_half_width) * w, 1.1 * h], [(cx - look.near_half_width) * w, 1.1 * h],
    ])
    src = np.float32([[0, 0], [n, 0], [n, n], [0, n]])
    hm = cv2.getPerspectiveTransform(src, dst)
    warped = cv2.warpPerspective(tex, hm, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    mask = np.zeros((h, w), np.uint8)
    cv2.fillPoly(mask, [np.round(dst * 16).astype(np.int32)], 255, cv2.LINE_AA, 4)
    m = (mask.astype(np.float32) / 255.0)[..., None]
    img = (img * (1 - m) + warped * m).astype(np.float32)
    # The table's far rim and a shadow band just in front of it.
    rim = max(1, round(h * 0.006))
    p0, p1 = dst[0], dst[1]
    cv2.line(img, (int(p0[0]), int(p0[1])), (int(p1[0]), int(p1[1])), _shade(look.table_rgb, 0.55), rim, cv2.LINE_AA)
    # Vignette: darker corners.
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) / (w / 2)) ** 2 + ((yy - h / 2) / (h / 2)) ** 2
    img *= (1.0 - 0.16 * r2)[..., None]
    out = np.clip(img, 0, 255).astype(np.uint8)
    out.setflags(write=False)
    return out
