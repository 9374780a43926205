"""Is the push in what r sees? The world probe's MLP on the hand network's feature maps (``data.probe --features``:
F_t and its changes over the last K frames, pooled) predicting my right hand 30 frames ahead, scored on held-out clips
phase by phase (my right hand's phase at t+Δ, from the world's script), beside no motion.

If the probe finds the pushing hand on held-out clips, the maps carry the push and r's training misses it; if it does
not, the maps (g's 9×16 cells at the ``cpu`` preset) do not carry what the push needs.

    python scripts/push_probe_study.py data/cache/features/<key> --task push_trivet --history 1 10
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np

from ego_lightning.data.features import FeatureCache
from ego_lightning.data.probe import DELTA, _window_ends, fit_mlp, folder_labels, map_windows, split, windows
from ego_lightning.data.synthetic import clip_specs
from ego_lightning.world import make_interaction_clip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("features", help="a feature cache folder (data/cache/features/<key>) of the default scale's clips")
    p.add_argument("--task", default="push_trivet")
    p.add_argument("--history", type=int, nargs="+", default=[1, 10])
    p.add_argument("--clips", type=int, default=None, help="the first N clips of the task (default: all)")
    p.add_argument("--pool", type=int, default=2, help="average-pool the maps over pool x pool cells (the probe's 2)")
    p.add_argument("--boxes", choices=["hands", "partner", "objects"], default=None,
                   help="probe the annotated boxes' feature set (a), (b) or (c) of data.probe instead of the maps")
    a = p.parse_args(argv)
    cache = FeatureCache(a.features)
    size = tuple(int(v) for v in cache.meta["image_size"])
    clips = [c for c in folder_labels(cache.meta["data_root"], size) if c.task == a.task][: a.clips]
    from ego_lightning.config import load_scale

    specs = {c: (n, s) for c, task, n, s in clip_specs(load_scale("default"), 0)}
    train, test = split(clips)
    print(f"{a.task}: {len(train)} training / {len(test)} held-out clips of {cache.meta['data_root']}; my right hand "
          f"{DELTA} frames ahead, px in 1280x720")
    for k in a.history:
        if a.boxes:
            tr, te, fs = windows(train, k), windows(test, k), a.boxes
        else:
            tr, te, fs = map_windows(train, cache, k, pool=a.pool), map_windows(test, cache, k, pool=a.pool), "map"
        pred = fit_mlp(tr.features[fs], tr.target, tr.clip)(te.features[fs])
        phases = []
        for c in test:
            n, seed = specs[c.clip_id]
            if n != len(c.hands):
                raise SystemExit(f"{c.clip_id}: {len(c.hands)} frames in the folder, {n} in the default scale's spec")
            ep = make_interaction_clip(seed, c.task, n, size)
            phases += [ep.annotation(t + DELTA).context.get("phase") or "none" for t in _window_ends(c, k, DELTA)]
        assert len(phases) == len(te.target)
        err = np.linalg.norm(pred - te.target, axis=1)
        still = np.linalg.norm(te.target, axis=1)
        by: dict[str, list[int]] = defaultdict(list)
        for i, ph in enumerate(phases):
            by[ph].append(i)
        print(f"\nK={k}: | phase at t+Δ | windows | MLP on the {fs}, median px | no motion, median px |")
        print("|---|---|---|---|")
        for ph, idx in sorted(by.items(), key=lambda kv: -len(kv[1])):
            print(f"| {ph} | {len(idx)} | {np.median(err[idx]):.1f} | {np.median(still[idx]):.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
