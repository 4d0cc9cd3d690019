"""Gradient bias of each resampler on a linear-Gaussian model, against the Kalman filter.

For every resampler, the mean over seeds of ``d log Z_hat / d log q`` (``q`` the
process-noise standard deviation of a 1-D linear-Gaussian model, ``T = 10``
observations) with its standard error, and the exact value from
:func:`jaxloc.filters.kalman_filter_from_models`. The stop-gradient estimator should
agree within a few standard errors (its gradient of ``Z_hat`` is unbiased; that of
``log Z_hat`` has an ``O(1/N)`` bias); the others are reported, not judged.
``tests/test_differentiable.py`` uses the same functions.

Run ``python -m experiments.run experiment=gradient_bias`` (``experiment.num_particles``,
``experiment.num_seeds``; the top-level ``seed`` keys the filter runs), or
``python -m experiments.gradient_bias [--particles N] [--seeds S] [--seed K]``, which
prints the same numbers and writes no files. ``metrics.json``: ``kalman`` (the exact
gradient), ``num_particles``, ``num_seeds``, ``num_steps``, and per resampler under
``resamplers.NAME`` (``stop_gradient``, ``plain``, ``soft``, ``gumbel_softmax``,
``optimal_transport``): ``resampler`` (its repr), ``mean``, ``standard_error``, ``bias``
and ``bias_standard_errors`` (``|bias|`` over the standard error).
"""

from __future__ import annotations

import argparse
import functools
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import DictConfig

from experiments.common import Constant, Outputs
from experiments.config import ExperimentConfig, register_experiment, rule
from jaxloc.filters import differentiable, particle_filter, run
from jaxloc.filters.optimal_transport import OptimalTransport

NUM_STEPS = 10
"""Observations of the linear-Gaussian problem."""

DEFAULT_SEED = 42
"""The key of the filter runs when none is given (``configs/experiment/gradient_bias.yaml``
sets the same top-level ``seed``)."""


@dataclass
class GradientBiasExperiment(ExperimentConfig):
    """``experiment=gradient_bias``: ``num_seeds`` filter runs of ``num_particles`` each
    per resampler (two seeds at least, for a standard error)."""

    num_particles: int = rule(ge=1)
    num_seeds: int = rule(ge=2)


def linear_gaussian_problem():
    from jaxloc.motion.linear import LinearGaussianMotionModel
    from jaxloc.sensors.linear import LinearGaussianSensor

    motion = LinearGaussianMotionModel.create(jnp.array([[0.9]]), noise_std=0.5)
    sensor = LinearGaussianSensor.create(jnp.array([[1.0]]), noise_std=0.7)
    rng = np.random.default_rng(0)
    x, zs = 0.0, []
    for _ in range(NUM_STEPS):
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


def evidence_gradients(resampler, num_particles, num_seeds, seed=DEFAULT_SEED):
    """Per-seed d log Z_hat / d log(process std), and the exact Kalman value."""
    from jaxloc.filters import kalman_filter_from_models

    motion, sensor, observations = linear_gaussian_problem()
    keys = jax.random.split(jax.random.key(seed), num_seeds)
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


def resamplers() -> dict:
    """The compared resamplers, by their ``metrics.json`` name."""
    return {
        "stop_gradient": differentiable.StopGradient(),
        "plain": differentiable.Plain(),
        "soft": differentiable.Soft(0.5),
        "gumbel_softmax": differentiable.GumbelSoftmax(0.5, angle_dims=()),
        "optimal_transport": OptimalTransport(angle_dims=()),
    }


def gradient_bias(num_particles: int, num_seeds: int, seed: int = DEFAULT_SEED) -> dict:
    """The metrics of the module docstring, each resampler's line printed as it is done."""
    print(f"d log Z / d log q, N = {num_particles}, {num_seeds} seeds, T = {NUM_STEPS}")
    rows, exact = {}, None
    for name, resampler in resamplers().items():
        grads, exact = evidence_gradients(resampler, num_particles, num_seeds, seed)
        error = grads.std(ddof=1) / np.sqrt(len(grads))
        bias = float(grads.mean() - exact)
        rows[name] = {
            "resampler": repr(resampler),
            "mean": float(grads.mean()),
            "standard_error": float(error),
            "bias": bias,
            "bias_standard_errors": float(abs(bias) / error),
        }
        print(
            f"  {grads.mean():7.3f} +- {error:.3f}  (Kalman {exact:.3f}, bias {bias:+.3f}, "
            f"{abs(bias) / error:4.1f} SE)  {resampler!r}",
            flush=True,
        )
    return {
        "kalman": exact,
        "num_particles": num_particles,
        "num_seeds": num_seeds,
        "num_steps": NUM_STEPS,
        "resamplers": rows,
    }


def gradient_bias_experiment(cfg: DictConfig, out: Outputs) -> dict:
    """``experiment=gradient_bias``: :func:`gradient_bias` at the config's sizes and seed."""
    exp = cfg.experiment
    return gradient_bias(int(exp.num_particles), int(exp.num_seeds), int(cfg.seed))


register_experiment("gradient_bias", GradientBiasExperiment, gradient_bias_experiment)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--particles", type=int, default=256)
    parser.add_argument("--seeds", type=int, default=400)
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED)
    args = parser.parse_args(argv)
    jax.config.update("jax_numpy_rank_promotion", "raise")
    return gradient_bias(args.particles, args.seeds, args.seed)


if __name__ == "__main__":
    main()
