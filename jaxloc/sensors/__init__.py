"""Sensor models: each has ``log_likelihood(observation, poses [N, 3], world) -> [N]``.

The features they compare (histograms, DCT wall texture, AoA spectra) are in
:mod:`jaxloc.features`.
"""

from jaxloc.sensors.appearance import (
    AppearanceModel,
    VisualMap,
    column_histograms,
    estimate_rotation,
    histogram_log_likelihood,
    rotation_scores,
    soft_estimate_rotation,
    world_segment_histograms,
)
from jaxloc.sensors.beam import BeamModel
from jaxloc.sensors.landmarks import LandmarkRangeModel, LandmarkRanges
from jaxloc.sensors.laser import LaserScan, select_beams, valid_beams
from jaxloc.sensors.likelihood_field import (
    LikelihoodFieldModel,
    beam_endpoints,
    mean_endpoint_distances,
)
from jaxloc.sensors.linear import LinearGaussianSensor
from jaxloc.sensors.tempered import Tempered
from jaxloc.sensors.topological import (
    ReferenceDatabase,
    TopologicalEstimate,
    localize_region,
    localize_regions,
    region_distances,
    region_recognition_ablation,
    region_recognition_table,
    soft_region_distances,
    summed_chi_square_distance,
    summed_jeffrey_divergence,
    summed_l1_distance,
    summed_over_bands,
)
from jaxloc.sensors.wall_texture import (
    WallTextureMap,
    WallTextureModel,
    WallTextureObservation,
    WallWindow,
    along_wall_coordinates,
    observe_wall_texture,
    predicted_wall_lines,
    texture_strips,
)

__all__ = [
    "AppearanceModel",
    "BeamModel",
    "LandmarkRangeModel",
    "LandmarkRanges",
    "LaserScan",
    "LikelihoodFieldModel",
    "LinearGaussianSensor",
    "ReferenceDatabase",
    "Tempered",
    "TopologicalEstimate",
    "VisualMap",
    "WallTextureMap",
    "WallTextureModel",
    "WallTextureObservation",
    "WallWindow",
    "beam_endpoints",
    "mean_endpoint_distances",
    "column_histograms",
    "estimate_rotation",
    "histogram_log_likelihood",
    "localize_region",
    "localize_regions",
    "rotation_scores",
    "region_distances",
    "region_recognition_ablation",
    "region_recognition_table",
    "select_beams",
    "along_wall_coordinates",
    "observe_wall_texture",
    "predicted_wall_lines",
    "texture_strips",
    "soft_estimate_rotation",
    "soft_region_distances",
    "summed_chi_square_distance",
    "summed_jeffrey_divergence",
    "summed_l1_distance",
    "summed_over_bands",
    "valid_beams",
    "world_segment_histograms",
]

# The AoA likelihood for the particle filter (peaks of AoA spectra to known anchors).
from jaxloc.sensors.aoa_model import AoAModel, AoAPeaks, von_mises_log_density  # noqa: E402

__all__ += ["AoAModel", "AoAPeaks", "von_mises_log_density"]

# The heading of a query from its rotation against the nearest visual-map reference.
from jaxloc.sensors.visual_heading import (  # noqa: E402
    nearest_reference_heading_errors,
    nearest_reference_headings,
)

__all__ += ["nearest_reference_heading_errors", "nearest_reference_headings"]

# UWB ranges (bias, scale, outliers; several tags on the body) and clock-offset pseudoranges.
from jaxloc.sensors.uwb import (  # noqa: E402
    PseudorangeModel,
    UwbRangeModel,
    UwbRanges,
    range_residuals,
    tag_anchor_distances,
)

__all__ += ["PseudorangeModel", "UwbRangeModel", "UwbRanges", "range_residuals"]
__all__ += ["tag_anchor_distances"]
