"""Choosing the manipulation network's checkpoint in closed loop, on episodes no evaluation uses.

m is trained offline on the operator's logs, and its validation joint RMSE ranks its epochs unlike the simulator
does: a low RMSE can clear the table less (README, "m's free joints"). :class:`ClosedLoopSelection` scores the
module's control at every validation epoch on seeded episodes of its own seeds (by default 900 on: the
evaluations, ``rollout``, ``table4`` and :class:`~ego_lightning.callbacks.sim_rollout.SimRollout`, use 1000 and
up), through the same :func:`ego_lightning.sim.evaluate.evaluate` and shared episode settings, and logs

- ``select/<c>/<task>/success_rate``, the task's measure (``trivet_progress_cm`` / ``cleared_fraction``) and
  ``hand_path_error_px`` per combination ``<c>`` (``oracle_ours``) and task;
- ``select/score``: the mean success rate over the combinations and tasks, plus ``tie_weight`` times the mean of
  each task's measure in [0, 1] (the cleared fraction; the trivet's progress over 20 cm, clipped), so that of two
  epochs with the same successes the one that got further ranks first.

Logged through ``pl_module.log`` in ``on_validation_epoch_end``, so ``ModelCheckpoint(monitor="select/score",
mode="max")`` keeps the epoch it belongs to (``optimized_metric: select/score`` in an experiment). Sanity-check
validation runs no episodes.
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Mapping, Sequence
from typing import Any

import lightning as L
import numpy as np
from lightning.pytorch.callbacks import Callback

from ego_lightning.callbacks.sim_rollout import combination_key
from ego_lightning.classes import TASKS

log = logging.getLogger(__name__)

MEASURES = {"push_trivet": ("trivet_progress_cm", 20.0), "clear_table": ("cleared_fraction", 1.0)}
"""task -> (its measure, the value that counts as 1 in ``select/score``'s tie-break)."""


class ClosedLoopSelection(Callback):
    """See the module docstring. ``combinations``: ``[{"perception", "control"}]`` with perceptions that need no
    network (``oracle``; a learned one would make the choice of m depend on r); ``settings``: the shared episode
    settings (the ``sim`` config node); ``jobs`` > 1: the combinations run side by side in that many job processes of
    one thread each (:func:`~ego_lightning.sim.evaluate.evaluate_in_processes`, as the sim-rollout callback's)."""

    def __init__(self, combinations: Sequence[Mapping] | None = None, tasks: Sequence[str] = ("clear_table",),
                 episodes: int = 20, seed: int = 900, settings: Mapping | Any | None = None,
                 tie_weight: float = 0.1, jobs: int = 1):
        super().__init__()
        from ego_lightning.sim.evaluate import EpisodeSettings

        self.combinations = [dict(c) for c in (combinations or [{"perception": "oracle", "control": "ours"}])]
        learned = [c for c in self.combinations if c.get("perception") != "oracle"]
        if learned:
            raise ValueError(f"sim_select.combinations: perception must be oracle (m is chosen on its own), got "
                             f"{learned}")
        bad = [t for t in tasks if t not in TASKS]
        if bad or not tasks:
            raise ValueError(f"sim_select.tasks: expected a non-empty subset of {TASKS}, got {list(tasks)}")
        if int(episodes) < 1:
            raise ValueError(f"sim_select.episodes must be >= 1, got {episodes}")
        self.tasks, self.episodes, self.seed = list(tasks), int(episodes), int(seed)
        self.settings = EpisodeSettings.of(settings)
        self.tie_weight = float(tie_weight)
        if int(jobs) < 1:
            raise ValueError(f"sim_select.jobs must be >= 1, got {jobs}")
        self.jobs = int(jobs)
        self._robot = None
        self.history: list[dict[str, float]] = []  # per scored epoch: {"epoch", key: value}

    def _robot_sim(self):
        if self._robot is None:
            from ego_lightning.sim.baxter import Baxter

            self._robot = Baxter()
        return self._robot

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        scores = self.score(pl_module)
        for k, v in scores.items():
            pl_module.log(k, v, prog_bar=k == "select/score")
        self.history.append({"epoch": trainer.current_epoch, **scores})
        log.info("closed-loop selection, epoch %d (seeds %d-%d): %s", trainer.current_epoch, self.seed,
                 self.seed + self.episodes - 1, {k: round(v, 3) for k, v in scores.items()})

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self._robot is not None:
            self._robot.close()
            self._robot = None

    def _evaluate(self, policy) -> list[dict]:
        """Each combination's summary (:func:`~ego_lightning.sim.evaluate.evaluate`), in this process or in job
        processes."""
        from ego_lightning.sim.evaluate import Combination, evaluate, evaluate_in_processes, make_combination

        common = dict(tasks=self.tasks, episodes=self.episodes, seed=self.seed)
        if self.jobs == 1 or len(self.combinations) < 2:
            out = []
            for c in self.combinations:
                perception, control = make_combination(c["perception"], c["control"], self.settings, policy=policy)
                out.append(evaluate(perception, control, settings=self.settings, robot=self._robot_sim(),
                                    camera=policy.camera, **common)[0])
            return out
        cpu_policy = copy.deepcopy(policy).cpu().eval()
        calls = [dict(combo=Combination(c["perception"], c["control"], cpu_policy), settings=self.settings.as_dict(),
                      camera=policy.camera, **common) for c in self.combinations]
        return [r[0] for r in evaluate_in_processes(calls, self.jobs)]

    def score(self, pl_module: L.LightningModule) -> dict[str, float]:
        """``{"select/<c>/<task>/<name>": mean, "select/score": ...}`` of the module's policy as it is now."""
        policy = pl_module.policy
        was_training = pl_module.training
        pl_module.eval()
        out: dict[str, float] = {}
        successes, measures = [], []
        try:
            summaries = self._evaluate(policy)
            for combo, summary in zip(self.combinations, summaries):
                key = combination_key("", combo["perception"], combo["control"])
                for task in self.tasks:
                    name, unit = MEASURES[task]
                    ok = float(summary[f"{task}/success_rate"]["mean"])
                    got = float(summary[f"{task}/{name}"]["mean"])
                    out[f"select/{key}/{task}/success_rate"] = ok
                    out[f"select/{key}/{task}/{name}"] = got
                    path = summary[f"{task}/hand_path_error_px"]["mean"]
                    out[f"select/{key}/{task}/hand_path_error_px"] = float("nan") if path is None else float(path)
                    successes.append(ok)
                    measures.append(float(np.clip(got / unit, 0.0, 1.0)))
        finally:
            pl_module.train(was_training)
        out["select/score"] = float(np.mean(successes) + self.tie_weight * np.mean(measures))
        return out


__all__ = ["ClosedLoopSelection"]
