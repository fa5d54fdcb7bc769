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
  pixel is ~10x faster than a Poisson draw; ``shot="poisson"`` draws it
  exactly. Fresh noise is drawn for every frame (no reused noise fields).
  **SNR** is defined as ``C_f / sigma_bg`` with ``sigma_bg`` the noise
  standard deviation at the background level ``B``.
* **Quantisation.** Round to the nearest integer and clip to
  ``[0, 2^bit_depth - 1]``; 8-bit frames are ``uint8``, 9-16 bit ``uint16``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import cv2
import numpy as np

from filwind import UserError

__all__ = [
    "SceneGeometry", "Optics", "Photometry", "Noise", "Renderer", "render_frame",
    "line_coverage", "polygon_coverage", "pixel_cdf", "noise_std",
]


@dataclass(frozen=True)
class SceneGeometry:
    """What the camera sees at one instant, in pixels.

    Attributes
    ----------
    filaments : tuple of ndarray of shape (n_i, 2)
        Centreline polylines ``(x_px, y_px)``, ordered along the filament.
    vanes : tuple of ndarray of shape (m_j, 2)
        Convex blade outlines ``(x_px, y_px)``, vertices in order.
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
    seg = np.diff(points, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    keep = np.concatenate([[True], length > 1e-9])
    points, length = points[keep], length[length > 1e-9]
    if len(points) < 2:
        return points
    n_sub = np.maximum(np.ceil(length / max_len).astype(int), 1)
    if np.all(n_sub == 1):
        return points
    frac = np.concatenate([np.arange(k) / k for k in n_sub])
    start = np.repeat(points[:-1], n_sub, axis=0)
    step = np.repeat(np.diff(points, axis=0), n_sub, axis=0)
    return np.vstack([start + frac[:, None] * step, points[-1:]])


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
        Row-major indices of the pixels touched.
    coverage : ndarray of float32, shape (k,)
        Covered fraction of each pixel's area, in [0, 1].
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2 or len(points) < 2:
        raise UserError("a centreline needs shape (n >= 2, 2)", field="points",
                        value=getattr(points, "shape", None))
    if not width_px > 0:
        raise UserError("must be positive", field="width_px", value=width_px)
    height, width = shape
    p = _resample(points, segment_px)
    if len(p) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.float32)
    a, d = p[:-1], np.diff(p, axis=0)
    length = np.hypot(d[:, 0], d[:, 1])
    u = d / length[:, None]
    half_w = 0.5 * width_px
    reach = half_w + 0.75
    mid = a + 0.5 * d
    lo = np.array([-reach - 1, -reach - 1])
    hi = np.array([width + reach, height + reach])
    inside = np.all((mid > lo) & (mid < hi), axis=1)
    if not inside.any():
        return np.zeros(0, np.int64), np.zeros(0, np.float32)
    first = np.zeros(len(a), bool)
    first[0] = True
    last = np.zeros(len(a), bool)
    last[-1] = True
    a, d, length, u, mid, first, last = (v[inside] for v in (a, d, length, u, mid, first, last))
    r = int(math.ceil(0.5 * float(length.max()) + reach))
    off = np.arange(-r, r + 1)
    ox, oy = np.meshgrid(off, off)
    cx = np.rint(mid[:, 0]).astype(np.int64)[:, None] + ox.ravel()[None, :]
    cy = np.rint(mid[:, 1]).astype(np.int64)[:, None] + oy.ravel()[None, :]
    rx = cx - a[:, 0:1]
    ry = cy - a[:, 1:2]
    t = rx * u[:, 0:1] + ry * u[:, 1:2]
    perp = ry * u[:, 0:1] - rx * u[:, 1:2]
    along = t - np.clip(t, 0.0, length[:, None])
    dist = np.hypot(along, perp)
    ok = (dist < reach) & (cx >= 0) & (cx < width) & (cy >= 0) & (cy < height)
    seg = np.nonzero(ok)[0]
    nx, ny = -u[seg, 1], u[seg, 0]
    t, perp, dist = t[ok], np.abs(perp[ok]), dist[ok]
    cov = pixel_cdf(perp + half_w, nx, ny) - pixel_cdf(perp - half_w, nx, ny)
    ux, uy = u[seg, 0], u[seg, 1]
    cap = np.where(first[seg], pixel_cdf(t, ux, uy), 1.0)
    cap = cap * np.where(last[seg], pixel_cdf(length[seg] - t, ux, uy), 1.0)
    cov = cov * cap
    flat = cy[ok] * width + cx[ok]
    # nearest segment wins: sort by (pixel, distance) and keep the first of each pixel
    order = np.lexsort((dist, flat))
    flat, cov = flat[order], cov[order]
    keep = np.concatenate([[True], flat[1:] != flat[:-1]])
    return flat[keep], cov[keep].astype(np.float32)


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
    xs = np.arange(x0, x1, dtype=np.float32)[None, :]
    ys = np.arange(y0, y1, dtype=np.float32)[:, None]
    cov = np.ones((y1 - y0, x1 - x0), np.float32)
    for p, q in zip(poly, np.roll(poly, -1, axis=0)):
        e = q - p
        ln = math.hypot(*e)
        if ln < 1e-12:
            continue
        nx, ny = e[1] / ln, -e[0] / ln  # outward normal of a counter-clockwise (y-down: cw) outline
        dist = (xs - p[0]) * nx + (ys - p[1]) * ny
        edge = np.abs(dist) < 0.75
        if edge.any():
            cov[edge] *= pixel_cdf(-dist[edge], np.float32(nx), np.float32(ny)).astype(np.float32)
        cov[dist >= 0.75] = 0.0
    return (y0, x0), cov


# -- frame renderer ------------------------------------------------------------------

GeometryAt = Callable[[float], SceneGeometry]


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
            for poly in geom.vanes:
                got = polygon_coverage(np.asarray(poly, float) + shift, canvas)
                if got is not None:
                    (y0, x0), patch = got
                    view = van[y0:y0 + patch.shape[0], x0:x0 + patch.shape[1]]
                    view += patch * wgt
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
                out += np.float32(nz.read_noise_dn) * rng.standard_normal(image.shape, np.float32)
            return out
        z = rng.standard_normal(image.shape, dtype=np.float32)
        if nz.gain_e_per_dn is None:
            return image + np.float32(nz.read_noise_dn) * z
        var = np.maximum(image, 0.0) * np.float32(1.0 / nz.gain_e_per_dn) + np.float32(nz.read_noise_dn ** 2)
        return image + np.sqrt(var) * z

    def quantise(self, image: np.ndarray) -> np.ndarray:
        """Round and clip to ``[0, 2^bit_depth - 1]``; return uint8/uint16."""
        top = float(2 ** self.bit_depth - 1)
        return np.clip(np.rint(image), 0.0, top).astype(self.dtype)

    def render(self, geometry_at: GeometryAt, t_s: float, *, rng: np.random.Generator
               ) -> np.ndarray:
        """One frame stamped at mid-exposure time `t_s` [s]: uint8/uint16 (height, width)."""
        return self.quantise(self.add_noise(self.clean(geometry_at, t_s), rng=rng))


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
