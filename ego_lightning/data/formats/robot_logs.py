"""Unlabelled Baxter robot activity logs (SPEC §2.3): reading, writing and checking the logs.

Layout::

    ROOT/logs/<log_id>.csv   30 Hz: t, then per arm <arm>_u, <arm>_v, <arm>_s0 ... <arm>_w2
    ROOT/camera.json         the calibration that projected the grippers (ego_lightning.sim.camera)

Columns are keyed by name, never by position (Baxter's ``/robot/joint_states`` lists joints alphabetically).
:func:`clip_to_limits` clips joint angles outside the URDF limits, with one warning per log naming the file and
counting the clipped values per column. The samples, Dataset and DataModule are in
:mod:`ego_lightning.data.robot_logs`.
"""

from __future__ import annotations

import csv
import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ego_lightning.classes import ARMS, JOINTS
from ego_lightning.data.errors import DataFormatError
from ego_lightning.utils.io import atomic_path

log = logging.getLogger(__name__)


def log_columns() -> list[str]:
    """The SPEC's columns in SPEC order: ``t``, then per arm (left, right) ``u, v, s0 ... w2``."""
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


def list_logs(root: str | Path) -> list[Path]:
    """``ROOT/logs/*.csv``, sorted; DataFormatError when the folder is missing or empty."""
    folder = Path(root) / "logs"
    if not folder.is_dir():
        raise DataFormatError(folder, "missing: a robot-log folder must hold logs/<log_id>.csv (SPEC §2.3)")
    paths = sorted(folder.glob("*.csv"))
    if not paths:
        raise DataFormatError(folder, "holds no .csv logs")
    return paths


def split_logs(names: Sequence[str], seed: int, val_fraction: float = 0.1,
               test_fraction: float = 0.2) -> dict[str, list[str]]:
    """Seeded split of log names into test, val and train (at least one test and one val log from 3 logs on)."""
    ids = sorted(names)
    perm = np.random.default_rng(seed).permutation(len(ids))
    n_test = max(1, round(len(ids) * test_fraction)) if len(ids) >= 3 else 0
    n_val = max(1, round(len(ids) * val_fraction)) if len(ids) >= 3 else 0
    pick = lambda sl: sorted(ids[i] for i in perm[sl])
    return {"test": pick(slice(0, n_test)), "val": pick(slice(n_test, n_test + n_val)),
            "train": pick(slice(n_test + n_val, None))}
