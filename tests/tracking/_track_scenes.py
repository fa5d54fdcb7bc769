"""Ground-truth scenes for the detection tests, rendered with tracking.synthetic.

Only geometry and scoring live here; every image comes from
:class:`tracking.synthetic.Renderer` (area-coverage anti-aliasing, PSF,
motion blur, noise, quantisation).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import tifffile
from scipy.spatial import cKDTree

from tracking.synthetic import Noise, Optics, Photometry, Renderer, SceneGeometry


def sine_curve(shape=(256, 256), *, amp=40.0, period=256.0, y0=None, phase=20.0, n=1200):
    """Polyline of ``y = y0 + amp sin(2 pi (x - phase) / period)`` across the frame (px).

    Minimum radius of curvature ``(period / 2 pi)^2 / amp`` (41 px by default).
    """
    h, w = shape
    y0 = h / 2 if y0 is None else y0
    x = np.linspace(-12.0, w + 12.0, n)
    return np.column_stack([x, y0 + amp * np.sin(2 * np.pi * (x - phase) / period)])


def straight_line(shape=(256, 256), *, y0=None, slope=0.0):
    h, w = shape
    y0 = h / 2 + 0.37 if y0 is None else y0
    x = np.array([-12.0, w + 12.0])
    return np.column_stack([x, y0 + slope * (x - w / 2)])


def renderer(shape=(256, 256), *, snr=10.0, width_px=3.0, psf_px=0.7, bit_depth=12,
             polarity="bright", gradient=(0.0, 0.0), exposure_s=0.0, subsamples=1,
             background=400.0, contrast=1200.0, vane_contrast=600.0):
    ph = Photometry(background_dn=background, contrast_dn=contrast, polarity=polarity,
                    gradient_dn_per_px=gradient, vane_contrast_dn=vane_contrast)
    noise = Noise.for_snr(snr, photometry=ph) if snr else Noise()
    return Renderer(shape, width_px=width_px, optics=Optics(psf_sigma_px=psf_px,
                                                           exposure_s=exposure_s,
                                                           subsamples=subsamples),
                    photometry=ph, noise=noise, bit_depth=bit_depth)


def render(r: Renderer, polyline, *, rng, vanes=(), t_s=0.0, geometry_at=None):
    geo = geometry_at or (lambda t: SceneGeometry(filaments=(polyline,), vanes=tuple(vanes)))
    return r.render(geo, t_s, rng=rng)


class Truth:
    """Signed perpendicular distance to a polyline, densely resampled (0.01 px)."""

    def __init__(self, polyline: np.ndarray) -> None:
        seg = np.diff(polyline, axis=0)
        lens = np.hypot(seg[:, 0], seg[:, 1])
        pts, nrm = [], []
        for p, d, L in zip(polyline[:-1], seg, lens):
            k = max(int(math.ceil(L / 0.01)), 1)
            u = np.arange(k)[:, None] / k
            pts.append(p + u * d)
            nrm.append(np.repeat([[-d[1] / L, d[0] / L]], k, axis=0))
        self.pts = np.vstack(pts)
        self.nrm = np.vstack(nrm)
        self.tree = cKDTree(self.pts)
        self.length = float(lens.sum())

    def signed(self, x, y) -> np.ndarray:
        _, i = self.tree.query(np.column_stack([x, y]))
        d = np.column_stack([x, y]) - self.pts[i]
        return np.einsum("ij,ij->i", d, self.nrm[i])

    def completeness(self, x, y, *, region) -> float:
        """Fraction of truth samples inside `region` with a detection within 1 px."""
        x0, y0, x1, y1 = region
        inside = ((self.pts[:, 0] >= x0) & (self.pts[:, 0] <= x1)
                  & (self.pts[:, 1] >= y0) & (self.pts[:, 1] <= y1))
        if len(x) == 0:
            return 0.0
        d, _ = cKDTree(np.column_stack([x, y])).query(self.pts[inside])
        return float(np.mean(d <= 1.0))


def interior(x, y, shape, margin=12.0):
    h, w = shape
    return (x >= margin) & (x <= w - 1 - margin) & (y >= margin) & (y <= h - 1 - margin)


def write_folder(folder: Path, frames, *, fps_hz=4000.0, extra_toml="") -> Path:
    """Numbered TIFF frames plus a ``footage.toml``; None entries leave a numbering gap."""
    folder.mkdir(parents=True, exist_ok=True)
    for k, img in enumerate(frames):
        if img is not None:
            tifffile.imwrite(folder / f"frame_{k:05d}.tif", img)
    (folder / "footage.toml").write_text(f"fps_hz = {fps_hz}\n{extra_toml}")
    return folder


def handover_scene(folder: Path, *, release_s: float, seed: int, n_frames: int = 24,
                   fps_hz: float = 4000.0) -> Path:
    """``filwind synth``'s default two-vane handover (vane A releases over its tip,
    vane B catches ``no_contact_s`` later), frames ``-n_frames/2 .. n_frames/2 - 1``
    around t = 0, rendered by :func:`tracking.synthetic.synthesize`; returns the
    output folder (``footage/``, ``truth/`` with exact events)."""
    import tomllib

    import tomli_w

    from tracking.synthetic import example_scene_toml, load_scene, synthesize

    data = tomllib.loads(example_scene_toml())
    data["camera"].update(n_frames=n_frames, t0_s=-(n_frames // 2) / fps_hz, fps_hz=fps_hz)
    data["traverse"]["release_s"] = float(release_s)
    data["noise"]["seed"] = int(seed)
    folder.mkdir(parents=True, exist_ok=True)
    scene = folder / "scene.toml"
    scene.write_text(tomli_w.dumps(data))
    synthesize(load_scene(scene), folder / "out")
    return folder / "out"
