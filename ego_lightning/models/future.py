"""The paper's whole perception, Y_{t+Δ} = h(r(g(X_{t-K+1}), …, g(X_t))), in one module (paper §III-B, Fig. 2).

    features : frames [B, 3, H, W] (uint8, or float in [0, 1])    →  F [B, C_F, H_F, W_F]       (g)
    regress  : window [B, K, C_F, H_F, W_F] (oldest first)        →  F̂_{t+Δ} [B, C_F, H_F, W_F]  (r)
    detect   : F [B, C_F, H_F, W_F], each image's (W, H)          →  per image {"boxes" [N, 4] xyxy in that image's
                                                                      pixels, "scores" [N], "labels" [N] in 1..4} (h)
    predict  : window of features                                →  detect(regress(window))
    head_loss: F̂, F [B, C_F, H_F, W_F]                            →  h's disagreement on the two maps (a scalar)
    step     : one frame (H, W, 3) uint8 RGB or [3, H, W]         →  the future boxes in that frame's pixels, or
                                                                      ``None`` until K frames have been seen
    step_top : the same                                           →  the top box per class only (the robot's use)

:meth:`FutureHandPredictor.rescale` (and :meth:`~FutureHandPredictor.rescale_top` for the top box per class) is the
torch side's only mapping of boxes between the network's plane and an image's own pixels (``ego_lightning.deploy``
has its numpy twin, for a robot without torch). The regressor's training module, the feature cache, the robot's
perception and the streaming predictor (``ego_lightning.predict``) all go through this class, so the data path
exists once.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor, nn

from ego_lightning.classes import HAND_CLASSES
from ego_lightning.models.hand_net import HandNet
from ego_lightning.models.regressor import FutureRegressor


class NewestMap(nn.Module):
    """The "regressor" of a detector trained on future annotations (the SSD-future baselines): it returns the
    newest map ``[B, K, C, H, W] → [B, C, H, W]``, so h detects on the present frame and its boxes are the future."""

    def forward(self, window: Tensor) -> Tensor:
        return window[:, -1]


class FutureHandPredictor(nn.Module):
    """h ∘ r ∘ g with a K-slot ring buffer of feature maps for frame-by-frame use.

    Args:
        hand_net: the trained hand network (g and h; frozen here).
        regressor: r, taking ``k`` maps.
        k: K, frames per window. delta: Δ, frames ahead (recorded, for the caller's bookkeeping).
        score_threshold: the threshold chosen on validation (used by :meth:`top_per_class` callers).
    """

    def __init__(self, hand_net: HandNet, regressor: FutureRegressor, k: int, delta: int = 30,
                 score_threshold: float = 0.5):
        super().__init__()
        self.hand_net, self.regressor = hand_net, regressor
        self.k, self.delta, self.score_threshold = int(k), int(delta), float(score_threshold)
        self._bufs: list[Tensor] = []  # two [1, K, C_F, H_F, W_F]; _bufs[0] holds the current window
        self.frames_seen = 0

    @property
    def image_size(self) -> tuple[int, int]:
        """(W, H) of the plane g and h work in."""
        return self.hand_net.image_size

    # ------------------------------------------------------------------------------------------ the data path
    def features(self, frames: Tensor) -> Tensor:
        """F = g(frames): ``[B, 3, H, W]`` → ``[B, C_F, H_F, W_F]`` (other sizes are resized by g)."""
        return self.hand_net.g(frames)

    def regress(self, window: Tensor) -> Tensor:
        """F̂_{t+Δ} ``[B, C_F, H_F, W_F]`` from ``[B, K, C_F, H_F, W_F]`` (oldest first)."""
        if window.dim() != 5 or window.shape[1] != self.k:
            raise ValueError(f"window must be [B, K={self.k}, C_F, H_F, W_F] (oldest first), got {tuple(window.shape)}")
        return self.regressor(window)

    def detect(self, features: Tensor, image_sizes: Sequence[Sequence[int]] | None = None) -> list[dict[str, Tensor]]:
        """h(features): one detection dict per map, its boxes in pixels of ``image_sizes[i]`` (W, H) (default:
        the network's plane)."""
        dets = self.hand_net.h(features)
        if image_sizes is None:
            return dets
        if len(image_sizes) != len(dets):
            raise ValueError(f"{len(dets)} feature maps but {len(image_sizes)} image sizes")
        return [self.rescale(d, self.image_size, s) for d, s in zip(dets, image_sizes)]

    def detect_top(self, features: Tensor, image_size: Sequence[int]) -> dict[str, tuple[list[float], float]]:
        """The top box of each class of one map ``[1, C_F, H_F, W_F]``, in pixels of ``image_size`` (W, H): what
        ``top_per_class(detect(features, [image_size])[0])`` gives, found without decoding every default box."""
        return self.rescale_top(self.hand_net.top_per_class(features)[0], self.image_size, image_size)

    def predict(self, window: Tensor, image_sizes: Sequence[Sequence[int]] | None = None) -> list[dict[str, Tensor]]:
        """detect(regress(window)): the boxes of frame t+Δ from the features of t-K+1 … t."""
        return self.detect(self.regress(window), image_sizes)

    def head_loss(self, pred: Tensor, target: Tensor) -> Tensor:
        """How far h's raw outputs on ``pred`` are from h's on ``target`` (both ``[B, C_F, H_F, W_F]``), summed over
        the default boxes and averaged over the batch: KL(target's class distribution ‖ pred's) plus the target's
        hand probability (1 − background) times the smooth-L1 distance of the box regressions. No labels: the target
        is what the frozen h says on the true future map F_{t+Δ}; the gradient reaches ``pred`` only."""
        return self.head_disagreement(pred, target).mean()

    def head_disagreement(self, pred: Tensor, target: Tensor) -> Tensor:
        """:meth:`head_loss` per map: ``[B]``."""
        with torch.no_grad():
            want = self.hand_net.head_outputs(target)
            p_want = want["cls_logits"].float().softmax(-1)  # [B, A, 1 + classes]
        got = self.hand_net.head_outputs(pred)
        log_got = got["cls_logits"].float().log_softmax(-1)
        kl = (p_want * (p_want.clamp_min(1e-8).log() - log_got)).sum(-1)  # [B, A]
        box = nn.functional.smooth_l1_loss(got["bbox_regression"].float(), want["bbox_regression"].float(),
                                           reduction="none").sum(-1)
        return (kl + (1.0 - p_want[..., 0]) * box).sum(1)

    @torch.no_grad()
    def predict_frames(self, frames: Tensor) -> list[dict[str, Tensor]]:
        """The future boxes of ``[B, K, 3, H, W]`` (or ``[K, 3, H, W]``) frames, oldest first, in their pixels."""
        if frames.dim() == 4:
            frames = frames.unsqueeze(0)
        if frames.dim() != 5 or frames.shape[1] != self.k:
            raise ValueError(f"frames must be [B, K={self.k}, 3, H, W] (oldest first), got {tuple(frames.shape)}")
        b, (h, w) = frames.shape[0], frames.shape[-2:]
        feats = self.features(frames.flatten(0, 1))
        return self.predict(feats.view(b, self.k, *feats.shape[1:]), [(w, h)] * b)

    # ------------------------------------------------------------------------------------------ streaming
    def reset(self) -> None:
        """Forget the frames seen: the next :meth:`step` starts a new warm-up."""
        self.frames_seen = 0

    @property
    def warming_up(self) -> bool:
        """True until K frames have been seen since :meth:`reset`: no prediction comes from copies."""
        return self.frames_seen < self.k

    @torch.inference_mode()
    def step(self, frame: np.ndarray | Tensor) -> dict[str, Tensor] | None:
        """Push one frame (the newest) through g into the ring buffer; the future boxes of frame t+Δ in this
        frame's pixels once K frames have been seen, ``None`` before. One g pass per call, no window rebuilt."""
        if not self.push(frame):
            return None
        return self.predict(self._bufs[0], [self._last_size])[0]

    @torch.inference_mode()
    def step_top(self, frame: np.ndarray | Tensor) -> dict[str, tuple[list[float], float]] | None:
        """:meth:`step`, keeping only the top box of each class (:meth:`HandNet.top_per_class`, the same boxes as
        ``top_per_class(step(frame))`` without decoding every default box): ``{class: (xyxy, score)}`` or ``None``
        while warming up."""
        if not self.push(frame):
            return None
        return self.detect_top(self.regress(self._bufs[0]), self._last_size)

    @torch.inference_mode()
    def current_top(self) -> dict[str, tuple[list[float], float]]:
        """The top box of each class on the newest map (:meth:`current_detections`' first box per class)."""
        if not self._bufs or self.frames_seen == 0:
            raise RuntimeError("current_top needs a frame: call push(frame) or step(frame) first")
        return self.detect_top(self._bufs[0][:, -1], self._last_size)

    @torch.inference_mode()
    def push(self, frame: np.ndarray | Tensor) -> bool:
        """One frame (the newest, (H, W, 3) uint8 RGB or [3, H, W]) through g into the ring buffer; True once K
        frames have been seen since :meth:`reset` (a window is ready)."""
        x = torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1) if isinstance(frame, np.ndarray) else frame
        x = x.to(next(self.parameters()).device)
        if x.dim() != 3 or x.shape[0] != 3:
            raise ValueError(f"step takes one RGB frame (H, W, 3) or [3, H, W], got shape {tuple(x.shape)}")
        h, w = x.shape[-2:]
        f = self.features(x[None])  # [1, C_F, H_F, W_F]
        shape = (1, self.k, *f.shape[1:])
        if not self._bufs or tuple(self._bufs[0].shape) != shape:
            self._bufs = [torch.zeros(shape, dtype=f.dtype, device=f.device) for _ in range(2)]
            self.frames_seen = 0
        src, dst = self._bufs
        dst[:, :-1].copy_(src[:, 1:])
        dst[:, -1].copy_(f[0])
        self._bufs.reverse()
        self.frames_seen += 1
        self._last_size = (w, h)
        return not self.warming_up

    @torch.inference_mode()
    def current_detections(self) -> dict[str, Tensor]:
        """h on the newest map of the ring buffer: the boxes of the frame last given to :meth:`step` (in its pixels),
        without another g pass. This is the no-motion reference (the present taken as the future)."""
        if not self._bufs or self.frames_seen == 0:
            raise RuntimeError("current_detections needs a frame: call step(frame) first")
        return self.detect(self._bufs[0][:, -1], [self._last_size])[0]

    # ------------------------------------------------------------------------------------------ boxes
    @staticmethod
    def rescale(det: dict[str, Tensor], from_size: Sequence[int], to_size: Sequence[int]) -> dict[str, Tensor]:
        """``det`` with its boxes mapped from pixels of ``from_size`` (W, H) to pixels of ``to_size``."""
        (fw, fh), (tw, th) = from_size, to_size
        if (int(fw), int(fh)) == (int(tw), int(th)):
            return det
        s = torch.tensor([tw / fw, th / fh, tw / fw, th / fh], dtype=det["boxes"].dtype, device=det["boxes"].device)
        return {**det, "boxes": det["boxes"] * s}

    @staticmethod
    def rescale_top(top: dict[str, tuple[list[float], float]], from_size: Sequence[int], to_size: Sequence[int]
                    ) -> dict[str, tuple[list[float], float]]:
        """:meth:`rescale` for ``{class name: (xyxy box, score)}`` (the top box per class)."""
        (fw, fh), (tw, th) = from_size, to_size
        f = (tw / fw, th / fh, tw / fw, th / fh)
        return {name: ([v * k for v, k in zip(box, f)], score) for name, (box, score) in top.items()}

    @staticmethod
    def top_per_class(det: dict[str, Tensor]) -> dict[str, tuple[list[float], float]]:
        """The top-scoring box of each hand class: ``{class name: (xyxy box, score)}`` (classes without one omitted)."""
        out: dict[str, tuple[list[float], float]] = {}
        for b, s, lab in zip(det["boxes"].tolist(), det["scores"].tolist(), det["labels"].tolist()):
            name = HAND_CLASSES[int(lab) - 1]
            if name not in out or s > out[name][1]:
                out[name] = (b, float(s))
        return out

    def train(self, mode: bool = True):
        super().train(mode)
        self.hand_net.eval()  # g and h are frozen: BatchNorm statistics never move
        return self

    def fold_batch_norm(self) -> FutureHandPredictor:
        """For streaming inference: g's and h's BatchNorms folded into their convs
        (:func:`~ego_lightning.models.hand_net.fold_batch_norm`; the same boxes within float rounding, g about
        1.1x faster at batch 1 on the CPU). In place; returns ``self``. Its weights then no longer match a
        checkpoint's keys, so fold a predictor only to run it."""
        from ego_lightning.models.hand_net import fold_batch_norm

        fold_batch_norm(self.hand_net)
        return self


__all__ = ["FutureHandPredictor", "NewestMap"]
