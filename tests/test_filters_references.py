"""The particle filter against references computed another way.

What is checked against what:
- ``batch_filter``: each member equals the single filter run alone with that member's
  keys (``split(step_key, B)[b]``), bit for bit;
- ``jax.vmap`` of ``run`` (per-run keys, particles and observations) equals the runs one
  at a time;
- ``run(valid=, return_states=)``: a hand loop of ``step`` that keeps the old state at
  the masked steps;
- ``run_chunked``: the padded last chunk, its ``valid`` mask and the snapshots, against
  ``run(return_states=True)``;
- ``info.mean`` / ``info.covariance``: float64 NumPy (circular heading mean, wrapped
  residuals), and ``weighted_pose_moments`` against ``weighted_mean`` and
  ``weighted_covariance``;
- a whole step in float64 (x64 enabled inside the test): float64 throughout, and NumPy
  float64 to 1e-12; a run with augmented MCL under x64;
- KLD sampling with a resampler whose weights are not uniform (``Soft``): the live
  prefix of the resampled set, renormalised, by hand.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from jaxloc import filters, maps
from jaxloc.filters import KLDSampling, Soft, particle_filter

T, N, B = 7, 32, 3
KEY = jax.random.key(0)  # init takes a key by convention; it draws nothing


@struct.dataclass
class Drift:
    """``x' = x + u + scale * eps`` on SE(2) particles (heading wrapped by nobody)."""

    scale: float = 0.1

    def sample(self, key, particles, control):
        noise = jax.random.normal(key, particles.shape, particles.dtype)
        return particles + control[None, :] + self.scale * noise


@struct.dataclass
class PositionSensor:
    """``log p(z | x) = -|z - (x, y)|^2 / (2 sigma^2)``."""

    sigma: float = 0.3

    def log_likelihood(self, observation, particles, world):
        residual = particles[:, :2] - observation[None, :]
        return -0.5 * jnp.sum(residual * residual, axis=1) / self.sigma**2


@struct.dataclass
class NoMotion:
    def sample(self, key, particles, control):
        return particles


@struct.dataclass
class TableSensor:
    """The observation is the per-particle log-likelihood (for exact checks)."""

    def log_likelihood(self, observation, particles, world):
        return observation


def _assert_trees_equal(actual, expected):
    for a, e in zip(
        jax.tree_util.tree_leaves(actual), jax.tree_util.tree_leaves(expected), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(e))


def _inputs(seed=0, batch=()):
    """Controls ``[T, 3]``, observations ``[*batch, T, 2]`` and particles ``[*batch, N, 3]``
    with headings around +-pi (so that the circular mean and the wrap matter)."""
    rng = np.random.default_rng(seed)
    controls = np.tile([[0.2, 0.1, 0.05]], (T, 1)) + 0.02 * rng.normal(size=(T, 3))
    path = np.cumsum(controls[:, :2], axis=0)
    observations = path + 0.2 * rng.normal(size=batch + (T, 2))
    particles = 0.3 * rng.normal(size=batch + (N, 3))
    particles[..., 2] = np.pi + 0.2 * rng.normal(size=batch + (N,))
    particles[..., 2] = np.angle(np.exp(1j * particles[..., 2]))  # in (-pi, pi]
    as32 = lambda x: jnp.asarray(x, jnp.float32)
    return as32(controls), as32(observations), as32(particles)


@pytest.fixture(scope="module")
def pf():
    return particle_filter(Drift(), PositionSensor(), "systematic", ess_threshold=0.6)


# A jitted run: one compile for every call of the same shapes in this module.
_run = jax.jit(filters.run, static_argnames="return_states")
_run_with_keys = jax.jit(filters.run_with_keys)


# ---------------------------------------------------------------- batches against runs


@pytest.mark.slow
def test_batch_filter_members_equal_their_runs_alone(pf):
    controls, observations, particles = _inputs(1, batch=(B,))
    observations = observations[0]  # shared by the batch
    batched = filters.batch_filter(pf)
    states = batched.init(jax.random.split(jax.random.key(0), B), particles)
    key = jax.random.key(5)
    final, infos, _ = _run(batched, key, states, controls, observations)
    assert infos.mean.shape == (T, B, 3) and 0 < int(infos.resampled.sum()) < T * B
    step_keys = jax.random.split(key, T)
    for b in range(B):
        member_keys = jnp.stack([jax.random.split(k, B)[b] for k in step_keys])
        alone = _run_with_keys(pf, member_keys, pf.init(KEY, particles[b]), controls,
                               observations)  # fmt: skip
        _assert_trees_equal(jax.tree_util.tree_map(lambda x, b=b: x[b], final), alone[0])
        _assert_trees_equal(jax.tree_util.tree_map(lambda x, b=b: x[:, b], infos), alone[1])


@pytest.mark.slow
def test_vmap_of_run_equals_the_unbatched_runs(pf):
    controls, observations, particles = _inputs(2, batch=(B,))
    keys = jax.random.split(jax.random.key(6), B)

    def one(key, particles, observations):
        return filters.run(pf, key, pf.init(KEY, particles), controls, observations)[:2]

    final, infos = jax.jit(jax.vmap(one))(keys, particles, observations)
    for b in range(B):
        alone = _run(pf, keys[b], pf.init(KEY, particles[b]), controls, observations[b])
        _assert_trees_equal(jax.tree_util.tree_map(lambda x, b=b: x[b], (final, infos)), alone[:2])


# ---------------------------------------------------------------- valid mask and states


@pytest.mark.slow
def test_run_valid_mask_and_states_equal_a_loop_of_steps(pf):
    controls, observations, particles = _inputs(3)
    valid = jnp.array([True, True, False, True, False, True, True])
    key = jax.random.key(7)
    state = pf.init(KEY, particles)
    final, infos, states = _run(pf, key, state, controls, observations, valid=valid,
                                return_states=True)  # fmt: skip
    step = jax.jit(pf.step)
    expected_states, expected_infos = [], []
    for t, step_key in enumerate(jax.random.split(key, T)):  # run's key schedule
        new_state, info = step(step_key, state, controls[t], observations[t])
        state = new_state if bool(valid[t]) else state  # a masked step keeps the state
        expected_states.append(state)
        expected_infos.append(info)
    stack = lambda trees: jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)
    _assert_trees_equal(states, stack(expected_states))
    _assert_trees_equal(infos, stack(expected_infos))
    _assert_trees_equal(final, state)
    # The mask did something: the masked steps' own updates differ from the kept state.
    assert not np.array_equal(np.asarray(states.particles[2]), np.asarray(states.particles[3]))
    np.testing.assert_array_equal(np.asarray(states.particles[1]), np.asarray(states.particles[2]))
    assert _run(pf, key, pf.init(KEY, particles), controls, observations)[2] is None


@pytest.mark.slow
@pytest.mark.parametrize("chunk_size, snapshot_every, steps", [(3, 2, [3, 6, 7]), (2, 4, [2, 4])])
def test_run_chunked_pads_masks_and_snapshots(pf, chunk_size, snapshot_every, steps):
    controls, observations, particles = _inputs(4)
    key = jax.random.key(8)
    state = pf.init(KEY, particles)
    final, infos, states = _run(pf, key, state, controls, observations, return_states=True)
    result = filters.run_chunked(pf, key, state, controls, observations, chunk_size=chunk_size,
                                 progress=False, snapshot_every=snapshot_every)  # fmt: skip
    # T = 7 is no multiple of the chunk: the last chunk is padded, and its padded steps
    # (masked) leave the final state as run leaves it, with T infos, not more.
    _assert_trees_equal(result.state, final)
    _assert_trees_equal(result.infos, infos)
    assert result.infos.ess.shape == (T,)
    # Snapshots: the first chunk's end and each chunk end past a multiple of snapshot_every.
    assert [s[0] for s in result.snapshots] == steps
    for done, snapshot_particles, snapshot_log_weights in result.snapshots:
        np.testing.assert_array_equal(snapshot_particles, np.asarray(states.particles[done - 1]))
        np.testing.assert_array_equal(
            snapshot_log_weights, np.asarray(states.log_weights[done - 1])
        )
    none = filters.run_chunked(pf, key, state, controls, observations, chunk_size=chunk_size,
                               progress=False)  # fmt: skip
    assert none.snapshots == []


# ---------------------------------------------------------------- estimates


def _numpy_pose_moments(particles, weights):
    """Weighted mean (circular heading) and covariance (wrapped residuals), float64."""
    particles, w = np.asarray(particles, np.float64), np.asarray(weights, np.float64)
    w = w / w.sum()
    heading = np.arctan2(w @ np.sin(particles[:, 2]), w @ np.cos(particles[:, 2]))
    mean = np.array([w @ particles[:, 0], w @ particles[:, 1], heading])
    residual = particles - mean
    residual[:, 2] = np.angle(np.exp(1j * residual[:, 2]))
    return mean, (w[:, None] * residual).T @ residual


def test_step_mean_and_covariance_against_numpy():
    pf = particle_filter(NoMotion(), TableSensor(), "systematic", ess_threshold=0.01)
    _, _, particles = _inputs(5)
    rng = np.random.default_rng(5)
    log_likelihood = jnp.asarray(rng.normal(size=N) * 2.0, jnp.float32)
    start = jnp.asarray(np.log(rng.uniform(0.5, 1.5, N)), jnp.float32)
    state = pf.init(KEY, particles, start)
    new_state, info = jax.jit(pf.step)(jax.random.key(0), state, None, log_likelihood)
    assert not bool(info.resampled)  # the estimate is of the weighted, predicted set
    weights = np.exp(np.asarray(start, np.float64) + np.asarray(log_likelihood, np.float64))
    mean, covariance = _numpy_pose_moments(particles, weights)
    np.testing.assert_allclose(np.asarray(info.mean[:2]), mean[:2], rtol=0, atol=1e-5)
    assert abs(np.angle(np.exp(1j * (float(info.mean[2]) - mean[2])))) < 1e-5
    assert abs(abs(mean[2]) - np.pi) < 0.2  # the mean heading is near pi, not near 0
    np.testing.assert_allclose(np.asarray(info.covariance), covariance, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(
        np.exp(np.asarray(new_state.log_weights, np.float64)), weights / weights.sum(), rtol=1e-5
    )


@pytest.mark.slow
def test_weighted_pose_moments_equal_weighted_mean_and_covariance():
    _, _, particles = _inputs(6)
    rng = np.random.default_rng(6)
    weights = rng.uniform(0.0, 3.0, N)  # linear and not normalised
    weights[::5] = 0.0  # dead particles
    weights = jnp.asarray(weights, jnp.float32)
    log_weights = jnp.log(weights)  # -inf where the weight is 0
    mean, covariance = filters.weighted_pose_moments(particles, weights)
    np.testing.assert_allclose(
        np.asarray(mean), np.asarray(filters.weighted_mean(particles, log_weights)), atol=1e-6
    )
    np.testing.assert_allclose(
        np.asarray(covariance),
        np.asarray(filters.weighted_covariance(particles, log_weights)),
        atol=1e-6,
    )
    expected_mean, expected_covariance = _numpy_pose_moments(particles, weights)
    np.testing.assert_allclose(np.asarray(covariance), expected_covariance, rtol=1e-4, atol=1e-6)
    # The filter's default estimate is these moments: an estimator made of the two
    # separate functions gives the same info.
    pf = particle_filter(Drift(), PositionSensor(), "systematic", 0.5)
    separate = pf.replace(
        estimator=lambda p, lw: (filters.weighted_mean(p, lw), filters.weighted_covariance(p, lw))
    )
    controls, observations, _ = _inputs(6)
    state = pf.init(KEY, particles)
    _, info = jax.jit(pf.step)(jax.random.key(1), state, controls[0], observations[0])
    _, info_separate = jax.jit(separate.step)(jax.random.key(1), state, controls[0],
                                              observations[0])  # fmt: skip
    np.testing.assert_allclose(np.asarray(info.mean), np.asarray(info_separate.mean), atol=1e-6)
    np.testing.assert_allclose(
        np.asarray(info.covariance), np.asarray(info_separate.covariance), atol=1e-6
    )


@pytest.mark.slow
def test_a_whole_step_in_float64():
    from jaxloc.motion import OdometryMotionModel
    from jaxloc.sensors import LikelihoodFieldModel, select_beams

    data = np.zeros((40, 200), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    with jax.enable_x64(True):
        grid = maps.OccupancyGrid.create(data, 0.1)
        field = LikelihoodFieldModel.create(sigma=0.2, max_range=10.0).precompute(grid)
        motion = OdometryMotionModel.create(alphas=(0.05,) * 4)
        pf = particle_filter(motion, field, "systematic", ess_threshold=0.01)
        rng = np.random.default_rng(7)
        particles = np.array([5.0, 2.0, 0.0]) + 0.1 * rng.normal(size=(N, 3))
        state = pf.init(KEY, jnp.asarray(particles, jnp.float64))
        angles = jnp.linspace(-1.5, 1.5, 9, dtype=jnp.float64)
        scan = select_beams(jnp.full((9,), 1.9, jnp.float64), angles, 9, 0.0, 10.0)
        control = jnp.array([0.1, 0.0, 0.02], jnp.float64)
        new_state, info = jax.jit(pf.step)(jax.random.key(2), state, control, scan, grid)
        # Every float is float64, the augmented-MCL averages of the state included.
        leaves = jax.tree_util.tree_leaves_with_path((new_state, info))
        for path, x in leaves:
            if jnp.issubdtype(jnp.result_type(x), jnp.floating):
                assert jnp.result_type(x) == jnp.float64, jax.tree_util.keystr(path)
        assert not bool(info.resampled)
        moved = np.asarray(new_state.particles)
        # The field's table is float32 (its values are float32 numbers); all after is float64.
        log_likelihood = jax.jit(field.log_likelihood)(scan, new_state.particles, grid)
        log_likelihood = np.asarray(log_likelihood, np.float64)
    # float32 arithmetic anywhere on the way would show at the 1e-7 level.
    log_weights = log_likelihood - np.log(N)
    increment = np.logaddexp.reduce(log_weights)
    np.testing.assert_allclose(np.asarray(new_state.log_weights), log_weights - increment,
                               rtol=0, atol=1e-12)  # fmt: skip
    assert abs(float(info.log_evidence_increment) - increment) < 1e-12
    mean, covariance = _numpy_pose_moments(moved, np.exp(log_weights - increment))
    np.testing.assert_allclose(np.asarray(info.mean), mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(info.covariance), covariance, rtol=0, atol=1e-12)
    assert np.all(np.abs(moved - particles) > 0)  # the motion model did move them


# ---------------------------------------------------------------- KLD sampling


@pytest.mark.slow
def test_kld_with_soft_resampling_keeps_a_renormalised_live_prefix():
    resampler = Soft(0.5)
    kld = KLDSampling(min_particles=20)
    pf = particle_filter(NoMotion(), TableSensor(), resampler, 1.0, kld=kld)
    n = 400
    rng = np.random.default_rng(8)
    particles = jnp.asarray(
        np.array([5.25, 2.25, 0.087]) + 0.01 * rng.normal(size=(n, 3)), jnp.float32
    )  # inside one KLD bin: the live count is min_particles
    log_likelihood = jnp.asarray(rng.normal(size=n), jnp.float32)
    state = pf.init(KEY, particles)
    key = jax.random.key(3)
    new_state, info = jax.jit(pf.step)(key, state, None, log_likelihood)

    @jax.jit
    def by_hand(key):  # soft resampling and the random order of the step
        _, key_resample, _, key_order = jax.random.split(key, 4)
        log_weights, _ = filters.resampling.normalize_log_weights(
            state.log_weights + log_likelihood
        )
        resampled = resampler.resample(key_resample, particles, log_weights, n)
        return resampled, jax.random.permutation(key_order, n)

    resampled, order = by_hand(key)
    order = np.asarray(order)
    live = int(info.num_live)
    assert live == 20 and bool(info.resampled)
    carried = np.asarray(resampled.log_weights, np.float64)[order][:live]
    assert np.ptp(carried) > 0.1  # Soft's weights are not uniform
    expected = carried - np.logaddexp.reduce(carried)
    got = np.asarray(new_state.log_weights, np.float64)
    np.testing.assert_allclose(got[:live], expected, rtol=0, atol=1e-5)
    assert np.all(got[live:] == -np.inf)
    np.testing.assert_array_equal(
        np.asarray(info.ancestors), np.asarray(resampled.ancestors)[order]
    )
    np.testing.assert_array_equal(
        np.asarray(new_state.particles), np.asarray(resampled.particles)[order]
    )


@pytest.mark.slow
def test_augmented_mcl_runs_in_float64():
    from jaxloc.filters import AugmentedMCL

    data = np.zeros((40, 200), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    with jax.enable_x64(True):
        grid = maps.OccupancyGrid.create(data, 0.1)
        pf = particle_filter(NoMotion(), TableSensor(), "systematic", 0.5, recovery=AugmentedMCL())
        particles = jnp.tile(jnp.array([[5.0, 2.0, 0.0]], jnp.float64), (N, 1))
        observations = jnp.zeros((T, N), jnp.float64)
        state = pf.init(KEY, particles)
        final, _, _ = filters.run(pf, jax.random.key(4), state, jnp.zeros((T, 3)), observations,
                                  grid)  # fmt: skip
        assert final.recovery.log_w_slow.dtype == jnp.float64
