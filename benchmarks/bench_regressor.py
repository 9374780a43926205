"""The future regressor r: training throughput and batch-1 prediction latency on this machine.

    python benchmarks/bench_regressor.py [--scale default] [--preset cpu] [--threads 2] [--json out.json]

For K = 1, 5, 10 at the scale's feature shape (the hand network's F for the scale's image size):
* ``train samples/s``: forward + squared-L2 loss + backward + AdamW step of r on batches of ``scale.batch_size``
  cached feature windows (what a regressor epoch costs, data loading aside);
* ``latency (full)``: one window of K raw frames → g on all K frames → r → h with post-processing (ms);
* ``latency (online)``: the deployed loop, where the K-1 older feature maps are kept in a ring buffer: g on the
  newest frame only → r → h (ms).
Weights are random (speed does not depend on them, except h's post-processing, which sees random scores: an
upper bound). Median of repeated runs after warm-up.
"""

from __future__ import annotations

import argparse
import json

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from report import median_ms as _median_ms  # benchmarks/report.py, beside this script

from ego_lightning.config import CONF_DIR
from ego_lightning.models.hand_net import HandNet
from ego_lightning.models.regressor import build_regressor, squared_l2


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", default="default")
    ap.add_argument("--preset", default="cpu", help="model/regressor preset (and hand-network presets)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=10)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        hcfg = compose("train", overrides=["+experiment=hand_net", f"scale={args.scale}",
                                            f"model/backbone={args.preset}", f"model/autoencoder={args.preset}"])
        rcfg = compose("train", overrides=["+experiment=k10", f"scale={args.scale}", f"model/regressor={args.preset}"])
    hm = OmegaConf.to_container(hcfg.model, resolve=True)
    net = HandNet.from_config(hm["backbone"], hm["autoencoder"], hm["detector"], hm["image_size"]).eval()
    net.requires_grad_(False)
    c, h, w = net.feature_shape()
    iw, ih = net.image_size
    batch = int(hcfg.scale.batch_size)
    rconf = OmegaConf.to_container(rcfg.model.regressor, resolve=True)
    rows = []
    print(f"scale {args.scale}, preset {args.preset}, image {iw}x{ih}, F {c}x{h}x{w}, batch {batch}, "
          f"{args.threads} threads")
    print(f"{'K':>3} | {'params':>9} | {'train samples/s':>15} | {'latency full ms':>15} | {'latency online ms':>17}")
    for k in (1, 5, 10):
        torch.manual_seed(0)
        r = build_regressor(c, k, rconf)
        opt = torch.optim.AdamW(r.parameters(), lr=1e-3)
        x, y = torch.rand(batch, k, c, h, w), torch.rand(batch, c, h, w)

        def step(r=r, opt=opt, x=x, y=y):
            opt.zero_grad(set_to_none=True)
            squared_l2(r(x), y).backward()
            opt.step()

        r.train()
        train_ms = _median_ms(step, args.reps)
        r.eval()
        frames = torch.randint(0, 255, (k, 3, ih, iw), dtype=torch.uint8)
        ring = torch.rand(1, k, c, h, w)

        @torch.no_grad()
        def full(r=r, frames=frames):
            net.h(r(net.g(frames).unsqueeze(0)))

        @torch.no_grad()
        def online(r=r, frames=frames, ring=ring):
            newest = net.g(frames[-1:])
            window = torch.cat([ring[:, 1:], newest.unsqueeze(1)], 1)
            net.h(r(window))

        full_ms, online_ms = _median_ms(full, args.reps), _median_ms(online, args.reps)
        row = {"k": k, "parameters": sum(p.numel() for p in r.parameters()),
               "train_samples_per_s": batch / (train_ms / 1000), "latency_full_ms": full_ms,
               "latency_online_ms": online_ms}
        rows.append(row)
        print(f"{k:>3} | {row['parameters']:>9,} | {row['train_samples_per_s']:>15.1f} | {full_ms:>15.1f} | "
              f"{online_ms:>17.1f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"scale": args.scale, "preset": args.preset, "threads": args.threads,
                       "feature_shape": [c, h, w], "batch_size": batch, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
