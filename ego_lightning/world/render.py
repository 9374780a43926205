"""The one renderer: a :class:`SceneState` -> picture + exact hand polygons (SPEC §3).

Everything is drawn with OpenCV (anti-aliased ``fillPoly`` with sub-pixel ``shift``) over a cached
background that is warped by the camera's ego-motion; each point goes through the same camera affine as
the polygons in the annotation, so labels and picture agree exactly.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from ego_lightning.classes import HAND_CLASSES

from .annotation import Annotation, RenderedFrame
from .background import background
from .geometry import (
    apply,
    camera_matrix,
    clip_below,
    compose,
    depth_scale,
    forearm_template,
    foreshortening,
    hand_matrix,
    hand_template,
    partner_layout,
    torso_polygon,
    visible,
)
from .state import HandPose, SceneObject, SceneState, unit_px

_SHIFT = 4
_FLAT = ("chess_board", "puzzle_board")
_ONE = 1 << _SHIFT
_AA = cv2.LINE_AA
_CIRCLE = np.stack([np.cos(np.linspace(0, 2 * np.pi, 24, endpoint=False)),
                    np.sin(np.linspace(0, 2 * np.pi, 24, endpoint=False))], axis=1)
_ELLIPSE_HL = np.array([0.0, -0.03]), np.array([0.11, 0.13])  # back-of-hand highlight (centre, radii)


def _check_size(size) -> tuple[int, int]:
    try:
        w, h = int(size[0]), int(size[1])
    except (TypeError, ValueError, IndexError):
        raise ValueError(f"size must be (W, H) integers, got {size!r}") from None
    if w < 16 or h < 16:
        raise ValueError(f"size (W, H) must be at least 16x16 pixels, got {size!r}")
    return w, h


def _shade(rgb, f: float) -> tuple[int, int, int]:
    return (min(255, int(rgb[0] * f)), min(255, int(rgb[1] * f)), min(255, int(rgb[2] * f)))


def _fill(img: np.ndarray, polys, rgb) -> None:
    cv2.fillPoly(img, [np.round(p * _ONE).astype(np.int32) for p in polys], rgb, _AA, _SHIFT)


def _line(img: np.ndarray, pts: np.ndarray, rgb, thick: float) -> None:
    cv2.polylines(img, [np.round(pts * _ONE).astype(np.int32)], False, rgb, max(1, round(thick)), _AA, _SHIFT)


def _ellipse(c, a: float, b: float, angle: float = 0.0) -> np.ndarray:
    ca, sa = math.cos(angle), math.sin(angle)
    pts = _CIRCLE * np.array([a, b])
    return pts @ np.array([[ca, sa], [-sa, ca]]) + np.asarray(c, dtype=np.float64)


def _rect(c, w: float, h: float, angle: float, squash: float) -> np.ndarray:
    """Rectangle lying on the table: rotated in the table plane, then foreshortened vertically."""
    ca, sa = math.cos(angle), math.sin(angle)
    pts = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2.0
    pts = pts @ np.array([[ca, sa], [-sa, ca]])
    return pts * np.array([1.0, squash]) + np.asarray(c, dtype=np.float64)


# ----------------------------------------------------------------------------------------------- hands
def hand_polygon(pose: HandPose, name: str, cam: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Label polygon ``(N, 2)`` in image pixels of one hand (``name`` decides left/right)."""
    outline, _ = hand_template(pose.spread, left=name.endswith("left"))
    return apply(compose(cam, hand_matrix(pose, size)), outline)


def _draw_hand(img: np.ndarray, pose: HandPose, name: str, cam: np.ndarray, size) -> None:
    m = compose(cam, hand_matrix(pose, size))
    outline, gaps = hand_template(pose.spread, left=name.endswith("left"))
    skin_arm, sleeve = forearm_template(pose.bare_forearm, pose.arm_length)
    _fill(img, [apply(m, sleeve)], pose.sleeve)
    _fill(img, [apply(m, skin_arm)], _shade(pose.skin, 0.93))
    _fill(img, [apply(m, outline)], pose.skin)
    lpx = pose.scale * unit_px(size)
    hc, hr = _ELLIPSE_HL
    hl = _ellipse(hc, hr[0], hr[1]) * (np.array([-1.0, 1.0]) if name.endswith("left") else 1.0)
    _fill(img, [apply(m, hl)], _shade(pose.skin, 1.07))
    dark = _shade(pose.skin, 0.72)
    thick = max(1.0, 0.012 * lpx)
    for g in gaps:
        _line(img, apply(m, g), dark, thick)


# --------------------------------------------------------------------------------------------- objects
def _draw_object(img: np.ndarray, o: SceneObject, state: SceneState, cam: np.ndarray, size) -> None:
    w, h = size
    look = state.look
    u = unit_px(size)
    c = np.array([o.x * w, o.y * h])
    fs = foreshortening(look, o.y)
    s = o.size * u * depth_scale(look, o.y)
    col = o.rgb
    shadow = _shade(look.table_rgb, 0.62)

    def fill(polys, rgb):
        _fill(img, [apply(cam, p) for p in polys], rgb)

    k = o.kind
    if k == "cup":
        body_h = 0.55 * s * (1.0 - fs)
        fill([_ellipse(c + [0.08 * s, body_h + 0.1 * s * fs], 0.55 * s, 0.5 * s * fs)], shadow)
        handle = _ellipse(c + [0.5 * s, 0.5 * body_h], 0.16 * s, 0.2 * s)
        _line(img, apply(cam, handle[[18, 20, 22, 0, 2, 4, 6]]), _shade(col, 0.8), max(1.0, 0.07 * s))
        lower = _ellipse(c + [0, body_h], 0.42 * s, 0.42 * s * fs)[0:13]  # angles 0..pi: the lower half
        body = np.vstack([c + [0.5 * s, 0], lower, c + [-0.5 * s, 0]])
        fill([body], _shade(col, 0.82))
        fill([_ellipse(c, 0.5 * s, 0.5 * s * fs)], col)
        fill([_ellipse(c + [0, 0.03 * s * fs], 0.4 * s, 0.4 * s * fs)], (70, 45, 30))
    elif k == "book":
        thick = 0.09 * s * (1.0 - fs) + 0.02 * s
        fill([_rect(c + [0.06 * s, 0.1 * s * fs], s, 0.75 * s, o.angle, fs)], shadow)
        fill([_rect(c + [0, thick], s, 0.75 * s, o.angle, fs)], (235, 230, 215))
        fill([_rect(c, s, 0.75 * s, o.angle, fs)], col)
        r = _rect(c, s, 0.75 * s, o.angle, fs)
        _line(img, apply(cam, (r[[0, 3]] * 0.9 + r[[1, 2]] * 0.1)), _shade(col, 0.6), max(1.0, 0.04 * s))
    elif k in ("box", "jenga", "heavy_box"):
        depth = 0.8 * s if k != "jenga" else s
        top = _rect(c, s, depth, o.angle, fs)
        hgt = (o.height if o.height > 0 else 0.5 * o.size) * u * depth_scale(look, o.y) * (1.1 - fs)
        order = np.argsort(top[:, 1])[-2:]
        a, b = top[order[0]], top[order[1]]
        if a[0] > b[0]:
            a, b = b, a
        front = np.array([a, b, b + [0, hgt], a + [0, hgt]])
        fill([_ellipse(c + [0.05 * s, hgt + 0.1 * s * fs], 0.6 * s, 0.5 * s * fs)], shadow)
        fill([front], _shade(col, 0.72))
        fill([top], col)
        if k == "jenga":
            for i in range(1, 6):
                yl = a[1] + hgt * i / 6
                _line(img, apply(cam, np.array([[a[0], yl], [b[0], yl + (b[1] - a[1])]])), _shade(col, 0.55), 1)
        else:
            _line(img, apply(cam, (top[[0, 1]] + top[[3, 2]]) / 2), _shade(col, 0.8), max(1.0, 0.05 * s))
    elif k == "trivet":
        fill([_ellipse(c + [0.05 * s, 0.08 * s * fs], 0.55 * s, 0.52 * s * fs)], shadow)
        fill([_ellipse(c, 0.5 * s, 0.5 * s * fs)], col)
        fill([_ellipse(c, 0.36 * s, 0.36 * s * fs)], _shade(col, 0.7))
        for dx in (-0.2, 0.0, 0.2):
            bar = np.array([[dx * s, -0.42 * s * fs], [dx * s, 0.42 * s * fs]]) + c
            _line(img, apply(cam, bar), _shade(col, 1.25), max(1.0, 0.06 * s))
    elif k == "pan":
        fill([_ellipse(c + [0.05 * s, 0.1 * s * fs], 0.55 * s, 0.5 * s * fs)], shadow)
        handle = np.array([[-0.45 * s, -0.05 * s], [-1.0 * s, -0.07 * s], [-1.0 * s, 0.05 * s],
                           [-0.45 * s, 0.06 * s]]) + c
        fill([handle], (40, 35, 30))
        fill([_ellipse(c, 0.5 * s, 0.5 * s * fs)], (55, 55, 60))
        fill([_ellipse(c + [0, 0.02 * s], 0.42 * s, 0.42 * s * fs)], col)
    elif k in ("card", "card_pile"):
        n = 1 if k == "card" else 4
        for i in range(n):
            off = np.array([0.02 * s * i, -0.03 * s * i * fs])
            fill([_rect(c + off, 0.7 * s, s, o.angle + 0.08 * i, fs)], _shade((245, 245, 240), 1 - 0.03 * (n - 1 - i)))
        if k == "card":
            fill([_ellipse(c, 0.12 * s, 0.12 * s * fs)], col)
        else:
            fill([_rect(c + [0.02 * s * (n - 1), -0.03 * s * (n - 1) * fs], 0.55 * s, 0.85 * s, o.angle + 0.24, fs)],
                 col)
    elif k in ("chess_board", "puzzle_board"):
        board = _rect(c, s, s, o.angle, fs)
        fill([board], (225, 210, 180) if k == "chess_board" else col)
        if k == "chess_board":
            sq = []
            n = 4
            for i in range(n):
                for j in range(n):
                    if (i + j) % 2:
                        continue
                    f0, f1, g0, g1 = i / n, (i + 1) / n, j / n, (j + 1) / n
                    p = lambda fx, fy: board[0] + (board[1] - board[0]) * fx + (board[3] - board[0]) * fy
                    sq.append(np.array([p(f0, g0), p(f1, g0), p(f1, g1), p(f0, g1)]))
            fill(sq, col)
        else:
            _line(img, apply(cam, np.vstack([board, board[:1]])), _shade(col, 0.6), max(1.0, 0.02 * s))
    elif k == "chess_piece":
        fill([_ellipse(c + [0, 0.15 * s], 0.45 * s, 0.45 * s * fs)], _shade(col, 0.7))
        fill([np.array([[-0.3 * s, 0.15 * s], [-0.18 * s, -0.7 * s], [0.18 * s, -0.7 * s], [0.3 * s, 0.15 * s]]) + c],
             col)
        fill([_ellipse(c + [0, -0.8 * s], 0.25 * s, 0.25 * s)], _shade(col, 1.15))
    elif k == "puzzle_piece":
        fill([_rect(c, s, s, o.angle, fs)], col)
        fill([_ellipse(c + [0.5 * s * math.cos(o.angle), 0.5 * s * math.sin(o.angle) * fs], 0.2 * s, 0.2 * s * fs)],
             col)


def object_outline(o: SceneObject, state: SceneState, size) -> np.ndarray:
    """Points ``(N, 2)`` (pre-camera pixels) bounding what :func:`_draw_object` draws of a table object: its top
    and, for objects with a body (cup, box, book), the top shifted down by the body's height. Shadows and a cup's
    handle are left out; an object that is not one of the task kinds gets its footprint ellipse."""
    w, h = size
    look = state.look
    c = np.array([o.x * w, o.y * h])
    fs = foreshortening(look, o.y)
    s = o.size * unit_px(size) * depth_scale(look, o.y)
    k = o.kind
    if k == "cup":
        top = _ellipse(c, 0.5 * s, 0.5 * s * fs)
        return np.vstack([top, _ellipse(c + [0, 0.55 * s * (1.0 - fs)], 0.42 * s, 0.42 * s * fs)])
    if k == "book":
        top = _rect(c, s, 0.75 * s, o.angle, fs)
        return np.vstack([top, top + [0, 0.09 * s * (1.0 - fs) + 0.02 * s]])
    if k in ("box", "jenga", "heavy_box"):
        top = _rect(c, s, 0.8 * s if k != "jenga" else s, o.angle, fs)
        hgt = (o.height if o.height > 0 else 0.5 * o.size) * unit_px(size) * depth_scale(look, o.y) * (1.1 - fs)
        return np.vstack([top, top + [0, hgt]])
    return _ellipse(c, 0.5 * s, 0.5 * s * fs)


# --------------------------------------------------------------------------------------------- partner
def _draw_partner(img: np.ndarray, state: SceneState, cam: np.ndarray, size) -> None:
    pr = state.partner
    w, h = size
    u = unit_px(size)
    lay = partner_layout(pr, size)
    hx, hy, hr = lay.head
    head_c = np.array([hx * w, hy * h])
    _fill(img, [apply(cam, np.array([[-0.05, 0.02], [0.05, 0.02], [0.05, 0.14], [-0.05, 0.14]])
                      * lay.scale * u + head_c)],
          _shade(pr.skin, 0.85))
    _fill(img, [apply(cam, _ellipse(head_c, hr * u, 1.15 * hr * u))], pr.skin)
    _fill(img, [apply(cam, _ellipse(head_c - [0, 0.35 * hr * u], 1.05 * hr * u, 0.9 * hr * u))], pr.hair)
    torso = clip_below(torso_polygon(lay, pr, size), state.look.far_y * h)
    if len(torso) >= 3:
        _fill(img, [apply(cam, torso)], pr.shirt)
    if pr.carry is not None:
        kind = "heavy_box" if pr.carry == "box" else "pan"
        # The carried item is drawn upright in front of the partner: no foreshortening from the table.
        ix, iy = lay.item
        c = np.array([ix * w, iy * h])
        iw, ih = lay.item_size
        if kind == "heavy_box":
            front = _rect(c + [0, 0.1 * ih * u], iw * u, 0.8 * ih * u, 0.0, 1.0)
            top = np.array([front[0], front[1], front[1] + [-0.08 * iw * u, -0.25 * ih * u],
                            front[0] + [0.08 * iw * u, -0.25 * ih * u]])
            _fill(img, [apply(cam, front)], pr.item_rgb)
            _fill(img, [apply(cam, top)], _shade(pr.item_rgb, 1.15))
            tape = _rect(c + [0, 0.1 * ih * u], 0.12 * iw * u, 0.8 * ih * u, 0.0, 1.0)
            _fill(img, [apply(cam, tape)], _shade(pr.item_rgb, 0.8))
        else:
            s = iw * u
            fs = ih / iw
            handle = np.array([[-0.45 * s, -0.05 * s], [-1.0 * s, -0.07 * s], [-1.0 * s, 0.05 * s],
                               [-0.45 * s, 0.06 * s]]) + c
            _fill(img, [apply(cam, handle)], (40, 35, 30))
            _fill(img, [apply(cam, _ellipse(c + [0, 0.12 * s * fs], 0.5 * s, 0.5 * s * fs))], (35, 35, 38))
            _fill(img, [apply(cam, _ellipse(c, 0.5 * s, 0.5 * s * fs))], (60, 60, 66))
            _fill(img, [apply(cam, _ellipse(c + [0, 0.02 * s], 0.42 * s, 0.42 * s * fs))], pr.item_rgb)


# ---------------------------------------------------------------------------------------------- frames
def _partner_context(state: SceneState, cam: np.ndarray, size) -> dict | None:
    pr = state.partner
    if pr is None:
        return None
    w, h = size
    u = unit_px(size)
    lay = partner_layout(pr, size)
    ix, iy = lay.item
    bottom = (iy + lay.item_size[1] * u / h * 0.6) * h
    if bottom <= 0 and lay.shoulder_y * h + 0.1 * u <= 0:
        return None
    x, y = apply(cam, np.array([ix * w, iy * h]))
    return {"x": float(x), "y": float(y), "scale": float(lay.torso_width * u * cam_zoom(cam)), "carry": pr.carry}


def cam_zoom(cam: np.ndarray) -> float:
    return float(math.sqrt(abs(np.linalg.det(cam[:, :2]))))


def annotate_state(state: SceneState, size: tuple[int, int]) -> Annotation:
    """Labels of ``state`` in a ``size = (W, H)`` image without drawing anything."""
    size = _check_size(size)
    w, h = size
    cam = camera_matrix(state, size)
    polygons = {}
    for name in HAND_CLASSES:
        pose = state.hands.get(name)
        if pose is None:
            continue
        poly = hand_polygon(pose, name, cam, size)
        if visible(poly, size):
            polygons[name] = poly.astype(np.float32)
    u = unit_px(size)
    objects = []
    for o in state.objects:
        x, y = apply(cam, np.array([o.x * w, o.y * h]))
        pts = apply(cam, object_outline(o, state, size))
        lo, hi = np.clip(pts.min(0), 0, size), np.clip(pts.max(0), 0, size)
        box = [float(v) for v in (*lo, *hi)] if np.all(hi - lo > 0.5) else None
        objects.append({"kind": o.kind, "x": float(x), "y": float(y),
                        "size": float(o.size * u * depth_scale(state.look, o.y)), "box": box})
    context = {
        "phase": state.phase,
        "partner": _partner_context(state, cam, size),
        "objects": objects,
        "camera": {"dx": float(state.camera.dx * w), "dy": float(state.camera.dy * h),
                   "roll": float(state.camera.roll), "zoom": float(state.camera.zoom)},
    }
    context.update(state.info)
    return Annotation(polygons=polygons, context=context)


@functools.lru_cache(maxsize=8)
def _noise_banks(size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Positive and negative parts of a fixed N(0, 8^2) noise field, (H+32, W+32, 3) uint8 each."""
    w, h = size
    n = np.random.default_rng(12345).normal(0.0, 8.0, (h + 32, w + 32, 3))
    return np.clip(n, 0, 255).astype(np.uint8), np.clip(-n, 0, 255).astype(np.uint8)


def render_state(state: SceneState, size: tuple[int, int], seed: int = 0) -> RenderedFrame:
    """Draw ``state`` as a ``size = (W, H)`` RGB picture; ``seed`` picks this frame's sensor noise.

    Returns the picture ``(H, W, 3)`` uint8 and the same polygons/context as :func:`annotate_state`.
    Draw order: background and table, objects (far to near), the partner and what they carry, the
    partner's hands, my hands; then lighting, blur and noise.
    """
    ann = annotate_state(state, size)
    size = _check_size(size)
    w, h = size
    cam = camera_matrix(state, size)
    img = cv2.warpAffine(background(state.look, size), cam, (w, h), flags=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REFLECT_101)
    for o in sorted(state.objects, key=lambda o: (o.kind not in _FLAT, o.y)):  # boards first, then far to near
        _draw_object(img, o, state, cam, size)
    if state.partner is not None and state.partner.progress > 0:
        _draw_partner(img, state, cam, size)
    for name in ("your_left", "your_right", "my_left", "my_right"):
        pose = state.hands.get(name)
        if pose is not None:  # drawn even when the hand is out of view: its arm may cross the picture
            _draw_hand(img, pose, name, cam, size)
    g = state.light_gain
    tint = np.diag([g * state.light_tint[0], g * state.light_tint[1], g * state.light_tint[2]]).astype(np.float32)
    img = cv2.transform(img, tint)
    sigma = state.blur * unit_px(size) / 144.0
    if sigma >= 0.25:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    if state.noise > 0:
        pos, neg = _noise_banks(size)
        rng = np.random.default_rng(seed)
        oy, ox = rng.integers(0, 32, 2)
        a = state.noise / 8.0
        img = cv2.scaleAdd(pos[oy:oy + h, ox:ox + w], a, img)
        oy, ox = rng.integers(0, 32, 2)
        img = cv2.scaleAdd(neg[oy:oy + h, ox:ox + w], -a, img)
    return RenderedFrame(polygons=ann.polygons, context=ann.context, image=np.ascontiguousarray(img))
