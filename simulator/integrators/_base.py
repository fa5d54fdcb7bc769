"""Base class and options shared by every time integrator.

The contract follows :class:`scipy.integrate.OdeSolver`:

1. The constructor is ``Integrator(system, t0, q0, v0, *, t_bound, options)``
   with a :class:`~simulator.MechanicalSystem`, the start time [s], consistent
   initial coordinates and velocities of shape ``(n,)``, the end time [s] and
   an :class:`IntegratorOptions`. It may evaluate the system (initial
   accelerations) and counts that work.
2. :meth:`Integrator.step` advances by one *accepted* step (rejected attempts
   happen inside) and returns ``(success, message)``. It never steps past
   ``t_bound``; ``status`` becomes ``"finished"`` on reaching it, ``"failed"``
   when the step cannot be completed (step-size collapse, Newton failure at
   the minimum step, solver-specific failure).
3. After a step, ``t_old, q_old, v_old`` hold the start of that step and
   ``t, q, v`` its end; :meth:`Integrator.dense` interpolates ``(q, v)`` at any
   ``t_old <= t <= t`` for output sampling independent of the step.
4. Subclasses implement ``_step_impl()`` (same return as ``step``) and either
   keep ``a_old`` and ``a`` (true accelerations at both ends of the step, used by
   the default quintic Hermite interpolant) or override ``_dense_impl``.
5. Work counters: ``n_steps`` (accepted), ``n_rejected``, ``n_rhs`` (calls to
   ``system.force`` or ``system.accelerations``), ``n_newton`` (Newton
   iterations), ``n_jacobian`` (calls to ``system.jacobians``).
6. Optional compiled loop: an integrator whose :meth:`Integrator.can_advance`
   is True also offers :meth:`Integrator.advance`, many steps of the driver's
   loop (step, finiteness check, dense output at the output instants) in one
   call, with the same steps, states and counters as ``step`` + ``dense``.

Integrators never raise for numerical trouble; they report it. The driver
(:func:`simulator.simulate`) also checks every accepted state for finiteness.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from filwind import UserError

from .._core_kernels import newton_verdict
from .._system import MechanicalSystem
from ._compiled import ADVANCE_DIVERGED, ADVANCE_FINISHED, ADVANCE_RUNNING, hermite5

__all__ = ["Integrator", "IntegratorOptions", "FixedGrid", "NewtonMonitor", "compiled_core_of",
           "hermite5_numpy"]


@dataclass(frozen=True)
class IntegratorOptions:
    """Options of every integrator; each uses the fields that apply to it.

    Attributes
    ----------
    step_s : float or None
        Fixed-step methods (``rk4``, ``gauss-legendre``; ``generalized-alpha``
        with ``fixed_step=True``): the step [s], required. Adaptive methods: the
        first trial step [s]; ``None`` lets the method choose.
    rtol, atol : float
        Relative and absolute local error tolerances of the adaptive methods,
        applied per coordinate in the weighted RMS norm
        ``sqrt(mean((e / (atol + rtol |q|))^2))``. ``atol`` is in coordinate
        units (m for positions, 1 for slopes). Also sets the Newton tolerance
        of the implicit method.
    max_step_s : float
        Largest step [s] of the adaptive methods.
    min_step_s : float
        Smallest step [s] an adaptive method may take before it reports a
        step-size collapse.
    fixed_step : bool
        ``generalized-alpha`` only: constant step ``step_s``, no error control
        (a Newton failure splits that step into halving substeps, then the
        nominal step resumes).
    spectral_radius : float
        ``generalized-alpha`` only: high-frequency spectral radius
        ``rho_inf`` in [0, 1]; 1 = no numerical dissipation (trapezoidal),
        0 = asymptotic annihilation of the highest modes in one step.
    newton_max_iter : int
        Implicit methods: Newton iterations per step attempt.
    jacobian_reuse : bool
        Implicit methods: modified Newton that keeps the factorised
        iteration matrix over iterations and steps while Newton converges
        fast, re-evaluating the Jacobians only when it does not.
    """

    step_s: float | None = None
    rtol: float = 1e-6
    atol: float = 1e-9
    max_step_s: float = math.inf
    min_step_s: float = 1e-12
    fixed_step: bool = False
    spectral_radius: float = 0.8
    newton_max_iter: int = 8
    jacobian_reuse: bool = True

    def __post_init__(self) -> None:
        def bad(name: str, reason: str) -> UserError:
            return UserError(reason, field=f"integrator.{name}", value=getattr(self, name))

        if self.step_s is not None and not (isinstance(self.step_s, (int, float))
                                            and math.isfinite(self.step_s) and self.step_s > 0):
            raise bad("step_s", "must be a positive finite number of seconds or None")
        if not 0.0 < self.rtol < 1.0:
            raise bad("rtol", "must lie in (0, 1)")
        if not (self.atol > 0.0 and math.isfinite(self.atol)):
            raise bad("atol", "must be positive and finite")
        if not self.max_step_s > 0.0:
            raise bad("max_step_s", "must be positive")
        if not (0.0 < self.min_step_s < self.max_step_s):
            raise bad("min_step_s", "must be positive and below max_step_s")
        if not 0.0 <= self.spectral_radius <= 1.0:
            raise bad("spectral_radius", "must lie in [0, 1]")
        if not (isinstance(self.newton_max_iter, int) and self.newton_max_iter >= 1):
            raise bad("newton_max_iter", "must be an integer >= 1")
        if self.fixed_step and self.step_s is None:
            raise bad("step_s", "is required when integrator.fixed_step is true")


class Integrator:
    """Base of every time integrator (see the module docstring for the rules).

    Parameters
    ----------
    system : MechanicalSystem
        The model; only its protocol methods are used.
    t0 : float
        Start time [s].
    q0, v0 : ndarray of shape (n,)
        Initial coordinates and velocities, consistent with the constraints.
    t_bound : float
        End time [s]; the integrator never steps past it.
    options : IntegratorOptions

    Attributes
    ----------
    t, q, v : float, ndarray (n,), ndarray (n,)
        Current (end of last accepted step) time [s] and state.
    t_old, q_old, v_old : float, ndarray (n,), ndarray (n,)
        Start of the last accepted step (``None`` before the first step).
    h : float
        Step [s] the next attempt will use (last one taken for fixed-step).
    status : {"running", "finished", "failed"}
    n_steps, n_rejected, n_rhs, n_newton, n_jacobian : int
        Work counters (rule 5).
    """

    #: registry name
    name: ClassVar[str] = ""
    #: global order of accuracy in q on smooth problems
    order: ClassVar[int] = 0
    #: True when the step follows an error estimate (rtol/atol)
    adaptive: ClassVar[bool] = False
    #: True when the method uses Jacobians and can step beyond the explicit limit
    implicit: ClassVar[bool] = False

    def __init__(self, system: MechanicalSystem, t0: float, q0: np.ndarray, v0: np.ndarray, *,
                 t_bound: float, options: IntegratorOptions) -> None:
        if not isinstance(options, IntegratorOptions):
            raise TypeError(f"options must be IntegratorOptions, got {type(options).__name__}")
        q0 = np.array(q0, dtype=float)
        v0 = np.array(v0, dtype=float)
        if q0.shape != (system.n,) or v0.shape != (system.n,):
            raise ValueError(f"q0 and v0 must have shape ({system.n},), got {q0.shape}, {v0.shape}")
        if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(v0))):
            raise UserError("initial state is not finite", field="initial_state")
        if not t_bound > t0:
            raise ValueError(f"t_bound must exceed t0, got t0={t0}, t_bound={t_bound}")
        self.system = system
        self.options = options
        self.t = float(t0)
        self.q = q0
        self.v = v0
        self.t_bound = float(t_bound)
        self.t_old: float | None = None
        self.q_old: np.ndarray | None = None
        self.v_old: np.ndarray | None = None
        self.a: np.ndarray | None = None
        self.a_old: np.ndarray | None = None
        self.h = float(options.step_s) if options.step_s is not None else math.nan
        self.status = "running"
        self.n_steps = 0
        self.n_rejected = 0
        self.n_rhs = 0
        self.n_newton = 0
        self.n_jacobian = 0

    # -- public state machine ------------------------------------------------------------
    def step(self) -> tuple[bool, str]:
        """Advance by one accepted step; return ``(success, message)``."""
        if self.status != "running":
            raise RuntimeError(f"{self.name}: step() called on a {self.status} integrator")
        t_prev, q_prev, v_prev, a_prev = self.t, self.q, self.v, self.a
        success, message = self._step_impl()
        if not success:
            self.status = "failed"
            return False, message
        self.t_old, self.q_old, self.v_old, self.a_old = t_prev, q_prev, v_prev, a_prev
        self.n_steps += 1
        if self.t >= self.t_bound:
            self.t = self.t_bound
            self.status = "finished"
        return True, message

    def dense(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(q, v)`` at ``t_old <= t <= t`` from the last step's interpolant."""
        if self.t_old is None:
            raise RuntimeError(f"{self.name}: dense() needs at least one step")
        if t == self.t:
            return self.q.copy(), self.v.copy()
        if t == self.t_old:
            return self.q_old.copy(), self.v_old.copy()
        span = self.t - self.t_old
        if not (self.t_old - 1e-12 * span <= t <= self.t + 1e-12 * span):
            raise ValueError(f"t={t} outside the last step [{self.t_old}, {self.t}]")
        return self._dense_impl(t)

    def can_advance(self) -> bool:
        """True when :meth:`advance` is available (a compiled loop; False here)."""
        return False

    def advance(self, t_out: np.ndarray, k: int, q_out: np.ndarray, v_out: np.ndarray, *,
                max_steps: int) -> tuple[int, str, str]:
        """Up to `max_steps` accepted steps with the driver's checks and output sampling.

        Each step is the one :meth:`step` would take; an accepted state that is
        not finite ends the call (outcome ``"diverged"``, ``t_old``/``t`` that
        step); otherwise the states at the output instants ``t_out[k] <= t``
        (:meth:`dense`) go into rows ``k...`` of `q_out`, `v_out` (``(n_out,
        n)``). Only where :meth:`can_advance` is True.

        Returns
        -------
        k : int
            The next output instant not yet written.
        outcome : {"running", "finished", "diverged", "failed"}
            ``"running"``: `max_steps` taken; ``"failed"``: as :meth:`step`
            failing (``status`` becomes ``"failed"``).
        why : str
            The failure's message (empty otherwise).
        """
        raise NotImplementedError(f"{self.name} has no compiled loop")

    # -- for subclasses ----------------------------------------------------------------
    def _advanced(self, code: int, t: float, t_old: float, steps: int) -> str:
        """Counters, times and status after an ``*_advance`` kernel; the outcome."""
        self.n_steps += steps
        if steps:
            self.t_old, self.t = t_old, t
        if code == ADVANCE_FINISHED:
            self.status = "finished"
            return "finished"
        if code == ADVANCE_RUNNING:
            return "running"
        if code == ADVANCE_DIVERGED:
            return "diverged"
        self.status = "failed"
        return "failed"

    def _step_impl(self) -> tuple[bool, str]:
        raise NotImplementedError

    def _dense_impl(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Quintic Hermite in q through ``(q, v, a)`` at both ends; its derivative for v.

        Interpolation error ``O(h^6)`` in q and ``O(h^5)`` in v, below the
        local error of every method here. Compiled
        (:func:`~simulator.integrators._compiled.hermite5`; NumPy twin
        :func:`hermite5_numpy`).
        """
        q, v = np.empty_like(self.q), np.empty_like(self.q)
        hermite5(self.q_old, self.v_old, self.a_old, self.q, self.v, self.a, self.t - self.t_old,
                 (t - self.t_old) / (self.t - self.t_old), q, v)
        return q, v

    def _accelerations(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``system.accelerations`` with the evaluation counted."""
        self.n_rhs += 1
        return self.system.accelerations(t, q, v)


def _hermite5_weights(s: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Quintic Hermite basis (value, first, second derivative at each end) and its
    s-derivative at ``s`` in [0, 1], in the order ``(q0, v0, a0, q1, v1, a1)``."""
    s2, s3 = s * s, s * s * s
    h = (1 - 10 * s3 + 15 * s3 * s - 6 * s3 * s2, s - 6 * s3 + 8 * s3 * s - 3 * s3 * s2,
         0.5 * s2 - 1.5 * s3 + 1.5 * s3 * s - 0.5 * s3 * s2, 10 * s3 - 15 * s3 * s + 6 * s3 * s2,
         -4 * s3 + 7 * s3 * s - 3 * s3 * s2, 0.5 * s3 - s3 * s + 0.5 * s3 * s2)
    d = (-30 * s2 + 60 * s3 - 30 * s3 * s, 1 - 18 * s2 + 32 * s3 - 15 * s3 * s,
         s - 4.5 * s2 + 6 * s3 - 2.5 * s3 * s, 30 * s2 - 60 * s3 + 30 * s3 * s,
         -12 * s2 + 28 * s3 - 15 * s3 * s, 1.5 * s2 - 4 * s3 + 2.5 * s3 * s)
    return h, d


def hermite5_numpy(q0, v0, a0, q1, v1, a1, h: float, s: float) -> tuple[np.ndarray, np.ndarray]:
    """NumPy twin of :func:`~simulator.integrators._compiled.hermite5`: ``(q, v)`` at
    fraction `s` of a step of length `h` [s] from the end states."""
    w, d = _hermite5_weights(s)
    q = w[0] * q0 + h * w[1] * v0 + h * h * w[2] * a0 + w[3] * q1 + h * w[4] * v1 + h * h * w[5] * a1
    v = (d[0] * q0 + h * d[1] * v0 + h * h * d[2] * a0 + d[3] * q1 + h * d[4] * v1
         + h * h * d[5] * a1) / h
    return q, v


def compiled_core_of(system: MechanicalSystem):
    """The system's :class:`~simulator._core_kernels.CompiledCore`, or None.

    Optional extension of the :class:`~simulator.MechanicalSystem` protocol: a
    system may offer ``compiled_core()``; integrators with compiled kernels use it
    and fall back to the protocol methods otherwise.
    """
    getter = getattr(system, "compiled_core", None)
    return getter() if callable(getter) else None


class FixedGrid:
    """Steps of a fixed-step implicit method: the grid ``t0 + k h``, with recovery.

    A Newton failure at a grid step splits what is left of it into twice as
    many equal substeps (as Exudyn's ``adaptiveStep`` does for its fixed-step
    solvers); once the grid point is reached the nominal step resumes. Grid
    points are computed from ``t0`` and ``k`` (no round-off accumulation); the
    last one is ``t_bound``.
    """

    def __init__(self, t0: float, h: float, t_bound: float, *, min_step_s: float) -> None:
        self.t0, self.h, self.t_bound, self.min_step_s = t0, h, t_bound, min_step_s
        self.k = 0          # grid points reached
        self.parts = 1      # substeps left to the next grid point

    def _grid(self) -> float:
        g = self.t0 + (self.k + 1) * self.h
        return self.t_bound if g > self.t_bound - 1e-9 * self.h else g

    def target(self, t: float) -> float:
        """End of the next (sub)step from the current time `t`."""
        g = self._grid()
        return g if self.parts == 1 else t + (g - t) / self.parts

    def accepted(self, t1: float) -> None:
        if t1 >= self._grid():
            self.k, self.parts = self.k + 1, 1
        else:
            self.parts -= 1

    def split(self, t: float) -> bool:
        """Halve the substeps after a failure; False once they would fall below the minimum."""
        self.parts *= 2
        return (self._grid() - t) / self.parts >= self.min_step_s


class NewtonMonitor:
    """Convergence test of a simplified (modified) Newton iteration.

    The Hairer--Wanner test of RADAU5: with the contraction rate
    ``rate = |dx_k| / |dx_{k-1}|`` the remaining error is estimated as
    ``rate / (1 - rate) |dx_k|``; the iteration has converged when that is
    below ``tol`` and is abandoned (the caller shrinks the step) when the
    rate is >= 1 or the prediction after the remaining iterations still
    exceeds ``tol``. The last measured rate is remembered across steps, so a
    first increment far below ``tol`` may be accepted without a second
    iteration, for at most ``reuse`` steps before the rate is measured again.
    Call :meth:`forget` whenever the iteration matrix is refactorised.
    """

    CONVERGED, CONTINUE, DIVERGED = 1, 0, -1

    def __init__(self, *, max_iter: int, reuse: int = 10) -> None:
        self.max_iter = max_iter
        self.reuse = reuse
        #: ``[rate, steps since it was measured, previous |dq|]`` (NaN: none), shared
        #: with the compiled Newton loops
        self.state = np.array([math.nan, 0.0, math.nan])

    @property
    def rate(self) -> float | None:
        """Last measured contraction rate (None if none is remembered)."""
        return None if math.isnan(self.state[0]) else float(self.state[0])

    def forget(self) -> None:
        """Drop the remembered rate (new iteration matrix)."""
        self.state[0] = math.nan

    def start(self) -> None:
        """Begin the iteration of a new step."""
        self.state[2] = math.nan

    def verdict(self, k: int, dq: float, tol: float) -> int:
        """Classify iteration ``k`` (0-based) with weighted increment norm ``dq``."""
        return int(newton_verdict(self.state, k, float(dq), float(tol), self.max_iter, self.reuse))
