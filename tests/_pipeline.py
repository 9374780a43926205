"""Running the real entry points from tests (a subprocess, as a user would), shared by the chained-stage tests."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TINY = ["scale=tiny", "scale.hand_net.epochs=1", "scale.regressor.epochs=1"]
"""The smallest chain that still trains every stage once."""


def run_cli(module: str, args: list[str], root: Path, timeout: int = 300, expect_rc: int | None = 0):
    """``python -m ego_lightning.<module> <args>`` with data and outputs under ``root``."""
    env = dict(os.environ, PYTHONUNBUFFERED="1", PROJECT_ROOT=str(root))
    env.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # idle OpenMP threads yield: a shared CPU stays usable
    r = subprocess.run([sys.executable, "-m", f"ego_lightning.{module}", *args], check=False, cwd=ROOT,
                       capture_output=True, text=True, timeout=timeout, env=env)
    if expect_rc is not None:
        assert r.returncode == expect_rc, (r.stdout[-2000:], r.stderr[-4000:])
    return r
