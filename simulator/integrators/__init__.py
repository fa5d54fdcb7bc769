"""Time integrators behind one base class and a name registry.

``INTEGRATORS`` maps the name used in a scene (``[integrator] name = ...``)
to the class. Which one to choose (see ``BENCHMARKS.md``, work-precision and
stability sections):

- ``generalized-alpha`` (default): implicit, second order, A-stable with
  tunable high-frequency damping; steps are set by the accuracy of the slow
  transverse motion, not by the stiff axial waves. The right choice for
  realistic polyester moduli and any Kelvin-Voigt damping.
- ``gauss-legendre``: implicit, fourth order, fixed step, symplectic and
  A-stable without numerical damping: accurate frequencies at about 12 steps
  per period on smooth problems without contact.
- ``rk4``: the seed paper's fixed-step explicit method; fourth order but
  limited to ``h`` below about ``2.8 / omega_max`` (micro-seconds on a
  filament mesh).
- ``rk45``, ``dop853``: adaptive explicit (scipy's Dormand-Prince pairs on our
  right-hand side); automatic step near the explicit limit, useful for soft
  systems and as references.
"""

from __future__ import annotations

from filwind import UserError

from ._base import Integrator, IntegratorOptions
from ._galpha import GeneralizedAlpha
from ._gauss import GaussLegendre
from ._rk4 import RK4
from ._scipy import DOP853, RK45

__all__ = ["Integrator", "IntegratorOptions", "INTEGRATORS", "get_integrator",
           "GeneralizedAlpha", "GaussLegendre", "RK4", "RK45", "DOP853"]

#: name -> integrator class (the first is the default)
INTEGRATORS: dict[str, type[Integrator]] = {
    cls.name: cls for cls in (GeneralizedAlpha, GaussLegendre, RK4, RK45, DOP853)}


def get_integrator(name: str | type[Integrator]) -> type[Integrator]:
    """The integrator class registered as `name` (or `name` itself if it is a subclass).

    Raises
    ------
    UserError
        Naming ``integrator.name`` and the registered choices.
    """
    if isinstance(name, type) and issubclass(name, Integrator):
        return name
    try:
        return INTEGRATORS[name]
    except (KeyError, TypeError):
        raise UserError(f"unknown integrator; choose one of {sorted(INTEGRATORS)}",
                        field="integrator.name", value=name) from None
