"""``python -m ego_lightning.rollout perception=<ours|ssd_future|oracle> control=<ours|base|ik|hold>
task=<push_trivet|clear_table|both> episodes=N [control_ckpt=...] [perception_ckpt=...]``

Scores one combination of perception and control in the Baxter simulator on seeded episodes
(:func:`ego_lightning.sim.evaluate.evaluate`, the loop the training-time sim-rollout callback also runs, with the
shared episode settings ``sim.*`` of ``conf/sim/default.yaml``); checkpoints are read with
:mod:`ego_lightning.checkpoints`. Writes ``results.json`` (SPEC §8) in the run directory:
``metrics["<task>/success_rate" | "<task>/hand_path_error_px" | "push_trivet/trivet_progress_cm" |
"clear_table/cleared_fraction" | "<task>/steps_per_s"]`` as ``{"mean", "std", "n"}`` over episodes, the
per-episode records in ``extra.episodes``, and ``extra.videos`` (mp4 paths of the first ``videos`` episodes).
Perception ``ssd_future`` (Table IV's "Base SSD") is the SSD of ``+experiment=hand_net_future1`` (the
store's, or ``perception_ckpt`` = a hand-network checkpoint trained on future annotations).
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from ego_lightning.classes import TASKS
from ego_lightning.config import set_project_root
from ego_lightning.utils.run import Timer, UserError, exit_on_user_error, write_results

log = logging.getLogger("ego_lightning.rollout")
STAGE = "rollout"


PERCEPTION_EXPERIMENT = "k10"
SSD_FUTURE_EXPERIMENT = "hand_net_future1"
"""Table IV's "Base SSD" is SSD with future annotations¹ (the better of the two in the paper's Tables I-III)."""
CONTROL_EXPERIMENT, CONTROL_OVERRIDES = "manipulation", (
    # no evaluation rollouts; ours and base each scored, each keeping its own best epoch
    "model.variants=[ours,base]", "~callbacks.sim_rollout",
    "callbacks.sim_select.combinations=[{perception:oracle,control:ours},{perception:oracle,control:base}]",
    "callbacks.sim_select.jobs=2")


def resolve_checkpoints(cfg: DictConfig) -> dict:
    """The checkpoints a rollout needs: ``perception_ckpt`` / ``control_ckpt`` when given, else the stage store's
    K=10 regressor and manipulation network (ours and base) of ``stage_seed`` at this scale, trained first when
    missing. Returns ``{"perception" | "control": {"ckpt", "info", ...}}`` for what the combination needs; each is
    printed with where it came from."""
    from ego_lightning.pipeline import resolve_stage_ckpt

    view = OmegaConf.merge(cfg, {"seed": int(cfg.get("stage_seed", 0))})  # the stages' seed, not the episodes'
    out = {}
    from ego_lightning.sim.policies import PREDICTOR_PERCEPTIONS

    if cfg.perception in PREDICTOR_PERCEPTIONS:
        out["perception"] = resolve_stage_ckpt(view, cfg.get("perception_ckpt"), PERCEPTION_EXPERIMENT,
                                               expect_stage="regressor")
    elif cfg.perception == "ssd_future":
        out["perception"] = resolve_stage_ckpt(view, cfg.get("perception_ckpt"), SSD_FUTURE_EXPERIMENT,
                                               expect_stage="hand_net")
    if cfg.control in ("ours", "base"):
        out["control"] = resolve_stage_ckpt(view, cfg.get("control_ckpt"), CONTROL_EXPERIMENT,
                                            list(CONTROL_OVERRIDES), expect_stage="manipulation")
    for what, got in out.items():
        msg = f"{what}: {got['ckpt']} ({got['info']['source']})"
        print(msg)
        log.info("%s", msg)
    return out


def _hand_net_threshold(predictor_ckpt: dict) -> float:
    """The validation threshold of the hand network a regressor checkpoint was trained on (its recorded
    ``hand_net_ckpt``), or the regressor's no-motion threshold when that file is gone."""
    from ego_lightning.checkpoints import meta_of, read

    meta = meta_of(predictor_ckpt)
    path = meta.get("hand_net_ckpt")
    if path and Path(path).is_file():
        return float(meta_of(read(path, expect_stage="hand_net")).get("score_threshold", 0.5))
    log.warning("hand network %s not found: detections use the regressor's no-motion threshold", path)
    return float(meta.get("no_motion_threshold", meta.get("score_threshold", 0.5)))


def diagnose(cfg: DictConfig) -> dict:
    """``diagnose=true``: where the closed loop breaks (:mod:`ego_lightning.sim.diagnose`), link by link, on
    ``episodes`` seeded episodes of each task; writes ``diagnosis.json`` and ``diagnosis.md`` in the run directory
    and prints the tables."""
    from ego_lightning.checkpoints import manipulation_from, regressor_from
    from ego_lightning.sim.baxter import Baxter
    from ego_lightning.sim.diagnose import clip_pass, format_report, robot_camera_pass
    from ego_lightning.sim.evaluate import evaluate, make_combination
    from ego_lightning.utils.io import atomic_write_json, atomic_write_text

    timer = Timer()
    out_dir = Path(cfg.paths.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tasks = list(TASKS) if cfg.task == "both" else [str(cfg.task)]
    view = OmegaConf.merge(cfg, {"perception": "ours", "control": "ours"})
    ckpts = resolve_checkpoints(view)
    ckpt = ckpts["perception"]["checkpoint"]
    predictor, det_thr = regressor_from(ckpt), _hand_net_threshold(ckpt)
    d = cfg.diagnose_settings
    report: dict = {"perception_ckpt": ckpts["perception"]["ckpt"], "control_ckpt": ckpts["control"]["ckpt"],
                    "detection_threshold": det_thr,
                    "future_threshold": predictor.score_threshold, "tasks": tasks, "episodes": int(cfg.episodes),
                    "seeds": [int(cfg.seed), int(cfg.seed) + int(cfg.episodes) - 1], "every": int(d.every)}
    robot = Baxter()
    try:
        with timer("robot"):
            report["robot"] = robot_camera_pass(predictor, det_thr, tasks, int(cfg.episodes), int(cfg.seed), cfg.sim,
                                                every=int(d.every), robot=robot)
        with timer("clips"):
            report["clips"] = clip_pass(predictor, det_thr, tasks, int(cfg.episodes), int(cfg.seed), cfg.sim,
                                        every=int(d.every))
        policy = manipulation_from(ckpts["control"]["checkpoint"])
        rows = []
        with timer("closed_loop"):
            for combo in d.combinations or []:
                perception, control = make_combination(combo.perception, combo.control, cfg.sim, policy=policy,
                                                       predictor=predictor)
                summary, _, _ = evaluate(perception, control, tasks, int(cfg.episodes), int(cfg.seed), cfg.sim,
                                         robot=robot, camera=policy.camera if policy is not None else None)
                row = {"name": combo.name, "tasks": {}}
                for task in tasks:
                    prog = "trivet_progress_cm" if task == "push_trivet" else "cleared_fraction"
                    row["tasks"][task] = {k: summary.get(f"{task}/{m}", {}).get("mean") for k, m in
                                          (("success_rate", "success_rate"), ("progress", prog),
                                           ("hand_path_error_px", "hand_path_error_px"))}
                    row["tasks"][task]["episodes"] = summary.get(f"{task}/success_rate", {}).get("n")
                rows.append(row)
                print(row)
        report["closed_loop"] = rows
    finally:
        robot.close()
    report["timing"] = timer.as_dict()
    atomic_write_json(out_dir / "diagnosis.json", report)
    text = format_report(report)
    atomic_write_text(out_dir / "diagnosis.md", text + "\n")
    print(text)
    log.info("diagnosis: %s", out_dir / "diagnosis.md")
    return report


def rollout(cfg: DictConfig) -> dict:
    """Run the configured episodes (:func:`ego_lightning.sim.evaluate.evaluate` with the shared ``cfg.sim``
    settings); returns the results dict written to ``results.json``."""
    from ego_lightning.sim.evaluate import evaluate, make_combination, write_videos
    from ego_lightning.sim.policies import NotYet

    timer = Timer()
    out_dir = Path(cfg.paths.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tasks = list(TASKS) if cfg.task == "both" else [str(cfg.task)]
    if any(t not in TASKS for t in tasks):
        raise UserError(f"task must be one of {TASKS} or both, got {cfg.task!r}")
    if int(cfg.episodes) < 1:
        raise UserError(f"episodes must be >= 1, got {cfg.episodes}")
    upstream: dict = {}
    extra: dict = {"perception": cfg.perception, "control": cfg.control, "tasks": tasks}
    metrics: dict = {}
    policy = predictor = None
    with timer("load"):
        from ego_lightning.checkpoints import future_ssd_from, manipulation_from, regressor_from

        ckpts = resolve_checkpoints(cfg)
        if "control" in ckpts:
            policy = manipulation_from(ckpts["control"]["checkpoint"])
            upstream["manipulation"] = ckpts["control"]["info"]
        if "perception" in ckpts and cfg.perception == "ssd_future":
            predictor = future_ssd_from(ckpts["perception"]["checkpoint"], int(cfg.sim.delta))
            upstream["future_hand_net"] = ckpts["perception"]["info"]
            if str(cfg.get("perception_backend", "torch")) != "torch":
                log.warning("perception=ssd_future runs on torch (perception_backend is for the regressor)")
        elif "perception" in ckpts:
            predictor = regressor_from(ckpts["perception"]["checkpoint"])
            upstream["regressor"] = ckpts["perception"]["info"]
            predictor = _perception_backend(cfg, predictor, ckpts["perception"]["ckpt"], extra)
    try:
        perception, control = make_combination(cfg.perception, cfg.control, cfg.sim, policy=policy,
                                                predictor=predictor)
    except NotYet as e:
        extra["status"] = f"not yet: {e}"
        log.warning("%s", extra["status"])
    else:
        if hasattr(perception, "thr"):  # what a predicted my_* box must score to be a target
            extra["future_threshold"] = float(perception.thr)
            log.info("perception %s: my_* boxes scoring >= %.3f are targets", cfg.perception, perception.thr)
        with timer("episodes"):
            metrics, records, videos = evaluate(perception, control, tasks, int(cfg.episodes), int(cfg.seed),
                                                cfg.sim, record_videos=int(cfg.videos),
                                                camera=policy.camera if policy is not None else None)
        extra.update({"episodes": records, "videos": write_videos(videos, out_dir / "videos"),
                      "seeds": [int(cfg.seed), int(cfg.seed) + int(cfg.episodes) - 1]})
    res = write_results(out_dir / "results.json", cfg, stage=STAGE, metrics=metrics, metrics_per_class=None,
                        references=None, timing=timer.as_dict(), upstream=upstream, extra=extra)
    for k, v in metrics.items():
        if v["mean"] is None:  # e.g. no episode long enough for the demonstrator to act: nothing to compare
            print(f"{k:<40} n/a (no episode gives it)")
        else:
            print(f"{k:<40} {v['mean']:.3f} ± {v['std']:.3f} (n={v['n']})")
    if "status" in extra:
        print(extra["status"])
    log.info("results: %s", out_dir / "results.json")
    return res


def _perception_backend(cfg: DictConfig, predictor, ckpt_path, extra: dict):
    """``perception_backend``: ``torch`` (the predictor as it is) or ``onnx`` (its export, beside the checkpoint,
    run by ONNX Runtime: the deployed robot's perception, ~2x faster a step on this CPU)."""
    backend = str(cfg.get("perception_backend", "torch"))
    extra["perception_backend"] = backend
    if backend == "torch":
        return predictor
    if backend != "onnx":
        raise UserError(f"perception_backend must be torch or onnx, got {backend!r}")
    from ego_lightning.deploy.runtime import OnnxFutureHandPredictor
    from ego_lightning.export import cached_export

    folder = cached_export(predictor, ckpt_path)
    extra["perception_onnx"] = str(folder)
    print(f"perception: ONNX Runtime on {folder}")
    import torch

    return OnnxFutureHandPredictor(folder, threads=torch.get_num_threads())


@hydra.main(version_base="1.3", config_path="../conf", config_name="rollout")
def main(cfg: DictConfig) -> None:
    with exit_on_user_error():
        diagnose(cfg) if cfg.get("diagnose") else rollout(cfg)


if __name__ == "__main__":
    set_project_root()
    main()
