"""Operator-like Baxter activity logs (SPEC §2.3, the paper's robot-data protocol).

The paper records 50 logs of an operator moving Baxter's arms by hand over the table, covering the
workspace rather than doing the task. We imitate that kinematically:

1. Each arm gets its own sequence of waypoints. A waypoint is a gripper target drawn uniformly from
   that arm's workspace box over the table (:data:`WORKSPACE`), the gripper pointing down with a
   random yaw and tilt, solved by PyBullet IK whose null space pulls towards a per-waypoint jittered
   "reaching over the table" posture (:data:`REACH_POSE`; the operator's elbow varies a little).
   A solution is kept only if its forward kinematics lands inside the (slightly grown) box.
2. Waypoints are spaced by random move times (slowed so that no joint exceeds its URDF velocity
   limit) with random pauses, and joined per joint by PCHIP interpolation: smooth
   (C1) and shape-preserving, so the angles never leave the waypoints' range, hence the URDF limits.
3. Every frame's gripper tip position comes from forward kinematics through PyBullet
   (``resetJointState`` + ``getLinkState(computeForwardKinematics=True)``; no physics) and is
   projected by the camera to ``(u, v)``.

The same seed gives identical arrays, whatever the Baxter instance's history.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.spatial.transform import Rotation

from ego_lightning.classes import ARMS, JOINTS
from ego_lightning.sim.baxter import TABLE, Baxter
from ego_lightning.sim.camera import CameraCalibration, baxter_head_camera

GENERATOR_VERSION = 3
"""Bump when the generated numbers change (data caches key on it). 3: the head camera looks 55° down (was 45°),
the workspace starts at x = 0.40 m (was 0.48), where the demonstrator's grippers now rest."""


@dataclass(frozen=True)
class Box:
    """Axis-aligned box in world metres."""

    x: tuple[float, float]
    y: tuple[float, float]
    z: tuple[float, float]

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        return np.array([rng.uniform(*self.x), rng.uniform(*self.y), rng.uniform(*self.z)])

    def contains(self, point: np.ndarray, margin: float = 0.0) -> bool:
        return all(lo - margin <= v <= hi + margin for v, (lo, hi) in zip(point, (self.x, self.y, self.z)))


WORKSPACE: dict[str, Box] = {
    "left": Box(x=(0.40, 0.90), y=(-0.05, 0.60), z=(TABLE.top_z + 0.04, TABLE.top_z + 0.14)),
    "right": Box(x=(0.40, 0.90), y=(-0.60, 0.05), z=(TABLE.top_z + 0.04, TABLE.top_z + 0.14)),
}
"""Where each gripper's waypoints are drawn: over the table in front of the robot, each arm on its
own side plus 5 cm past the middle, 4-14 cm above the table top: the operator moves the grippers low over
the table, where table-top activities happen (version 1 went up to 35 cm; a 2-D image target leaves the
height free, and the higher band made the simulated pushes miss)."""

REACH_POSE: dict[str, np.ndarray] = {
    "left": np.array([-0.6, -0.8, -0.1, 1.5, 0.1, 0.85, 0.0]),
    "right": np.array([0.6, -0.8, 0.1, 1.5, -0.1, 0.85, 0.0]),
}
"""(7,) IK null-space posture per arm (JOINTS order): the arm reaching forward over the table with
the gripper down, found by IK to the workspace centre. The arms mirror each other."""


@dataclass(frozen=True)
class OperatorParams:
    """Knobs of the operator motion (defaults used by :func:`generate_operator_log`)."""

    move_s: tuple[float, float] = (1.0, 2.5)  # duration of one move between waypoints
    pause_prob: float = 0.25  # chance that the operator holds a waypoint
    pause_s: tuple[float, float] = (0.3, 1.0)
    yaw_deg: float = 35.0  # gripper yaw spread about pointing forward
    tilt_deg: float = 15.0  # gripper tilt away from straight down
    posture_jitter: float = 0.15  # std (rad) of the null-space posture per waypoint
    # Moves are slowed so the mean speed stays under this share of the URDF velocity limits. PCHIP's
    # slopes are at most 3x a segment's mean slope, so 1/3 keeps every joint under its limit.
    velocity_fraction: float = 1.0 / 3.0
    max_ik_tries: int = 50


def log_columns() -> tuple[str, ...]:
    """The SPEC §2.3 column order: ``t``, then per arm ``u, v`` and the 7 joints s0...w2."""
    cols = ["t"]
    for arm in ARMS:
        cols += [f"{arm}_u", f"{arm}_v"] + [f"{arm}_{j}" for j in JOINTS]
    return tuple(cols)


def _gripper_quaternion(rng: np.random.Generator, params: OperatorParams) -> np.ndarray:
    """(4,) xyzw: tip z axis pointing down (tilted), x axis pointing backwards (yaw 180 deg) +- spread."""
    yaw = np.pi + np.deg2rad(rng.uniform(-params.yaw_deg, params.yaw_deg))
    tilt_dir = rng.uniform(0, 2 * np.pi)
    tilt = np.deg2rad(rng.uniform(0, params.tilt_deg))
    down = Rotation.from_euler("z", yaw) * Rotation.from_euler("x", np.pi)
    tilted = Rotation.from_rotvec(tilt * np.array([np.cos(tilt_dir), np.sin(tilt_dir), 0.0])) * down
    return tilted.as_quat()


def _sample_waypoint(baxter: Baxter, arm: str, rng: np.random.Generator, params: OperatorParams) -> np.ndarray:
    """(7,) joint angles whose gripper lies in the arm's workspace box (grown by 2 cm)."""
    box = WORKSPACE[arm]
    for _ in range(params.max_ik_tries):
        target = box.sample(rng)
        quat = _gripper_quaternion(rng, params)
        rest = baxter.clip(arm, REACH_POSE[arm] + rng.normal(0.0, params.posture_jitter, size=len(JOINTS)))
        q = baxter.inverse_kinematics(arm, target, quat, rest_pose=rest)
        if box.contains(baxter.forward_kinematics(arm, q[None])[0], margin=0.02):
            return q
    raise RuntimeError(f"no IK solution inside the {arm} workspace after {params.max_ik_tries} tries")


def _arm_trajectory(
    baxter: Baxter, arm: str, times: np.ndarray, rng: np.random.Generator, params: OperatorParams
) -> np.ndarray:
    """(T, 7) smooth joint trajectory (JOINTS order) sampled at ``times`` (T,) seconds."""
    vmax = baxter.velocity_limits(arm) * params.velocity_fraction
    knots_t = [0.0]
    knots_q = [_sample_waypoint(baxter, arm, rng, params)]
    while knots_t[-1] < times[-1]:
        if rng.random() < params.pause_prob:
            knots_t.append(knots_t[-1] + rng.uniform(*params.pause_s))
            knots_q.append(knots_q[-1])
            continue
        q = _sample_waypoint(baxter, arm, rng, params)
        needed = float(np.max(np.abs(q - knots_q[-1]) / vmax))  # seconds at the allowed mean speed
        knots_t.append(knots_t[-1] + max(rng.uniform(*params.move_s), needed))
        knots_q.append(q)
    if len(knots_t) == 1:  # a single-frame log
        return np.repeat(knots_q[0][None], len(times), axis=0)
    traj = PchipInterpolator(np.array(knots_t), np.stack(knots_q), axis=0)(times)
    return baxter.clip(arm, traj)


def generate_operator_log(
    seed: int,
    num_frames: int,
    fps: int = 30,
    camera: CameraCalibration | None = None,
    baxter: Baxter | None = None,
    params: OperatorParams = OperatorParams(),
) -> dict[str, np.ndarray]:
    """One operator log: SPEC §2.3 columns, each a (num_frames,) float64 array.

    Keys in :func:`log_columns` order: ``t`` (seconds, ``frame / fps``), then per arm ``<arm>_u``,
    ``<arm>_v`` (gripper tip projected by ``camera``, pixels of ``camera.width x camera.height``;
    may fall outside the image now and then) and ``<arm>_s0`` ... ``<arm>_w2`` (radians, within the
    URDF limits). ``camera`` defaults to :func:`baxter_head_camera` (1280x720). Pass ``baxter`` to
    reuse one loaded robot across many logs (loading it is the slow part); its joint positions are restored
    afterwards. Same ``seed`` -> identical arrays.
    """
    if num_frames < 1:
        raise ValueError(f"num_frames must be >= 1, got {num_frames}")
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    camera = baxter_head_camera() if camera is None else camera
    own = baxter is None
    robot = Baxter(table=False) if own else baxter
    saved = {arm: robot.joint_positions(arm) for arm in ARMS}
    try:
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), GENERATOR_VERSION]))
        times = np.arange(num_frames, dtype=np.float64) / fps
        out: dict[str, np.ndarray] = {"t": times}
        for arm, arm_rng in zip(ARMS, rng.spawn(len(ARMS))):
            q = _arm_trajectory(robot, arm, times, arm_rng, params)
            uv = camera.project(robot.forward_kinematics(arm, q))
            out[f"{arm}_u"] = uv[:, 0].copy()
            out[f"{arm}_v"] = uv[:, 1].copy()
            for k, j in enumerate(JOINTS):
                out[f"{arm}_{j}"] = q[:, k].copy()
    finally:
        if own:
            robot.close()
        else:
            for arm in ARMS:  # put the reused robot back where it was (kinematic reset)
                robot.forward_kinematics(arm, saved[arm][None])
    return {c: out[c] for c in log_columns()}
