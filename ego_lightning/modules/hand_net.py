"""LightningModule of the hand representation network f = h ∘ g (stage ``hand_net``).

Trains :class:`ego_lightning.models.hand_net.HandNet` on EgoHands batches ``(images [B, 3, H, W] in [0, 1],
targets [{"boxes", "labels", "video_id", "frame_num", ...}])`` with SSD's multibox loss, and evaluates
current-frame detection with the paper's metrics (SPEC §5): at most one box per class per frame above a score
threshold, P / R / F at IoU > 0.5 per clip (= EgoHands video) as mean ± std, per class and overall; VOC mAP@0.5
as an extra. The score threshold is chosen on the validation frames at every validation (or fixed by
``score_threshold``) and saved in the checkpoint, so the test of the best checkpoint uses the threshold chosen
with its own weights.

Logged: ``train/loss`` (+ ``train/loss_bbox``, ``train/loss_cls``), ``val/loss``, ``val/f_measure`` (the checkpoint
monitor), ``val/precision``, ``val/recall``, ``val/map50``, ``val/score_threshold``, the same under ``test/``, and
TensorBoard images of validation predictions in the class colours (ground truth in white).
After ``trainer.test`` the attribute :attr:`HandNetModule.test_report` holds ``metrics``, ``metrics_per_class`` and
``extra`` for ``results.json``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from typing import Any

import lightning as L
import torch
from torch import Tensor

from ego_lightning.checkpoints import stamp
from ego_lightning.classes import HAND_CLASSES, HAND_COLORS_RGB
from ego_lightning.evaluation.metrics import (
    FrameRecord,
    apply_threshold,
    choose_score_threshold,
    evaluate,
    map50,
    one_box_per_class,
)
from ego_lightning.models.hand_net import HandNet, ImageDecoder
from ego_lightning.modules.common import configure_adamw, gather_records
from ego_lightning.modules.common import plain as _plain

log = logging.getLogger(__name__)

STAGE = "hand_net"


class HandNetModule(L.LightningModule):
    """Hand network training / evaluation.

    Args:
        backbone, autoencoder: the ``model/backbone`` and ``model/autoencoder`` config nodes.
        detector: default boxes (``aspect_ratios`` per source map, ``min_ratio`` / ``max_ratio`` or ``scales``,
            ``square_pixels``) and torchvision SSD settings (``nms_thresh``, ``detections_per_img``, ...).
        image_size: (W, H) network input (``${scale.image_size}``).
        optimizer: ``{"lr", "weight_decay"}`` of AdamW; scheduler: ``{"name": "onecycle" | "none", "pct_start"}``.
        score_threshold: fixed detection threshold, or null to choose it on validation (SPEC §5).
        threshold_candidates: thresholds tried on validation (default 0.05 … 0.95).
        log_images: how many validation images to draw to TensorBoard per validation.
        warm_start: ``{"bypass_epochs", "recon_epochs", "recon_weight"}``. Trained from scratch, the ten extra layers
            of the auto-encoder keep SSD from learning on a CPU schedule (the README's hand-network deviations give
            the figures). So the first ``bypass_epochs`` train trunk and heads with the auto-encoder
            left out (trunk → source layers), the next ``recon_epochs`` train the auto-encoder alone to
            reconstruct the trunk map, and the rest train everything on the detection loss plus
            ``recon_weight`` × the reconstruction loss. Validation and test always run the full f = h∘g, so the
            best checkpoint is one with the auto-encoder. All zeros: plain end-to-end training.
        image_recon_weight: > 0 (off by default; not in the paper's training): a small decoder from F to the image at
            a quarter of its size (:class:`~ego_lightning.models.hand_net.ImageDecoder`, used only in training)
            adds this × its error to the joint phase's loss, with gradients into g. Trained for hands alone, a
            trunk from scratch keeps little of the objects, where the paper's ImageNet-initialised SSD kept them
            in F ("what objects/hands are currently in the scene and where they are", §III-B). Tried at the default
            scale, it does not place the trivet better (README); kept for that measurement.
        pretrained_lr_scale: the learning rate of the parts of g that come pretrained (``model.backbone.trunk_weights``:
            the trunk, and the auto-encoder's encoder when the file holds one) as a fraction of ``optimizer.lr``;
            0 freezes them, their BatchNorm statistics included, so that learning hands does not wash out what
            they know of the objects. 1 (the default) trains them as the rest.
        hand_net, hand_net_ckpt: a trained network to start from (``pipeline.upstream.hand_net`` of a fine-tuning
            experiment, e.g. ``hand_net_future1``); null trains from scratch.
        pretrained_g: the ``pretrain_g`` checkpoint that ``model.backbone.trunk_weights: stage`` stands for (the
            pipeline's ``pretrained_g`` upstream gives it, as in ``+experiment=hand_net_pg``).
    """

    stage = STAGE

    @staticmethod
    def checkpoint_hparams(hp: dict) -> dict:
        """The hyper-parameters that rebuild this module around a checkpoint's weights (``eval``): where g started
        (``backbone.trunk_weights``, e.g. a pretraining run that may be pruned since) is not read again, since the
        state dict holds g, and nothing is frozen."""
        backbone = dict(hp.get("backbone") or {})
        if "trunk_weights" not in backbone:
            return hp
        backbone.pop("trunk_weights")
        return {**hp, "backbone": backbone, "pretrained_lr_scale": 1.0, "pretrained_g": None}

    def __init__(
        self,
        backbone: Mapping[str, Any],
        autoencoder: Mapping[str, Any],
        detector: Mapping[str, Any],
        image_size: Sequence[int] = (256, 144),
        optimizer: Mapping[str, Any] | None = None,
        scheduler: Mapping[str, Any] | None = None,
        score_threshold: float | None = None,
        threshold_candidates: Sequence[float] | None = None,
        log_images: int = 4,
        warm_start: Mapping[str, Any] | None = None,
        image_recon_weight: float = 0.0,
        pretrained_lr_scale: float = 1.0,
        hand_net: HandNet | None = None,
        hand_net_ckpt: str | None = None,
        pretrained_g: str | None = None,
    ):
        super().__init__()
        backbone, autoencoder, detector = _plain(backbone), _plain(autoencoder), _plain(detector)
        if dict(backbone).get("trunk_weights") == "stage":  # g starts from the pipeline's pretrain_g run
            if not pretrained_g:
                raise ValueError("model.backbone.trunk_weights=stage needs g's pretraining stage: run "
                                 "+experiment=hand_net_pg (pipeline.upstream.pretrained_g), or give a file path")
            backbone = {**dict(backbone), "trunk_weights": str(pretrained_g)}
        image_size, optimizer, scheduler = _plain(image_size), _plain(optimizer), _plain(scheduler)
        threshold_candidates, warm_start = _plain(threshold_candidates), _plain(warm_start)
        self.save_hyperparameters(ignore=["hand_net"])
        ws = dict(warm_start or {})
        self.bypass_epochs = int(ws.get("bypass_epochs", 0))
        self.recon_epochs = int(ws.get("recon_epochs", 0))
        self.recon_weight = float(ws.get("recon_weight", 0.0))
        self.net = HandNet.from_config(backbone, autoencoder, detector, image_size)
        self.image_recon_weight = float(image_recon_weight)
        if self.image_recon_weight < 0:
            raise ValueError(f"model.image_recon_weight must be >= 0, got {image_recon_weight}")
        self.image_decoder = (ImageDecoder(self.net.feature_shape()[0]) if self.image_recon_weight > 0 else None)
        if hand_net is not None:  # fine-tuning (the SSD-future baselines): start from the upstream's weights
            try:
                self.net.load_state_dict(hand_net.state_dict())
            except RuntimeError as e:
                raise ValueError(f"the upstream hand network {hand_net_ckpt} does not fit this architecture: "
                                 f"{str(e)[:300]}") from None
        self.pretrained_lr_scale = float(pretrained_lr_scale)
        if self.pretrained_lr_scale < 0:
            raise ValueError(f"model.pretrained_lr_scale must be >= 0, got {pretrained_lr_scale}")
        if self.pretrained_lr_scale != 1 and not self.net.pretrained_parts:
            raise ValueError(f"model.pretrained_lr_scale={pretrained_lr_scale} needs a pretrained g: set "
                             "model.backbone.trunk_weights")
        if self.pretrained_lr_scale == 0:
            for part in self.net.pretrained_parts:
                part.requires_grad_(False)
        self.optimizer_cfg = dict(optimizer or {"lr": 2e-3, "weight_decay": 5e-4})
        self.scheduler_cfg = dict(scheduler or {"name": "onecycle", "pct_start": 0.15})
        self.fixed_threshold = score_threshold
        self.threshold_candidates = list(threshold_candidates) if threshold_candidates else None
        self.log_images = int(log_images)
        # Chosen on validation; a buffer so that it is saved with (and restored from) the checkpoint.
        self.register_buffer("score_threshold",
                             torch.tensor(float(score_threshold if score_threshold is not None else 0.5)))
        self.test_report: dict = {}
        self._records: dict[str, list[FrameRecord]] = {"val": [], "test": []}
        self._shown: list[tuple[Tensor, dict, list[dict]]] = []

    # ------------------------------------------------------------------------------------------ forward
    def forward(self, images: Tensor) -> list[dict[str, Tensor]]:
        """Detections ``[{"boxes" [N, 4], "scores" [N], "labels" [N]}]`` of images ``[B, 3, H, W]``."""
        return self.net(images)

    # ------------------------------------------------------------------------------------------ training
    def training_phase(self, epoch: int | None = None) -> str:
        """``"bypass"`` | ``"recon"`` | ``"joint"`` for an epoch (see ``warm_start``)."""
        e = self.current_epoch if epoch is None else epoch
        if e < self.bypass_epochs:
            return "bypass"
        return "recon" if e < self.bypass_epochs + self.recon_epochs else "joint"

    def training_step(self, batch, batch_idx: int) -> Tensor:
        images, targets = batch
        b = images.shape[0]
        phase = self.training_phase()
        if phase == "recon":
            recon = self.net.reconstruction_loss(images)
            self.log("train/loss_recon", recon, on_step=False, on_epoch=True, batch_size=b)
            return recon
        self.net.body.bypass_autoencoder = phase == "bypass"
        try:
            losses = self.net.loss(images, targets)
        finally:
            self.net.body.bypass_autoencoder = False
        loss = losses["bbox_regression"] + losses["classification"]
        if phase == "joint" and self.recon_weight > 0 and (self.bypass_epochs or self.recon_epochs):
            recon = self.net.reconstruction_loss(images)
            self.log("train/loss_recon", recon, on_step=False, on_epoch=True, batch_size=b)
            loss = loss + self.recon_weight * recon
        if phase == "joint" and self.image_decoder is not None:
            image_recon = self.image_decoder.loss(self.net.g(images), self.net.normalized_input(images))
            self.log("train/loss_image", image_recon, on_step=False, on_epoch=True, batch_size=b)
            loss = loss + self.image_recon_weight * image_recon
        self.log("train/loss", loss, on_step=True, on_epoch=True, prog_bar=True, batch_size=b)
        self.log("train/loss_bbox", losses["bbox_regression"], on_step=False, on_epoch=True, batch_size=b)
        self.log("train/loss_cls", losses["classification"], on_step=False, on_epoch=True, batch_size=b)
        return loss

    def on_train_epoch_start(self) -> None:
        self._hold_frozen_parts()

    def on_validation_model_train(self) -> None:
        super().on_validation_model_train()
        self._hold_frozen_parts()

    def _hold_frozen_parts(self) -> None:
        if self.pretrained_lr_scale == 0:
            for part in self.net.pretrained_parts:
                part.eval()  # a frozen part keeps its BatchNorm statistics too

    def configure_optimizers(self):
        groups = self.parameters()  # one group, as a checkpoint's optimizer state of a plain run expects
        if self.pretrained_lr_scale != 1:
            held = [p for part in self.net.pretrained_parts for p in part.parameters()]
            ids = {id(p) for p in held}
            groups = [{"params": [p for p in self.parameters() if id(p) not in ids]}]
            if self.pretrained_lr_scale > 0:
                groups.append({"params": held, "lr_scale": self.pretrained_lr_scale})
        return configure_adamw(self, groups, self.optimizer_cfg, self.scheduler_cfg,
                               default_lr=2e-3, default_weight_decay=5e-4, default_pct_start=0.15)

    # ------------------------------------------------------------------------------------------ evaluation
    def validation_step(self, batch, batch_idx: int) -> None:
        self._eval_step(batch, batch_idx, "val")

    def test_step(self, batch, batch_idx: int) -> None:
        self._eval_step(batch, batch_idx, "test")

    def on_validation_epoch_start(self) -> None:
        self._records["val"] = []
        self._shown = []

    def on_test_epoch_start(self) -> None:
        self._records["test"] = []

    def _eval_step(self, batch, batch_idx: int, split: str) -> None:
        images, targets = batch
        losses, dets = self.net.loss_and_detections(images, targets)
        loss = losses["bbox_regression"] + losses["classification"]
        self.log(f"{split}/loss", loss, on_epoch=True, batch_size=images.shape[0], sync_dist=True)
        w, h = self.net.image_size
        for i, (d, t) in enumerate(zip(dets, targets)):
            rec = frame_record(d, t, (w, h), i)
            self._records[split].append(rec)
            if split == "val" and len(self._shown) < self.log_images:
                self._shown.append((images[i].detach().cpu(), t, rec.pred))

    def on_validation_epoch_end(self) -> None:
        recs = gather_records(self, self._records["val"])
        if not recs:
            return
        thr = self.fixed_threshold
        if thr is None:
            thr = choose_score_threshold(top_per_class(recs), self.threshold_candidates)
        self.score_threshold.fill_(float(thr))
        rep = self._report(recs, float(thr))
        self._log_report("val", rep)
        self._log_images(float(thr))

    def on_test_epoch_end(self) -> None:
        recs = self._records["test"]
        if not recs:
            return
        thr = float(self.score_threshold)
        rep = self._report(recs, thr)
        self._log_report("test", rep)
        self.test_report = {
            "metrics": rep["metrics"],
            "metrics_per_class": rep["metrics_per_class"],
            "extra": {
                "score_threshold": thr,
                "score_threshold_source": "fixed" if self.fixed_threshold is not None else "validation",
                "map50": rep["map50"]["map50"],
                "ap50_per_class": rep["map50"]["ap_per_class"],
                "counts": rep["counts"],
                "n_frames": rep["n_frames"],
                "n_clips": rep["n_clips"],
                "image_size": list(self.net.image_size),
                "feature_shape": list(self.net.feature_shape()),
            },
        }

    @staticmethod
    def _report(recs: list[FrameRecord], thr: float) -> dict:
        rep = evaluate(apply_threshold(recs, thr))
        rep["map50"] = map50(recs)
        return rep

    def _log_report(self, split: str, rep: dict) -> None:
        m = rep["metrics"]
        vals = {
            f"{split}/f_measure": m["f_measure"]["mean"],
            f"{split}/precision": m["precision"]["mean"],
            f"{split}/recall": m["recall"]["mean"],
            f"{split}/map50": rep["map50"]["map50"],
            f"{split}/score_threshold": float(self.score_threshold),
        }
        for hand, pc in rep["metrics_per_class"].items():
            vals[f"{split}/f_measure_{hand}"] = pc["f_measure"]["mean"]
        for k, v in vals.items():
            v = float(v) if v is not None else math.nan
            self.log(k, 0.0 if math.isnan(v) else v, prog_bar=k.endswith("f_measure"))

    def _log_images(self, thr: float) -> None:
        if not self._shown or self.trainer is None:
            return
        from lightning.pytorch.loggers import TensorBoardLogger

        tbs = [lg for lg in self.loggers if isinstance(lg, TensorBoardLogger)]
        if not tbs:
            return
        from torchvision.utils import make_grid

        pics = [draw_detections(img, t, [p for p in pred if p["score"] >= thr]) for img, t, pred in self._shown]
        grid = make_grid(torch.stack(pics), nrow=2, padding=2)
        for tb in tbs:
            tb.experiment.add_image("val/predictions", grid, global_step=self.global_step)

    # ------------------------------------------------------------------------------------------ checkpoints
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        stamp(checkpoint, STAGE, score_threshold=float(self.score_threshold), image_size=list(self.net.image_size),
              feature_shape=list(self.net.feature_shape()))


# ---------------------------------------------------------------------------------------------- helpers
def frame_record(det: Mapping[str, Tensor], target: Mapping[str, Any], image_size, i: int = 0) -> FrameRecord:
    """A current-frame :class:`FrameRecord` (``frame == target_frame``) with *all* detections as ``pred``."""
    boxes, scores, labels = (det[k].detach().float().cpu() for k in ("boxes", "scores", "labels"))
    pred = [
        {"hand": HAND_CLASSES[int(lab) - 1], "box": [float(v) for v in b], "score": float(s)}
        for b, s, lab in zip(boxes.tolist(), scores.tolist(), labels.tolist())
    ]
    gb = torch.as_tensor(target["boxes"]).reshape(-1, 4).tolist()
    gl = torch.as_tensor(target["labels"]).reshape(-1).tolist()
    gt = [{"hand": HAND_CLASSES[int(lab) - 1], "box": [float(v) for v in b]} for b, lab in zip(gb, gl)]
    clip = str(target.get("video_id", target.get("image_id", "clip")))
    frame = int(target.get("frame_num", i))
    return FrameRecord(clip, frame, frame, (int(image_size[0]), int(image_size[1])), pred, gt)


def top_per_class(records: Sequence[FrameRecord]) -> list[FrameRecord]:
    """Records keeping only each class's top-scoring prediction: the one box ``one_box_per_class`` can pick at
    any threshold, so the threshold search gives the same answer on far fewer boxes."""
    from dataclasses import replace

    out = []
    for r in records:
        if not r.pred:
            out.append(r)
            continue
        best = one_box_per_class(
            [p["box"] for p in r.pred], [p["score"] for p in r.pred],
            [HAND_CLASSES.index(p["hand"]) + 1 for p in r.pred], -math.inf,
        )
        out.append(replace(r, pred=best))
    return out


def draw_detections(image: Tensor, target: Mapping[str, Any], pred: Sequence[dict]) -> Tensor:
    """uint8 ``[3, H, W]`` picture of ``image`` ([3, H, W] in [0, 1]): ground truth in white, predictions in
    the class colours (``HAND_COLORS_RGB``) with class and score."""
    from torchvision.utils import draw_bounding_boxes

    img = (image.clamp(0, 1) * 255).to(torch.uint8)
    gt = torch.as_tensor(target["boxes"]).reshape(-1, 4).float()
    if len(gt):
        img = draw_bounding_boxes(img, gt, colors=[(255, 255, 255)] * len(gt), width=1)
    if pred:
        boxes = torch.tensor([p["box"] for p in pred], dtype=torch.float32)
        img = draw_bounding_boxes(
            img, boxes, labels=[f"{p['hand']} {p['score']:.2f}" for p in pred],
            colors=[HAND_COLORS_RGB[p["hand"]] for p in pred], width=2,
        )
    return img


