"""Agreement metrics between a reference and a comparison time history.

Every metric exists twice, on purpose and without duplicated arithmetic:

* a plain function (:func:`nrmse`, :func:`sprague_geers`, :func:`russell`,
  :func:`theil_u`, :func:`frechet_distance`) that does the computation and
  returns a float or a small frozen dataclass, and
* a small :class:`Metric` subclass that wraps the function behind one
  calling convention, listed by name in :data:`METRICS`, so that
  :func:`validation.score` and the command line can iterate over an
  interchangeable, extensible set.

Conventions shared by all series metrics
----------------------------------------
``reference`` is the measured (or trusted) series m(t), ``comparison`` the
computed one c(t); both are sampled at the same instants ``t_s`` (shape
``(n,)``, strictly increasing, [s]). Every average is a *time average* by the
trapezoid rule,

    <f> = 1 / (t[-1] - t[0]) * integral_{t[0]}^{t[-1]} f(t) dt ,

so results do not depend on the sampling rate or on uniform spacing. When
``t_s`` is omitted, unit spacing is assumed (the averages then equal the
trapezoid-weighted sample means). On a uniform grid this differs from plain
sample means only by the half weight of the two end samples, O(1/n).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, ClassVar, Mapping

import numpy as np

__all__ = [
    "NRMSE_NORMS",
    "SpragueGeers",
    "Russell",
    "TheilU",
    "nrmse",
    "sprague_geers",
    "russell",
    "theil_u",
    "frechet_distance",
    "resample_path",
    "Metric",
    "NRMSEMetric",
    "SpragueGeersMetric",
    "RussellMetric",
    "TheilMetric",
    "FrechetMetric",
    "METRICS",
    "register_metric",
]


# ---------------------------------------------------------------------------
# input checks and time averages
# ---------------------------------------------------------------------------

def _pair(reference, comparison, t_s):
    """Return float arrays (m, c, t) of equal shape ``(n,)``; ValueError otherwise."""
    m = np.asarray(reference, dtype=float)
    c = np.asarray(comparison, dtype=float)
    if m.ndim != 1 or c.ndim != 1:
        raise ValueError(f"`reference` and `comparison` must be 1-D, got shapes {m.shape} and {c.shape}")
    if m.shape != c.shape:
        raise ValueError(f"`reference` and `comparison` must have the same length, got {m.size} and {c.size}")
    if m.size < 2:
        raise ValueError(f"need at least 2 samples, got {m.size}")
    if t_s is None:
        t = np.arange(m.size, dtype=float)
    else:
        t = np.asarray(t_s, dtype=float)
        if t.shape != m.shape:
            raise ValueError(f"`t_s` must have shape {m.shape}, got {t.shape}")
        if not np.all(np.diff(t) > 0):
            raise ValueError("`t_s` must be strictly increasing")
    for name, a in (("reference", m), ("comparison", c), ("t_s", t)):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"`{name}` contains non-finite values")
    return m, c, t


def _time_mean(f: np.ndarray, t: np.ndarray) -> float:
    """Trapezoid time average of `f` over ``[t[0], t[-1]]``."""
    return float(np.trapezoid(f, t) / (t[-1] - t[0]))


def _energies(m, c, t):
    """Time averages psi_mm, psi_cc (Sprague & Geers notation)."""
    return _time_mean(m * m, t), _time_mean(c * c, t)


def _phase_error(m, c, t, psi_mm: float, psi_cc: float) -> float:
    """(1/pi) arccos(psi_mc / sqrt(psi_mm psi_cc)), evaluated stably.

    With unit-energy series m^ = m/sqrt(psi_mm), c^ = c/sqrt(psi_cc),
    <(m^ - c^)^2> = 2 - 2 cos(phi), so phi = 2 arcsin(sqrt(<(m^ - c^)^2>)/2):
    unlike arccos near 1 this keeps full precision for small phase errors.
    """
    if psi_mm == 0.0 or psi_cc == 0.0:
        raise ValueError("phase error undefined: a series is identically zero")
    d2 = max(_time_mean((m / np.sqrt(psi_mm) - c / np.sqrt(psi_cc)) ** 2, t), 0.0)
    return float(2.0 * np.arcsin(min(1.0, np.sqrt(d2) / 2.0)) / np.pi)


# ---------------------------------------------------------------------------
# plain functions
# ---------------------------------------------------------------------------

#: normalisation name -> (what it is, function of the reference and time)
NRMSE_NORMS: Mapping[str, tuple[str, Callable[[np.ndarray, np.ndarray], float]]] = {
    "range": ("max(m) - min(m)", lambda m, t: float(m.max() - m.min())),
    "std": ("time-weighted standard deviation of m",
            lambda m, t: float(np.sqrt(max(_time_mean((m - _time_mean(m, t)) ** 2, t), 0.0)))),
    "mean": ("|time mean of m|", lambda m, t: abs(_time_mean(m, t))),
    "rms": ("root mean square of m", lambda m, t: float(np.sqrt(_time_mean(m * m, t)))),
    "maxabs": ("max |m|", lambda m, t: float(np.abs(m).max())),
}


def nrmse(reference, comparison, *, t_s=None, norm: str = "range") -> float:
    """Normalised root-mean-square error, RMSE / N(m).

    Parameters
    ----------
    reference, comparison : array_like of shape (n,)
        Reference m and comparison c on the same instants, any unit.
    t_s : array_like of shape (n,), optional
        Sample times [s]; unit spacing if omitted. RMSE = sqrt(<(c - m)^2>)
        with the trapezoid time average.
    norm : {"range", "std", "mean", "rms", "maxabs"}
        The normaliser N(m), always computed from the *reference*: ``range``
        = max(m) - min(m) (usual for trajectories), ``std`` = time-weighted
        standard deviation, ``mean`` = |<m>| (unstable near zero mean),
        ``rms`` = sqrt(<m^2>), ``maxabs`` = max|m|.

    Returns
    -------
    float
        Dimensionless NRMSE >= 0.

    Raises
    ------
    ValueError
        Bad shapes, non-finite data, an unknown `norm` or a zero normaliser.
    """
    if norm not in NRMSE_NORMS:
        raise ValueError(f"`norm` must be one of {tuple(NRMSE_NORMS)}, got {norm!r}")
    m, c, t = _pair(reference, comparison, t_s)
    scale = NRMSE_NORMS[norm][1](m, t)
    if scale == 0.0:
        raise ValueError(f"NRMSE undefined: the reference {norm} ({NRMSE_NORMS[norm][0]}) is zero")
    return float(np.sqrt(_time_mean((c - m) ** 2, t)) / scale)


@dataclass(frozen=True)
class SpragueGeers:
    """Sprague & Geers (2004) magnitude, phase and comprehensive errors.

    Attributes
    ----------
    M : float
        Magnitude error sqrt(psi_cc/psi_mm) - 1; signed, > 0 when the
        comparison over-predicts; insensitive to phase.
    P : float
        Phase error (1/pi) arccos(psi_mc / sqrt(psi_mm psi_cc)) in [0, 1];
        insensitive to magnitude. For c = A m(t - tau) with m a sinusoid of
        frequency f over whole periods, P = 2 f tau.
    C : float
        Comprehensive error sqrt(M^2 + P^2).
    """

    M: float
    P: float
    C: float


def sprague_geers(reference, comparison, *, t_s=None) -> SpragueGeers:
    """Sprague–Geers M, P, C errors (2004 form) of `comparison` against `reference`.

    Parameters
    ----------
    reference, comparison : array_like of shape (n,)
        Measured m and computed c on the same instants.
    t_s : array_like of shape (n,), optional
        Sample times [s]; unit spacing if omitted.

    Returns
    -------
    SpragueGeers

    Notes
    -----
    psi_mm = <m^2>, psi_cc = <c^2>, psi_mc = <m c> (trapezoid time averages).
    This is the 2004 phase error; the 1984 Geers form sqrt(1 - cos) is not
    interchangeable with it. P is evaluated through the equivalent
    2 arcsin(|m^ - c^|/2) form (m^, c^ scaled to unit energy), which keeps
    full precision for small phase errors where arccos loses half the digits.

    References
    ----------
    Sprague, M. A. & Geers, T. L. (2004). A spectral-element method for
    modelling cavitation in transient fluid-structure interaction. Int. J.
    Numer. Meth. Eng. 60, 2467-2499. Schwer, L. E. (2007). Validation metrics
    for response histories. Engineering with Computers 23, 295-309.
    """
    m, c, t = _pair(reference, comparison, t_s)
    psi_mm, psi_cc = _energies(m, c, t)
    p_err = _phase_error(m, c, t, psi_mm, psi_cc)
    m_err = float(np.sqrt(psi_cc / psi_mm) - 1.0)
    return SpragueGeers(M=m_err, P=p_err, C=float(np.hypot(m_err, p_err)))


@dataclass(frozen=True)
class Russell:
    """Russell (1997) magnitude, phase and comprehensive errors.

    Attributes
    ----------
    RM : float
        sign(m_R) log10(1 + |m_R|), m_R = (psi_cc - psi_mm)/sqrt(psi_cc psi_mm);
        for c = A m, m_R = (A^2 - 1)/A. Symmetric in m and c up to sign.
    RP : float
        (1/pi) arccos(psi_mc / sqrt(psi_mm psi_cc)), in [0, 1].
    RC : float
        sqrt(pi/4 (RM^2 + RP^2)).
    """

    RM: float
    RP: float
    RC: float


def russell(reference, comparison, *, t_s=None) -> Russell:
    """Russell's error measures of `comparison` against `reference`.

    Parameters
    ----------
    reference, comparison : array_like of shape (n,)
    t_s : array_like of shape (n,), optional
        Sample times [s]; unit spacing if omitted.

    Returns
    -------
    Russell

    References
    ----------
    Russell, D. M. (1997). Error measures for comparing transient data.
    Proc. 68th Shock and Vibration Symposium, 175-198.
    """
    m, c, t = _pair(reference, comparison, t_s)
    psi_mm, psi_cc = _energies(m, c, t)
    rp = _phase_error(m, c, t, psi_mm, psi_cc)
    m_r = (psi_cc - psi_mm) / np.sqrt(psi_cc * psi_mm)
    rm = float(np.sign(m_r) * np.log10(1.0 + abs(m_r)))
    return Russell(RM=rm, RP=rp, RC=float(np.sqrt(np.pi / 4.0 * (rm * rm + rp * rp))))


@dataclass(frozen=True)
class TheilU:
    """Theil's inequality coefficient and the split of the mean square error.

    Attributes
    ----------
    U : float
        sqrt(<(c - m)^2>) / (sqrt(<c^2>) + sqrt(<m^2>)), in [0, 1]; 0 is a
        perfect match. For c = A m, U = |A - 1|/(A + 1).
    UM : float
        Bias proportion (c_bar - m_bar)^2 / MSE.
    US : float
        Variance proportion (sigma_c - sigma_m)^2 / MSE.
    UC : float
        Covariance proportion 2 (1 - r) sigma_c sigma_m / MSE, r the
        correlation coefficient. UM + US + UC = 1 (all NaN-free: when MSE = 0
        the split is reported as UM = US = UC = 0).
    """

    U: float
    UM: float
    US: float
    UC: float


def theil_u(reference, comparison, *, t_s=None) -> TheilU:
    """Theil's U with its bias / variance / covariance decomposition.

    Parameters
    ----------
    reference, comparison : array_like of shape (n,)
    t_s : array_like of shape (n,), optional
        Sample times [s]; unit spacing if omitted. Means, variances and the
        covariance are trapezoid time averages, so the split is exact:
        MSE = (c_bar - m_bar)^2 + (sigma_c - sigma_m)^2 + 2 (1 - r) sigma_c sigma_m.

    Returns
    -------
    TheilU

    References
    ----------
    Theil, H. (1966). Applied Economic Forecasting. North-Holland, ch. 2.
    """
    m, c, t = _pair(reference, comparison, t_s)
    mse = _time_mean((c - m) ** 2, t)
    denom = np.sqrt(_time_mean(c * c, t)) + np.sqrt(_time_mean(m * m, t))
    if denom == 0.0:
        raise ValueError("Theil U undefined: both series are identically zero")
    u = float(np.sqrt(mse) / denom)
    if mse == 0.0:
        return TheilU(U=0.0, UM=0.0, US=0.0, UC=0.0)
    m_bar, c_bar = _time_mean(m, t), _time_mean(c, t)
    var_m = max(_time_mean((m - m_bar) ** 2, t), 0.0)
    var_c = max(_time_mean((c - c_bar) ** 2, t), 0.0)
    cov = _time_mean((m - m_bar) * (c - c_bar), t)
    s_m, s_c = np.sqrt(var_m), np.sqrt(var_c)
    # 2 (1 - r) s_c s_m = 2 (s_c s_m - cov): no division by a zero sigma
    return TheilU(U=u, UM=float((c_bar - m_bar) ** 2 / mse), US=float((s_c - s_m) ** 2 / mse),
                  UC=float(2.0 * (s_c * s_m - cov) / mse))


def resample_path(path, n_points: int) -> np.ndarray:
    """Resample a polyline to `n_points` points equally spaced in arc length.

    Parameters
    ----------
    path : array_like of shape (n, d)
        Vertices in order, any length unit (e.g. [m]).
    n_points : int
        Number of output points (>= 2), first and last vertex kept.

    Returns
    -------
    ndarray of shape (n_points, d)
        Points on the polyline (linear interpolation between vertices).
    """
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[0] < 2:
        raise ValueError(f"a path must have shape (n >= 2, d), got {p.shape}")
    if n_points < 2:
        raise ValueError(f"`n_points` must be >= 2, got {n_points}")
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate(([0.0], np.cumsum(seg)))
    if s[-1] == 0.0:
        raise ValueError("a path has zero length")
    keep = np.concatenate(([True], seg > 0))  # drop repeated vertices: np.interp needs increasing s
    s, p = s[keep], p[keep]
    s_new = np.linspace(0.0, s[-1], n_points)
    return np.column_stack([np.interp(s_new, s, p[:, k]) for k in range(p.shape[1])])


def frechet_distance(reference_path, comparison_path, *, n_points: int | None = 2000) -> float:
    """Discrete Fréchet distance between two paths, after dense resampling.

    Parameters
    ----------
    reference_path, comparison_path : array_like of shape (n, d) and (k, d)
        Polylines in the same length unit (e.g. [m]); d = 2 for camera-plane
        paths. Order matters (the Fréchet distance respects direction).
    n_points : int or None, default 2000
        Each path is first resampled to this many points equally spaced in
        arc length (see :func:`resample_path`); ``None`` uses the vertices as
        given. The discrete distance d_dF brackets the continuous one d_F:
        d_F <= d_dF <= d_F + max(h_1, h_2) with h the longest edge of each
        sampled path (Eiter & Mannila 1994), so dense resampling makes the
        result a property of the geometry rather than of how it was sampled.

    Returns
    -------
    float
        Distance in the unit of the inputs.

    Notes
    -----
    Dynamic programming ca(i, j) = max(d(p_i, q_j), min(ca(i-1, j),
    ca(i-1, j-1), ca(i, j-1))), evaluated one anti-diagonal i + j = const at
    a time: each diagonal depends only on the two before it, so the sweep is
    vectorised over the diagonal and keeps O(n + k) memory (three diagonals
    and no distance matrix), with the same floating-point operations as the
    textbook recursion.

    References
    ----------
    Eiter, T. & Mannila, H. (1994). Computing discrete Fréchet distance.
    Tech. Rep. CD-TR 94/64, TU Wien.
    """
    p = np.asarray(reference_path, dtype=float)
    q = np.asarray(comparison_path, dtype=float)
    for name, a in (("reference_path", p), ("comparison_path", q)):
        if a.ndim != 2 or a.shape[0] < 1:
            raise ValueError(f"`{name}` must have shape (n, d), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"`{name}` contains non-finite values")
    if p.shape[1] != q.shape[1]:
        raise ValueError(f"paths must have the same dimension, got {p.shape[1]} and {q.shape[1]}")
    if n_points is not None:
        p, q = resample_path(p, n_points), resample_path(q, n_points)
    n, k = p.shape[0], q.shape[0]
    # Diagonal arrays hold cell (i, d - i) at index i + 1; index 0 is a
    # permanent inf sentinel for i = -1, and cells off the grid stay inf.
    prev2 = np.full(n + 1, np.inf)
    prev1 = np.full(n + 1, np.inf)
    prev1[1] = np.linalg.norm(p[0] - q[0])
    for d in range(1, n + k - 1):
        lo, hi = max(0, d - k + 1), min(d, n - 1)
        dist = np.linalg.norm(p[lo:hi + 1] - q[d - np.arange(lo, hi + 1)], axis=1)
        up, left, diag = prev1[lo:hi + 1], prev1[lo + 1:hi + 2], prev2[lo:hi + 1]
        cur = np.full(n + 1, np.inf)
        cur[lo + 1:hi + 2] = np.maximum(dist, np.minimum(np.minimum(up, diag), left))
        prev2, prev1 = prev1, cur
    return float(prev1[n])


# ---------------------------------------------------------------------------
# metric classes and registry
# ---------------------------------------------------------------------------

class Metric:
    """Base class of the interchangeable agreement metrics in :data:`METRICS`.

    Rules for a subclass:

    1. Class attributes ``name`` (registry key, kebab-case), ``keys`` (the
       names of the values it returns, in order) and ``kind``: ``"series"``
       for two scalar series on common instants, ``"path"`` for two
       polylines of shape (n, d).
    2. Options are keyword-only constructor arguments, validated there
       (raise ``ValueError`` naming the argument). ``options()`` returns them
       for provenance.
    3. ``evaluate(reference, comparison, *, t_s=None)`` returns a dict
       ``{key: float}`` with exactly ``keys``; it raises ``ValueError`` when
       the metric is undefined for the data (e.g. a zero-energy reference);
       callers record that instead of reporting NaN.
    4. The arithmetic lives in a plain function of this module (or of
       ``_iso18571``); the class only adapts it.
    """

    name: ClassVar[str] = ""
    keys: ClassVar[tuple[str, ...]] = ()
    kind: ClassVar[str] = "series"

    def options(self) -> dict[str, object]:
        """The constructor options of this instance (for provenance)."""
        return {}

    def evaluate(self, reference, comparison, *, t_s=None) -> dict[str, float]:
        raise NotImplementedError


#: metric name -> class; extend with :func:`register_metric`
METRICS: dict[str, type[Metric]] = {}


def register_metric(cls: type[Metric]) -> type[Metric]:
    """Class decorator: add a :class:`Metric` subclass to :data:`METRICS`."""
    if not (isinstance(cls, type) and issubclass(cls, Metric)) or not cls.name or not cls.keys:
        raise TypeError(f"{cls!r} must be a Metric subclass with `name` and `keys`")
    if cls.kind not in ("series", "path"):
        raise TypeError(f"{cls.__name__}.kind must be 'series' or 'path', got {cls.kind!r}")
    METRICS[cls.name] = cls
    return cls


@register_metric
class NRMSEMetric(Metric):
    """NRMSE with a stated normalisation (see :func:`nrmse`)."""

    name = "nrmse"
    keys = ("nrmse",)

    def __init__(self, *, norm: str = "range") -> None:
        if norm not in NRMSE_NORMS:
            raise ValueError(f"`norm` must be one of {tuple(NRMSE_NORMS)}, got {norm!r}")
        self.norm = norm

    def options(self) -> dict[str, object]:
        return {"norm": self.norm, "norm_definition": NRMSE_NORMS[self.norm][0]}

    def evaluate(self, reference, comparison, *, t_s=None) -> dict[str, float]:
        return {"nrmse": nrmse(reference, comparison, t_s=t_s, norm=self.norm)}


@register_metric
class SpragueGeersMetric(Metric):
    """Sprague–Geers M, P, C (see :func:`sprague_geers`)."""

    name = "sprague-geers"
    keys = ("M", "P", "C")

    def evaluate(self, reference, comparison, *, t_s=None) -> dict[str, float]:
        r = sprague_geers(reference, comparison, t_s=t_s)
        return {"M": r.M, "P": r.P, "C": r.C}


@register_metric
class RussellMetric(Metric):
    """Russell RM, RP, RC (see :func:`russell`)."""

    name = "russell"
    keys = ("RM", "RP", "RC")

    def evaluate(self, reference, comparison, *, t_s=None) -> dict[str, float]:
        r = russell(reference, comparison, t_s=t_s)
        return {"RM": r.RM, "RP": r.RP, "RC": r.RC}


@register_metric
class TheilMetric(Metric):
    """Theil U and its UM, US, UC split (see :func:`theil_u`)."""

    name = "theil"
    keys = ("U", "UM", "US", "UC")

    def evaluate(self, reference, comparison, *, t_s=None) -> dict[str, float]:
        r = theil_u(reference, comparison, t_s=t_s)
        return {"U": r.U, "UM": r.UM, "US": r.US, "UC": r.UC}


@register_metric
class FrechetMetric(Metric):
    """Discrete Fréchet distance of two paths (see :func:`frechet_distance`)."""

    name = "frechet"
    keys = ("frechet",)
    kind = "path"

    def __init__(self, *, n_points: int | None = 2000) -> None:
        if n_points is not None and (int(n_points) != n_points or n_points < 2):
            raise ValueError(f"`n_points` must be an integer >= 2 or None, got {n_points!r}")
        self.n_points = n_points

    def options(self) -> dict[str, object]:
        return {"n_points": self.n_points}

    def evaluate(self, reference, comparison, *, t_s=None) -> dict[str, float]:
        return {"frechet": frechet_distance(reference, comparison, n_points=self.n_points)}
