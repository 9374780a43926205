"""Baxter robot activity logs as manipulation samples: the Dataset and LightningDataModule (SPEC §2.3).

A sample for one arm at time t is (Z_t: 7 joints, Y_t: (u, v), Y_{t+Δ}: (u, v), Z_{t+Δ}: 7 joints); the
manipulation network maps the first three to the last. One network per arm: samples are per arm, or both
arms side by side (``arm="both"``: x ``[2, 11]``, y ``[2, 7]``, left then right) for a module holding one
network per arm. Samples are raw (radians, pixels of the logs' ``camera.json``): the manipulation model owns
its normalisation.

Joint angles outside the URDF limits are clipped to them when the DataModule reads a log
(``clip_to_limits=true``, the config default), with one warning per log naming the file and counting the clipped
values per column (:func:`clip_to_limits`): Baxter's joint encoders can report a hair past a limit, and the
simulator that scores the networks clips its targets the same way.

Joint-noise augmentation (training split only; ``joint_noise_copies`` > 0): each training sample is repeated
with Z_t perturbed by Gaussian noise (``joint_noise_std`` rad, clipped to the URDF limits) and Y_t recomputed
as the projection of the perturbed pose's gripper (forward kinematics in PyBullet, the logs' ``camera.json``),
the target Z_{t+Δ} unchanged. Closed loop, the robot's own pose drifts off the operator's postures (7 joints
for a 2-D target: a 5-D null space) and a network trained on the logs alone never learns to come back; with
these samples it learns to return to the demonstrated posture (DART-style noise injection; Laskey et al. 2017).

The log format itself is read and written by :mod:`ego_lightning.data.formats.robot_logs`; its public names
are re-exported here.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from ego_lightning.classes import ARMS
from ego_lightning.data.cached import SyntheticOrRoot
from ego_lightning.data.errors import BadItems, DataFormatError
from ego_lightning.data.formats.robot_logs import (
    LOG_COLUMNS,
    arm_arrays,
    clip_to_limits,
    list_logs,
    log_columns,
    read_log,
    split_logs,
    write_log,
)

log = logging.getLogger(__name__)

__all__ = [
    "LOG_COLUMNS",
    "RobotLogDataModule",
    "RobotLogSamples",
    "arm_arrays",
    "clip_to_limits",
    "joint_noise_samples",
    "list_logs",
    "log_columns",
    "read_log",
    "split_logs",
    "write_log",
]


class RobotLogSamples(Dataset):
    """(Z_t, Y_t, Y_{t+Δ}) -> Z_{t+Δ} samples of one arm over a set of logs, raw (radians, pixels).

    ``x``: float32 [11] = Z_t (7, s0..w2), Y_t (u, v), Y_{t+Δ} (u, v); ``y``: float32 [7] = Z_{t+Δ}.
    With ``arm="both"``: x [2, 11] and y [2, 7], rows left then right (the same instants).
    """

    def __init__(self, logs: Sequence[dict[str, np.ndarray]], arm: str, delta: int = 30):
        if arm not in (*ARMS, "both"):
            raise ValueError(f"arm must be one of {ARMS} or 'both', got {arm!r}")
        arms = ARMS if arm == "both" else (arm,)
        xs, ys = [], []
        for cols in logs:
            n = len(cols["t"]) - delta
            if n <= 0:
                continue
            px, py = [], []
            for a in arms:
                z, uv = arm_arrays(cols, a)
                px.append(np.concatenate([z[:n], uv[:n], uv[delta:]], axis=1))
                py.append(z[delta:])
            xs.append(np.stack(px, axis=1) if arm == "both" else px[0])
            ys.append(np.stack(py, axis=1) if arm == "both" else py[0])
        if not xs:
            raise ValueError(f"no robot log is longer than delta={delta} frames")
        self.x = np.concatenate(xs).astype(np.float32)
        self.y = np.concatenate(ys).astype(np.float32)

    def __len__(self) -> int:
        return len(self.x)

    def __getitem__(self, i: int):
        return torch.as_tensor(self.x[i], dtype=torch.float32), torch.as_tensor(self.y[i], dtype=torch.float32)


def joint_noise_samples(x: np.ndarray, y: np.ndarray, arms: Sequence[str], copies: int, std: float, camera,
                        seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``copies`` perturbed repeats of raw samples appended to them (see the module docstring).

    x: [N, 11] (one arm, ``arms=(arm,)``) or [N, 2, 11] (``arms=ARMS``: rows left, right) = (Z_t, Y_t,
    Y_{t+Δ}); y: [N, 7] or [N, 2, 7]; ``camera``: a :class:`~ego_lightning.sim.camera.CameraCalibration` in the
    pixels of Y. Returns x [(1+copies) N, ...], y [(1+copies) N, ...] float32; the first N rows are the
    originals. Same seed -> same arrays."""
    from ego_lightning.sim.baxter import Baxter

    if copies < 0 or std < 0:
        raise ValueError(f"joint_noise_copies and joint_noise_std must be >= 0, got {copies}, {std}")
    xb = x if x.ndim == 3 else x[:, None]
    if xb.shape[1] != len(arms) or xb.shape[-1] != 11:
        raise ValueError(f"x must be [N, {len(arms)}, 11] or [N, 11] for arms {tuple(arms)}, got {x.shape}")
    rng = np.random.default_rng(seed)
    xs = [xb]
    if copies:
        fk = Baxter(table=False)
        try:
            for _ in range(int(copies)):
                xa = xb.copy()
                for i, a in enumerate(arms):
                    z = fk.clip(a, xb[:, i, :7] + rng.normal(0.0, std, size=(len(xb), 7)))
                    xa[:, i, :7] = z
                    xa[:, i, 7:9] = camera.project(fk.forward_kinematics(a, z))
                xs.append(xa)
        finally:
            fk.close()
    xo = np.concatenate(xs).astype(np.float32)
    yo = np.concatenate([y] * (1 + int(copies))).astype(np.float32)
    return (xo if x.ndim == 3 else xo[:, 0]), yo


class RobotLogDataModule(SyntheticOrRoot, L.LightningDataModule):
    """Robot logs of one arm (or ``arm="both"``) as raw (x, y) batches of :class:`RobotLogSamples`: x [B, 11]
    or [B, 2, 11], y [B, 7] or [B, 2, 7]; train / val / test logs of a seeded split (``split_seed``).

    ``joint_noise_copies`` > 0 adds that many joint-noise copies (``joint_noise_std`` rad) of every training
    sample (:func:`joint_noise_samples`, the projection of ``ROOT/camera.json``; seeded by ``split_seed``) to
    ``datasets["train"]``. Val and test stay as logged. ``root_dir`` is the folder read (after ``setup``).

    With ``root`` unset, synthetic logs (Baxter URDF in PyBullet, operator-like motion) are generated once.
    """

    synthetic_kind = "robot_logs"

    def __init__(self, root: str | None = None, arm: str = "right", delta: int = 30, batch_size: int = 256,
                 num_workers: int = 0, split_seed: int = 0, skip_bad: bool = False, synthetic: dict | None = None,
                 clip_to_limits: bool = False, joint_noise_copies: int = 0, joint_noise_std: float = 0.15):
        super().__init__()
        self.save_hyperparameters(ignore=["synthetic"])
        self.root = root
        self.synthetic = dict(synthetic or {})
        self.generation_s = 0.0
        self.datasets: dict[str, RobotLogSamples] = {}
        self.root_dir: Path | None = None
        self.clipped_values = 0

    def setup(self, stage: str | None = None) -> None:
        if self.datasets:
            return
        hp = self.hparams
        root = self.data_root()
        self.root_dir = root
        bad = BadItems(hp.skip_bad, "robot logs")
        limits = None
        if hp.clip_to_limits:
            from ego_lightning.sim.urdf import urdf_joint_limits

            limits = urdf_joint_limits()
        logs = {}
        for p in list_logs(root):
            try:
                logs[p.stem] = read_log(p)
            except DataFormatError as e:
                bad.add(e)
                continue
            if limits is not None:
                self.clipped_values += clip_to_limits(logs[p.stem], limits, p)
        bad.report()
        if not logs:
            raise ValueError(f"no usable robot log in {root}")
        self.split = split_logs(list(logs), hp.split_seed)
        train = RobotLogSamples([logs[n] for n in self.split["train"]], hp.arm, hp.delta)
        if hp.joint_noise_copies:
            cam_path = root / "camera.json"
            if not cam_path.is_file():
                raise DataFormatError(cam_path, "missing: joint-noise augmentation projects with the logs' camera")
            from ego_lightning.sim.camera import CameraCalibration

            arms = ARMS if hp.arm == "both" else (hp.arm,)
            train.x, train.y = joint_noise_samples(train.x, train.y, arms, int(hp.joint_noise_copies),
                                                   float(hp.joint_noise_std), CameraCalibration.from_json(cam_path),
                                                   seed=int(hp.split_seed))
        self.datasets = {"train": train}
        for s in ("val", "test"):
            names = self.split[s] or self.split["train"][:1]
            self.datasets[s] = RobotLogSamples([logs[n] for n in names], hp.arm, hp.delta)

    def _loader(self, split, shuffle):
        return DataLoader(self.datasets[split], batch_size=self.hparams.batch_size, shuffle=shuffle,
                          num_workers=self.hparams.num_workers)
