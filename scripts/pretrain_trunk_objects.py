"""Pretrain the hand network's trunk on where the scene's things are: the ImageNet stand-in of the `cpu` preset.

The paper's trunk came from ImageNet; ours cannot be downloaded, and trained from scratch on hands alone it hardly
places the trivet (``scripts/feature_content_probe.py``). This draws a labelled object set with the world's
renderer, from clip seeds no dataset uses (``--seed-base``, 2**31 and up: the datasets' clip seeds are below
2**31), and trains the trunk with a small dense head: for every object kind and hand class a heat map of the
things' centres at the trunk's stride (CenterNet's focal loss) and their sizes. It writes
``{"trunk": state_dict, ...}``, which the hand network loads with ``++model.backbone.trunk_weights=PATH``.

    python scripts/pretrain_trunk_objects.py --out outputs/pretrain/trunk_objects.pt
    python scripts/pretrain_trunk_objects.py --encoder conf/model/autoencoder/cpu.yaml --out outputs/pretrain/g.pt

``--encoder`` pretrains g whole (the trunk and the auto-encoder's encoder, the head on F); the file then holds both.

It prints, on held-out frames, how far each kind's strongest cell lies from the nearest such thing (1280×720 px).
The same training as a stage of the pipeline, in the stage store: ``python -m ego_lightning.train
+experiment=pretrain_g`` (g whole), which ``+experiment=hand_net_pg`` starts from.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from torch import nn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ego_lightning.data.scene_objects import SPLIT_SEED_OFFSETS, render_scene_set  # noqa: E402
from ego_lightning.models.autoencoder import ConvAutoEncoder  # noqa: E402
from ego_lightning.models.backbones import build_backbone  # noqa: E402
from ego_lightning.models.scene_head import (  # noqa: E402
    SCENE_CLASSES,
    SceneHeatHead,
    heat_targets,
    peak_errors,
    scene_loss,
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--backbone", type=Path, default=ROOT / "conf/model/backbone/cpu.yaml")
    ap.add_argument("--image-size", type=int, nargs=2, default=(256, 144), metavar=("W", "H"))
    ap.add_argument("--clips", type=int, default=1000)
    ap.add_argument("--per-clip", type=int, default=8)
    ap.add_argument("--val-clips", type=int, default=60)
    ap.add_argument("--seed-base", type=int, default=2**31, help="first clip seed of the object set")
    ap.add_argument("--encoder", type=Path, default=None, metavar="AE_YAML",
                    help="pretrain g whole: the trunk and this auto-encoder's encoder "
                         "(conf/model/autoencoder/cpu.yaml), the head on F")
    ap.add_argument("--objects-only", action="store_true",
                    help="no hand boxes in the object set: the trunk learns the objects alone (as from ImageNet)")
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=2e-3)
    args = ap.parse_args()
    torch.manual_seed(0)
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", 2)))
    size = tuple(args.image_size)

    t0 = time.time()
    imgs, labels = render_scene_set(args.clips, args.per_clip, args.seed_base, size, hands=not args.objects_only)
    vimgs, vlabels = render_scene_set(args.val_clips, 4, args.seed_base + SPLIT_SEED_OFFSETS["val"], size)
    print(f"rendered {len(imgs)} training and {len(vimgs)} held-out frames in {time.time() - t0:.0f} s", flush=True)

    cfg = {k: v for k, v in OmegaConf.to_container(OmegaConf.load(args.backbone)).items()
           if k not in ("preset", "default_boxes")}
    name = cfg.pop("name")
    back = build_backbone(name, **cfg)
    trunk = back.trunk
    hg, wg = back.trunk_size((size[1], size[0]))
    channels = back.out_channels
    parts = {"trunk": back.trunk}
    if args.encoder:
        ae_cfg = {k: v for k, v in OmegaConf.to_container(OmegaConf.load(args.encoder)).items() if k != "preset"}
        ae = ConvAutoEncoder(back.out_channels, **ae_cfg)
        parts["encoder"] = ae.encoder
        trunk = nn.Sequential(back.trunk, ae.encoder)
        hg, wg, channels = (hg + 1) // 2, (wg + 1) // 2, ae.bottleneck_channels
    stride = size[0] / wg
    head = SceneHeatHead(channels)
    mean = torch.tensor(back.image_mean).view(1, 3, 1, 1)
    std = torch.tensor(back.image_std).view(1, 3, 1, 1)

    def prep(batch: np.ndarray) -> torch.Tensor:
        return (torch.from_numpy(batch).permute(0, 3, 1, 2).float() / 255.0 - mean) / std

    heat, wh, mask = heat_targets(labels, (hg, wg), stride)
    params = list(trunk.parameters()) + list(head.parameters())
    opt = torch.optim.AdamW(params, lr=args.lr, weight_decay=1e-4)
    steps = args.epochs * math.ceil(len(imgs) / args.batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=steps, pct_start=0.15)
    for epoch in range(args.epochs):
        trunk.train(), head.train()
        perm = torch.randperm(len(imgs))
        tot = 0.0
        for s in range(0, len(imgs), args.batch):
            idx = perm[s:s + args.batch]
            x = prep(imgs[idx.numpy()])
            logits, sz = head(trunk(x))
            loss = scene_loss(logits, sz, heat[idx], wh[idx], mask[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            tot += float(loss.detach()) * len(idx)
        trunk.eval(), head.eval()
        with torch.no_grad():
            vlog = torch.cat([head(trunk(prep(vimgs[s:s + 64])))[0] for s in range(0, len(vimgs), 64)])
        errs = peak_errors(vlog, vlabels, stride, size)
        line = ", ".join(f"{k} {np.median(v):.0f}" for k, v in sorted(errs.items()) if len(v) >= 20)
        print(f"epoch {epoch}: loss {tot / len(imgs):.3f}; held-out peak error, median px: {line}"
              f" ({time.time() - t0:.0f} s)", flush=True)

    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(args.out.suffix + ".tmp")
    torch.save({**{k: m.state_dict() for k, m in parts.items()}, "backbone": cfg | {"name": name},
                "classes": SCENE_CLASSES, "hands": not args.objects_only, "image_size": list(size),
                "seed_base": args.seed_base}, tmp)
    os.replace(tmp, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
