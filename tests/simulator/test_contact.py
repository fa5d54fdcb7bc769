"""Contact laws against closed forms: Hertz impact, restitution, friction derivatives."""

import math
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.special import gamma

from simulator._contact import (
    NORMAL_LAWS, ConstantMu, CoulombFriction, FrictionExtrapolationWarning, HertzLankaraniNikravesh,
    HuntCrossley, LinearMu, LinearSpringDashpot, hertz_stiffness, make_normal_law,
)


def _impact(law, m, v0):
    """Point mass m hitting the law's half-space at v0: (max force, contact time, exit speed)."""
    def rhs(t, y):
        f, _, _ = law.evaluate(np.array([y[0]]), np.array([y[1]]))
        return [y[1], -f[0] / m]

    def leave(t, y):
        return y[0] if t > 0 else 1.0
    leave.terminal, leave.direction = True, -1
    sol = solve_ivp(rhs, (0.0, 1.0), [0.0, v0], events=leave, rtol=1e-11, atol=1e-16,
                    max_step=1e-7, dense_output=True)
    tc = sol.t_events[0][0]
    tt = np.linspace(0, tc, 20001)
    delta = sol.sol(tt)
    f = law.evaluate(delta[0], delta[1])[0]
    return f.max(), tc, -sol.y_events[0][0][1]


@pytest.mark.parametrize("K, m, v0", [(3.5e7, 2.2e-7, 4.27), (1.3e7, 4.4e-7, 8.5)])
def test_undamped_hertz_impact_matches_analytic(K, m, v0):
    """Hertz impact: delta_max = (5 m v0^2 / 4K)^(2/5), t_c = 2.9432 delta_max / v0 (Johnson 1985 §11.4)."""
    law = HertzLankaraniNikravesh(stiffness=K, exponent=1.5, restitution=1.0, impact_speed_m_s=v0)
    fmax, tc, vout = _impact(law, m, v0)
    dmax = (5 * m * v0 ** 2 / (4 * K)) ** 0.4
    # exact contact-time coefficient 2 * sqrt(pi) Gamma(2/5) / (5/2)^... closed form:
    coeff = 2 * math.sqrt(math.pi) * gamma(0.4) / gamma(0.9) / 2.5   # = 2.9432
    assert coeff == pytest.approx(2.9432, rel=1e-4)
    assert fmax == pytest.approx(K * dmax ** 1.5, rel=1e-6)
    assert tc == pytest.approx(coeff * dmax / v0, rel=1e-6)
    assert vout == pytest.approx(v0, rel=1e-7)


@pytest.mark.parametrize("cls", [HertzLankaraniNikravesh, HuntCrossley])
def test_hysteresis_restitution_is_second_order_accurate(cls):
    """Both laws are derived to first order in the dissipation, so the rebound
    speed ratio e misses the target c_e by O((1 - c_e)^2): the ratio
    (e - c_e) / (1 - c_e)^2 must tend to a constant as c_e -> 1 (a wrong damping
    factor would leave an O(1 - c_e) error and make the ratio blow up)."""
    m, v0 = 2.2e-7, 4.27
    ratios = []
    for ce in (0.99, 0.98, 0.95):
        law = cls(stiffness=2e7, restitution=ce, impact_speed_m_s=v0)
        e = _impact(law, m, v0)[2] / v0
        assert e == pytest.approx(ce, abs=3 * (1 - ce) ** 2)
        ratios.append((e - ce) / (1 - ce) ** 2)
    assert ratios[0] == pytest.approx(ratios[2], rel=0.1)


def test_restitution_is_exact_only_at_reference_speed():
    """State-only damping: a slower impact than v_ref dissipates less (documented assumption)."""
    m = 2.2e-7
    law = HertzLankaraniNikravesh(stiffness=2e7, restitution=0.9, impact_speed_m_s=4.27)
    e_ref = _impact(law, m, 4.27)[2] / 4.27
    e_slow = _impact(law, m, 1.0)[2] / 1.0
    assert e_slow > e_ref + 0.01


def test_linear_spring_undamped_closed_form():
    k, m, v0 = 1e5, 2.2e-7, 4.27
    law = LinearSpringDashpot(stiffness=k)
    fmax, tc, vout = _impact(law, m, v0)
    assert tc == pytest.approx(math.pi * math.sqrt(m / k), rel=1e-6)
    assert fmax == pytest.approx(v0 * math.sqrt(k * m), rel=1e-6)
    assert vout == pytest.approx(v0, rel=1e-7)


@pytest.mark.parametrize("name", sorted(NORMAL_LAWS))
def test_normal_law_derivatives_match_finite_differences(name):
    rng = np.random.default_rng(3)
    law = make_normal_law(name, stiffness=2e7, exponent=1.5, restitution=0.7,
                          impact_speed_m_s=4.0, damping_N_s_m=0.05)
    d = rng.uniform(1e-7, 5e-6, 50)
    dd = rng.uniform(-1.0, 3.0, 50)
    f, fd, fv = law.evaluate(d, dd)
    h, hv = 1e-12, 1e-6
    fd_num = (law.evaluate(d + h, dd)[0] - law.evaluate(d - h, dd)[0]) / (2 * h)
    fv_num = (law.evaluate(d, dd + hv)[0] - law.evaluate(d, dd - hv)[0]) / (2 * hv)
    clamp = f > 1e-9 * f.max()          # away from the f = 0 clamp kink
    np.testing.assert_allclose(fd[clamp], fd_num[clamp], rtol=1e-5)
    np.testing.assert_allclose(fv[clamp], fv_num[clamp], rtol=1e-5)
    assert np.all(f >= 0)
    off = law.evaluate(-d, dd)
    assert all(np.all(a == 0) for a in off)


def test_hertz_stiffness_in_physics_range():
    """physics.md §4: E* = 1.1-3.1 GPa, R_eff = 71 um -> K = 1.3-3.5e7 N/m^1.5 (2 digits)."""
    rigid = dict(e2_pa=1e30, nu2=0.0, r1_m=71e-6, r2_m=71e-6)
    assert hertz_stiffness(e1_pa=1.1e9, nu1=0.0, **rigid) == pytest.approx(1.3e7, rel=0.05)
    assert hertz_stiffness(e1_pa=3.1e9, nu1=0.0, **rigid) == pytest.approx(3.5e7, rel=0.05)
    # steel (210 GPa, nu 0.3) against PET (nu 0.4) raises E* above E_PET by < 20 %
    soft = hertz_stiffness(e1_pa=2.76e9, nu1=0.4, e2_pa=210e9, nu2=0.3, r1_m=71e-6, r2_m=71e-6)
    assert 1.0 < soft / hertz_stiffness(e1_pa=2.76e9, nu1=0.0, **rigid) < 1.2


def test_friction_force_and_jacobian():
    rng = np.random.default_rng(5)
    mu = LinearMu(mu0=0.32, slope_s_m=-0.05, v_min_m_s=0.0, v_max_m_s=10.0)
    fr = CoulombFriction(mu, regularisation_m_s=0.01)
    v = rng.normal(size=(20, 3)) * 2
    fn = rng.uniform(0.1, 1.0, 20)
    F, J, Jn = fr.evaluate(fn, v)
    speed = np.linalg.norm(v, axis=1)
    # far above v_reg the magnitude is mu(v) f and the force opposes sliding
    np.testing.assert_allclose(np.linalg.norm(F, axis=1), (0.32 - 0.05 * speed) * fn, rtol=1e-4)
    assert np.all(np.einsum("ki,ki->k", F, v) < 0)
    h = 1e-6
    for j in range(3):
        dv = np.zeros(3)
        dv[j] = h
        num = (fr.evaluate(fn, v + dv)[0] - fr.evaluate(fn, v - dv)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, :, j], num, rtol=1e-5, atol=1e-10)
    np.testing.assert_allclose(Jn, F / fn[:, None], rtol=1e-12)


def test_friction_clamps_outside_measured_range_with_one_warning():
    mu = LinearMu(mu0=0.35, slope_s_m=-0.06, v_min_m_s=0.333, v_max_m_s=1.667, source="fit.toml")
    with pytest.warns(FrictionExtrapolationWarning, match="fit.toml"):
        m, dm = mu.evaluate(np.array([53.0, 1.0]))
    assert m[0] == pytest.approx(0.35 - 0.06 * 1.667) and dm[0] == 0.0
    assert m[1] == pytest.approx(0.29) and dm[1] == -0.06
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mu.evaluate(np.array([60.0]))          # warned once only
    assert mu.n_extrapolated == 2
    assert ConstantMu(0.3).evaluate(np.array([1.0, 2.0]))[0].tolist() == [0.3, 0.3]


def test_bad_law_parameters_raise():
    with pytest.raises(ValueError, match="restitution"):
        HertzLankaraniNikravesh(stiffness=1e7, restitution=1.5)
    with pytest.raises(ValueError, match="unknown contact law"):
        make_normal_law("hertz", stiffness=1.0, exponent=1.5, restitution=0.5,
                        impact_speed_m_s=1.0, damping_N_s_m=0.0)
