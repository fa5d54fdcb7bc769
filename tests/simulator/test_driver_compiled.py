"""The driver's compiled loop (``Integrator.advance``) against its step-by-step twin.

The compiled loop runs the same compiled step kernels, so the twin of each
run is the same run through :func:`simulator._driver._run_steps` (the loop in
Python calling ``step`` and ``dense``): identical step, rejection and
evaluation counts, the same output instants and messages, states to 1e-12
relative (the same arithmetic, only the caller differs). The Python model
path behind both is held to these by ``test_core_kernels.py``.
"""

import numpy as np
import pytest

from simulator import IntegratorOptions, simulate
from simulator._bench_work_precision import CASES
from simulator._scene import build_model, parse_scene
from simulator.integrators import DOP853, RK4


@pytest.fixture(scope="module")
def pendulum():
    """Berzeri-Shabana pendulum (4 elements): a scene with a compiled core."""
    model = build_model(parse_scene(CASES["pendulum"].raw(4)))
    assert model.compiled_core() is not None
    return model, 2.8 / model.max_frequency_estimate()


def _both(monkeypatch, model, cls, **kw):
    """``(compiled loop, step by step)`` results of one run; asserts the first used chunks."""
    calls = []
    advance = cls.advance

    def spy(self, *args, **kwargs):
        calls.append(kwargs["max_steps"])
        return advance(self, *args, **kwargs)

    with monkeypatch.context() as mp:
        mp.setattr(cls, "advance", spy)
        fast = simulate(model, integrator=cls.name, energy=False, **kw)
    assert len(calls) >= 1
    with monkeypatch.context() as mp:
        mp.setattr(cls, "can_advance", lambda self: False)
        slow = simulate(model, integrator=cls.name, energy=False, **kw)
    return fast, slow, calls


def _assert_same(fast, slow):
    assert (fast.status, fast.message) == (slow.status, slow.message)
    assert (fast.steps, fast.rejected_steps, fast.rhs_evals) == \
        (slow.steps, slow.rejected_steps, slow.rhs_evals)
    assert np.array_equal(fast.t_s, slow.t_s)
    np.testing.assert_allclose(fast.q, slow.q, rtol=0, atol=1e-12 * abs(slow.q).max())
    np.testing.assert_allclose(fast.v, slow.v, rtol=0, atol=1e-12 * abs(slow.v).max())
    assert np.all(np.isnan(fast.kinetic_J)) and np.all(fast.constraint_violation_m == 0.0)


@pytest.mark.parametrize("cls, opts", [
    (RK4, "step"),
    (DOP853, IntegratorOptions(rtol=1e-7, atol=1e-7)),
], ids=["rk4", "dop853"])
def test_compiled_loop_takes_the_same_steps_and_samples(monkeypatch, pendulum, cls, opts):
    """0.3 s in several chunks, output instants off the step grid (several per step)."""
    model, h_lim = pendulum
    if opts == "step":
        opts = IntegratorOptions(step_s=0.7 * h_lim)
    fast, slow, calls = _both(monkeypatch, model, cls, t_end_s=0.3, output_dt_s=1.3e-3,
                              options=opts)
    assert fast.success and fast.t_s.size == 232
    assert fast.steps > 2 * 16 and len(calls) >= 2    # more than one chunk
    _assert_same(fast, slow)


def test_compiled_loop_divergence_keeps_the_finite_part(monkeypatch, pendulum):
    """rk4 at 3x its stability limit: stops at the first non-finite state, as the twin."""
    model, h_lim = pendulum
    with np.errstate(all="ignore"):
        fast, slow, _ = _both(monkeypatch, model, RK4, t_end_s=1.0, output_dt_s=5e-3,
                              options=IntegratorOptions(step_s=3.0 * h_lim))
    assert fast.status == "failed" and "diverged" in fast.message and "t = " in fast.message
    assert 1 <= fast.t_s.size < 201
    assert np.all(np.isfinite(fast.q)) and np.all(np.isfinite(fast.v))
    _assert_same(fast, slow)


def test_compiled_loop_step_collapse_is_reported(monkeypatch, pendulum):
    """dop853 with a minimum step above the steps it needs: the twin's failure and message."""
    model, _ = pendulum
    fast, slow, _ = _both(monkeypatch, model, DOP853, t_end_s=0.2, output_dt_s=1e-3,
                          options=IntegratorOptions(rtol=1e-9, atol=1e-9, min_step_s=3.4e-3))
    assert fast.status == "failed" and "step-size collapse" in fast.message
    assert fast.steps >= 3 and fast.t_s.size > fast.steps   # the outputs before it are kept
    _assert_same(fast, slow)


def test_compiled_loop_honours_the_wall_limit(pendulum):
    model, h_lim = pendulum
    res = simulate(model, t_end_s=1e3, output_dt_s=0.1, integrator="rk4",
                   step_s=0.1 * h_lim, energy=False, max_wall_s=0.05)
    assert res.status == "failed" and "wall-time limit" in res.message
    assert 0 < res.t_s[-1] < 1e3 and res.steps > 0
