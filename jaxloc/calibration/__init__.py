"""Fitting model parameters with optax; losses; the classical EM baseline."""

from jaxloc.calibration.em import EMResult, beam_nll, em_beam_intrinsics
from jaxloc.calibration.fit import FitResult, fit, trainable_labels
from jaxloc.calibration.losses import (
    candidate_nll,
    measurement_nll,
    negative_log_evidence,
    tracking_loss,
    uncached,
)

__all__ = [
    "EMResult",
    "beam_nll",
    "candidate_nll",
    "em_beam_intrinsics",
    "FitResult",
    "fit",
    "measurement_nll",
    "negative_log_evidence",
    "tracking_loss",
    "trainable_labels",
    "uncached",
]

# The texture likelihood of a wall-texture model, calibrated on the along-wall position.
from jaxloc.calibration.along_wall import (  # noqa: E402
    TEXTURE_PARAMETERS,
    along_wall_candidates,
    along_wall_nll,
    along_wall_report,
    along_wall_summary,
    along_wall_terms,
    fit_along_wall,
)

__all__ += ["along_wall_candidates", "along_wall_nll", "along_wall_summary", "along_wall_terms"]
__all__ += ["TEXTURE_PARAMETERS", "along_wall_report", "fit_along_wall"]

# Supervised data at reference poses, and learning through the filter on log windows.
from jaxloc.calibration.supervised import (  # noqa: E402
    beam_training_data,
    evenly_spaced,
    pooled_measurement_nll,
)
from jaxloc.calibration.windows import (  # noqa: E402
    FilterWindows,
    TrainingLog,
    corrupt_controls,
    filter_windows,
    windowed_filter_loss,
)

__all__ += ["beam_training_data", "evenly_spaced", "pooled_measurement_nll"]
__all__ += [
    "FilterWindows",
    "TrainingLog",
    "corrupt_controls",
    "filter_windows",
    "windowed_filter_loss",
]

# A two-antenna pair's separation and phase offset from twists with known AoA.
from jaxloc.calibration.antenna_pair import (  # noqa: E402
    PairData,
    PairFit,
    coherent_pair_loss,
    fit_antenna_pair,
    pair_error_medians,
    pair_errors,
    pair_parameters,
    pair_params,
)

__all__ += [
    "PairData",
    "PairFit",
    "coherent_pair_loss",
    "fit_antenna_pair",
    "pair_error_medians",
    "pair_errors",
    "pair_parameters",
    "pair_params",
]

# Judging a calibration: readable beam values, recovery errors, paired tracking runs.
from jaxloc.calibration.evaluation import (  # noqa: E402
    BEAM_SCALES,
    BEAM_WEIGHTS,
    BeamRecovery,
    beam_parameters,
    beam_recovery,
    recovery_errors,
    track_parameter_sets,
)

__all__ += [
    "BEAM_SCALES",
    "BEAM_WEIGHTS",
    "BeamRecovery",
    "beam_parameters",
    "beam_recovery",
    "recovery_errors",
    "track_parameter_sets",
]

# Laser models: beam intrinsics by gradient descent and EM, readable values; run losses.
from jaxloc.calibration.laser import (  # noqa: E402
    BeamFits,
    beam_data_nll,
    beam_nlls,
    fit_beam_intrinsics,
    laser_parameters,
    timed_em,
)
from jaxloc.calibration.run_losses import run_evidence_loss, run_tracking_loss  # noqa: E402

__all__ += [
    "BeamFits",
    "beam_data_nll",
    "beam_nlls",
    "fit_beam_intrinsics",
    "laser_parameters",
    "timed_em",
]
__all__ += ["run_evidence_loss", "run_tracking_loss"]

# A likelihood field (tempered or not) or the odometry learned through the filter on windows.
from jaxloc.calibration.through_filter import fit_through_filter  # noqa: E402

__all__ += ["fit_through_filter"]

# Learning a sensor model on drives with known poses: two losses, a fit, held-out scores.
from jaxloc.calibration.drives import (  # noqa: E402
    DRIVE_LOSSES,
    CandidateFrames,
    DriveFit,
    TrackingDrives,
    drives_tracking_loss,
    evaluate_loss,
    fit_on_drives,
    frames_candidate_nll,
    loss_over_keys,
    sample_candidate_poses,
)

__all__ += [
    "DRIVE_LOSSES",
    "CandidateFrames",
    "DriveFit",
    "TrackingDrives",
    "drives_tracking_loss",
    "evaluate_loss",
    "fit_on_drives",
    "frames_candidate_nll",
    "loss_over_keys",
    "sample_candidate_poses",
]

# Judging a parameter set by pose tracking on a log from several seeds; a supervised field.
from jaxloc.calibration.seeded_tracking import track_seeds  # noqa: E402
from jaxloc.calibration.supervised import (  # noqa: E402
    LaserFits,
    fit_field_at_poses,
    fit_laser_at_poses,
)

__all__ += ["LaserFits", "fit_field_at_poses", "fit_laser_at_poses", "track_seeds"]

# The readable parameter values of several models (a fit's start and result) side by side.
from jaxloc.calibration.reports import parameter_values  # noqa: E402

__all__ += ["parameter_values"]

# Range-model parameters (UWB offset, scale, noise, outliers) at known poses.
from jaxloc.calibration.ranges import (  # noqa: E402
    RANGE_MODEL_PARAMETERS,
    fit_range_model,
    range_model_nll,
)

__all__ += ["RANGE_MODEL_PARAMETERS", "fit_range_model", "range_model_nll"]
