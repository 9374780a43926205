"""How sure r is of my right hand's future, phase by phase, on the human interaction clips that script the robot's
episodes (its own domain: no robot, no simulator).

For each frame t of the clips of episode seeds ``--seed`` … (``script_clip``, the episodes' lengths), r's top
``my_right`` box for t+Δ (any score) is grouped by my right hand's phase at t+Δ (rest before the cue, reach, push,
return, and so on, the world's own script), and reported as the share of frames whose box reaches r's threshold, the
median score, and the centre error of the top box against the drawn hand at t+Δ (1280x720 px), beside the no-motion
reference (the box detected at t, its error to t+Δ), and h on the true map of t+Δ (the box detected in frame t+Δ
itself: how well r's training target shows the hand). The closed loop moves the arm only on frames whose box reaches
the threshold, so a phase r is unsure of is one the robot does not act in.

    python scripts/future_phase_study.py outputs/stages/regressor/<key>/checkpoints/<best>.ckpt --episodes 10
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from ego_lightning.checkpoints import read, regressor_from
from ego_lightning.evaluation.metrics import centre_px
from ego_lightning.sim.scene import script_clip


def _clips(a, size):
    if a.split == "episodes":
        for i in range(a.episodes):
            yield script_clip(a.task, a.seed + i, a.frames, size)
        return
    import json
    from pathlib import Path

    from ego_lightning.data.synthetic import clip_specs
    from ego_lightning.data.videos import split_clips
    from ego_lightning.world import make_interaction_clip

    run = json.loads((Path(a.ckpt).resolve().parent.parent / "results.json").read_text())["config"]
    d = run["data"]
    specs = clip_specs(run["scale"], int(run.get("data_seed") or 0))
    ids = set(split_clips([c for c, *_ in specs], int(d["n_test"]), int(d["n_val"]), int(d["split_seed"]))[a.split])
    chosen = [(c, n, s) for c, task, n, s in specs if c in ids and task == a.task][: a.episodes]
    for _, n, seed in chosen:
        yield make_interaction_clip(seed, a.task, n, size)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("ckpt")
    p.add_argument("--task", default="push_trivet")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--frames", type=int, default=300, help="the episode length the clip scripts (sim.frames)")
    p.add_argument("--split", choices=("episodes", "train", "test"), default="episodes",
                   help="episodes: the clips that script the episodes of seeds --seed…; train / test: the first "
                        "--episodes clips of --task of that split of the interaction clips of the checkpoint's run "
                        "(its results.json: scale, data seed, split), drawn again from their seeds")
    p.add_argument("--split-step", action="store_true", help="each phase apart for clips whose partner steps along "
                   "the table and clips whose partner stays")
    a = p.parse_args(argv)
    predictor = regressor_from(read(a.ckpt, expect_stage="regressor"))
    thr, delta = float(predictor.score_threshold), int(predictor.delta)
    size = tuple(int(v) for v in predictor.hand_net.image_size)
    rows: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for clip in _clips(a, size):
        frames = [clip.frame(t) for t in range(clip.num_frames)]
        # whether the partner stepped along the table after the cue (push_trivet; SPEC §3): their x then moves
        xs = [f.context["partner"]["x"] for f in frames if f.context.get("partner")]
        stepped = bool(xs) and float(np.ptp(xs[len(xs) // 2:])) > 0.05 * size[0]
        predictor.reset()
        futures, nows = {}, {}
        for t in range(clip.num_frames):
            fut = predictor.step_top(frames[t].image)
            nows[t] = predictor.current_top().get("my_right")
            if fut is not None:
                futures[t] = fut.get("my_right")
        for t, top in futures.items():
            if t + delta >= clip.num_frames:
                continue
            later = frames[t + delta]
            truth = later.boxes(size).get("my_right")
            phase = later.context.get("phase") or "none"
            if a.split_step:
                phase += ", partner steps" if stepped else ", partner stays"
            r = rows[phase]
            r["n"].append(1)
            r["score"].append(top[1] if top else 0.0)
            if truth is None:
                continue
            for name, box in (("err", top), ("nm", nows[t]), ("det", nows[t + delta])):
                if box is not None:
                    r[name].append(float(np.linalg.norm(centre_px(box[0], size) - centre_px(truth, size))))
            seen = nows[t + delta]  # h on the true map of t+Δ: what r's target shows of the hand
            r["det_score"].append(seen[1] if seen else 0.0)
    where = (f"clips of episode seeds {a.seed}-{a.seed + a.episodes - 1}" if a.split == "episodes" else
             f"the first {a.episodes} {a.split} clips")
    print(f"r's top my_right box for t+{delta} by my right hand's phase at t+{delta} ({a.task}, {where}, threshold "
          f"{thr:.2f})\n")
    print("| phase at t+Δ | frames | share ≥ threshold | median score | top box error px | no motion px "
          "| h on the true map of t+Δ: median score, error px |")
    print("|---|---|---|---|---|---|---|")
    for phase, r in sorted(rows.items(), key=lambda kv: -len(kv[1]["n"])):
        s = np.array(r["score"])
        med = lambda v: f"{np.median(v):.1f}" if v else "–"  # noqa: E731
        det = f"{np.median(r['det_score']):.2f}, {med(r['det'])}" if r["det_score"] else "–"
        print(f"| {phase} | {len(s)} | {(s >= thr).mean():.2f} | {np.median(s):.2f} | {med(r['err'])} "
              f"| {med(r['nm'])} | {det} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
