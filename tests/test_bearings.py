"""Pose from bearings (jaxloc.solvers.bearings) and the AoA likelihood (sensors.aoa_model)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import optimize, stats

from jaxloc.filters import particle_filter
from jaxloc.filters.particle_filter import run
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import AoAModel, AoAPeaks
from jaxloc.solvers import (
    bearing_pose_fix,
    bearing_pose_fix_candidates,
    bearing_residuals,
    bearings_from_pose,
)

ANCHORS = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0], [5.0, -3.0]], np.float32)


@pytest.fixture(scope="module")
def poses():
    rng = np.random.default_rng(0)
    return np.c_[
        rng.uniform(0.5, 9.5, 64), rng.uniform(0.5, 7.5, 64), rng.uniform(-3.1, 3.1, 64)
    ].astype(np.float32)


@pytest.fixture(scope="module")
def batched_fix():
    return jax.jit(jax.vmap(lambda b, m: bearing_pose_fix(b, ANCHORS, m)))


def angle_error(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi)


@pytest.mark.slow
def test_exact_bearings_give_the_pose(poses, batched_fix):
    alpha = bearings_from_pose(jnp.asarray(poses), ANCHORS)  # [B, K]
    fix = batched_fix(alpha, jnp.ones(alpha.shape, bool))
    assert bool(fix.valid.all())
    np.testing.assert_allclose(np.asarray(fix.pose[:, :2]), poses[:, :2], atol=1e-3)
    assert angle_error(fix.pose[:, 2], poses[:, 2]).max() < 1e-4
    assert float(fix.rms_residual.max()) < 1e-4
    # The model's convention: a device at the origin facing +y sees an anchor on +x at -90 deg.
    seen = bearings_from_pose(jnp.array([0.0, 0.0, math.pi / 2]), jnp.array([[3.0, 0.0]]))
    np.testing.assert_allclose(np.asarray(seen), [-math.pi / 2], atol=1e-6)


@pytest.mark.slow
def test_noisy_fix_matches_scipy_least_squares(poses, batched_fix):
    rng = np.random.default_rng(1)
    alpha = np.asarray(bearings_from_pose(jnp.asarray(poses[:12]), ANCHORS))
    alpha = alpha + rng.normal(0.0, 0.03, alpha.shape).astype(np.float32)
    fix = batched_fix(jnp.asarray(alpha), jnp.ones(alpha.shape, bool))
    for b in range(12):

        def residual(p, b=b):
            bearing = np.arctan2(ANCHORS[:, 1] - p[1], ANCHORS[:, 0] - p[0])
            return (alpha[b] + p[2] - bearing + np.pi) % (2 * np.pi) - np.pi

        ref = optimize.least_squares(residual, poses[b].astype(np.float64), xtol=1e-12).x
        np.testing.assert_allclose(np.asarray(fix.pose[b, :2]), ref[:2], atol=2e-3)
        assert angle_error(fix.pose[b, 2], ref[2]) < 5e-4
        rms = np.sqrt(np.mean(residual(ref) ** 2))
        assert float(fix.rms_residual[b]) == pytest.approx(rms, rel=1e-2, abs=1e-5)


@pytest.mark.slow
def test_mask_drops_bearings_and_too_few_is_flagged(poses, batched_fix):
    alpha = bearings_from_pose(jnp.asarray(poses[:4]), ANCHORS)
    garbage = alpha.at[:, 1].set(2.5)  # a wrong bearing, masked out
    mask = jnp.ones(alpha.shape, bool).at[:, 1].set(False)
    fix = batched_fix(garbage, mask)
    np.testing.assert_allclose(np.asarray(fix.pose[:, :2]), poses[:4, :2], atol=1e-3)
    assert np.all(np.asarray(fix.num_used) == 4)
    # Under jit a mask with 2 bearings cannot raise: flagged, finite, zero pose.
    two = jnp.zeros(alpha.shape, bool).at[:, :2].set(True)
    fix = batched_fix(alpha, two)
    assert not bool(fix.valid.any())
    assert np.all(np.asarray(fix.pose) == 0.0) and np.all(np.isinf(np.asarray(fix.rms_residual)))
    # Concrete inputs raise.
    with pytest.raises(ValueError, match="at least 3 bearings"):
        bearing_pose_fix(alpha[0, :2], ANCHORS[:2])
    with pytest.raises(ValueError, match="one entry per anchor"):
        bearing_pose_fix(alpha[0, :3], ANCHORS)
    with pytest.raises(ValueError, match="non-finite"):
        bearing_pose_fix(alpha[0].at[0].set(jnp.nan), ANCHORS)
    with pytest.raises(ValueError, match="anchors must have shape"):
        bearing_pose_fix(alpha[0], ANCHORS[:, :1])


@pytest.mark.slow
def test_candidates_pick_the_direct_paths(poses):
    rng = np.random.default_rng(2)
    alpha = np.asarray(bearings_from_pose(jnp.asarray(poses[:16]), ANCHORS))
    alpha = alpha + rng.normal(0.0, 0.02, alpha.shape).astype(np.float32)
    spurious = alpha[..., None] + rng.uniform(0.5, 2.5, alpha.shape + (2,)).astype(np.float32)
    candidates = np.concatenate([alpha[..., None], spurious], axis=-1)  # true peak first
    values = np.broadcast_to(np.array([1.0, 0.6, 0.5], np.float32), candidates.shape)
    order = rng.permuted(np.tile(np.arange(3), alpha.shape + (1,)), axis=-1)
    candidates = np.take_along_axis(candidates, order, axis=-1)
    values = np.take_along_axis(values, order, axis=-1)
    truth_index = np.argmin(order, axis=-1)  # where the true peak went

    def solve(c, v):
        return bearing_pose_fix_candidates(c, ANCHORS, peak_values=v, residual_std=0.05)

    fix, choice = jax.jit(jax.vmap(solve))(jnp.asarray(candidates), jnp.asarray(values))
    assert np.mean(np.asarray(choice) == truth_index) > 0.95
    error = np.linalg.norm(np.asarray(fix.pose[:, :2]) - poses[:16, :2], axis=1)
    assert np.median(error) < 0.3
    # An anchor without any peak is left out (choice -1), the others still fix the pose.
    mask = np.ones(candidates.shape, bool)
    mask[0, 4] = False
    fixed, choice_masked = jax.jit(
        lambda c, m, v: bearing_pose_fix_candidates(c, ANCHORS, m, v, 0.05)
    )(jnp.asarray(candidates[0]), jnp.asarray(mask[0]), jnp.asarray(values[0]))
    assert int(choice_masked[4]) == -1 and int(fixed.num_used) == 4 and bool(fixed.valid)
    with pytest.raises(ValueError, match="peak_values must have"):
        bearing_pose_fix_candidates(candidates[0], ANCHORS, peak_values=values[0, :, :2])


def test_residuals_wrap():
    pose = jnp.array([1.0, 1.0, 0.0])
    alpha = bearings_from_pose(pose, ANCHORS) + 2 * math.pi
    np.testing.assert_allclose(np.asarray(bearing_residuals(pose, alpha, ANCHORS)), 0.0, atol=1e-5)


# ------------------------------------------------------------------ AoA likelihood


def brute_force_log_likelihood(model, peaks, particles, anchors):
    sigma = float(model.angle_std)
    z_out = float(model.outlier_weight)
    out = np.zeros(len(particles))
    for i, (x, y, theta) in enumerate(np.asarray(particles, np.float64)):
        for k, (ax, ay) in enumerate(anchors):
            keep = np.asarray(peaks.mask[k]) & (np.asarray(peaks.weights[k]) > 0)
            if not keep.any():
                continue
            mu = math.atan2(ay - y, ax - x) - theta
            w = np.asarray(peaks.weights[k], np.float64)[keep]
            w = w / w.sum()
            dens = stats.vonmises.pdf(np.asarray(peaks.azimuths[k])[keep], 1 / sigma**2, loc=mu)
            out[i] += math.log(z_out / (2 * math.pi) + (1 - z_out) * np.sum(w * dens))
    return out


@pytest.mark.slow
def test_aoa_likelihood_matches_brute_force_and_differentiates():
    rng = np.random.default_rng(3)
    with jax.enable_x64(True):
        model = AoAModel.create(angle_std=0.2, outlier_weight=0.15, dtype=jnp.float64)
        truth = np.array([3.0, 2.0, 0.4])
        alpha = np.asarray(bearings_from_pose(jnp.asarray(truth), ANCHORS))
        azimuths = np.stack([alpha + 0.05, alpha - 1.0, alpha + 2.0], axis=1)
        weights = rng.uniform(0.2, 1.0, azimuths.shape)
        mask = np.ones(azimuths.shape, bool)
        mask[1, 2] = False
        mask[3] = False  # anchor 3: no peak, does not score
        peaks = AoAPeaks(jnp.asarray(azimuths), jnp.asarray(weights), jnp.asarray(mask))
        particles = jnp.asarray(truth + rng.normal(0.0, [0.5, 0.5, 0.3], (40, 3)))
        got = jax.jit(model.log_likelihood)(peaks, particles, jnp.asarray(ANCHORS, jnp.float64))
        ref = brute_force_log_likelihood(model, peaks, particles, ANCHORS)
        np.testing.assert_allclose(np.asarray(got), ref, rtol=1e-9, atol=1e-9)

        @jax.jit
        def total(log_std, logit):
            m = model.replace(log_angle_std=log_std, outlier_logit=logit)
            return jnp.sum(m.log_likelihood(peaks, particles, jnp.asarray(ANCHORS, jnp.float64)))

        grads = jax.jit(jax.grad(total, argnums=(0, 1)))(model.log_angle_std, model.outlier_logit)
        for index, g in enumerate(grads):
            args = [model.log_angle_std, model.outlier_logit]
            hi, lo = list(args), list(args)
            hi[index] = hi[index] + 1e-6
            lo[index] = lo[index] - 1e-6
            numeric = (total(*hi) - total(*lo)) / 2e-6
            assert float(g) == pytest.approx(float(numeric), rel=1e-5)
        particle_grad = jax.jit(
            jax.grad(
                lambda p: jnp.sum(model.log_likelihood(peaks, p, jnp.asarray(ANCHORS, jnp.float64)))
            )
        )(particles)
        assert np.all(np.isfinite(np.asarray(particle_grad)))
    # float32, very sharp (kappa = 1e6): finite, no overflow in I0.
    sharp = AoAModel.create(angle_std=1e-3)
    value = sharp.log_likelihood(
        jnp.asarray(alpha, jnp.float32), jnp.asarray(truth[None], jnp.float32), ANCHORS
    )
    assert np.isfinite(np.asarray(value)).all()


def test_aoa_model_bad_inputs():
    with pytest.raises(ValueError, match="angle_std"):
        AoAModel.create(angle_std=0.0)
    with pytest.raises(ValueError, match="outlier_weight"):
        AoAModel.create(outlier_weight=1.0)
    model = AoAModel.create()
    with pytest.raises(ValueError, match="anchor positions"):
        model.log_likelihood(jnp.zeros(5), jnp.zeros((3, 3)))
    with pytest.raises(ValueError, match="shape \\[K=5, P\\]"):
        model.log_likelihood(jnp.zeros(4), jnp.zeros((3, 3)), ANCHORS)
    with pytest.raises(
        ValueError, match=r"particles must have shape \[N, 3\] \(x, y, theta\), got \(3, 2\)"
    ):
        model.log_likelihood(jnp.zeros(5), jnp.zeros((3, 2)), ANCHORS)
    bad = AoAPeaks(jnp.zeros((5, 2)), -jnp.ones((5, 2)), jnp.ones((5, 2), bool))
    with pytest.raises(ValueError, match="non-negative"):
        model.log_likelihood(bad, jnp.zeros((3, 3)), ANCHORS)


@pytest.mark.slow
def test_aoa_fixes_fuse_with_odometry_in_the_filter():
    """Drifting odometry alone wanders off; with AoA peaks (one in five an outlier) the
    particle filter tracks the device."""
    num_steps, num = 40, 400
    anchors = jnp.asarray(ANCHORS)
    sensor = AoAModel.create(angle_std=0.05, outlier_weight=0.2)
    motion = OdometryMotionModel.create(alphas=(0.05, 0.02, 0.05, 0.02))
    commanded = jnp.array([0.2, 0.0, 0.06])
    pose, truth = np.array([2.0, 1.0, 0.3]), []
    for _ in range(num_steps):  # the true path turns a little faster than odometry says
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pose = pose + np.array([0.2 * c, 0.2 * s, 0.075])
        truth.append(pose)
    truth = jnp.asarray(np.stack(truth), jnp.float32)
    keys = jax.random.split(jax.random.key(4), num_steps)
    observed = jax.vmap(lambda k, p: sensor.sample(k, p, anchors))(keys, truth)  # [T, K]
    pf = particle_filter(motion, sensor, "systematic", ess_threshold=0.5)
    start = jnp.array([[2.0, 1.0, 0.3]]) + 0.1 * jax.random.normal(jax.random.key(5), (num, 3))
    state = pf.init(jax.random.key(0), start)
    controls = jnp.tile(commanded[None], (num_steps, 1))
    _, infos, _ = jax.jit(lambda s: run(pf, jax.random.key(7), s, controls, observed, anchors))(
        state
    )
    error = np.linalg.norm(np.asarray(infos.mean[:, :2] - truth[:, :2]), axis=1)
    dead = np.zeros(3)
    dead_path = []
    dead = np.array([2.0, 1.0, 0.3])
    for _ in range(num_steps):
        dead = dead + np.array([0.2 * math.cos(dead[2]), 0.2 * math.sin(dead[2]), 0.06])
        dead_path.append(dead)
    dead_error = np.linalg.norm(np.stack(dead_path)[:, :2] - np.asarray(truth[:, :2]), axis=1)
    assert dead_error[-1] > 1.0
    assert np.mean(error) < 0.3 and error[-1] < 0.5, error


@pytest.mark.slow
def test_outlier_cost_leaves_out_an_anchor_without_a_right_peak(poses):
    rng = np.random.default_rng(5)
    alpha = np.asarray(bearings_from_pose(jnp.asarray(poses[:16]), ANCHORS))
    alpha = alpha + rng.normal(0.0, 0.003, alpha.shape).astype(np.float32)
    offset = rng.uniform(0.7, 2.5, alpha.shape) * rng.choice([-1.0, 1.0], alpha.shape)
    candidates = np.stack([alpha, alpha + offset.astype(np.float32)], axis=-1)  # right peak first
    candidates[:, 2] = alpha[:, 2:3] + np.array([0.9, -1.2], np.float32)  # anchor 2: blocked
    values = np.broadcast_to(np.array([1.0, 0.5], np.float32), candidates.shape).copy()
    values[:, 2] = 0.8  # the blocked anchor's two (wrong) peaks
    # (With bearings much noisier than the scale residual_std, a wrong bearing to a near
    # anchor can be absorbed by moving the fix towards it: a real ambiguity, not tested.)

    def solve(c, v, cost):
        return bearing_pose_fix_candidates(
            c, ANCHORS, peak_values=v, residual_std=0.005, outlier_cost=cost
        )

    robust, choice = jax.jit(jax.vmap(lambda c, v: solve(c, v, 4.5)))(candidates, values)
    plain, _ = jax.jit(jax.vmap(lambda c, v: solve(c, v, None)))(candidates, values)
    robust_error = np.linalg.norm(np.asarray(robust.pose[:, :2]) - poses[:16, :2], axis=1)
    plain_error = np.linalg.norm(np.asarray(plain.pose[:, :2]) - poses[:16, :2], axis=1)
    dropped = np.asarray(choice)[:, 2] == -1
    assert dropped.mean() >= 0.85
    assert np.mean(robust_error < 0.1) >= 0.85
    assert np.median(robust_error) < 0.05 < 0.3 < np.median(plain_error)
    with pytest.raises(ValueError, match="outlier_cost"):
        bearing_pose_fix_candidates(candidates[0], ANCHORS, outlier_cost=-1.0)
