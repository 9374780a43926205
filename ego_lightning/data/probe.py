"""Probes of the world's predictability: how well can my right hand be told 30 frames ahead, and from what.

    python -m ego_lightning.data.probe [--scale default] [--clips 200] [--history 1 5 10] [--root DIR]

The probes read only what a dataset's files hold: the hands' boxes of ``boxes/<clip_id>.csv`` and the table
objects' boxes of ``objects/<clip_id>.csv`` (SPEC §2.2, §3), never the world's hidden state; so the probe is a data
tool (the world layer reads no dataset), and ``--root`` probes any folder in that format. Without ``--root`` they
label the clips ``make train`` writes for ``--scale`` (the same seeds and lengths, :func:`clip_specs`) through
the same row builders as the writer, without drawing a pixel. Clips are split by clip: every clip whose index
ends in 0, 1 or 2 is held out (both tasks alike).

For a window of the last K frames ending at t the target is the displacement of my_right's box centre from t to
t + Δ (Δ = 30), in 1280×720 pixels. The inputs, relative to my right hand at t, are built the same way for every K:

* ``hands``: my two hands' boxes (centre offset, size, present) in each of the K frames;
* ``partner``: also the partner's hand boxes at t and a summary of them over the window (:func:`partner_summary`:
  where their hands are and how fast they move, over the window and over its newer half, as radial bases and their
  products);
* ``objects``: also the object my right hand goes for as the boxes show it (a trivet, else the nearest object on
  the right; :func:`target_rows`) times that summary, and the three objects nearest my right hand;
* ``partner_history``: ``partner`` with my hands seen at frame t only: does the partner's motion alone tell?

Each input set is fitted by a ridge regression (closed form on standardised inputs, its penalty chosen on 15 % of
the training clips) and by a two-layer MLP (torch; early-stopped on 15 % of the training clips). Errors are mean
distances on the held-out windows: ``all`` windows, ``active`` windows (from the partner's first frame in view to
the end of my action, or to the clip's end when my hands do not act) and ``idle`` windows (before the partner's
hands come into view: my idle drift and the camera's shake, and a partner about to appear).
``tests/test_world_honesty.py`` asserts SPEC §3's claims on these numbers.

``--features DIR`` probes what r sees instead: the same windows and targets, with inputs read from a feature cache
of the hand network (F = g(X), :mod:`ego_lightning.data.features`): ``map`` is F_t, and for K > 1 also the changes
F_t − F_{t−j} for j = K−1 and ⌊(K−1)/2⌋ (r's ``motion`` input), average-pooled over 2×2 cells. If the history helps
these probes much less than it helps the boxes' probes, F carries little of it; if it helps them and not r, r does
not learn to use it.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ego_lightning.classes import HAND_CLASSES, REFERENCE_SIZE
from ego_lightning.data.formats import videos as vd
from ego_lightning.data.synthetic import _boxes_of, _scale_dict, clip_specs, objects_of

DELTA = 30
FIRST_T = 9                 # every K is judged on the same windows: the first ends at frame 9
OBJECT_SLOTS = 3
OBJECT_KINDS = ("cup", "book", "box", "trivet")
FEATURE_SETS = ("hands", "partner", "objects", "partner_history")
MAP_SETS = ("map",)
PROBES = ("ridge", "mlp")
RIDGE = (1.0, 10.0, 100.0, 1e3, 1e4)
MY, YOUR = ("my_left", "my_right"), ("your_left", "your_right")


@dataclass
class ClipLabels:
    """One clip's observable labels, in 1280×720 px: ``hands`` ``(T, 4, 5)`` (per class of
    ``HAND_CLASSES``: cx, cy, w, h, present); ``objects`` per frame ``{object_id: (kind, cx, cy, w, h)}``;
    ``active`` ``(T,)`` bool: the frames between the partner's entry and the end of my action."""

    clip_id: str
    task: str
    hands: np.ndarray
    objects: list[dict[int, tuple]]
    active: np.ndarray
    idle: np.ndarray


def _centre_size(box: Sequence[float], sx: float, sy: float) -> tuple[float, float, float, float]:
    x1, y1, x2, y2 = box
    return ((x1 + x2) / 2 * sx, (y1 + y2) / 2 * sy, (x2 - x1) * sx, (y2 - y1) * sy)


def labels_from_rows(clip_id: str, task: str, num_frames: int, boxes: dict[int, list[dict]],
                     objects: dict[int, list[dict]], size: tuple[int, int],
                     action_end: int | None = None) -> ClipLabels:
    """:class:`ClipLabels` from the rows of ``boxes/`` and ``objects/`` (:func:`ego_lightning.data.formats.videos.
    read_boxes` / ``read_objects``) of a clip whose frames are ``size = (W, H)``. The active span runs from the
    first frame a partner's hand is in view to ``action_end`` (default: the clip's end)."""
    sx, sy = REFERENCE_SIZE[0] / size[0], REFERENCE_SIZE[1] / size[1]
    hands = np.zeros((num_frames, len(HAND_CLASSES), 5))
    per_frame_objects: list[dict[int, tuple]] = [{} for _ in range(num_frames)]
    for t in range(num_frames):
        for b in boxes.get(t, []):
            hands[t, HAND_CLASSES.index(b["hand"]), :4] = _centre_size(b["box"], sx, sy)
            hands[t, HAND_CLASSES.index(b["hand"]), 4] = 1.0
        for o in objects.get(t, []):
            per_frame_objects[t][int(o["object_id"])] = (o["kind"], *_centre_size(o["box"], sx, sy))
    partner_seen = hands[:, [HAND_CLASSES.index(c) for c in YOUR], 4].max(1) > 0
    entry = int(np.argmax(partner_seen)) if partner_seen.any() else num_frames
    end = num_frames if action_end is None else min(num_frames, int(action_end) + 1)
    frames = np.arange(num_frames)
    return ClipLabels(clip_id, task, hands, per_frame_objects, (frames >= entry) & (frames < end), frames < entry)


def world_labels(scale: str = "default", seed: int = 0, clips: int | slice | None = None) -> list[ClipLabels]:
    """The labels of the interaction clips ``make train`` writes for ``scale`` and data ``seed`` (the first
    ``clips`` of them, or the ``clips`` slice of the list: parts that processes can build side by side), built by
    the writer's own row builders from the world's annotations (nothing drawn)."""
    from ego_lightning.world.tasks import make_interaction_clip

    sc = _scale_dict(scale, "videos")
    size = tuple(sc["image_size"])
    specs = clip_specs(sc, seed)[clips if isinstance(clips, slice) else slice(clips)]
    return [episode_labels(clip_id, task, make_interaction_clip(clip_seed, task, n, size), size)
            for clip_id, task, n, clip_seed in specs]


def episode_labels(clip_id: str, task: str, ep, size: tuple[int, int]) -> ClipLabels:
    """The labels of one world episode ``ep`` (an interaction clip of
    :func:`ego_lightning.world.make_interaction_clip`, frames of ``size`` = (W, H)), from its annotations by the
    writer's own row builders (nothing drawn)."""
    boxes, objects = {}, {}
    for t in range(ep.num_frames):
        ann = ep.annotation(t)
        boxes[t], objects[t] = _boxes_of(ann.polygons, size), objects_of(ann.context)
    return labels_from_rows(clip_id, task, ep.num_frames, boxes, objects, size, action_end=ep.info["action_end_frame"])


def folder_labels(root: str | Path, size: tuple[int, int]) -> list[ClipLabels]:
    """The labels of an interaction-video folder (SPEC §2.2) whose clips have ``boxes/`` and ``objects/`` files;
    ``size``: the clips' frame size (W, H)."""
    root = Path(root)
    out = []
    for info in vd.read_index(root):
        boxes = vd.read_boxes(root / "boxes" / f"{info.clip_id}.csv")
        obj_path = root / "objects" / f"{info.clip_id}.csv"
        objects = vd.read_objects(obj_path) if obj_path.is_file() else {}
        out.append(labels_from_rows(info.clip_id, info.task, info.num_frames, boxes, objects, size))
    return out


# ------------------------------------------------------------------------------------------------ features
def _hand_rows(hands: np.ndarray, names: Sequence[str], here: np.ndarray) -> np.ndarray:
    """``(F, len(names) * 5)``: per frame the named hands' boxes relative to ``here`` (1280×720 px / 100)."""
    idx = [HAND_CLASSES.index(n) for n in names]
    h = hands[:, idx].copy()
    h[..., :2] = np.where(h[..., 4:5] > 0, h[..., :2] - here, 0.0)
    h[..., :4] /= 100.0
    return h.reshape(len(h), -1)


def _object_rows(objects: list[dict[int, tuple]], t0: int, t: int, here: np.ndarray) -> np.ndarray:
    """The :data:`OBJECT_SLOTS` objects in view at frame ``t``, trivets first, then by distance to ``here``: per
    slot whether it is a trivet, its centre at ``t`` relative to ``here`` (/100), present, and its centre's move
    since ``t0`` (tracked by object id; zero when ``t0 == t``)."""
    now = objects[t]
    trivet_last = lambda i: (now[i][0] != "trivet", float(np.hypot(now[i][1] - here[0], now[i][2] - here[1])))  # noqa: E731
    rows = np.zeros((OBJECT_SLOTS, 6))
    for s, oid in enumerate(sorted(now, key=trivet_last)[:OBJECT_SLOTS]):
        kind, cx, cy = now[oid][:3]
        rows[s, :4] = [kind == "trivet", (cx - here[0]) / 100.0, (cy - here[1]) / 100.0, 1.0]
        old = objects[t0].get(oid)
        if old is not None:
            rows[s, 4:] = [(cx - old[1]) / 100.0, (cy - old[2]) / 100.0]
    return rows.ravel()


def _rbf(v: float, centres: np.ndarray, width: float) -> np.ndarray:
    return np.exp(-0.5 * ((v - centres) / width) ** 2)


PARTNER_Y = np.linspace(0.0, 450.0, 10)     # the partner's hands' mean centre height (1280x720 px): how far they are
PARTNER_VY = np.array([-12.0, -6.0, -3.0, -1.5, 0.0, 1.5, 3.0, 6.0, 12.0])  # per frame: coming, standing, going


def partner_summary(hands: np.ndarray, t0: int, t: int) -> np.ndarray:
    """*When*, from the partner's hand boxes: in view or not, where their hands are at ``t`` (mean centre and box
    height), how they moved since ``t0`` and over the window's newer half (per frame; zero when ``t0 == t``: the two
    tell a partner slowing to a stop from one walking on), as radial bases of the height and its speed and their
    products, so a linear probe can read "near and coming fast" apart from "near and leaving"."""
    idx = [HAND_CLASSES.index(n) for n in YOUR]

    def at(f: int) -> np.ndarray | None:
        h = hands[f, idx]
        seen = h[:, 4] > 0
        return None if not seen.any() else h[seen, :4].mean(0)

    tm = (t0 + t + 1) // 2  # the window's newer half starts here
    now, old, mid = at(t), at(t0), at(tm)
    if now is None:
        return np.zeros(3 + 8 + 2 * len(PARTNER_VY) + len(PARTNER_Y) * (3 + 2 * len(PARTNER_VY)))

    def speed(a: np.ndarray | None, ta: int) -> np.ndarray:
        return (now - a) / (t - ta) if (a is not None and t > ta) else np.zeros(4)

    vel, late = speed(old, t0), speed(mid, tm)
    ry, rv, rl = _rbf(now[1], PARTNER_Y, 40.0), _rbf(vel[1], PARTNER_VY, 1.5), _rbf(late[1], PARTNER_VY, 1.5)
    return np.concatenate([[1.0, now[0] / 100, now[1] / 100], vel / 10, late / 10, ry, rv, rl,
                           np.outer(ry, rv).ravel(), np.outer(ry, rl).ravel(),
                           np.outer(ry, [vel[0] / 10, late[0] / 10]).ravel()])


def target_rows(objects: list[dict[int, tuple]], t0: int, t: int, here: np.ndarray, when: np.ndarray) -> np.ndarray:
    """*Where*: the object my right hand will go for as the boxes show it (a trivet, else the nearest object in the
    right half of the image), its offset from ``here`` and its move since ``t0``, and the offset times ``when``
    (:func:`partner_summary`)."""
    now = objects[t]
    right = [i for i in now if now[i][0] == "trivet"] or [i for i in now if now[i][1] > 0.45 * REFERENCE_SIZE[0]]
    if not right:
        return np.zeros(5 + 2 * len(when))
    oid = min(right, key=lambda i: float(np.hypot(now[i][1] - here[0], now[i][2] - here[1])))
    off = (np.array(now[oid][1:3]) - here) / 100.0
    old = objects[t0].get(oid)
    moved = (np.array(now[oid][1:3]) - np.array(old[1:3])) / 100.0 if old is not None else np.zeros(2)
    return np.concatenate([[1.0], off, moved, np.outer(off, when).ravel()])


@dataclass
class Windows:
    """Per window of one set of clips: the inputs of every feature set, ``target`` ``(N, 2)`` px, ``active`` and
    ``idle`` masks, ``clip`` index."""

    features: dict[str, np.ndarray]
    target: np.ndarray
    active: np.ndarray
    idle: np.ndarray
    clip: np.ndarray


def _window_ends(c: ClipLabels, k: int, delta: int) -> list[int]:
    """The frames t that end a probed window of ``c``: the same first t for every K, my_right in view at t and t+Δ."""
    r = HAND_CLASSES.index("my_right")
    return [t for t in range(max(k, FIRST_T + 1) - 1, len(c.hands) - delta)
            if c.hands[t, r, 4] and c.hands[t + delta, r, 4]]


def window_features(c: ClipLabels, t: int, k: int) -> dict[str, np.ndarray]:
    """Every feature set's input row (:data:`FEATURE_SETS`) for the window of the last ``k`` frames of ``c`` ending at
    ``t`` (my_right in view at ``t``): what :func:`windows` stacks, and what a closed-loop study builds from a robot
    episode's labels (``scripts/probe_perception_study.py``)."""
    here = c.hands[t, HAND_CLASSES.index("my_right"), :2]
    win = c.hands[t - k + 1:t + 1]
    mine = _hand_rows(win, MY, here).ravel()
    mine_now = _hand_rows(win[-1:], MY, here).ravel()
    partner_now = _hand_rows(win[-1:], YOUR, here).ravel()
    when = partner_summary(c.hands, t - k + 1, t)
    partner = np.concatenate([partner_now, when])
    place = here / 100.0
    return {"hands": np.concatenate([place, mine]),
            "partner": np.concatenate([place, mine, partner]),
            "objects": np.concatenate([place, mine, partner, target_rows(c.objects, t - k + 1, t, here, when),
                                       _object_rows(c.objects, t - k + 1, t, here)]),
            "partner_history": np.concatenate([place, mine_now, partner])}


def windows(clips: Sequence[ClipLabels], k: int, delta: int = DELTA) -> Windows:
    """The windows of the last ``k`` frames of every clip where my_right is in view at t and at t + Δ."""
    r = HAND_CLASSES.index("my_right")
    feats: dict[str, list] = {name: [] for name in FEATURE_SETS}
    target, active, idle, clip_of = [], [], [], []
    for ci, c in enumerate(clips):
        for t in _window_ends(c, k, delta):
            for name, row in window_features(c, t, k).items():
                feats[name].append(row)
            target.append(c.hands[t + delta, r, :2] - c.hands[t, r, :2])
            active.append(bool(c.active[t]))
            idle.append(bool(c.idle[t]))
            clip_of.append(ci)
    return Windows({n: np.array(v) for n, v in feats.items()}, np.array(target), np.array(active),
                   np.array(idle), np.array(clip_of))


# ------------------------------------------------------------------------------------------------ probes
def _held_clips(groups: np.ndarray, seed: int = 0) -> np.ndarray:
    """Mask of the windows of 15 % of the clips in ``groups``: the probes' own validation split."""
    rng = np.random.default_rng(seed)
    uniq = np.unique(groups)
    return np.isin(groups, rng.choice(uniq, max(1, int(0.15 * len(uniq))), replace=False))


def _ridge(z: np.ndarray, y: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray]:
    ym = y.mean(0)
    return np.linalg.solve(z.T @ z + lam * np.eye(z.shape[1]), z.T @ (y - ym)), ym


def fit_ridge(x: np.ndarray, y: np.ndarray, groups: np.ndarray | None = None, lams: Sequence[float] = RIDGE):
    """Ridge regression on standardised ``x``; the penalty is the one of ``lams`` with the lowest error on the
    windows of 15 % of the clips in ``groups`` (then refitted on all). Returns the predictor."""
    mu, sd = x.mean(0), x.std(0) + 1e-6
    z = (x - mu) / sd
    lams = list(np.atleast_1d(lams))
    if len(lams) > 1 and groups is not None:
        val = _held_clips(groups)
        errs = []
        for lam in lams:
            w, ym = _ridge(z[~val], y[~val], lam)
            errs.append(float(np.linalg.norm(z[val] @ w + ym - y[val], axis=1).mean()))
        lams = [lams[int(np.argmin(errs))]]
    w, ym = _ridge(z, y, lams[0])
    return lambda x2: ((x2 - mu) / sd) @ w + ym


def fit_mlp(x: np.ndarray, y: np.ndarray, groups: np.ndarray, hidden: int = 128, epochs: int = 40,
            seed: int = 0, batch: int = 256, patience: int = 6):
    """A two-layer MLP (``hidden`` ReLU units) on standardised ``x``, Adam with weight decay, early-stopped on
    the windows of 15 % of the clips in ``groups`` (and stopped ``patience`` epochs after its best); returns the
    predictor."""
    import torch

    g = torch.Generator().manual_seed(seed)
    val = _held_clips(groups, seed)
    mu, sd = x.mean(0), x.std(0) + 1e-6
    ys = float(np.abs(y).mean()) + 1e-6
    xt = torch.as_tensor((x - mu) / sd, dtype=torch.float32)
    yt = torch.as_tensor(y / ys, dtype=torch.float32)
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, 2))
    opt = torch.optim.AdamW(net.parameters(), lr=2e-3, weight_decay=1e-2)
    tr = torch.as_tensor(np.flatnonzero(~val))
    va = torch.as_tensor(np.flatnonzero(val))
    best, best_state, best_epoch = float("inf"), None, 0
    for epoch in range(epochs):
        if epoch - best_epoch > patience:
            break
        net.train()
        for idx in tr[torch.randperm(len(tr), generator=g)].split(batch):
            loss = torch.linalg.vector_norm(net(xt[idx]) - yt[idx], dim=1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        net.eval()
        with torch.no_grad():
            v = float(torch.linalg.vector_norm(net(xt[va]) - yt[va], dim=1).mean())
        if v < best:
            best, best_state, best_epoch = v, {k: t.clone() for k, t in net.state_dict().items()}, epoch
    net.load_state_dict(best_state)

    def predict(x2: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return net(torch.as_tensor((x2 - mu) / sd, dtype=torch.float32)).numpy() * ys

    return predict


def split(clips: Sequence[ClipLabels]) -> tuple[list[ClipLabels], list[ClipLabels]]:
    """(train, test): a clip is held out when its index ends in 0, 1 or 2."""
    test = [c for i, c in enumerate(clips) if i % 10 < 3]
    train = [c for i, c in enumerate(clips) if i % 10 >= 3]
    return train, test


def probe(clips: Sequence[ClipLabels], k: int, probes: Sequence[str] = PROBES,
          feature_sets: Sequence[str] = FEATURE_SETS, cache=None) -> dict:
    """Held-out errors (1280×720 px) for windows of ``k`` frames: ``{"no_motion": {span: e}, "windows": {span:
    n}, probe: {feature set: {span: e}}}`` with spans ``all``, ``active``, ``idle``. With a feature ``cache`` the
    inputs are its maps (:func:`map_windows`, feature set ``map``) instead of the boxes."""
    train, test = split(clips)
    if cache is not None:
        tr, te, feature_sets = map_windows(train, cache, k), map_windows(test, cache, k), MAP_SETS
    else:
        tr, te = windows(train, k), windows(test, k)
    spans = {"all": np.ones(len(te.target), bool), "active": te.active, "idle": te.idle}
    dist = lambda p: np.linalg.norm(p - te.target, axis=1)  # noqa: E731
    out: dict = {"k": k, "windows": {s: int(m.sum()) for s, m in spans.items()},
                 "no_motion": {s: float(dist(np.zeros_like(te.target))[m].mean()) for s, m in spans.items()}}
    for name in probes:
        out[name] = {}
        for fs in feature_sets:
            if name == "ridge":
                pred = fit_ridge(tr.features[fs], tr.target, tr.clip)(te.features[fs])
            else:
                pred = fit_mlp(tr.features[fs], tr.target, tr.clip)(te.features[fs])
            d = dist(pred)
            out[name][fs] = {s: float(d[m].mean()) for s, m in spans.items()}
    return out


def map_windows(clips: Sequence[ClipLabels], cache, k: int, delta: int = DELTA, pool: int = 2) -> Windows:
    """:func:`windows`' windows and targets with the ``map`` inputs of a feature cache (:class:`ego_lightning.data.
    features.FeatureCache` holding every clip): F_t, and for ``k`` > 1 the changes F_t − F_{t−j} (j = k−1 and
    ⌊(k−1)/2⌋), each average-pooled over ``pool``×``pool`` cells and flattened."""
    import torch

    r = HAND_CLASSES.index("my_right")
    lags = sorted({j for j in (k - 1, (k - 1) // 2) if j > 0}, reverse=True)
    rows, target, active, idle, clip_of = [], [], [], [], []
    for ci, c in enumerate(clips):
        if cache.clips.get(c.clip_id) != len(c.hands):
            raise ValueError(f"feature cache {cache.folder}: clip {c.clip_id!r} has "
                             f"{cache.clips.get(c.clip_id)} frames of features, its boxes {len(c.hands)}")
        ts = _window_ends(c, k, delta)
        if not ts:
            continue
        f = torch.nn.functional.avg_pool2d(torch.as_tensor(np.asarray(cache.features(c.clip_id), np.float32)),
                                           pool, ceil_mode=True).flatten(1).numpy()
        for t in ts:
            rows.append(np.concatenate([f[t]] + [f[t] - f[t - j] for j in lags]))
            target.append(c.hands[t + delta, r, :2] - c.hands[t, r, :2])
            active.append(bool(c.active[t]))
            idle.append(bool(c.idle[t]))
            clip_of.append(ci)
    return Windows({"map": np.array(rows)}, np.array(target), np.array(active), np.array(idle), np.array(clip_of))


def report(results: Sequence[dict]) -> str:
    """The probe table: per probe, span and feature set, the error at each K, and K_max / K_min."""
    ks = [r["k"] for r in results]
    lines = []
    for span in ("all", "active", "idle"):
        n = results[0]["windows"][span]
        lines.append(f"\n{span} windows ({n} held out); no motion {results[0]['no_motion'][span]:.1f} px")
        lines.append(f"  {'probe':<6} {'inputs':<16}" + "".join(f"{'K=' + str(k):>9}" for k in ks)
                     + f"{'K' + str(ks[-1]) + '/K' + str(ks[0]):>10}")
        for name in PROBES:
            if name not in results[0]:
                continue
            for fs in (f for f in FEATURE_SETS + MAP_SETS if f in results[0][name]):
                e = [r[name][fs][span] for r in results]
                lines.append(f"  {name:<6} {fs:<16}" + "".join(f"{v:9.1f}" for v in e) + f"{e[-1] / e[0]:10.3f}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ego_lightning.data.probe", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scale", default="default", help="the scale whose interaction clips are probed")
    ap.add_argument("--seed", type=int, default=0, help="the data seed of those clips")
    ap.add_argument("--clips", type=int, default=None, help="probe only the first N clips (default: all)")
    ap.add_argument("--root", default=None, help="an interaction-video folder with boxes/ (and objects/) instead")
    ap.add_argument("--image-size", type=int, nargs=2, default=None, metavar=("W", "H"),
                    help="frame size of --root's clips (default: the scale's image size)")
    ap.add_argument("--features", default=None,
                    help="probe a feature cache folder's maps (what r sees); labels from its clips, or from --root")
    ap.add_argument("--history", type=int, nargs="+", default=[1, 5, 10], help="window lengths K to probe")
    ap.add_argument("--probes", nargs="+", default=list(PROBES), choices=PROBES)
    ap.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    args = ap.parse_args(argv)
    cache = None
    if args.features:
        from ego_lightning.data.features import FeatureCache

        cache = FeatureCache(args.features)
        args.root = args.root or cache.meta["data_root"]
    if args.root:
        size = tuple(args.image_size or _scale_dict(args.scale, "videos")["image_size"])
        clips = folder_labels(args.root, size)[:args.clips]
        source = args.root
    else:
        clips = world_labels(args.scale, args.seed, args.clips)
        source = f"scale={args.scale} data seed {args.seed}"
    train, test = split(clips)
    inputs = f"the feature maps of {args.features}" if cache else "the boxes"
    print(f"my_right centre {DELTA} frames ahead from {inputs}, {len(train)} training / {len(test)} held-out clips "
          f"of {source} ({min(len(c.hands) for c in clips)}-{max(len(c.hands) for c in clips)} frames); "
          "px in 1280x720")
    results = [probe(clips, k, args.probes, cache=cache) for k in args.history]
    print(report(results))
    if args.json:
        from ego_lightning.utils.io import atomic_write_json

        atomic_write_json(Path(args.json), {"source": source, "results": results})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
