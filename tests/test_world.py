"""The synthetic egocentric world (SPEC §3): determinism, random access, labels that match the picture,
where hands come from, the partner's approach, EgoHands-like coverage, odd image sizes."""

from __future__ import annotations

import dataclasses
import itertools
import json

import cv2
import numpy as np
import pytest

from ego_lightning.classes import HAND_CLASSES, TASKS
from ego_lightning.world import (
    ACTIVITIES,
    GENERATOR_VERSION,
    LOCATIONS,
    HandPose,
    SceneState,
    TableLook,
    make_egohands_video,
    make_interaction_clip,
    render_state,
)
from ego_lightning.world import render as render_mod
from ego_lightning.world.tasks import CLEAR_SWEEP

SIZE = (256, 144)


def _mask(poly: np.ndarray, size) -> np.ndarray:
    m = np.zeros((size[1], size[0]), np.uint8)
    cv2.fillPoly(m, [np.round(poly).astype(np.int32)], 1)
    return m.astype(bool)


def _overlaps(a: np.ndarray, b: np.ndarray) -> bool:
    return bool((a.min(0) < b.max(0)).all() and (b.min(0) < a.max(0)).all())


def test_version_and_constants():
    assert isinstance(GENERATOR_VERSION, str) and GENERATOR_VERSION
    assert ACTIVITIES == ("CARDS", "CHESS", "JENGA", "PUZZLE")
    assert LOCATIONS == ("COURTYARD", "LIVINGROOM", "OFFICE")


@pytest.mark.parametrize("make", [
    lambda s: make_interaction_clip(s, "push_trivet", 60, SIZE),
    lambda s: make_interaction_clip(s, "clear_table", 60, SIZE),
    lambda s: make_egohands_video(s, "CARDS", "OFFICE", 60, SIZE),
])
def test_same_seed_same_bytes_other_seed_differs(make):
    a, b, c = make(7), make(7), make(8)
    for t in (0, 31, 59):
        fa, fb, fc = a.frame(t), b.frame(t), c.frame(t)
        assert fa.image.dtype == np.uint8 and fa.image.shape == (SIZE[1], SIZE[0], 3)
        assert fa.image.tobytes() == fb.image.tobytes()
        assert fa.polygons.keys() == fb.polygons.keys()
        for k in fa.polygons:
            assert fa.polygons[k].dtype == np.float32 and fa.polygons[k].shape[1] == 2
            np.testing.assert_array_equal(fa.polygons[k], fb.polygons[k])
        assert fa.context == fb.context
        assert json.loads(json.dumps(fa.context)) == fa.context  # JSON-able as promised
        assert fa.image.tobytes() != fc.image.tobytes()


def test_random_access_equals_sequential_and_annotation_equals_frame():
    ep = make_interaction_clip(3, "clear_table", 90, SIZE)
    seq = [ep.frame(t) for t in range(0, 90, 7)]
    order = list(range(0, 90, 7))
    rng = np.random.default_rng(0)
    for i in rng.permutation(len(order)):
        t = order[i]
        again = make_interaction_clip(3, "clear_table", 90, SIZE).frame(t)  # a fresh episode, frame t first
        assert again.image.tobytes() == seq[i].image.tobytes()
        ann = ep.annotation(t)
        assert ann.polygons.keys() == seq[i].polygons.keys()
        for k in ann.polygons:
            np.testing.assert_array_equal(ann.polygons[k], seq[i].polygons[k])
        assert ann.context == seq[i].context


def test_annotation_draws_nothing(monkeypatch):
    def boom(*a, **k):
        raise AssertionError("annotation() must not draw")

    monkeypatch.setattr(render_mod, "_fill", boom)
    monkeypatch.setattr(render_mod, "background", boom)
    ep = make_egohands_video(1, "PUZZLE", "COURTYARD", 40, SIZE)
    assert ep.annotation(39).polygons
    with pytest.raises(AssertionError):
        ep.frame(0)


def _check_skin(ep, times):
    """Inside each (unoccluded) polygon the picture shows the hand's skin tone."""
    checked = 0
    for t in times:
        fr = ep.frame(t)
        st = ep.state(t)
        img = fr.image.astype(np.float64)
        for name, poly in fr.polygons.items():
            if any(_overlaps(poly, q) for k2, q in fr.polygons.items() if k2 != name):
                continue
            m = _mask(poly, ep.size)
            if m.sum() < 40:
                continue
            skin = np.array(st.hands[name].skin) * st.light_gain * np.array(st.light_tint)
            assert np.linalg.norm(img[m].mean(0) - skin) < 30, (t, name)
            assert (np.linalg.norm(img[m] - skin, axis=1) < 40).mean() > 0.8, (t, name)
            checked += 1
    return checked


def test_polygon_is_exactly_the_drawn_hand():
    """Paint the hands pure green on blue sleeves without noise/blur: the green region is the polygon."""
    green = (0, 255, 0)
    n = 0
    for seed, size in ((0, SIZE), (1, (640, 360))):
        ep = make_interaction_clip(seed, TASKS[seed], 60, size)
        for t in (10, 45):
            st = ep.state(t)
            hands = {k: (None if h is None
                         else dataclasses.replace(h, skin=green, sleeve=(0, 0, 255), bare_forearm=0.0))
                     for k, h in st.hands.items()}
            # no table objects: a green book would count as hand
            fr = render_state(dataclasses.replace(st, hands=hands, objects=[], noise=0.0, blur=0.0, light_gain=1.0,
                                                  light_tint=(1.0, 1.0, 1.0)), size)
            img = fr.image.astype(int)
            drawn = (img[..., 1] > 150) & (img[..., 0] < 110) & (img[..., 2] < 110)
            for name, poly in fr.polygons.items():
                if any(_overlaps(poly, q) for k2, q in fr.polygons.items() if k2 != name):
                    continue
                box = np.concatenate([np.floor(poly.min(0)), np.ceil(poly.max(0))]).astype(int)
                x0, y0 = np.maximum(box[:2] - 2, 0)
                x1, y1 = box[2] + 2, box[3] + 2
                m = _mask(poly, size)[y0:y1, x0:x1]
                d = drawn[y0:y1, x0:x1]
                iou = (m & d).sum() / max(1, (m | d).sum())
                assert iou > 0.8, (seed, t, name, iou)
                n += 1
    assert n >= 6


def test_polygons_lie_on_skin():
    n = 0
    for seed, task in ((0, "push_trivet"), (1, "clear_table")):
        ep = make_interaction_clip(seed, task, 90, SIZE)
        n += _check_skin(ep, range(0, 90, 15))
    n += _check_skin(make_egohands_video(2, "CHESS", "LIVINGROOM", 60, SIZE), range(0, 60, 20))
    assert n >= 20


def test_skin_at_large_size_and_camera_motion():
    ep = make_interaction_clip(5, "push_trivet", 60, (1280, 720))
    assert _check_skin(ep, [40]) >= 2


def test_my_hands_from_bottom_your_hands_from_top():
    for seed in range(3):
        ep = make_egohands_video(seed, ACTIVITIES[seed], LOCATIONS[seed], 90, SIZE)
        for t in range(0, 90, 10):
            ann = ep.annotation(t)
            for name, poly in ann.polygons.items():
                # The wrist end of the outline (first and last vertices) faces where the arm comes from.
                wrist = (poly[0] + poly[-1]) / 2
                centre = poly.mean(0)
                if name.startswith("my"):
                    assert wrist[1] > centre[1], (seed, t, name)
                    assert centre[1] > 0.4 * SIZE[1], (seed, t, name)
                else:
                    assert wrist[1] < centre[1], (seed, t, name)
                    assert centre[1] < 0.7 * SIZE[1], (seed, t, name)
    # The partner's hands appear from the top edge as they approach.
    for seed in range(4):
        ep = make_interaction_clip(seed, TASKS[seed % 2], 90, SIZE)
        first = next(t for t in range(90) if "your_right" in ep.annotation(t).polygons)
        assert ep.annotation(first).polygons["your_right"][:, 1].min() < 0.25 * SIZE[1]
        assert {"my_left", "my_right"} <= ep.annotation(0).polygons.keys()


def test_partner_grows_and_cue_inside_clip():
    for seed in range(6):
        task = TASKS[seed % 2]
        n = 90 + 30 * seed
        ep = make_interaction_clip(seed, task, n, SIZE, arrives=True)
        info = ep.info
        assert info["approach"] != "pass_by"
        assert 0 < info["cue_frame"] <= info["reach_frame"] < info["action_end_frame"]
        assert info["reach_frame"] < 0.8 * n  # my action starts inside the clip, short ones included
        assert ep.annotation(0).context["partner"] is None
        scales = [ep.annotation(t).context["partner"] for t in range(n)]
        seen = [t for t, p in enumerate(scales) if p is not None]
        assert seen and seen[0] < info["cue_frame"]
        assert max(p["scale"] for p in scales if p) > 1.2 * scales[seen[0]]["scale"]
        assert scales[info["cue_frame"]]["scale"] >= scales[seen[0]]["scale"]
        assert scales[info["cue_frame"]]["carry"] == ("box" if task == "clear_table" else "pan")
        assert 2 <= len(ep.annotation(0).context["objects"]) <= 6
        # Before the partner comes into view my right hand idles near its rest position.
        c = [ep.annotation(t).polygons["my_right"].mean(0) for t in range(seen[0])]
        if c:
            assert np.ptp(np.array(c), axis=0).max() < 0.12 * SIZE[0]


def _partner_centre(ann) -> np.ndarray | None:
    """Mean centre of the partner's visible hands' boxes (what the boxes CSV shows of the partner)."""
    boxes = [b for k, b in ann.boxes(SIZE).items() if k.startswith("your")]
    return None if not boxes else np.mean([(b[:2] + b[2:]) / 2 for b in boxes], axis=0)


def test_approaches_vary_and_one_frame_does_not_tell_whether_the_partner_comes_or_goes():
    """World version 2 (SPEC §3): four kinds of approach; a partner who passes by or turns back shows, at some frame,
    the same hand boxes as on their way in, while my right hand's future 30 frames later differs."""
    from ego_lightning.world.partner import APPROACHES

    kinds = {make_interaction_clip(s, TASKS[s % 2], 180, SIZE).info["approach"] for s in range(40)}
    assert kinds == set(APPROACHES)
    assert "pass_by" not in {make_interaction_clip(s, TASKS[s % 2], 180, SIZE, arrives=True).info["approach"]
                             for s in range(40)}
    found = 0
    for s in range(60):
        ep = make_interaction_clip(s, TASKS[s % 2], 200, SIZE)
        if ep.info["approach"] not in ("return", "pass_by"):
            continue
        anns = [ep.annotation(t) for t in range(200)]
        centre = [_partner_centre(a) for a in anns]
        mine = [a.polygons["my_right"].mean(0) if "my_right" in a.polygons else None for a in anns]
        for t1, t2 in itertools.combinations(range(10, 170), 2):
            if t2 - t1 < 15 or any(v is None for v in (centre[t1], centre[t2], centre[t1 + 3], centre[t2 + 3],
                                                            mine[t1], mine[t2], mine[t1 + 30], mine[t2 + 30])):
                continue
            same_now = np.linalg.norm(centre[t1] - centre[t2]) < 3 and np.linalg.norm(mine[t1] - mine[t2]) < 8
            coming, going = centre[t1 + 3][1] - centre[t1][1], centre[t2 + 3][1] - centre[t2][1]
            if same_now and coming * going < 0 and np.linalg.norm(mine[t1 + 30] - mine[t2 + 30]) > 0.06 * SIZE[0]:
                found += 1
                break
    assert found >= 2


def test_my_hands_wait_while_the_partner_stops_short_or_turns_away():
    """Stops and turns come before the go point: my right hand stays at rest until a coming partner passes it, later
    than the stop or the turn for a hesitant or returning partner, and for good when the partner passes by."""
    from ego_lightning.world.partner import GO_PROGRESS

    seen = set()
    for s in range(40):
        ep = make_interaction_clip(s, TASKS[s % 2], 220, SIZE)
        walk = ep._state_fn.__self__.walk
        kind, reach = ep.info["approach"], ep.info["reach_frame"]
        assert (reach is None) == (kind == "pass_by")
        xs = np.array([ep.annotation(t).polygons["my_right"].mean(0) for t in range(220)])
        still = np.linalg.norm(xs - xs[0], axis=1)[: 220 if reach is None else reach]
        assert still.max() < 0.04 * SIZE[0], (s, kind)
        prog = np.array([walk(t)[0] for t in range(220)])
        assert prog.max() < GO_PROGRESS or kind != "pass_by"
        if kind in ("hesitant", "return"):
            stop = int(np.argmax((prog[1:] <= prog[:-1] + 1e-6) & (prog[1:] > 0.55)))
            assert prog[stop] < GO_PROGRESS and stop < ep.info["cue_frame"], (s, kind)
            seen.add(kind)
    assert seen == {"hesitant", "return"}


def test_push_trivet_moves_trivet_to_partner_and_clear_table_clears_centre():
    for seed in range(3):
        ep = make_interaction_clip(seed, "push_trivet", 150, SIZE, arrives=True)
        first, last = ep.annotation(0).context, ep.annotation(149).context
        tri0 = next(o for o in first["objects"] if o["kind"] == "trivet")
        tri1 = next(o for o in last["objects"] if o["kind"] == "trivet")
        partner = last["partner"]
        assert tri1["y"] < tri0["y"] - 0.08 * SIZE[1]
        assert abs(tri1["x"] - partner["x"]) < abs(tri0["x"] - partner["x"]) + 0.05 * SIZE[0]
        assert abs(tri1["x"] / SIZE[0] - ep.info["partner_x"]) < 0.05  # where the partner heads for and stays
        ep = make_interaction_clip(seed, "clear_table", 150, SIZE, arrives=True)
        xs0 = [o["x"] for o in ep.annotation(0).context["objects"]]
        xs1 = [o["x"] for o in ep.annotation(149).context["objects"]]
        centre = lambda xs: sum(0.3 * SIZE[0] < x < 0.7 * SIZE[0] for x in xs)
        assert centre(xs1) < centre(xs0)


def test_my_hand_pushes_the_trivet_from_behind_on_the_line_to_where_it_goes():
    """World 2.3: while the trivet moves, my palm is behind it on the line from its destination through its centre
    (so a rod that does what the hand does pushes it there), not straight below it whatever the way."""
    worst, sideways = 1.0, 0
    for seed in range(8):
        ep = make_interaction_clip(seed, "push_trivet", 200, SIZE, arrives=True)
        trivet = [next(o for o in ep.state(t).objects if o.kind == "trivet") for t in range(200)]
        xy = np.array([[o.x * SIZE[0], o.y * SIZE[1]] for o in trivet])
        way = xy[-1] - xy[0]
        moving = [t for t in range(1, 200) if np.linalg.norm(xy[t] - xy[t - 1]) > 0.2]
        assert len(moving) > 10, seed
        way /= np.linalg.norm(way)
        sideways += abs(way[0]) > 0.3
        for t in moving:
            palm = ep.state(t).hands["my_right"]
            to_trivet = xy[t] - np.array([palm.x * SIZE[0], palm.y * SIZE[1]])
            worst = min(worst, float(to_trivet @ way / np.linalg.norm(to_trivet)))
    assert sideways >= 2  # some pushes go well to one side, where "below" and "behind" differ
    assert worst > 0.99, worst


def test_my_hand_sweeps_each_object_out_from_its_centre_side():
    """World 2.6: while an object I clear moves, the hand moving it is beside it on the image centre's side and level
    with it or above (so a rod doing what the hand does pushes it out), and a sweep that ends in the clip leaves the
    object beyond ``CLEAR_SWEEP["side_du"]`` of the width from the centre. 2.3's hand held each object from below and
    carried it to 0.125 / 0.875 of the width, which the robot's rod, led along that path, cannot do."""
    swept, finished = 0, 0
    for seed in range(6):
        ep = make_interaction_clip(seed, "clear_table", 240, SIZE, arrives=True)
        states = [ep.state(t) for t in range(ep.num_frames)]
        for i in range(len(states[0].objects)):
            xy = np.array([[s.objects[i].x, s.objects[i].y] for s in states])
            moving = [t for t in range(1, len(xy)) if np.abs(xy[t] - xy[t - 1]).sum() > 1e-4]
            if not moving:
                continue
            swept += 1
            sign = np.sign(xy[moving[-1], 0] - xy[0, 0])
            # the hand that moves it: the one it keeps its offset from
            name = min(("my_left", "my_right"), key=lambda k: np.ptp(
                [[xy[t, 0] - states[t].hands[k].x, xy[t, 1] - states[t].hands[k].y] for t in moving], axis=0).sum())
            for t in moving:
                palm = states[t].hands[name]
                assert (xy[t, 0] - palm.x) * sign > 0.01, (seed, i, t)  # on the centre side, clear of the middle
                assert palm.y < xy[t, 1] + 0.015, (seed, i, t)  # level with it or above, not below it
            if moving[-1] < len(xy) - 2:
                finished += 1
                assert abs(xy[-1, 0] - 0.5) > CLEAR_SWEEP["side_du"], (seed, i)
    assert swept >= 10 and finished >= 6, (swept, finished)


def test_every_class_appears_in_egohands_video():
    for i, activity in enumerate(ACTIVITIES):
        ep = make_egohands_video(i, activity, LOCATIONS[i % 3], 100, SIZE)
        counts = dict.fromkeys(HAND_CLASSES, 0)
        for t in range(0, 100, 2):
            for k in ep.annotation(t).polygons:
                counts[k] += 1
        assert all(c >= 10 for c in counts.values()), (activity, counts)


def test_egohands_motion_is_smooth_and_alive():
    ep = make_egohands_video(4, "PUZZLE", "OFFICE", 120, SIZE)
    centres = {k: [] for k in HAND_CLASSES}
    for t in range(120):
        polys = ep.annotation(t).polygons
        for k in HAND_CLASSES:
            centres[k].append(polys[k].mean(0) if k in polys else None)
    moved = 0
    for k, cs in centres.items():
        for a, b in itertools.pairwise(cs):
            if a is not None and b is not None:
                assert np.linalg.norm(b - a) < 0.06 * SIZE[0], k  # no jumps from frame to frame
        pts = np.array([c for c in cs if c is not None])
        moved += np.ptp(pts, axis=0).max() > 0.05 * SIZE[0]
    assert moved >= 3  # hands actually do something over 4 s


def test_hand_sizes_detectable_at_256x144():
    widths = []
    for seed in range(4):
        ep = make_egohands_video(seed, ACTIVITIES[seed], LOCATIONS[seed % 3], 60, SIZE)
        for t in range(0, 60, 6):
            for box in ep.annotation(t).boxes(SIZE).values():
                if box[3] < SIZE[1] - 1 and box[0] > 0 and box[2] < SIZE[0] - 1:  # not cut by the border
                    widths.append(box[2] - box[0])
    widths = np.array(widths)
    assert 15 <= np.median(widths) <= 45, np.median(widths)
    assert widths.min() >= 8 and widths.max() <= 70


@pytest.mark.parametrize("size", [(160, 160), (200, 120), (97, 131), (128, 72)])
def test_other_sizes(size):
    ep = make_interaction_clip(2, "push_trivet", 60, size)
    fr = ep.frame(50)
    assert fr.image.shape == (size[1], size[0], 3)
    assert {"my_left", "my_right"} <= fr.polygons.keys()
    for poly in fr.polygons.values():
        extent = poly.max(0) - poly.min(0)
        assert 0.04 * min(size) < extent.max() < 0.6 * max(size)
    eg = make_egohands_video(2, "JENGA", "COURTYARD", 30, size).frame(10)
    assert eg.image.shape == (size[1], size[0], 3)


def test_render_state_for_custom_scene():
    look = TableLook(location="OFFICE", texture="plain", table_rgb=(200, 200, 200))
    hand = HandPose(x=0.6, y=0.7, angle=0.0, scale=0.27, spread=0.5, skin=(200, 150, 120))
    st = SceneState(look=look, hands={"my_right": hand}, noise=0.0, blur=0.0)
    fr = render_state(st, (320, 180))
    poly = fr.polygons["my_right"]
    assert set(fr.polygons) == {"my_right"}
    c = poly.mean(0)
    assert abs(c[0] - 0.6 * 320) < 0.05 * 320 and abs(c[1] - 0.7 * 180) < 0.1 * 180
    # A pure shift of the camera moves picture and polygon alike.
    moved = render_state(dataclasses.replace(st, camera=dataclasses.replace(st.camera, dx=0.05)), (320, 180))
    np.testing.assert_allclose(moved.polygons["my_right"] - poly, [[16.0, 0.0]] * len(poly), atol=1e-3)
    assert _mask(moved.polygons["my_right"], (320, 180)).sum() > 200
    inside = moved.image[_mask(moved.polygons["my_right"], (320, 180))].mean(0)
    assert np.linalg.norm(inside - np.array([200, 150, 120])) < 25
    # Hands out of view are not labelled.
    gone = render_state(dataclasses.replace(st, hands={"my_right": dataclasses.replace(hand, y=1.6)}), (320, 180))
    assert gone.polygons == {}


def test_bad_arguments():
    with pytest.raises(ValueError, match="task"):
        make_interaction_clip(0, "juggle", 60, SIZE)
    with pytest.raises(ValueError, match="activity"):
        make_egohands_video(0, "POKER", "OFFICE", 60, SIZE)
    with pytest.raises(ValueError, match="location"):
        make_egohands_video(0, "CARDS", "MOON", 60, SIZE)
    with pytest.raises(ValueError, match="size"):
        make_interaction_clip(0, "push_trivet", 60, (8, 8))
    with pytest.raises(ValueError, match="num_frames"):
        make_interaction_clip(0, "push_trivet", 5, SIZE)
    ep = make_interaction_clip(0, "push_trivet", 60, SIZE)
    with pytest.raises(IndexError):
        ep.frame(60)
    with pytest.raises(IndexError):
        ep.annotation(-1)
    with pytest.raises(ValueError, match="hand class"):
        SceneState(look=TableLook(), hands={"left_hand": None})
