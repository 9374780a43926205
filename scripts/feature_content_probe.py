"""What does F hold of the scene? A probe from the hand network's map F_t alone (one frame, pooled 2x2 and flattened)
to where things are at t, on held-out push_trivet clips: my right hand's box centre, the trivet's centre (the optional
``objects/<clip_id>.csv`` of SPEC §3) and the partner's hands' mean centre, each by ridge and by the world probe's
MLP, beside the error of always answering the training frames' mean position (1280x720 px, medians).

The paper's F "abstracts the scene configuration by internally representing what objects/hands are currently in the
scene and where they are" (§III-B); r can only put the pushing hand where the trivet goes if F says where the trivet is.

    python scripts/feature_content_probe.py data/cache/features/<key> [--every 5]

``--trunk CKPT`` probes the map that the auto-encoder compresses instead (the trunk's output of the hand network in
CKPT, the one that made the cache, on the clips' frames as the cache read them, pooled to F's pooled grid): is
the trivet lost in the trunk or in the auto-encoder?
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from ego_lightning.classes import HAND_CLASSES
from ego_lightning.data.features import FeatureCache
from ego_lightning.data.probe import fit_mlp, fit_ridge, folder_labels, split

YOUR = [HAND_CLASSES.index("your_left"), HAND_CLASSES.index("your_right")]


def targets(c, t: int) -> dict[str, np.ndarray | None]:
    """The positions of frame ``t`` of clip labels ``c`` (None where not in view)."""
    right = c.hands[t, HAND_CLASSES.index("my_right")]
    trivet = [v for v in c.objects[t].values() if v[0] == "trivet"]
    seen = c.hands[t, YOUR][c.hands[t, YOUR, 4] > 0]
    return {"my_right": right[:2] if right[4] else None,
            "trivet": np.array(trivet[0][1:3], float) if trivet else None,
            "partner's hands": seen[:, :2].mean(0) if len(seen) else None}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("features", help="a feature cache folder (data/cache/features/<key>) of the default scale's clips")
    p.add_argument("--task", default="push_trivet")
    p.add_argument("--every", type=int, default=5, help="every n-th frame of a clip")
    p.add_argument("--trunk", default=None, metavar="CKPT", help="probe this hand network's trunk map instead of F")
    a = p.parse_args(argv)
    cache = FeatureCache(a.features)
    size = tuple(int(v) for v in cache.meta["image_size"])
    clips = [c for c in folder_labels(cache.meta["data_root"], size) if c.task == a.task]
    train, test = split(clips)
    print(f"{a.task}: {len(train)} training / {len(test)} held-out clips of {cache.meta['data_root']}; "
          f"F of {a.features}")

    maps = _trunk_maps(a.trunk, cache.meta["data_root"], size, a.every) if a.trunk else None

    def rows(cs):
        out: dict[str, tuple[list, list, list]] = {}
        for ci, c in enumerate(cs):
            if maps is None:
                f = torch.nn.functional.avg_pool2d(torch.as_tensor(np.asarray(cache.features(c.clip_id), np.float32)),
                                                   2, ceil_mode=True).flatten(1).numpy()
            else:
                f = maps(c.clip_id, len(c.hands))
            for t in range(0, len(c.hands), a.every):
                for name, y in targets(c, t).items():
                    if y is not None:
                        x_, y_, g_ = out.setdefault(name, ([], [], []))
                        x_.append(f[t]), y_.append(y), g_.append(ci)
        return {k: tuple(np.array(v) for v in vs) for k, vs in out.items()}

    tr, te = rows(train), rows(test)
    what = "the trunk map" if a.trunk else "F_t"
    print(f"\n| where, at t | held-out frames | ridge on {what}, median px | MLP on {what} | the mean position |")
    print("|---|---|---|---|---|")
    for name in tr:
        (x, y, g), (x2, y2, _) = tr[name], te[name]
        mu = y.mean(0)
        med = lambda pred, truth=y2: float(np.median(np.linalg.norm(pred - truth, axis=1)))  # noqa: E731
        ridge = med(fit_ridge(x, y - mu, g)(x2) + mu)
        mlp = med(fit_mlp(x, y - mu, g)(x2) + mu)
        print(f"| {name} | {len(y2)} | {ridge:.1f} | {mlp:.1f} | {med(np.broadcast_to(mu, y2.shape)):.1f} |")
    return 0


def _trunk_maps(ckpt_path: str, root: str, size: tuple[int, int], every: int):
    """``maps(clip_id, n)`` → ``[n, D]``: the trunk map of every ``every``-th frame (zeros elsewhere) of a clip of the
    video folder ``root``, its frames read as the feature cache reads them, average-pooled to F's 2×2-pooled grid."""
    from ego_lightning.checkpoints import hand_net_from, read
    from ego_lightning.data.features import clip_array, compute_clip_features
    from ego_lightning.data.videos import InteractionVideos

    net = hand_net_from(read(ckpt_path, expect_stage="hand_net"))
    _, fh, fw = net.feature_shape()
    grid = ((fh + 1) // 2, (fw + 1) // 2)
    videos = InteractionVideos(root, size)

    def trunk(x: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return torch.nn.functional.adaptive_avg_pool2d(net.backbone.trunk(net.normalized_input(x)), grid)

    def maps(clip_id: str, n: int) -> np.ndarray:
        m = compute_clip_features(trunk, clip_array(videos.frames(clip_id))[::every])
        out = np.zeros((n, int(np.prod(m.shape[1:]))), np.float32)
        out[::every] = m.reshape(len(m), -1)
        return out

    return maps


if __name__ == "__main__":
    raise SystemExit(main())
