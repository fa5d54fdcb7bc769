"""Assembly of the ANCF filament into a :class:`~simulator._system.MechanicalSystem`.

Equations of motion
-------------------
Full coordinates ``x`` (6 per node: ``r, r'``; node ``k`` owns
``x[6k:6k+6]``), uniform mesh of ``n_e`` elements of reference length ``l``
on the fixed (Eulerian) span. With axial transport speed ``v(t)`` the
material acceleration of a point at mesh station ``s`` is
``S xdd + 2 v S' xd + vdot S' x + v^2 S'' x``; d'Alembert's principle gives::

    M xdd = Q_int(x, xd; v) + Q_g + Q_loads - (2 v G1 xd + vdot G1 x + v^2 G2 x)

with ``M = rhoA int S^T S``, ``G1 = rhoA int S^T S'``, ``G2 = rhoA int S^T S''``
(Pechstein & Gerstmayr 2013; Wickert & Mote 1990 for the linear string).
``2 v G1 xd`` holds the gyroscopic (Coriolis) part (``G1`` is not symmetric:
``dQ/dxd`` is non-symmetric), ``v^2 G2 x`` the centripetal/convective part,
``vdot G1 x`` the start-up (ramp) part. ``v = 0`` gives the Lagrangian cable.
Assumptions: uniform mesh; ``v`` is reference (unstretched) arc length per
second, equal on the whole span (inextensible transport kinematics); mass per
reference length constant; Kelvin--Voigt rates are material rates (see
``simulator._element``); the ALE kinetic energy is that of the material inside
the span, and the energy balance of an open (v != 0) span also has inflow /
outflow fluxes that are not booked (the balance closes for v = 0).

Kinematic conditions (restraints, prescribed motion) act on coordinates.
``constraint_method="eliminate"`` removes them exactly: with free set ``f``
and prescribed set ``p``, ``M_ff qdd = Q_f - M_fp xdd_p(t)``; ``"baumgarte"``
keeps all coordinates and adds ``Phi = x_p - x_p(t) = 0`` stabilised as
``Phidd + 2 alpha Phid + beta^2 Phi = 0``. ``Phi_q`` is constant, so both the
mass matrix and the KKT matrix are factorised once.

Model API for force components (winder engineer)
------------------------------------------------
A :class:`~simulator._system.ForceComponent` receives the model in
``bind(model)``; its ``add_force(t, x, xd, Q)``, ``add_jacobians(t, x, xd,
acc)``, ``power`` and ``record`` always get the *full* coordinate vectors
``x``, ``xd`` (length ``6 n_nodes``), whatever the elimination. The model
offers:

- ``n_nodes``, ``n_elements``, ``element_length_m``, ``length_m`` (reference),
  ``radius_m``, ``rho_a_kg_m``, ``ea_N``, ``ei_N_m2``;
- ``node_coordinates(node) -> (6,) int`` (0-based node), ``element_coordinates``
  ``(n_e, 12) int`` index maps into ``x``;
- ``shape_functions(xi) -> (4, k, 4)``: Hermite functions and x-derivatives;
- ``evaluate(element, xi, x, xd=None, t=None) -> PointKinematics``: position,
  slope, material velocity (``S xd + v S' x``), shape rows and dof indices at
  stations ``(element[k], xi[k])``; ``locate(s_m) -> (element, xi)``;
- ``add_point_forces(Q, element, xi, force)``: consistent nodal load of point
  forces ``(k, 3)`` [N];
- ``transport(t) -> (v, dv/dt)`` [m/s, m/s^2];
- ``positions(x) -> (n_nodes, 3)``, ``slopes(x)``.

``acc`` in ``add_jacobians`` is a :class:`TripletAccumulator`:
``acc.add_q(rows, cols, values)`` adds ``dQ/dx`` entries and ``acc.add_v``
``dQ/dxd`` entries (full indices). A component whose ``add_jacobians``
returns ``False`` is differenced numerically (central, full coordinates).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ._core_kernels import (CompiledCore, accelerations, build_core, full_force, jacobian_blocks,
                            mass_solve, reduce_full, reduced_force)
from ._element import (axial_force_at, element_matrices, internal_forces, make_basis,
                       shape_functions)
from ._loads import EndTension, Gravity, HarmonicMotion, Restraint, TransportSpeed
from ._system import ForceComponent

__all__ = ["FilamentModel", "PointKinematics", "TripletAccumulator", "StaticResult", "solve_static",
           "CONSTRAINT_METHODS"]

CONSTRAINT_METHODS = ("eliminate", "baumgarte")


@dataclass(frozen=True)
class PointKinematics:
    """Kinematics at ``k`` material stations.

    Attributes
    ----------
    position, slope : ndarray of shape (k, 3)
        ``r`` [m] and ``r'`` [-].
    velocity : ndarray of shape (k, 3) or None
        Material velocity ``S xd + v S' x`` [m/s] (None if ``xd`` not given).
    shape : ndarray of shape (k, 4)
        Hermite weights: ``r = sum_j shape[:, j] x[dofs[:, 3j:3j+3]]``.
    dofs : ndarray of shape (k, 12)
        Indices of the element coordinates in the full vector.
    """

    position: np.ndarray
    slope: np.ndarray
    velocity: np.ndarray | None
    shape: np.ndarray
    dofs: np.ndarray


class TripletAccumulator:
    """Collects sparse ``(row, col, value)`` Jacobian entries in full coordinates."""

    def __init__(self) -> None:
        self.q: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.v: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def add_q(self, rows, cols, values) -> None:
        """Add ``dQ/dx`` entries (duplicates are summed)."""
        self.q.append((np.asarray(rows, int).ravel(), np.asarray(cols, int).ravel(),
                       np.asarray(values, float).ravel()))

    def add_v(self, rows, cols, values) -> None:
        """Add ``dQ/dxd`` entries (duplicates are summed)."""
        self.v.append((np.asarray(rows, int).ravel(), np.asarray(cols, int).ravel(),
                       np.asarray(values, float).ravel()))


class _Pattern:
    """Fixed CSC sparsity of the element blocks restricted to the kept coordinates."""

    def __init__(self, rows: np.ndarray, cols: np.ndarray, reduced: np.ndarray, n: int) -> None:
        rr, cc = reduced[rows], reduced[cols]
        self.keep = (rr >= 0) & (cc >= 0)
        rr, cc = rr[self.keep], cc[self.keep]
        uniq, self.inverse = np.unique(cc * n + rr, return_inverse=True)
        self.indices = (uniq % n).astype(np.int32)
        self.indptr = np.searchsorted(uniq // n, np.arange(n + 1)).astype(np.int32)
        self.n = n
        self.nnz = len(uniq)

    def matrix(self, values: np.ndarray) -> sp.csc_matrix:
        data = np.bincount(self.inverse, weights=values.ravel()[self.keep], minlength=self.nnz)
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))


class FilamentModel:
    """ANCF filament (optionally axially moving) with loads, restraints and components.

    Parameters
    ----------
    positions, slopes : ndarray of shape (n_nodes, 3)
        Initial nodal positions [m] and slopes ``dr/dx`` [-] (``|r'| != 1`` is
        a pre-stretch).
    element_length_m : float
        Reference (unstretched) element length ``l`` [m]; uniform mesh.
    rho_a_kg_m : float
        Mass per unit reference length [kg/m].
    ea_N, ei_N_m2 : float
        Axial [N] and bending [N m^2] stiffness.
    axial_damping_N_s, bending_damping_N_m2_s : float
        Kelvin--Voigt coefficients on the axial strain rate [N s] and the
        curvature rate [N m^2 s].
    radius_m : float
        Material radius (for contact components) [m].
    gravity : Gravity or None
    transport : TransportSpeed
    restraints : sequence of Restraint
    motions : sequence of HarmonicMotion
    components : sequence of ForceComponent
        Optional force contributors (end tension, contact, bodies); bound here.
    constraint_method : {"eliminate", "baumgarte"}
    baumgarte : (float, float)
        ``(alpha, beta)`` [1/s].
    """

    def __init__(self, positions: np.ndarray, slopes: np.ndarray, *, element_length_m: float,
                 rho_a_kg_m: float, ea_N: float, ei_N_m2: float, axial_damping_N_s: float = 0.0,
                 bending_damping_N_m2_s: float = 0.0, radius_m: float = 0.0,
                 gravity: Gravity | None = None, transport: TransportSpeed = TransportSpeed(),
                 restraints: Sequence[Restraint] = (), motions: Sequence[HarmonicMotion] = (),
                 components: Sequence[ForceComponent] = (), constraint_method: str = "eliminate",
                 baumgarte: tuple[float, float] = (0.0, 0.0)) -> None:
        positions = np.asarray(positions, float)
        slopes = np.asarray(slopes, float)
        if positions.ndim != 2 or positions.shape[1] != 3 or positions.shape != slopes.shape:
            raise ValueError(f"`positions` and `slopes` must both be (n_nodes, 3), got "
                             f"{positions.shape} and {slopes.shape}")
        if len(positions) < 2:
            raise ValueError(f"need at least 2 nodes, got {len(positions)}")
        if constraint_method not in CONSTRAINT_METHODS:
            raise ValueError(f"`constraint_method` must be one of {CONSTRAINT_METHODS}, got {constraint_method!r}")
        self.n_nodes = len(positions)
        self.n_elements = self.n_nodes - 1
        self.element_length_m = float(element_length_m)
        self.length_m = self.n_elements * self.element_length_m
        self.rho_a_kg_m = float(rho_a_kg_m)
        self.ea_N, self.ei_N_m2 = float(ea_N), float(ei_N_m2)
        self.axial_damping_N_s = float(axial_damping_N_s)
        self.bending_damping_N_m2_s = float(bending_damping_N_m2_s)
        self.radius_m = float(radius_m)
        self.transport = transport
        self.constraint_method = constraint_method
        self.baumgarte = (float(baumgarte[0]), float(baumgarte[1]))
        self.x0 = np.concatenate([positions, slopes], axis=1).ravel()
        self.n_full = self.x0.size
        self._basis = make_basis(self.element_length_m)
        self.element_coordinates = 6 * np.arange(self.n_elements)[:, None] + np.arange(12)

        self.restraints = tuple(restraints)
        self.motions = tuple(motions)
        kin = [spec.indices() for spec in self.restraints + self.motions]
        self.kinematic = np.concatenate(kin) if kin else np.zeros(0, int)
        if len(np.unique(self.kinematic)) != len(self.kinematic):
            raise ValueError("a coordinate is restrained or prescribed twice")
        if np.any((self.kinematic < 0) | (self.kinematic >= self.n_full)):
            raise ValueError("restraint or prescribed motion refers to a node outside the mesh")
        mask = np.ones(self.n_full, bool)
        mask[self.kinematic] = False
        self.free = np.flatnonzero(mask)
        self._moving = bool(self.motions)
        zeros = [np.zeros(len(r.coords)) for r in self.restraints]
        self._kin_base = self.x0[self.kinematic].copy()
        self._kin_harmonic = tuple(
            np.concatenate(zeros + [np.asarray(getattr(m, name), float) for m in self.motions])
            if len(self.kinematic) else np.zeros(0)
            for name in ("amplitude_m", "frequency_hz", "phase_rad"))
        self._kin_harmonic = (self._kin_harmonic[0], 2 * np.pi * self._kin_harmonic[1], self._kin_harmonic[2])
        self._kin_sin0 = np.sin(self._kin_harmonic[2])
        self._kin_cache: tuple = (None, None)   # last (t, motion): several calls per evaluation

        # constant matrices
        me, g1e, g2e, p11e = element_matrices(self.element_length_m, self.rho_a_kg_m)
        self._g1e, self._g2e = g1e, g2e
        rows = np.broadcast_to(self.element_coordinates[:, :, None], (self.n_elements, 12, 12)).ravel()
        cols = np.broadcast_to(self.element_coordinates[:, None, :], (self.n_elements, 12, 12)).ravel()

        def assemble(block: np.ndarray) -> sp.csc_matrix:
            vals = np.broadcast_to(block, (self.n_elements, 12, 12)).ravel()
            return sp.csc_matrix((vals, (rows, cols)), shape=(self.n_full, self.n_full))

        self.mass_full = assemble(me)
        self._g1, self._p11 = assemble(g1e), assemble(p11e)
        self.gravity = gravity
        self._qg = (gravity.nodal_load(self.n_nodes, self.element_length_m, self.rho_a_kg_m)
                    if gravity is not None else np.zeros(self.n_full))

        if constraint_method == "eliminate":
            keep = self.free
            self.n, self.n_constraints = len(self.free), 0
        else:
            keep = np.arange(self.n_full)
            self.n, self.n_constraints = self.n_full, len(self.kinematic)
        reduced = -np.ones(self.n_full, int)
        reduced[keep] = np.arange(len(keep))
        self._keep = keep
        self._pattern = _Pattern(rows, cols, reduced, self.n)
        self.mass = self.mass_full[keep][:, keep].tocsc()
        self._m_fk = self.mass_full[self.free][:, self.kinematic].toarray()
        self._phi_q = sp.csc_matrix((np.ones(len(self.kinematic)), (np.arange(len(self.kinematic)),
                                                                    self.kinematic)),
                                    shape=(len(self.kinematic), self.n_full))
        if self.n_constraints:
            kkt = sp.bmat([[self.mass, self._phi_q.T], [self._phi_q, None]], format="csc")
            self._solver = spla.splu(kkt)
        else:
            self._solver = spla.splu(self.mass)
        self._me = me
        self.components: tuple[ForceComponent, ...] = ()
        self.add_components(components)

    def add_components(self, components: Sequence[ForceComponent]) -> None:
        """Bind and append force components (done once, at assembly)."""
        for comp in components:
            if not isinstance(comp, ForceComponent):
                raise TypeError(f"components must be ForceComponent instances, got {type(comp).__name__}")
            comp.bind(self)
        self.components = self.components + tuple(components)
        self._build_core()

    def _build_core(self) -> None:
        """The fused compiled core (``constraint_method="eliminate"`` only; else None).

        End tensions (:class:`EndTension` itself, not subclasses) are fused: dead loads
        into the constant load, follower loads as compiled terms; every other component
        stays in :attr:`_python_components` and adds through the Python contract.
        """
        fused = [c for c in self.components if type(c) is EndTension]
        self._python_components = tuple(c for c in self.components if type(c) is not EndTension)
        self._core_blocks = None
        if self.n_constraints:
            self._core = None
            return
        qc = self._qg.copy()
        fol_idx, fol_f = [], []
        for comp in fused:
            if comp.direction is not None:
                qc[comp.idx[:3]] += comp.force_N * comp.direction
            else:
                fol_idx.append(comp.idx[3])
                fol_f.append(comp.sign * comp.force_N)
        amp, omega, phase = self._kin_harmonic
        fp = [self.ea_N, self.ei_N_m2, self.axial_damping_N_s, self.bending_damping_N_m2_s,
              self.transport.speed_m_s, self.transport.ramp_s]
        self._core = build_core(
            fp=fp, basis=self._basis, mats=np.stack([self._me, self._g1e, self._g2e]), qc=qc,
            fol_idx=fol_idx, fol_f=fol_f, free=self.free, kinematic=self.kinematic,
            kinp=np.stack([self._kin_base, amp, omega, phase, self._kin_sin0]) if len(self.kinematic)
            else np.zeros((5, 0)), mass_full=self.mass_full)

    def compiled_core(self) -> CompiledCore | None:
        """The fused compiled core when it covers the whole model, else None.

        Integrators with a compiled path use it (no Python component, exact
        elimination); otherwise they use the :class:`MechanicalSystem` methods.
        """
        return self._core if self._core is not None and not self._python_components else None

    # ------------------------------------------------------------------ helpers
    def _prescribed(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(value, velocity, acceleration) of all kinematic coordinates at `t`.

        Restraints are harmonic motions of zero amplitude; the closed form is
        the one documented in :class:`HarmonicMotion`, evaluated for all at once.
        """
        if t == self._kin_cache[0]:
            return self._kin_cache[1]
        amp, w, ph = self._kin_harmonic
        arg = w * t + ph
        sin = np.sin(arg)
        out = (self._kin_base + amp * (sin - self._kin_sin0), amp * w * np.cos(arg), -amp * w**2 * sin)
        self._kin_cache = (t, out)
        return out

    def full_state(self, t: float, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Full coordinates ``(x, xd)``, shape ``(6 n_nodes,)``, from the integrator state."""
        if self.n_constraints or not len(self.kinematic):
            return np.asarray(q, float), np.asarray(v, float)
        x = np.empty(self.n_full)
        xd = np.empty(self.n_full)
        x[self.free], xd[self.free] = q, v
        val, vel, _ = self._prescribed(t)
        x[self.kinematic], xd[self.kinematic] = val, vel
        return x, xd

    def _reduce(self, vec: np.ndarray) -> np.ndarray:
        return vec[self._keep]

    def _internal(self, x: np.ndarray, xd: np.ndarray, speed: float, jacobians: bool):
        e = x[self.element_coordinates].reshape(self.n_elements, 4, 3)
        ed = xd[self.element_coordinates].reshape(self.n_elements, 4, 3)
        return internal_forces(e, ed, self._basis, ea=self.ea_N, ei=self.ei_N_m2,
                               d_axial=self.axial_damping_N_s, d_bending=self.bending_damping_N_m2_s,
                               speed=speed, jacobians=jacobians)

    def _assemble_vector(self, elem: np.ndarray) -> np.ndarray:
        out = np.zeros((self.n_nodes, 6))
        blocks = elem.reshape(self.n_elements, 2, 6)
        out[:-1] += blocks[:, 0]
        out[1:] += blocks[:, 1]
        return out.ravel()

    def _full_force(self, t: float, x: np.ndarray, xd: np.ndarray, *, internal_only: bool = False):
        speed, accel = self.transport(t)
        res = self._internal(x, xd, speed, False)
        if internal_only:
            return self._assemble_vector(res.force)
        elem = res.force
        if speed != 0.0 or accel != 0.0:
            # ALE inertia, element by element: -(2 v G1 xd + vdot G1 x + v^2 G2 x)
            e = x[self.element_coordinates]
            ed = xd[self.element_coordinates]
            elem = elem - (2.0 * speed) * (ed @ self._g1e.T) - e @ (accel * self._g1e + speed**2 * self._g2e).T
        total = self._assemble_vector(elem) + self._qg
        for comp in self.components:
            comp.add_force(t, x, xd, total)
        return total

    def _reduced_force(self, t: float, full: np.ndarray) -> np.ndarray:
        out = self._reduce(full)
        if self._moving and not self.n_constraints:
            out = out - self._m_fk @ self._prescribed(t)[2]  # dense (n_free, n_kinematic)
        return out

    # --------------------------------------------------------- MechanicalSystem
    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(q0, v0)``: the initial configuration at rest (prescribed coordinates at speed)."""
        x, xd = self.x0.copy(), np.zeros(self.n_full)
        val, vel, _ = self._prescribed(0.0)
        x[self.kinematic], xd[self.kinematic] = val, vel
        return self._reduce(x), self._reduce(xd)

    def force(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Reduced generalised force; the fused compiled core plus any Python components."""
        core = self._core
        if core is None:
            x, xd = self.full_state(t, q, v)
            return self._reduced_force(t, self._full_force(t, x, xd))
        q = np.ascontiguousarray(q, dtype=float)
        v = np.ascontiguousarray(v, dtype=float)
        out = np.empty(self.n)
        if not self._python_components:
            reduced_force(core.data, float(t), q, v, out)
            return out
        full_force(core.data, float(t), q, v)
        total = core.data.qf.copy()
        x, xd = core.data.x.copy(), core.data.xd.copy()
        for comp in self._python_components:
            comp.add_force(t, x, xd, total)
        reduce_full(core.data, total, out)
        return out

    def jacobians(self, t: float, q: np.ndarray, v: np.ndarray) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        x, xd = self.full_state(t, q, v)
        if self._core is not None:
            if self._core_blocks is None:
                self._core_blocks = self._core.new_blocks()
            stiff, damp = self._core_blocks
            jacobian_blocks(self._core.data, float(t), np.ascontiguousarray(q, dtype=float),
                            np.ascontiguousarray(v, dtype=float), stiff, damp)
            comps = self._python_components
        else:
            stiff, damp = self._element_jacobians(t, x, xd)
            comps = self.components
        kq, kv = self._pattern.matrix(stiff), self._pattern.matrix(damp)
        if comps:
            acc = TripletAccumulator()
            for comp in comps:
                if not comp.add_jacobians(t, x, xd, acc):
                    self._difference(comp, t, x, xd, acc)
            kq = kq + self._triplets(acc.q)
            kv = kv + self._triplets(acc.v)
        return kq.tocsc(), kv.tocsc()

    def _element_jacobians(self, t: float, x: np.ndarray, xd: np.ndarray):
        """Element blocks ``dQ/dx``, ``dQ/dxd`` (internal + ALE), Python path."""
        speed, accel = self.transport(t)
        res = self._internal(x, xd, speed, True)
        stiff, damp = res.stiffness, res.damping
        if speed != 0.0 or accel != 0.0:
            stiff = stiff - (accel * self._g1e + speed**2 * self._g2e)
            damp = damp - 2.0 * speed * self._g1e
        return stiff, damp

    def _triplets(self, items) -> sp.csc_matrix:
        if not items:
            return sp.csc_matrix((self.n, self.n))
        rows = np.concatenate([i[0] for i in items])
        cols = np.concatenate([i[1] for i in items])
        vals = np.concatenate([i[2] for i in items])
        red = -np.ones(self.n_full, int)
        red[self._keep] = np.arange(self.n)
        rr, cc = red[rows], red[cols]
        ok = (rr >= 0) & (cc >= 0)
        return sp.csc_matrix((vals[ok], (rr[ok], cc[ok])), shape=(self.n, self.n))

    def _difference(self, comp: ForceComponent, t: float, x: np.ndarray, xd: np.ndarray,
                    acc: TripletAccumulator) -> None:
        """Central differences of one component's force over all full coordinates."""
        for which, base in (("q", x), ("v", xd)):
            for j in range(self.n_full):
                h = 1e-7 * max(1.0, abs(base[j]))
                col = []
                for sgn in (1.0, -1.0):
                    pert = base.copy()
                    pert[j] += sgn * h
                    out = np.zeros(self.n_full)
                    if which == "q":
                        comp.add_force(t, pert, xd, out)
                    else:
                        comp.add_force(t, x, pert, out)
                    col.append(out)
                d = (col[0] - col[1]) / (2 * h)
                nz = np.flatnonzero(d)
                if nz.size:
                    (acc.add_q if which == "q" else acc.add_v)(nz, np.full(nz.size, j), d[nz])

    def _solve(self, t: float, q: np.ndarray, v: np.ndarray, full_force: np.ndarray) -> np.ndarray:
        rhs = self._reduced_force(t, full_force)
        if not self.n_constraints:
            return self._solver.solve(rhs)
        alpha, beta = self.baumgarte
        rhs_c = (self.constraint_gamma(t, q, v) - 2 * alpha * self.constraint_velocity(t, q, v)
                 - beta**2 * self.constraint(t, q))
        return self._solver.solve(np.concatenate([rhs, rhs_c]))[:self.n]

    def accelerations(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``qdd``: the core's force and mass solve (one numba call without Python
        components); the KKT solve with ``"baumgarte"``."""
        core = self._core
        if core is None:
            x, xd = self.full_state(t, q, v)
            return self._solve(t, q, v, self._full_force(t, x, xd))
        if self._python_components:
            out = self.force(t, q, v)
            mass_solve(core.data, out)
            return out
        out = np.empty(self.n)
        accelerations(core.data, float(t), np.ascontiguousarray(q, dtype=float),
                      np.ascontiguousarray(v, dtype=float), out)
        return out

    def constraint(self, t: float, q: np.ndarray) -> np.ndarray:
        if not self.n_constraints:
            return np.zeros(0)
        return q[self.kinematic] - self._prescribed(t)[0]

    def constraint_jacobian(self, t: float, q: np.ndarray) -> sp.csc_matrix:
        return self._phi_q if self.n_constraints else sp.csc_matrix((0, self.n))

    def constraint_velocity(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        if not self.n_constraints:
            return np.zeros(0)
        return v[self.kinematic] - self._prescribed(t)[1]

    def constraint_gamma(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        if not self.n_constraints:
            return np.zeros(0)
        return self._prescribed(t)[2]

    def power(self, t: float, q: np.ndarray, v: np.ndarray) -> Mapping[str, float]:
        """Dissipated (Kelvin--Voigt + components) and external power [W].

        External power includes the work rate of the loads of the components
        and of the prescribed motions (reaction force times prescribed
        velocity, the reaction from ``M xdd - Q`` at those coordinates).
        """
        x, xd = self.full_state(t, q, v)
        speed, _ = self.transport(t)
        diss = self._internal(x, xd, speed, False).dissipation
        ext = 0.0
        for comp in self.components:
            p = comp.power(t, x, xd)
            diss += p.get("dissipated", 0.0)
            ext += p.get("external", 0.0)
        if self._moving:
            ext += float(self.reaction_forces(t, q, v) @ self._prescribed(t)[1])
        return {"dissipated": float(diss), "external": float(ext)}

    def reaction_forces(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Support reactions ``R = (M xdd - Q)`` at the kinematic coordinates.

        Returns
        -------
        ndarray of shape (len(model.kinematic),)
            Generalised force [N, N m] the restraints and prescribed motions
            exert on the filament, in the order of :attr:`kinematic` (full
            coordinate indices). At rest, the position entries of an end node
            are the end tension vector (more accurate than the ANCF axial force
            next to a support).
        """
        x, xd = self.full_state(t, q, v)
        full = self._full_force(t, x, xd)
        qdd = self._solve(t, q, v, full)
        xdd = np.empty(self.n_full)
        if self.n_constraints:
            xdd[:] = qdd
        else:
            xdd[self.free], xdd[self.kinematic] = qdd, self._prescribed(t)[2]
        return (self.mass_full @ xdd)[self.kinematic] - full[self.kinematic]

    def energy(self, t: float, q: np.ndarray, v: np.ndarray) -> Mapping[str, float]:
        """Kinetic (material in the span), strain and gravity potential energy [J]."""
        x, xd = self.full_state(t, q, v)
        speed, _ = self.transport(t)
        kin = 0.5 * float(xd @ (self.mass_full @ xd))
        if speed != 0.0:
            kin += speed * float(xd @ (self._g1 @ x)) + 0.5 * speed**2 * float(x @ (self._p11 @ x))
        strain = self._internal(x, xd, speed, False).strain_energy
        return {"kinetic": kin, "strain": strain, "gravity": -float(self._qg @ x)}

    # ------------------------------------------------------------ component API
    def node_coordinates(self, node: int) -> np.ndarray:
        """Indices of the 6 coordinates of 0-based `node` in the full vector."""
        if not 0 <= node < self.n_nodes:
            raise IndexError(f"node {node} outside 0..{self.n_nodes - 1}")
        return 6 * node + np.arange(6)

    def shape_functions(self, xi: np.ndarray) -> np.ndarray:
        """Hermite functions and x-derivatives ``(4, k, 4)`` at local stations `xi`."""
        return shape_functions(xi, self.element_length_m)

    def locate(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Element index and local coordinate of mesh stations `s_m` [m] from Node 1."""
        s = np.clip(np.asarray(s_m, float) / self.element_length_m, 0.0, self.n_elements)
        el = np.minimum(np.floor(s).astype(int), self.n_elements - 1)
        return el, s - el

    def evaluate(self, element: np.ndarray, xi: np.ndarray, x: np.ndarray, xd: np.ndarray | None = None,
                 t: float | None = None) -> PointKinematics:
        """Position, slope and material velocity at stations ``(element[k], xi[k])``.

        ``xd`` (and then ``t``, for the transport speed) give the material
        velocity ``S xd + v(t) S' x``; without ``xd`` it is ``None``.
        """
        element = np.atleast_1d(np.asarray(element, int))
        xi = np.atleast_1d(np.asarray(xi, float))
        n = shape_functions(xi, self.element_length_m)
        dofs = self.element_coordinates[element]
        e = x[dofs].reshape(-1, 4, 3)
        pos = np.einsum("kj,kjc->kc", n[0], e)
        slope = np.einsum("kj,kjc->kc", n[1], e)
        vel = None
        if xd is not None:
            if t is None:
                raise ValueError("`t` is required with `xd` (the transport speed depends on time)")
            speed = self.transport(t)[0]
            vel = np.einsum("kj,kjc->kc", n[0], xd[dofs].reshape(-1, 4, 3)) + speed * slope
        return PointKinematics(pos, slope, vel, n[0], dofs)

    def add_point_forces(self, Q: np.ndarray, element: np.ndarray, xi: np.ndarray, force: np.ndarray) -> None:
        """Add the consistent nodal load of point forces ``force`` (k, 3) [N] into ``Q``."""
        element = np.atleast_1d(np.asarray(element, int))
        n0 = shape_functions(np.atleast_1d(np.asarray(xi, float)), self.element_length_m)[0]
        contrib = n0[:, :, None] * np.asarray(force, float).reshape(-1, 1, 3)
        np.add.at(Q, self.element_coordinates[element].ravel(), contrib.ravel())

    def positions(self, x: np.ndarray) -> np.ndarray:
        """Nodal positions ``(n_nodes, 3)`` [m] of a full coordinate vector."""
        return x.reshape(self.n_nodes, 6)[:, :3]

    def slopes(self, x: np.ndarray) -> np.ndarray:
        """Nodal slopes ``(n_nodes, 3)`` [-]."""
        return x.reshape(self.n_nodes, 6)[:, 3:]

    # -------------------------------------------------------------- analysis
    def tension(self, t: float, q: np.ndarray, v: np.ndarray, xi: Sequence[float] = (0.5,)) -> np.ndarray:
        """Axial force ``N |r'|`` [N] at local stations `xi` of every element, ``(n_e, k)``."""
        x, xd = self.full_state(t, q, v)
        e = x[self.element_coordinates].reshape(self.n_elements, 4, 3)
        ed = xd[self.element_coordinates].reshape(self.n_elements, 4, 3)
        return axial_force_at(e, ed, np.asarray(xi, float), self.element_length_m, ea=self.ea_N,
                              d_axial=self.axial_damping_N_s, speed=self.transport(t)[0])

    def tension_estimate_N(self) -> float:
        """Running-tension estimate [N]: the larger of the initial mean midpoint
        tension (pre-stretch) and the largest applied end tension."""
        q0, v0 = self.initial_state()
        pre = float(np.mean(self.tension(0.0, q0, v0)))
        loads = [c.force_N for c in self.components if isinstance(c, EndTension)]
        return max([pre] + loads)

    def critical_speed_m_s(self) -> float:
        """Transverse wave speed ``c = sqrt(T / rhoA)`` [m/s] at the tension estimate.

        For a span moving at ``v >= c`` the transverse stiffness vanishes
        (divergence; Wickert & Mote 1990): no stable equilibrium exists.
        """
        return float(np.sqrt(max(self.tension_estimate_N(), 0.0) / self.rho_a_kg_m))

    def transport_regime(self) -> str | None:
        """``None`` when subcritical, else a message explaining the supercritical span."""
        vmax = self.transport.maximum_m_s
        if vmax == 0.0:
            return None
        c = self.critical_speed_m_s()
        if vmax >= c:
            return (f"supercritical transport: line speed {vmax:.6g} m/s >= transverse wave speed "
                    f"c = sqrt(T/rhoA) = {c:.6g} m/s (T = {self.tension_estimate_N():.6g} N, rhoA = "
                    f"{self.rho_a_kg_m:.6g} kg/m); the moving span has no transverse stiffness "
                    f"(divergence), raise the tension above {self.rho_a_kg_m * vmax**2:.6g} N")
        return None

    def _free_operators(self, t: float, q: np.ndarray | None, v: np.ndarray | None):
        """``(K, C, M-solver, m)`` on the free coordinates at a state (default: initial)."""
        if q is None or v is None:
            q, v = self.initial_state()
        k, c = self.jacobians(t, q, v)
        if self.n_constraints:
            free = self.free
            return (k[free][:, free], c[free][:, free],
                    spla.splu(self.mass_full[free][:, free].tocsc()), len(free))
        return k, c, self._solver, self.n

    def max_frequency_estimate(self, t: float = 0.0, q: np.ndarray | None = None,
                               v: np.ndarray | None = None) -> float:
        """Largest natural angular frequency [rad/s] of the linearised undamped system.

        Largest-magnitude eigenvalue of ``M^-1 (-dQ/dq)`` at the state (default:
        the initial state) by implicit restarted Arnoldi (ARPACK, rel. tol
        1e-6); damping and gyroscopic terms are ignored (see
        :meth:`spectral_radius_estimate` for the bound that includes them).
        """
        k, _, lu, m = self._free_operators(t, q, v)
        op = spla.LinearOperator((m, m), matvec=lambda y: lu.solve(-(k @ y)), dtype=float)
        lam = spla.eigs(op, k=1, which="LM", tol=1e-6, v0=np.random.default_rng(0).standard_normal(m),
                        return_eigenvectors=False)
        return float(np.sqrt(abs(lam[0])))

    def spectral_radius_estimate(self, t: float = 0.0, q: np.ndarray | None = None,
                                 v: np.ndarray | None = None) -> float:
        """Largest eigenvalue magnitude [1/s] of the linearised first-order system.

        ``|lambda|_max`` of ``[[0, I], [M^-1 dQ/dq, M^-1 dQ/dv]]`` (ARPACK, rel.
        tol 1e-6), including Kelvin--Voigt damping and the gyroscopic ALE
        terms. Stiff viscous modes make it far larger than
        :meth:`max_frequency_estimate` (their eigenvalues are about
        ``-d omega^2 / EA``). An explicit RK4 step needs ``h |lambda|_max``
        below about 2.8 (imaginary axis) or 2.78 (negative real axis).
        """
        k, c, lu, m = self._free_operators(t, q, v)

        def matvec(y):
            return np.concatenate([y[m:], lu.solve(k @ y[:m] + c @ y[m:])])

        op = spla.LinearOperator((2 * m, 2 * m), matvec=matvec, dtype=float)
        lam = spla.eigs(op, k=1, which="LM", tol=1e-6,
                        v0=np.random.default_rng(0).standard_normal(2 * m), return_eigenvectors=False)
        return float(abs(lam[0]))


@dataclass(frozen=True)
class StaticResult:
    """Static equilibrium from :func:`solve_static`.

    Attributes
    ----------
    status : {"finished", "failed"}
    message : str
    q : ndarray of shape (n,)
        Free coordinates at equilibrium (last iterate if failed).
    iterations : int
        Newton iterations over all load steps.
    residual_N : float
        Final max-norm of the residual force [N].
    """

    status: str
    message: str
    q: np.ndarray
    iterations: int
    residual_N: float


def solve_static(model: FilamentModel, *, t: float = 0.0, load_steps: int = 1, tol_N: float = 1e-9,
                 max_iterations: int = 50) -> StaticResult:
    """Static equilibrium ``Q(t, q, 0) = 0`` by Newton's method with load stepping.

    The external part (gravity, ALE, components) is ramped linearly over
    `load_steps` steps; the internal forces are always complete. Kinematic
    conditions must be eliminated (``constraint_method="eliminate"``).
    Converged when the residual max-norm is below `tol_N` [N] relative to
    ``max(1, |Q_ext|)``.
    """
    if model.n_constraints:
        raise ValueError("solve_static needs constraint_method='eliminate'")
    q, v = model.initial_state()
    v = np.zeros_like(v)
    its = 0
    res = np.inf
    for step in range(1, load_steps + 1):
        s = step / load_steps
        for _ in range(max_iterations):
            x, xd = model.full_state(t, q, v)
            tot = model._reduce(model._full_force(t, x, xd))
            intl = model._reduce(model._full_force(t, x, xd, internal_only=True))
            r = intl + s * (tot - intl)
            scale = max(1.0, float(np.max(np.abs(tot - intl))))
            res = float(np.max(np.abs(r)))
            if res < tol_N * scale:
                break
            k_tot, _ = model.jacobians(t, q, v)
            res_int = model._internal(x, xd, model.transport(t)[0], True)
            k_int = model._pattern.matrix(res_int.stiffness)
            k = k_int + s * (k_tot - k_int)
            q = q - spla.spsolve(k.tocsc(), r)
            its += 1
            if not np.all(np.isfinite(q)):
                return StaticResult("failed", f"non-finite iterate in load step {step}", q, its, np.inf)
        else:
            return StaticResult("failed", f"Newton did not converge in load step {step} "
                                f"(residual {res:.3g} N)", q, its, res)
    return StaticResult("finished", f"converged in {its} iterations", q, its, res)
