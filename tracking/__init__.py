"""filwind tracking: filament centreline and vane pose from high-speed footage."""

from ._footage import DEFAULT_FPS_HZ, Frame, FrameSequence, open_footage, read_sidecar
from ._readers import READERS, FrameReader, parse_hxlink_header
from .calibration import (CALIBRATIONS, CameraModel, HomographyCalibration, ScaleCalibration,
                          calibrate_checkerboard, calibrate_markers, calibrate_scale,
                          load_calibration, save_calibration)
from .synthetic import (Noise, Optics, Photometry, Renderer, SceneGeometry, load_scene,
                        parse_scene, render_frame, synthesize, write_synthetic)
from ._link import Centreline, LinkOptions, link_centreline
from ._cli_track import load_blades
from ._pipeline import TrackOptions, TrackResult, track, write_track
from ._ridge import DETECTORS, RidgeDetector, RidgePoints, detect_ridges, sigma_for_width
from ._vanes import Blade, BladePose, blade_gap, contact_events, fit_angle, measure_blade

__all__: list[str] = [
    # footage I/O (part A)
    "open_footage", "read_sidecar", "Frame", "FrameSequence", "FrameReader", "READERS",
    "DEFAULT_FPS_HZ", "parse_hxlink_header",
    # calibration (part A)
    "CameraModel", "ScaleCalibration", "HomographyCalibration", "CALIBRATIONS",
    "calibrate_scale", "calibrate_checkerboard", "calibrate_markers", "save_calibration",
    "load_calibration",
    # synthetic footage (part A)
    "Renderer", "render_frame", "SceneGeometry", "Optics", "Photometry", "Noise",
    "load_scene", "parse_scene", "synthesize", "write_synthetic",
    # detection and the track pipeline (part B)
    "track", "write_track", "TrackOptions", "TrackResult", "detect_ridges", "sigma_for_width",
    "RidgePoints", "RidgeDetector", "DETECTORS", "link_centreline", "LinkOptions", "Centreline",
    "Blade", "BladePose", "measure_blade", "fit_angle", "blade_gap", "contact_events",
    "load_blades",
]
