"""``filwind bench work-precision``: error against wall time for every integrator and case.

Cases (all built through the public scene API, ``parse_scene`` + ``build_model``):

- ``taut-string``: the paper's filament (rhoA = 2.2e-5 kg/m, E = 2.76 GPa on
  A = 1.594e-8 m^2, EA = 44.0 N, loose-bundle EI = 7.8e-10 N m^2), span
  0.2 m pre-stretched to T = 0.3 N, pinned, plucked 10 um in its first mode.
  Error: relative error of the fundamental frequency against
  ``f1 = c_X / (2 L0) sqrt(1 + EI (pi/L0)^2 / N0)`` (Green-Lagrange strain:
  ``N0 = EA (lambda^2 - 1)/2``, ``T = N0 lambda``, ``c_X = sqrt(N0 / rhoA)``).
- ``moving-string-0.45`` / ``-0.90``: the same span with the material moving at
  v/c = 0.454 (53 m/s, the paper's line speed) and 0.90; error against
  Wickert & Mote ``omega_1 = pi (c^2 - v^2) / (c L)`` (beam correction
  neglected: 3e-7 relative, below every error measured).
- ``catenary``: the extensible catenary of the verification notes (S = 0.8 m,
  L0 = 1 m, rhoA = 0.2 kg/m, EA = 1e4 N, axial Kelvin-Voigt damping 2 N s)
  released from the inextensible catenary; error: largest midspan position
  error over the run against a converged reference (DOP853, rtol 1e-10, same
  mesh), relative to the sag 0.2655 m.
- ``cantilever``: Exudyn's steel cantilever (L = 2 m, EA = 2.07e9 N,
  EI = 1.725e6 N m^2) under a suddenly applied dead tip load 3 EI/L^2,
  undamped, 50 ms; tip error against a DOP853 reference, relative to L.
- ``pendulum``: Berzeri-Shabana free-falling flexible pendulum (E = 0.7 MPa),
  1 s; tip error against a DOP853 reference, relative to L.
- ``reversing-0.2ms``: the paper's reversing scene (``data_samples/scenes/
  paper_reversing.toml``: vanes, eyelet, rollers, Hertz contact, friction),
  its first 0.2 ms only, the start-up (a full 14.2 ms run takes minutes per
  integrator: about 10 ms of wall time per step with the contact components); every node's error against generalised-alpha at rtol 1e-7
  (explicit references fail at the impulsive start), relative to the 90 mm
  stroke; one setting per integrator.

Frequencies are measured by a variable-projection least-squares fit of five
free sinusoids (plus offset) to the midspan displacement over two periods,
started at the analytic harmonics; the fit resolves the frequency of a
clean run to ~1e-10, so the error is the integrator's and the mesh's.

Each integrator runs over a sweep (:data:`RK4_FRACTIONS` etc.): ``rk4`` at
0.9 ... 0.15 of its stability limit ``2.8 / |lambda|_max`` (the model's Arnoldi
estimate of the first-order system's spectral radius, Kelvin--Voigt damping
included: on a damped span the viscous modes, not ``omega_max``, set the
limit) and, where that differs, of ``2.8 / omega_max`` (:func:`_rk4_limits`);
``rk45`` (rtol 1e-3 ... 1e-8) and ``dop853`` (1e-4 ... 1e-9) over
tolerances, one per decade each; ``generalized-alpha`` adaptive
over tolerances and with a fixed step of T/20 ... T/1280 of the case's period
T (Exudyn the same steps); ``gauss-legendre`` at T/5 ... T/320. Time is
the median over ``--repeats`` runs of ``simulate(..., energy=False)`` (a run
longer than 2 s is timed once). ``--compare`` adds Exudyn 1.13 (extra
``[compare]``) on the moving strings (``ALECable2D``) and the catenary
(``Cable2D``), timing ``SolveDynamic`` only, generalised-alpha with modified
Newton and the sparse solver (ancf notes §2: no explicit Exudyn solvers, whose
constraint elimination is wrong with the consistent ANCF mass).

Output: ``DIR/work_precision.csv`` (columns ``case, integrator, setting,
n_elements, error, wall_s, rhs_evals, steps`` plus ``status, repeats,
error_metric``), ``DIR/work_precision_<case>.png`` (log-log error against
wall time) and ``DIR/work_precision_summary.json`` (per case and error level:
the fastest run reaching it per integrator, the best filwind integrator, and
the speed ratios RK45 / best and Exudyn / best).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
from scipy.optimize import least_squares

from filwind._io import atomic_path, write_json, write_table

from ._driver import simulate
from ._scene import build_model, parse_scene
from .integrators import IntegratorOptions

__all__ = ["configure", "run", "filament_scene", "fundamental_frequency", "CASES", "exudyn_rows",
           "stretch_for_tension", "timed_simulate"]

# --- the paper's filament (physics notes §4-5) --------------------------------------------
RHO_A = 2.2e-5            # kg/m, 220 dtex
AREA = 1.594e-8           # m^2, solid-equivalent d = 0.1425 mm
E_POY = 2.76e9            # Pa
EI_BUNDLE = 7.8e-10       # N m^2, 72 free filaments at 2.76 GPa
TENSION = 0.3             # N
SPAN = 0.2                # m
COLUMNS = ("case", "integrator", "setting", "n_elements", "error", "wall_s", "rhs_evals", "steps",
           "status", "repeats", "error_metric")
#: error levels at which integrators are compared
LEVELS = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
#: full sweeps: rk4 step as a fraction of its limit(s) (_rk4_limits); tolerances of the
#: explicit pairs; steps per period of the fixed-step implicit methods (Exudyn's GA gets
#: the generalised-alpha divisions)
RK4_FRACTIONS = (0.9, 0.6, 0.45, 0.3, 0.225, 0.15)
RK45_TOLERANCES = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
DOP853_TOLERANCES = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9)
GA_DIVISIONS = (20, 40, 80, 160, 320, 640, 1280)
GAUSS_DIVISIONS = (5, 10, 20, 40, 80, 160, 320)


def stretch_for_tension(ea_N: float, tension_N: float) -> float:
    """Stretch ``lambda`` with ``T = EA (lambda^2 - 1)/2 * lambda`` (Green-Lagrange law)."""
    lam = 1.0 + tension_N / ea_N
    for _ in range(50):
        f = 0.5 * ea_N * (lam ** 3 - lam) - tension_N
        lam -= f / (0.5 * ea_N * (3 * lam ** 2 - 1))
    return lam


def filament_scene(*, n_elements: int, t_end_s: float, output_dt_s: float,
                   youngs_modulus_Pa: float = E_POY, tension_N: float = TENSION,
                   speed_ratio: float = 0.0, span_m: float = SPAN, amplitude_m: float = 1e-5,
                   axial_damping_N_s: float = 0.0, integrator: dict | None = None) -> dict:
    """Raw scene dict of the paper's filament as a pinned, pre-stretched, plucked span.

    ``speed_ratio`` is v / c_X (transport in reference arc length per second);
    values >= 1 give a supercritical scene. Returns the dict for
    :func:`simulator._scene.parse_scene`.
    """
    ea = youngs_modulus_Pa * AREA
    lam = stretch_for_tension(ea, tension_N) if tension_N > 0 else 1.0
    n0 = 0.5 * ea * (lam ** 2 - 1.0)
    c_x = math.sqrt(max(n0, 0.0) / RHO_A)
    raw = {
        "scene": {"name": "filament", "t_end_s": t_end_s, "output_dt_s": output_dt_s},
        "filament": {"start_m": [0.0, 0.0, 0.0], "end_m": [span_m, 0.0, 0.0],
                     "length_m": span_m / lam, "n_elements": n_elements,
                     "linear_density_kg_m": RHO_A, "axial_stiffness_N": ea,
                     "bending_stiffness_N_m2": EI_BUNDLE * youngs_modulus_Pa / E_POY,
                     "axial_damping_N_s": axial_damping_N_s},
        "initial": {"amplitude_m": [0.0, amplitude_m, 0.0], "half_waves": 1},
        "fixed": [{"node": 1, "coordinates": ["x", "y", "z"]},
                  {"node": n_elements + 1, "coordinates": ["x", "y", "z"]}],
    }
    if speed_ratio:
        raw["transport"] = {"speed_m_s": speed_ratio * c_x, "ramp_s": 0.0}
    if integrator:
        raw["integrator"] = integrator
    return raw


def string_frequency(raw: dict) -> float:
    """Analytic fundamental [Hz] of a :func:`filament_scene` span (see the module notes)."""
    fil = raw["filament"]
    lam = raw["filament"]["end_m"][0] / fil["length_m"]
    n0 = 0.5 * fil["axial_stiffness_N"] * (lam ** 2 - 1.0)
    c = math.sqrt(n0 / fil["linear_density_kg_m"])
    l0 = fil["length_m"]
    v = raw.get("transport", {}).get("speed_m_s", 0.0)
    if v == 0.0:
        k = math.pi / l0
        return c / (2 * l0) * math.sqrt(1.0 + fil["bending_stiffness_N_m2"] * k * k / n0)
    return (c * c - v * v) / (2 * c * l0)


def fundamental_frequency(t: np.ndarray, y: np.ndarray, f_guess: float, *,
                          n_modes: int = 5) -> float:
    """Frequency [Hz] of the lowest of `n_modes` free sinusoids fitted to ``y(t)``.

    Variable projection: for trial frequencies (started at ``k f_guess``) the
    amplitudes and an offset are linear least squares; the frequencies
    minimise the residual (trust-region, tolerances 1e-15).
    """
    t = np.asarray(t, float) - t[0]
    scale = float(np.max(np.abs(y - y.mean()))) or 1.0
    yn = (y - y.mean()) / scale

    def design(f):
        arg = 2 * np.pi * np.outer(t, f)
        return np.column_stack([np.ones_like(t), np.cos(arg), np.sin(arg)])

    def resid(f):
        A = design(f)
        coef, *_ = np.linalg.lstsq(A, yn, rcond=None)
        return A @ coef - yn

    f0 = f_guess * np.arange(1, n_modes + 1)
    sol = least_squares(resid, f0, x_scale=f_guess, xtol=1e-15, ftol=1e-15, gtol=1e-15,
                        method="trf", bounds=(0.3 * f0, 1.7 * f0))
    return float(sol.x[0])


# --- cases -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """One verification case of the benchmark.

    ``raw(n_elements) -> dict`` is the scene; ``error(model, result, ref)``
    turns a result into the error (``ref`` is the reference run or None);
    ``reference`` names the reference integrator options (None: analytic);
    ``period_s`` sets the fixed-step sweep of generalised-alpha; ``scale_m``
    turns rtol into atol.
    """

    name: str
    raw: Callable[[int], dict]
    meshes: tuple[int, ...]
    period_s: float
    scale_m: float
    metric: str
    error: Callable
    reference: IntegratorOptions | None = None
    reference_integrator: str = "dop853"
    quick_meshes: tuple[int, ...] = field(default=())
    file: str | None = None
    light: bool = False


def _string_case(name: str, speed_ratio: float) -> Case:
    probe = filament_scene(n_elements=8, t_end_s=1.0, output_dt_s=1.0, speed_ratio=speed_ratio)
    f1 = string_frequency(probe)
    periods = 2.0

    def raw(ne: int) -> dict:
        return filament_scene(n_elements=ne, t_end_s=periods / f1, output_dt_s=1 / (64 * f1),
                              speed_ratio=speed_ratio)

    def error(model, res, ref):
        x_nodes = np.array([model.positions(model.full_state(t, q, v)[0])[model.n_elements // 2]
                            for t, q, v in zip(res.t_s, res.q, res.v)])
        return abs(fundamental_frequency(res.t_s, x_nodes[:, 1], f1) - f1) / f1

    return Case(name, raw, (8, 16), 1 / f1, 1e-5, "relative error of f1 vs analytic", error,
                quick_meshes=(8,))


def _tracked_error(node: str, scale: float) -> Callable:
    """Largest distance over the outputs of a node ("tip", "mid" or every node: "all")."""
    def error(model, res, ref):
        idx = {"tip": model.n_elements, "mid": model.n_elements // 2}.get(node, slice(None))

        def track(r):
            return np.array([model.positions(model.full_state(t, q, v)[0])[idx]
                             for t, q, v in zip(r.t_s, r.q, r.v)])
        return float(np.max(np.linalg.norm(track(res) - track(ref), axis=-1)) / scale)
    return error


def _catenary(ne: int) -> dict:
    return {"scene": {"name": "catenary", "t_end_s": 0.2, "output_dt_s": 2e-3},
            "filament": {"start_m": [0.0, 0.0, 0.0], "end_m": [0.8, 0.0, 0.0], "length_m": 1.0,
                         "initial_shape": "catenary", "n_elements": ne,
                         "linear_density_kg_m": 0.2, "axial_stiffness_N": 1.0e4,
                         "bending_stiffness_N_m2": 1.0e-6, "axial_damping_N_s": 2.0},
            "gravity": {"acceleration_m_s2": [0.0, 0.0, -9.81]},
            "fixed": [{"node": 1, "coordinates": ["x", "y", "z"]},
                      {"node": ne + 1, "coordinates": ["x", "y", "z"]}]}


def _cantilever(ne: int) -> dict:
    ei = 1.725e6
    return {"scene": {"name": "cantilever", "t_end_s": 0.05, "output_dt_s": 5e-4},
            "filament": {"start_m": [0.0, 0.0, 0.0], "end_m": [2.0, 0.0, 0.0], "n_elements": ne,
                         "linear_density_kg_m": 78.5, "axial_stiffness_N": 2.07e9,
                         "bending_stiffness_N_m2": ei},
            "tension": {"node": ne + 1, "force_N": 3 * ei / 4.0, "direction": [0.0, -1.0, 0.0]},
            "fixed": [{"node": 1, "coordinates": ["x", "y", "z", "rx_x", "rx_y", "rx_z"]}]}


def _pendulum(ne: int) -> dict:
    return {"scene": {"name": "pendulum", "t_end_s": 1.0, "output_dt_s": 5e-3},
            "filament": {"start_m": [0.0, 0.0, 0.0], "end_m": [1.2, 0.0, 0.0], "n_elements": ne,
                         "linear_density_kg_m": 9.972, "axial_stiffness_N": 1260.0,
                         "bending_stiffness_N_m2": 8.505e-3},
            "gravity": {"acceleration_m_s2": [0.0, 0.0, -9.81]},
            "fixed": [{"node": 1, "coordinates": ["x", "y", "z"]}]}


_REF = IntegratorOptions(rtol=1e-10, atol=1e-12)
_REVERSING = Path(__file__).resolve().parents[1] / "data_samples" / "scenes" / "paper_reversing.toml"


def _reversing(ne: int) -> dict:
    """The paper's reversing scene (winder sections, contact), first 0.2 ms, its own mesh."""
    from filwind._schema import load_toml

    raw = load_toml(_REVERSING)
    raw["scene"]["t_end_s"] = 2e-4
    raw["scene"]["output_dt_s"] = 5e-6
    raw.pop("integrator", None)
    return raw

CASES: dict[str, Case] = {c.name: c for c in (
    _string_case("taut-string", 0.0),
    _string_case("moving-string-0.45", 0.454),
    _string_case("moving-string-0.90", 0.90),
    Case("catenary", _catenary, (8, 16), 0.2, 0.27, "max midspan position error / sag vs DOP853 "
         "rtol 1e-10", _tracked_error("mid", 0.2655), reference=_REF, quick_meshes=(8,)),
    Case("cantilever", _cantilever, (4, 8), 0.05, 2.0, "max tip position error / L vs DOP853 "
         "rtol 1e-10", _tracked_error("tip", 2.0), reference=_REF, quick_meshes=(4,)),
    Case("pendulum", _pendulum, (8, 16), 1.0, 1.2, "max tip position error / L vs DOP853 "
         "rtol 1e-10", _tracked_error("tip", 1.2), reference=_REF, quick_meshes=(8,)),
    Case("reversing-0.2ms", _reversing, (22,), 2e-4, 0.09, "max node position error / stroke "
         "vs generalized-alpha rtol 1e-7 (first 0.2 ms)", _tracked_error("all", 0.09),
         reference=IntegratorOptions(rtol=1e-7, atol=1e-10),
         reference_integrator="generalized-alpha", quick_meshes=(22,), file=str(_REVERSING),
         light=True),
)}


# --- running -----------------------------------------------------------------------------

def timed_simulate(model, raw: dict, integrator: str, options: IntegratorOptions, *,
                   repeats: int, max_wall_s: float):
    """``(result, median wall [s], runs)``: `repeats` runs unless the first takes > 2 s."""
    walls = []
    res = None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        res = simulate(model, t_end_s=raw["scene"]["t_end_s"],
                       output_dt_s=raw["scene"]["output_dt_s"], integrator=integrator,
                       options=options, max_wall_s=max_wall_s, energy=False)
        walls.append(time.perf_counter() - t0)
        if walls[0] > 2.0 or not res.success:
            break
    return res, statistics.median(walls), len(walls)


def _rk4_limits(model) -> list[float]:
    """RK4 step limits [s] to sweep: ``2.8 / |lambda|_max`` (damping included) and, when it
    differs by more than 10 %, also ``2.8 / omega_max`` (undamped). The damped estimate is the
    safe one on a damped span (the catenary's viscous modes), but it can be far below the
    step a run actually tolerates when it comes from contact damping at the initial state
    (the reversing scene: 5e-10 s against 4e-7 s)."""
    damped = 2.8 / model.spectral_radius_estimate()
    undamped = 2.8 / model.max_frequency_estimate()
    return [damped] if abs(undamped - damped) <= 0.1 * damped else [damped, undamped]


def sweeps(case: Case, model, *, quick: bool) -> list[tuple[str, str, IntegratorOptions]]:
    """``(label, setting, options)`` for every run of `case` on `model` (a ``light`` case,
    whose evaluations are expensive, gets the quick sweep)."""
    s = case.scale_m
    quick = quick or case.light
    out = []
    for h_lim in _rk4_limits(model):
        for f in ((0.9,) if quick else RK4_FRACTIONS):
            out.append(("rk4", f"h={f * h_lim:.3g}", IntegratorOptions(step_s=f * h_lim)))
    for name, tols in (("rk45", (1e-4,) if quick else RK45_TOLERANCES),
                       ("dop853", (1e-6,) if quick else DOP853_TOLERANCES)):
        for tol in tols:
            out.append((name, f"rtol={tol:g}", IntegratorOptions(rtol=tol, atol=tol * s)))
    for tol in ((1e-4,) if quick else (1e-3, 1e-4, 1e-5, 1e-6)):
        out.append(("generalized-alpha", f"rtol={tol:g}", IntegratorOptions(rtol=tol, atol=tol * s)))
    for div in ((40,) if quick else GA_DIVISIONS):
        h = case.period_s / div
        out.append(("generalized-alpha-fixed", f"h={h:.3g}",
                    IntegratorOptions(step_s=h, fixed_step=True)))
    for div in ((10,) if quick else GAUSS_DIVISIONS):
        h = case.period_s / div
        out.append(("gauss-legendre", f"h={h:.3g}", IntegratorOptions(step_s=h)))
    return out


def run_case(case: Case, *, quick: bool, repeats: int, max_wall_s: float, log) -> list[dict]:
    rows = []
    for ne in (case.quick_meshes or case.meshes[:1]) if quick else case.meshes:
        raw = case.raw(ne)
        model = build_model(parse_scene(raw, file=case.file))
        q0, v0 = model.initial_state()
        model.force(0.0, q0, v0), model.jacobians(0.0, q0, v0)  # warm-up (JIT, caches): untimed
        ref = None
        if case.reference is not None:
            t0 = time.perf_counter()
            ref = simulate(model, t_end_s=raw["scene"]["t_end_s"],
                           output_dt_s=raw["scene"]["output_dt_s"],
                           integrator=case.reference_integrator, options=case.reference,
                           energy=False, max_wall_s=600.0)
            log(f"  {case.name} n_e={ne}: reference {ref.status} in {time.perf_counter() - t0:.1f} s"
                f" ({ref.message})")
            if not ref.success:
                log(f"  {case.name} n_e={ne}: no reference, mesh skipped")
                continue
        for label, setting, opts in sweeps(case, model, quick=quick):
            name = "generalized-alpha" if label.startswith("generalized-alpha") else label
            res, wall, n = timed_simulate(model, raw, name, opts, repeats=repeats,
                                          max_wall_s=max_wall_s)
            err = case.error(model, res, ref) if res.success else math.nan
            rows.append({"case": case.name, "integrator": label, "setting": setting,
                         "n_elements": ne, "error": err, "wall_s": wall,
                         "rhs_evals": res.rhs_evals, "steps": res.steps,
                         "status": res.status if res.success else f"failed: {res.message}",
                         "repeats": n, "error_metric": case.metric})
            log(f"  {case.name} n_e={ne} {label:24s} {setting:14s} err={err:.3g} "
                f"wall={wall:.3g}s steps={res.steps}")
    return rows


def time_to_reach(df: pd.DataFrame, level: float) -> float:
    """Smallest wall time [s] of a finished run with ``error <= level`` (NaN if none)."""
    ok = df[(df["error"] <= level) & df["status"].eq("finished")]
    return float(ok["wall_s"].min()) if len(ok) else math.nan


def summarize(df: pd.DataFrame) -> dict:
    """Per case and level: fastest run per integrator, the best filwind one, ratios."""
    out = {}
    for case, sub in df.groupby("case", sort=False):
        levels = []
        for level in LEVELS:
            times = {name: time_to_reach(g, level) for name, g in sub.groupby("integrator")}
            ours = {k: v for k, v in times.items() if not k.startswith("exudyn")
                    and math.isfinite(v)}
            if not ours:
                continue
            best = min(ours, key=ours.get)
            entry = {"level": level, "times_s": times, "best": best, "best_s": ours[best]}
            rk45 = times.get("rk45", math.nan)
            entry["rk45_over_best"] = rk45 / ours[best] if math.isfinite(rk45) else None
            exu = [v for k, v in times.items() if k.startswith("exudyn") and math.isfinite(v)]
            entry["exudyn_over_best"] = min(exu) / ours[best] if exu else None
            levels.append(entry)
        out[case] = levels
    return out


def plot(df: pd.DataFrame, out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for case, sub in df.groupby("case", sort=False):
        fig, ax = plt.subplots(figsize=(6.4, 4.6))
        for (name, ne), g in sub.groupby(["integrator", "n_elements"]):
            g = g[np.isfinite(g["error"]) & (g["error"] > 0)].sort_values("wall_s")
            if not len(g):
                continue
            style = "--" if name.startswith("exudyn") else "-"
            ax.loglog(g["wall_s"], g["error"], style, marker="o", label=f"{name}, {ne} el")
        ax.set_xlabel("wall time [s] (median)")
        ax.set_ylabel("error")
        ax.set_title(f"{case}: {sub['error_metric'].iloc[0]}", fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
        path = out / f"work_precision_{case}.png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
        plt.close(fig)
        paths.append(path)
    return paths


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--quick", action="store_true", help="one mesh, one setting each: smoke run")
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats per run (median)")
    parser.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES),
                        metavar="CASE", help=f"subset of {list(CASES)}")
    parser.add_argument("--max-run-s", type=float, default=20.0,
                        help="wall limit of one run [s]; longer runs are recorded as failed")
    parser.add_argument("--compare", action="store_true",
                        help="also run Exudyn (pip install filwind[compare]) on the moving "
                             "strings and the catenary")


def run(args: argparse.Namespace) -> int:
    args.out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []

    def log(msg: str) -> None:
        print(msg, flush=True)

    from ._contact import FrictionExtrapolationWarning

    for name in args.cases:
        log(f"case {name}")
        with warnings.catch_warnings():  # the reversing scene's clamped friction fit
            warnings.simplefilter("ignore", FrictionExtrapolationWarning)
            rows += run_case(CASES[name], quick=args.quick, repeats=args.repeats,
                             max_wall_s=args.max_run_s, log=log)
        if args.compare:
            rows += exudyn_rows(name, quick=args.quick, repeats=args.repeats, log=log)
        df = pd.DataFrame(rows, columns=COLUMNS)
        write_table(df, args.out / "work_precision.csv", fmt="csv")  # resumable view
    df = pd.DataFrame(rows, columns=COLUMNS)
    write_table(df, args.out / "work_precision.csv", fmt="csv")
    write_json(summarize(df), args.out / "work_precision_summary.json")
    plot(df, args.out)
    for case, levels in summarize(df).items():
        for e in levels:
            log(f"{case:20s} err<={e['level']:.0e}: best {e['best']} {e['best_s']:.3g} s, "
                f"rk45/best {e['rk45_over_best']}, exudyn/best {e['exudyn_over_best']}")
    return 0


# --- Exudyn side by side (optional extra [compare]) -------------------------------------

#: cases Exudyn runs, and how
EXUDYN_CASES = ("moving-string-0.45", "moving-string-0.90", "taut-string", "catenary")
#: Exudyn's own catenary reference: its GA at h/8 of the finest step of the original sweeps
#: (T/640 full, T/40 quick), kept when the sweep was extended to T/1280
EXUDYN_REFERENCE_DIVISIONS = {False: 8 * 640, True: 8 * 40}


def _exudyn_settings(exu, *, t_end: float, h: float, rho: float):
    s = exu.SimulationSettings()
    ti = s.timeIntegration
    ti.numberOfSteps = int(round(t_end / h))
    ti.endTime = t_end
    ti.verboseMode = 0
    ti.newton.useModifiedNewton = True
    ti.generalizedAlpha.spectralRadius = rho
    s.solution.file.write = False
    s.solution.sensors.writePeriod = h
    s.linearSolver.solverType = exu.LinearSolverType.EigenSparse
    return s


def _exudyn_pin_and_solve(exu, ei, mbs, m_ground, nodes, settings):
    """Pin both end nodes (x, y), sense the middle node, solve with generalised-alpha.

    Returns ``(sensor rows (n, 4) [t, x, y, z], wall_s)``; the wall time
    covers ``SolveDynamic`` only.
    """
    for node in (nodes[0], nodes[-1]):
        for coord in (0, 1):
            m = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=node, coordinate=coord))
            mbs.AddObject(ei.CoordinateConstraint(markerNumbers=[m_ground, m]))
    sens = mbs.AddSensor(ei.SensorNode(nodeNumber=nodes[(len(nodes) - 1) // 2], storeInternal=True,
                                       outputVariableType=exu.OutputVariableType.Position))
    mbs.Assemble()
    t0 = time.perf_counter()
    mbs.SolveDynamic(settings, solverType=exu.DynamicSolverType.GeneralizedAlpha)
    wall = time.perf_counter() - t0
    return mbs.GetSensorStoredData(sens), wall


def _exudyn_string(case: Case, ne: int, div: int):
    """Exudyn ALECable2D span with the same filament, tension, span, pluck and v/c.

    Exudyn's axial law is ``N = EA (|r'| - 1)`` (engineering strain), so the
    pre-stretch giving T = 0.3 N differs slightly from filwind's
    Green-Lagrange one; each code is scored against the analytic frequency
    of its own stretch (same formula in T, lambda, rhoA, L0).
    Returns ``(error, wall_s, steps)``; wall time covers ``SolveDynamic`` only.
    """
    import exudyn as exu
    from exudyn import itemInterface as ei

    raw = case.raw(ne)
    ea = raw["filament"]["axial_stiffness_N"]
    lam = 1.0 + TENSION / ea
    l0 = SPAN / lam
    c = math.sqrt(TENSION / (lam * RHO_A))
    probe_c = math.sqrt(0.5 * ea * (stretch_for_tension(ea, TENSION) ** 2 - 1) / RHO_A)
    v = raw.get("transport", {}).get("speed_m_s", 0.0) / probe_c * c  # same v/c as filwind
    f1 = (c * c - v * v) / (2 * c * l0)
    if v == 0.0:
        f1 *= math.sqrt(1.0 + raw["filament"]["bending_stiffness_N_m2"] * (math.pi / l0) ** 2
                        / (TENSION / lam))
    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    n_ground = mbs.AddNode(ei.NodePointGround(referenceCoordinates=[0, 0, 0]))
    m_ground = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=n_ground, coordinate=0))
    n_ale = mbs.AddNode(ei.NodeGenericODE2(numberOfODE2Coordinates=1, referenceCoordinates=[0],
                                           initialCoordinates=[0], initialCoordinates_t=[v]))
    m_ale = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=n_ale, coordinate=0))
    mbs.AddObject(ei.CoordinateConstraint(markerNumbers=[m_ground, m_ale], offset=v,
                                          velocityLevel=True))
    amp = raw["initial"]["amplitude_m"][1]
    k = math.pi / l0
    nodes = [mbs.AddNode(ei.NodePoint2DSlope1(referenceCoordinates=[
        lam * x, amp * math.sin(k * x), lam, amp * k * math.cos(k * x)]))
        for x in np.linspace(0.0, l0, ne + 1)]
    for i in range(ne):
        mbs.AddObject(ei.ALECable2D(length=l0 / ne, massPerLength=RHO_A,
                                    bendingStiffness=raw["filament"]["bending_stiffness_N_m2"],
                                    axialStiffness=ea, movingMassFactor=1.0,
                                    nodeNumbers=[nodes[i], nodes[i + 1], n_ale]))
    t_end = raw["scene"]["t_end_s"]
    s = _exudyn_settings(exu, t_end=t_end, h=1.0 / (f1 * div), rho=1.0)
    d, wall = _exudyn_pin_and_solve(exu, ei, mbs, m_ground, nodes, s)
    tg = np.arange(0.0, t_end * (1 - 1e-12), 1.0 / (64 * f1))
    yg = np.interp(tg, d[:, 0], d[:, 2])  # sensor rows are not always evenly spaced
    return abs(fundamental_frequency(tg, yg, f1) - f1) / f1, wall, s.timeIntegration.numberOfSteps


def _exudyn_catenary(case: Case, ne: int, h: float):
    """Exudyn Cable2D catenary from the same initial shape; returns ``(t, mid (n, 2), wall, steps)``."""
    import exudyn as exu
    from exudyn import itemInterface as ei

    raw = case.raw(ne)
    model = build_model(parse_scene(raw))
    pos, slo = model.positions(model.x0), model.slopes(model.x0)
    fil = raw["filament"]
    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    n_ground = mbs.AddNode(ei.NodePointGround(referenceCoordinates=[0, 0, 0]))
    m_ground = mbs.AddMarker(ei.MarkerNodeCoordinate(nodeNumber=n_ground, coordinate=0))
    nodes = [mbs.AddNode(ei.NodePoint2DSlope1(referenceCoordinates=[p[0], p[2], r[0], r[2]]))
             for p, r in zip(pos, slo)]
    g = raw["gravity"]["acceleration_m_s2"][2]
    for i in range(ne):
        obj = mbs.AddObject(ei.Cable2D(length=fil["length_m"] / ne,
                                       massPerLength=fil["linear_density_kg_m"],
                                       bendingStiffness=fil["bending_stiffness_N_m2"],
                                       axialStiffness=fil["axial_stiffness_N"],
                                       axialDamping=fil["axial_damping_N_s"],
                                       nodeNumbers=[nodes[i], nodes[i + 1]]))
        mb = mbs.AddMarker(ei.MarkerBodyMass(bodyNumber=obj))
        mbs.AddLoad(ei.LoadMassProportional(markerNumber=mb, loadVector=[0.0, g, 0.0]))
    t_end = raw["scene"]["t_end_s"]
    s = _exudyn_settings(exu, t_end=t_end, h=h, rho=0.8)
    s.timeIntegration.newton.relativeTolerance = 1e-10
    d, wall = _exudyn_pin_and_solve(exu, ei, mbs, m_ground, nodes, s)
    tg = np.arange(0.0, t_end + 1e-12, raw["scene"]["output_dt_s"])
    mid = np.column_stack([np.interp(tg, d[:, 0], d[:, 1]), np.interp(tg, d[:, 0], d[:, 2])])
    return tg, mid, wall, s.timeIntegration.numberOfSteps


def exudyn_rows(name: str, *, quick: bool, repeats: int, log) -> list[dict]:
    """Exudyn runs of case `name` (empty if Exudyn does not run it or is not installed)."""
    if name not in EXUDYN_CASES:
        return []
    try:
        import exudyn  # noqa: F401
    except ImportError:
        log("  exudyn not installed (pip install filwind[compare]); comparison skipped")
        return []
    case = CASES[name]
    rows = []
    divs = (40,) if quick else GA_DIVISIONS
    for ne in (case.quick_meshes or case.meshes[:1]) if quick else case.meshes:
        ref = None
        if name == "catenary":
            h_ref = case.period_s / EXUDYN_REFERENCE_DIVISIONS[quick]
            ref = _exudyn_catenary(case, ne, h_ref)[1]
            metric = (f"max midspan position error / sag vs Exudyn GA at "
                      f"T/{EXUDYN_REFERENCE_DIVISIONS[quick]}")
        else:
            metric = case.metric
        for div in divs:
            walls = []
            for _ in range(max(1, repeats)):
                if name == "catenary":
                    _, mid, wall, steps = _exudyn_catenary(case, ne, case.period_s / div)
                    err = float(np.max(np.linalg.norm(mid - ref, axis=1)) / 0.2655)
                else:
                    err, wall, steps = _exudyn_string(case, ne, div)
                walls.append(wall)
                if wall > 2.0:
                    break
            wall = statistics.median(walls)
            rows.append({"case": name, "integrator": "exudyn-generalized-alpha",
                         "setting": f"h={case.period_s / div:.3g}", "n_elements": ne,
                         "error": err, "wall_s": wall, "rhs_evals": -1, "steps": steps,
                         "status": "finished", "repeats": len(walls), "error_metric": metric})
            log(f"  {name} n_e={ne} exudyn GA h=T/{div:<4d} err={err:.3g} wall={wall:.3g}s")
    return rows
