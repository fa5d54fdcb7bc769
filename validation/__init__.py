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
from ._align import (ALIGNERS, Aligner, Alignment, AlignmentData, EventAligner, EventDriftAligner,
                     XcorrAligner, align_events, align_xcorr, resample)
from ._camera import (SimilarityCamera, exposed_signal, fit_similarity, frames_in_intervals,
                      image_scale, load_camera, project, umeyama, visible_intervals)
from ._gap import (DETECTIONS, GapEstimate, SimulatedGaps, camera_gaps, count_gap, fitted_gaps,
                   handover_frames, pool_fitted, rayleigh_p, simulated_gaps)
from ._validate import (Comparison, SimulationRecord, TrackRecord, Validation, read_simulation,
                        read_track, refinement_runs, station_positions, validate)
from ._inputs import (InputRun, InputSamples, input_monte_carlo, input_runs, input_samples,
                      input_sensitivities, input_study)
from ._report import read_work_precision, write_report
from ._cli_demo import DemoResult, run_demo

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
    "InputRun", "input_runs", "input_sensitivities", "InputSamples", "input_samples",
    "input_monte_carlo", "input_study",
    "input_uncertainty_from_samples", "experimental_uncertainty", "ValidationStatement",
    "validation_statement",
    # alignment, camera model, reversing gap, validate and report (part B)
    "ALIGNERS", "Aligner", "Alignment", "AlignmentData", "XcorrAligner", "EventAligner",
    "EventDriftAligner", "align_xcorr", "align_events", "resample",
    "SimilarityCamera", "umeyama", "fit_similarity", "load_camera", "project", "exposed_signal",
    "visible_intervals", "frames_in_intervals", "image_scale",
    "GapEstimate", "SimulatedGaps", "DETECTIONS", "simulated_gaps", "camera_gaps", "handover_frames",
    "fitted_gaps", "count_gap", "pool_fitted", "rayleigh_p",
    "Validation", "Comparison", "SimulationRecord", "TrackRecord", "validate", "read_simulation",
    "read_track", "station_positions", "refinement_runs", "write_report", "read_work_precision",
    "run_demo", "DemoResult",
]
