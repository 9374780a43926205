"""LightningModule of the manipulation component (stage ``manipulation``; paper §III-C, §IV-D).

Trains one :class:`~ego_lightning.models.manipulation.ManipulationPolicy` (``self.policy``): a network per
(variant, arm) with its normalisation statistics, the ``target`` mode, the logs' camera calibration and Δ.

Batches come from :class:`~ego_lightning.data.robot_logs.RobotLogDataModule` with ``arm=both``: x ``[B, 2, 11]``,
y ``[B, 2, 7]`` raw (radians, pixels of the logs' ``camera.json``). At fit time ``setup`` fills the policy's
statistics from the raw training split (buffers, so a checkpoint carries them) and copies the logs' camera
calibration and Δ into it. The experiments (``+experiment=manipulation|table4``) turn on the datamodule's
joint-noise augmentation (``data.joint_noise_copies``): trained on the logs alone, ``ours`` drifts off the
operator's postures in closed loop (its input Z_t is the robot's own pose; 7 joints for a 2-D target leave a 5-D
null space); with perturbed-pose samples it learns to come back.

Logged: ``train/loss``, ``val/loss``, ``val/joint_rmse`` (rad, the first variant; the checkpoint monitor). Test
(``test_report`` for results.json): ``metrics.joint_rmse`` and ``metrics.reach_error_px`` of the first variant
(``{"mean", "std", "n"}``: RMSE over samples and joints; reach error = distance in the 1280x720 plane between
the gripper projected at the predicted joints (forward kinematics in PyBullet) and the commanded Y_{t+Δ}),
``metrics_per_class`` per arm, and ``references``: ``no_motion`` (Z_t kept), ``ik`` (PyBullet's
``calculateInverseKinematics`` towards Y_{t+Δ} back-projected onto the plane ``ik_plane_height`` above the
table), and every other trained variant (e.g. ``base``).

Checkpoints: ``checkpoint["ego_lightning"]`` gains ``format``, ``stage``, ``variants``, ``target``, ``camera`` and
``delta`` (:func:`ego_lightning.checkpoints.stamp`: what other callbacks stored there is kept);
``ego_lightning.checkpoints.manipulation_from(read(path))`` (= :meth:`ManipulationPolicy.from_checkpoint`)
rebuilds the policy.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch import Tensor, nn

from ego_lightning.checkpoints import stamp
from ego_lightning.classes import ARMS, JOINTS, REFERENCE_SIZE
from ego_lightning.models.manipulation import PAPER_HIDDEN, TARGETS, VARIANTS, ManipulationPolicy
from ego_lightning.modules.common import configure_adamw

log = logging.getLogger(__name__)

STAGE = "manipulation"
__all__ = ["STAGE", "TARGETS", "VARIANTS", "ManipulationModule", "evaluate_offline"]


class ManipulationModule(L.LightningModule):
    """See the module docstring.

    Args:
        variants: which networks to train, ``ours`` and/or ``base`` (the first one is the reported metric).
        target: ``offset`` or ``absolute`` (``ours`` only; ``base`` is always absolute).
        hidden: hidden layer widths (the paper's 32, 32, 32, 16, 16, 16; the output layer has 7).
        lr, weight_decay: AdamW.
        reach_eval_samples: test samples per arm scored by forward kinematics (the slow part), evenly spaced.
        ik_reference: also score the IK reference at test.
        ik_plane_height: metres above the table top that the IK reference back-projects the 2-D target onto.
    """

    stage = STAGE

    def __init__(self, variants: Sequence[str] = ("ours",), target: str = "offset",
                 hidden: Sequence[int] = PAPER_HIDDEN, lr: float = 3e-3, weight_decay: float = 0.0,
                 reach_eval_samples: int = 1000, ik_reference: bool = True, ik_plane_height: float = 0.06):
        super().__init__()
        self.policy = ManipulationPolicy(variants, target, hidden)
        self.save_hyperparameters()
        self.test_report: dict = {}
        self.timing: dict = {}
        self._test: list = []

    @property
    def variants(self) -> tuple[str, ...]:
        return self.policy.variants

    def setup(self, stage: str) -> None:
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if dm is None or stage != "fit":
            return
        dm.setup("fit")
        if getattr(dm.hparams, "arm", None) != "both":
            raise ValueError("the manipulation module needs data.arm=both (one network per arm, both arms per sample)")
        ds = dm.datasets["train"]
        self.policy.fit_statistics(ds.x, ds.y)
        self.policy.delta = int(dm.hparams.delta)
        cam = Path(dm.root_dir) / "camera.json" if getattr(dm, "root_dir", None) else None
        if cam is not None and cam.is_file():
            from ego_lightning.sim.camera import CameraCalibration

            self.policy.camera = CameraCalibration.from_json(cam).to_dict()

    # ------------------------------------------------------------------ training
    def _loss(self, batch) -> Tensor:
        x, y = batch
        total = x.new_zeros(())
        for i, a in enumerate(ARMS):
            z, yt, yf = x[:, i, :7], x[:, i, 7:9], x[:, i, 9:11]
            for v in self.policy.variants:
                out = self.policy.net_out(v, a, z, yt, yf)
                total = total + nn.functional.mse_loss(out, self.policy.encode_target(v, a, y[:, i], z))
        return total

    def training_step(self, batch, batch_idx: int) -> Tensor:
        loss = self._loss(batch)
        self.log("train/loss", loss, on_step=False, on_epoch=True, prog_bar=True)
        return loss

    def validation_step(self, batch, batch_idx: int) -> None:
        x, y = batch
        self.log("val/loss", self._loss(batch), on_epoch=True, prog_bar=True)
        sq = []
        for i, a in enumerate(ARMS):
            pred = self.policy.predict_joints(self.policy.variants[0], a, x[:, i, :7], x[:, i, 7:9], x[:, i, 9:11])
            sq.append((pred - y[:, i]) ** 2)
        self.log("val/joint_rmse", torch.cat(sq).mean().sqrt(), on_epoch=True, prog_bar=True)

    def configure_optimizers(self):
        opt = {"lr": self.hparams.lr, "weight_decay": self.hparams.weight_decay}
        return configure_adamw(self, self.parameters(), opt, {"name": "none"}, default_lr=1e-3,
                               default_weight_decay=0.0, default_pct_start=0.0)

    # ------------------------------------------------------------------ test
    def on_test_epoch_start(self) -> None:
        self._test = []

    def test_step(self, batch, batch_idx: int) -> None:
        x, y = batch
        self._test.append((x.detach().cpu().numpy(), y.detach().cpu().numpy()))

    def on_test_epoch_end(self) -> None:
        t0 = time.perf_counter()
        x = np.concatenate([b[0] for b in self._test])
        y = np.concatenate([b[1] for b in self._test])
        hp = self.hparams
        report = evaluate_offline(self.policy, x, y, reach_eval_samples=int(hp.reach_eval_samples),
                                  ik_reference=bool(hp.ik_reference), ik_plane_height=float(hp.ik_plane_height))
        self.timing["offline_eval"] = time.perf_counter() - t0
        for k, v in report["metrics"].items():
            self.log(f"test/{k}", float(v["mean"]))
        self.test_report = report
        self._test = []

    # ------------------------------------------------------------------ checkpoints
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        stamp(checkpoint, STAGE, variants=list(self.policy.variants), target=self.policy.target,
              camera=self.policy.camera, delta=self.policy.delta, joints=list(JOINTS))

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        meta = checkpoint.get("ego_lightning") or {}
        if meta.get("stage") != STAGE:
            raise ValueError(f"not a manipulation checkpoint (stage {meta.get('stage')!r}, expected {STAGE!r})")
        self.policy.camera, self.policy.delta = meta.get("camera"), meta.get("delta")


# ---------------------------------------------------------------------------------------------- offline metrics
def _mean_std(values: np.ndarray) -> dict:
    values = np.asarray(values, dtype=np.float64)
    return {"mean": float(values.mean()) if len(values) else None,
            "std": float(values.std()) if len(values) else None, "n": len(values)}


def _rmse(pred: np.ndarray, y: np.ndarray) -> dict:
    """RMSE over samples and joints (mean); std and n of the per-sample RMS errors."""
    per = np.sqrt(((pred - y) ** 2).mean(-1))
    return {"mean": float(np.sqrt(((pred - y) ** 2).mean())), "std": float(per.std()), "n": len(per)}


def evaluate_offline(policy: ManipulationPolicy, x: np.ndarray, y: np.ndarray, *, reach_eval_samples: int = 1000,
                     ik_reference: bool = True, ik_plane_height: float = 0.06) -> dict:
    """Offline metrics of ``policy`` on raw test samples x [N, 2, 11], y [N, 2, 7] (see the module docstring):
    ``reach_eval_samples`` samples, evenly spaced, are scored by forward kinematics; ``ik_reference`` adds the
    IK row (targets back-projected onto the plane ``ik_plane_height`` m above the table)."""
    from ego_lightning.sim.baxter import Baxter
    from ego_lightning.sim.camera import CameraCalibration, baxter_head_camera

    cam = CameraCalibration.from_dict(policy.camera) if policy.camera else baxter_head_camera()
    ref_cam = cam.resized(*REFERENCE_SIZE)
    to_ref = np.array([REFERENCE_SIZE[0] / cam.width, REFERENCE_SIZE[1] / cam.height])
    n_fk = min(len(x), int(reach_eval_samples))
    fk_idx = np.linspace(0, len(x) - 1, n_fk).round().astype(int) if n_fk else np.zeros(0, int)
    preds: dict[str, np.ndarray] = {"no_motion": x[:, :, :7].copy()}
    with torch.no_grad():
        for v in policy.variants:
            out = np.empty_like(y)
            for i, a in enumerate(ARMS):
                t = torch.as_tensor(x[:, i], dtype=torch.float32, device=policy.device)
                out[:, i] = policy.predict_joints(v, a, t[:, :7], t[:, 7:9], t[:, 9:11]).cpu().numpy()
            preds[v] = out
    robot = Baxter(table=False)
    try:
        if ik_reference:
            from ego_lightning.sim.scene import table_point

            ik = np.full((len(fk_idx), 2, 7), np.nan)
            for k, s in enumerate(fk_idx):
                for i, a in enumerate(ARMS):
                    target = table_point(ref_cam, x[s, i, 9:11] * to_ref, ik_plane_height)
                    ik[k, i] = robot.inverse_kinematics(a, target)
            preds_ik = ik
        rows: dict[str, dict] = {}
        for name, pred in [*preds.items(), *([("ik", None)] if ik_reference else [])]:
            sub = preds_ik if name == "ik" else pred[fk_idx]
            clipped = np.stack([robot.clip(a, sub[:, i]) for i, a in enumerate(ARMS)], axis=1)
            reach = np.empty((len(fk_idx), 2))
            for i, a in enumerate(ARMS):
                uv = ref_cam.project(robot.forward_kinematics(a, clipped[:, i]))
                reach[:, i] = np.linalg.norm(uv - x[fk_idx, i, 9:11] * to_ref, axis=1)
            full = clipped if name == "ik" else np.stack([robot.clip(a, pred[:, i]) for i, a in enumerate(ARMS)], 1)
            yy = y[fk_idx] if name == "ik" else y
            rows[name] = {
                "metrics": {"joint_rmse": _rmse(full, yy), "reach_error_px": _mean_std(reach.reshape(-1))},
                "per_arm": {a: {"joint_rmse": _rmse(full[:, i], yy[:, i]), "reach_error_px": _mean_std(reach[:, i])}
                            for i, a in enumerate(ARMS)},
            }
    finally:
        robot.close()
    main = policy.variants[0]
    references = {k: {"metrics": v["metrics"], "metrics_per_class": v["per_arm"]} for k, v in rows.items() if k != main}
    lines = [f"{'method':<14}{'joint RMSE (rad)':>18}{'reach error (px)':>18}"]
    for k, v in rows.items():
        m = v["metrics"]
        lines.append(f"{k:<14}{m['joint_rmse']['mean']:>18.4f}{m['reach_error_px']['mean']:>18.1f}")
    return {"metrics": rows[main]["metrics"], "metrics_per_class": rows[main]["per_arm"], "references": references,
            "extra": {"offline": {"variant": main, "target": policy.target, "test_samples": len(x),
                                  "reach_samples": len(fk_idx), "ik_plane_height_m": float(ik_plane_height)}},
            "table": "\n".join(lines)}
