"""The one exception type for mistakes in user input."""

from __future__ import annotations

from typing import Any

_UNSET = object()


class UserError(Exception):
    """A mistake in what the user gave us: a file, a field, a value.

    The command line prints the message (no traceback) and exits with code 2.
    Library callers can catch it like any ``ValueError``-style error.

    Parameters
    ----------
    message : str
        What is wrong and, where possible, what would be right.
    file : str or path-like, optional
        The offending file.
    field : str, optional
        The offending key, column or argument (dotted path for nested keys).
    value : object, optional
        The offending value; shown with ``repr``.
    """

    def __init__(self, message: str, *, file: Any = None, field: str | None = None,
                 value: Any = _UNSET) -> None:
        self.file = None if file is None else str(file)
        self.field = field
        self.value = None if value is _UNSET else value
        self.has_value = value is not _UNSET
        self.reason = message
        super().__init__(self._format())

    def _format(self) -> str:
        where = ": ".join(p for p in (self.file, self.field) if p)
        text = f"{where}: {self.reason}" if where else self.reason
        if self.has_value:
            text += f" (got {self.value!r})"
        return text
