"""Closed-loop rollouts in the Baxter simulator during training (robomimic/CALVIN-style rollout callback).

Every ``every_n_epochs`` epochs (0: never) and always at the end of training, :class:`SimRollout` runs seeded
episodes (seeds ``seed … seed+episodes-1``) of each task for each configured combination of perception and
control through :func:`ego_lightning.sim.evaluate.evaluate` (the loop ``python -m ego_lightning.rollout`` runs,
with the same shared episode settings, the ``sim`` config node). Control ``ours`` / ``base`` is the
:class:`~ego_lightning.models.manipulation.ManipulationPolicy` of the module being trained (``pl_module.policy``);
perception ``ours`` needs ``perception_ckpt`` (a future-regressor checkpoint, read once with
:mod:`ego_lightning.checkpoints`), ``ssd_future`` needs ``ssd_future_ckpt`` (a future-annotation SSD); ``ik`` and
``hold`` need no network. With ``jobs`` > 1 the combinations run in that many job processes of one thread each
(:func:`~ego_lightning.sim.evaluate.evaluate_in_processes`: the same seeded episodes), the slow ones, which render
the robot camera, first. Per combination ``<c>`` (its
perception and control made a key: ``oracle_ours``) and task:

- the means of ``success_rate``, ``push_trivet/trivet_progress_cm``, ``clear_table/cleared_fraction`` and
  ``hand_path_error_px`` go to the loggers and into ``trainer.callback_metrics`` as ``sim/<c>/<task>/<name>``,
  the first combination with numbers also as ``sim/<task>/<name>`` (Lightning refuses ``self.log`` in
  ``on_train_end``, so the callback logs through the loggers and the callback metrics itself);
- after the final rollout, :attr:`SimRollout.report` holds ``{"metrics": {key: {"mean", "std", "n"}},
  "extra": {"sim_rollout": ...}}`` for ``results.json``, and ``<out_dir>/sim_rollout/final.json`` (written
  atomically) the same ``sim_rollout`` record: settings, per combination its metrics and per-episode records (or
  ``"not yet: <why>"``), and the plain-text Table IV;
- the first ``videos`` episodes per task of the final rollout as mp4 under ``<out_dir>/sim_rollout/`` (default
  the trainer's log dir) for every combination, and, for the first combination with numbers, as TensorBoard
  videos (``sim/<c>/<task>/video_<i>``, 10 fps; needs moviepy; skipped with a warning otherwise).
"""

from __future__ import annotations

import copy
import logging
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import Callback

from ego_lightning.classes import TASKS
from ego_lightning.utils.run import UserError

log = logging.getLogger(__name__)


def combination_key(name: str, perception: str, control: str) -> str:
    """Short key of a combination: ``<perception>_<control>``."""
    return re.sub(r"[^a-z0-9_]+", "_", f"{perception}_{control}".lower())


class SimRollout(Callback):
    """See the module docstring. ``combinations``: list of ``{"name", "perception", "control"}``; ``settings``:
    the shared episode settings (:class:`~ego_lightning.sim.evaluate.EpisodeSettings` or its dict, the ``sim``
    config node)."""

    def __init__(self, combinations: Sequence[dict] | None = None, every_n_epochs: int = 10, episodes: int = 4,
                 tasks: Sequence[str] = TASKS, seed: int = 1000, settings: Mapping | Any | None = None,
                 videos: int = 2, perception_ckpt: str | None = None, out_dir: str | None = None,
                 ssd_future_ckpt: str | None = None, jobs: int = 1):
        super().__init__()
        from ego_lightning.sim.evaluate import EpisodeSettings

        self.combinations = [dict(c) for c in (combinations or [{"name": "Oracle perception + Our control",
                                                                "perception": "oracle", "control": "ours"}])]
        bad = [t for t in tasks if t not in TASKS]
        if bad:
            raise ValueError(f"sim_rollout.tasks: unknown {bad}; expected a subset of {TASKS}")
        self.every_n_epochs, self.episodes, self.tasks = int(every_n_epochs), int(episodes), list(tasks)
        self.seed, self.settings = int(seed), EpisodeSettings.of(settings)
        self.videos, self.perception_ckpt, self.out_dir = int(videos), perception_ckpt, out_dir
        self.ssd_future_ckpt = ssd_future_ckpt
        if int(jobs) < 1:
            raise ValueError(f"sim_rollout.jobs must be >= 1, got {jobs}")
        self.jobs = int(jobs)
        self._robot = None
        self._predictor = None
        self._ssd_predictor = None
        self.last: dict[str, Any] = {}
        self._report: dict[str, Any] = {}

    @property
    def report(self) -> dict:
        """The final rollout for ``results.json``: ``{"metrics": {"sim/<c>/<task>/<name>" and, of the first
        combination with numbers, "sim/<task>/<name>": {"mean", "std", "n"}}, "extra": {"sim_rollout": {...}}}``
        (the same ``sim_rollout`` record as ``final.json``); both empty before the final rollout."""
        return {"metrics": dict(self._report.get("metrics", {})), "extra": dict(self._report.get("extra", {}))}

    # ------------------------------------------------------------------ hooks
    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        e = trainer.current_epoch + 1
        if self.every_n_epochs > 0 and e % self.every_n_epochs == 0 and e < (trainer.max_epochs or 0):
            self.rollout(trainer, pl_module, final=False)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        try:
            self.rollout(trainer, pl_module, final=True)
        finally:
            self.close()

    def close(self) -> None:
        """Close the simulator the rollouts share (a later rollout loads it again)."""
        if self._robot is not None:
            self._robot.close()
            self._robot = None

    # ------------------------------------------------------------------ work
    def _robot_sim(self):
        if self._robot is None:
            from ego_lightning.sim.baxter import Baxter

            self._robot = Baxter()
        return self._robot

    def _future_predictor(self):
        """The perception-``ours`` predictor of ``perception_ckpt`` (read once), or None without one."""
        if self._predictor is None and self.perception_ckpt:
            from ego_lightning.checkpoints import read, regressor_from

            self._predictor = regressor_from(read(self.perception_ckpt, expect_stage="regressor"))
        return self._predictor

    def _future_ssd(self):
        """The perception-``ssd_future`` predictor of ``ssd_future_ckpt`` (a future-annotation SSD), or None."""
        if self._ssd_predictor is None and self.ssd_future_ckpt:
            from ego_lightning.checkpoints import future_ssd_from, read

            self._ssd_predictor = future_ssd_from(read(self.ssd_future_ckpt, expect_stage="hand_net"),
                                                  self.settings.delta)
        return self._ssd_predictor

    def _root(self, trainer) -> Path:
        return Path(self.out_dir
                    or (trainer.log_dir if trainer is not None and trainer.log_dir else ".")) / "sim_rollout"

    def rollout(self, trainer: L.Trainer | None, pl_module: L.LightningModule, final: bool = True) -> dict:
        """Run every combination; log and (final) report. Returns ``{key: result or {"status": "not yet: ..."}}``."""
        from ego_lightning.sim.evaluate import make_combination
        from ego_lightning.sim.policies import PREDICTOR_PERCEPTIONS, NotYet

        policy = self._scored_policy(trainer, pl_module, final)
        was_training = pl_module.training
        pl_module.eval()
        results: dict[str, Any] = {}
        scalars: dict[str, float] = {}
        metrics: dict[str, dict] = {}
        bare = True  # the first combination with numbers also logs under the bare sim/<task>/<name> keys
        try:
            runs = []  # (key, combo, perception, control) of the combinations that can run
            for combo in self.combinations:
                key = combination_key(combo.get("name", ""), combo["perception"], combo["control"])
                try:
                    predictor = (self._future_predictor() if combo["perception"] in PREDICTOR_PERCEPTIONS
                                 else self._future_ssd() if combo["perception"] == "ssd_future" else None)
                    perception, control = make_combination(combo["perception"], combo["control"], self.settings,
                                                           policy=policy, predictor=predictor)
                except NotYet as e:
                    results[key] = {"name": combo.get("name"), "status": f"not yet: {e}"}
                    continue
                runs.append((key, combo, perception, control))
            for (key, combo, _, _), (summary, records, videos, written) in zip(runs, self.evaluate_runs(
                    trainer, runs, policy, final)):
                results[key] = {"name": combo.get("name"), "perception": combo["perception"],
                                "control": combo["control"], "metrics": summary, "episodes": records}
                for k, v in summary.items():
                    metrics[f"sim/{key}/{k}"] = v
                    if bare:
                        metrics[f"sim/{k}"] = v
                    if v["mean"] is not None and not k.endswith("steps_per_s"):
                        scalars[f"sim/{key}/{k}"] = v["mean"]
                        if bare:
                            scalars[f"sim/{k}"] = v["mean"]
                if final and videos:
                    self._write_videos(trainer, key, videos, tensorboard=bare, mp4=not written)
                bare = False
        finally:
            pl_module.train(was_training)
        self._publish(trainer, scalars)
        self.last = {"results": results, "scalars": scalars}
        if final:
            self._finish(trainer, results, metrics)
        log.info("sim rollout (%s): %s", "final" if final else f"epoch {trainer.current_epoch if trainer else '?'}",
                 {k: round(v, 3) for k, v in scalars.items() if k.count("/") == 2})
        return results

    @staticmethod
    def _scored_policy(trainer, pl_module, final: bool):
        """The control a rollout scores: the module's policy as training has it, but at the final rollout the policy
        of the run's best checkpoint (``ModelCheckpoint.best_model_path``) when there is one, the model the run
        tests, reports and stores. The two can differ a lot: in a table4 run m's best epoch by val/joint_rmse was
        the 2nd of 30, and with the oracle the last epoch's m cleared the table in 7 of 20 episodes, the best's in
        14 of 20 (docs/figures.md, "Table IV at commit b9835f7")."""
        policy = getattr(pl_module, "policy", None)
        best = getattr(getattr(trainer, "checkpoint_callback", None), "best_model_path", "") if final else ""
        if policy is None or not best:
            return policy
        from ego_lightning.checkpoints import manipulation_from, read

        log.info("sim rollout: the control of the best checkpoint %s", best)
        return manipulation_from(read(best, expect_stage="manipulation")).to(next(policy.parameters()).device)

    def evaluate_runs(self, trainer, runs: list, policy, final: bool) -> list[tuple]:
        """``(summary, records, videos, mp4s written)`` per run: one after another in this process, or with ``jobs``
        > 1 in that many job processes of one thread each (:func:`~ego_lightning.sim.evaluate.evaluate_in_processes`;
        they write their own mp4 files, and only the first run's frames come back, for TensorBoard)."""
        from ego_lightning.sim.evaluate import Combination, evaluate, evaluate_in_processes

        videos = self.videos if final else 0
        camera = policy.camera if policy is not None else None
        common = dict(tasks=self.tasks, episodes=self.episodes, seed=self.seed)
        if self.jobs == 1 or len(runs) < 2:
            return [(*evaluate(p, c, settings=self.settings, robot=self._robot_sim(), record_videos=videos,
                               camera=camera, **common), []) for _, _, p, c in runs]
        cpu_policy = copy.deepcopy(policy).cpu().eval() if policy is not None else None
        root = str(self._root(trainer)) if videos else None
        calls = [dict(combo=Combination(combo["perception"], combo["control"],
                                        cpu_policy if combo["control"] in ("ours", "base") else None,
                                        self.perception_ckpt, self.ssd_future_ckpt),
                      settings=self.settings.as_dict(), camera=camera, record_videos=videos, video_dir=root,
                      prefix=f"{key}_", keep_frames=i == 0, **common)
                 for i, (key, combo, _, _) in enumerate(runs)]
        log.info("sim rollout: %d combinations in %d job processes", len(calls), self.jobs)
        return evaluate_in_processes(calls, self.jobs)

    def _publish(self, trainer: L.Trainer | None, scalars: dict[str, float]) -> None:
        """Log to every logger at the current step and put the numbers into ``trainer.callback_metrics``."""
        if trainer is None or not scalars:
            return
        for lg in trainer.loggers:
            lg.log_metrics(scalars, step=trainer.global_step)
        trainer.callback_metrics.update({k: torch.tensor(float(v)) for k, v in scalars.items()})

    def _finish(self, trainer, results: dict, metrics: dict) -> None:
        from ego_lightning.utils.io import atomic_write_json, json_safe

        path = self._root(trainer) / "final.json"
        record = {"episodes_per_task": self.episodes, "seeds": [self.seed, self.seed + self.episodes - 1],
                  "tasks": self.tasks, "settings": self.settings.as_dict(), "combinations": results,
                  "table": table4_text(results, self.tasks), "file": str(path)}
        record = json_safe(record)  # strict JSON: a NaN measure (no active window) becomes null
        if trainer is None or trainer.is_global_zero:
            atomic_write_json(path, record)
        self._report = {"metrics": metrics, "extra": {"sim_rollout": record}}

    def _write_videos(self, trainer, key: str, videos: list[dict], tensorboard: bool = True, mp4: bool = True) -> None:
        from ego_lightning.sim.evaluate import write_videos

        root = self._root(trainer)
        if mp4:
            write_videos(videos, root, prefix=f"{key}_")
        if trainer is None or not tensorboard:
            return
        for lg in trainer.loggers:
            exp = getattr(lg, "experiment", None)
            if exp is None or not hasattr(exp, "add_video"):
                continue
            for i, v in enumerate(videos):
                video = np.ascontiguousarray(v["frames"][::3].transpose(0, 3, 1, 2))[None]  # N T C H W, 10 fps
                try:
                    exp.add_video(f"sim/{key}/{v['task']}/video_{i}", torch.from_numpy(video), trainer.global_step,
                                  fps=10)
                except Exception as e:  # noqa: BLE001 (moviepy missing or incompatible: any error)
                    log.warning("sim rollout: TensorBoard video skipped (%s); the mp4 files are in %s", e, root)
                    return


def table4_text(results: dict, tasks: Sequence[str]) -> str:
    """A plain-text Table IV: success rate per task (mean over episodes) and the task measures, or "not yet"."""
    head = (f"{'combination':<36}" + "".join(f"{t + ' success':>22}" for t in tasks)
            + f"{'trivet cm':>16}{'cleared':>14}")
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
