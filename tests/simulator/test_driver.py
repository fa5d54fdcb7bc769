"""simulate(): output sampling, energy bookkeeping, failures that keep their partial output."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from filwind import UserError
from simulator import IntegratorOptions, simulate
from simulator._driver import output_times

from _systems import LinearSystem, Pendulum, forced_oscillator, oscillator, spring_chain


def test_output_times_land_exactly_on_the_grid_and_end():
    assert np.array_equal(output_times(1.0, 0.25), [0.0, 0.25, 0.5, 0.75, 1.0])
    t = output_times(1.0, 0.3)
    assert np.allclose(t, [0.0, 0.3, 0.6, 0.9, 1.0]) and t[-1] == 1.0
    assert output_times(0.0142, 2.5e-4).size == 58  # 0.0142 = 56.8 dt -> 57 grid points + end


@pytest.mark.parametrize("name, opts", [
    ("rk4", IntegratorOptions(step_s=1e-3)),
    ("generalized-alpha", IntegratorOptions(step_s=1e-3, fixed_step=True)),
    ("generalized-alpha", IntegratorOptions(rtol=1e-7, atol=1e-9)),
    ("rk45", IntegratorOptions(rtol=1e-8, atol=1e-10)),
    ("dop853", IntegratorOptions(rtol=1e-8, atol=1e-10)),
])
def test_output_sampling_independent_of_the_step(name, opts):
    """Samples at t = k dt off the step grid match the exact solution to the method's own
    accuracy, and the output grid does not change the steps taken (bit-identical end)."""
    system = forced_oscillator()
    res = simulate(system, t_end_s=2.0, output_dt_s=0.0137, integrator=name, options=opts)
    assert res.success, res.message
    assert np.array_equal(res.t_s, output_times(2.0, 0.0137))
    q_ex, v_ex = system.exact(res.t_s)
    bound = {"rk4": 1e-10, "generalized-alpha": 2e-5, "rk45": 1e-7, "dop853": 1e-7}[name]
    assert np.abs(res.q - q_ex).max() <= bound
    assert np.abs(res.v - v_ex).max() <= 10 * bound
    coarse = simulate(system, t_end_s=2.0, output_dt_s=0.5, integrator=name, options=opts)
    assert coarse.steps == res.steps
    assert np.array_equal(coarse.q[-1], res.q[-1])


def test_step_refinement_does_not_move_output_instants():
    system = oscillator()
    a = simulate(system, t_end_s=1.0, output_dt_s=0.01, integrator="rk4", step_s=1e-3)
    b = simulate(system, t_end_s=1.0, output_dt_s=0.01, integrator="rk4", step_s=1e-3 / 3)
    assert np.array_equal(a.t_s, b.t_s)
    assert np.abs(a.q - b.q).max() <= 1e-9


@pytest.mark.parametrize("name", ["rk4", "generalized-alpha", "rk45"])
def test_runs_are_deterministic(name):
    system = spring_chain(6, c=0.5, seed=3)
    kw = dict(t_end_s=0.05, output_dt_s=1e-3, integrator=name, step_s=1e-4)
    a, b = simulate(system, **kw), simulate(system, **kw)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.v, b.v)
    assert (a.steps, a.rhs_evals, a.newton_iterations) == (b.steps, b.rhs_evals, b.newton_iterations)


def test_energy_balance_closes_with_damping_and_external_work():
    """Damped, driven oscillator: kinetic + strain + dissipated - external work stays constant
    to the O(h^2) accuracy of the trapezoidal work integral (here 1e-6 of the energy)."""
    system = forced_oscillator(zeta=0.1, F=5.0)
    res = simulate(system, t_end_s=5.0, output_dt_s=0.01, integrator="rk4", step_s=5e-4)
    assert res.success
    assert np.all(np.diff(res.dissipated_J) >= 0.0)
    assert res.dissipated_J[-1] > 0.1 * res.kinetic_J.max()  # the balance is not trivially closed
    assert abs(res.external_work_J[-1]) > 0.0
    assert res.energy_drift() <= 1e-6
    frame = res.energy_frame()
    assert list(frame.columns) == ["t_s", "kinetic_J", "strain_J", "gravity_J", "dissipated_J",
                                   "external_work_J"]
    assert len(frame) == res.t_s.size


def test_recorder_is_called_at_every_output_instant():
    seen = []
    res = simulate(oscillator(), t_end_s=0.5, output_dt_s=0.05, integrator="rk4", step_s=0.003,
                   recorder=lambda t, q, v: seen.append((t, q.copy())))
    assert [t for t, _ in seen] == list(res.t_s)
    assert np.allclose(np.array([q for _, q in seen]), res.q)


# --- failures --------------------------------------------------------------------------

@pytest.mark.parametrize("fp", ["raise", "ignore"], ids=["fp-exception", "nan"])
def test_divergence_stops_with_time_reason_and_partial_output(fp):
    """RK4 at 10x its stability limit (omega_max ~ 2000 rad/s, limit ~1.4 ms) on a spring
    chain: status failed, message with the time and the reason, every stored sample finite."""
    system = spring_chain(8)
    with np.errstate(all=fp, under="ignore"):
        res = simulate(system, t_end_s=1.0, output_dt_s=1e-3, integrator="rk4", step_s=1.4e-2)
    assert res.status == "failed" and not res.success
    assert "diverged" in res.message and "t = " in res.message
    assert "explicit stability limit" in res.message
    assert 1 <= res.t_s.size < output_times(1.0, 1e-3).size
    for arr in (res.q, res.v, res.kinetic_J, res.strain_J, res.dissipated_J):
        assert np.all(np.isfinite(arr))
    assert res.steps >= 1


class _BlowsUpAt(LinearSystem):
    """Unit oscillator whose force is NaN from t = 0.5 s: no step can get past it."""

    def force(self, t, q, v):
        return super().force(t, q, v) + (np.nan if t > 0.5 else 0.0)


def test_newton_failure_at_minimum_step_is_reported():
    system = _BlowsUpAt([[1.0]], [[0.0]], [[1.0]], [1.0], [0.0])
    with np.errstate(invalid="ignore"):
        res = simulate(system, t_end_s=1.0, output_dt_s=0.01, integrator="generalized-alpha",
                       options=IntegratorOptions(step_s=1e-2, min_step_s=1e-8))
    assert res.status == "failed"
    assert "Newton failed to converge at the minimum step" in res.message
    t_stop = float(res.message.split("t = ")[1].split(" s")[0])
    assert 0.5 - 1e-6 <= t_stop <= 0.5
    assert res.t_s.size in (50, 51) and res.t_s[-1] <= 0.5
    assert res.rejected_steps >= 20  # halved from 1e-2 down past 1e-8


def test_step_size_collapse_is_reported():
    res = simulate(_BlowsUpAt([[1.0]], [[0.0]], [[1.0]], [1.0], [0.0]), t_end_s=1.0,
                   output_dt_s=0.1, integrator="rk45", options=IntegratorOptions(min_step_s=1e-3))
    assert res.status == "failed"
    assert "stopped at t = " in res.message


@pytest.mark.parametrize("name, opts", [
    ("generalized-alpha", IntegratorOptions(step_s=1e-3, fixed_step=True, min_step_s=1e-7)),
    ("gauss-legendre", IntegratorOptions(step_s=1e-3, min_step_s=1e-7)),
])
def test_fixed_step_newton_failure_substeps_then_reports(name, opts):
    system = _BlowsUpAt([[1.0]], [[0.0]], [[1.0]], [1.0], [0.0])
    with np.errstate(invalid="ignore"):
        res = simulate(system, t_end_s=1.0, output_dt_s=0.01, integrator=name, options=opts)
    assert res.status == "failed"
    assert "substeps of the fixed step down to integrator.min_step_s" in res.message
    assert res.t_s[-1] == pytest.approx(0.5)
    assert res.rejected_steps >= 10  # 1e-3 halved past 1e-7


@pytest.mark.parametrize("name, opts", [
    ("generalized-alpha", IntegratorOptions(step_s=3e-4, fixed_step=True)),
    ("gauss-legendre", IntegratorOptions(step_s=3e-4)),
])
def test_fixed_step_recovers_from_an_impulsive_start(name, opts):
    """Steel cantilever under a suddenly applied tip load 3 EI/L^2: Newton fails on the
    first full step (the predictor leaves the linear range); substeps recover and the
    tip, which moves 0.6 m in 6 ms, agrees with adaptive generalised-alpha (rtol 1e-8)
    to 1e-3 L (generalised-alpha's second-order error at this step is ~4e-4 L)."""
    from simulator._bench_work_precision import CASES
    from simulator._scene import build_model, parse_scene

    raw = CASES["cantilever"].raw(4)
    model = build_model(parse_scene(raw))
    res = simulate(model, t_end_s=6e-3, output_dt_s=3e-3, integrator=name, options=opts)
    assert res.success, res.message
    assert res.rejected_steps >= 1
    ref = simulate(model, t_end_s=6e-3, output_dt_s=3e-3, integrator="generalized-alpha",
                   rtol=1e-8, atol=1e-10)
    tip = [model.positions(model.full_state(r.t_s[-1], r.q[-1], r.v[-1])[0])[-1] for r in (res, ref)]
    assert np.linalg.norm(tip[0] - tip[1]) <= 1e-3 * 2.0


def test_wall_limit_returns_partial_result():
    res = simulate(spring_chain(8), t_end_s=10.0, output_dt_s=1e-3, integrator="rk4",
                   step_s=1e-5, max_wall_s=0.05)
    assert res.status == "failed" and "wall-time limit" in res.message
    assert 0 < res.t_s[-1] < 10.0


@pytest.mark.parametrize("kw, match", [
    (dict(t_end_s=-1.0), r"simulation\.t_end_s: must be a positive finite number"),
    (dict(output_dt_s=0.0), r"simulation\.output_dt_s"),
    (dict(max_wall_s=float("nan")), r"simulation\.max_wall_s"),
    (dict(integrator="euler"), r"integrator\.name: unknown integrator"),
    (dict(rtol=5.0), r"integrator\.rtol"),
])
def test_bad_arguments_raise_user_error(kw, match):
    args = dict(t_end_s=1.0, output_dt_s=0.1) | kw
    with pytest.raises(UserError, match=match):
        simulate(oscillator(), **args)


def test_constraint_violation_recorded_for_constrained_systems():
    res = simulate(Pendulum(baumgarte=(0.0, 0.0)), t_end_s=2.0, output_dt_s=0.1,
                   integrator="rk4", step_s=2e-2)
    assert res.constraint_violation_m.shape == res.t_s.shape
    assert res.constraint_violation_m[0] == pytest.approx(0.0, abs=1e-15)
    assert res.max_constraint_violation > 0.0
    assert simulate(oscillator(), t_end_s=0.1, output_dt_s=0.1, integrator="rk4",
                    step_s=0.01).max_constraint_violation == 0.0


def test_energy_off_skips_bookkeeping_without_changing_the_trajectory():
    calls = {"power": 0}
    system = forced_oscillator()
    power = system.power

    def counted(t, q, v):
        calls["power"] += 1
        return power(t, q, v)

    system.power = counted
    on = simulate(system, t_end_s=0.5, output_dt_s=0.05, integrator="rk4", step_s=1e-2)
    n_on = calls["power"]
    off = simulate(system, t_end_s=0.5, output_dt_s=0.05, integrator="rk4", step_s=1e-2,
                   energy=False)
    assert calls["power"] == n_on and n_on > on.steps
    assert np.array_equal(on.q, off.q)
    assert np.all(np.isnan(off.kinetic_J)) and np.isnan(off.energy_drift())
