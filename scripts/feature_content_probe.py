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
    p.add_argument("--trunk-weights", default=None, metavar="PT",
                   help="with --trunk: that network's trunk with these weights (scripts/pretrain_trunk_objects.py)")
    a = p.parse_args(argv)
    cache = FeatureCache(a.features)
    size = tuple(int(v) for v in cache.meta["image_size"])
    clips = [c for c in folder_labels(cache.meta["data_root"], size) if c.task == a.task]
    train, test = split(clips)
    print(f"{a.task}: {len(train)} training / {len(test)} held-out clips of {cache.meta['data_root']}; "
          f"F of {a.features}")

    maps = _trunk_maps(a.trunk, cache.meta["data_root"], size, a.every, a.trunk_weights) if a.trunk else None

    shape: list[int] = list(maps.shape) if maps is not None else []

    def rows(cs):
        out: dict[str, tuple[list, list, list]] = {}
        for ci, c in enumerate(cs):
            if maps is None:
                f = torch.nn.functional.avg_pool2d(torch.as_tensor(np.asarray(cache.features(c.clip_id), np.float32)),
                                                   2, ceil_mode=True)
                shape[:] = f.shape[1:]
                f = f.flatten(1).numpy()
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
    print(f"\n| where, at t | held-out frames | ridge on {what}, median px | MLP on {what} | cell readout on {what} "
          "| the mean position |")
    print("|---|---|---|---|---|---|")
    for name in tr:
        (x, y, g), (x2, y2, _) = tr[name], te[name]
        mu = y.mean(0)
        med = lambda pred, truth=y2: float(np.median(np.linalg.norm(pred - truth, axis=1)))  # noqa: E731
        ridge = med(fit_ridge(x, y - mu, g)(x2) + mu)
        mlp = med(fit_mlp(x, y - mu, g)(x2) + mu)
        cells = med(fit_cells(x, y, g, tuple(shape))(x2))
        print(f"| {name} | {len(y2)} | {ridge:.1f} | {mlp:.1f} | {cells:.1f} | "
              f"{med(np.broadcast_to(mu, y2.shape)):.1f} |")
    return 0


def fit_cells(x: np.ndarray, y: np.ndarray, groups: np.ndarray, shape: tuple[int, int, int], epochs: int = 30,
              seed: int = 0):
    """A readout that looks where a convolution would: two 1×1 convolutions (32 ReLU units) score every cell of the
    ``shape`` = (C, h, w) map, a softmax over the cells weighs the cells' centres (1280×720 px) into a position.
    Trained (Adam, mean distance) on ``x`` [N, C*h*w] → ``y`` [N, 2], early-stopped on 15 % of the clips in
    ``groups``; returns the predictor."""
    from ego_lightning.classes import REFERENCE_SIZE
    from ego_lightning.data.probe import _held_clips

    c, h, w = shape
    torch.manual_seed(seed)
    gy, gx = torch.meshgrid((torch.arange(h) + 0.5) / h * REFERENCE_SIZE[1],
                            (torch.arange(w) + 0.5) / w * REFERENCE_SIZE[0], indexing="ij")
    centres = torch.stack([gx.flatten(), gy.flatten()], 1)
    mu = torch.as_tensor(x.reshape(len(x), c, h * w).mean((0, 2)), dtype=torch.float32).view(1, c, 1)
    sd = torch.as_tensor(x.reshape(len(x), c, h * w).std((0, 2)) + 1e-6, dtype=torch.float32).view(1, c, 1)
    score = torch.nn.Sequential(torch.nn.Conv1d(c, 32, 1), torch.nn.ReLU(), torch.nn.Conv1d(32, 1, 1))
    opt = torch.optim.Adam(score.parameters(), lr=1e-2)

    def predict(xs: np.ndarray) -> torch.Tensor:
        z = (torch.as_tensor(xs, dtype=torch.float32).view(len(xs), c, h * w) - mu) / sd
        return torch.softmax(score(z)[:, 0], 1) @ centres

    val = _held_clips(groups, seed)
    yt = torch.as_tensor(y, dtype=torch.float32)
    tr, va = np.flatnonzero(~val), np.flatnonzero(val)
    best, best_state = float("inf"), None
    for _ in range(epochs):
        for idx in np.array_split(np.random.default_rng(seed).permutation(tr), max(1, len(tr) // 256)):
            loss = torch.linalg.vector_norm(predict(x[idx]) - yt[idx], dim=1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            err = float(torch.linalg.vector_norm(predict(x[va]) - yt[va], dim=1).mean())
        if err < best:
            best, best_state = err, {k: v.clone() for k, v in score.state_dict().items()}
    score.load_state_dict(best_state)
    return lambda xs: predict(xs).detach().numpy()


def _trunk_maps(ckpt_path: str, root: str, size: tuple[int, int], every: int, weights: str | None = None):
    """``maps(clip_id, n)`` → ``[n, D]``: the trunk map of every ``every``-th frame (zeros elsewhere) of a clip of the
    video folder ``root``, its frames read as the feature cache reads them, average-pooled to F's 2×2-pooled grid."""
    from ego_lightning.checkpoints import hand_net_from, read
    from ego_lightning.data.features import clip_array, compute_clip_features
    from ego_lightning.data.videos import InteractionVideos
    from ego_lightning.models.hand_net import load_pretrained_g

    net = hand_net_from(read(ckpt_path, expect_stage="hand_net"))
    if weights:
        load_pretrained_g(weights, {"trunk": net.backbone.trunk})  # the file's trunk only: the trunk map is probed
    _, fh, fw = net.feature_shape()
    grid = ((fh + 1) // 2, (fw + 1) // 2)
    videos = InteractionVideos(root, size)

    def trunk(x: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return torch.nn.functional.adaptive_avg_pool2d(net.backbone.trunk(net.normalized_input(x)), grid)

    def maps(clip_id: str, n: int) -> np.ndarray:
        """``[n, C*h*w]``; ``maps.shape`` is (C, h, w)."""
        m = compute_clip_features(trunk, clip_array(videos.frames(clip_id))[::every])
        out = np.zeros((n, int(np.prod(m.shape[1:]))), np.float32)
        out[::every] = m.reshape(len(m), -1)
        return out

    maps.shape = (net.backbone.out_channels, *grid)
    return maps


if __name__ == "__main__":
    raise SystemExit(main())
