"""filwind validation: alignment, reversing gap, agreement scores, V&V report."""

from ._metrics import (METRICS, NRMSE_NORMS, FrechetMetric, Metric, NRMSEMetric, Russell,
                       RussellMetric, SpragueGeers, SpragueGeersMetric, TheilMetric, TheilU,
                       frechet_distance, nrmse, register_metric, resample_path, russell,
                       sprague_geers, theil_u)
from ._iso18571 import (ISO_GRADES, ISO_SAMPLING_INTERVAL_S, ISO18571Metric, ISO18571Parameters,
                        ISO18571Rating, iso18571, iso_grade)
from ._scores import INTERPOLATIONS, UNIT_SUFFIXES, Scores, score
from ._uncertainty import (GridConvergence, InputUncertainty, ValidationStatement,
                           experimental_uncertainty, grid_convergence,
                           input_uncertainty_from_samples, input_uncertainty_from_sensitivities,
                           validation_statement)

__all__: list[str] = [
    # agreement metrics (validation._metrics, validation._iso18571)
    "METRICS", "NRMSE_NORMS", "Metric", "register_metric",
    "NRMSEMetric", "SpragueGeersMetric", "RussellMetric", "TheilMetric", "FrechetMetric",
    "ISO18571Metric", "SpragueGeers", "Russell", "TheilU", "ISO18571Parameters", "ISO18571Rating",
    "nrmse", "sprague_geers", "russell", "theil_u", "frechet_distance", "resample_path",
    "iso18571", "iso_grade", "ISO_GRADES", "ISO_SAMPLING_INTERVAL_S",
    # all scores of one quantity (validation._scores)
    "Scores", "score", "INTERPOLATIONS", "UNIT_SUFFIXES",
    # GCI and V&V 20 (validation._uncertainty)
    "GridConvergence", "grid_convergence", "InputUncertainty", "input_uncertainty_from_sensitivities",
    "input_uncertainty_from_samples", "experimental_uncertainty", "ValidationStatement",
    "validation_statement",
]
