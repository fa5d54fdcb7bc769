"""filwind simulator: 3D ANCF filament with axial transport, contact and integrators."""

from ._driver import simulate
from ._result import SimulationResult
from .integrators import INTEGRATORS, Integrator, IntegratorOptions, get_integrator

from ._loads import EndTension, Gravity, HarmonicMotion, Restraint, TransportSpeed
from ._model import FilamentModel, PointKinematics, StaticResult, TripletAccumulator, solve_static
from ._outputs import write_outputs
from ._scene import (Scene, SceneRun, build_model, load_scene, marked_parameters, parse_scene,
                     perturb_scene, set_marked, simulate_scene)
from ._contact import (NORMAL_LAWS, ConstantMu, CoulombFriction, LinearMu, NormalLaw, hertz_stiffness,
                       make_normal_law)
from ._events import contact_events, reversals
from ._friction import FrictionFit, fit_friction, read_readings
from ._geometry import closest_on_elements
from ._traverse import Blade, TraverseGeometry, design_traverse

__all__: list[str] = ["simulate", "SimulationResult", "INTEGRATORS", "Integrator",
                      "IntegratorOptions", "get_integrator",
                      "FilamentModel", "PointKinematics", "TripletAccumulator", "StaticResult",
                      "solve_static", "EndTension", "Gravity", "HarmonicMotion", "Restraint",
                      "TransportSpeed", "Scene", "SceneRun", "load_scene", "parse_scene",
                      "build_model", "simulate_scene", "write_outputs", "marked_parameters", "perturb_scene",
                      "set_marked",
                      "NORMAL_LAWS", "NormalLaw", "make_normal_law", "hertz_stiffness", "CoulombFriction",
                      "LinearMu", "ConstantMu", "contact_events", "reversals", "FrictionFit", "fit_friction",
                      "read_readings", "closest_on_elements", "Blade", "TraverseGeometry", "design_traverse"]
