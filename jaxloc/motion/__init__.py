"""Motion models ``p(x' | x, u)``: each has ``sample(key, poses, control)`` and
``log_prob(new_poses, poses, control)``."""

from jaxloc.motion.linear import LinearGaussianMotionModel
from jaxloc.motion.missing import MissingOdometryMotionModel
from jaxloc.motion.odometry import OdometryMotionModel, decompose_odometry
from jaxloc.motion.velocity import VelocityMotionModel

__all__ = [
    "LinearGaussianMotionModel",
    "MissingOdometryMotionModel",
    "OdometryMotionModel",
    "VelocityMotionModel",
    "decompose_odometry",
]
