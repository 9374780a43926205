"""Closed-loop rollouts in the Baxter simulator during training (robomimic/CALVIN-style rollout callback).

Every ``every_n_epochs`` epochs (0: never) and always at the end of training, :class:`SimRollout` runs seeded
episodes (seeds ``seed … seed+episodes-1``) of each task for each configured combination of perception and
control, with :func:`ego_lightning.sim.episode.run_episode`. Control ``ours`` / ``base`` is the
:class:`~ego_lightning.modules.manipulation.ManipulationModule` being trained; ``ik`` and ``hold`` need no
network. It logs, per combination ``<c>`` (its name made a key: "Oracle perception + Our control" ->
``oracle_ours``) and task:

- ``sim/<task>/success_rate``, ``sim/push_trivet/trivet_progress_cm``, ``sim/clear_table/cleared_fraction``,
  ``sim/<task>/hand_path_error_px`` (the first combination also under these bare names; every combination
  under ``sim/<c>/<task>/...``) to the loggers (TensorBoard);
- the final rollout's numbers into ``pl_module.test_report["metrics"]`` (``{"mean", "std", "n"}`` over
  episodes) and ``pl_module.test_report["extra"]["sim_rollout"]`` (per combination: metrics, the per-episode
  records, or ``"not yet: <why>"``), which ``ego_lightning.train`` writes into ``results.json``;
- the first ``videos`` episodes per task of the final rollout as mp4 under ``<out_dir>/sim_rollout/`` (default
  the trainer's log dir) for every combination, and, for the first combination with numbers, as TensorBoard
  videos (``sim/<c>/<task>/video_<i>``, 10 fps; needs moviepy; skipped with a warning otherwise).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
from lightning.pytorch.callbacks import Callback

from ego_lightning.classes import TASKS
from ego_lightning.utils.run import UserError

log = logging.getLogger(__name__)


def combination_key(name: str, perception: str, control: str) -> str:
    """Short key of a combination: ``<perception>_<control>``."""
    return re.sub(r"[^a-z0-9_]+", "_", f"{perception}_{control}".lower())


class SimRollout(Callback):
    """See the module docstring. ``combinations``: list of ``{"name", "perception", "control"}``."""

    def __init__(self, combinations: Sequence[dict] | None = None, every_n_epochs: int = 10, episodes: int = 4,
                 tasks: Sequence[str] = TASKS, seed: int = 1000, image_size: Sequence[int] = (256, 144),
                 delta: int = 30, alpha: float = 0.1, frames: dict | None = None, videos: int = 2,
                 perception_ckpt: str | None = None, ik_plane_height: float = 0.06, servo_gain: float = 0.1,
                 perception_every: int = 1, out_dir: str | None = None):
        super().__init__()
        self.combinations = [dict(c) for c in (combinations or [{"name": "Oracle perception + Our control",
                                                                "perception": "oracle", "control": "ours"}])]
        bad = [t for t in tasks if t not in TASKS]
        if bad:
            raise ValueError(f"sim_rollout.tasks: unknown {bad}; expected a subset of {TASKS}")
        self.every_n_epochs, self.episodes, self.tasks = int(every_n_epochs), int(episodes), list(tasks)
        self.seed, self.image_size, self.delta, self.alpha = int(seed), tuple(int(v) for v in image_size), int(delta), float(alpha)
        self.frames = dict(frames or {})
        self.videos, self.perception_ckpt, self.ik_plane_height = int(videos), perception_ckpt, float(ik_plane_height)
        self.out_dir, self.servo_gain, self.perception_every = out_dir, float(servo_gain), int(perception_every)
        self._robot = None
        self.last: dict[str, Any] = {}

    # ------------------------------------------------------------------ hooks
    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        e = trainer.current_epoch + 1
        if self.every_n_epochs > 0 and e % self.every_n_epochs == 0 and e < (trainer.max_epochs or 0):
            self.rollout(trainer, pl_module, final=False)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        try:
            self.rollout(trainer, pl_module, final=True)
        finally:
            if self._robot is not None:
                self._robot.close()
                self._robot = None

    # ------------------------------------------------------------------ work
    def _robot_sim(self):
        if self._robot is None:
            from ego_lightning.sim.baxter import Baxter

            self._robot = Baxter()
        return self._robot

    def rollout(self, trainer: L.Trainer | None, pl_module: L.LightningModule, final: bool = True) -> dict:
        """Run every combination; log and (final) report. Returns ``{key: summary or "not yet: ..."}``."""
        from ego_lightning.sim.camera import CameraCalibration
        from ego_lightning.sim.episode import run_episode, summarise, write_mp4
        from ego_lightning.sim.policies import NotYet, make_control, make_perception

        was_training = pl_module.training
        pl_module.eval()
        camera = None
        if getattr(pl_module, "camera", None):
            camera = CameraCalibration.from_dict(pl_module.camera)
        results: dict[str, Any] = {}
        scalars: dict[str, float] = {}
        bare = True  # the first combination with numbers also logs under the bare sim/<task>/<name> keys
        try:
            for combo in self.combinations:
                key = combination_key(combo.get("name", ""), combo["perception"], combo["control"])
                try:
                    perception = make_perception(combo["perception"], self.delta, self.perception_ckpt)
                    control = make_control(combo["control"], pl_module if combo["control"] in ("ours", "base") else None,
                                           self.ik_plane_height, self.servo_gain, self.delta)
                except NotYet as e:
                    results[key] = {"name": combo.get("name"), "status": f"not yet: {e}"}
                    continue
                eps = []
                for task in self.tasks:
                    for i in range(self.episodes):
                        record = final and i < self.videos
                        eps.append(run_episode(self._robot_sim(), task, self.seed + i, perception, control,
                                               num_frames=self.frames.get(task), image_size=self.image_size,
                                               camera=camera, delta=self.delta, alpha=self.alpha, record=record,
                                               perception_every=self.perception_every))
                summary = summarise(eps)
                results[key] = {"name": combo.get("name"), "perception": combo["perception"],
                                "control": combo["control"], "metrics": summary,
                                "episodes": [r.record() for r in eps]}
                for k, v in summary.items():
                    if v["mean"] is None or k.endswith("steps_per_s"):
                        continue
                    scalars[f"sim/{key}/{k}"] = v["mean"]
                    if bare:
                        scalars[f"sim/{k}"] = v["mean"]
                bare = False
                if final and self.videos:
                    self._write_videos(trainer, key, [r for r in eps if r.frames is not None], write_mp4,
                                       tensorboard=not any("metrics" in r for k, r in results.items() if k != key))
        finally:
            pl_module.train(was_training)
        step = trainer.global_step if trainer is not None else 0
        if trainer is not None:
            for lg in trainer.loggers:
                lg.log_metrics(scalars, step=step)
        self.last = {"results": results, "scalars": scalars}
        if final:
            self._report(pl_module, results)
        log.info("sim rollout (%s): %s", "final" if final else f"epoch {trainer.current_epoch if trainer else '?'}",
                 {k: round(v, 3) for k, v in scalars.items() if k.count("/") == 2})
        return results

    def _report(self, pl_module, results: dict) -> None:
        rep = getattr(pl_module, "test_report", None)
        if rep is None or not isinstance(rep, dict):
            rep = {}
            pl_module.test_report = rep
        metrics = rep.setdefault("metrics", {})
        first = True
        for key, r in results.items():
            if "metrics" not in r:
                continue
            for k, v in r["metrics"].items():
                metrics[f"sim/{key}/{k}"] = v
                if first:
                    metrics[f"sim/{k}"] = v
            first = False
        rep.setdefault("extra", {})["sim_rollout"] = {
            "episodes_per_task": self.episodes, "seeds": [self.seed, self.seed + self.episodes - 1],
            "tasks": self.tasks, "alpha": self.alpha, "servo_gain": self.servo_gain, "delta": self.delta, "combinations": results,
            "table": table4_text(results, self.tasks),
        }

    def _write_videos(self, trainer, key: str, eps: list, write_mp4, tensorboard: bool = True) -> None:
        if not eps:
            return
        root = Path(self.out_dir or (trainer.log_dir if trainer is not None and trainer.log_dir else "."))
        for r in eps:
            write_mp4(root / "sim_rollout" / f"{key}_{r.task}_seed{r.seed}.mp4", r.frames)
        if trainer is None or not tensorboard:
            return
        for lg in trainer.loggers:
            exp = getattr(lg, "experiment", None)
            if exp is None or not hasattr(exp, "add_video"):
                continue
            for i, r in enumerate(eps):
                video = np.ascontiguousarray(r.frames[::3].transpose(0, 3, 1, 2))[None]  # N T C H W, 10 fps
                try:
                    import torch

                    exp.add_video(f"sim/{key}/{r.task}/video_{i}", torch.from_numpy(video), trainer.global_step, fps=10)
                except Exception as e:  # noqa: BLE001 (moviepy missing or incompatible: any error)
                    log.warning("sim rollout: TensorBoard video skipped (%s); the mp4 files are in %s", e, root)
                    return


def table4_text(results: dict, tasks: Sequence[str]) -> str:
    """A plain-text Table IV: success rate per task (mean over episodes) and the task measures, or "not yet"."""
    head = f"{'combination':<36}" + "".join(f"{t + ' success':>22}" for t in tasks) + f"{'trivet cm':>16}{'cleared':>14}"
    lines = [head]
    for r in results.values():
        name = str(r.get("name") or "")
        if "metrics" not in r:
            lines.append(f"{name:<36}{'not yet':>22}")
            continue
        m = r["metrics"]
        cells = "".join(f"{_fmt(m.get(f'{t}/success_rate')):>22}" for t in tasks)
        lines.append(f"{name:<36}{cells}{_fmt(m.get('push_trivet/trivet_progress_cm')):>16}"
                     f"{_fmt(m.get('clear_table/cleared_fraction')):>14}")
    return "\n".join(lines)


def _fmt(v: dict | None) -> str:
    if not v or v.get("mean") is None:
        return "-"
    return f"{v['mean']:.2f}±{v['std']:.2f}"


__all__ = ["SimRollout", "UserError", "combination_key", "table4_text"]
