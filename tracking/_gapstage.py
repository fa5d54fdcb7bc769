"""Gap stage of :func:`tracking.track`: fitted blade angles, gaps and contact events.

After all chunks, per blade a local fit of its angle over time
(:func:`tracking._vanes.fit_angle`), per frame the gap between the blade at
the fitted angle and the frame's centreline stations, and per blade the
contact state and sub-frame transition times. Pass 1 evaluates every
blade's fit at all its frames at once, pass 2 computes all gaps in
compiled calls on parts of them in threads (:mod:`tracking._gap_kernels`),
pass 3 works on whole arrays. Pass 1 (:func:`_fit_blade` of each of
:func:`_angle_tasks`) is independent per blade and needs only the poses: the
caller may map it over processes.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc

from . import schema
from ._gap_kernels import GAP_FALLBACK, _gaps
from ._vanes import (AngleFit, Blade, _local_outline, blade_gap, contact_events, contact_state,
                     fit_angle)

if TYPE_CHECKING:
    from ._pipeline import TrackOptions


def _slide(blade: Blade, theta: np.ndarray, bx: np.ndarray, by: np.ndarray, gap: np.ndarray,
           gap_err: np.ndarray, rail_y_px: float | None) -> tuple[np.ndarray, np.ndarray]:
    """How far the rail point lies short of the blade's leading tip corner, px, and its error.

    Per frame (arrays of shape (m,)), along the blade axis, from the gap's
    blade point ``(bx, by)`` (on the leading edge its axial coordinate is
    the rail point's). Model assumptions: the filament rides the leading
    edge (true gap 0), and the rail point, found on the rail row, errs only
    along the rail; a measured ride offset ``gap`` then moves it by ``gap /
    n_x`` along the rail (``n`` the edge's outward normal), which shifts its
    axial coordinate by ``gap d_x / n_x`` -- corrected here. Exactly 0 when
    the blade point is the tip corner or end (the filament is past the
    tip); NaN without a rail, off the leading edge, or for an edge within
    ~12 deg of the rail (``|n_x| < 0.2``).
    """
    nan = np.full(len(theta), np.nan)
    if rail_y_px is None or not len(theta):
        return nan, nan.copy()
    dx = np.array([math.cos(t) for t in theta.tolist()])  # Blade.corners' trigonometry
    dy = np.array([math.sin(t) for t in theta.tolist()])
    sense = 1.0 if blade.omega_rad_s >= 0 else -1.0
    nx, ny = -sense * dy, sense * dx
    rx, ry = bx - blade.pivot_x_px, by - blade.pivot_y_px
    ax, across = rx * dx + ry * dy, rx * nx + ry * ny
    (lx1, ly1), (lx2, ly2) = _local_outline(blade, 0.0)[1:3]  # tip corners, leading then trailing
    c1x, c1y = blade.pivot_x_px + dx * lx1 - dy * ly1, blade.pivot_y_px + dy * lx1 + dx * ly1
    ex = blade.pivot_x_px + dx * lx2 - dy * ly2 - c1x
    ey = blade.pivot_y_px + dy * lx2 + dx * ly2 - c1y
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.clip(((bx - c1x) * ex + (by - c1y) * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        at_tip = np.hypot(bx - c1x - u * ex, by - c1y - u * ey) <= 1e-6
        gain = dx / nx
        value = blade.tip_px - ax + gap * gain
        err = np.where(np.isfinite(gap_err), np.abs(gain) * gap_err, np.nan)
    usable = np.isfinite(bx) & np.isfinite(theta) & np.isfinite(gap) & ~(np.abs(nx) < 0.2)
    on_edge = usable & ~at_tip & ~(np.abs(across - blade.half_width_px) > 1e-6)
    sl = np.where(on_edge, value, np.where(usable & at_tip, 0.0, np.nan))
    return sl, np.where(on_edge, err, np.nan)


def _fitted(fit: AngleFit, t: np.ndarray) -> np.ndarray:
    """``fit(t)`` at every time of `t` (m,): an (m, 3) array of theta, dtheta/dt, error.

    The local weighted quadratic of :meth:`tracking._vanes.AngleFit.__call__`
    (its reference) for all times at once: each time's window of frames as
    a row of a padded array, the normal equations of the centred angles and
    their pseudo-inverse (the covariance, as there) stacked; rows with one
    or two frames in the window fit a constant or a line.
    """
    t = np.asarray(t, float)
    out = np.full((t.size, 3), np.nan)
    order = np.argsort(fit.t_s, kind="stable")
    ts, th, er = fit.t_s[order], fit.theta_rad[order], fit.theta_err_rad[order]
    w = fit.window_s
    live = np.isfinite(t)
    if not ts.size or not live.any():
        return out
    slack = 1e-6 * w + 1e-12 * np.abs(t[live])
    lo = np.searchsorted(ts, t[live] - w - slack, "left")
    hi = np.searchsorted(ts, t[live] + w + slack, "right")
    width = int((hi - lo).max())
    if width == 0:
        return out
    col = np.arange(width)
    idx = np.minimum(lo[:, None] + col, ts.size - 1)
    diff = ts[idx] - t[live, None]
    tau = diff / w
    sel = (col < (hi - lo)[:, None]) & (np.abs(diff) <= w)
    n = sel.sum(axis=1)
    rows = np.flatnonzero(live)
    for deg in (0, 1, 2):
        g = np.flatnonzero((np.minimum(n - 1, 2) == deg) & (n > 0))
        if g.size:
            part = slice(None) if g.size == n.size else g  # usually all rows: no copies
            out[rows[g]] = _local_fit(tau[part], th[idx[part]], er[idx[part]], sel[part], deg, w)
    return out


def _local_fit(tau: np.ndarray, th: np.ndarray, er: np.ndarray, sel: np.ndarray, deg: int,
               window_s: float) -> np.ndarray:
    """Weighted polynomial fits of degree `deg` of the rows of ``th(tau)`` (k, width) where `sel`.

    Returns (k, 3): value at ``tau = 0``, slope per second, standard error
    of the value (covariance scaled by the observed scatter when it exceeds
    the stated errors, as :meth:`tracking._vanes.AngleFit.__call__`). The
    normal equations are built from the weighted moments of `tau` and the
    angles centred on each row's first one (no digits lost to a large
    angle); their inverse is the covariance. (The (k, width) arrays are
    updated in place where they can be: fewer of them to allocate and fill.)
    """
    w2 = np.maximum(er, 1e-9)
    np.divide(1.0, w2, out=w2)
    w2 = np.where(sel, w2, 0.0)
    w2 *= w2
    ref = th[:, :1]
    b = th - ref
    powers = np.empty(tau.shape + (2 * deg + 1,))
    powers[:, :, 0] = 1.0
    for p in range(1, 2 * deg + 1):
        np.multiply(powers[:, :, p - 1], tau, out=powers[:, :, p])
    moments = np.einsum("kn,knp->kp", w2, powers)
    rhs = np.einsum("kn,knp->kp", w2 * b, powers[:, :, :deg + 1])
    normal = moments[:, np.add.outer(np.arange(deg + 1), np.arange(deg + 1))]
    try:
        cov = np.linalg.inv(normal)
    except np.linalg.LinAlgError:  # a singular window: the pseudo-inverse, as the reference
        cov = np.linalg.pinv(normal)
    coef = np.einsum("kij,kj->ki", cov, rhs)
    dof = sel.sum(axis=1) - deg - 1
    resid = np.einsum("knp,kp->kn", powers[:, :, :deg + 1], coef)
    resid -= b
    resid *= resid
    resid *= w2
    chi2 = np.sum(resid, axis=1) / np.maximum(dof, 1)
    scale = np.where(dof > 0, np.maximum(chi2, 1.0), 1.0)
    out = np.empty((tau.shape[0], 3))
    out[:, 0] = coef[:, 0] + ref[:, 0]
    out[:, 1] = coef[:, 1] / window_s if deg >= 1 else 0.0
    out[:, 2] = np.sqrt(np.maximum(cov[:, 0, 0] * scale, 0.0))
    return out


def _angle_tasks(poses: pa.Table, options: TrackOptions, fps_hz: float) -> list[tuple]:
    """The tasks of pass 1, one per blade of ``options.blades``: its poses in frame order.

    `poses`: the blade poses of the run (the chunks' poses tables, read as
    NumPy arrays without a DataFrame; rows ``not_visible``, if any, skipped).
    A task is ``frames, t_s, theta_rad, theta_err_rad, ok, window_s`` of the
    blade's visible poses; its :func:`_fit_blade` may run anywhere, e.g. in
    a process pool (the same function on the same arrays: the same values).
    """
    col = {c: poses.column(c).to_numpy() for c in ("frame", "t_s", "vane", "theta_rad",
                                                    "theta_err_rad")}
    status = poses.column("status")
    visible = pc.not_equal(status, "not_visible").to_numpy(zero_copy_only=False)
    ok = pc.equal(status, "ok").to_numpy(zero_copy_only=False)
    window_s = options.angle_window_frames / fps_hz
    tasks = []
    for blade in options.blades:
        rows = np.flatnonzero(visible & (col["vane"] == blade.vane))
        rows = rows[np.argsort(col["frame"][rows])]  # DataFrame.sort_values' (quick)sort
        tasks.append(tuple(col[c][rows] for c in ("frame", "t_s", "theta_rad", "theta_err_rad"))
                     + (ok[rows], window_s))
    return tasks


def _fit_blade(task: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pass 1 of the gap stage for one blade (`task` from :func:`_angle_tasks`).

    Returns ``frames (m,), t_s (m,), fitted (m, 3)`` (theta, dtheta/dt,
    theta error per frame, :func:`_fitted`), frames in order.
    """
    frames, t_b, theta, theta_err, ok, window_s = task
    fit = fit_angle(t_b[ok], theta[ok], theta_err[ok], window_s=window_s)
    return frames, t_b, _fitted(fit, t_b)


def _blade_gaps(blades: tuple[Blade, ...], per_blade: list, stations: dict[str, np.ndarray],
                options: TrackOptions) -> list[np.ndarray]:
    """Pass 2: ``gap_px, x_px, y_px`` (m, 3) of every blade in each of its frames.

    All (blade, frame) requests sorted by frame, so that each frame's
    splines are fitted once (:func:`tracking._gap_kernels._gaps`, the same
    values as :func:`tracking._vanes.blade_gap`, which computes the few
    requests the kernel leaves to it), in one compiled call per part of
    them, in up to ``options.workers`` threads.
    """
    blade_of = np.concatenate([np.full(len(f), k, np.int64) for k, (f, _, _) in enumerate(per_blade)]
                              or [np.zeros(0, np.int64)])
    row = np.concatenate([np.arange(len(f)) for f, _, _ in per_blade] or [np.zeros(0, np.int64)])
    frame = np.concatenate([f for f, _, _ in per_blade] or [np.zeros(0, np.int64)])
    theta = np.concatenate([fit[:, 0] for _, _, fit in per_blade] or [np.zeros(0)])
    order = np.argsort(frame, kind="stable")
    blade_of, row, frame, theta = blade_of[order], row[order], frame[order], theta[order]
    lo, hi = _station_rows(stations, frame)
    out = np.empty((frame.size, 3))
    status = np.empty(frame.size, np.int8)
    rail = math.nan if options.rail_y_px is None else float(options.rail_y_px)
    s, x, y = (np.ascontiguousarray(stations[c], dtype=float) for c in ("s_px", "x_px", "y_px"))
    outlines = np.array([_local_outline(b, 0.0) for b in blades]).reshape(len(blades), 4, 2)
    pivots = np.array([(b.pivot_x_px, b.pivot_y_px) for b in blades]).reshape(len(blades), 2)

    def run(part: slice) -> None:
        _gaps(s, x, y, lo[part], hi[part], blade_of[part], theta[part], outlines, pivots,
              0.5 * options.filament_width_px, rail, 6.0, out[part], status[part])

    # parts in threads (the kernel releases the GIL; the chunk workers have finished): a
    # part fits its first frame's splines again, to the same values
    n = max(1, min(options.workers, frame.size // MIN_THREADED_GAPS))
    parts = [slice(k * frame.size // n, (k + 1) * frame.size // n) for k in range(n)]
    if n == 1:
        run(parts[0])
    else:
        with ThreadPoolExecutor(n) as pool:
            list(pool.map(run, parts))
    for r in np.flatnonzero(status == GAP_FALLBACK).tolist():
        a, b = lo[r], hi[r]
        out[r] = blade_gap(blades[blade_of[r]], theta[r], s[a:b], x[a:b], y[a:b],
                           radius_px=0.5 * options.filament_width_px, rail_y_px=options.rail_y_px)
    gaps = [np.full((len(f), 3), np.nan) for f, _, _ in per_blade]
    for k in range(len(per_blade)):
        mine = blade_of == k
        gaps[k][row[mine]] = out[mine]
    return gaps


#: (blade, frame) gap requests per thread of pass 2, at least
MIN_THREADED_GAPS = 2048


def _vane_tables(per_blade: list, gaps: list[np.ndarray], stations: dict[str, np.ndarray],
                 options: TrackOptions, calibration) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Pass 3: fitted angles, gaps and contact events for every blade (rows: frames it is in view).

    `per_blade`: pass 1 (:func:`_fit_blade` per blade); `gaps`: pass 2
    (:func:`_blade_gaps`). `stations`: the centreline columns ``s_px, x_px,
    y_px`` of all stations, sorted by frame then point, and per frame with
    stations its ``frame`` number, its rows ``first:last`` and its
    ``residual_px`` (:class:`tracking._pipeline._Gather`).
    """
    blades = options.blades
    cols: dict[str, list] = {c: [] for c in ("frame", "t_s", "vane", "theta_rad", "x_px", "y_px",
                                             "gap_px", "contact")}
    events = []
    for blade, (frames_b, t_b, fitted), g in zip(blades, per_blade, gaps):
        gap, bx, by = g[:, 0], g[:, 1], g[:, 2]
        gerr = _gap_errors(blade, frames_b, fitted[:, 2], gap, bx, by, stations)
        sl, se = _slide(blade, fitted[:, 0], bx, by, gap, gerr, options.rail_y_px)
        for c, v in (("frame", frames_b), ("t_s", t_b), ("vane", np.full(len(t_b), blade.vane)),
                     ("theta_rad", fitted[:, 0]), ("x_px", bx), ("y_px", by), ("gap_px", gap),
                     ("contact", contact_state(gap, band_px=options.contact_band_px))):
            cols[c].append(v)
        events += contact_events(blade.vane, t_b, gap, gerr, n_fit=options.event_fit_frames,
                                 band_px=options.contact_band_px, slide_px=sl, slide_err_px=se)
    vanes = pd.DataFrame({c: np.concatenate(v) if v else np.zeros(0) for c, v in cols.items()})
    vanes = vanes.astype({"frame": "int64", "vane": "int64", "contact": bool})
    vanes.insert(7, "gap_m", _gap_metres(calibration, vanes))
    ev = pd.DataFrame([(e.vane, e.kind, e.t_s, e.t_err_s) for e in events],
                      columns=list(schema.EVENTS)).astype({"vane": "int64"})
    return vanes[list(schema.VANES)], ev.sort_values(["t_s", "vane"], kind="stable").reset_index(drop=True)


def _station_rows(stations: dict[str, np.ndarray], frames: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``lo:hi`` of the stations of each of `frames` (empty for a frame without any)."""
    known = stations["frame"]
    i = np.minimum(np.searchsorted(known, frames), max(known.size - 1, 0))
    found = (known[i] == frames) if known.size else np.zeros(frames.size, bool)
    lo = np.where(found, stations["first"][i] if known.size else 0, 0).astype(np.int64)
    return lo, np.where(found, stations["last"][i] if known.size else 0, 0).astype(np.int64)


def _gap_errors(blade: Blade, frames: np.ndarray, theta_err: np.ndarray, gap: np.ndarray,
                bx: np.ndarray, by: np.ndarray, stations: dict[str, np.ndarray]) -> np.ndarray:
    """Standard error of each gap, px: the angle error at the blade point's radius and the
    centreline's residual scatter (``residual_px / sqrt 2``) in quadrature; NaN without a gap."""
    known = stations["frame"]
    i = np.minimum(np.searchsorted(known, frames), max(known.size - 1, 0))
    res = (np.where(known[i] == frames, stations["residual_px"][i], np.nan) if known.size
           else np.full(frames.size, np.nan))
    fin = np.isfinite(bx)
    r = np.where(fin, np.hypot(np.where(fin, bx, 0.0) - blade.pivot_x_px,
                               np.where(fin, by, 0.0) - blade.pivot_y_px), 0.0)
    return np.where(np.isfinite(gap), np.hypot(theta_err * r, res / math.sqrt(2.0)), np.nan)


def _gap_metres(calibration, vanes: pd.DataFrame) -> np.ndarray:
    """Gap in metres with the local scale at the blade point (NaN without calibration)."""
    ok = np.isfinite(vanes["x_px"].to_numpy(float)) if len(vanes) else np.zeros(0, bool)
    out = np.full(len(vanes), np.nan)
    if calibration is None or not ok.any():
        return out
    xy = vanes[["x_px", "y_px"]].to_numpy(float)[ok]
    out[ok] = vanes["gap_px"].to_numpy(float)[ok] * calibration.metres_per_pixel(xy)
    return out
