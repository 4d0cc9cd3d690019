"""Simulation: worlds under vmap, tours in free space, odometry and scan statistics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import geometry, maps, sim
from jaxloc.motion import OdometryMotionModel, decompose_odometry
from jaxloc.sensors import BeamModel

SIZES = dict(rooms_per_side=2, resolution=0.1)


@pytest.fixture(scope="module")
def worlds():
    make = jax.jit(jax.vmap(lambda k: sim.indoor_world(k, **SIZES)))
    return make(jax.random.split(jax.random.key(0), 3))


@pytest.mark.slow
def test_worlds_differ_by_key_and_single_equals_batched(worlds):
    data = np.asarray(worlds.grid.data)
    assert data.shape[0] == 3 and not np.array_equal(data[0], data[1])
    single = jax.jit(lambda k: sim.indoor_world(k, **SIZES))(
        jax.random.split(jax.random.key(0), 3)[1]
    )
    np.testing.assert_array_equal(np.asarray(single.grid.data), data[1])
    # The distance field of the vmapped construction is the exact one.
    from scipy import ndimage

    expected = np.minimum(
        ndimage.distance_transform_edt(data[2] != 100) * 0.1, single.grid.max_distance
    )
    np.testing.assert_allclose(np.asarray(worlds.grid.distance[2]), expected, atol=1e-4)


@pytest.mark.slow
def test_tours_stay_in_free_space(worlds):
    trajectory = jax.jit(sim.waypoint_trajectory, static_argnums=1)
    for b in range(3):
        waypoints = worlds.waypoints[b]
        grid = jax.tree_util.tree_map(lambda x, b=b: x[b], worlds.grid)
        length = float(jnp.sum(jnp.linalg.norm(jnp.diff(waypoints, axis=0), axis=1)))
        poses = trajectory(waypoints, int(length / 0.05) + 2, speed=0.5, dt=0.1)
        assert bool(jnp.all(maps.is_free(grid, poses[:, :2])))
        assert float(jnp.min(maps.lookup_distance(grid, poses[:, :2]))) >= 0.3
        # Constant speed: consecutive positions are speed * dt apart (or 0 at the end).
        steps = np.linalg.norm(np.diff(np.asarray(poses[:, :2]), axis=0), axis=1)
        assert np.all(steps <= 0.05 + 1e-4)


@pytest.mark.slow
def test_noisy_odometry_has_the_model_statistics():
    model = OdometryMotionModel.create(alphas=(0.05, 0.05, 0.05, 0.05))
    poses = jnp.stack([jnp.arange(20001) * 0.1, jnp.zeros(20001), jnp.zeros(20001)], axis=1)
    noisy = sim.noisy_odometry(jax.random.key(1), poses, model)
    true = sim.true_increments(poses)
    assert bool(jnp.all(noisy[0] == 0))
    rot1, trans, rot2 = decompose_odometry(true[1])
    stds = model.noise_std(rot1, trans, rot2)
    heading_change = np.asarray(geometry.wrap_angle(noisy[1:, 2]))
    # dtheta = rot1_hat + rot2_hat: variance s_rot1^2 + s_rot2^2.
    expected = float(jnp.sqrt(stds[0] ** 2 + stds[2] ** 2))
    assert abs(heading_change.std() / expected - 1) < 0.03


@pytest.mark.slow
def test_scans_follow_the_ray_cast_for_a_pure_hit_model(worlds):
    grid = jax.tree_util.tree_map(lambda x: x[0], worlds.grid)
    model = BeamModel.create(
        z_hit=1.0, z_short=0.0, z_max=0.0, z_rand=0.0, sigma_hit=0.01, max_range=15.0
    )
    poses = jnp.array([[2.0, 4.5, 0.0], [6.0, 4.0, 1.0]])
    angles = sim.laser_beam_angles(91)
    ranges = sim.simulate_scans(jax.random.key(2), poses, grid, angles, model)
    expected = maps.raycast(grid, poses, angles, 15.0)
    residual = np.asarray(ranges - expected)
    finite = np.isfinite(residual)
    assert finite.mean() > 0.9
    assert abs(residual[finite].std() - 0.01) < 0.003


def test_corridor_grid_frees_the_rectangle():
    grid = sim.corridor_grid(3.0, 1.0, 0.1, margin=0.2)
    occupied = np.asarray(grid.occupied)
    assert occupied.shape == (14, 34)  # (1 + 0.4) / 0.1 rows, (3 + 0.4) / 0.1 columns
    # Cell centres at -0.15, -0.05, 0.05, ...: columns 2..31 and rows 2..11 are free.
    assert not occupied[2:12, 2:32].any()
    assert occupied[:2].all() and occupied[12:].all()
    assert occupied[:, :2].all() and occupied[:, 32:].all()
    with pytest.raises(ValueError, match="corridor_grid"):
        sim.corridor_grid(3.0, 0.0, 0.1)


@pytest.mark.parametrize(
    "options, message",
    [
        ({"rooms_per_side": 0}, "rooms_per_side must be an integer >= 1, got 0"),
        ({"resolution": 0.0}, "resolution must be a positive number, got 0.0"),
        ({"wall_thickness": -0.1}, "wall_thickness must be a non-negative number, got -0.1"),
        (
            {"neighbour_door_probability": 1.5},
            r"neighbour_door_probability must be a number in \[0, 1\], got 1.5",
        ),
        ({"room_width": 1.5}, "room_width must be > door_width \\+ 0.6 = 1.6 m"),
    ],
)
def test_indoor_world_rejects_bad_sizes(options, message):
    with pytest.raises(ValueError, match=message):
        sim.indoor_world(jax.random.key(0), **options)
