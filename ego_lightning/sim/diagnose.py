"""Where the closed loop breaks: the learned perception measured link by link on the robot camera's frames.

Three links, each against the world's drawn truth (the boxes :func:`~ego_lightning.world.annotate_state` gives
for the robot-camera picture), over seeded episodes of both tasks:

1. **Detection now** (:func:`robot_camera_pass`): the hand network on every ``every``-th robot frame along the
   demonstrator's path (oracle perception + IK control), one box per class at the hand network's validation
   threshold: P/R/F per class (IoU > 0.5) and the centre error (1280x720 px) of the class's box when both exist.
2. **Future, open loop** (the same pass): the perception stepped on every frame (one g pass per frame into its
   K-slot ring buffer); its ``my_right`` box predicted for t+Δ against the drawn ``my_right`` box at t+Δ (the
   robot follows the demonstrator, so this is the demonstrator's hand), beside the no-motion reference (the
   box detected at t). :func:`clip_pass` does the same on the human interaction clips of the same scripts
   (:func:`~ego_lightning.sim.scene.script_clip`, the clip that scripts the episode's partner), so the gap between
   human clips and the robot camera is one number.
3. **Closed loop**: :func:`ego_lightning.sim.evaluate.evaluate` per combination (the caller's list).

Also measured on the way: the drawn gripper's box centre minus its palm (1280x720 px, per arm), the offset a
perception must remove to turn a box into a gripper target, and where the workspace falls in the picture.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ego_lightning.classes import ARMS, HAND_CLASSES, REFERENCE_SIZE
from ego_lightning.evaluation.metrics import FrameRecord, centre_px, evaluate, one_box_per_class

REF = np.array([float(REFERENCE_SIZE[0]), float(REFERENCE_SIZE[1])])


def _gt(boxes: Mapping[str, np.ndarray]) -> list[dict]:
    return [{"hand": k, "box": [float(v) for v in np.asarray(b).reshape(-1)[:4]]} for k, b in boxes.items()]


@dataclass
class FutureTrack:
    """The future link of one source (robot camera or human clips): per scored frame t (with a drawn ``my_right``
    at t+Δ), the error of the predicted box and of the no-motion box, or None when that one gave no box."""

    pred: list[float | None] = field(default_factory=list)
    no_motion: list[float | None] = field(default_factory=list)
    active: list[bool] = field(default_factory=list)

    def add(self, truth: np.ndarray, pred: np.ndarray | None, now: np.ndarray | None, active: bool) -> None:
        self.pred.append(None if pred is None else float(np.linalg.norm(pred - truth)))
        self.no_motion.append(None if now is None else float(np.linalg.norm(now - truth)))
        self.active.append(bool(active))

    def summary(self) -> dict:
        """``{"all" | "active": {"frames", "pred_px", "no_motion_px", "pred_coverage", "no_motion_coverage",
        "paired_pred_px", "paired_no_motion_px", "paired"}}``: mean errors over the frames each gives a box on,
        and over the frames both give one (``paired``)."""
        out = {}
        for part, keep in (("all", [True] * len(self.active)), ("active", self.active)):
            p = [v for v, k in zip(self.pred, keep) if k]
            n = [v for v, k in zip(self.no_motion, keep) if k]
            both = [(a, b) for a, b in zip(p, n) if a is not None and b is not None]
            mean = lambda xs: float(np.mean(xs)) if xs else None
            out[part] = {
                "frames": len(p),
                "pred_px": mean([v for v in p if v is not None]),
                "no_motion_px": mean([v for v in n if v is not None]),
                "pred_coverage": (sum(v is not None for v in p) / len(p)) if p else None,
                "no_motion_coverage": (sum(v is not None for v in n) / len(n)) if n else None,
                "paired": len(both),
                "paired_pred_px": mean([a for a, _ in both]),
                "paired_no_motion_px": mean([b for _, b in both]),
            }
        return out


class _Pending:
    """Predictions waiting for their target frame: ``{t+Δ: (pred centre | None, no-motion centre | None, active)}``."""

    def __init__(self, delta: int):
        self.delta, self.items = int(delta), {}

    def push(self, t: int, det_future, det_now, size, threshold: float, active: bool) -> None:
        self.items[t + self.delta] = (_top_centre(det_future, size, threshold), _top_centre(det_now, size, threshold),
                                      active)

    def resolve(self, t: int, truth_box, size, track: FutureTrack) -> None:
        item = self.items.pop(t, None)
        if item is None or truth_box is None:
            return
        track.add(centre_px(truth_box, size), item[0], item[1], item[2])


def _top_centre(det, size, threshold: float, hand: str = "my_right") -> np.ndarray | None:
    if det is None:
        return None
    for d in one_box_per_class(det["boxes"], det["scores"], det["labels"], threshold):
        if d["hand"] == hand:
            return centre_px(d["box"], size)
    return None


class _Watcher:
    """A perception wrapper for the robot-camera pass: it forwards ``inner`` (the oracle) to the control and, on the
    way, steps the learned ``predictor`` on every frame and records what the links above need."""

    needs_frames = True

    def __init__(self, inner, predictor, det_threshold: float, every: int, size: tuple[int, int]):
        self.inner, self.predictor, self.every, self.size = inner, predictor, int(every), tuple(size)
        self.det_threshold = float(det_threshold)
        self.name = getattr(inner, "name", "oracle")
        self.records: list[FrameRecord] = []
        self.track = FutureTrack()
        self.offsets: dict[str, list[np.ndarray]] = {a: [] for a in ARMS}
        self.where: dict[str, list[float]] = {}

    def reset(self, scene) -> None:
        self.inner.reset(scene)
        self.predictor.reset()
        self.scene, self.pending = scene, _Pending(self.predictor.delta)

    def predict(self, obs):
        from ego_lightning.sim.robot_camera import hand_box_offsets
        from ego_lightning.world import annotate_state

        lay, state = self.scene.layout, obs.drawn
        truth = annotate_state(state, self.size).boxes(self.size)
        future = self.predictor.step(obs.frame)
        now = self.predictor.current_detections()
        self.pending.resolve(obs.t, truth.get("my_right"), self.size, self.track)
        if future is not None:
            self.pending.push(obs.t, future, now, self.size, self.predictor.score_threshold,
                              lay.start <= obs.t + self.predictor.delta <= lay.end)
        if obs.t % self.every == 0:
            pred = one_box_per_class(now["boxes"], now["scores"], now["labels"], self.det_threshold)
            self.records.append(FrameRecord(f"{lay.task}_{lay.seed}", obs.t, obs.t, self.size, pred, _gt(truth)))
            for arm, off in hand_box_offsets(state, self.size).items():
                self.offsets[arm].append(off)
            for name, box in truth.items():
                self.where.setdefault(name, []).append(float(centre_px(box, self.size)[1] / REF[1]))
        return self.inner.predict(obs)


def _spread(where: Mapping[str, Sequence[float]]) -> dict[str, list[float]]:
    """{class: [min, median, max]} of the drawn box centres' height fractions."""
    return {k: [round(float(f(v)), 3) for f in (np.min, np.median, np.max)] for k, v in sorted(where.items())}


def detection_table(records: Sequence[FrameRecord]) -> dict:
    """Per hand class ``{"precision", "recall", "f_measure" (percent, pooled over frames), "centre_px", "frames"}``
    of detection records (one box per class already chosen)."""
    pooled = [FrameRecord("all", r.frame, r.target_frame, r.image_size, r.pred, r.gt) for r in records]
    res = evaluate(pooled)
    out = {}
    for hand in HAND_CLASSES:
        m = res["metrics_per_class"][hand]
        out[hand] = {"precision": m["precision"]["mean"], "recall": m["recall"]["mean"],
                     "f_measure": m["f_measure"]["mean"], "centre_px": m["dist"]["mean"],
                     "frames_with_truth": sum(any(g["hand"] == hand for g in r.gt) for r in records)}
    return out


def robot_camera_pass(predictor, det_threshold: float, tasks: Sequence[str], episodes: int, seed: int,
                      settings=None, every: int = 10, robot=None, camera=None) -> dict:
    """Links 1 and 2 on the robot camera: ``episodes`` seeded oracle + IK episodes of each task (seeds ``seed``…),
    ``predictor`` a :class:`~ego_lightning.models.future.FutureHandPredictor` (its hand network gives the
    detections at ``det_threshold``; its future boxes are taken at its own ``score_threshold``). Returns
    ``{"detection": detection_table, "future": FutureTrack.summary, "box_offset_px": {arm: (2,) mean},
    "image_y": {class: [min, median, max] of the drawn box centres' height fraction}, "frames": n}``."""
    from ego_lightning.sim.evaluate import EpisodeSettings
    from ego_lightning.sim.evaluate import evaluate as run_episodes
    from ego_lightning.sim.policies import IKControl, OraclePerception

    s = EpisodeSettings.of(settings)
    watcher = _Watcher(OraclePerception(s.delta), predictor, det_threshold, every, s.image_size)
    run_episodes(watcher, IKControl(s.ik_plane_height), tasks, episodes, seed, s, robot=robot, camera=camera)
    return {"detection": detection_table(watcher.records), "future": watcher.track.summary(),
            "box_offset_px": {a: np.mean(v, axis=0).round(1).tolist() for a, v in watcher.offsets.items() if v},
            "image_y": _spread(watcher.where),
            "frames": len(watcher.records)}


def clip_pass(predictor, det_threshold: float, tasks: Sequence[str], episodes: int, seed: int, settings=None,
              every: int = 10) -> dict:
    """Links 1 and 2 on the human interaction clips of the episodes' scripts (the same seeds and lengths): the
    same tables as :func:`robot_camera_pass` (no box offset: a human hand has no gripper)."""
    from ego_lightning.sim.evaluate import EpisodeSettings
    from ego_lightning.sim.scene import script_clip

    s = EpisodeSettings.of(settings)
    size = s.image_size
    records, track, where = [], FutureTrack(), {}
    for task in tasks:
        for i in range(int(episodes)):
            clip = script_clip(task, int(seed) + i, s.frames[task], size)
            start, end = int(clip.info["reach_frame"]), int(clip.info["action_end_frame"])
            predictor.reset()
            pending = _Pending(predictor.delta)
            for t in range(clip.num_frames):
                f = clip.frame(t)
                truth = f.boxes(size)
                future = predictor.step(f.image)
                now = predictor.current_detections()
                pending.resolve(t, truth.get("my_right"), size, track)
                if future is not None:
                    pending.push(t, future, now, size, predictor.score_threshold,
                                 start <= t + predictor.delta <= end)
                if t % int(every) == 0:
                    pred = one_box_per_class(now["boxes"], now["scores"], now["labels"], det_threshold)
                    records.append(FrameRecord(f"{task}_{seed + i}", t, t, size, pred, _gt(truth)))
                    for name, box in truth.items():
                        where.setdefault(name, []).append(float(centre_px(box, size)[1] / REF[1]))
    return {"detection": detection_table(records), "future": track.summary(),
            "image_y": _spread(where),
            "frames": len(records)}


def robot_and_clip_strip(task: str, seed: int, steps: Sequence[int], settings=None, robot=None) -> np.ndarray:
    """(2H, n W, 3) uint8: the robot camera along an oracle + IK episode (top row) and the human interaction clip of
    the same script (bottom row) at ``steps``; what the hand network sees in each."""
    from ego_lightning.sim.episode import run_episode
    from ego_lightning.sim.evaluate import EpisodeSettings
    from ego_lightning.sim.policies import IKControl, OraclePerception
    from ego_lightning.sim.scene import script_clip

    s = EpisodeSettings.of(settings)
    own = robot is None
    if own:
        from ego_lightning.sim.baxter import Baxter

        robot = Baxter()
    try:
        res = run_episode(robot, task, int(seed), OraclePerception(s.delta), IKControl(s.ik_plane_height),
                          num_frames=s.frames[task], image_size=s.image_size, delta=s.delta, alpha=s.alpha,
                          record=True, demo_speed=s.demo_speed, clear_plan=s.clear_plan,
                          follow=s.follow, lead=s.lead, push_contact=s.push_contact)
    finally:
        if own:
            robot.close()
    clip = script_clip(task, int(seed), s.frames[task], s.image_size)
    steps = [min(int(t), clip.num_frames - 1) for t in steps]
    return np.concatenate([np.concatenate([res.frames[t] for t in steps], axis=1),
                           np.concatenate([clip.frame(t).image for t in steps], axis=1)], axis=0)


def wilson_interval(successes: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson score interval of a success rate ``successes / n`` (``(0, 1)`` for ``n = 0``)."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _f(v, fmt: str = "{:.1f}") -> str:
    return "n/a" if v is None else fmt.format(v)


def _per_source(report: Mapping, table: str):
    """(source, row key, row) of one table of the robot and the clips passes, in that order."""
    for src in ("robot", "clips"):
        for key, row in (report.get(src) or {}).get(table, {}).items():
            yield src, key, row


def format_report(report: Mapping) -> str:
    """The diagnosis as Markdown tables: detection per class, the future link, the closed loop."""
    lines = ["**1. Detection now** (one box per class at the hand network's threshold, IoU > 0.5; centre error in "
             "1280x720 px)", "", "| source | class | P | R | F | centre px | frames with it |",
             "|---|---|---|---|---|---|---|"]
    for src, hand, m in _per_source(report, "detection"):
        lines.append(f"| {src} | {hand} | {_f(m['precision'])} | {_f(m['recall'])} | {_f(m['f_measure'])} | "
                     f"{_f(m['centre_px'])} | {m['frames_with_truth']} |")
    lines += ["", "**2. Future, open loop**: my_right Δ ahead against the drawn my_right at t+Δ (1280x720 px); "
              "coverage = share of frames with a box; paired = frames both give one", "",
              "| source | window | frames | predicted | coverage | no motion | coverage "
              "| paired: predicted / no motion |",
              "|---|---|---|---|---|---|---|---|"]
    for src, part, m in _per_source(report, "future"):
        lines.append(f"| {src} | {part} | {m['frames']} | {_f(m['pred_px'])} | "
                     f"{_f(m['pred_coverage'], '{:.2f}')} | {_f(m['no_motion_px'])} | "
                     f"{_f(m['no_motion_coverage'], '{:.2f}')} | "
                     f"{_f(m['paired_pred_px'])} / {_f(m['paired_no_motion_px'])} (n={m['paired']}) |")
    if report.get("robot", {}).get("image_y"):
        lines += ["", "Where the drawn boxes' centres fall (fraction of the image height, min / median / max): "
                  + "; ".join(f"{k} robot {v}" + (f", clips {report['clips']['image_y'].get(k)}" if "clips" in report
                                                  else "") for k, v in report["robot"]["image_y"].items())]
        lines += [f"Drawn gripper box centre minus palm (1280x720 px): {report['robot']['box_offset_px']}"]
    if report.get("closed_loop"):
        lines += ["", "**3. Closed loop** (success with its 95 % Wilson interval; progress: trivet cm closer to the "
                  "partner's spot, or the share of objects cleared)", "",
                  "| combination | task | success | progress | right-gripper path error px |", "|---|---|---|---|---|"]
        for row in report["closed_loop"]:
            for task, m in row["tasks"].items():
                rate, n = m.get("success_rate"), m.get("episodes")
                ci = "" if rate is None or not n else " [{:.2f}, {:.2f}]".format(*wilson_interval(rate * n, n))
                lines.append(f"| {row['name']} | {task} | {_f(rate, '{:.2f}')}{ci} | "
                             f"{_f(m.get('progress'), '{:.2f}')} | {_f(m.get('hand_path_error_px'))} |")
    return "\n".join(lines)


__all__ = ["FutureTrack", "clip_pass", "detection_table", "format_report", "robot_and_clip_strip", "robot_camera_pass",
           "wilson_interval"]
