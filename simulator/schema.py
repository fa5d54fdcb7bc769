"""Column names of the tables ``filwind simulate`` writes, declared once.

Conventions: SI units, unit suffix in every physical column; ``node`` and
``element`` are 1-based as in the paper (Node 1 is the displacement-constraint
point); ``s_m`` is the arc-length station along the undeformed mesh measured
from Node 1 (for an axially moving filament: the fixed-mesh Eulerian
coordinate). Empty tables keep their columns.

Winder tables (written when a scene has winder bodies, docs/winder.md):

- ``contacts``: one row per body and output instant. ``body`` is
  ``vane_A1`` .. ``vane_A3``, ``vane_B1`` .. ``vane_B3`` (rotor, 1-based vane),
  ``slot_1``/``slot_2`` (guide-slot edges), ``eyelet``, ``contact_roller``,
  ``package``, ``winding_point`` (nip friction at Node 1); ``normal_N`` and
  ``friction_N`` are summed force magnitudes on the filament, ``gap_m`` the
  smallest signed clearance (negative = penetration; ``inf`` if unknown) and
  ``s_m`` the mesh station of that point. Forces are samples at the output
  instants, not maxima over the interval.
- ``events``: intervals ``[start_s, end_s]`` of ``kind`` ``contact`` or
  ``no_contact`` per body, changes placed midway between samples; body
  ``traverse`` is "any vane in contact", and its no-contact intervals between
  contacts of different rotors carry ``reversal = True``.
- ``vanes``: pose of every vane. ``rotor`` is ``"A"``/``"B"``, ``vane`` 1..3,
  ``theta_rad`` the vane angle ``phi`` (including the ``2 pi (vane-1)/3``
  offset), ``pivot_*_m`` the rotor axis point in that rotor's blade plane
  (rotor axes are parallel to ``+z``). A point ``(u, w)`` of the blade outline
  (rotor frame, summary.json ``traverse.rotors.<rotor>.blade_outline_uw_m``,
  a polyline [m], edge half thickness ``traverse.blade_edge_radius_m``) is at
  world ``(px + u cos phi - w sin phi, py + u sin phi + w cos phi, pz)``, i.e.
  ``phi`` is measured from ``+x`` toward ``+y``. summary.json ``traverse`` also
  gives the traverse plane (``plane_z_m``, normal ``plane_normal``), the path
  line ``path_y_m`` / ``path_xy_m``, stroke, speeds and the handover offset.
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
