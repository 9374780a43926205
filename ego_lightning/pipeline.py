"""The chaining of stages, in one place: resolve, train and register upstream stages, and build the feature cache.

``python -m ego_lightning.train`` instantiates ``cfg.pipeline`` (``_target_: ego_lightning.pipeline.prepare``) and
calls it before building anything; ``prepare`` may call :func:`ego_lightning.train.train` for an upstream stage
that the store does not hold yet, and ``train`` never calls back into this module (it only names it in the
config). What ``prepare`` does for a run:

1. its **store key** (:func:`store_key`): a hash of the experiment, the model and data nodes (without paths), the
   common scale keys plus the scale subtrees of its own stage and of the data kind it reads, the seeds, the
   trainer's schedule, the **version of that data kind** (``data.synthetic.kind_version``; a real ``data.root``
   counts by its path) and its **upstream's key**. So more interaction clips do not retrain a hand network, and
   a new clip generator does not retrain one either, while a new EgoHands generator does;
2. its **upstream** (``cfg.pipeline.upstream``, e.g. ``{hand_net: {experiment: hand_net, overrides: []}}``): a
   given ``hand_net_ckpt=PATH`` or the store's finished run of that experiment at this scale and seeds, trained
   there first (once, under a lock) when missing; the same for ``regressor`` (``table4``'s perception, given by
   ``callbacks.sim_rollout.perception_ckpt``), whose own hand network is resolved in turn. The checkpoint is
   opened once (:func:`ego_lightning.checkpoints.read`) and the network handed to the model;
3. the **feature cache** of the regressor's data (:func:`feature_step`), keyed by g's weights;
4. writes the resolved upstream checkpoint, the feature folder and the key into the run's config, before the
   checkpoint callback stores it, so every checkpoint can be evaluated on its own.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hydra.utils import get_class
from omegaconf import DictConfig, OmegaConf, open_dict

from ego_lightning import checkpoints
from ego_lightning.data.features import FeatureCache, ensure_feature_cache
from ego_lightning.data.synthetic import BackgroundGeneration, ensure_synthetic, is_generated, kind_version
from ego_lightning.data.videos import InteractionVideos
from ego_lightning.utils import stages as store
from ego_lightning.utils.errors import UserError
from ego_lightning.utils.hashing import config_hash, state_digest, strip_keys

log = logging.getLogger(__name__)

IGNORED_KEYS = frozenset({"cache_dir", "data_dir", "num_workers", "persistent_workers", "pin_memory", "log_images",
                          "output_dir", "log_dir", "root_dir", "default_root_dir", "enable_progress_bar",
                          "synthetic", "features_dir", "hand_net_ckpt", "logs_dir", "method_logs_dir",
                          "future_hand_net_ckpt", "kaze_cache", "pretrained_g_ckpt"})
"""Key names dropped (at any depth) before hashing: where things are written or read from, not what is computed
(the data a stage reads counts through its version and scale subtree, the upstream through its key)."""
COMMON_SCALE_KEYS = ("name", "image_size", "batch_size", "limit_batches")
TRAINER_SCHEDULE_KEYS = ("max_epochs", "min_epochs", "max_steps", "precision", "limit_train_batches",
                         "accumulate_grad_batches", "gradient_clip_val", "gradient_clip_algorithm", "deterministic",
                         "devices", "num_nodes", "limit_val_batches", "check_val_every_n_epoch", "val_check_interval")
"""The trainer keys that change what is trained: the schedule, the number of processes (global batch, steps) and
when validation picks the best checkpoint."""
UPSTREAM_STAGES = ("hand_net", "regressor", "future_hand_net", "pretrained_g")
"""What ``pipeline.upstream`` may name: a hand network (the regressor's g and h), a future regressor (the
closed loop's perception, ``+experiment=table4``), a hand network trained on future annotations (the SSD-future
baselines: its detections of frame t are its prediction of t+Δ) and g's pretraining on the scene's objects (where
``+experiment=hand_net_pg`` starts its g: ``model.backbone.trunk_weights: stage``)."""
CHOICE_GROUPS = ("trainer", "callbacks", "logger")


# ----------------------------------------------------------------------------------------------- keys
def stage_of(cfg: DictConfig) -> str:
    """The stage a run's model trains (its LightningModule's ``stage``)."""
    cls = get_class(cfg.model._target_)
    return str(getattr(cls, "stage", cls.__name__))


def data_kind_of(cfg: DictConfig) -> str | None:
    """The data kind (egohands | videos | robot_logs) a run's DataModule reads."""
    return getattr(get_class(cfg.data._target_), "synthetic_kind", None) or None


def data_version(cfg: DictConfig, kind: str) -> str:
    """The version of the data a run reads: the generator's for synthetic data, the folder for a real root."""
    root = OmegaConf.select(cfg, "data.root")
    return f"root:{Path(str(root)).expanduser().resolve()}" if root else kind_version(kind)


def _plain(cfg: DictConfig, key: str) -> Any:
    node = OmegaConf.select(cfg, key)
    return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node


def store_key(cfg: DictConfig, upstream_keys: Mapping[str, str] | None = None) -> dict:
    """``{"stage", "key", "deciding", "versions", "upstream"}`` of a run (see the module docstring)."""
    stage, kind = stage_of(cfg), data_kind_of(cfg)
    versions = {kind: data_version(cfg, kind)} if kind else {}
    extra = ["robot_frames"] if OmegaConf.select(cfg, "data.robot_frames") else []  # always synthetic
    versions.update({k: kind_version(k) for k in extra})
    # data drawn in memory by a world generator (g's object set): that generator's version, not its scale subtree
    versions.update({k: kind_version(k) for k in getattr(get_class(cfg.data._target_), "generator_versions", ())})
    scale = _plain(cfg, "scale") or {}
    trainer = _plain(cfg, "trainer") or {}
    deciding = strip_keys({
        "experiment": cfg.get("experiment"),
        "model": _plain(cfg, "model"),
        "data": _plain(cfg, "data"),
        "scale": {k: scale.get(k) for k in (*COMMON_SCALE_KEYS, stage, kind, *extra) if k in scale},
        "seed": cfg.get("seed"),
        "data_seed": cfg.get("data_seed"),
        "trainer": {k: trainer.get(k) for k in TRAINER_SCHEDULE_KEYS if k in trainer},
        "optimized": [cfg.get("optimized_metric"), cfg.get("optimized_mode")],  # which checkpoint is the best
        "versions": versions,
        "upstream": dict(upstream_keys or {}),
    }, IGNORED_KEYS)
    return {"stage": stage, "key": config_hash(deciding), "deciding": deciding, "versions": versions,
            "upstream": dict(upstream_keys or {})}


# ----------------------------------------------------------------------------------------------- composing
def _hydra_choices() -> dict:
    from hydra.core.hydra_config import HydraConfig

    return dict(HydraConfig.get().runtime.choices) if HydraConfig.initialized() else {}


def compose_upstream(cfg: DictConfig, experiment: str, overrides: Sequence[str] = ()) -> DictConfig:
    """The config ``python -m ego_lightning.train +experiment=<experiment> <overrides>`` would run with this run's
    scale, seeds, trainer / callbacks / logger choices and paths."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from ego_lightning.config import CONF_DIR

    # the run's group choices (a composed upstream records the ones it was made with); its own override wins
    choices = dict(_plain(cfg, "pipeline.choices") or _hydra_choices())
    choices.update(o.split("=", 1) for o in overrides if o.split("=", 1)[0] in CHOICE_GROUPS)
    ovr = [f"+experiment={experiment}", f"scale={cfg.scale.name}", f"seed={cfg.seed}", f"data_seed={cfg.data_seed}"]
    if cfg.get("hand_net_experiment"):  # the hand network every stage of the chain reads (e.g. table4's perception's)
        ovr.append(f"hand_net_experiment={cfg.hand_net_experiment}")
    ovr += [f"{g}={choices[g]}" for g in CHOICE_GROUPS if choices.get(g)]
    ovr += [o for o in overrides if o.split("=", 1)[0] not in CHOICE_GROUPS]
    try:
        if GlobalHydra.instance().is_initialized():
            up = compose(config_name="train", overrides=ovr)
        else:
            with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
                up = compose(config_name="train", overrides=ovr)
    except Exception as e:  # noqa: BLE001 - a bad override is the user's to fix
        raise UserError(f"cannot compose the upstream {experiment!r} config with overrides {ovr}: {e}") from None
    with open_dict(up):
        up.pipeline.choices = {g: choices[g] for g in CHOICE_GROUPS if choices.get(g)}
        up.scale = OmegaConf.create(OmegaConf.to_container(cfg.scale, resolve=True))
        for key in ("root_dir", "data_dir", "outputs_dir", "stage_store", "output_dir", "log_dir"):
            up.paths[key] = str(OmegaConf.select(cfg, f"paths.{key}"))  # output dirs: set again by ensure_stage
    return up


def upstream_keys(cfg: DictConfig) -> dict[str, str]:
    """The store keys of ``cfg``'s upstream stages (``pipeline.upstream``), found without training anything: what
    its own store key hashes, so a stage with upstream stages of its own (a regressor under ``table4``) is looked up
    before anything is resolved."""
    keys = {}
    for name, spec in (_plain(cfg, "pipeline.upstream") or {}).items():
        spec = dict(spec or {})
        sub = compose_upstream(cfg, spec.get("experiment", name), list(spec.get("overrides") or []))
        keys[name] = store_key(sub, upstream_keys(sub))["key"]
    return keys


def ensure_stage(up: DictConfig) -> dict:
    """Reuse the store's finished run of ``up`` or train it (once, under the store's lock).

    Returns the store record plus ``"reused"`` (bool) and ``"seconds"`` (time spent here, waiting included)."""
    from ego_lightning.train import train

    t0 = time.perf_counter()
    key = store_key(up, upstream_keys(up))
    root = up.paths.stage_store
    rec = store.lookup(root, key["stage"], key["key"])
    if rec is None:
        with store.locked(root, key["stage"], key["key"]):
            rec = store.lookup(root, key["stage"], key["key"])
            if rec is None:
                run_dir = store.remove_unfinished(root, key["stage"], key["key"])
                with open_dict(up):
                    up.paths.output_dir = str(run_dir)
                    up.paths.log_dir = str(run_dir)
                log.info("stage store: no finished %s run with key %s; training it in %s", key["stage"], key["key"],
                         run_dir)
                res, objs = train(up)
                ckpt = objs.get("checkpoint")
                if not ckpt or not Path(ckpt).is_file():
                    raise UserError(f"the upstream {key['stage']} run in {run_dir} finished without a checkpoint")
                rec = store.record(root, key["stage"], key["key"], run_dir, ckpt, key["deciding"],
                                   versions=key["versions"], upstream=key["upstream"],
                                   results=str(run_dir / "results.json"),
                                   test_metrics={k: (v or {}).get("mean") for k, v in (res.get("metrics") or {}).items()
                                                 if isinstance(v, dict)})
                rec["reused"] = False
    if "reused" not in rec:
        rec["reused"] = True
        log.info("stage store: reusing the finished %s run %s", key["stage"], rec["run_dir"])
    rec["seconds"] = time.perf_counter() - t0
    return rec


# ----------------------------------------------------------------------------------------------- steps
def resolve_hand_net(cfg: DictConfig, experiment: str = "hand_net", overrides: Sequence[str] = ()) -> dict:
    """The hand network of a run: ``cfg.hand_net_ckpt`` if given, else the store's (trained first if missing).

    Returns ``{"hand_net": the network, "info": for results.json, "key": the upstream key, "seconds"}``; the
    checkpoint is read once."""
    given = cfg.get("hand_net_ckpt")
    t0 = time.perf_counter()
    if given:  # a .ckpt file, or a run directory of `ego_lightning.train` (its tested checkpoint)
        path = checkpoints.in_run(Path(str(given))).resolve()
        ckpt = checkpoints.read(path, expect_stage="hand_net")
        run_dir = path.parent.parent if path.parent.name == "checkpoints" else path.parent
        info = {"source": "hand_net_ckpt", "ckpt": str(path), "run_dir": str(run_dir)}
        hand_net = checkpoints.hand_net_from(ckpt)
        key = "weights:" + state_digest(hand_net.state_dict())[:16]
        return {"hand_net": hand_net, "info": info, "key": key, "seconds": time.perf_counter() - t0}
    got = resolve_stage_ckpt(cfg, None, experiment, overrides, expect_stage="hand_net")
    return {"hand_net": checkpoints.hand_net_from(got["checkpoint"]), "info": got["info"], "key": got["key"],
            "seconds": got["seconds"]}


def resolve_stage_ckpt(cfg: DictConfig, given: str | None, experiment: str, overrides: Sequence[str] = (),
                       expect_stage: str | None = None) -> dict:
    """A checkpoint of an upstream stage: ``given`` if set (a ``.ckpt`` file or a run directory,
    :func:`ego_lightning.checkpoints.in_run`), else the store's run of ``experiment`` at this run's
    scale and seeds (trained first if missing, its own upstream too). Returns ``{"ckpt" (its path), "checkpoint"
    (the loaded dict, read once here and checked to be of ``expect_stage``), "info", "key", "seconds"}``."""
    t0 = time.perf_counter()
    if given:  # a .ckpt file, or a run directory of `ego_lightning.train` (its tested checkpoint)
        path = checkpoints.in_run(Path(str(given))).resolve()
        ckpt = checkpoints.read(path, expect_stage=expect_stage)
        key = "weights:" + state_digest(ckpt.get("state_dict") or {})[:16]
        return {"ckpt": str(path), "checkpoint": ckpt, "info": {"source": "given", "ckpt": str(path)}, "key": key,
                "seconds": 0.0}
    rec = ensure_stage(compose_upstream(cfg, experiment, overrides))
    ckpt = checkpoints.read(rec["ckpt"], expect_stage=expect_stage)
    info = {"source": "stage_store" if rec["reused"] else "trained", "ckpt": rec["ckpt"], "run_dir": rec["run_dir"],
            "key": rec["key"], "results": rec.get("results"), "test_metrics": rec.get("test_metrics"),
            "overrides": list(overrides)}
    return {"ckpt": rec["ckpt"], "checkpoint": ckpt, "info": info, "key": rec["key"],
            "seconds": 0.0 if rec["reused"] else time.perf_counter() - t0}


def videos_root(data: DictConfig) -> tuple[Path, float]:
    """The interaction-video folder a data node reads (``root``, or the synthetic clips, generated on first use)
    and the seconds spent generating."""
    if data.get("root"):
        return Path(str(data.root)).expanduser(), 0.0
    syn = OmegaConf.to_container(data.synthetic, resolve=True)
    return ensure_synthetic("videos", return_seconds=True, **syn)


def feature_step(data: DictConfig, hand_net) -> dict:
    """Build (or reuse) the feature cache of ``data``'s videos under ``hand_net``'s g.

    Returns ``{"cache": FeatureCache, "seconds", "reused", "generation_s"}``."""
    root, gen_s = videos_root(data)
    videos = InteractionVideos(root, None, None, bool(data.get("skip_bad", False)))
    cache_dir = Path(str(data.cache_dir)) if data.get("cache_dir") else root.parent / ".features"
    cache, secs, reused = ensure_feature_cache(videos, hand_net.g, state_digest(hand_net.state_dict()), cache_dir,
                                               hand_net.image_size, dtype=str(data.get("feature_dtype", "float16")),
                                               batch_size=int(data.get("feature_batch_size", 32)))
    return {"cache": cache, "seconds": secs, "reused": reused, "generation_s": gen_s}


def prefetch_videos(cfg: DictConfig, upstream: Mapping[str, Mapping]) -> BackgroundGeneration | None:
    """Start drawing the synthetic interaction clips that ``cfg``'s feature cache will read in a background process,
    when they are not generated yet and a hand network is resolved first (trained, when the store lacks it): the
    clips do not depend on it, and the hand network's training leaves the second core mostly idle. None when there
    is nothing to overlap (a real ``data.root``, clips already generated, no hand network upstream)."""
    if "hand_net" not in upstream or not uses_features(cfg) or cfg.data.get("root"):
        return None
    syn = OmegaConf.to_container(cfg.data.synthetic, resolve=True)
    if is_generated("videos", **syn):
        return None
    return BackgroundGeneration("videos", **syn)


def uses_features(cfg: DictConfig) -> bool:
    return data_kind_of(cfg) == "videos" and "features_dir" in cfg.data


def attach_features(cfg: DictConfig, hand_net) -> dict:
    """Run :func:`feature_step` for ``cfg.data`` and point ``cfg.data.features_dir`` at the result; for data that
    reads detection logs (``data.logs_dir``), build the hand network's logs from the cache too."""
    step = feature_step(cfg.data, hand_net)
    with open_dict(cfg):
        cfg.data.features_dir = str(step["cache"].folder)
    if "logs_dir" in cfg.data:
        logs, secs, _ = logs_from_features(step["cache"], hand_net)
        step["seconds"] += secs
        with open_dict(cfg):
            cfg.data.logs_dir = str(logs.folder)
    return step


def _clip_sizes(videos: InteractionVideos, clip_ids) -> dict:
    from ego_lightning.data.features import native_size

    return {c: native_size(videos.sources[c]) for c in clip_ids}


def logs_from_features(cache: FeatureCache, hand_net, batch_size: int = 64):
    """The detection logs of every clip of a feature cache: h on the cached F of each frame (the cache's key covers
    the whole hand network, so the logs live inside it). Returns :func:`ensure_detection_logs`' triple."""
    import numpy as np
    import torch

    from ego_lightning.data.detections import ensure_detection_logs

    videos = InteractionVideos(cache.meta["data_root"], None, None, skip_bad=True)

    def batches(clip_id):
        f = cache.features(clip_id)
        for i in range(0, len(f), batch_size):
            yield torch.from_numpy(np.asarray(f[i : i + batch_size], dtype=np.float32))

    clips = sorted(cache.clips)
    return ensure_detection_logs(cache.folder / "detections", clips, batches, hand_net.top_per_class,
                                 hand_net.image_size, _clip_sizes(videos, clips),
                                 {"source": "features", "feature_cache": cache.key,
                                  "data_sha1": cache.meta["data_sha1"]})


def logs_from_frames(data: DictConfig, hand_net, splits=("val", "test"), batch_size: int = 32):
    """The detection logs of a whole hand network run on the decoded frames of ``data``'s ``splits`` clips (the
    seeded split of ``data.n_test`` / ``n_val`` / ``split_seed``), kept under ``data.cache_dir``'s sibling
    ``detections/<key>``. Returns :func:`ensure_detection_logs`' triple."""
    import hashlib
    import json

    import numpy as np
    import torch

    from ego_lightning.data.detections import ensure_detection_logs
    from ego_lightning.data.features import data_fingerprint
    from ego_lightning.data.videos import split_clips

    root, _ = videos_root(data)
    videos = InteractionVideos(root, None, None, bool(data.get("skip_bad", False)))
    split = split_clips(list(videos.clips), int(data.n_test), int(data.n_val), int(data.split_seed))
    clips = sorted(c for s in splits for c in split[s])
    sha1 = data_fingerprint(videos)
    digest = state_digest(hand_net.state_dict())
    key = hashlib.sha1(json.dumps({"net": digest, "data": sha1, "clips": clips}).encode()).hexdigest()[:16]
    cache_dir = Path(str(data.cache_dir)) if data.get("cache_dir") else root.parent / ".features"
    size = tuple(int(v) for v in hand_net.image_size)
    reader = InteractionVideos(root, size, None, skip_bad=True)

    def batches(clip_id):
        frames = reader.frames(clip_id)
        for i in range(0, len(frames), batch_size):
            x = np.stack([frames[t] for t in range(i, min(i + batch_size, len(frames)))])
            yield torch.from_numpy(x).permute(0, 3, 1, 2).contiguous()

    return ensure_detection_logs(cache_dir.parent / "detections" / key, clips, batches,
                                 lambda x: hand_net.top_per_class(hand_net.g(x)), size, _clip_sizes(videos, clips),
                                 {"source": "frames", "net_digest": digest, "data_sha1": sha1})


def _check_resume(cfg: DictConfig, hand_net) -> None:
    """A run resumed with ``ckpt_path=`` must continue on the hand network its checkpoint holds (else r would train
    on one g's features while h and the test use another's)."""
    if not cfg.get("ckpt_path"):
        return
    resumed = checkpoints.read(cfg.ckpt_path, expect_stage=stage_of(cfg))
    prefix = "predictor.hand_net."
    state = {k[len(prefix):]: v for k, v in resumed["state_dict"].items() if k.startswith(prefix)}
    if state and state_digest(state) != state_digest(hand_net.state_dict()):
        raise UserError(f"ckpt_path={cfg.ckpt_path} was trained on another hand network than this run resolves "
                        f"({cfg.get('hand_net_ckpt') or 'the stage store'}); resume with the hand_net_ckpt= it "
                        "was started with")


def prepare(cfg: DictConfig, upstream: Mapping[str, Mapping] | None = None,
            choices: Mapping[str, str] | None = None) -> dict:
    """``cfg.pipeline``'s target: the upstream stages, the feature cache and the store key of a run (module
    docstring). ``choices``: the config-group choices a composed upstream config was made with (read by
    :func:`compose_upstream` for its own upstream; nothing to do here). Returns ``{"upstream": info for
    results.json, "model_kwargs", "timing": seconds per step}``."""
    infos: dict[str, Any] = {}
    model_kwargs: dict[str, Any] = {}
    timing: dict[str, float] = {}
    up_keys: dict[str, str] = {}
    background = prefetch_videos(cfg, upstream or {})
    for name, spec in (upstream or {}).items():
        if name not in UPSTREAM_STAGES:
            raise UserError(f"pipeline.upstream.{name}: unknown upstream stage (known: {', '.join(UPSTREAM_STAGES)})")
        spec = dict(spec or {})
        if name == "regressor":  # the closed loop's perception (table4): its checkpoint goes to the rollout callback
            given = OmegaConf.select(cfg, "callbacks.sim_rollout.perception_ckpt")
            got = resolve_stage_ckpt(cfg, given, spec.get("experiment", "k10"), list(spec.get("overrides") or []),
                                     expect_stage="regressor")
            infos["regressor"], up_keys["regressor"], timing["regressor"] = got["info"], got["key"], got["seconds"]
            if OmegaConf.select(cfg, "callbacks.sim_rollout") is not None:
                with open_dict(cfg):
                    cfg.callbacks.sim_rollout.perception_ckpt = got["ckpt"]
            continue
        if name == "pretrained_g":  # g's initial weights (hand_net_pg): the checkpoint goes to the model
            got = resolve_stage_ckpt(cfg, cfg.get("pretrained_g_ckpt"), spec.get("experiment", "pretrain_g"),
                                     list(spec.get("overrides") or []), expect_stage="scene_pretrain")
            infos[name], up_keys[name], timing[name] = got["info"], got["key"], got["seconds"]
            model_kwargs["pretrained_g"] = got["ckpt"]
            continue
        if name == "future_hand_net":  # the SSD-future baselines: its detections of t are the method's t+Δ
            got = resolve_stage_ckpt(cfg, cfg.get("future_hand_net_ckpt"), spec.get("experiment", "hand_net_future1"),
                                     list(spec.get("overrides") or []), expect_stage="hand_net")
            infos[name], up_keys[name], timing[name] = got["info"], got["key"], got["seconds"]
            if "method_logs_dir" in cfg.data:  # ssd_future1/2: its detections of the validation and test clips
                logs, secs, reused = logs_from_frames(cfg.data, checkpoints.hand_net_from(got["checkpoint"]))
                infos["method_logs"] = {"dir": str(logs.folder), "reused": reused}
                timing["method_logs"] = secs
                with open_dict(cfg):
                    cfg.data.method_logs_dir = str(logs.folder)
            if OmegaConf.select(cfg, "callbacks.sim_rollout") is not None:  # table4: the "Base SSD" rows
                with open_dict(cfg):
                    cfg.callbacks.sim_rollout.ssd_future_ckpt = got["ckpt"]
            continue
        got = resolve_hand_net(cfg, spec.get("experiment", "hand_net"), list(spec.get("overrides") or []))
        hand_net = got["hand_net"]
        _check_resume(cfg, hand_net)
        infos["hand_net"], up_keys["hand_net"], timing["hand_net"] = got["info"], got["key"], got["seconds"]
        model_kwargs.update(hand_net=hand_net, hand_net_ckpt=got["info"]["ckpt"])
        with open_dict(cfg):
            cfg.hand_net_ckpt = got["info"]["ckpt"]
            if "hand_net_ckpt" in cfg.model:
                cfg.model.hand_net_ckpt = got["info"]["ckpt"]
        if background is not None:  # drawn beside the hand network: its seconds overlapped that training
            # waited for before the feature step needs the clips: otherwise, where the hand network trained faster
            # than the spawned process started, the feature step took the clips' lock first and drew them here
            timing["data_generation_background"] = background.join()
            background = None
        if uses_features(cfg):
            step = attach_features(cfg, hand_net)
            cache: FeatureCache = step["cache"]
            infos["feature_cache"] = {"dir": str(cache.folder), "key": cache.key, "reused": step["reused"]}
            timing["feature_cache"], timing["data_generation"] = step["seconds"], step["generation_s"]
    if background is not None:  # no hand network was resolved after all
        timing["data_generation_background"] = background.join()
    key = store_key(cfg, up_keys)
    with open_dict(cfg):
        cfg.store = {k: key[k] for k in ("stage", "key", "versions", "upstream", "deciding")}
    infos["data_versions"] = key["versions"]
    return {"upstream": infos, "model_kwargs": model_kwargs, "timing": timing}


__all__ = ["attach_features", "compose_upstream", "data_kind_of", "data_version", "ensure_stage", "feature_step",
           "prefetch_videos", "prepare", "resolve_hand_net", "stage_of", "store_key", "uses_features", "videos_root"]
