"""Wall texture from an omnidirectional panorama and the displacement along the wall.

The laser + omnicamera matcher of Olszewski, Siemiatkowska et al. ("Mobile robot
localization using laser range scanner and omnicamera"): the laser gives a wall line
(its normal bearing and distance), which a laser alone cannot place along its length;
the camera sees the wall's texture, and comparing the texture seen from two positions
gives the displacement along the wall.

1. :func:`wall_image`: inverse perspective from the panorama to wall coordinates. A wall
   point at along-wall coordinate ``w`` and height ``h`` (relative to the camera) is seen
   at bearing ``psi = wall_angle + atan(w / d)`` and elevation
   ``beta = atan(h / sqrt(d^2 + w^2))`` (the paper's ``w = d tan(psi)``,
   ``h = tan(beta) sqrt(d^2 + w^2)`` with ``psi`` measured from the normal); the panorama
   is resampled bilinearly on a regular ``(w, h)`` grid.
2. :func:`dct_features`: per column of the wall image, the first ``K = 8`` coefficients
   of the orthonormal DCT-II along the vertical axis,
   ``C(u) = alpha(u) sum_x f(x) cos(pi (2x + 1) u / (2N))``, ``alpha(0) = sqrt(1/N)``,
   ``alpha(u > 0) = sqrt(2/N)``.
3. :func:`shift_energies`, :func:`match_displacement`, :func:`soft_match_displacement`:
   the weighted feature distance ``E(x) = sum_i a_i ||f1(i) - f2(i + x)||^2 / sum_i a_i``
   over the overlapping columns for integer shifts ``x`` in ``[-max_shift, max_shift]``,
   with the paper's reliability weights ``a_i = 1 + R_i^2``; its hard arg-min (with a
   parabola for sub-column accuracy) or its soft-argmin (differentiable, learnable
   temperature).
4. :func:`texture_strength`: the along-wall contrast of a wall image, so that a caller
   can report "no measurement" on a textureless wall, where the matcher cannot work.

**Conventions.**

- Panorama (as :mod:`jaxloc.sim.panorama`): ``[H, W]`` grey or ``[H, W, C]``, float (or
  ``uint8``, read as ``k / 255``). Column ``j`` looks along the robot-frame bearing
  ``2 pi j / W`` (counter-clockwise from the heading); row ``i`` at elevation
  ``e_max - (i + 0.5)(e_max + e_min) / H``. Panoramas unwarped by
  :func:`jaxloc.vision.unwarp` are linear in mirror radius, not elevation: resample them
  to this convention (or calibrate the radius-elevation map) first.
- Wall frame: the wall is the line ``x cos(a) + y sin(a) = d`` in the robot frame
  (``a = wall_angle``, the bearing of the perpendicular foot point; ``d = wall_distance``
  ``> 0``), the paper's normal form ``(alpha, c)``. ``w`` is measured from the foot point,
  positive counter-clockwise (towards bearing ``a + pi/2``); ``h`` is the height above the
  camera centre (negative below it).
- Wall image: ``[R, M]`` (or ``[R, M, C]``), row 0 at the top (``h`` decreasing down the
  rows), column ``k`` at ``w_k = centre_m + (k + 1/2 - M/2) s`` with the column spacing
  ``s = width_m / M``. Pixels off the panorama (above or below its elevation range) or
  more than ``max_off_normal_deg`` from the normal are invalid and set to 0.
- Shifts: ``x`` is the column offset with ``i2(i + x) ~ i1(i)``: the texture of column
  ``i`` of the first image is found ``x`` columns further along ``+w`` in the second.
  For wall images taken with the same window (same ``centre_m`` relative to the foot
  point), the robot moved ``-x s`` metres along ``+w`` between the two (what
  :class:`WallMatch` calls ``displacement_m``).

**Validity.** Static problems (shapes, dtypes, sizes, a shift window larger than the
images allow) raise a ``ValueError``, and so does a concrete wall behind the camera
(``d <= 0``) or wholly outside its view. Conditions that depend on traced values (such a
wall under ``jit``/``vmap``, masks that leave too few overlapping columns, a textureless
wall) give finite outputs flagged invalid: an all-False mask, shifts marked invalid (their
energy is ``+inf``), a :class:`WallMatch` with ``valid = False``. Nothing returns NaN.

Example:
    >>> from jaxloc import sim
    >>> from jaxloc.features import to_gray
    >>> scene = sim.corridor_world(jax.random.key(1), length=8.0)  # textured walls
    >>> poses = jnp.array([[3.0, 0.7, 0.0], [3.2, 0.7, 0.0]])       # 0.2 m forward
    >>> panorama_before, panorama_after = sim.render_panoramas(scene.world, poses, 32, 256)
    >>> walls = [wall_image(to_gray(p), -jnp.pi / 2, 0.7, width_m=1.6, num_columns=32)
    ...          for p in (panorama_before, panorama_after)]   # the wall on the right
    >>> f1, f2 = (dct_features(w.image) for w in walls)          # [8, 32] each
    >>> match = match_displacement(f1, f2, max_shift=8, column_spacing=1.6 / 32,
    ...                            ranges=walls[0].ranges, valid1=walls[0].column_valid,
    ...                            valid2=walls[1].column_valid)
    >>> round(float(match.displacement_m), 2), bool(match.valid)  # metres along +w; measured
    (0.2, True)
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from jaxloc._validation import concrete, scalar, static_int, static_number

__all__ = [
    "ShiftEnergies",
    "WallImage",
    "WallMatch",
    "dct_features",
    "dct_matrix",
    "match_displacement",
    "shift_energies",
    "soft_match_displacement",
    "texture_strength",
    "wall_image",
]

_TWO_PI = 2.0 * math.pi
DEFAULT_ELEVATION_MAX_DEG = 40.0
DEFAULT_ELEVATION_MIN_DEG = 40.0
DEFAULT_MAX_OFF_NORMAL_DEG = 80.0
DEFAULT_MIN_DISTINCTNESS = 0.4


class WallImage(NamedTuple):
    """The texture of a wall resampled from a panorama (:func:`wall_image`).

    Fields:
        image: ``[R, M]`` or ``[R, M, C]`` wall image, row 0 at the top; 0 where invalid.
        valid: ``[R, M]`` bool, the pixels seen by the panorama.
        column_valid: ``[M]`` bool, columns whose every pixel is valid (use these for
            :func:`dct_features` and the matcher).
        along: ``[M]`` along-wall coordinate ``w_k`` of each column (metres).
        heights: ``[R]`` height ``h_i`` of each row relative to the camera (metres).
        ranges: ``[M]`` horizontal distance ``sqrt(d^2 + w_k^2)`` from the robot to each
            column, the ``R_i`` of the reliability weights ``1 + R_i^2``.
    """

    image: Float[Array, "R M *C"]
    valid: Bool[Array, "R M"]
    column_valid: Bool[Array, " M"]
    along: Float[Array, " M"]
    heights: Float[Array, " R"]
    ranges: Float[Array, " M"]


class ShiftEnergies(NamedTuple):
    """``energies [S]`` (``+inf`` where invalid) and ``valid [S]`` for shifts
    ``-max_shift, ..., max_shift`` (``S = 2 max_shift + 1``)."""

    energies: Float[Array, " S"]
    valid: Bool[Array, " S"]


class WallMatch(NamedTuple):
    """The displacement along the wall between two wall images.

    Fields:
        shift: ``[]`` columns, ``i2(i + shift) ~ i1(i)`` (sub-column after refinement or
            for the soft version); 0 when no shift is valid.
        shift_m: ``[]`` ``shift * column_spacing`` (metres).
        displacement_m: ``[]`` ``-shift_m``, how far the robot moved along ``+w`` from the
            first image to the second when both use the same window (same ``centre_m``);
            with windows centred at ``c1`` and ``c2`` it moved ``c1 - c2 - shift_m``.
        energy: ``[]`` ``E`` at the chosen shift (hard) or its expectation (soft); 0 when
            no shift is valid.
        distinctness: ``[]`` ``1 - E_min / mean_x E(x)`` over the valid shifts, in
            ``[0, 1]``; near 0 for a flat energy (a textureless wall).
        valid: ``[]`` bool: some shift is valid and ``distinctness >= min_distinctness``.
    """

    shift: Float[Array, ""]
    shift_m: Float[Array, ""]
    displacement_m: Float[Array, ""]
    energy: Float[Array, ""]
    distinctness: Float[Array, ""]
    valid: Bool[Array, ""]


# ---------------------------------------------------------------------------
# Input checks (static: shapes, dtypes, Python numbers).


def _check_scalar(name: str, value) -> Array:
    """A scalar that may be traced (a concrete one must be finite), as a float array."""
    array = scalar(name, value)
    if not jnp.issubdtype(array.dtype, jnp.floating):
        array = array.astype(jnp.float32)
    return array


def _check_float_image(name: str, image, allow_uint8: bool = False) -> Array:
    image = jnp.asarray(image)
    if image.ndim not in (2, 3) or min(image.shape) < 1:
        raise ValueError(f"{name} must have shape [H, W] or [H, W, C], got {tuple(image.shape)}")
    if allow_uint8 and image.dtype == jnp.uint8:
        return image.astype(jnp.float32) / 255.0
    if not jnp.issubdtype(image.dtype, jnp.floating):
        also = " (or uint8, read as k / 255)" if allow_uint8 else ""
        raise ValueError(f"{name} must be floating point{also}, got dtype {image.dtype}")
    if jnp.dtype(image.dtype).itemsize < 4:
        return image.astype(jnp.float32)
    return image


def _check_features(name: str, features) -> Array:
    features = jnp.asarray(features)
    if features.ndim not in (2, 3) or min(features.shape) < 1:
        raise ValueError(
            f"{name} must have shape [K, M] or [K, M, C] (column descriptors along axis 1), "
            f"got {tuple(features.shape)}"
        )
    if not jnp.issubdtype(features.dtype, jnp.floating):
        raise ValueError(f"{name} must be floating point, got dtype {features.dtype}")
    return features


def _check_column_mask(name: str, mask, columns: int) -> Array:
    if mask is None:
        return jnp.ones(columns, bool)
    mask = jnp.asarray(mask)
    if mask.shape != (columns,):
        raise ValueError(f"{name} must have shape [{columns}] (one per column), got {mask.shape}")
    if mask.dtype != jnp.bool_:
        raise ValueError(f"{name} must be bool (True = usable column), got dtype {mask.dtype}")
    return mask


def _safe_sqrt(x):
    """``sqrt(x)`` with a finite (zero) gradient at ``x = 0``."""
    positive = x > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


# ---------------------------------------------------------------------------
# Inverse perspective: panorama -> wall image.


def _wall_grid(width_m, num_columns, height_low, height_high, num_rows):
    """Column offsets from the window centre ``[M]`` and row heights ``[R]`` (NumPy)."""
    spacing = width_m / num_columns
    offsets = (np.arange(num_columns) + 0.5 - 0.5 * num_columns) * spacing
    row_step = (height_high - height_low) / num_rows
    heights = height_high - (np.arange(num_rows) + 0.5) * row_step
    return offsets, heights


def wall_image(
    panorama: Float[Array, "H W"] | Float[Array, "H W C"],
    wall_angle: Float[Array, ""] | float,
    wall_distance: Float[Array, ""] | float,
    width_m: float = 3.0,
    height_range_m: tuple[float, float] = (-0.4, 0.4),
    num_columns: int = 64,
    num_rows: int = 16,
    elevation_max_deg: float = DEFAULT_ELEVATION_MAX_DEG,
    elevation_min_deg: float = DEFAULT_ELEVATION_MIN_DEG,
    *,
    centre_m: Float[Array, ""] | float = 0.0,
    max_off_normal_deg: float = DEFAULT_MAX_OFF_NORMAL_DEG,
) -> WallImage:
    """Resample the panorama on a regular grid of wall coordinates (inverse perspective).

    For the wall ``x cos(a) + y sin(a) = d`` (robot frame, ``a = wall_angle``,
    ``d = wall_distance``), the wall point at along-wall coordinate ``w`` (from the
    perpendicular foot point, positive counter-clockwise) and height ``h`` (relative to the
    camera) is seen at

        psi  = a + atan(w / d),            column u = psi W / (2 pi)    (wraps around)
        beta = atan(h / sqrt(d^2 + w^2)),  row    v = (e_max - beta) H / (e_max + e_min) - 1/2

    (the paper's ``w = d tan(psi - a)``, ``h = tan(beta) sqrt(d^2 + w^2)``). The grid is
    ``w_k = centre_m + (k + 1/2 - M/2) width_m / M`` for the ``M = num_columns`` columns and
    ``h_i = h_high - (i + 1/2)(h_high - h_low) / R`` for the ``R = num_rows`` rows (row 0 at
    the top), ``(h_low, h_high) = height_range_m``. Each sample is bilinear in the
    panorama (bearing wraps around; rows are clamped to the first and last row centres).

    A pixel is valid where ``-1/2 <= v <= H - 1/2`` (inside the panorama's elevation
    range) and ``|atan(w / d)| <= max_off_normal_deg`` (in front of the camera, not at a
    grazing angle where the texture smears); invalid pixels are 0. The wall line must be
    the laser's: ``d > 0``. A concrete ``d <= 0`` or a concrete wall whose every pixel is
    invalid raises ``ValueError``; traced, they give an all-False mask (and ``d <= 0`` an
    all-zero image).

    Differentiable (almost everywhere: bilinear interpolation is piecewise linear) w.r.t.
    the panorama, ``wall_angle``, ``wall_distance`` and ``centre_m``. ``jit`` it with the
    sizes and angles static; ``vmap`` over panoramas or walls.

    Args:
        panorama: ``[H, W]`` grey or ``[H, W, C]`` (module conventions), float or ``uint8``.
        wall_angle: ``[]`` bearing of the wall's normal foot point in the robot frame (rad).
        wall_distance: ``[]`` perpendicular distance to the wall (m), ``> 0``.
        width_m: along-wall length of the window (static, m).
        height_range_m: ``(h_low, h_high)`` heights of the window relative to the camera
            (static, m).
        num_columns, num_rows: size of the wall image (static).
        elevation_max_deg, elevation_min_deg: the panorama's elevation range (static; as
            :func:`jaxloc.sim.render_panorama`).
        centre_m: ``[]`` along-wall coordinate of the window centre (may be traced).
        max_off_normal_deg: largest angle off the wall normal that is used (static).

    Returns:
        :class:`WallImage` with the image ``[R, M(, C)]`` in the panorama's float dtype.
    """
    panorama = _check_float_image("wall_image panorama", panorama, allow_uint8=True)
    wall_angle = _check_scalar("wall_image wall_angle", wall_angle)
    wall_distance = _check_scalar("wall_image wall_distance", wall_distance)
    centre_m = _check_scalar("wall_image centre_m", centre_m)
    width_m = static_number("wall_image width_m", width_m, low=0.0, low_open=True)
    try:
        height_low, height_high = (
            static_number("wall_image height_range_m", h) for h in height_range_m
        )
    except TypeError:
        raise ValueError(
            f"wall_image height_range_m must be a pair (h_low, h_high), got {height_range_m!r}"
        ) from None
    if not height_low < height_high:
        raise ValueError(
            f"wall_image height_range_m must have h_low < h_high, got {tuple(height_range_m)}"
        )
    num_columns = static_int("wall_image num_columns", num_columns)
    num_rows = static_int("wall_image num_rows", num_rows)
    top = static_number("wall_image elevation_max_deg", elevation_max_deg)
    bottom = static_number("wall_image elevation_min_deg", elevation_min_deg)
    if not (-90.0 < top < 90.0 and -90.0 < bottom < 90.0 and top + bottom > 0.0):
        raise ValueError(
            "wall_image elevation_max_deg and elevation_min_deg must be in (-90, 90) with a "
            f"positive sum (the vertical field of view), got {top} and {bottom}"
        )
    off_normal = static_number("wall_image max_off_normal_deg", max_off_normal_deg)
    if not 0.0 < off_normal < 90.0:
        raise ValueError(f"wall_image max_off_normal_deg must be in (0, 90), got {off_normal}")

    distance = concrete(wall_distance)
    centre = concrete(centre_m)
    if distance is not None:
        if distance <= 0.0:
            raise ValueError(
                f"wall_image wall_distance must be > 0 (the laser distance to the wall), "
                f"got {float(distance)}"
            )
        if centre is not None:
            offsets, heights = _wall_grid(width_m, num_columns, height_low, height_high, num_rows)
            along = float(centre) + offsets
            ranges = np.hypot(float(distance), along)
            beta = np.degrees(np.arctan2(heights[:, None], ranges[None, :]))
            seen = (beta <= top) & (beta >= -bottom)
            seen &= np.degrees(np.abs(np.arctan2(along, float(distance))))[None, :] <= off_normal
            if not np.any(seen):
                raise ValueError(
                    f"wall_image: no pixel of the wall window is in view (wall_distance "
                    f"{float(distance):g} m, centre_m {float(centre):g}, width_m {width_m:g}, "
                    f"height_range_m {tuple(height_range_m)}, elevation range "
                    f"[-{bottom:g}, {top:g}] deg, max_off_normal_deg {off_normal:g})"
                )
    dtype = panorama.dtype
    return _wall_image(
        panorama,
        wall_angle.astype(dtype),
        wall_distance.astype(dtype),
        centre_m.astype(dtype),
        width_m=width_m,
        height_low=height_low,
        height_high=height_high,
        num_columns=num_columns,
        num_rows=num_rows,
        top_deg=top,
        bottom_deg=bottom,
        off_normal_deg=off_normal,
    )


@functools.partial(
    jax.jit,
    static_argnames=(
        "width_m",
        "height_low",
        "height_high",
        "num_columns",
        "num_rows",
        "top_deg",
        "bottom_deg",
        "off_normal_deg",
    ),
)
def _wall_image(
    panorama,
    wall_angle,
    wall_distance,
    centre_m,
    *,
    width_m,
    height_low,
    height_high,
    num_columns,
    num_rows,
    top_deg,
    bottom_deg,
    off_normal_deg,
) -> WallImage:
    dtype = panorama.dtype
    grey = panorama.ndim == 2
    image = panorama[..., None] if grey else panorama
    height, width, channels = image.shape
    offsets, row_heights = _wall_grid(width_m, num_columns, height_low, height_high, num_rows)
    heights = jnp.asarray(row_heights, dtype)

    in_front = wall_distance > 0.0
    distance = jnp.where(in_front, wall_distance, 1.0)
    along = centre_m + jnp.asarray(offsets, dtype)  # [M]
    off_angle = jnp.arctan2(along, distance)  # [M]
    ranges = jnp.sqrt(distance * distance + along * along)  # [M], >= distance > 0
    columns = (wall_angle + off_angle) * (width / _TWO_PI)  # [M]
    elevation = jnp.arctan2(heights[:, None], ranges[None, :])  # [R, M]
    top, bottom = math.radians(top_deg), math.radians(bottom_deg)
    rows = (top - elevation) * (height / (top + bottom)) - 0.5  # [R, M]

    valid_column = in_front & (jnp.abs(off_angle) <= math.radians(off_normal_deg))
    valid = (rows >= -0.5) & (rows <= height - 0.5) & valid_column[None, :]

    column_floor = jnp.floor(columns)
    column_fraction = (columns - column_floor)[None, :, None]  # [1, M, 1]
    left = jnp.mod(column_floor.astype(jnp.int32), width)
    right = jnp.mod(left + 1, width)
    rows = jnp.clip(rows, 0.0, height - 1.0)
    top_row = jnp.clip(jnp.floor(rows), 0.0, max(height - 2, 0))
    row_fraction = (rows - top_row)[:, :, None]  # [R, M, 1]
    top_row = top_row.astype(jnp.int32)
    bottom_row = jnp.minimum(top_row + 1, height - 1)

    flat = image.reshape(height * width, channels)
    left = jnp.broadcast_to(left[None, :], (num_rows, num_columns))
    right = jnp.broadcast_to(right[None, :], (num_rows, num_columns))

    def at(row, column):
        return flat[row * width + column]  # [R, M, C]

    upper = (1.0 - column_fraction) * at(top_row, left) + column_fraction * at(top_row, right)
    lower = (1.0 - column_fraction) * at(bottom_row, left) + column_fraction * at(bottom_row, right)
    samples = (1.0 - row_fraction) * upper + row_fraction * lower
    samples = jnp.where(valid[:, :, None], samples, 0.0).astype(dtype)
    if grey:
        samples = samples[..., 0]
    return WallImage(
        image=samples,
        valid=valid,
        column_valid=jnp.all(valid, axis=0),
        along=along,
        heights=heights,
        ranges=ranges,
    )


# ---------------------------------------------------------------------------
# DCT features and texture strength.


@functools.lru_cache(maxsize=64)
def _dct_matrix_numpy(num_rows: int, num_coefficients: int) -> np.ndarray:
    rows = np.arange(num_rows, dtype=np.float64)
    frequencies = np.arange(num_coefficients, dtype=np.float64)
    basis = np.cos(np.pi * (2.0 * rows[None, :] + 1.0) * frequencies[:, None] / (2.0 * num_rows))
    scale = np.full(num_coefficients, math.sqrt(2.0 / num_rows))
    scale[0] = math.sqrt(1.0 / num_rows)
    matrix = scale[:, None] * basis
    matrix.setflags(write=False)
    return matrix


def dct_matrix(num_rows: int, num_coefficients: int = 8, dtype=jnp.float32) -> Float[Array, "K N"]:
    """Rows of the orthonormal DCT-II matrix, ``D[u, x] = alpha(u) cos(pi (2x + 1) u / (2N))``.

    ``alpha(0) = sqrt(1/N)``, ``alpha(u > 0) = sqrt(2/N)``; ``[K, N]`` with
    ``K = num_coefficients <= N = num_rows``. The full ``[N, N]`` matrix is orthogonal
    (``D D^T = I``). Built in float64 NumPy, returned in ``dtype``.
    """
    num_rows = static_int("dct_matrix num_rows", num_rows)
    num_coefficients = static_int("dct_matrix num_coefficients", num_coefficients)
    if num_coefficients > num_rows:
        raise ValueError(
            f"dct_matrix num_coefficients ({num_coefficients}) must be <= num_rows ({num_rows})"
        )
    return jnp.asarray(_dct_matrix_numpy(num_rows, num_coefficients), dtype)


def dct_features(
    wall_image: Float[Array, "N M"] | Float[Array, "N M C"], num_coefficients: int = 8
) -> Float[Array, "K M"] | Float[Array, "K M C"]:
    """Per-column orthonormal DCT-II of a wall image along its vertical axis (axis 0).

        C(u, m) = alpha(u) sum_{x=0}^{N-1} f(x, m) cos(pi (2x + 1) u / (2N)),  u < K,

    ``alpha(0) = sqrt(1/N)``, ``alpha(u > 0) = sqrt(2/N)`` (equation 3.1 of the paper), i.e.
    ``scipy.fft.dct(wall_image, type=2, norm="ortho", axis=0)[:K]``. Computed as one
    matmul with the precomputed ``[K, N]`` matrix (:func:`dct_matrix`, full float32
    precision on every backend): linear, so differentiable w.r.t. the image. Channels
    (a trailing axis) are transformed independently. Batch with ``vmap``.

    Args:
        wall_image: ``[N, M]`` or ``[N, M, C]`` float (row 0 at the top).
        num_coefficients: ``K`` in ``[1, N]`` (static); the paper keeps 8.

    Returns:
        ``[K, M]`` (or ``[K, M, C]``) in the image's float dtype.
    """
    image = _check_float_image("dct_features wall_image", wall_image)
    num_coefficients = static_int("dct_features num_coefficients", num_coefficients)
    num_rows = image.shape[0]
    if num_coefficients > num_rows:
        raise ValueError(
            f"dct_features num_coefficients ({num_coefficients}) must be <= the wall image "
            f"height N = {num_rows} (shape {tuple(image.shape)})"
        )
    return _dct_features(image, num_coefficients)


@functools.partial(jax.jit, static_argnums=1)
def _dct_features(image, num_coefficients: int):
    matrix = jnp.asarray(_dct_matrix_numpy(image.shape[0], num_coefficients), image.dtype)
    return jnp.tensordot(matrix, image, axes=1, precision=jax.lax.Precision.HIGHEST)


def texture_strength(
    wall_image: Float[Array, "N M"] | Float[Array, "N M C"],
    column_valid: Bool[Array, " M"] | None = None,
    num_coefficients: int = 8,
) -> Float[Array, ""]:
    """Along-wall contrast of a wall image: the RMS deviation of its columns' features.

        strength = sqrt( sum_{m in V} ||f(m) - f_bar||^2 / (N C |V|) ),

    ``f(m)`` the :func:`dct_features` of column ``m`` (``K`` coefficients, ``C`` channels),
    ``f_bar`` their mean over the valid columns ``V``. The DCT is orthonormal, so with
    ``K = N`` this is the RMS difference of the pixels from the mean column (Parseval),
    in the image's intensity units; with ``K < N`` it is that of the vertically low-passed
    image the matcher sees. It is 0 when every column looks alike: a plain wall, but also
    a wall with only horizontal stripes, which the matcher cannot place either. The DC
    coefficient counts: a door edge (two plain halves of different brightness) is texture
    for along-wall matching. Compare it with the image noise level (for noise of standard
    deviation ``sigma`` alone it is about ``sigma sqrt(K / N)``) to flag "no measurement".
    Returns 0 (not NaN) without valid columns; finite gradients everywhere.
    """
    features = dct_features(wall_image, num_coefficients)
    keep = _check_column_mask("texture_strength column_valid", column_valid, features.shape[1])
    return _texture_strength(features, keep, jnp.shape(wall_image)[0])


@functools.partial(jax.jit, static_argnums=2)
def _texture_strength(features, keep, num_rows: int):
    descriptors = _descriptors(features)  # [M, D]
    weight = keep.astype(descriptors.dtype)
    count = jnp.sum(weight)
    safe_count = jnp.maximum(count, 1.0)
    mean = jnp.sum(weight[:, None] * descriptors, axis=0) / safe_count
    squared = jnp.sum((descriptors - mean[None, :]) ** 2, axis=1)
    channels = descriptors.shape[1] // features.shape[0]
    variance = jnp.sum(weight * squared) / (safe_count * num_rows * channels)
    return _safe_sqrt(jnp.where(count > 0, variance, 0.0))


# ---------------------------------------------------------------------------
# Displacement along the wall.


def _descriptors(features) -> Float[Array, "M D"]:
    """Column descriptors ``[M, D]`` of ``[K, M]`` or ``[K, M, C]`` features."""
    moved = jnp.moveaxis(features, 1, 0)
    return moved.reshape(moved.shape[0], -1)


def _overlap(columns1: int, columns2: int, shift: int) -> int:
    """How many columns ``i`` of image 1 have ``0 <= i + shift < columns2``."""
    return max(0, min(columns1, columns2 - shift) - max(0, -shift))


def _check_match_inputs(name, features1, features2, max_shift, ranges, valid1, valid2, min_overlap):
    features1 = _check_features(f"{name} features1", features1)
    features2 = _check_features(f"{name} features2", features2)
    if features1.ndim != features2.ndim or (
        features1.shape[:1] + features1.shape[2:] != features2.shape[:1] + features2.shape[2:]
    ):
        raise ValueError(
            f"{name}: features1 {tuple(features1.shape)} and features2 "
            f"{tuple(features2.shape)} must agree on every axis but the columns (axis 1)"
        )
    dtype = jnp.result_type(features1.dtype, features2.dtype)
    columns1, columns2 = features1.shape[1], features2.shape[1]
    max_shift = static_int(f"{name} max_shift", max_shift, minimum=0)
    if min_overlap is None:
        min_overlap = max(1, (min(columns1, columns2) + 1) // 2)
    min_overlap = static_int(f"{name} min_overlap", min_overlap)
    worst = min(_overlap(columns1, columns2, s) for s in (-max_shift, max_shift))
    if worst < min_overlap:
        raise ValueError(
            f"{name}: max_shift={max_shift} is too large for images of {columns1} and "
            f"{columns2} columns: the extreme shifts overlap in {worst} columns, fewer than "
            f"min_overlap={min_overlap} (use max_shift <= "
            f"{max(0, min(columns1, columns2) - min_overlap)} or a smaller min_overlap)"
        )
    if ranges is None:
        weights = jnp.ones(columns1, dtype)
    else:
        ranges = jnp.asarray(ranges)
        if ranges.shape != (columns1,):
            raise ValueError(
                f"{name} ranges must have shape [{columns1}] (one per column of features1), "
                f"got {tuple(ranges.shape)}"
            )
        if not jnp.issubdtype(ranges.dtype, jnp.floating):
            raise ValueError(f"{name} ranges must be floating point, got dtype {ranges.dtype}")
        weights = 1.0 + ranges.astype(dtype) ** 2
    valid1 = _check_column_mask(f"{name} valid1", valid1, columns1)
    valid2 = _check_column_mask(f"{name} valid2", valid2, columns2)
    return (
        _descriptors(features1.astype(dtype)),
        _descriptors(features2.astype(dtype)),
        weights,
        valid1,
        valid2,
        max_shift,
        min_overlap,
    )


@functools.partial(jax.jit, static_argnames=("max_shift", "min_overlap"))
def _energies(descriptors1, descriptors2, weights, valid1, valid2, max_shift, min_overlap):
    columns1, columns2 = descriptors1.shape[0], descriptors2.shape[0]
    shifts = np.arange(-max_shift, max_shift + 1)
    index = np.arange(columns1)[None, :] + shifts[:, None]  # [S, M1]
    inside = jnp.asarray((index >= 0) & (index < columns2))
    index = np.clip(index, 0, columns2 - 1)
    # ||f1(i) - f2(i + x)||^2 = |f1(i)|^2 + |f2(i + x)|^2 - 2 f1(i) . f2(i + x): the cross
    # terms of every shift are diagonals of one [M1, M2] Gram matrix (a matmul), read by
    # a static gather; ~8x fewer gathered elements than moving the [S, M1, D] descriptors.
    gram = descriptors1 @ descriptors2.T  # [M1, M2]
    norms1 = jnp.sum(descriptors1 * descriptors1, axis=-1)
    norms2 = jnp.sum(descriptors2 * descriptors2, axis=-1)
    flat = jnp.asarray(np.arange(columns1)[None, :] * columns2 + index)  # [S, M1]
    cross = gram.reshape(-1)[flat]
    squared = jnp.maximum(norms1[None, :] + norms2[flat % columns2] - 2.0 * cross, 0.0)
    index = jnp.asarray(index)
    used = inside & valid1[None, :] & valid2[index]
    weight = jnp.where(used, weights[None, :], 0.0)
    total = jnp.sum(weight, axis=1)
    count = jnp.sum(used, axis=1)
    valid = (count >= min_overlap) & (total > 0)
    energy = jnp.sum(weight * squared, axis=1) / jnp.where(valid, total, 1.0)
    return jnp.where(valid, energy, jnp.inf), valid


def shift_energies(
    features1: Float[Array, "K M1"] | Float[Array, "K M1 C"],
    features2: Float[Array, "K M2"] | Float[Array, "K M2 C"],
    max_shift: int,
    *,
    ranges: Float[Array, " M1"] | None = None,
    valid1: Bool[Array, " M1"] | None = None,
    valid2: Bool[Array, " M2"] | None = None,
    min_overlap: int | None = None,
) -> ShiftEnergies:
    """Weighted mean feature distance for every integer shift in ``[-max_shift, max_shift]``.

        E(x) = sum_{i in O(x)} a_i ||f1(i) - f2(i + x)||^2 / sum_{i in O(x)} a_i,
        a_i  = 1 + R_i^2,

    the paper's equation 4.4 normalised by the overlap: ``O(x)`` holds the columns ``i``
    of image 1 with ``0 <= i + x < M2`` (no wrap-around) that are valid in both images,
    and ``R_i = ranges[i]`` is the distance from the robot to column ``i`` of the first
    wall (:attr:`WallImage.ranges`; without ``ranges`` every ``a_i = 1``). A shift with
    fewer than ``min_overlap`` columns in ``O(x)`` is invalid (energy ``+inf``).

    Features are column descriptors along axis 1: :func:`dct_features` of two wall
    images, or the wall images themselves (``[N, M]``); a trailing channel axis is
    concatenated into the descriptor.

    Args:
        features1, features2: ``[K, M1(, C)]`` and ``[K, M2(, C)]`` float.
        max_shift: largest shift in columns (static); every shift must be able to
            overlap ``min_overlap`` columns, else ``ValueError``.
        ranges: optional ``[M1]`` distances ``R_i`` (metres).
        valid1, valid2: optional ``[M1]`` / ``[M2]`` bool column masks
            (:attr:`WallImage.column_valid`).
        min_overlap: fewest overlapping valid columns for a valid shift (static);
            default ``ceil(min(M1, M2) / 2)``.

    Returns:
        :class:`ShiftEnergies` ``(energies [S], valid [S])`` for shifts
        ``-max_shift, ..., max_shift``. Differentiable w.r.t. the features (and ranges)
        where valid.
    """
    inputs = _check_match_inputs(
        "shift_energies", features1, features2, max_shift, ranges, valid1, valid2, min_overlap
    )
    return ShiftEnergies(*_energies(*inputs))


def _distinctness(energies, valid):
    """``1 - E_min / mean E`` over the valid shifts, in ``[0, 1]``; 0 if flat or none."""
    safe = jnp.where(valid, energies, 0.0)
    count = jnp.sum(valid)
    mean = jnp.sum(safe) / jnp.maximum(count, 1)
    smallest = jnp.min(jnp.where(valid, energies, jnp.inf))
    positive = (count > 0) & (mean > 0)
    ratio = jnp.where(positive, smallest, 0.0) / jnp.where(positive, mean, 1.0)
    return jnp.where(positive, jnp.clip(1.0 - ratio, 0.0, 1.0), 0.0)


def _result(shift, column_spacing, energy, distinctness, any_valid, min_distinctness):
    valid = any_valid & (distinctness >= min_distinctness)
    shift = jnp.where(any_valid, shift, 0.0)
    shift_m = shift * column_spacing
    energy = jnp.where(any_valid, energy, 0.0)
    return WallMatch(shift, shift_m, -shift_m, energy, distinctness, valid)


def _check_spacing(name: str, column_spacing, dtype) -> Array:
    spacing = _check_scalar(f"{name} column_spacing", column_spacing)
    value = concrete(spacing)
    if value is not None and value <= 0:
        raise ValueError(f"{name} column_spacing must be > 0 (metres per column), got {value}")
    return spacing.astype(dtype)


def match_displacement(
    features1: Float[Array, "K M1"] | Float[Array, "K M1 C"],
    features2: Float[Array, "K M2"] | Float[Array, "K M2 C"],
    max_shift: int,
    *,
    column_spacing: Float[Array, ""] | float = 1.0,
    ranges: Float[Array, " M1"] | None = None,
    valid1: Bool[Array, " M1"] | None = None,
    valid2: Bool[Array, " M2"] | None = None,
    min_overlap: int | None = None,
    refine: bool = True,
    min_distinctness: float = DEFAULT_MIN_DISTINCTNESS,
) -> WallMatch:
    """The shift minimising :func:`shift_energies` (hard arg-min), optionally sub-column.

    ``x* = argmin_x E(x)`` over the valid shifts. With ``refine`` a parabola through
    ``E(x* - 1), E(x*), E(x* + 1)`` (when both neighbours are valid and it opens upwards)
    moves the estimate by ``(E(x*-1) - E(x*+1)) / (2 (E(x*-1) - 2 E(x*) + E(x*+1)))``,
    clipped to ``[-1/2, 1/2]``. The result is invalid when no shift is valid or the energy
    is too flat (``distinctness < min_distinctness``: a textureless or repetitive wall).
    The default 0.4 is a heuristic: on rendered corridors (64 columns, 8 coefficients,
    ``max_shift`` 16, pixel noise 0.02) a plain wall gave distinctness 0.07-0.18 and the
    faintest textured one (contrast 0.1) 0.74-0.91; fewer columns or more noise raise the
    plain wall's value. :func:`texture_strength` against the noise level is the direct
    test. On a V-shaped energy (sharp edges) the parabola is biased by up to about a
    fifth of a column; it still beats the integer arg-min for fractional shifts.
    A minimum on the edge of the window may mean the true shift lies beyond it: search a
    wider window or predict the window centre (``centre_m`` of :func:`wall_image`).

    Args: as :func:`shift_energies`, and
        column_spacing: ``[]`` metres per column (``width_m / num_columns``), may be traced.
        refine: parabola refinement (static).
        min_distinctness: threshold of :attr:`WallMatch.distinctness` for ``valid``.

    Returns:
        :class:`WallMatch`. Not differentiable in the shift (piecewise constant without
        ``refine``); see :func:`soft_match_displacement`.
    """
    name = "match_displacement"
    inputs = _check_match_inputs(
        name, features1, features2, max_shift, ranges, valid1, valid2, min_overlap
    )
    min_distinctness = static_number(f"{name} min_distinctness", min_distinctness)
    *arrays, max_shift, min_overlap = inputs
    spacing = _check_spacing(name, column_spacing, arrays[0].dtype)
    return _hard_match(
        *arrays, spacing, min_distinctness, max_shift=max_shift, min_overlap=min_overlap,
        refine=bool(refine),
    )  # fmt: skip


@functools.partial(jax.jit, static_argnames=("max_shift", "min_overlap", "refine"))
def _hard_match(
    descriptors1, descriptors2, weights, valid1, valid2, spacing, min_distinctness, *,
    max_shift, min_overlap, refine,
) -> WallMatch:  # fmt: skip
    energies, valid = _energies(
        descriptors1, descriptors2, weights, valid1, valid2, max_shift, min_overlap
    )
    dtype = energies.dtype
    any_valid = jnp.any(valid)
    best = jnp.argmin(jnp.where(valid, energies, jnp.inf))
    shift = (best - max_shift).astype(dtype)
    energy = energies[best]
    if refine and max_shift > 0:
        lower = jnp.maximum(best - 1, 0)
        upper = jnp.minimum(best + 1, 2 * max_shift)
        neighbours = (best > 0) & (best < 2 * max_shift) & valid[lower] & valid[upper]
        e_lower = jnp.where(neighbours, energies[lower], 0.0)
        e_upper = jnp.where(neighbours, energies[upper], 0.0)
        e_best = jnp.where(neighbours, energy, 0.0)
        curvature = e_lower - 2.0 * e_best + e_upper
        bends = neighbours & (curvature > 0)
        offset = 0.5 * (e_lower - e_upper) / jnp.where(bends, curvature, 1.0)
        shift = shift + jnp.where(bends, jnp.clip(offset, -0.5, 0.5), 0.0)
    distinctness = _distinctness(energies, valid)
    return _result(shift, spacing, energy, distinctness, any_valid, min_distinctness)


def soft_match_displacement(
    features1: Float[Array, "K M1"] | Float[Array, "K M1 C"],
    features2: Float[Array, "K M2"] | Float[Array, "K M2 C"],
    max_shift: int,
    log_temperature: Float[Array, ""] | float,
    *,
    column_spacing: Float[Array, ""] | float = 1.0,
    ranges: Float[Array, " M1"] | None = None,
    valid1: Bool[Array, " M1"] | None = None,
    valid2: Bool[Array, " M2"] | None = None,
    min_overlap: int | None = None,
    min_distinctness: float = DEFAULT_MIN_DISTINCTNESS,
) -> WallMatch:
    """Soft-argmin of :func:`shift_energies`: the expected shift under ``softmax(-E / T)``.

        p(x) = exp(-E(x) / T) / sum_{x' valid} exp(-E(x') / T),   shift = sum_x p(x) x,

    over the valid shifts, ``T = exp(log_temperature)`` in the units of ``E`` (squared
    feature units; reading ``E / T`` as a Gaussian negative log-likelihood, ``T`` is about
    twice the feature noise variance per column). Sub-column and differentiable w.r.t.
    the features, the ranges and ``log_temperature``; as ``T -> 0`` it tends to the hard
    arg-min. A large ``T`` pulls the estimate towards the window centre (the mean of the
    valid shifts), so keep the true shift well inside ``[-max_shift, max_shift]``.
    ``energy`` is the expected energy ``sum_x p(x) E(x)``. Without a valid shift the
    result is ``shift = 0``, ``valid = False``, with finite (zero) gradients.

    Args: as :func:`match_displacement`, and
        log_temperature: ``[]`` log of the softmax temperature (learnable, may be traced).
    """
    name = "soft_match_displacement"
    inputs = _check_match_inputs(
        name, features1, features2, max_shift, ranges, valid1, valid2, min_overlap
    )
    min_distinctness = static_number(f"{name} min_distinctness", min_distinctness)
    *arrays, max_shift, min_overlap = inputs
    dtype = arrays[0].dtype
    spacing = _check_spacing(name, column_spacing, dtype)
    log_temperature = _check_scalar(f"{name} log_temperature", log_temperature).astype(dtype)
    return _soft_match(
        *arrays, spacing, log_temperature, min_distinctness, max_shift=max_shift,
        min_overlap=min_overlap,
    )  # fmt: skip


@functools.partial(jax.jit, static_argnames=("max_shift", "min_overlap"))
def _soft_match(
    descriptors1, descriptors2, weights, valid1, valid2, spacing, log_temperature,
    min_distinctness, *, max_shift, min_overlap,
) -> WallMatch:  # fmt: skip
    energies, valid = _energies(
        descriptors1, descriptors2, weights, valid1, valid2, max_shift, min_overlap
    )
    dtype = energies.dtype
    any_valid = jnp.any(valid)
    safe = jnp.where(valid, energies, 0.0)
    logits = jnp.where(valid, -safe * jnp.exp(-log_temperature), jnp.finfo(dtype).min)
    logits = logits - jax.lax.stop_gradient(jnp.max(logits))
    weights = jnp.where(valid, jnp.exp(logits), 0.0)
    total = jnp.sum(weights)
    probabilities = weights / jnp.where(total > 0, total, 1.0)
    shifts = jnp.arange(-max_shift, max_shift + 1, dtype=dtype)
    shift = jnp.sum(probabilities * shifts)
    energy = jnp.sum(probabilities * safe)
    distinctness = _distinctness(energies, valid)
    return _result(shift, spacing, energy, distinctness, any_valid, min_distinctness)
