"""Baxter in PyBullet, its head camera, the operator-like robot log generator (SPEC §2.3, §7), the physical
task scenes with a scripted partner (``scene``), the robot camera (``robot_camera``), perception/control
adapters (``policies``) and the closed-loop episode (``episode.run_episode``).

Names are imported lazily so that ``ego_lightning.sim.camera`` (read by the data loaders) does not
pull in PyBullet.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "CameraCalibration": "camera",
    "baxter_head_camera": "camera",
    "Baxter": "baxter",
    "RobotDataMissing": "baxter",
    "baxter_urdf_path": "baxter",
    "NEUTRAL_POSE": "baxter",
    "TABLE": "baxter",
    "generate_operator_log": "operator",
    "log_columns": "operator",
    "urdf_joint_limits": "urdf",
    "TaskScene": "scene",
    "sample_layout": "scene",
    "render_robot_frame": "robot_camera",
    "run_episode": "episode",
    "summarise": "episode",
    "make_perception": "policies",
    "make_control": "policies",
}

__all__ = [
    "NEUTRAL_POSE",
    "TABLE",
    "Baxter",
    "CameraCalibration",
    "RobotDataMissing",
    "TaskScene",
    "baxter_head_camera",
    "baxter_urdf_path",
    "generate_operator_log",
    "log_columns",
    "make_control",
    "make_perception",
    "render_robot_frame",
    "run_episode",
    "sample_layout",
    "summarise",
    "urdf_joint_limits",
]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
