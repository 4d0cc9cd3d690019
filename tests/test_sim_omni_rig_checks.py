"""jaxloc.sim.OmniRig: create()'s own checks (one-line errors naming the argument) and
noisy_views against the render and camera-noise functions it composes."""

import jax
import numpy as np
import pytest

from jaxloc import sim

RIG = (32, 15.0, 2.0, 8, 32, 50.0, 20.0)  # image, outer, body, panorama, elevations


@pytest.mark.parametrize(
    "image_size, outer_radius, body_radius, wedges, message",
    [
        (32, 15.0, 15.0, [], "body_radius must be < outer_radius (15.0), got 15.0"),
        (32, 16.5, 2.0, [],
         "outer_radius must be <= image_size / 2 = 16.0 (the mirror fits in the image), got 16.5"),
        (32, 15.0, 2.0, [[10.0]],
         "superstructure_wedges[0] must be [bearing_deg, width_deg], got [10.0]"),
        (32, 15.0, 2.0, [[0.0, 5.0], [10.0, 0.0]],
         "superstructure_wedges[1][1] (width_deg) must be a number in (0, 180], got 0.0"),
        (32, 15.0, 2.0, [[-400.0, 5.0]],
         "superstructure_wedges[0][0] (bearing_deg) must be a number in [-360, 360], got -400.0"),
    ],
)  # fmt: skip
def test_create_names_the_bad_argument(image_size, outer_radius, body_radius, wedges, message):
    with pytest.raises(ValueError) as info:
        sim.OmniRig.create(image_size, outer_radius, body_radius, 8, 32, 50.0, 20.0, wedges)
    assert str(info.value) == message


def test_the_limits_themselves_are_allowed():
    rig = sim.OmniRig.create(32, 16.0, 0.0, 8, 32, 50.0, 20.0, [[360.0, 180.0], [-360.0, 1.0]])
    assert rig.outer_radius == 16.0 and rig.superstructure.any()


@pytest.mark.slow
def test_noisy_views_is_render_then_camera_noise():
    scene = sim.building_world(jax.random.key(0), num_regions=2, regions_per_row=2)
    poses = sim.sample_region_poses(jax.random.key(1), scene, 3, 1.0)[0]  # [6, 3]
    rig = sim.OmniRig.create(*RIG)
    key = jax.random.key(2)
    views = rig.noisy_views(key, scene.world, poses, 0.05, batch_size=4)
    panoramas = sim.render_panoramas(scene.world, poses, **rig.render_settings)
    expected = sim.noisy_views(key, panoramas, 0.05, batch_size=6)
    np.testing.assert_allclose(np.asarray(views), np.asarray(expected), atol=1e-6)
    assert views.shape == (6, 8, 32, 3)
    assert 0.02 < float(np.std(np.asarray(views) - np.asarray(panoramas))) < 0.08
    clean = rig.noisy_views(key, scene.world, poses, 0.0, batch_size=4)
    np.testing.assert_allclose(np.asarray(clean), np.asarray(panoramas), atol=1e-6)


@pytest.mark.slow
def test_revisit_views_are_the_query_views_and_their_records():
    scene = sim.building_world(jax.random.key(0), num_regions=2, regions_per_row=2)
    poses = sim.sample_region_poses(jax.random.key(1), scene, 2, 1.0)[0]  # [4, 3]
    rig = sim.OmniRig.create(*RIG)
    full = sim.RevisitChange(90.0, 1.0, True, 0.5)
    changes = sim.revisit_ablation(full, parts=False, strengths=(0.5,))
    key, settings = jax.random.key(3), ((0.05, 0.2), 0.01, 2)
    found = list(rig.revisit_views(key, scene.world, poses, changes, *settings, batch_size=3))
    expected = sim.revisit_query_views(
        key, scene.world, poses, changes, *settings, **rig.render_settings, batch_size=3
    )
    assert [label for label, _, _ in found] == ["full", "strength_0.5"]
    for (label, views, record), (label_by_hand, by_hand) in zip(found, expected, strict=True):
        assert label == label_by_hand
        np.testing.assert_array_equal(np.asarray(views.image), np.asarray(by_hand.image))
        assert record == sim.revisit_record(changes[label], by_hand, *settings)
    assert found[1][2]["lighting_strength"] == 0.5 and found[1][2]["people_fraction"] == [0.05, 0.2]
