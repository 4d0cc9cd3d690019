"""The bias of a resampler's gradient of the log-evidence, on a linear-Gaussian model.

The 1-D state-space model of :func:`linear_gaussian_problem`,

    x_t = a x_{t-1} + q e_t,    z_t = h x_t + r v_t,    e_t, v_t ~ N(0, 1),

with ``a = 0.9``, ``q = 0.5``, ``h = 1``, ``r = 0.7`` and ``x_0 = 0``, has an exact
log-evidence ``log Z = log p(z_1..z_T)`` from the Kalman filter
(:func:`~jaxloc.filters.kalman_filter_from_models`, prior ``N(0, 1)``), hence an exact
gradient ``d log Z / d log q`` (:func:`kalman_evidence_gradient`). A particle filter
estimates ``log Z_hat``; differentiating it through the resampler gives
``d log Z_hat / d log q`` (:func:`evidence_gradients`), and its mean over seeds minus the
exact value is that resampler's gradient bias (:func:`gradient_bias_summary`). The
stop-gradient resampler's gradient of ``Z_hat`` is unbiased (Scibior and Wood,
"Differentiable particle filtering without modifying the forward pass", 2021), that of
``log Z_hat`` has an ``O(1/N)`` bias; plain resampling drops the resampling term.

Example:
    >>> from jaxloc.filters import StopGradient
    >>> grads, exact = evidence_gradients(StopGradient(), 64, 4, seed=0)
    >>> grads.shape, round(exact, 3)                    # one gradient per seed, Kalman
    ((4,), 1.13)
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from jaxloc._validation import static_int
from jaxloc.batching import Constant
from jaxloc.filters.kalman import kalman_filter_from_models
from jaxloc.filters.particle_filter import particle_filter, run

__all__ = [
    "evidence_gradients",
    "gaussian_moments",
    "gradient_bias_summary",
    "kalman_evidence_gradient",
    "linear_gaussian_problem",
]


def linear_gaussian_problem(num_steps: int = 10, seed: int = 0) -> tuple[Any, Any, Array]:
    """The model of the module docstring and ``num_steps`` observations drawn from it
    (NumPy ``default_rng(seed)``: per step one normal for ``e_t``, then one for ``v_t``).

    Returns:
        ``(motion, sensor, observations [T, 1])``: a
        :class:`~jaxloc.motion.linear.LinearGaussianMotionModel`, a
        :class:`~jaxloc.sensors.linear.LinearGaussianSensor` and float32 observations.

    Raises:
        ValueError: ``num_steps`` below 1.
    """
    num_steps = static_int("num_steps", num_steps)
    from jaxloc.motion.linear import LinearGaussianMotionModel
    from jaxloc.sensors.linear import LinearGaussianSensor

    motion = LinearGaussianMotionModel.create(jnp.array([[0.9]]), noise_std=0.5)
    sensor = LinearGaussianSensor.create(jnp.array([[1.0]]), noise_std=0.7)
    rng = np.random.default_rng(seed)
    x, zs = 0.0, []
    for _ in range(num_steps):
        x = 0.9 * x + 0.5 * rng.normal()
        zs.append([x + 0.7 * rng.normal()])
    return motion, sensor, jnp.asarray(zs, jnp.float32)


def gaussian_moments(
    particles: Float[Array, "N D"], log_weights: Float[Array, "N"]
) -> tuple[Float[Array, "D"], Float[Array, "D D"]]:
    """The weighted mean ``sum_i w_i x_i`` and covariance ``sum_i w_i (x_i - m)(x_i - m)^T``
    of unbounded states (no angle), ``w_i = exp(log_weights_i)`` normalised: a
    :func:`~jaxloc.filters.particle_filter` ``estimator`` for linear models."""
    w = jnp.exp(log_weights)
    mean = w @ particles
    centred = particles - mean[None, :]
    return mean, (centred * w[:, None]).T @ centred


@functools.partial(jax.jit, static_argnames=("resampler", "num_particles"))
def _gradients(log_std, keys, problem, *, resampler, num_particles):
    """Per key, d log Z_hat / d log_std of the filter with ``resampler`` (vmapped)."""
    motion, sensor, observations = problem
    controls = jnp.zeros((observations.shape[0], 1))

    def log_evidence(log_std, key):
        model = motion.replace(log_noise_std=log_std)
        pf = particle_filter(
            model, sensor, resampler, ess_threshold=1.0, estimator=gaussian_moments
        )
        particles = jax.random.normal(jax.random.fold_in(key, 1), (num_particles, 1))
        final, _, _ = run(pf, key, pf.init(key, particles), controls, observations)
        return final.log_evidence

    return jax.vmap(jax.grad(log_evidence), in_axes=(None, 0))(log_std, keys)


def kalman_evidence_gradient(problem: tuple | None = None) -> float:
    """The exact ``d log Z / d log q`` of ``problem = (motion, sensor, observations)``
    (default :func:`linear_gaussian_problem`) by the Kalman filter from ``N(0, 1)``."""
    motion, sensor, observations = problem or linear_gaussian_problem()
    exact = jax.grad(
        lambda s: kalman_filter_from_models(
            motion.replace(log_noise_std=s), sensor, jnp.zeros(1), jnp.eye(1), observations
        )[2]
    )(motion.log_noise_std)
    return float(exact[0])


def evidence_gradients(
    resampler: Any, num_particles: int, num_seeds: int, seed: int = 42, problem=None
) -> tuple[np.ndarray, float]:
    """``d log Z_hat / d log q`` of ``num_seeds`` particle-filter runs, and the exact value.

    Run ``s`` uses key ``k_s = split(key(seed), num_seeds)[s]``: ``num_particles``
    initial particles ``~ N(0, 1)`` drawn with ``fold_in(k_s, 1)``, then
    :func:`~jaxloc.filters.run` with ``k_s`` and resampling at every step
    (``ess_threshold=1``). The problem (default :func:`linear_gaussian_problem`) is a
    compile-time constant of one program per resampler and particle count.

    Args:
        resampler: a resampler of :mod:`jaxloc.filters.differentiable` (or any the filter
            accepts), hashable.
        num_particles, num_seeds: ``N`` and the number of runs.
        seed: the key of the runs.
        problem: ``(motion, sensor, observations [T, 1])``.

    Returns:
        ``(gradients [num_seeds] float64, exact)``, exact from
        :func:`kalman_evidence_gradient`.

    Raises:
        ValueError: ``num_particles`` or ``num_seeds`` below 1.
    """
    num_particles = static_int("num_particles", num_particles)
    num_seeds = static_int("num_seeds", num_seeds)
    motion, sensor, observations = problem or linear_gaussian_problem()
    keys = jax.random.split(jax.random.key(seed), num_seeds)
    grads = _gradients(
        motion.log_noise_std,
        keys,
        Constant((motion, sensor, observations)),
        resampler=resampler,
        num_particles=num_particles,
    )
    exact = kalman_evidence_gradient((motion, sensor, observations))
    return np.asarray(grads)[:, 0].astype(np.float64), exact


def gradient_bias_summary(gradients, exact: float) -> dict[str, float]:
    """``mean`` and ``standard_error`` (sample standard deviation over ``sqrt(S)``) of
    ``gradients [S]`` (``S >= 2``), ``bias = mean - exact`` and ``bias_standard_errors =
    |bias| / standard_error``, as Python floats.

    Raises:
        ValueError: ``gradients`` not one-dimensional with at least two values.
    """
    gradients = np.asarray(gradients, np.float64)
    if gradients.ndim != 1 or gradients.size < 2:
        raise ValueError(f"gradients must be [S] with S >= 2, got shape {gradients.shape}")
    error = gradients.std(ddof=1) / np.sqrt(len(gradients))
    bias = float(gradients.mean() - exact)
    return {
        "mean": float(gradients.mean()),
        "standard_error": float(error),
        "bias": bias,
        "bias_standard_errors": float(abs(bias) / error),
    }
