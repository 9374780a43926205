"""Unlabelled Baxter robot activity logs (SPEC §2.3).

Layout::

    ROOT/logs/<log_id>.csv   30 Hz: t, then per arm <arm>_u, <arm>_v, <arm>_s0 ... <arm>_w2
    ROOT/camera.json         the calibration that projected the grippers (ego_lightning.sim.camera)

A sample for one arm at time t is (Z_t: 7 joints, Y_t: (u, v), Y_{t+Δ}: (u, v), Z_{t+Δ}: 7 joints); the
manipulation network maps the first three to the last. One network per arm: samples are per arm, or both
arms side by side (``arm="both"``: x ``[2, 11]``, y ``[2, 7]``, left then right) for a module holding one
network per arm.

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
"""

from __future__ import annotations

import csv
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from ego_lightning.classes import ARMS, JOINTS
from ego_lightning.data.cached import SyntheticOrRoot
from ego_lightning.data.errors import BadItems, DataFormatError

log = logging.getLogger(__name__)


def log_columns() -> list[str]:
    cols = ["t"]
    for arm in ARMS:
        cols += [f"{arm}_u", f"{arm}_v"] + [f"{arm}_{j}" for j in JOINTS]
    return cols


LOG_COLUMNS = tuple(log_columns())


def read_log(path: str | Path) -> dict[str, np.ndarray]:
    """Read and check one log: every SPEC column present (any order, keyed by name), numbers, no NaN,
    strictly increasing ``t``. Returns column -> (T,) float64."""
    path = Path(path)
    with open(path, newline="") as f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except StopIteration:
            raise DataFormatError(path, "empty file (no header)") from None
        header = [h.strip() for h in header]
        missing = [c for c in LOG_COLUMNS if c not in header]
        if missing:
            raise DataFormatError(path, f"missing columns {missing}", ",".join(missing))
        pos = {c: header.index(c) for c in LOG_COLUMNS}
        rows = []
        for row_no, row in enumerate(reader, start=2):
            if not row:
                continue
            try:
                vals = [float(row[pos[c]]) for c in LOG_COLUMNS]
            except (ValueError, IndexError):
                raise DataFormatError(path, f"non-numeric or missing value in {row}", f"row {row_no}") from None
            bad = [c for c, v in zip(LOG_COLUMNS, vals) if not np.isfinite(v)]
            if bad:
                raise DataFormatError(path, f"NaN/inf in columns {bad}", f"row {row_no}")
            rows.append(vals)
    if not rows:
        raise DataFormatError(path, "no data rows")
    arr = np.asarray(rows, dtype=np.float64)
    t = arr[:, 0]
    nonincr = np.nonzero(np.diff(t) <= 0)[0]
    if len(nonincr):
        r = int(nonincr[0]) + 3  # header is row 1, first data row is row 2
        raise DataFormatError(path, f"time t is not strictly increasing ({t[nonincr[0]]} then {t[nonincr[0] + 1]})",
                              f"row {r}, column t")
    return {c: arr[:, i] for i, c in enumerate(LOG_COLUMNS)}


def write_log(path: str | Path, columns: dict[str, np.ndarray]) -> None:
    """Write one log with the SPEC columns in SPEC order (atomic)."""
    from ego_lightning.utils.io import atomic_path

    missing = [c for c in LOG_COLUMNS if c not in columns]
    if missing:
        raise ValueError(f"log for {path} lacks columns {missing}")
    arr = np.stack([np.asarray(columns[c], dtype=np.float64) for c in LOG_COLUMNS], axis=1)
    with atomic_path(path) as tmp:
        np.savetxt(tmp, arr, delimiter=",", header=",".join(LOG_COLUMNS), comments="", fmt="%.6f")


def clip_to_limits(cols: dict[str, np.ndarray], limits: dict[str, dict[str, tuple[float, float]]],
                   path: str | Path = "log") -> int:
    """Clip every ``<arm>_<joint>`` column of ``cols`` (in place) to ``limits[arm][joint] = (lower, upper)``;
    warn once, naming ``path`` and the count per column, and return the number of values clipped."""
    counts = {}
    for arm, joints in limits.items():
        for j, (lo, hi) in joints.items():
            c = f"{arm}_{j}"
            if c not in cols:
                continue
            bad = int(np.count_nonzero((cols[c] < lo) | (cols[c] > hi)))
            if bad:
                counts[c] = bad
                cols[c] = np.clip(cols[c], lo, hi)
    total = sum(counts.values())
    if total:
        log.warning("%s: clipped %d joint value(s) outside the URDF limits to the limits (%s)", path, total,
                    ", ".join(f"{c}: {n}" for c, n in counts.items()))
    return total


def arm_arrays(log_cols: dict[str, np.ndarray], arm: str) -> tuple[np.ndarray, np.ndarray]:
    """(joints (T, 7) in s0..w2 order, uv (T, 2)) of one arm."""
    z = np.stack([log_cols[f"{arm}_{j}"] for j in JOINTS], axis=1)
    y = np.stack([log_cols[f"{arm}_u"], log_cols[f"{arm}_v"]], axis=1)
    return z, y


@dataclass
class Normalisation:
    """Mean/std of inputs and outputs, computed on the training split only."""

    x_mean: np.ndarray
    x_std: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray

    def as_dict(self) -> dict:
        return {k: getattr(self, k).tolist() for k in ("x_mean", "x_std", "y_mean", "y_std")}


class RobotLogSamples(Dataset):
    """(Z_t, Y_t, Y_{t+Δ}) -> Z_{t+Δ} samples of one arm over a set of logs.

    ``x``: float32 [11] = Z_t (7, s0..w2), Y_t (u, v), Y_{t+Δ} (u, v); ``y``: float32 [7] = Z_{t+Δ}.
    With ``arm="both"``: x [2, 11] and y [2, 7], rows left then right (the same instants).
    Normalised with ``norm`` when given.
    """

    def __init__(self, logs: Sequence[dict[str, np.ndarray]], arm: str, delta: int = 30,
                 norm: Normalisation | None = None):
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
        self.norm = norm

    def fit_normalisation(self) -> Normalisation:
        eps = 1e-6
        return Normalisation(self.x.mean(0), self.x.std(0) + eps, self.y.mean(0), self.y.std(0) + eps)

    def __len__(self) -> int:
        return len(self.x)

    def __getitem__(self, i: int):
        x, y = self.x[i], self.y[i]
        if self.norm is not None:
            x = (x - self.norm.x_mean) / self.norm.x_std
            y = (y - self.norm.y_mean) / self.norm.y_std
        return torch.as_tensor(x, dtype=torch.float32), torch.as_tensor(y, dtype=torch.float32)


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


def list_logs(root: str | Path) -> list[Path]:
    folder = Path(root) / "logs"
    if not folder.is_dir():
        raise DataFormatError(folder, "missing: a robot-log folder must hold logs/<log_id>.csv (SPEC §2.3)")
    paths = sorted(folder.glob("*.csv"))
    if not paths:
        raise DataFormatError(folder, "holds no .csv logs")
    return paths


def split_logs(names: Sequence[str], seed: int, val_fraction: float = 0.1, test_fraction: float = 0.2):
    ids = sorted(names)
    perm = np.random.default_rng(seed).permutation(len(ids))
    n_test = max(1, round(len(ids) * test_fraction)) if len(ids) >= 3 else 0
    n_val = max(1, round(len(ids) * val_fraction)) if len(ids) >= 3 else 0
    pick = lambda sl: sorted(ids[i] for i in perm[sl])  # noqa: E731
    return {"test": pick(slice(0, n_test)), "val": pick(slice(n_test, n_test + n_val)),
            "train": pick(slice(n_test + n_val, None))}


class RobotLogDataModule(SyntheticOrRoot, L.LightningDataModule):
    synthetic_kind = "robot_logs"

    """Robot logs of one arm (or ``arm="both"``) as (x, y) batches, normalised with statistics from the
    training logs only (``normalise=false`` leaves them raw; ``norm`` still holds the training statistics).

    ``joint_noise_copies`` > 0 adds that many joint-noise copies (``joint_noise_std`` rad) of every training
    sample (:func:`joint_noise_samples`, the projection of ``ROOT/camera.json``; seeded by ``split_seed``) to
    ``datasets["train"]``; :attr:`norm` stays that of the original training samples. Val and test stay as logged.

    With ``root`` unset, synthetic logs (Baxter URDF in PyBullet, operator-like motion) are generated once.
    """

    def __init__(self, root: str | None = None, arm: str = "right", delta: int = 30, batch_size: int = 256,
                 num_workers: int = 0, split_seed: int = 0, skip_bad: bool = False, synthetic: dict | None = None,
                 normalise: bool = True, clip_to_limits: bool = False, joint_noise_copies: int = 0,
                 joint_noise_std: float = 0.15):
        super().__init__()
        self.save_hyperparameters(ignore=["synthetic"])
        self.root = root
        self.synthetic = dict(synthetic or {})
        self.norm: Normalisation | None = None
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
        self.norm = train.fit_normalisation()
        if hp.joint_noise_copies:
            cam_path = root / "camera.json"
            if not cam_path.is_file():
                raise DataFormatError(cam_path, "missing: joint-noise augmentation projects with the logs' camera")
            from ego_lightning.sim.camera import CameraCalibration

            arms = ARMS if hp.arm == "both" else (hp.arm,)
            train.x, train.y = joint_noise_samples(train.x, train.y, arms, int(hp.joint_noise_copies),
                                                   float(hp.joint_noise_std), CameraCalibration.from_json(cam_path),
                                                   seed=int(hp.split_seed))
        train.norm = self.norm if hp.normalise else None
        self.datasets = {"train": train}
        for s in ("val", "test"):
            names = self.split[s] or self.split["train"][:1]
            self.datasets[s] = RobotLogSamples([logs[n] for n in names], hp.arm, hp.delta,
                                               self.norm if hp.normalise else None)

    def _loader(self, split, shuffle):
        return DataLoader(self.datasets[split], batch_size=self.hparams.batch_size, shuffle=shuffle,
                          num_workers=self.hparams.num_workers)
