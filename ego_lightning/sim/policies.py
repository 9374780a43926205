"""Perception and control adapters of the closed loop (SPEC §7; paper §IV-D, Table IV).

Perception: robot-camera observation -> future ``my_*`` locations (gripper palm positions Δ frames ahead,
pixels of the 1280x720 plane), ``{arm: (2,) array or None}`` (None: nothing predicted, the arm holds).

- :class:`OraclePerception`: the scripted demonstrator's path at t+Δ (no network; the upper bound).
- :class:`FuturePerception` (``ours``): a future-box predictor over a window of the last K robot-camera
  frames; the predicted box centre of ``my_*`` is turned into a palm position with the drawn gripper's own
  box-to-palm offset.
- ``ssd_future`` (Base SSD): a later baseline issue; :func:`make_perception` raises :class:`NotYet`.

Control: ``act(arm, z_t (7,), y_t (2,), y_future (2,)) -> (7,)`` joint targets (radians, before clipping), or
None to keep the previous target. :class:`NetworkControl` (``ours`` / ``base`` from a manipulation
checkpoint), :class:`IKControl` (PyBullet IK towards the 2-D target back-projected onto a plane above the
table) and :class:`HoldControl` (never moves: the score can fail).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from ego_lightning.classes import ARMS, HAND_CLASSES
from ego_lightning.utils.run import UserError

REF_W, REF_H = 1280.0, 720.0
PERCEPTIONS = ("oracle", "ours", "ssd_future")
CONTROLS = ("ours", "base", "ik", "hold")


class NotYet(UserError):
    """A combination whose component is not built yet: its rows say "not yet", never a number."""


@dataclass
class Observation:
    """What the robot has at control step ``t``: ``frame`` (H, W, 3) uint8 RGB robot-camera picture (None when
    the perception needs none), ``gripper_px`` / ``box_offset_px`` {arm: (2,)} in 1280x720, ``joints`` {arm: (7,)}."""

    t: int
    frame: np.ndarray | None
    gripper_px: dict[str, np.ndarray]
    box_offset_px: dict[str, np.ndarray]
    joints: dict[str, np.ndarray]
    scene: Any = None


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
    """``ours``: ``predictor(window)`` with ``window`` a float tensor [K, 3, H, W] in [0, 1] (oldest first) returns
    ``{hand class: (box xyxy (4,) in pixels of the frame, score)}`` for the frame Δ ahead (or omits a class).
    Until K frames have been seen it predicts nothing (the arms hold)."""

    name = "ours"
    needs_frames = True

    def __init__(self, predictor: Callable[[torch.Tensor], dict], k: int, score_threshold: float = 0.0):
        self.predictor, self.k, self.thr = predictor, int(k), float(score_threshold)
        self.window: deque = deque(maxlen=self.k)

    def reset(self, scene) -> None:
        self.window.clear()
        if hasattr(self.predictor, "reset"):
            self.predictor.reset()

    def predict(self, obs: Observation) -> dict[str, np.ndarray | None]:
        with torch.inference_mode():
            img = torch.from_numpy(np.ascontiguousarray(obs.frame)).permute(2, 0, 1).float().div_(255.0)
            self.window.append(img)
            if len(self.window) < self.k:
                return {}
            h, w = obs.frame.shape[:2]
            window = img[None] if self.k == 1 else torch.stack(list(self.window))
            dets = self.predictor(window)
        out: dict[str, np.ndarray | None] = {}
        for arm in ARMS:
            hit = dets.get(f"my_{arm}")
            if hit is None or float(hit[1]) < self.thr:
                continue
            b = np.asarray(hit[0], dtype=np.float64)
            centre = np.array([(b[0] + b[2]) / 2 * REF_W / w, (b[1] + b[3]) / 2 * REF_H / h])
            out[arm] = centre - obs.box_offset_px.get(arm, np.zeros(2))
        return out


class FeatureRingPredictor:
    """h(r([g(X_{t-K+1}), ..., g(X_t)])) with a ring buffer of feature maps: each call runs g on the newest frame
    of the window only (the calls come one frame apart, as :class:`FuturePerception` makes them), as the
    authors' online code does. ``hand_net``: :class:`~ego_lightning.models.hand_net.HandNet`; ``regressor``:
    :class:`~ego_lightning.models.regressor.FutureRegressor` with ``k`` input maps.

    The K maps live in two preallocated tensors [1, K*C, h, w] (oldest first) used in turn: each call copies
    the newer K-1 maps of one into the other and writes g of the newest frame into its last slot, so there is
    no per-step concatenation or allocation of the window; the networks are put in eval mode once, here, and
    run under ``torch.inference_mode``.
    """

    def __init__(self, hand_net, regressor, k: int):
        self.g_h, self.r, self.k = hand_net.eval(), regressor.eval(), int(k)
        self._bufs: list[torch.Tensor] = []  # two [1, K*C, h, w]; _bufs[0] is the current window
        self.filled = 0
        self._scale: dict = {}

    def reset(self) -> None:
        self.filled = 0

    def __call__(self, window: torch.Tensor) -> dict:
        with torch.inference_mode():
            f = self.g_h.g(window[-1:])  # [1, C, h, w]
            c = f.shape[1]
            shape = (1, self.k * c, *f.shape[2:])
            if not self._bufs or tuple(self._bufs[0].shape) != shape:
                self._bufs = [torch.empty(shape, dtype=f.dtype), torch.empty(shape, dtype=f.dtype)]
                self.filled = 0
            if self.filled == 0:  # first call: every slot holds the newest map
                buf = self._bufs[0]
                buf.copy_(f.expand(self.k, -1, -1, -1).reshape(shape))
            else:
                src, buf = self._bufs
                buf[:, : shape[1] - c].copy_(src[:, c:])
                buf[:, shape[1] - c:].copy_(f)
                self._bufs.reverse()
            self.filled = min(self.filled + 1, self.k)
            f_future = self.r(buf)
            h, w = window.shape[-2:]
            det = self.g_h.h(f_future)[0]
            key = (h, w)
            if key not in self._scale:
                sx, sy = w / self.g_h.image_size[0], h / self.g_h.image_size[1]
                self._scale[key] = torch.tensor([sx, sy, sx, sy])
            det = {**det, "boxes": det["boxes"] * self._scale[key]}
        return top_boxes(det)


def load_future_predictor(path: str | Path) -> tuple[Callable[[torch.Tensor], dict], int, float]:
    """(predictor, K, score threshold) from a future-regressor checkpoint (stage ``regressor``; g, h and r all in
    it): :func:`ego_lightning.modules.regressor.load_regressor`, run as a :class:`FeatureRingPredictor` with the
    score threshold chosen on the validation clips. A checkpoint of another stage gives a clear error."""
    from ego_lightning.utils.run import load_checkpoint_meta

    meta = load_checkpoint_meta(path)
    if meta["stage"] != "regressor":
        raise UserError(f"{path} is a checkpoint of stage {meta['stage']!r}; perception=ours needs a future-"
                        "regressor checkpoint (stage 'regressor', from `python -m ego_lightning.train +experiment=k10`)")
    try:
        from ego_lightning.modules.regressor import load_regressor
    except ImportError as e:
        raise NotYet(f"perception=ours: ego_lightning.modules.regressor is not in this checkout ({e})") from None
    module = load_regressor(path)
    return FeatureRingPredictor(module.hand_net, module.regressor, module.k), 1, float(module.score_threshold)


def top_boxes(det: dict) -> dict:
    """The top-scoring box per hand class of one image's detections ``{"boxes" [N, 4], "scores", "labels" 1..4}``."""
    out: dict = {}
    for b, s, lab in zip(det["boxes"].tolist(), det["scores"].tolist(), det["labels"].tolist()):
        name = HAND_CLASSES[int(lab) - 1]
        if name not in out or s > out[name][1]:
            out[name] = (b, float(s))
    return out


def make_perception(name: str, delta: int = 30, ckpt: str | None = None) -> Perception:
    """``oracle`` | ``ours`` (needs ``ckpt``) | ``ssd_future`` (:class:`NotYet`)."""
    if name == "oracle":
        return OraclePerception(delta)
    if name == "ours":
        if not ckpt:
            raise NotYet("perception=ours needs a future-regressor checkpoint: perception_ckpt=PATH")
        predictor, k, thr = load_future_predictor(ckpt)
        return FuturePerception(predictor, k, thr)
    if name == "ssd_future":
        raise NotYet("perception=ssd_future (Base SSD, SSD with future annotations) is a later baseline issue")
    raise UserError(f"perception must be one of {PERCEPTIONS}, got {name!r}")


# ---------------------------------------------------------------------------------------------- control
class NetworkControl:
    """``ours`` or ``base`` of a :class:`~ego_lightning.modules.manipulation.ManipulationModule`; pixels are
    converted from 1280x720 to the plane of the logs' camera the module was trained on.

    ``servo_gain`` > 0 adds an image-space integral correction (a deviation from the paper, which sends m's
    output as is; 0 turns it off): the robot sees its own gripper, so the error between where the perception
    said, Δ steps ago, the hand should be now and where it is, ``e_t = Ŷ_{t|t-Δ} - Y_t``, is integrated,
    ``I += servo_gain * e_t`` (at most ``servo_limit`` px), and m is asked for ``Ŷ_{t+Δ} + I``. It removes m's
    steady bias (tens of pixels: its offline reach error) that otherwise leaves the gripper short of the trivet.
    """

    def __init__(self, module, variant: str, servo_gain: float = 0.0, servo_limit: float = 150.0, delta: int = 30):
        if variant not in module.variants:
            raise UserError(f"control={variant}: the manipulation checkpoint holds {list(module.variants)}; train "
                            f"it with model.variants=[{variant}] (+experiment={'base_control' if variant == 'base' else 'manipulation'})")
        self.module, self.variant, self.name = module, variant, variant
        cam = module.camera or {"width": REF_W, "height": REF_H}
        self.scale = np.array([cam["width"] / REF_W, cam["height"] / REF_H])
        self.servo_gain, self.servo_limit, self.delta = float(servo_gain), float(servo_limit), int(delta)
        self.reset(None)

    def reset(self, scene) -> None:
        self._past = {a: deque(maxlen=self.delta) for a in ARMS}
        self._integral = {a: np.zeros(2) for a in ARMS}

    def act(self, arm: str, z_t: np.ndarray, y_t: np.ndarray, y_future: np.ndarray) -> np.ndarray:
        f = lambda a: torch.from_numpy(np.asarray(a, np.float32)[None]).to(self.module.device)  # noqa: E731
        if self.servo_gain > 0:
            past = self._past[arm]
            if len(past) == past.maxlen:
                err = past[0] - y_t
                self._integral[arm] = np.clip(self._integral[arm] + self.servo_gain * err, -self.servo_limit,
                                              self.servo_limit)
            past.append(np.asarray(y_future, dtype=np.float64).copy())
            y_future = y_future + self._integral[arm]
        with torch.inference_mode():
            out = self.module.predict_joints(self.variant, arm, f(z_t), f(y_t * self.scale), f(y_future * self.scale))
        return out[0].cpu().numpy().astype(np.float64)


class IKControl:
    """PyBullet IK towards Y_{t+Δ} back-projected onto the plane ``plane_height`` m above the table top
    (gripper pointing down, null space towards the operator's reaching posture)."""

    name = "ik"

    def __init__(self, plane_height: float = 0.06):
        self.plane_height = float(plane_height)

    def reset(self, scene) -> None:
        self.scene = scene

    def act(self, arm: str, z_t: np.ndarray, y_t: np.ndarray, y_future: np.ndarray) -> np.ndarray:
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

    def act(self, arm, z_t, y_t, y_future):
        return None


def make_control(name: str, module=None, ik_plane_height: float = 0.06, servo_gain: float = 0.0, delta: int = 30):
    """``ours`` | ``base`` (need ``module``: a ManipulationModule; ``servo_gain``: see :class:`NetworkControl`) |
    ``ik`` | ``hold``."""
    if name in ("ours", "base"):
        if module is None:
            raise UserError(f"control={name} needs a manipulation checkpoint: control_ckpt=PATH (from "
                            "`python -m ego_lightning.train +experiment=manipulation` or +experiment=base_control)")
        return NetworkControl(module, name, servo_gain=servo_gain, delta=delta)
    if name == "ik":
        return IKControl(ik_plane_height)
    if name == "hold":
        return HoldControl()
    raise UserError(f"control must be one of {CONTROLS}, got {name!r}")
