"""filwind simulator: 3D ANCF filament with axial transport, contact and integrators."""

from ._driver import simulate
from ._result import SimulationResult
from .integrators import INTEGRATORS, Integrator, IntegratorOptions, get_integrator

from ._loads import EndTension, Gravity, HarmonicMotion, Restraint, TransportSpeed
from ._model import FilamentModel, PointKinematics, StaticResult, TripletAccumulator, solve_static
from ._outputs import write_outputs
from ._scene import Scene, SceneRun, build_model, load_scene, parse_scene, simulate_scene

__all__: list[str] = ["simulate", "SimulationResult", "INTEGRATORS", "Integrator",
                      "IntegratorOptions", "get_integrator",
                      "FilamentModel", "PointKinematics", "TripletAccumulator", "StaticResult",
                      "solve_static", "EndTension", "Gravity", "HarmonicMotion", "Restraint",
                      "TransportSpeed", "Scene", "SceneRun", "load_scene", "parse_scene",
                      "build_model", "simulate_scene", "write_outputs"]
