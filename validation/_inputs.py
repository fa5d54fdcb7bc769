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
propagation, GUM eq. 10); the inputs are uncorrelated; the numerical error
of S is the same at x_i +- u_i (so it cancels in the difference).

When S is not linear over +-u (the reversing gap is not: a 25 % change of
the modulus moves it by a factor 3), :func:`input_samples` and
:func:`input_monte_carlo` propagate the distributions instead (JCGM 101):
n runs with every marked parameter drawn at once from its distribution
of mean x_i and standard deviation u_i (normal, uniform or lognormal as
the scene marks it; uncorrelated; seeded, so a study is reproducible and
resumable), u_input = the sample standard deviation of S
over the runs.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from scipy.special import ndtr

from filwind import UserError
from filwind._io import read_json, to_jsonable, write_json

from ._uncertainty import input_uncertainty_from_samples, input_uncertainty_from_sensitivities

__all__ = ["InputRun", "InputSamples", "input_runs", "input_samples", "input_sensitivities",
           "input_monte_carlo", "input_study"]

#: percentiles of a Monte Carlo QoI that the study reports (median, ~1 sigma, 95 %)
_PERCENTILES = (2.5, 16.0, 50.0, 84.0, 97.5)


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


@dataclass(frozen=True)
class InputSamples:
    """The Monte Carlo runs of a scene's marked parameters (:func:`input_samples`).

    Attributes
    ----------
    keys : tuple of str
        Dotted scene keys, in the scene's order.
    x0, u : tuple of float
        Nominal values and standard uncertainties (SI unit of each key).
    distributions : tuple of str
        ``"normal"``, ``"uniform"`` or ``"lognormal"`` per key (the scene's
        ``[uncertain]``).
    seed : int
        Seed of ``numpy.random.default_rng`` that drew the values.
    values : ndarray, shape (n, p)
        The drawn parameter values of the n runs.
    dirs : tuple of Path
        Output folder of each run.
    status : tuple of str
        ``"finished"`` or ``"failed"`` per run.
    messages : tuple of str
        Per run: reused, or why it failed (empty when it ran and finished).
    """

    keys: tuple[str, ...]
    x0: tuple[float, ...]
    u: tuple[float, ...]
    distributions: tuple[str, ...]
    seed: int
    values: np.ndarray
    dirs: tuple[Path, ...]
    status: tuple[str, ...]
    messages: tuple[str, ...]

    @property
    def n_samples(self) -> int:
        return len(self.dirs)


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
    from simulator import marked_parameters, perturb_scene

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
            status, note = _run_once(lambda: perturb_scene(raw, key, steps, file=path), path,
                                     dirs[side], name=side, at=f"{x0 + steps * u:.6g}",
                                     tag=f"{key} {side}", progress=progress)
            notes.append(note)
        out.append(InputRun(key, x0, u, dirs["minus"], dirs["plus"], status,
                            "; ".join(n for n in notes if n)))
    return out


def _run_once(make_raw: Callable[[], dict], path: Path, dest: Path, *, name: str, at: str,
              tag: str, progress: Callable[[str], Any] | None) -> tuple[str, str]:
    """Simulate the scene ``make_raw()`` into `dest` unless a finished run is there.

    Returns ``(status, note)``: ``"finished"`` or ``"failed"`` and, named `name`
    (the run's parameter value(s) `at`), what happened: reused, or why it failed
    (invalid perturbed scene, divergence, ...). `tag` names the run in `progress`.
    """
    from simulator import parse_scene, simulate_scene, write_outputs

    if _finished(dest):
        return "finished", f"{name} reused"
    try:
        sc = parse_scene(make_raw(), file=path)
        run = simulate_scene(sc)
        write_outputs(dest, run.model, run.result, sc.resolved, recorder=run.recorder)
    except UserError as exc:
        return "failed", f"{name} run at {at}: {exc}"
    if progress:
        progress(f"input run {tag} ({at}): {run.result.status}, {run.result.wall_s:.2f} s")
    if run.result.status != "finished":
        return "failed", f"{name} run at {at} {run.result.status}: {run.result.message}"
    return "finished", ""


def input_samples(scene: str | os.PathLike, out_dir: str | os.PathLike, *, n_samples: int,
                  seed: int = 0, progress: Callable[[str], Any] | None = None) -> InputSamples:
    """Monte Carlo runs: every marked parameter drawn from its distribution in each run.

    From z ~ N(0, 1): a ``normal`` parameter is ``x0 + u z``; a ``uniform`` one
    ``x0 + u sqrt(3) (2 Phi(z) - 1)`` (Phi the normal CDF: uniform on
    ``x0 +- u sqrt(3)``); a ``lognormal`` one ``x0 exp(s z - s^2 / 2)`` with
    ``s^2 = ln(1 + (u / x0)^2)``, positive. Each has mean x0 and standard
    deviation u.

    Parameters
    ----------
    scene : path
        Scene TOML with an ``[uncertain]`` section.
    out_dir : path
        Run j goes to ``out_dir/input_samples/sample_<j>/``; the draw (keys,
        nominal values, uncertainties, seed, values) to
        ``out_dir/input_samples/samples.json``. Finished runs are reused, so
        an interrupted study resumes, and a larger `n_samples` with the same
        seed extends it (the first n rows of the draw do not depend on n).
    n_samples : int
        Number of runs, >= 2 (the standard error of u_input is about
        u / sqrt(2 (n - 1)): n = 50 gives 10 %).
    seed : int
        Seed of ``numpy.random.default_rng``; z ~ N(0, 1) of shape (n, p).
    progress : callable, optional
        ``progress(text)``, one line per run.

    Returns
    -------
    InputSamples
        A run that fails (e.g. a draw that makes the scene invalid, such as a
        negative stiffness, or a diverged run) has status ``"failed"`` with the
        reason, never an exception. No keys and no runs when nothing is marked.

    Raises
    ------
    UserError
        The scene is missing or invalid, `n_samples` < 2, or ``samples.json``
        in `out_dir` records another draw (other parameters, values or seed).
    """
    from filwind._schema import load_toml
    from simulator import marked_parameters, parse_scene, set_marked

    if not (isinstance(n_samples, (int, np.integer)) and n_samples >= 2):
        raise UserError("must be an integer >= 2 (u_input is a sample standard deviation)",
                        field="n_samples", value=n_samples)
    path = Path(scene)
    raw = load_toml(path)
    params = marked_parameters(raw, file=path)
    keys = tuple(params)
    x0 = tuple(float(params[k][0]) for k in keys)
    u = tuple(float(params[k][1]) for k in keys)
    spec = parse_scene(raw, file=path).resolved.get("uncertain") or {}
    dist = tuple(spec[k]["distribution"] for k in keys)
    root = Path(out_dir) / "input_samples"
    if not keys:
        return InputSamples((), (), (), (), int(seed), np.empty((0, 0)), (), (), ())
    z = np.random.default_rng(seed).standard_normal((n_samples, len(keys)))
    values = _draw(np.asarray(x0), np.asarray(u), dist, z)
    manifest = {"keys": keys, "x0": x0, "u": u, "distributions": dist, "seed": int(seed)}
    _check_manifest(root / "samples.json", manifest)
    write_json({**manifest, "values": values}, root / "samples.json")
    dirs, status, notes = [], [], []
    for j, row in enumerate(values):
        draw = dict(zip(keys, row.tolist()))
        dest = root / f"sample_{j:04d}"
        at = ", ".join(f"{k} = {v:.6g}" for k, v in draw.items())
        st, note = _run_once(lambda: set_marked(raw, draw, file=path), path, dest,
                             name=f"sample {j}", at=at, tag=f"sample {j}", progress=progress)
        dirs.append(dest)
        status.append(st)
        notes.append(note)
    return InputSamples(keys, x0, u, dist, int(seed), values, tuple(dirs), tuple(status),
                        tuple(notes))


def _draw(x0: np.ndarray, u: np.ndarray, dist: Sequence[str], z: np.ndarray) -> np.ndarray:
    """Values ``(n, p)`` of mean x0 and standard deviation u from standard normal `z`
    (see :func:`input_samples` for the three shapes)."""
    dist = np.asarray(dist)
    logn = dist == "lognormal"
    s2 = np.log1p((u / np.where(logn, x0, 1.0)) ** 2)
    out = np.where(logn, x0 * np.exp(np.sqrt(s2) * z - s2 / 2), x0 + u * z)
    return np.where(dist == "uniform", x0 + u * math.sqrt(3.0) * (2.0 * ndtr(z) - 1.0), out)


def _check_manifest(path: Path, manifest: dict) -> None:
    """Refuse to mix runs of another draw into a study folder."""
    if not path.exists():
        return
    old = read_json(path)
    new = json.loads(json.dumps(to_jsonable(manifest)))    # as it reads back from the file
    if {k: old.get(k) for k in new} != new:
        raise UserError("records another Monte Carlo draw (marked parameters, values, "
                        "distributions or seed differ); use another output folder or remove it",
                        file=path, field="seed", value=manifest["seed"])


def input_monte_carlo(samples: InputSamples, qois: Callable[[Any], Mapping[str, float]]
                      ) -> dict[str, dict]:
    """u_input of every scalar QoI as its standard deviation over the Monte Carlo runs.

    Parameters
    ----------
    samples : InputSamples
        From :func:`input_samples`.
    qois : callable
        ``qois(record) -> {name: value}`` for a :class:`validation.SimulationRecord`.

    Returns
    -------
    dict
        QoI name -> ``{"u_input", "standard_error", "mean", "percentiles",
        "n_samples", "values", "source"}`` (the same contract as
        :func:`input_sensitivities`): ``values`` the QoI per run,
        ``standard_error`` u / sqrt(2 (n - 1)), ``percentiles`` the 2.5, 16,
        50, 84 and 97.5 % points of the runs (a skewed or two-regime QoI is
        not described by u alone). A failed run, or a QoI
        missing or non-finite in a run, gives ``u_input`` NaN with a
        ``source`` starting with ``"not evaluated"``: dropping runs would bias
        u_input towards the well-behaved part of the input space.
    """
    from ._validate import read_simulation

    if not samples.keys:
        return {}
    failed = [f"sample {j} ({m})" for j, (s, m) in enumerate(zip(samples.status, samples.messages))
              if s != "finished"]
    per_run = []
    if not failed:
        for j, d in enumerate(samples.dirs):
            try:
                per_run.append(dict(qois(read_simulation(d))))
            except UserError as exc:
                failed.append(f"sample {j} (cannot read its run: {exc})")
    if failed:
        why = "not evaluated (Monte Carlo input runs failed: " + "; ".join(failed) + ")"
        return {"_all": {"u_input": math.nan, "source": why}}
    spec = ", ".join(f"{k} = {x:.6g} +- {uk:.3g} ({d})"
                     for k, x, uk, d in zip(samples.keys, samples.x0, samples.u,
                                            samples.distributions))
    out: dict[str, dict] = {}
    for name in sorted(set().union(*per_run)):
        vals = [r.get(name, math.nan) for r in per_run]
        if not all(math.isfinite(v) for v in vals):
            out[name] = {"u_input": math.nan, "values": vals, "source": "not evaluated (not "
                         "available or not finite in every Monte Carlo run)"}
            continue
        iu = input_uncertainty_from_samples(vals)
        q = dict(zip(_PERCENTILES, np.percentile(vals, _PERCENTILES).tolist()))
        out[name] = {"u_input": iu.u, "standard_error": iu.standard_error, "mean": iu.mean,
                     "percentiles": q, "n_samples": iu.n_samples, "values": vals,
                     "source": (f"Monte Carlo over {iu.n_samples} runs (seed {samples.seed}), "
                                f"uncorrelated inputs {spec}; standard error of u "
                                f"{iu.standard_error:.2g}; median {q[50.0]:.4g}, 95 % of the "
                                f"runs in [{q[2.5]:.4g}, {q[97.5]:.4g}]")}
    return out


def input_study(inputs: InputSamples | Sequence[InputRun], qois: Callable[[Any], Mapping[str, float]],
                *, nominal: Callable[[], Mapping[str, float]]) -> dict[str, dict]:
    """u_input of every QoI from either kind of study: Monte Carlo runs
    (:func:`input_monte_carlo`) or the runs at x +- u (:func:`input_sensitivities`,
    whose linearity check calls ``nominal()`` for the nominal run's QoIs)."""
    if isinstance(inputs, InputSamples):
        return input_monte_carlo(inputs, qois)
    inputs = list(inputs)
    return input_sensitivities(inputs, qois, nominal=nominal() if inputs else None)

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
