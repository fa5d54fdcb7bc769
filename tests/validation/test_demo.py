"""`filwind demo --quick`: the whole chain recovers the known clock offset and gap.

One quick simulation of the embedded reversing scene is filmed with a known
clock offset (1.37 frames), noise (SNR 25), PSF and motion blur, tracked and
validated against itself. A traverse camera films 16 reversals (random frame
phase, rendered from the simulated handover timing through the parametric 2D
vane model) whose gap the tracker's events and the counting estimator recover.
"""

import json

import numpy as np
import pytest

from filwind.cli import main
from validation._cli_demo import DEFAULT_OFFSET_S


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    rc = main(["demo", "--out", str(out), "--quick"])
    return rc, out


@pytest.mark.slow
def test_demo_recovers_the_clock_offset_and_writes_the_report(demo):
    rc, out = demo
    result = json.loads((out / "demo.json").read_text())
    rec = result["recovered"]
    assert rec["alignment_status"] == "ok"
    err = rec["offset_s"] - DEFAULT_OFFSET_S
    # the model is the experiment here: the lag is limited by noise only;
    # stated tolerance: 4 standard uncertainties, and 0.01 frame (2.5 us) absolute
    assert abs(err) < 4 * rec["u_offset_s"] and abs(err) < 2.5e-6
    html = (out / "report" / "report.html").read_text()
    assert "data:image/png;base64," in html
    scores = json.loads((out / "report" / "scores.json").read_text())
    stations = [c for c in scores["comparisons"] if c["name"].startswith("station")]
    assert len(stations) == 3
    # the same run on both sides: residual = tracking error, well below a pixel,
    # before and after the reversal alike (no false handover difference)
    assert all(c["rms_error"] < 0.3 for c in stations)
    if rec["model_reversal_s"] is not None:
        for k in (1, 2, 3):
            assert rec[f"station_{k}_rms_error_after_reversal_px"] < 0.5
    # the handover gap: the validation's extraction agrees with the simulator's own
    # reversal summary (gap 0 or the same length within one output step, 10 us)
    truth = result["truth"]["gap_model_s"] or []
    found = rec["gap_model_s"]
    assert np.allclose(sorted(g for g in truth if g > 0), sorted(found), atol=1e-5)
    assert rc in (0, 1)


@pytest.mark.slow
def test_demo_recovers_the_reversing_gap_from_the_traverse_camera(demo):
    rc, out = demo
    result = json.loads((out / "demo.json").read_text())
    truth, rec = result["truth"]["traverse_gap"], result["recovered"]["traverse_gap"]
    # the truth is the simulation's own gap when it has one (else the paper's default)
    if truth["source"].startswith("experiment"):
        assert truth["gap_s"] == pytest.approx(result["truth"]["gap_experiment_s"][0], abs=1e-5)
    else:
        assert truth["gap_s"] == 2.1e-4
    assert rec["n_reversals"] >= 14                       # of 16 clips, a tracked A->B handover
    # stated tolerances: 3 standard uncertainties of each estimator, as reported
    # fitted events (zero crossings of the fitted gap function): contact to contact
    assert abs(rec["fitted_s"] - truth["gap_s"]) <= 3 * rec["u_fitted_s"]
    # counting (equivalent-time) estimator: the gap as the frames show it (clearance
    # above the detection threshold), the exact value of the rendered scene
    assert abs(rec["counting_s"] - truth["seen_gap_s"]) <= 3 * rec["u_counting_s"]
    # the uncertainties are those of the estimators, not inflated: below a frame period / 5
    assert 0 < rec["u_counting_s"] < 5e-5 and 0 < rec["u_fitted_s"] < 5e-5
    # uniform frame phases (the counting estimator's assumption) not rejected
    assert rec["phase_p_value"] > 0.001
    # the same run on both sides: the V&V 20 statements find no gap difference
    # beyond 3 u_val
    assert len(rec["statements"]) == 2
    assert all(abs(st["E"]) <= 3 * st["u_val"] for st in rec["statements"])
    scores = json.loads((out / "report" / "scores.json").read_text())
    assert {"counting", "fitted"} <= set(scores["gap"])
    assert "traverse camera" in (out / "report" / "report.html").read_text()
