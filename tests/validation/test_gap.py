"""Reversing gap: simulated intervals, camera view, counting estimator (Monte Carlo)."""

import math

import numpy as np
import pandas as pd
import pytest

from filwind import UserError
from validation._gap import (camera_gaps, count_gap, fitted_gaps, handover_frames, pool_fitted,
                             rayleigh_p, simulated_gaps)

T_F = 250e-6


def contact_table(t, releases, engages, *, speed=4.0):
    """Two vanes alternating (A releases at even handovers); signed gap_m is
    linear in time (slope `speed`) around every contact edge."""
    edges = [-1.0] + [x for pair in zip(releases, engages) for x in pair] + [1.0]
    windows = [(edges[i], edges[i + 1]) for i in range(0, len(edges), 2)]
    rows = []
    for body, mine in (("vane_A", windows[0::2]), ("vane_B", windows[1::2])):
        on = np.array([w[0] for w in mine])[:, None]
        off = np.array([w[1] for w in mine])[:, None]
        inside = (t >= on) & (t <= off)
        depth = np.where(inside, np.minimum(t - on, off - t), -np.minimum(np.abs(t - on),
                                                                          np.abs(t - off)))
        g = -speed * depth.max(0)
        rows.append(pd.DataFrame({"t_s": t, "body": body, "normal_N": 1e4 * np.maximum(-g, 0),
                                  "friction_N": 0.0, "gap_m": g, "s_m": 0.1}))
    return pd.concat(rows, ignore_index=True)


def test_simulated_gap_end_points_from_the_gap_zero_crossing():
    t = np.arange(0, 0.05, 10e-6)
    releases, engages = [0.010003, 0.030007], [0.010214, 0.030219]
    sim = simulated_gaps(contact_table(t, releases, engages))
    tab = sim.table
    assert list(tab["released"]) == ["vane_A", "vane_B"]
    assert list(tab["engaged"]) == ["vane_B", "vane_A"]
    # linear signed gap: crossing interpolation is exact
    assert np.allclose(tab["start_s"], releases, atol=1e-12)
    assert np.allclose(tab["end_s"], engages, atol=1e-12)
    # without gap_m the force threshold crossing is within one output step
    no_gap = simulated_gaps(contact_table(t, releases, engages).drop(columns="gap_m"))
    assert np.allclose(no_gap.table["duration_s"], np.subtract(engages, releases), atol=10e-6)


def test_simulated_gap_bad_tables():
    t = np.arange(0, 0.02, 10e-6)
    tab = contact_table(t, [0.01], [0.0102])
    with pytest.raises(UserError, match="contacts.parquet: normal_N"):
        simulated_gaps(tab.drop(columns="normal_N"), file="contacts.parquet")
    bad = tab.copy()
    bad.loc[5, "normal_N"] = np.nan
    with pytest.raises(UserError, match="NaN"):
        simulated_gaps(bad)
    with pytest.raises(UserError, match="bodies are"):
        simulated_gaps(tab.assign(body="guide"))


def test_camera_model_of_the_gap_matches_threshold_geometry():
    t = np.arange(0, 0.03, 5e-6)
    r, e, v = 0.010, 0.010210, 4.0
    sim = simulated_gaps(contact_table(t, [r], [e], speed=v))
    # clearance is a tent of slope v: exposure-averaged > thr on a shorter set
    thr, exp_s = 0.1e-3, 20e-6
    cam = camera_gaps(sim, exposure_s=exp_s, threshold_m=thr, frame_period_s=T_F)
    d = e - r
    # tent apex v d/2 = 0.42 mm; box-filtered away from the apex, the set is
    # d - 2 thr/v shortened by the filtered apex only (here negligible)
    assert cam["visible_s"].iloc[0] == pytest.approx(d - 2 * thr / v, abs=0.5e-6)
    assert cam["expected_frames"].iloc[0] == pytest.approx(cam["visible_s"].iloc[0] / T_F)


@pytest.mark.parametrize("d, exposure, detection", [(210e-6, 0.0, "centre"),
                                                     (210e-6, 50e-6, "whole"),
                                                     (210e-6, 30e-6, "any"),
                                                     (610e-6, 0.0, "centre")])
def test_counting_estimator_is_unbiased_over_random_frame_phases(d, exposure, detection):
    rng = np.random.default_rng(21)
    n_rev, n_rep = 100, 400
    sign = {"centre": 0, "whole": 1, "any": -1}[detection]
    seen = d - sign * exposure            # length of the set of mid-exposure stamps counted
    estimates, ses = [], []
    for _ in range(n_rep):
        start = rng.uniform(0, T_F, n_rev)           # gap start relative to the frame clock
        # frames at k T_F; count k with start <= k T_F (+/- e/2) <= start + seen
        lo = start + sign * exposure / 2
        counts = np.floor((lo + seen) / T_F) - np.ceil(lo / T_F) + 1
        est = count_gap(counts, frame_period_s=T_F, exposure_s=exposure, detection=detection)
        estimates.append(est.duration_s)
        ses.append(est.u_duration_s)
    estimates = np.array(estimates)
    sd = estimates.std(ddof=1)
    assert abs(estimates.mean() - d) < 3 * sd / math.sqrt(n_rep)
    # the reported SE is the scatter of the estimate (physics.md: ~9 us for N = 100)
    assert np.mean(ses) == pytest.approx(sd, rel=0.15)
    if d < T_F and detection == "centre":
        assert np.mean(ses) == pytest.approx(T_F * math.sqrt(0.84 * 0.16 / n_rev), rel=0.1)


def test_locked_frame_phases_bias_the_count_and_are_flagged():
    # reversals every exactly 80 frames: the phase never changes
    start = np.full(100, 0.3 * T_F) + 80 * T_F * np.arange(100)
    counts = np.floor((start + 210e-6) / T_F) - np.ceil(start / T_F) + 1
    est = count_gap(counts, frame_period_s=T_F, phases_s=start)
    assert est.phase_p_value < 1e-6 and "WARNING" in est.message
    assert abs(est.duration_s - 210e-6) > 30e-6          # biased, as predicted
    rng = np.random.default_rng(3)
    assert rayleigh_p(rng.uniform(0, 2 * math.pi, 200)) > 0.01
    few = count_gap([1], frame_period_s=T_F)
    assert not few and few.status == "too_few_events"


def test_handover_frames_and_fitted_events():
    # footage: A touches, then 0 or 1 gap frames, then B, then back to A
    frames = np.arange(40)
    who = ["A"] * 10 + [None] + ["B"] * 9 + ["A", "B"] + [None] * 0 + ["B"] * 3 + ["A"] * 5 \
        + [None, None] + ["A"] * 3 + [None] + ["B"] * 5
    rows = []
    for f, w in zip(frames, who):
        for vane in ("A", "B"):
            rows.append((f, f * T_F, vane, 0.0, 0.0, 0.0, 0.0, 0.0, w == vane))
    vanes = pd.DataFrame(rows, columns=["frame", "t_s", "vane", "theta_rad", "x_px", "y_px",
                                        "gap_px", "gap_m", "contact"])
    ho = handover_frames(vanes)
    # A->B (1 gap frame), B->A (0), A->B (0), B->A (0), A (bounce, 2 frames) not a handover, A->B (1)
    assert list(zip(ho["released"], ho["engaged"])) == [("A", "B"), ("B", "A"), ("A", "B"),
                                                        ("B", "A"), ("A", "B")]
    assert list(ho["n_gap_frames"]) == [1, 0, 0, 0, 1]
    status = pd.DataFrame({"frame": frames, "t_s": frames * T_F, "status": "ok", "n_points": 1})
    status.loc[10, "status"] = "dropped"
    assert list(handover_frames(vanes, frames=status)["n_gap_frames"]) == [0, 0, 0, 1]
    with pytest.raises(UserError, match="vanes.parquet: contact"):
        handover_frames(vanes.drop(columns="contact"), file="vanes.parquet")

    ev = pd.DataFrame({"vane": ["A", "B", "B", "A"], "kind": ["contact_end", "contact_start", "contact_end", "contact_start"],
                       "t_s": [0.0100, 0.01021, 0.0300, 0.03020],
                       "t_err_s": [3e-6, 4e-6, 3e-6, 4e-6]})
    fg = fitted_gaps(ev)
    assert np.allclose(fg["duration_s"], [210e-6, 200e-6]) and np.allclose(fg["u_duration_s"], 5e-6)
    pooled = pool_fitted(fg)
    # scatter (10 us) exceeds the stated 5 us: Birge-scaled SE = 5 us
    assert pooled.duration_s == pytest.approx(205e-6)
    assert pooled.u_duration_s == pytest.approx(5e-6 / math.sqrt(2) * math.sqrt(2), rel=1e-9)


def test_bounces_of_one_vane_are_not_handover_gaps():
    t = np.arange(0, 0.01, 10e-6)
    # vane A: contact, a 50 us bounce at 3 ms, contact, release at 5 ms; vane B from 5.2 ms
    a_on = (t < 3e-3) | ((t > 3.05e-3) & (t < 5e-3))
    b_on = t > 5.2e-3
    tab = pd.concat([pd.DataFrame({"t_s": t, "body": b, "normal_N": on * 0.5, "friction_N": 0.0})
                     for b, on in (("vane_A1", a_on), ("vane_B2", b_on))], ignore_index=True)
    g = simulated_gaps(tab).table
    assert len(g) == 1 and (g["released"].iloc[0], g["engaged"].iloc[0]) == ("vane_A1", "vane_B2")
    assert g["duration_s"].iloc[0] == pytest.approx(0.2e-3, abs=10e-6)


def test_arriving_vane_touching_before_release_is_no_gap():
    # A and B touch together at one sample, then a free interval, then B: B bounced
    t = np.arange(0, 0.01, 10e-6)
    a_on = t < 5e-3 + 5e-6
    b_on = ((t > 5e-3 - 5e-6) & (t < 5e-3 + 5e-6)) | (t > 5.05e-3)
    tab = pd.concat([pd.DataFrame({"t_s": t, "body": b, "normal_N": on * 0.5})
                     for b, on in (("vane_A1", a_on), ("vane_B1", b_on))], ignore_index=True)
    assert simulated_gaps(tab).table.empty
