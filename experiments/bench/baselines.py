"""Vectorised NumPy (and OpenCV / SciPy) reference implementations of what the benchmarks
time in JAX: the same computations, written the way a careful NumPy user would, so that
a ratio ``baseline time / JAX time`` compares two good implementations of one algorithm.
The tests check that each baseline computes the numbers of its JAX counterpart.

Everything is float32 (complex64 for radio channels) unless noted; inputs are NumPy
arrays. NumPy reductions use ``np.einsum`` rather than ``@`` where a BLAS call would
start OpenBLAS worker threads that spin next to XLA's on a small machine.

Contents, by area:

* occupancy grid and Monte Carlo localization (:mod:`experiments.bench.mcl`):
  :class:`GridArrays`, :func:`np_likelihood_field` (with the cached per-cell table of
  :func:`np_likelihood_table`), :func:`np_raycast` (the Amanatides-Woo traversal of
  :func:`jaxloc.maps.raycast` with clearance jumps, vectorised over live rays),
  :func:`np_beam_log_likelihood`, :func:`np_systematic`, the odometry motion model
  (:func:`np_odometry_noise_params`, :func:`np_motion_sample`), :func:`np_estimate` and
  the whole filter, :func:`np_mcl_run`;
* bootstrap filters on synthetic models (:mod:`experiments.bench.dpf`):
  :class:`NumpyLinear`, :class:`NumpyLandmark`, :class:`NumpyLandmarkCV` and
  :func:`np_filter_run`, all ``B`` particle sets in one ``[B, N, D]`` array, resampled by
  :func:`np_systematic_batch`;
* histograms of omni images (:mod:`experiments.bench.histograms`): ``cv2.calcHist``
  colour histograms, the OpenCV gradient-orientation pipeline
  (:class:`CvGradientHistograms`), ``cv2.compareHist`` matching (:func:`cv_match_loop`)
  and the vectorised chi-square table (:func:`np_chi_square_match`);
* DCT wall texture (:mod:`experiments.bench.texture`): :func:`np_dct_shift_energies`;
* angle-of-arrival spectra (:mod:`experiments.bench.aoa`): :func:`np_sar`,
  :func:`np_sar_complex_exp`, :func:`np_bartlett_covariance`, :func:`np_bartlett_beams`,
  :func:`np_music`;
* correlative scan matching (:mod:`experiments.bench.scan_matching`):
  :func:`np_scan_score_volume`;
* range fixes (:mod:`experiments.bench.ranges`): :func:`np_linear_multilateration`,
  :func:`np_huber_range_fixes`.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import jax
import numpy as np
import scipy.fft
from numpy.lib.stride_tricks import sliding_window_view
from scipy import special

from jaxloc import maps
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import BeamModel, LikelihoodFieldModel
from jaxloc.vision.camera import OmniCamera, unwarp_maps

F32 = np.float32
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
_LOG_2PI = math.log(2.0 * math.pi)
_SQRT2 = math.sqrt(2.0)
_TWO_PI = 2.0 * math.pi


# ============================================================ angles, weights


def np_wrap(angle):
    """Angles wrapped into ``[-pi, pi]`` by ``arctan2(sin, cos)``."""
    return np.arctan2(np.sin(angle), np.cos(angle))


def np_logsumexp(values: np.ndarray) -> F32:
    """``log(sum(exp(values)))`` of all elements, shifted by the maximum; ``-inf`` when
    every value is ``-inf``, NaN when the maximum is ``+inf`` or NaN."""
    top = np.max(values)
    if not np.isfinite(top):
        return F32(top) if top == -np.inf else F32(np.nan)
    return F32(top + np.log(np.sum(np.exp(values - top))))


def np_logsumexp_rows(values: np.ndarray) -> np.ndarray:
    """Row-wise log-sum-exp of ``[B, N]`` values, ``[B]`` (a row of ``-inf`` gives ``-inf``)."""
    top = np.max(values, axis=1, keepdims=True)
    top = np.where(np.isfinite(top), top, F32(0.0))
    return (top[:, 0] + np.log(np.sum(np.exp(values - top), axis=1))).astype(F32)


def np_normalise_log_weights(log_weights: np.ndarray) -> np.ndarray:
    """Log-weights minus their log-sum-exp (so that the weights sum to one)."""
    return log_weights - np_logsumexp(log_weights)


# ============================================================ occupancy grid


@dataclasses.dataclass
class GridArrays:
    """The NumPy view of an :class:`OccupancyGrid` that the baselines use."""

    distance: np.ndarray  # [H, W] float32
    occupied: np.ndarray  # [H, W] bool
    origin: np.ndarray  # [3] float32
    resolution: float
    max_distance: float

    @classmethod
    def from_grid(cls, grid: maps.OccupancyGrid) -> GridArrays:
        return cls(
            np.asarray(grid.distance, F32),
            np.asarray(grid.occupied),
            np.asarray(grid.origin, F32),
            float(grid.resolution),
            float(grid.max_distance),
        )

    @property
    def shape(self) -> tuple[int, int]:
        return self.distance.shape


def _np_world_to_grid(g: GridArrays, x, y):
    cos, sin = np.cos(g.origin[2]), np.sin(g.origin[2])
    dx = x - g.origin[0]
    dy = y - g.origin[1]
    return (cos * dx + sin * dy) / F32(g.resolution), (cos * dy - sin * dx) / F32(g.resolution)


# ============================================================ likelihood field


@dataclasses.dataclass(frozen=True)
class LFParams:
    """Likelihood-field constants, read from a :class:`LikelihoodFieldModel`."""

    log_w_hit: F32
    log_rand: F32  # log w_rand - log z_max
    sigma: F32
    log_sigma: F32
    temperature: F32

    @classmethod
    def from_model(cls, model: LikelihoodFieldModel) -> LFParams:
        if model.interpolation != "nearest" or tuple(model.laser_pose) != (0.0, 0.0, 0.0):
            raise ValueError("the NumPy likelihood field covers nearest cells, no laser offset")
        log_w = np.asarray(jax.nn.log_softmax(model.mixture_logits), F32)
        return cls(
            log_w[0],
            F32(log_w[1] - math.log(model.max_range)),
            F32(np.asarray(model.sigma)),
            F32(np.asarray(model.log_sigma)),
            F32(model.temperature),
        )


def np_lookup_distance(g: GridArrays, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Nearest-cell distance at world points; ``max_distance`` outside the grid."""
    height, width = g.shape
    u, v = _np_world_to_grid(g, x, y)
    col, row = np.floor(u), np.floor(v)
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    flat = np.clip(row, 0, height - 1).astype(np.int32) * width + np.clip(col, 0, width - 1).astype(
        np.int32
    )
    distance = np.take(g.distance.reshape(-1), flat)
    return np.where(inside, distance, F32(g.max_distance))


def np_log_density_of_distance(p: LFParams, d: np.ndarray) -> np.ndarray:
    """Per-beam log-density of the likelihood field at obstacle distance ``d``:
    ``logaddexp(log w_hit + log N(d; 0, sigma^2), log w_rand - log z_max)``."""
    log_hit = p.log_w_hit - F32(0.5) * np.square(d / p.sigma) - p.log_sigma - F32(_HALF_LOG_2PI)
    return np.logaddexp(log_hit, p.log_rand)


def np_likelihood_table(p: LFParams, g: GridArrays) -> np.ndarray:
    """The per-cell log-density table (the NumPy twin of ``LikelihoodFieldModel.precompute``)."""
    return np_log_density_of_distance(p, g.distance.reshape(-1))


def np_likelihood_field(
    p: LFParams, g: GridArrays, ranges, beam_angles, mask, poses: np.ndarray, table=None
) -> np.ndarray:
    """NumPy :meth:`LikelihoodFieldModel.log_likelihood`: ``[N]`` (with ``table``: the
    cached per-cell log-density, as after ``precompute``)."""
    # End points in cell units of the grid frame, as the library computes them.
    height, width = g.shape
    scale = F32(1.0 / g.resolution)
    oc, os_ = np.cos(g.origin[2]), np.sin(g.origin[2])
    dx, dy = poses[:, 0] - g.origin[0], poses[:, 1] - g.origin[1]
    gx = (oc * dx + os_ * dy)[:, None]
    gy = (-os_ * dx + oc * dy)[:, None]
    gt = np_wrap(poses[:, 2] - g.origin[2])[:, None]
    r = np.where(mask, ranges, F32(0.0))
    local_x = (r * np.cos(beam_angles) * scale)[None, :]
    local_y = (r * np.sin(beam_angles) * scale)[None, :]
    c, s = np.cos(gt), np.sin(gt)
    col = np.floor(gx * scale + c * local_x - s * local_y)
    row = np.floor(gy * scale + s * local_x + c * local_y)
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    flat = np.where(inside, row * width + col, 0).astype(np.int32)
    if table is None:
        distance = np.where(inside, np.take(g.distance.reshape(-1), flat), F32(g.max_distance))
        log_density = np_log_density_of_distance(p, distance)
    else:
        outside = np_log_density_of_distance(p, F32(g.max_distance))
        log_density = np.where(inside, np.take(table, flat), outside)
    log_density = np.where(mask[None, :], log_density, F32(0.0))
    return p.temperature * np.sum(log_density, axis=-1)


# ============================================================ ray casting, beam model


def np_raycast(
    g: GridArrays, poses: np.ndarray, beam_angles: np.ndarray, max_range: float
) -> np.ndarray:
    """NumPy :func:`jaxloc.maps.raycast`: the same Amanatides-Woo traversal with
    clearance jumps, vectorised over the live rays (compacted every step). ``[N, B]``."""
    height, width = g.shape
    res = F32(g.resolution)
    max_cells = max_range / g.resolution
    max_steps = math.ceil(max_cells * _SQRT2) + 4
    num_poses, num_beams = poses.shape[0], beam_angles.shape[0]

    headings = (poses[:, 2] - g.origin[2])[:, None]
    b = beam_angles[None, :]
    cos_h, sin_h, cos_b, sin_b = np.cos(headings), np.sin(headings), np.cos(b), np.sin(b)
    dir_x = (cos_h * cos_b - sin_h * sin_b).reshape(-1)
    dir_y = (sin_h * cos_b + cos_h * sin_b).reshape(-1)
    u, v = _np_world_to_grid(g, poses[:, 0], poses[:, 1])
    start_x = np.repeat(u, num_beams)
    start_y = np.repeat(v, num_beams)
    clearance = np.where(
        g.occupied, F32(-1.0), np.maximum(g.distance / res - F32(_SQRT2), F32(0.0))
    ).reshape(-1)

    with np.errstate(divide="ignore", invalid="ignore"):
        inv_x = F32(1.0) / dir_x
        inv_y = F32(1.0) / dir_y

        def slab(start, direction, size):
            moving = direction != 0.0
            safe = np.where(moving, direction, F32(1.0))
            low, high = (F32(0.0) - start) / safe, (F32(size) - start) / safe
            inside = (start >= 0.0) & (start < size)
            t_low = np.where(moving, np.minimum(low, high), np.where(inside, -np.inf, np.inf))
            t_high = np.where(moving, np.maximum(low, high), np.where(inside, np.inf, -np.inf))
            return t_low.astype(F32), t_high.astype(F32)

        low_x, high_x = slab(start_x, dir_x, width)
        low_y, high_y = slab(start_y, dir_y, height)
        t_enter = np.maximum(np.maximum(low_x, low_y), F32(0.0))
        misses = (t_enter >= np.minimum(high_x, high_y)) | (t_enter >= max_cells)
        cell_x = np.clip(np.floor(start_x + t_enter * dir_x), 0, width - 1)
        cell_y = np.clip(np.floor(start_y + t_enter * dir_y), 0, height - 1)

    t_out = t_enter.copy()
    hit_out = np.zeros(t_out.shape, bool)
    ids = np.flatnonzero(~misses)
    t = t_enter[ids]
    cx, cy = cell_x[ids], cell_y[ids]
    sx, sy, dx, dy = start_x[ids], start_y[ids], dir_x[ids], dir_y[ids]
    ix, iy = inv_x[ids], inv_y[ids]
    step_x = np.where(dx > 0.0, F32(1.0), F32(-1.0))
    step_y = np.where(dy > 0.0, F32(1.0), F32(-1.0))
    # The JAX caster runs 16 + 16 + 32 steps, then rounds of max_steps each; a ray is
    # finished at the latest after its first full last round.
    for _ in range(16 + 16 + 32 + max_steps):
        if ids.size == 0:
            break
        inside = (cx >= 0) & (cx < width) & (cy >= 0) & (cy < height)
        flat = np.clip(cy, 0, height - 1).astype(np.int32) * width + np.clip(
            cx, 0, width - 1
        ).astype(np.int32)
        skip = np.take(clearance, flat)
        hit_now = inside & (skip < 0.0)
        stop = hit_now | ~inside | (t >= max_cells)
        if stop.any():
            stopped = ids[stop]
            t_out[stopped] = t[stop]
            hit_out[stopped] = hit_now[stop]
            keep = ~stop
            ids, t, cx, cy, skip = ids[keep], t[keep], cx[keep], cy[keep], skip[keep]
            sx, sy, dx, dy, ix, iy = sx[keep], sy[keep], dx[keep], dy[keep], ix[keep], iy[keep]
            step_x, step_y = step_x[keep], step_y[keep]
        crossing_x = np.where(dx != 0.0, (np.where(dx > 0.0, cx + F32(1.0), cx) - sx) * ix, np.inf)
        crossing_y = np.where(dy != 0.0, (np.where(dy > 0.0, cy + F32(1.0), cy) - sy) * iy, np.inf)
        along_x = crossing_x < crossing_y
        t_cross = np.maximum(np.minimum(crossing_x, crossing_y), t)
        next_x = np.where(along_x, cx + step_x, cx)
        next_y = np.where(along_x, cy, cy + step_y)
        t_jump = t + skip
        # Jumps of a cell or more only (as the JAX caster: re-flooring after a tiny jump
        # could undo the entry clipping of a ray that starts on the grid's boundary).
        jump = (skip >= 1.0) & (t_jump > t_cross)
        if jump.any():
            next_x = np.where(jump, np.floor(sx + t_jump * dx), next_x)
            next_y = np.where(jump, np.floor(sy + t_jump * dy), next_y)
            t = np.where(jump, t_jump, t_cross).astype(F32)
        else:
            t = t_cross.astype(F32)
        cx, cy = next_x, next_y
    ranges = np.where(hit_out, np.minimum(t_out * res, F32(max_range)), F32(max_range))
    return ranges.reshape(num_poses, num_beams).astype(F32)


@dataclasses.dataclass(frozen=True)
class BeamParams:
    """Beam-model constants, read from a :class:`BeamModel`."""

    log_w: np.ndarray  # [4]
    sigma: F32
    lam: F32
    max_range: float
    max_width: float
    temperature: F32

    @classmethod
    def from_model(cls, model: BeamModel) -> BeamParams:
        if tuple(model.laser_pose) != (0.0, 0.0, 0.0):
            raise ValueError("the NumPy beam model covers a laser at the robot's origin")
        return cls(
            np.asarray(jax.nn.log_softmax(model.mixture_logits), F32),
            F32(np.asarray(model.sigma_hit)),
            F32(np.asarray(model.lambda_short)),
            float(model.max_range),
            float(model.max_width),
            F32(model.temperature),
        )


def np_beam_log_density(p: BeamParams, z: np.ndarray, z_star: np.ndarray) -> np.ndarray:
    """NumPy :meth:`BeamModel.beam_log_density` (broadcasting ``z`` against ``z_star``)."""
    z_max = F32(p.max_range)
    z, z_star = np.broadcast_arrays(z, z_star)
    z = np.clip(np.where(np.isfinite(z), z, z_max), F32(0.0), z_max)
    z_star = np.clip(z_star, F32(1e-3), z_max)
    sigma, lam = p.sigma, p.lam
    eta = special.ndtr((z_max - z_star) / sigma) - special.ndtr(-z_star / sigma)
    log_hit = (
        F32(-0.5) * np.square((z - z_star) / sigma)
        - np.log(sigma)
        - F32(_HALF_LOG_2PI)
        - np.log(np.maximum(eta, F32(1e-30)))
    )
    with np.errstate(divide="ignore"):
        log_short_value = np.log(lam) - lam * z - np.log(-np.expm1(-lam * z_star))
    log_short = np.where(z <= z_star, log_short_value, F32(-np.inf))
    width = F32(p.max_width)
    log_max = (
        F32(math.log(2.0))
        - F32(0.5) * np.square((z - z_max) / width)
        - F32(math.log(p.max_width))
        - F32(_HALF_LOG_2PI)
    )
    terms = (log_hit + p.log_w[0], log_short + p.log_w[1], log_max + p.log_w[2])
    log_rand = F32(-math.log(p.max_range)) + p.log_w[3]
    top = np.maximum(np.maximum(terms[0], terms[1]), np.maximum(terms[2], log_rand))
    total = np.exp(terms[0] - top) + np.exp(terms[1] - top) + np.exp(terms[2] - top)
    total = total + np.exp(log_rand - top)
    return top + np.log(total)


def np_beam_log_likelihood(
    p: BeamParams, g: GridArrays, ranges, beam_angles, mask, poses: np.ndarray, z_star=None
) -> np.ndarray:
    """NumPy :meth:`BeamModel.log_likelihood` with the exact caster: ``[N]``.
    ``z_star`` may be given (the test uses it to check the density on JAX's ranges)."""
    if z_star is None:
        z_star = np_raycast(g, poses, beam_angles, p.max_range)
    log_density = np_beam_log_density(p, ranges[None, :], z_star)
    log_density = np.where(mask[None, :], log_density, F32(0.0))
    return p.temperature * np.sum(log_density, axis=-1)


# ============================================================ resampling


def np_systematic(log_weights: np.ndarray, num_samples: int, uniform: float) -> np.ndarray:
    """Systematic resampling: ``searchsorted(cumsum(w), (arange(M) + u) / M, "right")``.

    The cumulative sum is float64 (the JAX resampler's is exact fixed point)."""
    w = np.exp(np_normalise_log_weights(log_weights))
    cumulative = np.cumsum(w, dtype=np.float64)
    cumulative /= cumulative[-1]
    points = (np.arange(num_samples, dtype=np.float64) + uniform) / num_samples
    ancestors = np.searchsorted(cumulative, points, side="right")
    return np.minimum(ancestors, log_weights.shape[0] - 1).astype(np.int32)


def np_systematic_batch(weights: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
    """Systematic resampling of ``B`` sets at once: ``weights [B, N]`` (rows sum to 1),
    ``uniforms [B]``; ancestors ``[B, N]``.

    Row ``b``'s normalised cumulative weights are shifted by ``b`` so that the rows
    concatenate into one sorted array; one ``np.searchsorted`` finds all ancestors."""
    batch, num = weights.shape
    cumulative = np.cumsum(weights, axis=1, dtype=np.float64)
    cumulative /= cumulative[:, -1:]
    rows = np.arange(batch, dtype=np.float64)[:, None]
    points = (np.arange(num, dtype=np.float64)[None, :] + uniforms[:, None]) / num
    flat = np.searchsorted((cumulative + rows).reshape(-1), (points + rows).reshape(-1), "right")
    ancestors = flat.reshape(batch, num) - np.arange(batch)[:, None] * num
    return np.clip(ancestors, 0, num - 1)


# ============================================================ odometry motion, estimate


@dataclasses.dataclass(frozen=True)
class MotionParams:
    """Odometry motion-model constants, read from an :class:`OdometryMotionModel`."""

    alphas: np.ndarray  # [4] float32
    min_rot_std: float
    min_trans_std: float
    min_translation: float

    @classmethod
    def from_model(cls, model: OdometryMotionModel) -> MotionParams:
        return cls(
            np.asarray(model.alphas, F32),
            model.min_rot_std,
            model.min_trans_std,
            model.min_translation,
        )


def np_odometry_noise_params(m: MotionParams, controls: np.ndarray):
    """``(rot1, trans, rot2, s_rot1, s_trans, s_rot2)`` of ``[K, 3]`` odometry increments
    (``K`` steps, or one per particle set), each ``[K]``: the decomposition and noise
    scales of :class:`OdometryMotionModel`, with its floors and backward-motion rule."""
    dx, dy, dtheta = controls[:, 0], controls[:, 1], controls[:, 2]
    trans_sq = dx * dx + dy * dy
    moving = trans_sq > F32(m.min_translation**2)
    trans = np.where(moving, np.sqrt(trans_sq), np.sqrt(trans_sq + F32(1e-30)))
    rot1 = np.where(moving, np.arctan2(dy, dx), F32(0.0))
    rot2 = np_wrap(dtheta - rot1)

    def magnitude(rot):
        return np.minimum(np.abs(rot), np.abs(np_wrap(rot - F32(np.pi))))

    a1, a2, a3, a4 = m.alphas
    r1, r2 = magnitude(rot1), magnitude(rot2)
    t2 = trans * trans
    s_rot1 = np.sqrt(a1 * r1 * r1 + a2 * t2 + F32(m.min_rot_std**2))
    s_trans = np.sqrt(a3 * t2 + a4 * (r1 * r1 + r2 * r2) + F32(m.min_trans_std**2))
    s_rot2 = np.sqrt(a1 * r2 * r2 + a2 * t2 + F32(m.min_rot_std**2))
    return tuple(np.asarray(a, F32) for a in (rot1, trans, rot2, s_rot1, s_trans, s_rot2))


def np_motion_sample(poses: np.ndarray, noise: np.ndarray, params_t) -> np.ndarray:
    """Prob. Rob. table 5.6 with given standard-normal ``noise [..., 3]`` and one step's
    params (each broadcasting against ``poses[..., 0]``): new poses ``[..., 3]``."""
    rot1, trans, rot2, s_rot1, s_trans, s_rot2 = params_t
    rot1_hat = rot1 + s_rot1 * noise[..., 0]
    trans_hat = trans + s_trans * noise[..., 1]
    rot2_hat = rot2 + s_rot2 * noise[..., 2]
    heading = poses[..., 2] + rot1_hat
    return np.stack(
        [
            poses[..., 0] + trans_hat * np.cos(heading),
            poses[..., 1] + trans_hat * np.sin(heading),
            np_wrap(heading + rot2_hat),
        ],
        axis=-1,
    )


def np_estimate(particles: np.ndarray, weights: np.ndarray):
    """Weighted mean (circular heading) and covariance (wrapped heading residual).

    Reductions by ``np.einsum`` rather than ``@``: no BLAS call, so no OpenBLAS worker
    threads left spinning next to XLA's on a small machine."""
    xy = np.einsum("n,ni->i", weights, particles[:, :2])
    sin_sum = np.einsum("n,n->", weights, np.sin(particles[:, 2]))
    cos_sum = np.einsum("n,n->", weights, np.cos(particles[:, 2]))
    theta = np.arctan2(sin_sum, cos_sum)
    mean = np.array([xy[0], xy[1], theta], F32)
    residual = np.empty_like(particles)
    residual[:, :2] = particles[:, :2] - xy[None, :]
    residual[:, 2] = np_wrap(particles[:, 2] - theta)
    covariance = np.einsum("n,ni,nj->ij", weights, residual, residual)
    return mean, covariance


# ============================================================ Monte Carlo localization


def np_mcl_run(
    motion: MotionParams,
    lf: LFParams,
    g: GridArrays,
    particles: np.ndarray,
    controls: np.ndarray,
    scans: tuple[np.ndarray, np.ndarray, np.ndarray],
    rng: np.random.Generator | None = None,
    randomness: tuple[np.ndarray, np.ndarray] | None = None,
    table: np.ndarray | None = None,
):
    """Vectorised NumPy MCL, the computation of ``particle_filter(..., "systematic",
    ess_threshold=1.0)`` over ``T`` steps: motion sampling, likelihood field,
    normalisation, ESS, mean and covariance, systematic resampling every step.

    Draws come from ``rng`` (the benchmark) or, for the tests, from ``randomness =
    (noise [T, N, 3], uniforms [T])`` (the filter's own draws).
    Returns ``(particles, means [T, 3], ess [T])``.
    """
    num = particles.shape[0]
    ranges, beam_angles, mask = scans
    steps = controls.shape[0]
    params = np_odometry_noise_params(motion, controls)
    log_weights = np.full((num,), -np.log(num), F32)
    uniform_log_weights = log_weights.copy()
    means = np.empty((steps, 3), F32)
    ess = np.empty((steps,), F32)
    for t in range(steps):
        if randomness is None:
            noise = rng.standard_normal((num, 3), dtype=F32)
            uniform = rng.random()
        else:
            noise, uniform = randomness[0][t], float(randomness[1][t])
        particles = np_motion_sample(particles, noise, tuple(a[t] for a in params))
        log_likelihood = np_likelihood_field(
            lf, g, ranges[t], beam_angles[t], mask[t], particles, table=table
        )
        log_likelihood = np.where(np.isnan(log_likelihood), F32(-np.inf), log_likelihood)
        combined = log_weights + log_likelihood
        total = np_logsumexp(combined)
        if not np.isfinite(total):  # degenerate: keep the weights, do not resample
            weights = np.exp(log_weights - np_logsumexp(log_weights))
            means[t], _ = np_estimate(particles, weights)
            ess[t] = 1.0 / np.sum(weights * weights)
            continue
        weights = np.exp(combined - total)
        ess[t] = 1.0 / np.sum(weights * weights)
        means[t], _ = np_estimate(particles, weights)
        cumulative = np.cumsum(weights, dtype=np.float64)
        cumulative /= cumulative[-1]
        points = (np.arange(num, dtype=np.float64) + uniform) / num
        ancestors = np.minimum(np.searchsorted(cumulative, points, side="right"), num - 1)
        particles = particles[ancestors]
        log_weights = uniform_log_weights
    return particles, means, ess


# ============================================================ bootstrap filters
#
# The NumPy twins of ``particle_filter(motion, sensor, "systematic", ess_threshold=1)``
# on the synthetic problems of :mod:`experiments.bench.dpf`; each model has ``sample(rng,
# particles [B, N, D], control [B, C])``, ``log_likelihood(observation [B, K], particles,
# world) -> [B, N]`` and ``estimate(particles, weights [B, N]) -> (mean, covariance)``.


def np_range_log_likelihood(observation, particles, world, range_std) -> np.ndarray:
    """``sum_l log N(z_l; ||p_bn - l||, s^2)``, ``[B, N]`` (all ranges observed)."""
    dx = particles[..., 0:1] - world[None, None, :, 0]
    dy = particles[..., 1:2] - world[None, None, :, 1]
    distance = np.sqrt(dx * dx + dy * dy)
    residual = (observation[:, None, :] - distance) / range_std
    const = F32(world.shape[0] * (-math.log(range_std) - 0.5 * _LOG_2PI))
    return F32(-0.5) * np.einsum("bnl,bnl->bn", residual, residual) + const


class NumpyLinear:
    """Linear-Gaussian motion ``x' = A x + b + q`` and sensor ``z = H x + r``, from a
    :class:`~jaxloc.motion.linear.LinearGaussianMotionModel` and a
    :class:`~jaxloc.sensors.linear.LinearGaussianSensor`; Euclidean estimate."""

    def __init__(self, motion, sensor):
        self.a = np.asarray(motion.transition, F32)
        self.q_std = np.asarray(motion.noise_std, F32)
        self.h = np.asarray(sensor.observation_matrix, F32)
        self.r_std = np.asarray(sensor.noise_std, F32)
        self.const = F32(-np.sum(np.log(self.r_std)) - 0.5 * self.h.shape[0] * _LOG_2PI)

    def sample(self, rng, particles, control):
        noise = rng.standard_normal(particles.shape, dtype=F32)
        moved = np.einsum("bnd,ed->bne", particles, self.a)
        return moved + control[:, None, :] + self.q_std * noise

    def log_likelihood(self, observation, particles, world):
        del world
        predicted = np.einsum("bnd,kd->bnk", particles, self.h)
        residual = (observation[:, None, :] - predicted) / self.r_std
        return F32(-0.5) * np.einsum("bnk,bnk->bn", residual, residual) + self.const

    def estimate(self, particles, weights):
        mean = np.einsum("bn,bnd->bd", weights, particles)
        residual = particles - mean[:, None, :]
        return mean, np.einsum("bn,bnd,bne->bde", weights, residual, residual)


class NumpyLandmark:
    """SE(2) poses: the odometry motion model (:func:`np_odometry_noise_params`,
    :func:`np_motion_sample`) of an :class:`~jaxloc.motion.OdometryMotionModel` and the
    ranges of a :class:`~jaxloc.sensors.landmarks.LandmarkRangeModel`; SE(2) estimate
    (circular mean of the heading)."""

    def __init__(self, motion, sensor):
        self.motion = MotionParams.from_model(motion)
        self.range_std = F32(np.asarray(sensor.range_std))

    def decompose(self, control):
        """The six per-set noise parameters of ``control [B, 3]``, each ``[B, 1]``."""
        return [v[:, None] for v in np_odometry_noise_params(self.motion, control)]

    def sample(self, rng, particles, control):
        params = self.decompose(control)
        noise = rng.standard_normal(particles.shape, dtype=F32)
        return np_motion_sample(particles, noise, params)

    def log_likelihood(self, observation, particles, world):
        return np_range_log_likelihood(observation, particles, world, self.range_std)

    def estimate(self, particles, weights):
        xy = np.einsum("bn,bni->bi", weights, particles[..., :2])
        theta = np.arctan2(
            np.einsum("bn,bn->b", weights, np.sin(particles[..., 2])),
            np.einsum("bn,bn->b", weights, np.cos(particles[..., 2])),
        )
        mean = np.concatenate([xy, theta[:, None]], axis=1).astype(F32)
        residual = particles - mean[:, None, :]
        residual[..., 2] = np_wrap(residual[..., 2])
        return mean, np.einsum("bn,bni,bnj->bij", weights, residual, residual)


class NumpyLandmarkCV(NumpyLinear):
    """The linear-Gaussian motion of :class:`NumpyLinear` with the landmark ranges of
    :class:`NumpyLandmark`; Euclidean estimate."""

    def __init__(self, motion, sensor):
        self.a = np.asarray(motion.transition, F32)
        self.q_std = np.asarray(motion.noise_std, F32)
        self.range_std = F32(np.asarray(sensor.range_std))

    def log_likelihood(self, observation, particles, world):
        return np_range_log_likelihood(observation, particles, world, self.range_std)


def np_filter_run(model, particles, controls, observations, world, rng):
    """Bootstrap filter over ``T`` steps for ``B`` sets ``[B, N, D]``: predict, weight,
    normalise, ESS, estimate, systematic resampling every step.

    Returns ``(log_evidence [B], means [B, T, D])``."""
    batch, num, dim = particles.shape
    steps = controls.shape[1]
    log_weights = np.full((batch, num), -np.log(num), F32)
    log_evidence = np.zeros((batch,), F32)
    means = np.empty((batch, steps, dim), F32)
    batch_index = np.arange(batch)[:, None]
    for t in range(steps):
        particles = model.sample(rng, particles, controls[:, t])
        log_likelihood = model.log_likelihood(observations[:, t], particles, world)
        log_likelihood = np.where(np.isnan(log_likelihood), F32(-np.inf), log_likelihood)
        combined = log_weights + log_likelihood
        increment = np_logsumexp_rows(combined)
        weights = np.exp(combined - increment[:, None])
        ess = 1.0 / np.sum(weights * weights, axis=1)
        del ess  # computed as the library does; the benchmark does not use it
        means[:, t], _ = model.estimate(particles, weights)
        log_evidence += increment
        ancestors = np_systematic_batch(weights, rng.random(batch))
        particles = particles[batch_index, ancestors]
        log_weights = np.full((batch, num), -np.log(num), F32)
    return log_evidence, means


# ============================================================ histograms (OpenCV)


def cv_color_histograms(images: np.ndarray, mask_u8: np.ndarray, bins: int) -> np.ndarray:
    """``cv2.calcHist`` per image and band, ``float32 [B, 3, bins]``."""
    out = np.empty((images.shape[0], 3, bins), F32)
    for b, image in enumerate(images):
        for c in range(3):
            out[b, c] = cv2.calcHist([image], [c], mask_u8, [bins], [0, 256]).reshape(-1)
    return out


def chromaticity_levels(image: np.ndarray, bins: int, reciprocal: bool = False) -> np.ndarray:
    """Chromaticity bins of a ``uint8`` RGB image as ``uint8 [H, W, 3]`` (``bins <= 256``).

    float32 ``rgb / (R + G + B)`` binned by ``min(floor(v bins), bins - 1)``; black pixels
    get the bin of ``float32(1/3)``, as :func:`~jaxloc.features.histograms.chromaticity`
    documents. ``reciprocal=True`` computes ``rgb * (1 / (R + G + B))`` instead, which is
    what XLA's algebraic simplifier turns ``rgb / broadcast(total)`` into (used only to
    explain the check, never timed)."""
    rgb = image.astype(F32)
    total = rgb.sum(axis=-1, keepdims=True)
    black = total[..., 0] == 0
    if reciprocal:
        rgb *= F32(1.0) / np.maximum(total, F32(1.0))
    else:
        rgb /= np.maximum(total, F32(1.0))
    rgb *= F32(bins)
    np.floor(rgb, out=rgb)
    np.minimum(rgb, F32(bins - 1), out=rgb)
    levels = rgb.astype(np.uint8)
    levels[black] = min(math.floor(F32(1.0 / 3.0) * F32(bins)), bins - 1)
    return levels


def cv_chromaticity_histograms(
    images: np.ndarray, mask_u8: np.ndarray, bins: int, reciprocal: bool = False
) -> np.ndarray:
    """NumPy chromaticity binning, then ``cv2.calcHist`` per band, ``float32 [B, 3, bins]``."""
    out = np.empty((images.shape[0], 3, bins), F32)
    for b, image in enumerate(images):
        levels = chromaticity_levels(image, bins, reciprocal)
        for c in range(3):
            out[b, c] = cv2.calcHist([levels], [c], mask_u8, [bins], [0, bins]).reshape(-1)
    return out


class CvGradientHistograms:
    """The OpenCV twin of ``gradient_orientation_histogram(unwarp(image, camera), bins,
    segments)``, for one camera: ``cv2.remap`` (``INTER_LINEAR``, ``BORDER_CONSTANT`` 0)
    with :func:`~jaxloc.vision.unwarp_maps`, ``cv2.cvtColor(RGB2GRAY) / 255``, one wrapped
    column each side (``cv2.copyMakeBorder(BORDER_WRAP)``), ``cv2.Sobel`` (``CV_32F``,
    ``ksize=3``), ``np.arctan2`` (``cv2.cartToPolar``'s angle is only accurate to about
    0.3 degrees) and ``cv2.magnitude``, then one magnitude-weighted ``np.bincount`` over
    ``strip * bins + bin`` (``cv2.calcHist`` takes no weights). ``__call__(images [B, H, W,
    3])`` returns ``float32 [B, segments, bins]``."""

    def __init__(self, camera: OmniCamera, bins: int, segments: int):
        self.map_x, self.map_y = unwarp_maps(camera)
        self.bins, self.segments = bins, segments
        height, width = camera.panorama_shape
        strip = np.arange(width) // (width // segments)
        self.strip_offset = np.broadcast_to((strip * bins)[None, :], (height, width)).copy()
        self.scale = F32(bins / _TWO_PI)
        self.pi = F32(math.pi)

    def panorama_gray(self, image: np.ndarray) -> np.ndarray:
        panorama = cv2.remap(
            image.astype(F32),
            self.map_x,
            self.map_y,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        gray = cv2.cvtColor(panorama, cv2.COLOR_RGB2GRAY)
        gray *= F32(1.0 / 255.0)
        return gray

    def histogram(self, image: np.ndarray) -> np.ndarray:
        gray = self.panorama_gray(image)
        wrapped = cv2.copyMakeBorder(gray, 0, 0, 1, 1, cv2.BORDER_WRAP)
        gx = cv2.Sobel(wrapped, cv2.CV_32F, 1, 0, ksize=3)[:, 1:-1]
        gy = cv2.Sobel(wrapped, cv2.CV_32F, 0, 1, ksize=3)[:, 1:-1]
        theta = np.arctan2(gy, gx)
        magnitude = cv2.magnitude(np.ascontiguousarray(gx), np.ascontiguousarray(gy))
        theta[theta >= self.pi] = -self.pi
        orientation = np.floor((theta + self.pi) * self.scale)
        np.clip(orientation, 0, self.bins - 1, out=orientation)
        index = self.strip_offset + orientation.astype(np.intp)
        counts = np.bincount(
            index.reshape(-1), weights=magnitude.reshape(-1), minlength=self.segments * self.bins
        )
        return counts.reshape(self.segments, self.bins)

    def __call__(self, images: np.ndarray) -> np.ndarray:
        return np.stack([self.histogram(image) for image in images]).astype(F32)


def cv_match_loop(
    query_segments: list[list[np.ndarray]],
    reference_segments: list[list[np.ndarray]],
    k: int | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Double loop of ``cv2.compareHist(HISTCMP_CHISQR_ALT) / 2`` per segment, then the
    sum of the ``k`` smallest segment distances (all when None); ``(best [q], [q, R])``."""
    chisqr_alt = cv2.HISTCMP_CHISQR_ALT
    compare = cv2.compareHist
    per_segment = np.array(
        [
            [
                [compare(a, b, chisqr_alt) for a, b in zip(query, ref, strict=True)]
                for ref in reference_segments
            ]
            for query in query_segments
        ]
    )
    per_segment *= 0.5
    distances = _smallest_k_rows(per_segment, k)
    return np.argmin(distances, axis=1), distances


def _smallest_k_rows(per_segment: np.ndarray, k: int | None) -> np.ndarray:
    if k is None or k == per_segment.shape[-1]:
        return per_segment.sum(axis=-1)
    return np.partition(per_segment, k - 1, axis=-1)[..., :k].sum(axis=-1)


def split_segments(features: np.ndarray) -> list[list[np.ndarray]]:
    """``[Q, S, K]`` features as ``Q`` lists of ``S`` contiguous ``[K]`` arrays (what
    :func:`cv_match_loop` takes, prepared outside the timing)."""
    return [[np.ascontiguousarray(segment) for segment in feature] for feature in features]


def np_chi_square_match(
    queries: np.ndarray, refs: np.ndarray, k: int | None, max_elements: int = 1 << 22
) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised NumPy chi-square table over chunks of queries; ``(best [Q], [Q, R])``.

    Per segment ``sum_i (q_i - r_i)^2 / (q_i + r_i)`` (``0 / 0 = 0``), then the sum of the
    ``k`` smallest segment distances (all when None); chunks hold at most about
    ``max_elements`` float32 terms."""
    per_query = refs.size
    chunk = max(1, max_elements // per_query)
    distances = np.empty((queries.shape[0], refs.shape[0]), F32)
    for start in range(0, queries.shape[0], chunk):
        q = queries[start : start + chunk, None]
        total = q + refs[None]
        diff = q - refs[None]
        diff *= diff
        terms = np.divide(diff, total, out=np.zeros_like(diff), where=total != 0)
        distances[start : start + chunk] = _smallest_k_rows(terms.sum(axis=-1), k)
    return np.argmin(distances, axis=1), distances


# ============================================================ DCT wall texture


def np_dct_shift_energies(
    images1: np.ndarray, images2: np.ndarray, ranges: np.ndarray, coefficients: int, max_shift: int
) -> np.ndarray:
    """Shift energies of ``B`` pairs of wall images ``[B, N, M]`` (ranges ``[B, M]``):
    ``scipy.fft.dct(type=2, norm="ortho")`` of the columns keeping ``coefficients``
    rows, then a NumPy loop over the shifts ``|x| <= max_shift``, each vectorised over the
    batch: ``E(x) = sum_i a_i ||f1(i) - f2(i + x)||^2 / sum_i a_i`` with ``a = 1 + r^2``
    over the overlap (``inf`` where it is under half the columns). ``[B, 2 S + 1]``."""
    k, s = coefficients, max_shift
    f1 = scipy.fft.dct(images1, type=2, norm="ortho", axis=1)[:, :k]  # [B, K, M]
    f2 = scipy.fft.dct(images2, type=2, norm="ortho", axis=1)[:, :k]
    m = f1.shape[2]
    weights = 1.0 + ranges * ranges  # [B, M]
    min_overlap = -(-m // 2)
    energies = np.full((f1.shape[0], 2 * s + 1), np.inf, np.float32)
    for index, shift in enumerate(range(-s, s + 1)):
        low, high = max(0, -shift), min(m, m - shift)
        if high - low < min_overlap:
            continue
        diff = f1[:, :, low:high] - f2[:, :, low + shift : high + shift]
        w = weights[:, low:high]
        energies[:, index] = np.sum(w * np.sum(diff * diff, axis=1), axis=1) / np.sum(w, axis=1)
    return energies


# ============================================================ angle of arrival


def np_normalise_max(power: np.ndarray) -> np.ndarray:
    """Each row over its maximum; an all-zero row stays zero (the library's rule)."""
    peak = np.max(power, axis=-1, keepdims=True)
    safe = np.where(peak > 0, peak, np.ones_like(peak))
    return np.where(peak > 0, power / safe, np.zeros_like(power))


def np_sar(
    channels: np.ndarray,
    orientations: np.ndarray,
    radius: float,
    wavelength: float,
    azimuths: np.ndarray,
) -> np.ndarray:
    """Normalised SAR profiles ``[B, A]`` of channels ``[B, N]`` (complex64) measured at
    orientations ``[B, N]`` of an arm of ``radius`` metres:
    ``P(alpha) = |(1/N) sum_i h_i exp(-j k r cos(alpha - phi_i))|^2 / max``,
    ``k = 2 pi / wavelength``. Per AP the float32 phase ``[A, N]``, its real ``cos`` /
    ``sin`` (into preallocated buffers) and two BLAS products with ``[Re h, Im h]``
    (NumPy's float32 ``cos`` / ``sin`` are SIMD loops, its complex ``exp`` is not)."""
    b, n = channels.shape
    kr = np.float32(2.0 * math.pi * radius / wavelength)
    phase = np.empty((azimuths.shape[0], n), np.float32)
    cos_phase, sin_phase = np.empty_like(phase), np.empty_like(phase)
    power = np.empty((b, azimuths.shape[0]), np.float32)
    scale = np.float32(1.0 / n)
    for i in range(b):
        np.subtract(azimuths[:, None], orientations[i][None, :], out=phase)
        np.cos(phase, out=phase)
        phase *= kr
        np.cos(phase, out=cos_phase)
        np.sin(phase, out=sin_phase)
        parts = np.stack([channels[i].real, channels[i].imag], axis=1)  # [N, 2]
        c = cos_phase @ parts  # [A, 2]: (C Re h, C Im h)
        s = sin_phase @ parts  # [A, 2]: (S Re h, S Im h)
        real = (c[:, 0] + s[:, 1]) * scale
        imag = (c[:, 1] - s[:, 0]) * scale
        power[i] = real * real + imag * imag
    return np_normalise_max(power)


def np_sar_complex_exp(
    channels: np.ndarray,
    orientations: np.ndarray,
    radius: float,
    wavelength: float,
    azimuths: np.ndarray,
) -> np.ndarray:
    """:func:`np_sar` with ``exp(-1j * phase)`` (complex64 ``[A, N]``) and ``E @ h`` per AP."""
    b, n = channels.shape
    kr = np.float32(2.0 * math.pi * radius / wavelength)
    minus_j = np.complex64(-1j)
    power = np.empty((b, azimuths.shape[0]), np.float32)
    for i in range(b):
        phase = kr * np.cos(azimuths[:, None] - orientations[i][None, :])
        total = np.exp(minus_j * phase) @ channels[i] / np.float32(n)
        power[i] = total.real * total.real + total.imag * total.imag
    return np_normalise_max(power)


def np_steering(positions: np.ndarray, wavelength: float, azimuths: np.ndarray) -> np.ndarray:
    """``[A, M]`` complex64 ``exp(+j k <x_m, u(alpha)>)`` from float32 ``cos`` / ``sin``,
    ``k = 2 pi / wavelength``, element positions ``[M, 2]``."""
    k = np.float32(2.0 * math.pi / wavelength)
    phase = k * (
        np.cos(azimuths)[:, None] * positions[None, :, 0]
        + np.sin(azimuths)[:, None] * positions[None, :, 1]
    )
    steering = np.empty(phase.shape, np.complex64)
    steering.real = np.cos(phase)
    steering.imag = np.sin(phase)
    return steering


def np_bartlett_beams(
    snapshots: np.ndarray, positions: np.ndarray, wavelength: float, azimuths: np.ndarray
) -> np.ndarray:
    """Normalised Bartlett spectra ``[B, A]`` of snapshots ``[B, T, M]``: per AP the beams
    ``Y conj(S)^T`` ``[T, A]`` and their mean power (the direct ``O(T A M)`` sum)."""
    conj_t = np.ascontiguousarray(np.conj(np_steering(positions, wavelength, azimuths)).T)
    b, t, _ = snapshots.shape
    power = np.empty((b, azimuths.shape[0]), np.float32)
    for i in range(b):
        beams = (snapshots[i] @ conj_t).view(np.float32)  # [T, 2A]: interleaved re, im
        squares = np.einsum("ta,ta->a", beams, beams)  # [2A]
        power[i] = (squares[0::2] + squares[1::2]) / np.float32(t)
    return np_normalise_max(power)


def np_covariances(snapshots: np.ndarray) -> np.ndarray:
    """``R = Y^T conj(Y) / T`` per AP, ``[B, M, M]`` complex64."""
    return np.matmul(snapshots.transpose(0, 2, 1), np.conj(snapshots)) / np.float32(
        snapshots.shape[1]
    )


def np_bartlett_covariance(
    snapshots: np.ndarray, positions: np.ndarray, wavelength: float, azimuths: np.ndarray
) -> np.ndarray:
    """The spectra of :func:`np_bartlett_beams` as ``Re(a^H R a)`` from the ``[M, M]``
    covariance per AP (``O(T M^2 + A M^2)``)."""
    steering = np_steering(positions, wavelength, azimuths)  # [A, M]
    covariance = np_covariances(snapshots)  # [B, M, M]
    power = np.sum((np.conj(steering)[None] @ covariance) * steering[None], axis=-1).real
    return np_normalise_max(power.astype(np.float32))


def np_music(
    snapshots: np.ndarray,
    positions: np.ndarray,
    wavelength: float,
    azimuths: np.ndarray,
    num_sources: int,
) -> np.ndarray:
    """Normalised MUSIC spectra ``[B, A]``: one batched ``np.linalg.eigh`` of the
    ``[B, M, M]`` covariances (ascending eigenvalues), the ``M - num_sources`` noise
    eigenvectors ``E_n`` and ``1 / max(||E_n^H a||^2 / M, 1e-20)``, over its maximum."""
    m = positions.shape[0]
    steering = np_steering(positions, wavelength, azimuths)  # [A, M]
    _, vectors = np.linalg.eigh(np_covariances(snapshots))  # ascending eigenvalues
    noise = np.conj(vectors[:, :, : m - num_sources])  # [B, M, M - K]
    projection = steering[None] @ noise  # [B, A, M - K]
    residual = np.sum(projection.real**2 + projection.imag**2, axis=-1) / np.float32(m)
    return np_normalise_max(np.float32(1.0) / np.maximum(residual, np.float32(1e-20)))


# ============================================================ correlative scan matching


def np_scan_score_volume(
    cells: np.ndarray,
    origin: np.ndarray,
    outside: float,
    resolution: float,
    ranges: np.ndarray,
    beam_angles: np.ndarray,
    prior: np.ndarray,
    headings: np.ndarray,
    shift_x: np.ndarray,
    shift_y: np.ndarray,
    max_range: float = math.inf,
    gather: str = "patches",
) -> np.ndarray:
    """Mean log-score ``[A, X, Y]`` of every candidate of a correlative scan-matching window
    (:meth:`jaxloc.solvers.CorrelativeScanMatcher.score_volume`), by brute force.

    The end points of the valid beams (finite, ``0 < r < max_range``) are rotated once per
    heading ``prior_theta + headings[a]`` and floored to cells at the prior's translation
    (``[A, B]``); the translations ``(shift_x[i], shift_y[j])`` (consecutive whole cells)
    then read ``cells[row + shift_y[j], col + shift_x[i]]``: one ``[Y, X]`` patch per end
    point and heading, gathered at once from a ``sliding_window_view`` of the grid padded
    with ``outside`` (starts clipped into the padding), summed over the beams and divided
    by their count. ``gather="cells"`` gathers the ``[A, B, X, Y]`` cells one by one
    instead (two broadcast index arrays, each clipped into the padding): the same numbers,
    without the patches' contiguous rows. ``cells [H, W]``, ``origin [3]`` as
    :class:`jaxloc.solvers.ScoreGrid`."""
    if gather not in ("patches", "cells"):
        raise ValueError(f"gather must be 'patches' or 'cells', got {gather!r}")
    cells = np.asarray(cells, F32)
    origin = np.asarray(origin, F32)
    ranges, beam_angles = np.asarray(ranges, F32), np.asarray(beam_angles, F32)
    prior = np.asarray(prior, F32)
    valid = np.isfinite(ranges) & (ranges > 0.0) & (ranges < max_range) & np.isfinite(beam_angles)
    valid &= bool(np.all(np.isfinite(prior)))
    ranges, beam_angles = np.where(valid, ranges, F32(0.0)), np.where(valid, beam_angles, F32(0.0))
    scale = F32(1.0 / resolution)
    cos, sin = np.cos(origin[2]), np.sin(origin[2])
    dx, dy = prior[0] - origin[0], prior[1] - origin[1]
    in_x, in_y = cos * dx + sin * dy, -sin * dx + cos * dy
    yaw = prior[2] + np.asarray(headings, F32) - origin[2]
    yaw = (yaw - F32(_TWO_PI) * np.round(yaw / F32(_TWO_PI)))[:, None]  # [A, 1]
    local_x = (ranges * np.cos(beam_angles) * scale)[None, :]
    local_y = (ranges * np.sin(beam_angles) * scale)[None, :]
    col = np.floor(in_x * scale + np.cos(yaw) * local_x - np.sin(yaw) * local_y)
    row = np.floor(in_y * scale + np.sin(yaw) * local_x + np.cos(yaw) * local_y)
    # Shifts run from low_x to low_x + X - 1 (whole cells); with a padding of more than
    # twice the largest shift, a patch clipped to the padded grid's edge lies in padding.
    shift_x, shift_y = np.asarray(shift_x), np.asarray(shift_y)
    size_x, size_y = len(shift_x), len(shift_y)
    pad = 2 * int(max(np.max(np.abs(shift_x)), np.max(np.abs(shift_y)))) + 1
    padded = np.pad(cells, pad, constant_values=F32(outside))
    bound = float(1 << 22)
    col = np.clip(col, -bound, bound).astype(np.int64)[:, valid]  # [A, V]
    row = np.clip(row, -bound, bound).astype(np.int64)[:, valid]
    count = F32(max(int(valid.sum()), 1))
    if gather == "cells":
        height, width = padded.shape
        cols = np.clip(col[:, :, None] + pad + shift_x[None, None, :], 0, width - 1)
        rows = np.clip(row[:, :, None] + pad + shift_y[None, None, :], 0, height - 1)
        gathered = padded[rows[:, :, None, :], cols[:, :, :, None]]  # [A, V, X, Y]
        return (gathered.sum(axis=1, dtype=F32) / count).astype(F32)
    patches = sliding_window_view(padded, (size_y, size_x))  # [Hp - Y + 1, Wp - X + 1, Y, X]
    left = np.clip(col + pad + int(shift_x[0]), 0, patches.shape[1] - 1)
    top = np.clip(row + pad + int(shift_y[0]), 0, patches.shape[0] - 1)
    sums = patches[top, left].sum(axis=1, dtype=F32)  # [A, Y, X]
    return (sums.transpose(0, 2, 1) / count).astype(F32)


# ============================================================ range fixes


def np_linear_multilateration(anchors: np.ndarray, ranges: np.ndarray) -> np.ndarray:
    """Linear least-squares positions ``[F, D]`` from ``ranges [F, M]`` to ``anchors
    [M, D]`` (every range used): the circle differences against the anchors' centroid of
    :func:`jaxloc.solvers.linear_multilateration`, one ``[D, D]`` solve per fix."""
    anchors, ranges = np.asarray(anchors, F32), np.asarray(ranges, F32)
    design = F32(2.0) * (anchors - anchors.mean(0))  # [M, D]
    squared = np.sum(anchors**2, -1)[None, :] - ranges**2  # [F, M]
    target = squared - squared.mean(-1, keepdims=True)
    normal = np.einsum("md,me->de", design, design)
    normal = normal + np.eye(anchors.shape[1], dtype=F32) * np.finfo(F32).eps
    return np.linalg.solve(normal, np.einsum("md,fm->df", design, target)).T.astype(F32)


def np_huber_range_fixes(
    anchors: np.ndarray, ranges: np.ndarray, loss_scale: float, iterations: int
) -> np.ndarray:
    """Huber-loss Levenberg-Marquardt positions ``[F, D]``, all ``F`` fixes at once: the
    steps of :func:`jaxloc.solvers.range_fix` (``loss="huber"``, no offset or scale term;
    IRLS weights ``min(1, c / |r|)``, damping ``lambda diag(J^T W J)``, a step kept when it
    does not raise the cost, ``lambda`` divided by 3 then, multiplied by 3 otherwise),
    started from :func:`np_linear_multilateration`."""
    anchors, ranges = np.asarray(anchors, F32), np.asarray(ranges, F32)
    c = F32(loss_scale)
    dim = anchors.shape[1]
    eye = np.eye(dim, dtype=F32)

    def residuals_and_jacobian(x):
        delta = x[:, None, :] - anchors[None]  # [F, M, D]
        norm = np.sqrt(np.einsum("fmd,fmd->fm", delta, delta))
        unit = delta / np.maximum(norm, np.finfo(F32).tiny)[..., None]
        return norm - ranges, unit

    def cost(residual):
        size = np.abs(residual)
        rho = np.where(size <= c, F32(0.5) * residual**2, c * (size - F32(0.5) * c))
        return rho.sum(-1)

    x = np_linear_multilateration(anchors, ranges)
    damping = np.full(len(x), F32(1e-3))
    for _ in range(iterations):
        residual, jac = residuals_and_jacobian(x)
        w = np.minimum(F32(1.0), c / np.maximum(np.abs(residual), F32(1e-30)))
        normal = np.einsum("fm,fmd,fme->fde", w, jac, jac)
        gradient = np.einsum("fmd,fm->fd", jac, w * residual)
        diagonal = np.einsum("fdd->fd", normal)[:, :, None] * eye
        damped = normal + damping[:, None, None] * (diagonal + F32(1e-12) * eye)
        candidate = x - np.linalg.solve(damped, gradient[..., None])[..., 0]
        better = np.isfinite(candidate).all(-1) & (
            cost(residuals_and_jacobian(candidate)[0]) <= cost(residual)
        )
        x = np.where(better[:, None], candidate, x).astype(F32)
        damping = np.clip(np.where(better, damping / 3, damping * 3), 1e-9, 1e9).astype(F32)
    return x
