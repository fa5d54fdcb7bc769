"""ANCF cable element kernels against closed forms and complex-step derivatives."""

import numpy as np
import pytest

from simulator._element import (axial_force_at, element_matrices, make_basis,
                                shape_functions)
from simulator._element import internal_forces_numpy as internal_forces

KW = dict(ea=50.0, ei=0.7, d_axial=0.3, d_bending=0.2)
L_EL = 0.3


def _random_elements(rng, ne=3):
    """Straight elements perturbed by 10 % (stretch, bend, twist of the slopes)."""
    base = np.zeros((ne, 4, 3))
    base[:, 0, 0] = np.arange(ne) * L_EL
    base[:, 2, 0] = (np.arange(ne) + 1) * L_EL
    base[:, 1, 0] = base[:, 3, 0] = 1.0
    return base + 0.1 * rng.normal(size=base.shape), rng.normal(size=base.shape)


def _rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_shape_functions_reproduce_cubic_curve():
    rng = np.random.default_rng(11)
    l = 0.7
    coef = rng.normal(size=(4, 3))                     # r(x) = sum c_k x^k
    x = rng.uniform(size=7) * l
    powers = lambda x, d: np.array([[0.0 if k < d else np.prod(range(k - d + 1, k + 1)) * v**(k - d)  # noqa: E731
                                     for k in range(4)] for v in np.atleast_1d(x)])
    e = np.array([powers(0.0, 0)[0] @ coef, powers(0.0, 1)[0] @ coef,
                  powers(l, 0)[0] @ coef, powers(l, 1)[0] @ coef])
    n = shape_functions(x / l, l)
    for d in range(4):
        np.testing.assert_allclose(n[d] @ e, powers(x, d) @ coef, rtol=0, atol=1e-10)


def test_mass_matrix_matches_closed_form_and_convective_matrix_identity():
    l, rho_a = 0.25, 2.2e-5
    mass, g1, _, _ = element_matrices(l, rho_a)
    ref = np.array([[13 / 35, 11 * l / 210, 9 / 70, -13 * l / 420],
                    [11 * l / 210, l**2 / 105, 13 * l / 420, -l**2 / 140],
                    [9 / 70, 13 * l / 420, 13 / 35, -11 * l / 210],
                    [-13 * l / 420, -l**2 / 140, -11 * l / 210, l**2 / 105]]) * rho_a * l
    np.testing.assert_allclose(mass, np.kron(ref, np.eye(3)), rtol=1e-13, atol=0)
    # integration by parts: G1 + G1^T = rhoA [S^T S] from x = 0 to x = l
    n = shape_functions(np.array([0.0, 1.0]), l)[0]
    bnd = rho_a * np.kron(np.outer(n[1], n[1]) - np.outer(n[0], n[0]), np.eye(3))
    np.testing.assert_allclose(g1 + g1.T, bnd, rtol=0, atol=1e-13 * rho_a)


@pytest.mark.parametrize("speed", [0.0, 3.7])
def test_tangents_match_complex_step(speed):
    rng = np.random.default_rng(5)
    e, ed = _random_elements(rng)
    b = make_basis(L_EL)
    res = internal_forces(e, ed, b, speed=speed, jacobians=True, **KW)
    for j in range(12):
        d = np.zeros((3, 12), complex)
        d[:, j] = 1e-30j
        d = d.reshape(3, 4, 3)
        col_q = internal_forces(e + d, ed, b, speed=speed, **KW).force.imag / 1e-30
        col_v = internal_forces(e, ed + d, b, speed=speed, **KW).force.imag / 1e-30
        np.testing.assert_allclose(res.stiffness[:, :, j], col_q, rtol=1e-11, atol=1e-12 * abs(col_q).max())
        np.testing.assert_allclose(res.damping[:, :, j], col_v, rtol=1e-11, atol=1e-12 * abs(col_v).max())


def test_elastic_force_is_minus_energy_gradient_with_symmetric_tangent():
    rng = np.random.default_rng(7)
    e, _ = _random_elements(rng, ne=1)
    b = make_basis(L_EL)
    kw = dict(KW, d_axial=0.0, d_bending=0.0)
    zero = np.zeros_like(e)
    res = internal_forces(e, zero, b, jacobians=True, **kw)
    step = 1e-6
    grad = np.zeros(12)
    for j in range(12):
        d = np.zeros(12)
        d[j] = step
        d = d.reshape(1, 4, 3)
        grad[j] = (internal_forces(e + d, zero, b, **kw).strain_energy
                   - internal_forces(e - d, zero, b, **kw).strain_energy) / (2 * step)
    np.testing.assert_allclose(res.force[0], -grad, rtol=0, atol=1e-7 * abs(grad).max())
    np.testing.assert_allclose(res.stiffness[0], res.stiffness[0].T, rtol=0, atol=1e-11 * abs(res.stiffness).max())


def test_damping_power_equals_dissipation_and_rigid_motion_is_free():
    rng = np.random.default_rng(8)
    e, ed = _random_elements(rng)
    b = make_basis(L_EL)
    visc = internal_forces(e, ed, b, **dict(KW, ea=0.0, ei=0.0))
    assert visc.dissipation > 0
    np.testing.assert_allclose(np.sum(visc.force * ed.reshape(3, 12)), -visc.dissipation, rtol=1e-12)
    # a rotated and translated element: same energy, rotated force, no viscous force for rigid motion
    rot = _rotation(rng)
    moved = e @ rot.T
    moved[:, [0, 2]] += rng.normal(size=3)
    r0 = internal_forces(e, 0 * ed, b, **KW)
    r1 = internal_forces(moved, 0 * ed, b, **KW)
    np.testing.assert_allclose(r1.strain_energy, r0.strain_energy, rtol=1e-12)
    np.testing.assert_allclose(r1.force.reshape(3, 4, 3), r0.force.reshape(3, 4, 3) @ rot.T, rtol=0,
                               atol=1e-12 * abs(r0.force).max())
    # a curved planar element rotating rigidly (any axis normal to the tangent plane of the
    # motion, here: in-plane rotation plus translation) has no viscous force: the bending rate
    # is objective with respect to the rotation of the tangent
    planar = e.copy()
    planar[..., 2] = 0.0
    rigid = np.cross([0.0, 0.0, 1.7], planar)     # r_dot = w x r, r'_dot = w x r'
    rigid[:, [0, 2]] += [0.3, -0.2, 0.0]
    visc_rigid = internal_forces(planar, rigid, b, **dict(KW, ea=0.0, ei=0.0))
    assert abs(visc_rigid.force).max() < 1e-12 and visc_rigid.dissipation < 1e-24
    stretch = 0.1 * planar                         # a stretching rate is damped
    assert internal_forces(planar, stretch, b, **dict(KW, ea=0.0, ei=0.0)).dissipation > 1e-3


def test_uniform_stretch_and_circular_arc_closed_forms():
    b = make_basis(L_EL)
    lam, ea = 1.03, 80.0
    e = np.array([[[0, 0, 0], [lam, 0, 0], [lam * L_EL, 0, 0], [lam, 0, 0]]], float)
    z = np.zeros_like(e)
    ten = axial_force_at(e, z, np.array([0.2, 0.7]), L_EL, ea=ea, d_axial=0.0)
    np.testing.assert_allclose(ten, ea * 0.5 * (lam**2 - 1) * lam, rtol=1e-12)
    # straight and unstretched: no force at all
    e1 = e.copy()
    e1[0, :, 0] /= lam
    assert abs(internal_forces(e1, z, b, ea=ea, ei=1.0, d_axial=0, d_bending=0).force).max() < 1e-14
    # circular arc of radius R, unit-speed parametrisation: bending energy EI L / (2 R^2)
    radius, ei = 0.5, 2.0
    phi = np.array([0.0, L_EL / radius])
    pos = radius * np.stack([np.sin(phi), 1 - np.cos(phi), 0 * phi], 1)
    tan = np.stack([np.cos(phi), np.sin(phi), 0 * phi], 1)
    arc = np.array([[pos[0], tan[0], pos[1], tan[1]]])
    u = internal_forces(arc, z, make_basis(L_EL, 9), ea=0.0, ei=ei, d_axial=0, d_bending=0).strain_energy
    # the cubic Hermite arc is accurate to O((l/R)^4)
    assert u == pytest.approx(ei * L_EL / (2 * radius**2), rel=2e-3)


@pytest.mark.parametrize("speed,jac", [(0.0, True), (2.3, True), (2.3, False)])
def test_compiled_kernel_matches_numpy_twin(speed, jac):
    from simulator._element import internal_forces as compiled
    rng = np.random.default_rng(9)
    e, ed = _random_elements(rng, ne=7)
    b = make_basis(L_EL)
    got = compiled(e, ed, b, speed=speed, jacobians=jac, **KW)
    ref = internal_forces(e, ed, b, speed=speed, jacobians=jac, **KW)
    np.testing.assert_allclose(got.force, ref.force, rtol=0, atol=1e-13 * abs(ref.force).max())
    assert got.strain_energy == pytest.approx(ref.strain_energy, rel=1e-13)
    assert got.dissipation == pytest.approx(ref.dissipation, rel=1e-13)
    if jac:
        np.testing.assert_allclose(got.stiffness, ref.stiffness, rtol=0, atol=1e-13 * abs(ref.stiffness).max())
        np.testing.assert_allclose(got.damping, ref.damping, rtol=0, atol=1e-13 * abs(ref.damping).max())
    else:
        assert got.stiffness is None and got.damping is None


@pytest.mark.parametrize("d_axial, d_bending, speed", [
    (0.0, 0.0, 0.0), (0.0, 0.0, 2.3), (0.3, 0.0, 0.0), (0.3, 0.0, 2.3), (0.0, 0.2, 2.3)])
def test_force_kernel_without_damping_terms_matches_the_general_kernel(d_axial, d_bending, speed):
    """The force-only kernel skips the rates the damping does not use; the tangent
    kernel (which always forms them) and the NumPy twin give the same forces."""
    from simulator._element import internal_forces as compiled
    rng = np.random.default_rng(10)
    e, ed = _random_elements(rng, ne=5)
    b = make_basis(L_EL)
    kw = dict(KW, d_axial=d_axial, d_bending=d_bending, speed=speed)
    branch = compiled(e, ed, b, **kw)
    general = compiled(e, ed, b, jacobians=True, **kw)
    twin = internal_forces(e, ed, b, **kw)
    for ref in (general, twin):
        np.testing.assert_allclose(branch.force, ref.force, rtol=0, atol=1e-12 * abs(ref.force).max())
        assert branch.strain_energy == pytest.approx(ref.strain_energy, rel=1e-12)
        assert branch.dissipation == pytest.approx(ref.dissipation, rel=1e-12, abs=0.0)
    assert (branch.dissipation == 0.0) == (d_axial == d_bending == 0.0)
