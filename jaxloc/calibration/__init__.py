"""Fitting model parameters with optax; losses; the classical EM baseline."""

from jaxloc.calibration.em import EMResult, beam_nll, em_beam_intrinsics
from jaxloc.calibration.fit import FitResult, fit, trainable_labels
from jaxloc.calibration.losses import (
    measurement_nll,
    negative_log_evidence,
    tracking_loss,
    uncached,
)

__all__ = [
    "EMResult",
    "beam_nll",
    "em_beam_intrinsics",
    "FitResult",
    "fit",
    "measurement_nll",
    "negative_log_evidence",
    "tracking_loss",
    "trainable_labels",
    "uncached",
]
