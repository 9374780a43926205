"""``python -m ego_lightning.rollout perception=<ours|ssd_future|oracle> control=<ours|base|ik|hold>
task=<push_trivet|clear_table|both> episodes=N [control_ckpt=...] [perception_ckpt=...]``

Scores one combination of perception and control in the Baxter simulator on seeded episodes
(:func:`ego_lightning.sim.evaluate.evaluate`, the loop the training-time sim-rollout callback also runs, with the
shared episode settings ``sim.*`` of ``conf/sim/default.yaml``); checkpoints are read with
:mod:`ego_lightning.checkpoints`. Writes ``results.json`` (SPEC §8) in the run directory:
``metrics["<task>/success_rate" | "<task>/hand_path_error_px" | "push_trivet/trivet_progress_cm" |
"clear_table/cleared_fraction" | "<task>/steps_per_s"]`` as ``{"mean", "std", "n"}`` over episodes, the
per-episode records in ``extra.episodes``, and ``extra.videos`` (mp4 paths of the first ``videos`` episodes).
A combination whose component is not built yet (``ssd_future``) writes ``extra.status = "not yet: ..."`` and
no numbers.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
from omegaconf import DictConfig

from ego_lightning.classes import TASKS
from ego_lightning.config import set_project_root
from ego_lightning.utils.run import Timer, UserError, exit_on_user_error, write_results

log = logging.getLogger("ego_lightning.rollout")
STAGE = "rollout"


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
        if cfg.control in ("ours", "base") and cfg.get("control_ckpt"):
            from ego_lightning.checkpoints import manipulation_from, read

            policy = manipulation_from(read(cfg.control_ckpt, expect_stage="manipulation"))
            upstream["manipulation"] = {"ckpt": str(cfg.control_ckpt)}
        if cfg.perception == "ours" and cfg.get("perception_ckpt"):
            from ego_lightning.checkpoints import read, regressor_from

            predictor = regressor_from(read(cfg.perception_ckpt, expect_stage="regressor"))
            upstream["regressor"] = {"ckpt": str(cfg.perception_ckpt)}
    try:
        perception, control = make_combination(cfg.perception, cfg.control, cfg.sim, policy=policy,
                                                predictor=predictor)
    except NotYet as e:
        extra["status"] = f"not yet: {e}"
        log.warning("%s", extra["status"])
    else:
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


@hydra.main(version_base="1.3", config_path="../conf", config_name="rollout")
def main(cfg: DictConfig) -> None:
    with exit_on_user_error():
        rollout(cfg)


if __name__ == "__main__":
    set_project_root()
    main()
