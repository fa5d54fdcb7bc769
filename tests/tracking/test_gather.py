"""_Gather: the chunks' station columns, gathered in chunk order while the others run."""

from types import SimpleNamespace

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from filwind._io import write_json
from tracking import schema
from tracking._pipeline import (_FRAME_COLS, _POSE_COLS, CHUNK_DIR, _chunk_files, _Gather,
                                _rows_table, _write_chunk_table)


def _write_chunk(out, index, start, stop, per_frame, rng):
    """Chunk files of frames ``start..stop-1`` with `per_frame` stations each (random values)."""
    n = (stop - start) * per_frame
    frames = np.repeat(np.arange(start, stop), per_frame)
    cols = {c: rng.normal(size=n) for c in schema.CENTRELINE}
    cols["frame"], cols["point"] = frames, np.tile(np.arange(per_frame), stop - start)
    files = _chunk_files(out, index)
    _write_chunk_table(pa.table({c: cols[c] for c in schema.CENTRELINE}), files["centreline"])
    status = "ok" if per_frame else "no_filament"
    rows = [(k, k / 4000.0, status, per_frame, "", 0.1) for k in range(start, stop)]
    _write_chunk_table(_rows_table(rows, _FRAME_COLS), files["frames"])
    _write_chunk_table(_rows_table([], _POSE_COLS), files["poses"])
    write_json({"index": index, "start": start, "stop": stop, "decode_s": 0.0, "detect_s": 0.0,
                "vanes_s": 0.0}, files["done"])
    return cols


def test_station_columns_are_gathered_whole_when_later_chunks_exceed_the_estimate(tmp_path):
    """The buffer is sized from the first chunks' rate; later, denser chunks grow it.

    Chunk 0 has no stations, chunk 1 three per frame (the estimate), chunks
    2 and 3 forty: the gathered columns and the centreline file must hold
    every station in chunk order, whatever the growth.
    """
    (tmp_path / CHUNK_DIR).mkdir()
    rng = np.random.default_rng(12)
    layout = [(0, 10, 0), (10, 20, 3), (20, 30, 40), (30, 35, 40)]
    written = [_write_chunk(tmp_path, i, a, b, p, rng) for i, (a, b, p) in enumerate(layout)]
    specs = [SimpleNamespace(index=i, start=a, stop=b) for i, (a, b, _) in enumerate(layout)]
    dest = tmp_path / "centreline.parquet"
    gather = _Gather(tmp_path, specs, None, dest)
    for i in (1, 0, 3, 2):  # finished out of order
        gather.advance(i)
    frames, _, stations = gather.finish()
    for c in ("s_px", "x_px", "y_px"):
        np.testing.assert_array_equal(stations[c], np.concatenate([w[c] for w in written]))
    got = pq.read_table(dest).to_pandas()
    np.testing.assert_array_equal(got["x_px"], stations["x_px"])
    assert len(frames) == 35 and stations["frame"].tolist() == list(range(10, 35))
