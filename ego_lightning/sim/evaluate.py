"""The one episode loop of the closed-loop evaluation (LeRobot's ``eval_policy`` shape), used alike by
``python -m ego_lightning.rollout`` and the training-time :class:`~ego_lightning.callbacks.sim_rollout.SimRollout`.

:func:`evaluate` runs ``episodes`` seeded episodes (seeds ``seed … seed+episodes-1``) of each task with one
perception and one control (:func:`ego_lightning.sim.episode.run_episode`) and returns
``(summary, records, videos)``: ``summary`` ``{"<task>/<measure>": {"mean", "std", "n"}}`` over episodes
(:func:`~ego_lightning.sim.episode.summarise`), ``records`` one dict per episode
(:meth:`~ego_lightning.sim.episode.EpisodeResult.record`) and ``videos`` ``[{"task", "seed", "frames" [T, H, W, 3]
uint8}]`` for the first ``record_videos`` episodes of each task. :class:`EpisodeSettings` holds what both callers
share (the config node ``sim``, ``conf/sim/default.yaml``); :func:`make_combination` builds the perception and
control of a named combination from them.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ego_lightning.classes import ARMS, TASKS
from ego_lightning.sim.episode import DEFAULT_FRAMES, FOLLOW_MODES, run_episode, summarise, write_mp4
from ego_lightning.sim.policies import (
    PREDICTOR_PERCEPTIONS,
    FuturePerception,
    NetworkControl,
    make_control,
    make_perception,
)
from ego_lightning.sim.scene import CLEAR_PLANS, DEFAULT_CLEAR_PLAN, PUSH_CONTACTS
from ego_lightning.utils.errors import UserError

log = logging.getLogger(__name__)


CONTROL_FORMS = {"ours": "differential", "base": "direct"}
"""How each learned control's output becomes the command (measured on 10 oracle episodes per task, seeds 1000-1009):
``ours`` (Z_t an input: fed its own pose back, m's bias at "stay" drifts the arm) differential 0.80 push / 0.30 clear
against direct 0.10 / 0.00; ``base`` (no Z_t input, nothing fed back) direct 1.00 / 0.30 against differential
0.90 / 0.00. Each gets the form it does best with."""


@dataclass(frozen=True)
class EpisodeSettings:
    """The settings every closed-loop episode shares (``conf/sim/default.yaml``).

    ``image_size``: robot-camera frames (W, H); ``delta``: Δ, frames ahead of the predicted location; ``alpha``:
    low-pass of the commanded pose per step (:mod:`ego_lightning.sim.episode`); ``servo_gain``: control
    ``ours``/``base`` image-space integral correction (:class:`~ego_lightning.sim.policies.NetworkControl`; 0:
    off); ``control_form``: {``ours``|``base``: ``differential``, ``direct`` or ``commanded``}, how each learned
    control's output becomes the command (:class:`~ego_lightning.sim.policies.NetworkControl`; one word sets both);
    ``control_pull``: the share of m's pull back to the operator's postures that the differential and commanded forms
    keep (``NetworkControl``'s ``pull``; 0 the pure difference, 1 ``direct``; 0.1 by default);
    ``perception_every``: run the perception every n control steps; ``ik_plane_height``: control ``ik``'s
    plane above the table (m); ``frames``: episode length (control steps at 30 Hz) per task; ``box_offset_px``:
    perception ``ours``/``no_motion``, {arm: (x, y)} the drawn gripper's box centre minus its palm (1280x720 px),
    a calibration constant (``rollout diagnose=true`` measures it); ``demo_speed``: the scripted demonstrator's
    pace, 1 the default (:func:`~ego_lightning.sim.scene.sample_layout`: the oracle's path and the path error's
    reference; the labelled robot-camera frames always use 1); ``future_threshold``: perception ``ours`` /
    ``no_motion`` / ``ssd_future``, the score a predicted ``my_*`` box needs to be a target (None: the checkpoint's
    own validation threshold); ``hold_future``: a prediction stays the goal until the step it was made for when
    the next ones give nothing; ``follow``: ``ahead`` (a prediction is the goal at once) or ``on_time`` (each waits
    for its time, less ``lead`` steps; both :func:`~ego_lightning.sim.episode.run_episode`); ``push_contact``:
    where the pushing demonstrator's rod meets the trivet (:data:`~ego_lightning.sim.scene.PUSH_CONTACTS`);
    ``future_target``, ``move_gain``: perception ``ours``' goal, ``box`` (the future box less ``box_offset_px``) or
    ``move`` (the gripper's own projection plus ``move_gain`` times the future box's centre less the present box's;
    :class:`~ego_lightning.sim.policies.FuturePerception`)."""

    image_size: tuple[int, int] = (256, 144)
    delta: int = 30
    alpha: float = 0.1
    servo_gain: float = 0.0
    control_pull: float = 0.1
    control_form: Mapping[str, str] | str = field(default_factory=lambda: dict(CONTROL_FORMS))
    perception_every: int = 1
    ik_plane_height: float = 0.06
    frames: Mapping[str, int] = field(default_factory=lambda: dict(DEFAULT_FRAMES))
    box_offset_px: Mapping[str, Sequence[float]] = field(default_factory=dict)
    demo_speed: float = 1.0
    future_threshold: float | None = None
    hold_future: bool = False
    clear_plan: str = DEFAULT_CLEAR_PLAN
    follow: str = "ahead"
    lead: int = 10
    push_contact: str = "line"
    future_target: str = "box"
    move_gain: float = 1.0

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: normalise the types once, here
        set_(self, "image_size", tuple(int(v) for v in self.image_size))
        set_(self, "delta", int(self.delta))
        set_(self, "alpha", float(self.alpha))
        set_(self, "servo_gain", float(self.servo_gain))
        set_(self, "control_pull", float(self.control_pull))
        if not 0.0 <= self.control_pull <= 1.0:
            raise ValueError(f"sim.control_pull must be in [0, 1] (0: the pure difference, 1: direct), got "
                             f"{self.control_pull}")
        forms = self.control_form
        forms = {v: str(forms) for v in CONTROL_FORMS} if isinstance(forms, str) else {
            **CONTROL_FORMS, **{str(k): str(v) for k, v in dict(forms or {}).items()}}
        if set(forms) != set(CONTROL_FORMS) or not set(forms.values()) <= set(NetworkControl.FORMS):
            raise ValueError(f"sim.control_form: expected {{ours: F, base: F}} or one F, F in {NetworkControl.FORMS}; "
                             f"got {self.control_form}")
        set_(self, "control_form", forms)
        set_(self, "perception_every", int(self.perception_every))
        set_(self, "ik_plane_height", float(self.ik_plane_height))
        set_(self, "frames", {**DEFAULT_FRAMES, **{str(k): int(v) for k, v in dict(self.frames or {}).items()}})
        offsets = {str(k): tuple(float(x) for x in v) for k, v in dict(self.box_offset_px or {}).items()}
        set_(self, "box_offset_px", offsets)
        set_(self, "demo_speed", float(self.demo_speed))
        set_(self, "hold_future", bool(self.hold_future))
        set_(self, "clear_plan", str(self.clear_plan))
        set_(self, "follow", str(self.follow))
        set_(self, "lead", int(self.lead))
        set_(self, "push_contact", str(self.push_contact))
        set_(self, "future_target", str(self.future_target))
        set_(self, "move_gain", float(self.move_gain))
        if self.future_target not in FuturePerception.TARGETS:
            raise ValueError(f"sim.future_target must be one of {FuturePerception.TARGETS}, got {self.future_target!r}")
        if self.push_contact not in PUSH_CONTACTS:
            raise ValueError(f"sim.push_contact must be one of {PUSH_CONTACTS}, got {self.push_contact!r}")
        if self.follow not in FOLLOW_MODES:
            raise ValueError(f"sim.follow must be one of {FOLLOW_MODES}, got {self.follow!r}")
        if self.follow == "on_time" and self.hold_future:
            raise ValueError("sim.follow=on_time keeps every prediction until its time already: leave sim.hold_future "
                             "false")
        if not 0 <= self.lead <= self.delta:
            raise ValueError(f"sim.lead must be in [0, sim.delta={self.delta}], got {self.lead}")
        if self.clear_plan not in CLEAR_PLANS:
            raise ValueError(f"sim.clear_plan must be one of {tuple(CLEAR_PLANS)}, got {self.clear_plan!r}")
        if self.future_threshold is not None:
            set_(self, "future_threshold", float(self.future_threshold))
        if not self.demo_speed > 0:
            raise ValueError(f"sim.demo_speed must be positive, got {self.demo_speed}")
        if any(k not in ARMS or len(v) != 2 for k, v in offsets.items()):
            raise ValueError(f"sim.box_offset_px: expected {{left: [x, y], right: [x, y]}}, got {offsets}")
        if len(self.image_size) != 2:
            raise ValueError(f"sim.image_size must be (W, H), got {self.image_size}")
        unknown = sorted(set(self.frames) - set(TASKS))
        if unknown:
            raise ValueError(f"sim.frames: unknown tasks {unknown}; expected some of {TASKS}")

    @classmethod
    def of(cls, settings: EpisodeSettings | Mapping[str, Any] | None) -> EpisodeSettings:
        """``settings`` as :class:`EpisodeSettings` (from a dict or a config node; None: the defaults)."""
        if isinstance(settings, cls):
            return settings
        values = dict(settings or {})
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f"sim settings: unknown {unknown}; expected some of {sorted(names)}")
        return cls(**values)

    def as_dict(self) -> dict:
        return {"image_size": list(self.image_size), "delta": self.delta, "alpha": self.alpha,
                "servo_gain": self.servo_gain, "control_pull": self.control_pull,
                "control_form": dict(self.control_form),
                "perception_every": self.perception_every,
                "ik_plane_height": self.ik_plane_height, "frames": dict(self.frames),
                "box_offset_px": {k: list(v) for k, v in self.box_offset_px.items()}, "demo_speed": self.demo_speed,
                "future_threshold": self.future_threshold, "hold_future": self.hold_future,
                "clear_plan": self.clear_plan, "follow": self.follow, "lead": self.lead,
                "push_contact": self.push_contact, "future_target": self.future_target, "move_gain": self.move_gain}


def make_combination(perception: str, control: str, settings: EpisodeSettings | Mapping | None = None, *,
                     policy=None, predictor=None):
    """(perception, control) of a named combination with the shared settings: ``policy`` a
    :class:`~ego_lightning.models.manipulation.ManipulationPolicy` for control ``ours``/``base``, ``predictor`` a
    :class:`~ego_lightning.models.future.FutureHandPredictor` for perception ``ours``. Raises
    :class:`~ego_lightning.sim.policies.NotYet` for a component not built or not given, and a ``UserError`` for a
    predictor whose Δ is not ``settings.delta``."""
    s = EpisodeSettings.of(settings)
    ahead = getattr(predictor, "delta", None) if perception in PREDICTOR_PERCEPTIONS else None
    if ahead is not None and int(ahead) != s.delta:
        raise UserError(f"perception={perception}: its future-regressor checkpoint predicts Δ={int(ahead)} frames "
                        f"ahead, but sim.delta={s.delta} (what the oracle, the servo and the path error use): give "
                        f"sim.delta={int(ahead)} or a regressor trained with data.delta={s.delta}")
    return (make_perception(perception, s.delta, predictor, s.future_threshold, box_offset_px=s.box_offset_px,
                            target=s.future_target, move_gain=s.move_gain),
            make_control(control, policy, s.ik_plane_height, s.servo_gain, s.delta,
                         s.control_form.get(control, "direct"), s.control_pull))


def evaluate(perception, control, tasks: Sequence[str], episodes: int, seed: int,
             settings: EpisodeSettings | Mapping | None = None, robot=None, record_videos: int = 0,
             camera=None) -> tuple[dict, list[dict], list[dict]]:
    """Run ``episodes`` seeded episodes of each task; see the module docstring for what comes back.

    ``robot``: a loaded :class:`~ego_lightning.sim.baxter.Baxter` (its table on) reused across episodes, or None
    to load one for this call; ``camera``: the scene camera (:class:`~ego_lightning.sim.camera.CameraCalibration`
    or its dict; default the Baxter head camera), the logs' calibration when the control was trained on them."""
    from ego_lightning.sim.camera import CameraCalibration

    s = EpisodeSettings.of(settings)
    tasks = [str(t) for t in tasks]
    bad = [t for t in tasks if t not in TASKS]
    if bad or not tasks:
        raise ValueError(f"tasks must be a non-empty subset of {TASKS}, got {tasks}")
    if int(episodes) < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if isinstance(camera, Mapping):
        camera = CameraCalibration.from_dict(dict(camera))
    own = robot is None
    if own:
        from ego_lightning.sim.baxter import Baxter

        robot = Baxter()
    results, videos = [], []
    try:
        for task in tasks:
            for i in range(int(episodes)):
                r = run_episode(robot, task, int(seed) + i, perception, control, num_frames=s.frames.get(task),
                                image_size=s.image_size, camera=camera, delta=s.delta, alpha=s.alpha,
                                record=i < int(record_videos), perception_every=s.perception_every,
                                demo_speed=s.demo_speed, hold_future=s.hold_future, clear_plan=s.clear_plan,
                                follow=s.follow, lead=s.lead, push_contact=s.push_contact)
                results.append(r)
                log.info("%s %s+%s seed %d: %s", task, getattr(perception, "name", "?"), getattr(control, "name", "?"),
                         r.seed, {k: round(v, 3) for k, v in r.record().items() if isinstance(v, float)})
                if r.frames is not None:
                    videos.append({"task": task, "seed": r.seed, "frames": r.frames})
    finally:
        if own:
            robot.close()
    return summarise(results), [r.record() for r in results], videos


def write_videos(videos: Sequence[dict], folder: str | Path, prefix: str = "") -> list[str]:
    """Write :func:`evaluate`'s videos as ``<folder>/<prefix><task>_seed<seed>.mp4`` (30 fps); returns the paths."""
    return [str(write_mp4(Path(folder) / f"{prefix}{v['task']}_seed{v['seed']}.mp4", v["frames"])) for v in videos]


# ----------------------------------------------------------------------------------------------- job processes
@dataclass(frozen=True)
class Combination:
    """One combination as a job process builds it (picklable): the ``perception`` and ``control`` names,
    ``policy`` (a :class:`~ego_lightning.models.manipulation.ManipulationPolicy` on the CPU, for control
    ``ours``/``base``), ``perception_ckpt`` (a future-regressor checkpoint, perception ``ours``/``no_motion``) and
    ``ssd_future_ckpt`` (a future-annotation SSD, perception ``ssd_future``)."""

    perception: str
    control: str
    policy: Any = None
    perception_ckpt: str | None = None
    ssd_future_ckpt: str | None = None

    @property
    def renders(self) -> bool:
        """Whether its perception reads the robot camera (a frame rendered and the networks run every step)."""
        return self.perception in (*PREDICTOR_PERCEPTIONS, "ssd_future")


_JOB: dict[Any, Any] = {}
"""A job process's loaded robot and predictors, kept across the combinations it runs."""


def _job_predictor(combo: Combination, settings: EpisodeSettings):
    from ego_lightning.checkpoints import future_ssd_from, read, regressor_from

    if combo.perception in PREDICTOR_PERCEPTIONS and combo.perception_ckpt:
        key = ("regressor", combo.perception_ckpt)
        if key not in _JOB:
            _JOB[key] = regressor_from(read(combo.perception_ckpt, expect_stage="regressor"))
        return _JOB[key]
    if combo.perception == "ssd_future" and combo.ssd_future_ckpt:
        key = ("ssd_future", combo.ssd_future_ckpt, settings.delta)
        if key not in _JOB:
            _JOB[key] = future_ssd_from(read(combo.ssd_future_ckpt, expect_stage="hand_net"), settings.delta)
        return _JOB[key]
    return None


def evaluate_job(combo: Combination, tasks: Sequence[str], episodes: int, seed: int, settings: Mapping,
                 camera=None, record_videos: int = 0, video_dir: str | None = None, prefix: str = "",
                 keep_frames: bool = False) -> tuple[dict, list[dict], list[dict], list[str]]:
    """:func:`evaluate` of one :class:`Combination`, built in this process (its robot and predictors loaded once per
    process): ``(summary, records, videos, mp4 paths)``. The recorded episodes are written under ``video_dir`` as
    :func:`write_videos` names them; their frames come back only with ``keep_frames``."""
    if not logging.getLogger().handlers:  # a spawned job process: its episode lines go to stderr
        logging.basicConfig(level=logging.INFO, format="[%(asctime)s][%(name)s][%(levelname)s] - %(message)s")
    s = EpisodeSettings.of(settings)
    perception, control = make_combination(combo.perception, combo.control, s, policy=combo.policy,
                                           predictor=_job_predictor(combo, s))
    if "robot" not in _JOB:
        from ego_lightning.sim.baxter import Baxter

        _JOB["robot"] = Baxter()
    summary, records, videos = evaluate(perception, control, tasks, episodes, seed, s, robot=_JOB["robot"],
                                        record_videos=record_videos, camera=camera)
    paths = write_videos(videos, video_dir, prefix) if video_dir and videos else []
    return summary, records, videos if keep_frames else [], paths


def evaluate_in_processes(calls: Sequence[Mapping], processes: int, threads: int = 1) -> list[tuple]:
    """:func:`evaluate_job` ``(**call)`` for each of ``calls`` in ``processes`` spawned job processes of ``threads``
    torch threads each (:func:`~ego_lightning.utils.run.job_process_init`: they end with this process); the results
    in the calls' order. The combinations that render are started first, so the short ones fill the gaps. Each
    episode is seeded and starts from a reset scene (the fingers too:
    :meth:`~ego_lightning.sim.baxter.Baxter.reset_other_joints`), so a job process runs the episodes one process
    would; the networks' float rounding can still depend on the thread count, and clear_table's physics is chaotic
    enough that it may show."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from ego_lightning.utils.run import job_process_init

    order = sorted(range(len(calls)), key=lambda i: not calls[i]["combo"].renders)
    pool = ProcessPoolExecutor(max(1, int(processes)), mp_context=multiprocessing.get_context("spawn"),
                               initializer=job_process_init, initargs=(int(threads),))
    try:
        futures = {i: pool.submit(evaluate_job, **calls[i]) for i in order}
        out = [futures[i].result() for i in range(len(calls))]
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return out


__all__ = ["Combination", "EpisodeSettings", "evaluate", "evaluate_in_processes", "evaluate_job", "make_combination",
           "write_videos"]
