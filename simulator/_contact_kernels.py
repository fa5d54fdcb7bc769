"""Compiled (numba) contact evaluation of one body: detection, laws, loads, Jacobian blocks.

Private. The contact bodies (``simulator._bodies.ContactBody``) evaluate a body
at one state ``(t, x, xd)`` either through the NumPy path (``_detect`` and
``_forces``, vectorised over contact points, the reference) or, when the body's
geometry, normal law and friction law are of the kinds compiled here, through
one call of :func:`evaluate_frame` (the compiled twin of ``_detect`` +
``_forces``); :func:`jacobian_blocks` is the compiled twin of
:func:`jacobian_blocks_numpy`. Tests assert that the two paths agree to 1e-12.

A body at time ``t`` is a :class:`Frame`: flat arrays of segments (a point is a
segment with ``A == B``) grouped into shapes, each with its thickness offset,
an optional bore axis (inside contact) and a rigid surface motion ``v(P) = u +
w x (P - o)`` [m/s].

Contact points are rows of a float array with the columns ``COL_*`` below (the
quantities the force, power, Jacobian and recording need), plus their element
index and the index of their shape.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from ._geometry import CP_C, CP_DIST, CP_PARAM, CP_R, CP_S, CP_SEGMENT, CP_SIZE, CP_XI, _closest_element

__all__: list[str] = []

# --- contact-point row layout ------------------------------------------------------------
COL_XI = 0
COL_N = 1            # unit normal (3), pushing the filament away from the body
COL_F = 4            # normal force magnitude f [N]
COL_FD = 5           # df/ddelta [N/m]
COL_FV = 6           # df/ddelta_dot [N s/m]
COL_LOAD = 7         # total force on the filament F (3) [N]
COL_FT = 10          # friction force (3) [N]
COL_DFT_DV = 13      # dF_t/dv_t (3 x 3, row-major) [N s/m]
COL_DFT_DFN = 22     # dF_t/df_n (3) [-]
COL_DIST = 25        # distance used by the geometric stiffness [m]
COL_INSIDE = 26      # 1.0 for a bore (inside) contact
COL_TB = 27          # unit body tangent (3)
COL_SLOPE = 30       # filament slope r' (3)
COL_VREL = 33        # material velocity relative to the body surface (3) [m/s]
COL_DELTA = 36       # penetration [m]
COL_DELTA_DOT = 37   # penetration rate [m/s]
COL_ELASTIC = 38     # elastic part of the normal force (law at delta_dot = 0) [N]
COL_NODAL = 39       # consistent nodal load S^T F (12) [N, N m]
N_COLS = 51

# --- shape row layout of a Frame -----------------------------------------------------------
SH_RADIUS, SH_INSIDE, SH_AXIS, SH_U, SH_W, SH_O, SH_LO, SH_HI = 0, 1, 2, 5, 8, 11, 14, 17
SH_SIZE = 20

#: law kinds of the compiled normal laws
LAW_HYSTERESIS, LAW_LINEAR = 0, 1
#: friction coefficient kinds
MU_CONSTANT, MU_LINEAR = 0, 1


class Frame(NamedTuple):
    """Geometry of one body at one instant, as flat arrays (a named tuple: one is made per
    instant).

    Attributes
    ----------
    segments : ndarray of shape (m, 6)
        Segment ends ``A``, ``B`` [m] (``A == B`` for a point).
    ranges : ndarray of shape (g, 2), int64
        Segment rows ``[start, end)`` of each shape.
    shapes : ndarray of shape (g, SH_SIZE)
        Per shape: thickness offset [m], inside flag, bore axis (3), rigid
        motion ``u`` [m/s], ``w`` [rad/s], ``o`` [m] (3 each), bounding box
        ``lo``, ``hi`` of the segments [m].
    labels : tuple of str
        Body name of each shape.
    """

    segments: np.ndarray
    ranges: np.ndarray
    shapes: np.ndarray
    labels: tuple


def law_parameters(law) -> np.ndarray | None:
    """``[kind, K or k, n, chi or c]`` of a compiled normal law, or None for other laws."""
    from ._contact import HertzLankaraniNikravesh, HuntCrossley, LinearSpringDashpot

    if type(law) in (HertzLankaraniNikravesh, HuntCrossley):
        return np.array([LAW_HYSTERESIS, law.stiffness, law.exponent, law.chi], dtype=float)
    if type(law) is LinearSpringDashpot:
        return np.array([LAW_LINEAR, law.stiffness, 1.0, law.damping], dtype=float)
    return None


def friction_parameters(friction) -> np.ndarray | None:
    """``[present, kind, mu0, slope, v_min, v_max, v_reg]`` of a compiled friction law, or None.

    ``present = 0`` (no friction) for ``friction is None``.
    """
    from ._contact import ConstantMu, CoulombFriction, LinearMu

    if friction is None:
        return np.zeros(7)
    if type(friction) is not CoulombFriction:
        return None
    mu = friction.mu
    if type(mu) is ConstantMu:
        return np.array([1.0, MU_CONSTANT, mu.mu, 0.0, 0.0, 0.0, friction.v_reg])
    if type(mu) is LinearMu:
        return np.array([1.0, MU_LINEAR, mu.mu0, mu.slope_s_m, mu.v_min_m_s, mu.v_max_m_s, friction.v_reg])
    return None


@nb.njit(cache=True)
def _normal_law(law, delta, delta_dot):  # pragma: no cover - jitted
    """``(f, df/ddelta, df/ddelta_dot, elastic)`` of ``NormalLaw.evaluate`` for one ``delta > 0``."""
    if law[0] == LAW_HYSTERESIS:
        k, n, chi = law[1], law[2], law[3]
        dn1 = delta ** (n - 1.0)
        elastic = k * dn1 * delta
        damp = 1.0 + chi * delta_dot
        f, fd, fv = elastic * damp, n * k * dn1 * damp, elastic * chi
        el = elastic * (1.0 + chi * 0.0)
    else:
        f, fd, fv = law[1] * delta + law[3] * delta_dot, law[1], law[3]
        el = law[1] * delta + law[3] * 0.0
    if f < 0.0:
        return 0.0, 0.0, 0.0, el
    return f, fd, fv, el


@nb.njit(cache=True)
def _friction(fric, fn, vt, row):  # pragma: no cover - jitted
    """``CoulombFriction.evaluate`` for one point into `row`; returns (clamped, speed)."""
    speed = np.sqrt(vt[0] * vt[0] + vt[1] * vt[1] + vt[2] * vt[2])
    psi = np.sqrt(speed * speed + fric[6] * fric[6])
    clamped = False
    if fric[1] == MU_CONSTANT:
        mu, dmu = fric[2], 0.0
    else:
        clipped = min(max(speed, fric[4]), fric[5])
        clamped = clipped != speed
        mu = fric[2] + fric[3] * clipped
        dmu = 0.0 if clamped else fric[3]
    psi3 = psi ** 3.0
    dirn = max(speed, 1e-300)
    for i in range(3):
        unit_i = vt[i] / psi
        row[COL_FT + i] = -(mu * fn) * unit_i
        row[COL_DFT_DFN + i] = -mu * unit_i
        for j in range(3):
            d_unit = (1.0 if i == j else 0.0) / psi - vt[i] * vt[j] / psi3
            row[COL_DFT_DV + 3 * i + j] = -(mu * fn) * d_unit - (dmu * fn) * (unit_i * (vt[j] / dirn))
    return clamped, speed


@nb.njit(cache=True)
def _hermite(xi, l):  # pragma: no cover - jitted
    """Hermite functions and their x-derivatives at `xi` (``_element.shape_functions`` rows 0, 1)."""
    x2 = xi * xi
    x3 = xi ** 3.0
    n0 = (1 - 3 * x2 + 2 * x3, l * (xi - 2 * x2 + x3), 3 * x2 - 2 * x3, l * (x3 - x2))
    n1 = ((-6 * xi + 6 * x2) / l, 1 - 4 * xi + 3 * x2, (6 * xi - 6 * x2) / l, 3 * x2 - 2 * xi)
    return n0, n1


@nb.njit(cache=True)
def _element_boxes(x, n_e, l, lo, hi):  # pragma: no cover - jitted
    """Boxes of the Bezier control points of every element (``_geometry.element_aabbs``)."""
    for e in range(n_e):
        b = 6 * e
        for c in range(3):
            p0 = x[b + c]
            p1 = x[b + c] + l * x[b + 3 + c] / 3.0
            p2 = x[b + 6 + c] - l * x[b + 9 + c] / 3.0
            p3 = x[b + 6 + c]
            lo[e, c] = min(min(p0, p1), min(p2, p3))
            hi[e, c] = max(max(p0, p1), max(p2, p3))


@nb.njit(cache=True)
def _element(x, e, Ee):  # pragma: no cover - jitted
    """Coordinates (4, 3) of element `e` from the full vector `x` into `Ee`."""
    for a in range(4):
        for c in range(3):
            Ee[a, c] = x[6 * e + 3 * a + c]


@nb.njit(cache=True)
def _gap_bounds(lo, hi, sh, r_f, lower):  # pragma: no cover - jitted
    """Lower bounds (n_e,) of the gap of each element to an outside shape, from the distance
    between their boxes (the element lies in its box, the shape in its own); returns the
    element with the smallest bound."""
    first = 0
    for e in range(lo.shape[0]):
        d2 = 0.0
        for c in range(3):
            d = max(0.0, lo[e, c] - sh[SH_HI + c], sh[SH_LO + c] - hi[e, c])
            d2 += d * d
        lower[e] = np.sqrt(d2) - sh[SH_RADIUS] - r_f
        if lower[e] < lower[first]:
            first = e
    return first


@nb.njit(cache=True)
def _crosses_bore(lo, hi, centre, sh):  # pragma: no cover - jitted
    """False if no point of the box ``[lo, hi]`` lies within the bore radius of the bore's
    plane (so an element in the box is never the one passing through the bore)."""
    a_lo = 0.0
    a_hi = 0.0
    for c in range(3):
        u = (lo[c] - centre[c]) * sh[SH_AXIS + c]
        v = (hi[c] - centre[c]) * sh[SH_AXIS + c]
        a_lo += min(u, v)
        a_hi += max(u, v)
    return a_hi > -sh[SH_RADIUS] - 1e-12 and a_lo < sh[SH_RADIUS] + 1e-12


@nb.njit(cache=True)
def _point(x, xd, e, xi, l, speed, pos, cp, sh, law, fric, row):  # pragma: no cover - jitted
    """Fill the contact row of one penetrating nearest point (``_forces`` for one point).

    `pos` holds the contact normal (3) and ``delta``, ``dist`` and the surface
    point (3) from the detection; returns (clamped friction speed?, speed).
    """
    n0, n1 = _hermite(xi, l)
    b = 6 * e
    slope = np.empty(3)
    vel = np.empty(3)
    vb = np.empty(3)
    for c in range(3):
        slope[c] = n1[0] * x[b + c] + n1[1] * x[b + 3 + c] + n1[2] * x[b + 6 + c] + n1[3] * x[b + 9 + c]
        vel[c] = (n0[0] * xd[b + c] + n0[1] * xd[b + 3 + c] + n0[2] * xd[b + 6 + c] + n0[3] * xd[b + 9 + c]
                  + speed * slope[c])
    # rigid surface velocity u + w x (P - o) at the surface point
    rx = cp[0] - sh[SH_O]
    ry = cp[1] - sh[SH_O + 1]
    rz = cp[2] - sh[SH_O + 2]
    w0, w1, w2 = sh[SH_W], sh[SH_W + 1], sh[SH_W + 2]
    vb[0] = sh[SH_U] + (w1 * rz - w2 * ry)
    vb[1] = sh[SH_U + 1] + (w2 * rx - w0 * rz)
    vb[2] = sh[SH_U + 2] + (w0 * ry - w1 * rx)
    nrm = pos
    dd = 0.0
    vrn = 0.0
    for c in range(3):
        dd += nrm[c] * ((vel[c] - speed * slope[c]) - vb[c])
        vrn += (vel[c] - vb[c]) * nrm[c]
    delta = pos[3]
    delta_dot = -dd
    f, fd, fv, el = _normal_law(law, delta, delta_dot)
    row[COL_XI] = xi
    row[COL_F] = f
    row[COL_FD] = fd
    row[COL_FV] = fv
    row[COL_DELTA] = delta
    row[COL_DELTA_DOT] = delta_dot
    row[COL_ELASTIC] = el
    row[COL_DIST] = pos[4]
    row[COL_INSIDE] = sh[SH_INSIDE]
    vt = np.empty(3)
    for c in range(3):
        row[COL_N + c] = nrm[c]
        row[COL_SLOPE + c] = slope[c]
        row[COL_VREL + c] = vel[c] - vb[c]
        vt[c] = (vel[c] - vb[c]) - vrn * nrm[c]
    clamped, vspeed = False, 0.0
    if fric[0] != 0.0:
        clamped, vspeed = _friction(fric, f, vt, row)
    else:
        for i in range(3):
            row[COL_FT + i] = 0.0
            row[COL_DFT_DFN + i] = 0.0
            for j in range(3):
                row[COL_DFT_DV + 3 * i + j] = 0.0
    for c in range(3):
        row[COL_LOAD + c] = f * nrm[c] + row[COL_FT + c] if fric[0] != 0.0 else f * nrm[c]
    for a in range(4):
        for c in range(3):
            row[COL_NODAL + 3 * a + c] = n0[a] * row[COL_LOAD + c]
    return clamped, vspeed


@nb.njit(cache=True)
def _body_tangent(seg, j0, j1, res, sh, out):  # pragma: no cover - jitted
    """Unit body tangent at the nearest point (``_bodies._body_tangent``): the bore axis of an
    inside contact; else the nearest segment's direction (the following one at a vertex,
    ``s == 1``, as the arc-length lookup of the NumPy path), zero for a point."""
    if sh[SH_INSIDE] != 0.0:
        for c in range(3):
            out[c] = sh[SH_AXIS + c]
        return
    j = j0 + int(res[CP_SEGMENT])
    if res[CP_S] == 1.0 and j + 1 < j1:
        j += 1
    ll = 0.0
    for c in range(3):
        ll += (seg[j, 3 + c] - seg[j, c]) ** 2
    if ll == 0.0:
        out[:] = 0.0
        return
    ln = np.sqrt(ll)
    for c in range(3):
        out[c] = (seg[j, 3 + c] - seg[j, c]) / ln


@nb.njit(cache=True)
def _evaluate_frame(x, xd, n_e, l, r_f, speed, margin, seg, ranges, shapes, law, fric, all_elements,
                    rows, elements, owners, best):  # pragma: no cover - jitted
    """Compiled twin of ``ContactBody._detect`` + ``_forces`` (see :func:`evaluate_frame`)."""
    lo = np.empty((n_e, 3))
    hi = np.empty((n_e, 3))
    _element_boxes(x, n_e, l, lo, hi)
    all_lo = np.empty(3)
    all_hi = np.empty(3)
    for c in range(3):
        all_lo[c] = lo[:, c].min()
        all_hi[c] = hi[:, c].max()
    res = np.empty(CP_SIZE)
    res0 = np.empty(CP_SIZE)
    pos = np.empty(5)
    cp = np.empty(3)
    Ee = np.empty((4, 3))
    lower = np.empty(n_e)
    k = 0
    n_narrow = 0
    n_clamped = 0
    first_clamped = 0.0
    for g in range(ranges.shape[0]):
        sh = shapes[g]
        radius = sh[SH_RADIUS]
        inside = sh[SH_INSIDE] != 0.0
        pad = radius + r_f + margin
        j0, j1 = ranges[g, 0], ranges[g, 1]
        A = seg[j0:j1, 0:3]
        B = seg[j0:j1, 3:6]
        best[g, 0] = np.inf
        best[g, 1] = -1.0
        best[g, 2] = 0.0
        if not all_elements:      # a shape clear of the whole filament's box costs no element work
            near = True
            for c in range(3):
                if not (all_lo[c] <= sh[SH_HI + c] + pad and all_hi[c] >= sh[SH_LO + c] - pad):
                    near = False
            if not near:
                continue
        prune = all_elements and not inside
        bound = np.inf
        e0 = -1
        if prune:                 # recording: the gap of the most promising element bounds the rest
            e0 = _gap_bounds(lo, hi, sh, r_f, lower)
            _element(x, e0, Ee)
            _closest_element(Ee, l, A, B, 9, 8, res0)
            n_narrow += 1
            bound = res0[CP_DIST] - radius - r_f
        for e in range(n_e):
            if not all_elements:
                hit = True
                for c in range(3):
                    if not (lo[e, c] <= sh[SH_HI + c] + pad and hi[e, c] >= sh[SH_LO + c] - pad):
                        hit = False
                if not hit:
                    continue
            elif prune and lower[e] > max(min(bound, best[g, 0]), 0.0) + 1e-12:
                continue          # neither the nearest nor in contact: its gap exceeds the bound
            elif inside and not _crosses_bore(lo[e], hi[e], seg[j0], sh):
                continue          # its nearest point cannot lie in the bore's plane
            if e == e0:
                res[:] = res0
            else:
                n_narrow += 1
                _element(x, e, Ee)
                _closest_element(Ee, l, A, B, 9, 8, res)
            dist = max(res[CP_DIST], 1e-300)
            if inside:
                along = 0.0
                for c in range(3):
                    along += (res[CP_R + c] - res[CP_C + c]) * sh[SH_AXIS + c]
                if not abs(along) < radius:
                    continue
                ss = 0.0
                for c in range(3):
                    rel = (res[CP_R + c] - res[CP_C + c]) - along * sh[SH_AXIS + c]
                    pos[c] = rel
                    ss += rel * rel
                dist = max(np.sqrt(ss), 1e-300)
                gap = (radius - r_f) - dist
                for c in range(3):
                    d_c = pos[c] / dist
                    cp[c] = res[CP_C + c] + radius * d_c
                    pos[c] = -d_c
            else:
                gap = res[CP_DIST] - radius - r_f
                for c in range(3):
                    d_c = (res[CP_R + c] - res[CP_C + c]) / dist
                    cp[c] = res[CP_C + c] + radius * d_c
                    pos[c] = d_c
            if gap < best[g, 0]:
                best[g, 0] = gap
                best[g, 1] = e
                best[g, 2] = res[CP_XI]
            if not gap < 0.0:
                continue
            pos[3] = -gap
            pos[4] = dist
            row = rows[k]
            clamped, vspeed = _point(x, xd, e, res[CP_XI], l, speed, pos, cp, sh, law, fric, row)
            _body_tangent(seg, j0, j1, res, sh, row[COL_TB:COL_TB + 3])
            if clamped:
                if n_clamped == 0:
                    first_clamped = vspeed
                n_clamped += 1
            elements[k] = e
            owners[k] = g
            k += 1
    damping = 0.0
    friction = 0.0
    for p in range(k):
        r = rows[p]
        damping += (r[COL_F] - r[COL_ELASTIC]) * r[COL_DELTA_DOT]
        friction += r[COL_FT] * r[COL_VREL] + r[COL_FT + 1] * r[COL_VREL + 1] + r[COL_FT + 2] * r[COL_VREL + 2]
    return k, n_narrow, n_clamped, first_clamped, damping - friction


def evaluate_frame(frame: Frame, x: np.ndarray, xd: np.ndarray, *, n_elements: int, length_m: float,
                   radius_m: float, speed_m_s: float, margin_m: float, law: np.ndarray, friction: np.ndarray,
                   all_elements: bool, out: tuple | None = None):
    """Contact points of one body at one state, compiled.

    Parameters
    ----------
    frame : Frame
    x, xd : ndarray of shape (6 n_nodes,)
        Full coordinates and velocities.
    n_elements : int
    length_m, radius_m : float
        Element length and filament radius [m].
    speed_m_s : float
        Transport speed [m/s].
    margin_m : float
        Broad-phase margin added to the contact radii [m].
    law, friction : ndarray
        From :func:`law_parameters` and :func:`friction_parameters`.
    all_elements : bool
        Query every element of every shape (recording) instead of the broad phase.
    out : tuple, optional
        Work arrays from :func:`work_arrays` for this frame's shape count (reused
        between calls: the returned arrays are views into them).

    Returns
    -------
    rows : ndarray of shape (k, N_COLS)
        One row per penetrating point (shapes in order, elements ascending).
    elements, owners : ndarray of shape (k,), int64
        Element and shape index of each point.
    best : ndarray of shape (g, 3)
        Per shape: smallest signed gap [m] over the queried elements (inf if none),
        its element (-1 if none) and ``xi``.
    n_narrow : int
        Narrow-phase element queries.
    n_clamped, first_clamped : int, float
        Friction evaluations outside the measured speed range of a ``LinearMu``
        and the first such speed [m/s].
    dissipated : float
        Dissipated power [W]: ``sum (f - f_elastic) delta_dot - sum F_t . v_rel``.
    """
    rows, elements, owners, best = out if out is not None else work_arrays(frame.ranges.shape[0], n_elements)
    k, n_narrow, n_clamped, first, dissipated = _evaluate_frame(
        x, xd, n_elements, length_m, radius_m, speed_m_s, margin_m, frame.segments, frame.ranges,
        frame.shapes, law, friction, all_elements, rows, elements, owners, best)
    return rows[:k], elements[:k], owners[:k], best, n_narrow, n_clamped, first, dissipated


@nb.njit(cache=True)
def _place_vanes(cos, sin, uw, pivot, w_z, seg, shapes, j0, g0):  # pragma: no cover - jitted
    """Write the blade polylines of vanes at angles with cosines/sines `cos`, `sin` (n,) into
    segment rows from `j0` and their boxes and spin `w_z` [rad/s] into shape rows from `g0`.

    World point of rotor-frame vertex ``(u, w)``: ``pivot + (u cos - w sin, u sin + w cos, 0)``
    (``_traverse.Rotor``), evaluated as ``Traverse._vanes`` does.
    """
    p = uw.shape[0]
    for k in range(cos.shape[0]):
        g = g0 + k
        for c in range(3):
            shapes[g, SH_LO + c] = np.inf
            shapes[g, SH_HI + c] = -np.inf
        shapes[g, SH_W + 2] = w_z
        for i in range(p):
            v0 = pivot[0] + uw[i, 0] * cos[k] - uw[i, 1] * sin[k]
            v1 = pivot[1] + uw[i, 0] * sin[k] + uw[i, 1] * cos[k]
            v = (v0, v1, pivot[2])
            for c in range(3):
                if i < p - 1:
                    seg[j0 + k * (p - 1) + i, c] = v[c]
                if i > 0:
                    seg[j0 + k * (p - 1) + i - 1, 3 + c] = v[c]
                shapes[g, SH_LO + c] = min(shapes[g, SH_LO + c], v[c])
                shapes[g, SH_HI + c] = max(shapes[g, SH_HI + c], v[c])


def place_vanes(phis: np.ndarray, uw: np.ndarray, pivot: np.ndarray, w_z: float, segments: np.ndarray,
                shapes: np.ndarray, first_segment: int, first_shape: int) -> None:
    """Fill the rows of a frame's vanes (one rotor) in place; see :func:`_place_vanes`.

    Parameters
    ----------
    phis : ndarray of shape (n,)
        Vane angles [rad].
    uw : ndarray of shape (p, 2)
        Blade polyline in the rotor frame [m].
    pivot : ndarray of shape (3,)
        Rotor pivot [m].
    w_z : float
        Rotor angular velocity about ``+z`` [rad/s].
    segments, shapes : ndarray
        Frame arrays to fill (rows ``first_segment ...`` and ``first_shape ...``).
    first_segment, first_shape : int
    """
    _place_vanes(np.cos(phis), np.sin(phis), uw, pivot, w_z, segments, shapes, first_segment, first_shape)


def work_arrays(n_shapes: int, n_elements: int) -> tuple:
    """Output arrays of :func:`evaluate_frame` for up to one point per shape and element."""
    cap = max(n_shapes * n_elements, 1)
    return (np.empty((cap, N_COLS)), np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64),
            np.empty((n_shapes, 3)))


@nb.njit(cache=True)
def add_nodal_loads(Q, elements, rows):  # pragma: no cover - jitted
    """``Q[6 e + j] += rows[p, COL_NODAL + j]`` point by point, in order (compiled twin of
    ``np.add.at`` over the same indices)."""
    for p in range(elements.shape[0]):
        b = 6 * elements[p]
        for j in range(12):
            Q[b + j] += rows[p, COL_NODAL + j]


def warm_up() -> None:
    """Compile (or load from numba's disk cache) every kernel here, with empty inputs of the
    types the bodies pass, so that the first time step does not pay for it (once per process)."""
    x = np.zeros(12)
    frame = Frame(np.zeros((0, 6)), np.zeros((0, 2), np.int64), np.zeros((0, SH_SIZE)), ())
    for record in (False, True):
        evaluate_frame(frame, x, x, n_elements=1, length_m=1.0, radius_m=0.0, speed_m_s=0.0, margin_m=0.0,
                       law=np.zeros(4), friction=np.zeros(7), all_elements=record)
    rows = np.zeros((0, N_COLS))
    add_nodal_loads(x, np.zeros(0, np.int64), rows)
    jacobian_blocks(rows, 1.0, 0.0, True)
    place_vanes(np.zeros(0), np.zeros((2, 2)), np.zeros(3), 0.0, np.zeros((0, 6)), np.zeros((0, SH_SIZE)), 0, 0)


# --- Jacobian blocks -----------------------------------------------------------------------


def jacobian_blocks_numpy(rows: np.ndarray, l: float, speed: float, friction: bool):
    """``dQ/dx`` and ``dQ/dxd`` blocks (k, 4, 3, 4, 3) of contact rows (the NumPy reference).

    Normal stiffness ``-f_delta n n^T``, geometric stiffness ``f (1 - (b.t_b)^2) b b^T / d``
    with ``b = n x t`` (``-`` for a bore), normal damping, the friction derivatives
    (the material velocity depends on the slope through the transport term) and the
    load sliding along the element, all at frozen ``xi``.
    """
    from ._element import shape_functions

    k = rows.shape[0]
    n = rows[:, COL_N:COL_N + 3]
    f, fd, fv = rows[:, COL_F], rows[:, COL_FD], rows[:, COL_FV]
    nn = np.einsum("ki,kj->kij", n, n)
    eye = np.eye(3)[None]
    sgn = np.where(rows[:, COL_INSIDE] != 0.0, -1.0, 1.0)
    # geometric stiffness: n turns only about the directions the nearest points cannot
    # slide along (the filament tangent t and the body tangent tb)
    slope = rows[:, COL_SLOPE:COL_SLOPE + 3]
    sn = np.linalg.norm(slope, axis=1)
    tf = slope / sn[:, None]
    bvec = np.cross(n, tf)
    bn = np.linalg.norm(bvec, axis=1)
    bvec = bvec / np.maximum(bn, 1e-300)[:, None]
    w_geo = sgn * f / rows[:, COL_DIST] * (1.0 - np.einsum("ki,ki->k", bvec, rows[:, COL_TB:COL_TB + 3]) ** 2)
    Kr = -fd[:, None, None] * nn + w_geo[:, None, None] * np.einsum("ki,kj->kij", bvec, bvec)
    Cv = -fv[:, None, None] * nn
    Ks = np.zeros((k, 3, 3))
    if friction:
        dft_dv = rows[:, COL_DFT_DV:COL_DFT_DV + 9].reshape(k, 3, 3)
        dft_dfn = rows[:, COL_DFT_DFN:COL_DFT_DFN + 3]
        dvt = np.einsum("kij,kjl->kil", dft_dv, eye - nn)
        Kr = Kr + np.einsum("ki,kj->kij", dft_dfn, -fd[:, None] * n)
        Cv = Cv + dvt + np.einsum("ki,kj->kij", dft_dfn, -fv[:, None] * n)
        Ks = speed * dvt          # the material velocity depends on the slope
    shp = shape_functions(rows[:, COL_XI], l)
    N0, N1 = shp[0], shp[1]
    kq = np.einsum("ka,kb,kij->kaibj", N0, N0, Kr) + np.einsum("ka,kb,kij->kaibj", N0, N1, Ks)
    # the load slides along the element: xi moves by -t.dr / (l |r'|) (dN/dxi = l dN/dx)
    dxi = -tf / (l * sn)[:, None]
    kq += np.einsum("ka,ki,kj,kb->kaibj", N1 * l, rows[:, COL_LOAD:COL_LOAD + 3], dxi, N0)
    kv = np.einsum("ka,kb,kij->kaibj", N0, N0, Cv)
    return kq, kv


@nb.njit(cache=True)
def _jacobian_blocks(rows, l, speed, friction, kq, kv):  # pragma: no cover - jitted
    """Compiled twin of :func:`jacobian_blocks_numpy`; writes ``kq``, ``kv`` (k, 4, 3, 4, 3)."""
    kr = np.empty((3, 3))
    cv = np.empty((3, 3))
    ks = np.zeros((3, 3))
    dvt = np.empty((3, 3))
    bvec = np.empty(3)
    tf = np.empty(3)
    dxi = np.empty(3)
    for p in range(rows.shape[0]):
        r = rows[p]
        n = r[COL_N:COL_N + 3]
        f, fd, fv = r[COL_F], r[COL_FD], r[COL_FV]
        sgn = -1.0 if r[COL_INSIDE] != 0.0 else 1.0
        sn = np.sqrt(r[COL_SLOPE] ** 2 + r[COL_SLOPE + 1] ** 2 + r[COL_SLOPE + 2] ** 2)
        for c in range(3):
            tf[c] = r[COL_SLOPE + c] / sn
        bvec[0] = n[1] * tf[2] - n[2] * tf[1]
        bvec[1] = n[2] * tf[0] - n[0] * tf[2]
        bvec[2] = n[0] * tf[1] - n[1] * tf[0]
        bn = max(np.sqrt(bvec[0] ** 2 + bvec[1] ** 2 + bvec[2] ** 2), 1e-300)
        bt = 0.0
        for c in range(3):
            bvec[c] = bvec[c] / bn
            bt += bvec[c] * r[COL_TB + c]
        w_geo = sgn * f / r[COL_DIST] * (1.0 - bt ** 2)
        for i in range(3):
            for j in range(3):
                nn = n[i] * n[j]
                kr[i, j] = -fd * nn + w_geo * (bvec[i] * bvec[j])
                cv[i, j] = -fv * nn
        if friction:
            for i in range(3):
                for j in range(3):
                    acc = 0.0
                    for m in range(3):
                        acc += r[COL_DFT_DV + 3 * i + m] * ((1.0 if m == j else 0.0) - n[m] * n[j])
                    dvt[i, j] = acc
            for i in range(3):
                for j in range(3):
                    kr[i, j] = kr[i, j] + r[COL_DFT_DFN + i] * (-fd * n[j])
                    cv[i, j] = cv[i, j] + dvt[i, j] + r[COL_DFT_DFN + i] * (-fv * n[j])
                    ks[i, j] = speed * dvt[i, j]
        n0, n1 = _hermite(r[COL_XI], l)
        for c in range(3):
            dxi[c] = -tf[c] / (l * sn)
        for a in range(4):
            for i in range(3):
                fa = n1[a] * l * r[COL_LOAD + i]
                for b in range(4):
                    w00 = n0[a] * n0[b]
                    w01 = n0[a] * n1[b]
                    for j in range(3):
                        kq[p, a, i, b, j] = w00 * kr[i, j] + w01 * ks[i, j] + fa * dxi[j] * n0[b]
                        kv[p, a, i, b, j] = w00 * cv[i, j]


def jacobian_blocks(rows: np.ndarray, l: float, speed: float, friction: bool):
    """Compiled :func:`jacobian_blocks_numpy`: the same blocks (k, 4, 3, 4, 3)."""
    k = rows.shape[0]
    kq = np.empty((k, 4, 3, 4, 3))
    kv = np.empty((k, 4, 3, 4, 3))
    _jacobian_blocks(np.ascontiguousarray(rows), float(l), float(speed), bool(friction), kq, kv)
    return kq, kv
