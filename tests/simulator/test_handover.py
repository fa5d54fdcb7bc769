"""The handover force balance and timing (docs/winder.md, "Geometry of the handover")."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from filwind._schema import load_toml
from simulator._scene import parse_scene, simulate_scene
from simulator._traverse import (design_traverse, handover_time_scale_s, lay_lag_m, min_apex_height_m,
                                 returning_vane_force_N)

V, V_T, T = 53.0, 4.267, 0.3
SCENES = ("data_samples/scenes/paper_reversing.toml", "data_samples/scenes/paper_reversing_quick.toml")


def _exact_vane_force(x, b, a):
    """Normal force of the returning vane from the exact two-span geometry: unit vectors
    from the traverse point (x, 0) to the apex (0, b) and to the trailing lay point
    (x + v_t a / v, -a), times T; the vane pushes toward -x."""
    p = np.array([x, 0.0])
    up = np.array([0.0, b]) - p
    down = np.array([x + lay_lag_m(a, V, V_T), -a]) - p
    pull = T * (up / np.linalg.norm(up) + down / np.linalg.norm(down))
    return pull[0]


@pytest.mark.parametrize("x, a", [(0.045, 0.045), (0.010, 0.045), (0.045, 0.09)])
def test_apex_criterion_matches_the_exact_force_balance(x, a):
    b_exact = brentq(lambda b: _exact_vane_force(x, b, a), 1e-3, 100.0)
    # small-angle closed form x v / v_t; the neglected terms are O((x/b)^2, (v_t/v)^2) < 1 %
    assert min_apex_height_m(x, V, V_T) == pytest.approx(b_exact, rel=1e-2)
    for b in (0.5 * b_exact, 2.0 * b_exact):
        assert math.copysign(1.0, returning_vane_force_N(T, x, b, V, V_T)) == \
            math.copysign(1.0, _exact_vane_force(x, b, a))
        assert returning_vane_force_N(T, x, b, V, V_T) == pytest.approx(_exact_vane_force(x, b, a),
                                                                        rel=0.05, abs=1e-4)


def test_paper_case_numbers():
    assert min_apex_height_m(0.045, V, V_T) == pytest.approx(0.559, abs=1e-3)
    assert T * V_T / V == pytest.approx(0.024, abs=5e-4)          # the lay point's hold
    assert handover_time_scale_s(0.045, V) == pytest.approx(0.849e-3, rel=1e-3)


@pytest.mark.parametrize("path", SCENES)
def test_scenes_have_the_apex_the_returning_vane_needs(path):
    raw = load_toml(path)
    b = raw["eyelet"]["centre_m"][2] - raw["traverse"]["plane_z_m"]
    half = raw["traverse"]["stroke_m"] / 2
    assert b > 1.5 * min_apex_height_m(half, raw["transport"]["speed_m_s"],
                                       raw["traverse"]["traverse_speed_m_s"])
    # the free length (lay point to traverse) is one element: Node 2 at the traverse plane
    l = (raw["filament"]["end_m"][2] - raw["filament"]["start_m"][2]) / raw["filament"]["n_elements"]
    assert raw["traverse"]["plane_z_m"] == pytest.approx(l)


def test_face_timed_handover_b_touches_where_a_lets_go():
    """With the contact offset d, A lets the filament go when its tip end has dipped d below
    the path (the filament is left above it, at x_r); at that moment B's mid-line crosses the
    path at x_r + c_B, c_B = d / sin(beta) for radial blades (sin beta = h / distance to the pivot)."""
    d = 7.125e-5 + 2e-4
    g = design_traverse(stroke_m=0.09, traverse_speed_m_s=V_T, z_plane_m=0.045, y_path_m=0.0,
                        start_position_m=0.0, contact_offset_m=d)
    g0 = design_traverse(stroke_m=0.09, traverse_speed_m_s=V_T, z_plane_m=0.045, y_path_m=0.0,
                         start_position_m=0.0)
    t_rel = g.reach_times(0.02, "A")[0]
    a, b = g.rotors
    # the tip passes N at A's mid-line release time of the undelayed design, then dips
    assert t_rel > g0.reach_times(0.02, "A")[0]
    tips = np.array([a.to_world(a.blade.points_uw[-1:], float(p))[0] for p in a.vane_angles(t_rel)])
    tip = tips[np.argmin(np.abs(tips[:, 0] - 0.045))]
    assert tip[1] == pytest.approx(-d, abs=1e-12)
    assert np.hypot(tip[0] - a.pivot[0], tip[1] - a.pivot[1]) == pytest.approx(
        np.hypot(0.045 - a.pivot[0], a.pivot[1]), rel=1e-12)
    x_r = tip[0]
    # B is still outside the stroke (its crossing beyond N): the crossing of its vane nearest N
    crossings = np.array([b.path_crossing(float(p), 0.0) for p in b.vane_angles(t_rel)])
    x_b = crossings[np.nanargmin(np.abs(crossings - x_r))]
    sin_b = abs(b.pivot[1]) / math.hypot(x_b - b.pivot[0], b.pivot[1])
    assert x_b - x_r == pytest.approx(d / sin_b, rel=2e-3)
    # B's face-timed arrival is the reach time of B
    assert np.min(np.abs(g.reach_times(0.02, "B") - t_rel)) < 1e-12


def _vane_contacts(raw):
    """Contact samples (t, A in contact, B in contact) of a simulated scene."""
    sr = simulate_scene(parse_scene(raw, file=SCENES[1]))
    assert sr.result.status == "finished"
    rows = [r for r in sr.recorder.tables["contacts"] if str(r["body"]).startswith("vane_")]
    t = np.array(sorted({r["t_s"] for r in rows}))
    on = {k: np.zeros(t.size, bool) for k in "AB"}
    for r in rows:
        if r["normal_N"] > 0:
            on[r["body"][5]][np.searchsorted(t, r["t_s"])] = True
    return t, on["A"], on["B"]


@pytest.mark.slow
@pytest.mark.parametrize("apex_z, carries", [(0.125, False), (0.245, True)])
def test_returning_vane_carries_only_above_the_apex_criterion(apex_z, carries):
    """The quick scene (criterion b > 0.124 m at its 10 mm stroke end) with the eyelet
    0.08 m (0.65 x) and 0.20 m (1.6 x) above the traverse: below the criterion the
    released filament runs ahead of vane B toward the centre and B never touches it;
    above it B catches the filament and carries it over the last 0.5 ms."""
    raw = load_toml(SCENES[1])
    raw["eyelet"]["centre_m"] = [0.0, 0.0, apex_z]
    t, a_on, b_on = _vane_contacts(raw)
    release = t[a_on].max()
    assert 2.2e-3 < release < 2.6e-3                     # A pushes to N either way
    if carries:
        assert b_on[t > 3.5e-3].mean() > 0.95
    else:
        assert not b_on[t > release].any()
