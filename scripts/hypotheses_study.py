"""How different an r of several futures' hypotheses are, on the validation windows of its own run.

    python scripts/hypotheses_study.py outputs/runs/k10/<run of ++model.regressor.hypotheses=M> [--batches 40]

Rebuilds the run's data module from its ``results.json`` (the feature cache it trained on), loads its best
checkpoint and prints, over the validation windows: the share of windows each hypothesis wins (least squared L2 to
the true future map), the squared L2 of the selected hypothesis, of the best of the M and of no motion, and the top
``my_right`` score h gives each hypothesis. If the best of the M is not much closer than the selected one, the
hypotheses differ little. A study, not a setting.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from ego_lightning import checkpoints


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a regressor run directory with results.json and checkpoints/")
    ap.add_argument("--batches", type=int, default=40, help="validation batches to read")
    a = ap.parse_args()
    res = json.loads((a.run / "results.json").read_text())
    cfg = OmegaConf.create(res["config"])
    cfg.data.features_dir, cfg.data.num_workers = res["upstream"]["feature_cache"]["dir"], 0
    dm = instantiate(cfg.data)
    dm.setup("fit")
    ckpt = sorted((a.run / "checkpoints").glob("epoch_*.ckpt"))[0]
    p = checkpoints.regressor_from(checkpoints.read(ckpt, expect_stage="regressor")).eval()
    r, size = p.regressor, tuple(p.image_size)
    if r.hypotheses < 2:
        raise SystemExit(f"{ckpt}: r has one hypothesis; train it with ++model.regressor.hypotheses=M")
    wins, chosen, best, still, scores = [], [], [], [], []
    with torch.no_grad():
        for i, b in enumerate(dm.val_dataloader()):
            if i >= a.batches:
                break
            x, t = b["inputs"], b["target"]
            hyps, logits = r.forward_hypotheses(x)
            per = (hyps - t[:, None]).pow(2).flatten(2).sum(2)
            pick = logits.argmax(1)
            wins += per.argmin(1).tolist()
            chosen += per[torch.arange(len(t)), pick].tolist()
            best += per.min(1).values.tolist()
            still += (x[:, -1] - t).pow(2).flatten(1).sum(1).tolist()
            for j in range(len(t)):
                scores.append([p.detect_top(hyps[j, m][None], size).get("my_right", (None, 0.0))[1]
                               for m in range(r.hypotheses)])
    share = np.bincount(wins, minlength=r.hypotheses) / max(1, len(wins))
    s = np.asarray(scores)
    print(f"{ckpt} ({len(wins)} validation windows, M = {r.hypotheses})")
    print("windows won per hypothesis:", " ".join(f"{v:.2f}" for v in share))
    print(f"squared L2: selected {np.mean(chosen):.0f}, best of the {r.hypotheses} {np.mean(best):.0f}, "
          f"no motion {np.mean(still):.0f}")
    print("top my_right score per hypothesis:", " ".join(f"{v:.3f}" for v in s.mean(0)),
          f"(best of them {s.max(1).mean():.3f})")


if __name__ == "__main__":
    main()
