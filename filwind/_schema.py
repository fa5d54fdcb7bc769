"""Declarative checks for TOML scene and sidecar files.

A section is described by a tuple of :class:`Field`; :func:`parse_section`
fills defaults, rejects unknown keys (naming them) and checks every value,
raising :class:`~filwind.UserError` with the file, the dotted key and the
value. Packages describe their own sections; nothing here knows physics.

Examples
--------
>>> fields = (Field("length_m", float, check=positive), Field("n_elements", int, default=8))
>>> parse_section({"length_m": 0.2}, fields, where="filament")
{'length_m': 0.2, 'n_elements': 8}
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from ._errors import UserError

__all__ = [
    "REQUIRED", "Field", "parse_section", "load_toml", "check_unknown",
    "positive", "nonnegative", "finite", "fraction", "one_of", "vector",
]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()

Check = Callable[[Any], "str | None"]


@dataclass(frozen=True)
class Field:
    """One key of a section.

    Parameters
    ----------
    name : str
        The key, with its SI unit suffix (``length_m``, ``speed_m_s``).
    kind : type or tuple of types
        Accepted Python types after TOML parsing; ``float`` also accepts ints.
    default : object
        Value when the key is absent; ``REQUIRED`` makes the key mandatory.
    check : callable, optional
        ``check(value) -> None`` when valid, else a short reason string.
    doc : str
        One line for the generated documentation.
    """

    name: str
    kind: type | tuple[type, ...]
    default: Any = REQUIRED
    check: Check | None = None
    doc: str = ""

    def parse(self, value: Any, *, where: str, file: Any) -> Any:
        key = f"{where}.{self.name}" if where else self.name
        kinds = self.kind if isinstance(self.kind, tuple) else (self.kind,)
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(value, bool) and bool not in kinds:
            raise UserError(f"must be of type {_names(kinds)}", file=file, field=key, value=value)
        if not isinstance(value, kinds):
            raise UserError(f"must be of type {_names(kinds)}", file=file, field=key, value=value)
        if isinstance(value, float) and not math.isfinite(value):
            raise UserError("must be a finite number", file=file, field=key, value=value)
        if self.check is not None:
            reason = self.check(value)
            if reason:
                raise UserError(reason, file=file, field=key, value=value)
        return value


def _names(kinds: tuple[type, ...]) -> str:
    return " or ".join(k.__name__ for k in kinds)


def check_unknown(data: Mapping[str, Any], allowed: Sequence[str], *, where: str, file: Any = None) -> None:
    """Raise naming the first key of `data` that is not in `allowed`."""
    for key in data:
        if key not in allowed:
            name = f"{where}.{key}" if where else key
            raise UserError(f"unknown key; allowed keys are {sorted(allowed)}", file=file, field=name)


def parse_section(data: Mapping[str, Any] | None, fields: Sequence[Field], *, where: str,
                  file: Any = None) -> dict[str, Any]:
    """Validate one TOML table against `fields`; return it with defaults filled."""
    data = {} if data is None else data
    if not isinstance(data, Mapping):
        raise UserError("must be a table", file=file, field=where, value=data)
    check_unknown(data, [f.name for f in fields], where=where, file=file)
    out: dict[str, Any] = {}
    for f in fields:
        if f.name in data:
            out[f.name] = f.parse(data[f.name], where=where, file=file)
        elif f.default is REQUIRED:
            key = f"{where}.{f.name}" if where else f.name
            raise UserError("required key is missing", file=file, field=key)
        else:
            out[f.name] = f.default
    return out


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning I/O and syntax errors into :class:`UserError`."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as err:
        raise UserError("file not found", file=path) from err
    except tomllib.TOMLDecodeError as err:
        raise UserError(f"not valid TOML: {err}", file=path) from err
    except OSError as err:
        raise UserError(f"cannot read file: {err.strerror}", file=path) from err


# --- reusable checks: each returns None when valid, else a reason -----------------

def positive(x: Any) -> str | None:
    return None if x > 0 else "must be positive"


def nonnegative(x: Any) -> str | None:
    return None if x >= 0 else "must be non-negative"


def finite(x: Any) -> str | None:
    return None if math.isfinite(x) else "must be finite"


def fraction(x: Any) -> str | None:
    return None if 0.0 <= x <= 1.0 else "must lie in [0, 1]"


def one_of(*choices: str) -> Check:
    def check(x: Any) -> str | None:
        return None if x in choices else f"must be one of {list(choices)}"
    return check


def vector(n: int) -> Check:
    """Check a list of `n` finite numbers."""
    def check(x: Any) -> str | None:
        if len(x) != n or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                  and math.isfinite(v) for v in x):
            return f"must be a list of {n} finite numbers"
        return None
    return check
