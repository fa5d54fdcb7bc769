"""``filwind bench scores --out DIR``: ISO/TS 18571 speed and agreement.

Rates camera-like 5000-sample pairs (a band-limited random signal, 2000
frames at 4 kHz resampled to 10 kHz, as in ``docs/validation.md``) with our
:func:`validation.iso18571` and with ``objective-rating-metrics`` 1.3 (the
optional extra ``iso``), side by side in one run. Reports median wall times
over repeats, their ratio and the largest absolute difference of every
sub-score. The reference package's first call (numba JIT of ``dtwalign``)
is a warm-up, timed and reported separately.

Writes ``DIR/scores_bench.csv`` (one row per case), ``DIR/scores_bench.json``
(summary) and ``DIR/scores_bench.png`` (times per case).
"""

from __future__ import annotations

import argparse
import platform
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import signal

from filwind._errors import UserError
from filwind._io import atomic_path, write_json, write_table

from ._iso18571 import ISO_SAMPLING_INTERVAL_S, ISO18571Parameters, iso18571

__all__ = ["configure", "run", "CASES"]

#: (name, amplitude ratio A, delay tau [s], noise sd relative to the signal sd)
CASES = (
    ("A1.2_tau1.46ms", 1.2, 1.46e-3, 0.0),
    ("A1.0_tau1.46ms", 1.0, 1.46e-3, 0.0),
    ("A1.2_tau0", 1.2, 0.0, 0.0),
    ("A1.0_tau0.21ms_noise", 1.0, 0.21e-3, 0.02),
)
KEYS = ("R", "corridor", "phase", "magnitude", "slope")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--n", type=int, default=5000, help="samples per curve at 10 kHz (default 5000)")
    parser.add_argument("--repeats", type=int, default=3,
                        help="timed repeats of the reference package per case (ours: 5x as many)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random test signal")


def _pair(n: int, amplitude: float, tau: float, noise: float, rng: np.random.Generator):
    """Reference and delayed, scaled comparison at 10 kHz (delay exact by the DFT shift)."""
    frames = int(np.ceil(n * 0.4))  # 4 kHz frames covering n samples at 10 kHz
    b, a = signal.butter(6, 0.08)   # f_c = 0.08 f_s = 320 Hz at 4 kHz
    base = signal.filtfilt(b, a, rng.normal(size=frames + 200))[100:-100] * signal.windows.tukey(frames, 0.1)
    ref = signal.resample_poly(base, 5, 2)[:n]
    freq = np.fft.rfftfreq(ref.size, ISO_SAMPLING_INTERVAL_S)
    delayed = np.fft.irfft(np.fft.rfft(ref) * np.exp(-2j * np.pi * freq * tau), ref.size)
    cmp = amplitude * delayed + noise * ref.std() * rng.normal(size=ref.size)
    return ref, cmp


def _theirs(rating_cls, ref: np.ndarray, cmp: np.ndarray) -> dict[str, float]:
    """Every sub-score from objective-rating-metrics, each computed once."""
    t = np.arange(ref.size) * ISO_SAMPLING_INTERVAL_S
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = rating_cls(np.column_stack((t, ref)), np.column_stack((t, cmp)))
        out = {"corridor": r.corridor_rating(-1), "phase": r.phase_rating(-1),
               "magnitude": r.magnitude_rating(-1), "slope": r.slope_rating(-1)}
    w = ISO18571Parameters()
    out["R"] = w.w_z * out["corridor"] + w.w_p * out["phase"] + w.w_m * out["magnitude"] + w.w_s * out["slope"]
    return {k: float(v) for k, v in out.items()}


def _median_time(fn, repeats: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), result


def run(args: argparse.Namespace) -> int:
    if args.n < 100:
        raise UserError("must be at least 100", field="--n", value=args.n)
    if args.repeats < 1:
        raise UserError("must be at least 1", field="--repeats", value=args.repeats)
    out = Path(args.out)
    try:
        from objective_rating_metrics.rating import ISO18571 as rating_cls
    except ImportError:
        rating_cls = None
        print("objective-rating-metrics is not installed (pip install 'filwind[iso]'): timing ours only")
    rng = np.random.default_rng(args.seed)
    pairs = [(name, *_pair(args.n, a, tau, noise, rng)) for name, a, tau, noise in CASES]
    warmup_s = float("nan")
    if rating_cls is not None:
        t0 = time.perf_counter()
        _theirs(rating_cls, pairs[0][1], pairs[0][2])
        warmup_s = time.perf_counter() - t0
    iso18571(pairs[0][1], pairs[0][2])  # same courtesy for ours (imports, FFT plans)
    rows = []
    for name, ref, cmp in pairs:
        ours_s, ours = _median_time(lambda: iso18571(ref, cmp), 5 * args.repeats)
        row = {"case": name, "n_samples": ref.size, "ours_median_s": ours_s, "grade": ours.grade,
               "shift_samples": ours.shift_samples, **{f"ours_{k}": getattr(ours, k) for k in KEYS}}
        if rating_cls is not None:
            theirs_s, theirs = _median_time(lambda: _theirs(rating_cls, ref, cmp), args.repeats)
            row.update({"theirs_median_s": theirs_s, "speedup": theirs_s / ours_s,
                        **{f"theirs_{k}": theirs[k] for k in KEYS},
                        **{f"absdiff_{k}": abs(getattr(ours, k) - theirs[k]) for k in KEYS}})
        rows.append(row)
        print(f"{name:<22} ours {1e3 * ours_s:8.1f} ms" + (
            f"   objective-rating-metrics {1e3 * row['theirs_median_s']:8.1f} ms   "
            f"x{row['speedup']:.1f}   max |diff| {max(row[f'absdiff_{k}'] for k in KEYS):.1e}"
            if rating_cls is not None else ""))
    table = pd.DataFrame(rows)
    csv = write_table(table, out / "scores_bench", fmt="csv")
    summary = {"benchmark": "scores", "n_samples": args.n, "repeats_reference": args.repeats,
               "repeats_ours": 5 * args.repeats, "seed": args.seed, "machine": platform.processor() or
               platform.machine(), "python": platform.python_version(), "numpy": np.__version__,
               "reference_package": "objective-rating-metrics 1.3" if rating_cls else None,
               "reference_warmup_s": warmup_s, "cases": rows}
    if rating_cls is not None:
        summary["median_speedup"] = float(table["speedup"].median())
        summary["max_absdiff"] = {k: float(table[f"absdiff_{k}"].max()) for k in KEYS}
        print(f"median speed-up x{summary['median_speedup']:.1f}; max |diff| per score: "
              + ", ".join(f"{k} {v:.1e}" for k, v in summary["max_absdiff"].items()))
    write_json(summary, out / "scores_bench.json")
    _plot(table, out / "scores_bench.png")
    print(f"wrote {csv}")
    return 0


def _plot(table: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5))
    x = np.arange(len(table))
    ax.bar(x - 0.2, 1e3 * table["ours_median_s"], 0.4, label="filwind iso18571")
    if "theirs_median_s" in table:
        ax.bar(x + 0.2, 1e3 * table["theirs_median_s"], 0.4, label="objective-rating-metrics 1.3")
    ax.set_yscale("log")
    ax.set_xticks(x, table["case"], rotation=15, fontsize=8)
    ax.set_ylabel("median wall time per rating [ms]")
    ax.set_title(f"ISO/TS 18571, {int(table['n_samples'].iloc[0])} samples")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
