"""Map and query views of a panorama scene (jaxloc.sim.views): poses per region, the sun
turned, views seen again; checked against the panorama functions composed by hand, the
identity cases, and the batched forms against per-view loops."""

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
    return sim.building_world(
        jax.random.key(0),
        num_regions=2,
        regions_per_row=2,
        region_size=20.0,
        buildings_per_region=2,
    )


@pytest.fixture(scope="module")
def panoramas(scene):
    poses, _ = sim.sample_region_poses(jax.random.key(1), scene, 5, 1.0)
    return sim.render_panoramas(scene.world, poses, height=12, width=48)  # [10, 12, 48, 3]


def test_region_poses_lie_in_their_regions(scene):
    poses, regions = sim.sample_region_poses(jax.random.key(2), scene, 7, 1.0)
    assert poses.shape == (14, 3) and regions.tolist() == [0] * 7 + [1] * 7
    np.testing.assert_array_equal(np.asarray(sim.region_of(scene, poses[:, :2])), regions)
    assert np.all(np.asarray(sim.free_space_mask(scene, poses[:, :2], 1.0)))
    headings = np.asarray(poses[:, 2])
    assert np.all((headings >= 0) & (headings < 2 * math.pi))
    with pytest.raises(ValueError, match="no free position"):
        sim.sample_region_poses(jax.random.key(2), scene, 3, 50.0)


def test_turn_sun_rotates_only_the_sun(scene):
    world = scene.world.replace(sun_direction=jnp.array([1.0, 0.0]))
    turned = sim.turn_sun(world, 90.0)
    np.testing.assert_allclose(np.asarray(turned.sun_direction), [0.0, 1.0], atol=1e-7)
    back = sim.turn_sun(sim.turn_sun(world, 120.0), -120.0)
    np.testing.assert_allclose(np.asarray(back.sun_direction), [1.0, 0.0], atol=1e-6)
    np.testing.assert_array_equal(np.asarray(turned.segments), np.asarray(world.segments))


@pytest.mark.slow
def test_revisit_view_composes_lighting_people_and_noise(panoramas):
    panorama, key = panoramas[0], jax.random.key(4)
    condition = sim.sample_lighting(jax.random.key(5), 0.8)
    view = sim.revisit_view(key, panorama, condition, 0.25, 0.02, num_shadows=2)
    k_light, k_people, k_noise = jax.random.split(key, 3)
    expected = sim.apply_lighting(k_light, panorama, *condition, num_shadows=2)
    expected = sim.add_noise(k_noise, sim.occlude(k_people, expected, 0.25)[0], 0.02)
    np.testing.assert_allclose(np.asarray(view), np.asarray(expected), atol=1e-6)
    neutral = sim.LightingCondition(jnp.float32(1.0), jnp.ones(3), jnp.float32(0.0))
    unchanged = sim.revisit_view(key, panorama, neutral, 0.0, 0.0)
    np.testing.assert_allclose(np.asarray(unchanged), np.asarray(panorama), atol=1e-6)


def test_random_revisit_view_draws_and_reports(panoramas):
    panorama, key = panoramas[1], jax.random.key(6)
    calm = sim.random_revisit_view(key, panorama, 0.0, False, 0.0, (0.1, 0.2), 0.0)
    np.testing.assert_allclose(np.asarray(calm.image), np.asarray(panorama), atol=1e-6)
    assert float(calm.hidden_fraction) == 0.0 and float(calm.condition.gain) == 1.0
    crowded = sim.random_revisit_view(key, panorama, 1.0, True, 1.0, (0.5, 0.5), 0.01)
    assert abs(float(crowded.hidden_fraction) - 0.5) <= 1.0 / 24 + 1e-6  # within half a strip
    no_cast = sim.random_revisit_view(key, panorama, 1.0, False, 1.0, (0.5, 0.5), 0.01)
    np.testing.assert_array_equal(np.asarray(no_cast.condition.cast), np.ones(3))
    # Paired: the same key draws the same gain and the same people whatever the cast.
    assert float(no_cast.condition.gain) == float(crowded.condition.gain)
    assert float(no_cast.hidden_fraction) == float(crowded.hidden_fraction)


@pytest.mark.slow
def test_batched_views_equal_per_view_calls(panoramas):
    key = jax.random.key(8)
    keys = jax.random.split(key, panoramas.shape[0])
    views = sim.random_revisit_views(key, panoramas, 1.0, True, 0.5, (0.1, 0.3), 0.01, 2, 4)
    for index in (0, 9):
        one = sim.random_revisit_view(
            keys[index], panoramas[index], 1.0, True, 0.5, (0.1, 0.3), 0.01
        )
        np.testing.assert_allclose(np.asarray(views.image[index]), np.asarray(one.image), atol=1e-6)
        assert float(views.hidden_fraction[index]) == float(one.hidden_fraction)
    noisy = sim.noisy_views(key, panoramas, 0.05, batch_size=3)
    expected = sim.add_noise(keys[5], panoramas[5], 0.05)
    np.testing.assert_allclose(np.asarray(noisy[5]), np.asarray(expected), atol=1e-6)
    summary = sim.revisit_summary(views)
    gain = np.asarray(views.condition.gain)
    assert summary["gain_range"] == [float(gain.min()), float(gain.max())]
    hidden = np.asarray(views.hidden_fraction)
    assert summary["queries_with_people"] == float(np.mean(hidden > 0))


@pytest.mark.slow
def test_revisit_features_equal_the_per_frame_pipeline(panoramas):
    drives = panoramas.reshape(2, 5, 12, 48, 3)
    keys = jax.random.split(jax.random.key(9), (2, 5))
    conditions = jax.vmap(lambda k: sim.sample_lighting(k, 0.6))(
        jax.random.split(jax.random.key(3), 2)
    )
    feature = functools.partial(column_histograms, bins=8)
    found = sim.revisit_features(
        keys, drives, conditions, jnp.array([0.0, 0.5]), 0.01, feature, 2, 3
    )
    assert found.shape == (2, 5, 48, 8)
    for b, t in ((0, 0), (1, 4)):
        condition = jax.tree_util.tree_map(lambda x, b=b: x[b], conditions)
        view = sim.revisit_view(keys[b, t], drives[b, t], condition, [0.0, 0.5][b], 0.01, 2)
        np.testing.assert_allclose(
            np.asarray(found[b, t]), np.asarray(feature(view)), rtol=1e-5, atol=1e-6
        )
    # The chunk size changes nothing.
    again = sim.revisit_features(
        keys, drives, conditions, jnp.array([0.0, 0.5]), 0.01, feature, 2, 7
    )
    np.testing.assert_array_equal(np.asarray(again), np.asarray(found))
