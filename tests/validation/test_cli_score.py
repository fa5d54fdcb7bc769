"""score() on a common time base and the ``filwind score`` command."""

import json

import numpy as np
import pandas as pd
import pytest

from filwind import UserError
from filwind.cli import main
from validation import score, sprague_geers

F_HZ = 20.0


def _series(t, a=1.0, tau=0.0, column="x_m"):
    return pd.DataFrame({"t_s": t, column: a * np.sin(2 * np.pi * F_HZ * (t - tau))})


def test_score_resamples_camera_and_simulation_onto_one_grid():
    """4 kHz 'camera' against a 100 kHz 'simulation' over 10 whole periods."""
    t_cam = np.arange(2001) / 4000.0                      # 0 .. 0.5 s
    t_sim = np.arange(50001) / 1e5
    a, tau = 1.15, 0.6e-3
    s = score(_series(t_cam), _series(t_sim, a, tau))
    assert s.status == "ok" and s.message == ""
    assert (s.t_start_s, s.t_end_s) == (0.0, 0.5)
    assert s.overlap_reference == 1.0 and s.overlap_comparison == 1.0
    assert s.dt_s == pytest.approx(1e-5) and s.interpolation == "cubic"
    sg = s.values["sprague-geers"]
    # cubic interpolation of the 4 kHz sine: closed forms hold to 1e-5
    assert sg["M"] == pytest.approx(a - 1.0, abs=1e-5)
    assert sg["P"] == pytest.approx(2 * F_HZ * tau, abs=1e-5)
    assert s.values["theil"]["UM"] + s.values["theil"]["US"] + s.values["theil"]["UC"] == pytest.approx(1.0)
    assert s.iso is not None and s.n_iso_samples == 5001
    assert set(s.values) == {"nrmse", "sprague-geers", "russell", "theil", "iso18571"}
    assert s.options["nrmse"]["norm"] == "range"
    assert s.n_metrics_evaluated == 5


def test_iso_rating_runs_on_a_10_khz_grid_and_finds_the_delay():
    """A chirp (no periodic ambiguity) delayed by 0.6 ms: 6 samples at 10 kHz."""
    chirp = lambda t: np.sin(2 * np.pi * (5.0 * t + 40.0 * t * t))  # noqa: E731
    t_cam, t_sim = np.arange(2001) / 4000.0, np.arange(50001) / 1e5
    ref = pd.DataFrame({"t_s": t_cam, "x_m": chirp(t_cam)})
    cmp = pd.DataFrame({"t_s": t_sim, "x_m": chirp(t_sim - 0.6e-3)})
    s = score(ref, cmp, metrics=("iso18571",))
    assert s.iso.shift_samples == 6 and s.iso.shift_s == pytest.approx(0.6e-3)
    assert s.iso.phase == pytest.approx((0.2 * 5001 - 6) / (0.2 * 5001), abs=1e-12)
    assert s.values["iso18571"]["R"] == s.iso.R


def test_shared_time_stamps_are_used_as_they_are():
    t = np.linspace(0.0, 0.5, 3001)
    ref, cmp = _series(t), _series(t, 0.9, 1e-3)
    s = score(ref, cmp, metrics=("sprague-geers",))
    assert s.interpolation == "none" and s.n_samples == t.size
    direct = sprague_geers(ref["x_m"], cmp["x_m"], t_s=t)
    assert s.values["sprague-geers"] == {"M": direct.M, "P": direct.P, "C": direct.C}


def test_partial_overlap_warns_and_scores_only_the_overlap():
    ref = _series(np.arange(0, 0.5, 1e-4))
    cmp = _series(np.arange(0.1, 0.8, 1e-4), 1.1)
    with pytest.warns(UserWarning, match="partial time overlap"):
        s = score(ref, cmp, metrics=("nrmse",), nrmse_norm="std")
    assert s.status == "partial"
    assert s.t_start_s == pytest.approx(0.1) and s.t_end_s == pytest.approx(0.4999)
    assert s.overlap_comparison == pytest.approx(0.3999 / 0.6999)


def test_array_and_tuple_inputs_and_undefined_metrics():
    t = np.linspace(0.0, 1.0, 200)
    s = score((t, np.zeros_like(t)), np.column_stack((t, np.ones_like(t))), metrics=("sprague-geers", "theil"))
    assert s.status == "partial"
    assert "sprague-geers" in s.errors and "identically zero" in s.errors["sprague-geers"]
    assert s.values["theil"]["U"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="metrics"):
        score((t, t), (t, t), metrics=("bogus",))
    with pytest.raises(ValueError, match="paths"):
        score((t, t), (t, t), metrics=("frechet",))


@pytest.mark.parametrize("frame, match", [
    (pd.DataFrame({"time": [0.0, 1.0], "x_m": [0.0, 1.0]}), "no time column `t_s`"),
    (pd.DataFrame({"t_s": [0.0, 1.0], "x_m": [0.0, 1.0], "y_m": [0.0, 1.0]}), "exactly one value column"),
    (pd.DataFrame({"t_s": [0.0, 1.0, 2.0], "x_m": [0.0, np.nan, 1.0]}), "x_m: 1 non-finite"),
    (pd.DataFrame({"t_s": [0.0, 2.0, 1.0], "x_m": [0.0, 1.0, 2.0]}), "strictly increasing"),
    (pd.DataFrame({"t_s": [0.0, 1.0], "x": [0.0, 1.0]}), "x: value column needs a unit suffix"),
    (pd.DataFrame({"t_s": [0.0, 1.0, 2.0], "x_px": [0.0, 1.0, 2.0]}), "x_px: unit 'px' differs"),
    (pd.DataFrame({"t_s": [5.0, 6.0, 7.0], "x_m": [0.0, 1.0, 2.0]}), "no time overlap"),
])
def test_bad_series_name_the_input_and_column(frame, match):
    ref = pd.DataFrame({"t_s": [0.0, 1.0, 2.0], "x_m": [0.0, 1.0, 0.5]})
    with pytest.raises(UserError, match=match) as err:
        score(ref, frame, labels=("ref.csv", "sim.csv"))
    assert str(err.value).startswith("sim.csv: ")


def _write(tmp_path, name, frame):
    path = tmp_path / name
    frame.to_csv(path, index=False)
    return path


def test_cli_prints_the_table_and_writes_json(tmp_path, capsys):
    ref = _write(tmp_path, "ref.csv", _series(np.arange(2001) / 4000.0, column="tension_N"))
    sim = tmp_path / "sim.parquet"
    _series(np.arange(50001) / 1e5, 1.2, 0.5e-3, column="tension_N").to_parquet(sim, index=False)
    out = tmp_path / "out" / "scores.json"
    assert main(["score", str(ref), str(sim), "--out", str(out), "--norm", "rms"]) == 0
    printed = capsys.readouterr().out
    for word in ("sprague-geers", "russell", "theil", "iso18571", "grade", "root mean square"):
        assert word in printed
    data = json.loads(out.read_text())
    api = score(pd.read_csv(ref), pd.read_parquet(sim), nrmse_norm="rms")
    assert data["scores"]["sprague-geers"]["M"] == pytest.approx(api.values["sprague-geers"]["M"], rel=1e-12)
    assert data["iso18571"]["grade"] == api.iso.grade
    assert data["unit"] == "N" and data["options"]["nrmse"]["norm"] == "rms"


def test_cli_partial_overlap_is_a_warning_line(tmp_path, capsys):
    ref = _write(tmp_path, "ref.csv", _series(np.arange(0, 0.5, 1e-4)))
    sim = _write(tmp_path, "sim.csv", _series(np.arange(0.2, 0.9, 1e-4)))
    assert main(["score", str(ref), str(sim)]) == 0
    err = capsys.readouterr().err
    assert err.startswith("filwind: warning: partial time overlap")


@pytest.mark.parametrize("frame, match", [
    (pd.DataFrame({"t_ms": [0.0, 1.0], "x_m": [0.0, 1.0]}), r"sim\.csv: t_s: no time column"),
    (pd.DataFrame({"t_s": [0.0, 1.0, 2.0], "x_m": ["a", "b", "c"]}), r"sim\.csv: x_m: values are not numeric"),
    (pd.DataFrame({"t_s": [0.0, 1.0, 1.0], "x_m": [0.0, 1.0, 2.0]}), r"sim\.csv: t_s: time must be strictly"),
    (pd.DataFrame({"t_s": [0.0, 1.0, 2.0], "x_mm": [0.0, 1.0, 2.0]}), r"sim\.csv: x_mm: unit 'mm' differs"),
])
def test_cli_bad_input_exits_2_naming_file_and_column(tmp_path, capsys, frame, match):
    ref = _write(tmp_path, "ref.csv", pd.DataFrame({"t_s": [0.0, 1.0, 2.0], "x_m": [0.0, 1.0, 0.5]}))
    sim = _write(tmp_path, "sim.csv", frame)
    assert main(["score", str(ref), str(sim)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert pytest.importorskip("re").search(match, err)


def test_cli_missing_file_and_bad_option(tmp_path, capsys):
    ref = _write(tmp_path, "ref.csv", pd.DataFrame({"t_s": [0.0, 1.0], "x_m": [0.0, 1.0]}))
    assert main(["score", str(ref), str(tmp_path / "nope.csv")]) == 2
    assert "nope.csv: file not found" in capsys.readouterr().err
    assert main(["score", str(ref), str(ref), "--dt-s", "-1"]) == 2
    assert "--dt-s" in capsys.readouterr().err


def test_a_too_fine_common_grid_is_coarsened_and_said(monkeypatch):
    import validation._scores as scores_module

    monkeypatch.setattr(scores_module, "MAX_GRID_SAMPLES", 1001)
    s = score(_series(np.arange(2001) / 4000.0), _series(np.arange(50001) / 1e5),
              metrics=("sprague-geers",))
    assert s.n_samples == 1001 and s.dt_s == pytest.approx(0.5 / 1000)
    assert "coarsened" in s.message and s.status == "ok"
    assert s.values["sprague-geers"]["M"] == pytest.approx(0.0, abs=1e-6)
