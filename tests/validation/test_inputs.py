"""Input-parameter uncertainty from runs at x +- u of marked scene parameters.

Ground truth: a pinned-pinned pre-stretched string (data_samples taut_string)
whose tension is T = EA eps with the strain eps set by the geometry, so its
fundamental f1 = (1/2L) sqrt(T / rhoA) is proportional to sqrt(EA):
dS/dEA = f1 / (2 EA) and u_input = f1 u_EA / (2 EA).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from filwind import UserError
from filwind._schema import load_toml
from simulator import marked_parameters, parse_scene, perturb_scene, set_marked
from validation import (InputRun, input_monte_carlo, input_runs, input_samples, input_sensitivities,
                        read_simulation)

SCENES = Path(__file__).resolve().parents[2] / "data_samples" / "scenes"
REL_U = 0.05  # 5 % standard uncertainty on EA


def _toml(d: dict) -> str:
    """Minimal TOML writer for the scene dicts used here (tables, arrays of tables)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{json.dumps(k)} = {val(x)}" for k, x in v.items()) + " }"
        return repr(v)
    lines = []
    for name, sec in d.items():
        for tab in (sec if isinstance(sec, list) else [sec]):
            lines.append(f"[[{name}]]" if isinstance(sec, list) else f"[{name}]")
            lines += [f"{json.dumps(k)} = {val(v)}" for k, v in tab.items()]
    return "\n".join(lines) + "\n"


def _string_scene(tmp_path: Path, uncertain: dict) -> Path:
    raw = load_toml(SCENES / "taut_string.toml")
    raw["scene"]["t_end_s"] = 0.14          # a little over two periods of f1 ~ 15.8 Hz
    raw["output"]["nodes"] = [9]            # midspan
    raw["uncertain"] = uncertain
    path = tmp_path / "string.toml"
    path.write_text(_toml(raw))
    return path


def _f1(rec) -> dict[str, float]:
    """Fundamental [Hz] from the upward zero crossings of the midspan y (linear interpolation)."""
    n = rec.nodes
    mid = n[n["node"] == n["node"].max()].sort_values("t_s")
    t, y = mid["t_s"].to_numpy(float), mid["y_m"].to_numpy(float)
    i = np.nonzero((y[:-1] < 0) & (y[1:] >= 0))[0]
    tc = t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])
    return {"f1_hz": float((len(tc) - 1) / (tc[-1] - tc[0]))} if len(tc) >= 2 else {}


def test_string_sensitivity_matches_sqrt_ea(tmp_path):
    from simulator import simulate_scene, write_outputs

    path = _string_scene(tmp_path, {"filament.axial_stiffness_N": {"u": REL_U, "relative": True}})
    sc = parse_scene(load_toml(path), file=path)
    run = simulate_scene(sc)
    write_outputs(tmp_path / "nominal", run.model, run.result, sc.resolved, recorder=run.recorder)
    f1 = _f1(read_simulation(tmp_path / "nominal"))["f1_hz"]
    assert f1 == pytest.approx(15.84, rel=0.01)  # c / 2L, c = sqrt(100.25 N / 0.1 kg/m)

    runs = input_runs(path, tmp_path / "out")
    assert [r.status for r in runs] == ["finished"]
    for side in ("minus", "plus"):
        assert (tmp_path / "out" / "input_runs" / f"filament.axial_stiffness_N_{side}"
                / "summary.json").exists()
    study = input_sensitivities(runs, _f1, nominal={"f1_hz": f1})["f1_hz"]
    ea, u_ea = 1.0e5, REL_U * 1.0e5
    # tolerance: central-difference curvature error of sqrt, (u/x)^2 / 8 = 3e-4, plus the
    # generalized-alpha period error, (omega h)^2 / 12 = 5e-5 of f1, differenced: 1e-3 covers both
    assert study["sensitivities"]["filament.axial_stiffness_N"] == pytest.approx(f1 / (2 * ea), rel=1e-3)
    assert study["u_input"] == pytest.approx(f1 * u_ea / (2 * ea), rel=1e-3)
    assert study["contributions"]["filament.axial_stiffness_N"] == pytest.approx(study["u_input"])
    assert "central differences" in study["source"]
    # sqrt(1 +- d) = 1 +- d/2 - d^2/8: second- over first-order term d/4 (O(d^2) relative error)
    assert study["nonlinearity"]["filament.axial_stiffness_N"] == pytest.approx(REL_U / 4, rel=0.05)
    assert "linearity doubtful" not in study["source"]
    # a QoI ~ EA^10 (f1^20) is far from linear over +-5 %: the check must say so
    steep = input_sensitivities(runs, lambda rec: {"g": _f1(rec)["f1_hz"] ** 20},
                                nominal={"g": f1 ** 20})["g"]
    d = REL_U
    expected = ((1 + d) ** 10 + (1 - d) ** 10 - 2) / ((1 + d) ** 10 - (1 - d) ** 10)
    assert steep["nonlinearity"]["filament.axial_stiffness_N"] == pytest.approx(expected, rel=0.05)
    assert "linearity doubtful" in steep["source"]

    # resumable: a second call reuses the finished runs instead of simulating again
    again = input_runs(path, tmp_path / "out")
    assert again[0].message == "minus reused; plus reused"


def test_failed_run_gives_not_evaluated(tmp_path):
    bad = InputRun("filament.axial_stiffness_N", 1.0e5, 5.0e3, tmp_path / "a", tmp_path / "b",
                   "failed", "minus run diverged")
    study = input_sensitivities([bad], _f1)
    assert math.isnan(study["_all"]["u_input"])
    assert study["_all"]["source"].startswith("not evaluated") and "diverged" in study["_all"]["source"]


def test_invalid_perturbation_is_a_failed_run_not_a_crash(tmp_path):
    # u larger than the value: the minus run would need a negative stiffness
    path = _string_scene(tmp_path, {"filament.axial_stiffness_N": {"u": 2.0e5}})
    runs = input_runs(path, tmp_path / "out")
    assert runs[0].status == "failed" and "must be positive" in runs[0].message


@pytest.mark.parametrize("spec, field", [
    ({"filament.no_such_key": {"u": 1.0}}, "uncertain.filament.no_such_key"),
    ({"filament.axial_stiffness_N": {"u": -1.0}}, "uncertain.filament.axial_stiffness_N.u"),
    ({"filament.axial_stiffness_N": {"u": 1.0, "sigma": 2.0}}, "uncertain.filament.axial_stiffness_N.sigma"),
    ({"filament.axial_stiffness_N": {"u": math.nan}}, "uncertain.filament.axial_stiffness_N.u"),
    ({"filament.axial_stiffness_N": {"u": 1.0, "distribution": "triangular"}},
     "uncertain.filament.axial_stiffness_N.distribution"),
    ({"filament.start_m": {"u": 1.0}}, "uncertain.filament.start_m"),
])
def test_parser_rejects_bad_marks(spec, field):
    raw = load_toml(SCENES / "taut_string.toml")
    raw["uncertain"] = spec
    with pytest.raises(UserError) as err:
        parse_scene(raw, file="s.toml")
    assert err.value.field == field and err.value.file == "s.toml"


def test_marks_do_not_change_the_scene_and_perturb_moves_one_value():
    raw = load_toml(SCENES / "taut_string.toml")
    plain = parse_scene(raw).resolved
    raw["uncertain"] = {"filament.axial_stiffness_N": {"u": 0.1, "relative": True}}
    marked = parse_scene(raw).resolved
    assert {k: v for k, v in marked.items() if k != "uncertain"} == plain
    assert marked["uncertain"] == {"filament.axial_stiffness_N": {"u": 0.1, "relative": True,
                                                              "distribution": "normal"}}
    assert marked_parameters(raw) == {"filament.axial_stiffness_N": (1.0e5, 1.0e4)}
    up = perturb_scene(raw, "filament.axial_stiffness_N", 1.0)
    assert up["filament"]["axial_stiffness_N"] == pytest.approx(1.1e5)
    assert raw["filament"]["axial_stiffness_N"] == 1.0e5   # the input is not modified
    with pytest.raises(UserError, match="uncertain.filament.linear_density_kg_m"):
        perturb_scene(raw, "filament.linear_density_kg_m", 1.0)
    raw["uncertain"]["filament.linear_density_kg_m"] = {"u": 0.01}
    both = set_marked(raw, {"filament.axial_stiffness_N": 2.0e5, "filament.linear_density_kg_m": 0.2})
    assert (both["filament"]["axial_stiffness_N"], both["filament"]["linear_density_kg_m"]) == (2.0e5, 0.2)
    with pytest.raises(UserError) as err:     # one invalid value of a draw: the whole draw named
        set_marked(raw, {"filament.axial_stiffness_N": -1.0, "filament.linear_density_kg_m": 0.2})
    assert err.value.field == "uncertain" and "must be positive" in str(err.value)


def test_monte_carlo_runs_use_the_drawn_values_and_resume(tmp_path):
    """Two marked inputs, f1 ~ sqrt(EA / rhoA): every run's f1 is the closed form at its draw,
    u_input is the sample standard deviation over the runs; the study resumes and extends."""
    rel = {"u": REL_U, "relative": True}
    path = _string_scene(tmp_path, {"filament.axial_stiffness_N": rel,
                                    "filament.linear_density_kg_m": rel})
    keys = ("filament.axial_stiffness_N", "filament.linear_density_kg_m")
    first = input_samples(path, tmp_path / "out", n_samples=4, seed=3)
    x0 = np.array(first.x0)
    assert first.keys == keys and first.status == ("finished",) * 4
    np.testing.assert_array_equal(first.values, x0 + np.array(first.u)
                                  * np.random.default_rng(3).standard_normal((4, 2)))
    study = input_monte_carlo(first, _f1)["f1_hz"]
    ratio = first.values / x0
    expected = 15.84 * np.sqrt(ratio[:, 0] / ratio[:, 1])      # c / 2L at each draw
    # each run: the generalized-alpha period error (~5e-5) and the zero-crossing estimate
    np.testing.assert_allclose(study["values"], expected, rtol=1e-2)
    np.testing.assert_allclose(np.array(study["values"]) / expected,
                               np.mean(np.array(study["values"]) / expected), rtol=1e-3)
    assert study["u_input"] == pytest.approx(np.std(study["values"], ddof=1), rel=1e-12)
    assert study["u_input"] == pytest.approx(np.std(expected, ddof=1), rel=2e-2)
    assert study["n_samples"] == 4 and "Monte Carlo over 4 runs (seed 3)" in study["source"]
    assert study["percentiles"][50.0] == pytest.approx(np.median(study["values"]), rel=1e-12)
    assert min(study["values"]) <= study["percentiles"][2.5] <= study["percentiles"][97.5] \
        <= max(study["values"])

    more = input_samples(path, tmp_path / "out", n_samples=5, seed=3)
    assert more.messages[:4] == tuple(f"sample {j} reused" for j in range(4))
    assert more.messages[4] == "" and more.status[4] == "finished"
    np.testing.assert_array_equal(more.values[:4], first.values)
    with pytest.raises(UserError) as err:
        input_samples(path, tmp_path / "out", n_samples=4, seed=4)
    assert err.value.field == "seed" and str(err.value.file).endswith("samples.json")


def test_monte_carlo_failed_draw_and_bad_size(tmp_path):
    # u twice the value: some draws need a negative stiffness -> failed runs, u_input not evaluated
    path = _string_scene(tmp_path, {"filament.axial_stiffness_N": {"u": 2.0e5}})
    samples = input_samples(path, tmp_path / "out", n_samples=6, seed=0)   # draw 4 is < 0
    bad = [j for j, s in enumerate(samples.status) if s == "failed"]
    assert bad == [j for j in range(6) if samples.values[j, 0] <= 0.0] and bad
    assert all("must be positive" in samples.messages[j] for j in bad)
    study = input_monte_carlo(samples, _f1)
    assert math.isnan(study["_all"]["u_input"]) and study["_all"]["source"].startswith("not evaluated")
    with pytest.raises(UserError) as err:
        input_samples(path, tmp_path / "out2", n_samples=1)
    assert err.value.field == "n_samples"


def test_lognormal_needs_a_positive_value():
    raw = load_toml(SCENES / "taut_string.toml")
    raw["integrator"]["spectral_radius"] = 0.0
    raw["uncertain"] = {"integrator.spectral_radius": {"u": 0.1, "distribution": "lognormal"}}
    with pytest.raises(UserError) as err:
        parse_scene(raw, file="s.toml")
    assert err.value.field == "uncertain.integrator.spectral_radius.distribution"


def test_draws_keep_mean_and_sd_in_their_shapes():
    """Lognormal x0 exp(s z - s^2/2), s^2 = ln(1 + (u/x0)^2), and uniform on x0 +- u sqrt(3):
    mean x0 and sd u (their moments); 200,000 draws: standard errors ~0.2 % (mean), ~1 % (sd
    at u/x0 = 0.5); the normal one is x0 + u z exactly."""
    from validation._inputs import _draw

    z = np.random.default_rng(1).standard_normal((200_000, 3))
    x0, u = np.array([7.8e11, 0.5, 0.29]), np.array([3.9e11, 0.1, 0.035])
    v = _draw(x0, u, ("lognormal", "normal", "uniform"), z)
    assert v[:, 0].min() > 0.0
    np.testing.assert_allclose(v.mean(axis=0), x0, rtol=5e-3)
    np.testing.assert_allclose(v.std(axis=0, ddof=1), u, rtol=3e-2)
    np.testing.assert_array_equal(v[:, 1], 0.5 + 0.1 * z[:, 1])
    half = 0.035 * math.sqrt(3.0)
    assert 0.29 - half <= v[:, 2].min() < 0.29 - 0.999 * half < 0.29 + 0.999 * half < v[:, 2].max() <= 0.29 + half
    # flat: each tenth of the range holds a tenth of the draws (binomial sd ~0.07 %)
    counts = np.histogram(v[:, 2], bins=10, range=(0.29 - half, 0.29 + half))[0]
    np.testing.assert_allclose(counts / z.shape[0], 0.1, atol=4e-3)
