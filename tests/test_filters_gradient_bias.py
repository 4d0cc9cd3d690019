"""jaxloc.filters.gradient_bias against independent references:

- ``linear_gaussian_problem``: its models' matrices and noise, and the observations
  drawn again in NumPy;
- ``kalman_evidence_gradient``: a NumPy float64 Kalman filter's log-likelihood,
  differentiated by central finite differences in ``log q``;
- ``gaussian_moments``: NumPy's weighted mean and covariance;
- ``evidence_gradients``: each seed's gradient equal to ``jax.grad`` of one run built by
  hand with the documented keys; determinism, and stop-gradient resampling's mean within
  a few standard errors of the exact gradient;
- ``gradient_bias_summary``: NumPy's mean, standard error and bias;
- bad counts raise one-line errors.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import filters
from jaxloc.filters import StopGradient
from jaxloc.filters.gradient_bias import (
    evidence_gradients,
    gaussian_moments,
    gradient_bias_summary,
    kalman_evidence_gradient,
    linear_gaussian_problem,
)


def _numpy_observations(num_steps, seed):
    rng, x, zs = np.random.default_rng(seed), 0.0, []
    for _ in range(num_steps):
        x = 0.9 * x + 0.5 * rng.normal()
        zs.append(x + 0.7 * rng.normal())
    return np.asarray(zs)


def _numpy_kalman_log_likelihood(z, a=0.9, q=0.5, h=1.0, r=0.7, m=0.0, p=1.0):
    """log p(z_1..z_T) of x_t = a x_{t-1} + q e_t, z_t = h x_t + r v_t, x_0 ~ N(m, p)."""
    total = 0.0
    for z_t in z:
        m, p = a * m, a * a * p + q * q  # predict
        s = h * h * p + r * r  # innovation variance
        total += -0.5 * (np.log(2.0 * np.pi * s) + (z_t - h * m) ** 2 / s)
        gain = p * h / s
        m, p = m + gain * (z_t - h * m), (1.0 - gain * h) * p
    return total


def test_problem_is_the_documented_model_and_draws():
    motion, sensor, observations = linear_gaussian_problem(12, seed=3)
    np.testing.assert_allclose(np.asarray(motion.transition), [[0.9]])
    np.testing.assert_allclose(np.asarray(motion.noise_covariance), [[0.25]], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(sensor.observation_matrix), [[1.0]])
    np.testing.assert_allclose(np.asarray(sensor.noise_covariance), [[0.49]], rtol=1e-6)
    assert observations.shape == (12, 1) and observations.dtype == jnp.float32
    np.testing.assert_allclose(
        np.asarray(observations)[:, 0], _numpy_observations(12, 3), rtol=1e-6
    )


def test_kalman_gradient_matches_numpy_finite_differences():
    problem = linear_gaussian_problem()
    z = np.asarray(problem[2], np.float64)[:, 0]
    eps = 1e-5
    log_q = np.log(0.5)
    numeric = (
        _numpy_kalman_log_likelihood(z, q=np.exp(log_q + eps))
        - _numpy_kalman_log_likelihood(z, q=np.exp(log_q - eps))
    ) / (2.0 * eps)
    assert kalman_evidence_gradient(problem) == pytest.approx(numeric, rel=1e-4)
    assert kalman_evidence_gradient() == kalman_evidence_gradient(problem)


def test_gaussian_moments_match_numpy():
    rng = np.random.default_rng(0)
    particles = rng.normal(size=(50, 2))
    logits = rng.normal(size=50)
    weights = np.exp(logits - np.logaddexp.reduce(logits))
    mean, covariance = gaussian_moments(jnp.asarray(particles), jnp.asarray(np.log(weights)))
    expected_mean = np.average(particles, axis=0, weights=weights)
    centred = particles - expected_mean
    expected_covariance = (weights[:, None] * centred).T @ centred
    np.testing.assert_allclose(np.asarray(mean), expected_mean, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(covariance), expected_covariance, rtol=1e-4, atol=1e-6)


@pytest.mark.slow
def test_each_gradient_is_the_documented_run_differentiated():
    motion, sensor, observations = problem = linear_gaussian_problem(6, seed=1)
    grads, exact = evidence_gradients(StopGradient(), 32, 3, seed=9, problem=problem)

    def log_evidence(log_std, key):  # one run: particles from fold_in(k_s, 1), run with k_s
        model = motion.replace(log_noise_std=log_std)
        pf = filters.particle_filter(
            model, sensor, StopGradient(), ess_threshold=1.0, estimator=gaussian_moments
        )
        particles = jax.random.normal(jax.random.fold_in(key, 1), (32, 1))
        final, _, _ = filters.run(pf, key, pf.init(key, particles), jnp.zeros((6, 1)), observations)
        return final.log_evidence

    keys = jax.random.split(jax.random.key(9), 3)
    expected = [float(jax.grad(log_evidence)(motion.log_noise_std, k)[0]) for k in keys]
    np.testing.assert_allclose(grads, expected, rtol=1e-5, atol=1e-6)
    assert len(set(expected)) == 3  # the seeds differ
    assert exact == kalman_evidence_gradient(problem)


@pytest.mark.slow
def test_stop_gradient_estimate_is_near_the_kalman_gradient():
    grads, exact = evidence_gradients(StopGradient(), 256, 24, seed=5)
    assert grads.shape == (24,) and grads.dtype == np.float64
    again, _ = evidence_gradients(StopGradient(), 256, 24, seed=5)
    np.testing.assert_array_equal(grads, again)  # the seed fixes every run
    assert exact == kalman_evidence_gradient()
    summary = gradient_bias_summary(grads, exact)
    assert summary["bias_standard_errors"] < 4.0, summary
    assert summary["standard_error"] > 0.0


def test_gradient_bias_summary_matches_numpy():
    grads = np.array([1.0, 2.0, 4.0, 5.0])
    summary = gradient_bias_summary(grads, exact=2.5)
    error = np.std(grads, ddof=1) / 2.0
    assert summary == {
        "mean": 3.0,
        "standard_error": pytest.approx(error),
        "bias": 0.5,
        "bias_standard_errors": pytest.approx(0.5 / error),
    }


def test_bad_counts_raise_one_line():
    with pytest.raises(ValueError, match=r"gradients must be \[S\] with S >= 2, got shape \(1,\)"):
        gradient_bias_summary([1.0], exact=0.0)
    with pytest.raises(ValueError, match=r"num_seeds must be an int >= 1 .*got 0"):
        evidence_gradients(StopGradient(), 16, 0)
    with pytest.raises(ValueError, match=r"num_particles must be an int >= 1 .*got 0"):
        evidence_gradients(StopGradient(), 0, 2)
    with pytest.raises(ValueError, match=r"num_steps must be an int >= 1 .*got 0"):
        linear_gaussian_problem(0)
