"""filwind tracking: filament centreline and vane pose from high-speed footage."""

from ._footage import DEFAULT_FPS_HZ, Frame, FrameSequence, open_footage, read_sidecar
from ._readers import READERS, FrameReader, parse_hxlink_header
from .synthetic import (Noise, Optics, Photometry, Renderer, SceneGeometry, render_frame)

__all__: list[str] = [
    # footage I/O (part A)
    "open_footage", "read_sidecar", "Frame", "FrameSequence", "FrameReader", "READERS",
    "DEFAULT_FPS_HZ", "parse_hxlink_header",
    # synthetic footage (part A)
    "Renderer", "render_frame", "SceneGeometry", "Optics", "Photometry", "Noise",
]
