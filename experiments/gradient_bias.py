"""Gradient bias of each resampler on a linear-Gaussian model, against the Kalman filter.

``python -m experiments.gradient_bias`` prints, for every resampler, the mean over
seeds of ``d log Z_hat / d log q`` (``q`` the process-noise standard deviation of a
1-D linear-Gaussian model, ``T = 10`` observations) with its standard error, and the
exact value from :func:`jaxloc.filters.kalman_filter_from_models`. The stop-gradient
estimator should agree within a few standard errors (its gradient of ``Z_hat`` is
unbiased; that of ``log Z_hat`` has an ``O(1/N)`` bias); the others are reported, not
judged. ``tests/test_differentiable.py`` uses the same functions.
"""

from __future__ import annotations

import argparse
import functools

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import Constant
from jaxloc.filters import differentiable, particle_filter, run


def linear_gaussian_problem():
    from jaxloc.motion.linear import LinearGaussianMotionModel
    from jaxloc.sensors.linear import LinearGaussianSensor

    motion = LinearGaussianMotionModel.create(jnp.array([[0.9]]), noise_std=0.5)
    sensor = LinearGaussianSensor.create(jnp.array([[1.0]]), noise_std=0.7)
    rng = np.random.default_rng(0)
    x, zs = 0.0, []
    for _ in range(10):
        x = 0.9 * x + 0.5 * rng.normal()
        zs.append([x + 0.7 * rng.normal()])
    return motion, sensor, jnp.asarray(zs, jnp.float32)


def moments(particles, log_weights):
    w = jnp.exp(log_weights)
    mean = w @ particles
    centred = particles - mean[None, :]
    return mean, (centred * w[:, None]).T @ centred


@functools.partial(jax.jit, static_argnames=("resampler", "num_particles"))
def _gradients(log_std, keys, problem, *, resampler, num_particles):
    """Per key, d log Z_hat / d log_std of the filter with ``resampler`` (vmapped)."""
    motion, sensor, observations = problem
    controls = jnp.zeros((observations.shape[0], 1))

    def log_evidence(log_std, key):
        model = motion.replace(log_noise_std=log_std)
        pf = particle_filter(model, sensor, resampler, ess_threshold=1.0, estimator=moments)
        particles = jax.random.normal(jax.random.fold_in(key, 1), (num_particles, 1))
        final, _, _ = run(pf, key, pf.init(key, particles), controls, observations)
        return final.log_evidence

    return jax.vmap(jax.grad(log_evidence), in_axes=(None, 0))(log_std, keys)


def evidence_gradients(resampler, num_particles, num_seeds):
    """Per-seed d log Z_hat / d log(process std), and the exact Kalman value."""
    from jaxloc.filters import kalman_filter_from_models

    motion, sensor, observations = linear_gaussian_problem()
    keys = jax.random.split(jax.random.key(42), num_seeds)
    grads = _gradients(
        motion.log_noise_std,
        keys,
        Constant((motion, sensor, observations)),  # the fixed problem: compile-time constants
        resampler=resampler,
        num_particles=num_particles,
    )
    exact = jax.grad(
        lambda s: kalman_filter_from_models(
            motion.replace(log_noise_std=s), sensor, jnp.zeros(1), jnp.eye(1), observations
        )[2]
    )(motion.log_noise_std)
    return np.asarray(grads)[:, 0].astype(np.float64), float(exact[0])


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--particles", type=int, default=256)
    parser.add_argument("--seeds", type=int, default=400)
    args = parser.parse_args(argv)
    jax.config.update("jax_numpy_rank_promotion", "raise")
    from jaxloc.filters.optimal_transport import OptimalTransport

    resamplers = [
        differentiable.StopGradient(),
        differentiable.Plain(),
        differentiable.Soft(0.5),
        differentiable.GumbelSoftmax(0.5, angle_dims=()),
        OptimalTransport(angle_dims=()),
    ]
    rows = []
    print(f"d log Z / d log q, N = {args.particles}, {args.seeds} seeds, T = 10")
    for resampler in resamplers:
        grads, exact = evidence_gradients(resampler, args.particles, args.seeds)
        error = grads.std(ddof=1) / np.sqrt(len(grads))
        row = {
            "resampler": repr(resampler),
            "mean": float(grads.mean()),
            "standard_error": float(error),
            "kalman": exact,
            "bias": float(grads.mean() - exact),
        }
        rows.append(row)
        print(
            f"  {row['mean']:7.3f} +- {error:.3f}  (Kalman {exact:.3f}, bias {row['bias']:+.3f}, "
            f"{abs(row['bias']) / error:4.1f} SE)  {resampler!r}",
            flush=True,
        )
    return rows


if __name__ == "__main__":
    main()
