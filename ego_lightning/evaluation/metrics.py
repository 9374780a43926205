"""The paper's future-hand metrics (SPEC §5, paper §IV-C): P/R/F per clip, centre distances, mAP@0.5.

Vocabulary
----------
A *box dict* is ``{"hand": str, "box": [x1, y1, x2, y2], "score": float}`` (``score`` only on predictions),
``hand`` one of ``HAND_CLASSES`` and ``box`` in pixels of that clip's frames.

A :class:`FrameRecord` pairs the prediction for one frame with the ground truth it is judged against:
for a future predictor ``pred`` is made at frame ``t`` and ``gt`` is the annotation of ``target_frame = t + Δ``;
for current-frame detection ``frame == target_frame``.

Documented choices (where the paper and SPEC are silent)
--------------------------------------------------------
* Matching: per frame and class, predictions in descending score order (ties keep input order); each takes the
  still-unmatched ground truth of its class with the largest IoU, and is a TP only if that IoU is *strictly*
  greater than ``iou_threshold`` (0.5). One GT matches at most one prediction.
* P/R/F are computed per clip from the TP/FP/FN counts pooled over that clip's frames (and over the four
  classes), in percent, then averaged over clips (``n`` = clips).
  - A ratio with a zero denominator counts as 0 (a clip with ground truth but no predictions has P = R = F = 0;
    abstaining is not rewarded). F = 0 when P + R = 0.
  - A clip with neither predictions nor ground truth (nothing to measure) is left out (does not count in ``n``).
  ``metrics_per_class`` applies the same rules to each class's own counts.
* Distances: for each frame and class present in both prediction and ground truth, the centre of the
  highest-scoring predicted box against the nearest ground-truth centre, both scaled to the 1280×720 plane
  (``x * 1280 / w``, ``y * 720 / h``). Mean ± std over those pairs (``n`` = pairs).
* Standard deviations are population std (``ddof = 0``, :data:`STD_DDOF`); an empty set gives mean = std = NaN
  with ``n = 0``, written as ``null`` by :func:`json_safe`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch

from ego_lightning.classes import HAND_CLASSES, REFERENCE_SIZE

STD_DDOF = 0
"""Degrees of freedom of every reported std (population std)."""

DEFAULT_THRESHOLD_CANDIDATES: tuple[float, ...] = tuple(round(0.05 * i, 2) for i in range(1, 20))
"""0.05, 0.10, …, 0.95 (contains the authors' 0.65)."""

METRIC_KEYS: tuple[str, ...] = ("precision", "recall", "f_measure", "dist_all", "dist_right")


# ----------------------------------------------------------------------------------------------- records


@dataclass
class FrameRecord:
    """One evaluated frame.

    ``image_size`` is ``(w, h)`` of the clip's frames; ``pred`` / ``gt`` are lists of box dicts (see module doc).
    """

    clip_id: str
    frame: int
    target_frame: int
    image_size: tuple[int, int]
    pred: list[dict] = field(default_factory=list)
    gt: list[dict] = field(default_factory=list)


def _check_boxes(items: Sequence[dict], what: str, need_score: bool) -> None:
    for i, d in enumerate(items):
        if not isinstance(d, Mapping) or "hand" not in d or "box" not in d:
            raise ValueError(f"{what}[{i}]: expected a dict with 'hand' and 'box', got {d!r}")
        if d["hand"] not in HAND_CLASSES:
            raise ValueError(f"{what}[{i}].hand: {d['hand']!r} is not one of {HAND_CLASSES}")
        if len(d["box"]) != 4:
            raise ValueError(f"{what}[{i}].box: expected [x1, y1, x2, y2], got {d['box']!r}")
        if need_score and "score" not in d:
            raise ValueError(f"{what}[{i}]: prediction has no 'score'")


def _check_record(r: FrameRecord) -> None:
    where = f"record {r.clip_id!r} frame {r.frame}"
    if len(r.image_size) != 2 or min(r.image_size) <= 0:
        raise ValueError(f"{where}: image_size must be (w, h) > 0, got {r.image_size!r}")
    _check_boxes(r.pred, f"{where} pred", need_score=True)
    _check_boxes(r.gt, f"{where} gt", need_score=False)


# ------------------------------------------------------------------------------------- box selection


def _to_numpy(x: Any) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    return np.asarray(x)


def one_box_per_class(boxes: Any, scores: Any, labels: Any, score_threshold: float) -> list[dict]:
    """Keep, per class, the highest-scoring detection with ``score >= score_threshold`` (SPEC §5).

    ``boxes`` (N, 4) xyxy pixels, ``scores`` (N,), ``labels`` (N,) ints 1..4 (label ``i + 1`` is
    ``HAND_CLASSES[i]``); numpy arrays, torch tensors or lists. Returns box dicts in ``HAND_CLASSES`` order;
    equal top scores keep the first detection.
    """
    b = _to_numpy(boxes).astype(np.float64).reshape(-1, 4) if len(boxes) else np.zeros((0, 4))
    s = _to_numpy(scores).astype(np.float64).reshape(-1)
    lab = _to_numpy(labels).reshape(-1)
    if not (len(b) == len(s) == len(lab)):
        raise ValueError(f"one_box_per_class: boxes {len(b)}, scores {len(s)}, labels {len(lab)} differ in length")
    if len(lab) and (lab.min() < 1 or lab.max() > len(HAND_CLASSES)):
        raise ValueError(f"one_box_per_class: labels must be 1..{len(HAND_CLASSES)}, got {sorted(set(lab.tolist()))}")
    out = []
    for i, hand in enumerate(HAND_CLASSES):
        idx = np.flatnonzero((lab == i + 1) & (s >= score_threshold))
        if len(idx):
            j = idx[np.argmax(s[idx])]
            out.append({"hand": hand, "box": [float(v) for v in b[j]], "score": float(s[j])})
    return out


def select_predictions(pred: Sequence[dict], score_threshold: float) -> list[dict]:
    """:func:`one_box_per_class` on a list of box dicts (e.g. all raw detections of a frame)."""
    if not pred:
        return []
    return one_box_per_class(
        np.array([p["box"] for p in pred], dtype=np.float64),
        np.array([p["score"] for p in pred], dtype=np.float64),
        np.array([HAND_CLASSES.index(p["hand"]) + 1 for p in pred]),
        score_threshold,
    )


def apply_threshold(records: Iterable[FrameRecord], score_threshold: float) -> list[FrameRecord]:
    """Copies of ``records`` whose ``pred`` holds only the one-box-per-class selection at the threshold."""
    return [replace(r, pred=select_predictions(r.pred, score_threshold)) for r in records]


# ------------------------------------------------------------------------------------------- matching


def _boxes(items: Sequence[dict]) -> np.ndarray:
    return np.array([d["box"] for d in items], dtype=np.float64).reshape(-1, 4)


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise IoU ``(P, G)`` of xyxy boxes, as ``torchvision.ops.box_iou`` computes it, in numpy: a frame has a
    box or two per class, and a torch call per (frame, class) cost ~20x more than the arithmetic (threshold
    choice on ~1,700 validation windows took 30 s on a busy CPU)."""
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.clip(rb - lt, 0, None).prod(-1)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.nan_to_num(inter / (area_a[:, None] + area_b[None, :] - inter))  # two empty boxes: 0


def _match_class(pred: Sequence[dict], gt: Sequence[dict], iou_threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Greedy one-to-one matching of one class in one frame.

    Returns ``(scores, is_tp)``, both (P,), predictions in descending score order.
    """
    order = sorted(range(len(pred)), key=lambda i: -float(pred[i]["score"]))  # stable: ties keep input order
    scores = np.array([float(pred[i]["score"]) for i in order], dtype=np.float64)
    is_tp = np.zeros(len(order), dtype=bool)
    if not order or not gt:
        return scores, is_tp
    iou = _iou(_boxes([pred[i] for i in order]), _boxes(gt))
    free = np.ones(len(gt), dtype=bool)
    for k in range(len(order)):
        cand = np.where(free, iou[k], -1.0)
        j = int(np.argmax(cand))
        if cand[j] > iou_threshold:
            is_tp[k] = True
            free[j] = False
    return scores, is_tp


def _by_class(items: Sequence[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {h: [] for h in HAND_CLASSES}
    for d in items:
        out[d["hand"]].append(d)
    return out


def centre_px(box: Sequence[float], image_size: tuple[int, int]) -> np.ndarray:
    """(2,) centre of an xyxy ``box`` given in pixels of an image of ``image_size`` (W, H), in the 1280×720 plane
    where every distance is reported (SPEC §5)."""
    b = np.asarray(box, dtype=np.float64).reshape(-1)
    w, h = image_size
    sx, sy = REFERENCE_SIZE[0] / w, REFERENCE_SIZE[1] / h
    return np.array([(b[0] + b[2]) / 2 * sx, (b[1] + b[3]) / 2 * sy])


# ------------------------------------------------------------------------------------------ summaries


def summarize(values: Sequence[float]) -> dict:
    """``{"mean", "std", "n"}`` of ``values``; empty → mean = std = NaN, n = 0."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {"mean": math.nan, "std": math.nan, "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std(ddof=STD_DDOF)), "n": int(v.size)}


def _prf(tp: int, fp: int, fn: int) -> tuple[float, float, float] | None:
    """Percent P, R, F of pooled counts; None when there is nothing to measure (no predictions, no GT)."""
    if tp + fp + fn == 0:
        return None
    p = 100.0 * tp / (tp + fp) if tp + fp else 0.0
    r = 100.0 * tp / (tp + fn) if tp + fn else 0.0
    f = 2 * p * r / (p + r) if p + r else 0.0
    return p, r, f


def evaluate(records: Sequence[FrameRecord], iou_threshold: float = 0.5) -> dict:
    """SPEC §5 metrics of ``records`` (predictions already thresholded / one box per class).

    Returns ``{"metrics": {precision, recall, f_measure, dist_all, dist_right},
    "metrics_per_class": {hand: {precision, recall, f_measure, dist}}, "counts": {tp, fp, fn},
    "n_frames", "n_clips"}``, every metric a ``{"mean", "std", "n"}`` dict (P/R/F in percent, n = clips;
    distances in 1280×720 pixels, n = pairs).
    """
    # counts[clip][hand] = [tp, fp, fn]
    counts: dict[str, dict[str, list[int]]] = {}
    dists: dict[str, list[float]] = {h: [] for h in HAND_CLASSES}
    for r in records:
        _check_record(r)
        clip = counts.setdefault(r.clip_id, {h: [0, 0, 0] for h in HAND_CLASSES})
        pred, gt = _by_class(r.pred), _by_class(r.gt)
        for hand in HAND_CLASSES:
            _, is_tp = _match_class(pred[hand], gt[hand], iou_threshold)
            tp = int(is_tp.sum())
            c = clip[hand]
            c[0] += tp
            c[1] += len(is_tp) - tp
            c[2] += len(gt[hand]) - tp
        for hand, d in _class_distances(pred, gt, r.image_size).items():
            dists[hand].append(d)

    def clip_prf(hands: Sequence[str]) -> list[tuple[float, float, float]]:
        out = []
        for clip in counts.values():
            tp, fp, fn = (sum(clip[h][k] for h in hands) for k in range(3))
            v = _prf(tp, fp, fn)
            if v is not None:
                out.append(v)
        return out

    def prf_summaries(vals: list[tuple[float, float, float]]) -> dict:
        arr = np.array(vals, dtype=np.float64).reshape(-1, 3)
        return {k: summarize(arr[:, i]) for i, k in enumerate(("precision", "recall", "f_measure"))}

    metrics = prf_summaries(clip_prf(HAND_CLASSES))
    metrics["dist_all"] = summarize([d for h in HAND_CLASSES for d in dists[h]])
    metrics["dist_right"] = summarize(dists["my_right"])
    per_class = {}
    for hand in HAND_CLASSES:
        per_class[hand] = prf_summaries(clip_prf([hand]))
        per_class[hand]["dist"] = summarize(dists[hand])
    totals = [sum(c[h][k] for c in counts.values() for h in HAND_CLASSES) for k in range(3)]
    return {
        "metrics": metrics,
        "metrics_per_class": per_class,
        "counts": dict(zip(("tp", "fp", "fn"), totals)),
        "n_frames": len(records),
        "n_clips": len(counts),
    }


def _class_distances(pred: Mapping[str, list[dict]], gt: Mapping[str, list[dict]],
                     image_size: tuple[int, int]) -> dict[str, float]:
    """Per class present in both ``pred`` and ``gt`` (box dicts grouped by :func:`_by_class`): the centre distance
    :func:`evaluate` counts, from the top-scoring prediction to the nearest ground truth."""
    out = {}
    for hand in HAND_CLASSES:
        if pred[hand] and gt[hand]:
            best = max(pred[hand], key=lambda d: float(d["score"]))  # max keeps the first of equal scores
            gcs = np.stack([centre_px(g["box"], image_size) for g in gt[hand]])
            out[hand] = float(np.min(np.linalg.norm(gcs - centre_px(best["box"], image_size), axis=1)))
    return out


def paired_distances(a: Sequence[FrameRecord], b: Sequence[FrameRecord],
                     names: tuple[str, str] = ("a", "b")) -> dict:
    """Centre distances of two methods on the same (frame, class) pairs only: those where the ground truth and
    *both* methods have the class. SPEC §5's distance counts each method on its own pairs, so a method that
    predicts more (harder) hands is judged on more frames; this diagnostic removes that difference.

    ``a`` and ``b`` are thresholded records of the same frames (matched by clip and frame). Returns
    ``{"dist_all": {names[0]: summary, names[1]: summary}, "dist_right": {...}}`` (summaries as in :func:`evaluate`;
    both sides always have the same ``n``).
    """
    other = {(r.clip_id, r.frame): r for r in b}
    pairs: dict[str, list[tuple[float, float]]] = {h: [] for h in HAND_CLASSES}
    for ra in a:
        rb = other.get((ra.clip_id, ra.frame))
        if rb is None:
            raise KeyError(f"paired_distances: clip {ra.clip_id!r} frame {ra.frame} is missing from the second method")
        da = _class_distances(_by_class(ra.pred), _by_class(ra.gt), ra.image_size)
        db = _class_distances(_by_class(rb.pred), _by_class(rb.gt), rb.image_size)
        for hand in da.keys() & db.keys():
            pairs[hand].append((da[hand], db[hand]))

    def side(hands: Sequence[str], i: int) -> dict:
        return summarize([p[i] for h in hands for p in pairs[h]])

    return {key: {names[0]: side(hands, 0), names[1]: side(hands, 1)}
            for key, hands in (("dist_all", HAND_CLASSES), ("dist_right", ("my_right",)))}


# ------------------------------------------------------------------------------------ threshold choice


def threshold_curve(
    raw: Sequence[FrameRecord], candidates: Sequence[float] | None = None, iou_threshold: float = 0.5
) -> list[tuple[float, float]]:
    """``[(threshold, mean F-measure over clips)]`` for each candidate, ascending.

    ``raw`` are records whose ``pred`` holds *all* candidate detections of the frame (any number per class).
    The result equals ``evaluate(apply_threshold(raw, t))["metrics"]["f_measure"]["mean"]`` (an undefined mean
    counts as 0), computed in one pass: one-box-per-class always picks a class's top-scoring detection, and the
    threshold only decides whether it is kept.
    """
    cands = sorted({float(c) for c in (DEFAULT_THRESHOLD_CANDIDATES if candidates is None else candidates)})
    if not cands:
        raise ValueError("threshold_curve: no candidate thresholds")
    clip_ids: dict[str, int] = {}
    clip, score, hit, n_gt = [], [], [], []  # one entry per (frame, class)
    for r in raw:
        _check_record(r)
        c = clip_ids.setdefault(r.clip_id, len(clip_ids))
        pred, gt = _by_class(r.pred), _by_class(r.gt)
        for hand in HAND_CLASSES:
            top = select_predictions(pred[hand], -math.inf)
            _, is_tp = _match_class(top, gt[hand], iou_threshold)
            clip.append(c)
            score.append(top[0]["score"] if top else -math.inf)
            hit.append(bool(is_tp[0]) if top else False)
            n_gt.append(len(gt[hand]))
    clip_a, score_a = np.array(clip, dtype=np.int64), np.array(score, dtype=np.float64)
    hit_a, n_gt_a = np.array(hit, dtype=bool), np.array(n_gt, dtype=np.int64)
    n_clips = len(clip_ids)
    out = []
    for t in cands:
        kept = score_a >= t
        tp = np.bincount(clip_a, weights=kept & hit_a, minlength=n_clips)
        fp = np.bincount(clip_a, weights=kept & ~hit_a, minlength=n_clips)
        fn = np.bincount(clip_a, weights=n_gt_a, minlength=n_clips) - tp
        fs = [v[2] for v in (_prf(int(a), int(b), int(d)) for a, b, d in zip(tp, fp, fn)) if v is not None]
        out.append((t, float(np.mean(fs)) if fs else 0.0))
    return out


def choose_score_threshold(
    raw: Sequence[FrameRecord], candidates: Sequence[float] | None = None, iou_threshold: float = 0.5
) -> float:
    """The candidate threshold with the highest mean F-measure on ``raw`` (the validation frames).

    ``raw``: records with all candidate detections in ``pred`` (see :func:`threshold_curve`); ``candidates``
    defaults to :data:`DEFAULT_THRESHOLD_CANDIDATES`. Ties go to the lowest threshold.
    """
    curve = threshold_curve(raw, candidates, iou_threshold)
    best_t, best_f = curve[0]
    for t, f in curve[1:]:
        if f > best_f:  # strict: a tie keeps the lower threshold
            best_t, best_f = t, f
    return best_t


# ------------------------------------------------------------------------------------------ no motion


def no_motion_records(
    targets: Sequence[FrameRecord], detections: Mapping[tuple[str, int], list[dict]]
) -> list[FrameRecord]:
    """The no-motion reference (SPEC §5): today's detections used as the future.

    ``targets`` are the method's records (clip, t, t+Δ, size, GT of t+Δ); ``detections[(clip_id, t)]`` are the
    (thresholded, one-per-class) detections on frame ``t`` itself. Returns the same records with ``pred``
    replaced by those detections, so both are judged on the same frames against the same ground truth.
    """
    out = []
    for r in targets:
        key = (r.clip_id, r.frame)
        if key not in detections:
            raise KeyError(f"no_motion_records: no current-frame detections for clip {r.clip_id!r} frame {r.frame}")
        out.append(replace(r, pred=list(detections[key])))
    return out


# ---------------------------------------------------------------------------------------------- mAP


def _voc_ap(recall: np.ndarray, precision: np.ndarray) -> float:
    """All-point interpolated AP (VOC 2010+) of a PR curve (both (M,), recall ascending)."""
    mrec = np.concatenate([[0.0], recall, [1.0]])
    mpre = np.concatenate([[0.0], precision, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    i = np.flatnonzero(mrec[1:] != mrec[:-1])
    return float(np.sum((mrec[i + 1] - mrec[i]) * mpre[i + 1]))


def map50(records: Sequence[FrameRecord], iou_threshold: float = 0.5) -> dict:
    """VOC-style all-point AP at IoU > ``iou_threshold`` per class, pooled over all frames, and their mean.

    Pass records with all detections (not thresholded) for a meaningful curve. Returns
    ``{"map50": float, "ap_per_class": {hand: float}}`` (fractions in 0..1); a class without ground truth
    has AP NaN and is left out of the mean (NaN when no class has any).
    """
    scores: dict[str, list[np.ndarray]] = {h: [] for h in HAND_CLASSES}
    tps: dict[str, list[np.ndarray]] = {h: [] for h in HAND_CLASSES}
    n_gt = {h: 0 for h in HAND_CLASSES}
    for r in records:
        _check_record(r)
        pred, gt = _by_class(r.pred), _by_class(r.gt)
        for h in HAND_CLASSES:
            s, t = _match_class(pred[h], gt[h], iou_threshold)
            scores[h].append(s)
            tps[h].append(t)
            n_gt[h] += len(gt[h])
    ap = {}
    for h in HAND_CLASSES:
        if n_gt[h] == 0:
            ap[h] = math.nan
            continue
        s = np.concatenate(scores[h]) if scores[h] else np.zeros(0)
        t = np.concatenate(tps[h]) if tps[h] else np.zeros(0, dtype=bool)
        order = np.argsort(-s, kind="stable")
        tp_cum = np.cumsum(t[order])
        fp_cum = np.cumsum(~t[order])
        rec = tp_cum / n_gt[h]
        prec = tp_cum / np.maximum(tp_cum + fp_cum, 1)
        ap[h] = _voc_ap(rec, prec) if len(s) else 0.0
    vals = [v for v in ap.values() if not math.isnan(v)]
    return {"map50": float(np.mean(vals)) if vals else math.nan, "ap_per_class": ap}


# ------------------------------------------------------------------------------------- output helpers


def _fmt(m: Mapping | None) -> str:
    if not m or m.get("mean") is None or (isinstance(m["mean"], float) and math.isnan(m["mean"])):
        return "n/a"
    std = m.get("std")
    std_s = "n/a" if std is None or (isinstance(std, float) and math.isnan(std)) else f"{std:.2f}"
    return f"{m['mean']:.2f} ± {std_s}"


def format_table(rows: Mapping[str, Mapping]) -> str:
    """A plain-text table ``method | P | R | F | dist all | dist right`` with ``mean ± std`` cells.

    ``rows`` maps a method name to either an :func:`evaluate` result or its ``"metrics"`` dict
    (also accepts ``null`` means read back from JSON).
    """
    header = ["method", "P", "R", "F", "dist all", "dist right"]
    lines = [header]
    for name, res in rows.items():
        m = res.get("metrics", res)
        lines.append([str(name)] + [_fmt(m.get(k)) for k in METRIC_KEYS])
    widths = [max(len(row[i]) for row in lines) for i in range(len(header))]
    out = [" | ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in lines]
    out.insert(1, "-+-".join("-" * w for w in widths))
    return "\n".join(out)
