"""Time alignment: known offsets recovered, failures reported, not raised."""

import numpy as np
import pytest
from scipy.signal import butter, sosfiltfilt

from filwind import UserError
from validation._align import ALIGNERS, AlignmentData, align_events, align_xcorr, exposed_signal, resample

FPS = 4000.0
H = 1 / FPS


def band_limited(seed, t, fc=320.0):
    """A smooth random signal on the dense grid `t` (uniform), cut-off `fc` [Hz]."""
    rng = np.random.default_rng(seed)
    dt = t[1] - t[0]
    sos = butter(6, fc * 2 * dt, output="sos")
    x = sosfiltfilt(sos, rng.standard_normal(t.size))
    return x / x.std()


def scene(seed, offset, *, noise=0.0, n_frames=800, exposure=0.0, gain=3.0):
    """Simulation on a 40 kHz grid, camera at 4 kHz seeing y(t_cam + offset)."""
    t_sim = np.arange(-0.02, n_frames * H + 0.02, H / 10)
    y_sim = band_limited(seed, t_sim)
    t_cam = np.arange(n_frames) * H
    y_cam = gain * exposed_signal(t_sim, y_sim, t_cam + offset, exposure_s=exposure) + 7.0
    rng = np.random.default_rng(seed + 1000)
    return t_cam, y_cam + noise * rng.standard_normal(t_cam.size), t_sim, y_sim


@pytest.mark.parametrize("offset", [0.0, 0.37e-3, -1.2345e-3, 5.84 * H])
def test_xcorr_recovers_sub_sample_offset_without_noise(offset):
    t_cam, y_cam, t_sim, y_sim = scene(1, offset)
    al = align_xcorr(t_cam, y_cam, t_sim, y_sim, max_lag_s=5e-3)
    assert al, al.message
    # noise-free band-limited data: limited only by the spline interpolation
    assert abs(al.offset_s - offset) < 0.01e-6
    assert al.correlation > 0.999999


def test_xcorr_with_exposure_box_filter():
    t_cam, y_cam, t_sim, y_sim = scene(2, 0.21e-3, exposure=0.2e-3)
    al = align_xcorr(t_cam, y_cam, t_sim, y_sim, exposure_s=0.2e-3, max_lag_s=2e-3)
    assert al and abs(al.offset_s - 0.21e-3) < 0.01e-6


def test_xcorr_uncertainty_matches_monte_carlo_scatter():
    offset, errors, us = 0.4321e-3, [], []
    for seed in range(30):
        t_cam, y_cam, t_sim, y_sim = scene(100 + seed, offset, noise=0.3)
        al = align_xcorr(t_cam, y_cam, t_sim, y_sim, max_lag_s=3e-3)
        assert al, al.message
        errors.append(al.offset_s - offset)
        us.append(al.u_offset_s)
    errors, us = np.array(errors), np.array(us)
    sd = errors.std(ddof=1)
    # the reported standard uncertainty describes the scatter (30 trials:
    # the SD itself is known to ~13 %; allow a factor 1.5 either way)
    assert 1 / 1.5 < np.mean(us) / sd < 1.5
    assert abs(errors.mean()) < 3 * sd / np.sqrt(errors.size)


def test_xcorr_bridges_dropped_frames_and_partial_overlap():
    t_cam, y_cam, t_sim, y_sim = scene(3, 0.1e-3, noise=0.05)
    rng = np.random.default_rng(4)
    y_cam[rng.choice(y_cam.size, 60, replace=False)] = np.nan
    y_cam[300:340] = np.nan                        # a 10 ms lost stretch
    keep = t_sim < 0.12                            # simulation covers 60 % of the footage
    al = align_xcorr(t_cam, y_cam, t_sim[keep], y_sim[keep], max_lag_s=2e-3)
    assert al, al.message
    assert "partial overlap" in al.message
    assert abs(al.offset_s - 0.1e-3) < 4 * al.u_offset_s


def test_xcorr_failures_are_visible():
    t_cam, y_cam, t_sim, y_sim = scene(5, 0.0)
    flat = align_xcorr(t_cam, np.full_like(y_cam, 2.0), t_sim, y_sim)
    assert not flat and flat.status == "flat" and np.isnan(flat.offset_s)
    apart = align_xcorr(t_cam + 10.0, y_cam, t_sim, y_sim, max_lag_s=1e-3)
    assert not apart and apart.status == "no_overlap"
    # a pure sine: every period gives the same peak
    ts = np.arange(0, 0.2, H / 10)
    tc = np.arange(0, 0.2, H)
    per = align_xcorr(tc, np.sin(2 * np.pi * 50 * (tc + 1e-3)), ts, np.sin(2 * np.pi * 50 * ts),
                      max_lag_s=0.05)
    assert not per and per.status == "ambiguous"
    ok = align_xcorr(tc, np.sin(2 * np.pi * 50 * (tc + 1e-3)), ts, np.sin(2 * np.pi * 50 * ts),
                     max_lag_s=0.008)
    assert ok and abs(ok.offset_s - 1e-3) < 1e-8
    rng = np.random.default_rng(6)
    noise = align_xcorr(t_cam, rng.standard_normal(t_cam.size), t_sim, y_sim, max_lag_s=1e-3)
    assert not noise and noise.status in ("weak", "ambiguous", "at_bound")
    with pytest.raises(UserError, match="max_lag_s"):
        align_xcorr(t_cam, y_cam, t_sim, y_sim, max_lag_s=-1.0)


def test_events_offset_and_uncertainty():
    rng = np.random.default_rng(7)
    t_sim = np.cumsum(rng.uniform(0.018, 0.022, 40))
    offset, u = 0.83e-3, 5e-6
    t_cam = t_sim - offset + u * rng.standard_normal(t_sim.size)
    t_cam = np.delete(t_cam, [3, 17])              # two reversals not seen
    extra = np.array([t_cam[10] + 0.009])          # a spurious detection
    al = align_events(np.sort(np.r_[t_cam, extra]), t_sim, u_cam_s=u, max_offset_s=5e-3)
    assert al, al.message
    assert al.n_used == 38
    assert abs(al.offset_s - offset) < 3 * al.u_offset_s
    assert al.u_offset_s == pytest.approx(u / np.sqrt(38), rel=0.3)


def test_events_drift_with_covariance():
    rng = np.random.default_rng(8)
    t_cam = np.sort(rng.uniform(0, 2.0, 60))
    a, b, u = 1.5e-3, 1 + 2e-4, 3e-6
    t_sim = a + b * t_cam + u * rng.standard_normal(t_cam.size)
    al = align_events(t_cam, t_sim, u_cam_s=u, drift=True, max_offset_s=0.01)
    assert al, al.message
    assert abs(al.offset_s - a) < 3 * al.u_offset_s
    assert abs(al.drift - b) < 3 * al.u_drift
    # least-squares theory: var(b) = u^2 / sum (t - mean)^2
    assert al.u_drift == pytest.approx(u / np.sqrt(((t_cam - t_cam.mean()) ** 2).sum()), rel=0.3)
    assert np.allclose(al.to_cam_time(al.to_sim_time(t_cam)), t_cam)


def test_events_failures_are_visible():
    periodic = np.arange(10) * 0.02
    # with no bound, shifting by one period matches as many events
    amb = align_events(periodic[1:-1], periodic[1:-1] + 0.0001, tolerance_s=0.001)
    assert amb and abs(amb.offset_s - 0.0001) < 1e-12
    amb2 = align_events(periodic[:5], periodic, tolerance_s=0.001)
    assert not amb2 and amb2.status == "ambiguous"
    few = align_events(periodic[:2], periodic[:2], drift=True)
    assert not few and few.status == "too_few_events"
    far = align_events(periodic, periodic + 5.0, max_offset_s=0.1)
    assert not far and far.status == "no_overlap"


def test_registry_and_resample():
    assert set(ALIGNERS) == {"xcorr", "events", "events-drift"}
    t_cam, y_cam, t_sim, y_sim = scene(9, 0.2e-3)
    al = ALIGNERS["xcorr"](max_lag_s=1e-3)(AlignmentData(t_cam=t_cam, y_cam=y_cam,
                                                         t_sim=t_sim, y_sim=y_sim))
    assert al and abs(al.offset_s - 0.2e-3) < 1e-8
    t = np.array([0.0, 1.0, 2.0, 5.0, 6.0])
    out = resample(t, 2 * t, np.array([-1.0, 0.5, 3.0, 5.5, 7.0]), max_gap_s=1.5)
    assert np.isnan(out[0]) and np.isnan(out[2]) and np.isnan(out[4])
    assert out[1] == pytest.approx(1.0) and out[3] == pytest.approx(11.0)
