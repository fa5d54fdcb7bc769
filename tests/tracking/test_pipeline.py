"""track(): accuracy on rendered footage, determinism, resumption, bad frames."""

import gc
import math

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import brentq

from _track_scenes import Truth, handover_scene, render, renderer, straight_line, write_folder
from tracking import schema
from tracking._cli_track import load_blades
from tracking._footage import open_footage
from tracking._pipeline import TrackOptions, _collector_paused, track
from tracking._vanes import Blade
from tracking.synthetic import SceneGeometry

FPS = 4000.0
N = 56
Y_LINE = 120.3
# blade tip sweeps across a horizontal filament at 1 deg/frame (tip speed 2.4 px/frame)
BLADE = Blade(vane=7, pivot_x_px=128.0, pivot_y_px=250.0, hub_px=30.0, tip_px=138.0,
              half_width_px=6.0, theta0_rad=-math.radians(116.0),
              omega_rad_s=math.radians(1.0) * FPS)


def _geometry(t):
    return SceneGeometry(filaments=(straight_line(y0=Y_LINE),),
                         vanes=(BLADE.corners(BLADE.predict(t)),))


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    rend = renderer(snr=10)
    rng = np.random.default_rng(21)
    frames = [render(rend, None, rng=rng, t_s=k / FPS, geometry_at=_geometry) for k in range(N)]
    return write_folder(tmp_path_factory.mktemp("blade") / "shot", frames, fps_hz=FPS)


def _true_events():
    xs = np.linspace(-12, 268, 28001)

    def gap(t):
        d, _, _ = BLADE.signed_distance(BLADE.predict(t), xs, np.full(xs.size, Y_LINE))
        return d.min() - 1.5

    ts = np.arange(N) / FPS
    g = np.array([gap(t) for t in ts])
    return [brentq(gap, ts[k], ts[k + 1]) for k in np.flatnonzero(np.sign(g[1:]) != np.sign(g[:-1]))]


def _run(path, tmp, **kw):
    opts = TrackOptions(blades=(BLADE,), chunk_frames=16, **kw)
    return track(open_footage(path), options=opts, out_dir=tmp)


def test_tables_angles_and_contact_times(footage, tmp_path):
    res = _run(footage, tmp_path / "a")
    assert res.status == "ok" and res.n_ok == N and res.n_chunks == 4
    for name, cols in (("centreline", schema.CENTRELINE), ("vanes", schema.VANES),
                       ("events", schema.EVENTS)):
        assert tuple(getattr(res, name).columns) == cols
    assert tuple(res.frames.columns[:4]) == schema.FRAMES
    # centreline stations on the true line (no vane within 5 px of most of it)
    cl = res.centreline
    err = Truth(straight_line(y0=Y_LINE)).signed(cl["x_px"], cl["y_px"])
    assert np.sqrt(np.mean(err ** 2)) <= 0.05
    # blade angle: issue target is in frames of contact time; 0.05 deg here (~0.1 px at the tip)
    theta_err = res.vanes["theta_rad"] - BLADE.predict(res.vanes["t_s"].to_numpy())
    assert math.degrees(np.sqrt(np.mean(theta_err ** 2))) <= 0.05
    # sub-frame contact times: RMS <= 0.05 frame (issue target)
    truth = _true_events()
    ev = res.events
    assert list(ev["kind"]) == ["contact_start", "contact_end"] and len(truth) == 2
    frame_err = (ev["t_s"].to_numpy() - np.array(truth)) * FPS
    assert np.sqrt(np.mean(frame_err ** 2)) <= 0.05
    assert np.all(ev["t_err_s"] * FPS < 0.2)
    # per-frame contact agrees with the true gap's sign away from the transitions
    inside = (res.vanes["t_s"] > truth[0] + 1 / FPS) & (res.vanes["t_s"] < truth[1] - 1 / FPS)
    assert res.vanes.loc[inside, "contact"].all()
    assert not res.vanes.loc[res.vanes["t_s"] < truth[0] - 1 / FPS, "contact"].any()


def test_parallel_equals_serial_and_interrupted_run_resumes(footage, tmp_path):
    serial = _run(footage, tmp_path / "s")
    parallel = _run(footage, tmp_path / "p", workers=2)
    for name in ("centreline", "vanes", "frames", "events"):
        pd.testing.assert_frame_equal(getattr(serial, name), getattr(parallel, name))

    def stop_after_first(done, total):
        if done == 1:
            raise KeyboardInterrupt

    opts = TrackOptions(blades=(BLADE,), chunk_frames=16)
    with pytest.raises(KeyboardInterrupt):
        track(open_footage(footage), options=opts, out_dir=tmp_path / "r",
              progress=stop_after_first)
    resumed = track(open_footage(footage), options=opts, out_dir=tmp_path / "r")
    assert resumed.n_chunks_resumed == 1
    for name in ("centreline", "vanes", "frames", "events"):
        pd.testing.assert_frame_equal(getattr(serial, name), getattr(resumed, name))
    # other options: the persisted chunks are not reused
    other = track(open_footage(footage), options=TrackOptions(blades=(BLADE,), chunk_frames=16,
                                                              roi_margin_px=12.0),
                  out_dir=tmp_path / "r")
    assert other.n_chunks_resumed == 0


def test_collector_is_off_for_the_start_then_on_for_a_frozen_heap_and_restored():
    """`_collector_paused`: off until ``settle()``, then on with the heap frozen; on exit the
    caller's state (on or off) comes back, and objects the caller froze stay frozen."""
    assert gc.isenabled() and gc.get_freeze_count() == 0
    for caller_on in (True, False):
        (gc.enable if caller_on else gc.disable)()
        with _collector_paused() as settle:
            assert not gc.isenabled() and gc.get_freeze_count() == 0
            settle()
            assert gc.isenabled() == caller_on and gc.get_freeze_count() > 1000
        assert gc.isenabled() == caller_on and gc.get_freeze_count() == 0
    gc.enable()
    gc.freeze()
    try:
        kept = gc.get_freeze_count()
        with _collector_paused() as settle:
            settle()
        assert gc.isenabled() and gc.get_freeze_count() >= kept
    finally:
        gc.unfreeze()


def test_chunks_run_with_the_heap_frozen_and_the_collector_is_restored(footage, tmp_path):
    """While the workers run the main process's heap is frozen with the collector on (what
    the workers inherit at the fork); afterwards nothing stays frozen."""
    seen = []
    opts = TrackOptions(blades=(BLADE,), chunk_frames=16, workers=2)
    track(open_footage(footage), options=opts, out_dir=tmp_path,
          progress=lambda done, total: seen.append((gc.isenabled(), gc.get_freeze_count())))
    assert len(seen) == 5 and all(on and frozen > 1000 for on, frozen in seen[1:])
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_bad_frames_are_recorded_and_tracking_continues(tmp_path):
    rend = renderer(snr=10)
    rng = np.random.default_rng(3)
    poly = straight_line(y0=90.2, slope=0.05)
    frames = [render(rend, poly, rng=rng) for _ in range(6)]
    frames[3] = None  # numbering gap: dropped
    frames[4] = np.full_like(frames[0], 400)  # no filament
    folder = write_folder(tmp_path / "bad", frames)
    (folder / "frame_00001.tif").write_bytes(b"II*\x00" + b"\x00" * 20)  # truncated TIFF
    res = track(open_footage(folder), options=TrackOptions(chunk_frames=4), out_dir=tmp_path / "o")
    st = dict(zip(res.frames["frame"], res.frames["status"]))
    assert st == {0: "ok", 1: "corrupt", 2: "ok", 3: "dropped", 4: "no_filament", 5: "ok"}
    reasons = dict(zip(res.frames["frame"], res.frames["reason"]))
    assert reasons[1] and reasons[3] and reasons[0] == ""
    assert set(res.centreline["frame"]) == {0, 2, 5}
    assert res.status == "ok" and res.n_corrupt == 1 and res.n_dropped == 1
    assert res.n_no_filament == 1
    assert res.frames.loc[res.frames["status"] != "ok", "n_points"].eq(0).all()


def test_vanes_in_view_false_runs_no_vane_detection(tmp_path):
    rend = renderer(snr=10)
    rng = np.random.default_rng(4)
    frames = [render(rend, straight_line(y0=100.0), rng=rng) for _ in range(3)]
    folder = write_folder(tmp_path / "nv", frames, extra_toml="vanes_in_view = false\n")
    res = track(open_footage(folder), options=TrackOptions(blades=(BLADE,)), out_dir=tmp_path / "o")
    assert res.vanes.empty and res.events.empty and res.counters["vanes_detected"] is False
    assert "vanes_in_view" in res.message and res.n_ok == 3


def test_moving_filament_is_followed_frame_to_frame(tmp_path):
    """The search band follows a filament moving 3 px/frame (band 10 px)."""
    rend = renderer(snr=10)
    rng = np.random.default_rng(5)
    lines = [straight_line(y0=60.0 + 3.0 * k, slope=0.2) for k in range(30)]
    frames = [render(rend, ln, rng=rng) for ln in lines]
    res = track(open_footage(write_folder(tmp_path / "mv", frames)),
                options=TrackOptions(chunk_frames=30), out_dir=tmp_path / "o")
    assert res.n_ok == 30
    for k, g in res.centreline.groupby("frame"):
        err = Truth(lines[k]).signed(g["x_px"], g["y_px"])
        assert np.sqrt(np.mean(err ** 2)) <= 0.06
        assert g["s_px"].iloc[-1] >= 0.95 * 256 * math.hypot(1, 0.2) - 10


def test_handover_release_and_catch_times_with_honest_errors(tmp_path):
    """The ``filwind synth`` handover at random sub-frame phases (exposure 0.4 frame).

    Vane A's release (the filament slides off its tip) and vane B's catch
    0.84 frame later: issue target RMS <= 0.05 frame for both, and stated
    errors that account for the scatter (RMS of error / t_err_s <= 3).
    Before the slide-off estimator the release came out 0.94 frame late with a
    stated 0.02 frame (the free side is already driven by vane B).
    """
    rng = np.random.default_rng(12)
    err = {"contact_end": [], "contact_start": []}
    z = {"contact_end": [], "contact_start": []}
    for k in range(6):
        out = handover_scene(tmp_path / f"h{k}", release_s=rng.uniform(-0.5, 0.5) / FPS,
                             seed=int(rng.integers(1 << 30)))
        blades, rail = load_blades(out / "truth" / "summary.json")
        res = track(open_footage(out / "footage"),
                    options=TrackOptions(blades=blades, rail_y_px=rail, psf_px=0.7),
                    out_dir=tmp_path / f"t{k}")
        truth = pd.read_parquet(out / "truth" / "events.parquet")
        ev = res.events
        assert sorted(zip(ev["vane"], ev["kind"])) == sorted(zip(truth["vane"], truth["kind"]))
        for _, tr in truth.iterrows():
            e = ev[(ev["vane"] == tr["vane"]) & (ev["kind"] == tr["kind"])].iloc[0]
            err[tr["kind"]].append((e["t_s"] - tr["t_s"]) * FPS)
            z[tr["kind"]].append((e["t_s"] - tr["t_s"]) / e["t_err_s"])
    for kind in err:
        assert math.sqrt(np.mean(np.square(err[kind]))) <= 0.05, (kind, err[kind])
        assert math.sqrt(np.mean(np.square(z[kind]))) <= 3.0, (kind, z[kind])


def test_predicted_band_path_agrees_with_the_whole_frame_path(footage, tmp_path):
    """Fast path (band around the last curve, linked along it) vs whole-frame search + full linker.

    On the blade-crossing footage (SNR 10; the filament is masked next to
    the blade in some frames) the two paths find the same frames and agree
    well inside the noise: stations within 0.05 px (measured 0.026; the
    per-point noise is 0.053 px), gaps within 0.05 px (0.022), blade angles
    within 1e-3 rad (4e-4: the blade fit avoids arcs near every third
    filament point, and the two searches list the points in different
    orders) and contact times within 0.025 frame (0.018; target 0.05).
    """
    fast = _run(footage, tmp_path / "f")
    full = _run(footage, tmp_path / "w", predict=False)
    pd.testing.assert_frame_equal(fast.frames, full.frames)
    m = fast.centreline.merge(full.centreline, on=["frame", "point"], suffixes=("", "_w"))
    assert len(m) >= 0.99 * len(full.centreline)
    assert np.hypot(m["x_px"] - m["x_px_w"], m["y_px"] - m["y_px_w"]).max() <= 0.05
    np.testing.assert_allclose(fast.vanes["theta_rad"], full.vanes["theta_rad"], atol=1e-3)
    np.testing.assert_allclose(fast.vanes["gap_px"], full.vanes["gap_px"], atol=0.05)
    assert len(fast.events) == len(full.events) == 2
    np.testing.assert_allclose(fast.events["t_s"], full.events["t_s"], atol=0.025 / FPS)


def test_centreline_is_streamed_to_one_file_and_written_without_loading(footage, tmp_path):
    from tracking._pipeline import write_track

    res = _run(footage, tmp_path / "o")
    assert res.centreline_file.exists() and "centreline" not in res.__dict__
    part = res.centreline_of([3, 40])
    assert set(part["frame"]) == {3, 40} and list(part.columns) == list(schema.CENTRELINE)
    write_track(res, tmp_path / "o", footage=open_footage(footage), options=TrackOptions(
        blades=(BLADE,), chunk_frames=16), qa_frames=0)
    assert not (tmp_path / "o" / ".track-chunks").exists()
    written = pd.read_parquet(tmp_path / "o" / "centreline.parquet")
    pd.testing.assert_frame_equal(res.centreline, written)  # now read from the copy
    assert written.sort_values(["frame", "point"]).index.equals(written.index)
    pd.testing.assert_frame_equal(part, written[written["frame"].isin([3, 40])]
                                  .reset_index(drop=True))
