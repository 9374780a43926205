"""The closed-loop episode as a plain function (no Lightning): robot-camera frame -> perception -> future
``my_*`` locations -> control -> joint targets -> physics, at 30 Hz with 8 physics steps of 1/240 s each.

The command sent to the position controller is a low-pass filter of the predicted future pose,
``target <- (1 - alpha) * target + alpha * Ẑ_{t+Δ}`` (as Baxter's filtered ``move_to_joint_positions``),
``alpha = 0.1`` by default (time constant 1/3 s at 30 Hz): ``alpha = 1/Δ`` would reach Ẑ_{t+Δ} about when the
plan does but rounds off the motion (oracle + IK pushes the trivet ~15 cm instead of ~21 cm); ``alpha=1``
sends Ẑ_{t+Δ} at once (the bare ``set_joint_positions``) and leads the plan by up to Δ. Targets are clipped to the
URDF limits by :class:`~ego_lightning.sim.baxter.Baxter`.

The push task drives the right arm (the left holds its start pose); clearing the table drives both.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ego_lightning.classes import ARMS, TASKS
from ego_lightning.sim.baxter import Baxter
from ego_lightning.sim.camera import CameraCalibration, baxter_head_camera
from ego_lightning.sim.policies import Observation
from ego_lightning.sim.robot_camera import render_robot_frame, scene_state
from ego_lightning.sim.scene import DEFAULT_CLEAR_PLAN, TaskScene, sample_layout

ACTIVE_ARMS = {"push_trivet": ("right",), "clear_table": ("left", "right")}
DEFAULT_FRAMES = {"push_trivet": 300, "clear_table": 700}
FOLLOW_MODES = ("ahead", "on_time")
"""How a predicted future location becomes the goal (:func:`run_episode`'s ``follow``)."""
LABELLED_EPISODES = {"frames": {"push_trivet": 300, "clear_table": 450}, "clear_plan": "together",
                     "reset_other_joints": False}
"""The episodes that drew the labelled robot-camera frames (robot-camera-3): their length and clearing plan stay as
they were when the evaluation episodes changed (clear_table 700 frames, the ``sequential`` plan), and each starts with
the grippers' fingers where the episode before it left them, as when they were drawn (the evaluation episodes put
them back: :meth:`~ego_lightning.sim.baxter.Baxter.reset_other_joints`), so the frames, and the hand networks
trained on them, stay the same."""


@dataclass
class EpisodeResult:
    """One episode: ``task``, ``seed``, measured ``scores`` (``success`` and the task's progress measure),
    ``hand_path_error_px`` (right gripper vs the demonstrator, 1280x720, mean over the active window),
    ``steps`` and ``steps_per_s``; ``frames`` ([T, H, W, 3] uint8) when recorded; ``objects``: where each task object
    went (:meth:`~ego_lightning.sim.scene.TaskScene.object_report`)."""

    task: str
    seed: int
    scores: dict
    hand_path_error_px: float
    steps: int
    steps_per_s: float
    frames: np.ndarray | None = field(default=None, repr=False)
    objects: list = field(default_factory=list, repr=False)

    def record(self) -> dict:
        return {"task": self.task, "seed": self.seed, **self.scores, "hand_path_error_px": self.hand_path_error_px,
                "steps": self.steps, "steps_per_s": self.steps_per_s, "objects": self.objects}


def run_episode(robot: Baxter, task: str, seed: int, perception, control, *, num_frames: int | None = None,
                image_size: tuple[int, int] = (256, 144), camera: CameraCalibration | None = None,
                delta: int = 30, alpha: float = 0.1, record: bool = False,
                perception_every: int = 1, timings: dict | None = None, demo_speed: float = 1.0,
                hold_future: bool = False, clear_plan: str = DEFAULT_CLEAR_PLAN,
                reset_other_joints: bool = True, follow: str = "ahead", lead: int = 10,
                push_contact: str = "line") -> EpisodeResult:
    """Run one seeded episode of ``task`` on a loaded ``robot`` (its table on; reused across episodes).

    ``perception_every`` = n runs the perception on every n-th control step and keeps its last prediction in
    between (the paper's system predicted at ~10 Hz: ~100 ms per frame); control and physics run every step.
    ``demo_speed``: the scripted demonstrator's pace (:func:`~ego_lightning.sim.scene.sample_layout`; the oracle's
    path and the path error's reference); ``clear_plan``: the clearing demonstrator's plan
    (:data:`~ego_lightning.sim.scene.CLEAR_PLANS`); ``push_contact``: where the pushing demonstrator's rod meets the
    trivet (:data:`~ego_lightning.sim.scene.PUSH_CONTACTS`). ``hold_future``: an arm the perception gives nothing
    for keeps its last prediction as the goal until the step it was made for (made at t, for t+Δ), instead of
    holding the command where the low-pass has it. ``timings``: a dict that receives the seconds spent per phase
    over the episode, added to what it holds (``render`` (the robot-camera frame), ``perception``, ``control``,
    ``physics`` (stepping, joint and gripper read-out, path error)). Recorded frames carry the perception's
    predicted ``my_*`` boxes where it lists them (``perception.shown``). ``reset_other_joints``: see
    :class:`~ego_lightning.sim.scene.TaskScene` (off only for the labelled episodes, :data:`LABELLED_EPISODES`).

    ``follow`` (:data:`FOLLOW_MODES`): how a prediction made at step s for s+Δ becomes the goal. ``ahead`` (the
    default) makes it the goal at once, so the command leads the predicted path by Δ less the low-pass's lag;
    ``on_time`` keeps each prediction until its own time comes: at step t the goal is the newest prediction made
    for a step no later than ``t + lead`` (made at most Δ steps before that; ``lead`` makes up for the low-pass's
    lag, about 1/alpha steps), so the arm walks the predicted path at the pace it was predicted at, and holds
    until the first prediction's time (Δ - lead steps after it is made)."""
    if int(perception_every) < 1:
        raise ValueError(f"perception_every must be >= 1, got {perception_every}")
    if int(perception_every) > 1 and int(getattr(perception, "k", 1)) > 1:
        raise ValueError(f"perception_every={perception_every} with a K={perception.k} perception: its window of K "
                         "frames must be 1/30 s apart as in training (calls every n steps would stretch it n times); "
                         "use sim.perception_every=1")
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    if follow not in FOLLOW_MODES:
        raise ValueError(f"follow must be one of {FOLLOW_MODES}, got {follow!r}")
    if follow == "on_time" and hold_future:
        raise ValueError("follow='on_time' keeps every prediction until its time already: leave hold_future off")
    if not 0 <= int(lead) <= int(delta):
        raise ValueError(f"lead must be in [0, delta={delta}], got {lead}")
    camera = (camera or baxter_head_camera()).resized(1280, 720)
    num_frames = int(num_frames or DEFAULT_FRAMES[task])
    alpha = float(alpha)
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"alpha must be in (0, 1], got {alpha}")
    size = (int(image_size[0]), int(image_size[1]))
    layout = sample_layout(task, seed, num_frames, camera, size, demo_speed=demo_speed, clear_plan=clear_plan,
                           push_contact=push_contact)
    scene = TaskScene(robot, layout, camera, reset_other_joints=reset_other_joints)
    try:
        perception.reset(scene)
        control.reset(scene)
        targets = {a: scene.start_pose[a].copy() for a in ARMS}
        frames = []
        errors = []
        future: dict = {}
        made: dict = {}  # arm -> the step its prediction in ``future`` was made
        planned: dict = {a: {} for a in ARMS}  # follow="on_time": arm -> {step made: prediction for step + Δ}
        clock = time.perf_counter
        spent = {"render": 0.0, "perception": 0.0, "control": 0.0, "physics": 0.0}
        t0 = clock()
        for t in range(num_frames):
            c0 = clock()
            frame = state = None
            perceive = t % int(perception_every) == 0
            if (perception.needs_frames and perceive) or record:
                frame, state = render_robot_frame(scene, t, size, seed=int(seed) * 100003 + t)
                if record:
                    frames.append(frame)
            c1 = clock()
            joints = {a: robot.joint_positions(a) for a in ARMS}
            grip = scene.gripper_px()
            obs = Observation(t, frame if perception.needs_frames else None, grip, joints, scene, state)
            c2 = clock()
            if perceive:
                new = perception.predict(obs)
                if follow == "on_time":
                    for a, y in new.items():
                        planned[a][t] = y
                elif hold_future:  # a prediction for t+Δ stays the goal until t+Δ or a newer one
                    future = {a: y for a, y in future.items() if a not in new and t < made[a] + delta}
                    future.update(new)
                    made.update({a: t for a in new})
                else:
                    future = new
            c3 = clock()
            if record and perceive and getattr(perception, "shown", None):
                frames[-1] = _draw_targets(frames[-1], perception.shown)
            if follow == "on_time":  # the newest prediction made at s <= t + lead - Δ (and s > t + lead - 2Δ)
                due = t + int(lead) - int(delta)
                future = {}
                for a, plan in planned.items():
                    for s_ in [s_ for s_ in plan if s_ <= due - int(delta)]:
                        del plan[s_]
                    ready = [s_ for s_ in plan if s_ <= due]
                    if ready:
                        future[a] = plan[max(ready)]
            for arm in ACTIVE_ARMS[task]:
                yf = future.get(arm)
                if yf is None or not np.all(np.isfinite(yf)):
                    continue
                zhat = control.act(arm, joints[arm], grip[arm], np.asarray(yf, dtype=np.float64), t=t)
                if zhat is None:
                    continue
                targets[arm] = robot.clip(arm, (1.0 - alpha) * targets[arm] + alpha * np.asarray(zhat))
            c4 = clock()
            scene.step(targets)
            if layout.start <= t <= layout.end:
                errors.append(float(np.linalg.norm(scene.gripper_px()["right"] - scene.demo_px(t + 1)["right"])))
            c5 = clock()
            spent["render"] += c1 - c0
            spent["perception"] += c3 - c2
            spent["control"] += c4 - c3
            spent["physics"] += (c2 - c1) + (c5 - c4)
        secs = clock() - t0
        if timings is not None:
            for k, v in spent.items():
                timings[k] = timings.get(k, 0.0) + v
        return EpisodeResult(task, int(seed), scene.score(), float(np.mean(errors)) if errors else float("nan"),
                             num_frames, num_frames / max(secs, 1e-9), np.stack(frames) if frames else None,
                             objects=scene.object_report())
    finally:
        scene.close()


def _draw_targets(frame: np.ndarray, shown: list[dict]) -> np.ndarray:
    """``frame`` with the perception's predicted ``my_*`` boxes in the class colours and their scores: thick where
    the box was a target (its score reached the threshold), thin where it was not."""
    from ego_lightning.evaluation.figures import draw_boxes

    for used in (False, True):
        frame = draw_boxes(frame, [b for b in shown if b["used"] == used], thickness=2 if used else 1)
    return frame


class _FrameRecorder:
    """Wraps a perception; keeps each robot-camera frame it is given with its drawn hands' polygons."""

    needs_frames = True

    def __init__(self, inner, size: tuple[int, int]):
        self.inner, self.size, self.frames = inner, size, []
        self.name = getattr(inner, "name", "?")

    def reset(self, scene) -> None:
        self.inner.reset(scene)

    def predict(self, obs):
        from ego_lightning.world import annotate_state

        polygons = annotate_state(obs.drawn, self.size).polygons
        self.frames.append((obs.t, obs.frame, polygons))
        return self.inner.predict(obs)


def demonstration_frames(robot: Baxter, task: str, seed: int, *, every: int = 10, image_size=(256, 144),
                         num_frames: int | None = None, delta: int = 30, alpha: float = 0.1,
                         ik_plane_height: float = 0.06, clear_plan: str = LABELLED_EPISODES["clear_plan"]
                         ) -> list[tuple[int, np.ndarray, dict]]:
    """``(frame index, (H, W, 3) uint8 RGB, {hand class: (N, 2) polygon})`` of every ``every``-th robot-camera frame
    of one oracle + IK episode (the robot following the demonstrator, the partner scripted): labelled robot frames
    for the hand network, as the paper added labelled frames "to cover more hand postures". The oracle is asked
    on those frames only (``perception_every = every``: only they are drawn); control and physics run every step.
    ``num_frames`` defaults to the labelled episodes' length and ``clear_plan`` to their plan
    (:data:`LABELLED_EPISODES`)."""
    from ego_lightning.sim.policies import IKControl, OraclePerception

    size = (int(image_size[0]), int(image_size[1]))
    rec = _FrameRecorder(OraclePerception(delta), size)
    run_episode(robot, task, seed, rec, IKControl(ik_plane_height),
                num_frames=num_frames or LABELLED_EPISODES["frames"][task], image_size=size, delta=delta, alpha=alpha,
                perception_every=every, clear_plan=clear_plan,
                reset_other_joints=LABELLED_EPISODES["reset_other_joints"])
    return rec.frames


def summarise(results: list[EpisodeResult]) -> dict[str, dict]:
    """Per task: ``success_rate``, the task's progress measure and ``hand_path_error_px`` as
    ``{"mean", "std", "n"}`` over episodes (keys ``<task>/<name>``)."""
    out: dict[str, dict] = {}
    for task in TASKS:
        rs = [r for r in results if r.task == task]
        if not rs:
            continue
        cols = {"success_rate": [r.scores["success"] for r in rs],
                "hand_path_error_px": [r.hand_path_error_px for r in rs],
                "steps_per_s": [r.steps_per_s for r in rs]}
        key = "trivet_progress_cm" if task == "push_trivet" else "cleared_fraction"
        cols[key] = [r.scores[key] for r in rs]
        for name, vals in cols.items():
            v = np.asarray(vals, dtype=np.float64)
            v = v[np.isfinite(v)]
            out[f"{task}/{name}"] = {"mean": float(v.mean()) if len(v) else None,
                                     "std": float(v.std()) if len(v) else None, "n": len(v)}
    return out


def write_mp4(path: str | Path, frames: np.ndarray, fps: int = 30) -> Path:
    """Write RGB frames [T, H, W, 3] uint8 as an mp4 (OpenCV, mp4v); returns the path."""
    import cv2

    from ego_lightning.utils.io import atomic_path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames.shape[1:3]
    with atomic_path(path) as tmp:  # the temp name ends in .mp4, so OpenCV picks the container
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
        if not writer.isOpened():
            raise OSError(f"OpenCV cannot write mp4 to {path}")
        for f in frames:
            writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
        writer.release()
    return path


__all__ = ["ACTIVE_ARMS", "DEFAULT_FRAMES", "FOLLOW_MODES", "EpisodeResult", "LABELLED_EPISODES",
           "demonstration_frames", "run_episode", "scene_state", "summarise", "write_mp4"]
