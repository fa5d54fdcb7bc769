"""``track(footage, options=...)``: centreline and vanes for every frame.

Work is split into chunks of consecutive frames (``chunk_frames``) that are
processed independently, in parallel worker processes, and written to
``<out>/.track-chunks/`` as soon as each is done; an interrupted run resumes
with the chunks that are missing. Inside a chunk each frame predicts its
search region from the previous frame (a band of ``roi_margin_px`` around the
previous centreline; the blade angle extrapolated from the last two
measurements); the first frame of a chunk, any frame after a lost filament,
after the followed filament lost a tenth of its length or when an end of it
lies inside the view (a piece lost next to a blade), and every
``REFRESH_FRAMES``-th frame search the whole frame (or the sidecar
``roi_px``). Because
chunk boundaries are fixed by the options, results do not depend on the
number of workers or on an interruption.

Per frame (``status``): ``dropped``/``corrupt`` come from the reader (with
its reason); ``no_filament`` when no chain of ``link.min_points`` points is
found; otherwise ``ok``.

After all chunks: per vane, a local quadratic ``theta(t)`` over
``+-angle_window_frames`` frames; per frame, the gap between the blade at the
fitted angle and the frame's centreline stations (:func:`tracking._vanes.blade_gap`);
contact transitions from zero crossings of the fitted gap.

Vanes are detected only when blades are given (``options.blades``) *and* the
footage does not say ``vanes_in_view = false``; otherwise no vane work at all.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import math
import multiprocessing as mp
import os
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import pandas as pd

from filwind import UserError
from filwind._io import atomic_path, read_table, write_json, write_table

from . import schema
from ._footage import FrameSequence, open_footage
from ._link import Centreline, LinkOptions, link_along, link_centreline
from ._ridge import (DETECTORS, POLARITIES, RidgePoints, choose_polarity, correct_edge_bias,
                     edge_bias, noise_sigma, sigma_for_width)
from ._vanes import (Blade, _blade_gap_splines, _gap_splines, contact_events, contact_state,
                     fit_angle, measure_blade)

__all__ = ["TrackOptions", "TrackResult", "track", "write_track", "discard_chunks"]

CHUNK_DIR = ".track-chunks"
#: frames between whole-ROI searches while the filament is followed in a band
REFRESH_FRAMES = 200


@dataclass(frozen=True)
class TrackOptions:
    """Options of :func:`track` (lengths in px).

    Attributes
    ----------
    filament_width_px : float
        Expected filament width in the image (sets sigma; its half is the
        filament radius in the gap).
    blur_px : float
        Motion blur across the filament during one exposure (sets sigma).
    sigma_px : float or None
        Smoothing scale; None = :func:`tracking._ridge.sigma_for_width`.
    polarity : {"auto", "bright", "dark"} or None
        None takes the footage's (sidecar) polarity; ``"auto"`` decides once
        from the first good frame.
    threshold : float or None
        Ridge response threshold, counts/px^2 (None = automatic).
    psf_px : float
        Known optical blur sigma, removed from the width estimate.
    detector : str
        Ridge detector registry name (:data:`tracking._ridge.DETECTORS`).
    link : LinkOptions
    blades : tuple of Blade
        Vane blades to track (empty = no vane detection).
    rail_y_px : float or None
        Image row of the traverse rail: gaps are taken at the filament's
        crossing of it (:func:`tracking._vanes.blade_gap`); None = nearest
        filament point.
    roi_margin_px : float
        Half width of the band searched around the previous centreline.
    predict : bool
        Follow the filament from frame to frame: search a band around the
        previous centreline and order its points along it
        (:func:`tracking._link.link_along`). False searches every frame
        whole and links it with the full linker (slow; the reference the
        fast path is tested against).
    edge_correction : bool
        Correct the pull of a blade edge on nearby centreline points; points
        on or within ``sigma + 1.5`` px of a blade are always masked.
    angle_window_frames : int
        Half window of the local angle fit, frames.
    event_fit_frames : int
        Free-side frames used for each contact time.
    contact_band_px : float
        Hysteresis of the contact state: in contact from ``gap <= 0`` until
        ``gap > contact_band_px`` (:func:`tracking._vanes.contact_state`).
    vane_search_deg : float
        Coarse search half range around the kinematic guess, degrees.
    arc_step_px : float
        Radial spacing of the arcs on which blade edges are located, px.
    chunk_frames : int
        Frames per chunk (unit of parallel work and of resumption).
    workers : int
        Worker processes (1 = in-process).
    """

    filament_width_px: float = 3.0
    blur_px: float = 0.0
    sigma_px: float | None = None
    polarity: str | None = None
    threshold: float | None = None
    psf_px: float = 0.0
    detector: str = "steger"
    link: LinkOptions = LinkOptions()
    blades: tuple[Blade, ...] = ()
    rail_y_px: float | None = None
    roi_margin_px: float = 10.0
    predict: bool = True
    edge_correction: bool = True
    angle_window_frames: int = 8
    event_fit_frames: int = 4
    contact_band_px: float = 1.0
    vane_search_deg: float = 20.0
    arc_step_px: float = 2.0
    chunk_frames: int = 1000
    workers: int = 1

    def __post_init__(self) -> None:
        if self.polarity is not None and self.polarity not in POLARITIES:
            raise UserError(f"must be one of {POLARITIES}", field="polarity", value=self.polarity)
        if self.detector not in DETECTORS:
            raise UserError(f"unknown detector; known: {sorted(DETECTORS)}", field="detector",
                            value=self.detector)
        for name in ("chunk_frames", "workers", "angle_window_frames", "event_fit_frames"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise UserError("must be an integer >= 1", field=name, value=v)
        if self.event_fit_frames < 2:
            raise UserError("must be >= 2", field="event_fit_frames", value=self.event_fit_frames)
        if not self.roi_margin_px > 0:
            raise UserError("must be > 0", field="roi_margin_px", value=self.roi_margin_px)
        sigma_for_width(self.filament_width_px, blur_px=self.blur_px)  # validates both

    @property
    def sigma(self) -> float:
        """The smoothing scale used, px."""
        if self.sigma_px is not None:
            return float(self.sigma_px)
        return sigma_for_width(self.filament_width_px, blur_px=self.blur_px)

    def fingerprint(self, footage: FrameSequence) -> str:
        """Hash of everything that changes the per-frame results."""
        opts = asdict(replace(self, workers=1))
        key = json.dumps({"opts": opts, "footage": str(footage.path), "n": len(footage),
                          "fps": footage.fps_hz, "t0": footage.t0_s}, sort_keys=True, default=str)
        return hashlib.sha256(key.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class TrackResult:
    """Result of :func:`track`.

    Attributes
    ----------
    centreline : DataFrame
        Read on first access from `centreline_file` (the main process never
        holds the whole table during the run); :meth:`centreline_of` reads
        only some frames.
    vanes, frames, events : DataFrame
        Tables in the :mod:`tracking.schema` columns (``frames`` has an extra
        ``reason`` column).
    status : str
        ``"ok"``, ``"partial"`` (some chunks failed; their frames are
        missing from the tables) or ``"failed"``.
    message : str
    polarity : str
        Filament polarity used.
    sigma_px : float
    n_frames, n_ok, n_no_filament, n_dropped, n_corrupt : int
        Frame counts by status.
    n_chunks, n_chunks_resumed : int
        Chunks in the run and chunks taken from an earlier, interrupted run.
    decode_s, detect_s, vanes_s, wall_s : float
        Time spent decoding frames, finding/linking the filament, measuring
        blades (summed over workers), and the wall time of the call.
    centreline_file : Path or None
        The gathered centreline table (Parquet, in ``<out_dir>/.track-chunks``),
        or None when it is held in memory (`centreline_table`).
    centreline_table : DataFrame or None
    """

    vanes: pd.DataFrame
    frames: pd.DataFrame
    events: pd.DataFrame
    status: str
    message: str
    polarity: str
    sigma_px: float
    n_frames: int
    n_ok: int
    n_no_filament: int
    n_dropped: int
    n_corrupt: int
    n_chunks: int
    n_chunks_resumed: int
    decode_s: float
    detect_s: float
    vanes_s: float
    wall_s: float
    counters: dict = field(default_factory=dict)
    centreline_file: Path | None = None
    centreline_table: pd.DataFrame | None = field(default=None, repr=False)

    @functools.cached_property
    def centreline(self) -> pd.DataFrame:
        """The centreline table (:data:`tracking.schema.CENTRELINE` columns)."""
        if self.centreline_table is not None:
            return self.centreline_table
        return read_table(self.centreline_file)

    def centreline_of(self, frames: list[int]) -> pd.DataFrame:
        """The centreline rows of `frames` only."""
        if self.centreline_table is not None or "centreline" in self.__dict__:
            cl = self.centreline
            return cl[cl["frame"].isin(frames)].reset_index(drop=True)
        import pyarrow.parquet as pq
        return pq.read_table(self.centreline_file, filters=[("frame", "in", list(frames))]
                             ).to_pandas()


# -- per-frame work ----------------------------------------------------------------------

class _FrameTracker:
    """State carried from frame to frame inside one chunk."""

    def __init__(self, options: TrackOptions, *, polarity: str, shape: tuple[int, int],
                 roi: tuple[int, int, int, int] | None, blades: tuple[Blade, ...]) -> None:
        self.o = options
        self.sigma = options.sigma
        self.detector = DETECTORS[options.detector](
            sigma=self.sigma, polarity=polarity, threshold=options.threshold,
            psf_px=options.psf_px, width_px=options.filament_width_px)
        self.shape = shape
        self.roi = roi or (0, 0, shape[1], shape[0])
        self.blades = blades
        self.prev: Centreline | None = None
        self.prev_theta: dict[int, list[tuple[float, float]]] = {b.vane: [] for b in blades}
        self.pad = int(math.ceil(4.0 * self.sigma)) + 2
        self.vane_s = 0.0  # time spent on blade guesses and measurements
        self.noise_sigma: float | None = None
        self.full_len = 0.0  # filament length found by the last whole-ROI search
        self.since_full = 0
        self.searched_full = True
        self.n_fast = 0  # frames linked along the previous curve

    # vanes ---------------------------------------------------------------------------
    def _guess(self, image: np.ndarray, blade: Blade, t: float) -> tuple[float, float]:
        """Predicted angle and contrast: extrapolated from the last two frames, else searched."""
        hist = self.prev_theta[blade.vane]
        if len(hist) >= 2:
            (t1, a1, _), (t2, a2, c2) = hist[-2], hist[-1]
            return a2 + (a2 - a1) / (t2 - t1) * (t - t2), c2
        if hist:
            return hist[-1][1] + blade.omega_rad_s * (t - hist[-1][0]), hist[-1][2]
        kin = blade.predict(t)
        if not blade.visible(kin, self.shape):  # out of view: no search
            return kin, math.nan
        return _coarse_angle(image, blade, kin, math.radians(self.o.vane_search_deg)), math.nan

    def _mask(self, angles: list[tuple[Blade, float, float]]
              ) -> Callable[[tuple[int, int, int, int]], np.ndarray | None]:
        """For a region ``(x0, y0, x1, y1)``: pixels whose line points are blade edges.

        A step edge gives a ridge response on its side that is brighter in
        the detected polarity, within about ``sigma + 1`` px of the edge. The
        mask is the band from ``0.5`` px on the other side to ``sigma + 1.5``
        px on that side of every blade edge; the blade interior stays
        searchable, because a filament that overlaps a blade in the image
        (light adds) is still a line there. Of unknown contrast (first
        frame of a chunk), both sides get ``sigma + 1.5`` px.
        """
        sign = 1.0 if self.detector.polarity == "bright" else -1.0
        wide = self.sigma + 1.5
        parts = []
        for blade, theta, contrast in angles:
            if not math.isfinite(theta) or not blade.visible(theta, self.shape, min_fraction=0.0):
                continue
            if not math.isfinite(contrast):
                g_out, g_in = wide, wide
            elif sign * contrast > 0:  # brighter blade: responses inside its edges
                g_out, g_in = 0.5, wide
            else:
                g_out, g_in = wide, 0.5
            outline = blade.corners(theta, grow_px=g_out)
            parts.append((blade, theta, g_out, g_in, outline.min(axis=0), outline.max(axis=0)))

        def region(box: tuple[int, int, int, int]) -> np.ndarray | None:
            x0, y0, x1, y1 = box
            mask = None
            for blade, theta, g_out, g_in, lo, hi in parts:
                if hi[0] < x0 or lo[0] > x1 or hi[1] < y0 or lo[1] > y1:
                    continue
                shape = (y1 - y0, x1 - x0)
                m = blade.mask(theta, shape, grow_px=g_out, origin=(x0, y0))
                if g_in < blade.half_width_px - 0.5:
                    m &= ~blade.mask(theta, shape, grow_px=-g_in, origin=(x0, y0))
                mask = m if mask is None else mask | m
            return mask

        return region

    def step(self, image: np.ndarray, t: float) -> tuple[list, Centreline | None]:
        """Blade poses and filament centreline of one frame."""
        tic = time.perf_counter()
        guesses = [(b, *self._guess(image, b, t)) for b in self.blades]
        self.vane_s += time.perf_counter() - tic
        pts = self._points(image, self._mask(guesses))
        tic = time.perf_counter()
        poses = []
        for blade, theta_g, _ in guesses:
            pose = measure_blade(image, blade, theta_g, avoid=(pts.x[::3], pts.y[::3]),
                                 avoid_px=0.5 * self.o.filament_width_px + 3.0 * self.sigma,
                                 arc_step_px=self.o.arc_step_px,
                                 refine=len(self.prev_theta[blade.vane]) < 2)
            hist = self.prev_theta[blade.vane]
            if pose.status == "ok":
                hist.append((t, pose.theta_rad, pose.contrast))
                del hist[:-2]
            else:
                hist.clear()
            poses.append((blade, pose))
        self.vane_s += time.perf_counter() - tic
        active = [(b, p) for b, p in poses if p.status == "ok"]
        moved = any(abs(p.theta_rad - g[1]) * b.tip_px > 0.5 or not math.isfinite(g[2])
                    for (b, p), g in zip(poses, guesses) if p.status == "ok")
        if moved:  # the mask was drawn at a poor guess: detect again at the measured pose
            pts = self._points(image, self._mask([(b, p.theta_rad, p.contrast) for b, p in active]))
        if active and self.o.edge_correction and len(pts):
            pts = self._correct(pts, active)
        line = None
        hidden = self._hidden(active) if active else None
        if not self.searched_full:  # followed in a band: order the points by the previous curve
            line = link_along(pts, self.prev.x, self.prev.y, band_px=self.o.roi_margin_px,
                              options=self.o.link, psf_px=self.o.psf_px, hidden=hidden)
            self.n_fast += line is not None
        if line is None:
            line = link_centreline(pts, options=self.o.link, psf_px=self.o.psf_px, hidden=hidden)
        self.prev = line
        if line is not None and self.searched_full:
            self.full_len = float(line.s[-1])
        return poses, line

    # filament ------------------------------------------------------------------------
    def _search_whole(self) -> bool:
        """Whether to search the whole ROI (else the band around the previous centreline)."""
        self.since_full += 1
        # search everything when there is nothing to follow, when the filament
        # followed has lost a piece (a tenth of its length, or an end inside
        # the view), and every REFRESH_FRAMES frames
        self.searched_full = (not self.o.predict or self.prev is None
                              or self.prev.s[-1] < 0.9 * self.full_len
                              or self.since_full >= REFRESH_FRAMES or not self._ends_at_border())
        if self.searched_full:
            self.since_full = 0
        return self.searched_full

    def _ends_at_border(self) -> bool:
        """Whether both ends of the followed filament lie near the ROI border.

        A filament crosses the field of view; an end well inside it means a
        piece was lost (masked next to a blade, or not linked) and must be
        searched for again.
        """
        x0, y0, w, h = self.roi
        reach = self.o.roi_margin_px + self.pad
        for x, y in ((self.prev.x[0], self.prev.y[0]), (self.prev.x[-1], self.prev.y[-1])):
            if min(x - x0, x0 + w - 1 - x, y - y0, y0 + h - 1 - y) > reach:
                return False
        return True

    def _points(self, image: np.ndarray, mask: Callable) -> RidgePoints:
        """Line points of the ROI, or of the band of ``roi_margin_px`` around the previous curve.

        The band's pixels (and the duplicates' partners next to them, 2.5 px
        more) are searched by :meth:`tracking._ridge.RidgeDetector.band`:
        the whole-ROI detector's points there.
        """
        if not self.noise_sigma:  # once per chunk, from its first frame that has noise
            self.noise_sigma = noise_sigma(image) or None
        x0, y0, w, h = self.roi
        sub = image[y0:y0 + h, x0:x0 + w]

        def region(box: tuple[int, int, int, int]) -> np.ndarray | None:
            return mask((box[0] + x0, box[1] + y0, box[2] + x0, box[3] + y0))

        if self._search_whole():
            pts = self.detector(sub, mask=region((0, 0, w, h)), noise_sigma=self.noise_sigma)
        else:
            pts = self.detector.band(sub, self.prev.x - x0, self.prev.y - y0,
                                     band_px=self.o.roi_margin_px + 2.5, mask_of=region,
                                     noise_sigma=self.noise_sigma)
        return pts.shifted(x0, y0) if x0 or y0 else pts

    def _hidden(self, active: list) -> Callable[[np.ndarray, np.ndarray], bool]:
        """Whether a straight join runs (80 % of it) within the masked band of a blade edge."""
        band = self.sigma + 2.0

        def hidden(p: np.ndarray, q: np.ndarray) -> bool:
            u = np.linspace(0.0, 1.0, 21)[1:-1, None]
            xy = p + u * (q - p)
            near = np.zeros(len(xy), dtype=bool)
            for blade, pose in active:
                d, _, _ = blade.signed_distance(pose.theta_rad, xy[:, 0], xy[:, 1])
                near |= np.abs(d) <= band
            return bool(near.mean() >= 0.8)

        return hidden

    def _correct(self, pts: RidgePoints, active: list) -> RidgePoints:
        reach = 0.5 * self.o.filament_width_px + 3.0 * self.sigma + 2.0
        best_d = np.full(len(pts), np.inf)
        ex, ey, ratio = np.zeros(len(pts)), np.zeros(len(pts)), np.zeros(len(pts))
        line_c = float(np.median(pts.strength)) if len(pts) else 1.0
        sign = 1.0 if pts.polarity == "bright" else -1.0
        for blade, pose in active:
            d, bx, by = blade.signed_distance(pose.theta_rad, pts.x, pts.y)
            dist = np.abs(d)
            near = (dist > 0) & (dist < reach) & (dist < best_d)
            if not near.any():
                continue
            best_d[near] = dist[near]
            ex[near] = (bx[near] - pts.x[near]) / dist[near]
            ey[near] = (by[near] - pts.y[near]) / dist[near]
            # towards the edge the level rises by the blade contrast from outside,
            # and falls by it from inside the blade
            ratio[near] = np.sign(d[near]) * sign * pose.contrast / max(line_c, 1e-9)
        return correct_edge_bias(pts, edge_distance_px=best_d, edge_dir=(ex, ey),
                                 edge_ratio=ratio, width_px=self.o.filament_width_px,
                                 psf_px=self.o.psf_px)


def _coarse_angle(image: np.ndarray, blade: Blade, guess: float, span: float) -> float:
    """Angle within ``guess +- span`` whose blade axis differs most from its sides."""
    r = np.linspace(blade.hub_px + 2, blade.tip_px - blade.tip_bevel_px - 2, 24)
    step = 0.5 * blade.half_width_px / blade.tip_px
    cand = guess + np.arange(-span, span + 1e-12, step)
    img = np.ascontiguousarray(image, dtype=np.float32)
    h, w = img.shape

    def sample(angles, offset):
        x = blade.pivot_x_px + r[None, :] * np.cos(angles[:, None]) - offset * np.sin(angles[:, None])
        y = blade.pivot_y_px + r[None, :] * np.sin(angles[:, None]) + offset * np.cos(angles[:, None])
        ok = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
        v = cv2.remap(img, x.astype(np.float32), y.astype(np.float32), cv2.INTER_LINEAR)
        return np.where(ok, v, np.nan)

    off = 2.0 * blade.half_width_px + 3.0
    on = sample(cand, 0.0)
    side = 0.5 * (sample(cand, off) + sample(cand, -off))
    diff = np.abs(on - side)
    seen = np.isfinite(diff).any(axis=1)  # candidates with some of the axis in view
    if not seen.any():
        return guess
    score = np.full(cand.size, -np.inf)
    score[seen] = np.nanmedian(diff[seen], axis=1)
    return float(cand[int(np.argmax(score))])


# -- chunks -----------------------------------------------------------------------------

@dataclass(frozen=True)
class _ChunkSpec:
    index: int
    start: int
    stop: int
    path: str
    sidecar: str | None
    fps_hz: float
    polarity: str
    options: TrackOptions
    blades: tuple[Blade, ...]
    out: str


def _chunk_files(out: Path, index: int) -> dict[str, Path]:
    base = out / CHUNK_DIR
    return {k: base / f"{k}_{index:06d}.parquet" for k in ("centreline", "frames", "poses")} | {
        "done": base / f"done_{index:06d}.json"}


#: the footage of the running :func:`track`, by chunk key, when its reader
#: holds no open file (it opens each frame): chunks -- in-process or in forked
#: workers, which inherit it -- use it instead of opening the footage again,
#: which probes every frame header of the sequence (per chunk: quadratic)
_SHARED_FOOTAGE: dict[tuple, FrameSequence] = {}


def _footage_key(path: str, sidecar: str | None, fps_hz: float) -> tuple:
    return (path, sidecar, float(fps_hz))


def _shareable(footage: FrameSequence) -> bool:
    from ._readers import FrameReader
    reader = getattr(footage, "_reader", None)
    return reader is not None and type(reader).close is FrameReader.close


def _run_chunk(spec: _ChunkSpec) -> dict:
    """Track frames ``start..stop-1`` and persist the chunk (worker entry point)."""
    cv2.setNumThreads(1)
    shared = _SHARED_FOOTAGE.get(_footage_key(spec.path, spec.sidecar, spec.fps_hz))
    seq = shared if shared is not None else open_footage(spec.path, sidecar=spec.sidecar,
                                                         fps_hz=spec.fps_hz)
    tracker = _FrameTracker(spec.options, polarity=spec.polarity, shape=seq.shape, roi=seq.roi,
                            blades=spec.blades)
    cl_rows: list[tuple] = []
    fr_rows: list[tuple] = []
    po_rows: list[tuple] = []
    t_dec = t_det = 0.0
    tic = time.perf_counter()
    for fr in seq.iter_frames(start=spec.start, stop=spec.stop):
        t_dec += time.perf_counter() - tic
        if fr.status != "ok":
            fr_rows.append((fr.index, fr.t_s, fr.status, 0, fr.reason))
            tracker.prev = None
            tic = time.perf_counter()
            continue
        img = fr.image
        t0 = time.perf_counter()
        poses, line = tracker.step(img, fr.t_s)
        t_det += time.perf_counter() - t0
        for blade, pose in poses:
            po_rows.append((fr.index, fr.t_s, blade.vane, pose.theta_rad, pose.theta_err_rad,
                            pose.contrast, pose.status))
        if line is None:
            fr_rows.append((fr.index, fr.t_s, "no_filament", 0, "no chain of enough line points"))
        else:
            n = line.s.size
            fr_rows.append((fr.index, fr.t_s, "ok", n, ""))
            cl_rows.append((np.full(n, fr.index), np.full(n, fr.t_s), np.arange(n), line.s,
                            line.x, line.y, line.width, line.strength,
                            np.full(n, line.residual_sd)))
        tic = time.perf_counter()
    if shared is None:
        seq.close()
    files = _chunk_files(Path(spec.out), spec.index)
    cols = _CL_COLS
    if cl_rows:
        cl = pd.DataFrame({c: np.concatenate([r[i] for r in cl_rows]) for i, c in enumerate(cols)})
    else:
        cl = pd.DataFrame({c: np.empty(0) for c in cols})
    cl = cl.astype({"frame": "int64", "point": "int64"})
    fr_df = pd.DataFrame(fr_rows, columns=["frame", "t_s", "status", "n_points", "reason"]).astype(
        {"frame": "int64", "n_points": "int64"})
    po = pd.DataFrame(po_rows, columns=["frame", "t_s", "vane", "theta_rad", "theta_err_rad",
                                        "contrast", "status"]).astype({"frame": "int64"})
    write_table(cl, files["centreline"])
    write_table(fr_df, files["frames"])
    write_table(po, files["poses"])
    stats = {"index": spec.index, "start": spec.start, "stop": spec.stop, "decode_s": t_dec,
             "detect_s": t_det - tracker.vane_s, "vanes_s": tracker.vane_s}
    write_json(stats, files["done"])  # written last: the chunk counts as done
    return stats


# -- global stage -----------------------------------------------------------------------

def _to_metres(calibration, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reference-plane coordinates, m (``Calibration.pixels_to_plane``); NaN without one."""
    if calibration is None or len(x) == 0:
        return np.full(len(x), np.nan), np.full(len(y), np.nan)
    uv = calibration.pixels_to_plane(np.column_stack([x, y]).astype(float))
    return uv[:, 0], uv[:, 1]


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


def _decide_polarity(footage: FrameSequence, options: TrackOptions) -> str:
    pol = options.polarity or footage.polarity or "auto"
    if pol != "auto":
        return pol
    for fr in footage.iter_frames(stop=min(len(footage), 50)):
        if fr.status == "ok":
            return choose_polarity(fr.image, sigma=options.sigma, width_px=options.filament_width_px)
    return "bright"


def track(footage: FrameSequence, *, options: TrackOptions = TrackOptions(),
          out_dir: str | os.PathLike | None = None,
          progress: Callable[[int, int], None] | None = None) -> TrackResult:
    """Track the filament centreline (and vanes) in every frame of `footage`.

    Parameters
    ----------
    footage : FrameSequence
        From :func:`tracking.open_footage`.
    options : TrackOptions
    out_dir : path-like, optional
        Where chunk results are persisted (``<out_dir>/.track-chunks``); a
        later call with the same footage and options resumes from them. The
        final tables are *not* written here; see :func:`tracking.write_track`.
        Without it a temporary folder is used and removed.
    progress : callable ``(chunks_done, chunks_total)``, optional

    Returns
    -------
    TrackResult
    """
    wall0 = time.perf_counter()
    polarity = _decide_polarity(footage, options)
    vanes_on = bool(options.blades) and bool(getattr(footage, "vanes_in_view", True))
    blades = options.blades if vanes_on else ()
    tmp = None
    if out_dir is None:
        import tempfile
        tmp = tempfile.mkdtemp(prefix="filwind-track-")
        out = Path(tmp)
    else:
        out = Path(out_dir)
    chunk_root = out / CHUNK_DIR
    chunk_root.mkdir(parents=True, exist_ok=True)
    fp = options.fingerprint(footage) + polarity
    manifest = chunk_root / "manifest.json"
    if manifest.exists() and json.loads(manifest.read_text()).get("fingerprint") != fp:
        shutil.rmtree(chunk_root)  # results of other options or footage: start over
        chunk_root.mkdir(parents=True)
    write_json({"fingerprint": fp, "footage": str(footage.path)}, manifest)
    if blades and options.edge_correction:  # build the edge model once, before forking
        edge_bias(np.array([options.filament_width_px]), width_px=options.filament_width_px,
                  edge_ratio=np.array([0.5]), sigma=options.sigma, psf_px=options.psf_px)
    n = len(footage)
    cf = options.chunk_frames
    specs = [_ChunkSpec(i, s, min(s + cf, n), str(footage.path),
                        None if footage.sidecar is None else str(footage.sidecar), footage.fps_hz,
                        polarity, options, blades, str(out))
             for i, s in enumerate(range(0, n, cf))]
    todo = [s for s in specs if not _chunk_files(out, s.index)["done"].exists()]
    resumed = len(specs) - len(todo)
    failures: list[str] = []
    done = resumed
    if progress:
        progress(done, len(specs))
    key = _footage_key(str(footage.path),
                       None if footage.sidecar is None else str(footage.sidecar), footage.fps_hz)
    if _shareable(footage):
        _SHARED_FOOTAGE[key] = footage
    try:
        with contextlib.ExitStack() as stack:
            if options.workers > 1 and len(todo) > 1:
                pool = stack.enter_context(
                    mp.get_context("fork").Pool(min(options.workers, len(todo))))
                results = pool.imap_unordered(_safe_chunk, todo)
            else:
                results = map(_safe_chunk, todo)
            for res in results:
                done += 1
                if "error" in res:
                    failures.append(res["error"])
                if progress:
                    progress(done, len(specs))
    finally:
        _SHARED_FOOTAGE.pop(key, None)
    # gather: frames and poses in memory, the centreline streamed to one file
    parts = {"frames": [], "poses": []}
    dec = det = van = 0.0
    done_chunks = []
    for spec in specs:
        files = _chunk_files(out, spec.index)
        if not files["done"].exists():
            continue
        stats = json.loads(files["done"].read_text())
        dec, det, van = dec + stats["decode_s"], det + stats["detect_s"], van + stats["vanes_s"]
        done_chunks.append(spec.index)
        for k in parts:
            parts[k].append(read_table(files[k]))
    cat = lambda k: pd.concat(parts[k], ignore_index=True) if parts[k] else None  # noqa: E731
    frames, poses = cat("frames"), cat("poses")
    parts.clear()
    if frames is None:
        frames = pd.DataFrame(columns=["frame", "t_s", "status", "n_points", "reason"])
        poses = pd.DataFrame(columns=["frame", "t_s", "vane", "theta_rad", "theta_err_rad",
                                      "contrast", "status"])
    cl_file, residual = _gather_centreline(out, done_chunks, footage.calibration)
    if blades:
        vanes, events = _vane_tables(poses, _read_stations(cl_file, residual),
                                     replace(options, blades=blades), footage.fps_hz,
                                     footage.calibration)
    else:
        vanes = pd.DataFrame({c: pd.Series(dtype=float) for c in schema.VANES})
        events = pd.DataFrame({c: pd.Series(dtype=float) for c in schema.EVENTS})
    counts = frames["status"].value_counts().to_dict() if len(frames) else {}
    notes = []
    if options.blades and not vanes_on:
        notes.append("footage says vanes_in_view = false: no vane detection")
    if footage.calibration is None:
        notes.append("no calibration: x_m, y_m, gap_m are NaN")
    if failures:
        status = "partial" if len(failures) < len(specs) else "failed"
        notes.insert(0, f"{len(failures)} chunk(s) failed: {failures[0]}")
    else:
        status = "ok"
    cl_table = None
    if tmp is not None:  # nowhere to keep the file: hold the table
        cl_table, cl_file = read_table(cl_file), None
        shutil.rmtree(tmp, ignore_errors=True)
    return TrackResult(
        vanes=vanes, frames=frames.sort_values("frame").reset_index(drop=True),
        events=events, status=status, message="; ".join(notes), polarity=polarity,
        sigma_px=options.sigma, n_frames=n, n_ok=int(counts.get("ok", 0)),
        n_no_filament=int(counts.get("no_filament", 0)), n_dropped=int(counts.get("dropped", 0)),
        n_corrupt=int(counts.get("corrupt", 0)), n_chunks=len(specs), n_chunks_resumed=resumed,
        decode_s=dec, detect_s=det, vanes_s=van, wall_s=time.perf_counter() - wall0,
        counters={"vanes_detected": bool(blades), "n_events": int(len(events))},
        centreline_file=cl_file, centreline_table=cl_table)


_CL_COLS = ("frame", "t_s", "point", "s_px", "x_px", "y_px", "width_px", "strength",
            "residual_px")


def _gather_centreline(out: Path, chunks: list[int], calibration
                       ) -> tuple[Path, dict[int, float]]:
    """Stream the chunks' centrelines into ``<out>/.track-chunks/centreline.parquet``.

    One chunk at a time (``pyarrow.parquet.ParquetWriter``, written under a
    temporary name and renamed when complete), in chunk order, so rows are
    sorted by frame and point; metres are added per chunk. Memory: one chunk.

    Returns
    -------
    path : Path
    residual : dict
        Frame -> robust sd of the point residuals across the curve, px (not
        an output column; the gap error uses it).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    dest = out / CHUNK_DIR / "centreline.parquet"
    writer = None
    residual: dict[int, float] = {}
    with atomic_path(dest) as tmp:
        for index in chunks:
            cl = read_table(_chunk_files(out, index)["centreline"])
            first = cl.drop_duplicates("frame")
            residual.update(zip(first["frame"].tolist(), first["residual_px"].tolist()))
            xm, ym = _to_metres(calibration, cl["x_px"].to_numpy(float), cl["y_px"].to_numpy(float))
            table = pa.Table.from_pandas(cl.assign(x_m=xm, y_m=ym)[list(schema.CENTRELINE)],
                                         preserve_index=False)
            if writer is None:
                writer = pq.ParquetWriter(tmp, table.schema)
            writer.write_table(table)
        if writer is None:  # no chunk: an empty table of the schema
            empty = pd.DataFrame({c: np.empty(0) for c in schema.CENTRELINE}).astype(
                {"frame": "int64", "point": "int64"})
            empty.to_parquet(tmp, index=False)
        else:
            writer.close()
    return dest, residual


def _read_stations(path: Path, residual: dict[int, float]) -> dict[str, np.ndarray]:
    """The stations of the gathered centreline for the gap stage, as arrays.

    ``frame, s_px, x_px, y_px`` from `path` and ``residual_px`` per row from
    `residual` (frame -> px).
    """
    import pyarrow.parquet as pq

    pf = pq.ParquetFile(path)  # one column at a time: peak = the arrays + one column
    out = {c: pf.read(columns=[c]).column(c).to_numpy() for c in ("frame", "s_px", "x_px", "y_px")}
    if out["frame"].size and np.any(np.diff(out["frame"]) < 0):  # gathered in chunk order
        raise RuntimeError(f"{path}: centreline rows are not sorted by frame")
    frames, first = np.unique(out["frame"], return_index=True)
    sd = np.array([residual[f] for f in frames.tolist()])
    out["residual_px"] = np.repeat(sd, np.diff(np.append(first, out["frame"].size)))
    return out


def _safe_chunk(spec: _ChunkSpec) -> dict:
    """Run one chunk; a failure is reported, not raised (the run keeps the rest)."""
    try:
        return _run_chunk(spec)
    except UserError as err:
        return {"error": f"chunk {spec.index} (frames {spec.start}-{spec.stop - 1}): {err}"}
    except Exception as err:  # noqa: BLE001 - a bad chunk must not lose the others
        return {"error": f"chunk {spec.index} (frames {spec.start}-{spec.stop - 1}): "
                         f"{type(err).__name__}: {err}"}


def discard_chunks(out_dir: str | os.PathLike) -> None:
    """Forget the persisted chunks of an earlier run in `out_dir` (start over)."""
    shutil.rmtree(Path(out_dir) / CHUNK_DIR, ignore_errors=True)


def write_track(result: TrackResult, out_dir: str | os.PathLike, *, footage: FrameSequence,
                options: TrackOptions, fmt: str = "parquet", qa_frames: int = 8) -> list[Path]:
    """Write the tables, ``summary.json`` and QA pictures of a run, atomically.

    Files: ``centreline``, ``vanes``, ``frames``, ``events`` (Parquet or CSV),
    ``summary.json`` (counts, status, timings, options, footage metadata,
    conventions) and ``qa/`` (see :mod:`tracking._qa`). When the run is
    ``ok`` the persisted chunks are removed; otherwise they stay so that a
    rerun only redoes the failed chunks. The centreline, streamed to a file
    by :func:`track`, is copied (Parquet) without loading it; afterwards
    ``result.centreline`` reads the copy.

    Returns
    -------
    list of Path
    """
    from ._qa import qa_frames as qa_pick
    from ._qa import write_qa

    out = Path(out_dir)
    if fmt == "parquet" and result.centreline_file is not None:
        written = [out / "centreline.parquet"]
        if Path(result.centreline_file) != written[0]:
            with atomic_path(written[0]) as tmp:  # streamed file: copied, never loaded
                shutil.copyfile(result.centreline_file, tmp)
            # the chunk folder (and the gathered file in it) may go below: the
            # result reads its centreline from the written copy from now on
            object.__setattr__(result, "centreline_file", written[0])
    else:
        written = [write_table(result.centreline, out / "centreline", fmt=fmt)]
    written += [write_table(getattr(result, name), out / name, fmt=fmt)
                for name in ("vanes", "frames", "events")]
    if qa_frames > 0:
        picks = qa_pick(result.frames, result.events, n_samples=qa_frames)
        written += write_qa(footage, out, centreline=result.centreline_of(picks), vanes=result.vanes,
                            frames=result.frames, events=result.events,
                            blades=options.blades if result.counters.get("vanes_detected") else (),
                            n_samples=qa_frames)
    summary = {
        "status": result.status, "message": result.message,
        "fingerprint": options.fingerprint(footage),
        "n_frames": result.n_frames, "n_ok": result.n_ok, "n_no_filament": result.n_no_filament,
        "n_dropped": result.n_dropped, "n_corrupt": result.n_corrupt,
        "n_events": int(len(result.events)), "n_chunks": result.n_chunks,
        "n_chunks_resumed": result.n_chunks_resumed, "polarity": result.polarity,
        "sigma_px": result.sigma_px, "vanes_detected": result.counters.get("vanes_detected"),
        "timing_s": {"decode": result.decode_s, "detect": result.detect_s,
                     "vanes": result.vanes_s, "wall": result.wall_s},
        "conventions": {
            "coordinates": "x_px right, y_px down, pixel (0, 0) centre at (0, 0)",
            "t_s": "mid-exposure time relative to the trigger",
            "gap_px": "signed distance blade outline -> nearest filament station minus "
                      "filament_width_px/2; > 0 apart, <= 0 contact",
            "event_kinds": ["contact_start", "contact_end"],
            "n_points": "stations of the smoothed centreline in the frame",
        },
        "options": asdict(options),
        "footage": footage.describe(),
    }
    written.append(write_json(summary, out / "summary.json"))
    if result.status == "ok":
        discard_chunks(out)
    return written
