"""SPEC §5/§8 metrics on hand-made boxes with known answers."""

import json
import math

import numpy as np
import pytest
import torch

from ego_lightning.evaluation import (
    FrameRecord,
    choose_score_threshold,
    evaluate,
    format_table,
    json_safe,
    map50,
    no_motion_records,
    one_box_per_class,
    paired_distances,
    read_predictions,
    recompute_metrics,
    threshold_curve,
    write_predictions,
)

SQ = [0.0, 0.0, 10.0, 10.0]


def P(hand, box, score=0.9):
    return {"hand": hand, "box": list(box), "score": score}


def G(hand, box):
    return {"hand": hand, "box": list(box)}


def rec(pred, gt, clip="c0", frame=0, size=(1280, 720)):
    return FrameRecord(clip_id=clip, frame=frame, target_frame=frame + 30, image_size=size, pred=pred, gt=gt)


def m(res, key):
    return res["metrics"][key]


# ------------------------------------------------------------------------------------------- P / R / F


def test_known_tp_fp_fn_case():
    far = [100, 100, 110, 110]
    records = [
        # my_left right (TP); my_right predicted in the wrong place (FP + FN)
        rec([P("my_left", SQ), P("my_right", far)], [G("my_left", SQ), G("my_right", [20, 20, 30, 30])], frame=0),
        # my_left right (TP); your_left and your_right missed (2 FN)
        rec([P("my_left", SQ)], [G("my_left", SQ), G("your_left", far), G("your_right", [200, 0, 210, 10])], frame=1),
    ]
    res = evaluate(records)
    assert res["counts"] == {"tp": 2, "fp": 1, "fn": 3}
    assert m(res, "precision")["mean"] == pytest.approx(200 / 3)
    assert m(res, "recall")["mean"] == pytest.approx(40.0)
    assert m(res, "f_measure")["mean"] == pytest.approx(50.0)
    assert m(res, "f_measure")["n"] == 1 and m(res, "f_measure")["std"] == 0.0
    pc = res["metrics_per_class"]
    assert pc["my_left"]["f_measure"]["mean"] == pytest.approx(100.0)
    assert pc["my_right"]["precision"]["mean"] == 0.0
    assert pc["your_left"]["recall"]["mean"] == 0.0 and pc["your_left"]["precision"]["mean"] == 0.0


def test_iou_exactly_half_is_not_a_true_positive():
    half = [0, 0, 10, 5]  # IoU with SQ = 50 / 100 = 0.5
    res = evaluate([rec([P("my_left", half)], [G("my_left", SQ)])])
    assert res["counts"] == {"tp": 0, "fp": 1, "fn": 1}
    just_over = [0, 0, 10, 5.01]
    assert evaluate([rec([P("my_left", just_over)], [G("my_left", SQ)])])["counts"]["tp"] == 1


def test_one_gt_cannot_match_two_predictions():
    res = evaluate([rec([P("my_left", SQ, 0.9), P("my_left", [0, 0, 10, 9], 0.8)], [G("my_left", SQ)])])
    assert res["counts"] == {"tp": 1, "fp": 1, "fn": 0}
    assert m(res, "precision")["mean"] == pytest.approx(50.0)
    assert m(res, "recall")["mean"] == pytest.approx(100.0)


def test_class_must_match():
    res = evaluate([rec([P("your_left", SQ)], [G("my_left", SQ)])])
    assert res["counts"] == {"tp": 0, "fp": 1, "fn": 1}
    assert m(res, "f_measure")["mean"] == 0.0


def test_per_clip_mean_and_std_not_pooled():
    perfect = rec([P("my_left", SQ)], [G("my_left", SQ)], clip="a")
    wrong = [rec([P("my_right", [50, 50, 60, 60])], [G("my_right", SQ)], clip="b", frame=f) for f in range(3)]
    res = evaluate([perfect] + wrong)
    f = m(res, "f_measure")
    # per clip: 100 and 0 → 50 ± 50 (population std); pooled counts would give F = 25
    assert (f["mean"], f["std"], f["n"]) == (pytest.approx(50.0), pytest.approx(50.0), 2)
    assert res["n_clips"] == 2 and res["n_frames"] == 4


def test_edge_cases_empty_clip_and_no_predictions():
    nothing = rec([], [], clip="empty")  # nothing to measure: left out
    silent = rec([], [G("my_left", SQ)], clip="silent")  # GT but no predictions: P = R = F = 0
    res = evaluate([nothing, silent])
    for k in ("precision", "recall", "f_measure"):
        assert m(res, k) == {"mean": 0.0, "std": 0.0, "n": 1}
    empty = evaluate([])
    assert math.isnan(m(empty, "f_measure")["mean"]) and m(empty, "f_measure")["n"] == 0


# ------------------------------------------------------------------------------------------- distances


def test_distance_only_where_both_present_and_right_hand_only():
    records = [
        rec([], [G("my_right", SQ)], frame=0),  # only GT
        rec([P("my_right", SQ)], [], frame=1),  # only prediction
        rec([P("my_right", [3, 4, 13, 14])], [G("my_right", SQ)], frame=2),  # offset (3, 4) → 5 px
        rec([P("my_left", [30, 40, 40, 50])], [G("my_left", SQ)], frame=3),  # offset (30, 40) → 50 px
    ]
    res = evaluate(records)
    assert m(res, "dist_right") == {"mean": pytest.approx(5.0), "std": pytest.approx(0.0), "n": 1}
    assert m(res, "dist_all") == {"mean": pytest.approx(27.5), "std": pytest.approx(22.5), "n": 2}
    assert res["metrics_per_class"]["my_left"]["dist"]["mean"] == pytest.approx(50.0)
    assert res["metrics_per_class"]["your_left"]["dist"]["n"] == 0


def test_paired_distances_count_only_pairs_both_methods_have():
    gt = [G("my_right", SQ), G("your_left", [100, 100, 110, 110])]
    a = [rec([P("my_right", [3, 4, 13, 14]), P("your_left", [100, 400, 110, 410])], gt, frame=0),
         rec([P("my_right", [6, 8, 16, 18])], gt, frame=1)]
    b = [rec([P("my_right", [0, 1, 10, 11])], gt, frame=0),  # no your_left: that pair is left out
         rec([P("my_right", [30, 40, 40, 50])], gt, frame=1)]
    # SPEC §5 counts a's far your_left pair (300 px) in its dist_all; the paired view drops it
    assert m(evaluate(a), "dist_all")["n"] == 3 and m(evaluate(b), "dist_all")["n"] == 2
    res = paired_distances(a, b)
    assert res["dist_all"]["a"]["n"] == res["dist_all"]["b"]["n"] == 2
    assert res["dist_all"]["a"]["mean"] == pytest.approx(7.5) and res["dist_all"]["b"]["mean"] == pytest.approx(25.5)
    assert res["dist_right"]["a"]["mean"] == pytest.approx(7.5)
    with pytest.raises(KeyError, match="frame 1"):
        paired_distances(a, b[:1])


def test_distance_is_scaled_to_1280x720():
    shifted = [10, 0, 20, 10]  # 10 px to the right
    small = evaluate([rec([P("my_right", shifted)], [G("my_right", SQ)], size=(640, 360))])
    assert m(small, "dist_right")["mean"] == pytest.approx(20.0)
    # anisotropic: x ×1 and y ×2 on a 1280×360 clip
    down = [0, 10, 10, 20]
    wide = evaluate([rec([P("my_right", down)], [G("my_right", SQ)], size=(1280, 360))])
    assert m(wide, "dist_right")["mean"] == pytest.approx(20.0)
    wide_x = evaluate([rec([P("my_right", shifted)], [G("my_right", SQ)], size=(1280, 360))])
    assert m(wide_x, "dist_right")["mean"] == pytest.approx(10.0)


# ------------------------------------------------------------------------------------- box selection


def test_one_box_per_class_keeps_best_above_threshold():
    boxes = torch.tensor([[0, 0, 1, 1], [0, 0, 2, 2], [0, 0, 3, 3], [0, 0, 4, 4], [0, 0, 5, 5]], dtype=torch.float32)
    scores = torch.tensor([0.7, 0.9, 0.4, 0.5, 0.49])
    labels = torch.tensor([1, 1, 2, 3, 4])
    out = one_box_per_class(boxes, scores, labels, 0.5)
    assert [d["hand"] for d in out] == ["my_left", "your_left"]  # my_right 0.4 and your_right 0.49 dropped
    assert out[0]["box"] == [0, 0, 2, 2] and out[0]["score"] == pytest.approx(0.9)
    assert out[1]["score"] == pytest.approx(0.5)  # score == threshold is kept
    assert one_box_per_class(np.zeros((0, 4)), np.zeros(0), np.zeros(0, int), 0.5) == []
    with pytest.raises(ValueError, match="labels"):
        one_box_per_class(boxes, scores, torch.tensor([0, 1, 2, 3, 4]), 0.5)


def test_threshold_choice_picks_known_best_and_lower_on_tie():
    # a right my_left at 0.8 and a spurious your_left at 0.3
    raw = [rec([P("my_left", SQ, 0.8), P("your_left", [50, 50, 60, 60], 0.3)], [G("my_left", SQ)])]
    curve = dict(threshold_curve(raw, [0.1, 0.5, 0.9]))
    assert curve[0.1] == pytest.approx(200 / 3) and curve[0.5] == pytest.approx(100.0) and curve[0.9] == 0.0
    assert choose_score_threshold(raw, [0.9, 0.1, 0.5]) == 0.5
    assert choose_score_threshold(raw, [0.6, 0.4, 0.5]) == 0.4  # all give F = 100: the lowest wins


# ------------------------------------------------------------------------------------------------ mAP


def test_map50_voc_all_point():
    raw = [
        rec([P("my_left", SQ, 0.9), P("my_left", [50, 50, 60, 60], 0.8)], [G("my_left", SQ)], frame=0),
        rec([P("my_left", SQ, 0.7)], [G("my_left", SQ)], frame=1),
    ]
    res = map50(raw)
    # PR points: (R .5, P 1), (.5, .5), (1, 2/3) → AP = .5 * 1 + .5 * 2/3
    assert res["ap_per_class"]["my_left"] == pytest.approx(0.5 + 1 / 3)
    assert math.isnan(res["ap_per_class"]["my_right"])
    assert res["map50"] == pytest.approx(0.5 + 1 / 3)


# ----------------------------------------------------------------------------------- files and output


def _clip_records():
    gt = {
        ("c0", 30): [G("my_left", SQ), G("my_right", [20, 20, 40, 40])],
        ("c0", 31): [G("your_right", [100.5, 50.25, 140.125, 90])],
        ("c1", 30): [G("my_right", SQ)],
    }
    method = [
        FrameRecord("c0", 0, 30, (640, 360), [P("my_left", [1, 1, 10, 10], 0.77), P("my_right", [0, 0, 5, 5], 0.61)],
                    gt[("c0", 30)]),
        FrameRecord("c0", 1, 31, (640, 360), [P("your_right", [100, 50, 140, 91], 0.123456789)], gt[("c0", 31)]),
        FrameRecord("c1", 0, 30, (1280, 720), [], gt[("c1", 30)]),
    ]
    detections = {("c0", 0): [P("my_left", SQ, 0.99)], ("c0", 1): [], ("c1", 0): [P("my_right", [2, 2, 12, 12])]}
    return method, no_motion_records(method, detections), gt


def test_no_motion_records_keep_frames_and_gt():
    method, nm, _ = _clip_records()
    assert [(r.clip_id, r.frame, r.target_frame) for r in nm] == [(r.clip_id, r.frame, r.target_frame) for r in method]
    assert nm[0].gt == method[0].gt and nm[0].pred == [P("my_left", SQ, 0.99)]
    with pytest.raises(KeyError, match="c9"):
        no_motion_records([FrameRecord("c9", 0, 30, (1280, 720), [], [])], {})


def test_jsonl_round_trip_and_recompute(tmp_path):
    method, nm, gt = _clip_records()
    path = write_predictions(tmp_path / "predictions" / "test.jsonl", method, nm)
    lines = read_predictions(path)
    assert len(lines) == 3 and lines[0]["image_size"] == [640, 360]
    assert lines[1]["method"][0]["score"] == 0.123456789 and lines[2]["no_motion"][0]["hand"] == "my_right"
    again = recompute_metrics(path, gt)
    assert json_safe(again["method"]) == json_safe(evaluate(method))
    assert json_safe(again["no_motion"]) == json_safe(evaluate(nm))
    # a callable loader works the same
    assert json_safe(recompute_metrics(path, lambda c, f: gt[(c, f)])["method"]) == json_safe(evaluate(method))
    # leftover temp files: none
    assert sorted(p.name for p in path.parent.iterdir()) == ["test.jsonl"]


def test_bad_predictions_file_names_line_and_field(tmp_path):
    bad = tmp_path / "test.jsonl"
    bad.write_text(json.dumps({"clip_id": "c", "frame": 0, "target_frame": 30, "method": [], "no_motion": []}) + "\n")
    with pytest.raises(ValueError, match=r"test\.jsonl:1.*image_size"):
        read_predictions(bad)


def test_nan_becomes_null_in_json_and_table():
    res = evaluate([rec([P("my_left", [50, 50, 60, 60])], [G("my_left", SQ)])])
    empty = evaluate([rec([], [G("my_left", SQ)])])
    text = json.dumps(json_safe(empty), allow_nan=False)
    back = json.loads(text)
    assert back["metrics"]["dist_all"] == {"mean": None, "std": None, "n": 0}
    table = format_table({"ours": res, "empty (from json)": back})
    assert "method" in table.splitlines()[0] and "dist right" in table.splitlines()[0]
    assert "0.00 ± 0.00" in table and "n/a" in table
    assert len(table.splitlines()) == 4


def test_threshold_curve_equals_evaluate_on_random_frames():
    from ego_lightning.classes import HAND_CLASSES
    from ego_lightning.evaluation import apply_threshold

    rng = np.random.default_rng(0)
    raw = []
    for c in range(3):
        for f in range(8):
            gt = [G(h, [x := rng.uniform(0, 300), y := rng.uniform(0, 200), x + 40, y + 40])
                  for h in HAND_CLASSES if rng.uniform() < 0.7]
            pred = [P(HAND_CLASSES[rng.integers(4)],
                      [x := rng.uniform(0, 300), y := rng.uniform(0, 200), x + 40, y + 40],
                      float(rng.uniform())) for _ in range(rng.integers(0, 4))]
            pred += [P(g["hand"], np.add(g["box"], rng.normal(0, 8, 4)).tolist(), float(rng.uniform())) for g in gt]
            raw.append(rec(pred, gt, clip=f"c{c}", frame=f))
    cands = [0.1, 0.3, 0.5, 0.7, 0.9]
    curve = threshold_curve(raw, cands)
    assert len({round(f, 6) for _, f in curve}) >= 3  # the thresholds really change the answer
    for t, f in curve:
        assert f == pytest.approx(evaluate(apply_threshold(raw, t))["metrics"]["f_measure"]["mean"])
