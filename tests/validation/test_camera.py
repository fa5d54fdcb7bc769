"""Camera applied to the simulation: fiducial similarity, exposure, detection threshold."""

import math

import numpy as np
import pytest

from filwind import UserError
from validation._camera import (exposed_signal, fit_similarity, frames_in_intervals, load_camera,
                                project, umeyama, visible_intervals)


def test_umeyama_reference_case():
    # validation.md 5.5: rotation 12 deg, scale 1.3, translation (2, -1), noise 1e-4
    rng = np.random.default_rng(11)
    x = rng.uniform(-1, 1, (200, 2))
    a = math.radians(12)
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    y = 1.3 * x @ R.T + np.array([2.0, -1.0]) + 1e-4 * rng.standard_normal(x.shape)
    s, Rf, t = umeyama(x, y)
    assert s == pytest.approx(1.3, abs=1e-4)
    assert math.degrees(math.atan2(Rf[1, 0], Rf[0, 0])) == pytest.approx(12.0, abs=1e-2)
    assert np.allclose(t, [2.0, -1.0], atol=1e-4)


def truth_camera():
    # 90 mm field on ~1280 px: 14222 px/m, image y down (mirrored), rotated 3 deg
    return 14222.0, math.radians(3.0), np.array([640.0, 512.0])


def render(world, s, ang, t):
    R = np.array([[math.cos(ang), -math.sin(ang)], [math.sin(ang), math.cos(ang)]])
    return s * world @ np.diag([1.0, -1.0]) @ R.T + t


def test_similarity_fit_uncertainty_covers_the_truth():
    s0, a0, t0 = truth_camera()
    rng = np.random.default_rng(12)
    world = rng.uniform(-0.04, 0.04, (6, 3))
    z_scores = []
    for trial in range(200):
        px = render(world[:, [0, 1]], s0, a0, t0) + 0.3 * rng.standard_normal((6, 2))
        cam = fit_similarity(world, px)
        assert cam.mirrored
        est = np.array([cam.scale_px_m, cam.angle_rad, *cam.translation_px])
        sd = np.sqrt(np.diag(np.asarray(cam.cov)))
        z_scores.append((est - np.array([s0, a0, *t0])) / sd)
    z = np.array(z_scores)
    # residual-estimated sigma with 8 dof: t-distributed, SD sqrt(8/6) = 1.15
    assert np.all(np.abs(z.mean(0)) < 0.25)
    assert np.all((z.std(0) > 0.85) & (z.std(0) < 1.45))


def test_similarity_round_trip_and_point_uncertainty():
    s0, a0, t0 = truth_camera()
    world = np.array([[-0.04, -0.03, 0.0], [0.04, -0.03, 0.0], [0.04, 0.03, 0.0],
                      [-0.04, 0.03, 0.0]])
    cam = fit_similarity(world, render(world[:, :2], s0, a0, t0), u_px=0.2)
    pts = np.array([[0.01, 0.02, 0.5], [-0.03, 0.0, 0.0]])
    px = project(cam, pts)
    assert np.allclose(px, render(pts[:, :2], s0, a0, t0), atol=1e-6)
    assert np.allclose(cam.pixels_to_world(px), pts[:, :2], atol=1e-12)
    u = cam.pixel_uncertainty(pts)
    # 4 fiducials with 0.2 px each: the mapped centre is known to ~0.2/sqrt(4)
    assert np.all(u > 0.05) and np.all(u < 0.3)
    assert cam.metres_per_pixel == pytest.approx(1 / s0, rel=1e-9)


def test_load_camera_and_bad_fiducials(tmp_path):
    s0, a0, t0 = truth_camera()
    world = [[-0.04, -0.03, 0.0], [0.04, -0.03, 0.0], [0.0, 0.03, 0.0]]
    px = render(np.array(world)[:, :2], s0, a0, t0).tolist()
    f = tmp_path / "camera.toml"
    f.write_text(f"[fiducials]\nworld_m = {world}\nimage_px = {px}\n")
    cam = load_camera(f)
    assert cam.scale_px_m == pytest.approx(s0, rel=1e-9) and cam.n_fiducials == 3
    f.write_text(f"[fiducials]\nworld_m = {world[:2]}\nimage_px = {px[:2]}\n")
    with pytest.raises(UserError, match="fiducials"):
        load_camera(f)
    f.write_text(f"[fiducials]\nworld_m = {world}\nimage_px = {px}\npixel = 1\n")
    with pytest.raises(UserError, match="fiducials.pixel"):
        load_camera(f)
    f.write_text(f"[fiducials]\nworld_m = {world}\n")
    with pytest.raises(UserError, match=r"camera.toml: fiducials.image_px"):
        load_camera(f)


def test_exposure_box_filter_is_exact_for_polynomials():
    t = np.linspace(0, 0.01, 2001)
    e = 2e-4
    te = np.array([0.002, 0.005, 0.008])
    assert np.allclose(exposed_signal(t, 3 * t + 1, te, exposure_s=e), 3 * te + 1, rtol=0, atol=1e-12)
    # mean of t^2 over [t - e/2, t + e/2] is t^2 + e^2/12
    assert np.allclose(exposed_signal(t, t ** 2, te, exposure_s=e), te ** 2 + e ** 2 / 12,
                       rtol=0, atol=1e-15)
    assert np.isnan(exposed_signal(t, t, np.array([0.00005]), exposure_s=e)[0])


@pytest.mark.parametrize("exposure", [0.0, 50e-6, 150e-6])
def test_visible_interval_of_a_parabolic_clearance(exposure):
    # clearance c(t) = A - k (t - t0)^2: exposure-averaged it exceeds thr for
    # |t - t0| < sqrt((A - thr)/k - e^2/12)
    A, k, t0, thr = 1.0e-3, 1.0e-3 / (0.15e-3) ** 2, 0.004, 0.2e-3
    t = np.linspace(0, 0.008, 8001)
    iv = visible_intervals(t, A - k * (t - t0) ** 2, exposure_s=exposure, threshold=thr)
    half = math.sqrt((A - thr) / k - exposure ** 2 / 12)
    assert iv.shape == (1, 2)
    assert iv[0] == pytest.approx([t0 - half, t0 + half], abs=1e-9)
    frames = np.arange(0, 0.008, 2.5e-4) + 1e-5
    assert frames_in_intervals(frames, iv)[0] == np.count_nonzero(
        (frames >= iv[0, 0]) & (frames <= iv[0, 1]))


def test_tracking_calibration_as_camera(tmp_path):
    from tracking.calibration import ScaleCalibration, save_calibration

    from validation._camera import image_scale

    cal = ScaleCalibration.from_mm_per_px(0.07, origin_px=(10.0, 20.0))
    path = save_calibration(cal, tmp_path / "cal.toml")
    cam = load_camera(path)
    xyz = np.array([[0.01, 0.02, 0.0], [0.03, -0.01, 0.0]])
    assert np.allclose(project(cam, xyz), cal.project(xyz))
    assert image_scale(cam, xyz[0]) == pytest.approx(0.07e-3, rel=1e-9)
    # two image points 7 mm apart in the plane are 100 px apart
    assert np.linalg.norm(np.diff(project(cam, np.array([[0, 0, 0], [0.007, 0, 0]])), axis=0)) \
        == pytest.approx(100.0)
