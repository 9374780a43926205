"""How precise must a future hand location be to push the trivet? Oracle + IK with the oracle's target spoilt.

    python scripts/oracle_tolerance_study.py [--seed 1000 --episodes 20] [--follow on_time]
        [--offset-cm 0 2 4 8] [--noise-px 0 40 80] [--shrink 1.0 0.7 0.5] [--late 0 15]

Runs push_trivet episodes as ``python -m ego_lightning.rollout perception=oracle control=ik`` does
(``conf/sim/default.yaml``'s settings) with the demonstrator's future location changed in one of four ways, one at a
time, the others at their neutral value:
- ``--offset-cm``: a constant offset on the table, per episode, of that length in a seeded random direction
  (projected into the picture at the demonstrator's point; a wrong-side reach);
- ``--noise-px``: fresh Gaussian noise of that standard deviation (1280x720 px) on every step's target (r's jitter);
- ``--shrink``: the predicted motion scaled towards the gripper's present position, target = gripper + s (oracle −
  gripper) (an L2 regressor's conservative move);
- ``--late``: the oracle of t + Δ − L frames instead of t + Δ (a future that lags).
Prints each setting's successes, trivet progress and path error; the real learned perception's path error is
100-135 px (docs/figures.md, "Off the schedule").
"""

from __future__ import annotations

import argparse

import numpy as np
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from ego_lightning.config import CONF_DIR
from ego_lightning.sim.baxter import Baxter
from ego_lightning.sim.evaluate import EpisodeSettings, evaluate
from ego_lightning.sim.policies import IKControl, OraclePerception
from ego_lightning.sim.scene import table_point


class SpoiltOracle(OraclePerception):
    def __init__(self, delta: int, offset_cm: float = 0.0, noise_px: float = 0.0, shrink: float = 1.0,
                 late: int = 0, seed: int = 0):
        super().__init__(delta)
        self.offset_cm, self.noise_px, self.shrink, self.late = offset_cm, noise_px, shrink, int(late)
        self.rng = np.random.default_rng(seed)

    def reset(self, scene) -> None:
        super().reset(scene)
        a = self.rng.uniform(0, 2 * np.pi)
        self.dir = np.array([np.cos(a), np.sin(a)])

    def predict(self, obs):
        out = {}
        for arm, y in self.scene.demo_px(obs.t + self.delta - self.late).items():
            y = np.asarray(y, dtype=np.float64)
            if self.offset_cm:
                # the demonstrator's point on the table, moved offset_cm along self.dir, projected back
                p = table_point(self.scene.camera, y, 0.0)
                q = p.copy()
                q[:2] += self.dir * self.offset_cm / 100.0
                y = self.scene.camera.project(np.array([q]))[0]
            if self.shrink != 1.0:
                g = obs.gripper_px[arm]
                y = g + self.shrink * (y - g)
            if self.noise_px:
                y = y + self.rng.normal(0, self.noise_px, 2)
            out[arm] = y
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--follow", default="on_time")
    ap.add_argument("--offset-cm", type=float, nargs="*", default=[])
    ap.add_argument("--noise-px", type=float, nargs="*", default=[])
    ap.add_argument("--shrink", type=float, nargs="*", default=[])
    ap.add_argument("--late", type=int, nargs="*", default=[])
    ap.add_argument("--rod", type=float, default=None,
                    help="the push rods' radius (m; 0.025 in the product): a study of a wider pusher")
    args = ap.parse_args()
    if args.rod is not None:
        import ego_lightning.sim.scene as scene_mod

        scene_mod.ROD_RADIUS = args.rod  # read by sample_layout (the demonstrator's stand-off) and TaskScene's rods
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="rollout", overrides=[f"sim.follow={args.follow}"])
    s = EpisodeSettings.of(OmegaConf.to_container(cfg.sim, resolve=True))
    robot = Baxter()
    settings = ([{}] + [{"offset_cm": v} for v in args.offset_cm] + [{"noise_px": v} for v in args.noise_px]
                + [{"shrink": v} for v in args.shrink] + [{"late": v} for v in args.late])
    for kw in settings:
        perception = SpoiltOracle(s.delta, seed=args.seed, **kw)
        _, records, _ = evaluate(perception, IKControl(s.ik_plane_height), ["push_trivet"], args.episodes, args.seed,
                                 s, robot=robot)
        wins = int(sum(r["success"] for r in records))
        print(f"{kw or 'the oracle'}: {wins}/{args.episodes} pushed, trivet "
              f"{np.mean([r['trivet_progress_cm'] for r in records]):+.1f} cm, path "
              f"{np.mean([r['hand_path_error_px'] for r in records]):.1f} px", flush=True)

if __name__ == "__main__":
    main()
