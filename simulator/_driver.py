"""The time-integration driver: any integrator, exact output instants, energy bookkeeping."""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from typing import Callable

import numpy as np

from filwind import UserError

from ._result import SimulationResult
from ._system import MechanicalSystem
from .integrators import IntegratorOptions, get_integrator
from .integrators._base import Integrator
from .integrators._compiled import all_finite

__all__ = ["simulate", "output_times"]

Recorder = Callable[[float, np.ndarray, np.ndarray], None]


def output_times(t_end_s: float, output_dt_s: float, *, t_start_s: float = 0.0) -> np.ndarray:
    """Output instants ``t_start + k dt`` up to ``t_end_s``, with ``t_end_s`` always last.

    A grid point closer than ``1e-9 dt`` to ``t_end_s`` is replaced by
    ``t_end_s`` itself, so ``t_end = N dt`` gives exactly ``N + 1`` instants.
    """
    n = int(math.floor((t_end_s - t_start_s) / output_dt_s + 1e-9))
    t = t_start_s + output_dt_s * np.arange(n + 1, dtype=float)
    if t_end_s - t[-1] > 1e-9 * output_dt_s:
        t = np.append(t, t_end_s)
    else:
        t[-1] = t_end_s
    return t


def _positive(value: object, field: str, *, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if not (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0):
        raise UserError("must be a positive finite number", field=field, value=value)


def simulate(system: MechanicalSystem, *, t_end_s: float, output_dt_s: float,
             integrator: str | type[Integrator] = "generalized-alpha",
             step_s: float | None = None, rtol: float | None = None, atol: float | None = None,
             options: IntegratorOptions | None = None, max_wall_s: float | None = None,
             progress: bool = False, recorder: Recorder | None = None,
             energy: bool = True) -> SimulationResult:
    """Integrate `system` from ``t = 0`` to `t_end_s` and sample it at fixed instants.

    Parameters
    ----------
    system : MechanicalSystem
        The assembled model; its ``initial_state()`` is the state at ``t = 0``.
    t_end_s : float
        End time [s].
    output_dt_s : float
        Output interval [s]; states are interpolated at exactly
        ``k * output_dt_s`` (and `t_end_s`) by the integrator's dense output,
        so the samples do not depend on the step.
    integrator : str or Integrator subclass
        A name from :data:`simulator.integrators.INTEGRATORS` (``integrator.name``).
    step_s, rtol, atol : float, optional
        Shorthands that override the same fields of `options` (fixed step or
        first trial step [s]; relative and absolute tolerances).
    options : IntegratorOptions, optional
        All integrator options (spectral radius, Newton, step limits);
        defaults to ``IntegratorOptions()`` (rtol 1e-6, atol 1e-9).
    max_wall_s : float, optional
        Stop with status ``"failed"`` once the integration has used this much
        wall time [s].
    progress : bool
        Show a tqdm bar of simulated time when stderr is a terminal.
    recorder : callable, optional
        ``recorder(t, q, v)`` at each output instant (components record
        contact rows with it).
    energy : bool
        Energy bookkeeping (below). ``False`` skips every ``system.power`` and
        ``system.energy`` call, for timing runs that measure only the
        integration; the energy arrays of the result are then NaN (declared
        "not computed", ``energy_drift()`` is NaN).

    Returns
    -------
    SimulationResult
        Status ``"finished"``, or ``"failed"`` with every output instant
        reached before the first non-finite state (never stored), a
        floating-point exception, a step-size collapse or Newton failure at
        the minimum step, or the wall limit; the message says at what time and
        why.

    Notes
    -----
    Energy bookkeeping: ``system.power`` is evaluated at the end of every
    accepted step and integrated with the trapezoidal rule (and to each output
    instant from the last step start), giving ``dissipated_J`` and
    ``external_work_J``; stored energies come from ``system.energy`` at the
    output instants (missing keys count as 0). The wall time ``wall_s``
    covers the integrator construction and loop, including this bookkeeping,
    not the model assembly.

    Compiled loop: with ``energy=False``, no `recorder`, no kept constraints
    and an integrator whose ``can_advance()`` is True (``rk4`` and ``dop853``
    on a system with a compiled core), the steps, finiteness checks and output
    sampling run inside numba (:meth:`Integrator.advance`) in chunks of steps;
    same steps, states and counters as the step-by-step loop, with the wall
    limit and the progress bar checked between chunks (about every 20 ms).
    Otherwise the loop runs step by step in Python.
    """
    _positive(t_end_s, "simulation.t_end_s")
    _positive(output_dt_s, "simulation.output_dt_s")
    _positive(max_wall_s, "simulation.max_wall_s", allow_none=True)
    cls = get_integrator(integrator)
    opts = options if options is not None else IntegratorOptions()
    overrides = {k: v for k, v in (("step_s", step_s), ("rtol", rtol), ("atol", atol))
                 if v is not None}
    if overrides:
        opts = dataclasses.replace(opts, **overrides)
    t_out = output_times(float(t_end_s), float(output_dt_s))
    q0, v0 = system.initial_state()
    rec = _Recording(system, recorder, energy=bool(energy))

    start = time.perf_counter()
    solver = cls(system, 0.0, q0, v0, t_bound=float(t_end_s), options=opts)
    run = _run_compiled if rec.compiled_loop_fits(solver) else _run_steps
    bar = _progress_bar(progress, float(t_end_s))
    try:
        rec.first(0.0, solver.q, solver.v)
        status, message = run(solver, rec, t_out, bar=bar,
                              deadline=None if max_wall_s is None else (start, max_wall_s))
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - start
    return rec.result(status=status, message=message, integrator=cls.name, solver=solver,
                      wall_s=wall)


def _run_steps(solver: Integrator, rec: "_Recording", t_out: np.ndarray, *, bar,
               deadline: tuple[float, float] | None) -> tuple[str, str]:
    """The loop step by step (any integrator, energy bookkeeping, recorder)."""
    k = 1
    while solver.status == "running":
        try:
            ok, why = solver.step()
            if not ok:
                return "failed", _stopped(solver, why)
            if not all_finite(solver.q, solver.v):
                return "failed", _diverged(solver)
            k = rec.advance(solver, t_out, k)
        except FloatingPointError as err:
            return "failed", (f"diverged: floating-point error ({err}) after "
                              f"t = {solver.t:.6g} s; {_hint(type(solver))}")
        if bar is not None:
            bar.update(solver.t - bar.n)
        if _past(deadline) and solver.status == "running":
            return "failed", _wall_limit(solver, deadline)
    return _finished(solver)


#: wall time [s] a chunk of compiled steps should take (progress bar, wall-limit check)
_CHUNK_S = 0.02


def _run_compiled(solver: Integrator, rec: "_Recording", t_out: np.ndarray, *, bar,
                  deadline: tuple[float, float] | None) -> tuple[str, str]:
    """The loop in chunks of compiled steps (:meth:`Integrator.advance`).

    The same steps and samples as :func:`_run_steps` (energy off, no recorder);
    the chunk doubles from 16 steps while it takes less than ``_CHUNK_S``, so
    the wall limit and the progress bar are checked every ~20 ms.
    """
    n = solver.q.size
    q_out, v_out = np.empty((t_out.size, n)), np.empty((t_out.size, n))
    k, chunk = 1, 16
    while True:
        t0 = time.perf_counter()
        k_new, outcome, why = solver.advance(t_out, k, q_out, v_out, max_steps=chunk)
        if time.perf_counter() - t0 < _CHUNK_S:
            chunk *= 2
        rec.extend(t_out[k:k_new], q_out[k:k_new], v_out[k:k_new])
        k = k_new
        if outcome == "failed":
            return "failed", _stopped(solver, why)
        if outcome == "diverged":
            return "failed", _diverged(solver)
        if bar is not None:
            bar.update(solver.t - bar.n)
        if outcome == "finished":
            return _finished(solver)
        if _past(deadline):
            return "failed", _wall_limit(solver, deadline)


def _past(deadline: tuple[float, float] | None) -> bool:
    return deadline is not None and time.perf_counter() - deadline[0] > deadline[1]


def _finished(solver: Integrator) -> tuple[str, str]:
    return "finished", f"reached t = {solver.t_bound:.6g} s"


def _stopped(solver: Integrator, why: str) -> str:
    return f"{solver.name} stopped at t = {solver.t:.6g} s: {why}"


def _diverged(solver: Integrator) -> str:
    return (f"diverged: non-finite state on the step from t = {solver.t_old:.6g} s "
            f"to {solver.t:.6g} s (h = {solver.t - solver.t_old:.3g} s); {_hint(type(solver))}")


def _wall_limit(solver: Integrator, deadline: tuple[float, float]) -> str:
    return f"wall-time limit of {deadline[1]:.3g} s reached at t = {solver.t:.6g} s"


def _hint(cls: type[Integrator]) -> str:
    if cls.implicit:
        return "reduce the step or the tolerances, or check the model's Jacobians"
    return "the step is probably above the explicit stability limit (reduce it or use generalized-alpha)"


def _progress_bar(progress: bool, total: float):
    if not (progress and sys.stderr.isatty()):
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="s", unit_scale=True, desc="simulated", file=sys.stderr,
                bar_format="{l_bar}{bar}| {n:.4g}/{total:.4g} s [{elapsed}<{remaining}]")


_NO_ENERGY = {"kinetic": math.nan, "strain": math.nan, "gravity": math.nan}


class _Recording:
    """Output rows and the running work integrals of one run."""

    def __init__(self, system: MechanicalSystem, recorder: Recorder | None, *,
                 energy: bool) -> None:
        self.system = system
        self.recorder = recorder
        self.energy = energy
        self.rows: list[tuple] = []
        self.w_diss = 0.0
        self.w_ext = 0.0
        self.p_old = (0.0, 0.0)

    def _power(self, t: float, q: np.ndarray, v: np.ndarray) -> tuple[float, float]:
        if not self.energy:
            return math.nan, math.nan
        p = self.system.power(t, q, v)
        return float(p.get("dissipated", 0.0)), float(p.get("external", 0.0))

    def _row(self, t: float, q: np.ndarray, v: np.ndarray, w_diss: float, w_ext: float) -> tuple:
        e = self.system.energy(t, q, v) if self.energy else _NO_ENERGY
        if self.system.n_constraints:
            viol = float(np.max(np.abs(self.system.constraint(t, q))))
        else:
            viol = 0.0
        row = (t, q, v, float(e.get("kinetic", 0.0)), float(e.get("strain", 0.0)),
               float(e.get("gravity", 0.0)), w_diss, w_ext, viol)
        if self.energy and not all(math.isfinite(x) for x in row[3:]):
            raise FloatingPointError(f"non-finite energy or constraint at t = {t:.6g} s")
        return row

    def compiled_loop_fits(self, solver: Integrator) -> bool:
        """True when the run may use :meth:`Integrator.advance`: a compiled loop, and
        nothing per step or output instant that needs Python (energy, recorder,
        kept constraints)."""
        return (solver.can_advance() and not self.energy and self.recorder is None
                and not self.system.n_constraints)

    def extend(self, t: np.ndarray, q: np.ndarray, v: np.ndarray) -> None:
        """Rows of the compiled loop: states at `t` (energy off, no constraints)."""
        nan = math.nan
        self.rows.extend((float(tk), qk, vk, nan, nan, nan, nan, nan, 0.0)
                         for tk, qk, vk in zip(t, q, v))

    def first(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        self.p_old = self._power(t, q, v)
        w0 = 0.0 if self.energy else math.nan
        self.rows.append(self._row(t, q.copy(), v.copy(), w0, w0))
        if self.recorder is not None:
            self.recorder(t, q, v)

    def advance(self, solver: Integrator, t_out: np.ndarray, k: int) -> int:
        """Add the output instants inside the last step; return the next index.

        Rows are committed only when the whole step is processed, so a failure
        part-way leaves the recording consistent with the previous step.
        """
        t0, t1 = solver.t_old, solver.t
        p1 = self._power(t1, solver.q, solver.v)
        new = []
        while k < t_out.size and t_out[k] <= t1:
            tk = float(t_out[k])
            qk, vk = solver.dense(tk)
            pk = self._power(tk, qk, vk)
            dt = tk - t0
            new.append(self._row(tk, qk, vk,
                                 self.w_diss + 0.5 * dt * (self.p_old[0] + pk[0]),
                                 self.w_ext + 0.5 * dt * (self.p_old[1] + pk[1])))
            k += 1
        h = t1 - t0
        self.w_diss += 0.5 * h * (self.p_old[0] + p1[0])
        self.w_ext += 0.5 * h * (self.p_old[1] + p1[1])
        self.p_old = p1
        self.rows.extend(new)
        if self.recorder is not None:
            for row in new:
                self.recorder(row[0], row[1], row[2])
        return k

    def result(self, *, status: str, message: str, integrator: str, solver: Integrator,
               wall_s: float) -> SimulationResult:
        n = self.system.n
        cols = list(zip(*self.rows)) if self.rows else [[]] * 9
        return SimulationResult(
            status=status, message=message, integrator=integrator,
            t_s=np.asarray(cols[0], dtype=float),
            q=np.asarray(cols[1], dtype=float).reshape(-1, n),
            v=np.asarray(cols[2], dtype=float).reshape(-1, n),
            kinetic_J=np.asarray(cols[3], dtype=float), strain_J=np.asarray(cols[4], dtype=float),
            gravity_J=np.asarray(cols[5], dtype=float),
            dissipated_J=np.asarray(cols[6], dtype=float),
            external_work_J=np.asarray(cols[7], dtype=float),
            constraint_violation_m=np.asarray(cols[8], dtype=float),
            wall_s=float(wall_s), steps=solver.n_steps, rejected_steps=solver.n_rejected,
            rhs_evals=solver.n_rhs, newton_iterations=solver.n_newton,
            jacobian_evals=solver.n_jacobian)
