"""Numerical uncertainty (GCI) and the ASME V&V 20 validation statement.

* :func:`grid_convergence` — Richardson extrapolation and the grid
  convergence index of Celik et al. (2008) from three (or two) solutions at
  refinement levels h (grid spacing or time step).
* :func:`input_uncertainty_from_sensitivities`,
  :func:`input_uncertainty_from_samples` — u_input by first-order
  propagation or Monte Carlo (JCGM 101).
* :func:`experimental_uncertainty` — u_D from event statistics (type A)
  and calibration terms (type B).
* :func:`validation_statement` — E = S - D, u_val, E +- k u_val and its text.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

__all__ = ["GridConvergence", "grid_convergence", "InputUncertainty",
           "input_uncertainty_from_sensitivities", "input_uncertainty_from_samples",
           "experimental_uncertainty", "ValidationStatement", "validation_statement"]


# ---------------------------------------------------------------------------
# GCI
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class GridConvergence:
    """Result of :func:`grid_convergence` (Celik et al. 2008 notation).

    Attributes
    ----------
    phi : tuple of float
        Solutions, finest first (phi_1, phi_2[, phi_3]), in the QoI unit.
    h : tuple of float
        Refinement levels, finest (smallest) first, e.g. Delta t [s].
    r21, r32 : float
        Refinement ratios h2/h1, h3/h2 (r32 NaN with two solutions).
    p : float
        Apparent (observed) order; with two solutions the given formal order.
    oscillatory : bool
        True when eps32/eps21 < 0 (oscillatory convergence, s = -1).
    phi_ext : float
        Richardson-extrapolated value (r21^p phi_1 - phi_2)/(r21^p - 1).
    e_a : float
        Approximate relative error |(phi_1 - phi_2)/phi_1|.
    e_ext : float
        Extrapolated relative error |(phi_ext - phi_1)/phi_ext|.
    gci_fine : float
        GCI_fine^21 = Fs e_a / (r21^p - 1), relative (0.022 = 2.2 %).
    gci_coarse : float
        GCI^32 = Fs e_a^32 / (r32^p - 1) (NaN with two solutions).
    asymptotic_ratio : float
        GCI^32 / (r21^p GCI^21); close to 1 in the asymptotic range.
    safety_factor : float
        Fs used (1.25 for three solutions, 3 for two).
    u_num : float
        Standard numerical uncertainty GCI_fine |phi_1| / coverage, in the
        QoI unit, with ``coverage`` the factor the caller chose (default 2:
        the GCI read as an expanded, ~95 % uncertainty; this conversion is a
        convention, not fixed by V&V 20, and is reported with the value).
    coverage : float
    status : str
        ``"ok"``, ``"warning"`` (oscillatory convergence, p far from the
        formal order, ratio far from 1) or ``"failed"`` (p undefined).
    message : str
    n_iterations : int
        Fixed-point iterations for p.
    """

    phi: tuple[float, ...]
    h: tuple[float, ...]
    r21: float
    r32: float
    p: float
    oscillatory: bool
    phi_ext: float
    e_a: float
    e_ext: float
    gci_fine: float
    gci_coarse: float
    asymptotic_ratio: float
    safety_factor: float
    u_num: float
    coverage: float
    status: str
    message: str
    n_iterations: int = field(default=0)

    @property
    def success(self) -> bool:
        return self.status != "failed"


def _apparent_order(eps21: float, eps32: float, r21: float, r32: float, *, tol: float,
                    max_iter: int) -> tuple[float, int, bool]:
    """Fixed-point iteration p = |ln|eps32/eps21| + q(p)| / ln r21 (Celik eqs. 3-4)."""
    s = math.copysign(1.0, eps32 / eps21)
    ln_ratio = math.log(abs(eps32 / eps21))
    p = abs(ln_ratio) / math.log(r21)
    for it in range(1, max_iter + 1):
        q = math.log((r21 ** p - s) / (r32 ** p - s))
        p_new = abs(ln_ratio + q) / math.log(r21)
        if abs(p_new - p) <= tol * max(1.0, p):
            return p_new, it, True
        p = p_new
    return p, max_iter, False


def grid_convergence(phi: Sequence[float], h: Sequence[float], *, formal_order: float | None = None,
                     safety_factor: float | None = None, coverage: float = 2.0, tol: float = 1e-12,
                     max_iter: int = 200) -> GridConvergence:
    """Richardson extrapolation and GCI from solutions at refinement levels `h`.

    Parameters
    ----------
    phi : sequence of 3 (or 2) floats
        The quantity of interest from the finest, medium[, coarse] runs.
    h : sequence of the same length
        Representative spacing of each run (grid size, or time step [s]),
        strictly increasing from fine to coarse. For a 2-D grid of N cells,
        h = (1/N)^(1/2).
    formal_order : float, optional
        The scheme's formal order. Required with two solutions (p is then
        not observed and Fs = 3); with three it is only used to flag an
        observed p far from it.
    safety_factor : float, optional
        Fs; default 1.25 for three solutions, 3 for two.
    coverage : float, default 2
        Divisor turning the GCI (an expanded uncertainty) into the standard
        u_num.
    tol, max_iter :
        Fixed-point iteration control for p.

    Returns
    -------
    GridConvergence
        ``status="failed"`` (NaN fields) when p is undefined: a zero
        difference between solutions or non-convergent iteration.

    Notes
    -----
    Assumes the solutions are in (or near) the asymptotic range, error
    ~ C h^p; the asymptotic ratio and the comparison of p with the formal
    order are the checks. Monotone (s = +1) and oscillatory (s = -1)
    convergence use the same formulas with s = sign(eps32/eps21).

    References
    ----------
    Celik, I. B., Ghia, U., Roache, P. J., Freitas, C. J., Coleman, H. &
    Raad, P. E. (2008). Procedure for estimation and reporting of
    uncertainty due to discretization in CFD applications. J. Fluids Eng.
    130, 078001. Roache, P. J. (1994). J. Fluids Eng. 116, 405-413.
    """
    phi_t = tuple(float(v) for v in phi)
    h_t = tuple(float(v) for v in h)
    if len(phi_t) not in (2, 3) or len(h_t) != len(phi_t):
        raise ValueError(f"`phi` and `h` must both have 2 or 3 entries, got {len(phi_t)} and {len(h_t)}")
    if not all(math.isfinite(v) for v in phi_t + h_t):
        raise ValueError("`phi` and `h` must be finite")
    if not (h_t[0] > 0.0 and all(b > a for a, b in zip(h_t, h_t[1:]))):
        raise ValueError(f"`h` must be positive and increase from fine to coarse, got {h_t}")
    if len(phi_t) == 2 and formal_order is None:
        raise ValueError("two solutions need `formal_order` (p cannot be observed)")
    if formal_order is not None and not formal_order > 0.0:
        raise ValueError(f"`formal_order` must be positive, got {formal_order}")
    if not coverage > 0.0:
        raise ValueError(f"`coverage` must be positive, got {coverage}")
    fs = safety_factor if safety_factor is not None else (1.25 if len(phi_t) == 3 else 3.0)
    if not fs >= 1.0:
        raise ValueError(f"`safety_factor` must be >= 1, got {fs}")
    nan = math.nan
    r21 = h_t[1] / h_t[0]
    r32 = h_t[2] / h_t[1] if len(h_t) == 3 else nan
    eps21 = phi_t[1] - phi_t[0]
    base = dict(phi=phi_t, h=h_t, r21=r21, r32=r32, safety_factor=fs, coverage=coverage)

    def failed(why: str, it: int = 0) -> GridConvergence:
        return GridConvergence(**base, p=nan, oscillatory=False, phi_ext=nan, e_a=nan, e_ext=nan,
                               gci_fine=nan, gci_coarse=nan, asymptotic_ratio=nan, u_num=nan,
                               status="failed", message=why, n_iterations=it)

    if phi_t[0] == 0.0:
        return failed("relative errors undefined: the finest solution phi_1 is zero")
    notes: list[str] = []
    oscillatory = False
    it = 0
    if len(phi_t) == 3:
        eps32 = phi_t[2] - phi_t[1]
        if eps21 == 0.0 or eps32 == 0.0:
            return failed("apparent order undefined: two successive solutions are equal")
        oscillatory = eps32 / eps21 < 0.0
        p, it, converged = _apparent_order(eps21, eps32, r21, r32, tol=tol, max_iter=max_iter)
        if not converged or not p > 0.0:
            return failed(f"fixed-point iteration for p did not converge (last p = {p:.4g})", it)
        if oscillatory:
            notes.append("oscillatory convergence (eps32/eps21 < 0)")
        if formal_order is not None and abs(p - formal_order) > 0.25 * formal_order:
            notes.append(f"observed order {p:.3g} is far from the formal order {formal_order:g}: "
                         "refine until they agree")
    else:
        p = float(formal_order)
    rp = r21 ** p
    phi_ext = (rp * phi_t[0] - phi_t[1]) / (rp - 1.0)
    e_a = abs(eps21 / phi_t[0])
    e_ext = abs((phi_ext - phi_t[0]) / phi_ext) if phi_ext != 0.0 else nan
    gci_fine = fs * e_a / (rp - 1.0)
    gci_coarse = ratio = nan
    if len(phi_t) == 3:
        if phi_t[1] == 0.0:
            notes.append("GCI32 undefined: phi_2 is zero")
        else:
            gci_coarse = fs * abs((phi_t[2] - phi_t[1]) / phi_t[1]) / (r32 ** p - 1.0)
            ratio = gci_coarse / (rp * gci_fine)
            if abs(ratio - 1.0) > 0.1:
                notes.append(f"asymptotic ratio GCI32/(r21^p GCI21) = {ratio:.3g}, not close to 1")
    return GridConvergence(**base, p=p, oscillatory=oscillatory, phi_ext=phi_ext, e_a=e_a, e_ext=e_ext,
                           gci_fine=gci_fine, gci_coarse=gci_coarse, asymptotic_ratio=ratio,
                           u_num=gci_fine * abs(phi_t[0]) / coverage,
                           status="warning" if notes else "ok", message="; ".join(notes), n_iterations=it)


# ---------------------------------------------------------------------------
# input and experimental uncertainty
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class InputUncertainty:
    """Standard uncertainty of the simulation result due to its inputs.

    Attributes
    ----------
    u : float
        u_input in the QoI unit.
    method : str
        ``"sensitivity"`` (first-order propagation) or ``"monte-carlo"``.
    contributions : Mapping[str, float]
        Sensitivity method: parameter -> |c_i| u_i (their root sum square
        is u). Monte Carlo: empty.
    n_samples : int
        Monte Carlo: model evaluations; sensitivity: parameters.
    standard_error : float
        Monte Carlo: approximate standard error of u, u / sqrt(2 (n - 1));
        0 for the sensitivity method.
    mean : float
        Monte Carlo: sample mean of the outputs; NaN for sensitivities.
    """

    u: float
    method: str
    contributions: Mapping[str, float]
    n_samples: int
    standard_error: float
    mean: float


def input_uncertainty_from_sensitivities(sensitivities: Mapping[str, float],
                                         uncertainties: Mapping[str, float]) -> InputUncertainty:
    """u_input^2 = sum_i (dS/dx_i u_{x_i})^2, inputs uncorrelated.

    Parameters
    ----------
    sensitivities : mapping parameter -> dS/dx_i
        Sensitivity coefficients (QoI unit per parameter unit), e.g. from
        central finite differences of simulation runs.
    uncertainties : mapping parameter -> u_{x_i}
        Standard uncertainties of the parameters (parameter unit), same keys.

    Returns
    -------
    InputUncertainty

    Notes
    -----
    First-order (linear) propagation for uncorrelated inputs (GUM eq. 10);
    valid while S is close to linear over +-u_{x_i}. Use Monte Carlo
    otherwise.
    """
    if set(sensitivities) != set(uncertainties) or not sensitivities:
        raise ValueError(f"`sensitivities` and `uncertainties` need the same non-empty keys, got "
                         f"{sorted(sensitivities)} and {sorted(uncertainties)}")
    contrib = {}
    for name in sensitivities:
        c, u = float(sensitivities[name]), float(uncertainties[name])
        if not (math.isfinite(c) and math.isfinite(u) and u >= 0.0):
            raise ValueError(f"parameter {name!r}: need a finite sensitivity and u >= 0, got {c}, {u}")
        contrib[name] = abs(c) * u
    u_tot = math.sqrt(sum(v * v for v in contrib.values()))
    return InputUncertainty(u=u_tot, method="sensitivity", contributions=contrib,
                            n_samples=len(contrib), standard_error=0.0, mean=math.nan)


def input_uncertainty_from_samples(outputs: Sequence[float]) -> InputUncertainty:
    """u_input as the sample standard deviation of Monte Carlo model outputs.

    Parameters
    ----------
    outputs : array_like of shape (n,)
        The QoI from n >= 2 simulations with inputs drawn from their
        distributions (JCGM 101); the runs are the caller's.

    Returns
    -------
    InputUncertainty
        ``standard_error`` u / sqrt(2 (n - 1)) (exact for normal outputs)
        tells whether n was large enough.
    """
    y = np.asarray(outputs, dtype=float)
    if y.ndim != 1 or y.size < 2 or not np.all(np.isfinite(y)):
        raise ValueError(f"`outputs` must be >= 2 finite values, got shape {y.shape}")
    u = float(np.std(y, ddof=1))
    return InputUncertainty(u=u, method="monte-carlo", contributions={}, n_samples=int(y.size),
                            standard_error=u / math.sqrt(2.0 * (y.size - 1)), mean=float(y.mean()))


def experimental_uncertainty(*, sd: float = 0.0, n: int = 1,
                             systematic: Mapping[str, float] | None = None) -> float:
    """u_D = sqrt((sd/sqrt(n))^2 + sum of systematic (type B) u^2).

    Parameters
    ----------
    sd : float
        Sample standard deviation of single observations (type A), e.g. of
        single-event gap durations [s].
    n : int
        Number of pooled observations (events).
    systematic : mapping name -> standard uncertainty, optional
        Type B terms in the QoI unit (camera clock, exposure, calibration).

    Returns
    -------
    float
        u_D in the QoI unit. All terms are assumed independent.
    """
    if not (sd >= 0.0 and math.isfinite(sd)) or int(n) != n or n < 1:
        raise ValueError(f"need sd >= 0 and an integer n >= 1, got sd={sd}, n={n}")
    terms = [sd / math.sqrt(n)]
    for name, u in (systematic or {}).items():
        if not (u >= 0.0 and math.isfinite(u)):
            raise ValueError(f"systematic term {name!r} must be a finite u >= 0, got {u}")
        terms.append(float(u))
    return math.sqrt(sum(t * t for t in terms))


# ---------------------------------------------------------------------------
# V&V 20
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class ValidationStatement:
    """ASME V&V 20 validation comparison at one validation point.

    Attributes
    ----------
    quantity, unit : str
    S, D : float
        Simulation result and experimental value.
    E : float
        Comparison error S - D.
    u_num, u_input, u_D : float
        Standard uncertainties: numerical (solution verification), input
        parameters, experimental data.
    u_val : float
        sqrt(u_num^2 + u_input^2 + u_D^2) (independent sources).
    k : float
        Coverage factor of the interval.
    interval : tuple of float
        (E - k u_val, E + k u_val): the model error delta_model lies in it
        at the chosen coverage.
    resolved : bool
        |E| > k u_val: the comparison resolves a model error of known sign.
    sources : Mapping[str, str]
        How each uncertainty was obtained.
    status, message : str
    """

    quantity: str
    unit: str
    S: float
    D: float
    E: float
    u_num: float
    u_input: float
    u_D: float
    u_val: float
    k: float
    interval: tuple[float, float]
    resolved: bool
    sources: Mapping[str, str]
    status: str
    message: str

    def text(self) -> str:
        """The statement in words, for reports."""
        u = f" {self.unit}" if self.unit else ""
        f = lambda v: f"{v:.4g}{u}"  # noqa: E731
        lines = [
            f"V&V 20 validation statement for {self.quantity or 'the quantity of interest'}:",
            f"  S = {f(self.S)} (simulation), D = {f(self.D)} (experiment), E = S - D = {f(self.E)}",
            f"  u_num = {f(self.u_num)}, u_input = {f(self.u_input)}, u_D = {f(self.u_D)}"
            f" -> u_val = {f(self.u_val)}",
            f"  model error delta_model in E +- {self.k:g} u_val = [{f(self.interval[0])}, {f(self.interval[1])}]",
        ]
        if self.resolved:
            sign = "over" if self.E > 0 else "under"
            lines.append(f"  |E| > {self.k:g} u_val: the model {sign}-predicts by about {f(abs(self.E))}; "
                         "this error is resolved by the validation.")
        else:
            lines.append(f"  |E| <= {self.k:g} u_val: any model error is within the validation "
                         "uncertainty and is not resolved.")
        for name, how in self.sources.items():
            lines.append(f"  {name}: {how}")
        lines.append("  (V&V 20 evaluates a validation point; adequacy for the intended use is judged "
                     "against accuracy requirements set beforehand.)")
        return "\n".join(lines)


def validation_statement(simulated: float, measured: float, *, u_num: float, u_input: float, u_D: float,
                         k: float = 2.0, quantity: str = "", unit: str = "",
                         sources: Mapping[str, str] | None = None) -> ValidationStatement:
    """ASME V&V 20 comparison E = S - D with u_val and the interval E +- k u_val.

    Parameters
    ----------
    simulated, measured : float
        S and D at the validation point, in `unit`.
    u_num, u_input, u_D : float
        Standard uncertainties >= 0 in `unit` (e.g. ``GridConvergence.u_num``,
        ``InputUncertainty.u``, :func:`experimental_uncertainty`).
    k : float, default 2
        Coverage factor (about 95 % if the combined error is roughly normal).
    quantity, unit : str
        Name and unit for the statement.
    sources : mapping, optional
        How each term was obtained (e.g. ``{"u_num": "dt GCI, p = 1.98"}``).

    Returns
    -------
    ValidationStatement

    Notes
    -----
    Assumes the three error sources are independent (no covariance terms)
    and that S and D refer to the same quantity processed the same way
    (e.g. the same camera model applied to the simulation).

    References
    ----------
    ASME V&V 20-2009 (R2021), Standard for verification and validation in
    computational fluid dynamics and heat transfer, sections 1-2.
    """
    vals = dict(simulated=simulated, measured=measured, u_num=u_num, u_input=u_input, u_D=u_D, k=k)
    for name, v in vals.items():
        if not math.isfinite(float(v)):
            raise ValueError(f"`{name}` must be finite, got {v}")
    for name in ("u_num", "u_input", "u_D"):
        if vals[name] < 0.0:
            raise ValueError(f"`{name}` must be >= 0, got {vals[name]}")
    if not k > 0.0:
        raise ValueError(f"`k` must be positive, got {k}")
    e = float(simulated) - float(measured)
    u_val = math.sqrt(u_num ** 2 + u_input ** 2 + u_D ** 2)
    resolved = abs(e) > k * u_val
    notes = []
    if u_val == 0.0:
        notes.append("u_val is zero: no uncertainty was supplied")
    return ValidationStatement(quantity=quantity, unit=unit, S=float(simulated), D=float(measured), E=e,
                               u_num=float(u_num), u_input=float(u_input), u_D=float(u_D), u_val=u_val,
                               k=float(k), interval=(e - k * u_val, e + k * u_val), resolved=resolved,
                               sources=dict(sources or {}), status="warning" if notes else "ok",
                               message="; ".join(notes))
