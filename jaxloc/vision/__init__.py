"""Omnidirectional camera model: unwarping to panoramas, masks, rendering, rotation.

Conventions (see :mod:`jaxloc.vision.camera`): panorama column ``j`` is bearing
``2 pi j / Wp`` counter-clockwise from robot forward; row 0 is the outer radius;
image pixel ``(x, y) = (cx + r cos(phi), cy - r sin(phi))``.
"""

from jaxloc.vision.camera import (
    OmniCamera,
    annulus_mask,
    as_float_image,
    image_mask,
    panorama_bearings,
    panorama_mask,
    panorama_radii,
    panorama_sample_points,
    panorama_to_omni_uint8,
    remap_bilinear,
    rotate_panorama,
    superstructure_bitmap,
    unwarp,
    unwarp_maps,
    warp_to_omni,
)

__all__ = [
    "OmniCamera",
    "annulus_mask",
    "as_float_image",
    "image_mask",
    "panorama_bearings",
    "panorama_mask",
    "panorama_radii",
    "panorama_sample_points",
    "panorama_to_omni_uint8",
    "remap_bilinear",
    "rotate_panorama",
    "superstructure_bitmap",
    "unwarp",
    "unwarp_maps",
    "warp_to_omni",
]
