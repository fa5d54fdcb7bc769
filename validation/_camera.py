"""Apply the camera to the simulation: "what the camera would have seen".

Two parts, both applied to the *simulation* before it is compared with the
footage, so that like is compared with like:

Geometry
    Simulation world coordinates [m] are mapped into the image [px] either by
    a full camera model (any object with ``world_to_pixels((n, 3)) -> (n, 2)``,
    e.g. the tracking package's ``CameraModel``) or by a planar
    :class:`SimilarityCamera` fitted on **fiducials** (points whose world
    and image positions are both known: vane pivots, rig marks). It is never
    fitted on the trajectories being validated, which would absorb model
    error into the calibration. The fit is Umeyama's closed form with the
    parameter covariance of the linearised least-squares problem, so the
    calibration uncertainty enters ``u_D``.
Time sampling
    The camera records at its frame instants (mid-exposure stamps) the mean
    of the scene over the exposure (a box filter, :func:`exposed_signal`),
    and an image detector reports a gap between filament and vane only when
    the exposure-averaged clearance exceeds its detection threshold
    (:func:`visible_intervals`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from filwind import UserError
from filwind._schema import load_toml

from ._align import _clean, _Exposed, exposed_signal

__all__ = ["SimilarityCamera", "umeyama", "fit_similarity", "load_camera", "project", "image_scale",
           "exposed_signal", "visible_intervals", "frames_in_intervals"]


def umeyama(src: np.ndarray, dst: np.ndarray, *, reflection: bool = False
            ) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity ``dst ~ s R src + t`` (Umeyama 1991).

    Parameters
    ----------
    src, dst : (n, d) array
        Corresponding points.
    reflection : bool
        Allow ``det R = -1`` (needed when the image axes have the opposite
        handedness to the world plane axes, e.g. image y pointing down).

    Returns
    -------
    s : float
    R : (d, d) array
    t : (d,) array
    """
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    mx, my = src.mean(0), dst.mean(0)
    xc, yc = src - mx, dst - my
    var_x = float((xc ** 2).sum()) / src.shape[0]
    cov = yc.T @ xc / src.shape[0]
    U, D, Vt = np.linalg.svd(cov)
    E = np.ones(src.shape[1])
    if not reflection and np.linalg.det(U @ Vt) < 0:
        E[-1] = -1.0
    R = U @ np.diag(E) @ Vt
    s = float((D * E).sum()) / var_x
    return s, R, my - s * R @ mx


@dataclass(frozen=True)
class SimilarityCamera:
    """Planar similarity from two world axes [m] to image pixels [px].

    ``px = s R w + t`` with ``w = xyz[:, axes]``. Assumes the filament and vanes
    move in a plane parallel to the sensor (no perspective, no lens
    distortion) over the field of view; the fiducial residual says how well
    that holds.

    Attributes
    ----------
    scale_px_m : float
        ``s`` [px/m].
    angle_rad : float
        Rotation angle of ``R`` [rad].
    mirrored : bool
        ``R`` includes a reflection (world plane and image differ in handedness).
    translation_px : (2,) tuple
        ``t`` [px].
    axes : (2,) tuple of int
        Which world coordinates (0 = x, 1 = y, 2 = z) span the plane.
    cov : (4, 4) tuple
        Covariance of ``(s [px/m], angle [rad], t_x [px], t_y [px])``.
    residual_rms_px : float
        RMS fiducial residual [px].
    n_fiducials : int
    """

    scale_px_m: float
    angle_rad: float
    mirrored: bool
    translation_px: tuple[float, float]
    axes: tuple[int, int] = (0, 1)
    cov: tuple = ((0.0,) * 4,) * 4
    residual_rms_px: float = 0.0
    n_fiducials: int = 0

    @property
    def rotation(self) -> np.ndarray:
        """``R`` (2, 2), reflection included."""
        return _rotation(self.angle_rad, self.mirrored)

    @property
    def metres_per_pixel(self) -> float:
        """Image scale [m/px]."""
        return 1.0 / self.scale_px_m

    def _plane(self, xyz: np.ndarray) -> np.ndarray:
        xyz = np.atleast_2d(np.asarray(xyz, dtype=float))
        return xyz[:, list(self.axes)] if xyz.shape[1] > 2 else xyz

    def world_to_pixels(self, xyz: np.ndarray) -> np.ndarray:
        """Map world points (n, 3) [m] (or plane points (n, 2)) to pixels (n, 2)."""
        return _apply(self._plane(xyz), self.scale_px_m, self.angle_rad, self.mirrored,
                      np.asarray(self.translation_px))

    def pixels_to_world(self, px: np.ndarray) -> np.ndarray:
        """Map pixels (n, 2) to plane coordinates (n, 2) [m] along ``axes``."""
        px = np.atleast_2d(np.asarray(px, dtype=float))
        return (px - np.asarray(self.translation_px)) @ self.rotation / self.scale_px_m

    def pixel_uncertainty(self, xyz: np.ndarray) -> np.ndarray:
        """Standard uncertainty (n, 2) [px] of mapped points from the fit covariance."""
        w = self._plane(xyz)
        J = _jacobian(w, self.scale_px_m, self.angle_rad, self.mirrored)  # (n, 2, 4)
        cov = np.asarray(self.cov)
        var = np.einsum("nij,jk,nik->ni", J, cov, J)
        return np.sqrt(np.maximum(var, 0.0))


def _rotation(angle: float, mirrored: bool) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    R = np.array([[c, -s], [s, c]])
    return R @ np.diag([1.0, -1.0]) if mirrored else R


def _apply(w, s, angle, mirrored, t):
    return s * w @ _rotation(angle, mirrored).T + t


def _jacobian(w, s, angle, mirrored):
    """d px / d (s, angle, tx, ty), shape (n, 2, 4)."""
    R = _rotation(angle, mirrored)
    dR = np.array([[-math.sin(angle), -math.cos(angle)], [math.cos(angle), -math.sin(angle)]])
    if mirrored:
        dR = dR @ np.diag([1.0, -1.0])
    J = np.zeros((w.shape[0], 2, 4))
    J[:, :, 0] = w @ R.T
    J[:, :, 1] = s * w @ dR.T
    J[:, 0, 2] = 1.0
    J[:, 1, 3] = 1.0
    return J


def fit_similarity(world_m: np.ndarray, image_px: np.ndarray, *, axes: tuple[int, int] = (0, 1),
                   mirrored: bool | None = None, u_px: float | None = None) -> SimilarityCamera:
    """Fit a :class:`SimilarityCamera` on fiducials.

    Parameters
    ----------
    world_m : (n, 3) or (n, 2) array
        Fiducial positions in simulation world coordinates [m].
    image_px : (n, 2) array
        The same fiducials located in the image [px].
    axes : (2,) tuple of int
        World coordinates that span the imaged plane (used when ``world_m``
        has 3 columns).
    mirrored : bool, optional
        Force (True) or forbid (False) a reflection; default: whichever fits
        better.
    u_px : float, optional
        Known standard uncertainty of one fiducial coordinate [px]; default:
        estimated from the residuals (needs ``n >= 3``).

    Returns
    -------
    SimilarityCamera
        With the parameter covariance ``sigma^2 (J^T J)^-1``.

    Raises
    ------
    UserError
        Fewer than 2 fiducials (3 without ``u_px``), mismatched shapes,
        non-finite values, or coincident fiducials.
    """
    w = np.asarray(world_m, dtype=float)
    p = np.asarray(image_px, dtype=float)
    if w.ndim != 2 or w.shape[1] not in (2, 3):
        raise UserError("must have shape (n, 2) or (n, 3)", field="world_m", value=w.shape)
    if p.ndim != 2 or p.shape != (w.shape[0], 2):
        raise UserError(f"must have shape ({w.shape[0]}, 2) like world_m", field="image_px",
                        value=p.shape)
    if not (np.isfinite(w).all() and np.isfinite(p).all()):
        raise UserError("fiducials must be finite", field="world_m/image_px")
    if w.shape[1] == 3:
        w = w[:, list(axes)]
    n = w.shape[0]
    if n < (2 if u_px is not None else 3):
        raise UserError("need >= 3 fiducials (>= 2 with a known u_px) for a similarity "
                        "with uncertainty", field="fiducials", value=n)
    if np.ptp(w, axis=0).max() <= 0:
        raise UserError("fiducials coincide in the world plane", field="world_m")
    options = (False, True) if mirrored is None else (bool(mirrored),)
    best = None
    for mir in options:
        wf = w * np.array([1.0, -1.0]) if mir else w
        s, R, t = umeyama(wf, p)
        angle = math.atan2(R[1, 0], R[0, 0])
        res = p - _apply(w, s, angle, mir, t)
        ssr = float((res ** 2).sum())
        if best is None or ssr < best[0]:
            best = (ssr, s, angle, mir, t)
    ssr, s, angle, mir, t = best
    dof = 2 * n - 4
    sigma2 = u_px ** 2 if u_px is not None else ssr / dof
    J = _jacobian(w, s, angle, mir).reshape(2 * n, 4)
    cov = sigma2 * np.linalg.inv(J.T @ J)
    return SimilarityCamera(scale_px_m=float(s), angle_rad=float(angle), mirrored=bool(mir),
                            translation_px=(float(t[0]), float(t[1])), axes=tuple(axes),
                            cov=tuple(tuple(float(v) for v in row) for row in cov),
                            residual_rms_px=math.sqrt(ssr / n), n_fiducials=n)


def load_camera(path: str | os.PathLike):
    """Read the camera that maps simulation world coordinates into the image.

    Two kinds of file:

    * a fiducial file, fitted here with :func:`fit_similarity`::

        [fiducials]
        world_m = [[x, y, z], ...]   # simulation world coordinates [m]
        image_px = [[x, y], ...]     # the same points in the image [px]
        axes = [0, 1]                # optional: world axes of the imaged plane
        u_px = 0.2                   # optional: known localisation uncertainty [px]
        mirrored = true              # optional: force the handedness

    * a tracking calibration (TOML or JSON with a ``kind`` key: ``scale``,
      ``homography``, ``pinhole``; :func:`tracking.calibration.load_calibration`).

    Raises
    ------
    UserError
        Naming the file and key for a missing table, a bad shape or value.
    """
    path = Path(path)
    if path.suffix == ".json":
        from tracking.calibration import load_calibration

        return load_calibration(path)
    raw = load_toml(path)
    fid = raw.get("fiducials")
    if fid is None and "kind" in raw:
        from tracking.calibration import load_calibration

        return load_calibration(path)
    if not isinstance(fid, dict):
        raise UserError("needs a [fiducials] table with world_m and image_px, or a tracking "
                        "calibration (kind = ...)", file=path, field="fiducials")
    unknown = set(fid) - {"world_m", "image_px", "axes", "u_px", "mirrored"}
    if unknown:
        raise UserError("unknown key(s)", file=path, field=f"fiducials.{sorted(unknown)[0]}")
    for key in ("world_m", "image_px"):
        if key not in fid:
            raise UserError("required key is missing", file=path, field=f"fiducials.{key}")
    axes = tuple(fid.get("axes", (0, 1)))
    if len(axes) != 2 or any(a not in (0, 1, 2) for a in axes) or axes[0] == axes[1]:
        raise UserError("must be two different indices of 0, 1, 2", file=path,
                        field="fiducials.axes", value=list(axes))
    try:
        world = np.asarray(fid["world_m"], dtype=float)
        image = np.asarray(fid["image_px"], dtype=float)
    except (TypeError, ValueError) as err:
        raise UserError(f"must be a list of numeric rows ({err})", file=path,
                        field="fiducials") from err
    try:
        return fit_similarity(world, image, axes=axes, mirrored=fid.get("mirrored"),
                              u_px=fid.get("u_px"))
    except UserError as err:
        raise UserError(err.reason, file=path, field=f"fiducials.{err.field}") from err


def project(camera, xyz: np.ndarray) -> np.ndarray:
    """Image positions (n, 2) [px] of world points (n, 3) [m] through `camera`.

    `camera` is a :class:`SimilarityCamera` (``world_to_pixels``) or a tracking
    calibration (``ScaleCalibration``, ``HomographyCalibration``,
    ``CameraModel``: ``project``).
    """
    xyz = np.asarray(xyz, dtype=float)
    for method in ("world_to_pixels", "project"):
        fn = getattr(camera, method, None)
        if callable(fn):
            return np.asarray(fn(xyz), dtype=float)
    raise UserError("camera must provide world_to_pixels(xyz) or project(xyz)", field="camera",
                    value=type(camera).__name__)


def image_scale(camera, xyz: np.ndarray) -> float:
    """Metres per pixel [m/px] of `camera` near world point `xyz` (3,)."""
    xyz = np.asarray(xyz, dtype=float)
    mpp = getattr(camera, "metres_per_pixel", None)
    if callable(mpp):
        return float(np.mean(mpp(project(camera, xyz[None, :]))))
    if mpp is not None:
        return float(mpp)
    p0 = project(camera, xyz[None, :])[0]
    scales = []
    for k in range(3):
        d = np.zeros(3)
        d[k] = 1e-3
        moved = float(np.linalg.norm(project(camera, (xyz + d)[None, :])[0] - p0))
        if moved > 1e-9:
            scales.append(1e-3 / moved)
    if not scales:
        raise UserError("camera maps the scene to a point", field="camera")
    return float(np.median(scales))


def visible_intervals(t: np.ndarray, clearance: np.ndarray, *, exposure_s: float,
                      threshold: float, resolution_s: float | None = None) -> np.ndarray:
    """Time intervals in which a camera would report "gap visible".

    Parameters
    ----------
    t, clearance : (n,) array
        Simulated clearance between filament and the nearest vane [m] (or
        px) against simulation time [s], densely sampled.
    exposure_s : float
        Exposure time [s]; the camera sees the exposure-averaged clearance.
    threshold : float
        Detection threshold in the unit of `clearance`: a frame shows the
        gap when its exposure-averaged clearance exceeds it.
    resolution_s : float, optional
        Evaluation step of the box-filtered clearance; default a tenth of the
        input step. Crossing instants are interpolated linearly between steps.

    Returns
    -------
    (k, 2) array
        ``[start, end]`` [s] of each interval in which a frame whose
        mid-exposure stamp falls there shows the gap. With frame phases that
        vary from event to event, the expected number of gap frames per
        event is the interval length divided by the frame period.
    """
    if not exposure_s >= 0:
        raise UserError("must be >= 0", field="exposure_s", value=exposure_s)
    t, c = _clean(t, clearance, "clearance")
    if t.size < 4:
        return np.empty((0, 2))
    sig = _Exposed(t, c, exposure_s)
    step = resolution_s if resolution_s is not None else float(np.min(np.diff(t))) / 10
    if not step > 0 or not sig.hi > sig.lo:
        return np.empty((0, 2))
    grid = np.linspace(sig.lo, sig.hi, int(math.ceil((sig.hi - sig.lo) / step)) + 1)
    v = sig(grid) - threshold
    above = v > 0
    edges = np.flatnonzero(np.diff(above.astype(np.int8)))
    cross = grid[edges] - v[edges] * (grid[edges + 1] - grid[edges]) / (v[edges + 1] - v[edges])
    starts = list(cross[~above[edges]])
    ends = list(cross[above[edges]])
    if above[0]:
        starts.insert(0, grid[0])
    if above[-1]:
        ends.append(grid[-1])
    return np.column_stack([starts, ends]) if starts else np.empty((0, 2))


def frames_in_intervals(frame_times: np.ndarray, intervals: np.ndarray) -> np.ndarray:
    """Number of frame stamps (n,) [s] inside each interval (k, 2) [s] -> (k,) int."""
    ft = np.sort(np.asarray(frame_times, dtype=float))
    iv = np.asarray(intervals, dtype=float).reshape(-1, 2)
    return (np.searchsorted(ft, iv[:, 1], side="right")
            - np.searchsorted(ft, iv[:, 0], side="left")).astype(int)
