"""filwind paper end to end on a short reversing scene: tables, figures, schema, sweep."""

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import tomli_w

from filwind._schema import load_toml
from filwind.cli import main
from simulator import schema
from simulator._cli_paper import paper_comparison, reversal_metrics
from simulator._winder_sections import _traverse_geometry

QUICK = "data_samples/scenes/paper_reversing_quick.toml"
pytestmark = pytest.mark.slow          # two short contact simulations (~10-30 s on 2 shared cores)


@pytest.fixture(scope="module")
def paper_dir(tmp_path_factory):
    """The quick scene shortened to 0.6 ms, started 2.5 mm before N so that rotor A
    pushes for ~0.4 ms and the handover at N lies inside the run."""
    tmp = tmp_path_factory.mktemp("paper")
    raw = load_toml(QUICK)
    raw["scene"].update(t_end_s=6e-4, output_dt_s=1e-5)
    raw["filament"].update(start_m=[0.0075, 0.0, 0.0], end_m=[0.0075, 0.0, 0.22])
    del raw["eyelet"]
    raw["traverse"]["ramp_s"] = 0.0
    for sec in ("traverse", "contact_roller"):
        raw[sec]["contact"]["friction_fit"] = str((Path(QUICK).parent / raw[sec]["contact"]["friction_fit"]).resolve())
    scene = tmp / "short.toml"
    scene.write_bytes(tomli_w.dumps(raw).encode())
    code = main(["paper", "--scene", str(scene), "--sweep-scene", str(scene), "--offsets=1e-4",
                 "--out", str(tmp / "out")])
    assert code == 0
    return tmp / "out"


def test_tables_keep_the_declared_schema(paper_dir):
    run = paper_dir / "run"
    for name, cols in (("contacts", schema.CONTACTS), ("events", schema.EVENTS), ("vanes", schema.VANES)):
        df = pd.read_parquet(run / f"{name}.parquet")
        assert tuple(df.columns[:len(cols)]) == cols
    vanes = pd.read_parquet(run / "vanes.parquet")
    assert sorted(vanes["rotor"].unique()) == ["A", "B"] and sorted(vanes["vane"].unique()) == [1, 2, 3]
    summary = json.loads((run / "summary.json").read_text())
    for key in ("reversing_gaps_s", "max_vane_contact_force_N", "tension_statistics", "traverse"):
        assert key in summary
    tr = summary["traverse"]
    # the vane pose of the table reproduces the blade in the world from the documented formula
    g = _traverse_geometry(summary["scene"]["traverse"])
    row = vanes[(vanes["rotor"] == "A") & (vanes["vane"] == 1)].iloc[5]
    u, w = np.asarray(tr["rotors"]["A"]["blade_outline_uw_m"]).T
    phi = row["theta_rad"]
    world = np.stack([row["pivot_x_m"] + u * np.cos(phi) - w * np.sin(phi),
                      row["pivot_y_m"] + u * np.sin(phi) + w * np.cos(phi)], axis=1)
    a = g.rotors[0]
    np.testing.assert_allclose(world, a.to_world(a.blade.points_uw, a.vane_angles(row["t_s"])[0])[:, :2],
                               atol=1e-12)


def test_reversal_and_comparison_numbers(paper_dir):
    run = paper_dir / "run"
    m = reversal_metrics(run)
    summary = json.loads((run / "summary.json").read_text())
    g = _traverse_geometry(summary["scene"]["traverse"])
    assert m["t_reversal_s"] == pytest.approx(g.reach_times(6e-4, "A")[0], abs=1e-12)
    assert 2e-4 < m["t_reversal_s"] < 6e-4
    assert m["node"] == 6                      # z = 0.10 m is nearest the plane z = 0.092 m
    # the contact record shows the handover A -> B near the kinematic reversal
    rev = [r for r in summary["reversals"] if r["from"] == "A" and r["to"] == "B"]
    assert rev and abs(rev[0]["time_s"] - m["t_reversal_s"]) < 2e-4
    assert m["gap_s"] >= 0 and math.isfinite(m["tension_fluctuation_N"])
    table = paper_comparison(run).set_index("quantity")
    assert table.loc["transport distance [mm]", "filwind"] == pytest.approx(53.0 * 6e-4 * 1e3)
    assert table.loc["traverse distance [mm]", "filwind"] == pytest.approx(4.267 * 6e-4 * 1e3)
    assert table["explanation"].str.len().min() > 30
    assert pd.read_csv(paper_dir / "comparison.csv").shape[0] == 6


def test_figures_and_sweep_written(paper_dir):
    for name in ("fig10_shape", "fig11_nodes", "fig12a_tension", "fig12b_vane_force", "sweep"):
        assert (paper_dir / f"{name}.png").stat().st_size > 5000
    sweep = pd.read_csv(paper_dir / "sweep.csv")
    assert sweep["handover_offset_s"].tolist() == [1e-4]
    # phase equivalent of the offset: omega * dt
    omega = math.pi * 4.267 / (3 * 0.020)
    assert sweep["rotor_b_phase_error_deg"][0] == pytest.approx(math.degrees(omega * 1e-4))


def test_bad_offsets_exit_2(tmp_path, capsys):
    assert main(["paper", "--offsets", "a,b", "--out", str(tmp_path)]) == 2
    assert "--offsets" in capsys.readouterr().err
