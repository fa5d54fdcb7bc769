"""FilamentModel assembly: protocol, Jacobians, elimination vs Baumgarte, loads, component API."""

import numpy as np
import pytest
import scipy.linalg as sla

from simulator._loads import EndTension, Gravity, HarmonicMotion, Restraint, TransportSpeed
from simulator._model import FilamentModel, solve_static
from simulator._system import ForceComponent, MechanicalSystem

from _differences import force_differences


def _model(rng, *, ne=5, method="eliminate", speed=0.0, ramp=0.0, motions=True, components=(),
           gravity=True):
    l = 0.2
    s = np.linspace(0.0, ne * l, ne + 1)
    pos = np.stack([s, 0.02 * np.sin(3 * s), 0.01 * s**2], 1) + 0.002 * rng.normal(size=(ne + 1, 3))
    slope = np.tile([1.001, 0.0, 0.0], (ne + 1, 1)) + 0.01 * rng.normal(size=(ne + 1, 3))
    mot = [HarmonicMotion(0, (0, 2), (1e-3, 2e-3), (30.0, 45.0), (0.3, 1.0))] if motions else []
    return FilamentModel(
        pos, slope, element_length_m=l, rho_a_kg_m=0.05, ea_N=200.0, ei_N_m2=1e-3,
        axial_damping_N_s=0.5, bending_damping_N_m2_s=1e-5, radius_m=1e-3,
        gravity=Gravity((0.0, 0.0, -9.81)) if gravity else None,
        transport=TransportSpeed(speed, ramp), restraints=[Restraint(ne, (0, 1, 2))],
        motions=mot, components=list(components), constraint_method=method, baumgarte=(5.0, 5.0))


def _state(model, rng, t):
    q0, v0 = model.initial_state()
    q = q0 + 1e-3 * rng.normal(size=q0.shape)
    v = 0.05 * rng.normal(size=v0.shape)
    if model.n_constraints:  # put the state on the constraint manifold
        val, vel, _ = model._prescribed(t)
        q[model.kinematic], v[model.kinematic] = val, vel
    return q, v


class _PointSpring(ForceComponent):
    """Spring from the middle of element 2 to a fixed anchor; no analytic Jacobian."""

    name = "spring"

    def bind(self, model):
        super().bind(model)
        self.anchor = np.array([0.5, 0.1, -0.05])

    def add_force(self, t, q, v, Q):
        kin = self.model.evaluate([2], [0.4], q, v, t)
        f = 30.0 * (self.anchor - kin.position) - 0.2 * kin.velocity
        self.model.add_point_forces(Q, [2], [0.4], f)


def test_model_implements_the_protocol_and_counts_coordinates():
    m = _model(np.random.default_rng(0))
    assert isinstance(m, MechanicalSystem)
    assert m.n == 6 * 6 - 5 and m.n_constraints == 0
    mb = _model(np.random.default_rng(0), method="baumgarte")
    assert mb.n == 36 and mb.n_constraints == 5
    assert mb.constraint_jacobian(0.0, mb.initial_state()[0]).shape == (5, 36)


@pytest.mark.parametrize("speed,ramp", [(0.0, 0.0), (4.0, 0.0), (4.0, 0.05)])
def test_jacobians_match_central_differences(speed, ramp):
    rng = np.random.default_rng(1)
    comps = [EndTension(0, 2.0, sign=-1.0), _PointSpring()]
    m = _model(rng, speed=speed, ramp=ramp, components=comps)
    t = 0.02
    q, v = _state(m, rng, t)
    kq, kv = m.jacobians(t, q, v)
    for mat, fd in zip((kq.toarray(), kv.toarray()), force_differences(m, t, q, v)):
        np.testing.assert_allclose(mat, fd, rtol=0, atol=2e-6 * abs(fd).max())
    if speed:
        asym = kv.toarray() - kv.toarray().T
        assert abs(asym).max() > 1e-3 * abs(kv.toarray()).max()  # gyroscopic: not symmetric


def test_elimination_and_baumgarte_give_the_same_accelerations():
    rng = np.random.default_rng(2)
    me = _model(rng, speed=3.0)
    mb = _model(np.random.default_rng(2), speed=3.0, method="baumgarte")
    t = 0.013
    qb, vb = _state(mb, rng, t)
    assert abs(mb.constraint(t, qb)).max() < 1e-15 and abs(mb.constraint_velocity(t, qb, vb)).max() < 1e-15
    ab = mb.accelerations(t, qb, vb)
    ae = me.accelerations(t, qb[me.free], vb[me.free])
    np.testing.assert_allclose(ae, ab[me.free], rtol=1e-9, atol=1e-9 * abs(ab).max())
    np.testing.assert_allclose(ab[mb.kinematic], mb.constraint_gamma(t, qb, vb), rtol=1e-9)
    # the same support reactions from both formulations
    np.testing.assert_allclose(me.reaction_forces(t, qb[me.free], vb[me.free]),
                               mb.reaction_forces(t, qb, vb), rtol=1e-8, atol=1e-10)


def test_gravity_weight_rigid_kinetic_energy_and_ale_kinetic_energy():
    rng = np.random.default_rng(3)
    m = _model(rng, motions=False)
    x = m.x0
    qg = m._qg.reshape(-1, 6)
    np.testing.assert_allclose(qg[:, :3].sum(0), [0, 0, -9.81 * 0.05 * m.length_m], rtol=1e-13)
    free = FilamentModel(m.positions(x), m.slopes(x), element_length_m=0.2, rho_a_kg_m=0.05,
                         ea_N=200.0, ei_N_m2=1e-3)
    u = np.array([0.3, -0.2, 0.5])
    xd = np.zeros_like(x)
    xd.reshape(-1, 6)[:, :3] = u
    e = free.energy(0.0, x, xd)
    assert e["kinetic"] == pytest.approx(0.5 * 0.05 * m.length_m * u @ u, rel=1e-12)
    # potential of a straight horizontal filament lifted by dz: rhoA L g dz
    sl = np.linspace(0, 1.0, 6)
    lifted = FilamentModel(np.stack([sl, 0 * sl, 0 * sl + 0.3], 1), np.tile([1.0, 0, 0], (6, 1)),
                           element_length_m=0.2, rho_a_kg_m=0.05, ea_N=200.0, ei_N_m2=1e-3,
                           gravity=Gravity((0.0, 0.0, -9.81)))
    q0, v0 = lifted.initial_state()
    assert lifted.energy(0.0, q0, v0)["gravity"] == pytest.approx(0.05 * 1.0 * 9.81 * 0.3, rel=1e-12)
    # straight string in uniform stretch lam moving at v: material speed v lam everywhere
    lam, v = 1.002, 7.0
    s = np.linspace(0, 1.0, 6)
    mv = FilamentModel(np.stack([lam * s, 0 * s, 0 * s], 1), np.tile([lam, 0, 0], (6, 1)),
                       element_length_m=0.2, rho_a_kg_m=0.05, ea_N=100.0, ei_N_m2=1e-4,
                       transport=TransportSpeed(v), restraints=[Restraint(0), Restraint(5)])
    q0, v0 = mv.initial_state()
    assert mv.energy(0.0, q0, v0)["kinetic"] == pytest.approx(0.5 * 0.05 * 1.0 * (v * lam)**2, rel=1e-12)
    assert abs(mv.accelerations(0.0, q0, v0)).max() < 1e-9  # straight moving string: equilibrium


def test_max_frequency_estimate_matches_dense_eigenvalues():
    rng = np.random.default_rng(4)
    m = _model(rng, motions=False)
    q, v = m.initial_state()
    k, _ = m.jacobians(0.0, q, v)
    w2 = sla.eigvals(-k.toarray(), m.mass.toarray())
    assert m.max_frequency_estimate() == pytest.approx(np.sqrt(np.abs(w2).max()), rel=1e-5)


def test_component_api_point_force_is_work_consistent():
    rng = np.random.default_rng(5)
    m = _model(rng, motions=False)
    x = m.x0 + 1e-3 * rng.normal(size=m.n_full)
    el, xi = np.array([0, 3, 3]), np.array([0.0, 0.25, 1.0])
    kin = m.evaluate(el, xi, x)
    np.testing.assert_allclose(kin.position[0], m.positions(x)[0], rtol=1e-14)
    np.testing.assert_allclose(kin.position[2], m.positions(x)[4], rtol=1e-14)
    np.testing.assert_allclose(kin.slope[2], m.slopes(x)[4], rtol=1e-14)
    f = rng.normal(size=(3, 3))
    Q = np.zeros(m.n_full)
    m.add_point_forces(Q, el, xi, f)
    dx = rng.normal(size=m.n_full)                         # virtual displacement
    dr = m.evaluate(el, xi, dx).position                   # r is linear in x
    assert Q @ dx == pytest.approx(np.sum(f * dr), rel=1e-12)
    e2, xi2 = m.locate(np.array([0.0, 0.3, m.length_m]))
    np.testing.assert_array_equal(e2, [0, 1, 4])
    np.testing.assert_allclose(xi2, [0.0, 0.5, 1.0])


def test_supercritical_transport_is_reported():
    s = np.linspace(0, 1.0, 9)
    lam = 1.001
    kw = dict(element_length_m=0.125, rho_a_kg_m=0.1, ea_N=1e5, ei_N_m2=1e-5,
              restraints=[Restraint(0), Restraint(8)])
    pos, slope = np.stack([lam * s, 0 * s, 0 * s], 1), np.tile([lam, 0, 0], (9, 1))
    sub = FilamentModel(pos, slope, transport=TransportSpeed(20.0), **kw)
    c = sub.critical_speed_m_s()
    assert c == pytest.approx(np.sqrt(1e5 * 0.5 * (lam**2 - 1) * lam / 0.1), rel=1e-9)
    assert sub.transport_regime() is None
    sup = FilamentModel(pos, slope, transport=TransportSpeed(1.05 * c), **kw)
    assert "supercritical" in sup.transport_regime()


def test_static_cantilever_reaction_balances_tip_load():
    l, ne, force = 0.25, 4, 3.0
    s = np.linspace(0, ne * l, ne + 1)
    m = FilamentModel(np.stack([s, 0 * s, 0 * s], 1), np.tile([1.0, 0, 0], (ne + 1, 1)),
                      element_length_m=l, rho_a_kg_m=0.1, ea_N=1e4, ei_N_m2=1.0,
                      restraints=[Restraint(0, (0, 1, 2, 3, 4, 5))],
                      components=[EndTension(ne, force, direction=[0, 0, -1])])
    res = solve_static(m, load_steps=3)
    assert res.status == "finished"
    react = m.reaction_forces(0.0, res.q, 0 * res.q)
    np.testing.assert_allclose(react[:3], [0, 0, force], rtol=0, atol=1e-8)
    x, _ = m.full_state(0.0, res.q, 0 * res.q)
    tip = m.positions(x)[-1]
    # moment balance about the clamp at the origin: a0 x R_slope + r_tip x F = 0
    # (a virtual rotation dtheta changes the clamped slope a0 by dtheta x a0)
    moment = np.cross(m.slopes(x)[0], react[3:]) + np.cross(tip, [0, 0, -force])
    assert abs(moment).max() < 1e-8 * force * m.length_m
    assert tip[2] < -0.01 and abs(tip[1]) < 1e-12


def test_spectral_radius_estimate_includes_damping_and_ale():
    rng = np.random.default_rng(6)
    m = _model(rng, motions=False, speed=3.0)
    q, v = m.initial_state()
    k, c = m.jacobians(0.0, q, v)
    minv = np.linalg.inv(m.mass.toarray())
    a = np.block([[np.zeros((m.n, m.n)), np.eye(m.n)], [minv @ k.toarray(), minv @ c.toarray()]])
    exact = np.abs(np.linalg.eigvals(a)).max()
    assert m.spectral_radius_estimate() == pytest.approx(exact, rel=1e-5)
    assert exact > m.max_frequency_estimate()          # the viscous modes are the stiffest here
