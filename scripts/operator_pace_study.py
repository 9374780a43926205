"""Operator logs at another pace, in the real on-disk format (SPEC §2.3), for training m on them.

The default logs (``scale.robot_logs``, :class:`ego_lightning.sim.operator.OperatorParams`) move between waypoints in
1.0-2.5 s at up to a third of the URDF's velocity limits. The interaction clips' clearing sweeps in 0.65 s. Does an m
trained on faster moves follow such a path better (docs/figures.md, "Can m follow the clips' pace?")?

    python scripts/operator_pace_study.py OUT --move-s 0.5 1.2 --velocity-fraction 0.5
    python -m ego_lightning.train +experiment=manipulation data.root=OUT

writes ``OUT/camera.json`` and ``OUT/logs/log_000.csv`` ... through the synthetic data's own writer
(:func:`ego_lightning.data.synthetic.write_robot_logs`, data seed 0), the default scale's log count, frames and image
size unless given.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ego_lightning.data.synthetic import write_robot_logs
from ego_lightning.sim.operator import OperatorParams


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", type=Path)
    p.add_argument("--move-s", type=float, nargs=2, default=(1.0, 2.5), help="a move's duration range (s)")
    p.add_argument("--velocity-fraction", type=float, default=1.0 / 3.0, help="share of the URDF velocity limits")
    p.add_argument("--logs", type=int, default=80)
    p.add_argument("--frames", type=int, default=600)
    p.add_argument("--size", type=int, nargs=2, default=(256, 144))
    a = p.parse_args(argv)
    (a.out / "logs").mkdir(parents=True, exist_ok=True)
    scale = {"image_size": list(a.size), "robot_logs": {"logs": a.logs, "log_frames": a.frames}}
    write_robot_logs(a.out, scale, 0,
                     params=OperatorParams(move_s=tuple(a.move_s), velocity_fraction=a.velocity_fraction))
    print(f"wrote {a.logs} logs to {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
