"""Linear-Gaussian motion and sensor models, the Kalman filter (against a NumPy float64
brute force and finite differences), the bootstrap particle filter against the Kalman
filter, and the landmark range model."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxloc.filters import particle_filter, run
from jaxloc.filters.kalman import kalman_filter, kalman_filter_from_models
from jaxloc.motion import OdometryMotionModel
from jaxloc.motion.linear import LinearGaussianMotionModel
from jaxloc.sensors.landmarks import LandmarkRangeModel, LandmarkRanges, landmark_distances
from jaxloc.sensors.linear import LinearGaussianSensor

A2 = np.array([[1.0, 0.1], [-0.05, 0.9]])
B2 = np.array([[0.5], [1.0]])
H2 = np.array([[1.0, 0.0]])
M0 = np.array([0.3, -0.2])
P0 = np.array([[0.5, 0.1], [0.1, 0.3]])


# ============================================================================ NumPy reference


def joint_gaussian(A, b_seq, Q, H, R, m0, P0, num_steps):
    """Mean and covariance of the stacked ``x_1:T`` and ``z_1:T`` (float64, direct).

    The latent vector is ``(x_0, w_1..w_T)`` (independent Gaussians); each
    ``x_t = A^t x_0 + sum_{s<=t} A^{t-s} (b_s + w_s)`` is a linear map of it.
    """
    d, k = A.shape[0], H.shape[0]
    latent_cov = np.zeros(((num_steps + 1) * d,) * 2)
    latent_cov[:d, :d] = P0
    for s in range(1, num_steps + 1):
        latent_cov[s * d : (s + 1) * d, s * d : (s + 1) * d] = Q
    latent_mean = np.concatenate([m0, np.zeros(num_steps * d)])
    maps = np.zeros((num_steps, d, (num_steps + 1) * d))
    offsets = np.zeros((num_steps, d))
    for t in range(1, num_steps + 1):
        maps[t - 1][:, :d] = np.linalg.matrix_power(A, t)
        for s in range(1, t + 1):
            power = np.linalg.matrix_power(A, t - s)
            maps[t - 1][:, s * d : (s + 1) * d] = power
            offsets[t - 1] += power @ b_seq[s - 1]
    x_map = maps.reshape(num_steps * d, -1)
    x_mean = x_map @ latent_mean + offsets.reshape(-1)
    x_cov = x_map @ latent_cov @ x_map.T
    big_h = np.kron(np.eye(num_steps), H)
    z_mean = big_h @ x_mean
    z_cov = big_h @ x_cov @ big_h.T + np.kron(np.eye(num_steps), R)
    xz_cov = x_cov @ big_h.T
    return x_mean, x_cov, z_mean, z_cov, xz_cov, d, k


def brute_force(A, b_seq, Q, H, R, m0, P0, zs):
    """``log p(z_1:T)`` and the filtered ``E[x_t | z_1:t]``, ``Cov[x_t | z_1:t]``."""
    num_steps = zs.shape[0]
    x_mean, x_cov, z_mean, z_cov, xz_cov, d, k = joint_gaussian(
        A, b_seq, Q, H, R, m0, P0, num_steps
    )
    z = zs.reshape(-1)
    log_evidence = stats.multivariate_normal(z_mean, z_cov).logpdf(z)
    means, covs = [], []
    for t in range(1, num_steps + 1):
        xs = slice((t - 1) * d, t * d)
        zt = slice(0, t * k)
        gain = np.linalg.solve(z_cov[zt, zt], xz_cov[xs, zt].T).T
        means.append(x_mean[xs] + gain @ (z[zt] - z_mean[zt]))
        covs.append(x_cov[xs, xs] - gain @ xz_cov[xs, zt].T)
    return log_evidence, np.stack(means), np.stack(covs)


def simulate(motion, sensor, m0, P0, controls, seed):
    """A trajectory and observations of the linear model (NumPy, float64)."""
    rng = np.random.default_rng(seed)
    A = np.asarray(motion.transition, np.float64)
    q_std = np.asarray(motion.noise_std, np.float64)
    H = np.asarray(sensor.observation_matrix, np.float64)
    r_std = np.asarray(sensor.noise_std, np.float64)
    x = rng.multivariate_normal(m0, P0)
    zs = []
    for u in controls:
        x = A @ x + np.asarray(motion.offset(jnp.asarray(u)), np.float64)
        x = x + q_std * rng.standard_normal(x.shape)
        zs.append(H @ x + r_std * rng.standard_normal(H.shape[0]))
    return np.stack(zs)


def plain_estimator(particles, log_weights):
    """Weighted mean and covariance (no heading)."""
    w = jax.nn.softmax(log_weights)
    mean = w @ particles
    residual = particles - mean[None, :]
    return mean, (w[:, None] * residual).T @ residual


# ============================================================================ Kalman filter


@pytest.mark.parametrize("dim", [1, 2])
def test_kalman_matches_brute_force(dim):
    num_steps = 3
    if dim == 1:
        A, B, H = np.array([[0.8]]), np.array([[1.0]]), np.array([[1.5]])
        m0, p0 = np.array([0.4]), np.array([[0.7]])
    else:
        A, B, H, m0, p0 = A2, B2, H2, M0, P0
    motion = LinearGaussianMotionModel.create(A, noise_std=[0.3, 0.2][:dim], control_matrix=B)
    sensor = LinearGaussianSensor.create(H, noise_std=0.4)
    controls = np.array([[0.5], [-0.2], [1.0]])
    zs = simulate(motion, sensor, m0, p0, controls, seed=dim)
    b_seq = controls @ B.T
    Q = np.diag(np.asarray(motion.noise_std, np.float64) ** 2)
    R = np.diag(np.asarray(sensor.noise_std, np.float64) ** 2)
    ref_log_z, ref_means, ref_covs = brute_force(A, b_seq, Q, H, R, m0, p0, zs)

    with jax.enable_x64(True):
        means, covs, log_z = jax.jit(kalman_filter)(A, b_seq, Q, H, R, m0, p0, zs)
        assert log_z.dtype == jnp.float64
        np.testing.assert_allclose(float(log_z), ref_log_z, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(np.asarray(means), ref_means, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(np.asarray(covs), ref_covs, rtol=1e-9, atol=1e-10)

    # float32 (the default) with the models' own parameters and the control matrix.
    means32, covs32, log_z32 = kalman_filter_from_models(
        motion,
        sensor,
        jnp.asarray(m0, jnp.float32),
        jnp.asarray(p0, jnp.float32),
        jnp.asarray(zs, jnp.float32),
        jnp.asarray(controls, jnp.float32),
    )
    assert log_z32.dtype == jnp.float32 and means32.shape == (num_steps, dim)
    assert covs32.shape == (num_steps, dim, dim)
    np.testing.assert_allclose(float(log_z32), ref_log_z, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(np.asarray(means32), ref_means, atol=1e-4)


def test_kalman_gradient_matches_finite_differences():
    zs = simulate(
        LinearGaussianMotionModel.create(A2, noise_std=[0.3, 0.2]),
        LinearGaussianSensor.create(H2, noise_std=0.4),
        M0,
        P0,
        np.zeros((6, 2)),
        seed=5,
    )
    with jax.enable_x64(True):
        motion = LinearGaussianMotionModel.create(A2, noise_std=[0.3, 0.2], dtype=jnp.float64)
        sensor = LinearGaussianSensor.create(H2, noise_std=0.4, dtype=jnp.float64)

        def log_evidence(motion_log_std, sensor_log_std):
            m = motion.replace(log_noise_std=motion_log_std)
            s = sensor.replace(log_noise_std=sensor_log_std)
            return kalman_filter_from_models(m, s, M0, P0, zs)[2]

        theta_m, theta_s = motion.log_noise_std, sensor.log_noise_std
        grad_m, grad_s = jax.jit(jax.grad(log_evidence, argnums=(0, 1)))(theta_m, theta_s)
        log_evidence = jax.jit(log_evidence)
        h = 1e-5
        for theta, grad, which in ((theta_m, grad_m, 0), (theta_s, grad_s, 1)):
            for i in range(theta.shape[0]):
                step = jnp.zeros_like(theta).at[i].set(h)
                args_plus = [theta_m, theta_s]
                args_minus = [theta_m, theta_s]
                args_plus[which] = theta + step
                args_minus[which] = theta - step
                fd = (log_evidence(*args_plus) - log_evidence(*args_minus)) / (2 * h)
                np.testing.assert_allclose(float(grad[i]), float(fd), rtol=1e-6, atol=1e-8)
        assert np.linalg.norm(np.asarray(grad_m)) > 1e-2  # a non-trivial gradient
        assert np.linalg.norm(np.asarray(grad_s)) > 1e-2


def test_kalman_rejects_bad_shapes():
    zs = np.zeros((3, 1))
    with pytest.raises(ValueError, match="H must be"):
        kalman_filter(A2, None, np.eye(2), np.ones((1, 3)), np.eye(1), M0, P0, zs)
    with pytest.raises(ValueError, match="observations must be"):
        kalman_filter(A2, None, np.eye(2), H2, np.eye(1), M0, P0, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="b_seq"):
        kalman_filter(A2, np.zeros((2, 2)), np.eye(2), H2, np.eye(1), M0, P0, zs)


# ================================================================ particle filter vs Kalman


@pytest.fixture(scope="module")
def pf_vs_kalman():
    num_steps, num_particles, num_seeds = 25, 1000, 32
    motion = LinearGaussianMotionModel.create(A2, noise_std=[0.3, 0.2])
    sensor = LinearGaussianSensor.create(H2, noise_std=0.4)
    controls = np.zeros((num_steps, 2), np.float32)
    controls[:, 0] = 0.05  # a constant drift, as an additive offset b_t
    zs = simulate(motion, sensor, M0, P0, controls, seed=11).astype(np.float32)
    kf_means, kf_covs, kf_log_z = kalman_filter_from_models(
        motion,
        sensor,
        jnp.asarray(M0, jnp.float32),
        jnp.asarray(P0, jnp.float32),
        jnp.asarray(zs),
        jnp.asarray(controls),
    )
    pf = particle_filter(
        motion, sensor, resampler="systematic", ess_threshold=1.0, estimator=plain_estimator
    )
    chol = np.linalg.cholesky(P0).astype(np.float32)

    @jax.jit
    def one_seed(key):
        key_init, key_run = jax.random.split(key)
        eps = jax.random.normal(key_init, (num_particles, 2))
        particles = jnp.asarray(M0, jnp.float32)[None, :] + eps @ chol.T
        state = pf.init(key_init, particles)
        final, infos, _ = run(pf, key_run, state, jnp.asarray(controls), jnp.asarray(zs))
        return final.log_evidence, infos.mean, infos.covariance

    keys = jax.random.split(jax.random.key(3), num_seeds)
    log_z, means, covs = jax.vmap(one_seed)(keys)
    return {
        "kf": (np.asarray(kf_means), np.asarray(kf_covs), float(kf_log_z)),
        "pf": (np.asarray(log_z), np.asarray(means), np.asarray(covs)),
    }


@pytest.mark.slow
def test_particle_filter_log_evidence_matches_kalman(pf_vs_kalman):
    _, _, kf_log_z = pf_vs_kalman["kf"]
    log_z, _, _ = pf_vs_kalman["pf"]
    assert np.all(np.isfinite(log_z))
    standard_error = np.std(log_z, ddof=1) / math.sqrt(log_z.shape[0])
    # E[log Z_hat] = log Z - Var/2 + ...: a small negative bias, well inside the band.
    assert abs(np.mean(log_z) - kf_log_z) < 4.0 * standard_error + 0.02, (
        np.mean(log_z),
        kf_log_z,
        standard_error,
    )
    assert np.std(log_z) < 0.5  # N = 1000 particles: a low-variance estimate


def test_particle_filter_moments_match_kalman(pf_vs_kalman):
    kf_means, kf_covs, _ = pf_vs_kalman["kf"]
    _, means, covs = pf_vs_kalman["pf"]
    kf_std = np.sqrt(np.diagonal(kf_covs, axis1=1, axis2=2))  # [T, D]
    # Every seed: within a fraction of the posterior std (Monte Carlo error ~ 1/sqrt(N)).
    assert np.max(np.abs(means - kf_means[None]) / kf_std[None]) < 0.3
    # Averaged over seeds: much closer.
    assert np.max(np.abs(means.mean(0) - kf_means) / kf_std) < 0.06
    np.testing.assert_allclose(covs.mean(0), kf_covs, rtol=0.1, atol=2e-3)


# ============================================================================ model consistency


def test_motion_sample_and_log_prob_are_consistent():
    motion = LinearGaussianMotionModel.create(A2, noise_std=[0.3, 0.1], control_matrix=B2)
    x = jnp.tile(jnp.array([[1.0, -2.0]]), (40_000, 1))
    u = jnp.array([0.7])
    samples = np.asarray(jax.jit(motion.sample)(jax.random.key(0), x, u), np.float64)
    expected_mean = A2 @ np.array([1.0, -2.0]) + B2 @ np.array([0.7])
    q = np.diag([0.09, 0.01])
    se = np.sqrt(np.diag(q) / samples.shape[0])
    assert np.all(np.abs(samples.mean(0) - expected_mean) < 4.0 * se)
    np.testing.assert_allclose(np.cov(samples.T), q, rtol=0.03, atol=5e-4)
    # log_prob is the Gaussian density of those samples.
    log_prob = np.asarray(motion.log_prob(jnp.asarray(samples[:50], jnp.float32), x[:50], u))
    reference = stats.multivariate_normal(expected_mean, q).logpdf(samples[:50])
    np.testing.assert_allclose(log_prob, reference, rtol=1e-4, atol=1e-4)
    # Without a control matrix the control is an additive offset; None means zero.
    plain = LinearGaussianMotionModel.create(A2, noise_std=0.2)
    np.testing.assert_allclose(
        plain.mean(x[:2], jnp.array([1.0, 2.0])), plain.mean(x[:2]) + jnp.array([[1.0, 2.0]])
    )


def test_motion_sample_is_reparameterised():
    motion = LinearGaussianMotionModel.create(np.eye(2), noise_std=[0.5, 2.0])
    x = jnp.zeros((20_000, 2))
    key = jax.random.key(1)
    eps = jax.random.normal(key, x.shape)
    np.testing.assert_allclose(motion.sample(key, x), eps * jnp.array([[0.5, 2.0]]), rtol=1e-6)

    # d/d log s of E[x'^2] = 2 s^2, pathwise through the samples.
    def second_moment(log_std):
        return jnp.mean(motion.replace(log_noise_std=log_std).sample(key, x) ** 2, axis=0).sum()

    grad = np.asarray(jax.grad(second_moment)(motion.log_noise_std))
    np.testing.assert_allclose(grad, 2.0 * np.array([0.25, 4.0]), rtol=0.05)


def test_sensor_sample_and_log_likelihood_are_consistent():
    h = np.array([[1.0, 0.5], [0.0, 2.0], [1.0, 1.0]])
    sensor = LinearGaussianSensor.create(h, noise_std=[0.2, 0.5, 1.0])
    state = jnp.array([0.5, -1.0])
    keys = jax.random.split(jax.random.key(2), 40_000)
    zs = np.asarray(jax.jit(jax.vmap(sensor.sample, in_axes=(0, None)))(keys, state), np.float64)
    r = np.diag([0.04, 0.25, 1.0])
    se = np.sqrt(np.diag(r) / zs.shape[0])
    assert np.all(np.abs(zs.mean(0) - h @ np.array([0.5, -1.0])) < 4.0 * se)
    np.testing.assert_allclose(np.cov(zs.T), r, rtol=0.03, atol=5e-3)
    particles = jax.random.normal(jax.random.key(3), (64, 2))
    z = jnp.asarray(zs[0], jnp.float32)
    log_lik = np.asarray(jax.jit(sensor.log_likelihood)(z, particles))
    reference = np.array(
        [stats.multivariate_normal(h @ p, r).logpdf(zs[0]) for p in np.asarray(particles, float)]
    )
    np.testing.assert_allclose(log_lik, reference, rtol=1e-4, atol=1e-4)


def test_linear_models_reject_bad_inputs():
    with pytest.raises(ValueError, match="square"):
        LinearGaussianMotionModel.create(np.ones((2, 3)))
    with pytest.raises(ValueError, match="shape"):
        LinearGaussianMotionModel.create(np.ones(3))
    with pytest.raises(ValueError, match="noise_std"):
        LinearGaussianMotionModel.create(np.eye(2), noise_std=-0.1)
    with pytest.raises(ValueError, match="noise_std"):
        LinearGaussianMotionModel.create(np.eye(2), noise_std=[0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="finite"):
        LinearGaussianMotionModel.create([[1.0, np.nan], [0.0, 1.0]])
    with pytest.raises(ValueError, match="control_matrix"):
        LinearGaussianMotionModel.create(np.eye(2), control_matrix=np.ones((3, 1)))
    with pytest.raises(ValueError, match="control"):
        LinearGaussianMotionModel.create(np.eye(2)).sample(
            jax.random.key(0), jnp.zeros((4, 2)), jnp.zeros(3)
        )
    with pytest.raises(ValueError, match="noise_std"):
        LinearGaussianSensor.create(np.eye(2), noise_std=0.0)
    with pytest.raises(ValueError, match="observation_matrix"):
        LinearGaussianSensor.create(np.ones(2))
    with pytest.raises(ValueError, match="observation"):
        LinearGaussianSensor.create(np.eye(2)).log_likelihood(jnp.zeros(3), jnp.zeros((4, 2)))


# ============================================================================ landmarks


LANDMARKS = np.array([[0.0, 0.0], [4.0, 1.0], [-2.0, 3.0], [1.0, -3.0]], np.float32)


def np_landmark_log_likelihood(ranges, particles, landmarks, std, mask):
    d = np.sqrt(np.sum((particles[:, None, :2] - landmarks[None, :, :]) ** 2, axis=-1))
    log_density = stats.norm(d, std).logpdf(np.asarray(ranges, np.float64)[None, :])
    return np.sum(np.where(mask[None, :], log_density, 0.0), axis=-1)


@pytest.mark.slow
def test_landmark_log_likelihood_matches_numpy():
    model = LandmarkRangeModel.create(range_std=0.3)
    rng = np.random.default_rng(0)
    poses = rng.normal(size=(50, 3)).astype(np.float32)
    ranges = np.array([1.0, 3.5, 2.0, 4.2], np.float32)
    mask = np.array([True, False, True, True])
    full = np.ones(4, bool)
    log_lik = jax.jit(model.log_likelihood)(jnp.asarray(ranges), poses, LANDMARKS)
    np.testing.assert_allclose(
        log_lik,
        np_landmark_log_likelihood(ranges, poses.astype(float), LANDMARKS, 0.3, full),
        rtol=1e-5,
        atol=1e-4,
    )
    reference = np_landmark_log_likelihood(ranges, poses.astype(float), LANDMARKS, 0.3, mask)
    # Missing ranges: a mask argument, a LandmarkRanges observation, or NaN.
    masked = model.log_likelihood(jnp.asarray(ranges), poses, LANDMARKS, mask=jnp.asarray(mask))
    as_tuple = jax.jit(model.log_likelihood)(LandmarkRanges(ranges, mask), poses, LANDMARKS)
    with_nan = model.log_likelihood(jnp.asarray(np.where(mask, ranges, np.nan)), poses, LANDMARKS)
    for value in (masked, as_tuple, with_nan):
        np.testing.assert_allclose(value, reference, rtol=1e-5, atol=1e-4)
    # Positions [N, 2] score like poses; landmarks may live in the model.
    stored = LandmarkRangeModel.create(range_std=0.3, landmarks=LANDMARKS)
    np.testing.assert_allclose(
        stored.log_likelihood(jnp.asarray(ranges), poses[:, :2]), log_lik, rtol=1e-6
    )
    # vmap over scans; gradients finite even on a landmark.
    scans = jnp.stack([jnp.asarray(ranges), jnp.asarray(ranges) + 0.5])
    batched = jax.vmap(model.log_likelihood, in_axes=(0, None, None))(scans, poses, LANDMARKS)
    assert batched.shape == (2, 50)
    np.testing.assert_allclose(batched[0], log_lik, rtol=1e-6)
    on_landmark = jnp.zeros((1, 3))
    grad = jax.grad(lambda p: model.log_likelihood(jnp.asarray(ranges), p, LANDMARKS).sum())(
        on_landmark
    )
    assert np.all(np.isfinite(np.asarray(grad)))
    assert landmark_distances(on_landmark, LANDMARKS)[0, 0] == 0.0


@pytest.mark.slow
def test_landmark_log_likelihood_derivatives_match_finite_differences():
    """The written-out derivative rule (custom_jvp) against central differences in
    float64, for every input, in reverse and forward mode, with a masked range and a
    particle on a landmark."""
    from jaxloc.sensors.landmarks import range_log_likelihood

    with jax.enable_x64(True):
        rng = np.random.default_rng(3)
        observed = jnp.asarray([True, False, True, True])
        ranges = jnp.where(observed, jnp.asarray(rng.uniform(1.0, 5.0, 4)), 0.0)
        positions = jnp.asarray(rng.normal(size=(6, 2)))
        landmarks = jnp.asarray(LANDMARKS, jnp.float64)
        log_std = jnp.asarray(-0.4)
        weights = jnp.asarray(rng.normal(size=6))

        def loss(z, p, marks, s):
            return jnp.sum(weights * range_log_likelihood(z, observed, p, marks, s))

        args = [ranges, positions, landmarks, log_std]
        grads = jax.grad(loss, argnums=(0, 1, 2, 3))(*args)
        eps = 1e-6
        for which, (arg, grad) in enumerate(zip(args, grads, strict=True)):
            flat = np.asarray(arg, np.float64).reshape(-1)
            numeric = np.empty_like(flat)
            for i in range(flat.size):
                up, down = flat.copy(), flat.copy()
                up[i] += eps
                down[i] -= eps
                plus = [*args[:which], jnp.asarray(up.reshape(np.shape(arg))), *args[which + 1 :]]
                minus = [
                    *args[:which],
                    jnp.asarray(down.reshape(np.shape(arg))),
                    *args[which + 1 :],
                ]
                numeric[i] = (float(loss(*plus)) - float(loss(*minus))) / (2 * eps)
            if which == 0:  # an unobserved range has no effect
                assert numeric[1] == 0.0 and float(grad[1]) == 0.0
            np.testing.assert_allclose(np.asarray(grad).reshape(-1), numeric, atol=1e-6)
        forward = jax.jacfwd(
            lambda p: range_log_likelihood(ranges, observed, p, landmarks, log_std)
        )
        reverse = jax.jacrev(
            lambda p: range_log_likelihood(ranges, observed, p, landmarks, log_std)
        )
        np.testing.assert_allclose(forward(positions), reverse(positions), atol=1e-12)
        on_landmark = positions.at[0].set(landmarks[0])
        grad = jax.grad(lambda p: loss(ranges, p, landmarks, log_std))(on_landmark)
        assert np.all(np.isfinite(np.asarray(grad)))


@pytest.mark.slow
def test_landmark_log_likelihood_unrolled_and_array_forms_agree(monkeypatch):
    """Small maps sum landmark by landmark, large ones as one [N, L] array. In float64
    both primal forms give the same value, and automatic differentiation of each (the
    written-out rule bypassed) gives the derivatives of the rule; a 40-landmark map (the
    array form) matches scipy."""
    from jaxloc.sensors import landmarks as landmarks_lib

    rng = np.random.default_rng(5)
    with jax.enable_x64(True):
        observed = jnp.asarray([True, False, True, True])
        ranges = jnp.where(observed, jnp.asarray(rng.uniform(1.0, 5.0, 4)), 0.0)
        positions = jnp.asarray(rng.normal(size=(7, 2)))
        args = (ranges, positions, jnp.asarray(LANDMARKS, jnp.float64), jnp.asarray(-0.2))
        weights = jnp.asarray(rng.normal(size=7))

        def value_and_grads(function):
            def loss(z, p, marks, s):
                return jnp.sum(weights * function(z, observed, p, marks, s))

            return function(args[0], observed, *args[1:]), jax.grad(loss, argnums=(0, 1, 2, 3))(
                *args
            )

        rule_value, rule_grads = value_and_grads(landmarks_lib.range_log_likelihood)
        forms = [value_and_grads(landmarks_lib._range_log_likelihood_value)]  # unrolled
        monkeypatch.setattr(landmarks_lib, "_UNROLL_LANDMARKS", 0)
        forms.append(value_and_grads(landmarks_lib._range_log_likelihood_value))  # [N, L]
        for value, grads in forms:
            np.testing.assert_allclose(value, rule_value, rtol=1e-13)
            for autodiff, rule in zip(grads, rule_grads, strict=True):
                np.testing.assert_allclose(autodiff, rule, rtol=1e-11, atol=1e-12)
    monkeypatch.undo()
    many = rng.uniform(-10.0, 10.0, (40, 2)).astype(np.float32)
    assert many.shape[0] > landmarks_lib._UNROLL_LANDMARKS
    poses = rng.normal(size=(30, 3)).astype(np.float32)
    ranges = rng.uniform(1.0, 15.0, 40).astype(np.float32)
    mask = rng.uniform(size=40) > 0.2
    model = LandmarkRangeModel.create(range_std=0.5)
    value = jax.jit(model.log_likelihood)(LandmarkRanges(ranges, mask), poses, many)
    reference = np_landmark_log_likelihood(ranges, poses.astype(float), many, 0.5, mask)
    np.testing.assert_allclose(value, reference, rtol=1e-5, atol=1e-3)


def test_landmark_sample_statistics():
    model = LandmarkRangeModel.create(range_std=0.2, landmarks=LANDMARKS)
    pose = jnp.array([1.0, 0.5, 0.3])
    states = jnp.tile(pose[None, :], (20_000, 1))
    zs = np.asarray(jax.jit(model.simulate)(jax.random.key(0), states))
    true = np.sqrt(np.sum((np.asarray(pose[:2])[None, :] - LANDMARKS) ** 2, axis=1))
    assert zs.shape == (20_000, 4)
    assert np.all(np.abs(zs.mean(0) - true) < 4.0 * 0.2 / math.sqrt(20_000))
    np.testing.assert_allclose(zs.std(0), 0.2, rtol=0.03)
    single = model.sample(jax.random.key(1), pose, jnp.asarray(LANDMARKS))
    assert single.shape == (4,)


def test_landmark_model_rejects_bad_inputs():
    with pytest.raises(ValueError, match="range_std"):
        LandmarkRangeModel.create(range_std=-1.0)
    with pytest.raises(ValueError, match="landmarks"):
        LandmarkRangeModel.create(landmarks=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="landmarks"):
        LandmarkRangeModel.create(landmarks=np.zeros(2))
    model = LandmarkRangeModel.create()
    with pytest.raises(ValueError, match="landmark positions"):
        model.log_likelihood(jnp.zeros(4), jnp.zeros((5, 3)))
    with pytest.raises(ValueError, match="one per landmark"):
        model.log_likelihood(jnp.zeros(3), jnp.zeros((5, 3)), LANDMARKS)
    with pytest.raises(ValueError, match="particles"):
        model.log_likelihood(jnp.zeros(4), jnp.zeros((5, 1)), LANDMARKS)


@pytest.mark.slow
def test_landmark_particle_filter_tracks_the_robot():
    """Odometry motion + landmark ranges in the filter (world = landmarks)."""
    num_steps, num = 30, 500
    motion = OdometryMotionModel.create(alphas=(0.02, 0.02, 0.02, 0.02))
    sensor = LandmarkRangeModel.create(range_std=0.2)
    increment = jnp.array([0.2, 0.0, 0.05])
    # The true path: the noise-free increment composed onto the pose.
    pose, poses = np.zeros(3), []
    for _ in range(num_steps):
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pose = pose + np.array([0.2 * c, 0.2 * s, 0.05])
        poses.append(pose)
    poses = jnp.asarray(np.stack(poses), jnp.float32)
    ranges = sensor.simulate(jax.random.key(5), poses, jnp.asarray(LANDMARKS))
    pf = particle_filter(motion, sensor, "systematic", ess_threshold=1.0)
    particles = 0.1 * jax.random.normal(jax.random.key(6), (num, 3))
    state = pf.init(jax.random.key(0), particles)
    controls = jnp.tile(increment[None, :], (num_steps, 1))
    final, infos, _ = jax.jit(lambda s: run(pf, jax.random.key(7), s, controls, ranges, LANDMARKS))(
        state
    )
    error = np.linalg.norm(np.asarray(infos.mean[:, :2] - poses[:, :2]), axis=1)
    assert np.isfinite(float(final.log_evidence))
    assert np.max(error) < 0.3, error
