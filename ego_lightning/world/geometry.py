"""Pure geometry of the scene (no drawing): hand outlines, the partner's layout, perspective and the
camera's ego-motion. Shared by the renderer and the annotator, so a label is exactly what is drawn.

Hand template coordinates are in hand lengths, palm centre at the origin, fingers along -y (up), the
thumb of a right hand on the -x side (the back of a right hand seen from above, fingers pointing away).
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

from .state import HandPose, PartnerState, SceneState, TableLook, unit_px, units_to_norm

# (x of the finger's base, base y, width, length, fan weight): index, middle, ring, little finger.
_FINGERS = (
    (-0.145, -0.20, 0.100, 0.40, -1.0),
    (-0.048, -0.22, 0.104, 0.44, -0.33),
    (0.050, -0.21, 0.098, 0.41, 0.33),
    (0.142, -0.17, 0.082, 0.32, 1.0),
)
WRIST_Y = 0.30          # wrist line below the palm centre
LABEL_BOTTOM_Y = 0.40   # the label polygon includes this much wrist (EgoHands annotators drew a bit of wrist)
_ARC = np.linspace(0.0, math.pi, 5)


def _finger(base: np.ndarray, theta: float, width: float, length: float) -> np.ndarray:
    """(7, 2) outline of one finger from its +x base corner over the rounded tip to its -x base corner."""
    d = np.array([math.sin(theta), -math.cos(theta)])
    n = np.array([math.cos(theta), math.sin(theta)])
    r = width / 2.0
    c = base + d * (length - r)
    arc = c + r * (np.cos(_ARC)[:, None] * n + np.sin(_ARC)[:, None] * d)
    return np.vstack([base + n * r, arc, base - n * r])


_SPREAD_STEPS = 1024


def hand_template(spread: float, left: bool) -> tuple[np.ndarray, np.ndarray]:
    """Outline ``(N, 2)`` and finger-gap segments ``(3, 2, 2)`` of a hand in template coordinates (read-only).

    ``spread`` in [0, 1] fans the fingers out and straightens them (quantised to 1/1024, cached);
    ``left`` mirrors the right-hand template.
    """
    q = round(min(1.0, max(0.0, float(spread))) * _SPREAD_STEPS)
    return _hand_template(q, bool(left))


@functools.lru_cache(maxsize=4 * _SPREAD_STEPS)
def _hand_template(q: int, left: bool) -> tuple[np.ndarray, np.ndarray]:
    s = q / _SPREAD_STEPS
    curl = 0.72 + 0.28 * s
    parts = [np.array([[0.165, LABEL_BOTTOM_Y], [0.19, 0.02], [0.205, -0.12]])]
    tips = []
    for bx, by, w, length, fan in reversed(_FINGERS):  # little finger first: +x to -x along the top
        theta = fan * (0.05 + 0.30 * s)
        f = _finger(np.array([bx, by]), theta, w, length * curl)
        parts.append(f)
        tips.append((np.array([bx, by]), theta, length * curl))
    parts.append(np.array([[-0.205, -0.13]]))
    # Thumb: from the -x side of the palm, pointing out and up.
    t_theta = -(0.55 + 0.55 * s)
    t_base = np.array([-0.19, 0.06])
    thumb = _finger(t_base, t_theta, 0.125, 0.36 * (0.85 + 0.15 * s))
    parts.append(thumb)
    parts.append(np.array([[-0.17, 0.20], [-0.155, LABEL_BOTTOM_Y]]))
    outline = np.vstack(parts)
    # Gaps between neighbouring fingers: from the knuckle valley a third of the way up.
    gaps = []
    for (b0, t0, l0), (b1, t1, l1) in itertools.pairwise(tips):
        mid = (b0 + b1) / 2.0
        th = (t0 + t1) / 2.0
        d = np.array([math.sin(th), -math.cos(th)])
        gaps.append([mid + d * 0.02, mid + d * 0.45 * (l0 + l1) / 2.0])
    gaps = np.array(gaps)
    if left:
        outline = outline * np.array([-1.0, 1.0])
        gaps = gaps * np.array([-1.0, 1.0])
    outline.setflags(write=False)
    gaps.setflags(write=False)
    return outline, gaps


def forearm_template(bare: float, length: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """Bare-skin forearm quad and sleeve quad ``(4, 2)`` in template coordinates; the arm reaches
    ``length`` hand lengths past the wrist (the default leaves the picture)."""
    y0 = WRIST_Y - 0.05
    y1 = WRIST_Y + min(max(0.05, bare), max(0.05, length - 0.1))
    skin = np.array([[-0.16, y0], [0.16, y0], [0.16 + 0.05 * (y1 - y0), y1], [-0.16 - 0.05 * (y1 - y0), y1]])
    w1 = 0.19 + 0.05 * (y1 - y0)
    y2 = max(y1 + 0.05, WRIST_Y + length)
    g = 0.03 * (y2 - y1)
    sleeve = np.array([[-w1, y1], [w1, y1], [w1 + g, y2], [-w1 - g, y2]])
    return skin, sleeve


def hand_matrix(pose: HandPose, size: tuple[int, int]) -> np.ndarray:
    """2x3 affine from template coordinates to pre-camera pixels for ``pose`` in a ``size`` image."""
    w, h = size
    s = pose.scale * unit_px(size)
    c, sn = math.cos(pose.angle), math.sin(pose.angle)
    return np.array([[s * c, -s * sn, pose.x * w], [s * sn, s * c, pose.y * h]])


def apply(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply a 2x3 affine to ``(..., 2)`` points."""
    return pts @ m[:, :2].T + m[:, 2]


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2x3 affine ``a ∘ b`` (b first)."""
    return np.hstack([a[:, :2] @ b[:, :2], (a[:, :2] @ b[:, 2] + a[:, 2])[:, None]])


def camera_matrix(state: SceneState, size: tuple[int, int]) -> np.ndarray:
    """2x3 affine from pre-camera pixels to image pixels: zoom and roll about the centre, then a shift."""
    w, h = size
    cam = state.camera
    c, s = math.cos(cam.roll), math.sin(cam.roll)
    z = cam.zoom
    r = np.array([[z * c, -z * s], [z * s, z * c]])
    centre = np.array([w / 2.0, h / 2.0])
    t = centre - r @ centre + np.array([cam.dx * w, cam.dy * h])
    return np.hstack([r, t[:, None]])


def table_half_width(look: TableLook, y: float) -> float:
    """Normalised half width of the table at normalised depth ``y``."""
    f = (y - look.far_y) / (1.1 - look.far_y)
    return look.far_half_width + (look.near_half_width - look.far_half_width) * f


def depth_scale(look: TableLook, y: float) -> float:
    """How much larger a thing at depth ``y`` is drawn than at the table's middle depth."""
    mid = (look.far_y + 1.0) / 2.0
    return max(0.3, table_half_width(look, y) / table_half_width(look, mid))


def foreshortening(look: TableLook, y: float) -> float:
    """Vertical/horizontal ratio of a flat shape lying on the table at depth ``y``."""
    f = min(1.2, max(0.0, (y - look.far_y) / (1.0 - look.far_y)))
    return 0.42 + 0.33 * f


def clip_below(poly: np.ndarray, y_max: float) -> np.ndarray:
    """Sutherland–Hodgman clip of a closed polygon ``(N, 2)`` to the half plane ``y <= y_max``."""
    out = []
    n = len(poly)
    for i in range(n):
        p, q = poly[i], poly[(i + 1) % n]
        pin, qin = p[1] <= y_max, q[1] <= y_max
        if pin:
            out.append(p)
        if pin != qin:
            a = (y_max - p[1]) / (q[1] - p[1])
            out.append(p + a * (q - p))
    return np.array(out).reshape(-1, 2)


@dataclass
class PartnerLayout:
    """Where the partner's parts are, normalised (x, y) and units: ``scale`` is the partner's size factor
    (0.55 far … 1 at the table), ``shoulder_y`` the top of the torso, ``torso_width`` in units,
    ``head`` (x, y, radius units), ``item`` (x, y) centre of the carried item and the hand poses
    (x, y, angle, scale) that hold it."""

    scale: float
    shoulder_y: float
    torso_width: float
    head: tuple[float, float, float]
    item: tuple[float, float]
    item_size: tuple[float, float]
    hands: dict[str, tuple[float, float, float, float]]


def partner_layout(partner: PartnerState, size: tuple[int, int]) -> PartnerLayout:
    """Lay the partner out for ``size`` from its approach progress (the whole figure moves down from above
    the frame and grows as they come to the table)."""
    fx, fy = units_to_norm(size)
    p = min(1.0, max(0.0, float(partner.progress)))
    s = 0.55 + 0.45 * p
    sh_y = -0.62 + 0.66 * p
    tw = 0.58 * s
    head = (partner.x, sh_y - 0.13 * s * fy, 0.105 * s)
    carry = partner.carry
    hand_len = 0.19 * s
    if carry == "pan":
        iw, ih = 0.34 * s, 0.34 * s * 0.55
        item = (partner.x + 0.03 * fx + partner.item_dx, sh_y + 0.33 * s * fy + partner.item_dy)
        handle_end = item[0] - (iw / 2 + 0.17 * s) * fx
        grips = {"your_right": (handle_end + 0.02 * s * fx, item[1] - 0.01 * fy),
                 "your_left": (item[0] + (iw / 2 + 0.02 * s) * fx, item[1] + 0.02 * fy)}
    else:  # a heavy box (also the resting pose of empty hands)
        iw, ih = 0.44 * s, 0.30 * s
        item = (partner.x + partner.item_dx, sh_y + 0.30 * s * fy + partner.item_dy)
        dx = (iw / 2 - 0.01 * s) * fx
        grips = {"your_right": (item[0] - dx, item[1] + 0.06 * s * fy),
                 "your_left": (item[0] + dx, item[1] + 0.06 * s * fy)}
    hands = {}
    for name, (hx, hy) in grips.items():
        sx, sy = partner_shoulder(partner, sh_y, tw, name, size)
        ang = math.atan2((hx - sx) / fx, -(hy - sy) / fy)
        hands[name] = (hx, hy, ang, hand_len)
    return PartnerLayout(s, sh_y, tw, head, item, (iw, ih), hands)


def partner_shoulder(partner: PartnerState, shoulder_y: float, torso_width: float, name: str,
                     size: tuple[int, int]) -> tuple[float, float]:
    """Normalised position of the partner's shoulder on the side of hand ``name`` (their right hand is on
    the image's left)."""
    fx, fy = units_to_norm(size)
    side = -1.0 if name == "your_right" else 1.0
    return partner.x + side * 0.4 * torso_width * fx, shoulder_y + 0.06 * fy


def arm_length_to(pose_xy: tuple[float, float], origin: tuple[float, float], hand_len: float,
                  size: tuple[int, int]) -> float:
    """Arm length in hand lengths (from the wrist) for a hand at ``pose_xy`` whose arm ends at ``origin``."""
    fx, fy = units_to_norm(size)
    d = math.hypot((pose_xy[0] - origin[0]) / fx, (pose_xy[1] - origin[1]) / fy)
    return max(0.6, d / max(hand_len, 1e-6) - WRIST_Y + 0.15)


def torso_polygon(layout: PartnerLayout, partner: PartnerState, size: tuple[int, int]) -> np.ndarray:
    """Torso outline in pre-camera pixels ``(N, 2)`` (shoulders rounded, reaching far down)."""
    w, h = size
    u = unit_px(size)
    tw = layout.torso_width * u
    cx, top = partner.x * w, layout.shoulder_y * h
    sh = 0.08 * layout.scale * u
    return np.array([
        [cx - 0.22 * tw, top - 0.04 * tw], [cx + 0.22 * tw, top - 0.04 * tw],
        [cx + 0.45 * tw, top + 0.15 * sh], [cx + 0.5 * tw, top + sh],
        [cx + 0.52 * tw, top + 1.6 * u], [cx - 0.52 * tw, top + 1.6 * u],
        [cx - 0.5 * tw, top + sh], [cx - 0.45 * tw, top + 0.15 * sh],
    ])


def visible(poly: np.ndarray, size: tuple[int, int]) -> bool:
    """Whether a polygon's extent overlaps the image (at least partly in view)."""
    w, h = size
    mn, mx = poly.min(axis=0), poly.max(axis=0)
    return bool(mx[0] > 0 and mx[1] > 0 and mn[0] < w and mn[1] < h)
