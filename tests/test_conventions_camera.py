"""Conventions and camera: quaternions, projection against the SPEED formula and OpenCV, pixel centres."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cpdgen.camera import CameraModel, camera_from_config, tight_box
from cpdgen.config import CameraConfig
from cpdgen.conventions import (
    R_BLENDER_CAM_FROM_CV,
    blender_camera_matrix_world,
    dcm_from_speed_quat,
    rotation_from_speed_quat,
    speed_quat_from_rotation,
)

SPEEDPLUS = camera_from_config(CameraConfig(preset="speedplus"))
SPEED = camera_from_config(CameraConfig(preset="speed"))

quats = st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 1e-3)
points = st.lists(st.floats(-3, 3, allow_nan=False), min_size=3, max_size=3)


def test_speed_preset_matches_consumers_hard_coded_camera():
    assert SPEED.width == 1920 and SPEED.height == 1200
    assert SPEED.fx == pytest.approx(0.0176 / 5.86e-6, rel=1e-15) == pytest.approx(3003.4129692832767)
    assert (SPEED.cx, SPEED.cy) == (960.0, 600.0)
    h, v = SPEED.fov_deg()
    assert h == pytest.approx(35.45, abs=0.01) and v == pytest.approx(22.59, abs=0.01)


def test_speedplus_camera_json_exact():
    cj = SPEEDPLUS.to_camera_json()
    assert set(cj) == {"Nu", "Nv", "ppx", "ppy", "fx", "fy", "ccx", "ccy", "cameraMatrix", "distCoeffs"}
    assert cj["fx"] == pytest.approx(0.017513075965995915, rel=1e-15)
    assert cj["cameraMatrix"][0][0] == pytest.approx(2988.5795163815555, rel=1e-12)
    assert cj["cameraMatrix"][1][1] == pytest.approx(2988.3401159176124, rel=1e-12)
    assert cj["cameraMatrix"][0][0] == pytest.approx(cj["fx"] / cj["ppx"], rel=1e-15)
    assert cj["distCoeffs"][0] == -0.22383016606510672
    back = CameraModel.from_camera_json(json.loads(json.dumps(cj)))
    np.testing.assert_allclose(back.K, SPEEDPLUS.K, rtol=1e-15)
    assert back.dist_coeffs == SPEEDPLUS.dist_coeffs


@settings(max_examples=200, deadline=None)
@given(quats)
def test_quaternion_round_trip_and_speed_dcm(q):
    q = np.asarray(q) / np.linalg.norm(q)
    R = rotation_from_speed_quat(q)
    # The consumers' quat2dcm is the camera->body DCM: R_cam_from_body is its transpose.
    np.testing.assert_allclose(dcm_from_speed_quat(q).T, R, atol=1e-12)
    q2 = speed_quat_from_rotation(R)
    assert q2[0] >= 0
    assert abs(abs(q2 @ q) - 1.0) < 1e-12
    np.testing.assert_allclose(rotation_from_speed_quat(q2), R, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(quats, points, st.floats(5, 80), st.floats(-0.2, 0.2), st.floats(-0.2, 0.2))
def test_projection_equals_speed_formula_and_opencv(q, p, dist, ox, oy):
    """Our projection = SPEED's (quat2dcm(q).T, K) without distortion and cv2.projectPoints with it, to 1e-6 px."""
    q = np.asarray(q) / np.linalg.norm(q)
    R = rotation_from_speed_quat(q)
    t = np.array([ox * dist, oy * dist, dist])
    pts = np.asarray(p)[None, :] + np.array([[0, 0, 0], [0.5, -0.3, 0.2]])
    # SPEED utilities' projection (pinhole): p_cam = quat2dcm(q).T @ p + r; uv = K p_cam / z
    p_cam = (dcm_from_speed_quat(q).T @ pts.T).T + t
    uv_speed = (SPEED.K @ (p_cam / p_cam[:, 2:3]).T).T[:, :2]
    np.testing.assert_allclose(SPEED.project(pts, R, t), uv_speed, atol=1e-6, rtol=0)
    # OpenCV's projection (distortion, K) on the camera-frame points ...
    uv_cv, _ = cv2.projectPoints(p_cam, np.zeros(3), np.zeros(3), SPEEDPLUS.K, SPEEDPLUS.dist)
    np.testing.assert_allclose(SPEEDPLUS.project(pts, R, t), uv_cv[:, 0, :], atol=1e-6, rtol=0)
    # ... and with the pose as a Rodrigues vector, where cv2.Rodrigues is exact: it rounds angles below 1e-5 rad
    # to zero and loses digits near 180 deg
    rvec, _ = cv2.Rodrigues(R)
    if 1e-4 < np.linalg.norm(rvec) < 3.0:
        uv_cv, _ = cv2.projectPoints(pts, rvec, t, SPEEDPLUS.K, SPEEDPLUS.dist)
        np.testing.assert_allclose(SPEEDPLUS.project(pts, R, t), uv_cv[:, 0, :], atol=1e-6, rtol=0)


def test_batched_projection_equals_single():
    rng = np.random.default_rng(1)
    R = Rotation.random(7, random_state=3).as_matrix()
    t = np.c_[rng.normal(size=(7, 2)), rng.uniform(30, 60, size=7)]
    P = rng.normal(size=(7, 5, 3))
    uv = SPEEDPLUS.project(P, R, t)
    for i in range(7):
        np.testing.assert_array_equal(uv[i], SPEEDPLUS.project(P[i], R[i], t[i]))


def test_pixel_centre_convention():
    """The principal point is pixel (cx, cy) in OpenCV's convention: a point on the axis lands there, and the
    image spans [-0.5, W-0.5]: a pixel's centre is an integer, its edges are half-integers."""
    uv = SPEED.project_cam(np.array([[0.0, 0.0, 10.0]]))
    np.testing.assert_array_equal(uv, [[960.0, 600.0]])
    edge = np.array([[-0.5, -0.5], [1919.5, 1199.5], [-0.5000001, 5.0], [1919.5000001, 5.0]])
    assert SPEED.in_frame(edge).tolist() == [True, True, False, False]
    # A point one focal length to the right by x/z = 1/fx lands exactly one pixel right of the principal point.
    uv = SPEED.project_cam(np.array([[10.0 / SPEED.fx, 0.0, 10.0]]))
    assert uv[0, 0] == pytest.approx(961.0, abs=1e-9)


def test_tight_box():
    uv = np.array([[[1.0, 5.0], [3.0, -2.0], [2.0, 7.0]]])
    np.testing.assert_array_equal(tight_box(uv), [[1.0, -2.0, 3.0, 7.0]])


def test_blender_camera_axes():
    """Blender cameras look down -z with +y up: the OpenCV camera's +z boresight is Blender's -z."""
    M = blender_camera_matrix_world(np.eye(3), np.zeros(3))
    boresight_cv = np.array([0, 0, 1.0])
    boresight_blender_local = np.array([0, 0, -1.0])
    np.testing.assert_array_equal(M[:3, :3] @ boresight_blender_local, boresight_cv)
    np.testing.assert_array_equal(R_BLENDER_CAM_FROM_CV @ R_BLENDER_CAM_FROM_CV, np.eye(3))
    with pytest.raises(ValueError):
        R_BLENDER_CAM_FROM_CV[0, 0] = 2.0


def test_custom_camera_requires_fields_and_scales():
    cam = camera_from_config(
        CameraConfig(preset="custom", width=480, height=300, focal_length_mm=17.6, pixel_pitch_um=23.44)
    )
    assert (cam.cx, cam.cy) == (240.0, 150.0)
    assert cam.fov_deg()[0] == pytest.approx(SPEED.fov_deg()[0], abs=1e-9)
