"""LightningModules of the paper's future-box baselines (§IV-B), on windows of detection logs.

All read :class:`ego_lightning.data.detections.DetectionWindowDataModule` batches and are evaluated exactly as the
regressor is (SPEC §5): each method's top box per class at any score, a score threshold chosen on the validation
clips (the no-motion reference, the stage-1 detections of t, gets its own), ``predictions/test.jsonl``, a
Fig. 5-like figure and the same ``results.json`` keys (:attr:`FutureBoxesModule.test_report`).

- :class:`HandsOnlyModule` (``+experiment=hands_only``): the hand network's logged boxes of the last K frames →
  seven fully connected layers → the boxes of t+Δ; trained on the logs alone (the logged boxes of t+Δ are the
  target, as r is trained on g's map of t+Δ, so no label is used). It also fits a ridge regression on the same
  inputs and reports both on validation (``extra.ridge``), so an under-trained net shows.
- :class:`HandCraftedModule` (``+experiment=hand_crafted``): KAZE finds the task objects
  (:class:`~ego_lightning.models.kaze.KazeObjectFinder`, its looks learned from training frames' object boxes;
  only the image at test time), the hands are the logged boxes of t; a 20-d state of hand-object offsets → five
  fully connected layers → the boxes of t+Δ.
- :class:`FutureSSDModule` (``+experiment=ssd_future1`` / ``ssd_future2``): no training of its own; the SSD that
  the upstream stage trained on future annotations detects on frame t, and those boxes are its t+Δ
  (``data.method_logs_dir``). Fitting it only chooses its threshold on validation.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch import Tensor

from ego_lightning.checkpoints import read as read_checkpoint
from ego_lightning.checkpoints import stamp
from ego_lightning.data.detections import decode_frame
from ego_lightning.evaluation.metrics import (
    FrameRecord,
    apply_threshold,
    choose_score_threshold,
    evaluate,
    format_table,
    paired_distances,
)
from ego_lightning.evaluation.predictions import write_predictions
from ego_lightning.models.future_boxes import STATE_DIM, BoxMLP, box_loss, hand_object_state, pick_objects, to_scores
from ego_lightning.modules.common import configure_adamw, gather_records, log_future_metrics
from ego_lightning.modules.common import plain as _plain

log = logging.getLogger(__name__)

METHOD, NO_MOTION = "method", "no_motion"


def hand_net_threshold(hand_net_ckpt: str | None, default: float = 0.5) -> float:
    """The stage-1 hand network's validation threshold (its checkpoint's ``score_threshold`` buffer)."""
    if not hand_net_ckpt:
        return default
    state = read_checkpoint(hand_net_ckpt, expect_stage="hand_net").get("state_dict") or {}
    v = state.get("score_threshold")
    return float(v) if v is not None else default


class FutureBoxesModule(L.LightningModule):
    """What the baselines share: evaluation of future boxes against the clips' boxes of t+Δ (module docstring).

    Subclasses implement :meth:`predict_boxes` (box dicts with scores per window, in the clip's pixels).

    Args:
        k, delta: window length and horizon (must match the data's).
        score_threshold: a fixed threshold for both methods, or null to choose each on the validation clips.
        threshold_candidates: thresholds tried on validation (default 0.05 … 0.95).
        figure_examples: rows of the Fig. 5-like test figure. output_dir: where predictions/ and figures/ go.
    """

    stage = "future_boxes"
    label = "baseline"

    def __init__(self, k: int, delta: int, score_threshold: float | None = None,
                 threshold_candidates: Sequence[float] | None = None, figure_examples: int = 3,
                 output_dir: str | None = None):
        super().__init__()
        self.k, self.delta = int(k), int(delta)
        self.fixed_threshold = score_threshold
        self.threshold_candidates = list(_plain(threshold_candidates)) if threshold_candidates else None
        self.figure_examples, self.output_dir = int(figure_examples), output_dir
        t0 = float(score_threshold) if score_threshold is not None else 0.5
        self.register_buffer("score_threshold", torch.tensor(t0))
        self.register_buffer("no_motion_threshold", torch.tensor(t0))
        self.register_buffer("thresholds_chosen", torch.tensor(score_threshold is not None))
        self.test_report: dict = {}
        self.timing: dict = {}
        self._records: dict[str, dict[str, list]] = {}
        self._nm_val: list[FrameRecord] | None = None

    # ------------------------------------------------------------------------------------------ to implement
    def predict_boxes(self, batch: Mapping[str, Any]) -> list[list[dict]]:
        """Per window of the batch, the predicted boxes of t+Δ (box dicts with ``score``, at most one per class)."""
        raise NotImplementedError

    def extra_report(self) -> dict:
        """What the subclass adds to ``results.json``'s ``extra``."""
        return {}

    # ------------------------------------------------------------------------------------------ evaluation
    def _frame_records(self, batch: Mapping[str, Any], boxes: Sequence[Sequence[dict]]) -> list[FrameRecord]:
        return [FrameRecord(batch["clip_id"][i], int(batch["frame"][i]), int(batch["target_frame"][i]),
                            tuple(batch["image_size"][i]), list(boxes[i]), list(batch["gt"][i]))
                for i in range(len(boxes))]

    def on_validation_epoch_start(self) -> None:
        self._records["val"] = {METHOD: [], NO_MOTION: [], "items": []}

    def on_test_epoch_start(self) -> None:
        self._records["test"] = {METHOD: [], NO_MOTION: [], "items": []}

    def validation_step(self, batch, batch_idx: int) -> None:
        self._eval_step(batch, "val", with_no_motion=self._nm_val is None)

    def test_step(self, batch, batch_idx: int) -> None:
        self._eval_step(batch, "test", with_no_motion=True)

    def _eval_step(self, batch, split: str, with_no_motion: bool) -> None:
        if "gt" not in batch:
            return
        rec = self._records[split]
        rec[METHOD] += self._frame_records(batch, self.predict_boxes(batch))
        if with_no_motion:
            rec[NO_MOTION] += self._frame_records(batch, batch["now"])
        if split == "test":
            rec["items"] += [{"clip_id": c, "frame": int(f), "target_frame": int(tf), "gt": g, "gt_now": gn}
                             for c, f, tf, g, gn in zip(batch["clip_id"], batch["frame"], batch["target_frame"],
                                                        batch["gt"], batch["gt_now"])]

    def on_validation_epoch_end(self) -> None:
        if self._trainer is not None and self.trainer.sanity_checking:
            return  # a few sanity batches must not choose thresholds
        rec = self._records.get("val") or {}
        method = gather_records(self, rec.get(METHOD, []))
        if not method:
            return
        if self._nm_val is None:  # the reference does not change between epochs: its threshold is chosen once
            self._nm_val = gather_records(self, rec[NO_MOTION])
            if self.fixed_threshold is None:
                self.no_motion_threshold.fill_(choose_score_threshold(self._nm_val, self.threshold_candidates))
        if self.fixed_threshold is None:
            self.score_threshold.fill_(choose_score_threshold(method, self.threshold_candidates))
            self.thresholds_chosen.fill_(True)
        m = evaluate(apply_threshold(method, float(self.score_threshold)))["metrics"]
        log_future_metrics(self, "val", m)
        self.log("val/score_threshold", float(self.score_threshold))

    def on_test_epoch_end(self) -> None:
        rec = self._records.get("test") or {}
        if not rec.get(METHOD):
            log.warning("test: no clip with ground-truth boxes; no metrics")
            return
        if not bool(self.thresholds_chosen):
            log.warning("test: no validation ran with this checkpoint, score thresholds are the default %.2f",
                        float(self.score_threshold))
        thr_m, thr_nm = float(self.score_threshold), float(self.no_motion_threshold)
        method, no_motion = apply_threshold(rec[METHOD], thr_m), apply_threshold(rec[NO_MOTION], thr_nm)
        rep_m, rep_nm = evaluate(method), evaluate(no_motion)
        log_future_metrics(self, "test", rep_m["metrics"])
        log_future_metrics(self, "test/no_motion", rep_nm["metrics"])
        out_dir = Path(self.output_dir or (self.trainer.default_root_dir if self._trainer is not None else "."))
        pred_path = write_predictions(out_dir / "predictions" / "test.jsonl", method, no_motion)
        fig_path = self._figure(out_dir, rec["items"], method)
        paired = paired_distances(method, no_motion, names=(METHOD, NO_MOTION))
        self.test_report = {
            "metrics": rep_m["metrics"],
            "metrics_per_class": rep_m["metrics_per_class"],
            "references": {NO_MOTION: {"metrics": rep_nm["metrics"], "metrics_per_class": rep_nm["metrics_per_class"],
                                       "score_threshold": thr_nm, "counts": rep_nm["counts"],
                                       "paired_distances": paired}},
            "extra": {"k": self.k, "delta": self.delta, "method": self.label,
                      "score_threshold": thr_m, "no_motion_score_threshold": thr_nm,
                      "score_threshold_source": "fixed" if self.fixed_threshold is not None else "validation",
                      "counts": rep_m["counts"], "n_frames": rep_m["n_frames"], "n_clips": rep_m["n_clips"],
                      "predictions": str(pred_path), "figure": str(fig_path) if fig_path else None,
                      **self.extra_report()},
            "table": format_table({self.label: rep_m, "no motion": rep_nm}),
        }

    def _figure(self, out_dir: Path, items: list[dict], method: list[FrameRecord]) -> Path | None:
        from ego_lightning.evaluation.figures import future_row, pick_examples, save_png, stack_rows

        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if self.figure_examples <= 0 or dm is None or not hasattr(dm, "clip_frames") or not items:
            return None
        by_key = {(r.clip_id, r.frame): r for r in method}
        rows = []
        for it in pick_examples(items, self.figure_examples):
            frames, t, tf = dm.clip_frames(it["clip_id"]), it["frame"], it["target_frame"]
            shown = sorted({int(v) for v in np.linspace(t - self.k + 1, t, min(self.k, 3))})
            rows.append(future_row([frames[s] for s in shown], shown, frames[tf], tf, by_key[(it["clip_id"], t)].pred,
                                   it["gt"]))
        return save_png(out_dir / "figures" / "future_boxes.png", stack_rows(rows))

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        stamp(checkpoint, self.stage, k=self.k, delta=self.delta, score_threshold=float(self.score_threshold),
              no_motion_threshold=float(self.no_motion_threshold))


class _CodeNetModule(FutureBoxesModule):
    """A baseline whose net maps a window's inputs to a future code (``[B, 4, 5]``, logit last), trained with
    :func:`~ego_lightning.models.future_boxes.box_loss` against the logged code of t+Δ."""

    net: torch.nn.Module

    def __init__(self, k: int, delta: int, presence_threshold: float | None, hand_net_ckpt: str | None,
                 optimizer: Mapping[str, Any] | None, scheduler: Mapping[str, Any] | None, **kwargs: Any):
        super().__init__(k, delta, **kwargs)
        self.optimizer_cfg = dict(_plain(optimizer) or {"lr": 3e-3, "weight_decay": 1e-4})
        self.scheduler_cfg = dict(_plain(scheduler) or {"name": "onecycle", "pct_start": 0.1})
        if presence_threshold is None:
            presence_threshold = hand_net_threshold(hand_net_ckpt)
        self.presence_threshold = float(presence_threshold)

    # A net of a few thousand weights gains nothing from threads, and on a busy CPU the threads' hand-offs cost
    # ~20x (measured: 20 steps of batch 1024 in 0.9 s on one thread, 19 s on two, with other jobs running).
    def _one_thread(self) -> None:
        self._threads = torch.get_num_threads()
        torch.set_num_threads(1)

    def _restore_threads(self) -> None:
        torch.set_num_threads(getattr(self, "_threads", torch.get_num_threads()))

    def on_fit_start(self) -> None:
        self._one_thread()

    def on_fit_end(self) -> None:
        self._restore_threads()

    def on_test_start(self) -> None:
        self._one_thread()

    def on_test_end(self) -> None:
        self._restore_threads()

    def net_inputs(self, batch: Mapping[str, Any]) -> Tensor:
        raise NotImplementedError

    def to_code(self, out: Tensor, batch: Mapping[str, Any]) -> Tensor:
        """The net's output as a code in the inputs' frame (identity here)."""
        return out

    def forward(self, batch: Mapping[str, Any]) -> Tensor:
        """The future code ``[B, 4, 5]`` (logit last) of a batch."""
        return self.to_code(self.net(self.net_inputs(batch)), batch)

    def training_step(self, batch, batch_idx: int) -> Tensor:
        total, bce, box = box_loss(self(batch), batch["target"], self.presence_threshold)
        b = len(batch["target"])
        self.log("train/loss", total, on_step=True, on_epoch=True, prog_bar=True, batch_size=b)
        self.log("train/loss_presence", bce, on_epoch=True, batch_size=b)
        self.log("train/loss_box", box, on_epoch=True, batch_size=b)
        return total

    def validation_step(self, batch, batch_idx: int) -> None:
        total, _, _ = box_loss(self(batch), batch["target"], self.presence_threshold)
        self.log("val/loss", total, on_epoch=True, prog_bar=True, batch_size=len(batch["target"]))
        super().validation_step(batch, batch_idx)

    def predict_boxes(self, batch: Mapping[str, Any]) -> list[list[dict]]:
        codes = to_scores(self(batch)).detach().cpu().numpy()
        return [decode_frame(c, s) for c, s in zip(codes, batch["image_size"])]

    def configure_optimizers(self):
        return configure_adamw(self, self.net.parameters(), self.optimizer_cfg, self.scheduler_cfg,
                               default_lr=3e-3, default_weight_decay=1e-4, default_pct_start=0.1)


class HandsOnlyModule(_CodeNetModule):
    """The hands-only baseline (module docstring).

    Args:
        widths: hidden widths (the manipulation network's: 32, 32, 32, 16, 16, 16; a 20-wide output follows).
        presence_threshold: the logged score from which a hand counts as there in the target (null: the stage-1
            hand network's validation threshold, from ``hand_net_ckpt``).
        ridge_alphas: the ridge regression's penalties tried (the one of least validation squared error is
            reported, with its validation metrics at its own validation-chosen threshold).
        hand_net: the stage-1 network the pipeline resolves (not used: its boxes come in the logs).
    """

    stage = "hands_only"
    label = "hands only"

    def __init__(self, k: int = 10, delta: int = 30, widths: Sequence[int] = (32, 32, 32, 16, 16, 16),
                 presence_threshold: float | None = None, ridge_alphas: Sequence[float] = (0.1, 1.0, 10.0, 100.0),
                 optimizer: Mapping[str, Any] | None = None, scheduler: Mapping[str, Any] | None = None,
                 hand_net: Any = None, hand_net_ckpt: str | None = None, **kwargs: Any):
        widths, ridge_alphas = list(_plain(widths)), [float(a) for a in _plain(ridge_alphas)]
        super().__init__(k, delta, presence_threshold, hand_net_ckpt, optimizer, scheduler, **kwargs)
        self.save_hyperparameters({"k": self.k, "delta": self.delta, "widths": widths,
                                   "presence_threshold": self.presence_threshold, "ridge_alphas": ridge_alphas,
                                   "optimizer": self.optimizer_cfg, "scheduler": self.scheduler_cfg,
                                   "hand_net_ckpt": hand_net_ckpt, **{k: _plain(v) for k, v in kwargs.items()}})
        self.net = BoxMLP(4 * 5 + (self.k - 1) * 4 * 4, widths)
        self.ridge_alphas = ridge_alphas
        self.ridge: dict = {}

    def net_inputs(self, batch: Mapping[str, Any]) -> Tensor:
        """The window's codes as the net reads them: the newest frame's code, and each older frame's box minus
        the newest one's (×10: motion of a few pixels per frame is a small fraction of the image), 0 where the
        class is missing in either (a linear function of the raw codes, which is what the ridge regression reads)."""
        x = batch["inputs"].to(self.device)
        last = x[:, -1]
        seen = (x[..., 4:] > 0) & (last[:, None, :, 4:] > 0)
        rel = (x[:, :-1, :, :4] - last[:, None, :, :4]) * 10.0 * seen[:, :-1]
        return torch.cat([last.flatten(1), rel.flatten(1)], 1)

    def to_code(self, out: Tensor, batch: Mapping[str, Any]) -> Tensor:
        """Centres and sizes as changes of the newest frame's (a class not seen now starts from 0)."""
        last = batch["inputs"][:, -1].to(out)
        return torch.cat([out[..., :4] + last[..., :4], out[..., 4:]], -1)

    def on_fit_end(self) -> None:
        """Fit the ridge regression on the training windows and score it on validation (``extra.ridge``)."""
        super().on_fit_end()
        dm = getattr(self.trainer, "datamodule", None)
        if dm is None or "val" not in getattr(dm, "datasets", {}):
            return
        x, y = dm.datasets["train"].arrays()
        val = dm.datasets["val"]
        xv, yv = val.arrays()
        x, xv = x.reshape(len(x), -1).astype(np.float64), xv.reshape(len(xv), -1).astype(np.float64)

        def target(a):
            a = a.reshape(len(a), -1).astype(np.float64).copy()
            a[:, 4::5] = a[:, 4::5] >= self.presence_threshold  # the presence target, as the net's
            return a

        yy, yyv = target(y), target(yv)
        mu, sd = x.mean(0), x.std(0) + 1e-6
        xa, xva = np.c_[(x - mu) / sd, np.ones(len(x))], np.c_[(xv - mu) / sd, np.ones(len(xv))]
        fits = []  # the penalty is chosen on the validation windows' squared error (no labels, as the net's loss)
        for a in self.ridge_alphas:
            w = np.linalg.solve(xa.T @ xa + a * np.eye(xa.shape[1]), xa.T @ yy)
            fits.append((float(((xva @ w - yyv) ** 2).mean()), a, w))
        mse, alpha, w = min(fits, key=lambda f: f[0])
        codes = (xva @ w).reshape(-1, 4, 5).clip(0, 1).astype(np.float32)
        items = [val[i] for i in range(len(val))]
        batch = {key: [it[key] for it in items] for key in ("clip_id", "frame", "target_frame", "image_size", "gt")}
        recs = self._frame_records(batch, [decode_frame(c, s) for c, s in zip(codes, batch["image_size"])])
        thr = choose_score_threshold(recs, self.threshold_candidates)
        m = evaluate(apply_threshold(recs, thr))["metrics"]
        best = {"alpha": alpha, "val_mse": mse, "score_threshold": thr, "val": {k: m[k]["mean"] for k in m}}
        net_val = {k: float(v) for k, v in self.trainer.callback_metrics.items() if k.startswith("val/")}
        self.ridge = {**best, "net_val": net_val}
        log.info("hands only on validation: net F %.2f, ridge F %.2f (alpha %g)", net_val.get("val/f_measure", 0.0),
                 best["val"]["f_measure"] or 0.0, best["alpha"])

    def extra_report(self) -> dict:
        return {"ridge": self.ridge} if self.ridge else {}


class HandCraftedModule(_CodeNetModule):
    """The hand-crafted representation baseline (module docstring).

    Args:
        widths: hidden widths of the five fully connected layers (four hidden + the 20-wide output).
        kaze: :class:`~ego_lightning.models.kaze.KazeObjectFinder` keyword arguments.
        fit_every / fit_clips: every n-th frame of the first ``fit_clips`` training clips teaches the finder the
            objects' looks.
        kaze_every: the finder runs on every n-th frame of a clip; the frames between take the latest find.
        kaze_cache: a folder for :class:`KazeCache` (the fitted finder and its finds, reused by every training
            seed of the same data and settings); ``None``: nothing is cached.
        presence_threshold, hand_net_ckpt, hand_net: as :class:`HandsOnlyModule`.
    """

    stage = "hand_crafted"
    label = "hand-crafted"

    def __init__(self, k: int = 1, delta: int = 30, widths: Sequence[int] = (64, 64, 32, 32),
                 kaze: Mapping[str, Any] | None = None, fit_every: int = 10, fit_clips: int = 40, kaze_every: int = 5,
                 kaze_cache: str | None = None, presence_threshold: float | None = None,
                 optimizer: Mapping[str, Any] | None = None,
                 scheduler: Mapping[str, Any] | None = None, hand_net: Any = None, hand_net_ckpt: str | None = None,
                 **kwargs: Any):
        if int(k) != 1:
            raise ValueError(f"the hand-crafted baseline reads the present frame only: model.k must be 1, got {k}")
        widths, kaze = list(_plain(widths)), dict(_plain(kaze) or {})
        super().__init__(k, delta, presence_threshold, hand_net_ckpt, optimizer, scheduler, **kwargs)
        self.save_hyperparameters({"k": self.k, "delta": self.delta, "widths": widths, "kaze": kaze,
                                   "fit_every": int(fit_every), "fit_clips": int(fit_clips),
                                   "kaze_every": int(kaze_every), "kaze_cache": kaze_cache,
                                   "presence_threshold": self.presence_threshold,
                                   "optimizer": self.optimizer_cfg, "scheduler": self.scheduler_cfg,
                                   "hand_net_ckpt": hand_net_ckpt, **{k: _plain(v) for k, v in kwargs.items()}})
        from ego_lightning.models.kaze import KazeObjectFinder

        self.finder = KazeObjectFinder(**kaze)
        self.net = BoxMLP(STATE_DIM, widths)
        self._objects: dict[tuple[str, int], np.ndarray] = {}  # (clip, frame) -> [2, 2] object centres
        self.kaze_report: dict = {}

    # the finder's looks travel in the checkpoint, so a test from a checkpoint finds the same objects
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        super().on_save_checkpoint(checkpoint)
        checkpoint["kaze_finder"] = self.finder.state_dict(as_tensors=True)

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        from ego_lightning.models.kaze import KazeObjectFinder

        if "kaze_finder" in checkpoint:
            self.finder = KazeObjectFinder.from_state(checkpoint["kaze_finder"])

    def on_fit_start(self) -> None:
        super().on_fit_start()
        dm = self.trainer.datamodule
        if not self.finder.fitted:
            import time

            t0 = time.perf_counter()
            cache, spec = self._cache(dm), self._fit_spec(dm)
            with cache.locked(cache.fit_path(spec)) if cache else contextlib.nullcontext():  # one seed fits
                cached = cache.finder(spec) if cache else None
                if cached is not None:
                    self.finder = cached
                    self.kaze_report["fit"] = {"cached": str(cache.fit_path(spec))}
                else:
                    self.finder.fit(self._fit_samples(dm))
                    if cache:
                        cache.save_finder(spec, self.finder)
            self.timing["kaze_fit"] = time.perf_counter() - t0
        self._find_objects(dm, "train")
        self._find_objects(dm, "val")

    def on_test_start(self) -> None:
        super().on_test_start()
        self._find_objects(self.trainer.datamodule, "test")

    def _cache(self, dm) -> KazeCache | None:
        root, sha1 = self.hparams.get("kaze_cache"), (getattr(dm, "logs", None) and dm.logs.meta.get("data_sha1"))
        return KazeCache(root, sha1) if root and sha1 else None

    def _fit_spec(self, dm) -> dict:
        """What decides the fitted finder: its settings and the fit frames."""
        return {"finder": self.finder.describe(), "fit_every": int(self.hparams.fit_every),
                "fit_clips": self._fit_clips(dm)}

    def _fit_clips(self, dm) -> list[str]:
        return list(dm.split["train"][: int(self.hparams.fit_clips)])

    def _fit_samples(self, dm):
        for c in self._fit_clips(dm):
            frames, objects = dm.clip_frames(c), dm.objects(c)
            for t in range(0, len(frames), int(self.hparams.fit_every)):
                yield frames[t], objects.get(t, [])

    def _find_objects(self, dm, split: str) -> None:
        """The two state objects of the frame t of each window of ``split``: the finder runs on every
        ``kaze_every``-th frame of a clip and frame t takes the latest find at or before it (causal: the objects
        move only when a hand pushes them, and a KAZE pass costs ~0.2-0.6 s a frame on this CPU)."""
        import time

        from tqdm.auto import tqdm

        ds, every = dm.datasets[split], int(self.hparams.kaze_every)
        t0 = time.perf_counter()
        by_clip: dict[str, list[int]] = {}
        for c, t, _ in ds.windows:
            if (c, t) not in self._objects:
                by_clip.setdefault(c, []).append(t)
        cache = self._cache(dm)
        digest = self.finder.digest() if cache else ""
        counts = {"passes": 0, "found": 0, "cached": 0}

        def find_clip(c: str, ts: list[int]) -> None:
            frames, size = None, dm.logs.sizes[c]
            raw = cache.finds(digest, every, c) if cache else {}
            new = False
            picked: dict[int, np.ndarray] = {}
            for t in ts:
                key = t - t % every
                if key not in picked:
                    if key in raw:
                        counts["cached"] += 1
                    else:
                        frames = frames if frames is not None else dm.clip_frames(c)
                        raw[key] = self.finder.find(frames[key])
                        counts["passes"] += 1
                        counts["found"] += bool(raw[key])
                        new = True
                    picked[key] = pick_objects(raw[key], size)
                self._objects[(c, t)] = picked[key]
            if cache and new:
                cache.save_finds(digest, every, c, raw)

        # Each clip under its cache file's lock; a clip that another seed's run is finding is left for the end
        # (then read from the cache), so two seeds trained at once share the KAZE passes instead of both paying.
        later = []
        for c, ts in tqdm(by_clip.items(), desc=f"KAZE objects ({split})", leave=False):
            with cache.locked(cache.finds_path(digest, every, c), wait=False) if cache else contextlib.nullcontext() \
                    as got:
                if got is False:
                    later.append((c, ts))
                    continue
                find_clip(c, ts)
        for c, ts in later:
            with cache.locked(cache.finds_path(digest, every, c)):
                find_clip(c, ts)
        passes, found, cached = counts["passes"], counts["found"], counts["cached"]
        n = sum(len(v) for v in by_clip.values())
        self.timing[f"kaze_{split}"] = time.perf_counter() - t0
        if n:
            self.kaze_report[split] = {"frames": n, "kaze_passes": passes, "passes_with_objects": found,
                                       "cached_finds": cached}
            log.info("KAZE: %d passes for %d %s frames (%.1f s); objects found in %d", passes, n, split,
                     self.timing[f"kaze_{split}"], found)

    def _object_batch(self, batch) -> np.ndarray:
        return np.stack([self._objects[(c, int(t))] for c, t in zip(batch["clip_id"], batch["frame"])])

    def net_inputs(self, batch: Mapping[str, Any]) -> Tensor:
        hands = batch["inputs"][:, -1].cpu().numpy()
        objs = self._object_batch(batch)
        state = hand_object_state(hands, objs, self.presence_threshold)
        return torch.from_numpy(state).to(self.device)

    def to_code(self, out: Tensor, batch: Mapping[str, Any]) -> Tensor:
        anchor = torch.from_numpy(self._object_batch(batch)[:, 0]).to(out)  # [B, 2]
        return torch.cat([out[..., :2] + anchor[:, None, :], out[..., 2:]], -1)

    def extra_report(self) -> dict:
        return {"kaze": {**self.kaze_report, "finder": self.finder.describe()}}


class KazeCache:
    """The hand-crafted baseline's KAZE work on disk, shared by its training seeds: the finder is deterministic given
    its settings and fit frames, and its finds given the finder and the frames, so only the first seed pays.

    - ``<root>/fit-<key>/finder.npz``: the fitted finder of a fit spec (settings, fit clips, every n-th frame) on
      the videos of ``data_sha1`` (:func:`ego_lightning.data.features.data_fingerprint`);
    - ``<root>/finds-<key>/<clip_id>.json``: ``{"frame": [objects]}``, the raw :meth:`KazeObjectFinder.find` of
      each searched frame, keyed by the finder's :meth:`~KazeObjectFinder.digest`, ``kaze_every`` and the data.

    Files are written atomically; a file that does not read is recomputed (and named in the log).
    """

    def __init__(self, root: str | Path, data_sha1: str):
        self.root, self.data_sha1 = Path(root), str(data_sha1)

    def fit_path(self, spec: Mapping) -> Path:
        from ego_lightning.utils.hashing import config_hash

        return self.root / f"fit-{config_hash({'spec': spec, 'data': self.data_sha1})}" / "finder.npz"

    def finder(self, spec: Mapping):
        from ego_lightning.models.kaze import KazeObjectFinder

        path = self.fit_path(spec)
        if not path.is_file():
            return None
        try:
            with np.load(path) as z:
                return KazeObjectFinder.from_state(dict(z))
        except (OSError, ValueError, KeyError) as e:
            log.warning("KAZE cache %s does not read (%s): fitting again", path, e)
            return None

    def save_finder(self, spec: Mapping, finder) -> None:
        import io

        from ego_lightning.utils.io import atomic_write_bytes

        buf = io.BytesIO()
        np.savez(buf, **finder.state_dict())
        atomic_write_bytes(self.fit_path(spec), buf.getvalue())

    @staticmethod
    @contextlib.contextmanager
    def locked(path: Path, wait: bool = True) -> Iterator[bool]:
        """Hold ``path``'s lock file (``.<name>.lock`` beside it) while computing it: yields True, or False at once
        when ``wait`` is False and another process holds it."""
        from filelock import FileLock, Timeout

        path.parent.mkdir(parents=True, exist_ok=True)
        lock = FileLock(str(path.parent / f".{path.name}.lock"))
        try:
            lock.acquire(timeout=-1 if wait else 0)
        except Timeout:
            yield False
            return
        try:
            yield True
        finally:
            lock.release()

    def finds_path(self, digest: str, every: int, clip_id: str) -> Path:
        from ego_lightning.utils.hashing import config_hash

        key = config_hash({"finder": digest, "every": int(every), "data": self.data_sha1})
        return self.root / f"finds-{key}" / f"{clip_id}.json"

    def finds(self, digest: str, every: int, clip_id: str) -> dict[int, list[dict]]:
        import json

        path = self.finds_path(digest, every, clip_id)
        if not path.is_file():
            return {}
        try:
            return {int(t): list(objs) for t, objs in json.loads(path.read_text())["finds"].items()}
        except (OSError, ValueError, KeyError, TypeError) as e:
            log.warning("KAZE cache %s does not read (%s): finding again", path, e)
            return {}

    def save_finds(self, digest: str, every: int, clip_id: str, finds: Mapping[int, list[dict]]) -> None:
        from ego_lightning.utils.io import atomic_write_json

        atomic_write_json(self.finds_path(digest, every, clip_id),
                          {"clip_id": clip_id, "every": int(every), "finds": {str(t): finds[t] for t in sorted(finds)}})


class FutureSSDModule(FutureBoxesModule):
    """The SSD-future baselines (module docstring): nothing to train; fitting chooses the threshold on validation.

    Args:
        variant: 1 (the stage-1 SSD fine-tuned on future annotations) or 2 (trained from scratch on them, then
            fine-tuned), for the report.
        hand_net, hand_net_ckpt: the stage-1 network the pipeline resolves (its logs are the no-motion reference).
    """

    stage = "ssd_future"
    label = "SSD future"

    def __init__(self, k: int = 1, delta: int = 30, variant: int = 1, hand_net: Any = None,
                 hand_net_ckpt: str | None = None, **kwargs: Any):
        super().__init__(k, delta, **kwargs)
        self.save_hyperparameters({"k": self.k, "delta": self.delta, "variant": int(variant),
                                   "hand_net_ckpt": hand_net_ckpt, **{k: _plain(v) for k, v in kwargs.items()}})
        self.label = f"SSD future{int(variant)}"
        self.automatic_optimization = False

    def training_step(self, batch, batch_idx: int) -> None:
        return None

    def configure_optimizers(self):
        return None

    def predict_boxes(self, batch: Mapping[str, Any]) -> list[list[dict]]:
        if "method" not in batch:
            raise RuntimeError("the SSD-future baseline needs data.method_logs_dir (set by the pipeline's "
                               "future_hand_net upstream)")
        return [list(m) for m in batch["method"]]


__all__ = ["FutureBoxesModule", "FutureSSDModule", "HandCraftedModule", "HandsOnlyModule", "KazeCache",
           "hand_net_threshold"]
