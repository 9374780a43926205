"""``python -m ego_lightning.rollout perception=<ours|ssd_future|oracle> control=<ours|base|ik|hold>
task=<push_trivet|clear_table|both> episodes=N [control_ckpt=...] [perception_ckpt=...]``

Scores one combination of perception and control in the Baxter simulator on seeded episodes
(:func:`ego_lightning.sim.episode.run_episode`) and writes ``results.json`` (SPEC §8) in the run directory:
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
from ego_lightning.utils.run import Timer, UserError, exit_on_user_error, write_results

log = logging.getLogger("ego_lightning.rollout")
STAGE = "rollout"


def rollout(cfg: DictConfig) -> dict:
    """Run the configured episodes; returns the results dict written to ``results.json``."""
    from ego_lightning.sim.baxter import Baxter
    from ego_lightning.sim.camera import CameraCalibration
    from ego_lightning.sim.episode import run_episode, summarise, write_mp4
    from ego_lightning.sim.policies import NotYet, make_control, make_perception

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
    module = None
    try:
        if cfg.control in ("ours", "base") and cfg.get("control_ckpt"):
            from ego_lightning.modules.manipulation import load_manipulation

            module = load_manipulation(cfg.control_ckpt)
            upstream["manipulation"] = {"ckpt": str(cfg.control_ckpt)}
        if cfg.get("perception_ckpt"):
            upstream["regressor"] = {"ckpt": str(cfg.perception_ckpt)}
        perception = make_perception(cfg.perception, int(cfg.delta), cfg.get("perception_ckpt"))
        control = make_control(cfg.control, module, float(cfg.ik_plane_height), float(cfg.servo_gain), int(cfg.delta))
    except NotYet as e:
        extra["status"] = f"not yet: {e}"
        log.warning("%s", extra["status"])
    else:
        camera = CameraCalibration.from_dict(module.camera) if module is not None and module.camera else None
        frames = dict(cfg.get("frames") or {})
        results = []
        videos = []
        with timer("load"):
            robot = Baxter()
        try:
            with timer("episodes"):
                for task in tasks:
                    for i in range(int(cfg.episodes)):
                        rec = i < int(cfg.videos)
                        r = run_episode(robot, task, int(cfg.seed) + i, perception, control,
                                        num_frames=frames.get(task), image_size=tuple(cfg.image_size), camera=camera,
                                        delta=int(cfg.delta), alpha=float(cfg.alpha), record=rec,
                                        perception_every=int(cfg.perception_every))
                        results.append(r)
                        log.info("%s seed %d: %s", task, r.seed, {k: round(v, 3) for k, v in r.record().items()
                                                                 if isinstance(v, float)})
                        if r.frames is not None:
                            videos.append(str(write_mp4(out_dir / "videos" / f"{task}_seed{r.seed}.mp4", r.frames)))
        finally:
            robot.close()
        metrics = summarise(results)
        extra.update({"episodes": [r.record() for r in results], "videos": videos,
                      "seeds": [int(cfg.seed), int(cfg.seed) + int(cfg.episodes) - 1]})
    res = write_results(out_dir / "results.json", cfg, stage=STAGE, metrics=metrics, metrics_per_class=None,
                        references=None, timing=timer.as_dict(), upstream=upstream, extra=extra)
    for k, v in metrics.items():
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
    main()
