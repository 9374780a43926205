"""Write the synthetic egocentric world in the real on-disk formats (SPEC §2, §3), and cache it.

``generate(kind, scale, seed, out_dir)`` writes ``out_dir/<kind>/`` (kind: egohands | videos | robot_logs |
robot_frames) atomically: the folder appears only when complete, so an interrupted generation is redone, never mistaken
for complete. ``ensure_synthetic`` does the same once per (kind's version, its scale values, data seed) under
the data cache, with a file lock so that parallel sweep jobs generate it once.

Each kind reads ``scale.name``, ``scale.image_size`` and its own subtree of the scale node: ``scale.egohands``
(``frames_per_video``), ``scale.videos`` (``clips``, ``clip_frames``), ``scale.robot_logs`` (``logs``,
``log_frames``), ``scale.robot_frames`` (``episodes``, ``every``); :func:`kind_version` names the generator and
writer it depends on. So more interaction clips, or a new clip generator, leave the EgoHands set (and the hand
networks trained on it) alone.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from filelock import FileLock
from omegaconf import DictConfig, OmegaConf
from tqdm.auto import tqdm

from ego_lightning.classes import HAND_CLASSES, TASKS
from ego_lightning.data.formats import egohands as eh
from ego_lightning.data.formats import robot_logs as rl
from ego_lightning.data.formats import videos as vd
from ego_lightning.utils.io import atomic_dir, atomic_write_json

log = logging.getLogger(__name__)

KINDS = ("egohands", "videos", "robot_logs", "robot_frames")
FORMAT_VERSIONS = {"egohands": "1", "videos": "2", "robot_logs": "1", "robot_frames": "1"}
"""Bump a kind's entry when its writer here (or the format module it writes with) changes the bytes it writes."""
EGOHANDS_VIDEO_FRAMES = 2700  # frames per EgoHands video (90 s at 30 fps), as the real dataset
FUTURE_OFFSET = 30  # Δ of the future annotations: the all-frames folder holds f - Δ of each labelled frame f
VIEWER_PAIRS = (("B", "S"), ("S", "B"), ("H", "T"), ("T", "H"))
COMMON_SCALE_KEYS = ("name", "image_size")
"""The scale keys every kind reads, beside its own subtree ``scale[kind]``."""
JPEG_QUALITY = 95


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r}: expected one of {KINDS}")


def _scale_dict(scale: str | Mapping | DictConfig, kind: str) -> dict:
    """What ``kind``'s generator reads of a scale (a name or the whole scale node): ``{"name", "image_size",
    kind: {...}}``, resolved to plain containers."""
    _check_kind(kind)
    if isinstance(scale, str):
        from ego_lightning.config import load_scale

        scale = load_scale(scale)
    if not isinstance(scale, DictConfig):
        scale = OmegaConf.create(dict(scale))
    scale = OmegaConf.to_container(scale, resolve=True)
    missing = [k for k in (*COMMON_SCALE_KEYS, kind) if k not in scale]
    if missing:
        raise ValueError(f"scale config lacks keys {missing} (the {kind} generator reads name, image_size and "
                         f"the {kind} subtree)")
    if not isinstance(scale[kind], dict):
        raise TypeError(f"scale.{kind} must be a mapping of the {kind} generator's settings, got {scale[kind]!r}")
    return {**{k: scale[k] for k in COMMON_SCALE_KEYS}, kind: scale[kind]}


def kind_version(kind: str) -> str:
    """The version of what writes ``kind``: its generator's version and its format writer's (FORMAT_VERSIONS).

    egohands: ``world.EGOHANDS_VERSION``; videos: ``world.CLIPS_VERSION``; robot_logs:
    ``sim.operator.GENERATOR_VERSION``; robot_frames: ``sim.robot_camera.ROBOT_CAMERA_VERSION`` and
    ``world.PARTNER_VERSION`` (their partner is scripted by the interaction clips). It names the kind's cache folder
    and is recorded in its GENERATED.json.
    """
    _check_kind(kind)
    if kind == "robot_logs":
        from ego_lightning.sim import operator

        return f"operator-{operator.GENERATOR_VERSION}-f{FORMAT_VERSIONS[kind]}"
    if kind == "robot_frames":
        from ego_lightning import world
        from ego_lightning.sim import robot_camera

        return f"{robot_camera.ROBOT_CAMERA_VERSION}+{world.PARTNER_VERSION}-f{FORMAT_VERSIONS[kind]}"
    from ego_lightning import world

    gen = world.EGOHANDS_VERSION if kind == "egohands" else world.CLIPS_VERSION
    return f"{gen}-f{FORMAT_VERSIONS[kind]}"


def _imwrite(path: Path, rgb: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]):
        raise OSError(f"could not write {path}")


def _boxes_of(polygons: dict[str, np.ndarray], size: tuple[int, int]) -> list[dict]:
    out = []
    for cls in HAND_CLASSES:
        if cls in polygons:
            box = eh.polygon_to_box(np.asarray(polygons[cls], np.float32), size)
            if box is not None:
                out.append({"hand": cls, "box": [float(v) for v in box]})
    return out


# ----------------------------------------------------------------------------------------------------- writers
def write_egohands(out: Path, scale: dict, seed: int) -> None:
    """48 videos (4 activities x 3 locations x 4 viewer/partner pairs) in the official layout."""
    from ego_lightning.world import ACTIVITIES, LOCATIONS, make_egohands_video

    size = tuple(scale["image_size"])
    n_lab = int(scale["egohands"]["frames_per_video"])
    rng = np.random.default_rng([seed, 1])
    videos = []
    combos = [(a, loc, pair) for a in ACTIVITIES for loc in LOCATIONS for pair in VIEWER_PAIRS]
    for act, loc, (viewer, partner) in tqdm(combos, desc="egohands videos", leave=False):
        vid = f"{act}_{loc}_{viewer}_{partner}"
        ep = make_egohands_video(int(rng.integers(2**31)), act, loc, EGOHANDS_VIDEO_FRAMES, size)
        nums = np.sort(rng.choice(np.arange(FUTURE_OFFSET + 1, EGOHANDS_VIDEO_FRAMES + 1), n_lab, replace=False))
        frames = []
        for num in nums.tolist():
            fr = ep.frame(num - 1)  # frame_num is 1-based
            _imwrite(out / eh.LABELLED_DIR / vid / eh.FRAME_NAME.format(num), fr.image)
            frames.append((num, fr.polygons))
            past = ep.frame(num - 1 - FUTURE_OFFSET)
            _imwrite(out / "all_frames" / vid / eh.FRAME_NAME.format(num - FUTURE_OFFSET), past.image)
        eh.write_polygons(out / eh.LABELLED_DIR / vid / "polygons.mat", frames)
        videos.append({
            "video_id": vid,
            "partner_video_id": f"{act}_{loc}_{partner}_{viewer}",
            "ego_viewer_id": viewer,
            "partner_id": partner,
            "location_id": loc,
            "activity_id": act,
            "frames": frames,
        })
    eh.write_metadata(out / "metadata.mat", videos)


def clip_specs(scale: dict, seed: int) -> list[tuple[str, str, int, int]]:
    """``(clip_id, task, num_frames, clip_seed)`` of each interaction clip :func:`write_videos` writes for
    ``scale`` and ``seed``: the probe (:mod:`ego_lightning.data.probe`) labels the same clips without drawing."""
    lo, hi = scale["videos"]["clip_frames"]
    rng = np.random.default_rng([seed, 2])
    specs = []
    for i in range(int(scale["videos"]["clips"])):
        n = int(rng.integers(lo, hi + 1))
        specs.append((f"clip_{i:03d}", TASKS[i % len(TASKS)], n, int(rng.integers(2**31))))
    return specs


def objects_of(context: dict) -> list[dict]:
    """The rows of ``objects/<clip_id>.csv`` for one frame's annotation context: the table objects in view."""
    return [{"object_id": i, "kind": o["kind"], "box": o["box"]}
            for i, o in enumerate(context["objects"]) if o.get("box") is not None]


def write_videos(out: Path, scale: dict, seed: int, clip_format: str = "mp4") -> None:
    """``scale.videos.clips`` interaction clips of both tasks as mp4 (or frame folders), with the evaluation
    boxes of the hands (``boxes/``) and of the table objects (``objects/``)."""
    from ego_lightning.world import make_interaction_clip

    size = tuple(scale["image_size"])
    clips = []
    for clip_id, task, n, clip_seed in tqdm(clip_specs(scale, seed), desc="interaction clips", leave=False):
        ep = make_interaction_clip(clip_seed, task, n, size)
        boxes, objects = {}, {}
        if clip_format == "mp4":
            path = out / "clips" / f"{clip_id}.mp4"
            path.parent.mkdir(parents=True, exist_ok=True)
            writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, size)
            if not writer.isOpened():
                raise OSError(f"OpenCV cannot write mp4 to {path}; use clip_format='frames'")
        for t in range(n):
            fr = ep.frame(t)
            if clip_format == "mp4":
                writer.write(cv2.cvtColor(fr.image, cv2.COLOR_RGB2BGR))
            else:
                _imwrite(out / "clips" / clip_id / vd.CLIP_FRAME_NAME.format(t), fr.image)
            boxes[t] = _boxes_of(fr.polygons, size)
            objects[t] = objects_of(fr.context)
        if clip_format == "mp4":
            writer.release()
        vd.write_boxes(out / "boxes" / f"{clip_id}.csv", boxes)
        vd.write_objects(out / "objects" / f"{clip_id}.csv", objects)
        clips.append(vd.ClipInfo(clip_id, task, 30.0, n))
    vd.write_index(out, clips)


def write_robot_logs(out: Path, scale: dict, seed: int, params=None) -> None:
    """``scale.robot_logs.logs`` operator-motion logs of the Baxter URDF in PyBullet, and the head camera's
    ``camera.json``. ``params``: an :class:`ego_lightning.sim.operator.OperatorParams` other than the default (for
    studies such as ``scripts/operator_pace_study.py``; the data kinds' cache always uses the default)."""
    from ego_lightning.sim.baxter import Baxter
    from ego_lightning.sim.camera import baxter_head_camera
    from ego_lightning.sim.operator import OperatorParams, generate_operator_log

    w, h = scale["image_size"]
    camera = baxter_head_camera(int(w), int(h))
    camera.to_json(out / "camera.json")
    rng = np.random.default_rng([seed, 3])
    robot = Baxter(table=False)
    try:
        n_frames = int(scale["robot_logs"]["log_frames"])
        for i in tqdm(range(int(scale["robot_logs"]["logs"])), desc="robot logs", leave=False):
            cols = generate_operator_log(int(rng.integers(2**31)), n_frames, 30, camera, robot,
                                         params=params or OperatorParams())
            rl.write_log(out / "logs" / f"log_{i:03d}.csv", cols)
    finally:
        robot.close()


ROBOT_FRAME_SEEDS = range(0, 1000)
"""Episode seeds the labelled robot frames may come from: evaluation episodes are seeds 1000 and up."""


def write_robot_frames(out: Path, scale: dict, seed: int) -> None:
    """Labelled robot-camera frames in the EgoHands layout (the paper's "extra labelled frames", SPEC §2.1): every
    ``scale.robot_frames.every``-th frame of ``scale.robot_frames.episodes`` oracle + IK episodes per task (the robot
    following the demonstrator; ``episode_frames`` long, or the labelled episodes' length when absent:
    ``sim.episode.LABELLED_EPISODES``, which also fixes their clearing plan), one "video" per
    episode, ``activity_id`` the task, ``location_id`` "ROBOT". Episode seeds come from :data:`ROBOT_FRAME_SEEDS`
    (never an evaluation episode's)."""
    from ego_lightning.sim.baxter import Baxter
    from ego_lightning.sim.episode import demonstration_frames

    size = tuple(scale["image_size"])
    cfg = scale["robot_frames"]
    n, every = int(cfg["episodes"]), int(cfg["every"])
    first = int(seed) * n
    seeds = range(first, first + n)
    if seeds[-1] not in ROBOT_FRAME_SEEDS:
        raise ValueError(f"robot_frames: episode seeds {first}..{seeds[-1]} reach the evaluation episodes (>= 1000)")
    videos = []
    robot = Baxter()
    try:
        for task, ep in tqdm([(t, s) for t in TASKS for s in seeds], desc="robot frames", leave=False):
            vid = f"ROBOT_{task}_{ep:03d}"
            frames = []
            for t, image, polygons in demonstration_frames(robot, task, ep, every=every, image_size=size,
                                                           num_frames=cfg.get("episode_frames")):
                _imwrite(out / eh.LABELLED_DIR / vid / eh.FRAME_NAME.format(t + 1), image)
                frames.append((t + 1, polygons))
            eh.write_polygons(out / eh.LABELLED_DIR / vid / "polygons.mat", frames)
            videos.append({"video_id": vid, "partner_video_id": "none", "ego_viewer_id": "R", "partner_id": "P",
                           "location_id": "ROBOT", "activity_id": task, "frames": frames})
    finally:
        robot.close()
    eh.write_metadata(out / "metadata.mat", videos)


WRITERS = {"egohands": write_egohands, "videos": write_videos, "robot_logs": write_robot_logs,
           "robot_frames": write_robot_frames}


def generate(kind: str, scale: str | Mapping, seed: int, out_dir: str | Path, **kwargs: Any) -> Path:
    """Write ``out_dir/<kind>`` atomically and return it. ``kind="all"`` writes all three."""
    if kind == "all":
        for k in KINDS:
            generate(k, scale, seed, out_dir, **kwargs)
        return Path(out_dir)
    if kind not in WRITERS:
        raise ValueError(f"unknown kind {kind!r}: expected one of {KINDS} or 'all'")
    sc = _scale_dict(scale, kind)
    target = Path(out_dir) / kind
    t0 = time.perf_counter()
    with atomic_dir(target) as tmp:
        WRITERS[kind](tmp, sc, seed, **kwargs)
        atomic_write_json(tmp / "GENERATED.json", {"version": kind_version(kind), "kind": kind, "scale": sc,
                                                     "seed": seed})
    log.info("generated synthetic %s (scale %s, seed %d) in %.1f s -> %s", kind, sc["name"], seed,
             time.perf_counter() - t0, target)
    return target


def cache_key(scale: str | Mapping, seed: int, kind: str) -> str:
    """Folder name of ``kind``'s cached dataset: :func:`kind_version`, scale name, data seed and a hash of what
    its content depends on (``image_size`` and ``scale[kind]``; each writer draws from its own seeded stream), so
    e.g. more interaction clips leave the EgoHands set (and hand networks) alone."""
    sc = _scale_dict(scale, kind)
    digest = hashlib.sha1(json.dumps({"image_size": sc["image_size"], kind: sc[kind]}, sort_keys=True).encode())
    return f"{kind}-{kind_version(kind)}-{sc['name']}-seed{seed}-{digest.hexdigest()[:8]}"


def _cached_folder(kind: str, scale: str | Mapping, seed: int, data_dir: str | Path) -> Path:
    """Where :func:`ensure_synthetic` keeps ``kind`` (``<data_dir>/synthetic/<cache key>/<kind>``)."""
    return Path(data_dir) / "synthetic" / cache_key(scale, seed, kind) / kind


def is_generated(kind: str, scale: str | Mapping = "default", seed: int = 0, data_dir: str | Path = "data") -> bool:
    """Whether :func:`ensure_synthetic` would find ``kind`` already generated (and so generate nothing)."""
    return (_cached_folder(kind, scale, seed, data_dir) / "GENERATED.json").is_file()


def _generate_in_background(kind: str, scale: dict, seed: int, data_dir: str, done) -> None:
    import torch

    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    logging.basicConfig(level=logging.INFO, format="[%(asctime)s][%(name)s][%(levelname)s] - %(message)s")
    _, secs = ensure_synthetic(kind, scale, seed, data_dir, return_seconds=True)
    done.put(secs)


class BackgroundGeneration:
    """:func:`ensure_synthetic` of one kind in a spawned process of one thread, so that data a later step needs is
    drawn while this process trains on the other core (the interaction clips while the hand network trains: the
    hand network's training gains little from a second thread). Safe beside any other caller: the kind's file lock
    makes one of them generate and the others wait, and a failed background generation leaves nothing behind, so
    the caller's own :func:`ensure_synthetic` generates it again and raises its error in the foreground.
    """

    def __init__(self, kind: str, scale: str | Mapping = "default", seed: int = 0, data_dir: str | Path = "data"):
        import multiprocessing as mp

        _check_kind(kind)
        ctx = mp.get_context("spawn")
        self._done = ctx.SimpleQueue()
        self.process = ctx.Process(target=_generate_in_background, name=f"generate-{kind}", daemon=True,
                                   args=(kind, _scale_dict(scale, kind), int(seed), str(data_dir), self._done))
        saved = os.environ.get("TQDM_DISABLE")
        os.environ["TQDM_DISABLE"] = "1"  # the child's progress bar would garble the training's: it logs instead
        try:
            self.process.start()
        finally:
            if saved is None:
                del os.environ["TQDM_DISABLE"]
            else:
                os.environ["TQDM_DISABLE"] = saved
        log.info("generating synthetic %s in the background (pid %d)", kind, self.process.pid)

    def join(self) -> float:
        """Wait for the process; the seconds it spent generating (0 when it found the data generated or failed)."""
        self.process.join()
        return float(self._done.get()) if not self._done.empty() else 0.0


def ensure_synthetic(kind: str, scale: str | Mapping = "default", seed: int = 0, data_dir: str | Path = "data",
                     return_seconds: bool = False):
    """The cached synthetic ``kind`` folder for (kind version, scale, seed), generated on first use.

    Returns the folder (and the seconds spent generating, 0 when cached, with ``return_seconds``).
    """
    target = _cached_folder(kind, scale, seed, data_dir)
    root = target.parent
    secs = 0.0
    if not (target / "GENERATED.json").is_file():
        root.mkdir(parents=True, exist_ok=True)
        with FileLock(str(root / f".{kind}.lock")):
            if not (target / "GENERATED.json").is_file():
                log.info("generating synthetic %s into %s (first use of this scale and data seed)", kind, target)
                t0 = time.perf_counter()
                generate(kind, scale, seed, root)
                secs = time.perf_counter() - t0
    return (target, secs) if return_seconds else target
