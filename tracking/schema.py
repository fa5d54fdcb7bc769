"""Column names of the tables ``filwind track`` and ``filwind synth`` write.

Image coordinates: ``x_px`` to the right (column), ``y_px`` down (row), the
origin at the centre of pixel (0, 0). ``frame`` is int64, 0-based, in file
order; ``t_s`` is the time relative to the trigger (or to the first frame).
Synthetic ground truth uses the same columns, so tracker output and truth
compare row for row. Empty tables keep their columns.
"""

CENTRELINE = ("frame", "t_s", "point", "s_px", "x_px", "y_px", "x_m", "y_m", "width_px", "strength")
VANES = ("frame", "t_s", "vane", "theta_rad", "x_px", "y_px", "gap_px", "gap_m", "contact")
FRAMES = ("frame", "t_s", "status", "n_points")
EVENTS = ("vane", "kind", "t_s", "t_err_s")
FRAME_STATUS = ("ok", "dropped", "corrupt", "no_filament")

__all__ = ["CENTRELINE", "VANES", "FRAMES", "EVENTS", "FRAME_STATUS"]
