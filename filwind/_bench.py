"""``filwind bench NAME``: benchmarks live beside the code they measure.

Each benchmark module has ``configure(parser)`` and ``run(args) -> int`` like
a subcommand; its results go to ``--out DIR`` as CSV plus plots, and the
headline figures are copied by hand into ``BENCHMARKS.md`` with the command.
"""

from __future__ import annotations

import argparse
from typing import Mapping

__all__ = ["BENCHMARKS", "configure", "run"]

#: name -> (module, one-line help)
BENCHMARKS: Mapping[str, tuple[str, str]] = {
    "work-precision": ("simulator._bench_work_precision", "error against wall time, every integrator and case"),
    "stability": ("simulator._bench_stability", "stiff and extreme cases: completed or clear diagnostic"),
    "components": ("simulator._bench_components", "string-only step cost with and without contact code"),
    "paper": ("simulator._bench_paper", "paper scene: wall time and error against a refined run"),
    "model": ("simulator._bench_model", "filament model evaluation cost vs mesh; numba kernel vs NumPy twin"),
    "contact": ("simulator._bench_contact", "contact cost per body and call on a winder scene"),
    "tracking": ("tracking._bench", "centreline and vane accuracy, robustness, throughput"),
    "synth": ("tracking._bench_synth", "synthetic footage rendering and writing speed per frame"),
    "scores": ("validation._bench", "ISO/TS 18571 speed and agreement against objective-rating-metrics"),
}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=list(BENCHMARKS), help="which benchmark")
    parser.add_argument("rest", nargs=argparse.REMAINDER, help="the benchmark's own arguments")


def run(args: argparse.Namespace) -> int:
    from .cli import dispatch

    return dispatch(BENCHMARKS, [args.name, *args.rest], prog="filwind bench",
                    description="benchmarks")
