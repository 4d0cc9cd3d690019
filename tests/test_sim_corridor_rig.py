"""jaxloc.sim.corridor_rig: the rig's laser grid is the corridor's grid and its wall lines
lie at the corridor's known wall distances; the texture map holds the corridor's four walls
(known start points, directions and lengths) with the long walls recorded along their
length, and equals the rig's own mapping run along the centre line."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import sim
from jaxloc.sensors import WallWindow

LENGTH, WIDTH = 8.0, 2.0
WINDOW = WallWindow(width_m=1.6, num_columns=32)


@pytest.fixture(scope="module")
def rig():
    scene = sim.corridor_world(jax.random.key(1), length=LENGTH, width=WIDTH)
    return sim.corridor_rig(
        scene.world, LENGTH, WIDTH, 0.02, num_beams=121, image_height=24, image_width=256
    )


@pytest.mark.slow
def test_the_laser_casts_in_the_corridor_grid_and_finds_both_long_walls(rig):
    grid = sim.corridor_grid(LENGTH, WIDTH, 0.02, margin=0.2)
    np.testing.assert_array_equal(np.asarray(rig.grid.data), np.asarray(grid.data))
    assert rig.grid.resolution == grid.resolution and rig.beam_angles.shape == (121,)
    xs = np.linspace(1.0, 7.0, 16)
    ys = np.where(np.arange(16) % 2 == 0, 0.5, 1.2)
    poses = jnp.asarray(np.stack([xs, ys, np.zeros(16)], 1), jnp.float32)
    lines = rig.wall_lines(jax.random.key(2), poses)
    for index, y in enumerate(ys):
        for angle, distance in ((-0.5 * math.pi, y), (0.5 * math.pi, WIDTH - y)):
            gap = np.abs(np.angle(np.exp(1j * (np.asarray(lines.angle[index]) - angle))))
            near = np.asarray(lines.valid[index]) & (gap < math.radians(2.0))
            assert np.min(np.abs(np.asarray(lines.offset[index])[near] - distance)) < 0.02


def test_texture_map_holds_the_four_walls_from_a_centre_line_run(rig):
    key = jax.random.key(4)
    world = sim.corridor_texture_map(key, rig, LENGTH, WIDTH, step=0.5, window=WINDOW)
    np.testing.assert_allclose(world.start, [[0, 0], [LENGTH, WIDTH], [LENGTH, 0], [0, WIDTH]])
    np.testing.assert_allclose(world.direction, [[1, 0], [-1, 0], [0, 1], [0, -1]], atol=1e-6)
    np.testing.assert_allclose(world.length, [LENGTH, LENGTH, WIDTH, WIDTH])
    assert world.strip.shape[2] == math.ceil(LENGTH / WINDOW.spacing)
    long_walls = np.asarray(world.strip_valid[:2])
    assert long_walls.mean() > 0.8  # a run along the centre line sees the long walls
    mapping = sim.centre_line_poses(LENGTH, WIDTH, 0.5)
    reference = rig.texture_map(key, mapping, np.asarray(rig.world.segments[:4]), WINDOW)
    np.testing.assert_array_equal(world.strip, reference.strip)
    np.testing.assert_array_equal(world.strip_valid, reference.strip_valid)
