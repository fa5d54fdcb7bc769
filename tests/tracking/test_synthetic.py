"""Synthetic footage: exact coverage, PSF/blur conservation, noise model, quantisation,
determinism, the handover scene's truth, simulation folders and the writer."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from filwind import UserError
from filwind._io import write_json, write_table
from tracking import open_footage
from tracking.calibration import ScaleCalibration, save_calibration
from tracking.schema import CENTRELINE, EVENTS, FRAMES, VANES
from tracking.synthetic import (
    Noise, Optics, Photometry, Renderer, SceneGeometry, SimulationScene, line_coverage,
    noise_std, parametric_scene, parse_scene, pixel_cdf, polygon_coverage, renderer_for,
    synthesize,
)


def _brute_cdf(s, nx, ny, n=600):
    u = (np.arange(n) + 0.5) / n - 0.5
    ux, uy = np.meshgrid(u, u)
    return np.mean(nx * ux + ny * uy <= s)


def test_pixel_cdf_matches_brute_force_area():
    rng = np.random.default_rng(1)
    for _ in range(30):
        a = rng.uniform(0, 2 * np.pi)
        s = rng.uniform(-0.8, 0.8)
        exact = pixel_cdf(np.array(s), np.array(np.cos(a)), np.array(np.sin(a)))
        assert exact == pytest.approx(_brute_cdf(s, np.cos(a), np.sin(a)), abs=3e-3)  # 600^2 grid
    # axis-aligned and beyond the support
    assert pixel_cdf(np.array(0.25), np.array(1.0), np.array(0.0)) == pytest.approx(0.75)
    assert pixel_cdf(np.array(-0.8), np.array(0.6), np.array(0.8)) == 0.0
    assert pixel_cdf(np.array(0.8), np.array(0.6), np.array(0.8)) == 1.0


@pytest.mark.parametrize("angle", [0.0, 0.13, 0.61, np.pi / 4, 1.1])
def test_line_coverage_integrates_to_the_width(angle):
    rng = np.random.default_rng(int(angle * 100))
    width = rng.uniform(1.5, 5.0)
    d = np.array([np.sin(angle), np.cos(angle)])
    c = np.array([40.0, 40.0]) + rng.uniform(-0.5, 0.5, 2)
    idx, cov = line_coverage(np.array([c - 80 * d, c + 80 * d]), width, (80, 80))
    img = np.zeros(80 * 80)
    img[idx] = cov
    img = img.reshape(80, 80)
    # integral across the line along each row = width / cos(angle), to 1e-3, on the rows
    # where the line stays at least 6 px inside the image
    ys = np.arange(80)
    keep = np.abs(c[0] + (ys - c[1]) * np.tan(angle) - 40.0) < 34.0
    rows = img[keep].sum(axis=1) * np.cos(angle)
    np.testing.assert_allclose(rows, width, atol=1e-3)


def test_curved_line_area_equals_width_times_length():
    r, w, phi = 30.0, 3.0, 1.5 * np.pi
    a = np.linspace(0, phi, 2001)
    arc = np.column_stack([50 + r * np.cos(a), 50 + r * np.sin(a)])
    idx, cov = line_coverage(arc, w, (100, 100))
    # annular sector with radial (flat) end caps: phi/2 ((r + w/2)^2 - (r - w/2)^2) = phi r w
    assert cov.sum() == pytest.approx(phi * r * w, rel=1e-3)
    assert cov.max() <= 1.0 and cov.min() >= 0.0


def test_polygon_coverage_area():
    rng = np.random.default_rng(4)
    for _ in range(5):
        ang = rng.uniform(0, np.pi)
        rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        rect = np.array([[-20.0, -6.0], [20.0, -6.0], [20.0, 6.0], [-20.0, 6.0]]) @ rot.T + 32.3
        (y0, x0), patch = polygon_coverage(rect, (64, 64))
        assert patch.sum() == pytest.approx(40 * 12, rel=1e-3)
        (_, _), patch2 = polygon_coverage(rect[::-1], (64, 64))  # either orientation
        assert patch2.sum() == pytest.approx(patch.sum(), rel=1e-9)


def _vertical_line(x0, v=0.0):
    return lambda t: SceneGeometry(filaments=(np.array([[x0 + v * t, -10.0], [x0 + v * t, 74.0]]),))


def test_psf_and_motion_blur_conserve_intensity_and_report_mid_exposure():
    ph = Photometry(background_dn=100.0, contrast_dn=500.0)
    sharp = Renderer((64, 64), width_px=3.0, optics=Optics(psf_sigma_px=0.0), photometry=ph)
    blurred = Renderer((64, 64), width_px=3.0, photometry=ph,
                       optics=Optics(psf_sigma_px=1.2, exposure_s=2e-4, subsamples=16))
    v = 20000.0  # 4 px over the exposure
    a = sharp.clean(_vertical_line(31.2), 0.0) - 100.0
    b = blurred.clean(_vertical_line(31.2, v), 0.0) - 100.0
    assert a[20:44].sum() == pytest.approx(3.0 * 500.0 * 24, rel=1e-5)
    assert b[20:44].sum() == pytest.approx(a[20:44].sum(), rel=1e-5)
    cols = np.arange(64)
    centroid = (b[20:44] * cols).sum() / b[20:44].sum()
    assert centroid == pytest.approx(31.2, abs=1e-3)  # mid-exposure position


@pytest.mark.parametrize("shot", ["normal", "poisson"])
def test_noise_statistics_match_the_model(shot):
    ph = Photometry(background_dn=900.0, contrast_dn=100.0)
    noise = Noise(gain_e_per_dn=2.0, read_noise_dn=8.0, shot=shot)
    r = Renderer((256, 256), width_px=3.0, photometry=ph, noise=noise, bit_depth=16)
    img = r.render(lambda t: SceneGeometry(), 0.0, rng=np.random.default_rng(5)).astype(float)
    sigma = math.sqrt(900.0 / 2.0 + 64.0)
    assert float(noise_std(900.0, noise)) == pytest.approx(sigma)
    n = img.size
    # rounding adds 1/12 DN^2; mean within 4 standard errors, std within 2 %
    assert abs(img.mean() - 900.0) < 4 * sigma / math.sqrt(n)
    assert img.std() == pytest.approx(math.sqrt(sigma**2 + 1 / 12), rel=0.02)


def test_snr_definition():
    ph = Photometry(background_dn=400.0, contrast_dn=1200.0)
    noise = Noise.for_snr(10.0, photometry=ph, gain_e_per_dn=4.0)
    assert ph.contrast_dn / float(noise_std(ph.background_dn, noise)) == pytest.approx(10.0)
    with pytest.raises(UserError, match="shot noise alone"):
        Noise.for_snr(1000.0, photometry=ph, gain_e_per_dn=0.01)


def test_bit_depth_clipping_and_types():
    bright = Photometry(background_dn=250.0, contrast_dn=5000.0)
    r8 = Renderer((32, 32), width_px=4.0, photometry=bright, bit_depth=8)
    img = r8.render(_vertical_line(16.0), 0.0, rng=np.random.default_rng(0))
    assert img.dtype == np.uint8 and img.max() == 255 and img[:, 0].min() == 250
    r12 = Renderer((32, 32), width_px=4.0, photometry=bright, bit_depth=12)
    img = r12.render(_vertical_line(16.0), 0.0, rng=np.random.default_rng(0))
    assert img.dtype == np.uint16 and img.max() == 4095
    dark = Photometry(background_dn=100.0, contrast_dn=400.0, polarity="dark")
    img = Renderer((32, 32), width_px=4.0, photometry=dark, bit_depth=12).render(
        _vertical_line(16.0), 0.0, rng=np.random.default_rng(0))
    assert img.min() == 0 and img[:, 0].max() == 100


def test_gradient_and_vignetting_background():
    ph = Photometry(background_dn=1000.0, gradient_dn_per_px=(2.0, -1.0), vignetting=0.2)
    r = Renderer((33, 41), width_px=3.0, photometry=ph)
    bg = r.clean(lambda t: SceneGeometry(), 0.0)
    assert bg[16, 20] == pytest.approx(1000.0)                   # centre: level, no fall-off
    assert bg[16, 30] == pytest.approx((1000.0 + 20.0) * (1 - 0.2 * 100 / (20**2 + 16**2)), rel=1e-6)
    assert bg[0, 0] == pytest.approx((1000.0 - 40.0 + 16.0) * 0.8, rel=1e-6)


def test_seeded_determinism():
    cfg = parse_scene({"camera": {"width_px": 96, "height_px": 96}, "noise": {"snr": 10.0}})
    scene = parametric_scene(cfg)
    r, _ = renderer_for(cfg)
    a = r.render(scene.geometry, 0.0, rng=np.random.default_rng(3))
    b = r.render(scene.geometry, 0.0, rng=np.random.default_rng(3))
    c = r.render(scene.geometry, 0.0, rng=np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)


def test_handover_truth_is_exact():
    cfg = parse_scene({"traverse": {"release_s": 1e-3, "no_contact_s": 2.1e-4}})
    s = parametric_scene(cfg)
    kinds = [(e["vane"], e["kind"], e["t_s"]) for e in s.events()]
    assert kinds[0] == (0, "contact_end", 1e-3)
    assert kinds[1][:2] == (1, "contact_start") and kinds[1][2] == pytest.approx(1.21e-3, abs=1e-15)
    for t in np.linspace(-2e-3, 4e-3, 241):
        rows = s.vane_truth(float(t))
        touching = s.in_contact(float(t))
        for row, on in zip(rows, touching):
            assert row["contact"] == on
            if on:
                assert row["gap_px"] == 0.0
                # the rail point sits w/2 ahead of the leading edge line
                vane = s.vanes[row["vane"]]
                hub, tip = vane.leading_edge(float(vane.theta(t)))
                e = (tip - hub) / np.hypot(*(tip - hub))
                q = np.array([s.rail_x(float(t)), s.rail_y]) - hub
                assert abs(abs(q[0] * e[1] - q[1] * e[0]) - 1.5) < 1e-7
            else:
                assert row["gap_px"] > 0.0
    # the filament is unguided for exactly no_contact_s
    mid = s.vane_truth(1.1e-3)
    assert not any(r["contact"] for r in mid)


def test_rendered_centreline_sits_on_the_truth():
    cfg = parse_scene({"camera": {"width_px": 128, "height_px": 128, "exposure_s": 0.0,
                                  "subsamples": 1},
                       "filament": {"guide_px": [40.0, -300.0], "rail_y_px": 100.0,
                                    "bottom_y_px": 400.0},
                       "traverse": {"profile": "triangular", "reverse_x_px": 70.0}})
    scene = parametric_scene(cfg)
    r, _ = renderer_for(cfg)
    img = r.clean(scene.geometry, 1e-3) - r.background
    line = scene.centreline(1e-3)
    cols = np.arange(128)
    for y in (10, 30, 50, 70):  # straight upper leg, away from the apex
        prof = img[y]
        x_img = (prof * cols).sum() / prof.sum()
        x_true = np.interp(y, line[:, 1], line[:, 0])
        assert x_img == pytest.approx(x_true, abs=0.01)


def test_scene_file_errors_name_the_key():
    with pytest.raises(UserError, match="camera.fps: unknown key"):
        parse_scene({"camera": {"fps": 4000}})
    with pytest.raises(UserError, match="snr or read_noise_dn"):
        parse_scene({"noise": {"snr": 5.0, "read_noise_dn": 3.0}})
    with pytest.raises(UserError, match="traverse.profile"):
        parse_scene({"traverse": {"profile": "zigzag"}})
    with pytest.raises(UserError, match="filament.rail_y_px"):
        parametric_scene(parse_scene({"filament": {"rail_y_px": 800.0}}))
    # a square-ended vane A sweeps its tip through the reversing filament
    with pytest.raises(UserError, match="vane A overlaps the filament"):
        parametric_scene(parse_scene({"vane": [{"pivot_px": [140.0, 800.0], "omega_rad_s": 49.6,
                                                "tip_bevel_px": 0.0},
                                               {"pivot_px": [240.0, 800.0], "omega_rad_s": -49.6}]}))
    with pytest.raises(UserError, match="vane A does not reach"):
        parametric_scene(parse_scene({"camera": {"t0_s": -0.02}}))


def test_write_synthetic_outputs_schema_tables_and_readable_footage(tmp_path):
    data = {"camera": {"width_px": 160, "height_px": 160, "n_frames": 6, "t0_s": -5e-4},
            "filament": {"guide_px": [80.0, -300.0], "rail_y_px": 80.0},
            "traverse": {"profile": "smooth", "reverse_x_px": 120.0},
            "noise": {"snr": 20.0, "seed": 2}}
    cfg = parse_scene(data)
    res = synthesize(cfg, tmp_path)
    assert res.status == "ok" and res.n_frames == 6
    truth = {k: pd.read_parquet(tmp_path / "truth" / f"{k}.parquet") for k in
             ("centreline", "vanes", "frames", "events")}
    for name, cols in (("centreline", CENTRELINE), ("vanes", VANES), ("frames", FRAMES),
                       ("events", EVENTS)):
        assert tuple(truth[name].columns) == cols
    cl = truth["centreline"]
    assert cl["frame"].dtype == np.int64 and len(cl) == res.n_centreline_points
    np.testing.assert_allclose(np.diff(cl[cl.frame == 0]["s_px"]), 1.0, atol=1e-9)
    np.testing.assert_allclose(cl["x_m"], cl["x_px"] * 1e-4, rtol=1e-12)
    assert len(truth["vanes"]) == 0 and len(truth["events"]) == 0  # prescribed profile: no vanes
    seq = open_footage(res.footage)
    assert seq.fps_hz == 4000.0 and seq.t0_s == -5e-4 and seq.bit_depth == 12
    np.testing.assert_allclose(seq.times_s, truth["frames"]["t_s"], atol=1e-15)
    summary = json.loads((tmp_path / "truth" / "summary.json").read_text())
    assert summary["render"]["noise"]["snr"] == pytest.approx(20.0)
    # a second run replaces the footage folder atomically; frame k depends only on (seed, k)
    res2 = synthesize(cfg, tmp_path)
    np.testing.assert_array_equal(open_footage(res2.footage)[3].image, seq[3].image)
    fewer = parse_scene({**data, "camera": {**data["camera"], "n_frames": 4}})
    res3 = synthesize(fewer, tmp_path / "fewer")
    np.testing.assert_array_equal(open_footage(res3.footage)[3].image, seq[3].image)


def test_hxlink_output_needs_whole_frame_time_origin(tmp_path):
    cfg = parse_scene({"camera": {"width_px": 64, "height_px": 64, "n_frames": 2, "t0_s": 1e-5,
                                  "bit_depth": 8},
                       "traverse": {"profile": "triangular"}, "output": {"format": "hxlink"}})
    with pytest.raises(UserError, match="whole number of frame"):
        synthesize(cfg, tmp_path)


def _sim_folder(path, *, with_vanes=True):
    """A straight filament along x through (0, 0, 0), moving in y at 1 m/s; one radial vane."""
    t = np.arange(0.0, 0.0101, 0.001)
    n_nodes, length = 6, 0.01
    rows = []
    for ti in t:
        for k in range(n_nodes):
            rows.append({"t_s": ti, "node": k + 1, "x_m": k * length, "y_m": 1.0 * ti, "z_m": 0.0,
                         "rx_x": 1.0, "rx_y": 0.0, "rx_z": 0.0})
    write_table(pd.DataFrame(rows), path / "nodes")
    summary = {"model": {"element_length_m": length}}
    if with_vanes:
        write_table(pd.DataFrame({"t_s": t, "rotor": "A", "vane": 0, "theta_rad": 0.5 + 10.0 * t,
                                  "pivot_x_m": 0.02, "pivot_y_m": 0.03, "pivot_z_m": 0.0}),
                    path / "vanes")
        summary["traverse"] = {"rotors": {"A": {"blade_outline_uw_m": [[0.0, 0.0], [0.02, 0.0]]}}}
    write_json(summary, path / "summary.json")


def test_simulation_scene_projects_hermite_centreline_and_vanes(tmp_path):
    _sim_folder(tmp_path)
    cal = ScaleCalibration(pixel_size_m=1e-4, origin_px=(10.0, 20.0))
    scene = SimulationScene(tmp_path, calibration=cal, shape=(200, 700), width_px=3.0,
                            vane_width_px=6.0, time_offset_s=0.002)
    line = scene.centreline(0.0025)  # simulation time 4.5 ms: y = 4.5 mm
    np.testing.assert_allclose(line[:, 1], 20.0 + 45.0, atol=1e-9)
    np.testing.assert_allclose([line[0, 0], line[-1, 0]], [10.0, 510.0], atol=1e-9)
    rows = scene.vane_truth(0.0025)
    assert len(rows) == 1
    phi = 0.5 + 10.0 * 0.0045
    assert rows[0]["theta_rad"] == pytest.approx(phi, abs=1e-9)  # scale camera keeps angles
    with pytest.raises(UserError, match="outside the simulated interval"):
        scene.centreline(0.009)
    _sim_folder(tmp_path, with_vanes=False)
    (tmp_path / "vanes.parquet").unlink()
    scene = SimulationScene(tmp_path, calibration=cal, shape=(200, 700), width_px=3.0,
                            vane_width_px=6.0)
    assert scene.vane_truth(0.001) == [] and scene.geometry(0.001).vanes == ()


def test_simulation_scene_file_end_to_end(tmp_path):
    sim = tmp_path / "sim"
    sim.mkdir()
    _sim_folder(sim)
    save_calibration(ScaleCalibration(pixel_size_m=1e-4, origin_px=(10.0, 20.0)), tmp_path / "cam.toml")
    cfg = parse_scene({"camera": {"width_px": 120, "height_px": 120, "n_frames": 4, "t0_s": 0.0},
                       "simulation": {"folder": "sim", "calibration": "cam.toml",
                                      "time_offset_s": 0.001}}, file=tmp_path / "scene.toml")
    res = synthesize(cfg, tmp_path / "out")
    cl = pd.read_parquet(res.truth / "centreline.parquet")
    # frame k at t = k/4000 shows simulation time t + 1 ms: y = 20 + (t + 0.001) * 1e4 px
    for k, g in cl.groupby("frame"):
        np.testing.assert_allclose(g["y_px"], 20.0 + (k / 4000 + 0.001) * 1e4, atol=1e-9)
    assert open_footage(res.footage).calibration.pixel_size_m == 1e-4


def test_simulation_centreline_is_the_ancf_hermite_curve(tmp_path):
    """Nodes on a circle with unit tangent slopes: the cubic Hermite of 11.25 deg elements
    stays on the circle to 3.9e-6 R (computed for one element); slopes not scaled by the
    element length would leave it by far more than 1e-5 R."""
    radius, n_el = 0.02, 8
    dphi = (np.pi / 2) / n_el
    phi = np.arange(n_el + 1) * dphi
    rows = [{"t_s": ts, "node": k + 1, "x_m": radius * np.cos(p), "y_m": radius * np.sin(p),
             "z_m": 0.0, "rx_x": -np.sin(p), "rx_y": np.cos(p), "rx_z": 0.0}
            for ts in (0.0, 1.0) for k, p in enumerate(phi)]
    write_table(pd.DataFrame(rows), tmp_path / "nodes")
    write_json({"model": {"element_length_m": radius * dphi}}, tmp_path / "summary.json")
    cal = ScaleCalibration(pixel_size_m=1e-5)
    scene = SimulationScene(tmp_path, calibration=cal, shape=(2000, 2000), width_px=3.0,
                            vane_width_px=5.0)
    world = scene.centreline_m(0.5)
    r = np.hypot(world[:, 0], world[:, 1])
    assert np.abs(r - radius).max() < 1e-5 * radius
    np.testing.assert_allclose(scene.centreline(0.5)[0], [radius / 1e-5, 0.0], atol=1e-9)


def test_cli_synth(tmp_path, capsys):
    from filwind.cli import main

    assert main(["synth", "--example"]) == 0
    example = tmp_path / "scene.toml"
    example.write_text(capsys.readouterr().out)
    text = example.read_text().replace("width_px = 512", "width_px = 96", 1)
    example.write_text(text.replace("height_px = 512", "height_px = 96", 1))
    assert main(["synth", str(example), "--out", str(tmp_path / "o"), "--frames", "3",
                 "--format", "png", "--seed", "5"]) == 0
    assert "rendered 3 frames" in capsys.readouterr().out
    seq = open_footage(tmp_path / "o" / "footage")
    assert len(seq) == 3 and seq.dtype == np.uint16
    bad = tmp_path / "bad.toml"
    bad.write_text("[camera]\nfps = 4000\n")
    assert main(["synth", str(bad), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "camera.fps: unknown key" in err


def test_polyline_distance_is_exact():
    from scipy.spatial import cKDTree

    from tracking.synthetic import _polyline_distance, _resample

    rng = np.random.default_rng(12)
    for _ in range(40):
        a = rng.uniform(0, 50, (int(rng.integers(2, 5)), 2))
        b = np.cumsum(rng.normal(0, 3, (int(rng.integers(2, 30)), 2)), axis=0) + 25
        d, p = _polyline_distance(a, b)
        dense, _ = cKDTree(_resample(b, 0.01)).query(_resample(a, 0.01))
        # brute force on 0.01 px samples: within 0.01 px; 0 exactly when they cross
        assert d == pytest.approx(dense.min(), abs=0.01) or (d == 0.0 and dense.min() < 0.01)
        # the returned point lies on a and at the distance d from b
        assert cKDTree(_resample(b, 0.01)).query(p)[0] == pytest.approx(d, abs=0.01)


def test_simulation_window_is_checked_before_rendering(tmp_path):
    sim = tmp_path / "sim"
    sim.mkdir()
    _sim_folder(sim)
    save_calibration(ScaleCalibration(pixel_size_m=1e-4), tmp_path / "cam.toml")
    cfg = parse_scene({"camera": {"width_px": 64, "height_px": 64, "n_frames": 50, "t0_s": 0.0},
                       "simulation": {"folder": "sim", "calibration": "cam.toml"}},
                      file=tmp_path / "scene.toml")
    # 50 frames at 4 kHz need 12.3 ms (+ half an exposure) of the 10 ms simulated
    with pytest.raises(UserError, match="outside the simulated interval"):
        synthesize(cfg, tmp_path / "out")
    assert not (tmp_path / "out" / "footage").exists()
    assert not list((tmp_path / "out" / "truth").glob("*"))


class _Interrupting:
    """A scene that is interrupted (Ctrl-C) once its frames pass `t_stop`."""

    def __init__(self, scene, t_stop):
        self.scene, self.t_stop = scene, t_stop

    def geometry(self, t):
        if t >= self.t_stop:
            raise KeyboardInterrupt
        return self.scene.geometry(t)

    def __getattr__(self, name):
        return getattr(self.scene, name)


def test_interrupted_render_resumes_to_the_same_result(tmp_path):
    from tracking.synthetic import write_synthetic

    cfg = parse_scene({"camera": {"width_px": 96, "height_px": 96, "t0_s": 0.0},
                       "filament": {"guide_px": [48.0, -300.0], "rail_y_px": 50.0},
                       "traverse": {"profile": "smooth", "reverse_x_px": 70.0},
                       "noise": {"snr": 10.0}})
    scene = parametric_scene(cfg)
    renderer, _ = renderer_for(cfg)
    opts = dict(n_frames=10, fps_hz=4000.0, t0_s=0.0, chunk_frames=3)
    with pytest.raises(KeyboardInterrupt):
        write_synthetic(_Interrupting(scene, 6.5 / 4000), renderer, tmp_path / "run", fmt="tiff",
                        rng=np.random.default_rng(7), **opts)
    assert not (tmp_path / "run" / "footage").exists()      # nothing final yet
    resumed = write_synthetic(scene, renderer, tmp_path / "run", rng=np.random.default_rng(7), **opts)
    assert resumed.resumed_from == 6                          # two chunks of 3 were complete
    fresh = write_synthetic(scene, renderer, tmp_path / "fresh", rng=np.random.default_rng(7), **opts)
    assert fresh.resumed_from == 0
    a, b = open_footage(resumed.footage), open_footage(fresh.footage)
    for k in range(10):
        np.testing.assert_array_equal(a[k].image, b[k].image)
    for name in ("centreline", "vanes", "frames"):
        pd.testing.assert_frame_equal(pd.read_parquet(resumed.truth / f"{name}.parquet"),
                                      pd.read_parquet(fresh.truth / f"{name}.parquet"))
    assert not (tmp_path / "run" / ".footage.partial").exists()
    assert not (tmp_path / "run" / "truth" / ".partial").exists()
    # another seed does not resume a stale partial run
    with pytest.raises(KeyboardInterrupt):
        write_synthetic(_Interrupting(scene, 6.5 / 4000), renderer, tmp_path / "run2",
                        rng=np.random.default_rng(1), **opts)
    other = write_synthetic(scene, renderer, tmp_path / "run2", rng=np.random.default_rng(2), **opts)
    assert other.resumed_from == 0
