"""Open footage as a lazy, streaming :class:`FrameSequence`.

>>> seq = open_footage("shot_0042/")                      # doctest: +SKIP
>>> for frame in seq:                                     # doctest: +SKIP
...     if frame.status == "ok":
...         process(frame.index, frame.t_s, frame.image)

Iterating decodes one frame at a time and keeps nothing: memory is bounded by
one frame whatever the length of the recording. ``seq[i]`` decodes frame
``i`` (not for sequential video containers).

Metadata sources, in priority order: the sidecar ``footage.toml``, the
format's own header (HXLink ``_bmp.txt``, ImageJ TIFF ``finterval``), then
defaults. Without any frame rate we assume 4000 Hz and warn. When sidecar and
header disagree, the sidecar wins with a warning.

Sidecar ``footage.toml`` (all keys optional; unknown keys are errors)
--------------------------------------------------------------------
``fps_hz``            recording frame rate [Hz]
``exposure_s``        exposure (shutter) time [s]
``t0_s``              time of frame 0 relative to the trigger [s]
``timestamps``        table (CSV/Parquet, relative to the sidecar) with columns
                      ``frame, t_s``: one time per frame slot, for cameras whose
                      frame spacing is not uniform (NAC "Exposure" time mode
                      with auto-exposure); excludes ``t0_s``
``timestamp``         ``"mid-exposure"`` (default; NAC "Exposure" mode) or
                      ``"exposure-start"``; ``t_s`` is always reported at
                      mid-exposure, shifted by ``exposure_s / 2`` for the latter
``bit_depth``         effective bits of the sensor data (e.g. 12 in uint16)
``bit_side``          ``"lower"`` (default: values 0..2^bits-1) or ``"higher"``
                      (data MSB-aligned in the container, as some cameras
                      export; frames are shifted down to 0..2^bits-1 on read)
``pixel_size_m``      object-side size of one pixel [m] (a scale calibration)
``calibration``       path of a calibration TOML/JSON (relative to the sidecar);
                      excludes ``pixel_size_m``
``roi_px``            ``[x0, y0, width, height]`` region the tracker should
                      use [px]; images are *not* cropped, coordinates stay
                      full-frame
``polarity``          ``"bright"``, ``"dark"`` or ``"auto"`` filament
``vanes_in_view``     whether vane blades are visible (bool)
``camera``, ``notes`` free text, kept for provenance

Sidecar discovery: ``<folder>/footage.toml`` for a folder, else
``<file stem>.footage.toml`` or ``footage.toml`` beside a file.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from filwind import UserError
from filwind._schema import Field, load_toml, one_of, parse_section, positive

from ._readers import MAX_PIXELS, READERS, FrameReader, detect_reader

__all__ = ["Frame", "FrameSequence", "open_footage", "SIDECAR_FIELDS", "DEFAULT_FPS_HZ",
           "read_sidecar", "sidecar_path"]

DEFAULT_FPS_HZ = 4000.0
POLARITIES = ("bright", "dark", "auto")
TIMESTAMPS = ("mid-exposure", "exposure-start")


def _roi(x: Any) -> str | None:
    if (not isinstance(x, list) or len(x) != 4
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in x)):
        return "must be a list of 4 integers [x0, y0, width, height]"
    if x[0] < 0 or x[1] < 0 or x[2] <= 0 or x[3] <= 0:
        return "needs x0, y0 >= 0 and width, height > 0"
    return None


def _bits(x: int) -> str | None:
    return None if 1 <= x <= 16 else "must be between 1 and 16"


SIDECAR_FIELDS = (
    Field("fps_hz", float, None, positive, "recording frame rate [Hz]"),
    Field("exposure_s", float, None, positive, "exposure time [s]"),
    Field("t0_s", float, None, None, "time of frame 0 relative to the trigger [s]"),
    Field("timestamps", str, None, None, "per-frame time table (frame, t_s), relative to the sidecar"),
    Field("timestamp", str, "mid-exposure", one_of(*TIMESTAMPS), "what the frame time stamps"),
    Field("bit_depth", int, None, _bits, "effective bits per pixel"),
    Field("bit_side", str, "lower", one_of("lower", "higher"), "where the bits sit in the container"),
    Field("pixel_size_m", float, None, positive, "object-side pixel size [m]"),
    Field("calibration", str, None, None, "calibration file, relative to the sidecar"),
    Field("roi_px", list, None, _roi, "[x0, y0, width, height] for the tracker [px]"),
    Field("polarity", str, "auto", one_of(*POLARITIES), "filament brighter or darker"),
    Field("vanes_in_view", bool, True, None, "vane blades visible"),
    Field("camera", str, "", None, "camera model, free text"),
    Field("notes", str, "", None, "free text"),
)


@dataclass(frozen=True)
class Frame:
    """One frame slot of a sequence.

    Attributes
    ----------
    index : int
        0-based frame number in recording order (dropped frames keep theirs).
    t_s : float
        Mid-exposure time relative to the trigger (or to frame 0) [s].
    image : ndarray of shape (height, width) or None
        ``uint8`` or ``uint16`` pixel data; None unless ``status == "ok"``.
    status : {"ok", "corrupt", "dropped"}
    reason : str
        Empty for good frames, else why the frame has no image.
    source : str
        File (and page) the frame came from.
    """

    index: int
    t_s: float
    image: np.ndarray | None
    status: str
    reason: str = ""
    source: str = ""


def sidecar_path(path: Path) -> Path | None:
    """The sidecar that belongs to footage `path`, if one exists."""
    candidates = ([path / "footage.toml"] if path.is_dir()
                  else [path.with_name(f"{path.stem}.footage.toml"), path.with_name("footage.toml")])
    return next((c for c in candidates if c.is_file()), None)


def read_sidecar(path: str | Path) -> dict[str, Any]:
    """Validate a ``footage.toml``; return all keys with defaults filled."""
    path = Path(path)
    data = parse_section(load_toml(path), SIDECAR_FIELDS, where="", file=path)
    if data["calibration"] is not None and data["pixel_size_m"] is not None:
        raise UserError("give either pixel_size_m or calibration, not both", file=path,
                        field="calibration")
    return data


@dataclass(frozen=True)
class _Meta:
    fps_hz: float
    t0_s: float
    exposure_s: float | None
    bit_depth: int
    shift: int
    roi: tuple[int, int, int, int] | None
    polarity: str
    vanes_in_view: bool
    calibration: Any
    sidecar: Path | None
    camera: str = ""
    notes: str = ""
    times_s: np.ndarray | None = None


class FrameSequence:
    """Lazy, streaming view of one recording; build it with :func:`open_footage`.

    Attributes
    ----------
    path : Path
        Footage folder or file.
    format : str
        Reader registry name (``"folder"``, ``"tiff-stack"``, ``"video"``, ``"hxlink"``).
    fps_hz : float
        Recording frame rate [Hz].
    t0_s : float
        Mid-exposure time of frame 0 relative to the trigger [s].
    shape : tuple of int
        ``(height, width)`` [px].
    dtype : numpy.dtype
        ``uint8`` or ``uint16``.
    bit_depth : int
        Effective bits (sidecar ``bit_depth``, else 8 or 16 from the dtype).
    exposure_s : float or None
        Exposure time [s].
    roi : tuple (x0, y0, width, height) or None
        Region for the tracker [px], clipped to the image.
    polarity : {"bright", "dark", "auto"}
    vanes_in_view : bool
    calibration : calibration object or None
        From the sidecar (``pixel_size_m`` gives a scale calibration,
        ``calibration`` a loaded file); see :mod:`tracking.calibration`.
    skipped : tuple of (name, reason)
        Files in the footage folder that are not frames.
    header : dict
        Format header values (provenance).
    camera, notes : str
        Free text from the sidecar.

    Notes
    -----
    ``len(seq)`` counts frame slots including dropped ones; ``seq.times_s``
    is ``t0_s + index / fps_hz`` for every slot (uniform frame clock), or the
    sidecar's ``timestamps`` table when given (``fps_hz`` is then its median
    rate unless stated).
    """

    def __init__(self, reader: FrameReader, meta: _Meta) -> None:
        self._reader = reader
        self._meta = meta
        self.path = reader.path
        self.format = reader.name
        self.shape = reader.shape
        self.dtype = reader.dtype
        self.skipped = reader.skipped
        self.header = dict(reader.header)
        self.fps_hz = meta.fps_hz
        self.t0_s = meta.t0_s
        self.exposure_s = meta.exposure_s
        self.bit_depth = meta.bit_depth
        self.roi = meta.roi
        self.polarity = meta.polarity
        self.vanes_in_view = meta.vanes_in_view
        self.calibration = meta.calibration
        self.sidecar = meta.sidecar
        self.camera = meta.camera
        self.notes = meta.notes

    def __len__(self) -> int:
        return self._reader.n_frames

    @property
    def times_s(self) -> np.ndarray:
        """Mid-exposure time of every frame slot, shape (n,) [s]."""
        if self._meta.times_s is not None:
            return self._meta.times_s.copy()
        return self.t0_s + np.arange(len(self)) / self.fps_hz

    @property
    def random_access(self) -> bool:
        """Whether ``seq[i]`` works (False for sequential video containers)."""
        return self._reader.random_access

    def _frame(self, index: int, image, reason: str | None, source: str) -> Frame:
        times = self._meta.times_s
        t = float(times[index]) if times is not None else self.t0_s + index / self.fps_hz
        if reason is None:
            if self._meta.shift:
                image = image >> self._meta.shift
            return Frame(index, t, image, "ok", "", source)
        status, _, why = reason.partition(": ")
        return Frame(index, t, None, status, why, source)

    def __iter__(self) -> Iterator[Frame]:
        return self.iter_frames()

    def iter_frames(self, *, start: int = 0, stop: int | None = None, step: int = 1
                    ) -> Iterator[Frame]:
        """Yield frames ``start, start+step, ... < stop`` one at a time.

        Parameters
        ----------
        start, stop : int
            Frame index range (``stop`` exclusive, None = to the end).
        step : int
            Stride (>= 1); random-access footage decodes only those frames,
            a video decodes every frame and drops the others.
        """
        if step < 1:
            raise UserError("must be >= 1", field="step", value=step)
        if step > 1 and self.random_access:  # decode only the frames asked for
            end = len(self) if stop is None else min(stop, len(self))
            for index in range(max(start, 0), end, step):
                yield self._frame(index, *self._reader.read_one(index))
            return
        for index, image, reason, source in self._reader.iter_raw(start, stop):
            if (index - start) % step == 0:
                yield self._frame(index, image, reason, source)

    def __getitem__(self, index: int) -> Frame:
        if not isinstance(index, (int, np.integer)):
            raise TypeError("FrameSequence indices must be integers; use iter_frames for ranges")
        index = int(index) + (len(self) if index < 0 else 0)
        return self._frame(index, *self._reader.read_one(index))

    def close(self) -> None:
        """Release the reader's file handles."""
        self._reader.close()

    def __enter__(self) -> "FrameSequence":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def describe(self) -> dict[str, Any]:
        """Metadata as a JSON-ready dict (for summaries and provenance)."""
        cal = self.calibration
        return {"path": str(self.path), "format": self.format, "n_frames": len(self),
                "fps_hz": self.fps_hz, "t0_s": self.t0_s, "exposure_s": self.exposure_s,
                "width_px": self.shape[1], "height_px": self.shape[0], "dtype": str(self.dtype),
                "bit_depth": self.bit_depth, "roi_px": list(self.roi) if self.roi else None,
                "polarity": self.polarity, "vanes_in_view": self.vanes_in_view,
                "calibration": None if cal is None else cal.to_dict(),
                "sidecar": None if self.sidecar is None else str(self.sidecar),
                "camera": self.camera, "notes": self.notes,
                "skipped": [list(s) for s in self.skipped], "header": self.header}

    def __repr__(self) -> str:
        return (f"FrameSequence({str(self.path)!r}, format={self.format!r}, n={len(self)}, "
                f"shape={self.shape}, dtype={self.dtype}, fps_hz={self.fps_hz:g})")


def _merge(name: str, side: Any, head: Any, *, sidecar: Path | None) -> Any:
    if side is not None and head is not None and not math.isclose(side, head, rel_tol=1e-6,
                                                                   abs_tol=1e-12):
        warnings.warn(f"{sidecar}: {name} = {side!r} overrides {head!r} from the footage header",
                      UserWarning, stacklevel=4)
    return side if side is not None else head


def open_footage(path: str | Path, *, sidecar: str | Path | None = None,
                 reader: str | None = None, fps_hz: float | None = None,
                 max_pixels: int = MAX_PIXELS) -> FrameSequence:
    """Open a recording for streaming.

    Parameters
    ----------
    path : path-like
        A folder of images (also an HXLink BMP export), a multi-page TIFF or a
        video file.
    sidecar : path-like, optional
        A ``footage.toml``; by default the one beside the footage is used when
        it exists (see the module docstring).
    reader : str, optional
        Force a reader from :data:`tracking.READERS`; detected by default.
    fps_hz : float, optional
        Frame rate [Hz] overriding sidecar and header (e.g. from the command
        line).
    max_pixels : int
        Refuse frames with more pixels than this (default 64 Mpx).

    Returns
    -------
    FrameSequence

    Raises
    ------
    UserError
        Missing footage, no images, mixed frame sizes or bit depths (naming
        the first offending file), a frame above `max_pixels`, a bad sidecar.

    Warns
    -----
    UserWarning
        No frame rate anywhere (4000 Hz assumed), or sidecar and header
        disagree (the sidecar wins).
    """
    path = Path(path)
    name = reader or detect_reader(path)
    if name not in READERS:
        raise UserError(f"unknown reader; choose from {sorted(READERS)}", field="reader", value=name)
    if fps_hz is not None and not (isinstance(fps_hz, (int, float)) and fps_hz > 0):
        raise UserError("must be positive", field="fps_hz", value=fps_hz)
    rdr = READERS[name](path, max_pixels=max_pixels)
    try:
        side_path = Path(sidecar) if sidecar is not None else sidecar_path(path)
        side = read_sidecar(side_path) if side_path is not None else \
            parse_section({}, SIDECAR_FIELDS, where="")
        meta = _metadata(rdr, side, side_path, fps_override=fps_hz)
    except BaseException:
        rdr.close()
        raise
    return FrameSequence(rdr, meta)


def _read_timestamps(side: dict, side_path: Path, n_frames: int) -> np.ndarray:
    """The per-slot times of a ``timestamps`` table, checked: one per slot, increasing."""
    from filwind._io import read_table

    if side["t0_s"] is not None:
        raise UserError("give either t0_s or timestamps, not both", file=side_path,
                        field="timestamps")
    path = Path(side_path).parent / side["timestamps"]
    table = read_table(path, columns=("frame", "t_s")).sort_values("frame")
    frames = table["frame"].to_numpy()
    if len(frames) != n_frames or not np.array_equal(frames, np.arange(n_frames)):
        raise UserError(f"needs one row for each of the {n_frames} frame slots 0..{n_frames - 1}",
                        file=path, field="frame", value=len(frames))
    times = table["t_s"].to_numpy(dtype=float)
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise UserError("times must be finite and strictly increasing", file=path, field="t_s")
    return times


def _metadata(rdr: FrameReader, side: dict, side_path: Path | None, *,
              fps_override: float | None) -> _Meta:
    times = None
    if side["timestamps"] is not None:
        times = _read_timestamps(side, side_path, rdr.n_frames)
        if side["fps_hz"] is None and fps_override is None and len(times) > 1:
            side = {**side, "fps_hz": float(1.0 / np.median(np.diff(times)))}
    fps = fps_override if fps_override is not None else \
        _merge("fps_hz", side["fps_hz"], rdr.fps_hz, sidecar=side_path)
    if fps is None:
        extra = ""
        if "container_fps" in rdr.header:
            extra = (f" (the container says {rdr.header['container_fps']:g} fps, usually a "
                     "playback rate)")
        warnings.warn(f"{rdr.path}: no frame rate in a sidecar or header{extra}; assuming "
                      f"{DEFAULT_FPS_HZ:g} Hz", UserWarning, stacklevel=3)
        fps = DEFAULT_FPS_HZ
    exposure = _merge("exposure_s", side["exposure_s"], rdr.exposure_s, sidecar=side_path)
    t0 = _merge("t0_s", side["t0_s"], rdr.t0_s, sidecar=side_path)
    t0 = 0.0 if t0 is None else float(t0)
    if times is not None:
        t0 = float(times[0])
    if side["timestamp"] == "exposure-start":
        if exposure is None:
            raise UserError("timestamp = 'exposure-start' needs exposure_s", file=side_path,
                            field="timestamp")
        t0 += 0.5 * exposure
        if times is not None:
            times = times + 0.5 * exposure
    container_bits = 8 * rdr.dtype.itemsize
    bits = side["bit_depth"] or container_bits
    if bits > container_bits:
        raise UserError(f"bit_depth exceeds the {container_bits}-bit frames", file=side_path,
                        field="bit_depth", value=bits)
    roi = None
    if side["roi_px"] is not None:
        x0, y0, w, h = side["roi_px"]
        height, width = rdr.shape
        if x0 >= width or y0 >= height:
            raise UserError(f"roi_px starts outside the {width} x {height} px image",
                            file=side_path, field="roi_px", value=side["roi_px"])
        roi = (x0, y0, min(w, width - x0), min(h, height - y0))
    calibration = None
    if side["pixel_size_m"] is not None:
        from .calibration import ScaleCalibration

        calibration = ScaleCalibration(pixel_size_m=side["pixel_size_m"])
    elif side["calibration"] is not None:
        from .calibration import load_calibration

        calibration = load_calibration(Path(side_path).parent / side["calibration"])
    shift = container_bits - bits if side["bit_side"] == "higher" else 0
    return _Meta(fps_hz=float(fps), t0_s=t0, exposure_s=exposure, bit_depth=int(bits),
                 shift=shift, roi=roi,
                 polarity=side["polarity"], vanes_in_view=side["vanes_in_view"],
                 calibration=calibration, sidecar=side_path, camera=side["camera"],
                 notes=side["notes"], times_s=times)
