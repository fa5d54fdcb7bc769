"""Friction coefficient of a moving yarn from capstan (Rhodes-method) frictionometer readings.

Each reading is a yarn running at speed ``v`` over a friction roller with wrap
angle ``theta``; the input tension ``T1`` and output tension ``T2`` give the
capstan (Euler–Eytelwein) coefficient ``mu = ln(T2 / T1) / theta``. Readings at
the same speed are repeats: their mean and standard deviation are reported.
The fit is the ordinary least-squares line ``mu(v) = mu0 + slope v`` through
all readings (the paper's Figure 6 shows an approximately linear fall over
20–100 m/min), with the two-sided confidence band of the fitted mean line
``mu_hat(v) +- t_{n-2} s sqrt(1/n + (v - v_bar)^2 / S_vv)``.

Assumptions: the capstan law holds (no bending stiffness of the yarn, uniform
friction over the contact arc, steady running); repeats are independent; the
residual scatter is the same at all speeds. A scene uses the fit clamped to
the measured speed range (``simulator._contact.LinearMu``), because the
sliding speed on a vane (line speed, ~53 m/s) is far outside a 20–100 m/min
test range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from filwind._errors import UserError
from filwind._io import atomic_path
from filwind._schema import load_toml

__all__ = ["FrictionFit", "read_readings", "fit_friction", "write_fit", "load_fit", "plot_fit"]

MIN_SPEEDS = 3


@dataclass(frozen=True)
class FrictionFit:
    """Linear ``mu(v)`` fit of frictionometer readings.

    Attributes
    ----------
    status : {"finished"}
    message : str
    mu0 : float
        Intercept at ``v = 0`` [-].
    slope_s_m : float
        ``dmu/dv`` [s/m].
    mu0_se, slope_se : float
        Standard errors of the intercept and slope.
    v_min_m_s, v_max_m_s : float
        Measured speed range [m/s].
    residual_sd : float
        Residual standard deviation of ``mu`` about the line.
    r2 : float
        Coefficient of determination.
    confidence : float
        Level of the band (0.95).
    per_speed : DataFrame
        ``speed_m_s, mu_mean, mu_sd, n`` per distinct speed.
    band : DataFrame
        ``speed_m_s, mu_fit, mu_lower, mu_upper`` on a grid over the measured range.
    n_readings, n_speeds : int
        Work counters: readings used, distinct speeds.
    source : str
    """

    status: str
    message: str
    mu0: float
    slope_s_m: float
    mu0_se: float
    slope_se: float
    v_min_m_s: float
    v_max_m_s: float
    residual_sd: float
    r2: float
    confidence: float
    per_speed: pd.DataFrame = field(repr=False)
    band: pd.DataFrame = field(repr=False)
    n_readings: int = 0
    n_speeds: int = 0
    source: str = ""

    def mu(self, v_m_s):
        """Fitted ``mu`` at speeds [m/s] (no clamping; see ``LinearMu`` for that)."""
        return self.mu0 + self.slope_s_m * np.asarray(v_m_s, float)


def read_readings(path: str | Path) -> pd.DataFrame:
    """Read a readings CSV (``#`` lines are comments) and compute ``mu`` per reading.

    Columns: ``speed_m_min`` or ``speed_m_s``; ``input_tension_N``,
    ``output_tension_N``; ``wrap_angle_rad`` or ``wrap_angle_deg``; optional
    ``sample``. Returns columns ``speed_m_s, input_tension_N, output_tension_N,
    wrap_angle_rad, mu``.
    """
    path = Path(path)
    if not path.exists():
        raise UserError("file not found", file=path)
    try:
        df = pd.read_csv(path, comment="#", skipinitialspace=True)
    except Exception as err:  # pandas raises several types for malformed CSV
        raise UserError(f"cannot read CSV: {err}", file=path) from err
    cols = set(df.columns)

    def pick(a: str, b: str, scale: float) -> np.ndarray:
        if a in cols:
            return df[a].to_numpy(float) * scale
        if b in cols:
            return df[b].to_numpy(float)
        raise UserError(f"needs a column {a!r} or {b!r}; found {sorted(cols)}", file=path, field=a)

    speed = pick("speed_m_min", "speed_m_s", 1.0 / 60.0)
    theta = pick("wrap_angle_deg", "wrap_angle_rad", math.pi / 180.0)
    for c in ("input_tension_N", "output_tension_N"):
        if c not in cols:
            raise UserError(f"missing column; found {sorted(cols)}", file=path, field=c)
    t1 = df["input_tension_N"].to_numpy(float)
    t2 = df["output_tension_N"].to_numpy(float)
    for name, arr in (("speed", speed), ("wrap_angle", theta), ("input_tension_N", t1),
                      ("output_tension_N", t2)):
        bad = np.flatnonzero(~np.isfinite(arr) | (arr <= 0))
        if bad.size:
            raise UserError(f"must be positive and finite (row {int(bad[0]) + 1} of the data)", file=path,
                            field=name, value=float(arr[bad[0]]))
    low = np.flatnonzero(t2 < t1)
    if low.size:
        raise UserError(f"output tension below input tension in row {int(low[0]) + 1}: a capstan reading "
                        "needs T2 >= T1 (are the columns swapped?)", file=path, field="output_tension_N",
                        value=float(t2[low[0]]))
    return pd.DataFrame({"speed_m_s": speed, "input_tension_N": t1, "output_tension_N": t2,
                         "wrap_angle_rad": theta, "mu": np.log(t2 / t1) / theta})


def fit_friction(readings: pd.DataFrame, *, confidence: float = 0.95, source: str = "") -> FrictionFit:
    """Fit ``mu(v) = mu0 + slope v`` to readings from :func:`read_readings`.

    Raises :class:`~filwind.UserError` with fewer than three distinct speeds
    (a line and its scatter need at least three).
    """
    from scipy import stats

    v = readings["speed_m_s"].to_numpy(float)
    mu = readings["mu"].to_numpy(float)
    speeds = np.unique(np.round(v, 12))
    if speeds.size < MIN_SPEEDS:
        raise UserError(f"needs readings at >= {MIN_SPEEDS} distinct speeds to fit mu(v) with a band, got "
                        f"{speeds.size}", file=source or None, field="speed", value=speeds.tolist())
    n = v.size
    vbar = v.mean()
    svv = float(np.sum((v - vbar) ** 2))
    slope = float(np.sum((v - vbar) * (mu - mu.mean())) / svv)
    mu0 = float(mu.mean() - slope * vbar)
    res = mu - (mu0 + slope * v)
    s = float(math.sqrt(np.sum(res ** 2) / (n - 2)))
    slope_se = s / math.sqrt(svv)
    mu0_se = s * math.sqrt(1.0 / n + vbar ** 2 / svv)
    sst = float(np.sum((mu - mu.mean()) ** 2))
    r2 = 1.0 - float(np.sum(res ** 2)) / sst if sst > 0 else 1.0
    tq = float(stats.t.ppf(0.5 + confidence / 2, n - 2))
    grid = np.linspace(v.min(), v.max(), 21)
    half = tq * s * np.sqrt(1.0 / n + (grid - vbar) ** 2 / svv)
    fit = mu0 + slope * grid
    groups = readings.assign(_v=np.round(v, 12)).groupby("_v")["mu"]
    per = pd.DataFrame({"speed_m_s": groups.mean().index.to_numpy(float),
                        "mu_mean": groups.mean().to_numpy(), "mu_sd": groups.std(ddof=1).fillna(0.0).to_numpy(),
                        "n": groups.size().to_numpy()})
    band = pd.DataFrame({"speed_m_s": grid, "mu_fit": fit, "mu_lower": fit - half, "mu_upper": fit + half})
    return FrictionFit("finished", f"linear fit of {n} readings at {speeds.size} speeds, r2 = {r2:.3f}",
                       mu0, slope, mu0_se, slope_se, float(v.min()), float(v.max()), s, r2, confidence,
                       per, band, n, int(speeds.size), source)


def write_fit(fit: FrictionFit, path: str | Path) -> Path:
    """Write the fit as TOML (``[friction_fit]`` plus per-speed and band tables), atomically."""
    import tomli_w

    doc = {"friction_fit": {
        "kind": "linear", "mu0": fit.mu0, "slope_s_m": fit.slope_s_m, "mu0_se": fit.mu0_se,
        "slope_se": fit.slope_se, "v_min_m_s": fit.v_min_m_s, "v_max_m_s": fit.v_max_m_s,
        "residual_sd": fit.residual_sd, "r2": fit.r2, "confidence": fit.confidence,
        "n_readings": fit.n_readings, "n_speeds": fit.n_speeds, "source": fit.source,
        "note": "mu(v) = mu0 + slope_s_m * v, valid on [v_min_m_s, v_max_m_s]; scenes clamp outside",
    },
        "per_speed": {c: fit.per_speed[c].tolist() for c in fit.per_speed.columns},
        "band": {c: fit.band[c].tolist() for c in fit.band.columns}}
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(tomli_w.dumps(doc))
    return path


def load_fit(path: str | Path) -> dict:
    """Read ``[friction_fit]`` from a TOML written by :func:`write_fit` (UserError naming the key)."""
    doc = load_toml(path)
    fit = doc.get("friction_fit")
    if not isinstance(fit, dict):
        raise UserError("missing table [friction_fit] (write it with `filwind friction`)", file=path,
                        field="friction_fit")
    out = {}
    for key in ("mu0", "slope_s_m", "v_min_m_s", "v_max_m_s"):
        val = fit.get(key)
        if not isinstance(val, (int, float)) or isinstance(val, bool) or not math.isfinite(val):
            raise UserError("must be a finite number", file=path, field=f"friction_fit.{key}", value=val)
        out[key] = float(val)
    if out["v_max_m_s"] <= out["v_min_m_s"]:
        raise UserError("must exceed v_min_m_s", file=path, field="friction_fit.v_max_m_s",
                        value=out["v_max_m_s"])
    lo = out["mu0"] + out["slope_s_m"] * np.array([out["v_min_m_s"], out["v_max_m_s"]])
    if np.any(lo < 0):
        raise UserError("the fitted mu is negative inside its own speed range", file=path,
                        field="friction_fit.slope_s_m", value=out["slope_s_m"])
    return out


def plot_fit(fit: FrictionFit, readings: pd.DataFrame, path: str | Path) -> Path:
    """Readings, per-speed means with spread, the fit and its band (speed in m/min, as Fig. 6)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    k = 60.0
    ax.plot(readings["speed_m_s"] * k, readings["mu"], ".", color="0.6", label="readings")
    ax.errorbar(fit.per_speed["speed_m_s"] * k, fit.per_speed["mu_mean"], yerr=fit.per_speed["mu_sd"],
                fmt="o", color="k", capsize=3, label="mean ± sd")
    ax.plot(fit.band["speed_m_s"] * k, fit.band["mu_fit"], "-", color="C0",
            label=f"fit: {fit.mu0:.4f} {fit.slope_s_m / k:+.2e} v[m/min]")
    ax.fill_between(fit.band["speed_m_s"] * k, fit.band["mu_lower"], fit.band["mu_upper"], color="C0",
                    alpha=0.2, label=f"{fit.confidence:.0%} band of the mean line")
    ax.set_xlabel("yarn speed [m/min]")
    ax.set_ylabel("dynamic friction coefficient μ [-]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=120)
    plt.close(fig)
    return path
