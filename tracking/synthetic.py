"""Synthetic high-speed footage with exact ground truth.

Three layers, each usable alone:

1. :class:`Renderer` / :func:`render_frame`: one frame from geometry in pixels
   given as a function of time, ``geometry_at(t_s) -> SceneGeometry``
   (filament centreline polylines and convex vane polygons, image
   coordinates: ``x`` right, ``y`` down, the centre of pixel (0, 0) at (0, 0)).
2. :class:`ParametricScene` (from a validated TOML, :func:`load_scene`) and
   :class:`SimulationScene` (from a ``filwind simulate`` output folder): the
   geometry over time plus the ground truth (centreline, vane angle, gap,
   contact, contact transition times).
3. :func:`write_synthetic`: a footage folder (numbered TIFF frames, or a TIFF
   stack, AVI, HXLink BMP export, optional 8-bit PNG) with ``footage.toml``,
   and ``truth/`` tables in the :mod:`tracking.schema` columns.

Image model (every assumption)
------------------------------
* **Area coverage.** A pixel is a unit square integrating the scene. The
  coverage of a pixel by a straight band of width ``w`` with unit normal
  ``n`` at signed distance ``d`` from the pixel centre is exactly
  ``F(d + w/2) - F(d - w/2)``, where ``F`` is the CDF of ``n . u`` for ``u``
  uniform on the pixel (a trapezoid distribution). The centreline polyline is
  resampled to segments of at most ``segment_px`` (default 1 px; the chord
  sagitta ``L^2 kappa / 8`` is then < 0.005 px for radii > 25 px) and each
  pixel takes the band coverage of its nearest segment; the two ends are flat
  caps. Vane blades are convex polygons, covered by the product of their
  half-plane coverages (exact along edges, approximate within ~1 px of a
  corner).
* **Motion blur.** Coverage is averaged over ``subsamples`` instants evenly
  spread over the exposure, centred on the frame time stamp (mid-exposure
  stamps, the NAC HXLink "Exposure" time mode).
* **PSF.** A Gaussian of standard deviation ``psf_sigma_px``, applied as a
  sampled, normalised kernel (``cv2.GaussianBlur``) to the coverage image
  on a canvas padded by ``4 sigma + 2`` px, so total intensity is conserved.
* **Photometry.** ``I = V (B + g . (x - c) + p C_f A_f + C_v A_v)`` [DN],
  with ``B`` the background level, ``g`` the gradient [DN/px] about the image
  centre ``c``, ``p = +1`` for a bright and ``-1`` for a dark filament,
  ``C_f``, ``C_v`` filament and vane contrast, ``A`` the blurred coverages,
  and vignetting ``V = 1 - v (r / r_corner)^2``. Filament and vane light add
  (they lie in different depth planes; no occlusion).
* **Noise.** Shot noise with ``gain_e_per_dn`` electrons per DN and Gaussian
  read noise ``read_noise_dn``: variance ``I / gain + read^2`` [DN^2]. By
  default the shot noise uses the normal approximation of the Poisson law
  (exact mean and variance; skewness error ``1/sqrt(I gain)``, < 0.05 at the
  > 400 electrons of a typical background) because one float32 normal draw per
  pixel is much faster than a Poisson draw; ``shot="poisson"`` draws it
  exactly. Normal draws come from ``cv2.randn`` reseeded from the caller's
  numpy Generator every frame (deterministic per seed, ~4x faster than
  numpy's). Fresh noise is drawn for every frame (no reused noise fields).
  **SNR** is defined as ``C_f / sigma_bg`` with ``sigma_bg`` the noise
  standard deviation at the background level ``B``.
* **Quantisation.** Round to the nearest integer and clip to
  ``[0, 2^bit_depth - 1]``; 8-bit frames are ``uint8``, 9-16 bit ``uint16``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import cv2
import numpy as np

from filwind import UserError
from filwind._schema import (REQUIRED, Field, check_unknown, load_toml, nonnegative, one_of,
                             parse_section, positive, vector)

from ._footage import _bits

__all__ = [
    "SceneGeometry", "Optics", "Photometry", "Noise", "Renderer", "render_frame",
    "line_coverage", "polygon_coverage", "pixel_cdf", "noise_std",
    "VaneBlade", "ParametricScene", "SimulationScene", "PROFILES",
    "SceneConfig", "parse_scene", "load_scene", "renderer_for", "parametric_scene",
    "FootageWriter", "FOOTAGE_WRITERS", "hxlink_header", "SynthResult", "write_synthetic",
    "synthesize", "example_scene_toml", "render_checkerboard",
]


@dataclass(frozen=True)
class SceneGeometry:
    """What the camera sees at one instant, in pixels.

    Attributes
    ----------
    filaments : tuple of ndarray of shape (n_i, 2)
        Centreline polylines ``(x_px, y_px)``, ordered along the filament.
    vanes : tuple of ndarray of shape (m_j, 2)
        Convex blade outlines ``(x_px, y_px)``, vertices in order; a
        non-convex blade is given as several convex parts (their union is
        rendered, overlaps are not counted twice).
    """

    filaments: tuple[np.ndarray, ...] = ()
    vanes: tuple[np.ndarray, ...] = ()


@dataclass(frozen=True)
class Optics:
    """Camera optics and shutter.

    Attributes
    ----------
    psf_sigma_px : float
        Gaussian PSF standard deviation [px]; 0 disables it.
    exposure_s : float
        Exposure time [s]; 0 means no motion blur.
    subsamples : int
        Instants per exposure averaged for motion blur (>= 1).
    """

    psf_sigma_px: float = 0.7
    exposure_s: float = 0.0
    subsamples: int = 1

    def __post_init__(self) -> None:
        if not self.psf_sigma_px >= 0:
            raise UserError("must be non-negative", field="psf_sigma_px", value=self.psf_sigma_px)
        if not self.exposure_s >= 0:
            raise UserError("must be non-negative", field="exposure_s", value=self.exposure_s)
        if not (isinstance(self.subsamples, int) and self.subsamples >= 1):
            raise UserError("must be an integer >= 1", field="subsamples", value=self.subsamples)

    def instants(self, t_s: float) -> np.ndarray:
        """Sub-exposure instants centred on `t_s`, shape (subsamples,) [s]."""
        k = (np.arange(self.subsamples) + 0.5) / self.subsamples - 0.5
        return t_s + self.exposure_s * k


@dataclass(frozen=True)
class Photometry:
    """Grey levels [DN] of background, filament and vanes.

    Attributes
    ----------
    background_dn : float
        Background level at the image centre [DN].
    contrast_dn : float
        Filament contrast ``C_f`` (> 0) [DN]; its sign is set by `polarity`.
    polarity : {"bright", "dark"}
    gradient_dn_per_px : tuple of 2 float
        Background gradient along x and y [DN/px].
    vignetting : float
        Relative fall-off at the image corners, in [0, 1).
    vane_contrast_dn : float
        Signed vane contrast ``C_v`` [DN] (bright metal > 0).
    """

    background_dn: float = 400.0
    contrast_dn: float = 1200.0
    polarity: str = "bright"
    gradient_dn_per_px: tuple[float, float] = (0.0, 0.0)
    vignetting: float = 0.0
    vane_contrast_dn: float = 600.0

    def __post_init__(self) -> None:
        if self.polarity not in ("bright", "dark"):
            raise UserError("must be 'bright' or 'dark'", field="polarity", value=self.polarity)
        if not self.contrast_dn > 0:
            raise UserError("must be positive", field="contrast_dn", value=self.contrast_dn)
        if not 0 <= self.vignetting < 1:
            raise UserError("must lie in [0, 1)", field="vignetting", value=self.vignetting)

    @property
    def sign(self) -> float:
        return 1.0 if self.polarity == "bright" else -1.0


@dataclass(frozen=True)
class Noise:
    """Sensor noise.

    Attributes
    ----------
    gain_e_per_dn : float or None
        Electrons per DN for shot noise; None disables shot noise.
    read_noise_dn : float
        Gaussian read-noise standard deviation [DN].
    shot : {"normal", "poisson"}
        Normal approximation (default, fast) or exact Poisson shot noise.
    """

    gain_e_per_dn: float | None = None
    read_noise_dn: float = 0.0
    shot: str = "normal"

    def __post_init__(self) -> None:
        if self.gain_e_per_dn is not None and not self.gain_e_per_dn > 0:
            raise UserError("must be positive or None", field="gain_e_per_dn",
                            value=self.gain_e_per_dn)
        if not self.read_noise_dn >= 0:
            raise UserError("must be non-negative", field="read_noise_dn", value=self.read_noise_dn)
        if self.shot not in ("normal", "poisson"):
            raise UserError("must be 'normal' or 'poisson'", field="shot", value=self.shot)

    @classmethod
    def for_snr(cls, snr: float, *, photometry: Photometry, gain_e_per_dn: float | None = None,
                shot: str = "normal") -> "Noise":
        """Noise whose SNR ``C_f / sigma_bg`` equals `snr` (read noise fills the rest)."""
        if not snr > 0:
            raise UserError("must be positive", field="snr", value=snr)
        total = photometry.contrast_dn / snr
        shot_var = 0.0 if gain_e_per_dn is None else photometry.background_dn / gain_e_per_dn
        if shot_var > total ** 2:
            raise UserError(f"shot noise alone ({math.sqrt(shot_var):.3g} DN) exceeds "
                            f"contrast / snr = {total:.3g} DN; raise gain_e_per_dn or lower snr",
                            field="snr", value=snr)
        return cls(gain_e_per_dn=gain_e_per_dn, read_noise_dn=math.sqrt(total ** 2 - shot_var),
                   shot=shot)


def noise_std(level_dn: float | np.ndarray, noise: Noise) -> np.ndarray:
    """Noise standard deviation at grey level `level_dn` [DN] for the model above."""
    level = np.maximum(np.asarray(level_dn, dtype=float), 0.0)
    shot = 0.0 if noise.gain_e_per_dn is None else level / noise.gain_e_per_dn
    return np.sqrt(shot + noise.read_noise_dn ** 2)


# -- exact pixel coverage --------------------------------------------------------------

def pixel_cdf(s: np.ndarray, nx: np.ndarray, ny: np.ndarray) -> np.ndarray:
    """CDF of ``n . u`` for ``u`` uniform on the unit pixel centred at 0.

    Parameters
    ----------
    s : ndarray
        Signed offsets along `n` [px].
    nx, ny : ndarray
        Components of the unit normal (broadcast with `s`).

    Returns
    -------
    ndarray
        Fraction of the pixel area with ``n . u <= s``: the area coverage of a
        pixel by the half-plane ``n . (p - c) <= s`` (``c`` its centre).

    Notes
    -----
    ``n . u`` is the sum of two uniforms of widths ``a = max|n_i|`` and ``b =
    min|n_i|``: a trapezoid with quadratic ramps of width ``b``. For ``b`` below
    1e-6 the ramps vanish and the CDF is linear.
    """
    a = np.maximum(np.abs(nx), np.abs(ny))
    b = np.minimum(np.abs(nx), np.abs(ny))
    half = 0.5 * (a + b)
    inner = 0.5 * (a - b)
    bb = np.maximum(b, 1e-6)
    s = np.clip(s, -half, half)
    lin = 0.5 + s / a
    lo = (s + half) ** 2 / (2.0 * a * bb)
    hi = 1.0 - (half - s) ** 2 / (2.0 * a * bb)
    out = np.where(s < -inner, lo, np.where(s > inner, hi, lin))
    out = np.where(b < 1e-6, lin, out)
    return np.clip(out, 0.0, 1.0)


def _resample(points: np.ndarray, max_len: float) -> np.ndarray:
    """Split the segments of a polyline to lengths <= `max_len` (original vertices kept)."""
    seg = np.diff(points, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    keep = np.concatenate([[True], length > 1e-9])
    points, length = points[keep], length[length > 1e-9]
    if len(points) < 2:
        return points
    n_sub = np.maximum(np.ceil(length / max_len).astype(np.int64), 1)
    if np.all(n_sub == 1):
        return points
    first = np.repeat(np.cumsum(n_sub) - n_sub, n_sub)
    frac = (np.arange(int(n_sub.sum())) - first) / np.repeat(n_sub, n_sub)
    start = np.repeat(points[:-1], n_sub, axis=0)
    step = np.repeat(np.diff(points, axis=0), n_sub, axis=0)
    return np.vstack([start + frac[:, None] * step, points[-1:]])


def _clip_polyline(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The run of `points` from the first to the last segment touching the box [lo, hi]."""
    a, b = points[:-1], points[1:]
    touch = np.all((np.maximum(a, b) >= lo) & (np.minimum(a, b) <= hi), axis=1)
    if not touch.any():
        return points[:0]
    idx = np.nonzero(touch)[0]
    return points[idx[0]:idx[-1] + 2]


def line_coverage(points: np.ndarray, width_px: float, shape: tuple[int, int], *,
                  segment_px: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Exact-band area coverage of a thick polyline, as sparse pixels.

    Parameters
    ----------
    points : ndarray of shape (n, 2)
        Centreline ``(x_px, y_px)``, n >= 2.
    width_px : float
        Full width of the filament [px] (> 0).
    shape : (height, width)
        Image shape; pixels outside are dropped.
    segment_px : float
        Longest segment after resampling [px].

    Returns
    -------
    flat_index : ndarray of int64, shape (k,)
        Row-major indices of the pixels touched, unique.
    coverage : ndarray of float32, shape (k,)
        Covered fraction of each pixel's area, in [0, 1].

    Notes
    -----
    Every segment proposes the pixels of a square around its midpoint; each
    pixel keeps the segment at the smallest point-segment distance.
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 2:
        raise UserError("a centreline needs shape (n >= 2, 2)", field="points",
                        value=getattr(points, "shape", None))
    if not width_px > 0:
        raise UserError("must be positive", field="width_px", value=width_px)
    height, width = shape
    empty = (np.zeros(0, np.int64), np.zeros(0, np.float32))
    half_w = 0.5 * width_px
    reach = half_w + 0.75  # beyond this the band cannot touch a pixel
    pts = _clip_polyline(points, np.array([-reach - 1.0, -reach - 1.0]),
                         np.array([width + reach, height + reach]))
    if len(pts) < 2:
        return empty
    starts_at_end = np.array_equal(pts[0], points[0])
    ends_at_end = np.array_equal(pts[-1], points[-1])
    p = _resample(pts, segment_px)
    if len(p) < 2:
        return empty
    a, d = p[:-1], np.diff(p, axis=0)
    length = np.hypot(d[:, 0], d[:, 1])
    u = d / length[:, None]
    mid = a + 0.5 * d
    r = 0.5 * float(length.max()) + reach
    ri = int(math.ceil(r + 0.5))
    off = np.arange(-ri, ri + 1)
    ox, oy = np.meshgrid(off, off)
    disc = ox * ox + oy * oy <= (r + 0.75) ** 2  # pixels a midpoint-centred disc can reach
    ox, oy = ox[disc], oy[disc]
    base_x = np.rint(mid[:, 0]).astype(np.int64)
    base_y = np.rint(mid[:, 1]).astype(np.int64)
    cx = base_x[:, None] + ox[None, :]
    cy = base_y[:, None] + oy[None, :]
    f32 = np.float32
    rx = (base_x - a[:, 0]).astype(f32)[:, None] + ox.astype(f32)[None, :]
    ry = (base_y - a[:, 1]).astype(f32)[:, None] + oy.astype(f32)[None, :]
    ux, uy = u[:, 0:1].astype(f32), u[:, 1:2].astype(f32)
    t = rx * ux + ry * uy
    perp = ry * ux - rx * uy
    dist = np.hypot(t - np.clip(t, 0.0, length[:, None].astype(f32)), perp)
    ok = (dist < reach) & (cx >= 0) & (cx < width) & (cy >= 0) & (cy < height)
    seg = np.nonzero(ok)[0]
    flat = cy[ok] * width + cx[ok]
    t, perp, dist = t[ok], np.abs(perp[ok]), dist[ok]
    # nearest segment wins: sort by pixel, then distance, and keep each pixel's first
    order = np.argsort(flat + dist.astype(np.float64) / (reach + 1.0), kind="stable")
    flat = flat[order]
    first = np.concatenate([[True], flat[1:] != flat[:-1]])
    pick = order[first]
    seg, t, perp, flat = seg[pick], t[pick], perp[pick], flat[first]
    nx, ny = -u[seg, 1], u[seg, 0]
    cov = pixel_cdf(perp + half_w, nx, ny) - pixel_cdf(perp - half_w, nx, ny)
    ux, uy = u[seg, 0], u[seg, 1]
    if starts_at_end:  # flat caps only at the true ends of the filament
        cov = cov * np.where(seg == 0, pixel_cdf(t, ux, uy), 1.0)
    if ends_at_end:
        cov = cov * np.where(seg == len(a) - 1, pixel_cdf(length[seg] - t, ux, uy), 1.0)
    return flat.astype(np.int64), cov.astype(np.float32)


def polygon_coverage(polygon: np.ndarray, shape: tuple[int, int]
                     ) -> tuple[tuple[int, int], np.ndarray] | None:
    """Area coverage of a convex polygon over its bounding box.

    Parameters
    ----------
    polygon : ndarray of shape (m, 2)
        Convex outline ``(x_px, y_px)``, m >= 3, either orientation.
    shape : (height, width)

    Returns
    -------
    ((y0, x0), patch) or None
        Top-left pixel of the patch and its coverage, float32 of shape
        (h, w); None when the polygon is outside the image.

    Notes
    -----
    The coverage is the product over edges of the half-plane coverages
    :func:`pixel_cdf`: exact where one edge crosses a pixel, approximate in
    the pixels within ~1 px of a vertex.
    """
    poly = np.asarray(polygon, dtype=float)
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
        raise UserError("a vane outline needs shape (m >= 3, 2)", field="polygon",
                        value=getattr(poly, "shape", None))
    height, width = shape
    x0 = max(int(math.floor(poly[:, 0].min())) - 1, 0)
    x1 = min(int(math.ceil(poly[:, 0].max())) + 2, width)
    y0 = max(int(math.floor(poly[:, 1].min())) - 1, 0)
    y1 = min(int(math.ceil(poly[:, 1].max())) + 2, height)
    if x0 >= x1 or y0 >= y1:
        return None
    area2 = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    if area2 < 0:
        poly = poly[::-1]
    # interior by OpenCV rasterisation; the analytic product only in a band around the
    # outline (partial pixels lie within 0.71 px of it, rasterisation errs < 1 px)
    local = poly - [x0, y0]
    inside = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillConvexPoly(inside, np.rint(local * 256).astype(np.int32), 1, lineType=cv2.LINE_8,
                       shift=8)
    kernel = np.ones((5, 5), np.uint8)
    band = cv2.dilate(inside, kernel) != cv2.erode(inside, kernel)
    cov = inside.astype(np.float32)
    by, bx = np.nonzero(band)
    part = np.ones(len(bx), np.float32)
    for p, q in zip(local, np.roll(local, -1, axis=0)):
        e = q - p
        ln = math.hypot(*e)
        if ln < 1e-12:
            continue
        nx, ny = e[1] / ln, -e[0] / ln  # outward normal of a counter-clockwise (y-down: cw) outline
        dist = (bx - p[0]) * nx + (by - p[1]) * ny
        part *= pixel_cdf(-dist, nx, ny).astype(np.float32)
    cov[by, bx] = part
    return (y0, x0), cov


# -- frame renderer ------------------------------------------------------------------

GeometryAt = Callable[[float], SceneGeometry]
PROFILES = ("vanes", "triangular", "smooth")


class Renderer:
    """Render frames of a fixed size; the background and vignetting are precomputed.

    Parameters
    ----------
    shape : (height, width)
        Frame size [px].
    width_px : float
        Filament full width [px].
    optics, photometry, noise : Optics, Photometry, Noise
    bit_depth : int
        Output bits (1..16); <= 8 gives ``uint8``, else ``uint16``.
    segment_px : float
        Centreline resampling length [px] (see the module docstring).

    Examples
    --------
    >>> import numpy as np
    >>> r = Renderer((64, 64), width_px=3.0, noise=Noise(read_noise_dn=5.0), bit_depth=12)
    >>> line = np.array([[10.0, -5.0], [12.0, 70.0]])
    >>> img = r.render(lambda t: SceneGeometry(filaments=(line,)), 0.0,
    ...                rng=np.random.default_rng(1))
    >>> img.shape, img.dtype
    ((64, 64), dtype('uint16'))
    """

    def __init__(self, shape: tuple[int, int], *, width_px: float, optics: Optics = Optics(),
                 photometry: Photometry = Photometry(), noise: Noise = Noise(),
                 bit_depth: int = 12, segment_px: float = 1.0) -> None:
        height, width = (int(shape[0]), int(shape[1]))
        if height < 1 or width < 1:
            raise UserError("must be positive", field="shape", value=shape)
        if not (isinstance(bit_depth, int) and 1 <= bit_depth <= 16):
            raise UserError("must be an integer in 1..16", field="bit_depth", value=bit_depth)
        if not width_px > 0:
            raise UserError("must be positive", field="width_px", value=width_px)
        self.shape = (height, width)
        self.width_px = float(width_px)
        self.optics, self.photometry, self.noise = optics, photometry, noise
        self.bit_depth = bit_depth
        self.dtype = np.dtype(np.uint8 if bit_depth <= 8 else np.uint16)
        self.segment_px = float(segment_px)
        self.pad = int(math.ceil(4.0 * optics.psf_sigma_px)) + 2 if optics.psf_sigma_px > 0 else 0
        yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
        cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
        gx, gy = photometry.gradient_dn_per_px
        r2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / max(cx * cx + cy * cy, 1e-12)
        self.vignette = (1.0 - photometry.vignetting * r2).astype(np.float32)
        self.background = (self.vignette * (photometry.background_dn + gx * (xx - cx)
                                            + gy * (yy - cy))).astype(np.float32)

    # -- coverage -----------------------------------------------------------------
    def coverage(self, geometry_at: GeometryAt, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Blurred (motion + PSF) filament and vane coverage, float32 (height, width) each."""
        height, width = self.shape
        pad = self.pad
        canvas = (height + 2 * pad, width + 2 * pad)
        fil = np.zeros(canvas, np.float32)
        van = np.zeros(canvas, np.float32)
        instants = self.optics.instants(t_s)
        wgt = np.float32(1.0 / len(instants))
        shift = np.array([pad, pad], float)
        for t in instants:
            geom = geometry_at(float(t))
            if len(geom.filaments) == 1:
                idx, cov = line_coverage(geom.filaments[0] + shift, self.width_px, canvas,
                                         segment_px=self.segment_px)
                _accumulate(fil, idx, cov * wgt)
            elif geom.filaments:
                sub = np.zeros(canvas, np.float32).ravel()
                for line in geom.filaments:
                    idx, cov = line_coverage(line + shift, self.width_px, canvas,
                                             segment_px=self.segment_px)
                    sub[idx] = np.maximum(sub[idx], cov)
                fil += sub.reshape(canvas) * wgt
            if geom.vanes:
                sub = np.zeros(canvas, np.float32)
                for poly in geom.vanes:  # union of (possibly overlapping) convex parts
                    got = polygon_coverage(np.asarray(poly, float) + shift, canvas)
                    if got is not None:
                        (y0, x0), patch = got
                        view = sub[y0:y0 + patch.shape[0], x0:x0 + patch.shape[1]]
                        np.maximum(view, patch, out=view)
                van += sub * wgt
        if pad:
            sigma = self.optics.psf_sigma_px
            fil = cv2.GaussianBlur(fil, (0, 0), sigma, borderType=cv2.BORDER_CONSTANT)
            van = cv2.GaussianBlur(van, (0, 0), sigma, borderType=cv2.BORDER_CONSTANT)
            fil = fil[pad:pad + height, pad:pad + width]
            van = van[pad:pad + height, pad:pad + width]
        return fil, van

    def clean(self, geometry_at: GeometryAt, t_s: float) -> np.ndarray:
        """Noise-free, unquantised expected image [DN], float32 (height, width)."""
        fil, van = self.coverage(geometry_at, t_s)
        ph = self.photometry
        signal = ph.sign * ph.contrast_dn * fil + ph.vane_contrast_dn * van
        return self.background + self.vignette * signal

    def add_noise(self, image: np.ndarray, *, rng: np.random.Generator) -> np.ndarray:
        """Add the noise model to an expected image [DN] (float32 in, float32 out)."""
        nz = self.noise
        if nz.gain_e_per_dn is None and nz.read_noise_dn == 0:
            return image
        if nz.gain_e_per_dn is not None and nz.shot == "poisson":
            electrons = rng.poisson(np.maximum(image, 0.0) * nz.gain_e_per_dn)
            out = (electrons / nz.gain_e_per_dn).astype(np.float32)
            if nz.read_noise_dn:
                out += np.float32(nz.read_noise_dn) * _standard_normal(image.shape, rng)
            return out
        z = _standard_normal(image.shape, rng)
        if nz.gain_e_per_dn is None:
            z *= np.float32(nz.read_noise_dn)
            z += image
            return z
        var = np.maximum(image, 0.0)
        var *= np.float32(1.0 / nz.gain_e_per_dn)
        var += np.float32(nz.read_noise_dn ** 2)
        np.sqrt(var, out=var)
        var *= z
        var += image
        return var

    def quantise(self, image: np.ndarray) -> np.ndarray:
        """Round and clip to ``[0, 2^bit_depth - 1]``; return uint8/uint16."""
        top = float(2 ** self.bit_depth - 1)
        return np.clip(np.rint(image), 0.0, top).astype(self.dtype)

    def render(self, geometry_at: GeometryAt, t_s: float, *, rng: np.random.Generator
               ) -> np.ndarray:
        """One frame stamped at mid-exposure time `t_s` [s]: uint8/uint16 (height, width)."""
        return self.quantise(self.add_noise(self.clean(geometry_at, t_s), rng=rng))


def _standard_normal(shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """Standard normal float32 field drawn by ``cv2.randn``, seeded from `rng`.

    OpenCV's generator (multiply-with-carry, thread-local) is reseeded from the
    caller's numpy Generator on every call, so frames stay deterministic for a
    given seed; it draws ~4x faster than ``Generator.standard_normal``.
    """
    z = np.empty(shape, np.float32)
    cv2.setRNGSeed(int(rng.integers(1, 2**31 - 1)))
    cv2.randn(z, 0.0, 1.0)
    return z


def _accumulate(canvas: np.ndarray, flat_index: np.ndarray, values: np.ndarray) -> None:
    """``canvas.flat[i] += v``; indices are unique (one entry per pixel)."""
    flat = canvas.reshape(-1)
    flat[flat_index] += values


def render_frame(geometry_at: GeometryAt, t_s: float, *, shape: tuple[int, int],
                 width_px: float, optics: Optics = Optics(), photometry: Photometry = Photometry(),
                 noise: Noise = Noise(), bit_depth: int = 12,
                 rng: np.random.Generator) -> np.ndarray:
    """Render one frame; a convenience wrapper of :class:`Renderer`.

    Parameters
    ----------
    geometry_at : callable ``t_s -> SceneGeometry``
        The scene in pixels at any instant of the exposure.
    t_s : float
        Mid-exposure time stamp of the frame [s].
    shape, width_px, optics, photometry, noise, bit_depth
        See :class:`Renderer`.
    rng : numpy.random.Generator
        Source of the noise (seeded by the caller).

    Returns
    -------
    ndarray of shape (height, width)
        ``uint8`` for ``bit_depth <= 8``, else ``uint16``.
    """
    renderer = Renderer(shape, width_px=width_px, optics=optics, photometry=photometry,
                        noise=noise, bit_depth=bit_depth)
    return renderer.render(geometry_at, t_s, rng=rng)


# -- parametric scene ------------------------------------------------------------------

@dataclass(frozen=True)
class VaneBlade:
    """A straight rigid blade rotating about a pivot (image plane, pixels).

    Attributes
    ----------
    pivot_px : (2,) float
        Rotation centre ``(x, y)`` [px] (may lie outside the image).
    omega_rad_s : float
        Signed angular speed [rad/s]; positive turns from +x toward +y, i.e.
        clockwise on screen (image y points down).
    hub_px, tip_px : float
        Radii of the blade's inner and outer ends [px].
    half_width_px : float
        Half the blade width [px].
    tip_bevel_px : float
        The trailing side is shorter than the leading side by this [px]: a
        chamfered tip, so that the tip end clears the rail once the filament
        has slid off the leading tip corner.
    theta0_rad : float
        Blade angle at t = 0 [rad] (direction pivot -> tip, from +x toward +y).

    Notes
    -----
    The *leading edge* is the long side facing the direction of rotation; it
    is the side that pushes the filament. The outline is the convex
    quadrilateral hub/tip on the leading side, tip - bevel/hub on the other.
    """

    pivot_px: tuple[float, float]
    omega_rad_s: float
    hub_px: float
    tip_px: float
    half_width_px: float
    tip_bevel_px: float = 0.0
    theta0_rad: float = 0.0

    def theta(self, t_s: float | np.ndarray) -> float | np.ndarray:
        return self.theta0_rad + self.omega_rad_s * np.asarray(t_s, float)

    def frame(self, theta: float) -> tuple[np.ndarray, np.ndarray]:
        """Unit blade direction ``d`` and leading-edge normal ``n`` at angle `theta`."""
        d = np.array([math.cos(theta), math.sin(theta)])
        s = 1.0 if self.omega_rad_s >= 0 else -1.0
        return d, s * np.array([-d[1], d[0]])

    def outline(self, theta: float) -> np.ndarray:
        """Blade outline (convex quadrilateral), shape (4, 2) [px]."""
        d, n = self.frame(theta)
        p = np.asarray(self.pivot_px, float)
        h = self.half_width_px
        return np.array([p + self.hub_px * d + h * n, p + self.tip_px * d + h * n,
                         p + (self.tip_px - self.tip_bevel_px) * d - h * n,
                         p + self.hub_px * d - h * n])

    def leading_edge(self, theta: float) -> tuple[np.ndarray, np.ndarray]:
        """End points (hub, tip) of the leading edge, each (2,) [px]."""
        d, n = self.frame(theta)
        p = np.asarray(self.pivot_px, float) + self.half_width_px * n
        return p + self.hub_px * d, p + self.tip_px * d


def _point_segment(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray, float]:
    """Distance from `q` to segment ab, the nearest point, and its parameter in [0, 1]."""
    ab = b - a
    f = float(np.clip((q - a) @ ab / (ab @ ab), 0.0, 1.0))
    near = a + f * ab
    return float(np.hypot(*(q - near))), near, f


def _inside_convex(q: np.ndarray, poly: np.ndarray) -> bool:
    e = np.roll(poly, -1, axis=0) - poly
    r = q - poly
    cross = e[:, 0] * r[:, 1] - e[:, 1] * r[:, 0]
    return bool(np.all(cross > 0) or np.all(cross < 0))


def _roots(f: Callable[[float], float], lo: float, hi: float, n: int = 720) -> list[float]:
    from scipy.optimize import brentq

    xs = np.linspace(lo, hi, n + 1)
    ys = np.array([f(x) for x in xs])
    out = []
    for i in np.nonzero(np.sign(ys[:-1]) * np.sign(ys[1:]) <= 0)[0]:
        if ys[i] == 0.0:
            out.append(float(xs[i]))
        elif ys[i + 1] != 0.0:
            out.append(float(brentq(f, xs[i], xs[i + 1], xtol=1e-15, rtol=1e-15)))
    return out


class ParametricScene:
    """A reversal of the filament by two vanes, as seen by the camera (pixels).

    The filament centreline is the smooth curve ``x(y) = x_c + b u + c
    (sqrt(u^2 + rho^2) - rho)``, ``u = y - y_rail``, through its *rail point*
    ``(x_c(t), y_rail)`` (where the vanes push it), with straight legs towards
    the fixed upper guide point and towards a lower end that follows the rail
    point by ``bottom_follow``; ``rho`` is the bend length [px].

    Kinematics of the rail point ``x_c(t)``, ``profile = "vanes"`` (the
    handover): vane A pushes it with its leading edge (the rail point stays at
    ``w/2`` from the edge line: touching) until it slides off A's tip at
    ``release_s``; it then flies free at its release velocity for
    ``no_contact_s`` and is reversed abruptly by vane B's impact, which pushes
    it back from ``release_s + no_contact_s`` until it slides off B's tip (then
    it flies free again). Vane phases are solved from these two times, so the
    contact transitions are exact by construction. (A decelerating free flight
    is not offered: a rigid vane A would catch up with it again.)

    ``profile = "triangular"`` or ``"smooth"`` prescribe ``x_c(t)`` without
    vanes: constant speed ``speed_px_s`` toward ``reverse_x_px`` and back,
    reversing at ``release_s``; abruptly, or (smooth) with constant
    deceleration over ``reversal_s``, peaking at ``reverse_x_px - v T / 4``.

    Ground truth definitions (also in ``truth/summary.json``):
    ``gap_px`` is the distance from the filament's rail point to the vane's
    outline minus ``w/2`` (0 while touching, negative inside the blade);
    ``x_px, y_px`` of a vane row is the outline point nearest the rail point;
    ``theta_rad`` the blade direction (pivot to tip, from +x toward +y);
    centreline points are the exposure-midpoint geometry.

    Parameters
    ----------
    shape : (height, width)
    width_px : float
        Filament full width [px].
    rail_y_px : float
        Image row of the traverse line (rail) [px].
    guide_px : (2,) float
        Upper guide point (usually above the image) [px].
    bottom_y_px : float
        Row of the lower end of the drawn filament [px].
    bottom_follow : float
        Fraction of the rail-point displacement (from the guide's x) that the
        lower end follows.
    bend_px : float
        Bend length ``rho`` of the apex [px] (> 0).
    vanes : (VaneBlade, VaneBlade) or ()
        Vane A (releases) and vane B (catches); their ``theta0_rad`` is
        replaced by the solved phase. Empty for prescribed profiles.
    release_s, no_contact_s : float
        Release time by A (reversal time for prescribed profiles) and length
        of the unguided interval [s].
    profile : {"vanes", "triangular", "smooth"}
    reverse_x_px, speed_px_s, reversal_s : float
        Prescribed profiles only: reversal column [px], traverse speed
        [px/s], smooth reversal duration [s].
    vanes_visible : bool
        Render the blades (the truth is computed either way).
    """

    def __init__(self, shape: tuple[int, int], *, width_px: float, rail_y_px: float,
                 guide_px: tuple[float, float], bottom_y_px: float, bottom_follow: float,
                 bend_px: float, vanes: tuple[VaneBlade, ...], release_s: float,
                 no_contact_s: float, profile: str = "vanes", reverse_x_px: float = 400.0,
                 speed_px_s: float = 32000.0, reversal_s: float = 5e-4,
                 vanes_visible: bool = True) -> None:
        if profile not in PROFILES:
            raise UserError(f"must be one of {list(PROFILES)}", field="traverse.profile",
                            value=profile)
        if not no_contact_s > 0:
            raise UserError("must be positive", field="traverse.no_contact_s", value=no_contact_s)
        if not bend_px > 0:
            raise UserError("must be positive", field="filament.bend_px", value=bend_px)
        if not guide_px[1] < rail_y_px < bottom_y_px:
            raise UserError("needs guide_px[1] < rail_y_px < bottom_y_px (top to bottom)",
                            field="filament.rail_y_px", value=(guide_px[1], rail_y_px, bottom_y_px))
        if profile == "vanes" and len(vanes) != 2:
            raise UserError("exactly two vanes (A then B)", field="vane", value=len(vanes))
        if profile != "vanes" and not (speed_px_s > 0 and reversal_s > 0):
            raise UserError("speed_px_s and reversal_s must be positive", field="traverse.speed_px_s",
                            value=(speed_px_s, reversal_s))
        self.shape = shape
        self.width_px = float(width_px)
        self.rail_y = float(rail_y_px)
        self.guide = np.asarray(guide_px, float)
        self.bottom_y = float(bottom_y_px)
        self.follow = float(bottom_follow)
        self.bend = float(bend_px)
        self.profile = profile
        self.vanes_visible = vanes_visible
        self.t_release = float(release_s)
        self.t_catch = float(release_s + no_contact_s)
        self._lead = self.width_px / 2
        self.reverse_x, self.speed, self.reversal_s = reverse_x_px, speed_px_s, reversal_s
        self.vanes: tuple[VaneBlade, ...] = ()
        if profile != "vanes":
            return
        a = self._phase_release(vanes[0])
        self._x_r = self._contact_x(a, self.t_release)
        eps = 1e-7
        self._v_r = (self._contact_x(a, self.t_release) - self._contact_x(a, self.t_release - eps)) / eps
        b = self._phase_catch(vanes[1], self._free(self.t_catch))
        self.vanes = (a, b)
        self.t_b_end = self._release_after(b, self.t_catch)
        if math.isfinite(self.t_b_end):
            self._x_be = self._contact_x(b, self.t_b_end)
            self._v_be = (self._x_be - self._contact_x(b, self.t_b_end - eps)) / eps

    # -- kinematics ---------------------------------------------------------------
    def _contact_x(self, vane: VaneBlade, t: float) -> float:
        """x of the rail point kept at w/2 ahead of the vane's leading edge at time t."""
        d, n = vane.frame(float(vane.theta(t)))
        p = np.asarray(vane.pivot_px) + vane.half_width_px * n
        if abs(n[0]) < 1e-12:
            return math.nan
        return float(p[0] + (self._lead - n[1] * (self.rail_y - p[1])) / n[0])

    def _contact_radius(self, vane: VaneBlade, t: float, x: float) -> float:
        d, n = vane.frame(float(vane.theta(t)))
        return float((np.array([x, self.rail_y]) - np.asarray(vane.pivot_px)) @ d)

    def _phase_release(self, vane: VaneBlade) -> VaneBlade:
        """Vane A's phase: its tip corner holds the rail point exactly at ``release_s``."""
        lead = vane.half_width_px + self._lead
        px, py = vane.pivot_px
        s = 1.0 if vane.omega_rad_s >= 0 else -1.0

        def f(theta):  # y of the rail-point position when it sits at A's tip
            return py + vane.tip_px * math.sin(theta) + lead * s * math.cos(theta) - self.rail_y

        for theta in _roots(f, -math.pi, math.pi):
            cand = VaneBlade(vane.pivot_px, vane.omega_rad_s, vane.hub_px, vane.tip_px,
                             vane.half_width_px, vane.tip_bevel_px,
                             theta - vane.omega_rad_s * self.t_release)
            dt = 1e-3 / max(abs(vane.omega_rad_s), 1e-9)
            earlier = self.t_release - dt
            x = self._contact_x(cand, earlier)
            if math.isfinite(x) and vane.hub_px < self._contact_radius(cand, earlier, x) < vane.tip_px:
                return cand
        raise UserError("vane A cannot hold the filament on the rail at its tip: check its pivot, "
                        "tip radius and sense of rotation", field="vane[0].pivot_px",
                        value=list(vane.pivot_px))

    def _edge_gap(self, vane: VaneBlade, t: float, x: float) -> tuple[float, np.ndarray]:
        """Gap [px] from the rail point to the blade outline, and the nearest outline point.

        ``distance - w/2``; negative (minus the depth) when the rail point lies
        inside the blade rectangle.
        """
        poly = vane.outline(float(vane.theta(t)))
        q = np.array([x, self.rail_y])
        best, near = math.inf, poly[0]
        for a, b in zip(poly, np.roll(poly, -1, axis=0)):
            dist, pt, _ = _point_segment(q, a, b)
            if dist < best:
                best, near = dist, pt
        return (-best if _inside_convex(q, poly) else best) - self._lead, near

    def _phase_catch(self, vane: VaneBlade, catch_x: float) -> VaneBlade:
        """Vane B's phase: its leading edge reaches the rail point at ``t_catch``."""
        q = np.array([catch_x, self.rail_y])
        lead = vane.half_width_px + self._lead
        rel = q - np.asarray(vane.pivot_px)
        s = 1.0 if vane.omega_rad_s >= 0 else -1.0

        def g(theta):
            return s * (-math.sin(theta) * rel[0] + math.cos(theta) * rel[1]) - lead

        for theta in _roots(g, -math.pi, math.pi):
            cand = VaneBlade(vane.pivot_px, vane.omega_rad_s, vane.hub_px, vane.tip_px,
                             vane.half_width_px, vane.tip_bevel_px,
                             theta - vane.omega_rad_s * self.t_catch)
            radius = self._contact_radius(cand, self.t_catch, catch_x)
            dt = 1e-3 / max(abs(vane.omega_rad_s), 1e-9)
            before = g(theta - vane.omega_rad_s * dt)
            if vane.hub_px < radius < vane.tip_px and before > 0:
                return cand
        raise UserError("vane B cannot reach the filament at the catch time: check its pivot, "
                        "radii and sense of rotation", field="vane[1].pivot_px",
                        value=list(vane.pivot_px))

    def _release_after(self, vane: VaneBlade, t_start: float) -> float:
        """First time after `t_start` when the rail point leaves the vane's edge span."""
        from scipy.optimize import brentq

        period = 2 * math.pi / max(abs(vane.omega_rad_s), 1e-9)

        def out(t):
            x = self._contact_x(vane, t)
            if not math.isfinite(x):
                return -1.0
            r = self._contact_radius(vane, t, x)
            return min(r - vane.hub_px, vane.tip_px - r)

        ts = t_start + np.linspace(0.0, 0.5 * period, 2001)[1:]
        vals = [out(t) for t in ts]
        prev_t = t_start
        for t, v in zip(ts, vals):
            if v <= 0:
                return float(brentq(out, prev_t, t, xtol=1e-15)) if prev_t > t_start else float(t)
            prev_t = t
        return math.inf

    def _free(self, t: float) -> float:
        return self._x_r + self._v_r * (t - self.t_release)

    def rail_x(self, t: float) -> float:
        """Rail-point x ``x_c(t)`` [px]."""
        if self.profile != "vanes":
            dt = abs(t - self.t_release)
            if self.profile == "smooth" and dt < 0.5 * self.reversal_s:
                return self.reverse_x - self.speed * (0.25 * self.reversal_s + dt * dt / self.reversal_s)
            return self.reverse_x - self.speed * dt
        if t <= self.t_release:
            return self._contact_x(self.vanes[0], t)
        if t < self.t_catch:
            return self._free(t)
        if t <= self.t_b_end:
            return self._contact_x(self.vanes[1], t)
        return self._x_be + self._v_be * (t - self.t_b_end)

    def in_contact(self, t: float) -> tuple[bool, ...]:
        """Whether vane A and vane B touch the filament at `t` (empty without vanes)."""
        if not self.vanes:
            return ()
        return t <= self.t_release, self.t_catch <= t <= self.t_b_end

    # -- geometry -------------------------------------------------------------------
    def _y_samples(self) -> np.ndarray:
        near = np.arange(-8 * self.bend, 8 * self.bend + 1e-9, 0.25) + self.rail_y
        top = min(self.guide[1], -2.0)
        far = np.arange(top, self.bottom_y + 1e-9, 2.0)
        return np.unique(np.concatenate([far, near[(near > top) & (near < self.bottom_y)],
                                         [self.rail_y, self.bottom_y]]))

    def centreline(self, t: float, y: np.ndarray | None = None) -> np.ndarray:
        """Filament centreline at time `t`, shape (n, 2) [px], top to bottom."""
        y = self._y_samples() if y is None else y
        xc = self.rail_x(t)
        s1 = (xc - self.guide[0]) / (self.rail_y - self.guide[1])
        xb = self.guide[0] + self.follow * (xc - self.guide[0])
        s2 = (xb - xc) / (self.bottom_y - self.rail_y)
        b, c = 0.5 * (s1 + s2), 0.5 * (s2 - s1)
        u = y - self.rail_y
        x = xc + b * u + c * (np.sqrt(u * u + self.bend ** 2) - self.bend)
        return np.column_stack([x, y])

    def geometry(self, t_s: float) -> SceneGeometry:
        vanes = tuple(v.outline(float(v.theta(t_s))) for v in self.vanes) if self.vanes_visible else ()
        return SceneGeometry(filaments=(self.centreline(t_s),), vanes=vanes)

    def vane_truth(self, t_s: float) -> list[dict]:
        """One row per vane: theta_rad, nearest edge point, gap_px, contact."""
        x = self.rail_x(t_s)
        rows = []
        for k, (vane, touching) in enumerate(zip(self.vanes, self.in_contact(t_s))):
            gap, near = self._edge_gap(vane, t_s, x)
            if touching:
                gap = 0.0 if abs(gap) < 1e-6 else gap
            rows.append({"vane": k, "theta_rad": float(vane.theta(t_s)), "x_px": float(near[0]),
                         "y_px": float(near[1]), "gap_px": float(gap), "contact": bool(touching)})
        return rows

    def events(self) -> list[dict]:
        """Exact contact transitions: vane, kind, t_s (``t_err_s`` 0)."""
        if not self.vanes:
            return []
        out = [{"vane": 0, "kind": "contact_end", "t_s": self.t_release, "t_err_s": 0.0},
               {"vane": 1, "kind": "contact_start", "t_s": self.t_catch, "t_err_s": 0.0}]
        if math.isfinite(self.t_b_end):
            out.append({"vane": 1, "kind": "contact_end", "t_s": self.t_b_end, "t_err_s": 0.0})
        return out

    def events_between(self, t_first: float, t_last: float, fps_hz: float) -> list[dict]:
        """The exact events inside ``[t_first, t_last]`` [s]."""
        return [e for e in self.events() if t_first <= e["t_s"] <= t_last]

    def describe(self) -> dict:
        """Parameters and truth definitions (for ``truth/summary.json``)."""
        return {
            "kind": "parametric", "profile": self.profile, "width_px": self.width_px,
            "rail_y_px": self.rail_y, "guide_px": self.guide.tolist(), "bottom_y_px": self.bottom_y,
            "bottom_follow": self.follow, "bend_px": self.bend, "release_s": self.t_release,
            "catch_s": self.t_catch if self.vanes else None,
            "vanes": [{"vane": k, "pivot_px": list(v.pivot_px), "omega_rad_s": v.omega_rad_s,
                       "hub_px": v.hub_px, "tip_px": v.tip_px, "half_width_px": v.half_width_px,
                       "tip_bevel_px": v.tip_bevel_px, "theta0_rad": v.theta0_rad}
                      for k, v in enumerate(self.vanes)],
            "definitions": {
                "centreline": "exposure-midpoint geometry, resampled along arc length",
                "gap_px": "distance from the rail point (centreline at rail_y_px) to the blade "
                          "outline minus width_px/2; 0 touching, negative inside the blade",
                "vane_x_px_y_px": "blade outline point nearest the rail point",
                "theta_rad": "blade direction pivot->tip, from +x toward +y (image, y down)",
                "events": "exact contact_start/contact_end times (t_err_s = 0)"},
        }

    def check(self, t_first: float, t_last: float) -> None:
        """Refuse a scene whose vane A does not do what the schedule says in the window.

        Vane B needs no check: its phase is solved so that its leading edge
        approaches the rail point from ahead and first reaches it at the catch.
        """
        if not self.vanes:
            return
        ts = np.linspace(t_first, t_last, 4001)
        a = self.vanes[0]
        for t in ts[ts <= self.t_release]:
            x = self._contact_x(a, t)
            r = self._contact_radius(a, t, x) if math.isfinite(x) else math.nan
            if not a.hub_px <= r <= a.tip_px + 1e-9:
                raise UserError(f"vane A does not reach the rail point at t = {t:.6g} s; start "
                                "later (camera.t0_s) or lengthen the blade", field="vane[0].tip_px",
                                value=a.tip_px)
        for t in ts[ts > self.t_release]:
            gap, _ = self._edge_gap(a, t, self.rail_x(t))
            if gap < -1e-9:
                raise UserError(f"vane A overlaps the filament at t = {t:.6g} s (gap {gap:.3g} px) "
                                "after releasing it; increase tip_bevel_px or move its pivot",
                                field="vane[0].tip_bevel_px", value=a.tip_bevel_px)


# -- scene files -------------------------------------------------------------------------

def _count(x: int) -> str | None:
    return None if x >= 1 else "must be >= 1"


CAMERA_FIELDS = (
    Field("width_px", int, 512, _count, "frame width [px]"),
    Field("height_px", int, 512, _count, "frame height [px]"),
    Field("fps_hz", float, 4000.0, positive, "frame rate [Hz]"),
    Field("n_frames", int, 40, _count, "number of frames"),
    Field("t0_s", float, -0.002, None, "mid-exposure time of frame 0 [s]"),
    Field("exposure_s", float, 1e-4, nonnegative, "exposure time [s]"),
    Field("subsamples", int, 4, _count, "instants per exposure (motion blur)"),
    Field("psf_sigma_px", float, 0.7, nonnegative, "Gaussian PSF sigma [px]"),
    Field("bit_depth", int, 12, _bits, "output bits"),
    Field("pixel_size_m", float, 1e-4, positive, "object-side pixel size [m] (parametric scenes)"),
)
PHOTOMETRY_FIELDS = (
    Field("background_dn", float, 400.0, nonnegative, "background level [DN]"),
    Field("contrast_dn", float, 1200.0, positive, "filament contrast [DN]"),
    Field("polarity", str, "bright", one_of("bright", "dark"), "filament brighter or darker"),
    Field("gradient_dn_per_px", list, [0.0, 0.0], vector(2), "background gradient [DN/px]"),
    Field("vignetting", float, 0.0, lambda v: None if 0 <= v < 1 else "must lie in [0, 1)",
          "corner fall-off"),
    Field("vane_contrast_dn", float, 600.0, None, "signed vane contrast [DN]"),
)
NOISE_FIELDS = (
    Field("snr", float, None, positive, "contrast / noise std at the background (sets read noise)"),
    Field("read_noise_dn", float, None, nonnegative, "read noise std [DN]"),
    Field("gain_e_per_dn", float, 0.0, nonnegative, "electrons per DN (0: no shot noise)"),
    Field("shot", str, "normal", one_of("normal", "poisson"), "shot-noise law"),
    Field("seed", int, 0, None, "noise seed"),
)
FILAMENT_FIELDS = (
    Field("width_px", float, 3.0, positive, "filament full width [px]"),
    Field("guide_px", list, [256.0, -200.0], vector(2), "upper guide point [px]"),
    Field("rail_y_px", float, 256.0, None, "rail (traverse line) row [px]"),
    Field("bottom_y_px", float, 700.0, None, "lower end row [px]"),
    Field("bottom_follow", float, 0.5, None, "fraction of the rail displacement the lower end follows"),
    Field("bend_px", float, 4.0, positive, "apex bend length [px]"),
)
TRAVERSE_FIELDS = (
    Field("release_s", float, 0.0, None, "vane A releases the filament [s]"),
    Field("no_contact_s", float, 2.1e-4, positive, "unguided interval [s]"),
    Field("profile", str, "vanes", one_of(*PROFILES), "vane handover or prescribed motion"),
    Field("reverse_x_px", float, 400.0, None, "prescribed profiles: reversal column [px]"),
    Field("speed_px_s", float, 32000.0, positive, "prescribed profiles: traverse speed [px/s]"),
    Field("reversal_s", float, 5e-4, positive, "smooth profile: reversal duration [s]"),
    Field("vanes_visible", bool, True, None, "render the blades"),
)
VANE_FIELDS = (
    Field("pivot_px", list, REQUIRED, vector(2), "rotation centre [px]"),
    Field("omega_rad_s", float, REQUIRED, lambda v: None if v != 0 else "must be non-zero",
          "signed angular speed (+: clockwise on screen) [rad/s]"),
    Field("hub_px", float, 60.0, nonnegative, "inner blade radius [px]"),
    Field("tip_px", float, 600.0, positive, "blade tip radius [px]"),
    Field("half_width_px", float, 6.0, positive, "half blade width [px]"),
    Field("tip_bevel_px", float, 30.0, nonnegative, "trailing side shorter by [px]"),
)
DEFAULT_VANES = ({"pivot_px": [140.0, 800.0], "omega_rad_s": 49.6},
                 {"pivot_px": [240.0, 800.0], "omega_rad_s": -49.6})
SIMULATION_FIELDS = (
    Field("folder", str, REQUIRED, None, "simulation output folder (relative to the scene file)"),
    Field("calibration", str, REQUIRED, None, "camera: calibration TOML/JSON (any kind)"),
    Field("time_offset_s", float, 0.0, None, "simulation time = frame time + offset [s]"),
    Field("filament_width_px", float, 3.0, positive, "drawn filament width [px]"),
    Field("vane_width_px", float, 8.0, positive, "drawn blade width [px]"),
)
OUTPUT_FIELDS = (
    Field("format", str, "tiff", one_of(*("tiff", "png", "tiff-stack", "avi", "hxlink")),
          "footage container"),
    Field("truth_spacing_px", float, 1.0, positive, "arc-length spacing of truth points [px]"),
    Field("shot", str, "synthetic", None, "shot name (HXLink file names)"),
    Field("hxlink_layout", str, "original", one_of("original", "batchconv2"), "HXLink header layout"),
)
SECTIONS = {"camera": CAMERA_FIELDS, "photometry": PHOTOMETRY_FIELDS, "noise": NOISE_FIELDS,
            "filament": FILAMENT_FIELDS, "traverse": TRAVERSE_FIELDS, "simulation": SIMULATION_FIELDS,
            "output": OUTPUT_FIELDS}


@dataclass(frozen=True)
class SceneConfig:
    """A validated scene file: every section with defaults filled.

    Attributes
    ----------
    sections : dict
        ``camera``, ``photometry``, ``noise``, ``filament``, ``traverse``,
        ``output`` and, for a simulation scene, ``simulation``.
    vanes : tuple of dict
        The ``[[vane]]`` entries (two for a parametric scene).
    file : Path or None
    """

    sections: dict
    vanes: tuple
    file: Path | None = None

    @property
    def is_simulation(self) -> bool:
        return self.sections.get("simulation") is not None


def parse_scene(data: Mapping[str, Any], *, file: Any = None) -> SceneConfig:
    """Validate a scene mapping (as read from TOML); unknown keys are errors."""
    check_unknown(data, [*SECTIONS, "vane"], where="", file=file)
    sections = {name: parse_section(data.get(name), fields, where=name, file=file)
                for name, fields in SECTIONS.items() if name != "simulation"}
    sections["simulation"] = (parse_section(data["simulation"], SIMULATION_FIELDS,
                                            where="simulation", file=file)
                              if "simulation" in data else None)
    noise = sections["noise"]
    if noise["snr"] is not None and noise["read_noise_dn"] is not None:
        raise UserError("give snr or read_noise_dn, not both", file=file, field="noise.snr")
    raw_vanes = data.get("vane", list(DEFAULT_VANES) if "simulation" not in data else [])
    if not isinstance(raw_vanes, list):
        raise UserError("must be an array of tables [[vane]]", file=file, field="vane")
    vanes = tuple(parse_section(v, VANE_FIELDS, where=f"vane[{i}]", file=file)
                  for i, v in enumerate(raw_vanes))
    if "simulation" not in data and len(vanes) != 2:
        raise UserError("a parametric scene needs exactly two [[vane]] tables (A, then B)",
                        file=file, field="vane", value=len(vanes))
    return SceneConfig(sections=sections, vanes=vanes, file=None if file is None else Path(file))


def load_scene(path: str | Path) -> SceneConfig:
    """Read and validate a scene TOML (see ``docs/tracking.md`` for every key)."""
    return parse_scene(load_toml(path), file=path)


def renderer_for(config: SceneConfig) -> tuple[Renderer, np.random.Generator]:
    """The :class:`Renderer` and seeded generator a scene file describes."""
    cam, ph, nz = (config.sections[k] for k in ("camera", "photometry", "noise"))
    photometry = Photometry(background_dn=ph["background_dn"], contrast_dn=ph["contrast_dn"],
                            polarity=ph["polarity"],
                            gradient_dn_per_px=tuple(float(v) for v in ph["gradient_dn_per_px"]),
                            vignetting=ph["vignetting"], vane_contrast_dn=ph["vane_contrast_dn"])
    gain = nz["gain_e_per_dn"] or None
    if nz["snr"] is not None:
        noise = Noise.for_snr(nz["snr"], photometry=photometry, gain_e_per_dn=gain, shot=nz["shot"])
    else:
        noise = Noise(gain_e_per_dn=gain, read_noise_dn=nz["read_noise_dn"] or 0.0, shot=nz["shot"])
    optics = Optics(psf_sigma_px=cam["psf_sigma_px"], exposure_s=cam["exposure_s"],
                    subsamples=cam["subsamples"])
    sim = config.sections["simulation"]
    width = sim["filament_width_px"] if sim else config.sections["filament"]["width_px"]
    renderer = Renderer((cam["height_px"], cam["width_px"]), width_px=width, optics=optics,
                        photometry=photometry, noise=noise, bit_depth=cam["bit_depth"])
    return renderer, np.random.default_rng(nz["seed"])


def parametric_scene(config: SceneConfig) -> ParametricScene:
    """Build the :class:`ParametricScene` of a scene file and check it over its frames."""
    cam, fil, tr = (config.sections[k] for k in ("camera", "filament", "traverse"))
    vanes = tuple(VaneBlade(pivot_px=tuple(map(float, v["pivot_px"])), omega_rad_s=v["omega_rad_s"],
                            hub_px=v["hub_px"], tip_px=v["tip_px"], half_width_px=v["half_width_px"],
                            tip_bevel_px=v["tip_bevel_px"])
                  for v in config.vanes)
    for i, v in enumerate(vanes):
        if not v.tip_px > v.hub_px:
            raise UserError("tip_px must exceed hub_px", file=config.file, field=f"vane[{i}].tip_px",
                            value=v.tip_px)
    try:
        scene = ParametricScene((cam["height_px"], cam["width_px"]), width_px=fil["width_px"],
                                rail_y_px=fil["rail_y_px"], guide_px=tuple(fil["guide_px"]),
                                bottom_y_px=fil["bottom_y_px"], bottom_follow=fil["bottom_follow"],
                                bend_px=fil["bend_px"],
                                vanes=vanes if tr["profile"] == "vanes" else (), release_s=tr["release_s"],
                                no_contact_s=tr["no_contact_s"], profile=tr["profile"],
                                reverse_x_px=tr["reverse_x_px"], speed_px_s=tr["speed_px_s"],
                                reversal_s=tr["reversal_s"],
                                vanes_visible=tr["vanes_visible"])
        half = 0.5 * cam["exposure_s"]
        scene.check(cam["t0_s"] - half, cam["t0_s"] + (cam["n_frames"] - 1) / cam["fps_hz"] + half)
    except UserError as err:
        raise _in_file(err, config.file) from err
    return scene


def _in_file(err: UserError, file: Path | None) -> UserError:
    """The same error, naming the scene file when it names no file itself."""
    if err.file is not None or file is None:
        return err
    if err.has_value:
        return UserError(err.reason, file=file, field=err.field, value=err.value)
    return UserError(err.reason, file=file, field=err.field)


# -- footage from a simulation ---------------------------------------------------------

def _polyline_distance(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray]:
    """Exact smallest distance between polylines `a` (m, 2) and `b` (n, 2) and the point of `a`.

    0 where they cross. The minimum over vertex-to-segment distances both ways
    is exact for non-crossing polylines.
    """
    def vertex_segment(p, q):  # distances from points p (k, 2) to segments of q
        s0, e = q[:-1], np.diff(q, axis=0)
        ee = np.maximum(np.einsum("ij,ij->i", e, e), 1e-300)
        rel = p[:, None, :] - s0[None, :, :]
        f = np.clip(np.einsum("kij,ij->ki", rel, e) / ee, 0.0, 1.0)
        foot = s0[None] + f[..., None] * e[None]
        return np.hypot(*(p[:, None, :] - foot).transpose(2, 0, 1)), foot

    d_ab, foot_ab = vertex_segment(a, b)   # a's vertices to b's segments
    d_ba, _ = vertex_segment(b, a)         # b's vertices to a's segments
    i, j = np.unravel_index(np.argmin(d_ab), d_ab.shape)
    best, point = float(d_ab[i, j]), a[i]
    k, m = np.unravel_index(np.argmin(d_ba), d_ba.shape)
    if d_ba[k, m] < best:
        s0, e = a[m], a[m + 1] - a[m]
        f = float(np.clip((b[k] - s0) @ e / max(e @ e, 1e-300), 0.0, 1.0))
        best, point = float(d_ba[k, m]), s0 + f * e
    # crossings: segments of a against segments of b
    p, r = a[:-1, None, :], np.diff(a, axis=0)[:, None, :]
    q, s = b[None, :-1, :], np.diff(b, axis=0)[None, :, :]
    den = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]
    qp = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[..., 0] * s[..., 1] - qp[..., 1] * s[..., 0]) / den
        u = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / den
    cross = (den != 0) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    if cross.any():
        ii, jj = np.argwhere(cross)[0]
        return 0.0, a[ii] + t[ii, jj] * np.diff(a, axis=0)[ii]
    return best, point


def _hermite(p0, m0, p1, m1, length, xi):
    """Cubic Hermite points between two ANCF nodes; xi (k,) in [0, 1] -> (k, 3)."""
    xi = xi[:, None]
    h00 = 2 * xi**3 - 3 * xi**2 + 1
    h10 = xi**3 - 2 * xi**2 + xi
    h01 = -2 * xi**3 + 3 * xi**2
    h11 = xi**3 - xi**2
    return h00 * p0 + h10 * length * m0 + h01 * p1 + h11 * length * m1


class SimulationScene:
    """Geometry of a ``filwind simulate`` output folder seen through a camera.

    Parameters
    ----------
    folder : path-like
        Simulation output: ``nodes`` table (``simulator.schema.NODES``),
        ``summary.json`` (``model.element_length_m``; ``traverse`` for vanes)
        and optionally the ``vanes`` table (``simulator.schema.VANES``).
    calibration : tracking.calibration.Calibration
        Projects world points [m] to pixels (any kind with ``project``).
    shape : (height, width)
    width_px, vane_width_px : float
        Drawn filament and blade widths [px].
    time_offset_s : float
        Simulation time = frame time + offset [s].

    Notes
    -----
    * The centreline between two output nodes is the ANCF cubic Hermite
      curve of their positions and slopes ``r'`` over the reference length
      between them (``element_length_m`` times the node-number difference),
      sampled at about one point per pixel after projection.
    * Between output instants positions, slopes and vane angles are
      interpolated linearly in time; frames outside the simulated interval
      are refused.
    * A blade is its rotor-frame outline (``summary.json["traverse"]``)
      placed at the recorded vane angle, projected, and drawn as a thick
      polyline of ``vane_width_px``. Without a vanes table or a
      ``traverse`` description no vanes are drawn or reported.
    * Vane truth is image geometry: ``gap_px`` is the exact smallest distance
      between the projected blade polyline and the projected centreline
      polyline (0 where they cross) minus half of each drawn width, ``x_px,
      y_px`` the blade point where it is reached; events are its sign changes
      located by linear interpolation on a grid of ten instants per frame
      period (``t_err_s`` is that grid step).
    """

    def __init__(self, folder: str | Path, *, calibration: Any, shape: tuple[int, int],
                 width_px: float, vane_width_px: float, time_offset_s: float = 0.0) -> None:
        from filwind._io import read_json, read_table

        self.folder = Path(folder)
        self.shape = shape
        self.calibration = calibration
        self.width_px = float(width_px)
        self.vane_width_px = float(vane_width_px)
        self.offset = float(time_offset_s)
        cols = ("t_s", "node", "x_m", "y_m", "z_m", "rx_x", "rx_y", "rx_z")
        nodes = read_table(self.folder / "nodes", columns=cols).sort_values(["t_s", "node"])
        summary_path = self.folder / "summary.json"
        summary = read_json(summary_path)
        try:
            self.element_length = float(summary["model"]["element_length_m"])
        except (KeyError, TypeError, ValueError) as err:
            raise UserError("needs model.element_length_m", file=summary_path,
                            field="model.element_length_m") from err
        self.t = np.unique(nodes["t_s"].to_numpy())
        self.node_ids = np.unique(nodes["node"].to_numpy())
        n_t, n_n = len(self.t), len(self.node_ids)
        if len(nodes) != n_t * n_n or n_t < 1 or n_n < 2:
            raise UserError("needs the same >= 2 nodes at every output instant", file=self.folder / "nodes")
        data = nodes[list(cols[2:])].to_numpy().reshape(n_t, n_n, 6)
        self.pos, self.slope = data[..., :3], data[..., 3:]
        self.vane_keys: list[tuple[str, int]] = []
        self._vanes = self._read_vanes(summary.get("traverse"))

    def _read_vanes(self, traverse: Any) -> dict:
        from filwind._io import read_table

        path = self.folder / "vanes"
        if traverse is None or not (path.with_suffix(".parquet").exists() or path.with_suffix(".csv").exists()):
            return {}
        cols = ("t_s", "rotor", "vane", "theta_rad", "pivot_x_m", "pivot_y_m", "pivot_z_m")
        table = read_table(path, columns=cols)
        rotors = traverse.get("rotors", {}) if isinstance(traverse, dict) else {}
        out = {}
        for (rotor, vane), rows in table.groupby(["rotor", "vane"], sort=True):
            spec = rotors.get(str(rotor))
            outline = spec.get("blade_outline_uw_m") if isinstance(spec, dict) else None
            if outline is None:
                outline = traverse.get("blade_outline_uw_m")
            if outline is None:
                continue
            rows = rows.sort_values("t_s")
            key = (str(rotor), int(vane))
            self.vane_keys.append(key)
            out[key] = (rows["t_s"].to_numpy(), np.unwrap(rows["theta_rad"].to_numpy()),
                        rows[["pivot_x_m", "pivot_y_m", "pivot_z_m"]].to_numpy(),
                        np.asarray(outline, float))
        return out

    def check(self, t_first: float, t_last: float) -> None:
        """Refuse a window [s] (frame times, exposure included) the simulation does not cover."""
        self._sim_time(t_first)
        self._sim_time(t_last)

    def _sim_time(self, t_s: float) -> float:
        ts = t_s + self.offset
        if not self.t[0] - 1e-12 <= ts <= self.t[-1] + 1e-12:
            raise UserError(f"frame time {t_s:.6g} s + offset {self.offset:.6g} s is outside the "
                            f"simulated interval [{self.t[0]:.6g}, {self.t[-1]:.6g}] s",
                            file=self.folder, field="camera.t0_s")
        return ts

    def _state(self, ts: float) -> tuple[np.ndarray, np.ndarray]:
        i = int(np.clip(np.searchsorted(self.t, ts) - 1, 0, max(len(self.t) - 2, 0)))
        if len(self.t) == 1:
            return self.pos[0], self.slope[0]
        f = (ts - self.t[i]) / (self.t[i + 1] - self.t[i])
        return ((1 - f) * self.pos[i] + f * self.pos[i + 1],
                (1 - f) * self.slope[i] + f * self.slope[i + 1])

    def centreline_m(self, t_s: float) -> np.ndarray:
        """World centreline at frame time `t_s`, shape (n, 3) [m], from node 1 on."""
        pos, slope = self._state(self._sim_time(t_s))
        px = self._project(pos, "filament")
        parts = []
        for k in range(len(pos) - 1):
            length = self.element_length * float(self.node_ids[k + 1] - self.node_ids[k])
            n_sub = int(np.clip(np.ceil(np.hypot(*(px[k + 1] - px[k]))), 4, 2000))
            xi = np.arange(n_sub) / n_sub
            parts.append(_hermite(pos[k], slope[k], pos[k + 1], slope[k + 1], length, xi))
        parts.append(pos[-1:])
        return np.vstack(parts)

    def _project(self, xyz: np.ndarray, what: str) -> np.ndarray:
        px = self.calibration.project(xyz)
        if not np.all(np.isfinite(px)):
            raise UserError(f"part of the {what} is behind the camera", field="simulation.calibration",
                            value=self.calibration.kind)
        return px

    def centreline(self, t_s: float) -> np.ndarray:
        """Projected centreline, shape (n, 2) [px]."""
        return self._project(self.centreline_m(t_s), "filament")

    def _blades(self, t_s: float) -> list[np.ndarray]:
        ts = self._sim_time(t_s)
        out = []
        for key in self.vane_keys:
            tv, theta, pivot, uw = self._vanes[key]
            phi = float(np.interp(ts, tv, theta))
            c, s = math.cos(phi), math.sin(phi)
            p0 = pivot[int(np.clip(np.searchsorted(tv, ts), 0, len(tv) - 1))]
            world = p0 + np.column_stack([uw[:, 0] * c - uw[:, 1] * s, uw[:, 0] * s + uw[:, 1] * c,
                                          np.zeros(len(uw))])
            out.append(self._project(world, "vane blades"))
        return out

    def geometry(self, t_s: float) -> SceneGeometry:
        parts = []
        half = 0.5 * self.vane_width_px
        for blade in self._blades(t_s):
            for a, b in zip(blade[:-1], blade[1:]):
                e = b - a
                ln = math.hypot(*e)
                if ln > 1e-9:
                    n = np.array([-e[1], e[0]]) / ln * half
                    parts.append(np.array([a + n, b + n, b - n, a - n]))
        return SceneGeometry(filaments=(self.centreline(t_s),), vanes=tuple(parts))

    def vane_truth(self, t_s: float) -> list[dict]:
        blades = self._blades(t_s)
        if not blades:
            return []
        line = self.centreline(t_s)
        rows = []
        for k, blade in enumerate(blades):
            dist, near = _polyline_distance(blade, line)
            gap = dist - 0.5 * (self.width_px + self.vane_width_px)
            d = blade[-1] - blade[0]
            rows.append({"vane": k, "theta_rad": math.atan2(d[1], d[0]), "x_px": float(near[0]),
                         "y_px": float(near[1]), "gap_px": gap, "contact": gap <= 0})
        return rows

    def events_between(self, t_first: float, t_last: float, fps_hz: float) -> list[dict]:
        """Contact transitions from the sign of the image gap (see the class notes).

        The gap is sampled once per frame period, and ten times per period in
        the periods where it changes sign or comes within 2 px of zero.
        """
        if not self.vane_keys:
            return []
        coarse = np.arange(t_first, t_last + 0.5 / fps_hz, 1.0 / fps_hz)
        coarse = coarse[coarse <= t_last + 1e-12]

        def gaps(ts):
            return np.array([[r["gap_px"] for r in self.vane_truth(float(t))] for t in ts])

        g_coarse = gaps(coarse)
        step = 0.1 / fps_hz
        out = []
        for i in range(len(coarse) - 1):
            g0, g1 = g_coarse[i], g_coarse[i + 1]
            near = ((g0 > 0) != (g1 > 0)) | (np.minimum(np.abs(g0), np.abs(g1)) < 2.0)
            if not near.any():
                continue
            fine = coarse[i] + step * np.arange(11)
            g = gaps(fine)
            for k in np.nonzero(near)[0]:
                for j in np.nonzero((g[:-1, k] > 0) != (g[1:, k] > 0))[0]:
                    t_cross = fine[j] + step * g[j, k] / (g[j, k] - g[j + 1, k])
                    kind = "contact_start" if g[j, k] > 0 else "contact_end"
                    out.append({"vane": int(k), "kind": kind, "t_s": float(t_cross),
                                "t_err_s": step})
        return sorted(out, key=lambda e: e["t_s"])

    def describe(self) -> dict:
        return {"kind": "simulation", "folder": str(self.folder), "time_offset_s": self.offset,
                "element_length_m": self.element_length, "n_nodes": len(self.node_ids),
                "sim_interval_s": [float(self.t[0]), float(self.t[-1])],
                "vanes": [{"vane": k, "rotor": r, "rotor_vane": v}
                          for k, (r, v) in enumerate(self.vane_keys)],
                "calibration": self.calibration.to_dict(),
                "definitions": {
                    "centreline": "exposure-midpoint geometry: the ANCF Hermite centreline at "
                                  "simulation time t_s + time_offset_s, projected, resampled "
                                  "along arc length",
                    "gap_px": "smallest image distance between projected blade and centreline "
                              "minus half the filament and half the blade width",
                    "vane_x_px_y_px": "blade point where that distance is reached",
                    "theta_rad": "image direction of the projected blade, first to last "
                                 "outline point, from +x toward +y",
                    "events": "gap sign changes, t_err_s = search step (0.1 frame)"}}


# -- writing footage and truth -----------------------------------------------------------

class FootageWriter:
    """Base of the footage writers (registry :data:`FOOTAGE_WRITERS`).

    A writer is created with the target folder and the frame geometry,
    receives frames in order with :meth:`write` and returns from
    :meth:`close` the name of the footage path inside the folder (the folder
    itself for image sequences); :meth:`close` may be called without any
    frame written. ``max_bits`` is the deepest data the container stores
    losslessly; ``resumable`` says whether frames already on disk survive a
    new writer on the same folder (separate files do, containers do not).
    """

    name = ""
    max_bits = 16
    resumable = True  # frames are separate files: an interrupted run can continue

    def __init__(self, folder: Path, *, n_frames: int, fps_hz: float, t0_s: float,
                 exposure_s: float, shot: str, layout: str) -> None:
        self.folder, self.n_frames, self.fps_hz, self.t0_s = folder, n_frames, fps_hz, t0_s
        self.exposure_s, self.shot, self.layout = exposure_s, shot, layout

    def write(self, index: int, image: np.ndarray) -> None:
        raise NotImplementedError

    def close(self) -> str:
        return "."


class _TiffFolderWriter(FootageWriter):
    name = "tiff"

    def write(self, index: int, image: np.ndarray) -> None:
        import tifffile

        tifffile.imwrite(self.folder / f"frame_{index:06d}.tif", image)


class _PngFolderWriter(FootageWriter):
    name = "png"

    def write(self, index: int, image: np.ndarray) -> None:
        if not cv2.imwrite(str(self.folder / f"frame_{index:06d}.png"), image):
            raise UserError("OpenCV could not write the frame", file=self.folder)


class _TiffStackWriter(FootageWriter):
    name = "tiff-stack"
    resumable = False

    def write(self, index: int, image: np.ndarray) -> None:
        import tifffile

        if index == 0:
            self._tif = tifffile.TiffWriter(self.folder / "footage.tif", bigtiff=True)
        self._tif.write(image, contiguous=True)

    def close(self) -> str:
        if hasattr(self, "_tif"):
            self._tif.close()
        return "footage.tif"


class _AviWriter(FootageWriter):
    """Lossless FFV1 in AVI, 8-bit grey, at a 25 fps *playback* rate.

    FFmpeg's AVI muxer cannot time-stamp 4000 fps; high-speed camera exports
    likewise store a playback rate, and the recording rate is in the sidecar.
    """

    name = "avi"
    max_bits = 8
    resumable = False

    def write(self, index: int, image: np.ndarray) -> None:
        if index == 0:
            h, w = image.shape
            self._vw = cv2.VideoWriter(str(self.folder / "footage.avi"),
                                       cv2.VideoWriter_fourcc(*"FFV1"), 25.0, (w, h),
                                       isColor=False)
            if not self._vw.isOpened():
                raise UserError("OpenCV cannot write FFV1 AVI here", file=self.folder)
        self._vw.write(image)

    def close(self) -> str:
        if hasattr(self, "_vw"):
            self._vw.release()
        return "footage.avi"


class _HxlinkWriter(FootageWriter):
    """NAC HXLink BMP export: ``{shot}_{k:08d}.bmp`` (k from 0) and ``{shot}_bmp.txt``."""

    name = "hxlink"
    max_bits = 8

    def __init__(self, folder: Path, **options: Any) -> None:
        super().__init__(folder, **options)
        top = self.t0_s * self.fps_hz
        if abs(top - round(top)) > 1e-6:
            raise UserError("HXLink footage needs camera.t0_s to be a whole number of frame "
                            "periods (times are frame / rate from the trigger)",
                            field="camera.t0_s", value=self.t0_s)
        self.top = int(round(top))

    def write(self, index: int, image: np.ndarray) -> None:
        if not cv2.imwrite(str(self.folder / f"{self.shot}_{index:08d}.bmp"), image):
            raise UserError("OpenCV could not write the frame", file=self.folder)

    def close(self) -> str:
        (self.folder / f"{self.shot}_bmp.txt").write_text(hxlink_header(
            top_frame=self.top, bottom_frame=self.top + self.n_frames - 1, fps_hz=self.fps_hz,
            exposure_s=self.exposure_s, layout=self.layout))
        return "."


def hxlink_header(*, top_frame: int, bottom_frame: int, fps_hz: float, exposure_s: float,
                  layout: str = "original", camera: str = "GX-3") -> str:
    """Text of a ``{shot}_bmp.txt`` header in the original or BatchConv2 layout.

    The original layout carries the frame range as ``Top Frame`` /
    ``Bottom Frame`` rows with times relative to the trigger printed to 1 us
    (no explicit rate line, as in the archived exports); the BatchConv2 layout
    has ``TopFrame``/``BottomFrame``/``Frame_Rate`` keys and a deliberately
    wrong ``[CONV_PARAM]`` time block, as BatchConv2 copies it from a template.
    """
    n = bottom_frame - top_frame + 1
    if layout == "batchconv2":
        speed = 1.0 / exposure_s / 1000.0 if exposure_s > 0 else 0.0
        return "\n".join([
            "[HEADER]", f"Type: {camera}", f"TopFrame: {top_frame}", f"BottomFrame: {bottom_frame}",
            f"Frame_Rate: {fps_hz:g}", f"Frame_SRC_Rate: {fps_hz:g}",
            f"Shutter_SRC_Speed: {speed:g}k" if speed else "Shutter_SRC_Speed: OPEN",
            "Color_Bit: 8", "", "[CONV_PARAM]", "BEGIN_TIME=+0.280000", "END_TIME=+0.340000", ""])
    exposure_us = exposure_s * 1e6
    lines = ["[Camera Information]", f"Camera Type: {camera}", "", "[Recording Information]",
             f"Frames: {n}", f"ShutterSpeed: OPEN({exposure_us:.1f}us)", "TriggerSelect: CENTER",
             "", "[File Information]", "File Format: BMP",
             f"Top Frame,{top_frame:+d},{0:08d},{top_frame / fps_hz:+.6f}",
             f"Bottom Frame,{bottom_frame:+d},{n - 1:08d},{bottom_frame / fps_hz:+.6f}", ""]
    return "\n".join(lines)


FOOTAGE_WRITERS: Mapping[str, type[FootageWriter]] = {
    c.name: c for c in (_TiffFolderWriter, _PngFolderWriter, _TiffStackWriter, _AviWriter,
                        _HxlinkWriter)
}


def _render_settings(renderer: Renderer) -> dict:
    """The renderer's settings as plain data (summary, resume key)."""
    nz, ph = renderer.noise, renderer.photometry
    sigma_bg = float(noise_std(ph.background_dn, nz))
    return {"width_px": renderer.shape[1], "height_px": renderer.shape[0],
            "filament_width_px": renderer.width_px, "bit_depth": renderer.bit_depth,
            "psf_sigma_px": renderer.optics.psf_sigma_px, "exposure_s": renderer.optics.exposure_s,
            "subsamples": renderer.optics.subsamples, "segment_px": renderer.segment_px,
            "photometry": {k: getattr(ph, k) for k in ("background_dn", "contrast_dn", "polarity",
                                                       "gradient_dn_per_px", "vignetting",
                                                       "vane_contrast_dn")},
            "noise": {"gain_e_per_dn": nz.gain_e_per_dn, "read_noise_dn": nz.read_noise_dn,
                      "shot": nz.shot, "sigma_background_dn": sigma_bg,
                      "snr": ph.contrast_dn / sigma_bg if sigma_bg > 0 else None,
                      "snr_definition": "contrast_dn / noise std at background_dn"}}


def _table(df: Any, columns: tuple[str, ...]) -> Any:
    """`df` with exactly `columns` (missing ones empty) and int64 frame numbers."""
    df = df.reindex(columns=list(columns))
    if "frame" in df:
        df["frame"] = df["frame"].astype(np.int64)
    return df


def _concat_chunks(folder: Path, name: str, columns: tuple[str, ...]) -> Any:
    import pandas as pd

    parts = [pd.read_parquet(p) for p in sorted(folder.glob(f"*_{name}.parquet"))]
    parts = [p for p in parts if len(p)]
    return _table(pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(), columns)


@dataclass(frozen=True)
class SynthResult:
    """What :func:`write_synthetic` produced.

    Attributes
    ----------
    status : {"ok", "failed"}
    message : str
    footage : Path
        The footage path to give :func:`tracking.open_footage`.
    truth : Path
        Folder of the truth tables and ``summary.json``.
    n_frames : int
        Frames written.
    n_centreline_points : int
        Truth centreline rows written.
    wall_s : float
        Wall time [s].
    resumed_from : int
        First frame rendered by this call (0 unless an interrupted run resumed).
    """

    status: str
    message: str
    footage: Path
    truth: Path
    n_frames: int
    n_centreline_points: int
    wall_s: float
    resumed_from: int = 0


def _truth_points(line: np.ndarray, spacing: float, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Points every `spacing` px of arc length inside the image, and their arc length."""
    height, width = shape
    inside = ((line[:, 0] >= -0.5) & (line[:, 0] <= width - 0.5)
              & (line[:, 1] >= -0.5) & (line[:, 1] <= height - 0.5))
    if inside.sum() < 2:
        return np.zeros((0, 2)), np.zeros(0)
    idx = np.nonzero(inside)[0]
    part = line[idx[0]:idx[-1] + 1]
    seg = np.hypot(*np.diff(part, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    stations = np.arange(0.0, s[-1] + 1e-9, spacing)
    pts = np.column_stack([np.interp(stations, s, part[:, 0]), np.interp(stations, s, part[:, 1])])
    return pts, stations


def write_synthetic(scene: Any, renderer: Renderer, out_dir: str | Path, *, n_frames: int,
                    fps_hz: float, t0_s: float, rng: np.random.Generator, fmt: str = "tiff",
                    calibration: Any = None, truth_spacing_px: float = 1.0,
                    shot: str = "synthetic", hxlink_layout: str = "original",
                    extra_summary: Mapping[str, Any] | None = None,
                    progress: bool = False, chunk_frames: int = 256) -> SynthResult:
    """Render `n_frames` of `scene` into ``out_dir/footage`` and ``out_dir/truth``.

    Parameters
    ----------
    scene : ParametricScene or SimulationScene
        Anything with ``geometry(t)``, ``centreline(t)``, ``vane_truth(t)``,
        ``events_between(t0, t1, fps)``, ``check(t0, t1)`` (raise
        :class:`~filwind.UserError` when the scene cannot cover the
        exposure window) and ``describe()``.
    renderer : Renderer
    out_dir : path-like
    n_frames : int
    fps_hz, t0_s : float
        Frame rate [Hz] and mid-exposure time of frame 0 [s]; frame ``k`` is
        stamped ``t0_s + k / fps_hz``.
    rng : numpy.random.Generator
        Noise source: one number is drawn from it, and frame ``k`` uses
        ``default_rng([that, k])``, so every frame can be re-rendered alone.
    fmt : str
        A :data:`FOOTAGE_WRITERS` name.
    calibration : Calibration, optional
        Gives ``x_m, y_m`` (plane coordinates) and ``gap_m``; copied into the
        footage folder and named in the sidecar. Without it those columns are
        NaN.
    truth_spacing_px : float
        Arc-length spacing of the truth centreline points [px].
    shot, hxlink_layout : str
        HXLink file names and header layout.
    extra_summary : mapping, optional
        Added to ``truth/summary.json`` (e.g. the resolved scene file).
    progress : bool
        Show a tqdm progress bar.
    chunk_frames : int
        Frames per truth chunk (the resume granularity).

    Returns
    -------
    SynthResult

    Notes
    -----
    Frames stream into ``out_dir/.footage.partial`` and the truth into
    ``truth/.partial`` chunks of `chunk_frames`, so memory is bounded for any
    `n_frames`. Each output (the footage folder, each table, the summary)
    appears under its final name only when complete; an existing ``footage``
    folder is replaced at the end. **Resumable:** an interrupted run of the
    same scene, settings and seed (checked by a hash) continues after its last
    complete chunk, for the per-frame formats (tiff, png, hxlink); every frame
    is rendered from its own generator, so the result equals an uninterrupted
    run. TIFF-stack and AVI containers restart from frame 0.
    """
    import hashlib
    import json
    import os
    import shutil
    import tempfile
    import time

    import pandas as pd
    import pyarrow.parquet as pq
    import tomli_w

    from filwind import __version__
    from filwind._io import atomic_path, to_jsonable, write_json, write_table

    from .calibration import save_calibration
    from .schema import CENTRELINE, EVENTS, FRAMES, VANES

    if fmt not in FOOTAGE_WRITERS:
        raise UserError(f"must be one of {sorted(FOOTAGE_WRITERS)}", field="output.format", value=fmt)
    writer_cls = FOOTAGE_WRITERS[fmt]
    if renderer.bit_depth > writer_cls.max_bits:
        raise UserError(f"{fmt} stores at most {writer_cls.max_bits}-bit frames; set "
                        f"camera.bit_depth <= {writer_cls.max_bits} or use tiff",
                        field="camera.bit_depth", value=renderer.bit_depth)
    if not (isinstance(n_frames, int) and n_frames >= 1):
        raise UserError("must be an integer >= 1", field="camera.n_frames", value=n_frames)
    if not (isinstance(chunk_frames, int) and chunk_frames >= 1):
        raise UserError("must be an integer >= 1", field="chunk_frames", value=chunk_frames)
    start = time.perf_counter()
    out = Path(out_dir)
    truth = out / "truth"
    truth.mkdir(parents=True, exist_ok=True)
    half = 0.5 * renderer.optics.exposure_s
    t_last = t0_s + (n_frames - 1) / fps_hz
    scene.check(t0_s - half, t_last + half)
    shape = renderer.shape
    base_seed = int(rng.integers(2**63))
    run_key = hashlib.sha256(json.dumps(to_jsonable({
        "scene": scene.describe(), "render": _render_settings(renderer), "n_frames": n_frames,
        "fps_hz": fps_hz, "t0_s": t0_s, "format": fmt, "seed": base_seed,
        "spacing": truth_spacing_px, "shot": shot, "layout": hxlink_layout, "version": __version__,
        "calibration": None if calibration is None else calibration.to_dict()}),
        sort_keys=True).encode()).hexdigest()
    partial, chunks = out / ".footage.partial", truth / ".partial"
    progress_file = chunks / "progress.json"
    done = 0
    if writer_cls.resumable and progress_file.exists() and partial.is_dir():
        state = json.loads(progress_file.read_text())
        if state.get("key") == run_key:
            done = int(state["frames_done"])
    if done == 0:
        for folder in (partial, chunks):
            if folder.exists():
                shutil.rmtree(folder)
            folder.mkdir(parents=True)
    writer = writer_cls(partial, n_frames=n_frames, fps_hz=fps_hz, t0_s=t0_s,
                        exposure_s=renderer.optics.exposure_s, shot=shot, layout=hxlink_layout)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_frames, initial=done, unit="frame", desc="synth")
    contrast = renderer.photometry.contrast_dn
    try:
        k0 = done
        while k0 < n_frames:
            k1 = min(k0 + chunk_frames, n_frames)
            cl: dict[str, list] = {c: [] for c in CENTRELINE}
            vane_rows: list[dict] = []
            frame_rows: list[dict] = []
            for k in range(k0, k1):
                t = t0_s + k / fps_hz
                frame_rng = np.random.default_rng([base_seed, k])
                writer.write(k, renderer.render(scene.geometry, t, rng=frame_rng))
                pts, s_px = _truth_points(scene.centreline(t), truth_spacing_px, shape)
                n = len(pts)
                xy_m = calibration.pixels_to_plane(pts) if calibration is not None and n \
                    else np.full((n, 2), np.nan)
                for col, val in (("frame", [k] * n), ("t_s", [t] * n), ("point", range(n)),
                                 ("s_px", s_px), ("x_px", pts[:, 0]), ("y_px", pts[:, 1]),
                                 ("x_m", xy_m[:, 0]), ("y_m", xy_m[:, 1]),
                                 ("width_px", [renderer.width_px] * n), ("strength", [contrast] * n)):
                    cl[col].extend(val)
                frame_rows.append({"frame": k, "t_s": t, "status": "ok" if n else "no_filament",
                                   "n_points": n})
                for row in scene.vane_truth(t):
                    scale = (float(calibration.metres_per_pixel([[row["x_px"], row["y_px"]]])[0])
                             if calibration is not None else math.nan)
                    vane_rows.append({"frame": k, "t_s": t, **row, "gap_m": row["gap_px"] * scale})
                if bar is not None:
                    bar.update(1)
            write_table(_table(pd.DataFrame(cl), CENTRELINE), chunks / f"{k0:09d}_centreline")
            write_table(_table(pd.DataFrame(vane_rows), VANES), chunks / f"{k0:09d}_vanes")
            write_table(_table(pd.DataFrame(frame_rows), FRAMES), chunks / f"{k0:09d}_frames")
            write_json({"key": run_key, "frames_done": k1}, progress_file)
            k0 = k1
    finally:
        name = writer.close()
        if bar is not None:
            bar.close()
    frames_df = _concat_chunks(chunks, "frames", FRAMES)
    write_table(frames_df, truth / "frames")
    write_table(_concat_chunks(chunks, "vanes", VANES), truth / "vanes")
    with atomic_path(truth / "centreline.parquet") as tmp_cl:
        with pq.ParquetWriter(tmp_cl, pq.read_schema(chunks / f"{0:09d}_centreline.parquet")) as pw:
            for part in sorted(chunks.glob("*_centreline.parquet")):
                pw.write_table(pq.read_table(part))
    events = scene.events_between(t0_s - half, t_last + half, fps_hz)
    write_table(_table(pd.DataFrame(events), EVENTS), truth / "events")
    sidecar = {"fps_hz": float(fps_hz), "t0_s": float(t0_s), "timestamp": "mid-exposure",
               "bit_depth": renderer.bit_depth, "polarity": renderer.photometry.polarity,
               "vanes_in_view": bool(getattr(scene, "vanes_visible", True) and scene.vane_truth(t0_s)),
               "camera": "filwind synth", "notes": f"synthetic footage, filwind {__version__}"}
    if renderer.optics.exposure_s > 0:
        sidecar["exposure_s"] = renderer.optics.exposure_s
    if calibration is not None:
        save_calibration(calibration, partial / "calibration.toml")
        sidecar["calibration"] = "calibration.toml"
    with atomic_path(partial / "footage.toml") as side_tmp:
        side_tmp.write_text(tomli_w.dumps(sidecar))
    target = out / "footage"
    if target.exists():
        old = Path(tempfile.mkdtemp(prefix=".footage.old.", dir=out))
        os.replace(target, old / "footage")
        os.replace(partial, target)
        shutil.rmtree(old)
    else:
        os.replace(partial, target)
    shutil.rmtree(chunks)
    n_points = int(frames_df["n_points"].sum())
    message = f"rendered {n_frames} frames" + (f" (resumed at frame {done})" if done else "")
    summary = {
        "status": "ok", "message": message, "resumed_from_frame": done,
        "n_frames": n_frames, "n_centreline_points": n_points, "fps_hz": fps_hz, "t0_s": t0_s,
        "footage": str(target / name) if name != "." else str(target), "format": fmt,
        "scene": scene.describe(), "render": _render_settings(renderer),
        "truth_spacing_px": truth_spacing_px,
        "wall_s": time.perf_counter() - start, "version": __version__,
    }
    if extra_summary:
        summary.update(extra_summary)
    write_json(summary, truth / "summary.json")
    footage = Path(summary["footage"])
    return SynthResult(status="ok", message=summary["message"], footage=footage, truth=truth,
                       n_frames=n_frames, n_centreline_points=n_points,
                       wall_s=summary["wall_s"], resumed_from=done)


def synthesize(config: SceneConfig, out_dir: str | Path, *, progress: bool = False) -> SynthResult:
    """Render the footage and truth a scene file describes (``filwind synth``).

    Parameters
    ----------
    config : SceneConfig
        From :func:`load_scene` or :func:`parse_scene`. With a
        ``[simulation]`` section the simulation folder and calibration file
        (paths relative to the scene file) are used, else the parametric
        scene with a scale calibration of ``camera.pixel_size_m``.
    out_dir : path-like
        Receives ``footage/`` and ``truth/``.
    progress : bool
        Show a progress bar.
    """
    from .calibration import ScaleCalibration, load_calibration

    cam = config.sections["camera"]
    renderer, rng = renderer_for(config)
    sim = config.sections["simulation"]
    if sim is not None:
        base = config.file.parent if config.file is not None else Path.cwd()
        calibration = load_calibration(base / sim["calibration"])
        scene: Any = SimulationScene(base / sim["folder"], calibration=calibration,
                                     shape=renderer.shape, width_px=sim["filament_width_px"],
                                     vane_width_px=sim["vane_width_px"],
                                     time_offset_s=sim["time_offset_s"])
    else:
        scene = parametric_scene(config)
        calibration = ScaleCalibration(pixel_size_m=cam["pixel_size_m"])
    resolved = {**config.sections, "vane": list(config.vanes)}
    try:
        return _write_config(scene, renderer, out_dir, config, calibration, rng, resolved, progress)
    except UserError as err:
        raise _in_file(err, config.file) from err


def _write_config(scene, renderer, out_dir, config, calibration, rng, resolved, progress):
    cam, out = config.sections["camera"], config.sections["output"]
    return write_synthetic(scene, renderer, out_dir, n_frames=cam["n_frames"], fps_hz=cam["fps_hz"],
                           t0_s=cam["t0_s"], rng=rng, fmt=out["format"], calibration=calibration,
                           truth_spacing_px=out["truth_spacing_px"], shot=out["shot"],
                           hxlink_layout=out["hxlink_layout"],
                           extra_summary={"scene_file": None if config.file is None else str(config.file),
                                          "resolved_scene": resolved},
                           progress=progress)


def example_scene_toml() -> str:
    """A complete parametric scene file with every key at its default (TOML text)."""
    import tomli_w

    data = {name: {f.name: f.default for f in fields if f.default is not None and f.default is not REQUIRED}
            for name, fields in SECTIONS.items() if name != "simulation"}
    data["vane"] = [{**{f.name: f.default for f in VANE_FIELDS if f.default is not REQUIRED}, **v}
                    for v in DEFAULT_VANES]
    return ("# filwind synth scene: every key with its default; see docs/tracking.md\n"
            + tomli_w.dumps(data))


def render_checkerboard(camera: Any, *, pattern: tuple[int, int], square_m: float,
                        oversample: int = 2, dark_dn: float = 40.0, light_dn: float = 220.0,
                        surround_dn: float = 130.0) -> np.ndarray:
    """A checkerboard calibration view through `camera`, for testing calibrations.

    Parameters
    ----------
    camera : CameraModel
        The (true) camera; its ``image_size`` sets the frame size.
    pattern : (cols, rows)
        Inner corners per row and per column, as for
        :func:`tracking.calibration.calibrate_checkerboard`; the board has one
        more square each way, and inner corner (i, j) is at plane point
        ``(i, j) * square_m``.
    square_m : float
        Side of a square [m].
    oversample : int
        Samples per pixel along each axis (area averaging).
    dark_dn, light_dn, surround_dn : float
        Grey levels of dark squares, light squares and the surroundings [DN].

    Returns
    -------
    ndarray of uint8, shape (height, width)

    Notes
    -----
    Every sample point is undistorted and back-projected onto the board plane
    ``Z = 0`` (the exact inverse of the camera model), so lens distortion
    bends the square edges as a real lens does. No noise, no PSF.
    """
    w, h = camera.image_size
    s = int(oversample)
    if s < 1:
        raise UserError("must be >= 1", field="oversample", value=oversample)
    xs = (np.arange(w * s) + 0.5) / s - 0.5
    ys = (np.arange(h * s) + 0.5) / s - 0.5
    gx, gy = np.meshgrid(xs, ys)
    board = camera.pixels_to_plane(np.column_stack([gx.ravel(), gy.ravel()]))
    with np.errstate(invalid="ignore"):
        i = np.floor(board[:, 0] / square_m + 1.0)
        j = np.floor(board[:, 1] / square_m + 1.0)
        on_board = (i >= 0) & (i <= pattern[0]) & (j >= 0) & (j <= pattern[1])
    value = np.where(on_board, np.where((i + j) % 2 == 0, dark_dn, light_dn), surround_dn)
    img = cv2.resize(value.reshape(h * s, w * s), (w, h), interpolation=cv2.INTER_AREA)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
