"""The robot's head camera: pinhole calibration, projection and ``camera.json`` (SPEC §2.3).

This is the one module that reads and writes ``camera.json``; the log generator, the simulator and the
renderer all go through :class:`CameraCalibration`.

Conventions
-----------
- World frame: Baxter's URDF ``base`` frame (PyBullet world, the robot is loaded at the origin),
  metres, x forward, y to the robot's left, z up.
- Camera frame: z along the optical axis, x to the image's right, y down (OpenCV).
- Pixels: continuous coordinates, ``u`` to the right, ``v`` down; pixel ``(i, j)`` covers
  ``[i, i+1) x [j, j+1)``, so the image centre is ``(width / 2, height / 2)``.

This module does not import PyBullet (reading a calibration stays cheap); :func:`baxter_head_camera`
reads the head camera's mounting pose straight from the URDF's XML.
"""

from __future__ import annotations

import json
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ego_lightning.classes import REFERENCE_SIZE
from ego_lightning.utils.io import atomic_write_json

CAMERA_JSON_KEYS: tuple[str, ...] = ("width", "height", "fx", "fy", "cx", "cy", "world_to_camera")
"""The keys of ``camera.json``, exactly, in the order they are written."""

_ORTHONORMAL_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class CameraCalibration:
    """A pinhole camera: intrinsics in pixels of a ``width x height`` image and its world pose.

    ``world_to_camera`` is a (4, 4) float64 rigid transform (metres): ``p_cam = R @ p_world + t``.
    Construction validates every field and raises ``ValueError`` naming the bad one; the stored
    matrix is a read-only copy.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    world_to_camera: np.ndarray

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
                raise ValueError(f"field {name!r} must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"field {name!r} must be a number, got {value!r}")  # noqa: TRY004 (JSON field)
            value = float(value)
            positive = name in ("fx", "fy")
            if not math.isfinite(value) or (positive and value <= 0):
                need = "finite and positive" if positive else "finite"
                raise ValueError(f"field {name!r} must be {need}, got {value!r}")
            object.__setattr__(self, name, value)
        try:
            matrix = np.array(self.world_to_camera, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"field 'world_to_camera' must be a 4x4 matrix of numbers: {err}") from None
        if matrix.shape != (4, 4):
            raise ValueError(f"field 'world_to_camera' must have shape (4, 4), got {matrix.shape}")
        if not np.all(np.isfinite(matrix)):
            raise ValueError("field 'world_to_camera' must be finite")
        if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0], atol=_ORTHONORMAL_TOL):
            raise ValueError(f"field 'world_to_camera' last row must be [0, 0, 0, 1], got {matrix[3].tolist()}")
        rot = matrix[:3, :3]
        if not np.allclose(rot @ rot.T, np.eye(3), atol=_ORTHONORMAL_TOL) or np.linalg.det(rot) < 0:
            raise ValueError("field 'world_to_camera' must be a rigid transform (orthonormal rotation, det +1)")
        matrix.setflags(write=False)
        object.__setattr__(self, "world_to_camera", matrix)

    # ----------------------------------------------------------------------------------- geometry
    @property
    def intrinsics(self) -> np.ndarray:
        """(3, 3) float64 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def camera_to_world(self) -> np.ndarray:
        """(4, 4) float64 inverse of ``world_to_camera``."""
        rot, trans = self.world_to_camera[:3, :3], self.world_to_camera[:3, 3]
        out = np.eye(4)
        out[:3, :3] = rot.T
        out[:3, 3] = -rot.T @ trans
        return out

    @property
    def position(self) -> np.ndarray:
        """(3,) world position of the optical centre, metres."""
        return self.camera_to_world[:3, 3]

    def to_camera(self, points_world: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) camera-frame points (metres)."""
        pts = _as_points(points_world)
        return pts @ self.world_to_camera[:3, :3].T + self.world_to_camera[:3, 3]

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """(N, 3) world points (any leading shape) -> (N, 2) float64 pixels ``(u, v)``.

        Pure pinhole: ``u = fx * x / z + cx``, ``v = fy * y / z + cy`` in the camera frame. Points with
        ``z <= 0`` (see :meth:`in_front`) give meaningless or infinite values; callers mask them.
        """
        cam = self.to_camera(points_world)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * cam[..., 0] / cam[..., 2] + self.cx
            v = self.fy * cam[..., 1] / cam[..., 2] + self.cy
        return np.stack([u, v], axis=-1)

    def in_front(self, points_world: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N,) bool, True where the camera-frame depth z > 0."""
        return self.to_camera(points_world)[..., 2] > 0

    def in_image(self, points_world: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N, 3) -> (N,) bool: in front and projecting inside the image shrunk by ``margin`` pixels."""
        uv = self.project(points_world)
        with np.errstate(invalid="ignore"):
            inside = (
                (uv[..., 0] >= margin)
                & (uv[..., 0] < self.width - margin)
                & (uv[..., 1] >= margin)
                & (uv[..., 1] < self.height - margin)
            )
        return self.in_front(points_world) & inside

    def opengl_view_matrix(self) -> list[float]:
        """16 floats, column-major: the OpenGL view matrix (camera looks along -z, y up), as PyBullet's
        ``getCameraImage(viewMatrix=...)`` takes it."""
        view = np.diag([1.0, -1.0, -1.0, 1.0]) @ self.world_to_camera
        return view.T.ravel().tolist()

    def opengl_projection_matrix(self, near: float = 0.01, far: float = 10.0) -> list[float]:
        """16 floats, column-major: the OpenGL projection matching these intrinsics (off-centre principal
        points included), so PyBullet's ``getCameraImage(width, height, ...)`` draws what :meth:`project` predicts."""
        w, h = self.width, self.height
        proj = np.array(
            [
                [2 * self.fx / w, 0.0, 1 - 2 * self.cx / w, 0.0],
                [0.0, 2 * self.fy / h, 2 * self.cy / h - 1, 0.0],
                [0.0, 0.0, -(far + near) / (far - near), -2 * far * near / (far - near)],
                [0.0, 0.0, -1.0, 0.0],
            ]
        )
        return proj.T.ravel().tolist()

    def resized(self, width: int, height: int) -> CameraCalibration:
        """The same camera imaging into a ``width x height`` image (x and y scaled independently)."""
        sx, sy = width / self.width, height / self.height
        return CameraCalibration(
            width=width,
            height=height,
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=self.cx * sx,
            cy=self.cy * sy,
            world_to_camera=self.world_to_camera,
        )

    # ----------------------------------------------------------------------------------- json
    def to_dict(self) -> dict[str, Any]:
        """The ``camera.json`` object: keys exactly :data:`CAMERA_JSON_KEYS`, matrix row-major."""
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "world_to_camera": self.world_to_camera.tolist(),
        }

    def to_json(self, path: str | os.PathLike) -> None:
        """Write ``camera.json`` atomically (a reader never sees half a file)."""
        atomic_write_json(path, self.to_dict())

    @classmethod
    def from_dict(cls, obj: Any) -> CameraCalibration:
        """Build from a ``camera.json`` object; ``ValueError`` names a missing, unknown or bad field."""
        if not isinstance(obj, dict):
            raise ValueError(f"expected a JSON object, got {type(obj).__name__}")  # noqa: TRY004 (JSON content)
        missing = [k for k in CAMERA_JSON_KEYS if k not in obj]
        if missing:
            raise ValueError(f"missing field(s) {missing}")
        unknown = sorted(set(obj) - set(CAMERA_JSON_KEYS))
        if unknown:
            raise ValueError(f"unknown field(s) {unknown}; expected exactly {list(CAMERA_JSON_KEYS)}")
        return cls(**{k: obj[k] for k in CAMERA_JSON_KEYS})

    @classmethod
    def from_json(cls, path: str | os.PathLike) -> CameraCalibration:
        """Read ``camera.json``; ``ValueError`` names the file and the bad or missing field."""
        path = Path(path)
        try:
            obj = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not valid JSON ({err})") from None
        try:
            return cls.from_dict(obj)
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None

    # ----------------------------------------------------------------------------------- misc
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CameraCalibration):
            return NotImplemented
        return (self.width, self.height, self.fx, self.fy, self.cx, self.cy) == (
            other.width,
            other.height,
            other.fx,
            other.fy,
            other.cx,
            other.cy,
        ) and bool(np.array_equal(self.world_to_camera, other.world_to_camera))

    def __hash__(self) -> int:
        return hash((self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.world_to_camera.tobytes()))


def _as_points(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape[-1:] != (3,):
        raise ValueError(f"points must have shape (..., 3), got {pts.shape}")
    return pts


def look_rotation(forward: np.ndarray, world_up: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """(3, 3) camera-to-world rotation whose z looks along ``forward`` (3,), x right, y down (no roll)."""
    z = np.asarray(forward, dtype=np.float64)
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.asarray(world_up, dtype=np.float64))
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("forward is parallel to world_up; the camera roll is undefined")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def pose_to_world_to_camera(camera_to_world_rot: np.ndarray, position: np.ndarray) -> np.ndarray:
    """(4, 4) world_to_camera from a (3, 3) camera-to-world rotation and a (3,) optical centre."""
    out = np.eye(4)
    out[:3, :3] = camera_to_world_rot.T
    out[:3, 3] = -camera_to_world_rot.T @ np.asarray(position, dtype=np.float64)
    return out


# ----------------------------------------------------------------------------------- Baxter's head
HEAD_CAMERA_LINK = "head_camera_link"

HEAD_CAMERA_PITCH_DEG = 55.0
"""Default downward pitch of the optical axis below horizontal (the URDF mount gives ~10.3 deg). 55 deg puts the
workspace where the first-person clips have it (the trivet at 0.66-0.71 of the image height, the partner's spot at
0.50, the grippers at rest at 0.79); 45 deg put it 0.1-0.2 lower, the resting right gripper on the bottom edge."""

HEAD_CAMERA_HFOV_DEG = 90.0
"""Default horizontal field of view, degrees (a wide, GoPro-like first-person lens)."""

HEAD_CAMERA_FORWARD_OFFSET_M = 0.06
"""Default shift of the optical centre forward (along the heading) from the URDF's camera origin:
pitched down, a view from the URDF origin would look through the head's screen mesh."""


def urdf_link_pose(
    urdf_path: str | os.PathLike, link: str, joint_positions: dict[str, float] | None = None
) -> np.ndarray:
    """(4, 4) pose of ``link`` in the URDF's root frame, composing the joint origins from the XML.

    Revolute/continuous joints on the chain rotate about their axis by ``joint_positions[name]``
    (0 when absent); fixed joints use their origin only. URDF ``rpy`` is fixed-axis roll-pitch-yaw,
    ``R = Rz(yaw) Ry(pitch) Rx(roll)``.
    """
    urdf_path = Path(urdf_path)
    root = ET.parse(urdf_path).getroot()
    by_child = {j.find("child").get("link"): j for j in root.findall("joint")}
    if link not in by_child and root.find(f"link[@name='{link}']") is None:
        raise ValueError(f"{urdf_path}: no link named {link!r}")
    chain = []
    current = link
    while current in by_child:
        joint = by_child[current]
        chain.append(joint)
        current = joint.find("parent").get("link")
    pose = np.eye(4)
    for joint in reversed(chain):
        origin = joint.find("origin")
        xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
        rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
        step = np.eye(4)
        step[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
        step[:3, 3] = xyz
        if joint.get("type") in ("revolute", "continuous"):
            axis_el = joint.find("axis")
            axis = np.array([float(v) for v in (axis_el.get("xyz") if axis_el is not None else "1 0 0").split()])
            angle = float((joint_positions or {}).get(joint.get("name"), 0.0))
            motion = np.eye(4)
            motion[:3, :3] = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()
            step = step @ motion
        pose = pose @ step
    return pose


def baxter_head_camera(
    width: int = REFERENCE_SIZE[0],
    height: int = REFERENCE_SIZE[1],
    pitch_deg: float = HEAD_CAMERA_PITCH_DEG,
    hfov_deg: float = HEAD_CAMERA_HFOV_DEG,
    forward_offset_m: float = HEAD_CAMERA_FORWARD_OFFSET_M,
    urdf_path: str | os.PathLike | None = None,
) -> CameraCalibration:
    """Baxter's head camera as a first-person view of its own grippers over the table.

    - Optical centre: the URDF's ``head_camera_link`` origin with ``head_pan = 0`` (about
      (0.188, 0, 0.750) m in the base frame, ~0.93 m above the table top), moved
      ``forward_offset_m`` forward along the camera's heading so that the pitched-down view clears
      the head's own screen mesh (default 6 cm: the centre is at about (0.248, 0, 0.750)).
    - Orientation: the URDF mounts the camera looking forward and only ~10.3 deg down, with its image
      upside down (its x axis points to the robot's left, y up). We keep the mount's heading, turn the
      image upright (x to the robot's right, y down, SPEC §2.3) and pitch the optical axis down to
      ``pitch_deg`` below horizontal, as a person looks down at a table. With the defaults the
      grippers over the table (x 0.5-0.95 m) fall in the lower part of the image and the far side of
      the table, where a partner stands, in the upper part.
    - Intrinsics (not published for the real robot): square pixels, ``fx = fy = (width / 2) /
      tan(hfov / 2)`` at ``width``, principal point at the image centre. Other sizes: ``resized``.

    Returns a calibration for a ``width x height`` image, metres in the Baxter base/world frame.
    """
    if urdf_path is None:
        from ego_lightning.sim.baxter import baxter_urdf_path  # lazy: keeps this module PyBullet-free

        urdf_path = baxter_urdf_path()
    mount = urdf_link_pose(urdf_path, HEAD_CAMERA_LINK)
    optical_axis = mount[:3, 2]
    heading = np.array([optical_axis[0], optical_axis[1], 0.0])
    if np.linalg.norm(heading) < 1e-9:
        raise ValueError(f"{urdf_path}: {HEAD_CAMERA_LINK} looks straight up or down; no heading to keep")
    heading /= np.linalg.norm(heading)
    pitch = math.radians(pitch_deg)
    forward = math.cos(pitch) * heading + np.array([0.0, 0.0, -math.sin(pitch)])
    rot = look_rotation(forward)
    focal = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return CameraCalibration(
        width=width,
        height=height,
        fx=focal,
        fy=focal,
        cx=width / 2.0,
        cy=height / 2.0,
        world_to_camera=pose_to_world_to_camera(rot, mount[:3, 3] + forward_offset_m * heading),
    )
