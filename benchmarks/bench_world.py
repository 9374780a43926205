"""Throughput of the synthetic world on one core: ``python benchmarks/bench_world.py``.

Prints rendered frames/s (``Episode.frame``) at 128x72, 256x144 and 1280x720 and the annotation-only
rate (``Episode.annotation``, no drawing), averaged over an interaction clip and an EgoHands-like video.
"""

from __future__ import annotations

import argparse
import time

import cv2

from ego_lightning.world import make_egohands_video, make_interaction_clip


def _rate(episodes, fn, frames: int) -> float:
    n = 0
    start = time.perf_counter()
    for ep in episodes:
        for t in range(min(frames, ep.num_frames)):
            fn(ep, t)
            n += 1
    return n / (time.perf_counter() - start)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=150, help="frames per episode (default 150)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    for size in ((128, 72), (256, 144), (1280, 720)):
        eps = [make_interaction_clip(0, "push_trivet", 300, size), make_interaction_clip(1, "clear_table", 300, size),
               make_egohands_video(0, "PUZZLE", "OFFICE", 300, size)]
        for ep in eps:
            ep.frame(0)  # warm the background cache
        frames = args.frames if size[0] <= 256 else max(30, args.frames // 5)
        fps = _rate(eps, lambda ep, t: ep.frame(t), frames)
        print(f"frame()       {size[0]:5d}x{size[1]:<4d} {fps:8.1f} frames/s")
    size = (256, 144)
    eps = [make_interaction_clip(0, "push_trivet", 300, size), make_egohands_video(0, "PUZZLE", "OFFICE", 300, size)]
    aps = _rate(eps, lambda ep, t: ep.annotation(t), args.frames)
    print(f"annotation()  {size[0]:5d}x{size[1]:<4d} {aps:8.1f} frames/s (no drawing)")


if __name__ == "__main__":
    main()
