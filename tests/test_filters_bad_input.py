"""Bad input to the filter core: NaN / inf weights, non-finite observations, estimators,
shapes and keys.

What is checked against what:
- every resampler on NaN, +inf and all-invalid log-weights: against the same scheme on
  the equivalent valid weights (NaN as -inf, +inf as the only live entries, no valid
  entry as uniform) with the same key, and against exact counts where the scheme is
  deterministic; Soft against its importance ratios computed in NumPy;
- a NaN observation inside ``filters.run``: the flagged step against the same steps by
  hand with the weight update left out; NaN / +inf for some particles against NumPy;
- a mean-only estimator against a NumPy covariance about its mean;
- each shape, dtype and key mistake raises a ValueError naming the argument, and the
  checks pass under vmap and batch_filter (equal to the per-member calls).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from jaxloc import filters, maps
from jaxloc.filters import differentiable, estimates, particle_filter, resampling
from jaxloc.filters.optimal_transport import OptimalTransport

SCHEMES = ("systematic", "stratified", "multinomial", "residual")
NAN, INF = float("nan"), float("inf")
KEY = jax.random.key(3)


@functools.cache
def _index(name):
    return jax.jit(resampling.RESAMPLERS[name], static_argnums=2)


def _ancestors(name, log_weights, num_samples=16, key=KEY):
    log_weights = jnp.asarray(log_weights, jnp.float32)
    return np.asarray(_index(name)(key, log_weights, num_samples))


# The bad input, and the valid log-weights it must be read as.
CASES = {
    "one NaN": (
        [math.log(0.25), math.log(0.25), NAN, math.log(0.5)],
        [math.log(0.25), math.log(0.25), -INF, math.log(0.5)],
    ),
    "one +inf": ([0.0, INF, 1.0, -INF], [-INF, 0.0, -INF, -INF]),
    "two +inf": ([INF, 0.5, INF, NAN], [0.0, -INF, 0.0, -INF]),
    "all -inf": ([-INF] * 4, [0.0] * 4),
    "all NaN": ([NAN] * 4, [0.0] * 4),
    "NaN and -inf": ([NAN, -INF, NAN, -INF], [0.0] * 4),
}
# Deterministic counts (systematic and residual, M = 16): M w_i is a whole number.
EXACT_COUNTS = {
    "one NaN": [4, 4, 0, 8],
    "one +inf": [0, 16, 0, 0],
    "two +inf": [8, 0, 8, 0],
    "all -inf": [4, 4, 4, 4],
    "all NaN": [4, 4, 4, 4],
    "NaN and -inf": [4, 4, 4, 4],
}


@pytest.mark.parametrize("case", CASES)
def test_sanitize_log_weights(case):
    bad, equivalent = CASES[case]
    clean, valid = jax.jit(resampling.sanitize_log_weights)(jnp.asarray(bad, jnp.float32))
    # Finite entries pass unchanged; the +inf and the no-valid cases come normalised.
    expected = np.asarray(equivalent) if case == "one NaN" else _normalised(equivalent)
    np.testing.assert_allclose(np.asarray(clean), expected, rtol=0, atol=1e-7)
    assert bool(valid) == (case not in ("all -inf", "all NaN", "NaN and -inf"))


@pytest.mark.parametrize("name", SCHEMES)
@pytest.mark.parametrize("case", CASES)
def test_index_resamplers_read_bad_weights_as_defined(name, case):
    bad, equivalent = CASES[case]
    ancestors = _ancestors(name, bad)
    np.testing.assert_array_equal(ancestors, _ancestors(name, equivalent))
    if name in ("systematic", "residual"):
        np.testing.assert_array_equal(ancestors, np.repeat(np.arange(4), EXACT_COUNTS[case]))
    live = np.flatnonzero(np.asarray(equivalent) > -INF)
    assert set(ancestors.tolist()) <= set(live.tolist())


def test_normalize_and_ess_on_bad_weights():
    normalize = jax.jit(resampling.normalize_log_weights)
    ess = jax.jit(resampling.effective_sample_size)
    normalized, log_normalizer = normalize(jnp.array([0.0, NAN, math.log(3.0)]))
    np.testing.assert_allclose(np.exp(normalized), [0.25, 0.0, 0.75], rtol=1e-6)
    assert float(log_normalizer) == pytest.approx(math.log(4.0))
    normalized, log_normalizer = normalize(jnp.array([INF, 0.0, INF, NAN]))
    np.testing.assert_allclose(np.exp(normalized), [0.5, 0.0, 0.5, 0.0], rtol=1e-6)
    assert float(log_normalizer) == INF
    normalized, log_normalizer = normalize(jnp.array([NAN, -INF]))
    np.testing.assert_allclose(np.exp(normalized), [0.5, 0.5], rtol=1e-6)
    assert float(log_normalizer) == -INF
    assert float(ess(jnp.array([INF, 0.0, INF, INF]))) == pytest.approx(3.0)
    assert float(ess(jnp.array([0.0, NAN, 0.0]))) == pytest.approx(2.0)
    assert float(ess(jnp.array([NAN, NAN]))) == 0.0


def _particles(n=4):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(n, 3))
    x[:, 2] = rng.uniform(-3, 3, n)
    return jnp.asarray(x, jnp.float32)


def _normalised(log_weights):
    log_weights = np.asarray(log_weights, np.float64)
    return log_weights - np.logaddexp.reduce(log_weights)


PARTICLE_RESAMPLERS = {
    "plain": differentiable.Plain("stratified"),
    "stop_gradient": differentiable.StopGradient("systematic"),
    "soft": differentiable.Soft(0.5),
    "gumbel": differentiable.GumbelSoftmax(0.1),
    "ot": OptimalTransport(),
}


@functools.cache
def _resample(name):
    resampler = PARTICLE_RESAMPLERS[name]
    return jax.jit(lambda key, x, w: resampler.resample(key, x, w, 4))


@pytest.mark.parametrize("name", PARTICLE_RESAMPLERS)
@pytest.mark.parametrize("case", CASES)
def test_particle_resamplers_read_bad_weights_as_defined(name, case):
    """The bad weights give what their valid equivalent (normalised) gives: the same
    ancestors, particles and weights, and no NaN anywhere."""
    bad, equivalent = CASES[case]
    x = _particles()
    out = _resample(name)(KEY, x, jnp.asarray(bad, jnp.float32))
    reference = _resample(name)(KEY, x, jnp.asarray(_normalised(equivalent), jnp.float32))
    np.testing.assert_array_equal(np.asarray(out.ancestors), np.asarray(reference.ancestors))
    np.testing.assert_allclose(
        np.asarray(out.particles), np.asarray(reference.particles), atol=1e-5
    )
    np.testing.assert_allclose(
        np.exp(np.asarray(out.log_weights)), np.exp(np.asarray(reference.log_weights)), atol=1e-6
    )
    assert not np.any(np.isnan(np.asarray(out.log_weights)))
    assert not np.any(np.isnan(np.asarray(out.particles)))


@pytest.mark.parametrize("case", ["one NaN", "one +inf", "all NaN"])
def test_soft_weights_are_the_importance_ratios(case):
    """Soft(0.5): ancestors from q = w / 2 + 1 / 2N, weights w_a / q_a, against NumPy."""
    bad, equivalent = CASES[case]
    x = _particles()
    out = _resample("soft")(KEY, x, jnp.asarray(bad, jnp.float32))
    w = np.exp(_normalised(equivalent))
    q = 0.5 * w + 0.5 / 4
    expected_ancestors = np.asarray(resampling.systematic(KEY, jnp.log(jnp.asarray(q)), 4))
    np.testing.assert_array_equal(np.asarray(out.ancestors), expected_ancestors)
    ratio = w[expected_ancestors] / q[expected_ancestors]
    np.testing.assert_allclose(np.exp(np.asarray(out.log_weights)), ratio / ratio.sum(), atol=1e-6)


def test_plus_inf_is_that_particle_for_the_relaxed_schemes():
    x = _particles()
    log_weights = jnp.array([0.0, INF, -1.0, NAN])
    for name in ("gumbel", "ot"):
        out = _resample(name)(KEY, x, log_weights)
        np.testing.assert_array_equal(np.asarray(out.ancestors), [1, 1, 1, 1])
        np.testing.assert_allclose(np.asarray(out.particles), np.tile(x[1], (4, 1)), atol=1e-5)


# ---------------------------------------------------------------- the filter step


@struct.dataclass
class Drift:
    """x + control (no noise): the by-hand reference knows every particle."""

    def sample(self, key, particles, control):
        return particles + control[None, :]


@struct.dataclass
class DropHeading:
    """A broken motion model: returns [N, 2]."""

    def sample(self, key, particles, control):
        return particles[:, :2]


@struct.dataclass
class GaussianRange:
    """log p(z | x) = -(z - x_0)^2 / 2: a NaN observation makes every value NaN."""

    def log_likelihood(self, observation, particles, world):
        return -0.5 * jnp.square(observation - particles[:, 0])


@struct.dataclass
class Table:
    """The log-likelihood of particle i is observation[i]."""

    def log_likelihood(self, observation, particles, world):
        return observation


STEPS, PARTICLES = 5, 8


def _drift_inputs():
    rng = np.random.default_rng(1)
    particles = jnp.asarray(rng.normal(size=(PARTICLES, 3)), jnp.float32)
    controls = jnp.asarray(rng.normal(scale=0.2, size=(STEPS, 3)), jnp.float32)
    observations = jnp.asarray(rng.normal(size=STEPS), jnp.float32)
    return particles, controls, observations


@pytest.fixture(scope="module")
def jitted_run():
    return jax.jit(filters.run)


@pytest.mark.slow
@pytest.mark.parametrize("bad", [NAN, INF])
def test_a_non_finite_observation_skips_the_update_and_is_flagged(jitted_run, bad):
    pf = particle_filter(Drift(), GaussianRange(), "systematic", 0.5)
    particles, controls, observations = _drift_inputs()
    state = pf.init(jax.random.key(0), particles)
    key = jax.random.key(1)
    # +inf as an observation gives -inf everywhere (a degenerate step); NaN gives NaN.
    final, infos, _ = jitted_run(pf, key, state, controls, observations.at[2].set(bad))
    assert np.all(np.isfinite(np.asarray(infos.mean)))
    if np.isnan(bad):
        np.testing.assert_array_equal(np.asarray(infos.invalid_observation), np.arange(STEPS) == 2)
        assert not np.any(np.asarray(infos.degenerate))
        assert float(infos.log_evidence_increment[2]) == 0.0
        assert np.isfinite(float(final.log_evidence))
    else:
        assert not np.any(np.asarray(infos.invalid_observation))
        np.testing.assert_array_equal(np.asarray(infos.degenerate), np.arange(STEPS) == 2)
    # By hand: step 2 moves the particles and keeps the previous weights.
    expected_means, skip = [], pf.replace(sensor_model=Table())
    for t, step_key in enumerate(jax.random.split(key, STEPS)):
        if t == 2:
            state, info = skip.step(step_key, state, controls[t], jnp.zeros(PARTICLES))
        else:
            state, info = pf.step(step_key, state, controls[t], observations[t])
        expected_means.append(np.asarray(info.mean))
    np.testing.assert_allclose(np.asarray(infos.mean), np.stack(expected_means), atol=1e-5)
    np.testing.assert_allclose(np.asarray(final.particles), np.asarray(state.particles), atol=1e-5)


def test_finite_observations_give_the_unguarded_result(jitted_run):
    """All-finite input: the run equals the textbook recursion written out in NumPy
    (every step resamples at ess_threshold = 1, so the weights are w_t ~ p(z_t | x))."""
    pf = particle_filter(Drift(), GaussianRange(), "systematic", 1.0)
    particles, controls, observations = _drift_inputs()
    state = pf.init(jax.random.key(0), particles)
    final, infos, _ = jitted_run(pf, jax.random.key(1), state, controls, observations)
    assert not np.any(np.asarray(infos.invalid_observation) | np.asarray(infos.degenerate))
    x = np.asarray(particles, np.float64)
    log_z = 0.0
    for t in range(STEPS):
        x = x + np.asarray(controls[t], np.float64)
        log_likelihood = -0.5 * (float(observations[t]) - x[:, 0]) ** 2
        increment = np.logaddexp.reduce(log_likelihood) - math.log(PARTICLES)
        assert float(infos.log_evidence_increment[t]) == pytest.approx(increment, rel=1e-5)
        log_z += increment
        w = np.exp(log_likelihood - np.logaddexp.reduce(log_likelihood))
        heading = math.atan2(np.sum(w * np.sin(x[:, 2])), np.sum(w * np.cos(x[:, 2])))
        mean = [np.sum(w * x[:, 0]), np.sum(w * x[:, 1]), heading]
        np.testing.assert_allclose(np.asarray(infos.mean[t]), mean, atol=1e-5)
        x = x[np.asarray(infos.ancestors[t])]
    assert float(final.log_evidence) == pytest.approx(log_z, rel=1e-5)


def test_nan_or_inf_for_some_particles_gives_them_zero_weight():
    pf = particle_filter(Drift(), Table(), "systematic", 0.5)
    state = pf.init(jax.random.key(0), jnp.zeros((4, 3)))
    step = jax.jit(pf.step)
    observation = jnp.array([0.0, NAN, 1.0, INF])
    _, info = step(jax.random.key(1), state, jnp.zeros(3), observation)
    weights = np.array([1.0, 0.0, math.e, 0.0]) / (1 + math.e)
    assert float(info.ess) == pytest.approx(1 / np.sum(weights**2), rel=1e-5)
    assert float(info.log_evidence_increment) == pytest.approx(math.log((1 + math.e) / 4), 1e-6)
    assert not bool(info.invalid_observation) and not bool(info.degenerate)
    # Only NaN and -inf: no particle has weight, the step is degenerate (not skipped).
    _, info = step(jax.random.key(1), state, jnp.zeros(3), jnp.array([NAN, -INF, -INF, NAN]))
    assert bool(info.degenerate) and not bool(info.invalid_observation)
    _, info = step(jax.random.key(1), state, jnp.zeros(3), jnp.array([NAN, INF, INF, NAN]))
    assert bool(info.invalid_observation) and float(info.log_evidence_increment) == 0.0


@pytest.fixture(scope="module")
def laser_problem():
    from jaxloc.sensors import LaserScan

    data = np.zeros((30, 40), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    grid = maps.OccupancyGrid.create(data, 0.1)
    rng = np.random.default_rng(2)
    ranges = jnp.asarray(rng.uniform(0.5, 1.2, (STEPS, 6)), jnp.float32)
    angles = jnp.tile(jnp.linspace(-1.5, 1.5, 6), (STEPS, 1))
    scans = LaserScan(ranges, angles, jnp.ones((STEPS, 6), bool))
    controls = jnp.tile(jnp.array([[0.05, 0.0, 0.01]]), (STEPS, 1))
    particles = jnp.array([[2.0, 1.5, 0.0]]) + 0.1 * jax.random.normal(jax.random.key(0), (16, 3))
    return grid, scans, controls, particles


@pytest.mark.slow
@pytest.mark.parametrize("sensor_name", ["likelihood_field_bilinear", "beam"])
def test_a_nan_scan_never_reaches_the_state(jitted_run, laser_problem, sensor_name):
    """A NaN in every range of one scan: the means stay finite, the log-evidence too;
    the bilinear likelihood field gives NaN everywhere, so the step is flagged."""
    from jaxloc.motion import OdometryMotionModel
    from jaxloc.sensors import BeamModel, LikelihoodFieldModel

    grid, scans, controls, particles = laser_problem
    sensor = {
        "likelihood_field_bilinear": LikelihoodFieldModel.create(
            sigma=0.2, max_range=5.0, interpolation="bilinear"
        ),
        "beam": BeamModel.create(max_range=5.0),
    }[sensor_name]
    pf = particle_filter(OdometryMotionModel.create(), sensor, "systematic", 0.5)
    state = pf.init(jax.random.key(0), particles)
    bad = scans.replace(ranges=scans.ranges.at[2].set(NAN))
    final, infos, _ = jitted_run(pf, jax.random.key(1), state, controls, bad, grid)
    assert np.all(np.isfinite(np.asarray(infos.mean)))
    assert np.isfinite(float(final.log_evidence))
    assert np.all(np.isfinite(np.asarray(final.particles)))
    if sensor_name == "likelihood_field_bilinear":
        np.testing.assert_array_equal(np.asarray(infos.invalid_observation), np.arange(STEPS) == 2)


# ---------------------------------------------------------------- estimator=


def _covariance_about(x, weights, mean):
    """NumPy reference: sum_i w_i r_i r_i^T, heading residual wrapped."""
    x, weights, mean = (np.asarray(a, np.float64) for a in (x, weights, mean))
    weights = weights / weights.sum()
    r = x - mean
    r[:, 2] = (r[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return np.einsum("n,ni,nj->ij", weights, r, r)


def test_a_mean_only_estimator_gets_the_covariance_about_its_mean():
    def first_particle(particles, log_weights):
        return particles[0]

    pf = particle_filter(Drift(), Table(), "systematic", 0.5, estimator=first_particle)
    # Headings on both sides of +-pi: the residual of particle 1 wraps to 0.08, not -6.2.
    particles = _particles(6).at[0, 2].set(3.1).at[1, 2].set(-3.1)
    state = pf.init(jax.random.key(0), particles)
    observation = jnp.asarray(np.random.default_rng(3).normal(size=6), jnp.float32)
    step = jax.jit(pf.step)
    _, info = step(jax.random.key(1), state, jnp.zeros(3), observation)
    np.testing.assert_array_equal(np.asarray(info.mean), np.asarray(particles[0]))
    weights = np.exp(_normalised(np.asarray(observation)))
    expected = _covariance_about(particles, weights, particles[0])
    np.testing.assert_allclose(np.asarray(info.covariance), expected, atol=1e-5)
    # Not a pose: plain residuals.
    _, info = step(jax.random.key(1), pf.init(None, particles[:, :2]), jnp.zeros(2), observation)
    planar = np.asarray(particles[:, :2], np.float64)
    residuals = planar - planar[0]
    expected = np.einsum("n,ni,nj->ij", weights, residuals, residuals)
    np.testing.assert_allclose(np.asarray(info.covariance), expected, atol=1e-5)


@pytest.mark.slow
def test_heaviest_cluster_estimator():
    rng = np.random.default_rng(0)
    mode_a = rng.normal([0, 0, 3.1], [0.1, 0.1, 0.05], (30, 3))
    mode_b = rng.normal([5, 5, -3.1], [0.1, 0.1, 0.05], (20, 3))
    particles = jnp.asarray(np.concatenate([mode_a, mode_b]), jnp.float32)
    estimator = filters.heaviest_cluster_estimator(cell_size=1.0, radius=1.0)
    assert estimator == filters.heaviest_cluster_estimator(1.0, 1.0)  # one compiled program
    assert hash(estimator) == hash(filters.heaviest_cluster_estimator(1.0, 1.0))
    pf = particle_filter(Drift(), Table(), "systematic", 0.5, estimator=estimator)
    _, info = jax.jit(pf.step)(
        jax.random.key(1), pf.init(None, particles), jnp.zeros(3), jnp.zeros(50)
    )
    mean = filters.heaviest_cluster_mean(particles, jnp.zeros(50), 1.0, 1.0)
    np.testing.assert_allclose(np.asarray(info.mean), np.asarray(mean), atol=1e-6)
    np.testing.assert_allclose(np.asarray(mean[:2]), mode_a[:, :2].mean(0), atol=1e-5)
    expected = _covariance_about(particles, np.ones(50), mean)
    np.testing.assert_allclose(np.asarray(info.covariance), expected, atol=1e-4)
    with pytest.raises(ValueError, match="cell_size"):
        filters.heaviest_cluster_estimator(cell_size=0.0)


@pytest.mark.parametrize(
    "estimator, got",
    [
        (lambda p, w: (estimates.weighted_mean(p, w),), "tuple of 1"),
        (lambda p, w: estimates.weighted_mean(p, w)[:2], r"shape \(2,\)"),
        (lambda p, w: (estimates.weighted_mean(p, w), jnp.eye(2)), r"shape \(2, 2\)"),
        (lambda p, w: None, "NoneType"),
    ],
)
def test_a_bad_estimator_is_refused_at_trace_time(estimator, got):
    pf = particle_filter(Drift(), Table(), "systematic", 0.5, estimator=estimator)
    state = pf.init(None, jnp.zeros((4, 3)))
    with pytest.raises(ValueError, match=rf"estimator must return .*got .*{got}"):
        jax.jit(pf.step).lower(jax.random.key(0), state, jnp.zeros(3), jnp.zeros(4))
    with pytest.raises(ValueError, match="estimator must be a function"):
        particle_filter(Drift(), Table(), estimator="mean")


# ---------------------------------------------------------------- shapes and keys


def _filter():
    return particle_filter(Drift(), Table(), "systematic", 0.5)


X, T = jnp.zeros((4, 3)), 3


def _state():
    return _filter().init(None, X)


BAD_CALLS = [
    pytest.param(
        lambda: _filter().init(None, jnp.zeros(4)),
        r"^particles must have shape \[N, D\]",
        id="init: particles [N]",
    ),
    pytest.param(
        lambda: _filter().init(None, jnp.zeros((4, 3), int)),
        "^particles must be floating",
        id="init: int particles",
    ),
    pytest.param(
        lambda: _filter().init(None, X, jnp.zeros(3)),
        r"^log_weights must have shape \[N\] with N = 4",
        id="init: log_weights [N-1]",
    ),
    pytest.param(lambda: _filter().init(0, X), "^key must be a PRNG key", id="init: key 0"),
    pytest.param(
        lambda: _filter().step(jnp.zeros(2), _state(), jnp.zeros(3), jnp.zeros(4)),
        "^key must be a PRNG key",
        id="step: key float",
    ),
    pytest.param(
        lambda: _filter().step(
            KEY, _state()._replace(log_weights=jnp.zeros(3)), jnp.zeros(3), jnp.zeros(4)
        ),
        "^state.log_weights must have shape",
        id="step: log_weights [N-1]",
    ),
    pytest.param(
        lambda: _filter().step(
            KEY, jax.tree_util.tree_map(lambda a: a[None], _state()), jnp.zeros(3), jnp.zeros(4)
        ),
        "^state.particles must have shape .*batch_filter",
        id="step: batched state",
    ),
    pytest.param(
        lambda: particle_filter(Drift(), Table()).step(
            KEY, _filter().init(None, jnp.zeros((4, 2))), jnp.zeros(2), jnp.zeros(4)
        ),
        r"^state.particles must have shape \[N, 3\]",
        id="step: D = 2, default estimator",
    ),
    pytest.param(
        lambda: _filter().step(KEY, _state(), jnp.zeros(3), jnp.zeros(3)),
        r"^sensor_model.log_likelihood must have shape \[N\] with N = 4",
        id="step: sensor returns [N-1]",
    ),
    pytest.param(
        lambda: (
            _filter()
            .replace(motion_model=DropHeading())
            .step(KEY, _state(), jnp.zeros(3), jnp.zeros(4))
        ),
        r"^motion_model.sample must return particles of shape \(4, 3\)",
        id="step: motion returns [N, 2]",
    ),
    pytest.param(
        lambda: filters.run(_filter(), KEY, _state(), jnp.zeros((T, 3)), jnp.zeros((T - 1, 4))),
        "^observations must have a leading time axis T = 3 .as controls.",
        id="run: controls T, observations T-1",
    ),
    pytest.param(
        lambda: filters.run(
            _filter(),
            KEY,
            _state(),
            jnp.zeros((T, 3)),
            {"a": jnp.zeros((T, 4)), "b": jnp.zeros((T - 1, 4))},
        ),
        r"^observations\['b'\] must have a leading time axis T = 3",
        id="run: one observation leaf T-1",
    ),
    pytest.param(
        lambda: filters.run(_filter(), KEY, _state(), None, jnp.zeros(())),
        "^observations must have a leading time axis T, got a scalar",
        id="run: scalar observations",
    ),
    pytest.param(
        lambda: filters.run(_filter(), 0, _state(), jnp.zeros((T, 3)), jnp.zeros((T, 4))),
        "^key must be a PRNG key",
        id="run: key 0",
    ),
    pytest.param(
        lambda: filters.run(
            _filter(),
            KEY,
            _state(),
            jnp.zeros((T, 3)),
            jnp.zeros((T, 4)),
            valid=jnp.ones(T - 1, bool),
        ),
        r"^valid must have shape \[T\] with T = 3",
        id="run: valid [T-1]",
    ),
    pytest.param(
        lambda: filters.run(
            _filter(), KEY, _state(), jnp.zeros((T, 3)), jnp.zeros((T, 4)), valid=jnp.ones(T)
        ),
        "^valid must be boolean",
        id="run: valid floats",
    ),
    pytest.param(
        lambda: filters.run_with_keys(
            _filter(), jax.random.split(KEY, T - 1), _state(), jnp.zeros((T, 3)), jnp.zeros((T, 4))
        ),
        r"^keys must be PRNG keys of shape \(3,\)",
        id="run_with_keys: keys [T-1]",
    ),
    pytest.param(
        lambda: filters.run_chunked(
            _filter(),
            KEY,
            _state(),
            jnp.zeros((T, 3)),
            jnp.zeros((T + 1, 4)),
            chunk_size=2,
            progress=False,
        ),
        "^observations must have a leading time axis T = 3",
        id="run_chunked: T mismatch",
    ),
    pytest.param(
        lambda: filters.batch_filter(_filter()).init(
            jax.random.split(KEY, 3), jnp.zeros((2, 4, 3))
        ),
        r"^keys must be PRNG keys of shape \(2,\)",
        id="batch_filter.init: keys [B+1]",
    ),
    pytest.param(
        lambda: filters.batch_filter(_filter()).init(jax.random.split(KEY, 2), X),
        r"^particles must have shape \[B, N, D\]",
        id="batch_filter.init: particles [N, D]",
    ),
    pytest.param(
        lambda: filters.batch_filter(_filter()).step(KEY, _state(), jnp.zeros(3), jnp.zeros(4)),
        r"^states.particles must have shape \[B, N, D\]",
        id="batch_filter.step: unbatched state",
    ),
    pytest.param(
        lambda: filters.weighted_mean(jnp.zeros((4, 2)), jnp.zeros(4)),
        r"^particles must have shape \[N, 3\] \(x, y, theta\), got \(4, 2\)",
        id="weighted_mean: particles [N, 2]",
    ),
    pytest.param(
        lambda: filters.weighted_covariance(X, jnp.zeros(3)),
        r"^log_weights must have shape \[N\] with N = 4",
        id="weighted_covariance: log_weights [N-1]",
    ),
    pytest.param(
        lambda: filters.weighted_pose_moments(X, jnp.ones((4, 1))),
        r"^weights must have shape \[N\]",
        id="weighted_pose_moments: weights [N, 1]",
    ),
    pytest.param(
        lambda: filters.heaviest_cluster_mean(jnp.zeros((4, 2)), jnp.zeros(4)),
        r"^particles must have shape \[N, 3\]",
        id="heaviest_cluster_mean: particles [N, 2]",
    ),
    pytest.param(
        lambda: filters.heaviest_cluster_mean(X, jnp.zeros(4), radius=-1.0),
        "^radius must be a positive number",
        id="heaviest_cluster_mean: radius -1",
    ),
    pytest.param(
        lambda: resampling.systematic(KEY, jnp.zeros(4, int), 4),
        "^log_weights must be floating",
        id="systematic: int log_weights",
    ),
    pytest.param(
        lambda: resampling.multinomial(0, jnp.zeros(4), 4),
        "^key must be a PRNG key",
        id="multinomial: key 0",
    ),
    pytest.param(
        lambda: differentiable.Soft(0.5).resample(KEY, jnp.zeros((3, 3)), jnp.zeros(4), 4),
        r"^log_weights must have shape \[N\] with N = 3 \(as particles\)",
        id="Soft: particles [N-1, D]",
    ),
    pytest.param(
        lambda: differentiable.Plain().resample(KEY, jnp.zeros(4), jnp.zeros(4), 4),
        r"^particles must have shape \[N, D\]",
        id="Plain: particles [N]",
    ),
    pytest.param(
        lambda: differentiable.GumbelSoftmax().resample(0, X, jnp.zeros(4), 4),
        "^key must be a PRNG key",
        id="GumbelSoftmax: key 0",
    ),
    pytest.param(
        lambda: OptimalTransport().resample(None, X, jnp.zeros((4, 1)), 4),
        r"^log_weights must have shape \[N\]",
        id="OptimalTransport: log_weights [N, 1]",
    ),
    pytest.param(
        lambda: filters.KLDSampling().bin_keys(jnp.zeros((4, 2))),
        r"^particles must have shape \[N, 3\]",
        id="KLD bin_keys: particles [N, 2]",
    ),
]


@pytest.mark.parametrize("function, message", BAD_CALLS)
def test_bad_shapes_and_keys_raise_a_value_error_naming_the_argument(function, message):
    with pytest.raises(ValueError, match=message):
        function()


@pytest.mark.slow
def test_the_checks_pass_under_vmap_batch_filter_and_legacy_keys(jitted_run):
    """A batch of 2 through vmap(step), batch_filter and run: each member equals its own
    unbatched call, with typed keys and with legacy uint32 keys."""
    pf = particle_filter(Drift(), Table(), "systematic", 0.5)
    particles = jnp.stack([_particles(4), _particles(4) + 1.0])
    observations = jnp.asarray(np.random.default_rng(4).normal(size=(T, 4)), jnp.float32)
    controls = jnp.full((T, 3), 0.1)
    keys = jax.random.split(jax.random.key(5), 2)
    batched = filters.batch_filter(pf)
    states = batched.init(keys, particles)
    stepped, info = jax.jit(jax.vmap(pf.step, in_axes=(0, 0, None, None)))(
        keys, states, controls[0], observations[0]
    )
    for b in range(2):
        one, one_info = pf.step(
            keys[b], pf.init(keys[b], particles[b]), controls[0], observations[0]
        )
        np.testing.assert_allclose(
            np.asarray(stepped.particles[b]), np.asarray(one.particles), atol=1e-6
        )
        np.testing.assert_allclose(np.asarray(info.mean[b]), np.asarray(one_info.mean), atol=1e-6)
    final, infos, _ = jitted_run(batched, jax.random.key(6), states, controls, observations)
    member_keys = [jax.random.split(k, 2) for k in jax.random.split(jax.random.key(6), T)]
    state = jax.tree_util.tree_map(lambda a: a[1], states)
    for t in range(T):
        state, _ = pf.step(member_keys[t][1], state, controls[t], observations[t])
    np.testing.assert_allclose(
        np.asarray(final.particles[1]), np.asarray(state.particles), atol=1e-6
    )
    legacy = jitted_run(
        pf,
        jax.random.PRNGKey(7),
        pf.init(jax.random.PRNGKey(0), particles[0]),
        controls,
        observations,
    )
    assert legacy[1].mean.shape == (T, 3)
