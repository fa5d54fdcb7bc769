"""Pixel to metre: scale, homography and full pinhole camera calibrations.

Every calibration maps between image pixels and a *reference plane* (the
traverse plane) and projects world points [m] into the image:

* :class:`ScaleCalibration` (``kind = "scale"``): an orthographic camera, one
  pixel size [m/px], an origin and two world axes along image +x and +y. Use
  it when the camera looks square-on at the traverse plane with a
  low-distortion (telecentric or long-focus) lens.
* :class:`HomographyCalibration` (``"homography"``): a plane-to-image
  homography (from four or more markers of known plane position), optionally
  after removing lens distortion with known intrinsics.
* :class:`CameraModel` (``"pinhole"``): intrinsics, Brown-Conrady distortion
  (OpenCV ``k1 k2 p1 p2 k3``) and pose (world to camera), from a checkerboard
  (:func:`calibrate_checkerboard`) or markers with known intrinsics
  (:func:`calibrate_markers`). Its world frame is the board lying in the
  traverse plane: ``X, Y`` in the plane, ``Z`` along the board normal.

Conventions: image ``x`` right (column), ``y`` down (row), origin at the
centre of pixel (0, 0), as in :mod:`tracking.schema` and OpenCV. Plane
coordinates ``(u, v)`` [m] are what the tracker writes as ``x_m, y_m``:
for a scale calibration they are image-aligned (``u = (x - x0) s``, ``v =
(y - y0) s``); for the other two they are the calibration plane's own ``X,
Y``.

Calibrations are stored as TOML or JSON (by suffix) with a ``kind`` key and
reloaded with :func:`load_calibration`; the sidecar key ``calibration``
points to such a file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Mapping, Sequence

import cv2
import numpy as np

from filwind import UserError
from filwind._io import atomic_path, read_json, write_json

__all__ = [
    "Calibration", "ScaleCalibration", "HomographyCalibration", "CameraModel", "CALIBRATIONS",
    "CalibrationResult", "calibrate_scale", "calibrate_checkerboard", "calibrate_markers",
    "find_checkerboard", "save_calibration", "load_calibration",
]


def _points(xy: Any, n_cols: int, name: str) -> np.ndarray:
    arr = np.asarray(xy, dtype=float)
    if arr.ndim == 1 and arr.size == n_cols:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != n_cols or not np.all(np.isfinite(arr)):
        raise UserError(f"must be finite points of shape (n, {n_cols})", field=name,
                        value=getattr(arr, "shape", None))
    return arr


def _plane(point: Sequence[float], normal: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    p0 = np.asarray(point, dtype=float).reshape(3)
    n = np.asarray(normal, dtype=float).reshape(3)
    norm = float(np.linalg.norm(n))
    if not norm > 0:
        raise UserError("must be a non-zero vector", field="plane_normal", value=list(normal))
    return p0, n / norm


class Calibration:
    """Base of the calibrations; subclasses set ``kind`` and the methods below.

    Methods
    -------
    pixels_to_plane(xy_px) -> (n, 2) [m]
        Image points to reference-plane coordinates ``(u, v)``.
    plane_to_pixels(uv_m) -> (n, 2) [px]
        The inverse.
    project(xyz_m) -> (n, 2) [px]
        World points to image points.
    back_project(xy_px, *, plane_point_m, plane_normal) -> (n, 3) [m]
        Image points to the world points where their viewing rays meet a plane.
    metres_per_pixel(xy_px) -> (n,) [m/px]
        Local scale in the reference plane (geometric mean of the two axes).
    to_dict() / from_dict(d)
        Plain-data form with a ``kind`` key.
    """

    kind: ClassVar[str] = ""

    def pixels_to_plane(self, xy_px: Any) -> np.ndarray:
        raise NotImplementedError

    def plane_to_pixels(self, uv_m: Any) -> np.ndarray:
        raise NotImplementedError

    def project(self, xyz_m: Any) -> np.ndarray:
        raise NotImplementedError

    def back_project(self, xy_px: Any, *, plane_point_m: Sequence[float] = (0.0, 0.0, 0.0),
                     plane_normal: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
        raise NotImplementedError

    def metres_per_pixel(self, xy_px: Any) -> np.ndarray:
        xy = _points(xy_px, 2, "xy_px")
        h = 0.5
        du = self.pixels_to_plane(xy + [h, 0]) - self.pixels_to_plane(xy - [h, 0])
        dv = self.pixels_to_plane(xy + [0, h]) - self.pixels_to_plane(xy - [0, h])
        return np.sqrt(np.abs(du[:, 0] * dv[:, 1] - du[:, 1] * dv[:, 0]))

    def to_dict(self) -> dict[str, Any]:
        raise NotImplementedError

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, file: Any = None) -> "Calibration":
        raise NotImplementedError


def _get(data: Mapping[str, Any], key: str, shape: tuple[int, ...] | None, *, file: Any,
         default: Any = None) -> Any:
    if key not in data:
        if default is not None:
            return default
        raise UserError("required key is missing", file=file, field=key)
    if shape is None:
        return data[key]
    try:
        arr = np.asarray(data[key], dtype=float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != shape or not np.all(np.isfinite(arr)):
        raise UserError(f"must be finite numbers of shape {shape}", file=file, field=key,
                        value=data[key])
    return arr


def _check_keys(data: Mapping[str, Any], allowed: Sequence[str], *, file: Any) -> None:
    for key in data:
        if key not in allowed:
            raise UserError(f"unknown key; allowed keys are {sorted(allowed)}", file=file, field=key)


@dataclass(frozen=True)
class ScaleCalibration(Calibration):
    """Orthographic camera: one pixel size, an origin and two world axes.

    Parameters
    ----------
    pixel_size_m : float
        Object-side size of one pixel [m/px] (``mm_per_px / 1000``).
    origin_px : (2,) float
        Image point of the world origin [px].
    x_axis, y_axis : (3,) float
        Orthonormal world directions of image +x and +y. The default maps
        world ``x`` to image right and world ``y`` to image *down*.

    Notes
    -----
    Assumes no perspective and no lens distortion: the scale is the same
    everywhere. The viewing direction is ``x_axis x y_axis``.
    """

    kind: ClassVar[str] = "scale"
    pixel_size_m: float = 1e-4
    origin_px: tuple[float, float] = (0.0, 0.0)
    x_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    y_axis: tuple[float, float, float] = (0.0, 1.0, 0.0)

    def __post_init__(self) -> None:
        if not (isinstance(self.pixel_size_m, (int, float)) and self.pixel_size_m > 0
                and math.isfinite(self.pixel_size_m)):
            raise UserError("must be positive", field="pixel_size_m", value=self.pixel_size_m)
        ex, ey = np.asarray(self.x_axis, float), np.asarray(self.y_axis, float)
        if (ex.shape != (3,) or ey.shape != (3,) or abs(np.linalg.norm(ex) - 1) > 1e-6
                or abs(np.linalg.norm(ey) - 1) > 1e-6 or abs(ex @ ey) > 1e-6):
            raise UserError("x_axis and y_axis must be orthonormal 3-vectors", field="x_axis",
                            value=(self.x_axis, self.y_axis))

    @classmethod
    def from_mm_per_px(cls, mm_per_px: float, *, origin_px: tuple[float, float] = (0.0, 0.0)
                       ) -> "ScaleCalibration":
        """Build from a scale in mm per pixel (the unit labs quote)."""
        return cls(pixel_size_m=float(mm_per_px) * 1e-3, origin_px=origin_px)

    def _axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ex, ey = np.asarray(self.x_axis, float), np.asarray(self.y_axis, float)
        return ex, ey, np.cross(ex, ey)

    def pixels_to_plane(self, xy_px: Any) -> np.ndarray:
        return (_points(xy_px, 2, "xy_px") - np.asarray(self.origin_px)) * self.pixel_size_m

    def plane_to_pixels(self, uv_m: Any) -> np.ndarray:
        return _points(uv_m, 2, "uv_m") / self.pixel_size_m + np.asarray(self.origin_px)

    def project(self, xyz_m: Any) -> np.ndarray:
        ex, ey, _ = self._axes()
        xyz = _points(xyz_m, 3, "xyz_m")
        return np.column_stack([xyz @ ex, xyz @ ey]) / self.pixel_size_m + np.asarray(self.origin_px)

    def back_project(self, xy_px: Any, *, plane_point_m: Sequence[float] = (0.0, 0.0, 0.0),
                     plane_normal: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
        ex, ey, ez = self._axes()
        p0, n = _plane(plane_point_m, plane_normal)
        if abs(n @ ez) < 1e-12:
            raise UserError("the plane contains the viewing direction", field="plane_normal",
                            value=list(plane_normal))
        uv = self.pixels_to_plane(xy_px)
        base = uv[:, :1] * ex + uv[:, 1:] * ey
        lam = ((p0 - base) @ n) / (n @ ez)
        return base + lam[:, None] * ez

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "pixel_size_m": self.pixel_size_m,
                "origin_px": list(self.origin_px), "x_axis": list(self.x_axis),
                "y_axis": list(self.y_axis)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, file: Any = None) -> "ScaleCalibration":
        _check_keys(data, ("kind", "pixel_size_m", "origin_px", "x_axis", "y_axis"), file=file)
        size = _get(data, "pixel_size_m", None, file=file)
        if not isinstance(size, (int, float)) or isinstance(size, bool) or not size > 0:
            raise UserError("must be a positive number", file=file, field="pixel_size_m", value=size)
        return cls(pixel_size_m=float(size),
                   origin_px=tuple(_get(data, "origin_px", (2,), file=file, default=[0.0, 0.0])),
                   x_axis=tuple(_get(data, "x_axis", (3,), file=file, default=[1.0, 0.0, 0.0])),
                   y_axis=tuple(_get(data, "y_axis", (3,), file=file, default=[0.0, 1.0, 0.0])))


def _undistort(xy: np.ndarray, camera_matrix: np.ndarray, dist: np.ndarray, *,
               to_pixels: bool) -> np.ndarray:
    """Remove lens distortion: normalised coordinates, or ideal pixels if `to_pixels`."""
    pts = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
    out = cv2.undistortPoints(pts, camera_matrix, dist, R=None,
                              P=camera_matrix if to_pixels else None, criteria=criteria)
    return out.reshape(-1, 2)


def _distort(xy_ideal_px: np.ndarray, camera_matrix: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply lens distortion to ideal (undistorted) pixel coordinates."""
    k_inv = np.linalg.inv(camera_matrix)
    h = np.column_stack([xy_ideal_px, np.ones(len(xy_ideal_px))]) @ k_inv.T
    out, _ = cv2.projectPoints(h.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera_matrix, dist)
    return out.reshape(-1, 2)


@dataclass(frozen=True, eq=False)
class HomographyCalibration(Calibration):
    """Plane-to-image homography, optionally after lens undistortion.

    Parameters
    ----------
    homography : (3, 3) array
        Maps plane ``(u, v, 1)`` [m] to ideal (undistorted) pixels.
    camera_matrix : (3, 3) array or None
        Intrinsics used to undistort; None means no lens distortion.
    dist_coeffs : (5,) array or None

    Notes
    -----
    It knows only the reference plane: :meth:`project` accepts world points
    on that plane (``z = 0``) and raises for others, and
    :meth:`back_project` maps onto it only.
    """

    kind: ClassVar[str] = "homography"
    homography: np.ndarray = field(default_factory=lambda: np.eye(3))
    camera_matrix: np.ndarray | None = None
    dist_coeffs: np.ndarray | None = None

    def pixels_to_plane(self, xy_px: Any) -> np.ndarray:
        xy = _points(xy_px, 2, "xy_px")
        if self.camera_matrix is not None:
            xy = _undistort(xy, self.camera_matrix, self.dist_coeffs, to_pixels=True)
        h = np.column_stack([xy, np.ones(len(xy))]) @ np.linalg.inv(self.homography).T
        return h[:, :2] / h[:, 2:]

    def plane_to_pixels(self, uv_m: Any) -> np.ndarray:
        uv = _points(uv_m, 2, "uv_m")
        h = np.column_stack([uv, np.ones(len(uv))]) @ np.asarray(self.homography).T
        xy = h[:, :2] / h[:, 2:]
        if self.camera_matrix is not None:
            xy = _distort(xy, self.camera_matrix, self.dist_coeffs)
        return xy

    def project(self, xyz_m: Any) -> np.ndarray:
        xyz = _points(xyz_m, 3, "xyz_m")
        if np.any(np.abs(xyz[:, 2]) > 1e-9):
            raise UserError("a homography calibration projects only points on its plane z = 0",
                            field="xyz_m", value=float(np.abs(xyz[:, 2]).max()))
        return self.plane_to_pixels(xyz[:, :2])

    def back_project(self, xy_px: Any, *, plane_point_m: Sequence[float] = (0.0, 0.0, 0.0),
                     plane_normal: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
        p0, n = _plane(plane_point_m, plane_normal)
        if abs(abs(n[2]) - 1) > 1e-12 or abs(p0[2]) > 1e-12:
            raise UserError("a homography calibration back-projects only onto its plane z = 0",
                            field="plane_normal", value=list(plane_normal))
        uv = self.pixels_to_plane(xy_px)
        return np.column_stack([uv, np.zeros(len(uv))])

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind, "homography": np.asarray(self.homography).tolist()}
        if self.camera_matrix is not None:
            out["camera_matrix"] = np.asarray(self.camera_matrix).tolist()
            out["dist_coeffs"] = np.asarray(self.dist_coeffs).tolist()
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, file: Any = None) -> "HomographyCalibration":
        _check_keys(data, ("kind", "homography", "camera_matrix", "dist_coeffs"), file=file)
        hom = _get(data, "homography", (3, 3), file=file)
        if abs(np.linalg.det(hom)) < 1e-300:
            raise UserError("homography is singular", file=file, field="homography")
        k = _get(data, "camera_matrix", (3, 3), file=file) if "camera_matrix" in data else None
        d = _get(data, "dist_coeffs", (5,), file=file) if k is not None else None
        return cls(homography=hom, camera_matrix=k, dist_coeffs=d)


@dataclass(frozen=True, eq=False)
class CameraModel(Calibration):
    """Pinhole camera with lens distortion and pose.

    Parameters
    ----------
    camera_matrix : (3, 3) array
        ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` [px].
    dist_coeffs : (5,) array
        OpenCV ``k1, k2, p1, p2, k3``.
    rotation : (3, 3) array
        World-to-camera rotation ``R`` (``x_cam = R x_world + t``).
    translation : (3,) array
        ``t`` [m].
    image_size : (width, height)
        [px].

    Notes
    -----
    The reference plane of :meth:`pixels_to_plane` is the world ``Z = 0``
    plane (the calibration board lying in the traverse plane). Points behind
    the camera project to NaN, and rays that meet a plane only behind the
    camera back-project to NaN.
    """

    kind: ClassVar[str] = "pinhole"
    camera_matrix: np.ndarray = field(default_factory=lambda: np.eye(3))
    dist_coeffs: np.ndarray = field(default_factory=lambda: np.zeros(5))
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    image_size: tuple[int, int] = (0, 0)

    def __post_init__(self) -> None:
        r = np.asarray(self.rotation, float)
        if r.shape != (3, 3) or np.abs(r @ r.T - np.eye(3)).max() > 1e-6 or np.linalg.det(r) < 0:
            raise UserError("must be a proper rotation matrix", field="rotation")

    @classmethod
    def look_at(cls, *, eye_m: Sequence[float], target_m: Sequence[float],
                up: Sequence[float] = (0.0, 0.0, 1.0), focal_px: float,
                image_size: tuple[int, int], dist_coeffs: Sequence[float] | None = None
                ) -> "CameraModel":
        """A camera at `eye_m` looking at `target_m` with world `up` pointing up in the image.

        Parameters
        ----------
        eye_m, target_m : (3,) float
            Camera centre and the world point imaged at the principal point [m].
        up : (3,) float
            World direction that appears upward (image -y); not parallel to
            the viewing direction.
        focal_px : float
            Focal length [px] (square pixels, no skew).
        image_size : (width, height)
            [px]; the principal point is the image centre ``((w-1)/2, (h-1)/2)``.
        dist_coeffs : (5,) float, optional
            Lens distortion (default none).
        """
        eye, target = np.asarray(eye_m, float), np.asarray(target_m, float)
        forward = target - eye
        if not np.linalg.norm(forward) > 0:
            raise UserError("eye and target coincide", field="target_m", value=list(target_m))
        z = forward / np.linalg.norm(forward)
        x = np.cross(z, np.asarray(up, float))
        if not np.linalg.norm(x) > 1e-12:
            raise UserError("up is parallel to the viewing direction", field="up", value=list(up))
        x /= np.linalg.norm(x)
        rot = np.vstack([x, np.cross(z, x), z])
        if not focal_px > 0:
            raise UserError("must be positive", field="focal_px", value=focal_px)
        w, h = image_size
        k = np.array([[focal_px, 0.0, (w - 1) / 2.0], [0.0, focal_px, (h - 1) / 2.0], [0, 0, 1.0]])
        dist = np.zeros(5) if dist_coeffs is None else np.asarray(dist_coeffs, float).reshape(5)
        return cls(camera_matrix=k, dist_coeffs=dist, rotation=rot, translation=-rot @ eye,
                   image_size=(int(w), int(h)))

    @property
    def centre_m(self) -> np.ndarray:
        """Camera centre in world coordinates [m], shape (3,)."""
        return -np.asarray(self.rotation).T @ np.asarray(self.translation)

    def project(self, xyz_m: Any) -> np.ndarray:
        """Image points (n, 2) [px] of world points (n, 3) [m]; NaN behind the camera."""
        xyz = _points(xyz_m, 3, "xyz_m")
        rot = np.asarray(self.rotation, float)
        rvec, _ = cv2.Rodrigues(rot)
        out, _ = cv2.projectPoints(xyz.reshape(-1, 1, 3), rvec,
                                   np.asarray(self.translation, float), self.camera_matrix,
                                   np.asarray(self.dist_coeffs, float))
        out = out.reshape(-1, 2)
        depth = xyz @ rot[2] + float(np.asarray(self.translation)[2])
        out[depth <= 0] = np.nan
        return out

    def rays(self, xy_px: Any) -> np.ndarray:
        """Unit viewing-ray directions in world coordinates, shape (n, 3)."""
        xy = _points(xy_px, 2, "xy_px")
        norm = _undistort(xy, np.asarray(self.camera_matrix, float),
                          np.asarray(self.dist_coeffs, float), to_pixels=False)
        d = np.column_stack([norm, np.ones(len(norm))]) @ np.asarray(self.rotation)
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def back_project(self, xy_px: Any, *, plane_point_m: Sequence[float] = (0.0, 0.0, 0.0),
                     plane_normal: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
        p0, n = _plane(plane_point_m, plane_normal)
        d = self.rays(xy_px)
        c = self.centre_m
        denom = d @ n
        if np.any(np.abs(denom) < 1e-12):
            raise UserError("a viewing ray is parallel to the plane", field="plane_normal",
                            value=list(plane_normal))
        lam = ((p0 - c) @ n) / denom
        out = c + lam[:, None] * d
        out[lam <= 0] = np.nan  # the plane is behind the camera along this ray
        return out

    def pixels_to_plane(self, xy_px: Any) -> np.ndarray:
        return self.back_project(xy_px)[:, :2]

    def plane_to_pixels(self, uv_m: Any) -> np.ndarray:
        uv = _points(uv_m, 2, "uv_m")
        return self.project(np.column_stack([uv, np.zeros(len(uv))]))

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "camera_matrix": np.asarray(self.camera_matrix).tolist(),
                "dist_coeffs": np.asarray(self.dist_coeffs).ravel().tolist(),
                "rotation": np.asarray(self.rotation).tolist(),
                "translation": np.asarray(self.translation).tolist(),
                "image_size": [int(v) for v in self.image_size]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, file: Any = None) -> "CameraModel":
        _check_keys(data, ("kind", "camera_matrix", "dist_coeffs", "rotation", "translation",
                           "image_size"), file=file)
        k = _get(data, "camera_matrix", (3, 3), file=file)
        dist = _get(data, "dist_coeffs", (5,), file=file)
        rot = _get(data, "rotation", (3, 3), file=file)
        trans = _get(data, "translation", (3,), file=file)
        size = _get(data, "image_size", (2,), file=file)
        return cls(camera_matrix=k, dist_coeffs=dist, rotation=rot, translation=trans,
                   image_size=(int(size[0]), int(size[1])))


CALIBRATIONS: Mapping[str, type[Calibration]] = {
    c.kind: c for c in (ScaleCalibration, HomographyCalibration, CameraModel)
}


@dataclass(frozen=True)
class CalibrationResult:
    """Outcome of a calibration fit.

    Attributes
    ----------
    calibration : Calibration or None
        None when the fit failed.
    status : {"ok", "failed"}
    message : str
    rms_px : float
        Reprojection RMS over all points used [px] (NaN on failure).
    n_views, n_views_used, n_points : int
        Images given, images with a detected pattern, points in the fit.
    per_view_rms_px : tuple of float
        Reprojection RMS of each used view [px].
    """

    calibration: Calibration | None
    status: str
    message: str
    rms_px: float
    n_views: int
    n_views_used: int
    n_points: int
    per_view_rms_px: tuple[float, ...] = ()

    def __bool__(self) -> bool:
        return self.status == "ok"


def calibrate_scale(p1_px: Sequence[float], p2_px: Sequence[float], distance_m: float, *,
                    origin_px: Sequence[float] = (0.0, 0.0)) -> ScaleCalibration:
    """Scale calibration from two image points a known distance apart.

    Parameters
    ----------
    p1_px, p2_px : (2,) float
        The two points [px] (e.g. the ends of a ruler interval).
    distance_m : float
        Their distance in the plane [m].
    origin_px : (2,) float
        Image point of the plane origin [px].
    """
    d = float(np.hypot(*(np.asarray(p2_px, float) - np.asarray(p1_px, float))))
    if not d > 0:
        raise UserError("the two points coincide", field="p2_px", value=list(p2_px))
    if not distance_m > 0:
        raise UserError("must be positive", field="distance_m", value=distance_m)
    return ScaleCalibration(pixel_size_m=distance_m / d, origin_px=tuple(map(float, origin_px)))


def _board_points(pattern: tuple[int, int], square_m: float) -> np.ndarray:
    cols, rows = pattern
    grid = np.zeros((rows * cols, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    return grid


def find_checkerboard(image: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Sub-pixel inner corners of a checkerboard, shape (cols * rows, 2) [px], or None.

    Parameters
    ----------
    image : ndarray (height, width), uint8 or uint16
    pattern : (cols, rows)
        Inner corners per row and per column.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8:
        top = float(img.max()) or 1.0
        img = np.clip(img.astype(np.float64) * (255.0 / top), 0, 255).astype(np.uint8)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(img, tuple(pattern), flags=flags)
    if not found:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
    corners = cv2.cornerSubPix(img, corners, (5, 5), (-1, -1), criteria)
    return corners.reshape(-1, 2).astype(np.float64)


def calibrate_checkerboard(images: Sequence[np.ndarray], *, pattern: tuple[int, int],
                           square_m: float, plane_view: int = 0,
                           fix_k3: bool = True) -> CalibrationResult:
    """Full camera calibration (intrinsics, distortion, pose) from checkerboard views.

    Parameters
    ----------
    images : sequence of ndarray (height, width)
        Views of the same board in different poses (at least three with the
        board tilted, for the focal length to be determined).
    pattern : (cols, rows)
        Inner corners per row and per column.
    square_m : float
        Side of one square [m].
    plane_view : int
        Index (into `images`) of the view with the board lying in the traverse
        plane; its pose becomes the world frame.
    fix_k3 : bool
        Keep ``k3 = 0`` (recommended unless the lens is wide-angle).

    Returns
    -------
    CalibrationResult
        With a :class:`CameraModel`; failed (falsy, calibration None) when
        fewer than three views show the pattern or the plane view does not.

    Notes
    -----
    OpenCV ``findChessboardCorners`` + ``cornerSubPix``, then
    ``calibrateCamera`` (Zhang's method with Levenberg-Marquardt refinement).
    """
    images = list(images)
    if not square_m > 0:
        raise UserError("must be positive", field="square_m", value=square_m)
    if not 0 <= plane_view < len(images):
        raise UserError(f"must index one of the {len(images)} images", field="plane_view",
                        value=plane_view)
    board = _board_points(pattern, square_m)
    obj, img_pts, used = [], [], []
    for i, image in enumerate(images):
        corners = find_checkerboard(image, pattern)
        if corners is not None:
            obj.append(board)
            img_pts.append(corners.astype(np.float32).reshape(-1, 1, 2))
            used.append(i)
    fail = dict(calibration=None, status="failed", rms_px=float("nan"), n_views=len(images),
                n_views_used=len(used), n_points=sum(len(p) for p in img_pts))
    if len(used) < 3:
        return CalibrationResult(message=f"pattern {pattern} found in {len(used)} of "
                                 f"{len(images)} views; need at least 3", **fail)
    if plane_view not in used:
        return CalibrationResult(message=f"pattern not found in the plane view {plane_view}",
                                 **fail)
    height, width = np.asarray(images[0]).shape[:2]
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    rms, k, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img_pts, (width, height), None, None,
                                                     flags=flags)
    per_view = []
    for o, p, rv, tv in zip(obj, img_pts, rvecs, tvecs):
        proj, _ = cv2.projectPoints(o, rv, tv, k, dist)
        per_view.append(float(np.sqrt(np.mean(np.sum((proj - p) ** 2, axis=2)))))
    j = used.index(plane_view)
    rot, _ = cv2.Rodrigues(rvecs[j])
    cam = CameraModel(camera_matrix=k, dist_coeffs=dist.ravel()[:5], rotation=rot,
                      translation=tvecs[j].ravel(), image_size=(width, height))
    return CalibrationResult(calibration=cam, status="ok",
                             message=f"calibrated from {len(used)} views", rms_px=float(rms),
                             n_views=len(images), n_views_used=len(used),
                             n_points=sum(len(p) for p in img_pts),
                             per_view_rms_px=tuple(per_view))


def calibrate_markers(image_px: Any, plane_m: Any, *, camera: CameraModel | None = None
                      ) -> CalibrationResult:
    """Calibration from markers of known position in the traverse plane.

    Parameters
    ----------
    image_px : (n, 2) array
        Marker image positions [px].
    plane_m : (n, 2) array
        The same markers' plane coordinates ``(u, v)`` [m].
    camera : CameraModel, optional
        Known intrinsics and distortion (e.g. from a checkerboard in the lab):
        the pose is then solved (``cv2.solvePnP``, n >= 4) and a
        :class:`CameraModel` is returned; without it a
        :class:`HomographyCalibration` (n >= 4, least squares) is returned.
    """
    xy = _points(image_px, 2, "image_px")
    uv = _points(plane_m, 2, "plane_m")
    if len(xy) != len(uv):
        raise UserError(f"{len(xy)} image points but {len(uv)} plane points", field="plane_m")
    if len(xy) < 4:
        raise UserError("at least 4 markers are needed", field="image_px", value=len(xy))
    fail = dict(calibration=None, status="failed", rms_px=float("nan"), n_views=1,
                n_views_used=0, n_points=len(xy))
    if camera is None:
        hom, _ = cv2.findHomography(uv, xy, 0)
        if hom is None:
            return CalibrationResult(message="markers are degenerate (collinear?)", **fail)
        cal: Calibration = HomographyCalibration(homography=hom)
    else:
        obj = np.column_stack([uv, np.zeros(len(uv))])
        ok, rvec, tvec = cv2.solvePnP(obj, xy, camera.camera_matrix, camera.dist_coeffs,
                                      flags=cv2.SOLVEPNP_ITERATIVE if len(xy) >= 6
                                      else cv2.SOLVEPNP_IPPE)
        if not ok:
            return CalibrationResult(message="solvePnP failed", **fail)
        rot, _ = cv2.Rodrigues(rvec)
        cal = CameraModel(camera_matrix=camera.camera_matrix, dist_coeffs=camera.dist_coeffs,
                          rotation=rot, translation=tvec.ravel(), image_size=camera.image_size)
    resid = cal.plane_to_pixels(uv) - xy
    rms = float(np.sqrt(np.mean(np.sum(resid ** 2, axis=1))))
    return CalibrationResult(calibration=cal, status="ok",
                             message=f"{cal.kind} calibration from {len(xy)} markers",
                             rms_px=rms, n_views=1, n_views_used=1, n_points=len(xy),
                             per_view_rms_px=(rms,))


def save_calibration(calibration: Calibration, path: str | Path) -> Path:
    """Write `calibration` atomically as TOML (``.toml``) or JSON (``.json``)."""
    path = Path(path)
    data = calibration.to_dict()
    if path.suffix == ".json":
        return write_json(data, path)
    if path.suffix != ".toml":
        raise UserError("calibration files end in .toml or .json", file=path, value=path.suffix)
    import tomli_w

    with atomic_path(path) as tmp:
        tmp.write_text(tomli_w.dumps(data))
    return path


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration written by :func:`save_calibration` (or by hand)."""
    path = Path(path)
    if path.suffix == ".json":
        data = read_json(path)
    else:
        from filwind._schema import load_toml

        data = load_toml(path)
    if not isinstance(data, dict):
        raise UserError("must be a table", file=path)
    kind = data.get("kind")
    if kind not in CALIBRATIONS:
        raise UserError(f"kind must be one of {sorted(CALIBRATIONS)}", file=path, field="kind",
                        value=kind)
    return CALIBRATIONS[kind].from_dict(data, file=path)
