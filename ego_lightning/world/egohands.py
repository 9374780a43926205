"""EgoHands-like videos (SPEC §3): two people at a table playing one of four activities, with random
hand activity of both, smooth over time (keyframed minimum-jerk moves plus idle wobble, all functions
of the frame index, with durations in seconds so one second is ``fps`` frames of one motion).

The activity sets the objects on the table and the style of motion (how often and how far hands move,
finger spread); the location sets room and table.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .episode import Episode, Person, arm_angle, check_clip_args, my_scale, place_objects, rng_for
from .geometry import arm_length_to, depth_scale, partner_layout, partner_shoulder
from .looks import ACTIVITIES, LOCATIONS, CameraAndLight, random_cloth, random_look, random_object_rgb, random_skin
from .motion import Path, Wobble, clamp
from .state import PartnerState, SceneObject, SceneState


@dataclass(frozen=True)
class _Style:
    dwell: tuple[float, float]   # seconds a hand stays put
    move: tuple[float, float]    # seconds a move takes
    play: float                  # chance the next target is at the play area (pile, board, tower)
    reach: float                 # how far around the play area targets scatter (normalised x)
    spread: tuple[float, float]
    leave: float                 # chance a hand leaves the picture for a while


_STYLES = {
    "CARDS": _Style((0.5, 2.0), (0.4, 0.9), 0.3, 0.06, (0.15, 0.4), 0.05),
    "CHESS": _Style((1.0, 3.0), (0.6, 1.2), 0.3, 0.12, (0.3, 0.6), 0.08),
    "JENGA": _Style((0.4, 1.5), (0.5, 1.1), 0.7, 0.07, (0.2, 0.5), 0.03),
    "PUZZLE": _Style((0.3, 1.2), (0.4, 0.9), 0.6, 0.2, (0.3, 0.7), 0.04),
}
_SIDE_X = {"my_left": -1, "my_right": 1, "your_left": 1, "your_right": -1}  # image side of each hand


class _EgoHandsVideo:
    def __init__(self, seed: int, activity: str, location: str, n: int, size: tuple[int, int], fps: int) -> None:
        rng = rng_for(seed, "egohands", activity, location)
        self.n, self.size, self.fps = n, size, fps
        self.look = look = random_look(rng, location)
        self.env = CameraAndLight(rng, fps)
        far = look.far_y
        self.depth = depth = lambda f: far + f * (1.0 - far)
        self.me = Person(rng, fps, length=float(rng.uniform(0.24, 0.30)))
        self.you = Person(rng, fps, length=float(rng.uniform(0.17, 0.21)), skin=random_skin(rng))
        px = float(rng.uniform(0.4, 0.6))
        self.partner = PartnerState(progress=1.0, x=px, carry=None, shirt=random_cloth(rng), skin=self.you.skin,
                                    hair=tuple(int(v) for v in rng.uniform(15, 90, 3)))
        self.you.sleeve = self.partner.shirt
        self.sway = Wobble(rng, [0.04, 0.02], fps, freq=(0.05, 0.3))
        self.play = (float(rng.uniform(0.42, 0.58)), depth(float(rng.uniform(0.3, 0.42))))
        self.objects = self._objects(rng, activity)
        self.origins = {"my_left": (0.2, 1.45), "my_right": (0.8, 1.45), "your_left": None, "your_right": None}
        style = _STYLES[activity]
        self.paths = {name: self._path(rng, name, style) for name in self.origins}
        self.info = {"activity": activity, "location": location}

    def _objects(self, rng: np.random.Generator, activity: str) -> list[SceneObject]:
        cx, cy = self.play
        depth = self.depth
        out: list[SceneObject] = []
        if activity == "CARDS":
            out.append(SceneObject("card_pile", cx, cy, 0.09, float(rng.uniform(-0.3, 0.3)), random_object_rgb(rng)))
            for x, y in place_objects(rng, int(rng.integers(3, 7)), (0.25, 0.75, depth(0.2), depth(0.7)), 0.05,
                                      [(cx, cy)], self.size):
                out.append(SceneObject("card", x, y, 0.08, float(rng.uniform(-1, 1)), random_object_rgb(rng)))
        elif activity == "CHESS":
            dark = tuple(int(v) for v in rng.uniform([60, 40, 25], [110, 80, 60]))
            out.append(SceneObject("chess_board", cx, cy, 0.42, float(rng.uniform(-0.15, 0.15)), dark))
            for _ in range(int(rng.integers(6, 12))):
                x = cx + float(rng.uniform(-0.17, 0.17)) * 0.56
                y = cy + float(rng.uniform(-0.5, 0.5)) * 0.42 * 0.5
                col = (235, 230, 215) if rng.random() < 0.5 else (30, 28, 30)
                out.append(SceneObject("chess_piece", x, y, 0.035, 0.0, col))
        elif activity == "JENGA":
            wood = tuple(int(v) for v in rng.uniform([190, 150, 100], [225, 185, 130]))
            out.append(SceneObject("jenga", cx, cy, 0.1, float(rng.uniform(-0.3, 0.3)), wood, height=0.28))
            for x, y in place_objects(rng, int(rng.integers(2, 5)), (0.3, 0.7, depth(0.15), depth(0.7)), 0.07,
                                      [(cx, cy)], self.size):
                out.append(SceneObject("box", x, y, 0.08, float(rng.uniform(-1.5, 1.5)), wood, height=0.025))
        else:  # PUZZLE
            out.append(SceneObject("puzzle_board", cx, cy, 0.45, float(rng.uniform(-0.2, 0.2)),
                                   tuple(int(v) for v in rng.uniform(150, 230, 3))))
            for x, y in place_objects(rng, int(rng.integers(6, 13)), (0.2, 0.8, depth(0.1), depth(0.75)), 0.035,
                                      [], self.size):
                out.append(SceneObject("puzzle_piece", x, y, 0.05, float(rng.uniform(-3, 3)), random_object_rgb(rng)))
        return out

    def _target(self, rng: np.random.Generator, name: str, style: _Style, last) -> tuple[float, float, float]:
        mine = name.startswith("my")
        side = _SIDE_X[name]
        spread = float(rng.uniform(*style.spread))
        if rng.random() < style.leave:
            if mine:
                return (float(rng.uniform(0.2, 0.8)), 1.4, spread)
            return (0.5 + side * 0.7, self.look.far_y, spread)
        if rng.random() < style.play:
            dy = float(rng.uniform(0.04, 0.14)) * (1 if mine else -1)
            x = self.play[0] + side * float(rng.uniform(0.0, 1.0)) * style.reach + float(rng.normal(0, 0.02))
            return (x, self.play[1] + dy, spread)
        if mine:
            return (0.5 + side * float(rng.uniform(0.1, 0.32)), float(rng.uniform(self.depth(0.55), 0.92)), spread)
        return (self.partner.x + side * float(rng.uniform(0.08, 0.28)),
                float(rng.uniform(self.look.far_y + 0.01, self.depth(0.2))), spread)

    def _path(self, rng: np.random.Generator, name: str, style: _Style) -> Path:
        fps = self.fps
        times, values = [0.0], [list(self._target(rng, name, replace(style, leave=0.0), None))]
        t = -float(rng.uniform(0, style.dwell[1])) * fps  # random phase so hands do not move in sync
        while t < self.n + fps:
            t += float(rng.uniform(*style.dwell)) * fps
            times.append(max(t, times[-1]))
            values.append(list(values[-1]))
            t += float(rng.uniform(*style.move)) * fps
            times.append(max(t, times[-1]))
            values.append(list(self._target(rng, name, style, values[-1])))
        return Path(times, values)

    def state(self, t: int) -> SceneState:
        dp, dx = self.sway(t)
        partner = replace(self.partner, progress=clamp(0.97 + dp, 0.0, 1.0), x=float(self.partner.x + dx))
        lay = partner_layout(partner, self.size)
        hands = {}
        for name, path in self.paths.items():
            x, y, spread = path(t)
            arm = 3.0
            if name.startswith("my"):
                origin = self.origins[name]
                person, scale = self.me, my_scale(self.look, self.me, y)
            else:
                origin = partner_shoulder(partner, lay.shoulder_y, lay.torso_width, name, self.size)
                person = self.you
                scale = self.you.length * clamp(depth_scale(self.look, y) / depth_scale(self.look, self.depth(0.15)),
                                                        0.8, 1.3)
                arm = arm_length_to((x, y), origin, scale, self.size)
            ang = arm_angle(x, y, origin, self.size)
            pose = person.pose(name.split("_")[1], x, y, ang, spread, t + (0 if name.startswith("my") else 977), scale)
            pose.arm_length = arm
            hands[name] = pose
        gain, tint = self.env.lighting(t)
        return SceneState(look=self.look, objects=list(self.objects), partner=partner, hands=hands,
                          camera=self.env.camera(t), light_gain=gain, light_tint=tint, blur=self.env.blur_at(t),
                          noise=self.env.noise, phase=self.info["activity"].lower(), info=dict(self.info))


def make_egohands_video(seed: int, activity: str, location: str, num_frames: int, size: tuple[int, int],
                        fps: int = 30) -> Episode:
    """An EgoHands-like video: ``activity`` in ``ACTIVITIES``, ``location`` in ``LOCATIONS``."""
    if activity not in ACTIVITIES:
        raise ValueError(f"activity {activity!r} not in {ACTIVITIES}")
    if location not in LOCATIONS:
        raise ValueError(f"location {location!r} not in {LOCATIONS}")
    check_clip_args(num_frames, fps, minimum=1)
    episode_size = (int(size[0]), int(size[1]))
    video = _EgoHandsVideo(int(seed), activity, location, int(num_frames), episode_size, int(fps))
    return Episode(video.state, num_frames, episode_size, seed=int(seed), fps=fps, info=video.info)
