"""jaxloc.calibration.candidate_nll against a brute-force loop, its limits, and its
gradient against finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxloc import calibration


@struct.dataclass
class GaussianPosition:
    """A toy sensor: the observation is a noisy position, ``log p = -|xy - z|^2 / (2 s^2)``."""

    log_sigma: jax.Array

    def log_likelihood(self, observation, poses, world=None):
        sigma = jnp.exp(self.log_sigma)
        return -jnp.sum((poses[:, :2] - observation[None, :]) ** 2, axis=1) / (2 * sigma**2)


def _data():
    rng = np.random.default_rng(0)
    poses = rng.normal(size=(6, 3)).astype(np.float32)
    observations = (poses[:, :2] + 0.1 * rng.normal(size=(6, 2))).astype(np.float32)
    candidates = (poses[:, None, :] + rng.normal(size=(6, 5, 3))).astype(np.float32)
    return observations, poses, candidates


def test_candidate_nll_matches_a_loop():
    observations, poses, candidates = _data()
    sensor = GaussianPosition(jnp.log(0.3))
    expected = 0.0
    for z, pose, others in zip(observations, poses, candidates, strict=True):
        scores = np.asarray(sensor.log_likelihood(z, np.concatenate([pose[None], others])))
        expected += np.log(np.sum(np.exp(scores.astype(np.float64)))) - scores[0]
    loss = calibration.candidate_nll(sensor, observations, poses, candidates)
    np.testing.assert_allclose(float(loss), expected / len(poses), rtol=1e-5)
    assert float(loss) >= 0.0


def test_candidate_nll_limits_and_gradient():
    observations, poses, candidates = _data()
    # A sensor that cannot tell the poses apart scores log(C + 1).
    blind = calibration.candidate_nll(
        GaussianPosition(jnp.log(1e4)), observations, poses, candidates
    )
    np.testing.assert_allclose(float(blind), np.log(6.0), rtol=1e-4)

    def loss(log_sigma):
        return calibration.candidate_nll(
            GaussianPosition(log_sigma), observations, poses, candidates
        )

    at = jnp.float32(np.log(0.5))
    grad = float(jax.jit(jax.grad(loss))(at))
    step = 1e-2
    finite = (float(loss(at + step)) - float(loss(at - step))) / (2 * step)
    np.testing.assert_allclose(grad, finite, rtol=1e-2)
