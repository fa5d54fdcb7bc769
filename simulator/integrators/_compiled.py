"""Compiled (numba) step kernels of the integrators, driving the fused model core.

Used when the system offers a :class:`~simulator._core_kernels.CompiledCore`
(``system.compiled_core()`` not None: exact elimination, no Python force
component); the integrator classes keep their Python paths for every other
system, and the tests hold both paths to each other. Each kernel is the loop of
the corresponding Python method, written without per-iteration allocation:

- :func:`galpha_newton`, :func:`gauss_newton`: the simplified-Newton iterations
  of ``generalized-alpha`` and ``gauss-legendre`` (residual, banded
  back-substitution, the :func:`~simulator._core_kernels.newton_verdict` test);
- :func:`rk4_step`: one classical RK4 step plus the end acceleration;
- :func:`rk4_advance`, :func:`dop853_advance`: the driver's loop
  (:func:`simulator.simulate`) for these two methods, many steps in one call:
  the same steps as above, the finiteness check of every accepted state and
  the dense output at the output instants inside each step, up to the end, a
  failure or a chunk of steps (``ADVANCE_*`` codes);
- :func:`dop853_attempts`, :func:`dop853_dense`: scipy's ``DOP853`` step
  (``RungeKutta._step_impl`` with ``rk_step`` and the 5th/3rd-order error
  norm) and its 7th-order continuous extension, with the same coefficients
  (``scipy.integrate._ivp.dop853_coefficients``), safety factor 0.9, factor
  limits 0.2..10 and minimum step ``10 ulp(t)``.

Like the core functions they call, the kernels are compiled without numba's
reference counting (``_nrt=False``, see :mod:`simulator._core_kernels`): they
allocate nothing (DOP853's error vectors use the rows of the stage array that
the dense output fills later), and every call level would otherwise take and
release a reference to each array of the core tuple — about 1.2 us of the
3 us per evaluation of a compiled DOP853 step on 8 elements, 0.2-0.4 us
without.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy.integrate._ivp import dop853_coefficients as _dop

from .._core_kernels import accelerations, band_matvec, band_solve, newton_verdict, reduced_force

__all__ = ["all_finite", "weighted_rms", "hermite5", "dop853_eval", "galpha_newton",
           "gauss_newton", "rk4_step", "rk4_advance", "dop853_attempts", "dop853_dense",
           "dop853_advance", "DOP853_TABLES", "ADVANCE_RUNNING", "ADVANCE_FINISHED",
           "ADVANCE_DIVERGED", "ADVANCE_TINY_STEP", "ADVANCE_COLLAPSE"]

#: outcomes of the advance loops: chunk of steps done, ``t_bound`` reached, non-finite
#: accepted state, step below scipy's ``10 ulp(t)``, step below ``min_step_s``
ADVANCE_RUNNING, ADVANCE_FINISHED, ADVANCE_DIVERGED, ADVANCE_TINY_STEP, ADVANCE_COLLAPSE = \
    0, 1, 2, 3, 4

#: (A, B, C, E3, E5, D) of scipy's DOP853 (A and C extended by the 3 dense-output stages);
#: compiled in as constants
DOP853_TABLES = tuple(np.ascontiguousarray(a, dtype=float) for a in (
    _dop.A, _dop.B, _dop.C, _dop.E3, _dop.E5, _dop.D))
_TA, _TB, _TC, _TE3, _TE5, _TD = DOP853_TABLES
_DOP_STAGES = _dop.N_STAGES


@numba.njit(cache=True, _nrt=False)
def all_finite(q, v):  # pragma: no cover - jitted
    """True when every entry of `q` and `v` is finite (``np.isfinite(...).all()`` of both)."""
    for i in range(q.size):
        if not math.isfinite(q[i]):
            return False
    for i in range(v.size):
        if not math.isfinite(v[i]):
            return False
    return True


@numba.njit(cache=True, _nrt=False)
def weighted_rms(c, x, y, q0, q1, atol, rtol):  # pragma: no cover - jitted
    """``sqrt(mean((c (x - y) / (atol + rtol max(|q0|, |q1|)))^2))``; 0 for empty input.

    The error norm of the adaptive implicit method (NumPy form in
    :meth:`simulator.integrators.GeneralizedAlpha._norm`'s docstring).
    """
    n = x.size
    if n == 0:
        return 0.0
    s = 0.0
    for i in range(n):
        e = c * (x[i] - y[i]) / (atol + rtol * max(abs(q0[i]), abs(q1[i])))
        s += e * e
    return math.sqrt(s / n)


@numba.njit(cache=True, _nrt=False)
def hermite5(q0, v0, a0, q1, v1, a1, h, s, q, v):  # pragma: no cover - jitted
    """Quintic Hermite ``q`` and its derivative ``v`` at fraction `s` of a step `h` [s]
    through ``(q, v, a)`` at both ends (NumPy twin:
    :func:`simulator.integrators._base.hermite5_numpy`)."""
    s2, s3 = s * s, s * s * s
    s4, s5 = s3 * s, s3 * s2
    w0, w1 = 1 - 10 * s3 + 15 * s4 - 6 * s5, h * (s - 6 * s3 + 8 * s4 - 3 * s5)
    w2 = h * h * (0.5 * s2 - 1.5 * s3 + 1.5 * s4 - 0.5 * s5)
    w3, w4 = 10 * s3 - 15 * s4 + 6 * s5, h * (-4 * s3 + 7 * s4 - 3 * s5)
    w5 = h * h * (0.5 * s3 - s4 + 0.5 * s5)
    d0, d1 = (-30 * s2 + 60 * s3 - 30 * s4) / h, 1 - 18 * s2 + 32 * s3 - 15 * s4
    d2 = h * (s - 4.5 * s2 + 6 * s3 - 2.5 * s4)
    d3, d4 = (30 * s2 - 60 * s3 + 30 * s4) / h, -12 * s2 + 28 * s3 - 15 * s4
    d5 = h * (1.5 * s2 - 4 * s3 + 2.5 * s4)
    for i in range(q.size):
        q[i] = w0 * q0[i] + w1 * v0[i] + w2 * a0[i] + w3 * q1[i] + w4 * v1[i] + w5 * a1[i]
        v[i] = d0 * q0[i] + d1 * v0[i] + d2 * a0[i] + d3 * q1[i] + d4 * v1[i] + d5 * a1[i]


@numba.njit(cache=True, _nrt=False)
def galpha_newton(c, t1, q1, v1, x, w, bp, gp, lu, kl, ku, piv, mon, tol, max_iter, reuse,
                  r, mx):  # pragma: no cover - jitted
    """Iterate ``M x - Q(t1, q1, v1) = 0`` for the acceleration ``x`` (updates q1, v1, x).

    ``q1 += bp dx``, ``v1 += gp dx`` per iteration; `w` weights the increment
    for the convergence norm. Returns ``(verdict, iterations)``: 1 converged,
    -1 diverged, 0 not converged in `max_iter`.
    """
    n = x.size
    for k in range(max_iter):
        reduced_force(c, t1, q1, v1, r)
        band_matvec(c.mband, x, mx)
        for i in range(n):
            r[i] -= mx[i]
        band_solve(lu, kl, ku, piv, r)
        s = 0.0
        for i in range(n):
            d = r[i]
            x[i] += d
            q1[i] += bp * d
            v1[i] += gp * d
            d *= w[i]
            s += d * d
        verdict = newton_verdict(mon, k, math.sqrt(s), tol, max_iter, reuse)
        if verdict != 0:
            return verdict, k + 1
    return 0, max_iter


@numba.njit(cache=True, _nrt=False)
def gauss_newton(c, t, h, q, v, K, w, a2, ac, cc, lu, kl, ku, piv, mon, tol, max_iter, reuse,
                 qs, vs, fs, ks, mk, rhs):  # pragma: no cover - jitted
    """Stage accelerations ``K (n, 2)`` of two-stage Gauss--Legendre (updated in place).

    ``a2 = A^2``, ``ac = A``, ``cc = c``: the tableau; residual of stage ``i``:
    ``Q(t + c_i h, q + c_i h v + h^2 (A^2 K)_i, v + h (A K)_i) - M K_i``,
    stage-interleaved (row ``2 j + i``) as the band factor `lu`. Returns
    ``(verdict, iterations)`` as :func:`galpha_newton`.
    """
    n = q.size
    hh = h * h
    for k in range(max_iter):
        for st in range(2):
            for i in range(n):
                qs[i] = q[i] + cc[st] * h * v[i] + hh * (a2[st, 0] * K[i, 0] + a2[st, 1] * K[i, 1])
                vs[i] = v[i] + h * (ac[st, 0] * K[i, 0] + ac[st, 1] * K[i, 1])
                ks[i] = K[i, st]
            reduced_force(c, t + cc[st] * h, qs, vs, fs)
            band_matvec(c.mband, ks, mk)
            for i in range(n):
                rhs[2 * i + st] = fs[i] - mk[i]
        band_solve(lu, kl, ku, piv, rhs)
        s = 0.0
        for i in range(n):
            d0, d1 = rhs[2 * i], rhs[2 * i + 1]
            K[i, 0] += d0
            K[i, 1] += d1
            e0 = (a2[0, 0] * d0 + a2[0, 1] * d1) * w[i]
            e1 = (a2[1, 0] * d0 + a2[1, 1] * d1) * w[i]
            s += e0 * e0 + e1 * e1
        verdict = newton_verdict(mon, k, math.sqrt(s), tol, max_iter, reuse)
        if verdict != 0:
            return verdict, k + 1
    return 0, max_iter


@numba.njit(cache=True, _nrt=False)
def rk4_step(c, t, h, q, v, a, q1, v1, a1, work):  # pragma: no cover - jitted
    """One classical RK4 step from ``(q, v)`` with ``a = qdd(t)``; returns evaluations.

    Writes ``q1, v1`` and, when they are finite, ``a1 = qdd(t + h)`` (the next
    step's first stage). `work` is ``(6, n)``.
    """
    n = q.size
    hh = 0.5 * h
    q2, v2, a2, q3, v3, a3 = work[0], work[1], work[2], work[3], work[4], work[5]
    for i in range(n):
        q2[i] = q[i] + hh * v[i]
        v2[i] = v[i] + hh * a[i]
    accelerations(c, t + hh, q2, v2, a2)
    for i in range(n):
        q3[i] = q[i] + hh * v2[i]
        v3[i] = v[i] + hh * a2[i]
    accelerations(c, t + hh, q3, v3, a3)
    for i in range(n):      # stage 4 state into q1, v1; its acceleration into a1
        q1[i] = q[i] + h * v3[i]
        v1[i] = v[i] + h * a3[i]
    accelerations(c, t + h, q1, v1, a1)
    h6 = h / 6.0
    finite = True
    for i in range(n):
        qn = q[i] + h6 * (v[i] + 2.0 * v2[i] + 2.0 * v3[i] + v1[i])
        vn = v[i] + h6 * (a[i] + 2.0 * a2[i] + 2.0 * a3[i] + a1[i])
        q1[i], v1[i] = qn, vn
        finite = finite and math.isfinite(qn) and math.isfinite(vn)
    if not finite:
        return 3
    accelerations(c, t + h, q1, v1, a1)
    return 4


@numba.njit(cache=True, _nrt=False)
def _ydot(c, t, y, out):  # pragma: no cover - jitted
    """``y' = (v, qdd(t, q, v))`` for ``y = (q, v)``."""
    n = y.size // 2
    for i in range(n):
        out[i] = y[n + i]
    accelerations(c, t, y[:n], y[n:], out[n:])


@numba.njit(cache=True, _nrt=False)
def _ulp(t):  # pragma: no cover - jitted
    """``nextafter(t, +inf) - t`` for ``t >= 0``."""
    if t == 0.0:
        return 5e-324
    m, e = math.frexp(t)
    return math.ldexp(1.0, e - 53)


@numba.njit(cache=True, _nrt=False)
def _stage(c, t, h, y, A, C, K, s, dy):  # pragma: no cover - jitted
    """``K[s] = f(t + C[s] h, y + h sum_l A[s, l] K[l])`` (scipy's stage update)."""
    _combine(A[s], K, s, dy)
    for j in range(y.size):
        dy[j] = y[j] + dy[j] * h
    _ydot(c, t + C[s] * h, dy, K[s])


@numba.njit(cache=True, _nrt=False)
def _combine(w, K, s, out):  # pragma: no cover - jitted
    """``out = sum_{l < s} w[l] K[l]``, summed in ``l`` order for every entry (rows of
    `K` are contiguous: the inner loop runs along them); zero weights are skipped
    (a quarter of DOP853's stage and a third of its solution and error weights)."""
    for j in range(out.size):
        out[j] = 0.0
    for l in range(s):
        wl = w[l]
        if wl == 0.0:
            continue
        row = K[l]
        for j in range(out.size):
            out[j] += row[j] * wl


@numba.njit(cache=True, _nrt=False)
def _rk_stages(c, t, y, f, h, A, B, C, K, y_new, dy):  # pragma: no cover - jitted
    """scipy's ``rk_step`` for the first 12 stages; ``K[12] = f(t + h, y_new)``."""
    ns = B.size
    m = y.size
    for j in range(m):
        K[0, j] = f[j]
    for s in range(1, ns):
        _stage(c, t, h, y, A, C, K, s, dy)
    _combine(B, K, ns, y_new)
    for j in range(m):
        y_new[j] = y[j] + h * y_new[j]
    _ydot(c, t + h, y_new, K[ns])


@numba.njit(cache=True, _nrt=False)
def dop853_attempts(c, t, y, f, h_abs, t_bound, max_step, rtol, atol, K, y_new,
                    dy):  # pragma: no cover - jitted
    """One accepted DOP853 step as scipy takes it (rejected attempts inside).

    Returns ``(ok, t_new, h, h_abs_next, attempts)``; ``ok`` is False when the
    step falls below scipy's minimum ``10 ulp(t)``. On success ``y_new`` is the
    new state and ``K[12]`` its derivative.
    """
    A, B, C, E3, E5 = _TA, _TB, _TC, _TE3, _TE5
    ns = B.size
    m = y.size
    min_step = 10.0 * _ulp(t)
    if h_abs > max_step:
        h_abs = max_step
    elif h_abs < min_step:
        h_abs = min_step
    rejected = False
    attempts = 0
    exponent = -1.0 / 8.0
    err5, err3 = K[13], K[14]       # scratch: the dense-output stages are computed later
    while True:
        if h_abs < min_step:
            return False, t, 0.0, h_abs, attempts
        t_new = t + h_abs
        if t_new - t_bound > 0.0:
            t_new = t_bound
        h = t_new - t
        h_abs = abs(h)
        _rk_stages(c, t, y, f, h, A, B, C, K, y_new, dy)
        attempts += 1
        _combine(E5, K, ns + 1, err5)
        _combine(E3, K, ns + 1, err3)
        e5 = 0.0
        e3 = 0.0
        for j in range(m):
            sc = atol + max(abs(y[j]), abs(y_new[j])) * rtol
            e5 += (err5[j] / sc) ** 2
            e3 += (err3[j] / sc) ** 2
        if e5 == 0.0 and e3 == 0.0:
            err = 0.0
        else:
            err = h_abs * e5 / math.sqrt((e5 + 0.01 * e3) * m)
        if err < 1.0:
            factor = 10.0 if err == 0.0 else min(10.0, 0.9 * err ** exponent)
            if rejected:
                factor = min(1.0, factor)
            return True, t_new, h, h_abs * factor, attempts
        h_abs *= max(0.2, 0.9 * err ** exponent)
        rejected = True


@numba.njit(cache=True, _nrt=False)
def dop853_dense(c, t_old, h, y_old, y, f_old, f, K, F, dy):  # pragma: no cover - jitted
    """scipy's ``DOP853._dense_output_impl``: 3 extra stages into ``K[13:16]``, then ``F (7, m)``."""
    A, C, D = _TA, _TC, _TD
    m = y.size
    for s in range(13, 16):
        _stage(c, t_old, h, y_old, A, C, K, s, dy)
    for j in range(m):
        delta = y[j] - y_old[j]
        F[0, j] = delta
        F[1, j] = h * f_old[j] - delta
        F[2, j] = 2.0 * delta - h * (f[j] + f_old[j])
    for r in range(D.shape[0]):
        _combine(D[r], K, 16, F[3 + r])
        for j in range(m):
            F[3 + r, j] *= h


@numba.njit(cache=True, _nrt=False)
def dop853_eval(F, y_old, x, out):  # pragma: no cover - jitted
    """scipy's ``Dop853DenseOutput`` at the step fraction `x`: Horner in ``x`` and ``1 - x``."""
    for j in range(out.size):
        y = 0.0
        for i in range(F.shape[0]):
            y += F[F.shape[0] - 1 - i, j]
            y *= x if i % 2 == 0 else 1.0 - x
        out[j] = y + y_old[j]


@numba.njit(cache=True, _nrt=False)
def _copy(src, dst):  # pragma: no cover - jitted
    """``dst[:] = src`` for 1-D arrays (an explicit loop compiles faster than slice assignment)."""
    for i in range(src.size):
        dst[i] = src[i]


@numba.njit(cache=True, _nrt=False)
def _hermite_outputs(s0, s1, t_old, t, t_out, k, q_out, v_out):  # pragma: no cover - jitted
    """Rows ``k...`` of ``q_out, v_out`` at the instants ``t_out[k] <= t`` of a step from
    ``s0 = (q, v, a)(t_old)`` to ``s1`` (:meth:`Integrator.dense`: the end states
    themselves at the ends, else :func:`hermite5`); returns the next ``k``."""
    while k < t_out.size and t_out[k] <= t:
        tk = t_out[k]
        if tk == t:
            _copy(s1[0], q_out[k])
            _copy(s1[1], v_out[k])
        elif tk == t_old:
            _copy(s0[0], q_out[k])
            _copy(s0[1], v_out[k])
        else:
            hermite5(s0[0], s0[1], s0[2], s1[0], s1[1], s1[2], t - t_old,
                     (tk - t_old) / (t - t_old), q_out[k], v_out[k])
        k += 1
    return k


@numba.njit(cache=True, _nrt=False)
def rk4_advance(c, t0, h, n_steps, t_bound, t, st, t_out, k, q_out, v_out, max_steps,
                work):  # pragma: no cover - jitted
    """Up to `max_steps` steps of :meth:`simulator.integrators.RK4._step_impl` with the
    driver's checks and output sampling.

    ``st (2, 3, n)``: ``(q, v, a)`` at `t` and at the start of the last step (both
    updated); `n_steps` steps were taken before (the grid is ``t0 + k h``). Writes
    rows ``k...`` of ``q_out, v_out`` at the instants of `t_out` the steps pass.
    Returns ``(code, t, t_old, k, steps, evals)`` with an ``ADVANCE_*`` code.
    """
    cur = 0
    t_old = t
    steps = 0
    evals = 0
    code = ADVANCE_RUNNING
    while steps < max_steps:
        t_next = t0 + (n_steps + steps + 1) * h
        if t_next > t_bound - 1e-9 * h:
            t_next = t_bound
        s0, s1 = st[cur], st[1 - cur]
        evals += rk4_step(c, t, t_next - t, s0[0], s0[1], s0[2], s1[0], s1[1], s1[2], work)
        cur = 1 - cur
        t_old, t = t, t_next
        steps += 1
        if not all_finite(s1[0], s1[1]):
            code = ADVANCE_DIVERGED
            break
        k = _hermite_outputs(s0, s1, t_old, t, t_out, k, q_out, v_out)
        if t >= t_bound:
            code = ADVANCE_FINISHED
            break
    if cur == 1:                # the current state back into st[0]
        for r in range(3):
            for i in range(st.shape[2]):
                st[0, r, i], st[1, r, i] = st[1, r, i], st[0, r, i]
    return code, t, t_old, k, steps, evals


@numba.njit(cache=True, _nrt=False)
def _dop853_outputs(c, t_old, h, t, ys, K, F, work, t_out, k, q_out,
                    v_out):  # pragma: no cover - jitted
    """Rows ``k...`` at the instants ``t_out[k] <= t`` of the last DOP853 step (the end
    states at the ends, else the continuous extension, built once: 3 evaluations).
    Returns ``(next k, evaluations)``."""
    y, f, y_old, f_old = ys[0], ys[1], ys[2], ys[3]
    n = y.size // 2
    evals = 0
    while k < t_out.size and t_out[k] <= t:
        tk = t_out[k]
        if tk == t:
            src = y
        elif tk == t_old:
            src = y_old
        else:
            if evals == 0:
                dop853_dense(c, t_old, h, y_old, y, f_old, f, K, F, work[1])
                evals = 3
            src = work[2]
            dop853_eval(F, y_old, (tk - t_old) / h, src)
        for i in range(n):
            q_out[k, i] = src[i]
            v_out[k, i] = src[n + i]
        k += 1
    return k, evals


@numba.njit(cache=True, _nrt=False)
def dop853_advance(c, t, t_old, h_prev, h_abs, t_bound, max_step, rtol, atol, min_step, ys,
                   K, F, work, t_out, k, q_out, v_out, max_steps):  # pragma: no cover - jitted
    """Up to `max_steps` accepted steps of the compiled ``dop853`` path
    (:func:`dop853_attempts`) with the driver's checks and output sampling.

    ``ys (4, m)``: ``y, f`` at `t` and at the start of the last step ``t_old`` (of
    length `h_prev`), updated; ``work (3, m)``. Writes rows ``k...`` of ``q_out,
    v_out``. Returns ``(code, t, t_old, h_prev, h_abs, k, steps, evals, rejected,
    info)``: an ``ADVANCE_*`` code, the state of the step controller, the counts,
    and for a failure the step it concerns [s].
    """
    y, f, y_old, f_old = ys[0], ys[1], ys[2], ys[3]
    y_new = work[0]
    n = y.size // 2
    steps, evals, rejected = 0, 0, 0
    code, info = ADVANCE_RUNNING, 0.0
    while steps < max_steps:
        ok, t_new, h, h_next, attempts = dop853_attempts(c, t, y, f, h_abs, t_bound, max_step,
                                                         rtol, atol, K, y_new, work[1])
        evals += 12 * attempts
        rejected += max(attempts - 1, 0)
        if not ok:
            code, info = ADVANCE_TINY_STEP, h_next
            break
        if abs(t_new - t) < min_step and t_new < t_bound:
            code, info = ADVANCE_COLLAPSE, abs(t_new - t)
            break
        _copy(y, y_old)
        _copy(f, f_old)
        _copy(y_new, y)
        _copy(K[12], f)
        t_old, t, h_prev, h_abs = t, t_new, h, h_next
        steps += 1
        if not all_finite(y[:n], y[n:]):
            code = ADVANCE_DIVERGED
            break
        k, dense = _dop853_outputs(c, t_old, h_prev, t, ys, K, F, work, t_out, k, q_out, v_out)
        evals += dense
        if t >= t_bound:
            code = ADVANCE_FINISHED
            break
    return code, t, t_old, h_prev, h_abs, k, steps, evals, rejected, info
