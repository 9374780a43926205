"""What the training modules share: AdamW with an optional one-cycle schedule, and validation records gathered
over every process (DDP), so each rank chooses the same threshold from the whole validation set."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import lightning as L
import torch

from ego_lightning.evaluation.metrics import FrameRecord


def configure_adamw(module: L.LightningModule, params: Iterable[torch.nn.Parameter], optimizer: Mapping[str, Any],
                    scheduler: Mapping[str, Any], default_lr: float, default_weight_decay: float,
                    default_pct_start: float):
    """AdamW over ``params`` (``optimizer``: ``lr``, ``weight_decay``) and, with ``scheduler.name: onecycle``, a
    per-step OneCycleLR over the trainer's estimated steps; ``none`` keeps the learning rate constant. ``params`` may
    be parameter groups (dicts) with an ``lr_scale``: that group's rate is ``lr × lr_scale`` throughout."""
    lr = float(optimizer.get("lr", default_lr))
    groups = list(params)
    if groups and isinstance(groups[0], dict):
        groups = [{**{k: v for k, v in g.items() if k != "lr_scale"}, "lr": lr * float(g.get("lr_scale", 1.0))}
                  for g in groups]
    else:
        groups = [{"params": groups, "lr": lr}]
    opt = torch.optim.AdamW(groups, lr=lr, weight_decay=float(optimizer.get("weight_decay", default_weight_decay)))
    name = str(scheduler.get("name", "onecycle")).lower()
    if name in ("none", "null", "constant"):
        return opt
    if name != "onecycle":
        raise ValueError(f"model.scheduler.name: {name!r} is not one of onecycle, none")
    total = max(1, int(module.trainer.estimated_stepping_batches))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=[g["lr"] for g in groups], total_steps=total,
                                                pct_start=float(scheduler.get("pct_start", default_pct_start)))
    return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}


def plain(obj: Any) -> Any:
    """DictConfig / ListConfig → plain containers (so hyper-parameters pickle and print simply)."""
    from omegaconf import DictConfig, ListConfig, OmegaConf

    if isinstance(obj, (DictConfig, ListConfig)):
        return OmegaConf.to_container(obj, resolve=True)
    return obj


FUTURE_METRICS = ("precision", "recall", "f_measure", "dist_all", "dist_right")


def log_future_metrics(module: L.LightningModule, prefix: str, metrics: Mapping[str, Mapping]) -> None:
    """Log each SPEC §5 metric's mean as ``<prefix>/<key>`` (undefined ones skipped; val F on the progress bar)."""
    for key in FUTURE_METRICS:
        v = (metrics.get(key) or {}).get("mean")
        if v is not None and math.isfinite(v):
            module.log(f"{prefix}/{key}", float(v), prog_bar=key == "f_measure" and prefix == "val")


def _key(r: FrameRecord) -> tuple:
    return (str(r.clip_id), int(r.frame), int(r.target_frame))


def gather_unique(module: L.LightningModule, items: Sequence[Any], key: Callable[[Any], tuple]) -> list[Any]:
    """Every process's ``items``, one per ``key``, sorted by it.

    Under DDP each rank sees its share of the validation set (DistributedSampler pads the last share with
    repeats, which the key removes); all ranks get the same list, so the same threshold and metrics. On one
    process it only sorts."""
    parts: list[Sequence[Any]] = [items]
    trainer = module._trainer
    if trainer is not None and trainer.world_size > 1 and torch.distributed.is_available() \
            and torch.distributed.is_initialized():
        parts = [None] * trainer.world_size  # type: ignore[list-item]
        torch.distributed.all_gather_object(parts, list(items))
    merged: dict[tuple, Any] = {}
    for part in parts:
        for it in part:
            merged.setdefault(key(it), it)
    return [merged[k] for k in sorted(merged)]


def gather_records(module: L.LightningModule, records: Sequence[FrameRecord]) -> list[FrameRecord]:
    """:func:`gather_unique` of frame records, one per (clip, frame, target frame)."""
    return gather_unique(module, records, _key)
