"""Metrics against hand-computed values."""

import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxloc import metrics


def test_tracking_summary_matches_numpy():
    rng = np.random.default_rng(0)
    reference = rng.normal(size=(200, 3)).astype(np.float32)
    estimate = reference + rng.normal(scale=[0.2, 0.2, 0.05], size=(200, 3)).astype(np.float32)
    estimate[:, 2] += 2 * np.pi  # heading errors are wrapped
    summary = jax.jit(metrics.tracking_summary)(estimate, reference)
    pos = np.linalg.norm(estimate[:, :2] - reference[:, :2], axis=1)
    head = np.angle(np.exp(1j * (estimate[:, 2] - reference[:, 2])))
    np.testing.assert_allclose(summary["position_rmse_m"], np.sqrt(np.mean(pos**2)), rtol=1e-5)
    np.testing.assert_allclose(
        summary["heading_rmse_deg"], np.degrees(np.sqrt(np.mean(head**2))), rtol=1e-3
    )
    np.testing.assert_allclose(summary["position_p95_m"], np.percentile(pos, 95), rtol=1e-5)
    np.testing.assert_allclose(summary["diverged_fraction"], np.mean(pos > 0.5), rtol=1e-6)


def test_convergence_step_requires_staying_converged():
    reference = jnp.zeros((10, 3))
    errors = jnp.array([3.0, 2.0, 0.1, 0.1, 0.9, 0.2, 0.1, 0.1, 0.1, 0.1])
    estimate = reference.at[:, 0].set(errors)
    assert int(metrics.convergence_step(estimate, reference)) == 5
    # A heading error above 10 degrees also counts as not converged.
    bad_heading = estimate.at[7, 2].set(math.radians(15))
    assert int(metrics.convergence_step(bad_heading, reference)) == 8
    # Not within tolerance at the end: -1.
    assert int(metrics.convergence_step(estimate.at[-1, 0].set(1.0), reference)) == -1
    batch = jax.vmap(metrics.convergence_step, in_axes=(0, None))(
        jnp.stack([estimate, reference]), reference
    )
    np.testing.assert_array_equal(batch, [5, 0])


def test_agreement_step():
    t = 8
    base = jnp.zeros((t, 3))
    other = base.at[:, 0].set(jnp.array([5.0, 4.0, 0.2, 0.9, 0.3, 0.2, 0.1, 0.0]))
    third = base.at[:, 1].set(jnp.array([0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0]))
    assert int(metrics.agreement_step(jnp.stack([base, other, third]))) == 4
    assert int(metrics.agreement_step(jnp.stack([base, other.at[-1, 0].set(2.0)]))) == -1
