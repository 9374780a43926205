"""Look at what F keeps of the scene: frames of interaction clips beside the hand network's training-only image
decoder's picture of them from F alone (a hand network trained with ``++model.image_recon_weight``), one row per frame.

    python scripts/image_decoder_view.py outputs/runs/hand_net/<run>/checkpoints/<best>.ckpt --out decoded.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from ego_lightning.checkpoints import hand_net_from, read
from ego_lightning.models.hand_net import ImageDecoder
from ego_lightning.world import make_interaction_clip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("ckpt", help="a hand network checkpoint trained with model.image_recon_weight > 0")
    p.add_argument("--out", required=True)
    p.add_argument("--seeds", type=int, nargs="+", default=[1000, 1001, 1002])
    p.add_argument("--task", default="push_trivet")
    p.add_argument("--frames", type=int, nargs="+", default=[40, 150, 220])
    a = p.parse_args(argv)
    ckpt = read(a.ckpt, expect_stage="hand_net")
    state = {k[len("image_decoder."):]: v for k, v in ckpt["state_dict"].items() if k.startswith("image_decoder.")}
    if not state:
        raise SystemExit(f"{a.ckpt}: no image decoder (trained without model.image_recon_weight)")
    net = hand_net_from(ckpt)
    decoder = ImageDecoder(net.feature_shape()[0])
    decoder.load_state_dict(state)
    decoder.eval()
    w, h = net.image_size
    mean, std = net._mean[0], net._std[0]  # the trunk's input normalisation, [3, 1, 1]
    rows = []
    for seed in a.seeds:
        ep = make_interaction_clip(seed, a.task, max(a.frames) + 1, (w, h))
        for t in a.frames:
            frame = torch.from_numpy(np.ascontiguousarray(ep.frame(t).image)).permute(2, 0, 1).float()[None] / 255.0
            with torch.no_grad():
                rec = decoder(net.g(frame))[0] * std + mean
            rec = torch.nn.functional.interpolate(rec[None], size=(h, w), mode="nearest")[0]
            pic = (rec.clamp(0, 1).permute(1, 2, 0).numpy() * 255).astype(np.uint8)
            rows.append(np.concatenate([(frame[0].permute(1, 2, 0).numpy() * 255).astype(np.uint8), pic], axis=1))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate(rows, axis=0)).save(a.out)
    print(json.dumps({"out": a.out, "rows": len(rows)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
