"""``python -m ego_lightning.train +experiment=NAME [overrides]`` — train one stage, test it, write results.json.

Run ``cfg.pipeline`` (``ego_lightning.pipeline.prepare``: upstream stages, feature cache, store key, all written
into the config), seed, instantiate what the config names (data, model, callbacks, loggers, trainer), fit
(``ckpt_path=`` resumes), test on the best checkpoint, write ``results.json`` (SPEC §8), register the run in the
stage store and return ``optimized_metric`` for sweepers.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import hydra
import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

from ego_lightning.callbacks.run_config import RunConfigInCheckpoint
from ego_lightning.config import set_project_root
from ego_lightning.utils import stages as store
from ego_lightning.utils.run import (
    Timer,
    UserError,
    exit_on_user_error,
    instantiate_dict,
    instantiate_target,
    write_results,
)

log = logging.getLogger("ego_lightning.train")


def _data_generation_seconds(datamodule: Any) -> float:
    return float(getattr(datamodule, "generation_s", 0.0) or 0.0)


def _scalar_metrics(trainer: L.Trainer, prefix: str) -> dict:
    return {k[len(prefix):]: float(v) for k, v in trainer.callback_metrics.items() if k.startswith(prefix)}


def train(cfg: DictConfig) -> tuple[dict, dict]:
    """Run one training job; returns (results dict, the objects built) — the entry point and tests share it."""
    if cfg.get("model") is None:
        raise UserError("no model selected: choose an experiment, e.g. `python -m ego_lightning.train "
                        "+experiment=hand_net` (experiments are in conf/experiment/)")
    timer = Timer()
    out_dir = Path(cfg.paths.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    prepared: dict = {}
    if cfg.get("pipeline"):  # upstream stages, the feature cache and the store key (ego_lightning.pipeline)
        with timer("upstream"):
            prepared = instantiate_target(cfg.pipeline, "pipeline")(cfg)
        for k, v in prepared.get("timing", {}).items():
            timer.add(k, v)
    upstream = prepared.get("upstream", {})
    model_kwargs = prepared.get("model_kwargs", {})
    L.seed_everything(cfg.seed, workers=True)  # after the upstream steps: a from-nothing run and a reusing run agree

    datamodule: L.LightningDataModule = instantiate_target(cfg.data, "datamodule")
    model: L.LightningModule = instantiate_target(cfg.model, "model", **model_kwargs)
    stage = getattr(model, "stage", type(model).__name__)
    callbacks = instantiate_dict(cfg.get("callbacks"), "callback") + [RunConfigInCheckpoint(cfg, stage)]
    loggers = instantiate_dict(cfg.get("logger"), "logger")
    trainer: L.Trainer = hydra.utils.instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)

    if cfg.get("train", True):
        log.info("training %s (%s)", stage, cfg.get("experiment"))
        with timer("train"):
            trainer.fit(model=model, datamodule=datamodule, ckpt_path=cfg.get("ckpt_path"))
    timer.add("data_generation", _data_generation_seconds(datamodule))
    train_metrics = _scalar_metrics(trainer, "val/")

    ckpt = None
    if trainer.checkpoint_callback is not None:
        ckpt = (trainer.checkpoint_callback.best_model_path
                or getattr(trainer.checkpoint_callback, "last_model_path", None))
        dirpath = trainer.checkpoint_callback.dirpath
        if not ckpt and cfg.get("train", True) and dirpath and not trainer.fast_dev_run and not trainer.interrupted:
            # Nothing was optimised (a baseline that only chooses its threshold on validation): ModelCheckpoint
            # skips saving at global step 0, so the fitted state is saved here, for `eval` and the stage store.
            ckpt = str(Path(dirpath) / "last.ckpt")
            trainer.save_checkpoint(ckpt)
    test_report: dict = {}
    if cfg.get("test", True) and not trainer.fast_dev_run:
        with timer("test"):
            test_trainer = trainer
            if trainer.world_size > 1:
                # Multi-process fit; test once on one process so every test frame counts exactly once.
                test_trainer = hydra.utils.instantiate(cfg.trainer, devices=1, strategy="auto", callbacks=[],
                                                       logger=loggers or False)
            test_trainer.test(model=model, datamodule=datamodule, ckpt_path=ckpt or None)
        test_report = dict(getattr(model, "test_report", None) or {})
        if not test_report.get("metrics"):
            test_report["metrics"] = _scalar_metrics(test_trainer, "test/")
    for cb in callbacks:  # e.g. the sim-rollout callback's final closed-loop scores
        report = getattr(cb, "report", None)
        if isinstance(report, dict) and report:
            test_report.setdefault("metrics", {}).update(report.get("metrics") or {})
            test_report.setdefault("extra", {}).update(report.get("extra") or {})
            tables = [v.get("table") for v in (report.get("extra") or {}).values() if isinstance(v, dict)]
            test_report["table"] = "\n\n".join(t for t in [test_report.get("table"), *tables] if t)

    for k, v in (getattr(model, "timing", None) or {}).items():
        timer.add(k, v)
    res = write_results(
        out_dir / "results.json",
        cfg,
        stage=stage,
        metrics=test_report.get("metrics", {}),
        metrics_per_class=test_report.get("metrics_per_class"),
        references=test_report.get("references"),
        timing={**timer.as_dict(), "torch_threads": torch.get_num_threads()},  # how the wall times were measured
        upstream=upstream,
        extra={"checkpoint": ckpt, "val": train_metrics, **(test_report.get("extra") or {})},
    )
    if cfg.get("train", True) and not trainer.fast_dev_run:
        register_run(cfg, ckpt, out_dir)  # a finished run is reusable by chained stages (SPEC §8)
    if test_report.get("table"):
        print(test_report["table"])
    log.info("results: %s", out_dir / "results.json")
    return res, {"trainer": trainer, "model": model, "datamodule": datamodule, "checkpoint": ckpt}


def register_run(cfg: DictConfig, ckpt: str | Path | None, run_dir: str | Path) -> dict | None:
    """Make a finished run (e.g. a plain ``+experiment=hand_net``) reusable from the stage store under the key
    the pipeline gave it (``cfg.store``), unless a finished run with that key is there. Returns the record."""
    key, root = OmegaConf.select(cfg, "store"), OmegaConf.select(cfg, "paths.stage_store")
    if not ckpt or not Path(ckpt).is_file() or key is None or not root:
        return None
    if Path(run_dir).resolve() == store.stage_dir(root, key.stage, key.key).resolve():
        return None  # trained by the pipeline's ensure_stage, which holds the lock and records it itself
    with store.locked(root, key.stage, key.key):
        existing = store.lookup(root, key.stage, key.key)
        if existing is not None:
            return existing
        return store.record(root, key.stage, key.key, run_dir, ckpt, OmegaConf.to_container(key.deciding),
                            versions=OmegaConf.to_container(key.versions),
                            upstream=OmegaConf.to_container(key.upstream), results=str(Path(run_dir) / "results.json"))


def optimized_value(res: dict, trainer: L.Trainer, name: str | None) -> float | None:
    """The sweepers' float: ``val/...`` from the trainer, else the test metric of that name."""
    if not name:
        return None
    if name in trainer.callback_metrics:
        return float(trainer.callback_metrics[name])
    m = res.get("metrics", {}).get(name.split("/")[-1])
    if isinstance(m, dict) and m.get("mean") is not None:
        return float(m["mean"])
    return float("nan")


@hydra.main(version_base="1.3", config_path="../conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    with exit_on_user_error():
        res, objs = train(cfg)
    value = optimized_value(res, objs["trainer"], cfg.get("optimized_metric"))
    return None if value is None or math.isnan(value) else value


if __name__ == "__main__":
    set_project_root()
    main()
