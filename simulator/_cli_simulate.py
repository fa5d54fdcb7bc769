"""``filwind simulate SCENE.toml --out DIR [--format parquet|csv]``.

Writes ``DIR/nodes``, ``DIR/tension``, ``DIR/energy`` (and component tables)
plus ``DIR/summary.json``. Exit codes: 0 finished; 1 the run failed (diverged,
step-size collapse, wall limit, supercritical transport) but everything
computed up to then is written; 2 bad input (one line on stderr).
"""

from __future__ import annotations

import argparse
import sys

from filwind._io import FORMATS

__all__ = ["configure", "run"]


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", help="scene TOML file (see docs/simulator.md)")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--format", choices=FORMATS, default="parquet", help="table format")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar even on a terminal")


def run(args: argparse.Namespace) -> int:
    from ._outputs import write_outputs
    from ._scene import simulate_scene

    progress = not args.no_progress and sys.stderr.isatty()
    sr = simulate_scene(args.scene, progress=progress)
    summary = write_outputs(args.out, sr.model, sr.result, sr.scene.resolved, fmt=args.format,
                            recorder=sr.recorder)
    r = sr.result
    print(f"{summary['status']}: {r.message}; {r.steps} steps ({r.rejected_steps} rejected), "
          f"{r.newton_iterations} Newton iterations, {r.wall_s:.3g} s wall -> {args.out}")
    return 0 if r.status == "finished" else 1
