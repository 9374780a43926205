"""g's pretraining on where the scene's things are (``+experiment=pretrain_g``): the ImageNet stand-in.

The paper's SSD trunk came from ImageNet and knew objects before it learnt hands; ours cannot be downloaded. This
stage trains g, the hand network's trunk and (``encoder: true``) the auto-encoder's encoder, with a dense head
(:class:`~ego_lightning.models.scene_head.SceneHeatHead`) to mark the centre and size of every object kind and hand
class (CenterNet's focal loss) on the world's object set (:class:`~ego_lightning.data.scene_objects.
SceneObjectsDataModule`). ``+experiment=hand_net_pg`` starts the hand network's g from its checkpoint and keeps it
frozen. Validation and test report, per kind, how far the kind's strongest cell lies from the nearest such thing
(median, 1280×720 px); the checkpoint is chosen by the mean over kinds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import Tensor, nn

from ego_lightning.checkpoints import stamp
from ego_lightning.models.autoencoder import ConvAutoEncoder
from ego_lightning.models.backbones import build_backbone
from ego_lightning.models.scene_head import SceneHeatHead, heat_targets, peak_errors, scene_loss
from ego_lightning.modules.common import configure_adamw, gather_unique, plain

STAGE = "scene_pretrain"


class ScenePretrainModule(L.LightningModule):
    """g (``trunk`` and, with ``encoder``, the auto-encoder's ``encoder``) and a dense ``head`` on its map.

    Args:
        backbone, autoencoder: the hand network's ``model.backbone`` / ``model.autoencoder`` nodes (the same
            presets, so its g fits the hand network: ``load_pretrained_g``).
        encoder: pretrain g whole (trunk and encoder, the head on F) rather than the trunk alone (head on its map).
        image_size: (W, H) of the frames.
        optimizer, scheduler: as the hand network's (AdamW, one-cycle).
    Shapes: images ``[B, 3, H, W]`` uint8 → heat logits ``[B, len(SCENE_CLASSES), H_g, W_g]``.
    """

    stage = STAGE

    def __init__(self, backbone: Mapping[str, Any], autoencoder: Mapping[str, Any], encoder: bool = True,
                 image_size: Sequence[int] = (256, 144), optimizer: Mapping[str, Any] | None = None,
                 scheduler: Mapping[str, Any] | None = None):
        super().__init__()
        backbone, autoencoder, image_size = plain(backbone), plain(autoencoder), plain(image_size)
        optimizer, scheduler = plain(optimizer), plain(scheduler)
        self.save_hyperparameters()
        bb = {k: v for k, v in dict(backbone).items() if k not in ("preset", "default_boxes", "trunk_weights")}
        if "name" not in bb:
            raise ValueError("model.backbone.name is missing (vgg16 or narrow_vgg)")
        back = build_backbone(bb.pop("name"), **bb)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.trunk = back.trunk
        hg, wg = back.trunk_size((self.image_size[1], self.image_size[0]))
        channels = back.out_channels
        self.encoder: nn.Module | None = None
        if encoder:
            ae = ConvAutoEncoder(back.out_channels, **{k: v for k, v in dict(autoencoder).items() if k != "preset"})
            self.encoder = ae.encoder
            hg, wg, channels = (hg + 1) // 2, (wg + 1) // 2, ae.bottleneck_channels
        self.grid = (int(hg), int(wg))
        self.stride = self.image_size[0] / wg
        self.head = SceneHeatHead(channels)
        self.register_buffer("_mean", torch.tensor(back.image_mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("_std", torch.tensor(back.image_std).view(1, 3, 1, 1), persistent=False)
        self.optimizer_cfg = dict(optimizer or {"lr": 2e-3, "weight_decay": 1e-4})
        self.scheduler_cfg = dict(scheduler or {"name": "onecycle", "pct_start": 0.15})
        self._scored: list[tuple[int, str, float]] = []  # (frame index, kind, peak error) of this process
        self.test_report: dict = {}

    def g(self, images: Tensor) -> Tensor:
        """``[B, 3, H, W]`` uint8 (or float in [0, 255]) frames of :attr:`image_size` → g's map
        ``[B, C, H_g, W_g]`` (the targets are drawn on that grid, so another size is an error)."""
        if tuple(images.shape[-2:]) != (self.image_size[1], self.image_size[0]):
            raise ValueError(f"object-set frames are {tuple(images.shape[-2:])} (H, W); this g reads "
                             f"{self.image_size[::-1]}: set data.image_size and model.image_size alike")
        f = self.trunk((images.float() / 255.0 - self._mean) / self._std)
        return self.encoder(f) if self.encoder is not None else f

    def forward(self, images: Tensor) -> tuple[Tensor, Tensor]:
        return self.head(self.g(images))

    def _loss(self, images: Tensor, labels) -> tuple[Tensor, Tensor]:
        logits, size = self(images)
        heat, wh, mask = (t.to(logits.device) for t in heat_targets(labels, self.grid, self.stride))
        return scene_loss(logits, size, heat, wh, mask), logits

    def training_step(self, batch, batch_idx: int) -> Tensor:
        images, labels, _ = batch
        loss, _ = self._loss(images, labels)
        self.log("train/loss", loss, on_step=True, on_epoch=True, prog_bar=True, batch_size=len(labels))
        return loss

    def configure_optimizers(self):
        return configure_adamw(self, self.parameters(), self.optimizer_cfg, self.scheduler_cfg,
                               default_lr=2e-3, default_weight_decay=1e-4, default_pct_start=0.15)

    # ------------------------------------------------------------------------------------------ evaluation
    def on_validation_epoch_start(self) -> None:
        self._scored = []

    on_test_epoch_start = on_validation_epoch_start

    def _eval_step(self, batch, split: str) -> None:
        images, labels, index = batch
        loss, logits = self._loss(images, labels)
        self.log(f"{split}/loss", loss, on_epoch=True, batch_size=len(labels), sync_dist=True)
        logits = logits.detach().cpu()
        for j, i in enumerate(index):
            for name, errs in peak_errors(logits[j:j + 1], labels[j:j + 1], self.stride, self.image_size).items():
                self._scored.append((int(i), name, errs[0]))

    def validation_step(self, batch, batch_idx: int) -> None:
        self._eval_step(batch, "val")

    def test_step(self, batch, batch_idx: int) -> None:
        self._eval_step(batch, "test")

    def _summary(self, split: str) -> tuple[dict[str, float], dict[str, int]]:
        """Per kind the median peak error over every process's frames (gathered, so each rank logs the same) and
        the count; ``"mean"``: the mean of the medians (the monitored ``<split>/peak_px``)."""
        errors: dict[str, list[float]] = {}
        for _, name, err in gather_unique(self, self._scored, key=lambda it: (it[0], it[1])):
            errors.setdefault(name, []).append(err)
        medians = {name: float(np.median(v)) for name, v in sorted(errors.items())}
        for name, m in medians.items():
            self.log(f"{split}/peak_px_{name}", m)
        mean = float(np.mean(list(medians.values()))) if medians else math.nan
        self.log(f"{split}/peak_px", mean, prog_bar=split == "val")
        counts = {name: len(v) for name, v in errors.items()}
        return {**medians, "mean": mean}, {**counts, "mean": sum(counts.values())}

    def on_validation_epoch_end(self) -> None:
        self._summary("val")

    def on_test_epoch_end(self) -> None:
        medians, n = self._summary("test")
        self.test_report = {
            "metrics": {f"peak_px_{k}" if k != "mean" else "peak_px": {"mean": v, "n": n[k]}
                        for k, v in medians.items()},
            "table": "g pretraining, held-out frames: median distance of each kind's strongest cell from the nearest "
                     "such thing (1280x720 px)\n" + "\n".join(f"  {k}: {v:.1f}" for k, v in medians.items()),
        }

    # ------------------------------------------------------------------------------------------ checkpoints
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        stamp(checkpoint, STAGE, parts=["trunk"] + (["encoder"] if self.encoder is not None else []),
              image_size=list(self.image_size))


__all__ = ["STAGE", "ScenePretrainModule"]
