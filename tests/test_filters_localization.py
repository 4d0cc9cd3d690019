"""jaxloc.filters.run_tracking and run_global_localization: equal to a step-by-step loop of
the filter with the documented keys (whatever chunk_size), the global runs start on free
cells and differ, a tracked run follows an accurate position sensor, and bad counts,
spreads and start poses raise one-line errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import filters, maps, sim
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import LinearGaussianSensor

T, N, STD = 9, 128, (0.2, 0.2, 0.05)


def drive():
    """A straight drive along a 10 x 4 m room: truth [T, 3], increments [T, 3], positions [T, 2]."""
    truth = np.stack([np.array([1.0 + 0.4 * t, 2.0, 0.0]) for t in range(T)])
    increments = np.tile([0.4, 0.0, 0.0], (T, 1))
    observations = truth[:, :2] + np.random.default_rng(0).normal(0.0, 0.05, (T, 2))
    return tuple(jnp.asarray(x, jnp.float32) for x in (truth, increments, observations))


def make_filter():
    motion = OdometryMotionModel.create(alphas=(0.01, 0.01, 0.01, 0.01))
    position = LinearGaussianSensor.create(jnp.eye(2, 3), noise_std=0.1)  # z = (x, y) + noise
    return filters.particle_filter(motion, position, "systematic", 0.5)


def loop(pf, key, state, increments, observations, world):
    """The reference: the filter's step, one call per step, key t = split(key, T)[t]."""
    means, step = [], jax.jit(pf.step)
    for t, step_key in enumerate(jax.random.split(key, T)):
        state, info = step(step_key, state, increments[t], observations[t], world)
        means.append(info.mean)
    return state, jnp.stack(means)


@pytest.mark.slow
def test_run_tracking_equals_the_step_loop_and_follows_the_sensor():
    truth, increments, observations = drive()
    pf, key = make_filter(), jax.random.key(4)
    tracked = filters.run_tracking(
        pf, key, truth[0], N, STD, increments, observations, None, chunk_size=4, progress=False
    )
    key_init, key_run = jax.random.split(key)
    particles = filters.gaussian_pose_particles(key_init, truth[0], N, STD)
    state, means = loop(pf, key_run, pf.init(key_init, particles), increments, observations, None)
    np.testing.assert_allclose(tracked.infos.mean, means, atol=1e-5)
    np.testing.assert_allclose(tracked.state.particles, state.particles, atol=1e-5)
    assert np.max(np.linalg.norm(tracked.infos.mean[:, :2] - truth[:, :2], axis=1)) < 0.15
    whole = filters.run_tracking(
        pf, key, truth[0], N, STD, increments, observations, None, chunk_size=T, progress=False
    )
    np.testing.assert_array_equal(whole.infos.mean, tracked.infos.mean)


@pytest.mark.slow
def test_run_global_localization_equals_the_per_member_loop():
    truth, increments, observations = drive()
    grid = sim.corridor_grid(10.0, 4.0, 0.1)
    pf, key, runs = make_filter(), jax.random.key(5), 3
    found = filters.run_global_localization(
        pf, key, runs, N, increments, observations, grid, chunk_size=5, progress=False
    )
    assert found.infos.mean.shape == (T, runs, 3)
    key_init, key_run = jax.random.split(key)
    step_keys, step = jax.random.split(key_run, T), jax.jit(pf.step)
    for b, init_key in enumerate(jax.random.split(key_init, runs)):
        particles = maps.sample_free_poses(init_key, grid, N)
        assert bool(jnp.all(maps.is_free(grid, particles[:, :2])))
        state = pf.init(init_key, particles)
        for t in range(T):
            member_key = jax.random.split(step_keys[t], runs)[b]
            state, info = step(member_key, state, increments[t], observations[t], grid)
            np.testing.assert_allclose(found.infos.mean[t, b], info.mean, atol=1e-4)
        np.testing.assert_allclose(found.state.particles[b], state.particles, atol=1e-4)
    assert len({float(x) for x in found.infos.mean[0, :, 0]}) == runs  # independent members


def test_bad_counts_spreads_and_start_poses_raise_one_line():
    truth, increments, observations = drive()
    pf, key, grid = make_filter(), jax.random.key(0), sim.corridor_grid(10.0, 4.0, 0.1)
    run = dict(progress=False)
    cases = [
        ((truth[0], -1, STD), r"num_particles must be an int >= 1 .*got -1"),
        ((truth[0], 64.0, STD), r"num_particles must be an int >= 1 .*got 64.0"),
        (
            (truth[0], N, (0.2, 0.2)),
            r"init_std must have 3 entries \(m, m, rad\), got \[0.2, 0.2\]",
        ),
        ((truth[0], N, (0.2, -0.2, 0.05)), r"init_std must be finite and >= 0 .*-0.2"),
        ((truth[0], N, "abc"), r"init_std must be 3 numbers"),
        ((truth[0, :2], N, STD), r"start_pose must have shape \[3\] \(x, y, theta\), got \(2,\)"),
    ]
    for (start, count, spread), message in cases:
        with pytest.raises(ValueError, match=message):
            filters.run_tracking(pf, key, start, count, spread, increments, observations, **run)
    with pytest.raises(ValueError, match=r"num_runs must be an int >= 1 .*got 0"):
        filters.run_global_localization(pf, key, 0, N, increments, observations, grid, **run)
    with pytest.raises(ValueError, match=r"num_particles must be an int >= 1 .*got 0"):
        filters.run_global_localization(pf, key, 2, 0, increments, observations, grid, **run)
