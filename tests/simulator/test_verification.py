"""Verification of the filament model against analytic and published solutions.

Reference values: ``../shared/reference/ancf.md`` section 5 (string and moving-string
frequencies, Irvine's elastic catenary, the extensible elastica); tolerances as
in issue 2. Eigen-analyses use the model's analytic Jacobians; time-domain runs
go through ``simulate`` with the scene files in ``data_samples/scenes``.
"""

from pathlib import Path

import numpy as np
import pytest
import tomllib

from simulator._driver import simulate
from simulator._model import solve_static
from simulator._scene import build_model, parse_scene, simulate_scene
from simulator.integrators import IntegratorOptions

SCENES = Path(__file__).resolve().parents[2] / "data_samples" / "scenes"


def _raw(name):
    with open(SCENES / f"{name}.toml", "rb") as fh:
        return tomllib.load(fh)


def _string(n_elements=16, speed=0.0):
    raw = _raw("taut_string")
    raw.pop("initial")
    raw["filament"]["n_elements"] = n_elements
    raw["fixed"][1]["node"] = n_elements + 1
    raw["output"]["nodes"] = []
    raw["transport"] = {"speed_m_s": speed}
    return build_model(parse_scene(raw))


def _eigenfrequencies(model, count=3):
    """Lowest distinct undamped frequencies [Hz] of the linearised (gyroscopic) system."""
    q, v = model.initial_state()
    k, c = model.jacobians(0.0, q, v)
    n = model.n
    minv = np.linalg.inv(model.mass.toarray())
    a = np.block([[np.zeros((n, n)), np.eye(n)], [minv @ k.toarray(), minv @ c.toarray()]])
    w = np.sort(np.abs(np.linalg.eigvals(a).imag))
    w = w[w > 1e-6]
    out = [w[0]]
    for x in w[1:]:
        if x > out[-1] * (1 + 1e-6):
            out.append(x)
    return np.array(out[:count]) / (2 * np.pi)


def _string_constants(model):
    """Physical tension T [N], mass per current length [kg/m], span L [m]."""
    q, v = model.initial_state()
    tension = float(np.mean(model.tension(0.0, q, v)))
    stretch = 1.0 / 0.999
    return tension, model.rho_a_kg_m / stretch, 1.0


def _zero_crossing_frequency(t, y):
    """Frequency [Hz] from linearly interpolated upward zero crossings."""
    y = y - y.mean()
    idx = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    tc = t[idx] - y[idx] * (t[idx + 1] - t[idx]) / (y[idx + 1] - y[idx])
    return (len(tc) - 1) / (tc[-1] - tc[0])


def test_taut_string_frequencies_and_mesh_convergence_order():
    model = _string(16)
    tension, rho_a, span = _string_constants(model)
    c = np.sqrt(tension / rho_a)
    n = np.arange(1, 4)
    # with the (tiny) beam correction sqrt(1 + EI (n pi/L)^2 / T)
    exact = n * c / (2 * span) * np.sqrt(1 + model.ei_N_m2 * (n * np.pi / span)**2 / tension)
    np.testing.assert_allclose(_eigenfrequencies(model), exact, rtol=5e-3)
    np.testing.assert_allclose(_eigenfrequencies(model), exact, rtol=1e-5)   # what it really achieves
    # cubic Hermite elements: eigenvalue error O(h^(2 p)) = O(h^6)
    # (mode 2, 8 -> 16 elements: asymptotic range, above the 1e-9 floor of the reference formula)
    errs = [abs(_eigenfrequencies(_string(ne))[1] / exact[1] - 1) for ne in (8, 16)]
    order = np.log2(errs[0] / errs[1])
    assert 5.5 < order < 6.5, order


def test_taut_string_time_domain_fundamental():
    run = simulate_scene(SCENES / "taut_string.toml")
    assert run.result.status == "finished"
    tension, rho_a, span = _string_constants(run.model)
    exact = np.sqrt(tension / rho_a) / (2 * span)
    mid = run.model.node_coordinates(8)[1]
    q_idx = run.model.free.tolist().index(mid)
    f = _zero_crossing_frequency(run.result.t_s, run.result.q[:, q_idx])
    assert f == pytest.approx(exact, rel=5e-3)


@pytest.mark.parametrize("ratio", [0.0, 0.3, 0.6, 0.9])
def test_moving_string_frequencies(ratio):
    base = _string(16)
    tension, rho_a, span = _string_constants(base)
    c = np.sqrt(tension / rho_a)
    v = ratio * c
    model = _string(16, speed=v * 0.999)        # transport speed in reference length per second
    n = np.arange(1, 4)
    exact = n * np.pi * (c**2 - v**2) / (c * span) / (2 * np.pi)
    np.testing.assert_allclose(_eigenfrequencies(model), exact, rtol=1e-2)
    np.testing.assert_allclose(_eigenfrequencies(model), exact, rtol=5e-4)


def test_moving_string_time_domain_and_supercritical_report():
    raw = _raw("moving_string")
    raw["filament"]["n_elements"] = 8
    raw["fixed"][1]["node"] = 9
    raw["output"]["nodes"] = []
    raw["scene"]["t_end_s"] = 0.25
    run = simulate_scene(parse_scene(raw))
    assert run.result.status == "finished"
    tension, rho_a, span = _string_constants(run.model)
    c = np.sqrt(tension / rho_a)
    v = raw["transport"]["speed_m_s"] / 0.999
    exact = (c**2 - v**2) / (2 * c * span)
    mid = run.model.free.tolist().index(run.model.node_coordinates(4)[1])
    assert _zero_crossing_frequency(run.result.t_s, run.result.q[:, mid]) == pytest.approx(exact, rel=1e-2)
    raw["transport"]["speed_m_s"] = 1.05 * c
    sup = simulate_scene(parse_scene(raw))
    assert sup.result.status == "failed" and sup.result.steps == 0
    assert "supercritical" in sup.result.message and "raise the tension above" in sup.result.message


# Irvine's elastic catenary, S = 0.8 m, L0 = 1 m, rhoA = 0.2 kg/m, EA = 1e4 N (ancf.md 5.2)
CAT_H, CAT_SAG, CAT_SUPPORT = 0.663368511709, 0.265503182441, 1.184237637608


def test_catenary_settles_onto_the_elastic_catenary():
    run = simulate_scene(SCENES / "catenary.toml")
    assert run.result.status == "finished"
    m, t, q, v = run.model, run.result.t_s[-1], run.result.q[-1], run.result.v[-1]
    x, _ = m.full_state(t, q, v)
    assert -m.positions(x)[:, 2].min() == pytest.approx(CAT_SAG, rel=5e-3)
    react = m.reaction_forces(t, q, v).reshape(2, 3)      # both pinned ends
    np.testing.assert_allclose(np.linalg.norm(react, axis=1), CAT_SUPPORT, rtol=5e-3)
    np.testing.assert_allclose(np.abs(react[:, 0]), CAT_H, rtol=5e-3)
    assert run.result.kinetic_J[-1] < 1e-6 * abs(run.result.gravity_J[-1])   # at rest
    # the static solution of the same model is much closer than the tolerance
    stat = solve_static(m)
    xs, _ = m.full_state(0.0, stat.q, 0 * stat.q)
    assert -m.positions(xs)[:, 2].min() == pytest.approx(CAT_SAG, rel=1e-4)
    assert np.linalg.norm(m.reaction_forces(0.0, stat.q, 0 * stat.q)[:3]) == pytest.approx(CAT_SUPPORT, rel=1e-4)


# extensible elastica, Exudyn cantilever setup (ancf.md 5.1): tip displacement [m]
TIP_UX, TIP_UY = -0.508537304340, -1.207239854513


def _cantilever(ne):
    raw = _raw("cantilever")
    raw["filament"]["n_elements"] = ne
    raw["tension"]["node"] = ne + 1
    return build_model(parse_scene(raw))


def _static_tip(ne):
    m = _cantilever(ne)
    res = solve_static(m, load_steps=8)
    assert res.status == "finished", res.message
    x, _ = m.full_state(0.0, res.q, 0 * res.q)
    return m.positions(x)[-1] - [2.0, 0.0, 0.0]


def test_cantilever_tip_static_and_dynamic_with_mesh_order():
    tip = _static_tip(16)
    np.testing.assert_allclose(tip[:2], [TIP_UX, TIP_UY], rtol=1e-2)
    np.testing.assert_allclose(tip[:2], [TIP_UX, TIP_UY], rtol=1e-5)
    errs = [np.linalg.norm(_static_tip(ne)[:2] - [TIP_UX, TIP_UY]) for ne in (2, 4, 8)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.5), orders                    # cubic Hermite: at least h^4
    run = simulate_scene(SCENES / "cantilever.toml")       # sudden load, damped to rest
    assert run.result.status == "finished"
    x, _ = run.model.full_state(run.result.t_s[-1], run.result.q[-1], run.result.v[-1])
    np.testing.assert_allclose(run.model.positions(x)[-1][:2] - [2.0, 0.0], [TIP_UX, TIP_UY], rtol=1e-2)


def _pendulum(ne=4, t_end=0.5, damping=0.0):
    raw = _raw("pendulum")
    raw["filament"].update(n_elements=ne, axial_damping_N_s=damping, bending_damping_N_m2_s=damping * 1e-5)
    raw["scene"]["t_end_s"] = t_end
    return raw


@pytest.mark.parametrize("damping", [0.0, 20.0])
def test_pendulum_energy_balance_closes(damping):
    run = simulate_scene(parse_scene(_pendulum(damping=damping)))
    r = run.result
    assert r.status == "finished"
    total = r.kinetic_J + r.strain_J + r.gravity_J + r.dissipated_J - r.external_work_J
    scale = np.max(np.abs(r.gravity_J - r.gravity_J[0]))     # energy released by the fall
    assert scale > 10.0
    assert np.max(np.abs(total - total[0])) < 1e-3 * scale
    if damping:
        assert r.dissipated_J[-1] > 0.01 * scale             # the damper really took energy
    else:
        assert r.dissipated_J[-1] == 0.0


def test_time_step_convergence_order_rk4_and_generalized_alpha():
    scene = parse_scene(_pendulum(ne=4, t_end=0.1))
    model = build_model(scene)

    def tip(integrator, h, **kw):
        r = simulate(model, t_end_s=0.1, output_dt_s=0.1, integrator=integrator, step_s=h, **kw)
        assert r.status == "finished", r.message
        return r.q[-1]

    ref = tip("rk4", 2.5e-5)
    e_rk = [np.abs(tip("rk4", h) - ref).max() for h in (4e-4, 2e-4)]
    assert 3.6 < np.log2(e_rk[0] / e_rk[1]) < 4.4
    e_ga = [np.abs(simulate(model, t_end_s=0.1, output_dt_s=0.1, options=IntegratorOptions(
        step_s=h, fixed_step=True, spectral_radius=0.9, rtol=1e-10, atol=1e-12)).q[-1] - ref).max()
        for h in (2e-3, 1e-3)]
    assert 1.7 < np.log2(e_ga[0] / e_ga[1]) < 2.3


def test_exact_elimination_and_baumgarte_dae_agree_for_every_integrator():
    """Exact elimination with the consistent mass matrix is the constrained solution
    (unlike zeroing coordinates after an unconstrained solve, ancf.md 0.3a)."""
    tips, drift = {}, {}
    for method in ("eliminate", "baumgarte"):
        for integrator, step in (("rk4", 1e-4), ("dop853", 1e-3), ("generalized-alpha", 1e-3)):
            raw = _pendulum(ne=4, t_end=0.1)
            raw["constraints"] = {"method": method, "baumgarte_alpha_1_s": 20.0, "baumgarte_beta_1_s": 20.0}
            raw["integrator"] = {"name": integrator, "step_s": step, "rtol": 1e-8, "atol": 1e-10}
            run = simulate_scene(parse_scene(raw))
            assert run.result.status == "finished"
            x, _ = run.model.full_state(run.result.t_s[-1], run.result.q[-1], run.result.v[-1])
            tips[method, integrator] = run.model.positions(x)[-1]
            drift[method, integrator] = run.result.constraint_violation_m.max()
    ref = tips["eliminate", "dop853"]
    assert abs(ref[2]) > 0.01                                  # it did fall
    for key, tip in tips.items():
        np.testing.assert_allclose(tip, ref, rtol=0, atol=1e-6, err_msg=str(key))
    assert max(drift.values()) < 1e-9


def test_energy_balance_with_work_of_a_prescribed_motion():
    """A string end driven harmonically in y: the work done by the support reaction
    (booked as external work) balances kinetic + strain energy + dissipation."""
    raw = _raw("taut_string")
    raw.pop("initial")
    raw["scene"]["t_end_s"] = 0.05
    raw["filament"]["axial_damping_N_s"] = 0.5
    raw["fixed"][0]["coordinates"] = ["x", "z"]
    raw["prescribed"] = [{"node": 1, "coordinates": ["y"], "amplitude_m": [2e-3], "frequency_hz": [20.0]}]
    raw["integrator"] = {"name": "generalized-alpha", "step_s": 2.5e-4, "fixed_step": True,
                         "spectral_radius": 1.0}
    r = simulate_scene(parse_scene(raw)).result
    assert r.status == "finished"
    work = np.max(np.abs(r.external_work_J))
    assert work > 1e-3 and r.dissipated_J[-1] > 0
    total = r.kinetic_J + r.strain_J + r.gravity_J + r.dissipated_J - r.external_work_J
    assert np.max(np.abs(total - total[0])) < 1e-3 * work


def test_cantilever_under_self_weight_matches_exudyn_3d_cable():
    """Exudyn ``TestModels/MiniExamples/ObjectANCFCable.py`` (3D cable, 32 elements,
    static): rhoA = 78 kg/m, EA = 1e6 N, EI = 833.33 N m^2, L = 2 m, clamped, gravity;
    stored tip u_x = -0.5013058140308901 m, "converged to 4 digits" (ancf.md 5.6).
    Exudyn's strain is |r'| - 1, ours Green-Lagrange: at 1.5e-3 strain the laws agree
    to about 1e-6."""
    from simulator._loads import Gravity, Restraint
    from simulator._model import FilamentModel
    s = np.linspace(0.0, 2.0, 17)
    m = FilamentModel(np.stack([s, 0 * s, 0 * s], 1), np.tile([1.0, 0, 0], (17, 1)), element_length_m=0.125,
                      rho_a_kg_m=78.0, ea_N=1e6, ei_N_m2=833.33, gravity=Gravity((0.0, -9.81, 0.0)),
                      restraints=[Restraint(0, (0, 1, 2, 3, 4, 5))])
    res = solve_static(m, load_steps=10)
    assert res.status == "finished"
    x, _ = m.full_state(0.0, res.q, 0 * res.q)
    assert m.positions(x)[-1, 0] - 2.0 == pytest.approx(-0.5013058140308901, rel=1e-4)
