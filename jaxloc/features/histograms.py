"""Colour and gradient-orientation histograms of images, and distances between histograms.

The appearance features of Blaer & Allen (ICRA 2002) and Schenderlein et al. (2007):

- **Colour histograms** (Blaer & Allen 2002): three 256-bin histograms (R, G, B) of the
  masked pixels of an omnidirectional image; outdoors each pixel is first mapped to its
  chromaticity ``(R, G, B) / (R + G + B)``, which removes global intensity changes.
  Images are compared with the L1 distance summed over the three bands.
- **Gradient-orientation histograms** (Schenderlein et al. 2007): Sobel gradients of a
  panorama; each pixel votes for its orientation bin with its magnitude
  ``M = sqrt(gx^2 + gy^2)``; one 16-bin histogram per vertical strip (6 strips).
  Features are compared with the chi-square distance per strip, and only the 3 smallest
  strip distances are summed (robust to occlusion).

Every hard (integer-binning) histogram has a soft counterpart with triangular kernel
votes that is differentiable w.r.t. the image and the kernel bandwidth, and every
distance is NaN-free at empty bins (``0 / 0 = 0``, ``0 log 0 = 0``).

**Binning conventions.**

- Float images are in ``[0, 1]``; value ``v`` goes to bin ``min(floor(v * bins), bins - 1)``
  (values outside ``[0, 1]`` are clipped into the first or last bin; :func:`color_histogram`
  refuses them where the image is concrete). These are the bins of
  ``numpy.histogram(v, bins, range=(0, 1))`` (its last bin is closed, so ``v = 1`` is
  counted, where ``cv2.calcHist`` with ranges ``[0, 1]`` drops it).
- ``uint8`` images hold the exact integer levels ``k`` (meaning ``k / 255``); level ``k``
  goes to bin ``(k * bins) // 256``, in integer arithmetic. This is exactly
  ``cv2.calcHist([image], [c], mask, [bins], [0, 256])`` for every ``bins``, and, with 256
  bins, bin ``k``. A float image ``k / 255`` (float32 or float64) gives the same histogram
  as its ``uint8`` image whenever ``bins`` divides 256 (``floor(k / 255 * 256) = k`` for
  ``k < 255`` with a margin of ``1 / 255`` that no rounding reaches; ``k = 255`` is clipped
  to the last bin); for other ``bins`` the two rules differ at some levels.
- Orientations ``theta = atan2(gy, gx)`` are in image coordinates (x to the right, y
  *down*, as ``cv2.Sobel`` computes them) and binned over ``[-pi, pi)``: bin ``k`` holds
  ``[-pi + 2 pi k / bins, -pi + 2 pi (k + 1) / bins)``; ``theta = pi`` (the same direction
  as ``-pi``, e.g. ``gy = +0, gx < 0``) goes to bin 0.
- Soft votes: with ``u`` the continuous bin coordinate (bin centres at the integers:
  ``u = v * bins - 1/2`` for colour, ``u = (theta + pi) bins / (2 pi) - 1/2`` for
  orientation), a pixel gives bin ``j`` the weight ``max(0, 1 - |u - j| / h) / Z`` with
  ``h`` the bandwidth in bins and ``Z`` the sum of those weights over ``j`` (so every
  pixel casts exactly one vote, as in the hard histogram). With ``h = 1`` this is linear
  interpolation between the two nearest bin centres; as ``h -> 1/2`` it tends to the hard
  histogram. Colour votes beyond the first or last bin centre are folded into that edge
  bin; orientation bins are circular. Each pixel touches ``2 * radius`` bins
  (``radius = ceil(h)`` by default), so memory is ``O(pixels * radius)``, never
  ``O(pixels * bins)``.

**Masks** are ``bool`` (or integer, nonzero = keep, as OpenCV's ``uint8`` masks) arrays of
shape ``[H, W]``. A mask that is a concrete array and selects no pixel raises
``ValueError``; under ``jit`` or ``vmap`` the mask is traced and cannot be inspected, and
an empty mask gives an all-zero histogram (every distance below then treats it as
empty bins, without NaN).

**Static arguments.** ``bins``, ``segments``, ``normalize``, ``soft``, ``radius``,
``border`` and ``k`` are Python values fixing shapes or code paths: mark them static
under ``jit`` (``functools.partial`` or ``static_argnames``). All shape checks run at
trace time, so they also work under ``jit``.

Example:
    >>> database = np.random.default_rng(0).integers(0, 256, (5, 24, 60, 3), np.uint8)  # [R]
    >>> mask = np.ones((24, 60), bool); mask[:4] = False               # the sky rows left out
    >>> image = database[3]                                            # a query from place 3
    >>> query = color_histogram(image, mask, normalize=True)           # [3, 256]
    >>> refs = jax.vmap(lambda im: color_histogram(im, mask, normalize=True))(database)
    >>> d = l1_distance(query[None], refs).sum(-1)                     # [R], summed over bands
    >>> d.shape, int(jnp.argmin(d))
    ((5,), 3)
    >>> gradients = jax.jit(jax.vmap(gradient_orientation_histogram))   # [6, 16] per panorama
    >>> ref_features = gradients(database.astype(np.float32) / 255)    # [R, 6, 16]
    >>> f = ref_features[3]                                            # the query's
    >>> d = smallest_k_sum(segment_distances(f[None], ref_features))   # [R]
    >>> d.shape, int(jnp.argmin(d))
    ((5,), 3)
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from jaxloc._validation import concrete, static_int
from jaxloc.geometry import atan2

__all__ = [
    "GRAY_WEIGHTS",
    "chi_square_distance",
    "chromaticity",
    "color_histogram",
    "gradient_orientation_histogram",
    "jeffrey_divergence",
    "l1_distance",
    "normalize_counts",
    "segment_distances",
    "smallest_k_sum",
    "sobel_gradients",
    "soft_color_histogram",
    "soft_smallest_k_sum",
    "to_gray",
    "weighted_segment_sum",
]

GRAY_WEIGHTS = (0.299, 0.587, 0.114)
"""Luma weights of R, G, B in :func:`to_gray` (ITU-R BT.601, OpenCV's ``RGB2GRAY``)."""

_BORDERS = ("reflect_101", "replicate", "wrap_columns")
_BISECTION_STEPS = 60


# ---------------------------------------------------------------------------
# Input checks (static: shapes, dtypes, Python arguments) and small helpers.


def _as_float(image) -> Array:
    """Float view of an image: ``uint8`` levels ``k`` become ``k / 255`` (float32)."""
    if image.dtype == jnp.uint8:
        return image.astype(jnp.float32) / 255.0
    if jnp.dtype(image.dtype).itemsize < 4:
        return image.astype(jnp.float32)
    return image


def _check_image_dtype(name: str, image) -> None:
    if not (image.dtype == jnp.uint8 or jnp.issubdtype(image.dtype, jnp.floating)):
        raise ValueError(
            f"{name} dtype must be uint8 (levels 0..255) or floating (values in [0, 1]), "
            f"got {image.dtype}"
        )


def _check_rgb(name: str, image) -> Array:
    image = jnp.asarray(image)
    if image.ndim != 3 or image.shape[-1] != 3:
        raise ValueError(f"{name} must have shape [H, W, 3] (RGB), got {tuple(image.shape)}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"{name} is empty: shape {tuple(image.shape)}")
    _check_image_dtype(name, image)
    return image


def _check_float_values(name: str, image, unit_range: bool) -> None:
    """A concrete float image must be finite and non-negative, and in ``[0, 1]`` when
    ``unit_range`` (its values are binned as they are, not as ratios)."""
    values = concrete(image)
    if values is None:
        return
    finite = np.isfinite(values)
    if not finite.all():
        raise ValueError(
            f"{name} holds {int(np.count_nonzero(~finite))} NaN or infinite values; "
            "expected finite values in [0, 1]"
        )
    low, high = float(values.min()), float(values.max())
    if low < 0.0 or (unit_range and high > 1.0):
        raise ValueError(
            f"{name} is a float image with values in [{low:g}, {high:g}]; float images must "
            "be in [0, 1] (pass uint8 levels 0..255, or divide by 255)"
        )


def _check_mask(name: str, mask, shape: tuple[int, int]) -> Array | None:
    """Validated mask as ``bool [H, W]`` (or ``None``); an all-False concrete mask raises."""
    if mask is None:
        return None
    known = mask if isinstance(mask, np.ndarray) else None
    mask = jnp.asarray(mask)
    if tuple(mask.shape) != tuple(shape):
        raise ValueError(
            f"{name} mask must have the image's shape [H, W] = {tuple(shape)}, "
            f"got {tuple(mask.shape)}"
        )
    if not (mask.dtype == jnp.bool_ or jnp.issubdtype(mask.dtype, jnp.integer)):
        raise ValueError(f"{name} mask must be bool or integer (nonzero = keep), got {mask.dtype}")
    if known is None:
        known = concrete(mask)
    if known is not None and not np.any(known):
        raise ValueError(f"{name} mask selects no pixels (all False): the histogram would be empty")
    return mask != 0


def _resolve_radius(name: str, bandwidth, radius) -> int:
    """Number of kernel taps on each side; checks the bandwidth when it is concrete."""
    value = concrete(bandwidth)
    if value is not None:
        if value.shape != ():
            raise ValueError(f"{name} bandwidth must be a scalar, got shape {value.shape}")
        value = float(value)
        if not (math.isfinite(value) and value > 0.5):
            raise ValueError(
                f"{name} bandwidth must be > 0.5 bins (so every pixel votes), got {value}"
            )
    if radius is None:
        if value is None:
            raise ValueError(
                f"{name}: bandwidth is traced (under jit or grad), so pass a static radius "
                "(an int >= the largest bandwidth) to fix the number of kernel taps"
            )
        return max(1, math.ceil(value))
    radius = static_int(f"{name} radius", radius)
    if value is not None and radius < value:
        raise ValueError(f"{name} radius ({radius}) must be >= bandwidth ({value})")
    return radius


def _triangular_votes(
    position: Float[Array, "P"], bandwidth, radius: int
) -> tuple[Array, Float[Array, "P T"]]:
    """Bins (unwrapped ints ``[P, 2 radius]``) and normalised triangular-kernel weights."""
    bandwidth = jnp.asarray(bandwidth, position.dtype)
    base = jnp.floor(position)
    offsets = jnp.arange(1 - radius, radius + 1, dtype=position.dtype)
    taps = base[:, None] + offsets[None, :]
    weights = jnp.maximum(1.0 - jnp.abs(position[:, None] - taps) / bandwidth, 0.0)
    total = jnp.sum(weights, axis=-1, keepdims=True)
    weights = weights / jnp.where(total > 0, total, 1.0)
    return taps.astype(jnp.int32), weights


# ---------------------------------------------------------------------------
# Colour histograms.


@jax.custom_batching.sequential_vmap
def _bincount_loop(index: Int[Array, "P"], weights: Array, zeros: Array) -> Array:
    return zeros.at[index].add(weights)


@jax.custom_vjp
def _bincount_vjp(index: Int[Array, "P"], weights: Array, zeros: Array) -> Array:
    return _bincount_loop(index, weights, zeros)


def _bincount_fwd(index, weights, zeros):
    return _bincount_loop(index, weights, zeros), index


def _bincount_bwd(index, cotangent):
    # d counts[k] / d weights[p] = [index[p] == k]: the cotangent gathered at the index.
    index_zero = np.zeros(index.shape, dtype=jax.dtypes.float0)
    return index_zero, cotangent[index], cotangent


_bincount_vjp.defvjp(_bincount_fwd, _bincount_bwd)


def _bincount(index: Int[Array, "P"], weights: Array, length: int) -> Float[Array, "K"]:
    """``counts[k] = sum_{p: index[p] = k} weights[p]``, ``[length]`` (a scatter-add).

    Under ``vmap`` the batch is looped (``jax.custom_batching.sequential_vmap``): XLA's
    CPU scatter with a batch dimension is several times slower per image than one 1-D
    scatter per image (``python -m experiments.bench --only histograms`` prints both). The
    derivative w.r.t. ``weights`` is written out (the cotangent gathered at ``index``),
    since the looped batching rule has no autodiff of its own; reverse mode only.
    """
    zeros = jnp.zeros(length, weights.dtype)
    if jnp.issubdtype(weights.dtype, jnp.integer):
        return _bincount_loop(index, weights, zeros)
    return _bincount_vjp(index, weights, zeros)


def chromaticity(image: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
    """Per-pixel chromaticity ``(R, G, B) / (R + G + B)``; black pixels get ``1/3`` each.

    Invariant to a global gain ``c > 0`` on the image. ``uint8`` levels are used as
    they are (the ratio does not depend on the ``1/255`` scale); the result is float
    (float32 unless the image is float64). Gradients are finite everywhere (zero at
    black pixels).
    """
    image = jnp.asarray(image)
    if image.ndim < 1 or image.shape[-1] != 3:
        raise ValueError(f"chromaticity image must have shape [..., 3], got {tuple(image.shape)}")
    _check_image_dtype("chromaticity image", image)
    rgb = image.astype(jnp.float32) if image.dtype == jnp.uint8 else _as_float(image)
    total = jnp.sum(rgb, axis=-1, keepdims=True)
    lit = total > 0
    return jnp.where(lit, rgb / jnp.where(lit, total, 1.0), 1.0 / 3.0)


def color_histogram(
    image: Float[Array, "H W 3"],
    mask: Array | None = None,
    bins: int = 256,
    normalize: bool = False,
) -> Float[Array, "3 bins"]:
    """Hard R, G, B histograms of the masked pixels: raw counts, float32 ``[3, bins]``.

    ``h[c, b] = #{pixels p in mask : bin(image[p, c]) = b}`` with the binning rules of
    the module docstring: float images in ``[0, 1]`` use ``min(floor(v bins), bins - 1)``;
    ``uint8`` images use ``(k bins) // 256``, equal to ``cv2.calcHist`` with ranges
    ``[0, 256]``. Counts are exact (accumulated in int32). For histograms that sum to 1
    use :func:`normalize_counts`. Not differentiable: see :func:`soft_color_histogram`.

    ``normalize=True`` means chromaticity: each pixel is first mapped to
    ``(R, G, B) / (R + G + B)`` (:func:`chromaticity`; black pixels ``1/3`` each), which
    removes a global gain, and that ratio is binned as a float value. It does not make
    the counts sum to 1 (that is :func:`normalize_counts`).

    A float value of exactly ``1.0`` goes to the last bin, as in ``numpy.histogram``
    with ``range=(0, 1)``; ``cv2.calcHist([image], [c], mask, [bins], [0, 1])`` treats
    the upper bound as open and drops it. Every other value in ``[0, 1)`` lands in the
    same bin as OpenCV's (for ``bins`` a power of two, where ``v bins`` is exact).

    Float images are checked where their values are known (a concrete array, not under
    ``jit`` or ``vmap``): a NaN, infinite or negative value raises ``ValueError``, and
    so does a value above 1 when ``normalize=False`` (an image in ``[0, 255]`` would
    fill the last bin; pass ``uint8`` levels or divide by 255). Under ``jit`` or
    ``vmap`` the values cannot be inspected: values outside ``[0, 1]`` are clipped into
    the first or last bin, and a pixel with a NaN or infinite channel is left out of all
    three bands, like a masked-out pixel, so ``mask.sum() - h.sum(-1)`` counts the
    pixels left out.

    Args:
        image: ``[H, W, 3]`` RGB, float in ``[0, 1]`` or ``uint8``.
        mask: optional ``[H, W]`` bool (or integer, nonzero = keep).
        bins: number of bins per band (static).
        normalize: bin chromaticity instead of the raw values (static).

    Raises:
        ValueError: a wrong shape or dtype, an empty concrete mask, or a concrete float
            image with non-finite or negative values (or, with ``normalize=False``,
            values above 1).

    Example:
        >>> image = np.array([[[0.0, 0.5, 1.0], [0.25, 0.25, 0.5]]], np.float32)  # [1, 2, 3]
        >>> color_histogram(image, bins=4)
        Array([[1., 1., 0., 0.],
               [0., 1., 1., 0.],
               [0., 0., 1., 1.]], dtype=float32)
        >>> color_histogram(image, bins=4, normalize=True).sum(-1)  # 2 pixels per band
        Array([2., 2., 2.], dtype=float32)
    """
    image = _check_rgb("color_histogram image", image)
    bins = static_int("color_histogram bins", bins)
    keep = _check_mask("color_histogram", mask, image.shape[:2])
    if image.dtype != jnp.uint8:
        _check_float_values("color_histogram image", image, unit_range=not normalize)
    if keep is None:
        keep = jnp.ones(image.shape[:2], bool)
    # Under vmap the whole per-image computation is looped, so that the index math
    # fuses with a 1-D scatter per image (a batched scatter is several times slower on the CPU).
    counts = jax.custom_batching.sequential_vmap(
        functools.partial(_hard_color_counts, bins=bins, normalize=normalize)
    )
    return counts(image, keep)


def _hard_color_counts(image, keep, *, bins: int, normalize: bool) -> Float[Array, "3 bins"]:
    if image.dtype == jnp.uint8 and not normalize:
        index = (image.astype(jnp.int32) * bins) // 256
    else:
        values = chromaticity(image) if normalize else _as_float(image)
        if image.dtype != jnp.uint8:
            # A pixel with a NaN or infinite channel is left out, like a masked-out pixel.
            finite = jnp.all(jnp.isfinite(image), axis=-1)
            keep = keep & finite
            values = jnp.where(finite[:, :, None], values, 0.0)
        index = jnp.clip(jnp.floor(values * bins), 0, bins - 1).astype(jnp.int32)
    index = index + (bins * jnp.arange(3, dtype=jnp.int32))[None, None, :]
    votes = jnp.broadcast_to(keep[:, :, None], index.shape).astype(jnp.int32)
    counts = jnp.zeros(3 * bins, jnp.int32).at[index.reshape(-1)].add(votes.reshape(-1))
    return counts.reshape(3, bins).astype(jnp.float32)


def soft_color_histogram(
    image: Float[Array, "H W 3"],
    mask: Array | None = None,
    bins: int = 256,
    bandwidth: float | Float[Array, ""] = 1.0,
    normalize: bool = False,
    radius: int | None = None,
) -> Float[Array, "3 bins"]:
    """Soft R, G, B histograms (triangular kernel votes), differentiable, ``[3, bins]``.

    With ``u = v bins - 1/2`` (bin centres ``(j + 1/2) / bins`` at integer ``u``), pixel
    value ``v`` gives bin ``j`` the vote ``max(0, 1 - |u - j| / h) / Z`` (``Z`` normalises
    each pixel's votes to 1), ``h = bandwidth`` in bins. ``bandwidth=1`` is linear
    interpolation between the two nearest bin centres; votes beyond the first or last
    centre go to that edge bin, so the counts sum to the number of masked pixels, like
    :func:`color_histogram`. Differentiable w.r.t. ``image`` (float) and ``bandwidth``
    (piecewise smooth: the kernel has kinks at ``|u - j| in {0, h}``).

    Args:
        image: ``[H, W, 3]`` RGB, float in ``[0, 1]`` (``uint8`` is read as ``k / 255``).
        mask: optional ``[H, W]`` bool.
        bins: number of bins per band (static).
        bandwidth: kernel half-width in bins, ``> 1/2``; may be a traced, learned scalar.
        normalize: bin chromaticity (:func:`chromaticity`) instead of the values (static).
        radius: taps on each side of a pixel (static, ``>= bandwidth``); default
            ``ceil(bandwidth)``, required when ``bandwidth`` is traced. Memory and time
            are ``O(H W radius)``.

    Returns:
        ``[3, bins]`` in the image's float dtype (float32 for ``uint8``).
    """
    image = _check_rgb("soft_color_histogram image", image)
    bins = static_int("soft_color_histogram bins", bins)
    keep = _check_mask("soft_color_histogram", mask, image.shape[:2])
    radius = _resolve_radius("soft_color_histogram", bandwidth, radius)
    values = chromaticity(image) if normalize else _as_float(image)
    taps, weights = _triangular_votes(values.reshape(-1) * bins - 0.5, bandwidth, radius)
    band = jnp.tile(jnp.arange(3, dtype=jnp.int32), image.shape[0] * image.shape[1])
    index = jnp.clip(taps, 0, bins - 1) + (bins * band)[:, None]
    if keep is not None:
        pixel_keep = jnp.repeat(keep.reshape(-1), 3)
        weights = jnp.where(pixel_keep[:, None], weights, 0.0)
    hist = _bincount(index.reshape(-1), weights.reshape(-1), 3 * bins)
    return hist.reshape(3, bins)


def normalize_counts(
    histogram: Float[Array, "... bins"], axis: int = -1
) -> Float[Array, "... bins"]:
    """``h / sum(h)`` along ``axis`` (sums to 1); an all-zero histogram stays zero (no NaN)."""
    histogram = jnp.asarray(histogram)
    if not jnp.issubdtype(histogram.dtype, jnp.floating):
        histogram = histogram.astype(jnp.float32)
    total = jnp.sum(histogram, axis=axis, keepdims=True)
    nonzero = total != 0
    return jnp.where(nonzero, histogram / jnp.where(nonzero, total, 1.0), 0.0)


# ---------------------------------------------------------------------------
# Gradients and gradient-orientation histograms.


def to_gray(image: Float[Array, "H W 3"]) -> Float[Array, "H W"]:
    """Grey level ``0.299 R + 0.587 G + 0.114 B`` (:data:`GRAY_WEIGHTS`, BT.601 as OpenCV).

    The image is RGB (``cv2.imread`` gives BGR: reverse the last axis first). Float
    images are weighted as they are, which equals ``cv2.cvtColor(image,
    cv2.COLOR_RGB2GRAY)`` on float32 to rounding; ``uint8`` levels are read as ``k / 255``
    (float, not OpenCV's rounded fixed-point ``uint8`` result).
    """
    image = _check_rgb("to_gray image", image)
    rgb = _as_float(image)
    r, g, b = GRAY_WEIGHTS
    return rgb[..., 0] * r + rgb[..., 1] * g + rgb[..., 2] * b


def _pair_sum(image: Float[Array, "H W"], axis: int) -> Float[Array, "..."]:
    """``image[i] + image[i + 1]`` along ``axis`` (one shorter there), as a reduce-window."""
    window = (2, 1) if axis == 0 else (1, 2)
    zero = np.zeros((), image.dtype)  # a concrete 0 selects the differentiable window sum
    return jax.lax.reduce_window(image, zero, jax.lax.add, window, (1, 1), "VALID")


def _pad_one(image: Float[Array, "H W"], border: str) -> Float[Array, "H+2 W+2"]:
    if border == "reflect_101":
        return jnp.pad(image, 1, mode="reflect")
    if border == "replicate":
        return jnp.pad(image, 1, mode="edge")
    rows = jnp.pad(image, ((1, 1), (0, 0)), mode="reflect")
    return jnp.pad(rows, ((0, 0), (1, 1)), mode="wrap")


def _check_border(name: str, border: str) -> str:
    if border not in _BORDERS:
        raise ValueError(f"{name} border must be one of {_BORDERS}, got {border!r}")
    return border


def sobel_gradients(
    image: Float[Array, "H W"], border: str = "reflect_101"
) -> tuple[Float[Array, "H W"], Float[Array, "H W"]]:
    """3x3 Sobel derivatives ``(gx, gy)`` of a single-channel float image.

    ``gx = [[-1, 0, 1], [-2, 0, 2], [-1, 0, 1]]`` and ``gy = gx^T`` applied as a
    correlation (x to the right, y down), i.e. ``cv2.Sobel(image, cv2.CV_32F, 1, 0,
    ksize=3)`` and ``(0, 1)``: equal to float32 rounding (about ``1e-6`` relative).

    Borders (the pixels read outside the image):

    - ``"reflect_101"``: ``gfedcb|abcdefgh|gfedcba``, OpenCV's default ``BORDER_REFLECT_101``.
    - ``"replicate"``: ``aaaaaa|abcdefgh|hhhhhhh``, ``BORDER_REPLICATE``.
    - ``"wrap_columns"``: columns wrap around (the first and last columns of a 360-degree
      panorama are neighbours); rows (top and bottom) use ``reflect_101``.

    Args:
        image: ``[H, W]`` float (convert colour with :func:`to_gray`).
        border: one of the above (static).
    """
    image = jnp.asarray(image)
    if image.ndim != 2:
        raise ValueError(f"sobel_gradients image must have shape [H, W], got {tuple(image.shape)}")
    if not jnp.issubdtype(image.dtype, jnp.floating):
        raise ValueError(
            f"sobel_gradients image must be floating, got {image.dtype} "
            "(convert uint8 with image / 255 or to_gray)"
        )
    _check_border("sobel_gradients", border)
    padded = _pad_one(_as_float(image), border)
    # The [1, 2, 1] smoothing as two pairwise window sums ((a + b) + (b + c)), the
    # central difference as slices of it. XLA's CPU backend does not fuse a
    # reduce-window's operand into it, so the padded image (and whatever produced it,
    # e.g. an unwarp's gathers) is computed once rather than once per tap in every
    # consumer: `python -m experiments.bench --only histograms` runs 1.5x faster than with
    # shifted slices of the padded image. Differencing smoothed values (rather than
    # one pass with the full Sobel kernel) keeps exact zeros where the neighbours are
    # equal, so a flat direction never takes a rounding-noise sign that would move its
    # whole magnitude across a bin edge.
    smooth_rows = _pair_sum(_pair_sum(padded, 0), 0)  # [H, W + 2]
    smooth_cols = _pair_sum(_pair_sum(padded, 1), 1)  # [H + 2, W]
    return smooth_rows[:, 2:] - smooth_rows[:, :-2], smooth_cols[2:] - smooth_cols[:-2]


def _safe_polar(gx, gy):
    """``atan2(gy, gx)`` and ``sqrt(gx^2 + gy^2)`` with finite gradients at zero gradient."""
    squared = gx * gx + gy * gy
    nonzero = squared > 0
    theta = atan2(jnp.where(nonzero, gy, 0.0), jnp.where(nonzero, gx, 1.0))
    magnitude = jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, squared, 1.0)), 0.0)
    return theta, magnitude


def gradient_orientation_histogram(
    panorama: Float[Array, "H W"] | Float[Array, "H W 3"],
    bins: int = 16,
    segments: int = 6,
    mask: Array | None = None,
    soft: bool = False,
    bandwidth: float | Float[Array, ""] | None = None,
    radius: int | None = None,
    border: str = "wrap_columns",
) -> Float[Array, "segments bins"]:
    """Magnitude-weighted gradient-orientation histograms of panorama strips, ``[segments, bins]``.

    Gradients ``(gx, gy)`` are :func:`sobel_gradients` of the grey panorama; pixel ``p``
    votes for the bin of ``theta = atan2(gy, gx)`` over ``[-pi, pi)`` (``pi`` goes to bin
    0) with weight ``M = sqrt(gx^2 + gy^2)``, no threshold:

        h[s, k] = sum_{p in strip s, p in mask} M_p [bin(theta_p) = k].

    A panorama's columns are azimuths, so its "horizontal segments" are column ranges:
    strip ``s`` holds columns ``[s W / segments, (s + 1) W / segments)`` (all rows);
    ``W`` must be divisible by ``segments``. ``.reshape(-1)`` gives the paper's
    concatenated feature. ``soft=True`` uses circular triangular votes over orientation
    bins (bandwidth in bins, default 1: linear interpolation between the two nearest bin
    centres, see the module docstring), differentiable w.r.t. the panorama and the
    bandwidth; at pixels with zero gradient the votes are 0 with zero (finite) gradient.

    The default ``border="wrap_columns"`` treats the panorama as the full 360 degrees it
    is: the first and last columns are neighbours, so no false edge appears at the seam,
    and rotating the robot by one strip (``jnp.roll`` by ``W / segments`` columns) rolls
    the histogram by exactly one segment. Use ``"reflect_101"`` (OpenCV's default) for
    images that do not wrap. The mask selects voting pixels only; gradients are computed
    on the whole image.

    Args:
        panorama: ``[H, W]`` grey or ``[H, W, 3]`` RGB (:func:`to_gray`); float in
            ``[0, 1]`` or ``uint8`` (read as ``k / 255``).
        bins: orientation bins (static).
        segments: vertical strips along the columns (static).
        mask: optional ``[H, W]`` bool.
        soft: triangular kernel votes instead of hard bins (static).
        bandwidth: soft kernel half-width in bins (``> 1/2``; default 1.0); only with
            ``soft=True``.
        radius: static taps on each side (default ``ceil(bandwidth)``; required when the
            bandwidth is traced).
        border: :func:`sobel_gradients` border (static).

    Returns:
        ``[segments, bins]`` in the panorama's float dtype (float32 for ``uint8``).
    """
    name = "gradient_orientation_histogram"
    panorama = jnp.asarray(panorama)
    if panorama.ndim == 3 and panorama.shape[-1] == 3:
        gray = to_gray(panorama)
    elif panorama.ndim == 2:
        _check_image_dtype(f"{name} panorama", panorama)
        gray = _as_float(panorama)
    else:
        raise ValueError(
            f"{name} panorama must have shape [H, W] or [H, W, 3], got {tuple(panorama.shape)}"
        )
    bins = static_int(f"{name} bins", bins)
    segments = static_int(f"{name} segments", segments)
    height, width = gray.shape
    if width % segments:
        raise ValueError(f"{name}: panorama width {width} is not divisible by segments={segments}")
    keep = _check_mask(name, mask, (height, width))
    _check_border(name, border)
    if not soft and bandwidth is not None:
        raise ValueError(f"{name}: bandwidth only applies with soft=True")
    gx, gy = sobel_gradients(gray, border)
    theta, magnitude = _safe_polar(gx, gy)
    if keep is not None:
        magnitude = jnp.where(keep, magnitude, 0.0)
    strip = jnp.arange(width, dtype=jnp.int32) // (width // segments)
    strip = jnp.broadcast_to(strip[None, :], (height, width)).reshape(-1)
    magnitude = magnitude.reshape(-1)
    dtype = magnitude.dtype
    scale = bins / (2.0 * math.pi)
    if soft:
        bandwidth = 1.0 if bandwidth is None else bandwidth
        radius = _resolve_radius(name, bandwidth, radius)
        position = (theta.reshape(-1) + math.pi) * scale - 0.5
        taps, weights = _triangular_votes(position, bandwidth, radius)
        index = strip[:, None] * bins + jnp.mod(taps, bins)
        votes = weights * magnitude[:, None]
        hist = _bincount(index.reshape(-1), votes.reshape(-1).astype(dtype), segments * bins)
    else:
        pi = jnp.asarray(math.pi, theta.dtype)
        theta = jnp.where(theta >= pi, -pi, theta).reshape(-1)
        orientation_bin = jnp.clip(jnp.floor((theta + pi) * scale), 0, bins - 1)
        index = strip * bins + orientation_bin.astype(jnp.int32)
        hist = _bincount(index, magnitude, segments * bins)
    return hist.reshape(segments, bins)


# ---------------------------------------------------------------------------
# Distances between histograms.


def _histogram_pair(name: str, m, n, axis: int) -> tuple[Array, Array, int]:
    """Broadcast ``m`` and ``n`` (same bin count along ``axis``); negative axis, float dtype."""
    m = jnp.asarray(m)
    n = jnp.asarray(n)
    ndim = max(m.ndim, n.ndim)
    if min(m.ndim, n.ndim) == 0:
        raise ValueError(
            f"{name}: histograms must have a bin axis, got shapes {m.shape}, {n.shape}"
        )
    if not -ndim <= axis < ndim:
        raise ValueError(f"{name}: axis {axis} out of range for shapes {m.shape} and {n.shape}")
    axis = axis - ndim if axis >= 0 else axis
    if -axis > min(m.ndim, n.ndim) or m.shape[axis] != n.shape[axis]:
        raise ValueError(
            f"{name}: histograms must have the same number of bins along axis {axis}, "
            f"got shapes {tuple(m.shape)} and {tuple(n.shape)}"
        )
    try:
        shape = np.broadcast_shapes(m.shape, n.shape)
    except ValueError:
        raise ValueError(
            f"{name}: histogram shapes {tuple(m.shape)} and {tuple(n.shape)} do not broadcast"
        ) from None
    dtype = jnp.promote_types(jnp.result_type(m, n), jnp.float32)
    return (
        jnp.broadcast_to(m.astype(dtype), shape),
        jnp.broadcast_to(n.astype(dtype), shape),
        axis,
    )


def l1_distance(m: Float[Array, "... bins"], n: Float[Array, "... bins"], axis: int = -1):
    """``sum_k |m_k - n_k|`` along ``axis``; leading axes broadcast (``[Q, 1, K]`` vs ``[R, K]``).

    For colour histograms ``[3, bins]`` this is per band; Blaer & Allen sum the bands:
    ``l1_distance(a, b).sum(-1)``.
    """
    m, n, axis = _histogram_pair("l1_distance", m, n, axis)
    return jnp.sum(jnp.abs(m - n), axis=axis)


def chi_square_distance(m: Float[Array, "... bins"], n: Float[Array, "... bins"], axis: int = -1):
    """``sum_k (m_k - n_k)^2 / (m_k + n_k)`` along ``axis``, with ``0 / 0 = 0``.

    The form of Schenderlein et al.; OpenCV's ``cv2.compareHist(m, n,
    cv2.HISTCMP_CHISQR_ALT)`` is exactly twice this (``2 sum (m - n)^2 / (m + n)``).
    Histograms are non-negative. Gradients are finite everywhere (zero in empty bins).
    """
    m, n, axis = _histogram_pair("chi_square_distance", m, n, axis)
    total = m + n
    nonzero = total != 0
    terms = jnp.where(nonzero, jnp.square(m - n) / jnp.where(nonzero, total, 1.0), 0.0)
    return jnp.sum(terms, axis=axis)


def jeffrey_divergence(m: Float[Array, "... bins"], n: Float[Array, "... bins"], axis: int = -1):
    """Puzicha's symmetric Jeffrey divergence along ``axis``, with ``0 log 0 = 0``:

        J(m, n) = sum_k m_k log(2 m_k / (m_k + n_k)) + n_k log(2 n_k / (m_k + n_k)).

    Meant for normalised histograms (:func:`normalize_counts`), where ``J = 2 JS(m, n)``
    (Jensen-Shannon divergence, natural log), ``0 <= J <= 2 log 2``; each term is
    ``>= 0`` for any non-negative counts, and ``J`` scales linearly with the counts.
    Gradients are finite everywhere: in a bin where ``m_k = 0 < n_k`` the true partial
    derivative w.r.t. ``m_k`` is ``-inf``; this returns the derivative of the ``n_k``
    term only (``-1``). Add a small floor to the histograms to learn through empty bins.
    """
    m, n, axis = _histogram_pair("jeffrey_divergence", m, n, axis)
    total = m + n
    log_total = jnp.log(jnp.where(total > 0, total, 1.0))

    def part(x):
        positive = x > 0
        safe = jnp.where(positive, x, 1.0)
        return jnp.where(positive, x * (jnp.log(2.0 * safe) - log_total), 0.0)

    return jnp.sum(part(m) + part(n), axis=axis)


def segment_distances(
    m: Float[Array, "... S K"],
    n: Float[Array, "... S K"],
    distance: Callable = chi_square_distance,
) -> Float[Array, "... S"]:
    """Per-segment distances ``d_i = distance(m_i, n_i)`` of ``[..., segments, bins]`` features.

    Leading axes broadcast, e.g. a query ``f[None]`` (``[1, S, K]``) against a database
    ``[R, S, K]`` gives ``[R, S]``.
    """
    m = jnp.asarray(m)
    n = jnp.asarray(n)
    if m.ndim < 2 or n.ndim < 2 or m.shape[-2:] != n.shape[-2:]:
        raise ValueError(
            "segment_distances: features must be [..., segments, bins] with the same "
            f"segments and bins, got shapes {tuple(m.shape)} and {tuple(n.shape)}"
        )
    return distance(m, n, axis=-1)


def _check_k(name: str, k, count: int) -> int:
    k = static_int(f"{name} k", k)
    if k > count:
        raise ValueError(f"{name}: k={k} exceeds the number of segments ({count})")
    return k


def smallest_k_sum(distances: Float[Array, "... S"], k: int = 3) -> Float[Array, "..."]:
    """Sum of the ``k`` smallest segment distances (last axis): the occlusion-robust rule.

    Occluded segments have large distances and are left out. Differentiable almost
    everywhere (the gradient is 1 on the selected segments, 0 elsewhere); see
    :func:`soft_smallest_k_sum` for a smooth version.
    """
    distances = jnp.asarray(distances)
    if distances.ndim < 1:
        raise ValueError("smallest_k_sum: distances must have a segment axis, got a scalar")
    k = _check_k("smallest_k_sum", k, distances.shape[-1])
    smallest = -jax.lax.top_k(-distances, k)[0]
    return jnp.sum(smallest, axis=-1)


def soft_smallest_k_sum(
    distances: Float[Array, "... S"], k: int, temperature: float | Float[Array, ""]
) -> Float[Array, "..."]:
    """Smooth sum of the ``k`` smallest of ``S`` values (last axis), temperature ``tau > 0``.

    The sum of the ``k`` smallest values is ``max_t k t - sum_i max(0, t - d_i)`` (the
    maximiser is the ``k``-th smallest value). Replacing ``max(0, x)`` by
    ``tau softplus(x / tau)`` gives a smooth, concave problem,

        S_tau(d) = max_t  k t - tau sum_i softplus((t - d_i) / tau),

    whose maximiser solves ``sum_i sigmoid((t - d_i) / tau) = k`` (found by bisection,
    60 steps). By the envelope theorem ``dS_tau / dd_i = sigmoid((t* - d_i) / tau)``:
    soft selection weights in ``(0, 1)`` that sum to exactly ``k``. Bounds:
    ``S_k(d) - tau S log 2 <= S_tau(d) <= S_k(d)``, so ``tau -> 0`` recovers
    :func:`smallest_k_sum`. Differentiable w.r.t. ``distances`` and ``temperature``. With
    ``k = S`` it is the plain sum.
    """
    distances = jnp.asarray(distances)
    if distances.ndim < 1:
        raise ValueError("soft_smallest_k_sum: distances must have a segment axis, got a scalar")
    if not jnp.issubdtype(distances.dtype, jnp.floating):
        distances = distances.astype(jnp.float32)
    count = distances.shape[-1]
    k = _check_k("soft_smallest_k_sum", k, count)
    value = concrete(temperature)
    if value is not None and (value.shape != () or not float(value) > 0):
        raise ValueError(f"soft_smallest_k_sum temperature must be a scalar > 0, got {value}")
    if k == count:
        return jnp.sum(distances, axis=-1)
    temperature = jnp.asarray(temperature, distances.dtype)
    threshold = jax.lax.stop_gradient(
        _soft_k_threshold(jax.lax.stop_gradient(distances), k, jax.lax.stop_gradient(temperature))
    )
    excess = jax.nn.softplus((threshold - distances) / temperature)
    return k * threshold[..., 0] - temperature * jnp.sum(excess, axis=-1)


def _soft_k_threshold(distances, k: int, temperature):
    """``t`` with ``sum_i sigmoid((t - d_i) / tau) = k``, by bisection; shape ``[..., 1]``."""
    margin = temperature * (math.log(distances.shape[-1]) + 10.0)
    low = jnp.min(distances, axis=-1, keepdims=True) - margin
    high = jnp.max(distances, axis=-1, keepdims=True) + margin

    def bisect(_, bounds):
        low, high = bounds
        middle = 0.5 * (low + high)
        selected = jnp.sum(jax.nn.sigmoid((middle - distances) / temperature), -1, keepdims=True)
        too_many = selected > k
        return jnp.where(too_many, low, middle), jnp.where(too_many, middle, high)

    low, high = jax.lax.fori_loop(0, _BISECTION_STEPS, bisect, (low, high))
    return 0.5 * (low + high)


def weighted_segment_sum(
    distances: Float[Array, "... S"], log_weights: Float[Array, "S"]
) -> Float[Array, "..."]:
    """``sum_i exp(log_weights_i) d_i``: segment weights stored unconstrained (learnable).

    ``log_weights = zeros(S)`` is the plain sum; a segment the robot's own body occludes
    can learn a small weight.
    """
    distances = jnp.asarray(distances)
    log_weights = jnp.asarray(log_weights)
    if distances.ndim < 1 or log_weights.shape != distances.shape[-1:]:
        raise ValueError(
            "weighted_segment_sum: log_weights must have shape [segments] matching the "
            f"distances' last axis, got {tuple(log_weights.shape)} and {tuple(distances.shape)}"
        )
    weights = jnp.exp(log_weights).reshape((1,) * (distances.ndim - 1) + log_weights.shape)
    return jnp.sum(distances * weights, axis=-1)
