"""Sensor models: each has ``log_likelihood(observation, poses [N, 3], world) -> [N]``."""

from jaxloc.sensors.beam import BeamModel
from jaxloc.sensors.histograms import (
    GRAY_WEIGHTS,
    chi_square_distance,
    chromaticity,
    color_histogram,
    gradient_orientation_histogram,
    histogram_log_likelihood,
    jeffrey_divergence,
    l1_distance,
    normalize_counts,
    segment_distances,
    smallest_k_sum,
    sobel_gradients,
    soft_color_histogram,
    soft_smallest_k_sum,
    to_gray,
    weighted_segment_sum,
)
from jaxloc.sensors.landmarks import LandmarkRangeModel, LandmarkRanges
from jaxloc.sensors.laser import LaserScan, select_beams, valid_beams
from jaxloc.sensors.likelihood_field import LikelihoodFieldModel, beam_endpoints
from jaxloc.sensors.linear import LinearGaussianSensor
from jaxloc.sensors.tempered import Tempered
from jaxloc.sensors.topological import (
    ReferenceDatabase,
    TopologicalEstimate,
    localize_region,
    localize_regions,
    region_distances,
    soft_region_distances,
    summed_chi_square_distance,
    summed_jeffrey_divergence,
    summed_l1_distance,
    summed_over_bands,
)

__all__ = [
    "BeamModel",
    "GRAY_WEIGHTS",
    "LandmarkRangeModel",
    "LandmarkRanges",
    "LaserScan",
    "LikelihoodFieldModel",
    "LinearGaussianSensor",
    "ReferenceDatabase",
    "Tempered",
    "TopologicalEstimate",
    "beam_endpoints",
    "chi_square_distance",
    "chromaticity",
    "color_histogram",
    "gradient_orientation_histogram",
    "histogram_log_likelihood",
    "jeffrey_divergence",
    "l1_distance",
    "localize_region",
    "localize_regions",
    "normalize_counts",
    "region_distances",
    "segment_distances",
    "select_beams",
    "smallest_k_sum",
    "sobel_gradients",
    "soft_color_histogram",
    "soft_region_distances",
    "soft_smallest_k_sum",
    "summed_chi_square_distance",
    "summed_jeffrey_divergence",
    "summed_l1_distance",
    "summed_over_bands",
    "to_gray",
    "valid_beams",
    "weighted_segment_sum",
]
