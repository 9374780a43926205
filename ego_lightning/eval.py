"""``python -m ego_lightning.eval ckpt_path=PATH [data.root=...]`` — test a checkpoint, write results.json.

The checkpoint carries its stage and the resolved run config (``RunConfigInCheckpoint``), so the module class and
its data are rebuilt from it; ``data_overrides`` (e.g. ``+data_overrides.root=/real/egohands``) change the data.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
from hydra.utils import get_class
from omegaconf import DictConfig, OmegaConf

from ego_lightning.utils.run import (
    Timer,
    UserError,
    exit_on_user_error,
    instantiate_dict,
    load_checkpoint_meta,
    write_results,
)

log = logging.getLogger("ego_lightning.eval")


def evaluate(cfg: DictConfig) -> dict:
    timer = Timer()
    meta = load_checkpoint_meta(cfg.ckpt_path)
    run_cfg = meta["run_config"]
    if not run_cfg:
        raise UserError(f"{cfg.ckpt_path} carries no ego_lightning run config; was it written by ego_lightning.train?")
    run = OmegaConf.create(run_cfg)
    data_cfg = OmegaConf.merge(run.data, cfg.get("data_overrides") or {})
    datamodule = hydra.utils.instantiate(data_cfg)
    module_cls = get_class(run.model._target_)
    model = module_cls.load_from_checkpoint(cfg.ckpt_path, map_location="cpu")
    loggers = instantiate_dict(cfg.get("logger"), "logger")
    trainer = hydra.utils.instantiate(cfg.trainer, logger=loggers or False, callbacks=[])
    with timer("test"):
        trainer.test(model=model, datamodule=datamodule)
    report = dict(getattr(model, "test_report", None) or {})
    if not report.get("metrics"):
        report["metrics"] = {k[5:]: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("test/")}
    out = Path(cfg.paths.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg_for_results = OmegaConf.merge(run, {"experiment": f"eval:{run.get('experiment')}"})
    res = write_results(out / "results.json", cfg_for_results, stage=meta["stage"] or module_cls.__name__,
                        metrics=report["metrics"], metrics_per_class=report.get("metrics_per_class"),
                        references=report.get("references"), timing=timer.as_dict(),
                        upstream={"evaluated": {"ckpt": str(cfg.ckpt_path)}, **(report.get("upstream") or {})},
                        extra=report.get("extra"))
    if report.get("table"):
        print(report["table"])
    return res


@hydra.main(version_base="1.3", config_path="../conf", config_name="eval")
def main(cfg: DictConfig) -> None:
    with exit_on_user_error():
        evaluate(cfg)


if __name__ == "__main__":
    main()
