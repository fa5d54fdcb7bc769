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
``tracking._tracker.REFRESH_FRAMES``-th frame search the whole frame (or the sidecar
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
import gc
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
import pyarrow as pa
import pyarrow.feather as feather
import pyarrow.parquet as pq

from filwind import UserError
from filwind._io import atomic_path, read_table, write_json, write_table

from . import schema
from ._footage import FrameSequence, open_footage
from ._gap_kernels import _load_gaps
from ._gapstage import _angle_tasks, _blade_gaps, _fit_blade, _vane_tables
from ._link import LinkOptions
from ._ridge import DETECTORS, POLARITIES, choose_polarity, edge_bias, sigma_for_width
from ._tracker import _FrameTracker
from ._vanes import Blade

__all__ = ["TrackOptions", "TrackResult", "track", "write_track", "discard_chunks"]

CHUNK_DIR = ".track-chunks"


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
    counters : dict
        ``vanes_detected``, ``n_events``; the main process's serial wall
        time before the chunks start (polarity, edge model, kernel warm-up:
        ``start_s``) and after the last one is done (the rest of the gather,
        the gap stage: ``tail_s``), s.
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
    """The files of chunk `index`: its tables (Arrow IPC, uncompressed) and its done marker."""
    base = out / CHUNK_DIR
    return {k: base / f"{k}_{index:06d}.arrow" for k in ("centreline", "frames", "poses")} | {
        "done": base / f"done_{index:06d}.json"}


#: version of the chunk files (part of the fingerprint: chunks of other versions are discarded)
CHUNK_FORMAT = "arrow-1"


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
    lines: list = []  # per frame with a centreline: its stations (the rest of it is let go)
    fr_rows: list[tuple] = []
    po_rows: list[tuple] = []
    t_dec = t_det = 0.0
    tic = time.perf_counter()
    for fr in seq.iter_frames(start=spec.start, stop=spec.stop):
        t_dec += time.perf_counter() - tic
        if fr.status != "ok":
            fr_rows.append((fr.index, fr.t_s, fr.status, 0, fr.reason, math.nan))
            tracker.prev = None
            tic = time.perf_counter()
            continue
        t0 = time.perf_counter()
        poses, line = tracker.step(fr.image, fr.t_s)
        t_det += time.perf_counter() - t0
        for blade, pose in poses:
            if pose.status != "not_visible":  # the gap stage reads the visible poses only
                po_rows.append((fr.index, fr.t_s, blade.vane, pose.theta_rad,
                                pose.theta_err_rad, pose.contrast, pose.status))
        if line is None:
            fr_rows.append((fr.index, fr.t_s, "no_filament", 0, "no chain of enough line points",
                            math.nan))
        else:
            fr_rows.append((fr.index, fr.t_s, "ok", line.s.size, "", line.residual_sd))
            lines.append((line.s, line.x, line.y, line.width, line.strength))
        tic = time.perf_counter()
    calibration = seq.calibration
    if shared is None:
        seq.close()
    files = _chunk_files(Path(spec.out), spec.index)
    _write_chunk_table(_centreline_table(fr_rows, lines, calibration), files["centreline"])
    _write_chunk_table(_rows_table(fr_rows, _FRAME_COLS), files["frames"])
    _write_chunk_table(_rows_table(po_rows, _POSE_COLS), files["poses"])
    stats = {"index": spec.index, "start": spec.start, "stop": spec.stop, "decode_s": t_dec,
             "detect_s": t_det - tracker.vane_s, "vanes_s": tracker.vane_s}
    write_json(stats, files["done"])  # written last: the chunk counts as done
    return stats


#: columns of a chunk's frames table (``residual_px``: robust sd of the centreline's point
#: residuals across the curve, NaN without one; the gap error uses it, not an output) and
#: of its poses table
_FRAME_COLS = (("frame", pa.int64()), ("t_s", pa.float64()), ("status", pa.string()),
               ("n_points", pa.int64()), ("reason", pa.string()), ("residual_px", pa.float64()))
_POSE_COLS = (("frame", pa.int64()), ("t_s", pa.float64()), ("vane", pa.int64()),
              ("theta_rad", pa.float64()), ("theta_err_rad", pa.float64()),
              ("contrast", pa.float64()), ("status", pa.string()))


def _rows_table(rows: list[tuple], columns: tuple) -> pa.Table:
    """A table of `rows` (tuples in the order of `columns`, ``(name, arrow type)`` pairs)."""
    cols = list(zip(*rows)) if rows else [()] * len(columns)
    return pa.table({name: pa.array(list(v), type=typ) for (name, typ), v in zip(columns, cols)})


def _centreline_table(fr_rows: list[tuple], lines: list, calibration) -> pa.Table:
    """A chunk's centreline rows in the :data:`tracking.schema.CENTRELINE` columns.

    `fr_rows` are the chunk's frame rows (:data:`_FRAME_COLS` order), `lines`
    the stations ``s, x, y, width, strength`` of its ``ok`` frames' smoothed
    lines, in order; metres from `calibration` (NaN without one).
    """
    ok = [r for r in fr_rows if r[2] == "ok"]
    n = np.array([r[3] for r in ok], dtype=np.int64)
    # one new array each, not a copy as well
    s, x, y, width, strength = ([np.concatenate(c, dtype=float) for c in zip(*lines)] if lines
                                else [np.zeros(0)] * 5)
    xm, ym = _to_metres(calibration, x, y)
    starts = np.repeat(np.cumsum(n) - n, n)
    cols = {"frame": np.repeat(np.array([r[0] for r in ok], dtype=np.int64), n),
            "t_s": np.repeat(np.array([r[1] for r in ok], dtype=float), n),
            "point": np.arange(int(n.sum()), dtype=np.int64) - starts,
            "s_px": s, "x_px": x, "y_px": y, "x_m": xm, "y_m": ym,
            "width_px": width, "strength": strength}
    return pa.table({c: cols[c] for c in schema.CENTRELINE})


def _write_chunk_table(table: pa.Table, path: Path) -> None:
    """Write a chunk table atomically (Arrow IPC file, uncompressed: memory-mapped on reading)."""
    with atomic_path(path) as tmp:
        feather.write_feather(table, tmp, compression="uncompressed")


# -- global stage -----------------------------------------------------------------------

def _to_metres(calibration, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reference-plane coordinates, m (``Calibration.pixels_to_plane``); NaN without one."""
    if calibration is None or len(x) == 0:
        return np.full(len(x), np.nan), np.full(len(y), np.nan)
    uv = calibration.pixels_to_plane(np.column_stack([x, y]).astype(float))
    return uv[:, 0], uv[:, 1]


def _decide_polarity(footage: FrameSequence, options: TrackOptions) -> str:
    pol = options.polarity or footage.polarity or "auto"
    if pol != "auto":
        return pol
    for fr in footage.iter_frames(stop=min(len(footage), 50)):
        if fr.status == "ok":
            return choose_polarity(fr.image, sigma=options.sigma, width_px=options.filament_width_px)
    return "bright"


#: frames a throw-away tracker follows before the workers fork (:func:`_warm_up`)
WARM_UP_FRAMES = 3


def _warm_up(footage: FrameSequence, spec: _ChunkSpec) -> None:
    """Compile the per-frame kernels once, before forking, by tracking the first frames.

    The numba kernels compile lazily (or load from numba's disk cache) on
    their first call in a process; forked workers inherit what the parent
    has compiled, so without this every worker compiles them itself (tens
    of seconds of CPU each with a cold cache). The tracker is thrown away.
    """
    tracker = _FrameTracker(spec.options, polarity=spec.polarity, shape=footage.shape,
                            roi=footage.roi, blades=spec.blades)
    for fr in footage.iter_frames(stop=min(len(footage), WARM_UP_FRAMES)):
        if fr.status == "ok":
            tracker.step(fr.image, fr.t_s)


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
    with _single_threaded_cv2(), _collector_paused() as settle:
        return _track(footage, options, out_dir, progress, wall0, settle)


@contextlib.contextmanager
def _collector_paused():
    """The cyclic garbage collector off until the start is over, then on for a frozen heap.

    Yields ``settle()``, called once the start (polarity, kernel loading) is
    done and before any fork: it freezes every object alive then
    (``gc.freeze``) and turns the collector back on. The start allocates
    the compiled kernels' many long-lived objects; with the collector on,
    full collections there traverse the whole heap (~0.1 s of a 0.3 s start
    seen), and later ones, in each forked worker and in the gather, walk the
    ~2 million inherited objects again (~0.11 s per worker seen) although
    none of them is garbage. Frozen objects are skipped (and, in a forked
    worker, not touched, so their pages stay shared). On exit the heap is
    unfrozen (unless the caller had frozen objects itself) and the
    collector's previous state restored: objects that died meanwhile are
    collected as usual afterwards. No result depends on when collections
    run.
    """
    enabled, frozen = gc.isenabled(), gc.get_freeze_count()
    gc.disable()

    def settle() -> None:
        gc.freeze()
        if enabled:
            gc.enable()

    try:
        yield settle
    finally:
        if not frozen:
            gc.unfreeze()
        (gc.enable if enabled else gc.disable)()


@contextlib.contextmanager
def _single_threaded_cv2():
    """OpenCV without its thread pool for the duration (the previous thread count restored).

    :func:`track` runs OpenCV functions (polarity, kernel warm-up) and then
    forks workers; a child forked while OpenCV's pool threads exist inherits
    their locks and condition variables without the threads, and its
    ``cv2.setNumThreads(1)`` can then wait forever (seen: a worker blocked in
    ``pthread_cond_destroy``). Setting one thread first stops the pool
    threads cleanly in the parent.
    """
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(threads)


def _track(footage: FrameSequence, options: TrackOptions, out_dir, progress, wall0: float,
           settle: Callable[[], None]) -> TrackResult:
    """:func:`track` with OpenCV single-threaded (see :func:`_single_threaded_cv2`) and the
    collector paused until `settle` (:func:`_collector_paused`)."""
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
    fp = options.fingerprint(footage) + polarity + CHUNK_FORMAT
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
            pool = None
            if options.workers > 1 and len(todo) > 1:
                _warm_up(footage, specs[0])
                settle()
                pool = stack.enter_context(
                    mp.get_context("fork").Pool(min(options.workers, len(todo))))
            else:
                settle()
            results = pool.imap_unordered(_safe_chunk, todo) if pool else map(_safe_chunk, todo)
            # the centreline file is written while the chunks run, in chunk order
            with atomic_path(chunk_root / "centreline.parquet") as cl_tmp:
                gather = _Gather(out, specs, footage.calibration, cl_tmp)
                gather.advance()  # the resumed chunks at the start
                start_s = time.perf_counter() - wall0
                for res in results:
                    done += 1
                    if "error" in res:
                        failures.append(res["error"])
                    gather.advance(res["index"])
                    if blades and len(specs) - done < options.workers:
                        _load_gaps()  # a worker is idle from now on: the tail's kernel, on its core
                    if progress:
                        progress(done, len(specs))
                tail0 = time.perf_counter()
                # pass 1 of the gap stage runs in the idle pool while the gather finishes
                gap_stage = _GapStage(gather.poses(), replace(options, blades=blades), footage,
                                      pool)
                frames, (dec, det, van), stations = gather.finish()
            vanes, events = gap_stage.tables(stations)
    finally:
        _SHARED_FOOTAGE.pop(key, None)
    cl_file = chunk_root / "centreline.parquet"
    del stations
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
        counters={"vanes_detected": bool(blades), "n_events": int(len(events)),
                  "start_s": start_s, "tail_s": time.perf_counter() - tail0},
        centreline_file=cl_file, centreline_table=cl_table)


class _GapStage:
    """The vanes and events tables of the gathered chunks (empty without ``options.blades``).

    Started with every visible blade pose of the run (:meth:`_Gather.poses`): the
    workers of `pool` (None: no pool), idle after the chunks, fit the blades'
    angles (pass 1, :func:`tracking._gapstage._fit_blade`) while the caller
    finishes the gather (the main process has nothing else to do then). Each
    worker gets its share of the blades in one message: the pool's threads
    that send tasks and receive results wait for the interpreter lock, which
    the main process's work holds for up to its switch interval (5 ms) at a
    time. :meth:`tables` loads the gap kernel unless the chunk loop has (on
    the core of the first worker left without a chunk). The pool is
    closed before pass 3, which runs on one core: its workers exit (freeing
    their memory takes CPU) beside it, not during the threaded pass 2 nor at
    the pool's exit, which waits for them.
    """

    def __init__(self, poses: pa.Table, options: TrackOptions, footage: FrameSequence,
                 pool) -> None:
        self._options, self._calibration, self._pool = options, footage.calibration, pool
        self._tasks = _angle_tasks(poses, options, footage.fps_hz) if options.blades else []
        self._fits = None
        if pool is not None and self._tasks:
            share = -(-len(self._tasks) // options.workers)
            self._fits = pool.map_async(_fit_blade, self._tasks, chunksize=share)

    def tables(self, stations: dict[str, np.ndarray]) -> tuple[pd.DataFrame, pd.DataFrame]:
        """Passes 2 and 3 on the stations of :meth:`_Gather.finish`: the vanes and events tables."""
        options, pool = self._options, self._pool
        if not options.blades:
            if pool is not None:
                pool.close()
            return (pd.DataFrame({c: pd.Series(dtype=float) for c in schema.VANES}),
                    pd.DataFrame({c: pd.Series(dtype=float) for c in schema.EVENTS}))
        _load_gaps()
        per_blade = self._fits.get() if self._fits else [_fit_blade(t) for t in self._tasks]
        gaps = _blade_gaps(options.blades, per_blade, stations, options)
        if pool is not None:
            pool.close()
        return _vane_tables(per_blade, gaps, stations, options, self._calibration)


#: Parquet dictionary encoding for the centreline columns that repeat by construction (frame
#: number and time per station, station index and arc-length grid, NaN metres without a
#: calibration); the measured positions, widths and strengths are written plain
_DICTIONARY = ("frame", "t_s", "point", "s_px")


class _Gather:
    """Collect the finished chunks in chunk order, while the others still run.

    The chunks' centrelines are streamed, one chunk at a time, into the
    temporary file `dest` (``pyarrow.parquet.ParquetWriter``; the caller
    renames it when complete), in chunk order, so rows are sorted by frame
    and point. Memory: the chunk files are memory-mapped; the station
    columns the gap stage needs are kept.
    """

    def __init__(self, out: Path, specs: list[_ChunkSpec], calibration, dest: Path) -> None:
        self._out, self._specs, self._calibration, self._dest = out, specs, calibration, dest
        self._finished: set[int] = set()
        self._next = 0  # the first chunk not yet gathered
        self._timing = np.zeros(3)
        self._tables: dict[str, list[pa.Table]] = {"frames": [], "poses": []}
        self._columns = np.empty((3, 0))  # s_px, x_px, y_px of the stations gathered so far
        self._n_stations = 0
        self._frames_taken = 0  # frames of the chunks gathered so far
        self._n_frames = sum(s.stop - s.start for s in specs)
        self._writer: pq.ParquetWriter | None = None

    def advance(self, finished: int | None = None) -> None:
        """Note chunk `finished` as done or failed; gather every chunk that is next in order."""
        if finished is not None:
            self._finished.add(finished)
        while self._next < len(self._specs):
            spec = self._specs[self._next]
            files = _chunk_files(self._out, spec.index)
            done = files["done"].exists()
            if not (done or spec.index in self._finished):
                return  # still running
            if done:
                self._take(files)
            self._next += 1

    def _take(self, files: dict[str, Path]) -> None:
        stats = json.loads(files["done"].read_text())
        self._timing += (stats["decode_s"], stats["detect_s"], stats["vanes_s"])
        for k in self._tables:
            self._tables[k].append(feather.read_table(files[k], memory_map=True))
        cl = feather.read_table(files["centreline"], memory_map=True)
        end = self._n_stations + cl.num_rows
        self._frames_taken += stats["stop"] - stats["start"]
        if end > self._columns.shape[1]:  # grown while the other chunks run
            # to the stations expected for the whole run at this rate (and a tenth more), so
            # that a run of like frames copies its columns once, not once per doubling
            expect = math.ceil(1.1 * end * self._n_frames / max(self._frames_taken, 1))
            grown = np.empty((3, max(end, expect, 2 * self._columns.shape[1])))
            grown[:, :self._n_stations] = self._columns[:, :self._n_stations]
            self._columns = grown
        for i, c in enumerate(("s_px", "x_px", "y_px")):
            self._columns[i, self._n_stations:end] = cl.column(c).to_numpy()
        self._n_stations = end
        if self._writer is None:
            dictionary = list(_DICTIONARY) + (["x_m", "y_m"] if self._calibration is None else [])
            self._writer = pq.ParquetWriter(self._dest, cl.schema, use_dictionary=dictionary)
        self._writer.write_table(cl)

    def poses(self) -> pa.Table:
        """The gathered chunks' poses of blades in view (all, once the pool's results are in)."""
        self.advance()
        poses = self._tables["poses"]
        return pa.concat_tables(poses) if poses else _rows_table([], _POSE_COLS)

    def finish(self) -> tuple[pd.DataFrame, tuple[float, float, float], dict]:
        """Close the centreline file; the rest of what was gathered (the poses: :meth:`poses`).

        Returns
        -------
        frames : DataFrame
            All gathered chunks' frame rows (``residual_px`` dropped).
        timings : tuple of float
            Decode, detect and vane seconds summed over the chunks.
        stations : dict
            ``s_px, x_px, y_px`` (n,) of every station, and per frame with
            stations ``frame, first, last`` (its rows ``first:last``) and
            ``residual_px`` (:func:`tracking._gapstage._vane_tables`).
        """
        self.advance()
        if self._writer is None:  # no chunk: an empty table of the schema
            empty = pd.DataFrame({c: np.empty(0) for c in schema.CENTRELINE}).astype(
                {"frame": "int64", "point": "int64"})
            empty.to_parquet(self._dest, index=False)
        else:
            self._writer.close()
        frames = self._tables["frames"]
        frames = pa.concat_tables(frames) if frames else _rows_table([], _FRAME_COLS)
        stations = _stations(frames, self._columns[:, :self._n_stations])
        frames = frames.drop_columns(["residual_px"]).to_pandas()
        return frames, tuple(self._timing), stations


def _stations(frames: pa.Table, columns: np.ndarray) -> dict[str, np.ndarray]:
    """The station columns and per-frame slices of the gathered chunks (see :meth:`_Gather.finish`).

    `columns`: (3, n) ``s_px, x_px, y_px`` of all stations.
    """
    cols = dict(zip(("s_px", "x_px", "y_px"), columns))
    status = frames.column("status").to_numpy(zero_copy_only=False)
    n = frames.column("n_points").to_numpy()
    has = (status == "ok") & (n > 0)
    last = np.cumsum(n[has])
    if (last[-1] if last.size else 0) != cols["s_px"].size:
        raise RuntimeError("chunk centrelines do not match their frame tables")
    return cols | {"frame": frames.column("frame").to_numpy()[has], "first": last - n[has],
                   "last": last, "residual_px": frames.column("residual_px").to_numpy()[has]}


def _safe_chunk(spec: _ChunkSpec) -> dict:
    """Run one chunk; a failure is reported, not raised (the run keeps the rest)."""
    try:
        return _run_chunk(spec)
    except UserError as err:
        return {"index": spec.index,
                "error": f"chunk {spec.index} (frames {spec.start}-{spec.stop - 1}): {err}"}
    except Exception as err:  # noqa: BLE001 - a bad chunk must not lose the others
        return {"index": spec.index, "error": f"chunk {spec.index} (frames {spec.start}-"
                                              f"{spec.stop - 1}): {type(err).__name__}: {err}"}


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
