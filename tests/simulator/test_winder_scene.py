"""Winder bodies inside the ANCF model: impact on an element, Jacobians, statics, scene errors."""

import math

import numpy as np
import pytest

from filwind import UserError
from filwind._schema import load_toml
from simulator import simulate
from simulator._bodies import ContactBody, ContactRoller, Shape, Traverse, WindingPoint
from simulator._contact import ConstantMu, CoulombFriction, HertzLankaraniNikravesh
from simulator._geometry import PointTarget
from simulator._model import FilamentModel, TripletAccumulator, solve_static
from simulator._loads import Restraint, TransportSpeed
from simulator._scene import build_model, parse_scene
from simulator._winder_sections import GuideRail

QUICK = "data_samples/scenes/paper_reversing_quick.toml"


class Post(ContactBody):
    """A fixed point obstacle (test body)."""

    def __init__(self, law, p, friction=None):
        super().__init__(law, friction)
        self.p = np.asarray(p, float)
        self.labels = ("post",)

    def shapes(self, t, box):
        return [Shape("post", PointTarget(self.p), 0.0, lambda P: np.zeros((len(P), 3)))]


class Moving(FilamentModel):
    """A filament that starts with a uniform velocity."""

    def __init__(self, *a, v0, **kw):
        super().__init__(*a, **kw)
        self._v0 = np.asarray(v0, float)

    def initial_state(self):
        q, v = super().initial_state()
        v = v.copy()
        v.reshape(-1, 6)[:, :3] = self._v0
        return q, v


def test_element_hit_between_nodes_matches_hertz_impact():
    """A stiff one-element filament moving at v0 hits a point at mid-element (xi = 0.5,
    not a node): it behaves as a rigid mass rhoA l, so F_max and the contact time
    follow the Hertz closed form (Johnson 1985 §11.4)."""
    l, rho_a, v0, K, r_f = 0.01, 2.2e-5, 2.0, 2e4, 1e-4
    law = HertzLankaraniNikravesh(stiffness=K, restitution=1.0, impact_speed_m_s=v0)
    post = Post(law, [0.5 * l, -r_f - 1e-6, 0.0])
    model = Moving(np.array([[0, 0, 0], [l, 0, 0.0]]), np.array([[1, 0, 0], [1, 0, 0.0]]),
                   element_length_m=l, rho_a_kg_m=rho_a, ea_N=10.0, ei_N_m2=1e-4, radius_m=r_f,
                   components=[post], v0=[0.0, -v0, 0.0])
    m = rho_a * l
    dmax = (5 * m * v0 ** 2 / (4 * K)) ** 0.4
    tc = 2.9432 * dmax / v0
    rows = []
    res = simulate(model, t_end_s=1.1 * tc, output_dt_s=tc / 200, integrator="dop853", rtol=1e-8,
                   atol=1e-12, recorder=lambda t, q, v: rows.extend(post.record(t, *model.full_state(t, q, v))))
    assert res.status == "finished"
    f = np.array([r["normal_N"] for r in rows])
    t = np.array([r["t_s"] for r in rows])
    s = np.array([r["s_m"] for r in rows])
    assert f.max() == pytest.approx(K * dmax ** 1.5, rel=5e-3)
    on = t[f > 0]
    assert on[-1] - on[0] == pytest.approx(tc, rel=5e-3)
    assert np.all(np.abs(s[f > 0] - 0.5 * l) < 1e-9)          # contact found between the nodes
    vy = res.v[-1].reshape(-1, 6)[:2, 1]
    assert np.mean(vy) == pytest.approx(v0, rel=5e-3)         # elastic rebound


def _string(components, *, speed=0.0, n=8):
    L = 0.1
    s = np.linspace(0, L, n + 1)
    pos = np.stack([s, np.zeros_like(s), np.zeros_like(s)], axis=1)
    slope = np.tile([1.0, 0, 0], (n + 1, 1))
    return FilamentModel(pos * 1.001, slope * 1.001, element_length_m=L / n, rho_a_kg_m=2.2e-5, ea_N=44.0,
                         ei_N_m2=5.6e-8, radius_m=7.1e-5, transport=TransportSpeed(speed),
                         restraints=[Restraint(0, (0, 1, 2)), Restraint(n, (0, 1, 2))],
                         components=components)


def test_contact_jacobians_match_finite_differences():
    rng = np.random.default_rng(7)
    law = HertzLankaraniNikravesh(stiffness=2e7, restitution=0.6, impact_speed_m_s=4.0)
    fr = CoulombFriction(ConstantMu(0.3), regularisation_m_s=0.5)
    post = Post(law, [0.0437, -7.1e-5 + 3e-6, 1e-6], fr)
    roller = ContactRoller(law, fr, centre_m=[0.07, 0.02 + 7.1e-5 - 2e-6, 0.0], axis=[0, 0, 1],
                           radius_m=0.02, length_m=0.05, surface_speed_m_s=1.0, name="roller")
    nip = WindingPoint(axis=[0, 0, 1], normal_force_N=10.0, mu=0.3, regularisation_m_s=0.05)
    model = _string([post, roller, nip], speed=-5.0)
    q, v = model.initial_state()
    x, xd = model.full_state(0.0, q, v)
    xd = xd + rng.normal(scale=0.05, size=xd.shape)
    for comp in (post, roller, nip):
        ana, num = TripletAccumulator(), TripletAccumulator()
        assert comp.add_jacobians(0.0, x, xd, ana)
        model._difference(comp, 0.0, x, xd, num)
        for which in ("q", "v"):
            dense = [np.zeros((model.n_full, model.n_full)) for _ in range(2)]
            for d, acc in zip(dense, (ana, num)):
                for r, c, val in getattr(acc, which):
                    np.add.at(d, (r, c), val)
            scale = np.abs(dense[1]).max()
            assert scale > 0
            # neglected: the change of xi through the element curvature (r'') and of the
            # friction direction with xi; both are below 0.5 % of the largest entry here
            np.testing.assert_allclose(dense[0], dense[1], atol=5e-3 * scale)


def test_static_string_over_a_post_carries_2T_sin_half_angle():
    """Equilibrium: the contact resultant on a tensioned string deflected by a fixed
    point equals 2 T sin(theta/2) with T, theta from the straight spans."""
    law = HertzLankaraniNikravesh(stiffness=2e7, restitution=0.7, impact_speed_m_s=1.0)
    post = Post(law, [0.0437, 3e-5, 0.0])           # inside the filament: it must give way
    model = _string([post], n=10)
    st = solve_static(model, load_steps=10, tol_N=1e-10)
    assert st.status == "finished", st.message
    x, xd = model.full_state(0.0, st.q, np.zeros_like(st.q))
    c = post._forces(0.0, x, xd, post._detect(0.0, x))
    resultant = np.linalg.norm(c["F"].sum(axis=0))
    p = model.positions(x)
    ten = model.tension(0.0, st.q, np.zeros_like(st.q))[:, 0]
    a, b = p[1] - p[0], p[-1] - p[-2]
    theta = math.acos(a @ b / np.linalg.norm(a) / np.linalg.norm(b))
    T = 0.5 * (ten[0] + ten[-1])
    assert resultant == pytest.approx(2 * T * math.sin(theta / 2), rel=2e-3)


def _quick_raw():
    raw = load_toml(QUICK)
    return raw


@pytest.mark.parametrize("edit, field", [
    (lambda r: r["traverse"].update(profile_points_m=[[0.005, 0], [0.03, 0], [0.01, 0.01], [0.02, -0.01]]),
     "traverse.profile_points_m"),
    (lambda r: r["traverse"].update(plane_z_m=0.5), "traverse.plane_z_m"),
    (lambda r: r["traverse"].update(rotor_speed_rpm=500.0), "traverse.rotor_speed_rpm"),
    (lambda r: r["traverse"].update(stroke_m=0.15, hub_radius_m=0.02), "traverse.stroke_m"),
    (lambda r: r["traverse"]["contact"].update(stifness=1.0), "traverse.contact.stifness"),
    (lambda r: r["package"].update(radius_m=0.05), "package.radius_m"),
    (lambda r: r["eyelet"].update(centre_m=[0.01, 0.0, 0.2]), "eyelet.centre_m"),
    (lambda r: r["contact_roller"].update(centre_m=[0.0, 0.03, 0.0]), "contact_roller.centre_m"),
])
def test_bad_winder_input_names_the_field(edit, field):
    raw = _quick_raw()
    edit(raw)
    with pytest.raises(UserError, match=field.replace(".", r"\.")):
        parse_scene(raw, file=QUICK)


def test_quick_scene_parses_with_documented_kinematics():
    sc = parse_scene(_quick_raw(), file=QUICK)
    t = sc.resolved["traverse"]
    assert t["rotor_speed_rpm"] == pytest.approx(30 * 4.267 / (3 * 0.020), rel=1e-9)
    assert t["contact"]["fit"]["v_max_m_s"] == pytest.approx(100 / 60)


def test_wide_package_with_a_curved_path_builds_rails_on_the_arc():
    """A 150 mm stroke needs traverse.path_radius_m; the guide rails then follow the arc
    at +-(r_f + clearance/2 + edge) from the path (concentric circles about (0, R))."""
    raw = _quick_raw()
    raw["traverse"].update(stroke_m=0.15, path_radius_m=0.3)
    sc = parse_scene(raw, file=QUICK)
    model = build_model(sc)
    rails = [c for c in model.components if isinstance(c, GuideRail)]
    trav = [c for c in model.components if isinstance(c, Traverse)]
    assert len(rails) == 1 and "slot_1" not in trav[0].labels
    t = sc.resolved["traverse"]
    off = raw["filament"]["radius_m"] + t["slot_clearance_m"] / 2 + t["edge_radius_m"]
    for shape, rad in zip(rails[0].shapes(0.0, None), (0.3 - off, 0.3 + off)):
        pts = np.concatenate([shape.target.A, shape.target.B])
        np.testing.assert_allclose(np.hypot(pts[:, 0], pts[:, 1] - 0.3), rad, rtol=0, atol=1e-12)
        assert pts[:, 0].min() < -0.075 and pts[:, 0].max() > 0.075
    raw["traverse"].update(path_radius_m=0.07)
    with pytest.raises(UserError, match=r"traverse\.path_radius_m"):
        parse_scene(raw, file=QUICK)


def test_guide_rail_takes_the_compiled_contact_path_with_the_numpy_forces():
    """The fixed rails are static with a RigidMotion at rest, so they evaluate through the
    compiled kernel; on a state pressing one element 1 um into a rail its nodal forces
    equal the NumPy reference path's to 1e-12 of their largest value."""
    raw = _quick_raw()
    raw["traverse"].update(stroke_m=0.15, path_radius_m=0.3)
    sc = parse_scene(raw, file=QUICK)
    model = build_model(sc)
    rail = next(c for c in model.components if isinstance(c, GuideRail))
    t = 2e-4
    q0, v0 = model.initial_state()
    x, _ = model.full_state(t, q0, v0)
    x = x.copy()
    rail.compiled = False
    hits = [h for h in rail._detect(t, x, all_elements=True) if h.gap.size]
    h = hits[0]
    i = int(np.argmin(h.gap))
    for node in (int(h.element[i]), int(h.element[i]) + 1):
        x[6 * node:6 * node + 3] -= (h.gap[i] + 1e-6) * h.n[i]
    xd = np.random.default_rng(5).normal(scale=0.5, size=x.size)
    forces = {}
    for compiled in (False, True):
        rail.compiled = compiled
        rail._cache_key = None
        Q = np.zeros(model.n_full)
        rail.add_force(t, x, xd, Q)
        forces[compiled] = Q
    assert rail._compiled_frame(t) is not None
    scale = np.abs(forces[False]).max()
    assert scale > 0
    np.testing.assert_allclose(forces[True], forces[False], rtol=0, atol=1e-12 * scale)
