"""Compiled DTW kernels (validation._kernels) against their NumPy twins, bit for bit."""

import numpy as np
import pytest

from validation import iso18571
from validation._iso18571 import (_dtw_band_fast, _dtw_band_numpy, _dtw_path, _dtw_path_fast,
                                  _dtw_warp, _dtw_warp_fast)


def _series(rng, n, integers):
    """Integer-valued series make exact ties everywhere: the tie rule is exercised."""
    if integers:
        return rng.integers(0, 3, size=n).astype(float), rng.integers(0, 3, size=n).astype(float)
    return rng.normal(size=n), rng.normal(size=n)


@pytest.mark.parametrize("n, radius, integers", [
    (16, 1, False), (40, 4, False), (73, 8, False), (50, 50, False), (30, 2, True), (60, 7, True),
    (45, 45, True), (700, 71, False), (700, 71, True), (1200, 1, True), (900, 450, True)])
def test_kernel_band_costs_and_path_are_identical_to_numpy_twin(n, radius, integers):
    rng = np.random.default_rng(1000 + n + radius)
    x, y = _series(rng, n, integers)
    want_D = _dtw_band_numpy(x, y, radius, block=64)      # several row blocks, edges included
    got_D = _dtw_band_fast(x, y, radius)
    assert got_D.shape == want_D.shape
    np.testing.assert_array_equal(got_D, want_D)          # every cell, inf off the grid included
    want = _dtw_path(want_D, radius)
    got = _dtw_path_fast(want_D, radius)
    for g, e in zip(got, want):
        np.testing.assert_array_equal(g, e)
    for g, e in zip(_dtw_warp_fast(x, y, radius), _dtw_warp(x, y, radius)):
        np.testing.assert_array_equal(g, e)


def test_kernel_reports_a_band_without_admissible_path():
    D = np.full((20, 8), np.inf)                           # no finite cell: nothing to backtrack
    with pytest.raises(ValueError, match="no admissible predecessor"):
        _dtw_path(D, 4)
    with pytest.raises(ValueError, match="no admissible predecessor"):
        _dtw_path_fast(D, 4)


def test_rating_with_kernel_equals_rating_with_numpy_twin(monkeypatch):
    """The whole rating is unchanged, bit for bit, when the twin replaces the kernel."""
    import validation._iso18571 as iso_module
    from scipy import signal

    rng = np.random.default_rng(77)
    b, a = signal.butter(4, 0.02)
    base = signal.filtfilt(b, a, rng.normal(size=1600))[200:-200] * 30.0
    ref, cmp = base[40:1040], 1.15 * base[23:1023] + 0.05 * rng.normal(size=1000)
    fast = iso18571(ref, cmp)
    monkeypatch.setattr(iso_module, "_dtw_warp_fast", _dtw_warp)
    twin = iso18571(ref, cmp)
    assert fast.success and fast.shift_samples != 0
    assert fast.to_dict() == twin.to_dict()
