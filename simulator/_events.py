"""Contact / no-contact intervals and traverse reversals from recorded contact forces.

Input is the ``contacts`` table (``simulator.schema.CONTACTS``), sampled at
the output instants. A body is *in contact* at a sample when its normal force
exceeds ``threshold_N``; an interval runs between the midpoints of the samples
where the state changes (so durations are resolved to one output interval,
``output_dt_s``, and a contact shorter than one interval can be missed).

The *traverse* is in contact when any vane is. A **reversal** is a change of
the rotor that carries the filament (A pushes toward N, B toward M): the
no-contact interval of the traverse between the last contact of one rotor and
the first of the other is the reversing gap (the paper's 2.1e-4 s); a handover
without a gap (the arriving vane touches before the departing one lets go)
is a reversal with gap 0.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from . import schema

__all__ = ["intervals", "contact_events", "reversals", "tension_statistics"]


def intervals(t: np.ndarray, active: np.ndarray) -> list[tuple[bool, float, float]]:
    """Runs of equal state ``(active, start_s, end_s)``; changes at sample midpoints."""
    t = np.asarray(t, float)
    active = np.asarray(active, bool)
    if t.size == 0:
        return []
    change = np.flatnonzero(active[1:] != active[:-1])
    edges = np.concatenate([[t[0]], 0.5 * (t[change] + t[change + 1]), [t[-1]]])
    starts = np.concatenate([[0], change + 1])
    return [(bool(active[i]), float(a), float(b)) for i, a, b in zip(starts, edges[:-1], edges[1:])]


def _series(contacts: pd.DataFrame) -> pd.DataFrame:
    """Normal force pivoted to ``t_s`` x ``body`` (missing samples = 0)."""
    return contacts.pivot_table(index="t_s", columns="body", values="normal_N", aggfunc="sum").fillna(0.0)


def reversals(contacts: pd.DataFrame, *, threshold_N: float = 0.0) -> list[dict]:
    """Traverse reversals: ``{"time_s", "gap_s", "gap_start_s", "gap_end_s", "from", "to"}``.

    ``time_s`` is the start of the gap (or the handover instant for gap 0).
    """
    f = _series(contacts)
    vanes = [c for c in f.columns if str(c).startswith("vane_")]
    if not vanes:
        return []
    t = f.index.to_numpy(float)
    fa = f[[c for c in vanes if str(c).startswith("vane_A")]].sum(axis=1).to_numpy() if any(
        str(c).startswith("vane_A") for c in vanes) else np.zeros(t.size)
    fb = f[[c for c in vanes if str(c).startswith("vane_B")]].sum(axis=1).to_numpy() if any(
        str(c).startswith("vane_B") for c in vanes) else np.zeros(t.size)
    a_on, b_on = fa > threshold_N, fb > threshold_N
    carrier = np.where(a_on & ~b_on, 1, np.where(b_on & ~a_on, 2, np.where(a_on & b_on, 3, 0)))
    out = []
    last, last_i = 0, None
    for i, c in enumerate(carrier):
        if c in (1, 2):
            if last in (1, 2) and c != last:
                gap_start = 0.5 * (t[last_i] + t[last_i + 1])
                gap_end = 0.5 * (t[i - 1] + t[i])
                no_contact = not np.any(carrier[last_i + 1:i] == 3)
                gap = gap_end - gap_start if no_contact and i > last_i + 1 else 0.0
                out.append({"time_s": float(gap_start), "gap_s": float(gap),
                            "gap_start_s": float(gap_start), "gap_end_s": float(gap_start + gap),
                            "from": "A" if last == 1 else "B", "to": "A" if c == 1 else "B"})
            last, last_i = c, i
    return out


def contact_events(contacts: pd.DataFrame, *, threshold_N: float = 0.0) -> pd.DataFrame:
    """Rows ``body, kind, start_s, end_s, reversal`` (``simulator.schema.EVENTS``).

    One row per contact and no-contact interval of every body, plus the
    intervals of the whole traverse (``body = "traverse"``: any vane in
    contact) whose no-contact intervals at a reversal carry ``reversal = True``.
    """
    f = _series(contacts)
    t = f.index.to_numpy(float)
    rows = []
    for body in f.columns:
        for on, a, b in intervals(t, f[body].to_numpy() > threshold_N):
            rows.append({"body": str(body), "kind": "contact" if on else "no_contact", "start_s": a,
                         "end_s": b, "reversal": False})
    vanes = [c for c in f.columns if str(c).startswith("vane_")]
    if vanes:
        gaps = [(r["gap_start_s"], r["gap_end_s"]) for r in reversals(contacts, threshold_N=threshold_N)
                if r["gap_s"] > 0]
        for on, a, b in intervals(t, (f[vanes].to_numpy() > threshold_N).any(axis=1)):
            rev = (not on) and any(abs(a - g0) < 1e-12 and abs(b - g1) < 1e-12 for g0, g1 in gaps)
            rows.append({"body": "traverse", "kind": "contact" if on else "no_contact", "start_s": a,
                         "end_s": b, "reversal": bool(rev)})
    return pd.DataFrame(rows, columns=list(schema.EVENTS))


def tension_statistics(tension: pd.DataFrame, element_length_m: float, *, after_s: float = 0.0) -> dict:
    """Per-node tension statistics from the ``tension`` table (node stations only).

    Returns ``{"after_s": ..., "nodes": {"1": {"mean_N", "std_N", "min_N", "max_N", "rms_fluctuation_N"}}}``
    over samples with ``t_s >= after_s`` (to leave out a start-up transient);
    node ``k`` is the station ``s = (k - 1) l``. Empty if the table has no
    nodal stations (``[output] tension_at_nodes = false``).
    """
    k = tension["s_m"].to_numpy(float) / element_length_m
    node = np.rint(k)
    at_node = np.abs(k - node) < 1e-9
    sub = tension[at_node & (tension["t_s"].to_numpy(float) >= after_s)].assign(node=node[at_node & (
        tension["t_s"].to_numpy(float) >= after_s)].astype(int) + 1)
    out = {}
    for n, g in sub.groupby("node"):
        # at an inner node two elements meet: average their end values per instant
        s = g.groupby("t_s")["tension_N"].mean().to_numpy()
        out[str(int(n))] = {"mean_N": float(s.mean()), "std_N": float(s.std()), "min_N": float(s.min()),
                            "max_N": float(s.max()), "rms_fluctuation_N": float(np.sqrt(np.mean((s - s.mean()) ** 2)))}
    return {"after_s": float(after_s), "nodes": out}
