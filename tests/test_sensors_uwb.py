"""jaxloc.sensors.uwb: the UWB range mixture and the clock-marginal pseudorange model,
against NumPy / SciPy references, finite differences and a numerical integral."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, stats

from jaxloc.sensors import PseudorangeModel, UwbRangeModel, UwbRanges, tag_anchor_distances

ANCHORS = np.array([[-0.5, -0.3, 1.0], [4.2, 0.1, 1.2], [3.9, 3.8, 0.9], [0.2, 4.1, 1.1]])
TAGS = np.array([[-0.07, -0.14, 0.0], [-0.075, 0.14, 0.01], [0.2, 0.15, -0.02]])
POSES = np.array([[1.0, 2.0, 0.3], [2.5, 1.0, -2.0], [0.1, 3.3, 1.4]])


def reference_distances(poses, anchors, tags):
    """The tags' distances to the anchors by explicit rotation matrices, [N, L, K]."""
    out = np.zeros((len(poses), len(anchors), len(tags)))
    for n, (x, y, theta) in enumerate(poses):
        rotation = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
        for k, tag in enumerate(tags):
            position = np.array([x, y]) + rotation @ tag[:2]
            for a, anchor in enumerate(anchors):
                out[n, a, k] = math.dist([*position, tag[2]], anchor)
    return out


def reference_log_likelihood(z, mask, poses, anchors, tags, offset, scale, std, w, r_max):
    d = reference_distances(poses, anchors, tags)
    density = (1 - w) * stats.norm.pdf(z[None], scale * d + offset, std) + w / r_max
    return np.sum(np.where(mask[None], np.log(density), 0.0), axis=(1, 2))


@pytest.fixture(scope="module")
def model():
    offset = np.linspace(0.05, 0.3, 12).reshape(4, 3)
    return UwbRangeModel.create(
        range_std=0.08, offset=offset, scale=[1.02, 1.04, 0.99, 1.01], outlier_weight=0.1,
        max_range=20.0, tags=TAGS,
    )  # fmt: skip


@pytest.fixture(scope="module")
def log_likelihood():
    return jax.jit(lambda m, z, p: m.log_likelihood(z, p, jnp.asarray(ANCHORS, p.dtype)))


def test_distances_match_rotated_tags():
    got = tag_anchor_distances(jnp.asarray(POSES), jnp.asarray(ANCHORS), jnp.asarray(TAGS))
    np.testing.assert_allclose(got, reference_distances(POSES, ANCHORS, TAGS), rtol=1e-5)
    planar = tag_anchor_distances(jnp.asarray(POSES[:, :2]), jnp.asarray(ANCHORS[:, :2]),
                                  jnp.zeros((1, 3)))  # fmt: skip
    expected = np.linalg.norm(POSES[:, None, :2] - ANCHORS[None, :, :2], axis=-1)
    np.testing.assert_allclose(planar[..., 0], expected, rtol=1e-6)


def test_log_likelihood_matches_the_numpy_mixture(model, log_likelihood):
    rng = np.random.default_rng(0)
    z = reference_distances(POSES[:1], ANCHORS, TAGS)[0] + 0.15 + rng.normal(0, 0.1, (4, 3))
    z[1, 2] = 9.0  # an outlier
    mask = rng.random((4, 3)) > 0.3
    z_nan = np.where(mask, z, np.nan)
    scale = np.array([1.02, 1.04, 0.99, 1.01])[:, None]
    offset = np.asarray(model.offset)
    expected = reference_log_likelihood(z, mask, POSES, ANCHORS, TAGS, offset, scale, 0.08, 0.1,
                                        20.0)  # fmt: skip
    got = log_likelihood(model, jnp.asarray(z_nan, jnp.float32), jnp.asarray(POSES, jnp.float32))
    np.testing.assert_allclose(got, expected, rtol=2e-5)
    masked = UwbRanges(jnp.asarray(z, jnp.float32), jnp.asarray(mask))
    got_masked = model.log_likelihood(masked, jnp.asarray(POSES, jnp.float32), ANCHORS)
    np.testing.assert_allclose(got_masked, expected, rtol=2e-5)


def test_one_range_per_epoch_scores_that_link_only():
    model = UwbRangeModel.create(range_std=0.05, offset=0.1, outlier_weight=0.05)
    anchors = jnp.asarray(ANCHORS[:, :2], jnp.float32)
    z = jnp.full(4, jnp.nan).at[2].set(2.0)
    positions = jnp.asarray(POSES[:, :2], jnp.float32)
    d = np.linalg.norm(POSES[:, :2] - ANCHORS[2, :2], axis=1)
    density = 0.95 * stats.norm.pdf(2.0, d + 0.1, 0.05) + 0.05 / 30.0
    np.testing.assert_allclose(model.log_likelihood(z, positions, anchors), np.log(density),
                               rtol=1e-5)  # fmt: skip
    assert float(model.log_likelihood(jnp.full(4, jnp.nan), positions, anchors)[0]) == 0.0


def test_gradients_match_finite_differences():
    with jax.enable_x64(True):
        model = UwbRangeModel.create(
            range_std=0.1, offset=[0.1, 0.2, 0.0, 0.3], scale=1.03, outlier_weight=0.2,
            tags=TAGS, dtype=jnp.float64,
        )  # fmt: skip
        z = jnp.asarray(reference_distances(POSES[:1], ANCHORS, TAGS)[0] + 0.12)
        z = z.at[0, 1].set(7.0)
        poses = jnp.asarray(POSES)

        @jax.jit
        def total(m, p):
            return jnp.sum(m.log_likelihood(z, p, jnp.asarray(ANCHORS)))

        grads = jax.grad(total, argnums=(0, 1))(model, poses)
        eps = 1e-6
        for name in ("offset", "log_scale", "log_std", "outlier_logit"):
            value = np.asarray(getattr(model, name), np.float64)
            index = (1,) if value.ndim else ()
            bumped = [value.copy(), value.copy()]
            bumped[0][index] += eps
            bumped[1][index] -= eps
            up, down = (total(model.replace(**{name: jnp.asarray(b)}), poses) for b in bumped)
            numeric = (up - down) / (2 * eps)
            np.testing.assert_allclose(np.asarray(getattr(grads[0], name))[index], numeric,
                                       rtol=1e-5, err_msg=name)  # fmt: skip
        for j in range(3):
            step = jnp.zeros_like(poses).at[1, j].set(eps)
            numeric = (total(model, poses + step) - total(model, poses - step)) / (2 * eps)
            np.testing.assert_allclose(grads[1][1, j], numeric, rtol=1e-5)


def test_gradient_is_finite_on_an_anchor():
    model = UwbRangeModel.create(range_std=0.1)
    anchors = jnp.asarray(ANCHORS[:, :2], jnp.float32)
    grad = jax.grad(lambda p: jnp.sum(model.log_likelihood(jnp.ones(4), p, anchors)))(anchors[:1])
    assert np.all(np.isfinite(grad))


def test_vmap_over_epochs_equals_a_loop(model, log_likelihood):
    rng = np.random.default_rng(1)
    z = jnp.asarray(rng.uniform(1, 5, (5, 4, 3)), jnp.float32)
    poses = jnp.asarray(POSES, jnp.float32)
    batched = jax.vmap(lambda zt: log_likelihood(model, zt, poses))(z)
    for t in range(5):
        np.testing.assert_allclose(batched[t], log_likelihood(model, z[t], poses), rtol=1e-6)


def test_samples_follow_the_model():
    model = UwbRangeModel.create(range_std=0.05, offset=0.2, scale=1.05, outlier_weight=0.1,
                                 max_range=10.0, tags=TAGS)  # fmt: skip
    keys = jax.random.split(jax.random.key(3), 4000)
    pose = jnp.asarray(POSES[0], jnp.float32)
    draw = jax.jit(jax.vmap(lambda k: model.sample(k, pose, ANCHORS)))
    draws = np.asarray(draw(keys))  # [S, 4, 3]
    expected = 1.05 * reference_distances(POSES[:1], ANCHORS, TAGS)[0] + 0.2
    inliers = np.abs(draws - expected) < 0.3
    assert abs(1 - inliers.mean() - 0.1) < 0.015  # the outlier fraction (a few in-band)
    residual = np.where(inliers, draws - expected, np.nan)
    np.testing.assert_allclose(np.nanmean(residual, axis=0), 0.0, atol=0.006)
    np.testing.assert_allclose(np.nanstd(residual), 0.05, rtol=0.05)


def test_inlier_probability_flags_the_outlier(model):
    z = reference_distances(POSES[:1], ANCHORS, TAGS)[0] * 1.02 + np.asarray(model.offset)
    z[3, 0] += 2.0
    p = np.asarray(model.inlier_probability(jnp.asarray(z, jnp.float32), POSES[:1], ANCHORS))[0]
    assert p[3, 0] < 1e-6 and p[0, 0] > 0.9


@pytest.mark.slow
def test_pseudorange_likelihood_is_the_clock_integral():
    model = PseudorangeModel.create(range_std=0.3)
    anchors = ANCHORS[:, :2]
    position = np.array([[1.2, 0.8]])
    distances = np.linalg.norm(anchors - position, axis=1)
    z = distances + np.array([0.1, -0.2, 0.3, 0.05]) + 41.0  # noise and a clock offset

    def density(c):
        return np.prod(stats.norm.pdf(z - distances - c, 0.0, 0.3))

    reference, _ = integrate.quad(density, 38.0, 44.0, points=[41.0], epsabs=1e-14)
    got = model.log_likelihood(jnp.asarray(z), jnp.asarray(position), anchors)
    np.testing.assert_allclose(got[0], math.log(reference), rtol=1e-5)
    with jax.enable_x64(True):  # whatever the clock (float64: float32 rounds 1041 m to 0.1 mm)
        exact = PseudorangeModel.create(range_std=0.3, dtype=jnp.float64)
        values = [exact.log_likelihood(jnp.asarray(z + c), jnp.asarray(position), anchors)
                  for c in (0.0, 1000.0)]  # fmt: skip
        np.testing.assert_allclose(values[1], values[0], rtol=1e-12)
    one = jnp.asarray([z[0], np.nan, np.nan, np.nan])
    assert float(model.log_likelihood(one, jnp.asarray(position), anchors)[0]) == 0.0


@pytest.mark.slow
def test_pseudorange_prefers_the_true_position_and_differentiates():
    model = PseudorangeModel.create(range_std=0.1)
    anchors = jnp.asarray(ANCHORS[:, :2], jnp.float32)
    truth = jnp.array([1.0, 2.0])
    z = jnp.linalg.norm(anchors - truth[None], axis=1) + 123.0
    grid = jnp.stack(jnp.meshgrid(jnp.linspace(0, 3, 31), jnp.linspace(0, 3, 31)), -1)
    scores = jax.jit(model.log_likelihood)(z, grid.reshape(-1, 2), anchors)
    np.testing.assert_allclose(grid.reshape(-1, 2)[jnp.argmax(scores)], truth, atol=1e-6)

    def total(log_std):
        return jnp.sum(model.replace(log_std=log_std).log_likelihood(z, truth[None], anchors))

    grad = jax.grad(total)(model.log_std)
    assert np.isfinite(grad)


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: UwbRangeModel.create(range_std=0.0), "range_std"),
        (lambda: UwbRangeModel.create(outlier_weight=1.0), "outlier_weight"),
        (lambda: UwbRangeModel.create(scale=-1.0), "scale"),
        (lambda: UwbRangeModel.create(tags=np.zeros((2, 4))), "tags"),
        (lambda: UwbRangeModel.create(offset=[np.nan]), "offset"),
        (lambda: UwbRangeModel.create().log_likelihood(jnp.ones(4), jnp.zeros((2, 3))), "anchor"),
        (lambda: UwbRangeModel.create().log_likelihood(jnp.ones(3), jnp.zeros((2, 3)), ANCHORS),
         "shape"),
        (lambda: UwbRangeModel.create(offset=np.zeros(3)).log_likelihood(
            jnp.ones(4), jnp.zeros((2, 3)), ANCHORS), "does not fit"),
        (lambda: UwbRangeModel.create(tags=TAGS).log_likelihood(
            jnp.ones((4, 3)), jnp.zeros((2, 2)), ANCHORS), "heading"),
        (lambda: PseudorangeModel.create(range_std=-1.0), "range_std"),
    ],
)  # fmt: skip
def test_bad_input_is_named(build, message):
    with pytest.raises(ValueError, match=message):
        build()
