"""The interaction clips are honest: my right hand's future depends on the context (the partner's
approach, where the objects are), not on my hands' recent motion (SPEC §3).

A ridge regression (numpy closed form) predicts my_right's box centre 30 frames ahead from a 10-frame
window. Seeing only my hands' boxes it must do clearly worse on held-out clips than the same regression
that also sees the partner's and the objects' positions (from the annotation's ``context``). Labels
only; nothing is rendered. Errors are mean pixel distances in the 1280x720 plane (SPEC §5).
"""

from __future__ import annotations

import numpy as np

from ego_lightning.classes import REFERENCE_SIZE, TASKS
from ego_lightning.world import make_interaction_clip

SIZE = (256, 144)
NUM_FRAMES = 120          # 4 s at 30 fps, the short end of the paper's clips
K, DELTA = 10, 30
N_TRAIN, N_TEST = 64, 32  # clips, half of each task; split by clip (train seeds 0.., test seeds 1000..)
SX, SY = REFERENCE_SIZE[0] / SIZE[0], REFERENCE_SIZE[1] / SIZE[1]
ARRIVED_SCALE = 0.58 * REFERENCE_SIZE[1]  # the partner's torso width (1280x720 px) once at the table
RIDGE = 10.0
MAX_RATIO = 0.75


def _box(poly: np.ndarray) -> np.ndarray:
    """(cx, cy, w, h) of a polygon's image-clipped box, in 1280x720 pixels."""
    lo = np.clip(poly.min(0), 0, SIZE)
    hi = np.clip(poly.max(0), 0, SIZE)
    return np.array([(lo[0] + hi[0]) / 2 * SX, (lo[1] + hi[1]) / 2 * SY, (hi[0] - lo[0]) * SX, (hi[1] - lo[1]) * SY])


def _rbf(v: float, centres, width: float) -> np.ndarray:
    return np.exp(-0.5 * ((v - np.asarray(centres)) / width) ** 2)


def _context_features(ctx: dict, ctx_old: dict, here: np.ndarray) -> np.ndarray:
    """What the scene says, relative to my right hand at ``here``: which task the carried item shows,
    *when* (the partner's size, approach speed, estimated seconds to arrival) times *where* (offsets
    hand -> target object -> partner)."""
    pr, old = ctx["partner"], ctx_old["partner"]
    task = np.array([pr is not None and pr["carry"] == "box", pr is not None and pr["carry"] == "pan"], float)
    if pr is not None:
        q = pr["scale"] * SX / ARRIVED_SCALE
        v = (q - (old["scale"] * SX / ARRIVED_SCALE if old else 0.5)) / (K - 1)
        arrived = float(q >= 0.985)
        to_arrival = 0.0 if arrived else min(2.0, (1 - q) / max(v, 1e-3) / 30.0)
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
    when = np.concatenate([_rbf(to_arrival, [0, 0.25, 0.5, 0.75, 1.0], 0.2), [arrived, q]])
    return np.outer(task, np.outer(where, when).ravel()).ravel()


def _clip_samples(seed: int, task: str):
    """Per window ending at t: hands-only features, hands+context features, target displacement."""
    ep = make_interaction_clip(seed, task, NUM_FRAMES, SIZE)
    anns = [ep.annotation(t) for t in range(NUM_FRAMES)]
    hands = np.zeros((NUM_FRAMES, 2, 5))  # my_left, my_right: cx, cy, w, h, present
    for t, a in enumerate(anns):
        for j, name in enumerate(("my_left", "my_right")):
            if name in a.polygons:
                hands[t, j, :4], hands[t, j, 4] = _box(a.polygons[name]), 1.0
    xh, xc, y = [], [], []
    for t in range(K - 1, NUM_FRAMES - DELTA):
        if not (hands[t, 1, 4] and hands[t + DELTA, 1, 4]):
            continue
        here = hands[t, 1, :2]
        window = hands[t - K + 1:t + 1].copy()
        window[..., :2] -= here
        own = np.concatenate([window.ravel(), here])
        xh.append(own)
        xc.append(np.concatenate([own, _context_features(anns[t].context, anns[t - K + 1].context, here)]))
        y.append(hands[t + DELTA, 1, :2] - here)
    return np.array(xh), np.array(xc), np.array(y)


def _fit_ridge(x: np.ndarray, y: np.ndarray, lam: float):
    mu, sd = x.mean(0), x.std(0) + 1e-6
    z = (x - mu) / sd
    ym = y.mean(0)
    w = np.linalg.solve(z.T @ z + lam * np.eye(z.shape[1]), z.T @ (y - ym))
    return lambda x2: ((x2 - mu) / sd) @ w + ym


def test_context_predicts_my_right_hand_better_than_my_hands_alone():
    train = [_clip_samples(s, TASKS[s % 2]) for s in range(N_TRAIN)]
    test = [_clip_samples(1000 + s, TASKS[s % 2]) for s in range(N_TEST)]
    cat = lambda clips, i: np.concatenate([c[i] for c in clips])
    y_tr, y_te = cat(train, 2), cat(test, 2)
    hands_only = _fit_ridge(cat(train, 0), y_tr, RIDGE)
    with_context = _fit_ridge(cat(train, 1), y_tr, RIDGE)
    err_hands = np.linalg.norm(hands_only(cat(test, 0)) - y_te, axis=1).mean()
    err_context = np.linalg.norm(with_context(cat(test, 1)) - y_te, axis=1).mean()
    err_still = np.linalg.norm(y_te, axis=1).mean()  # no motion: today's position as the future
    ratio = err_context / err_hands
    print(f"\nworld honesty ({N_TRAIN} train / {N_TEST} test clips, {len(y_te)} test windows, "
          f"{NUM_FRAMES} frames, K={K}, delta={DELTA}; my_right centre error, px in 1280x720):"
          f"\n  no motion   {err_still:7.1f}\n  hands only  {err_hands:7.1f}\n  + context   {err_context:7.1f}"
          f"\n  ratio context/hands = {ratio:.3f} (must be <= {MAX_RATIO})")
    assert ratio <= MAX_RATIO
    assert err_context < err_still
