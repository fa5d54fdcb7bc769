"""Adaptive explicit Runge-Kutta pairs: scipy's solver classes driving our right-hand side."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from scipy.integrate import DOP853 as _ScipyDOP853
from scipy.integrate import RK45 as _ScipyRK45

from ._base import Integrator, compiled_core_of
from ._compiled import (ADVANCE_COLLAPSE, ADVANCE_TINY_STEP, dop853_advance, dop853_attempts,
                        dop853_dense, dop853_eval)

__all__ = ["RK45", "DOP853"]


class _ScipyRungeKutta(Integrator):
    """Run a :class:`scipy.integrate.OdeSolver` on ``y = (q, v)``, ``y' = (v, a)``.

    ``a`` comes from ``system.accelerations`` (Baumgarte form for kept
    constraints). Error control is scipy's: the embedded estimate in the
    weighted RMS norm with ``rtol``, ``atol`` over q and v alike (``atol``
    therefore also bounds velocity errors, in m/s). The first trial step is
    ``step_s`` or scipy's estimate. Rejected attempts are counted from the
    evaluations each step used (``n_stages`` per attempt). Dense output is
    scipy's continuous extension (4th order for RK45, 7th for DOP853; DOP853
    spends 3 extra evaluations per step that is sampled).
    """

    adaptive = True
    _solver_class: ClassVar[type]

    def __init__(self, system, t0, q0, v0, *, t_bound, options) -> None:
        super().__init__(system, t0, q0, v0, t_bound=t_bound, options=options)
        n = system.n
        accelerations = system.accelerations
        ydot = np.empty(2 * n)

        def fun(t, y):
            self.n_rhs += 1
            ydot[:n] = y[n:]
            ydot[n:] = accelerations(t, y[:n], y[n:])
            return ydot.copy()

        first = options.step_s if options.step_s is not None else None
        self._solver = self._solver_class(
            fun, self.t, np.concatenate([self.q, self.v]), self.t_bound,
            rtol=options.rtol, atol=options.atol, max_step=options.max_step_s,
            first_step=None if first is None else min(first, self.t_bound - self.t))
        self._dense = None
        self._min_step = options.min_step_s

    def _step_impl(self) -> tuple[bool, str]:
        solver = self._solver
        before = self.n_rhs
        message = solver.step()
        attempts = max(1, (self.n_rhs - before) // solver.n_stages)
        self.n_rejected += attempts - 1
        if solver.status == "failed":
            return False, f"{message} (step {solver.h_abs:.3g} s)"
        if solver.step_size is not None and solver.step_size < self._min_step \
                and solver.t < self.t_bound:
            return False, (f"step-size collapse: h = {solver.step_size:.3g} s below "
                           f"integrator.min_step_s = {self._min_step:.3g} s")
        n = self.system.n
        self.t = solver.t
        self.q = solver.y[:n].copy()
        self.v = solver.y[n:].copy()
        self.h = solver.h_abs
        self._dense = None
        return True, ""

    def _dense_impl(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if self._dense is None:
            self._dense = self._solver.dense_output()
        y = self._dense(t)
        n = self.system.n
        return y[:n], y[n:]


def _tiny_step(h_abs: float) -> str:
    """scipy's message for a step below ``10 ulp(t)``."""
    return f"Required step size is less than spacing between numbers. (step {h_abs:.3g} s)"


class RK45(_ScipyRungeKutta):
    """Adaptive Dormand-Prince 5(4) (scipy ``RK45``), 6 evaluations per attempt."""

    name = "rk45"
    order = 5
    _solver_class = _ScipyRK45


class DOP853(_ScipyRungeKutta):
    """Adaptive Dormand-Prince 8(5,3) (scipy ``DOP853``), 12 evaluations per attempt.

    Fast path: on a fully compiled system (``system.compiled_core()``) the steps
    run in numba (:func:`~simulator.integrators._compiled.dop853_attempts`,
    :func:`~simulator.integrators._compiled.dop853_dense`): scipy's algorithm
    with its coefficients, error norm, step controller and dense output, so the
    accepted steps and the states are scipy's up to round-off; scipy's solver
    object is only used for the initial step selection. :meth:`advance` runs
    many steps of the driver's loop in one call
    (:func:`~simulator.integrators._compiled.dop853_advance`).
    """

    name = "dop853"
    order = 8
    _solver_class = _ScipyDOP853

    def __init__(self, system, t0, q0, v0, *, t_bound, options) -> None:
        super().__init__(system, t0, q0, v0, t_bound=t_bound, options=options)
        core = compiled_core_of(system)
        self._core = core
        if core is None:
            return
        m = 2 * system.n
        solver = self._solver
        self._y, self._f, self._h_abs = solver.y.copy(), solver.f.copy(), float(solver.h_abs)
        self._K = np.zeros((16, m))
        self._work = np.zeros((3, m))   # y_new, stage state, dense value
        self._F = np.zeros((7, m))
        self._y_old = None
        self._t_old = t0
        self._h_prev = 0.0
        self._tols = (float(solver.rtol), float(solver.atol))   # as scipy validated them

    def _step_impl(self) -> tuple[bool, str]:
        if self._core is None:
            return super()._step_impl()
        y_new, dy = self._work[0], self._work[1]
        ok, t_new, h, h_abs, attempts = dop853_attempts(
            self._core.data, self.t, self._y, self._f, self._h_abs, self.t_bound,
            self.options.max_step_s, self._tols[0], self._tols[1], self._K, y_new, dy)
        self.n_rhs += 12 * attempts
        self.n_rejected += max(attempts - 1, 0)
        if not ok:
            return False, _tiny_step(h_abs)
        if abs(t_new - self.t) < self._min_step and t_new < self.t_bound:
            return False, self._collapse(abs(t_new - self.t))
        n = self.system.n
        self._y_old, self._t_old, self._h_prev = self._y, self.t, h
        self._f_old = self._f
        self._y, self._f, self._h_abs = y_new.copy(), self._K[12].copy(), h_abs
        self.t = t_new
        self.q, self.v = self._y[:n], self._y[n:]   # views of this step's own state
        self.h = h_abs
        self._dense = None
        return True, ""

    def _collapse(self, h: float) -> str:
        return (f"step-size collapse: h = {h:.3g} s below "
                f"integrator.min_step_s = {self._min_step:.3g} s")

    def can_advance(self) -> bool:
        """True on a fully compiled system (the loop is
        :func:`~simulator.integrators._compiled.dop853_advance`)."""
        return self._core is not None

    def advance(self, t_out, k, q_out, v_out, *, max_steps):
        """:meth:`Integrator.advance` by :func:`~simulator.integrators._compiled.dop853_advance`."""
        ys = np.empty((4, self._y.size))
        ys[0], ys[1] = self._y, self._f
        if self._y_old is not None:
            ys[2], ys[3] = self._y_old, self._f_old
        code, t, t_old, h_prev, h_abs, k, steps, evals, rejected, info = dop853_advance(
            self._core.data, self.t, self._t_old, self._h_prev, self._h_abs, self.t_bound,
            self.options.max_step_s, self._tols[0], self._tols[1], self._min_step, ys, self._K,
            self._F, self._work, t_out, k, q_out, v_out, max_steps)
        self.n_rhs += evals
        self.n_rejected += rejected
        if steps:
            n = self.system.n
            self._y, self._f, self._y_old, self._f_old = ys
            self._t_old, self._h_prev, self._h_abs, self.h = t_old, h_prev, h_abs, h_abs
            self.q, self.v = self._y[:n], self._y[n:]
            self.q_old, self.v_old = self._y_old[:n], self._y_old[n:]
            self._dense = None
        outcome = self._advanced(code, t, t_old, steps)
        why = {ADVANCE_TINY_STEP: _tiny_step(info), ADVANCE_COLLAPSE: self._collapse(info)}
        return k, outcome, why.get(code, "")

    def _dense_impl(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if self._core is None:
            return super()._dense_impl(t)
        if self._dense is None:
            dop853_dense(self._core.data, self._t_old, self._h_prev, self._y_old, self._y,
                         self._f_old, self._f, self._K, self._F, self._work[1])
            self.n_rhs += 3
            self._dense = self._F
        y = np.empty_like(self._y)
        dop853_eval(self._F, self._y_old, (t - self._t_old) / self._h_prev, y)
        n = self.system.n
        return y[:n], y[n:]
