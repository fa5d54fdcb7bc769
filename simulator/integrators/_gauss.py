"""Two-stage Gauss-Legendre collocation: implicit, fourth order, symplectic, A-stable."""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from filwind import UserError

from .._core_kernels import assemble_iteration_band, band_lu, jacobian_blocks
from ._base import FixedGrid, Integrator, NewtonMonitor, compiled_core_of
from ._compiled import all_finite, gauss_newton
from ._galpha import _Factorization

__all__ = ["GaussLegendre"]

_S3 = math.sqrt(3.0)
_A = np.array([[0.25, 0.25 - _S3 / 6.0], [0.25 + _S3 / 6.0, 0.25]])
_C = np.array([0.5 - _S3 / 6.0, 0.5 + _S3 / 6.0])
_B = np.array([0.5, 0.5])
_A2 = _A @ _A          # stage positions:  Q_i = q + c_i h v + h^2 (A^2)_il K_l
_BA = _B @ _A          # end position:     q1 = q + h v + h^2 (b A)_l K_l


class GaussLegendre(Integrator):
    """Fixed-step two-stage Gauss-Legendre (order 4) for ``M qdd = Q(t, q, qd)``.

    On the first-order form ``y = (q, v)``, ``y' = (v, a)`` the stage
    velocities are eliminated, leaving the stage accelerations ``K_1, K_2``
    as unknowns of ``M K_i = Q(t + c_i h, Q_i, V_i)`` with
    ``Q_i = q + c_i h v + h^2 (A^2)_il K_l`` and ``V_i = v + h A_il K_l``.

    Properties (linear theory): A-stable with ``|R(i omega h)| = 1`` (no
    numerical damping: stiff axial modes are kept, not damped), symplectic
    (quadratic invariants conserved), relative phase error about
    ``(omega h)^4 / 720``: a frequency error of 1e-4 needs about 12 steps per
    period against about 180 for the trapezoidal rule. Use it for
    accurate frequencies and long energy-conserving runs on smooth problems;
    prefer ``generalized-alpha`` when high modes must be damped (contact,
    impulsive starts).

    Newton: simplified Newton with the frozen iteration matrix
    ``I (x) M - h^2 A^2 (x) K - h A (x) D`` (``K = dQ/dq``, ``D = dQ/dv`` from
    ``system.jacobians``), stage-interleaved so it stays banded (LAPACK
    banded LU, one factorisation per Jacobian); the same convergence test on
    the stage positions, rate memory and Jacobian refresh as
    ``generalized-alpha``; the stages start from ``a(t_n)`` extrapolated
    linearly with the previous step. The end-of-step acceleration
    (one more evaluation) feeds the quintic Hermite dense output and the next
    step's initial guess. A Newton failure with fresh Jacobians splits the
    current step into halving substeps
    (:class:`~simulator.integrators._base.FixedGrid`) until it converges or
    the substep falls below ``min_step_s``.

    Assumptions: no kept algebraic constraints (``n_constraints == 0``; the
    fixed and prescribed coordinates of the model are eliminated exactly).

    On a fully compiled system (``system.compiled_core()``, with
    ``jacobian_reuse``) the Jacobian blocks, the banded stage matrix, its LU and
    the whole Newton loop are compiled (:class:`_CompiledStages`); same
    iteration, same counters.
    """

    name = "gauss-legendre"
    order = 4
    implicit = True

    def __init__(self, system, t0, q0, v0, *, t_bound, options) -> None:
        super().__init__(system, t0, q0, v0, t_bound=t_bound, options=options)
        if options.step_s is None:
            raise UserError("gauss-legendre is a fixed-step method and needs a step",
                            field="integrator.step_s", value=None)
        if system.n_constraints:
            raise UserError("gauss-legendre does not handle kept algebraic constraints; use "
                            "constraints.method = \"eliminate\" or generalized-alpha",
                            field="integrator.name", value=self.name)
        n = system.n
        self._M = sp.csc_matrix(system.mass)
        self._mass_dot = self._M.toarray().dot if n <= 300 else self._M.dot
        self._grid = FixedGrid(self.t, float(options.step_s), self.t_bound,
                               min_step_s=options.min_step_s)
        self._tol = max(10 * np.finfo(float).eps / options.rtol, min(0.03, options.rtol ** 0.5))
        self._jac = None
        self._lu = None
        self._lu_h = math.nan
        self._monitor = NewtonMonitor(max_iter=self.options.newton_max_iter)
        core = compiled_core_of(system) if options.jacobian_reuse else None
        self._fast = _CompiledStages(core) if core is not None else None
        self.a = self._accelerations(self.t, self.q, self.v)

    def _factorize(self, h: float) -> bool:
        if self._fast is not None:
            ok = self._fast.factorize(h)
            self._lu, self._lu_h = (self._fast, h) if ok else (None, math.nan)
            self._monitor.forget()
            return ok
        K, D = self._jac
        S = (sp.kron(self._M, np.eye(2)) - h * h * sp.kron(K, _A2) - h * sp.kron(D, _A))
        lu = _Factorization(sp.csc_matrix(S), banded_ok=True)
        self._lu, self._lu_h = (lu, h) if lu.ok else (None, math.nan)
        self._monitor.forget()
        return lu.ok

    def _step_impl(self) -> tuple[bool, str]:
        fresh = False
        if self._jac is None or not self.options.jacobian_reuse:
            self._evaluate_jacobians()
            fresh = True
        while True:
            t1 = self._grid.target(self.t)
            h = t1 - self.t
            ok, n_iter, K = self._newton(h)
            if ok:
                break
            if not fresh:
                self._evaluate_jacobians()
                fresh = True
                continue
            self.n_rejected += 1
            if not self._grid.split(self.t):
                return False, (f"Newton failed to converge even with substeps of the fixed step "
                               f"down to integrator.min_step_s = {self.options.min_step_s:.3g} s")
        self._grid.accepted(t1)
        # K is (n, 2): column i = stage acceleration K_i
        self.q = self.q + h * self.v + (h * h) * (K @ _BA)
        self.v = self.v + h * (K @ _B)
        self.t = t1
        if n_iter > 3:
            self._jac = None
        if all_finite(self.q, self.v):
            self.a = self._accelerations(self.t, self.q, self.v)
        return True, ""

    def _evaluate_jacobians(self) -> None:
        self.n_jacobian += 1
        self._lu = None
        if self._fast is not None:
            self._fast.jacobians(self.t, self.q, self.v)
            self._jac = True
            return
        K, D = self.system.jacobians(self.t, self.q, self.v)
        self._jac = (sp.csc_matrix(K), sp.csc_matrix(D))

    def _newton(self, h: float):
        """Stage accelerations ``K (n, 2)``: ``(converged, iterations, K)``."""
        opts, sysm = self.options, self.system
        n = sysm.n
        if self._lu is None or abs(self._lu_h - h) > 1e-6 * h:
            if not self._factorize(h):
                return False, 0, None
        # initial guess: a(t_n) extrapolated linearly with the last step's change
        K = np.repeat(self.a[:, None], 2, axis=1)
        if self.a_old is not None and self.t_old is not None and self.t > self.t_old:
            K += np.outer((self.a - self.a_old) / (self.t - self.t_old), _C * h)
        w = (h * h) / ((opts.atol + opts.rtol * np.abs(self.q)) * math.sqrt(2 * n))
        if self._fast is not None:
            self._monitor.start()
            verdict, its = self._fast.newton(self.t, h, self.q, self.v, K, w, self._monitor,
                                             self._tol)
            self.n_rhs += 2 * its
            self.n_newton += its
            ok = verdict == NewtonMonitor.CONVERGED
            return ok, its, (K if ok else None)
        base_q = self.q[:, None] + np.outer(h * self.v, _C)  # q + c_i h v
        ts = self.t + _C * h
        r = np.empty((n, 2))
        self._monitor.start()
        k = 0
        try:
            for k in range(opts.newton_max_iter):
                Q = base_q + (h * h) * (K @ _A2.T)
                V = self.v[:, None] + h * (K @ _A.T)
                for i in range(2):
                    r[:, i] = sysm.force(ts[i], Q[:, i], V[:, i]) - self._mass_dot(K[:, i])
                self.n_rhs += 2
                self.n_newton += 1
                dK = self._lu.solve(r.ravel()).reshape(n, 2)   # stage-interleaved
                K += dK
                dQ = (dK @ _A2.T) * w[:, None]
                verdict = self._monitor.verdict(k, math.sqrt(float(np.sum(dQ * dQ))), self._tol)
                if verdict == NewtonMonitor.DIVERGED:
                    return False, k + 1, None
                if verdict == NewtonMonitor.CONVERGED:
                    break
            else:
                return False, opts.newton_max_iter, None
        except FloatingPointError:
            return False, k + 1, None
        return True, k + 1, K


class _CompiledStages:
    """Jacobian blocks, banded stage-interleaved factor and Newton loop on a compiled core.

    The iteration matrix ``I (x) M - h^2 A^2 (x) K - h A (x) D`` is assembled from
    the element blocks straight into band storage and factorised by
    :func:`~simulator._core_kernels.band_lu`; :func:`~simulator.integrators._compiled.gauss_newton`
    iterates.
    """

    def __init__(self, core) -> None:
        self.core = core
        n = core.n
        self.stiff, self.damp = core.new_blocks()
        self.kl, self.ku, shape = core.band_shape(2)
        self.ab = np.zeros(shape)
        self.piv = np.zeros(2 * n, np.int64)
        self.work = np.zeros((5, n))
        self.rhs = np.zeros(2 * n)

    def jacobians(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        jacobian_blocks(self.core.data, t, q, v, self.stiff, self.damp)

    def factorize(self, h: float) -> bool:
        assemble_iteration_band(self.core.data, self.stiff, self.damp, np.eye(2), (h * h) * _A2,
                                h * _A, self.ab, self.kl, self.ku)
        return band_lu(self.ab, self.kl, self.ku, self.piv) == 0

    def newton(self, t, h, q, v, K, w, monitor, tol) -> tuple[int, int]:
        wk = self.work
        return gauss_newton(self.core.data, t, h, q, v, K, w, _A2, _A, _C, self.ab, self.kl, self.ku,
                            self.piv, monitor.state, tol, monitor.max_iter, monitor.reuse, wk[0],
                            wk[1], wk[2], wk[3], wk[4], self.rhs)
