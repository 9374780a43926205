"""LightningModule of the manipulation component (stage ``manipulation``; paper §III-C, §IV-D).

Holds one :class:`~ego_lightning.models.manipulation.ManipulationMLP` per (variant, arm):

- ``ours``: (Z_t, Y_t, Y_{t+Δ}) -> Z_{t+Δ} (paper Eq. 7); ``target="offset"`` predicts Z_{t+Δ} - Z_t (the
  authors' later code), ``"absolute"`` predicts Z_{t+Δ};
- ``base``: the paper's base control, the 2-D hand location alone -> the 7 joints at that instant (trained on
  (Y_{t+Δ}, Z_{t+Δ}) pairs, i.e. the same instant).

Batches come from :class:`~ego_lightning.data.robot_logs.RobotLogDataModule` with ``arm=both`` and
``normalise=false``: x ``[B, 2, 11]``, y ``[B, 2, 7]`` raw (radians, pixels of the logs' ``camera.json``). The
module normalises with training-split statistics it copies from the datamodule at fit time (buffers, so a
checkpoint carries them), and stores the logs' camera calibration in the checkpoint. The experiments
(``+experiment=manipulation|table4``) turn on the datamodule's joint-noise augmentation
(``data.joint_noise_copies``): trained on the logs alone, ``ours`` drifts off the operator's postures in closed
loop (its input Z_t is the robot's own pose; 7 joints for a 2-D target leave a 5-D null space) and pushed the
trivet in 55 % of the oracle episodes; with perturbed-pose samples it learns to come back (90-95 %).

Logged: ``train/loss``, ``val/loss``, ``val/joint_rmse`` (rad, the first variant; the checkpoint monitor). Test
(``test_report`` for results.json): ``metrics.joint_rmse`` and ``metrics.reach_error_px`` of the first variant
(``{"mean", "std", "n"}``: RMSE over samples and joints; reach error = distance in the 1280x720 plane between
the gripper projected at the predicted joints (forward kinematics in PyBullet) and the commanded Y_{t+Δ}),
``metrics_per_class`` per arm, and ``references``: ``no_motion`` (Z_t kept), ``ik`` (PyBullet's
``calculateInverseKinematics`` towards Y_{t+Δ} back-projected onto the plane ``ik_plane_height`` above the
table), and every other trained variant (e.g. ``base``).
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

from ego_lightning.classes import ARMS
from ego_lightning.models.manipulation import INPUT_DIMS, PAPER_HIDDEN, ManipulationMLP

log = logging.getLogger(__name__)

STAGE = "manipulation"
VARIANTS = tuple(INPUT_DIMS)
TARGETS = ("offset", "absolute")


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
        variants = tuple(str(v) for v in variants)
        bad = [v for v in variants if v not in VARIANTS]
        if bad or not variants:
            raise ValueError(f"model.variants must be a non-empty subset of {VARIANTS}, got {list(variants)}")
        if target not in TARGETS:
            raise ValueError(f"model.target must be one of {TARGETS}, got {target!r}")
        self.save_hyperparameters()
        self.variants, self.target = variants, target
        self.nets = nn.ModuleDict({f"{v}_{a}": ManipulationMLP(INPUT_DIMS[v], hidden, 7) for v in variants for a in ARMS})
        for a in ARMS:  # training-split statistics (filled at fit time, restored from checkpoints)
            for name, dim, fill in (("x_mean", 11, 0.0), ("x_std", 11, 1.0), ("z_mean", 7, 0.0), ("z_std", 7, 1.0),
                                    ("d_mean", 7, 0.0), ("d_std", 7, 1.0)):
                self.register_buffer(f"{name}_{a}", torch.full((dim,), fill))
        self.camera: dict | None = None
        self.delta: int | None = None
        self.test_report: dict = {}
        self.timing: dict = {}
        self._test: list = []

    # ------------------------------------------------------------------ statistics
    def _stat(self, name: str, arm: str) -> Tensor:
        return getattr(self, f"{name}_{arm}")

    def setup(self, stage: str) -> None:
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        if dm is None or stage != "fit":
            return
        dm.setup("fit")
        if getattr(dm.hparams, "arm", None) != "both" or getattr(dm.hparams, "normalise", True):
            raise ValueError("the manipulation module needs data.arm=both and data.normalise=false "
                             "(it normalises with its own copy of the training statistics)")
        ds = dm.datasets["train"]
        self.fit_statistics(ds.x, ds.y)
        self.delta = int(dm.hparams.delta)
        cam = Path(dm.root_dir) / "camera.json" if getattr(dm, "root_dir", None) else None
        if cam is not None and cam.is_file():
            from ego_lightning.sim.camera import CameraCalibration

            self.camera = CameraCalibration.from_json(cam).to_dict()

    def fit_statistics(self, x: np.ndarray, y: np.ndarray) -> None:
        """Copy normalisation statistics from raw training samples x [N, 2, 11], y [N, 2, 7] into the buffers."""
        eps = 1e-6
        for i, a in enumerate(ARMS):
            d = y[:, i] - x[:, i, :7]
            for name, arr in (("x_mean", x[:, i].mean(0)), ("x_std", x[:, i].std(0) + eps),
                              ("z_mean", y[:, i].mean(0)), ("z_std", y[:, i].std(0) + eps),
                              ("d_mean", d.mean(0)), ("d_std", d.std(0) + eps)):
                self._stat(name, a).copy_(torch.as_tensor(arr, dtype=torch.float32))

    # ------------------------------------------------------------------ prediction
    def _net_out(self, variant: str, arm: str, z: Tensor, yt: Tensor, yf: Tensor) -> Tensor:
        """Normalised network output [B, 7]."""
        xm, xs = self._stat("x_mean", arm), self._stat("x_std", arm)
        if variant == "ours":
            inp = (torch.cat([z, yt, yf], dim=1) - xm) / xs
        else:
            inp = (yf - xm[9:11]) / xs[9:11]
        return self.nets[f"{variant}_{arm}"](inp)

    def _decode(self, variant: str, arm: str, out: Tensor, z: Tensor) -> Tensor:
        if variant == "ours" and self.target == "offset":
            return z + out * self._stat("d_std", arm) + self._stat("d_mean", arm)
        return out * self._stat("z_std", arm) + self._stat("z_mean", arm)

    def _encode_target(self, variant: str, arm: str, y: Tensor, z: Tensor) -> Tensor:
        if variant == "ours" and self.target == "offset":
            return (y - z - self._stat("d_mean", arm)) / self._stat("d_std", arm)
        return (y - self._stat("z_mean", arm)) / self._stat("z_std", arm)

    def predict_joints(self, variant: str, arm: str, z_t: Tensor, y_t: Tensor, y_future: Tensor) -> Tensor:
        """Ẑ_{t+Δ} [B, 7] radians from Z_t [B, 7], Y_t [B, 2], Y_{t+Δ} [B, 2] (pixels of :attr:`camera`)."""
        return self._decode(variant, arm, self._net_out(variant, arm, z_t, y_t, y_future), z_t)

    # ------------------------------------------------------------------ training
    def _loss(self, batch) -> Tensor:
        x, y = batch
        total = x.new_zeros(())
        for i, a in enumerate(ARMS):
            z, yt, yf = x[:, i, :7], x[:, i, 7:9], x[:, i, 9:11]
            for v in self.variants:
                out = self._net_out(v, a, z, yt, yf)
                total = total + nn.functional.mse_loss(out, self._encode_target(v, a, y[:, i], z))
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
            pred = self.predict_joints(self.variants[0], a, x[:, i, :7], x[:, i, 7:9], x[:, i, 9:11])
            sq.append((pred - y[:, i]) ** 2)
        self.log("val/joint_rmse", torch.cat(sq).mean().sqrt(), on_epoch=True, prog_bar=True)

    def configure_optimizers(self):
        return torch.optim.AdamW(self.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay)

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
        report = evaluate_offline(self, x, y)
        self.timing["offline_eval"] = time.perf_counter() - t0
        for k, v in report["metrics"].items():
            self.log(f"test/{k}", float(v["mean"]))
        old = self.test_report or {}
        report["metrics"] = {**report["metrics"], **{k: v for k, v in (old.get("metrics") or {}).items()
                                                       if k.startswith("sim/")}}
        report["extra"] = {**(old.get("extra") or {}), **report.get("extra", {})}
        self.test_report = report
        self._test = []

    # ------------------------------------------------------------------ checkpoints
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        meta = checkpoint.setdefault("ego_lightning", {})
        meta.update({"stage": STAGE, "variants": list(self.variants), "target": self.target,
                     "camera": self.camera, "delta": self.delta})

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        meta = checkpoint.get("ego_lightning") or {}
        if meta.get("stage") != STAGE:
            raise ValueError(f"not a manipulation checkpoint (stage {meta.get('stage')!r}, expected {STAGE!r})")
        self.camera, self.delta = meta.get("camera"), meta.get("delta")


def load_manipulation(path: str | Path) -> ManipulationModule:
    """A trained :class:`ManipulationModule` (eval mode, CPU) from its checkpoint; a clear ``UserError`` for a
    missing file, a non-checkpoint or a checkpoint of another stage."""
    from ego_lightning.utils.run import load_checkpoint_meta

    meta = load_checkpoint_meta(path, expect_stage=STAGE)
    ckpt = meta["checkpoint"]
    hp = dict(ckpt.get("hyper_parameters") or {})
    module = ManipulationModule(**{k: hp[k] for k in ("variants", "target", "hidden", "lr", "weight_decay",
                                                      "reach_eval_samples", "ik_reference", "ik_plane_height")
                                   if k in hp})
    module.load_state_dict(ckpt["state_dict"])
    module.on_load_checkpoint(ckpt)
    return module.eval()


# ---------------------------------------------------------------------------------------------- offline metrics
def _mean_std(values: np.ndarray) -> dict:
    values = np.asarray(values, dtype=np.float64)
    return {"mean": float(values.mean()) if len(values) else None,
            "std": float(values.std()) if len(values) else None, "n": len(values)}


def _rmse(pred: np.ndarray, y: np.ndarray) -> dict:
    """RMSE over samples and joints (mean); std and n of the per-sample RMS errors."""
    per = np.sqrt(((pred - y) ** 2).mean(-1))
    return {"mean": float(np.sqrt(((pred - y) ** 2).mean())), "std": float(per.std()), "n": len(per)}


def evaluate_offline(module: ManipulationModule, x: np.ndarray, y: np.ndarray) -> dict:
    """Offline metrics on raw test samples x [N, 2, 11], y [N, 2, 7] (see the module docstring)."""
    from ego_lightning.sim.baxter import Baxter
    from ego_lightning.sim.camera import CameraCalibration, baxter_head_camera

    hp = module.hparams
    cam = CameraCalibration.from_dict(module.camera) if module.camera else baxter_head_camera()
    ref_cam = cam.resized(1280, 720)
    to_ref = np.array([1280.0 / cam.width, 720.0 / cam.height])
    n_fk = min(len(x), int(hp.reach_eval_samples))
    fk_idx = np.linspace(0, len(x) - 1, n_fk).round().astype(int) if n_fk else np.zeros(0, int)
    preds: dict[str, np.ndarray] = {"no_motion": x[:, :, :7].copy()}
    with torch.no_grad():
        for v in module.variants:
            out = np.empty_like(y)
            for i, a in enumerate(ARMS):
                t = torch.as_tensor(x[:, i], dtype=torch.float32, device=module.device)
                out[:, i] = module.predict_joints(v, a, t[:, :7], t[:, 7:9], t[:, 9:11]).cpu().numpy()
            preds[v] = out
    robot = Baxter(table=False)
    try:
        if hp.ik_reference:
            from ego_lightning.sim.scene import table_point

            ik = np.full((len(fk_idx), 2, 7), np.nan)
            for k, s in enumerate(fk_idx):
                for i, a in enumerate(ARMS):
                    target = table_point(ref_cam, x[s, i, 9:11] * to_ref, hp.ik_plane_height)
                    ik[k, i] = robot.inverse_kinematics(a, target)
            preds_ik = ik
        rows: dict[str, dict] = {}
        for name, pred in [*preds.items(), *([("ik", None)] if hp.ik_reference else [])]:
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
    main = module.variants[0]
    references = {k: {"metrics": v["metrics"], "metrics_per_class": v["per_arm"]} for k, v in rows.items() if k != main}
    lines = [f"{'method':<14}{'joint RMSE (rad)':>18}{'reach error (px)':>18}"]
    for k, v in rows.items():
        m = v["metrics"]
        lines.append(f"{k:<14}{m['joint_rmse']['mean']:>18.4f}{m['reach_error_px']['mean']:>18.1f}")
    return {"metrics": rows[main]["metrics"], "metrics_per_class": rows[main]["per_arm"], "references": references,
            "extra": {"offline": {"variant": main, "target": module.target, "test_samples": len(x),
                                  "reach_samples": len(fk_idx), "ik_plane_height_m": float(hp.ik_plane_height)}},
            "table": "\n".join(lines)}
