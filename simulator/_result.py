"""The frozen record of one time integration: sampled states, energies, work counters."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from .schema import ENERGY

__all__ = ["SimulationResult", "STATUSES"]

#: ``"finished"``: reached ``t_end_s``; ``"failed"``: stopped early, see ``message``.
STATUSES = ("finished", "failed")


@dataclass(frozen=True)
class SimulationResult:
    """States sampled at the output instants and what it cost to compute them.

    A failed run (divergence, step-size collapse, Newton failure at the
    minimum step, wall-time limit) keeps every output instant it reached
    before the failure; nothing non-finite is ever stored.

    Attributes
    ----------
    status : {"finished", "failed"}
    message : str
        Why the run ended; for a failure, at what simulated time and why.
    integrator : str
        Registry name of the integrator used.
    t_s : ndarray of shape (n_out,)
        Output instants [s], exactly ``t0 + k * output_dt_s`` (plus ``t_end_s``
        as the last instant when the grid does not land on it).
    q, v : ndarray of shape (n_out, n)
        Generalised coordinates and velocities at ``t_s`` (model units: m and
        dimensionless slopes; m/s and 1/s).
    kinetic_J, strain_J, gravity_J : ndarray of shape (n_out,)
        Stored energies [J] from ``system.energy``.
    dissipated_J, external_work_J : ndarray of shape (n_out,)
        Time integrals [J] of ``system.power`` (trapezoidal rule over the
        accepted steps), zero at ``t_s[0]``.
    constraint_violation_m : ndarray of shape (n_out,)
        ``max |Phi(t, q)|`` [m] at each output instant (zeros if the system
        has no algebraic constraints).
    wall_s : float
        Wall time [s] of the integration loop (model assembly excluded).
    steps, rejected_steps, rhs_evals, newton_iterations, jacobian_evals : int
        Accepted steps, rejected step attempts, force (or acceleration)
        evaluations, Newton iterations and Jacobian evaluations.
    """

    status: str
    message: str
    integrator: str
    t_s: np.ndarray
    q: np.ndarray
    v: np.ndarray
    kinetic_J: np.ndarray
    strain_J: np.ndarray
    gravity_J: np.ndarray
    dissipated_J: np.ndarray
    external_work_J: np.ndarray
    constraint_violation_m: np.ndarray
    wall_s: float
    steps: int
    rejected_steps: int
    rhs_evals: int
    newton_iterations: int
    jacobian_evals: int

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")
        for name in ("t_s", "q", "v", "kinetic_J", "strain_J", "gravity_J", "dissipated_J",
                     "external_work_J", "constraint_violation_m"):
            getattr(self, name).setflags(write=False)

    @property
    def success(self) -> bool:
        """True when the run reached its end time."""
        return self.status == "finished"

    @property
    def max_constraint_violation(self) -> float:
        """Largest ``|Phi|`` [m] over the output instants (0.0 without outputs)."""
        c = self.constraint_violation_m
        return float(c.max()) if c.size else 0.0

    @property
    def energy_balance_J(self) -> np.ndarray:
        """``kinetic + strain + gravity + dissipated - external_work`` [J], shape (n_out,).

        Constant for an exact solution; its change measures the integrator's
        energy error (numerical damping or drift).
        """
        return (self.kinetic_J + self.strain_J + self.gravity_J + self.dissipated_J
                - self.external_work_J)

    def energy_drift(self) -> float:
        """Largest change of :attr:`energy_balance_J` relative to the energy scale.

        The scale is the largest stored-energy magnitude
        ``max |kinetic| + |strain| + |gravity|`` over the run (so a system at rest
        in a potential well does not divide by ~0). Returns 0.0 for fewer than
        two output instants and NaN only if the scale is exactly zero.
        """
        if self.t_s.size < 2:
            return 0.0
        bal = self.energy_balance_J
        scale = float(np.max(np.abs(self.kinetic_J) + np.abs(self.strain_J)
                             + np.abs(self.gravity_J)))
        if scale == 0.0:
            return float("nan")
        return float(np.max(np.abs(bal - bal[0])) / scale)

    def energy_frame(self) -> pd.DataFrame:
        """The energy table with the columns of :data:`simulator.schema.ENERGY`."""
        return pd.DataFrame(dict(zip(ENERGY, (self.t_s, self.kinetic_J, self.strain_J,
                                               self.gravity_J, self.dissipated_J,
                                               self.external_work_J))))

    def counters(self) -> dict:
        """Work counters and status as a flat dict (for ``summary.json``)."""
        return {"status": self.status, "message": self.message, "integrator": self.integrator,
                "wall_s": self.wall_s, "steps": self.steps,
                "rejected_steps": self.rejected_steps, "rhs_evals": self.rhs_evals,
                "newton_iterations": self.newton_iterations,
                "jacobian_evals": self.jacobian_evals,
                "max_constraint_violation_m": self.max_constraint_violation,
                "energy_drift": self.energy_drift()}
