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


def test_a_failing_chunk_leaves_the_others_and_a_resumable_run(tmp_path, monkeypatch):
    """Chunk 1 of 3 raises (in forked workers too): status partial, its frames missing from
    every table and the gathered centreline, the other chunks kept; a rerun redoes only it."""
    from tracking import _tracker

    rend = renderer(snr=10)
    rng = np.random.default_rng(24)
    geo = lambda t: SceneGeometry(filaments=(straight_line(y0=90.2),))  # noqa: E731
    frames = [render(rend, None, rng=rng, t_s=k / 4000.0, geometry_at=geo) for k in range(24)]
    folder = write_folder(tmp_path / "shot", frames, fps_hz=4000.0)
    step = _tracker._FrameTracker.step

    def failing(self, image, t_s):
        if 8 / 4000.0 <= t_s < 16 / 4000.0:
            raise RuntimeError("bad chunk")
        return step(self, image, t_s)

    monkeypatch.setattr(_tracker._FrameTracker, "step", failing)
    for workers in (1, 2):
        res = track(open_footage(folder), options=TrackOptions(chunk_frames=8, workers=workers),
                    out_dir=tmp_path / "out")
        assert res.status == "partial" and "chunk 1 (frames 8-15)" in res.message
        assert res.n_chunks_resumed == (0 if workers == 1 else 2)
        kept = sorted(set(range(24)) - set(range(8, 16)))
        assert list(res.frames["frame"]) == kept
        assert sorted(res.centreline["frame"].unique()) == kept
    monkeypatch.setattr(_tracker._FrameTracker, "step", step)
    fixed = track(open_footage(folder), options=TrackOptions(chunk_frames=8),
                  out_dir=tmp_path / "out")
    assert fixed.status == "ok" and fixed.n_chunks_resumed == 2 and fixed.n_ok == 24
    assert list(fixed.centreline["frame"].unique()) == list(range(24))
