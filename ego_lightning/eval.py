"""``python -m ego_lightning.eval ckpt_path=PATH [split=test|val] [+data_overrides.root=...]`` — test (or validate) a
checkpoint, write results.json.

The checkpoint is opened once (:func:`ego_lightning.checkpoints.read`). It carries its stage and the resolved run
config (``RunConfigInCheckpoint``, with the pipeline's resolved upstream paths), so the module and its data are
rebuilt from it alone; a regressor's feature cache is rebuilt from the g inside the checkpoint when its folder is
gone. ``data_overrides`` (e.g. ``+data_overrides.root=/real/egohands``) change the data. ``split=val`` runs the
validation loop instead (thresholds chosen again on the validation set, gathered over every process with
``trainer=ddp``) and reports its ``val/*`` metrics.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import lightning as L
from hydra.utils import get_class
from omegaconf import DictConfig, OmegaConf, open_dict

from ego_lightning import checkpoints, pipeline
from ego_lightning.config import set_project_root
from ego_lightning.utils.run import (
    Timer,
    UserError,
    exit_on_user_error,
    instantiate_dict,
    instantiate_target,
    write_results,
)

log = logging.getLogger("ego_lightning.eval")


def module_from(ckpt: dict, **overrides) -> L.LightningModule:
    """The LightningModule of a loaded checkpoint (the class its run config names), weights and buffers restored;
    ``overrides`` replace hyper-parameters the module has (e.g. where it writes its test outputs)."""
    meta = checkpoints.meta_of(ckpt)
    run_cfg = meta.get("run_config")
    if not run_cfg:
        raise UserError(f"{meta.get('path')} carries no ego_lightning run config; was it written by "
                        "`python -m ego_lightning.train`?")
    module_cls = get_class(run_cfg["model"]["_target_"])
    hp = dict(ckpt.get("hyper_parameters") or {})
    hp.update({k: v for k, v in overrides.items() if k in hp})
    # a module may rebuild itself around the weights differently than it trained (e.g. not re-reading where g started)
    hp = getattr(module_cls, "checkpoint_hparams", lambda h: h)(hp)
    model = module_cls(**hp)
    model.on_load_checkpoint(ckpt)
    try:
        model.load_state_dict(ckpt["state_dict"])
    except RuntimeError as e:
        raise checkpoints.CheckpointError(f"{meta.get('path')}: its weights do not fit the {module_cls.__name__} it "
                                          f"records ({str(e)[:300]})") from None
    return model.eval()


def evaluate(cfg: DictConfig) -> dict:
    timer = Timer()
    ckpt = checkpoints.read(cfg.ckpt_path)
    meta = checkpoints.meta_of(ckpt)
    model = module_from(ckpt, output_dir=str(cfg.paths.output_dir))
    run = OmegaConf.create(meta["run_config"])
    data_cfg = OmegaConf.merge(run.data, cfg.get("data_overrides") or {})
    upstream: dict = {"evaluated": {"ckpt": meta["path"]}}
    if "features_dir" in data_cfg:
        with timer("feature_cache"):  # the checkpoint holds g: find the cache of g and these videos, or rebuild it
            step = pipeline.feature_step(data_cfg, model.hand_net)
        with open_dict(data_cfg):
            data_cfg.features_dir = str(step["cache"].folder)
        upstream["feature_cache"] = {"dir": data_cfg.features_dir, "reused": step["reused"]}
    datamodule = instantiate_target(data_cfg, "datamodule")
    loggers = instantiate_dict(cfg.get("logger"), "logger")
    split = str(cfg.get("split", "test"))
    if split not in ("test", "val"):
        raise UserError(f"split must be test or val, got {split!r}")
    # the validation loop gathers over processes; a test counts every frame once, on one process
    trainer_kw = {} if split == "val" else {"devices": 1, "strategy": "auto"}
    trainer = hydra.utils.instantiate(cfg.trainer, logger=loggers or False, callbacks=[], **trainer_kw)
    report: dict = {}
    with timer(split):
        if split == "test":
            trainer.test(model=model, datamodule=datamodule)
            report = dict(getattr(model, "test_report", None) or {})
        else:
            trainer.validate(model=model, datamodule=datamodule)
    if not report.get("metrics"):
        prefix = f"{split}/"
        report["metrics"] = {k[len(prefix):]: float(v) for k, v in trainer.callback_metrics.items()
                             if k.startswith(prefix)}
    out = Path(cfg.paths.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg_for_results = OmegaConf.merge(run, {"experiment": f"eval:{run.get('experiment')}" + (
        "" if split == "test" else f":{split}")})
    res = write_results(out / "results.json", cfg_for_results, stage=meta["stage"],
                        metrics=report["metrics"], metrics_per_class=report.get("metrics_per_class"),
                        references=report.get("references"), timing=timer.as_dict(), upstream=upstream,
                        extra=report.get("extra"))
    if report.get("table"):
        print(report["table"])
    return res


@hydra.main(version_base="1.3", config_path="../conf", config_name="eval")
def main(cfg: DictConfig) -> None:
    with exit_on_user_error():
        evaluate(cfg)


if __name__ == "__main__":
    set_project_root()
    main()
