"""filwind: simulate, track and validate filament winding through a rotary-vane traverse.

The three work packages are the top-level packages :mod:`simulator`,
:mod:`tracking` and :mod:`validation`; this package holds what they share
(errors, atomic output, scene-schema checks) and the ``filwind`` command.
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("filwind")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

from ._errors import UserError

__all__ = ["UserError", "__version__"]
