"""The fused compiled core and the compiled integrator paths against their NumPy/Python twins.

Tolerances: the compiled force and accelerations sum the same terms in another
order, so they agree with the Python path to ~1e-14 relative (asserted 1e-12);
the mass solves (Kronecker and general banded Cholesky) against a dense LU solve
of ``M_ff`` to 1e-12 of the largest entry (``M_ff`` is well conditioned here,
~1e3); the constant-restraint fast path against the general per-call path of the
same core exactly (adding zero prescribed accelerations changes no bit);
Jacobians against central differences (h = 1e-7) to 2e-6 of the largest entry
(the differencing error); band LU and solves against LAPACK to 1e-12; whole
compiled runs against the Python path of the same integrator to 1e-9 relative
(round-off amplified over the run), with the same step and evaluation counts.
"""

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.linalg.lapack import dgbtrf, dgbtrs

from simulator import IntegratorOptions, simulate
from simulator._core_kernels import (accelerations, assemble_iteration_band, band_lu, band_matvec,
                                     band_solve, cholesky_solve, jacobian_blocks, mass_solve,
                                     newton_verdict, reduced_force)
from simulator._loads import EndTension, Gravity, HarmonicMotion, Restraint, TransportSpeed
from simulator._model import FilamentModel
from simulator._system import ForceComponent
from simulator.integrators._base import NewtonMonitor, hermite5_numpy
from simulator.integrators._compiled import hermite5, weighted_rms

from _differences import force_differences


def _model(rng, *, ne=5, speed=4.0, ramp=0.05, components=None):
    l = 0.2
    s = np.linspace(0.0, ne * l, ne + 1)
    pos = np.stack([s, 0.02 * np.sin(3 * s), 0.01 * s**2], 1) + 0.002 * rng.normal(size=(ne + 1, 3))
    slope = np.tile([1.001, 0.0, 0.0], (ne + 1, 1)) + 0.01 * rng.normal(size=(ne + 1, 3))
    if components is None:  # both kinds the core fuses: follower and dead end loads
        components = [EndTension(0, 2.0, sign=-1.0), EndTension(ne, 1.5, direction=(1.0, 0.2, 0.0))]
    return FilamentModel(
        pos, slope, element_length_m=l, rho_a_kg_m=0.05, ea_N=200.0, ei_N_m2=1e-3,
        axial_damping_N_s=0.5, bending_damping_N_m2_s=1e-5, gravity=Gravity((0.0, 0.0, -9.81)),
        transport=TransportSpeed(speed, ramp), restraints=[Restraint(ne, (0, 1, 2))],
        motions=[HarmonicMotion(0, (0, 2), (1e-3, 2e-3), (30.0, 45.0), (0.3, 1.0))],
        components=components)


def _state(model, rng):
    q0, v0 = model.initial_state()
    return q0 + 1e-3 * rng.normal(size=q0.shape), 0.05 * rng.normal(size=v0.shape)


def _python_force(m, t, q, v):
    x, xd = m.full_state(t, q, v)
    return m._reduced_force(t, m._full_force(t, x, xd))


class _Pull(ForceComponent):
    """A Python-only component (constant point force mid-element): the core cannot fuse it."""

    name = "pull"

    def add_force(self, t, q, v, Q):
        self.model.add_point_forces(Q, [1], [0.3], [[0.0, 0.4, -0.2]])

    def add_jacobians(self, t, q, v, acc):
        return True


@pytest.mark.parametrize("t", [0.0, 0.02, 0.2])   # before, inside and after the ramp
def test_compiled_force_and_accelerations_match_the_python_path(t):
    rng = np.random.default_rng(3)
    m = _model(rng)
    assert m.compiled_core() is not None
    q, v = _state(m, rng)
    ref = _python_force(m, t, q, v)
    np.testing.assert_allclose(m.force(t, q, v), ref, rtol=0, atol=1e-12 * abs(ref).max())
    acc = m._solver.solve(ref)
    np.testing.assert_allclose(m.accelerations(t, q, v), acc, rtol=0, atol=1e-12 * abs(acc).max())


def test_python_components_still_add_through_the_contract():
    rng = np.random.default_rng(4)
    m = _model(rng, components=[EndTension(0, 2.0, sign=-1.0), _Pull()])
    assert m.compiled_core() is None       # integrators must take their Python paths
    q, v = _state(m, rng)
    ref = _python_force(m, 0.01, q, v)
    np.testing.assert_allclose(m.force(0.01, q, v), ref, rtol=0, atol=1e-12 * abs(ref).max())
    np.testing.assert_allclose(m.accelerations(0.01, q, v), m._solver.solve(ref), rtol=1e-12,
                               atol=1e-12)


@pytest.mark.parametrize("restraints, kronecker", [
    ([Restraint(0, (0, 1, 2)), Restraint(5, (3, 4, 5))], True),   # whole triples only
    ([Restraint(0, (1,))], False),                                 # only node 1's y: general
])
def test_mass_solve_matches_a_dense_solve_of_the_free_mass(restraints, kronecker):
    rng = np.random.default_rng(11)
    ref_model = _model(rng)
    m = FilamentModel(ref_model.positions(ref_model.x0), ref_model.slopes(ref_model.x0),
                      element_length_m=0.2, rho_a_kg_m=0.05, ea_N=200.0, ei_N_m2=1e-3,
                      gravity=Gravity((0.0, 0.0, -9.81)), restraints=restraints)
    core = m.compiled_core()
    assert (core.data.kdinv.size > 0) == kronecker
    dense = m.mass.toarray()
    b = rng.normal(size=m.n)
    ref = np.linalg.solve(dense, b)
    x = b.copy()
    mass_solve(core.data, x)
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-12 * abs(ref).max())
    q, v = _state(m, rng)
    acc = np.linalg.solve(dense, _python_force(m, 0.0, q, v))
    np.testing.assert_allclose(m.accelerations(0.0, q, v), acc, rtol=0, atol=1e-12 * abs(acc).max())


def test_constant_restraints_set_once_give_the_numbers_of_the_general_path():
    rng = np.random.default_rng(12)
    m = _model(rng)              # node 5 restrained (kin 0..2), node 0 moving in x, z (kin 3, 4)
    fast = m.compiled_core().data
    np.testing.assert_array_equal(fast.mov, [3, 4])
    general = fast._replace(mov=np.arange(fast.kin.size))   # every kinematic coordinate per call
    q, v = _state(m, rng)
    for t in (0.0, 0.013):
        got = [np.empty(m.n) for _ in range(4)]
        reduced_force(fast, t, q, v, got[0])
        accelerations(fast, t, q, v, got[1])
        reduced_force(general, t, q, v, got[2])
        accelerations(general, t, q, v, got[3])
        np.testing.assert_array_equal(got[0], got[2])
        np.testing.assert_array_equal(got[1], got[3])


def _band_to_dense(ab, kl, ku, n):
    dense = np.zeros((n, n))
    for j in range(n):
        for i in range(max(0, j - ku), min(n, j + kl + 1)):
            dense[i, j] = ab[kl + ku + i - j, j]
    return dense


def test_banded_iteration_matrix_matches_central_differences_of_the_compiled_force():
    rng = np.random.default_rng(5)
    m = _model(rng)
    core = m.compiled_core()
    t = 0.02
    q, v = _state(m, rng)
    stiff, damp = core.new_blocks()
    jacobian_blocks(core.data, t, q, v, stiff, damp)
    kl, ku, shape = core.band_shape(1)
    mats = {}
    for name, ck, cd in (("q", -1.0, 0.0), ("v", 0.0, -1.0)):   # ab = K or D (no mass)
        ab = np.zeros(shape)
        assemble_iteration_band(core.data, stiff, damp, np.zeros((1, 1)), np.full((1, 1), ck),
                                np.full((1, 1), cd), ab, kl, ku)
        mats[name] = _band_to_dense(ab, kl, ku, m.n)
    for mat, fd in zip((mats["q"], mats["v"]), force_differences(m, t, q, v)):
        np.testing.assert_allclose(mat, fd, rtol=0, atol=2e-6 * abs(fd).max())
    kq, kv = m.jacobians(t, q, v)   # the sparse API gives the same matrices
    np.testing.assert_allclose(kq.toarray(), mats["q"], rtol=0, atol=1e-12 * abs(mats["q"]).max())
    np.testing.assert_allclose(kv.toarray(), mats["v"], rtol=0, atol=1e-12 * abs(mats["v"]).max())


def test_band_lu_and_solve_match_lapack():
    rng = np.random.default_rng(6)
    n, kl, ku = 40, 5, 5
    ab = np.zeros((2 * kl + ku + 1, n))
    ab[kl:] = rng.normal(size=(kl + ku + 1, n))    # general nonsymmetric band: pivoting happens
    ref_lu, ref_piv, info = dgbtrf(ab.copy(), kl, ku)
    assert info == 0
    lu, piv = ab.copy(), np.zeros(n, np.int64)
    assert band_lu(lu, kl, ku, piv) == 0
    np.testing.assert_array_equal(piv, ref_piv)
    np.testing.assert_allclose(lu, ref_lu, rtol=1e-12, atol=1e-12)
    b = rng.normal(size=n)
    x = b.copy()
    band_solve(lu, kl, ku, piv, x)
    np.testing.assert_allclose(x, dgbtrs(ref_lu, kl, ku, b, ref_piv)[0], rtol=1e-12, atol=1e-12)
    dense = _band_to_dense(ab, kl, ku, n)
    np.testing.assert_allclose(dense @ x, b, rtol=0, atol=1e-10)
    y = np.empty(n)
    sym = np.zeros((2 * kl + 1, n))
    sym[:] = ab[kl:]                                # the square band of the same matrix (kl = ku)
    band_matvec(sym, x, y)
    np.testing.assert_allclose(y, b, rtol=0, atol=1e-10)
    singular = np.zeros_like(ab)
    assert band_lu(singular, kl, ku, piv) == 1


def test_banded_cholesky_solve_matches_scipy():
    rng = np.random.default_rng(7)
    n, kd = 30, 4
    a = rng.normal(size=(n, n))
    spd = np.triu(np.tril(a @ a.T + n * np.eye(n), kd), -kd)
    lower = np.zeros((kd + 1, n))
    for i in range(kd + 1):
        lower[i, :n - i] = np.diagonal(spd, -i)
    cb = sla.cholesky_banded(lower, lower=True)
    b = rng.normal(size=n)
    x = b.copy()
    cholesky_solve(cb, 1.0 / cb[0], x)
    np.testing.assert_allclose(x, sla.cho_solve_banded((cb, True), b), rtol=1e-12, atol=1e-14)


def test_compiled_hermite_dense_output_matches_the_numpy_twin():
    rng = np.random.default_rng(8)
    ends = [rng.normal(size=7) for _ in range(6)]
    q, v = np.empty(7), np.empty(7)
    for s in (0.0, 0.3, 1.0):
        hermite5(*ends, 2e-3, s, q, v)
        qr, vr = hermite5_numpy(*ends, 2e-3, s)
        np.testing.assert_allclose(q, qr, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(v, vr, rtol=1e-12, atol=1e-12)
    hermite5(*ends, 2e-3, 1.0, q, v)                # interpolates both ends
    np.testing.assert_allclose(q, ends[3], rtol=1e-13)


def test_compiled_error_norm_matches_numpy():
    rng = np.random.default_rng(10)
    x, y, q0, q1 = (rng.normal(size=9) for _ in range(4))
    scale = 1e-8 + 1e-5 * np.maximum(np.abs(q0), np.abs(q1))
    ref = np.sqrt(np.mean((0.3 * (x - y) / scale) ** 2))
    assert weighted_rms(0.3, x, y, q0, q1, 1e-8, 1e-5) == pytest.approx(ref, rel=1e-13)
    empty = np.zeros(0)
    assert weighted_rms(1.0, empty, empty, empty, empty, 1e-8, 1e-5) == 0.0


def test_newton_verdict_follows_the_contraction_estimate():
    mon = NewtonMonitor(max_iter=8)
    mon.start()
    tol = 1e-3
    assert mon.verdict(0, 1.0, tol) == NewtonMonitor.CONTINUE
    assert mon.verdict(1, 0.1, tol) == NewtonMonitor.CONTINUE       # rate 0.1: 0.011 > tol
    assert mon.verdict(2, 0.005, tol) == NewtonMonitor.CONVERGED    # rate 0.05: 2.6e-4 < tol
    assert mon.rate == pytest.approx(0.05)
    mon.start()
    assert mon.verdict(0, 0.01, tol) == NewtonMonitor.CONVERGED     # remembered rate: 5e-4 < tol
    mon.forget()
    mon.start()
    assert mon.verdict(0, 0.01, tol) == NewtonMonitor.CONTINUE
    assert mon.verdict(1, 0.02, tol) == NewtonMonitor.DIVERGED      # rate >= 1
    assert newton_verdict(np.array([np.nan, 0.0, np.nan]), 0, np.nan, tol, 8, 10) == -1


_RUNS = [
    ("gauss-legendre", IntegratorOptions(step_s=2e-3)),
    ("generalized-alpha", IntegratorOptions(rtol=1e-5, atol=1e-8)),
    ("generalized-alpha", IntegratorOptions(step_s=2e-3, fixed_step=True)),
    ("rk4", IntegratorOptions(step_s=2e-5)),
    ("dop853", IntegratorOptions(rtol=1e-6, atol=1e-8)),
]


@pytest.mark.parametrize("name, opts", _RUNS, ids=[f"{n}-{i}" for i, (n, _) in enumerate(_RUNS)])
def test_compiled_integrator_paths_match_the_python_paths(name, opts):
    t_end = 0.002 if name in ("rk4", "dop853") else 0.02
    results = []
    for compiled in (True, False):
        m = _model(np.random.default_rng(9), ne=4)
        if not compiled:
            m.compiled_core = lambda: None   # the MechanicalSystem protocol only
        results.append(simulate(m, t_end_s=t_end, output_dt_s=t_end / 8, integrator=name,
                                options=opts, energy=False))
    fast, slow = results
    assert fast.success and slow.success
    assert (fast.steps, fast.rejected_steps, fast.newton_iterations, fast.jacobian_evals) == \
        (slow.steps, slow.rejected_steps, slow.newton_iterations, slow.jacobian_evals)
    assert fast.rhs_evals == slow.rhs_evals
    scale = abs(slow.q).max()
    np.testing.assert_allclose(fast.q, slow.q, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(fast.v, slow.v, rtol=0, atol=1e-9 * abs(slow.v).max())
