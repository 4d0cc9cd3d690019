"""Colour histograms of masked omnidirectional images (Blaer & Allen, ICRA 2002).

A rendered panorama (elevations ``+elevation_max_deg`` at the top row down to
``-elevation_min_deg``) becomes an 8-bit omni image through an
:class:`~jaxloc.vision.OmniCamera` (:func:`~jaxloc.vision.panorama_to_omni_uint8`): the
camera body is the inner circle and the elevation falls linearly with the radius, to the
ground at the rim (:func:`elevation_radius`). The features count only the pixels of a
mask (:func:`omni_mask`): inside the mirror circle, outside an inner circle (the body,
or enlarged to hide the sky above some elevation) and off the robot's superstructure.
An omni image has ``2 pi r`` pixels per ring of radius ``r``, so the low elevations at
the rim weigh more than those near the centre (a panorama would weight every row
equally).

Each masked image gives three histograms (R, G, B) of ``bins`` levels, of the raw bytes
or of the chromaticity ``(R, G, B) / (R + G + B)``, each band normalised to sum 1
(:func:`omni_colour_histograms`; :func:`omni_colour_features` for a batch).

Example:
    >>> camera = OmniCamera.create(cx=79.5, cy=79.5, inner_radius=10.0, outer_radius=78.0,
    ...                            image_height=160, image_width=160, panorama_height=40,
    ...                            panorama_width=256)
    >>> from jaxloc.vision import superstructure_bitmap
    >>> inner = elevation_radius(35.0, 10.0, 78.0, elevation_max_deg=60.0, elevation_min_deg=15.0)
    >>> round(inner, 2)                              # pixels: no sky above 35 deg inside it
    32.67
    >>> mask = omni_mask(camera, superstructure_bitmap(camera, [(180.0, 14.0)]), inner)
    >>> panoramas = jnp.asarray(np.random.default_rng(0).uniform(size=(3, 40, 256, 3)),
    ...                         jnp.float32)          # [P, 40, 256, 3], e.g. rendered
    >>> raw, chromaticity = omni_colour_features(panoramas, camera, mask, 256, batch_size=64)
    >>> raw.shape, chromaticity.shape, round(float(raw[0, 0].sum()), 4)   # [P, 3, 256], sum 1
    ((3, 3, 256), (3, 3, 256), 1.0)
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from jaxloc.batching import map_batched
from jaxloc.features.histograms import color_histogram, normalize_counts
from jaxloc.vision import OmniCamera, image_mask, panorama_to_omni_uint8

__all__ = ["elevation_radius", "omni_colour_features", "omni_colour_histograms", "omni_mask"]


def elevation_radius(
    elevation_deg: float,
    inner_radius: float,
    outer_radius: float,
    elevation_max_deg: float,
    elevation_min_deg: float,
) -> float:
    """The omni-image radius (pixels) at which a panorama of elevations
    ``+elevation_max_deg`` (at ``inner_radius``) .. ``-elevation_min_deg`` (at
    ``outer_radius``) shows ``elevation_deg``: ``r = r_in + (r_out - r_in) (e_max - e) /
    (e_max + e_min)``."""
    top, bottom = elevation_max_deg, elevation_min_deg
    return inner_radius + (outer_radius - inner_radius) * (top - elevation_deg) / (top + bottom)


def omni_mask(
    camera: OmniCamera, superstructure=None, inner_radius: float | None = None
) -> Bool[np.ndarray, "H W"]:
    """The pixels that count, ``[H, W]`` (NumPy): inside ``camera``'s outer circle,
    outside the larger of its inner circle and ``inner_radius``, and off
    ``superstructure`` (:func:`~jaxloc.vision.superstructure_bitmap`)."""
    inner = float(camera.inner_radius)
    if inner_radius is not None:
        inner = max(float(inner_radius), inner)
    masking = OmniCamera.create(
        cx=float(camera.cx),
        cy=float(camera.cy),
        inner_radius=inner,
        outer_radius=float(camera.outer_radius),
        image_height=camera.image_height,
        image_width=camera.image_width,
    )
    return np.asarray(image_mask(masking, superstructure))


def omni_colour_histograms(
    panorama: Float[Array, "Hp Wp 3"], camera: OmniCamera, mask: Bool[Array, "H W"], bins: int
) -> tuple[Float[Array, "3 bins"], Float[Array, "3 bins"]]:
    """Raw and chromaticity R, G, B histograms ``[3, bins]`` (each band sums to 1) of the
    ``mask`` pixels of the 8-bit omni image of ``panorama``."""
    image = panorama_to_omni_uint8(panorama, camera)
    raw = color_histogram(image, mask, bins)
    chromaticity = color_histogram(image, mask, bins, normalize=True)
    return normalize_counts(raw), normalize_counts(chromaticity)


@functools.partial(jax.jit, static_argnames="bins")
def _features_chunk(panoramas, camera, mask, bins):
    return jax.vmap(lambda p: omni_colour_histograms(p, camera, mask, bins))(panoramas)


def omni_colour_features(
    panoramas: Float[Array, "P Hp Wp 3"],
    camera: OmniCamera,
    mask: Bool[Array, "H W"],
    bins: int,
    batch_size: int = 64,
) -> tuple[Float[Array, "P 3 bins"], Float[Array, "P 3 bins"]]:
    """:func:`omni_colour_histograms` of every panorama, ``batch_size`` at a time (one
    compiled shape whatever ``P``): raw and chromaticity histograms ``[P, 3, bins]``."""
    return map_batched(
        _features_chunk,
        panoramas,
        camera,
        jnp.asarray(mask),
        bins,
        batch_size=batch_size,
        in_axes=(0, None, None, None),
        method="loop",
        vectorized=True,
        jit=False,
    )
