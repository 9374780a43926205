"""``stats`` (a JSON summary) and ``show`` (a contact sheet) of any folder in the three formats."""

from __future__ import annotations

import logging
from collections import Counter
from pathlib import Path

import cv2
import numpy as np

from ego_lightning.classes import ARMS, HAND_CLASSES, HAND_COLORS_RGB
from ego_lightning.data.errors import BadItems, DataFormatError
from ego_lightning.data.formats import egohands as eh
from ego_lightning.data.formats import robot_logs as rl
from ego_lightning.data.formats import videos as vd

log = logging.getLogger(__name__)


def _summary(values) -> dict:
    a = np.asarray(list(values), dtype=float)
    if a.size == 0:
        return {"min": None, "mean": None, "max": None}
    return {"min": float(a.min()), "mean": float(a.mean()), "max": float(a.max())}


def stats_egohands(root: Path) -> dict:
    videos, report = eh.resolve_boxes(eh.load_metadata(root), root, BadItems(True, "EgoHands frames"))
    per_class = Counter()
    for v in videos:
        for fr in v.frames:
            per_class.update(HAND_CLASSES[lab - 1] for lab in fr.labels.tolist())
    split = eh.split_videos(len(videos), 0)
    return {
        "kind": "egohands",
        "root": str(root),
        "videos": len(videos),
        "frames": sum(len(v.frames) for v in videos),
        "boxes": int(sum(per_class.values())),
        "boxes_per_class": {c: int(per_class[c]) for c in HAND_CLASSES},
        "image_sizes": sorted({f"{v.image_size[0]}x{v.image_size[1]}" for v in videos if v.image_size}),
        "split_videos": {k: len(s) for k, s in split.items()},
        "split": "MainSplit" if len(videos) == 48 else "seeded (not 48 videos)",
        "activities": dict(Counter(v.activity_id for v in videos)),
        "missing_files": report["missing_frames"],
        "unreadable_files": report["unreadable"],
        "dropped_boxes": report["dropped_boxes"],
        "all_frames_dir": str(root / "all_frames") if (root / "all_frames").is_dir() else None,
    }


def stats_videos(root: Path, k: int = 10, delta: int = 30) -> dict:
    clips = vd.read_index(root)
    missing, unreadable, per_class, frames_decoded = [], [], Counter(), {}
    for c in clips:
        try:
            src = vd.clip_source(root, c.clip_id)
        except DataFormatError:
            missing.append(c.clip_id)
            continue
        try:
            n = vd.ClipFrames(src, None, None).num_frames
            if src.is_file():
                cap = cv2.VideoCapture(str(src))
                ok, _ = cap.read()
                cap.release()
                if not ok:
                    raise DataFormatError(src, "video does not decode")
            frames_decoded[c.clip_id] = n
        except DataFormatError:
            unreadable.append(c.clip_id)
        bp = root / "boxes" / f"{c.clip_id}.csv"
        if bp.is_file():
            for boxes in vd.read_boxes(bp).values():
                per_class.update(b["hand"] for b in boxes)
    durations = [c.num_frames / c.fps for c in clips]
    return {
        "kind": "videos",
        "root": str(root),
        "clips": len(clips),
        "frames": int(sum(c.num_frames for c in clips)),
        "tasks": dict(Counter(c.task for c in clips)),
        "duration_s": _summary(durations),
        "boxes_per_class": {c: int(per_class[c]) for c in HAND_CLASSES},
        "frame_count_mismatch": sorted(cid for cid, n in frames_decoded.items()
                                       if n and n != next(c.num_frames for c in clips if c.clip_id == cid)),
        "too_short": {"k": k, "delta": delta,
                      "clips": sorted(c.clip_id for c in clips if c.num_frames < k + delta)},
        "missing_files": missing,
        "unreadable_files": unreadable,
    }


def stats_robot_logs(root: Path) -> dict:
    paths = rl.list_logs(root)
    frames, durations, bad = [], [], []
    uv_range = {arm: [np.inf, np.inf, -np.inf, -np.inf] for arm in ARMS}
    for p in paths:
        try:
            cols = rl.read_log(p)
        except DataFormatError as e:
            bad.append(str(e))
            continue
        frames.append(len(cols["t"]))
        durations.append(float(cols["t"][-1] - cols["t"][0]))
        for arm in ARMS:
            r = uv_range[arm]
            r[0], r[1] = min(r[0], cols[f"{arm}_u"].min()), min(r[1], cols[f"{arm}_v"].min())
            r[2], r[3] = max(r[2], cols[f"{arm}_u"].max()), max(r[3], cols[f"{arm}_v"].max())
    camera = None
    if (root / "camera.json").is_file():
        from ego_lightning.sim.camera import CameraCalibration

        cam = CameraCalibration.from_json(root / "camera.json")
        camera = {"width": cam.width, "height": cam.height}
    return {
        "kind": "robot_logs",
        "root": str(root),
        "logs": len(paths),
        "frames": int(sum(frames)),
        "duration_s": _summary(durations),
        "camera": camera,
        "uv_range": {a: [float(v) for v in r] for a, r in uv_range.items() if np.isfinite(r[0])},
        "unreadable_files": bad,
    }


STATS = {"egohands": stats_egohands, "videos": stats_videos, "robot_logs": stats_robot_logs}


# ----------------------------------------------------------------------------------------------------- show
def draw_boxes(rgb: np.ndarray, boxes: list[dict], thickness: int = 2) -> np.ndarray:
    """Boxes ({"hand", "box"}) drawn in the paper's colours on a copy of ``rgb``."""
    out = rgb.copy()
    for b in boxes:
        x1, y1, x2, y2 = (round(v) for v in b["box"])
        cv2.rectangle(out, (x1, y1), (x2, y2), HAND_COLORS_RGB[b["hand"]], thickness)
    return out


def contact_sheet(tiles: list[tuple[np.ndarray, str]], cols: int = 4, tile_w: int = 320) -> np.ndarray:
    """A grid of captioned RGB tiles, each resized to ``tile_w`` wide."""
    rows = []
    th = max(round(t.shape[0] * tile_w / t.shape[1]) for t, _ in tiles)
    resized = []
    for img, caption in tiles:
        h = round(img.shape[0] * tile_w / img.shape[1])
        tile = np.zeros((th + 18, tile_w, 3), np.uint8)
        tile[:h] = cv2.resize(img, (tile_w, h), interpolation=cv2.INTER_AREA)
        cv2.putText(tile, caption[:48], (3, th + 13), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (255, 255, 255), 1, cv2.LINE_AA)
        resized.append(tile)
    while len(resized) % cols:
        resized.append(np.zeros_like(resized[0]))
    for r in range(0, len(resized), cols):
        rows.append(np.concatenate(resized[r : r + cols], axis=1))
    return np.concatenate(rows, axis=0)


def _legend(width: int) -> np.ndarray:
    bar = np.zeros((22, width, 3), np.uint8)
    x = 5
    for cls in HAND_CLASSES:
        cv2.rectangle(bar, (x, 5), (x + 12, 17), HAND_COLORS_RGB[cls], -1)
        cv2.putText(bar, cls, (x + 16, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
        x += 110
    return bar


def show(kind: str, root: Path, out: Path, n: int = 16, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    tiles: list[tuple[np.ndarray, str]] = []
    if kind == "egohands":
        videos, _ = eh.resolve_boxes(eh.load_metadata(root), root, BadItems(True, "EgoHands frames"))
        pool = [(v, fr) for v in videos for fr in v.frames]
        for i in sorted(rng.choice(len(pool), min(n, len(pool)), replace=False)):
            v, fr = pool[i]
            img = eh.read_rgb(eh.frame_path(root, v.video_id, fr.frame_num))
            boxes = [{"hand": HAND_CLASSES[lab - 1], "box": b} for b, lab in zip(fr.boxes.tolist(), fr.labels.tolist())]
            tiles.append((draw_boxes(img, boxes, max(1, img.shape[1] // 200)), f"{v.video_id} #{fr.frame_num}"))
    elif kind == "videos":
        videos = vd.InteractionVideos(root, skip_bad=True)
        ids = sorted(videos.clips)
        for j in range(n):
            cid = ids[j % len(ids)]
            frames = videos.frames(cid)
            t = int(rng.integers(len(frames)))
            boxes = (videos.boxes(cid) or {}).get(t, [])
            img = frames[t]
            tiles.append((draw_boxes(img, boxes, max(1, img.shape[1] // 200)), f"{cid} {videos.clips[cid].task} t={t}"))
    elif kind == "robot_logs":
        from ego_lightning.sim.camera import CameraCalibration

        cam = CameraCalibration.from_json(root / "camera.json")
        for p in rl.list_logs(root)[:n]:
            cols = rl.read_log(p)
            canvas = np.full((cam.height, cam.width, 3), 40, np.uint8)
            for arm, cls in (("left", "my_left"), ("right", "my_right")):
                pts = np.stack([cols[f"{arm}_u"], cols[f"{arm}_v"]], 1).round().astype(np.int32)
                cv2.polylines(canvas, [pts.reshape(-1, 1, 2)], False, HAND_COLORS_RGB[cls], max(1, cam.width // 300))
            tiles.append((canvas, f"{p.stem} gripper (u, v)"))
    else:
        raise ValueError(f"unknown kind {kind!r}")
    if not tiles:
        raise ValueError(f"nothing to show in {root}")
    sheet = contact_sheet(tiles)
    sheet = np.concatenate([_legend(sheet.shape[1]), sheet], axis=0)
    from ego_lightning.utils.io import atomic_path

    with atomic_path(out) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write {out}")
    return out
