"""Benchmark: jitted jaxloc against plain vectorised NumPy implementations of the same
computations, on the same (seeded, float32) inputs from the real intel map and log.

Run ``python -m experiments.bench`` (``make bench``); ``--quick`` is a smoke mode with
small sizes, ``--output PATH`` sets where the JSON report goes (default ``./bench.json``).

What is measured (each time is the median of ``>= 7`` repetitions after warm-up, with
``time.perf_counter`` and ``jax.block_until_ready``; compile time is the wall time of
``jax.jit(f).lower(...).compile()``):

1. ``likelihood_field``: :meth:`LikelihoodFieldModel.log_likelihood` (nearest cell),
   ``N`` particles x 180 beams of a real scan. Throughput: beam evaluations
   ``N * B`` per second; target ``>= 2e8`` evals/s for JAX.
2. ``beam_raycast``: :meth:`BeamModel.log_likelihood` with the exact ray caster,
   ``N`` particles x 60 beams, ``max_range`` 30 m. Throughput: rays per second;
   target JAX ``>= 5x`` NumPy. The NumPy ray caster is the *same algorithm* as
   :func:`jaxloc.maps.raycast`, vectorised over rays: an Amanatides-Woo traversal
   with distance-field clearance jumps, all live rays advanced together one step
   per iteration, finished rays compacted away each iteration (so it stops as soon
   as the last ray is done). That is the strongest fair baseline: a fixed-step
   march or a DDA without the clearance jumps would take many more steps. The
   smoke test checks the two casters agree to within one cell.
3. ``mcl_step``: :func:`jaxloc.filters.particle_filter` (odometry motion model,
   likelihood field, systematic resampling every step, weighted mean and
   covariance estimate) over ``T`` scans of the intel log inside
   :func:`jaxloc.filters.run` (``lax.scan``); time per step = total / ``T``.
   The NumPy MCL does the same computation per step: ``np.random`` normal draws,
   the same odometry-model equations, likelihood field by a gather in the grid's
   ``distance`` array, log-weight normalisation, ESS, weighted mean and covariance,
   systematic resampling by ``np.searchsorted``. Target JAX ``>= 10x`` NumPy.
4. ``systematic_resampling``: :func:`jaxloc.filters.resampling.systematic` of ``M``
   weights vs ``np.searchsorted(np.cumsum(w), (np.arange(M) + u) / M)`` with
   ``w = exp(lw - logsumexp(lw))`` (the JAX resampler normalises internally: max
   shift, exp, exact fixed-point prefix sum; the NumPy cumulative sum is float64 so
   that it, too, is accurate at 1e6 weights). Target ``>= 5x``.
5. ``breakdown``: where the time of one MCL step goes. Each piece (motion sampling,
   likelihood field, resampling with the particle gather, estimate) is jitted alone
   at the MCL sizes and run inside a ``lax.scan`` over the same ``T`` steps (so,
   like the full step, it pays no per-call dispatch); the NumPy pieces likewise.
   Also the motion sampling (and the full step) with ``rbg`` / ``unsafe_rbg`` keys
   instead of the default threefry.

6. ``calibration``: the gradient of the MCL filter's ``-log Z_hat`` (stop-gradient
   resampling) against its forward pass (target: at most 2x), and the time of one
   beam-model calibration iteration, Adam on the exact NLL vs EM (table 6.2).
7. ``differentiable_filtering`` (:mod:`experiments.bench_dpf`): bootstrap filters
   on a linear-Gaussian and a landmark-range model at ``N = 1,000`` and ``10,000``,
   ``B = 16`` sequences, ``T = 200`` against a vectorised NumPy filter (target at
   ``N = 10,000``: ``>= 4x``), gradient vs forward, and optimal-transport
   resampling at ``N = 1,000``, ``B = 16`` (target ``< 100 ms`` per step).
8. ``histograms`` (:mod:`experiments.bench_histograms`): colour and gradient-orientation
   histogram extraction from 480 x 640 omni images at ``B = 64`` against the OpenCV
   pipeline (``cv2.calcHist``, ``cv2.remap``, ``cv2.Sobel``; target: JAX at least as
   fast per image), and batched database matching against ``cv2.compareHist``.
9. ``texture`` (:mod:`experiments.bench_texture`): DCT features + shift search for a
   batch of wall-image pairs against ``scipy.fft.dct`` and a NumPy loop over shifts.
10. ``aoa`` (:mod:`experiments.bench_aoa`): SAR spectra of 16 access points (512
    snapshots x 720 azimuths), Bartlett and MUSIC spectra of an 8-element array,
    against NumPy (no target in the issue).

Everything is float32 except where noted. ``jax_numpy_rank_promotion`` is set to
``"raise"``, as in the tests.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from scipy import special

from jaxloc import filters, maps
from jaxloc.filters import resampling
from jaxloc.io import load_carmen
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import BeamModel, LaserScan, LikelihoodFieldModel, select_beams

PROJECT_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MAP_PATH = os.path.join(PROJECT_ROOT, "..", "shared", "data", "carmen", "maps", "intel.yaml")
LOG_PATH = os.path.join(PROJECT_ROOT, "..", "shared", "data", "carmen", "intel-corrected.log.gz")

F32 = np.float32
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
_SQRT2 = math.sqrt(2.0)


@dataclasses.dataclass(frozen=True)
class Sizes:
    lf_particles: int = 4000
    lf_beams: int = 180
    beam_particles: int = 1000
    beam_beams: int = 60
    beam_max_range: float = 30.0
    mcl_particles: int = 2000
    mcl_beams: int = 60
    mcl_steps: int = 200
    resample_size: int = 1_000_000
    repetitions: int = 7
    warmup: int = 2
    diagnostics: bool = True  # extra measurements: ray casting alone, full step per PRNG


FULL = Sizes()
QUICK = Sizes(
    lf_particles=500,
    beam_particles=100,
    mcl_particles=500,
    mcl_steps=20,
    resample_size=20_000,
    repetitions=7,
    warmup=1,
    diagnostics=False,
)

# Targets: ("throughput", evals/s of JAX) or ("ratio", numpy_time / jax_time).
TARGETS = {
    "likelihood_field": ("throughput", 2e8),
    "likelihood_field_cached": ("throughput", 2e8),
    "beam_raycast": ("ratio", 5.0),
    "mcl_step": ("ratio", 10.0),
    "systematic_resampling": ("ratio", 5.0),
}


# ============================================================================ inputs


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


def load_inputs():
    """The intel map (with its distance field) and log."""
    grid = maps.OccupancyGrid.from_ros_yaml(MAP_PATH)
    log = load_carmen(LOG_PATH)
    return grid, log


def scan_of(log, index: int, num_beams: int, max_range: float, keep_no_return: bool) -> LaserScan:
    """Scan ``index`` of the log through :func:`select_beams` (as float32 arrays)."""
    return select_beams(
        jnp.asarray(log.ranges[index]),
        jnp.asarray(log.beam_angles),
        num_beams,
        min_range=0.0,
        max_range=max_range,
        keep_no_return=keep_no_return,
    )


def scans_of(log, start: int, count: int, num_beams: int, max_range: float) -> LaserScan:
    """Scans ``start .. start + count - 1`` stacked on a leading time axis."""
    angles = jnp.asarray(log.beam_angles)
    select = jax.vmap(lambda r: select_beams(r, angles, num_beams, 0.0, max_range, False))
    return select(jnp.asarray(log.ranges[start : start + count]))


def particles_around(pose, num: int, seed: int, spread=(0.3, 0.3, 0.1)) -> np.ndarray:
    """``num`` float32 poses Gaussian around ``pose`` (seeded)."""
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((num, 3)) * np.asarray(spread)[None, :]
    particles = np.asarray(pose, np.float64)[None, :] + noise
    particles[:, 2] = np.arctan2(np.sin(particles[:, 2]), np.cos(particles[:, 2]))
    return particles.astype(F32)


def scan_to_numpy(scan: LaserScan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.asarray(scan.ranges, F32), np.asarray(scan.beam_angles, F32), np.asarray(scan.mask)


# ============================================================================ NumPy baselines


def _np_wrap(angle):
    return np.arctan2(np.sin(angle), np.cos(angle))


def _np_logsumexp(values: np.ndarray) -> F32:
    top = np.max(values)
    if not np.isfinite(top):
        return F32(top) if top == -np.inf else F32(np.nan)
    return F32(top + np.log(np.sum(np.exp(values - top))))


def _np_world_to_grid(g: GridArrays, x, y):
    cos, sin = np.cos(g.origin[2]), np.sin(g.origin[2])
    dx = x - g.origin[0]
    dy = y - g.origin[1]
    return (cos * dx + sin * dy) / F32(g.resolution), (cos * dy - sin * dx) / F32(g.resolution)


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
    gt = _np_wrap(poses[:, 2] - g.origin[2])[:, None]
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


def np_normalise_log_weights(log_weights: np.ndarray) -> np.ndarray:
    return log_weights - _np_logsumexp(log_weights)


def np_systematic(log_weights: np.ndarray, num_samples: int, uniform: float) -> np.ndarray:
    """Systematic resampling: ``searchsorted(cumsum(w), (arange(M) + u) / M, "right")``.

    The cumulative sum is float64 (the JAX resampler's is exact fixed point)."""
    w = np.exp(np_normalise_log_weights(log_weights))
    cumulative = np.cumsum(w, dtype=np.float64)
    cumulative /= cumulative[-1]
    points = (np.arange(num_samples, dtype=np.float64) + uniform) / num_samples
    ancestors = np.searchsorted(cumulative, points, side="right")
    return np.minimum(ancestors, log_weights.shape[0] - 1).astype(np.int32)


@dataclasses.dataclass(frozen=True)
class MotionParams:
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
    """``(rot1, trans, rot2, s_rot1, s_trans, s_rot2)`` of ``[T, 3]`` increments, each
    ``[T]`` (the decomposition and noise scales of :class:`OdometryMotionModel`)."""
    dx, dy, dtheta = controls[:, 0], controls[:, 1], controls[:, 2]
    trans_sq = dx * dx + dy * dy
    moving = trans_sq > F32(m.min_translation**2)
    trans = np.where(moving, np.sqrt(trans_sq), np.sqrt(trans_sq + F32(1e-30)))
    rot1 = np.where(moving, np.arctan2(dy, dx), F32(0.0))
    rot2 = _np_wrap(dtheta - rot1)

    def magnitude(rot):
        return np.minimum(np.abs(rot), np.abs(_np_wrap(rot - F32(np.pi))))

    a1, a2, a3, a4 = m.alphas
    r1, r2 = magnitude(rot1), magnitude(rot2)
    t2 = trans * trans
    s_rot1 = np.sqrt(a1 * r1 * r1 + a2 * t2 + F32(m.min_rot_std**2))
    s_trans = np.sqrt(a3 * t2 + a4 * (r1 * r1 + r2 * r2) + F32(m.min_trans_std**2))
    s_rot2 = np.sqrt(a1 * r2 * r2 + a2 * t2 + F32(m.min_rot_std**2))
    return tuple(np.asarray(a, F32) for a in (rot1, trans, rot2, s_rot1, s_trans, s_rot2))


def np_motion_sample(poses: np.ndarray, noise: np.ndarray, params_t) -> np.ndarray:
    """Table 5.6 with given standard-normal ``noise [N, 3]`` and one step's params."""
    rot1, trans, rot2, s_rot1, s_trans, s_rot2 = params_t
    rot1_hat = rot1 + s_rot1 * noise[:, 0]
    trans_hat = trans + s_trans * noise[:, 1]
    rot2_hat = rot2 + s_rot2 * noise[:, 2]
    heading = poses[:, 2] + rot1_hat
    return np.stack(
        [
            poses[:, 0] + trans_hat * np.cos(heading),
            poses[:, 1] + trans_hat * np.sin(heading),
            _np_wrap(heading + rot2_hat),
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
    residual[:, 2] = _np_wrap(particles[:, 2] - theta)
    covariance = np.einsum("n,ni,nj->ij", weights, residual, residual)
    return mean, covariance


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
        total = _np_logsumexp(combined)
        if not np.isfinite(total):  # degenerate: keep the weights, do not resample
            weights = np.exp(log_weights - _np_logsumexp(log_weights))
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


# ============================================================================ JAX side


def jax_mcl_filter(motion: OdometryMotionModel, lf: LikelihoodFieldModel):
    """The filter the experiments run (the likelihood field's table may be cached)."""
    return filters.particle_filter(motion, lf, "systematic", ess_threshold=1.0)


def jax_mcl_run_fn(pf):
    """``(key, state, controls, scans, grid) -> (final_state, infos)`` for ``jax.jit``."""

    def run(key, state, controls, scans, grid):
        return filters.run(pf, key, state, controls, scans, grid)[:2]

    return run


def jax_step_randomness(key, num_steps: int, num_particles: int):
    """The filter's own draws in :func:`jaxloc.filters.run` with ``particle_filter``:
    ``(noise [T, N, 3], uniforms [T])``. Mirrors the key use of ``run`` (split into
    ``T``) and ``step`` (split into 4: motion, resample, inject, order), the motion
    model's ``normal(key, (N, 3))`` and ``systematic``'s ``uniform(key, ())``."""
    keys = jax.random.split(key, num_steps)
    noise, uniforms = [], []
    for step_key in keys:
        key_motion, key_resample, _, _ = jax.random.split(step_key, 4)
        noise.append(np.asarray(jax.random.normal(key_motion, (num_particles, 3), jnp.float32)))
        uniforms.append(float(jax.random.uniform(key_resample, (), jnp.float32)))
    return np.stack(noise), np.asarray(uniforms)


# ============================================================================ timing


def _block(value):
    return jax.block_until_ready(value)


def median_time(fn: Callable[[], Any], repetitions: int, warmup: int) -> tuple[float, list[float]]:
    """Median wall time of ``fn()`` (blocked until ready) over ``repetitions`` runs."""
    for _ in range(warmup):
        _block(fn())
    times = []
    for _ in range(repetitions):
        start = time.perf_counter()
        _block(fn())
        times.append(time.perf_counter() - start)
    return float(np.median(times)), times


def paired_times(
    jax_fn: Callable[[], Any], numpy_fn: Callable[[], Any], repetitions: int, warmup: int
) -> tuple[float, list[float], float, list[float]]:
    """Medians of ``jax_fn`` and ``numpy_fn``, timed alternately (so that both sides
    see the same background load on a shared machine)."""
    for _ in range(warmup):
        _block(jax_fn())
        _block(numpy_fn())
    jax_times, numpy_times = [], []
    for _ in range(repetitions):
        for fn, times in ((jax_fn, jax_times), (numpy_fn, numpy_times)):
            start = time.perf_counter()
            _block(fn())
            times.append(time.perf_counter() - start)
    return float(np.median(jax_times)), jax_times, float(np.median(numpy_times)), numpy_times


def compile_jit(fn: Callable, *args, static_argnums=()):
    """``(compiled, seconds)`` of ``jax.jit(fn).lower(*args).compile()``."""
    start = time.perf_counter()
    compiled = jax.jit(fn, static_argnums=static_argnums).lower(*args).compile()
    return compiled, time.perf_counter() - start


def _result(
    name, jax_s, numpy_s, work, unit, compile_s, sizes, jax_times, numpy_times, note=""
) -> dict:
    kind, value = TARGETS[name]
    ratio = numpy_s / jax_s
    throughput = work / jax_s
    met = throughput >= value if kind == "throughput" else ratio >= value
    return {
        "jax_median_s": jax_s,
        "numpy_median_s": numpy_s,
        "ratio": ratio,
        "throughput": {"jax": throughput, "numpy": work / numpy_s, "unit": unit},
        "target": {"kind": kind, "value": value},
        "met": bool(met),
        "compile_s": compile_s,
        "sizes": sizes,
        "jax_min_s": min(jax_times),
        "numpy_min_s": min(numpy_times),
        "jax_times_s": jax_times,
        "numpy_times_s": numpy_times,
        "note": note,
    }


# ============================================================================ benchmarks


def _score(model, scan, poses, grid):
    """What the sensor benchmarks time: one model's log-likelihood of a particle set."""
    return model.log_likelihood(scan, poses, grid)


def bench_likelihood_field(grid, log, sizes: Sizes, say) -> tuple[dict, dict]:
    """The likelihood field computed directly and with its per-cell table cached."""
    model = LikelihoodFieldModel.create(max_range=30.0)
    index = 300
    scan = scan_of(log, index, sizes.lf_beams, model.max_range, keep_no_return=False)
    particles = particles_around(log.poses[index], sizes.lf_particles, seed=1)
    g = GridArrays.from_grid(grid)
    p = LFParams.from_model(model)
    ranges, angles, mask = scan_to_numpy(scan)
    jparticles = jnp.asarray(particles)
    work = sizes.lf_particles * sizes.lf_beams
    run_sizes = {
        "particles": sizes.lf_particles,
        "beams": sizes.lf_beams,
        "scored": int(mask.sum()),
    }

    def measure(name, jax_model, table, note):
        compiled, compile_s = compile_jit(_score, jax_model, scan, jparticles, grid)
        jax_s, jax_times, np_s, np_times = paired_times(
            lambda: compiled(jax_model, scan, jparticles, grid),
            lambda: np_likelihood_field(p, g, ranges, angles, mask, particles, table=table),
            sizes.repetitions,
            sizes.warmup,
        )
        # Interleaving with NumPy evicts the map from the caches; also time JAX alone.
        alone_s, _ = median_time(
            lambda: compiled(jax_model, scan, jparticles, grid), sizes.repetitions, sizes.warmup
        )
        say(
            f"  {name}: jax {jax_s * 1e3:.3f} ms (alone {alone_s * 1e3:.3f}), "
            f"numpy {np_s * 1e3:.3f} ms"
        )
        result = _result(
            name, jax_s, np_s, work, "beam evals/s", compile_s, run_sizes, jax_times, np_times, note
        )
        result["jax_alone_median_s"] = alone_s
        result["throughput"]["jax_alone"] = work / alone_s
        result["met_alone"] = bool(work / alone_s >= TARGETS[name][1])
        return result

    direct = measure("likelihood_field", model, None, "")
    cached = measure(
        "likelihood_field_cached",
        model.precompute(grid),
        np_likelihood_table(p, g),
        "per-cell log-density table cached on both sides (LikelihoodFieldModel.precompute)",
    )
    return direct, cached


def bench_beam(grid, log, sizes: Sizes, say) -> dict:
    model = BeamModel.create(max_range=sizes.beam_max_range, raycaster="exact")
    index = 300
    scan = scan_of(log, index, sizes.beam_beams, model.max_range, keep_no_return=True)
    particles = particles_around(log.poses[index], sizes.beam_particles, seed=2)
    g = GridArrays.from_grid(grid)
    p = BeamParams.from_model(model)
    ranges, angles, mask = scan_to_numpy(scan)
    jparticles = jnp.asarray(particles)
    compiled, compile_s = compile_jit(_score, model, scan, jparticles, grid)
    jax_s, jax_times, np_s, np_times = paired_times(
        lambda: compiled(model, scan, jparticles, grid),
        lambda: np_beam_log_likelihood(p, g, ranges, angles, mask, particles),
        sizes.repetitions,
        sizes.warmup,
    )
    work = sizes.beam_particles * sizes.beam_beams
    say(f"  beam model: jax {jax_s * 1e3:.3f} ms, numpy {np_s * 1e3:.3f} ms")
    result = _result(
        "beam_raycast",
        jax_s,
        np_s,
        work,
        "rays/s",
        compile_s,
        {
            "particles": sizes.beam_particles,
            "beams": sizes.beam_beams,
            "max_range_m": sizes.beam_max_range,
        },
        jax_times,
        np_times,
        note="NumPy caster: the same Amanatides-Woo traversal with distance-field clearance "
        "jumps, vectorised over live rays, compacted every step, exit when all are done",
    )
    if sizes.diagnostics:
        # The ray casting alone, on both sides (for the diagnosis).
        cast = lambda grid, poses, angles: maps.raycast(grid, poses, angles, model.max_range)
        jangles = jnp.asarray(angles)
        cast_compiled, cast_compile_s = compile_jit(cast, grid, jparticles, jangles)
        cast_jax_s, _, cast_np_s, _ = paired_times(
            lambda: cast_compiled(grid, jparticles, jangles),
            lambda: np_raycast(g, particles, angles, model.max_range),
            sizes.repetitions,
            sizes.warmup,
        )
        result["raycast_only"] = {
            "jax_median_s": cast_jax_s,
            "numpy_median_s": cast_np_s,
            "ratio": cast_np_s / cast_jax_s,
            "compile_s": cast_compile_s,
        }
        say(f"  ray casting alone: jax {cast_jax_s * 1e3:.3f} ms, numpy {cast_np_s * 1e3:.3f} ms")
    return result


def _mcl_inputs(grid, log, sizes: Sizes, start: int = 1):
    motion = OdometryMotionModel.create()
    lf = LikelihoodFieldModel.create(max_range=30.0)
    steps = sizes.mcl_steps
    controls = jnp.asarray(log.odometry_increments[start : start + steps])
    scans = scans_of(log, start, steps, sizes.mcl_beams, lf.max_range)
    particles = particles_around(log.poses[start - 1], sizes.mcl_particles, seed=3)
    return motion, lf, controls, scans, particles


def bench_mcl(grid, log, sizes: Sizes, say) -> dict:
    motion, lf, controls, scans, particles = _mcl_inputs(grid, log, sizes)
    # As in the experiments: the likelihood field's per-cell table is cached on both sides.
    pf = jax_mcl_filter(motion, lf.precompute(grid))
    key = jax.random.key(0)
    state = pf.init(key, jnp.asarray(particles))
    compiled, compile_s = compile_jit(jax_mcl_run_fn(pf), key, state, controls, scans, grid)
    g = GridArrays.from_grid(grid)
    m, p = MotionParams.from_model(motion), LFParams.from_model(lf)
    np_controls = np.asarray(controls, F32)
    np_scans = tuple(np.asarray(a) for a in (scans.ranges, scans.beam_angles, scans.mask))
    np_table = np_likelihood_table(p, g)

    def numpy_run():
        rng = np.random.default_rng(0)
        return np_mcl_run(m, p, g, particles, np_controls, np_scans, rng=rng, table=np_table)

    jax_total, jax_times, np_total, np_times = paired_times(
        lambda: compiled(key, state, controls, scans, grid),
        numpy_run,
        sizes.repetitions,
        sizes.warmup,
    )
    steps = sizes.mcl_steps
    jax_s, np_s = jax_total / steps, np_total / steps
    work = sizes.mcl_particles * sizes.mcl_beams
    say(f"  MCL step: jax {jax_s * 1e3:.3f} ms, numpy {np_s * 1e3:.3f} ms")

    # Both filters should track the log: distance of the mean from the corrected poses.
    _, infos = compiled(key, state, controls, scans, grid)
    reference = log.poses[1 : 1 + steps, :2]
    _, np_means, _ = numpy_run()
    result = _result(
        "mcl_step",
        jax_s,
        np_s,
        work,
        "particle-beams/s",
        compile_s,
        {"particles": sizes.mcl_particles, "beams": sizes.mcl_beams, "steps": steps},
        [t / steps for t in jax_times],
        [t / steps for t in np_times],
        note="per step = total over the scanned steps / steps",
    )
    result["ms_per_step"] = {"jax": jax_s * 1e3, "numpy": np_s * 1e3}
    result["mean_position_error_m"] = {
        "jax": float(np.mean(np.linalg.norm(np.asarray(infos.mean)[:, :2] - reference, axis=1))),
        "numpy": float(np.mean(np.linalg.norm(np_means[:, :2] - reference, axis=1))),
    }
    return result


def bench_resampling(sizes: Sizes, say) -> dict:
    num = sizes.resample_size
    rng = np.random.default_rng(4)
    log_weights = (rng.standard_normal(num) * 3.0).astype(F32)
    jlog_weights = jnp.asarray(log_weights)
    key = jax.random.key(5)
    compiled, compile_s = compile_jit(
        resampling.systematic, key, jlog_weights, num, static_argnums=2
    )
    uniform = float(jax.random.uniform(key, (), jnp.float32))
    jax_s, jax_times, np_s, np_times = paired_times(
        lambda: compiled(key, jlog_weights),
        lambda: np_systematic(log_weights, num, uniform),
        sizes.repetitions,
        sizes.warmup,
    )
    say(f"  resampling: jax {jax_s * 1e3:.3f} ms, numpy {np_s * 1e3:.3f} ms")
    return _result(
        "systematic_resampling",
        jax_s,
        np_s,
        num,
        "samples/s",
        compile_s,
        {"weights": num, "samples": num},
        jax_times,
        np_times,
        note="NumPy: exp(lw - logsumexp) + float64 cumsum + searchsorted; "
        "JAX: resampling.systematic (normalises internally)",
    )


def bench_calibration(grid, log, sizes: Sizes, say) -> dict:
    """Gradient vs forward of the full MCL filter, and time per calibration iteration.

    - ``mcl_gradient``: ``-log Z_hat`` of the MCL filter of ``mcl_step`` (odometry
      motion, likelihood field scored without its table so the gradient reaches
      ``sigma`` and the weights, systematic resampling every step) over the same
      ``T`` intel scans, and its gradient w.r.t. the motion alphas and the sensor
      parameters with the stop-gradient resampler. Target: gradient <= 2x forward.
    - ``beam_gd_iteration`` / ``beam_em_iteration``: one Adam step on the beam
      model's exact NLL and one EM iteration (Prob. Rob. table 6.2), both on the
      same ``50,000`` simulated beams (``calibrate_beam``'s data size).
    """
    import optax

    from jaxloc import calibration
    from jaxloc.filters.differentiable import StopGradient

    motion, lf, controls, scans, particles = _mcl_inputs(grid, log, sizes)
    particles = jnp.asarray(particles)
    key = jax.random.key(0)

    def neg_log_evidence(models):
        return calibration.negative_log_evidence(
            models[0], models[1], key, particles, controls, scans, grid, StopGradient()
        )

    forward, forward_compile = compile_jit(neg_log_evidence, (motion, lf))
    gradient, gradient_compile = compile_jit(jax.grad(neg_log_evidence), (motion, lf))
    forward_s, forward_times = median_time(lambda: forward((motion, lf)), sizes.repetitions, 1)
    gradient_s, gradient_times = median_time(lambda: gradient((motion, lf)), sizes.repetitions, 1)
    steps = sizes.mcl_steps
    ratio = gradient_s / forward_s
    say(
        f"  MCL log-evidence: forward {forward_s / steps * 1e3:.3f} ms/step, gradient "
        f"{gradient_s / steps * 1e3:.3f} ms/step ({ratio:.2f}x)"
    )
    mcl = {
        "forward_ms_per_step": forward_s / steps * 1e3,
        "gradient_ms_per_step": gradient_s / steps * 1e3,
        "gradient_over_forward": ratio,
        "target": {"kind": "at most", "value": 2.0},
        "met": bool(ratio <= 2.0),
        "compile_s": {"forward": forward_compile, "gradient": gradient_compile},
        "sizes": {"particles": sizes.mcl_particles, "beams": sizes.mcl_beams, "steps": steps},
        "forward_times_s": forward_times,
        "gradient_times_s": gradient_times,
    }

    num_beams = 50_000 if sizes.diagnostics else 5_000
    rng = np.random.default_rng(7)
    true = BeamModel.create(0.75, 0.12, 0.05, 0.08, sigma_hit=0.1, lambda_short=1.0, max_range=15.0)
    z_star = jnp.asarray(rng.uniform(0.5, 14.0, num_beams), jnp.float32)
    z = true.sample_ranges(jax.random.key(1), z_star)
    start = BeamModel.create(0.4, 0.2, 0.2, 0.2, sigma_hit=0.4, lambda_short=3.0, max_range=15.0)
    optimizer = optax.adam(0.05)

    def gd_step(model, opt_state):
        loss, grads = jax.value_and_grad(calibration.beam_nll)(model, z, z_star)
        updates, opt_state = optimizer.update(grads, opt_state, model)
        return optax.apply_updates(model, updates), opt_state, loss

    opt_state = optimizer.init(start)
    gd, gd_compile = compile_jit(gd_step, start, opt_state)
    iterations = 20

    def em_run(model):
        return calibration.em_beam_intrinsics(model, z, z_star, num_iterations=iterations, tol=0.0)

    em, em_compile = compile_jit(em_run, start)
    gd_s, gd_times = median_time(lambda: gd(start, opt_state), sizes.repetitions, 1)
    em_s, em_times = median_time(lambda: em(start), sizes.repetitions, 1)
    em_s /= iterations
    say(
        f"  beam calibration, {num_beams} beams: Adam step {gd_s * 1e3:.3f} ms, EM iteration "
        f"{em_s * 1e3:.3f} ms"
    )
    return {
        "mcl_gradient": mcl,
        "beam_gd_iteration": {
            "ms": gd_s * 1e3,
            "compile_s": gd_compile,
            "beams": num_beams,
            "times_s": gd_times,
        },
        "beam_em_iteration": {
            "ms": em_s * 1e3,
            "compile_s": em_compile,
            "beams": num_beams,
            "times_s": [t / iterations for t in em_times],
        },
    }


def bench_breakdown(grid, log, sizes: Sizes, full_step_s: float, np_full_step_s: float, say):
    """Per-step cost of each part of the MCL step, each jitted alone and scanned over
    the same steps, plus the motion sampling under other PRNG implementations."""
    motion, lf, controls, scans, particles = _mcl_inputs(grid, log, sizes)
    steps, num = sizes.mcl_steps, sizes.mcl_particles
    jparticles = jnp.asarray(particles)
    rng = np.random.default_rng(6)
    # Per-step weighted particle sets: the initial cloud, jittered, with random weights.
    clouds = jparticles[None] + jnp.asarray(
        rng.standard_normal((steps, num, 3)).astype(F32) * F32(0.05)
    )
    log_weights = jnp.asarray((rng.standard_normal((steps, num)) * 2.0).astype(F32))

    def motion_part(key, particles, controls):
        def body(poses, inputs):
            step_key, control = inputs
            new = motion.sample(step_key, poses, control)
            return new, new[0]

        keys = jax.random.split(key, controls.shape[0])
        return jax.lax.scan(body, particles, (keys, controls))

    def likelihood_part(clouds, scans, grid):
        def body(_, inputs):
            cloud, scan = inputs
            return None, lf.log_likelihood(scan, cloud, grid)

        return jax.lax.scan(body, None, (clouds, scans))[1]

    def resample_part(key, clouds, log_weights):
        def body(_, inputs):
            step_key, cloud, lw = inputs
            ancestors = resampling.systematic(step_key, lw, num)
            return None, cloud[ancestors][0]

        keys = jax.random.split(key, clouds.shape[0])
        return jax.lax.scan(body, None, (keys, clouds, log_weights))[1]

    def estimate_part(clouds, log_weights):
        def body(_, inputs):
            cloud, lw = inputs
            return None, (
                filters.weighted_mean(cloud, lw),
                filters.weighted_covariance(cloud, lw),
            )

        return jax.lax.scan(body, None, (clouds, log_weights))[1]

    key = jax.random.key(7)
    parts = {
        "motion_sampling": (motion_part, (key, jparticles, controls)),
        "likelihood_field": (likelihood_part, (clouds, scans, grid)),
        "resampling": (resample_part, (key, clouds, log_weights)),
        "estimate": (estimate_part, (clouds, log_weights)),
    }
    # NumPy pieces, same inputs.
    g = GridArrays.from_grid(grid)
    m, p = MotionParams.from_model(motion), LFParams.from_model(lf)
    np_controls = np.asarray(controls, F32)
    np_scans = tuple(np.asarray(a) for a in (scans.ranges, scans.beam_angles, scans.mask))
    np_clouds, np_lw = np.asarray(clouds), np.asarray(log_weights)

    def np_motion():
        generator = np.random.default_rng(0)
        params = np_odometry_noise_params(m, np_controls)
        poses = particles
        for t in range(steps):
            noise = generator.standard_normal((num, 3), dtype=F32)
            poses = np_motion_sample(poses, noise, tuple(a[t] for a in params))
        return poses

    def np_likelihood():
        return [
            np_likelihood_field(p, g, np_scans[0][t], np_scans[1][t], np_scans[2][t], np_clouds[t])
            for t in range(steps)
        ]

    def np_resample():
        generator = np.random.default_rng(0)
        return [
            np_clouds[t][np_systematic(np_lw[t], num, generator.random())] for t in range(steps)
        ]

    def np_est():
        out = []
        for t in range(steps):
            w = np.exp(np_normalise_log_weights(np_lw[t]))
            out.append(np_estimate(np_clouds[t], w))
        return out

    numpy_fns = {
        "motion_sampling": np_motion,
        "likelihood_field": np_likelihood,
        "resampling": np_resample,
        "estimate": np_est,
    }
    jax_parts, numpy_parts = {}, {}
    for name, (fn, args) in parts.items():
        compiled, compile_s = compile_jit(fn, *args)
        jax_total, _, np_total, _ = paired_times(
            lambda c=compiled, a=args: c(*a), numpy_fns[name], sizes.repetitions, 1
        )
        jax_parts[name] = {"per_step_s": jax_total / steps, "compile_s": compile_s}
        numpy_parts[name] = {"per_step_s": np_total / steps}
        say(
            f"  breakdown {name}: jax {jax_total / steps * 1e6:.1f} us/step, "
            f"numpy {np_total / steps * 1e6:.1f} us/step"
        )

    jax_sum = sum(v["per_step_s"] for v in jax_parts.values())
    np_sum = sum(v["per_step_s"] for v in numpy_parts.values())
    for name in jax_parts:
        jax_parts[name]["fraction_of_parts"] = jax_parts[name]["per_step_s"] / jax_sum
        jax_parts[name]["fraction_of_step"] = jax_parts[name]["per_step_s"] / full_step_s
        numpy_parts[name]["fraction_of_parts"] = numpy_parts[name]["per_step_s"] / np_sum
        numpy_parts[name]["fraction_of_step"] = numpy_parts[name]["per_step_s"] / np_full_step_s

    # PRNG implementations: motion sampling alone, and the full MCL step.
    rng_results = {}
    pf = jax_mcl_filter(motion, lf)
    run_fn = jax_mcl_run_fn(pf)
    for impl in ("threefry2x32", "rbg", "unsafe_rbg"):
        impl_key = jax.random.key(0, impl=impl)
        args = (impl_key, jparticles, controls)
        compiled, _ = compile_jit(motion_part, *args)
        motion_total, _ = median_time(lambda c=compiled, a=args: c(*a), sizes.repetitions, 1)
        rng_results[impl] = {"motion_sampling_per_step_s": motion_total / steps}
        if sizes.diagnostics:
            state = pf.init(impl_key, jparticles)
            run_args = (impl_key, state, controls, scans, grid)
            compiled_run, _ = compile_jit(run_fn, *run_args)
            run_total, _ = median_time(
                lambda c=compiled_run, a=run_args: c(*a), sizes.repetitions, 1
            )
            rng_results[impl]["mcl_step_s"] = run_total / steps
        say(f"  prng {impl}: {rng_results[impl]}")
    return {
        "jax": jax_parts,
        "numpy": numpy_parts,
        "jax_parts_sum_s": jax_sum,
        "numpy_parts_sum_s": np_sum,
        "jax_full_step_s": full_step_s,
        "numpy_full_step_s": np_full_step_s,
        "prng": rng_results,
        "note": "each JAX part jitted alone inside a lax.scan over the MCL steps; the rest "
        "of the step (normalisation, ESS, selects, key splits) is full step - sum of parts",
    }


# ============================================================================ report


def _fmt_time(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:8.1f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:8.3f} ms"
    return f"{seconds:8.3f} s "


def format_table(results: dict) -> str:
    header = (
        f"{'benchmark':<24}{'jax':>12}{'numpy':>12}{'ratio':>9}  "
        f"{'jax throughput':>22}  {'target':>16}  {'met':>4}  {'compile':>9}"
    )
    lines = [header, "-" * len(header)]
    for name, r in results.items():
        kind, value = r["target"]["kind"], r["target"]["value"]
        target = f">= {value:.0e}/s" if kind == "throughput" else f">= {value:g}x numpy"
        throughput = f"{r['throughput']['jax']:.3g} {r['throughput']['unit'].split('/')[0]}/s"
        lines.append(
            f"{name:<24}{_fmt_time(r['jax_median_s']):>12}{_fmt_time(r['numpy_median_s']):>12}"
            f"{r['ratio']:>8.2f}x  {throughput:>22}  {target:>16}  "
            f"{'yes' if r['met'] else 'no':>4}  {r['compile_s']:>8.2f}s"
        )
    for name, r in results.items():
        if "jax_alone_median_s" in r:
            lines.append(
                f"  {name}, JAX timed alone (no NumPy run in between): "
                f"{_fmt_time(r['jax_alone_median_s'])}, "
                f"{r['throughput']['jax_alone']:.3g} evals/s, "
                f"target {'met' if r['met_alone'] else 'not met'}"
            )
    return "\n".join(lines)


def format_breakdown(b: dict) -> str:
    lines = [f"{'MCL step part':<20}{'jax/step':>12}{'share':>8}{'numpy/step':>13}{'share':>8}"]
    for name, part in b["jax"].items():
        n = b["numpy"][name]
        lines.append(
            f"{name:<20}{_fmt_time(part['per_step_s']):>12}{part['fraction_of_parts']:>8.1%}"
            f"{_fmt_time(n['per_step_s']):>13}{n['fraction_of_parts']:>8.1%}"
        )
    lines.append(
        f"{'sum of parts':<20}{_fmt_time(b['jax_parts_sum_s']):>12}{'':>8}"
        f"{_fmt_time(b['numpy_parts_sum_s']):>13}"
    )
    lines.append(
        f"{'full step':<20}{_fmt_time(b['jax_full_step_s']):>12}{'':>8}"
        f"{_fmt_time(b['numpy_full_step_s']):>13}"
    )
    lines.append("PRNG impl      motion/step   MCL step")
    for impl, r in b["prng"].items():
        lines.append(
            f"{impl:<14}{_fmt_time(r['motion_sampling_per_step_s']):>12}"
            f"{_fmt_time(r['mcl_step_s']) if 'mcl_step_s' in r else '':>12}"
        )
    return "\n".join(lines)


def format_calibration(c: dict) -> str:
    mcl = c["mcl_gradient"]
    lines = [
        "calibration                          value        target",
        f"MCL -log Z forward (ms/step)          {mcl['forward_ms_per_step']:8.3f}",
        f"MCL gradient, stop-gradient (ms/step) {mcl['gradient_ms_per_step']:8.3f}",
        f"gradient / forward                    {mcl['gradient_over_forward']:8.2f}x    <= 2x "
        f"({'met' if mcl['met'] else 'not met'})",
        f"beam-model Adam step (ms, {c['beam_gd_iteration']['beams']} beams)  "
        f"{c['beam_gd_iteration']['ms']:8.3f}",
        f"beam-model EM iteration (ms)          {c['beam_em_iteration']['ms']:8.3f}",
    ]
    return "\n".join(lines)


def machine_info() -> dict:
    return {
        "cpu_count": os.cpu_count(),
        "jax_version": jax.__version__,
        "numpy_version": np.__version__,
        "devices": [str(d) for d in jax.devices()],
        "platform": platform.platform(),
        "processor": platform.processor(),
        "python": sys.version.split()[0],
        "load_average_1_5_15min": list(os.getloadavg()),
    }


def write_json(path: str, payload: dict) -> None:
    """Atomic write: a temporary file in the same folder, then ``os.replace``."""
    folder = os.path.dirname(os.path.abspath(path))
    descriptor, temporary = tempfile.mkstemp(dir=folder, prefix=".bench-", suffix=".json.part")
    try:
        with os.fdopen(descriptor, "w") as stream:
            json.dump(payload, stream, indent=2)
            stream.write("\n")
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.remove(temporary)
        raise


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (smoke test, < 60 s)")
    parser.add_argument("--output", default="bench.json", help="JSON report path")
    args = parser.parse_args(argv)
    jax.config.update("jax_numpy_rank_promotion", "raise")
    sizes = QUICK if args.quick else FULL
    say = lambda text: print(text, file=sys.stderr, flush=True)

    start = time.perf_counter()
    load_before = list(os.getloadavg())
    grid, log = load_inputs()
    say(
        f"loaded intel map {grid.shape} and log {log.ranges.shape} in "
        f"{time.perf_counter() - start:.1f} s"
    )
    direct, cached = bench_likelihood_field(grid, log, sizes, say)
    results = {
        "likelihood_field": direct,
        "likelihood_field_cached": cached,
        "beam_raycast": bench_beam(grid, log, sizes, say),
        "mcl_step": bench_mcl(grid, log, sizes, say),
        "systematic_resampling": bench_resampling(sizes, say),
    }
    breakdown = bench_breakdown(
        grid,
        log,
        sizes,
        results["mcl_step"]["jax_median_s"],
        results["mcl_step"]["numpy_median_s"],
        say,
    )
    calibration_results = bench_calibration(grid, log, sizes, say)
    from experiments import bench_dpf

    dpf = bench_dpf.run_dpf_benchmarks(args.quick, say=say)
    from experiments import bench_histograms

    histogram_results = bench_histograms.run_histogram_benchmarks(args.quick, say=say)
    from experiments import bench_texture

    texture_results = bench_texture.run_texture_benchmarks(args.quick, say=say)
    from experiments import bench_aoa

    aoa_results = bench_aoa.run_aoa_benchmarks(args.quick, say=say)
    print(bench_aoa.format_aoa_table(aoa_results))
    elapsed = time.perf_counter() - start
    table = format_table(results)
    print(table)
    print()
    print(format_breakdown(breakdown))
    print()
    print(format_calibration(calibration_results))
    # (the dpf, histogram and texture benchmarks printed their own tables; AoA above.)
    payload = {
        "mode": "quick" if args.quick else "full",
        "sizes": dataclasses.asdict(sizes),
        "benchmarks": results,
        "breakdown": breakdown,
        "calibration": calibration_results,
        "differentiable_filtering": dpf,
        "histograms": histogram_results,
        "texture": texture_results,
        "aoa": aoa_results,
        "compile_s": {name: r["compile_s"] for name, r in results.items()},
        "machine": {**machine_info(), "load_average_at_start": load_before},
        "dtype": "float32",
        "wall_time_s": elapsed,
    }
    write_json(args.output, payload)
    load_after = os.getloadavg()[0]
    print(
        f"\nwrote {args.output} ({elapsed:.1f} s; {os.cpu_count()} CPUs, 1-min load average "
        f"{load_before[0]:.1f} at start, {load_after:.1f} at end: other processes share the "
        "CPUs when it exceeds the CPU count)"
    )
    return payload


if __name__ == "__main__":
    main()
