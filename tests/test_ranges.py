"""jaxloc.solvers.ranges: the two-range closed form against the mirror point, linear
multilateration against its NumPy least squares, Levenberg-Marquardt fixes against
scipy.optimize.least_squares (squared, Huber and Cauchy losses, offset and scale terms),
the covariance against SciPy's Jacobian, GDOP against analytic values; jit, vmap, grad
(finite differences) and bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import least_squares

from jaxloc.solvers import ranges as rg

SQUARE = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 8.0], [0.0, 8.0]])
SCATTER = np.array([[0.0, 0.0], [12.0, 1.0], [11.0, 9.0], [-1.0, 8.0], [5.0, -3.0], [6.0, 12.0]])

fix_jit = jax.jit(rg.range_fix, static_argnames=("loss", "loss_scale", "bias", "noise_std"))


def _ranges(truth, anchors, offset=0.0, scale=1.0):
    return scale * np.linalg.norm(np.asarray(truth) - anchors, axis=-1) + offset


def _scipy_fix(anchors, ranges, start, loss="linear", f_scale=1.0, bias="none"):
    """scipy.optimize.least_squares over (x, [b], [s]) of the same residuals."""
    dim = anchors.shape[1]

    def residuals(p):
        x = p[:dim]
        b = p[dim] if bias in ("offset", "both") else 0.0
        s = p[-1] if bias in ("scale", "both") else 1.0
        return s * np.linalg.norm(x - anchors, axis=-1) + b - ranges

    extra = {"none": [], "offset": [0.0], "scale": [1.0], "both": [0.0, 1.0]}[bias]
    return least_squares(
        residuals, np.r_[start, extra], loss=loss, f_scale=f_scale, xtol=1e-14, ftol=1e-14
    )


def test_two_ranges_give_the_point_and_its_mirror():
    anchors = np.array([[1.0, 2.0], [5.0, 5.0]])  # not on an axis: the frame is general
    truth = np.array([2.0, 6.0])
    fix = rg.two_range_fix(anchors, _ranges(truth, anchors))
    # The mirror of the truth across the anchors' line, by NumPy.
    along = (anchors[1] - anchors[0]) / np.linalg.norm(anchors[1] - anchors[0])
    foot = anchors[0] + along * np.dot(truth - anchors[0], along)
    mirror = 2 * foot - truth
    np.testing.assert_allclose(fix.solutions, [truth, mirror], atol=1e-5)  # truth is left
    assert bool(fix.intersect) and bool(fix.valid)
    np.testing.assert_allclose(rg.nearest_solution(fix.solutions, [2.5, 5.0]), truth, atol=1e-5)
    third = np.array([0.0, 0.0])
    chosen = rg.third_anchor_solution(fix.solutions, third, np.linalg.norm(truth - third))
    np.testing.assert_allclose(chosen, truth, atol=1e-5)


def test_two_ranges_that_do_not_meet_are_flagged_on_the_line():
    fix = rg.two_range_fix(np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([3.0, 4.0]))
    assert not bool(fix.intersect) and bool(fix.valid)
    # x = (100 + 9 - 16) / 20 = 4.65, y = 0: both solutions the point on the line.
    np.testing.assert_allclose(fix.solutions, [[4.65, 0.0], [4.65, 0.0]], atol=1e-5)
    same = rg.two_range_fix(np.array([[1.0, 1.0], [1.0, 1.0]]), np.array([3.0, 4.0]))
    assert not bool(same.valid) and np.all(np.isfinite(same.solutions))


@pytest.mark.slow
@pytest.mark.parametrize("dim", [2, 3])
def test_linear_multilateration_is_exact_and_its_normal_equations(dim):
    rng = np.random.default_rng(dim)
    anchors = rng.uniform(-10, 10, (7, dim))
    truth = rng.uniform(-5, 5, dim)
    exact = rg.linear_multilateration(anchors, _ranges(truth, anchors))
    np.testing.assert_allclose(exact.position, truth, atol=1e-3)
    assert bool(exact.valid) and int(exact.num_used) == 7
    with jax.enable_x64(True):
        noisy = _ranges(truth, anchors) + rng.normal(0, 0.1, 7)
        got = rg.linear_multilateration(anchors, noisy).position
    # The documented system, 2 (a_k - a_mean) x = |a_k|^2 - d_k^2 - mean(...), by lstsq.
    squared = np.sum(anchors**2, -1) - noisy**2
    design = 2 * (anchors - anchors.mean(0))
    want = np.linalg.lstsq(design, squared - squared.mean(), rcond=None)[0]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(
    ("loss", "scipy_loss", "bias"),
    [
        ("l2", "linear", "none"),
        ("huber", "huber", "none"),
        ("cauchy", "cauchy", "none"),
        ("l2", "linear", "offset"),
        ("huber", "huber", "both"),
    ],
)
def test_range_fix_equals_scipy_least_squares(loss, scipy_loss, bias):
    rng = np.random.default_rng(7)
    truth = np.array([4.0, 3.5])
    offset, scale = (0.3, 1.02) if bias != "none" else (0.0, 1.0)
    measured = _ranges(truth, SCATTER, offset, scale) + rng.normal(0, 0.05, 6)
    measured[2] += 2.0  # one multipath outlier
    with jax.enable_x64(True):
        start = np.array([5.0, 5.0])
        fix = rg.range_fix(
            SCATTER, measured, start, loss=loss, loss_scale=0.2, bias=bias, iterations=60
        )
        want = _scipy_fix(SCATTER, measured, start, scipy_loss, 0.2, bias)
    assert bool(fix.valid)
    np.testing.assert_allclose(fix.position, want.x[:2], atol=1e-6)
    if bias in ("offset", "both"):
        np.testing.assert_allclose(fix.offset, want.x[2], atol=1e-6)
    if bias == "both":
        np.testing.assert_allclose(fix.scale, want.x[3], atol=1e-6)


def test_robust_losses_reject_the_outlier_that_pulls_the_squared_loss():
    truth = np.array([4.0, 3.5])
    measured = _ranges(truth, SCATTER)
    measured[2] += 3.0
    errors = {
        loss: float(
            np.linalg.norm(fix_jit(SCATTER, measured, loss=loss, loss_scale=0.1)[0] - truth)
        )
        for loss in rg.LOSSES
    }
    assert errors["l2"] > 0.3 and errors["huber"] < 0.05 and errors["cauchy"] < 5e-3


def test_covariance_is_sigma_squared_inverse_normal_matrix_of_scipys_jacobian():
    truth = np.array([4.0, 3.5])
    measured = _ranges(truth, SCATTER) + np.array([0.03, -0.02, 0.05, -0.04, 0.01, 0.02])
    with jax.enable_x64(True):
        fix = rg.range_fix(SCATTER, measured, noise_std=0.05)
        estimated = rg.range_fix(SCATTER, measured)
    want = _scipy_fix(SCATTER, measured, np.array([5.0, 5.0]))
    jac = want.jac
    np.testing.assert_allclose(fix.covariance, 0.05**2 * np.linalg.inv(jac.T @ jac), rtol=1e-6)
    sigma2 = np.sum(want.fun**2) / (6 - 2)  # the residuals' variance over the dof
    np.testing.assert_allclose(estimated.covariance, sigma2 * np.linalg.inv(jac.T @ jac), rtol=1e-6)
    np.testing.assert_allclose(fix.rms_residual, np.sqrt(np.mean(want.fun**2)), rtol=1e-6)


def test_gdop_analytic_values():
    centre = np.array([5.0, 4.0])
    # Unit vectors from the four corners of a rectangle to its centre: H^T H = diag(2, 2)
    # only for a square; here by NumPy, and for the square analytically.
    np.testing.assert_allclose(
        rg.gdop(np.array([[0.0, 0], [2, 0], [2, 2], [0, 2]]), [1.0, 1.0]), 1.0, rtol=1e-6
    )
    unit = (centre - SQUARE) / np.linalg.norm(centre - SQUARE, axis=-1, keepdims=True)
    np.testing.assert_allclose(
        rg.gdop(SQUARE, centre), np.sqrt(np.trace(np.linalg.inv(unit.T @ unit))), rtol=1e-5
    )
    # With a clock offset: H = [u, 1], sum of u = 0 at the square's centre -> diag(2, 2, 4).
    square = np.array([[0.0, 0], [2, 0], [2, 2], [0, 2]])
    np.testing.assert_allclose(
        rg.gdop(square, [1.0, 1.0], clock_offset=True), np.sqrt(1.25), rtol=1e-6
    )
    line = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    assert np.isinf(float(rg.gdop(line, [1.0, 0.0])))


@pytest.mark.slow
def test_jit_vmap_over_epochs_equals_the_loop():
    rng = np.random.default_rng(3)
    truths = rng.uniform(1, 9, (5, 2))
    measured = np.stack([_ranges(t, SQUARE) for t in truths]) + rng.normal(0, 0.02, (5, 4))
    batched = jax.vmap(lambda d: fix_jit(SQUARE, d, loss="huber", loss_scale=0.1))(measured)
    for i in range(5):
        single = rg.range_fix(SQUARE, measured[i], loss="huber", loss_scale=0.1)
        np.testing.assert_allclose(batched.position[i], single.position, atol=1e-5)
        np.testing.assert_allclose(batched.covariance[i], single.covariance, rtol=1e-4, atol=1e-9)
    assert np.all(np.abs(batched.position - truths) < 0.1)


@pytest.mark.slow
def test_the_fix_is_differentiable_in_the_ranges():
    """grad of the fix against the implicit-function derivative at the optimum:
    J^T r = 0, so dx/dd = (J^T J + sum_k r_k (I - u_k u_k^T) / |x - a_k|)^-1 J^T."""
    truth = np.array([4.0, 3.5])
    with jax.enable_x64(True):
        measured = jnp.asarray(_ranges(truth, SCATTER) + 0.01 * np.arange(6))
        jacobian = np.asarray(jax.jacobian(lambda d: rg.range_fix(SCATTER, d).position)(measured))
        x = np.asarray(rg.range_fix(SCATTER, measured).position)
    delta = x - SCATTER
    norm = np.linalg.norm(delta, axis=-1)
    unit = delta / norm[:, None]
    residual = norm - np.asarray(measured)
    curvature = sum(
        r * (np.eye(2) - np.outer(u, u)) / n for r, u, n in zip(residual, unit, norm, strict=True)
    )
    want = np.linalg.solve(unit.T @ unit + curvature, unit.T)  # [2, 6]
    np.testing.assert_allclose(jacobian, want, rtol=1e-6, atol=1e-9)


@pytest.mark.slow
def test_missing_ranges_are_left_out():
    truth = np.array([4.0, 3.5])
    measured = _ranges(truth, SCATTER) + np.array([0.03, -0.02, 0.05, -0.04, 0.01, 0.02])
    measured[1] = np.nan
    mask = np.array([True, True, True, True, False, True])
    got = rg.range_fix(SCATTER, measured, mask=mask)
    keep = [0, 2, 3, 5]
    want = rg.range_fix(SCATTER[keep], measured[keep])
    np.testing.assert_allclose(got.position, want.position, atol=1e-5)
    assert int(got.num_used) == 4 and bool(got.valid)


def test_unusable_geometry_is_flagged_with_finite_fields():
    line = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    collinear = rg.range_fix(line, _ranges([1.0, 2.0], line))
    none = rg.range_fix(SQUARE, np.full(4, np.nan))
    too_few = rg.range_fix(SQUARE, _ranges([3.0, 2.0], SQUARE), mask=np.array([1, 1, 0, 0], bool))
    for fix in (collinear, none, too_few):
        assert not bool(fix.valid)
        assert all(not np.any(np.isnan(np.asarray(field))) for field in fix)
    assert not bool(rg.linear_multilateration(line, _ranges([1.0, 2.0], line)).valid)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: rg.range_fix(SQUARE[:2], [1.0, 2.0]), "at least 3"),
        (lambda: rg.range_fix(SQUARE[:3], [1.0, 2.0, 3.0], bias="offset"), "at least 4"),
        (lambda: rg.range_fix(SQUARE, [1.0, 2.0, 3.0]), "ranges"),
        (lambda: rg.range_fix(SQUARE, [1.0, 2, 3, 4], loss="l1"), "loss must be one of"),
        (lambda: rg.range_fix(SQUARE, [1.0, 2, 3, 4], bias="drift"), "bias must be one of"),
        (lambda: rg.range_fix(SQUARE, [1.0, 2, 3, 4], loss_scale=0.0), "loss_scale"),
        (lambda: rg.range_fix(np.zeros((4, 4)), [1.0, 2, 3, 4]), r"\[M, 2\] or \[M, 3\]"),
        (lambda: rg.range_fix(SQUARE, [1.0, 2, 3, 4], initial=[1.0, 2, 3]), "initial"),
        (lambda: rg.two_range_fix(SQUARE, [1.0, 2.0]), "anchors"),
    ],
)
def test_bad_input_raises_one_line(call, match):
    with pytest.raises(ValueError, match=match) as info:
        call()
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("size", [1, 2, 3, 5])
def test_small_spd_solve_and_eigenvalues_match_numpy(size):
    from jaxloc.solvers.ranges import _eigen_extremes, _spd_solve

    rng = np.random.default_rng(size)
    root = rng.normal(size=(size, size))
    a = root @ root.T + 0.1 * np.eye(size)
    b = rng.normal(size=(size, 2))
    np.testing.assert_allclose(
        _spd_solve(jnp.asarray(a), jnp.asarray(b)), np.linalg.solve(a, b), rtol=1e-4, atol=1e-5
    )
    smallest, largest = _eigen_extremes(jnp.asarray(a, jnp.float32))
    eigen = np.linalg.eigvalsh(a)
    np.testing.assert_allclose([smallest, largest], [eigen[0], eigen[-1]], rtol=1e-4, atol=1e-5)
