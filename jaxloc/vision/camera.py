"""Omnidirectional (catadioptric) camera: unwarping to a panorama, masks, rendering.

A camera looking up into a curved mirror sees the robot's surroundings as a ring
(an annulus) around the mirror centre; the inner disc shows the camera itself.
Appearance-based localization compares panoramas unwarped from that ring (Blaer &
Allen 2002; Schenderlein et al. 2007). This module maps between the two images.

Conventions (every function here follows them):

- Omni image: shape ``[H, W]`` or ``[H, W, C]``; image x to the right, y down; pixel
  centres at integer coordinates (as ``cv2.remap``). The mirror centre is
  ``(cx, cy)`` in pixels; the useful pixels form the annulus
  ``inner_radius <= r <= outer_radius`` around it.
- Panorama: shape ``[Hp, Wp]`` or ``[Hp, Wp, C]``. Column ``j`` covers bearing
  ``phi_j = 2 pi j / Wp`` in the robot frame; bearings increase counter-clockwise
  (to the left), column 0 is robot forward.
- Panorama row 0 (top) is the outer radius (highest elevation), the last row the
  inner radius; rows are linearly spaced in radius and sample at pixel centres:
  ``r_i = outer - (i + 0.5) (outer - inner) / Hp``.
- Omni image pixel for ``(r, phi)``: ``x = cx + r cos(phi)``, ``y = cy - r sin(phi)``.

Images may be floating point (kept as they are) or ``uint8``, which is converted to
float32 in ``[0, 1]`` (divided by 255); other integer and bool images are rejected
with a ``ValueError``, as are shapes that do not match the camera. These checks
read only shapes and dtypes, so they run (once, at trace time) under ``jit`` too.

Sampling is bilinear everywhere: :func:`remap_bilinear` is the JAX twin of
``cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
borderValue=0)``; it is linear in the image and piecewise linear in the sample
points, so :func:`unwarp` has gradients with respect to the image and to the
camera's centre and radii.

Example:
    >>> camera = OmniCamera.create(cx=40.0, cy=32.0, inner_radius=8.0,
    ...                            outer_radius=30.0, image_height=64, image_width=80,
    ...                            panorama_height=16, panorama_width=72)
    >>> image = np.random.default_rng(0).uniform(size=(64, 80, 3)).astype(np.float32)
    >>> panorama = jax.jit(unwarp)(image, camera)
    >>> panorama.shape                                       # [Hp, Wp, 3]
    (16, 72, 3)
    >>> mast = np.zeros((64, 80), bool); mast[30:35, 40:] = True   # straight ahead
    >>> valid = panorama_mask(camera, mast)                  # [Hp, Wp] bool
    >>> valid[:, [0, 1, 36]].sum(axis=0).tolist()            # columns 0 and 1 see the mast
    [0, 0, 15]
    >>> turned = rotate_panorama(panorama, jnp.pi / 2)       # robot turned left 90 deg
    >>> bool(jnp.allclose(turned[:, 0], panorama[:, 18]))    # 18 = 72 / 4 columns
    True
"""

from __future__ import annotations

import math
import numbers

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Bool, Float

from jaxloc.geometry import wrap_angle_np

__all__ = [
    "OmniCamera",
    "annulus_mask",
    "as_float_image",
    "image_mask",
    "panorama_bearings",
    "panorama_mask",
    "panorama_radii",
    "panorama_sample_points",
    "remap_bilinear",
    "rotate_panorama",
    "unwarp",
    "unwarp_maps",
    "warp_to_omni",
    "panorama_to_omni_uint8",
    "superstructure_bitmap",
]

_TWO_PI = 2.0 * math.pi


@struct.dataclass
class OmniCamera:
    """Geometry of a catadioptric camera's image and of its unwarped panorama.

    The array fields (pixels, float32 scalars) are the differentiable parameters:
    ``cx, cy`` the mirror centre and ``inner_radius < outer_radius`` the annulus of
    useful pixels. They are stored as the readable values, not unconstrained ones:
    they are geometry, fitted (if at all) by small gradient steps from a measured
    start, and :meth:`create` enforces the constraints. The sizes are static.

    The outer circle may extend past the image border (a 4:3 sensor under a round
    mirror usually clips it); samples that fall outside the image read 0 and are
    marked invalid by :func:`panorama_mask`.

    Example:
        >>> camera = OmniCamera.create(cx=40.0, cy=32.0, inner_radius=8.0,
        ...                            outer_radius=30.0, image_height=64, image_width=80)
        >>> camera.panorama_height, camera.panorama_width     # the defaults
        (22, 188)
    """

    cx: Float[Array, ""]
    cy: Float[Array, ""]
    inner_radius: Float[Array, ""]
    outer_radius: Float[Array, ""]
    image_height: int = struct.field(pytree_node=False)
    image_width: int = struct.field(pytree_node=False)
    panorama_height: int = struct.field(pytree_node=False)
    panorama_width: int = struct.field(pytree_node=False)

    @classmethod
    def create(
        cls,
        cx: float,
        cy: float,
        inner_radius: float,
        outer_radius: float,
        image_height: int,
        image_width: int,
        panorama_height: int | None = None,
        panorama_width: int | None = None,
    ) -> OmniCamera:
        """Build from pixel values, checking them.

        Requirements (each violation raises ``ValueError`` naming the field):
        sizes are positive integers; all values are finite; ``0 <= inner_radius <
        outer_radius`` (``inner_radius = 0`` means no central hole); the centre lies
        on the image, ``-0.5 <= cx <= W - 0.5`` and ``-0.5 <= cy <= H - 0.5``; and
        ``inner_radius`` is below the distance from the centre to the farthest image
        corner, so that some of the annulus is on the image. The outer circle may
        leave the image.

        Default panorama size: one row per pixel of radius,
        ``Hp = max(1, round(outer - inner))``, and one column per pixel of the outer
        circumference, ``Wp = max(1, round(2 pi outer))``.
        """
        image_height = _check_size("OmniCamera image_height", image_height)
        image_width = _check_size("OmniCamera image_width", image_width)
        cx = _check_finite("OmniCamera cx", cx)
        cy = _check_finite("OmniCamera cy", cy)
        inner_radius = _check_finite("OmniCamera inner_radius", inner_radius)
        outer_radius = _check_finite("OmniCamera outer_radius", outer_radius)
        if inner_radius < 0.0:
            raise ValueError(f"OmniCamera inner_radius must be >= 0 pixels, got {inner_radius}")
        if outer_radius <= inner_radius:
            raise ValueError(
                f"OmniCamera outer_radius must be greater than inner_radius ({inner_radius}), "
                f"got {outer_radius}"
            )
        if not -0.5 <= cx <= image_width - 0.5:
            raise ValueError(
                f"OmniCamera cx must lie on the image, in [-0.5, {image_width - 0.5}] "
                f"(image_width {image_width}), got {cx}"
            )
        if not -0.5 <= cy <= image_height - 0.5:
            raise ValueError(
                f"OmniCamera cy must lie on the image, in [-0.5, {image_height - 0.5}] "
                f"(image_height {image_height}), got {cy}"
            )
        farthest = math.hypot(
            max(cx + 0.5, image_width - 0.5 - cx), max(cy + 0.5, image_height - 0.5 - cy)
        )
        if inner_radius >= farthest:
            raise ValueError(
                f"OmniCamera inner_radius ({inner_radius}) leaves no annulus on the image: the "
                f"farthest image corner is {farthest:.2f} pixels from the centre"
            )
        if panorama_height is None:
            panorama_height = max(1, round(outer_radius - inner_radius))
        if panorama_width is None:
            panorama_width = max(1, round(_TWO_PI * outer_radius))
        panorama_height = _check_size("OmniCamera panorama_height", panorama_height)
        panorama_width = _check_size("OmniCamera panorama_width", panorama_width)
        scalar = lambda value: jnp.asarray(value, jnp.float32)
        return cls(
            scalar(cx),
            scalar(cy),
            scalar(inner_radius),
            scalar(outer_radius),
            image_height,
            image_width,
            panorama_height,
            panorama_width,
        )

    @property
    def image_shape(self) -> tuple[int, int]:
        """``(H, W)`` of the omni image."""
        return (self.image_height, self.image_width)

    @property
    def panorama_shape(self) -> tuple[int, int]:
        """``(Hp, Wp)`` of the panorama."""
        return (self.panorama_height, self.panorama_width)


# --------------------------------------------------------------------------- checks


def _check_size(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _check_finite(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


def _check_camera(camera: OmniCamera) -> None:
    """Type check, and a NaN/inf check of the parameters when they are concrete.

    Under ``jit``/``grad``/``vmap`` the parameters are tracers and only the type is
    checked; :meth:`OmniCamera.create` has already vetted the values it built.
    """
    if not isinstance(camera, OmniCamera):
        raise ValueError(f"camera must be an OmniCamera, got {type(camera).__name__}")
    for field in ("cx", "cy", "inner_radius", "outer_radius"):
        value = getattr(camera, field)
        if isinstance(value, jax.core.Tracer):
            continue
        if not np.all(np.isfinite(np.asarray(value))):
            raise ValueError(f"OmniCamera {field} must be finite, got {np.asarray(value)}")


def as_float_image(image, name: str = "image") -> Float[Array, "H W *C"]:
    """``image`` as a floating-point JAX array: floats unchanged, ``uint8`` / 255.

    Other integer dtypes and bool are rejected (their scale is ambiguous), as is a
    rank other than 2 or 3. Only the dtype and shape are read, so this works on
    tracers.
    """
    image = jnp.asarray(image)
    if image.ndim not in (2, 3):
        raise ValueError(f"{name} must have shape [H, W] or [H, W, C], got {tuple(image.shape)}")
    if image.dtype == jnp.uint8:
        return image.astype(jnp.float32) / 255.0
    if not jnp.issubdtype(image.dtype, jnp.floating):
        raise ValueError(
            f"{name} must be floating point (or uint8, read as value / 255), got dtype "
            f"{image.dtype}"
        )
    return image


def _check_shape(name: str, array, expected: tuple[int, int], what: str) -> None:
    if tuple(array.shape[:2]) != expected:
        raise ValueError(
            f"{name} must have shape [{expected[0]}, {expected[1]}] or "
            f"[{expected[0]}, {expected[1]}, C] ({what}), got {tuple(array.shape)}"
        )


def _check_superstructure(superstructure, camera: OmniCamera) -> Bool[Array, "H W"]:
    superstructure = jnp.asarray(superstructure)
    if superstructure.dtype != jnp.bool_:
        raise ValueError(
            f"superstructure must be a bool array (True = blocked), got dtype "
            f"{superstructure.dtype}"
        )
    if tuple(superstructure.shape) != camera.image_shape:
        raise ValueError(
            f"superstructure must have the camera's image shape {list(camera.image_shape)}, "
            f"got {list(superstructure.shape)}"
        )
    return superstructure


# --------------------------------------------------------------------------- geometry


def panorama_bearings(camera: OmniCamera) -> Float[Array, "Wp"]:  # noqa: F821
    """Bearing of each panorama column, ``phi_j = 2 pi j / Wp`` (radians, CCW), ``[Wp]``."""
    dtype = jnp.result_type(camera.cx)
    return jnp.arange(camera.panorama_width, dtype=dtype) * (_TWO_PI / camera.panorama_width)


def panorama_radii(camera: OmniCamera) -> Float[Array, "Hp"]:  # noqa: F821
    """Mirror radius of each panorama row, ``r_i = outer - (i + 0.5)(outer - inner) / Hp``."""
    rows = jnp.arange(camera.panorama_height, dtype=jnp.result_type(camera.outer_radius)) + 0.5
    step = (camera.outer_radius - camera.inner_radius) / camera.panorama_height
    return camera.outer_radius - rows * step


def panorama_sample_points(
    camera: OmniCamera,
) -> tuple[Float[Array, "Hp Wp"], Float[Array, "Hp Wp"]]:
    """Omni-image coordinates ``(x, y)`` sampled by each panorama pixel, ``[Hp, Wp]`` each.

    ``x = cx + r_i cos(phi_j)``, ``y = cy - r_i sin(phi_j)``. Traceable and
    differentiable in the camera; :func:`unwarp_maps` is the NumPy copy for OpenCV.
    """
    radii = panorama_radii(camera)[:, None]
    bearings = panorama_bearings(camera)[None, :]
    map_x = camera.cx + radii * jnp.cos(bearings)
    map_y = camera.cy - radii * jnp.sin(bearings)
    return map_x, map_y


def unwarp_maps(camera: OmniCamera) -> tuple[np.ndarray, np.ndarray]:
    """``(map_x, map_y)``, float32 NumPy ``[Hp, Wp]``, ready for ``cv2.remap``.

    ``cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)``
    then gives the same panorama as :func:`unwarp`. OpenCV does not take JAX arrays,
    so this returns host arrays and cannot be traced; use
    :func:`panorama_sample_points` inside ``jit``.
    """
    _check_camera(camera)
    map_x, map_y = panorama_sample_points(camera)
    return np.asarray(map_x, np.float32), np.asarray(map_y, np.float32)


def _bilinear_corners(map_x, map_y, height: int, width: int):
    """The four neighbours of each sample point: ``(flat index, weight, on image)``.

    Weights are the bilinear ones, ``(1 - fx)(1 - fy)``, ``fx (1 - fy)``, ... with
    ``x0 = floor(x)``, ``fx = x - x0``; off-image neighbours get index 0 and
    ``on image = False``.
    """
    x0 = jnp.floor(map_x)
    y0 = jnp.floor(map_y)
    fx = map_x - x0
    fy = map_y - y0
    corners = []
    for dy, wy in ((0, 1.0 - fy), (1, fy)):
        for dx, wx in ((0, 1.0 - fx), (1, fx)):
            col = x0 + dx
            row = y0 + dy
            on_image = (col >= 0) & (col <= width - 1) & (row >= 0) & (row <= height - 1)
            col = jnp.clip(col, 0, width - 1).astype(jnp.int32)
            row = jnp.clip(row, 0, height - 1).astype(jnp.int32)
            corners.append((row * width + col, wx * wy, on_image))
    return corners


def remap_bilinear(
    image: Float[Array, "H W *C"], map_x: Float[Array, "*S"], map_y: Float[Array, "*S"]
) -> Float[Array, "..."]:
    """Bilinear sample of ``image`` at ``(map_x[k], map_y[k])``, zero outside the image.

    ``I(x, y) = sum_{a, b in {0, 1}} w_a(fx) w_b(fy) I[y0 + b, x0 + a]`` with
    ``w_0(f) = 1 - f``, ``w_1(f) = f`` and ``I = 0`` off the image: the same as
    ``cv2.remap(..., cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)``.
    ``image`` is ``[H, W]`` or ``[H, W, C]`` (validated as in :func:`as_float_image`);
    the maps share one shape ``S``; the result is ``[*S]`` or ``[*S, C]``.
    """
    image = as_float_image(image)
    map_x = jnp.asarray(map_x)
    map_y = jnp.asarray(map_y)
    if map_x.shape != map_y.shape:
        raise ValueError(
            f"map_x and map_y must have the same shape, got {map_x.shape} and {map_y.shape}"
        )
    height, width = image.shape[:2]
    flat = image.reshape((height * width,) + image.shape[2:])
    out = None
    for index, weight, on_image in _bilinear_corners(map_x, map_y, height, width):
        weight = jnp.where(on_image, weight, 0.0)
        if image.ndim == 3:
            weight = weight[..., None]
        term = weight * flat[index]
        out = term if out is None else out + term
    return out.astype(jnp.result_type(image.dtype, map_x.dtype))


def unwarp(image: Float[Array, "H W *C"], camera: OmniCamera) -> Float[Array, "Hp Wp *C"]:
    """Panorama ``[Hp, Wp]`` or ``[Hp, Wp, C]`` unwarped from an omni image.

    ``P[i, j] = I(cx + r_i cos(phi_j), cy - r_i sin(phi_j))`` with bilinear sampling
    and 0 off the image (:func:`remap_bilinear`). Differentiable in the image and in
    ``cx, cy, inner_radius, outer_radius``; batch images with
    ``jax.vmap(unwarp, in_axes=(0, None))``.
    """
    _check_camera(camera)
    image = as_float_image(image)
    _check_shape("image", image, camera.image_shape, "camera image_height, image_width")
    map_x, map_y = panorama_sample_points(camera)
    return remap_bilinear(image, map_x, map_y)


# --------------------------------------------------------------------------- masks


def _pixel_offsets(camera: OmniCamera):
    """Per image pixel ``(x - cx, cy - y)``: offset from the centre with y up, ``[H, W]``."""
    dtype = jnp.result_type(camera.cx)
    cols = jnp.arange(camera.image_width, dtype=dtype)[None, :]
    rows = jnp.arange(camera.image_height, dtype=dtype)[:, None]
    right = jnp.broadcast_to(cols - camera.cx, camera.image_shape)
    up = jnp.broadcast_to(camera.cy - rows, camera.image_shape)
    return right, up


def annulus_mask(camera: OmniCamera) -> Bool[Array, "H W"]:
    """Pixels whose centre lies in the annulus, ``inner <= |p - c| <= outer``, ``[H, W]``."""
    _check_camera(camera)
    right, up = _pixel_offsets(camera)
    squared = jnp.square(right) + jnp.square(up)
    return (squared >= jnp.square(camera.inner_radius)) & (
        squared <= jnp.square(camera.outer_radius)
    )


def superstructure_bitmap(camera: OmniCamera, wedges) -> np.ndarray:
    """Bool ``[H, W]`` (NumPy): True on a robot's fixed superstructure seen in the mirror.

    Each wedge ``(bearing_deg, width_deg)`` blocks every pixel whose bearing (robot
    frame, counter-clockwise, 0 = forward, the ``phi`` of this module) is within
    ``width_deg / 2`` of ``bearing_deg``, from the centre to the rim: a mast or a strut
    standing beside the mirror. Pass it to :func:`image_mask` / :func:`panorama_mask`.
    """
    rows, cols = np.mgrid[0 : camera.image_height, 0 : camera.image_width].astype(np.float64)
    bearing = np.arctan2(float(camera.cy) - rows, cols - float(camera.cx))
    blocked = np.zeros(camera.image_shape, bool)
    for centre_deg, width_deg in wedges:
        offset = wrap_angle_np(bearing - math.radians(centre_deg))
        blocked |= np.abs(offset) <= 0.5 * math.radians(width_deg)
    return blocked


def image_mask(camera: OmniCamera, superstructure=None) -> Bool[Array, "H W"]:
    """Useful omni-image pixels: the annulus minus the robot's superstructure.

    ``superstructure`` is an optional fixed bool ``[H, W]`` bitmap, True where the
    robot itself (mast, cables, the camera's support) blocks the view.
    """
    mask = annulus_mask(camera)
    if superstructure is not None:
        mask = mask & ~_check_superstructure(superstructure, camera)
    return mask


def panorama_mask(camera: OmniCamera, superstructure=None) -> Bool[Array, "Hp Wp"]:
    """Valid panorama pixels, ``[Hp, Wp]``.

    Rule: panorama pixel ``(i, j)`` is valid when every omni-image pixel that gets a
    positive bilinear weight in its sample (:func:`remap_bilinear`; up to four
    neighbours, fewer when the sample point has an integer coordinate) lies on the
    image and is valid in :func:`image_mask`. A valid panorama pixel therefore does
    not depend on any masked or off-image pixel; near the inner and outer circles
    and along the superstructure's edges some samples are lost.
    """
    valid_image = image_mask(camera, superstructure).reshape(-1)
    map_x, map_y = panorama_sample_points(camera)
    valid = jnp.ones(camera.panorama_shape, jnp.bool_)
    for index, weight, on_image in _bilinear_corners(
        map_x, map_y, camera.image_height, camera.image_width
    ):
        valid = valid & ((on_image & valid_image[index]) | (weight == 0))
    return valid


# --------------------------------------------------------------------------- rendering


def warp_to_omni(
    panorama: Float[Array, "Hp Wp *C"], camera: OmniCamera, fill_value: float = 0.0
) -> Float[Array, "H W *C"]:
    """Render an omni image ``[H, W]`` / ``[H, W, C]`` from a panorama (for simulation).

    The inverse of :func:`unwarp`'s mapping: each image pixel at offset ``(dx, dy) =
    (x - cx, cy - y)`` has ``r = |(dx, dy)|`` and ``phi = atan2(dy, dx) mod 2 pi``,
    hence fractional panorama coordinates

        u = phi Wp / (2 pi),    v = (outer - r) Hp / (outer - inner) - 0.5,

    read bilinearly: columns wrap around (column ``Wp - 1`` neighbours column 0),
    rows are clamped to ``[0, Hp - 1]`` (the half rows at the two circles repeat the
    edge rows). Pixels outside the annulus (:func:`annulus_mask`) get ``fill_value``.
    """
    _check_camera(camera)
    panorama = as_float_image(panorama, "panorama")
    _check_shape(
        "panorama", panorama, camera.panorama_shape, "camera panorama_height, panorama_width"
    )
    height, width = camera.panorama_shape
    right, up = _pixel_offsets(camera)
    squared = jnp.square(right) + jnp.square(up)
    positive = squared > 0.0
    # Double where: a pixel exactly at the centre keeps finite gradients.
    radius = jnp.where(positive, jnp.sqrt(jnp.where(positive, squared, 1.0)), 0.0)
    right_safe = jnp.where(positive, right, 1.0)
    up_safe = jnp.where(positive, up, 0.0)
    bearing = jnp.mod(jnp.arctan2(up_safe, right_safe), _TWO_PI)

    u = bearing * (width / _TWO_PI)
    u0 = jnp.floor(u)
    fu = u - u0
    col0 = jnp.mod(u0, width).astype(jnp.int32)
    col1 = jnp.mod(col0 + 1, width)

    v = (camera.outer_radius - radius) * height / (camera.outer_radius - camera.inner_radius) - 0.5
    v = jnp.clip(v, 0.0, height - 1)
    v0 = jnp.clip(jnp.floor(v), 0, max(height - 2, 0))
    fv = v - v0
    row0 = v0.astype(jnp.int32)
    row1 = jnp.minimum(row0 + 1, height - 1)

    if panorama.ndim == 3:
        fu, fv = fu[..., None], fv[..., None]
    upper = (1.0 - fu) * panorama[row0, col0] + fu * panorama[row0, col1]
    lower = (1.0 - fu) * panorama[row1, col0] + fu * panorama[row1, col1]
    value = (1.0 - fv) * upper + fv * lower
    inside = annulus_mask(camera)
    if panorama.ndim == 3:
        inside = inside[..., None]
    out = jnp.where(inside, value, fill_value)
    return out.astype(jnp.result_type(panorama.dtype, camera.cx))


def rotate_panorama(
    panorama: Float[Array, "Hp Wp *C"], angle: Float[Array, ""]
) -> Float[Array, "Hp Wp *C"]:
    """The panorama seen after the robot turns counter-clockwise by ``angle`` radians.

    A scene point at robot-frame bearing ``b`` is at ``b - angle`` after the turn,
    so the new panorama is ``P'(phi) = P(phi + angle)``: in columns,
    ``P'[:, j] = P[:, j + s]`` with ``s = angle Wp / (2 pi)`` (content moves to lower
    columns, wrapping around). Fractional ``s`` interpolates linearly between the
    two neighbouring columns, so the result is differentiable in ``angle``
    (piecewise linear; at integer ``s`` the gradient is the one-sided difference
    towards the next column).

    An integer ``s`` gives exactly ``jnp.roll(panorama, -s, axis=1)``: a shift within
    a few float ulps of an integer (as ``angle = 2 pi k / Wp`` computed in float
    gives) is snapped to it, with the gradient passed straight through.
    """
    panorama = as_float_image(panorama, "panorama")
    angle = jnp.asarray(angle)
    if angle.shape != ():
        raise ValueError(
            f"angle must be a scalar (vmap for several), got shape {tuple(angle.shape)}"
        )
    if not jnp.issubdtype(angle.dtype, jnp.floating):
        angle = angle.astype(jnp.float32)
    width = panorama.shape[1]
    shift = angle * (width / _TWO_PI)
    nearest = jnp.round(shift)
    tolerance = 8.0 * jnp.finfo(shift.dtype).eps * jnp.maximum(jnp.abs(shift), 1.0)
    shift = jnp.where(
        jnp.abs(shift - nearest) <= tolerance,
        shift + jax.lax.stop_gradient(nearest - shift),
        shift,
    )
    base = jnp.floor(shift)
    fraction = shift - base
    start = jnp.mod(base, width).astype(jnp.int32)
    columns = jnp.mod(jnp.arange(width, dtype=jnp.int32) + start, width)
    left = jnp.take(panorama, columns, axis=1)
    right = jnp.take(panorama, jnp.mod(columns + 1, width), axis=1)
    return (1.0 - fraction) * left + fraction * right


def panorama_to_omni_uint8(panorama: Float[Array, "Hp Wp C"], camera: OmniCamera):
    """The 8-bit omni image ``[H, W, C]`` (uint8) of a rendered panorama
    (:mod:`jaxloc.sim.panorama`: row 0 the highest elevation) seen through a mirror whose
    elevation rises *inwards* (the highest elevation at the inner circle, as in Blaer &
    Allen's camera): :func:`warp_to_omni` of the row-flipped panorama, clipped to
    ``[0, 1]`` and rounded to 0..255."""
    image = warp_to_omni(panorama[::-1], camera)
    return jnp.round(jnp.clip(image, 0.0, 1.0) * 255.0).astype(jnp.uint8)
