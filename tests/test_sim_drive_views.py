"""jaxloc.sim.render_drive_views against one render per pose, and jaxloc.sim.drive_lighting
against one sample_lighting per drive."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import sim

HEIGHT, WIDTH = 8, 32


@pytest.mark.slow
def test_drive_views_are_one_render_per_pose():
    scene = sim.building_world(jax.random.key(0), region_size=20.0, buildings_per_region=2)
    poses = jnp.asarray(
        [
            [[2.0, 3.0, 0.0], [3.0, 3.0, 0.5], [3.5, 3.0, 0.7]],
            [[4.0, 2.0, 1.0], [4.0, 3.0, 1.5], [4.0, 4.0, 2.0]],
        ]
    )  # [B, T, 3]
    views = sim.render_drive_views(scene.world, poses, HEIGHT, WIDTH, batch_size=4)  # 2 chunks
    assert views.shape == (2, 3, HEIGHT, WIDTH, 3)
    for b in range(2):
        for t in range(3):
            alone = sim.render_panoramas(scene.world, poses[b, t][None], HEIGHT, WIDTH)[0]
            np.testing.assert_allclose(views[b, t], alone, atol=1e-5)
    assert not np.allclose(views[0, 0], views[1, 0])


def test_drive_lighting_is_one_sample_per_drive():
    key = jax.random.key(3)
    conditions = sim.drive_lighting(key, 3, strength=0.5)
    assert conditions.gain.shape == (3,) and conditions.cast.shape == (3, 3)
    for b, drive_key in enumerate(jax.random.split(key, 3)):
        expected = sim.sample_lighting(drive_key, strength=0.5)
        for field, value in zip(conditions, expected, strict=True):
            np.testing.assert_allclose(field[b], value, rtol=1e-6)
    assert len(set(np.asarray(conditions.gain).tolist())) == 3


def test_bad_poses_and_counts_name_the_argument():
    scene = sim.building_world(jax.random.key(0), region_size=20.0, buildings_per_region=2)
    with pytest.raises(ValueError, match=r"^poses must have shape \[\.\.\., 3\] \(x, y, theta\)"):
        sim.render_drive_views(scene.world, jnp.zeros((2, 4, 2)), HEIGHT, WIDTH)
    for num in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match=rf"^num must be an int >= 1 .*, got {num!r}$"):
            sim.drive_lighting(jax.random.key(0), num)
