"""Laser sensor models against independent references (quadrature, a NumPy likelihood field)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, ndimage

from jaxloc import maps
from jaxloc.sensors import BeamModel, LikelihoodFieldModel, select_beams

RES = 0.1


@pytest.fixture(scope="module")
def room():
    data = np.zeros((60, 80), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[20:30, 40:45] = 100
    return maps.OccupancyGrid.create(data, RES, origin=(-1.0, -2.0, 0.0))


@pytest.fixture(scope="module")
def beam_model():
    return BeamModel.create(
        z_hit=0.7,
        z_short=0.15,
        z_max=0.05,
        z_rand=0.1,
        sigma_hit=0.15,
        lambda_short=0.5,
        max_range=8.0,
    )


@pytest.mark.slow
@pytest.mark.parametrize("z_star", [0.3, 2.0, 5.0, 7.9])
def test_beam_density_integrates_to_one(beam_model, z_star):
    density = lambda z: float(
        jnp.exp(beam_model.beam_log_density(jnp.float32(z), jnp.float32(z_star)))
    )
    z_max = beam_model.max_range
    breaks = [z_star, z_max - 5 * beam_model.max_width]
    total, _ = integrate.quad(density, 0.0, z_max, points=breaks, limit=400)
    assert abs(total - 1.0) < 2e-3


def test_beam_components_match_textbook_formulas(beam_model):
    z, z_star = 1.2, 2.5
    log_c = np.asarray(beam_model.component_log_densities(jnp.float32(z), jnp.float32(z_star)))
    s, lam, zm = 0.15, 0.5, 8.0
    eta = 0.5 * (
        math.erf((zm - z_star) / (s * math.sqrt(2))) - math.erf(-z_star / (s * math.sqrt(2)))
    )
    hit = math.exp(-0.5 * ((z - z_star) / s) ** 2) / (s * math.sqrt(2 * math.pi)) / eta
    short = lam * math.exp(-lam * z) / (1 - math.exp(-lam * z_star))
    np.testing.assert_allclose(np.exp(log_c[[0, 1, 3]]), [hit, short, 1 / zm], rtol=1e-4)
    # Beyond z* the short component is zero.
    assert np.isneginf(
        float(beam_model.component_log_densities(jnp.float32(3.0), jnp.float32(2.5))[1])
    )


@pytest.mark.slow
def test_beam_sampling_matches_density(beam_model):
    z_star = jnp.full((200_000,), 3.0)
    z = np.asarray(beam_model.sample_ranges(jax.random.key(0), z_star))
    no_return = np.isinf(z).mean()
    assert abs(no_return - 0.05) < 0.005
    finite = z[np.isfinite(z)]
    hist, edges = np.histogram(finite, bins=40, range=(0, 8.0))
    centres = 0.5 * (edges[1:] + edges[:-1])
    dens = np.exp(
        np.asarray(beam_model.beam_log_density(jnp.asarray(centres, jnp.float32), jnp.float32(3.0)))
    )
    expected = dens * (edges[1] - edges[0]) * len(z)
    # Compare away from the (narrow) max spike and the sharp hit peak.
    sel = (np.abs(centres - 3.0) > 0.5) & (centres < 7.5)
    np.testing.assert_allclose(hist[sel], expected[sel], rtol=0.1)


def numpy_likelihood_field(
    grid_data, res, origin, poses, ranges, angles, z_hit, z_rand, sigma, z_max, cap
):
    occupied = grid_data == 100
    dist = ndimage.distance_transform_edt(~occupied) * res
    dist = np.minimum(dist, cap)
    out = np.zeros(len(poses))
    for i, (x, y, t) in enumerate(poses):
        ex = x + ranges * np.cos(t + angles)
        ey = y + ranges * np.sin(t + angles)
        col = np.floor((ex - origin[0]) / res).astype(int)
        row = np.floor((ey - origin[1]) / res).astype(int)
        inside = (col >= 0) & (col < grid_data.shape[1]) & (row >= 0) & (row < grid_data.shape[0])
        d = np.full(len(ranges), cap)
        d[inside] = dist[row[inside], col[inside]]
        p = z_hit * np.exp(-0.5 * (d / sigma) ** 2) / (sigma * np.sqrt(2 * np.pi)) + z_rand / z_max
        out[i] = np.log(p).sum()
    return out


@pytest.mark.slow
def test_likelihood_field_matches_numpy_reference(room):
    model = LikelihoodFieldModel.create(z_hit=0.8, z_rand=0.2, sigma=0.2, max_range=10.0)
    rng = np.random.default_rng(0)
    poses = np.stack(
        [rng.uniform(0, 6, 50), rng.uniform(-1, 3, 50), rng.uniform(-np.pi, np.pi, 50)], 1
    )
    angles = np.linspace(-np.pi / 2, np.pi / 2, 37)
    ranges = rng.uniform(0.2, 9.0, 37)
    scan = select_beams(
        jnp.asarray(ranges, jnp.float32), jnp.asarray(angles, jnp.float32), 37, 0.0, 10.0
    )
    got = jax.jit(model.log_likelihood)(scan, jnp.asarray(poses, jnp.float32), room)
    ref = numpy_likelihood_field(
        np.asarray(room.data),
        RES,
        (-1.0, -2.0),
        poses,
        ranges,
        angles,
        0.8,
        0.2,
        0.2,
        10.0,
        room.max_distance,
    )
    # float32 end points may fall in the neighbouring cell for a few beams.
    np.testing.assert_allclose(np.asarray(got), ref, rtol=2e-2)
    # The cached per-cell table scores exactly like the direct computation.
    cached = jax.jit(model.precompute(room).log_likelihood)(
        scan, jnp.asarray(poses, jnp.float32), room
    )
    np.testing.assert_allclose(np.asarray(cached), np.asarray(got), rtol=1e-5)


@pytest.mark.slow
def test_likelihood_field_honours_origin_yaw():
    data = np.zeros((30, 50), np.int8)
    data[10:14, 20:24] = 100
    yawed = maps.OccupancyGrid.create(data, 0.1, origin=(1.0, -0.5, 0.4))
    model = LikelihoodFieldModel.create(sigma=0.2, max_range=10.0)
    rng = np.random.default_rng(3)
    poses = jnp.asarray(
        np.stack([rng.uniform(0, 4, 20), rng.uniform(0, 3, 20), rng.uniform(-3, 3, 20)], 1),
        jnp.float32,
    )
    angles = jnp.linspace(-1.5, 1.5, 25)
    scan = select_beams(jnp.asarray(rng.uniform(0.2, 4.0, 25), jnp.float32), angles, 25, 0.0, 10.0)
    from jaxloc.sensors import beam_endpoints

    ends = beam_endpoints(poses, scan.ranges, scan.beam_angles)
    via_lookup = model.log_density_of_distance(maps.lookup_distance(yawed, ends)).sum(-1)
    np.testing.assert_allclose(model.log_likelihood(scan, poses, yawed), via_lookup, rtol=1e-4)


@pytest.mark.slow
def test_likelihood_field_derivative_rule_matches_autodiff_and_differences(room):
    """``scan_log_density`` has a written-out derivative rule (one pass, ``[N]``
    residuals). In float64 its value, forward and reverse derivatives equal automatic
    differentiation of the plain expression (``log_density_of_distance``, masked and
    summed), with each input differentiated alone, the parameters together and all
    three (the rule skips the terms of inputs without a tangent), including the per-beam
    distances a bilinear look-up passes on; the full model's gradients match central
    differences.
    """
    from jaxloc.sensors import likelihood_field as lf_lib

    rng = np.random.default_rng(11)
    with jax.enable_x64(True):
        distance = jnp.asarray(rng.uniform(0.0, 1.5, (6, 9)))
        mask = jnp.asarray(rng.uniform(size=9) > 0.3)
        logits = jnp.asarray([0.4, -1.1])
        log_sigma = jnp.asarray(math.log(0.25))
        weights = jnp.asarray(rng.normal(size=6))
        inputs = (distance, logits, log_sigma)

        def plain(d, u, s):
            terms = LikelihoodFieldModel(u, s, max_range=12.0).log_density_of_distance(d)
            return jnp.sum(jnp.where(mask[None, :], terms, 0.0), axis=-1)

        def rule(d, u, s):
            return lf_lib.scan_log_density(d, mask, u, s, 12.0)

        np.testing.assert_allclose(rule(*inputs), plain(*inputs), rtol=1e-14)
        for argnums in [(0,), (1,), (2,), (1, 2), (0, 1, 2)]:
            got = jax.grad(lambda *a: weights @ rule(*a), argnums)(*inputs)
            want = jax.grad(lambda *a: weights @ plain(*a), argnums)(*inputs)
            for g, w in zip(got, want, strict=True):
                np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-14)
        tangents = tuple(jnp.asarray(rng.normal(size=np.shape(x))) for x in inputs)
        got = jax.jvp(rule, inputs, tangents)
        want = jax.jvp(plain, inputs, tangents)
        np.testing.assert_allclose(got[1], want[1], rtol=1e-12)
        batched = jax.jit(jax.vmap(rule, in_axes=(0, None, None)))(
            jnp.stack([distance, 2 * distance]), logits, log_sigma
        )
        np.testing.assert_allclose(batched[1], rule(2 * distance, logits, log_sigma), rtol=1e-13)

        # The model under jit: nearest (parameters only) and bilinear (poses too)
        # against central differences.
        angles = jnp.linspace(-1.5, 1.5, 13)
        scan = select_beams(jnp.linspace(0.5, 3.0, 13), angles, 13, 0.0, 8.0)
        poses = jnp.asarray([[2.0, 0.5, 0.3], [1.0, 1.0, -0.5], [3.1, 1.4, 2.0]])
        grid = maps.OccupancyGrid.create(np.asarray(room.data), RES, origin=(-1.0, -2.0, 0.0))
        for interpolation in ("nearest", "bilinear"):
            model = LikelihoodFieldModel.create(
                z_hit=0.85, z_rand=0.15, sigma=0.2, max_range=8.0, interpolation=interpolation
            )
            model = model.replace(
                mixture_logits=model.mixture_logits.astype(jnp.float64),
                log_sigma=model.log_sigma.astype(jnp.float64),
            )

            def loss(u, s, x, model=model):
                scored = model.replace(mixture_logits=u, log_sigma=s).log_likelihood(scan, x, grid)
                return jnp.sum(scored * jnp.asarray([1.0, -0.5, 2.0]))

            point = (model.mixture_logits, model.log_sigma, poses)
            grads = jax.jit(jax.grad(loss, argnums=(0, 1, 2)))(*point)
            value = jax.jit(loss)
            checked = (0, 1, 2) if interpolation == "bilinear" else (0, 1)
            for arg in checked:
                flat = np.asarray(point[arg], np.float64).ravel()
                numeric = np.empty_like(flat)
                for i in range(flat.size):
                    step = np.zeros_like(flat)
                    step[i] = 1e-6
                    args_plus = list(point)
                    args_minus = list(point)
                    args_plus[arg] = jnp.asarray((flat + step).reshape(np.shape(point[arg])))
                    args_minus[arg] = jnp.asarray((flat - step).reshape(np.shape(point[arg])))
                    numeric[i] = (value(*args_plus) - value(*args_minus)) / 2e-6
                np.testing.assert_allclose(
                    np.asarray(grads[arg]).ravel(), numeric, rtol=1e-6, atol=1e-6
                )


@pytest.mark.slow
def test_true_pose_scores_best(room, beam_model):
    angles = jnp.linspace(-np.pi / 2, np.pi / 2, 61)
    truth = jnp.array([[2.0, 0.5, 0.3]])
    clean = BeamModel.create(
        z_hit=0.9, z_short=0.05, z_max=0.025, z_rand=0.025, sigma_hit=0.05, max_range=8.0
    )
    expected = jax.jit(maps.raycast, static_argnums=3)(room, truth, angles, 8.0)
    z = jax.jit(clean.sample_ranges)(jax.random.key(1), expected)[0]
    offsets = jnp.array([[0, 0, 0], [0.3, 0, 0], [0, -0.3, 0], [0, 0, 0.2], [-0.4, 0.4, -0.3]])
    candidates = truth + offsets
    lf = LikelihoodFieldModel.create(max_range=8.0)
    for model, keep in ((beam_model, True), (lf, False)):
        scan = select_beams(z, angles, 61, 0.0, 8.0, keep_no_return=keep)
        scores = jax.jit(model.log_likelihood)(scan, candidates, room)
        assert int(jnp.argmax(scores)) == 0


@pytest.mark.slow
def test_select_beams_policy():
    ranges = jnp.array([1.0, jnp.nan, 0.01, jnp.inf, 2.0, 30.0, 3.0, 4.0, 5.0, -1.0])
    angles = jnp.arange(10, dtype=jnp.float32)
    scan = select_beams(ranges, angles, 3, min_range=0.05, max_range=20.0)
    # Valid: indices 0, 4, 6, 7, 8 -> evenly spaced three of five: 0, 1, 3 -> raw 0, 4, 7.
    np.testing.assert_array_equal(np.asarray(scan.beam_angles), [0, 4, 7])
    assert bool(scan.mask.all())
    keep = select_beams(ranges, angles, 10, min_range=0.05, max_range=20.0, keep_no_return=True)
    kept = np.asarray(keep.beam_angles)[np.asarray(keep.mask)]
    np.testing.assert_array_equal(kept, [0, 3, 4, 5, 6, 7, 8])
    assert np.isinf(np.asarray(keep.ranges)[1]) and np.isinf(np.asarray(keep.ranges)[3])
    few = select_beams(ranges, angles, 8, min_range=0.05, max_range=20.0)
    assert int(few.mask.sum()) == 5
    batch = jax.vmap(lambda r: select_beams(r, angles, 3, 0.05, 20.0))(jnp.stack([ranges, ranges]))
    assert batch.ranges.shape == (2, 3)


@pytest.mark.slow
def test_models_jit_vmap_grad_and_no_retrace(room, beam_model):
    lf = LikelihoodFieldModel.create(max_range=8.0, interpolation="bilinear")
    angles = jnp.linspace(-1.5, 1.5, 11)
    scan = select_beams(jnp.linspace(0.5, 3.0, 11), angles, 11, 0.0, 8.0)
    poses = jnp.array([[2.0, 0.5, 0.3], [1.0, 1.0, -0.5]])
    traces = []

    @jax.jit
    def score(model, poses):
        traces.append(1)
        return model.log_likelihood(scan, poses, room)

    eager = lf.log_likelihood(scan, poses, room)
    np.testing.assert_allclose(score(lf, poses), eager, rtol=1e-5)
    score(lf, poses + 0.01)
    assert len(traces) == 1
    batch = jax.jit(jax.vmap(lambda p: lf.log_likelihood(scan, p, room)))(jnp.stack([poses, poses]))
    assert batch.shape == (2, 2)
    grads = jax.jit(jax.grad(lambda m, p: m.log_likelihood(scan, p, room).sum(), argnums=(0, 1)))(
        lf, poses
    )
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in jax.tree_util.tree_leaves(grads))
    diff_beam = beam_model.replace(raycaster="differentiable")
    g = jax.jit(jax.grad(lambda p: diff_beam.log_likelihood(scan, p, room).sum()))(poses)
    assert bool(jnp.all(jnp.isfinite(g)))
    g = jax.jit(jax.grad(lambda m: m.log_likelihood(scan, poses, room).sum()))(beam_model)
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree_util.tree_leaves(g))


def _scan(distance=None, mask=None, logits=None, max_range=10.0):
    from jaxloc.sensors.likelihood_field import scan_log_density

    distance = jnp.zeros((3, 4)) if distance is None else distance
    mask = jnp.ones(4, bool) if mask is None else mask
    logits = jnp.zeros(2) if logits is None else logits
    return scan_log_density(distance, mask, logits, jnp.zeros(()), max_range)


@pytest.mark.parametrize(
    "build, match",
    [
        (lambda: BeamModel.create(z_hit=0.5, z_short=0.5, z_max=0.5, z_rand=0.0), "sum to 1"),
        (lambda: BeamModel.create(sigma_hit=-0.1), "sigma_hit"),
        (lambda: BeamModel.create(z_hit=1.2, z_short=-0.2, z_max=0.0, z_rand=0.0), "non-negative"),
        (lambda: LikelihoodFieldModel.create(sigma=0.0), "sigma"),
        (lambda: LikelihoodFieldModel.create(z_hit=0.9, z_rand=0.2), "sum to 1"),
        (lambda: LikelihoodFieldModel.create(interpolation="cubic"), "interpolation"),
        (lambda: _scan(jnp.zeros((3, 4)), jnp.ones(5, bool)), r"distance must be \[N, M\]"),
        (lambda: _scan(jnp.zeros(4), jnp.ones(4, bool)), r"distance must be \[N, M\]"),
        (lambda: _scan(logits=jnp.zeros(3)), r"mixture_logits must be \[2\]"),
        (lambda: _scan(max_range=0.0), "max_range must be a positive number"),
        (lambda: _scan(mask=jnp.ones(4)), "mask must be booleans"),
    ],
)
def test_bad_parameters_raise(build, match):
    with pytest.raises(ValueError, match=match):
        build()
