"""The stage store (SPEC §8): finished runs that other runs reuse, keyed by a hash of what decides them.

Layout::

    <paths.stage_store>/<stage>/<key>/            the run directory itself (results.json, checkpoints/, logs)
    <paths.stage_store>/<stage>/<key>/STAGE.json  written last: {"stage", "key", "run_dir", "ckpt", "deciding",
                                                  "versions", "format", ...}
    <paths.stage_store>/<stage>/.<key>.lock       held while the run trains

This module is the store's file layer only (records, locks, listing, pruning). What goes into a key — a stage's
own config subtree, the versions of the data it read and its upstream's key — is decided by
``ego_lightning.pipeline``. A run is reused only when its ``STAGE.json`` names an existing checkpoint; a run dir
without it (a crash) is retrained.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from filelock import FileLock

from ego_lightning.utils.io import atomic_write_json

log = logging.getLogger(__name__)

STAGE_FILE = "STAGE.json"
STORE_FORMAT = 2
"""Layout version of ``STAGE.json`` records (2: per-stage keys with data versions and the upstream's key)."""


def stage_dir(store: str | Path, stage: str, key: str) -> Path:
    return Path(store) / stage / key


@contextmanager
def locked(store: str | Path, stage: str, key: str) -> Iterator[None]:
    """Hold the store's lock of (stage, key): parallel sweep jobs that need one stage train it once."""
    lock = Path(store) / stage / f".{key}.lock"
    lock.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(lock)):
        yield


def lookup(store: str | Path, stage: str, key: str) -> dict | None:
    """The record of a finished run of ``stage`` with ``key``, or None (none, unfinished, or checkpoint gone)."""
    p = stage_dir(store, stage, key) / STAGE_FILE
    if not p.is_file():
        return None
    rec = json.loads(p.read_text())
    if rec.get("format") != STORE_FORMAT:
        log.warning("stage store: %s was written by an older ego_lightning; it will be retrained "
                    "(`python -m ego_lightning.stages prune` removes such entries)", p)
        return None
    if not rec.get("ckpt") or not Path(rec["ckpt"]).is_file():
        log.warning("stage store: %s names a missing checkpoint %s; it will be retrained", p, rec.get("ckpt"))
        return None
    return rec


def record(store: str | Path, stage: str, key: str, run_dir: str | Path, ckpt: str | Path,
           deciding: Mapping | None = None, **extra: Any) -> dict:
    """Write ``STAGE.json`` (atomically) marking a finished run as reusable; returns the record."""
    rec = {"stage": stage, "key": key, "format": STORE_FORMAT, "run_dir": str(run_dir), "ckpt": str(ckpt),
           "finished": time.time(), **extra, "deciding": dict(deciding or {})}
    atomic_write_json(stage_dir(store, stage, key) / STAGE_FILE, rec)
    return rec


def remove_unfinished(store: str | Path, stage: str, key: str) -> Path:
    """The run dir for (stage, key), emptied of an unfinished (crashed) run."""
    run_dir = stage_dir(store, stage, key)
    if run_dir.exists():
        log.warning("stage store: removing the unfinished %s run %s", stage, run_dir)
        shutil.rmtree(run_dir)
    return run_dir


def entries(store: str | Path) -> list[dict]:
    """Every ``STAGE.json`` of the store as its record plus ``"path"`` and ``"ckpt_exists"`` (unreadable records
    come back with ``"error"``), oldest first."""
    out = []
    for p in sorted(Path(store).glob(f"*/*/{STAGE_FILE}")):
        try:
            rec = json.loads(p.read_text())
        except (OSError, ValueError) as e:
            rec = {"stage": p.parent.parent.name, "key": p.parent.name, "error": f"{type(e).__name__}: {e}"}
        rec["path"] = str(p)
        rec["ckpt_exists"] = bool(rec.get("ckpt")) and Path(rec["ckpt"]).is_file()
        out.append(rec)
    return sorted(out, key=lambda r: r.get("finished") or 0.0)


def stale_reason(rec: Mapping, current_versions: Callable[[str], str | None]) -> str | None:
    """Why a store record is no longer usable (None: it is): unreadable, an older record format, its checkpoint
    gone, or a data version that is not the current one (``current_versions(kind)``; None = not synthetic)."""
    if rec.get("error"):
        return f"unreadable ({rec['error']})"
    if rec.get("format") != STORE_FORMAT:
        return "written by an older ego_lightning (no store format)"
    if not rec.get("ckpt_exists"):
        return f"checkpoint {rec.get('ckpt')} is gone"
    for kind, version in (rec.get("versions") or {}).items():
        if str(version).startswith("root:"):  # a real data folder: kept while its checkpoint exists
            continue
        now = current_versions(kind)
        if now is not None and version != now:
            return f"{kind} data version {version} is not the current {now}"
    return None


def prune(store: str | Path, current_versions: Callable[[str], str | None], dry_run: bool = False) -> list[dict]:
    """Remove the entries :func:`stale_reason` rejects: their ``STAGE.json`` and, for runs the store itself
    trained (run dir = the entry's folder), the run dir. Returns the removed records with ``"reason"``."""
    removed = []
    for rec in entries(store):
        reason = stale_reason(rec, current_versions)
        if reason is None:
            continue
        rec["reason"] = reason
        removed.append(rec)
        if dry_run:
            continue
        folder = Path(rec["path"]).parent
        owned = Path(rec.get("run_dir") or "").resolve() == folder.resolve()
        if owned:
            shutil.rmtree(folder, ignore_errors=True)
        else:
            Path(rec["path"]).unlink(missing_ok=True)
            if folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()
    return removed


__all__ = ["STAGE_FILE", "STORE_FORMAT", "entries", "locked", "lookup", "prune", "record", "remove_unfinished",
           "stage_dir", "stale_reason"]
