"""validate(), the report and `filwind validate` on synthetic folders with known truth."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.signal import butter, sosfiltfilt

from filwind import UserError
from filwind._io import write_json, write_table
from filwind.cli import main
from validation._camera import fit_similarity
from validation._validate import station_positions, validate

FPS = 4000.0
T_F = 1 / FPS
L = 0.1                      # filament span [m]
N_NODES = 11
PERIOD = 5.3137e-3           # handover period, incommensurate with the frame period


def smooth(seed, t, fc):
    rng = np.random.default_rng(seed)
    sos = butter(4, fc * 2 * (t[1] - t[0]), output="sos")
    x = sosfiltfilt(sos, rng.standard_normal(t.size))
    return x / x.std()


def shape(t, seed=1):
    """Smooth random amplitudes f(t), g(t) [m] of y = f x/L + g sin(pi x/L)."""
    return 4e-3 * smooth(seed, t, 300.0), 1e-3 * smooth(seed + 1, t, 300.0)


def filament(t):
    """Node positions (nt, n, 3) and slopes r' of the filament y(x, t)."""
    f, g = shape(t)
    x = np.linspace(0, L, N_NODES)
    y = f[:, None] * x / L + g[:, None] * np.sin(np.pi * x / L)
    dy = f[:, None] / L + g[:, None] * np.pi / L * np.cos(np.pi * x / L)
    r = np.stack([np.broadcast_to(x, y.shape), y, np.zeros_like(y)], -1)
    rx = np.stack([np.ones_like(y), dy, np.zeros_like(y)], -1)
    return r, rx


def clearance(t, gap_s, start=1.0e-3):
    """Signed gaps [m] of vanes A and B: a handover every PERIOD (A releases in even
    periods); the releasing vane recedes and the engaging one approaches at 4 m/s,
    so the gap without contact lasts `gap_s`; linear through every zero."""
    k = np.floor((t - start) / PERIOD)
    phi = t - start - k * PERIOD
    g_rel = np.minimum(4.0 * phi, 2e-3)
    g_eng = np.maximum.reduce([4.0 * (gap_s - phi), 4.0 * (phi - PERIOD), np.full_like(phi, -1e-4)])
    even = k % 2 == 0
    return np.where(even, g_rel, g_eng), np.where(even, g_eng, g_rel)


def tension(t, s_m):
    """Simulated tension [N]: a 400 Hz fluctuation whose phase runs along the span."""
    return 0.3 + 0.05 * np.sin(2 * np.pi * 400 * t - 20 * s_m)


def vane_angles(t):
    """Rotor angles [rad] of the single vane of rotors A (clockwise) and B."""
    return 0.3 - 50.0 * t, 2.0 + 50.0 * t


CAMERA = fit_similarity(np.array([[0.0, -0.02, 0], [0.1, -0.02, 0], [0.1, 0.02, 0], [0.0, 0.02, 0]]),
                        np.array([[40.0, 500.0], [1040.0, 500.0], [1040.0, 100.0], [40.0, 100.0]]),
                        u_px=0.1)


def make_sim(path, *, gap_s=210e-6, t_end=0.06, dt=10e-6):
    t = np.arange(0, t_end + dt / 2, dt)
    r, rx = filament(t)
    nodes = pd.DataFrame({"t_s": np.repeat(t, N_NODES), "node": np.tile(np.arange(1, N_NODES + 1), t.size),
                          "x_m": r[..., 0].ravel(), "y_m": r[..., 1].ravel(), "z_m": r[..., 2].ravel(),
                          "rx_x": rx[..., 0].ravel(), "rx_y": rx[..., 1].ravel(), "rx_z": rx[..., 2].ravel()})
    ga, gb = clearance(t, gap_s)
    rows = [pd.DataFrame({"t_s": t, "body": name, "normal_N": 1e4 * np.maximum(-g, 0), "friction_N": 0.0,
                          "gap_m": g, "s_m": 0.05}) for name, g in (("vane_A", ga), ("vane_B", gb))]
    write_table(nodes, path / "nodes")
    write_table(pd.concat(rows, ignore_index=True), path / "contacts")
    write_table(pd.concat([pd.DataFrame({"t_s": t, "element": k + 1, "s_m": sk,
                                         "tension_N": tension(t, sk)})
                           for k, sk in enumerate((0.005, 0.05, 0.095))], ignore_index=True),
                path / "tension")
    pa, pb = vane_angles(t)
    write_table(pd.concat([pd.DataFrame({"t_s": t, "rotor": rotor, "vane": 1, "theta_rad": phi,
                                         "pivot_x_m": px_, "pivot_y_m": 0.03, "pivot_z_m": 0.0})
                           for rotor, phi, px_ in (("A", pa, 0.04), ("B", pb, 0.06))], ignore_index=True),
                path / "vanes")
    write_json({"status": "finished", "model": {"element_length_m": L / (N_NODES - 1)}}, path / "summary.json")
    return path


def make_track(path, *, offset_s, gap_s, n_frames=200, noise_px=0.1, seed=5, t0_cam=0.0):
    """Footage of the same filament seen at t_sim = t_cam + offset, with its own handover gap."""
    rng = np.random.default_rng(seed)
    t_cam = t0_cam + np.arange(n_frames) * T_F
    t_sim = t_cam + offset_s
    # dense truth, sampled at the frame instants by exact interpolation of the same smooth signals
    t_dense = np.arange(0, 0.06 + 5e-6, 10e-6)
    f, g = shape(t_dense)
    s = np.linspace(0, L, 40)
    rows, vrows, erows = [], [], []
    for i, (tc, ts) in enumerate(zip(t_cam, t_sim)):
        y = np.interp(ts, t_dense, f) * s / L + np.interp(ts, t_dense, g) * np.sin(np.pi * s / L)
        px = CAMERA.world_to_pixels(np.column_stack([s, y, 0 * s])) + noise_px * rng.standard_normal((s.size, 2))
        rows.append(pd.DataFrame({"frame": i, "t_s": tc, "point": np.arange(s.size), "s_px": s * 1e4,
                                  "x_px": px[:, 0], "y_px": px[:, 1], "x_m": s, "y_m": y,
                                  "width_px": 2.0, "strength": 1.0}))
    ga, gb = clearance(t_sim, gap_s)
    # the camera mirrors world y (image y down) without rotation: image angle = -rotor angle
    pa, pb = vane_angles(t_sim)
    for vane, g, th in (("A", ga, -pa), ("B", gb, -pb)):
        vrows.append(pd.DataFrame({"frame": np.arange(n_frames), "t_s": t_cam, "vane": vane,
                                   "theta_rad": np.angle(np.exp(1j * th)),
                                   "x_px": 0.0, "y_px": 0.0, "gap_px": g / CAMERA.metres_per_pixel,
                                   "gap_m": g, "contact": g <= 0}))
    # fitted events: exact crossings with 3 us errors
    k = np.arange(-2, 40)
    t0 = 1.0e-3 + k * PERIOD - offset_s
    inside = (t0 > t_cam[0] + 2 * T_F) & (t0 + gap_s < t_cam[-1] - 2 * T_F)
    for kk, tr in zip(k[inside], t0[inside]):
        rel, eng = ("A", "B") if kk % 2 == 0 else ("B", "A")
        erows += [(rel, "contact_end", tr + 3e-6 * rng.standard_normal(), 3e-6),
                  (eng, "contact_start", tr + gap_s + 3e-6 * rng.standard_normal(), 3e-6)]
    write_table(pd.concat(rows, ignore_index=True), path / "centreline")
    write_table(pd.concat(vrows, ignore_index=True), path / "vanes")
    write_table(pd.DataFrame({"frame": np.arange(n_frames), "t_s": t_cam, "status": "ok", "n_points": 40}),
                path / "frames")
    write_table(pd.DataFrame(erows, columns=["vane", "kind", "t_s", "t_err_s"]), path / "events")
    write_json({"fps_hz": FPS, "exposure_s": 0.0}, path / "summary.json")
    return path


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("val")
    sim = make_sim(root / "sim")
    track = make_track(root / "track", offset_s=2.3456e-3, gap_s=240e-6)
    return sim, track


def test_station_positions_of_a_straight_line():
    line = np.array([[0.0, 1.0], [10.0, 6.0]])
    w = station_positions([line, line[::-1], np.array([[0.0, 0.0], [1.0, 0.0]])], [2.0, 8.0], axis=0)
    assert np.allclose(w[:2], [[2.0, 5.0], [2.0, 5.0]])
    assert np.isnan(w[2]).all()


def test_validate_recovers_offset_positions_and_gap(folders):
    sim, track = folders
    # handovers recur every 5.31 ms: event matching is ambiguous beyond half of that
    wide = validate(sim, track, camera=CAMERA, max_lag_s=4e-3)
    assert next(x for x in wide.alignments if x.method == "events").status == "ambiguous"
    v = validate(sim, track, camera=CAMERA, max_lag_s=2.5e-3)
    assert v, v.message
    a = v.alignment
    assert abs(a.offset_s - 2.3456e-3) < max(4 * a.u_offset_s, 0.2e-6)
    ev = next(x for x in v.alignments if x.method == "events")
    # event alignment uses engagement instants: its own gap differs by 30 us
    assert abs(ev.offset_s - (2.3456e-3 - 30e-6)) < 4 * ev.u_offset_s + 1e-7
    st = [c for c in v.comparisons if c.name.startswith("station")]
    assert len(st) == 3
    for c in st:
        rms = np.sqrt(np.nanmean(c.error ** 2))
        # tracked noise 0.1 px per point, interpolated between points
        assert rms < 0.2, (c.name, rms)
        assert c.scores is not None and c.scores.values["nrmse"]["nrmse"] < 0.01
    vanes = {c.name: c for c in v.comparisons if c.name.startswith("vane_")}
    assert set(vanes) == {"vane_A", "vane_B"}
    assert "simulated vane A1" in vanes["vane_A"].message
    for c in vanes.values():
        # offset error ~0.2 us at 50 rad/s: 1e-5 rad
        assert np.sqrt(np.mean(c.error ** 2)) < 1e-4
    # the counting estimator on footage sees the footage's own 240 us gap
    cnt = v.gap_estimates["counting"]
    assert abs(cnt.duration_s - 240e-6) < 3 * cnt.u_duration_s
    fit = v.gap_estimates["fitted"]
    assert abs(fit.duration_s - 240e-6) < 3 * fit.u_duration_s
    # simulated: 210 us, seen through a camera with no exposure and zero threshold
    sv = next(s for s in v.statements if "counting" in s.quantity)
    assert sv.S == pytest.approx(210e-6, abs=0.5e-6)
    assert sv.E == pytest.approx(sv.S - cnt.duration_s)
    fitted_statement = next(s for s in v.statements if "fitted" in s.quantity)
    assert fitted_statement.E == pytest.approx(-30e-6, abs=3 * fitted_statement.u_val)
    assert fitted_statement.resolved            # 30 us difference against ~1 us uncertainty
    # the traverse excursion at each station: same filament on both sides, so the
    # comparison error is within the stated validation uncertainty (tracker noise 0.1 px)
    exc = [s for s in v.statements if "excursion" in s.quantity]
    assert len(exc) == 3
    for s in exc:
        assert s.D > 1e-3 and abs(s.E) <= 2 * s.u_val + 1e-6 and s.u_D > 0


def test_validate_reports_no_overlap_and_bad_tables(folders, tmp_path):
    sim, track = folders
    far = make_track(tmp_path / "far", offset_s=-10.0, gap_s=240e-6, n_frames=40, t0_cam=10.0)
    v = validate(sim, far, camera=CAMERA, max_lag_s=4e-3)
    assert not v and v.alignment.status == "no_overlap"
    assert "centreline" in v.message and "nodes" in v.message
    # a failed validation still gives a report that says why
    from validation._report import write_report

    html = write_report(v, tmp_path / "failed").read_text()
    assert "<b>Status:</b> failed" in html and "no_overlap" in html
    bad = tmp_path / "bad"
    bad.mkdir()
    pd.read_parquet(track / "centreline.parquet").drop(columns="y_px").to_parquet(bad / "centreline.parquet")
    with pytest.raises(UserError, match=r"centreline.parquet.*y_px"):
        validate(sim, bad, camera=CAMERA)
    nan_sim = tmp_path / "nansim"
    nan_sim.mkdir()
    nodes = pd.read_parquet(sim / "nodes.parquet")
    nodes.loc[7, "y_m"] = np.nan
    nodes.to_parquet(nan_sim / "nodes.parquet")
    with pytest.raises(UserError, match=r"nodes.parquet: y_m: 1 NaN"):
        validate(nan_sim, track, camera=CAMERA)
    ms = tmp_path / "ms"
    ms.mkdir()
    for name in ("centreline", "vanes", "frames", "events"):
        df = pd.read_parquet(track / f"{name}.parquet")
        df["t_s"] *= 1000.0                     # milliseconds in a seconds column
        df.to_parquet(ms / f"{name}.parquet")
    (ms / "summary.json").write_text((track / "summary.json").read_text())
    with pytest.raises(UserError, match=r"centreline: t_s: .*wrong time unit"):
        validate(sim, ms, camera=CAMERA)
    mm = tmp_path / "mm"
    mm.mkdir()
    nodes = pd.read_parquet(sim / "nodes.parquet")
    nodes[["x_m", "y_m", "z_m"]] *= 1000 * 2
    nodes.to_parquet(mm / "nodes.parquet")
    with pytest.raises(UserError, match="millimetres"):
        validate(mm, track, camera=CAMERA)


def test_cli_writes_report_scores_and_tables(folders, tmp_path):
    sim, track = folders
    cam = tmp_path / "camera.toml"
    world = [[0.0, -0.02, 0.0], [0.1, -0.02, 0.0], [0.1, 0.02, 0.0], [0.0, 0.02, 0.0]]
    px = [[40.0, 500.0], [1040.0, 500.0], [1040.0, 100.0], [40.0, 100.0]]
    cam.write_text(f"[fiducials]\nworld_m = {world}\nimage_px = {px}\nu_px = 0.1\n")
    wp = tmp_path / "wp.csv"
    # the columns filwind bench work-precision writes
    pd.DataFrame({"case": ["string"] * 4 + ["catenary"] * 2,
                  "integrator": ["rk4", "rk4", "generalized-alpha", "generalized-alpha", "rk4", "rk4"],
                  "setting": [1e-4, 5e-5, 1e-5, 1e-6, 1e-4, 5e-5],
                  "error": [1e-3, 6e-5, 2e-4, 3e-6, 5e-3, 3e-4],
                  "wall_s": [0.1, 0.2, 0.3, 0.9, 0.05, 0.1],
                  "error_metric": "relative error of f1"}).to_csv(wp, index=False)
    out = tmp_path / "out"
    rc = main(["validate", "--sim", str(sim), "--track", str(track), "--out", str(out),
               "--camera", str(cam), "--max-lag", "0.0025", "--work-precision", str(wp)])
    assert rc == 0
    html = (out / "report.html").read_text()
    # stations, error, gap timeline, work-precision
    assert html.count("data:image/png;base64,") == 4 and "V&amp;V 20" in html
    scores = json.loads((out / "scores.json").read_text())
    assert scores["alignment"]["offset_s"] == pytest.approx(2.3456e-3, abs=1e-6)
    from validation._report import read_work_precision

    got = read_work_precision(wp)
    assert list(got.columns[:4]) == ["case", "method", "wall_s", "error"] and len(got) == 6
    for name in ("alignment.csv", "comparisons.csv", "scores.csv", "gap_simulated.csv",
                 "gap_footage.csv", "gap_estimates.csv", "vv20.csv", "series_station_1.csv",
                 "work_precision.csv"):
        assert (out / name).exists(), name
    # a user mistake is one line and exit code 2
    assert main(["validate", "--sim", str(tmp_path / "nope"), "--track", str(track), "--out",
                 str(out), "--camera", str(cam)]) == 2


def test_refinement_gci_gives_u_num(folders, tmp_path):
    sim, track = folders
    # gap converging as 210 us + c h^2 (c h1^2 = 4 us): observed order 2, extrapolated 210 us
    runs = [(h, make_sim(tmp_path / f"h{h}", gap_s=210e-6 + 4e-6 * h ** 2)) for h in (1.0, 2.0, 4.0)]
    v = validate(runs[0][1], track, camera=CAMERA, max_lag_s=2.5e-3, refinement=runs)
    num = v.numerical["gap_contact_s"]
    assert num["p"] == pytest.approx(2.0, abs=0.05)
    assert num["phi_ext"] == pytest.approx(210e-6, abs=0.3e-6)
    st = next(s for s in v.statements if "contact to contact" in s.quantity)
    assert st.u_num == pytest.approx(num["u_num"]) and st.u_num > 0
    assert "GCI" in st.sources["u_num"]
    with pytest.raises(UserError, match="refinement"):
        validate(sim, track, camera=CAMERA, max_lag_s=2.5e-3, refinement=runs[:1])


def test_refinement_runs_rerun_the_scene_coarser(tmp_path):
    from simulator._outputs import write_outputs
    from simulator._scene import parse_scene, simulate_scene

    from filwind._schema import load_toml
    from validation._validate import read_simulation, refinement_runs

    raw = load_toml(Path(__file__).parents[2] / "data_samples" / "scenes" / "taut_string.toml")
    raw["scene"]["t_end_s"] = 0.02
    scene = parse_scene(raw)
    run = simulate_scene(scene)
    write_outputs(tmp_path / "fine", run.model, run.result, scene.resolved, recorder=run.recorder)
    runs, msg = refinement_runs(tmp_path / "fine", tmp_path / "ref", levels=1)
    assert [h for h, _ in runs] == pytest.approx([1e-6, 1e-5]) and "rtol" in msg
    fine, coarse = read_simulation(runs[0][1]).nodes, read_simulation(runs[1][1]).nodes
    assert len(fine) == len(coarse)
    # same scene, looser tolerance: the mid-node deflection agrees to well below the 1 mm pluck
    assert np.abs(fine["y_m"].to_numpy() - coarse["y_m"].to_numpy()).max() < 1e-5


def test_alignment_window_keeps_a_late_model_error_out_of_the_offset(folders, tmp_path):
    sim, _ = folders
    track = make_track(tmp_path / "err", offset_s=1.1e-3, gap_s=240e-6)
    cl = pd.read_parquet(track / "centreline.parquet")
    # the footage departs from the model after 30 ms (a growing traverse error)
    late = np.clip((cl["t_s"] - 0.030) / 0.02, 0, None)
    cl["y_px"] += 25.0 * late * np.sin(2 * np.pi * 300 * cl["t_s"])
    cl.to_parquet(track / "centreline.parquet")
    full = validate(sim, track, camera=CAMERA, max_lag_s=2.5e-3)
    win = validate(sim, track, camera=CAMERA, max_lag_s=2.5e-3, align_window_s=(0.0, 0.029))
    assert win and abs(win.alignment.offset_s - 1.1e-3) < max(4 * win.alignment.u_offset_s, 0.2e-6)
    assert abs(full.alignment.offset_s - 1.1e-3) > abs(win.alignment.offset_s - 1.1e-3)
    # the error is still seen, in the comparison over the whole record
    st = next(c for c in win.comparisons if c.name == "station_2")
    late_err = np.abs(st.error[st.t_cam_s > 0.04]).max()
    assert late_err > 5 and np.abs(st.error[st.t_cam_s < 0.029]).max() < 1


def test_measured_tension_is_compared_at_the_tensiometer_station(folders, tmp_path):
    sim, track = folders
    rng = np.random.default_rng(31)
    t_cam = np.arange(0, 0.05, 1e-4)
    meas = tension(t_cam + 2.3456e-3, 0.05) + 2e-3 * rng.standard_normal(t_cam.size)
    f = tmp_path / "tension.csv"
    pd.DataFrame({"t_s": t_cam, "tension_N": meas}).to_csv(f, index=False)
    v = validate(sim, track, camera=CAMERA, max_lag_s=2.5e-3, tension_file=f,
                 tension_station_m=0.052)
    c = next(c for c in v.comparisons if c.name == "tension")
    assert "s = 0.05 m" in c.message
    # residual = the 2 mN sensor noise (alignment error 0.2 us moves it by < 0.03 mN)
    assert np.sqrt(np.mean(c.error ** 2)) == pytest.approx(2e-3, rel=0.15)
    with pytest.raises(UserError, match="tension_station_m"):
        validate(sim, track, camera=CAMERA, max_lag_s=2.5e-3, tension_file=f)


def test_monte_carlo_inputs_give_u_input_of_the_gap(folders, tmp_path):
    """validate() with InputSamples: u_input of the contact-to-contact gap is the standard
    deviation of that gap over the sample runs (here made with known gaps)."""
    from validation import InputSamples

    sim, track = folders
    gaps = np.array([200e-6, 210e-6, 225e-6, 205e-6])
    dirs = tuple(make_sim(tmp_path / f"s{j}", gap_s=g) for j, g in enumerate(gaps))
    samples = InputSamples(("filament.axial_stiffness_N",), (44.0,), (4.4,), ("normal",), 0,
                           np.array([[40.0], [44.0], [50.0], [42.0]]), dirs,
                           ("finished",) * 4, ("",) * 4)
    v = validate(sim, track, camera=CAMERA, max_lag_s=2.5e-3, inputs=samples)
    st = next(s for s in v.statements if "contact to contact" in s.quantity)
    assert st.u_input == pytest.approx(np.std(gaps, ddof=1), rel=0.02)
    assert "Monte Carlo over 4 runs" in st.sources["u_input"]


def test_cli_input_study_flags_are_checked_first(tmp_path):
    base = ["validate", "--sim", str(tmp_path / "s"), "--track", str(tmp_path / "t"),
            "--out", str(tmp_path / "o")]
    assert main(base + ["--inputs", "--input-samples", "8", "--scene", "x.toml"]) == 2
    assert main(base + ["--input-samples", "1", "--scene", "x.toml"]) == 2
    assert main(base + ["--input-samples", "8"]) == 2          # no --scene
    assert not (tmp_path / "o").exists()
