"""Gap stage of :func:`tracking.track`: fitted blade angles, gaps and contact events.

After all chunks, per blade a local fit of its angle over time
(:func:`tracking._vanes.fit_angle`), per frame the gap between the blade at
the fitted angle and the frame's centreline stations, and per blade the
contact state and sub-frame transition times. Passes 1 and 2 run in forked
workers for long runs.
"""

from __future__ import annotations

import math
import multiprocessing as mp
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from . import schema
from ._vanes import (Blade, _blade_gap_splines, _gap_splines, contact_events, contact_state,
                     fit_angle)

if TYPE_CHECKING:
    from ._pipeline import TrackOptions


def _slide(blade: Blade, theta: float, bx: float, by: float, gap: float, gap_err: float,
           rail_y_px: float | None) -> tuple[float, float]:
    """How far the rail point lies short of the blade's leading tip corner, px, and its error.

    Along the blade axis, from the gap's blade point ``(bx, by)`` (on the
    leading edge its axial coordinate is the rail point's). Model
    assumptions: the filament rides the leading edge (true gap 0), and the
    rail point, found on the rail row, errs only along the rail; a measured
    ride offset ``gap`` then moves it by ``gap / n_x`` along the rail (``n``
    the edge's outward normal), which shifts its axial coordinate by
    ``gap d_x / n_x`` -- corrected here. Exactly 0 when the blade point is the
    tip corner (the filament is past the tip); NaN without a rail, off the
    leading edge, or for an edge within ~12 deg of the rail (``|n_x| < 0.2``).
    """
    if rail_y_px is None or not (math.isfinite(bx) and math.isfinite(theta) and math.isfinite(gap)):
        return math.nan, math.nan
    dx, dy = math.cos(theta), math.sin(theta)
    sense = 1.0 if blade.omega_rad_s >= 0 else -1.0
    nx, ny = -sense * dy, sense * dx
    ax = (bx - blade.pivot_x_px) * dx + (by - blade.pivot_y_px) * dy
    across = (bx - blade.pivot_x_px) * nx + (by - blade.pivot_y_px) * ny
    if abs(nx) < 0.2:
        return math.nan, math.nan
    corner = blade.corners(theta)
    e = corner[2] - corner[1]  # the tip end, leading to trailing corner
    u = min(max(((bx - corner[1, 0]) * e[0] + (by - corner[1, 1]) * e[1]) / float(e @ e), 0.0), 1.0)
    if math.hypot(bx - corner[1, 0] - u * e[0], by - corner[1, 1] - u * e[1]) <= 1e-6:
        return 0.0, math.nan  # the tip corner or end: past the tip
    if abs(across - blade.half_width_px) > 1e-6:
        return math.nan, math.nan  # not on the leading edge
    gain = dx / nx
    err = abs(gain) * gap_err if math.isfinite(gap_err) else math.nan
    return float(blade.tip_px - ax + gap * gain), float(err)


#: the inputs of the running :func:`_vane_tables`, read by its forked workers
_GAP_JOB: dict = {}
#: blade-frame rows from which the gap stage runs in ``workers`` processes
_PARALLEL_GAP_ROWS = 4000


def _run_forked(func: Callable, items, parallel: bool, workers: int) -> list:
    """``[func(i) for i in items]``, in `workers` forked processes when `parallel`."""
    if not parallel:
        return [func(i) for i in items]
    with mp.get_context("fork").Pool(workers) as pool:
        return pool.map(func, items)


def _fit_blade(k: int) -> tuple:
    """Pass 1 of the gap stage for blade `k`: its frames, times and fitted angles.

    Returns ``(blade, frames, t_s, fitted, gaps)``; ``fitted`` lists
    ``(theta, dtheta/dt, theta_err)`` per frame, ``gaps`` is a NaN (n, 3)
    array for pass 2.
    """
    job = _GAP_JOB
    options = job["options"]
    blade = options.blades[k]
    p = job["poses"]
    p = p[p["vane"] == blade.vane].sort_values("frame")
    ok = (p["status"] == "ok").to_numpy()
    fit = fit_angle(p["t_s"].to_numpy()[ok], p["theta_rad"].to_numpy()[ok],
                    p["theta_err_rad"].to_numpy()[ok],
                    window_s=options.angle_window_frames / job["fps_hz"])
    frames_b, t_b = p["frame"].to_numpy(), p["t_s"].to_numpy()
    fitted = [fit(t) if fit.t_s.size else (math.nan, math.nan, math.nan) for t in t_b]
    return blade, frames_b, t_b, fitted, np.full((len(t_b), 3), np.nan)


def _requests(per_blade: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Blade index, row and frame of every (blade, frame) gap request, sorted by frame."""
    req_b = np.concatenate([np.full(len(pb[1]), k, dtype=np.int64) for k, pb in enumerate(per_blade)]
                           or [np.zeros(0, np.int64)])
    req_j = np.concatenate([np.arange(len(pb[1])) for pb in per_blade] or [np.zeros(0, np.int64)])
    req_f = np.concatenate([pb[1] for pb in per_blade] or [np.zeros(0, np.int64)])
    order = np.argsort(req_f, kind="stable")
    return req_b[order], req_j[order], req_f[order]


def _frame_ranges(per_blade: list, parts: int) -> list[tuple[int, int]]:
    """About `parts` contiguous ranges of the sorted requests, split between frames."""
    _, _, req_f = _requests(per_blade)
    cuts = [0]
    for i in range(1, max(parts, 1)):
        c = max(i * req_f.size // parts, cuts[-1])
        while 0 < c < req_f.size and req_f[c] == req_f[c - 1]:
            c += 1
        cuts.append(c)
    cuts.append(req_f.size)
    return [(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a]


def _gap_rows(bounds: tuple[int, int]) -> list[tuple[int, int, tuple[float, float, float]]]:
    """Pass 2 of the gap stage for the sorted requests ``bounds[0]:bounds[1]``.

    Returns ``(blade index, row, (gap_px, x_px, y_px))`` for every request
    with a fitted angle and at least 4 stations (the rest stay NaN).
    """
    job = _GAP_JOB
    options, stations, per_blade = job["options"], job["stations"], job["per_blade"]
    cl_frame = stations["frame"]
    cl_s, cl_x, cl_y = stations["s_px"], stations["x_px"], stations["y_px"]
    req_b, req_j, req_f = (v[bounds[0]:bounds[1]] for v in _requests(per_blade))
    lo_all = np.searchsorted(cl_frame, req_f)
    hi_all = np.searchsorted(cl_frame, req_f, "right")
    cur_frame, splines, out = None, None, []
    for k, j, f, a, b in zip(req_b.tolist(), req_j.tolist(), req_f.tolist(), lo_all, hi_all):
        blade, fitted = per_blade[k][0], per_blade[k][3]
        theta = fitted[j][0]
        if a == b or not math.isfinite(theta) or b - a < 4:
            continue  # gap NaN (blade_gap with fewer than 4 stations)
        if f != cur_frame:
            cur_frame = f
            splines = _gap_splines(cl_s[a:b], cl_x[a:b], cl_y[a:b], options.rail_y_px)
        out.append((k, j, _blade_gap_splines(blade, theta, cl_s[a:b], cl_x[a:b], cl_y[a:b],
                                             splines, radius_px=0.5 * options.filament_width_px,
                                             rail_y_px=options.rail_y_px)))
    return out


def _vane_tables(poses: pd.DataFrame, stations: dict[str, np.ndarray], options: TrackOptions,
                 fps_hz: float, calibration) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Fitted angles, gaps and contact events for every blade (rows: frames it is in view).

    `stations`: the centreline columns ``frame, s_px, x_px, y_px, residual_px``
    as arrays sorted by frame, then point (:func:`_read_stations`).
    """
    # stations of every frame as slices of sorted arrays (no per-frame DataFrames)
    cl_frame, cl_res = stations["frame"], stations["residual_px"]
    rows, events, contact = [], [], []
    poses = poses[poses["status"] != "not_visible"]
    _GAP_JOB.update(poses=poses, stations=stations, options=options, fps_hz=fps_hz)
    parallel = options.workers > 1 and len(poses) >= _PARALLEL_GAP_ROWS
    try:
        # pass 1, per blade: its frames and the fitted angle in each
        per_blade = _run_forked(_fit_blade, range(len(options.blades)), parallel, options.workers)
        _GAP_JOB["per_blade"] = per_blade  # before the workers of pass 2 fork
        # pass 2, frame by frame: the gaps of all blades from one spline of the frame's
        # stations, in contiguous frame ranges (one per worker)
        for part in _run_forked(_gap_rows, _frame_ranges(per_blade, options.workers), parallel,
                                options.workers):
            for k, j, gap in part:
                per_blade[k][4][j] = gap
    finally:
        _GAP_JOB.clear()
    # pass 3, per blade: errors, slide-off distances, contact state and events
    for blade, frames_b, t_b, fitted, out in per_blade:
        t_all, g_all, ge_all, sl_all, se_all = [], [], [], [], []
        for j, (frame, t) in enumerate(zip(frames_b, t_b)):
            theta, _, th_err = fitted[j]
            a, b = np.searchsorted(cl_frame, frame), np.searchsorted(cl_frame, frame, "right")
            gap, bx, by = (float(v) for v in out[j])
            r = math.hypot(bx - blade.pivot_x_px, by - blade.pivot_y_px) if math.isfinite(bx) else 0.0
            res = float(cl_res[a]) if a < b else math.nan
            gerr = math.hypot(th_err * r, res / math.sqrt(2.0)) if math.isfinite(gap) else math.nan
            rows.append((frame, t, blade.vane, theta, bx, by, gap))
            t_all.append(t), g_all.append(gap), ge_all.append(gerr)
            sl, se = _slide(blade, theta, bx, by, gap, gerr, options.rail_y_px)
            sl_all.append(sl), se_all.append(se)
        g_arr = np.array(g_all)
        contact += list(contact_state(g_arr, band_px=options.contact_band_px))
        events += contact_events(blade.vane, np.array(t_all), g_arr, np.array(ge_all),
                                 n_fit=options.event_fit_frames, band_px=options.contact_band_px,
                                 slide_px=np.array(sl_all), slide_err_px=np.array(se_all))
    vanes = pd.DataFrame(rows, columns=["frame", "t_s", "vane", "theta_rad", "x_px", "y_px",
                                        "gap_px"])
    vanes["contact"] = np.array(contact, dtype=bool)
    vanes = vanes.astype({"frame": "int64", "vane": "int64", "contact": bool})
    gm = _gap_metres(calibration, vanes)
    vanes.insert(7, "gap_m", gm)
    ev = pd.DataFrame([(e.vane, e.kind, e.t_s, e.t_err_s) for e in events],
                      columns=list(schema.EVENTS)).astype({"vane": "int64"})
    return vanes[list(schema.VANES)], ev.sort_values(["t_s", "vane"], kind="stable").reset_index(drop=True)


def _gap_metres(calibration, vanes: pd.DataFrame) -> np.ndarray:
    """Gap in metres with the local scale at the blade point (NaN without calibration)."""
    ok = np.isfinite(vanes["x_px"].to_numpy(float)) if len(vanes) else np.zeros(0, bool)
    out = np.full(len(vanes), np.nan)
    if calibration is None or not ok.any():
        return out
    xy = vanes[["x_px", "y_px"]].to_numpy(float)[ok]
    out[ok] = vanes["gap_px"].to_numpy(float)[ok] * calibration.metres_per_pixel(xy)
    return out
