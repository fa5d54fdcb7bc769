"""``filwind simulate``: tables, summary, exit codes 0 / 1 / 2."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from filwind.cli import main
from simulator import schema

SCENES = Path(__file__).resolve().parents[2] / "data_samples" / "scenes"


def _scene(tmp_path, text_changes=(), name="s.toml"):
    text = (SCENES / "taut_string.toml").read_text()
    text = text.replace("t_end_s = 0.2 ", "t_end_s = 0.02 ")
    for old, new in text_changes:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_finished_run_writes_tables_and_summary(tmp_path, fmt, capsys):
    out = tmp_path / "out"
    assert main(["simulate", str(_scene(tmp_path)), "--out", str(out), "--format", fmt]) == 0
    assert "finished" in capsys.readouterr().out
    read = pd.read_parquet if fmt == "parquet" else pd.read_csv
    nodes = read(out / f"nodes.{fmt}")
    assert tuple(nodes.columns) == schema.NODES
    t = np.unique(nodes["t_s"])
    np.testing.assert_allclose(t, np.arange(81) * 2.5e-4, atol=1e-12)     # output_dt, not the step
    assert sorted(np.unique(nodes["node"])) == [1, 5, 9, 13, 17]
    first = nodes[(nodes.t_s == 0) & (nodes.node == 9)].iloc[0]
    assert first.y_m == pytest.approx(1e-3 * np.sin(np.pi * 0.5), rel=1e-12)  # the pluck
    ten = read(out / f"tension.{fmt}")
    assert tuple(ten.columns) == schema.TENSION
    per_t = ten[ten.t_s == 0]
    assert len(per_t) == 16 + 17                                            # midpoints + nodes
    np.testing.assert_allclose(np.sort(per_t.s_m), np.sort(np.r_[(np.arange(16) + 0.5),
                                                                 np.arange(17)] * 0.999 / 16))
    # pre-stretch tension EA eps lam (the 1 mm pluck adds up to EA (pi A / L)^2 / 2 ~ 0.5 N)
    assert per_t.tension_N.median() == pytest.approx(1e5 * 0.5 * ((1 / 0.999)**2 - 1) / 0.999, abs=0.5)
    energy = read(out / f"energy.{fmt}")
    assert tuple(energy.columns) == schema.ENERGY and len(energy) == 81
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "finished" and s["steps"] > 0 and s["version"]
    for key in ("message", "wall_s", "rejected_steps", "rhs_evals", "newton_iterations",
                "max_constraint_violation"):
        assert key in s
    assert s["scene"]["filament"]["axial_damping_N_s"] == 0.0                # defaults resolved
    assert s["scene"]["constraints"]["method"] == "eliminate"


def test_bad_input_exits_2_with_one_line(tmp_path, capsys):
    path = _scene(tmp_path, [("n_elements = 16", "n_elements = -3")])
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "filament.n_elements" in err and "-3" in err and str(path) in err
    assert not (tmp_path / "o").exists()
    path = _scene(tmp_path, [("[initial]", "[bogus]\nx = 1\n\n[initial]")], name="b.toml")
    assert main(["simulate", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "bogus: unknown section" in capsys.readouterr().err


def test_diverging_run_exits_1_and_keeps_partial_output(tmp_path, capsys):
    # RK4 far above its stability limit h < 2.8 / omega_max (omega_max ~ 1e5 rad/s here)
    path = _scene(tmp_path, [('name = "generalized-alpha"\nstep_s = 2.5e-4', 'name = "rk4"\nstep_s = 1.0e-4')])
    out = tmp_path / "out"
    assert main(["simulate", str(path), "--out", str(out)]) == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "failed" and "t =" in s["message"]
    nodes = pd.read_parquet(out / "nodes.parquet")
    assert len(nodes) > 0 and np.isfinite(nodes[["x_m", "y_m", "z_m"]].to_numpy()).all()
    assert nodes.t_s.max() < 0.02


def test_supercritical_scene_exits_1_with_clear_message(tmp_path, capsys):
    path = _scene(tmp_path, [("[initial]", "[transport]\nspeed_m_s = 40.0\n\n[initial]")])
    out = tmp_path / "out"
    assert main(["simulate", str(path), "--out", str(out)]) == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "failed" and s["message"].startswith("supercritical transport")
    assert s["steps"] == 0 and len(pd.read_parquet(out / "nodes.parquet")) == 5
    tr = s["model"]["transport"]
    assert tr["max_speed_m_s"] == 40.0 and tr["critical_speed_m_s"] == pytest.approx(31.66, rel=2e-3)


def test_component_records_are_written_in_schema_order(tmp_path):
    from simulator._sections import SECTIONS, Section
    from simulator._system import ForceComponent

    class Probe(ForceComponent):
        name, table = "probe", "contacts"

        def add_force(self, t, q, v, Q):
            pass

        def add_jacobians(self, t, q, v, acc):
            return True

        def record(self, t, q, v):
            return [{"s_m": 0.5, "gap_m": float(q[6 * 8 + 1]), "t_s": t, "body": "probe",
                     "normal_N": 0.0, "friction_N": 0.0}]

    SECTIONS["probe"] = Section("probe", lambda raw, *, file, scene: {}, lambda r, model: [Probe()])
    try:
        path = _scene(tmp_path, [("[initial]", "[probe]\n\n[initial]")])
        out = tmp_path / "out"
        assert main(["simulate", str(path), "--out", str(out), "--format", "csv"]) == 0
        rows = pd.read_csv(out / "contacts.csv")
        assert tuple(rows.columns) == schema.CONTACTS and len(rows) == 81
        assert rows.gap_m.iloc[0] == pytest.approx(1e-3, rel=1e-12)       # midspan pluck at t = 0
        assert "contacts" in json.loads((out / "summary.json").read_text())["tables"]
    finally:
        del SECTIONS["probe"]
