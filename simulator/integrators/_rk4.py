"""Classical fixed-step Runge-Kutta (RK4), the seed paper's method."""

from __future__ import annotations

import numpy as np

from filwind import UserError

from ._base import Integrator, compiled_core_of
from ._compiled import rk4_advance, rk4_step

__all__ = ["RK4"]


class RK4(Integrator):
    """Fixed-step classical fourth-order Runge-Kutta on the first-order form.

    The state ``y = (q, v)`` obeys ``y' = (v, a(t, q, v))`` with ``a`` from
    ``system.accelerations`` (Baumgarte-stabilised when the system keeps
    constraints), so the constraints are satisfied only up to the Baumgarte
    drift. Four evaluations per step; the end-of-step acceleration is the next
    step's first stage, so it also feeds the quintic Hermite dense output at
    no extra cost.

    Notes
    -----
    Explicit: stable on the imaginary axis for ``omega_max h <= 2 sqrt(2)``
    (about 2.83), where ``omega_max`` is the highest natural frequency of the
    mesh (axial waves: ``omega_max ~ 9.55 c_a / l_e`` for the ANCF cable, see
    physics notes §5.4); damping moves the limit to the real axis
    (``|lambda| h <= 2.785``). Beyond it the run diverges and the driver stops
    it at the first non-finite state. The last step is shortened to land on
    ``t_bound``.

    With a fully compiled system (``system.compiled_core()``) each step runs as
    one numba call (:func:`~simulator.integrators._compiled.rk4_step`): same
    arithmetic, same evaluation count; :meth:`advance` runs many steps of the
    driver's loop in one call.
    """

    name = "rk4"
    order = 4

    def __init__(self, system, t0, q0, v0, *, t_bound, options) -> None:
        super().__init__(system, t0, q0, v0, t_bound=t_bound, options=options)
        if options.step_s is None:
            raise UserError("rk4 is a fixed-step method and needs a step",
                            field="integrator.step_s", value=None)
        self._t0 = self.t
        self._core = compiled_core_of(system)
        self._work = None if self._core is None else np.empty((6, system.n))
        self.a = self._accelerations(self.t, self.q, self.v)

    def _step_impl(self) -> tuple[bool, str]:
        # step ends on the grid t0 + k h (no round-off accumulation); the last one on t_bound
        t_next = self._t0 + (self.n_steps + 1) * self.h
        if t_next > self.t_bound - 1e-9 * self.h:
            t_next = self.t_bound
        if self._core is not None:
            return self._compiled_step(t_next)
        t, q, v, a1 = self.t, self.q, self.v, self.a
        h = t_next - t
        hh = 0.5 * h
        q2 = q + hh * v
        v2 = v + hh * a1
        a2 = self._accelerations(t + hh, q2, v2)
        q3 = q + hh * v2
        v3 = v + hh * a2
        a3 = self._accelerations(t + hh, q3, v3)
        q4 = q + h * v3
        v4 = v + h * a3
        a4 = self._accelerations(t + h, q4, v4)
        h6 = h / 6.0
        self.q = q + h6 * (v + 2.0 * v2 + 2.0 * v3 + v4)
        self.v = v + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        self.t = t_next
        if not (np.all(np.isfinite(self.q)) and np.all(np.isfinite(self.v))):
            return True, ""  # the driver reports the non-finite state with its time
        self.a = self._accelerations(self.t, self.q, self.v)
        return True, ""

    def can_advance(self) -> bool:
        """True on a fully compiled system (the loop is
        :func:`~simulator.integrators._compiled.rk4_advance`)."""
        return self._core is not None

    def advance(self, t_out, k, q_out, v_out, *, max_steps):
        """:meth:`Integrator.advance` by :func:`~simulator.integrators._compiled.rk4_advance`."""
        st = np.empty((2, 3, self.system.n))
        st[0] = self.q, self.v, self.a
        if self.t_old is not None:
            st[1] = self.q_old, self.v_old, self.a_old
        code, t, t_old, k, steps, evals = rk4_advance(
            self._core.data, self._t0, self.h, self.n_steps, self.t_bound, self.t, st, t_out,
            k, q_out, v_out, max_steps, self._work)
        self.n_rhs += evals
        if steps:
            (self.q, self.v, self.a), (self.q_old, self.v_old, self.a_old) = st
        return k, self._advanced(code, t, t_old, steps), ""

    def _compiled_step(self, t_next: float) -> tuple[bool, str]:
        """The same step by :func:`~simulator.integrators._compiled.rk4_step` on the fused core."""
        n = self.system.n
        q1, v1, a1 = np.empty(n), np.empty(n), np.empty(n)
        self.n_rhs += rk4_step(self._core.data, self.t, t_next - self.t, self.q, self.v, self.a,
                               q1, v1, a1, self._work)
        self.q, self.v, self.a, self.t = q1, v1, a1, t_next
        return True, ""
