"""``filwind bench model``: cost of the filament model's evaluations against mesh size.

For a pre-stretched polyester filament span moving at 53 m/s (rhoA = 2.2e-5
kg/m, EA = 44 N, EI = 5.6e-8 N m^2, T ~ 0.3 N, Node 1 prescribed harmonically
in X and Z as in the paper, the far end pinned) and each mesh size in
``--elements``, the wall time of:

- ``kernel_force``, ``kernel_tangent``: the element kernel alone, compiled
  (numba) and its NumPy twin, side by side in the same process;
- ``force``, ``jacobians``, ``accelerations``: the assembled model
  (``MechanicalSystem`` calls an integrator makes), compiled kernel.

Each figure is the median over ``--repeats`` blocks of ``--calls`` calls,
the blocks of the variants interleaved so slow drifts of a shared machine
hit all alike.

Then the compiled core as the compiled integrators call it, from a numba loop
(no Python call in the figure; one loop per call): ``accelerations``,
``reduced_force`` and the mass solve (``mass_solve`` after copying the
right-hand side back in) per call, on the
span at each mesh and on the work-precision cases of ``--core-cases`` with
``--core-elements`` elements (the pendulum and the damped catenary of issue #2).

Then the whole 14.2 ms of the span with 40 elements (``--run-elements``) is
simulated once with adaptive generalised-alpha at rtol 1e-5 (atol 1e-8) and
once at rtol 1e-3 (atol 1e-6), and compared with a fixed-step 0.625 us
reference run (max node distance at t_end).

Output: ``DIR/model.csv`` (one row per mesh and quantity: median and min
microseconds per call), ``DIR/core.csv`` (one row per case, mesh and core
call), ``DIR/runs.csv`` and ``DIR/model_summary.json`` (medians, NumPy / numba
ratios as the median of per-block ratios of adjacent blocks, core figures, runs).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numba
import numpy as np
import pandas as pd

from filwind._io import write_json, write_table

from ._core_kernels import accelerations, mass_solve, reduced_force

__all__ = ["configure", "run", "span_model"]


def span_model(n_elements: int):
    """The benchmark span as an assembled :class:`FilamentModel` (see module docstring)."""
    from ._scene import build_model, parse_scene

    raw = {
        "scene": {"name": "bench-span", "t_end_s": 0.0142, "output_dt_s": 2.5e-4},
        "filament": {"start_m": [0.0, 0.0, 0.0], "end_m": [0.0, -0.3, 0.0], "length_m": 0.29797,
                     "n_elements": n_elements, "linear_density_kg_m": 2.2e-5,
                     "axial_stiffness_N": 44.0, "bending_stiffness_N_m2": 5.6e-8,
                     "axial_damping_N_s": 1e-3, "bending_damping_N_m2_s": 1e-10, "radius_m": 7.1e-5},
        "transport": {"speed_m_s": 53.0},
        "gravity": {"acceleration_m_s2": [0.0, -9.81, 0.0]},
        "fixed": [{"node": 1, "coordinates": ["y"]}, {"node": n_elements + 1}],
        "prescribed": [{"node": 1, "coordinates": ["x", "z"], "amplitude_m": [0.045, 0.002],
                        "frequency_hz": [35.0, 70.0]}],
    }
    return build_model(parse_scene(raw))


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--elements", type=int, nargs="+", default=[10, 23, 40, 60, 120],
                        help="mesh sizes")
    parser.add_argument("--repeats", type=int, default=7, help="timed blocks per figure")
    parser.add_argument("--calls", type=int, default=50, help="calls per block")
    parser.add_argument("--run-elements", type=int, default=40, help="mesh of the 14.2 ms runs (0: skip)")
    parser.add_argument("--core-cases", nargs="*", default=["pendulum", "catenary"],
                        help="work-precision cases whose compiled core is timed from numba")
    parser.add_argument("--core-elements", type=int, default=8, help="mesh of --core-cases")


def _block(fn, calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls * 1e6


def run(args: argparse.Namespace) -> int:
    from ._element import internal_forces, internal_forces_numpy

    rows = []
    ratios: dict[tuple[int, str], float] = {}
    for ne in args.elements:
        model = span_model(ne)
        rng = np.random.default_rng(ne)
        q0, v0 = model.initial_state()
        q = q0 + 1e-4 * rng.standard_normal(q0.shape)
        v = 1e-2 * rng.standard_normal(v0.shape)
        x, xd = model.full_state(1e-3, q, v)
        e = x[model.element_coordinates].reshape(ne, 4, 3)
        ed = xd[model.element_coordinates].reshape(ne, 4, 3)
        kw = dict(ea=model.ea_N, ei=model.ei_N_m2, d_axial=model.axial_damping_N_s,
                  d_bending=model.bending_damping_N_m2_s, speed=53.0)
        b = model._basis
        cases = {
            ("kernel_force", "numba"): lambda: internal_forces(e, ed, b, **kw),
            ("kernel_force", "numpy"): lambda: internal_forces_numpy(e, ed, b, **kw),
            ("kernel_tangent", "numba"): lambda: internal_forces(e, ed, b, jacobians=True, **kw),
            ("kernel_tangent", "numpy"): lambda: internal_forces_numpy(e, ed, b, jacobians=True, **kw),
            ("force", "numba"): lambda: model.force(1e-3, q, v),
            ("jacobians", "numba"): lambda: model.jacobians(1e-3, q, v),
            ("accelerations", "numba"): lambda: model.accelerations(1e-3, q, v),
        }
        for fn in cases.values():   # warm-up (JIT compile, caches)
            fn()
        times = {key: [] for key in cases}
        for _ in range(args.repeats):
            for key, fn in cases.items():
                times[key].append(_block(fn, args.calls))
        for (quantity, impl), ts in times.items():
            rows.append({"n_elements": ne, "n_coordinates": model.n, "quantity": quantity,
                         "implementation": impl, "median_us": statistics.median(ts), "min_us": min(ts)})
        for quantity in ("kernel_force", "kernel_tangent"):
            # per-block ratio of adjacent numpy and numba blocks: robust to load drifts
            pairs = [a / b for a, b in zip(times[quantity, "numpy"], times[quantity, "numba"])]
            ratios[ne, quantity] = statistics.median(pairs)
    df = pd.DataFrame(rows)
    out = Path(args.out)
    write_table(df, out / "model", fmt="csv")
    core = pd.DataFrame(_core_rows(args))
    write_table(core, out / "core", fmt="csv")
    summary = {}
    for ne, grp in df.groupby("n_elements"):
        med = {f"{r.quantity}/{r.implementation}": r.median_us for r in grp.itertuples()}
        med["ratio_numpy_over_numba_force"] = ratios[ne, "kernel_force"]
        med["ratio_numpy_over_numba_tangent"] = ratios[ne, "kernel_tangent"]
        summary[str(ne)] = med
    runs = _runs(args.run_elements) if args.run_elements else []
    if runs:
        write_table(pd.DataFrame(runs), out / "runs", fmt="csv")
    write_json({"median_us_per_call": summary, "core_us_per_call": core.to_dict("records"),
                "repeats": args.repeats, "calls": args.calls, "runs": runs}, out / "model_summary.json")
    print(df.pivot_table(index="n_elements", columns=["quantity", "implementation"], values="median_us")
          .round(1).to_string())
    print(core.pivot_table(index=["case", "n_elements"], columns="quantity", values="median_us")
          .round(3).to_string())
    for r in runs:
        print(r)
    return 0


@numba.njit(cache=True, _nrt=False)   # as the core: no reference counting of its arrays
def _solve_copy(c, t, rhs, v, out):  # pragma: no cover - jitted
    """``out = M_ff^-1 rhs`` (a mass solve with the signature of the other core calls)."""
    for i in range(rhs.size):
        out[i] = rhs[i]
    mass_solve(c, out)


def _core_loop(call):
    """A numba loop of `calls` calls ``call(c, 1e-3, q, v, out)``, one loop per function
    (one loop for several would be compiled into one body, slower than any caller's).

    ``q[0]`` moves by +-1e-13 per call (back after an even count), so no call
    repeats the last one and the compiler cannot hoist it out of the loop.
    """
    @numba.njit
    def loop(c, q, v, out, calls):  # pragma: no cover - jitted
        d = 1e-13
        for _ in range(calls):
            q[0] += d
            d = -d
            call(c, 1e-3, q, v, out)
    return loop


_CORE_CALLS = {"accelerations": accelerations, "reduced_force": reduced_force,
               "mass_solve": _solve_copy}


def _core_models(args: argparse.Namespace) -> list[tuple[str, int, object]]:
    from ._bench_work_precision import CASES
    from ._scene import build_model, parse_scene

    models = [("span", ne, span_model(ne)) for ne in args.elements]
    return models + [(name, args.core_elements, build_model(parse_scene(CASES[name].raw(args.core_elements))))
                     for name in args.core_cases]


def _core_rows(args: argparse.Namespace) -> list[dict]:
    """Median/min us per core call from a numba loop (blocks of 100 x ``--calls``)."""
    rows = []
    calls = 100 * args.calls
    loops = {name: _core_loop(call) for name, call in _CORE_CALLS.items()}
    for case, ne, model in _core_models(args):
        c = model.compiled_core().data
        rng = np.random.default_rng(ne)
        q0, v0 = model.initial_state()
        q = q0 + 1e-4 * rng.standard_normal(q0.shape)
        v = 1e-2 * rng.standard_normal(v0.shape)
        out = np.empty(model.n)
        states = {name: q for name in loops}
        states["mass_solve"] = model.force(1e-3, q, v)   # the right-hand side
        times = {name: [] for name in loops}
        for name, loop in loops.items():
            loop(c, states[name], v, out, 10)             # compile / warm up
        for _ in range(args.repeats):
            for name, loop in loops.items():
                start = time.perf_counter()
                loop(c, states[name], v, out, calls)
                times[name].append((time.perf_counter() - start) / calls * 1e6)
        for name, ts in times.items():
            rows.append({"case": case, "n_elements": ne, "n_coordinates": model.n,
                         "kronecker_mass": bool(c.kdinv.size), "quantity": name,
                         "median_us": statistics.median(ts), "min_us": min(ts)})
    return rows


def _runs(n_elements: int) -> list[dict]:
    from ._driver import simulate
    from .integrators import IntegratorOptions

    model = span_model(n_elements)
    configs = {"adaptive rtol 1e-5": IntegratorOptions(step_s=1e-5, rtol=1e-5, atol=1e-8),
               "adaptive rtol 1e-3": IntegratorOptions(step_s=1e-5, rtol=1e-3, atol=1e-6),
               "reference fixed 0.625 us": IntegratorOptions(step_s=6.25e-7, fixed_step=True)}
    results = {name: simulate(model, t_end_s=0.0142, output_dt_s=2.5e-4, options=opts)
               for name, opts in configs.items()}
    ref = results["reference fixed 0.625 us"]
    x_ref = model.positions(model.full_state(ref.t_s[-1], ref.q[-1], ref.v[-1])[0])
    rows = []
    for name, r in results.items():
        x = model.positions(model.full_state(r.t_s[-1], r.q[-1], r.v[-1])[0])
        rows.append({"run": name, "n_elements": n_elements, "status": r.status, "wall_s": r.wall_s,
                     "steps": r.steps, "rejected_steps": r.rejected_steps,
                     "newton_iterations": r.newton_iterations,
                     "max_node_error_m": float(np.abs(x - x_ref).max()) if r.status == "finished" else None})
    return rows
