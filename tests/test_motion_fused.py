"""The laser motion prior: wheel covariance, fusion rules and the Gaussian step, against
NumPy references (finite differences, information fusion, the multivariate normal)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from jaxloc import geometry
from jaxloc.motion import (
    FusedMotionModel,
    MissingOdometryMotionModel,
    MotionPrior,
    OdometryMotionModel,
    agreeing_steps,
    motion_priors,
    odometry_covariance,
)

WHEEL = OdometryMotionModel.create(alphas=(0.02, 0.01, 0.03, 0.01))
MODEL = FusedMotionModel.create(MissingOdometryMotionModel.create(WHEEL), inflation=2.0)


def _numpy_odometry_covariance(model, u):
    """J diag(s^2) J^T with J by central differences of (t cos r1, t sin r1, r1 + r2)."""
    rot1 = np.arctan2(u[1], u[0])
    trans = np.hypot(u[0], u[1])
    rot2 = geometry.wrap_angle_np(u[2] - rot1)
    stds = [
        float(v) for v in model.noise_std(jnp.float32(rot1), jnp.float32(trans), jnp.float32(rot2))
    ]

    def f(p):
        return np.array([p[1] * np.cos(p[0]), p[1] * np.sin(p[0]), p[0] + p[2]])

    p, h = np.array([rot1, trans, rot2]), 1e-6
    jac = np.stack([(f(p + h * e) - f(p - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
    return jac @ np.diag(np.square(stds)) @ jac.T


@pytest.mark.parametrize("u", [[0.4, 0.1, 0.2], [-0.3, 0.2, -1.0], [0.0, 0.5, 0.4]])
def test_odometry_covariance_is_the_propagated_noise(u):
    got = np.asarray(odometry_covariance(WHEEL, jnp.asarray(u, jnp.float32)))
    np.testing.assert_allclose(got, _numpy_odometry_covariance(WHEEL, np.asarray(u)), atol=2e-6)


def test_odometry_covariance_matches_the_sampled_spread():
    """With small noise the first-order covariance is the spread of sample()'s draws."""
    model = OdometryMotionModel.create(alphas=(1e-3, 1e-3, 1e-3, 1e-3))
    u = jnp.array([0.6, 0.2, 0.3])
    moved = model.sample(jax.random.key(1), jnp.zeros((200_000, 3)), u)
    sampled = np.cov(np.asarray(moved - u[None]).T)
    np.testing.assert_allclose(
        np.asarray(odometry_covariance(model, u)), sampled, rtol=0.05, atol=1e-6
    )


def _inputs():
    wheel = jnp.array([[0.5, 0.0, 0.1], [0.5, 0.0, 0.1], [0.0, 0.0, 0.0], [0.3, 0.1, 0.0]])
    laser = jnp.array([[0.52, 0.01, 0.11], [-0.5, 0.0, 0.1], [0.0, 0.0, 0.001], [0.0, 0.0, 0.0]])
    laser_cov = jnp.tile(jnp.diag(jnp.array([1e-3, 2e-3, 5e-4]))[None], (4, 1, 1))
    missing = jnp.array([False, False, True, False])
    no_match = jnp.array([False, False, False, True])
    return wheel, missing, laser, laser_cov, no_match


def test_fused_priors_follow_the_rules_against_numpy():
    wheel, missing, laser, laser_cov, no_match = _inputs()
    prior = jax.jit(motion_priors, static_argnames=("source", "gate"))(
        wheel, missing, laser, laser_cov, no_match, WHEEL, source="fused"
    )
    w_cov = np.asarray(odometry_covariance(WHEEL, wheel), np.float64)
    l_cov = np.asarray(laser_cov, np.float64)
    # Step 0 agrees: the information-weighted mean and covariance.
    info = np.linalg.inv(w_cov[0]) + np.linalg.inv(l_cov[0])
    cov = np.linalg.inv(info)
    mean = cov @ (
        np.linalg.inv(w_cov[0]) @ np.asarray(wheel[0])
        + np.linalg.inv(l_cov[0]) @ np.asarray(laser[0])
    )
    np.testing.assert_allclose(np.asarray(prior.covariance[0]), cov, rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(np.asarray(prior.increment[0]), mean, atol=1e-5)
    # Step 1 disagrees (the wheels say forward, the laser backward): the laser.
    np.testing.assert_array_equal(np.asarray(prior.increment[1]), np.asarray(laser[1]))
    np.testing.assert_array_equal(np.asarray(prior.covariance[1]), np.asarray(laser_cov[1]))
    # Step 2 has no wheel reading: the laser. Step 3 has no match: the wheel control.
    np.testing.assert_array_equal(np.asarray(prior.increment[2]), np.asarray(laser[2]))
    np.testing.assert_array_equal(np.asarray(prior.increment[3]), np.asarray(wheel[3]))
    assert prior.gaussian.tolist() == [True, True, True, False]
    assert prior.missing.tolist() == missing.tolist()


def test_agreeing_steps_is_the_mahalanobis_gate_against_numpy():
    """Step 0 agrees at its own squared Mahalanobis distance (NumPy) and not just below it;
    step 1 disagrees, step 2 has no wheel reading, step 3 no match."""
    wheel, missing, laser, laser_cov, no_match = _inputs()
    difference = np.asarray(laser[0] - wheel[0], np.float64)
    combined = np.asarray(odometry_covariance(WHEEL, wheel[0]), np.float64) + np.asarray(
        laser_cov[0], np.float64
    )
    distance = float(difference @ np.linalg.solve(combined, difference))
    args = (wheel, missing, laser, laser_cov, no_match, WHEEL)
    assert agreeing_steps(*args, gate=distance * 1.001).tolist() == [True, False, False, False]
    assert not bool(agreeing_steps(*args, gate=distance * 0.999).any())
    # motion_priors fuses exactly there.
    fused = motion_priors(*args, gate=distance * 1.001, agreed="wheel")
    assert fused.gaussian.tolist() == [False, True, True, False]
    with pytest.raises(ValueError, match=r"laser_covariances must have shape \[T, 3, 3\]"):
        agreeing_steps(wheel, missing, laser, laser_cov[:, :2], no_match, WHEEL)
    with pytest.raises(ValueError, match="gate must be a positive number"):
        agreeing_steps(*args, gate=0.0)


def test_wheel_and_laser_sources():
    wheel, missing, laser, laser_cov, no_match = _inputs()
    only_wheel = motion_priors(wheel, missing, laser, laser_cov, no_match, WHEEL, source="wheel")
    assert not bool(only_wheel.gaussian.any())
    np.testing.assert_array_equal(np.asarray(only_wheel.increment), np.asarray(wheel))
    only_laser = motion_priors(wheel, missing, laser, laser_cov, no_match, WHEEL, source="laser")
    assert only_laser.gaussian.tolist() == [True, True, True, False]
    np.testing.assert_array_equal(np.asarray(only_laser.increment[:3]), np.asarray(laser[:3]))
    np.testing.assert_array_equal(np.asarray(only_laser.increment[3]), np.asarray(wheel[3]))


def test_agreed_wheel_keeps_the_wheel_step_where_they_agree():
    """``agreed="wheel"``: step 0 (they agree) is the wheel control, handed to the base
    model, so it draws exactly what the odometry model draws; the steps where they
    disagree, or the wheels are missing, are the laser's as with ``agreed="fuse"``."""
    wheel, missing, laser, laser_cov, no_match = _inputs()
    fused = motion_priors(wheel, missing, laser, laser_cov, no_match, WHEEL)
    prior = motion_priors(wheel, missing, laser, laser_cov, no_match, WHEEL, agreed="wheel")
    np.testing.assert_array_equal(np.asarray(prior.increment[0]), np.asarray(wheel[0]))
    np.testing.assert_array_equal(
        np.asarray(prior.covariance[0]), np.asarray(odometry_covariance(WHEEL, wheel[0]))
    )
    for name in ("increment", "covariance"):
        np.testing.assert_array_equal(
            np.asarray(getattr(prior, name)[1:]), np.asarray(getattr(fused, name)[1:])
        )
    assert prior.gaussian.tolist() == [False, True, True, False]
    poses, key = jnp.zeros((500, 3)), jax.random.key(3)
    step = jax.tree_util.tree_map(lambda x: x[0], prior)
    np.testing.assert_array_equal(
        np.asarray(MODEL.sample(key, poses, step)),
        np.asarray(MODEL.base.sample(jax.random.split(key)[0], poses, (wheel[0], False))),
    )
    with pytest.raises(ValueError, match="agreed must be one of fuse, wheel, got 'x'"):
        motion_priors(wheel, missing, laser, laser_cov, no_match, WHEEL, agreed="x")


def _step(gaussian: bool, missing: bool = False) -> MotionPrior:
    cov = jnp.array([[4e-3, 1e-3, 0.0], [1e-3, 2e-3, 0.0], [0.0, 0.0, 1e-3]])
    return MotionPrior(jnp.array([0.4, -0.1, 0.3]), cov, jnp.bool_(gaussian), jnp.bool_(missing))


def test_gaussian_step_log_prob_is_the_multivariate_normal():
    step = _step(True)
    poses = jnp.array([[1.0, 2.0, 0.5], [0.0, 0.0, -3.0], [2.0, -1.0, 3.1]])
    moved = MODEL.sample(jax.random.key(3), poses, step)
    error = np.asarray(geometry.relative_pose(poses, moved) - step.increment[None], np.float64)
    error[:, 2] = geometry.wrap_angle_np(error[:, 2])
    cov = 2.0 * np.asarray(step.covariance, np.float64) + np.diag(np.square([0.01, 0.01, 0.005]))
    expected = multivariate_normal(np.zeros(3), cov).logpdf(error)
    np.testing.assert_allclose(np.asarray(MODEL.log_prob(moved, poses, step)), expected, rtol=1e-4)


def test_gaussian_step_spread_is_the_step_covariance():
    step = _step(True)
    poses = jnp.tile(jnp.array([[1.0, 2.0, 0.5]]), (100_000, 1))
    moved = MODEL.sample(jax.random.key(4), poses, step)
    error = np.asarray(geometry.relative_pose(poses, moved) - step.increment[None])
    np.testing.assert_allclose(error.mean(axis=0), 0.0, atol=1e-3)
    np.testing.assert_allclose(
        np.cov(error.T), np.asarray(MODEL.step_covariance(step)), rtol=0.03, atol=2e-5
    )


@pytest.mark.slow
@pytest.mark.parametrize("missing", [False, True])
def test_base_fraction_mixes_the_base_model_into_gaussian_steps(missing):
    """``base_fraction=a``: each particle of a Gaussian step is either the plain model's
    Gaussian draw or the base model's draw (the same keys), about a of them the base's;
    the density is ``(1 - a) N + a p_base``."""
    a = 0.25
    mixed = FusedMotionModel.create(MODEL.base, 2.0, MODEL.floor_std, base_fraction=a)
    step, key = _step(True, missing), jax.random.key(5)
    poses = jnp.tile(jnp.array([[1.0, 2.0, 0.5]]), (20_000, 1))
    moved = np.asarray(mixed.sample(key, poses, step))
    gaussian = np.asarray(MODEL.sample(key, poses, step))
    base = np.asarray(MODEL.base.sample(jax.random.split(key)[0], poses, (step.increment, missing)))
    from_base = np.all(moved == base, axis=-1)
    assert np.all(from_base | np.all(moved == gaussian, axis=-1))
    assert abs(from_base.mean() - a) < 0.02
    new = jnp.asarray(moved[:50])
    expected = np.logaddexp(
        np.log(1 - a) + np.asarray(MODEL.log_prob(new, poses[:50], step), np.float64),
        np.log(a) + np.asarray(MODEL.base.log_prob(new, poses[:50], (step.increment, missing))),
    )
    np.testing.assert_allclose(
        np.asarray(mixed.log_prob(new, poses[:50], step)), expected, rtol=1e-5
    )
    # A non-Gaussian step is the base model's, as without the mixture.
    plain_step = _step(False, missing)
    np.testing.assert_array_equal(
        np.asarray(mixed.sample(key, poses, plain_step)),
        np.asarray(MODEL.sample(key, poses, plain_step)),
    )
    with pytest.raises(ValueError, match=r"base_fraction must be in \[0, 1\)"):
        FusedMotionModel.create(MODEL.base, base_fraction=1.0)


@pytest.mark.parametrize("missing", [False, True])
def test_other_steps_are_the_base_models_exactly(missing):
    step = _step(False, missing)
    poses = jnp.array([[1.0, 2.0, 0.5], [0.0, 0.0, -3.0]])
    key = jax.random.key(5)
    moved = MODEL.sample(key, poses, step)
    base_key, _ = jax.random.split(key)
    control = (step.increment, step.missing)
    np.testing.assert_array_equal(
        np.asarray(moved), np.asarray(MODEL.base.sample(base_key, poses, control))
    )
    np.testing.assert_array_equal(
        np.asarray(MODEL.log_prob(moved, poses, step)),
        np.asarray(MODEL.base.log_prob(moved, poses, control)),
    )


@pytest.mark.slow
def test_jit_and_vmap_over_steps():
    steps = jax.tree.map(lambda a, b: jnp.stack([a, b]), _step(True), _step(False))
    poses = jnp.zeros((7, 3))
    keys = jax.random.split(jax.random.key(6), 2)
    batched = jax.jit(jax.vmap(MODEL.sample, in_axes=(0, None, 0)))(keys, poses, steps)
    for i, step in enumerate([_step(True), _step(False)]):
        one = MODEL.sample(keys[i], poses, step)
        np.testing.assert_allclose(np.asarray(batched[i]), np.asarray(one), atol=1e-6)


def test_bad_input_is_named():
    wheel, missing, laser, laser_cov, no_match = _inputs()
    with pytest.raises(
        ValueError, match="motion source must be one of wheel, laser, fused, got 'gps'"
    ):
        motion_priors(wheel, missing, laser, laser_cov, no_match, WHEEL, source="gps")
    with pytest.raises(ValueError, match=r"laser_covariances must have shape \[T, 3, 3\]"):
        motion_priors(wheel, missing, laser, laser_cov[:, :2], no_match, WHEEL)
    with pytest.raises(ValueError, match="control must be a MotionPrior"):
        MODEL.sample(jax.random.key(0), jnp.zeros((3, 3)), (jnp.zeros(3), jnp.bool_(False)))
    with pytest.raises(ValueError, match="fused motion inflation must be a positive number, got 0"):
        FusedMotionModel.create(MODEL.base, inflation=0)
