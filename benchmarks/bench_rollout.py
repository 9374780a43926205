"""Speed of the closed loop (SPEC §7 targets): physics + projection alone (target >= 10x real time) and a
closed-loop episode with robot-camera rendering and the CPU-preset networks (target >= 30 control steps/s).

The networks are built from the CPU presets (conf/model/backbone/cpu.yaml, conf/model/autoencoder/cpu.yaml,
conf/model/regressor/cpu.yaml with K=10, the paper's manipulation MLP) with untrained weights: speed does not
depend on the weights. Perception is a FutureHandPredictor stepped frame by frame: g on the newest frame only (a
ring buffer of K feature maps), then r and h.

    .venv/bin/python benchmarks/bench_rollout.py [--steps 150] [--size 256 144] [--k 10] [--threads 1]
"""

from __future__ import annotations

import argparse
import time

import torch
from omegaconf import OmegaConf

from ego_lightning.classes import ARMS
from ego_lightning.config import CONF_DIR
from ego_lightning.models.future import FutureHandPredictor
from ego_lightning.models.hand_net import HandNet
from ego_lightning.models.manipulation import ManipulationPolicy
from ego_lightning.models.regressor import build_regressor
from ego_lightning.sim.baxter import Baxter
from ego_lightning.sim.camera import baxter_head_camera
from ego_lightning.sim.episode import run_episode
from ego_lightning.sim.policies import FuturePerception, NetworkControl
from ego_lightning.sim.scene import FPS, TaskScene, sample_layout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=150, help="control steps (30 Hz) per measurement")
    ap.add_argument("--size", type=int, nargs=2, default=(256, 144), help="robot-camera frame (W, H)")
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the real-time claim: 1)")
    ap.add_argument("--perception-every", type=int, default=1, help="run the perception every n control steps")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    size = tuple(args.size)
    cam = baxter_head_camera()
    robot = Baxter()

    scene = TaskScene(robot, sample_layout("push_trivet", 0, args.steps, cam, size), cam)
    targets = {a: scene.start_pose[a] for a in ARMS}
    t0 = time.perf_counter()
    for _ in range(args.steps):
        scene.step(targets)
        scene.gripper_px()
    physics_s = time.perf_counter() - t0
    scene.close()

    bb = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "model/backbone/cpu.yaml"))
    ae = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "model/autoencoder/cpu.yaml"))
    det = {"score_thresh": 0.01, "nms_thresh": 0.45, "topk_candidates": 400, "detections_per_img": 200}
    net = HandNet.from_config(bb, ae, det, size)
    reg = build_regressor(net.feature_shape()[0], args.k,
                          OmegaConf.to_container(OmegaConf.load(CONF_DIR / "model/regressor/cpu.yaml")))
    perception = FuturePerception(FutureHandPredictor(net, reg, args.k).eval(), score_threshold=0.5)
    policy = ManipulationPolicy().eval()
    timings: dict = {}
    res = run_episode(robot, "push_trivet", 0, perception, NetworkControl(policy, "ours", servo_gain=0.1),
                      num_frames=args.steps, image_size=size, perception_every=args.perception_every,
                      timings=timings)
    robot.close()

    rt = args.steps / FPS / physics_s
    print(f"physics + projection (8 x 1/240 s per step, rods, 2 objects): {args.steps / physics_s:,.0f} steps/s = "
          f"{rt:.1f}x real time (target >= 10x)")
    print(f"closed loop, render {size[0]}x{size[1]} + CPU-preset g/r/h (K={args.k}) + m: {res.steps_per_s:.1f} "
          f"control steps/s with perception every {args.perception_every} step(s), {args.threads} thread(s) "
          "(target >= 30)")
    print("  per control step: " + ", ".join(f"{k} {1000 * v / args.steps:.1f} ms" for k, v in timings.items()))


if __name__ == "__main__":
    main()
