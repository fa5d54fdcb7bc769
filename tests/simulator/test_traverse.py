"""Rotary traverse kinematics against physics.md §3 (stroke, speed, lay angle, rpm)."""

import math

import numpy as np
import pytest

from simulator._traverse import Blade, design_traverse

V_T = 0.0607 / 0.014226          # physics.md §3.1: 4.267 m/s
LINE = 3180 / 60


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
    with pytest.raises(ValueError, match="spatial-curve"):
        _paper(stroke_m=0.15)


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
