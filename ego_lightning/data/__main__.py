"""``python -m ego_lightning.data generate|stats|show|index`` — see ``--help``."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from ego_lightning.data.errors import DataFormatError

KIND_CHOICES = ("egohands", "videos", "robot_logs", "robot_frames")
LAYOUT_OF = {"robot_frames": "egohands"}  # the labelled robot-camera frames are written in the EgoHands layout


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m ego_lightning.data", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("generate", help="write the synthetic world in the real formats")
    g.add_argument("--kind", choices=KIND_CHOICES + ("all",), default="all")
    g.add_argument("--scale", default="default", help="tiny | default | paper")
    g.add_argument("--seed", type=int, default=0, help="the data seed")
    g.add_argument("--out", type=Path, required=True)
    g.add_argument("--clip-format", choices=("mp4", "frames"), default="mp4",
                   help="interaction clips as mp4 or frame folders")
    s = sub.add_parser("stats", help="JSON summary of a folder in one of the formats")
    s.add_argument("--kind", choices=KIND_CHOICES, required=True)
    s.add_argument("--root", type=Path, required=True)
    s.add_argument("--k", type=int, default=10, help="videos: K, to list clips shorter than K+delta")
    s.add_argument("--delta", type=int, default=30)
    v = sub.add_parser("show", help="contact sheet with the boxes drawn in the paper's colours")
    v.add_argument("--kind", choices=KIND_CHOICES, required=True)
    v.add_argument("--root", type=Path, required=True)
    v.add_argument("--out", type=Path, required=True)
    v.add_argument("-n", type=int, default=16, help="tiles")
    v.add_argument("--seed", type=int, default=0)
    x = sub.add_parser("index", help="write index.csv (SPEC §2.2) for a folder of your own clips under ROOT/clips/")
    x.add_argument("--root", type=Path, required=True)
    x.add_argument("--task-from", default=None, help="a regex on each file name: its first group (or the match) "
                                                     "is the task")
    x.add_argument("--task", default=None, help="one task for every clip")
    x.add_argument("--fps", type=float, default=30.0, help="the frame folders' rate (videos give their own)")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")

    from ego_lightning.data import inspect, synthetic

    try:
        if a.cmd == "generate":
            t0 = time.perf_counter()
            kwargs = {"clip_format": a.clip_format} if a.kind in ("videos",) else {}
            if a.kind == "all":
                for k in KIND_CHOICES:
                    synthetic.generate(k, a.scale, a.seed, a.out,
                                       **({"clip_format": a.clip_format} if k == "videos" else {}))
            else:
                synthetic.generate(a.kind, a.scale, a.seed, a.out, **kwargs)
            print(f"wrote {a.kind} (scale {a.scale}, seed {a.seed}) to {a.out} in {time.perf_counter() - t0:.1f} s")
        elif a.cmd == "index":
            from ego_lightning.data.formats.videos import scan_clips, write_index

            clips = scan_clips(a.root, a.task_from, a.task, a.fps)
            write_index(a.root, clips)
            tasks = {t: sum(c.task == t for c in clips) for t in sorted({c.task for c in clips})}
            print(f"wrote {a.root / 'index.csv'}: {len(clips)} clips, {sum(c.num_frames for c in clips)} frames, "
                  f"tasks {tasks}")
        elif a.cmd == "stats":
            fn = inspect.STATS[LAYOUT_OF.get(a.kind, a.kind)]
            out = fn(a.root, a.k, a.delta) if a.kind == "videos" else fn(a.root)
            print(json.dumps(out, indent=2))
        else:
            print(inspect.show(LAYOUT_OF.get(a.kind, a.kind), a.root, a.out, a.n, a.seed))
    except (DataFormatError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
