"""Fused compiled core of the filament model: one numba call from ``(t, q, v)`` to the
reduced force, the accelerations or the banded iteration matrix.

What the core fuses (everything a string-only scene has): the element elastic and
Kelvin--Voigt forces (:func:`simulator._element._force_kernel`; the tangents of
:func:`simulator._element._kernel` for the Jacobian blocks), the ALE convective and
gyroscopic terms, the assembly, gravity and dead end loads (one constant vector),
follower end tensions, and the exact elimination of fixed and prescribed
coordinates (``M_ff qdd = Q_f - M_fp xdd_p(t)``). Python
:class:`~simulator._system.ForceComponent` instances that the core does not know
(contact, bodies) still add into the full force through the usual contract (see
:meth:`simulator._model.FilamentModel.force`); a model that has any of them gives
no :class:`CompiledCore` to the integrators, which then use their Python paths.

Linear algebra, all in band storage (reduced coordinates in node order have
half-bandwidth ``kd <= 11``):

- mass solve (:func:`mass_solve`): the consistent mass is ``M1 (x) I3``, ``M1`` the
  scalar matrix of the ``2 n_nodes`` position/slope "dofs" (half-bandwidth 3). When
  the free set is *Kronecker-compatible* (each node's position triple and slope
  triple free as a whole or not at all; every sample scene and work-precision case
  but the paper's reversing scenes, which hold single coordinates of two nodes),
  ``M_ff = M1_ff (x) I3`` and the solve is three solves with the small scalar band
  factor of ``M1_ff`` (:func:`kronecker_solve`, about 4x fewer flops). Otherwise the
  banded Cholesky factor of ``M_ff`` itself (:func:`cholesky_solve`). Both are
  factorised once (scipy's ``cholesky_banded``, lower form);
- iteration matrices: assembled from the element blocks straight into LAPACK's
  general band layout ``ab[kl + ku + i - j, j] = A[i, j]`` (2 kl + ku + 1 rows)
  by :func:`assemble_iteration_band`, factorised by :func:`band_lu` (partial
  pivoting, the unblocked algorithm of LAPACK ``dgbtf2``) and solved by
  :func:`band_solve` (``dgbtrs``); tests hold both to scipy's LAPACK.

Kinematic coordinates of zero amplitude (restraints) are constant: their full
state is written once, when the core is built, and only the moving ones
(``Core.mov``) are evaluated per call and enter ``M_fp xdd_p``.

The core keeps its work arrays (full state, element forces) inside :class:`Core`,
so one model must not be evaluated from two threads at once (processes are fine).

The functions that take the :class:`Core` tuple, and the force kernel they call,
are compiled without numba's reference counting (its underscored option
``_nrt=False``; they allocate nothing). With it, every call level took and
released a reference to each of the 20-odd arrays of the tuple with atomic
instructions: about 1 us of the 3 us of an 8-element evaluation. The exception is
:func:`jacobian_blocks`, whose tangent kernel allocates its scratch arrays. Should a
numba release drop the option, removing it changes nothing but the speed.

The NumPy twin of the fused force is the model's Python path
(``FilamentModel._full_force`` + ``_reduced_force``), which the tests compare with.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from ._element import _force_kernel, _kernel

__all__ = ["Core", "CompiledCore", "build_core", "reduced_force", "accelerations",
           "full_force", "jacobian_blocks", "assemble_iteration_band", "band_lu", "band_solve",
           "cholesky_solve", "kronecker_solve", "mass_solve", "band_matvec", "newton_verdict"]


class Core(NamedTuple):
    """Arrays of the compiled core (numba passes a named tuple by reference).

    fp : (6,) ``[EA, EI, d_eps, d_kappa, v_end, t_ramp]``; bn, bw : Gauss basis
    ``(4, g, 4)`` and weights ``(g,)``; mats : ``(3, 12, 12)`` element ``M, G1, G2``;
    qc : ``(n_full,)`` constant load (gravity + dead end loads) [N];
    fol_idx, fol_f : follower tensions (index of the node's first slope coordinate,
    signed force [N]); free, kin, red : index maps (``red[j]`` reduced index of full
    coordinate ``j`` or -1); mov : positions in ``kin`` of the coordinates of nonzero
    amplitude; kinp : ``(5, m)`` prescribed ``base, amp, omega, phase, sin(phase)``;
    mfk : ``(n, m)`` ``M_fp``; chol : ``(kd+1, n)`` lower Cholesky band of ``M_ff`` and
    dinv ``(n,)`` the inverse of its diagonal; kchol, kdinv : the same for the scalar
    ``M1_ff`` (``(4, n / 3)``, ``(n / 3,)``) when ``M_ff = M1_ff (x) I3``, else
    ``(1, 0)``, ``(0,)``; mband : ``(2 kd + 1, n)`` general band of ``M_ff``; x, xd, pre :
    full state and prescribed ``(value, rate, acceleration)`` (constant entries set
    at build); the rest is work space.
    """

    fp: np.ndarray
    bn: np.ndarray
    bw: np.ndarray
    mats: np.ndarray
    qc: np.ndarray
    fol_idx: np.ndarray
    fol_f: np.ndarray
    free: np.ndarray
    kin: np.ndarray
    mov: np.ndarray
    red: np.ndarray
    kinp: np.ndarray
    mfk: np.ndarray
    chol: np.ndarray
    dinv: np.ndarray
    kchol: np.ndarray
    kdinv: np.ndarray
    mband: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    qf: np.ndarray
    pre: np.ndarray
    e: np.ndarray
    ed: np.ndarray
    ef: np.ndarray
    none: np.ndarray


class CompiledCore:
    """A built :class:`Core` with its sizes, as handed to the integrators.

    Attributes
    ----------
    data : Core
    n : int
        Free coordinates.
    kd : int
        Half-bandwidth of the reduced matrices.
    n_elements : int
    """

    def __init__(self, data: Core, kd: int) -> None:
        self.data = data
        self.n = data.free.size
        self.kd = kd
        self.n_elements = data.ef.shape[0]

    def new_blocks(self) -> tuple[np.ndarray, np.ndarray]:
        """Zeroed element Jacobian blocks ``(dQ/dx, dQ/dxd)``, each ``(n_e, 12, 12)``."""
        return np.zeros((self.n_elements, 12, 12)), np.zeros((self.n_elements, 12, 12))

    def band_shape(self, stages: int) -> tuple[int, int, tuple[int, int]]:
        """``(kl, ku, ab shape)`` of a `stages`-interleaved iteration matrix."""
        k = stages * self.kd + stages - 1
        return k, k, (3 * k + 1, stages * self.n)


def build_core(*, fp, basis, mats, qc, fol_idx, fol_f, free, kinematic, kinp, mass_full) -> CompiledCore:
    """Assemble the :class:`CompiledCore` of a model (see :class:`Core` for the fields)."""
    n_full = qc.size
    free = np.asarray(free, np.int64)
    kinematic = np.asarray(kinematic, np.int64)
    kinp = np.asarray(kinp, float).reshape(5, kinematic.size)
    red = -np.ones(n_full, np.int64)
    red[free] = np.arange(free.size)
    mff = mass_full[free][:, free]
    mband, kd = _band(mff)
    chol, dinv = _cholesky(mband, kd)
    kchol, kdinv = _kronecker_factor(mass_full, free, mff)
    ne = n_full // 6 - 1
    data = Core(np.asarray(fp, float), basis.n, basis.weights, np.asarray(mats, float),
                np.asarray(qc, float), np.asarray(fol_idx, np.int64), np.asarray(fol_f, float),
                free, kinematic, np.flatnonzero(kinp[1] != 0.0).astype(np.int64), red, kinp,
                mass_full[free][:, kinematic].toarray(), chol, dinv, kchol, kdinv, mband,
                np.zeros(n_full), np.zeros(n_full), np.zeros(n_full), np.zeros((3, kinematic.size)),
                np.zeros((ne, 4, 3)), np.zeros((ne, 4, 3)), np.zeros((ne, 12)), np.zeros((0, 12, 12)))
    _set_kinematic(data, 0.0, np.arange(kinematic.size))   # the constant ones, once
    return CompiledCore(data, kd)


def _band(mat) -> tuple[np.ndarray, int]:
    """General band ``(2 kd + 1, n)`` of a sparse symmetric matrix and its half-bandwidth."""
    coo = mat.tocoo()
    kd = int(np.max(np.abs(coo.row - coo.col), initial=0))
    band = np.zeros((2 * kd + 1, mat.shape[0]))
    np.add.at(band, (kd + coo.row - coo.col, coo.col), coo.data)
    return band, kd


def _cholesky(band: np.ndarray, kd: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower banded Cholesky factor (columns contiguous) and its inverse diagonal."""
    chol = np.asfortranarray(sla.cholesky_banded(band[kd:].copy(), lower=True))
    return chol, 1.0 / chol[0]


def _kronecker_factor(mass_full, free: np.ndarray, mff) -> tuple[np.ndarray, np.ndarray]:
    """Factor of the scalar ``M1_ff`` if ``M_ff = M1_ff (x) I3``, else empty arrays.

    Full coordinate ``j`` is component ``j % 3`` of scalar dof ``j // 3`` (node
    ``j // 6``, position or slope); the free set is compatible when it is a union of
    whole triples ``(3 d, 3 d + 1, 3 d + 2)``, and then the reduced coordinates are
    dof-major, component-minor.
    """
    mask = np.zeros(mass_full.shape[0], bool)
    mask[free] = True
    triples = mask.reshape(-1, 3)
    empty = (np.zeros((1, 0), order="F"), np.zeros(0))
    if free.size == 0 or not np.all(triples.all(axis=1) | ~triples.any(axis=1)):
        return empty
    dofs = 3 * np.flatnonzero(triples[:, 0])
    m1 = mass_full[dofs][:, dofs]
    if abs(sp.kron(m1, sp.eye(3)) - mff).max() != 0.0:   # a mass that is not M1 (x) I3
        return empty
    band, kd = _band(m1)
    return _cholesky(band, kd)


# ------------------------------------------------------------------ model evaluation
@numba.njit(cache=True)
def _transport(vmax, ramp, t):  # pragma: no cover - jitted
    """``(v, dv/dt)`` of :class:`simulator._loads.TransportSpeed`."""
    if ramp <= 0.0 or t >= ramp:
        return vmax, 0.0
    if t <= 0.0:
        return 0.0, 0.0
    w = math.pi / ramp
    return 0.5 * vmax * (1.0 - math.cos(w * t)), 0.5 * vmax * w * math.sin(w * t)


@numba.njit(cache=True, _nrt=False)
def _set_kinematic(c, t, which):  # pragma: no cover - jitted
    """Prescribed value, rate, acceleration (``c.pre``) and full state of the
    kinematic coordinates ``c.kin[which]`` at `t`."""
    kp, pre = c.kinp, c.pre
    for jj in range(which.size):
        j = which[jj]
        arg = kp[2, j] * t + kp[3, j]
        s = math.sin(arg)
        pre[0, j] = kp[0, j] + kp[1, j] * (s - kp[4, j])
        pre[1, j] = kp[1, j] * kp[2, j] * math.cos(arg)
        pre[2, j] = -kp[1, j] * kp[2, j] * kp[2, j] * s
        c.x[c.kin[j]] = pre[0, j]
        c.xd[c.kin[j]] = pre[1, j]


@numba.njit(cache=True, _nrt=False)
def _set_state(c, t, q, v):  # pragma: no cover - jitted
    """Full ``x, xd`` (and the prescribed value, rate, acceleration in ``c.pre``) from
    ``q, v``; the constant kinematic coordinates are already in place."""
    _set_kinematic(c, t, c.mov)
    for i in range(c.free.size):
        c.x[c.free[i]] = q[i]
        c.xd[c.free[i]] = v[i]


@numba.njit(cache=True, _nrt=False)
def _gather(c):  # pragma: no cover - jitted
    """Element coordinates ``c.e, c.ed`` from ``c.x, c.xd``; ``c.ef`` zeroed."""
    x, xd, e, ed, ef = c.x, c.xd, c.e, c.ed, c.ef
    for el in range(ef.shape[0]):
        for k in range(4):
            for i in range(3):
                e[el, k, i] = x[6 * el + 3 * k + i]
                ed[el, k, i] = xd[6 * el + 3 * k + i]
                ef[el, 3 * k + i] = 0.0


@numba.njit(cache=True, _nrt=False)
def _inertia_and_followers(c, speed, accel, jac, stiff, damp):  # pragma: no cover - jitted
    """Add the ALE inertia and the follower tensions (to the element that owns the
    node) to ``c.ef`` and, with `jac`, to the blocks."""
    ne = c.ef.shape[0]
    x, e, ed, ef = c.x, c.e, c.ed, c.ef
    if speed != 0.0 or accel != 0.0:
        # G1, G2 are (4 x 4) scalar matrices times I3 (element_matrices): use the scalars
        g1, g2 = c.mats[1], c.mats[2]
        s2 = speed * speed
        for el in range(ne):
            for i in range(4):
                for m in range(3):
                    s = 0.0
                    for j in range(4):
                        s += (2.0 * speed * g1[3 * i, 3 * j] * ed[el, j, m]
                              + (accel * g1[3 * i, 3 * j] + s2 * g2[3 * i, 3 * j]) * e[el, j, m])
                    ef[el, 3 * i + m] -= s
        if jac:
            for el in range(ne):
                for r in range(12):
                    for col in range(12):
                        stiff[el, r, col] -= accel * g1[r, col] + s2 * g2[r, col]
                        damp[el, r, col] -= 2.0 * speed * g1[r, col]
    for k in range(c.fol_idx.size):
        j = c.fol_idx[k]
        el = min(j // 6, ne - 1)
        off = j - 3 - 6 * el
        ns = math.sqrt(x[j] ** 2 + x[j + 1] ** 2 + x[j + 2] ** 2)
        f = c.fol_f[k]
        for i in range(3):
            ef[el, off + i] += f * x[j + i] / ns
            if jac:
                for m in range(3):
                    tt = x[j + i] * x[j + m] / (ns * ns)
                    stiff[el, off + i, off + 3 + m] += f * ((1.0 if i == m else 0.0) - tt) / ns


@numba.njit(cache=True, _nrt=False)
def _assemble(c):  # pragma: no cover - jitted
    qf, ef = c.qf, c.ef
    for i in range(qf.size):
        qf[i] = c.qc[i]
    for el in range(ef.shape[0]):
        for r in range(12):
            qf[6 * el + r] += ef[el, r]


@numba.njit(cache=True, _nrt=False)
def full_force(c, t, q, v):  # pragma: no cover - jitted
    """Full force ``c.qf`` at the state (``c.x``, ``c.xd`` hold the full state after)."""
    _set_state(c, t, q, v)
    _gather(c)
    fp = c.fp
    speed, accel = _transport(fp[4], fp[5], t)
    _force_kernel(c.e, c.ed, c.bn, c.bw, fp[0], fp[1], fp[2], fp[3], speed, c.ef)
    _inertia_and_followers(c, speed, accel, False, c.none, c.none)
    _assemble(c)


@numba.njit(cache=True, _nrt=False)
def reduce_full(c, full, out):  # pragma: no cover - jitted
    """``out = full[free] - M_fp xdd_p`` (the prescribed accelerations are in ``c.pre``;
    only the moving coordinates, the others have none)."""
    mov, mfk, pre = c.mov, c.mfk, c.pre
    for i in range(c.free.size):
        s = full[c.free[i]]
        for jj in range(mov.size):
            s -= mfk[i, mov[jj]] * pre[2, mov[jj]]
        out[i] = s


@numba.njit(cache=True, _nrt=False)
def reduced_force(c, t, q, v, out):  # pragma: no cover - jitted
    """Reduced generalised force ``Q_f - M_fp xdd_p(t)``, shape ``(n,)`` [N, N m]."""
    full_force(c, t, q, v)
    reduce_full(c, c.qf, out)


@numba.njit(cache=True, _nrt=False)
def cholesky_solve(cb, dinv, b):  # pragma: no cover - jitted
    """Solve ``L L^T x = b`` in place; ``cb[i - j, j] = L[i, j]`` (scipy lower band form),
    ``dinv = 1 / cb[0]``."""
    kd = cb.shape[0] - 1
    n = b.size
    for j in range(n):              # L y = b, column by column: independent updates
        bj = b[j] * dinv[j]
        b[j] = bj
        for i in range(1, min(kd, n - 1 - j) + 1):
            b[j + i] -= cb[i, j] * bj
    for i in range(n - 1, -1, -1):  # L^T x = y, row by row: two partial sums break the chain
        s0 = b[i]
        s1 = 0.0
        top = min(kd, n - 1 - i)
        k = 1
        while k + 1 <= top:
            s0 -= cb[k, i] * b[i + k]
            s1 -= cb[k + 1, i] * b[i + k + 1]
            k += 2
        if k <= top:
            s0 -= cb[k, i] * b[i + k]
        b[i] = (s0 + s1) * dinv[i]


@numba.njit(cache=True, _nrt=False)
def kronecker_solve(cb, dinv, b):  # pragma: no cover - jitted
    """Solve ``(L L^T (x) I3) x = b`` in place: the three components of each scalar dof
    (``b[3 d : 3 d + 3]``) share the scalar factor ``cb[i - j, j] = L[i, j]``,
    ``dinv = 1 / cb[0]``."""
    kd = cb.shape[0] - 1
    n = dinv.size
    for j in range(n):              # L y = b
        d = dinv[j]
        y0, y1, y2 = b[3 * j] * d, b[3 * j + 1] * d, b[3 * j + 2] * d
        b[3 * j], b[3 * j + 1], b[3 * j + 2] = y0, y1, y2
        for i in range(1, min(kd, n - 1 - j) + 1):
            lij = cb[i, j]
            r = 3 * (j + i)
            b[r] -= lij * y0
            b[r + 1] -= lij * y1
            b[r + 2] -= lij * y2
    for i in range(n - 1, -1, -1):  # L^T x = y
        s0, s1, s2 = b[3 * i], b[3 * i + 1], b[3 * i + 2]
        for k in range(1, min(kd, n - 1 - i) + 1):
            lki = cb[k, i]
            r = 3 * (i + k)
            s0 -= lki * b[r]
            s1 -= lki * b[r + 1]
            s2 -= lki * b[r + 2]
        d = dinv[i]
        b[3 * i], b[3 * i + 1], b[3 * i + 2] = s0 * d, s1 * d, s2 * d


@numba.njit(cache=True, _nrt=False)
def mass_solve(c, b):  # pragma: no cover - jitted
    """``b <- M_ff^-1 b`` in place: :func:`kronecker_solve` when the free set allows,
    else :func:`cholesky_solve`."""
    if c.kdinv.size:
        kronecker_solve(c.kchol, c.kdinv, b)
    else:
        cholesky_solve(c.chol, c.dinv, b)


@numba.njit(cache=True, _nrt=False)
def accelerations(c, t, q, v, out):  # pragma: no cover - jitted
    """``qdd = M_ff^-1 (Q_f - M_fp xdd_p)`` into `out`."""
    reduced_force(c, t, q, v, out)
    mass_solve(c, out)


@numba.njit(cache=True)
def band_matvec(mb, x, out):  # pragma: no cover - jitted
    """``out = A x`` for a square band ``mb[kd + i - j, j] = A[i, j]`` (``2 kd + 1`` rows)."""
    kd = (mb.shape[0] - 1) // 2
    n = x.size
    for i in range(n):
        s = 0.0
        for j in range(max(0, i - kd), min(n, i + kd + 1)):
            s += mb[kd + i - j, j] * x[j]
        out[i] = s


@numba.njit(cache=True, _nrt=True)   # explicit: the tangent kernel allocates, whoever calls
def jacobian_blocks(c, t, q, v, stiff, damp):  # pragma: no cover - jitted
    """Element blocks ``dQ/dx``, ``dQ/dxd`` ``(n_e, 12, 12)`` (internal, ALE, follower)."""
    _set_state(c, t, q, v)
    _gather(c)
    stiff[:] = 0.0
    damp[:] = 0.0
    fp = c.fp
    speed, accel = _transport(fp[4], fp[5], t)
    _kernel(c.e, c.ed, c.bn, c.bw, fp[0], fp[1], fp[2], fp[3], speed, True, c.ef, stiff, damp)
    _inertia_and_followers(c, speed, accel, True, stiff, damp)


@numba.njit(cache=True, _nrt=False)
def assemble_iteration_band(c, stiff, damp, cm, ck, cd, ab, kl, ku):  # pragma: no cover - jitted
    """``ab <- sum_e  cm (x) M_e - ck (x) K_e - cd (x) D_e`` on the reduced coordinates.

    ``cm, ck, cd`` are ``(s, s)`` stage matrices; reduced coordinate ``i`` of stage
    ``a`` is row ``s i + a`` (stage-interleaved, so the matrix stays banded). `ab` is
    LAPACK's general band layout with ``2 kl + ku + 1`` rows (zeroed here).
    """
    ns = cm.shape[0]
    me = c.mats[0]
    red = c.red
    ab[:] = 0.0
    d0 = kl + ku
    for el in range(stiff.shape[0]):
        b = 6 * el
        for r in range(12):
            rr = red[b + r]
            if rr < 0:
                continue
            for col in range(12):
                cc = red[b + col]
                if cc < 0:
                    continue
                m, k, d = me[r, col], stiff[el, r, col], damp[el, r, col]
                for sa in range(ns):
                    row = ns * rr + sa
                    for sb in range(ns):
                        cx = ns * cc + sb
                        ab[d0 + row - cx, cx] += cm[sa, sb] * m - ck[sa, sb] * k - cd[sa, sb] * d


@numba.njit(cache=True)
def band_lu(ab, kl, ku, piv):  # pragma: no cover - jitted
    """LU with partial pivoting of a band matrix in place (LAPACK ``dgbtf2``).

    Returns 0, or ``j + 1`` if the pivot of column ``j`` is exactly zero.
    """
    n = ab.shape[1]
    kv = kl + ku
    ju = 0
    for j in range(n):
        km = min(kl, n - 1 - j)
        jp = 0
        best = abs(ab[kv, j])
        for i in range(1, km + 1):
            if abs(ab[kv + i, j]) > best:
                best = abs(ab[kv + i, j])
                jp = i
        piv[j] = j + jp
        if ab[kv + jp, j] == 0.0:
            return j + 1
        ju = max(ju, min(j + ku + jp, n - 1))
        if jp != 0:
            for cx in range(j, ju + 1):
                tmp = ab[kv + j - cx, cx]
                ab[kv + j - cx, cx] = ab[kv + j + jp - cx, cx]
                ab[kv + j + jp - cx, cx] = tmp
        if km > 0:
            p = ab[kv, j]
            for i in range(1, km + 1):
                ab[kv + i, j] /= p
            for cx in range(j + 1, ju + 1):
                f = ab[kv + j - cx, cx]
                if f != 0.0:
                    for i in range(1, km + 1):
                        ab[kv + j + i - cx, cx] -= ab[kv + i, j] * f
    return 0


@numba.njit(cache=True)
def band_solve(ab, kl, ku, piv, b):  # pragma: no cover - jitted
    """Solve ``A x = b`` in place with the factors of :func:`band_lu` (LAPACK ``dgbtrs``)."""
    n = ab.shape[1]
    kv = kl + ku
    for j in range(n - 1):
        lm = min(kl, n - 1 - j)
        p = piv[j]
        if p != j:
            tmp = b[p]
            b[p] = b[j]
            b[j] = tmp
        for i in range(1, lm + 1):
            b[j + i] -= ab[kv + i, j] * b[j]
    for j in range(n - 1, -1, -1):
        if b[j] != 0.0:
            b[j] /= ab[kv, j]
            tmp = b[j]
            for i in range(max(0, j - kv), j):
                b[i] -= tmp * ab[kv + i - j, j]


# ------------------------------------------------------------------ Newton control
@numba.njit(cache=True)
def newton_verdict(state, k, dq, tol, max_iter, reuse):  # pragma: no cover - jitted
    """Hairer--Wanner convergence test of :class:`~simulator.integrators._base.NewtonMonitor`.

    ``state = [rate, steps since the rate was measured, previous |dq|]`` (NaN: none).
    Returns 1 (converged), 0 (continue) or -1 (diverged).
    """
    if not math.isfinite(dq):
        return -1
    if dq == 0.0 or (k == 0 and dq < tol):
        return 1
    rate = state[0]
    if k == 0 and dq < 1.0 and not math.isnan(rate) and state[1] < reuse \
            and rate / (1.0 - rate) * dq < tol:
        state[1] += 1.0
        return 1
    if not math.isnan(state[2]):
        r = dq / state[2]
        if r >= 1.0 or r ** (max_iter - k) / (1.0 - r) * dq > tol:
            return -1
        if r / (1.0 - r) * dq < tol:
            state[0] = r
            state[1] = 0.0
            return 1
    state[2] = dq
    return 0
