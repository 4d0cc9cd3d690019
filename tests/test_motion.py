"""Motion models: sampling moments agree with log_prob, against analytic values."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import geometry
from jaxloc.motion import OdometryMotionModel, VelocityMotionModel, decompose_odometry

N = 100_000


def gaussian_entropy(stds):
    return sum(0.5 * math.log(2 * math.pi * math.e * float(s) ** 2) for s in stds)


@pytest.fixture(scope="module")
def odometry():
    return OdometryMotionModel.create(alphas=(0.1, 0.05, 0.08, 0.02))


@pytest.fixture(scope="module")
def sample_and_score():
    @jax.jit
    def f(model, key, poses, control):
        moved = model.sample(key, poses, control)
        return moved, model.log_prob(moved, poses, control)

    return f


@pytest.mark.slow
@pytest.mark.parametrize(
    "control",
    [(0.5, 0.1, 0.3), (-0.4, 0.05, -0.2), (1.0, 0.0, 0.0)],
    ids=["fwd", "back", "straight"],
)
def test_odometry_sample_and_log_prob_agree(odometry, sample_and_score, control):
    control = jnp.asarray(control, jnp.float32)
    start = jnp.tile(jnp.array([[1.0, -2.0, 0.7]]), (N, 1))
    moved, log_prob = sample_and_score(odometry, jax.random.key(0), start, control)
    rot1, trans, rot2 = decompose_odometry(control)
    stds = odometry.noise_std(rot1, trans, rot2)
    # E[-log p] of a density evaluated at its own samples is its entropy.
    assert abs(float(-log_prob.mean()) - gaussian_entropy(stds)) < 0.02
    # Mean displacement: E[t cos(rot1 + e)] = t cos(rot1) exp(-s_rot1^2 / 2) (analytic).
    increment = geometry.relative_pose(start, moved)
    shrink = math.exp(-0.5 * float(stds[0]) ** 2)
    expected = np.array([math.cos(rot1), math.sin(rot1)]) * float(trans) * shrink
    np.testing.assert_allclose(increment[:, :2].mean(0), expected, atol=0.005)
    # The translation spread matches s_trans (in the commanded direction).
    along = jnp.cos(rot1) * increment[:, 0] + jnp.sin(rot1) * increment[:, 1]
    assert abs(float(along.std()) / float(stds[1]) - 1.0) < 0.05


@pytest.mark.slow
def test_odometry_log_prob_is_maximal_at_the_commanded_move(odometry):
    control = jnp.array([0.6, 0.2, 0.4])
    start = jnp.zeros((1, 3))
    exact = geometry.compose(start, control[None])
    lp_exact = odometry.log_prob(exact, start, control)
    offsets = jnp.array([[0.05, 0, 0], [0, 0.05, 0], [0, 0, 0.05], [-0.05, 0.02, -0.03]])
    lp_off = odometry.log_prob(geometry.compose(exact, offsets), jnp.zeros((4, 3)), control)
    assert bool(jnp.all(lp_off < lp_exact))


@pytest.mark.slow
def test_odometry_in_place_rotation_is_finite(odometry):
    control = jnp.array([0.0, 0.0, 0.5])
    start = jnp.zeros((1000, 3))
    moved = odometry.sample(jax.random.key(1), start, control)
    assert bool(jnp.all(jnp.isfinite(moved)))
    assert bool(jnp.all(jnp.isfinite(odometry.log_prob(moved, start, control))))
    grad = jax.grad(lambda m: m.log_prob(moved, start, control).sum())(odometry)
    assert bool(jnp.all(jnp.isfinite(grad.raw_alphas)))


@pytest.mark.slow
def test_odometry_gradient_matches_finite_differences(odometry):
    control = jnp.array([0.5, 0.1, 0.3])
    start = jnp.zeros((2000, 3))
    moved = odometry.sample(jax.random.key(2), start, control)

    def loss(raw):
        return odometry.replace(raw_alphas=raw).log_prob(moved, start, control).mean()

    raw = odometry.raw_alphas
    grad = jax.grad(loss)(raw)
    eps = 1e-2
    for i in range(4):
        e = jnp.zeros(4).at[i].set(eps)
        fd = (loss(raw + e) - loss(raw - e)) / (2 * eps)
        assert abs(float(grad[i]) - float(fd)) < 2e-2 * max(1.0, abs(float(fd)))


@pytest.mark.parametrize("control", [(0.5, 0.3, 0.5), (0.8, 0.0, 0.25), (-0.3, -0.4, 0.5)])
def test_velocity_sample_and_log_prob_agree(sample_and_score, control):
    model = VelocityMotionModel.create()
    control = jnp.asarray(control, jnp.float32)
    start = jnp.tile(jnp.array([[0.0, 0.0, -1.0]]), (N, 1))
    moved, log_prob = sample_and_score(model, jax.random.key(3), start, control)
    assert (
        abs(float(-log_prob.mean()) - gaussian_entropy(model.noise_std(control[0], control[1])))
        < 0.02
    )
    # Noise-free arc endpoint (textbook form) for the mean displacement.
    v, w, dt = (float(c) for c in control)
    if abs(w) > 1e-6:
        dx, dy = v / w * math.sin(w * dt), v / w * (1 - math.cos(w * dt))
    else:
        dx, dy = v * dt, 0.0
    increment = geometry.relative_pose(start, moved)
    np.testing.assert_allclose(increment[:, :2].mean(0), [dx, dy], atol=0.01)


@pytest.mark.slow
def test_motion_models_jit_vmap_and_no_retrace(odometry):
    traces = []

    @jax.jit
    def f(key, poses, control):
        traces.append(1)
        return odometry.sample(key, poses, control)

    poses = jnp.zeros((8, 3))
    control = jnp.array([0.1, 0.0, 0.1])
    a = f(jax.random.key(0), poses, control)
    b = f(jax.random.key(0), poses + 0.0, control * 1.0)
    np.testing.assert_allclose(a, odometry.sample(jax.random.key(0), poses, control), atol=1e-6)
    np.testing.assert_allclose(a, b)
    assert len(traces) == 1
    keys = jax.random.split(jax.random.key(1), 5)
    batch = jax.vmap(odometry.sample, in_axes=(0, None, None))(keys, poses, control)
    assert batch.shape == (5, 8, 3)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(alphas=(0.1, -0.1, 0.1, 0.1)),
        dict(alphas=(0.1, 0.1, 0.1)),
        dict(alphas=(0.1,) * 3 + (float("nan"),)),
    ],
)
def test_bad_alphas_raise(kwargs):
    with pytest.raises(ValueError, match="alpha"):
        OdometryMotionModel.create(**kwargs)
    with pytest.raises(ValueError, match="alpha"):
        VelocityMotionModel.create(alphas=(0.1, 0.1, -1, 0.1, 0.1, 0.1))


def test_missing_odometry_wrapper(odometry, sample_and_score):
    from jaxloc.motion import MissingOdometryMotionModel

    model = MissingOdometryMotionModel.create(odometry, walk_std=(0.4, 0.3, 0.2))
    start = jnp.tile(jnp.array([[1.0, 2.0, 0.5]]), (N, 1))
    increment = jnp.array([0.5, 0.1, 0.3])
    # Odometry present: exactly the wrapped model (same key split aside, same law).
    present, log_prob = sample_and_score(
        model, jax.random.key(0), start, (increment, jnp.bool_(False))
    )
    rot1, trans, rot2 = decompose_odometry(increment)
    assert (
        abs(float(-log_prob.mean()) - gaussian_entropy(odometry.noise_std(rot1, trans, rot2)))
        < 0.02
    )
    # Odometry missing: the guessed increment, then a robot-frame random walk with the
    # given std, consistent with log_prob.
    walked, log_prob = sample_and_score(
        model, jax.random.key(1), start, (increment, jnp.bool_(True))
    )
    guessed = geometry.compose(start, jnp.broadcast_to(increment, start.shape))
    step = np.asarray(geometry.relative_pose(guessed, walked))
    np.testing.assert_allclose(step.std(0), [0.4, 0.3, 0.2], rtol=0.02)
    np.testing.assert_allclose(step.mean(0), 0.0, atol=0.01)
    assert abs(float(-log_prob.mean()) - gaussian_entropy((0.4, 0.3, 0.2))) < 0.02
    with pytest.raises(ValueError, match="walk_std"):
        MissingOdometryMotionModel.create(odometry, walk_std=(0.1, 0.0, 0.1))
