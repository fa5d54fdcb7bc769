"""Contact force laws: normal (penalty) laws and regularised Coulomb friction.

Every law is vectorised over contact points and returns the force together
with its analytic partial derivatives, so the implicit integrators get exact
contact Jacobians (contact is the stiffest scale of the winder scene).

Normal laws (registry :data:`NORMAL_LAWS`, base :class:`NormalLaw`) map the
penetration ``delta`` [m] (> 0 in contact) and its rate ``delta_dot`` [m/s]
(> 0 while approaching) to a compressive normal force ``f >= 0`` [N]:

- ``hertz_ln`` (default): Hertz ``K delta^n`` with Lankarani–Nikravesh
  hysteresis damping, ``f = K delta^n (1 + 3 (1 - c_e^2) / 4 * delta_dot / v_ref)``
  (Lankarani & Nikravesh, J. Mech. Des. 112 (1990) 369–376);
- ``hunt_crossley``: ``f = K delta^n (1 + 3 (1 - c_e) / 2 * delta_dot / v_ref)``
  (Hunt & Crossley, J. Appl. Mech. 42 (1975) 440–445);
- ``linear``: spring–dashpot ``f = k delta + c delta_dot``.

Assumptions stated once for all laws:

- The force is a function of the current state only (no impact memory): the
  "initial impact velocity" of the hysteresis laws is the scene parameter
  ``impact_speed_m_s`` (``v_ref``). An impact at ``v_ref`` rebounds with the
  coefficient of restitution ``c_e`` to the accuracy of the law's own
  derivation (small dissipation); impacts at other speeds dissipate the
  fraction the law implies. This keeps the force differentiable for the
  implicit integrators.
- The force never pulls (``f`` is clamped at 0 when the damping term exceeds
  the elastic term during separation); the clamp makes ``f`` continuous.

Friction (:class:`CoulombFriction`) is regularised Coulomb friction,
``F_t = -mu(|v_t|) f v_t / sqrt(|v_t|^2 + v_reg^2)``, with a speed-dependent
coefficient from a frictionometer fit (:class:`LinearMu`, see
``simulator._friction``) clamped outside the measured speed range with a
warning, or a constant (:class:`ConstantMu`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

__all__ = [
    "NormalLaw", "HertzLankaraniNikravesh", "HuntCrossley", "LinearSpringDashpot",
    "NORMAL_LAWS", "make_normal_law", "hertz_stiffness",
    "MuLaw", "ConstantMu", "LinearMu", "CoulombFriction", "FrictionExtrapolationWarning",
]


def hertz_stiffness(*, e1_pa: float, nu1: float, e2_pa: float, nu2: float, r1_m: float,
                    r2_m: float) -> float:
    """Hertz point-contact stiffness ``K = 4/3 E* sqrt(R_eff)`` [N/m^1.5].

    Two cylinders of radii `r1_m`, `r2_m` crossing at right angles touch like a
    sphere of radius ``R_eff = sqrt(r1 r2)`` on a plane (physics.md §2.3);
    ``1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2``.
    """
    e_star = 1.0 / ((1.0 - nu1 ** 2) / e1_pa + (1.0 - nu2 ** 2) / e2_pa)
    return 4.0 / 3.0 * e_star * math.sqrt(math.sqrt(r1_m * r2_m))


class NormalLaw:
    """Base of normal contact laws; subclasses set :attr:`name` and :meth:`_raw`.

    Parameters
    ----------
    stiffness : float
        ``K`` [N/m^n] (``k`` [N/m] for the linear law).
    exponent : float
        Indentation exponent ``n`` (3/2 for Hertz point contact); ``>= 1``.
    """

    name = "normal"

    def __init__(self, *, stiffness: float, exponent: float = 1.5) -> None:
        if not stiffness > 0:
            raise ValueError(f"stiffness must be positive, got {stiffness!r}")
        if not exponent >= 1.0:
            raise ValueError(f"exponent must be >= 1, got {exponent!r}")
        self.stiffness = float(stiffness)
        self.exponent = float(exponent)

    def _raw(self, delta: np.ndarray, delta_dot: np.ndarray):
        """Unclamped ``(f, df/ddelta, df/ddelta_dot)`` for ``delta > 0``."""
        raise NotImplementedError

    def evaluate(self, delta: np.ndarray, delta_dot: np.ndarray):
        """Normal force and its partial derivatives.

        Parameters
        ----------
        delta : ndarray of shape (k,)
            Penetration [m]; ``<= 0`` means no contact.
        delta_dot : ndarray of shape (k,)
            Penetration rate [m/s], positive while approaching.

        Returns
        -------
        f, df_ddelta, df_ddelta_dot : ndarray of shape (k,)
            Compressive force [N] (``>= 0``) and its derivatives [N/m], [N s/m].
        """
        delta = np.asarray(delta, dtype=float)
        delta_dot = np.asarray(delta_dot, dtype=float)
        f = np.zeros_like(delta)
        fd = np.zeros_like(delta)
        fv = np.zeros_like(delta)
        on = delta > 0.0
        if np.any(on):
            f_on, fd_on, fv_on = self._raw(delta[on], delta_dot[on])
            pull = f_on < 0.0
            f_on[pull] = 0.0
            fd_on[pull] = 0.0
            fv_on[pull] = 0.0
            f[on], fd[on], fv[on] = f_on, fd_on, fv_on
        return f, fd, fv

    def describe(self) -> dict:
        """The law's parameters, for summaries."""
        return {"law": self.name, "stiffness": self.stiffness, "exponent": self.exponent}


class _Hysteresis(NormalLaw):
    """``f = K delta^n (1 + chi delta_dot)`` with ``chi`` from the restitution."""

    def __init__(self, *, stiffness: float, exponent: float = 1.5, restitution: float = 0.7,
                 impact_speed_m_s: float = 1.0) -> None:
        super().__init__(stiffness=stiffness, exponent=exponent)
        if not 0.0 < restitution <= 1.0:
            raise ValueError(f"restitution must lie in (0, 1], got {restitution!r}")
        if not impact_speed_m_s > 0:
            raise ValueError(f"impact_speed_m_s must be positive, got {impact_speed_m_s!r}")
        self.restitution = float(restitution)
        self.impact_speed_m_s = float(impact_speed_m_s)
        self.chi = self._chi(self.restitution) / self.impact_speed_m_s

    @staticmethod
    def _chi(c_e: float) -> float:
        raise NotImplementedError

    def _raw(self, delta, delta_dot):
        n, k = self.exponent, self.stiffness
        dn1 = delta ** (n - 1.0)
        elastic = k * dn1 * delta
        damp = 1.0 + self.chi * delta_dot
        return elastic * damp, n * k * dn1 * damp, elastic * self.chi

    def describe(self) -> dict:
        return {**super().describe(), "restitution": self.restitution,
                "impact_speed_m_s": self.impact_speed_m_s}


class HertzLankaraniNikravesh(_Hysteresis):
    """Hertz law with Lankarani–Nikravesh hysteresis damping (the default)."""

    name = "hertz_ln"

    @staticmethod
    def _chi(c_e: float) -> float:
        return 3.0 * (1.0 - c_e ** 2) / 4.0


class HuntCrossley(_Hysteresis):
    """Hertz law with Hunt–Crossley damping."""

    name = "hunt_crossley"

    @staticmethod
    def _chi(c_e: float) -> float:
        return 3.0 * (1.0 - c_e) / 2.0


class LinearSpringDashpot(NormalLaw):
    """Linear spring–dashpot ``f = k delta + c delta_dot``, clamped at 0.

    Parameters
    ----------
    stiffness : float
        ``k`` [N/m].
    damping_N_s_m : float
        ``c`` [N s/m], ``>= 0``.
    """

    name = "linear"

    def __init__(self, *, stiffness: float, damping_N_s_m: float = 0.0) -> None:
        super().__init__(stiffness=stiffness, exponent=1.0)
        if not damping_N_s_m >= 0:
            raise ValueError(f"damping_N_s_m must be non-negative, got {damping_N_s_m!r}")
        self.damping = float(damping_N_s_m)

    def _raw(self, delta, delta_dot):
        f = self.stiffness * delta + self.damping * delta_dot
        return f, np.full_like(delta, self.stiffness), np.full_like(delta, self.damping)

    def describe(self) -> dict:
        return {**super().describe(), "damping_N_s_m": self.damping}


#: name -> normal law class
NORMAL_LAWS: dict[str, type[NormalLaw]] = {
    cls.name: cls for cls in (HertzLankaraniNikravesh, HuntCrossley, LinearSpringDashpot)
}


def make_normal_law(name: str, *, stiffness: float, exponent: float, restitution: float,
                    impact_speed_m_s: float, damping_N_s_m: float) -> NormalLaw:
    """Build the law `name` from the scene's contact parameters.

    The hysteresis laws use `exponent`, `restitution` and `impact_speed_m_s`;
    the linear law uses `damping_N_s_m` (its exponent is 1).
    """
    if name not in NORMAL_LAWS:
        raise ValueError(f"unknown contact law {name!r}; known: {sorted(NORMAL_LAWS)}")
    if name == LinearSpringDashpot.name:
        return LinearSpringDashpot(stiffness=stiffness, damping_N_s_m=damping_N_s_m)
    return NORMAL_LAWS[name](stiffness=stiffness, exponent=exponent, restitution=restitution,
                             impact_speed_m_s=impact_speed_m_s)


# --- friction ----------------------------------------------------------------------


class FrictionExtrapolationWarning(UserWarning):
    """The sliding speed left the speed range the friction law was measured on."""


class MuLaw:
    """Friction coefficient as a function of the sliding speed [m/s]."""

    def evaluate(self, speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(mu, dmu/dspeed)`` for speeds of shape (k,) [m/s]."""
        raise NotImplementedError

    def describe(self) -> dict:
        raise NotImplementedError


@dataclass
class ConstantMu(MuLaw):
    """Constant coefficient ``mu``."""

    mu: float

    def evaluate(self, speed):
        speed = np.asarray(speed, dtype=float)
        return np.full_like(speed, self.mu), np.zeros_like(speed)

    def describe(self) -> dict:
        return {"kind": "constant", "mu": self.mu}


@dataclass
class LinearMu(MuLaw):
    """``mu(v) = mu0 + slope * clip(v, v_min, v_max)``: a linear fit, clamped.

    Outside ``[v_min, v_max]`` (the frictionometer's measured range) the
    coefficient is held at its value at the nearer end (zero slope there) and a
    :class:`FrictionExtrapolationWarning` is issued once per law instance;
    :attr:`n_extrapolated` counts the evaluations that were clamped.

    Attributes
    ----------
    mu0 : float
        Intercept at ``v = 0`` of the fitted line.
    slope_s_m : float
        ``dmu/dv`` [s/m].
    v_min_m_s, v_max_m_s : float
        Measured speed range [m/s].
    source : str
        Where the fit came from (file name), for warnings and summaries.
    """

    mu0: float
    slope_s_m: float
    v_min_m_s: float
    v_max_m_s: float
    source: str = ""
    n_extrapolated: int = 0
    _warned: bool = False

    def evaluate(self, speed):
        speed = np.asarray(speed, dtype=float)
        clipped = np.clip(speed, self.v_min_m_s, self.v_max_m_s)
        outside = clipped != speed
        n_out = int(np.count_nonzero(outside))
        if n_out:
            self.count_clamped(n_out, float(speed[outside][0]))
        mu = self.mu0 + self.slope_s_m * clipped
        dmu = np.where(outside, 0.0, self.slope_s_m)
        return mu, dmu

    def count_clamped(self, n_out: int, first_speed: float) -> None:
        """Book `n_out` clamped evaluations (the first at `first_speed` [m/s]); warn once.

        Also called by the compiled contact evaluation, which clamps in the kernel.
        """
        self.n_extrapolated += n_out
        if not self._warned:
            self._warned = True
            below = first_speed < self.v_min_m_s
            end = self.v_min_m_s if below else self.v_max_m_s
            # 6 digits: a speed just off the range end must not print as the end itself
            warnings.warn(
                f"sliding speed {first_speed:.6g} m/s is {'below' if below else 'above'} the "
                f"measured friction range [{self.v_min_m_s:.6g}, {self.v_max_m_s:.6g}] m/s"
                f"{' of ' + self.source if self.source else ''}; mu is clamped at "
                f"{end:.6g} m/s",
                FrictionExtrapolationWarning, stacklevel=4)

    def describe(self) -> dict:
        return {"kind": "linear_fit", "mu0": self.mu0, "slope_s_m": self.slope_s_m,
                "v_min_m_s": self.v_min_m_s, "v_max_m_s": self.v_max_m_s, "source": self.source,
                "n_extrapolated": self.n_extrapolated}


class CoulombFriction:
    """Regularised Coulomb friction ``F_t = -mu(|v_t|) f v_t / sqrt(|v_t|^2 + v_reg^2)``.

    Parameters
    ----------
    mu : MuLaw
        Coefficient as a function of the sliding speed.
    regularisation_m_s : float
        ``v_reg`` [m/s]: below this sliding speed the force fades linearly to 0
        (no stick phase is modelled; the filament slides at line speed on every
        body of the winder, far above ``v_reg``).
    """

    def __init__(self, mu: MuLaw, *, regularisation_m_s: float = 1e-2) -> None:
        if not regularisation_m_s > 0:
            raise ValueError(f"regularisation_m_s must be positive, got {regularisation_m_s!r}")
        self.mu = mu
        self.v_reg = float(regularisation_m_s)

    def evaluate(self, f_n: np.ndarray, v_t: np.ndarray):
        """Friction force on the filament and its derivatives.

        Parameters
        ----------
        f_n : ndarray of shape (k,)
            Normal force magnitudes [N], ``>= 0``.
        v_t : ndarray of shape (k, 3)
            Tangential sliding velocity of the filament relative to the body [m/s].

        Returns
        -------
        F_t : ndarray of shape (k, 3)
            Friction force on the filament [N].
        dF_dv : ndarray of shape (k, 3, 3)
            ``dF_t / dv_t`` [N s/m] (``mu``'s speed dependence included).
        dF_dfn : ndarray of shape (k, 3)
            ``dF_t / df_n`` [-].
        """
        f_n = np.asarray(f_n, dtype=float)
        v_t = np.asarray(v_t, dtype=float)
        speed = np.sqrt(np.einsum("ki,ki->k", v_t, v_t))
        psi = np.sqrt(speed ** 2 + self.v_reg ** 2)
        mu, dmu = self.mu.evaluate(speed)
        unit = v_t / psi[:, None]
        F = -(mu * f_n)[:, None] * unit
        eye = np.eye(3)[None]
        d_unit = eye / psi[:, None, None] - np.einsum("ki,kj->kij", v_t, v_t) / psi[:, None, None] ** 3
        dir_speed = v_t / np.maximum(speed, 1e-300)[:, None]
        dF_dv = -(mu * f_n)[:, None, None] * d_unit \
            - (dmu * f_n)[:, None, None] * np.einsum("ki,kj->kij", unit, dir_speed)
        return F, dF_dv, -mu[:, None] * unit
