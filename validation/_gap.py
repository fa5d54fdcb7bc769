"""The reversing gap: how long the filament is unguided at a vane handover.

At a traverse reversal one vane releases the filament and the next engages
it; in between (about 0.21 ms in the paper, shorter than one 0.25 ms frame at
4000 fps) no vane touches it. Estimates (physics.md 3.4, validation.md 5.6):

Simulated (:func:`simulated_gaps`)
    Intervals in which the normal force of every vane body is zero, bounded
    by contact on both sides. End points are interpolated at the zero
    crossing of the releasing/engaging body's signed gap ``gap_m`` when the
    contact table carries it (exact for a locally linear gap), else at the
    midpoint of the output step in which the force vanished (error <= half
    an output step per end).
Simulated, as the camera would see it (:func:`camera_gaps`)
    The duration of the set of mid-exposure instants at which the
    exposure-averaged clearance exceeds the detector's threshold. With frame
    phases that vary between reversals this is exactly what the counting
    estimator on footage estimates, so it is the like-for-like "S".
Measured, one reversal (:func:`fitted_gaps`)
    From the tracker's events (instants where the fitted gap function of a
    vane crosses zero): ``t_engage - t_release`` with its uncertainty.
Measured, pooled (:func:`count_gap`)
    The counting (equivalent-time) estimator: with ``n_i`` the number of
    frames showing the gap at reversal ``i``, ``d = mean(n) T_f`` (+ exposure
    correction). For frame phases uniform over the frame period, the expected
    number of lattice points in an interval of length ``d`` is ``d / T_f``
    for any ``d``, so the estimator is unbiased; for ``d < T_f`` it equals
    ``p T_f`` with ``p`` the fraction of reversals that show a gap frame.
    Its standard error is ``T_f s_n / sqrt(N)``. Phase uniformity is checked
    with a Rayleigh test when sub-frame event instants are known.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from filwind import UserError

from ._camera import visible_intervals

__all__ = ["GapEstimate", "SimulatedGaps", "DETECTIONS", "simulated_gaps", "camera_gaps",
           "handover_frames", "fitted_gaps", "count_gap", "pool_fitted", "rayleigh_p"]

#: detection rule -> exposure correction d = mean(n) T_f + sign * exposure
DETECTIONS = {"centre": 0.0, "whole": 1.0, "any": -1.0}


@dataclass(frozen=True)
class GapEstimate:
    """One gap-duration estimate; falsy when it could not be made.

    Attributes
    ----------
    method : str
        ``"counting"``, ``"fitted"`` (pooled single-reversal fits),
        ``"simulated"`` or ``"camera-model"``.
    status : str
        ``"ok"`` or a failure code (``"too_few_events"``, ``"no_gap"``).
    message : str
    duration_s : float
        Estimated gap duration [s]; NaN on failure.
    u_duration_s : float
        Its standard uncertainty [s] (Type A: event statistics).
    n_events : int
        Reversals (handovers) used.
    n_gap_frames : int
        Frames that showed the gap (counting) or 0.
    frame_period_s : float
        ``T_f`` [s] (NaN when not frame based).
    exposure_correction_s : float
        Added to ``mean(n) T_f`` for the detection rule [s].
    phase_p_value : float
        Rayleigh-test p-value for uniform frame phases (NaN when unknown);
        below 0.01 the counting estimator may be biased.
    """

    method: str
    status: str
    message: str
    duration_s: float = math.nan
    u_duration_s: float = math.nan
    n_events: int = 0
    n_gap_frames: int = 0
    frame_period_s: float = math.nan
    exposure_correction_s: float = 0.0
    phase_p_value: float = math.nan

    @property
    def success(self) -> bool:
        return self.status == "ok"

    def __bool__(self) -> bool:
        return self.success

    def summary(self) -> dict:
        """Plain-dict view for JSON and CSV output."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class SimulatedGaps:
    """Handover gaps found in a simulation's contact table.

    Attributes
    ----------
    table : DataFrame
        One row per gap: ``start_s, end_s, duration_s, released, engaged``.
    t_s : (n,) array
        Output times of the contact table [s].
    clearance_m : (n,) array
        Smallest signed gap between the filament and any vane [m] at ``t_s``
        (NaN where the table has no ``gap_m``).
    bodies : tuple of str
        The vane bodies considered.
    """

    table: pd.DataFrame
    t_s: np.ndarray
    clearance_m: np.ndarray
    bodies: tuple[str, ...]


def _crossing(t0, t1, g0, g1):
    """Instant in [t0, t1] where contact ends/starts: the gap's zero, else the midpoint."""
    if np.isfinite(g0) and np.isfinite(g1) and g0 != g1 and min(g0, g1) <= 0 <= max(g0, g1):
        return t0 + (0.0 - g0) * (t1 - t0) / (g1 - g0)
    return 0.5 * (t0 + t1)


def simulated_gaps(contacts: pd.DataFrame, *, bodies: tuple[str, ...] | None = None,
                   force_threshold_N: float = 0.0, file: str | None = None) -> SimulatedGaps:
    """Zero-contact-force intervals between vane contacts.

    Parameters
    ----------
    contacts : DataFrame
        ``contacts.parquet`` of ``filwind simulate`` (columns ``t_s, body,
        normal_N, gap_m``); a body without a row at some output time is taken
        as not in contact then.
    bodies : tuple of str, optional
        The vane bodies; default every body whose name contains ``"vane"``.
    force_threshold_N : float
        A body is in contact while its normal force exceeds this [N].
    file : str, optional
        Name of the table's file, for error messages.

    Returns
    -------
    SimulatedGaps
        One row per handover gap: a free interval whose last contact sample
        before and first contact sample after share no vane. Free intervals
        with a vane touching on both sides (bounces, including an arriving
        vane that touched before the departing one let go: a handover without
        a gap), handovers without any free sample, and gaps touching the start
        or end of the record (unknown length) are left out.

    Raises
    ------
    UserError
        Missing columns, NaN forces, no vane body.
    """
    for col in ("t_s", "body", "normal_N"):
        if col not in contacts.columns:
            raise UserError(f"missing column; found {list(contacts.columns)}", file=file, field=col)
    if not np.isfinite(contacts["normal_N"].to_numpy(float)).all():
        raise UserError("NaN or infinite normal force", file=file, field="normal_N")
    names = sorted(map(str, contacts["body"].unique()))
    if bodies is None:
        bodies = tuple(n for n in names if "vane" in n.lower())
    else:
        bodies = tuple(bodies)
        missing = [b for b in bodies if b not in names]
        if missing:
            raise UserError(f"vane body not in the table; bodies are {names}", file=file,
                            field="body", value=missing[0])
    if not bodies:
        raise UserError(f"no vane body (name containing 'vane'); bodies are {names}",
                        file=file, field="body")
    sub = contacts[contacts["body"].astype(str).isin(bodies)]
    t = np.unique(contacts["t_s"].to_numpy(float))
    force = sub.pivot_table(index="t_s", columns="body", values="normal_N", aggfunc="max")
    force = force.reindex(index=t, columns=list(bodies)).fillna(0.0).to_numpy()
    if "gap_m" in sub.columns:
        gap = sub.pivot_table(index="t_s", columns="body", values="gap_m", aggfunc="min")
        gap = gap.reindex(index=t, columns=list(bodies)).to_numpy(float)
    else:
        gap = np.full(force.shape, np.nan)
    with np.errstate(invalid="ignore"):
        clearance = np.where(np.isfinite(gap).any(1), np.nanmin(np.where(np.isfinite(gap), gap,
                                                                         np.inf), 1), np.nan)
    touching = force > force_threshold_N
    any_touch = touching.any(1)
    rows = []
    edges = np.flatnonzero(np.diff(any_touch.astype(np.int8)))
    for k_off in edges[any_touch[edges]]:            # contact -> free at k_off | k_off + 1
        later = edges[edges > k_off]
        if later.size == 0:
            break
        k_on = int(later[0])                         # free -> contact at k_on | k_on + 1
        before = np.flatnonzero(touching[k_off])
        after = np.flatnonzero(touching[k_on + 1])
        if np.intersect1d(before, after).size:
            continue                 # a vane touching on both sides bounced: no handover here
        released = int(before[np.argmax(force[k_off, before])])
        engaged = int(after[np.argmax(force[k_on + 1, after])])
        start = _crossing(t[k_off], t[k_off + 1], gap[k_off, released], gap[k_off + 1, released])
        end = _crossing(t[k_on], t[k_on + 1], gap[k_on, engaged], gap[k_on + 1, engaged])
        rows.append((start, end, end - start, bodies[released], bodies[engaged]))
    table = pd.DataFrame(rows, columns=["start_s", "end_s", "duration_s", "released", "engaged"])
    return SimulatedGaps(table=table, t_s=t, clearance_m=clearance, bodies=bodies)


def camera_gaps(gaps: SimulatedGaps, *, exposure_s: float, threshold_m: float,
                frame_period_s: float) -> pd.DataFrame:
    """Each simulated gap as a camera with this exposure and detector would see it.

    Parameters
    ----------
    gaps : SimulatedGaps
    exposure_s : float
        Exposure time [s].
    threshold_m : float
        Clearance the detector needs to report a gap [m] (e.g. 1 px times
        the image scale).
    frame_period_s : float
        ``T_f`` [s].

    Returns
    -------
    DataFrame
        ``gaps.table`` plus ``visible_s`` (length of the set of mid-exposure
        instants at which the exposure-averaged clearance exceeds the
        threshold, within the handover) and ``expected_frames =
        visible_s / T_f`` (mean gap-frame count over random frame phases).
        ``visible_s`` is NaN when the table has no clearance.
    """
    if not frame_period_s > 0:
        raise UserError("must be > 0", field="frame_period_s", value=frame_period_s)
    out = gaps.table.copy()
    vis = np.full(len(out), np.nan)
    ok = np.isfinite(gaps.clearance_m)
    if ok.sum() >= 4:
        iv = visible_intervals(gaps.t_s[ok], gaps.clearance_m[ok], exposure_s=exposure_s,
                               threshold=threshold_m)
        margin = exposure_s + frame_period_s
        for i, (s, e) in enumerate(zip(out["start_s"], out["end_s"])):
            lo, hi = s - margin, e + margin
            vis[i] = float(np.clip(np.minimum(iv[:, 1], hi) - np.maximum(iv[:, 0], lo),
                                   0, None).sum()) if iv.size else 0.0
    out["visible_s"] = vis
    out["expected_frames"] = vis / frame_period_s
    return out


def handover_frames(vanes: pd.DataFrame, *, frames: pd.DataFrame | None = None,
                    file: str | None = None) -> pd.DataFrame:
    """Per vane handover in footage: the frames in which no vane touched the filament.

    Parameters
    ----------
    vanes : DataFrame
        ``vanes`` table of ``filwind track`` (``frame, t_s, vane, contact``).
    frames : DataFrame, optional
        ``frames`` table (``frame, t_s, status``); a handover containing a
        frame whose status is not ``ok`` is dropped (its count is unknown).
    file : str, optional
        For error messages.

    Returns
    -------
    DataFrame
        One row per handover from one vane to a *different* vane:
        ``released, engaged, t_last_contact_s, t_first_contact_s, n_gap_frames,
        t_gap_s`` (time of the first gap frame, NaN if none). A vane that
        loses and regains the filament is not a handover and is left out.
    """
    for col in ("frame", "t_s", "vane", "contact"):
        if col not in vanes.columns:
            raise UserError(f"missing column; found {list(vanes.columns)}", file=file, field=col)
    v = vanes[["frame", "t_s", "vane", "contact"]].copy()
    if v["contact"].isna().any():
        raise UserError("NaN in the contact flag", file=file, field="contact")
    v["contact"] = v["contact"].astype(bool)
    per = v.sort_values("frame").groupby("frame", sort=True)
    fr = per["t_s"].first()
    touching = v[v["contact"]].groupby("frame")["vane"].agg(lambda s: tuple(sorted(s)))
    touching = touching.reindex(fr.index)
    bad = set()
    if frames is not None:
        if "status" not in frames.columns:
            raise UserError("missing column", file=file, field="status")
        bad = set(frames.loc[frames["status"] != "ok", "frame"].astype(int))
    rows = []
    last = None                                   # (frame, vane, t) of the last contact
    gap_frames: list[tuple[int, float]] = []
    for frame, t, who in zip(fr.index.to_numpy(), fr.to_numpy(float), touching.to_numpy()):
        if int(frame) in bad:
            last, gap_frames = None, []
            continue
        if not isinstance(who, tuple) or not who:
            if last is not None:
                gap_frames.append((int(frame), float(t)))
            continue
        if last is not None and last[1] not in who:
            rows.append((last[1], who[0], last[2], float(t), len(gap_frames),
                         gap_frames[0][1] if gap_frames else math.nan))
        keep = last is not None and last[1] in who
        last = (int(frame), last[1] if keep else who[0], float(t))
        gap_frames = []
    return pd.DataFrame(rows, columns=["released", "engaged", "t_last_contact_s",
                                       "t_first_contact_s", "n_gap_frames", "t_gap_s"])


def fitted_gaps(events: pd.DataFrame, *, release_kind: str = "contact_end",
                engage_kind: str = "contact_start", file: str | None = None) -> pd.DataFrame:
    """Single-reversal gaps from the tracker's fitted contact events.

    Parameters
    ----------
    events : DataFrame
        ``events`` table of ``filwind track`` (``vane, kind, t_s, t_err_s``):
        instants where a vane's fitted gap function crosses the contact
        threshold, with their standard uncertainty.
    release_kind, engage_kind : str
        Event kinds that mark loss and start of contact.

    Returns
    -------
    DataFrame
        ``released, engaged, t_release_s, t_engage_s, duration_s, u_duration_s``
        for each release followed by an engagement of another vane;
        ``u_duration_s = hypot(t_err_release, t_err_engage)`` (independent fits).
    """
    for col in ("vane", "kind", "t_s", "t_err_s"):
        if col not in events.columns:
            raise UserError(f"missing column; found {list(events.columns)}", file=file, field=col)
    ev = events[events["kind"].isin((release_kind, engage_kind))].sort_values("t_s")
    if ev[["t_s", "t_err_s"]].isna().any().any():
        raise UserError("NaN event time or uncertainty", file=file, field="t_s/t_err_s")
    rows = []
    pending = None
    for vane, kind, t, u in ev[["vane", "kind", "t_s", "t_err_s"]].itertuples(index=False):
        if kind == release_kind:
            pending = (vane, float(t), float(u))
        elif pending is not None and vane != pending[0]:
            rows.append((pending[0], vane, pending[1], float(t), float(t) - pending[1],
                         math.hypot(pending[2], float(u))))
            pending = None
    return pd.DataFrame(rows, columns=["released", "engaged", "t_release_s", "t_engage_s",
                                       "duration_s", "u_duration_s"])


def rayleigh_p(phases_rad: np.ndarray) -> float:
    """Rayleigh-test p-value that angles (n,) [rad] are uniform on the circle.

    ``Z = n R^2`` with ``R`` the mean resultant length; ``p = exp(-Z) (1 +
    (2Z - Z^2)/(4n) - (24Z - 132Z^2 + 76Z^3 - 9Z^4)/(288 n^2))`` (Zar,
    Biostatistical Analysis, eq. 27.4).
    """
    a = np.asarray(phases_rad, dtype=float)
    n = a.size
    if n < 2:
        return math.nan
    R = abs(np.exp(1j * a).mean())
    Z = n * R * R
    p = math.exp(-Z) * (1 + (2 * Z - Z * Z) / (4 * n)
                        - (24 * Z - 132 * Z ** 2 + 76 * Z ** 3 - 9 * Z ** 4) / (288 * n * n))
    return float(min(max(p, 0.0), 1.0))


def count_gap(n_gap_frames: np.ndarray, *, frame_period_s: float, exposure_s: float = 0.0,
              detection: str = "centre", phases_s: np.ndarray | None = None) -> GapEstimate:
    """Counting (equivalent-time) estimate of the gap duration from many reversals.

    Parameters
    ----------
    n_gap_frames : (N,) int array
        Number of frames that showed the gap at each reversal (0 included).
    frame_period_s : float
        ``T_f`` [s].
    exposure_s : float
        Exposure time [s].
    detection : {"centre", "whole", "any"}
        When the detector calls a frame a gap frame: the gap contains the
        mid-exposure instant (correction 0), the whole exposure window
        (``+ exposure``) or any part of it (``- exposure``).
    phases_s : (N,) array, optional
        A sub-frame instant of each reversal on the camera clock [s] (e.g. the
        fitted release times); their phases modulo ``T_f`` are tested for
        uniformity (the estimator's assumption).

    Returns
    -------
    GapEstimate
        ``duration = mean(n) T_f + correction``, ``u = T_f s_n / sqrt(N)``.
        When every reversal shows the same count (``s_n = 0``) the SE uses the
        binomial form with the Jeffreys proportion ``0.5/(N+1)``.
    """
    if not frame_period_s > 0:
        raise UserError("must be > 0", field="frame_period_s", value=frame_period_s)
    if detection not in DETECTIONS:
        raise UserError(f"must be one of {sorted(DETECTIONS)}", field="detection", value=detection)
    if not exposure_s >= 0:
        raise UserError("must be >= 0", field="exposure_s", value=exposure_s)
    n = np.asarray(n_gap_frames, dtype=float).ravel()
    T = float(frame_period_s)
    if n.size < 2:
        return GapEstimate("counting", "too_few_events",
                           f"{n.size} reversal(s): the counting estimator needs >= 2 (a single "
                           "reversal at this frame rate only bounds the gap)",
                           n_events=int(n.size), frame_period_s=T)
    corr = DETECTIONS[detection] * exposure_s
    mean = float(n.mean())
    sd = float(n.std(ddof=1))
    note = ""
    if sd == 0:
        p = 0.5 / (n.size + 1)
        sd = math.sqrt(p * (1 - p) * n.size / (n.size - 1))
        note = "; all reversals showed the same count, SE from the Jeffreys proportion"
    u = T * sd / math.sqrt(n.size)
    d = mean * T + corr
    pval = math.nan
    if phases_s is not None:
        ph = np.asarray(phases_s, dtype=float)
        pval = rayleigh_p(2 * math.pi * np.mod(ph[np.isfinite(ph)], T) / T)
        if pval < 0.01:
            note += (f"; WARNING frame phases are not uniform (Rayleigh p = {pval:.2g}): "
                     "the counting estimator may be biased")
    msg = (f"{n.size} reversals, {int(n.sum())} gap frames (p = {(n > 0).mean():.3f}): "
           f"d = {d * 1e6:.1f} +- {u * 1e6:.1f} us ({detection} detection, "
           f"exposure correction {corr * 1e6:+.1f} us){note}")
    return GapEstimate("counting", "ok", msg, duration_s=d, u_duration_s=u, n_events=int(n.size),
                       n_gap_frames=int(n.sum()), frame_period_s=T, exposure_correction_s=corr,
                       phase_p_value=pval)


def pool_fitted(table: pd.DataFrame) -> GapEstimate:
    """Weighted mean of single-reversal fitted gaps (:func:`fitted_gaps`).

    The uncertainty is the inverse-variance standard error, scaled by the
    Birge ratio when the scatter between reversals exceeds the stated
    uncertainties (a real reversal-to-reversal variation).
    """
    d = table["duration_s"].to_numpy(float)
    u = table["u_duration_s"].to_numpy(float)
    if d.size == 0:
        return GapEstimate("fitted", "too_few_events", "no release/engage event pair")
    if d.size == 1 or not np.all(u > 0):
        mean = float(d.mean())
        se = float(u[0]) if d.size == 1 else float(d.std(ddof=1) / math.sqrt(d.size))
    else:
        w = 1 / u ** 2
        mean = float((w * d).sum() / w.sum())
        chi2 = float((w * (d - mean) ** 2).sum()) / (d.size - 1)
        se = math.sqrt(1 / w.sum()) * math.sqrt(max(1.0, chi2))
    return GapEstimate("fitted", "ok",
                       f"{d.size} fitted reversal(s): d = {mean * 1e6:.1f} +- {se * 1e6:.1f} us",
                       duration_s=mean, u_duration_s=se, n_events=int(d.size))
