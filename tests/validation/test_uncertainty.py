"""GCI (Celik et al. 2008), input/experimental uncertainty and the V&V 20 statement."""

import math

import numpy as np
import pytest

from validation import (experimental_uncertainty, grid_convergence, input_uncertainty_from_samples,
                        input_uncertainty_from_sensitivities, validation_statement)


def test_celik_2008_table1_example():
    """Celik et al. (2008) Table 1, column 1: 2-D grids of 18000, 8000, 4500 cells."""
    h = [(1.0 / n) ** 0.5 for n in (18000, 8000, 4500)]
    g = grid_convergence([6.063, 5.972, 5.863], h)
    assert g.status == "ok" and not g.oscillatory
    assert g.r21 == pytest.approx(1.5) and g.r32 == pytest.approx(4.0 / 3.0)
    assert g.p == pytest.approx(1.53, abs=5e-3)            # published to 3 digits
    assert g.phi_ext == pytest.approx(6.1685, abs=5e-5)
    assert g.e_a == pytest.approx(0.015, abs=5e-4)
    assert g.e_ext == pytest.approx(0.017, abs=5e-4)
    assert g.gci_fine == pytest.approx(0.022, abs=5e-4)
    assert g.gci_coarse == pytest.approx(0.0411, abs=5e-4)  # pyGCS README: 4.11 %
    assert g.asymptotic_ratio == pytest.approx(1.015, abs=5e-3)
    assert g.u_num == pytest.approx(g.gci_fine * 6.063 / 2.0)


def test_manufactured_power_law_is_recovered_exactly():
    phi0, c, p = 3.25, -0.8, 2.0
    h = np.array([0.01, 0.017, 0.031])                     # non-constant ratio: q(p) matters
    phi = phi0 + c * h ** p
    g = grid_convergence(phi, h)
    assert g.p == pytest.approx(p, abs=1e-9)
    assert g.phi_ext == pytest.approx(phi0, abs=1e-12)
    # exact power law: GCI32 / (r21^p GCI21) = phi_1 / phi_2 (relative errors use different bases)
    assert g.asymptotic_ratio == pytest.approx(phi[0] / phi[1], abs=1e-9)
    assert g.n_iterations > 1


def test_oscillatory_convergence_is_flagged():
    h = np.array([1.0, 2.0, 4.0]) * 1e-3
    phi = 1.0 + 1e-4 * np.array([1.0, -4.0, 16.0])        # error alternates in sign
    g = grid_convergence(phi, h)
    assert g.oscillatory and g.status == "warning" and "oscillatory" in g.message
    assert g.p == pytest.approx(2.0, abs=1e-9)


def _rk4_damped_oscillator(dt, t_end=0.1, zeta=0.05, fn=25.0):
    w = 2 * np.pi * fn
    f = lambda y: np.array([y[1], -2 * zeta * w * y[1] - w * w * y[0]])  # noqa: E731
    y = np.array([1.0, 0.0])
    for _ in range(int(round(t_end / dt))):
        k1 = f(y)
        k2 = f(y + 0.5 * dt * k1)
        k3 = f(y + 0.5 * dt * k2)
        k4 = f(y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    wd = w * math.sqrt(1 - zeta ** 2)
    exact = math.exp(-zeta * w * t_end) * (math.cos(wd * t_end) + zeta * w / wd * math.sin(wd * t_end))
    return y[0], exact


def test_time_step_gci_bounds_the_true_error_of_rk4():
    """validation.md 3.3: RK4, dt = 0.125/0.25/0.5 ms; observed p near the formal 4."""
    runs = [_rk4_damped_oscillator(dt) for dt in (0.125e-3, 0.25e-3, 0.5e-3)]
    exact = runs[0][1]
    g = grid_convergence([r[0] for r in runs], [0.125e-3, 0.25e-3, 0.5e-3], formal_order=4.0)
    true_rel_error = abs(runs[0][0] - exact) / abs(exact)
    assert 3.0 < g.p < 4.5
    assert true_rel_error < g.gci_fine < 10 * true_rel_error
    assert abs(g.phi_ext - exact) < abs(runs[0][0] - exact)   # extrapolation improves on the fine run


def test_two_grids_need_a_formal_order_and_use_fs_3():
    with pytest.raises(ValueError, match="formal_order"):
        grid_convergence([1.0, 1.1], [1.0, 2.0])
    g = grid_convergence([1.0, 1.03], [1.0, 2.0], formal_order=2.0)
    assert g.safety_factor == 3.0 and g.p == 2.0
    assert g.gci_fine == pytest.approx(3.0 * 0.03 / 3.0)
    assert math.isnan(g.gci_coarse)


def test_degenerate_inputs():
    g = grid_convergence([1.0, 1.0, 1.2], [1.0, 2.0, 4.0])
    assert g.status == "failed" and "equal" in g.message and math.isnan(g.p)
    with pytest.raises(ValueError, match="increase"):
        grid_convergence([1.0, 1.1, 1.2], [2.0, 1.0, 4.0])
    g = grid_convergence([1.0, 1.1, 1.3], [1.0, 2.0, 4.0], formal_order=4.0)
    assert "far from the formal order" in g.message


def test_vv20_statement_illustrative_numbers():
    """validation.md 3.1: S = 0.225, D = 0.210 ms; not resolved at k = 2."""
    u_d = experimental_uncertainty(sd=0.0021 * 10.0, n=100, systematic={"clock": 0.003})
    assert u_d == pytest.approx(math.hypot(0.0021, 0.003), abs=1e-15)
    st = validation_statement(0.225, 0.210, u_num=0.004, u_input=0.006, u_D=u_d, k=2.0,
                              quantity="gap duration", unit="ms", sources={"u_D": "100 events + clock"})
    assert st.E == pytest.approx(0.015, abs=1e-15)
    assert st.u_val == pytest.approx(0.0081, abs=5e-5)
    assert st.interval == pytest.approx((-0.0012, 0.0312), abs=5e-5)
    assert not st.resolved
    text = st.text()
    assert "not resolved" in text and "gap duration" in text and "100 events" in text
    big = validation_statement(0.30, 0.210, u_num=0.004, u_input=0.006, u_D=u_d, unit="ms")
    assert big.resolved and "over-predicts" in big.text()
    with pytest.raises(ValueError, match="u_num"):
        validation_statement(1.0, 1.0, u_num=-1.0, u_input=0.0, u_D=0.0)


def test_input_uncertainty_sensitivity_and_monte_carlo_agree():
    coeffs, u = {"mu": 2.0, "EA_N": -3.0}, {"mu": 0.1, "EA_N": 0.05}
    lin = input_uncertainty_from_sensitivities(coeffs, u)
    assert lin.u == pytest.approx(math.sqrt(0.2 ** 2 + 0.15 ** 2), abs=1e-15)
    assert lin.contributions == pytest.approx({"mu": 0.2, "EA_N": 0.15})
    rng = np.random.default_rng(20)
    x1, x2 = rng.normal(0.3, 0.1, 20000), rng.normal(1.0, 0.05, 20000)
    mc = input_uncertainty_from_samples(2.0 * x1 - 3.0 * x2)   # the same linear model
    assert abs(mc.u - lin.u) < 4 * mc.standard_error
    assert mc.n_samples == 20000 and mc.mean == pytest.approx(0.6 - 3.0, abs=0.01)
    with pytest.raises(ValueError, match="same non-empty keys"):
        input_uncertainty_from_sensitivities({"a": 1.0}, {"b": 1.0})
