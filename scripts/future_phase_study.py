"""How sure r is of my right hand's future, phase by phase, on the human interaction clips that script the robot's
episodes (its own domain: no robot, no simulator).

For each frame t of the clips of episode seeds ``--seed`` … (``script_clip``, the episodes' lengths), r's top
``my_right`` box for t+Δ (any score) is grouped by my right hand's phase at t+Δ (rest before the cue, reach, push,
return, and so on, the world's own script), and reported as the share of frames whose box reaches r's threshold, the
median score, and the centre error of the top box against the drawn hand at t+Δ (1280x720 px), beside the no-motion
reference (the box detected at t, its error to t+Δ). The closed loop moves the arm only on frames whose box reaches
the threshold, so a phase r is unsure of is one the robot does not act in.

    python scripts/future_phase_study.py outputs/stages/regressor/<key>/checkpoints/<best>.ckpt --episodes 10
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from ego_lightning.checkpoints import read, regressor_from
from ego_lightning.classes import REFERENCE_SIZE
from ego_lightning.sim.scene import script_clip

REF = np.array(REFERENCE_SIZE, dtype=np.float64)


def _centre(box, size) -> np.ndarray:
    b = np.asarray(box, dtype=np.float64)
    return np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2]) * REF / np.asarray(size, dtype=np.float64)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("ckpt")
    p.add_argument("--task", default="push_trivet")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--frames", type=int, default=300, help="the episode length the clip scripts (sim.frames)")
    p.add_argument("--split-step", action="store_true", help="each phase apart for clips whose partner steps along "
                   "the table and clips whose partner stays")
    a = p.parse_args(argv)
    predictor = regressor_from(read(a.ckpt, expect_stage="regressor"))
    thr, delta = float(predictor.score_threshold), int(predictor.delta)
    size = tuple(int(v) for v in predictor.hand_net.image_size)
    rows: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for i in range(a.episodes):
        clip = script_clip(a.task, a.seed + i, a.frames, size)
        frames = [clip.frame(t) for t in range(clip.num_frames)]
        # whether the partner stepped along the table after the cue (push_trivet; SPEC §3): their x then moves
        xs = [f.context["partner"]["x"] for f in frames if f.context.get("partner")]
        stepped = bool(xs) and float(np.ptp(xs[len(xs) // 2:])) > 0.05 * size[0]
        predictor.reset()
        for t in range(clip.num_frames - delta):
            fut = predictor.step_top(frames[t].image)
            if fut is None:
                continue
            now = predictor.current_top().get("my_right")
            later = frames[t + delta]
            truth = later.boxes(size).get("my_right")
            phase = later.context.get("phase") or "none"
            if a.split_step:
                phase += ", partner steps" if stepped else ", partner stays"
            top = fut.get("my_right")
            r = rows[phase]
            r["n"].append(1)
            r["score"].append(top[1] if top else 0.0)
            if truth is not None and top is not None:
                r["err"].append(float(np.linalg.norm(_centre(top[0], size) - _centre(truth, size))))
            if truth is not None and now is not None:
                r["nm"].append(float(np.linalg.norm(_centre(now[0], size) - _centre(truth, size))))
    print(f"r's top my_right box for t+{delta} by my right hand's phase at t+{delta} ({a.task}, clips of episode seeds "
          f"{a.seed}-{a.seed + a.episodes - 1}, threshold {thr:.2f})\n")
    print("| phase at t+Δ | frames | share ≥ threshold | median score | top box error px | no motion px |")
    print("|---|---|---|---|---|---|")
    for phase, r in sorted(rows.items(), key=lambda kv: -len(kv[1]["n"])):
        s = np.array(r["score"])
        med = lambda v: f"{np.median(v):.1f}" if v else "–"  # noqa: E731
        print(f"| {phase} | {len(s)} | {(s >= thr).mean():.2f} | {np.median(s):.2f} | {med(r['err'])} "
              f"| {med(r['nm'])} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
