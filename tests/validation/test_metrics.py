"""Agreement metrics against closed forms, brute-force references and invariants."""

import numpy as np
import pytest

from validation import (METRICS, NRMSE_NORMS, FrechetMetric, Metric, frechet_distance, nrmse,
                        register_metric, resample_path, russell, sprague_geers, theil_u)

F_HZ = 50.0
OMEGA = 2 * np.pi * F_HZ
# 20 whole periods, both ends included: the trapezoid rule is then exact for
# trigonometric polynomials of these frequencies, so closed forms hold to 1e-12.
T = np.linspace(0.0, 0.4, 4001)


def _sines(a, tau):
    return np.sin(OMEGA * T), a * np.sin(OMEGA * (T - tau))


CASES = [(1.2, 0.0), (0.8, 0.0), (1.0, 0.5e-3), (1.0, 1.46e-3), (1.2, 1.46e-3), (0.5, 3.3e-3)]


@pytest.mark.parametrize("a, tau", CASES)
def test_sprague_geers_russell_theil_closed_forms(a, tau):
    m, c = _sines(a, tau)
    sg = sprague_geers(m, c, t_s=T)
    assert sg.M == pytest.approx(a - 1.0, abs=1e-12)
    assert sg.P == pytest.approx(2 * F_HZ * tau, abs=1e-9)          # P = omega tau / pi
    assert sg.C == pytest.approx(np.hypot(a - 1.0, 2 * F_HZ * tau), abs=1e-9)
    r = russell(m, c, t_s=T)
    m_r = (a * a - 1.0) / a
    rm = np.sign(m_r) * np.log10(1.0 + abs(m_r))
    assert r.RM == pytest.approx(rm, abs=1e-12)
    assert r.RP == pytest.approx(2 * F_HZ * tau, abs=1e-9)
    assert r.RC == pytest.approx(np.sqrt(np.pi / 4 * (rm ** 2 + (2 * F_HZ * tau) ** 2)), abs=1e-9)
    th = theil_u(m, c, t_s=T)
    mse2 = a * a - 2 * a * np.cos(OMEGA * tau) + 1.0                # 2 <(c - m)^2>
    assert th.U == pytest.approx(np.sqrt(mse2) / (a + 1.0), abs=1e-12)
    assert th.UM == pytest.approx(0.0, abs=1e-12)
    assert th.US == pytest.approx((a - 1.0) ** 2 / mse2, abs=1e-9)
    assert th.UC == pytest.approx(1.0 - (a - 1.0) ** 2 / mse2, abs=1e-9)


def test_published_table_values():
    """validation.md section 5.1: A = 1.2, tau = 1.46 ms."""
    m, c = _sines(1.2, 1.46e-3)
    assert sprague_geers(m, c, t_s=T).C == pytest.approx(0.247621, abs=1e-6)
    assert russell(m, c, t_s=T).RC == pytest.approx(0.176625, abs=1e-6)
    # (the table's Theil U, 0.244014, used plain sample means of 1600 samples;
    # the closed form above, 0.243951, is the exact value)


def test_theil_split_sums_to_one_and_isolates_bias():
    rng = np.random.default_rng(11)
    m = rng.normal(size=500)
    c = 0.7 * m + 0.3 * rng.normal(size=500) + 0.2
    th = theil_u(m, c)
    assert th.UM + th.US + th.UC == pytest.approx(1.0, abs=1e-12)
    assert 0.0 < th.U < 1.0
    offset = theil_u(m, m + 0.5)
    assert (offset.UM, offset.US, offset.UC) == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)


def test_russell_is_antisymmetric_in_magnitude():
    m, c = _sines(1.3, 0.7e-3)
    assert russell(m, c, t_s=T).RM == pytest.approx(-russell(c, m, t_s=T).RM, abs=1e-12)
    assert russell(m, c, t_s=T).RP == pytest.approx(russell(c, m, t_s=T).RP, abs=1e-12)


@pytest.mark.parametrize("norm, expected", [
    ("range", 2 * 1.5), ("std", 1.5 / np.sqrt(2)), ("mean", 0.4),
    ("rms", np.sqrt(0.4 ** 2 + 1.5 ** 2 / 2)), ("maxabs", 1.9)])
def test_nrmse_normalisations(norm, expected):
    m = 0.4 + 1.5 * np.sin(OMEGA * T)
    # maxabs of the sampled sine: the grid hits the crests exactly (4001 points, 20 periods)
    b = 0.03
    assert nrmse(m, m + b, t_s=T, norm=norm) == pytest.approx(b / expected, rel=1e-9)
    assert set(NRMSE_NORMS) == {"range", "std", "mean", "rms", "maxabs"}


def test_time_averages_do_not_depend_on_the_sampling():
    rng = np.random.default_rng(5)
    t = np.sort(np.concatenate(([0.0, 0.4], rng.uniform(0.0, 0.4, 30000))))
    m, c = np.sin(OMEGA * t), 1.2 * np.sin(OMEGA * (t - 1e-3))
    sg = sprague_geers(m, c, t_s=t)
    assert sg.M == pytest.approx(0.2, abs=1e-4)
    assert sg.P == pytest.approx(0.1, abs=1e-4)


def test_undefined_metrics_raise_instead_of_nan():
    z = np.zeros(100)
    x = np.ones(100)
    with pytest.raises(ValueError, match="identically zero"):
        sprague_geers(z, x)
    with pytest.raises(ValueError, match="range"):
        nrmse(x, z, norm="range")
    with pytest.raises(ValueError, match="norm"):
        nrmse(x, z, norm="iqr")
    with pytest.raises(ValueError, match="same length"):
        theil_u(x, x[:-1])
    with pytest.raises(ValueError, match="non-finite"):
        russell(np.r_[x[:-1], np.nan], x)
    with pytest.raises(ValueError, match="increasing"):
        sprague_geers(x, x, t_s=np.r_[np.arange(99.0), 5.0])


def _frechet_bruteforce(p, q):
    n, k = len(p), len(q)
    ca = np.empty((n, k))
    for i in range(n):
        for j in range(k):
            d = np.linalg.norm(p[i] - q[j])
            if i == 0 and j == 0:
                ca[i, j] = d
            elif i == 0:
                ca[i, j] = max(d, ca[i, j - 1])
            elif j == 0:
                ca[i, j] = max(d, ca[i - 1, j])
            else:
                ca[i, j] = max(d, min(ca[i - 1, j], ca[i - 1, j - 1], ca[i, j - 1]))
    return ca[-1, -1]


@pytest.mark.parametrize("n, k", [(1, 1), (1, 6), (7, 1), (9, 23), (31, 12), (40, 40)])
def test_frechet_matches_textbook_recursion(n, k):
    rng = np.random.default_rng(100 + n * k)
    p, q = rng.normal(size=(n, 2)), rng.normal(size=(k, 2))
    assert frechet_distance(p, q, n_points=None) == _frechet_bruteforce(p, q)


def test_frechet_of_offset_and_resampled_paths():
    s = np.linspace(0.0, 1.0, 37)
    p = np.column_stack((s, 0.1 * np.sin(6 * s)))
    rng = np.random.default_rng(7)
    s2 = np.sort(np.concatenate(([0.0, 1.0], rng.uniform(0, 1, 400))))  # other vertices, same geometry
    q = np.column_stack((s2, 0.1 * np.sin(6 * s2)))
    h = np.linalg.norm(np.diff(resample_path(p, 2000), axis=0), axis=1).max()
    # same geometry: the continuous distance is ~0 (chords differ by < 1e-4)
    assert frechet_distance(p, q) < h + 1e-4
    # a rigid offset of 0.02 perpendicular to a straight path gives exactly 0.02
    line = np.column_stack((s, 0 * s))
    assert frechet_distance(line, line + [0.0, 0.02]) == pytest.approx(0.02, abs=1e-12)
    # direction matters: the reversed path is as far as its ends
    assert frechet_distance(line, line[::-1]) == pytest.approx(1.0, abs=1e-12)


def test_resample_path_spacing_and_errors():
    p = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
    r = resample_path(p, 31)
    assert np.allclose(np.linalg.norm(np.diff(r, axis=0), axis=1), 0.1)
    with pytest.raises(ValueError, match="zero length"):
        resample_path(np.zeros((5, 2)), 10)


def test_registry_contract():
    assert {"nrmse", "sprague-geers", "russell", "theil", "frechet", "iso18571"} <= set(METRICS)
    m, c = _sines(1.1, 0.2e-3)
    for name, cls in METRICS.items():
        assert issubclass(cls, Metric)
        if cls.kind == "series":
            out = cls().evaluate(m, c, t_s=T)
            assert tuple(out) == cls.keys
            assert all(np.isfinite(v) for v in out.values())
    line = np.column_stack((T, 0.5 * T))  # the end points, 0.01 apart, must be matched
    assert FrechetMetric(n_points=500).evaluate(line, line + [0.0, 0.01])["frechet"] == pytest.approx(
        0.01, abs=1e-12)

    class NotAMetric:
        name, keys = "x", ("x",)

    with pytest.raises(TypeError, match="Metric subclass"):
        register_metric(NotAMetric)
    with pytest.raises(ValueError, match="n_points"):
        FrechetMetric(n_points=1)
