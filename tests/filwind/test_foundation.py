import json
import math

import pandas as pd
import pytest

from filwind import UserError
from filwind._io import read_table, write_json, write_table
from filwind._schema import Field, load_toml, parse_section, positive, vector
from filwind.cli import main

FIELDS = (Field("length_m", float, check=positive), Field("n_elements", int, default=8),
          Field("origin_m", list, default=[0.0, 0.0, 0.0], check=vector(3)))


def test_parse_section_fills_defaults_and_converts_ints():
    out = parse_section({"length_m": 1}, FIELDS, where="filament")
    assert out == {"length_m": 1.0, "n_elements": 8, "origin_m": [0.0, 0.0, 0.0]}
    assert isinstance(out["length_m"], float)


@pytest.mark.parametrize("data, match", [
    ({"length_m": 1.0, "lenght_m": 2.0}, r"filament\.lenght_m: unknown key"),
    ({}, r"filament\.length_m: required key is missing"),
    ({"length_m": -1.0}, r"filament\.length_m: must be positive \(got -1\.0\)"),
    ({"length_m": math.nan}, r"filament\.length_m: must be a finite number"),
    ({"length_m": "1"}, r"must be of type float"),
    ({"length_m": True}, r"must be of type float"),
    ({"length_m": 1.0, "origin_m": [0, 1]}, r"origin_m: must be a list of 3 finite numbers"),
])
def test_parse_section_errors_name_key_and_value(data, match):
    with pytest.raises(UserError, match=match):
        parse_section(data, FIELDS, where="filament", file="scene.toml")


def test_load_toml_reports_file_and_syntax(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[filament\nlength_m = 1")
    with pytest.raises(UserError, match=r"bad\.toml: not valid TOML"):
        load_toml(bad)
    with pytest.raises(UserError, match=r"missing\.toml: file not found"):
        load_toml(tmp_path / "missing.toml")


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_write_table_roundtrip_and_no_temp_left(tmp_path, fmt):
    df = pd.DataFrame({"t_s": [0.0, 0.5], "x_m": [1.0, 2.0]})
    path = write_table(df, tmp_path / "nodes", fmt=fmt)
    assert path.suffix == f".{fmt}"
    pd.testing.assert_frame_equal(read_table(tmp_path / "nodes", columns=("t_s",)), df)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_read_table_names_missing_column(tmp_path):
    write_table(pd.DataFrame({"t_s": [0.0]}), tmp_path / "a", fmt="csv")
    with pytest.raises(UserError, match=r"a\.csv: missing column\(s\) \['x_m'\]"):
        read_table(tmp_path / "a.csv", columns=("t_s", "x_m"))


def test_write_json_maps_nonfinite_to_null(tmp_path):
    write_json({"a": math.inf, "b": [1.5]}, tmp_path / "s.json")
    assert json.loads((tmp_path / "s.json").read_text()) == {"a": None, "b": [1.5]}


def test_cli_unknown_command_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["no-such-command"])
    assert exc.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_read_json_names_file_for_missing_and_bad_syntax(tmp_path):
    from filwind._io import read_json

    bad = tmp_path / "summary.json"
    bad.write_text("{not json")
    with pytest.raises(UserError, match=r"summary\.json: not valid JSON"):
        read_json(bad)
    with pytest.raises(UserError, match=r"nope\.json: file not found"):
        read_json(tmp_path / "nope.json")
    write_json({"a": [1, 2]}, tmp_path / "ok.json")
    assert read_json(tmp_path / "ok.json") == {"a": [1, 2]}
