"""``python -m ego_lightning.export ckpt_path=<regressor checkpoint or run dir> format=onnx output=DIR`` — the
perception as ONNX models for ONNX Runtime (:mod:`ego_lightning.deploy`), checked against eager PyTorch.

Writes, atomically, ``g.onnx`` (frames → F), ``rh.onnx`` (the K maps → h's raw outputs on r's F̂_{t+Δ}),
``h.onnx`` (one map → h's raw outputs: the present), ``anchors.npy`` and ``perception.json``
(:mod:`ego_lightning.deploy.runtime`). The ring buffer stays on the caller's side.

Every export ends with a parity check on frames of the synthetic world (a clip of ``parity.frames`` frames at the
network's size, rendered from ``parity.seed``): each graph's raw outputs against eager PyTorch on the same inputs
(within ``parity.tolerance``), and the final boxes of the whole chain (ONNX Runtime + numpy post-processing
against :meth:`~ego_lightning.models.future.FutureHandPredictor.predict`), ranked by score down to the first
tie.
A failed check raises :class:`~ego_lightning.deploy.runtime.ExportError` (exit 2) and leaves no export behind.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
import time
import warnings
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig
from torch import Tensor, nn

from ego_lightning import checkpoints
from ego_lightning.classes import HAND_CLASSES
from ego_lightning.config import set_project_root
from ego_lightning.deploy.runtime import EXPORT_FORMAT, MANIFEST, ExportError, OnnxFutureHandPredictor
from ego_lightning.utils.io import atomic_write_json, json_safe
from ego_lightning.utils.run import UserError, exit_on_user_error

log = logging.getLogger("ego_lightning.export")

FORMATS = ("onnx",)


class _G(nn.Module):
    """frames [1, 3, H, W] float in [0, 1] → F."""

    def __init__(self, predictor):
        super().__init__()
        self.p = predictor

    def forward(self, frames: Tensor) -> Tensor:
        return self.p.features(frames)


class _RH(nn.Module):
    """window [1, K, C_F, H_F, W_F] → h's raw outputs on r(window) (the future head's, when the run has one)."""

    def __init__(self, predictor):
        super().__init__()
        self.p = predictor

    def forward(self, window: Tensor):
        out = self.p.future_reader.head_outputs(self.p.regress(window))
        return out["cls_logits"], out["bbox_regression"]


class _H(nn.Module):
    """F [1, C_F, H_F, W_F] → h's raw outputs."""

    def __init__(self, predictor):
        super().__init__()
        self.p = predictor

    def forward(self, features: Tensor):
        out = self.p.hand_net.head_outputs(features)
        return out["cls_logits"], out["bbox_regression"]


def _export(module: nn.Module, example: Tensor, path: Path, input_name: str, output_names, opset: int) -> None:
    """The TorchScript-based exporter (``dynamo=False``, in torch 2.11 and later): a trace of batch 1 at the
    network's size; its warnings (the legacy exporter, shape checks traced as constants) are expected here."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(module, (example,), str(path), input_names=[input_name], output_names=list(output_names),
                          opset_version=int(opset), dynamo=False, do_constant_folding=True)


def parity_frames(size: tuple[int, int], n: int, seed: int = 0, task: str = "push_trivet") -> np.ndarray:
    """``[n, H, W, 3]`` uint8 frames of one seeded interaction clip at ``size`` (W, H): hands, a partner, objects."""
    from ego_lightning.world import make_interaction_clip

    clip = make_interaction_clip(int(seed), task, max(int(n), 30), size, arrives=True)
    start = max(0, int(clip.info.get("reach_frame") or 0) - int(n) // 2)
    start = min(start, len(clip) - int(n))
    return np.stack([clip.frame(t).image for t in range(start, start + int(n))])


def untied_prefix(scores, rel: float = 1e-5) -> int:
    """How many of the best ``scores`` (sorted, highest first, as h returns them) are ranked without a tie: the
    detections before the first two scores that are equal within ``rel``. Past a tie, the order (and so which of
    the tied boxes NMS keeps) may differ between two equally right implementations."""
    s = np.asarray(scores, dtype=np.float64)
    if len(s) < 2:
        return len(s)
    close = np.abs(np.diff(s)) <= rel * np.maximum(np.abs(s[1:]), 1e-12)
    return int(np.argmax(close)) if close.any() else len(s)


@torch.no_grad()
def check_parity(predictor, folder: Path, frames: np.ndarray, tolerance: float = 1e-4, threads: int | None = None
                 ) -> dict:
    """Eager PyTorch against ONNX Runtime on ``frames`` ``[T, H, W, 3]`` (T > K): the largest absolute difference
    of each graph's raw outputs (the same inputs to both), and whether the final boxes agree (labels, boxes within
    1e-3 of the image side, scores within ``tolerance``), ranked by score down to the first tie of either
    (:func:`untied_prefix`). Raises
    :class:`ExportError` past the tolerance."""
    onnx = OnnxFutureHandPredictor(folder, threads=threads)
    k = predictor.k
    x = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255.0
    feats = predictor.features(x)  # [T, C_F, H_F, W_F]
    diff = {"g": 0.0, "rh": 0.0, "h": 0.0}
    windows = compared = boxes_compared = 0
    box_diff = 0.0
    mismatched = []
    for t in range(frames.shape[0]):
        f_onnx = onnx.features(frames[t])
        diff["g"] = max(diff["g"], float(np.abs(f_onnx - feats[t:t + 1].numpy()).max()))
        head = predictor.hand_net.head_outputs(feats[t:t + 1])
        raw = onnx.head_of_features(feats[t:t + 1].numpy())
        diff["h"] = max(diff["h"], max(float(np.abs(raw[n] - head[n].numpy()).max()) for n in raw))
        if t + 1 < k:
            continue
        window = feats[t + 1 - k:t + 1][None]
        fhat = predictor.regress(window)
        head = predictor.future_reader.head_outputs(fhat)
        raw = onnx.head_of_window(window.numpy())
        diff["rh"] = max(diff["rh"], max(float(np.abs(raw[n] - head[n].numpy()).max()) for n in raw))
        windows += 1
        eager = {k: v.numpy() for k, v in predictor.detect(fhat, future=True)[0].items()}  # predict(window), r run once
        mine = onnx.boxes(raw)
        n = min(untied_prefix(eager["scores"]), untied_prefix(mine["scores"]))
        if n == 0:
            continue
        compared += 1
        boxes_compared += n
        same = (np.array_equal(mine["labels"][:n], eager["labels"][:n]) and
                np.allclose(mine["scores"][:n], eager["scores"][:n], atol=tolerance))
        if same:
            box_diff = max(box_diff, float(np.abs(mine["boxes"][:n] - eager["boxes"][:n]).max()))
            same = box_diff <= 1e-3 * max(predictor.image_size)
        if not same:
            mismatched.append(t)
    report = {"max_abs_diff": diff, "tolerance": float(tolerance), "frames": int(frames.shape[0]),
              "windows": windows, "windows_compared": compared, "boxes_compared": boxes_compared,
              "max_box_diff_px": box_diff,
              "windows_mismatched": mismatched}
    bad = {name: d for name, d in diff.items() if not d <= tolerance}
    if bad or mismatched or not compared:
        raise ExportError(f"{folder}: the ONNX export does not match eager PyTorch: {report}")
    return report


def export_onnx(predictor, output: str | Path, *, opset: int = 17, parity: dict | None = None,
                source: str | None = None) -> dict:
    """Write the export folder ``output`` for a :class:`~ego_lightning.models.future.FutureHandPredictor`
    (checked for parity, then moved into place; an existing folder is replaced only by a checked export).
    ``parity``: ``{"frames", "seed", "task", "tolerance", "threads"}``. Returns the manifest."""
    parity = dict(parity or {})
    predictor = predictor.eval().cpu()
    output = Path(output).expanduser()
    output.parent.mkdir(parents=True, exist_ok=True)
    w, h = predictor.image_size
    c, fh, fw = predictor.hand_net.feature_shape()
    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix=f".{output.name}.", dir=output.parent))
    try:
        with torch.no_grad():
            _export(_G(predictor), torch.rand(1, 3, h, w), tmp / "g.onnx", "frames", ["features"], opset)
            _export(_RH(predictor), torch.rand(1, predictor.k, c, fh, fw), tmp / "rh.onnx", "window",
                    ["cls_logits", "bbox_regression"], opset)
            _export(_H(predictor), torch.rand(1, c, fh, fw), tmp / "h.onnx", "features",
                    ["cls_logits", "bbox_regression"], opset)
            _, anchors, _ = predictor.hand_net.h_raw(torch.zeros(1, c, fh, fw))
        np.save(tmp / "anchors.npy", anchors[0].numpy().astype(np.float32))
        ssd = predictor.hand_net.ssd
        manifest = {
            "format": EXPORT_FORMAT, "k": int(predictor.k), "delta": int(predictor.delta),
            "image_size": [int(w), int(h)], "feature_shape": [int(c), int(fh), int(fw)],
            "classes": list(HAND_CLASSES), "score_threshold": float(predictor.score_threshold),
            "postprocess": {"score_thresh": float(ssd.score_thresh), "nms_thresh": float(ssd.nms_thresh),
                            "topk_candidates": int(ssd.topk_candidates),
                            "detections_per_img": int(ssd.detections_per_img),
                            "weights": [float(v) for v in ssd.box_coder.weights]},
            "files": {"g": "g.onnx", "rh": "rh.onnx", "h": "h.onnx", "anchors": "anchors.npy"},
            "inputs": {"g": "frames [1, 3, H, W] float32 RGB in [0, 1]",
                       "rh": "window [1, K, C_F, H_F, W_F] float32, oldest first",
                       "h": "features [1, C_F, H_F, W_F] float32"},
            "opset": int(opset), "source": source, "torch": torch.__version__,
        }
        atomic_write_json(tmp / MANIFEST, manifest)
        frames = parity_frames((w, h), int(parity.get("frames", predictor.k + 6)), int(parity.get("seed", 0)),
                               str(parity.get("task", "push_trivet")))
        manifest["parity"] = check_parity(predictor, tmp, frames, float(parity.get("tolerance", 1e-4)),
                                          parity.get("threads"))
        manifest["export_s"] = round(time.perf_counter() - t0, 2)
        atomic_write_json(tmp / MANIFEST, json_safe(manifest))
        tmp.chmod(0o755)
        if output.exists():
            old = output.with_name(f".{output.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            output.rename(old)
            tmp.rename(output)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(output)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return manifest


def cached_export(predictor, ckpt_path: str | Path) -> Path:
    """The export folder of a regressor checkpoint, beside it (``<ckpt>.onnx/``): reused when its manifest names
    this checkpoint and is newer than it, else exported (and checked) again."""
    import json

    ckpt = Path(ckpt_path).resolve()
    folder = ckpt.with_suffix(".onnx")
    man = folder / MANIFEST
    if man.is_file() and man.stat().st_mtime >= ckpt.stat().st_mtime:
        try:
            if json.loads(man.read_text()).get("source") == str(ckpt):
                return folder
        except json.JSONDecodeError:
            pass
    log.info("exporting %s to ONNX: %s", ckpt, folder)
    export_onnx(predictor, folder, source=str(ckpt))
    return folder


def run(cfg: DictConfig) -> dict:
    fmt = str(cfg.format)
    if fmt not in FORMATS:
        raise UserError(f"format must be one of {FORMATS}, got {fmt!r}")
    path = checkpoints.in_run(cfg.ckpt_path)
    predictor = checkpoints.regressor_from(checkpoints.read(path, expect_stage="regressor"))
    man = export_onnx(predictor, cfg.output, opset=int(cfg.opset), parity=dict(cfg.parity), source=str(path))
    p = man["parity"]
    print(f"exported {path} (K={man['k']}, {man['image_size'][0]}x{man['image_size'][1]}) to {Path(cfg.output)}")
    print(f"parity against eager PyTorch on {p['frames']} frames: max |diff| g {p['max_abs_diff']['g']:.2e}, "
          f"r+h {p['max_abs_diff']['rh']:.2e}, h {p['max_abs_diff']['h']:.2e} (tolerance {p['tolerance']:.0e}); "
          f"final boxes equal on {p['windows_compared']}/{p['windows']} windows ({p['boxes_compared']} boxes ranked "
          "before any tied score)")
    return man


@hydra.main(version_base="1.3", config_path="../conf", config_name="export")
def main(cfg: DictConfig) -> None:
    with exit_on_user_error():
        run(cfg)


if __name__ == "__main__":
    set_project_root()
    main()
