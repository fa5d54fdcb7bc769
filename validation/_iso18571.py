"""ISO/TS 18571 objective rating of one time history against another.

Our own vectorised numpy implementation of the rating (corridor, phase,
magnitude via dynamic time warping, slope; overall R and grade). The
algorithm follows the open implementations that are tested against the
official Annex cases of ISO/TS 18571:2024 (see ``docs/validation.md``); the
tie-breaking rules they document are kept, because they decide the phase
shift and the warping path in degenerate cases.

Where the reference implementation loops (one Pearson correlation per trial
shift, a cell-by-cell DTW over a dense N x N cost matrix), this module uses:

* **phase**: the correlation of every trial shift at once from prefix sums
  and one FFT cross-correlation; the best few candidates (within 1e-9 of the
  maximum) are re-evaluated with ``numpy.corrcoef``, as the reference
  implementation does, so the documented tie rule (smallest shift, left
  before right, strictly greater wins) decides between the same numbers;
* **magnitude**: a row-by-row DTW over the Sakoe–Chiba band only. Within a
  row the recursion D_j = c_j + min(m_j, D_{j-1}), m_j = min(D^{i-1}_j,
  D^{i-1}_{j-1}), has the closed form D_j = C_j + min_{k<=j}(m_k - C_{k-1})
  with C the running sum of the row costs, i.e. one ``cumsum`` and one
  ``minimum.accumulate`` per row. Memory is the band, O(N r), never N^2.
  The rating runs the compiled numba twin of that recursion and of the
  backtracking (:mod:`validation._kernels`: the same operations in the same
  order, so bit-identical band costs and the same path); the NumPy version
  :func:`_dtw_warp` stays the reference the tests hold it to.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import signal

from ._metrics import Metric, register_metric

__all__ = ["ISO18571Parameters", "ISO18571Rating", "iso18571", "iso_grade", "ISO_GRADES",
           "ISO18571Metric", "ISO_SAMPLING_INTERVAL_S"]

#: the sampling interval ISO/TS 18571 prescribes (10 kHz) [s]
ISO_SAMPLING_INTERVAL_S = 1e-4

#: (lower bound exclusive, grade), checked in order
ISO_GRADES = ((0.94, "excellent"), (0.80, "good"), (0.58, "fair"), (-math.inf, "poor"))

_MIN_SAMPLES = 16
#: largest DTW band (cells) the magnitude score may allocate: 2e8 cells = 1.6 GB
#: of float64, i.e. about 3.1 s of signal at 10 kHz
MAX_DTW_CELLS = 200_000_000


@dataclass(frozen=True)
class ISO18571Parameters:
    """Parameters of the ISO/TS 18571 rating; the defaults are the standard's.

    Attributes
    ----------
    a0, b0 : float
        Inner and outer corridor half-widths as fractions of max|reference|.
    k_z, k_p, k_m : int
        Exponents of the corridor, phase and magnitude score regressions (1-3).
    eps_p : float
        Largest allowed shift as a fraction of the curve length (ISO: 0.2,
        i.e. at least 80 % overlap).
    eps_m : float
        Magnitude error giving a zero magnitude score.
    eps_s : float
        Slope error giving a zero slope score (linear regression).
    dtw_band : float
        Sakoe–Chiba band radius as a fraction of the shifted length.
    w_z, w_p, w_m, w_s : float
        Weights of corridor, phase, magnitude and slope in R (sum 1).
    """

    a0: float = 0.05
    b0: float = 0.50
    k_z: int = 2
    k_p: int = 1
    k_m: int = 1
    eps_p: float = 0.2
    eps_m: float = 0.5
    eps_s: float = 2.0
    dtw_band: float = 0.1
    w_z: float = 0.4
    w_p: float = 0.2
    w_m: float = 0.2
    w_s: float = 0.2

    def __post_init__(self) -> None:
        if not 0.0 <= self.a0 < self.b0:
            raise ValueError(f"need 0 <= `a0` < `b0`, got a0={self.a0}, b0={self.b0}")
        for name in ("k_z", "k_p", "k_m"):
            if getattr(self, name) not in (1, 2, 3):
                raise ValueError(f"`{name}` must be 1, 2 or 3, got {getattr(self, name)!r}")
        if not 0.0 < self.eps_p < 1.0:
            raise ValueError(f"`eps_p` must be in (0, 1), got {self.eps_p}")
        for name in ("eps_m", "eps_s", "dtw_band"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"`{name}` must be positive, got {getattr(self, name)}")
        weights = (self.w_z, self.w_p, self.w_m, self.w_s)
        if min(weights) < 0.0 or abs(sum(weights) - 1.0) > 1e-12:
            raise ValueError(f"weights w_z, w_p, w_m, w_s must be >= 0 and sum to 1, got {weights}")


@dataclass(frozen=True)
class ISO18571Rating:
    """Result of :func:`iso18571`.

    Attributes
    ----------
    R : float
        Overall rating w_z Z + w_p E_P + w_m E_M + w_s E_S in [0, 1].
    corridor, phase, magnitude, slope : float
        Sub-scores Z, E_P, E_M, E_S in [0, 1].
    grade : str
        ``excellent`` (R > 0.94), ``good`` (> 0.80), ``fair`` (> 0.58),
        ``poor``; empty when the rating failed.
    shift_samples : int
        Phase shift n_eps found by the correlation search; positive when the
        comparison lags the reference (comparison[i + n] pairs with
        reference[i]).
    shift_s : float
        shift_samples * dt [s].
    correlation : float
        Pearson correlation rho_E of the shifted overlap.
    magnitude_error, slope_error : float
        eps_mag (L1 error of the DTW-warped pair / L1 of the warped
        reference) and eps_slope (L1 error of the smoothed derivatives).
    n_samples : int
        Samples of each input curve.
    dtw_radius : int
        Band radius r: cells with |i - j| < r are searched.
    warping_path_length : int
        Length of the DTW path.
    status : str
        ``"ok"`` or ``"failed"`` (sub-scores that could not be computed are NaN).
    message : str
        Why it failed, or notes (e.g. a sampling rate other than 10 kHz).
    """

    R: float
    corridor: float
    phase: float
    magnitude: float
    slope: float
    grade: str
    shift_samples: int
    shift_s: float
    correlation: float
    magnitude_error: float
    slope_error: float
    n_samples: int
    dtw_radius: int
    warping_path_length: int
    status: str
    message: str

    @property
    def success(self) -> bool:
        return self.status == "ok"

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


def iso_grade(rating: float) -> str:
    """ISO/TS 18571 grade of an overall rating R (see :data:`ISO_GRADES`)."""
    for lower, grade in ISO_GRADES:
        if rating > lower:
            return grade
    return ISO_GRADES[-1][1]


# ---------------------------------------------------------------------------
# sub-scores
# ---------------------------------------------------------------------------

def _corridor(ref: np.ndarray, cmp: np.ndarray, prm: ISO18571Parameters) -> float:
    t_norm = np.abs(ref).max()
    inner, outer = prm.a0 * t_norm, prm.b0 * t_norm
    frac = np.clip((outer - np.abs(cmp - ref)) / (outer - inner), 0.0, 1.0)
    return float(np.mean(frac ** prm.k_z))


def _pearson_direct(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson correlation as ``numpy.corrcoef`` computes it (clipped to [-1, 1]).

    Mathematically tied shifts (a periodic signal correlates exactly 1 at
    every whole period) must tie numerically too for the smallest-shift rule
    to apply; the clipping of ``corrcoef`` does that at rho = 1.
    """
    if np.ptp(x) == 0.0 or np.ptp(y) == 0.0:
        return -math.inf
    return float(np.corrcoef(x, y)[0, 1])


def _overlap(ref: np.ndarray, cmp: np.ndarray, lag: int) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (ref[i], cmp[i + lag]) over their overlap."""
    n = ref.size
    if lag >= 0:
        return ref[:n - lag], cmp[lag:]
    return ref[-lag:], cmp[:n + lag]


def _phase_shift(ref: np.ndarray, cmp: np.ndarray, prm: ISO18571Parameters) -> tuple[int, float]:
    """Best lag (positive: comparison lags) and its correlation, ISO tie rule."""
    n = ref.size
    k_max = int(np.floor(n * prm.eps_p))
    # trial order of the standard: 0, +1, -1, +2, -2, ... (left shift first)
    steps = np.arange(1, k_max + 1)
    lags = np.concatenate(([0], np.column_stack((steps, -steps)).ravel()))
    x, y = ref - ref.mean(), cmp - cmp.mean()  # correlation is shift-invariant; limits cancellation
    sx, sy = np.concatenate(([0.0], np.cumsum(x))), np.concatenate(([0.0], np.cumsum(y)))
    sxx, syy = np.concatenate(([0.0], np.cumsum(x * x))), np.concatenate(([0.0], np.cumsum(y * y)))
    xcorr = signal.correlate(y, x, mode="full", method="fft")  # index n - 1 + L: sum x[i] y[i + L]
    pos = np.maximum(lags, 0)
    neg = np.maximum(-lags, 0)
    # reference part x[neg : n - pos], comparison part y[pos : n - neg]
    m = n - np.abs(lags)
    s_x = sx[n - pos] - sx[neg]
    s_xx = sxx[n - pos] - sxx[neg]
    s_y = sy[n - neg] - sy[pos]
    s_yy = syy[n - neg] - syy[pos]
    s_xy = xcorr[n - 1 + lags]
    var_x = s_xx - s_x * s_x / m
    var_y = s_yy - s_y * s_y / m
    den2 = var_x * var_y
    rho = np.full(lags.size, -np.inf)
    ok = den2 > 0.0
    rho[ok] = (s_xy[ok] - s_x[ok] * s_y[ok] / m[ok]) / np.sqrt(den2[ok])
    best = rho.max()
    if not np.isfinite(best):
        raise ValueError("phase score undefined: a curve is constant over every trial overlap")
    candidates = np.flatnonzero(rho >= best - 1e-9 * max(1.0, abs(best)))
    win_lag, win_rho = 0, -math.inf
    for idx in candidates:  # candidates are in trial order; strictly greater wins
        r = _pearson_direct(*_overlap(ref, cmp, int(lags[idx])))
        if r > win_rho:
            win_lag, win_rho = int(lags[idx]), r
    return win_lag, win_rho


def _phase_score(lag: int, n: int, prm: ISO18571Parameters) -> float:
    limit = n * prm.eps_p
    if lag == 0:
        return 1.0
    if abs(lag) >= limit:
        return 0.0
    return ((limit - abs(lag)) / limit) ** prm.k_p


def _dtw_band_numpy(x: np.ndarray, y: np.ndarray, radius: int, *, block: int = 512) -> np.ndarray:
    """Cumulative DTW cost over the Sakoe–Chiba band (NumPy reference).

    Squared local cost (x_i - y_j)^2, band |i - j| < radius, unit-weight
    steps (1,0), (0,1), (1,1), no normalisation. Returns D of shape
    (n, 2 radius): ``D[i, b]`` is the cost-to-come of cell
    (i, j = i - radius + 1 + b), inf off the grid; the last column is a
    permanent inf so the cell above, D[i-1, b+1], is defined for every b.
    The twin of the compiled :func:`validation._kernels._dtw_band_cost`.
    """
    n = x.size
    w = radius - 1
    width = 2 * w + 1
    D = np.full((n, width + 1), np.inf)
    ypad = np.concatenate((np.zeros(w), y, np.zeros(w)))
    windows = sliding_window_view(ypad, width)  # row i: y[i - w : i + w + 1]
    b_idx = np.arange(width)
    m_row0 = np.full(width, np.inf)
    m_row0[w] = 0.0
    buf = np.empty(width)
    for i0 in range(0, n, block):
        i1 = min(n, i0 + block)
        cost = (x[i0:i1, None] - windows[i0:i1]) ** 2
        edge = i0 < w or i1 + w > n
        if edge:  # cells off the grid cost nothing and stay unreachable (inf)
            j = np.arange(i0, i1)[:, None] - w + b_idx
            cost[(j < 0) | (j >= n)] = 0.0
            tail = j >= n
        csum = np.cumsum(cost, axis=1)
        cprev = np.subtract(csum, cost, out=cost)
        for r in range(i1 - i0):
            i = i0 + r
            if i == 0:
                buf[:] = m_row0
            else:
                np.minimum(D[i - 1, 1:], D[i - 1, :width], out=buf)
            np.subtract(buf, cprev[r], out=buf)
            np.minimum.accumulate(buf, out=buf)
            row = D[i, :width]
            np.add(buf, csum[r], out=row)
            if edge and i + w >= n:
                row[tail[r]] = np.inf
    return D


def _dtw_path(D: np.ndarray, radius: int) -> tuple[np.ndarray, np.ndarray]:
    """Backtrack the DTW path through band costs `D` (NumPy reference).

    From (n-1, n-1); ties prefer vertical, then horizontal, then diagonal.
    Returns the row and column indices of the path, start to end. The twin
    of the compiled :func:`validation._kernels._dtw_band_path`.
    """
    n = D.shape[0]
    w = radius - 1
    # backtracking on the flat array with Python floats (.item) is the fast path
    flat, stride = D.ravel(), D.shape[1]
    inf = math.inf
    i = jj = n - 1
    path_i, path_j = [i], [jj]
    while i or jj:
        k = i * stride + jj - i + w          # flat index of (i, jj)
        v = flat.item(k - stride + 1) if i > 0 else inf
        h = flat.item(k - 1) if jj - i + w > 0 else inf
        g = flat.item(k - stride) if i > 0 else inf
        if v == inf and h == inf and g == inf:
            raise ValueError("DTW backtracking found no admissible predecessor")
        if v <= h and v <= g:
            i -= 1
        elif h <= g:
            jj -= 1
        else:
            i -= 1
            jj -= 1
        path_i.append(i)
        path_j.append(jj)
    return np.asarray(path_i[::-1]), np.asarray(path_j[::-1])


def _dtw_warp(x: np.ndarray, y: np.ndarray, radius: int, *, block: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """DTW path of `x` (rows) against `y` (columns), squared local cost (NumPy).

    Band |i - j| < radius, unit-weight steps (1,0), (0,1), (1,1), no
    normalisation; backtracking from (n-1, n-1) prefers vertical, then
    horizontal, then diagonal on ties. Returns the row and column indices of
    the path, start to end. The reference twin of :func:`_dtw_warp_fast`.
    """
    return _dtw_path(_dtw_band_numpy(x, y, radius, block=block), radius)


def _dtw_band_fast(x: np.ndarray, y: np.ndarray, radius: int) -> np.ndarray:
    """:func:`_dtw_band_numpy` by the compiled kernel (bit-identical result)."""
    from ._kernels import _dtw_band_cost  # numba is imported on first use only

    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    w = int(radius) - 1
    D = np.empty((x.size, 2 * w + 2))  # every entry is written by the kernel
    _dtw_band_cost(x, y, w, D)
    return D


def _dtw_path_fast(D: np.ndarray, radius: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_dtw_path` by the compiled kernel (the same path)."""
    from ._kernels import _dtw_band_path

    n = D.shape[0]
    path_i = np.empty(2 * n, dtype=np.int64)
    path_j = np.empty(2 * n, dtype=np.int64)
    length = _dtw_band_path(np.ascontiguousarray(D, dtype=np.float64), int(radius) - 1, path_i, path_j)
    if length < 0:
        raise ValueError("DTW backtracking found no admissible predecessor")
    return path_i[length - 1::-1].copy(), path_j[length - 1::-1].copy()


def _dtw_warp_fast(x: np.ndarray, y: np.ndarray, radius: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_dtw_warp` by the compiled kernels; what the rating uses.

    Same arguments and the same path (the band costs are bit-identical to the
    NumPy twin's). Memory: the float64 band, n (2 radius) cells, as the twin.
    """
    return _dtw_path_fast(_dtw_band_fast(x, y, radius), radius)


def _smoothed_derivative(v: np.ndarray, dt: float) -> np.ndarray:
    """Central-difference derivative, 9-point moving average (1/3/5/7 at the ends)."""
    d = np.gradient(v, dt)
    out = np.empty_like(d)
    out[4:-4] = np.convolve(d, np.full(9, 1.0 / 9.0), mode="valid")
    for k, width in enumerate((1, 3, 5, 7)):
        out[k] = d[:width].mean()
        out[-k - 1] = d[-width:].mean()
    return out


def _l1_ratio(a: np.ndarray, b: np.ndarray, what: str) -> float:
    den = float(np.abs(b).sum())
    if den == 0.0:
        raise ValueError(f"{what} error undefined: the reference {what} is identically zero")
    return float(np.abs(a - b).sum()) / den


# ---------------------------------------------------------------------------
# public function
# ---------------------------------------------------------------------------

def iso18571(reference, comparison, *, dt_s: float = ISO_SAMPLING_INTERVAL_S,
             parameters: ISO18571Parameters | None = None) -> ISO18571Rating:
    """ISO/TS 18571 objective rating of `comparison` against `reference`.

    Parameters
    ----------
    reference, comparison : array_like of shape (n,)
        Test (reference) and CAE (comparison) curves on the *same uniform*
        time grid, same start and end, n >= 16.
    dt_s : float, default 1e-4
        Sampling interval [s]. The standard prescribes 10 kHz; the phase
        window and DTW band are defined in samples (fractions of n), so a
        different rate changes the result. A different `dt_s` is accepted
        with a ``UserWarning`` and a note in ``message``; resample first
        (:func:`validation.score` does).
    parameters : ISO18571Parameters, optional
        Defaults are the standard's.

    Returns
    -------
    ISO18571Rating
        With ``status="failed"`` and NaN sub-scores from the failing step on
        when a score is undefined (e.g. a reference that is identically zero)
        or the DTW band would exceed :data:`MAX_DTW_CELLS` (windows longer
        than about 3 s at 10 kHz).

    Notes
    -----
    1. Corridor Z on the unshifted curves: inner/outer half-widths a0, b0
       times max|reference|, point score ((delta_o - |d|)/(delta_o -
       delta_i))^k_z clipped to [0, 1], averaged over the samples.
    2. Phase: Pearson correlation of the overlap for every shift
       |n| <= floor(eps_p n); the maximum wins, ties go to the smallest
       shift, left (comparison earlier) before right. E_P = 1 if n_eps = 0,
       0 if |n_eps| >= eps_p n, else ((eps_p n - |n_eps|)/(eps_p n))^k_p.
    3. Magnitude on the shifted pair: DTW (squared cost, band radius
       r = ceil(dtw_band * n_s)), eps_mag = ||C_w - T_w||_1 / ||T_w||_1,
       E_M = ((eps_m - eps_mag)/eps_m)^k_m clipped at 0.
    4. Slope on the shifted pair: derivatives by ``numpy.gradient``,
       9-point moving average (centred 1-, 3-, 5-, 7-point at the ends),
       eps_slope = L1 ratio, E_S = (eps_s - eps_slope)/eps_s clipped at 0.
    5. R = w_z Z + w_p E_P + w_m E_M + w_s E_S; grade from :data:`ISO_GRADES`.

    The phase tolerance is 20 % of the window: the rating measures
    whole-trajectory agreement and is blind to sub-millisecond timing.

    References
    ----------
    ISO/TS 18571:2024, Road vehicles — Objective rating metric for
    non-ambiguous signals. Barbat, Fu, Zhan, Yang & Gehre (2013), Objective
    rating metric for dynamic systems, ESV paper 13-0396.
    """
    prm = ISO18571Parameters() if parameters is None else parameters
    ref = np.asarray(reference, dtype=float)
    cmp = np.asarray(comparison, dtype=float)
    if ref.ndim != 1 or ref.shape != cmp.shape:
        raise ValueError(f"`reference` and `comparison` must be 1-D of equal length, "
                         f"got shapes {ref.shape} and {cmp.shape}")
    if ref.size < _MIN_SAMPLES:
        raise ValueError(f"ISO/TS 18571 needs at least {_MIN_SAMPLES} samples, got {ref.size}")
    if not (np.all(np.isfinite(ref)) and np.all(np.isfinite(cmp))):
        raise ValueError("`reference` and `comparison` must be finite")
    if not dt_s > 0.0:
        raise ValueError(f"`dt_s` must be positive, got {dt_s}")
    notes = []
    if abs(dt_s / ISO_SAMPLING_INTERVAL_S - 1.0) > 1e-6:
        notes.append(f"sampled at {1.0 / dt_s:.6g} Hz, not the 10 kHz ISO/TS 18571 prescribes")
        warnings.warn(notes[-1], UserWarning, stacklevel=2)
    n = ref.size
    nan = math.nan
    values = dict(R=nan, corridor=nan, phase=nan, magnitude=nan, slope=nan, grade="",
                  shift_samples=0, shift_s=nan, correlation=nan, magnitude_error=nan,
                  slope_error=nan, n_samples=n, dtw_radius=0, warping_path_length=0)
    try:
        if np.abs(ref).max() == 0.0:
            raise ValueError("corridor score undefined: the reference is identically zero")
        values["corridor"] = _corridor(ref, cmp, prm)
        lag, rho = _phase_shift(ref, cmp, prm)
        values.update(shift_samples=lag, shift_s=lag * dt_s, correlation=rho,
                      phase=_phase_score(lag, n, prm))
        t_ts, c_ts = _overlap(ref, cmp, lag)
        n_s = t_ts.size
        radius = min(n_s, max(1, int(np.ceil(prm.dtw_band * n_s))))
        if n_s * (2 * radius - 1) > MAX_DTW_CELLS:
            raise ValueError(f"magnitude score needs a {n_s} x {2 * radius - 1} DTW band, more than "
                             f"{MAX_DTW_CELLS:.0e} cells; rate a shorter window")
        pi, pj = _dtw_warp_fast(c_ts, t_ts, radius)
        eps_mag = _l1_ratio(c_ts[pi], t_ts[pj], "magnitude")
        values.update(dtw_radius=radius, warping_path_length=pi.size, magnitude_error=eps_mag,
                      magnitude=0.0 if eps_mag > prm.eps_m else ((prm.eps_m - eps_mag) / prm.eps_m) ** prm.k_m)
        eps_slope = _l1_ratio(_smoothed_derivative(c_ts, dt_s), _smoothed_derivative(t_ts, dt_s), "slope")
        values.update(slope_error=eps_slope, slope=max(0.0, (prm.eps_s - eps_slope) / prm.eps_s))
    except ValueError as err:
        return ISO18571Rating(**values, status="failed", message="; ".join([str(err), *notes]))
    r = (prm.w_z * values["corridor"] + prm.w_p * values["phase"] + prm.w_m * values["magnitude"]
         + prm.w_s * values["slope"])
    values.update(R=r, grade=iso_grade(r))
    return ISO18571Rating(**values, status="ok", message="; ".join(notes))


@register_metric
class ISO18571Metric(Metric):
    """ISO/TS 18571 rating as a registry metric (see :func:`iso18571`).

    ``t_s`` must be uniform; it gives the sampling interval.
    """

    name = "iso18571"
    keys = ("R", "corridor", "phase", "magnitude", "slope")

    def __init__(self, *, parameters: ISO18571Parameters | None = None) -> None:
        self.parameters = ISO18571Parameters() if parameters is None else parameters

    def options(self) -> dict[str, object]:
        return asdict(self.parameters)

    def evaluate(self, reference, comparison, *, t_s=None) -> dict[str, float]:
        dt = ISO_SAMPLING_INTERVAL_S
        if t_s is not None:
            steps = np.diff(np.asarray(t_s, dtype=float))
            dt = float(steps.mean())
            if steps.size == 0 or np.ptp(steps) > 1e-6 * dt:
                raise ValueError("ISO/TS 18571 needs a uniform time grid; resample first")
        rating = iso18571(reference, comparison, dt_s=dt, parameters=self.parameters)
        if not rating.success:
            raise ValueError(rating.message)
        return {k: getattr(rating, k) for k in self.keys}
