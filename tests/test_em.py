"""EM baseline for the beam model's intrinsic parameters (Prob. Rob. table 6.2)."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import ndtr

from jaxloc.calibration.em import EMResult, beam_nll, em_beam_intrinsics
from jaxloc.sensors import BeamModel

Z_MAX = 30.0
TRUE = dict(z_hit=0.7, z_short=0.12, z_max=0.05, z_rand=0.13, sigma_hit=0.15)
WRONG = dict(z_hit=0.4, z_short=0.2, z_max=0.2, z_rand=0.2, sigma_hit=0.5)


EM = jax.jit(em_beam_intrinsics, static_argnames="num_iterations")
NLL = jax.jit(beam_nll)


@functools.partial(jax.jit, static_argnames="num_beams")
def _sample(model, key, num_beams):
    k_star, k_z = jax.random.split(key)
    z_star = jax.random.uniform(k_star, (num_beams,), minval=1.0, maxval=20.0)
    return model.sample_ranges(k_z, z_star), z_star


def _simulate(key, num_beams, lambda_short=2.0, **weights):
    """``K`` beams with ``z* ~ U[1, 20]`` m from a known model (``inf`` = max reading)."""
    params = {**TRUE, **weights}
    model = BeamModel.create(**params, lambda_short=lambda_short, max_range=Z_MAX)
    return (model, *_sample(model, key, num_beams))


def _initial(lambda_short):
    return BeamModel.create(**WRONG, lambda_short=3.0 * lambda_short, max_range=Z_MAX)


@pytest.fixture(scope="module")
def data():
    return _simulate(jax.random.key(0), 20_000)


@pytest.mark.slow
def test_em_recovers_parameters(data):
    true, z, z_star = data
    result = EM(_initial(2.0), z, z_star, num_iterations=200, tol=1e-6)
    assert isinstance(result, EMResult)
    fitted = result.model
    # What we saw (K = 20,000, seed 0): weights within 2e-3 of the truth, sigma_hit
    # 0.1498 (true 0.15), lambda_short 2.10 (true 2.0; the exact MLE found by gradient
    # descent is 2.07, so ~1.7 % is the truncation bias of the closed form and the rest
    # sampling noise); converged in 9 iterations. With lambda_short = 0.5 (small
    # lambda z*) the closed form's bias grows to ~33 %, hence lambda = 2 here.
    np.testing.assert_allclose(np.asarray(fitted.weights), np.asarray(true.weights), atol=0.02)
    assert abs(float(fitted.sigma_hit) / 0.15 - 1.0) < 0.1
    assert abs(float(fitted.lambda_short) / 2.0 - 1.0) < 0.1
    assert 1 <= int(result.iterations) < 200
    # Static fields are kept.
    assert fitted.max_range == Z_MAX and fitted.max_width == true.max_width
    # The history's last entry is beam_nll of the returned model; NaN past the stop.
    history = np.asarray(result.nll_history)
    n = int(result.iterations)
    np.testing.assert_allclose(history[n - 1], float(NLL(fitted, z, z_star)), rtol=1e-6)
    assert np.all(np.isnan(history[n:]))
    assert history[n - 1] <= float(NLL(true, z, z_star)) + 1e-3


@pytest.mark.parametrize("lambda_short", [0.5, 2.0])
def test_nll_history_non_increasing(lambda_short):
    # The closed-form M-step ignores the truncation normalisers, so EM's monotonicity
    # is not guaranteed here; empirically (float32, up to 300 iterations, also with the
    # strongly truncated lambda = 0.5) the largest increase was ~1e-7, float32 noise.
    _, z, z_star = _simulate(jax.random.key(1), 20_000, lambda_short=lambda_short)
    init = _initial(lambda_short)
    result = EM(init, z, z_star, num_iterations=300, tol=0.0)
    history = np.asarray(result.nll_history)
    assert int(result.iterations) == 300 and np.all(np.isfinite(history))
    full = np.concatenate([[float(NLL(init, z, z_star))], history])
    assert np.all(np.diff(full) <= 1e-5)
    assert full[-1] < full[0] - 0.1


def test_closed_form_is_not_the_exact_mle():
    # EM's fixed point is a stationary point of the exact likelihood in the mixture
    # weights (their M-step is exact) and, with z* far inside [0, z_max], nearly so in
    # sigma_hit, but not in lambda_short: with strong truncation (lambda z* ~ 1) the
    # closed form ignores the 1 - exp(-lambda z*) normaliser. Seen (seed 2): d/dlog-
    # weights ~1e-8, d/dlog-sigma ~2e-7, d/dlog-lambda ~1e-2; a step on lambda alone
    # lowers the NLL by ~2e-4 nats/beam (on seed 0, Adam on all fields got ~1.3e-3 lower).
    _, z, z_star = _simulate(jax.random.key(2), 20_000, lambda_short=0.5)
    fitted = EM(_initial(0.5), z, z_star, num_iterations=300, tol=0.0).model
    value, grad = jax.jit(jax.value_and_grad(beam_nll))(fitted, z, z_star)
    assert np.max(np.abs(np.asarray(grad.mixture_logits))) < 1e-5
    assert abs(float(grad.log_sigma_hit)) < 1e-5
    assert abs(float(grad.log_lambda_short)) > 1e-3
    stepped = fitted.replace(log_lambda_short=fitted.log_lambda_short - 2.0 * grad.log_lambda_short)
    assert float(NLL(stepped, z, z_star)) < float(value) - 1e-4


def _numpy_em_step(w, sigma, lam, z, z_star, mask, z_max, width):
    """float64 reference of one E and M step, straight from the textbook formulas."""
    z = np.clip(np.where(np.isfinite(z), z, z_max), 0.0, z_max)
    z_star = np.clip(z_star, 1e-3, z_max)
    eta = ndtr((z_max - z_star) / sigma) - ndtr(-z_star / sigma)
    hit = np.exp(-0.5 * ((z - z_star) / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi)) / eta
    short = np.where(z <= z_star, lam * np.exp(-lam * z) / (1 - np.exp(-lam * z_star)), 0.0)
    spike = 2 * np.exp(-0.5 * ((z - z_max) / width) ** 2) / (width * math.sqrt(2 * math.pi))
    rand = np.full_like(z, 1.0 / z_max)
    joint = np.stack([hit, short, spike, rand], axis=-1) * w[None, :]
    density = joint.sum(axis=-1)
    e = joint / density[:, None] * mask[:, None]
    new_w = e.sum(axis=0) / mask.sum()
    new_sigma = math.sqrt((e[:, 0] * (z - z_star) ** 2).sum() / e[:, 0].sum())
    new_lam = e[:, 1].sum() / (e[:, 1] * z).sum()
    return new_w, new_sigma, new_lam, -np.log(density)[mask].mean()


@pytest.mark.slow
def test_one_iteration_matches_numpy_reference():
    model = BeamModel.create(
        z_hit=0.6, z_short=0.2, z_max=0.1, z_rand=0.1, sigma_hit=0.3, lambda_short=0.7,
        max_range=10.0, max_width=0.1,
    )  # fmt: skip
    rng = np.random.default_rng(3)
    z_star = rng.uniform(0.5, 9.5, 40)
    z = np.concatenate([z_star[:20] + rng.normal(0, 0.3, 20), rng.uniform(0, 10, 17)])
    z = np.concatenate([z, [np.inf, 10.0, 9.98]])
    mask = np.ones(40, bool)
    mask[[3, 25]] = False
    z[3] = np.nan  # a masked-out NaN must not leak
    result = em_beam_intrinsics(
        model, jnp.asarray(z, jnp.float32), jnp.asarray(z_star, jnp.float32), jnp.asarray(mask),
        num_iterations=1,
    )  # fmt: skip
    z32 = np.asarray(jnp.asarray(z, jnp.float32), np.float64)
    s32 = np.asarray(jnp.asarray(z_star, jnp.float32), np.float64)
    w_ref, sigma_ref, lam_ref, _ = _numpy_em_step(
        np.array([0.6, 0.2, 0.1, 0.1]), 0.3, 0.7, z32, s32, mask, 10.0, 0.1
    )
    fitted = result.model
    np.testing.assert_allclose(np.asarray(fitted.weights), w_ref, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(float(fitted.sigma_hit), sigma_ref, rtol=1e-4)
    np.testing.assert_allclose(float(fitted.lambda_short), lam_ref, rtol=1e-4)
    # history[0] is the exact mixture NLL of the updated parameters.
    *_, nll_ref = _numpy_em_step(w_ref, sigma_ref, lam_ref, z32, s32, mask, 10.0, 0.1)
    np.testing.assert_allclose(float(result.nll_history[0]), nll_ref, rtol=1e-5)
    assert int(result.iterations) == 1


@pytest.mark.slow
def test_beam_nll_matches_model_density_and_mask(data):
    true, z, z_star = data
    expected = -float(jnp.mean(true.beam_log_density(z, z_star)))
    np.testing.assert_allclose(float(beam_nll(true, z, z_star)), expected, rtol=1e-6)
    # Extra NaN / below-min_range beams: dropped by an explicit mask and by the default.
    z_bad = jnp.concatenate([z, jnp.asarray([jnp.nan, 1.0, -1.0])])
    s_bad = jnp.concatenate([z_star, jnp.asarray([2.0, jnp.nan, 3.0])])
    mask = jnp.arange(z_bad.shape[0]) < z.shape[0]
    np.testing.assert_allclose(float(NLL(true, z_bad, s_bad, mask)), expected, rtol=1e-6)
    np.testing.assert_allclose(float(NLL(true, z_bad, s_bad)), expected, rtol=1e-6)
    g = jax.jit(jax.grad(beam_nll))(true, z_bad, s_bad, mask)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(g))


@pytest.mark.slow
def test_beam_nll_gradient_matches_finite_differences():
    with jax.enable_x64(True):
        base, z, z_star = _simulate(jax.random.key(4), 500, lambda_short=0.8)
        z = jnp.asarray(z, jnp.float64)
        z_star = jnp.asarray(z_star, jnp.float64)
        model = base.replace(
            mixture_logits=jnp.asarray([0.3, -1.0, -2.0, -1.5], jnp.float64),
            log_sigma_hit=jnp.asarray(math.log(0.2), jnp.float64),
            log_lambda_short=jnp.asarray(math.log(1.1), jnp.float64),
        )
        grad = jax.jit(jax.grad(beam_nll))(model, z, z_star)
        nll64 = jax.jit(beam_nll)
        f = lambda m: float(nll64(m, z, z_star))
        h = 1e-6
        for name in ("mixture_logits", "log_sigma_hit", "log_lambda_short"):
            value = np.asarray(getattr(model, name))
            numeric = np.zeros(value.shape)
            for idx in np.ndindex(value.shape):
                step = np.zeros(value.shape)
                step[idx] = h
                plus = model.replace(**{name: jnp.asarray(value + step)})
                minus = model.replace(**{name: jnp.asarray(value - step)})
                numeric[idx] = (f(plus) - f(minus)) / (2 * h)
            np.testing.assert_allclose(
                np.asarray(getattr(grad, name)), numeric, rtol=1e-6, atol=1e-9, err_msg=name
            )


@pytest.mark.slow
def test_jit_and_vmap_over_datasets():
    keys = jax.random.split(jax.random.key(5), 3)
    sets = [
        _simulate(keys[0], 4000, lambda_short=1.5),
        _simulate(keys[1], 4000, lambda_short=2.5, z_hit=0.6, z_short=0.22),
        _simulate(keys[2], 4000, lambda_short=2.0, z_max=0.1, z_rand=0.08),
    ]
    z = jnp.stack([s[1] for s in sets])  # [3, K]
    z_star = jnp.stack([s[2] for s in sets])
    init = _initial(2.0)
    run = lambda r, s: em_beam_intrinsics(init, r, s, num_iterations=50, tol=1e-6)
    batched = jax.jit(jax.vmap(run))(z, z_star)
    assert batched.nll_history.shape == (3, 50)
    for b, (true, _, _) in enumerate(sets):
        single = EM(init, z[b], z_star[b], num_iterations=50, tol=1e-6)
        other = jax.tree_util.tree_map(lambda x, b=b: x[b], batched)
        assert int(other.iterations) == int(single.iterations)
        for get in (lambda r: r.model.weights, lambda r: r.model.lambda_short,
                    lambda r: r.model.sigma_hit, lambda r: r.nll_history):  # fmt: skip
            np.testing.assert_allclose(np.asarray(get(other)), np.asarray(get(single)), rtol=1e-5)
        np.testing.assert_allclose(
            np.asarray(single.model.weights), np.asarray(true.weights), atol=0.03
        )


@pytest.mark.slow
def test_zero_weight_component_stays_finite(data):
    _, z, z_star = data
    # A start with z_max = 0 (logit -30) and data with no max readings: no -inf logits.
    finite = jnp.isfinite(z)
    init = BeamModel.create(
        z_hit=0.5, z_short=0.25, z_max=0.0, z_rand=0.25, sigma_hit=0.3, lambda_short=1.0,
        max_range=Z_MAX,
    )  # fmt: skip
    result = em_beam_intrinsics(init, z, z_star, mask=finite, num_iterations=20)
    logits = np.asarray(result.model.mixture_logits)
    assert np.all(np.isfinite(logits)) and logits[2] >= math.log(1e-12) - 1e-3
    assert np.all(np.isfinite(np.asarray(result.nll_history)[: int(result.iterations)]))


def test_bad_input_raises():
    model = BeamModel.create(max_range=Z_MAX)
    z = jnp.ones((10,))
    with pytest.raises(ValueError, match="expected_ranges"):
        em_beam_intrinsics(model, z, jnp.ones((9,)))
    with pytest.raises(ValueError, match="expected_ranges"):
        beam_nll(model, z, jnp.ones((10, 1)))
    with pytest.raises(ValueError, match="ranges"):
        em_beam_intrinsics(model, jnp.ones((2, 5)), jnp.ones((2, 5)))
    with pytest.raises(ValueError, match="mask"):
        em_beam_intrinsics(model, z, z, mask=jnp.ones((9,), bool))
    with pytest.raises(ValueError, match="mask"):
        em_beam_intrinsics(model, z, z, mask=jnp.ones((10,)))
    for bad in (0, -3, 2.5):
        with pytest.raises(ValueError, match="num_iterations"):
            em_beam_intrinsics(model, z, z, num_iterations=bad)
    with pytest.raises(ValueError, match="tol"):
        em_beam_intrinsics(model, z, z, tol=-1.0)
    with pytest.raises(TypeError, match="model"):
        em_beam_intrinsics({"not": "a model"}, z, z)
