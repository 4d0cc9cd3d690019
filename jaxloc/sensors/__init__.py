"""Sensor models: each has ``log_likelihood(observation, poses [N, 3], world) -> [N]``."""

from jaxloc.sensors.beam import BeamModel
from jaxloc.sensors.landmarks import LandmarkRangeModel, LandmarkRanges
from jaxloc.sensors.laser import LaserScan, select_beams, valid_beams
from jaxloc.sensors.likelihood_field import LikelihoodFieldModel, beam_endpoints
from jaxloc.sensors.linear import LinearGaussianSensor
from jaxloc.sensors.tempered import Tempered

__all__ = [
    "BeamModel",
    "LandmarkRangeModel",
    "LandmarkRanges",
    "LaserScan",
    "LikelihoodFieldModel",
    "LinearGaussianSensor",
    "Tempered",
    "beam_endpoints",
    "select_beams",
    "valid_beams",
]
