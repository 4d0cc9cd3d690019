"""Wall texture matcher: DCT against SciPy, inverse perspective against analytic geometry
and rendered corridors, energies against a NumPy loop, soft-argmin gradients against
finite differences, jit/vmap, and input checks."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.fft

from jaxloc.features import (
    ShiftEnergies,
    WallImage,
    WallMatch,
    dct_features,
    dct_matrix,
    match_displacement,
    shift_energies,
    soft_match_displacement,
    texture_strength,
    to_gray,
    wall_image,
)
from jaxloc.sim import corridor_world, render_panoramas

# Rendered corridor: panoramas and wall windows shared by the rendered tests.
PANORAMA_H, PANORAMA_W = 64, 512
WIDTH_M, COLUMNS, ROWS = 3.2, 64, 16  # 5 cm per column: the 0.3 m step is 6 columns
SPACING = WIDTH_M / COLUMNS
HEIGHT_RANGE = (-0.4, 0.4)
STEP_M = 0.3
FRACTIONAL_STEP_M = 0.325  # 6.5 columns: the worst case for an integer arg-min
DISTANCES = (0.5, 1.0, 1.5)
POSITIONS = (3.0, 4.5, 6.0, 7.5, 9.0)
CONTRASTS = (1.0, 0.5, 0.25, 0.1, 0.0)
MAX_SHIFT = 16
NOISE = 0.02
RIGHT_WALL = -math.pi / 2  # the corridor wall y = 0 is on the right of a robot facing +x


def corridor_poses():
    """``(x, d, 0)``, ``(x + 0.3, d, 0)``, ``(x + 0.325, d, 0)`` for every distance and
    position, ``[D * X, 3, 3]``."""
    poses = [
        [[x, d, 0.0], [x + STEP_M, d, 0.0], [x + FRACTIONAL_STEP_M, d, 0.0]]
        for d in DISTANCES
        for x in POSITIONS
    ]
    return np.asarray(poses, np.float32)


@pytest.fixture(scope="module")
def rendered():
    """Grey panoramas ``{contrast: [D * X, 3, H, W]}`` of one corridor layout."""
    poses = corridor_poses()
    out = {}
    for contrast in CONTRASTS:
        # Same key, same layout: only the features' contrast changes (same shapes, one
        # compilation of the renderer).
        scene = corridor_world(
            jax.random.key(3), length=12.0, plain_length=(0.2, 0.8), camera_height=1.2,
            contrast=contrast,
        )  # fmt: skip
        images = render_panoramas(scene.world, poses.reshape(-1, 3), PANORAMA_H, PANORAMA_W)
        out[contrast] = jax.vmap(to_gray)(images).reshape(poses.shape[:2] + images.shape[1:3])
    return out


@jax.jit
def walls_of(panoramas, distances, centre_m=0.0):
    """Wall images of the right-hand wall for a batch of grey panoramas ``[B, H, W]``."""
    return jax.vmap(
        lambda panorama, distance: wall_image(
            panorama,
            RIGHT_WALL,
            distance,
            WIDTH_M,
            HEIGHT_RANGE,
            COLUMNS,
            ROWS,
            centre_m=centre_m,
        )
    )(panoramas, distances)


@jax.jit
def match_pairs(first, second, log_temperature):
    """Hard and soft matches ``[B]`` of two batches of :class:`WallImage` (one compile)."""

    def one(wall1, wall2):
        features1, features2 = dct_features(wall1.image), dct_features(wall2.image)
        options = dict(
            column_spacing=SPACING, ranges=wall1.ranges, valid1=wall1.column_valid,
            valid2=wall2.column_valid,
        )  # fmt: skip
        hard = match_displacement(features1, features2, MAX_SHIFT, **options)
        soft = soft_match_displacement(features1, features2, MAX_SHIFT, log_temperature, **options)
        return hard, soft, texture_strength(wall1.image, wall1.column_valid)

    return jax.vmap(one)(first, second)


def pair_distances():
    return jnp.asarray(np.repeat(DISTANCES, len(POSITIONS)), jnp.float32)


# --------------------------------------------------------------------------- DCT


@pytest.mark.parametrize(
    ("shape", "num_coefficients"), [((16, 40), 8), ((12, 5, 3), 12), ((7, 9), 1), ((8, 3), 8)]
)
def test_dct_features_match_scipy(shape, num_coefficients):
    image = np.random.default_rng(0).random(shape).astype(np.float32)
    expected = scipy.fft.dct(image.astype(np.float64), type=2, norm="ortho", axis=0)
    got = dct_features(image, num_coefficients)
    assert got.shape == (num_coefficients,) + shape[1:]
    assert got.dtype == jnp.float32
    np.testing.assert_allclose(got, expected[:num_coefficients], atol=1e-5)


def test_dct_features_batched_and_float64():
    images = np.random.default_rng(1).random((5, 16, 20))
    expected = scipy.fft.dct(images, type=2, norm="ortho", axis=1)[:, :8]
    got = jax.jit(jax.vmap(dct_features))(images.astype(np.float32))
    np.testing.assert_allclose(got, expected, atol=1e-5)
    with jax.enable_x64(True):
        got64 = dct_features(jnp.asarray(images[0]))
        assert got64.dtype == jnp.float64
        np.testing.assert_allclose(got64, expected[0], atol=1e-12)


def test_dct_matrix_is_orthonormal():
    matrix = np.asarray(dct_matrix(16, 16), np.float64)
    np.testing.assert_allclose(matrix @ matrix.T, np.eye(16), atol=1e-6)


# --------------------------------------------------------------------------- inverse perspective


def test_wall_image_geometry_on_a_linear_panorama():
    """Bilinear sampling is exact on ``P[i, j] = i + 1000 j``: read back (v, u) and compare
    with the projection ``psi = a + atan(w / d)``, ``beta = atan(h / sqrt(d^2 + w^2))``."""
    height, width = 48, 256
    rows, columns = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    panorama = jnp.asarray(rows + 1000.0 * columns, jnp.float32)
    angle, distance, centre = 2.9, 0.8, 0.2  # columns near W / 2: no wrap-around
    wall = wall_image(
        panorama, angle, distance, 2.0, (-0.9, 0.6), 40, 12, 35.0, 45.0, centre_m=centre
    )
    assert isinstance(wall, WallImage)
    along = centre + (np.arange(40) + 0.5 - 20) * 0.05
    heights = 0.6 - (np.arange(12) + 0.5) * 1.5 / 12
    np.testing.assert_allclose(wall.along, along, atol=1e-6)
    np.testing.assert_allclose(wall.heights, heights, atol=1e-6)
    np.testing.assert_allclose(wall.ranges, np.hypot(distance, along), rtol=1e-6)
    u = (angle + np.arctan(along / distance)) * width / (2 * np.pi)
    beta = np.arctan(heights[:, None] / np.hypot(distance, along)[None, :])
    v = (math.radians(35.0) - beta) * height / math.radians(80.0) - 0.5
    valid = (v >= -0.5) & (v <= height - 0.5)
    np.testing.assert_array_equal(wall.valid, valid)
    assert 0 < valid.sum() < valid.size  # the top rows near the foot point are out of view
    expected = np.clip(v, 0, height - 1) + 1000.0 * u[None, :]
    np.testing.assert_allclose(
        np.where(valid, wall.image, 0), np.where(valid, expected, 0), atol=0.05
    )
    np.testing.assert_array_equal(wall.column_valid, valid.all(axis=0))
    assert np.all(np.asarray(wall.image)[~valid] == 0)


def test_wall_image_wraps_in_bearing_and_follows_rotation():
    """Turning the robot left by ``2 pi k / W`` rolls the panorama by ``-k`` and moves the
    wall normal by ``-2 pi k / W``: the same wall image, across the seam at column 0."""
    rng = np.random.default_rng(2)
    panorama = rng.random((32, 128, 3)).astype(np.float32)
    k = 37
    wall = wall_image(panorama, 0.1, 1.0, 3.0, (-0.5, 0.5), 48, 10)
    turned = wall_image(
        np.roll(panorama, -k, axis=1), 0.1 - 2 * np.pi * k / 128, 1.0, 3.0, (-0.5, 0.5), 48, 10
    )
    assert wall.image.shape == (10, 48, 3)
    np.testing.assert_allclose(wall.image, turned.image, atol=2e-4)
    np.testing.assert_array_equal(wall.valid, turned.valid)
    levels = (panorama * 255).astype(np.uint8)  # uint8 is read as k / 255
    from_uint8 = wall_image(levels, 0.1, 1.0, 3.0, (-0.5, 0.5), 48, 10)
    from_float = wall_image(levels / np.float32(255), 0.1, 1.0, 3.0, (-0.5, 0.5), 48, 10)
    np.testing.assert_allclose(from_uint8.image, from_float.image, atol=1e-6)


@pytest.mark.slow
def test_wall_image_gradients_match_finite_differences():
    """Piecewise-linear in (angle, distance, centre): central differences inside a piece."""
    with jax.enable_x64(True):
        rows, columns = np.meshgrid(np.arange(40), np.arange(160), indexing="ij")
        panorama = jnp.asarray(np.sin(0.3 * rows) * np.cos(0.11 * columns) + 0.02 * columns)

        @jax.jit
        def loss(params, image):
            wall = wall_image(
                image, params[0], params[1], 2.0, (-0.3, 0.3), 24, 8, centre_m=params[2]
            )
            return jnp.sum(jnp.sin(jnp.arange(8.0))[:, None] * wall.image)

        params = jnp.asarray([2.0, 0.9, 0.1])
        grad = jax.grad(loss)(params, panorama)
        eps = 1e-7
        numeric = [
            (loss(params.at[i].add(eps), panorama) - loss(params.at[i].add(-eps), panorama))
            / (2 * eps)
            for i in range(3)
        ]
        np.testing.assert_allclose(grad, numeric, rtol=1e-4, atol=1e-6)
        # Linear in the panorama: the gradient is the transpose of the sampling.
        image_grad = jax.grad(loss, argnums=1)(params, panorama)
        direction = jnp.asarray(np.random.default_rng(3).random(panorama.shape))
        np.testing.assert_allclose(
            jnp.sum(image_grad * direction),
            loss(params, panorama + direction) - loss(params, panorama),
            rtol=1e-9,
        )


@pytest.mark.slow
def test_rendered_wall_images_shift_by_the_step(rendered):
    """Walls seen 0.3 m apart: image 2 equals image 1 moved 6 columns, and a window
    centred 0.3 m back reproduces image 1 pixel for pixel (up to resampling)."""
    pairs = rendered[1.0]
    distances = pair_distances()
    first = walls_of(pairs[:, 0], distances)
    second = walls_of(pairs[:, 1], distances)
    assert bool(jnp.all(first.column_valid)) and bool(jnp.all(second.column_valid))
    columns = round(STEP_M / SPACING)
    moved = np.abs(first.image[:, :, columns:] - second.image[:, :, :-columns]).mean(axis=(1, 2))
    still = np.abs(first.image - second.image).mean(axis=(1, 2))
    assert np.all(moved < 0.02), moved
    assert np.all(moved < 0.25 * still), (moved, still)
    centred = walls_of(pairs[:, 1], distances, centre_m=-STEP_M)
    error = np.abs(first.image - centred.image).mean(axis=(1, 2))
    assert np.all(error < 0.02), error


def test_rendered_displacement_within_one_column(rendered):
    """The matcher recovers the 0.3 m step to within one column at d = 0.5, 1.0, 1.5 m."""
    pairs = rendered[1.0]
    distances = pair_distances()
    first = walls_of(pairs[:, 0], distances)
    second = walls_of(pairs[:, 1], distances)
    hard, soft, _ = match_pairs(first, second, math.log(0.002))
    for match in (hard, soft):
        assert bool(jnp.all(match.valid))
        error = np.abs(np.asarray(match.displacement_m) - STEP_M)
        assert np.all(error < SPACING), error


# --------------------------------------------------------------------------- energies


def brute_force_energies(f1, f2, max_shift, ranges, valid1, valid2, min_overlap):
    f1 = np.moveaxis(np.asarray(f1, np.float64), 1, 0).reshape(f1.shape[1], -1)
    f2 = np.moveaxis(np.asarray(f2, np.float64), 1, 0).reshape(f2.shape[1], -1)
    weights = 1.0 + np.asarray(ranges, np.float64) ** 2
    energies, valid = [], []
    for shift in range(-max_shift, max_shift + 1):
        total = weighted = 0.0
        count = 0
        for i in range(f1.shape[0]):
            j = i + shift
            if 0 <= j < f2.shape[0] and valid1[i] and valid2[j]:
                total += weights[i]
                weighted += weights[i] * np.sum((f1[i] - f2[j]) ** 2)
                count += 1
        ok = count >= min_overlap
        valid.append(ok)
        energies.append(weighted / total if ok else np.inf)
    return np.asarray(energies), np.asarray(valid)


@pytest.mark.parametrize("channels", [None, 2])
def test_shift_energies_match_brute_force(channels):
    rng = np.random.default_rng(4)
    extra = () if channels is None else (channels,)
    f1 = rng.normal(size=(6, 30) + extra).astype(np.float32)
    f2 = rng.normal(size=(6, 26) + extra).astype(np.float32)
    ranges = rng.uniform(0.5, 2.0, 30).astype(np.float32)
    valid1 = rng.random(30) > 0.2
    valid2 = rng.random(26) > 0.4
    result = shift_energies(f1, f2, 10, ranges=ranges, valid1=valid1, valid2=valid2, min_overlap=12)
    assert isinstance(result, ShiftEnergies)
    energies, valid = brute_force_energies(f1, f2, 10, ranges, valid1, valid2, 12)
    assert valid.any() and not valid.all()  # the masks make some shifts invalid
    np.testing.assert_array_equal(result.valid, valid)
    np.testing.assert_allclose(result.energies[valid], energies[valid], rtol=1e-5)
    assert np.all(np.isposinf(result.energies[~valid]))


def test_hard_match_on_shifted_signals():
    """Integer shifts are found exactly; a smooth signal's fractional shift to sub-column."""
    rng = np.random.default_rng(5)
    signal = rng.normal(size=(4, 80)).astype(np.float32)
    first, second = signal[:, 10:60], signal[:, 17:67]
    match = match_displacement(first, second, 12, column_spacing=0.05, refine=False)
    assert isinstance(match, WallMatch) and bool(match.valid)
    assert float(match.shift) == -7.0
    assert float(match.displacement_m) == pytest.approx(0.35, abs=1e-6)
    assert float(match.energy) == pytest.approx(0.0, abs=1e-6)
    # On white noise the energy is a V; the parabola moves the estimate only slightly.
    refined = match_displacement(first, second, 12, column_spacing=0.05)
    assert float(refined.shift) == pytest.approx(-7.0, abs=0.05)
    grid = np.arange(120, dtype=np.float32)
    smooth = np.stack([np.sin(0.21 * (grid + 3.4)), np.cos(0.13 * (grid + 3.4))] * 2)
    base = np.stack([np.sin(0.21 * grid), np.cos(0.13 * grid)] * 2)
    # smooth(g) = base(g + 3.4), so f2(i + x) = f1(i) at x = -3.4.
    smooth_refined = match_displacement(base[:, 20:70], smooth[:, 20:70], 12)  # same shapes:
    coarse = match_displacement(base[:, 20:70], smooth[:, 20:70], 12, refine=False)  # no compile
    assert float(coarse.shift) == -3.0
    assert abs(float(smooth_refined.shift) + 3.4) < 0.05


def test_soft_match_gradients_match_finite_differences():
    with jax.enable_x64(True):
        rng = np.random.default_rng(6)
        f1 = jnp.asarray(rng.normal(size=(5, 24)))
        f2 = jnp.asarray(np.roll(np.asarray(f1), 2, axis=1) + 0.3 * rng.normal(size=(5, 24)))
        ranges = jnp.asarray(rng.uniform(0.5, 1.5, 24))

        @jax.jit
        def shift(f1, f2, log_temperature):
            return soft_match_displacement(
                f1, f2, 4, log_temperature, ranges=ranges, column_spacing=0.05
            ).shift_m

        log_temperature = jnp.asarray(math.log(2.0))
        grads = jax.grad(shift, argnums=(0, 1, 2))(f1, f2, log_temperature)
        eps = 1e-6
        numeric_t = (
            shift(f1, f2, log_temperature + eps) - shift(f1, f2, log_temperature - eps)
        ) / (2 * eps)
        np.testing.assert_allclose(grads[2], numeric_t, rtol=1e-5)
        for index, argument in enumerate((f1, f2)):
            direction = jnp.asarray(rng.normal(size=argument.shape))
            args_plus = [f1, f2]
            args_minus = [f1, f2]
            args_plus[index] = argument + eps * direction
            args_minus[index] = argument - eps * direction
            numeric = (shift(*args_plus, log_temperature) - shift(*args_minus, log_temperature)) / (
                2 * eps
            )
            np.testing.assert_allclose(jnp.sum(grads[index] * direction), numeric, rtol=1e-5)
        # A cold soft-argmin is the hard arg-min.
        cold = soft_match_displacement(f1, f2, 4, math.log(1e-4))
        hard = match_displacement(f1, f2, 4, refine=False)
        assert float(cold.shift) == pytest.approx(float(hard.shift), abs=1e-6)


def test_matchers_under_jit_and_vmap():
    rng = np.random.default_rng(7)
    signal = rng.normal(size=(8, 100)).astype(np.float32)
    offsets = np.array([0, 3, 9, 14])
    firsts = np.stack([signal[:, 20:70]] * 4)
    seconds = np.stack([signal[:, 20 + o : 70 + o] for o in offsets])
    hard = jax.jit(jax.vmap(lambda a, b: match_displacement(a, b, 15, refine=False)))(
        firsts, seconds
    )
    np.testing.assert_allclose(hard.shift, -offsets, atol=1e-5)
    soft = jax.jit(jax.vmap(lambda a, b, t: soft_match_displacement(a, b, 15, t)))(
        firsts, seconds, jnp.full(4, math.log(0.01))
    )
    np.testing.assert_allclose(soft.shift, -offsets, atol=1e-3)
    energies = jax.jit(lambda a, b: shift_energies(a, b, 15))(firsts[0], seconds[1])
    assert int(jnp.argmin(energies.energies)) == 15 - 3


# ------------------------------------------------------------------- texture, invalid walls


def test_texture_strength():
    rng = np.random.default_rng(8)
    image = rng.random((12, 30)).astype(np.float32)
    keep = rng.random(30) > 0.3
    used = image[:, keep]
    expected = np.sqrt(np.mean((used - used.mean(axis=1, keepdims=True)) ** 2))
    got = texture_strength(image, jnp.asarray(keep), num_coefficients=12)  # Parseval
    assert float(got) == pytest.approx(expected, rel=1e-5)
    flat = np.tile(rng.random((12, 1)), (1, 30)).astype(np.float32)  # horizontal stripes
    assert float(texture_strength(flat)) == pytest.approx(0.0, abs=1e-6)
    gradient = jax.grad(lambda x: texture_strength(x))(jnp.asarray(flat))
    assert np.all(np.isfinite(gradient))
    nothing = texture_strength(image, jnp.zeros(30, bool))
    assert float(nothing) == 0.0


@pytest.mark.slow
def test_textureless_and_invisible_walls_are_flagged(rendered):
    distances = pair_distances()
    pairs = rendered[0.0]
    first = walls_of(pairs[:, 0], distances)
    second = walls_of(pairs[:, 1], distances)
    hard, soft, strength = match_pairs(first, second, 0.0)
    assert np.all(np.asarray(strength) < 1e-3)
    textured = match_pairs(walls_of(rendered[1.0][:, 0], distances), second, 0.0)[2]
    assert float(jnp.min(textured)) > 0.05
    for match in (hard, soft):
        assert not bool(jnp.any(match.valid))
        assert all(bool(jnp.all(jnp.isfinite(value))) for value in match[:-1])

    # A wall behind the camera (d <= 0, traced): all invalid, finite, flagged.
    @jax.jit
    def measure(panorama, distance, log_temperature):
        wall = wall_image(panorama, RIGHT_WALL, distance, WIDTH_M, HEIGHT_RANGE, COLUMNS, ROWS)
        features = dct_features(wall.image)
        hard = match_displacement(
            features, features, 4, valid1=wall.column_valid, valid2=wall.column_valid
        )
        soft = soft_match_displacement(
            features, features, 4, log_temperature, valid1=wall.column_valid,
            valid2=wall.column_valid,
        )  # fmt: skip
        return wall, hard, soft, texture_strength(wall.image, wall.column_valid)

    wall, hard, soft, strength = measure(rendered[1.0][0, 0], -1.0, 0.0)
    assert not bool(jnp.any(wall.valid)) and bool(jnp.all(wall.image == 0))
    assert not bool(hard.valid) and not bool(soft.valid) and float(strength) == 0.0
    for value in (*wall, *hard, *soft):
        assert bool(jnp.all(jnp.isfinite(value)))
    nothing = jnp.zeros(COLUMNS, bool)
    gradient = jax.grad(
        lambda f, t: soft_match_displacement(f, f, 4, t, valid1=nothing, valid2=nothing).shift,
        argnums=(0, 1),
    )(jnp.zeros((8, COLUMNS)), 0.0)
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in gradient)


# --------------------------------------------------------------------------- measurements


def test_report_displacement_error_vs_distance_and_contrast(rendered):
    """Prints the along-wall error (run with ``-s``) on noisy renders of one corridor.

    For every contrast, wall distance and step (0.3 m = 6 columns, 0.325 m = 6.5
    columns): 5 positions x 2 noise seeds; hard arg-min with the parabola, and the
    soft-argmin at ``T = 1e-3``.
    """
    distances = pair_distances()
    keys = jax.random.split(jax.random.key(11), 2)
    header = ("contrast", "d (m)", "step", "valid", "hard mean", "max", "soft mean", "texture")
    lines = ["".join(f"{name:>10}" for name in header) + "   (errors in cm)"]
    summary = {}
    for contrast in CONTRASTS:
        for pose, step in ((1, STEP_M), (2, FRACTIONAL_STEP_M)):
            errors, soft_errors, valids, strengths = [], [], [], []
            for key in keys:
                noise = NOISE * jax.random.normal(key, rendered[contrast].shape)
                noisy = jnp.clip(rendered[contrast] + noise, 0.0, 1.0)
                first = walls_of(noisy[:, 0], distances)
                second = walls_of(noisy[:, pose], distances)
                hard, soft, strength = match_pairs(first, second, math.log(1e-3))
                errors.append(np.abs(np.asarray(hard.displacement_m) - step))
                soft_errors.append(np.abs(np.asarray(soft.displacement_m) - step))
                valids.append(np.asarray(hard.valid))
                strengths.append(np.asarray(strength))
            errors, soft_errors = np.stack(errors, 1), np.stack(soft_errors, 1)
            valids, strengths = np.stack(valids, 1), np.stack(strengths, 1)
            for index, distance in enumerate(DISTANCES):
                rows = slice(index * len(POSITIONS), (index + 1) * len(POSITIONS))
                ok = valids[rows]
                hard_error, soft_error = errors[rows][ok], soft_errors[rows][ok]
                mean_error = hard_error.mean() if ok.any() else np.nan
                summary[contrast, distance, step] = (ok.mean(), mean_error)
                values = (
                    100 * mean_error,
                    100 * hard_error.max() if ok.any() else np.nan,
                    100 * soft_error.mean() if ok.any() else np.nan,
                )
                lines.append(
                    f"{contrast:10.2f}{distance:10.1f}{step:10.3f}{ok.mean():10.0%}"
                    + "".join(f"{value:10.2f}" for value in values)
                    + f"{strengths[rows].mean():10.4f}"
                )
    print(f"\nalong-wall displacement error; column = {100 * SPACING:.0f} cm, noise std {NOISE}")
    print("\n".join(lines))
    for distance in DISTANCES:
        for step in (STEP_M, FRACTIONAL_STEP_M):
            valid_fraction, mean_error = summary[1.0, distance, step]
            assert valid_fraction == 1.0 and mean_error < 0.5 * SPACING
            assert summary[0.0, distance, step][0] == 0.0  # textureless: no measurement


# --------------------------------------------------------------------------- bad input


def test_bad_inputs_raise_value_errors():
    panorama = np.random.default_rng(9).random((32, 128)).astype(np.float32)
    features = np.ones((8, 20), np.float32)
    cases = [
        (lambda: wall_image(panorama[0], 0.0, 1.0), "shape"),
        (lambda: wall_image(panorama[None, ..., None], 0.0, 1.0), "shape"),
        (lambda: wall_image(panorama > 0.5, 0.0, 1.0), "floating"),
        (lambda: wall_image(panorama.astype(np.int32), 0.0, 1.0), "floating"),
        (lambda: wall_image(panorama, 0.0, 0.0), "wall_distance"),
        (lambda: wall_image(panorama, 0.0, np.nan), "finite"),
        (lambda: wall_image(panorama, jnp.zeros(2), 1.0), "scalar"),
        (lambda: wall_image(panorama, 0.0, 0.5, height_range_m=(5.0, 6.0)), "in view"),
        (lambda: wall_image(panorama, 0.0, 1.0, height_range_m=(0.4, -0.4)), "h_low < h_high"),
        (lambda: wall_image(panorama, 0.0, 1.0, width_m=-1.0), "width_m"),
        (lambda: wall_image(panorama, 0.0, 1.0, num_columns=0), "num_columns"),
        (lambda: wall_image(panorama, 0.0, 1.0, max_off_normal_deg=95.0), "max_off_normal"),
        (lambda: dct_features(np.ones((4, 10), np.float32), 8), "num_coefficients"),
        (lambda: dct_features(np.ones((16, 10), np.float32), 0), "num_coefficients"),
        (lambda: dct_features(np.ones((16, 10), np.float32), 2.5), "num_coefficients"),
        (lambda: dct_features(np.ones(16, np.float32)), "shape"),
        (lambda: dct_features(np.ones((16, 10), np.int32)), "floating"),
        (lambda: shift_energies(features, features, 15), "max_shift"),
        (lambda: shift_energies(features, features[:4], 2), "axis 1"),
        (lambda: shift_energies(features, features, 2, ranges=np.ones(19)), "ranges"),
        (lambda: shift_energies(features, features, 2, valid1=np.ones(20)), "bool"),
        (lambda: shift_energies(features.astype(np.int32), features, 2), "floating"),
        (lambda: match_displacement(features, features, 2, column_spacing=0.0), "column_spacing"),
        (lambda: soft_match_displacement(features, features, 2, jnp.zeros(3)), "scalar"),
        (lambda: texture_strength(features, np.ones(5, bool)), "column_valid"),
    ]
    for call, message in cases:
        with pytest.raises(ValueError, match=message):
            call()
