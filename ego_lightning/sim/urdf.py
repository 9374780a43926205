"""Baxter's arm joint limits read straight from the URDF's XML (no PyBullet), for the data loaders.

``urdf_joint_limits()`` gives ``{arm: {joint: (lower, upper)}}`` in radians for ``ego_lightning.classes``
``ARMS`` x ``JOINTS``; :class:`ego_lightning.sim.baxter.Baxter` reads the same numbers through PyBullet.
"""

from __future__ import annotations

import functools
import os
import xml.etree.ElementTree as ET
from pathlib import Path

from ego_lightning.classes import ARMS, JOINTS


@functools.lru_cache(maxsize=4)
def _limits(path: str) -> dict[str, dict[str, tuple[float, float]]]:
    root = ET.parse(path).getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    out: dict[str, dict[str, tuple[float, float]]] = {}
    for arm in ARMS:
        out[arm] = {}
        for j in JOINTS:
            el = joints.get(f"{arm}_{j}")
            lim = None if el is None else el.find("limit")
            if lim is None or lim.get("lower") is None or lim.get("upper") is None:
                raise ValueError(f"{path}: joint {arm}_{j} has no <limit lower= upper=>")
            out[arm][j] = (float(lim.get("lower")), float(lim.get("upper")))
    return out


def urdf_joint_limits(urdf_path: str | os.PathLike | None = None) -> dict[str, dict[str, tuple[float, float]]]:
    """``{arm: {joint: (lower, upper)}}`` radians from ``baxter.urdf`` (default: the installed
    ``example-robot-data`` copy; :class:`~ego_lightning.sim.baxter.RobotDataMissing` says how to install it)."""
    if urdf_path is None:
        from ego_lightning.sim.baxter import baxter_urdf_path  # its import of pybullet is cheap and always present

        urdf_path = baxter_urdf_path()
    lim = _limits(str(Path(urdf_path).resolve()))
    return {arm: dict(v) for arm, v in lim.items()}
