"""Output tables of a simulation run (columns declared in ``simulator.schema``).

``nodes``: one row per output instant and output node (1-based ``node``):
position [m] and slope ``r'`` [-]. ``tension``: axial force ``N |r'|`` [N]
(elastic + Kelvin--Voigt) at element midpoints, plus at the nodes when the
scene asks (``[output] tension_at_nodes``; node ``k`` is evaluated at the
start of element ``k``, the last node at the end of the last element);
``s_m`` is the mesh station from Node 1 (reference arc length).
``energy``: stored energies and the work integrals of the run. Components
write their ``record`` rows to a table named by their ``table`` attribute
(default their ``name``), with the ``simulator.schema`` column order where
one is declared. ``summary.json``: status, message, work counters, the fully
resolved scene and the package version.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from filwind import __version__
from filwind._io import write_json, write_table

from . import schema
from ._model import FilamentModel

__all__ = ["ComponentRecorder", "node_table", "tension_table", "energy_table", "write_outputs"]

_DECLARED = {"contacts": schema.CONTACTS, "events": schema.EVENTS, "vanes": schema.VANES}


class ComponentRecorder:
    """Collects ``record`` rows of the model's components at output instants."""

    def __init__(self, model: FilamentModel) -> None:
        self.model = model
        self.tables: dict[str, list[dict]] = {}

    def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        x, xd = self.model.full_state(t, q, v)
        for comp in self.model.components:
            rows = comp.record(t, x, xd)
            if rows:
                self.tables.setdefault(getattr(comp, "table", comp.name), []).extend(rows)


def _states(model: FilamentModel, t_s: np.ndarray, q: np.ndarray, v: np.ndarray):
    full = [model.full_state(float(t), qi, vi) for t, qi, vi in zip(t_s, q, v)]
    x = np.array([f[0] for f in full]).reshape(len(t_s), model.n_full)
    xd = np.array([f[1] for f in full]).reshape(len(t_s), model.n_full)
    return x, xd


def node_table(model: FilamentModel, t_s: np.ndarray, q: np.ndarray, v: np.ndarray,
               nodes: list[int] | None = None) -> pd.DataFrame:
    """Rows ``t_s, node, x_m, y_m, z_m, rx_x, rx_y, rx_z`` (nodes 1-based; all if empty)."""
    x, _ = _states(model, t_s, q, v)
    sel = np.arange(model.n_nodes) if not nodes else np.asarray(nodes, int) - 1
    coords = x.reshape(len(t_s), model.n_nodes, 6)[:, sel, :]
    data = {"t_s": np.repeat(t_s, len(sel)), "node": np.tile(sel + 1, len(t_s)).astype(np.int64)}
    for k, col in enumerate(schema.NODES[2:]):
        data[col] = coords[..., k].ravel()
    return pd.DataFrame(data, columns=list(schema.NODES))


def tension_table(model: FilamentModel, t_s: np.ndarray, q: np.ndarray, v: np.ndarray, *,
                  at_nodes: bool = False) -> pd.DataFrame:
    """Rows ``t_s, element, s_m, tension_N`` at midpoints (and nodes if `at_nodes`)."""
    ne, l = model.n_elements, model.element_length_m
    xi = [0.5] + ([0.0, 1.0] if at_nodes else [])
    frames = []
    for t, qi, vi in zip(t_s, q, v):
        ten = model.tension(float(t), qi, vi, xi)
        el = [np.arange(ne)]
        vals = [ten[:, 0]]
        if at_nodes:
            el += [np.arange(ne), np.array([ne - 1])]
            vals += [ten[:, 1], ten[-1:, 2]]
        el_all = np.concatenate(el)
        xi_all = np.concatenate([np.full(ne, 0.5)] + ([np.zeros(ne), np.ones(1)] if at_nodes else []))
        frames.append((np.full(el_all.size, t), el_all + 1, (el_all + xi_all) * l, np.concatenate(vals)))
    if not frames:
        return pd.DataFrame(columns=list(schema.TENSION))
    cols = [np.concatenate([f[i] for f in frames]) for i in range(4)]
    df = pd.DataFrame(dict(zip(schema.TENSION, cols)), columns=list(schema.TENSION))
    df["element"] = df["element"].astype(np.int64)
    return df.sort_values(["t_s", "s_m"], kind="stable").reset_index(drop=True)


def energy_table(result: Any) -> pd.DataFrame:
    """Rows ``t_s, kinetic_J, strain_J, gravity_J, dissipated_J, external_work_J``."""
    return pd.DataFrame({c: np.asarray(getattr(result, c)) for c in schema.ENERGY}, columns=list(schema.ENERGY))


def write_outputs(out_dir: str | Path, model: FilamentModel, result: Any, resolved_scene: dict, *,
                  fmt: str = "parquet", recorder: ComponentRecorder | None = None,
                  extra: dict | None = None) -> dict:
    """Write the tables and ``summary.json`` of one run into `out_dir`; return the summary."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_s, q, v = np.asarray(result.t_s), np.asarray(result.q), np.asarray(result.v)
    opts = resolved_scene.get("output", {})
    write_table(node_table(model, t_s, q, v, opts.get("nodes") or None), out / "nodes", fmt=fmt)
    write_table(tension_table(model, t_s, q, v, at_nodes=bool(opts.get("tension_at_nodes"))),
                out / "tension", fmt=fmt)
    write_table(energy_table(result), out / "energy", fmt=fmt)
    tables = ["nodes", "tension", "energy"]
    if recorder is not None:
        for name, rows in recorder.tables.items():
            cols = _DECLARED.get(name)
            df = pd.DataFrame(rows)
            if cols is not None:
                df = df.reindex(columns=list(cols) + [c for c in df.columns if c not in cols])
            write_table(df, out / name, fmt=fmt)
            tables.append(name)
    # components may derive tables and summary entries from the recorded tables
    # (``summarise(tables, result) -> (dict name -> DataFrame, dict)``; winder events)
    derived: dict = {}
    for comp in model.components:
        summarise = getattr(comp, "summarise", None)
        if summarise is not None and recorder is not None:
            more_tables, more_summary = summarise(recorder.tables, result)
            for name, df in more_tables.items():
                write_table(df, out / name, fmt=fmt)
                tables.append(name)
            derived.update(more_summary)
    viol = np.asarray(result.constraint_violation_m)
    summary = {
        "status": result.status, "message": result.message,
        "integrator": result.integrator,
        "wall_s": result.wall_s, "steps": result.steps, "rejected_steps": result.rejected_steps,
        "rhs_evals": result.rhs_evals, "newton_iterations": result.newton_iterations,
        "jacobian_evals": result.jacobian_evals,
        "max_constraint_violation": float(viol.max()) if viol.size else 0.0,
        "t_last_s": float(t_s[-1]) if t_s.size else None,
        "n_outputs": int(t_s.size),
        "tables": tables,
        "model": {"n_nodes": model.n_nodes, "n_elements": model.n_elements,
                  "element_length_m": model.element_length_m, "n_coordinates": model.n,
                  "n_constraints": model.n_constraints,
                  "constraint_method": model.constraint_method},
        "scene": resolved_scene,
        "version": __version__,
    }
    summary.update(derived)
    if model.transport.maximum_m_s > 0:
        summary["model"]["transport"] = {
            "max_speed_m_s": model.transport.maximum_m_s,
            "tension_estimate_N": model.tension_estimate_N(),
            "critical_speed_m_s": model.critical_speed_m_s()}
    if extra:
        summary.update(extra)
    write_json(summary, out / "summary.json")
    return summary
