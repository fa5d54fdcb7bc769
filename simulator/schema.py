"""Column names of the tables ``filwind simulate`` writes, declared once.

Conventions: SI units, unit suffix in every physical column; ``node`` and
``element`` are 1-based as in the paper (Node 1 is the displacement-constraint
point); ``s_m`` is the arc-length station along the undeformed mesh measured
from Node 1 (for an axially moving filament: the fixed-mesh Eulerian
coordinate). Empty tables keep their columns.
"""

NODES = ("t_s", "node", "x_m", "y_m", "z_m", "rx_x", "rx_y", "rx_z")
TENSION = ("t_s", "element", "s_m", "tension_N")
ENERGY = ("t_s", "kinetic_J", "strain_J", "gravity_J", "dissipated_J", "external_work_J")
CONTACTS = ("t_s", "body", "normal_N", "friction_N", "gap_m", "s_m")
EVENTS = ("body", "kind", "start_s", "end_s", "reversal")
#: rotor pose of every vane at each output instant (written only when the
#: scene has a traverse); the blade outline in the rotor frame, the rotor
#: pivots and the traverse plane are in summary.json under "traverse".
VANES = ("t_s", "rotor", "vane", "theta_rad", "pivot_x_m", "pivot_y_m", "pivot_z_m")

__all__ = ["NODES", "TENSION", "ENERGY", "CONTACTS", "EVENTS", "VANES"]
