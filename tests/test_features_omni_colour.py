"""Colour histograms of masked omni images (jaxloc.features.omni_colour) against NumPy
counts of the same 8-bit pixels, the mask against the circles it is made of, and the
batched form against single calls."""

import jax
import numpy as np
import pytest

from jaxloc import features, sim
from jaxloc.vision import OmniCamera, panorama_to_omni_uint8, superstructure_bitmap


@pytest.fixture(scope="module")
def camera():
    return OmniCamera.create(
        cx=23.5,
        cy=23.5,
        inner_radius=3.0,
        outer_radius=23.0,
        image_height=48,
        image_width=48,
        panorama_height=12,
        panorama_width=64,
    )


@pytest.fixture(scope="module")
def panoramas():
    scene = sim.building_world(jax.random.key(0), num_regions=2, regions_per_row=2)
    poses, _ = sim.sample_region_poses(jax.random.key(1), scene, 3, 1.0)
    return sim.render_panoramas(scene.world, poses, height=12, width=64)


def test_elevation_radius_is_linear_between_the_circles():
    args = (3.0, 23.0, 60.0, 15.0)
    assert features.elevation_radius(60.0, *args) == 3.0
    assert features.elevation_radius(-15.0, *args) == 23.0
    assert features.elevation_radius(22.5, *args) == pytest.approx(13.0)


def test_mask_is_the_annulus_off_the_superstructure(camera):
    wedges = superstructure_bitmap(camera, [(180.0, 20.0)])
    mask = features.omni_mask(camera, wedges, inner_radius=10.0)
    y, x = np.mgrid[0:48, 0:48]
    r = np.hypot(x - 23.5, y - 23.5)
    inside = (r <= 23.0) & (r >= 10.0)
    assert not np.any(mask & ~inside) and not np.any(mask & wedges)
    assert np.all(mask[(r <= 22.0) & (r >= 11.0) & ~wedges])
    # A smaller inner radius than the camera's keeps the camera's.
    small = features.omni_mask(camera, None, inner_radius=1.0)
    np.testing.assert_array_equal(small, features.omni_mask(camera))


@pytest.mark.slow
def test_histograms_count_the_masked_bytes(camera, panoramas):
    mask = features.omni_mask(camera, inner_radius=8.0)
    raw, chromaticity = features.omni_colour_histograms(panoramas[0], camera, mask, 16)
    image = np.asarray(panorama_to_omni_uint8(panoramas[0], camera)).astype(np.int64)
    pixels = image[mask]
    for band in range(3):
        counts = np.bincount(pixels[:, band] * 16 // 256, minlength=16)
        np.testing.assert_allclose(np.asarray(raw[band]), counts / counts.sum(), atol=1e-6)
    total = pixels.sum(axis=1, keepdims=True)
    ratio = np.where(total > 0, pixels / np.maximum(total, 1), 1.0 / 3.0)
    for band in range(3):
        levels = np.minimum(np.floor(ratio[:, band] * 16), 15).astype(int)
        counts = np.bincount(levels, minlength=16)
        np.testing.assert_allclose(np.asarray(chromaticity[band]), counts / counts.sum(), atol=1e-6)


@pytest.mark.slow
def test_batched_features_equal_single_calls(camera, panoramas):
    mask = features.omni_mask(camera)
    raw, chromaticity = features.omni_colour_features(panoramas, camera, mask, 32, batch_size=4)
    assert raw.shape == chromaticity.shape == (panoramas.shape[0], 3, 32)
    one = features.omni_colour_histograms(panoramas[5], camera, mask, 32)
    np.testing.assert_allclose(np.asarray(raw[5]), np.asarray(one[0]), atol=1e-7)
    np.testing.assert_allclose(np.asarray(chromaticity[5]), np.asarray(one[1]), atol=1e-7)
    np.testing.assert_allclose(np.asarray(raw.sum(-1)), 1.0, rtol=1e-5)
