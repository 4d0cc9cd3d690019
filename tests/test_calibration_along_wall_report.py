"""jaxloc.calibration.along_wall_report: the texture parameters of a WallTextureModel
(constrained values, the outlier rate a logistic of its logit) followed by
along_wall_summary; TEXTURE_PARAMETERS are fields of the model; fit_along_wall is
calibration.fit with Adam on those parameters only."""

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from flax import struct
from scipy.special import logsumexp

from jaxloc import calibration
from jaxloc.sensors import WallTextureModel


class _Frames(NamedTuple):
    centre: jnp.ndarray  # [T]
    valid: jnp.ndarray  # [T, 1]


class _ToyTexture(NamedTuple):
    """A WallTextureModel's texture parameters with a Gaussian texture term."""

    model: WallTextureModel

    def __getattr__(self, name):
        return getattr(self.model, name)

    def texture_log_likelihood(self, z, poses, world):
        return -((poses[:, 0] - z.centre) ** 2) / (2 * 0.3**2)

    def texture_valid(self, z):
        return z.valid


def test_report_is_the_texture_parameters_then_the_summary():
    model = WallTextureModel.create(temperature=0.07, range_weight=0.4, texture_outlier=0.15)
    toy = _ToyTexture(model)
    poses = jnp.asarray([[2.0, 0.8, 0.0], [3.0, 1.2, 0.0], [4.0, 0.9, 0.0]], jnp.float32)
    frames = _Frames(
        jnp.asarray([2.1, 2.9, 4.3], jnp.float32), jnp.asarray([[True], [False], [True]])
    )
    candidates, offsets = calibration.along_wall_candidates(poses, 1.0, 21)
    report = calibration.along_wall_report(toy, frames, candidates, offsets, None)
    summary = calibration.along_wall_summary(toy, frames, candidates, offsets, None)
    assert list(report)[:3] == ["temperature", "range_weight", "texture_outlier"]
    assert {key: report[key] for key in summary} == summary
    assert report["temperature"] == pytest.approx(0.07, rel=1e-5)
    assert report["range_weight"] == pytest.approx(0.4, rel=1e-5)
    logit = float(model.texture_outlier_logit)
    assert report["texture_outlier"] == pytest.approx(1 / (1 + math.exp(-logit)), rel=1e-6)
    assert report["texture_outlier"] == pytest.approx(0.15, rel=1e-5)
    assert summary["measured_fraction"] == pytest.approx(2 / 3)
    # NumPy: log p_tc = -(x_tc - centre_t)^2 / (2 0.3^2) normalised over the candidates;
    # nll_t = -log p_t at the centre offset, soft_t = sum_c p_tc offsets_c; frames 0 and 2.
    x = np.asarray(candidates, np.float64)[..., 0]
    log_p = -((x - np.asarray(frames.centre, np.float64)[:, None]) ** 2) / (2 * 0.3**2)
    log_p = log_p - logsumexp(log_p, axis=1, keepdims=True)
    nll = -log_p[[0, 2], len(offsets) // 2]
    soft = np.exp(log_p[[0, 2]]) @ np.asarray(offsets, np.float64)
    assert summary["nll"] == pytest.approx(nll.mean(), rel=1e-5)
    assert summary["soft_argmin_rms_m"] == pytest.approx(np.sqrt(np.mean(soft**2)), rel=1e-4)


def test_texture_parameters_are_fields_of_the_model():
    model = WallTextureModel.create()
    for name in calibration.TEXTURE_PARAMETERS:
        assert isinstance(getattr(model, name), jnp.ndarray), name


@struct.dataclass
class _Learnable:
    """The texture parameters' names in a Gaussian texture term; ``centre_shift`` is not
    one of them and must stay fixed."""

    log_temperature: jnp.ndarray
    log_range_weight: jnp.ndarray
    texture_outlier_logit: jnp.ndarray
    centre_shift: jnp.ndarray

    def texture_log_likelihood(self, z, poses, world):
        scale = jnp.exp(self.log_temperature) + jnp.exp(self.log_range_weight)
        mixed = -((poses[:, 0] - z.centre - self.centre_shift) ** 2) / (2 * scale**2)
        return mixed + jax.nn.log_sigmoid(-self.texture_outlier_logit)

    def texture_valid(self, z):
        return z.valid


def test_fit_along_wall_is_adam_on_the_texture_parameters():
    model = _Learnable(*(jnp.asarray(v, jnp.float32) for v in (-1.0, -2.0, -1.5, 0.1)))
    poses = jnp.asarray([[2.0, 0.8, 0.0], [3.0, 1.2, 0.0], [4.0, 0.9, 0.0]], jnp.float32)
    frames = _Frames(jnp.asarray([2.1, 2.9, 4.3], jnp.float32), jnp.ones((3, 1), bool))
    candidates, offsets = calibration.along_wall_candidates(poses, 1.0, 21)
    data = [(frames, candidates, offsets, None)]
    result = calibration.fit_along_wall(model, data, 0.05, 6)
    reference = calibration.fit(
        model, calibration.along_wall_nll, data, optax.adam(0.05), 6,
        trainable=("log_temperature", "log_range_weight", "texture_outlier_logit"),
    )  # fmt: skip
    np.testing.assert_array_equal(np.asarray(result.losses), np.asarray(reference.losses))
    assert float(result.params.centre_shift) == pytest.approx(0.1)
    assert float(result.params.log_temperature) != pytest.approx(-1.0)
    assert float(result.final_loss) < float(result.losses[0])
