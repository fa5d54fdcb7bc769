"""``filwind synth``: render synthetic footage plus ground truth from a scene file.

Examples
--------
::

    filwind synth --example > scene.toml        # every key with its default
    filwind synth scene.toml --out runs/synth   # footage/ and truth/ in runs/synth
    filwind synth scene.toml --out runs/s2 --frames 400 --seed 7 --format hxlink

A scene with a ``[simulation]`` section renders a ``filwind simulate``
output folder through the calibration file it names.
"""

from __future__ import annotations

import argparse
import sys

from filwind import UserError

from .synthetic import FOOTAGE_WRITERS, example_scene_toml, load_scene, parse_scene, synthesize


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", nargs="?", help="scene TOML (parametric or [simulation])")
    parser.add_argument("--out", help="output folder (receives footage/ and truth/)")
    parser.add_argument("--frames", type=int, help="override camera.n_frames")
    parser.add_argument("--seed", type=int, help="override noise.seed")
    parser.add_argument("--format", choices=sorted(FOOTAGE_WRITERS), help="override output.format")
    parser.add_argument("--example", action="store_true",
                        help="print a complete example scene file and exit")
    parser.add_argument("--progress", action="store_true", help="show a progress bar")


def run(args: argparse.Namespace) -> int:
    if args.example:
        sys.stdout.write(example_scene_toml())
        return 0
    if not args.scene or not args.out:
        raise UserError("give a scene file and --out DIR (or --example)", field="scene")
    config = load_scene(args.scene)
    if args.frames is not None or args.seed is not None or args.format is not None:
        from filwind._schema import load_toml

        data = load_toml(args.scene)
        if args.frames is not None:
            data.setdefault("camera", {})["n_frames"] = args.frames
        if args.seed is not None:
            data.setdefault("noise", {})["seed"] = args.seed
        if args.format is not None:
            data.setdefault("output", {})["format"] = args.format
        config = parse_scene(data, file=args.scene)
    result = synthesize(config, args.out, progress=args.progress)
    print(f"filwind synth: {result.message} in {result.wall_s:.1f} s -> {result.footage} "
          f"(truth: {result.truth})")
    return 0
