"""The manipulation network m and base control: layers, the policy's normalisation, overfitting a small log,
offline metrics, checkpoints (read back as a plain ManipulationPolicy), joint-limit clipping."""

from __future__ import annotations

import lightning as L
import numpy as np
import pytest
import torch

from ego_lightning.checkpoints import CheckpointError, manipulation_from, read
from ego_lightning.classes import ARMS, JOINTS
from ego_lightning.data import robot_logs as rl
from ego_lightning.models.manipulation import ManipulationMLP, ManipulationPolicy, layer_widths
from ego_lightning.modules.manipulation import ManipulationModule


@pytest.fixture(scope="module")
def log_root(tmp_path_factory):
    """Three operator logs of 150 frames (Baxter in PyBullet) and camera.json at 256x144."""
    from ego_lightning.sim.baxter import Baxter
    from ego_lightning.sim.camera import baxter_head_camera
    from ego_lightning.sim.operator import generate_operator_log

    root = tmp_path_factory.mktemp("robot_logs")
    cam = baxter_head_camera(256, 144)
    cam.to_json(root / "camera.json")
    robot = Baxter(table=False)
    try:
        for i in range(3):
            rl.write_log(root / "logs" / f"log_{i}.csv", generate_operator_log(i, 150, 30, cam, robot))
    finally:
        robot.close()
    return root


def _dm(root, **kw):
    return rl.RobotLogDataModule(root=str(root), arm="both", batch_size=64, **kw)


def _fit(root, epochs, tmp_path, **model_kw):
    L.seed_everything(0)
    dm = _dm(root)
    model = ManipulationModule(reach_eval_samples=60, **model_kw)
    trainer = L.Trainer(max_epochs=epochs, accelerator="cpu", logger=False, enable_progress_bar=False,
                        enable_model_summary=False, default_root_dir=tmp_path, num_sanity_val_steps=0,
                        enable_checkpointing=False, limit_val_batches=0 if epochs > 10 else 1.0)
    trainer.fit(model, datamodule=dm)
    return model, dm, trainer


def test_paper_layers_and_inputs():
    assert layer_widths(ManipulationMLP(11)) == [32, 32, 32, 16, 16, 16, 7]
    m = ManipulationModule(variants=["ours", "base"])
    assert isinstance(m.policy, ManipulationPolicy) and m.variants == ("ours", "base")
    nets = m.policy.nets
    assert set(nets) == {f"{v}_{a}" for v in ("ours", "base") for a in ARMS}  # one network per arm
    assert nets["ours_right"].in_dim == 11 and nets["base_left"].in_dim == 2
    assert all(k.startswith("policy.") for k in m.state_dict())  # the module adds nothing of its own
    with pytest.raises(ValueError, match="model.variants"):
        ManipulationModule(variants=["mine"])
    with pytest.raises(ValueError, match="model.target"):
        ManipulationPolicy(target="delta")


@pytest.mark.parametrize("target", ["offset", "absolute"])
def test_policy_maths_is_the_normalised_mlp(target):
    """predict_joints is exactly decode(net(normalised inputs)) with the statistics fitted from raw samples, and
    encode_target inverts the decoding (the maths the module had before the policy owned it)."""
    rng = np.random.default_rng(1)
    x = rng.normal([0.1] * 7 + [120, 70, 125, 72], [0.3] * 7 + [40, 20, 40, 20], size=(50, 2, 11)).astype(np.float32)
    y = (x[:, :, :7] + rng.normal(0, 0.05, size=(50, 2, 7))).astype(np.float32)
    torch.manual_seed(0)
    p = ManipulationPolicy(["ours", "base"], target=target).eval()
    p.fit_statistics(x, y)
    np.testing.assert_allclose(p.d_std_left.numpy(), (y[:, 0] - x[:, 0, :7]).std(0) + 1e-6, rtol=1e-5)
    xt, yt = torch.as_tensor(x[:, 1]), torch.as_tensor(y[:, 1])
    z, y0, yf = xt[:, :7], xt[:, 7:9], xt[:, 9:11]
    with torch.no_grad():
        out = p.nets["ours_right"]((xt - p.x_mean_right) / p.x_std_right)
        ref = z + out * p.d_std_right + p.d_mean_right if target == "offset" else out * p.z_std_right + p.z_mean_right
        torch.testing.assert_close(p.predict_joints("ours", "right", z, y0, yf), ref, rtol=0, atol=0)
        out = p.nets["base_right"]((yf - p.x_mean_right[9:11]) / p.x_std_right[9:11])
        torch.testing.assert_close(p.predict_joints("base", "right", z, y0, yf), out * p.z_std_right + p.z_mean_right,
                                   rtol=0, atol=0)
        enc = p.encode_target("ours", "right", yt, z)
        torch.testing.assert_close(p.decode("ours", "right", enc, z), yt, rtol=1e-5, atol=1e-5)


def test_both_arms_samples_and_training_statistics(log_root):
    dm = _dm(log_root)
    dm.setup()
    x, y = dm.datasets["train"][0]
    assert x.shape == (2, 11) and y.shape == (2, 7)
    model = ManipulationModule()
    trainer = L.Trainer(max_epochs=1, logger=False, enable_progress_bar=False, enable_model_summary=False,
                        enable_checkpointing=False)
    trainer.fit(model, datamodule=dm)  # setup copies the training split's statistics
    train_x = dm.datasets["train"].x
    np.testing.assert_allclose(model.policy.x_mean_right.numpy(), train_x[:, 1].mean(0), rtol=1e-4, atol=1e-4)
    assert model.policy.camera["width"] == 256  # the logs' camera travels with the policy
    assert model.policy.delta == 30


def test_m_overfits_a_small_log(log_root):
    torch.manual_seed(0)
    dm = _dm(log_root)
    dm.setup()
    ds = dm.datasets["train"]
    x, y = torch.as_tensor(ds.x), torch.as_tensor(ds.y)
    model = ManipulationModule()
    model.policy.fit_statistics(ds.x, ds.y)
    opt = torch.optim.Adam(model.parameters(), lr=0.02)
    for _ in range(200):  # the module's own loss, full batch
        opt.zero_grad()
        loss = model._loss((x, y))
        loss.backward()
        opt.step()
    with torch.no_grad():
        pred = torch.stack([model.policy.predict_joints("ours", a, x[:, i, :7], x[:, i, 7:9], x[:, i, 9:11])
                            for i, a in enumerate(ARMS)], 1)
    rmse = float(((pred - y) ** 2).mean().sqrt())
    still = float(((x[:, :, :7] - y) ** 2).mean().sqrt())
    assert rmse < 0.5 * still, (rmse, still)


def test_offline_report_and_checkpoint_round_trip(log_root, tmp_path):
    model, dm, trainer = _fit(log_root, 3, tmp_path, variants=["ours", "base"])
    trainer.test(model, datamodule=dm, verbose=False)
    rep = model.test_report
    assert {"joint_rmse", "reach_error_px"} <= set(rep["metrics"])
    assert {"no_motion", "ik", "base"} <= set(rep["references"])
    assert set(rep["metrics_per_class"]) == set(ARMS)
    # PyBullet's IK towards the back-projected target lands on the commanded pixel (the reference row)
    assert rep["references"]["ik"]["metrics"]["reach_error_px"]["mean"] < 5.0
    ckpt = tmp_path / "m.ckpt"
    trainer.save_checkpoint(ckpt)
    loaded = read(ckpt, expect_stage="manipulation")
    back = manipulation_from(loaded)
    assert isinstance(back, ManipulationPolicy) and not back.training
    assert back.variants == ("ours", "base") and back.camera == model.policy.camera and back.delta == 30
    x = torch.as_tensor(dm.datasets["test"].x[:16])
    model.cpu()
    with torch.no_grad():
        for v in back.variants:  # the same weights give bit-identical joints
            for i, a in enumerate(ARMS):
                args = (x[:, i, :7], x[:, i, 7:9], x[:, i, 9:11])
                torch.testing.assert_close(back.predict_joints(v, a, *args), model.policy.predict_joints(v, a, *args),
                                           rtol=0, atol=0)
    # state dicts of checkpoints written before the policy existed (bare keys) load the same
    legacy = {**loaded, "state_dict": {k[len("policy."):]: t for k, t in loaded["state_dict"].items()}}
    old = ManipulationPolicy.from_checkpoint(legacy)
    torch.testing.assert_close(old.predict_joints("ours", "left", *args), back.predict_joints("ours", "left", *args),
                               rtol=0, atol=0)

    # a checkpoint for other joints, or from logs of a camera the robot's 16:9 plane cannot be, is refused by name
    meta = loaded["ego_lightning"]
    assert meta["joints"] == list(JOINTS)
    for bad, what in ((dict(meta, joints=["s0", "s1", "e0", "e1", "w0", "w1"]), "for the joints"),
                      (dict(meta, camera=dict(meta["camera"], width=640, height=480)), "640x480 camera")):
        with pytest.raises(CheckpointError, match=what) as e:
            manipulation_from({**loaded, "ego_lightning": bad})
        assert str(ckpt.resolve()) in str(e.value)
    head = max((k for k in loaded["state_dict"] if k.startswith("policy.nets.ours_right.") and k.endswith("weight")),
               key=lambda k: int(k.split(".")[-2]))
    six = dict(loaded["state_dict"], **{head: loaded["state_dict"][head][:6]})
    with pytest.raises(CheckpointError, match="'ours_right' outputs 6 joint angles"):
        manipulation_from({**loaded, "state_dict": six})


def test_checkpoint_keeps_the_run_config_and_refuses_other_stages(log_root, tmp_path):
    from omegaconf import OmegaConf

    from ego_lightning.callbacks.run_config import RunConfigInCheckpoint

    L.seed_everything(0)
    trainer = L.Trainer(max_epochs=1, accelerator="cpu", logger=False, enable_progress_bar=False,
                        enable_model_summary=False, enable_checkpointing=False, default_root_dir=tmp_path,
                        callbacks=[RunConfigInCheckpoint(OmegaConf.create({"experiment": "manipulation"}),
                                                         "manipulation")])
    trainer.fit(ManipulationModule(), datamodule=_dm(log_root))
    trainer.save_checkpoint(tmp_path / "m.ckpt")
    meta = read(tmp_path / "m.ckpt")["ego_lightning"]
    assert meta["run_config"] == {"experiment": "manipulation"}  # what the callback stored is kept
    assert meta["stage"] == "manipulation" and meta["variants"] == ["ours"] and meta["delta"] == 30
    assert meta["camera"]["width"] == 256
    with pytest.raises(ValueError, match="stage 'hand_net'"):
        ManipulationPolicy.from_checkpoint({"state_dict": {}, "ego_lightning": {"stage": "hand_net"}})
    torch.save({"state_dict": {}, "ego_lightning": {"stage": "hand_net", "format": meta["format"]}},
               tmp_path / "h.ckpt")
    with pytest.raises(CheckpointError, match="stage 'hand_net'"):
        manipulation_from(read(tmp_path / "h.ckpt"))


def test_out_of_limit_angles_are_clipped_with_a_counted_warning(log_root, tmp_path, caplog):
    cols = rl.read_log(log_root / "logs" / "log_0.csv")
    cols["right_e1"][:5] = -0.5  # e1's lower limit is -0.05
    cols["left_s0"][7] = 2.5  # s0's upper limit is 1.7017
    root = tmp_path / "bad"
    rl.write_log(root / "logs" / "log_0.csv", cols)
    rl.write_log(root / "logs" / "log_1.csv", rl.read_log(log_root / "logs" / "log_1.csv"))
    dm = _dm(root, clip_to_limits=True)
    with caplog.at_level("WARNING"):
        dm.setup()
    assert "log_0.csv: clipped 6 joint value(s) outside the URDF limits" in caplog.text
    assert "right_e1: 5" in caplog.text and "left_s0: 1" in caplog.text
    assert dm.clipped_values == 6
    assert float(np.min(dm.datasets["train"].x[:, 1, JOINTS.index("e1")])) >= -0.05 - 1e-6 or \
        "log_0" not in dm.split["train"]


def test_joint_noise_copies_are_consistent_perturbed_poses(log_root):
    """Closed loop the robot's pose leaves the operator's postures; the augmentation shows m perturbed poses whose
    Y_t is their own gripper's projection and whose target is still the logged Z_{t+Δ}."""
    from ego_lightning.sim.baxter import Baxter
    from ego_lightning.sim.camera import CameraCalibration

    plain = _dm(log_root)
    plain.setup()
    dm = _dm(log_root, joint_noise_copies=2, joint_noise_std=0.15)
    dm.setup()
    x0, y0 = plain.datasets["train"].x, plain.datasets["train"].y
    x, y = dm.datasets["train"].x, dm.datasets["train"].y
    n = len(x0)
    assert x.shape == (3 * n, 2, 11) and y.shape == (3 * n, 2, 7)
    np.testing.assert_array_equal(x[:n], x0)  # the originals come first, untouched
    np.testing.assert_array_equal(y, np.concatenate([y0] * 3))  # targets unchanged
    np.testing.assert_array_equal(x[n:, :, 9:11], np.concatenate([x0[:, :, 9:11]] * 2))  # Y_{t+Δ} unchanged
    dz = x[n:, :, :7] - np.concatenate([x0[:, :, :7]] * 2)
    assert 0.08 < dz.std() < 0.16  # perturbed (clipping at the limits shrinks the spread a little)
    np.testing.assert_array_equal(dm.datasets["val"].x, plain.datasets["val"].x)  # val/test as logged
    cam = CameraCalibration.from_json(log_root / "camera.json")
    robot = Baxter(table=False)
    try:
        for i, a in enumerate(ARMS):
            rows = x[n:: max(1, n // 7), i]
            assert np.all(rows[:, :7] >= robot.lower_limits(a) - 1e-6)
            assert np.all(rows[:, :7] <= robot.upper_limits(a) + 1e-6)
            uv = cam.project(robot.forward_kinematics(a, rows[:, :7].astype(np.float64)))
            np.testing.assert_allclose(rows[:, 7:9], uv, atol=0.05)
    finally:
        robot.close()
    with pytest.raises(ValueError, match="joint_noise"):
        rl.joint_noise_samples(x0, y0, ARMS, -1, 0.1, cam)
