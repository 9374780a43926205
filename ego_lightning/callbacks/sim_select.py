"""Choosing the manipulation network's checkpoint in closed loop, on episodes no evaluation uses.

m is trained offline on the operator's logs, and its validation joint RMSE ranks its epochs unlike the simulator
does: a low RMSE can clear the table less (docs/figures.md, "m's free joints"). :class:`ClosedLoopSelection` scores the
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

With combinations of two controls (``ours`` and ``base`` of one module: separate networks, trained side by side),
each control keeps its own best epoch by its own score: the callback holds a copy of each control's networks at
its best epoch (in its state, so a resumed run keeps them), and at the end of training it writes them into the
checkpoint ``ModelCheckpoint`` kept (atomically; ``ego_lightning.selected_epochs`` records which epoch each came
from), before the final rollout, the test and the stage store read it. So neither control is scored at an epoch
chosen for the other. It must come before the sim-rollout callback in the callback list
(``conf/callbacks/sim_select.yaml`` puts it first).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import Callback

from ego_lightning.callbacks.sim_rollout import SimRollout, combination_key
from ego_lightning.classes import TASKS

log = logging.getLogger(__name__)

MEASURES = {"push_trivet": ("trivet_progress_cm", 20.0), "clear_table": ("cleared_fraction", 1.0)}
"""task -> (its measure, the value that counts as 1 in ``select/score``'s tie-break)."""


def _key(combo: Mapping) -> str:
    return combination_key("", combo["perception"], combo["control"])


class ClosedLoopSelection(Callback):
    """See the module docstring. ``combinations``: ``[{"perception", "control"}]`` with perceptions that need no
    network (``oracle``; a learned one would make the choice of m depend on r); ``settings``: the shared episode
    settings (the ``sim`` config node); ``jobs`` > 1: the combinations run side by side in that many job processes of
    one thread each (:func:`~ego_lightning.sim.evaluate.evaluate_in_processes`, as the sim-rollout callback's)."""

    def __init__(self, combinations: Sequence[Mapping] | None = None, tasks: Sequence[str] = ("clear_table",),
                 episodes: int = 20, seed: int = 900, settings: Mapping | Any | None = None,
                 tie_weight: float = 0.1, jobs: int = 1):
        super().__init__()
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
        self.tie_weight = float(tie_weight)
        if int(jobs) < 1:
            raise ValueError(f"sim_select.jobs must be >= 1, got {jobs}")
        # the sim-rollout callback's evaluation of its combinations (one process or job processes, one simulator),
        # used here as a plain object: never a callback of the trainer, no videos, no report
        self._runner = SimRollout(self.combinations, every_n_epochs=0, episodes=self.episodes, tasks=self.tasks,
                                  seed=self.seed, settings=settings, videos=0, jobs=jobs)
        self.settings = self._runner.settings
        self.history: list[dict[str, float]] = []  # per scored epoch: {"epoch", key: value}
        self.best: dict[str, dict] = {}  # control -> {"score", "epoch", "weights": {state_dict key: tensor}}

    def on_validation_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        scores = self.score(pl_module)
        for combo in self.combinations:
            control = combo["control"]
            own = scores[f"select/{_key(combo)}/score"]
            if control not in self.best or own > self.best[control]["score"]:
                prefix = f"policy.nets.{control}_"
                self.best[control] = {"score": own, "epoch": trainer.current_epoch, "weights": {
                    k: v.detach().cpu().clone() for k, v in pl_module.state_dict().items() if k.startswith(prefix)}}
        for k, v in scores.items():
            pl_module.log(k, v, prog_bar=k == "select/score")
        self.history.append({"epoch": trainer.current_epoch, **scores})
        log.info("closed-loop selection, epoch %d (seeds %d-%d): %s", trainer.current_epoch, self.seed,
                 self.seed + self.episodes - 1, {k: round(v, 3) for k, v in scores.items()})

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Two controls: each one's best-epoch networks into the kept checkpoint (see the module docstring)."""
        best_path = getattr(trainer.checkpoint_callback, "best_model_path", "")
        if len({c["control"] for c in self.combinations}) < 2 or not best_path or not trainer.is_global_zero:
            return
        from ego_lightning.utils.io import atomic_path

        ckpt = torch.load(best_path, map_location="cpu", weights_only=False)
        for control, got in self.best.items():
            missing = sorted(set(got["weights"]) - set(ckpt["state_dict"]))
            if missing:
                raise ValueError(f"{best_path}: no {missing[:3]} for the {control} control's best epoch")
            ckpt["state_dict"].update(got["weights"])
        meta = ckpt.setdefault("ego_lightning", {})
        meta["selected_epochs"] = {c: int(got["epoch"]) for c, got in self.best.items()}
        with atomic_path(best_path) as tmp:
            torch.save(ckpt, tmp)
        log.info("closed-loop selection: %s holds each control at its best epoch %s", best_path,
                 meta["selected_epochs"])

    def state_dict(self) -> dict[str, Any]:
        return {"best": self.best, "history": self.history}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.best = dict(state_dict.get("best", {}))
        self.history = list(state_dict.get("history", []))

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._runner.close()

    def _evaluate(self, policy) -> list[dict]:
        """Each combination's summary (:func:`~ego_lightning.sim.evaluate.evaluate`) with ``policy`` as its control."""
        from ego_lightning.sim.evaluate import make_combination

        runs = [(None, c, *make_combination(c["perception"], c["control"], self.settings, policy=policy))
                for c in self.combinations]
        return [r[0] for r in self._runner.evaluate_runs(None, runs, policy, final=False)]

    def score(self, pl_module: L.LightningModule) -> dict[str, float]:
        """``{"select/<c>/<task>/<name>": mean, "select/<c>/score": ..., "select/score": ...}`` of the module's
        policy as it is now (``select/<c>/score``: the combination's own, as ``select/score`` of it alone)."""
        policy = pl_module.policy
        was_training = pl_module.training
        pl_module.eval()
        out: dict[str, float] = {}
        try:
            summaries = self._evaluate(policy)
            for combo, summary in zip(self.combinations, summaries):
                key = _key(combo)
                own_ok, own_got = [], []
                for task in self.tasks:
                    name, unit = MEASURES[task]
                    ok = float(summary[f"{task}/success_rate"]["mean"])
                    got = float(summary[f"{task}/{name}"]["mean"])
                    out[f"select/{key}/{task}/success_rate"] = ok
                    out[f"select/{key}/{task}/{name}"] = got
                    path = summary[f"{task}/hand_path_error_px"]["mean"]
                    out[f"select/{key}/{task}/hand_path_error_px"] = float("nan") if path is None else float(path)
                    own_ok.append(ok)
                    own_got.append(float(np.clip(got / unit, 0.0, 1.0)))
                out[f"select/{key}/score"] = float(np.mean(own_ok) + self.tie_weight * np.mean(own_got))
        finally:
            pl_module.train(was_training)
        # every combination runs the same tasks, so the mean of their own scores is the score of them all
        out["select/score"] = float(np.mean([out[f"select/{_key(c)}/score"] for c in self.combinations]))
        return out


__all__ = ["ClosedLoopSelection"]
