"""QA pictures of a tracking run: overlays on sample frames and a contact sheet.

Each overlay shows the frame (contrast-stretched between its 0.5 and 99.5
percentiles), the detected centreline stations (lime), and each tracked
blade outline at its fitted angle (orange) with the blade point nearest the
filament (red); the title gives frame, time, status and the gaps. Sample
frames: evenly spaced ones plus the frame nearest each contact event (up to
`n_samples` in total). Uses matplotlib's Agg backend; no display needed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from filwind._io import atomic_path

from ._footage import FrameSequence
from ._vanes import Blade

__all__ = ["qa_frames", "write_qa"]


def qa_frames(frames: pd.DataFrame, events: pd.DataFrame, *, n_samples: int) -> list[int]:
    """Frame numbers to picture: evenly spaced plus those at contact events."""
    if frames.empty:
        return []
    idx = frames["frame"].to_numpy()
    picks = list(idx[np.linspace(0, idx.size - 1, max(n_samples // 2, 1)).astype(int)])
    t = frames["t_s"].to_numpy()
    for te in events["t_s"].to_numpy() if len(events) else []:
        picks.append(int(idx[int(np.argmin(np.abs(t - te)))]))
    seen: list[int] = []
    for p in picks:
        if int(p) not in seen:
            seen.append(int(p))
    return sorted(seen[:n_samples])


def _draw(ax, image, frame_no, t_s, status, cl, vanes, blades: Sequence[Blade]) -> None:
    lo, hi = np.percentile(image, [0.5, 99.5]) if image is not None else (0, 1)
    if image is not None:
        ax.imshow(image, cmap="gray", vmin=lo, vmax=max(hi, lo + 1), interpolation="nearest")
        ax.set_xlim(-0.5, image.shape[1] - 0.5)
        ax.set_ylim(image.shape[0] - 0.5, -0.5)
        ax.set_autoscale_on(False)
    if len(cl):
        ax.plot(cl["x_px"], cl["y_px"], ".", ms=1.5, color="lime")
    gaps = []
    for blade in blades:
        row = vanes[vanes["vane"] == blade.vane]
        if row.empty or not math.isfinite(row["theta_rad"].iloc[0]):
            continue
        c = blade.corners(float(row["theta_rad"].iloc[0]))
        c = np.vstack([c, c[:1]])
        ax.plot(c[:, 0], c[:, 1], "-", lw=0.8, color="orange")
        ax.plot(row["x_px"], row["y_px"], "o", ms=3, color="red")
        gaps.append(f"v{blade.vane} gap {row['gap_px'].iloc[0]:.2f}px")
    ax.set_title(f"frame {frame_no}  t={t_s * 1e3:.3f} ms  {status}\n" + "  ".join(gaps),
                 fontsize=6)
    ax.set_axis_off()


def write_qa(footage: FrameSequence, out_dir: Path, *, centreline: pd.DataFrame,
             vanes: pd.DataFrame, frames: pd.DataFrame, events: pd.DataFrame,
             blades: Sequence[Blade], n_samples: int = 8) -> list[Path]:
    """Write ``qa/frame_<n>.png`` overlays and ``qa/contact_sheet.png``.

    Returns
    -------
    list of Path
        The files written (atomically).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    qa = Path(out_dir) / "qa"
    picks = qa_frames(frames, events, n_samples=n_samples)
    written: list[Path] = []
    if not picks:
        return written
    by_cl = centreline.groupby("frame") if len(centreline) else None
    by_v = vanes.groupby("frame") if len(vanes) else None
    status = dict(zip(frames["frame"], frames["status"]))
    panels = []
    for f in picks:
        fr = footage[f] if footage.random_access else None
        img = None if fr is None or fr.image is None else fr.image
        cl = by_cl.get_group(f) if by_cl is not None and f in by_cl.groups else centreline.iloc[:0]
        vn = by_v.get_group(f) if by_v is not None and f in by_v.groups else vanes.iloc[:0]
        t = float(frames.loc[frames["frame"] == f, "t_s"].iloc[0])
        panels.append((img, f, t, status.get(f, "?"), cl, vn))
        fig, ax = plt.subplots(figsize=(5, 5), dpi=150)
        _draw(ax, img, f, t, status.get(f, "?"), cl, vn, blades)
        path = qa / f"frame_{f:08d}.png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", bbox_inches="tight")
        plt.close(fig)
        written.append(path)
    cols = min(4, len(panels))
    rows = int(math.ceil(len(panels) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 3 * rows), dpi=120, squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, (img, f, t, st, cl, vn) in zip(axes.ravel(), panels):
        _draw(ax, img, f, t, st, cl, vn, blades)
    path = qa / "contact_sheet.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
    plt.close(fig)
    written.append(path)
    return written
