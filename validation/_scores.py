"""All agreement scores of one compared quantity, on a common time base.

:func:`score` is the one entry point the command line (``filwind score``),
the validation report and user scripts share: it checks the two series,
restricts them to their time overlap, resamples them onto a common grid,
evaluates every series metric of :data:`validation.METRICS` and the
ISO/TS 18571 rating (on its prescribed 10 kHz grid), and returns a frozen
:class:`Scores`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from scipy.interpolate import CubicSpline

from filwind._errors import UserError

from ._iso18571 import ISO_SAMPLING_INTERVAL_S, ISO18571Metric, ISO18571Parameters, ISO18571Rating, iso18571
from ._metrics import METRICS, NRMSE_NORMS, Metric, NRMSEMetric

__all__ = ["Scores", "score", "UNIT_SUFFIXES", "INTERPOLATIONS"]

#: unit suffixes recognised on value columns (longest match wins)
UNIT_SUFFIXES = ("m_s2", "m_s", "rad_s2", "rad_s", "N_m", "kg_m", "mm", "um", "m", "px", "N", "Pa",
                 "rad", "deg", "s", "Hz", "K", "1")

INTERPOLATIONS = ("cubic", "linear")

#: most samples of the common grid; a finer default step is coarsened (and said)
MAX_GRID_SAMPLES = 2_000_000



def _excluded_steps(s: _Series, t0: float, t1: float) -> float:
    """How many of its own median sampling steps of `s` fall outside [t0, t1]."""
    return ((t0 - s.t[0]) + (s.t[-1] - t1)) / float(np.median(np.diff(s.t)))


@dataclass(frozen=True)
class _Series:
    label: str
    column: str
    unit: str
    t: np.ndarray
    v: np.ndarray


@dataclass(frozen=True)
class Scores:
    """Agreement of a comparison series with a reference series.

    Attributes
    ----------
    quantity : str
        What was compared (the reference's value column unless given).
    unit : str
        Unit suffix of the value columns (``""`` for bare arrays).
    reference_label, comparison_label : str
        Where each series came from (file name or ``"reference"``).
    reference_column, comparison_column : str
    t_start_s, t_end_s : float
        The time overlap actually scored [s].
    overlap_reference, overlap_comparison : float
        Fraction of each input's time span inside the overlap (1 = all).
    n_samples : int
        Samples of the common grid the series metrics use.
    dt_s : float
        Step of that grid [s] (the finer input step unless given).
    interpolation : str
        ``"cubic"`` (not-a-knot spline) or ``"linear"``; ``"none"`` when
        both inputs already shared their time stamps.
    values : Mapping[str, Mapping[str, float]]
        Metric name -> {key: value}, e.g. ``values["sprague-geers"]["M"]``.
    options : Mapping[str, Mapping[str, object]]
        Metric name -> its options (e.g. the NRMSE normalisation stated).
    errors : Mapping[str, str]
        Metric name -> why it is undefined for these data.
    iso : ISO18571Rating or None
        The full ISO/TS 18571 rating (grade, shift, sub-scores) if requested.
    n_iso_samples : int
        Samples of the 10 kHz grid the ISO rating used.
    status : str
        ``"ok"``, ``"partial"`` (some metric undefined, or partial overlap)
        or ``"failed"`` (nothing could be scored).
    message : str
        Notes and warnings, ``"; "``-separated.
    n_metrics_evaluated : int
        Work counter: metrics evaluated successfully.
    """

    quantity: str
    unit: str
    reference_label: str
    comparison_label: str
    reference_column: str
    comparison_column: str
    t_start_s: float
    t_end_s: float
    overlap_reference: float
    overlap_comparison: float
    n_samples: int
    dt_s: float
    interpolation: str
    values: Mapping[str, Mapping[str, float]]
    options: Mapping[str, Mapping[str, object]]
    errors: Mapping[str, str]
    iso: ISO18571Rating | None
    n_iso_samples: int
    status: str
    message: str
    n_metrics_evaluated: int = field(default=0)

    @property
    def success(self) -> bool:
        return self.status != "failed"

    def to_dict(self) -> dict[str, object]:
        """JSON-ready nested dict (NaN becomes null through ``filwind._io``)."""
        return {
            "quantity": self.quantity, "unit": self.unit, "status": self.status, "message": self.message,
            "reference": {"label": self.reference_label, "column": self.reference_column},
            "comparison": {"label": self.comparison_label, "column": self.comparison_column},
            "overlap": {"t_start_s": self.t_start_s, "t_end_s": self.t_end_s,
                        "fraction_reference": self.overlap_reference,
                        "fraction_comparison": self.overlap_comparison},
            "grid": {"n_samples": self.n_samples, "dt_s": self.dt_s, "interpolation": self.interpolation},
            "scores": {name: dict(v) for name, v in self.values.items()},
            "options": {name: dict(v) for name, v in self.options.items()},
            "errors": dict(self.errors),
            "iso18571": None if self.iso is None else {**self.iso.to_dict(), "n_samples": self.n_iso_samples,
                                                         "dt_s": ISO_SAMPLING_INTERVAL_S},
            "n_metrics_evaluated": self.n_metrics_evaluated,
        }

    def table(self) -> str:
        """A plain-text table of every score, for the terminal."""
        lines = [f"{self.quantity} [{self.unit or '-'}]: {self.comparison_label} vs {self.reference_label}",
                 f"  overlap {self.t_start_s:.6g} .. {self.t_end_s:.6g} s "
                 f"({100 * self.overlap_reference:.1f} % of reference, "
                 f"{100 * self.overlap_comparison:.1f} % of comparison), "
                 f"{self.n_samples} samples at dt = {self.dt_s:.4g} s ({self.interpolation})"]
        for name, vals in self.values.items():
            note = ""
            if name == "nrmse":
                note = f"   (norm: {self.options['nrmse']['norm_definition']} of reference)"
            if name == "iso18571" and self.iso is not None:
                note = (f"   grade {self.iso.grade}, shift {self.iso.shift_samples} samples "
                        f"at 10 kHz, {self.n_iso_samples} samples")
            body = "  ".join(f"{k} = {v:.6g}" for k, v in vals.items())
            lines.append(f"  {name:<14} {body}{note}")
        for name, why in self.errors.items():
            lines.append(f"  {name:<14} undefined: {why}")
        lines.append(f"  status: {self.status}" + (f" ({self.message})" if self.message else ""))
        return "\n".join(lines)


# ---------------------------------------------------------------------------
# input coercion
# ---------------------------------------------------------------------------

def _unit_of(column: str) -> str:
    for unit in sorted(UNIT_SUFFIXES, key=len, reverse=True):
        if column.endswith("_" + unit) and len(column) > len(unit) + 1:
            return unit
    return ""


def _coerce(obj, *, label: str, column: str | None) -> _Series:
    """Turn one input into (t, v) float arrays; UserError naming label and column."""
    if isinstance(obj, pd.DataFrame):
        if "t_s" not in obj.columns:
            hint = [c for c in obj.columns if str(c).startswith("t_") or str(c) in ("t", "time")]
            raise UserError("no time column `t_s` (times must be in seconds)" +
                            (f"; found {hint}" if hint else ""), file=label, field="t_s")
        candidates = [c for c in obj.columns if c != "t_s"]
        if column is None:
            if len(candidates) != 1:
                raise UserError(f"expected `t_s` and exactly one value column, found {candidates}; "
                                "choose one with --column/`columns=`", file=label, field="columns")
            column = str(candidates[0])
        elif column not in obj.columns:
            raise UserError(f"missing value column; found {list(obj.columns)}", file=label, field=column)
        unit = _unit_of(column)
        if not unit:
            raise UserError(f"value column needs a unit suffix (one of {', '.join(UNIT_SUFFIXES)})",
                            file=label, field=column)
        t_raw, v_raw = obj["t_s"].to_numpy(), obj[column].to_numpy()
    else:
        if isinstance(obj, tuple) and len(obj) == 2:
            t_raw, v_raw = obj
        else:
            arr = np.asarray(obj)
            if arr.ndim != 2 or arr.shape[1] != 2:
                raise UserError(f"a series must be a DataFrame, a (t_s, values) pair or an (n, 2) array, "
                                f"got shape {arr.shape}", file=label, field="t_s")
            t_raw, v_raw = arr[:, 0], arr[:, 1]
        column, unit = column or "value", ""
    out = []
    for name, raw in (("t_s", t_raw), (column, v_raw)):
        try:
            a = np.asarray(raw, dtype=float)
        except (TypeError, ValueError) as err:
            raise UserError(f"values are not numeric: {err}", file=label, field=name) from err
        if a.ndim != 1:
            raise UserError(f"must be one-dimensional, got shape {a.shape}", file=label, field=name)
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise UserError(f"{bad.size} non-finite value(s), first at row {bad[0]}", file=label, field=name,
                            value=float(a[bad[0]]))
        out.append(a)
    t, v = out
    if t.size != v.size:
        raise UserError(f"`t_s` has {t.size} values but the series has {v.size}", file=label, field=column)
    if t.size < 2:
        raise UserError(f"need at least 2 samples, got {t.size}", file=label, field="t_s")
    steps = np.diff(t)
    if not np.all(steps > 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        raise UserError(f"time must be strictly increasing; row {k + 1} is not after row {k}",
                        file=label, field="t_s", value=float(t[k + 1]))
    return _Series(label=label, column=column, unit=unit, t=t, v=v)


def _resolve_metrics(metrics, nrmse_norm: str, iso_parameters: ISO18571Parameters | None) -> list[Metric]:
    if metrics is None:
        chosen = [name for name, cls in METRICS.items() if cls.kind == "series"]
    else:
        chosen = list(metrics)
    out = []
    for m in chosen:
        if isinstance(m, Metric):
            inst = m
        elif isinstance(m, str) and m in METRICS:
            if m == "nrmse":
                inst = NRMSEMetric(norm=nrmse_norm)
            elif m == "iso18571":
                inst = ISO18571Metric(parameters=iso_parameters)
            else:
                inst = METRICS[m]()
        else:
            raise ValueError(f"`metrics` entries must be Metric instances or names in {tuple(METRICS)}, got {m!r}")
        if inst.kind != "series":
            raise ValueError(f"metric {inst.name!r} compares paths, not time series")
        out.append(inst)
    return out


def _interpolant(s: _Series, method: str):
    if method == "linear":
        return lambda tq: np.interp(tq, s.t, s.v)
    if s.t.size < 4:
        return lambda tq: np.interp(tq, s.t, s.v)
    return CubicSpline(s.t, s.v, bc_type="not-a-knot", extrapolate=False)


def _grid(t0: float, t1: float, dt: float) -> np.ndarray:
    n = int(math.floor((t1 - t0) / dt * (1.0 + 1e-12))) + 1
    return np.minimum(t0 + dt * np.arange(n), t1)


# ---------------------------------------------------------------------------
# public function
# ---------------------------------------------------------------------------

def score(reference, comparison, *, metrics: Sequence[str | Metric] | None = None,
          nrmse_norm: str = "range", interpolation: str = "cubic", dt_s: float | None = None,
          iso_parameters: ISO18571Parameters | None = None,
          labels: tuple[str, str] = ("reference", "comparison"),
          columns: tuple[str | None, str | None] = (None, None),
          quantity: str | None = None) -> Scores:
    """Every agreement score of `comparison` against `reference`.

    Parameters
    ----------
    reference, comparison : DataFrame, (t_s, values) pair or ndarray of shape (n, 2)
        The measured (trusted) and the computed series. A DataFrame has a
        ``t_s`` column [s] and one value column whose name carries its unit
        suffix (``x_m``, ``tension_N``, ``angle_rad``); both value columns
        must have the same unit. Times strictly increasing, values finite.
    metrics : sequence of str or Metric, optional
        Names in :data:`validation.METRICS` (kind ``"series"``) or
        instances; default all series metrics, ISO/TS 18571 included.
    nrmse_norm : str, default "range"
        Normalisation of the NRMSE, see :data:`validation.NRMSE_NORMS`.
    interpolation : {"cubic", "linear"}
        How both series are resampled onto the common grid: a not-a-knot
        cubic spline (third-order accurate for smooth signals) or linear
        (no overshoot at kinks). Not used when both inputs already share
        their time stamps over the overlap.
    dt_s : float, optional
        Step of the common grid [s]; default the smaller of the two median
        input steps, coarsened if the grid would exceed
        ``MAX_GRID_SAMPLES`` (2e6) samples (said in ``message``).
    iso_parameters : ISO18571Parameters, optional
    labels : (str, str)
        Names for messages and errors (the CLI passes the file names).
    columns : (str or None, str or None)
        Value columns to use when a DataFrame has several.
    quantity : str, optional
        Name of the compared quantity; default the reference value column.

    Returns
    -------
    Scores

    Raises
    ------
    UserError
        A bad series (missing ``t_s``, several value columns, non-finite
        values, non-increasing time, fewer than 2 samples), mismatched
        units, or no time overlap, naming the label and the column.
    ValueError
        Bad options.

    Warns
    -----
    UserWarning
        When the series only partly overlap in time; only the overlap is
        scored and the fractions are reported.

    Notes
    -----
    Model assumptions: both series are samples of continuous signals that
    the chosen interpolant reproduces between samples (no aliasing), on
    the same clock (align first: time offset and drift are the alignment
    step's job), in the same unit. The ISO/TS 18571 rating is computed on
    a 10 kHz grid starting at the overlap start, as the standard requires;
    the other metrics on the common grid.
    """
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"`interpolation` must be one of {INTERPOLATIONS}, got {interpolation!r}")
    if nrmse_norm not in NRMSE_NORMS:
        raise ValueError(f"`nrmse_norm` must be one of {tuple(NRMSE_NORMS)}, got {nrmse_norm!r}")
    if dt_s is not None and not dt_s > 0.0:
        raise ValueError(f"`dt_s` must be positive, got {dt_s}")
    chosen = _resolve_metrics(metrics, nrmse_norm, iso_parameters)
    ref = _coerce(reference, label=labels[0], column=columns[0])
    cmp = _coerce(comparison, label=labels[1], column=columns[1])
    if ref.unit != cmp.unit:
        raise UserError(f"unit {cmp.unit!r} differs from the reference's {ref.unit!r} ({ref.column}); "
                        "convert to the same unit first", file=cmp.label, field=cmp.column)
    t0, t1 = max(ref.t[0], cmp.t[0]), min(ref.t[-1], cmp.t[-1])
    if not t1 > t0:
        raise UserError(f"no time overlap: reference covers {ref.t[0]:.6g}..{ref.t[-1]:.6g} s, "
                        f"comparison {cmp.t[0]:.6g}..{cmp.t[-1]:.6g} s", file=cmp.label, field="t_s")
    notes: list[str] = []
    frac_ref = (t1 - t0) / (ref.t[-1] - ref.t[0])
    frac_cmp = (t1 - t0) / (cmp.t[-1] - cmp.t[0])
    # partial: a series loses more than one of its own sampling steps
    partial = max(_excluded_steps(ref, t0, t1), _excluded_steps(cmp, t0, t1)) > 1.0 + 1e-9
    if partial:
        notes.append(f"partial time overlap: scored {t0:.6g}..{t1:.6g} s, "
                     f"{100 * frac_ref:.1f} % of reference and {100 * frac_cmp:.1f} % of comparison")
        warnings.warn(notes[-1], UserWarning, stacklevel=2)

    in_ref = (ref.t >= t0) & (ref.t <= t1)
    in_cmp = (cmp.t >= t0) & (cmp.t <= t1)
    shared = (dt_s is None and in_ref.sum() == in_cmp.sum() >= 2
              and np.allclose(ref.t[in_ref], cmp.t[in_cmp], rtol=0.0, atol=1e-12 * max(1.0, abs(t1))))
    f_ref, f_cmp = _interpolant(ref, interpolation), _interpolant(cmp, interpolation)
    if shared:
        t, m, c, method = ref.t[in_ref], ref.v[in_ref], cmp.v[in_cmp], "none"
        step = float(np.median(np.diff(t)))
    else:
        step = dt_s if dt_s is not None else min(np.median(np.diff(ref.t)), np.median(np.diff(cmp.t)))
        if (t1 - t0) / step + 1 > MAX_GRID_SAMPLES:
            step = (t1 - t0) / (MAX_GRID_SAMPLES - 1)
            notes.append(f"common grid coarsened to dt = {step:.4g} s ({MAX_GRID_SAMPLES} samples)")
        t = _grid(t0, t1, step)
        m, c, method = f_ref(t), f_cmp(t), interpolation
    if t.size < 2:
        raise UserError(f"the time overlap {t0:.6g}..{t1:.6g} s is shorter than one sampling step",
                        file=cmp.label, field="t_s")
    values: dict[str, dict[str, float]] = {}
    options: dict[str, dict[str, object]] = {}
    errors: dict[str, str] = {}
    iso_rating, n_iso = None, 0
    for metric in chosen:
        options[metric.name] = metric.options()
        if isinstance(metric, ISO18571Metric):
            t_iso = _grid(t0, t1, ISO_SAMPLING_INTERVAL_S)
            n_iso = t_iso.size
            try:
                iso_rating = iso18571(f_ref(t_iso), f_cmp(t_iso), dt_s=ISO_SAMPLING_INTERVAL_S,
                                      parameters=metric.parameters)
            except ValueError as err:
                errors[metric.name] = str(err)
                continue
            if iso_rating.success:
                values[metric.name] = {k: getattr(iso_rating, k) for k in metric.keys}
            else:
                errors[metric.name] = iso_rating.message
            continue
        try:
            values[metric.name] = metric.evaluate(m, c, t_s=t)
        except ValueError as err:
            errors[metric.name] = str(err)
    notes.extend(f"{name} undefined: {why}" for name, why in errors.items())
    if not values:
        status = "failed"
    elif errors or partial:
        status = "partial"
    else:
        status = "ok"
    return Scores(quantity=quantity or ref.column, unit=ref.unit, reference_label=ref.label,
                  comparison_label=cmp.label, reference_column=ref.column, comparison_column=cmp.column,
                  t_start_s=float(t0), t_end_s=float(t1), overlap_reference=float(frac_ref),
                  overlap_comparison=float(frac_cmp), n_samples=int(t.size),
                  dt_s=float(step), interpolation=method, values=values, options=options,
                  errors=errors, iso=iso_rating, n_iso_samples=n_iso, status=status,
                  message="; ".join(notes), n_metrics_evaluated=len(values))
