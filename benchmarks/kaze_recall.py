"""Recall and precision of the KAZE object finder against the world's object boxes, per kind and working size.

``python benchmarks/kaze_recall.py --root <videos folder> --clips 30 10 --every 10 --upscale 1 2``

Fits :class:`ego_lightning.models.kaze.KazeObjectFinder` on every ``--every``-th frame of the first ``--clips[0]``
clips of ``index.csv`` (their ``objects/*.csv`` boxes) and evaluates it on every ``--every``-th frame of the next
``--clips[1]`` clips, image only. A found object is correct if its centre lies inside a not yet matched true box of
its kind (greedily, most votes first); recall = matched true boxes / true boxes, precision = correct / found. The
expensive part (KAZE and matching) runs once per size; the clustering is redone for each ``--min-matches``.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
import torch

from ego_lightning.data.formats.videos import InteractionVideos, read_objects
from ego_lightning.models.kaze import KazeObjectFinder

DEFAULT_ROOT = "data/synthetic/videos-world-2.2-f2-default-seed0-5a3373bf/videos"


def frames_of(videos: InteractionVideos, clip_ids, every: int):
    """``(rgb, objects)`` of every ``every``-th frame of the clips (objects: ``read_objects`` rows)."""
    for cid in clip_ids:
        objs = read_objects(videos.root / "objects" / f"{cid}.csv")
        frames = videos.frames(cid)
        for t in range(0, len(frames), every):
            yield frames[t], objs.get(t, [])
        frames.release()


def score(found: list[dict], truth: list[dict], kinds) -> dict[str, np.ndarray]:
    """Per kind: ``[true boxes, matched true boxes, found, correct found]``."""
    out = {k: np.zeros(4, np.int64) for k in kinds}
    for k in kinds:
        boxes = [o["box"] for o in truth if o["kind"] == k]
        mine = sorted((f for f in found if f["kind"] == k), key=lambda f: -f["matches"])
        used = [False] * len(boxes)
        correct = 0
        for f in mine:
            x, y = f["centre"]
            for j, b in enumerate(boxes):
                if not used[j] and b[0] <= x <= b[2] and b[1] <= y <= b[3]:
                    used[j] = True
                    correct += 1
                    break
        out[k] += [len(boxes), sum(used), len(mine), correct]
    return out


def extra_args(args) -> dict:
    return {k: getattr(args, k) for k in ("octaves", "max_exemplars", "max_background") if getattr(args, k) is not None}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=DEFAULT_ROOT, help="interaction-video folder (index.csv, clips/, objects/)")
    ap.add_argument("--clips", type=int, nargs=2, default=(30, 10), metavar=("FIT", "EVAL"),
                    help="clips to fit on, then clips to evaluate on (default 30 10)")
    ap.add_argument("--every", type=int, default=10, help="every n-th frame of a clip (default 10)")
    ap.add_argument("--upscale", type=float, nargs="+", default=(1.0, 2.0), help="working sizes (default 1 2)")
    ap.add_argument("--threshold", type=float, default=1e-4, help="KAZE detector threshold (default 1e-4)")
    ap.add_argument("--ratio", type=float, default=0.8, help="class-aware ratio test (default 0.8)")
    ap.add_argument("--min-matches", type=int, nargs="+", default=(3, 4, 6), help="vote thresholds (default 3 4 6)")
    ap.add_argument("--octaves", type=int, default=None, help="KAZE octaves (default: the finder's)")
    ap.add_argument("--max-exemplars", type=int, default=None, help="exemplars kept per kind (default: the finder's)")
    ap.add_argument("--max-background", type=int, default=None, help="background exemplars (default: the finder's)")
    ap.add_argument("--no-scale-votes", action="store_true", help="vote offsets in pixels, not keypoint sizes")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    torch.set_num_threads(1)  # per-core figures
    videos = InteractionVideos(args.root)
    ids = sorted(videos.clips)
    fit_ids, eval_ids = ids[: args.clips[0]], ids[args.clips[0]: args.clips[0] + args.clips[1]]
    size = next(frames_of(videos, ids[:1], 10**9))[0].shape
    print(f"root {args.root}: {len(fit_ids)} fit clips, {len(eval_ids)} eval clips, every {args.every}th frame, "
          f"frames {size[1]}x{size[0]}, threshold {args.threshold}, ratio {args.ratio}, "
          f"scale_votes {not args.no_scale_votes}; finder defaults but {extra_args(args) or 'none'}")
    for up in args.upscale:
        extra = extra_args(args)
        finder = KazeObjectFinder(upscale=up, threshold=args.threshold, ratio=args.ratio,
                                  scale_votes=not args.no_scale_votes, **extra)
        t0 = time.perf_counter()
        finder.fit(frames_of(videos, fit_ids, args.every))
        fit_s = time.perf_counter() - t0
        per_label = np.bincount(finder.labels + 1, minlength=len(finder.kinds) + 1)
        bank = ", ".join(f"{k} {n}" for k, n in zip(["background", *finder.kinds], per_label))
        votes, truths, secs, kaze_secs = [], [], [], []
        for rgb, objs in frames_of(videos, eval_ids, args.every):
            t = time.perf_counter()
            finder.features(rgb)
            kaze_secs.append(time.perf_counter() - t)
            t = time.perf_counter()
            votes.append(finder.votes(rgb))  # KAZE again, then matching and voting
            secs.append(time.perf_counter() - t)
            truths.append(objs)
        kinds = sorted(finder.kinds)
        print(f"\n## upscale {up:g} (working size {round(size[1] * up)}x{round(size[0] * up)}): fit {fit_s:.0f} s; "
              f"exemplars: {bank}; {len(secs)} eval frames, median ms/frame: KAZE {1000 * np.median(kaze_secs):.0f}, "
              f"KAZE + matching + voting {1000 * np.median(secs):.0f}")
        print("| min_matches | kind | true | recall | found | precision | cluster ms/frame |")
        print("|---|---|---|---|---|---|---|")
        for need in args.min_matches:
            tot = {k: np.zeros(4, np.int64) for k in kinds}
            t = time.perf_counter()
            founds = [finder.cluster(v, need) for v in votes]
            cl_ms = 1000 * (time.perf_counter() - t) / max(1, len(votes))
            for found, truth in zip(founds, truths):
                for k, s in score(found, truth, kinds).items():
                    tot[k] += s
            tot["all"] = sum(tot.values())
            for k, (n_true, hit, n_found, ok) in tot.items():
                rec = hit / n_true if n_true else float("nan")
                prec = ok / n_found if n_found else float("nan")
                print(f"| {need} | {k} | {n_true} | {rec:.2f} | {n_found} | {prec:.2f} | {cl_ms:.1f} |")


if __name__ == "__main__":
    main()
