"""The robot camera's picture: the physical scene drawn by the synthetic world's renderer (SPEC §3, §7).

"A robot camera sees what a first-person human camera sees" (the paper's Eq. 6) holds by construction: the
frame is :func:`ego_lightning.world.render_state` of a :class:`~ego_lightning.world.SceneState` whose

- look and partner are the episode's scripted clip (the partner stands where the trivet must go),
- objects are the physical bodies, each at the projection of its centre on the table plane, sized by its
  projected width, turned by its yaw,
- the partner's hands are where that body holds them (:func:`~ego_lightning.world.tasks.partner_hands`),
- ``my_left`` / ``my_right`` hands are Baxter's grippers: the palm centre at the gripper tip's projection,
  the fingers pointing away from where a first-person forearm enters the picture (below its bottom edge,
  :data:`~ego_lightning.world.episode.MY_ARM_ORIGIN`, as in the interaction clips), sized like a first-person
  hand at that depth. The camera looks down from above the shoulders, so the real forearm projects *above* the
  tip: drawing the fingers from the projected wrist gave hands pointing down the picture, as a partner's do,
  which the hand network (trained on first-person hands that point up) never saw as ``my_*``,
- camera: no ego-motion (``zoom=1``), so normalised scene coordinates are image coordinates.

All positions are normalised image coordinates (x, y in [0, 1]); pixels of an image of ``size = (W, H)``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ego_lightning.classes import ARMS
from ego_lightning.sim.camera import CameraCalibration
from ego_lightning.sim.scene import TaskScene, drawn_span
from ego_lightning.world import CameraState, HandPose, SceneObject, SceneState, annotate_state, render_state, unit_px
from ego_lightning.world.episode import MY_ARM_ORIGIN, arm_angle
from ego_lightning.world.geometry import depth_scale
from ego_lightning.world.tasks import partner_hands

ROBOT_CAMERA_VERSION = "robot-camera-3"
"""Bump whenever the robot camera's pictures or boxes change (this module, the head camera's pose, the episodes'
layouts): it keys the labelled robot-camera frames (``data.synthetic`` kind ``robot_frames``) and so the hand
networks trained with them. 2: the partner's clip as long as a training clip, the clearing done outer object first
with pauses, clear_table episodes 450 frames; grippers drawn pointing up the picture, the camera 55° down, the
grippers resting nearer, the partner's hands with the partner's body (1 drew the grippers as a partner's hands and
the workspace too low). 3: the partner steps along the table as in the clips (world 2.2), the stand spot at the
trivet's destination."""

HAND_NAMES = {"left": "my_left", "right": "my_right"}
HAND_LENGTH = 0.27
"""Hand length (units) of a gripper drawn near the camera; smaller across the table, as a human hand."""
ROBOT_SKIN = (205, 150, 120)
ROBOT_SLEEVE = (70, 70, 80)


def scene_state(scene: TaskScene, t: int, size: tuple[int, int]) -> SceneState:
    """The :class:`SceneState` of control step ``t`` (frame index) for an image of ``size = (W, H)``."""
    cam = scene.camera
    lay = scene.layout
    clip_state = lay.clip.state(min(int(t), lay.clip.num_frames - 1))
    look = clip_state.look
    objects = []
    for o in lay.objects:
        pos, yaw = scene.object_pose(o)
        centre, span_px = drawn_span(cam, o, pos[:2])
        x, y = centre[0] / cam.width, centre[1] / cam.height
        width_px = span_px * size[0] / cam.width
        size_units = width_px / unit_px(size) / depth_scale(look, y)
        objects.append(SceneObject(kind=o.kind, x=float(x), y=float(y), size=float(size_units), angle=-float(yaw),
                                   rgb=tuple(int(v) for v in o.rgb),
                                   height=0.06 if o.kind == "box" else 0.0))
    # The clip's partner, moved so that where they stand in the end is above the trivet's destination; a side step
    # (world 2.2) keeps its length.
    x = lay.partner_x + clip_state.partner.x - float(lay.clip.info["partner_x"])
    partner = replace(clip_state.partner, x=float(x), item_dx=0.0, item_dy=0.0)
    hands = {name: None for name in ("my_left", "my_right")}
    mine = clip_state.hands.get("your_left") or clip_state.hands.get("my_left")
    if mine is not None:
        hands.update(partner_hands(partner, mine, mine.bare_forearm, size))
    for arm in ARMS:
        hands[HAND_NAMES[arm]] = gripper_hand(scene, arm, look)
    return SceneState(look=look, objects=objects, partner=partner, hands=hands,
                      camera=CameraState(dx=0.0, dy=0.0, roll=0.0, zoom=1.0), light_gain=clip_state.light_gain,
                      light_tint=clip_state.light_tint, blur=0.6, noise=clip_state.noise, phase="robot",
                      info={"t": int(t), "task": lay.task})


def gripper_hand(scene: TaskScene, arm: str, look) -> HandPose | None:
    """The :class:`HandPose` drawing ``arm``'s gripper, or None when its tip is behind the camera."""
    cam: CameraCalibration = scene.camera
    tip = scene.robot.gripper_position(arm)
    if not cam.in_front(tip[None])[0]:
        return None
    uv = cam.project(tip[None])[0]
    x, y = uv[0] / cam.width, uv[1] / cam.height
    name = HAND_NAMES[arm]
    angle = arm_angle(x, y, MY_ARM_ORIGIN[name], (cam.width, cam.height))  # 0 = fingers up, clockwise positive
    scale = HAND_LENGTH * min(1.1, max(0.55, depth_scale(look, y) / depth_scale(look, 0.88)))
    return HandPose(x=float(x), y=float(y), angle=float(angle), scale=float(scale), spread=0.5, skin=ROBOT_SKIN,
                    sleeve=ROBOT_SLEEVE, bare_forearm=0.3)


def render_robot_frame(scene: TaskScene, t: int, size: tuple[int, int], seed: int = 0):
    """(RGB uint8 [H, W, 3], SceneState) of the robot camera at control step ``t``."""
    state = scene_state(scene, t, size)
    return render_state(state, size, seed=seed).image, state


def hand_box_offsets(state: SceneState, size: tuple[int, int]) -> dict[str, np.ndarray]:
    """{arm: (2,) box centre minus palm centre of the drawn gripper hand, pixels of 1280x720}: a detector
    reports box centres, the grippers are placed by their palms."""
    boxes = annotate_state(state, size).boxes(size)
    out = {}
    for arm in ARMS:
        name, pose = HAND_NAMES[arm], state.hands.get(HAND_NAMES[arm])
        if pose is None or name not in boxes or len(boxes[name]) == 0:
            continue
        b = np.asarray(boxes[name], dtype=np.float64).reshape(-1)[:4]
        centre = np.array([(b[0] + b[2]) / 2 / size[0], (b[1] + b[3]) / 2 / size[1]])
        out[arm] = (centre - np.array([pose.x, pose.y])) * np.array([1280.0, 720.0])
    return out
