"""filwind paper end to end on the quick reversing scene: tables, handover, figures, schema, sweep."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from filwind.cli import main
from simulator import schema
from simulator._cli_paper import paper_comparison, reversal_metrics
from simulator._traverse import handover_time_scale_s
from simulator._winder_sections import _traverse_geometry

QUICK = "data_samples/scenes/paper_reversing_quick.toml"
pytestmark = pytest.mark.slow          # two 4 ms contact simulations (a few seconds each on 2 shared cores)


@pytest.fixture(scope="module")
def paper_dir(tmp_path_factory):
    """``filwind paper --quick`` with a one-offset sweep: the quick scene (4 ms, one reversal
    at N near 2.4 ms) and one sweep run."""
    tmp = tmp_path_factory.mktemp("paper")
    code = main(["paper", "--quick", "--sweep-scene", QUICK, "--offsets=1e-4", "--out", str(tmp / "out")])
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


def test_one_handover_of_the_order_of_the_lay_lag_then_b_carries(paper_dir):
    """The quick scene: A pushes to N, lets go, and after a no-contact interval of the order
    of the lay-lag time a/v (free length a = 45 mm, docs/winder.md) vane B carries the
    filament back: exactly one reversal, A -> B, near the kinematic one."""
    run = paper_dir / "run"
    m = reversal_metrics(run)
    summary = json.loads((run / "summary.json").read_text())
    g = _traverse_geometry(summary["scene"]["traverse"])
    assert m["t_reversal_s"] == pytest.approx(g.reach_times(4e-3, "A")[0], abs=1e-12)
    assert 2.2e-3 < m["t_reversal_s"] < 2.6e-3
    assert m["node"] == 2                      # z = 0.045 m: the traverse plane
    rev = summary["reversals"]
    assert [(r["from"], r["to"]) for r in rev] == [("A", "B")]
    assert abs(rev[0]["time_s"] - m["t_reversal_s"]) < 2e-4
    a_over_v = handover_time_scale_s(0.045, 53.0)
    assert 0.1 * a_over_v < m["gap_s"] < 1.5 * a_over_v
    contacts = pd.read_parquet(run / "contacts.parquet")
    on = contacts.pivot_table(index="t_s", columns="body", values="normal_N", aggfunc="sum") > 0
    t = on.index.to_numpy()
    b_on = on[[c for c in on.columns if c.startswith("vane_B")]].any(axis=1).to_numpy()
    a_on = on[[c for c in on.columns if c.startswith("vane_A")]].any(axis=1).to_numpy()
    # after the catch B may bounce once or twice; A never touches again; over the last
    # 0.5 ms B carries the filament
    assert not a_on[t > rev[0]["gap_end_s"]].any()
    assert b_on[t > 3.5e-3].mean() > 0.95


def test_comparison_numbers(paper_dir):
    table = paper_comparison(paper_dir / "run").set_index("quantity")
    assert table.loc["transport distance [mm]", "filwind"] == pytest.approx(53.0 * 4e-3 * 1e3)
    assert table.loc["traverse distance [mm]", "filwind"] == pytest.approx(4.267 * (4e-3 - 5e-5) * 1e3)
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
