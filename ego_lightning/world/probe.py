"""Linear probes of the world's predictability: how far ahead can my right hand be told, and from what.

    python -m ego_lightning.world.probe [--train 64] [--test 32] [--history 1 5 10]

A ridge regression (numpy closed form) predicts my_right's box centre Δ = 30 frames ahead from a window of the
last K annotations (labels only; nothing is rendered), on held-out clips (train seeds 0.., test seeds 1000..),
with these inputs:

* ``no motion``: today's position as the future (no fit);
* ``hands``: my hands' boxes in the last K frames;
* ``hands + context``: also what the scene says (:func:`context_features`: which task the carried item shows;
  the partner's size, approach speed and estimated time to arrival; offsets hand → target object → partner).

Errors are mean pixel distances in the 1280×720 plane (SPEC §5). ``tests/test_world_honesty.py`` asserts that
the context matters (SPEC §3); the ``--history`` rows tell how much the K−1 older frames add on top of frame t,
which bounds what a larger K can give the future regressor in this world.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ego_lightning.classes import REFERENCE_SIZE, TASKS
from ego_lightning.world.tasks import make_interaction_clip

SIZE = (256, 144)
NUM_FRAMES = 120          # 4 s at 30 fps, the short end of the paper's clips
DELTA = 30
SX, SY = REFERENCE_SIZE[0] / SIZE[0], REFERENCE_SIZE[1] / SIZE[1]
ARRIVED_SCALE = 0.58 * REFERENCE_SIZE[1]  # the partner's torso width (1280x720 px) once at the table
RIDGE = 10.0


def _box(poly: np.ndarray) -> np.ndarray:
    """(cx, cy, w, h) of a polygon's image-clipped box, in 1280x720 pixels."""
    lo = np.clip(poly.min(0), 0, SIZE)
    hi = np.clip(poly.max(0), 0, SIZE)
    return np.array([(lo[0] + hi[0]) / 2 * SX, (lo[1] + hi[1]) / 2 * SY, (hi[0] - lo[0]) * SX, (hi[1] - lo[1]) * SY])


def _rbf(v: float, centres: Sequence[float], width: float) -> np.ndarray:
    return np.exp(-0.5 * ((v - np.asarray(centres)) / width) ** 2)


def context_features(ctx: dict, ctx_old: dict, here: np.ndarray, k: int) -> np.ndarray:
    """What the scene says, relative to my right hand at ``here``: which task the carried item shows, *when*
    (the partner's size, its change over the ``k`` frames ``ctx_old`` → ``ctx`` and the seconds to arrival that
    gives; with ``k == 1`` the size alone) times *where* (offsets hand → target object → partner)."""
    pr, old = ctx["partner"], ctx_old["partner"]
    task = np.array([pr is not None and pr["carry"] == "box", pr is not None and pr["carry"] == "pan"], float)
    if pr is not None:
        q = pr["scale"] * SX / ARRIVED_SCALE
        arrived = float(q >= 0.985)
        if k > 1:
            v = (q - (old["scale"] * SX / ARRIVED_SCALE if old else 0.5)) / (k - 1)
            to_arrival = 0.0 if arrived else min(2.0, (1 - q) / max(v, 1e-3) / 30.0)
        else:
            to_arrival = 0.0 if arrived else 2.0  # no history: no speed
        partner = np.array([pr["x"] * SX, pr["y"] * SY])
    else:
        q, arrived, to_arrival, partner = 0.0, 0.0, 2.0, np.zeros(2)
    objs = ctx["objects"]
    if task[1]:  # a hot pan: the trivet
        cand = [o for o in objs if o["kind"] == "trivet"]
    else:  # a heavy box: the nearest object still in the middle of my right half
        cand = [o for o in objs if 0.45 * SIZE[0] <= o["x"] <= 0.72 * SIZE[0] and o["kind"] != "trivet"]
    pts = [np.array([o["x"] * SX, o["y"] * SY]) for o in cand]
    if pts:
        target = min(pts, key=lambda p: float(np.sum((p - here) ** 2)))
        where = np.concatenate([[1.0, 1.0], (target - here) / 100, (partner - target) / 100])
    else:
        where = np.array([1.0, 0, 0, 0, 0, 0])
    when = np.concatenate([_rbf(to_arrival, [0, 0.25, 0.5, 0.75, 1.0], 0.2), _rbf(q, [0.6, 0.7, 0.8, 0.9, 1.0], 0.06),
                           [arrived, q]])
    return np.outer(task, np.outer(where, when).ravel()).ravel()


@dataclass
class Samples:
    """Per window ending at t of one clip: ``hands`` / ``context`` inputs and ``target`` (the displacement
    of my_right's centre from t to t+Δ, 1280×720 px)."""

    hands: np.ndarray
    context: np.ndarray
    target: np.ndarray


def clip_samples(seed: int, task: str, k: int, num_frames: int = NUM_FRAMES, delta: int = DELTA) -> Samples:
    """Windows of the last ``k`` frames of one clip, where my_right is present at t and t+Δ. The first window
    ends at frame 9 whatever ``k`` is, so every ``k`` is judged on the same targets."""
    ep = make_interaction_clip(seed, task, num_frames, SIZE)
    anns = [ep.annotation(t) for t in range(num_frames)]
    hands = np.zeros((num_frames, 2, 5))  # my_left, my_right: cx, cy, w, h, present
    for t, a in enumerate(anns):
        for j, name in enumerate(("my_left", "my_right")):
            if name in a.polygons:
                hands[t, j, :4], hands[t, j, 4] = _box(a.polygons[name]), 1.0
    xh, xc, y = [], [], []
    for t in range(max(k, 10) - 1, num_frames - delta):
        if not (hands[t, 1, 4] and hands[t + delta, 1, 4]):
            continue
        here = hands[t, 1, :2]
        window = hands[t - k + 1:t + 1].copy()
        window[..., :2] -= here
        own = np.concatenate([window.ravel(), here])
        xh.append(own)
        xc.append(np.concatenate([own, context_features(anns[t].context, anns[t - k + 1].context, here, k)]))
        y.append(hands[t + delta, 1, :2] - here)
    return Samples(np.array(xh), np.array(xc), np.array(y))


def fit_ridge(x: np.ndarray, y: np.ndarray, lam: float = RIDGE):
    """Ridge regression on standardised ``x``; returns the predictor."""
    mu, sd = x.mean(0), x.std(0) + 1e-6
    z = (x - mu) / sd
    ym = y.mean(0)
    w = np.linalg.solve(z.T @ z + lam * np.eye(z.shape[1]), z.T @ (y - ym))
    return lambda x2: ((x2 - mu) / sd) @ w + ym


def probe(k: int, n_train: int = 64, n_test: int = 32) -> dict[str, float]:
    """Mean my_right error (1280×720 px) on the test clips of: no motion, hands, hands + context, and the ratio
    context / hands, for windows of ``k`` frames."""
    train = [clip_samples(s, TASKS[s % 2], k) for s in range(n_train)]
    test = [clip_samples(1000 + s, TASKS[s % 2], k) for s in range(n_test)]

    def cat(clips, field):
        return np.concatenate([getattr(c, field) for c in clips])

    y_tr, y_te = cat(train, "target"), cat(test, "target")
    err = {"no_motion": float(np.linalg.norm(y_te, axis=1).mean()), "windows": len(y_te)}
    for field in ("hands", "context"):
        pred = fit_ridge(cat(train, field), y_tr)(cat(test, field))
        err[field] = float(np.linalg.norm(pred - y_te, axis=1).mean())
    err["ratio"] = err["context"] / err["hands"]
    return err


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ego_lightning.world.probe", description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", type=int, default=64, help="training clips (half of each task)")
    ap.add_argument("--test", type=int, default=32, help="held-out clips")
    ap.add_argument("--history", type=int, nargs="+", default=[1, 5, 10], help="window lengths K to probe")
    args = ap.parse_args(argv)
    print(f"my_right centre {DELTA} frames ahead, ridge on {args.train} clips, error on {args.test} held-out clips "
          f"({NUM_FRAMES} frames each; px in 1280x720)")
    print(f"{'K':>3} | {'windows':>7} | {'no motion':>9} | {'hands':>7} | {'hands + context':>15} | ratio")
    for k in args.history:
        e = probe(k, args.train, args.test)
        print(f"{k:>3} | {e['windows']:>7} | {e['no_motion']:9.1f} | {e['hands']:7.1f} | {e['context']:15.1f} | "
              f"{e['ratio']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
