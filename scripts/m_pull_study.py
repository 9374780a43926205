"""Oracle + Our control at a given ``sim.control_pull``: success, progress, path error and where the right gripper's
tip is above the table while it acts (m's free height; the demonstrator works at ``sim.scene.DEMO_HEIGHT``).

    python scripts/m_pull_study.py <manipulation .ckpt | ik> [--task clear_table] [--episodes 20] [--pull 0 0.1]

Each ``--pull`` runs the same episodes (seeds 1000 on, ``conf/sim/default.yaml``'s settings otherwise) through
:func:`ego_lightning.sim.evaluate.evaluate`, as ``python -m ego_lightning.rollout perception=oracle control=ours
control_ckpt=... sim.control_pull=...`` does, and prints one line; ``ik`` instead of a checkpoint gives the IK
reference's line.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from ego_lightning.checkpoints import manipulation_from, read
from ego_lightning.config import CONF_DIR
from ego_lightning.sim.baxter import TABLE
from ego_lightning.sim.evaluate import EpisodeSettings, evaluate, make_combination


class TipHeight:
    """Wraps a control; records the right gripper tip's height above the table top at each step it acts."""

    def __init__(self, inner):
        self.inner, self.name, self.z = inner, inner.name, []

    def reset(self, scene) -> None:
        self.scene = scene
        self.inner.reset(scene)

    def act(self, arm, z_t, y_t, y_future, t=None):
        lay = self.scene.layout
        if arm == "right" and lay.start <= t <= lay.end:
            self.z.append(float(self.scene.robot.gripper_position(arm)[2] - TABLE.top_z))
        return self.inner.act(arm, z_t, y_t, y_future, t=t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("ckpt")
    ap.add_argument("--task", default="clear_table")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--pull", type=float, nargs="+", default=[0.0, 0.1])
    args = ap.parse_args()
    torch.set_num_threads(1)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="rollout")
    base = OmegaConf.to_container(cfg.sim, resolve=True)
    policy = None if args.ckpt == "ik" else manipulation_from(read(args.ckpt, expect_stage="manipulation"))
    key = "cleared_fraction" if args.task == "clear_table" else "trivet_progress_cm"
    for pull in ([None] if policy is None else args.pull):
        s = EpisodeSettings.of({**base, "control_pull": pull or 0.0})
        perception, control = make_combination("oracle", "ik" if policy is None else "ours", s, policy=policy)
        rec = TipHeight(control)
        # robot=None: a fresh simulator per setting, as each rollout command has, so the same numbers as it gives
        summary, _, _ = evaluate(perception, rec, [args.task], args.episodes, args.seed, settings=s,
                                 camera=policy.camera if policy is not None else None)
        m = {k.split("/", 1)[1]: v["mean"] for k, v in summary.items()}
        z = np.array(rec.z)
        name = "IK" if policy is None else f"pull {pull}"
        print(f"{args.task}, {name}: {m['success_rate'] * args.episodes:.0f}/{args.episodes}, progress {m[key]:.3f}, "
              f"path {m['hand_path_error_px']:.1f} px, right tip above the table: median {np.median(z):.3f} m "
              f"(IQR {np.percentile(z, 25):.3f}-{np.percentile(z, 75):.3f})", flush=True)

if __name__ == "__main__":
    main()
