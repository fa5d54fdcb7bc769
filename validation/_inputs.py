"""Input-parameter uncertainty u_input from runs at x +- u of the scene's marked parameters.

A scene marks its uncertain parameters in ``[uncertain]`` (docs/simulator.md).
:func:`input_runs` simulates the scene once at ``x_i - u_i`` and once at
``x_i + u_i`` for every marked parameter i (one at a time, the others at
their nominal values) and :func:`input_sensitivities` turns the runs into,
for every scalar quantity of interest S, the central-difference sensitivity

    dS/dx_i = (S(x_i + u_i) - S(x_i - u_i)) / (2 u_i)

and u_input with :func:`validation.input_uncertainty_from_sensitivities`
(``u_input^2 = sum_i (dS/dx_i u_i)^2``).

Assumptions: S is locally linear in each x_i over +-u_i (first-order
propagation, GUM eq. 10; otherwise use Monte Carlo,
:func:`validation.input_uncertainty_from_samples`); the inputs are
uncorrelated; the numerical error of S is the same at x_i +- u_i (so it
cancels in the difference).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from filwind import UserError

from ._uncertainty import input_uncertainty_from_sensitivities

__all__ = ["InputRun", "input_runs", "input_sensitivities"]


@dataclass(frozen=True)
class InputRun:
    """The two runs of one marked parameter.

    Attributes
    ----------
    key : str
        Dotted scene key, e.g. ``"filament.youngs_modulus_Pa"``.
    x0, u : float
        Nominal value and absolute standard uncertainty (SI unit of the key).
    minus_dir, plus_dir : Path
        ``filwind simulate``-style output folders of the runs at ``x0 - u`` and
        ``x0 + u``.
    status : str
        ``"finished"`` when both runs finished, else ``"failed"``.
    message : str
        Why a run failed, or whether the runs were made or reused.
    """

    key: str
    x0: float
    u: float
    minus_dir: Path
    plus_dir: Path
    status: str
    message: str


def _finished(folder: Path) -> bool:
    try:
        return json.loads((folder / "summary.json").read_text()).get("status") == "finished"
    except (OSError, ValueError):
        return False


def input_runs(scene: str | os.PathLike, out_dir: str | os.PathLike, *,
               progress: Callable[[str], Any] | None = None) -> list[InputRun]:
    """Simulate the scene at ``x - u`` and ``x + u`` for every parameter it marks uncertain.

    Parameters
    ----------
    scene : path
        Scene TOML with an ``[uncertain]`` section.
    out_dir : path
        The runs go to ``out_dir/input_runs/<key>_minus/`` and ``..._plus/``
        (written by :func:`simulator.write_outputs`). A folder whose
        ``summary.json`` says ``finished`` is reused, so an interrupted study
        resumes where it stopped.
    progress : callable, optional
        ``progress(text)``, one line per run.

    Returns
    -------
    list of InputRun
        One per marked parameter, in the scene's order; a run that fails
        (diverged, supercritical, wall-time limit, invalid perturbed scene)
        gives ``status = "failed"`` with the reason, never an exception.
        Empty when the scene marks nothing.

    Raises
    ------
    UserError
        The scene file is missing or invalid.
    """
    from filwind._schema import load_toml
    from simulator import marked_parameters, parse_scene, perturb_scene, simulate_scene, write_outputs

    path = Path(scene)
    raw = load_toml(path)
    params = marked_parameters(raw, file=path)
    root = Path(out_dir) / "input_runs"
    out = []
    for key, (x0, u) in params.items():
        dirs = {side: root / f"{key}_{side}" for side in ("minus", "plus")}
        status, notes = "finished", []
        if u == 0.0:
            status, notes = "failed", ["u = 0: no perturbation to difference"]
        for steps, side in ((-1.0, "minus"), (1.0, "plus")):
            if status != "finished":
                break
            dest = dirs[side]
            if _finished(dest):
                notes.append(f"{side} reused")
                continue
            try:
                sc = parse_scene(perturb_scene(raw, key, steps, file=path), file=path)
                run = simulate_scene(sc)
                write_outputs(dest, run.model, run.result, sc.resolved, recorder=run.recorder)
            except UserError as exc:
                status = "failed"
                notes.append(f"{side} run at {x0 + steps * u:.6g}: {exc}")
                break
            if progress:
                progress(f"input run {key} {side} ({x0 + steps * u:.6g}): {run.result.status}, "
                         f"{run.result.wall_s:.2f} s")
            if run.result.status != "finished":
                status = "failed"
                notes.append(f"{side} run at {x0 + steps * u:.6g} {run.result.status}: "
                             f"{run.result.message}")
        out.append(InputRun(key, x0, u, dirs["minus"], dirs["plus"], status, "; ".join(notes)))
    return out


#: second-order / first-order term ratio above which a statement's source warns
NONLINEAR_RATIO = 0.1


def input_sensitivities(runs: Sequence[InputRun], qois: Callable[[Any], Mapping[str, float]], *,
                        nominal: Mapping[str, float] | None = None) -> dict[str, dict]:
    """Central-difference sensitivities and u_input of every scalar QoI.

    Parameters
    ----------
    runs : sequence of InputRun
        From :func:`input_runs`.
    qois : callable
        ``qois(record) -> {name: value}`` for a
        :class:`validation.SimulationRecord` (the same processing as for the
        validated run, so S is the same quantity).
    nominal : mapping, optional
        The QoIs of the nominal run ``{name: S0}``: adds a linearity check,
        ``nonlinearity`` = |S+ + S- - 2 S0| / |S+ - S-| per parameter (the
        second-order term of S over the first-order one at +-u; x/4 for
        ``S ~ sqrt`` at relative step x), and a warning in ``source`` when it
        exceeds :data:`NONLINEAR_RATIO` (then prefer Monte Carlo).

    Returns
    -------
    dict
        QoI name -> ``{"u_input", "sensitivities", "contributions", "x0", "u",
        "values", "source"}`` with ``u_input`` in the QoI's unit and
        ``sensitivities`` dS/dx_i (QoI unit per key unit). A QoI missing or
        non-finite in a run has ``u_input`` NaN and a ``source`` starting with
        ``"not evaluated"`` that says why; when a run failed the dict has the
        single entry ``"_all"`` of that form. Empty when `runs` is empty.

    Notes
    -----
    Central differences over +-u_i assume S locally linear in x_i; the
    inputs are taken as uncorrelated (no covariance terms).
    """
    from ._validate import read_simulation

    runs = list(runs)
    if not runs:
        return {}
    failed = [f"{r.key} ({r.message})" for r in runs if r.status != "finished"]
    values = {}
    if not failed:
        for r in runs:
            try:
                values[r.key] = (dict(qois(read_simulation(r.minus_dir))),
                                 dict(qois(read_simulation(r.plus_dir))))
            except UserError as exc:
                failed.append(f"{r.key} (cannot read its runs: {exc})")
    if failed:
        why = "not evaluated (input-parameter runs failed: " + "; ".join(failed) + ")"
        return {"_all": {"u_input": math.nan, "source": why}}
    names = set().union(*(set(m) | set(p) for m, p in values.values()))
    out: dict[str, dict] = {}
    for name in sorted(names):
        sens, unc, vals, bad = {}, {}, {}, []
        for r in runs:
            lo, hi = values[r.key][0].get(name, math.nan), values[r.key][1].get(name, math.nan)
            vals[r.key] = [lo, hi]
            if not (math.isfinite(lo) and math.isfinite(hi)):
                bad.append(r.key)
                continue
            sens[r.key], unc[r.key] = (hi - lo) / (2.0 * r.u), r.u
        if bad:
            out[name] = {"u_input": math.nan, "values": vals,
                         "source": f"not evaluated (not available in the runs of {', '.join(bad)})"}
            continue
        iu = input_uncertainty_from_sensitivities(sens, unc)
        parts = ", ".join(f"{k} +-{unc[k]:.3g}: {iu.contributions[k]:.3g}" for k in sens)
        src = (f"central differences over x +- u of {len(sens)} marked scene parameter(s), "
               f"uncorrelated ({parts})")
        entry = {"u_input": iu.u, "sensitivities": sens, "contributions": dict(iu.contributions),
                 "x0": {r.key: r.x0 for r in runs}, "u": unc, "values": vals}
        s0 = (nominal or {}).get(name, math.nan)
        if math.isfinite(s0):
            ratio = {}
            for k, (lo, hi) in vals.items():
                second = abs(hi + lo - 2.0 * s0)
                ratio[k] = second / abs(hi - lo) if hi != lo else (0.0 if second == 0 else math.inf)
            entry["nominal"], entry["nonlinearity"] = s0, ratio
            bad = [f"{k} {v:.2g}" for k, v in ratio.items() if not v <= NONLINEAR_RATIO]
            if bad:
                src += ("; local linearity doubtful (second- / first-order term: "
                        + ", ".join(bad) + "): prefer Monte Carlo")
        entry["source"] = src
        out[name] = entry
    return out


def input_entry(inputs: Mapping[str, dict], name: str) -> tuple[float, str]:
    """``(u_input, source)`` of QoI `name` for a V&V 20 statement (0 when not evaluated)."""
    if not inputs:
        return 0.0, "not evaluated (no input-parameter study given)"
    e = inputs.get(name) or inputs.get("_all")
    if e is None:
        return 0.0, "not evaluated (quantity not computed in the input-parameter runs)"
    u = e["u_input"]
    return (u, e["source"]) if math.isfinite(u) else (0.0, e["source"])
