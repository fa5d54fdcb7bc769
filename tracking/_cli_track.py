"""``filwind track FOLDER... --out DIR``: track footage folders, resumably.

Each footage goes to its own subfolder ``DIR/<footage name>/`` with
``centreline.parquet``, ``vanes.parquet``, ``frames.parquet``,
``events.parquet``, ``summary.json`` and ``qa/`` pictures. A footage whose
``summary.json`` says it finished with the same options is skipped; an
interrupted one resumes from its persisted chunks. Exit code 0 when every
footage finished ``ok``, 1 when any is ``partial``/``failed``, 2 for a user
error (bad option, unreadable vane file, missing folder).

Vane file (``--vanes FILE``): TOML with one ``[[vane]]`` table per blade, or
JSON with a ``"vanes"`` list (top level or under ``"scene"``, as in the
``truth/summary.json`` of ``filwind synth``). Keys: ``vane`` (int id),
``pivot_px = [x, y]``, ``hub_px``, ``tip_px``, ``half_width_px``,
``tip_bevel_px`` (0), and the first guess ``theta0_rad`` (axis angle at
``t0_s``), ``omega_rad_s``, ``t0_s`` (0) — the keys of
:class:`tracking.synthetic.VaneBlade` — plus an optional top-level
``rail_y_px`` (the rail row; gaps are then taken at the filament's rail
point). Vanes are tracked only when this file
is given and the footage sidecar does not say ``vanes_in_view = false``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from filwind import UserError
from filwind._io import read_json
from filwind._schema import REQUIRED, Field, load_toml, nonnegative, parse_section, positive, vector

from ._footage import open_footage
from ._link import LinkOptions
from ._pipeline import TrackOptions, discard_chunks, track, write_track
from ._ridge import DETECTORS
from ._vanes import Blade

__all__ = ["configure", "run", "load_blades"]

VANE_FIELDS = (
    Field("vane", int, REQUIRED, None, "vane id"),
    Field("pivot_px", list, REQUIRED, vector(2), "[x, y] rotation centre [px]"),
    Field("hub_px", float, REQUIRED, nonnegative, "blade inner end from the pivot [px]"),
    Field("tip_px", float, REQUIRED, positive, "blade tip from the pivot [px]"),
    Field("tip_bevel_px", float, 0.0, nonnegative, "trailing tip chamfer [px]"),
    Field("half_width_px", float, REQUIRED, positive, "half the blade thickness [px]"),
    Field("theta0_rad", float, 0.0, None, "first-guess axis angle at t0_s [rad]"),
    Field("omega_rad_s", float, 0.0, None, "first-guess angular velocity [rad/s]"),
    Field("t0_s", float, 0.0, None, "time of theta0_rad [s]"),
)


def load_blades(path: str | Path) -> tuple[tuple[Blade, ...], float | None]:
    """Blades and the rail row (or None) from a vane file (see the module docstring).

    A TOML file holds ``[[vane]]`` tables; a JSON file (e.g. the
    ``truth/summary.json`` of ``filwind synth``) a ``"vanes"`` list, at the
    top level or under ``"scene"``, with the same keys.
    """
    path = Path(path)
    if path.suffix.lower() == ".json":
        data = read_json(path)
        scene = data.get("scene") or {}
        tables = data.get("vanes", scene.get("vanes"))
        rail = data.get("rail_y_px", scene.get("rail_y_px"))
        where = "vanes"
    else:
        data = load_toml(path)
        extra = set(data) - {"vane", "rail_y_px"}
        if extra:
            raise UserError("unknown key; expected [[vane]] tables", file=path,
                            field=sorted(extra)[0])
        tables = data.get("vane")
        rail = data.get("rail_y_px")
        where = "vane"
    if not isinstance(tables, list) or not tables:
        raise UserError("needs at least one vane table", file=path, field=where)
    blades = []
    for k, table in enumerate(tables):
        v = parse_section(table, VANE_FIELDS, where=f"{where}[{k}]", file=path)
        try:
            blades.append(Blade(vane=v["vane"], pivot_x_px=float(v["pivot_px"][0]),
                                pivot_y_px=float(v["pivot_px"][1]), hub_px=v["hub_px"],
                                tip_px=v["tip_px"], half_width_px=v["half_width_px"],
                                tip_bevel_px=v["tip_bevel_px"], theta0_rad=v["theta0_rad"],
                                omega_rad_s=v["omega_rad_s"], t0_s=v["t0_s"]))
        except UserError as err:
            raise UserError(err.reason, file=path, field=f"{where}[{k}]") from err
    ids = [b.vane for b in blades]
    if len(set(ids)) != len(ids):
        raise UserError("vane ids must be unique", file=path, field=where, value=ids)
    if rail is not None and not (isinstance(rail, (int, float)) and math.isfinite(rail)):
        raise UserError("must be a number (image row, px)", file=path, field="rail_y_px",
                        value=rail)
    return tuple(blades), (None if rail is None else float(rail))


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("footage", nargs="+", help="footage folders or files (one output each)")
    parser.add_argument("--out", required=True, help="output folder (one subfolder per footage)")
    parser.add_argument("--vanes", help="vane TOML file ([[vane]] tables); omit: no vanes")
    parser.add_argument("--rail-y-px", type=float,
                        help="rail row: gaps at the filament's rail point (overrides the vane file)")
    parser.add_argument("--width-px", type=float, default=3.0, help="filament width [px]")
    parser.add_argument("--blur-px", type=float, default=0.0,
                        help="motion blur across the filament per exposure [px]")
    parser.add_argument("--sigma-px", type=float, help="smoothing scale (default from width+blur)")
    parser.add_argument("--polarity", choices=["auto", "bright", "dark"],
                        help="filament polarity (default: sidecar, else auto)")
    parser.add_argument("--threshold", type=float, help="ridge response threshold [counts/px^2]")
    parser.add_argument("--psf-px", type=float, default=0.0, help="known PSF sigma [px]")
    parser.add_argument("--detector", default="steger", choices=sorted(DETECTORS))
    parser.add_argument("--station-px", type=float, default=4.0, help="station spacing [px]")
    parser.add_argument("--knot-px", type=float, default=20.0, help="spline knot spacing [px]")
    parser.add_argument("--max-gap-px", type=float, default=24.0, help="largest bridged gap [px]")
    parser.add_argument("--roi-margin-px", type=float, default=10.0,
                        help="search band around the previous centreline [px]")
    parser.add_argument("--no-edge-correction", action="store_true",
                        help="mask vanes but do not correct the edge pull")
    parser.add_argument("--chunk-frames", type=int, default=1000, help="frames per chunk")
    parser.add_argument("--workers", type=int, default=2, help="worker processes")
    parser.add_argument("--qa-frames", type=int, default=8, help="QA overlays (0 = none)")
    parser.add_argument("--format", choices=["parquet", "csv"], default="parquet")
    parser.add_argument("--fps-hz", type=float, help="frame rate overriding sidecar/header")
    parser.add_argument("--restart", action="store_true",
                        help="ignore finished or partial earlier results")


def _options(args: argparse.Namespace) -> TrackOptions:
    blades, rail = load_blades(args.vanes) if args.vanes else ((), None)
    if args.rail_y_px is not None:
        rail = args.rail_y_px
    link = LinkOptions(station_px=args.station_px, knot_px=args.knot_px,
                       max_gap_px=args.max_gap_px)
    return TrackOptions(filament_width_px=args.width_px, blur_px=args.blur_px,
                        sigma_px=args.sigma_px, polarity=args.polarity, threshold=args.threshold,
                        psf_px=args.psf_px, detector=args.detector, link=link, blades=blades,
                        rail_y_px=rail,
                        roi_margin_px=args.roi_margin_px,
                        edge_correction=not args.no_edge_correction,
                        chunk_frames=args.chunk_frames, workers=args.workers)


def _out_name(path: Path, taken: set[str]) -> str:
    name = path.stem if path.is_file() else path.name
    base, k = name or "footage", 1
    while name in taken:
        k += 1
        name = f"{base}_{k}"
    taken.add(name)
    return name


def run(args: argparse.Namespace) -> int:
    options = _options(args)
    out = Path(args.out)
    paths = [Path(p) for p in args.footage]
    for p in paths:
        if not p.exists():
            raise UserError("footage not found", file=p)
    taken: set[str] = set()
    worst = 0
    for path in paths:
        dest = out / _out_name(path, taken)
        footage = open_footage(path, fps_hz=args.fps_hz)
        fp = options.fingerprint(footage)
        summary = dest / "summary.json"
        if summary.exists() and not args.restart:
            old = json.loads(summary.read_text())
            if old.get("fingerprint") == fp and old.get("status") == "ok":
                print(f"{path}: done earlier ({dest}); skipped", file=sys.stderr)
                continue
        if args.restart:
            discard_chunks(dest)

        def progress(done: int, total: int, _p=path) -> None:
            print(f"\r{_p}: chunk {done}/{total}", end="", file=sys.stderr, flush=True)

        result = track(footage, options=options, out_dir=dest, progress=progress)
        print(file=sys.stderr)
        write_track(result, dest, footage=footage, options=options, fmt=args.format,
                    qa_frames=args.qa_frames)
        footage.close()
        line = (f"{path}: {result.status}: {result.n_ok}/{result.n_frames} frames ok, "
                f"{result.n_no_filament} no_filament, {result.n_corrupt} corrupt, "
                f"{result.n_dropped} dropped, {len(result.events)} events -> {dest}")
        print(line + (f" ({result.message})" if result.message else ""), file=sys.stderr)
        if result.status != "ok":
            worst = 1
    return worst
