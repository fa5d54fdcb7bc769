"""Rotary traverse kinematics against physics.md §3 (stroke, speed, lay angle, rpm)."""

import math

import numpy as np
import pytest

from simulator._traverse import Blade, design_traverse

V_T = 0.0607 / 0.014226          # physics.md §3.1: 4.267 m/s
LINE = 3180 / 60


def _cross2(u, w):
    return u[0] * w[1] - u[1] * w[0]


def _paper(**kw):
    args = dict(stroke_m=0.090, traverse_speed_m_s=V_T, z_plane_m=0.09, y_path_m=0.0,
                start_position_m=0.0117)
    args.update(kw)
    return design_traverse(**args)


def test_rotor_speed_double_strokes_and_lay_angle_match_physics_notes():
    g = _paper()
    assert V_T == pytest.approx(4.267, abs=1e-3)
    assert g.double_strokes_per_s == pytest.approx(23.7, abs=0.05)           # 1422 /min
    assert g.rotor_speed_rpm == pytest.approx(474, abs=0.5)
    assert math.degrees(g.lay_angle_rad(LINE)) == pytest.approx(4.60, abs=0.01)
    # counter-rotating, eccentric axes
    a, b = g.rotors
    assert a.omega_rad_s == -b.omega_rad_s < 0
    assert np.linalg.norm(a.pivot[:2] - b.pivot[:2]) == pytest.approx(0.01)
    # each vane sweeps 60 deg over one stroke
    assert math.degrees(g.arrive_angle["A"] - g.release_angle["A"]) == pytest.approx(60.0, abs=1e-6)


def test_pushing_point_covers_the_stroke_at_the_mean_speed():
    g = _paper(start_position_m=-0.045 + 1e-9)
    t_half = g.stroke_m / g.traverse_speed_m_s                 # one stroke M -> N
    t = np.linspace(0, t_half * (1 - 1e-7), 401)
    x = g.path_crossings(t)[:, 0]
    assert x[0] == pytest.approx(-0.045, abs=1e-6)
    assert x[-1] == pytest.approx(0.045, abs=1e-6)
    assert np.all(np.diff(x) > 0)
    # radial blades: the speed varies as h omega / cos^2, mean v_t
    v = np.gradient(x, t)
    assert np.mean(v[1:-1]) == pytest.approx(V_T, rel=0.01)
    assert v.max() / v.min() == pytest.approx(1 / math.cos(math.radians(31)) ** 2, rel=0.05)


def test_handover_offset_shifts_arrival_of_rotor_b():
    g0 = _paper()
    t_end = 0.0142
    ra, rb = g0.reach_times(t_end, "A"), g0.reach_times(t_end, "B")
    # the first reversal: A releases at N and B arrives at N at the same instant
    t_release = (0.045 - 0.0117) / V_T                        # ~7.8 ms (physics.md §3.2)
    assert ra[0] == pytest.approx(t_release, rel=0.1)
    assert np.min(np.abs(rb - ra[0])) < 1e-12
    g1 = _paper(handover_offset_s=-2.1e-4)
    rb1 = g1.reach_times(t_end, "B")
    assert np.min(np.abs(rb1 - (ra[0] - 2.1e-4))) < 1e-12
    # a rotor-B phase error is a time shift of phase/omega
    g2 = _paper(phase_error_rad=math.radians(0.6))
    rb2 = g2.reach_times(t_end, "B")
    assert np.min(np.abs(rb2 - (ra[0] - math.radians(0.6) / g2.omega_rad_s))) < 1e-12
    # kinematically: the crossing of rotor B enters the path at N at that instant
    xb = g0.path_crossings([ra[0] + 1e-6])[0, 1]
    assert 0.9 * V_T * 1e-6 < 0.045 - xb < 1.5 * V_T * 1e-6
    assert np.isnan(g0.path_crossings([ra[0] - 1e-6])[0, 1])


def test_bad_blades_are_rejected():
    with pytest.raises(ValueError, match="self-intersects"):
        _paper(blade=Blade(np.array([[0.02, 0], [0.09, 0.0], [0.05, 0.01], [0.06, -0.01]])))
    with pytest.raises(ValueError, match="never reaches"):
        _paper(blade=Blade(np.array([[0.02, 0.0], [0.05, 0.0]])))
    with pytest.raises(ValueError, match="sweeps the stroke"):
        _paper(blade=Blade(np.array([[0.02, 0.0], [0.06, 0.01], [0.0906, 0.03]])))


def test_wide_package_is_refused_not_silently_straightened():
    with pytest.raises(ValueError, match="curved traverse path"):
        _paper(stroke_m=0.15)
    with pytest.raises(ValueError, match="path radius"):
        _paper(stroke_m=0.15, start_position_m=0.0, path_radius_m=0.07)


@pytest.mark.parametrize("radius", [0.25, -0.25])
def test_curved_path_pushing_point_follows_the_arc(radius):
    """Fig. 8b substitute: a 150 mm stroke on an arc of radius |R| through (0, 0) with its
    centre at (0, R). The kinematic pushing point stays on the circle, runs from M to N in
    one stroke time, and the ends sit at the sagitta |R| - sqrt(R^2 - B^2/4)."""
    B = 0.150
    g = _paper(stroke_m=B, start_position_m=-B / 2 + 1e-9, path_radius_m=radius, eccentric_m=0.01)
    centre = np.array([0.0, radius])
    sagitta = abs(radius) - math.sqrt(radius ** 2 - B ** 2 / 4)
    assert g.path.y(B / 2) == pytest.approx(math.copysign(sagitta, radius), abs=1e-15)
    t = np.linspace(0, B / V_T * (1 - 1e-7), 201)
    x = g.path_crossings(t)[:, 0]
    assert x[0] == pytest.approx(-B / 2, abs=1e-6) and x[-1] == pytest.approx(B / 2, abs=1e-6)
    assert np.all(np.diff(x) > 0)
    # the crossing point of the vane blade with the arc, in the world: on the circle
    a = g.rotors[0]
    for ti, xi in zip(t[::20], x[::20]):
        pts = [a.to_world(a.blade.points_uw, phi)[:, :2] for phi in a.vane_angles(float(ti))]
        p = np.array([xi, g.path.y(xi)])
        assert abs(np.linalg.norm(p - centre) - abs(radius)) < 1e-12
        # p lies on one of the blades (distance to the blade line)
        d = min(abs(_cross2(q[1] - q[0], p - q[0])) / np.linalg.norm(q[1] - q[0]) for q in pts)
        assert d < 1e-12
    # still one stroke per 60 deg of rotation, and the rotor speed of the straight design
    assert math.degrees(g.arrive_angle["A"] - g.release_angle["A"]) == pytest.approx(60.0, abs=1e-6)
    assert g.omega_rad_s == pytest.approx(math.pi * V_T / (3 * B))
    assert np.allclose(g.path_xy[:, 1], g.path.y(g.path_xy[:, 0]))


def test_rotor_ramp_starts_from_rest_and_delays_reach_times_by_half_the_ramp():
    ramp = 1e-4
    g0, g1 = _paper(), _paper(ramp_s=ramp)
    a = g1.rotors[0]
    p = np.array([[0.0, 0.0, 0.094]])
    assert np.all(a.world_velocity(p, 0.0) == 0.0)
    np.testing.assert_allclose(a.world_velocity(p, 2 * ramp), g0.rotors[0].world_velocity(p, 0.0))
    np.testing.assert_allclose(g1.reach_times(0.0142, "A"), g0.reach_times(0.0142, "A")[:2] + ramp / 2,
                               atol=1e-15)
    assert a.time_of_clock(a.clock(0.3 * ramp)[0]) == pytest.approx(0.3 * ramp, rel=1e-9)
