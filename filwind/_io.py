"""Atomic output: tidy tables (Parquet or CSV) and JSON summaries.

Every writer goes through :func:`atomic_path`: the data lands in a temporary
file in the destination folder and is renamed over the target only when it is
complete, so an interrupted run never leaves a half-written table behind.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pandas as pd

from ._errors import UserError

__all__ = ["FORMATS", "atomic_path", "write_table", "read_table", "write_json", "read_json",
           "to_jsonable"]

FORMATS = ("parquet", "csv")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_table(df: pd.DataFrame, path: str | os.PathLike, *, fmt: str = "parquet") -> Path:
    """Write `df` atomically as ``path`` with the suffix of `fmt`.

    Parameters
    ----------
    df : DataFrame
        A tidy table; column names carry unit suffixes (``t_s``, ``x_m``).
    path : path-like
        Destination; its suffix is replaced by ``.parquet`` or ``.csv``.
    fmt : {"parquet", "csv"}

    Returns
    -------
    Path
        The file written.
    """
    if fmt not in FORMATS:
        raise UserError(f"format must be one of {FORMATS}", field="format", value=fmt)
    path = Path(path).with_suffix(f".{fmt}")
    with atomic_path(path) as tmp:
        if fmt == "parquet":
            df.to_parquet(tmp, index=False)
        else:
            df.to_csv(tmp, index=False)
    return path


def read_table(path: str | os.PathLike, *, columns: tuple[str, ...] = ()) -> pd.DataFrame:
    """Read a Parquet or CSV table and check that `columns` are present.

    A path without a suffix is looked up as ``.parquet`` first, then ``.csv``.
    """
    path = Path(path)
    if not path.suffix:
        for fmt in FORMATS:
            if path.with_suffix(f".{fmt}").exists():
                path = path.with_suffix(f".{fmt}")
                break
    if not path.exists():
        raise UserError("file not found", file=path)
    try:
        df = pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
    except Exception as err:  # pyarrow and pandas raise many types for a bad file
        raise UserError(f"cannot read table: {err}", file=path) from err
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise UserError(f"missing column(s) {missing}; found {list(df.columns)}", file=path)
    return df


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, paths and non-finite floats to JSON values.

    Non-finite floats become ``None`` (JSON has no NaN); callers that must not
    lose the information store a status or message beside the value.
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, os.PathLike):
        return str(obj)
    return obj


def write_json(obj: Any, path: str | os.PathLike) -> Path:
    """Write `obj` as indented JSON, atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(to_jsonable(obj), indent=2, sort_keys=False) + "\n")
    return path


def read_json(path: str | os.PathLike) -> Any:
    """Read a JSON file, turning a missing file or bad syntax into :class:`UserError`."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as err:
        raise UserError("file not found", file=path) from err
    except (OSError, ValueError) as err:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise UserError(f"not valid JSON: {err}", file=path) from err
