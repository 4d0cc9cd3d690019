"""Histogram features and distances against OpenCV, NumPy and SciPy, finite differences."""

import functools
import math

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import distance as scipy_distance

from jaxloc.features import (
    GRAY_WEIGHTS,
    chi_square_distance,
    chromaticity,
    color_histogram,
    gradient_orientation_histogram,
    jeffrey_divergence,
    l1_distance,
    normalize_counts,
    segment_distances,
    smallest_k_sum,
    sobel_gradients,
    soft_color_histogram,
    soft_smallest_k_sum,
    to_gray,
    weighted_segment_sum,
)
from jaxloc.sensors import histogram_log_likelihood

H, W = 32, 48


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(0)


@pytest.fixture(scope="module")
def uint8_image():
    image = np.random.default_rng(1).integers(0, 256, (H, W, 3), dtype=np.uint8)
    image[0, :3] = [[0, 0, 0], [255, 255, 255], [0, 255, 128]]  # both ends of the range
    return image


@pytest.fixture(scope="module")
def mask():
    keep = np.random.default_rng(2).random((H, W)) > 0.3
    keep[0, :3] = True
    return keep


@pytest.fixture(scope="module")
def gray():
    """A smooth random grey panorama with some flat (zero-gradient) patches."""
    rng = np.random.default_rng(3)
    image = cv2.GaussianBlur(rng.random((H, W)).astype(np.float32), (5, 5), 1.0)
    image[10:16, 20:30] = 0.5
    return image


def opencv_histograms(image, mask, bins):
    cv_mask = None if mask is None else mask.astype(np.uint8)
    return np.stack(
        [cv2.calcHist([image], [c], cv_mask, [bins], [0, 256]).ravel() for c in range(3)]
    )


def linear_interpolation_histogram(values, weights, bins, circular):
    """NumPy reference for triangular votes with bandwidth 1 (one value at a time)."""
    hist = np.zeros(bins)
    for u, weight in zip(values, weights, strict=True):
        low = math.floor(u)
        frac = u - low
        for j, vote in ((low, 1.0 - frac), (low + 1, frac)):
            j = j % bins if circular else min(max(j, 0), bins - 1)
            hist[j] += weight * vote
    return hist


def directional_check(f, x, rng, eps=1e-6):
    """Compare ``grad f . v`` with a central difference along a random direction ``v``."""
    f = jax.jit(f)
    v = jnp.asarray(rng.standard_normal(x.shape))
    analytic = float(jnp.vdot(jax.jit(jax.grad(f))(x), v))
    numeric = float((f(x + eps * v) - f(x - eps * v)) / (2 * eps))
    return analytic, numeric


# ---------------------------------------------------------------------------
# Colour histograms.


@pytest.mark.parametrize("bins", [256, 16, 100, 7])
def test_color_histogram_uint8_equals_opencv_and_numpy(uint8_image, mask, bins):
    got = np.asarray(color_histogram(uint8_image, mask, bins=bins))
    assert got.dtype == np.float32 and got.shape == (3, bins)
    np.testing.assert_array_equal(got, opencv_histograms(uint8_image, mask, bins))
    ref = [np.histogram(uint8_image[..., c][mask], bins, range=(0, 256))[0] for c in range(3)]
    np.testing.assert_array_equal(got, np.stack(ref))
    np.testing.assert_array_equal(
        np.asarray(color_histogram(uint8_image, bins=bins)),
        opencv_histograms(uint8_image, None, bins),
    )
    # An integer (cv2-style uint8) mask means the same as the bool mask.
    np.testing.assert_array_equal(
        np.asarray(color_histogram(uint8_image, mask.astype(np.uint8) * 255, bins=bins)), got
    )


@pytest.mark.parametrize("bins", [256, 16])
def test_color_histogram_float_levels_match_uint8(uint8_image, mask, bins):
    # floor(k / 255 * bins) = (k * bins) // 256 whenever bins divides 256.
    for dtype in (np.float32, np.float64):
        scaled = uint8_image.astype(dtype) / dtype(255)
        np.testing.assert_array_equal(
            np.asarray(color_histogram(scaled, mask, bins=bins)),
            opencv_histograms(uint8_image, mask, bins),
        )


@pytest.mark.parametrize("bins", [256, 16, 1])
def test_color_histogram_float_equals_numpy(rng, mask, bins):
    image = rng.random((H, W, 3)).astype(np.float32)
    image[0, :3] = [[0.0, 1.0, 0.5], [1.0, 1.0, 1.0], [0.25, 0.0, 1.0]]
    got = np.asarray(color_histogram(image, mask, bins=bins))
    ref = [np.histogram(image[..., c][mask], bins, range=(0, 1))[0] for c in range(3)]
    np.testing.assert_array_equal(got, np.stack(ref))
    np.testing.assert_array_equal(got.sum(-1), [mask.sum()] * 3)


def test_color_histogram_full_size_equals_opencv():
    image = np.random.default_rng(4).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    keep = np.zeros((480, 640), bool)
    cv2.circle(keep.view(np.uint8), (320, 240), 230, 1, -1)
    cv2.circle(keep.view(np.uint8), (320, 240), 60, 0, -1)
    got = jax.jit(color_histogram)(image, keep)
    np.testing.assert_array_equal(np.asarray(got), opencv_histograms(image, keep, 256))


@pytest.mark.parametrize("bins", [256, 16])
def test_color_histogram_float_equals_opencv_except_at_one(rng, mask, bins):
    image = rng.random((H, W, 3)).astype(np.float32)
    edges = np.arange(bins, dtype=np.float32) / np.float32(bins)
    flat = image.reshape(-1, 3)  # a view: bin edges and their float32 neighbours
    flat[:bins, 0], flat[:bins, 1] = edges, np.nextafter(edges, np.float32(1))
    flat[1:bins, 2] = np.nextafter(edges[1:], np.float32(0))
    cv_mask = mask.astype(np.uint8)

    def opencv(image):
        return np.stack(
            [cv2.calcHist([image], [c], cv_mask, [bins], [0, 1]).ravel() for c in range(3)]
        )

    np.testing.assert_array_equal(np.asarray(color_histogram(image, mask, bins)), opencv(image))
    # 1.0 is counted in the last bin; OpenCV's range [0, 1) drops it.
    image[0, 0] = 1.0
    got, ref = np.asarray(color_histogram(image, mask, bins)), opencv(image)
    np.testing.assert_array_equal(got[:, :-1], ref[:, :-1])
    np.testing.assert_array_equal(got[:, -1], ref[:, -1] + 1)


def test_color_histogram_refuses_concrete_float_images_out_of_range(rng):
    image = rng.random((H, W, 3)).astype(np.float32)
    image[0, 0, :2] = 0.0, 1.0  # the range is exactly [0, 1]
    with pytest.raises(ValueError, match=r"values in \[0, 255\]; float images must be in \[0, 1\]"):
        color_histogram(image * 255)
    with pytest.raises(ValueError, match=r"values in \[-0.5, 0.5\]"):
        color_histogram(image - np.float32(0.5))
    for bad in (np.nan, np.inf):
        broken = image.copy()
        broken[3, 4, 1] = bad
        for normalize in (False, True):
            with pytest.raises(ValueError, match="holds 1 NaN or infinite values"):
                color_histogram(jnp.asarray(broken), normalize=normalize)
    # Chromaticity is a ratio: any non-negative gain is fine.
    color_histogram(image * 255, normalize=True)


@pytest.mark.parametrize("normalize", [False, True])
def test_color_histogram_under_jit_leaves_out_non_finite_pixels(rng, mask, normalize):
    image = rng.random((H, W, 3)).astype(np.float32)
    broken = image.copy()
    broken[0, 0, 0], broken[0, 1, 2], broken[5, 5] = np.nan, np.inf, -np.inf
    cleared = mask.copy()
    cleared[0, 0] = cleared[0, 1] = cleared[5, 5] = False
    histogram = jax.jit(color_histogram, static_argnames=("bins", "normalize"))
    got = np.asarray(histogram(broken, mask, bins=16, normalize=normalize))
    expected = np.asarray(color_histogram(image, cleared, bins=16, normalize=normalize))
    np.testing.assert_array_equal(got, expected)
    left_out = int(mask[0, 0]) + int(mask[0, 1]) + int(mask[5, 5])
    np.testing.assert_array_equal(mask.sum() - got.sum(-1), [left_out] * 3)


def test_chromaticity_and_gain_invariance(rng, uint8_image, mask):
    image = rng.random((H, W, 3)).astype(np.float32)
    image[1, 1] = 0.0  # a black pixel
    chroma = np.asarray(chromaticity(image))
    total = image.sum(-1, keepdims=True)
    expected = np.where(total > 0, image / np.where(total > 0, total, 1), 1 / 3)
    np.testing.assert_allclose(chroma, expected, rtol=1e-6)
    np.testing.assert_array_equal(chroma[1, 1], np.float32(1 / 3))
    # Power-of-two gains scale R, G, B and their sum exactly: identical histograms.
    normalised = np.asarray(color_histogram(image, mask, normalize=True))
    for gain in (0.5, 0.25, 2.0):
        dimmed = np.asarray(color_histogram(image * np.float32(gain), mask, normalize=True))
        np.testing.assert_array_equal(dimmed, normalised)
    assert not np.array_equal(
        np.asarray(color_histogram(image * 0.5, mask)), np.asarray(color_histogram(image, mask))
    )
    # Integer levels doubled: 2R / (2R + 2G + 2B) is the same float32 ratio.
    dark = uint8_image // 2
    np.testing.assert_array_equal(
        np.asarray(color_histogram(dark * 2, mask, normalize=True)),
        np.asarray(color_histogram(dark, mask, normalize=True)),
    )
    # uint8 chromaticity equals chromaticity of the float image k / 255 (to rounding).
    np.testing.assert_allclose(
        np.asarray(chromaticity(uint8_image)),
        np.asarray(chromaticity(uint8_image.astype(np.float32) / 255)),
        atol=1e-6,
    )
    counts = color_histogram(uint8_image, mask, bins=16)
    np.testing.assert_allclose(np.asarray(normalize_counts(counts)).sum(-1), 1.0, rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(normalize_counts(jnp.zeros((2, 4)))), 0.0)


@pytest.mark.slow
def test_soft_color_histogram_is_linear_interpolation(rng, mask):
    image = rng.random((H, W, 3)).astype(np.float32)
    bins = 16
    got = np.asarray(soft_color_histogram(image, mask, bins=bins, bandwidth=1.0))
    for c in range(3):
        values = image[..., c][mask].astype(np.float64) * bins - 0.5
        ref = linear_interpolation_histogram(values, np.ones(len(values)), bins, circular=False)
        np.testing.assert_allclose(got[c], ref, rtol=1e-5, atol=1e-4)
    # Every pixel casts one vote, whatever the bandwidth.
    wide = np.asarray(soft_color_histogram(image, mask, bins=bins, bandwidth=2.7))
    np.testing.assert_allclose(wide.sum(-1), mask.sum(), rtol=1e-6)


def test_soft_color_histogram_narrow_kernel_is_hard(uint8_image, mask):
    # k / 255 * 256 is at least 1/255 away from every bin edge: h -> 1/2 gives hard bins.
    image = uint8_image.astype(np.float32) / 255
    soft = soft_color_histogram(image, mask, bandwidth=0.501)
    np.testing.assert_allclose(
        np.asarray(soft), opencv_histograms(uint8_image, mask, 256), rtol=0, atol=1e-4
    )


def test_soft_color_histogram_memory_is_linear_in_pixels():
    image = jnp.zeros((480, 640, 3), jnp.float32)
    compiled = jax.jit(soft_color_histogram).lower(image).compile()
    stats = compiled.memory_analysis()
    if stats is None:
        pytest.skip("this backend reports no memory analysis")
    dense = 480 * 640 * 3 * 256 * 4  # a [pixels, bins] float32 kernel matrix: 944 MB
    assert stats.temp_size_in_bytes < dense / 20


@pytest.mark.parametrize("normalize", [False, True])
def test_soft_color_histogram_gradients_match_finite_differences(normalize):
    with jax.enable_x64(True):
        rng = np.random.default_rng(5)
        image = jnp.asarray(rng.uniform(0.05, 0.95, (6, 8, 3)))
        keep = jnp.asarray(rng.random((6, 8)) > 0.2)
        weights = jnp.asarray(rng.standard_normal((3, 8)))

        @jax.jit
        def loss(image, bandwidth):
            hist = soft_color_histogram(
                image, keep, bins=8, bandwidth=bandwidth, normalize=normalize, radius=2
            )
            return jnp.sum(hist * weights)

        analytic, numeric = directional_check(lambda x: loss(x, 1.3), image, rng)
        assert analytic == pytest.approx(numeric, rel=1e-6, abs=1e-8)
        grad_h = float(jax.jit(jax.grad(loss, argnums=1))(image, 1.3))
        numeric_h = float((loss(image, 1.3 + 1e-6) - loss(image, 1.3 - 1e-6)) / 2e-6)
        assert grad_h == pytest.approx(numeric_h, rel=1e-6, abs=1e-8)
        # A black pixel in chromaticity mode keeps gradients finite.
        black = image.at[0, 0].set(0.0)
        assert np.isfinite(np.asarray(jax.jit(jax.grad(loss))(black, 1.0))).all()


# ---------------------------------------------------------------------------
# Sobel gradients and orientation histograms.


@pytest.mark.parametrize(
    "border, cv_border",
    [("reflect_101", cv2.BORDER_REFLECT_101), ("replicate", cv2.BORDER_REPLICATE)],
)
def test_sobel_equals_opencv(rng, border, cv_border):
    image = rng.random((H, W)).astype(np.float32)
    gx, gy = sobel_gradients(image, border)
    ref_x = cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=3, borderType=cv_border)
    ref_y = cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=3, borderType=cv_border)
    np.testing.assert_allclose(np.asarray(gx), ref_x, rtol=0, atol=2e-6)
    np.testing.assert_allclose(np.asarray(gy), ref_y, rtol=0, atol=2e-6)


def wrapped_sobel(image):
    """OpenCV reference for the panorama border: wrap the columns by hand, reflect rows."""
    padded = np.concatenate([image[:, -1:], image, image[:, :1]], axis=1)
    gx = cv2.Sobel(padded, cv2.CV_32F, 1, 0, ksize=3)[:, 1:-1]
    gy = cv2.Sobel(padded, cv2.CV_32F, 0, 1, ksize=3)[:, 1:-1]
    return gx, gy


def test_sobel_wrap_columns_and_gray(rng):
    image = rng.random((H, W)).astype(np.float32)
    gx, gy = sobel_gradients(image, "wrap_columns")
    ref_x, ref_y = wrapped_sobel(image)
    np.testing.assert_allclose(np.asarray(gx), ref_x, rtol=0, atol=2e-6)
    np.testing.assert_allclose(np.asarray(gy), ref_y, rtol=0, atol=2e-6)
    rgb = rng.random((H, W, 3)).astype(np.float32)
    np.testing.assert_allclose(
        np.asarray(to_gray(rgb)), cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), rtol=0, atol=1e-6
    )
    assert GRAY_WEIGHTS == (0.299, 0.587, 0.114)


def numpy_orientation_histogram(gx, gy, bins, segments, mask=None, soft=False):
    gx = gx.astype(np.float64)
    gy = gy.astype(np.float64)
    theta = np.arctan2(gy, gx)
    theta[theta >= np.pi] = -np.pi
    magnitude = np.hypot(gx, gy)
    if mask is not None:
        magnitude = magnitude * mask
    width = gx.shape[1] // segments
    out = []
    for s in range(segments):
        t = theta[:, s * width : (s + 1) * width].ravel()
        m = magnitude[:, s * width : (s + 1) * width].ravel()
        if soft:
            u = (t + np.pi) * bins / (2 * np.pi) - 0.5
            out.append(linear_interpolation_histogram(u, m, bins, circular=True))
        else:
            out.append(np.histogram(t, bins, range=(-np.pi, np.pi), weights=m)[0])
    return np.stack(out)


@pytest.mark.slow
@pytest.mark.parametrize("border", ["reflect_101", "wrap_columns"])
def test_orientation_histogram_matches_numpy_reference(gray, mask, border):
    if border == "reflect_101":
        gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3)
    else:
        gx, gy = wrapped_sobel(gray)
    for keep in (None, mask):
        got = gradient_orientation_histogram(gray, 16, 6, mask=keep, border=border)
        ref = numpy_orientation_histogram(gx, gy, 16, 6, keep)
        assert got.shape == (6, 16)
        np.testing.assert_allclose(np.asarray(got), ref, rtol=1e-5, atol=1e-5)
        soft = gradient_orientation_histogram(gray, 16, 6, mask=keep, soft=True, border=border)
        soft_ref = numpy_orientation_histogram(gx, gy, 16, 6, keep, soft=True)
        np.testing.assert_allclose(np.asarray(soft), soft_ref, rtol=1e-5, atol=1e-5)


@pytest.mark.slow
def test_orientation_histogram_inputs_and_rotation(gray):
    # A rotation by one strip rolls the histogram by one segment (wrapping border).
    hist = np.asarray(gradient_orientation_histogram(gray))
    rolled = np.asarray(gradient_orientation_histogram(np.roll(gray, W // 6, axis=1)))
    np.testing.assert_allclose(rolled, np.roll(hist, 1, axis=0), rtol=1e-6, atol=1e-6)
    # RGB input goes through to_gray; uint8 levels are read as k / 255.
    rgb = np.repeat(gray[..., None], 3, axis=-1)
    np.testing.assert_allclose(
        np.asarray(gradient_orientation_histogram(rgb)), hist, rtol=1e-5, atol=1e-5
    )
    # (Quantised images put many orientations exactly on bin edges, where float rounding
    # decides the bin, so compare the soft histograms and the hard strip totals.)
    levels = np.round(gray * 255).astype(np.uint8)
    scaled = levels.astype(np.float32) / 255
    for soft in (False, True):
        from_levels = np.asarray(gradient_orientation_histogram(levels, soft=soft))
        from_float = np.asarray(gradient_orientation_histogram(scaled, soft=soft))
        np.testing.assert_allclose(from_levels.sum(-1), from_float.sum(-1), rtol=1e-5)
        if soft:
            np.testing.assert_allclose(from_levels, from_float, rtol=1e-5, atol=1e-5)
    # theta = +pi (gy = +0, gx < 0) and -pi share bin 0: a left-dark/right-bright ramp.
    ramp = np.tile(np.linspace(1.0, 0.0, 12, dtype=np.float32), (4, 1))
    flat = np.asarray(gradient_orientation_histogram(ramp, 8, 1, border="reflect_101"))
    assert flat[0, 0] == pytest.approx(flat.sum())


@pytest.mark.slow
def test_soft_orientation_histogram_gradients():
    with jax.enable_x64(True):
        rng = np.random.default_rng(6)
        image = jnp.asarray(rng.random((8, 12)))
        weights = jnp.asarray(rng.standard_normal((2, 8)))

        @jax.jit
        def loss(image, bandwidth):
            hist = gradient_orientation_histogram(
                image, 8, 2, soft=True, bandwidth=bandwidth, radius=2
            )
            return jnp.sum(hist * weights)

        analytic, numeric = directional_check(lambda x: loss(x, 1.0), image, rng)
        assert analytic == pytest.approx(numeric, rel=1e-6, abs=1e-8)
        grad_h = float(jax.jit(jax.grad(loss, argnums=1))(image, 1.6))
        numeric_h = float((loss(image, 1.6 + 1e-6) - loss(image, 1.6 - 1e-6)) / 2e-6)
        assert grad_h == pytest.approx(numeric_h, rel=1e-6, abs=1e-8)
        # Flat regions (zero gradient) and a constant image: finite (zero) gradients.
        grad_image = jax.jit(jax.grad(loss))
        patched = image.at[2:6, 3:9].set(0.5)
        assert np.isfinite(np.asarray(grad_image(patched, 1.0))).all()
        constant = grad_image(jnp.full((8, 12), 0.3), 1.0)
        np.testing.assert_array_equal(np.asarray(constant), 0.0)


# ---------------------------------------------------------------------------
# Distances.


@pytest.fixture(scope="module")
def histogram_pair():
    rng = np.random.default_rng(7)
    m = rng.integers(0, 20, (5, 32)).astype(np.float32)
    n = rng.integers(0, 20, (5, 32)).astype(np.float32)
    m[:, :4] = 0.0
    n[:, 2:6] = 0.0  # bins 2, 3 are empty in both
    return m, n


def test_chi_square_and_l1_against_opencv(histogram_pair):
    m, n = histogram_pair
    chi = np.asarray(chi_square_distance(m, n))
    l1 = np.asarray(l1_distance(m, n))
    for i in range(len(m)):
        # OpenCV's HISTCMP_CHISQR_ALT is exactly 2 sum (m - n)^2 / (m + n).
        alt = cv2.compareHist(m[i], n[i], cv2.HISTCMP_CHISQR_ALT)
        assert 2 * chi[i] == pytest.approx(alt, rel=1e-6)
        # L1 = sum m + sum n - 2 sum min(m, n), the intersection from OpenCV.
        intersection = cv2.compareHist(m[i], n[i], cv2.HISTCMP_INTERSECT)
        assert l1[i] == pytest.approx(m[i].sum() + n[i].sum() - 2 * intersection, rel=1e-6)
    # Query batch [Q, 1, K] against a database [R, K] broadcasts to [Q, R].
    table = np.asarray(chi_square_distance(m[:2, None], n))
    loop = [[float(chi_square_distance(a, b)) for b in n] for a in m[:2]]
    np.testing.assert_allclose(table, loop, rtol=1e-6)
    np.testing.assert_allclose(
        np.asarray(l1_distance(m.T, n.T, axis=0)), np.abs(m - n).sum(-1), rtol=1e-6
    )


def test_jeffrey_against_references(histogram_pair):
    m, n = histogram_pair
    p = np.asarray(normalize_counts(m), np.float64)
    q = np.asarray(normalize_counts(n), np.float64)
    got = np.asarray(jeffrey_divergence(p, q))
    for i in range(len(p)):
        ref = 0.0
        for a, b in zip(p[i], q[i], strict=True):
            ref += (a * math.log(2 * a / (a + b)) if a > 0 else 0.0) + (
                b * math.log(2 * b / (a + b)) if b > 0 else 0.0
            )
        assert got[i] == pytest.approx(ref, rel=1e-5)
        # J = 2 JS, and SciPy's jensenshannon is sqrt(JS) (natural log).
        assert got[i] == pytest.approx(2 * scipy_distance.jensenshannon(p[i], q[i]) ** 2, rel=1e-5)
    assert float(jeffrey_divergence(p[0], p[0])) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("distance", [l1_distance, chi_square_distance, jeffrey_divergence])
def test_distance_gradients_are_finite_and_correct(histogram_pair, distance):
    m, n = histogram_pair
    grad_m, grad_n = jax.grad(lambda a, b: distance(a, b).sum(), argnums=(0, 1))(m, n)
    assert np.isfinite(np.asarray(grad_m)).all() and np.isfinite(np.asarray(grad_n)).all()
    zeros = jnp.zeros(8)
    assert np.isfinite(np.asarray(jax.grad(lambda a: distance(a, zeros))(zeros))).all()
    assert float(distance(zeros, zeros)) == 0.0
    with jax.enable_x64(True):
        rng = np.random.default_rng(8)
        a = jnp.asarray(rng.uniform(0.1, 1.0, 16))
        b = jnp.asarray(rng.uniform(0.1, 1.0, 16))
        analytic, numeric = directional_check(lambda x: distance(x, b), a, rng)
        assert analytic == pytest.approx(numeric, rel=1e-7)


@pytest.mark.slow
def test_segment_distances_and_smallest_k(rng):
    query = rng.random((6, 16)).astype(np.float32)
    database = rng.random((4, 6, 16)).astype(np.float32)
    d = np.asarray(segment_distances(query[None], database))
    assert d.shape == (4, 6)
    for r in range(4):
        for s in range(6):
            expected = float(chi_square_distance(query[s], database[r, s]))
            assert d[r, s] == pytest.approx(expected, rel=1e-6)
    jeff = segment_distances(query[None], database, distance=jeffrey_divergence)
    np.testing.assert_allclose(
        np.asarray(jeff), np.asarray(jeffrey_divergence(query[None], database)), rtol=1e-6
    )
    np.testing.assert_allclose(
        np.asarray(smallest_k_sum(d)), np.sort(d, axis=-1)[:, :3].sum(-1), rtol=1e-6
    )
    np.testing.assert_allclose(np.asarray(smallest_k_sum(d, k=6)), d.sum(-1), rtol=1e-6)
    # The smooth version lies within tau S log 2 below the hard one, and its gradient is a
    # soft selection summing to k.
    soft_k = jax.jit(soft_smallest_k_sum, static_argnums=1)
    for tau in (0.3, 0.05, 1e-3):
        soft = np.asarray(soft_k(d, 3, tau))
        hard = np.sort(d, axis=-1)[:, :3].sum(-1)
        assert np.all(soft <= hard + 1e-5)
        assert np.all(soft >= hard - tau * 6 * math.log(2) - 1e-5)
    weights = jax.jit(jax.grad(lambda x: soft_k(x, 3, 0.05).sum()))(jnp.asarray(d))
    np.testing.assert_allclose(np.asarray(weights).sum(-1), 3.0, rtol=1e-4)
    np.testing.assert_allclose(np.asarray(soft_smallest_k_sum(d, 6, 0.1)), d.sum(-1), rtol=1e-6)
    with jax.enable_x64(True):
        dd = jnp.asarray(rng.random(6))
        analytic, numeric = directional_check(lambda x: soft_k(x, 3, 0.1), dd, rng)
        assert analytic == pytest.approx(numeric, rel=1e-6)
        grad_tau = float(jax.jit(jax.grad(lambda t: soft_k(dd, 3, t)))(0.1))
        f = lambda t: float(soft_k(dd, 3, t))
        assert grad_tau == pytest.approx((f(0.1 + 1e-6) - f(0.1 - 1e-6)) / 2e-6, rel=1e-5)


def test_weighted_sum_and_log_likelihood(rng):
    d = jnp.asarray(rng.random((4, 6)), jnp.float32)
    log_w = jnp.asarray(rng.standard_normal(6), jnp.float32)
    np.testing.assert_allclose(
        np.asarray(weighted_segment_sum(d, log_w)),
        (np.asarray(d) * np.exp(np.asarray(log_w))).sum(-1),
        rtol=1e-6,
    )
    np.testing.assert_allclose(np.asarray(weighted_segment_sum(d, jnp.zeros(6))), d.sum(-1))
    log_lik = histogram_log_likelihood(d[:, 0], jnp.log(2.0))
    np.testing.assert_allclose(np.asarray(log_lik), -np.asarray(d[:, 0]) / 2.0, rtol=1e-6)
    # d/d(log tau) of -d / tau is d / tau.
    grad = jax.grad(lambda lt: histogram_log_likelihood(d[:, 0], lt).sum())(jnp.log(2.0))
    assert float(grad) == pytest.approx(float(d[:, 0].sum()) / 2.0, rel=1e-5)


# ---------------------------------------------------------------------------
# jit, vmap and bad input.


@pytest.mark.slow
def test_jit_and_vmap_over_a_batch(rng, mask, gray):
    images = rng.random((4, H, W, 3)).astype(np.float32)
    hard = jax.jit(jax.vmap(lambda im: color_histogram(im, mask, bins=16, normalize=True)))
    soft = jax.jit(jax.vmap(functools.partial(soft_color_histogram, bins=16)))
    orient = jax.jit(jax.vmap(functools.partial(gradient_orientation_histogram, soft=True)))
    batch_hard, batch_soft = hard(images), soft(images)
    panoramas = np.stack([gray, gray[::-1], gray * 0.5, gray[:, ::-1]])
    batch_orient = orient(panoramas)
    for i in range(4):
        np.testing.assert_array_equal(
            np.asarray(batch_hard[i]), np.asarray(color_histogram(images[i], mask, 16, True))
        )
        np.testing.assert_allclose(
            np.asarray(batch_soft[i]),
            np.asarray(soft_color_histogram(images[i], bins=16)),
            rtol=1e-5,
            atol=1e-4,
        )
        np.testing.assert_allclose(
            np.asarray(batch_orient[i]),
            np.asarray(gradient_orientation_histogram(panoramas[i], soft=True)),
            rtol=1e-5,
            atol=1e-5,
        )
    # A learned bandwidth under jit needs a static radius.
    learned = jax.jit(lambda im, h: soft_color_histogram(im, bins=16, bandwidth=h, radius=2))
    np.testing.assert_allclose(
        np.asarray(learned(images[0], 1.5)),
        np.asarray(soft_color_histogram(images[0], bins=16, bandwidth=1.5)),
        rtol=1e-5,
        atol=1e-5,
    )
    # Under jit an empty mask cannot be inspected: the histogram is all zero, distances 0.
    empty = jax.jit(color_histogram)(images[0], np.zeros((H, W), bool))
    np.testing.assert_array_equal(np.asarray(empty), 0.0)
    assert float(chi_square_distance(empty, empty).sum()) == 0.0


def test_bad_input_raises(uint8_image, gray):
    image = uint8_image.astype(np.float32) / 255
    cases = [
        (lambda: color_histogram(image[..., 0]), "shape \\[H, W, 3\\]"),
        (lambda: color_histogram(image[..., :2]), "shape \\[H, W, 3\\]"),
        (lambda: color_histogram(uint8_image.astype(np.int32)), "dtype must be uint8"),
        (lambda: color_histogram(image, np.ones((H, W + 1), bool)), "mask must have"),
        (lambda: color_histogram(image, np.ones((H, W), np.float32)), "bool or integer"),
        (lambda: color_histogram(image, np.zeros((H, W), bool)), "selects no pixels"),
        (lambda: color_histogram(image, jnp.zeros((H, W), bool)), "selects no pixels"),
        (lambda: color_histogram(image, bins=0), "bins must be an int >= 1"),
        (lambda: color_histogram(image, bins=2.5), "bins must be an int >= 1"),
        (lambda: soft_color_histogram(image, bandwidth=0.5), "bandwidth must be > 0.5"),
        (lambda: soft_color_histogram(image, bandwidth=2.5, radius=2), "radius"),
        (lambda: soft_color_histogram(image, np.zeros((H, W), bool)), "selects no pixels"),
        (lambda: sobel_gradients(image), "shape \\[H, W\\]"),
        (lambda: sobel_gradients(uint8_image[..., 0]), "must be floating"),
        (lambda: sobel_gradients(gray, border="wrap"), "border must be one of"),
        (lambda: gradient_orientation_histogram(gray, segments=5), "not divisible by segments"),
        (lambda: gradient_orientation_histogram(gray[None]), "shape \\[H, W\\] or"),
        (lambda: gradient_orientation_histogram(gray, bins=0), "bins must be"),
        (lambda: gradient_orientation_histogram(gray, mask=np.zeros((H, W), bool)), "no pixels"),
        (lambda: gradient_orientation_histogram(gray, bandwidth=1.0), "only applies"),
        (lambda: chi_square_distance(jnp.ones(8), jnp.ones(9)), "same number of bins"),
        (lambda: l1_distance(jnp.ones((2, 8)), jnp.ones((3, 8))), "do not broadcast"),
        (lambda: jeffrey_divergence(jnp.ones(8), jnp.float32(1)), "bin axis"),
        (lambda: segment_distances(jnp.ones((6, 16)), jnp.ones((5, 16))), "segments"),
        (lambda: smallest_k_sum(jnp.ones(6), k=7), "exceeds the number of segments"),
        (lambda: smallest_k_sum(jnp.ones(6), k=0), "k must be"),
        (lambda: soft_smallest_k_sum(jnp.ones(6), 3, 0.0), "temperature must be"),
        (lambda: weighted_segment_sum(jnp.ones(6), jnp.ones(5)), "log_weights"),
    ]
    for call, message in cases:
        with pytest.raises(ValueError, match=message):
            call()
    # Shape errors are static: they are raised while tracing under jit too.
    with pytest.raises(ValueError, match="not divisible"):
        jax.jit(functools.partial(gradient_orientation_histogram, segments=5))(gray)
    with pytest.raises(ValueError, match="static radius"):
        jax.jit(lambda h: soft_color_histogram(image, bandwidth=h))(1.0)


@pytest.mark.slow
def test_batched_histograms_keep_their_gradients():
    """vmap loops the scatter (sequential batching); grad of vmap and vmap of grad must
    still equal the per-image gradients."""
    rng = np.random.default_rng(11)
    images = jnp.asarray(rng.uniform(0.05, 0.95, size=(3, 8, 12, 3)), jnp.float32)
    target = jnp.asarray(rng.uniform(size=(3, 16)), jnp.float32)

    def loss(image):
        soft = soft_color_histogram(image, bins=16, bandwidth=1.5)
        orient = gradient_orientation_histogram(image, bins=8, segments=4, soft=True)
        return jnp.sum((soft - target) ** 2) + jnp.sum(orient**2)

    one = jax.jit(jax.grad(loss))
    single = jnp.stack([one(image) for image in images])
    batched = jax.jit(jax.grad(lambda x: jnp.sum(jax.vmap(loss)(x))))(images)
    per_image = jax.jit(jax.vmap(jax.grad(loss)))(images)
    scale = float(jnp.max(jnp.abs(single)))  # float32 rounding of jit vs eager
    np.testing.assert_allclose(batched, single, rtol=1e-4, atol=1e-6 * scale)
    np.testing.assert_allclose(per_image, single, rtol=1e-4, atol=1e-6 * scale)
    hard = jax.jit(jax.vmap(color_histogram))(images)
    one_hard = jax.jit(color_histogram)
    for image, counts in zip(images, hard, strict=True):
        np.testing.assert_array_equal(counts, one_hard(image))
