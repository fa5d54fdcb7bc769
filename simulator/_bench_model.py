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
hit all alike. Output: ``DIR/model.csv`` (one row per mesh and quantity:
median and min microseconds per call) and ``DIR/model_summary.json``
(medians and the NumPy / numba ratios).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import pandas as pd

from filwind._io import write_json, write_table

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
        "fixed": [{"node": n_elements + 1}],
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


def _block(fn, calls: int) -> float:
    start = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - start) / calls * 1e6


def run(args: argparse.Namespace) -> int:
    from ._element import internal_forces, internal_forces_numpy

    rows = []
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
    df = pd.DataFrame(rows)
    out = Path(args.out)
    write_table(df, out / "model", fmt="csv")
    summary = {}
    for ne, grp in df.groupby("n_elements"):
        med = {f"{r.quantity}/{r.implementation}": r.median_us for r in grp.itertuples()}
        med["ratio_numpy_over_numba_force"] = med["kernel_force/numpy"] / med["kernel_force/numba"]
        med["ratio_numpy_over_numba_tangent"] = med["kernel_tangent/numpy"] / med["kernel_tangent/numba"]
        summary[str(ne)] = med
    write_json({"median_us_per_call": summary, "repeats": args.repeats, "calls": args.calls}, out / "model_summary.json")
    print(df.pivot_table(index="n_elements", columns=["quantity", "implementation"], values="median_us")
          .round(1).to_string())
    return 0
