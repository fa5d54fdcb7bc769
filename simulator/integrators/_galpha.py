"""Generalised-alpha (Chung-Hulbert, Arnold-Bruls form) with Newton and step-size control."""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg.lapack import dgbtrf as _dgbtrf
from scipy.linalg.lapack import dgbtrs as _dgbtrs

from .._core_kernels import assemble_iteration_band, band_lu, jacobian_blocks
from ._base import FixedGrid, Integrator, NewtonMonitor, compiled_core_of
from ._compiled import galpha_newton, weighted_rms

__all__ = ["GeneralizedAlpha", "galpha_coefficients"]


def galpha_coefficients(rho_inf: float) -> tuple[float, float, float, float]:
    """``(alpha_m, alpha_f, gamma, beta)`` of Chung & Hulbert (1993) for ``rho_inf``.

    ``alpha_m = (2 rho - 1)/(rho + 1)``, ``alpha_f = rho/(rho + 1)``,
    ``gamma = 1/2 - alpha_m + alpha_f``, ``beta = (1 - alpha_m + alpha_f)^2 / 4``:
    second order, unconditionally stable for linear systems, with spectral
    radius ``rho_inf`` as ``omega h -> infinity``.
    """
    am = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0)
    af = rho_inf / (rho_inf + 1.0)
    gamma = 0.5 - am + af
    beta = 0.25 * (gamma + 0.5) ** 2
    return am, af, gamma, beta


class _Factorization:
    """LU of the iteration matrix: LAPACK banded (``dgbtrf``) when unconstrained and
    narrow-banded (ANCF meshes in node order: half-bandwidth 11), else SuperLU.

    Both raise nothing: ``ok`` is False for an exactly singular matrix.
    """

    _MAX_BAND = 64

    def __init__(self, A: sp.csc_matrix, *, banded_ok: bool) -> None:
        A = sp.coo_matrix(A)
        n = A.shape[0]
        off = A.row - A.col
        kl = int(max(0, off.max(initial=0)))
        ku = int(max(0, -off.min(initial=0)))
        self.ok = True
        if banded_ok and max(kl, ku) <= self._MAX_BAND and n > 2 * (kl + ku):
            ab = np.zeros((2 * kl + ku + 1, n))
            np.add.at(ab, (kl + ku + A.row - A.col, A.col), A.data)
            self._lu, self._piv, info = _dgbtrf(ab, kl, ku)
            self._band = (kl, ku)
            self.ok = info == 0
            self._splu = None
        else:
            try:
                self._splu = spla.splu(sp.csc_matrix(A))
            except RuntimeError:  # exactly singular
                self.ok = False

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self._splu is not None:
            return self._splu.solve(b)
        x, _ = _dgbtrs(self._lu, *self._band, b, self._piv)
        return x


class GeneralizedAlpha(Integrator):
    """Implicit second-order generalised-alpha for ``M qdd + Phi_q^T lam = Q``, ``Phi = 0``.

    Arnold & Bruls (2007) form: with the pseudo-acceleration ``a``,

    ``q1 = q0 + h v0 + h^2 (1/2 - beta) a0 + h^2 beta a1``,
    ``v1 = v0 + h (1 - gamma) a0 + h gamma a1``,
    ``(1 - alpha_m) a1 + alpha_m a0 = (1 - alpha_f) qdd1 + alpha_f qdd0``,

    and the equations of motion hold exactly at ``t1`` for the true
    acceleration ``qdd1``, which (with ``lam1``) is the Newton unknown.

    Constraints are kept as index-3 position equations ``Phi(t1, q1) = 0``,
    the constraint row scaled by ``1 / (h^2 beta')`` so the iteration matrix
    stays well conditioned as ``h -> 0`` (Bottasso, Bauchau & Cardona 2007).
    Positions then satisfy the constraints to the Newton tolerance at every
    step; velocities satisfy them only to ``O(h^2)`` (no Baumgarte terms are
    used by this method, so ``system.baumgarte`` is ignored).

    Newton: iteration matrix

    ``[[M - beta' K - gamma' D, Phi_q^T], [Phi_q, 0]]``, ``K = dQ/dq``,
    ``D = dQ/dv``, ``beta' = h^2 beta (1-alpha_f)/(1-alpha_m)``,
    ``gamma' = h gamma (1-alpha_f)/(1-alpha_m)``,

    from the system's analytic sparse Jacobians, factorised by LAPACK's banded
    LU when there are no algebraic constraints (ANCF meshes in node order are
    banded, half-bandwidth 11) and by SuperLU otherwise. The geometric
    stiffness of the constraint forces ``(Phi_q^T lam)_q`` is neglected (it
    only slows convergence). Modified Newton (``jacobian_reuse``) keeps the
    factorisation across iterations and steps and re-evaluates the Jacobians
    when Newton fails or needed more than 3 iterations; the matrix is
    re-factorised whenever ``h`` changes. Convergence is judged on the
    position increment in the weighted RMS norm with the estimated rate
    (``rate / (1 - rate) |dq| < tol_N``, ``tol_N = max(10 eps / rtol,
    min(0.03, sqrt(rtol)))`` as in scipy's Radau), so the Newton error stays
    a small fraction of the local error tolerance. As in Hairer & Wanner's
    RADAU5, the rate measured on a recent step is carried over: a first
    correction below the local error scale (``|dq| < 1``) with
    ``rate / (1 - rate) |dq| < tol_N`` is accepted without a
    second residual evaluation, for at most 10 steps before the rate is
    measured again (and never across a new factorisation), which halves the
    cost of nearly linear steps.

    Step-size control (unless ``fixed_step``): the local position error is
    estimated as ``h^2 |beta - 1/6| (a1 - a0)`` (Zienkiewicz & Xie 1991 for
    Newmark-type updates, applied to the pseudo-accelerations), measured in
    the weighted RMS norm with ``rtol`` and ``atol``; the next step is
    ``h err^(-1/3)`` with safety 0.9, limited to a factor 0.2..2, small
    increases (< 25 %) skipped to keep the factorisation. A Newton failure
    halves the step (after one retry with fresh Jacobians); below
    ``min_step_s`` the step fails. With ``fixed_step`` the step is constant
    except that a Newton failure splits the current grid step into halving
    substeps (:class:`~simulator.integrators._base.FixedGrid`). Assumption: after a step change the
    pseudo-acceleration history is kept as is, which costs a local
    first-order error that the controller absorbs (no variable-step
    correction of the alpha coefficients).

    On a fully compiled system (``system.compiled_core()``, no kept
    constraints, ``jacobian_reuse``) the Jacobian blocks go straight into band
    storage, the band LU and the Newton loop are compiled
    (:class:`_CompiledIteration`); same iteration, same counters.

    References
    ----------
    Chung J., Hulbert G. M. (1993), J. Appl. Mech. 60:371-375.
    Arnold M., Bruls O. (2007), Multibody Syst. Dyn. 18:185-202.
    """

    name = "generalized-alpha"
    order = 2
    adaptive = True
    implicit = True

    def __init__(self, system, t0, q0, v0, *, t_bound, options) -> None:
        super().__init__(system, t0, q0, v0, t_bound=t_bound, options=options)
        self.adaptive = not options.fixed_step
        self.alpha_m, self.alpha_f, self.gamma, self.beta = galpha_coefficients(
            options.spectral_radius)
        self._m = system.n_constraints
        self._M = sp.csc_matrix(system.mass)
        # M @ x in the Newton loop: a dense product is cheaper than the sparse call
        # overhead up to a few hundred coordinates
        self._mass_dot = (self._M.toarray().dot if system.n <= 300 else self._M.dot)
        self.a = self._accelerations(self.t, self.q, self.v)
        self._abar = self.a.copy()
        self._lam = self._initial_multipliers()
        self._newton_tol = max(10 * np.finfo(float).eps / options.rtol,
                               min(0.03, options.rtol ** 0.5))
        self._grid = (FixedGrid(self.t, float(options.step_s), self.t_bound,
                                min_step_s=options.min_step_s) if options.fixed_step else None)
        self._jac = None          # (K, D) last evaluated
        self._jac_fresh = False   # evaluated for the current step attempt
        self._lu = None
        self._lu_h = math.nan
        self._monitor = NewtonMonitor(max_iter=self.options.newton_max_iter)
        core = compiled_core_of(system) if options.jacobian_reuse and not self._m else None
        self._fast = _CompiledIteration(core) if core is not None else None
        if options.step_s is not None:
            self.h = min(float(options.step_s), options.max_step_s)
        else:
            self.h = self._initial_step()

    # -- set-up -------------------------------------------------------------------------
    def _initial_multipliers(self) -> np.ndarray:
        if self._m == 0:
            return np.zeros(0)
        G = sp.csc_matrix(self.system.constraint_jacobian(self.t, self.q))
        self.n_rhs += 1
        resid = self.system.force(self.t, self.q, self.v) - self._M @ self.a
        return spla.spsolve(sp.csc_matrix(G @ G.T), G @ resid).reshape(self._m)

    def _initial_step(self) -> float:
        """``h`` whose constant-acceleration position change is about ``sqrt(tol)`` scaled.

        Hairer-style estimate ``h0 = 0.1 sqrt(2 / |qdd|_w)`` capped at 1 % of
        the interval; the controller corrects it within a few steps.
        """
        span = self.t_bound - self.t
        d = self._norm(1.0, self.a, np.zeros_like(self.a), self.q, self.q)
        h = 0.01 * span if d == 0.0 else min(0.01 * span, 0.1 * math.sqrt(2.0 / d))
        return float(min(max(h, self.options.min_step_s), self.options.max_step_s))

    def _norm(self, c: float, x: np.ndarray, y: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> float:
        """``sqrt(mean((c (x - y) / (atol + rtol max(|q0|, |q1|)))^2))`` (compiled)."""
        return float(weighted_rms(c, x, y, q0, q1, self.options.atol, self.options.rtol))

    # -- linear algebra ---------------------------------------------------------------
    def _evaluate_jacobians(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        self.n_jacobian += 1
        self._jac_fresh = True
        self._lu = None
        if self._fast is not None:
            self._fast.jacobians(t, q, v)
            self._jac = True
            return
        K, D = self.system.jacobians(t, q, v)
        self._jac = (sp.csc_matrix(K), sp.csc_matrix(D))

    def _factorize(self, h: float, t: float, q: np.ndarray) -> bool:
        c = (1.0 - self.alpha_f) / (1.0 - self.alpha_m)
        bp, gp = h * h * self.beta * c, h * self.gamma * c
        if self._fast is not None:
            ok = self._fast.factorize(bp, gp)
            self._lu, self._lu_h = (self._fast, h) if ok else (None, self._lu_h)
            return ok
        K, D = self._jac
        S = self._M - bp * K - gp * D
        if self._m:
            G = sp.csc_matrix(self.system.constraint_jacobian(t, q))
            S = sp.bmat([[S, G.T], [G, None]], format="csc")
        lu = _Factorization(S, banded_ok=not self._m)
        if not lu.ok:
            self._lu = None
            return False
        self._lu, self._lu_h = lu, h
        return True

    # -- one step ----------------------------------------------------------------------
    def _step_impl(self) -> tuple[bool, str]:
        opts = self.options
        if self._jac is None or not opts.jacobian_reuse:
            self._evaluate_jacobians(self.t, self.q, self.v)
        else:
            self._jac_fresh = False
        while True:
            if self.adaptive:
                h = min(self.h, self.t_bound - self.t)
                t1 = self.t_bound if self.t_bound - (self.t + h) < 1e-9 * h else self.t + h
            else:
                t1 = self._grid.target(self.t)
            h = t1 - self.t
            ok, n_iter, state = self._newton(h, t1)
            if not ok:
                if not self._jac_fresh:
                    self._evaluate_jacobians(self.t, self.q, self.v)
                    continue
                self.n_rejected += 1
                if not self.adaptive:
                    if self._grid.split(self.t):
                        continue
                    return False, (f"Newton failed to converge even with substeps of the fixed "
                                   f"step down to integrator.min_step_s = {opts.min_step_s:.3g} s")
                self.h = 0.5 * h
                if self.h < opts.min_step_s:
                    return False, (f"Newton failed to converge at the minimum step "
                                   f"integrator.min_step_s = {opts.min_step_s:.3g} s")
                continue
            q1, v1, qdd1, abar1, lam1 = state
            if self.adaptive:
                err = self._norm(h * h * abs(self.beta - 1.0 / 6.0), abar1, self._abar, self.q, q1)
                factor = 2.0 if err == 0.0 else min(2.0, max(0.2, 0.9 * err ** (-1.0 / 3.0)))
                if err > 1.0:
                    self.n_rejected += 1
                    self.h = h * factor
                    if self.h < opts.min_step_s:
                        return False, (f"step-size collapse: error control asks for "
                                       f"h = {self.h:.3g} s below integrator.min_step_s = "
                                       f"{opts.min_step_s:.3g} s")
                    continue
                if 1.0 <= factor < 1.25 or n_iter > 3:
                    factor = min(factor, 1.0)
                if t1 < self.t_bound:  # keep the controller's step, not the clipped last one
                    self.h = min(h * factor, opts.max_step_s)
            break
        if self._grid is not None:
            self._grid.accepted(t1)
        self.t, self.q, self.v, self.a = t1, q1, v1, qdd1
        self._abar, self._lam = abar1, lam1
        if n_iter > 3:
            self._jac = None  # slow convergence: fresh Jacobians at the next step
        return True, ""

    def _newton(self, h: float, t1: float):
        """Solve for ``(qdd1, lam1)``; return ``(converged, iterations, state)``.

        Written with few array temporaries: on small meshes the Python overhead
        of this loop is comparable to a force evaluation.
        """
        am, af, gamma, beta = self.alpha_m, self.alpha_f, self.gamma, self.beta
        opts, sysm, m = self.options, self.system, self._m
        tol = self._newton_tol
        c = (1.0 - af) / (1.0 - am)
        bp, gp = h * h * beta * c, h * gamma * c
        a0, qdd0 = self._abar, self.a
        # c0 = (af qdd0 - am a0) / (1 - am) enters q*, v* and a1 = c0 + c qdd1
        c0 = (af / (1.0 - am)) * qdd0
        c0 -= (am / (1.0 - am)) * a0
        # q1 = q + h v + h^2 ((1/2 - beta) a0 + beta c0) + bp qdd1
        q1 = self.q + h * self.v
        q1 += (h * h * (0.5 - beta)) * a0
        q1 += (h * h * beta) * c0
        v1 = self.v + (h * (1.0 - gamma)) * a0
        v1 += (h * gamma) * c0
        x = qdd0.copy()  # predictor: qdd extrapolated linearly with the last step's change
        if self.a_old is not None and self.t_old is not None and self.t > self.t_old:
            x += (h / (self.t - self.t_old)) * (qdd0 - self.a_old)
        q1 += bp * x
        v1 += gp * x
        # weighted RMS norm of the position increment bp * dx
        w = np.abs(self.q)
        w *= opts.rtol
        w += opts.atol
        np.divide(bp / math.sqrt(max(self.system.n, 1)), w, out=w)
        lam = self._lam.copy()
        self._monitor.start()
        if self._fast is not None:
            if self._lu is None or abs(self._lu_h - h) > 1e-6 * h:
                if not self._factorize(h, t1, q1):
                    return False, 0, None
                self._monitor.forget()
            verdict, its = self._fast.newton(t1, q1, v1, x, w, bp, gp, self._monitor, tol)
            self.n_newton += its
            self.n_rhs += its
            if verdict != NewtonMonitor.CONVERGED:
                return False, its, None
            c0 += c * x
            return True, its, (q1, v1, x, c0, lam)
        k = 0
        try:
            for k in range(opts.newton_max_iter):
                if not opts.jacobian_reuse and k > 0:
                    self._evaluate_jacobians(t1, q1, v1)
                if self._lu is None or abs(self._lu_h - h) > 1e-6 * h:  # round-off in h: reuse
                    if not self._factorize(h, t1, q1):
                        return False, k, None
                    self._monitor.forget()
                self.n_newton += 1
                self.n_rhs += 1
                r = sysm.force(t1, q1, v1)
                r -= self._mass_dot(x)
                if m:
                    r -= sysm.constraint_jacobian(t1, q1).T @ lam
                    dx = self._lu.solve(np.concatenate([r, -sysm.constraint(t1, q1) / bp]))
                    lam += dx[self.system.n:]
                    dx = dx[:self.system.n]
                else:
                    dx = self._lu.solve(r)
                x += dx
                q1 += bp * dx
                v1 += gp * dx
                dx *= w
                verdict = self._monitor.verdict(k, math.sqrt(float(dx @ dx)), tol)
                if verdict == NewtonMonitor.DIVERGED:
                    return False, k + 1, None
                if verdict == NewtonMonitor.CONVERGED:
                    break
            else:
                return False, opts.newton_max_iter, None
        except FloatingPointError:
            return False, k + 1, None
        c0 += c * x  # the new pseudo-acceleration a1
        return True, k + 1, (q1, v1, x, c0, lam)


class _CompiledIteration:
    """Jacobian blocks, banded factor of ``M - beta' K - gamma' D`` and Newton loop on a
    compiled core (:func:`~simulator.integrators._compiled.galpha_newton`)."""

    def __init__(self, core) -> None:
        self.core = core
        self.stiff, self.damp = core.new_blocks()
        self.kl, self.ku, shape = core.band_shape(1)
        self.ab = np.zeros(shape)
        self.piv = np.zeros(core.n, np.int64)
        self.work = np.zeros((2, core.n))
        self._one = np.ones((1, 1))

    def jacobians(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        jacobian_blocks(self.core.data, t, q, v, self.stiff, self.damp)

    def factorize(self, bp: float, gp: float) -> bool:
        assemble_iteration_band(self.core.data, self.stiff, self.damp, self._one, bp * self._one,
                                gp * self._one, self.ab, self.kl, self.ku)
        return band_lu(self.ab, self.kl, self.ku, self.piv) == 0

    def newton(self, t1, q1, v1, x, w, bp, gp, monitor, tol) -> tuple[int, int]:
        return galpha_newton(self.core.data, t1, q1, v1, x, w, bp, gp, self.ab, self.kl, self.ku,
                             self.piv, monitor.state, tol, monitor.max_iter, monitor.reuse,
                             self.work[0], self.work[1])
