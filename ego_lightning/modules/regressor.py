"""LightningModule of the future regression network r (stage ``regressor``, paper §III-B).

Trains r on K-windows of cached hand-network features (:mod:`ego_lightning.data.features`): batches
``{"inputs": [B, K, C_F, H_F, W_F] (oldest first), "target": [B, C_F, H_F, W_F], ...}``, loss the squared L2
distance ‖r(F_{t-K+1} … F_t) − F_{t+Δ}‖² (summed over C, H, W; mean over the batch), plus ``head_loss_weight`` ×
h's disagreement on F̂ and F_{t+Δ} (:meth:`~ego_lightning.models.future.FutureHandPredictor.head_loss`; not in the
paper, and like the paper's loss it needs no labels: the map's cells that h reads for hands weigh more). With
``future_head``, a copy of h (``predictor.future_head``, its h only) learns beside r to read r's maps: its loss is
its disagreement on F̂ (detached) with h on F_{t+Δ}, no labels either, and it is what reads every future map
(validation, test, the robot). g and h are
frozen and live in the module (``hand_net``), so a regressor checkpoint alone predicts future boxes:
Y_{t+Δ} = h(r([g(X_{t-K+1}), …, g(X_t)])) (:class:`~ego_lightning.models.future.FutureHandPredictor`, the module's
``predictor``).

Evaluation (SPEC §5) on the clips' ground-truth boxes of t+Δ, for the regressor and for the no-motion reference
h(F_t) (today's detections used as the future), each with its own score threshold chosen on the validation clips
(one box per class per frame). Every validation logs ``val/loss``, ``val/loss_no_motion`` (the same loss of F_t),
``val/loss_ratio`` (< 1: r beats standing still in feature space), ``val/f_measure``, ``val/dist_all``,
``val/dist_right`` and the thresholds; the thresholds are buffers, so the best checkpoint carries its own. The
test writes ``predictions/test.jsonl``, ``figures/future_boxes.png`` (Fig. 5-like), logs ``test/*`` and
``test/no_motion/*``, and leaves :attr:`test_report` for ``results.json``. Because SPEC §5 counts each method's
distances on its own (frame, class) pairs, the report adds both methods' distances on the pairs both predict
(``references.no_motion.paired_distances``): there, finding more (and harder) hands than the reference costs nothing.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import Tensor
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from ego_lightning.checkpoints import stamp
from ego_lightning.evaluation.metrics import (
    FrameRecord,
    apply_threshold,
    choose_score_threshold,
    evaluate,
    format_table,
    one_box_per_class,
    paired_distances,
)
from ego_lightning.evaluation.predictions import write_predictions
from ego_lightning.models.future import FutureHandPredictor, make_future_head
from ego_lightning.models.hand_net import HandNet
from ego_lightning.models.regressor import FutureRegressor, build_regressor, hypotheses_loss, squared_l2
from ego_lightning.modules.common import configure_adamw, gather_records, gather_unique, log_future_metrics
from ego_lightning.modules.common import plain as _plain

log = logging.getLogger(__name__)

STAGE = "regressor"
METHOD = "method"
NO_MOTION = "no_motion"


WTA_JUDGES = ("features", "hands")


class FutureRegressorModule(L.LightningModule):
    """r with the frozen hand network; see the module docstring.

    Args:
        k, delta: window length K and horizon Δ (must match the data's).
        regressor: the ``model/regressor`` config node (:class:`ego_lightning.models.regressor.FutureRegressor`).
        hand_net_ckpt: the hand-network checkpoint g and h are taken from (set by the upstream resolver).
        hand_net_config: the hand network's architecture (filled from ``hand_net_ckpt``; a regressor checkpoint
            stores it, so loading one needs no other file).
        optimizer: ``{"lr", "weight_decay"}`` of AdamW; scheduler: ``{"name": "onecycle" | "none", "pct_start"}``.
        score_threshold: fixed threshold for both methods, or null to choose each on the validation clips.
        figure_examples / figure_inputs: rows of the Fig. 5-like figure and input frames shown per row.
        output_dir: where ``predictions/`` and ``figures/`` go (default: the trainer's root dir).
        head_loss_weight: weight of h's disagreement on F̂ and F_{t+Δ} beside the feature loss (0: the paper's loss).
        wta_epsilon: with ``model.regressor.hypotheses`` M > 1, the share of the loss spread over all M
            hypotheses (:func:`~ego_lightning.models.regressor.hypotheses_loss`; the rest goes to the best one).
        wta_judge: which hypothesis is the best of a window: ``features`` (least L2 on the map) or ``hands`` (least
            disagreement of h's reading of it with h's reading of the true future map, so hypotheses specialise in
            where the hands go rather than in the rest of the scene).
        future_head: train a future head, a copy of h reading r's maps (not in the paper; see
            :mod:`ego_lightning.models.future`); r's loss is unchanged. ``future_head_lr_scale``: its learning
            rate as a share of r's (it starts from h's trained weights). ``future_head_windows``: it trains on the
            first n windows of each batch (null: all; on the CPU its step on a whole batch costs more than r's).
        ema_decay: null (the paper: r is evaluated with its trained weights) or d in (0, 1): r keeps an exponential
            moving average of its weights over the training steps (``regressor_ema``, torch's ``AveragedModel``).
            Every validation (so the thresholds chosen there) runs with the average, and every checkpoint holds it as r
            (``predictor.regressor``: what the test, ``eval``, the stage store and the robot read) and the trained
            weights under ``regressor_ema``, swapped back when a fit resumes from it.
    """

    stage = STAGE

    def __init__(
        self,
        k: int = 10,
        delta: int = 30,
        regressor: Mapping[str, Any] | None = None,
        hand_net: HandNet | None = None,
        hand_net_ckpt: str | None = None,
        hand_net_config: Mapping[str, Any] | None = None,
        optimizer: Mapping[str, Any] | None = None,
        scheduler: Mapping[str, Any] | None = None,
        score_threshold: float | None = None,
        threshold_candidates: Sequence[float] | None = None,
        figure_examples: int = 3,
        figure_inputs: int = 3,
        output_dir: str | None = None,
        head_loss_weight: float = 0.0,
        wta_epsilon: float = 0.05,
        wta_judge: str = "features",
        ema_decay: float | None = None,
        future_head: bool = False,
        future_head_lr_scale: float = 0.3,
        future_head_windows: int | None = 4,
    ):
        super().__init__()
        regressor, optimizer, scheduler = _plain(regressor), _plain(optimizer), _plain(scheduler)
        threshold_candidates, hand_net_config = _plain(threshold_candidates), _plain(hand_net_config)
        if hand_net is None:
            if hand_net_config is None:
                raise ValueError("the regressor needs a trained hand network: run it through the pipeline "
                                 "(`python -m ego_lightning.train +experiment=k10`, optionally hand_net_ckpt=PATH)")
            hc = hand_net_config
            hand_net = HandNet.from_config(hc["backbone"], hc["autoencoder"], hc["detector"], hc["image_size"])
        else:
            hand_net_config = {**hand_net.config, "ckpt": hand_net_ckpt}
        self.save_hyperparameters({
            "k": int(k), "delta": int(delta), "regressor": regressor, "hand_net_ckpt": hand_net_ckpt,
            "hand_net_config": hand_net_config, "optimizer": optimizer, "scheduler": scheduler,
            "score_threshold": score_threshold, "threshold_candidates": threshold_candidates,
            "figure_examples": figure_examples, "figure_inputs": figure_inputs, "output_dir": output_dir,
            "head_loss_weight": float(head_loss_weight), "wta_epsilon": float(wta_epsilon),
            "wta_judge": wta_judge, "ema_decay": None if ema_decay is None else float(ema_decay),
            "future_head": bool(future_head), "future_head_lr_scale": float(future_head_lr_scale),
            "future_head_windows": None if future_head_windows is None else int(future_head_windows),
        })
        if future_head_windows is not None and int(future_head_windows) < 1:
            raise ValueError(f"model.future_head_windows must be >= 1 or null, got {future_head_windows}")
        self.future_head_windows = None if future_head_windows is None else int(future_head_windows)
        self.future_head_lr_scale = float(future_head_lr_scale)
        if wta_judge not in WTA_JUDGES:
            raise ValueError(f"model.wta_judge must be one of {WTA_JUDGES}, got {wta_judge!r}")
        self.wta_judge = wta_judge
        if not 0.0 <= float(wta_epsilon) < 1.0:
            raise ValueError(f"model.wta_epsilon must be in [0, 1), got {wta_epsilon}")
        self.wta_epsilon = float(wta_epsilon)
        if float(head_loss_weight) < 0:
            raise ValueError(f"model.head_loss_weight must be >= 0, got {head_loss_weight}")
        self.head_loss_weight = float(head_loss_weight)
        hand_net.requires_grad_(False).eval()
        self.k, self.delta = int(k), int(delta)
        r = build_regressor(hand_net.feature_shape()[0], self.k, regressor)
        self.predictor = FutureHandPredictor(hand_net, r, self.k, self.delta,
                                             future_head=make_future_head(hand_net) if future_head else None)
        self.regressor_ema: AveragedModel | None = None
        self._ema_swapped = False
        if ema_decay is not None:
            if not 0.0 < float(ema_decay) < 1.0:
                raise ValueError(f"model.ema_decay must be in (0, 1) or null, got {ema_decay}")
            self.regressor_ema = AveragedModel(r, multi_avg_fn=get_ema_multi_avg_fn(float(ema_decay)),
                                               use_buffers=True)
            self.regressor_ema.requires_grad_(False)
        self.optimizer_cfg = dict(optimizer or {"lr": 1e-3, "weight_decay": 1e-4})
        self.scheduler_cfg = dict(scheduler or {"name": "onecycle", "pct_start": 0.1})
        self.fixed_threshold = score_threshold
        self.threshold_candidates = list(threshold_candidates) if threshold_candidates else None
        t0 = float(score_threshold) if score_threshold is not None else 0.5
        self.register_buffer("score_threshold", torch.tensor(t0))
        self.register_buffer("no_motion_threshold", torch.tensor(t0))
        self.register_buffer("thresholds_chosen", torch.tensor(score_threshold is not None))
        self.test_report: dict = {}
        self.timing: dict = {}
        self._records: dict[str, dict[str, list]] = {}
        self._nm_val: list[FrameRecord] | None = None

    @property
    def hand_net(self) -> HandNet:
        return self.predictor.hand_net

    @property
    def regressor(self) -> FutureRegressor:
        return self.predictor.regressor

    # ------------------------------------------------------------------------------------------ forward
    def forward(self, inputs: Tensor) -> Tensor:
        """F̂_{t+Δ} ``[B, C_F, H_F, W_F]`` from cached features ``[B, K, C_F, H_F, W_F]`` (oldest first)."""
        return self.predictor.regress(inputs)

    # ------------------------------------------------------------------------------------------ training
    def training_step(self, batch: Mapping[str, Any], batch_idx: int) -> Tensor:
        target = batch["target"]
        b = len(target)
        if self.regressor.hypotheses > 1:
            hyps, logits = self.regressor.forward_hypotheses(batch["inputs"])
            judge = None
            if self.wta_judge == "hands":
                with torch.no_grad():
                    m = hyps.shape[1]
                    judge = self.predictor.head_disagreement(
                        hyps.flatten(0, 1), target.to(hyps.dtype).repeat_interleave(m, 0)).view(b, m)
            loss, selector_loss, best = hypotheses_loss(hyps, logits, target, self.wta_epsilon, judge)
            pred = hyps[torch.arange(b, device=hyps.device), best]
            self.log("train/selector_loss", selector_loss, on_step=False, on_epoch=True, batch_size=b)
            self.log("train/selector_acc", (logits.argmax(1) == best).float().mean(), on_step=False, on_epoch=True,
                     batch_size=b)
        else:
            pred = self(batch["inputs"])
            loss = squared_l2(pred, target)
        self.log("train/loss", loss, on_step=True, on_epoch=True, prog_bar=True, batch_size=b)
        if self.head_loss_weight > 0:
            head = self.predictor.head_loss(pred, target.to(pred.dtype))
            self.log("train/head_loss", head, on_step=False, on_epoch=True, batch_size=b)
            loss = loss + self.head_loss_weight * head
            self.log("train/total_loss", loss, on_step=False, on_epoch=True, batch_size=b)
        if self.predictor.future_head is not None:  # its own parameters: it reads r's map detached
            n = self.future_head_windows or b
            fh = self.predictor.future_head_loss(pred[:n], target[:n].to(pred.dtype))
            self.log("train/future_head_loss", fh, on_step=False, on_epoch=True, prog_bar=True, batch_size=b)
            loss = loss + fh
        if self.regressor.hypotheses > 1:
            loss = loss + selector_loss  # the selector's own parameters: it reads r's maps detached
        return loss

    def configure_optimizers(self):
        params: list = list(self.regressor.parameters())
        if self.predictor.future_head is not None:
            params = [{"params": params}, {"params": [p for p in self.predictor.future_head.parameters()
                                                      if p.requires_grad], "lr_scale": self.future_head_lr_scale}]
        return configure_adamw(self, params, self.optimizer_cfg, self.scheduler_cfg,
                               default_lr=1e-3, default_weight_decay=1e-4, default_pct_start=0.1)

    def on_train_batch_end(self, outputs, batch, batch_idx: int) -> None:
        if self.regressor_ema is not None:
            self.regressor_ema.update_parameters(self.regressor)

    # ------------------------------------------------------------------------------------------ weight average
    def _swap_ema(self) -> None:
        """Exchange r's weights (and buffers) with the average's: called around each validation during fit."""
        ours = [*self.regressor.parameters(), *self.regressor.buffers()]
        avg = [*self.regressor_ema.module.parameters(), *self.regressor_ema.module.buffers()]
        for a, b in zip(ours, avg, strict=True):
            tmp = a.data.clone()
            a.data.copy_(b.data)
            b.data.copy_(tmp)
        self._ema_swapped = not self._ema_swapped

    def on_validation_start(self) -> None:
        # during fit only (a checkpoint loaded to validate already holds the average as r); the average exists once
        # a step has run (n_averaged > 0), so the sanity check before it sees r as built
        if (self.regressor_ema is not None and self.trainer.state.fn == "fit" and not self._ema_swapped
                and int(self.regressor_ema.n_averaged) > 0):
            self._swap_ema()

    def on_validation_end(self) -> None:
        # the module's hook runs after the callbacks': a checkpoint saved in a validation already holds the average
        # as r (on_save_checkpoint leaves it), one saved at the training epoch's end gets it from on_save_checkpoint
        if self._ema_swapped:
            self._swap_ema()

    # ------------------------------------------------------------------------------------------ evaluation
    def on_validation_epoch_start(self) -> None:
        self._records["val"] = {METHOD: [], NO_MOTION: [], "items": []}

    def on_test_epoch_start(self) -> None:
        self._records["test"] = {METHOD: [], NO_MOTION: [], "items": []}

    def validation_step(self, batch, batch_idx: int) -> None:
        self._eval_step(batch, "val", with_no_motion=self._nm_val is None)

    def test_step(self, batch, batch_idx: int) -> None:
        self._eval_step(batch, "test", with_no_motion=True)

    def _eval_step(self, batch, split: str, with_no_motion: bool) -> None:
        x, target = batch["inputs"], batch["target"]
        pred = self(x)
        b = len(target)
        loss, nm_loss = squared_l2(pred, target), squared_l2(x[:, -1], target)
        if split == "test":  # validation losses are computed over the gathered windows at the epoch's end
            self.log(f"{split}/loss", loss, on_epoch=True, batch_size=b)
            self.log(f"{split}/loss_no_motion", nm_loss, on_epoch=True, batch_size=b)
        rec = self._records[split]
        per = ((pred - target) ** 2).flatten(1).sum(1).tolist()
        per_nm = ((x[:, -1] - target) ** 2).flatten(1).sum(1).tolist()
        rec.setdefault("losses", []).extend((str(c), int(f), a, n) for c, f, a, n in
                                            zip(batch["clip_id"], batch["frame"], per, per_nm))
        if "gt" not in batch:
            return
        rec[METHOD] += self._frame_records(batch, pred, future=True)
        if with_no_motion:
            rec[NO_MOTION] += self._frame_records(batch, x[:, -1])
        if split == "test":
            rec["items"] += [{"clip_id": c, "frame": int(f), "target_frame": int(tf), "gt": g, "gt_now": gn}
                             for c, f, tf, g, gn in zip(batch["clip_id"], batch["frame"], batch["target_frame"],
                                                        batch["gt"], batch["gt_now"])]

    def _frame_records(self, batch, features: Tensor, future: bool = False) -> list[FrameRecord]:
        """Records of t+Δ whose ``pred`` holds each class's top detection of h(features) (any score; ``future``: r's
        maps, read by the future head if there is one), in pixels of the clip's own frames."""
        sizes = [(int(w), int(h)) for w, h in batch["image_size"]]
        out = []
        for i, d in enumerate(self.predictor.detect(features, sizes, future=future)):
            top = one_box_per_class(d["boxes"], d["scores"], d["labels"], -math.inf)
            out.append(FrameRecord(batch["clip_id"][i], int(batch["frame"][i]), int(batch["target_frame"][i]),
                                   sizes[i], top, list(batch["gt"][i])))
        return out

    def on_validation_epoch_end(self) -> None:
        rec = self._records.get("val") or {}
        if self._trainer is not None and self.trainer.sanity_checking:
            return  # a few sanity batches must not choose thresholds or the no-motion reference
        losses = gather_unique(self, rec.get("losses", []), key=lambda t: t[:2])  # one per window, every process
        sums, sums_nm = math.fsum(t[2] for t in losses), math.fsum(t[3] for t in losses)
        if losses:
            self.log("val/loss", sums / len(losses), prog_bar=True)
            self.log("val/loss_no_motion", sums_nm / len(losses))
        if sums_nm > 0:
            self.log("val/loss_ratio", sums / sums_nm)
        method = gather_records(self, rec.get(METHOD, []))
        if not method:
            return
        if self._nm_val is None:
            self._nm_val = gather_records(self, rec[NO_MOTION])
        if self.fixed_threshold is None:
            self.score_threshold.fill_(choose_score_threshold(method, self.threshold_candidates))
            self.no_motion_threshold.fill_(choose_score_threshold(self._nm_val, self.threshold_candidates))
            self.thresholds_chosen.fill_(True)
        m = evaluate(apply_threshold(method, float(self.score_threshold)))["metrics"]
        log_future_metrics(self, "val", m)
        self.log("val/score_threshold", float(self.score_threshold))
        self.log("val/no_motion_score_threshold", float(self.no_motion_threshold))

    def on_test_epoch_end(self) -> None:
        rec = self._records.get("test") or {}
        if not rec.get(METHOD):
            log.warning("test: no clip with ground-truth boxes; no metrics")
            return
        if not bool(self.thresholds_chosen):
            log.warning("test: no validation ran with this checkpoint, score thresholds are the default %.2f",
                        float(self.score_threshold))
        thr_m, thr_nm = float(self.score_threshold), float(self.no_motion_threshold)
        method = apply_threshold(rec[METHOD], thr_m)
        no_motion = apply_threshold(rec[NO_MOTION], thr_nm)
        rep_m, rep_nm = evaluate(method), evaluate(no_motion)
        log_future_metrics(self, "test", rep_m["metrics"])
        log_future_metrics(self, "test/no_motion", rep_nm["metrics"])
        out_dir = Path(self.hparams.output_dir or (self.trainer.default_root_dir if self.trainer else "."))
        pred_path = write_predictions(out_dir / "predictions" / "test.jsonl", method, no_motion)
        fig_path = self._figure(out_dir, rec["items"], method)
        name = f"regressor K={self.k}"
        paired = paired_distances(method, no_motion, names=(METHOD, NO_MOTION))
        self.test_report = {
            "metrics": rep_m["metrics"],
            "metrics_per_class": rep_m["metrics_per_class"],
            "references": {NO_MOTION: {"metrics": rep_nm["metrics"], "metrics_per_class": rep_nm["metrics_per_class"],
                                       "score_threshold": thr_nm, "counts": rep_nm["counts"],
                                       "paired_distances": paired}},
            "extra": {
                "k": self.k, "delta": self.delta,
                "score_threshold": thr_m, "no_motion_score_threshold": thr_nm,
                "score_threshold_source": "fixed" if self.fixed_threshold is not None else "validation",
                "counts": rep_m["counts"], "n_frames": rep_m["n_frames"], "n_clips": rep_m["n_clips"],
                "predictions": str(pred_path), "figure": str(fig_path) if fig_path else None,
                "feature_shape": list(self.hand_net.feature_shape()), "image_size": list(self.hand_net.image_size),
                "regressor": {"hidden": self.regressor.hidden_channels, "wide": self.regressor.wide_channels,
                              "wide_kernel": self.regressor.wide_kernel,
                              "parameters": int(sum(p.numel() for p in self.regressor.parameters()))},
            },
            "table": format_table({name: rep_m, "no motion": rep_nm}) + "\n" + _paired_line(paired),
        }

    def _figure(self, out_dir: Path, items: list[dict], method: list[FrameRecord]) -> Path | None:
        """The Fig. 5-like PNG (and TensorBoard image) of a few test windows; None when frames are unavailable."""
        from ego_lightning.evaluation.figures import future_row, pick_examples, save_png, stack_rows

        dm = getattr(self.trainer, "datamodule", None) if self.trainer else None
        n = int(self.hparams.figure_examples)
        if n <= 0 or dm is None or not hasattr(dm, "clip_frames") or not items:
            return None
        by_key = {(r.clip_id, r.frame): r for r in method}
        rows = []
        for it in pick_examples(items, n):
            frames = dm.clip_frames(it["clip_id"])
            t, tf = it["frame"], it["target_frame"]
            shown = sorted({int(v) for v in np.linspace(t - self.k + 1, t,
                                                        min(self.k, int(self.hparams.figure_inputs)))})
            r = by_key[(it["clip_id"], t)]
            fh, fw = frames[t].shape[:2]
            scale = (fw / r.image_size[0], fh / r.image_size[1])
            rows.append(future_row([frames[s] for s in shown], shown, frames[tf], tf, r.pred, it["gt"], scale))
        img = stack_rows(rows)
        path = save_png(out_dir / "figures" / "future_boxes.png", img)
        from lightning.pytorch.loggers import TensorBoardLogger

        for lg in self.loggers if self.trainer else []:
            if isinstance(lg, TensorBoardLogger):
                lg.experiment.add_image("test/future_boxes", torch.from_numpy(img).permute(2, 0, 1),
                                        global_step=self.global_step)
        return path

    # ------------------------------------------------------------------------------------------ checkpoints
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        if self.regressor_ema is not None and not self._ema_swapped:
            # every checkpoint holds the average where r is read from (Lightning saves the best and the last one
            # at the training epoch's end, after the validation's swap is undone); a resumed fit swaps back
            _exchange_ema_keys(checkpoint["state_dict"])
        stamp(checkpoint, STAGE, k=self.k, delta=self.delta, score_threshold=float(self.score_threshold),
              no_motion_threshold=float(self.no_motion_threshold), image_size=list(self.hand_net.image_size),
              feature_shape=list(self.hand_net.feature_shape()),
              hand_net_ckpt=self.hparams.hand_net_config.get("ckpt"))

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        # called before the weights are loaded: a fit resumes training the trained weights, beside their average
        if self.regressor_ema is not None and self._trainer is not None and self.trainer.state.fn == "fit":
            _exchange_ema_keys(checkpoint["state_dict"])


_EMA_PREFIX, _R_PREFIX = "regressor_ema.module.", "predictor.regressor."


def _exchange_ema_keys(state: dict) -> None:
    """Swap, in place, the tensors of r (``predictor.regressor.*``) and of its average (``regressor_ema.module.*``)."""
    for key in [k for k in state if k.startswith(_R_PREFIX)]:
        twin = _EMA_PREFIX + key[len(_R_PREFIX):]
        state[key], state[twin] = state[twin], state[key]


def _paired_line(paired: Mapping[str, Mapping]) -> str:
    """One line comparing both methods' distances on the (frame, class) pairs both have a box for."""
    def fmt(key: str) -> str:
        a, b = paired[key][METHOD], paired[key][NO_MOTION]
        if not a["n"]:
            return f"{key} n/a"
        return f"{key} {a['mean']:.2f} vs {b['mean']:.2f} (n={a['n']})"

    return f"on the pairs both predict (regressor vs no motion): {fmt('dist_all')}, {fmt('dist_right')}"


__all__ = ["STAGE", "FutureRegressorModule"]
