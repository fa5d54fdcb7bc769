"""ISO/TS 18571 rating: published example, closed forms, brute-force references."""

import math
import warnings

import numpy as np
import pytest

from validation import ISO18571Parameters, iso18571, iso_grade
from validation._iso18571 import _dtw_warp, _dtw_warp_fast, _phase_shift

DT = 1e-4


def _band_limited(rng, n, *, cutoff=0.01):
    """Smooth, non-periodic random signal (no ambiguous correlation peaks)."""
    from scipy import signal

    b, a = signal.butter(4, cutoff)
    return signal.filtfilt(b, a, rng.normal(size=n + 400))[200:-200] * 30.0


def test_published_objective_rating_metrics_example():
    """README of objective-rating-metrics 1.3: sin(20t) vs 1.3 sin(20t), 0-0.15 s, 10 kHz.

    Published to 3 digits (R, corridor) and 2 digits (magnitude, slope);
    tolerances are half a unit of the last published digit.
    """
    t = np.arange(0.0, 0.15 + 1e-12, DT)
    r = iso18571(np.sin(20 * t), 1.3 * np.sin(20 * t))
    assert r.success and r.message == ""
    assert r.R == pytest.approx(0.713, abs=5e-4)
    assert r.corridor == pytest.approx(0.478, abs=5e-4)
    assert r.phase == 1.0 and r.shift_samples == 0
    assert r.magnitude == pytest.approx(0.76, abs=5e-3)
    assert r.slope == pytest.approx(0.85, abs=5e-3)
    assert r.grade == "fair"


def test_identical_curves_rate_one():
    x = _band_limited(np.random.default_rng(1), 2000)
    r = iso18571(x, x)
    assert (r.R, r.corridor, r.phase, r.magnitude, r.slope) == (1.0, 1.0, 1.0, 1.0, 1.0)
    assert r.grade == "excellent"


def test_corridor_closed_form_for_constant_offset():
    x = _band_limited(np.random.default_rng(2), 1500)
    t_norm = np.abs(x).max()
    delta = 0.2 * t_norm                     # between the inner (0.05) and outer (0.5) corridor
    r = iso18571(x, x + delta)
    assert r.corridor == pytest.approx(((0.5 - 0.2) / (0.5 - 0.05)) ** 2, abs=1e-12)
    assert r.slope == pytest.approx(1.0, abs=1e-12)  # an offset leaves the derivative unchanged


def test_slope_closed_form_for_doubled_curve():
    x = _band_limited(np.random.default_rng(3), 1500)
    r = iso18571(x, 2.0 * x)                  # eps_slope = ||2x' - x'|| / ||x'|| = 1
    assert r.shift_samples == 0
    assert r.slope_error == pytest.approx(1.0, abs=1e-12)
    assert r.slope == pytest.approx(0.5, abs=1e-12)


@pytest.mark.parametrize("shift", [7, -23, 150])
def test_phase_recovers_a_pure_delay(shift):
    rng = np.random.default_rng(40 + shift)
    n = 1500
    base = _band_limited(rng, n + 400)
    ref = base[200:200 + n]
    cmp = base[200 - shift:200 - shift + n]     # cmp[i + shift] = ref[i]: comparison lags
    r = iso18571(ref, cmp)
    assert r.shift_samples == shift
    assert r.shift_s == pytest.approx(shift * DT)
    assert r.correlation == pytest.approx(1.0, abs=1e-12)
    assert r.phase == pytest.approx((0.2 * n - abs(shift)) / (0.2 * n), abs=1e-12)
    assert r.magnitude == pytest.approx(1.0, abs=1e-12)   # the shifted overlap is identical


def test_phase_search_matches_direct_correlation_loop():
    rng = np.random.default_rng(9)
    n = 400
    ref = _band_limited(rng, n, cutoff=0.05)
    cmp = 0.8 * np.roll(ref, 13) + 0.2 * rng.normal(size=n)
    best, best_lag = np.corrcoef(ref, cmp)[0, 1], 0
    for k in range(1, int(np.floor(0.2 * n)) + 1):   # the standard's loop, left before right
        for lag, (a, b) in ((k, (ref[:-k], cmp[k:])), (-k, (ref[k:], cmp[:-k]))):
            rho = np.corrcoef(a, b)[0, 1]
            if rho > best:
                best, best_lag = rho, lag
    lag, rho = _phase_shift(ref, cmp, ISO18571Parameters())
    assert lag == best_lag
    assert rho == pytest.approx(best, abs=1e-12)


def _dtw_bruteforce(x, y, radius):
    """Cell-by-cell DTW of the standard (squared cost, band |i - j| < radius)."""
    n = x.size
    D = np.full((n, n), np.inf)
    for i in range(n):
        for j in range(max(0, i - radius + 1), min(n, i + radius)):
            c = (x[i] - y[j]) ** 2
            if i == 0 and j == 0:
                D[i, j] = c
                continue
            prev = min(D[i - 1, j] if i else np.inf, D[i, j - 1] if j else np.inf,
                       D[i - 1, j - 1] if i and j else np.inf)
            D[i, j] = c + prev
    i = j = n - 1
    path = [(i, j)]
    while i or j:
        cand = [D[i - 1, j] if i else np.inf, D[i, j - 1] if j else np.inf,
                D[i - 1, j - 1] if i and j else np.inf]
        step = int(np.argmin(cand))                  # ties: vertical, horizontal, diagonal
        i, j = (i - 1, j) if step == 0 else (i, j - 1) if step == 1 else (i - 1, j - 1)
        path.append((i, j))
    p = np.array(path[::-1])
    return p[:, 0], p[:, 1]


@pytest.mark.parametrize("n, radius, integers", [(40, 4, False), (73, 8, False), (50, 50, False),
                                                 (30, 1, False), (60, 7, True), (45, 45, True)])
@pytest.mark.parametrize("compiled", [False, True], ids=["numpy", "numba"])
def test_banded_dtw_matches_cell_by_cell_reference(n, radius, integers, compiled):
    """Integer-valued series make exact ties everywhere: the tie rule is exercised."""
    rng = np.random.default_rng(n + radius)
    if integers:
        x, y = rng.integers(0, 3, size=n).astype(float), rng.integers(0, 3, size=n).astype(float)
    else:
        x, y = rng.normal(size=n), rng.normal(size=n)
    got = _dtw_warp_fast(x, y, radius) if compiled else _dtw_warp(x, y, radius, block=16)  # row blocks
    want = _dtw_bruteforce(x, y, radius)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_failures_are_reported_not_raised():
    r = iso18571(np.zeros(100), np.ones(100))
    assert not r.success and r.status == "failed"
    assert "identically zero" in r.message and math.isnan(r.R) and r.grade == ""
    with pytest.raises(ValueError, match="equal length"):
        iso18571(np.ones(100), np.ones(99))
    with pytest.raises(ValueError, match="at least 16"):
        iso18571(np.ones(10), np.ones(10))
    with pytest.raises(ValueError, match="k_z"):
        ISO18571Parameters(k_z=4)
    with pytest.raises(ValueError, match="sum to 1"):
        ISO18571Parameters(w_z=0.5)


def test_other_sampling_rate_warns():
    x = _band_limited(np.random.default_rng(4), 500)
    with pytest.warns(UserWarning, match="10 kHz"):
        r = iso18571(x, 1.1 * x, dt_s=2.5e-4)
    assert "10 kHz" in r.message and r.success


@pytest.mark.parametrize("value, grade", [(0.95, "excellent"), (0.94, "good"), (0.81, "good"),
                                          (0.80, "fair"), (0.59, "fair"), (0.58, "poor"), (0.0, "poor")])
def test_grades(value, grade):
    assert iso_grade(value) == grade


def test_agrees_with_objective_rating_metrics():
    """Optional package (extra ``iso``): every sub-score within 1e-3."""
    orm = pytest.importorskip("objective_rating_metrics.rating")
    rng = np.random.default_rng(2024)
    for n, a, shift in ((1200, 1.25, 31), (900, 0.8, -12)):
        base = _band_limited(rng, n + 200, cutoff=0.02)
        ref = base[100:100 + n]
        cmp = a * base[100 - shift:100 - shift + n] + 0.03 * rng.normal(size=n)
        t = np.arange(n) * DT
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            theirs = orm.ISO18571(np.column_stack((t, ref)), np.column_stack((t, cmp)))
            want = dict(R=theirs.overall_rating(-1), corridor=theirs.corridor_rating(-1),
                        phase=theirs.phase_rating(-1), magnitude=theirs.magnitude_rating(-1),
                        slope=theirs.slope_rating(-1))
        ours = iso18571(ref, cmp)
        for key, value in want.items():
            assert getattr(ours, key) == pytest.approx(value, abs=1e-3), key


def test_oversized_dtw_band_fails_cleanly_keeping_earlier_scores(monkeypatch):
    import validation._iso18571 as iso_module

    monkeypatch.setattr(iso_module, "MAX_DTW_CELLS", 1000)
    x = _band_limited(np.random.default_rng(6), 200)
    r = iso18571(x, 1.1 * x)
    assert r.status == "failed" and "DTW band" in r.message
    assert r.corridor > 0.0 and r.phase == 1.0 and math.isnan(r.magnitude) and math.isnan(r.R)
