"""``filwind track``: several folders, outputs, skipping finished work, user errors."""

import json
import math

import numpy as np
import pandas as pd

from _track_scenes import render, renderer, straight_line, write_folder
from filwind.cli import main
from tracking import schema
from tracking._cli_track import load_blades


def _footage(tmp_path, name, y0, n=4, extra=""):
    rend = renderer(snr=10)
    rng = np.random.default_rng(int(y0))
    frames = [render(rend, straight_line(y0=y0, slope=0.1), rng=rng) for _ in range(n)]
    return write_folder(tmp_path / name, frames, extra_toml=extra)


VANE_TOML = """
rail_y_px = 120.0
[[vane]]
vane = 3
pivot_px = [128.0, 250.0]
hub_px = 30.0
tip_px = 110.0
half_width_px = 6.0
theta0_rad = -1.2
omega_rad_s = 40.0
"""


def test_two_folders_each_get_their_outputs_and_reruns_skip(tmp_path, capsys):
    a = _footage(tmp_path, "shot_a", 80.0)
    b = _footage(tmp_path, "shot_b", 150.0, extra="pixel_size_m = 5e-5\n")
    vanes = tmp_path / "vanes.toml"
    vanes.write_text(VANE_TOML)
    out = tmp_path / "out"
    code = main(["track", str(a), str(b), "--out", str(out), "--vanes", str(vanes),
                 "--workers", "1", "--qa-frames", "2"])
    assert code == 0
    for name in ("shot_a", "shot_b"):
        d = out / name
        cl = pd.read_parquet(d / "centreline.parquet")
        assert tuple(cl.columns) == schema.CENTRELINE and set(cl["frame"]) == {0, 1, 2, 3}
        assert tuple(pd.read_parquet(d / "vanes.parquet").columns) == schema.VANES
        assert tuple(pd.read_parquet(d / "events.parquet").columns) == schema.EVENTS
        fr = pd.read_parquet(d / "frames.parquet")
        assert list(fr["status"]) == ["ok"] * 4
        summary = json.loads((d / "summary.json").read_text())
        assert summary["status"] == "ok" and summary["n_ok"] == 4
        assert summary["conventions"]["event_kinds"] == ["contact_start", "contact_end"]
        assert (d / "qa" / "contact_sheet.png").stat().st_size > 1000
        assert not (d / ".track-chunks").exists()  # finished: chunks removed
    # the scale calibration of shot_b gives metres: 5e-5 m per px
    cl = pd.read_parquet(out / "shot_b" / "centreline.parquet")
    np.testing.assert_allclose(cl["x_m"] / cl["x_px"], 5e-5, rtol=1e-9)
    assert pd.read_parquet(out / "shot_a" / "centreline.parquet")["x_m"].isna().all()
    capsys.readouterr()
    assert main(["track", str(a), "--out", str(out), "--vanes", str(vanes), "--workers", "1"]) == 0
    assert "skipped" in capsys.readouterr().err


def test_user_errors_exit_2_with_file_and_field(tmp_path, capsys):
    a = _footage(tmp_path, "shot", 90.0, n=2)
    bad = tmp_path / "bad.toml"
    bad.write_text(VANE_TOML.replace("tip_px = 110.0", "tip_px = 20.0"))
    assert main(["track", str(a), "--out", str(tmp_path / "o"), "--vanes", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "vane[0]" in err and "Traceback" not in err
    typo = tmp_path / "typo.toml"
    typo.write_text(VANE_TOML.replace("hub_px", "hub"))
    assert main(["track", str(a), "--out", str(tmp_path / "o"), "--vanes", str(typo)]) == 2
    assert "hub" in capsys.readouterr().err
    assert main(["track", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 2
    assert "missing" in capsys.readouterr().err


def test_vane_file_from_synth_truth_summary(tmp_path):
    summary = {"scene": {"rail_y_px": 256.0, "vanes": [
        {"vane": 0, "pivot_px": [140.0, 800.0], "omega_rad_s": 49.6, "hub_px": 60.0,
         "tip_px": 600.0, "half_width_px": 6.0, "tip_bevel_px": 30.0, "theta0_rad": -1.1},
        {"vane": 1, "pivot_px": [240.0, 800.0], "omega_rad_s": -49.6, "hub_px": 60.0,
         "tip_px": 600.0, "half_width_px": 6.0, "tip_bevel_px": 30.0, "theta0_rad": -1.2}]}}
    path = tmp_path / "summary.json"
    path.write_text(json.dumps(summary))
    blades, rail = load_blades(path)
    assert rail == 256.0 and [b.vane for b in blades] == [0, 1]
    assert blades[1].omega_rad_s == -49.6 and blades[0].tip_bevel_px == 30.0
    assert math.isclose(blades[0].predict(0.01), -1.1 + 0.496)
