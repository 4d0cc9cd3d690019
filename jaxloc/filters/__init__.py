"""Particle filtering: the ``(init, step)`` filter, resampling, estimates, recovery, KLD."""

from jaxloc.filters import differentiable, resampling
from jaxloc.filters.differentiable import (
    GumbelSoftmax,
    Plain,
    Soft,
    StopGradient,
    as_resampler,
)
from jaxloc.filters.estimates import (
    heaviest_cluster_mean,
    weighted_covariance,
    weighted_mean,
    weighted_pose_moments,
)
from jaxloc.filters.kalman import kalman_filter, kalman_filter_from_models
from jaxloc.filters.kld import KLDSampling, kld_sample_size
from jaxloc.filters.particle_filter import (
    ChunkedRun,
    ParticleFilter,
    ParticleFilterInfo,
    ParticleFilterState,
    batch_filter,
    particle_filter,
    run,
    run_chunked,
)
from jaxloc.filters.recovery import AugmentedMCL, RecoveryState

__all__ = [
    "GumbelSoftmax",
    "Plain",
    "Soft",
    "StopGradient",
    "as_resampler",
    "differentiable",
    "kalman_filter",
    "kalman_filter_from_models",
    "AugmentedMCL",
    "ChunkedRun",
    "KLDSampling",
    "ParticleFilter",
    "ParticleFilterInfo",
    "ParticleFilterState",
    "RecoveryState",
    "batch_filter",
    "heaviest_cluster_mean",
    "kld_sample_size",
    "particle_filter",
    "resampling",
    "run",
    "run_chunked",
    "weighted_covariance",
    "weighted_mean",
    "weighted_pose_moments",
]
