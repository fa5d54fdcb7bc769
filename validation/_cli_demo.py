"""``filwind demo --out DIR [--quick]``: the whole chain on the paper's reversing scene.

1. **Simulate** the embedded reversing scene as the *model*
   (``DIR/sim_model``): the paper's ``data_samples/scenes/paper_reversing.toml``
   (14.2 ms with one reversal near 10.5 ms, a few seconds on 2 cores);
   ``--quick`` (the test size): ``paper_reversing_quick.toml`` (4 ms, one
   reversal at 2.4 ms).
2. **Simulate the experiment**: the same scene with a different vane handover
   (``handover_offset_s`` shifted by ``--handover-shift``), standing in for the
   real machine (``DIR/sim_experiment``). ``--quick`` (the test size) skips
   this run and films the model run itself (shift 0).
3. **Render** synthetic 4000 fps footage of the experiment through a side-view
   camera (``DIR/camera.toml``) with known perturbations: a clock offset
   (``--offset``, simulation time = frame time + offset), shot and read
   noise, PSF blur and motion blur over the exposure (``DIR/synth``; the
   scene file ``DIR/synth_scene.toml`` reproduces it with ``filwind synth``).
4. **Track** the footage (``DIR/track``).
5. **Validate** the model against the tracks and write the report
   (``DIR/report/report.html``), then compare what was recovered with the
   known truth (``DIR/demo.json``). The clock offset is found from the
   frames before the model's reversal (``align_window_s``), where the
   experiment's different handover cannot bias it.
6. **Traverse camera** (:func:`measure_gap`, ``DIR/traverse``): the
   reversing gap. A camera looking along the rotor axis at the traverse
   plane, where the filament's rail point and the blades move in the image
   plane, films ``--gap-clips`` reversals (one clip each, a random frame
   phase per clip); the tracker measures blade angles, clearances and
   contact events; the gap is estimated per reversal from the fitted events
   and pooled, and by the counting (equivalent-time) estimator, against the
   experiment's simulated gap; V&V 20 statements use the model's simulated
   gap as S. **These clips are rendered from the simulated handover timing
   through the parametric vane model** (``tracking.synthetic.ParametricScene``:
   straight blades in a plane, geometry and speed from the resolved scene),
   a 2D idealisation, **not** from the 3D vane geometry. When the
   experiment shows no complete handover the paper's 2.1e-4 s is rendered
   instead and ``demo.json`` names that truth source.

Every stage calls the packages' Python APIs; a simulation whose output
folder is complete for the same scene is reused (an interrupted demo resumes).

Known limit: the side camera looks along the horizontal ``y`` axis at the
plane of the filament, where the filament is tracked well; the vanes, which
turn about vertical axes, appear edge-on as bars, which the tracker's
rotating-blade model cannot measure, so the side footage yields the
trajectories and the clock offset but no gap. The measured gap comes from
the traverse-camera stage, whose footage is idealised (see 6.): it tests
the measurement chain (rendering, blade tracking, contact events, counting
estimator) on the simulated timing, not whether the 3D vanes look like the
parametric ones. The tracker flags contact only at a measured clearance
<= 0, and a filament riding on a blade measures +0.1..0.5 px, so its
``contact`` column starts contact 1-2 frames late (a count from it is
biased long by about 150 us); the demo classifies frames by the measured
clearance against the tracker's 1 px contact band instead, which makes the
count an estimate of the gap *as seen* with that threshold
(:func:`seen_gap`, shorter than contact to contact because vane A's
clearance grows gradually after the release). The fitted events are biased
short for the same reason: the tracker extrapolates A's opening clearance
with a line, so the release comes late (measured -25 us = -1.0 u with the
16 ``--quick`` clips, -47 us = -5.9 u with the default 40 clips of a
1.5 ms gap); the fitted statement's u_D holds the event statistics only.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from filwind import UserError
from filwind._io import read_table, write_json

__all__ = ["configure", "run", "run_demo", "DemoResult", "DEFAULT_OFFSET_S",
           "DEFAULT_HANDOVER_SHIFT_S", "DEFAULT_GAP_S", "GapStage", "measure_gap",
           "handover_truth", "seen_gap"]

#: known clock offset of the rendered footage (1.37 frames)
DEFAULT_OFFSET_S = 1.37 / 4000.0
#: the experiment's vane arrives this much later than the model's [s]
DEFAULT_HANDOVER_SHIFT_S = 1.5e-4

FPS_HZ = 4000.0
#: the demo assumes camera and simulation clocks agree to within this [s]
MAX_LAG_S = 5.0e-4
#: fewest frames before the model's reversal for aligning there only (else: whole record)
MIN_ALIGN_FRAMES = 8


@dataclass(frozen=True)
class DemoResult:
    """What the demo did and how well the chain recovered the known truth.

    Attributes
    ----------
    status : str
        ``"ok"`` (every stage ran and validation succeeded), ``"partial"``
        or ``"failed"``.
    message : str
    report : Path or None
        ``report.html``.
    truth : dict
        Known perturbations and the experiment's simulated gaps.
    recovered : dict
        Offset and gaps as the chain found them, with uncertainties.
    stages_s : dict
        Wall time of each stage [s] (0 when reused).
    """

    status: str
    message: str
    report: Path | None
    truth: dict
    recovered: dict
    stages_s: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status == "ok"

    def __bool__(self) -> bool:
        return self.success


def scene_path(quick: bool) -> Path:
    """The embedded demo scene (repository ``data_samples/scenes``)."""
    import simulator

    name = "paper_reversing_quick.toml" if quick else "paper_reversing.toml"
    path = Path(simulator.__file__).resolve().parents[1] / "data_samples" / "scenes" / name
    if not path.exists():
        raise UserError("demo scene not found (the demo runs from a source checkout)", file=path)
    return path


def _simulate(raw: dict, scene_file: Path, dest: Path, say: Callable[[str], None]) -> float:
    """Run a scene dict into `dest` unless `dest` holds the same finished run; wall [s]."""
    from simulator._outputs import write_outputs
    from simulator._scene import parse_scene, simulate_scene

    scene = parse_scene(raw, file=scene_file)
    done = dest / "summary.json"
    if done.exists():
        old = json.loads(done.read_text())
        if old.get("status") == "finished" and old.get("scene") == json.loads(
                json.dumps(scene.resolved, default=str)):
            say(f"  reusing {dest}")
            return 0.0
    t0 = time.perf_counter()
    run = simulate_scene(scene)
    write_outputs(dest, run.model, run.result, scene.resolved, recorder=run.recorder)
    if run.result.status != "finished":
        raise UserError(f"the demo simulation did not finish: {run.result.message}", file=dest)
    say(f"  {run.result.message}; {run.result.wall_s:.1f} s")
    return time.perf_counter() - t0


def _camera(quick: bool):
    """Side view along +y: image right = world x, image down = world -z."""
    from tracking.calibration import ScaleCalibration

    size = 2.5e-4 if quick else 1.5e-4
    # field of view: x in [-52, 52] mm, z in [0.035, 0.145] m
    width = int(round(0.104 / size))
    height = int(round(0.110 / size))
    cal = ScaleCalibration(pixel_size_m=size, origin_px=(0.052 / size, 0.145 / size),
                           x_axis=(1.0, 0.0, 0.0), y_axis=(0.0, 0.0, -1.0))
    return cal, (height, width)


def _synth_scene(sim_dir: Path, cal_file: Path, shape, *, n_frames: int, offset_s: float,
                 quick: bool, seed: int) -> dict:
    return {
        "camera": {"width_px": shape[1], "height_px": shape[0], "fps_hz": FPS_HZ,
                   "n_frames": n_frames, "t0_s": 0.0, "exposure_s": 2.0e-5,
                   "subsamples": 2 if quick else 4, "psf_sigma_px": 0.8, "bit_depth": 12},
        "photometry": {"background_dn": 400.0, "contrast_dn": 1200.0, "polarity": "bright"},
        "noise": {"snr": 25.0, "seed": seed},
        "simulation": {"folder": sim_dir.name, "calibration": cal_file.name,
                       "time_offset_s": offset_s, "filament_width_px": 3.0, "vane_width_px": 6.0},
        "output": {"format": "tiff"},
    }


def run_demo(out_dir: str | Path, *, quick: bool = False,
             offset_s: float = DEFAULT_OFFSET_S,
             handover_shift_s: float = DEFAULT_HANDOVER_SHIFT_S, seed: int = 1,
             scene: str | Path | None = None, t_end_s: float | None = None,
             work_precision: str | Path | None = None, refine: int = 0,
             gap_clips: int | None = None,
             say: Callable[[str], None] = print) -> DemoResult:
    """Run simulate -> render -> track -> validate and compare with the known truth.

    Parameters
    ----------
    out_dir : path
    quick : bool
        Test size: the quick scene, a coarser camera, fewer blur sub-samples,
        and the model run filmed as the experiment (no second simulation;
        `handover_shift_s` is ignored).
    offset_s : float
        Known clock offset of the footage [s] (t_sim = t_cam + offset).
    handover_shift_s : float
        The experiment's ``handover_offset_s`` minus the model's [s].
    seed : int
        Noise seed of the footage.
    scene : path, optional
        Another scene with a ``[traverse]`` instead of the embedded one.
    t_end_s : float, optional
        Shorten (or lengthen) the simulated interval [s].
    work_precision : path, optional
        ``work_precision.csv`` of ``filwind bench work-precision`` for the
        report's run-time/accuracy section.
    refine : int
        0, 1 or 2 coarser re-runs of the model for u_num (GCI); each costs at
        least as much as the model run (looser tolerances do not make this
        contact-rich scene cheaper).
    gap_clips : int, optional
        Reversals filmed by the traverse camera (default 16 with `quick`,
        else 40); about 1-2 s each.
    say : callable
        Progress lines.

    Returns
    -------
    DemoResult
    """
    from filwind._schema import load_toml
    from tracking import open_footage, save_calibration, synthesize
    from tracking import parse_scene as parse_synth
    from tracking._pipeline import TrackOptions, track, write_track

    from ._gap import simulated_gaps
    from ._report import write_report
    from ._validate import validate

    out = Path(out_dir)
    if gap_clips is None:
        gap_clips = N_CLIPS_QUICK if quick else N_CLIPS
    if not isinstance(gap_clips, int) or gap_clips < 2:
        raise UserError("must be an integer >= 2 (the counting estimator pools reversals)",
                        field="gap_clips", value=gap_clips)
    out.mkdir(parents=True, exist_ok=True)
    stages: dict[str, float] = {}
    path = Path(scene) if scene is not None else scene_path(quick)
    raw = load_toml(path)
    if t_end_s is not None:
        raw["scene"]["t_end_s"] = float(t_end_s)
    if "traverse" not in raw:
        raise UserError("the demo scene has no [traverse]", file=path, field="traverse")

    say(f"1/6 simulating the model ({path.name})")
    stages["simulate_model"] = _simulate(raw, path, out / "sim_model", say)
    if quick:
        handover_shift_s = 0.0
        experiment = out / "sim_model"
        say("2/6 (quick) filming the model run itself as the experiment")
    else:
        experiment = out / "sim_experiment"
        say(f"2/6 simulating the experiment (vane handover {handover_shift_s * 1e6:+.0f} us)")
        exp_raw = json.loads(json.dumps(raw))
        exp_raw["traverse"]["handover_offset_s"] = raw["traverse"].get("handover_offset_s", 0.0) \
            + handover_shift_s
        stages["simulate_experiment"] = _simulate(exp_raw, path, experiment, say)

    say("3/6 rendering footage of the experiment")
    t0 = time.perf_counter()
    cal, shape = _camera(quick)
    cal_file = save_calibration(cal, out / "camera.toml")
    t_end = float(read_table(experiment / "nodes", columns=("t_s",))["t_s"].max())
    n_frames = int(math.floor((t_end - offset_s - 1e-4) * FPS_HZ))
    if n_frames < 8:
        raise UserError(f"the simulated interval ({t_end:.4g} s) leaves {n_frames} frames after "
                        f"the {offset_s:.4g} s offset", field="offset_s", value=offset_s)
    synth_dict = _synth_scene(experiment, cal_file, shape, n_frames=n_frames,
                              offset_s=offset_s, quick=quick, seed=seed)
    import tomli_w

    synth_file = out / "synth_scene.toml"
    synth_file.write_text(tomli_w.dumps(synth_dict))
    synth = synthesize(parse_synth(synth_dict, file=synth_file), out / "synth")
    if synth.status != "ok":
        raise UserError(f"rendering failed: {synth.message}", file=out / "synth")
    stages["render"] = time.perf_counter() - t0
    say(f"  {synth.n_frames} frames {shape[1]}x{shape[0]} px, {stages['render']:.1f} s")

    say("4/6 tracking the footage")
    t0 = time.perf_counter()
    footage = open_footage(synth.footage)
    options = TrackOptions(filament_width_px=3.0, psf_px=0.8)
    result = track(footage, options=options, out_dir=out / "track")
    write_track(result, out / "track", footage=footage, options=options, qa_frames=4)
    footage.close()
    stages["track"] = time.perf_counter() - t0
    say(f"  {result.status}: {result.n_ok}/{result.n_frames} frames, {stages['track']:.1f} s")

    say("5/6 validating the model against the footage")
    t0 = time.perf_counter()
    # align on the approach to the reversal, where the experiment's different
    # handover cannot yet show; compare everything
    window = None
    rev = json.loads((out / "sim_model" / "summary.json").read_text()).get("reversals") or []
    align_note = None
    if rev and not quick:
        window = (0.0, float(rev[0]["time_s"]) - MAX_LAG_S)
        if (window[1] - window[0]) * FPS_HZ < MIN_ALIGN_FRAMES:
            align_note = (f"the model's reversal at {rev[0]['time_s'] * 1e3:.3g} ms leaves fewer "
                          f"than {MIN_ALIGN_FRAMES} frames before it: the offset is aligned on the "
                          "whole record, where the experiment's different handover may bias it")
            say(f"  NOTE {align_note}")
            window = None
        else:
            say(f"  aligning on camera time {window[0]:.4g}..{window[1]:.4g} s (before the reversal)")
    runs = []
    if refine:
        from ._validate import refinement_runs

        runs, note = refinement_runs(out / "sim_model", out / "refinement", levels=refine,
                                     scene=raw, scene_file=path, progress=say)
        say(f"  {note}")
        runs = runs if len(runs) >= 2 else []
    v = validate(out / "sim_model", out / "track", camera=cal, max_lag_s=MAX_LAG_S,
                 align_window_s=window, refinement=runs)
    stages["validate"] = time.perf_counter() - t0

    say(f"6/6 traverse camera: {gap_clips} clips of one reversal each (the reversing gap)")
    t0 = time.perf_counter()
    gap = measure_gap(out, experiment, out / "sim_model", n_clips=gap_clips, seed=seed,
                      quick=quick, say=say)
    stages["gap"] = time.perf_counter() - t0
    say(f"  {gap.status}: {gap.message}; {stages['gap']:.1f} s")
    v = _with_gap(v, gap)
    report = write_report(v, out / "report", title="filwind demo: paper reversing scene",
                          work_precision=work_precision)

    truth: dict[str, Any] = {"offset_s": offset_s, "handover_shift_s": handover_shift_s,
                             "noise_snr": 25.0, "exposure_s": 2.0e-5, "psf_sigma_px": 0.8}
    recovered: dict[str, Any] = {"offset_s": v.alignment.offset_s,
                                 "u_offset_s": v.alignment.u_offset_s,
                                 "alignment_status": v.alignment.status}
    for name, folder in (("experiment", experiment), ("model", out / "sim_model")):
        contacts = folder / "contacts"
        if any(contacts.with_suffix(s).exists() for s in (".parquet", ".csv")):
            g = simulated_gaps(read_table(contacts), file=str(contacts)).table
            recovered[f"gap_{name}_s"] = g["duration_s"].tolist()
            summary = json.loads((folder / "summary.json").read_text())
            truth[f"gap_{name}_s"] = summary.get("reversing_gaps_s")
    for key, est in v.gap_estimates.items():
        recovered[f"gap_{key}_s"] = est.duration_s
        recovered[f"u_gap_{key}_s"] = est.u_duration_s
    # where the model departs from the experiment: station error before/after the reversal
    recovered["model_reversal_s"] = float(rev[0]["time_s"]) if rev else None
    if rev:
        t_rev_cam = v.alignment.to_cam_time(float(rev[0]["time_s"])) if v.alignment else math.nan
        for c in v.comparisons:
            if c.unit == "px" and c.scores is not None:
                e = c.error
                for side, sel in (("before", c.t_cam_s < t_rev_cam), ("after", c.t_cam_s >= t_rev_cam)):
                    ok = sel & np.isfinite(e)
                    recovered[f"{c.name}_rms_error_{side}_reversal_px"] = \
                        float(np.sqrt(np.mean(e[ok] ** 2))) if ok.any() else math.nan
    recovered["statements"] = [{"quantity": s.quantity, "S": s.S, "D": s.D, "E": s.E,
                                "u_val": s.u_val, "resolved": s.resolved} for s in v.statements]
    truth["traverse_gap"] = gap.truth
    recovered["traverse_gap"] = {
        "status": gap.status, "message": gap.message,
        **{f"{k}_s": e.duration_s for k, e in gap.estimates.items()},
        **{f"u_{k}_s": e.u_duration_s for k, e in gap.estimates.items()},
        "n_reversals": gap.estimates["counting"].n_events,
        "phase_p_value": gap.estimates["counting"].phase_p_value,
        "counting_error_s": gap.estimates["counting"].duration_s - gap.truth["gap_s"],
        "seen_counting_error_s": gap.estimates["counting"].duration_s - gap.truth["seen_gap_s"],
        "fitted_error_s": gap.estimates["fitted"].duration_s - gap.truth["gap_s"],
        "statements": [{"quantity": st.quantity, "S": st.S, "D": st.D, "E": st.E,
                        "u_val": st.u_val, "resolved": st.resolved} for st in gap.statement]}
    notes = [v.message] + ([align_note] if align_note else [])
    recovered["align_window_s"] = list(window) if window else None
    c = gap.estimates["counting"]
    f = gap.estimates["fitted"]
    notes.insert(0, f"reversing gap (traverse camera, {gap.truth['n_clips']} reversals, footage "
                    f"rendered through the parametric 2D vane model): fitted "
                    f"{f.duration_s * 1e6:.1f} +- {f.u_duration_s * 1e6:.1f} us (truth "
                    f"{gap.truth['gap_s'] * 1e6:.1f} us, {gap.truth['source']}); counting "
                    f"{c.duration_s * 1e6:.1f} +- {c.u_duration_s * 1e6:.1f} us (truth as seen, "
                    f"clearance > {SEEN_THRESHOLD_PX:g} px: {gap.truth['seen_gap_s'] * 1e6:.1f} us)")
    err = recovered["offset_s"] - offset_s if v.alignment else math.nan
    if v.alignment:
        notes.insert(0, f"offset recovered {recovered['offset_s'] * 1e6:.2f} us (truth "
                        f"{offset_s * 1e6:.2f} us, error {err * 1e6:+.2f} us, u "
                        f"{v.alignment.u_offset_s * 1e6:.2f} us)")
    status = "ok" if (v.status == "ok" and gap.status == "ok") else \
        ("failed" if not v else "partial")
    write_json({"status": status, "truth": truth, "recovered": recovered, "stages_s": stages,
                "message": "; ".join(notes)}, out / "demo.json")
    say(f"report: {report}")
    return DemoResult(status, "; ".join(notes), report, truth, recovered, stages)


# -- traverse camera: the reversing gap ---------------------------------------------------

#: the paper's no-contact gap [s], rendered only when the experiment shows no complete handover
DEFAULT_GAP_S = 2.1e-4
#: clips (one reversal each) of the traverse camera: --quick / default
N_CLIPS_QUICK = 16
N_CLIPS = 40
#: object-side pixel size of the traverse camera [m]
TRAVERSE_PIXEL_M = 1.0e-4
#: largest blade tip radius filmed at full size [px] (see :func:`_traverse_geometry`)
TIP_RADIUS_MAX_PX = 250.0
#: frames before the release and after the catch in each clip
_PRE_FRAMES, _POST_FRAMES = 6, 7


def handover_truth(folder: Path) -> tuple[float | None, float | None, str]:
    """The first complete handover gap of a simulation folder (zero force of every vane).

    Returns ``(gap_s, release_s, message)``; ``gap_s`` is None when the run
    shows no complete gap (no contacts table, or no release followed by an
    engagement within the simulated interval).
    """
    from ._gap import simulated_gaps

    contacts = folder / "contacts"
    if not any(contacts.with_suffix(s).exists() for s in (".parquet", ".csv")):
        return None, None, f"no contacts table in {folder}"
    g = simulated_gaps(read_table(contacts), file=str(contacts)).table
    g = g[g["duration_s"] > 0]
    if not len(g):
        return None, None, f"{folder.name}: no complete handover gap in the simulated interval"
    row = g.iloc[0]
    return (float(row["duration_s"]), float(row["start_s"]),
            f"{folder.name}: gap {row['duration_s'] * 1e6:.1f} us ({row['released']} -> "
            f"{row['engaged']} at {row['start_s'] * 1e3:.3f} ms)")


def _traverse_geometry(summary: dict) -> dict:
    """Rotor geometry of the resolved scene, in traverse-camera pixels.

    Pivot distance from the path ``d``, blade hub/tip radii, and the angular
    speed ``omega = v_t d / r_tip^2`` at which a straight blade's tip corner
    moves the rail point at the traverse speed ``v_t`` at the release.

    A rotor whose tip radius exceeds :data:`TIP_RADIUS_MAX_PX` is filmed as
    a geometrically similar smaller rotor (``rotor_scale`` < 1: same ``d/r``
    ratios and traverse speed, proportionally faster ``omega``). The clips
    test the timing chain, and at full size a 160 px clip shows too little
    of a large rotor's blades for the tracker's pose fit, while the retiring
    blade of a slow rotor stays in the catching filament's way in this
    one-plane 2D model.
    """
    tr = summary.get("scene", {}).get("traverse", {}) or {}
    geo = summary.get("traverse", {}) or {}
    v_t = float(tr.get("traverse_speed_m_s", 4.267))
    rotor = (geo.get("rotors") or {}).get("A") or {}
    path_y = float(geo.get("path_y_m", 0.0))
    d = abs(float(rotor["pivot_m"][1]) - path_y) if "pivot_m" in rotor else 0.017
    uw = rotor.get("blade_outline_uw_m") or geo.get("blade_outline_uw_m") or [[0.005, 0.0], [0.021, 0.0]]
    hub, tip = float(uw[0][0]), float(uw[-1][0])
    if not (0 < d < tip and hub < d):
        raise UserError("the rotor geometry cannot carry the filament across the path in the "
                        "parametric vane model (needs hub < pivot distance < tip)",
                        field="traverse.hub_radius_m", value=(hub, d, tip))
    s = TRAVERSE_PIXEL_M
    scale = min(1.0, TIP_RADIUS_MAX_PX * s / tip)
    d, hub, tip = d * scale, hub * scale, tip * scale
    return {"speed_px_s": v_t / s, "speed_m_s": v_t, "d_px": d / s, "hub_px": hub / s,
            "tip_px": tip / s, "omega_rad_s": v_t * d / tip ** 2, "rotor_scale": scale}


def _clip_scene(gap_s: float, geo: dict, *, phase: float, seed: int, quick: bool) -> dict:
    """A parametric handover scene (``filwind synth``) of one reversal with gap `gap_s`."""
    T = 1.0 / FPS_HZ
    rail, d = 60.0, geo["d_px"]
    x_rel = 95.0
    x_catch = x_rel + geo["speed_px_s"] * gap_s
    width = int(max(160, math.ceil(x_catch + 35.0)))
    release_s = (_PRE_FRAMES + 0.5) * T
    n_frames = _PRE_FRAMES + int(math.ceil(gap_s / T)) + _POST_FRAMES
    blade = {"hub_px": geo["hub_px"], "tip_px": geo["tip_px"], "half_width_px": 3.0,
             "tip_bevel_px": 0.05 * geo["tip_px"]}
    dx_tip = math.sqrt(geo["tip_px"] ** 2 - d ** 2)
    return {
        "camera": {"width_px": width, "height_px": 160, "fps_hz": FPS_HZ, "n_frames": n_frames,
                   "t0_s": release_s - (_PRE_FRAMES + 0.5) * T + phase * T, "exposure_s": 2.0e-5,
                   "subsamples": 2 if quick else 4, "psf_sigma_px": 0.8, "bit_depth": 12,
                   "pixel_size_m": TRAVERSE_PIXEL_M},
        "photometry": {"background_dn": 400.0, "contrast_dn": 1200.0, "polarity": "bright",
                       "vane_contrast_dn": 600.0},
        "noise": {"snr": 25.0, "seed": seed},
        "filament": {"width_px": 3.0, "guide_px": [x_rel, -400.0], "rail_y_px": rail,
                     "bottom_y_px": 400.0, "bottom_follow": 0.5, "bend_px": 12.0},
        "traverse": {"release_s": release_s, "no_contact_s": gap_s, "profile": "vanes"},
        "vane": [{"pivot_px": [x_rel - dx_tip, rail + d], "omega_rad_s": geo["omega_rad_s"], **blade},
                 {"pivot_px": [x_catch - 0.28 * d, rail + d], "omega_rad_s": -geo["omega_rad_s"],
                  **blade}],
        "output": {"format": "tiff"},
    }


def seen_gap(gap_s: float, geo: dict, *, threshold_px: float) -> float:
    """Duration [s] in which every vane's clearance exceeds `threshold_px` in the clip scene.

    The like-for-like truth of the counting estimator with that detection
    rule: after vane A's tip releases the filament its clearance grows
    gradually (about quadratically), so a frame is *seen* as a gap frame
    only once the clearance passes the threshold; vane B closes fast. Exact
    (bisection on :class:`tracking.synthetic.ParametricScene`), at the
    mid-exposure instant (exposure 20 us, centre detection).
    """
    from scipy.optimize import brentq

    from tracking import parse_scene as parse_synth
    from tracking.synthetic import parametric_scene

    scene = parametric_scene(parse_synth(_clip_scene(gap_s, geo, phase=0.0, seed=0, quick=True)))
    a, b = scene.vanes
    t_r, t_c = scene.t_release, scene.t_catch

    def gap_of(vane, t):
        return scene._edge_gap(vane, t, scene.rail_x(t))[0] - threshold_px

    if threshold_px <= 0:
        return t_c - t_r
    if gap_of(a, t_c) <= 0 or gap_of(b, t_r) <= 0:
        return 0.0
    t_a = brentq(lambda t: gap_of(a, t), t_r, t_c, xtol=1e-10)
    t_b = brentq(lambda t: gap_of(b, t), t_r, t_c, xtol=1e-10)
    return max(t_b - t_a, 0.0)


#: a frame shows the gap when every vane's measured clearance exceeds this [px]: the
#: tracker's contact band (TrackOptions.contact_band_px), applied without hysteresis
SEEN_THRESHOLD_PX = 1.0


@dataclass(frozen=True)
class GapStage:
    """What the traverse-camera stage measured (see :func:`measure_gap`).

    Attributes
    ----------
    status, message : str
        ``"ok"``, ``"partial"`` (some clips without a tracked handover, or no
        model gap for S) or ``"failed"``.
    truth : dict
        ``gap_s`` rendered, ``source`` (``"experiment simulation"`` or
        ``"default (paper)"``), model gap, geometry.
    footage : DataFrame
        One row per clip: frame phase, gap frames (tracked and in the
        rendering's truth), fitted release/engage.
    estimates : dict of str -> GapEstimate
        ``"counting"`` and ``"fitted"``.
    statement : tuple of ValidationStatement
        V&V 20 for the gap: contact to contact (fitted events; S = the
        model's zero-force gap) and as seen (counting; S = the model's gap
        through the same detection rule), empty without a model gap.
    """

    status: str
    message: str
    truth: dict
    footage: Any
    estimates: dict
    statement: tuple = ()


def measure_gap(out: Path, experiment: Path, model: Path, *, n_clips: int, seed: int,
                quick: bool, say: Callable[[str], None] = print) -> GapStage:
    """Render, track and measure the reversing gap through a traverse camera.

    The traverse camera looks along the rotor axis at the traverse plane:
    the filament's rail point and the blades move in the image plane, the
    geometry of :class:`tracking.synthetic.ParametricScene` (profile
    ``"vanes"``), which the tracker's rotating-blade model measures. Each clip
    shows one reversal: vane A releases the filament, it flies free for the
    experiment's simulated gap, vane B catches it. The footage is rendered
    from the simulated handover *timing* through this parametric 2D vane
    model, not from the 3D vane geometry of the simulation (rotor pivot
    distance, blade radii and traverse speed are taken from the resolved
    scene; the blades are straight, 0.6 mm wide, the filament a smooth 2D
    curve through its rail point). Each clip has its own frame phase, drawn
    from ``default_rng(seed)``, so the counting (equivalent-time) estimator
    of physics.md 3.4 applies: ``d = mean(n) T_f`` over the clips.

    Parameters
    ----------
    out : Path
        Receives ``traverse/clip_NN/{footage,truth}``, ``traverse/track/clip_NN``
        and ``traverse/gap.csv``.
    experiment, model : Path
        Simulation folders: the experiment's gap is rendered (the truth), the
        model's is S of the V&V 20 statement.
    n_clips : int
        Reversals filmed (>= 2).
    seed : int
    quick : bool
        Two blur sub-samples per exposure instead of four.
    """
    import pandas as pd

    from tracking import open_footage
    from tracking import parse_scene as parse_synth
    from tracking import synthesize
    from tracking._cli_track import load_blades
    from tracking._pipeline import TrackOptions, track, write_track

    from ._gap import count_gap, fitted_gaps, handover_frames, pool_fitted
    from ._uncertainty import validation_statement

    if n_clips < 2:
        raise UserError("the counting estimator needs >= 2 reversals", field="gap_clips", value=n_clips)
    gap_exp, t_rel_exp, msg_exp = handover_truth(experiment)
    gap_mod, _, msg_mod = handover_truth(model)
    notes = []
    if gap_exp is None:
        truth_gap, source = DEFAULT_GAP_S, "default (paper 2.1e-4 s)"
        notes.append(f"{msg_exp}: the traverse footage is rendered with the paper's "
                     f"{DEFAULT_GAP_S * 1e6:.0f} us gap instead (truth source: default)")
        say(f"  NOTE {notes[-1]}")
    else:
        truth_gap, source = gap_exp, "experiment simulation (zero vane contact force)"
    summary = json.loads((experiment / "summary.json").read_text())
    geo = _traverse_geometry(summary)
    truth = {"gap_s": truth_gap, "source": source, "experiment": msg_exp,
             "seen_gap_s": seen_gap(truth_gap, geo, threshold_px=SEEN_THRESHOLD_PX),
             "seen_threshold_px": SEEN_THRESHOLD_PX,
             "gap_model_s": gap_mod, "model": msg_mod, "n_clips": n_clips,
             "pixel_size_m": TRAVERSE_PIXEL_M, "exposure_s": 2.0e-5, "frame_period_s": 1 / FPS_HZ,
             "geometry": geo, "rendering": "parametric 2D vane model (tracking.synthetic."
             "ParametricScene) driven by the simulated handover timing, not the 3D vanes"}
    rng = np.random.default_rng(seed)
    base = out / "traverse"
    rows, fits = [], []
    options = None
    for i in range(n_clips):
        phase, clip_seed = float(rng.uniform()), int(rng.integers(2 ** 31))
        scene = _clip_scene(truth_gap, geo, phase=phase, seed=clip_seed, quick=quick)
        clip = base / f"clip_{i:02d}"
        synth = synthesize(parse_synth(scene), clip)
        if synth.status != "ok":
            raise UserError(f"rendering traverse clip {i} failed: {synth.message}", file=clip)
        blades, rail = load_blades(clip / "truth" / "summary.json")
        options = TrackOptions(filament_width_px=3.0, psf_px=0.8, blades=blades, rail_y_px=rail)
        footage = open_footage(synth.footage)
        res = track(footage, options=options, out_dir=base / "track" / clip.name)
        write_track(res, base / "track" / clip.name, footage=footage, options=options,
                    qa_frames=0)
        footage.close()
        tv = read_table(clip / "truth" / "vanes")
        n_true = int((tv.groupby("frame")["gap_px"].min() > SEEN_THRESHOLD_PX).sum())
        vanes = res.vanes
        if len(vanes):
            g = vanes["gap_px"].to_numpy(float)
            vanes = vanes.assign(contact=np.where(np.isfinite(g), g <= SEEN_THRESHOLD_PX,
                                                  vanes["contact"].to_numpy(bool)))
        ho = handover_frames(vanes, frames=res.frames) if len(vanes) else pd.DataFrame()
        ho = ho[(ho["released"] == 0) & (ho["engaged"] == 1)] if len(ho) else ho
        fg = fitted_gaps(res.events) if len(res.events) else pd.DataFrame()
        fg = fg[(fg["released"] == 0) & (fg["engaged"] == 1)] if len(fg) else fg
        row = {"clip": i, "frame_phase": phase, "n_gap_frames_truth": n_true,
               "n_gap_frames": int(ho["n_gap_frames"].iloc[0]) if len(ho) == 1 else -1,
               "t_last_contact_s": float(ho["t_last_contact_s"].iloc[0]) if len(ho) == 1 else math.nan,
               "t_first_contact_s": float(ho["t_first_contact_s"].iloc[0]) if len(ho) == 1 else math.nan,
               "fitted_duration_s": math.nan, "fitted_u_s": math.nan,
               "t_release_s": math.nan,  # fitted, from the clip's first frame
               "release_s_truth": scene["traverse"]["release_s"]}
        if len(fg) == 1:
            row.update(fitted_duration_s=float(fg["duration_s"].iloc[0]),
                       fitted_u_s=float(fg["u_duration_s"].iloc[0]),
                       t_release_s=float(fg["t_release_s"].iloc[0]) - scene["camera"]["t0_s"])
            fits.append(fg)
        rows.append(row)
    table = pd.DataFrame(rows)
    from filwind._io import write_table

    write_table(table, base / "gap", fmt="csv")
    good = table[table["n_gap_frames"] >= 0]
    if len(good) < len(table):
        notes.append(f"{len(table) - len(good)} of {len(table)} clips without one tracked A->B "
                     "handover (left out of the count)")
    estimates = {
        "counting": count_gap(good["n_gap_frames"].to_numpy(), frame_period_s=1 / FPS_HZ,
                              exposure_s=2.0e-5, detection="centre",
                              phases_s=good["t_release_s"].to_numpy(float)),
        "fitted": pool_fitted(pd.concat(fits)) if fits else pool_fitted(pd.DataFrame(
            columns=["duration_s", "u_duration_s"])),
    }
    statements = []
    est, fit = estimates["counting"], estimates["fitted"]
    src = {"u_num": "not evaluated (no refinement runs given)",
           "u_input": "not evaluated (no input-parameter study given)"}
    if gap_mod is not None:
        truth["seen_gap_model_s"] = seen_gap(gap_mod, geo, threshold_px=SEEN_THRESHOLD_PX)
        if fit:
            statements.append(validation_statement(
                gap_mod, fit.duration_s, u_num=0.0, u_input=0.0, u_D=fit.u_duration_s, k=2.0,
                quantity="reversing gap, contact to contact (traverse camera, fitted events)",
                unit="s", sources={**src, "u_D": f"pooled fitted events of {fit.n_events} "
                                   "reversals (Birge-scaled)"}))
        if est:
            statements.append(validation_statement(
                truth["seen_gap_model_s"], est.duration_s, u_num=0.0, u_input=0.0,
                u_D=est.u_duration_s, k=2.0,
                quantity=f"reversing gap seen by the traverse camera (counting, clearance > "
                         f"{SEEN_THRESHOLD_PX:g} px)", unit="s",
                sources={**src, "u_D": f"counting estimator SE over {est.n_events} reversals "
                                       "with random frame phase"}))
    else:
        notes.append(f"{msg_mod}: no V&V 20 gap statement (no S)")
    statement = tuple(statements)
    status = "ok" if (est and fit and len(statements) == 2 and len(good) == len(table)) else \
        ("failed" if not (est or fit) else "partial")
    msg = "; ".join([f"counting: {est.message}", f"fitted: {estimates['fitted'].message}"] + notes)
    return GapStage(status, msg, truth, table, estimates, statement)


def _with_gap(v, gap: GapStage):
    """The validation with the traverse camera's gap estimates and statement (for the report)."""
    import dataclasses

    if not (gap.estimates["counting"] or gap.estimates["fitted"]):
        return v
    statements = tuple(v.statements) + tuple(gap.statement)
    note = "no V&V 20 gap statement (needs simulated contacts and tracked vanes)"
    msg = "; ".join(p for p in v.message.split("; ") if p != note or not gap.statement)
    failed = any(c.status in ("failed", "partial") for c in v.comparisons)
    status = v.status
    if v.status == "partial" and gap.statement and not failed and note in v.message:
        status = "ok"
    msg += f"; reversing gap measured by the traverse camera ({gap.status}): {gap.message}"
    return dataclasses.replace(v, status=status, message=msg, gap_footage=gap.footage,
                               gap_estimates=dict(gap.estimates), statements=statements)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--quick", action="store_true",
                        help="test size: the quick scene, coarse camera, one simulation "
                             "(the model filmed)")
    parser.add_argument("--offset", type=float, default=DEFAULT_OFFSET_S, metavar="S",
                        help="known clock offset of the rendered footage [s]")
    parser.add_argument("--handover-shift", type=float, default=DEFAULT_HANDOVER_SHIFT_S,
                        metavar="S", help="experiment's vane handover minus the model's [s]")
    parser.add_argument("--seed", type=int, default=1, help="noise seed of the footage")
    parser.add_argument("--scene", default=None, help="another scene TOML with a [traverse]")
    parser.add_argument("--t-end", type=float, default=None, metavar="S",
                        help="override the simulated interval [s]")
    parser.add_argument("--work-precision", default=None, metavar="CSV",
                        help="work_precision.csv (filwind bench work-precision) for the report")
    parser.add_argument("--refine", type=int, choices=(0, 1, 2), default=0,
                        help="coarser re-runs of the model for u_num (each as costly as the model)")
    parser.add_argument("--gap-clips", type=int, default=None, metavar="N",
                        help=f"reversals filmed by the traverse camera (default {N_CLIPS_QUICK} "
                             f"with --quick, else {N_CLIPS})")


def run(args: argparse.Namespace) -> int:
    res = run_demo(args.out, quick=args.quick, offset_s=args.offset,
                   handover_shift_s=args.handover_shift, seed=args.seed, scene=args.scene,
                   t_end_s=args.t_end, work_precision=args.work_precision, refine=args.refine,
                   gap_clips=args.gap_clips)
    print(f"{res.status}: {res.message}")
    return 0 if res else 1
