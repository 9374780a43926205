"""Baxter in PyBullet (the real URDF) and the operator-like robot log generator (SPEC §2.3, §7)."""

from __future__ import annotations

import importlib.metadata

import numpy as np
import pybullet as p
import pytest

from ego_lightning.classes import ARMS, JOINTS
from ego_lightning.sim import baxter as baxter_mod
from ego_lightning.sim.baxter import NEUTRAL_POSE, TABLE, Baxter, RobotDataMissing, baxter_urdf_path
from ego_lightning.sim.camera import baxter_head_camera, urdf_link_pose
from ego_lightning.sim.operator import WORKSPACE, generate_operator_log, log_columns

# ANCHORS.md: Baxter's URDF limits (radians)
URDF_LIMITS = {
    "s0": (-1.7017, 1.7017),
    "s1": (-2.147, 1.047),
    "e0": (-3.0542, 3.0542),
    "e1": (-0.05, 2.618),
    "w0": (-3.059, 3.059),
    "w1": (-1.5708, 2.094),
    "w2": (-3.059, 3.059),
}

SPEC_COLUMNS = [
    "t",
    "left_u",
    "left_v",
    "left_s0",
    "left_s1",
    "left_e0",
    "left_e1",
    "left_w0",
    "left_w1",
    "left_w2",
    "right_u",
    "right_v",
    "right_s0",
    "right_s1",
    "right_e0",
    "right_e1",
    "right_w0",
    "right_w1",
    "right_w2",
]

FPS = 30
FRAMES = 300  # 10 s


@pytest.fixture(scope="module")
def robot():
    b = Baxter()
    yield b
    b.close()


@pytest.fixture(scope="module")
def camera():
    return baxter_head_camera()


@pytest.fixture(scope="module")
def log(robot, camera):
    return generate_operator_log(seed=7, num_frames=FRAMES, fps=FPS, camera=camera, baxter=robot)


def _joints(log, arm):
    return np.stack([log[f"{arm}_{j}"] for j in JOINTS], axis=1)


def test_urdf_path_is_the_installed_package():
    path = baxter_urdf_path()
    assert path.is_file() and path.name == "baxter.urdf"
    assert path.as_posix().endswith("share/example-robot-data/robots/baxter_description/urdf/baxter.urdf")


def test_missing_robot_data_says_how_to_install(monkeypatch):
    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(baxter_mod.importlib.metadata, "distribution", missing)
    with pytest.raises(RobotDataMissing, match="pip install example-robot-data"):
        baxter_urdf_path()


def test_urdf_has_two_seven_dof_arms_with_its_limits(robot):
    names = {
        p.getJointInfo(robot.body, i, physicsClientId=robot.client)[1].decode()
        for i in range(p.getNumJoints(robot.body, physicsClientId=robot.client))
    }
    for arm in ARMS:
        assert {f"{arm}_{j}" for j in JOINTS} <= names
        assert list(robot.joint_limits[arm]) == list(JOINTS)
        for j, (lo, hi) in URDF_LIMITS.items():
            assert robot.joint_limits[arm][j] == pytest.approx((lo, hi), abs=1e-4), f"{arm}_{j}"
    # meshes resolved to the installed folder, not left as package:// URIs
    files = [vs[4].decode() for vs in p.getVisualShapeData(robot.body, physicsClientId=robot.client) if vs[4]]
    assert len(files) >= 20
    assert all(f.startswith(str(baxter_urdf_path().parents[3])) and f.endswith(".DAE") for f in files)
    assert robot.table_id is not None


def test_set_get_round_trip_and_clipping(robot):
    q = np.array([0.3, -0.4, 0.2, 1.1, -0.5, 0.9, 0.7])
    robot.set_joint_positions("left", q)
    np.testing.assert_allclose(robot.joint_positions("left"), q, atol=1e-12)
    robot.set_joint_positions("right", NEUTRAL_POSE)
    np.testing.assert_allclose(robot.joint_positions("right"), [NEUTRAL_POSE[j] for j in JOINTS], atol=1e-12)
    robot.set_joint_positions("right", {"e1": 1.5})  # partial dict keeps the other joints
    assert robot.joint_positions("right")[JOINTS.index("e1")] == pytest.approx(1.5)
    assert robot.joint_positions("right")[JOINTS.index("w1")] == pytest.approx(NEUTRAL_POSE["w1"])
    robot.set_joint_positions("left", {"s0": 5.0, "e1": -1.0})
    got = robot.joint_positions("left")
    assert got[0] == pytest.approx(URDF_LIMITS["s0"][1], abs=1e-4)
    assert got[3] == pytest.approx(URDF_LIMITS["e1"][0], abs=1e-4)
    with pytest.raises(ValueError, match="elbow"):
        robot.set_joint_positions("left", {"elbow": 1.0})
    with pytest.raises(ValueError, match="shape"):
        robot.set_joint_positions("left", np.zeros(6))
    with pytest.raises(ValueError, match="arm"):
        robot.joint_positions("middle")


def test_neutral_pose_is_mirror_symmetric(robot):
    for arm in ARMS:
        robot.set_joint_positions(arm, NEUTRAL_POSE)
    left, right = robot.gripper_position("left"), robot.gripper_position("right")
    np.testing.assert_allclose(left, right * [1, -1, 1], atol=1e-6)
    assert left[1] > 0.5 and left[0] > 0.4  # the left arm is on the robot's left (+y), in front
    assert left[2] > TABLE.top_z


def test_commanded_targets_are_clipped_and_reached(robot):
    for arm in ARMS:
        robot.set_joint_positions(arm, NEUTRAL_POSE)
    target = dict(NEUTRAL_POSE, s0=-3.0, e1=4.0)  # both beyond the limits
    robot.command_joint_positions("left", target)
    clipped = robot.commanded_joint_positions("left")
    assert clipped[0] == pytest.approx(URDF_LIMITS["s0"][0], abs=1e-4)
    assert clipped[3] == pytest.approx(URDF_LIMITS["e1"][1], abs=1e-4)
    robot.step(480)  # 2 s of physics with gravity
    np.testing.assert_allclose(robot.joint_positions("left"), clipped, atol=0.02)
    # the other arm holds its pose against gravity
    np.testing.assert_allclose(robot.joint_positions("right"), [NEUTRAL_POSE[j] for j in JOINTS], atol=0.02)


def test_forward_and_inverse_kinematics(robot):
    q = np.array([[0.1, -0.3, 0.0, 1.2, 0.0, 0.8, 0.0], [-0.2, -0.6, 0.1, 1.5, 0.2, 0.6, 0.3]])
    fk = robot.forward_kinematics("right", q)
    assert fk.shape == (2, 3)
    robot.set_joint_positions("right", q[1])
    np.testing.assert_allclose(robot.gripper_position("right"), fk[1], atol=1e-9)
    target = np.array([0.7, -0.3, TABLE.top_z + 0.15])
    sol = robot.inverse_kinematics("right", target)
    assert np.linalg.norm(robot.forward_kinematics("right", sol[None])[0] - target) < 0.01


def test_head_camera_comes_from_the_urdf_link(robot):
    state = p.getLinkState(
        robot.body, robot.link_index["head_camera_link"], computeForwardKinematics=True, physicsClientId=robot.client
    )
    pose = urdf_link_pose(robot.urdf_path, "head_camera_link")
    np.testing.assert_allclose(pose[:3, 3], state[4], atol=1e-6)
    np.testing.assert_allclose(pose[:3, :3], np.reshape(p.getMatrixFromQuaternion(state[5]), (3, 3)), atol=1e-6)


def test_log_has_exactly_the_spec_columns(log):
    assert list(log) == SPEC_COLUMNS == list(log_columns())
    for name, values in log.items():
        assert values.shape == (FRAMES,) and values.dtype == np.float64, name
        assert np.all(np.isfinite(values)), name


def test_log_time_and_joint_limits(log, robot):
    dt = np.diff(log["t"])
    assert log["t"][0] == 0.0 and np.all(dt > 0)
    np.testing.assert_allclose(dt, 1.0 / FPS, atol=1e-12)
    for arm in ARMS:
        q = _joints(log, arm)
        assert np.all(q >= robot.lower_limits(arm)) and np.all(q <= robot.upper_limits(arm))
        speed = np.abs(np.diff(q, axis=0)) * FPS
        assert np.all(speed.max(axis=0) <= robot.velocity_limits(arm)), arm  # a plausible, smooth motion
        assert np.all(np.abs(np.diff(q, 2, axis=0)).max(axis=0) < 0.01), arm  # no jumps
        assert q.std(axis=0).max() > 0.1, arm  # both arms really move


def test_log_grippers_stay_over_the_table_in_the_lower_image(log, camera):
    for arm in ARMS:
        u, v = log[f"{arm}_u"], log[f"{arm}_v"]
        inside = (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
        assert inside.mean() >= 0.9, arm
        assert np.median(v) > camera.height / 2, arm  # own hands low in the first-person view
        assert u.std() > 20 and v.std() > 10, arm  # the operator covers the workspace
    assert np.median(log["left_u"]) < camera.width / 2 < np.median(log["right_u"])


def test_log_uv_is_the_projected_gripper(log, robot, camera):
    for frame in (0, 123, FRAMES - 1):
        for arm in ARMS:
            robot.set_joint_positions(arm, _joints(log, arm)[frame])
        for arm in ARMS:
            gripper = robot.gripper_position(arm)
            assert WORKSPACE[arm].contains(gripper, margin=0.15)
            uv = camera.project(gripper[None])[0]
            assert log[f"{arm}_u"][frame] == pytest.approx(uv[0], abs=1e-6)
            assert log[f"{arm}_v"][frame] == pytest.approx(uv[1], abs=1e-6)


def test_log_is_seeded(log, robot, camera):
    again = generate_operator_log(seed=7, num_frames=FRAMES, fps=FPS, camera=camera, baxter=robot)
    for name in SPEC_COLUMNS:
        np.testing.assert_array_equal(again[name], log[name])
    other = generate_operator_log(seed=8, num_frames=FRAMES, fps=FPS, camera=camera, baxter=robot)
    assert not np.allclose(other["left_s0"], log["left_s0"])
    assert not np.allclose(other["right_u"], log["right_u"])


def test_log_restores_a_reused_robot_and_matches_a_fresh_one(robot, camera):
    robot.set_joint_positions("left", NEUTRAL_POSE)
    before = robot.joint_positions("left")
    reused = generate_operator_log(seed=3, num_frames=40, camera=camera, baxter=robot)
    np.testing.assert_allclose(robot.joint_positions("left"), before, atol=1e-12)
    fresh = generate_operator_log(seed=3, num_frames=40, camera=camera)  # loads its own Baxter
    for name in SPEC_COLUMNS:
        np.testing.assert_array_equal(fresh[name], reused[name])


def test_log_pixels_follow_the_camera_size(log, robot, camera):
    small = generate_operator_log(seed=7, num_frames=FRAMES, fps=FPS, camera=camera.resized(320, 180), baxter=robot)
    for arm in ARMS:
        np.testing.assert_allclose(small[f"{arm}_u"], log[f"{arm}_u"] / 4, atol=1e-9)
        np.testing.assert_allclose(small[f"{arm}_v"], log[f"{arm}_v"] / 4, atol=1e-9)
        np.testing.assert_array_equal(small[f"{arm}_e1"], log[f"{arm}_e1"])


def test_borrowed_client_is_left_connected():
    client = p.connect(p.DIRECT)
    try:
        b = Baxter(client=client, table=False)
        assert b.table_id is None
        assert p.getNumBodies(physicsClientId=client) == 1
        b.close()
        assert p.isConnected(client) and p.getNumBodies(physicsClientId=client) == 0
    finally:
        p.disconnect(client)


def test_bad_log_arguments():
    with pytest.raises(ValueError, match="num_frames"):
        generate_operator_log(seed=0, num_frames=0)
