"""The object finder of the hand-crafted baseline (paper §IV-B: "it detects objects using KAZE features").

Each task object's appearance is learned from training frames and their object boxes; at test time the finder sees
the image only. Both work on the grayscale image resized by ``upscale`` (the flat table objects give few KAZE
keypoints at 256x144; ``benchmarks/kaze_recall.py`` measures recall, precision and time per size).

- :meth:`KazeObjectFinder.fit`: the KAZE keypoints of each whole training image; one inside an object's box becomes
  an exemplar of the object's kind: its descriptor, the vector from it to the box centre and the box's half sides,
  both in units of the keypoint's size, so that a match at another scale votes at the right distance. Keypoints
  outside every box (grown by ``background_margin``) become background exemplars: the partner's carried box, the
  shelf's books and the table's grain then compete with the objects in the ratio test.
- :meth:`KazeObjectFinder.votes`: each keypoint of the image takes its nearest exemplar (exact L2 search) and votes
  for that exemplar's object centre if the exemplar is an object's and the match passes a class-aware ratio test
  (its distance below ``ratio`` times the distance to the nearest exemplar of another label, background included;
  the plain two-neighbour test would reject every match whose runner-up is the same kind).
- :meth:`KazeObjectFinder.find`: per kind, greedy clustering of the votes (the densest vote first, a few mean-shift
  steps within a radius of ``radius_frac`` x the kind's median training box diagonal, its votes then removed), up to
  ``max_instances`` objects of at least ``min_matches`` votes each.

Boxes and centres are ``xyxy`` / ``(x, y)`` pixels of the image given to ``fit`` and ``find`` (not of the working
size). :meth:`KazeObjectFinder.state_dict` holds numpy arrays only (``np.savez``), or tensors and lists of str
(``as_tensors=True``: a checkpoint that ``torch.load(weights_only=True)`` reads).

The defaults were chosen with ``python benchmarks/kaze_recall.py`` (fit on every 10th frame of 30 clips of the
default-scale set, scored on 10 others; its figures belong in the README): ``upscale=2`` because at 256x144 the
cups and the trivet are seldom found (too few keypoints), while 3x finds more cups at over twice the time per frame;
``threshold=1e-4`` (OpenCV's 1e-3 leaves a few keypoints per object); two octaves (the objects are small, so the
coarse octaves add time and no recall); a capped exemplar bank, since the exact matching dominates the time.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import cv2
import numpy as np
import torch

BACKGROUND = -1
"""Label of a background exemplar."""
STATE_VERSION = 1

_PARAMS = ("upscale", "threshold", "ratio", "min_matches", "radius_frac", "background_margin", "neighbours",
           "max_exemplars", "max_background", "seed", "upright", "scale_votes", "octaves")


class KazeObjectFinder:
    """KAZE exemplars per object kind, matched and voted for object centres (see the module's docstring).

    Args:
        upscale: the working size is the image's size times this (KAZE runs on the resized grayscale image).
        threshold: ``cv2.KAZE_create``'s detector response threshold (OpenCV's default is 0.001).
        ratio: class-aware ratio test: nearest distance < ratio x nearest distance to another label.
        min_matches: fewest votes an object needs to be reported.
        max_instances: most objects per kind a frame reports; ``None``: the most seen in one training frame.
        radius_frac: clustering radius as a fraction of the kind's median training box diagonal.
        background_margin: background exemplars come from outside every box grown by this fraction of its sides.
        neighbours: exemplars looked up per keypoint for the ratio test.
        max_exemplars / max_background: exemplars kept per kind / of the background (a seeded subsample).
        upright: KAZE's upright descriptors (no orientation: the camera stays level).
        scale_votes: offsets in keypoint-size units (True) or in working pixels (False).
        octaves: KAZE's octaves.
    """

    def __init__(self, upscale: float = 2.0, threshold: float = 1e-4, ratio: float = 0.8, min_matches: int = 4,
                 max_instances: int | Mapping[str, int] | None = None, radius_frac: float = 0.35,
                 background_margin: float = 0.25, neighbours: int = 8, max_exemplars: int = 6000,
                 max_background: int = 10000, seed: int = 0, upright: bool = True, scale_votes: bool = True,
                 octaves: int = 2):
        if upscale <= 0:
            raise ValueError(f"upscale must be > 0, got {upscale}")
        if not 0 < ratio <= 1:
            raise ValueError(f"ratio must be in (0, 1], got {ratio}")
        if min_matches < 1:
            raise ValueError(f"min_matches must be >= 1, got {min_matches}")
        self.upscale = float(upscale)
        self.threshold = float(threshold)
        self.ratio = float(ratio)
        self.min_matches = int(min_matches)
        self.max_instances = max_instances
        self.radius_frac = float(radius_frac)
        self.background_margin = float(background_margin)
        self.neighbours = int(neighbours)
        self.max_exemplars = int(max_exemplars)
        self.max_background = int(max_background)
        self.seed = int(seed)
        self.upright = bool(upright)
        self.scale_votes = bool(scale_votes)
        self.octaves = int(octaves)
        self.kinds: list[str] = []
        self.descriptors = np.zeros((0, 64), np.float32)
        self.labels = np.zeros(0, np.int64)  # index into kinds, or BACKGROUND
        self.offsets = np.zeros((0, 2), np.float32)  # keypoint -> box centre
        self.half_sides = np.zeros((0, 2), np.float32)  # box (w/2, h/2)
        self.diagonals = np.zeros(0, np.float32)  # per kind: median training box diagonal, working pixels
        self.seen_instances = np.zeros(0, np.int64)  # per kind: most objects in one training frame
        self._bank: tuple[torch.Tensor, torch.Tensor] | None = None

    @property
    def fitted(self) -> bool:
        """Whether the finder has exemplars (from :meth:`fit` or :meth:`from_state`)."""
        return bool(self.kinds)

    def describe(self) -> dict[str, Any]:
        """Its settings and exemplar counts, JSON-ready (for a run's report)."""
        counts = np.bincount(self.labels + 1, minlength=len(self.kinds) + 1).tolist()
        return {**{p: getattr(self, p) for p in _PARAMS},
                "max_instances": {k: self._instances(k) for k in self.kinds},
                "exemplars": {"background": counts[0], **dict(zip(self.kinds, counts[1:]))}}

    # ------------------------------------------------------------------------------------------------ features
    def _kaze(self) -> cv2.KAZE:
        return cv2.KAZE_create(extended=False, upright=self.upright, threshold=self.threshold,
                               nOctaves=self.octaves)

    def features(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """KAZE on the working-size grayscale of ``rgb`` (H, W, 3) uint8: ``(pts (N, 2), sizes (N,),
        descriptors (N, 64))``, points in working pixels."""
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got {rgb.shape} {rgb.dtype}")
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        if self.upscale != 1.0:
            h, w = gray.shape
            size = (max(1, round(w * self.upscale)), max(1, round(h * self.upscale)))
            gray = cv2.resize(gray, size, interpolation=cv2.INTER_CUBIC)
        kps, desc = self._kaze().detectAndCompute(gray, None)
        if desc is None or not kps:
            return np.zeros((0, 2), np.float32), np.zeros(0, np.float32), np.zeros((0, 64), np.float32)
        pts = np.array([k.pt for k in kps], np.float32)
        sizes = np.array([k.size for k in kps], np.float32)
        return pts, sizes, np.asarray(desc, np.float32)

    # ------------------------------------------------------------------------------------------------ fitting
    def fit(self, samples: Iterable[tuple[np.ndarray, Sequence[Mapping[str, Any]]]]) -> KazeObjectFinder:
        """Learn the exemplars from ``(rgb (H, W, 3) uint8, [{"kind": str, "box": [x1, y1, x2, y2]}, ...])``
        samples (boxes in the image's pixels). Replaces what an earlier ``fit`` learned; returns ``self``."""
        kinds: dict[str, int] = {}
        desc, labels, offsets, halves = [], [], [], []
        bg_desc: list[np.ndarray] = []
        diagonals: dict[int, list[float]] = {}
        seen: dict[int, int] = {}
        for rgb, objects in samples:
            pts, sizes, d = self.features(rgb)
            boxes = np.array([o["box"] for o in objects], np.float32).reshape(-1, 4) * self.upscale
            ids = np.array([kinds.setdefault(str(o["kind"]), len(kinds)) for o in objects], np.int64)
            for i in set(ids.tolist()):
                seen[i] = max(seen.get(i, 0), int((ids == i).sum()))
            for b, i in zip(boxes, ids):
                diagonals.setdefault(int(i), []).append(float(np.hypot(b[2] - b[0], b[3] - b[1])))
            if not len(pts):
                continue
            owner = _owner(pts, boxes)
            grown = _grow(boxes, self.background_margin)
            outside = ~_inside(pts, grown).any(axis=1) if len(boxes) else np.ones(len(pts), bool)
            bg_desc.append(d[outside])
            keep = owner >= 0
            if not keep.any():
                continue
            b = boxes[owner[keep]]
            centre = np.stack([(b[:, 0] + b[:, 2]) / 2, (b[:, 1] + b[:, 3]) / 2], 1)
            unit = sizes[keep, None] if self.scale_votes else np.ones((int(keep.sum()), 1), np.float32)
            desc.append(d[keep])
            labels.append(ids[owner[keep]])
            offsets.append((centre - pts[keep]) / unit)
            halves.append(np.stack([b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]], 1) / 2 / unit)
        if not desc:
            raise ValueError("fit: no KAZE keypoint fell inside any object box of the samples")
        rng = np.random.default_rng(self.seed)
        d_all, l_all = np.concatenate(desc), np.concatenate(labels)
        o_all, h_all = np.concatenate(offsets), np.concatenate(halves)
        pick = np.concatenate([_subsample(np.flatnonzero(l_all == i), self.max_exemplars, rng)
                               for i in range(len(kinds))])
        bg = np.concatenate(bg_desc) if bg_desc else np.zeros((0, 64), np.float32)
        bg = bg[_subsample(np.arange(len(bg)), self.max_background, rng)]
        self.kinds = list(kinds)
        self.descriptors = np.concatenate([d_all[pick], bg]).astype(np.float32)
        self.labels = np.concatenate([l_all[pick], np.full(len(bg), BACKGROUND)]).astype(np.int64)
        self.offsets = np.concatenate([o_all[pick], np.zeros((len(bg), 2))]).astype(np.float32)
        self.half_sides = np.concatenate([h_all[pick], np.zeros((len(bg), 2))]).astype(np.float32)
        self.diagonals = np.array([np.median(diagonals[i]) for i in range(len(kinds))], np.float32)
        self.seen_instances = np.array([seen[i] for i in range(len(kinds))], np.int64)
        self._bank = None
        return self

    # ------------------------------------------------------------------------------------------------ finding
    def _match(self, desc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(query index, exemplar index) of the matches that pass the class-aware ratio test (exact L2 search)."""
        if self._bank is None:
            bank = torch.from_numpy(self.descriptors)
            self._bank = (bank, (bank * bank).sum(1))
        bank, bank_sq = self._bank
        k = min(self.neighbours, len(self.descriptors))
        dists, nns = [], []
        with torch.no_grad():
            for q in torch.from_numpy(np.ascontiguousarray(desc, np.float32)).split(256):
                part, nn = torch.topk(torch.addmm(bank_sq[None], q, bank.T, alpha=-2.0), k, dim=1, largest=False)
                dists.append((part + (q * q).sum(1, keepdim=True)).clamp_min(0).sqrt())  # |q - b|^2, ranked
                nns.append(nn)
        dist, nn = torch.cat(dists).numpy(), torch.cat(nns).numpy()
        lab = self.labels[nn]
        other = np.where(lab[:, 1:] != lab[:, :1], dist[:, 1:], np.inf).min(axis=1, initial=np.inf)
        ok = (lab[:, 0] != BACKGROUND) & (dist[:, 0] < self.ratio * other)
        return np.flatnonzero(ok), nn[ok, 0]

    def votes(self, rgb: np.ndarray) -> dict[str, dict[str, np.ndarray]]:
        """Per kind with votes: ``{"centre": (V, 2), "half": (V, 2)}``, working pixels (one vote per matched
        keypoint: the centre and half sides of the object its exemplar came from, at the keypoint's scale)."""
        if not self.kinds:
            raise RuntimeError("KazeObjectFinder: call fit() or from_state() first")
        pts, sizes, desc = self.features(rgb)
        if not len(pts):
            return {}
        q, e = self._match(desc)
        out = {}
        for i, kind in enumerate(self.kinds):
            sel = self.labels[e] == i
            if not sel.any():
                continue
            unit = sizes[q[sel], None] if self.scale_votes else 1.0
            out[kind] = {"centre": pts[q[sel]] + self.offsets[e[sel]] * unit, "half": self.half_sides[e[sel]] * unit}
        return out

    def _instances(self, kind: str) -> int:
        if isinstance(self.max_instances, Mapping):
            if kind in self.max_instances:
                return int(self.max_instances[kind])
        elif self.max_instances is not None:
            return int(self.max_instances)
        return int(self.seen_instances[self.kinds.index(kind)])

    def cluster(self, votes: Mapping[str, Mapping[str, np.ndarray]], min_matches: int | None = None) -> list[dict]:
        """The objects of :meth:`votes`' output (see :meth:`find`); ``min_matches`` overrides the finder's."""
        need = self.min_matches if min_matches is None else int(min_matches)
        found = []
        for kind, v in votes.items():
            radius = self.radius_frac * float(self.diagonals[self.kinds.index(kind)])
            for c, h, n in _greedy_clusters(v["centre"], v["half"], radius, need, self._instances(kind)):
                c, h = c / self.upscale, h / self.upscale
                found.append({"kind": kind, "centre": (float(c[0]), float(c[1])),
                              "box": [float(c[0] - h[0]), float(c[1] - h[1]), float(c[0] + h[0]), float(c[1] + h[1])],
                              "matches": int(n), "score": float(n)})
        return found

    def find(self, rgb: np.ndarray) -> list[dict]:
        """The objects in ``rgb`` (H, W, 3) uint8: ``[{"kind", "centre": (x, y), "box": [x1, y1, x2, y2],
        "matches": int, "score": float}]`` in the image's pixels, most votes first within a kind (``score`` is
        the vote count); the box is the median of the votes' half sides about the centre. A kind with fewer than
        ``min_matches`` votes gives nothing."""
        return self.cluster(self.votes(rgb))

    # ------------------------------------------------------------------------------------------------ state
    def digest(self) -> str:
        """sha1 of :meth:`state_dict` (settings and exemplars): two finders with one digest find the same objects."""
        import hashlib

        h = hashlib.sha1(f"opencv {cv2.__version__}".encode())
        for name, v in sorted(self.state_dict().items()):
            a = np.ascontiguousarray(v)
            h.update(f"{name}|{a.shape}|{a.dtype}".encode())
            h.update(a.tobytes())
        return h.hexdigest()

    def state_dict(self, as_tensors: bool = False) -> dict[str, Any]:
        """Everything :meth:`from_state` needs, as numpy arrays (for ``np.savez``), or with ``as_tensors`` as
        torch tensors and lists of str, which ``torch.load(weights_only=True)`` reads back (numpy arrays it
        refuses)."""
        params = {p: getattr(self, p) for p in _PARAMS}
        mi = self.max_instances
        inst = np.array([-1 if mi is None else (mi.get(k, -1) if isinstance(mi, Mapping) else int(mi))
                         for k in self.kinds], np.int64)
        state = {
            "version": np.array(STATE_VERSION, np.int64),
            "param_names": np.array(list(params)),
            "param_values": np.array([float(v) for v in params.values()], np.float64),
            "kinds": np.array(self.kinds, dtype=np.str_).reshape(-1),
            "max_instances": inst,
            "descriptors": self.descriptors,
            "labels": self.labels,
            "offsets": self.offsets,
            "half_sides": self.half_sides,
            "diagonals": self.diagonals,
            "seen_instances": self.seen_instances,
        }
        if as_tensors:
            state = {k: ([str(x) for x in v] if v.dtype.kind == "U" else torch.from_numpy(np.array(v)))
                     for k, v in state.items()}
        return state

    @classmethod
    def from_state(cls, state: Mapping[str, Any]) -> KazeObjectFinder:
        """A finder from :meth:`state_dict`'s arrays or tensors (or an ``np.load`` / ``torch.load`` of them)."""
        missing = [k for k in ("version", "param_names", "param_values", "kinds", "descriptors", "labels",
                               "offsets", "half_sides", "diagonals", "seen_instances", "max_instances")
                   if k not in state]
        if missing:
            raise KeyError(f"KazeObjectFinder state lacks {missing}")
        version = int(np.asarray(state["version"]))
        if version != STATE_VERSION:
            raise ValueError(f"KazeObjectFinder state version {version}, expected {STATE_VERSION}")
        values = dict(zip([str(n) for n in np.asarray(state["param_names"])],
                          np.asarray(state["param_values"]).tolist()))
        ints = ("min_matches", "neighbours", "max_exemplars", "max_background", "seed", "octaves")
        kw = {p: (int(v) if p in ints else bool(v) if p in ("upright", "scale_votes") else float(v))
              for p, v in values.items() if p in _PARAMS}
        kinds = [str(k) for k in np.asarray(state["kinds"]).tolist()]
        inst = np.asarray(state["max_instances"]).tolist()
        kw["max_instances"] = {k: int(n) for k, n in zip(kinds, inst) if n >= 0} or None
        f = cls(**kw)
        f.kinds = kinds
        f.descriptors = np.asarray(state["descriptors"], np.float32)
        f.labels = np.asarray(state["labels"], np.int64)
        f.offsets = np.asarray(state["offsets"], np.float32)
        f.half_sides = np.asarray(state["half_sides"], np.float32)
        f.diagonals = np.asarray(state["diagonals"], np.float32)
        f.seen_instances = np.asarray(state["seen_instances"], np.int64)
        return f


# ---------------------------------------------------------------------------------------------------- helpers
def _inside(pts: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(N, B) bool: point n inside box b."""
    x, y = pts[:, None, 0], pts[:, None, 1]
    return (x >= boxes[None, :, 0]) & (x <= boxes[None, :, 2]) & (y >= boxes[None, :, 1]) & (y <= boxes[None, :, 3])


def _owner(pts: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(N,) the box each point lies in (the one with the nearest centre where boxes overlap), -1 if none."""
    if not len(boxes):
        return np.full(len(pts), -1, np.int64)
    inside = _inside(pts, boxes)
    centres = np.stack([(boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2], 1)
    dist = np.linalg.norm(pts[:, None] - centres[None], axis=2)
    dist[~inside] = np.inf
    owner = dist.argmin(axis=1)
    owner[~inside.any(axis=1)] = -1
    return owner


def _grow(boxes: np.ndarray, frac: float) -> np.ndarray:
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    return boxes + np.stack([-w, -h, w, h], 1) * frac


def _subsample(idx: np.ndarray, cap: int, rng: np.random.Generator) -> np.ndarray:
    return idx if len(idx) <= cap else np.sort(rng.choice(idx, cap, replace=False))


def _greedy_clusters(centres: np.ndarray, halves: np.ndarray, radius: float, need: int, most: int,
                     steps: int = 3) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """Greedy vote clusters: ``(centre, half sides, votes)``, most votes first, each with at least ``need`` votes,
    at most ``most`` of them. The densest remaining vote seeds a cluster, moved by ``steps`` mean-shift steps
    (flat kernel of ``radius``); its votes within ``radius`` are then removed."""
    out: list[tuple[np.ndarray, np.ndarray, int]] = []
    left = np.ones(len(centres), bool)
    near = np.linalg.norm(centres[:, None] - centres[None], axis=2) <= radius
    while len(out) < most:
        density = (near & left[None]).sum(axis=1)
        density[~left] = -1
        seed = int(density.argmax())
        if density[seed] < need:
            break
        c = centres[seed]
        for _ in range(steps):
            sel = left & (np.linalg.norm(centres - c, axis=1) <= radius)
            if not sel.any():
                break
            c = centres[sel].mean(axis=0)
        members = left & (np.linalg.norm(centres - c, axis=1) <= radius)
        n = int(members.sum())
        if n < need:  # the shift drifted off: drop the seed's neighbourhood and go on
            left &= ~near[seed]
            continue
        out.append((c, np.median(halves[members], axis=0), n))
        left &= ~members
    return sorted(out, key=lambda o: -o[2])
