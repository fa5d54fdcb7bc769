"""``filwind friction DATA.csv --out FIT.toml``: fit mu(v) from capstan frictionometer readings.

Writes ``FIT.toml`` (referenced by a scene's ``contact.friction_fit``) and a
plot ``FIT.png`` beside it (readings, per-speed mean and spread, fit and its
confidence band). Exit 2 on bad data (non-positive tensions, T2 < T1, fewer
than three speeds), naming the file, column and value.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["configure", "run"]


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", help="readings CSV: speed_m_min|speed_m_s, input_tension_N, "
                                     "output_tension_N, wrap_angle_rad|wrap_angle_deg")
    parser.add_argument("--out", required=True, help="fit TOML to write (plot written beside it as .png)")
    parser.add_argument("--confidence", type=float, default=0.95, help="level of the band (default 0.95)")
    parser.add_argument("--no-plot", action="store_true", help="do not write the plot")


def run(args: argparse.Namespace) -> int:
    from filwind._errors import UserError

    from ._friction import fit_friction, plot_fit, read_readings, write_fit

    if not 0.0 < args.confidence < 1.0:
        raise UserError("must lie in (0, 1)", field="--confidence", value=args.confidence)
    readings = read_readings(args.data)
    fit = fit_friction(readings, confidence=args.confidence, source=str(args.data))
    out = write_fit(fit, args.out)
    if not args.no_plot:
        plot_fit(fit, readings, Path(out).with_suffix(".png"))
    print(f"{fit.message}: mu(v) = {fit.mu0:.4f} {fit.slope_s_m:+.4g} v[m/s] on "
          f"[{fit.v_min_m_s:.4g}, {fit.v_max_m_s:.4g}] m/s -> {out}")
    return 0
