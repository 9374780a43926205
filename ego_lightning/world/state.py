"""The scene state: everything the renderer needs to draw one frame (SPEC §3).

Coordinates are *normalised image coordinates*: ``x`` in [0, 1] spans the image width, ``y`` in [0, 1] its
height (0 = top), before the camera's ego-motion is applied. Lengths (hand length, object size, partner
width) are in *units* ``u = 0.75 * sqrt(W * H)`` pixels, which is the image height for 16:9 frames, so
shapes keep their proportions at every image size and aspect ratio (:func:`unit_px`).

A caller that builds its own scene (e.g. the simulator drawing the robot grippers as ``my_*`` hands) fills
a :class:`SceneState` and passes it to :func:`ego_lightning.world.render_state`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ego_lightning.classes import HAND_CLASSES

RGB = tuple[int, int, int]

OBJECT_KINDS: tuple[str, ...] = (
    "cup", "book", "box", "trivet",          # interaction clips
    "card", "card_pile", "chess_board", "chess_piece", "jenga", "puzzle_board", "puzzle_piece",  # EgoHands-like
    "pan", "heavy_box",                      # carried by the partner; may be put down on the table
)
CARRY_KINDS: tuple[str, ...] = ("box", "pan")
TEXTURES: tuple[str, ...] = ("wood", "cloth", "stone", "plain")


def unit_px(size: tuple[int, int]) -> float:
    """Pixels per length unit for an image of ``size = (W, H)``: ``0.75 * sqrt(W * H)`` (= H at 16:9)."""
    w, h = size
    return 0.75 * math.sqrt(float(w) * float(h))


def units_to_norm(size: tuple[int, int]) -> tuple[float, float]:
    """Factors ``(fx, fy)`` turning a length in units into normalised x and y extents."""
    u = unit_px(size)
    return u / size[0], u / size[1]


@dataclass(frozen=True)
class TableLook:
    """The static look of the room and table; hashable, so the renderer caches the drawn background.

    ``far_y``: normalised y of the table's far edge; ``far_half_width`` / ``near_half_width``: half widths
    (normalised x) of the far edge and of the near edge at ``y = 1.1`` (outside the frame), giving the
    perspective trapezoid. ``location`` picks the background (one of ``LOCATIONS``); ``texture`` one of
    ``TEXTURES``; ``texture_seed`` seeds the background's details.
    """

    location: str = "LIVINGROOM"
    table_rgb: RGB = (150, 105, 70)
    texture: str = "wood"
    wall_rgb: RGB = (210, 200, 180)
    far_y: float = 0.36
    far_half_width: float = 0.36
    near_half_width: float = 0.85
    centre_x: float = 0.5
    texture_seed: int = 0


@dataclass
class SceneObject:
    """One object on the table. ``x, y``: normalised centre; ``size``: width in units at the table's
    middle depth (drawn larger nearer the camera); ``angle``: radians (image plane, clockwise);
    ``rgb``: main colour; ``height``: for boxes/jenga, the visible front-face height in units."""

    kind: str
    x: float
    y: float
    size: float
    angle: float = 0.0
    rgb: RGB = (200, 60, 50)
    height: float = 0.0


@dataclass
class HandPose:
    """One hand. ``x, y``: normalised centre of the palm; ``angle``: direction of the fingers, radians,
    0 = pointing up the image, positive = clockwise (pi/2 points right, pi points down); ``scale``: hand
    length (wrist to middle fingertip) in units; ``spread``: finger spread in [0, 1] (0 = closed, curled);
    ``skin`` / ``sleeve``: colours of the hand and of the sleeve covering the forearm; ``bare_forearm``:
    how much bare forearm (in hand lengths) shows before the sleeve starts; ``arm_length``: how far (in hand
    lengths, from the wrist) the arm is drawn (long enough by default to leave the picture)."""

    x: float
    y: float
    angle: float = 0.0
    scale: float = 0.27
    spread: float = 0.5
    skin: RGB = (205, 150, 120)
    sleeve: RGB = (60, 80, 140)
    bare_forearm: float = 0.5
    arm_length: float = 3.0


@dataclass
class PartnerState:
    """The partner across the table. ``progress`` in [0, 1]: 0 = not yet in view (above the frame),
    1 = standing at the table's far edge; ``x``: normalised horizontal centre; ``carry``: ``"box"``,
    ``"pan"`` or None; ``item_dx, item_dy``: normalised offset of the carried item from where it is held
    (used to put it down); ``shirt`` / ``skin`` / ``hair``: colours."""

    progress: float
    x: float = 0.5
    carry: str | None = None
    item_dx: float = 0.0
    item_dy: float = 0.0
    shirt: RGB = (170, 60, 60)
    skin: RGB = (190, 140, 110)
    hair: RGB = (50, 35, 25)
    item_rgb: RGB = (175, 130, 85)


@dataclass
class CameraState:
    """Ego-motion of the head camera, applied to the picture and to every polygon alike: a shift
    (normalised), a roll (radians) and a zoom about the image centre."""

    dx: float = 0.0
    dy: float = 0.0
    roll: float = 0.0
    zoom: float = 1.04


@dataclass
class SceneState:
    """Everything about one frame. ``hands`` maps each of ``HAND_CLASSES`` to a pose or None (not in view);
    ``light_gain`` scales brightness, ``light_tint`` per-channel RGB factors; ``blur`` is the Gaussian
    blur sigma in pixels at 144-unit images (scaled with the image); ``noise`` the sensor noise standard
    deviation in grey levels; ``phase`` and ``info`` are passed through to the annotation's context."""

    look: TableLook
    objects: list[SceneObject] = field(default_factory=list)
    partner: PartnerState | None = None
    hands: dict[str, HandPose | None] = field(default_factory=lambda: {k: None for k in HAND_CLASSES})
    camera: CameraState = field(default_factory=CameraState)
    light_gain: float = 1.0
    light_tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    blur: float = 0.6
    noise: float = 3.0
    phase: str = ""
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        unknown = set(self.hands) - set(HAND_CLASSES)
        if unknown:
            raise ValueError(f"SceneState.hands: unknown hand class(es) {sorted(unknown)}; expected {HAND_CLASSES}")
        for k in HAND_CLASSES:
            self.hands.setdefault(k, None)
        for o in self.objects:
            if o.kind not in OBJECT_KINDS:
                raise ValueError(f"SceneState.objects: unknown kind {o.kind!r}; expected one of {OBJECT_KINDS}")
        if self.partner is not None and self.partner.carry not in (None, *CARRY_KINDS):
            raise ValueError(f"SceneState.partner.carry: {self.partner.carry!r} not in {(None, *CARRY_KINDS)}")
        if self.look.texture not in TEXTURES:
            raise ValueError(f"SceneState.look.texture: {self.look.texture!r} not in {TEXTURES}")
