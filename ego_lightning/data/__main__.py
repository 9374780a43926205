"""``python -m ego_lightning.data generate|stats|show`` — see ``--help``."""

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
