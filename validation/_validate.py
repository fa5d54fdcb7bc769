"""Validate a simulation against tracked footage: align, compare, score, V&V 20.

:func:`validate` reads a ``filwind simulate`` output folder and a ``filwind
track`` output folder, applies the camera to the simulation (geometry: world
to image through the camera model; time: frame instants, exposure box
filter, detection threshold), aligns the clocks, compares

* the filament's traverse position at image **stations** (lines across the
  filament at fixed image coordinates along it; Eulerian, so no material
  point has to be followed),
* the filament-vane **gap function** (smallest clearance to any vane),
* the **reversing gap** (duration without vane contact): the counting
  estimate over all handovers in the footage against the same camera model
  applied to the simulated clearance, and the fitted single-reversal gaps
  against the simulated zero-contact-force intervals,

scores every compared series with :func:`validation.score` and states each
scalar quantity of interest as an ASME V&V 20 comparison
(:func:`validation.validation_statement`) with ``u_num`` from simulation
runs at coarser time steps when given.

Model assumptions (beyond those of the parts): the camera views the
traverse plane; the filament crosses every station once per frame; the
tracker's ``contact`` flag and ``gap_m`` refer to the same filament-vane
clearance the simulation reports as ``gap_m`` in ``contacts``.
"""

from __future__ import annotations

import json
import math
import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from filwind import UserError
from filwind._io import read_json, read_table

from ._align import ALIGNERS, Alignment, AlignmentData
from ._camera import exposed_signal, image_scale, project
from ._inputs import input_entry, input_study
from ._gap import (DETECTIONS, GapEstimate, SimulatedGaps, camera_gaps, count_gap, fitted_gaps,
                   handover_frames, pool_fitted, simulated_gaps)
from ._scores import Scores, score
from ._uncertainty import GridConvergence, ValidationStatement, grid_convergence, validation_statement

__all__ = ["Validation", "Comparison", "validate", "station_positions", "SimulationRecord",
           "TrackRecord", "read_simulation", "read_track", "refinement_runs"]


# --------------------------------------------------------------------------
# inputs
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class SimulationRecord:
    """The tables of one ``filwind simulate`` folder that validation uses."""

    path: Path
    summary: dict
    nodes: pd.DataFrame
    contacts: pd.DataFrame | None
    tension: pd.DataFrame | None
    vanes: pd.DataFrame | None


@dataclass(frozen=True)
class TrackRecord:
    """The tables of one ``filwind track`` folder that validation uses."""

    path: Path
    meta: dict
    centreline: pd.DataFrame
    vanes: pd.DataFrame | None
    frames: pd.DataFrame | None
    events: pd.DataFrame | None


def _optional(path: Path, name: str, columns: tuple[str, ...]) -> pd.DataFrame | None:
    if not any(path.joinpath(name).with_suffix(s).exists() for s in (".parquet", ".csv")):
        return None
    return read_table(path / name, columns=columns)


def _check_finite(df: pd.DataFrame, cols: Sequence[str], file: Path) -> None:
    for c in cols:
        v = df[c].to_numpy(dtype=float)
        if not np.isfinite(v).all():
            bad = int(np.count_nonzero(~np.isfinite(v)))
            raise UserError(f"{bad} NaN or infinite value(s)", file=file, field=c)


def read_simulation(sim_dir: str | os.PathLike) -> SimulationRecord:
    """Read ``nodes`` (required), ``contacts``, ``tension``, ``vanes`` and ``summary.json``.

    Raises
    ------
    UserError
        Missing folder or table, missing columns, NaN values, or positions
        that are not plausibly in metres.
    """
    p = Path(sim_dir)
    if not p.is_dir():
        raise UserError("simulation output folder not found", file=p)
    summary_path = p / "summary.json"
    summary = read_json(summary_path) if summary_path.exists() else {}
    nodes = read_table(p / "nodes", columns=("t_s", "node", "x_m", "y_m", "z_m"))
    nfile = next(p.glob("nodes.*"))
    if nodes.empty:
        raise UserError("the table is empty", file=nfile)
    _check_finite(nodes, ("t_s", "x_m", "y_m", "z_m"), nfile)
    extent = float(np.abs(nodes[["x_m", "y_m", "z_m"]].to_numpy()).max())
    if extent > 100.0:
        raise UserError(f"positions up to {extent:.3g}: not metres (millimetres?)", file=nfile,
                        field="x_m")
    from simulator import schema as sim_schema

    contacts = _optional(p, "contacts", ("t_s", "body", "normal_N"))
    tension = _optional(p, "tension", tuple(sim_schema.TENSION))
    vanes = _optional(p, "vanes", tuple(sim_schema.VANES))
    if vanes is not None:
        _check_finite(vanes, ("t_s", "theta_rad", "pivot_x_m", "pivot_y_m", "pivot_z_m"),
                      next(p.glob("vanes.*")))
    return SimulationRecord(p, summary, nodes, contacts, tension, vanes)


def read_track(track_dir: str | os.PathLike) -> TrackRecord:
    """Read ``centreline`` (required), ``vanes``, ``frames``, ``events`` and metadata.

    Metadata (``fps_hz``, ``exposure_s``, the footage calibration) come from
    ``summary.json`` (top level or its ``footage`` entry, as ``filwind track``
    writes it) when present.
    """
    from tracking import schema as trk

    p = Path(track_dir)
    if not p.is_dir():
        raise UserError("tracking output folder not found", file=p)
    meta: dict = {}
    if (p / "summary.json").exists():
        meta = read_json(p / "summary.json")
    cl = read_table(p / "centreline", columns=("frame", "t_s", "point", "x_px", "y_px"))
    cfile = next(p.glob("centreline.*"))
    if cl.empty:
        raise UserError("the table is empty", file=cfile)
    _check_finite(cl, ("frame", "t_s"), cfile)
    vanes = _optional(p, "vanes", ("frame", "t_s", "vane", "contact"))
    frames = _optional(p, "frames", tuple(trk.FRAMES[:3]))
    events = _optional(p, "events", tuple(trk.EVENTS))
    return TrackRecord(p, meta, cl, vanes, frames, events)


# --------------------------------------------------------------------------
# stations
# --------------------------------------------------------------------------

def _hermite_points(nodes: pd.DataFrame, element_length_m: float | None, per_element: int = 8
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Times (nt,) and filament points (nt, m, 3) densified with the ANCF Hermite shape."""
    nodes = nodes.sort_values(["t_s", "node"])
    t = np.unique(nodes["t_s"].to_numpy(float))
    nn = nodes["node"].nunique()
    R = nodes[["x_m", "y_m", "z_m"]].to_numpy(float).reshape(t.size, nn, 3)
    ids = np.sort(nodes["node"].unique())
    slopes = all(c in nodes.columns for c in ("rx_x", "rx_y", "rx_z"))
    if not (element_length_m and slopes and np.all(np.diff(ids) == 1)):
        return t, R
    RX = nodes[["rx_x", "rx_y", "rx_z"]].to_numpy(float).reshape(t.size, nn, 3)
    L = float(element_length_m)
    xi = np.arange(per_element) / per_element
    H = np.stack([1 - 3 * xi ** 2 + 2 * xi ** 3, L * (xi - 2 * xi ** 2 + xi ** 3),
                  3 * xi ** 2 - 2 * xi ** 3, L * (-xi ** 2 + xi ** 3)])     # (4, m)
    parts = (H[0][None, None, :, None] * R[:, :-1, None, :] + H[1][None, None, :, None] * RX[:, :-1, None, :]
             + H[2][None, None, :, None] * R[:, 1:, None, :] + H[3][None, None, :, None] * RX[:, 1:, None, :])
    dense = parts.reshape(t.size, -1, 3)
    return t, np.concatenate([dense, R[:, -1:, :]], axis=1)


def _crossing(u: np.ndarray, w: np.ndarray, u0: float) -> float:
    """Value of ``w`` where the polyline ``(u, w)`` first crosses ``u = u0`` (NaN if never)."""
    d = u - u0
    k = np.flatnonzero((d[:-1] <= 0) & (d[1:] > 0) | (d[:-1] >= 0) & (d[1:] < 0))
    if k.size == 0:
        return math.nan
    i = int(k[0])
    return float(w[i] + (w[i + 1] - w[i]) * (0 - d[i]) / (d[i + 1] - d[i]))


def station_positions(curves: Sequence[np.ndarray], stations_px: Sequence[float], *, axis: int
                      ) -> np.ndarray:
    """Traverse coordinate [px] of each curve at each station.

    Parameters
    ----------
    curves : sequence of (m_i, 2) arrays
        Filament polylines in the image, ordered along the filament.
    stations_px : sequence of float
        Station positions along image axis `axis` [px].
    axis : {0, 1}
        0: stations are columns ``x_px = const`` (filament runs along x);
        1: rows ``y_px = const``.

    Returns
    -------
    (n_curves, n_stations) array
        The other image coordinate where the curve crosses the station;
        NaN where it does not reach it.
    """
    out = np.full((len(curves), len(stations_px)), np.nan)
    for i, c in enumerate(curves):
        c = np.asarray(c, dtype=float)
        ok = np.isfinite(c).all(1)
        c = c[ok]
        if c.shape[0] < 2:
            continue
        for j, s in enumerate(stations_px):
            out[i, j] = _crossing(c[:, axis], c[:, 1 - axis], float(s))
    return out


# --------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class Comparison:
    """One compared quantity on the camera's frame instants.

    Attributes
    ----------
    name : str
        e.g. ``"station_1"``, ``"gap_function"``.
    unit : str
        Unit suffix of the values (``px``, ``m``).
    t_cam_s : (n,) array
        Frame time stamps on the camera clock [s].
    measured, simulated : (n,) array
        Footage and camera-model simulation at those stamps.
    scale_m : float
        Metres per unit of the values (1 for metres; the image scale for px).
    scores : Scores or None
    status, message : str
    """

    name: str
    unit: str
    t_cam_s: np.ndarray
    measured: np.ndarray
    simulated: np.ndarray
    scale_m: float
    scores: Scores | None
    status: str
    message: str

    @property
    def error(self) -> np.ndarray:
        """``simulated - measured`` (n,), in ``unit``."""
        return self.simulated - self.measured

    def to_frame(self) -> pd.DataFrame:
        u = self.unit
        return pd.DataFrame({"t_cam_s": self.t_cam_s, f"measured_{u}": self.measured,
                             f"simulated_{u}": self.simulated, f"error_{u}": self.error,
                             "error_m": self.error * self.scale_m})

    def summary(self) -> dict:
        err = self.error[np.isfinite(self.error)]
        return {"name": self.name, "unit": self.unit, "status": self.status,
                "message": self.message, "n": int(err.size),
                "rms_error": float(np.sqrt(np.mean(err ** 2))) if err.size else math.nan,
                "rms_error_m": float(np.sqrt(np.mean(err ** 2))) * self.scale_m if err.size
                else math.nan,
                "scores": None if self.scores is None else self.scores.to_dict()}


@dataclass(frozen=True)
class Validation:
    """Everything :func:`validate` found; falsy when it could not compare.

    Attributes
    ----------
    status : str
        ``"ok"``, ``"partial"`` (some comparisons impossible; see message)
        or ``"failed"`` (no alignment).
    message : str
    sim_dir, track_dir : str
    alignment : Alignment
        The alignment used; ``alignments`` holds every estimator tried.
    alignments : tuple of Alignment
    comparisons : tuple of Comparison
    stations_px : tuple of float
    station_axis : int
    gap_simulated : DataFrame
        Simulated handovers with their camera view (:func:`camera_gaps`) and
        start/end on the camera clock.
    gap_footage : DataFrame
        Handovers in the footage with gap-frame counts (and fitted gaps).
    gap_estimates : dict of str -> GapEstimate
    statements : tuple of ValidationStatement
    numerical : dict
        Refinement runs and GCI per quantity.
    camera : dict
        Frame period, exposure, detection threshold, image scale.
    n_frames : int
    wall_s : float
    inputs : dict
        Input-parameter study per quantity (:func:`validation.input_sensitivities`
        or :func:`validation.input_monte_carlo`; empty without input runs).
    """

    status: str
    message: str
    sim_dir: str
    track_dir: str
    alignment: Alignment
    alignments: tuple[Alignment, ...]
    comparisons: tuple[Comparison, ...]
    stations_px: tuple[float, ...]
    station_axis: int
    gap_simulated: pd.DataFrame
    gap_footage: pd.DataFrame
    gap_estimates: dict
    statements: tuple[ValidationStatement, ...]
    numerical: dict
    camera: dict
    n_frames: int
    wall_s: float
    curves: dict = field(default_factory=dict, repr=False)
    inputs: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status != "failed"

    def __bool__(self) -> bool:
        return self.success

    def summary(self) -> dict:
        """Every number of the validation as a JSON-ready dict."""
        return {
            "status": self.status, "message": self.message,
            "sim_dir": self.sim_dir, "track_dir": self.track_dir,
            "alignment": self.alignment.summary(),
            "alignments": [a.summary() for a in self.alignments],
            "camera": self.camera,
            "stations_px": list(self.stations_px), "station_axis": "xy"[self.station_axis],
            "comparisons": [c.summary() for c in self.comparisons],
            "gap": {k: v.summary() for k, v in self.gap_estimates.items()},
            "vv20": [_statement_dict(s) for s in self.statements],
            "numerical": self.numerical,
            "inputs": self.inputs,
            "n_frames": self.n_frames, "wall_s": self.wall_s,
        }


def _statement_dict(s: ValidationStatement) -> dict:
    return {"quantity": s.quantity, "unit": s.unit, "S": s.S, "D": s.D, "E": s.E,
            "u_num": s.u_num, "u_input": s.u_input, "u_D": s.u_D, "u_val": s.u_val, "k": s.k,
            "interval": list(s.interval), "resolved": s.resolved, "sources": dict(s.sources),
            "status": s.status, "message": s.message, "text": s.text()}


# --------------------------------------------------------------------------
# the validation
# --------------------------------------------------------------------------

def _frame_timing(track: TrackRecord, fps_hz, exposure_s):
    t = np.unique(track.centreline["t_s"].to_numpy(float))
    if track.frames is not None:
        t = np.unique(track.frames["t_s"].to_numpy(float))
    foot = track.meta.get("footage") or {}
    fps = fps_hz or track.meta.get("fps_hz") or foot.get("fps_hz")
    if fps is None:
        if t.size < 2:
            raise UserError("cannot infer the frame rate from one frame; give fps_hz",
                            file=track.path, field="fps_hz")
        fps = 1.0 / float(np.median(np.diff(t)))
    elif t.size > 1:
        step = float(np.median(np.diff(t)))
        ratio = step * float(fps)             # frames per tracked step: a small whole number
        if abs(ratio - round(ratio)) > 0.01 or not 1 <= round(ratio) <= 100:
            raise UserError(f"frames are {step:.6g} apart but the frame rate is {float(fps):g} Hz: "
                            "wrong time unit (t_s must be seconds) or wrong fps_hz",
                            file=track.path / "centreline", field="t_s")
    exp = exposure_s if exposure_s is not None else track.meta.get("exposure_s",
                                                                   foot.get("exposure_s"))
    return t, float(fps), float(exp or 0.0), exp is not None


def _vv_gap(name: str, S: float, est: GapEstimate, *, u_num: float, num_source: str,
            u_cal: float, u_input: float, input_source: str) -> ValidationStatement:
    sources = {"u_num": num_source, "u_input": input_source,
               "u_D": (f"{est.method} estimate: event statistics {est.u_duration_s:.3g} s over "
                       f"{est.n_events} reversals; detection threshold calibration {u_cal:.3g} s")}
    u_D = math.hypot(est.u_duration_s, u_cal)
    return validation_statement(S, est.duration_s, u_num=u_num, u_input=u_input, u_D=u_D, k=2.0,
                                quantity=name, unit="s", sources=sources)


def _gap_qois(sim: SimulationRecord, *, bodies, exposure_s, threshold_m, frame_period_s
              ) -> tuple[SimulatedGaps | None, pd.DataFrame]:
    if sim.contacts is None:
        return None, pd.DataFrame()
    gaps = simulated_gaps(sim.contacts, bodies=bodies, file=str(sim.path / "contacts"))
    return gaps, camera_gaps(gaps, exposure_s=exposure_s, threshold_m=threshold_m,
                             frame_period_s=frame_period_s)


def validate(sim_dir: str | os.PathLike, track_dir: str | os.PathLike, *, camera,
             align: str = "xcorr", max_lag_s: float | None = None,
             stations_px: Sequence[float] | None = None, station_axis: int | None = None,
             fps_hz: float | None = None, exposure_s: float | None = None,
             threshold_px: float = 0.0, detection: str = "centre",
             vane_bodies: Sequence[str] | None = None,
             refinement: Sequence[tuple[float, str | os.PathLike]] = (),
             align_window_s: tuple[float, float] | None = None,
             tension_file: str | os.PathLike | None = None, tension_station_m: float | None = None,
             u_track_px: float = 0.1, u_input_s: float = 0.0, inputs: Sequence[Any] = (),
             metrics: Sequence[str] | None = None) -> Validation:
    """Align a simulation with tracked footage, compare, score and state V&V 20.

    Parameters
    ----------
    sim_dir : path
        ``filwind simulate`` output (``nodes``, ``contacts``, ``summary.json``).
    track_dir : path
        ``filwind track`` output (``centreline``, ``vanes``, ``frames``,
        ``events``).
    camera : object
        Maps simulation world coordinates into the image:
        ``world_to_pixels((n, 3) [m]) -> (n, 2) [px]`` (a tracking
        ``CameraModel`` or a :class:`~validation.SimilarityCamera` fitted on
        fiducials).
    align : str
        Estimator from :data:`validation.ALIGNERS` whose result is used;
        the others are computed too when their inputs exist and reported for
        cross-checking.
    max_lag_s : float, optional
        Bound on the clock offset [s] (required in practice for a periodic
        traverse: below half the reversal period).
    align_window_s : (float, float), optional
        Use only the frames stamped in this camera-time window [s] for the
        cross-correlation alignment, e.g. the approach before a reversal
        where model and experiment are expected to agree, so that a model
        error at the reversal does not bias the clock offset. Everything is
        still compared over the whole record.
    stations_px : sequence of float, optional
        Station positions along the filament's image axis [px]; default three
        at 25/50/75 % of the tracked filament's extent. The middle station
        drives the cross-correlation alignment.
    station_axis : {0, 1}, optional
        Image axis the filament runs along (0 = x); default from the tracks.
    fps_hz, exposure_s : float, optional
        Override the footage metadata (frame rate [Hz], exposure [s]).
    threshold_px : float
        Clearance the tracker needs to report a gap frame [px] (0 for
        ``gap_px > 0``); applied to the simulation through the image scale.
    detection : {"centre", "whole", "any"}
        Gap-frame rule for the counting estimator's exposure correction.
    vane_bodies : sequence of str, optional
        Vane bodies in ``contacts`` (default: names containing "vane").
    refinement : sequence of (h, path)
        Runs of the same scene at other time steps (h [s], output folder),
        the finest first, which may include `sim_dir`; two or three give
        ``u_num`` of each gap quantity by the GCI (Celik et al. 2008).
    tension_file : path, optional
        Measured tension (Parquet or CSV with ``t_s`` on the camera clock and
        ``tension_N``), e.g. a tensiometer logged with the camera trigger;
        compared with the simulated tension at `tension_station_m`.
    tension_station_m : float, optional
        Mesh station ``s_m`` of the tensiometer [m] (required with
        `tension_file`); the nearest tabulated station is used.
    u_track_px : float
        Standard uncertainty of one tracked station position [px] (Type B;
        default 0.1 px, the sub-pixel accuracy the tracker is benchmarked to).
    u_input_s : float
        Input-parameter standard uncertainty of the simulated gap [s], if
        known (from sensitivities or Monte Carlo); 0 takes it from `inputs`, or
        states "not evaluated" without them.
    inputs : sequence of InputRun, or InputSamples
        Runs of the same scene at x +- u of each parameter it marks
        ``[uncertain]`` (:func:`validation.input_runs`): every scalar QoI is
        processed as for `sim_dir` and its u_input is the central-difference
        propagation (local linearity, uncorrelated inputs;
        :func:`validation.input_sensitivities`); or Monte Carlo runs
        (:func:`validation.input_samples`): u_input is the QoI's standard
        deviation over them (:func:`validation.input_monte_carlo`). A failed
        run makes u_input "not evaluated" with the reason.
    metrics : sequence of str, optional
        Metric names for :func:`validation.score` (default all).

    Returns
    -------
    Validation
        Status ``"failed"`` (falsy) when the clocks could not be aligned; the
        message says why (no time overlap, flat signals, ambiguous peak).

    Raises
    ------
    UserError
        Missing folders, tables or columns, NaN values, wrong units, bad
        options; the message names the file and column.
    """
    t_wall = time.perf_counter()
    if align not in ALIGNERS:
        raise UserError(f"must be one of {sorted(ALIGNERS)}", field="align", value=align)
    if detection not in DETECTIONS:
        raise UserError(f"must be one of {sorted(DETECTIONS)}", field="detection", value=detection)
    if not u_track_px >= 0:
        raise UserError("must be >= 0", field="u_track_px", value=u_track_px)
    if station_axis not in (None, 0, 1):
        raise UserError("must be 0 (x) or 1 (y)", field="station_axis", value=station_axis)
    sim = read_simulation(sim_dir)
    track = read_track(track_dir)
    notes: list[str] = []
    t_frames, fps, exp, exp_known = _frame_timing(track, fps_hz, exposure_s)
    T_f = 1.0 / fps
    if not exp_known:
        notes.append("exposure unknown: taken as 0 (no box filter)")

    # simulation geometry through the camera
    el = (sim.summary.get("model") or {}).get("element_length_m")
    t_sim, pts = _hermite_points(sim.nodes, el)
    px = project(camera, pts.reshape(-1, 3)).reshape(pts.shape[0], pts.shape[1], 2)
    scale = image_scale(camera, pts[0].mean(0))

    cl = track.centreline.sort_values(["frame", "point"])
    n_nan = int((~np.isfinite(cl[["x_px", "y_px"]].to_numpy(float))).any(1).sum())
    if n_nan:
        notes.append(f"{n_nan} centreline point(s) without a position ignored")
    groups = {int(f): g for f, g in cl.groupby("frame", sort=True)}
    frame_t = cl.groupby("frame", sort=True)["t_s"].first()
    curves_cam = [groups[f][["x_px", "y_px"]].to_numpy(float) for f in frame_t.index]
    t_cam = frame_t.to_numpy(float)
    if station_axis is None:
        ext = np.nanmedian([np.ptp(c[np.isfinite(c).all(1)], axis=0) if np.isfinite(c).all(1).sum() > 1
                            else [np.nan, np.nan] for c in curves_cam], axis=0)
        station_axis = int(np.nanargmax(ext))
    if stations_px is None:
        lo = np.nanpercentile([np.nanmin(c[:, station_axis]) if np.isfinite(c).any() else np.nan
                               for c in curves_cam], 90)
        hi = np.nanpercentile([np.nanmax(c[:, station_axis]) if np.isfinite(c).any() else np.nan
                               for c in curves_cam], 10)
        slo, shi = np.nanmin(px[..., station_axis]), np.nanmax(px[..., station_axis])
        lo, hi = max(lo, slo), min(hi, shi)
        if not hi > lo:
            raise UserError("the tracked filament and the projected simulation do not share an "
                            "image region: check the camera model", field="camera")
        stations_px = tuple(float(lo + f * (hi - lo)) for f in (0.25, 0.5, 0.75))
    stations_px = tuple(float(s) for s in stations_px)
    w_cam = station_positions(curves_cam, stations_px, axis=station_axis)
    w_sim = station_positions(list(px), stations_px, axis=station_axis)
    mid = len(stations_px) // 2

    # simulated and measured gaps (needed for event alignment too)
    threshold_m = threshold_px * scale
    gaps, gap_sim = _gap_qois(sim, bodies=vane_bodies, exposure_s=exp, threshold_m=threshold_m,
                              frame_period_s=T_f)
    ho = pd.DataFrame()
    fitted = pd.DataFrame()
    if track.vanes is not None:
        ho = handover_frames(track.vanes, frames=track.frames, file=str(track.path / "vanes"))
    if track.events is not None:
        fitted = fitted_gaps(track.events, file=str(track.path / "events"))

    # alignment
    y_align = w_cam[:, mid]
    if align_window_s is not None:
        lo_w, hi_w = (float(x) for x in align_window_s)
        if not hi_w > lo_w:
            raise UserError("must be (start, end) with end > start", field="align_window_s",
                            value=align_window_s)
        y_align = np.where((t_cam >= lo_w) & (t_cam <= hi_w), y_align, np.nan)
        notes.append(f"aligned on camera time {lo_w:.6g}..{hi_w:.6g} s")
    data = AlignmentData(
        t_cam=t_cam, y_cam=y_align, t_sim=t_sim, y_sim=w_sim[:, mid],
        events_cam=fitted["t_engage_s"].to_numpy(float) if len(fitted) else np.empty(0),
        events_sim=gap_sim["end_s"].to_numpy(float) if len(gap_sim) else np.empty(0),
        u_events_cam=fitted["u_duration_s"].to_numpy(float) / math.sqrt(2) if len(fitted) else None,
        exposure_s=exp)
    alignments = []
    for name, cls in ALIGNERS.items():
        needs_events = name != "xcorr"
        if needs_events and (data.events_cam.size == 0 or data.events_sim.size == 0):
            if name == align:
                alignments.append(Alignment(method=name, status="too_few_events",
                                            message="no handover events in footage or simulation"))
            continue
        alignments.append(cls(max_lag_s=max_lag_s)(data))
    alignment = next(a for a in alignments if a.method == align)
    camera_info = {"fps_hz": fps, "frame_period_s": T_f, "exposure_s": exp,
                   "exposure_known": exp_known, "threshold_px": threshold_px,
                   "threshold_m": threshold_m, "metres_per_pixel": scale,
                   "detection": detection, "model": type(camera).__name__}
    if not alignment:
        msg = (f"cannot align {track.path / 'centreline'} (t_s {t_cam[0]:.6g}..{t_cam[-1]:.6g} s) "
               f"with {sim.path / 'nodes'} (t_s {t_sim[0]:.6g}..{t_sim[-1]:.6g} s): "
               f"{alignment.message}")
        return Validation("failed", msg, str(sim.path), str(track.path), alignment,
                          tuple(alignments), (), stations_px, station_axis, gap_sim, ho, {}, (),
                          {}, camera_info, int(t_cam.size), time.perf_counter() - t_wall)

    # compared series on the camera's frame stamps
    comparisons = []
    t_on_sim = alignment.to_sim_time(t_cam)
    curves = {"t_sim_s": t_sim, "w_sim_px": w_sim, "t_cam_s": t_cam, "w_cam_px": w_cam}
    for j, s in enumerate(stations_px):
        sim_j = exposed_signal(t_sim, w_sim[:, j], t_on_sim, exposure_s=exp)
        comparisons.append(_compare(f"station_{j + 1}", "px", t_cam, w_cam[:, j], sim_j, scale,
                                    metrics, where=f"station {j + 1} at {'xy'[station_axis]}_px = {s:.1f}"))
    comparisons += _vane_comparisons(sim, track, camera, alignment, exp, metrics)
    if tension_file is not None:
        comparisons.append(_tension_comparison(sim, tension_file, tension_station_m, alignment,
                                               metrics))
    if gaps is not None and track.vanes is not None and "gap_m" in track.vanes.columns \
            and np.isfinite(track.vanes["gap_m"].to_numpy(float)).any() \
            and np.isfinite(gaps.clearance_m).sum() > 4:
        g = track.vanes.groupby("frame")[["t_s", "gap_m"]].agg({"t_s": "first", "gap_m": "min"})
        ok = np.isfinite(gaps.clearance_m)
        g_sim = exposed_signal(gaps.t_s[ok], gaps.clearance_m[ok],
                               alignment.to_sim_time(g["t_s"].to_numpy(float)), exposure_s=exp)
        comparisons.append(_compare("gap_function", "m", g["t_s"].to_numpy(float),
                                    g["gap_m"].to_numpy(float), g_sim, 1.0, metrics,
                                    where="smallest filament-vane clearance"))

    # reversing gap
    estimates: dict[str, GapEstimate] = {}
    t0_sim, t1_sim = alignment.to_sim_time(t_cam[0]), alignment.to_sim_time(t_cam[-1])
    if len(gap_sim):
        gap_sim = gap_sim.assign(start_cam_s=alignment.to_cam_time(gap_sim["start_s"]),
                                 end_cam_s=alignment.to_cam_time(gap_sim["end_s"]),
                                 in_footage=(gap_sim["start_s"] >= t0_sim) & (gap_sim["end_s"] <= t1_sim))
    if len(ho):
        phases = _release_phases(ho, fitted)
        estimates["counting"] = count_gap(ho["n_gap_frames"].to_numpy(), frame_period_s=T_f,
                                          exposure_s=exp, detection=detection, phases_s=phases)
    if len(fitted):
        estimates["fitted"] = pool_fitted(fitted)
        if len(ho):
            ho = _attach_fitted(ho, fitted)
    # scalar QoIs of the model, and their numerical uncertainty from refinement runs
    valid = np.isfinite(w_cam)
    qoi_args = dict(camera=camera, stations=stations_px, axis=station_axis, t_on_sim=t_on_sim,
                    valid=valid, scale=scale, exposure_s=exp, bodies=vane_bodies,
                    threshold_m=threshold_m, frame_period_s=T_f, window=(t0_sim, t1_sim))
    numerical = _refinement(refinement, lambda rec: _scalar_qois(rec, **qoi_args))
    study = input_study(inputs, lambda rec: _scalar_qois(rec, **qoi_args),
                        nominal=lambda: _scalar_qois(sim, **qoi_args))

    def u_in(name: str) -> tuple[float, str]:
        if u_input_s > 0:
            return u_input_s, "from the scene's uncertain parameters (given)"
        return input_entry(study, name)

    statements = []
    statements += _vv_excursions(comparisons, numerical, scale=scale, camera=camera,
                                 u_track_px=u_track_px, inputs=study)
    if len(gap_sim):
        sel = gap_sim[gap_sim["in_footage"]] if gap_sim["in_footage"].any() else gap_sim
        u_cal = _threshold_sensitivity(gaps, sel, exposure_s=exp, threshold_m=threshold_m,
                                       frame_period_s=T_f, camera=camera)
        est = estimates.get("counting")
        if est and np.isfinite(sel["visible_s"]).all():
            num = numerical.get("gap_camera_s", {})
            statements.append(_vv_gap("reversing gap seen by the camera (counting estimator)",
                                      float(sel["visible_s"].mean()), est,
                                      u_num=num.get("u_num", 0.0), num_source=num.get("source", _NO_NUM),
                                      u_cal=u_cal, u_input=u_in("gap_camera_s")[0],
                                      input_source=u_in("gap_camera_s")[1]))
        est = estimates.get("fitted")
        if est:
            num = numerical.get("gap_contact_s", {})
            statements.append(_vv_gap("reversing gap, contact to contact (fitted gap function)",
                                      float(sel["duration_s"].mean()), est,
                                      u_num=num.get("u_num", 0.0), num_source=num.get("source", _NO_NUM),
                                      u_cal=0.0, u_input=u_in("gap_contact_s")[0],
                                      input_source=u_in("gap_contact_s")[1]))
    elif sim.contacts is None:
        notes.append(f"no contacts table in {sim.path}: no simulated gap")
    failed = [c.name for c in comparisons if c.status == "failed"]
    if failed:
        notes.append(f"not compared: {', '.join(failed)}")
    partial = [c.name for c in comparisons if c.status == "partial"]
    if partial:
        notes.append(f"partial overlap or undefined metrics: {', '.join(partial)}")
    no_gap = not any("gap" in st.quantity for st in statements)
    if no_gap:
        notes.append("no V&V 20 gap statement (needs simulated contacts and tracked vanes)")
    status = "partial" if (failed or partial or not statements or (no_gap and gaps is not None)) \
        else "ok"
    msg = "; ".join([alignment.message] + notes)
    return Validation(status, msg, str(sim.path), str(track.path), alignment, tuple(alignments),
                      tuple(comparisons), stations_px, station_axis, gap_sim, ho, estimates,
                      tuple(statements), numerical, camera_info, int(t_cam.size),
                      time.perf_counter() - t_wall, curves, study)


_NO_NUM = "not evaluated (no refinement runs given)"


def _vv_excursions(comparisons, numerical, *, scale, camera, u_track_px, inputs=None
                   ) -> list[ValidationStatement]:
    """V&V 20 for the traverse excursion (peak-to-peak position) at each station [m].

    S and D are taken over the same frames (camera model applied to S). u_D:
    the tracker's localisation uncertainty on the two extreme frames,
    ``sqrt(2) u_track_px`` (Type B, from the tracker's accuracy benchmark; a
    Type A estimate from the record itself is not possible when the motion
    between frames dominates every difference estimator), and the relative
    image-scale uncertainty of a fitted camera times D.
    """
    out = []
    cov = getattr(camera, "cov", None)
    s_px = getattr(camera, "scale_px_m", None)
    rel = math.sqrt(max(np.asarray(cov)[0, 0], 0.0)) / s_px if cov is not None and s_px else 0.0
    for c in comparisons:
        if c.unit != "px" or c.scores is None:
            continue
        ok = np.isfinite(c.measured) & np.isfinite(c.simulated)
        m, sm = c.measured[ok], c.simulated[ok]
        S, D = float(np.ptp(sm)) * scale, float(np.ptp(m)) * scale
        u_noise, u_cal = math.sqrt(2) * u_track_px * scale, rel * D
        key = f"excursion_station_{c.name.split('_')[-1]}_m"
        num = numerical.get(key, {})
        u_num = num.get("u_num", 0.0)
        u_num = u_num if math.isfinite(u_num) else 0.0
        u_input, in_src = input_entry(inputs or {}, key)
        sources = {"u_num": num.get("source", _NO_NUM),
                   "u_input": in_src,
                   "u_D": f"tracker localisation {u_track_px:g} px on the two extreme frames "
                          f"({u_noise:.3g} m); "
                          f"image scale {u_cal:.3g} m"}
        out.append(validation_statement(S, D, u_num=u_num, u_input=u_input,
                                        u_D=math.hypot(u_noise, u_cal), k=2.0,
                                        quantity=f"traverse excursion at {c.name}", unit="m",
                                        sources=sources))
    return out


def _compare(name, unit, t, measured, simulated, scale, metrics, *, where) -> Comparison:
    ok = np.isfinite(measured) & np.isfinite(simulated)
    n_all = int(np.isfinite(measured).sum())
    if ok.sum() < 8:
        return Comparison(name, unit, t, measured, simulated, scale, None, "failed",
                          f"{where}: {int(ok.sum())} common samples (of {n_all} tracked)")
    col = f"value_{unit}"
    ref = pd.DataFrame({"t_s": t[ok], col: measured[ok]})
    cmp_ = pd.DataFrame({"t_s": t[ok], col: simulated[ok]})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = score(ref, cmp_, metrics=metrics, labels=("footage", "simulation"), quantity=name)
    frac = ok.sum() / max(n_all, 1)
    status = "ok" if sc.status == "ok" and frac > 0.99 else "partial"
    msg = f"{where}: {int(ok.sum())} frames compared ({frac:.0%} of tracked)"
    if sc.message:
        msg += f"; {sc.message}"
    return Comparison(name, unit, t, measured, simulated, scale, sc, status, msg)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _vane_image_angles(vanes: pd.DataFrame, camera) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per simulated vane ``rotor+vane``: times [s] and blade-axis angle in the image [rad].

    The blade axis of rotor angle ``phi`` is the world direction ``(cos phi,
    sin phi, 0)`` from the pivot (winder frame, rotor axes along ``z``); its
    image angle is measured from image +x toward +y, the tracker's convention.
    """
    out = {}
    for (rotor, vane), g in vanes.groupby(["rotor", "vane"], sort=True):
        g = g.sort_values("t_s")
        phi = g["theta_rad"].to_numpy(float)
        P = g[["pivot_x_m", "pivot_y_m", "pivot_z_m"]].to_numpy(float)
        tip = P + 0.02 * np.column_stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)])
        d = project(camera, tip) - project(camera, P)
        out[f"{rotor}{vane}"] = (g["t_s"].to_numpy(float), np.unwrap(np.arctan2(d[:, 1], d[:, 0])))
    return out


def _vane_comparisons(sim: SimulationRecord, track: TrackRecord, camera, alignment, exposure_s,
                      metrics) -> list[Comparison]:
    """Each tracked vane's angle against the simulated vane it matches best (circular RMS)."""
    if sim.vanes is None or track.vanes is None or "theta_rad" not in track.vanes.columns:
        return []
    sims = _vane_image_angles(sim.vanes, camera)
    out = []
    for vane, g in track.vanes.groupby("vane", sort=True):
        g = g.sort_values("t_s")
        t = g["t_s"].to_numpy(float)
        th = g["theta_rad"].to_numpy(float)
        ok = np.isfinite(th)
        if ok.sum() < 8:
            continue
        best = None
        for name, (ts, ang) in sims.items():
            model = exposed_signal(ts, ang, alignment.to_sim_time(t), exposure_s=exposure_s)
            d = _wrap(model - th)
            good = ok & np.isfinite(d)
            if good.sum() >= 8:
                rms = float(np.sqrt(np.mean(d[good] ** 2)))
                if best is None or rms < best[0]:
                    best = (rms, name, model)
        if best is None:
            continue
        _, name, model = best
        # unwrap the footage angle onto the model branch so both are continuous
        meas = model - _wrap(model - th)
        out.append(_compare(f"vane_{vane}", "rad", t, meas, model, math.nan, metrics,
                            where=f"tracked vane {vane} against simulated vane {name}"))
    return out


def _tension_comparison(sim: SimulationRecord, path, station_m, alignment, metrics) -> Comparison:
    """Measured tension against the simulated tension at the nearest mesh station."""
    if station_m is None:
        raise UserError("give the tensiometer's mesh station with the tension file",
                        field="tension_station_m")
    if sim.tension is None:
        raise UserError("no tension table in the simulation folder", file=sim.path, field="tension")
    meas = read_table(path, columns=("t_s", "tension_N"))
    _check_finite(meas, ("t_s",), Path(path))
    st = sim.tension["s_m"].to_numpy(float)
    s_near = float(st[np.argmin(np.abs(st - float(station_m)))])
    g = sim.tension[np.isclose(st, s_near)].groupby("t_s")["tension_N"].mean()
    t = meas["t_s"].to_numpy(float)
    model = exposed_signal(g.index.to_numpy(float), g.to_numpy(float), alignment.to_sim_time(t))
    return _compare("tension", "N", t, meas["tension_N"].to_numpy(float), model, math.nan, metrics,
                    where=f"measured tension against the simulation at s = {s_near:.4g} m")


def _release_phases(ho: pd.DataFrame, fitted: pd.DataFrame) -> np.ndarray | None:
    """Sub-frame release instant of each counted handover (from fitted events), or None."""
    if not len(fitted):
        return None
    t_rel = fitted["t_release_s"].to_numpy(float)
    out = []
    for a, b in zip(ho["t_last_contact_s"], ho["t_first_contact_s"]):
        k = np.flatnonzero((t_rel >= a - 1e-12) & (t_rel <= b + 1e-12))
        out.append(t_rel[k[0]] if k.size else math.nan)
    out = np.asarray(out)
    return out if np.isfinite(out).sum() >= 2 else None


def _attach_fitted(ho: pd.DataFrame, fitted: pd.DataFrame) -> pd.DataFrame:
    d = np.full(len(ho), np.nan)
    u = np.full(len(ho), np.nan)
    t_rel = fitted["t_release_s"].to_numpy(float)
    for i, (a, b) in enumerate(zip(ho["t_last_contact_s"], ho["t_first_contact_s"])):
        k = np.flatnonzero((t_rel >= a - 1e-12) & (t_rel <= b + 1e-12))
        if k.size:
            d[i] = fitted["duration_s"].iloc[k[0]]
            u[i] = fitted["u_duration_s"].iloc[k[0]]
    return ho.assign(fitted_duration_s=d, fitted_u_s=u)


def _threshold_sensitivity(gaps, sel, *, exposure_s, threshold_m, frame_period_s, camera) -> float:
    """Effect on the camera-model gap [s] of the image-scale uncertainty on the threshold."""
    cov = getattr(camera, "cov", None)
    s = getattr(camera, "scale_px_m", None)
    if gaps is None or cov is None or not s or threshold_m == 0:
        return 0.0
    rel = math.sqrt(max(np.asarray(cov)[0, 0], 0.0)) / s
    if rel == 0:
        return 0.0
    d_thr = threshold_m * rel
    hi = camera_gaps(gaps, exposure_s=exposure_s, threshold_m=threshold_m + d_thr,
                     frame_period_s=frame_period_s)
    lo = camera_gaps(gaps, exposure_s=exposure_s, threshold_m=threshold_m - d_thr,
                     frame_period_s=frame_period_s)
    idx = sel.index
    return float(abs(hi.loc[idx, "visible_s"].mean() - lo.loc[idx, "visible_s"].mean()) / 2)


def _scalar_qois(rec: SimulationRecord, *, camera, stations, axis, t_on_sim, valid, scale,
                 exposure_s, bodies, threshold_m, frame_period_s, window) -> dict[str, float]:
    """Scalar quantities of interest of one simulation, processed as the camera sees it.

    ``excursion_station_k_m``: peak-to-peak traverse position at station k over
    the frames where the footage has it (``valid``, (n_frames, n_stations));
    ``gap_camera_s`` / ``gap_contact_s``: mean camera-model / zero-force gap of
    the handovers inside the footage's simulated interval ``window``.
    """
    el = (rec.summary.get("model") or {}).get("element_length_m")
    t, pts = _hermite_points(rec.nodes, el)
    px = project(camera, pts.reshape(-1, 3)).reshape(pts.shape[0], pts.shape[1], 2)
    w = station_positions(list(px), stations, axis=axis)
    out: dict[str, float] = {}
    for j in range(len(stations)):
        sim_j = exposed_signal(t, w[:, j], t_on_sim, exposure_s=exposure_s)
        ok = valid[:, j] & np.isfinite(sim_j)
        out[f"excursion_station_{j + 1}_m"] = float(np.ptp(sim_j[ok])) * scale if ok.sum() > 1 \
            else math.nan
    _, gs = _gap_qois(rec, bodies=bodies, exposure_s=exposure_s, threshold_m=threshold_m,
                      frame_period_s=frame_period_s)
    if len(gs):
        inside = (gs["start_s"] >= window[0]) & (gs["end_s"] <= window[1])
        gs = gs[inside] if inside.any() else gs
        out["gap_camera_s"] = float(gs["visible_s"].mean())
        out["gap_contact_s"] = float(gs["duration_s"].mean())
    return out


def _refinement(runs, qois) -> dict:
    """GCI of every scalar QoI over refinement runs (h, dir), finest first.

    ``qois(record) -> dict`` computes the quantities of one run (the same
    processing as for the validated run).
    """
    runs = list(runs)
    if not runs:
        return {}
    if len(runs) not in (2, 3):
        raise UserError("give 2 or 3 refinement runs (h, folder)", field="refinement",
                        value=len(runs))
    h = [float(r[0]) for r in runs]
    values = [qois(read_simulation(d)) for _, d in runs]
    out: dict[str, Any] = {"h": h, "runs": [str(r[1]) for r in runs]}
    hs = ", ".join(f"{x:.3g}" for x in h)
    for key in values[0]:
        phi = [v.get(key, math.nan) for v in values]
        if not all(math.isfinite(x) for x in phi):
            out[key] = {"phi": phi, "u_num": math.nan, "status": "failed",
                        "source": f"not available in every refinement run ({hs} s)"}
            continue
        gc: GridConvergence = grid_convergence(phi, h, formal_order=None if len(h) == 3 else 2.0)
        if math.isfinite(gc.u_num):
            u, how = gc.u_num, f"time-step GCI over h = {hs} s (p = {gc.p:.3g}) {gc.message}"
        else:
            u = abs(phi[0] - phi[1])
            how = (f"GCI undefined over h = {hs} s ({gc.message}); u_num taken as the "
                   "fine-medium difference")
        out[key] = {"phi": phi, "p": gc.p, "phi_ext": gc.phi_ext, "gci_fine": gc.gci_fine,
                    "u_num": u, "status": gc.status, "message": gc.message, "source": how.strip()}
    return out


def _drop_none(obj):
    """The resolved scene without its unset (None) options, as a scene file would be."""
    if isinstance(obj, dict):
        return {k: _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_drop_none(v) for v in obj]
    return obj


def refinement_runs(sim_dir: str | os.PathLike, out_dir: str | os.PathLike, *, levels: int = 2,
                    scene: str | os.PathLike | dict | None = None, scene_file=None,
                    progress=None) -> tuple[list[tuple[float, Path]], str]:
    """Re-run the scene of `sim_dir` at coarser time resolution for the GCI.

    The scene is taken from ``summary.json`` (``scene``, fully resolved) and
    re-simulated with the refinement parameter multiplied by ``r`` per level:
    the step ``step_s`` (``r = 2``) for a fixed-step integrator (``rk4`` or
    ``fixed_step = true``), else the relative tolerance ``rtol`` (``r = 10``;
    a convergence check rather than a true h^p study, see validation.md 3.3).
    Coarser runs cost less than the original.

    Parameters
    ----------
    sim_dir : path
        A finished ``filwind simulate`` folder.
    out_dir : path
        Where the runs go (``out_dir/refine_1``, ...).
    levels : int
        Number of coarser runs (1 or 2).
    scene : path or dict, optional
        The scene file (or its parsed TOML dict) that produced `sim_dir`;
        default the resolved scene of the summary, which re-parses only when
        it has no derived values.
    scene_file : path, optional
        With a dict `scene`: the file it came from (relative paths in it).
    progress : callable, optional
        ``progress(text)`` for one line per run.

    Returns
    -------
    runs : list of (h, Path)
        ``(h, folder)`` finest first, starting with `sim_dir`; a run that
        fails stops the sequence.
    message : str
        What was run, and why it stopped early if it did.
    """
    from simulator._outputs import write_outputs
    from simulator._scene import parse_scene, simulate_scene

    if levels not in (1, 2):
        raise UserError("must be 1 or 2", field="levels", value=levels)
    src = Path(sim_dir)
    summary_path = src / "summary.json"
    if not summary_path.exists():
        raise UserError("needs summary.json with the resolved scene", file=summary_path)
    from filwind._schema import load_toml

    if scene is None:
        resolved = read_json(summary_path).get("scene")
        if not isinstance(resolved, dict) or "integrator" not in resolved:
            raise UserError("no resolved scene in the summary; give the scene file",
                            file=summary_path, field="scene")
        base, where = _drop_none(resolved), summary_path
    elif isinstance(scene, dict):
        base, where = json.loads(json.dumps(scene)), scene_file
    else:
        base, where = load_toml(scene), Path(scene)
    # the integrator options as they ran (defaults filled)
    integ = dict(parse_scene(base, file=where).resolved["integrator"])
    fixed = integ.get("name") == "rk4" or bool(integ.get("fixed_step"))
    key, ratio = ("step_s", 2.0) if fixed else ("rtol", 10.0)
    if integ.get(key) is None:
        raise UserError(f"integrator has no {key} to refine", file=summary_path,
                        field=f"scene.integrator.{key}")
    h0 = float(integ[key])
    runs: list[tuple[float, Path]] = [(h0, src)]
    notes = [f"refinement parameter {key}, ratio {ratio:g}"]
    for k in range(1, levels + 1):
        h = h0 * ratio ** k
        raw = json.loads(json.dumps(base))
        raw.setdefault("integrator", {})[key] = h
        sc = parse_scene(raw, file=where)
        run = simulate_scene(sc)
        dest = Path(out_dir) / f"refine_{k}"
        write_outputs(dest, run.model, run.result, sc.resolved, recorder=run.recorder)
        if progress:
            progress(f"refinement run {k}: {key} = {h:.3g}: {run.result.status}, "
                     f"{run.result.wall_s:.2f} s")
        if run.result.status != "finished":
            notes.append(f"{key} = {h:.3g} failed ({run.result.message})")
            break
        runs.append((h, dest))
    return runs, "; ".join(notes)
