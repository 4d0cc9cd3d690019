"""Benchmark area ``dpf``: the bootstrap and differentiable particle filter on synthetic
models, against the vectorised NumPy filters of :mod:`experiments.bench.baselines`.

Run alone with ``python -m experiments.bench --only dpf [--quick]
[--gradient-particles N]``.

What is measured (times are medians over repetitions after compilation and warm-up,
``time.perf_counter`` around ``jax.block_until_ready``; a *step* is all ``B`` sequences
advancing by one time step, so ``ms/step = run time / T``):

1. ``filter``: :func:`jaxloc.filters.particle_filter` (systematic resampling every step,
   ``ess_threshold=1``, weighted mean and covariance estimate) inside
   :func:`jaxloc.filters.run`, ``jax.vmap`` over ``B`` sequences and ``jax.jit`` over
   the whole run, against a vectorised NumPy implementation of the same filter (all
   ``B`` particle sets in one ``[B, N, D]`` array; systematic resampling of all sets by
   one ``np.searchsorted`` on row-offset cumulative weights). Three models:

   * ``linear``: a 2-D constant-velocity model (``D = 4``: position, velocity),
     :class:`~jaxloc.motion.linear.LinearGaussianMotionModel` and a position sensor
     :class:`~jaxloc.sensors.linear.LinearGaussianSensor` (``K = 2``);
   * ``landmark_cv``: the constant-velocity motion model of ``linear`` with the
     landmark range sensor (``L = 8``), Euclidean estimate;
   * ``landmark``: SE(2) poses, :class:`~jaxloc.motion.OdometryMotionModel` and
     :class:`~jaxloc.sensors.landmarks.LandmarkRangeModel` with ``L = 8`` landmarks;
     SE(2) estimate (circular mean of the heading), as the filter's default.

   Target: JAX ``>= 4x`` NumPy per step at ``N = 10,000``.
2. ``gradient``: ``jax.grad`` of the summed log-evidence of the ``B`` runs w.r.t. all
   model parameters with ``resampler=StopGradient()`` (Scibior & Wood 2021), against
   the forward run of the same function. Target: gradient ``<= 2x`` forward.
3. ``ot_resampling``: one entropic optimal-transport resampling
   (``as_resampler("ot")``, if :mod:`jaxloc.filters.optimal_transport` is present) of
   ``B`` particle sets of ``N`` SE(2) particles (``vmap``). Target ``< 100 ms``.
4. ``elementwise`` (diagnostic): the per-element cost of the operations an SE(2) step
   leans on (``sin``, ``atan2``, angle wrapping, ``exp``, normal draws), JAX against
   NumPy.

Everything is float32; inputs are seeded. NumPy runs single-threaded element-wise
code (``np.einsum`` without BLAS, so no OpenBLAS threads spin next to XLA's).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from experiments.bench.baselines import (
    NumpyLandmark,
    NumpyLandmarkCV,
    NumpyLinear,
    np_filter_run,
)
from experiments.bench.harness import (
    block,
    compile_jit,
    markdown_table,
    median_time,
    paired_times,
    register,
)
from experiments.bench.harness import say as stderr_say
from jaxloc import filters
from jaxloc import random as jl_random
from jaxloc.filters import differentiable
from jaxloc.motion import OdometryMotionModel
from jaxloc.motion.linear import LinearGaussianMotionModel
from jaxloc.sensors.landmarks import LandmarkRangeModel
from jaxloc.sensors.linear import LinearGaussianSensor

__all__ = ["DPFSizes", "FULL", "QUICK", "format_dpf_table", "run_dpf_benchmarks"]

F32 = np.float32


@dataclasses.dataclass(frozen=True)
class DPFSizes:
    batch: int = 16
    steps: int = 200
    particles: tuple[int, ...] = (1_000, 10_000)
    gradient_particles: int = 1_000
    ot_particles: int = 1_000
    landmarks: int = 8
    gradient_problems: tuple[str, ...] = ("linear", "landmark", "landmark_cv")
    repetitions: int = 3
    warmup: int = 1


FULL = DPFSizes()
QUICK = DPFSizes(
    batch=4,
    steps=20,
    particles=(500,),
    gradient_particles=200,
    ot_particles=200,
    repetitions=3,
    gradient_problems=("landmark",),
)

TARGETS = {
    "filter": ("numpy / jax per step >= 4 at the largest N", 4.0),
    "gradient": ("gradient / forward <= 2", 2.0),
    "ot_resampling": ("one OT resampling < 100 ms", 0.1),
}

DT = 0.1


# ============================================================================ problems


@dataclasses.dataclass
class Problem:
    """One benchmark problem: JAX models, NumPy constants and ``B`` seeded sequences."""

    name: str
    motion: Any
    sensor: Any
    world: np.ndarray | None
    controls: np.ndarray  # [B, T, C]
    observations: np.ndarray  # [B, T, K]
    initial_mean: np.ndarray  # [D]
    initial_std: np.ndarray  # [D]
    estimator: Callable | None  # None: the filter's SE(2) default
    start: np.ndarray | None = None  # [B, D]: per-sequence offset of the initial particles

    @property
    def dim(self) -> int:
        return self.initial_mean.shape[0]

    def initial_particles(self, num: int, seed: int) -> np.ndarray:
        batch = self.controls.shape[0]
        rng = np.random.default_rng(seed)
        noise = rng.standard_normal((batch, num, self.dim)).astype(F32)
        return (self.initial_mean[None, None, :] + self.initial_std[None, None, :] * noise).astype(
            F32
        )


def plain_estimator(particles, log_weights):
    """Weighted mean and covariance of Euclidean particles."""
    w = jax.nn.softmax(log_weights)
    mean = jnp.sum(w[:, None] * particles, axis=0)
    residual = particles - mean[None, :]
    return mean, jnp.einsum("n,ni,nj->ij", w, residual, residual)


def linear_problem(batch: int, steps: int, seed: int = 0) -> Problem:
    """Constant velocity in 2-D, position observed: ``x = (px, py, vx, vy)``."""
    a = np.eye(4)
    a[0, 2] = a[1, 3] = DT
    q_std = np.array([0.01, 0.01, 0.1, 0.1])
    h = np.zeros((2, 4))
    h[0, 0] = h[1, 1] = 1.0
    r_std = np.array([0.2, 0.2])
    motion = LinearGaussianMotionModel.create(a, noise_std=q_std)
    sensor = LinearGaussianSensor.create(h, noise_std=r_std)
    rng = np.random.default_rng(seed)
    mean0, std0 = np.array([0.0, 0.0, 1.0, 0.5]), np.array([0.5, 0.5, 0.3, 0.3])
    x = mean0[None, :] + std0[None, :] * rng.standard_normal((batch, 4))
    observations = np.empty((batch, steps, 2))
    for t in range(steps):
        x = x @ a.T + q_std[None, :] * rng.standard_normal((batch, 4))
        observations[:, t] = x @ h.T + r_std[None, :] * rng.standard_normal((batch, 2))
    controls = np.zeros((batch, steps, 4), F32)  # additive offsets b_t = 0
    return Problem(
        "linear",
        motion,
        sensor,
        None,
        controls,
        observations.astype(F32),
        mean0.astype(F32),
        std0.astype(F32),
        plain_estimator,
    )


def _compose_increment(poses: np.ndarray, increment: np.ndarray) -> np.ndarray:
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    return np.stack(
        [
            poses[:, 0] + c * increment[:, 0] - s * increment[:, 1],
            poses[:, 1] + s * increment[:, 0] + c * increment[:, 1],
            np.arctan2(
                np.sin(poses[:, 2] + increment[:, 2]), np.cos(poses[:, 2] + increment[:, 2])
            ),
        ],
        axis=-1,
    )


def landmark_problem(batch: int, steps: int, num_landmarks: int, seed: int = 1) -> Problem:
    """A robot driving arcs among ``num_landmarks`` landmarks on a circle of radius 8 m;
    odometry increments with small noise, ranges with 0.2 m noise."""
    motion = OdometryMotionModel.create(alphas=(0.01, 0.01, 0.01, 0.01))
    range_std = 0.2
    sensor = LandmarkRangeModel.create(range_std=range_std)
    angles = np.linspace(0.0, 2.0 * np.pi, num_landmarks, endpoint=False)
    landmarks = 8.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    rng = np.random.default_rng(seed)
    poses = np.zeros((batch, 3))
    poses[:, 0] = rng.uniform(-2.0, 2.0, batch)
    poses[:, 1] = rng.uniform(-2.0, 2.0, batch)
    start = poses.copy()
    controls = np.empty((batch, steps, 3))
    observations = np.empty((batch, steps, num_landmarks))
    turn_rate = rng.uniform(-0.05, 0.05, batch)
    for t in range(steps):
        true_increment = np.stack(
            [np.full(batch, 0.1), np.zeros(batch), turn_rate + 0.03 * np.sin(0.05 * t)], axis=1
        )
        poses = _compose_increment(poses, true_increment)
        controls[:, t] = true_increment + rng.standard_normal((batch, 3)) * [0.005, 0.002, 0.003]
        distance = np.linalg.norm(poses[:, None, :2] - landmarks[None, :, :], axis=-1)
        observations[:, t] = distance + range_std * rng.standard_normal(distance.shape)
    return Problem(
        "landmark",
        motion,
        sensor,
        landmarks.astype(F32),
        controls.astype(F32),
        observations.astype(F32),
        np.zeros(3, F32),
        np.array([0.3, 0.3, 0.1], F32),
        None,
        start.astype(F32),  # each sequence starts near its own pose
    )


def landmark_cv_problem(batch: int, steps: int, num_landmarks: int, seed: int = 2) -> Problem:
    """Constant velocity in 2-D (``x = (px, py, vx, vy)``, the linear motion model) with
    range measurements to ``num_landmarks`` landmarks (0.2 m noise)."""
    linear = linear_problem(batch, 1, seed)
    a = np.asarray(linear.motion.transition, np.float64)
    q_std = np.array([0.01, 0.01, 0.05, 0.05])
    motion = LinearGaussianMotionModel.create(a, noise_std=q_std)
    range_std = 0.2
    sensor = LandmarkRangeModel.create(range_std=range_std)
    angles = np.linspace(0.0, 2.0 * np.pi, num_landmarks, endpoint=False)
    landmarks = 8.0 * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    rng = np.random.default_rng(seed)
    mean0, std0 = np.array([0.0, 0.0, 0.3, 0.2]), np.array([0.5, 0.5, 0.1, 0.1])
    x = mean0[None, :] + std0[None, :] * rng.standard_normal((batch, 4))
    observations = np.empty((batch, steps, num_landmarks))
    for t in range(steps):
        x = x @ a.T + q_std[None, :] * rng.standard_normal((batch, 4))
        distance = np.linalg.norm(x[:, None, :2] - landmarks[None, :, :], axis=-1)
        observations[:, t] = distance + range_std * rng.standard_normal(distance.shape)
    return Problem(
        "landmark_cv",
        motion,
        sensor,
        landmarks.astype(F32),
        np.zeros((batch, steps, 4), F32),
        observations.astype(F32),
        mean0.astype(F32),
        std0.astype(F32),
        plain_estimator,
    )


def initial_particles(problem: Problem, num: int, seed: int) -> np.ndarray:
    particles = problem.initial_particles(num, seed)
    if problem.start is not None:
        particles = particles + problem.start[:, None, :]
        particles[..., 2] = np.arctan2(np.sin(particles[..., 2]), np.cos(particles[..., 2]))
    return particles.astype(F32)


# ============================================================================ JAX side


def jax_run_fn(problem: Problem, resampler: Any = "systematic"):
    """``(models, keys [B], particles [B, N, D], controls, observations, world) ->
    (log_evidence [B], means [B, T, D])``, the ``B`` runs under ``vmap``."""

    def run_one(models, key, particles, controls, observations, world):
        motion, sensor = models
        pf = filters.particle_filter(
            motion, sensor, resampler, ess_threshold=1.0, estimator=problem.estimator
        )
        state = pf.init(key, particles)
        final, infos, _ = filters.run(pf, key, state, controls, observations, world)
        return final.log_evidence, infos.mean

    def run_batch(models, keys, particles, controls, observations, world):
        return jax.vmap(run_one, in_axes=(None, 0, 0, 0, 0, None))(
            models, keys, particles, controls, observations, world
        )

    return run_batch


def jax_gradient_fn(problem: Problem):
    """``jax.grad`` w.r.t. the models of the summed log-evidence (stop-gradient resampling)."""
    forward = jax_run_fn(problem, differentiable.StopGradient())

    def loss(models, *args):
        return jnp.sum(forward(models, *args)[0])

    return forward, jax.grad(loss)


# ============================================================================ benchmarks


def _jax_args(problem: Problem, num: int, seed: int):
    batch = problem.controls.shape[0]
    keys = jax.random.split(jax.random.key(seed), batch)
    world = None if problem.world is None else jnp.asarray(problem.world)
    return (
        (problem.motion, problem.sensor),
        keys,
        jnp.asarray(initial_particles(problem, num, seed)),
        jnp.asarray(problem.controls),
        jnp.asarray(problem.observations),
        world,
    )


def _numpy_model(problem: Problem):
    factories = {
        "linear": NumpyLinear,
        "landmark": NumpyLandmark,
        "landmark_cv": NumpyLandmarkCV,
    }
    return factories[problem.name](problem.motion, problem.sensor)


def bench_filter(problem: Problem, num: int, sizes: DPFSizes, say) -> dict:
    steps = problem.controls.shape[1]
    args = _jax_args(problem, num, seed=num)
    compiled, compile_s = compile_jit(jax_run_fn(problem), *args)
    np_model = _numpy_model(problem)
    np_particles = initial_particles(problem, num, seed=num)
    rng = np.random.default_rng(num)
    np_out = {}

    def numpy_fn():
        np_out["value"] = np_filter_run(
            np_model, np_particles, problem.controls, problem.observations, problem.world, rng
        )

    jax_s, jax_times, np_s, np_times = paired_times(
        lambda: compiled(*args), numpy_fn, sizes.repetitions, sizes.warmup
    )
    jax_log_z, _ = compiled(*args)
    result = {
        "particles": num,
        "batch": problem.controls.shape[0],
        "steps": steps,
        "jax_ms_per_step": jax_s / steps * 1e3,
        "numpy_ms_per_step": np_s / steps * 1e3,
        "ratio_numpy_over_jax": np_s / jax_s,
        "compile_s": compile_s,
        "jax_times_s": jax_times,
        "numpy_times_s": np_times,
        # Same filter, independent randomness: the mean log-evidences agree closely.
        "jax_mean_log_evidence": float(np.mean(np.asarray(jax_log_z))),
        "numpy_mean_log_evidence": float(np.mean(np_out["value"][0])),
    }
    say(
        f"  filter {problem.name} N={num}: jax {result['jax_ms_per_step']:.3f} ms/step, "
        f"numpy {result['numpy_ms_per_step']:.3f} ms/step, "
        f"ratio {result['ratio_numpy_over_jax']:.2f}x (compile {compile_s:.1f} s)"
    )
    return result


def bench_gradient(problem: Problem, num: int, sizes: DPFSizes, say) -> dict:
    steps = problem.controls.shape[1]
    args = _jax_args(problem, num, seed=100 + num)
    forward, gradient = jax_gradient_fn(problem)
    compiled_forward, forward_compile = compile_jit(forward, *args)
    compiled_gradient, gradient_compile = compile_jit(gradient, *args)
    gradient_s, gradient_times, forward_s, forward_times = paired_times(
        lambda: compiled_gradient(*args),
        lambda: block(compiled_forward(*args)),
        sizes.repetitions,
        sizes.warmup,
    )
    grads = compiled_gradient(*args)
    finite = all(bool(jnp.all(jnp.isfinite(g))) for g in jax.tree_util.tree_leaves(grads))
    # The two halves of reverse mode, timed apart: the forward half runs the filter and
    # stores what the backward half needs (returned as the vjp closure's residuals).
    models, rest = args[0], args[1:]

    def loss(m):
        return jnp.sum(forward(m, *rest)[0])

    vjp_forward = jax.jit(lambda m: jax.vjp(loss, m))
    vjp_backward = jax.jit(lambda pullback: pullback(jnp.ones((), jnp.float32)))
    _, pullback = vjp_forward(models)
    residual_bytes = sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(pullback))
    vjp_forward_s, _ = median_time(lambda: vjp_forward(models), sizes.repetitions, sizes.warmup)
    vjp_backward_s, _ = median_time(lambda: vjp_backward(pullback), sizes.repetitions, sizes.warmup)
    result = {
        "particles": num,
        "batch": problem.controls.shape[0],
        "steps": steps,
        "forward_ms_per_step": forward_s / steps * 1e3,
        "gradient_ms_per_step": gradient_s / steps * 1e3,
        "ratio_gradient_over_forward": gradient_s / forward_s,
        "forward_compile_s": forward_compile,
        "gradient_compile_s": gradient_compile,
        "forward_times_s": forward_times,
        "gradient_times_s": gradient_times,
        "gradient_finite": finite,
        "vjp_forward_half_ms_per_step": vjp_forward_s / steps * 1e3,
        "vjp_backward_half_ms_per_step": vjp_backward_s / steps * 1e3,
        "vjp_residual_mb_per_step": residual_bytes / steps / 1e6,
    }
    say(
        f"  gradient {problem.name} N={num}: forward {result['forward_ms_per_step']:.3f} "
        f"ms/step, gradient {result['gradient_ms_per_step']:.3f} ms/step, "
        f"ratio {result['ratio_gradient_over_forward']:.2f}x; vjp halves "
        f"{result['vjp_forward_half_ms_per_step']:.3f} + "
        f"{result['vjp_backward_half_ms_per_step']:.3f} ms/step, residuals "
        f"{result['vjp_residual_mb_per_step']:.2f} MB/step"
    )
    return result


def bench_ot(problem: Problem, sizes: DPFSizes, say) -> dict:
    num, batch = sizes.ot_particles, problem.controls.shape[0]
    try:
        import jaxloc.filters.optimal_transport  # noqa: F401

        resampler = differentiable.as_resampler("ot")
    except ImportError as error:
        say(f"  ot_resampling: skipped ({error})")
        return {"skipped": f"jaxloc.filters.optimal_transport not available: {error}"}
    particles = jnp.asarray(initial_particles(problem, num, seed=7))
    rng = np.random.default_rng(7)
    log_weights = jnp.asarray(rng.standard_normal((batch, num)).astype(F32) * 2.0)
    log_weights = jax.nn.log_softmax(log_weights, axis=1)
    keys = jax.random.split(jax.random.key(7), batch)

    def resample(keys, particles, log_weights):
        out = jax.vmap(lambda k, p, w: resampler.resample(k, p, w, num))(
            keys, particles, log_weights
        )
        return out.particles, out.log_weights

    try:
        compiled, compile_s = compile_jit(resample, keys, particles, log_weights)
        seconds, times = median_time(
            lambda: compiled(keys, particles, log_weights), sizes.repetitions, sizes.warmup
        )
        finite = bool(jnp.all(jnp.isfinite(compiled(keys, particles, log_weights)[0])))
    except Exception as error:  # a draft module may not work yet: report, do not crash
        say(f"  ot_resampling: failed ({type(error).__name__}: {error})")
        return {"failed": f"{type(error).__name__}: {error}"}
    result = {
        "particles": num,
        "batch": batch,
        "resampler": type(resampler).__name__
        + "".join(
            f" {name}={getattr(resampler, name)}"
            for name in ("epsilon", "num_iterations")
            if hasattr(resampler, name)
        ),
        "ms_per_resampling": seconds * 1e3,
        "compile_s": compile_s,
        "times_s": times,
        "finite": finite,
        # The target is stated at N = 1,000, B = 16; smaller (quick) sizes cannot meet it.
        "met": seconds < TARGETS["ot_resampling"][1] if (num, batch) == (1000, 16) else None,
    }
    say(f"  ot_resampling N={num} B={batch}: {seconds * 1e3:.2f} ms")
    return result


def bench_elementwise(num_elements: int, say) -> dict:
    """Per-element cost of the operations an SE(2) filter step leans on, JAX (jitted,
    inside a ``fori_loop``) vs NumPy, on ``num_elements`` float32 values (diagnostic)."""
    x = jax.random.uniform(jax.random.key(0), (num_elements,), jnp.float32, -3.0, 3.0)
    x_np = np.asarray(x)
    loops = 20
    ops = {
        "sin": (jnp.sin, np.sin),
        "atan2": (lambda v: jnp.arctan2(v, v + 0.5), lambda v: np.arctan2(v, v + F32(0.5))),
        "wrap_angle = atan2(sin, cos)": (
            lambda v: jnp.arctan2(jnp.sin(v), jnp.cos(v)),
            lambda v: np.arctan2(np.sin(v), np.cos(v)),
        ),
        "exp": (jnp.exp, np.exp),
    }
    out = {}
    for name, (jax_op, np_op) in ops.items():
        looped = jax.jit(
            lambda v, op=jax_op: jax.lax.fori_loop(0, loops, lambda i, y: op(y) * 0.5, v)
        )
        jax_s, _ = median_time(lambda f=looped: f(x), 3, 1)
        np_s, _ = median_time(lambda op=np_op: [op(x_np) for _ in range(loops)], 3, 1)
        out[name] = {
            "jax_ns_per_element": jax_s / loops / num_elements * 1e9,
            "numpy_ns_per_element": np_s / loops / num_elements * 1e9,
        }
    normal = jax.jit(lambda k: jax.random.normal(k, (num_elements,), jnp.float32))
    key = jax.random.key(1)
    jax_s, _ = median_time(lambda: normal(key), 5, 1)
    rng = np.random.default_rng(0)
    np_s, _ = median_time(lambda: rng.standard_normal(num_elements, dtype=F32), 5, 1)
    out["normal (threefry / ziggurat)"] = {
        "jax_ns_per_element": jax_s / num_elements * 1e9,
        "numpy_ns_per_element": np_s / num_elements * 1e9,
    }
    # The same numbers, bit for bit, with the Threefry rounds unrolled (jaxloc.random,
    # what the motion models draw with).
    fused = jax.jit(lambda k: jl_random.normal(k, (num_elements,), jnp.float32))
    fused_s, _ = median_time(lambda: fused(key), 5, 1)
    out["normal (jaxloc.random, unrolled threefry)"] = {
        "jax_ns_per_element": fused_s / num_elements * 1e9,
        "numpy_ns_per_element": np_s / num_elements * 1e9,
    }
    for name, r in out.items():
        say(
            f"  elementwise {name}: jax {r['jax_ns_per_element']:.2f} ns, "
            f"numpy {r['numpy_ns_per_element']:.2f} ns per element"
        )
    return out


def run_dpf_benchmarks(
    quick: bool, say: Callable[[str], None] | None = None, gradient_particles: int | None = None
) -> dict:
    """Run the particle-filter benchmarks; returns a JSON-serialisable results dict.

    ``quick``: tiny sizes (:data:`QUICK`, < 60 s); ``gradient_particles`` overrides the
    particles of the gradient benchmark. Progress goes to ``say`` (default: stderr);
    :func:`format_dpf_table` gives the markdown tables.
    """
    if say is None:
        say = stderr_say
    sizes = QUICK if quick else FULL
    if gradient_particles is not None:
        if int(gradient_particles) < 1:
            raise ValueError(f"gradient_particles must be >= 1, got {gradient_particles}")
        sizes = dataclasses.replace(sizes, gradient_particles=int(gradient_particles))
    start = time.perf_counter()
    landmark = landmark_problem(sizes.batch, sizes.steps, sizes.landmarks)
    problems = [
        linear_problem(sizes.batch, sizes.steps),
        landmark,
        landmark_cv_problem(sizes.batch, sizes.steps, sizes.landmarks),
    ]
    filter_results: dict = {}
    gradient_results: dict = {}
    for problem in problems:
        filter_results[problem.name] = {
            f"N={num}": bench_filter(problem, num, sizes, say) for num in sizes.particles
        }
    for problem in problems:
        if problem.name not in sizes.gradient_problems:
            continue
        gradient_results[problem.name] = bench_gradient(
            problem, sizes.gradient_particles, sizes, say
        )
    ot = bench_ot(landmark, sizes, say)
    elementwise = bench_elementwise(sizes.batch * max(sizes.particles), say)

    largest = f"N={max(sizes.particles)}"
    met = {
        "filter": {
            name: bool(r[largest]["ratio_numpy_over_jax"] >= TARGETS["filter"][1])
            for name, r in filter_results.items()
        },
        "gradient": {
            name: bool(r["ratio_gradient_over_forward"] <= TARGETS["gradient"][1])
            for name, r in gradient_results.items()
        },
        "ot_resampling": ot.get("met"),
    }
    results = {
        "mode": "quick" if quick else "full",
        "sizes": dataclasses.asdict(sizes),
        "filter": filter_results,
        "gradient": gradient_results,
        "ot_resampling": ot,
        "elementwise": elementwise,
        "targets": {name: {"description": d, "value": v} for name, (d, v) in TARGETS.items()},
        "met": met,
        "wall_time_s": time.perf_counter() - start,
        "load_average_1_5_15min": list(os.getloadavg()),
        "dtype": "float32",
    }
    return results


def format_dpf_table(results: dict) -> str:
    """Markdown tables of :func:`run_dpf_benchmarks`' results."""
    rows = [
        [
            name,
            str(r["particles"]),
            str(r["batch"]),
            str(r["steps"]),
            f"{r['jax_ms_per_step']:.3f}",
            f"{r['numpy_ms_per_step']:.3f}",
            f"{r['ratio_numpy_over_jax']:.2f}x",
            f"{r['compile_s']:.1f} s",
        ]
        for name, by_size in results["filter"].items()
        for r in by_size.values()
    ]
    header = ["particle filter", "N", "B", "T", "JAX ms/step", "NumPy ms/step", "NumPy / JAX"]
    lines = [
        markdown_table([*header, "compile"], rows, "lrrrrrrr"),
        "",
        f"Target: NumPy / JAX >= {TARGETS['filter'][1]:g}x at the largest N.",
        "",
    ]
    rows = [
        [
            name,
            str(r["particles"]),
            f"{r['forward_ms_per_step']:.3f}",
            f"{r['gradient_ms_per_step']:.3f}",
            f"{r['ratio_gradient_over_forward']:.2f}x",
            f"{r['gradient_compile_s']:.1f} s",
            f"{r['vjp_forward_half_ms_per_step']:.3f}",
            f"{r['vjp_backward_half_ms_per_step']:.3f}",
            f"{r['vjp_residual_mb_per_step']:.2f}",
        ]
        for name, r in results["gradient"].items()
    ]
    header = [
        "gradient (StopGradient)",
        "N",
        "forward ms/step",
        "gradient ms/step",
        "gradient / forward",
        "compile",
        "vjp forward half ms/step",
        "vjp backward half ms/step",
        "residual MB/step",
    ]
    lines += [
        markdown_table(header, rows, "lrrrrrrrr"),
        "",
        f"Target: gradient / forward <= {TARGETS['gradient'][1]:g}x.",
        "",
    ]
    ot = results["ot_resampling"]
    if "ms_per_resampling" in ot:
        met = {True: "met", False: "not met", None: "n/a at this size"}[ot["met"]]
        lines.append(
            f"OT resampling ({ot['resampler']}), N={ot['particles']}, B={ot['batch']}: "
            f"{ot['ms_per_resampling']:.2f} ms (target < 100 ms: {met})."
        )
    else:
        lines.append(f"OT resampling: {ot.get('skipped') or ot.get('failed')}.")
    if "elementwise" in results:
        rows = [
            [name, f"{r['jax_ns_per_element']:.2f}", f"{r['numpy_ns_per_element']:.2f}"]
            for name, r in results["elementwise"].items()
        ]
        lines += [
            "",
            markdown_table(
                ["element-wise op (diagnostic)", "JAX ns/element", "NumPy ns/element"], rows, "lrr"
            ),
        ]
    return "\n".join(lines)


# ============================================================================ area


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def add_options(group) -> None:
    """The ``dpf`` area's command-line option."""
    group.add_argument(
        "--gradient-particles",
        type=_positive_int,
        metavar="N",
        default=None,
        help="particles of the gradient benchmark (default 1,000; 200 with --quick)",
    )


def run(quick: bool, options, say) -> dict:
    """The ``dpf`` area: its entry of the JSON report (``differentiable_filtering``)."""
    gradient_particles = getattr(options, "gradient_particles", None)
    results = run_dpf_benchmarks(quick, say=say, gradient_particles=gradient_particles)
    return {"differentiable_filtering": results}


def tables(entries: dict) -> str:
    """The markdown tables of :func:`run`'s entries."""
    return format_dpf_table(entries["differentiable_filtering"])


register("dpf", "Differentiable particle filtering (`dpf`)", run, tables, add_options)
