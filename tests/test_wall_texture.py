"""WallTextureModel: line and texture likelihoods vs brute-force loops, no NaN on invalid
input, jit / vmap / grad, and the strips + observation pipeline on a rendered corridor."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import sim
from jaxloc.features import to_gray
from jaxloc.sensors import (
    WallTextureMap,
    WallTextureModel,
    WallTextureObservation,
    WallWindow,
    observe_wall_texture,
    predicted_wall_lines,
    texture_strips,
)

SPACING = 0.05
NUM_COLUMNS = 20
D = 4


def _world(rng):
    """Walls y = 0 (x: 0 -> 10) and y = 2 (x: 10 -> 0), random strips."""
    start = np.array([[0.0, 0.0], [10.0, 2.0]], np.float32)
    direction = np.array([[1.0, 0.0], [-1.0, 0.0]], np.float32)
    strip = rng.normal(size=(2, D, 200)).astype(np.float32)
    valid = np.ones((2, 200), bool)
    valid[0, 120:130] = False
    return WallTextureMap(
        jnp.asarray(start), jnp.asarray(direction), jnp.full(2, 10.0), jnp.asarray(strip),
        jnp.asarray(valid), jnp.asarray(SPACING, jnp.float32),
    )  # fmt: skip


def _observation(world, pose, rng, noise=0.05):
    """Right-wall texture and both lines seen from ``pose`` (heading 0 only)."""
    x, y, theta = pose
    along = (np.arange(NUM_COLUMNS) + 0.5 - NUM_COLUMNS / 2) * SPACING
    strip = np.asarray(world.strip[0])
    index = np.round((x + along) / SPACING - 0.5).astype(int)
    features = strip[:, index] + noise * rng.normal(size=(D, NUM_COLUMNS))
    angle = np.array([-math.pi / 2 - theta, math.pi / 2 - theta], np.float32)
    offset = np.array([y, 2.0 - y], np.float32)
    return WallTextureObservation(
        line_angle=jnp.asarray(angle), line_offset=jnp.asarray(offset),
        line_valid=jnp.array([True, True]), texture_angle=jnp.asarray(angle[:1]),
        texture_offset=jnp.asarray(offset[:1]),
        features=jnp.asarray(features[None], jnp.float32),
        column_valid=jnp.ones((1, NUM_COLUMNS), bool),
        column_along=jnp.asarray(along[None], jnp.float32),
        column_ranges=jnp.asarray(np.hypot(along, y)[None], jnp.float32),
        strength=jnp.array([1.0]), texture_valid=jnp.array([True]),
    )  # fmt: skip


def _particles(rng, n=16):
    return jnp.asarray(
        np.stack([rng.uniform(1, 9, n), rng.uniform(0.3, 1.7, n), rng.normal(0, 0.1, n)], 1),
        jnp.float32,
    )


def _brute_line(model, z, poses, world):
    sa, sc = float(jnp.exp(model.log_angle_std)), float(jnp.exp(model.log_offset_std))
    eps = float(jax.nn.sigmoid(model.line_outlier_logit))
    out = []
    for x, y, th in np.asarray(poses, np.float64):
        total = 0.0
        for a, c, ok in zip(z.line_angle, z.line_offset, z.line_valid, strict=True):
            if not ok:
                continue
            best = -np.inf
            for s, t in zip(np.asarray(world.start), np.asarray(world.direction), strict=True):
                rel = np.array([x, y]) - s
                side = t[0] * rel[1] - t[1] * rel[0]
                normal = -np.sign(side) * np.array([-t[1], t[0]])
                pa = math.atan2(normal[1], normal[0]) - th
                da = math.atan2(math.sin(float(a) - pa), math.cos(float(a) - pa))
                dc = float(c) - abs(side)
                score = -0.5 * ((da / sa) ** 2 + (dc / sc) ** 2) - math.log(sa * sc * 2 * math.pi)
                best = max(best, score)
            uniform = 1.0 / (2 * math.pi * model.max_range)
            total += math.log((1 - eps) * math.exp(best) + eps * uniform)
        out.append(total)
    return np.array(out)


def _brute_energy(model, z, poses, world):
    strip = np.asarray(world.strip[0], np.float64)
    valid = np.asarray(world.strip_valid[0])
    beta = float(model.range_weight)
    energies = []
    for x, _, _ in np.asarray(poses, np.float64):
        num = den = 0.0
        count = 0
        for m in range(NUM_COLUMNS):
            u = x + float(z.column_along[0, m])
            f = u / SPACING - 0.5
            lo = int(math.floor(f))
            if lo < 0 or lo + 1 >= strip.shape[1] or not (valid[lo] and valid[lo + 1]):
                continue
            ref = (1 - (f - lo)) * strip[:, lo] + (f - lo) * strip[:, lo + 1]
            a = 1 + beta * float(z.column_ranges[0, m]) ** 2
            num += a * np.sum((np.asarray(z.features[0, :, m]) - ref) ** 2)
            den += a
            count += 1
        energies.append(num / den if count >= model.min_columns else np.nan)
    return np.array(energies)


@pytest.fixture(scope="module")
def setup():
    rng = np.random.default_rng(0)
    world = _world(rng)
    z = _observation(world, (4.0, 0.8, 0.0), rng)
    model = WallTextureModel.create(temperature=0.5, range_weight=0.7, min_columns=10)
    return rng, world, z, model


def test_line_likelihood_matches_brute_force(setup):
    rng, world, z, model = setup
    poses = _particles(rng)
    expected = _brute_line(model, z, poses, world)
    np.testing.assert_allclose(
        model.line_log_likelihood(z, poses, world), expected, rtol=1e-4, atol=1e-3
    )


def test_texture_energy_matches_brute_force(setup):
    rng, world, z, model = setup
    # Particles on the right-hand side so that the texture is associated with wall 0,
    # some of them over the invalid strip columns (u in [6.0, 6.5]).
    xs = np.concatenate([rng.uniform(1, 9, 12), [6.2, 0.1]])
    poses = jnp.asarray(np.stack([xs, np.full(14, 0.8), np.zeros(14)], 1), jnp.float32)
    energy, enough = jax.jit(model.texture_energies)(z, poses, world)
    expected = _brute_energy(model, z, poses, world)
    np.testing.assert_array_equal(np.asarray(enough[:, 0]), np.isfinite(expected))
    ok = np.isfinite(expected)
    np.testing.assert_allclose(np.asarray(energy[ok, 0]), expected[ok], rtol=1e-4, atol=1e-5)


def test_texture_peaks_at_the_true_along_wall_position(setup):
    _, world, z, model = setup
    xs = jnp.linspace(2.0, 6.0, 81)
    poses = jnp.stack([xs, jnp.full_like(xs, 0.8), jnp.zeros_like(xs)], 1)
    log_p = jax.jit(model.log_likelihood)(z, poses, world)
    assert abs(float(xs[jnp.argmax(log_p)]) - 4.0) < 0.051
    # Lines alone cannot tell the along-wall position apart.
    lines = jax.jit(WallTextureModel.create(use_texture=False).log_likelihood)(z, poses, world)
    np.testing.assert_allclose(lines, lines[0], atol=1e-4)


@pytest.mark.slow
def test_no_measurement_is_uniform_and_never_nan(setup):
    rng, world, z, model = setup
    poses = _particles(rng)
    plain = z._replace(strength=jnp.array([0.0]))  # textureless: below min strength
    np.testing.assert_allclose(model.texture_log_likelihood(plain, poses, world), 0.0)
    empty = jax.tree_util.tree_map(jnp.zeros_like, z)  # nothing valid at all, zeros
    out = model.log_likelihood(empty, poses, world)
    np.testing.assert_array_equal(out, 0.0)
    garbage = z._replace(features=jnp.full_like(z.features, 1e6))
    assert np.all(np.isfinite(model.log_likelihood(garbage, poses, world)))
    both_off = WallTextureModel.create(use_lines=False, use_texture=False)
    np.testing.assert_array_equal(both_off.log_likelihood(z, poses, world), 0.0)


@pytest.mark.slow
def test_jit_vmap_and_gradients(setup):
    rng, world, z, model = setup
    poses = _particles(rng)
    eager = model.log_likelihood(z, poses, world)
    jitted = jax.jit(lambda m, obs, p, w: m.log_likelihood(obs, p, w))(model, z, poses, world)
    np.testing.assert_allclose(jitted, eager, rtol=1e-5, atol=1e-4)
    stacked = jax.tree_util.tree_map(lambda a: jnp.stack([a, a]), z)
    batched = jax.jit(jax.vmap(lambda obs: model.log_likelihood(obs, poses, world)))(stacked)
    assert batched.shape == (2, poses.shape[0])
    np.testing.assert_allclose(batched[1], eager, rtol=1e-5, atol=1e-4)

    def loss(m):
        return jnp.sum(m.log_likelihood(z, poses, world))

    grads = jax.jit(jax.grad(loss))(model)
    for name in ("log_temperature", "log_range_weight", "texture_outlier_logit", "log_offset_std"):
        assert np.isfinite(float(getattr(grads, name))), name

    # Finite differences in the temperature (texture term only: float32 sums).
    near = jnp.stack([jnp.linspace(3.9, 4.1, 5), jnp.full(5, 0.8), jnp.zeros(5)], 1)

    @jax.jit
    def loss(m):
        return jnp.sum(m.texture_log_likelihood(z, near, world))

    grads = jax.jit(jax.grad(loss))(model)
    step = 2e-2
    plus = model.replace(log_temperature=model.log_temperature + step)
    minus = model.replace(log_temperature=model.log_temperature - step)
    numeric = (loss(plus) - loss(minus)) / (2 * step)
    np.testing.assert_allclose(float(grads.log_temperature), float(numeric), rtol=2e-2, atol=1e-3)
    assert abs(float(grads.log_temperature)) > 1e-2


def test_create_rejects_bad_values():
    with pytest.raises(ValueError, match="temperature"):
        WallTextureModel.create(temperature=0.0)
    with pytest.raises(ValueError, match="texture_outlier"):
        WallTextureModel.create(texture_outlier=1.0)


@pytest.mark.slow
def test_rendered_corridor_strips_and_observation():
    scene = sim.corridor_world(jax.random.key(1), length=8.0)
    walls = np.asarray(scene.world.segments[:4])
    window = WallWindow(width_m=1.6, num_columns=32)
    xs = np.arange(0.125, 8.0, 0.25)
    mapping = jnp.asarray(np.stack([xs, np.full_like(xs, 1.0), 0 * xs], 1), jnp.float32)
    images = jax.vmap(to_gray)(sim.render_panoramas(scene.world, mapping, height=32, width=256))
    world = texture_strips(images, mapping, walls, window)
    assert world.strip.shape == (4, 8, 160)
    assert bool(jnp.all(world.strip_valid[:2, :160]))
    pose = jnp.array([3.3, 0.7, 0.05])
    angle, offset, on = predicted_wall_lines(pose[None], world)
    order = jnp.argsort(jnp.where(on[0], offset[0], 1e9))
    image = to_gray(sim.render_panorama(scene.world, pose, height=32, width=256))
    z = observe_wall_texture(image, angle[0][order], offset[0][order], on[0][order], window)
    assert bool(jnp.all(z.texture_valid))
    model = WallTextureModel.create(temperature=0.05, min_texture_strength=0.0)
    xs = jnp.linspace(2.3, 4.3, 41)
    poses = jnp.stack([xs, jnp.full_like(xs, 0.7), jnp.full_like(xs, 0.05)], 1)
    log_p = jax.jit(model.log_likelihood)(z, poses, world)
    assert abs(float(xs[jnp.argmax(log_p)]) - 3.3) <= 0.1
