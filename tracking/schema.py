"""Column names of the tables ``filwind track`` and ``filwind synth`` write.

Image coordinates: ``x_px`` to the right (column), ``y_px`` down (row), the
origin at the centre of pixel (0, 0). ``frame`` is int64, 0-based, in file
order; ``t_s`` is the time relative to the trigger (or to the first frame).
Synthetic ground truth uses the same columns, so tracker output and truth
compare row for row. Empty tables keep their columns.

Shared conventions (tracker and ``filwind synth`` truth): ``t_s`` is the
mid-exposure time of the frame. ``vane`` is an int id (0 = vane A, 1 = vane
B in a parametric scene; for a simulation the mapping to rotor/vane is in
``truth/summary.json``). ``theta_rad`` is the blade direction (pivot to tip)
from image +x toward +y. ``gap_px`` is the distance from the blade outline to
the filament's rail point (its centreline crossing of the rail row) minus
half the filament width: 0 touching, negative inside the blade; ``x_px,
y_px`` of a vane row are the outline point nearest it; ``contact`` is
``gap_px <= 0``. ``EVENTS.kind`` is ``"contact_start"`` (gap falls to 0) or
``"contact_end"`` (gap rises from 0); parametric truth events carry
``t_err_s = 0``. Truth rendered from a simulation has no rail row: its gap is
the image distance between the projected blade and centreline minus both
half widths, and its events ``t_err_s`` is the 0.1-frame search step.
``strength`` in truth is the filament contrast [DN]. ``x_m, y_m`` are
reference-plane coordinates of the calibration (:mod:`tracking.calibration`).

Tracker specifics (``filwind track``): the rail row comes from the vane file
(``rail_y_px``) or ``--rail-y-px``; without one ``gap_px`` is taken at the
filament point nearest the blade. ``contact`` has hysteresis: it starts at
``gap_px <= 0`` and ends only at ``gap_px > contact_band_px`` (1 px), so a
filament riding on a vane does not flicker; event times are the zero
crossings of the gap fitted over neighbouring frames, ``t_err_s`` their
standard error. Centreline ``strength`` is the bar contrast above the local
background [DN] and ``width_px`` the equivalent bar width; ``frames`` has an
extra ``reason`` column (why a frame is dropped/corrupt/no_filament).
"""

CENTRELINE = ("frame", "t_s", "point", "s_px", "x_px", "y_px", "x_m", "y_m", "width_px", "strength")
VANES = ("frame", "t_s", "vane", "theta_rad", "x_px", "y_px", "gap_px", "gap_m", "contact")
FRAMES = ("frame", "t_s", "status", "n_points")
EVENTS = ("vane", "kind", "t_s", "t_err_s")
FRAME_STATUS = ("ok", "dropped", "corrupt", "no_filament")

__all__ = ["CENTRELINE", "VANES", "FRAMES", "EVENTS", "FRAME_STATUS"]
