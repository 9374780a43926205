"""The exported perception run by ONNX Runtime and numpy: what a robot without torch runs.

An export folder (``python -m ego_lightning.export``) holds::

    g.onnx         frames [1, 3, H, W] float32 in [0, 1]  →  F [1, C_F, H_F, W_F]
    rh.onnx        window [1, K, C_F, H_F, W_F] (oldest first)  →  cls_logits [1, A, 5], bbox_regression [1, A, 4]
                   (h's raw outputs on r's F̂_{t+Δ})
    h.onnx         F [1, C_F, H_F, W_F]  →  cls_logits, bbox_regression (h on the present: the current detections)
    anchors.npy    the default boxes [A, 4] (xyxy pixels of the network's plane)
    perception.json  K, Δ, the network's (W, H), the classes, the validated score threshold, the post-processing
                   settings, the files' names, the parity check's figures

:class:`OnnxFutureHandPredictor` keeps the K-slot ring buffer on the caller's side, as
:class:`ego_lightning.models.future.FutureHandPredictor` does in torch: one g run per frame, then r and h.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ego_lightning.deploy.boxes import PostProcess, postprocess, rescale, rescale_top, top_boxes, top_per_class
from ego_lightning.utils.errors import UserError

MANIFEST = "perception.json"
EXPORT_FORMAT = 1
"""Version of the export folder's layout (``perception.json`` ``format``)."""


class ExportError(UserError):
    """An export folder that cannot be used (missing files, another format), or an export that failed its check."""


def read_manifest(folder: str | Path) -> dict:
    """``perception.json`` of an export folder, checked to name files that exist."""
    folder = Path(folder).expanduser()
    path = folder / MANIFEST
    if not path.is_file():
        raise ExportError(f"{folder}: not an ONNX export folder (no {MANIFEST}); write one with "
                          "`python -m ego_lightning.export ckpt_path=<regressor checkpoint> output=DIR`")
    try:
        man = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ExportError(f"{path}: not valid JSON ({e})") from None
    if man.get("format") != EXPORT_FORMAT:
        raise ExportError(f"{path}: export format {man.get('format')!r}, this needs {EXPORT_FORMAT}; export again")
    for key in ("g", "rh", "h", "anchors"):
        f = folder / man["files"][key]
        if not f.is_file():
            raise ExportError(f"{path}: files.{key} names {f}, which does not exist")
    return man


def session(path: Path, threads: int | None = None):
    """An ONNX Runtime CPU session of one model (``threads``: intra-op threads; None: Runtime's default)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    # idle pool threads sleep instead of spinning: they would take the CPU from decoding, drawing, rendering
    # (the same reason the package sets OMP_WAIT_POLICY=PASSIVE for torch)
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    if threads:
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = 1
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])


class OnnxFutureHandPredictor:
    """h ∘ r ∘ g through ONNX Runtime, fed one frame at a time (the interface of
    :class:`~ego_lightning.models.future.FutureHandPredictor`'s streaming half: :meth:`step`, :meth:`push`,
    :meth:`current_detections`, :meth:`reset`, :attr:`warming_up`).

    Frames are (H, W, 3) uint8 RGB of the network's size (:attr:`image_size`): resizing is the caller's
    (``predict`` resizes every input frame once, for both backends). Boxes come back in pixels of ``frame_size``
    (W, H) when given, else of the network's plane.
    """

    def __init__(self, folder: str | Path, threads: int | None = None):
        self.folder = Path(folder).expanduser()
        man = read_manifest(self.folder)
        self.manifest = man
        self.k, self.delta = int(man["k"]), int(man["delta"])
        self.image_size = tuple(int(v) for v in man["image_size"])
        self.classes = list(man["classes"])
        self.score_threshold = float(man["score_threshold"])
        self.post = PostProcess(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in man["postprocess"].items()})
        self.anchors = np.load(self.folder / man["files"]["anchors"]).astype(np.float32)
        self.g = session(self.folder / man["files"]["g"], threads)
        self.rh = session(self.folder / man["files"]["rh"], threads)
        self.h = session(self.folder / man["files"]["h"], threads)
        self._buf: np.ndarray | None = None
        self.frames_seen = 0

    # ------------------------------------------------------------------------------------------ the graphs
    def features(self, frame: np.ndarray) -> np.ndarray:
        """F = g(frame): (H, W, 3) uint8 RGB at the network's size → ``[1, C_F, H_F, W_F]``."""
        w, h = self.image_size
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.shape[:2] != (h, w):
            raise ValueError(f"the ONNX g takes one ({h}, {w}, 3) uint8 RGB frame (the network's size), got "
                             f"{frame.shape}; resize it first")
        x = np.ascontiguousarray(frame.transpose(2, 0, 1)[None], dtype=np.float32) / np.float32(255.0)
        return self.g.run(None, {"frames": x})[0]

    def head_of_window(self, window: np.ndarray) -> dict[str, np.ndarray]:
        """h's raw outputs on r(window): ``{"cls_logits" [1, A, 5], "bbox_regression" [1, A, 4]}``."""
        cls, box = self.rh.run(None, {"window": window})
        return {"cls_logits": cls, "bbox_regression": box}

    def head_of_features(self, features: np.ndarray) -> dict[str, np.ndarray]:
        """h's raw outputs on one map ``[1, C_F, H_F, W_F]``."""
        cls, box = self.h.run(None, {"features": features})
        return {"cls_logits": cls, "bbox_regression": box}

    def boxes(self, head: dict[str, np.ndarray], frame_size=None) -> dict[str, np.ndarray]:
        """Final boxes (``{"boxes", "scores", "labels"}``) from raw outputs, in pixels of ``frame_size`` (W, H)."""
        det = postprocess(head["cls_logits"][0], head["bbox_regression"][0], self.anchors, self.image_size, self.post)
        return rescale(det, self.image_size, frame_size or self.image_size)

    def top(self, head: dict[str, np.ndarray], frame_size=None) -> dict[str, tuple[list[float], float]]:
        """The top box of each class from raw outputs (:func:`~ego_lightning.deploy.boxes.top_boxes`, no NMS), in
        pixels of ``frame_size``: ``{class: (xyxy, score)}``."""
        top = top_boxes(head["cls_logits"][0], head["bbox_regression"][0], self.anchors, self.image_size, self.post,
                        self.classes)
        return rescale_top(top, self.image_size, frame_size or self.image_size)

    # ------------------------------------------------------------------------------------------ streaming
    def reset(self) -> None:
        self.frames_seen = 0

    @property
    def warming_up(self) -> bool:
        return self.frames_seen < self.k

    def push(self, frame: np.ndarray) -> bool:
        """One frame through g into the ring buffer; True once K frames have been seen since :meth:`reset`."""
        f = self.features(frame)
        shape = (1, self.k, *f.shape[1:])
        if self._buf is None or self._buf.shape != shape:
            self._buf = np.zeros(shape, dtype=np.float32)
            self.frames_seen = 0
        self._buf[:, :-1] = self._buf[:, 1:].copy()
        self._buf[:, -1] = f[0]
        self.frames_seen += 1
        return not self.warming_up

    def step(self, frame: np.ndarray, frame_size=None) -> dict[str, np.ndarray] | None:
        """Push ``frame``; the future boxes of frame t+Δ once K frames have been seen, ``None`` before."""
        if not self.push(frame):
            return None
        return self.boxes(self.head_of_window(self._buf), frame_size)

    def step_top(self, frame: np.ndarray, frame_size=None) -> dict[str, tuple[list[float], float]] | None:
        """:meth:`step` keeping the top box of each class only (no NMS): ``{class: (xyxy, score)}`` or ``None``."""
        if not self.push(frame):
            return None
        return self.top(self.head_of_window(self._buf), frame_size)

    def current_top(self, frame_size=None) -> dict[str, tuple[list[float], float]]:
        """The top box of each class on the newest map (the present)."""
        if self._buf is None or self.frames_seen == 0:
            raise RuntimeError("current_top needs a frame: call step(frame) first")
        return self.top(self.head_of_features(np.ascontiguousarray(self._buf[:, -1])), frame_size)

    def current_detections(self, frame_size=None) -> dict[str, np.ndarray]:
        """h on the newest map of the ring buffer (the present)."""
        if self._buf is None or self.frames_seen == 0:
            raise RuntimeError("current_detections needs a frame: call step(frame) first")
        return self.boxes(self.head_of_features(np.ascontiguousarray(self._buf[:, -1])), frame_size)

    def top_per_class(self, det: dict[str, np.ndarray]) -> dict[str, tuple[list[float], float]]:
        return top_per_class(det, self.classes)


__all__ = ["EXPORT_FORMAT", "MANIFEST", "ExportError", "OnnxFutureHandPredictor", "read_manifest", "session"]
