"""The physical task scene: Baxter, the table, a trivet or small objects, push rods, a scripted partner
and the scripted demonstrator's hand paths (SPEC §7).

World frame: Baxter's base frame (``ego_lightning.sim.baxter``), metres, x forward, y to the robot's left,
z up; the table top is at ``TABLE.top_z``. Pixels are always the reference plane, 1280x720, unless named.

- Bodies: the trivet is a flat cylinder (radius 8.5-10 cm, 1.5 cm thick, 0.4 kg); ``clear_table`` objects
  are cups (cylinders) and boxes/books (boxes) in the centre of the table. All are dynamic PyBullet bodies
  resting on the static table.
- Push rods (a documented deviation): a 2-D target leaves the gripper's height free (the logs cover 4-35 cm
  above the table), so each gripper carries a vertical rod (radius 2.5 cm) hanging from its tip through
  the table top; it collides with the task objects only (not the robot, not the table). The rod is a
  kinematic body placed under the gripper tip at every physics step, so an object is moved exactly when
  the gripper passes through it in the table plane.
- The scripted partner (approach timing, look, the cue) comes from the synthetic world's
  ``make_interaction_clip`` for the same seed and task; the partner stands where the trivet must go.
- The scripted demonstrator: per arm, a 3-D gripper path at ``DEMO_HEIGHT`` above the table that does the
  task with these rods (reach behind the trivet and push it to the partner; or sweep each centre object to
  its side, the outer one first, pausing at each waypoint), starting at the clip's ``reach_frame``. The clip
  is :data:`EPISODE_CLIP_FRAMES` long whatever the episode's length, so its cue comes as early as in training.
  Its projection is the oracle's future hand location and the reference of ``hand_path_error_px``.

Scores (:meth:`TaskScene.score`): push_trivet: ``trivet_progress_cm`` (how much closer to the partner's
spot the trivet ended, cm) and success when it covered at least ``PUSH_SUCCESS_FRACTION`` of the initial
distance; clear_table: ``cleared_fraction`` (centre objects that ended on the table outside the centre strip
|y| < ``CENTRE_HALF_WIDTH``; one knocked off the table is not cleared) and success when all were cleared.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from ego_lightning.classes import ARMS, TASKS
from ego_lightning.sim.baxter import TABLE, Baxter
from ego_lightning.sim.camera import CameraCalibration
from ego_lightning.world.motion import min_jerk

FPS = 30
PHYSICS_HZ = 240
ROD_RADIUS = 0.025
ROD_LENGTH = 0.60
DEMO_HEIGHT = 0.06
"""Gripper-tip height above the table of the demonstrator's path (the logs cover 0.04-0.35 m)."""
REST_XY = {"right": (0.42, -0.32), "left": (0.42, 0.32)}
REST_HEIGHT = 0.10
PUSH_SUCCESS_FRACTION = 0.5
CENTRE_HALF_WIDTH = 0.20
CLEAR_MARGIN = 0.04
"""clear_table: the demonstrator's rod passes this far (m) from an object's edge on its way behind it."""
PUSH_PAUSE_S = (0.1, 0.3)
"""push_trivet: the demonstrator's pause at each waypoint (s)."""
CLEAR_PAUSE_S = (0.3, 0.45)
"""clear_table: the demonstrator's pause at each waypoint (s): long enough for a gripper that follows its path
through a low-pass filter to reach the push's end before turning (shorter pauses cut the corner, leaving the
objects a few cm inside the centre band)."""
DEFAULT_CLEAR_PLAN = "sequential"
CLEAR_PLANS = {
    "sequential": {"order": lambda o: o.xy[0], "beyond": 0.14, "sequential": True},
    "together": {"order": lambda o: -abs(o.xy[1]), "beyond": 0.06, "sequential": False},
    "clips": {},
}
"""clear_table's demonstrator plans. Each arm sweeps the objects on its side of the centre line outward, one at a time:
behind the object on its centre side, forward, then out past the side line by ``beyond`` (m), and back behind the
side line. ``sequential`` (the default): the nearest object first, 14 cm past the line, the left arm setting off
when the right is done; over oracle + IK episodes 1000-1019 of 700 frames it clears 0.70 (``scripts/
clear_table_study.py``), where ``together`` clears 0.45. ``together`` (robot-camera-2 and -3's, which drew the
labelled robot-camera frames): both arms at once, the outer object first, 6 cm past the line; the other arm's rod,
on its way along an object's centre side, was the first to hit most of the objects it left. ``clips``: what the
interaction clips' hands do (``world.tasks``' clear_table script), drawn in the robot's image and put on the table
(:func:`_clip_clearing`): the path a perception that had learnt the clips perfectly would lead the gripper along, so
its oracle row is that perception's ceiling."""
PUSH_CONTACTS = ("line", "below")
"""push_trivet: where the demonstrator's rod meets the trivet. ``line`` (the default): behind it on the line from the
destination through its centre, as a push of a round thing must (and as the clips' hand does since world 2.3);
``below``: on its camera side whatever the way, world 2.2's hand, which held the trivet rather than pushed it
(Oracle + IK on it pushes 2 of the 20 episodes 1000-1019, 20 on ``line``; docs/figures.md, "The push from behind")."""
EPISODE_CLIP_FRAMES = 240
"""Frames of the interaction clip that scripts an episode's partner: the longest training clip (scale
``videos.clip_frames``), so the partner's cue comes as early as in training and the robot has the rest of the
episode to act."""
SIDE_Y = 0.32
DEST_X = 0.90


@dataclass
class TaskObject:
    """One physical object: ``kind`` (a renderer kind: trivet, cup, box, book), half extents (m): ``radius``
    for round ones, ``half`` (x, y, z) for boxes; ``rgb`` for drawing; ``body`` its PyBullet id."""

    kind: str
    xy: tuple[float, float]
    yaw: float
    rgb: tuple[int, int, int]
    radius: float = 0.0
    half: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mass: float = 0.3
    body: int = -1

    @property
    def round(self) -> bool:
        return self.kind in ("trivet", "cup")

    @property
    def height(self) -> float:
        return {"trivet": 0.015, "cup": 0.10}.get(self.kind, 2 * self.half[2])

    @property
    def footprint(self) -> float:
        """Radius of the object's footprint circle (m)."""
        return self.radius if self.round else math.hypot(self.half[0], self.half[1])


class DemoPath:
    """A piecewise minimum-jerk 3-D path: ``keys`` = [(frame, (3,) position)], held before and after."""

    def __init__(self, keys: list[tuple[float, np.ndarray]]):
        self.t = np.array([k[0] for k in keys], dtype=np.float64)
        self.p = np.stack([np.asarray(k[1], dtype=np.float64) for k in keys])
        if np.any(np.diff(self.t) < 0):
            raise ValueError("DemoPath: key frames must not decrease")

    def __call__(self, t: float) -> np.ndarray:
        """(3,) position at frame ``t`` (float)."""
        ts = self.t
        if t <= ts[0]:
            return self.p[0].copy()
        if t >= ts[-1]:
            return self.p[-1].copy()
        i = int(np.searchsorted(ts, t, side="right")) - 1
        span = ts[i + 1] - ts[i]
        s = min_jerk((t - ts[i]) / span) if span > 0 else 1.0
        return self.p[i] + s * (self.p[i + 1] - self.p[i])

    @property
    def end(self) -> float:
        return float(self.t[-1])


@dataclass
class Layout:
    """A sampled task: objects, the partner's spot ``dest`` (push_trivet), the demonstrator's paths per arm,
    the active window ``[start, end]`` (frames) and the clip that scripts the partner."""

    task: str
    seed: int
    num_frames: int
    objects: list[TaskObject]
    dest: np.ndarray | None
    demo: dict[str, DemoPath]
    start: int
    end: int
    clip: object
    partner_x: float
    info: dict = field(default_factory=dict)


def table_point(camera: CameraCalibration, uv: np.ndarray, height: float = 0.0) -> np.ndarray:
    """(2,) pixel of ``camera``'s image -> (3,) world point where its ray meets the plane z = top + height."""
    ray = np.linalg.solve(camera.intrinsics, np.array([uv[0], uv[1], 1.0]))
    c2w = camera.camera_to_world
    d, o = c2w[:3, :3] @ ray, c2w[:3, 3]
    z = TABLE.top_z + height
    if abs(d[2]) < 1e-9 or (z - o[2]) / d[2] <= 0:
        raise ValueError(f"pixel {uv} does not look down onto the plane z = {z:.3f}")
    return o + (z - o[2]) / d[2] * d


def _at(xy, h: float) -> np.ndarray:
    return np.array([xy[0], xy[1], TABLE.top_z + h])


def drawn_span(camera: CameraCalibration, o: TaskObject, xy) -> tuple[np.ndarray, float]:
    """Where the robot camera draws ``o`` standing at table position ``xy`` (m): its base centre's image point (2,)
    and its width across the image (px of ``camera``'s plane), the footprint's span along the table's y axis (the
    rule of :func:`ego_lightning.sim.robot_camera.scene_state`, which the ``clips`` clearing plan follows too)."""
    base = _at(xy, 0.0)
    lat = np.array([0.0, o.footprint if o.round else o.half[1], 0.0])
    pts = camera.project(np.stack([base, base + lat, base - lat]))
    return pts[0], float(np.linalg.norm(pts[1] - pts[2]))


def _segments(keys: list, points: list[np.ndarray], t: float, rng, speed, pause) -> float:
    """Append moves through ``points`` to ``keys`` from frame ``t`` at ``speed`` (m/s); returns the end frame."""
    for q in points:
        last = keys[-1][1]
        dur = max(0.45, float(np.linalg.norm(q - last)) / speed) * FPS
        if t > keys[-1][0]:
            keys.append((t, last))
        t += dur
        keys.append((t, q))
        t += float(rng.uniform(*pause)) * FPS
    return t


def _fit(keys: list, start: float, budget: float) -> list:
    """Compress the keys after ``start`` so that they end by ``start + budget`` frames."""
    span = keys[-1][0] - start
    return keys if span <= budget else _squeeze(keys, start, budget / span)


def _squeeze(keys: list, start: float, f: float) -> list:
    """The keys with their times after ``start`` brought ``f`` times closer to it."""
    return [(k if k <= start else start + (k - start) * f, v) for k, v in keys]


def script_clip(task: str, seed: int, num_frames: int, image_size: tuple[int, int] = (256, 144)):
    """The interaction clip that scripts the partner of a ``num_frames``-frame episode: at most a training clip's
    length (:data:`EPISODE_CLIP_FRAMES`), so its cue comes when it would in training (the cue timing scales with the
    clip's length); after the clip the partner stays where it ended."""
    from ego_lightning.world import make_interaction_clip

    return make_interaction_clip(int(seed), task, min(int(num_frames), EPISODE_CLIP_FRAMES), image_size, arrives=True)


def sample_layout(task: str, seed: int, num_frames: int, camera: CameraCalibration,
                  image_size: tuple[int, int] = (256, 144), demo_speed: float = 1.0,
                  clear_plan: str = DEFAULT_CLEAR_PLAN, push_contact: str = "line") -> Layout:
    """The seeded physical layout, demonstrator paths and partner script of one episode (``camera``: the
    robot's head camera at 1280x720). Same arguments -> same layout. ``demo_speed`` multiplies the demonstrator's
    speed and divides its pauses (the same random draws: only the path's timing changes); 1 is the default pace,
    about half the interaction clips' (their hand reaches in 0.65 s, pushes in 0.9 s). ``clear_plan``
    (:data:`CLEAR_PLANS`, clear_table only; the same objects and draws either way): how the demonstrator clears.
    ``push_contact`` (:data:`PUSH_CONTACTS`, push_trivet only; the same draws either way): where its rod meets the
    trivet."""
    if not demo_speed > 0:
        raise ValueError(f"demo_speed must be positive, got {demo_speed}")
    if clear_plan not in CLEAR_PLANS:
        raise ValueError(f"clear_plan must be one of {tuple(CLEAR_PLANS)}, got {clear_plan!r}")
    if push_contact not in PUSH_CONTACTS:
        raise ValueError(f"push_contact must be one of {PUSH_CONTACTS}, got {push_contact!r}")
    plan = CLEAR_PLANS[clear_plan]
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    rng = np.random.default_rng([int(seed), 7, TASKS.index(task)])
    clip = script_clip(task, seed, num_frames, image_size)
    start = int(clip.info["reach_frame"])
    budget = max(30.0, num_frames - 15 - start)
    rest = {arm: _at(REST_XY[arm], REST_HEIGHT) for arm in ARMS}
    objects: list[TaskObject] = []
    demo_keys = {arm: [(0.0, rest[arm])] for arm in ARMS}
    dest = None
    clip_objs = clip.state(0).objects
    speed = float(rng.uniform(0.22, 0.30)) * float(demo_speed)
    pause = tuple(v / float(demo_speed) for v in (PUSH_PAUSE_S if task == "push_trivet" else CLEAR_PAUSE_S))
    if task == "push_trivet":
        rgb = next((o.rgb for o in clip_objs if o.kind == "trivet"), (160, 120, 80))
        r = float(rng.uniform(0.085, 0.10))
        txy = (float(rng.uniform(0.62, 0.68)), float(rng.uniform(-0.20, 0.0)))
        objects.append(TaskObject("trivet", txy, float(rng.uniform(0, np.pi)), rgb, radius=r, mass=0.4))
        # The partner's spot: under the partner's horizontal position, at the robot's far reach.
        v_far = camera.project(_at((DEST_X, 0.0), 0.0)[None])[0, 1]
        dxy = table_point(camera, np.array([clip.info["partner_x"] * camera.width, v_far]))[:2]
        dest = np.array([DEST_X, float(np.clip(dxy[1], -0.25, 0.0))])
        t = np.array(txy)
        d = (dest - t) / np.linalg.norm(dest - t)
        back = r + ROD_RADIUS + 0.03
        behind = d if push_contact == "line" else np.array([1.0, 0.0])  # below: on the camera's side (-x)
        a = t - back * behind
        b = dest - back * behind
        pts = [_at(a - 0.06 * behind, DEMO_HEIGHT), _at(a, DEMO_HEIGHT), _at(b, DEMO_HEIGHT),
               _at(b - 0.08 * behind, DEMO_HEIGHT), rest["right"]]
        end = _segments(demo_keys["right"], pts, float(start), rng, speed, pause)
        demo_keys["right"] = _fit(demo_keys["right"], start, budget)
        end = min(end, start + budget)
    else:
        n = int(rng.integers(2, 5))
        first_right = bool(rng.random() < 0.5)
        placed: list[np.ndarray] = []
        for i in range(n):
            right = (i % 2 == 0) == first_right
            for _ in range(50):
                xy = np.array([rng.uniform(0.60, 0.80), rng.uniform(0.03, 0.15) * (-1 if right else 1)])
                if all(np.linalg.norm(xy - q) > 0.13 for q in placed):
                    break
            placed.append(xy)
            kind = str(rng.choice(["cup", "box", "book"], p=[0.45, 0.3, 0.25]))
            rgb = tuple(int(v) for v in rng.integers(40, 230, 3))
            if kind == "cup":
                o = TaskObject("cup", tuple(xy), 0.0, rgb, radius=float(rng.uniform(0.035, 0.045)), mass=0.15)
            elif kind == "box":
                s = float(rng.uniform(0.035, 0.05))
                o = TaskObject("box", tuple(xy), float(rng.uniform(-0.5, 0.5)), rgb,
                               half=(s, s, float(rng.uniform(0.03, 0.045))), mass=0.2)
            else:
                o = TaskObject("book", tuple(xy), float(rng.uniform(-0.5, 0.5)), rgb,
                               half=(float(rng.uniform(0.06, 0.08)), float(rng.uniform(0.045, 0.055)), 0.015),
                               mass=0.3)
            objects.append(o)
        ends = [float(start)]
        if clear_plan == "clips":
            demo_keys, clip_end = _clip_clearing(objects, camera, clip, float(start), rest)
            ends.append(clip_end)
        for arm, sign in (() if clear_plan == "clips" else (("right", -1.0), ("left", 1.0))):
            mine = [o for o in objects if np.sign(o.xy[1]) == sign]
            mine.sort(key=plan["order"])
            pts = []
            for o in mine:
                m = o.footprint + ROD_RADIUS + CLEAR_MARGIN
                x, y = o.xy
                inner = y - sign * m  # the centre side of the object
                pts += [_at((x - m - 0.04, inner), DEMO_HEIGHT), _at((x, inner), DEMO_HEIGHT),
                        _at((x, sign * SIDE_Y - sign * m + sign * plan["beyond"]), DEMO_HEIGHT),
                        _at((x - m - 0.04, sign * SIDE_Y), DEMO_HEIGHT)]
            if pts:
                after = max(ends) if plan["sequential"] else start  # the left arm: when the right is done, or with it
                t0 = start if arm == "right" else after + float(rng.uniform(0, 0.3)) * FPS
                ends.append(_segments(demo_keys[arm], pts + [rest[arm]], t0, rng, speed, pause))
                if not plan["sequential"]:
                    demo_keys[arm] = _fit(demo_keys[arm], t0, budget - (t0 - start))
        if plan.get("sequential"):  # one timeline for both arms: compressed together, the left still after the right
            span = max(ends) - start
            if span > budget:
                demo_keys = {arm: _squeeze(k, start, budget / span) for arm, k in demo_keys.items()}
        end = min(max(ends), start + budget)
    demo = {arm: DemoPath(k) for arm, k in demo_keys.items()}
    partner_x = float(clip.info["partner_x"])
    if dest is not None:
        partner_x = float(camera.project(_at(dest, 0.0)[None])[0, 0] / camera.width)
    return Layout(task, int(seed), int(num_frames), objects, dest, demo, start, math.ceil(end), clip,
                  partner_x, info=dict(clip.info))


def _clip_clearing(objects: list[TaskObject], camera: CameraCalibration, clip, start: float,
                   rest: dict[str, np.ndarray]) -> tuple[dict[str, list], float]:
    """The clips' clearing (:data:`ego_lightning.world.tasks.CLEAR_SWEEP`) drawn on the robot's image: per arm, the
    objects on its side of the image's centre line, the nearest to its gripper's rest first; the palm in below each
    object's centre side, up beside it and out to the side, at the clips' pace, each object's half axes as the robot
    camera draws it; then back to rest. Image points become gripper positions where their ray meets the plane
    ``DEMO_HEIGHT`` above the table (as a perception's pixel target does), kept within 0.65 m of the centre line.
    Returns (keys per arm, end frame)."""
    from ego_lightning.world.geometry import foreshortening
    from ego_lightning.world.tasks import CLEAR_SWEEP, clear_sweep_points

    c = CLEAR_SWEEP
    w, h = camera.width, camera.height
    look = clip.state(0).look

    def grip_at(uv: tuple[float, float]) -> np.ndarray:
        q = table_point(camera, np.array([uv[0] * w, uv[1] * h]), DEMO_HEIGHT)
        q[1] = float(np.clip(q[1], -0.65, 0.65))
        return q

    def drawn(o: TaskObject) -> tuple[float, float, float, float]:
        """(x, y, half width, half height) of ``o`` as the robot camera draws it (:func:`drawn_span`), normalised."""
        centre, width_px = drawn_span(camera, o, o.xy)
        u, v = centre[0] / w, centre[1] / h
        return u, v, 0.5 * width_px / w, 0.5 * width_px * foreshortening(look, v) / h

    keys: dict[str, list] = {}
    end = start
    for arm, sign in (("right", 1.0), ("left", -1.0)):
        rest_uv = camera.project(rest[arm][None])[0] / np.array([w, h])
        mine = [d for d in map(drawn, objects) if (d[0] >= 0.5) == (sign > 0)]
        mine.sort(key=lambda d: float(np.hypot((d[0] - rest_uv[0]) * w, (d[1] - rest_uv[1]) * h)))
        k = [(0.0, rest[arm])]
        t = start + (0.1 * FPS if arm == "left" else 0.0)  # the clips' left hand sets off 0.1 s after the right
        for u, v, half_w, half_h in mine[: c["per_arm"]]:
            below, side, out = clear_sweep_points(u, v, half_w, half_h, sign)
            for q, dur, hold in ((below, c["approach_s"], 0.0), (side, c["up_s"], c["settle_s"]),
                                 (out, c["sweep_s"], c["after_s"])):
                k.append((t, k[-1][1]))
                t += dur * FPS
                k.append((t, grip_at(q)))
                t += hold * FPS
        if len(k) > 1:
            k.append((t, k[-1][1]))
            t += c["return_s"] * FPS
            k.append((t, rest[arm]))
        keys[arm] = k
        end = max(end, t)
    return keys, end


class TaskScene:
    """One episode's physics: a loaded :class:`Baxter` (reused across episodes), the layout's bodies and the
    push rods. :meth:`step` advances one control period (1/30 s = ``substeps`` physics steps of 1/240 s).
    ``reset_other_joints``: put the robot's joints off the arms (the fingers) back as loaded first
    (:meth:`Baxter.reset_other_joints`), so the episode does not depend on the ones before it."""

    def __init__(self, robot: Baxter, layout: Layout, camera: CameraCalibration, reset_other_joints: bool = True):
        self.robot, self.layout, self.camera = robot, layout, camera
        self.client = robot.client
        self.substeps = PHYSICS_HZ // FPS
        self.bodies: list[int] = []
        self.rods: dict[str, int] = {}
        try:
            for o in layout.objects:
                o.body = self._add_object(o)
                self.bodies.append(o.body)
            for arm in ARMS:
                self.rods[arm] = self._add_rod()
                self.bodies.append(self.rods[arm])
            if reset_other_joints:  # the fingers as loaded, whatever earlier episodes did to them
                robot.reset_other_joints()
            self.start_pose = {}
            for arm in ARMS:
                q = robot.inverse_kinematics(arm, layout.demo[arm](0.0), orientation=_down_quat(),
                                             rest_pose=_REST_POSTURE[arm])
                robot.set_joint_positions(arm, q)
                self.start_pose[arm] = robot.joint_positions(arm)
            self._place_rods()
            self.initial_xy = {o.body: self.object_xy(o) for o in layout.objects}
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ bodies
    def _add_object(self, o: TaskObject) -> int:
        c = self.client
        h = o.height
        if o.round:
            col = p.createCollisionShape(p.GEOM_CYLINDER, radius=o.radius, height=h, physicsClientId=c)
            vis = p.createVisualShape(p.GEOM_CYLINDER, radius=o.radius, length=h, physicsClientId=c)
        else:
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=o.half, physicsClientId=c)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=o.half, physicsClientId=c)
        body = p.createMultiBody(o.mass, col, vis, [o.xy[0], o.xy[1], TABLE.top_z + h / 2 + 1e-3],
                                 p.getQuaternionFromEuler([0, 0, o.yaw]), physicsClientId=c)
        p.changeDynamics(body, -1, lateralFriction=0.5, spinningFriction=0.001, rollingFriction=0.0,
                         linearDamping=0.4, angularDamping=0.4, physicsClientId=c)
        return body

    def _add_rod(self) -> int:
        c = self.client
        col = p.createCollisionShape(p.GEOM_CYLINDER, radius=ROD_RADIUS, height=ROD_LENGTH, physicsClientId=c)
        rod = p.createMultiBody(0, col, -1, [0, 0, 2.0], physicsClientId=c)
        for link in range(-1, p.getNumJoints(self.robot.body, physicsClientId=c)):
            p.setCollisionFilterPair(rod, self.robot.body, -1, link, 0, physicsClientId=c)
        if self.robot.table_id is not None:
            p.setCollisionFilterPair(rod, self.robot.table_id, -1, -1, 0, physicsClientId=c)
        p.changeDynamics(rod, -1, lateralFriction=0.2, physicsClientId=c)
        return rod

    def _place_rods(self) -> None:
        for arm, rod in self.rods.items():
            tip = self.robot.gripper_position(arm)
            p.resetBasePositionAndOrientation(rod, [tip[0], tip[1], tip[2] - ROD_LENGTH / 2], [0, 0, 0, 1],
                                              physicsClientId=self.client)

    # ------------------------------------------------------------------ state
    def object_xy(self, o: TaskObject) -> np.ndarray:
        """(2,) table-plane position of an object's centre (m)."""
        pos, _ = p.getBasePositionAndOrientation(o.body, physicsClientId=self.client)
        return np.array(pos[:2])

    def object_pose(self, o: TaskObject) -> tuple[np.ndarray, float]:
        """((3,) position, yaw) of an object."""
        pos, quat = p.getBasePositionAndOrientation(o.body, physicsClientId=self.client)
        return np.array(pos), float(p.getEulerFromQuaternion(quat)[2])

    def gripper_px(self) -> dict[str, np.ndarray]:
        """{arm: (2,) gripper tip projected into the 1280x720 plane}."""
        pts = np.stack([self.robot.gripper_position(a) for a in ARMS])
        uv = self.camera.project(pts)
        return {a: uv[i] for i, a in enumerate(ARMS)}

    def demo_px(self, t: float) -> dict[str, np.ndarray]:
        """{arm: (2,) the demonstrator's gripper path at frame ``t`` projected to 1280x720}."""
        pts = np.stack([self.layout.demo[a](t) for a in ARMS])
        uv = self.camera.project(pts)
        return {a: uv[i] for i, a in enumerate(ARMS)}

    def step(self, targets: dict[str, np.ndarray]) -> None:
        """Command joint position targets {arm: (7,)} (clipped to the URDF limits) and run one control period."""
        for arm, q in targets.items():
            self.robot.command_joint_positions(arm, q)
        for _ in range(self.substeps):
            self._place_rods()
            p.stepSimulation(physicsClientId=self.client)

    # ------------------------------------------------------------------ scores
    def score(self) -> dict[str, float]:
        """Measured task outcome (see the module docstring)."""
        lay = self.layout
        if lay.task == "push_trivet":
            o = lay.objects[0]
            d0 = float(np.linalg.norm(self.initial_xy[o.body] - lay.dest))
            pos, _ = self.object_pose(o)
            d1 = float(np.linalg.norm(pos[:2] - lay.dest))
            on_table = _on_table(pos)
            progress = (d0 - d1) if on_table else 0.0
            return {"success": float(on_table and progress >= PUSH_SUCCESS_FRACTION * d0),
                    "trivet_progress_cm": 100.0 * progress}
        cleared = sum(o["cleared"] for o in self.object_report())
        frac = cleared / max(1, len(lay.objects))
        return {"success": float(frac >= 1.0), "cleared_fraction": frac}

    def object_report(self) -> list[dict]:
        """Per task object, where it went: ``kind``, ``footprint_m`` (its footprint radius), ``start_xy`` and
        ``end_xy`` (table plane, m), ``on_table``; for clear_table also ``cleared`` (on the table, outside the centre
        strip |y| < ``CENTRE_HALF_WIDTH``: what :meth:`score` counts)."""
        out = []
        for o in self.layout.objects:
            pos, _ = self.object_pose(o)
            on_table = _on_table(pos)  # knocked off the table: not cleared
            row = {"kind": o.kind, "footprint_m": round(float(o.footprint), 3),
                   "start_xy": [round(float(v), 3) for v in self.initial_xy[o.body]],
                   "end_xy": [round(float(v), 3) for v in pos[:2]], "on_table": on_table}
            if self.layout.task == "clear_table":
                row["cleared"] = bool(on_table and abs(pos[1]) >= CENTRE_HALF_WIDTH)
            out.append(row)
        return out

    def close(self) -> None:
        """Remove this episode's bodies (the robot stays loaded for the next episode).

        PyBullet reuses body ids and keeps per-pair collision filters, so the rods' filters are switched
        back on first: otherwise the next episode's objects could inherit "no collision with the table"."""
        c = self.client
        for rod in self.rods.values():
            for link in range(-1, p.getNumJoints(self.robot.body, physicsClientId=c)):
                p.setCollisionFilterPair(rod, self.robot.body, -1, link, 1, physicsClientId=c)
            if self.robot.table_id is not None:
                p.setCollisionFilterPair(rod, self.robot.table_id, -1, -1, 1, physicsClientId=c)
        self.rods = {}
        for b in self.bodies:
            try:
                p.removeBody(b, physicsClientId=self.client)
            except p.error:  # pragma: no cover - already gone
                pass
        self.bodies = []


def _on_table(pos: np.ndarray) -> bool:
    """Whether an object at ``pos`` (3,) is still on the table (not fallen below its top)."""
    return bool(pos[2] > TABLE.top_z - 0.05)


def _down_quat() -> np.ndarray:
    """(4,) xyzw: gripper pointing down, its x axis backwards (as the operator logs hold it)."""
    from scipy.spatial.transform import Rotation

    return (Rotation.from_euler("z", np.pi) * Rotation.from_euler("x", np.pi)).as_quat()


def _rest_posture() -> dict[str, np.ndarray]:
    from ego_lightning.sim.operator import REACH_POSE

    return {a: np.asarray(v, dtype=np.float64) for a, v in REACH_POSE.items()}


_REST_POSTURE = _rest_posture()


__all__ = [
    "CENTRE_HALF_WIDTH",
    "CLEAR_PLANS",
    "DEFAULT_CLEAR_PLAN",
    "DEMO_HEIGHT",
    "FPS",
    "PHYSICS_HZ",
    "PUSH_SUCCESS_FRACTION",
    "PUSH_CONTACTS",
    "ROD_RADIUS",
    "DemoPath",
    "Layout",
    "TaskObject",
    "TaskScene",
    "sample_layout",
    "script_clip",
    "table_point",
]
