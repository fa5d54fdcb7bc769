"""Integrators against analytic solutions: order, energy, spectral radius, constraints."""

from __future__ import annotations

import numpy as np
import pytest

from filwind import UserError
from simulator import INTEGRATORS, IntegratorOptions, get_integrator, simulate
from simulator.integrators import GeneralizedAlpha

from _systems import Pendulum, forced_oscillator, oscillator, spring_chain, two_scale


def _fixed(name, h, rho=0.8):
    if name in ("rk4", "gauss-legendre"):
        return IntegratorOptions(step_s=h)
    return IntegratorOptions(step_s=h, fixed_step=True, spectral_radius=rho)


def _observed_order(system, name, steps, *, t_end, rho=0.8):
    errors = []
    for h in steps:
        res = simulate(system, t_end_s=t_end, output_dt_s=0.1, integrator=name,
                       options=_fixed(name, h, rho))
        assert res.success, res.message
        q_ex, _ = system.exact(res.t_s)
        errors.append(np.abs(res.q - q_ex).max())  # max over the output grid
    slope = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    return slope, errors


# --- registry and options -----------------------------------------------------------------

def test_registry_names_and_default_first():
    assert list(INTEGRATORS)[0] == "generalized-alpha"
    assert {"rk4", "rk45", "dop853", "generalized-alpha"} <= set(INTEGRATORS)
    assert get_integrator("rk4").name == "rk4"
    assert get_integrator(GeneralizedAlpha) is GeneralizedAlpha


def test_unknown_integrator_names_field_and_choices():
    with pytest.raises(UserError, match=r"integrator\.name: unknown integrator; choose one of "
                                        r"\['dop853', 'gauss-legendre', 'generalized-alpha', 'rk4', "
                                        r"'rk45'\] "
                                        r"\(got 'rk5'\)"):
        get_integrator("rk5")


@pytest.mark.parametrize("kwargs, match", [
    ({"rtol": 0.0}, r"integrator\.rtol: must lie in \(0, 1\)"),
    ({"atol": -1.0}, r"integrator\.atol: must be positive"),
    ({"step_s": -1e-5}, r"integrator\.step_s: must be a positive"),
    ({"spectral_radius": 1.5}, r"integrator\.spectral_radius: must lie in \[0, 1\]"),
    ({"fixed_step": True}, r"integrator\.step_s: is required"),
    ({"newton_max_iter": 0}, r"integrator\.newton_max_iter"),
])
def test_options_are_validated_at_the_boundary(kwargs, match):
    with pytest.raises(UserError, match=match):
        IntegratorOptions(**kwargs)


def test_rk4_needs_a_step():
    with pytest.raises(UserError, match=r"integrator\.step_s: rk4 is a fixed-step method"):
        simulate(oscillator(), t_end_s=1.0, output_dt_s=0.1, integrator="rk4")


# --- convergence order (analytic reference, asserted within +-0.3) ---------------------

@pytest.mark.parametrize("make", [oscillator, forced_oscillator], ids=["free", "forced-damped"])
def test_rk4_is_fourth_order(make):
    slope, errors = _observed_order(make(), "rk4", [1 / 40, 1 / 80, 1 / 160], t_end=2.0)
    assert abs(slope - 4.0) <= 0.3, (slope, errors)


@pytest.mark.parametrize("make", [oscillator, forced_oscillator], ids=["free", "forced-damped"])
def test_gauss_legendre_is_fourth_order(make):
    slope, errors = _observed_order(make(), "gauss-legendre", [1 / 20, 1 / 40, 1 / 80], t_end=2.0)
    assert abs(slope - 4.0) <= 0.3, (slope, errors)


def test_gauss_legendre_conserves_quadratic_energy_without_damping_stiff_modes():
    """Symplectic collocation: the energy of an undamped linear chain is a quadratic
    invariant, conserved at the steps to round-off even at omega_max h = 10 (no damping
    of the stiff mode, unlike generalised-alpha with rho_inf < 1)."""
    system = spring_chain(8)
    res = simulate(system, t_end_s=0.5, output_dt_s=5e-3, integrator="gauss-legendre",
                   step_s=5e-3)
    bal = res.energy_balance_J
    assert np.abs(bal - bal[0]).max() <= 1e-11 * bal[0]
    damped = simulate(system, t_end_s=0.5, output_dt_s=5e-3, integrator="generalized-alpha",
                      options=_fixed("generalized-alpha", 5e-3, rho=0.5))
    assert damped.energy_balance_J[-1] < 0.9 * bal[0]


def test_gauss_legendre_refuses_kept_constraints():
    with pytest.raises(UserError, match=r"integrator\.name: gauss-legendre does not handle kept"):
        simulate(Pendulum(), t_end_s=0.1, output_dt_s=0.1, integrator="gauss-legendre",
                 step_s=0.01)


@pytest.mark.parametrize("rho", [1.0, 0.8, 0.5])
@pytest.mark.parametrize("make", [oscillator, forced_oscillator], ids=["free", "forced-damped"])
def test_generalized_alpha_is_second_order(make, rho):
    slope, errors = _observed_order(make(), "generalized-alpha", [1 / 100, 1 / 200, 1 / 400],
                                    t_end=2.0, rho=rho)
    assert abs(slope - 2.0) <= 0.3, (slope, errors)


@pytest.mark.parametrize("name", ["rk45", "dop853", "generalized-alpha"])
def test_adaptive_error_follows_tolerance(name):
    """Global error over 4 periods of a unit oscillator against the exact solution.

    Local error control: the explicit pairs reach a global error below 1e3 tol; the
    second-order implicit method's global (phase) error grows like N h^2 with
    h ~ tol^(1/3), i.e. like tol^(2/3), bounded here by 30 tol^(2/3). A 1000x tighter
    tolerance must cut the error at least 30x (tol^(2/3) predicts 100x).
    """
    system = oscillator()
    errs = []
    for tol in (1e-5, 1e-8):
        res = simulate(system, t_end_s=4.0, output_dt_s=0.05, integrator=name, rtol=tol, atol=tol)
        assert res.success, res.message
        q_ex, _ = system.exact(res.t_s)
        err = np.abs(res.q - q_ex).max()
        bound = 30 * tol ** (2 / 3) if name == "generalized-alpha" else 1e3 * tol
        assert err <= bound, (tol, err)
        errs.append(err)
    assert errs[1] < errs[0] / 30


# --- generalised-alpha: energy and spectral radius -------------------------------------

def test_generalized_alpha_rho1_conserves_linear_energy():
    """rho_inf = 1 is the trapezoidal (average-acceleration) rule: energy of an undamped
    linear system is conserved at the step points to round-off, and in the interpolated
    output to O(h^2) or better (asserted via the ratio between h and h/2)."""
    system = spring_chain(8)  # omega_max ~ 2000 rad/s; omega_max h = 1 and 0.5
    drift = []
    for h in (5e-4, 2.5e-4):
        res = simulate(system, t_end_s=0.5, output_dt_s=1e-3, integrator="generalized-alpha",
                       options=_fixed("generalized-alpha", h, rho=1.0))
        bal = res.energy_balance_J
        assert np.abs(bal - bal[0]).max() <= 1e-10 * bal[0]
        off = simulate(system, t_end_s=0.5, output_dt_s=1.37e-3, integrator="generalized-alpha",
                       options=_fixed("generalized-alpha", h, rho=1.0))
        drift.append(off.energy_drift())
    assert drift[1] <= drift[0] / 3.0, drift


@pytest.mark.parametrize("rho", [0.5, 0.8, 1.0])
def test_generalized_alpha_spectral_radius_at_infinity(rho):
    """A mode with omega h = 1e4 shrinks by rho_inf per step (Jordan-block growth n/(n-1)
    makes the measured ratio over steps 40..80 exceed rho by at most ~2 %)."""
    system = oscillator(omega=1e4, q0=1.0)
    solver = GeneralizedAlpha(system, 0.0, *system.initial_state(), t_bound=100.0,
                              options=IntegratorOptions(step_s=1.0, fixed_step=True,
                                                        spectral_radius=rho))
    amp = []
    for _ in range(80):
        ok, msg = solver.step()
        assert ok, msg
        amp.append(np.hypot(solver.q[0], solver.v[0] / 1e4))
    ratio = (amp[79] / amp[39]) ** (1 / 40)
    assert rho - 0.005 <= ratio <= rho * 1.02 + 0.005, ratio


def test_generalized_alpha_damps_fast_mode_keeps_slow_mode():
    """Two-scale system: slow mode (omega h = 0.006) within 1e-3 of the exact solution,
    the fast one (omega h = 63) removed by numerical dissipation with rho_inf = 0.6."""
    system = two_scale()
    res = simulate(system, t_end_s=1.0, output_dt_s=0.01, integrator="generalized-alpha",
                   options=_fixed("generalized-alpha", 1e-3, rho=0.6))
    q_ex, _ = system.exact(res.t_s)
    assert np.abs(res.q[:, 0] - q_ex[:, 0]).max() <= 1e-3
    # the fast coordinate follows the quasi-static coupling -c ws^2 q0 / wf^2 after a few steps
    quasi = -0.1 * (2 * np.pi) ** 2 * res.q[50:, 0] / (2 * np.pi * 1e4) ** 2
    assert np.abs(res.q[50:, 1] - quasi).max() <= 1e-3 * 1e-6


def test_explicit_rk4_on_two_scale_needs_the_fast_step():
    """Same two-scale system: RK4 beyond 2.83/omega_fast diverges (stopped by the driver)."""
    res = simulate(two_scale(), t_end_s=1.0, output_dt_s=0.01, integrator="rk4", step_s=1e-3)
    assert res.status == "failed"
    assert np.all(np.isfinite(res.q))


# --- constraints -------------------------------------------------------------------------

def test_baumgarte_keeps_pendulum_constraint_drift_bounded():
    """RK4 at h = 20 ms over 20 s: without stabilisation the drift grows (last half > 2x
    first half); with alpha = beta = 5/s it stays below 2e-6 m and does not grow."""
    free = simulate(Pendulum(baumgarte=(0.0, 0.0)), t_end_s=20.0, output_dt_s=0.05,
                    integrator="rk4", step_s=2e-2)
    stab = simulate(Pendulum(baumgarte=(5.0, 5.0)), t_end_s=20.0, output_dt_s=0.05,
                    integrator="rk4", step_s=2e-2)
    half = free.t_s.size // 2
    c_free, c_stab = free.constraint_violation_m, stab.constraint_violation_m
    assert c_free[half:].max() > 2.0 * c_free[:half].max()
    assert stab.max_constraint_violation <= 2e-6
    assert c_stab[half:].max() <= 1.5 * c_stab[:half].max()
    ref = Pendulum().exact(stab.t_s)
    assert np.abs(stab.q - ref).max() <= 2e-4


@pytest.mark.parametrize("name", ["generalized-alpha", "rk45", "dop853"])
def test_pendulum_trajectory_and_constraint(name):
    system = Pendulum()
    res = simulate(system, t_end_s=3.0, output_dt_s=0.01, integrator=name, rtol=1e-7, atol=1e-7)
    assert res.success, res.message
    assert np.abs(res.q - system.exact(res.t_s)).max() <= 1e-3
    # index-3 generalised-alpha: positions on the constraint to the Newton tolerance;
    # explicit pairs: Baumgarte drift of the order of the tolerance
    assert res.max_constraint_violation <= 1e-5


# --- the paper's filament: a representative subset of `filwind bench stability` ------------

def _filament(**kw):
    from simulator._bench_work_precision import filament_scene
    from simulator._scene import build_model, parse_scene

    kw.setdefault("n_elements", 8)
    raw = filament_scene(t_end_s=kw.pop("t_end_s", 2e-3), output_dt_s=2.5e-4, **kw)
    return raw, build_model(parse_scene(raw))


def test_filament_rk4_far_above_explicit_limit_stops_with_diagnostic():
    raw, model = _filament()
    h = 10 * 2.8 / model.max_frequency_estimate()
    res = simulate(model, t_end_s=2e-3, output_dt_s=2.5e-4, integrator="rk4", step_s=h)
    assert res.status == "failed" and "explicit stability limit" in res.message
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.kinetic_J))


def test_filament_generalized_alpha_100x_explicit_limit():
    """E = 15 GPa, 8 elements: explicit limit ~3 us; generalised-alpha at 200 us completes with a
    bounded energy balance (numerical dissipation only: no growth above 1e-9 relative)."""
    raw, model = _filament(youngs_modulus_Pa=15e9, t_end_s=5e-3)
    h_lim = 2.8 / model.max_frequency_estimate()
    h = 2e-4
    assert h > 50 * h_lim
    res = simulate(model, t_end_s=5e-3, output_dt_s=2.5e-4, integrator="generalized-alpha",
                   options=IntegratorOptions(step_s=h, fixed_step=True))
    assert res.success, res.message
    bal = res.energy_balance_J
    assert np.max(bal - bal[0]) <= 1e-9 * bal[0] + 1e-18
    assert res.energy_drift() <= 1e-2


def test_filament_stiff_kelvin_voigt_damping():
    """alpha = eta/E = 1e-2 s puts an eigenvalue ~ -alpha omega_max^2 on the real axis: RK4 at
    the undamped limit diverges, generalised-alpha (adaptive) completes and dissipates."""
    from simulator._bench_work_precision import AREA, E_POY

    raw, model = _filament(axial_damping_N_s=1e-2 * E_POY * AREA)
    h = 0.9 * 2.8 / model.max_frequency_estimate()
    rk4 = simulate(model, t_end_s=2e-3, output_dt_s=2.5e-4, integrator="rk4", step_s=h)
    assert rk4.status == "failed" and "diverged" in rk4.message
    ga = simulate(model, t_end_s=2e-3, output_dt_s=2.5e-4, integrator="generalized-alpha")
    assert ga.success, ga.message
    assert ga.dissipated_J[-1] > 0.0 and ga.energy_drift() <= 1e-3


def test_filament_slack_span_completes():
    raw, model = _filament(tension_N=0.0)
    res = simulate(model, t_end_s=2e-3, output_dt_s=2.5e-4, integrator="generalized-alpha")
    assert res.success, res.message
    assert np.all(np.isfinite(res.q))


def test_supercritical_span_is_refused_with_reason():
    from simulator._scene import parse_scene, simulate_scene
    from simulator._bench_work_precision import filament_scene

    run = simulate_scene(parse_scene(filament_scene(n_elements=4, t_end_s=1e-3,
                                                    output_dt_s=2.5e-4, speed_ratio=1.2)))
    assert run.result.status == "failed" and "supercritical" in run.result.message
