"""Kernels of the 3D gradient-deficient ANCF cable element (compiled, with a NumPy twin).

Element coordinates ``e = [r_i, r'_i, r_j, r'_j]`` (12 numbers, stored as an
array of shape ``(n_elements, 4, 3)``): nodal position [m] and slope
``r' = dr/dx`` [-] at both nodes, ``x`` the reference (unstretched) arc
length. Cubic Hermite interpolation ``r(x) = sum_k N_k(xi) e_k`` with
``xi = x / l`` on each element of reference length ``l``::

    N1 = 1 - 3 xi^2 + 2 xi^3      N2 = l (xi - 2 xi^2 + xi^3)
    N3 = 3 xi^2 - 2 xi^3          N4 = l (xi^3 - xi^2)

Strain measures (``a = r'``, ``b = r''``)

- axial Green--Lagrange strain ``eps = (a.a - 1) / 2``;
- material curvature vector ``kappa = (a x b) / |a|^2``: the rotation of the
  tangent per unit *reference* arc length (``|kappa| = |a|`` times the
  geometric curvature ``|a x b| / |a|^3``), as in Exudyn's cable and the
  extensible elastica ``EI dtheta/ds = M``. The vector form keeps the bending
  law smooth at zero curvature, where a Kelvin--Voigt rate of ``|kappa|``
  would be undefined.

Constitutive law (Kelvin--Voigt, linear elastic in the strain measures)::

    N = EA eps + d_eps deps/dt          (axial force, 2nd Piola--Kirchhoff sense)
    M = EI kappa + d_kappa Dkappa/Dt    (bending moment vector)

and the virtual work of the internal forces is
``dW = -int (N d(eps) + M . D(kappa)) dx``, where ``D(kappa) = d(kappa) -
d(theta) x kappa`` with ``d(theta) = a x da / |a|^2`` (the rotation of the
tangent) is the objective variation (and ``Dkappa/Dt`` the objective rate).
Because ``kappa . (d(theta) x kappa) = 0`` the elastic forces are exactly
``-dU/de``; the viscous moment vanishes for rigid rotations of the tangent.
Assumption/limitation: a rigid spin of a *curved* filament about its own
tangent still shows a bending rate (the gradient-deficient cable has no
material frame). The physical tension (force along the tangent) is ``N |a|``.

Rates are *material* rates. For an axially moving (ALE) mesh with transport
speed ``v`` (reference arc length per second) the material derivative of a
field ``f(x, t)`` is ``df/dt = f_t + v f_x``; hence ``da/dt = S' ed + v S'' e``
and ``db/dt = S'' ed + v S''' e``. With ``v = 0`` this is the plain Lagrangian
element.

Quadrature: Gauss--Legendre with :data:`GAUSS_POINTS` = 5 points per element
for the elastic and damping forces (exact for the polynomial axial integrand
of degree 8; the bending integrand is rational and integrated approximately),
4 points for the constant matrices (exact: degree <= 6).

The force/tangent kernel is compiled with numba (:func:`internal_forces`);
its pure-NumPy twin :func:`internal_forces_numpy`, vectorised over
``elements x Gauss points``, is the reference the tests hold it to (and
accepts complex input for complex-step derivative checks).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["GAUSS_POINTS", "Basis", "shape_functions", "make_basis", "element_matrices",
           "InternalForces", "internal_forces", "internal_forces_numpy", "axial_force_at"]

#: Gauss--Legendre points per element for elastic and damping forces.
GAUSS_POINTS = 5
#: kappa = (a x b) |a|^(2 _P): material curvature, rotation per reference length
_P = -1.0

_LEVI = np.zeros((3, 3, 3))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _LEVI[_i, _j, _k] = 1.0
    _LEVI[_i, _k, _j] = -1.0


def shape_functions(xi: np.ndarray, length: float) -> np.ndarray:
    """Hermite shape functions and their x-derivatives at local stations `xi`.

    Parameters
    ----------
    xi : ndarray of shape (k,)
        Local coordinates in [0, 1].
    length : float
        Reference element length ``l`` [m].

    Returns
    -------
    ndarray of shape (4, k, 4)
        ``out[d, p, j]``: ``d``-th derivative with respect to ``x`` (d = 0..3)
        of shape function ``j`` at station ``p``; units [1/m^d] for the
        position functions and [m^(1-d)] for the slope functions.
    """
    xi = np.asarray(xi, dtype=float)
    l = float(length)
    o = np.ones_like(xi)
    n0 = np.stack([1 - 3 * xi**2 + 2 * xi**3, l * (xi - 2 * xi**2 + xi**3),
                   3 * xi**2 - 2 * xi**3, l * (xi**3 - xi**2)], axis=-1)
    n1 = np.stack([(-6 * xi + 6 * xi**2) / l, 1 - 4 * xi + 3 * xi**2,
                   (6 * xi - 6 * xi**2) / l, 3 * xi**2 - 2 * xi], axis=-1)
    n2 = np.stack([(-6 + 12 * xi) / l**2, (-4 + 6 * xi) / l,
                   (6 - 12 * xi) / l**2, (6 * xi - 2) / l], axis=-1)
    n3 = np.stack([12 * o / l**3, 6 * o / l**2, -12 * o / l**3, 6 * o / l**2], axis=-1)
    return np.stack([n0, n1, n2, n3])


@dataclass(frozen=True)
class Basis:
    """Shape functions at the Gauss points of one element of length `length`.

    Attributes
    ----------
    length : float
        Reference element length ``l`` [m].
    weights : ndarray of shape (g,)
        Gauss weights times ``l`` [m] (integration over x).
    n : ndarray of shape (4, g, 4)
        Shape functions and x-derivatives, see :func:`shape_functions`.
    """

    length: float
    weights: np.ndarray
    n: np.ndarray


def make_basis(length: float, n_points: int = GAUSS_POINTS) -> Basis:
    """Gauss basis with `n_points` Gauss--Legendre points on an element."""
    x, w = np.polynomial.legendre.leggauss(n_points)
    xi = 0.5 * (x + 1.0)
    return Basis(float(length), 0.5 * w * length, shape_functions(xi, length))


def element_matrices(length: float, rho_a: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Constant 12x12 element matrices of the (ALE) inertia terms.

    Parameters
    ----------
    length : float
        Reference element length [m].
    rho_a : float
        Mass per unit reference length [kg/m].

    Returns
    -------
    mass, g1, g2, p11 : ndarray of shape (12, 12)
        ``mass = rhoA int S^T S dx`` (consistent mass),
        ``g1 = rhoA int S^T S' dx``, ``g2 = rhoA int S^T S'' dx`` (ALE
        convective terms) and ``p11 = rhoA int S'^T S' dx`` (ALE kinetic
        energy), with ``S = [N1 I3, N2 I3, N3 I3, N4 I3]``.
    """
    b = make_basis(length, 4)
    n0, n1, n2 = b.n[0], b.n[1], b.n[2]
    eye = np.eye(3)

    def block(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        s = rho_a * np.einsum("g,gi,gj->ij", b.weights, p, q)
        return np.einsum("ij,ab->iajb", s, eye).reshape(12, 12)

    return block(n0, n0), block(n0, n1), block(n0, n2), block(n1, n1)


@dataclass(frozen=True)
class InternalForces:
    """Internal (elastic + Kelvin--Voigt) forces of all elements.

    Attributes
    ----------
    force : ndarray of shape (n_e, 12)
        Generalised internal force ``Q_e`` [N, N m] (sign: acts on the nodes).
    stiffness : ndarray of shape (n_e, 12, 12) or None
        ``dQ_e/de`` (including the ALE material-rate terms), if asked for.
    damping : ndarray of shape (n_e, 12, 12) or None
        ``dQ_e/d(ed)``, if asked for.
    strain_energy : float
        ``int (EA eps^2 + EI |kappa|^2) / 2 dx`` [J].
    dissipation : float
        ``int (d_eps epsdot^2 + d_kappa |kappadot|^2) dx`` >= 0 [W].
    """

    force: np.ndarray
    stiffness: np.ndarray | None
    damping: np.ndarray | None
    strain_energy: float
    dissipation: float


def _fields(e: np.ndarray, ed: np.ndarray, n: np.ndarray, speed: float):
    a = np.einsum("gk,ekc->egc", n[1], e)
    b = np.einsum("gk,ekc->egc", n[2], e)
    u1 = np.einsum("gk,ekc->egc", n[1], ed)
    u2 = np.einsum("gk,ekc->egc", n[2], ed)
    if speed != 0.0:
        u1 = u1 + speed * b
        u2 = u2 + speed * np.einsum("gk,ekc->egc", n[3], e)
    return a, b, u1, u2


def internal_forces(e: np.ndarray, ed: np.ndarray, basis: Basis, *, ea: float, ei: float,
                    d_axial: float, d_bending: float, speed: float = 0.0,
                    jacobians: bool = False) -> InternalForces:
    """Elastic and viscous generalised forces of all elements, with analytic tangents.

    Compiled (numba) kernel; same parameters and results as its NumPy twin
    :func:`internal_forces_numpy`, which the tests hold it to.
    """
    e = np.ascontiguousarray(e, dtype=np.float64)
    ed = np.ascontiguousarray(ed, dtype=np.float64)
    ne = e.shape[0]
    force = np.zeros((ne, 12))
    if jacobians:
        stiff, damp = np.zeros((ne, 12, 12)), np.zeros((ne, 12, 12))
    else:
        stiff = damp = np.zeros((0, 12, 12))
    strain, diss = _kernel(e, ed, basis.n, basis.weights, float(ea), float(ei), float(d_axial),
                           float(d_bending), float(speed), bool(jacobians), force, stiff, damp)
    return InternalForces(force, stiff if jacobians else None, damp if jacobians else None,
                          float(strain), float(diss))


def internal_forces_numpy(e: np.ndarray, ed: np.ndarray, basis: Basis, *, ea: float, ei: float,
                          d_axial: float, d_bending: float, speed: float = 0.0,
                          jacobians: bool = False) -> InternalForces:
    """Elastic and viscous generalised forces of all elements, with analytic tangents.

    Pure NumPy reference (vectorised over elements x Gauss points; accepts
    complex input for complex-step checks).

    Parameters
    ----------
    e, ed : ndarray of shape (n_e, 4, 3)
        Element coordinates and their time derivatives (at fixed mesh station).
    basis : Basis
        Gauss basis of the (uniform) element length.
    ea : float
        Axial stiffness EA [N].
    ei : float
        Bending stiffness EI [N m^2].
    d_axial : float
        Kelvin--Voigt axial coefficient ``d_eps`` [N s].
    d_bending : float
        Kelvin--Voigt bending coefficient ``d_kappa`` [N m^2 s].
    speed : float
        Axial transport speed ``v`` [m/s] (reference arc length per second).
    jacobians : bool
        Also return ``dQ/de`` and ``dQ/ded``.

    Returns
    -------
    InternalForces
    """
    n, w = basis.n, basis.weights
    a, b, u1, u2 = _fields(e, ed, n, speed)
    aa = np.einsum("egc,egc->eg", a, a)
    eps = 0.5 * (aa - 1.0)
    epsd = np.einsum("egc,egc->eg", a, u1)
    nax = ea * eps + d_axial * epsd

    c = np.cross(a, b)
    f = aa ** _P
    fa = (2 * _P * f / aa)[..., None] * a                      # df/da
    dc_da = np.einsum("ijk,egk->egij", _LEVI, b)               # dc_i/da_j
    dc_db = np.einsum("ijk,egj->egik", _LEVI, a)               # dc_i/db_k
    kap = c * f[..., None]
    # objective variation: d(kappa) - d(theta) x kappa, d(theta) = a x da / |a|^2, which
    # for kappa . a = 0 adds a kappa^T / |a|^2 to the a-block (no effect on elastic forces)
    ja = (dc_da * f[..., None, None] + c[..., :, None] * fa[..., None, :]
          + a[..., :, None] * kap[..., None, :] / aa[..., None, None])
    jb = dc_db * f[..., None, None]
    kapd = np.einsum("egij,egj->egi", ja, u1) + np.einsum("egij,egj->egi", jb, u2)
    mom = ei * kap + d_bending * kapd

    f1 = -nax[..., None] * a - np.einsum("egij,egi->egj", ja, mom)
    f2 = -np.einsum("egij,egi->egj", jb, mom)
    force = (np.einsum("g,gk,egc->ekc", w, n[1], f1)
             + np.einsum("g,gk,egc->ekc", w, n[2], f2)).reshape(len(e), 12)
    strain = 0.5 * float(np.real(np.einsum("g,eg->", w, ea * eps**2 + ei * np.einsum("egi,egi->eg", kap, kap))))
    diss = float(np.real(np.einsum("g,eg->", w, d_axial * epsd**2
                                   + d_bending * np.einsum("egi,egi->eg", kapd, kapd))))
    if not jacobians:
        return InternalForces(force, None, None, strain, diss)

    ne, ng = aa.shape
    eye = np.eye(3)
    # h[e, g, i, p, q] = d J[i, p] / d x_q, x = (a, b): Hessian of kappa plus the objective term
    faa = (2 * _P * f / aa)[..., None, None] * eye + (4 * _P * (_P - 1) * f / aa**2)[..., None, None] * (
        a[..., :, None] * a[..., None, :])
    h = np.zeros((ne, ng, 3, 6, 6))
    h[..., :3, :3] = (c[..., :, None, None] * faa[..., None, :, :]
                      + dc_da[..., :, :, None] * fa[..., None, None, :]
                      + fa[..., None, :, None] * dc_da[..., :, None, :])
    hab = fa[..., None, :, None] * dc_db[..., :, None, :] + f[..., None, None, None] * _LEVI
    h[..., :3, 3:] = hab
    h[..., 3:, :3] = np.swapaxes(hab, -1, -2)
    # derivative of the objective term E[i, p] = a_i kappa_p / |a|^2 (a-block columns p)
    jk_a = ja - a[..., :, None] * kap[..., None, :] / aa[..., None, None]   # d kappa / da
    inv = (1.0 / aa)[..., None, None, None]
    h[..., :3, :3] += inv * (eye[None, None, :, None, :] * kap[..., None, :, None]
                             + a[..., :, None, None] * jk_a[..., None, :, :]
                             - 2.0 * a[..., :, None, None] * kap[..., None, :, None] * a[..., None, None, :]
                             / aa[..., None, None, None])
    h[..., :3, 3:] += inv * a[..., :, None, None] * jb[..., None, :, :]
    jx = np.concatenate([ja, jb], axis=-1)                     # (ne, ng, 3, 6)
    uu = np.concatenate([u1, u2], axis=-1)                     # (ne, ng, 6)
    ex = np.concatenate([a, np.zeros_like(a)], axis=-1)        # d eps / dx

    # dN/dx, dN/dU ; dM/dx, dM/dU
    dn_dx = ea * ex + d_axial * np.concatenate([u1, np.zeros_like(u1)], axis=-1)
    dn_du = d_axial * ex
    dm_dx = ei * jx + d_bending * np.einsum("egipq,egp->egiq", h, uu)
    dm_du = d_bending * jx
    # F = -N ex - J^T M  (6-vector per point); derivatives (6 x 6)
    exx = np.zeros((6, 6))
    exx[:3, :3] = eye
    df_dx = (-ex[..., :, None] * dn_dx[..., None, :] - nax[..., None, None] * exx
             - np.einsum("egip,egiq->egpq", jx, dm_dx) - np.einsum("egi,egipq->egpq", mom, h))
    df_du = -ex[..., :, None] * dn_du[..., None, :] - np.einsum("egip,egiq->egpq", jx, dm_du)

    # chain rule to nodal coordinates: x = (S' e, S'' e); U = (S' ed + v S'' e, S'' ed + v S''' e)
    df_dx = df_dx.reshape(ne, ng, 2, 3, 2, 3)
    df_du = df_du.reshape(ne, ng, 2, 3, 2, 3)
    bout = np.stack([n[1], n[2]], axis=1) * w[:, None, None]   # (g, 2, 4)
    bx = np.stack([n[1], n[2]], axis=1)
    stiff = np.einsum("gik,egiajb,gjm->ekamb", bout, df_dx, bx, optimize=True)
    if speed != 0.0:
        bq = speed * np.stack([n[2], n[3]], axis=1)
        stiff = stiff + np.einsum("gik,egiajb,gjm->ekamb", bout, df_du, bq, optimize=True)
    damp = np.einsum("gik,egiajb,gjm->ekamb", bout, df_du, bx, optimize=True)
    return InternalForces(force, stiff.reshape(ne, 12, 12), damp.reshape(ne, 12, 12), strain, diss)


@numba.njit(cache=True, _nrt=False)   # allocates nothing: no reference counting (_core_kernels)
def _force_kernel(e, ed, n, w, ea, ei, da, db, speed, force):  # pragma: no cover - jitted
    """Forces only (no tangents), in scalar registers: the hot path of every integrator.

    The same virtual work as :func:`internal_forces_numpy` with the kappa Jacobian
    applied in vector form (``Jb^T M = f M x a`` etc.): with ``f = |a|^(2p)``,
    ``f_a = 2 p f a / |a|^2``::

        kappadot = f (u1 x b + a x u2) + c (f_a . u1) + a (kappa . u1) / |a|^2
        F_a = -(f b x M + f_a (c . M) + kappa (a . M) / |a|^2) - N a,   F_b = -f M x a

    The rates only enter through the Kelvin--Voigt terms: without damping
    (``da = db = 0``) ``u1, u2`` are not formed at all, and without bending damping
    (``db = 0``) neither ``u2`` nor ``kappadot`` (exactly the terms that would be
    multiplied by zero; the transport speed then has no effect here either).
    """
    ne = e.shape[0]
    ng = w.shape[0]
    p = _P
    rates = da != 0.0 or db != 0.0
    bending = db != 0.0
    strain = 0.0
    diss = 0.0
    for el in range(ne):
        for g in range(ng):
            a0 = a1 = a2 = b0 = b1 = b2 = 0.0
            for k in range(4):
                n1, n2 = n[1, g, k], n[2, g, k]
                x0, x1, x2 = e[el, k, 0], e[el, k, 1], e[el, k, 2]
                a0 += n1 * x0
                a1 += n1 * x1
                a2 += n1 * x2
                b0 += n2 * x0
                b1 += n2 * x1
                b2 += n2 * x2
            aa = a0 * a0 + a1 * a1 + a2 * a2
            eps = 0.5 * (aa - 1.0)
            nax = ea * eps
            c0, c1, c2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
            inv = 1.0 / aa
            f = inv if p == -1.0 else aa ** p            # _P = -1: no pow call
            fs = 2.0 * p * f * inv                       # f_a = fs a
            k0, k1, k2 = c0 * f, c1 * f, c2 * f
            m0, m1, m2 = ei * k0, ei * k1, ei * k2
            if rates:
                u0 = u1 = u2 = 0.0
                for k in range(4):
                    n1 = n[1, g, k]
                    u0 += n1 * ed[el, k, 0]
                    u1 += n1 * ed[el, k, 1]
                    u2 += n1 * ed[el, k, 2]
                u0 += speed * b0
                u1 += speed * b1
                u2 += speed * b2
                epsd = a0 * u0 + a1 * u1 + a2 * u2
                nax += da * epsd
                diss += w[g] * da * epsd * epsd
                if bending:
                    s0 = s1 = s2 = 0.0
                    for k in range(4):
                        n2, n3 = n[2, g, k], speed * n[3, g, k]
                        s0 += n2 * ed[el, k, 0] + n3 * e[el, k, 0]
                        s1 += n2 * ed[el, k, 1] + n3 * e[el, k, 1]
                        s2 += n2 * ed[el, k, 2] + n3 * e[el, k, 2]
                    fu = fs * epsd                               # f_a . u1
                    ku = (k0 * u0 + k1 * u1 + k2 * u2) * inv     # kappa . u1 / |a|^2
                    kd0 = f * (u1 * b2 - u2 * b1 + a1 * s2 - a2 * s1) + c0 * fu + a0 * ku
                    kd1 = f * (u2 * b0 - u0 * b2 + a2 * s0 - a0 * s2) + c1 * fu + a1 * ku
                    kd2 = f * (u0 * b1 - u1 * b0 + a0 * s1 - a1 * s0) + c2 * fu + a2 * ku
                    m0 += db * kd0
                    m1 += db * kd1
                    m2 += db * kd2
                    diss += w[g] * db * (kd0 * kd0 + kd1 * kd1 + kd2 * kd2)
            cm = fs * (c0 * m0 + c1 * m1 + c2 * m2)
            am = (a0 * m0 + a1 * m1 + a2 * m2) * inv
            fa0 = -(f * (b1 * m2 - b2 * m1) + a0 * cm + k0 * am) - nax * a0
            fa1 = -(f * (b2 * m0 - b0 * m2) + a1 * cm + k1 * am) - nax * a1
            fa2 = -(f * (b0 * m1 - b1 * m0) + a2 * cm + k2 * am) - nax * a2
            fb0 = -f * (m1 * a2 - m2 * a1)
            fb1 = -f * (m2 * a0 - m0 * a2)
            fb2 = -f * (m0 * a1 - m1 * a0)
            wg = w[g]
            for k in range(4):
                w1, w2 = wg * n[1, g, k], wg * n[2, g, k]
                force[el, 3 * k] += w1 * fa0 + w2 * fb0
                force[el, 3 * k + 1] += w1 * fa1 + w2 * fb1
                force[el, 3 * k + 2] += w1 * fa2 + w2 * fb2
            strain += wg * 0.5 * (ea * eps * eps + ei * (k0 * k0 + k1 * k1 + k2 * k2))
    return strain, diss


@numba.njit(cache=True)
def _kernel(e, ed, n, w, ea, ei, da, db, speed, jac, force, stiff, damp):  # pragma: no cover - jitted
    """Compiled twin of :func:`internal_forces_numpy`; writes into the output arrays
    (:func:`_force_kernel` when no tangents are asked for)."""
    if not jac:
        return _force_kernel(e, ed, n, w, ea, ei, da, db, speed, force)
    ne = e.shape[0]
    ng = w.shape[0]
    p = _P
    strain = 0.0
    diss = 0.0
    a = np.empty(3)
    b = np.empty(3)
    u1 = np.empty(3)
    u2 = np.empty(3)
    c = np.empty(3)
    kap = np.empty(3)
    fa = np.empty(3)
    dca = np.empty((3, 3))
    dcb = np.empty((3, 3))
    jx = np.empty((3, 6))
    kapd = np.empty(3)
    mom = np.empty(3)
    f1 = np.empty(6)
    h = np.zeros((3, 6, 6))
    uu = np.empty(6)
    ex = np.zeros(6)
    dndx = np.empty(6)
    dmdx = np.empty((3, 6))
    dfdx = np.empty((6, 6))
    dfdu = np.empty((6, 6))
    tq = np.empty((6, 12))
    tv = np.empty((6, 12))
    for el in range(ne):
        for g in range(ng):
            for i in range(3):
                a[i] = 0.0
                b[i] = 0.0
                u1[i] = 0.0
                u2[i] = 0.0
                for k in range(4):
                    a[i] += n[1, g, k] * e[el, k, i]
                    b[i] += n[2, g, k] * e[el, k, i]
                    u1[i] += n[1, g, k] * ed[el, k, i]
                    u2[i] += n[2, g, k] * ed[el, k, i] + speed * n[3, g, k] * e[el, k, i]
                u1[i] += speed * b[i]
            aa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
            eps = 0.5 * (aa - 1.0)
            epsd = a[0] * u1[0] + a[1] * u1[1] + a[2] * u1[2]
            nax = ea * eps + da * epsd
            c[0] = a[1] * b[2] - a[2] * b[1]
            c[1] = a[2] * b[0] - a[0] * b[2]
            c[2] = a[0] * b[1] - a[1] * b[0]
            f = aa ** p
            for i in range(3):
                fa[i] = 2.0 * p * f / aa * a[i]
                kap[i] = c[i] * f
            # dc_i/da_j = eps_ijk b_k ; dc_i/db_k = eps_ijk a_j
            dca[0, 0] = 0.0
            dca[0, 1] = b[2]
            dca[0, 2] = -b[1]
            dca[1, 0] = -b[2]
            dca[1, 1] = 0.0
            dca[1, 2] = b[0]
            dca[2, 0] = b[1]
            dca[2, 1] = -b[0]
            dca[2, 2] = 0.0
            dcb[0, 0] = 0.0
            dcb[0, 1] = -a[2]
            dcb[0, 2] = a[1]
            dcb[1, 0] = a[2]
            dcb[1, 1] = 0.0
            dcb[1, 2] = -a[0]
            dcb[2, 0] = -a[1]
            dcb[2, 1] = a[0]
            dcb[2, 2] = 0.0
            for i in range(3):
                for j in range(3):
                    jx[i, j] = dca[i, j] * f + c[i] * fa[j] + a[i] * kap[j] / aa
                    jx[i, 3 + j] = dcb[i, j] * f
            for i in range(3):
                s = 0.0
                for q in range(3):
                    s += jx[i, q] * u1[q] + jx[i, 3 + q] * u2[q]
                kapd[i] = s
                mom[i] = ei * kap[i] + db * s
            for q in range(6):
                s = 0.0
                for i in range(3):
                    s -= jx[i, q] * mom[i]
                f1[q] = s
            for q in range(3):
                f1[q] -= nax * a[q]
            wg = w[g]
            for k in range(4):
                for q in range(3):
                    force[el, 3 * k + q] += wg * (n[1, g, k] * f1[q] + n[2, g, k] * f1[3 + q])
            kk = kap[0] * kap[0] + kap[1] * kap[1] + kap[2] * kap[2]
            kd2 = kapd[0] * kapd[0] + kapd[1] * kapd[1] + kapd[2] * kapd[2]
            strain += wg * 0.5 * (ea * eps * eps + ei * kk)
            diss += wg * (da * epsd * epsd + db * kd2)
            if not jac:
                continue
            # h[i, p, q] = d J[i, p] / d x_q
            c1 = 2.0 * p * f / aa
            c2 = 4.0 * p * (p - 1.0) * f / (aa * aa)
            for i in range(3):
                for j in range(3):
                    for q in range(3):
                        faa = c2 * a[j] * a[q] + (c1 if j == q else 0.0)
                        hv = c[i] * faa + dca[i, j] * fa[q] + fa[j] * dca[i, q]
                        hv += ((kap[j] if i == q else 0.0) + a[i] * (dca[j, q] * f + c[j] * fa[q])
                               - 2.0 * a[i] * kap[j] * a[q] / aa) / aa
                        h[i, j, q] = hv
                        lev = _LEVI[i, j, q]
                        h[i, j, 3 + q] = fa[j] * dcb[i, q] + f * lev + a[i] * jx[j, 3 + q] / aa
                        h[i, 3 + j, q] = fa[q] * dcb[i, j] + f * _LEVI[i, q, j]
                        h[i, 3 + j, 3 + q] = 0.0
            for q in range(3):
                uu[q] = u1[q]
                uu[3 + q] = u2[q]
                ex[q] = a[q]
                dndx[q] = ea * a[q] + da * u1[q]
                dndx[3 + q] = 0.0
            for i in range(3):
                for q in range(6):
                    s = 0.0
                    for pp in range(6):
                        s += h[i, pp, q] * uu[pp]
                    dmdx[i, q] = ei * jx[i, q] + db * s
            for pp in range(6):
                for q in range(6):
                    s = -ex[pp] * dndx[q]
                    su = -ex[pp] * da * ex[q]
                    for i in range(3):
                        s -= jx[i, pp] * dmdx[i, q] + mom[i] * h[i, pp, q]
                        su -= jx[i, pp] * db * jx[i, q]
                    if pp == q and pp < 3:
                        s -= nax
                    dfdx[pp, q] = s
                    dfdu[pp, q] = su
            # right factors: tq = Dx Bx + Du Bq, tv = Du Bx, (6, 12); then add w Bx^T t
            for pp in range(6):
                for m in range(4):
                    bx0, bx1 = n[1, g, m], n[2, g, m]
                    bq0, bq1 = speed * n[2, g, m], speed * n[3, g, m]
                    for s3 in range(3):
                        tq[pp, 3 * m + s3] = (dfdx[pp, s3] * bx0 + dfdx[pp, 3 + s3] * bx1
                                              + dfdu[pp, s3] * bq0 + dfdu[pp, 3 + s3] * bq1)
                        tv[pp, 3 * m + s3] = dfdu[pp, s3] * bx0 + dfdu[pp, 3 + s3] * bx1
            for k in range(4):
                b0, b1 = wg * n[1, g, k], wg * n[2, g, k]
                for r in range(3):
                    for col in range(12):
                        stiff[el, 3 * k + r, col] += b0 * tq[r, col] + b1 * tq[3 + r, col]
                        damp[el, 3 * k + r, col] += b0 * tv[r, col] + b1 * tv[3 + r, col]
    return strain, diss


def axial_force_at(e: np.ndarray, ed: np.ndarray, xi: np.ndarray, length: float, *, ea: float,
                   d_axial: float, speed: float = 0.0) -> np.ndarray:
    """Physical tension ``N |r'|`` [N] at local stations `xi` of every element.

    Parameters
    ----------
    e, ed : ndarray of shape (n_e, 4, 3)
    xi : ndarray of shape (k,)
    length : float
        Reference element length [m].

    Returns
    -------
    ndarray of shape (n_e, k)
        Axial force including the Kelvin--Voigt part [N].
    """
    n = shape_functions(np.asarray(xi, dtype=float), length)
    a, b, u1, _ = _fields(e, ed, n, speed)
    aa = np.einsum("egc,egc->eg", a, a)
    nax = ea * 0.5 * (aa - 1.0) + d_axial * np.einsum("egc,egc->eg", a, u1)
    return nax * np.sqrt(aa)
