"""jaxloc.sim.panorama_surveys: reference poses on the free lattice, the unchanged light as
an identity, and paired occlusion levels against revisit_features level by level."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import sim
from jaxloc.sensors import column_histograms


@pytest.fixture(scope="module")
def scene():
    return sim.building_world(jax.random.key(0), region_size=20.0, buildings_per_region=2)


def identity(view):
    return view


def test_lattice_reference_poses_are_the_free_lattice_at_uniform_headings(scene):
    key = jax.random.key(1)
    poses = np.asarray(sim.lattice_reference_poses(key, scene, 4.0, 0.5))
    np.testing.assert_array_equal(poses[:, :2], sim.free_grid_positions(scene, 4.0, 0.5))
    headings = jax.random.uniform(key, (poses.shape[0], 1), minval=-math.pi, maxval=math.pi)
    np.testing.assert_array_equal(poses[:, 2], np.asarray(headings)[:, 0])
    assert np.all((poses[:, 2] >= -math.pi) & (poses[:, 2] < math.pi))
    with pytest.raises(ValueError, match="spacing"):
        sim.lattice_reference_poses(key, scene, -1.0, 0.5)


@pytest.mark.slow
def test_unchanged_lighting_leaves_a_view_as_it_is(scene):
    condition = sim.unchanged_lighting(4)
    assert condition.gain.shape == (4,) and condition.cast.shape == (4, 3)
    np.testing.assert_array_equal(condition.shadow_strength, np.zeros(4))
    poses = jnp.asarray([[[2.0, 3.0, 0.0], [3.0, 3.0, 0.5]]], jnp.float32)  # [1, 2, 3]
    panoramas = sim.render_panoramas(scene.world, poses[0], 8, 32)[None]
    same = sim.paired_revisit_features(
        jax.random.key(2), panoramas, sim.unchanged_lighting(1), [0.0], 0.0, identity
    )
    np.testing.assert_allclose(same[0], panoramas, atol=1e-6)


@pytest.mark.slow
def test_paired_levels_are_revisit_features_with_the_same_keys(scene):
    poses = jnp.asarray([[[2.0, 3.0, 0.0], [3.0, 3.0, 0.5]], [[4.0, 2.0, 1.0], [4.0, 3.0, 1.5]]])
    panoramas = sim.render_panoramas(scene.world, poses.reshape(-1, 3), 8, 32).reshape(
        2, 2, 8, 32, 3
    )
    conditions = jax.vmap(functools.partial(sim.sample_lighting, strength=0.5))(
        jax.random.split(jax.random.key(3), 2)
    )
    feature = functools.partial(column_histograms, bins=8)
    key, levels = jax.random.key(4), [0.0, jnp.asarray([0.25, 0.5])]
    paired = sim.paired_revisit_features(key, panoramas, conditions, levels, 0.01, feature)
    assert paired.shape == (2, 2, 2, 32, 8)
    keys = jax.random.split(key, (2, 2))
    for index, level in enumerate(levels):
        expected = sim.revisit_features(keys, panoramas, conditions, level, 0.01, feature)
        np.testing.assert_array_equal(paired[index], expected)
    # The levels differ only in the people: no occlusion and 25 % are not the same views.
    assert not np.allclose(paired[0, 0], paired[1, 0])
