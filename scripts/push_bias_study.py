"""Where r puts my right hand, on the robot camera, against the pushing demonstrator: along and across the push.

    python scripts/push_bias_study.py <regressor .ckpt> [--seed 3000 --episodes 10] [--demo-speed 1.0]

Drives the robot along the demonstrator's path (Oracle + IK, ``conf/sim/default.yaml``'s settings) on push_trivet
episodes and, at every step, reads the learned perception on the robot-camera frame: its top my_right box at any
score, turned into a palm target as the rollout does (the box centre less ``sim.box_offset_px``). Over the steps whose
t+Δ falls in the demonstrator's action, it prints the target's error against the demonstrator at t+Δ (1280x720 px),
split into the push's own axes in trivet radii: along (+: further towards the destination) and across (+: to the
right of the push, facing the destination), by the demonstrator's phase (frames from the reach). A push from the
trivet's side slides it off sideways: an across error of a radius is one (docs/figures.md, "The push from behind").
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from ego_lightning.checkpoints import read, regressor_from
from ego_lightning.config import CONF_DIR
from ego_lightning.sim.baxter import TABLE, Baxter
from ego_lightning.sim.episode import run_episode
from ego_lightning.sim.evaluate import EpisodeSettings
from ego_lightning.sim.policies import FuturePerception, IKControl, OraclePerception

PHASES = ((-30, 0), (0, 20), (20, 40), (40, 80), (80, 400))


class WatchedOracle:
    """The oracle drives; the learned perception reads every frame on the way (its top my_right target, any score)."""

    needs_frames = True
    name = "oracle"

    def __init__(self, learned: FuturePerception, delta: int):
        self.inner, self.learned = OraclePerception(delta), learned

    def reset(self, scene) -> None:
        self.inner.reset(scene)
        self.learned.reset(scene)
        self.scene, self.log = scene, []

    def predict(self, obs):
        out = self.learned.predict(obs)
        mine = [x for x in self.learned.shown if x["hand"] == "my_right"]
        self.log.append((obs.t, out.get("right") if mine else None))
        return self.inner.predict(obs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("ckpt")
    ap.add_argument("--seed", type=int, default=3000, help="the first episode seed (as rollout's seed=)")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--demo-speed", type=float, default=1.0, help="sim.demo_speed (2: the clips' pace)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="rollout")
    s = EpisodeSettings.of(OmegaConf.to_container(cfg.sim, resolve=True))
    learned = FuturePerception(regressor_from(read(args.ckpt, expect_stage="regressor")), 0.0, s.box_offset_px)
    watch, robot, rows = WatchedOracle(learned, s.delta), Baxter(), []
    for seed in range(args.seed, args.seed + args.episodes):
        run_episode(robot, "push_trivet", seed, watch, IKControl(s.ik_plane_height), image_size=s.image_size,
                    delta=s.delta, alpha=s.alpha, demo_speed=args.demo_speed, push_contact=s.push_contact)
        lay, cam = watch.scene.layout, watch.scene.camera
        o = lay.objects[0]
        c, dest, rim = cam.project(np.array([[o.xy[0], o.xy[1], TABLE.top_z], [lay.dest[0], lay.dest[1], TABLE.top_z],
                                             [o.xy[0], o.xy[1] + o.radius, TABLE.top_z]]))
        along = (dest - c) / np.linalg.norm(dest - c)
        across = np.array([-along[1], along[0]])  # image y points down: the push's right
        radius = float(np.linalg.norm(rim - c))
        for t, target in watch.log:
            if target is None or not lay.start <= t + s.delta <= lay.end:
                continue
            e = np.asarray(target) - watch.scene.demo_px(t + s.delta)["right"]
            rows.append((t + s.delta - lay.start, *e, e @ along / radius, e @ across / radius))
    a = np.array(rows)
    print(f"{len(a)} steps of {args.episodes} episodes from seed {args.seed}, demo_speed {args.demo_speed}: error "
          f"{np.hypot(a[:, 1], a[:, 2]).mean():.1f} px; along {a[:, 3].mean():+.2f}, across {a[:, 4].mean():+.2f} "
          f"(|across| {np.abs(a[:, 4]).mean():.2f}) trivet radii")
    print("| frames from the reach (at t+Δ) | steps | x px | y px | along | across |\n|---|---|---|---|---|---|")
    for lo, hi in PHASES:
        m = (a[:, 0] >= lo) & (a[:, 0] < hi)
        if m.any():
            print(f"| [{lo}, {hi}) | {m.sum()} | {a[m, 1].mean():+.1f} | {a[m, 2].mean():+.1f} | {a[m, 3].mean():+.2f} "
                  f"| {a[m, 4].mean():+.2f} |")


if __name__ == "__main__":
    main()
