"""Tests for jaxloc.filters.differentiable (one protocol for classical and relaxed resampling).

What is checked against what:
- stop-gradient: forward pass bit-identical to plain resampling (one step and a
  whole filter run), and its gradient of ``sum_j w~_j f(x_j)`` unbiased for the
  analytic ``grad sum_i w_i f_i`` over many keys (within 3 standard errors);
- soft resampling: weights equal the importance ratios ``w_a / q_a``; ``alpha = 1``
  is plain; gradients against central finite differences at a fixed key;
- Gumbel-softmax: finite differences at a fixed key; at a tiny temperature the
  ancestors are Gumbel-max draws whose frequencies match the weights;
- angles: the circular mixing of headings across +-pi;
- every scheme inside ``particle_filter`` under jit, vmap and grad;
- the filter's ``d log Z / d log q`` on a linear-Gaussian model, averaged over seeds,
  against the exact Kalman gradient: stop-gradient and soft within 3 standard errors,
  plain below it and Gumbel-softmax above it by more than 3;
- names, options and bad values through ``as_resampler``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.gradient_bias import evidence_gradients
from jaxloc.filters import differentiable, particle_filter, run

N = 16


def _weights(seed=0, n=N, dtype=jnp.float32):
    rng = np.random.default_rng(seed)
    logits = rng.normal(size=n) * 1.5
    return jnp.asarray(logits - np.logaddexp.reduce(logits), dtype)


def _particles(seed=1, n=N, dtype=jnp.float32):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    x[:, 2] = rng.uniform(-np.pi, np.pi, size=n)
    return jnp.asarray(x, dtype)


# ------------------------------------------------------------------ stop-gradient


@pytest.mark.parametrize("scheme", ["systematic", "multinomial", "stratified", "residual"])
def test_stop_gradient_forward_is_plain(scheme):
    key, particles, log_weights = jax.random.key(3), _particles(), _weights()
    plain = jax.jit(lambda k: differentiable.Plain(scheme).resample(k, particles, log_weights, N))
    stop = jax.jit(
        lambda k: differentiable.StopGradient(scheme).resample(k, particles, log_weights, N)
    )
    a, b = plain(key), stop(key)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.slow
def test_stop_gradient_gradient_is_unbiased():
    """E[grad sum_j w~_j f(x_{a_j})] = grad sum_i w_i f_i (score-function identity)."""
    f = jnp.asarray(np.random.default_rng(5).normal(size=N), jnp.float32)
    theta = jnp.asarray(np.random.default_rng(6).normal(size=N), jnp.float32)
    resampler = differentiable.StopGradient("multinomial")

    def estimate(th, key):
        log_weights = jax.nn.log_softmax(th)
        out = resampler.resample(key, jnp.zeros((N, 1)), log_weights, N)
        return jnp.sum(jnp.exp(out.log_weights) * f[out.ancestors])

    keys = jax.random.split(jax.random.key(0), 4000)
    grads = np.asarray(jax.jit(jax.vmap(jax.grad(estimate), in_axes=(None, 0)))(theta, keys))
    exact = np.asarray(jax.grad(lambda th: jnp.sum(jax.nn.softmax(th) * f))(theta))
    error = grads.mean(axis=0) - exact
    standard_error = grads.std(axis=0, ddof=1) / np.sqrt(len(keys))
    assert np.all(np.abs(error) < 3.5 * standard_error + 1e-6), (error, standard_error)
    # Plain resampling loses the score term: its gradient w.r.t. the weights is zero.
    plain = differentiable.Plain("multinomial")

    def plain_estimate(th, key):
        out = plain.resample(key, jnp.zeros((N, 1)), jax.nn.log_softmax(th), N)
        return jnp.sum(jnp.exp(out.log_weights) * f[out.ancestors])

    assert np.all(np.asarray(jax.grad(plain_estimate)(theta, keys[0])) == 0.0)


# ------------------------------------------------------------------ soft, Gumbel


def test_soft_weights_are_importance_ratios():
    alpha = 0.3
    key, particles, log_weights = jax.random.key(1), _particles(), _weights()
    out = differentiable.Soft(alpha).resample(key, particles, log_weights, N)
    w = np.exp(np.asarray(log_weights, np.float64))
    q = alpha * w + (1 - alpha) / N
    a = np.asarray(out.ancestors)
    ratio = w[a] / q[a]
    np.testing.assert_allclose(np.exp(np.asarray(out.log_weights)), ratio / ratio.sum(), rtol=1e-5)
    np.testing.assert_array_equal(np.asarray(out.particles), np.asarray(particles)[a])
    # The ancestors are the systematic draw from q.
    from jaxloc.filters import resampling

    expected = resampling.systematic(key, jnp.log(jnp.asarray(q, jnp.float32)), N)
    np.testing.assert_array_equal(a, np.asarray(expected))
    plain = differentiable.Soft(1.0).resample(key, particles, log_weights, N)
    np.testing.assert_allclose(np.asarray(plain.log_weights), -np.log(N), atol=1e-6)


def _finite_difference_check(resampler, seed):
    """grad of a smooth function of the output against central differences, float64."""
    with jax.enable_x64(True):
        key = jax.random.key(seed)
        theta0 = jnp.asarray(np.random.default_rng(seed).normal(size=N), jnp.float64)
        x0 = jnp.asarray(np.random.default_rng(seed + 1).normal(size=(N, 3)), jnp.float64)
        probe = jnp.asarray(np.random.default_rng(seed + 2).normal(size=(N, 3)), jnp.float64)

        def objective(theta, x):
            out = resampler.resample(key, x, jax.nn.log_softmax(theta), N)
            values = jnp.sum(jnp.sin(out.particles) * probe, axis=1)
            return jnp.sum(jnp.exp(out.log_weights) * values)

        g_theta, g_x = jax.grad(objective, argnums=(0, 1))(theta0, x0)
        eps = 1e-6
        rng = np.random.default_rng(seed + 3)
        for _ in range(3):
            d_theta = jnp.asarray(rng.normal(size=N))
            d_x = jnp.asarray(rng.normal(size=(N, 3)))
            numeric = (
                objective(theta0 + eps * d_theta, x0 + eps * d_x)
                - objective(theta0 - eps * d_theta, x0 - eps * d_x)
            ) / (2 * eps)
            analytic = jnp.sum(g_theta * d_theta) + jnp.sum(g_x * d_x)
            np.testing.assert_allclose(float(analytic), float(numeric), rtol=1e-5, atol=1e-8)
        return np.asarray(g_theta)


@pytest.mark.slow
def test_soft_gradient_matches_finite_differences():
    g_theta = _finite_difference_check(differentiable.Soft(0.5), seed=10)
    assert np.any(g_theta != 0.0)  # the weights carry gradient


@pytest.mark.slow
def test_stop_gradient_matches_finite_differences_in_the_particles():
    # The forward value does not depend on theta locally (ancestors are fixed), so
    # finite differences see only the particle path; the score term shows only in
    # expectation (test above).
    with jax.enable_x64(True):
        key = jax.random.key(2)
        x0 = jnp.asarray(np.random.default_rng(0).normal(size=(N, 3)))
        lw = jax.nn.log_softmax(jnp.asarray(np.random.default_rng(1).normal(size=N)))
        resampler = differentiable.StopGradient()
        objective = lambda x: jnp.sum(jnp.cos(resampler.resample(key, x, lw, N).particles))
        direction = jnp.asarray(np.random.default_rng(2).normal(size=(N, 3)))
        eps = 1e-6
        numeric = (objective(x0 + eps * direction) - objective(x0 - eps * direction)) / (2 * eps)
        analytic = jnp.sum(jax.grad(objective)(x0) * direction)
        np.testing.assert_allclose(float(analytic), float(numeric), rtol=1e-6)


@pytest.mark.slow
def test_gumbel_gradient_matches_finite_differences():
    _finite_difference_check(differentiable.GumbelSoftmax(0.5, angle_dims=()), seed=20)


def test_gumbel_low_temperature_draws_follow_the_weights():
    log_weights = _weights(seed=4, n=6)
    resampler = differentiable.GumbelSoftmax(1e-3, angle_dims=())
    particles = jnp.arange(6, dtype=jnp.float32)[:, None]
    out = jax.jit(lambda k: resampler.resample(k, particles, log_weights, 20000))(jax.random.key(0))
    counts = np.bincount(np.asarray(out.ancestors), minlength=6)
    w = np.exp(np.asarray(log_weights, np.float64))
    expected = 20000 * w
    assert np.all(np.abs(counts - expected) < 4 * np.sqrt(expected * (1 - w)) + 1)
    # At this temperature the relaxed particle is the chosen one, except at near-ties
    # of the perturbed logits (a few per thousand here).
    close = np.abs(np.asarray(out.particles[:, 0]) - np.asarray(out.ancestors)) < 1e-3
    assert close.mean() > 0.99


def test_convex_combination_mixes_headings_on_the_circle():
    x = jnp.array([[0.0, 0.0, 3.0], [2.0, 4.0, -3.0]])
    mixed = differentiable.convex_combination(jnp.array([[0.5, 0.5]]), x, angle_dims=(2,))
    np.testing.assert_allclose(np.asarray(mixed[0, :2]), [1.0, 2.0], rtol=1e-6)
    assert abs(abs(float(mixed[0, 2])) - np.pi) < 1e-5
    # A zero resultant (opposite headings) gives a finite value and gradient.
    opposite = jnp.array([[0.0, 0.0, 0.0], [0.0, 0.0, np.pi]])
    grad = jax.grad(lambda m: differentiable.convex_combination(m, opposite, (2,))[0, 2])(
        jnp.array([[0.5, 0.5]])
    )
    assert np.all(np.isfinite(np.asarray(grad)))


# ------------------------------------------------------------------ inside the filter


class _Drift:
    """x' = x + u + s eps, reparameterised; s = exp(log_s)."""

    def __init__(self, log_s):
        self.log_s = log_s

    def sample(self, key, particles, control):
        noise = jax.random.normal(key, particles.shape, particles.dtype)
        return particles + control[None, :] + jnp.exp(self.log_s) * noise


class _Gaussian:
    def log_likelihood(self, observation, particles, world):
        return -0.5 * jnp.sum((particles[:, :2] - observation[None, :]) ** 2, axis=1)


RESAMPLERS = {
    "systematic": "systematic",
    "stop_gradient": differentiable.StopGradient(),
    "soft": differentiable.Soft(0.5),
    "gumbel": differentiable.GumbelSoftmax(0.3),
}


@pytest.fixture(scope="module")
def sequence():
    t = 6
    rng = np.random.default_rng(0)
    controls = jnp.asarray(np.tile([[0.2, 0.1, 0.05]], (t, 1)), jnp.float32)
    observations = jnp.asarray(np.cumsum(np.tile([[0.2, 0.1]], (t, 1)), 0), jnp.float32)
    particles = jnp.asarray(rng.normal(size=(32, 3)) * 0.3, jnp.float32)
    return controls, observations, particles


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_filter_with_each_resampler_under_jit_vmap_and_grad(name, sequence):
    controls, observations, particles = sequence

    def evidence(log_s, key):
        pf = particle_filter(_Drift(log_s), _Gaussian(), RESAMPLERS[name], ess_threshold=1.0)
        final, infos, _ = run(pf, key, pf.init(key, particles), controls, observations)
        return final.log_evidence, infos

    # One compile covers jit, vmap (over three seeds) and grad.
    batched = jax.jit(jax.vmap(jax.value_and_grad(evidence, has_aux=True), in_axes=(None, 0)))
    (value, infos), grad = batched(jnp.float32(-1.0), jax.random.split(jax.random.key(0), 3))
    assert value.shape == (3,) and infos.ess.shape == (3, len(controls))
    assert np.all(np.isfinite(np.asarray(value))) and np.all(np.isfinite(np.asarray(grad)))
    assert bool(np.all(np.asarray(infos.resampled)))


@pytest.mark.slow
def test_stop_gradient_filter_run_is_bitwise_plain(sequence):
    controls, observations, particles = sequence
    results = []
    for resampler in ("systematic", differentiable.StopGradient("systematic")):
        pf = particle_filter(_Drift(-1.0), _Gaussian(), resampler, ess_threshold=0.7)
        final, infos, _ = jax.jit(
            lambda k, pf=pf: run(pf, k, pf.init(k, particles), controls, observations)
        )(jax.random.key(4))
        results.append((final, infos))
    for x, y in zip(
        jax.tree_util.tree_leaves(results[0]), jax.tree_util.tree_leaves(results[1]), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert 0 < int(np.sum(np.asarray(results[0][1].resampled))) < len(controls)  # adaptive


# ------------------------------------------------------------------ construction


def test_as_resampler_names_and_errors():
    assert isinstance(differentiable.as_resampler("systematic"), differentiable.Plain)
    assert isinstance(differentiable.as_resampler("stop_gradient"), differentiable.StopGradient)
    soft = differentiable.as_resampler("soft", alpha=0.2)
    assert isinstance(soft, differentiable.Soft) and soft.alpha == 0.2
    gumbel = differentiable.GumbelSoftmax(0.5)
    assert differentiable.as_resampler(gumbel) is gumbel
    with pytest.raises(ValueError, match="unknown resampler 'nope'.*stop_gradient"):
        differentiable.as_resampler("nope")
    with pytest.raises(ValueError, match="alpha"):
        differentiable.Soft(1.5)
    with pytest.raises(ValueError, match="temperature"):
        differentiable.GumbelSoftmax(0.0)
    with pytest.raises(ValueError, match="'soft'"):
        differentiable.as_resampler("soft", beta=1.0)
    with pytest.raises(ValueError, match="takes no options"):
        differentiable.as_resampler("systematic", alpha=1.0)


# ------------------------------------------------------------------ against the Kalman filter


@pytest.mark.slow
def test_stop_gradient_matches_the_kalman_gradient_in_mean():
    grads, exact = evidence_gradients(differentiable.StopGradient(), 256, 400)
    standard_error = grads.std(ddof=1) / np.sqrt(len(grads))
    assert abs(grads.mean() - exact) < 3 * standard_error, (grads.mean(), exact, standard_error)
    # The plain resampler drops the score term: biased, and visibly so here.
    plain, _ = evidence_gradients(differentiable.Plain(), 256, 400)
    plain_se = plain.std(ddof=1) / np.sqrt(len(plain))
    assert abs(plain.mean() - exact) > 3 * plain_se, (plain.mean(), exact, plain_se)


@pytest.mark.slow
@pytest.mark.parametrize(
    "resampler, bias",
    [
        # The importance ratios w_a / q_a carry the gradient: no bias that 100 seeds show.
        (differentiable.Soft(0.5), "within"),
        # Mixing particles (temperature 0.5) biases the gradient, upwards in this model.
        (differentiable.GumbelSoftmax(0.5, angle_dims=()), "above"),
    ],
    ids=["soft", "gumbel"],
)
def test_relaxed_resampler_gradient_against_the_kalman_gradient(resampler, bias):
    grads, exact = evidence_gradients(resampler, 128, 100)
    assert np.all(np.isfinite(grads))
    standard_error = grads.std(ddof=1) / np.sqrt(len(grads))
    error = grads.mean() - exact
    report = f"{resampler!r}: {grads.mean():.3f} +- {standard_error:.3f}, Kalman {exact:.3f}"
    if bias == "within":
        assert abs(error) < 3 * standard_error, report
    else:
        assert error > 3 * standard_error, report
