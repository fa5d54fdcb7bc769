"""``filwind score REFERENCE COMPARISON``: every agreement score of two series.

Each file is a CSV or Parquet table with a ``t_s`` column [s] and one value
column whose name carries its unit suffix (``x_m``, ``tension_N``); both must
use the same unit. Prints a table and writes all scores as JSON (``--out``).
Bad input exits with code 2 and one line naming the file and column.
"""

from __future__ import annotations

import argparse
import sys
import warnings

from filwind._errors import UserError
from filwind._io import read_table, write_json

from ._metrics import NRMSE_NORMS
from ._scores import INTERPOLATIONS, score

__all__ = ["configure", "run"]


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("reference", help="reference (measured) series: CSV/Parquet with t_s and one value column")
    parser.add_argument("comparison", help="comparison (simulated) series, same layout and unit")
    parser.add_argument("--out", help="write all scores as JSON to this file")
    parser.add_argument("--reference-column", help="value column of REFERENCE if it has several")
    parser.add_argument("--comparison-column", help="value column of COMPARISON if it has several")
    parser.add_argument("--norm", choices=list(NRMSE_NORMS), default="range",
                        help="NRMSE normalisation, from the reference (default: range)")
    parser.add_argument("--interpolation", choices=list(INTERPOLATIONS), default="cubic",
                        help="resampling onto the common time grid (default: cubic)")
    parser.add_argument("--dt-s", type=float, help="step of the common grid [s] (default: finer input step)")


def run(args: argparse.Namespace) -> int:
    if args.dt_s is not None and not args.dt_s > 0.0:
        raise UserError("must be positive", field="--dt-s", value=args.dt_s)
    ref = read_table(args.reference)
    cmp = read_table(args.comparison)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = score(ref, cmp, nrmse_norm=args.norm, interpolation=args.interpolation, dt_s=args.dt_s,
                       labels=(str(args.reference), str(args.comparison)),
                       columns=(args.reference_column, args.comparison_column))
    for w in caught:
        print(f"filwind: warning: {w.message}", file=sys.stderr)
    print(result.table())
    if args.out:
        path = write_json(result.to_dict(), args.out)
        print(f"wrote {path}")
    return 0 if result.success else 1
