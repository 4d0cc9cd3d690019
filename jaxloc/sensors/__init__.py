"""Sensor models: each has ``log_likelihood(observation, poses [N, 3], world) -> [N]``."""

from jaxloc.sensors.beam import BeamModel
from jaxloc.sensors.laser import LaserScan, select_beams, valid_beams
from jaxloc.sensors.likelihood_field import LikelihoodFieldModel, beam_endpoints

__all__ = [
    "BeamModel",
    "LaserScan",
    "LikelihoodFieldModel",
    "beam_endpoints",
    "select_beams",
    "valid_beams",
]
