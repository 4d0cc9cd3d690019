"""Entropy-regularised optimal-transport resampling against a float64 NumPy Sinkhorn."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc.filters import particle_filter
from jaxloc.filters.differentiable import as_resampler, convex_combination
from jaxloc.filters.optimal_transport import OptimalTransport

N = 24
EPS = 0.1
DEFAULT_ROW_L1 = 0.35  # L1 row-marginal error of the (speed-oriented) default budget


def _cloud(seed, n=N, with_dead=True):
    """SE(2)-like cloud: (x, y) Gaussian, headings spread over the circle, some near +-pi."""
    rng = np.random.default_rng(seed)
    x = np.c_[rng.normal(0.0, 2.0, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
    log_w = -0.5 * ((x[:, 0] - 1.0) ** 2 + x[:, 1] ** 2) / 1.5**2 + rng.normal(0, 0.3, n)
    if with_dead:
        log_w[[3, 7]] = -np.inf
    log_w = log_w - np.logaddexp.reduce(log_w)
    return jnp.asarray(x, jnp.float32), jnp.asarray(log_w, jnp.float32)


def _reference_cost(x, w, angle_dims=(2,)):
    """The documented cost: mixture-standardised linear dims, chord for headings."""
    x = np.asarray(x, np.float64)
    n, dim = x.shape
    m = 0.5 * (w + 1.0 / n)
    live = w > 0
    x = np.where(live[:, None], x, (w @ np.where(live[:, None], x, 0.0))[None, :])
    parts = []
    for d in range(dim):
        if d in angle_dims:
            continue
        c = x[:, d] - m @ x[:, d]
        parts.append((c / np.sqrt(m @ c**2))[:, None])
    for d in angle_dims:
        e = np.c_[np.cos(x[:, d]), np.sin(x[:, d])]
        e = e - m @ e
        parts.append(e / np.sqrt(np.sum(m @ e**2)))
    z = np.concatenate(parts, axis=1)
    return np.sum((z[:, None, :] - z[None, :, :]) ** 2, axis=-1)


def _reference_plan(cost, a, b, eps, iterations=5000):
    """Plain log-domain Sinkhorn in float64: P = a b^T exp((f + g - C) / eps)."""
    with np.errstate(divide="ignore"):
        log_a, log_b = np.log(a), np.log(b)
    f, g = np.zeros_like(a), np.zeros_like(b)

    def lse(m, axis):
        top = np.max(m, axis=axis, keepdims=True)
        return np.squeeze(top, axis) + np.log(np.sum(np.exp(m - top), axis=axis))

    for _ in range(iterations):
        f = -eps * lse((g[None, :] - cost) / eps + log_b[None, :], axis=1)
        g = -eps * lse((f[:, None] - cost) / eps + log_a[:, None], axis=0)
    with np.errstate(invalid="ignore"):
        plan = np.exp((f[:, None] + g[None, :] - cost) / eps + log_a[:, None] + log_b[None, :])
    return np.nan_to_num(plan)


class _Jitted:
    """One resampler with its jitted ``resample`` and ``plan`` (compiled once per module)."""

    def __init__(self, ot):
        self.ot = ot
        self.resample = jax.jit(lambda x, lw: ot.resample(None, x, lw, x.shape[0]))
        self.plan = jax.jit(lambda x, lw: ot.transport_plan(x, lw).matrix())


@pytest.fixture(scope="module")
def converged():
    return _Jitted(OptimalTransport(epsilon=EPS, num_iterations=1000, num_scales=3))


@pytest.fixture(scope="module")
def default():
    return _Jitted(OptimalTransport())


def test_plan_matches_float64_reference_and_marginals(converged):
    x, log_w = _cloud(0)
    w = np.exp(np.asarray(log_w, np.float64))
    plan = np.asarray(converged.plan(x, log_w))
    reference = _reference_plan(_reference_cost(x, w), w, np.full(N, 1.0 / N), EPS)
    np.testing.assert_allclose(plan.sum(axis=1), w, atol=2e-6)
    np.testing.assert_allclose(plan.sum(axis=0), 1.0 / N, atol=2e-6)
    np.testing.assert_allclose(plan, reference, atol=2e-5 / N)
    assert np.all(plan[[3, 7]] == 0.0)  # dead particles carry no mass


def test_default_iterations_are_close_to_marginals(default):
    x, log_w = _cloud(1, with_dead=False)
    w = np.exp(np.asarray(log_w, np.float64))
    plan = np.asarray(default.plan(x, log_w), np.float64)
    np.testing.assert_allclose(plan.sum(axis=0), 1.0 / N, atol=1e-6)
    assert np.abs(plan.sum(axis=1) - w).sum() < DEFAULT_ROW_L1


@pytest.mark.slow
def test_barycentric_map_matches_convex_combination_and_ancestors(converged):
    x, log_w = _cloud(2)
    out = converged.resample(x, log_w)
    plan = converged.plan(x, log_w)
    expected = convex_combination(N * plan.T, x, (2,))
    np.testing.assert_allclose(out.particles[:, :2], expected[:, :2], atol=1e-4)
    heading_gap = np.angle(np.exp(1j * (np.asarray(out.particles[:, 2]) - expected[:, 2])))
    np.testing.assert_allclose(heading_gap, 0.0, atol=1e-4)
    np.testing.assert_array_equal(out.ancestors, np.argmax(np.asarray(plan), axis=0))
    np.testing.assert_allclose(out.log_weights, -math.log(N))
    assert out.ancestors.dtype == jnp.int32
    assert not np.any(np.isin(np.asarray(out.ancestors), [3, 7]))


def test_mean_is_preserved(converged):
    # Exact for the linear dimensions when the row marginals are (the headings
    # use a circular mean instead).
    x, log_w = _cloud(3, with_dead=False)
    out = converged.resample(x, log_w)
    weighted_mean = np.exp(np.asarray(log_w, np.float64)) @ np.asarray(x[:, :2], np.float64)
    mean = np.mean(np.asarray(out.particles[:, :2], np.float64), axis=0)
    np.testing.assert_allclose(mean, weighted_mean, atol=1e-4)


def test_heading_cost_wraps_at_pi(default):
    # Two heavy particles at the same place with headings +-(pi - 0.05): the
    # barycentre of their mass must be near pi, not near 0.
    x, _ = _cloud(11, with_dead=False)
    x = x.at[0].set(jnp.array([0.0, 0.0, math.pi - 0.05]))
    x = x.at[1].set(jnp.array([0.0, 0.0, -math.pi + 0.05]))
    log_w = jnp.full((N,), math.log(0.02 / (N - 2))).at[:2].set(math.log(0.49))
    out = default.resample(x, log_w)
    from_heavy = np.isin(np.asarray(out.ancestors), [0, 1])
    assert from_heavy.sum() >= N // 2
    gap_to_pi = np.abs(np.angle(-np.exp(1j * np.asarray(out.particles[from_heavy, 2]))))
    assert np.all(gap_to_pi < 0.2)


@pytest.mark.slow
def test_small_epsilon_approaches_monotone_transport():
    n = 32
    rng = np.random.default_rng(4)
    x = np.sort(rng.normal(0.0, 1.0, n))
    w = rng.uniform(0.2, 1.0, n)
    w /= w.sum()
    # Exact 1-D transport of (x, w) onto (x, 1/n): the north-west corner (monotone) plan.
    plan, i, j, left_i, left_j = np.zeros((n, n)), 0, 0, w[0], 1.0 / n
    while i < n and j < n:
        mass = min(left_i, left_j)
        plan[i, j] += mass
        left_i, left_j = left_i - mass, left_j - mass
        if left_i <= 1e-15:
            i += 1
            left_i = w[i] if i < n else 0.0
        if left_j <= 1e-15:
            j += 1
            left_j = 1.0 / n
    exact = n * plan.T @ x
    ot = OptimalTransport(epsilon=3e-3, num_iterations=1000, num_scales=6, angle_dims=())
    perm = rng.permutation(n)  # the order of the particles does not matter
    out = ot.resample(None, jnp.asarray(x[perm, None]), jnp.log(jnp.asarray(w[perm])), n)
    y = np.empty(n)
    y[perm] = np.asarray(out.particles[:, 0])
    assert np.all(np.diff(y) >= -1e-4)  # monotone
    np.testing.assert_allclose(y, exact, atol=0.1)  # blur ~ sqrt(eps) std


@pytest.mark.slow
def test_jit_and_vmap_match_single_calls(default):
    clouds = [_cloud(s) for s in (5, 6, 7)]
    xs = jnp.stack([c[0] for c in clouds])
    lws = jnp.stack([c[1] for c in clouds])
    ot = default.ot
    batched = jax.jit(jax.vmap(lambda x, lw: ot.resample(None, x, lw, N)))(xs, lws)
    for k, (x, lw) in enumerate(clouds):
        single = default.resample(x, lw)
        np.testing.assert_allclose(batched.particles[k], single.particles, atol=1e-5)
        np.testing.assert_array_equal(batched.ancestors[k], single.ancestors)
    assert batched.particles.shape == (3, N, 3)


def test_bad_arguments_raise():
    x, log_w = _cloud(0)
    with pytest.raises(ValueError, match="num_samples"):
        OptimalTransport().resample(None, x, log_w, N + 1)
    with pytest.raises(ValueError, match="angle_dims"):
        OptimalTransport(angle_dims=(5,)).resample(None, x, log_w, N)
    for bad in (0.0, -1.0, float("nan"), float("inf"), "big"):
        with pytest.raises(ValueError, match="epsilon"):
            OptimalTransport(epsilon=bad)
    with pytest.raises(ValueError, match="num_iterations"):
        OptimalTransport(num_iterations=0)
    with pytest.raises(ValueError, match="scaling"):
        OptimalTransport(scaling=0.7)
    with pytest.raises(ValueError, match="num_scales"):
        OptimalTransport(num_scales=-1)
    with pytest.raises(ValueError, match="absorb_every"):
        OptimalTransport(absorb_every=0)
    with pytest.raises(ValueError, match="epsilon"):
        as_resampler("ot", epsilon=-1.0)


@pytest.mark.slow
def test_gradients_match_finite_differences():
    n = 6
    rng = np.random.default_rng(8)
    x0 = np.c_[rng.normal(0, 1, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
    lw0 = np.log(rng.uniform(0.2, 1.0, n))
    lw0 -= np.logaddexp.reduce(lw0)
    coef = rng.normal(size=(n, 3))
    with jax.enable_x64(True):
        # Raw coordinates: the standardisation scale is a stop-gradient, which finite
        # differences would see.
        ot = OptimalTransport(epsilon=0.5, num_iterations=300, standardise=False)

        def loss(x, lw):
            y = ot.resample(None, x, lw, n).particles
            return jnp.sum(coef * jnp.concatenate([y[:, :2], jnp.sin(y[:, 2:])], axis=1))

        x = jnp.asarray(x0, jnp.float64)
        lw = jnp.asarray(lw0, jnp.float64)
        value_and_grad = jax.jit(jax.grad(loss, argnums=(0, 1)))
        grad_x, grad_lw = (np.asarray(g) for g in value_and_grad(x, lw))
        f = jax.jit(loss)
        h = 1e-6
        for i, d in [(0, 0), (2, 1), (4, 2), (5, 0)]:
            step = jnp.zeros_like(x).at[i, d].set(h)
            numeric = (f(x + step, lw) - f(x - step, lw)) / (2 * h)
            np.testing.assert_allclose(grad_x[i, d], numeric, rtol=1e-4, atol=1e-6)
        for i in range(n):
            step = jnp.zeros_like(lw).at[i].set(h)
            numeric = (f(x, lw + step) - f(x, lw - step)) / (2 * h)
            np.testing.assert_allclose(grad_lw[i], numeric, rtol=1e-4, atol=1e-6)


@pytest.mark.slow
def test_dead_particles_give_finite_values_and_gradients(default):
    x, log_w = _cloud(9)
    x = x.at[3].set(jnp.nan)  # a dead particle's position is never used
    ot = default.ot

    def loss(x, lw):
        return jnp.sum(jnp.sin(ot.resample(None, x, lw, N).particles))

    out = default.resample(x, log_w)
    grad_x, grad_lw = jax.jit(jax.grad(loss, argnums=(0, 1)))(x, log_w)
    assert np.all(np.isfinite(np.asarray(out.particles)))
    assert np.all(np.isfinite(np.asarray(grad_x))) and np.all(np.isfinite(np.asarray(grad_lw)))
    dead = np.array([3, 7])
    assert np.all(np.asarray(grad_x)[dead] == 0.0) and np.all(np.asarray(grad_lw)[dead] == 0.0)
    # A single live particle, and all dead (uniform fallback), stay finite too.
    single = jnp.full((N,), -jnp.inf).at[5].set(0.0)
    out = default.resample(x, single)
    np.testing.assert_allclose(
        out.particles[:, :2], np.broadcast_to(np.asarray(x[5, :2]), (N, 2)), atol=1e-4
    )
    assert np.all(np.asarray(out.ancestors) == 5)
    out = default.resample(x.at[3].set(0.0), jnp.full((N,), -jnp.inf))
    assert np.all(np.isfinite(np.asarray(out.particles)))


class _Drift:
    def sample(self, key, particles, control):
        return particles + control[None, :] + 0.1 * jax.random.normal(key, particles.shape)


class _RangeToOrigin:
    def log_likelihood(self, observation, particles, world):
        distance = jnp.sqrt(jnp.sum(particles[:, :2] ** 2, axis=1))
        return -0.5 * (distance - observation) ** 2 / 0.3**2


@pytest.mark.slow
def test_through_the_particle_filter_and_as_resampler():
    resampler = as_resampler("ot", epsilon=0.2)
    assert isinstance(resampler, OptimalTransport) and resampler.epsilon == 0.2
    assert isinstance(as_resampler("optimal_transport"), OptimalTransport)
    pf = particle_filter(_Drift(), _RangeToOrigin(), resampler=resampler, ess_threshold=1.0)
    x, _ = _cloud(10, with_dead=False)
    state = pf.init(jax.random.key(0), x)
    step = jax.jit(pf.step)
    new_state, info = step(jax.random.key(1), state, jnp.array([0.1, 0.0, 0.0]), 1.5, None)
    assert bool(info.resampled)
    assert np.all(np.isfinite(np.asarray(new_state.particles)))
    np.testing.assert_allclose(new_state.log_weights, -math.log(N), rtol=1e-6)
    assert np.isfinite(float(new_state.log_evidence))

    def moved(x):
        new, _ = pf.step(jax.random.key(1), pf.init(None, x), jnp.zeros(3), 1.5, None)
        return jnp.sum(new.particles[:, :2]) + new.log_evidence

    grad = jax.jit(jax.grad(moved))(x)
    assert np.all(np.isfinite(np.asarray(grad))) and np.any(np.asarray(grad) != 0.0)
