"""Small MechanicalSystem implementations with known solutions, for integrator tests.

- :class:`LinearSystem`: ``M qdd + C qd + K q = f(t)``; its exact solution
  comes from the matrix exponential of the first-order form (``exact``), so
  chains, oscillators and two-scale systems share one reference.
- :func:`oscillator`, :func:`spring_chain`, :func:`two_scale`,
  :func:`forced_oscillator`: named instances.
- :class:`Pendulum`: planar pendulum in Cartesian coordinates with one
  holonomic constraint ``x^2 + y^2 - L^2 = 0`` (Baumgarte-stabilised
  accelerations); its reference is the angle ODE solved to 1e-12.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.integrate import solve_ivp


class LinearSystem:
    """``M qdd + C qd + K q = F cos(Omega t)``, no constraints, all matrices constant.

    Parameters
    ----------
    M, C, K : ndarray of shape (n, n)
        Mass [kg], damping [N s/m], stiffness [N/m]; symmetric, M positive definite.
    q0, v0 : ndarray of shape (n,)
    F : ndarray of shape (n,), optional
        Force amplitude [N] of the harmonic load at angular frequency `Omega` [rad/s].
    """

    n_constraints = 0
    baumgarte = (0.0, 0.0)

    def __init__(self, M, C, K, q0, v0, *, F=None, Omega=0.0):
        self.M = np.asarray(M, float)
        self.C = np.asarray(C, float)
        self.K = np.asarray(K, float)
        self.n = self.M.shape[0]
        self.mass = sp.csc_matrix(self.M)
        self._Minv = np.linalg.inv(self.M)
        self._Ks = sp.csc_matrix(-self.K)
        self._Cs = sp.csc_matrix(-self.C)
        self.q0 = np.asarray(q0, float)
        self.v0 = np.asarray(v0, float)
        self.F = np.zeros(self.n) if F is None else np.asarray(F, float)
        self.Omega = float(Omega)

    def initial_state(self):
        return self.q0.copy(), self.v0.copy()

    def load(self, t):
        return self.F * np.cos(self.Omega * t)

    def force(self, t, q, v):
        return self.load(t) - self.K @ q - self.C @ v

    def jacobians(self, t, q, v):
        return self._Ks, self._Cs

    def accelerations(self, t, q, v):
        return self._Minv @ self.force(t, q, v)

    def constraint(self, t, q):
        return np.zeros(0)

    def constraint_jacobian(self, t, q):
        return sp.csc_matrix((0, self.n))

    def constraint_velocity(self, t, q, v):
        return np.zeros(0)

    def constraint_gamma(self, t, q, v):
        return np.zeros(0)

    def power(self, t, q, v):
        return {"dissipated": float(v @ self.C @ v), "external": float(self.load(t) @ v)}

    def energy(self, t, q, v):
        return {"kinetic": 0.5 * float(v @ self.M @ v), "strain": 0.5 * float(q @ self.K @ q),
                "gravity": 0.0}

    def exact(self, t):
        """Exact ``(q, v)`` at times `t` (array), shape ``(len(t), n)`` each.

        Homogeneous part by the matrix exponential; the harmonic load's
        particular solution by the complex frequency response.
        """
        n = self.n
        A = np.zeros((2 * n, 2 * n))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = -self._Minv @ self.K
        A[n:, n:] = -self._Minv @ self.C
        # particular solution q_p = Re(X e^{i W t}), (K - W^2 M + i W C) X = F
        X = np.linalg.solve(self.K - self.Omega ** 2 * self.M + 1j * self.Omega * self.C,
                            self.F.astype(complex))
        y0 = np.concatenate([self.q0 - X.real, self.v0 - (1j * self.Omega * X).real])
        t = np.atleast_1d(np.asarray(t, float))
        ys = np.array([sla.expm(A * ti) @ y0 for ti in t])
        e = np.exp(1j * self.Omega * t)[:, None]
        q = ys[:, :n] + (X[None, :] * e).real
        v = ys[:, n:] + (1j * self.Omega * X[None, :] * e).real
        return q, v


def oscillator(omega=2 * np.pi, zeta=0.0, q0=1.0, v0=0.0, m=1.0):
    """Single degree of freedom, natural frequency `omega` [rad/s], damping ratio `zeta`."""
    k = m * omega ** 2
    c = 2 * zeta * m * omega
    return LinearSystem([[m]], [[c]], [[k]], [q0], [v0])


def forced_oscillator(omega=2 * np.pi, zeta=0.05, Omega=3.0, F=2.0):
    """Damped oscillator driven by ``F cos(Omega t)`` from rest at q = 0.1 m."""
    m = 1.0
    return LinearSystem([[m]], [[2 * zeta * m * omega]], [[m * omega ** 2]], [0.1], [0.0],
                        F=[F], Omega=Omega)


def spring_chain(n=8, *, k=1.0e4, m=0.01, c=0.0, seed=0):
    """Fixed-free chain of `n` point masses `m` [kg] and springs `k` [N/m].

    Highest natural frequency ~ ``2 sqrt(k/m)``; random initial displacements
    of 1 mm from ``default_rng(seed)``. `c` [N s/m] adds dampers parallel to
    the springs.
    """
    rng = np.random.default_rng(seed)
    K = np.zeros((n, n))
    for i in range(n):
        K[i, i] += k
        if i + 1 < n:
            K[i, i] += k
            K[i, i + 1] -= k
            K[i + 1, i] -= k
    return LinearSystem(m * np.eye(n), (c / k) * K, K, 1e-3 * rng.standard_normal(n), np.zeros(n))


def two_scale(omega_slow=2 * np.pi, omega_fast=2 * np.pi * 1e4, coupling=0.1):
    """Two unit masses: a slow mode and a fast (stiff) one, weakly coupled.

    Stiffness ``diag(ws^2, wf^2)`` plus a symmetric coupling
    ``coupling * ws^2``; both start displaced (slow 1 m, fast 1e-6 m).
    """
    ws2, wf2 = omega_slow ** 2, omega_fast ** 2
    K = np.array([[ws2, coupling * ws2], [coupling * ws2, wf2]])
    return LinearSystem(np.eye(2), np.zeros((2, 2)), K, [1.0, 1e-6], [0.0, 0.0])


class Pendulum:
    """Point mass on a massless rod in Cartesian coordinates ``q = (x, y)``, gravity -y.

    One holonomic constraint ``Phi = x^2 + y^2 - L^2`` [m^2, stated in m by
    dividing by ``2L``: ``Phi = (x^2 + y^2 - L^2) / (2L)``], multipliers from the
    Baumgarte-stabilised KKT system in :meth:`accelerations`.

    Parameters
    ----------
    length_m, mass_kg, g_m_s2 : float
    theta0_rad : float
        Initial angle from the downward vertical; starts at rest.
    baumgarte : (alpha, beta) [1/s]
    """

    n = 2
    n_constraints = 1

    def __init__(self, *, length_m=1.0, mass_kg=1.0, g_m_s2=9.81, theta0_rad=1.0,
                 baumgarte=(10.0, 10.0)):
        self.L = length_m
        self.m = mass_kg
        self.g = g_m_s2
        self.theta0 = theta0_rad
        self.baumgarte = tuple(baumgarte)
        self.mass = sp.csc_matrix(mass_kg * np.eye(2))
        self._zero = sp.csc_matrix((2, 2))

    def initial_state(self):
        return np.array([self.L * np.sin(self.theta0), -self.L * np.cos(self.theta0)]), np.zeros(2)

    def force(self, t, q, v):
        return np.array([0.0, -self.m * self.g])

    def jacobians(self, t, q, v):
        return self._zero, self._zero

    def constraint(self, t, q):
        return np.array([(q @ q - self.L ** 2) / (2 * self.L)])

    def constraint_jacobian(self, t, q):
        return sp.csc_matrix(q[None, :] / self.L)

    def constraint_velocity(self, t, q, v):
        return np.array([q @ v / self.L])

    def constraint_gamma(self, t, q, v):
        # Phidd = (q . qdd + v . v) / L  =>  Phi_q qdd = Phidd - v.v/L, gamma = -v.v/L
        return np.array([-(v @ v) / self.L])

    def accelerations(self, t, q, v):
        a, b = self.baumgarte
        G = q / self.L
        rhs_c = (self.constraint_gamma(t, q, v)[0] - 2 * a * self.constraint_velocity(t, q, v)[0]
                 - b * b * self.constraint(t, q)[0])
        Q = self.force(t, q, v)
        # [m I  G^T; G 0] [qdd; lam] = [Q; rhs_c]
        lam = (G @ Q / self.m - rhs_c) / (G @ G / self.m)
        return (Q - G * lam) / self.m

    def power(self, t, q, v):
        return {"dissipated": 0.0, "external": 0.0}

    def energy(self, t, q, v):
        return {"kinetic": 0.5 * self.m * float(v @ v), "strain": 0.0,
                "gravity": self.m * self.g * float(q[1])}

    def exact(self, t):
        """Reference ``(x, y)`` at `t` from the angle ODE (DOP853, rtol 1e-12)."""
        t = np.atleast_1d(np.asarray(t, float))
        sol = solve_ivp(lambda _, y: [y[1], -self.g / self.L * np.sin(y[0])],
                        (0.0, float(t[-1])), [self.theta0, 0.0], method="DOP853",
                        t_eval=t, rtol=1e-12, atol=1e-14)
        th = sol.y[0]
        return np.column_stack([self.L * np.sin(th), -self.L * np.cos(th)])
