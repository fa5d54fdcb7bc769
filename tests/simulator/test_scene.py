"""Scene schema: defaults, validation errors naming key and value, registered sections, shapes."""

import copy
import math
from pathlib import Path

import numpy as np
import pytest

from filwind import UserError
from simulator._scene import build_model, load_scene, parse_scene
from simulator._sections import SECTIONS, Section
from simulator._system import ForceComponent

SCENES = Path(__file__).resolve().parents[2] / "data_samples" / "scenes"
BASE = {
    "scene": {"t_end_s": 0.01, "output_dt_s": 1e-3},
    "filament": {"end_m": [1.0, 0.0, 0.0], "n_elements": 4, "linear_density_kg_m": 0.1,
                 "axial_stiffness_N": 1e4, "bending_stiffness_N_m2": 1e-4},
    "fixed": [{"node": 1}],
}


def _with(path, value):
    raw = copy.deepcopy(BASE)
    node = raw
    keys = path.split(".")
    for k in keys[:-1]:
        node = node.setdefault(k, {}) if not k.isdigit() else node[int(k)]
    node[keys[-1]] = value
    return raw


@pytest.mark.parametrize("name", ["taut_string", "moving_string", "catenary", "cantilever", "pendulum"])
def test_sample_scenes_load_and_build(name):
    scene = load_scene(SCENES / f"{name}.toml")
    model = build_model(scene)
    assert model.n_elements == scene.resolved["filament"]["n_elements"]
    assert scene.resolved["integrator"]["name"] == "generalized-alpha"


def test_defaults_are_filled_and_opt_in_loads_absent():
    s = parse_scene(BASE).resolved
    assert s["filament"]["length_m"] == 1.0 and s["filament"]["axial_damping_N_s"] == 0.0
    assert s["constraints"]["method"] == "eliminate" and s["transport"]["speed_m_s"] == 0.0
    assert s["gravity"] is None and s["tension"] is None
    assert s["fixed"][0]["coordinates"] == ["x", "y", "z"]
    m = build_model(parse_scene(BASE))
    assert m.gravity is None and m.components == ()


def test_youngs_modulus_gives_circular_section():
    raw = copy.deepcopy(BASE)
    del raw["filament"]["axial_stiffness_N"], raw["filament"]["bending_stiffness_N_m2"]
    raw["filament"].update(youngs_modulus_Pa=2.76e9, radius_m=7.124e-5)
    f = parse_scene(raw).resolved["filament"]
    assert f["axial_stiffness_N"] == pytest.approx(2.76e9 * math.pi * 7.124e-5**2, rel=1e-14)
    assert f["bending_stiffness_N_m2"] == pytest.approx(2.76e9 * math.pi * 7.124e-5**4 / 4, rel=1e-14)


@pytest.mark.parametrize("path,value,match", [
    ("filament.n_elements", 0, r"filament\.n_elements: must be at least 1 \(got 0\)"),
    ("filament.length_m", -1.0, r"filament\.length_m: must be positive \(got -1\.0\)"),
    ("filament.linear_density_kg_m", 0.0, r"filament\.linear_density_kg_m: must be positive"),
    ("filament.axial_stiffness_N", -5.0, r"filament\.axial_stiffness_N: must be positive"),
    ("filament.linear_density_kg_m", float("nan"), r"linear_density_kg_m: must be a finite number \(got nan\)"),
    ("filament.end_m", [0.0, 0.0, 0.0], r"filament\.end_m: must differ from filament\.start_m"),
    ("filament.end_m", [1.0, "a", 0.0], r"filament\.end_m: must be a list of 3 finite numbers"),
    ("filament.colour", "red", r"filament\.colour: unknown key"),
    ("scene.output_dt_s", 1.0, r"scene\.output_dt_s: must not exceed scene\.t_end_s"),
    ("fixed.0.node", 9, r"fixed\[0\]\.node: must be a node number in 1\.\.5 \(got 9\)"),
    ("fixed.0.coordinates", ["x", "w"], r"fixed\[0\]\.coordinates: must be a non-empty list of names"),
    ("constraints.method", "penalty", r"constraints\.method: must be one of"),
    ("integrator.name", "euler", r"integrator\.name: must be one of"),
    ("transport.ramp_s", -0.1, r"transport\.ramp_s: must be non-negative"),
    ("vanes", {"n": 3}, r"vanes: unknown section"),
])
def test_bad_input_names_key_and_value(path, value, match):
    with pytest.raises(UserError, match=match):
        parse_scene(_with(path, value), file="s.toml")


def test_missing_required_and_inconsistent_fields():
    raw = copy.deepcopy(BASE)
    del raw["filament"]["end_m"]
    with pytest.raises(UserError, match=r"s\.toml: filament\.end_m: required key is missing"):
        parse_scene(raw, file="s.toml")
    with pytest.raises(UserError, match=r"scene: required section is missing"):
        parse_scene({"filament": BASE["filament"]})
    raw = _with("filament.youngs_modulus_Pa", 1e9)
    with pytest.raises(UserError, match="exactly one of axial_stiffness_N and youngs_modulus_Pa"):
        parse_scene(raw)
    raw = _with("prescribed", [{"node": 2, "coordinates": ["x", "z"], "amplitude_m": [1e-3],
                                "frequency_hz": [10.0, 10.0]}])
    with pytest.raises(UserError, match=r"prescribed\[0\]\.amplitude_m: needs one value per coordinate"):
        parse_scene(raw)
    raw = _with("prescribed", [{"node": 1, "coordinates": ["x"], "amplitude_m": [1e-3],
                                "frequency_hz": [10.0]}])
    with pytest.raises(UserError, match=r"prescribed\[0\]\.coordinates: coordinate 'x' of node 1 is already set"):
        parse_scene(raw)
    with pytest.raises(UserError, match="exceeds the chord length"):
        parse_scene(_with("filament.length_m", 1.5))


def test_catenary_initial_shape_has_the_unstretched_length_and_ends():
    scene = load_scene(SCENES / "catenary.toml")
    m = build_model(scene)
    x = m.x0
    pos, slope = m.positions(x), m.slopes(x)
    np.testing.assert_allclose(pos[0], [0, 0, 0], atol=1e-14)
    np.testing.assert_allclose(pos[-1], [0.8, 0, 0], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(slope, axis=1), 1.0, rtol=1e-12)   # inextensible: |r'| = 1
    assert pos[:, 2].min() == pytest.approx(-0.265437509140, rel=1e-9)             # inextensible sag
    assert abs(pos[:, 1]).max() == 0.0


class _Marker(ForceComponent):
    name = "marker"

    def __init__(self, k):
        self.k = k

    def add_force(self, t, q, v, Q):
        Q[14] += self.k  # z of node 3


def test_registered_section_is_parsed_and_built_only_when_declared():
    calls = []

    def parse(raw, *, file, scene):
        calls.append(scene["filament"]["n_elements"])
        if raw.get("k_N", 0) < 0:
            raise UserError("must be non-negative", file=file, field="marker.k_N", value=raw["k_N"])
        return {"k_N": float(raw.get("k_N", 1.0))}

    SECTIONS["marker"] = Section("marker", parse, lambda r, model: [_Marker(r["k_N"])], "test marker")
    try:
        m = build_model(parse_scene(BASE))
        assert calls == [] and m.components == ()
        scene = parse_scene(_with("marker", {"k_N": 2.5}))
        assert calls == [4] and scene.resolved["marker"] == {"k_N": 2.5}
        m = build_model(scene)
        assert len(m.components) == 1 and m.components[0].model is m
        q, v = m.initial_state()
        force = m.force(0.0, q, v)           # straight, stress-free, no gravity: only the marker
        expected = np.zeros(m.n)
        expected[m.free.tolist().index(14)] = 2.5
        np.testing.assert_allclose(force, expected, rtol=0, atol=1e-9)
        with pytest.raises(UserError, match=r"marker\.k_N: must be non-negative"):
            parse_scene(_with("marker", {"k_N": -1.0}))
    finally:
        del SECTIONS["marker"]
