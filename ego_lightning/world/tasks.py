"""Scripted first-person interaction clips (SPEC §3): ``clear_table`` and ``push_trivet``.

World version 2. The partner enters from the top and walks to the table in one of the ways of
:mod:`ego_lightning.world.partner` (direct at a drawn speed, hesitant, turning back once, or passing by), so one
frame does not tell how soon, or whether, they arrive, nor where they head for. When a coming partner is close
(the *cue*), after a short reaction, my hands act (reach, carry / push, return; durations in seconds, so a long
clip is not a slow one); they stay at rest while the partner stops short of the go point or turns away.
Reaching out and coming back follow the same line, so they look alike in one frame. What my right hand does one
second later is told by the partner's recent motion and the objects, more than by my own hands.
"""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np

from ego_lightning.classes import TASKS

from .episode import (
    MY_ARM_ORIGIN,
    Episode,
    Person,
    arm_angle,
    check_clip_args,
    my_scale,
    place_objects,
    random_table_object,
    rng_for,
)
from .geometry import arm_length_to, depth_scale, foreshortening, partner_layout, partner_shoulder
from .looks import LOCATIONS, CameraAndLight, random_cloth, random_look, random_object_rgb, random_skin
from .motion import Path
from .partner import PartnerWalk
from .state import HandPose, PartnerState, SceneObject, SceneState, unit_px

CLEAR_SWEEP = {"approach_s": 0.45, "up_s": 0.15, "settle_s": 0.1, "sweep_s": 0.65, "after_s": 0.075, "return_s": 0.525,
               "below": 2.5, "gap": 1.3, "lift": 1.2, "side_du": 0.24, "per_arm": 2}
"""How my hand clears an object in clear_table (world 2.6), as the robot's rod must: in to below its centre side
(``below`` half heights under its centre, ``gap`` half widths clear of its rim), up beside it (``lift`` half heights
above its centre), then a sweep straight out to ``side_du`` of the width from the image's centre; durations in
seconds; at most ``per_arm`` objects per hand, the nearest first. ``ego_lightning.sim.scene``'s ``clips`` plan draws
the same on the robot's image: on the episodes 1000-1019, Oracle + IK on time following it (``sim.clear_plan=clips
sim.alpha=0.3 sim.lead=3``) clears 0.73 of the objects and all of them in 9 of 20. World 2.3's hand (to just below
each object, then carried sideways to 0.125 / 0.875 of the width in 0.575 s) clears nothing that way: the rod passes
below the objects, and on the robot's table the carry is over 1 m/s. Slower sweeps clear more (0.6 / 0.2 / 0.9 s:
0.88, 14 of 20) but leave the partner's history less to tell (the world probe's ridge, partner alone, 0.914 of K=1,
0.90 asked; 0.891 at these durations)."""


def clear_sweep_points(x: float, y: float, half_w: float, half_h: float,
                       sign: float) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    """My palm's three stops (normalised image x, y) clearing an object drawn at ``(x, y)`` with footprint half axes
    ``half_w, half_h`` to the ``sign`` side (+1: right): below its centre side, beside it, and out at the side."""
    c = CLEAR_SWEEP
    x_in = x - sign * half_w * (1.0 + c["gap"])
    y_side = y - c["lift"] * half_h
    return (x_in, y + c["below"] * half_h), (x_in, y_side), (0.5 + sign * c["side_du"], y_side)


class _HandScript:
    """Keyframed palm position/spread of one of my hands plus the intervals in which it moves objects."""

    def __init__(self, rest: tuple[float, float], spread: float) -> None:
        self.keys: list[tuple[float, list[float]]] = [(0.0, [rest[0], rest[1], spread])]
        self.segments: list[tuple[float, float, str]] = []  # (start, end, phase name)
        self.rest = rest
        self.rest_spread = spread

    def move(self, t0: float, dur: float, x: float, y: float, spread: float, phase: str) -> float:
        last_t, last_v = self.keys[-1]
        if t0 > last_t:
            self.keys.append((t0, list(last_v)))
        self.keys.append((t0 + dur, [x, y, spread]))
        self.segments.append((t0, t0 + dur, phase))
        return t0 + dur

    def path(self) -> Path:
        return Path([k[0] for k in self.keys], [k[1] for k in self.keys])

    def phase(self, t: float) -> str | None:
        """The segment at ``t``: its name while moving, ``"hold"`` between segments, None before/after all."""
        if not self.segments or t < self.segments[0][0] or t >= self.segments[-1][1]:
            return None
        for a, b, name in self.segments:
            if a <= t < b:
                return name
        return "hold"


class _InteractionClip:
    def __init__(self, seed: int, task: str, n: int, size: tuple[int, int], fps: int,
                 arrives: bool | None = None) -> None:
        rng = rng_for(seed, "interact", task)
        self.task, self.n, self.size, self.fps = task, n, size, fps
        self.look = random_look(rng, LOCATIONS[int(rng.integers(len(LOCATIONS)))])
        self.env = CameraAndLight(rng, fps)
        self.me = Person(rng, fps, length=float(rng.uniform(0.24, 0.30)))
        look = self.look
        far = look.far_y
        depth = lambda f: far + f * (1.0 - far)
        # --- the partner's walk: enters at `enter`, arrives (the cue) at `arrival`, or passes by
        self.walk = PartnerWalk(rng_for(seed, "walk", task), n, fps, arrives=arrives,
                                side_step=task == "push_trivet")
        self.enter = self.walk.enter
        self.partner_x = self.walk.stand_x  # where they stand in the end (the trivet's destination)
        carry = "box" if task == "clear_table" else "pan"
        item_rgb = tuple(int(v) for v in (rng.uniform([160, 115, 70], [195, 150, 100]) if carry == "box"
                                          else rng.uniform([70, 70, 75], [110, 100, 100])))
        self.partner = PartnerState(progress=0.0, x=self.partner_x, carry=carry, shirt=random_cloth(rng),
                                    skin=random_skin(rng), hair=tuple(int(v) for v in rng.uniform(15, 90, 3)),
                                    item_rgb=item_rgb)
        self.partner_bare = float(rng.uniform(0.2, 0.6))
        # --- my hands at rest
        # where my hands rest, and come back to after each move
        rest = {"my_left": (float(rng.uniform(0.27, 0.33)), float(rng.uniform(0.84, 0.88))),
                "my_right": (float(rng.uniform(0.67, 0.73)), float(rng.uniform(0.84, 0.88)))}
        self.hands = {k: _HandScript(v, float(rng.uniform(0.35, 0.65))) for k, v in rest.items()}
        self.wobble_keys = [(0.0, 1.0)]
        self.objects: list[SceneObject] = []
        self.carried: list[list[tuple[float, float, str, np.ndarray]]] = []  # per object: (t0, t1, hand, offset)
        self.item_keys = [(0.0, [0.0, 0.0])]
        self.react = self.seconds(0.4, 0.6)  # my reaction time to the cue, frames
        # My hands go (SPEC §3) when the partner, coming to the table, passes the go point; never if they pass by.
        go = self.walk.go_frame()
        self.acts = go is not None
        self.cue = go if self.acts else 10.0 * n
        self.reach = self.cue + self.react
        if task == "clear_table":
            self._script_clear(rng, depth)
        else:
            self._script_push(rng, depth)
        self.paths = {k: h.path() for k, h in self.hands.items()}
        self.item_path = Path([k[0] for k in self.item_keys], [k[1] for k in self.item_keys])
        self.wobble_path = Path([k[0] for k in self.wobble_keys], [[k[1]] for k in self.wobble_keys])
        end = max(h.segments[-1][1] for h in self.hands.values() if h.segments) if self.acts else None
        self.info = {"task": task, "approach": self.walk.kind, "partner_enter_frame": round(self.enter),
                     "cue_frame": round(self.cue) if self.acts else None,
                     "reach_frame": round(self.reach) if self.acts else None,
                     "action_end_frame": round(end) if end is not None else None,
                     "partner_x": round(self.partner_x, 4)}

    def seconds(self, lo: float, hi: float) -> float:
        """A duration of my hands, in frames: the middle of [lo, hi] seconds. My movements keep one pace in every
        clip, so what varies between clips is where the objects are and how the partner comes."""
        return 0.5 * (lo + hi) * self.fps

    # ------------------------------------------------------------------ scripts
    def _add_object(self, o: SceneObject) -> int:
        self.objects.append(o)
        self.carried.append([])
        return len(self.objects) - 1

    def _script_push(self, rng: np.random.Generator, depth) -> None:
        tx, ty = float(rng.uniform(0.30, 0.66)), depth(float(rng.uniform(0.30, 0.58)))
        trivet_rgb = tuple(int(v) for v in (rng.uniform([140, 100, 60], [180, 135, 90]) if rng.random() < 0.6
                                            else rng.uniform([80, 80, 85], [130, 130, 135])))
        ti = self._add_object(random_table_object(rng, "trivet", tx, ty, trivet_rgb))
        trivet = self.objects[ti]
        # Where the trivet should go: in front of where the partner heads for, near the far edge.
        dest = (self.partner_x, depth(0.12))
        self._distractors(rng, depth, int(rng.integers(1, 6)), taken=[(tx, ty), dest,
                                                                      ((tx + dest[0]) / 2, (ty + dest[1]) / 2)])
        h = self.hands["my_right"]
        grip = self._push_grip(trivet, (tx, ty), dest)
        sec = self.seconds
        t = self.reach
        t = h.move(t, sec(0.55, 0.75), tx + grip[0], ty + grip[1], 0.75, "reach")
        self.wobble_keys += [(self.reach, 1.0), (self.reach + 6, 0.35)]
        t += sec(0.05, 0.15)
        t0 = t
        t = h.move(t, sec(0.8, 1.0), dest[0] + grip[0], dest[1] + grip[1], 0.8, "push")
        self.carried[ti].append((t0, t, "my_right", -grip))
        t += sec(0.1, 0.4)
        end = h.move(t, sec(0.6, 1.0), h.rest[0], h.rest[1], h.rest_spread, "return")
        self.wobble_keys += [(t, 0.35), (end, 1.0)]
        # The partner then sets the pan down on the trivet.
        lay = partner_layout(replace(self.partner, progress=1.0), self.size)
        t_put = t + sec(0.0, 0.3)
        self.item_keys += [(t_put, [0.0, 0.0]),
                           (t_put + sec(0.5, 0.7), [dest[0] - lay.item[0], dest[1] - lay.item[1] - 0.03])]

    def _drawn_half_axes(self, obj) -> tuple[float, float]:
        """Half width and half height (normalised) of ``obj``'s drawn footprint ellipse where it stands."""
        w, h = self.size
        half = 0.5 * obj.size * depth_scale(self.look, obj.y) * unit_px(self.size)
        return half / w, half * foreshortening(self.look, obj.y) / h

    def _push_grip(self, trivet, at: tuple[float, float], dest: tuple[float, float]) -> np.ndarray:
        """The palm's offset from the trivet's centre while it pushes (normalised x, y): on the rim, behind the trivet
        on the line from its destination through its centre, the fingers over it, so the hand pushes the trivet where
        it goes, as a hand (or the robot's rod) pushing a round thing must; straight below it for a push straight
        up the picture. World 2.2 kept the palm straight below for every push, 0.3 of my hand past the rim, which
        only a hand holding the trivet could do. (0.3 past the rim on the line: the ridge's K=10 partner history
        gives 0.911 of K=1 in the active windows, the world issue asks 0.90: the palm ends behind the trivet, so the
        partner's step moves it less.)"""
        w, h = self.size
        half = 0.5 * trivet.size * depth_scale(self.look, at[1]) * unit_px(self.size)
        rim_px = np.array([half, half * foreshortening(self.look, at[1])])  # the drawn ellipse's half axes
        way = np.array([(dest[0] - at[0]) * w, (dest[1] - at[1]) * h])
        way /= max(float(np.linalg.norm(way)), 1e-9)
        to_rim = 1.0 / float(np.hypot(way[0] / rim_px[0], way[1] / rim_px[1]))  # centre to rim along ``way`` (px)
        return -to_rim * way / np.array([w, h])

    def _script_clear(self, rng: np.random.Generator, depth) -> None:
        sec = self.seconds
        n_centre = int(rng.integers(2, 5))
        # Alternate sides so both hands have something to clear.
        centre: list[tuple[float, float]] = []
        first_right = bool(rng.random() < 0.5)
        for i in range(n_centre):
            right = (i % 2 == 0) == first_right
            region = (0.52, 0.66, depth(0.25), depth(0.6)) if right else (0.34, 0.48, depth(0.25), depth(0.6))
            got = place_objects(rng, 1, region, 0.07, centre, self.size)
            if not got and i < 2:  # the first object of each side is always there (distance check waived)
                got = place_objects(rng, 1, region, 0.0, centre, self.size)
            centre += got
        kinds = ["cup", "book", "box"]
        idx = [self._add_object(random_table_object(rng, str(rng.choice(kinds, p=[0.45, 0.3, 0.25])), x, y,
                                                    random_object_rgb(rng))) for x, y in centre]
        n_side = int(rng.integers(0, min(2, 6 - len(idx)) + 1))
        self._distractors(rng, depth, n_side, taken=list(centre), side_only=True)
        ends = []
        for name, sign in (("my_right", 1), ("my_left", -1)):
            h = self.hands[name]
            mine = [i for i in idx if (self.objects[i].x >= 0.5) == (sign > 0)]
            mine.sort(key=lambda i: math.hypot(self.objects[i].x - h.rest[0], self.objects[i].y - h.rest[1]))
            t = self.reach if name == "my_right" else self.cue + sec(0.4, 0.8)
            if not mine:
                ends.append(t)
                continue
            if name == "my_right":
                self.wobble_keys += [(t, 1.0), (t + 6, 0.35)]
            for i in mine[: CLEAR_SWEEP["per_arm"]]:
                o = self.objects[i]
                half_w, half_h = self._drawn_half_axes(o)
                below, side, out = clear_sweep_points(o.x, o.y, half_w, half_h, sign)
                t = h.move(t, CLEAR_SWEEP["approach_s"] * self.fps, *below, 0.25, "reach")
                t = h.move(t, CLEAR_SWEEP["up_s"] * self.fps, *side, 0.25, "reach")
                t += CLEAR_SWEEP["settle_s"] * self.fps
                t0 = t
                t = h.move(t, CLEAR_SWEEP["sweep_s"] * self.fps, *out, 0.25, "carry")
                self.carried[i].append((t0, t, name, np.array([o.x - side[0], o.y - side[1]])))
                t += CLEAR_SWEEP["after_s"] * self.fps
            end = h.move(t, CLEAR_SWEEP["return_s"] * self.fps, h.rest[0], h.rest[1], h.rest_spread, "return")
            if name == "my_right":
                self.wobble_keys += [(t, 0.35), (end, 1.0)]
            ends.append(end)
        # The partner then puts the heavy box down in the cleared centre.
        lay = partner_layout(replace(self.partner, progress=1.0), self.size)
        t_put = max(ends) + sec(0.0, 0.25)
        self.item_keys += [(t_put, [0.0, 0.0]), (t_put + sec(0.5, 0.7), [0.0, depth(0.2) - lay.item[1]])]
        self.wobble_keys.sort(key=lambda k: k[0])

    def _distractors(self, rng, depth, count: int, taken: list, side_only: bool = False) -> None:
        count = min(count, 6 - len(self.objects))
        if side_only:
            pts = []
            for _ in range(count):
                region = ((0.08, 0.2, depth(0.2), depth(0.75)) if rng.random() < 0.5
                          else (0.8, 0.92, depth(0.2), depth(0.75)))
                pts += place_objects(rng, 1, region, 0.08, taken + pts, self.size)
        else:
            pts = place_objects(rng, count, (0.12, 0.88, depth(0.15), depth(0.8)), 0.12, taken, self.size)
        for x, y in pts:
            kind = str(rng.choice(["cup", "book", "box"], p=[0.45, 0.3, 0.25]))
            self._add_object(random_table_object(rng, kind, x, y, random_object_rgb(rng)))

    # ------------------------------------------------------------------ evaluation at time t
    def progress(self, t: float) -> float:
        return self.walk(t)[0]

    def hand_pose(self, name: str, t: float):
        x, y, spread = self.paths[name](t)
        side = name.split("_")[1]
        w = float(self.wobble_path(t)[0]) if name == "my_right" else 1.0
        ang = arm_angle(x, y, MY_ARM_ORIGIN[name], self.size)
        return self.me.pose(side, x, y, ang, spread, t, my_scale(self.look, self.me, y), wobble=w)

    def state(self, t: int) -> SceneState:
        hands = {name: self.hand_pose(name, t) for name in ("my_left", "my_right")}
        objects = []
        for o, spans in zip(self.objects, self.carried):
            pos = None
            for t0, t1, hname, off in spans:
                if t >= t0:
                    hp = hands[hname] if t < t1 else self.hand_pose(hname, t1)
                    pos = (hp.x + off[0], hp.y + off[1])
            objects.append(o if pos is None else replace(o, x=float(pos[0]), y=float(pos[1])))
        p, px = self.walk(t)
        dx, dy = self.item_path(t)
        partner = replace(self.partner, progress=p, x=px, item_dx=float(dx), item_dy=float(dy))
        hands.update(partner_hands(partner, hands["my_left"], self.partner_bare, self.size))
        if t < self.enter or p < 0.3:
            phase = "idle"
        elif t < self.cue:
            phase = "approach" if self.acts else "pass_by"
        else:
            phase = self.hands["my_right"].phase(t) or ("cue" if t < self.reach else "done")
        gain, tint = self.env.lighting(t)
        return SceneState(look=self.look, objects=objects, partner=partner, hands=hands, camera=self.env.camera(t),
                          light_gain=gain, light_tint=tint, blur=self.env.blur_at(t), noise=self.env.noise,
                          phase=phase, info=copy.copy(self.info))


def partner_hands(partner: PartnerState, template: HandPose, bare_forearm: float,
                  size: tuple[int, int]) -> dict[str, HandPose]:
    """``your_left`` / ``your_right`` where ``partner``'s body holds them (its item, or at its sides), drawn like
    ``template`` (the hand shape) in the partner's skin and shirt."""
    lay = partner_layout(partner, size)
    out = {}
    for name in ("your_left", "your_right"):
        hx, hy, ang, scale = lay.hands[name]
        arm = arm_length_to((hx, hy), partner_shoulder(partner, lay.shoulder_y, lay.torso_width, name, size),
                            scale, size)
        out[name] = replace(template, x=hx, y=hy, angle=ang, scale=scale, spread=0.2, skin=partner.skin,
                            sleeve=partner.shirt, bare_forearm=bare_forearm, arm_length=arm)
    return out


def make_interaction_clip(seed: int, task: str, num_frames: int, size: tuple[int, int], fps: int = 30,
                          arrives: bool | None = None) -> Episode:
    """A scripted first-person interaction clip (``task`` in ``TASKS``) of ``num_frames`` frames of
    ``size = (W, H)``; the same arguments give the same clip, frame for frame. ``arrives=True`` rules out a
    partner who passes by (the robot's episodes need one who comes to the table)."""
    if task not in TASKS:
        raise ValueError(f"task {task!r} not in {TASKS}")
    check_clip_args(num_frames, fps)
    episode_size = (int(size[0]), int(size[1]))
    clip = _InteractionClip(int(seed), task, int(num_frames), episode_size, int(fps), arrives=arrives)
    return Episode(clip.state, num_frames, episode_size, seed=int(seed), fps=fps, info=clip.info)
