"""Calibration: scale, checkerboard camera recovery, homography round trips, storage."""

import cv2
import numpy as np
import pytest

from filwind import UserError
from tracking.calibration import (
    CALIBRATIONS, CameraModel, HomographyCalibration, ScaleCalibration, calibrate_checkerboard,
    calibrate_markers, calibrate_scale, load_calibration, save_calibration,
)
from tracking.synthetic import render_checkerboard

SIZE = (640, 480)
K_TRUE = np.array([[800.0, 0.0, 321.5], [0.0, 800.0, 238.7], [0.0, 0.0, 1.0]])
DIST_TRUE = np.array([-0.12, 0.05, 0.0008, -0.0005, 0.0])
PATTERN = (9, 6)
SQUARE_M = 0.02


def _rotation(rx, ry, rz):
    rot, _ = cv2.Rodrigues(np.array([rx, ry, rz], float))
    return rot


def _views():
    """Six board poses (rotation vector, board-centre offset, distance) filling most of the frame."""
    poses = [(0.05, -0.03, 0.02, 0.0, 0.0, 0.36), (0.45, 0.10, 0.05, 0.01, 0.0, 0.40),
             (-0.40, 0.05, -0.1, -0.01, 0.005, 0.40), (0.10, 0.45, 0.2, 0.0, -0.01, 0.42),
             (0.05, -0.45, -0.15, 0.005, 0.01, 0.40), (0.30, 0.30, 0.3, 0.0, 0.0, 0.44)]
    centre = np.array([(PATTERN[0] - 1) / 2, (PATTERN[1] - 1) / 2, 0.0]) * SQUARE_M
    cams = []
    for rx, ry, rz, dx, dy, z in poses:
        rot = _rotation(rx, ry, rz)
        cams.append(CameraModel(camera_matrix=K_TRUE, dist_coeffs=DIST_TRUE, rotation=rot,
                                translation=np.array([dx, dy, z]) - rot @ centre, image_size=SIZE))
    return cams, [render_checkerboard(c, pattern=PATTERN, square_m=SQUARE_M) for c in cams]


@pytest.fixture(scope="module")
def board_views():
    return _views()


def test_checkerboard_recovers_known_camera(board_views):
    cams, images = board_views
    res = calibrate_checkerboard(images, pattern=PATTERN, square_m=SQUARE_M, plane_view=0)
    assert res, res.message
    cam = res.calibration
    assert res.n_views_used == len(images)
    # 2x2-supersampled 8-bit boards: corner noise ~0.1-0.2 px, so the fit is a few tenths
    assert res.rms_px < 0.25
    # intrinsics: focal within 0.5 %, principal point within 4 px (0.6 % of the width),
    # radial k1 within 0.02 of the truth (-0.12)
    assert cam.camera_matrix[0, 0] == pytest.approx(800.0, rel=5e-3)
    assert cam.camera_matrix[1, 1] == pytest.approx(800.0, rel=5e-3)
    assert abs(cam.camera_matrix[0, 2] - 321.5) < 4.0 and abs(cam.camera_matrix[1, 2] - 238.7) < 4.0
    assert abs(cam.dist_coeffs[0] - DIST_TRUE[0]) < 0.02
    # what the tracker needs: the plane-view pose maps traverse-plane points to pixels like the
    # true camera within 0.15 px, and pixels back onto the plane within 0.1 px (~45 um here)
    rng = np.random.default_rng(3)
    uv = rng.uniform([0.0, 0.0], [0.16, 0.10], size=(50, 2))
    err = cam.plane_to_pixels(uv) - cams[0].plane_to_pixels(uv)
    assert np.abs(err).max() < 0.15
    back = cam.pixels_to_plane(cams[0].plane_to_pixels(uv))
    assert np.abs(back - uv).max() < 0.1 * 0.36 / 800.0


def test_checkerboard_reports_failure_without_pattern():
    blank = [np.full((120, 160), 128, np.uint8)] * 3
    res = calibrate_checkerboard(blank, pattern=PATTERN, square_m=SQUARE_M)
    assert not res and res.calibration is None and "found in 0 of 3" in res.message


def test_camera_projection_and_back_projection_round_trip():
    rng = np.random.default_rng(7)
    cam = CameraModel(camera_matrix=K_TRUE, dist_coeffs=DIST_TRUE, rotation=_rotation(0.2, -0.1, 0.3),
                      translation=np.array([-0.02, 0.01, 0.4]), image_size=SIZE)
    xyz = np.column_stack([rng.uniform(-0.05, 0.05, (40, 2)), np.full(40, 0.012)])
    px = cam.project(xyz)
    # project equals OpenCV on the same pose
    ref, _ = cv2.projectPoints(xyz, cv2.Rodrigues(cam.rotation)[0], cam.translation, K_TRUE, DIST_TRUE)
    np.testing.assert_allclose(px, ref.reshape(-1, 2), atol=1e-9)
    back = cam.back_project(px, plane_point_m=(0, 0, 0.012), plane_normal=(0, 0, 1))
    np.testing.assert_allclose(back, xyz, atol=1e-9)
    # behind the camera: no image point; a plane behind the camera: no world point
    behind = cam.centre_m - 0.1 * cam.rotation[2]
    assert np.isnan(cam.project(behind[None, :])).all()
    assert np.isnan(cam.back_project(px[:1], plane_point_m=behind, plane_normal=cam.rotation[2])).all()


def test_homography_from_markers_round_trip():
    rng = np.random.default_rng(11)
    cam = CameraModel(camera_matrix=K_TRUE, dist_coeffs=np.zeros(5), rotation=_rotation(0.3, 0.2, 0.1),
                      translation=np.array([-0.03, -0.02, 0.35]), image_size=SIZE)
    uv = rng.uniform(0.0, 0.06, size=(12, 2))
    res = calibrate_markers(cam.plane_to_pixels(uv), uv)
    assert res and isinstance(res.calibration, HomographyCalibration)
    assert res.rms_px < 1e-4
    probe = rng.uniform(0.0, 0.06, size=(30, 2))
    np.testing.assert_allclose(res.calibration.plane_to_pixels(probe), cam.plane_to_pixels(probe),
                               atol=1e-6)
    # exact marker data: the fitted homography is exact to float round-off (< 1e-4 px, 10 nm)
    np.testing.assert_allclose(res.calibration.pixels_to_plane(cam.plane_to_pixels(probe)), probe,
                               atol=1e-8)
    with pytest.raises(UserError, match="plane z = 0"):
        res.calibration.project([[0.0, 0.0, 0.01]])


def test_markers_with_known_intrinsics_recover_pose():
    rng = np.random.default_rng(5)
    truth = CameraModel(camera_matrix=K_TRUE, dist_coeffs=DIST_TRUE, rotation=_rotation(0.1, -0.2, 0.05),
                        translation=np.array([-0.03, -0.02, 0.3]), image_size=SIZE)
    uv = rng.uniform(0.0, 0.06, size=(8, 2))
    intrinsics = CameraModel(camera_matrix=K_TRUE, dist_coeffs=DIST_TRUE, image_size=SIZE)
    res = calibrate_markers(truth.plane_to_pixels(uv), uv, camera=intrinsics)
    assert res and isinstance(res.calibration, CameraModel)
    np.testing.assert_allclose(res.calibration.translation, truth.translation, atol=1e-6)
    np.testing.assert_allclose(res.calibration.rotation, truth.rotation, atol=1e-6)


def test_scale_calibration():
    cal = calibrate_scale((10.0, 20.0), (110.0, 20.0), 0.005, origin_px=(10.0, 20.0))
    assert cal.pixel_size_m == pytest.approx(5e-5, rel=1e-12)
    np.testing.assert_allclose(cal.pixels_to_plane([[110.0, 40.0]]), [[0.005, 0.001]], atol=1e-15)
    assert ScaleCalibration.from_mm_per_px(0.047).pixel_size_m == pytest.approx(4.7e-5)
    xyz = np.array([[0.001, 0.002, 0.03]])
    np.testing.assert_allclose(cal.project(xyz), [[10.0 + 20.0, 20.0 + 40.0]], atol=1e-9)
    np.testing.assert_allclose(cal.back_project(cal.project(xyz), plane_point_m=(0, 0, 0.03)), xyz,
                               atol=1e-15)
    np.testing.assert_allclose(cal.metres_per_pixel([[5.0, 5.0]]), [5e-5], rtol=1e-9)
    with pytest.raises(UserError, match="orthonormal"):
        ScaleCalibration(pixel_size_m=1e-4, x_axis=(1, 0, 0), y_axis=(1, 0, 0))


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_store_and_reload_every_kind(tmp_path, suffix):
    cals = [ScaleCalibration(pixel_size_m=4.7e-5, origin_px=(256.0, 10.0), y_axis=(0.0, -1.0, 0.0)),
            HomographyCalibration(homography=np.array([[1e4, 50.0, 20.0], [-30.0, 1e4, 5.0],
                                                       [0.1, 0.2, 1.0]])),
            CameraModel(camera_matrix=K_TRUE, dist_coeffs=DIST_TRUE, rotation=_rotation(0.1, 0.2, 0.3),
                        translation=np.array([0.01, 0.02, 0.3]), image_size=SIZE)]
    assert sorted(CALIBRATIONS) == ["homography", "pinhole", "scale"]
    probe = np.array([[100.0, 50.0], [400.0, 300.0]])
    for cal in cals:
        path = save_calibration(cal, tmp_path / f"{cal.kind}{suffix}")
        again = load_calibration(path)
        assert type(again) is type(cal)
        np.testing.assert_allclose(again.pixels_to_plane(probe), cal.pixels_to_plane(probe),
                                   rtol=1e-12, atol=1e-15)


def test_bad_calibration_files_name_the_key(tmp_path):
    bad = tmp_path / "c.toml"
    bad.write_text('kind = "scale"\npixel_size_m = 1e-4\nzoom = 2\n')
    with pytest.raises(UserError, match="zoom"):
        load_calibration(bad)
    bad.write_text('kind = "fisheye"\n')
    with pytest.raises(UserError, match="kind"):
        load_calibration(bad)
    bad.write_text('kind = "pinhole"\ncamera_matrix = [[1, 0], [0, 1]]\n')
    with pytest.raises(UserError, match="camera_matrix"):
        load_calibration(bad)


def test_look_at_camera():
    cam = CameraModel.look_at(eye_m=(0.0, -0.5, 0.1), target_m=(0.0, 0.0, 0.1), focal_px=1000.0,
                              image_size=(641, 481))
    np.testing.assert_allclose(cam.project([[0.0, 0.0, 0.1]]), [[320.0, 240.0]], atol=1e-9)
    # looking along +y with z up: world +x is image right, world +z is image up
    right, upper = cam.project([[0.01, 0.0, 0.1], [0.0, 0.0, 0.11]])
    np.testing.assert_allclose(right, [320.0 + 1000.0 * 0.01 / 0.5, 240.0], atol=1e-9)
    np.testing.assert_allclose(upper, [320.0, 240.0 - 1000.0 * 0.01 / 0.5], atol=1e-9)
    np.testing.assert_allclose(cam.centre_m, [0.0, -0.5, 0.1], atol=1e-15)
    with pytest.raises(UserError, match="parallel"):
        CameraModel.look_at(eye_m=(0, 0, 1), target_m=(0, 0, 0), focal_px=800.0, image_size=(64, 64))
