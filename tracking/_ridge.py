"""Steger-style sub-pixel ridge (line) points with pixel-integrated kernels.

The filament is a thin line a few pixels wide, brighter or darker than the
background. For every pixel of a region we fit a second-order Taylor model of
the smoothed image from five Gaussian-derivative responses ``r, rx, ry, rxx,
rxy, ryy``; the line normal is the Hessian eigenvector with the most negative
eigenvalue (bright line), and the line point is where the first derivative
along the normal vanishes (Steger 1998, see ``docs/tracking.md``).

Model assumptions
-----------------
* The line profile across the filament is symmetric (bar or Gaussian shape,
  convolved with the optics and motion blur); a nearby vane edge makes it
  asymmetric, which :func:`correct_edge_bias` removes with the shift this
  detector shows on an exact 1-D bar-plus-step profile.
* Pixels integrate the scene over their area (box response), so the kernels
  are Gaussian derivatives integrated over each pixel (differences of erf
  and of Gaussians), which also makes the zeroth/second-order kernels sum to
  exactly one/zero (no DC leak of the second derivative).
* The background varies slowly: a linear gradient adds nothing to the second
  derivatives and shifts a point by ``gradient / |r''|`` (~0.01 px for
  2 counts/px on a 3 px line of 1000 counts).
* Noise is white; the automatic threshold is five times the standard
  deviation of the second-derivative response for that noise, estimated with
  a median absolute deviation of neighbouring-pixel differences.

Coordinates: ``x`` to the right (column), ``y`` down (row), pixel (0, 0) has
its centre at (0, 0), as in :mod:`tracking.schema`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, ClassVar, Mapping

import cv2
import numpy as np
from scipy.spatial import cKDTree
from scipy.special import ndtr

from filwind import UserError

from ._band_kernels import _band_ridges, band_rows
from ._kernels import _extent, _steger_candidates

__all__ = [
    "RidgePoints", "RidgeDetector", "StegerDetector", "DETECTORS",
    "sigma_for_width", "integrated_kernels", "detect_ridges", "choose_polarity", "noise_sigma",
    "correct_edge_bias", "edge_bias", "POLARITIES",
]

POLARITIES = ("auto", "bright", "dark")
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


def sigma_for_width(width_px: float, *, blur_px: float = 0.0) -> float:
    """Smoothing scale for a line of full width `width_px` plus motion blur.

    Steger's condition for a bar profile is ``sigma >= w / (2 sqrt 3)``; we
    use the Fiji rule ``w_eff / (2 sqrt 3) + 0.5`` with ``w_eff = width +
    blur`` (the blur length perpendicular to the filament broadens the
    profile into a flat top; a scale set for the unblurred width loses
    detections at 8 px blur).

    Parameters
    ----------
    width_px : float
        Expected filament width in the image, px (> 0).
    blur_px : float
        Motion-blur length perpendicular to the filament during one exposure,
        px (>= 0).

    Returns
    -------
    float
        sigma in px.
    """
    if not (width_px > 0 and math.isfinite(width_px)):
        raise UserError("must be a positive number of pixels", field="width_px", value=width_px)
    if not (blur_px >= 0 and math.isfinite(blur_px)):
        raise UserError("must be a non-negative number of pixels", field="blur_px", value=blur_px)
    return (width_px + blur_px) / (2.0 * math.sqrt(3.0)) + 0.5


def _kernel_radius(sigma: float) -> int:
    """Radius ``R`` of :func:`integrated_kernels`: the least whose taps, integrating over
    ``[-R - 1/2, R + 1/2]``, cover +-4 sigma."""
    return int(math.ceil(4.0 * sigma - 0.5))


@lru_cache(maxsize=32)
def integrated_kernels(sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel-integrated Gaussian kernels of order 0, 1, 2 for ``cv2.sepFilter2D``.

    ``k_n[m] = integral over [m - 1/2, m + 1/2] of G^(n)(-u) du`` for offsets
    ``m = -R..R``, ``R = ceil(4 sigma - 1/2)`` (the taps reach 4 sigma; a tap
    more changed no accuracy figure of ``filwind bench tracking`` in its fourth
    digit and cost 4-6 % of a band search), i.e. ready for correlation (OpenCV
    filters correlate). ``k0`` sums to 1 (up to the 4-sigma tail, renormalised),
    ``k2`` sums to exactly 0.

    Parameters
    ----------
    sigma : float
        Gaussian scale, px.

    Returns
    -------
    k0, k1, k2 : ndarray, shape (2R+1,), float32
    """
    radius = _kernel_radius(sigma)
    m = np.arange(-radius, radius + 1, dtype=float)
    hi, lo = (m + 0.5) / sigma, (m - 0.5) / sigma
    gauss = lambda z: np.exp(-0.5 * z * z) * _INV_SQRT_2PI / sigma  # noqa: E731
    k0 = ndtr(hi) - ndtr(lo)
    k0 /= k0.sum()
    k1 = gauss(hi) - gauss(lo)  # integral of G' over the pixel
    k2 = (-hi * gauss(hi) - (-lo * gauss(lo))) / sigma  # integral of G''
    k2 -= k2.mean()  # the exact integral telescopes to ~0; remove the tail residue
    # correlation kernel = convolution kernel mirrored: odd kernel changes sign
    return k0.astype(np.float32), (-k1).astype(np.float32), k2.astype(np.float32)


def _responses(image: np.ndarray, sigma: float) -> tuple[np.ndarray, ...]:
    """Smoothed image and its derivatives ``r, rx, ry, rxx, rxy, ryy`` (float32)."""
    k0, k1, k2 = integrated_kernels(float(sigma))
    f = lambda kx, ky: cv2.sepFilter2D(image, cv2.CV_32F, kx, ky,  # noqa: E731
                                        borderType=cv2.BORDER_REFLECT)
    return f(k0, k0), f(k1, k0), f(k0, k1), f(k2, k0), f(k1, k1), f(k0, k2)


def noise_sigma(image: np.ndarray) -> float:
    """Robust white-noise standard deviation from horizontal pixel differences, counts.

    ``1.4826 MAD / sqrt(2)`` of the differences (float32). For 8- and
    16-bit frames the two medians are counted from histograms of the
    integer differences (:func:`_integer_mad`; the same float32 values
    as ``numpy.median``, in ~1/5 of its time).
    """
    if image.shape[1] < 2 or image.shape[0] == 0:
        return 0.0
    if image.dtype in (np.uint8, np.uint16):
        mad = _integer_mad(image)
    else:
        d = np.diff(image.astype(np.float32), axis=1).ravel()
        mad = np.median(np.abs(d - np.median(d)))
    return float(1.4826 * mad / math.sqrt(2.0))


def _integer_mad(image: np.ndarray) -> np.float32:
    """``median(|d - median(d)|)`` of the horizontal differences ``d`` of an unsigned integer image.

    As ``numpy.median`` on the float32 differences: an even count takes
    the mean of the two middle values, so the first median may end in .5;
    doubled, every value is an integer, counted with ``numpy.bincount``.
    """
    top = int(np.iinfo(image.dtype).max)
    d2 = 2 * (np.diff(image.astype(np.int32), axis=1).ravel() + top)  # 2 (d + top) >= 0
    med2 = _middle2(np.bincount(d2, minlength=4 * top + 1))  # 2 (2 median + 2 top)
    dev2 = np.abs(2 * d2 - med2)  # 4 |d - median|
    return np.float32(_middle2(np.bincount(dev2)) / 8.0)


def _middle2(counts: np.ndarray) -> int:
    """Twice the median of the values whose histogram is `counts` (value k counted `counts[k]` times)."""
    n = int(counts.sum())
    cum = np.cumsum(counts)
    lo = int(np.searchsorted(cum, (n - 1) // 2 + 1))  # the ((n-1)//2)-th value, 0-based
    hi = int(np.searchsorted(cum, n // 2 + 1))
    return lo + hi


def _noise_threshold(noise_sigma: float, sigma: float) -> float:
    """Five standard deviations of ``r_nn`` for white noise of `noise_sigma`."""
    return 5.0 * noise_sigma * math.sqrt(3.0 / (16.0 * math.pi)) / sigma**3


@lru_cache(maxsize=1)
def _width_table() -> tuple[np.ndarray, np.ndarray]:
    """``f(z) = -2 z phi(z) / (2 Phi(z) - 1)``, increasing from -1 to 0 (z = h/s)."""
    z = np.linspace(1e-3, 12.0, 4000)
    f = -2.0 * z * np.exp(-0.5 * z * z) * _INV_SQRT_2PI / (2.0 * ndtr(z) - 1.0)
    return f, z


@lru_cache(maxsize=1)
def _width_index(buckets: int = 1024) -> np.ndarray:
    """Per equal bucket of :func:`_width_table`'s ``f`` range, the last entry at or below its start."""
    f, _ = _width_table()
    starts = f[0] + np.arange(buckets + 1) * ((f[-1] - f[0]) / buckets)
    return np.maximum(np.searchsorted(f, starts, "right") - 1, 0).astype(np.int64)


@dataclass(frozen=True, init=False)
class RidgePoints:
    """Sub-pixel line points of one image (or region), unordered.

    Attributes
    ----------
    x, y : ndarray, shape (n,)
        Point position, px (x column, y row; pixel centres at integers).
    nx, ny : ndarray, shape (n,)
        Unit normal of the line at the point (sign arbitrary).
    width : ndarray, shape (n,)
        Equivalent bar width, px: the full width of a bar profile that,
        blurred by the smoothing scale (and `psf_px`), gives the measured
        ratio of second derivative to contrast. Includes motion blur and
        any PSF not given.
    strength : ndarray, shape (n,)
        Bar contrast above the local background (mean of both sides at
        ``+-(width/2 + 2.5 s)``), counts; positive for the detected polarity.
    response : ndarray, shape (n,)
        ``-lambda``: the second derivative across the line, counts/px^2,
        positive.
    polarity : str
        ``"bright"`` or ``"dark"``.
    sigma : float
        Smoothing scale used, px.
    threshold : float
        Response threshold used, counts/px^2.
    """

    x: np.ndarray
    y: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    width: np.ndarray
    strength: np.ndarray
    response: np.ndarray
    polarity: str
    sigma: float
    threshold: float

    def __init__(self, x: np.ndarray, y: np.ndarray, nx: np.ndarray, ny: np.ndarray,
                 width: np.ndarray, strength: np.ndarray, response: np.ndarray, polarity: str,
                 sigma: float, threshold: float) -> None:
        # the fields in the instance dict at once: the frozen dataclass's generated
        # __init__ sets them one by one through object.__setattr__ (~0.4 us more, a
        # few times a frame); assignment still raises
        self.__dict__.update(x=x, y=y, nx=nx, ny=ny, width=width, strength=strength,
                             response=response, polarity=polarity, sigma=sigma,
                             threshold=threshold)

    def __len__(self) -> int:
        return int(self.x.size)

    def shifted(self, dx: float, dy: float) -> "RidgePoints":
        """The same points with `dx`, `dy` px added (region -> frame coordinates)."""
        return RidgePoints(self.x + dx, self.y + dy, self.nx, self.ny, self.width,
                           self.strength, self.response, self.polarity, self.sigma,
                           self.threshold)

    def subset(self, keep: np.ndarray) -> "RidgePoints":
        """The points where boolean/int index `keep` selects."""
        return RidgePoints(self.x[keep], self.y[keep], self.nx[keep], self.ny[keep],
                           self.width[keep], self.strength[keep], self.response[keep],
                           self.polarity, self.sigma, self.threshold)

    @staticmethod
    def concatenate(parts: "list[RidgePoints]", *, polarity: str, sigma: float,
                    threshold: float) -> "RidgePoints":
        """Join point sets found in several regions of one frame."""
        cols = ("x", "y", "nx", "ny", "width", "strength", "response")
        if not parts:
            empty = np.empty(0)
            return RidgePoints(*(empty for _ in cols), polarity, sigma, threshold)
        return RidgePoints(*(np.concatenate([getattr(p, c) for p in parts]) for c in cols),
                           polarity, sigma, threshold)


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of `img` at float positions (clamped to the image)."""
    h, w = img.shape
    x = np.clip(x, 0.0, w - 1.000001)
    y = np.clip(y, 0.0, h - 1.000001)
    x0 = x.astype(np.intp)
    y0 = y.astype(np.intp)
    fx, fy = x - x0, y - y0
    return ((img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx) * (1 - fy)
            + (img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx) * fy)


_NO_MASK = np.zeros((0, 0), dtype=bool)


def _eigen_lam(rxx: np.ndarray, rxy: np.ndarray, ryy: np.ndarray) -> np.ndarray:
    """Most negative eigenvalue of the Hessian ``[[rxx, rxy], [rxy, ryy]]`` per pixel."""
    half_diff = 0.5 * (rxx - ryy)
    return 0.5 * (rxx + ryy) - np.sqrt(half_diff * half_diff + rxy * rxy)


def _candidates_numpy(rx, ry, rxx, rxy, ryy, sign: float, thr: float, mask, edge: int
                      ) -> tuple[np.ndarray, ...]:
    """NumPy twin of :func:`tracking._kernels._steger_candidates` (the reference).

    Returns ``iy, ix, nx, ny, t, lam`` (each (n,)) of the line pixels of a
    region; see the kernel for the arguments (`mask` may be None).
    """
    rx, ry, rxx, rxy, ryy = (sign * v for v in (rx, ry, rxx, rxy, ryy))
    lam = _eigen_lam(rxx, rxy, ryy)
    cand = lam < -thr
    if mask is not None:
        cand &= ~mask
    cand[:edge, :] = cand[-edge:, :] = False
    cand[:, :edge] = cand[:, -edge:] = False
    iy, ix = np.nonzero(cand)
    a, b, c = rxx[iy, ix], rxy[iy, ix], ryy[iy, ix]
    lm = lam[iy, ix]
    # eigenvector of the larger eigenvalue at angle phi; the normal is perpendicular
    phi = 0.5 * np.arctan2(2.0 * b, a - c)
    nx, ny = -np.sin(phi), np.cos(phi)
    t = -(rx[iy, ix] * nx + ry[iy, ix] * ny) / lm
    near = np.abs(t) <= 1.0
    return tuple(v[near] for v in (iy, ix, nx, ny, t, lm))


def _points(image: np.ndarray, *, sigma: float, polarity: str, threshold: float | None,
            known_noise: float | None, psf_px: float, width_px: float,
            mask: np.ndarray | None) -> tuple[RidgePoints, float]:
    """Steger points of one polarity; returns the points and their summed response."""
    img = np.ascontiguousarray(image, dtype=np.float32)
    r, rx, ry, rxx, rxy, ryy = _responses(img, sigma)
    sign = -1.0 if polarity == "dark" else 1.0
    if threshold is None:
        thr = _noise_threshold(noise_sigma(img) if known_noise is None else known_noise, sigma)
        if known_noise is None:  # guard against an underestimated noise
            lam = _eigen_lam(rxx * sign, rxy * sign, ryy * sign)
            neg = -lam[lam < 0]
            if neg.size:
                thr = max(thr, 0.1 * float(np.percentile(neg, 99.9)))
        # floor for noise-free images: float32 rounding of a flat frame is not a line
        thr = max(thr, 1e-4 * float(np.abs(img).max()) / sigma**2)
    else:
        thr = float(threshold)
    # the kernels reach past the image within ~3 sigma of its border, where the
    # reflected extension fakes ridges (e.g. on a background gradient)
    edge = max(int(math.ceil(3.0 * sigma)), 1)
    out = np.empty((6, img.size), dtype=np.float32)
    n = _steger_candidates(rx, ry, rxx, rxy, ryy, sign, thr,
                           _NO_MASK if mask is None else np.ascontiguousarray(mask, dtype=bool),
                           edge, out)
    if n == 0:
        return RidgePoints.concatenate([], polarity=polarity, sigma=sigma, threshold=thr), 0.0
    iy, ix = out[0, :n].astype(np.intp), out[1, :n].astype(np.intp)
    nx, ny, t, lm = out[2, :n], out[3, :n], out[4, :n], out[5, :n]
    if sign < 0:
        r = -r
    # width and contrast from the ratio r''/contrast of a blurred bar
    s2 = sigma * sigma + psf_px * psf_px + 1.0 / 6.0
    s = math.sqrt(s2)
    reach = 0.5 * width_px + 2.5 * s
    x0, y0 = ix + t * nx, iy + t * ny
    centre = _bilinear(r, x0, y0)
    bg = 0.5 * (_bilinear(r, x0 + reach * nx, y0 + reach * ny)
                + _bilinear(r, x0 - reach * nx, y0 - reach * ny))
    contrast = centre - bg
    ratio = np.full(contrast.shape, -1.0)
    pos = contrast > 0
    ratio[pos] = lm[pos] * s2 / contrast[pos]
    ftab, ztab = _width_table()
    z = np.interp(np.clip(ratio, ftab[0], ftab[-1]), ftab, ztab)
    # Taylor residual: for a profile with r''''/r'' = -(3 - z^2)/s^2 at its
    # centre the second-order step returns t = a + k a^3 for a true offset a,
    # k = (3 - z^2) / (3 s^2); inverting it to first order removes the
    # fractional-position dependent error (0.027 px at a = 0.45 otherwise).
    t = t - (3.0 - z * z) / (3.0 * s2) * t**3
    px, py = t * nx, t * ny
    # a little slack so that a line on a pixel boundary is not lost when the
    # correction leaves both neighbours just outside; the duplicates this
    # admits (two pixels, one line point) are removed below
    inside = (np.abs(px) <= 0.55) & (np.abs(py) <= 0.55)
    iy, ix, nx, ny, px, py, lm, z, contrast = (
        v[inside] for v in (iy, ix, nx, ny, px, py, lm, z, contrast))
    x = ix + px
    y = iy + py
    over = (np.abs(px) > 0.5) | (np.abs(py) > 0.5)
    if over.any():
        tree = cKDTree(np.column_stack([x, y]))
        pairs = tree.query_pairs(0.2, output_type="ndarray")
        if pairs.size:
            off = np.maximum(np.abs(px), np.abs(py))
            a, b = pairs[:, 0], pairs[:, 1]
            drop = np.where(off[a] > off[b], a, b)
            keep = np.ones(x.size, dtype=bool)
            keep[drop[over[drop]]] = False
            iy, ix, nx, ny, lm, z, contrast, x, y = (
                v[keep] for v in (iy, ix, nx, ny, lm, z, contrast, x, y))
    width = 2.0 * z * s
    strength = np.maximum(contrast, 0.0) / (2.0 * ndtr(z) - 1.0)
    pts = RidgePoints(x.astype(float), y.astype(float), nx.astype(float), ny.astype(float),
                      width.astype(float), strength.astype(float), (-lm).astype(float),
                      polarity, float(sigma), float(thr))
    return pts, float(np.sum(-lm))


def choose_polarity(image: np.ndarray, *, sigma: float, mask: np.ndarray | None = None,
                    width_px: float = 3.0) -> str:
    """``"bright"`` or ``"dark"``: the polarity with the larger summed line response.

    Both polarities are detected with the automatic threshold; the one whose
    accepted points carry more total ``|lambda|`` wins. A bright step edge
    gives responses of both signs of equal size, so vane edges do not bias
    the choice much; mask the vanes (`mask`) if they are much stronger than
    the filament, or pass the polarity explicitly.
    """
    totals = {}
    for pol in ("bright", "dark"):
        _, totals[pol] = _points(image, sigma=sigma, polarity=pol, threshold=None,
                                 known_noise=None, psf_px=0.0, width_px=width_px, mask=mask)
    return "bright" if totals["bright"] >= totals["dark"] else "dark"


def detect_ridges(image: np.ndarray, *, sigma: float, polarity: str = "auto",
                  threshold: float | None = None, noise_sigma: float | None = None,
                  psf_px: float = 0.0, width_px: float = 3.0,
                  mask: np.ndarray | None = None) -> RidgePoints:
    """Sub-pixel line points of `image` (Steger with pixel-integrated kernels).

    Parameters
    ----------
    image : ndarray, shape (h, w)
        Grey values (any integer or float dtype), counts.
    sigma : float
        Smoothing scale, px; see :func:`sigma_for_width`.
    polarity : {"auto", "bright", "dark"}
        Line brighter or darker than the background; ``"auto"`` picks it with
        :func:`choose_polarity` (decide once per footage, not per frame).
    threshold : float, optional
        Minimum second-derivative response ``-lambda``, counts/px^2. Default:
        ``max(5 sd of the noise response, 1e-4 max|image| / sigma^2)``, and
        at least ``0.1 x`` the 99.9th percentile of the response when the
        noise is estimated from this image.
    noise_sigma : float, optional
        Noise standard deviation, counts; estimated from `image` if omitted.
    psf_px : float
        Known optical blur sigma, px, removed from the width estimate.
    width_px : float
        Expected width, px; sets where the background is sampled.
    mask : ndarray of bool, shape (h, w), optional
        Pixels whose points are rejected (e.g. vanes dilated by ``sigma + 1``).

    Returns
    -------
    RidgePoints
        No points within ``ceil(3 sigma)`` px of the image border (the
        smoothing kernels leave the image there).
    """
    if polarity not in POLARITIES:
        raise UserError(f"must be one of {POLARITIES}", field="polarity", value=polarity)
    if image.ndim != 2:
        raise UserError("image must be 2-D (grey)", field="image", value=image.shape)
    if polarity == "auto":
        polarity = choose_polarity(image, sigma=sigma, mask=mask, width_px=width_px)
    pts, _ = _points(image, sigma=sigma, polarity=polarity, threshold=threshold,
                     known_noise=noise_sigma, psf_px=psf_px, width_px=width_px, mask=mask)
    return pts


def _pixel_step(yc: np.ndarray, edge: float, psf: float) -> np.ndarray:
    """Pixel-integrated unit step at `edge` (bright for y > edge) blurred by `psf`."""
    sp = max(psf, 0.02)
    psi = lambda z: z * ndtr(z) + np.exp(-0.5 * z * z) * _INV_SQRT_2PI  # noqa: E731  int Phi
    return sp * (psi((yc + 0.5 - edge) / sp) - psi((yc - 0.5 - edge) / sp))


def _edge_profiles(yc: np.ndarray, centres: np.ndarray, q: np.ndarray, *, width_px: float,
                   gap_px: float, psf_px: float) -> np.ndarray:
    """The edge model's profiles at rows `yc`, shape (len(yc), len(centres)).

    Column ``b``: a bar of width `width_px` and contrast 1000 centred at
    ``centres[b]`` and a step of ``q[b] * 1000`` at ``width/2 + gap_px``
    beyond it, both blurred by a Gaussian PSF before pixel integration
    (:func:`_pixel_step`).
    """
    y, h = yc[:, None], 0.5 * width_px
    return 1000.0 * (_pixel_step(y, centres - h, psf_px) - _pixel_step(y, centres + h, psf_px)
                     + q * _pixel_step(y, centres + h + gap_px, psf_px))


_TABLE_D = np.arange(0.0, 10.01, 0.5)
_TABLE_Q = np.linspace(-1.5, 1.5, 13)
_PHASES = np.arange(4) / 4.0


@lru_cache(maxsize=8)
def _edge_bias_table(sigma: float, width_px: float, psf_px: float) -> np.ndarray:
    """Mean detector shift, shape (len(_TABLE_D), len(_TABLE_Q)), px towards the edge.

    Computed by running this module's detector on exact 1-D profiles: a bar
    of width `width_px` (contrast 1000) and a step of ``q * 1000`` at
    ``width/2 + D`` from its centre (so ``D`` is the clear gap between the
    filament surface and the edge), both blurred by a Gaussian PSF *before*
    pixel integration, averaged over four sub-pixel phases. The profiles of
    one ``D`` are detected in one image, side by side in blocks of equal
    columns; the points of a block's middle column, which the filters see
    as one profile, are those of that profile alone, and only the rows
    within 2 px of the bar's centre are searched (the mask): the same
    points there as one whole image per profile (tested).
    """
    rows = 2 * int(math.ceil(10.0 + 6.0 * sigma)) + 16
    reach = _kernel_radius(sigma) + 1  # beyond the kernels' radius
    cols = 2 * reach + 1
    yc = np.arange(rows, dtype=float)
    centres = rows / 2.0 - 8.0 + np.tile(_PHASES, _TABLE_Q.size)  # block b: q[b // 4], phase b % 4
    qs = np.repeat(_TABLE_Q, _PHASES.size)
    middle = np.arange(centres.size) * cols + reach
    mask = np.ones((rows, centres.size * cols), dtype=bool)
    for b, c in enumerate(centres):
        mask[int(math.floor(c)) - 2:int(math.ceil(c)) + 3, middle[b]] = False
    out = np.zeros((_TABLE_D.size, _TABLE_Q.size))
    for i, gap in enumerate(_TABLE_D):
        prof = _edge_profiles(yc, centres, qs, width_px=width_px, gap_px=gap, psf_px=psf_px)
        pts, _ = _points(np.repeat(prof, cols, axis=1), sigma=sigma, polarity="bright",
                         threshold=1e-6, known_noise=0.0, psf_px=psf_px, width_px=width_px,
                         mask=mask)
        block = np.rint(pts.x - reach).astype(int) // cols
        shift = pts.y - centres[block]
        near = np.abs(shift) < 1.0
        shifts = _group_medians(block[near], shift[near], centres.size)
        out[i] = shifts.reshape(_TABLE_Q.size, _PHASES.size).mean(axis=1)
    return out


def _group_medians(group: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """``numpy.median`` of the `values` of each group ``0..n-1`` (0 for an empty group).

    One sort instead of a median per group: the middle value, or the mean of
    the two middle values (``(a + b) / 2``, as ``numpy.median``; ``(x + x) / 2
    == x``), of each group's sorted values.
    """
    order = np.lexsort((values, group))
    v = values[order]
    count = np.bincount(group, minlength=n)
    first = np.cumsum(count) - count
    has = count > 0
    lo, hi = (first + (count - 1) // 2)[has], (first + count // 2)[has]
    out = np.zeros(n)
    out[has] = (v[lo] + v[hi]) / 2.0
    return out


def edge_bias(distance_px: np.ndarray, *, width_px: float, edge_ratio: np.ndarray,
              sigma: float, psf_px: float = 0.0) -> np.ndarray:
    """Shift of a line point towards a parallel step edge, px.

    The profile across the line is a bar of full width `width_px` and
    contrast 1 plus a step of height `edge_ratio` (edge contrast / line
    contrast, signed in the detected polarity; > 0 pulls towards the edge) at
    `distance_px` from the line centre, blurred by a Gaussian PSF `psf_px`
    before pixel integration. The shift is what this detector returns on that
    profile (a table computed once per ``sigma, width, psf``, interpolated
    bilinearly; zero beyond 10 px of clear gap or outside ``|q| <= 1.5``,
    where it is below 0.01 px or the model does not apply). Assumes the edge
    is locally parallel to the line and straight over the smoothing length.

    Returns
    -------
    ndarray
        Signed shift, px, positive towards the edge.
    """
    table = _edge_bias_table(float(sigma), float(width_px), float(psf_px))
    gap = np.asarray(distance_px, dtype=float) - 0.5 * width_px
    q = np.asarray(edge_ratio, dtype=float)
    gi = np.clip((gap - _TABLE_D[0]) / (_TABLE_D[1] - _TABLE_D[0]), 0, _TABLE_D.size - 1)
    qi = np.clip((q - _TABLE_Q[0]) / (_TABLE_Q[1] - _TABLE_Q[0]), 0, _TABLE_Q.size - 1)
    i0 = np.minimum(gi.astype(int), _TABLE_D.size - 2)
    j0 = np.minimum(qi.astype(int), _TABLE_Q.size - 2)
    fi, fj = gi - i0, qi - j0
    val = ((table[i0, j0] * (1 - fj) + table[i0, j0 + 1] * fj) * (1 - fi)
           + (table[i0 + 1, j0] * (1 - fj) + table[i0 + 1, j0 + 1] * fj) * fi)
    inside = (gap >= 0) & (gap <= _TABLE_D[-1]) & (np.abs(q) <= _TABLE_Q[-1])
    return np.where(inside, val, 0.0)


def correct_edge_bias(points: RidgePoints, *, edge_distance_px: np.ndarray,
                      edge_dir: tuple[np.ndarray, np.ndarray], edge_ratio: np.ndarray,
                      width_px: float, psf_px: float = 0.0) -> RidgePoints:
    """Remove the pull of a nearby step edge (vane) from line points.

    Parameters
    ----------
    points : RidgePoints
    edge_distance_px : ndarray, shape (n,)
        Distance from each measured point to the edge, px (inf = no edge).
    edge_dir : (ndarray, ndarray), each shape (n,)
        Unit vector from each point towards the edge.
    edge_ratio : ndarray, shape (n,)
        Edge step contrast divided by line contrast, signed as in
        :func:`edge_bias`.
    width_px : float
        Nominal filament width (the measured width is itself disturbed by
        the edge).
    psf_px : float
        Optical blur sigma, px.

    Returns
    -------
    RidgePoints
        Points moved back by the modelled shift along the edge direction
        (two fixed-point passes: the model distance is from the true centre).
    """
    near = np.isfinite(edge_distance_px)
    if not near.any():
        return points
    d = np.asarray(edge_distance_px, dtype=float)[near]
    q = np.asarray(edge_ratio, dtype=float)[near]
    bias = np.zeros_like(d)
    for _ in range(2):
        bias = edge_bias(d + bias, width_px=width_px, edge_ratio=q, sigma=points.sigma,
                         psf_px=psf_px)
    ex, ey = edge_dir[0][near], edge_dir[1][near]
    x, y = points.x.copy(), points.y.copy()
    x[near] -= bias * ex
    y[near] -= bias * ey
    return RidgePoints(x, y, points.nx, points.ny, points.width, points.strength,
                       points.response, points.polarity, points.sigma, points.threshold)


class RidgeDetector:
    """Base class of line-point detectors (registry :data:`DETECTORS`).

    A detector is built once per footage with its options and called per
    region: ``detector(image, mask=...) -> RidgePoints``.
    """

    name: ClassVar[str] = ""

    def __init__(self, *, sigma: float, polarity: str, threshold: float | None,
                 psf_px: float, width_px: float) -> None:
        if polarity not in ("bright", "dark"):
            raise UserError("a detector needs a decided polarity", field="polarity",
                            value=polarity)
        self.sigma, self.polarity, self.threshold = sigma, polarity, threshold
        self.psf_px, self.width_px = psf_px, width_px

    def __call__(self, image: np.ndarray, *, mask: np.ndarray | None = None,
                 noise_sigma: float | None = None) -> RidgePoints:
        raise NotImplementedError

    def band(self, image: np.ndarray, prior_x: np.ndarray, prior_y: np.ndarray, *,
             band_px: float, mask_of: Callable[[tuple[int, int, int, int]], np.ndarray | None],
             noise_sigma: float | None = None, wide_px: float | None = None) -> RidgePoints:
        """Line points near a predicted curve: at least those of the pixels within `band_px` of it.

        This default searches the curve's bounding box grown by `band_px`
        (or `wide_px`) and the kernel reach (a detector may examine fewer
        pixels). After the call, ``band_used`` is the half width examined.

        Parameters
        ----------
        image : ndarray, shape (h, w)
            Grey values, counts.
        prior_x, prior_y : ndarray, shape (m,)
            The predicted curve (ordered vertices), image px.
        band_px : float
            Half width of the band, px.
        mask_of : callable ``(x0, y0, x1, y1) -> ndarray of bool or None``
            The rejected pixels of an image region (shape ``(y1 - y0, x1 - x0)``).
        noise_sigma : float, optional
            As for :meth:`__call__`.
        wide_px : float, optional
            A wider half width, px, used instead when a rejected pixel lies
            within it (next to a blade the filament may be pushed out of a
            narrow band, and the points near a blade matter to it).

        Returns
        -------
        RidgePoints
            Image coordinates.
        """
        self.band_used = max(band_px, wide_px or 0.0)
        lo = (float(np.min(prior_x)), float(np.min(prior_y)))
        hi = (float(np.max(prior_x)), float(np.max(prior_y)))
        box = _band_box(lo, hi, self.band_used + _kernel_radius(self.sigma) + 2, image.shape)
        x0, y0, x1, y1 = box
        pts = self(image[y0:y1, x0:x1], mask=mask_of(box), noise_sigma=noise_sigma)
        return pts.shifted(x0, y0)


@lru_cache(maxsize=8)  # numpy.iinfo costs microseconds, once per frame
def _dtype_bound(dtype: np.dtype) -> float:
    """Largest ``|value|`` an image of `dtype` holds: its integer range, else ``inf``."""
    if np.issubdtype(dtype, np.integer):
        info = np.iinfo(dtype)
        return float(max(info.max, -int(info.min)))
    return math.inf


#: dtypes whose transpose OpenCV computes (others: NumPy's, ~5x slower)
_CV_DTYPES = frozenset(np.dtype(t) for t in (np.uint8, np.int8, np.uint16, np.int16, np.int32,
                                             np.float32, np.float64))


def _transposed(a: np.ndarray) -> np.ndarray:
    """C-contiguous ``a.T`` (the same values)."""
    if a.dtype in _CV_DTYPES:
        return cv2.transpose(a)
    return np.ascontiguousarray(a.T)


def _band_box(lo: tuple[float, float], hi: tuple[float, float], margin_px: float,
              shape: tuple[int, int]) -> tuple[int, int, int, int]:
    """Pixel box ``(x0, y0, x1, y1)`` (end exclusive) of ``lo..hi`` (x, y) grown by `margin_px`, in `shape`."""
    return (max(math.floor(lo[0] - margin_px), 0), max(math.floor(lo[1] - margin_px), 0),
            min(math.ceil(hi[0] + margin_px) + 1, shape[1]),
            min(math.ceil(hi[1] + margin_px) + 1, shape[0]))


@dataclass(frozen=True)
class _BandConstants:
    """Arguments of :func:`tracking._band_kernels._band_ridges` for one detector and noise level.

    ``sigma`` (px), ``s2 = sigma^2 + psf^2 + 1/6`` (px^2), ``reach`` (the
    background sampling distance, px), ``kernels`` (:func:`integrated_kernels`)
    and their radius ``rad``, ``edge`` (px kept clear of the border), ``sign``
    (+1 bright, -1 dark), ``thr, floor`` (threshold and its floor per count
    of the largest pixel), and the width tables ``ftab, ztab, fidx``.
    """

    noise_sigma: float | None
    sigma: float
    s2: float
    reach: float
    kernels: tuple[np.ndarray, np.ndarray, np.ndarray]
    rad: int
    edge: int
    sign: float
    thr: float
    floor: float
    ftab: np.ndarray
    ztab: np.ndarray
    fidx: np.ndarray

    @classmethod
    def of(cls, det: "RidgeDetector", noise_sigma: float | None) -> "_BandConstants":
        """The constants of detector `det` at noise level `noise_sigma` (counts)."""
        sigma = float(det.sigma)
        s2 = sigma * sigma + det.psf_px * det.psf_px + 1.0 / 6.0
        if det.threshold is None:
            thr, floor = _noise_threshold(noise_sigma, sigma), 1e-4 / sigma**2
        else:
            thr, floor = float(det.threshold), 0.0
        kernels = integrated_kernels(sigma)
        return cls(noise_sigma, sigma, s2, 0.5 * det.width_px + 2.5 * math.sqrt(s2), kernels,
                   kernels[0].shape[0] // 2, max(int(math.ceil(3.0 * sigma)), 1),
                   -1.0 if det.polarity == "dark" else 1.0, thr, floor, *_width_table(),
                   _width_index())


class StegerDetector(RidgeDetector):
    """Steger's detector with pixel-integrated kernels (:func:`detect_ridges`)."""

    name = "steger"

    def __call__(self, image: np.ndarray, *, mask: np.ndarray | None = None,
                 noise_sigma: float | None = None) -> RidgePoints:
        return detect_ridges(image, sigma=self.sigma, polarity=self.polarity,
                             threshold=self.threshold, noise_sigma=noise_sigma,
                             psf_px=self.psf_px, width_px=self.width_px, mask=mask)

    def band(self, image: np.ndarray, prior_x: np.ndarray, prior_y: np.ndarray, *,
             band_px: float, mask_of: Callable[[tuple[int, int, int, int]], np.ndarray | None],
             noise_sigma: float | None = None, wide_px: float | None = None) -> RidgePoints:
        """The points of :meth:`__call__` on the whole image, at the pixels near the curve.

        One compiled call (:func:`tracking._band_kernels._band_ridges`): the
        filters run on per-row column intervals covering the pixels within
        `band_px` of the curve (and the rows and columns their kernels and
        background samples reach), not on a box; a pixel's responses are
        those of the whole image, so the points are the whole-image
        detector's (tested). With `wide_px`, the kernel first looks for a
        rejected pixel within `wide_px` of the curve, and then examines that
        wider band. With a threshold estimated from the image itself (no
        `noise_sigma`) the bounding box is searched instead
        (:meth:`RidgeDetector.band`).
        """
        if self.threshold is None and not noise_sigma:
            return super().band(image, prior_x, prior_y, band_px=band_px, mask_of=mask_of,
                                noise_sigma=noise_sigma, wide_px=wide_px)
        wide_px = band_px if wide_px is None else max(wide_px, band_px)
        vx = np.ascontiguousarray(prior_x, dtype=float)
        vy = np.ascontiguousarray(prior_y, dtype=float)
        x0, y0, x1, y1 = _extent(vx, vy)
        # the box of the kernel's discs
        box = _band_box((x0, y0), (x1, y1), math.hypot(wide_px, 2.25) + 1.0, image.shape)
        mask = mask_of(box)
        c = self._band_constants(noise_sigma)
        # a curve taller than wide is searched in the transposed image (long rows)
        flip = y1 - y0 > x1 - x0
        h, w = image.shape
        scratch, owner = self._scratch((w, h) if flip else (h, w))
        if flip:  # the strip of image columns the kernel reads, transposed (contiguous rows);
            # without a mask the band cannot widen
            r0, r1 = band_rows(x0, x1, band_px=band_px if mask is None else wide_px,
                               reach=c.reach, rad=c.rad, n=w)
            src, vx, vy = _transposed(image[:, r0:r1]), vy, vx
        else:
            r0, src = 0, image
        out, thr, self.band_used = _band_ridges(
            src, r0, flip, vx, vy, float(band_px), float(wide_px), c.reach, *c.kernels, c.sign,
            c.thr, c.floor, _dtype_bound(image.dtype),
            _NO_MASK if mask is None else np.ascontiguousarray(mask, dtype=bool), box[0], box[1],
            c.edge, c.s2, c.ftab, c.ztab, c.fidx, scratch, owner)
        return RidgePoints(out[0], out[1], out[2], out[3], out[4], out[5], out[6],
                           self.polarity, c.sigma, float(thr))

    def _band_constants(self, noise_sigma: float | None) -> "_BandConstants":
        """The arguments of :func:`tracking._band_kernels._band_ridges` fixed by the detector's
        options and `noise_sigma` (computed once per noise level)."""
        got = self.__dict__.get("_band_const")
        if got is None or got.noise_sigma != noise_sigma:
            got = self.__dict__["_band_const"] = _BandConstants.of(self, noise_sigma)
        return got

    def _scratch(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Filter buffers (5, h, w) float32 and the pixel -> point map (h, w), kept per shape."""
        buffers = self.__dict__.setdefault("_buffers", {})
        if shape not in buffers:
            buffers[shape] = (np.empty((5, *shape), np.float32), np.full(shape, -1, np.int64))
        return buffers[shape]


#: name -> detector class
DETECTORS: Mapping[str, type[RidgeDetector]] = {StegerDetector.name: StegerDetector}
