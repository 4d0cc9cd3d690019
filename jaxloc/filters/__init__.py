"""Particle filtering: the ``(init, step)`` filter, resampling, estimates, recovery, KLD."""

from jaxloc.filters import resampling
from jaxloc.filters.estimates import heaviest_cluster_mean, weighted_covariance, weighted_mean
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
]
