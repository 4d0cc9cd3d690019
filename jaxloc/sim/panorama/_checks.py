"""Input checks shared by the panorama renderer and image changes (static sizes, shapes)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxloc._validation import is_traced, static_number


def _static_or_traced(name: str, value, **bounds):
    """Check ``value`` when it is a static number; pass traced values through."""
    if is_traced(value) or (hasattr(value, "shape") and np.ndim(value) != 0):
        return value
    return static_number(name, value, **bounds)


def _array(name: str, value, shape: tuple, *, dtype=np.float32, minimum=None, positive=False):
    """A NumPy copy of ``value`` with the given shape (``None`` = any size), finite."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(array.shape, shape, strict=True)
    ):
        wanted = "[" + ", ".join("?" if s is None else str(s) for s in shape) + "]"
        raise ValueError(f"PanoramaWorld {name} must have shape {wanted}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"PanoramaWorld {name} must be finite")
    if positive and np.any(array <= 0):
        raise ValueError(f"PanoramaWorld {name} must be positive, got min {array.min():g}")
    if minimum is not None and np.any(array < minimum):
        raise ValueError(f"PanoramaWorld {name} must be >= {minimum:g}, got min {array.min():g}")
    return array.astype(dtype)


def _check_camera(height, width, elevation_max_deg, elevation_min_deg, max_layers):
    height = static_number("height", height, low=1, integer=True)
    width = static_number("width", width, low=1, integer=True)
    top = static_number("elevation_max_deg", elevation_max_deg, low=-90.0, high=90.0, low_open=True)
    bottom = static_number(
        "elevation_min_deg", elevation_min_deg, low=-90.0, high=90.0, low_open=True
    )
    if top >= 90.0 or bottom >= 90.0:
        raise ValueError(
            f"elevation_max_deg and elevation_min_deg must be below 90, got {top}, {bottom}"
        )
    if top + bottom <= 0.0:
        raise ValueError(
            "elevation_max_deg + elevation_min_deg (the vertical field of view) must be "
            f"positive, got {top} + {bottom}"
        )
    layers = static_number("max_layers", max_layers, low=1, integer=True)
    return height, width, top, bottom, layers


def _check_poses(poses, batched: bool):
    poses = jnp.asarray(poses)
    expected = "[P, 3]" if batched else "[3]"
    if (batched and (poses.ndim != 2 or poses.shape[1] != 3)) or (
        not batched and poses.shape != (3,)
    ):
        what = "poses" if batched else "pose"
        hint = "" if batched else " (use render_panoramas for a batch)"
        raise ValueError(
            f"{what} must have shape {expected} (x, y, theta), got {tuple(poses.shape)}{hint}"
        )
    if not jnp.issubdtype(poses.dtype, jnp.floating):
        poses = poses.astype(jnp.float32)
    return poses


def _check_panorama(panorama, name: str = "panorama"):
    panorama = jnp.asarray(panorama)
    if panorama.ndim != 3 or panorama.shape[2] != 3 or min(panorama.shape[:2]) < 1:
        raise ValueError(f"{name} must have shape [H, W, 3], got {tuple(panorama.shape)}")
    if not jnp.issubdtype(panorama.dtype, jnp.floating):
        raise ValueError(f"{name} must be floating point in [0, 1], got dtype {panorama.dtype}")
    return panorama
