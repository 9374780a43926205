"""How far does m move the gripper when asked for a short move, against a move of its training horizon?

On-time following (``sim.follow=on_time sim.lead=3``) asks m for where the hand should be a few frames ahead, while m
was trained on Δ = 30-frame moves of the operator logs. Along logs, per sample: the asked image move is
``f * (Y_{t+Δ} - Y_t)`` for several fractions ``f``; m's command (``differential``: Z_t + m(Ŷ) - m(Y_t); ``direct``:
m(Ŷ)) is put through forward kinematics and the camera, and the move it gives is compared with the one asked:
its gain (the share of the asked move along it) and the error left (pixels of the logs' camera, scaled to 1280x720).

    python scripts/m_gain_study.py <manipulation ckpt> [--logs DIR] [--samples 400] [--fractions 0.1 0.3 1]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from ego_lightning.checkpoints import manipulation_from, read
from ego_lightning.classes import REFERENCE_SIZE
from ego_lightning.data.formats import robot_logs as rl
from ego_lightning.sim.baxter import Baxter
from ego_lightning.sim.camera import CameraCalibration


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("ckpt", type=Path)
    p.add_argument("--logs", type=Path, default=None, help="a robot-log folder (default: the synthetic default one)")
    p.add_argument("--samples", type=int, default=400)
    p.add_argument("--fractions", type=float, nargs="+", default=[0.1, 0.3, 1.0])
    p.add_argument("--arm", default="right")
    a = p.parse_args(argv)
    policy = manipulation_from(read(a.ckpt, expect_stage="manipulation"))
    root = a.logs or next(Path("data/synthetic").glob("robot_logs-*/robot_logs"))
    camera = CameraCalibration.from_json(root / "camera.json")
    delta = int(policy.delta or 30)
    paths = rl.list_logs(root)[-8:]  # the last logs (held out by the default split or not, the same for every m)
    rng = np.random.default_rng(0)
    z, y, yf = [], [], []
    for path in paths:
        zz, yy = rl.arm_arrays(rl.read_log(path), a.arm)
        for t in rng.integers(0, len(zz) - delta, size=a.samples // len(paths)):
            if np.linalg.norm(yy[t + delta] - yy[t]) > 5:  # a move, not a pause
                z.append(zz[t]), y.append(yy[t]), yf.append(yy[t + delta])
    z, y, yf = (torch.tensor(np.array(v), dtype=torch.float32) for v in (z, y, yf))
    scale = REFERENCE_SIZE[0] / camera.width
    robot = Baxter(table=False)
    try:
        print(f"{len(z)} moving samples of {len(paths)} logs ({root}); m: {a.ckpt}")
        print("| form | fraction of the Δ move asked | asked, px | gain along it | error left, px |")
        print("|---|---|---|---|---|")
        variant = "ours"
        for form in ("differential", "direct"):
            for f in a.fractions:
                goal = y + f * (yf - y)
                with torch.inference_mode():
                    out = policy.predict_joints(variant, a.arm, z, y, goal).numpy().astype(np.float64)
                    if form == "differential":
                        out = z.numpy() + out - policy.predict_joints(variant, a.arm, z, y, y).numpy()
                got = camera.project(robot.forward_kinematics(a.arm, out))
                asked = (goal - y).numpy()
                moved = got - y.numpy()
                norm = np.linalg.norm(asked, axis=1)
                gain = np.sum(moved * asked, axis=1) / np.maximum(norm**2, 1e-9)
                err = np.linalg.norm(got - goal.numpy(), axis=1)
                print(f"| {form} | {f:.2f} | {scale * norm.mean():.1f} | {np.median(gain):.2f} "
                      f"(IQR {np.percentile(gain, 25):.2f}–{np.percentile(gain, 75):.2f}) | {scale * err.mean():.1f} |")
    finally:
        robot.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
