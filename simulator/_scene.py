"""TOML scene files: schema, defaults, validation and model assembly.

A scene is one TOML file. Core sections (all keys carry SI unit suffixes;
``node`` numbers are 1-based, Node 1 at ``filament.start_m``):

``[scene]`` ``name``, ``t_end_s`` (required), ``output_dt_s`` (required).

``[filament]`` (required) ``start_m``, ``end_m`` (3-vectors of the chord),
``length_m`` (unstretched length; default the chord length, shorter = pre-stretch,
longer needs ``initial_shape = "catenary"``), ``n_elements``,
``linear_density_kg_m``, either ``axial_stiffness_N`` or
``youngs_modulus_Pa`` (then ``EA = E pi r^2``), ``bending_stiffness_N_m2``
(default ``E pi r^4 / 4``, required when ``axial_stiffness_N`` is given),
``axial_damping_N_s``, ``bending_damping_N_m2_s`` (Kelvin--Voigt),
``radius_m``, ``initial_shape`` (``"straight"`` or ``"catenary"``: the
inextensible catenary of ``length_m`` between the chord ends, sagging along
gravity).

``[transport]`` ``speed_m_s``, ``ramp_s``: axial line speed (ALE mesh).

``[gravity]`` ``acceleration_m_s2``.

``[tension]`` ``node``, ``force_N``, ``direction`` (``"tangent"``: along the
filament leaving the span at that node, or a 3-vector dead-load direction).

``[[fixed]]`` ``node``, ``coordinates`` (subset of ``x y z rx_x rx_y rx_z``).

``[[prescribed]]`` ``node``, ``coordinates``, ``amplitude_m``,
``frequency_hz``, ``phase_rad`` (one per coordinate): harmonic motion
``x0 + A (sin(2 pi f t + phase) - sin(phase))``.

``[initial]`` ``amplitude_m`` (3-vector), ``half_waves``: initial displacement
``A sin(n pi s / L)`` added to the shape (a plucked string; at rest).

``[integrator]`` ``name`` and the :class:`~simulator.integrators.IntegratorOptions`
fields, plus ``max_wall_s`` (0 = no limit).

``[constraints]`` ``method`` (``"eliminate"``: exact elimination of fixed and
prescribed coordinates; ``"baumgarte"``: DAE with Baumgarte stabilisation),
``baumgarte_alpha_1_s``, ``baumgarte_beta_1_s``.

``[output]`` ``nodes`` (1-based list; empty = all), ``tension_at_nodes``.

``[uncertain]`` (optional) marks uncertain input parameters by dotted key,
``"filament.youngs_modulus_Pa" = { u = 0.25, relative = true }`` or
``"traverse.handover_offset_s" = { u = 2.0e-5 }``: ``u`` the standard
uncertainty (absolute, in the SI unit of the key, or a fraction of the
value with ``relative = true``) and ``distribution`` the shape the Monte
Carlo study draws from, each with mean x and standard deviation u:
``"normal"`` (default), ``"uniform"`` (a rectangular range x +- u sqrt(3),
for a value known only to lie in a range) or ``"lognormal"`` (positive
values only: for a positive parameter with a large relative u, such as a
contact stiffness known to a factor). The
key must name a number the scene file sets. The section does not change the
simulation; it tells the validation which input-parameter runs to make
(:func:`perturb_scene`).

Any other top-level table must be a section registered in
:data:`simulator._sections.SECTIONS` (modules register theirs when
``simulator`` is imported); it is parsed by its ``parse`` and built into
components only when the scene declares it. Anything else is a
:class:`~filwind.UserError` naming the key.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from scipy.optimize import brentq

from filwind._errors import UserError
from filwind._schema import (REQUIRED, Field, load_toml, nonnegative, one_of, parse_section,
                             positive, vector)

from ._loads import COORDINATE_NAMES, EndTension, Gravity, HarmonicMotion, Restraint, TransportSpeed
from ._model import CONSTRAINT_METHODS, FilamentModel
from ._sections import SECTIONS
from . import _winder_sections  # noqa: F401  (registers the winder body sections)

__all__ = ["Scene", "SceneRun", "load_scene", "parse_scene", "build_model", "simulate_scene",
           "CORE_SECTIONS", "marked_parameters", "perturb_scene", "set_marked"]


def _int_positive(x: Any) -> str | None:
    return None if x >= 1 else "must be at least 1"


def _coordinate_list(x: Any) -> str | None:
    if not x or not all(isinstance(c, str) and c in COORDINATE_NAMES for c in x):
        return f"must be a non-empty list of names from {list(COORDINATE_NAMES)}"
    if len(set(x)) != len(x):
        return "must not repeat a coordinate"
    return None


def _finite_list(x: Any) -> str | None:
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in x):
        return "must be a list of finite numbers"
    return None


def _int_list(x: Any) -> str | None:
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in x):
        return "must be a list of node numbers >= 1"
    return None


def _direction(x: Any) -> str | None:
    if isinstance(x, str):
        return None if x == "tangent" else 'must be "tangent" or a 3-vector'
    reason = vector(3)(x)
    if reason:
        return reason
    return None if any(v != 0 for v in x) else "must not be the zero vector"


_SCENE = (Field("name", str, default="scene"),
          Field("t_end_s", float, check=positive, doc="simulated time [s]"),
          Field("output_dt_s", float, check=positive, doc="output sampling interval [s]"))

_FILAMENT = (
    Field("start_m", list, default=[0.0, 0.0, 0.0], check=vector(3)),
    Field("end_m", list, check=vector(3)),
    Field("length_m", float, default=None, check=positive),
    Field("n_elements", int, default=16, check=_int_positive),
    Field("linear_density_kg_m", float, check=positive),
    Field("axial_stiffness_N", float, default=None, check=positive),
    Field("youngs_modulus_Pa", float, default=None, check=positive),
    Field("bending_stiffness_N_m2", float, default=None, check=nonnegative),
    Field("axial_damping_N_s", float, default=0.0, check=nonnegative),
    Field("bending_damping_N_m2_s", float, default=0.0, check=nonnegative),
    Field("radius_m", float, default=0.0, check=nonnegative),
    Field("initial_shape", str, default="straight", check=one_of("straight", "catenary")),
)
_TRANSPORT = (Field("speed_m_s", float, default=0.0),
              Field("ramp_s", float, default=0.0, check=nonnegative))
_GRAVITY = (Field("acceleration_m_s2", list, default=[0.0, 0.0, -9.81], check=vector(3)),)
_TENSION = (Field("node", int, default=None, check=_int_positive),
            Field("force_N", float, check=nonnegative),
            Field("direction", (str, list), default="tangent", check=_direction))
_FIXED = (Field("node", int, check=_int_positive),
          Field("coordinates", list, default=["x", "y", "z"], check=_coordinate_list))
_PRESCRIBED = (Field("node", int, check=_int_positive),
               Field("coordinates", list, check=_coordinate_list),
               Field("amplitude_m", list, check=_finite_list),
               Field("frequency_hz", list, check=_finite_list),
               Field("phase_rad", list, default=None, check=_finite_list))
_INITIAL = (Field("amplitude_m", list, default=[0.0, 0.0, 0.0], check=vector(3)),
            Field("half_waves", int, default=1, check=_int_positive))
_CONSTRAINTS = (Field("method", str, default="eliminate", check=one_of(*CONSTRAINT_METHODS)),
                Field("baumgarte_alpha_1_s", float, default=10.0, check=nonnegative),
                Field("baumgarte_beta_1_s", float, default=10.0, check=nonnegative))
_OUTPUT = (Field("nodes", list, default=[], check=_int_list),
           Field("tension_at_nodes", bool, default=False))

#: loads that exist only when declared (resolved to None otherwise)
_OPT_IN = ("gravity", "tension")

#: core section name -> (fields, is array of tables, required)
CORE_SECTIONS: dict[str, tuple[tuple[Field, ...], bool, bool]] = {
    "scene": (_SCENE, False, True), "filament": (_FILAMENT, False, True),
    "transport": (_TRANSPORT, False, False), "gravity": (_GRAVITY, False, False),
    "tension": (_TENSION, False, False), "fixed": (_FIXED, True, False),
    "prescribed": (_PRESCRIBED, True, False), "initial": (_INITIAL, False, False),
    "integrator": ((), False, False),
    "constraints": (_CONSTRAINTS, False, False), "output": (_OUTPUT, False, False),
}


def _integrator_fields() -> tuple[Field, ...]:
    from .integrators import INTEGRATORS, IntegratorOptions
    kinds = {"float": float, "int": int, "bool": bool, "str": str, "float | None": float}
    out = [Field("name", str, default="generalized-alpha" if "generalized-alpha" in INTEGRATORS
                 else sorted(INTEGRATORS)[0], check=one_of(*sorted(INTEGRATORS))),
           Field("max_wall_s", float, default=0.0, check=nonnegative)]
    for f in dataclasses.fields(IntegratorOptions):
        default = f.default if f.default is not dataclasses.MISSING else None
        kind = kinds.get(str(f.type), type(default) if default is not None else float)
        if isinstance(default, float) and not math.isfinite(default):
            default = None  # JSON-safe "no limit"
        out.append(Field(f.name, kind, default=default))
    return tuple(out)


@dataclass(frozen=True)
class Scene:
    """A validated scene.

    Attributes
    ----------
    resolved : dict
        Every section with defaults filled (JSON-serialisable), as written to
        ``summary.json``.
    file : str or None
        Source file, for messages.
    """

    resolved: dict
    file: str | None = None


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file; :class:`~filwind.UserError` on bad input."""
    return parse_scene(load_toml(path), file=path)


def parse_scene(raw: Mapping[str, Any], *, file: Any = None) -> Scene:
    """Validate a scene given as a dict (as parsed from TOML)."""
    out: dict[str, Any] = {}
    for name, (fields, many, required) in CORE_SECTIONS.items():
        if name == "integrator":
            fields = _integrator_fields()
        data = raw.get(name)
        if data is None and required:
            raise UserError("required section is missing", file=file, field=name)
        if many:
            if data is None:
                data = []
            if not isinstance(data, list):
                raise UserError(f"must be an array of tables ([[{name}]])", file=file, field=name)
            out[name] = [parse_section(d, fields, where=f"{name}[{i}]", file=file)
                         for i, d in enumerate(data)]
        elif data is None and (name in _OPT_IN or any(f.default is REQUIRED for f in fields)):
            out[name] = None  # an opt-in load the scene does not declare: not assembled
        else:
            out[name] = parse_section(data, fields, where=name, file=file)
    _cross_check(out, file)
    for key, value in raw.items():
        if key in CORE_SECTIONS or key == "uncertain":
            continue
        if key not in SECTIONS:
            raise UserError(f"unknown section; core sections are {sorted(CORE_SECTIONS)}, "
                            f"registered sections are {sorted(SECTIONS)}", file=file, field=key)
        out[key] = SECTIONS[key].parse(value, file=file, scene=out)
    if "uncertain" in raw:
        out["uncertain"] = _parse_uncertain(raw, file)
    return Scene(out, None if file is None else str(file))


def _finite_nonnegative(x: Any) -> str | None:
    return None if math.isfinite(x) and x >= 0 else "must be finite and >= 0"


_UNCERTAIN = (Field("u", float, check=_finite_nonnegative,
                    doc="standard uncertainty (key's SI unit, or a fraction with relative)"),
              Field("relative", bool, default=False),
              Field("distribution", str, default="normal",
                    check=one_of("normal", "uniform", "lognormal"),
                    doc="Monte Carlo draw of mean x and sd u: normal, uniform or lognormal (> 0)"))


def _scene_value(raw: Mapping[str, Any], key: str, file: Any) -> float:
    """The number at dotted `key` of a raw scene dict, or UserError naming ``uncertain.<key>``."""
    node: Any = raw
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node or part == "uncertain":
            raise UserError("must name a number the scene sets (dotted key such as "
                            "\"filament.youngs_modulus_Pa\"); not found", file=file,
                            field=f"uncertain.{key}", value=key)
        node = node[part]
    if isinstance(node, bool) or not isinstance(node, (int, float)) or not math.isfinite(node):
        raise UserError("must name a finite number of the scene", file=file,
                        field=f"uncertain.{key}", value=node)
    return float(node)


def _parse_uncertain(raw: Mapping[str, Any], file: Any) -> dict[str, dict]:
    table = raw["uncertain"]
    if not isinstance(table, Mapping):
        raise UserError("must be a table of dotted key = { u = ..., relative = ... }", file=file,
                        field="uncertain", value=table)
    out = {}
    for key, spec in table.items():
        x0 = _scene_value(raw, key, file)
        if not isinstance(spec, Mapping):
            raise UserError("must be a table { u = ..., relative = ... }", file=file,
                            field=f"uncertain.{key}", value=spec)
        out[key] = parse_section(spec, _UNCERTAIN, where=f"uncertain.{key}", file=file)
        if out[key]["distribution"] == "lognormal" and not x0 > 0.0:
            raise UserError(f"lognormal needs a positive value (the scene sets {x0:g})",
                            file=file, field=f"uncertain.{key}.distribution", value="lognormal")
    return out


def marked_parameters(raw: Mapping[str, Any], *, file: Any = None) -> dict[str, tuple[float, float]]:
    """The parameters a scene marks ``[uncertain]``: value and absolute standard uncertainty.

    Parameters
    ----------
    raw : mapping
        The scene as parsed from TOML (not the resolved scene: derived values
        such as ``axial_stiffness_N`` from ``youngs_modulus_Pa`` are not inputs).
    file : path, optional
        For messages.

    Returns
    -------
    dict
        Dotted key -> ``(x0, u_x)`` in the SI unit of the key; ``u_x = u |x0|``
        for ``relative = true``. Empty when the scene has no ``[uncertain]``.
    """
    spec = parse_scene(raw, file=file).resolved.get("uncertain") or {}
    out = {}
    for key, s in spec.items():
        x0 = _scene_value(raw, key, file)
        out[key] = (x0, s["u"] * abs(x0) if s["relative"] else s["u"])
    return out


def perturb_scene(raw: Mapping[str, Any], key: str, steps: float, *, file: Any = None) -> dict:
    """The raw scene with one marked parameter moved by `steps` standard uncertainties.

    For one-at-a-time central differences: ``steps = -1`` and ``+1`` give the
    runs at ``x0 - u_x`` and ``x0 + u_x``, and ``(S+ - S-) / (2 u_x)`` the
    sensitivity dS/dx (which assumes S is locally linear over +-u_x).

    Parameters
    ----------
    raw : mapping
        Scene as parsed from TOML, with `key` in its ``[uncertain]`` section.
    key : str
        Dotted key of the parameter.
    steps : float
        Perturbation in units of the parameter's standard uncertainty.
    file : path, optional
        For messages.

    Returns
    -------
    dict
        A deep copy of `raw` with the value replaced; validated again through
        :func:`parse_scene` (UserError naming ``uncertain.<key>`` when the
        perturbed value is not a valid scene, e.g. a negative stiffness).
    """
    params = marked_parameters(raw, file=file)
    x0, u = params.get(key, (math.nan, math.nan))
    value = x0 + float(steps) * u
    return _with_values(raw, {key: value}, params, file,
                        f"perturbed by {steps:+g} u to {value:.6g}")


def set_marked(raw: Mapping[str, Any], values: Mapping[str, float], *, file: Any = None) -> dict:
    """The raw scene with several marked parameters set at once (a Monte Carlo draw).

    Parameters
    ----------
    raw : mapping
        Scene as parsed from TOML, with every key of `values` in ``[uncertain]``.
    values : mapping
        Dotted key -> value (SI unit of the key).
    file : path, optional
        For messages.

    Returns
    -------
    dict
        A deep copy of `raw` with the values replaced, validated once through
        :func:`parse_scene` (UserError naming ``uncertain`` and the values when
        they make the scene invalid).
    """
    params = marked_parameters(raw, file=file)
    return _with_values(raw, values, params, file,
                        "set to " + ", ".join(f"{k} = {v:.6g}" for k, v in values.items()))


def _with_values(raw: Mapping[str, Any], values: Mapping[str, float],
                 params: Mapping[str, tuple[float, float]], file: Any, how: str) -> dict:
    """Deep copy of `raw` with marked `values` set, validated; `how` says what was done."""
    for key in values:
        if key not in params:
            raise UserError(f"is not marked in [uncertain] (marked: {sorted(params)})",
                            file=file, field=f"uncertain.{key}", value=key)
    out = copy.deepcopy(dict(raw))
    for key, value in values.items():
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node[part]
        node[parts[-1]] = float(value)
    try:
        parse_scene(out, file=file)
    except UserError as exc:
        one = next(iter(values)) if len(values) == 1 else None
        raise UserError(f"{how} gives an invalid scene ({exc.field}: {exc.reason})", file=file,
                        field=f"uncertain.{one}" if one else "uncertain",
                        value=params[one][0] if one else dict(values)) from exc
    return out


def _cross_check(s: dict, file: Any) -> None:
    sc, fil = s["scene"], s["filament"]
    if sc["output_dt_s"] > sc["t_end_s"]:
        raise UserError(f"must not exceed scene.t_end_s = {sc['t_end_s']}", file=file,
                        field="scene.output_dt_s", value=sc["output_dt_s"])
    chord = float(np.linalg.norm(np.subtract(fil["end_m"], fil["start_m"])))
    if chord == 0.0:
        raise UserError("must differ from filament.start_m (zero-length chord)", file=file,
                        field="filament.end_m", value=fil["end_m"])
    if fil["length_m"] is None:
        fil["length_m"] = chord
    if fil["initial_shape"] == "catenary" and fil["length_m"] <= chord:
        raise UserError(f"must exceed the chord length {chord:.6g} m for a catenary", file=file,
                        field="filament.length_m", value=fil["length_m"])
    if fil["initial_shape"] == "straight" and fil["length_m"] > chord * (1 + 1e-12):
        raise UserError(f"exceeds the chord length {chord:.6g} m; use initial_shape = \"catenary\" "
                        "for a slack filament", file=file, field="filament.length_m", value=fil["length_m"])
    if (fil["axial_stiffness_N"] is None) == (fil["youngs_modulus_Pa"] is None):
        raise UserError("give exactly one of axial_stiffness_N and youngs_modulus_Pa", file=file,
                        field="filament.axial_stiffness_N", value=fil["axial_stiffness_N"])
    if fil["youngs_modulus_Pa"] is not None:
        if fil["radius_m"] <= 0:
            raise UserError("must be positive when youngs_modulus_Pa is given", file=file,
                            field="filament.radius_m", value=fil["radius_m"])
        r, e = fil["radius_m"], fil["youngs_modulus_Pa"]
        fil["axial_stiffness_N"] = e * math.pi * r**2
        if fil["bending_stiffness_N_m2"] is None:
            fil["bending_stiffness_N_m2"] = e * math.pi * r**4 / 4
    elif fil["bending_stiffness_N_m2"] is None:
        raise UserError("required with axial_stiffness_N", file=file, field="filament.bending_stiffness_N_m2")
    n_nodes = fil["n_elements"] + 1
    ten = s["tension"] or {}
    if ten and ten["node"] is None:
        ten["node"] = n_nodes
    seen: dict[tuple[int, str], str] = {}
    for kind in ("fixed", "prescribed"):
        for i, item in enumerate(s[kind]):
            where = f"{kind}[{i}]"
            if item["node"] > n_nodes:
                raise UserError(f"must be a node number in 1..{n_nodes}", file=file,
                                field=f"{where}.node", value=item["node"])
            for c in item["coordinates"]:
                key = (item["node"], c)
                if key in seen:
                    raise UserError(f"coordinate {c!r} of node {item['node']} is already set by {seen[key]}",
                                    file=file, field=f"{where}.coordinates", value=item["coordinates"])
                seen[key] = where
            if kind == "prescribed":
                k = len(item["coordinates"])
                if item["phase_rad"] is None:
                    item["phase_rad"] = [0.0] * k
                for key in ("amplitude_m", "frequency_hz", "phase_rad"):
                    if len(item[key]) != k:
                        raise UserError(f"needs one value per coordinate ({k})", file=file,
                                        field=f"{where}.{key}", value=item[key])
    if ten.get("node") is not None and ten["node"] > n_nodes:
        raise UserError(f"must be a node number in 1..{n_nodes}", file=file, field="tension.node",
                        value=ten["node"])
    for n in s["output"]["nodes"]:
        if n > n_nodes:
            raise UserError(f"must list node numbers in 1..{n_nodes}", file=file, field="output.nodes",
                            value=s["output"]["nodes"])


def _catenary(start: np.ndarray, end: np.ndarray, length: float, gravity: np.ndarray,
              s: np.ndarray, file: Any) -> tuple[np.ndarray, np.ndarray]:
    chord = end - start
    span = float(np.linalg.norm(chord))
    ex = chord / span
    gn = np.linalg.norm(gravity)
    if gn == 0 or abs(ex @ gravity) > 1e-9 * gn:
        raise UserError("a catenary initial shape needs gravity perpendicular to the chord "
                        "(ends at equal height)", file=file, field="filament.initial_shape", value="catenary")
    up = -gravity / gn
    # L0 = 2 a sinh(S / 2a): solve sinh(z)/z = L0/S for z = S / 2a
    z = brentq(lambda z: math.sinh(z) / z - length / span, 1e-9, 50.0, xtol=1e-15, rtol=1e-15)
    a = span / (2 * z)
    u = s - length / 2
    x = span / 2 + a * np.arcsinh(u / a)
    y = a * np.cosh((x - span / 2) / a) - a * math.cosh(span / (2 * a))
    pos = start + x[:, None] * ex + y[:, None] * up
    den = np.sqrt(a**2 + u**2)
    slope = (a / den)[:, None] * ex + (u / den)[:, None] * up
    return pos, slope


def build_model(scene: Scene) -> FilamentModel:
    """Assemble the :class:`FilamentModel` of a validated scene (with registered sections)."""
    s = scene.resolved
    fil = s["filament"]
    ne = fil["n_elements"]
    start, end = np.asarray(fil["start_m"], float), np.asarray(fil["end_m"], float)
    length = fil["length_m"]
    stations = np.linspace(0.0, length, ne + 1)
    gravity = Gravity(tuple(s["gravity"]["acceleration_m_s2"])) if s["gravity"] is not None else None
    if fil["initial_shape"] == "catenary":
        g = np.asarray(gravity.acceleration_m_s2 if gravity else (0.0, 0.0, 0.0))
        pos, slope = _catenary(start, end, length, g, stations, scene.file)
    else:
        pos = start + (stations / length)[:, None] * (end - start)
        slope = np.tile((end - start) / length, (ne + 1, 1))
    amp = np.asarray(s["initial"]["amplitude_m"], float)
    if np.any(amp != 0.0):
        k = s["initial"]["half_waves"] * math.pi / length
        pos = pos + np.sin(k * stations)[:, None] * amp
        slope = slope + (k * np.cos(k * stations))[:, None] * amp
    restraints = [Restraint(f["node"] - 1, tuple(COORDINATE_NAMES.index(c) for c in f["coordinates"]))
                  for f in s["fixed"]]
    motions = [HarmonicMotion(p["node"] - 1, tuple(COORDINATE_NAMES.index(c) for c in p["coordinates"]),
                              tuple(p["amplitude_m"]), tuple(p["frequency_hz"]), tuple(p["phase_rad"]))
               for p in s["prescribed"]]
    components = []
    ten = s["tension"]
    if ten is not None and ten["force_N"] > 0:
        node = ten["node"] - 1
        if ten["direction"] == "tangent":
            sign = -1.0 if node == 0 else 1.0
            components.append(EndTension(node, ten["force_N"], sign=sign))
        else:
            components.append(EndTension(node, ten["force_N"], direction=ten["direction"]))
    con = s["constraints"]
    model = FilamentModel(
        pos, slope, element_length_m=length / ne, rho_a_kg_m=fil["linear_density_kg_m"],
        ea_N=fil["axial_stiffness_N"], ei_N_m2=fil["bending_stiffness_N_m2"],
        axial_damping_N_s=fil["axial_damping_N_s"], bending_damping_N_m2_s=fil["bending_damping_N_m2_s"],
        radius_m=fil["radius_m"], gravity=gravity,
        transport=TransportSpeed(s["transport"]["speed_m_s"], s["transport"]["ramp_s"]),
        restraints=restraints, motions=motions, components=components,
        constraint_method=con["method"],
        baumgarte=(con["baumgarte_alpha_1_s"], con["baumgarte_beta_1_s"]))
    for name, section in SECTIONS.items():
        if name in s:
            model.add_components(section.build(s[name], model))
    return model


@dataclass(frozen=True)
class SceneRun:
    """A scene simulated: the assembled model, the result and component records.

    Attributes
    ----------
    scene : Scene
    model : FilamentModel
    result : SimulationResult
        ``status == "failed"`` with only the initial state when the scene was
        not integrated (supercritical transport).
    recorder : ComponentRecorder
    """

    scene: Scene
    model: FilamentModel
    result: Any
    recorder: Any


def simulate_scene(scene: Scene | str | Path, *, progress: bool = False) -> SceneRun:
    """Load (if a path), assemble and integrate a scene with its ``[integrator]`` settings.

    A supercritical axially moving span (line speed >= transverse wave speed
    at the running tension) is not integrated: the result has status
    ``"failed"``, the reason, and the initial state only.
    """
    from ._driver import simulate
    from ._outputs import ComponentRecorder
    from .integrators import IntegratorOptions

    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    model = build_model(scene)
    s = scene.resolved
    integ = s["integrator"]
    recorder = ComponentRecorder(model)
    regime = model.transport_regime()
    if regime is not None:
        return SceneRun(scene, model, _not_integrated(model, regime), recorder)
    names = {f.name for f in dataclasses.fields(IntegratorOptions)}
    opts = IntegratorOptions(**{k: v for k, v in integ.items() if k in names and v is not None})
    result = simulate(model, t_end_s=s["scene"]["t_end_s"], output_dt_s=s["scene"]["output_dt_s"],
                      integrator=integ["name"], options=opts,
                      max_wall_s=integ["max_wall_s"] or None, progress=progress, recorder=recorder)
    return SceneRun(scene, model, result, recorder)


def _not_integrated(model: FilamentModel, message: str):
    from ._result import SimulationResult

    q0, v0 = model.initial_state()
    e = model.energy(0.0, q0, v0)
    one = lambda value: np.array([float(value)])  # noqa: E731
    return SimulationResult(
        status="failed", message=message, integrator="none", t_s=one(0.0), q=q0[None, :].copy(),
        v=v0[None, :].copy(), kinetic_J=one(e["kinetic"]), strain_J=one(e["strain"]),
        gravity_J=one(e["gravity"]), dissipated_J=one(0.0), external_work_J=one(0.0),
        constraint_violation_m=one(0.0), wall_s=0.0, steps=0, rejected_steps=0, rhs_evals=0,
        newton_iterations=0, jacobian_evals=0)
