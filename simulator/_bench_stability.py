"""``filwind bench stability``: stiff and extreme filament cases, every integrator.

Base case: the paper's filament (``_bench_work_precision.filament_scene``:
rhoA = 2.2e-5 kg/m, E = 2.76 GPa, T = 0.3 N, span 0.2 m, pinned, plucked
10 um), 16 elements, at rest in the lab frame (v = 0, so the energy balance
closes), 5 ms. One parameter changes per row of the matrix:

- ``modulus``: E = 2, 15 GPa and 100 x 15 GPa (axial waves up to 33 km/s);
- ``elements``: 4 and 200;
- ``speed``: v/c = 0.454 (the paper's 53 m/s), 0.99 and 1.2 (supercritical:
  the scene API refuses to integrate and says why);
- ``slack``: T = 0 (no pre-stretch; transverse stiffness from bending only);
- ``damping``: Kelvin-Voigt ``alpha = eta / E`` = 0 (base) and 1e-2 s
  (``d_axial = alpha EA``), the stiff real-axis eigenvalue of realistic
  polyester damping;
- ``big-step``: RK4 at 10x its stability limit, generalised-alpha at 1 ms;
- ``constraints``: fixed ends as Baumgarte-stabilised constraints instead of
  exact elimination (reports the constraint drift);
- ``long``: 1 s (about 300 periods) for the energy drift, 4 elements.

Every case runs ``rk4`` (at 0.9 of ``2.8 / omega_max``, or of the damped
``2.8 / |lambda|_max`` where that is smaller: the Kelvin-Voigt row), ``rk45``,
``dop853`` (rtol 1e-6), ``generalized-alpha`` (adaptive, rtol 1e-6),
``generalized-alpha`` with a fixed step of 1/50 of the fundamental period and
``gauss-legendre`` at 1/20 of it (the big-step row: 1 ms for both),
each with a wall limit (``--max-run-s``), so a run either completes or stops
with the driver's diagnostic; never a silent NaN, never a hang.

Recorded per run: status and message, time reached, energy drift
(``SimulationResult.energy_drift``; empty for a moving span, whose open
energy balance the model does not close), constraint drift
(``max |Phi|`` [m]), steps, wall time, and the largest stable step: for the
fixed-step methods the largest of ``(0.5, 0.8, 0.9, 1, 1.1, 1.25, 1.5, 2, 4)
x 2.8 / omega_max`` (RK4) or ``(1e-5 .. 1e-2) s`` (generalised-alpha) that
completes 400 steps without the energy balance growing by 1 % (searched only
on the base, 2 and 15 GPa and 4-element rows); for the adaptive methods the
mean accepted step. Energy drift of a run that stopped covers the outputs it
reached (empty with fewer than two).

Output: ``DIR/stability.csv`` and ``DIR/stability_summary.json``.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from filwind import UserError
from filwind._io import write_json, write_table

from ._bench_work_precision import AREA, E_POY, _rk4_limits, filament_scene, string_frequency
from ._driver import simulate
from ._scene import build_model, parse_scene
from .integrators import IntegratorOptions

__all__ = ["configure", "run", "stability_cases", "StabilityCase", "run_one"]

COLUMNS = ("case", "parameter", "value", "integrator", "setting", "status", "message",
           "t_reached_s", "energy_drift", "constraint_drift_m", "largest_stable_step_s",
           "steps", "rejected_steps", "wall_s")


@dataclass(frozen=True)
class StabilityCase:
    """One row group of the matrix: a scene dict and what it varies."""

    name: str
    parameter: str
    value: str
    raw: dict
    search_step: bool = False
    rk4_factor: float = 0.9
    ga_step_s: float | None = None


def stability_cases(*, quick: bool = False) -> list[StabilityCase]:
    """The matrix of the module notes (``quick``: base, 15 GPa, v/c 1.2, big step only)."""
    t_end, dt = 5e-3, 2.5e-4

    def scene(**kw):
        kw.setdefault("n_elements", 16)
        return filament_scene(t_end_s=kw.pop("t_end_s", t_end), output_dt_s=kw.pop("dt", dt), **kw)

    cases = [
        StabilityCase("base", "-", "E=2.76GPa, 16 el, v=0", scene(), search_step=True),
        StabilityCase("E=2GPa", "modulus", "2e9 Pa", scene(youngs_modulus_Pa=2e9), True),
        StabilityCase("E=15GPa", "modulus", "1.5e10 Pa", scene(youngs_modulus_Pa=15e9), True),
        StabilityCase("E=1500GPa", "modulus", "1.5e12 Pa", scene(youngs_modulus_Pa=1.5e12)),
        StabilityCase("4el", "elements", "4", scene(n_elements=4), True),
        StabilityCase("200el", "elements", "200", scene(n_elements=200)),
        StabilityCase("v/c=0.454", "speed", "0.454 (53 m/s)", scene(speed_ratio=0.454)),
        StabilityCase("v/c=0.99", "speed", "0.99", scene(speed_ratio=0.99)),
        StabilityCase("v/c=1.2", "speed", "1.2", scene(speed_ratio=1.2)),
        StabilityCase("slack", "tension", "0 N", scene(tension_N=0.0)),
        StabilityCase("damping=1e-2s", "damping", "alpha=1e-2 s",
                      scene(axial_damping_N_s=1e-2 * E_POY * AREA)),
        StabilityCase("big-step", "step", "RK4 10x limit, GA 1 ms", scene(), rk4_factor=10.0,
                      ga_step_s=1e-3),
        StabilityCase("baumgarte", "constraints", "Baumgarte alpha=beta=1e3/s",
                      scene() | {"constraints": {"method": "baumgarte",
                                                 "baumgarte_alpha_1_s": 1e3,
                                                 "baumgarte_beta_1_s": 1e3}}),
        StabilityCase("long-1s", "duration", "1 s, 4 el", scene(n_elements=4, t_end_s=1.0,
                                                                dt=1e-3)),
    ]
    if quick:
        keep = {"base", "E=15GPa", "v/c=1.2", "big-step"}
        cases = [c for c in cases if c.name in keep]
    return cases


def run_one(model, raw: dict, integrator: str, options: IntegratorOptions, *,
            max_wall_s: float):
    """Simulate with energy bookkeeping; ``(None, reason)`` when the scene API's supercritical
    check or the integrator refuses the model."""
    regime = model.transport_regime()
    if regime is not None:
        return None, regime
    try:
        res = simulate(model, t_end_s=raw["scene"]["t_end_s"],
                       output_dt_s=raw["scene"]["output_dt_s"], integrator=integrator,
                       options=options, max_wall_s=max_wall_s)
    except UserError as err:  # the integrator refuses the model (e.g. kept constraints)
        return None, str(err)
    return res, res.message


def _stable(model, integrator: str, opts: IntegratorOptions, h: float, *, max_wall_s: float) -> bool:
    """Completes 400 steps and the energy balance never *grows* by 1 % (numerical
    dissipation, as generalised-alpha's at large ``omega h``, is not instability)."""
    t_end = 400 * h
    res = simulate(model, t_end_s=t_end, output_dt_s=t_end / 20, integrator=integrator,
                   options=opts, max_wall_s=max_wall_s)
    if not res.success:
        return False
    bal = res.energy_balance_J
    scale = float(np.max(np.abs(res.kinetic_J) + np.abs(res.strain_J) + np.abs(res.gravity_J)))
    return bool(np.max(bal - bal[0]) < 0.01 * scale)


def largest_stable_step(model, integrator: str, *, h_lim: float, max_wall_s: float) -> float:
    """Largest tried fixed step that completes 400 steps with < 1 % energy drift."""
    if integrator == "rk4":
        grid = [f * h_lim for f in (0.5, 0.8, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0, 4.0)]
        make = lambda h: IntegratorOptions(step_s=h)  # noqa: E731
    elif integrator == "gauss-legendre":
        grid = [1e-5, 1e-4, 1e-3, 1e-2]
        make = lambda h: IntegratorOptions(step_s=h)  # noqa: E731
    else:
        grid = [1e-5, 1e-4, 1e-3, 1e-2]
        make = lambda h: IntegratorOptions(step_s=h, fixed_step=True)  # noqa: E731
    name = "generalized-alpha" if integrator.startswith("generalized-alpha") else integrator
    best = math.nan
    for h in grid:
        if not _stable(model, name, make(h), h, max_wall_s=max_wall_s):
            break
        best = h
    return best


def _rk4_limit(model) -> float:
    """RK4 stability limit [s]: ``2.8 / omega_max``, or the damped ``2.8 / |lambda|_max`` where
    that is more than 10 % smaller (Kelvin-Voigt damping: its real-axis eigenvalue, not the
    axial waves, limits the step; :func:`._bench_work_precision._rk4_limits`)."""
    undamped, damped = 2.8 / model.max_frequency_estimate(), min(_rk4_limits(model))
    return damped if damped < 0.9 * undamped else undamped


def run_case(case: StabilityCase, *, max_wall_s: float, log) -> list[dict]:
    model = build_model(parse_scene(case.raw))
    moving = bool(case.raw.get("transport", {}).get("speed_m_s", 0.0))
    regime = model.transport_regime()
    h_lim = math.nan if regime else _rk4_limit(model)
    t_end = case.raw["scene"]["t_end_s"]
    slack = case.raw["filament"]["length_m"] >= case.raw["filament"]["end_m"][0]
    f1 = math.nan if slack else string_frequency(case.raw)
    # fixed generalised-alpha step: 1/50 of the fundamental period (slack or
    # supercritical spans have none: 1/50 of the run)
    period = 1.0 / f1 if f1 > 0 and math.isfinite(f1) else t_end
    runs = [("rk4", f"h={case.rk4_factor:g} x limit", IntegratorOptions(
                step_s=case.rk4_factor * h_lim if math.isfinite(h_lim) else 1e-6)),
            ("rk45", "rtol=1e-6", IntegratorOptions(rtol=1e-6, atol=1e-11)),
            ("dop853", "rtol=1e-6", IntegratorOptions(rtol=1e-6, atol=1e-11)),
            ("generalized-alpha", "rtol=1e-6", IntegratorOptions(rtol=1e-6, atol=1e-11)),
            ("generalized-alpha-fixed", f"h={period / 50:.3g} (T1/50)" if case.ga_step_s is None
             else f"h={case.ga_step_s:g}",
             IntegratorOptions(step_s=case.ga_step_s or period / 50, fixed_step=True)),
            ("gauss-legendre", f"h={period / 20:.3g} (T1/20)" if case.ga_step_s is None
             else f"h={case.ga_step_s:g}",
             IntegratorOptions(step_s=case.ga_step_s or period / 20))]
    rows = []
    for label, setting, opts in runs:
        name = "generalized-alpha" if label.startswith("generalized-alpha") else label
        t0 = time.perf_counter()
        res, message = run_one(model, case.raw, name, opts, max_wall_s=max_wall_s)
        wall = time.perf_counter() - t0
        if res is None:
            row = dict(status="stopped", message=message, t_reached_s=0.0, energy_drift=math.nan,
                       constraint_drift_m=math.nan, steps=0, rejected_steps=0)
        else:
            drift = math.nan if moving or res.t_s.size < 2 else res.energy_drift()
            row = dict(status="completed" if res.success else "stopped", message=message,
                       t_reached_s=float(res.t_s[-1]) if res.t_s.size else 0.0,
                       energy_drift=drift, constraint_drift_m=res.max_constraint_violation,
                       steps=res.steps, rejected_steps=res.rejected_steps)
        stable = math.nan
        if res is not None and label in ("rk45", "dop853", "generalized-alpha") and res.steps:
            stable = float(row["t_reached_s"]) / res.steps  # mean accepted step
        elif case.search_step and label in ("rk4", "generalized-alpha-fixed", "gauss-legendre"):
            stable = largest_stable_step(model, label, h_lim=h_lim, max_wall_s=max_wall_s)
        rows.append({"case": case.name, "parameter": case.parameter, "value": case.value,
                     "integrator": label, "setting": setting, **row,
                     "largest_stable_step_s": stable, "wall_s": wall})
        log(f"  {case.name:14s} {label:24s} {row['status']:9s} t={row['t_reached_s']:.4g} "
            f"drift={row['energy_drift']:.2g} step*={stable:.3g} wall={wall:.2f}s "
            f"{'' if row['status'] == 'completed' else message[:90]}")
    return rows


def summarize(df: pd.DataFrame) -> dict:
    out = {"runs": len(df), "completed": int((df["status"] == "completed").sum()),
           "stopped": int((df["status"] == "stopped").sum()),
           "non_finite_outputs": 0, "by_integrator": {}}
    for name, g in df.groupby("integrator"):
        out["by_integrator"][name] = {
            "completed": int((g["status"] == "completed").sum()), "runs": len(g),
            "max_energy_drift": float(np.nanmax(g["energy_drift"])) if g["energy_drift"].notna().any()
            else None,
            "stopped_cases": sorted(g.loc[g["status"] != "completed", "case"])}
    return out


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--quick", action="store_true", help="four cases only: smoke run")
    parser.add_argument("--max-run-s", type=float, default=20.0,
                        help="wall limit of one run [s]; past it the run stops with a diagnostic")


def run(args: argparse.Namespace) -> int:
    args.out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    for case in stability_cases(quick=args.quick):
        print(f"case {case.name}", flush=True)
        rows += run_case(case, max_wall_s=args.max_run_s, log=lambda m: print(m, flush=True))
        write_table(pd.DataFrame(rows, columns=COLUMNS), args.out / "stability.csv", fmt="csv")
    df = pd.DataFrame(rows, columns=COLUMNS)
    write_table(df, args.out / "stability.csv", fmt="csv")
    write_json(summarize(df), args.out / "stability_summary.json")
    return 0
