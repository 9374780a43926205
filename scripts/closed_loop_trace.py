"""Our perception + IK in closed loop, step by step: how sure r is of the goal it gives while the gripper approaches.

    python scripts/closed_loop_trace.py <regressor .ckpt> [--seed 1000 --episodes 10] [--follow on_time] [--show 1000]
        [--reader future_head|h --threshold T]

Runs push_trivet episodes as ``python -m ego_lightning.rollout perception=ours control=ik sim.follow=...`` does
(``conf/sim/default.yaml``'s settings, the checkpoint's threshold) and records, at every step, r's top my_right box and
its score. Prints each episode's outcome and, over the steps from 20 before the demonstrator's reach to 40 after,
the share that gave a goal (a box at the threshold) and the mean score; ``--show SEED`` prints that episode every 10
steps in trivet-radius units about the trivet's centre (x right, y down the picture): the goal, the gripper, the
demonstrator 30 steps on and the destination. ``--reader h`` reads r's maps with h even when the checkpoint has a
future head (then give h's own ``--threshold``: the checkpoint's is the head's).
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
from ego_lightning.sim.policies import FuturePerception, IKControl


class TracedPerception(FuturePerception):
    def reset(self, scene) -> None:
        super().reset(scene)
        self.log: list[dict] = []

    def predict(self, obs):
        out = super().predict(obs)
        scene, lay = obs.scene, obs.scene.layout
        trivet = lay.objects[0]
        pos, _ = scene.object_pose(trivet)
        c, e = scene.camera.project(np.array([[pos[0], pos[1], TABLE.top_z], [pos[0], pos[1] + trivet.radius,
                                                                              TABLE.top_z]]))
        dest = scene.camera.project(np.array([[lay.dest[0], lay.dest[1], TABLE.top_z]]))[0]
        shown = [s for s in self.shown if s["hand"] == "my_right"]
        self.log.append({"t": obs.t, "start": int(lay.start), "goal": out.get("right"),
                         "score": shown[0]["score"] if shown else 0.0, "trivet": c, "radius": np.linalg.norm(e - c),
                         "grip": obs.gripper_px["right"], "demo": scene.demo_px(obs.t + 30)["right"], "dest": dest})
        return out


def _rel(p, e) -> str:
    """``p`` (1280x720 px) in trivet radii about the trivet's centre at that step."""
    if p is None:
        return "-"
    x, y = (np.asarray(p) - e["trivet"]) / e["radius"]
    return f"({x:+.2f}, {y:+.2f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("ckpt")
    ap.add_argument("--seed", type=int, default=1000, help="the first episode seed (as rollout's seed=)")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--follow", default="on_time")
    ap.add_argument("--show", type=int, default=None)
    ap.add_argument("--reader", choices=("future_head", "h"), default="future_head")
    ap.add_argument("--threshold", type=float, default=None)
    ap.add_argument("--rod", type=float, default=None,
                    help="the push rods' radius (m; 0.025 in the product): a study of a wider pusher")
    args = ap.parse_args()
    if args.rod is not None:
        import ego_lightning.sim.scene as scene_mod

        scene_mod.ROD_RADIUS = args.rod  # read by sample_layout (the demonstrator's stand-off) and TaskScene's rods
    torch.set_num_threads(1)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="rollout", overrides=[f"sim.follow={args.follow}"])
    s = EpisodeSettings.of(OmegaConf.to_container(cfg.sim, resolve=True))
    predictor = regressor_from(read(args.ckpt, expect_stage="regressor"))
    if args.reader == "h":
        predictor.future_head = None
    perception = TracedPerception(predictor, args.threshold, s.box_offset_px)
    robot = Baxter()
    used, scores, wins = [], [], 0
    for seed in range(args.seed, args.seed + args.episodes):
        r = run_episode(robot, "push_trivet", seed, perception, IKControl(s.ik_plane_height), image_size=s.image_size,
                        delta=s.delta, alpha=s.alpha, follow=s.follow, lead=s.lead)
        wins += int(r.scores["success"])
        print(f"seed {seed}: success {r.scores['success']:.0f}, trivet {r.scores['trivet_progress_cm']:+.1f} cm, "
              f"path {r.hand_path_error_px:.1f} px", flush=True)
        for e in perception.log:
            if e["start"] - 20 <= e["t"] <= e["start"] + 40:
                used.append(e["goal"] is not None)
                scores.append(e["score"])
            if seed == args.show and (e["t"] - e["start"]) % 10 == 0 and -40 <= e["t"] - e["start"] <= 130:
                print(f"  step {e['t'] - e['start']:+4d}: score {e['score']:.2f} goal {_rel(e['goal'], e)} gripper "
                      f"{_rel(e['grip'], e)} demonstrator+30 {_rel(e['demo'], e)} destination {_rel(e['dest'], e)}")
    print(f"{wins}/{args.episodes} pushed; from 20 steps before the reach to 40 after: a goal on "
          f"{np.mean(used):.2f} of the steps, mean score {np.mean(scores):.2f} (threshold {perception.thr:.2f})")


if __name__ == "__main__":
    main()
