"""``filwind validate --sim DIR --track DIR --out DIR [--camera camera.toml]``.

Aligns a ``filwind simulate`` folder with a ``filwind track`` folder, applies
the camera to the simulation, scores every compared quantity, states V&V 20
for the reversing gap, and writes ``report.html``, ``scores.json`` and CSV
tables into ``--out``. ``--inputs --scene FILE`` adds u_input from runs at
x +- u of every parameter the scene marks ``[uncertain]`` (2 runs per
parameter into ``OUT/input_runs``, reused when finished);
``--input-samples N --scene FILE`` from N Monte Carlo runs instead (into
``OUT/input_samples``, reused when finished, ``--seed``). Exit codes: 0
validated; 1 the comparison could not be
made (e.g. the clocks cannot be aligned; the report says why); 2 bad input.

The camera file is a fiducial file (``[fiducials]`` with ``world_m`` and
``image_px``) or a tracking calibration (``kind = ...``), see
:func:`validation.load_camera`. Without ``--camera`` the footage calibration
recorded in the tracking folder's ``summary.json`` is used; that assumes its
world frame is the simulation's.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from filwind import UserError
from filwind._io import read_json

__all__ = ["configure", "run"]


def configure(parser: argparse.ArgumentParser) -> None:
    from ._align import ALIGNERS
    from ._gap import DETECTIONS

    parser.add_argument("--sim", required=True, help="filwind simulate output folder")
    parser.add_argument("--track", required=True, help="filwind track output folder")
    parser.add_argument("--out", required=True, help="report folder")
    parser.add_argument("--camera", help="fiducial TOML or tracking calibration (default: the "
                        "footage calibration in TRACK/summary.json)")
    parser.add_argument("--align", choices=sorted(ALIGNERS), default="xcorr",
                        help="alignment used (the others are reported as cross-checks)")
    parser.add_argument("--max-lag", type=float, default=None, metavar="S",
                        help="bound on the clock offset [s]; below half the reversal period")
    parser.add_argument("--align-window", type=float, nargs=2, default=None, metavar=("T0", "T1"),
                        help="align on the frames in this camera-time window [s] only")
    parser.add_argument("--tension", default=None, metavar="TABLE",
                        help="measured tension (t_s on the camera clock, tension_N)")
    parser.add_argument("--tension-station", type=float, default=None, metavar="S_M",
                        help="mesh station s_m of the tensiometer [m]")
    parser.add_argument("--threshold-px", type=float, default=0.0,
                        help="clearance the tracker needs to call a frame a gap frame [px]")
    parser.add_argument("--detection", choices=sorted(DETECTIONS), default="centre",
                        help="gap-frame rule for the exposure correction of the counting estimator")
    parser.add_argument("--exposure", type=float, default=None, metavar="S",
                        help="exposure time [s] (default: footage metadata)")
    parser.add_argument("--fps", type=float, default=None, help="frame rate [Hz] (default: metadata)")
    parser.add_argument("--refine", type=int, choices=(1, 2), default=0, metavar="LEVELS",
                        help="re-run the scene at 1 or 2 coarser time resolutions for u_num (GCI)")
    parser.add_argument("--inputs", action="store_true",
                        help="u_input from runs at x +- u of every parameter --scene marks "
                        "[uncertain] (2 runs per parameter, into OUT/input_runs; resumable)")
    parser.add_argument("--input-samples", type=int, default=0, metavar="N",
                        help="u_input by Monte Carlo instead: N runs with every [uncertain] "
                        "parameter of --scene drawn from its distribution (normal, uniform or "
                        "lognormal, [uncertain] ... distribution; into "
                        "OUT/input_samples; resumable, extendable)")
    parser.add_argument("--seed", type=int, default=0,
                        help="random seed of --input-samples (default 0)")
    parser.add_argument("--scene", default=None,
                        help="scene TOML of --sim (for --refine, default its resolved summary; "
                        "required with --inputs and --input-samples)")
    parser.add_argument("--work-precision", default=None, metavar="CSV",
                        help="work-precision CSV to show what run time buys what accuracy")


def _footage_calibration(summary: Path):
    from tracking.calibration import CALIBRATIONS

    cal = None
    if summary.exists():
        cal = (read_json(summary).get("footage") or {}).get("calibration")
    if not isinstance(cal, dict) or cal.get("kind") not in CALIBRATIONS:
        raise UserError("no footage calibration recorded; give --camera", file=summary,
                        field="footage.calibration")
    return CALIBRATIONS[cal["kind"]].from_dict(cal, file=summary)


def _check_input_flags(args: argparse.Namespace) -> None:
    """Refuse contradictory input-study options before anything runs."""
    if not (args.inputs or args.input_samples):
        return
    if args.inputs and args.input_samples:
        raise UserError("give either --inputs (central differences) or --input-samples "
                        "(Monte Carlo), not both", field="--input-samples",
                        value=args.input_samples)
    if args.input_samples < 0 or args.input_samples == 1:
        raise UserError("must be >= 2 runs", field="--input-samples", value=args.input_samples)
    if not args.scene:
        flag = "--inputs" if args.inputs else "--input-samples"
        raise UserError(f"{flag} needs --scene (the scene file with [uncertain])",
                        field="--scene")


def _input_study(args: argparse.Namespace):
    """The input-parameter runs that --inputs or --input-samples ask for (or none)."""
    from ._inputs import input_runs, input_samples

    if not (args.inputs or args.input_samples):
        return []
    if args.inputs:
        inputs = input_runs(args.scene, args.out, progress=print)
        failed = [f"input runs of {r.key} failed: {r.message}" for r in inputs
                  if r.status != "finished"]
    else:
        inputs = input_samples(args.scene, args.out, n_samples=args.input_samples,
                               seed=args.seed, progress=print)
        failed = [f"input sample {j} failed: {m}" for j, (st, m) in
                  enumerate(zip(inputs.status, inputs.messages)) if st != "finished"]
    if not (inputs.keys if args.input_samples else inputs):
        print(f"{args.scene} marks no [uncertain] parameters: u_input not evaluated")
    for line in failed:
        print(line)
    return inputs


def run(args: argparse.Namespace) -> int:
    from ._camera import load_camera
    from ._report import write_report
    from ._validate import refinement_runs, validate

    _check_input_flags(args)
    if args.camera:
        if not Path(args.camera).exists():
            raise UserError("camera file not found", file=args.camera)
        camera = load_camera(args.camera)
    else:
        camera = _footage_calibration(Path(args.track) / "summary.json")
    runs = []
    if args.refine:
        runs, note = refinement_runs(args.sim, Path(args.out) / "refinement", levels=args.refine,
                                     scene=args.scene, progress=print)
        print(note)
        if len(runs) < 2:
            runs = []
    inputs = _input_study(args)
    v = validate(args.sim, args.track, camera=camera, align=args.align, max_lag_s=args.max_lag,
                 threshold_px=args.threshold_px, detection=args.detection,
                 exposure_s=args.exposure, fps_hz=args.fps, refinement=runs,
                 align_window_s=args.align_window, tension_file=args.tension,
                 tension_station_m=args.tension_station, inputs=inputs)
    path = write_report(v, args.out, work_precision=args.work_precision)
    a = v.alignment
    print(f"{v.status}: offset {a.offset_s * 1e6:.2f} +- {a.u_offset_s * 1e6:.2f} us ({a.method})")
    for s in v.statements:
        print(f"  {s.quantity}: S = {s.S:.5g} {s.unit}, D = {s.D:.5g} {s.unit}, "
              f"E = {s.E:+.3g} +- {s.k * s.u_val:.2g} {s.unit} (k = {s.k:g})")
    print(f"report: {path}")
    return 0 if v else 1
