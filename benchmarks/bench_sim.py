"""Speed of the Baxter simulator pieces (SPEC §7) and of the operator log generator (SPEC §2.3).

Prints: URDF load time, forward kinematics + projection samples/s (both arms per sample), physics
steps/s, and log generation frames/s with the time for one log and for a paper-scale set.

    .venv/bin/python benchmarks/bench_sim.py [--logs 5] [--seconds 20] [--fps 30]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ego_lightning.classes import ARMS
from ego_lightning.sim.baxter import NEUTRAL_POSE, Baxter
from ego_lightning.sim.camera import baxter_head_camera
from ego_lightning.sim.operator import REACH_POSE, generate_operator_log


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=int, default=5, help="logs to time (a paper-scale set has 50)")
    parser.add_argument("--seconds", type=float, default=20.0, help="length of each log")
    parser.add_argument("--fps", type=int, default=30)
    parser.add_argument("--fk-samples", type=int, default=3000)
    args = parser.parse_args()

    t0 = time.perf_counter()
    robot = Baxter()
    load_s = time.perf_counter() - t0
    camera = baxter_head_camera()

    rng = np.random.default_rng(0)
    q = {arm: robot.clip(arm, REACH_POSE[arm] + rng.normal(0, 0.3, size=(args.fk_samples, 7))) for arm in ARMS}
    t0 = time.perf_counter()
    for arm in ARMS:
        camera.project(robot.forward_kinematics(arm, q[arm]))
    fk_rate = args.fk_samples / (time.perf_counter() - t0)

    for arm in ARMS:
        robot.set_joint_positions(arm, NEUTRAL_POSE)
    t0 = time.perf_counter()
    robot.step(480)
    step_rate = 480 / (time.perf_counter() - t0)

    frames = round(args.seconds * args.fps)
    times = []
    for seed in range(args.logs):
        t0 = time.perf_counter()
        generate_operator_log(seed=seed, num_frames=frames, fps=args.fps, camera=camera, baxter=robot)
        times.append(time.perf_counter() - t0)
    robot.close()
    per_log = float(np.mean(times))

    print(f"URDF load (meshes, table)        : {load_s:.2f} s")
    print(f"FK + projection, both arms       : {fk_rate:,.0f} samples/s")
    print(f"physics steps (1/240 s, gravity) : {step_rate:,.0f} steps/s")
    print(
        f"log generation                   : {frames / per_log:,.0f} frames/s "
        f"({per_log:.3f} s per {args.seconds:g} s log at {args.fps} Hz, mean of {args.logs})"
    )
    print(f"paper-scale set (50 logs)        : {load_s + 50 * per_log:.1f} s including one URDF load")


if __name__ == "__main__":
    main()
