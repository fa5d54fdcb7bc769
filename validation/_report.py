"""The validation report: one self-contained ``report.html`` plus the numbers.

:func:`write_report` writes into a folder

* ``report.html``: every figure embedded as a base64 PNG (no external
  files, opens offline): trajectories overlaid in image and physical
  coordinates, error against time, the reversing-gap timeline with
  uncertainty, the score table, the V&V 20 statements, the simulation's
  numerical error estimate next to the validation error, and what run time
  buys what accuracy (from a work-precision CSV when one is given);
* ``scores.json``: :meth:`Validation.summary` (every number in the report);
* CSV tables: ``alignment``, ``camera``, ``comparisons``, ``scores`` (long
  form: quantity, metric, key, value), ``series_<quantity>`` (per-frame
  measured, simulated, error), ``gap_simulated``, ``gap_footage``,
  ``gap_estimates``, ``vv20``, ``numerical`` and ``work_precision``.

All files are written atomically.
"""

from __future__ import annotations

import base64
import html
import io
import os
from pathlib import Path

import numpy as np
import pandas as pd

from filwind import UserError
from filwind._io import atomic_path, read_table, write_json, write_table

from ._validate import Validation

__all__ = ["write_report", "read_work_precision"]


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _img(b64: str, caption: str) -> str:
    return (f'<figure><img src="data:image/png;base64,{b64}" alt="{html.escape(caption)}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def _table(df: pd.DataFrame) -> str:
    return df.to_html(index=False, float_format=lambda v: f"{v:.6g}", na_rep="—", border=0,
                      classes="t")


def read_work_precision(path: str | os.PathLike) -> pd.DataFrame:
    """Read a work-precision CSV (one row per run: a wall-time and an error column).

    The wall-time column is the first whose name contains ``wall`` (or ends
    in ``time_s``), the error column the first containing ``err``; ``case``
    and ``integrator`` (or ``method``) columns, as ``filwind bench
    work-precision`` writes them, group the runs.

    Returns
    -------
    DataFrame
        ``case, method, wall_s, error`` (``setting`` too when present).

    Raises
    ------
    UserError
        No such file, or no wall-time or error column (naming the columns found).
    """
    df = read_table(path)
    wall = next((c for c in df.columns if "wall" in c.lower()), None) or \
        next((c for c in df.columns if c.lower().endswith("time_s")), None)
    err = next((c for c in df.columns if c.lower() == "error"), None) or \
        next((c for c in df.columns if "err" in c.lower() and "metric" not in c.lower()), None)
    if wall is None or err is None:
        raise UserError(f"needs a wall-time and an error column; found {list(df.columns)}",
                        file=path, field="wall_s" if wall is None else "error")
    method = next((c for c in ("method", "integrator", "name") if c in df.columns), None)
    out = pd.DataFrame({"case": df["case"].astype(str) if "case" in df.columns else "all",
                        "method": df[method].astype(str) if method else "run",
                        "wall_s": pd.to_numeric(df[wall], errors="coerce"),
                        "error": pd.to_numeric(df[err], errors="coerce")})
    if "setting" in df.columns:
        out["setting"] = df["setting"]
    out = out[np.isfinite(out["wall_s"]) & np.isfinite(out["error"]) & (out["wall_s"] > 0)]
    out.attrs["columns"] = (wall, err)
    return out


def _fig_image(v: Validation) -> str | None:
    import matplotlib.pyplot as plt

    c = v.curves
    if not c:
        return None
    t_cam, t_sim = c["t_cam_s"], c["t_sim_s"]
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    axis = v.station_axis
    for j, s in enumerate(v.stations_px):
        w_c, w_s = c["w_cam_px"][:, j], c["w_sim_px"][:, j]
        t_c = v.alignment.to_sim_time(t_cam)
        ax[0].plot(t_c * 1e3, w_c, ".", ms=2.5, label=f"footage, station {j + 1}" if j == 0 else None,
                   color="k")
        ax[0].plot(t_sim * 1e3, w_s, "-", lw=1, label=f"simulation, station {j + 1}" if j == 0 else None,
                   color=f"C{j}")
    ax[0].set_xlabel("simulation time [ms]")
    ax[0].set_ylabel(f"traverse position {'yx'[axis]}_px [px]")
    ax[0].set_title("image coordinates (footage on the aligned clock)", fontsize=10)
    ax[0].legend(fontsize=8)
    scale = v.camera["metres_per_pixel"]
    for j in range(len(v.stations_px)):
        w_c = c["w_cam_px"][:, j]
        ref = np.nanmean(w_c)
        ax[1].plot(v.alignment.to_sim_time(t_cam) * 1e3, (w_c - ref) * scale * 1e3, ".", ms=2.5,
                   color="k")
        ax[1].plot(t_sim * 1e3, (c["w_sim_px"][:, j] - ref) * scale * 1e3, "-", lw=1, color=f"C{j}",
                   label=f"station {j + 1}")
    ax[1].set_xlabel("simulation time [ms]")
    ax[1].set_ylabel("traverse displacement [mm]")
    ax[1].set_title(f"physical coordinates ({scale * 1e6:.2f} um/px, about the footage mean)", fontsize=10)
    ax[1].legend(fontsize=8)
    return _png(fig)


def _fig_error(v: Validation) -> str | None:
    import matplotlib.pyplot as plt

    shown = [c for c in v.comparisons if c.scores is not None]
    groups = [(u, [c for c in shown if c.unit == u]) for u in ("px", "rad", "m", "N")]
    groups = [(u, cs) for u, cs in groups if cs]
    if not groups:
        return None
    fig, axes = plt.subplots(len(groups), 1, figsize=(11, 2.8 * len(groups)), squeeze=False)
    mpp = v.camera["metres_per_pixel"]
    for ax, (unit, comps) in zip(axes[:, 0], groups):
        for j, c in enumerate(comps):
            ax.plot(c.t_cam_s * 1e3, c.error, "-", lw=0.8, label=c.name, color=f"C{j}")
        ax.axhline(0, color="0.5", lw=0.5)
        ax.set_ylabel(f"simulated - measured [{unit}]")
        if unit == "px":
            sec = ax.secondary_yaxis("right", functions=(lambda p: p * mpp * 1e3,
                                                         lambda m: m / (mpp * 1e3)))
            sec.set_ylabel("[mm]")
        ax.legend(fontsize=8, ncol=len(comps))
    axes[0, 0].set_title("error against time (camera model applied to the simulation)")
    axes[-1, 0].set_xlabel("camera time [ms]")
    return _png(fig)


def _fig_gap(v: Validation) -> str | None:
    import matplotlib.pyplot as plt

    gs, gf = v.gap_simulated, v.gap_footage
    if not len(gs) and not len(gf):
        return None
    fig, ax = plt.subplots(figsize=(11, 3.6))
    if len(gf):
        t = gf["t_last_contact_s"].to_numpy(float) * 1e3
        ax.plot(t, gf["n_gap_frames"] * v.camera["frame_period_s"] * 1e6, "s", mfc="none", color="0.4",
                label="footage: gap frames x T_f")
        if "fitted_duration_s" in gf:
            ax.errorbar(t, gf["fitted_duration_s"] * 1e6, yerr=2 * gf["fitted_u_s"] * 1e6, fmt="o",
                        color="k", ms=4, capsize=2, label="footage: fitted gap function (+-2u)")
    if len(gs):
        t = gs["start_cam_s"].to_numpy(float) * 1e3 if "start_cam_s" in gs else gs["start_s"] * 1e3
        ax.plot(t, gs["duration_s"] * 1e6, "^", color="C3", label="simulation: zero contact force")
        if gs["visible_s"].notna().any():
            ax.plot(t, gs["visible_s"] * 1e6, "v", color="C1", label="simulation: seen by the camera model")
    for name, est in v.gap_estimates.items():
        if est:
            color = {"counting": "C0", "fitted": "C2"}.get(name, "C4")
            ax.axhspan((est.duration_s - 2 * est.u_duration_s) * 1e6,
                       (est.duration_s + 2 * est.u_duration_s) * 1e6, color=color, alpha=0.15)
            ax.axhline(est.duration_s * 1e6, color=color, lw=1,
                       label=f"pooled {name}: {est.duration_s * 1e6:.1f} +- {2 * est.u_duration_s * 1e6:.1f} us (2u)")
    ax.axhline(v.camera["frame_period_s"] * 1e6, color="0.7", ls=":", lw=1, label="one frame period")
    ax.set_xlabel("camera time [ms]")
    ax.set_ylabel("gap duration [us]")
    ax.set_title("reversing gap timeline")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1))
    return _png(fig)


def _fig_wp(wp: pd.DataFrame) -> str:
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(wp["case"]))[:6]
    fig, axes = plt.subplots(1, len(cases), figsize=(4.2 * len(cases), 3.6), squeeze=False)
    wall, err = wp.attrs.get("columns", ("wall_s", "error"))
    for ax, case in zip(axes[0], cases):
        for name, g in wp[wp["case"] == case].groupby("method"):
            g = g.sort_values("wall_s")
            ax.loglog(g["wall_s"], g["error"].abs(), "o-", ms=3, label=name)
        ax.set_title(case, fontsize=10)
        ax.set_xlabel(f"wall time [s] ({wall})")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7)
    axes[0, 0].set_ylabel(f"error ({err})")
    fig.suptitle("what run time buys what accuracy")
    return _png(fig)


def _score_rows(v: Validation) -> pd.DataFrame:
    rows = []
    for c in v.comparisons:
        if c.scores is None:
            rows.append((c.name, "—", "status", np.nan, c.message))
            continue
        for metric, vals in c.scores.values.items():
            for key, val in vals.items():
                rows.append((c.name, metric, key, val, ""))
        for metric, why in c.scores.errors.items():
            rows.append((c.name, metric, "undefined", np.nan, why))
    return pd.DataFrame(rows, columns=["quantity", "metric", "key", "value", "note"])


def _vv_rows(v: Validation) -> pd.DataFrame:
    return pd.DataFrame([{"quantity": s.quantity, "unit": s.unit, "S": s.S, "D": s.D, "E": s.E,
                          "u_num": s.u_num, "u_input": s.u_input, "u_D": s.u_D, "u_val": s.u_val,
                          "k": s.k, "E_minus_k_u_val": s.interval[0], "E_plus_k_u_val": s.interval[1],
                          "resolved": s.resolved} for s in v.statements])


def write_report(validation: Validation, out_dir: str | os.PathLike, *,
                 work_precision: str | os.PathLike | None = None, title: str = "filwind validation"
                 ) -> Path:
    """Write ``report.html``, ``scores.json`` and the CSV tables into `out_dir`.

    Parameters
    ----------
    validation : Validation
        Result of :func:`validation.validate` (a failed one gives a report
        that says why).
    out_dir : path
    work_precision : path, optional
        Work-precision CSV (``filwind bench work-precision`` output); shown as
        a figure and table when given.
    title : str

    Returns
    -------
    Path
        The ``report.html`` written.
    """
    import matplotlib

    matplotlib.use("Agg")
    v = validation
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    wp = read_work_precision(work_precision) if work_precision is not None else None

    summary = v.summary()
    if wp is not None:
        summary["work_precision"] = {"file": str(work_precision), "runs": wp.to_dict("records")}
    write_json(summary, out / "scores.json")
    used_first = sorted(v.alignments, key=lambda a: a.method != v.alignment.method)
    align = pd.DataFrame([{k: (str(val) if isinstance(val, list) else val)
                           for k, val in a.summary().items()} for a in used_first])
    camera = pd.DataFrame([v.camera])
    comps = pd.DataFrame([{k: val for k, val in c.summary().items() if k != "scores"}
                          for c in v.comparisons])
    scores = _score_rows(v)
    gap_est = pd.DataFrame([e.summary() for e in v.gap_estimates.values()])
    vv = _vv_rows(v)
    num_rows = [{"quantity": k, **{kk: vv_ for kk, vv_ in d.items() if not isinstance(vv_, list)}}
                for k, d in v.numerical.items() if isinstance(d, dict)]
    numerical = pd.DataFrame(num_rows)
    tables = {"alignment": align, "camera": camera, "comparisons": comps, "scores": scores,
              "gap_simulated": v.gap_simulated, "gap_footage": v.gap_footage,
              "gap_estimates": gap_est, "vv20": vv, "numerical": numerical}
    if wp is not None:
        tables["work_precision"] = wp
    for name, df in tables.items():
        write_table(df, out / name, fmt="csv")
    for c in v.comparisons:
        write_table(c.to_frame(), out / f"series_{c.name}", fmt="csv")

    parts = [f"<h1>{html.escape(title)}</h1>",
             f"<p><b>Status:</b> {html.escape(v.status)} — {html.escape(v.message)}</p>",
             f"<p>Simulation: <code>{html.escape(v.sim_dir)}</code><br>Footage tracks: "
             f"<code>{html.escape(v.track_dir)}</code><br>{v.n_frames} frames; validation took "
             f"{v.wall_s:.2f} s.</p>",
             "<h2>Camera applied to the simulation</h2>", _table(camera),
             "<h2>Time alignment</h2>",
             "<p>Convention: t_sim = offset + drift · t_cam. The first row is the estimator "
             "used; the others are cross-checks.</p>",
             _table(align[["method", "status", "offset_s", "u_offset_s", "drift", "u_drift",
                           "correlation", "n_used", "overlap_s", "message"]])]
    for fig, cap in ((_fig_image(v), "Filament at the stations: footage against simulation, image "
                      "and physical coordinates"),
                     (_fig_error(v), "Error against time at each station")):
        if fig:
            parts.append(_img(fig, cap))
    if len(comps):
        parts += ["<h2>Compared quantities</h2>", _table(comps)]
    if len(scores):
        wide = scores[scores["key"].isin(["nrmse", "M", "P", "C", "U", "R", "distance", "RC"])]
        parts += ["<h2>Score table</h2>",
                  "<p>Every score (long form in <code>scores.csv</code>). ISO/TS 18571's phase "
                  "tolerance is 20 % of the window; use it for whole-trajectory agreement, not "
                  "for the timing of the gap.</p>", _table(wide if len(wide) else scores)]
    parts.append("<h2>Reversing gap</h2>")
    fig = _fig_gap(v)
    if fig:
        parts.append(_img(fig, "Gap timeline: per-handover estimates and pooled values with "
                               "2u bands"))
    if len(gap_est):
        parts.append(_table(gap_est[["method", "status", "duration_s", "u_duration_s", "n_events",
                                     "n_gap_frames", "exposure_correction_s", "phase_p_value",
                                     "message"]]))
    parts.append("<h2>V&amp;V 20 statements</h2>")
    if v.statements:
        parts.append(_table(vv))
        parts += [f"<pre>{html.escape(s.text())}</pre>" for s in v.statements]
    else:
        parts.append("<p>No statement could be made (see status).</p>")
    parts.append("<h2>Numerical error of the simulation next to the validation error</h2>")
    if v.statements:
        rows = [{"quantity": s.quantity, "unit": s.unit, "u_num": s.u_num, "|E|": abs(s.E),
                 "u_val": s.u_val, "u_num / |E|": s.u_num / abs(s.E) if s.E else np.nan,
                 "u_num source": s.sources.get("u_num", "")} for s in v.statements]
        parts.append(_table(pd.DataFrame(rows)))
    if len(numerical):
        parts.append(_table(numerical))
    parts.append("<h2>What run time buys what accuracy</h2>")
    if wp is not None:
        parts += [_img(_fig_wp(wp), f"Work-precision from {work_precision}"), _table(wp)]
    else:
        parts.append("<p>No work-precision CSV given (<code>--work-precision</code>, from "
                     "<code>filwind bench work-precision --out DIR</code>).</p>")
    style = ("body{font-family:sans-serif;max-width:1150px;margin:auto;padding:1em}"
             "table.t{border-collapse:collapse;font-size:12px;margin:0.5em 0}"
             "table.t td,table.t th{border:1px solid #ccc;padding:2px 6px}"
             "figure{margin:1em 0}img{max-width:100%}pre{background:#f6f6f6;padding:0.5em}")
    doc = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
           f"<style>{style}</style></head><body>{''.join(parts)}</body></html>")
    path = out / "report.html"
    with atomic_path(path) as tmp:
        tmp.write_text(doc, encoding="utf-8")
    return path
