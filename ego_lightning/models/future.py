"""The paper's whole perception, Y_{t+Δ} = h(r(g(X_{t-K+1}), …, g(X_t))), in one module (paper §III-B, Fig. 2).

    features : frames [B, 3, H, W] (uint8, or float in [0, 1])    →  F [B, C_F, H_F, W_F]       (g)
    regress  : window [B, K, C_F, H_F, W_F] (oldest first)        →  F̂_{t+Δ} [B, C_F, H_F, W_F]  (r)
    detect   : F [B, C_F, H_F, W_F], each image's (W, H)          →  per image {"boxes" [N, 4] xyxy in that image's
                                                                      pixels, "scores" [N], "labels" [N] in 1..4} (h)
    predict  : window of features                                →  detect(regress(window))
    head_loss: F̂, F [B, C_F, H_F, W_F]                            →  h's disagreement on the two maps (a scalar)
    future_head_loss: the same                                   →  the future head's disagreement on F̂ with h on F
    step     : one frame (H, W, 3) uint8 RGB or [3, H, W]         →  the future boxes in that frame's pixels, or
                                                                      ``None`` until K frames have been seen
    step_top : the same                                           →  the top box per class only (the robot's use)

:meth:`FutureHandPredictor.rescale` (and :meth:`~FutureHandPredictor.rescale_top` for the top box per class) is the
torch side's only mapping of boxes between the network's plane and an image's own pixels (``ego_lightning.deploy``
has its numpy twin, for a robot without torch). The regressor's training module, the feature cache, the robot's
perception and the streaming predictor (``ego_lightning.predict``) all go through this class, so the data path
exists once.

The future head (optional, not in the paper): a copy of h trained to read r's maps, ``h_Δ``, so that
Y_{t+Δ} = h_Δ(r(...)). r's L2 loss averages the futures it cannot tell apart into a map that h, trained on real
frames only, reads with low scores in the wrong places; h_Δ learns, without labels, what h says on the true future map
F_{t+Δ} from r's F̂ (:meth:`FutureHandPredictor.future_head_loss`). The present (the no-motion reference, the current
detections) is always read by h.
"""

from __future__ import annotations

import copy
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
        future_head: a :class:`HandNet` whose h reads r's maps (see the module docstring; only its h is used),
            or None: h reads them, as in the paper.
    """

    def __init__(self, hand_net: HandNet, regressor: FutureRegressor, k: int, delta: int = 30,
                 score_threshold: float = 0.5, future_head: HandNet | None = None):
        super().__init__()
        self.hand_net, self.regressor = hand_net, regressor
        self.future_head = future_head
        self.k, self.delta, self.score_threshold = int(k), int(delta), float(score_threshold)
        self._bufs: list[Tensor] = []  # two [1, K, C_F, H_F, W_F]; _bufs[0] holds the current window
        self.frames_seen = 0

    @property
    def future_reader(self) -> HandNet:
        """The network whose h reads r's maps: the future head when there is one, else the hand network."""
        return self.future_head if self.future_head is not None else self.hand_net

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

    def detect(self, features: Tensor, image_sizes: Sequence[Sequence[int]] | None = None,
               future: bool = False) -> list[dict[str, Tensor]]:
        """h(features): one detection dict per map, its boxes in pixels of ``image_sizes[i]`` (W, H) (default:
        the network's plane). ``future``: the maps are r's (read by :attr:`future_reader`), else a frame's (h)."""
        dets = (self.future_reader if future else self.hand_net).h(features)
        if image_sizes is None:
            return dets
        if len(image_sizes) != len(dets):
            raise ValueError(f"{len(dets)} feature maps but {len(image_sizes)} image sizes")
        return [self.rescale(d, self.image_size, s) for d, s in zip(dets, image_sizes)]

    def detect_top(self, features: Tensor, image_size: Sequence[int], future: bool = False
                   ) -> dict[str, tuple[list[float], float]]:
        """The top box of each class of one map ``[1, C_F, H_F, W_F]``, in pixels of ``image_size`` (W, H): what
        ``top_per_class(detect(features, [image_size], future)[0])`` gives, found without decoding every default box."""
        net = self.future_reader if future else self.hand_net
        return self.rescale_top(net.top_per_class(features)[0], self.image_size, image_size)

    def predict(self, window: Tensor, image_sizes: Sequence[Sequence[int]] | None = None) -> list[dict[str, Tensor]]:
        """detect(regress(window)): the boxes of frame t+Δ from the features of t-K+1 … t."""
        return self.detect(self.regress(window), image_sizes, future=True)

    def head_loss(self, pred: Tensor, target: Tensor) -> Tensor:
        """How far h's raw outputs on ``pred`` are from h's on ``target`` (both ``[B, C_F, H_F, W_F]``), summed over
        the default boxes and averaged over the batch: KL(target's class distribution ‖ pred's) plus the target's
        hand probability (1 − background) times the smooth-L1 distance of the box regressions. No labels: the target
        is what the frozen h says on the true future map F_{t+Δ}; the gradient reaches ``pred`` only."""
        return self.head_disagreement(pred, target).mean()

    def head_disagreement(self, pred: Tensor, target: Tensor) -> Tensor:
        """:meth:`head_loss` per map: ``[B]``."""
        return _disagreement(self.hand_net, self.hand_net, pred, target)

    def future_head_loss(self, pred: Tensor, target: Tensor) -> Tensor:
        """:meth:`head_loss` with the future head reading ``pred`` (detached: r's gradient never comes from here)
        against the frozen h on ``target``: what trains the future head. Needs one."""
        if self.future_head is None:
            raise RuntimeError("future_head_loss needs a future head (model.future_head=true)")
        return _disagreement(self.hand_net, self.future_head, pred.detach(), target).mean()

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
        return self.detect_top(self.regress(self._bufs[0]), self._last_size, future=True)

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
        if self.future_head is not None:
            self.future_head.eval()  # its h trains with h's BatchNorm statistics
        return self

    def fold_batch_norm(self) -> FutureHandPredictor:
        """For streaming inference: g's and h's BatchNorms folded into their convs
        (:func:`~ego_lightning.models.hand_net.fold_batch_norm`; the same boxes within float rounding, g about
        1.1x faster at batch 1 on the CPU). In place; returns ``self``. Its weights then no longer match a
        checkpoint's keys, so fold a predictor only to run it."""
        from ego_lightning.models.hand_net import fold_batch_norm

        fold_batch_norm(self.hand_net)
        if self.future_head is not None:
            fold_batch_norm(self.future_head)
        return self


def _disagreement(judge: HandNet, reader: HandNet, pred: Tensor, target: Tensor) -> Tensor:
    """Per map ``[B]``: KL(``judge``'s class distribution on ``target`` ‖ ``reader``'s on ``pred``) plus the
    judge's hand probability (1 − background) times the smooth-L1 distance of the box regressions, summed over the
    default boxes. The judge's side carries no gradient."""
    with torch.no_grad():
        want = judge.head_outputs(target)
        p_want = want["cls_logits"].float().softmax(-1)  # [B, A, 1 + classes]
    got = reader.head_outputs(pred)
    log_got = got["cls_logits"].float().log_softmax(-1)
    kl = (p_want * (p_want.clamp_min(1e-8).log() - log_got)).sum(-1)  # [B, A]
    box = nn.functional.smooth_l1_loss(got["bbox_regression"].float(), want["bbox_regression"].float(),
                                       reduction="none").sum(-1)
    return (kl + (1.0 - p_want[..., 0]) * box).sum(1)


def make_future_head(hand_net: HandNet) -> HandNet:
    """A copy of ``hand_net`` to be a :class:`FutureHandPredictor`'s future head: its h (:meth:`HandNet.h_modules`)
    trainable from h's weights, its g frozen (never run: the future head reads r's maps)."""
    head = copy.deepcopy(hand_net).requires_grad_(False).eval()
    for m in head.h_modules():
        m.requires_grad_(True)
    return head


__all__ = ["FutureHandPredictor", "NewestMap", "make_future_head"]
