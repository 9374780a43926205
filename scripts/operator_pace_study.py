"""Operator logs at another pace, in the real on-disk format (SPEC §2.3), for training m on them.

The default logs (``scale.robot_logs``, :class:`ego_lightning.sim.operator.OperatorParams`) move between waypoints in
1.0-2.5 s at up to a third of the URDF's velocity limits. The interaction clips' clearing sweeps in 0.65 s. Does an m
trained on faster moves follow such a path better (README, "Can m follow the clips' pace?")?

    python scripts/operator_pace_study.py OUT --move-s 0.5 1.2 --velocity-fraction 0.5
    python -m ego_lightning.train +experiment=manipulation data.root=OUT

writes ``OUT/camera.json`` and ``OUT/logs/log_000.csv`` ... (as many logs as the default scale, with its frames and
image size, from the default scale's log seeds).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ego_lightning.data.formats import robot_logs as rl
from ego_lightning.sim.baxter import Baxter
from ego_lightning.sim.camera import baxter_head_camera
from ego_lightning.sim.operator import OperatorParams, generate_operator_log


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", type=Path)
    p.add_argument("--move-s", type=float, nargs=2, default=(1.0, 2.5), help="a move's duration range (s)")
    p.add_argument("--velocity-fraction", type=float, default=1.0 / 3.0, help="share of the URDF velocity limits")
    p.add_argument("--logs", type=int, default=80)
    p.add_argument("--frames", type=int, default=600)
    p.add_argument("--size", type=int, nargs=2, default=(256, 144))
    a = p.parse_args(argv)
    params = OperatorParams(move_s=tuple(a.move_s), velocity_fraction=a.velocity_fraction)
    camera = baxter_head_camera(*a.size)
    (a.out / "logs").mkdir(parents=True, exist_ok=True)
    camera.to_json(a.out / "camera.json")
    rng = np.random.default_rng([0, 3])  # the default data seed's log seeds (ego_lightning.data.synthetic)
    robot = Baxter(table=False)
    try:
        for i in tqdm(range(a.logs), desc="robot logs"):
            cols = generate_operator_log(int(rng.integers(2**31)), a.frames, 30, camera, robot, params=params)
            rl.write_log(a.out / "logs" / f"log_{i:03d}.csv", cols)
    finally:
        robot.close()
    print(f"wrote {a.logs} logs to {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
