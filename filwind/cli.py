"""The ``filwind`` command: one entry point, subcommands in their packages.

Each subcommand lives in the package it belongs to, as a module with two
functions: ``configure(parser)`` adds its arguments and ``run(args) -> int``
does the work. Modules are imported only when their command runs, so
``filwind track`` never imports the simulator and vice versa.

A :class:`~filwind.UserError` anywhere below is printed as one line on
stderr and the command exits with code 2; there is no traceback for a user
mistake.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Mapping, Sequence

from . import __version__
from ._errors import UserError

__all__ = ["main", "COMMANDS", "dispatch"]

#: name -> (module, one-line help)
COMMANDS: Mapping[str, tuple[str, str]] = {
    "simulate": ("simulator._cli_simulate", "simulate a TOML scene; write nodes, tension, energy tables"),
    "paper": ("simulator._cli_paper", "reproduce the paper's reversing case: figures and comparison table"),
    "friction": ("simulator._cli_friction", "fit mu(v) from capstan frictionometer readings"),
    "synth": ("tracking._cli_synth", "render synthetic high-speed footage with ground truth"),
    "track": ("tracking._cli_track", "track filament centreline and vanes in footage folders"),
    "score": ("validation._cli_score", "agreement scores between two time series"),
    "validate": ("validation._cli_validate", "align simulation with footage, score, write a report"),
    "demo": ("validation._cli_demo", "end-to-end demo: simulate, render, track, validate"),
    "bench": ("filwind._bench", "benchmarks (work-precision, stability, tracking, scores, ...)"),
}


def dispatch(table: Mapping[str, tuple[str, str]], argv: Sequence[str], *, prog: str,
             description: str) -> int:
    """Parse ``argv[0]`` as a name from `table`, then hand the rest to its module."""
    width = max(len(n) for n in table)
    listing = "\n".join(f"  {n.ljust(width)}  {h}" for n, (_, h) in table.items())
    top = argparse.ArgumentParser(
        prog=prog, description=description, epilog=f"commands:\n{listing}",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    if prog == "filwind":
        top.add_argument("--version", action="version", version=f"filwind {__version__}")
    top.add_argument("command", choices=list(table), metavar="command")
    top.add_argument("args", nargs=argparse.REMAINDER)
    ns = top.parse_args(list(argv[:1]) if argv and not argv[0].startswith("-") else list(argv))
    module_name, help_text = table[ns.command]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(prog=f"{prog} {ns.command}", description=help_text)
    module.configure(parser)
    args = parser.parse_args(list(argv[1:]))
    return int(module.run(args) or 0)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``filwind`` command; return its exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        return dispatch(COMMANDS, argv, prog="filwind",
                        description="Filament winding: simulate, track, validate.")
    except UserError as err:
        print(f"filwind: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("filwind: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
