"""Time alignment of a simulation with footage: a common clock for both.

Convention (used everywhere in :mod:`validation`): the camera clock ``t_cam``
and the simulation clock ``t_sim`` are related by

    t_sim = a + b * t_cam,

with ``a = Alignment.offset_s`` and ``b = Alignment.drift`` (``b = 1`` unless a
drift was fitted). A camera frame stamped ``t_cam`` therefore shows what the
simulation computed at ``t_sim``.

Three estimators, behind the :data:`ALIGNERS` registry:

``xcorr``
    Sub-sample cross-correlation of one scalar signal seen by both (a filament
    station position, a vane angle, a gap function). A coarse masked,
    normalised FFT correlation on the camera frame grid finds the peak; the
    lag is then refined by continuous maximisation (bounded scalar optimiser)
    of the Pearson correlation between the camera samples and the
    band-limited simulation, which is interpolated by a cubic spline and,
    when an exposure time is given, box-filtered over the exposure exactly
    (difference of the spline's antiderivative). Non-uniform time stamps and
    gaps in the camera record are handled because the refinement works on
    the real camera samples.
``events``
    Matching of event instants (reversals, contact starts/ends) seen by both;
    offset by (weighted) least squares on the matched pairs.
``events-drift``
    As ``events`` and a clock drift ``b`` fitted by weighted least squares,
    with the 2x2 covariance of ``(a, b)``.

Every estimator returns an :class:`Alignment`, which is falsy when the
estimate could not be made (too little overlap, flat signal, ambiguous peak,
too few matched events); the reason is in ``status`` and ``message``.
Nothing here raises for data that merely do not allow an estimate; bad
*options* raise :class:`~filwind.UserError` naming the argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize_scalar

from filwind import UserError

__all__ = [
    "Alignment", "AlignmentData", "Aligner", "XcorrAligner", "EventAligner",
    "EventDriftAligner", "ALIGNERS", "align_xcorr", "align_events", "resample",
    "exposed_signal",
]


@dataclass(frozen=True)
class Alignment:
    """Result of a time alignment; falsy when it could not be estimated.

    Attributes
    ----------
    method : str
        Registry name of the estimator (``xcorr``, ``events``, ``events-drift``).
    status : str
        ``"ok"`` or a failure code (``"no_overlap"``, ``"too_short"``,
        ``"flat"``, ``"weak"``, ``"ambiguous"``, ``"at_bound"``,
        ``"too_few_events"``).
    message : str
        What was found, or why no estimate could be made.
    offset_s : float
        ``a`` in ``t_sim = a + b t_cam`` [s]; NaN on failure.
    u_offset_s : float
        Standard uncertainty of ``offset_s`` [s]; NaN on failure.
    drift : float
        ``b`` (dimensionless); 1 unless fitted.
    u_drift : float
        Standard uncertainty of ``drift``; 0 when not fitted.
    cov : tuple of tuple of float
        Covariance of ``(a [s], b)``, 2x2; for offset-only estimators
        ``((u_a**2, 0), (0, 0))``.
    correlation : float
        Peak Pearson correlation (``xcorr``) or NaN.
    residual_rms : float
        RMS residual after alignment, in the signal's unit (``xcorr``) or in
        seconds (event methods).
    n_used : int
        Camera samples (``xcorr``) or matched event pairs used.
    overlap_s : float
        Duration of camera time covered by both records after alignment [s].
    n_evaluations : int
        Work counter: correlation evaluations (``xcorr``) or candidate offsets
        tried (event methods).
    """

    method: str
    status: str
    message: str
    offset_s: float = math.nan
    u_offset_s: float = math.nan
    drift: float = 1.0
    u_drift: float = 0.0
    cov: tuple[tuple[float, float], tuple[float, float]] = ((math.nan, 0.0), (0.0, 0.0))
    correlation: float = math.nan
    residual_rms: float = math.nan
    n_used: int = 0
    overlap_s: float = 0.0
    n_evaluations: int = 0

    @property
    def success(self) -> bool:
        """True when an estimate was made."""
        return self.status == "ok"

    def __bool__(self) -> bool:
        return self.success

    def to_sim_time(self, t_cam: np.ndarray | float) -> np.ndarray:
        """Map camera time stamps [s] to simulation time [s]."""
        return self.offset_s + self.drift * np.asarray(t_cam, dtype=float)

    def to_cam_time(self, t_sim: np.ndarray | float) -> np.ndarray:
        """Map simulation times [s] to camera time [s]."""
        return (np.asarray(t_sim, dtype=float) - self.offset_s) / self.drift

    def summary(self) -> dict:
        """Plain-dict view for JSON and CSV output."""
        return {
            "method": self.method, "status": self.status, "message": self.message,
            "offset_s": self.offset_s, "u_offset_s": self.u_offset_s,
            "drift": self.drift, "u_drift": self.u_drift,
            "cov_ab": [list(r) for r in self.cov], "correlation": self.correlation,
            "residual_rms": self.residual_rms, "n_used": self.n_used,
            "overlap_s": self.overlap_s, "n_evaluations": self.n_evaluations,
        }


def _failed(method: str, status: str, message: str, **extra) -> Alignment:
    return Alignment(method=method, status=status, message=message, **extra)


# --------------------------------------------------------------------------
# signals on a common time base
# --------------------------------------------------------------------------

def _clean(t, y, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Finite samples of (t, y), sorted by time, duplicates averaged out."""
    t = np.asarray(t, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if t.shape != y.shape:
        raise UserError(f"time and value arrays differ in length ({t.size} != {y.size})",
                        field=name)
    keep = np.isfinite(t) & np.isfinite(y)
    t, y = t[keep], y[keep]
    order = np.argsort(t, kind="stable")
    t, y = t[order], y[order]
    if t.size > 1:
        uniq, inv = np.unique(t, return_inverse=True)
        if uniq.size != t.size:
            y = np.bincount(inv, weights=y) / np.bincount(inv)
            t = uniq
    return t, y


def resample(t: np.ndarray, y: np.ndarray, t_new: np.ndarray, *,
             max_gap_s: float | None = None) -> np.ndarray:
    """Resample ``y(t)`` onto ``t_new`` by linear interpolation.

    Parameters
    ----------
    t, y : (n,) array
        Sample times [s] (any order, NaN samples ignored) and values.
    t_new : (m,) array
        Times of the common time base [s].
    max_gap_s : float, optional
        Do not interpolate across a gap between finite samples longer than
        this [s] (a dropped-frame run in a track); those points become NaN.

    Returns
    -------
    (m,) array
        Resampled values; NaN outside ``[t.min(), t.max()]`` and inside gaps.
    """
    t, y = _clean(t, y, "y")
    t_new = np.asarray(t_new, dtype=float)
    out = np.full(t_new.shape, np.nan)
    if t.size == 0:
        return out
    eps = 1e-9 * max(abs(t[0]), abs(t[-1]), t[-1] - t[0])   # stamps equal up to rounding
    inside = (t_new >= t[0] - eps) & (t_new <= t[-1] + eps)
    out[inside] = np.interp(t_new[inside], t, y)
    if max_gap_s is not None and t.size > 1:
        idx = np.clip(np.searchsorted(t, t_new, side="right"), 1, t.size - 1)
        too_far = (t[idx] - t[idx - 1]) > max_gap_s
        exact = np.abs(t[np.clip(np.searchsorted(t, t_new), 0, t.size - 1)] - t_new) <= eps
        out[inside & too_far & ~exact] = np.nan
    return out


class _Exposed:
    """Cubic spline of a dense signal, optionally box-filtered over an exposure.

    ``value(t) = (F(t + e/2) - F(t - e/2)) / e`` with ``F`` the spline's
    antiderivative (exact box filter of the spline); ``e = 0`` gives the
    spline itself. Defined on ``[t0 + e/2, t1 - e/2]``.
    """

    def __init__(self, t: np.ndarray, y: np.ndarray, exposure_s: float) -> None:
        self.spline = CubicSpline(t, y, bc_type="not-a-knot", extrapolate=False)
        self.exposure_s = float(exposure_s)
        self.lo = t[0] + 0.5 * self.exposure_s
        self.hi = t[-1] - 0.5 * self.exposure_s
        if self.exposure_s > 0:
            self.anti = self.spline.antiderivative()

    def __call__(self, t: np.ndarray, nu: int = 0) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        e = self.exposure_s
        if e == 0:
            return self.spline(t, nu)
        f = self.anti if nu == 0 else self.spline.derivative(nu - 1) if nu > 1 else self.spline
        return (f(t + 0.5 * e) - f(t - 0.5 * e)) / e


def exposed_signal(t: np.ndarray, y: np.ndarray, t_eval: np.ndarray, *,
                   exposure_s: float = 0.0) -> np.ndarray:
    """What a camera integrating over ``exposure_s`` records of ``y(t)``.

    Parameters
    ----------
    t, y : (n,) array
        A densely sampled signal (simulation output) [s], [any unit].
    t_eval : (m,) array
        Mid-exposure time stamps [s].
    exposure_s : float
        Exposure time [s]; the recorded value is the mean of the cubic-spline
        interpolant over ``[t - e/2, t + e/2]`` (a box filter). 0 samples it.

    Returns
    -------
    (m,) array
        NaN where the exposure window leaves the sampled range.
    """
    if not exposure_s >= 0:
        raise UserError("must be >= 0", field="exposure_s", value=exposure_s)
    t, y = _clean(t, y, "y")
    t_eval = np.asarray(t_eval, dtype=float)
    out = np.full(t_eval.shape, np.nan)
    if t.size < 4:
        return out
    sig = _Exposed(t, y, exposure_s)
    ok = (t_eval >= sig.lo) & (t_eval <= sig.hi)
    out[ok] = sig(t_eval[ok])
    return out


# --------------------------------------------------------------------------
# cross-correlation
# --------------------------------------------------------------------------

def _xcorr_fft(u: np.ndarray, v: np.ndarray, n: int) -> np.ndarray:
    """c[k] = sum_i u[i] v[i + k] for k = -(n-1) .. n-1 (zero padded)."""
    size = 1 << int(math.ceil(math.log2(2 * n)))
    c = np.fft.irfft(np.conj(np.fft.rfft(u, size)) * np.fft.rfft(v, size), size)
    return np.concatenate([c[size - (n - 1):], c[:n]])


def _masked_ncc(a, ma, b, mb):
    """Masked normalised cross-correlation (Padfield 2012) and overlap counts."""
    n = a.size
    N = _xcorr_fft(ma, mb, n)
    Sa = _xcorr_fft(a, mb, n)
    Sb = _xcorr_fft(ma, b, n)
    Saa = _xcorr_fft(a * a, mb, n)
    Sbb = _xcorr_fft(ma, b * b, n)
    Sab = _xcorr_fft(a, b, n)
    N = np.rint(N)
    with np.errstate(divide="ignore", invalid="ignore"):
        num = Sab - Sa * Sb / N
        den = (Saa - Sa * Sa / N) * (Sbb - Sb * Sb / N)
        ncc = np.where((N > 2) & (den > 0), num / np.sqrt(np.abs(den)), -np.inf)
    return ncc, N


def _pearson(x: np.ndarray, y: np.ndarray) -> float:
    x = x - x.mean()
    y = y - y.mean()
    den = math.sqrt(float(x @ x) * float(y @ y))
    return float(x @ y) / den if den > 0 else -1.0


def align_xcorr(t_cam: np.ndarray, y_cam: np.ndarray, t_sim: np.ndarray, y_sim: np.ndarray,
                *, exposure_s: float = 0.0, max_lag_s: float | None = None,
                min_overlap: float = 0.5, min_correlation: float = 0.8,
                ambiguity: float = 0.95, max_gap_s: float | None = None) -> Alignment:
    """Offset ``a`` in ``t_sim = a + t_cam`` by sub-sample cross-correlation.

    Parameters
    ----------
    t_cam, y_cam : (n,) array
        Camera time stamps (mid-exposure) [s] and the measured signal; NaN
        samples (dropped frames, lost tracks) are ignored.
    t_sim, y_sim : (m,) array
        Simulation output times [s] and the same quantity as simulated (any
        affine relation to ``y_cam`` is allowed: the correlation is
        normalised). Must be sampled finely enough for cubic interpolation
        (several samples per camera frame).
    exposure_s : float
        Camera exposure [s]; the simulation is box-filtered over it before
        correlating (compare like with like).
    max_lag_s : float, optional
        Search ``|a| <= max_lag_s``; default: half the shorter record. For a
        periodic signal this must be below half the period, else the peak is
        ambiguous.
    min_overlap : float
        Minimum fraction of the camera samples that must overlap the
        simulation at the estimated lag.
    min_correlation : float
        Minimum peak Pearson correlation; below it the footage and the model
        do not share enough signal for a trustworthy lag.
    ambiguity : float
        A second local correlation maximum above ``ambiguity * peak`` makes
        the estimate ambiguous (failure).
    max_gap_s : float, optional
        Camera gaps longer than this are not bridged on the coarse grid;
        default 1.5 frame periods.

    Returns
    -------
    Alignment
        ``u_offset_s`` is the least-squares standard error of the lag for the
        model ``y_cam = A s(t + a) + B + e``: ``sigma_e^2 / (A^2 sum s'^2)``,
        inflated by ``n / n_eff`` for lag-1 autocorrelated residuals (AR(1)).
        It covers noise, not a systematic shape difference between model and
        footage.

    Notes
    -----
    Assumes the relation is a pure shift (no drift) over the record and that
    both clocks are mid-exposure stamps.
    """
    method = "xcorr"
    for name, val in (("min_overlap", min_overlap), ("min_correlation", min_correlation),
                      ("ambiguity", ambiguity)):
        if not 0 < val <= 1:
            raise UserError("must be in (0, 1]", field=name, value=val)
    if max_lag_s is not None and not max_lag_s > 0:
        raise UserError("must be > 0", field="max_lag_s", value=max_lag_s)
    if not exposure_s >= 0:
        raise UserError("must be >= 0", field="exposure_s", value=exposure_s)
    tc, yc = _clean(t_cam, y_cam, "y_cam")
    ts, ys = _clean(t_sim, y_sim, "y_sim")
    if tc.size < 8 or ts.size < 8:
        return _failed(method, "too_short",
                       f"need >= 8 finite samples in each record (camera {tc.size}, "
                       f"simulation {ts.size})")
    h = float(np.median(np.diff(tc)))
    if not h > 0:
        return _failed(method, "too_short", "camera time stamps do not advance")
    if np.ptp(yc) <= 1e-12 * max(1.0, np.abs(yc).max()) or \
            np.ptp(ys) <= 1e-12 * max(1.0, np.abs(ys).max()):
        which = "camera" if np.ptp(yc) <= 1e-12 * max(1.0, np.abs(yc).max()) else "simulation"
        return _failed(method, "flat", f"the {which} signal is constant; no lag can be estimated")
    sim = _Exposed(ts, ys, exposure_s)
    if not sim.hi > sim.lo:
        return _failed(method, "too_short", "simulation shorter than the exposure time")
    dur_c, dur_s = tc[-1] - tc[0], sim.hi - sim.lo
    max_lag = 0.5 * min(dur_c, dur_s) if max_lag_s is None else float(max_lag_s)

    # coarse: masked NCC on a common grid of the camera frame spacing
    # grid anchored on the first camera stamp, covering the simulation +- max lag
    lo = tc[0] - h * max(0, math.ceil((tc[0] - (sim.lo - max_lag)) / h))
    hi = max(tc[-1], sim.hi + max_lag)
    grid = lo + h * np.arange(int(math.floor((hi - lo) / h + 1e-9)) + 1)
    a = resample(tc, yc, grid, max_gap_s=1.5 * h if max_gap_s is None else max_gap_s)
    ma = np.isfinite(a).astype(float)
    b = np.full(grid.shape, np.nan)
    inb = (grid >= sim.lo) & (grid <= sim.hi)
    b[inb] = sim(grid[inb])
    mb = np.isfinite(b).astype(float)
    a = np.where(ma > 0, a - np.nanmean(a), 0.0)
    b = np.where(mb > 0, b - np.nanmean(b), 0.0)
    ncc, counts = _masked_ncc(a, ma, b, mb)
    n = grid.size
    lags = h * np.arange(-(n - 1), n)
    need = min_overlap * ma.sum()
    allowed = (np.abs(lags) <= max_lag + 1e-12 * h) & (counts >= max(need, 8))
    n_eval = int(allowed.sum())
    if not allowed.any() or not np.isfinite(ncc[allowed]).any():
        return _failed(method, "no_overlap",
                       f"camera [{tc[0]:.6g}, {tc[-1]:.6g}] s and simulation "
                       f"[{ts[0]:.6g}, {ts[-1]:.6g}] s do not overlap by {min_overlap:.0%} of "
                       f"the camera record within |lag| <= {max_lag:.6g} s",
                       n_evaluations=n_eval)
    score = np.where(allowed, ncc, -np.inf)
    k0 = int(np.argmax(score))
    c0 = float(score[k0])
    if c0 < min_correlation:
        return _failed(method, "weak", f"peak correlation {c0:.3f} < {min_correlation}",
                       correlation=c0, n_evaluations=n_eval)
    idx = np.flatnonzero(allowed)
    if k0 in (idx[0], idx[-1]) and idx.size > 2:
        return _failed(method, "at_bound",
                       f"correlation peak at the edge of the search range (lag {lags[k0]:.6g} s);"
                       " widen max_lag_s or check the records", correlation=c0,
                       n_evaluations=n_eval)
    inner = score[1:-1]
    is_max = (inner > score[:-2]) & (inner >= score[2:]) & np.isfinite(inner)
    peaks = np.flatnonzero(is_max) + 1
    rivals = peaks[(np.abs(peaks - k0) > 2) & (score[peaks] > ambiguity * c0)]
    if rivals.size:
        r = int(rivals[np.argmax(score[rivals])])
        return _failed(method, "ambiguous",
                       f"two correlation peaks: lag {lags[k0]:.6g} s (r={c0:.3f}) and "
                       f"{lags[r]:.6g} s (r={score[r]:.3f}); the signal is periodic or too "
                       "short: bound the search with max_lag_s", correlation=c0,
                       n_evaluations=n_eval)

    # fine: continuous maximisation over the real camera samples
    evals = [0]

    def neg_corr(tau: float) -> float:
        evals[0] += 1
        ok = (tc + tau >= sim.lo) & (tc + tau <= sim.hi)
        if ok.sum() < 8:
            return 1.0
        return -_pearson(yc[ok], sim(tc[ok] + tau))

    res = minimize_scalar(neg_corr, bounds=(lags[k0] - h, lags[k0] + h), method="bounded",
                          options={"xatol": 1e-9 * h})
    tau = float(res.x)
    ok = (tc + tau >= sim.lo) & (tc + tau <= sim.hi)
    x, y = sim(tc[ok] + tau), yc[ok]
    dx = sim(tc[ok] + tau, 1)
    X = np.column_stack([x, np.ones_like(x)])
    (A, B), *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - A * x - B
    m = r.size
    sigma2 = float(r @ r) / max(m - 3, 1)
    rho = float(r[:-1] @ r[1:]) / float(r @ r) if float(r @ r) > 0 else 0.0
    rho = min(max(rho, 0.0), 0.99)
    inflate = (1 + rho) / (1 - rho)
    sxx = float(((dx - dx.mean()) ** 2).sum()) * A * A
    u = math.sqrt(sigma2 * inflate / sxx) if sxx > 0 else math.inf
    overlap = float(tc[ok][-1] - tc[ok][0])
    frac = m / tc.size
    msg = (f"lag {tau * 1e6:.3f} us +- {u * 1e6:.3f} us, peak correlation {-res.fun:.4f}, "
           f"{m} of {tc.size} camera samples overlap ({overlap:.6g} s)")
    if frac < 1:
        msg += f"; partial overlap ({frac:.0%})"
    return Alignment(method=method, status="ok", message=msg, offset_s=tau, u_offset_s=u,
                     cov=((u * u, 0.0), (0.0, 0.0)), correlation=float(-res.fun),
                     residual_rms=math.sqrt(float(r @ r) / m), n_used=m, overlap_s=overlap,
                     n_evaluations=n_eval + evals[0])


# --------------------------------------------------------------------------
# events
# --------------------------------------------------------------------------

def _match(tc: np.ndarray, ts: np.ndarray, shift: float, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one nearest matches of ``tc + shift`` into sorted ``ts`` within `tol`."""
    q = tc + shift
    j = np.clip(np.searchsorted(ts, q), 1, max(ts.size - 1, 1))
    jl = np.clip(j - 1, 0, ts.size - 1)
    jr = np.clip(j, 0, ts.size - 1)
    pick = np.where(np.abs(ts[jl] - q) <= np.abs(ts[jr] - q), jl, jr)
    good = np.abs(ts[pick] - q) <= tol
    ic, js = np.flatnonzero(good), pick[good]
    # keep the closest camera event for each simulation event
    order = np.argsort(np.abs(ts[js] - q[ic]), kind="stable")
    _, first = np.unique(js[order], return_index=True)
    sel = np.sort(order[first])
    return ic[sel], js[sel]


def align_events(t_cam: np.ndarray, t_sim: np.ndarray, *, u_cam_s: np.ndarray | float | None = None,
                 u_sim_s: float = 0.0, max_offset_s: float | None = None,
                 tolerance_s: float | None = None, drift: bool = False) -> Alignment:
    """Clock relation from event instants seen by camera and simulation.

    Parameters
    ----------
    t_cam : (n,) array
        Event instants on the camera clock [s] (e.g. reversal or contact
        times from ``events.parquet`` of ``filwind track``).
    t_sim : (m,) array
        The same kind of event on the simulation clock [s].
    u_cam_s : float or (n,) array, optional
        Standard uncertainty of each camera instant [s] (``t_err_s``). When
        given, the fit is weighted and its uncertainty is scaled by the Birge
        ratio when the scatter exceeds it; otherwise the scatter alone sets it.
    u_sim_s : float
        Standard uncertainty of the simulated instants [s] (output step).
    max_offset_s : float, optional
        Only offsets ``|a| <= max_offset_s`` are considered.
    tolerance_s : float, optional
        Matching window; default a quarter of the smallest spacing of the
        simulated events (or of the camera events when there is one
        simulated event).
    drift : bool
        Fit ``t_sim = a + b t_cam`` (needs >= 3 matches) instead of ``b = 1``.

    Returns
    -------
    Alignment
        The candidate offset is the pairwise difference that matches most
        events one-to-one (ties broken by residual); a different candidate
        matching as many events makes the result ambiguous.
    """
    method = "events-drift" if drift else "events"
    if max_offset_s is not None and not max_offset_s > 0:
        raise UserError("must be > 0", field="max_offset_s", value=max_offset_s)
    if tolerance_s is not None and not tolerance_s > 0:
        raise UserError("must be > 0", field="tolerance_s", value=tolerance_s)
    tc = np.asarray(t_cam, dtype=float).ravel()
    ts = np.asarray(t_sim, dtype=float).ravel()
    uc = None if u_cam_s is None else np.broadcast_to(np.asarray(u_cam_s, dtype=float), tc.shape)
    keep = np.isfinite(tc) if uc is None else np.isfinite(tc) & np.isfinite(uc)
    tc = tc[keep]
    uc = None if uc is None else uc[keep]
    order = np.argsort(tc)
    tc = tc[order]
    uc = None if uc is None else uc[order]
    ts = np.sort(ts[np.isfinite(ts)])
    need = 3 if drift else 1
    if tc.size < need or ts.size < need:
        return _failed(method, "too_few_events",
                       f"need >= {need} events on each side (camera {tc.size}, "
                       f"simulation {ts.size})")
    spacing = np.diff(ts) if ts.size > 1 else np.diff(tc)
    spacing = spacing[spacing > 0]
    if tolerance_s is None:
        if spacing.size == 0:
            return _failed(method, "too_few_events",
                           "one event on each side: give tolerance_s and max_offset_s")
        tol = 0.25 * float(spacing.min())
    else:
        tol = float(tolerance_s)
    cand = (ts[None, :] - tc[:, None]).ravel()
    if max_offset_s is not None:
        cand = cand[np.abs(cand) <= max_offset_s]
    if cand.size == 0:
        return _failed(method, "no_overlap",
                       f"no pair of events is within max_offset_s = {max_offset_s} s")
    best: list[tuple[int, float, float]] = []
    for c in np.unique(cand):
        ic, js = _match(tc, ts, c, tol)
        if ic.size:
            d = ts[js] - tc[ic]
            best.append((ic.size, float(np.abs(d - d.mean()).mean()), float(d.mean())))
    best.sort(key=lambda b: (-b[0], b[1]))
    n_best, _, shift = best[0]
    rivals = [b for b in best if b[0] == n_best and abs(b[2] - shift) > 2 * tol]
    if rivals:
        return _failed(method, "ambiguous",
                       f"offsets {shift:.6g} s and {rivals[0][2]:.6g} s both match {n_best} "
                       "events; bound the search with max_offset_s", n_evaluations=cand.size)
    ic, js = _match(tc, ts, shift, tol)
    if ic.size < need or (drift and ic.size < 3):
        return _failed(method, "too_few_events", f"only {ic.size} events matched",
                       n_evaluations=cand.size)
    x, y = tc[ic], ts[js]
    if uc is not None:
        var = uc[ic] ** 2 + u_sim_s ** 2
        if np.any(var <= 0):
            var = None
    else:
        var = None
    w = np.ones_like(x) if var is None else 1.0 / var
    xm = float((w * x).sum() / w.sum())
    cols = [np.ones_like(x)] + ([x - xm] if drift else [])
    X = np.column_stack(cols)
    W = w[:, None]
    normal = X.T @ (W * X)
    target = y if drift else y - x
    beta = np.linalg.solve(normal, X.T @ (w * target))
    resid = target - X @ beta
    dof = ic.size - X.shape[1]
    chi2 = float((w * resid ** 2).sum())
    if var is None:
        if dof < 1:
            return _failed(method, "too_few_events",
                           f"{ic.size} matched events leave no degree of freedom for an "
                           "uncertainty; give u_cam_s", n_evaluations=cand.size)
        scale = chi2 / dof
    else:
        scale = max(1.0, chi2 / dof) if dof >= 1 else 1.0
    cov_c = np.linalg.inv(normal) * scale
    if drift:
        b, a_c = float(beta[1]), float(beta[0])
        a = a_c - b * xm
        J = np.array([[1.0, -xm], [0.0, 1.0]])
        cov = J @ cov_c @ J.T
        cov_t = ((float(cov[0, 0]), float(cov[0, 1])), (float(cov[1, 0]), float(cov[1, 1])))
    else:
        a, b = float(beta[0]), 1.0
        cov_t = ((float(cov_c[0, 0]), 0.0), (0.0, 0.0))
    ua = math.sqrt(cov_t[0][0])
    ub = math.sqrt(cov_t[1][1])
    rms = math.sqrt(float((resid ** 2).mean()))
    msg = (f"{ic.size} of {tc.size} camera events matched within {tol * 1e6:.1f} us; "
           f"offset {a * 1e6:.3f} +- {ua * 1e6:.3f} us")
    if drift:
        msg += f", drift {b - 1:+.3e} +- {ub:.1e}"
    return Alignment(method=method, status="ok", message=msg, offset_s=a, u_offset_s=ua,
                     drift=b, u_drift=ub, cov=cov_t, residual_rms=rms, n_used=int(ic.size),
                     overlap_s=float(x[-1] - x[0]), n_evaluations=int(cand.size))


# --------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class AlignmentData:
    """What an aligner may use; each estimator takes the fields it needs.

    Attributes
    ----------
    t_cam, y_cam : (n,) array
        Camera time stamps [s] and a scalar signal (e.g. station position).
    t_sim, y_sim : (m,) array
        Simulation times [s] and the same signal.
    events_cam, events_sim : (k,) array
        Matching event instants on each clock [s].
    u_events_cam : (k,) array or None
        Standard uncertainty of the camera events [s].
    exposure_s : float
        Camera exposure [s].
    """

    t_cam: np.ndarray = field(default_factory=lambda: np.empty(0))
    y_cam: np.ndarray = field(default_factory=lambda: np.empty(0))
    t_sim: np.ndarray = field(default_factory=lambda: np.empty(0))
    y_sim: np.ndarray = field(default_factory=lambda: np.empty(0))
    events_cam: np.ndarray = field(default_factory=lambda: np.empty(0))
    events_sim: np.ndarray = field(default_factory=lambda: np.empty(0))
    u_events_cam: np.ndarray | None = None
    exposure_s: float = 0.0


class Aligner:
    """Base class of the time-alignment estimators in :data:`ALIGNERS`.

    Subclasses set ``name`` and implement :meth:`__call__`; ``max_lag_s``
    bounds the search for every estimator.
    """

    name: ClassVar[str] = ""

    def __init__(self, *, max_lag_s: float | None = None) -> None:
        self.max_lag_s = max_lag_s

    def __call__(self, data: AlignmentData) -> Alignment:  # pragma: no cover - abstract
        raise NotImplementedError


class XcorrAligner(Aligner):
    """Sub-sample cross-correlation of ``y_cam`` with ``y_sim`` (:func:`align_xcorr`)."""

    name = "xcorr"

    def __call__(self, data: AlignmentData) -> Alignment:
        return align_xcorr(data.t_cam, data.y_cam, data.t_sim, data.y_sim,
                           exposure_s=data.exposure_s, max_lag_s=self.max_lag_s)


class EventAligner(Aligner):
    """Offset from matched event instants (:func:`align_events`)."""

    name = "events"
    drift = False

    def __call__(self, data: AlignmentData) -> Alignment:
        return align_events(data.events_cam, data.events_sim, u_cam_s=data.u_events_cam,
                            max_offset_s=self.max_lag_s, drift=self.drift)


class EventDriftAligner(EventAligner):
    """Offset and clock drift from matched event instants (:func:`align_events`)."""

    name = "events-drift"
    drift = True


#: name -> aligner class
ALIGNERS: dict[str, type[Aligner]] = {c.name: c for c in (XcorrAligner, EventAligner,
                                                          EventDriftAligner)}
