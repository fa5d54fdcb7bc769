"""``filwind bench synth``: rendering and writing speed of synthetic footage.

Renders the default parametric handover scene (512 x 512, 12-bit, SNR 10)
in several configurations, interleaved frame by frame in one process, and reports
the median time per frame of each and its ratio to the baseline (one
sub-exposure instant, normal-approximation shot noise, vanes drawn, no disk
writes). ``write-tiff`` adds writing each frame as a TIFF file, and
``read-tiff`` (not a render) is the time per frame to read those files back
through :func:`tracking.open_footage` (the ratio column then compares it with
rendering). Results go to
``--out DIR/bench_synth.csv``; the headline figures are copied by hand to
``BENCHMARKS.md``.
"""

from __future__ import annotations

import argparse
import platform
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

CONFIGS = (
    ("baseline", {}),
    ("subsamples-4", {"camera": {"subsamples": 4}}),
    ("no-vanes", {"traverse": {"vanes_visible": False}}),
    ("poisson-shot", {"noise": {"shot": "poisson"}}),
    ("write-tiff", {}),
)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="folder for bench_synth.csv")
    parser.add_argument("--frames", type=int, default=60, help="frames per configuration")


def _scene(extra: dict) -> dict:
    data = {"camera": {"subsamples": 1, "n_frames": 1}, "noise": {"snr": 10.0, "gain_e_per_dn": 1.0}}
    for key, sub in extra.items():
        data.setdefault(key, {}).update(sub)
    return data


def run(args: argparse.Namespace) -> int:
    import pandas as pd
    import tifffile

    from filwind._io import write_table

    from ._footage import open_footage
    from .synthetic import parametric_scene, parse_scene, renderer_for

    setups = []
    for name, extra in CONFIGS:
        config = parse_scene(_scene(extra))
        renderer, rng = renderer_for(config)
        setups.append((name, parametric_scene(config), renderer, rng, config.sections["camera"]))
    times: dict[str, list[float]] = {name: [] for name, _ in CONFIGS}
    tmp = Path(tempfile.mkdtemp(prefix="bench_synth_"))
    try:
        for name, scene, renderer, rng, cam in setups:  # warm-up
            renderer.render(scene.geometry, cam["t0_s"], rng=rng)
        # round robin: every configuration renders frame k before any renders frame k + 1,
        # so a change in machine load affects all of them alike
        for k in range(args.frames):
            for name, scene, renderer, rng, cam in setups:
                t = cam["t0_s"] + k / cam["fps_hz"]
                start = time.perf_counter()
                img = renderer.render(scene.geometry, t, rng=rng)
                if name == "write-tiff":
                    tifffile.imwrite(tmp / f"frame_{k:06d}.tif", img)
                times[name].append(time.perf_counter() - start)
        # reading back the TIFF folder through open_footage (header probe excluded)
        seq = open_footage(tmp, fps_hz=4000.0)
        frames = iter(seq)
        read = []
        while True:
            start = time.perf_counter()
            frame = next(frames, None)
            if frame is None:
                break
            read.append(time.perf_counter() - start)
        times["read-tiff"] = read
    finally:
        shutil.rmtree(tmp)
    rows = [{"config": name, "frames": len(v),
             "median_ms_per_frame": 1e3 * float(np.median(v)),
             "p90_ms_per_frame": 1e3 * float(np.percentile(v, 90))} for name, v in times.items()]
    df = pd.DataFrame(rows)
    base = float(df.loc[df.config == "baseline", "median_ms_per_frame"].iloc[0])
    df["ratio_to_baseline"] = df["median_ms_per_frame"] / base
    df["minutes_for_20000_frames"] = df["median_ms_per_frame"] * 20000 / 60e3
    path = write_table(df, Path(args.out) / "bench_synth", fmt="csv")
    print(f"filwind bench synth ({platform.processor() or platform.machine()}, "
          f"{args.frames} frames per config) -> {path}")
    print(df.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    return 0
