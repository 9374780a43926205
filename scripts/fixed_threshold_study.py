"""The K sweep's regressor rows re-scored at one score threshold shared by every run (the authors' code kept
future detections at score >= 0.65), from the runs' own ``predictions/test.jsonl``.

SPEC §5 picks each run's threshold on its validation clips, so each run's distances count the (frame, class) pairs
its own threshold admits, and two runs of one seed differ in which hands they answer for as well as in how well.
One threshold for all makes K=1, K=5 and K=10 answer for hands at the same confidence. The predictions keep every
box at or above the run's own threshold, so any threshold at or above every run's can be scored from them; a lower
one is refused.

    python scripts/fixed_threshold_study.py outputs/tables_400_5 0.5 0.65
    python scripts/fixed_threshold_study.py outputs/tables_w26 0.65 --first-frame 9

``--first-frame N`` scores only the windows whose newest frame is N or later: runs whose K had their own windows
(before ``data.first_frame``) re-scored on the target frames that K=10 can see.

reads ``tables.json`` of a ``python -m ego_lightning.tables`` output folder and prints, per threshold, F / dist all /
dist right per seed and K, the no-motion reference at the same threshold, and K=10 − K=1 paired by seed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ego_lightning.data.videos import InteractionVideos
from ego_lightning.evaluation.metrics import apply_threshold, evaluate
from ego_lightning.evaluation.predictions import read_predictions, records_from_lines

ROWS = {1: "Deep regressor K=1", 5: "Deep regressor K=5", 10: "Deep regressor K=10"}
KEYS = ("f_measure", "dist_all", "dist_right")


def _videos_of(res: dict) -> Path:
    cache = Path(res["upstream"]["feature_cache"]["dir"])
    return Path(json.loads((cache / "FEATURES.json").read_text())["data_root"])


def score_run(results_path: Path, thresholds: list[float], first_frame: int = 0) -> dict:
    """``{(key, threshold): {metric: mean}}`` for key in method / no_motion, on the windows whose newest frame is
    ``first_frame`` or later."""
    res = json.loads(results_path.read_text())
    own = {"method": res["extra"]["score_threshold"], "no_motion": res["extra"]["no_motion_score_threshold"]}
    low = [t for t in thresholds if t < own["method"] - 1e-6]
    if low:
        raise SystemExit(f"{results_path}: its predictions keep boxes scored {own['method']:.2f} or more, so "
                         f"{low} cannot be scored")
    videos = InteractionVideos(_videos_of(res))
    boxes: dict[str, dict] = {}

    def gt(clip: str, frame: int) -> list:
        if clip not in boxes:
            boxes[clip] = videos.boxes(clip)
        return boxes[clip].get(frame, [])

    lines = [line for line in read_predictions(results_path.parent / "predictions" / "test.jsonl")
             if int(line["frame"]) >= first_frame]
    out = {}
    for key in ("method", "no_motion"):
        recs = records_from_lines(lines, gt, key)
        for t in thresholds:
            if t < own[key] - 1e-6:  # the no-motion reference's own threshold may be higher: not scored there
                continue
            m = evaluate(apply_threshold(recs, t))["metrics"]
            out[(key, t)] = {k: float(m[k]["mean"]) for k in KEYS}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("tables_dir", type=Path, help="a `python -m ego_lightning.tables` output folder (its tables.json)")
    p.add_argument("thresholds", type=float, nargs="+")
    p.add_argument("--first-frame", type=int, default=0, help="score only windows whose newest frame is this or later")
    a = p.parse_args(argv)
    rows = json.loads((a.tables_dir / "tables.json").read_text())["rows"]
    scores: dict[tuple[int, int], dict] = {}
    for k, name in ROWS.items():
        if name not in rows:
            continue
        for seed, path in zip(rows[name]["seeds"], rows[name]["runs"], strict=True):
            scores[(k, seed)] = score_run(Path(path), a.thresholds, a.first_frame)
    ks = sorted({k for k, _ in scores})
    seeds = sorted({s for k, s in scores if k == ks[-1]} & {s for k, s in scores if k == ks[0]})
    fmt = lambda d: " / ".join(f"{d[m]:.2f}" for m in KEYS)  # noqa: E731
    for t in a.thresholds:
        print(f"\n## threshold {t:.2f} for every run (F / dist all / dist right)\n")
        print("| seed | " + " | ".join(f"K={k}" for k in ks) + " | no motion (K=10's frames) |")
        print("|---" * (len(ks) + 2) + "|")
        for s in seeds:
            nm = scores[(ks[-1], s)].get(("no_motion", t))
            print(f"| {s} | " + " | ".join(fmt(scores[(k, s)][("method", t)]) for k in ks)
                  + f" | {fmt(nm) if nm else 'under its own threshold'} |")
        means = {k: {m: np.mean([scores[(k, s)][("method", t)][m] for s in seeds]) for m in KEYS} for k in ks}
        print("| mean | " + " | ".join(fmt(means[k]) for k in ks) + " | |")
        if ks[0] != ks[-1]:
            hi, lo = ks[-1], ks[0]
            print(f"\nK={hi} − K={lo}, paired by seed (positive: K={hi} better) [seeds better]:")
            for m in KEYS:
                sign = 1.0 if m == "f_measure" else -1.0
                d = np.array([sign * (scores[(hi, s)][("method", t)][m] - scores[(lo, s)][("method", t)][m])
                              for s in seeds])
                rel = "" if m == "f_measure" else f", {100 * (1 - means[hi][m] / means[lo][m]):.1f} % on the means"
                print(f"- {m}: {d.mean():+.2f} ± {d.std(ddof=1) if len(d) > 1 else 0:.2f} [{int((d > 0).sum())}/"
                      f"{len(d)}] ({' '.join(f'{v:+.2f}' for v in d)}){rel}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
