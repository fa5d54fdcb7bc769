"""Friction fit against the known generating law of synthetic capstan readings."""

import math

import numpy as np
import pandas as pd
import pytest

from filwind import UserError
from filwind.cli import main
from simulator._friction import fit_friction, load_fit, read_readings, write_fit

SAMPLE = "data_samples/friction/rhodes_synthetic.csv"


def _write(tmp_path, rows, header="speed_m_min,input_tension_N,output_tension_N,wrap_angle_deg"):
    p = tmp_path / "r.csv"
    p.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return p


def test_capstan_mu_is_exact_for_noise_free_readings(tmp_path):
    rows = [(v, 0.3, 0.3 * math.exp((0.31 - 4e-4 * v) * math.pi / 2), 90) for v in (20, 50, 80, 100)]
    fit = fit_friction(read_readings(_write(tmp_path, rows)))
    assert fit.mu0 == pytest.approx(0.31, abs=1e-12)
    assert fit.slope_s_m == pytest.approx(-4e-4 * 60, rel=1e-10)
    assert fit.residual_sd < 1e-12


def test_fit_recovers_generating_law_within_its_confidence(tmp_path):
    """Monte Carlo over seeds: the 95 % band of the mean line covers the true line
    at mid-range in about 95 % of synthetic data sets (binomial 3-sigma bounds)."""
    true_mu0, true_slope = 0.30, -0.03                  # per m/s
    speeds = np.repeat([20, 40, 60, 80, 100], 6) / 60.0
    covered = 0
    n_sets = 200
    for seed in range(n_sets):
        rng = np.random.default_rng(seed)
        mu = true_mu0 + true_slope * speeds + rng.normal(0, 0.006, speeds.size)
        df = pd.DataFrame({"speed_m_s": speeds, "mu": mu})
        fit = fit_friction(df)
        i = len(fit.band) // 2
        truth = true_mu0 + true_slope * fit.band["speed_m_s"][i]
        covered += fit.band["mu_lower"][i] <= truth <= fit.band["mu_upper"][i]
    p = covered / n_sets
    assert abs(p - 0.95) < 3 * math.sqrt(0.95 * 0.05 / n_sets)


def test_sample_data_fit_matches_its_documented_law():
    fit = fit_friction(read_readings(SAMPLE))
    # generating law in the file header: mu = 0.300 - 0.030 v[m/s], scatter sd 0.006
    assert abs(fit.mu0 - 0.300) < 3 * fit.mu0_se
    assert abs(fit.slope_s_m + 0.030) < 3 * fit.slope_se
    assert fit.residual_sd == pytest.approx(0.006, rel=0.35)
    assert fit.n_speeds == 5 and fit.n_readings == 30
    assert fit.per_speed["n"].tolist() == [6] * 5
    assert fit.v_min_m_s == pytest.approx(20 / 60) and fit.v_max_m_s == pytest.approx(100 / 60)


def test_cli_writes_fit_and_plot_that_a_scene_can_load(tmp_path):
    out = tmp_path / "fit.toml"
    assert main(["friction", SAMPLE, "--out", str(out)]) == 0
    assert out.with_suffix(".png").stat().st_size > 1000
    fit = load_fit(out)
    assert set(fit) == {"mu0", "slope_s_m", "v_min_m_s", "v_max_m_s"}


@pytest.mark.parametrize("rows, match", [
    ([(20, 0.3, 0.35, 90), (40, -0.3, 0.35, 90), (60, 0.3, 0.35, 90)], r"input_tension_N: must be positive"),
    ([(20, 0.3, 0.35, 90), (40, 0.3, 0.25, 90), (60, 0.3, 0.35, 90)], r"output tension below input"),
    ([(20, 0.3, 0.35, 90), (20, 0.3, 0.36, 90), (40, 0.3, 0.35, 90)], r"needs readings at >= 3 distinct"),
    ([(20, 0.3, 0.35, 0), (40, 0.3, 0.36, 90), (60, 0.3, 0.35, 90)], r"wrap_angle: must be positive"),
])
def test_bad_readings_are_named(tmp_path, rows, match):
    path = _write(tmp_path, rows)
    with pytest.raises(UserError, match=match):
        fit_friction(read_readings(path), source=str(path))


def test_cli_exit_code_2_on_bad_data(tmp_path, capsys):
    path = _write(tmp_path, [(20, 0.3, 0.35)], header="speed_m_min,input_tension_N,output_tension_N")
    assert main(["friction", str(path), "--out", str(tmp_path / "f.toml")]) == 2
    assert "wrap_angle" in capsys.readouterr().err


def test_fit_file_round_trip(tmp_path):
    fit = fit_friction(read_readings(SAMPLE))
    p = write_fit(fit, tmp_path / "f.toml")
    assert load_fit(p)["mu0"] == pytest.approx(fit.mu0, rel=1e-15)
    bad = tmp_path / "bad.toml"
    bad.write_text("[friction_fit]\nmu0 = 0.3\nslope_s_m = -1.0\nv_min_m_s = 0.1\nv_max_m_s = 1.0\n")
    with pytest.raises(UserError, match="negative inside its own speed range"):
        load_fit(bad)
