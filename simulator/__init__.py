"""filwind simulator: 3D ANCF filament with axial transport, contact and integrators."""

from ._driver import simulate
from ._result import SimulationResult
from .integrators import INTEGRATORS, Integrator, IntegratorOptions, get_integrator

__all__: list[str] = ["simulate", "SimulationResult", "INTEGRATORS", "Integrator",
                      "IntegratorOptions", "get_integrator"]
