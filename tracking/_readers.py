"""Frame readers: one small class per footage format, behind :class:`FrameReader`.

Users call :func:`tracking.open_footage`; this module is the format layer it
stands on. Every reader streams: it keeps at most one decoded frame alive, so
memory stays bounded whatever the length of the recording.

Reader contract (rules for a new reader, as in ``scipy.integrate.OdeSolver``)
----------------------------------------------------------------------------
1. The constructor takes the footage path only (``Reader(path)``) and reads
   headers, never pixel data of more than one frame. It raises
   :class:`~filwind.UserError` for footage that cannot be used at all (no
   images, mixed sizes or bit depths, unreadable container), naming the file.
2. It sets :attr:`~FrameReader.n_frames`, :attr:`~FrameReader.shape`
   ``(height, width)``, :attr:`~FrameReader.dtype`, and the metadata the
   format itself carries (``fps_hz``, ``t0_s``, ``exposure_s``; ``None``
   when the format has none), :attr:`~FrameReader.skipped` (files that were
   not frames, with the reason) and :attr:`~FrameReader.header` (a plain
   dict of what was parsed, for provenance).
3. It implements ``_iter_raw(start, stop)`` yielding ``(index, image, reason,
   source)`` for ``start <= index < stop`` in order, where ``index`` is the
   0-based frame number (dropped frames keep their number), ``image`` is a
   2-D ``uint8``/``uint16`` array or ``None``, ``reason`` is ``None`` for a
   good frame, else ``"dropped: ..."`` or ``"corrupt: ..."``, and ``source``
   names the file (and page) it came from.
4. Random access (``_read_one(index)``) is optional; sequential containers
   (AVI/MP4) do not offer it because FFmpeg seeking is not frame-exact
   (opencv#9053).

Formats and registry names
--------------------------
``"folder"``
    A folder of single-frame images: TIFF (8/16-bit; uncompressed grey strips
    read directly by :mod:`tracking._rawtiff`, anything else via tifffile), PNG
    (8/16-bit), BMP and JPEG (via OpenCV, ``IMREAD_UNCHANGED``). Files are
    ordered by a numeric natural sort (``frame2`` before ``frame10``). When
    every name carries a frame number, gaps in the numbering are reported as
    dropped frames. Other files (text, JSON, hidden files) are skipped and
    listed; ``footage.toml`` is the sidecar and is not listed.
``"tiff-stack"``
    One multi-page TIFF; ImageJ ``finterval`` gives the frame rate.
``"video"``
    AVI/MP4/MOV/MKV read sequentially with ``cv2.VideoCapture`` and converted
    to 8-bit grey. The container frame rate is usually a *playback* rate for
    high-speed exports and is not used as the recording rate.
``"hxlink"``
    A NAC Memrecam HXLink BMP export ``{shot}_{frame:08d}.bmp`` with its
    ``{shot}_bmp.txt`` header, in either layout (see
    :func:`parse_hxlink_header`). Times are ``frame_number / frame_rate``
    relative to the trigger; the ``[CONV_PARAM] BEGIN_TIME/END_TIME`` values
    are ignored (they are copied from a template by BatchConv2).

Colour images are converted to grey with ``cv2.COLOR_BGR2GRAY`` (exact when
the three channels are equal, as in grey exports).
"""

from __future__ import annotations

import contextlib
import logging
import math
import re
import warnings
from pathlib import Path
from typing import ClassVar, Iterator, Mapping

import cv2
import numpy as np
import tifffile

from filwind import UserError

from ._rawtiff import RawReader

__all__ = [
    "FrameReader", "ImageFolderReader", "TiffStackReader", "VideoReader", "HxlinkReader",
    "READERS", "IMAGE_SUFFIXES", "VIDEO_SUFFIXES", "MAX_PIXELS", "detect_reader",
    "natural_key", "parse_hxlink_header",
]

IMAGE_SUFFIXES = (".tif", ".tiff", ".png", ".bmp", ".jpg", ".jpeg")
VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv")
#: Frames with more pixels than this are refused (64 Mpx, e.g. 8192 x 8192):
#: a 4000 Hz camera never records them and decoding one would need > 128 MB.
MAX_PIXELS = 1 << 26
_SIDECAR_NAMES = ("footage.toml",)
_DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16))


def natural_key(name: str) -> tuple:
    """Sort key that orders embedded integers numerically: ``frame2 < frame10``."""
    parts = re.split(r"(\d+)", name)
    return tuple((0, int(p)) if p.isdigit() else (1, p.lower()) for p in parts if p)


def _frame_number(name: str) -> int | None:
    """The last integer in a file stem, or None."""
    found = re.findall(r"\d+", Path(name).stem)
    return int(found[-1]) if found else None


def _check_size(shape: tuple[int, ...], *, file: Path, limit: int) -> None:
    n = int(np.prod(shape[:2])) if len(shape) >= 2 else 0
    if n > limit:
        raise UserError(f"image of {shape[1]} x {shape[0]} px exceeds the limit of {limit} "
                        "pixels per frame (max_pixels)", file=file, value=shape)


def _to_gray(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    if image.ndim == 3 and image.shape[2] in (3, 4):
        code = cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        return cv2.cvtColor(image, code)
    return image


class FrameReader:
    """Base class of the footage readers; see the module docstring for the rules.

    Attributes
    ----------
    name : str
        Registry name of the format.
    path : Path
        The footage folder or file.
    n_frames : int
        Number of frame slots, dropped frames included.
    shape : tuple of int
        ``(height, width)`` [px].
    dtype : numpy.dtype
        ``uint8`` or ``uint16``.
    fps_hz, t0_s, exposure_s : float or None
        Frame rate [Hz], time of frame 0 [s] and exposure [s] when the format
        carries them.
    skipped : tuple of (str, str)
        Files that are not frames and why, e.g. ``("notes.txt", "not an image")``.
    header : dict
        What the reader parsed from format headers (provenance).
    """

    name: ClassVar[str] = ""
    random_access: ClassVar[bool] = True

    def __init__(self, path: str | Path, *, max_pixels: int = MAX_PIXELS) -> None:
        self.path = Path(path)
        self.max_pixels = int(max_pixels)
        self.n_frames = 0
        self.shape: tuple[int, int] = (0, 0)
        self.dtype = np.dtype(np.uint8)
        self.fps_hz: float | None = None
        self.t0_s: float | None = None
        self.exposure_s: float | None = None
        self.skipped: tuple[tuple[str, str], ...] = ()
        self.header: dict = {}

    def iter_raw(self, start: int = 0, stop: int | None = None
                 ) -> Iterator[tuple[int, np.ndarray | None, str | None, str]]:
        """Yield ``(index, image, reason, source)`` for frames ``start..stop-1``."""
        stop = self.n_frames if stop is None else min(stop, self.n_frames)
        for index, image, reason, source in self._iter_raw(max(start, 0), stop):
            if image is not None and reason is None:
                image, reason = self._check_frame(image)
            yield index, image, reason, source

    def read_one(self, index: int) -> tuple[np.ndarray | None, str | None, str]:
        """Decode frame `index` (random access); return ``(image, reason, source)``."""
        if not self.random_access:
            raise UserError(f"{self.name} footage is read sequentially; iterate instead of "
                            "indexing", file=self.path, field="index", value=index)
        if not 0 <= index < self.n_frames:
            raise UserError(f"frame index out of range 0..{self.n_frames - 1}",
                            file=self.path, field="index", value=index)
        image, reason, source = self._read_one(index)
        if image is not None and reason is None:
            image, reason = self._check_frame(image)
        return image, reason, source

    def close(self) -> None:
        """Release file handles (a no-op for readers that open per frame)."""

    # -- for subclasses ------------------------------------------------------------
    def _iter_raw(self, start: int, stop: int):
        for index in range(start, stop):
            yield (index, *self._read_one(index))

    def _read_one(self, index: int) -> tuple[np.ndarray | None, str | None, str]:
        raise NotImplementedError

    def _check_frame(self, image: np.ndarray) -> tuple[np.ndarray | None, str | None]:
        """A decoded frame whose size or type differs from the header is corrupt."""
        image = _to_gray(image)
        if image.shape != self.shape or image.dtype != self.dtype:
            return None, (f"corrupt: decoded {image.shape[::-1]} {image.dtype}, expected "
                          f"{self.shape[::-1]} {self.dtype}")
        return image, None


# -- image folders -----------------------------------------------------------------

@contextlib.contextmanager
def _quiet_tifffile() -> Iterator[None]:
    """Silence tifffile's log lines for damaged files; we report them as corrupt frames."""
    log = logging.getLogger("tifffile")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        log.setLevel(level)


def _probe_image(path: Path, raw: RawReader | None = None
                 ) -> tuple[tuple[int, int], np.dtype] | str:
    """Size and dtype from the file header without decoding; a reason on failure.

    `raw` (one per footage) remembers the last TIFF layout it proved.
    """
    suffix = path.suffix.lower()
    try:
        if suffix in (".tif", ".tiff"):
            layout = (raw or RawReader()).probe(path)
            if layout is not None:  # uncompressed grey strips: no need for tifffile
                return layout.shape, np.dtype(layout.dtype.newbyteorder("="))
            with _quiet_tifffile(), tifffile.TiffFile(path) as tif:
                page = tif.pages[0]
                shape, dtype = tuple(page.shape), np.dtype(page.dtype)
                if len(shape) == 3 and shape[-1] in (3, 4):
                    shape = shape[:2]
                return (int(shape[0]), int(shape[1])), dtype
        from PIL import Image

        with Image.open(path) as im:
            width, height = im.size
            wide = im.mode in ("I;16", "I;16B", "I;16L", "I") or "16" in im.mode
            return (height, width), np.dtype(np.uint16 if wide else np.uint8)
    except Exception as err:  # any decoder error means the header is unusable
        return f"corrupt: unreadable header ({type(err).__name__}: {err})"


def _decode_image(path: Path, raw: RawReader | None = None
                  ) -> tuple[np.ndarray | None, str | None]:
    suffix = path.suffix.lower()
    try:
        if suffix in (".tif", ".tiff"):
            # None unless provably uncompressed grey strips
            image = (raw or RawReader()).read(path)
            if image is None:
                with _quiet_tifffile():
                    image = tifffile.imread(path, key=0)
        else:
            data = np.fromfile(path, dtype=np.uint8)
            image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
            if image is None:
                return None, "corrupt: OpenCV cannot decode the file (truncated or damaged)"
            if suffix in (".jpg", ".jpeg", ".png"):
                # libjpeg/libpng report truncation only as a warning: check the end marker
                raw = data[-12:].tobytes()
                if suffix == ".png" and b"IEND" not in raw:
                    return None, "corrupt: PNG has no IEND chunk (truncated)"
                if suffix in (".jpg", ".jpeg") and not raw.endswith(b"\xff\xd9"):
                    return None, "corrupt: JPEG has no end-of-image marker (truncated)"
    except Exception as err:  # tifffile raises several types for damaged files
        return None, f"corrupt: {type(err).__name__}: {err}"
    return image, None


class ImageFolderReader(FrameReader):
    """A folder of single-frame images, naturally sorted; see the module docstring."""

    name = "folder"

    def __init__(self, path: str | Path, *, max_pixels: int = MAX_PIXELS) -> None:
        super().__init__(path, max_pixels=max_pixels)
        if not self.path.is_dir():
            raise UserError("footage folder does not exist", file=self.path)
        images, skipped = self._list()
        if not images:
            raise UserError(f"no image files ({', '.join(IMAGE_SUFFIXES)}) in the folder",
                            file=self.path)
        self._set_slots(images)
        self.skipped = tuple(skipped)

    def _list(self) -> tuple[list[Path], list[tuple[str, str]]]:
        images, skipped = [], []
        for entry in sorted(self.path.iterdir(), key=lambda p: natural_key(p.name)):
            if entry.name in _SIDECAR_NAMES:
                continue
            if entry.is_dir():
                skipped.append((entry.name, "folder"))
            elif entry.name.startswith("."):
                skipped.append((entry.name, "hidden file"))
            elif entry.suffix.lower() in IMAGE_SUFFIXES:
                images.append(entry)
            else:
                skipped.append((entry.name, "not an image"))
        return images, skipped

    def _set_slots(self, images: list[Path]) -> None:
        """Probe every header; map frame numbers to slots; check sizes and types."""
        first: tuple[Path, tuple[int, int], np.dtype] | None = None
        self._probe_fail: dict[Path, str] = {}
        self._raw = RawReader()  # the TIFF layout proven last (probing, then decoding)
        for path in images:
            probe = _probe_image(path, self._raw)
            if isinstance(probe, str):
                self._probe_fail[path] = probe
                continue
            shape, dtype = probe
            _check_size(shape, file=path, limit=self.max_pixels)
            if dtype not in _DTYPES:
                raise UserError("unsupported pixel type; frames must be 8- or 16-bit unsigned",
                                file=path, value=str(dtype))
            if first is None:
                first = (path, shape, dtype)
            elif shape != first[1]:
                raise UserError(f"frame size {shape[1]} x {shape[0]} px differs from "
                                f"{first[1][1]} x {first[1][0]} px of {first[0].name}",
                                file=path, value=shape[::-1])
            elif dtype != first[2]:
                raise UserError(f"bit depth differs: {dtype} here, {first[2]} in {first[0].name}",
                                file=path, value=str(dtype))
        if first is None:
            raise UserError("no readable image in the folder", file=self.path)
        self.shape, self.dtype = first[1], first[2]
        numbers = [_frame_number(p.name) for p in images]
        consecutive = (all(n is not None for n in numbers) and len(set(numbers)) == len(numbers)
                       and (len(numbers) < 2 or int(np.min(np.diff(sorted(numbers)))) == 1))
        if consecutive and max(numbers) - min(numbers) + 1 > 2 * len(numbers) + 100:
            warnings.warn(f"{self.path}: frame numbers {min(numbers)}..{max(numbers)} for "
                          f"{len(numbers)} files; too sparse to be dropped frames, so the files "
                          "are taken in name order", UserWarning, stacklevel=4)
            consecutive = False
        if consecutive:
            self.first_number = min(numbers)
            self._slots: list[Path | None] = [None] * (max(numbers) - self.first_number + 1)
            for n, p in zip(numbers, images):
                self._slots[n - self.first_number] = p
        else:
            self.first_number = 0
            self._slots = list(images)
        self.n_frames = len(self._slots)

    def _read_one(self, index: int) -> tuple[np.ndarray | None, str | None, str]:
        path = self._slots[index]
        if path is None:
            return None, f"dropped: no file for frame number {index + self.first_number}", ""
        if self._probe_fail and path in self._probe_fail:  # hashing a Path costs ~4 us
            return None, self._probe_fail[path], path.name
        image, reason = _decode_image(path, self._raw)
        return image, reason, path.name


# -- multi-page TIFF -----------------------------------------------------------------

class TiffStackReader(FrameReader):
    """One multi-page TIFF file; pages are decoded one at a time."""

    name = "tiff-stack"

    def __init__(self, path: str | Path, *, max_pixels: int = MAX_PIXELS) -> None:
        super().__init__(path, max_pixels=max_pixels)
        try:
            self._tif = tifffile.TiffFile(self.path)
        except FileNotFoundError as err:
            raise UserError("file not found", file=self.path) from err
        except Exception as err:
            raise UserError(f"not a readable TIFF: {err}", file=self.path) from err
        pages = self._tif.pages
        self.n_frames = len(pages)
        if self.n_frames == 0:
            self._tif.close()
            raise UserError("TIFF has no pages", file=self.path)
        page = pages[0]
        shape = tuple(page.shape)
        _check_size(shape, file=self.path, limit=self.max_pixels)
        self.shape, self.dtype = (int(shape[0]), int(shape[1])), np.dtype(page.dtype)
        if self.dtype not in _DTYPES:
            self._tif.close()
            raise UserError("unsupported pixel type; frames must be 8- or 16-bit unsigned",
                            file=self.path, value=str(self.dtype))
        meta = self._tif.imagej_metadata or {}
        interval = meta.get("finterval")
        if isinstance(interval, (int, float)) and interval > 0:
            self.fps_hz = 1.0 / float(interval)
        self.header = {k: v for k, v in meta.items() if isinstance(v, (int, float, str))}

    def _read_one(self, index: int) -> tuple[np.ndarray | None, str | None, str]:
        source = f"{self.path.name}[page {index}]"
        try:
            page = self._tif.pages[index]
            if tuple(page.shape[:2]) != self.shape or np.dtype(page.dtype) != self.dtype:
                raise UserError(f"page size/type {tuple(page.shape)} {page.dtype} differs from "
                                f"page 0 {self.shape} {self.dtype}", file=self.path,
                                field=f"page {index}")
            return page.asarray(), None, source
        except UserError:
            raise
        except Exception as err:  # truncated strips and similar
            return None, f"corrupt: {type(err).__name__}: {err}", source

    def close(self) -> None:
        self._tif.close()


# -- video containers ----------------------------------------------------------------

class VideoReader(FrameReader):
    """AVI/MP4 read strictly sequentially with ``cv2.VideoCapture`` (8-bit grey).

    The frame count comes from the container and may be approximate; a frame
    that cannot be decoded before the announced end is reported as corrupt
    and reading continues (the decoder may recover at the next key frame).
    """

    name = "video"
    random_access = False

    def __init__(self, path: str | Path, *, max_pixels: int = MAX_PIXELS) -> None:
        super().__init__(path, max_pixels=max_pixels)
        if not self.path.is_file():
            raise UserError("file not found", file=self.path)
        cap = cv2.VideoCapture(str(self.path))
        try:
            if not cap.isOpened():
                raise UserError("OpenCV cannot open the video", file=self.path)
            width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
            height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
            count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            self.header = {"container_fps": float(cap.get(cv2.CAP_PROP_FPS)),
                           "fourcc": int(cap.get(cv2.CAP_PROP_FOURCC))}
        finally:
            cap.release()
        if width <= 0 or height <= 0 or count <= 0:
            raise UserError("video has no frames", file=self.path)
        _check_size((height, width), file=self.path, limit=self.max_pixels)
        self.shape, self.dtype, self.n_frames = (height, width), np.dtype(np.uint8), count

    def _iter_raw(self, start: int, stop: int):
        cap = cv2.VideoCapture(str(self.path))
        try:
            for index in range(stop):
                ok, image = cap.read()
                if index < start:
                    continue
                if not ok or image is None:
                    yield index, None, "corrupt: decoder returned no frame", f"{self.path.name}[{index}]"
                else:
                    yield index, image, None, f"{self.path.name}[{index}]"
        finally:
            cap.release()


# -- NAC HXLink BMP exports ----------------------------------------------------------

_KEY_LINE = re.compile(r"^\s*([A-Za-z][A-Za-z0-9_ ()/.-]*?)\s*[:=]\s*(.*?)\s*$")
_ROW_LINE = re.compile(r"^\s*(Top Frame|Bottom Frame)\s*,(.*)$")
_SHUTTER_US = re.compile(r"\(([\d.]+)\s*us\)")
_SHUTTER_SPEED = re.compile(r"^([\d.]+)\s*([kK]?)$")
_NUMBER = re.compile(r"^[+-]?\d+(\.\d*)?([eE][+-]?\d+)?$")


def parse_hxlink_header(path: str | Path) -> dict:
    """Parse a NAC HXLink ``{shot}_bmp.txt`` header, either layout.

    Parameters
    ----------
    path : path-like
        The header file.

    Returns
    -------
    dict
        ``layout`` (``"original"`` or ``"batchconv2"``), ``top_frame`` and
        ``bottom_frame`` (frame numbers relative to the trigger, inclusive),
        ``fps_hz`` [Hz], ``t_top_s`` (time of the top frame relative to the
        trigger [s], ``top_frame / fps_hz``), ``exposure_s`` [s] or None,
        ``trigger`` (e.g. ``"CENTER"``) or None, ``camera`` or None.

    Raises
    ------
    UserError
        When the frame range or the frame rate cannot be found.

    Notes
    -----
    *Original layout*: ``Key: value`` lines (``Frames: N``, ``ShutterSpeed:
    4000k(19.1us)`` or ``OPEN(19.1us)``, ``TriggerSelect: CENTER``, ``Record
    Rate: 4000`` when present) and, in the *File Information* block, rows
    ``Top Frame,<frame>,...,<time s>`` and ``Bottom Frame,...``; the first
    number of a row is the frame number, the last its time relative to the
    trigger (negative before a centre trigger). The frame rate is the
    ``Record Rate``/``Frame Rate`` key when present, else ``(bottom - top) /
    (t_bottom - t_top)``, snapped to a whole number of Hz when that is within
    the 1 us resolution of the printed times. Lines are found by content, not by fixed line
    numbers (an off-by-one on fixed indices silently drops the shutter).

    *BatchConv2 layout* (starts with ``Type: GX-8`` or similar): keys
    ``TopFrame``, ``BottomFrame``, ``Frame_Rate`` (fallback
    ``Frame_SRC_Rate``), ``Shutter_SRC_Speed: 200k`` meaning 1/200000 s.
    ``[CONV_PARAM] BEGIN_TIME/END_TIME`` are ignored: BatchConv2 copies them
    from its parameter template.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as err:
        raise UserError(f"cannot read HXLink header: {err.strerror}", file=path) from err
    keys: dict[str, str] = {}
    rows: dict[str, list[str]] = {}
    for line in lines:
        row = _ROW_LINE.match(line)
        if row:
            rows.setdefault(row.group(1), [f.strip() for f in row.group(2).split(",")])
            continue
        kv = _KEY_LINE.match(line)
        if kv:
            keys.setdefault(kv.group(1).strip().replace(" ", "_").lower(), kv.group(2))
    batch = "topframe" in keys or "frame_src_rate" in keys
    out: dict = {"layout": "batchconv2" if batch else "original",
                 "trigger": keys.get("triggerselect") or keys.get("trigger_mode"),
                 "camera": keys.get("type") or keys.get("camera_type"), "exposure_s": None}

    def number(key: str, text: str | None, *, kind=float):
        try:
            return kind(str(text).strip().lstrip("+")) if text is not None else None
        except ValueError:
            raise UserError("not a number in HXLink header", file=path, field=key,
                            value=text) from None

    if batch:
        top, bottom = number("TopFrame", keys.get("topframe"), kind=int), \
            number("BottomFrame", keys.get("bottomframe"), kind=int)
        fps = number("Frame_Rate", keys.get("frame_rate") or keys.get("frame_src_rate"))
        shutter = keys.get("shutter_src_speed") or keys.get("shutter_speed")
        if shutter is not None:
            m = _SHUTTER_SPEED.match(shutter.strip())
            if m and float(m.group(1)) > 0:
                out["exposure_s"] = 1.0 / (float(m.group(1)) * (1e3 if m.group(2) else 1.0))
        t_top = None
    else:
        if "Top Frame" not in rows or "Bottom Frame" not in rows:
            raise UserError("HXLink header has no 'Top Frame,...' / 'Bottom Frame,...' rows",
                            file=path, field="Top Frame")
        fields = {k: [f for f in v if _NUMBER.match(f)] for k, v in rows.items()}
        for k in ("Top Frame", "Bottom Frame"):
            if len(fields[k]) < 2:
                raise UserError("row needs a frame number and a time", file=path, field=k,
                                value=",".join(rows[k]))
        top = int(float(fields["Top Frame"][0]))
        bottom = int(float(fields["Bottom Frame"][0]))
        t_top, t_bottom = float(fields["Top Frame"][-1]), float(fields["Bottom Frame"][-1])
        rate = keys.get("record_rate") or keys.get("frame_rate") or keys.get("recordrate")
        if rate is not None:
            fps = number("Record Rate", re.sub(r"[^\d.+-eE]", "", rate))
        elif bottom > top and t_bottom > t_top:
            # times are printed to 1 us: snap to the whole-Hz rate they are consistent with
            fps = (bottom - top) / (t_bottom - t_top)
            tol = fps * 1.5e-6 / (t_bottom - t_top)
            if abs(fps - round(fps)) <= tol:
                fps = float(round(fps))
        else:
            fps = None
        shutter = keys.get("shutterspeed")
        if shutter is not None:
            m = _SHUTTER_US.search(shutter)
            if m and float(m.group(1)) > 0:
                out["exposure_s"] = float(m.group(1)) * 1e-6
    if top is None or bottom is None:
        raise UserError("HXLink header has no TopFrame/BottomFrame", file=path, field="TopFrame")
    if fps is None or not math.isfinite(fps) or fps <= 0:
        raise UserError("HXLink header gives no positive frame rate", file=path,
                        field="Frame_Rate")
    if bottom < top:
        raise UserError(f"BottomFrame {bottom} is before TopFrame {top}", file=path,
                        field="BottomFrame", value=bottom)
    if t_top is not None and abs(t_top - top / fps) > 0.5 / fps:
        warnings.warn(f"{path}: Top Frame time {t_top} s disagrees with frame {top} / "
                      f"{fps:g} Hz; using frame / rate", stacklevel=3)
    out.update(top_frame=top, bottom_frame=bottom, fps_hz=float(fps), t_top_s=top / fps)
    return out


class HxlinkReader(ImageFolderReader):
    """NAC HXLink BMP export: ``{shot}_{frame:08d}.bmp`` plus ``{shot}_bmp.txt``.

    The ``k``-th frame slot is frame number ``top_frame + k`` of the header;
    a missing file in that range is a dropped frame. Frame files are matched
    to the header's numbering when their numbers lie in the header range,
    otherwise (exports numbered from 0 or 1) by their order.
    """

    name = "hxlink"

    def __init__(self, path: str | Path, *, max_pixels: int = MAX_PIXELS) -> None:
        path = Path(path)
        headers = sorted(path.glob("*_bmp.txt")) if path.is_dir() else []
        if not headers:
            raise UserError("no HXLink header '*_bmp.txt' in the folder", file=path)
        if len(headers) > 1:
            raise UserError(f"several HXLink headers {[h.name for h in headers]}; one shot "
                            "per folder", file=path)
        self.header_file = headers[0]
        FrameReader.__init__(self, path, max_pixels=max_pixels)
        self.header = parse_hxlink_header(self.header_file)
        shot = self.header_file.name[: -len("_bmp.txt")]
        images, skipped = self._list()
        skipped = [s for s in skipped if s[0] != self.header_file.name]
        frames = [p for p in images if p.name.startswith(f"{shot}_")]
        skipped += [(p.name, f"image of another shot than {shot!r}") for p in images if p not in frames]
        if not frames:
            raise UserError(f"no frame files '{shot}_*.bmp' beside the header", file=path)
        self._set_slots(frames)
        top, bottom = self.header["top_frame"], self.header["bottom_frame"]
        if top <= self.first_number and self.first_number + self.n_frames - 1 <= bottom:
            offset = self.first_number - top
            self._slots = [None] * offset + self._slots + \
                [None] * (bottom - top + 1 - offset - len(self._slots))
            self.first_number = top
            self.n_frames = len(self._slots)
        self.skipped = tuple(skipped)
        self.fps_hz = self.header["fps_hz"]
        self.exposure_s = self.header["exposure_s"]
        self.t0_s = self.header["t_top_s"]


READERS: Mapping[str, type[FrameReader]] = {
    cls.name: cls for cls in (ImageFolderReader, TiffStackReader, VideoReader, HxlinkReader)
}


def detect_reader(path: str | Path) -> str:
    """Registry name of the reader for `path` (folder, TIFF stack, video, HXLink)."""
    path = Path(path)
    if path.is_dir():
        return "hxlink" if any(path.glob("*_bmp.txt")) else "folder"
    if not path.exists():
        raise UserError("footage not found", file=path)
    suffix = path.suffix.lower()
    if suffix in (".tif", ".tiff"):
        return "tiff-stack"
    if suffix in VIDEO_SUFFIXES:
        return "video"
    raise UserError(f"unknown footage type; give a folder of images, a TIFF stack or a video "
                    f"({', '.join(VIDEO_SUFFIXES)})", file=path, value=suffix)
