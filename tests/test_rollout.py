"""The simulated tasks, the robot camera, the episode loop, the rollout entry point and the sim-rollout callback."""

from __future__ import annotations

import json

import lightning as L
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from ego_lightning.classes import ARMS
from ego_lightning.config import CONF_DIR
from ego_lightning.sim.baxter import Baxter
from ego_lightning.sim.camera import baxter_head_camera
from ego_lightning.sim.episode import run_episode, summarise
from ego_lightning.sim.policies import (
    FuturePerception,
    HoldControl,
    IKControl,
    NotYet,
    Observation,
    OraclePerception,
    load_future_predictor,
    make_perception,
)
from ego_lightning.sim.robot_camera import hand_box_offsets, render_robot_frame
from ego_lightning.sim.scene import TaskScene, sample_layout
from ego_lightning.utils.run import UserError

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


def test_episodes_are_seeded(robot):
    a = run_episode(robot, "push_trivet", 5, OraclePerception(), HoldControl(), num_frames=60)
    b = run_episode(robot, "push_trivet", 5, OraclePerception(), HoldControl(), num_frames=60)
    assert a.hand_path_error_px == b.hand_path_error_px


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


def test_future_perception_turns_box_centres_into_palm_positions():
    seen = []

    def predictor(window):
        seen.append(tuple(window.shape))
        return {"my_right": ([100.0, 50.0, 140.0, 90.0], 0.9), "my_left": ([0, 0, 10, 10], 0.1)}

    per = FuturePerception(predictor, k=2, score_threshold=0.5)
    per.reset(None)
    frame = np.zeros((72, 128, 3), np.uint8)
    obs = Observation(0, frame, {}, {"right": np.array([5.0, -10.0])}, {})
    assert per.predict(obs) == {}  # fewer than K frames: nothing predicted
    out = per.predict(obs)
    assert seen == [(2, 3, 72, 128)] and set(out) == {"right"}  # low-score left dropped
    np.testing.assert_allclose(out["right"], [120 * 10 - 5.0, 70 * 10 + 10.0])


def test_not_yet_and_wrong_checkpoints(tmp_path):
    with pytest.raises(NotYet, match="later baseline"):
        make_perception("ssd_future")
    with pytest.raises(NotYet, match="perception_ckpt"):
        make_perception("ours")
    torch.save({"state_dict": {}, "ego_lightning": {"stage": "manipulation"}}, tmp_path / "m.ckpt")
    with pytest.raises(UserError, match="stage 'manipulation'; perception=ours needs a future-regressor"):
        load_future_predictor(tmp_path / "m.ckpt")
    (tmp_path / "junk.ckpt").write_text("not a checkpoint")
    with pytest.raises(UserError, match="not a PyTorch Lightning checkpoint"):
        load_future_predictor(tmp_path / "junk.ckpt")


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
                                           "frames.push_trivet=45"])
    res = rollout(cfg)
    saved = json.loads((tmp_path / "hold" / "results.json").read_text())
    assert saved["stage"] == "rollout" and saved["metrics"]["push_trivet/success_rate"]["mean"] == 0.0
    assert {"push_trivet/trivet_progress_cm", "push_trivet/hand_path_error_px"} <= set(res["metrics"])
    assert len(saved["extra"]["videos"]) == 1 and (tmp_path / "hold" / "videos").is_dir()
    cfg = _rollout_cfg(tmp_path / "ssd", ["perception=ssd_future", "control=ik", "episodes=1"])
    saved = rollout(cfg)
    assert saved["metrics"] == {} and saved["extra"]["status"].startswith("not yet")


def test_callback_runs_on_a_tiny_trainer_and_logs_its_keys(tmp_path):
    from lightning.pytorch.loggers import CSVLogger

    from ego_lightning.callbacks import SimRollout
    from ego_lightning.data import robot_logs as rl
    from ego_lightning.modules.manipulation import ManipulationModule

    rng = np.random.default_rng(0)
    for i in range(3):  # random logs: the callback's plumbing, not the network's skill, is tested here
        cols = {"t": np.arange(60) / 30.0}
        for arm in ARMS:
            cols[f"{arm}_u"], cols[f"{arm}_v"] = rng.uniform(0, 256, 60), rng.uniform(0, 144, 60)
            for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2"):
                cols[f"{arm}_{j}"] = rng.uniform(-0.3, 0.3, 60) + (0.8 if j == "e1" else 0.0)
        rl.write_log(tmp_path / "logs" / f"log_{i}.csv", cols)
    baxter_head_camera(256, 144).to_json(tmp_path / "camera.json")
    dm = rl.RobotLogDataModule(root=str(tmp_path), arm="both")
    cb = SimRollout(combinations=[{"name": "Oracle perception + Our control", "perception": "oracle", "control": "ours"},
                                  {"name": "Base SSD + Our control", "perception": "ssd_future", "control": "ours"}],
                    episodes=1, tasks=["push_trivet"], frames={"push_trivet": 40}, videos=1, image_size=(128, 72),
                    out_dir=str(tmp_path / "run"))
    logger = CSVLogger(tmp_path / "csv", name="")
    trainer = L.Trainer(max_epochs=1, logger=logger, callbacks=[cb], enable_progress_bar=False,
                        enable_model_summary=False, enable_checkpointing=False, default_root_dir=tmp_path)
    model = ManipulationModule()
    trainer.fit(model, datamodule=dm)
    logged = cb.last["scalars"]
    for key in ("sim/push_trivet/success_rate", "sim/push_trivet/trivet_progress_cm",
                "sim/push_trivet/hand_path_error_px", "sim/oracle_ours/push_trivet/success_rate"):
        assert key in logged
    csv = next((tmp_path / "csv").rglob("metrics.csv")).read_text()
    assert "sim/push_trivet/success_rate" in csv.splitlines()[0]
    assert "sim/push_trivet/success_rate" in model.test_report["metrics"]
    combos = model.test_report["extra"]["sim_rollout"]["combinations"]
    assert combos["ssd_future_ours"]["status"].startswith("not yet")
    assert "not yet" in model.test_report["extra"]["sim_rollout"]["table"]
    assert list((tmp_path / "run" / "sim_rollout").glob("*.mp4"))


def test_feature_ring_runs_g_on_the_newest_frame_and_keeps_the_last_k_maps():
    """The ring buffer gives r exactly [g(X_{t-K+1}), ..., g(X_t)] (the first call repeats the newest map)."""
    from collections import deque

    from ego_lightning.sim.policies import FeatureRingPredictor

    class G:
        image_size = (8, 4)
        calls = 0

        def eval(self):
            return self

        def g(self, x):
            G.calls += 1
            assert x.shape[0] == 1  # the newest frame only
            return x.mean(1, keepdim=True).repeat(1, 3, 1, 1) + torch.arange(3.0)[None, :, None, None]

        def h(self, f):
            return [{"boxes": torch.tensor([[0.0, 0.0, 4.0, 2.0]]), "scores": torch.tensor([0.9]),
                     "labels": torch.tensor([2])}]

    class R:
        def eval(self):
            return self

        def __call__(self, x):
            self.last = x.clone()
            return x

    k, g, r = 4, G(), R()
    pred, ref = FeatureRingPredictor(g, r, k), deque(maxlen=k)
    for t in range(7):
        frame = torch.rand(1, 3, 4, 8)
        out = pred(frame)
        ref.append(g.g(frame))
        while len(ref) < k:
            ref.appendleft(ref[0])
        torch.testing.assert_close(r.last, torch.cat(list(ref), 1), rtol=0, atol=0)
    assert G.calls == 14 and out["my_right"][0] == [0.0, 0.0, 4.0, 2.0]
    pred.reset()
    frame = torch.rand(1, 3, 4, 8)
    pred(frame)
    torch.testing.assert_close(r.last, g.g(frame).repeat(1, k, 1, 1), rtol=0, atol=0)


def test_episode_reports_where_the_time_goes(robot):
    timings: dict = {}
    res = run_episode(robot, "push_trivet", 3, OraclePerception(30), HoldControl(), num_frames=30, timings=timings)
    assert set(timings) == {"render", "perception", "control", "physics"}
    assert timings["physics"] > 0 and sum(timings.values()) <= res.steps / res.steps_per_s + 1e-3
