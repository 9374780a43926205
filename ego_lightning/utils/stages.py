"""The stage store (SPEC §8): finished runs that other runs reuse, keyed by a hash of what decides them.

Layout::

    <paths.stage_store>/<stage>/<key>/            the run directory itself (results.json, checkpoints/, logs)
    <paths.stage_store>/<stage>/<key>/STAGE.json  written last: {"stage", "key", "run_dir", "ckpt", "deciding"}
    <paths.stage_store>/<stage>/.<key>.lock       held while the run trains

``key`` = sha1 of the resolved config keys that decide the stage's result: ``model``, ``data``, ``scale``, ``seed``,
``data_seed``, ``experiment`` and the trainer's schedule keys, minus paths, workers and logging
(:data:`IGNORED_KEYS`, and per resolver ``hash_ignore``). A run is reused only when its ``STAGE.json`` names an
existing checkpoint; a run dir without it (a crash) is retrained. The lock makes parallel sweep jobs that need the
same stage train it once: the others wait and then reuse it.

:func:`resolve_hand_net` is the regressor experiments' ``upstream_resolver`` (see ``ego_lightning.train``).
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from filelock import FileLock
from omegaconf import DictConfig, OmegaConf, open_dict

from ego_lightning.utils.io import atomic_write_json
from ego_lightning.utils.run import UserError

log = logging.getLogger(__name__)

STAGE_FILE = "STAGE.json"
IGNORED_KEYS = frozenset({"cache_dir", "data_dir", "num_workers", "persistent_workers", "pin_memory", "log_images",
                          "output_dir", "log_dir", "root_dir", "default_root_dir", "enable_progress_bar"})
"""Key names dropped (at any depth) before hashing: where things are written, not what is computed."""
DEFAULT_HASH_IGNORE = ("regressor_epochs", "regressor_train_stride", "manipulation_epochs")
"""Scale keys of later stages' schedules: they sit in every ``scale`` node but do not change an upstream stage."""
_VIDEO_KEYS = ("clips", "clip_frames", "val_clips", "test_clips")
_LOG_KEYS = ("logs", "log_frames")
_HAND_NET_KEYS = ("egohands_frames_per_video", "hand_net_epochs", "hand_net_bypass_epochs", "hand_net_recon_epochs")
STAGE_HASH_IGNORE = {
    "hand_net": DEFAULT_HASH_IGNORE + _VIDEO_KEYS + _LOG_KEYS,
    "regressor": ("manipulation_epochs",) + _LOG_KEYS,
    "manipulation": ("regressor_epochs", "regressor_train_stride") + _VIDEO_KEYS + _HAND_NET_KEYS,
}
"""Per stage, the scale keys of the other stages' data and schedules: the hand network trains on EgoHands only,
so more interaction clips or robot logs at a scale reuse it."""

TRAINER_SCHEDULE_KEYS = ("max_epochs", "min_epochs", "max_steps", "precision", "limit_train_batches",
                         "accumulate_grad_batches", "gradient_clip_val", "gradient_clip_algorithm", "deterministic")


# ----------------------------------------------------------------------------------------------- checkpoints
def _torch_load(path: Path, what: str) -> dict:
    if not path.exists():
        raise UserError(f"{what}={path}: the file does not exist")
    if not path.is_file():
        raise UserError(f"{what}={path}: not a file")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means "not a checkpoint"
        raise UserError(f"{what}={path}: not a PyTorch checkpoint ({type(e).__name__}: {str(e)[:200]})") from None
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
        raise UserError(f"{what}={path}: not a Lightning checkpoint (no 'state_dict')")
    return ckpt


def read_checkpoint_meta(path: str | Path, stage: str, what: str = "checkpoint") -> dict:
    """The ``ego_lightning`` metadata of a checkpoint of ``stage``; a clear :class:`UserError` otherwise."""
    ckpt = _torch_load(Path(path), what)
    meta = ckpt.get("ego_lightning") or {}
    if meta.get("stage") != stage:
        found = meta.get("stage")
        kind = f"a {found!r} checkpoint" if found else "not an ego_lightning checkpoint (no stage recorded)"
        raise UserError(f"{what}={path}: {kind}; expected a {stage!r} checkpoint")
    return dict(meta)


def load_hand_net_checked(path: str | Path, what: str = "hand_net_ckpt"):
    """``(HandNet in eval mode, its metadata, its hyper-parameters)`` of a hand-network checkpoint.

    Raises :class:`UserError` naming ``what`` and the path for a missing file, a non-checkpoint, another stage's
    checkpoint, or weights that do not fit the architecture the checkpoint records.
    """
    from ego_lightning.models.hand_net import HandNet

    path = Path(path)
    ckpt = _torch_load(path, what)
    meta = ckpt.get("ego_lightning") or {}
    if meta.get("stage") != "hand_net":
        found = meta.get("stage")
        kind = f"a {found!r} checkpoint" if found else "not an ego_lightning checkpoint (no stage recorded)"
        raise UserError(f"{what}={path}: {kind}; expected a 'hand_net' checkpoint")
    hp = dict(ckpt.get("hyper_parameters") or {})
    try:
        net = HandNet.from_config(hp["backbone"], hp["autoencoder"], hp["detector"], hp["image_size"])
        state = {k[len("net."):]: v for k, v in ckpt["state_dict"].items() if k.startswith("net.")}
        net.load_state_dict(state)
    except (KeyError, RuntimeError, ValueError, TypeError) as e:
        raise UserError(f"{what}={path}: its weights do not fit the hand-network architecture it records "
                        f"({type(e).__name__}: {str(e)[:300]})") from None
    net.requires_grad_(False)
    return net.eval(), dict(meta), hp


# ----------------------------------------------------------------------------------------------- hashing
def _strip(obj: Any, ignored: frozenset) -> Any:
    if isinstance(obj, Mapping):
        return {k: _strip(v, ignored) for k, v in sorted(obj.items()) if k not in ignored}
    if isinstance(obj, (list, tuple)):
        return [_strip(v, ignored) for v in obj]
    return obj


def deciding_config(cfg: DictConfig, extra_ignored: Iterable[str] = ()) -> dict:
    """The part of a resolved run config that decides its result (see the module docstring)."""
    c = OmegaConf.to_container(cfg, resolve=True)
    trainer = c.get("trainer") or {}
    picked = {
        "experiment": c.get("experiment"),
        "model": c.get("model"),
        "data": c.get("data"),
        "scale": c.get("scale"),
        "seed": c.get("seed"),
        "data_seed": c.get("data_seed"),
        "trainer": {k: trainer.get(k) for k in TRAINER_SCHEDULE_KEYS if k in trainer},
    }
    return _strip(picked, IGNORED_KEYS | frozenset(extra_ignored))


def config_hash(deciding: Mapping) -> str:
    return hashlib.sha1(json.dumps(deciding, sort_keys=True, default=str).encode()).hexdigest()[:16]


def hash_ignore_of(stage: str) -> tuple[str, ...]:
    """The scale keys left out of ``stage``'s key (:data:`STAGE_HASH_IGNORE`, else :data:`DEFAULT_HASH_IGNORE`)."""
    return STAGE_HASH_IGNORE.get(stage, DEFAULT_HASH_IGNORE)


def stage_key(cfg: DictConfig, stage: str, extra_ignored: Iterable[str] | None = None) -> tuple[dict, str]:
    """``(deciding config, key)`` of a ``stage`` run of ``cfg``; ``extra_ignored`` defaults to the stage's own."""
    deciding = deciding_config(cfg, hash_ignore_of(stage) if extra_ignored is None else extra_ignored)
    return deciding, config_hash(deciding)


# ----------------------------------------------------------------------------------------------- the store
def stage_dir(store: str | Path, stage: str, key: str) -> Path:
    return Path(store) / stage / key


def lookup(store: str | Path, stage: str, key: str) -> dict | None:
    """The record of a finished run of ``stage`` with ``key``, or None (none, unfinished, or checkpoint gone)."""
    p = stage_dir(store, stage, key) / STAGE_FILE
    if not p.is_file():
        return None
    rec = json.loads(p.read_text())
    if not rec.get("ckpt") or not Path(rec["ckpt"]).is_file():
        log.warning("stage store: %s names a missing checkpoint %s; it will be retrained", p, rec.get("ckpt"))
        return None
    return rec


def record(store: str | Path, stage: str, key: str, run_dir: str | Path, ckpt: str | Path,
           deciding: Mapping | None = None, **extra: Any) -> dict:
    """Write ``STAGE.json`` (atomically) marking a finished run as reusable; returns the record."""
    rec = {"stage": stage, "key": key, "run_dir": str(run_dir), "ckpt": str(ckpt), "finished": time.time(),
           **extra, "deciding": dict(deciding or {})}
    atomic_write_json(stage_dir(store, stage, key) / STAGE_FILE, rec)
    return rec


# ----------------------------------------------------------------------------------------------- composing
def _hydra_choices() -> dict:
    try:
        from hydra.core.hydra_config import HydraConfig

        if HydraConfig.initialized():
            return dict(HydraConfig.get().runtime.choices)
    except Exception as e:  # noqa: BLE001 - outside a Hydra run there are no choices
        log.debug("no Hydra runtime choices: %s", e)
    return {}


def compose_upstream(cfg: DictConfig, experiment: str, overrides: Sequence[str] = ()) -> DictConfig:
    """The config of ``+experiment=<experiment>`` as this run would have it: same scale (with this run's scale
    values), seeds, trainer / callbacks / logger choices and paths, plus ``overrides``.

    Uses Hydra's compose API on the project's ``conf/`` (inside a running Hydra app its config search path).
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from ego_lightning.config import CONF_DIR

    choices = _hydra_choices()
    ovr = [f"+experiment={experiment}", f"scale={cfg.scale.name}", f"seed={cfg.seed}", f"data_seed={cfg.data_seed}"]
    for group in ("trainer", "callbacks", "logger"):
        if choices.get(group):
            ovr.append(f"{group}={choices[group]}")
    ovr += list(overrides)
    try:
        if GlobalHydra.instance().is_initialized():
            up = compose(config_name="train", overrides=ovr)
        else:
            with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
                up = compose(config_name="train", overrides=ovr)
    except Exception as e:  # noqa: BLE001 - a bad override is the user's to fix
        raise UserError(f"cannot compose the upstream {experiment!r} config with overrides {ovr}: {e}") from None
    with open_dict(up):
        up.scale = OmegaConf.create(OmegaConf.to_container(cfg.scale, resolve=True))
        for key in ("root_dir", "data_dir", "outputs_dir", "stage_store"):
            up.paths[key] = str(OmegaConf.select(cfg, f"paths.{key}"))
    return up


def _set_run_dir(up: DictConfig, run_dir: Path) -> None:
    with open_dict(up):
        up.paths.output_dir = str(run_dir)
        up.paths.log_dir = str(run_dir)


def ensure_stage(up: DictConfig, store: str | Path, stage: str,
                 extra_ignored: Iterable[str] | None = None) -> dict:
    """Reuse the finished run of ``up``'s config from the store, or train it (once, under a file lock).

    Returns the store record plus ``"reused"`` (bool) and ``"seconds"`` (time spent here, waiting included).
    """
    from ego_lightning.train import train

    t0 = time.perf_counter()
    deciding, key = stage_key(up, stage, extra_ignored)
    rec = lookup(store, stage, key)
    if rec is None:
        lock_path = Path(store) / stage / f".{key}.lock"
        lock_path.parent.mkdir(parents=True, exist_ok=True)
        with FileLock(str(lock_path)):
            rec = lookup(store, stage, key)
            if rec is None:
                run_dir = stage_dir(store, stage, key)
                if run_dir.exists():
                    log.warning("stage store: removing the unfinished %s run %s", stage, run_dir)
                    shutil.rmtree(run_dir)
                _set_run_dir(up, run_dir)
                log.info("stage store: no finished %s run with key %s; training it in %s", stage, key, run_dir)
                res, objs = train(up)
                ckpt = objs.get("checkpoint")
                if not ckpt or not Path(ckpt).is_file():
                    raise UserError(f"the upstream {stage} run in {run_dir} finished without a checkpoint")
                rec = record(store, stage, key, run_dir, ckpt, deciding, results=str(run_dir / "results.json"),
                             test_metrics={k: (v or {}).get("mean") for k, v in (res.get("metrics") or {}).items()
                                           if isinstance(v, dict)})
                rec["reused"] = False
    if "reused" not in rec:
        rec["reused"] = True
        log.info("stage store: reusing the finished %s run %s", stage, rec["run_dir"])
    rec["seconds"] = time.perf_counter() - t0
    return rec


# ----------------------------------------------------------------------------------------------- resolvers
def register_run(cfg: DictConfig, stage: str, ckpt: str | Path | None, run_dir: str | Path,
                 hash_ignore: Sequence[str] | None = None) -> dict | None:
    """Make a finished run (e.g. a plain ``+experiment=hand_net``) reusable from the store: writes a ``STAGE.json``
    pointing at ``run_dir`` / ``ckpt`` under its config hash, unless a finished run with that key is there.
    Returns the record (None without a checkpoint)."""
    if not ckpt or not Path(ckpt).is_file():
        return None
    store = OmegaConf.select(cfg, "paths.stage_store")
    if not store:
        return None
    deciding, key = stage_key(cfg, stage, hash_ignore)
    if Path(run_dir).resolve() == stage_dir(store, stage, key).resolve():
        return None  # trained by ensure_stage, which holds the lock and records it itself
    lock = Path(store) / stage / f".{key}.lock"
    lock.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(lock)):
        existing = lookup(store, stage, key)
        if existing is not None:
            return existing
        return record(store, stage, key, run_dir, ckpt, deciding, results=str(Path(run_dir) / "results.json"))


def resolve_hand_net(cfg: DictConfig, experiment: str = "hand_net", overrides: Sequence[str] = (),
                     hash_ignore: Sequence[str] | None = None) -> dict:
    """``upstream_resolver`` of the regressor experiments (contract: ``ego_lightning.train``).

    With ``cfg.hand_net_ckpt`` set, that checkpoint is checked and used. Otherwise the hand network that
    ``+experiment=<experiment> <overrides>`` would train with this run's scale, seed and data seed is reused from
    the stage store or trained first. The checkpoint goes to the model and the datamodule as ``hand_net_ckpt``.
    """
    import lightning as L

    given = cfg.get("hand_net_ckpt")
    t0 = time.perf_counter()
    if given:
        path = Path(str(given)).expanduser().resolve()
        load_hand_net_checked(path, "hand_net_ckpt")
        run_dir = path.parent.parent if path.parent.name == "checkpoints" else path.parent
        info = {"source": "hand_net_ckpt", "ckpt": str(path), "run_dir": str(run_dir)}
        secs = time.perf_counter() - t0
    else:
        up = compose_upstream(cfg, experiment, overrides)
        rec = ensure_stage(up, cfg.paths.stage_store, "hand_net", hash_ignore)
        load_hand_net_checked(rec["ckpt"], f"stage store {rec['run_dir']} checkpoint")
        info = {"source": "stage_store" if rec["reused"] else "trained", "ckpt": rec["ckpt"],
                "run_dir": rec["run_dir"], "key": rec["key"], "results": rec.get("results"),
                "test_metrics": rec.get("test_metrics"), "overrides": list(overrides)}
        secs = 0.0 if rec["reused"] else rec["seconds"]
        if not rec["reused"]:
            L.seed_everything(cfg.seed, workers=True)  # the regressor starts from the same RNG state either way
    ckpt = info["ckpt"]
    return {"upstream": {"hand_net": info}, "model_kwargs": {"hand_net_ckpt": ckpt},
            "data_kwargs": {"hand_net_ckpt": ckpt}, "timing": {"hand_net": secs}}


__all__ = [
    "DEFAULT_HASH_IGNORE",
    "STAGE_HASH_IGNORE",
    "hash_ignore_of",
    "stage_key",
    "compose_upstream",
    "config_hash",
    "deciding_config",
    "ensure_stage",
    "load_hand_net_checked",
    "lookup",
    "read_checkpoint_meta",
    "record",
    "register_run",
    "resolve_hand_net",
    "stage_dir",
]
