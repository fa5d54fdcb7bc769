"""``filwind demo --out DIR [--quick]``: the whole chain on the paper's reversing scene.

1. **Simulate** the embedded reversing scene as the *model*
   (``DIR/sim_model``): ``data_samples/scenes/paper_reversing_quick.toml``
   (one reversal in 3.5 ms, about a minute on 2 cores); ``--full``: the
   paper's own ``paper_reversing.toml`` (14.2 ms, several minutes per run).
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

Every stage calls the packages' Python APIs; a simulation whose output
folder is complete for the same scene is reused (an interrupted demo resumes).

Known limit: the camera looks along the horizontal ``y`` axis at the plane of
the filament (side view), where the filament is tracked well; the vanes,
which turn about vertical axes, appear edge-on as bars, which the tracker's
rotating-blade model cannot measure. The footage therefore yields no vane
tracks and no measured reversing gap; the demo reports the simulated gaps
(model and experiment, checked against the simulator's own reversal
summary) and the station trajectories, where the handover difference shows
as a localised error.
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
           "DEFAULT_HANDOVER_SHIFT_S"]

#: known clock offset of the rendered footage (1.37 frames)
DEFAULT_OFFSET_S = 1.37 / 4000.0
#: the experiment's vane arrives this much later than the model's [s]
DEFAULT_HANDOVER_SHIFT_S = 1.5e-4

FPS_HZ = 4000.0
#: the demo assumes camera and simulation clocks agree to within this [s]
MAX_LAG_S = 5.0e-4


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


def scene_path(full: bool) -> Path:
    """The embedded demo scene (repository ``data_samples/scenes``)."""
    import simulator

    name = "paper_reversing.toml" if full else "paper_reversing_quick.toml"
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


def run_demo(out_dir: str | Path, *, quick: bool = False, full: bool = False,
             offset_s: float = DEFAULT_OFFSET_S,
             handover_shift_s: float = DEFAULT_HANDOVER_SHIFT_S, seed: int = 1,
             scene: str | Path | None = None, t_end_s: float | None = None,
             work_precision: str | Path | None = None, refine: int = 0,
             say: Callable[[str], None] = print) -> DemoResult:
    """Run simulate -> render -> track -> validate and compare with the known truth.

    Parameters
    ----------
    out_dir : path
    quick : bool
        Test size: a coarser camera, fewer blur sub-samples, and the model
        run filmed as the experiment (no second simulation; `handover_shift_s`
        is ignored).
    full : bool
        The paper's full scene instead of the quick variant.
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
    out.mkdir(parents=True, exist_ok=True)
    stages: dict[str, float] = {}
    if quick and full:
        raise UserError("give --quick or --full, not both", field="quick")
    path = Path(scene) if scene is not None else scene_path(full)
    raw = load_toml(path)
    if t_end_s is not None:
        raw["scene"]["t_end_s"] = float(t_end_s)
    if "traverse" not in raw:
        raise UserError("the demo scene has no [traverse]", file=path, field="traverse")

    say(f"1/5 simulating the model ({path.name})")
    stages["simulate_model"] = _simulate(raw, path, out / "sim_model", say)
    if quick:
        handover_shift_s = 0.0
        experiment = out / "sim_model"
        say("2/5 (quick) filming the model run itself as the experiment")
    else:
        experiment = out / "sim_experiment"
        say(f"2/5 simulating the experiment (vane handover {handover_shift_s * 1e6:+.0f} us)")
        exp_raw = json.loads(json.dumps(raw))
        exp_raw["traverse"]["handover_offset_s"] = raw["traverse"].get("handover_offset_s", 0.0) \
            + handover_shift_s
        stages["simulate_experiment"] = _simulate(exp_raw, path, experiment, say)

    say("3/5 rendering footage of the experiment")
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

    say("4/5 tracking the footage")
    t0 = time.perf_counter()
    footage = open_footage(synth.footage)
    options = TrackOptions(filament_width_px=3.0, psf_px=0.8)
    result = track(footage, options=options, out_dir=out / "track")
    write_track(result, out / "track", footage=footage, options=options, qa_frames=4)
    footage.close()
    stages["track"] = time.perf_counter() - t0
    say(f"  {result.status}: {result.n_ok}/{result.n_frames} frames, {stages['track']:.1f} s")

    say("5/5 validating the model against the footage")
    t0 = time.perf_counter()
    # align on the approach to the reversal, where the experiment's different
    # handover cannot yet show; compare everything
    window = None
    rev = json.loads((out / "sim_model" / "summary.json").read_text()).get("reversals") or []
    if rev and not quick:
        window = (0.0, float(rev[0]["time_s"]) - MAX_LAG_S)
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
    report = write_report(v, out / "report", title="filwind demo: paper reversing scene",
                          work_precision=work_precision)
    stages["validate"] = time.perf_counter() - t0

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
    notes = [v.message]
    err = recovered["offset_s"] - offset_s if v.alignment else math.nan
    if v.alignment:
        notes.insert(0, f"offset recovered {recovered['offset_s'] * 1e6:.2f} us (truth "
                        f"{offset_s * 1e6:.2f} us, error {err * 1e6:+.2f} us, u "
                        f"{v.alignment.u_offset_s * 1e6:.2f} us)")
    status = "ok" if v.status == "ok" else ("failed" if not v else "partial")
    write_json({"status": status, "truth": truth, "recovered": recovered, "stages_s": stages,
                "message": "; ".join(notes)}, out / "demo.json")
    say(f"report: {report}")
    return DemoResult(status, "; ".join(notes), report, truth, recovered, stages)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--quick", action="store_true",
                        help="test size: coarse camera, one simulation (the model filmed)")
    parser.add_argument("--full", action="store_true",
                        help="the paper's full 14.2 ms scene (several minutes per simulation)")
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


def run(args: argparse.Namespace) -> int:
    res = run_demo(args.out, quick=args.quick, full=args.full, offset_s=args.offset,
                   handover_shift_s=args.handover_shift, seed=args.seed, scene=args.scene,
                   t_end_s=args.t_end, work_precision=args.work_precision, refine=args.refine)
    print(f"{res.status}: {res.message}")
    return 0 if res else 1
