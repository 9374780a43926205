"""Perception and control adapters of the closed loop (SPEC §7; paper §IV-D, Table IV).

Perception: robot-camera observation -> future ``my_*`` locations (gripper palm positions Δ frames ahead,
pixels of the 1280x720 plane), ``{arm: (2,) array or None}`` (None: nothing predicted, the arm holds).

- :class:`OraclePerception`: the scripted demonstrator's path at t+Δ (no network; the upper bound).
- :class:`FuturePerception` (``ours``): a :class:`~ego_lightning.models.future.FutureHandPredictor` stepped
  one robot-camera frame at a time (it keeps the last K feature maps); the predicted box centre of ``my_*`` is
  turned into a palm position with a fixed box-to-palm offset (a calibration constant, measured offline by
  ``rollout diagnose=true``: nothing of the scene's state is read).
- :class:`NoMotionPerception` (``no_motion``): the present as the future, the hand network's ``my_*`` box on the
  current frame (the reference that shows whether predicting the future helps).
- :class:`SSDFuturePerception` (``ssd_future``, Table IV's "Base SSD"): the SSD trained on future annotations
  (``+experiment=hand_net_future1``) on the current frame; its ``my_*`` boxes are the future.

Control: ``act(arm, z_t (7,), y_t (2,), y_future (2,), t=step) -> (7,)`` joint targets (radians, before clipping),
or None to keep the previous target (``t``: the control step, for controls that keep a history).
:class:`NetworkControl` (``ours`` / ``base`` of a :class:`~ego_lightning.models.manipulation.ManipulationPolicy`),
:class:`IKControl` (PyBullet IK towards the 2-D target back-projected onto a plane above the table) and
:class:`HoldControl` (never moves: the score can fail).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from ego_lightning.classes import ARMS, REFERENCE_SIZE
from ego_lightning.evaluation.metrics import centre_px
from ego_lightning.utils.run import UserError

REF_W, REF_H = float(REFERENCE_SIZE[0]), float(REFERENCE_SIZE[1])
PERCEPTIONS = ("oracle", "ours", "no_motion", "ssd_future")
PREDICTOR_PERCEPTIONS = ("ours", "no_motion")
"""The perceptions that run the :class:`~ego_lightning.models.future.FutureHandPredictor` of a regressor
checkpoint; ``ssd_future`` runs one made of a future-annotation SSD (``checkpoints.future_ssd_from``)."""
CONTROLS = ("ours", "base", "ik", "hold")


class NotYet(UserError):
    """A combination whose component is not built yet: its rows say "not yet", never a number."""


@dataclass
class Observation:
    """What the robot has at control step ``t``: ``frame`` (H, W, 3) uint8 RGB robot-camera picture (None when
    the perception needs none), ``gripper_px`` {arm: (2,)} its own grippers' projection (forward kinematics and the
    camera calibration) in 1280x720, ``joints`` {arm: (7,)}; ``scene`` (the physics) and ``drawn`` (the
    :class:`~ego_lightning.world.SceneState` the frame was drawn from) are for the oracle and the diagnosis only."""

    t: int
    frame: np.ndarray | None
    gripper_px: dict[str, np.ndarray]
    joints: dict[str, np.ndarray]
    scene: Any = None
    drawn: Any = None


class Perception(Protocol):
    name: str
    needs_frames: bool

    def reset(self, scene) -> None: ...

    def predict(self, obs: Observation) -> dict[str, np.ndarray | None]: ...


class OraclePerception:
    """The demonstrator's own future hand path: ``scene.demo_px(t + delta)``."""

    name = "oracle"
    needs_frames = False

    def __init__(self, delta: int = 30):
        self.delta = int(delta)

    def reset(self, scene) -> None:
        self.scene = scene

    def predict(self, obs: Observation) -> dict[str, np.ndarray | None]:
        return dict(self.scene.demo_px(obs.t + self.delta))


class FuturePerception:
    """``ours``: a :class:`~ego_lightning.models.future.FutureHandPredictor` (h∘r∘g with its own ring buffer of K
    feature maps) fed one robot-camera frame per :meth:`predict`. Its future ``my_*`` box of the top score per
    class (at least ``score_threshold``) is turned into a palm position: the box centre (frame pixels -> 1280x720)
    minus ``box_offset_px[arm]`` (a fixed calibration of the drawn gripper's box centre against its palm), or with
    ``target="move"`` the gripper's own projection (``obs.gripper_px``: forward kinematics and the camera calibration)
    plus ``move_gain`` times the predicted move, the future box's centre minus the present box's (h on the newest
    map, the same class, at the same threshold; the box form where the present box is missing): no calibration. For the
    first K-1 observations after :meth:`reset` the predictor is warming up and nothing is predicted (the arms
    hold). After each :meth:`predict`, ``shown`` lists each arm's top box (frame pixels), its score and whether it
    reached the threshold (``used``): what a recorded episode draws."""

    name = "ours"
    needs_frames = True

    TARGETS = ("box", "move")

    def __init__(self, predictor, score_threshold: float | None = None,
                 box_offset_px: dict[str, Any] | None = None, target: str = "box", move_gain: float = 1.0):
        if target not in self.TARGETS:
            raise ValueError(f"future target must be one of {self.TARGETS}, got {target!r}")
        self.predictor = predictor
        self.target, self.move_gain = target, float(move_gain)
        self.k = int(predictor.k)
        self.thr = float(getattr(predictor, "score_threshold", 0.0) if score_threshold is None else score_threshold)
        self.offset = {a: np.asarray((box_offset_px or {}).get(a, (0.0, 0.0)), dtype=np.float64) for a in ARMS}

    def reset(self, scene) -> None:
        self.predictor.reset()
        self.shown: list[dict] = []

    def _top(self, obs: Observation):
        return self.predictor.step_top(obs.frame)

    def predict(self, obs: Observation) -> dict[str, np.ndarray | None]:
        top = self._top(obs)
        self.shown = []
        if top is None:
            return {}
        size = obs.frame.shape[1::-1]
        now = self.predictor.current_top() if self.target == "move" else {}
        out: dict[str, np.ndarray | None] = {}
        for arm in ARMS:
            hit = top.get(f"my_{arm}")
            if hit is not None:
                self.shown.append({"hand": f"my_{arm}", "box": [float(v) for v in hit[0]], "score": float(hit[1]),
                                   "used": float(hit[1]) >= self.thr})
            if hit is None or float(hit[1]) < self.thr:
                continue
            centre = centre_px(hit[0], size)
            present = now.get(f"my_{arm}")
            if present is not None and float(present[1]) >= self.thr:
                out[arm] = (np.asarray(obs.gripper_px[arm], dtype=np.float64)
                            + self.move_gain * (centre - centre_px(present[0], size)))
            else:
                out[arm] = centre - self.offset[arm]
        return out


class NoMotionPerception(FuturePerception):
    """``no_motion``: the same predictor's hand network on the current frame, its ``my_*`` boxes taken as the
    future (at the same threshold as ``ours``: the predictor's ``score_threshold``, the regressor run's validation
    threshold, unless one is given): one g pass per frame, no warm-up, no r."""

    name = "no_motion"

    def _top(self, obs: Observation):
        self.predictor.push(obs.frame)
        return self.predictor.current_top()


class SSDFuturePerception(FuturePerception):
    """``ssd_future`` (Base SSD): :class:`FuturePerception` on a predictor with K=1 and no regression (an SSD
    trained on future annotations, :func:`ego_lightning.checkpoints.future_ssd_from`): one g pass and h per frame,
    its ``my_*`` boxes of the present frame taken as the future, at the SSD's validation threshold."""

    name = "ssd_future"


def make_perception(name: str, delta: int = 30, predictor=None, score_threshold: float | None = None,
                    box_offset_px: dict | None = None, target: str = "box", move_gain: float = 1.0) -> Perception:
    """``oracle`` | ``ours`` / ``no_motion`` (need ``predictor``: a
    :class:`~ego_lightning.models.future.FutureHandPredictor`, e.g.
    ``ego_lightning.checkpoints.regressor_from(read(path, expect_stage="regressor"))``; ``score_threshold``
    defaults to the predictor's own; ``box_offset_px``: {arm: (2,)} box centre minus palm; ``target``,
    ``move_gain``: ``ours``' goal, :class:`FuturePerception`'s; ``no_motion`` always takes the box) | ``ssd_future``
    (``predictor``: :func:`ego_lightning.checkpoints.future_ssd_from` of a future-annotation SSD)."""
    if name == "oracle":
        return OraclePerception(delta)
    if name in PREDICTOR_PERCEPTIONS:
        if predictor is None:
            raise NotYet(f"perception={name} needs a future-regressor checkpoint: perception_ckpt=PATH")
        if name == "ours":
            return FuturePerception(predictor, score_threshold, box_offset_px, target, move_gain)
        return NoMotionPerception(predictor, score_threshold, box_offset_px)
    if name == "ssd_future":
        if predictor is None:
            raise NotYet("perception=ssd_future needs the SSD trained on future annotations: perception_ckpt=PATH "
                         "(+experiment=hand_net_future1)")
        if int(predictor.k) != 1:
            raise UserError(f"perception=ssd_future takes a future-annotation SSD (K=1), got a predictor with "
                            f"K={predictor.k}: use perception=ours for a regressor")
        return SSDFuturePerception(predictor, score_threshold, box_offset_px)
    raise UserError(f"perception must be one of {PERCEPTIONS}, got {name!r}")


# ---------------------------------------------------------------------------------------------- control
class NetworkControl:
    """``ours`` or ``base`` of a :class:`~ego_lightning.models.manipulation.ManipulationPolicy`; pixels are
    converted from 1280x720 to the plane of the logs' camera the policy was trained on (``policy.camera``).

    ``servo_gain`` > 0 adds an image-space integral correction (a deviation from the paper, which sends m's
    output as is; 0 turns it off): the robot sees its own gripper, so the error between where the perception
    said, Δ steps ago, the hand should be now and where it is, ``e_t = Ŷ_{t|t-Δ} - Y_t``, is integrated,
    ``I += servo_gain * e_t`` (at most ``servo_limit`` px), and m is asked for ``Ŷ_{t+Δ} + I``. It removes m's
    steady bias (tens of pixels: its offline reach error) that otherwise leaves the gripper short of the trivet.
    The predictions are kept by control step ``t``, so a step without one (nothing detected) leaves a gap: the
    error compares the prediction made at t-Δ, or nothing.

    ``form``: ``direct`` sends m's output as the paper does; ``differential`` (the default, a deviation) sends
    ``Z_t + m(Z_t, Y_t, Ŷ_{t+Δ}) - m(Z_t, Y_t, Y_t)``: m's answer minus its answer to "stay where you are". A
    small m trained on operator logs answers "stay" with a pose a few tens of pixels off, and fed its own pose
    back every step that bias becomes a drift (the right gripper climbs ~100 px up the image within 3 s of an
    oracle target that does not move); the difference keeps m's direction and size of motion and cancels its
    bias at the current pose. For ``base`` (no Z_t input) it is ``Z_t + m(Ŷ) - m(Y_t)``; base, whose output does
    not depend on the pose it is in, has no such drift and does best ``direct`` (the episode settings' default,
    :data:`ego_lightning.sim.evaluate.CONTROL_FORMS`). ``commanded`` (an option) takes the same difference around
    m's own previous command instead of the measured pose, ``C_t = C_{t-1} + m(C_{t-1}, P(C_{t-1}), Ŷ) -
    m(C_{t-1}, P(C_{t-1}), P(C_{t-1}))`` with P the command's gripper projected through forward kinematics and the
    camera calibration (what the robot knows of itself; ``C`` starts at the pose of the first call after
    :meth:`reset`): an arm that lags its command does not pull the next command back to where it has got to.

    ``pull`` (β, differential and commanded forms; 0 the pure difference) keeps a share of what the difference
    cancels: the command gets ``β (m(Z_t, Y_t, Y_t) - Z_t)`` added, m's own pull back towards the operator's postures.
    The difference cancels it in every joint, also in the ones a 2-D target leaves free (the gripper's height, the
    elbow), which then wander: across four trainings of m the gripper cleared the table at 6-10 cm above it, where the
    demonstrator and IK work at 6 cm (docs/figures.md, "m's free joints"). β = 1 is ``direct``.
    """
    FORMS = ("direct", "differential", "commanded")

    def __init__(self, policy, variant: str, servo_gain: float = 0.0, servo_limit: float = 150.0, delta: int = 30,
                 form: str = "differential", pull: float = 0.0):
        if form not in self.FORMS:
            raise UserError(f"sim.control_form must be one of {self.FORMS}, got {form!r}")
        if not 0.0 <= float(pull) <= 1.0:
            raise UserError(f"sim.control_pull must be in [0, 1] (0: the pure difference, 1: direct), got {pull}")
        self.form, self.pull = form, float(pull)
        if variant not in policy.variants:
            raise UserError(f"control={variant}: the manipulation checkpoint holds {list(policy.variants)}; train "
                            f"it with model.variants=[{variant}] "
                            f"(+experiment={'base_control' if variant == 'base' else 'manipulation'})")
        self.policy, self.variant, self.name = policy, variant, variant
        cam = policy.camera or {"width": REF_W, "height": REF_H}
        self.scale = np.array([cam["width"] / REF_W, cam["height"] / REF_H])
        self.servo_gain, self.servo_limit, self.delta = float(servo_gain), float(servo_limit), int(delta)
        self.reset(None)

    def reset(self, scene) -> None:
        self.scene = scene
        self._command: dict[str, np.ndarray] = {}
        self._past: dict[str, dict[int, np.ndarray]] = {a: {} for a in ARMS}
        self._integral = {a: np.zeros(2) for a in ARMS}
        self._calls = 0

    def act(self, arm: str, z_t: np.ndarray, y_t: np.ndarray, y_future: np.ndarray,
            t: int | None = None) -> np.ndarray:
        device = self.policy.device
        f = lambda a: torch.from_numpy(np.asarray(a, np.float32)[None]).to(device)
        if self.servo_gain > 0:
            if t is None:  # a caller without steps: one call per step
                t = self._calls
                self._calls += 1
            past = self._past[arm]
            then = past.pop(int(t) - self.delta, None)  # what was predicted, Δ steps ago, for now
            for old in [k for k in past if k < int(t) - self.delta]:
                del past[old]
            if then is not None:
                err = then - y_t
                self._integral[arm] = np.clip(self._integral[arm] + self.servo_gain * err, -self.servo_limit,
                                              self.servo_limit)
            past[int(t)] = np.asarray(y_future, dtype=np.float64).copy()
            y_future = y_future + self._integral[arm]
        if self.form == "commanded":
            if self.scene is None:
                raise UserError("sim.control_form=commanded needs the episode's scene (reset(scene) first)")
            z_t = self._command.get(arm, np.asarray(z_t, dtype=np.float64))
            tip = self.scene.robot.gripper_position_at(arm, z_t)
            y_t = self.scene.camera.project(tip[None])[0]
        z, y, yf = f(z_t), f(y_t * self.scale), f(y_future * self.scale)
        with torch.inference_mode():
            if self.form == "direct":
                return self.policy.predict_joints(self.variant, arm, z, y, yf)[0].cpu().numpy().astype(np.float64)
            # one batch of two: the target asked for, and "stay where you are"
            out = self.policy.predict_joints(self.variant, arm, z.expand(2, -1), y.expand(2, -1), torch.cat([yf, y]))
        out = out.cpu().numpy().astype(np.float64)
        z_t = np.asarray(z_t, dtype=np.float64)
        command = z_t + out[0] - out[1] + self.pull * (out[1] - z_t)
        if self.form == "commanded":
            self._command[arm] = self.scene.robot.clip(arm, command)
        return command


class IKControl:
    """PyBullet IK towards Y_{t+Δ} back-projected onto the plane ``plane_height`` m above the table top
    (gripper pointing down, null space towards the operator's reaching posture)."""

    name = "ik"

    def __init__(self, plane_height: float = 0.06):
        self.plane_height = float(plane_height)

    def reset(self, scene) -> None:
        self.scene = scene

    def act(self, arm: str, z_t: np.ndarray, y_t: np.ndarray, y_future: np.ndarray,
            t: int | None = None) -> np.ndarray:
        from ego_lightning.sim.scene import _REST_POSTURE, _down_quat, table_point

        try:
            target = table_point(self.scene.camera, y_future, self.plane_height)
        except ValueError:
            return None
        return self.scene.robot.inverse_kinematics(arm, target, _down_quat(), rest_pose=_REST_POSTURE[arm],
                                                   max_iterations=30)


class HoldControl:
    """Keeps the start pose whatever the perception says."""

    name = "hold"

    def reset(self, scene) -> None:
        pass

    def act(self, arm, z_t, y_t, y_future, t=None):
        return None


def make_control(name: str, policy=None, ik_plane_height: float = 0.06, servo_gain: float = 0.0, delta: int = 30,
                 form: str = "differential", pull: float = 0.0):
    """``ours`` | ``base`` (need ``policy``: a :class:`~ego_lightning.models.manipulation.ManipulationPolicy`;
    ``servo_gain``, ``form``, ``pull``: see :class:`NetworkControl`) | ``ik`` | ``hold``."""
    if name in ("ours", "base"):
        if policy is None:
            raise UserError(f"control={name} needs a manipulation checkpoint: control_ckpt=PATH (from "
                            "`python -m ego_lightning.train +experiment=manipulation` or +experiment=base_control)")
        return NetworkControl(policy, name, servo_gain=servo_gain, delta=delta, form=form, pull=pull)
    if name == "ik":
        return IKControl(ik_plane_height)
    if name == "hold":
        return HoldControl()
    raise UserError(f"control must be one of {CONTROLS}, got {name!r}")
