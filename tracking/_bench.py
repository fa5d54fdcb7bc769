"""``filwind bench tracking --out DIR``: centreline and vane accuracy, robustness, throughput.

Every image comes from :class:`tracking.synthetic.Renderer` (exact area
coverage, Gaussian PSF 0.7 px, 12-bit unless stated, Gaussian read noise set
by SNR = filament contrast / noise sd).

1. **Centreline accuracy** on 512 x 512 frames: the sine curve of
   ``docs/tracking.md`` (``y = 256 + 120 sin(2 pi (x - 40) / 432)``, minimum
   radius 39 px), width 3 px, per seed: per-point signed perpendicular error
   (RMS, bias, p95, over points within 2 px of the truth; farther points are
   counted as outliers, as in ``vision.md``), completeness (truth within
   1 px of a point), and the RMS after the spline; on a straight line of
   slope 0.13 (which sweeps every sub-pixel phase uniformly) a KS test of
   the fractional positions against uniform (pixel locking). Robustness cases: SNR 5/10/20 and noise-free, 8 px
   motion blur, a background gradient, a vane edge 3 and 5 px from the
   centreline (raw and corrected), 8-bit against 16-bit, a dark filament.
2. **Vane angle and contact time**: a blade whose tip sweeps across the
   filament at 1 deg/frame, at random sub-frame phases, through
   :func:`tracking.track` (given the renderer's PSF, ``psf_px = 0.7``, as a
   user gives a calibrated PSF); angle RMS and contact-time errors in frames. Also
   the handover scene of ``filwind synth --example`` (two vanes), against
   its exact events.
3. **Throughput**: a 512 x 512 8-bit sequence with a filament and two rotors
   of three blades (about two blades in view), ``--frames`` long, tracked
   with ``--workers`` processes; decoding is timed separately, and the peak
   resident memory of the main and worker processes is reported. The scene
   repeats every 200 frames (120 deg of rotor turn), so the footage is 200
   rendered TIFFs plus hard links.

Writes ``tracking_accuracy.csv``, ``tracking_vanes.csv``,
``tracking_throughput.csv``, ``tracking_bench.json`` and
``tracking_bench.png`` into ``--out``.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import resource
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats
from scipy.optimize import brentq
from scipy.spatial import cKDTree

from filwind._errors import UserError
from filwind._io import atomic_path, write_json, write_table

from ._footage import open_footage
from ._link import link_centreline
from ._pipeline import TrackOptions, track
from ._ridge import correct_edge_bias, detect_ridges, sigma_for_width
from ._vanes import Blade
from .synthetic import Noise, Optics, Photometry, Renderer, SceneGeometry

__all__ = ["configure", "run"]

SHAPE = (512, 512)
FPS = 4000.0


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--frames", type=int, default=20000, help="throughput sequence length")
    parser.add_argument("--workers", type=int, default=2, help="worker processes for throughput")
    parser.add_argument("--seeds", type=int, default=3, help="noise seeds per accuracy case")
    parser.add_argument("--trials", type=int, default=8, help="vane timing trials")
    parser.add_argument("--quick", action="store_true",
                        help="1 seed, 3 trials, 2000 frames (a smoke run, not for the record)")
    parser.add_argument("--only", choices=("all", "throughput"), default="all",
                        help="run every part (default) or only the throughput part")


# -- scenes -------------------------------------------------------------------------------

def _renderer(*, snr=10.0, bit_depth=12, polarity="bright", gradient=(0.0, 0.0),
              exposure_s=0.0, subsamples=1, background=400.0, contrast=1200.0,
              vane_contrast=600.0, shape=SHAPE) -> Renderer:
    ph = Photometry(background_dn=background, contrast_dn=contrast, polarity=polarity,
                    gradient_dn_per_px=gradient, vane_contrast_dn=vane_contrast)
    return Renderer(shape, width_px=3.0,
                    optics=Optics(psf_sigma_px=0.7, exposure_s=exposure_s, subsamples=subsamples),
                    photometry=ph, noise=Noise.for_snr(snr, photometry=ph) if snr else Noise(),
                    bit_depth=bit_depth)


def _sine() -> np.ndarray:
    x = np.linspace(-12.0, SHAPE[1] + 12.0, 2400)
    return np.column_stack([x, 256.0 + 120.0 * np.sin(2 * np.pi * (x - 40.0) / 432.0)])


def _line(y0: float, slope: float = 0.0) -> np.ndarray:
    x = np.array([-12.0, SHAPE[1] + 12.0])
    return np.column_stack([x, y0 + slope * (x - SHAPE[1] / 2)])


class _Truth:
    """Signed distance to a polyline resampled at 0.01 px."""

    def __init__(self, poly: np.ndarray) -> None:
        pts, nrm = [], []
        for p, q in zip(poly[:-1], poly[1:]):
            d = q - p
            n = max(int(math.ceil(np.hypot(*d) / 0.01)), 1)
            pts.append(p + (np.arange(n)[:, None] / n) * d)
            nrm.append(np.repeat([[-d[1], d[0]]], n, axis=0) / np.hypot(*d))
        self.pts, self.nrm = np.vstack(pts), np.vstack(nrm)
        self.tree = cKDTree(self.pts)

    def signed(self, x, y):
        _, i = self.tree.query(np.column_stack([x, y]))
        return np.einsum("ij,ij->i", np.column_stack([x, y]) - self.pts[i], self.nrm[i])

    def completeness(self, x, y, margin=12.0):
        inside = ((self.pts >= margin) & (self.pts <= np.array(SHAPE[::-1]) - 1 - margin)).all(axis=1)
        if len(x) == 0:
            return 0.0
        d, _ = cKDTree(np.column_stack([x, y])).query(self.pts[inside])
        return float(np.mean(d <= 1.0))


def _interior(x, y, margin=12.0):
    return (x >= margin) & (x <= SHAPE[1] - 1 - margin) & (y >= margin) & (y <= SHAPE[0] - 1 - margin)


# -- 1. centreline accuracy -------------------------------------------------------------

def _case(name, rend, poly, seeds, *, truth_poly=None, geometry_at=None, sigma=None,
          width_px=3.0, vane=None, ks=False):
    truth = _Truth(poly if truth_poly is None else truth_poly)
    sigma = sigma or sigma_for_width(3.0)
    rows = []
    for seed in range(seeds):
        geo = geometry_at or (lambda t: SceneGeometry(filaments=(poly,),
                                                      vanes=() if vane is None else (vane[0],)))
        img = rend.render(geo, 0.0, rng=np.random.default_rng(1000 + seed))
        t0 = time.perf_counter()
        pts = detect_ridges(img, sigma=sigma, width_px=width_px)
        t_det = time.perf_counter() - t0
        variants = [("raw", pts)]
        if vane is not None:  # a vane edge parallel to the line: y = edge, bright below
            edge = vane[1]
            near = np.abs(pts.y - (edge - 3.0)) < 4.0
            pts = pts.subset(near & (pts.y < edge - 1.0))
            fixed = correct_edge_bias(pts, edge_distance_px=edge - pts.y,
                                      edge_dir=(np.zeros(len(pts)), np.ones(len(pts))),
                                      edge_ratio=np.full(len(pts), 0.5), width_px=3.0, psf_px=0.7)
            variants = [("raw", pts), ("corrected", fixed)]
        for method, p in variants:
            sel = _interior(p.x, p.y)
            e_all = truth.signed(p.x[sel], p.y[sel])
            outlier = np.abs(e_all) > 2.0  # isolated noise points: linking drops them
            e = e_all[~outlier]
            sel[np.flatnonzero(sel)[outlier]] = False
            frac = np.modf(np.where(np.abs(p.nx[sel]) > np.abs(p.ny[sel]), p.x[sel], p.y[sel]))[0] % 1
            if e.size == 0:
                e = np.array([np.nan])  # nothing near the truth (the blur control case)
            row = {"case": name, "method": method, "seed": seed, "n_points": int(sel.sum()),
                   "outliers_gt_2px": int(outlier.sum()),
                   "rms_px": float(np.sqrt(np.mean(e ** 2))), "bias_px": float(np.mean(e)),
                   "p95_px": float(np.percentile(np.abs(e), 95)),
                   "completeness": truth.completeness(p.x, p.y) if vane is None else np.nan,
                   "ks_p": float(stats.kstest(frac, "uniform").pvalue) if ks else np.nan,
                   "detect_ms": 1e3 * t_det,
                   "spline_rms_px": np.nan}
            if vane is None:
                line = link_centreline(p, psf_px=0.0)
                if line is not None:
                    s2 = _interior(line.fit_x, line.fit_y)
                    es = truth.signed(line.fit_x[s2], line.fit_y[s2])
                    row["spline_rms_px"] = float(np.sqrt(np.mean(es ** 2)))
            rows.append(row)
    return rows


def _accuracy(seeds: int) -> pd.DataFrame:
    sine = _sine()
    rows = []
    for snr in (5.0, 10.0, 20.0, 0.0):
        rows += _case(f"sine_snr{snr:g}" if snr else "sine_noise_free", _renderer(snr=snr), sine,
                      seeds)
    # pixel locking: a gently sloped line sweeps all sub-pixel phases uniformly
    # (on the sine the fractional positions are not uniform by geometry)
    rows += _case("line_snr10_slope0.13", _renderer(), _line(256.0, 0.13), seeds, ks=True)
    rows += _case("sine_gradient_2dn_px", _renderer(gradient=(2.0, 1.0)), sine, seeds)
    rows += _case("sine_8bit", _renderer(bit_depth=8, background=40.0, contrast=120.0), sine, seeds)
    rows += _case("sine_16bit", _renderer(bit_depth=16), sine, seeds)
    rows += _case("sine_dark", _renderer(polarity="dark", background=1800.0), sine, seeds)
    base = _line(256.3, 0.0)
    blur = _renderer(exposure_s=1.0, subsamples=33)
    geo = lambda t: SceneGeometry(filaments=(base + [0.0, 8.0 * t],))  # noqa: E731
    rows += _case("line_blur8_sigma_w", blur, base, seeds, geometry_at=geo)
    rows += _case("line_blur8_sigma_w+L", blur, base, seeds, geometry_at=geo,
                  sigma=sigma_for_width(3.0, blur_px=8.0), width_px=11.0)
    for dist in (3.0, 5.0):
        y0 = 200.4
        edge = y0 + dist
        poly = np.array([[-5.0, edge], [517.0, edge], [517.0, 600.0], [-5.0, 600.0]])
        rows += _case(f"line_vane_edge_{dist:g}px", _renderer(), _line(y0), seeds,
                      vane=(poly, edge))
    return pd.DataFrame(rows)


# -- 2. vane angle and contact time -------------------------------------------------------

def _crossing_trial(k: int, tmp: Path, *, exposure_frames: float) -> dict:
    rng = np.random.default_rng(2000 + k)
    y_line = 240.0 + rng.uniform(0, 1)
    blade = Blade(vane=0, pivot_x_px=256.0, pivot_y_px=500.0, hub_px=40.0,
                  tip_px=268.0 + rng.uniform(0, 1), half_width_px=7.0,
                  theta0_rad=-math.radians(113.0 + rng.uniform(0, 1)),
                  omega_rad_s=math.radians(1.0) * FPS)
    line = _line(y_line)
    rend = _renderer(exposure_s=exposure_frames / FPS, subsamples=8 if exposure_frames else 1)
    n = 52
    folder = tmp / f"trial_{k}"
    folder.mkdir(parents=True)
    import tifffile

    def geo(t):
        return SceneGeometry(filaments=(line,), vanes=(blade.corners(blade.predict(t)),))

    for f in range(n):
        tifffile.imwrite(folder / f"f_{f:05d}.tif", rend.render(geo, f / FPS, rng=rng))
    (folder / "footage.toml").write_text(f"fps_hz = {FPS}\n")
    res = track(open_footage(folder), options=TrackOptions(blades=(blade,), chunk_frames=n,
                                                           psf_px=0.7),
                out_dir=tmp / f"out_{k}")
    xs = np.linspace(-12, SHAPE[1] + 12, 60001)

    def gap(t):
        d, _, _ = blade.signed_distance(blade.predict(t), xs, np.full(xs.size, y_line))
        return d.min() - 1.5

    ts = np.arange(n) / FPS
    g = np.array([gap(t) for t in ts])
    truth = [brentq(gap, ts[i], ts[i + 1]) for i in np.flatnonzero(np.sign(g[1:]) != np.sign(g[:-1]))]
    ev = res.events
    th_err = res.vanes["theta_rad"].to_numpy() - blade.predict(res.vanes["t_s"].to_numpy())
    row = {"trial": k, "exposure_frames": exposure_frames,
           "angle_rms_deg": float(np.degrees(np.sqrt(np.nanmean(th_err ** 2)))),
           "n_events": int(len(ev)), "n_truth": len(truth)}
    if len(ev) == len(truth) == 2:
        err = (ev["t_s"].to_numpy() - np.array(truth)) * FPS
        row.update(start_err_frames=float(err[0]), end_err_frames=float(err[1]),
                   stated_err_frames=float(np.mean(ev["t_err_s"]) * FPS))
    return row


def _handover(tmp: Path) -> list[dict]:
    from .synthetic import load_scene, synthesize, example_scene_toml
    from ._cli_track import load_blades

    scene = tmp / "scene.toml"
    scene.write_text(example_scene_toml())
    out = tmp / "handover"
    synthesize(load_scene(scene), out)
    blades, rail = load_blades(out / "truth" / "summary.json")
    res = track(open_footage(out / "footage"),
                options=TrackOptions(blades=blades, rail_y_px=rail, psf_px=0.7),
                out_dir=tmp / "handover_track")
    truth = pd.read_parquet(out / "truth" / "events.parquet")
    rows = []
    for _, t in truth.iterrows():
        cand = res.events[(res.events["vane"] == t["vane"]) & (res.events["kind"] == t["kind"])]
        err = (cand["t_s"] - t["t_s"]).abs()
        best = cand.loc[err.idxmin()] if len(cand) else None
        rows.append({"trial": f"handover vane {t['vane']} {t['kind']}", "exposure_frames": 0.4,
                     "n_events": int(len(res.events)), "n_truth": int(len(truth)),
                     "start_err_frames" if t["kind"] == "contact_start" else "end_err_frames":
                         float((best["t_s"] - t["t_s"]) * FPS) if best is not None else np.nan,
                     "stated_err_frames": float(best["t_err_s"] * FPS) if best is not None else np.nan})
    return rows


# -- 3. throughput ------------------------------------------------------------------------

def _throughput_footage(folder: Path, n_frames: int) -> tuple[Path, tuple[Blade, ...]]:
    import tifffile

    period = 200
    omega = 2 * math.pi / 3 / period * FPS
    blades = []
    for rot, (px, sense) in enumerate(((150.0, 1.0), (362.0, -1.0))):
        for k in range(3):
            blades.append(Blade(vane=3 * rot + k, pivot_x_px=px, pivot_y_px=640.0, hub_px=60.0,
                                tip_px=420.0, half_width_px=6.0, tip_bevel_px=20.0,
                                theta0_rad=-math.pi / 2 + sense * (-0.6 + k * 2 * math.pi / 3),
                                omega_rad_s=sense * omega))

    def geo(t):
        x = 256.0 + 60.0 * math.sin(2 * math.pi * t * FPS / period)
        line = np.array([[256.0, -10.0], [x, 300.0], [256.0 + 0.5 * (x - 256.0), 522.0]])
        return SceneGeometry(filaments=(line,), vanes=tuple(b.corners(b.predict(t)) for b in blades))

    rend = _renderer(bit_depth=8, background=40.0, contrast=120.0, vane_contrast=60.0)
    rng = np.random.default_rng(7)
    folder.mkdir(parents=True)
    unique = folder / ".unique"
    unique.mkdir()
    for k in range(period):
        tifffile.imwrite(unique / f"{k:03d}.tif", rend.render(geo, k / FPS, rng=rng))
    for k in range(n_frames):
        os.link(unique / f"{k % period:03d}.tif", folder / f"frame_{k:06d}.tif")
    (folder / "footage.toml").write_text(f"fps_hz = {FPS}\nbit_depth = 8\n")
    return folder, tuple(blades)


def _throughput(tmp: Path, n_frames: int, workers: int) -> list[dict]:
    folder, blades = _throughput_footage(tmp / "seq", n_frames)
    seq = open_footage(folder)
    t0 = time.perf_counter()
    for fr in seq:
        if fr.status != "ok":
            raise UserError("throughput footage unreadable", file=folder, value=fr.reason)
    decode = time.perf_counter() - t0
    rows = [{"run": "decode only", "frames": n_frames, "workers": 1, "wall_s": decode,
             "fps": n_frames / decode}]
    opts = TrackOptions(blades=blades, chunk_frames=1000, workers=workers)
    for label, options, n in (("track", opts, n_frames),
                              ("track, 1 worker (first 2000 frames)",
                               TrackOptions(blades=blades, chunk_frames=1000, workers=1),
                               min(n_frames, 2000)),
                              ("track, workers (first 2000 frames)", opts, min(n_frames, 2000))):
        sub = folder if n == n_frames else _subset(folder, tmp / f"sub_{len(rows)}", n)
        load0, cpu0 = os.getloadavg()[0], _cpu_s()
        res = track(open_footage(sub), options=options, out_dir=tmp / f"track_{len(rows)}")
        cpu = _cpu_s() - cpu0  # main + (finished) workers
        rows.append({"run": label, "frames": n, "workers": options.workers, "wall_s": res.wall_s,
                     "fps": n / res.wall_s, "decode_s": res.decode_s, "detect_s": res.detect_s,
                     "vanes_s": res.vanes_s,
                     "decode_ms_per_frame": 1e3 * res.decode_s / n,
                     "detect_ms_per_frame": 1e3 * res.detect_s / n,
                     "vanes_ms_per_frame": 1e3 * res.vanes_s / n,
                     "cpu_ms_per_frame": 1e3 * cpu / n,
                     # serial main-process time before the chunks and after them
                     "start_s": res.counters["start_s"], "tail_s": res.counters["tail_s"],
                     "load_1min_before": load0, "load_1min_after": os.getloadavg()[0],
                     "n_ok": res.n_ok, "status": res.status,
                     "peak_rss_main_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                     "peak_rss_worker_mb":
                         resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024})
    return rows


def _cpu_s() -> float:
    """CPU time (user + system) of this process and its waited-for children, s."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _subset(folder: Path, dest: Path, n: int) -> Path:
    dest.mkdir(parents=True)
    for k in range(n):
        os.link(folder / f"frame_{k:06d}.tif", dest / f"frame_{k:06d}.tif")
    shutil.copy(folder / "footage.toml", dest / "footage.toml")
    return dest


# -- driver -------------------------------------------------------------------------------

def run(args: argparse.Namespace) -> int:
    import tempfile

    import cv2

    cv2.setNumThreads(1)
    seeds, trials, frames = (1, 3, 2000) if args.quick else (args.seeds, args.trials, args.frames)
    if frames < 1 or seeds < 1 or trials < 1:
        raise UserError("must be >= 1", field="--frames/--seeds/--trials", value=(frames, seeds, trials))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="filwind-bench-tracking-"))
    if getattr(args, "only", "all") == "throughput":
        try:
            thr = pd.DataFrame(_throughput(tmp, frames, args.workers))
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        write_table(thr, out / "tracking_throughput", fmt="csv")
        write_json({"machine": {"platform": platform.platform(), "processor": platform.processor(),
                                "cpus": os.cpu_count(), "python": platform.python_version()},
                    "frames": frames, "throughput": thr.to_dict(orient="records")},
                   out / "tracking_throughput.json")
        print(thr.to_string(index=False))
        return 0
    try:
        t0 = time.perf_counter()
        acc = _accuracy(seeds)
        t_acc = time.perf_counter() - t0
        vane_rows = [_crossing_trial(k, tmp, exposure_frames=0.0) for k in range(trials)]
        vane_rows += [_crossing_trial(100 + k, tmp, exposure_frames=0.5) for k in range(trials)]
        vane_rows += _handover(tmp)
        vanes = pd.DataFrame(vane_rows)
        thr = pd.DataFrame(_throughput(tmp, frames, args.workers))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    summary_acc = (acc.groupby(["case", "method"], sort=False)
                   .agg(rms_px=("rms_px", lambda v: float(np.sqrt(np.mean(np.square(v))))),
                        bias_px=("bias_px", "mean"), p95_px=("p95_px", "mean"),
                        completeness=("completeness", "min"), ks_p_min=("ks_p", "min"),
                        outliers=("outliers_gt_2px", "sum"),
                        spline_rms_px=("spline_rms_px",
                                       lambda v: float(np.sqrt(np.mean(np.square(v))))),
                        detect_ms=("detect_ms", "median")).reset_index())
    crossing = vanes[vanes["trial"].apply(lambda v: isinstance(v, (int, np.integer)))]
    timing = {}
    for expo, g in crossing.groupby("exposure_frames"):
        errs = np.concatenate([g["start_err_frames"].dropna(), g["end_err_frames"].dropna()])
        timing[f"exposure_{expo:g}_frame"] = {
            "angle_rms_deg": float(np.sqrt(np.mean(np.square(g["angle_rms_deg"])))),
            "contact_time_rms_frames": float(np.sqrt(np.mean(errs ** 2))) if errs.size else None,
            "mean_stated_err_frames": float(g["stated_err_frames"].mean()),
            "trials_with_both_events": int(g["start_err_frames"].notna().sum())}
    write_table(acc, out / "tracking_accuracy", fmt="csv")
    write_table(summary_acc, out / "tracking_accuracy_summary", fmt="csv")
    write_table(vanes, out / "tracking_vanes", fmt="csv")
    write_table(thr, out / "tracking_throughput", fmt="csv")
    summary = {"machine": {"platform": platform.platform(), "processor": platform.processor(),
                           "cpus": os.cpu_count(), "python": platform.python_version()},
               "quick": bool(args.quick), "seeds": seeds, "trials": trials, "frames": frames,
               "accuracy": summary_acc.to_dict(orient="records"), "vane_timing": timing,
               "handover": vanes[~vanes.index.isin(crossing.index)].to_dict(orient="records"),
               "throughput": thr.to_dict(orient="records"), "accuracy_wall_s": t_acc}
    write_json(summary, out / "tracking_bench.json")
    _plot(summary_acc, out / "tracking_bench.png")
    print(summary_acc.to_string(index=False))
    print(pd.DataFrame(timing).T.to_string())
    print(thr.to_string(index=False))
    return 0


def _plot(summary_acc: pd.DataFrame, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4), dpi=120)
    labels = [f"{c} ({m})" for c, m in zip(summary_acc["case"], summary_acc["method"])]
    y = np.arange(len(labels))
    ax.barh(y - 0.2, summary_acc["rms_px"], 0.4, label="per point")
    ax.barh(y + 0.2, summary_acc["spline_rms_px"], 0.4, label="after spline")
    ax.axvline(0.06, color="k", lw=0.6, ls="--")
    ax.axvline(0.03, color="k", lw=0.6, ls=":")
    ax.set_yticks(y, labels, fontsize=6)
    ax.set_xlabel("RMS perpendicular error [px]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
