"""The contract between the filament model and the time integrators.

The model (``simulator._model``) assembles a :class:`MechanicalSystem`; the
integrators (``simulator.integrators``) only ever see this interface, so a
new element, body or contact law needs no integrator change and a new
integrator needs no model change.

Equations of motion (free coordinates ``q`` of length ``n`` after exact
elimination of fixed and prescribed coordinates; ``m`` remaining holonomic
constraints ``Phi(t, q) = 0`` with multipliers ``lam``)::

    M qdd + Phi_q^T lam = Q(t, q, qd)
    Phi(t, q) = 0

``M`` is constant (ANCF consistent mass; ALE convective and gyroscopic terms
are part of ``Q``). Explicit integrators use the Baumgarte-stabilised
acceleration-level form ``Phi_q qdd = gamma - 2 alpha Phid - beta^2 Phi``
through :meth:`MechanicalSystem.accelerations`; implicit integrators may use
``force``, ``jacobians`` and the constraint functions directly.

Optional extension: a system may also offer ``compiled_core()`` returning a
:class:`simulator._core_kernels.CompiledCore` (or None). Integrators with
compiled kernels then run their loops on it without calling back into Python,
with the same arithmetic and counters; every system without it (or returning
None) gets the protocol path above.
"""

from __future__ import annotations

from typing import Mapping, Protocol, runtime_checkable

import numpy as np
import scipy.sparse as sp

__all__ = ["MechanicalSystem", "ForceComponent"]


@runtime_checkable
class MechanicalSystem(Protocol):
    """What an integrator may ask of a model. Arrays are float64, shape ``(n,)``.

    Attributes
    ----------
    n : int
        Number of free generalised coordinates.
    n_constraints : int
        Number ``m`` of constraints kept as algebraic equations (0 if all were
        eliminated).
    mass : scipy.sparse.csc_matrix of shape (n, n)
        Constant, symmetric positive definite mass matrix [kg, kg m, kg m^2].
    baumgarte : tuple of float
        ``(alpha, beta)`` [1/s] of ``Phidd + 2 alpha Phid + beta^2 Phi = 0``.
    """

    n: int
    n_constraints: int
    mass: sp.csc_matrix
    baumgarte: tuple[float, float]

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(q0, v0)`` at the start time, consistent with the constraints."""

    def force(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Generalised force ``Q`` [N, N m]: elastic, damping, gravity, loads, ALE, contact."""

    def jacobians(self, t: float, q: np.ndarray, v: np.ndarray) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        """``(dQ/dq, dQ/dv)``, sparse ``(n, n)``; analytic where the model has it."""

    def accelerations(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``qdd`` from the Baumgarte-stabilised KKT system (or ``M^-1 Q`` if m = 0)."""

    def constraint(self, t: float, q: np.ndarray) -> np.ndarray:
        """``Phi(t, q)``, shape ``(m,)`` [m]."""

    def constraint_jacobian(self, t: float, q: np.ndarray) -> sp.csc_matrix:
        """``Phi_q``, sparse ``(m, n)``."""

    def constraint_velocity(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``Phid = Phi_q v + Phi_t``, shape ``(m,)``."""

    def constraint_gamma(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``gamma`` with ``Phidd = Phi_q qdd - gamma``, shape ``(m,)``."""

    def power(self, t: float, q: np.ndarray, v: np.ndarray) -> Mapping[str, float]:
        """Instantaneous power [W]: ``{"dissipated": >= 0, "external": ...}``.

        The driver integrates these over accepted steps (trapezoidal rule) to
        close the energy balance ``kinetic + strain + gravity + dissipated -
        external_work = const``.
        """

    def energy(self, t: float, q: np.ndarray, v: np.ndarray) -> Mapping[str, float]:
        """Stored energies [J]: ``{"kinetic", "strain", "gravity"}``."""


class ForceComponent:
    """Base for optional force contributors (loads, contact, bodies).

    A scene assembles only the components it declares, so an absent body costs
    nothing. Subclasses override what they need:

    - :meth:`bind` once, at assembly, with the model (mesh, element length,
      index maps);
    - :meth:`add_force` adds into ``Q`` (full coordinate vector, before
      elimination) and must not allocate large temporaries per call;
    - :meth:`add_jacobians` adds ``dQ/dq`` and ``dQ/dv`` contributions into
      the given sparse-triplet accumulator and returns ``True``, or returns
      ``False`` to let the model difference this component numerically;
    - :meth:`power` returns ``{"dissipated": W, "external": W}``;
    - :meth:`record` returns rows for the component's output table at an
      output instant (empty for components that record nothing).
    """

    name: str = "component"

    def bind(self, model: object) -> None:
        self.model = model

    def add_force(self, t: float, q: np.ndarray, v: np.ndarray, Q: np.ndarray) -> None:
        raise NotImplementedError

    def add_jacobians(self, t: float, q: np.ndarray, v: np.ndarray, acc: object) -> bool:
        return False

    def power(self, t: float, q: np.ndarray, v: np.ndarray) -> Mapping[str, float]:
        return {}

    def record(self, t: float, q: np.ndarray, v: np.ndarray) -> list[dict]:
        return []
