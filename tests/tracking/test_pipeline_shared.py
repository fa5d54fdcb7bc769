"""Chunks that reuse the opened footage give the tables of chunks that re-open it."""

import numpy as np
import pandas as pd

from _track_scenes import render, renderer, straight_line, write_folder
from tracking import _pipeline
from tracking._footage import open_footage
from tracking._pipeline import TrackOptions, track
from tracking.synthetic import SceneGeometry


def test_shared_footage_equals_reopened(tmp_path, monkeypatch):
    rend = renderer(snr=10)
    rng = np.random.default_rng(23)
    geo = lambda t: SceneGeometry(filaments=(straight_line(y0=100.4),))  # noqa: E731
    frames = [render(rend, None, rng=rng, t_s=k / 4000.0, geometry_at=geo) for k in range(24)]
    folder = write_folder(tmp_path / "shot", frames, fps_hz=4000.0)
    opts = TrackOptions(chunk_frames=8)
    seq = open_footage(folder)
    assert _pipeline._shareable(seq)
    seen = []
    orig = _pipeline.open_footage
    monkeypatch.setattr(_pipeline, "open_footage", lambda *a, **k: seen.append(1) or orig(*a, **k))
    shared = track(seq, options=opts, out_dir=tmp_path / "a")
    assert not seen and not _pipeline._SHARED_FOOTAGE  # no re-open; nothing left behind
    monkeypatch.setattr(_pipeline, "_shareable", lambda footage: False)
    reopened = track(open_footage(folder), options=opts, out_dir=tmp_path / "b")
    assert len(seen) == 3
    assert shared.status == reopened.status == "ok" and shared.n_ok == 24
    for name in ("centreline", "vanes", "frames", "events"):
        pd.testing.assert_frame_equal(getattr(shared, name), getattr(reopened, name))
