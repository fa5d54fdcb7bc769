"""The stability bench's RK4 step limit: undamped axial waves, or the Kelvin-Voigt eigenvalue."""

import pytest

from simulator._bench_stability import _rk4_limit, stability_cases
from simulator._scene import build_model, parse_scene


def _model(name):
    case = next(c for c in stability_cases() if c.name == name)
    return case, build_model(parse_scene(case.raw))


@pytest.mark.parametrize("name", ["base", "E=15GPa"])
def test_undamped_limit_is_the_axial_wave_limit(name):
    # E = 15 GPa: the Arnoldi spectral radius is 0.6 % above omega_max; not a damped limit
    _, model = _model(name)
    assert _rk4_limit(model) == pytest.approx(2.8 / model.max_frequency_estimate(), rel=1e-12)


def test_kelvin_voigt_limit_is_the_viscous_eigenvalue():
    # highest mode of m s^2 + alpha k s + k = 0 with alpha omega >> 1: s ~ -alpha omega^2,
    # so the real-axis RK4 limit is 2.8 / (alpha omega_max^2) (5 % for the estimates)
    case, model = _model("damping=1e-2s")
    omega = model.max_frequency_estimate()
    alpha = 1e-2
    assert _rk4_limit(model) == pytest.approx(2.8 / (alpha * omega**2), rel=0.05)
    assert _rk4_limit(model) < 1e-3 * 2.8 / omega
