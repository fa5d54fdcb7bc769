"""Scene sections of the winder bodies: ``[traverse]``, ``[eyelet]``, ``[contact_roller]``, ``[package]``.

Every body section may hold a ``contact`` sub-table (the law of that body):

``law`` (``"hertz_ln"`` default, ``"hunt_crossley"``, ``"linear"``),
``stiffness`` (``K`` [N/m^n]; [N/m] for ``linear``), ``exponent`` (1.5),
``restitution`` (0.7), ``impact_speed_m_s`` (reference approach speed of the
hysteresis damping; default the traverse speed for vanes, else 1 m/s),
``damping_N_s_m`` (linear law), friction: either ``friction_fit`` (a TOML
written by ``filwind friction``, path relative to the scene file) or ``mu``
(constant, 0 = frictionless), and ``friction_regularisation_m_s`` (0.01).

``[traverse]``: ``stroke_m`` and ``traverse_speed_m_s`` (required),
``plane_z_m`` (required), ``path_y_m`` (0), ``start_position_m`` (default: where
the initial filament chord crosses the plane), ``handover_offset_s`` (0),
``phase_error_rad`` (0), ``ramp_s`` (0: rotors at speed from ``t = 0``;
else a cosine start-up from rest, as the line speed), ``n_vanes`` (3), ``rotor_speed_rpm`` (optional; must
equal the value implied by speed and stroke), ``eccentric_m`` (0.01),
``plane_gap_m`` (0.004), ``hub_radius_m`` (0.02), ``edge_radius_m``
(5e-4), ``profile_points_m`` (optional blade polyline ``[[u, w], ...]`` in the
rotor frame) or ``profile_arc`` (optional ``{centre_m = [u, w], radius_m,
start_rad, end_rad}``), ``slot`` (true), ``slot_clearance_m`` (1e-4),
``path_radius_m`` (default: a straight path; required for a stroke above 90 mm:
the signed radius of the circular guide rail of the paper's Fig. 8b, see
``simulator._traverse.TraversePath``; ``|R|`` must exceed half the stroke).

``[eyelet]``: ``centre_m``, ``bore_radius_m``, ``amplitude_m`` ([0, 0, 0]),
``frequency_hz`` (0).

``[contact_roller]``: ``centre_m``, ``axis`` ([1, 0, 0]), ``radius_m``,
``length_m``, ``pressing_force_N`` (on the package), ``surface_speed_m_s``
(default the line speed).

``[package]``: ``centre_m``, ``axis`` ([1, 0, 0]), ``radius_m``, ``length_m``,
``surface_speed_m_s`` (default the line speed), ``contact`` (the law; the
filament may touch the package surface), ``nip_force_N`` (default the contact
roller's pressing force), ``nip_mu`` (0.3), ``nip_regularisation_m_s`` (0.05).
Node 1 must lie on the package surface (it is the winding point) and its
coordinates across the package axis should be fixed by ``[[fixed]]``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from filwind._errors import UserError
from filwind._schema import Field, nonnegative, one_of, parse_section, positive, vector

from ._bodies import (ContactBody, ContactRoller, Eyelet, RigidMotion, Shape, Traverse, VanePoses,
                      WinderSummary, WindingPoint)
from ._contact import NORMAL_LAWS, ConstantMu, CoulombFriction, LinearMu, make_normal_law
from ._geometry import SegmentsTarget
from ._sections import Section, register_section
from ._traverse import Blade, design_traverse

__all__ = ["CONTACT_FIELDS", "GuideRail", "make_contact"]


def _restitution(x: Any) -> str | None:
    return None if 0.0 < x <= 1.0 else "must lie in (0, 1]"


def _at_least_one(x: Any) -> str | None:
    return None if x >= 1.0 else "must be >= 1"


CONTACT_FIELDS = (
    Field("law", str, default="hertz_ln", check=one_of(*NORMAL_LAWS)),
    Field("stiffness", float, default=2.0e7, check=positive,
          doc="K [N/m^n] (physics.md §4: solid PET on steel 1.3-3.5e7 N/m^1.5)"),
    Field("exponent", float, default=1.5, check=_at_least_one),
    Field("restitution", float, default=0.7, check=_restitution),
    Field("impact_speed_m_s", float, default=None, check=positive),
    Field("damping_N_s_m", float, default=0.0, check=nonnegative),
    Field("friction_fit", str, default=None),
    Field("mu", float, default=None, check=nonnegative),
    Field("friction_regularisation_m_s", float, default=0.01, check=positive),
)


def _parse_contact(raw, *, where: str, file, impact_default: float) -> dict:
    c = parse_section(raw, CONTACT_FIELDS, where=where, file=file)
    if c["impact_speed_m_s"] is None:
        c["impact_speed_m_s"] = impact_default
    if c["friction_fit"] is not None and c["mu"] is not None:
        raise UserError("give friction_fit or mu, not both", file=file, field=f"{where}.mu", value=c["mu"])
    if c["friction_fit"] is not None:
        path = Path(c["friction_fit"])
        if not path.is_absolute() and file is not None:
            path = Path(file).parent / path
        from ._friction import load_fit
        c["fit"] = load_fit(path)
        c["friction_fit"] = str(path)
    return c


def make_contact(c: dict, *, source: str = ""):
    """``(NormalLaw, CoulombFriction | None)`` from a resolved ``contact`` table."""
    law = make_normal_law(c["law"], stiffness=c["stiffness"], exponent=c["exponent"],
                          restitution=c["restitution"], impact_speed_m_s=c["impact_speed_m_s"],
                          damping_N_s_m=c["damping_N_s_m"])
    if c.get("fit") is not None:
        f = c["fit"]
        mu = LinearMu(f["mu0"], f["slope_s_m"], f["v_min_m_s"], f["v_max_m_s"], source=c["friction_fit"])
    elif c.get("mu"):
        mu = ConstantMu(c["mu"])
    else:
        return law, None
    return law, CoulombFriction(mu, regularisation_m_s=c["friction_regularisation_m_s"])


def _line_speed(scene: dict) -> float:
    return abs(scene["transport"]["speed_m_s"]) if scene.get("transport") else 0.0


def _chord(scene: dict) -> tuple[np.ndarray, np.ndarray]:
    fil = scene["filament"]
    return np.asarray(fil["start_m"], float), np.asarray(fil["end_m"], float)


# ----------------------------------------------------------------------- traverse

_TRAVERSE = (
    Field("stroke_m", float, check=positive), Field("traverse_speed_m_s", float, check=positive),
    Field("plane_z_m", float), Field("path_y_m", float, default=0.0),
    Field("start_position_m", float, default=None),
    Field("handover_offset_s", float, default=0.0), Field("phase_error_rad", float, default=0.0),
    Field("n_vanes", int, default=3, check=lambda n: None if n >= 1 else "must be at least 1"),
    Field("rotor_speed_rpm", float, default=None, check=positive),
    Field("eccentric_m", float, default=0.01, check=nonnegative),
    Field("plane_gap_m", float, default=0.004, check=nonnegative),
    Field("hub_radius_m", float, default=0.02, check=positive),
    Field("edge_radius_m", float, default=5e-4, check=positive),
    Field("profile_points_m", list, default=None),
    Field("profile_arc", dict, default=None),
    Field("ramp_s", float, default=0.0, check=nonnegative),
    Field("slot", bool, default=True),
    Field("slot_clearance_m", float, default=1e-4, check=nonnegative),
    Field("path_radius_m", float, default=None, check=lambda r: None if r != 0 else "must not be 0"),
    Field("contact", dict, default=None),
)
_ARC = (Field("centre_m", list, check=vector(2)), Field("radius_m", float, check=positive),
        Field("start_rad", float), Field("end_rad", float))


def _blade(t: dict, file) -> Blade | None:
    if t["profile_points_m"] is not None and t["profile_arc"] is not None:
        raise UserError("give profile_points_m or profile_arc, not both", file=file,
                        field="traverse.profile_arc")
    if t["profile_points_m"] is not None:
        pts = t["profile_points_m"]
        if len(pts) < 2 or any(vector(2)(p) for p in pts if isinstance(p, list)) or \
                not all(isinstance(p, list) for p in pts):
            raise UserError("must be a list of at least two [u, w] points [m]", file=file,
                            field="traverse.profile_points_m", value=pts)
        return Blade(np.asarray(pts, float), None, t["edge_radius_m"])
    if t["profile_arc"] is not None:
        a = parse_section(t["profile_arc"], _ARC, where="traverse.profile_arc", file=file)
        if a["end_rad"] <= a["start_rad"]:
            raise UserError("must exceed start_rad", file=file, field="traverse.profile_arc.end_rad",
                            value=a["end_rad"])
        return Blade.from_arc(a["centre_m"], a["radius_m"], a["start_rad"], a["end_rad"],
                              edge_radius_m=t["edge_radius_m"])
    return None


def _path_radius(t: dict) -> float:
    r = t.get("path_radius_m")
    return math.inf if r is None else float(r)


def _traverse_geometry(t: dict, *, file=None):
    blade = _blade(t, file)
    try:
        return design_traverse(
            stroke_m=t["stroke_m"], traverse_speed_m_s=t["traverse_speed_m_s"], z_plane_m=t["plane_z_m"],
            y_path_m=t["path_y_m"], start_position_m=t["start_position_m"],
            handover_offset_s=t["handover_offset_s"], phase_error_rad=t["phase_error_rad"],
            n_vanes=t["n_vanes"], eccentric_m=t["eccentric_m"], plane_gap_m=t["plane_gap_m"],
            hub_radius_m=t["hub_radius_m"], edge_radius_m=t["edge_radius_m"], blade=blade,
            ramp_s=t["ramp_s"], contact_offset_m=t.get("filament_radius_m", 0.0) + t["edge_radius_m"],
            path_radius_m=_path_radius(t))
    except ValueError as err:
        msg = str(err)
        fld = ("traverse.stroke_m" if "package width" in msg else
               "traverse.start_position_m" if "start position" in msg else
               "traverse.path_radius_m" if "path radius" in msg or "curved path" in msg else
               "traverse.profile_points_m" if blade is not None and t["profile_points_m"] is not None else
               "traverse.profile_arc" if blade is not None else "traverse.hub_radius_m")
        raise UserError(msg, file=file, field=fld) from err


def parse_traverse(raw, *, file=None, scene: dict) -> dict:
    t = parse_section(raw, _TRAVERSE, where="traverse", file=file)
    # resolved only: the handover is timed between the blade faces at the filament
    t["filament_radius_m"] = scene["filament"]["radius_m"]
    start, end = _chord(scene)
    if (start[2] - t["plane_z_m"]) * (end[2] - t["plane_z_m"]) > 0:
        raise UserError(f"the filament chord (z from {start[2]:.6g} to {end[2]:.6g} m) never crosses the "
                        "traverse plane: the vanes cannot reach the filament path", file=file,
                        field="traverse.plane_z_m", value=t["plane_z_m"])
    f = (t["plane_z_m"] - start[2]) / (end[2] - start[2])
    cross = start + f * (end - start)
    # the vane pushing toward +x touches the filament with its face: its mid-line is
    # behind the filament axis by (filament radius + edge half thickness) / sin(beta),
    # beta the angle between the blade and the path (radial blade from pivot A)
    probe = _traverse_geometry({**t, "start_position_m": 0.0, "handover_offset_s": 0.0}, file=file)
    rel = np.array([cross[0], t["path_y_m"]]) - probe.rotors[0].pivot[:2]
    sin_beta = abs(rel[1]) / float(np.hypot(*rel))
    contact_offset = (scene["filament"]["radius_m"] + t["edge_radius_m"]) / max(sin_beta, 1e-3)
    if t["start_position_m"] is None:
        t["start_position_m"] = float(cross[0]) - contact_offset
    slack = t["slot_clearance_m"] / 2 + 1e-9 if t["slot"] else t["edge_radius_m"]
    if abs(cross[1] - float(probe.path.y(cross[0]))) > slack:
        raise UserError(f"the filament crosses the traverse plane at y = {cross[1]:.6g} m, off the vane "
                        "path", file=file, field="traverse.path_y_m", value=t["path_y_m"])
    if t["rotor_speed_rpm"] is not None:
        implied = 30.0 * t["traverse_speed_m_s"] / (t["n_vanes"] * t["stroke_m"])
        if abs(t["rotor_speed_rpm"] - implied) > 5e-3 * implied:
            raise UserError(f"inconsistent with the stroke: {t['n_vanes']} vanes sweeping "
                            f"{t['stroke_m']} m at {t['traverse_speed_m_s']} m/s need {implied:.6g} rpm",
                            file=file, field="traverse.rotor_speed_rpm", value=t["rotor_speed_rpm"])
    geometry = _traverse_geometry(t, file=file)
    x0 = geometry.path_crossings([0.0])[0, 0]
    if not np.isfinite(x0) or x0 > cross[0] - contact_offset + 1e-9:
        raise UserError(f"at t = 0 the mid-line of the pushing vane is at x = {x0:.6g} m, which penetrates "
                        f"the filament crossing the plane at x = {cross[0]:.6g} m (the vane must be at "
                        f"most at x = {cross[0] - contact_offset:.6g} m)", file=file,
                        field="traverse.start_position_m", value=t["start_position_m"])
    t["contact"] = _parse_contact(t["contact"], where="traverse.contact", file=file,
                                  impact_default=t["traverse_speed_m_s"])
    t["rotor_speed_rpm"] = geometry.rotor_speed_rpm
    return t


class GuideRail(ContactBody):
    """The guide slot along a curved traverse path: two rails, labelled ``slot_1`` (``+n``
    side) and ``slot_2``, concentric with the path arc at ``+-(r_f + clearance/2 + edge)``,
    at the traverse plane and both blade planes, over the stroke and 10 mm beyond each end
    (the straight slot of :class:`~simulator._bodies.Traverse`, bent to the arc).

    Parameters
    ----------
    law, friction
        The traverse's contact law.
    geometry : TraverseGeometry
        With a finite ``path_radius_m``.
    clearance_m, edge_radius_m : float
        Slot play across the path and rail edge half thickness [m].
    """

    static = True   # fixed rails: geometry built once, compiled contact path

    def __init__(self, law, friction, geometry, *, clearance_m: float, edge_radius_m: float) -> None:
        super().__init__(law, friction)
        self.geometry = geometry
        self.clearance = float(clearance_m)
        self.edge = float(edge_radius_m)
        self.labels = ("slot_1", "slot_2")

    def bind(self, model) -> None:
        super().bind(model)
        g = self.geometry
        r = g.path_radius_m
        centre = np.array([0.0, g.y_path_m + r])
        off = self.r_f + self.clearance / 2 + self.edge
        half = math.asin(min((g.stroke_m / 2 + 0.01) / abs(r), 1.0))
        # angles of the arc about its centre (the path at -sgn(R) e_y from the centre)
        a = np.linspace(-half, half, 65) - math.copysign(math.pi / 2, r)
        zs = sorted({g.z_plane_m} | {float(rot.pivot[2]) for rot in g.rotors})
        still = RigidMotion.at_rest()
        self.rails = []
        for sgn, label in ((1.0, "slot_1"), (-1.0, "slot_2")):
            rad = abs(r) - math.copysign(1.0, r) * sgn * off      # the +y side is nearer the centre for R > 0
            xy = centre + rad * np.stack([np.cos(a), np.sin(a)], axis=1)
            A = np.concatenate([np.column_stack([xy[:-1], np.full(len(xy) - 1, z)]) for z in zs])
            B = np.concatenate([np.column_stack([xy[1:], np.full(len(xy) - 1, z)]) for z in zs])
            self.rails.append(Shape(label, SegmentsTarget(A, B), self.edge, still))

    def shapes(self, t, box):
        return self.rails


def build_traverse(t: dict, model) -> list:
    geometry = _traverse_geometry(t)
    law, friction = make_contact(t["contact"])
    curved = math.isfinite(geometry.path_radius_m)
    clearance = t["slot_clearance_m"] if t["slot"] and not curved else -1.0
    out = [Traverse(law, friction, geometry, slot_clearance_m=clearance,
                    slot_edge_radius_m=t["edge_radius_m"]), VanePoses(geometry)]
    if curved and t["slot"]:
        out.append(GuideRail(law, friction, geometry, clearance_m=t["slot_clearance_m"],
                             edge_radius_m=t["edge_radius_m"]))
    return out


# ------------------------------------------------------------------------ eyelet

_EYELET = (Field("centre_m", list, check=vector(3)), Field("bore_radius_m", float, check=positive),
           Field("amplitude_m", list, default=[0.0, 0.0, 0.0], check=vector(3)),
           Field("frequency_hz", float, default=0.0, check=nonnegative),
           Field("contact", dict, default=None))


def parse_eyelet(raw, *, file=None, scene: dict) -> dict:
    e = parse_section(raw, _EYELET, where="eyelet", file=file)
    start, end = _chord(scene)
    c = np.asarray(e["centre_m"], float)
    d = (end - start) / np.linalg.norm(end - start)
    off = np.linalg.norm((c - start) - ((c - start) @ d) * d)
    if off >= e["bore_radius_m"] - scene["filament"]["radius_m"]:
        raise UserError(f"the initial filament passes {off:.6g} m from the eyelet centre, outside its bore",
                        file=file, field="eyelet.centre_m", value=e["centre_m"])
    e["contact"] = _parse_contact(e["contact"], where="eyelet.contact", file=file, impact_default=1.0)
    e["axis"] = d.tolist()           # the bore axis: along the initial filament
    return e


def build_eyelet(e: dict, model) -> list:
    law, friction = make_contact(e["contact"])
    return [Eyelet(law, friction, centre_m=e["centre_m"], bore_radius_m=e["bore_radius_m"], axis=e["axis"],
                   amplitude_m=e["amplitude_m"], frequency_hz=e["frequency_hz"])]


# ------------------------------------------------------------- roller and package

_CYLINDER = (Field("centre_m", list, check=vector(3)),
             Field("axis", list, default=[1.0, 0.0, 0.0], check=vector(3)),
             Field("radius_m", float, check=positive), Field("length_m", float, check=positive),
             Field("surface_speed_m_s", float, default=None, check=nonnegative),
             Field("contact", dict, default=None))
_ROLLER = _CYLINDER + (Field("pressing_force_N", float, check=positive),)
_PACKAGE = _CYLINDER + (Field("nip_force_N", float, default=None, check=positive),
                        Field("nip_mu", float, default=0.3, check=nonnegative),
                        Field("nip_regularisation_m_s", float, default=0.05, check=positive))


def _axis_distance(p, c) -> float:
    axis = np.asarray(c["axis"], float)
    axis /= np.linalg.norm(axis)
    rel = np.asarray(p, float) - np.asarray(c["centre_m"], float)
    return float(np.linalg.norm(rel - (rel @ axis) * axis))


def _check_chord_outside(c: dict, scene: dict, where: str, file) -> None:
    start, end = _chord(scene)
    r_f = scene["filament"]["radius_m"]
    s = np.linspace(0.0, 1.0, 401)[:, None]
    clearance = min(_axis_distance(p, c) for p in start + s * (end - start)) - c["radius_m"] - r_f
    if clearance < -1e-9:
        raise UserError(f"the initial filament penetrates the cylinder by {-clearance:.6g} m", file=file,
                        field=f"{where}.centre_m", value=c["centre_m"])


def _parse_cylinder(raw, fields, *, where: str, file, scene: dict) -> dict:
    """Parse a rotating cylinder section; the surface speed defaults to the line speed."""
    c = parse_section(raw, fields, where=where, file=file)
    if c["surface_speed_m_s"] is None:
        c["surface_speed_m_s"] = _line_speed(scene)
    return c


def _finish_cylinder(c: dict, *, where: str, file, scene: dict) -> dict:
    """Refuse an initial filament inside the cylinder and parse its contact table."""
    _check_chord_outside(c, scene, where, file)
    c["contact"] = _parse_contact(c["contact"], where=f"{where}.contact", file=file, impact_default=1.0)
    return c


def _cylinder(c: dict, name: str) -> ContactRoller:
    law, friction = make_contact(c["contact"])
    return ContactRoller(law, friction, centre_m=c["centre_m"], axis=c["axis"], radius_m=c["radius_m"],
                         length_m=c["length_m"], surface_speed_m_s=c["surface_speed_m_s"], name=name)


def parse_roller(raw, *, file=None, scene: dict) -> dict:
    c = _parse_cylinder(raw, _ROLLER, where="contact_roller", file=file, scene=scene)
    return _finish_cylinder(c, where="contact_roller", file=file, scene=scene)


def build_roller(c: dict, model) -> list:
    return [_cylinder(c, "contact_roller")]


def parse_package(raw, *, file=None, scene: dict) -> dict:
    c = _parse_cylinder(raw, _PACKAGE, where="package", file=file, scene=scene)
    if c["nip_force_N"] is None:
        roller = scene.get("contact_roller")
        if roller is None:
            raise UserError("required when the scene has no [contact_roller] (its pressing force is the "
                            "nip force)", file=file, field="package.nip_force_N")
        c["nip_force_N"] = roller["pressing_force_N"]
    start, _ = _chord(scene)
    r_f = scene["filament"]["radius_m"]
    d = _axis_distance(start, c)
    if abs(d - c["radius_m"] - r_f) > max(1e-6, 1e-3 * c["radius_m"]):
        raise UserError(f"Node 1 (the winding point, filament.start_m) is {d:.6g} m from the package axis; "
                        f"it must lie on the surface at radius + filament radius = {c['radius_m'] + r_f:.6g} m",
                        file=file, field="package.radius_m", value=c["radius_m"])
    return _finish_cylinder(c, where="package", file=file, scene=scene)


def build_package(c: dict, model) -> list:
    return [_cylinder(c, "package"),
            WindingPoint(axis=c["axis"], normal_force_N=c["nip_force_N"], mu=c["nip_mu"],
                         regularisation_m_s=c["nip_regularisation_m_s"])]


def _with_summary(build):
    """Append one :class:`WinderSummary` per model to a section's components."""
    def wrapped(resolved, model):
        comps = build(resolved, model)
        if not any(isinstance(c, WinderSummary) for c in model.components):
            comps.append(WinderSummary())
        return comps
    return wrapped


register_section(Section("traverse", parse_traverse, _with_summary(build_traverse),
                         "rotary-vane traverse: two counter-rotating rotors of vanes and a guide slot"))
register_section(Section("eyelet", parse_eyelet, _with_summary(build_eyelet), "guide eyelet (fixed or moving bore)"))
register_section(Section("contact_roller", parse_roller, _with_summary(build_roller),
                         "contact roller: rotating cylinder pressed on the package"))
register_section(Section("package", parse_package, _with_summary(build_package),
                         "package: rotating cylinder with the winding point at Node 1"))
