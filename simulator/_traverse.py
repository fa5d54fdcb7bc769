"""Rotary-vane traverse: two counter-rotating rotors of vanes, geometry and kinematics.

Coordinate frame (the winder frame, docs/winder.md): ``x`` along the package
axis (the traverse direction, ``x = 0`` mid-stroke), ``z`` vertical up (the
filament runs down from the eyelet to the package), ``y`` horizontal,
completing a right-handed frame. The filament crosses the *traverse plane*
``z = z_T`` near the *path line* ``y = y_path``.

Rotors. Rotor A and rotor B have axes parallel to ``z`` through the pivots
``(x_p, y_p)`` in the plane; their vanes (blades) lie in the parallel planes
``z_T + gap/2`` (A) and ``z_T - gap/2`` (B). Each rotor carries
``n_vanes`` identical blades ``2 pi / n_vanes`` apart. A blade is a planar
curve in the *rotor frame* ``(u, w)``: a polyline or a circular arc. The world
point of rotor-frame point ``(u, w)`` of a vane at angle ``phi`` is::

    pivot + (u cos phi - w sin phi) e_x + (u sin phi + w cos phi) e_y

(``phi`` measured from ``+x`` toward ``+y``, i.e. counter-clockwise about
``+z``). Rotor A turns clockwise (``phi`` decreasing) and pushes the filament
toward ``+x`` (from M at ``x = -B/2`` to N at ``x = +B/2``); rotor B turns
counter-clockwise and pushes it back. Vane ``k`` of a rotor has
``phi_k(t) = theta(t) + 2 pi k / n_vanes``.

Kinematics. Each vane pushes over one stroke per double stroke, so the rotor
angular speed is ``omega = pi v_t / (n_vanes B)`` for mean traverse speed
``v_t`` and stroke (package width) ``B``; e.g. 4.267 m/s and 90 mm with 3
vanes give 474 rpm and 60 deg of rotation per stroke (physics.md §3.1). The
default blades are radial straight edges (``w = 0``, ``u`` from the hub to
the tip); the tip reaches the path exactly at the stroke end the rotor pushes
toward, where it releases the filament. The two pivots are offset along
``x`` by the eccentric distance ``e`` (A at ``-e/2``, B at ``+e/2``) and lie
at the distance ``h`` from the path for which a radial blade sweeps the
stroke in exactly ``pi / n_vanes``. The pushing point then moves along the
path at the speed ``h omega / cos^2(angle)``, not constant: the classic
rotary-traverse speed profile. ``handover_offset_s`` is the time by which the
arriving vane reaches the stroke end *after* the departing vane releases the
filament there (negative: it arrives early, the paper's recommendation is
``-2.1e-4 s``), timed between the blade mid-lines at N or, with
``contact_offset_m`` (as the scenes do), at the filament: from the moment A's
round tip lets it go to the moment B's face reaches it. ``phase_error_rad``
adds a rotor B phase error.

Traverse path. For ``B <= 90 mm`` the vane-pushed path is the straight line
``y = y_path`` (the paper's Figure 8a); a guide slot along it (two edges
``rail_clearance_m`` apart) holds the filament on the path against the
blades' push across it. Wider packages need the curved path of the paper's
Figure 8b, whose design rule the paper does not give: here the guide rail is
a circular arc in the traverse plane (:class:`TraversePath`, radius
``path_radius_m``) through ``(0, y_path)`` with its centre at ``(0, y_path +
R)``, so the pushed point follows ``y(x) = y_path + R - sgn(R) sqrt(R^2 -
x^2)`` and the stroke ends are displaced by the sagitta ``|R| - sqrt(R^2 -
B^2/4)`` (toward ``+y``, away from the pivots, for ``R > 0``). The pivots are
placed at the distance ``h`` from the chord through the two stroke ends, so a
radial blade still sweeps the stroke in ``pi / n_vanes``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Blade", "Rotor", "TraversePath", "TraverseGeometry", "design_traverse", "STRAIGHT_PATH_MAX_WIDTH_M",
           "min_apex_height_m", "returning_vane_force_N", "lay_lag_m", "handover_time_scale_s"]

#: package widths up to this use a straight traverse path (paper, Fig. 8)
STRAIGHT_PATH_MAX_WIDTH_M = 0.090


def lay_lag_m(free_length_m: float, line_speed_m_s: float, traverse_speed_m_s: float) -> float:
    """Lag ``v_t a / v`` [m] of the lay point behind the traverse point in a steady stroke.

    The material is laid on the package without axial slip, so the lay point
    ``x_w`` follows ``dx_w/dt = v (x_T - x_w) / a`` over the free length `a`
    between lay point and traverse; at constant traverse speed ``v_t`` it
    trails by ``v_t a / v`` (the lower span leans at the lay angle).
    """
    return abs(traverse_speed_m_s) * free_length_m / abs(line_speed_m_s)


def returning_vane_force_N(tension_N: float, x_m: float, apex_height_m: float, line_speed_m_s: float,
                           traverse_speed_m_s: float) -> float:
    """Quasi-static normal force [N] of the returning vane at ``|x|`` from mid-stroke.

    The vane pushes the filament back toward the centre at ``v_t``. The apex
    (eyelet) `apex_height_m` ``= b`` above the traverse on the centre line
    pulls it the same way with ``T |x| / b``; the lay point, trailing by the
    lay lag, holds it back with ``T v_t / v`` (slope of the lower span). Small
    angles: ``f = T (v_t / v - |x| / b)``; a negative value means the filament
    runs ahead of the vane (no carrying). ``T`` is the span tension (in a
    moving span the effective ``T - rhoA v^2`` multiplies both terms alike).
    """
    return tension_N * (abs(traverse_speed_m_s) / abs(line_speed_m_s) - abs(x_m) / apex_height_m)


def min_apex_height_m(x_m: float, line_speed_m_s: float, traverse_speed_m_s: float) -> float:
    """Smallest apex height ``b = |x| v / v_t`` [m] at which a returning vane carries the filament at `x_m`.

    The zero of :func:`returning_vane_force_N`; 0.559 m at the 45 mm stroke end
    of the paper's case (53 m/s, 4.267 m/s).
    """
    return abs(x_m) * abs(line_speed_m_s) / abs(traverse_speed_m_s)


def handover_time_scale_s(free_length_m: float, line_speed_m_s: float) -> float:
    """Time scale ``a / v`` [s] of the no-contact interval at a handover without pinch.

    Released at the stroke end, the filament relaxes onto the line to the lay
    point, which trails by the lay lag ``v_t a / v``; the returning vane,
    moving at about ``v_t``, needs about ``a / v`` to cover that lag. An upper
    estimate: the upper span resists the relaxation and the vane catches the
    filament earlier (0.68 a/v in the 90 mm scene).
    """
    return free_length_m / abs(line_speed_m_s)


@dataclass(frozen=True)
class TraversePath:
    """The path of the pushed filament point in the traverse plane.

    Attributes
    ----------
    y_path_m : float
        ``y`` [m] of the path at mid-stroke ``x = 0``.
    radius_m : float
        ``inf``: the straight line ``y = y_path``. Finite: a circular arc of
        radius ``|R|`` through ``(0, y_path)`` with centre ``(0, y_path + R)``.
    """

    y_path_m: float
    radius_m: float = math.inf

    @property
    def straight(self) -> bool:
        return not math.isfinite(self.radius_m)

    def y(self, x):
        """``y(x)`` [m] of the path at `x` [m] (scalar or array, ``|x| < |R|``)."""
        x = np.asarray(x, float)
        if self.straight:
            return self.y_path_m + 0.0 * x
        r = self.radius_m
        return self.y_path_m + r - math.copysign(1.0, r) * np.sqrt(r * r - x * x)

    def tangent(self, x: float) -> np.ndarray:
        """Unit tangent (2,) of the path at `x`, pointing toward ``+x``."""
        if self.straight:
            return np.array([1.0, 0.0])
        r = self.radius_m
        d = np.array([1.0, math.copysign(1.0, r) * x / math.sqrt(r * r - x * x)])
        return d / np.linalg.norm(d)

    def polyline(self, half_m: float, n: int = 65) -> np.ndarray:
        """Points (n, 2) [m] of the path over ``x`` in ``[-half_m, half_m]``."""
        x = np.linspace(-half_m, half_m, n if not self.straight else 2)
        return np.stack([x, self.y(x)], axis=1)

    def crossings(self, p0: np.ndarray, p1: np.ndarray) -> list[float]:
        """``x`` [m] where the segment `p0` -> `p1` (2D points) crosses the path."""
        d = p1 - p0
        if self.straight:
            dy0, dy1 = p0[1] - self.y_path_m, p1[1] - self.y_path_m
            if dy0 == 0.0:
                return [float(p0[0])]
            if dy0 * dy1 < 0:
                return [float(p0[0] + dy0 / (dy0 - dy1) * d[0])]
            return []
        r = self.radius_m
        c = np.array([0.0, self.y_path_m + r])
        f = p0 - c
        qa, qb, qc = d @ d, 2.0 * f @ d, f @ f - r * r
        disc = qb * qb - 4.0 * qa * qc
        if disc < 0.0:
            return []
        out = []
        for sg in (-1.0, 1.0):
            u = (-qb + sg * math.sqrt(disc)) / (2.0 * qa)
            p = p0 + u * d
            # the branch through (0, y_path): on the near side of the centre
            if 0.0 <= u < 1.0 and math.copysign(1.0, r) * (p[1] - c[1]) < 0.0:
                out.append(float(p[0]))
        return out


@dataclass(frozen=True)
class Blade:
    """A blade outline in the rotor frame.

    Attributes
    ----------
    points_uw : ndarray of shape (k, 2)
        Polyline vertices ``(u, w)`` [m] (arcs are stored discretised for
        kinematics; ``arc`` keeps the exact description for contact).
    arc : tuple or None
        ``(u_c, w_c, radius, a0, a1)`` of an arc blade [m, m, m, rad, rad].
    edge_radius_m : float
        Half thickness of the blade edge [m].
    """

    points_uw: np.ndarray
    arc: tuple | None = None
    edge_radius_m: float = 5e-4

    @classmethod
    def from_arc(cls, centre_uw, radius, a0, a1, *, edge_radius_m: float = 5e-4) -> "Blade":
        a = np.linspace(a0, a1, 65)
        pts = np.asarray(centre_uw, float) + radius * np.stack([np.cos(a), np.sin(a)], axis=1)
        return cls(pts, (float(centre_uw[0]), float(centre_uw[1]), float(radius), float(a0), float(a1)),
                   edge_radius_m)

    def self_intersection(self) -> tuple[int, int] | None:
        """Indices of the first pair of non-adjacent crossing segments, or None."""
        p = self.points_uw
        n = len(p) - 1
        for i in range(n):
            for j in range(i + 2, n):
                if _segments_cross(p[i], p[i + 1], p[j], p[j + 1]):
                    return i, j
        return None


def _segments_cross(a, b, c, d) -> bool:
    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    return o1 * o2 < 0 and o3 * o4 < 0


@dataclass(frozen=True)
class Rotor:
    """One rotor: pivot, sense, phase and blades.

    Attributes
    ----------
    name : str
        ``"A"`` or ``"B"``.
    pivot : ndarray of shape (3,)
        Pivot in the rotor's blade plane [m].
    omega_rad_s : float
        Signed angular speed about ``+z`` [rad/s] (A negative, B positive).
    theta0_rad : float
        Angle of vane 0 at ``t = 0`` [rad].
    n_vanes : int
    blade : Blade
    ramp_s : float
        Start-up time [s] of both rotors from rest: the rotor clock is
        ``g(t) = t/2 - ramp/(2 pi) sin(pi t / ramp)`` for ``t < ramp`` and
        ``t - ramp/2`` after (speed ``omega (1 - cos(pi t/ramp))/2``, as the
        line-speed ramp); ``phi = theta0 + omega g(t)``.
    """

    name: str
    pivot: np.ndarray
    omega_rad_s: float
    theta0_rad: float
    n_vanes: int
    blade: Blade
    ramp_s: float = 0.0

    def clock(self, t: float) -> tuple[float, float]:
        """Rotor clock ``g(t)`` [s] and its rate ``g'(t)`` [-]."""
        r = self.ramp_s
        if r <= 0.0 or t >= r:
            return t - 0.5 * r, 1.0
        if t <= 0.0:
            return 0.0, 0.0
        return 0.5 * t - r / (2 * np.pi) * math.sin(np.pi * t / r), 0.5 * (1 - math.cos(np.pi * t / r))

    def time_of_clock(self, g: float) -> float:
        """Inverse of :meth:`clock` for ``g >= 0`` [s]."""
        r = self.ramp_s
        if r <= 0.0 or g >= 0.5 * r:
            return g + 0.5 * r
        lo, hi = 0.0, r
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            if self.clock(mid)[0] < g:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    def vane_angles(self, t: float) -> np.ndarray:
        """Angles ``phi_k`` [rad] of all vanes at time `t` [s], shape (n_vanes,)."""
        g = self.clock(t)[0]
        return self.theta0_rad + self.omega_rad_s * g + 2 * np.pi * np.arange(self.n_vanes) / self.n_vanes

    def to_world(self, uw: np.ndarray, phi: float) -> np.ndarray:
        """World points (k, 3) [m] of rotor-frame points `uw` (k, 2) at vane angle `phi`."""
        c, s = math.cos(phi), math.sin(phi)
        u, w = uw[:, 0], uw[:, 1]
        return self.pivot + np.stack([u * c - w * s, u * s + w * c, np.zeros_like(u)], axis=1)

    def world_velocity(self, points: np.ndarray, t: float) -> np.ndarray:
        """Velocity (k, 3) [m/s] of rotor-fixed world `points` (k, 3) at `t`: ``omega g' e_z x (p - pivot)``."""
        rel = points - self.pivot
        w = self.omega_rad_s * self.clock(t)[1]
        return w * np.stack([-rel[:, 1], rel[:, 0], np.zeros(len(rel))], axis=1)

    def path_crossing(self, phi: float, y_path: float, radius_m: float = math.inf) -> float:
        """``x`` [m] where the blade at angle `phi` crosses the path (nan if it does not).

        The path is ``TraversePath(y_path, radius_m)`` (default the straight line
        ``y = y_path``). With several crossings the one nearest the pivot's ``x``
        is returned.
        """
        path = TraversePath(y_path, radius_m)
        p = self.to_world(self.blade.points_uw, phi)[:, :2]
        xs = [x for i in range(len(p) - 1) for x in path.crossings(p[i], p[i + 1])]
        if path.straight and p[-1, 1] == y_path:
            xs.append(float(p[-1, 0]))
        if not xs:
            return math.nan
        xs = np.asarray(xs)
        return float(xs[np.argmin(np.abs(xs - self.pivot[0]))])


@dataclass(frozen=True)
class TraverseGeometry:
    """A designed rotary traverse with its schedule.

    Attributes
    ----------
    rotors : tuple of Rotor
        ``(A, B)``.
    stroke_m : float
        Package width ``B`` [m].
    traverse_speed_m_s : float
        Mean traverse speed ``v_t`` [m/s].
    z_plane_m, y_path_m : float
        Traverse plane height and path line [m].
    path_xy : ndarray of shape (k, 2)
        The traverse path in the plane over the stroke (straight: its two ends;
        curved: 65 points of the arc) [m].
    handover_offset_s : float
    reach_times_s : dict
        ``{"A": [...], "B": [...]}``: times [s] at which a vane of each rotor
        reaches its stroke end (A: N, release; B: N, arrival; and so on), from
        the kinematics alone.
    """

    rotors: tuple[Rotor, Rotor]
    stroke_m: float
    traverse_speed_m_s: float
    z_plane_m: float
    y_path_m: float
    path_xy: np.ndarray
    handover_offset_s: float
    period_s: float
    release_angle: dict = field(default_factory=dict)
    arrive_angle: dict = field(default_factory=dict)
    path_radius_m: float = math.inf

    @property
    def path(self) -> TraversePath:
        """The path of the pushed point (straight or the arc of ``path_radius_m``)."""
        return TraversePath(self.y_path_m, self.path_radius_m)

    @property
    def omega_rad_s(self) -> float:
        return abs(self.rotors[0].omega_rad_s)

    @property
    def rotor_speed_rpm(self) -> float:
        return self.omega_rad_s * 60 / (2 * np.pi)

    @property
    def double_strokes_per_s(self) -> float:
        return self.traverse_speed_m_s / (2 * self.stroke_m)

    def lay_angle_rad(self, line_speed_m_s: float) -> float:
        """Helix (lay) angle ``atan(v_t / v)`` [rad] at line speed `line_speed_m_s`."""
        return math.atan2(self.traverse_speed_m_s, abs(line_speed_m_s))

    def path_crossings(self, t: np.ndarray) -> np.ndarray:
        """Kinematic pushing points: ``x`` [m] where a vane of rotor A (column 0) and of
        rotor B (column 1) crosses the path inside the stroke at times `t`, shape
        ``(n_t, 2)``, nan where no vane of that rotor is on the path (ignores the
        filament's response)."""
        t = np.atleast_1d(np.asarray(t, float))
        out = np.full((t.size, 2), np.nan)
        half = self.stroke_m / 2 * (1 + 1e-9)
        for i, ti in enumerate(t):
            for j, rotor in enumerate(self.rotors):
                for phi in rotor.vane_angles(float(ti)):
                    x = rotor.path_crossing(float(phi), self.y_path_m, self.path_radius_m)
                    if np.isfinite(x) and -half <= x <= half:
                        out[i, j] = x
        return out

    def reach_times(self, t_end: float, rotor: str) -> np.ndarray:
        """Times in ``[0, t_end]`` [s] at which a vane of `rotor` is at its stroke-end angle
        (A releases at N, B arrives at N; A arrives at M, B releases at M)."""
        r = self.rotors[0] if rotor == "A" else self.rotors[1]
        out = []
        step = 2 * np.pi / r.n_vanes / abs(r.omega_rad_s)
        for target in (self.release_angle[rotor], self.arrive_angle[rotor]):
            # rotor clock g at which theta0 + omega g + k (2 pi / n) = target (mod 2 pi)
            g_first = ((target - r.theta0_rad) / r.omega_rad_s) % step
            g_end = r.clock(t_end)[0]
            out.extend(r.time_of_clock(g) for g in np.arange(g_first, g_end + 1e-15, step))
        return np.sort(np.asarray(out))

    def describe(self) -> dict:
        """JSON summary: blade outline, pivots, plane, kinematics (summary.json ``traverse``)."""
        a, b = self.rotors
        return {
            "frame": "x traverse (package axis), y horizontal, z up; vane angle phi from +x toward +y "
                     "(counter-clockwise about +z); world point of rotor-frame (u, w) = pivot + "
                     "(u cos phi - w sin phi, u sin phi + w cos phi, 0)",
            "plane_normal": [0.0, 0.0, 1.0],
            "plane_z_m": self.z_plane_m,
            "path_y_m": self.y_path_m,
            "path_radius_m": self.path_radius_m if math.isfinite(self.path_radius_m) else None,
            "path_xy_m": self.path_xy.tolist(),
            "stroke_m": self.stroke_m,
            "traverse_speed_m_s": self.traverse_speed_m_s,
            "rotor_speed_rpm": self.rotor_speed_rpm,
            "double_strokes_per_s": self.double_strokes_per_s,
            "handover_offset_s": self.handover_offset_s,
            "ramp_s": a.ramp_s,
            "n_vanes": a.n_vanes,
            "blade_outline_uw_m": a.blade.points_uw.tolist(),
            "blade_edge_radius_m": a.blade.edge_radius_m,
            "rotors": {r.name: {"pivot_m": r.pivot.tolist(), "omega_rad_s": r.omega_rad_s,
                                "theta0_rad": r.theta0_rad, "blade_outline_uw_m": r.blade.points_uw.tolist()}
                       for r in (a, b)},
        }


def _pivot_distance(stroke: float, ecc: float, sweep: float) -> float:
    """Distance ``h`` from the path at which a radial blade from a pivot at ``x = -e/2``
    sweeps the stroke ``[-B/2, B/2]`` in the angle `sweep` [rad] (bisection)."""
    def span(h):
        return math.atan2(stroke / 2 + ecc / 2, h) - math.atan2(-stroke / 2 + ecc / 2, h)
    lo, hi = 1e-6, 1e3 * stroke
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if span(mid) > sweep:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _tip_release(rotor: Rotor, h: float, distance: float) -> tuple[float, float]:
    """Vane angle [rad] and ``x`` [m] at which rotor A's blade tip lets the filament go at N.

    After its mid-line passes N the tip end (the centre of the round blade end,
    the last outline point, at polar ``(rho_t, alpha_t)`` in the rotor frame)
    dips toward the pivots; it pushes the filament with its round end until it
    is `distance` (filament radius + edge half thickness) below the chord of the
    stroke ends, ``h - distance`` from the pivot's line. The filament is left
    right above the tip end.
    """
    u, w = rotor.blade.points_uw[-1]
    rho, alpha = math.hypot(u, w), math.atan2(w, u)
    phi = math.asin(min((h - distance) / rho, 1.0)) - alpha
    return phi, float(rotor.pivot[0] + rho * math.cos(phi + alpha))


def _check_reach(path: TraversePath, half: float, rotors) -> None:
    """Raise ValueError if a blade cannot reach every path point of the stroke.

    A radially monotone blade from hub radius ``r_h`` to tip ``r_t`` crosses
    a path point exactly when the point's distance from the pivot lies in
    ``[r_h, r_t]``.
    """
    pts = path.polyline(half, 129)
    for rotor in rotors:
        radii = np.hypot(*rotor.blade.points_uw.T)
        dist = np.hypot(*(pts - rotor.pivot[:2]).T)
        out = (dist < radii.min() - 1e-9) | (dist > radii.max() + 1e-9)
        if np.any(out):
            x = pts[np.argmax(out), 0]
            raise ValueError(f"blade (radii {radii.min():.6g}..{radii.max():.6g} m) of rotor {rotor.name} "
                             f"never reaches the {'straight' if path.straight else 'curved'} path at "
                             f"x = {x:.6g} m")


def _angle_through(rotor: Rotor, point_xy) -> float:
    """Vane angle ``phi`` [rad, in (-pi, pi]] at which the blade passes through `point_xy`.

    The blade must be radially monotone (each radius met once), so the blade
    point at the point's radius is unique; raises ValueError if the point's
    radius is outside the blade's radial extent (the blade never reaches it).
    """
    rel = np.asarray(point_xy, float) - rotor.pivot[:2]
    rho = float(np.hypot(*rel))
    pts = rotor.blade.points_uw
    radii = np.hypot(pts[:, 0], pts[:, 1])
    if rho < radii.min() - 1e-12 or rho > radii.max() + 1e-12:
        raise ValueError(f"blade (radii {radii.min():.6g}..{radii.max():.6g} m) never reaches the "
                         f"point at radius {rho:.6g} m from the pivot of rotor {rotor.name}")
    rho = min(max(rho, radii.min()), radii.max())
    i = int(np.searchsorted(radii, rho, side="left"))
    i = min(max(i, 1), len(pts) - 1)
    f = (rho - radii[i - 1]) / (radii[i] - radii[i - 1])
    # exact radius on the segment: solve |p0 + s d| = rho near the linear guess
    p0, d = pts[i - 1], pts[i] - pts[i - 1]
    A, Bq, C = d @ d, 2 * p0 @ d, p0 @ p0 - rho * rho
    disc = max(Bq * Bq - 4 * A * C, 0.0)
    roots = [(-Bq + sg * math.sqrt(disc)) / (2 * A) for sg in (1, -1)]
    s_par = min(roots, key=lambda r: abs(r - f))
    q = p0 + s_par * d
    alpha = math.atan2(q[1], q[0])
    return math.atan2(rel[1], rel[0]) - alpha


def _face_offset(rotor: Rotor, phi: float, point_xy, distance: float, tangent: np.ndarray) -> float:
    """Offset along the path [m] from the blade mid-line to a filament touching its face.

    The filament axis lies `distance` (filament radius plus edge half thickness)
    from the mid-line along the blade normal; along the path (unit `tangent`)
    that is ``distance / |sin beta|``, with ``beta`` the angle between the
    blade (its segment through `point_xy` at vane angle `phi`) and the path.
    """
    rel = np.asarray(point_xy, float) - rotor.pivot[:2]
    rho = float(np.hypot(*rel))
    pts = rotor.to_world(rotor.blade.points_uw, phi)[:, :2] - rotor.pivot[:2]
    radii = np.hypot(pts[:, 0], pts[:, 1])
    i = int(min(max(np.searchsorted(radii, rho), 1), len(pts) - 1))
    d = pts[i] - pts[i - 1]
    sin_beta = abs(d[0] * tangent[1] - d[1] * tangent[0]) / float(np.hypot(*d))
    return distance / max(sin_beta, 1e-3)


def design_traverse(*, stroke_m: float, traverse_speed_m_s: float, z_plane_m: float, y_path_m: float,
                    start_position_m: float, handover_offset_s: float = 0.0,
                    phase_error_rad: float = 0.0, n_vanes: int = 3, eccentric_m: float = 0.01,
                    plane_gap_m: float = 0.004, hub_radius_m: float = 0.02,
                    edge_radius_m: float = 5e-4, blade: Blade | None = None,
                    ramp_s: float = 0.0, contact_offset_m: float = 0.0,
                    path_radius_m: float = math.inf) -> TraverseGeometry:
    """Design the two rotors from stroke and traverse speed and phase them.

    Parameters
    ----------
    stroke_m, traverse_speed_m_s : float
        Package width ``B`` [m] and mean traverse speed ``v_t`` [m/s].
    z_plane_m, y_path_m : float
        Traverse plane and path line [m].
    start_position_m : float
        ``x`` [m] of the pushing point at ``t = 0``; rotor A is pushing toward N.
    handover_offset_s, phase_error_rad : float
        Arrival of rotor B's vane at N relative to rotor A's release there [s];
        extra phase of rotor B [rad].
    n_vanes : int
    eccentric_m : float
        Pivot offset ``e`` between the rotor axes, along ``x`` [m].
    plane_gap_m : float
        Distance between the two blade planes [m].
    hub_radius_m, edge_radius_m : float
        Inner end of the default radial blades and blade edge half thickness [m].
    ramp_s : float
        Rotor start-up ramp [s] (see :class:`Rotor`); the phases and the handover
        offset hold on the rotor clock, so reach times after the ramp shift by
        ``ramp_s / 2``.
    blade : Blade, optional
        A custom blade outline (rotor frame; used for both rotors, mirrored
        ``w -> -w`` for B). Default: radial straight blades.
    contact_offset_m : float
        Filament radius plus blade edge half thickness ``d`` [m]. With 0 the
        handover offset is timed between the blade mid-lines at N; otherwise at
        the filament: A lets it go when the round end of its tip has dipped
        ``d`` below the stroke-end chord (:func:`_tip_release`), at ``x_r``
        just beyond N, and B's face reaches it there when B's mid-line is at
        ``x_r + c_B`` (``c_B = d / sin beta_B``, ``beta_B`` the angle between
        blade and path). With ``handover_offset_s = 0`` B touches the filament
        the moment A lets it go; > 0 it arrives late (a free gap), < 0 early (the
        filament is pinched between the crossing blades).
    path_radius_m : float
        ``inf`` (default): straight path, for ``B <= 90 mm`` only. Finite: the
        curved path of the paper's Fig. 8b, an arc of this signed radius
        (:class:`TraversePath`); required above 90 mm.

    Raises
    ------
    ValueError
        If a blade never reaches the filament path or does not span the stroke
        (the message names the cause; the scene loader maps it to the field).
    """
    B, v_t, n = float(stroke_m), float(traverse_speed_m_s), int(n_vanes)
    path = TraversePath(float(y_path_m), float(path_radius_m))
    if path.straight and B > STRAIGHT_PATH_MAX_WIDTH_M + 1e-12:
        raise ValueError(f"package width {B} m > {STRAIGHT_PATH_MAX_WIDTH_M} m needs the curved "
                         "traverse path of the paper's Fig. 8b: give its radius (path_radius_m)")
    if not path.straight and abs(path.radius_m) <= B / 2 * (1 + 1e-9):
        raise ValueError(f"path radius {path.radius_m} m must exceed half the stroke ({B / 2} m)")
    omega = math.pi * v_t / (n * B)
    sweep = math.pi / n
    half = B / 2
    y_end = float(path.y(half))            # both stroke ends: the chord M-N of the path
    h = _pivot_distance(B, eccentric_m, sweep)
    pivot_a = np.array([-eccentric_m / 2, y_end - h, z_plane_m + plane_gap_m / 2])
    pivot_b = np.array([+eccentric_m / 2, y_end - h, z_plane_m - plane_gap_m / 2])
    tip = math.hypot(B / 2 + eccentric_m / 2, h)
    if blade is None:
        blade = Blade(np.array([[hub_radius_m, 0.0], [tip, 0.0]]), None, edge_radius_m)
    if blade.self_intersection() is not None:
        raise ValueError(f"blade outline self-intersects (segments {blade.self_intersection()})")
    radii = np.hypot(blade.points_uw[:, 0], blade.points_uw[:, 1])
    if np.any(np.diff(radii) <= 0):
        raise ValueError("blade outline must run from hub to tip with strictly increasing radius")
    mirrored = Blade(blade.points_uw * np.array([1.0, -1.0]),
                     None if blade.arc is None else (blade.arc[0], -blade.arc[1], blade.arc[2],
                                                     -blade.arc[4], -blade.arc[3]),
                     blade.edge_radius_m)
    a = Rotor("A", pivot_a, -omega, 0.0, n, blade)
    b = Rotor("B", pivot_b, +omega, 0.0, n, mirrored)
    _check_reach(path, half, (a, b))
    phi_a_n, phi_a_m = _angle_through(a, (half, y_end)), _angle_through(a, (-half, y_end))
    phi_b_n, phi_b_m = _angle_through(b, (half, y_end)), _angle_through(b, (-half, y_end))
    for rotor, sw in (("A", phi_a_m - phi_a_n), ("B", phi_b_m - phi_b_n)):
        if abs(sw - sweep) > 1e-3 * sweep:
            raise ValueError(f"rotor {rotor} blade sweeps the stroke in {math.degrees(sw):.4g} deg, "
                             f"but {n} vanes at the rotor speed set by the traverse speed need "
                             f"{math.degrees(sweep):.4g} deg")
    if not -half <= start_position_m <= half:
        raise ValueError(f"start position {start_position_m} m is outside the stroke")
    phi_a0 = _angle_through(a, (start_position_m, float(path.y(start_position_m))))
    phi_a_rel, phi_b_touch = phi_a_n, phi_b_n
    if contact_offset_m > 0.0:
        phi_a_rel, x_rel = _tip_release(a, h, contact_offset_m)
        x_touch = half
        for _ in range(2):     # B's face angle at its own crossing: one fixed-point update
            phi_b_touch = _angle_through(b, (x_touch, float(path.y(x_touch))))
            c_b = _face_offset(b, phi_b_touch, (x_touch, float(path.y(x_touch))), contact_offset_m,
                               path.tangent(half))
            x_touch = x_rel + c_b * path.tangent(half)[0]
        phi_b_touch = _angle_through(b, (x_touch, float(path.y(x_touch))))
    t_rel = (phi_a0 - phi_a_rel) / omega
    theta_b0 = phi_b_touch - omega * (t_rel + handover_offset_s) + phase_error_rad
    a = Rotor("A", pivot_a, -omega, phi_a0, n, blade, ramp_s)
    b = Rotor("B", pivot_b, +omega, theta_b0, n, mirrored, ramp_s)
    return TraverseGeometry((a, b), B, v_t, z_plane_m, y_path_m, path.polyline(half),
                            float(handover_offset_s), 2 * B / v_t,
                            release_angle={"A": phi_a_rel, "B": phi_b_m},
                            arrive_angle={"A": phi_a_m, "B": phi_b_touch},
                            path_radius_m=path.radius_m)
