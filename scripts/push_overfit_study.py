"""Can r learn the push at all? r trained from scratch on a handful of push clips only (their cached features, as the
regressor stage trains), then scored on those same clips' windows by my right hand's phase at t+Δ: the share of the
windows whose future my_right box reaches the stored run's threshold, and the top box's error (1280x720 px).

If r cannot make the push sure even on the few clips it is fitted to, its form (not the data or the schedule) is what
stops it; if it can, the full training set's other windows are what keep it from learning the push.
``--eval-split test`` scores held-out clips instead: whether what it learns of the push carries over.

    python scripts/push_overfit_study.py outputs/stages/regressor/<key>/checkpoints/<best>.ckpt --clips 20 --steps 3000
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
import yaml

from ego_lightning.checkpoints import read, regressor_from
from ego_lightning.data.features import FeatureCache
from ego_lightning.data.synthetic import clip_specs
from ego_lightning.data.videos import split_clips
from ego_lightning.evaluation.metrics import centre_px
from ego_lightning.models.regressor import build_regressor, squared_l2
from ego_lightning.world import make_interaction_clip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("ckpt", help="a regressor checkpoint: its hand network, r's config, K, Δ, threshold and clips")
    p.add_argument("--clips", type=int, default=20)
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--task", default="push_trivet")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-split", choices=("train", "val", "test"), default="train",
                   help="score on the first --eval-clips clips of this split (train: the clips fitted on)")
    p.add_argument("--eval-clips", type=int, default=20)
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                   help="change r's config for the r fitted here (model.regressor keys, values as YAML)")
    a = p.parse_args(argv)
    ckpt = read(a.ckpt, expect_stage="regressor")
    stored = regressor_from(ckpt)
    k, delta, thr = int(stored.k), int(stored.delta), float(stored.score_threshold)
    run = json.loads((Path(a.ckpt).resolve().parent.parent / "results.json").read_text())
    d, cfg = run["config"]["data"], run["config"]
    specs = clip_specs(cfg["scale"], int(cfg.get("data_seed") or 0))
    split = split_clips([c for c, *_ in specs], int(d["n_test"]), int(d["n_val"]), int(d["split_seed"]))

    def of(name: str, count: int):
        return [(c, n, s) for c, task, n, s in specs if c in set(split[name]) and task == a.task][:count]

    fit, held = of("train", a.clips), of(a.eval_split, a.eval_clips)
    cache = FeatureCache(run["upstream"]["feature_cache"]["dir"])
    size = tuple(int(v) for v in stored.hand_net.image_size)
    feats = {c: torch.from_numpy(cache.features(c)) for c, _, _ in fit + held}  # float16, [T, C, H, W]

    def windows(clips):
        return [(c, t) for c, _, _ in clips for t in range(k - 1, len(feats[c]) - delta)]

    def batch(items):
        x = torch.stack([feats[c][t - k + 1 : t + 1] for c, t in items]).float()
        return x, torch.stack([feats[c][t + delta] for c, t in items]).float()

    train_w = windows(fit)
    print(f"fitting on {len(fit)} {a.task} training clips ({len(train_w)} windows, K={k}, Δ={delta}), scoring on "
          f"{len(held)} {a.eval_split} clips; r's threshold {thr:.2f}")
    torch.manual_seed(a.seed)
    config = dict(ckpt["hyper_parameters"]["regressor"])
    for item in a.set:
        key, _, value = item.partition("=")
        config[key] = yaml.safe_load(value)
    r = build_regressor(feats[fit[0][0]].shape[1], k, config)
    opt = torch.optim.AdamW(r.parameters(), lr=1e-3, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=1e-3, total_steps=a.steps, pct_start=0.1)
    g = torch.Generator().manual_seed(a.seed)
    t0 = time.perf_counter()
    r.train()
    for step in range(a.steps):
        x, y = batch([train_w[i] for i in torch.randint(len(train_w), (16,), generator=g).tolist()])
        loss = squared_l2(r(x), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if step % 500 == 0 or step == a.steps - 1:
            print(f"step {step}: loss {loss.item():.1f} ({time.perf_counter() - t0:.0f} s)", flush=True)
    r.eval()
    rows: dict[str, dict[str, dict[str, list]]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    eval_w = windows(held)
    episodes = {c: make_interaction_clip(s, a.task, n, size) for c, n, s in held}
    with torch.no_grad():
        for i in range(0, len(eval_w), 64):
            items = eval_w[i : i + 64]
            x, y = batch(items)
            for name, net in (("stored r", stored.regressor), ("r fitted here", r)):
                pred = net(x)
                for j, (c, t) in enumerate(items):
                    ann = episodes[c].annotation(t + delta)
                    phase, truth = ann.context.get("phase") or "none", ann.boxes(size).get("my_right")
                    top = stored.detect_top(pred[j : j + 1], size).get("my_right")
                    cell = rows[phase][name]
                    cell["score"].append(top[1] if top else 0.0)
                    if truth is not None and top is not None:
                        cell["err"].append(float(np.linalg.norm(centre_px(top[0], size) - centre_px(truth, size))))
                    cell["loss"].append(float(((pred[j] - y[j]) ** 2).sum()))
    print("\n| phase at t+Δ | windows | stored r: share ≥ thr, median score, top box px, loss | r fitted here: same |")
    print("|---|---|---|---|")
    for phase, by in sorted(rows.items(), key=lambda kv: -len(kv[1]["stored r"]["score"])):
        cells = []
        for name in ("stored r", "r fitted here"):
            c = by[name]
            s = np.array(c["score"])
            err = f"{np.median(c['err']):.0f}" if c["err"] else "–"
            cells.append(f"{(s >= thr).mean():.2f}, {np.median(s):.2f}, {err}, {np.mean(c['loss']):.0f}")
        print(f"| {phase} | {len(by['stored r']['score'])} | {cells[0]} | {cells[1]} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
