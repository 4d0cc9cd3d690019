"""SE(2) geometry: group axioms (hypothesis), agreement with matrices, finite gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxloc import geometry

coord = st.floats(-50, 50, allow_nan=False, width=32)
angle = st.floats(-10, 10, allow_nan=False, width=32)
pose = st.tuples(coord, coord, angle).map(lambda p: np.array(p, np.float32))


def matrix(p):
    c, s = np.cos(p[2]), np.sin(p[2])
    return np.array([[c, -s, p[0]], [s, c, p[1]], [0, 0, 1]], np.float64)


def from_matrix(m):
    return np.array([m[0, 2], m[1, 2], np.arctan2(m[1, 0], m[0, 0])])


compose = jax.jit(geometry.compose)
inverse = jax.jit(geometry.inverse)
relative = jax.jit(geometry.relative_pose)


@settings(max_examples=40, deadline=None)
@given(pose, pose)
def test_compose_matches_homogeneous_matrices(a, b):
    expected = from_matrix(matrix(a) @ matrix(b))
    got = np.asarray(compose(a, b), np.float64)
    np.testing.assert_allclose(got[:2], expected[:2], atol=1e-3)
    assert abs(np.angle(np.exp(1j * (got[2] - expected[2])))) < 1e-4


@settings(max_examples=40, deadline=None)
@given(pose, pose, pose)
def test_group_axioms(a, b, c):
    identity = np.zeros(3, np.float32)
    np.testing.assert_allclose(compose(a, inverse(a)), identity, atol=1e-3)
    left = compose(compose(a, b), c)
    right = compose(a, compose(b, c))
    np.testing.assert_allclose(left[:2], right[:2], atol=5e-3)
    assert abs(float(geometry.wrap_angle(left[2] - right[2]))) < 1e-4
    # relative_pose(a, b) is inverse(a) (+) b, and a (+) relative(a, b) == b.
    back = compose(a, relative(a, b))
    np.testing.assert_allclose(back[:2], b[:2], atol=5e-3)
    assert abs(float(geometry.wrap_angle(back[2] - b[2]))) < 1e-4


def test_transform_points_matches_matrix():
    rng = np.random.default_rng(0)
    p = rng.normal(size=3).astype(np.float32)
    pts = rng.normal(size=(7, 2)).astype(np.float32)
    homog = np.concatenate([pts, np.ones((7, 1))], axis=1) @ matrix(p).T
    np.testing.assert_allclose(geometry.transform_points(p, pts), homog[:, :2], atol=1e-5)
    batch = rng.normal(size=(4, 3)).astype(np.float32)
    out = jax.vmap(geometry.transform_points, in_axes=(0, None))(batch, pts)
    assert out.shape == (4, 7, 2)


def test_wrap_angle_range_and_gradient_across_the_wrap():
    x = jnp.linspace(-20, 20, 1001)
    w = geometry.wrap_angle(x)
    assert float(w.min()) >= -np.pi and float(w.max()) <= np.pi
    np.testing.assert_allclose(np.cos(w), np.cos(x), atol=1e-5)
    grads = jax.vmap(jax.grad(geometry.wrap_angle))(jnp.array([np.pi, -np.pi, 3.14159, 0.0]))
    np.testing.assert_allclose(grads, 1.0, atol=1e-5)


def test_circular_mean_across_pi_and_degenerate_gradient():
    angles = jnp.array([np.pi - 0.1, -np.pi + 0.1])
    mean = geometry.circular_mean(angles)
    assert abs(abs(float(mean)) - np.pi) < 1e-5
    # Opposite angles: the resultant vanishes; the value is 0 and the gradient finite.
    g = jax.grad(lambda a: geometry.circular_mean(a))(jnp.array([0.0, np.pi]))
    assert np.all(np.isfinite(g))


def test_weighted_mean_and_covariance_against_numpy():
    rng = np.random.default_rng(1)
    poses = np.stack(
        [rng.normal(2, 0.3, 500), rng.normal(-1, 0.2, 500), rng.normal(3.1, 0.1, 500)], 1
    )
    w = rng.uniform(size=500)
    mean = np.asarray(
        geometry.weighted_pose_mean(jnp.asarray(poses, jnp.float32), jnp.asarray(w, jnp.float32))
    )
    wn = w / w.sum()
    np.testing.assert_allclose(mean[:2], (wn[:, None] * poses[:, :2]).sum(0), atol=1e-4)
    expected_theta = np.arctan2((wn * np.sin(poses[:, 2])).sum(), (wn * np.cos(poses[:, 2])).sum())
    assert abs(np.angle(np.exp(1j * (mean[2] - expected_theta)))) < 1e-4
    cov = np.asarray(
        geometry.weighted_pose_covariance(
            jnp.asarray(poses, jnp.float32), jnp.asarray(w, jnp.float32)
        )
    )
    r = poses - np.array([mean[0], mean[1], mean[2]])
    r[:, 2] = np.angle(np.exp(1j * r[:, 2]))
    np.testing.assert_allclose(
        cov, (wn[:, None, None] * r[:, :, None] * r[:, None, :]).sum(0), atol=1e-4
    )


def test_gradients_finite_everywhere():
    def loss(p):
        q = geometry.compose(p, geometry.inverse(p[::-1]))
        return jnp.sum(q**2) + geometry.circular_mean(p) + jnp.sum(geometry.relative_pose(p, q))

    for p in [jnp.zeros(3), jnp.array([0.0, 0.0, np.pi]), jnp.array([1.0, -2.0, -np.pi])]:
        assert np.all(np.isfinite(jax.grad(loss)(p)))


@pytest.mark.slow
def test_atan2_against_float64_numpy_special_values_and_derivative():
    rng = np.random.default_rng(0)
    n = 200_000
    # Magnitudes over 16 decades, every quadrant, and points on the axes and diagonals.
    y = rng.standard_normal(n) * np.exp(rng.uniform(-18, 18, n))
    x = rng.standard_normal(n) * np.exp(rng.uniform(-18, 18, n))
    x[:1000], y[1000:2000], x[2000:3000] = 0.0, 0.0, y[2000:3000]
    y, x = y.astype(np.float32), x.astype(np.float32)
    got = np.asarray(jax.jit(geometry.atan2)(y, x), np.float64)
    exact = np.arctan2(y.astype(np.float64), x.astype(np.float64))
    assert np.abs(got - exact).max() < 5e-7  # pi's float32 ulp is 2.4e-7
    # IEEE special values: signed zeros and infinities, NaN propagation.
    special = np.array([0.0, -0.0, 1.0, -1.0, np.inf, -np.inf, np.nan], np.float32)
    ys, xs = np.meshgrid(special, special)
    ours = np.asarray(geometry.atan2(ys, xs))
    reference = np.arctan2(ys, xs)
    np.testing.assert_allclose(ours, reference, rtol=1e-6, atol=0)
    finite = np.isfinite(reference)
    np.testing.assert_array_equal(np.signbit(ours[finite]), np.signbit(reference[finite]))
    # Exact derivative, zero at the origin; float64 goes to jnp.arctan2.
    grad = jax.grad(lambda v: geometry.atan2(v[0], v[1]))
    np.testing.assert_allclose(
        grad(jnp.array([0.3, -0.7])), np.array([-0.7, -0.3]) / 0.58, rtol=1e-6
    )
    np.testing.assert_array_equal(grad(jnp.zeros(2)), 0.0)
    with jax.enable_x64(True):
        value = geometry.atan2(np.float64(1.0), np.float64(3.0))
        assert value.dtype == jnp.float64 and float(value) == np.arctan2(1.0, 3.0)
    batched = jax.vmap(geometry.atan2)(jnp.asarray(y[:8]), jnp.asarray(x[:8]))
    np.testing.assert_allclose(np.asarray(batched), got[:8], rtol=0, atol=0)


def test_sincos_against_float64_numpy_and_derivative():
    rng = np.random.default_rng(1)
    for bound in (4.0, 1e2, 1e4):
        x = rng.uniform(-bound, bound, 200_000).astype(np.float32)
        s, c = jax.jit(geometry.sincos)(x)
        exact = x.astype(np.float64)
        assert np.abs(np.asarray(s, np.float64) - np.sin(exact)).max() < 3e-7, bound
        assert np.abs(np.asarray(c, np.float64) - np.cos(exact)).max() < 3e-7, bound
    # Quadrant boundaries and special values.
    edges = np.array([0.0, np.pi / 4, np.pi / 2, np.pi, 1.5 * np.pi, -np.pi / 2], np.float32)
    s, c = geometry.sincos(edges)
    np.testing.assert_allclose(np.asarray(s), np.sin(edges.astype(np.float64)), atol=2e-7)
    np.testing.assert_allclose(np.asarray(c), np.cos(edges.astype(np.float64)), atol=2e-7)
    assert np.all(np.isnan(np.asarray(geometry.sincos(np.float32([np.inf, np.nan]))[0])))
    grad = jax.grad(lambda v: geometry.sincos(v)[0] + 2.0 * geometry.sincos(v)[1])(0.3)
    assert float(grad) == pytest.approx(np.cos(0.3) - 2.0 * np.sin(0.3), rel=1e-6)
    with jax.enable_x64(True):
        s64, _ = geometry.sincos(np.float64(0.3))
        assert s64.dtype == jnp.float64 and float(s64) == np.sin(0.3)
