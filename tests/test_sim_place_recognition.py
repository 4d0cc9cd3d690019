"""Place-recognition studies (jaxloc.sim.place_recognition, jaxloc.sim.omni_rig) and the
region-level table row and figure they feed (jaxloc.metrics.region_recognition_summary,
jaxloc.plotting.plot_region_recognition): each checked against the functions it
composes, called by hand, or against brute force."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import features, metrics, plotting, sim
from jaxloc.vision import OmniCamera, panorama_to_omni_uint8, superstructure_bitmap

RENDER = {"height": 8, "width": 32, "elevation_max_deg": 50.0, "elevation_min_deg": 20.0}
FULL = sim.RevisitChange(
    sun_shift_deg=90.0, lighting_strength=1.0, colour_cast=True, people_rate=0.5
)


@pytest.fixture(scope="module")
def scene():
    return sim.building_world(
        jax.random.key(0), num_regions=2, regions_per_row=2, region_size=20.0,
        buildings_per_region=2,
    )  # fmt: skip


@pytest.fixture(scope="module")
def poses(scene):
    return sim.sample_region_poses(jax.random.key(1), scene, 3, 1.0)[0]  # [6, 3]


def test_revisit_ablation_switches_the_parts_on_one_at_a_time():
    changes = sim.revisit_ablation(FULL, strengths=(0.25, 1.5))
    assert list(changes) == [
        "no_change", "sun_moved", "sun_gain_shadows", "sun_and_lighting", "full",
        "strength_0.25", "strength_1.5",
    ]  # fmt: skip
    as_tuples = {label: tuple(change) for label, change in changes.items()}
    assert as_tuples == {
        "no_change": (0.0, 0.0, False, 0.0),
        "sun_moved": (90.0, 0.0, False, 0.0),
        "sun_gain_shadows": (90.0, 1.0, False, 0.0),
        "sun_and_lighting": (90.0, 1.0, True, 0.0),
        "full": (90.0, 1.0, True, 0.5),
        "strength_0.25": (90.0, 0.25, True, 0.5),
        "strength_1.5": (90.0, 1.5, True, 0.5),
    }
    assert list(sim.revisit_ablation(FULL, parts=False)) == ["full"]
    assert FULL._asdict() == {
        "sun_shift_deg": 90.0, "lighting_strength": 1.0, "colour_cast": True, "people_rate": 0.5,
    }  # fmt: skip


def test_render_views_equals_one_render_of_all_poses(scene, poses):
    # 6 poses in chunks of 4: the last chunk is padded, the result is not.
    chunked = sim.render_views(scene.world, poses, **RENDER, batch_size=4)
    whole = sim.render_panoramas(scene.world, poses, **RENDER)
    assert chunked.shape == (6, 8, 32, 3)
    np.testing.assert_allclose(np.asarray(chunked), np.asarray(whole), atol=1e-6)


@pytest.mark.slow
def test_revisit_query_views_match_the_calls_they_compose(scene, poses):
    key = jax.random.key(3)
    changes = sim.revisit_ablation(FULL, strengths=(0.5,))
    found = dict(
        sim.revisit_query_views(key, scene.world, poses, changes, (0.1, 0.3), 0.01, 2, **RENDER,
                                batch_size=4)
    )  # fmt: skip
    assert list(found) == list(changes)
    for label, change in changes.items():
        panoramas = sim.render_panoramas(sim.turn_sun(scene.world, change.sun_shift_deg), poses,
                                         **RENDER)  # fmt: skip
        keys = jax.random.split(key, poses.shape[0])
        expected = jax.vmap(
            lambda k, p, c=change: sim.random_revisit_view(
                k, p, c.lighting_strength, c.colour_cast, c.people_rate, (0.1, 0.3), 0.01, 2
            )
        )(keys, panoramas)
        np.testing.assert_allclose(
            np.asarray(found[label].image), np.asarray(expected.image), atol=1e-5, err_msg=label
        )
        np.testing.assert_array_equal(
            np.asarray(found[label].hidden_fraction), np.asarray(expected.hidden_fraction)
        )
    # Same key for every change: the draws are paired (the people hidden in "full" and
    # in the sweep's strength are the same, and none without people).
    np.testing.assert_array_equal(
        np.asarray(found["full"].hidden_fraction), np.asarray(found["strength_0.5"].hidden_fraction)
    )
    assert not np.any(np.asarray(found["sun_and_lighting"].hidden_fraction))


@pytest.mark.slow
def test_revisit_query_views_render_each_sun_position_once(scene, poses, monkeypatch):
    from jaxloc.sim import place_recognition

    shifts = []
    render = place_recognition.render_views

    def counting(world, *args):
        shifts.append(np.asarray(world.sun_direction).round(6).tolist())
        return render(world, *args)

    monkeypatch.setattr(place_recognition, "render_views", counting)
    changes = sim.revisit_ablation(FULL)  # sun at 0 deg once, at 90 deg four times
    views = sim.revisit_query_views(jax.random.key(0), scene.world, poses, changes, (0.1, 0.3),
                                    0.01, **RENDER)  # fmt: skip
    assert next(views)[0] == "no_change" and len(shifts) == 1  # made when asked for
    assert [label for label, _ in views] == list(changes)[1:]
    assert len(shifts) == 2 and shifts[0] != shifts[1]


@pytest.mark.slow
def test_revisit_record_lists_settings_and_draws(scene, poses):
    views = sim.random_revisit_views(
        jax.random.key(2), sim.render_panoramas(scene.world, poses, **RENDER), 1.0, True, 0.5,
        (0.1, 0.3), 0.01, 2,
    )  # fmt: skip
    record = sim.revisit_record(FULL, views, (0.1, 0.3), 0.01, 2)
    assert record == {
        **FULL._asdict(), "noise_std": 0.01, "num_shadows": 2, "people_fraction": [0.1, 0.3],
        **sim.revisit_summary(views),
    }  # fmt: skip
    calm = FULL._replace(lighting_strength=0.0)
    assert sim.revisit_record(calm, views, (0.1, 0.3), 0.01, 2)["num_shadows"] == 0


def test_nearest_reference_matches_brute_force():
    rng = np.random.default_rng(0)
    poses = rng.uniform(0.0, 10.0, (40, 3))
    regions = rng.integers(0, 3, 40)
    for _ in range(20):
        pose, region = rng.uniform(0.0, 10.0, 3), int(rng.integers(0, 3))
        index, gap = sim.nearest_reference(poses, regions, pose, region)
        best = min(
            (float(np.hypot(*(poses[i, :2] - pose[:2]))), i)
            for i in range(40)
            if regions[i] == region
        )
        assert regions[index] == region and index == best[1]
        assert gap == pytest.approx(best[0], rel=1e-12)
    with pytest.raises(
        ValueError, match=r"region must be one of the reference regions \[0, 1, 2\], got 5"
    ):
        sim.nearest_reference(poses, regions, poses[0], 5)


@pytest.mark.slow
def test_omni_rig_agrees_with_the_camera_mask_and_renderer(scene, poses):
    wedges = [[180.0, 20.0], [70.0, 4.0]]
    rig = sim.OmniRig.create(32, 15.0, 2.0, 8, 32, 50.0, 20.0, wedges)
    camera = OmniCamera.create(
        cx=15.5, cy=15.5, inner_radius=2.0, outer_radius=15.0, image_height=32, image_width=32,
        panorama_height=8, panorama_width=32,
    )  # fmt: skip
    np.testing.assert_array_equal(rig.superstructure, superstructure_bitmap(camera, wedges))
    assert rig.render_settings == RENDER
    # Elevations fall linearly from +50 deg at the body (r = 2) to -20 deg at the rim (15).
    assert rig.inner_radius(50.0) == 2.0 and rig.inner_radius(-20.0) == 15.0
    assert rig.inner_radius(15.0) == pytest.approx(2.0 + 13.0 * 35.0 / 70.0)
    np.testing.assert_array_equal(rig.mask(), features.omni_mask(camera, rig.superstructure))
    np.testing.assert_array_equal(
        rig.mask(15.0), features.omni_mask(camera, rig.superstructure, rig.inner_radius(15.0))
    )
    # The mask at +15 deg keeps only the ring from radius 8.5 out to 15, off the wedges.
    y, x = np.mgrid[:32, :32]
    ring = (np.hypot(x - 15.5, y - 15.5) > 9.0) & (np.hypot(x - 15.5, y - 15.5) < 14.5)
    assert np.all(rig.mask(15.0)[ring & ~rig.superstructure])
    assert not rig.mask(15.0)[np.hypot(x - 15.5, y - 15.5) < 8.0].any()
    panoramas = rig.render(scene.world, poses, batch_size=4)
    np.testing.assert_allclose(
        np.asarray(panoramas), np.asarray(sim.render_panoramas(scene.world, poses, **RENDER)),
        atol=1e-6,
    )  # fmt: skip
    assert panorama_to_omni_uint8(panoramas[0], rig.camera).shape == (32, 32, 3)
    with pytest.raises(ValueError, match="outer_radius"):
        sim.OmniRig.create(32, 2.0, 5.0, 8, 32)


def test_region_recognition_summary_adds_the_per_region_tables():
    predicted, truth = [0, 1, 1, 2, 2], [0, 1, 0, 2, 1]
    candidates = [[1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 0, 1], [0, 1, 1]]
    row = metrics.region_recognition_summary(jnp.asarray(predicted), candidates, truth, 3)
    assert row == {
        **metrics.region_success_summary(predicted, candidates, truth, 3),
        "per_region_success": [0.5, 0.5, 1.0],
        "confusion": [[1, 1, 0], [0, 1, 1], [0, 0, 1]],
        "worst_region_success": 0.5,
        "best_region_success": 1.0,
        "most_answered_region": 1,  # answered twice, as is region 2: the lower index
        "most_answered_count": 2,
    }
    short = metrics.region_recognition_summary(predicted, candidates, truth, 3, per_region=False)
    assert short == metrics.region_success_summary(predicted, candidates, truth, 3)


def test_plot_region_recognition_draws_every_panel(tmp_path, monkeypatch):
    row = metrics.region_success_summary([0, 1, 1], [[1, 0], [0, 1], [1, 1]], [0, 1, 0], 2)
    groups = {"indoor": {"raw": row, "normalized": row}, "outdoor": {"raw": row, "normalized": row}}
    image, mask = np.full((8, 8, 3), 100, np.uint8), np.ones((8, 8), bool)
    bands = np.full((3, 16), 1.0 / 16)
    figures = []
    save = plotting.save_figure
    monkeypatch.setattr(
        plotting, "save_figure", lambda fig, path: (figures.append(fig), save(fig, path))
    )
    plotting.plot_region_recognition(
        str(tmp_path / "recognition.png"), groups, [(image, "reference"), (image, "query")], mask,
        {"raw": (bands, bands, "bin"), "normalized": (bands, bands, "bin")}, row, 0.1,
        reference={0: (0.78, 0.8)},
    )  # fmt: skip
    with open(tmp_path / "recognition.png", "rb") as handle:
        assert handle.read(8) == b"\x89PNG\r\n\x1a\n"
    axes = figures[0].axes
    assert len(axes[0].patches) == 4  # 2 groups x 2 series
    heights = sorted(patch.get_height() for patch in axes[0].patches)
    assert heights == pytest.approx([row["success"]] * 4)
    assert len(axes[1].images) == 1 and len(axes[2].images) == 1
    assert len(axes[3].lines) == 6 and len(axes[4].lines) == 6
    # Candidate sets of sizes 1, 1, 2: fractions 0, 2/3, 1/3 of the queries.
    assert [patch.get_height() for patch in axes[5].patches] == pytest.approx([0.0, 2 / 3, 1 / 3])
    assert axes[5].get_xlabel() == "regions within 10% of the best (of 2)"
