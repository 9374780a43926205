"""``python -m ego_lightning.predict input=<video | frame folder | camera index> ckpt_path=<regressor checkpoint,
run dir, or (backend=onnx) export folder> output=DIR [show_current=true] [backend=torch|onnx]`` — the future hand
boxes of a stream, frame by frame, as they come.

Each input frame is resized once to the network's size (OpenCV, area), pushed through g into the K-slot ring
buffer (one g pass per frame), then r and h give the boxes of frame t+Δ, mapped back to the input's pixels.
Writes, in ``output``:

- ``predictions.jsonl``: one line per input frame: ``{"frame", "target_frame", "image_size": [w, h], "method":
  [{"hand", "box", "score"}], "current": [...] (show_current), "latency_ms"}`` (SPEC §8's record, one box per class
  at the validation threshold), or ``{"frame", "image_size", "warming_up": true}`` until K frames have been seen.
  A live stream adds ``"dropped_before"`` (source frames dropped while the pipeline was busy) and
  ``"window_span_frames"`` (source frames the K-window spans: K − 1 when nothing was dropped).
- ``predictions.mp4``: the input with the future boxes in the class colours (labelled ``+Δ``), the current
  detections in thin lines with ``show_current=true``.
- ``summary.json``: frames, dropped, frames/s, latency p50/p95 (ms, per predicted frame: decode, resize, g, r, h,
  drawing, writing; ``latency_ms`` in the JSONL leaves the decode out).

Both files are written under temporary names and renamed when the stream ends, so an interrupted run leaves no
half file behind under the final name.
"""

from __future__ import annotations

import json
import logging
import time
from collections import deque
from pathlib import Path

import cv2
import hydra
import numpy as np
from omegaconf import DictConfig
from tqdm import tqdm

from ego_lightning import checkpoints
from ego_lightning.classes import HAND_CLASSES
from ego_lightning.config import set_project_root
from ego_lightning.data.stream import open_stream
from ego_lightning.deploy.boxes import rescale_top
from ego_lightning.deploy.runtime import MANIFEST, OnnxFutureHandPredictor
from ego_lightning.evaluation.figures import draw_boxes
from ego_lightning.utils.io import atomic_path, atomic_write_json
from ego_lightning.utils.run import UserError, exit_on_user_error

log = logging.getLogger("ego_lightning.predict")

BACKENDS = ("torch", "onnx")


class _Backend:
    """A streaming predictor (its ``step_top`` / ``current_top`` / ``reset``, ``k``, ``delta``, ``image_size``,
    ``score_threshold``) and where it came from; the top box of each class out (``{class: (xyxy, score)}`` in the
    network's plane)."""

    name = "?"

    def __init__(self, predictor, source):
        self.predictor, self.source = predictor, source
        p = predictor
        self.k, self.delta, self.image_size, self.score_threshold = p.k, p.delta, p.image_size, p.score_threshold

    def reset(self) -> None:
        self.predictor.reset()

    def step(self, frame: np.ndarray):
        return self.predictor.step_top(frame)

    def current(self):
        return self.predictor.current_top()


class TorchBackend(_Backend):
    """A :class:`~ego_lightning.models.future.FutureHandPredictor` from a regressor checkpoint; the top box of each
    class out (``{class: (xyxy, score)}`` in the network's plane)."""

    name = "torch"

    def __init__(self, predictor, source: str = "in memory"):
        super().__init__(predictor.eval(), source)

    @classmethod
    def from_path(cls, ckpt_path, threads: int | None = None) -> TorchBackend:
        import torch

        if threads:
            torch.set_num_threads(int(threads))
        path = Path(str(ckpt_path)).expanduser()
        if path.is_dir() and (path / MANIFEST).is_file():
            raise UserError(f"{path} is an ONNX export folder: run it with backend=onnx")
        source = checkpoints.in_run(path)
        predictor = checkpoints.regressor_from(checkpoints.read(source, expect_stage="regressor"))
        return cls(predictor.fold_batch_norm(), str(source))  # inference only: BatchNorm folded into the convs


class OnnxBackend(_Backend):
    """:class:`~ego_lightning.deploy.runtime.OnnxFutureHandPredictor` on an export folder."""

    name = "onnx"

    def __init__(self, folder, threads: int | None = None):
        path = Path(str(folder)).expanduser()
        if not path.is_dir():
            raise UserError(f"backend=onnx needs an export folder, got {path}; write one with "
                            f"`python -m ego_lightning.export ckpt_path={path} output=DIR`")
        super().__init__(OnnxFutureHandPredictor(path, threads=threads), path)


def make_backend(name: str, ckpt_path, threads: int | None = None):
    if name not in BACKENDS:
        raise UserError(f"backend must be one of {BACKENDS}, got {name!r}")
    return TorchBackend.from_path(ckpt_path, threads) if name == "torch" else OnnxBackend(ckpt_path, threads)


def _boxes(top, net_size, frame_size, threshold: float) -> list[dict]:
    """SPEC §8's box list: the top box of each class (``{class: (xyxy, score)}`` in the network's plane) with a
    score of at least ``threshold``, in pixels of ``frame_size``, in ``HAND_CLASSES`` order: what
    ``one_box_per_class`` keeps of h's whole output (NMS never removes a class's best box)."""
    top = rescale_top(top, net_size, frame_size)
    return [{"hand": c, "box": [float(v) for v in top[c][0]], "score": float(top[c][1])} for c in HAND_CLASSES
            if c in top and top[c][1] >= threshold]


def _label(img: np.ndarray, boxes: list[dict], delta: int) -> None:
    for b in boxes:
        x1, y1 = int(round(b["box"][0])), int(round(b["box"][1]))
        cv2.putText(img, f"+{delta}", (x1 + 1, max(10, y1 + 12)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1,
                    cv2.LINE_AA)


def stream_predictions(cfg: DictConfig) -> dict:
    """The entry point's work: the backend and the stream the config names, then :func:`run_stream`."""
    backend = make_backend(str(cfg.backend), cfg.ckpt_path, cfg.get("threads"))
    stream = open_stream(cfg.input, live=cfg.get("live"), fps=cfg.get("fps"))
    return run_stream(backend, stream, cfg.output, score_threshold=cfg.get("score_threshold"),
                      show_current=bool(cfg.get("show_current", False)), video=bool(cfg.get("video", True)),
                      progress=bool(cfg.get("progress", True)))


def run_stream(backend, stream, output, *, score_threshold: float | None = None, show_current: bool = False,
               video: bool = True, progress: bool = False, quiet: bool = False) -> dict:
    """Predict every frame of ``stream`` (:func:`~ego_lightning.data.stream.open_stream`) with ``backend``
    (:class:`TorchBackend` | :class:`OnnxBackend`), writing the files of the module docstring to ``output``;
    returns the summary."""
    out = Path(str(output)).expanduser()
    out.mkdir(parents=True, exist_ok=True)
    backend.reset()  # a new stream: a new warm-up, never a window spanning two inputs
    w, h = stream.size
    net = tuple(backend.image_size)
    thr = float(backend.score_threshold if score_threshold is None else score_threshold)
    write_video = bool(video)
    say = (lambda *a: None) if quiet else print
    say(f"predict: {stream.kind} {stream.source} ({w}x{h}, {stream.fps:g} fps{', live' if stream.live else ''}) "
        f"-> K={backend.k}, Δ={backend.delta} at {net[0]}x{net[1]} ({backend.name}, {backend.source})")
    latencies: list[float] = []
    window = deque(maxlen=backend.k)  # the source frame numbers in the ring buffer, for a live stream's span
    t_start = time.perf_counter()
    n = 0
    jsonl_path, mp4_path = out / "predictions.jsonl", out / "predictions.mp4"
    try:
        with atomic_path(jsonl_path) as jtmp, open(jtmp, "w") as jf, atomic_path(mp4_path) as vtmp:
            writer = None
            if write_video:
                writer = cv2.VideoWriter(str(vtmp), cv2.VideoWriter_fourcc(*"mp4v"), float(stream.fps), (w, h))
                if not writer.isOpened():
                    raise OSError(f"OpenCV cannot write mp4 to {mp4_path}")
            bar = tqdm(total=stream.expected or None, unit="frame", desc="predict", disable=not progress)
            t_read = time.perf_counter()
            for fr in stream:
                t0 = time.perf_counter()
                decode_ms = (t0 - t_read) * 1000.0  # the source's wait (a live stream's) or decode
                small = fr.image if (w, h) == net else cv2.resize(fr.image, net, interpolation=cv2.INTER_AREA)
                det = backend.step(small)
                window.append(fr.index)
                line: dict = {"frame": fr.index, "image_size": [w, h]}
                future = current = []
                if det is None:
                    line["warming_up"] = True
                else:
                    future = _boxes(det, net, (w, h), thr)
                    line.update({"target_frame": fr.index + backend.delta, "method": future})
                if show_current:
                    current = _boxes(backend.current(), net, (w, h), thr)
                    line["current"] = current
                if stream.live:
                    line["dropped_before"] = fr.dropped_before
                    line["window_span_frames"] = window[-1] - window[0]
                if writer is not None:
                    img = fr.image
                    if current:
                        img = draw_boxes(img, current, thickness=1, label=False)
                    img = draw_boxes(img, future, thickness=2)
                    _label(img, future, backend.delta)
                    writer.write(cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
                ms = (time.perf_counter() - t0) * 1000.0
                line["latency_ms"] = round(ms, 3)
                jf.write(json.dumps(line) + "\n")
                if det is not None:
                    latencies.append(ms + (0.0 if stream.live else decode_ms))
                n += 1
                bar.update(1)
                t_read = time.perf_counter()
            bar.close()
            if writer is not None:
                writer.release()
            if n == 0:
                raise UserError(f"{stream.source}: the stream gave no frame")
        if not write_video:
            mp4_path.unlink(missing_ok=True)
    finally:
        stream.close()
    wall = time.perf_counter() - t_start
    lat = np.asarray(latencies) if latencies else np.asarray([np.nan])
    summary = {"input": stream.source, "kind": stream.kind, "live": stream.live, "backend": backend.name,
               "checkpoint": str(backend.source), "k": backend.k, "delta": backend.delta, "frames": n,
               "predicted_frames": len(latencies), "warming_up_frames": n - len(latencies), "dropped": stream.dropped,
               "input_size": [w, h], "network_size": list(net), "score_threshold": thr, "wall_s": round(wall, 3),
               "frames_per_s": round(n / max(wall, 1e-9), 2),
               "latency_ms": {"p50": float(np.percentile(lat, 50)), "p95": float(np.percentile(lat, 95)),
                              "n": len(latencies), "what": "per predicted frame: decode (not for a live "
                                                           "stream), resize, g, r, h, boxes, drawing, writing"},
               "files": {"jsonl": str(jsonl_path), "mp4": str(mp4_path) if write_video else None}}
    atomic_write_json(out / "summary.json", summary)
    lat50, lat95 = summary["latency_ms"]["p50"], summary["latency_ms"]["p95"]
    say(f"{n} frames ({summary['warming_up_frames']} warming up, {stream.dropped} dropped) in {wall:.2f} s: "
        f"{summary['frames_per_s']:.1f} frames/s; latency p50 {lat50:.1f} ms, p95 {lat95:.1f} ms")
    say(f"wrote {jsonl_path}" + (f" and {mp4_path}" if write_video else ""))
    why = stream.truncated()
    if why:
        raise UserError(f"{stream.source}: {why} (the outputs hold the {n} frames it gave)")
    return summary


@hydra.main(version_base="1.3", config_path="../conf", config_name="predict")
def main(cfg: DictConfig) -> None:
    with exit_on_user_error():
        stream_predictions(cfg)


if __name__ == "__main__":
    set_project_root()
    main()
