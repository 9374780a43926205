"""The K comparison of regressor runs given by path, paired by seed: the per-seed table (test F, dist all, dist right
of each K and of no motion), K=10 − K=1 per seed with the mean and spread over seeds, and the issue's checks.

For runs outside what ``python -m ego_lightning.tables`` composes (e.g. ``hand_net_ckpt=`` runs on another hand
network); each run's seed and K come from its ``results.json``.

    python scripts/k_paired_table.py outputs/runs/k10/<run> outputs/runs/k1/<run> ...
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

KEYS = ("f_measure", "dist_all", "dist_right")


def load(path: Path) -> dict:
    res = json.loads((path / "results.json" if path.is_dir() else path).read_text())
    if res.get("stage") != "regressor":
        raise SystemExit(f"{path}: a {res.get('stage')!r} run, not a regressor's")
    m = {k: res["metrics"][k]["mean"] for k in KEYS}
    nm = {k: res["references"]["no_motion"]["metrics"][k]["mean"] for k in KEYS}
    return {"seed": int(res["seed"]), "k": int(res["config"]["data"]["k"]), "m": m, "no_motion": nm,
            "hand_net": (res.get("upstream") or {}).get("hand_net", {}).get("ckpt"), "path": str(path)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    args = ap.parse_args()
    runs = [load(p) for p in args.runs]
    by = {(r["seed"], r["k"]): r for r in runs}
    seeds = sorted({r["seed"] for r in runs})
    ks = sorted({r["k"] for r in runs})
    print("| seed | run | test F | dist all | dist right |\n|---|---|---|---|---|")
    for s in seeds:
        for k in ks:
            if (s, k) in by:
                m = by[(s, k)]["m"]
                print(f"| {s} | K={k} | {m['f_measure']:.2f} | {m['dist_all']:.2f} | {m['dist_right']:.2f} |")
        r = by.get((s, 10)) or by.get((s, max(ks)))
        nm = r["no_motion"]
        print(f"| {s} | no motion (K={r['k']}'s run) | {nm['f_measure']:.2f} | {nm['dist_all']:.2f} | "
              f"{nm['dist_right']:.2f} |")
    pairs = [s for s in seeds if (s, 10) in by and (s, 1) in by]
    if pairs:
        print("\nK=10 − K=1 per seed (F: points, higher is better; distances: % of K=1's, lower is better):")
        d = {k: [] for k in KEYS}
        for s in pairs:
            a, b = by[(s, 10)]["m"], by[(s, 1)]["m"]
            d["f_measure"].append(a["f_measure"] - b["f_measure"])
            for k in KEYS[1:]:
                d[k].append(100.0 * (a[k] - b[k]) / b[k])
            print(f"  seed {s}: F {d['f_measure'][-1]:+.2f}, dist all {d['dist_all'][-1]:+.1f} %, "
                  f"dist right {d['dist_right'][-1]:+.1f} %")
        for k in KEYS:
            v = np.asarray(d[k])
            unit = "" if k == "f_measure" else " %"
            better = int((v > 0).sum() if k == "f_measure" else (v < 0).sum())
            print(f"  {k}: mean {v.mean():+.2f}{unit}, std {v.std(ddof=1) if len(v) > 1 else 0:.2f}{unit} "
                  f"[K=10 better on {better} of {len(v)} seeds]")
        mean = {kk: {k: np.mean([by[(s, kk)]["m"][k] for s in pairs]) for k in KEYS} for kk in (1, 10)}
        print(f"  on the means over seeds: F {mean[10]['f_measure'] - mean[1]['f_measure']:+.2f}, dist all "
              f"{100 * (mean[10]['dist_all'] / mean[1]['dist_all'] - 1):+.1f} %, dist right "
              f"{100 * (mean[10]['dist_right'] / mean[1]['dist_right'] - 1):+.1f} %")
    if all((s, k) in by for s in seeds for k in (1, 5, 10)):
        f = {k: np.mean([by[(s, k)]["m"]["f_measure"] for s in seeds]) for k in (1, 5, 10)}
        print(f"\nmean F over seeds: K=10 {f[10]:.2f}, K=5 {f[5]:.2f}, K=1 {f[1]:.2f} "
              f"(ordered K=10 > K=5 > K=1: {f[10] > f[5] > f[1]})")
    beats = [(r["seed"], r["k"], k) for r in runs for k in KEYS
             if not (r["m"][k] > r["no_motion"][k] if k == "f_measure" else r["m"][k] < r["no_motion"][k])]
    print("\nevery run beats its no-motion reference on all three: " + ("yes" if not beats else f"no: {beats}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
