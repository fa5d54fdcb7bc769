"""Following the centreline from frame to frame (``tracking._tracker``): prediction and band."""

import numpy as np

from _track_scenes import render, renderer, straight_line
from tracking._pipeline import TrackOptions
from tracking._tracker import _FrameTracker


def test_a_hard_accelerating_filament_is_followed_with_the_whole_frame_points():
    """Narrow band about the constant-velocity prediction, widened when the filament jerks.

    A sloped line moves across the frame at 0-3 px/frame and reverses at
    once (-3 px/frame: 6 px off the prediction, outside the narrow band),
    twice. Every frame must give the whole-frame path's centreline
    (``predict=False``: every frame searched whole, full linker): the same
    number of points and stations within 0.01 px (the same points, the
    same spline); the narrow band must have been used, and left for the
    full band at the reversals.
    """
    velocity = [0, 1, 2, 3, 3, 3, 3, -3, -3, -3, -3, -1, 0, 0, 0, 3, 3, 3, -3, -3, 0, 0]
    rend = renderer(snr=10)
    rng = np.random.default_rng(61)
    y0 = 100.2 + np.cumsum(velocity)
    frames = [render(rend, straight_line(y0=y, slope=0.12), rng=rng) for y in y0]
    trackers = [_FrameTracker(TrackOptions(predict=p), polarity="bright", shape=frames[0].shape,
                              roi=None, blades=()) for p in (True, False)]
    narrow = 0
    for k, img in enumerate(frames):
        fast, whole = (tr.step(img, k / 4000.0)[1] for tr in trackers)
        narrow += trackers[0].narrow
        assert len(fast.points) == len(whole.points) > 200
        assert fast.s.size == whole.s.size
        np.testing.assert_allclose(fast.x, whole.x, rtol=0, atol=0.01)
        np.testing.assert_allclose(fast.y, whole.y, rtol=0, atol=0.01)
    assert narrow >= len(frames) // 2
    assert trackers[0].n_widened >= 3  # the three reversals
