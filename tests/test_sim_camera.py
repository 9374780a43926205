"""CameraCalibration: pinhole projection, camera.json, resizing, and Baxter's head camera."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ego_lightning.sim.camera import CAMERA_JSON_KEYS, HEAD_CAMERA_PITCH_DEG, CameraCalibration, baxter_head_camera


def _rot_z(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])


def _camera(width=640, height=480, fx=500.0, fy=450.0, cx=320.0, cy=240.0, rot=None, trans=(0.1, -0.2, 2.0)):
    m = np.eye(4)
    m[:3, :3] = np.eye(3) if rot is None else rot
    m[:3, 3] = trans
    return CameraCalibration(width=width, height=height, fx=fx, fy=fy, cx=cx, cy=cy, world_to_camera=m)


def test_project_matches_hand_computed_pinhole():
    cam = _camera()
    # Identity rotation, t = (0.1, -0.2, 2.0): camera point = world point + t.
    pts = np.array([[0.0, 0.0, 0.0], [0.4, 0.6, 1.0], [-0.5, 0.2, -1.0]])
    expected = np.array(
        [
            [500 * 0.1 / 2.0 + 320, 450 * -0.2 / 2.0 + 240],  # (345, 195)
            [500 * 0.5 / 3.0 + 320, 450 * 0.4 / 3.0 + 240],
            [500 * -0.4 / 1.0 + 320, 450 * 0.0 / 1.0 + 240],
        ]
    )
    np.testing.assert_allclose(cam.project(pts), expected, atol=1e-9)
    assert cam.project(pts).shape == (3, 2)

    # 90 deg about z: camera (x, y, z) = (-y_w, x_w, z_w) + t.
    rot = _camera(rot=_rot_z(90.0), trans=(0.0, 0.0, 1.0))
    uv = rot.project(np.array([[0.2, 0.1, 1.0]]))  # camera point (-0.1, 0.2, 2.0)
    np.testing.assert_allclose(uv, [[500 * -0.1 / 2 + 320, 450 * 0.2 / 2 + 240]], atol=1e-9)


def test_in_front_and_in_image():
    cam = _camera(trans=(0.0, 0.0, 0.0))
    pts = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [10.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(cam.in_front(pts), [True, False, True, False])
    np.testing.assert_array_equal(cam.in_image(pts[:3]), [True, False, False])


def test_json_round_trip_and_exact_keys(tmp_path):
    cam = _camera(rot=_rot_z(30.0))
    path = tmp_path / "sub" / "camera.json"
    cam.to_json(path)
    obj = json.loads(path.read_text())
    assert list(obj) == list(CAMERA_JSON_KEYS)
    assert set(obj) == {"width", "height", "fx", "fy", "cx", "cy", "world_to_camera"}
    # row-major: row 0 ends with the x translation
    assert obj["world_to_camera"][0][3] == pytest.approx(0.1)
    assert obj["world_to_camera"][3] == [0.0, 0.0, 0.0, 1.0]
    back = CameraCalibration.from_json(path)
    assert back == cam
    assert back.world_to_camera.dtype == np.float64 and back.world_to_camera.shape == (4, 4)
    pts = np.random.default_rng(0).uniform(-1, 1, size=(5, 3))
    np.testing.assert_array_equal(back.project(pts), cam.project(pts))
    assert not list(tmp_path.glob("sub/.*"))  # no temp files left by the atomic write


def _write(tmp_path, obj):
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(obj))
    return path


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda o: o.pop("fy"), "fy"),
        (lambda o: o.pop("world_to_camera"), "world_to_camera"),
        (lambda o: o.__setitem__("world_to_camera", [[1, 0, 0], [0, 1, 0], [0, 0, 1]]), "world_to_camera"),
        (
            lambda o: o.__setitem__("world_to_camera", [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
            "world_to_camera",
        ),
        (lambda o: o.__setitem__("width", 0), "width"),
        (lambda o: o.__setitem__("height", 720.5), "height"),
        (lambda o: o.__setitem__("fx", "wide"), "fx"),
        (lambda o: o.__setitem__("fx", -3.0), "fx"),
        (lambda o: o.__setitem__("lens", "fisheye"), "lens"),
    ],
)
def test_bad_camera_json_names_file_and_field(tmp_path, mutate, field):
    obj = _camera().to_dict()
    mutate(obj)
    path = _write(tmp_path, obj)
    with pytest.raises(ValueError) as err:
        CameraCalibration.from_json(path)
    assert str(path) in str(err.value)
    assert field in str(err.value)


def test_invalid_json_names_file(tmp_path):
    path = tmp_path / "camera.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match="camera.json"):
        CameraCalibration.from_json(path)


def test_resized_keeps_principal_point_proportional():
    cam = _camera(width=1280, height=720, fx=900.0, fy=880.0, cx=650.0, cy=350.0)
    small = cam.resized(320, 240)
    assert (small.width, small.height) == (320, 240)
    assert small.cx / small.width == pytest.approx(cam.cx / cam.width)
    assert small.cy / small.height == pytest.approx(cam.cy / cam.height)
    assert small.fx == pytest.approx(900.0 / 4) and small.fy == pytest.approx(880.0 / 3)
    pts = np.array([[0.3, -0.1, 1.0], [-0.2, 0.2, 0.5]])
    np.testing.assert_allclose(small.project(pts), cam.project(pts) * [320 / 1280, 240 / 720], atol=1e-9)
    np.testing.assert_array_equal(small.world_to_camera, cam.world_to_camera)


def test_baxter_head_camera_is_a_downward_first_person_view():
    cam = baxter_head_camera()
    assert (cam.width, cam.height) == (1280, 720)
    c2w = cam.camera_to_world
    x_axis, y_axis, z_axis = c2w[:3, 0], c2w[:3, 1], c2w[:3, 2]
    assert z_axis[2] == pytest.approx(-math.sin(math.radians(HEAD_CAMERA_PITCH_DEG)))  # looks 55 deg down
    assert z_axis[0] > 0.5  # ... forwards, over the table
    np.testing.assert_allclose(x_axis, [0.0, -1.0, 0.0], atol=1e-9)  # image right = robot's right
    assert y_axis[2] < 0  # image down = world down-ish
    assert 0.6 < cam.position[2] < 0.9  # head height above the base frame
    # A gripper over the table just in front of the robot lands in the lower half, centred;
    # the robot's left (+y) shows on the image's left.
    uv = cam.project(np.array([[0.7, 0.0, -0.05], [0.7, 0.3, -0.05], [0.7, -0.3, -0.05]]))
    assert uv[0, 0] == pytest.approx(640.0) and uv[0, 1] > 360
    assert uv[1, 0] < 640 < uv[2, 0]
    # other sizes are the same camera
    small = baxter_head_camera(320, 180)
    np.testing.assert_allclose(small.project(np.array([[0.7, 0.3, -0.05]])), uv[1:2] / 4, atol=1e-9)


def test_opengl_matrices_render_where_project_says():
    """PyBullet's renderer, fed the calibration's OpenGL matrices, draws a marker at project()'s pixel."""
    p = pytest.importorskip("pybullet")
    m = np.eye(4)
    m[:3, :3] = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # look along +x, x right = -y
    m[:3, 3] = [0.0, 0.0, 0.0]
    cam = CameraCalibration(width=160, height=120, fx=150.0, fy=140.0, cx=70.0, cy=66.0, world_to_camera=m)
    centre = np.array([2.0, 0.3, 0.2])  # left and up of the axis: u < cx, v < cy
    client = p.connect(p.DIRECT)
    try:
        vis = p.createVisualShape(p.GEOM_SPHERE, radius=0.03, rgbaColor=[1, 0, 0, 1], physicsClientId=client)
        p.createMultiBody(baseMass=0, baseVisualShapeIndex=vis, basePosition=centre.tolist(), physicsClientId=client)
        rgba = p.getCameraImage(
            cam.width,
            cam.height,
            viewMatrix=cam.opengl_view_matrix(),
            projectionMatrix=cam.opengl_projection_matrix(),
            renderer=p.ER_TINY_RENDERER,
            physicsClientId=client,
        )[2]
    finally:
        p.disconnect(client)
    img = np.asarray(rgba, dtype=np.uint8).reshape(cam.height, cam.width, 4)
    red = (img[..., 0] > 150) & (img[..., 1] < 80) & (img[..., 2] < 80)
    assert red.sum() > 5
    rows, cols = np.nonzero(red)
    seen = np.array([cols.mean() + 0.5, rows.mean() + 0.5])  # pixel centres
    expected = cam.project(centre[None])[0]
    assert expected[0] < cam.cx and expected[1] < cam.cy
    np.testing.assert_allclose(seen, expected, atol=1.0)
