"""Particle filter against an exact Kalman filter; estimates, KLD, recovery, degenerate steps."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from jaxloc import batching, filters, maps
from jaxloc.filters import AugmentedMCL, KLDSampling, particle_filter

# ---------------------------------------------------------------- linear-Gaussian model
A, Q, R, M0, P0, T = 0.9, 0.5, 0.3, 0.0, 1.0, 12


@struct.dataclass
class LinearGaussianMotion:
    a: float = A
    q: float = Q

    def sample(self, key, particles, control):
        return (
            self.a * particles
            + control
            + math.sqrt(self.q) * jax.random.normal(key, particles.shape)
        )


@struct.dataclass
class GaussianObservation:
    r: float = R

    def log_likelihood(self, observation, particles, world):
        return -0.5 * (observation - particles[:, 0]) ** 2 / self.r - 0.5 * math.log(
            2 * math.pi * self.r
        )


def kalman(ys, us):
    """Exact filtered means and log-evidence of the linear-Gaussian model

    x_t = A x_{t-1} + u_t + N(0, Q),  y_t = x_t + N(0, R).
    """
    m, p, log_z, means = M0, P0, 0.0, []
    for y, u in zip(ys, us, strict=True):
        m, p = A * m + u, A * A * p + Q
        s = p + R
        log_z += -0.5 * (math.log(2 * math.pi * s) + (y - m) ** 2 / s)
        k = p / s
        m, p = m + k * (y - m), (1 - k) * p
        means.append(m)
    return np.array(means), log_z


def simulate(seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(M0, math.sqrt(P0))
    us = rng.normal(0, 0.5, T)
    ys = []
    for u in us:
        x = A * x + u + rng.normal(0, math.sqrt(Q))
        ys.append(x + rng.normal(0, math.sqrt(R)))
    return np.array(ys, np.float32), us.astype(np.float32)


def mean_estimator(particles, log_weights):
    w = jax.nn.softmax(log_weights)
    mean = jnp.sum(w[:, None] * particles, axis=0)
    r = particles - mean[None, :]
    return mean, jnp.sum(w[:, None, None] * r[:, :, None] * r[:, None, :], 0)


@pytest.fixture(scope="module")
def batched_linear_filter():
    def build(resampler, threshold):
        pf = particle_filter(
            LinearGaussianMotion(),
            GaussianObservation(),
            resampler,
            threshold,
            estimator=mean_estimator,
        )

        @jax.jit
        def run_many(keys, ys, us):
            def one(key):
                k0, k1 = jax.random.split(key)
                particles = M0 + math.sqrt(P0) * jax.random.normal(k0, (64, 1))
                state = pf.init(k0, particles)
                final, infos, _ = filters.run(pf, k1, state, us, ys)
                return final.log_evidence, infos.mean[:, 0], infos.resampled

            return jax.vmap(one)(keys)

        return run_many

    return build


@pytest.mark.slow
@pytest.mark.parametrize("resampler, threshold", [("systematic", 1.0), ("multinomial", 0.5)])
def test_log_evidence_unbiased_and_mean_matches_kalman(batched_linear_filter, resampler, threshold):
    run_many = batched_linear_filter(resampler, threshold)
    ys, us = simulate(0)
    kf_means, kf_log_z = kalman(ys, us)
    keys = jax.random.split(jax.random.key(1), 2000)
    log_z, means, resampled = run_many(keys, jnp.asarray(ys), jnp.asarray(us))
    ratio = np.exp(np.asarray(log_z, np.float64) - kf_log_z)
    # E[Z_hat] = Z: the ratio's mean is 1 within Monte Carlo error.
    standard_error = ratio.std() / math.sqrt(len(ratio))
    assert abs(ratio.mean() - 1.0) < 4 * standard_error + 1e-3
    # The filtered mean matches the Kalman mean (average over seeds removes the MC noise).
    np.testing.assert_allclose(np.asarray(means).mean(0), kf_means, atol=0.03)
    if threshold < 1.0:
        assert 0 < float(resampled.mean()) < 1  # adaptive resampling actually adapted


# ---------------------------------------------------------------- SE(2) pieces
@struct.dataclass
class NoMotion:
    def sample(self, key, particles, control):
        return particles


@struct.dataclass
class TableSensor:
    """log-likelihood given per particle by the observation itself (for exact checks)."""

    def log_likelihood(self, observation, particles, world):
        return observation


def test_degenerate_step_is_flagged_and_recovers():
    pf = particle_filter(NoMotion(), TableSensor(), "systematic", 0.5)
    particles = jnp.stack([jnp.arange(8.0), jnp.zeros(8), jnp.zeros(8)], 1)
    state = pf.init(jax.random.key(0), particles)
    state, info = pf.step(jax.random.key(1), state, None, jnp.full((8,), -jnp.inf))
    assert bool(info.degenerate) and np.isneginf(float(info.log_evidence_increment))
    assert bool(jnp.all(jnp.isfinite(state.log_weights)))
    assert not bool(jnp.any(jnp.isnan(state.particles)))
    state, info = pf.step(jax.random.key(2), state, None, jnp.zeros(8).at[3].set(5.0))
    assert not bool(info.degenerate)
    assert bool(jnp.all(jnp.isfinite(info.mean)))


@pytest.mark.slow
@pytest.mark.parametrize("bad", [jnp.nan, jnp.inf])
def test_a_non_finite_control_never_reaches_the_state(bad):
    """One NaN / inf odometry increment: that step leaves the particles unmoved, weighs
    them as usual and is flagged (the reference: the same steps, by hand, with a motion
    model that does not move at that step); every estimate stays finite."""
    from jaxloc.motion import OdometryMotionModel

    pf = particle_filter(OdometryMotionModel.create(alphas=(0.05,) * 4), TableSensor(),
                         "systematic", 0.5)  # fmt: skip
    steps, n = 6, 16
    controls = jnp.tile(jnp.array([[0.3, 0.0, 0.1]]), (steps, 1))
    observations = jax.random.normal(jax.random.key(5), (steps, n))
    particles = jax.random.normal(jax.random.key(4), (n, 3)) * 0.1
    state = pf.init(jax.random.key(0), particles)
    run = jax.jit(filters.run)
    _, infos, _ = run(pf, jax.random.key(1), state, controls.at[2, 1].set(bad), observations)
    expected, still = [], pf.replace(motion_model=NoMotion())
    for t, key in enumerate(jax.random.split(jax.random.key(1), steps)):  # run's key schedule
        state, info = (still if t == 2 else pf).step(key, state, controls[t], observations[t])
        expected.append(info.mean)
    assert np.array_equal(np.asarray(infos.invalid_control), np.arange(steps) == 2)
    assert bool(jnp.all(jnp.isfinite(infos.mean)))
    np.testing.assert_allclose(np.asarray(infos.mean), np.stack(expected), rtol=0, atol=1e-6)


@pytest.mark.slow
def test_estimates_and_heaviest_cluster():
    rng = np.random.default_rng(0)
    mode_a = rng.normal([0, 0, 3.1], [0.1, 0.1, 0.05], (300, 3))
    mode_b = rng.normal([5, 5, -3.1], [0.1, 0.1, 0.05], (200, 3))
    particles = jnp.asarray(np.concatenate([mode_a, mode_b]), jnp.float32)
    log_w = jnp.zeros(500)
    cluster = filters.heaviest_cluster_mean(particles, log_w, cell_size=1.0, radius=1.0)
    np.testing.assert_allclose(cluster[:2], mode_a[:, :2].mean(0), atol=0.02)
    mean = filters.weighted_mean(particles, log_w)
    np.testing.assert_allclose(mean[:2], np.concatenate([mode_a, mode_b])[:, :2].mean(0), atol=1e-4)
    # Heading averaging across +-pi stays near pi, not 0.
    assert abs(abs(float(mean[2])) - math.pi) < 0.1
    cov = filters.weighted_covariance(particles, log_w)
    assert cov.shape == (3, 3) and float(cov[2, 2]) < 0.05


@pytest.mark.slow
def test_kld_sample_size_matches_fox_formula_and_live_count():
    k = 50
    z = 2.3263478740408408  # normal quantile for delta = 0.01
    expected = (
        (k - 1) / (2 * 0.05) * (1 - 2 / (9 * (k - 1)) + math.sqrt(2 / (9 * (k - 1))) * z) ** 3
    )
    assert abs(float(filters.kld_sample_size(jnp.asarray(k), 0.05, z)) - expected) < 1e-2
    kld = KLDSampling(epsilon=0.05, delta=0.01, bin_size=(0.5, 0.5, 0.5), min_particles=10)
    assert abs(kld.z - z) < 1e-9
    # A tight cloud occupies few bins: few particles suffice; a spread cloud needs many.
    key = jax.random.key(0)
    tight = 0.25 + 0.01 * jax.random.normal(key, (5000, 3))  # one bin
    spread = jax.random.uniform(key, (5000, 3), minval=-20, maxval=20)
    assert int(kld.live_count(tight)) == 10
    # A spread cloud: almost every candidate opens a new bin, n(k) stays above m, and all
    # 5000 are kept. Brute force of the prefix rule on it and on a set over few bins.
    assert int(kld.live_count(spread)) == _kld_prefix_rule(kld, spread) == 5000
    few_bins = jax.random.uniform(jax.random.key(1), (1000, 3), minval=-1, maxval=1)  # 64 bins
    expected = _kld_prefix_rule(kld, few_bins)
    assert 10 < expected < 1000  # the bound is met inside the set, not at either end
    assert int(kld.live_count(few_bins)) == expected


def _kld_prefix_rule(kld, particles):
    """Fox's loop in plain Python: the first ``m >= min_particles`` with ``m >= n(k_m)``,
    ``k_m`` the distinct bins of the first ``m`` particles (float64 ``n(k)``); else N."""
    seen = set()
    for m, key in enumerate(np.asarray(kld.bin_keys(particles)).tolist(), start=1):
        seen.add(key)
        k = len(seen)
        bound = 1.0
        if k > 1:
            a = 2 / (9 * (k - 1))
            bound = (k - 1) / (2 * kld.epsilon) * (1 - a + math.sqrt(a) * kld.z) ** 3
        if m >= kld.min_particles and m >= bound:
            return m
    return len(particles)


@pytest.fixture(scope="module")
def corridor_grid():
    data = np.zeros((40, 200), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    return maps.OccupancyGrid.create(data, 0.1)


@pytest.mark.slow
def test_kld_filter_keeps_live_mask_consistent(corridor_grid):
    pf = particle_filter(
        NoMotion(), TableSensor(), "systematic", 1.0, kld=KLDSampling(min_particles=20)
    )
    particles = 0.01 * jax.random.normal(jax.random.key(0), (1000, 3)) + jnp.array(
        [[5.25, 2.25, 0.087]]
    )  # inside one KLD bin
    state = pf.init(jax.random.key(0), particles)
    state, info = jax.jit(pf.step)(jax.random.key(1), state, None, jnp.zeros(1000), corridor_grid)
    live = np.isfinite(np.asarray(state.log_weights))
    assert int(info.num_live) == live.sum() == 20
    np.testing.assert_allclose(np.exp(np.asarray(state.log_weights)[live]).sum(), 1.0, rtol=1e-5)


@pytest.mark.slow
def test_augmented_mcl_injects_after_a_likelihood_drop(corridor_grid):
    recovery = AugmentedMCL(alpha_slow=0.01, alpha_fast=0.5, max_injection=1.0)
    pf = particle_filter(NoMotion(), TableSensor(), "systematic", 1.0, recovery=recovery)
    particles = jnp.tile(jnp.array([[5.0, 2.0, 0.0]]), (500, 1))
    state = pf.init(jax.random.key(0), particles)
    step = jax.jit(pf.step)
    for t in range(20):
        state, info = step(jax.random.key(t), state, None, jnp.zeros(500), corridor_grid)
    assert int(info.num_injected) == 0
    # Kidnapping: the likelihood of every particle drops by e^-20.
    state, info = step(jax.random.key(99), state, None, jnp.full((500,), -20.0), corridor_grid)
    # w_fast / w_slow = (0.5 + 0.5 e^-20) / (0.99 + 0.01 e^-20): inject with p ~ 0.495.
    p = 1 - (0.5 + 0.5 * math.exp(-20)) / (0.99 + 0.01 * math.exp(-20))
    assert abs(int(info.num_injected) - 500 * p) < 5 * math.sqrt(500 * p * (1 - p))
    injected = np.asarray(state.particles)
    assert bool(np.all(np.asarray(maps.is_free(corridor_grid, jnp.asarray(injected[:, :2])))))
    # The cap bounds the injected fraction.
    capped = recovery.replace(max_injection=0.1)
    assert abs(float(capped.injection_probability(state.recovery)) - 0.1) < 1e-6


def test_bad_filter_config_raises():
    with pytest.raises(ValueError, match="ess_threshold"):
        particle_filter(NoMotion(), TableSensor(), "systematic", 0.0)
    with pytest.raises(ValueError, match="systematic"):
        particle_filter(NoMotion(), TableSensor(), "nonsense")
    with pytest.raises(ValueError, match="alpha_slow"):
        AugmentedMCL(alpha_slow=0.5, alpha_fast=0.1)
    with pytest.raises(ValueError, match="particles"):
        particle_filter(NoMotion(), TableSensor()).init(jax.random.key(0), jnp.zeros((0, 3)))


@pytest.mark.slow
def test_step_jit_equals_eager_vmaps_and_does_not_retrace(corridor_grid):
    from jaxloc.motion import OdometryMotionModel
    from jaxloc.sensors import LikelihoodFieldModel, select_beams

    lf = LikelihoodFieldModel.create(sigma=0.2, max_range=10.0)
    pf = particle_filter(
        OdometryMotionModel.create(), lf.precompute(corridor_grid), "systematic", 0.5
    )
    particles = jnp.array([[5.0, 2.0, 0.0]]) + 0.1 * jax.random.normal(jax.random.key(0), (64, 3))
    state = pf.init(jax.random.key(0), particles)
    angles = jnp.linspace(-1.5, 1.5, 9)
    scan = select_beams(jnp.full((9,), 1.9), angles, 9, 0.0, 10.0)
    control = jnp.array([0.1, 0.0, 0.0])
    traces = []

    @jax.jit
    def step(key, state):
        traces.append(1)
        return pf.step(key, state, control, scan, corridor_grid)

    eager_state, eager_info = pf.step(jax.random.key(1), state, control, scan, corridor_grid)
    jit_state, jit_info = step(jax.random.key(1), state)
    np.testing.assert_allclose(jit_state.particles, eager_state.particles, atol=1e-5)
    np.testing.assert_allclose(jit_info.mean, eager_info.mean, atol=1e-5)
    step(jax.random.key(2), jit_state)
    assert len(traces) == 1
    batched = filters.batch_filter(pf)
    states = jax.jit(batched.init)(
        jax.random.split(jax.random.key(3), 4), jnp.stack([particles] * 4)
    )
    states, infos = jax.jit(batched.step)(jax.random.key(4), states, control, scan, corridor_grid)
    assert states.particles.shape == (4, 64, 3) and infos.mean.shape == (4, 3)


# ---------------------------------------------------------------- the chunked runner
@struct.dataclass
class TableLookup:
    """log p(y | x) = -(y - x)^2 / 2R + table[cell of x]: a model whose array field plays
    the part of a precomputed likelihood table. Counts its traces in ``TRACES``."""

    table: jax.Array

    def log_likelihood(self, observation, particles, world):
        TRACES.append(1)
        cell = jnp.clip(jnp.floor(particles[:, 0] * 4.0).astype(jnp.int32) + 50, 0, 99)
        return -0.5 * (observation - particles[:, 0]) ** 2 / R + self.table[cell]


TRACES = []


@pytest.fixture(scope="module")
def table_filter():
    table = 0.3 * jax.random.normal(jax.random.key(7), (100,))
    pf = particle_filter(
        LinearGaussianMotion(), TableLookup(table), "systematic", 0.5, estimator=mean_estimator
    )
    ys, us = simulate(3)
    particles = M0 + math.sqrt(P0) * jax.random.normal(jax.random.key(8), (32, 1))
    return pf, pf.init(None, particles), jnp.asarray(us[:7]), jnp.asarray(ys[:7])


def _assert_trees_equal(actual, expected):
    for a, e in zip(
        jax.tree_util.tree_leaves(actual), jax.tree_util.tree_leaves(expected), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(e))


@pytest.mark.slow
@pytest.mark.parametrize("chunk_size", [1, 3, 7, 12])
def test_run_chunked_equals_run_for_every_chunk_size(table_filter, chunk_size):
    pf, state, us, ys = table_filter
    key = jax.random.key(11)
    final, infos, _ = filters.run(pf, key, state, us, ys)
    assert 0 < int(infos.resampled.sum()) < len(us)  # both kinds of step are covered
    result = filters.run_chunked(pf, key, state, us, ys, chunk_size=chunk_size, progress=False)
    _assert_trees_equal(result.state, final)  # bit for bit, not only close
    _assert_trees_equal(result.infos, infos)
    assert isinstance(result.infos.mean, np.ndarray) and result.infos.mean.shape == (7, 1)


@pytest.mark.slow
def test_run_chunked_traces_the_models_as_arguments(table_filter):
    pf, state, us, ys = table_filter
    key = jax.random.key(12)
    first = filters.run_chunked(pf, key, state, us, ys, chunk_size=4, progress=False)
    traces = len(TRACES)
    # Another table of the same shape: the cached program runs it without a new trace.
    other = pf.replace(sensor_model=pf.sensor_model.replace(table=pf.sensor_model.table + 1.0))
    second = filters.run_chunked(other, key, state, us, ys, chunk_size=4, progress=False)
    assert len(TRACES) == traces
    expected, _, _ = filters.run(other, key, state, us, ys)
    _assert_trees_equal(second.state, expected)
    assert float(second.state.log_evidence) != float(first.state.log_evidence)
    # As a jit argument (its Python-number fields static), the filter's table is an
    # input of the program, not a constant baked into it.
    arrays, static = batching.split_static(pf)
    run = jax.jit(lambda a, *args: filters.run(batching.merge_static(a, static), *args))
    text = run.lower(arrays, key, state, us, ys).as_text()
    constants = [line for line in text.splitlines() if "stablehlo.constant" in line]
    assert "tensor<100xf32>" in text
    assert not any("tensor<100xf32>" in line for line in constants)


@pytest.mark.slow
def test_batched_filter_runs_chunked_like_run(table_filter):
    pf, state, us, ys = table_filter
    batched = filters.batch_filter(pf)
    particles = jnp.stack([state.particles, state.particles + 0.5])
    states = batched.init(jax.random.split(jax.random.key(0), 2), particles)
    key = jax.random.key(13)
    final, infos, _ = filters.run(batched, key, states, us, ys)
    result = filters.run_chunked(batched, key, states, us, ys, chunk_size=5, progress=False)
    _assert_trees_equal(result.state, final)
    _assert_trees_equal(result.infos, infos)
    assert result.infos.mean.shape == (7, 2, 1)
