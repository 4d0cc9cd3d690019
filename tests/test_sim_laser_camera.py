"""jaxloc.sim corridor drives and the laser + camera rig: the drives against their
definition, the rig against direct calls of the library functions it chains and against
the corridor's known geometry, and the displacement trial against the true displacements
(textured walls) and the matcher's refusal (plain walls)."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import sim
from jaxloc.features import to_gray
from jaxloc.sensors import WallWindow, observe_wall_texture, texture_strips

LENGTH, WIDTH = 8.0, 2.0
WINDOW = WallWindow(width_m=1.6, num_columns=32)


@pytest.mark.slow
def test_weaving_drive_follows_its_waypoints_at_constant_speed():
    poses = np.asarray(sim.weaving_drive(1.5, 4.3, (0.6, 1.4), num_weaves=1, speed=0.5, dt=0.4))
    leg = math.hypot(1.4, 0.4)  # waypoints (1.5, 1.0) -> (2.9, 1.4) -> (4.3, 1.0)
    assert poses.shape == (math.ceil(2 * leg / 0.2) + 1, 3)
    np.testing.assert_allclose(poses[0, :2], [1.5, 1.0], atol=1e-6)
    np.testing.assert_allclose(poses[-1, :2], [4.3, 1.0], atol=1e-5)
    steps = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
    # 0.2 m per step, except across the corner and the last (partial) step.
    assert np.all(steps <= 0.2 + 1e-5) and np.sum(np.abs(steps - 0.2) > 1e-4) <= 2
    np.testing.assert_allclose(poses[1, 2], math.atan2(0.4, 1.4), atol=1e-5)
    weaving = np.asarray(sim.weaving_drive(1.5, 25.5, (0.6, 1.4), num_weaves=4))
    assert weaving[:, 1].min() == pytest.approx(0.6, abs=0.05)
    assert weaving[:, 1].max() == pytest.approx(1.4, abs=0.05)


def test_centre_line_poses():
    poses = np.asarray(sim.centre_line_poses(LENGTH, WIDTH, 0.5))
    expected = [[0.25 + 0.5 * i, 1.0, 0.0] for i in range(16)]
    np.testing.assert_array_equal(poses, np.asarray(expected, np.float32))


@pytest.fixture(scope="module")
def corridor():
    scene = sim.corridor_world(jax.random.key(1), length=LENGTH, width=WIDTH)
    grid = sim.corridor_grid(LENGTH, WIDTH, 0.02, margin=0.2)
    rig = sim.LaserCameraRig.create(
        scene.world, grid, num_beams=121, image_height=24, image_width=256, max_range=4.0
    )
    xs = np.linspace(1.0, 7.0, 16)
    ys = np.where(np.arange(16) % 2 == 0, 0.5, 1.2)
    poses = jnp.asarray(np.stack([xs, ys, np.zeros(16)], 1), jnp.float32)  # 16: one compile
    return scene, rig, poses


@pytest.mark.slow
def test_noise_free_panoramas_are_the_grey_renders(corridor):
    scene, rig, poses = corridor
    images = rig.panoramas(jax.random.key(0), poses)
    assert images.shape == (16, 24, 256)
    assert float(images.min()) >= 0.0 and float(images.max()) <= 1.0
    clean = dataclasses.replace(rig, noise_std=0.0).panoramas(jax.random.key(0), poses)
    renders = sim.render_panoramas(scene.world, poses, height=24, width=256)
    np.testing.assert_allclose(clean, jax.vmap(to_gray)(renders), atol=1e-6)
    assert 0.005 < float(jnp.std(images - clean)) < 0.03  # noise_std = 0.02, clipped


@pytest.mark.slow
def test_wall_lines_find_both_long_walls(corridor):
    _, rig, poses = corridor
    lines = rig.wall_lines(jax.random.key(2), poses)
    assert lines.angle.shape == (16, rig.max_lines)
    for index, (_, y, _) in enumerate(np.asarray(poses)):
        for angle, distance in ((-0.5 * math.pi, y), (0.5 * math.pi, WIDTH - y)):
            gap = np.abs(np.angle(np.exp(1j * (np.asarray(lines.angle[index]) - angle))))
            near = np.asarray(lines.valid[index]) & (gap < math.radians(2.0))
            assert near.any(), (index, angle)
            offsets = np.asarray(lines.offset[index])[near]
            assert np.min(np.abs(offsets - distance)) < 0.02


@pytest.mark.slow
def test_observe_and_texture_map_chain_the_library_functions(corridor):
    scene, rig, poses = corridor
    key = jax.random.key(3)
    z = rig.observe(key, poses, WINDOW, num_texture_walls=2, max_texture_distance=2.5)
    key_panorama, key_scan = jax.random.split(key)
    images = rig.panoramas(key_panorama, poses)
    lines = rig.wall_lines(key_scan, poses)
    for t in (0, 7):
        reference = observe_wall_texture(
            images[t], lines.angle[t], lines.offset[t], lines.valid[t], WINDOW, 2, 2.5
        )
        np.testing.assert_allclose(z.features[t], reference.features, atol=1e-5)
        np.testing.assert_array_equal(z.texture_valid[t], reference.texture_valid)
    mapping = sim.centre_line_poses(LENGTH, WIDTH, 0.5)
    walls = np.asarray(scene.world.segments[:4])
    world = rig.texture_map(jax.random.key(4), mapping, walls, WINDOW)
    reference = texture_strips(rig.panoramas(jax.random.key(4), mapping), mapping, walls, WINDOW)
    np.testing.assert_array_equal(world.strip, reference.strip)
    assert world.strip.shape[2] == math.ceil(LENGTH / WINDOW.spacing)


@pytest.mark.slow
def test_displacement_trial_recovers_the_displacement_on_textured_walls(corridor):
    _, rig, _ = corridor
    trial = sim.displacement_trial(
        jax.random.key(5), rig, 1.0, LENGTH, num_pairs=8, max_displacement=0.3,
        window=WINDOW, max_shift=8,
    )  # fmt: skip
    assert trial.poses.shape == (16, 3) and trial.error.shape == (8,)
    poses = np.asarray(trial.poses)
    np.testing.assert_allclose(poses[8:, 0] - poses[:8, 0], trial.displacement, atol=1e-6)
    np.testing.assert_allclose(poses[:, 1], 1.0)
    assert np.all(np.abs(np.asarray(trial.displacement)) <= 0.3)
    assert bool(jnp.all(trial.line_found))
    accepted = np.asarray(trial.accepted)
    assert accepted.mean() >= 0.5
    assert np.max(np.abs(np.asarray(trial.error)[accepted])) < 0.1


@pytest.mark.slow
def test_displacement_trial_refuses_on_plain_walls(corridor):
    _, rig, _ = corridor
    plain = sim.corridor_world(jax.random.key(1), length=LENGTH, width=WIDTH, contrast=0.0)
    rig = dataclasses.replace(rig, world=plain.world)
    trial = sim.displacement_trial(
        jax.random.key(5), rig, 1.0, LENGTH, num_pairs=8, max_displacement=0.3,
        window=WINDOW, max_shift=8,
    )  # fmt: skip
    assert float(jnp.mean(trial.accepted)) < 0.5
    assert bool(jnp.all(trial.line_found))  # the laser still sees the wall


def test_rig_create_checks_the_laser_values():
    scene = sim.corridor_world(jax.random.key(1), length=LENGTH, width=WIDTH)
    grid = sim.corridor_grid(LENGTH, WIDTH, 0.05)
    with pytest.raises(ValueError, match="max_range"):
        sim.LaserCameraRig.create(scene.world, grid, max_range=-1.0)
