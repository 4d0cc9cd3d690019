"""jaxloc.solvers.trajectory: the range-and-odometry smoother against scipy's
least_squares, its pieces against loops and closed forms, bad input named."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import least_squares

from jaxloc import geometry, solvers
from jaxloc.motion import VelocityMotionModel

ANCHORS = np.array([[0.0, 0.0, 1.0], [5.0, 0.2, 1.2], [4.8, 4.5, 0.9], [-0.3, 4.2, 1.1]])
TAGS = np.array([[-0.07, -0.14, 0.95], [-0.075, 0.14, 0.96], [0.2, 0.15, 0.94]])


def distances(poses, anchors, tags):
    """Tag-anchor distances [T, L, K] with explicit rotations (NumPy)."""
    out = np.zeros((len(poses), len(anchors), len(tags)))
    for t, (x, y, theta) in enumerate(poses):
        c, s = np.cos(theta), np.sin(theta)
        for k, (tx, ty, tz) in enumerate(tags):
            p = np.array([x + c * tx - s * ty, y + s * tx + c * ty, tz])
            for a, anchor in enumerate(anchors):
                out[t, a, k] = np.linalg.norm(p - (anchor if len(anchor) == 3 else [*anchor, 0]))
    return out


def relative(a, b):
    c, s = np.cos(a[2]), np.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, np.angle(np.exp(1j * (b[2] - a[2])))])


@pytest.fixture(scope="module")
def drive():
    """Five poses of a gentle arc, noisy ranges (one tag) and noisy odometry."""
    rng = np.random.default_rng(0)
    truth = np.stack([1.0 + 0.3 * np.arange(5), 1.0 + 0.05 * np.arange(5) ** 2,
                      0.1 * np.arange(5)], 1)  # fmt: skip
    anchors = ANCHORS[:, :2]
    z = distances(truth, anchors, np.zeros((1, 3))) * 1.03 + 0.08 + rng.normal(0, 0.03, (5, 4, 1))
    u = np.stack([relative(truth[t], truth[t + 1]) for t in range(4)]) + rng.normal(0, 0.01, (4, 3))
    return truth, anchors, z, u


@pytest.mark.slow
def test_the_smoother_equals_scipy_least_squares(drive):
    truth, anchors, z, u = drive
    sigma_r, sigma_u = 0.05, np.array([0.02, 0.02, 0.03])

    def residuals(params):
        poses, offset, scale = params[:15].reshape(5, 3), params[15], params[16]
        ranged = (scale * distances(poses, anchors, np.zeros((1, 3))) + offset - z) / sigma_r
        moved = [(relative(poses[t], poses[t + 1]) - u[t]) / sigma_u for t in range(4)]
        moved = np.concatenate(moved)
        moved[2::3] = np.angle(np.exp(1j * moved[2::3] * sigma_u[2])) / sigma_u[2]
        return np.concatenate([ranged.ravel(), moved])

    start = truth + np.array([0.2, -0.15, 0.2])
    reference = least_squares(residuals, np.concatenate([start.ravel(), [0.0, 1.0]]),
                              xtol=1e-14, ftol=1e-14, gtol=1e-14)  # fmt: skip
    with jax.enable_x64(True):
        fit = solvers.range_trajectory(jnp.asarray(start), jnp.asarray(z), jnp.asarray(anchors),
                                       jnp.asarray(u), range_std=sigma_r,
                                       odometry_std=tuple(sigma_u), loss="l2", bias="both",
                                       iterations=50)  # fmt: skip
        np.testing.assert_allclose(fit.poses, reference.x[:15].reshape(5, 3), atol=1e-7)
        np.testing.assert_allclose([fit.offset[0], fit.scale[0]], reference.x[15:], atol=1e-7)
        np.testing.assert_allclose(fit.cost, reference.cost, rtol=1e-9)


@pytest.mark.slow
def test_one_epoch_with_tags_and_an_outlier_equals_scipy_huber():
    pose = np.array([2.0, 1.5, 0.7])
    z = distances(pose[None], ANCHORS, TAGS)[0] + np.random.default_rng(1).normal(0, 0.02, (4, 3))
    z[2, 1] += 1.5  # a blocked path
    sigma, c = 0.05, 0.1

    def residuals(p):
        return ((distances(p[None], ANCHORS, TAGS)[0] - z) / sigma).ravel()

    start = pose + np.array([0.3, -0.2, 0.3])
    reference = least_squares(residuals, start, loss="huber", f_scale=c / sigma,
                              xtol=1e-14, ftol=1e-14, gtol=1e-14)  # fmt: skip
    with jax.enable_x64(True):
        fit = solvers.range_trajectory(jnp.asarray(start[None]), jnp.asarray(z[None]),
                                       jnp.asarray(ANCHORS), tags=jnp.asarray(TAGS),
                                       range_std=sigma, loss="huber", loss_scale=c,
                                       iterations=60)  # fmt: skip
        np.testing.assert_allclose(fit.poses[0], reference.x, atol=1e-6)
        assert float(fit.inlier_weights[0, 2, 1]) < 0.1 < float(fit.inlier_weights[0, 0, 0])


@pytest.mark.slow
def test_clock_elimination_equals_explicit_per_epoch_offsets(drive):
    truth, anchors, z, u = drive
    clocks = np.array([3.0, -1.0, 7.5, 0.2, 2.2])
    pseudo = distances(truth, anchors, np.zeros((1, 3))) + clocks[:, None, None]
    pseudo = pseudo + np.random.default_rng(2).normal(0, 0.03, pseudo.shape)
    sigma_u = np.array([0.02, 0.02, 0.03])

    def residuals(params):
        poses, offsets = params[:15].reshape(5, 3), params[15:]
        d = distances(poses, anchors, np.zeros((1, 3)))
        ranged = (d + offsets[:, None, None] - pseudo) / 0.05
        moved = np.concatenate([(relative(poses[t], poses[t + 1]) - u[t]) / sigma_u
                                for t in range(4)])  # fmt: skip
        return np.concatenate([ranged.ravel(), moved])

    start = truth + np.array([0.1, 0.1, 0.05])
    reference = least_squares(residuals, np.concatenate([start.ravel(), np.zeros(5)]),
                              xtol=1e-14, ftol=1e-14, gtol=1e-14)  # fmt: skip
    with jax.enable_x64(True):
        fit = solvers.range_trajectory(jnp.asarray(start), jnp.asarray(pseudo),
                                       jnp.asarray(anchors), jnp.asarray(u), range_std=0.05,
                                       odometry_std=tuple(sigma_u), loss="l2", clock=True,
                                       iterations=50)  # fmt: skip
        np.testing.assert_allclose(fit.poses, reference.x[:15].reshape(5, 3), atol=1e-7)


def test_arc_increments_are_the_velocity_models_noise_free_move():
    twists = np.array([[0.5, 0.0], [0.4, 1.2], [-0.2, -2.0], [0.0, 0.7]], np.float32)
    dt = np.array([0.128, 0.2, 0.1, 0.5], np.float32)
    increments = solvers.arc_increments(twists, dt)
    quiet = VelocityMotionModel.create(alphas=(1e-12,) * 6, min_std=1e-9)
    start = jnp.zeros((1, 3))
    for t in range(4):
        control = jnp.array([*twists[t], dt[t]])
        moved = quiet.sample(jax.random.key(t), start, control)[0]
        np.testing.assert_allclose(increments[t], moved, atol=1e-6)


def test_latest_ranges_equals_a_loop():
    rng = np.random.default_rng(3)
    z = np.where(rng.random((12, 3, 2)) < 0.35, rng.uniform(1, 5, (12, 3, 2)), np.nan)
    got = np.asarray(solvers.latest_ranges(jnp.asarray(z, jnp.float32), max_age=2))
    expected = np.full_like(z, np.nan)
    for t in range(12):
        for lk in np.ndindex(3, 2):
            for back in range(3):
                if t - back >= 0 and np.isfinite(z[(t - back, *lk)]):
                    expected[(t, *lk)] = z[(t - back, *lk)]
                    break
    np.testing.assert_allclose(got, expected.astype(np.float32))


@pytest.mark.slow
def test_tag_pose_fix_recovers_an_exact_pose_and_flags_too_few_tags():
    pose = np.array([1.8, 2.4, -2.5])
    z = jnp.asarray(distances(pose[None], ANCHORS, TAGS)[0], jnp.float32)
    fix_pose = jax.jit(solvers.tag_pose_fix)
    fix, valid = fix_pose(z, jnp.asarray(ANCHORS, jnp.float32), jnp.asarray(TAGS, jnp.float32))
    assert bool(valid)
    np.testing.assert_allclose(fix[:2], pose[:2], atol=2e-4)
    assert abs(float(geometry.wrap_angle(fix[2] - pose[2]))) < 1e-3
    blind = z.at[:, 1:].set(jnp.nan)  # one tag ranged: no pose
    _, valid = fix_pose(blind, jnp.asarray(ANCHORS, jnp.float32), jnp.asarray(TAGS, jnp.float32))
    assert not bool(valid)


@pytest.mark.slow
def test_snapshot_fixes_hold_the_last_fix_and_start_without_one(drive):
    truth, anchors, _, _ = drive
    z = distances(truth, anchors, np.zeros((1, 3)))
    one_at_a_time = np.full_like(z, np.nan)
    for t in range(5):
        one_at_a_time[t, t % 4] = z[t, t % 4]
    poses, valid = solvers.snapshot_fixes(jnp.asarray(one_at_a_time, jnp.float32),
                                          jnp.asarray(anchors, jnp.float32), max_age=3)  # fmt: skip
    assert valid.tolist() == [False, False, True, True, True]
    assert np.all(np.isnan(np.asarray(poses[:2])))
    exact, _ = solvers.snapshot_fixes(
        jnp.asarray(z, jnp.float32), jnp.asarray(anchors, jnp.float32)
    )
    np.testing.assert_allclose(exact[:, :2], truth[:, :2], atol=1e-4)


@pytest.mark.slow
def test_pseudorange_snapshots_solve_each_epochs_clock(drive):
    truth, anchors, _, _ = drive
    clocks = np.array([[3.0], [-1.0], [7.5], [0.2], [2.2]])[:, :, None]
    pseudo = distances(truth, anchors, np.zeros((1, 3))) + clocks
    z, a = jnp.asarray(pseudo, jnp.float32), jnp.asarray(anchors, jnp.float32)
    poses, valid = solvers.snapshot_fixes(z, a, pseudoranges=True)
    assert bool(np.all(valid))
    np.testing.assert_allclose(poses[:, :2], truth[:, :2], atol=1e-3)


@pytest.mark.slow
def test_windows_agree_with_the_whole_run_and_vmap_over_runs(drive):
    truth, anchors, z, u = drive
    args = (jnp.asarray(truth + 0.05, jnp.float32), jnp.asarray(z, jnp.float32),
            jnp.asarray(anchors, jnp.float32), jnp.asarray(u, jnp.float32))  # fmt: skip
    options = dict(range_std=0.05, bias="both", iterations=30)
    whole = jax.jit(functools.partial(solvers.range_trajectory, **options))(*args).poses
    windowed = solvers.windowed_range_trajectory(*args, window=5, **options)
    np.testing.assert_allclose(windowed, whole, atol=1e-5)  # one window: the same problem
    solve = jax.jit(jax.vmap(lambda p: solvers.range_trajectory(p, *args[1:], **options).poses))
    batched = solve(jnp.stack([args[0], args[0] + 0.02]))
    np.testing.assert_allclose(batched[0], whole, atol=1e-5)
    np.testing.assert_allclose(batched[1], whole, atol=1e-3)  # the same minimum from nearby


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"loss": "tukey"}, "loss must be one of"),
        ({"bias": "drift"}, "bias must be one of"),
        ({"clock": True, "bias": "offset"}, "clock=True"),
        ({"range_std": 0.0}, "range_std"),
        ({"odometry_std": (0.1, 0.1)}, "odometry_std"),
        ({"increments": np.zeros((3, 3))}, "increments must have shape"),
        ({"ranges": np.zeros((5, 3, 1))}, "ranges must have shape"),
    ],
)
def test_bad_input_is_named(drive, kwargs, message):
    truth, anchors, z, u = drive
    arguments = {"initial_poses": truth, "ranges": z, "anchors": anchors, "increments": u}
    arguments.update(kwargs)
    with pytest.raises(ValueError, match=message):
        solvers.range_trajectory(**arguments)


@pytest.mark.slow
def test_per_step_random_walk_noise_weights_the_steps(drive):
    """sigma_u per step: the same solution as three numbers when every step has them, and
    the windows slice it like the increments."""
    truth, anchors, z, _ = drive
    args = (jnp.asarray(truth + 0.05, jnp.float32), jnp.asarray(z, jnp.float32),
            jnp.asarray(anchors, jnp.float32))  # fmt: skip
    fixed = solvers.range_trajectory(*args, odometry_std=(0.3, 0.3, 0.1), iterations=20)
    steps = jnp.tile(jnp.array([[0.3, 0.3, 0.1]]), (4, 1))
    per_step = solvers.range_trajectory(*args, odometry_std=steps, iterations=20)
    np.testing.assert_allclose(per_step.poses, fixed.poses, atol=1e-6)
    windowed = solvers.windowed_range_trajectory(*args, window=3, odometry_std=steps,
                                                 iterations=20)  # fmt: skip
    assert windowed.shape == (5, 3) and np.all(np.isfinite(np.asarray(windowed)))
    with pytest.raises(ValueError, match=r"\[T - 1, 3\] = \[4, 3\]"):
        solvers.range_trajectory(*args, odometry_std=steps[:2])
    with pytest.raises(ValueError, match="> 0 at every step"):
        solvers.range_trajectory(*args, odometry_std=steps.at[1, 0].set(0.0))
