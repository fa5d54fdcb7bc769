"""Compiled contact evaluation against the NumPy path, and its Jacobians against central differences.

The states are a winder model's straight initial configuration with one element moved
onto each body shape in turn (1 um penetration) and random nodal velocities, so that
every shape kind (bore, point-free cylinders, slot segments, every vane) is in contact.
"""

import math
import warnings

import numpy as np
import pytest

import simulator._contact_kernels as K
from simulator._bodies import (ContactBody, ContactRoller, Eyelet, RigidMotion, Shape, Traverse, _EVERYWHERE,
                               frame_from_shapes)
from simulator._contact import (ConstantMu, CoulombFriction, FrictionExtrapolationWarning,
                                HertzLankaraniNikravesh, LinearMu)
from simulator._geometry import PointTarget, SegmentsTarget
from simulator._loads import Restraint, TransportSpeed
from simulator._model import FilamentModel, TripletAccumulator
from simulator._traverse import design_traverse

T_PUSH = 2.0e-4           # the vanes are moving (inside the 0.1 ms ramp they are not yet at speed)


def _winder():
    """An 11-element filament through an eyelet, a rotary traverse (20 mm stroke), a contact
    roller and a package, with the quick paper scene's laws (built here, not from the
    scene files, so that the test does not follow scene edits)."""
    n, top = 11, 0.42
    z = np.linspace(0.0, top, n + 1)
    pos = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1)
    law = HertzLankaraniNikravesh(stiffness=2e7, restitution=0.7, impact_speed_m_s=4.267)
    fit = CoulombFriction(LinearMu(0.35, -0.06, 0.333, 1.667, source="fit"), regularisation_m_s=0.01)
    geo = design_traverse(stroke_m=0.02, traverse_speed_m_s=4.267, z_plane_m=0.092, y_path_m=0.0,
                          start_position_m=-0.002, eccentric_m=0.004, plane_gap_m=0.004, hub_radius_m=0.005,
                          edge_radius_m=2e-4, ramp_s=1e-4)
    bodies = [
        Eyelet(law, fit, centre_m=[0.0, 0.0, 0.40], bore_radius_m=1e-3),
        Traverse(law, fit, geo, slot_clearance_m=1e-4, slot_edge_radius_m=2e-4),
        ContactRoller(law, fit, centre_m=[0.0, 0.0400713, 0.0], axis=[1, 0, 0], radius_m=0.04, length_m=0.12,
                      surface_speed_m_s=53.0, name="contact_roller"),
        ContactRoller(law, CoulombFriction(ConstantMu(0.3), regularisation_m_s=0.01),
                      centre_m=[0.0, -0.0600713, 0.0], axis=[1, 0, 0], radius_m=0.06, length_m=0.09,
                      surface_speed_m_s=53.0, name="package"),
    ]
    model = FilamentModel(pos, np.tile([0.0, 0.0, 1.0], (n + 1, 1)), element_length_m=top / n,
                          rho_a_kg_m=2.2e-5, ea_N=44.0, ei_N_m2=5.6e-8, radius_m=7.125e-5,
                          transport=TransportSpeed(-53.0, 1e-4), restraints=[Restraint(0, (1, 2))],
                          components=bodies)
    return model, bodies


@pytest.fixture(scope="module")
def quick():
    return _winder()


def _penetrating_states(model, bodies, t, rng):
    """(body, label, x, xd) with the element nearest to each shape moved to 1 um penetration."""
    q0, v0 = model.initial_state()
    x0, _ = model.full_state(t, q0, v0)
    x0 = x0.copy()
    x0.reshape(-1, 6)[:, :2] += rng.normal(scale=2e-4, size=(model.n_nodes, 2))   # off the symmetry lines
    out = []
    for body in bodies:
        body.compiled = False
        for h in body._detect(t, x0, all_elements=True):
            if not h.gap.size:
                continue
            i = int(np.argmin(h.gap))
            e = int(h.element[i])
            x = x0.copy()
            move = -(h.gap[i] + 1e-6) * h.n[i]
            for node in (e, e + 1):
                x[6 * node:6 * node + 3] += move
            xd = rng.normal(scale=0.5, size=x.size)
            out.append((body, h.label, x, xd))
        body.compiled = True
    return out


def _evaluate(model, body, t, x, xd, compiled):
    body.compiled = compiled
    body._cache_key = None
    body._frame_t = None
    Q = np.zeros(model.n_full)
    body.add_force(t, x, xd, Q)
    acc = TripletAccumulator()
    assert body.add_jacobians(t, x, xd, acc)
    dense = []
    for which in (acc.q, acc.v):
        d = np.zeros((model.n_full, model.n_full))
        for r, c, v in which:
            np.add.at(d, (r, c), v)
        dense.append(d)
    return Q, dense[0], dense[1], body.power(t, x, xd)["dissipated"], body.record(t, x, xd)


def test_compiled_contact_path_equals_numpy_path(quick):
    """Force, both Jacobians, dissipated power and recorded rows of the kernel path agree
    with the NumPy reference to 1e-12 of each quantity's largest magnitude."""
    model, bodies = quick
    rng = np.random.default_rng(11)
    states = _penetrating_states(model, bodies, T_PUSH, rng)
    labels = {label for _, label, _, _ in states}
    assert {"eyelet", "contact_roller", "package", "slot_1", "slot_2", "vane_A1", "vane_B3"} <= labels
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FrictionExtrapolationWarning)
        for body, label, x, xd in states:
            new = _evaluate(model, body, T_PUSH, x, xd, True)
            ref = _evaluate(model, body, T_PUSH, x, xd, False)
            assert np.abs(ref[0]).max() > 0, label                  # the shape is in contact
            for a, b in zip(new[:3], ref[:3]):
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max())
            assert new[3] == pytest.approx(ref[3], rel=1e-12, abs=1e-300)
            assert [r["body"] for r in new[4]] == [r["body"] for r in ref[4]]
            for ra, rb in zip(new[4], ref[4]):
                for key in ("normal_N", "friction_N", "gap_m", "s_m"):
                    if math.isfinite(rb[key]):
                        assert ra[key] == pytest.approx(rb[key], rel=1e-12, abs=1e-18), (label, key)
                    else:
                        assert repr(ra[key]) == repr(rb[key])


def test_compiled_contact_jacobians_match_central_differences(quick):
    """Analytic Jacobians of the kernel path against central differences of its force,
    to 1 % of the largest entry. The Jacobian neglects xi moving with the element curvature,
    the friction direction moving with xi and, in the bore, the in-plane projection moving
    with the element; on these states that is at most 0.64 % (bore). States whose nearest point lies within
    1e-3 of an element end without being clamped there are left out: the difference step
    moves it across the clamp, a kink of the one-point-per-element model."""
    model, bodies = quick
    rng = np.random.default_rng(12)
    states = _penetrating_states(model, bodies, T_PUSH, rng)
    checked = set()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FrictionExtrapolationWarning)
        for body, label, x, xd in states:
            _, jq, jv, _, _ = _evaluate(model, body, T_PUSH, x, xd, True)
            xi = body._all(T_PUSH, x, xd).rows[:, 0]
            if np.any((np.minimum(xi, 1 - xi) > 0) & (np.minimum(xi, 1 - xi) < 1e-3)):
                continue
            checked.add(label)
            num = TripletAccumulator()
            model._difference(body, T_PUSH, x, xd, num)
            for ana, which in ((jq, num.q), (jv, num.v)):
                d = np.zeros_like(ana)
                for r, c, v in which:
                    np.add.at(d, (r, c), v)
                scale = np.abs(d).max()
                assert scale > 0, label
                np.testing.assert_allclose(ana, d, rtol=0, atol=1e-2 * scale, err_msg=label)
    assert {"eyelet", "contact_roller", "slot_1", "vane_B1"} <= checked


@pytest.mark.parametrize("t", [0.0, 3e-5, T_PUSH, 2.4e-3])
def test_traverse_frame_equals_frame_of_its_shapes(quick, t):
    """The directly built traverse frame is the frame of ``shapes(t, everywhere)``, bit for bit."""
    _, bodies = quick
    tr = next(b for b in bodies if isinstance(b, Traverse))
    direct = tr.frame(t)
    generic = frame_from_shapes(tr.shapes(t, _EVERYWHERE))
    assert direct.labels == generic.labels
    for a, b in ((direct.segments, generic.segments), (direct.ranges, generic.ranges),
                 (direct.shapes, generic.shapes)):
        np.testing.assert_array_equal(a, b)


class _Corner(ContactBody):
    """A fixed L-shaped polyline edge (test body)."""

    def __init__(self, law, friction, points):
        super().__init__(law, friction)
        self.target = SegmentsTarget.polyline(points)
        self.labels = ("corner",)

    def shapes(self, t, box):
        z = np.zeros(3)
        return [Shape("corner", self.target, 1e-4, RigidMotion(z, z, z))]


def test_polyline_vertex_contact_uses_the_same_body_tangent():
    """A string pressed on the convex vertex of a polyline: both paths take the tangent of
    the segment after the vertex (the arc-length lookup), so the geometric stiffness agrees."""
    law = HertzLankaraniNikravesh(stiffness=2e7, restitution=0.7, impact_speed_m_s=1.0)
    fr = CoulombFriction(ConstantMu(0.3), regularisation_m_s=0.01)
    # a ridge across the string, apex 3 um into it, arms of different slopes (so the two
    # segment tangents give different geometric stiffnesses); binary fractions, so that the
    # end of the first segment is the apex exactly and the two segments tie there
    apex = -11 * 2.0 ** -16
    corner = _Corner(law, fr, [[0.0437, -2.0 ** -7, -2.0 ** -9], [0.0437, 0.0, apex], [0.0437, 2.0 ** -7, -2.0 ** -6]])
    n = 8
    s = np.linspace(0, 0.1, n + 1)
    pos = np.stack([s, np.zeros_like(s), np.zeros_like(s)], axis=1)
    model = FilamentModel(pos, np.tile([1.0, 0, 0], (n + 1, 1)), element_length_m=0.1 / n, rho_a_kg_m=2.2e-5,
                          ea_N=44.0, ei_N_m2=5.6e-8, radius_m=7.1e-5, transport=TransportSpeed(-5.0),
                          restraints=[Restraint(0, (0, 1, 2)), Restraint(n, (0, 1, 2))], components=[corner])
    q, v = model.initial_state()
    x, xd = model.full_state(0.0, q, v)
    ref = _evaluate(model, corner, 0.0, x, xd, False)
    new = _evaluate(model, corner, 0.0, x, xd, True)
    c = corner._all(0.0, x, xd)
    tb = c.rows[:, K.COL_TB:K.COL_TB + 3]
    after = np.array([0.0, 2.0 ** -7, -2.0 ** -6 - apex])
    assert c.elements.size > 0
    np.testing.assert_allclose(tb, np.broadcast_to(after / np.linalg.norm(after), tb.shape), atol=1e-12)
    for a, b in zip(new[:3], ref[:3]):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max())


def test_clamped_friction_is_booked_alike():
    """Both paths count the same clamped mu evaluations and warn once."""
    counts = []
    for compiled in (True, False):
        model, bodies = _winder()
        states = _penetrating_states(model, bodies, T_PUSH, np.random.default_rng(13))
        with pytest.warns(FrictionExtrapolationWarning):
            for body, _, x, xd in states:
                body.compiled = compiled
                body.add_force(T_PUSH, x, xd, np.zeros(model.n_full))
        counts.append([b.friction.mu.n_extrapolated for b in bodies if isinstance(b.friction.mu, LinearMu)])
    assert counts[0] == counts[1] and sum(counts[0]) > 0


class _Vane(ContactBody):
    """A fixed point named like a vane (test body for the summary)."""

    def __init__(self, law, p):
        super().__init__(law, None)
        self.p = np.asarray(p, float)
        self.labels = ("vane_A1",)

    def shapes(self, t, box):
        z = np.zeros(3)
        return [Shape("vane_A1", PointTarget(self.p), 0.0, RigidMotion(z, z, z))]


def test_max_vane_force_is_the_peak_over_accepted_steps():
    """A one-element filament (rigid mass rhoA l at v0) hits a point between its nodes. The
    output instants (0, 1.2 and 1.25 contact times) all miss the impact, but the summary's
    maximum is the step-resolved peak: the Hertz closed form K delta_max^1.5 (Johnson 1985
    §11.4) to 1 %."""
    from simulator import simulate
    from simulator._bodies import WinderSummary

    l, rho_a, v0, K_h, r_f = 0.01, 2.2e-5, 2.0, 2e4, 1e-4
    law = HertzLankaraniNikravesh(stiffness=K_h, restitution=1.0, impact_speed_m_s=v0)
    vane = _Vane(law, [0.5 * l, -r_f - 1e-6, 0.0])
    summary = WinderSummary()
    model = FilamentModel(np.array([[0, 0, 0], [l, 0, 0.0]]), np.array([[1, 0, 0], [1, 0, 0.0]]),
                          element_length_m=l, rho_a_kg_m=rho_a, ea_N=10.0, ei_N_m2=1e-4, radius_m=r_f,
                          components=[vane, summary])
    q, v = model.initial_state()
    v.reshape(-1, 6)[:, 1] = -v0
    model.initial_state = lambda: (q, v)
    dmax = (5 * rho_a * l * v0 ** 2 / (4 * K_h)) ** 0.4
    tc = 2.9432 * dmax / v0
    rows = []
    res = simulate(model, t_end_s=1.25 * tc, output_dt_s=1.2 * tc, integrator="generalized-alpha", rtol=1e-5,
                   atol=1e-12,
                   recorder=lambda t, q_, v_: rows.extend(vane.record(t, *model.full_state(t, q_, v_))))
    assert res.status == "finished"
    f_max = K_h * dmax ** 1.5
    assert max(r["normal_N"] for r in rows) < 0.9 * f_max          # the samples miss the peak
    _, out = summary.summarise({"contacts": rows}, res)
    assert out["max_vane_contact_force_N"] == pytest.approx(f_max, rel=1e-2)
