"""r's push on the human clips that script the robot's episodes: where its top my_right box goes.

    python scripts/push_window_study.py <regressor .ckpt> [--seed 1000 --episodes 10] [--reader future_head|h]

For each push_trivet episode seed, the interaction clip that scripts its partner (``ego_lightning.sim.scene.
script_clip``: a human clip, no robot) is drawn frame by frame through the predictor. On the windows whose newest
frame t lies from 10 frames before the reach to 30 after it (so t+Δ covers the push), it reports the top my_right
box's centre error against the drawn box at t+Δ (1280x720 px; any score), beside no motion's (the box at t), and the
direction of the predicted move (top box at t+Δ minus the drawn box at t) against the true one, as a cosine, where
the hand moves more than 60 px and the prediction more than 20, and its length along the true one (the least-squares
slope of the predicted move on the true move, where the hand moves more than 60 px: 1 is the full move, under 1 a
move that falls short). ``--reader h`` reads r's maps with h even when the
checkpoint has a future head (docs/figures.md, "A head for r's maps").
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from ego_lightning.checkpoints import read, regressor_from
from ego_lightning.evaluation.metrics import centre_px
from ego_lightning.sim.scene import script_clip
from ego_lightning.world import render_state

SIZE = (256, 144)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("ckpt")
    ap.add_argument("--seed", type=int, default=1000, help="the first episode seed (as rollout's seed=)")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--reader", choices=("future_head", "h"), default="future_head")
    args = ap.parse_args()
    torch.set_num_threads(1)
    pred = regressor_from(read(args.ckpt, expect_stage="regressor"))
    if args.reader == "h":
        pred.future_head = None
    err, still, cos, along = [], [], [], []
    for seed in range(args.seed, args.seed + args.episodes):
        clip = script_clip("push_trivet", seed, 300, SIZE)
        reach = int(clip.info["reach_frame"])
        pred.reset()
        drawn, top = [], {}
        for f in range(min(clip.num_frames, reach + 31 + pred.delta)):
            frame = render_state(clip.state(f), SIZE, seed=f)
            drawn.append(frame.boxes(SIZE))
            out = pred.step_top(frame.image)
            if out and "my_right" in out:
                top[f] = centre_px(out["my_right"][0], SIZE)
        for t in range(reach - 10, reach + 31, 5):
            if t + pred.delta >= len(drawn) or t not in top or "my_right" not in drawn[t] \
                    or "my_right" not in drawn[t + pred.delta]:
                continue
            now, future = centre_px(drawn[t]["my_right"], SIZE), centre_px(drawn[t + pred.delta]["my_right"], SIZE)
            err.append(float(np.linalg.norm(top[t] - future)))
            still.append(float(np.linalg.norm(future - now)))
            d, e = future - now, top[t] - now
            if np.linalg.norm(d) > 60 and np.linalg.norm(e) > 20:
                cos.append(float(d @ e / np.linalg.norm(d) / np.linalg.norm(e)))
            if np.linalg.norm(d) > 60:
                along.append((float(d @ e), float(d @ d)))
    c = np.array(cos)
    reader = "the future head" if pred.future_head is not None else "h"
    print(f"{args.ckpt} read by {reader}, seeds {args.seed}-{args.seed + args.episodes - 1}: "
          f"{len(err)} push windows; top my_right box {np.mean(err):.1f} px from the truth (no motion "
          f"{np.mean(still):.1f}); direction cosine mean {c.mean():.2f}, > 0.7 in {np.mean(c > 0.7):.2f}, "
          f"< 0 in {np.mean(c < 0):.2f} (n={len(c)}); the predicted move's length along the true one "
          f"{sum(a for a, _ in along) / sum(b for _, b in along):.2f} of it (n={len(along)})")


if __name__ == "__main__":
    main()
