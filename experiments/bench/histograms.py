"""Benchmark area ``histograms``: histogram feature extraction and database matching,
JAX against OpenCV (the baselines of :mod:`experiments.bench.baselines`).

:func:`run_histogram_benchmarks` returns a JSON-serialisable dict and
:func:`format_histogram_table` its markdown table. Run alone with
``python -m experiments.bench --only histograms [--quick] [--opencv-threads N]``.

Inputs (seeded, built before any timing): ``B`` synthetic ``480 x 640 x 3`` ``uint8`` RGB
omni images of an :class:`~jaxloc.vision.OmniCamera` with centre ``(321.5, 238.0)``,
inner radius 60 and outer radius 230 pixels. Each image is a ring of coloured objects
(random bearing intervals, colours and heights) under a random ceiling colour, with a
sinusoidal texture and Gaussian noise (sigma 3 levels); the inner disc and the corners
are dark noise, and an 11-pixel-wide mast (the superstructure, from the centre to the
right image edge) is drawn dark grey (level 60, with the same noise). The mask is
``image_mask(camera, superstructure)``. JAX inputs are device arrays (``jnp.asarray``
before timing); OpenCV reads the same NumPy arrays.

What is measured (times are medians over repetitions after compilation and warm-up,
``time.perf_counter`` around ``jax.block_until_ready``, JAX and OpenCV timed alternately
by :func:`experiments.bench.harness.paired_times`; ``ratio = OpenCV time / JAX time``, so
``> 1`` means JAX is faster):

1. ``color_extraction``: per image, three 256-bin R, G, B histograms of the masked pixels.

   * ``raw``: JAX ``jit(vmap(color_histogram(image, mask)))`` over the batch; OpenCV a
     Python loop over the images with ``cv2.calcHist([image], [c], mask_u8, [256],
     [0, 256])`` per band. Checked for exact equality (``exactly_equal``).
   * ``chromaticity``: JAX the same with ``normalize=True``; OpenCV per image the
     chromaticity in NumPy (float32 ``rgb / max(R + G + B, 1)``, binned by
     ``min(floor(v * 256), 255)`` into ``uint8`` levels, black pixels set to the bin of
     ``float32(1/3)``: the rule of :func:`~jaxloc.features.histograms.color_histogram`),
     then ``cv2.calcHist`` per band. Compared bin by bin: XLA rewrites
     ``rgb / broadcast(total)`` as ``rgb * broadcast(1 / total)``, so a ratio that is
     exactly a bin edge (``94 / 376 = 1/4``) can come out one ulp low and one bin lower
     than the documented rule gives; the result reports the fraction of votes in a
     different bin (``moved_vote_fraction``) and checks that the baseline computed as
     ``rgb * (1 / total)`` (outside the timing) is exactly equal.

   Images per second; target: JAX ``>=`` OpenCV at ``B = 64``.
2. ``gradient_extraction``: unwarp to a ``120 x 720`` panorama (explicit size: the
   camera's default, ``170 x 1445``, is not divisible into 6 strips), then the 16-bin,
   6-strip magnitude-weighted gradient-orientation histogram (border ``wrap_columns``,
   the library default; no mask). JAX ``jit(lax.map(gradient_orientation_histogram(
   unwarp(image, camera))))`` (a loop inside one jit; the ``vmap`` version is timed as
   a diagnostic, ``pipeline_vmap_instead_of_lax_map``: its batched scatter-add is the
   cost). OpenCV per image: ``image.astype(float32)``,
   ``cv2.remap`` (``INTER_LINEAR``, ``BORDER_CONSTANT`` 0) with
   :func:`~jaxloc.vision.unwarp_maps`, ``cv2.cvtColor(RGB2GRAY)`` and ``* 1/255``,
   ``cv2.copyMakeBorder(..., BORDER_WRAP)`` by one column each side, ``cv2.Sobel``
   (``CV_32F``, ``ksize=3``, default ``BORDER_REFLECT_101`` rows) and cropping the two
   extra columns, ``np.arctan2`` (``cv2.cartToPolar``'s angle is only accurate to about
   0.3 degrees, which would move pixels between bins) and ``cv2.magnitude``, then one
   ``np.bincount`` with the magnitudes as weights over ``strip * 16 + bin``
   (``cv2.calcHist`` takes no weights). Checked: the largest absolute difference of any
   bin divided by that image's feature total must be ``<= 1e-3`` (an orientation within
   an ulp of a bin edge may land in the neighbouring bin; one strong edge pixel is about
   ``6e-5`` of the total), and each strip's total ``<= 1e-5`` of it. Images per second;
   same target. Diagnostics: JAX unwarp alone and histogram alone (on the panoramas).
3. ``matching``: ``Q`` queries against ``R`` references, best reference per query.
   ``gradient``: ``[6, 16]`` features, chi-square per strip, sum of the 3 smallest of 6;
   ``color``: ``[3, 256]`` histograms, chi-square summed over the 3 bands. Features are
   synthetic (Gamma-distributed bins, 30 % empty; each query is a reference times
   log-normal noise, and for ``gradient`` one strip is replaced, an occlusion), so each
   query has a known true reference. JAX: one ``jit`` of ``smallest_k_sum(
   segment_distances(q[:, None], refs[None]), 3)`` (or ``.sum(-1)``) and ``argmin``
   over the ``[Q, R]`` table. OpenCV: a double loop over (query, reference) calling
   ``cv2.compareHist(a, b, HISTCMP_CHISQR_ALT)`` per strip / band (twice the library's
   chi-square, so halved), segments pre-split into contiguous float32 arrays outside
   the timing, then a vectorised NumPy smallest-3 sum and ``argmin``; the loop times the
   first ``loop_queries`` queries (all ``Q`` in ``FULL`` and ``QUICK``) and its
   throughput is per (query, reference) pair. A second
   baseline is vectorised NumPy (chunks of queries, ``[chunk, R, S, K]`` float32).
   (query x reference) pairs per second; the best-match indices of all three are
   compared (``best_equal_*``). No target (diagnostic).

The OpenCV thread count is OpenCV's default unless ``--opencv-threads`` is given; it is
reported (``opencv.threads``) with the CPU count. XLA uses its default CPU thread pool.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from experiments.bench.baselines import (
    CvGradientHistograms,
    cv_chromaticity_histograms,
    cv_color_histograms,
    cv_match_loop,
    np_chi_square_match,
    split_segments,
)
from experiments.bench.harness import (
    compile_jit,
    markdown_table,
    median_time,
    paired_times,
    register,
)
from experiments.bench.harness import say as stderr_say
from jaxloc.features.histograms import (
    color_histogram,
    gradient_orientation_histogram,
    segment_distances,
    smallest_k_sum,
)
from jaxloc.vision.camera import OmniCamera, image_mask, unwarp

__all__ = [
    "FULL",
    "QUICK",
    "TARGETS",
    "HistogramSizes",
    "format_histogram_table",
    "run_histogram_benchmarks",
]

F32 = np.float32
_TWO_PI = 2.0 * math.pi


@dataclasses.dataclass(frozen=True)
class HistogramSizes:
    """Sizes of one run: images ``[batch, image_height, image_width, 3]``, panorama,
    histogram bins, matching ``queries x references``, repetitions and warm-up runs."""

    batch: int = 64
    image_height: int = 480
    image_width: int = 640
    panorama_height: int = 120
    panorama_width: int = 720
    color_bins: int = 256
    orientation_bins: int = 16
    segments: int = 6
    smallest_k: int = 3
    queries: int = 64
    references: int = 500
    loop_queries: int = 64  # queries timed in the compareHist double loop
    repetitions: int = 5
    warmup: int = 1


FULL = HistogramSizes()
QUICK = HistogramSizes(batch=8, queries=8, references=50, loop_queries=8, repetitions=3)

TARGET_BATCH = 64
TARGETS = {
    "extraction": (
        f"JAX images/s >= OpenCV images/s at batch {TARGET_BATCH} (ratio >= 1)",
        1.0,
    ),
}
# Gradient features: max |jax - opencv| of any bin / the image's feature total. An
# orientation within float rounding of a bin edge (atan2 differs by an ulp between XLA
# and NumPy) moves its whole magnitude, up to ~6e-5 of the total here for one strong
# edge pixel, to the neighbouring bin; the strip totals (the same magnitudes summed) must
# agree much more closely.
GRADIENT_TOLERANCE = 1e-3
STRIP_TOTAL_TOLERANCE = 1e-5

CAMERA = {"cx": 321.5, "cy": 238.0, "inner_radius": 60.0, "outer_radius": 230.0}
MAST_HALF_WIDTH = 5  # pixels each side of the centre row: an 11-pixel-wide mast


# ============================================================================ inputs


def make_camera(sizes: HistogramSizes) -> OmniCamera:
    return OmniCamera.create(
        **CAMERA,
        image_height=sizes.image_height,
        image_width=sizes.image_width,
        panorama_height=sizes.panorama_height,
        panorama_width=sizes.panorama_width,
    )


def mast_bitmap(camera: OmniCamera) -> np.ndarray:
    """The superstructure, bool ``[H, W]``: a mast from the centre to the right edge."""
    rows = np.arange(camera.image_height)[:, None]
    cols = np.arange(camera.image_width)[None, :]
    cx, cy = float(camera.cx), float(camera.cy)
    return (np.abs(rows - cy) <= MAST_HALF_WIDTH) & (cols >= cx)


def synthetic_omni_images(camera: OmniCamera, batch: int, seed: int = 0) -> np.ndarray:
    """``batch`` seeded RGB omni images, ``uint8 [B, H, W, 3]`` (see the module docstring)."""
    rng = np.random.default_rng(seed)
    height, width = camera.image_shape
    cx, cy = float(camera.cx), float(camera.cy)
    inner, outer = float(camera.inner_radius), float(camera.outer_radius)
    right = np.arange(width, dtype=F32)[None, :] - F32(cx)
    up = F32(cy) - np.arange(height, dtype=F32)[:, None]
    radius = np.hypot(right, up)
    bearing = np.mod(np.arctan2(up, right), F32(_TWO_PI))
    elevation = (radius - F32(inner)) / F32(outer - inner)  # 0 at the inner circle
    ring = (radius >= inner) & (radius <= outer)
    mast = mast_bitmap(camera)
    images = np.empty((batch, height, width, 3), np.uint8)
    for b in range(batch):
        num_objects = int(rng.integers(10, 20))
        edges = np.sort(rng.uniform(0.0, _TWO_PI, num_objects)).astype(F32)
        colors = rng.uniform(20.0, 235.0, (num_objects, 3)).astype(F32)
        tops = rng.uniform(0.3, 1.0, num_objects).astype(F32)
        ceiling = rng.uniform(150.0, 240.0, 3).astype(F32)
        index = np.searchsorted(edges, bearing) % num_objects
        below = elevation < tops[index]
        scene = np.where(below[..., None], colors[index], ceiling)
        texture = F32(12.0) * np.sin(bearing * F32(rng.integers(20, 60)) + elevation * F32(9.0))
        scene = scene + texture[..., None] + F32(3.0) * rng.standard_normal(scene.shape, F32)
        dark = F32(12.0) + F32(2.0) * rng.standard_normal(scene.shape, F32)
        scene = np.where(ring[..., None], scene, dark)
        scene[mast] = F32(60.0) + F32(3.0) * rng.standard_normal((int(mast.sum()), 3), F32)
        images[b] = np.clip(np.rint(scene), 0, 255).astype(np.uint8)
    return images


def synthetic_features(
    references: int, queries: int, segments: int, bins: int, occlude: bool, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(refs [R, S, K], queries [Q, S, K], true_index [Q])``, float32, non-negative.

    Bins are Gamma(2, 50) with 30 % set to 0; a query is its true reference times
    log-normal noise (sigma 0.2), with one random strip redrawn when ``occlude``."""
    rng = np.random.default_rng(seed)
    refs = rng.gamma(2.0, 50.0, (references, segments, bins))
    refs[rng.random(refs.shape) < 0.3] = 0.0
    true_index = rng.integers(0, references, queries)
    query = refs[true_index] * rng.lognormal(0.0, 0.2, (queries, segments, bins))
    if occlude:
        strip = rng.integers(0, segments, queries)
        query[np.arange(queries), strip] = rng.gamma(2.0, 50.0, (queries, bins))
    return refs.astype(F32), query.astype(F32), true_index


# ============================================================================ JAX side


def jax_color_fn(bins: int, normalize: bool):
    """``(images [B, H, W, 3], mask [H, W]) -> [B, 3, bins]``."""

    def extract(images, mask):
        one = lambda image: color_histogram(image, mask, bins=bins, normalize=normalize)
        return jax.vmap(one)(images)

    return extract


def jax_gradient_fn(bins: int, segments: int):
    """``(images [B, H, W, 3], camera) -> [B, segments, bins]``: unwarp, then histogram."""

    def extract(images, camera):
        one = lambda image: gradient_orientation_histogram(
            unwarp(image, camera), bins=bins, segments=segments
        )
        # One jit, looped over the images: on the CPU a vmapped scatter-add (the
        # histogram's votes) with a batch dimension is several times slower than one
        # 1-D scatter per image, and the loop keeps each image's work in cache.
        return jax.lax.map(one, images)

    return extract


def jax_match_fn(k: int | None):
    """``(queries [Q, S, K], refs [R, S, K]) -> (best [Q], distances [Q, R])``.

    Chi-square per segment; the ``k`` smallest segment distances are summed (all when
    ``k`` is None)."""

    def match(queries, refs):
        per_segment = segment_distances(queries[:, None], refs[None])  # [Q, R, S]
        if k is None:
            distances = jnp.sum(per_segment, axis=-1)
        else:
            distances = smallest_k_sum(per_segment, k)
        return jnp.argmin(distances, axis=1), distances

    return match


# ============================================================================ benchmarks


def _extraction_result(
    batch, jax_s, jax_times, cv_s, cv_times, compile_s, checks: dict, target_applies: bool
) -> dict:
    ratio = cv_s / jax_s
    return {
        "batch": batch,
        "jax_images_per_s": batch / jax_s,
        "opencv_images_per_s": batch / cv_s,
        "ratio_opencv_time_over_jax_time": ratio,
        "jax_median_s": jax_s,
        "opencv_median_s": cv_s,
        "compile_s": compile_s,
        "jax_times_s": jax_times,
        "opencv_times_s": cv_times,
        **checks,
        # The target is stated at batch 64; other (quick) sizes report n/a.
        "met": bool(ratio >= TARGETS["extraction"][1]) if target_applies else None,
    }


def bench_color(images, mask: np.ndarray, sizes: HistogramSizes, say) -> dict:
    batch, bins = images.shape[0], sizes.color_bins
    jax_images, jax_mask = jnp.asarray(images), jnp.asarray(mask)
    mask_u8 = mask.astype(np.uint8)
    baselines = {"raw": cv_color_histograms, "chromaticity": cv_chromaticity_histograms}
    out = {}
    for name, cv_fn in baselines.items():
        compiled, compile_s = compile_jit(
            jax_color_fn(bins, normalize=name == "chromaticity"), jax_images, jax_mask
        )
        jax_s, jax_times, cv_s, cv_times = paired_times(
            lambda compiled=compiled: compiled(jax_images, jax_mask),
            lambda cv_fn=cv_fn: cv_fn(images, mask_u8, bins),
            sizes.repetitions,
            sizes.warmup,
        )
        got = np.asarray(compiled(jax_images, jax_mask))
        expected = cv_fn(images, mask_u8, bins)
        checks = {
            "exactly_equal": bool(np.array_equal(got, expected)),
            "max_abs_difference": float(np.max(np.abs(got - expected))),
            # Votes in a different bin: half the L1 difference over all votes (3 per pixel).
            "moved_vote_fraction": float(
                np.sum(np.abs(got - expected)) / 2.0 / np.sum(expected, dtype=np.float64)
            ),
            "pixels_per_image": int(mask.sum()),
        }
        if name == "raw":
            # Diagnostic: the same votes as one scatter-add per image, plainly vmapped (a
            # scatter with a batch axis), against the library's looped batching.
            def plain(image, keep):
                index = image.astype(jnp.int32) * bins // 256
                index = index + bins * jnp.arange(3, dtype=jnp.int32)[None, None, :]
                votes = jnp.broadcast_to(keep[:, :, None], index.shape).astype(jnp.int32)
                counts = jnp.zeros(3 * bins, jnp.int32).at[index.reshape(-1)].add(votes.reshape(-1))
                return counts.reshape(3, bins)

            plain_batch, _ = compile_jit(jax.vmap(plain, in_axes=(0, None)), jax_images, jax_mask)
            plain_s, _ = median_time(
                lambda fn=plain_batch: fn(jax_images, jax_mask), sizes.repetitions, sizes.warmup
            )
            checks["plain_vmap_scatter_images_per_s"] = batch / plain_s
            checks["plain_vmap_equal"] = bool(
                np.array_equal(np.asarray(plain_batch(jax_images, jax_mask)), got)
            )
        if name == "chromaticity":
            reciprocal = cv_chromaticity_histograms(images, mask_u8, bins, reciprocal=True)
            checks["exactly_equal_with_reciprocal_rule"] = bool(np.array_equal(got, reciprocal))
        out[name] = _extraction_result(
            batch, jax_s, jax_times, cv_s, cv_times, compile_s, checks, batch == TARGET_BATCH
        )
        r = out[name]
        say(
            f"  color_extraction {name} B={batch}: jax {r['jax_images_per_s']:.1f} img/s, "
            f"opencv {r['opencv_images_per_s']:.1f} img/s, "
            f"ratio {r['ratio_opencv_time_over_jax_time']:.2f}x, "
            f"exactly equal: {r['exactly_equal']} (compile {compile_s:.1f} s)"
        )
    return out


def bench_gradient(images, camera: OmniCamera, sizes: HistogramSizes, say) -> dict:
    batch, bins, segments = images.shape[0], sizes.orientation_bins, sizes.segments
    jax_images = jnp.asarray(images)
    compiled, compile_s = compile_jit(jax_gradient_fn(bins, segments), jax_images, camera)
    cv_fn = CvGradientHistograms(camera, bins, segments)
    jax_s, jax_times, cv_s, cv_times = paired_times(
        lambda: compiled(jax_images, camera),
        lambda: cv_fn(images),
        sizes.repetitions,
        sizes.warmup,
    )
    got = np.asarray(compiled(jax_images, camera), np.float64)
    expected = cv_fn(images).astype(np.float64)
    totals = expected.sum(axis=(1, 2))
    relative = float(np.max(np.max(np.abs(got - expected), axis=(1, 2)) / totals))
    strip_difference = np.abs(got.sum(axis=2) - expected.sum(axis=2))  # [B, segments]
    strip_relative = float(np.max(strip_difference / totals[:, None]))
    checks = {
        "max_abs_difference_over_feature_total": relative,
        "tolerance": GRADIENT_TOLERANCE,
        "max_strip_total_difference_over_feature_total": strip_relative,
        "strip_total_tolerance": STRIP_TOTAL_TOLERANCE,
        "within_tolerance": bool(
            relative <= GRADIENT_TOLERANCE and strip_relative <= STRIP_TOTAL_TOLERANCE
        ),
        "panorama": list(camera.panorama_shape),
        "border": "wrap_columns",
    }
    result = _extraction_result(
        batch, jax_s, jax_times, cv_s, cv_times, compile_s, checks, batch == TARGET_BATCH
    )

    # Diagnostics: where the JAX time goes.
    unwarp_batch = jax.vmap(unwarp, in_axes=(0, None))
    unwarp_only, _ = compile_jit(unwarp_batch, jax_images, camera)
    panoramas = unwarp_only(jax_images, camera)
    histogram_only, _ = compile_jit(
        jax.vmap(lambda p: gradient_orientation_histogram(p, bins=bins, segments=segments)),
        panoramas,
    )
    unwarp_s, _ = median_time(
        lambda: unwarp_only(jax_images, camera), sizes.repetitions, sizes.warmup
    )
    histogram_s, _ = median_time(lambda: histogram_only(panoramas), sizes.repetitions, sizes.warmup)
    vmapped, _ = compile_jit(
        jax.vmap(
            lambda image: gradient_orientation_histogram(
                unwarp(image, camera), bins=bins, segments=segments
            )
        ),
        jax_images,
    )
    vmapped_s, _ = median_time(lambda: vmapped(jax_images), sizes.repetitions, sizes.warmup)
    result["jax_diagnostics_images_per_s"] = {
        "unwarp_only": batch / unwarp_s,
        "histogram_only_from_panorama": batch / histogram_s,
        "pipeline_vmap_instead_of_lax_map": batch / vmapped_s,
    }
    say(
        f"  gradient_extraction B={batch}: jax {result['jax_images_per_s']:.1f} img/s, "
        f"opencv {result['opencv_images_per_s']:.1f} img/s, "
        f"ratio {result['ratio_opencv_time_over_jax_time']:.2f}x, max |diff| / total "
        f"{checks['max_abs_difference_over_feature_total']:.1e} (compile {compile_s:.1f} s); "
        f"jax unwarp alone {batch / unwarp_s:.1f} img/s, histogram alone "
        f"{batch / histogram_s:.1f} img/s"
    )
    return result


def bench_match(name: str, sizes: HistogramSizes, say) -> dict:
    if name == "gradient":
        segments, bins, k, occlude, seed = (
            sizes.segments,
            sizes.orientation_bins,
            sizes.smallest_k,
            True,
            10,
        )
    else:
        segments, bins, k, occlude, seed = 3, sizes.color_bins, None, False, 11
    refs, queries, true_index = synthetic_features(
        sizes.references, sizes.queries, segments, bins, occlude, seed
    )
    jax_queries, jax_refs = jnp.asarray(queries), jnp.asarray(refs)
    compiled, compile_s = compile_jit(jax_match_fn(k), jax_queries, jax_refs)
    loop_queries = min(sizes.loop_queries, sizes.queries)
    query_segments = split_segments(queries[:loop_queries])
    reference_segments = split_segments(refs)
    jax_s, jax_times, loop_s, loop_times = paired_times(
        lambda: compiled(jax_queries, jax_refs),
        lambda: cv_match_loop(query_segments, reference_segments, k),
        sizes.repetitions,
        sizes.warmup,
    )
    numpy_s, numpy_times = median_time(
        lambda: np_chi_square_match(queries, refs, k), sizes.repetitions, sizes.warmup
    )
    jax_best, jax_distances = (np.asarray(x) for x in compiled(jax_queries, jax_refs))
    loop_best, loop_distances = cv_match_loop(query_segments, reference_segments, k)
    numpy_best, _ = np_chi_square_match(queries, refs, k)
    pairs = sizes.queries * sizes.references
    loop_pairs = loop_queries * sizes.references
    scale = np.maximum(np.abs(loop_distances), 1e-30)
    result = {
        "queries": sizes.queries,
        "references": sizes.references,
        "segments": segments,
        "bins": bins,
        "rule": f"sum of {k} smallest of {segments}" if k else f"sum of all {segments}",
        "loop_queries": loop_queries,
        "jax_pairs_per_s": pairs / jax_s,
        "opencv_loop_pairs_per_s": loop_pairs / loop_s,
        "numpy_pairs_per_s": pairs / numpy_s,
        "ratio_opencv_loop_time_over_jax_time": (pairs / jax_s) / (loop_pairs / loop_s),
        "ratio_numpy_time_over_jax_time": numpy_s / jax_s,
        "jax_median_s": jax_s,
        "opencv_loop_median_s": loop_s,
        "numpy_median_s": numpy_s,
        "compile_s": compile_s,
        "jax_times_s": jax_times,
        "opencv_loop_times_s": loop_times,
        "numpy_times_s": numpy_times,
        "best_equal_jax_opencv": bool(np.array_equal(jax_best[:loop_queries], loop_best)),
        "best_equal_jax_numpy": bool(np.array_equal(jax_best, numpy_best)),
        "best_is_true_reference": float(np.mean(jax_best == true_index)),
        "max_relative_distance_difference_jax_opencv": float(
            np.max(np.abs(jax_distances[:loop_queries] - loop_distances) / scale)
        ),
        "met": None,  # no target: diagnostic
    }
    say(
        f"  matching {name} Q={sizes.queries} R={sizes.references}: jax "
        f"{result['jax_pairs_per_s']:.3g} pairs/s, opencv loop "
        f"{result['opencv_loop_pairs_per_s']:.3g} pairs/s ({loop_queries} queries), numpy "
        f"{result['numpy_pairs_per_s']:.3g} pairs/s; best equal (opencv, numpy): "
        f"{result['best_equal_jax_opencv']}, {result['best_equal_jax_numpy']}"
    )
    return result


def run_histogram_benchmarks(quick: bool, say: Callable[[str], None] = stderr_say) -> dict:
    """Run the histogram benchmarks; returns a JSON-serialisable results dict.

    ``quick``: small sizes (:data:`QUICK`, about 10 s). Progress goes to ``say``;
    :func:`format_histogram_table` gives the markdown table.
    """
    sizes = QUICK if quick else FULL
    start = time.perf_counter()
    load_before = list(os.getloadavg())
    camera = make_camera(sizes)
    superstructure = mast_bitmap(camera)
    mask = np.asarray(image_mask(camera, superstructure))
    images = synthetic_omni_images(camera, sizes.batch, seed=0)
    say(
        f"  {sizes.batch} synthetic omni images {images.shape[1:]} in "
        f"{time.perf_counter() - start:.1f} s; mask keeps {int(mask.sum())} pixels; OpenCV "
        f"threads {cv2.getNumThreads()}"
    )
    color = bench_color(images, mask, sizes, say)
    gradient = bench_gradient(images, camera, sizes, say)
    matching = {name: bench_match(name, sizes, say) for name in ("gradient", "color")}
    results = {
        "mode": "quick" if quick else "full",
        "sizes": dataclasses.asdict(sizes),
        "camera": {**CAMERA, "mast_half_width": MAST_HALF_WIDTH},
        "color_extraction": color,
        "gradient_extraction": gradient,
        "matching": matching,
        "targets": {name: {"description": d, "value": v} for name, (d, v) in TARGETS.items()},
        "met": {
            "color_extraction": {name: r["met"] for name, r in color.items()},
            "gradient_extraction": gradient["met"],
        },
        "opencv": {
            "version": cv2.__version__,
            "threads": cv2.getNumThreads(),
            "cpu_count": os.cpu_count(),
        },
        "jax": {"version": jax.__version__, "devices": [str(d) for d in jax.devices()]},
        "wall_time_s": time.perf_counter() - start,
        "load_average_1_5_15min_at_start": load_before,
        "load_average_1_5_15min_at_end": list(os.getloadavg()),
        "dtype": "uint8 images; float32 features",
    }
    return results


def _met(value) -> str:
    return {True: "yes", False: "no", None: "n/a"}[value]


def format_histogram_table(results: dict) -> str:
    """Markdown table of :func:`run_histogram_benchmarks`' results, with a "met" column."""
    target = f">= {TARGETS['extraction'][1]:g}x at B={TARGET_BATCH}"
    rows = []
    for name, r in results["color_extraction"].items():
        rows.append(
            [
                f"color_extraction {name}",
                f"B={r['batch']}",
                f"{r['jax_images_per_s']:.1f} img/s",
                f"{r['opencv_images_per_s']:.1f} img/s",
                f"{r['ratio_opencv_time_over_jax_time']:.2f}x",
                target,
                _met(r["met"]),
            ]
        )
    r = results["gradient_extraction"]
    height, width = r["panorama"]
    rows.append(
        [
            "gradient_extraction",
            f"B={r['batch']}, panorama {height}x{width}",
            f"{r['jax_images_per_s']:.1f} img/s",
            f"{r['opencv_images_per_s']:.1f} img/s",
            f"{r['ratio_opencv_time_over_jax_time']:.2f}x",
            target,
            _met(r["met"]),
        ]
    )
    for name, r in results["matching"].items():
        size = f"Q={r['queries']} x R={r['references']}, {r['segments']}x{r['bins']}"
        jax_pairs = f"{r['jax_pairs_per_s']:.3g} pairs/s"
        rows.append(
            [
                f"matching {name} (compareHist loop, {r['loop_queries']} queries)",
                size,
                jax_pairs,
                f"{r['opencv_loop_pairs_per_s']:.3g} pairs/s",
                f"{r['ratio_opencv_loop_time_over_jax_time']:.2f}x",
                "none",
                "n/a",
            ]
        )
        rows.append(
            [
                f"matching {name} (vectorised NumPy)",
                size,
                jax_pairs,
                f"{r['numpy_pairs_per_s']:.3g} pairs/s",
                f"{r['ratio_numpy_time_over_jax_time']:.2f}x",
                "none",
                "n/a",
            ]
        )
    header = ["benchmark", "size", "JAX", "OpenCV", "OpenCV time / JAX time", "target", "met"]
    lines = [markdown_table(header, rows, "llrrrll")]
    color = results["color_extraction"]
    gradient = results["gradient_extraction"]
    diagnostics = gradient["jax_diagnostics_images_per_s"]
    lines += [
        "",
        "Checks: color histograms exactly equal to cv2.calcHist: "
        + ", ".join(
            f"{name} {r['exactly_equal']} ({r['moved_vote_fraction']:.1e} of votes moved)"
            for name, r in color.items()
        )
        + " (chromaticity with OpenCV's ratio computed as rgb * (1 / total): "
        + f"{color['chromaticity'].get('exactly_equal_with_reciprocal_rule')})"
        + f"; gradient features max |JAX - OpenCV| / feature total "
        f"{gradient['max_abs_difference_over_feature_total']:.1e} (tolerance "
        f"{gradient['tolerance']:g}), per strip total "
        f"{gradient['max_strip_total_difference_over_feature_total']:.1e} (tolerance "
        f"{gradient['strip_total_tolerance']:g}); best matches equal (JAX vs compareHist "
        "loop, vs NumPy): "
        + ", ".join(
            f"{name} {r['best_equal_jax_opencv']}/{r['best_equal_jax_numpy']}"
            for name, r in results["matching"].items()
        )
        + ".",
        f"JAX gradient diagnostics: unwarp alone {diagnostics['unwarp_only']:.1f} img/s, "
        f"histogram from the panorama alone {diagnostics['histogram_only_from_panorama']:.1f} "
        f"img/s, whole pipeline under vmap instead of lax.map "
        f"{diagnostics['pipeline_vmap_instead_of_lax_map']:.1f} img/s. Raw colour histograms "
        "as a plainly vmapped scatter-add (instead of the looped batching): "
        f"{results['color_extraction']['raw']['plain_vmap_scatter_images_per_s']:.1f} img/s. "
        f"OpenCV threads: {results['opencv']['threads']} "
        f"({results['opencv']['cpu_count']} CPUs).",
    ]
    return "\n".join(lines)


# ============================================================================ area


def add_options(group) -> None:
    """The ``histograms`` area's command-line option."""
    group.add_argument(
        "--opencv-threads",
        type=int,
        metavar="N",
        default=None,
        help="cv2.setNumThreads before running (default: OpenCV's own default)",
    )


def run(quick: bool, options, say) -> dict:
    """The ``histograms`` area: its entry of the JSON report (``histograms``)."""
    threads = getattr(options, "opencv_threads", None)
    if threads is not None:
        cv2.setNumThreads(threads)
    return {"histograms": run_histogram_benchmarks(quick, say=say)}


def tables(entries: dict) -> str:
    """The markdown table of :func:`run`'s entries."""
    return format_histogram_table(entries["histograms"])


register("histograms", "Histograms of omni images (`histograms`)", run, tables, add_options)
