"""jaxloc.calibration.along_wall: candidates, per-frame terms, the loss and its summary
against NumPy loops, under jit and grad, and a fit that lowers the loss of a real
WallTextureModel on a rendered corridor."""

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from flax import struct

from jaxloc import calibration, sim
from jaxloc.sensors import WallTextureModel, WallWindow


class _Frames(NamedTuple):
    centre: jnp.ndarray  # [T] the along-wall position the toy texture term prefers
    valid: jnp.ndarray  # [T, 1]


@struct.dataclass
class _Toy:
    """``texture_log_likelihood = -(x - centre)^2 / (2 s^2)``, ``texture_valid = valid``."""

    log_scale: jnp.ndarray

    def texture_log_likelihood(self, z, poses, world):
        return -((poses[:, 0] - z.centre) ** 2) / (2 * jnp.exp(2 * self.log_scale)) + world

    def texture_valid(self, z):
        return z.valid


def _reference_terms(scale, centres, poses, offsets):
    nll, soft = [], []
    for centre, pose in zip(centres, poses, strict=True):
        log_p = np.array([-((pose[0] + o - centre) ** 2) / (2 * scale**2) for o in offsets])
        log_p = log_p - (log_p.max() + math.log(np.sum(np.exp(log_p - log_p.max()))))
        nll.append(-log_p[len(offsets) // 2])
        soft.append(float(np.sum(np.exp(log_p) * offsets)))
    return np.array(nll), np.array(soft)


@pytest.fixture(scope="module")
def toy():
    rng = np.random.default_rng(0)
    poses = jnp.asarray(np.stack([rng.uniform(1, 9, 6), rng.uniform(0.5, 1.5, 6), np.zeros(6)], 1))
    centres = np.asarray(poses[:, 0]) + rng.normal(0, 0.2, 6)
    valid = np.array([True, True, False, True, True, True])[:, None]
    frames = _Frames(jnp.asarray(centres, jnp.float32), jnp.asarray(valid))
    return poses.astype(jnp.float32), frames, _Toy(jnp.asarray(math.log(0.3), jnp.float32))


def test_candidates_shift_each_pose_along_the_wall():
    poses = jnp.array([[1.0, 0.5, 0.1], [2.0, 1.5, -0.2]])
    candidates, offsets = calibration.along_wall_candidates(poses, 1.0, 5)
    np.testing.assert_allclose(offsets, [-1.0, -0.5, 0.0, 0.5, 1.0])
    assert candidates.shape == (2, 5, 3)
    np.testing.assert_array_equal(candidates[:, 2], poses)
    np.testing.assert_allclose(candidates[1, 0], [1.0, 1.5, -0.2])
    diagonal, _ = calibration.along_wall_candidates(poses, 1.0, 5, direction=(0.6, 0.8))
    np.testing.assert_allclose(diagonal[0, 4], [1.6, 1.3, 0.1], atol=1e-6)


@pytest.mark.slow
def test_terms_loss_and_summary_match_numpy_loops(toy):
    poses, frames, model = toy
    candidates, offsets = calibration.along_wall_candidates(poses, 1.0, 41)
    nll, soft, measured = calibration.along_wall_terms(model, frames, candidates, offsets, 0.0)
    ref_nll, ref_soft = _reference_terms(0.3, np.asarray(frames.centre), poses, offsets)
    np.testing.assert_allclose(nll, ref_nll, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(soft, ref_soft, atol=1e-5)
    np.testing.assert_array_equal(measured, np.asarray(frames.valid[:, 0]))

    data = [(frames, candidates, offsets, 0.0), (frames, candidates, offsets, 5.0)]
    loss = jax.jit(calibration.along_wall_nll)(model, data)
    assert float(loss) == pytest.approx(ref_nll[measured].mean(), rel=1e-4)
    summary = calibration.along_wall_summary(model, frames, candidates, offsets, 0.0)
    assert summary["nll"] == pytest.approx(ref_nll[measured].mean(), rel=1e-4)
    assert summary["soft_argmin_rms_m"] == pytest.approx(
        math.sqrt(np.mean(ref_soft[measured] ** 2)), rel=1e-4
    )
    assert summary["measured_fraction"] == pytest.approx(5 / 6)


@pytest.mark.slow
def test_loss_gradient_matches_finite_differences(toy):
    poses, frames, model = toy
    candidates, offsets = calibration.along_wall_candidates(poses, 1.0, 41)
    data = [(frames, candidates, offsets, 0.0)]

    def loss(log_scale):
        return calibration.along_wall_nll(_Toy(log_scale), data)

    x = model.log_scale
    grad = float(jax.grad(loss)(x))
    step = 1e-2
    numeric = (float(loss(x + step)) - float(loss(x - step))) / (2 * step)
    assert math.isfinite(grad) and grad == pytest.approx(numeric, rel=2e-2)


def test_no_measuring_frame_gives_a_zero_loss_and_none(toy):
    poses, frames, model = toy
    frames = frames._replace(valid=jnp.zeros_like(frames.valid))
    candidates, offsets = calibration.along_wall_candidates(poses, 1.0, 5)
    assert float(calibration.along_wall_nll(model, [(frames, candidates, offsets, 0.0)])) == 0.0
    summary = calibration.along_wall_summary(model, frames, candidates, offsets, 0.0)
    assert summary == {"nll": None, "soft_argmin_rms_m": None, "measured_fraction": 0.0}


@pytest.mark.slow
def test_fit_lowers_the_loss_of_a_wall_texture_model():
    scene = sim.corridor_world(jax.random.key(1), length=8.0)
    rig = sim.LaserCameraRig.create(
        scene.world, sim.corridor_grid(8.0, 2.0, 0.02), num_beams=121, image_height=24,
        image_width=256,
    )  # fmt: skip
    window = WallWindow(width_m=1.6, num_columns=32)
    mapping = sim.centre_line_poses(8.0, 2.0, 0.5)
    world = rig.texture_map(
        jax.random.key(2), mapping, np.asarray(scene.world.segments[:4]), window
    )
    poses = sim.weaving_drive(1.5, 4.3, (0.6, 1.4), num_weaves=1)
    observations = rig.observe(jax.random.key(3), poses, window)
    candidates, offsets = calibration.along_wall_candidates(poses, 1.0, 5)
    model = WallTextureModel.create(temperature=0.5, max_range=4.0)
    data = [(observations, candidates, offsets, world)]
    fitted = calibration.fit(
        model, calibration.along_wall_nll, data, optax.adam(0.1), 20,
        trainable=("log_temperature", "log_range_weight", "texture_outlier_logit"),
    )  # fmt: skip
    assert fitted.final_loss < float(fitted.losses[0])
