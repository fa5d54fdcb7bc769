"""Built-in loads and kinematic conditions of the filament model.

- :class:`Gravity`: uniform field ``g`` [m/s^2]; consistent nodal load
  ``Q_g = rhoA int S^T g dx`` and potential ``-Q_g . e`` (exact for the
  Hermite interpolation).
- :class:`EndTension`: process tension [N] applied at one node, either in a
  fixed direction (dead load, conservative) or along the filament tangent at
  that node (follower load, non-conservative); a :class:`ForceComponent`.
- :class:`Restraint`: coordinates of one node held at their initial values.
- :class:`HarmonicMotion`: coordinates of one node moving as
  ``x0 + amplitude sin(2 pi f t + phase)`` per axis (the paper's Node 1,
  a guide moving harmonically in X and Z).
- :class:`TransportSpeed`: axial line speed ``v(t)`` with an optional smooth
  start-up ramp ``v(t) = v_end (1 - cos(pi t / t_ramp)) / 2`` for
  ``t < t_ramp`` (continuous acceleration, so no force jump at the ramp end).

Restraints and prescribed motions are *kinematic*: the model eliminates
those coordinates exactly or keeps them as Baumgarte-stabilised coordinate
constraints (``FilamentModel(constraint_method=...)``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ._system import ForceComponent

__all__ = ["COORDINATE_NAMES", "Gravity", "EndTension", "Restraint", "HarmonicMotion",
           "TransportSpeed"]

#: names of the six nodal coordinates, in storage order
COORDINATE_NAMES = ("x", "y", "z", "rx_x", "rx_y", "rx_z")


@dataclass(frozen=True)
class TransportSpeed:
    """Axial transport speed ``v(t)`` [m/s] of the material through the fixed mesh.

    Parameters
    ----------
    speed_m_s : float
        Line speed after the ramp [m/s], measured as reference (unstretched)
        arc length per second.
    ramp_s : float
        Duration of the cosine start-up ramp from 0 [s]; 0 means constant speed.
    """

    speed_m_s: float = 0.0
    ramp_s: float = 0.0

    def __call__(self, t: float) -> tuple[float, float]:
        """``(v, dv/dt)`` at time `t` [m/s, m/s^2]."""
        v = self.speed_m_s
        if self.ramp_s <= 0.0 or t >= self.ramp_s:
            return v, 0.0
        if t <= 0.0:
            return 0.0, 0.0
        w = np.pi / self.ramp_s
        return 0.5 * v * (1.0 - np.cos(w * t)), 0.5 * v * w * np.sin(w * t)

    @property
    def maximum_m_s(self) -> float:
        return abs(self.speed_m_s)


@dataclass(frozen=True)
class Gravity:
    """Uniform gravitational acceleration ``g`` (3,) [m/s^2]."""

    acceleration_m_s2: tuple[float, float, float] = (0.0, 0.0, -9.81)

    def nodal_load(self, n_nodes: int, length: float, rho_a: float) -> np.ndarray:
        """Consistent load vector over the full coordinates, shape ``(6 n_nodes,)`` [N, N m]."""
        g = np.asarray(self.acceleration_m_s2, dtype=float)
        per_el = rho_a * length * np.concatenate([0.5 * g, length / 12 * g, 0.5 * g, -length / 12 * g])
        out = np.zeros((n_nodes, 6))
        out[:-1] += per_el[:6]
        out[1:] += per_el[6:]
        return out.ravel()


class EndTension(ForceComponent):
    """Process tension at one node.

    Parameters
    ----------
    node : int
        0-based node index.
    force_N : float
        Magnitude [N].
    direction : (3,) array or None
        Unit direction of a dead load; ``None`` applies the force along the
        current unit tangent ``r'/|r'|`` at the node (follower load; pass
        ``sign=-1`` to pull backwards at the first node).
    sign : float
        +1 or -1, multiplies the tangent for a follower load.
    """

    name = "tension"

    def __init__(self, node: int, force_N: float, *, direction=None, sign: float = 1.0) -> None:
        self.node = int(node)
        self.force_N = float(force_N)
        self.direction = None if direction is None else np.asarray(direction, float) / np.linalg.norm(direction)
        self.sign = float(sign)

    def bind(self, model) -> None:
        super().bind(model)
        self.idx = model.node_coordinates(self.node)

    def _vector(self, x: np.ndarray) -> np.ndarray:
        if self.direction is not None:
            return self.force_N * self.direction
        s = x[self.idx[3:]]
        return self.sign * self.force_N * s / np.linalg.norm(s)

    def add_force(self, t, q, v, Q) -> None:
        Q[self.idx[:3]] += self._vector(q)

    def add_jacobians(self, t, q, v, acc) -> bool:
        if self.direction is None:
            s = q[self.idx[3:]]
            ns = np.linalg.norm(s)
            tan = s / ns
            blk = self.sign * self.force_N * (np.eye(3) - np.outer(tan, tan)) / ns
            rows = np.repeat(self.idx[:3], 3)
            cols = np.tile(self.idx[3:], 3)
            acc.add_q(rows, cols, blk.ravel())
        return True

    def power(self, t, q, v) -> Mapping[str, float]:
        return {"external": float(self._vector(q) @ v[self.idx[:3]])}


@dataclass(frozen=True)
class Restraint:
    """Coordinates of node `node` (0-based) held at their initial values.

    ``coords`` are indices 0..5 into :data:`COORDINATE_NAMES`.
    """

    node: int
    coords: tuple[int, ...] = (0, 1, 2)

    def indices(self) -> np.ndarray:
        return 6 * self.node + np.asarray(self.coords, dtype=int)


@dataclass(frozen=True)
class HarmonicMotion:
    """Prescribed harmonic motion of coordinates of node `node` (0-based).

    ``x_j(t) = x_j(0) + amplitude_j (sin(2 pi f_j t + phase_j) - sin(phase_j))``
    so that the motion starts from the initial configuration.

    Attributes
    ----------
    node : int
    coords : tuple of int
        Coordinate indices 0..5.
    amplitude_m, frequency_hz, phase_rad : tuple of float
        One value per coordinate [m, Hz, rad].
    """

    node: int
    coords: tuple[int, ...]
    amplitude_m: tuple[float, ...]
    frequency_hz: tuple[float, ...]
    phase_rad: tuple[float, ...]

    def indices(self) -> np.ndarray:
        return 6 * self.node + np.asarray(self.coords, dtype=int)
