"""The simulated tasks, the robot camera, the episode loop, the perception and control adapters, the rollout entry
point and the sim-rollout callback (both through ``ego_lightning.sim.evaluate.evaluate``)."""

from __future__ import annotations

import json
from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from ego_lightning.classes import ARMS, label_of
from ego_lightning.config import CONF_DIR
from ego_lightning.sim.baxter import Baxter
from ego_lightning.sim.camera import baxter_head_camera
from ego_lightning.sim.episode import DEFAULT_FRAMES, run_episode, summarise
from ego_lightning.sim.policies import (
    FuturePerception,
    HoldControl,
    IKControl,
    NotYet,
    Observation,
    OraclePerception,
    make_perception,
)
from ego_lightning.sim.robot_camera import hand_box_offsets, render_robot_frame
from ego_lightning.sim.scene import (
    CENTRE_HALF_WIDTH,
    CLEAR_MARGIN,
    ROD_RADIUS,
    SIDE_Y,
    TaskScene,
    sample_layout,
)

PUSH_FRAMES = 240


@pytest.fixture(scope="module")
def robot():
    b = Baxter()
    yield b
    b.close()


def test_oracle_push_succeeds_and_holding_still_fails(robot):
    ok = run_episode(robot, "push_trivet", 3, OraclePerception(), IKControl(), num_frames=PUSH_FRAMES)
    assert ok.scores["success"] == 1.0 and ok.scores["trivet_progress_cm"] > 10.0
    still = run_episode(robot, "push_trivet", 3, OraclePerception(), HoldControl(), num_frames=PUSH_FRAMES)
    assert still.scores["success"] == 0.0 and abs(still.scores["trivet_progress_cm"]) < 0.5
    assert still.hand_path_error_px > ok.hand_path_error_px
    s = summarise([ok, still])
    assert s["push_trivet/success_rate"] == {"mean": 0.5, "std": 0.5, "n": 2}


def test_clear_table_reports_where_each_object_went(robot):
    ok = run_episode(robot, "clear_table", 1000, OraclePerception(), IKControl())
    still = run_episode(robot, "clear_table", 1000, OraclePerception(), HoldControl())
    for r in (ok, still):
        assert len(r.objects) >= 2 and r.record()["objects"] == r.objects
        assert np.mean([o["cleared"] for o in r.objects]) == r.scores["cleared_fraction"]
    assert ok.scores["success"] == 1.0 and all(abs(o["end_xy"][1]) >= 0.20 and o["on_table"] for o in ok.objects)
    assert not any(o["cleared"] for o in still.objects)
    for o in still.objects:  # nothing touched them
        np.testing.assert_allclose(o["end_xy"], o["start_xy"], atol=0.01)


def test_a_gripper_led_along_the_clips_sweep_clears_the_table(robot):
    """``sim.clear_plan=clips`` is the path a perception that had learnt the interaction clips perfectly would lead the
    gripper along (world 2.6's sweep from each object's centre side, drawn on the robot's image). Followed on time by
    IK at ``sim.alpha=0.3``, it clears episode 1000's table; world 2.3's hand path, led the same way, cleared none of
    the 20 episodes 1000-1019 (docs/figures.md, "Clearing the robot's way")."""
    r = run_episode(robot, "clear_table", 1000, OraclePerception(30), IKControl(0.06), num_frames=700,
                    clear_plan="clips", follow="on_time", lead=3, alpha=0.3)
    assert r.scores["success"] == 1.0, r.objects


def test_clear_plans_share_the_table_and_differ_in_how_it_is_cleared(robot):
    """``sim.clear_plan``: the same objects and partner under either plan; ``sequential`` (the default) sends the left
    arm only once the right one is back, nearest object first, and pushes further out than ``together``; the labelled
    robot-camera frames keep ``together`` and their 450-frame episodes, so the stored hand networks stay valid."""
    cam = baxter_head_camera()
    for seed in (1000, 1001, 1002):
        seq, tog = (sample_layout("clear_table", seed, 700, cam, clear_plan=p) for p in ("sequential", "together"))
        assert [o.xy for o in seq.objects] == [o.xy for o in tog.objects] and seq.partner_x == tog.partner_x
        assert seq.start == tog.start
        right, left = seq.demo["right"], seq.demo["left"]
        moves = lambda path: [t for t, q in zip(path.t, path.p) if np.linalg.norm(q - path.p[0]) > 1e-6]
        if moves(left) and moves(right):
            assert min(moves(left)) >= max(moves(right)) - 1, seed  # one arm after the other
            assert min(moves(tog.demo["left"])) < max(moves(tog.demo["right"])), seed  # together: side by side
        for arm, sign in (("right", -1.0), ("left", 1.0)):
            mine = sorted((o for o in seq.objects if np.sign(o.xy[1]) == sign), key=lambda o: o.xy[0])
            out_seq = max(abs(q[1]) for q in seq.demo[arm].p)
            out_tog = max(abs(q[1]) for q in tog.demo[arm].p)
            m = min(o.footprint for o in mine) + ROD_RADIUS + CLEAR_MARGIN  # the push's end: side line - m + beyond
            assert out_seq == pytest.approx(max(SIDE_Y, SIDE_Y - m + 0.14), abs=1e-6)  # 14 cm past, not 6
            assert out_tog == pytest.approx(max(SIDE_Y, SIDE_Y - m + 0.06), abs=1e-6)
    with pytest.raises(ValueError, match="clear_plan"):
        sample_layout("clear_table", 1000, 700, cam, clear_plan="sideways")
    from ego_lightning.sim.episode import LABELLED_EPISODES, demonstration_frames

    for seed in (1000, 1001, 1002):  # ``clips``: the interaction clips' sweep (world 2.6) on the robot's table
        seq, clips = (sample_layout("clear_table", seed, 700, cam, clear_plan=p) for p in ("sequential", "clips"))
        assert [o.xy for o in clips.objects] == [o.xy for o in seq.objects] and clips.start == seq.start
        for o in clips.objects:
            arm, out = ("right", -1.0) if o.xy[1] < 0 else ("left", 1.0)
            path = np.array([clips.demo[arm](t)[:2] for t in np.arange(clips.start, clips.end, 1.0)])
            gap = (o.xy[1] - path[:, 1]) * out > o.footprint + ROD_RADIUS  # the rod clear of it, on its centre side
            level = np.abs(path[:, 0] - o.xy[0]) < o.footprint  # level with it, along the table
            beside = np.flatnonzero(gap & level)
            assert len(beside), (seed, o.kind)  # the rod comes in beside it, not through it
            assert np.abs(path[beside[0]:, 1]).max() > CENTRE_HALF_WIDTH + o.footprint, (seed, o.kind)  # then out
    assert LABELLED_EPISODES == {"frames": {"push_trivet": 300, "clear_table": 450}, "clear_plan": "together",
                                 "reset_other_joints": False}
    frames = demonstration_frames(robot, "clear_table", 0, every=50)
    assert [t for t, _, _ in frames] == list(range(0, 450, 50))


def test_episodes_are_seeded(robot):
    a = run_episode(robot, "push_trivet", 5, OraclePerception(), HoldControl(), num_frames=60)
    b = run_episode(robot, "push_trivet", 5, OraclePerception(), HoldControl(), num_frames=60)
    assert a.hand_path_error_px == b.hand_path_error_px


def test_demo_speed_changes_the_demonstrators_timing_only():
    """``sim.demo_speed``: the same objects, partner and path points, the path run in little more than 1/speed of
    the time."""
    cam = baxter_head_camera()
    for task in ("push_trivet", "clear_table"):
        slow, fast = (sample_layout(task, 1003, DEFAULT_FRAMES[task], cam, demo_speed=v) for v in (1.0, 2.0))
        assert [o.xy for o in slow.objects] == [o.xy for o in fast.objects] and slow.partner_x == fast.partner_x
        assert slow.start == fast.start
        for arm in ARMS:
            np.testing.assert_allclose(slow.demo[arm].p, fast.demo[arm].p)
        took = lambda lay: lay.end - lay.start
        assert 0.45 < took(fast) / took(slow) < 0.7, (task, took(slow), took(fast))  # every move takes >= 0.45 s
    with pytest.raises(ValueError, match="demo_speed"):
        sample_layout("push_trivet", 1003, 300, cam, demo_speed=0.0)


def test_a_push_from_behind_on_the_line_moves_the_trivet_and_one_from_below_does_not(robot):
    """``sim.push_contact``: the same trivet, destination and timing; ``line`` (the default, what the clips' hand
    does since world 2.3) meets the trivet opposite its destination, ``below`` (world 2.2's hand) on its camera side.
    Oracle + IK on time pushes all four episodes along the line and at most one from below."""
    cam = baxter_head_camera()
    wins = {"line": 0, "below": 0}
    for seed in (1000, 1001, 1002, 1004):
        lays = {c: sample_layout("push_trivet", seed, 300, cam, push_contact=c) for c in wins}
        assert lays["line"].dest.tolist() == lays["below"].dest.tolist() and lays["line"].start == lays["below"].start
        t = np.asarray(lays["line"].objects[0].xy)
        way = (lays["line"].dest - t) / np.linalg.norm(lays["line"].dest - t)
        for c, behind in (("line", way), ("below", np.array([1.0, 0.0]))):
            contact = lays[c].demo["right"].p[4, :2]  # rest, rest (held), 6 cm short (held), the touch
            back = t - contact
            assert back @ behind / np.linalg.norm(back) > 0.999, (seed, c)
            r = run_episode(robot, "push_trivet", seed, OraclePerception(), IKControl(), push_contact=c,
                            follow="on_time")
            wins[c] += int(r.scores["success"])
    assert wins["line"] == 4 and wins["below"] <= 1, wins
    with pytest.raises(ValueError, match="push_contact"):
        sample_layout("push_trivet", 1000, 300, cam, push_contact="side")


class _PredictsOnce:
    """A perception that predicts the right hand once, at step 5 (the demonstrator's point of step 40)."""

    name, needs_frames = "once", False

    def reset(self, scene):
        self.scene = scene

    def predict(self, obs):
        return {"right": self.scene.demo_px(40)["right"]} if obs.t == 5 else {}


def _counting_ik():
    """IK control that records the steps it is asked to act on and the goals it is given."""
    from ego_lightning.sim.policies import IKControl

    class Counting(IKControl):
        def act(self, arm, z_t, y_t, y_future, t=None):
            self.steps.append(t)
            self.goals.append(np.asarray(y_future).copy())
            return super().act(arm, z_t, y_t, y_future, t)

    control = Counting()
    control.steps, control.goals = [], []
    return control


def test_hold_future_keeps_a_prediction_as_the_goal_until_the_step_it_was_made_for(robot):
    """``sim.hold_future``: one prediction at step 5 (for 5+Δ) drives the control on steps 5…5+Δ-1 and then stops;
    without it, only on step 5 (the command then stays where the low-pass has it)."""
    for hold, expected in ((True, list(range(5, 35))), (False, [5])):
        control = _counting_ik()
        run_episode(robot, "push_trivet", 1000, _PredictsOnce(), control, num_frames=60, delta=30, hold_future=hold)
        assert control.steps == expected, hold


def test_follow_on_time_makes_each_prediction_the_goal_when_its_time_comes(robot):
    """``sim.follow=on_time``: one prediction at step 5 (for 5+Δ) is the goal from step 5+Δ-lead until it is Δ steps
    old there (step 5+2Δ-lead-1), as it was made; ``ahead`` acts on it at step 5 only."""
    from ego_lightning.sim.policies import IKControl

    for follow, expected in (("on_time", list(range(25, 55))), ("ahead", [5])):
        control = _counting_ik()
        run_episode(robot, "push_trivet", 1000, _PredictsOnce(), control, num_frames=70, delta=30, follow=follow,
                    lead=10)
        assert control.steps == expected, follow
        assert all(np.allclose(g, control.goals[0]) for g in control.goals)
    with pytest.raises(ValueError, match="follow"):
        run_episode(robot, "push_trivet", 1000, _PredictsOnce(), IKControl(), num_frames=5, follow="later")


def test_follow_on_time_walks_the_oracle_path(robot):
    """The oracle's path followed on time (its prediction for t+Δ the goal at t+Δ-lead) keeps the gripper much
    nearer the demonstrator than the same prediction followed at once, which leads the path; both push."""
    from ego_lightning.sim.policies import IKControl, OraclePerception

    err = {}
    for follow in ("ahead", "on_time"):
        r = run_episode(robot, "push_trivet", 1001, OraclePerception(30), IKControl(), delta=30, follow=follow)
        assert r.scores["success"] == 1.0, follow
        err[follow] = r.hand_path_error_px
    assert err["on_time"] < 0.5 * err["ahead"], err


def test_robot_camera_draws_grippers_as_my_hands(robot):
    cam = baxter_head_camera()
    lay = sample_layout("clear_table", 2, 120, cam, (256, 144))
    scene = TaskScene(robot, lay, cam)
    try:
        img, state = render_robot_frame(scene, 0, (256, 144))
        assert img.shape == (144, 256, 3) and img.dtype == np.uint8
        grip = scene.gripper_px()
        for arm in ARMS:
            pose = state.hands[f"my_{arm}"]
            np.testing.assert_allclose([pose.x * 1280, pose.y * 720], grip[arm], atol=1e-6)
        assert [o.kind for o in state.objects] == [o.kind for o in lay.objects]
        # each drawn object sits at its body's projection on the table
        pos, _ = scene.object_pose(lay.objects[0])
        uv = cam.project(np.array([[pos[0], pos[1], -0.18]]))[0]
        np.testing.assert_allclose([state.objects[0].x * 1280, state.objects[0].y * 720], uv, atol=1.0)
        off = hand_box_offsets(state, (256, 144))
        assert set(off) <= set(ARMS) and all(np.all(np.abs(v) < 200) for v in off.values())
    finally:
        scene.close()


def test_robot_camera_sees_its_grippers_as_the_clips_show_my_hands(robot):
    """Along the demonstrator's push and clearing, the drawn grippers point up the picture, as every my_* hand of the
    interaction clips does (a forearm from below), and the workspace falls where the clips have it: the grippers at
    rest in the clips' resting band, the trivet and the objects in the clips' table band; the partner's hands go with
    the partner's body, and the partner ends where the trivet goes."""
    from ego_lightning.sim.scene import _REST_POSTURE, _down_quat
    from ego_lightning.world import make_interaction_clip

    size = (256, 144)
    for task in ("push_trivet", "clear_table"):
        cam = baxter_head_camera()
        lay = sample_layout(task, 1001, 240, cam, size)
        scene = TaskScene(robot, lay, cam)
        try:
            _, state = render_robot_frame(scene, 0, size)
            for name in ("my_left", "my_right"):
                pose = state.hands[name]
                assert abs(np.degrees(pose.angle)) < 45.0, (task, name, np.degrees(pose.angle))
                assert 0.84 < pose.y < 0.92, (task, name, pose.y)  # at rest, as my hands rest in the clips
            for o in state.objects:
                assert 0.45 < o.y < 0.80, (task, o.kind, o.y)
            for name in ("your_left", "your_right"):
                hand = state.hands.get(name)
                if hand is not None:
                    assert abs(hand.x - state.partner.x) < 0.2, (task, name, hand.x, state.partner.x)
            # the partner ends where the trivet goes (world 2.2: after a step along the table in push_trivet)
            assert abs(render_robot_frame(scene, 239, size)[1].partner.x - lay.partner_x) < 1e-3, task
            # the demonstrator's whole path: fingers up the picture, within the angles the clips' my_* hands take
            clip = make_interaction_clip(1001, task, 240, size, arrives=True)
            clip_angles = [abs(np.degrees(clip.state(t).hands[n].angle)) for t in range(0, 240, 10)
                           for n in ("my_left", "my_right") if clip.state(t).hands.get(n) is not None]
            scene.close()
            scene = TaskScene(robot, lay, cam)
            angles = []
            for t in range(0, 240, 10):
                scene.step({a: robot.inverse_kinematics(a, lay.demo[a](t), _down_quat(), rest_pose=_REST_POSTURE[a])
                            for a in ARMS})
                _, st = render_robot_frame(scene, t, size)
                angles += [abs(np.degrees(st.hands[n].angle)) for n in ("my_left", "my_right") if st.hands[n]]
            assert max(angles) < 90.0 and max(angles) <= max(clip_angles) + 15.0, (task, max(angles), max(clip_angles))
        finally:
            scene.close()


def _scripted_predictor(k: int, score_threshold: float = 0.5, future_shift=(0.0, 0.0), present_right_score=0.9):
    """A real FutureHandPredictor (CPU-preset g, a small r over K maps; its own ring buffer and warm-up) whose h
    is replaced by fixed detections in the network's 256x144 plane: my_right scored 0.9, my_left 0.1; the future
    boxes (r's maps) moved by ``future_shift`` px of that plane from the present ones, whose my_right scores
    ``present_right_score``."""
    from omegaconf import OmegaConf

    from ego_lightning.models.future import FutureHandPredictor
    from ego_lightning.models.hand_net import HandNet
    from ego_lightning.models.regressor import FutureRegressor

    class ScriptedH(FutureHandPredictor):
        def detect(self, features, image_sizes=None, future=False):
            shift = torch.tensor(list(future_shift) * 2) if future else torch.zeros(4)
            det = {"boxes": torch.tensor([[200.0, 100.0, 280.0, 180.0], [0.0, 0.0, 20.0, 20.0]]) + shift,
                   "scores": torch.tensor([0.9 if future else present_right_score, 0.1]),
                   "labels": torch.tensor([label_of("my_right"), label_of("my_left")])}
            return [self.rescale(det, self.image_size, s) for s in image_sizes]

        def detect_top(self, features, image_size, future=False):
            return self.top_per_class(self.detect(features, [image_size], future)[0])

    bb = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "model/backbone/cpu.yaml"))
    ae = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "model/autoencoder/cpu.yaml"))
    net = HandNet.from_config(bb, ae, {}, (256, 144))
    reg = FutureRegressor(net.feature_shape()[0], k, hidden=8, num_convs=1, wide=8)
    return ScriptedH(net, reg, k, score_threshold=score_threshold).eval()


def test_future_perception_waits_k_frames_then_turns_box_centres_into_palm_positions():
    k = 3
    per = FuturePerception(_scripted_predictor(k, score_threshold=0.5), box_offset_px={"right": (5.0, -10.0)})
    assert per.k == k and per.thr == 0.5  # the threshold chosen on validation travels with the predictor
    frame = np.zeros((72, 128, 3), np.uint8)
    obs = Observation(0, frame, {}, {})
    for _ in range(2):  # after every reset: exactly the first K-1 observations predict nothing (the arms hold)
        per.reset(None)
        outs = [per.predict(obs) for _ in range(k + 1)]
        assert [o == {} for o in outs] == [True] * (k - 1) + [False, False]
    out = outs[-1]
    assert set(out) == {"right"}  # the low-score left box is dropped
    # box (100, 50)-(140, 90) in the 128x72 frame: centre (120, 70) -> x10 in 1280x720, minus the fixed palm offset
    np.testing.assert_allclose(out["right"], [120 * 10 - 5.0, 70 * 10 + 10.0])
    assert set(FuturePerception(per.predictor, score_threshold=0.0).predict(obs)) == {"left", "right"}
    # what a recorded episode draws: each arm's top box, its score, and whether it was a target
    assert sorted((d["hand"], d["used"]) for d in per.shown) == [("my_left", False), ("my_right", True)]


def test_future_perception_move_target_adds_the_predicted_move_to_the_grippers_own_projection():
    """``sim.future_target=move``: the goal is the gripper's projection plus ``move_gain`` x (future box centre -
    present box centre), so no box-to-palm calibration enters; the box form where the present box is not sure."""
    frame = np.zeros((72, 128, 3), np.uint8)
    obs = Observation(0, frame, {"left": np.array([300.0, 600.0]), "right": np.array([900.0, 650.0])}, {})
    pred = _scripted_predictor(1, future_shift=(8.0, -4.0))  # (40, -20) px of 1280x720
    move = FuturePerception(pred, box_offset_px={"right": (5.0, -10.0)}, target="move", move_gain=1.5)
    move.reset(None)
    np.testing.assert_allclose(move.predict(obs)["right"], [900.0 + 1.5 * 40.0, 650.0 - 1.5 * 20.0])
    box = FuturePerception(pred, box_offset_px={"right": (5.0, -10.0)})
    box.reset(None)  # the future box (208, 96)-(288, 176) of 256x144 -> centre (1240, 680), less the offset
    np.testing.assert_allclose(box.predict(obs)["right"], [1240.0 - 5.0, 680.0 + 10.0])
    unsure = FuturePerception(_scripted_predictor(1, future_shift=(8.0, -4.0), present_right_score=0.2),
                              box_offset_px={"right": (5.0, -10.0)}, target="move")
    unsure.reset(None)
    np.testing.assert_allclose(unsure.predict(obs)["right"], [1240.0 - 5.0, 680.0 + 10.0])
    from ego_lightning.sim.evaluate import EpisodeSettings

    with pytest.raises(ValueError, match="sim.future_target"):
        EpisodeSettings.of({"future_target": "palm"})


def test_recorded_episodes_draw_the_predicted_boxes_and_the_threshold_is_a_setting(robot):
    from ego_lightning.classes import HAND_COLORS_RGB
    from ego_lightning.sim.evaluate import make_combination

    pred = _scripted_predictor(1, score_threshold=0.5)
    per, ctl = make_combination("ours", "hold", {"future_threshold": 0.95}, predictor=pred)
    assert per.thr == 0.95  # sim.future_threshold overrides the checkpoint's own
    res = run_episode(robot, "push_trivet", 1000, per, ctl, num_frames=30, record=True)
    assert [d["used"] for d in per.shown if d["hand"] == "my_right"] == [False]  # 0.9 < 0.95: drawn thin
    per, ctl = make_combination("ours", "hold", None, predictor=pred)
    assert per.thr == 0.5
    res = run_episode(robot, "push_trivet", 1000, per, ctl, num_frames=30, record=True)
    # the scripted my_right box (200, 100)-(280, 180) of the 256x144 plane, drawn in its class colour on the frame
    assert tuple(int(v) for v in res.frames[-1][100, 220]) == HAND_COLORS_RGB["my_right"]


def test_not_yet_and_wrong_checkpoints(tmp_path):
    from ego_lightning.checkpoints import FORMAT, CheckpointError
    from ego_lightning.rollout import rollout

    with pytest.raises(NotYet, match="SSD trained on future annotations: perception_ckpt"):
        make_perception("ssd_future")
    with pytest.raises(NotYet, match="perception_ckpt"):
        make_perception("ours")
    torch.save({"state_dict": {}, "ego_lightning": {"stage": "manipulation", "format": FORMAT}}, tmp_path / "m.ckpt")
    cfg = _rollout_cfg(tmp_path / "run", ["perception=ours", f"perception_ckpt={tmp_path / 'm.ckpt'}", "control=ik"])
    with pytest.raises(CheckpointError,
                       match="m.ckpt is a checkpoint of stage 'manipulation'; this needs stage 'regressor'"):
        rollout(cfg)
    (tmp_path / "junk.ckpt").write_text("not a checkpoint")
    cfg = _rollout_cfg(tmp_path / "run", ["control=ours", f"control_ckpt={tmp_path / 'junk.ckpt'}"])
    with pytest.raises(CheckpointError, match="junk.ckpt: not a PyTorch checkpoint"):
        rollout(cfg)


def _rollout_cfg(tmp_path, overrides):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="rollout", overrides=overrides + [f"paths.output_dir={tmp_path}"],
                      return_hydra_config=True)
    from hydra.core.hydra_config import HydraConfig

    HydraConfig.instance().set_config(cfg)
    return cfg


def test_rollout_entry_writes_results(tmp_path):
    from ego_lightning.rollout import rollout

    cfg = _rollout_cfg(tmp_path / "hold", ["control=hold", "episodes=1", "videos=1", "scale=tiny",
                                           "sim.frames.push_trivet=75"])
    res = rollout(cfg)
    saved = json.loads((tmp_path / "hold" / "results.json").read_text())
    assert saved["stage"] == "rollout" and saved["metrics"]["push_trivet/success_rate"]["mean"] == 0.0
    assert {"push_trivet/trivet_progress_cm", "push_trivet/hand_path_error_px"} <= set(res["metrics"])
    assert len(saved["extra"]["videos"]) == 1 and (tmp_path / "hold" / "videos").is_dir()


def _random_logs(root, n: int = 3, frames: int = 60) -> None:
    """Random robot logs and camera.json at 256x144: the plumbing, not the network's skill, is tested with them."""
    from ego_lightning.data import robot_logs as rl

    rng = np.random.default_rng(0)
    for i in range(n):
        cols = {"t": np.arange(frames) / 30.0}
        for arm in ARMS:
            cols[f"{arm}_u"], cols[f"{arm}_v"] = rng.uniform(0, 256, frames), rng.uniform(0, 144, frames)
            for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2"):
                cols[f"{arm}_{j}"] = rng.uniform(-0.3, 0.3, frames) + (0.8 if j == "e1" else 0.0)
        rl.write_log(root / "logs" / f"log_{i}.csv", cols)
    baxter_head_camera(256, 144).to_json(root / "camera.json")


def test_callback_logs_and_reports_and_the_cli_gives_the_same_numbers(tmp_path):
    """One tiny trainer.fit with the callback: its final numbers reach the loggers, trainer.callback_metrics,
    SimRollout.report and <out_dir>/sim_rollout/final.json (never the module); then the rollout entry point,
    given the checkpoint of that fit and the same `sim` settings node, scores the same episodes identically."""
    from lightning.pytorch.loggers import CSVLogger

    from ego_lightning.callbacks import SimRollout
    from ego_lightning.checkpoints import manipulation_from, read
    from ego_lightning.data import robot_logs as rl
    from ego_lightning.models.manipulation import ManipulationPolicy
    from ego_lightning.modules.manipulation import ManipulationModule
    from ego_lightning.rollout import rollout
    from ego_lightning.sim.policies import NetworkControl

    _random_logs(tmp_path)
    cfg = _rollout_cfg(tmp_path / "cli", ["perception=oracle", "control=ours", "episodes=2", "videos=0",
                                          "sim.image_size=[128,72]", "sim.frames.push_trivet=75",
                                          f"control_ckpt={tmp_path / 'm.ckpt'}"])
    dm = rl.RobotLogDataModule(root=str(tmp_path), arm="both")
    cb = SimRollout(combinations=[{"name": "Oracle perception + Our control", "perception": "oracle",
                                   "control": "ours"},
                                  {"name": "Base SSD + Our control", "perception": "ssd_future", "control": "ours"}],
                    episodes=2, tasks=["push_trivet"], seed=int(cfg.seed), settings=cfg.sim, videos=1,
                    out_dir=str(tmp_path / "run"))
    logger = CSVLogger(tmp_path / "csv", name="")
    trainer = L.Trainer(max_epochs=1, logger=logger, callbacks=[cb], enable_progress_bar=False,
                        enable_model_summary=False, enable_checkpointing=False, default_root_dir=tmp_path)
    model = ManipulationModule()
    trainer.fit(model, datamodule=dm)
    trainer.save_checkpoint(tmp_path / "m.ckpt")  # the weights the final rollout used

    for key in ("sim/push_trivet/success_rate", "sim/push_trivet/trivet_progress_cm",
                "sim/push_trivet/hand_path_error_px", "sim/oracle_ours/push_trivet/success_rate"):
        assert key in cb.last["scalars"] and key in trainer.callback_metrics
    csv = next((tmp_path / "csv").rglob("metrics.csv")).read_text()
    assert "sim/push_trivet/success_rate" in csv.splitlines()[0]
    rep = cb.report
    assert set(rep) == {"metrics", "extra"} and model.test_report == {}  # nothing written into the module
    assert rep["metrics"]["sim/push_trivet/success_rate"] == rep["metrics"]["sim/oracle_ours/push_trivet/success_rate"]
    assert float(trainer.callback_metrics["sim/push_trivet/success_rate"]) == \
        pytest.approx(rep["metrics"]["sim/push_trivet/success_rate"]["mean"])
    final = json.loads((tmp_path / "run" / "sim_rollout" / "final.json").read_text())
    assert final == rep["extra"]["sim_rollout"]
    assert final["combinations"]["ssd_future_ours"]["status"].startswith("not yet") and "not yet" in final["table"]
    assert final["settings"]["image_size"] == [128, 72] and final["settings"]["frames"]["push_trivet"] == 75
    assert len(list((tmp_path / "run" / "sim_rollout").glob("*.mp4"))) == 1

    # the robot's control from that fit's checkpoint: a plain policy, the same joints as the trained module's
    policy = ManipulationPolicy.from_checkpoint(torch.load(tmp_path / "m.ckpt", map_location="cpu", weights_only=False))
    z, y_now, y_future = np.full(7, 0.1), np.array([600.0, 400.0]), np.array([640.0, 420.0])
    f = lambda a: torch.as_tensor(np.asarray(a, np.float32)[None])
    with torch.no_grad():  # 1280x720 pixels -> the logs' 256x144
        want = model.policy.predict_joints("ours", "right", f(z), f(y_now / 5), f(y_future / 5))[0].numpy()
        stay = model.policy.predict_joints("ours", "right", f(z), f(y_now / 5), f(y_now / 5))[0].numpy()
    got = NetworkControl(policy, "ours", form="direct").act("right", z, y_now, y_future)
    np.testing.assert_array_equal(got, want.astype(np.float64))
    # the default: m's answer minus its answer to "stay where you are", from the pose the robot is in
    got = NetworkControl(policy, "ours").act("right", z, y_now, y_future)
    np.testing.assert_allclose(got, z + want.astype(np.float64) - stay, atol=1e-6)
    np.testing.assert_allclose(NetworkControl(policy, "ours").act("right", z, y_now, y_now), z, atol=1e-6)

    res = rollout(cfg)
    assert res["upstream"]["manipulation"]["ckpt"] == str(tmp_path / "m.ckpt")
    assert {"push_trivet/success_rate", "push_trivet/hand_path_error_px"} <= set(res["metrics"])
    assert manipulation_from(read(tmp_path / "m.ckpt")).variants == ("ours",)
    combo = final["combinations"]["oracle_ours"]
    drop = lambda recs: [{k: v for k, v in r.items() if k != "steps_per_s"} for r in recs]
    assert len(combo["episodes"]) == 2 and drop(res["extra"]["episodes"]) == drop(combo["episodes"])
    for k, v in res["metrics"].items():
        if not k.endswith("steps_per_s"):
            assert v == combo["metrics"][k] == rep["metrics"][f"sim/oracle_ours/{k}"], k


def test_rows_in_job_processes_give_the_numbers_of_one_process(tiny_pipeline, tmp_path):
    """`callbacks.sim_rollout.jobs=2` (table4's setting): the combinations run in two spawned job processes, the
    learned perception read there from its checkpoint (the real path: rendered robot frames, the hand network, r) and
    the control the trained module's policy; every episode's numbers are those of one process running the rows in
    turn, and each row writes its video."""
    from ego_lightning.callbacks import SimRollout
    from ego_lightning.data import robot_logs as rl
    from ego_lightning.modules.manipulation import ManipulationModule

    _random_logs(tmp_path)
    model = ManipulationModule()
    trainer = L.Trainer(max_epochs=1, logger=False, enable_progress_bar=False, enable_model_summary=False,
                        enable_checkpointing=False, default_root_dir=tmp_path)
    trainer.fit(model, datamodule=rl.RobotLogDataModule(root=str(tmp_path), arm="both"))
    combos = [{"name": "Oracle perception + IK", "perception": "oracle", "control": "ik"},
              {"name": "Ours", "perception": "ours", "control": "ours"},
              {"name": "Oracle perception + Our control", "perception": "oracle", "control": "ours"}]
    settings = {"image_size": [128, 72], "frames": {"push_trivet": 40, "clear_table": 40}}
    got = {}
    for jobs in (1, 2):
        cb = SimRollout(combinations=combos, episodes=1, tasks=["push_trivet", "clear_table"], settings=settings,
                        videos=1, perception_ckpt=tiny_pipeline.regressor_ckpt, out_dir=str(tmp_path / f"j{jobs}"),
                        jobs=jobs)
        cb.rollout(None, model, final=True)
        got[jobs] = cb.report["extra"]["sim_rollout"]["combinations"]
        videos = sorted(p.name for p in (tmp_path / f"j{jobs}" / "sim_rollout").glob("*.mp4"))
        assert len(videos) == 6 and videos[0].startswith("oracle_ik_"), videos
    drop = lambda recs: [{k: v for k, v in r.items() if k != "steps_per_s"} for r in recs]
    assert list(got[1]) == list(got[2]) == ["oracle_ik", "ours_ours", "oracle_ours"]
    for key in got[1]:
        assert drop(got[1][key]["episodes"]) == drop(got[2][key]["episodes"]), key
    with pytest.raises(ValueError, match="jobs"):
        SimRollout(jobs=0)


def test_an_episode_starts_with_the_fingers_as_loaded(robot):
    """Contacts move the grippers' fingers and nothing commands them back (three base-control clear_table episodes
    moved one by 6 mm, and the oracle episodes after them failed). Each episode puts every joint off the arms back
    where the robot was loaded, so an episode gives the same numbers whatever the process ran before it."""
    import pybullet as pb

    fingers = [i for n, i in robot.joint_index.items() if "finger" in n and i in robot.movable_joints]
    assert len(fingers) >= 2
    state = lambda: [pb.getJointState(robot.body, i, physicsClientId=robot.client)[0] for i in fingers]
    camera = baxter_head_camera()
    layout = sample_layout("push_trivet", 1001, 60, camera)
    TaskScene(robot, layout, camera).close()
    loaded = state()
    first = run_episode(robot, "push_trivet", 1001, OraclePerception(30), IKControl(), num_frames=60).record()
    def rough():  # what a rough episode leaves behind: the fingers half open
        for i in fingers:
            lo, hi = pb.getJointInfo(robot.body, i, physicsClientId=robot.client)[8:10]
            pb.resetJointState(robot.body, i, (lo + hi) / 2, 0.0, physicsClientId=robot.client)

    rough()
    assert state() != loaded
    scene = TaskScene(robot, layout, camera)
    assert state() == loaded
    scene.close()
    rough()
    again = run_episode(robot, "push_trivet", 1001, OraclePerception(30), IKControl(), num_frames=60).record()
    drop = lambda r: {k: v for k, v in r.items() if k != "steps_per_s"}
    assert drop(again) == drop(first)


def test_the_final_rollout_scores_the_checkpoint_the_run_reports(tmp_path):
    """The final rollout drives the robot with the best checkpoint's m (what the run tests and the stage store keeps),
    not the weights training ended with: its episodes are those `rollout control_ckpt=<best>` gives, and not those of
    the last epoch's weights. ("Best" is made the first of two epochs: the checkpoint of the lowest step.)"""
    from lightning.pytorch.callbacks import ModelCheckpoint

    from ego_lightning.callbacks import SimRollout
    from ego_lightning.data import robot_logs as rl
    from ego_lightning.modules.manipulation import ManipulationModule
    from ego_lightning.rollout import rollout

    _random_logs(tmp_path)
    combos = [{"name": "Oracle perception + Our control", "perception": "oracle", "control": "ours"}]
    settings = {"image_size": [128, 72], "frames": {"push_trivet": 200}}
    cb = SimRollout(combinations=combos, episodes=1, tasks=["push_trivet"], settings=settings, videos=0,
                    out_dir=str(tmp_path / "run"))
    best = ModelCheckpoint(dirpath=tmp_path / "ckpt", filename="e{epoch}", auto_insert_metric_name=False,
                           monitor="step", mode="min", save_top_k=1)
    trainer = L.Trainer(max_epochs=2, logger=False, callbacks=[best, cb], enable_progress_bar=False,
                        enable_model_summary=False, default_root_dir=tmp_path)
    trainer.fit(ManipulationModule(lr=0.05), datamodule=rl.RobotLogDataModule(root=str(tmp_path), arm="both"))
    trainer.save_checkpoint(tmp_path / "end.ckpt")  # the weights training ended with
    assert Path(best.best_model_path).name == "e0.ckpt"
    scored = cb.report["extra"]["sim_rollout"]["combinations"]["oracle_ours"]["episodes"]
    drop = lambda recs: [{k: v for k, v in r.items() if k != "steps_per_s"} for r in recs]
    cli = {}
    for name, path in (("best", best.best_model_path), ("last", tmp_path / "end.ckpt")):
        cfg = _rollout_cfg(tmp_path / name, ["perception=oracle", "control=ours", "episodes=1", "videos=0",
                                             "task=push_trivet", "sim.image_size=[128,72]",
                                             "sim.frames.push_trivet=200", f"control_ckpt={path}"])
        cli[name] = drop(rollout(cfg)["extra"]["episodes"])
    assert drop(scored) == cli["best"] != cli["last"]


def test_the_closed_loop_choice_keeps_the_epoch_whose_episodes_scored_best(tmp_path):
    """``ClosedLoopSelection`` scores each validation epoch's m on its own seeds (900 on), and ``ModelCheckpoint``
    on its key keeps that epoch: the kept checkpoint, driven again on the same episodes, gives the logged best
    score (so the number and the weights it belongs to stay together through Lightning's hook order)."""
    from lightning.pytorch.callbacks import ModelCheckpoint

    from ego_lightning.callbacks.sim_select import ClosedLoopSelection
    from ego_lightning.checkpoints import manipulation_from, read
    from ego_lightning.data import robot_logs as rl
    from ego_lightning.modules.manipulation import ManipulationModule
    from ego_lightning.sim.evaluate import evaluate, make_combination

    _random_logs(tmp_path)
    settings = {"image_size": [128, 72], "frames": {"push_trivet": 120}}
    key = "select/oracle_ours/push_trivet/hand_path_error_px"  # untrained m moves no trivet: the path tells them apart
    cb = ClosedLoopSelection(tasks=["push_trivet"], episodes=1, settings=settings)
    best = ModelCheckpoint(dirpath=tmp_path / "ckpt", filename="e{epoch}", auto_insert_metric_name=False,
                           monitor=key, mode="min", save_top_k=1)
    trainer = L.Trainer(max_epochs=3, logger=False, callbacks=[cb, best], enable_progress_bar=False,
                        enable_model_summary=False, default_root_dir=tmp_path)
    trainer.fit(ManipulationModule(lr=0.05), datamodule=rl.RobotLogDataModule(root=str(tmp_path), arm="both"))
    assert [h["epoch"] for h in cb.history] == [0, 1, 2]  # every epoch, not the sanity check
    got = [h[key] for h in cb.history]
    assert len(set(got)) > 1, got  # the epochs' m differ, so the choice means something
    assert Path(best.best_model_path).name == f"e{int(np.argmin(got))}.ckpt"
    for h in cb.history:  # the score: mean success + tie_weight x the measure over 20 cm, clipped to [0, 1]
        ok, cm = (h[f"select/oracle_ours/push_trivet/{k}"] for k in ("success_rate", "trivet_progress_cm"))
        assert h["select/score"] == pytest.approx(ok + 0.1 * float(np.clip(cm / 20.0, 0, 1)))
    policy = manipulation_from(read(best.best_model_path, expect_stage="manipulation"))
    perception, control = make_combination("oracle", "ours", settings, policy=policy)
    summary, records, _ = evaluate(perception, control, ["push_trivet"], 1, 900, settings, camera=policy.camera)
    assert records[0]["seed"] == 900  # seeds no evaluation uses
    assert summary["push_trivet/hand_path_error_px"]["mean"] == pytest.approx(min(got), abs=1e-6)
    with pytest.raises(ValueError, match="perception must be oracle"):
        ClosedLoopSelection(combinations=[{"perception": "ours", "control": "ours"}])


def test_the_closed_loop_choice_scores_the_same_in_job_processes(tmp_path):
    """``ClosedLoopSelection(jobs=2)`` (table4's: ours and base side by side) gives the numbers of one process."""
    from ego_lightning.callbacks.sim_select import ClosedLoopSelection
    from ego_lightning.data import robot_logs as rl
    from ego_lightning.modules.manipulation import ManipulationModule

    _random_logs(tmp_path)
    L.seed_everything(0)
    module = ManipulationModule(variants=["ours", "base"])
    dm = rl.RobotLogDataModule(root=str(tmp_path), arm="both")
    dm.setup()
    module.policy.fit_statistics(dm.datasets["train"].x, dm.datasets["train"].y)
    module.policy.camera = baxter_head_camera(256, 144).to_dict()
    combos = [{"perception": "oracle", "control": "ours"}, {"perception": "oracle", "control": "base"}]
    settings = {"image_size": [128, 72], "frames": {"push_trivet": 60}}
    one, two = (ClosedLoopSelection(combos, tasks=["push_trivet"], episodes=1, settings=settings, jobs=j).score(module)
                for j in (1, 2))
    assert set(one) == set(two) and {k.split("/")[1] for k in one if k != "select/score"} == {"oracle_ours",
                                                                                              "oracle_base"}
    assert one == pytest.approx(two)


def test_each_control_keeps_its_own_best_epoch_and_the_final_rollout_drives_them(tmp_path, monkeypatch):
    """Ours and base (separate networks of one module) each keep the epoch their own closed-loop score was best at:
    the checkpoint ModelCheckpoint kept (the best mean) gets each control's networks of its best epoch before the
    final rollout, the test and the store read it. The episodes' scores are scripted (the simulator is what is slow;
    the choice and the checkpoint are what is tested), and the final rollout drives the real simulator."""
    from lightning.pytorch.callbacks import Callback, ModelCheckpoint

    from ego_lightning.callbacks import ClosedLoopSelection, SimRollout
    from ego_lightning.checkpoints import manipulation_from, read
    from ego_lightning.data import robot_logs as rl
    from ego_lightning.modules.manipulation import ManipulationModule
    from ego_lightning.sim.evaluate import evaluate, make_combination

    _random_logs(tmp_path)
    script = {"ours": [0.2, 0.6, 0.5], "base": [0.5, 0.1, 0.6]}  # mean best at epoch 2; ours' own at 1, base's at 2
    combos = [{"perception": "oracle", "control": c} for c in script]
    sel = ClosedLoopSelection(combos, episodes=1)
    epoch = {"i": 0}

    def scripted(policy):
        out = [{"clear_table/success_rate": {"mean": script[c["control"]][epoch["i"]]},
                "clear_table/cleared_fraction": {"mean": 0.0}, "clear_table/hand_path_error_px": {"mean": 1.0}}
               for c in combos]
        epoch["i"] += 1
        return out

    monkeypatch.setattr(sel, "_evaluate", scripted)

    class Weights(Callback):  # each epoch's networks, as validation ends
        seen: list = []

        def on_validation_epoch_end(self, trainer, module):
            if not trainer.sanity_checking:
                self.seen.append({k: v.clone() for k, v in module.state_dict().items()})

    settings = {"image_size": [128, 72], "frames": {"push_trivet": 60}}
    final = SimRollout(combinations=[{"name": "Oracle perception + Our control", "perception": "oracle",
                                      "control": "ours"}], episodes=1, tasks=["push_trivet"], settings=settings,
                       videos=0, out_dir=str(tmp_path / "run"))
    best = ModelCheckpoint(dirpath=tmp_path / "ckpt", filename="e{epoch}", auto_insert_metric_name=False,
                           monitor="select/score", mode="max", save_top_k=1)
    seen = Weights()
    trainer = L.Trainer(max_epochs=3, logger=False, callbacks=[seen, sel, final, best], enable_progress_bar=False,
                        enable_model_summary=False, default_root_dir=tmp_path)
    trainer.fit(ManipulationModule(variants=["ours", "base"], lr=0.05),
                datamodule=rl.RobotLogDataModule(root=str(tmp_path), arm="both"))
    assert Path(best.best_model_path).name == "e2.ckpt"
    kept = torch.load(best.best_model_path, map_location="cpu", weights_only=False)
    assert kept["ego_lightning"]["selected_epochs"] == {"ours": 1, "base": 2}
    for key, value in kept["state_dict"].items():
        if key.startswith("policy.nets."):
            want = seen.seen[1 if key.startswith("policy.nets.ours_") else 2][key]
            assert torch.equal(value, want), key
    assert not torch.equal(seen.seen[1]["policy.nets.ours_right.net.0.weight"],
                           seen.seen[2]["policy.nets.ours_right.net.0.weight"])  # the epochs differ
    policy = manipulation_from(read(best.best_model_path, expect_stage="manipulation"))
    perception, control = make_combination("oracle", "ours", settings, policy=policy)
    _, records, _ = evaluate(perception, control, ["push_trivet"], 1, 1000, settings, camera=policy.camera)
    scored = final.report["extra"]["sim_rollout"]["combinations"]["oracle_ours"]["episodes"]
    drop = lambda recs: [{k: v for k, v in r.items() if k != "steps_per_s"} for r in recs]
    assert drop(scored) == drop(records)  # the final rollout drove the combined checkpoint


def test_episode_reports_where_the_time_goes(robot):
    timings: dict = {}
    res = run_episode(robot, "push_trivet", 3, OraclePerception(30), HoldControl(), num_frames=30, timings=timings)
    assert set(timings) == {"render", "perception", "control", "physics"}
    assert timings["physics"] > 0 and sum(timings.values()) <= res.steps / res.steps_per_s + 1e-3


def test_diagnose_measures_each_link_and_rollout_finds_its_stages_in_the_store(tiny_pipeline, capsys):
    """`rollout diagnose=true` on the trained tiny perception (the real path: the hand network on rendered robot
    frames, the ring buffer, r and h): its three tables are written; the control it needs is trained into the stage
    store once (and said so); a plain rollout with the learned perception then reuses it, runs both tasks and
    writes success, progress and path error."""
    from _pipeline import run_cli

    out = tiny_pipeline.root / "diag"
    combos = "[{name: No-motion perception + Our control, perception: no_motion, control: ours}]"
    short = ["scale=tiny", "episodes=1", "task=both", "sim.frames.push_trivet=45", "sim.frames.clear_table=45"]
    r = run_cli("rollout", ["diagnose=true", *short, f"perception_ckpt={tiny_pipeline.regressor_ckpt}",
                            "diagnose_settings.every=5", f"diagnose_settings.combinations={combos}",
                            f"hydra.run.dir={out}"], tiny_pipeline.root, timeout=600)
    assert "control: " in r.stdout and "(trained)" in r.stdout
    text = (out / "diagnosis.md").read_text()
    for part in ("**1. Detection now**", "**2. Future, open loop**", "**3. Closed loop**", "| robot | my_right |",
                 "| clips | my_right |", "| No-motion perception + Our control | clear_table |"):
        assert part in text, part
    rep = json.loads((out / "diagnosis.json").read_text())
    assert rep["robot"]["frames"] == rep["clips"]["frames"] == 2 * 9  # 45 frames, every 5th, two tasks
    assert rep["robot"]["detection"]["my_right"]["frames_with_truth"] == 18  # the resting gripper is always drawn
    assert set(rep["robot"]["box_offset_px"]) == {"left", "right"}
    assert all(set(row["tasks"]) == {"push_trivet", "clear_table"} for row in rep["closed_loop"])

    run = tiny_pipeline.root / "ours"
    from ego_lightning.rollout import rollout  # in this process: the command line was run just above

    capsys.readouterr()
    rollout(_rollout_cfg(run, ["perception=ours", "control=ours", *short, "videos=0", "perception_backend=onnx",
                               f"perception_ckpt={tiny_pipeline.regressor_ckpt}",
                               f"paths.root_dir={tiny_pipeline.root}"]))
    said = capsys.readouterr().out
    assert "(stage_store)" in said and "(trained)" not in said  # the same control, nothing trained
    res = json.loads((run / "results.json").read_text())
    # the perception ran through its ONNX export, written beside the checkpoint and checked against eager PyTorch
    onnx = Path(tiny_pipeline.regressor_ckpt).with_suffix(".onnx")
    assert res["extra"]["perception_backend"] == "onnx" and res["extra"]["perception_onnx"] == str(onnx.resolve())
    assert json.loads((onnx / "perception.json").read_text())["parity"]["windows_compared"] > 0
    for key in ("push_trivet/success_rate", "push_trivet/trivet_progress_cm", "push_trivet/hand_path_error_px",
                "clear_table/success_rate", "clear_table/cleared_fraction"):
        assert key in res["metrics"], key
    assert res["upstream"]["manipulation"]["source"] == "stage_store"


def test_the_servo_compares_the_prediction_made_delta_steps_before_and_skips_steps_without_one():
    """The servo's error at step t is Ŷ predicted at t-Δ minus where the gripper is: a step with nothing detected
    leaves a gap in that history (it used to shift it by a call, comparing predictions from the wrong step)."""
    from ego_lightning.models.manipulation import ManipulationPolicy
    from ego_lightning.sim.policies import NetworkControl

    ctl = NetworkControl(ManipulationPolicy().eval(), "ours", servo_gain=0.5, delta=3)
    z, here = np.zeros(7), np.array([100.0, 100.0])
    for t in (0, 1, 2):  # nothing Δ=3 steps old yet: no correction
        ctl.act("right", z, here, np.array([100.0 + 10 * t, 100.0]), t=t)
        assert np.all(ctl._integral["right"] == 0)
    ctl.act("right", z, here, np.array([0.0, 0.0]), t=3)  # the step-0 prediction (100, 100) is where it is: no error
    assert np.all(ctl._integral["right"] == 0)
    ctl.act("right", z, here, np.array([0.0, 0.0]), t=5)  # step 4 had no prediction; step 5 compares step 2's (120)
    np.testing.assert_allclose(ctl._integral["right"], [0.5 * 20.0, 0.0])
    ctl.act("right", z, here, np.array([0.0, 0.0]), t=7)  # step 4 predicted nothing: nothing to compare at 7
    np.testing.assert_allclose(ctl._integral["right"], [0.5 * 20.0, 0.0])


def test_the_pull_keeps_a_share_of_ms_answer_to_staying_put_from_difference_to_direct():
    """``sim.control_pull`` β: the differential command plus β (m(Z, Y, Y) - Z). 0 is the pure difference, 1 the
    direct answer m(Z, Y, Ŷ), and values between lie on the line between them; outside [0, 1] it is refused."""
    from ego_lightning.models.manipulation import ManipulationPolicy
    from ego_lightning.sim.evaluate import EpisodeSettings
    from ego_lightning.sim.policies import NetworkControl
    from ego_lightning.utils.errors import UserError

    torch.manual_seed(0)
    policy = ManipulationPolicy().eval()
    z, here, there = np.linspace(-0.5, 0.5, 7), np.array([600.0, 500.0]), np.array([700.0, 400.0])
    cmd = {b: NetworkControl(policy, "ours", form="differential", pull=b).act("right", z, here, there)
           for b in (0.0, 0.25, 1.0)}
    direct = NetworkControl(policy, "ours", form="direct").act("right", z, here, there)
    np.testing.assert_allclose(cmd[1.0], direct, atol=1e-5)
    np.testing.assert_allclose(cmd[0.25], 0.75 * cmd[0.0] + 0.25 * direct, atol=1e-5)
    assert np.abs(cmd[0.0] - direct).max() > 1e-3  # the two forms differ, so the line is not a point
    with pytest.raises(UserError, match=r"control_pull must be in \[0, 1\]"):
        NetworkControl(policy, "ours", pull=1.5)
    with pytest.raises(ValueError, match="sim.control_pull"):
        EpisodeSettings.of({"control_pull": -0.1})


def test_a_perception_of_another_horizon_is_refused(tiny_pipeline, tmp_path):
    """A regressor trained for Δ=30 frames, asked to drive a loop whose oracle, servo and path error look Δ=10 ahead:
    a clear error naming both, before any episode runs."""
    from ego_lightning.rollout import rollout
    from ego_lightning.utils.errors import UserError

    cfg = _rollout_cfg(tmp_path / "run", ["scale=tiny", "perception=ours", "control=ik", "episodes=1", "sim.delta=10",
                                          f"perception_ckpt={tiny_pipeline.regressor_ckpt}"])
    with pytest.raises(UserError, match=r"predicts Δ=30 frames ahead, but sim.delta=10 .* data.delta=10"):
        rollout(cfg)
    assert not (tmp_path / "run" / "results.json").exists()


def test_a_stretched_k_window_is_refused(robot):
    per = FuturePerception(_scripted_predictor(3))
    with pytest.raises(ValueError, match="perception_every=3 with a K=3 perception"):
        run_episode(robot, "push_trivet", 0, per, HoldControl(), num_frames=40, perception_every=3)


def test_wilson_interval_matches_the_textbook_values():
    from ego_lightning.sim.diagnose import wilson_interval

    assert wilson_interval(17, 20) == pytest.approx((0.6396, 0.9476), abs=1e-4)
    assert wilson_interval(0, 20) == pytest.approx((0.0, 0.1611), abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_each_learned_control_gets_its_form_and_a_bad_one_is_refused():
    """`sim.control_form`: ours sends m's answer minus its answer to "stay" (it is fed its own pose), base sends its
    output as is (nothing fed back); one word sets both; anything else is a clear error."""
    from ego_lightning.models.manipulation import ManipulationPolicy
    from ego_lightning.sim.evaluate import EpisodeSettings, make_combination

    policy = ManipulationPolicy(variants=("ours", "base")).eval()
    assert EpisodeSettings().control_form == {"ours": "differential", "base": "direct"}
    assert make_combination("oracle", "ours", None, policy=policy)[1].form == "differential"
    assert make_combination("oracle", "base", None, policy=policy)[1].form == "direct"
    assert make_combination("oracle", "base", {"control_form": "differential"}, policy=policy)[1].form == "differential"
    with pytest.raises(ValueError, match="sim.control_form"):
        EpisodeSettings(control_form={"ours": "sideways"})


def test_a_kinematic_query_of_a_pose_leaves_the_simulated_arm_as_it_was(robot):
    """`sim.control_form=commanded` asks where a commanded pose puts the gripper in the middle of an episode: the
    arm's joint positions and velocities must come back as they were, or the query would move the robot."""
    import pybullet as p

    ids = robot._arm_ids["right"]
    for k, idx in enumerate(ids):
        p.resetJointState(robot.body, idx, 0.1 * k, targetVelocity=0.05 * (k + 1), physicsClientId=robot.client)
    before = p.getJointStates(robot.body, ids, physicsClientId=robot.client)
    q = np.array([0.6, -0.8, 0.1, 1.5, -0.1, 0.85, 0.0])
    tip = robot.gripper_position_at("right", q)
    after = p.getJointStates(robot.body, ids, physicsClientId=robot.client)
    assert np.allclose([s[0] for s in after], [s[0] for s in before])
    assert np.allclose([s[1] for s in after], [s[1] for s in before])
    assert np.allclose(tip, robot.forward_kinematics("right", q[None])[0])
    assert not np.allclose(tip, robot.forward_kinematics("right", np.array([[0.1 * k for k in range(7)]]))[0])


def test_callback_scores_the_no_motion_row_with_its_perception_checkpoint(tiny_pipeline, tmp_path):
    """table4's "No-motion perception + Our control" row runs the regressor checkpoint's hand network (it used to
    say "not yet": the callback handed a predictor to perception `ours` only)."""
    from ego_lightning.callbacks import SimRollout
    from ego_lightning.modules.manipulation import ManipulationModule

    cb = SimRollout(combinations=[{"name": "No-motion perception + Our control", "perception": "no_motion",
                                   "control": "ours"}],
                    episodes=1, tasks=["push_trivet"], seed=1000, videos=0, out_dir=str(tmp_path),
                    perception_ckpt=tiny_pipeline.regressor_ckpt,
                    settings={"image_size": [128, 72], "frames": {"push_trivet": 30}})
    got = cb.rollout(None, ManipulationModule().eval(), final=False)
    row = got[next(iter(got))]
    assert "status" not in row, row
    assert row["metrics"]["push_trivet/success_rate"]["n"] == 1
