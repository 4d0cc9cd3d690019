"""Omnidirectional camera against OpenCV (cv2.remap), NumPy references, finite differences."""

import math

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc.vision import (
    OmniCamera,
    annulus_mask,
    image_mask,
    panorama_bearings,
    panorama_mask,
    panorama_radii,
    panorama_sample_points,
    remap_bilinear,
    rotate_panorama,
    unwarp,
    unwarp_maps,
    warp_to_omni,
)

H, W = 64, 80
HP, WP = 16, 90

unwarp_jit = jax.jit(unwarp)
warp_jit = jax.jit(warp_to_omni)
rotate_jit = jax.jit(rotate_panorama)


def cv2_remap(image, map_x, map_y):
    return cv2.remap(
        np.asarray(image, np.float32),
        map_x,
        map_y,
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )


@pytest.fixture(scope="module")
def camera():
    # Off-integer centre; the outer circle (33.7) leaves the image at the top and bottom.
    return OmniCamera.create(
        cx=39.3,
        cy=31.6,
        inner_radius=7.5,
        outer_radius=33.7,
        image_height=H,
        image_width=W,
        panorama_height=HP,
        panorama_width=WP,
    )


@pytest.fixture(scope="module")
def images():
    rng = np.random.default_rng(0)
    return {
        "grey": rng.random((H, W), dtype=np.float32),
        "rgb": rng.random((H, W, 3), dtype=np.float32),
    }


def smooth_panorama(height=HP, width=WP):
    """A smooth, periodic-in-bearing panorama ``[Hp, Wp]``."""
    phi = 2 * np.pi * np.arange(width) / width
    rows = np.arange(height)[:, None] / height
    return (0.5 + 0.25 * np.sin(phi)[None, :] + 0.1 * np.cos(2 * phi + 0.3)[None, :]) * (
        1.0 - 0.3 * rows
    )


def smooth_image(xp=np, dtype=np.float32):
    y, x = xp.meshgrid(xp.arange(H, dtype=dtype), xp.arange(W, dtype=dtype), indexing="ij")
    return 0.5 + 0.3 * xp.sin(x / 6.0 + 0.4) * xp.cos(y / 9.0) + 0.1 * xp.cos((x + y) / 11.0)


# --------------------------------------------------------------------------- camera


def test_create_stores_float32_fields_and_default_sizes():
    camera = OmniCamera.create(40.0, 32.0, 8.0, 30.0, image_height=H, image_width=W)
    assert camera.panorama_shape == (22, round(2 * math.pi * 30.0))
    assert camera.image_shape == (H, W)
    for field in (camera.cx, camera.cy, camera.inner_radius, camera.outer_radius):
        assert field.dtype == jnp.float32 and field.shape == ()
    leaves = jax.tree_util.tree_leaves(camera)
    assert len(leaves) == 4  # sizes are static


GOOD = dict(cx=40.0, cy=32.0, inner_radius=8.0, outer_radius=30.0, image_height=H, image_width=W)


@pytest.mark.parametrize(
    "override, message",
    [
        (dict(inner_radius=-1.0), "inner_radius must be >= 0"),
        (dict(outer_radius=8.0), "outer_radius must be greater than inner_radius"),
        (dict(outer_radius=-3.0), "outer_radius must be greater"),
        (dict(cx=float("nan")), "cx must be finite"),
        (dict(outer_radius=float("inf")), "outer_radius must be finite"),
        (dict(cy="middle"), "cy must be a number"),
        (dict(cx=80.0), "cx must lie on the image"),
        (dict(cy=-1.0), "cy must lie on the image"),
        (dict(inner_radius=60.0, outer_radius=70.0), "leaves no annulus"),
        (dict(image_height=0), "image_height must be a positive integer"),
        (dict(image_width=80.5), "image_width must be a positive integer"),
        (dict(panorama_width=-4), "panorama_width must be a positive integer"),
        (dict(panorama_height=True), "panorama_height must be a positive integer"),
    ],
)
def test_create_rejects_bad_values(override, message):
    with pytest.raises(ValueError, match=message):
        OmniCamera.create(**{**GOOD, **override})


def test_outer_circle_may_leave_the_image():
    camera = OmniCamera.create(**{**GOOD, "outer_radius": 60.0})
    assert float(camera.outer_radius) == 60.0


def test_bearings_radii_and_maps_match_numpy(camera):
    bearings = np.asarray(panorama_bearings(camera))
    radii = np.asarray(panorama_radii(camera))
    np.testing.assert_allclose(bearings, 2 * np.pi * np.arange(WP) / WP, atol=1e-6)
    step = (33.7 - 7.5) / HP
    np.testing.assert_allclose(radii, 33.7 - (np.arange(HP) + 0.5) * step, atol=1e-5)
    assert radii[0] > radii[-1]  # row 0 is the outer circle
    map_x, map_y = unwarp_maps(camera)
    assert map_x.dtype == np.float32 and map_x.shape == (HP, WP) and map_y.shape == (HP, WP)
    phi = 2 * np.pi * np.arange(WP) / WP
    r = 33.7 - (np.arange(HP) + 0.5) * step
    np.testing.assert_allclose(map_x, 39.3 + r[:, None] * np.cos(phi)[None, :], atol=1e-4)
    np.testing.assert_allclose(map_y, 31.6 - r[:, None] * np.sin(phi)[None, :], atol=1e-4)
    # Column 0 looks forward (+x in the image); 88 degrees later is left (up in the
    # image, y smaller); column Wp / 2 looks backwards (-x).
    assert map_x[0, 0] > 39.3 + 30 and abs(map_y[0, 0] - 31.6) < 1e-4
    assert map_y[0, 22] < 31.6 - 30
    assert map_x[0, WP // 2] < 39.3 - 30 and abs(map_y[0, WP // 2] - 31.6) < 1e-4


# --------------------------------------------------------------------------- unwarp vs OpenCV


def test_remap_bilinear_matches_cv2_including_border(images):
    rng = np.random.default_rng(1)
    map_x = rng.uniform(-2.0, W + 1.0, (20, 30)).astype(np.float32)
    map_y = rng.uniform(-2.0, H + 1.0, (20, 30)).astype(np.float32)
    # Exact integers and half-integers, on and just beyond the border.
    map_x[0, :6] = [-1.0, -0.5, 0.0, W - 1.0, W - 0.5, W]
    map_y[0, :6] = [0.0, H - 1.0, -0.5, H - 0.5, 3.0, H - 1.0]
    for image in images.values():
        got = np.asarray(jax.jit(remap_bilinear)(image, map_x, map_y))
        np.testing.assert_allclose(got, cv2_remap(image, map_x, map_y), atol=1e-5)


@pytest.mark.parametrize("kind", ["grey", "rgb"])
def test_unwarp_matches_cv2_remap(camera, images, kind):
    image = images[kind]
    got = np.asarray(unwarp_jit(image, camera))
    expected = cv2_remap(image, *unwarp_maps(camera))
    assert got.shape == expected.shape == ((HP, WP) if kind == "grey" else (HP, WP, 3))
    assert got.dtype == np.float32
    # Measured max |difference| 1.2e-7 eagerly; 7e-6 under jit, whose fused cos / sin
    # move the sample points by an ulp or so.
    np.testing.assert_allclose(np.asarray(unwarp(image, camera)), expected, atol=1e-6)
    np.testing.assert_allclose(got, expected, atol=1e-4)
    # The samples beyond the top and bottom border really read zero.
    map_x, map_y = unwarp_maps(camera)
    off = (map_y < -1) | (map_y > H)
    assert off.any() and np.all(got[off] == 0)


def test_unwarp_matches_cv2_remap_full_size():
    camera = OmniCamera.create(
        cx=321.4,
        cy=238.7,
        inner_radius=45.0,
        outer_radius=255.0,
        image_height=480,
        image_width=640,
        panorama_height=64,
        panorama_width=360,
    )
    image = np.random.default_rng(2).random((480, 640, 3), dtype=np.float32)
    got = np.asarray(unwarp_jit(image, camera))
    # Measured 5.4e-5 under jit (radii up to 255 px turn an ulp of cos into 1.5e-5 px).
    np.testing.assert_allclose(got, cv2_remap(image, *unwarp_maps(camera)), atol=3e-4)


def test_unwarp_under_vmap_matches_per_image(camera):
    batch = np.random.default_rng(3).random((4, H, W, 3), dtype=np.float32)
    batched = jax.jit(jax.vmap(unwarp, in_axes=(0, None)))(batch, camera)
    assert batched.shape == (4, HP, WP, 3)
    for image, panorama in zip(batch, np.asarray(batched), strict=True):
        np.testing.assert_allclose(panorama, np.asarray(unwarp_jit(image, camera)), atol=1e-6)


def test_uint8_images_are_read_as_fractions(camera):
    image = np.random.default_rng(4).integers(0, 256, (H, W, 3), dtype=np.uint8)
    got = unwarp_jit(image, camera)
    assert got.dtype == jnp.float32
    expected = unwarp_jit(image.astype(np.float32) / 255.0, camera)
    np.testing.assert_allclose(np.asarray(got), np.asarray(expected), atol=1e-6)


# --------------------------------------------------------------------------- gradients


def central_difference(function, value, step):
    return (function(value + step) - function(value - step)) / (2 * step)


@pytest.mark.slow
def test_unwarp_gradient_matches_finite_differences(camera):
    with jax.enable_x64(True):
        camera64 = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float64), camera)
        image = smooth_image(jnp, jnp.float64)
        weights = jnp.asarray(np.random.default_rng(5).normal(size=(HP, WP)))

        @jax.jit
        def loss(image, camera):
            return jnp.sum(weights * unwarp(image, camera))

        grad_image, grad_camera = jax.jit(jax.grad(loss, argnums=(0, 1)))(image, camera64)
        assert grad_image.dtype == jnp.float64
        # The image: unwarp is linear in it, along a random direction.
        direction = jnp.asarray(np.random.default_rng(6).normal(size=(H, W)))
        numeric = central_difference(lambda t: loss(image + t * direction, camera64), 0.0, 1e-3)
        np.testing.assert_allclose(float(jnp.sum(grad_image * direction)), numeric, rtol=1e-9)
        # The camera: each of the centre and the two radii.
        for field in ("cx", "cy", "inner_radius", "outer_radius"):
            value = float(getattr(camera64, field))
            moved = lambda v, field=field: float(loss(image, camera64.replace(**{field: v})))
            numeric = central_difference(moved, value, 1e-6)
            analytic = float(getattr(grad_camera, field))
            assert abs(analytic) > 1e-2, field
            np.testing.assert_allclose(analytic, numeric, rtol=1e-6, err_msg=field)


# --------------------------------------------------------------------------- masks


def numpy_annulus(cx, cy, inner, outer):
    y, x = np.mgrid[0:H, 0:W]
    r2 = (x - cx) ** 2 + (y - cy) ** 2
    return (r2 >= inner**2) & (r2 <= outer**2)


def mast():
    blocked = np.zeros((H, W), bool)
    blocked[:32, 36:43] = True  # a mast, up from the centre
    return blocked


def test_annulus_and_image_masks_match_numpy(camera):
    expected = numpy_annulus(39.3, 31.6, 7.5, 33.7)
    got = np.asarray(annulus_mask(camera))
    assert got.dtype == np.bool_ and got.shape == (H, W)
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(np.asarray(image_mask(camera)), expected)
    np.testing.assert_array_equal(np.asarray(image_mask(camera, mast())), expected & ~mast())


def numpy_panorama_mask(map_x, map_y, valid):
    """Brute force of the documented rule over each sample's positive-weight neighbours."""
    out = np.ones(map_x.shape, bool)
    for i, j in np.ndindex(map_x.shape):
        x, y = float(map_x[i, j]), float(map_y[i, j])
        x0, y0 = math.floor(x), math.floor(y)
        for row, wy in ((y0, 1 - (y - y0)), (y0 + 1, y - y0)):
            for col, wx in ((x0, 1 - (x - x0)), (x0 + 1, x - x0)):
                if wx * wy == 0:
                    continue
                on_image = 0 <= row < H and 0 <= col < W
                if not (on_image and valid[row, col]):
                    out[i, j] = False
    return out


@pytest.mark.parametrize("with_mast", [False, True])
def test_panorama_mask_follows_the_rule(camera, with_mast):
    superstructure = mast() if with_mast else None
    got = np.asarray(panorama_mask(camera, superstructure))
    assert got.dtype == np.bool_ and got.shape == (HP, WP)
    valid = np.asarray(image_mask(camera, superstructure))
    np.testing.assert_array_equal(got, numpy_panorama_mask(*unwarp_maps(camera), valid))
    assert 0 < got.sum() < got.size
    if with_mast:
        # The mast goes straight up in the image: bearing pi / 2 (column 22 is 88 deg).
        assert not got[:, 22].any() and got[:, 0].any()


def test_valid_panorama_pixels_ignore_masked_image_pixels(camera, images):
    image = images["rgb"]
    valid = np.asarray(image_mask(camera, mast()))
    corrupted = np.where(valid[..., None], image, 1e3).astype(np.float32)
    keep = np.asarray(panorama_mask(camera, mast()))
    clean = np.asarray(unwarp_jit(image, camera))
    dirty = np.asarray(unwarp_jit(corrupted, camera))
    np.testing.assert_array_equal(dirty[keep], clean[keep])
    # Every invalid sample whose neighbours are all on the image reads a corrupted pixel
    # (off-image neighbours read 0 whatever the image holds).
    map_x, map_y = unwarp_maps(camera)
    on_image = (map_x >= 0) & (map_x <= W - 1) & (map_y >= 0) & (map_y <= H - 1)
    touched = ~keep & on_image
    assert touched.sum() > 20
    assert np.all(np.abs(dirty[touched] - clean[touched]).max(axis=-1) > 1.0)


def test_masks_reject_bad_superstructure(camera):
    with pytest.raises(ValueError, match="superstructure must be a bool array"):
        image_mask(camera, mast().astype(np.uint8))
    with pytest.raises(ValueError, match=r"superstructure must have the camera's image shape"):
        panorama_mask(camera, np.zeros((H, W + 1), bool))


# --------------------------------------------------------------------------- warp_to_omni


def test_warp_fills_outside_the_annulus(camera):
    panorama = np.random.default_rng(7).random((HP, WP, 3), dtype=np.float32)
    image = np.asarray(warp_jit(panorama, camera, 0.25))
    assert image.shape == (H, W, 3) and image.dtype == np.float32
    outside = ~np.asarray(annulus_mask(camera))
    assert np.all(image[outside] == 0.25)
    assert np.all(np.asarray(warp_jit(panorama, camera))[outside] == 0.0)
    assert image[~outside].min() >= panorama.min() and image[~outside].max() <= panorama.max()


def pixel_polar(cx, cy):
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    return np.hypot(x - cx, cy - y), np.mod(np.arctan2(cy - y, x - cx), 2 * np.pi)


def test_warp_is_exact_for_a_panorama_linear_in_rows(camera):
    panorama = np.repeat((0.2 + 0.05 * np.arange(HP))[:, None], WP, axis=1).astype(np.float32)
    image = np.asarray(warp_jit(panorama, camera))
    radius, _ = pixel_polar(39.3, 31.6)
    v = np.clip((33.7 - radius) * HP / (33.7 - 7.5) - 0.5, 0, HP - 1)
    inside = numpy_annulus(39.3, 31.6, 7.5, 33.7)
    np.testing.assert_allclose(image[inside], (0.2 + 0.05 * v)[inside], atol=2e-5)


def test_warp_wraps_around_in_bearing(camera):
    phi = 2 * np.pi * np.arange(WP) / WP
    panorama = np.repeat(np.sin(phi)[None, :], HP, axis=0).astype(np.float32)
    image = np.asarray(warp_jit(panorama, camera))
    _, bearing = pixel_polar(39.3, 31.6)
    inside = numpy_annulus(39.3, 31.6, 7.5, 33.7)
    # Linear interpolation of sin over 4 degrees errs by at most (2 pi / 90)^2 / 8 = 6.1e-4.
    np.testing.assert_allclose(image[inside], np.sin(bearing)[inside], atol=7e-4)
    # The sector between the last column and 2 pi interpolates towards column 0.
    sector = inside & (bearing > phi[-1])
    assert sector.sum() > 5
    assert np.all(image[sector] <= 0) and np.all(image[sector] > np.sin(phi[-1]) - 1e-6)


def test_unwarp_of_warp_recovers_a_smooth_panorama(camera):
    panorama = smooth_panorama().astype(np.float32)
    recovered = np.asarray(unwarp_jit(warp_jit(panorama, camera), camera))
    valid = np.asarray(panorama_mask(camera))
    error = np.abs(recovered - panorama)[valid]
    # Two bilinear resamplings of a smooth panorama: measured max 2.0e-3, mean 2.3e-4
    # over the 1377 of 1440 valid pixels.
    assert error.max() < 3e-3 and error.mean() < 5e-4
    # Invalid pixels are where the fill leaks in: a bad rule would show up here.
    assert np.abs(recovered - panorama)[~valid].max() > 0.05


def test_warp_gradient_is_finite_at_the_centre_pixel():
    camera = OmniCamera.create(40.0, 32.0, 0.0, 20.0, H, W, HP, WP)
    panorama = jnp.asarray(smooth_panorama(), jnp.float32)
    grad = jax.jit(jax.grad(lambda c: jnp.sum(warp_to_omni(panorama, c))))(camera)
    values = [float(getattr(grad, f)) for f in ("cx", "cy", "inner_radius", "outer_radius")]
    assert all(math.isfinite(v) for v in values) and any(v != 0 for v in values)


def test_warp_gradient_matches_finite_differences(camera):
    with jax.enable_x64(True):
        camera64 = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float64), camera)
        panorama = jnp.asarray(smooth_panorama())
        weights = jnp.asarray(np.random.default_rng(8).normal(size=(H, W)))
        loss = jax.jit(lambda c: jnp.sum(weights * warp_to_omni(panorama, c)))
        grad = jax.jit(jax.grad(loss))(camera64)
        for field in ("cx", "cy", "outer_radius"):
            moved = lambda v, field=field: float(loss(camera64.replace(**{field: v})))
            numeric = central_difference(moved, float(getattr(camera64, field)), 1e-7)
            np.testing.assert_allclose(float(getattr(grad, field)), numeric, rtol=1e-5)


# --------------------------------------------------------------------------- rotation


@pytest.fixture(scope="module")
def random_panorama():
    return np.random.default_rng(9).random((HP, WP, 3), dtype=np.float32)


@pytest.mark.parametrize("columns", [-95, -3, 0, 1, 7, 45, 89, 90, 200])
def test_integer_rotation_is_a_roll(random_panorama, columns):
    angle = np.float32(2 * np.pi * columns / WP)
    expected = np.roll(random_panorama, -columns, axis=1)
    np.testing.assert_array_equal(np.asarray(rotate_jit(random_panorama, angle)), expected)
    # The same angle computed in float32 arithmetic.
    angle32 = jnp.float32(2 * np.pi) * jnp.float32(columns) / jnp.float32(WP)
    np.testing.assert_array_equal(np.asarray(rotate_jit(random_panorama, angle32)), expected)


def test_rotation_moves_a_landmark_the_right_way():
    phi = 2 * np.pi * np.arange(WP) / WP
    landmark = lambda bearing: (
        np.exp(2.0 * (np.cos(phi - bearing) - 1.0))[None, :] * np.ones((HP, 1))
    )
    bearing, turn = 1.0, 0.37  # the robot turns left by 0.37 rad
    rotated = np.asarray(rotate_jit(landmark(bearing).astype(np.float32), turn))
    # After a left turn the landmark is 0.37 rad further right (lower bearing);
    # measured max interpolation error 1.0e-3.
    np.testing.assert_allclose(rotated, landmark(bearing - turn), atol=3e-3)
    assert np.argmax(rotated[0]) == np.argmax(landmark(bearing - turn)[0])


def test_rotation_there_and_back_is_near_identity():
    panorama = smooth_panorama().astype(np.float32)
    angle = 0.2345
    back = rotate_jit(rotate_jit(panorama, angle), -angle)
    # Two linear interpolations of a smooth panorama: measured max error 7.2e-4.
    np.testing.assert_allclose(np.asarray(back), panorama, atol=1e-3)


def test_rotation_gradient_and_vmap():
    with jax.enable_x64(True):
        panorama = jnp.asarray(smooth_panorama())
        weights = jnp.asarray(np.random.default_rng(10).normal(size=(HP, WP)))
        loss = jax.jit(lambda a: jnp.sum(weights * rotate_panorama(panorama, a)))
        grad = jax.jit(jax.grad(loss))
        for angle in (0.3137, -2.01, 7.5):
            numeric = central_difference(lambda a: float(loss(a)), angle, 1e-6)
            np.testing.assert_allclose(float(grad(angle)), numeric, rtol=1e-6)
    angles = jnp.asarray([0.0, 0.1, -1.3], jnp.float32)
    panorama32 = jnp.asarray(smooth_panorama(), jnp.float32)
    batched = jax.vmap(rotate_panorama, in_axes=(None, 0))(panorama32, angles)
    for angle, rotated in zip(angles, batched, strict=True):
        np.testing.assert_allclose(
            np.asarray(rotated), np.asarray(rotate_jit(panorama32, angle)), atol=1e-6
        )


# --------------------------------------------------------------------------- bad input


def test_bad_images_are_rejected(camera):
    good = np.zeros((H, W), np.float32)
    with pytest.raises(ValueError, match=r"image must have shape \[64, 80\]"):
        unwarp(np.zeros((W, H), np.float32), camera)
    with pytest.raises(ValueError, match=r"image must have shape \[H, W\] or \[H, W, C\]"):
        unwarp(np.zeros((2, H, W, 3), np.float32), camera)
    with pytest.raises(ValueError, match="must be floating point.*got dtype int32"):
        unwarp(good.astype(np.int32), camera)
    with pytest.raises(ValueError, match="got dtype bool"):
        unwarp(good.astype(bool), camera)
    # Shapes and dtypes are static, so the same errors come out of jit.
    with pytest.raises(ValueError, match=r"image must have shape \[64, 80\]"):
        unwarp_jit(np.zeros((H, W + 1), np.float32), camera)
    with pytest.raises(ValueError, match=r"panorama must have shape \[16, 90\]"):
        warp_jit(np.zeros((HP, WP + 1), np.float32), camera)
    with pytest.raises(ValueError, match="panorama must be floating point"):
        rotate_panorama(np.zeros((HP, WP), np.int64), 0.1)
    with pytest.raises(ValueError, match="angle must be a scalar"):
        rotate_panorama(np.zeros((HP, WP), np.float32), np.zeros(2))
    with pytest.raises(ValueError, match="map_x and map_y must have the same shape"):
        remap_bilinear(good, np.zeros((3, 4)), np.zeros((4, 3)))


def test_nan_camera_is_rejected_at_the_boundary(camera, images):
    broken = camera.replace(cy=jnp.float32(np.nan))
    for call in (
        lambda: unwarp(images["grey"], broken),
        lambda: unwarp_maps(broken),
        lambda: warp_to_omni(np.zeros((HP, WP), np.float32), broken),
        lambda: panorama_mask(broken),
    ):
        with pytest.raises(ValueError, match="OmniCamera cy must be finite"):
            call()
    with pytest.raises(ValueError, match="camera must be an OmniCamera"):
        unwarp(images["grey"], (39.3, 31.6, 7.5, 33.7))


def test_sample_points_are_traceable(camera):
    map_x, map_y = jax.jit(panorama_sample_points)(camera)
    expected_x, expected_y = unwarp_maps(camera)
    np.testing.assert_allclose(np.asarray(map_x), expected_x, atol=1e-4)
    np.testing.assert_allclose(np.asarray(map_y), expected_y, atol=1e-4)
