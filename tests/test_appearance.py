"""Visual MCL sensor model: world-frame re-segmentation against histograms of rotated
panoramas, nearest references against brute force, special cases of the general model,
finite-difference gradients, jit / vmap, rotation estimates and input checks."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import sim
from jaxloc.features import gradient_orientation_histogram
from jaxloc.filters import particle_filter
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import (
    AppearanceModel,
    VisualMap,
    column_histograms,
    estimate_rotation,
    rotation_scores,
    soft_estimate_rotation,
    world_segment_histograms,
)
from jaxloc.vision import rotate_panorama

H, W, BINS, S = 16, 96, 16, 6
TWO_PI = 2.0 * math.pi


@pytest.fixture(scope="module")
def scene():
    return sim.building_world(jax.random.key(0), num_regions=2, regions_per_row=2)


@pytest.fixture(scope="module")
def references(scene):
    """A 4 m map of the campus: poses [R, 3] (random headings) and panoramas."""
    xy = sim.free_grid_positions(scene, spacing=4.0, clearance=1.0)
    headings = jax.random.uniform(jax.random.key(1), (xy.shape[0],), minval=-3.0, maxval=3.0)
    poses = jnp.concatenate([xy, headings[:, None]], axis=1)
    panoramas = sim.render_panoramas(scene.world, poses, H, W, batch_size=64)
    return poses, panoramas


@pytest.fixture(scope="module")
def visual_map(references):
    return VisualMap.create(*references, bins=BINS, segments=S)


@pytest.fixture(scope="module")
def panorama(references):
    return references[1][3]


def shift_heading(columns: float) -> float:
    """The heading that shifts the world segments by ``columns`` columns."""
    return TWO_PI * columns / W


# --------------------------------------------------------------------------- features


@pytest.mark.slow
@pytest.mark.parametrize("segments", [6, 8, 12])
@pytest.mark.parametrize("shift", [0, 1, 7, 48, 95, -5, 200])
def test_resegmentation_equals_histogram_of_rotated_panorama(panorama, segments, shift):
    heading = shift_heading(shift)
    got = world_segment_histograms(column_histograms(panorama, BINS), heading, segments)
    turned = gradient_orientation_histogram(rotate_panorama(panorama, -heading), BINS, segments)
    rolled = gradient_orientation_histogram(jnp.roll(panorama, shift, axis=1), BINS, segments)
    scale = float(jnp.max(rolled))
    np.testing.assert_allclose(got, rolled, rtol=1e-5, atol=2e-6 * scale)
    np.testing.assert_allclose(got, turned, rtol=1e-5, atol=2e-6 * scale)


@pytest.mark.slow
def test_resegmentation_is_exact_in_float64(panorama):
    with jax.enable_x64(True):
        image = jnp.asarray(panorama, jnp.float64)
        columns = column_histograms(image, BINS)
        for shift in (0, 3, 50):
            got = world_segment_histograms(columns, shift_heading(shift), S)
            want = gradient_orientation_histogram(jnp.roll(image, shift, axis=1), BINS, S)
            np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-11)


@pytest.mark.slow
def test_fractional_shift_interpolates_linearly(panorama):
    columns = column_histograms(panorama, BINS)
    for shift, fraction in ((4, 0.25), (31, 0.5), (90, 0.9)):
        low = world_segment_histograms(columns, shift_heading(shift), S)
        high = world_segment_histograms(columns, shift_heading(shift + 1), S)
        middle = world_segment_histograms(columns, shift_heading(shift + fraction), S)
        np.testing.assert_allclose(
            middle, (1 - fraction) * low + fraction * high, rtol=1e-4, atol=1e-3
        )


@pytest.mark.slow
def test_segments_conserve_the_total_and_batch_over_headings(panorama):
    columns = column_histograms(panorama, BINS)
    headings = jax.random.uniform(jax.random.key(2), (7,), minval=-10.0, maxval=10.0)
    batched = world_segment_histograms(columns, headings, S)
    assert batched.shape == (7, S, BINS)
    np.testing.assert_allclose(
        batched.sum(axis=1), jnp.broadcast_to(columns.sum(0), (7, BINS)), rtol=1e-4
    )
    for i in range(7):
        np.testing.assert_allclose(
            batched[i], world_segment_histograms(columns, headings[i], S), rtol=1e-6, atol=1e-5
        )


@pytest.mark.slow
def test_map_features_are_in_the_world_frame(scene, references, visual_map):
    poses, panoramas = references
    for r in (0, 5):
        want = world_segment_histograms(column_histograms(panoramas[r], BINS), poses[r, 2], S)
        np.testing.assert_allclose(visual_map.features[r], want, rtol=1e-6, atol=1e-4)
    # The renderer at two headings of one place: the same world-frame features.
    place = poses[2]
    turned = place.at[2].add(shift_heading(17))
    views = sim.render_panoramas(scene.world, jnp.stack([place, turned]), H, W)
    features = [
        world_segment_histograms(column_histograms(view, BINS), pose[2], S)
        for view, pose in zip(views, (place, turned), strict=True)
    ]
    np.testing.assert_allclose(features[0], features[1], rtol=1e-3, atol=1e-2)
    # Column histograms in give the same map as panoramas in.
    from_columns = VisualMap.create(poses, visual_map.column_histograms, bins=BINS, segments=S)
    np.testing.assert_array_equal(from_columns.features, visual_map.features)


# --------------------------------------------------------------------------- the model


@pytest.mark.slow
def test_nearest_references_match_brute_force(visual_map):
    references = np.asarray(visual_map.poses[:, :2], np.float64)
    low, high = references.min(0) - 5.0, references.max(0) + 5.0  # the look-up grid
    positions = np.random.default_rng(3).uniform(low, high, size=(400, 2))
    distances = np.array([[np.hypot(*(p - q)) for q in references] for p in positions])
    order = np.argsort(distances, axis=1)
    np.testing.assert_array_equal(visual_map.nearest(positions), order[:, 0])
    index, squared = visual_map.neighbours(positions, 5)
    np.testing.assert_array_equal(index, order[:, :5])
    np.testing.assert_allclose(
        np.sqrt(squared), np.take_along_axis(distances, order[:, :5], 1), rtol=1e-5
    )
    assert visual_map.lookup.shape[2] < visual_map.num_references  # fewer than brute force
    # Outside the grid the nearest border cell answers: still a valid reference.
    far = visual_map.nearest(np.array([[-100.0, -100.0], [500.0, 3.0]]))
    assert np.all((np.asarray(far) >= 0) & (np.asarray(far) < visual_map.num_references))
    with pytest.raises(ValueError, match="max_neighbours"):
        visual_map.neighbours(positions, 6)


@jax.jit
def _rolled_features(panorama, shift):
    return gradient_orientation_histogram(jnp.roll(panorama, shift, axis=1), BINS, S)


def _numpy_distance(query_panorama, pose_shift, reference_features, k, weights=None):
    """Brute force: rolled panorama -> paper features -> normalised chi-square, sorted."""
    query = np.asarray(_rolled_features(query_panorama, pose_shift), np.float64)
    reference = np.asarray(reference_features, np.float64)
    query = query / query.sum(-1, keepdims=True)
    reference = reference / reference.sum(-1, keepdims=True)
    total = query + reference
    terms = np.where(total > 0, (query - reference) ** 2 / np.where(total > 0, total, 1), 0)
    ranked = np.sort(terms.sum(-1))[:k]
    weights = np.ones(k) if weights is None else np.asarray(weights)
    return float(np.sum(ranked * weights))


@pytest.mark.slow
@pytest.mark.parametrize("k", [3, 6])
def test_log_likelihood_matches_brute_force(references, visual_map, panorama, k):
    rng = np.random.default_rng(4)
    shifts = rng.integers(0, W, size=20)
    positions = rng.uniform(0.0, 60.0, size=(20, 2))
    poses = np.concatenate([positions, TWO_PI * shifts[:, None] / W], axis=1)
    model = AppearanceModel.create(temperature=0.2, k=k, segments=S)
    got = np.asarray(model.log_likelihood(column_histograms(panorama, BINS), poses, visual_map))
    references_xy = np.asarray(visual_map.poses[:, :2])
    for i in range(20):
        nearest = int(np.argmin(np.linalg.norm(references_xy - positions[i], axis=1)))
        want = _numpy_distance(panorama, int(shifts[i]), visual_map.features[nearest], k)
        np.testing.assert_allclose(got[i], -want / 0.2, rtol=2e-4, atol=1e-5)


@pytest.mark.slow
def test_segment_weights_weight_the_ranks(visual_map, panorama):
    pose = np.array([[10.0, 20.0, shift_heading(11)]])
    observation = column_histograms(panorama, BINS)
    model = AppearanceModel.create(temperature=1.0, k=3, segments=S, segment_weights=[1, 2, 3])
    np.testing.assert_allclose(model.segment_weights, [0.5, 1.0, 1.5], rtol=1e-6)
    nearest = int(visual_map.nearest(pose[:, :2])[0])
    want = _numpy_distance(panorama, 11, visual_map.features[nearest], 3, [0.5, 1.0, 1.5])
    np.testing.assert_allclose(model.distance(observation, pose, visual_map), [want], rtol=2e-4)


@pytest.mark.slow
def test_interpolation_special_cases_equal_the_nearest_model(visual_map, panorama):
    observation = column_histograms(panorama, BINS)
    rng = np.random.default_rng(5)
    poses = np.concatenate(
        [rng.uniform(0.0, 60.0, (50, 2)), rng.uniform(-3.0, 3.0, (50, 1))], axis=1
    )
    nearest = AppearanceModel.create(temperature=0.1)
    one = AppearanceModel.create(temperature=0.1, interpolate=True, num_neighbours=1)
    narrow = AppearanceModel.create(temperature=0.1, interpolate=True, bandwidth=0.05)
    want = nearest.log_likelihood(observation, poses, visual_map)
    # K = 1: the weight of the nearest is g_1 - g_2 > 0, normalised to 1.
    np.testing.assert_allclose(one.log_likelihood(observation, poses, visual_map), want, rtol=1e-5)
    # A narrow kernel puts all the weight on the nearest (away from ties).
    squared = np.sort(np.asarray(visual_map.squared_distances(poses[:, :2])), axis=1)
    clear = np.sqrt(squared[:, 1]) - np.sqrt(squared[:, 0]) > 0.3
    got = narrow.log_likelihood(observation, poses, visual_map)
    np.testing.assert_allclose(np.asarray(got)[clear], np.asarray(want)[clear], rtol=1e-4)


@pytest.mark.slow
def test_interpolated_likelihood_is_continuous_in_position(visual_map, panorama):
    observation = column_histograms(panorama, BINS)
    path = np.stack([np.linspace(2.0, 58.0, 2000), np.full(2000, 13.0), np.full(2000, 0.4)], axis=1)
    smooth = AppearanceModel.create(temperature=1.0, interpolate=True, bandwidth=2.0)
    hard = AppearanceModel.create(temperature=1.0)
    jumps_smooth = np.abs(np.diff(np.asarray(smooth.distance(observation, path, visual_map))))
    jumps_hard = np.abs(np.diff(np.asarray(hard.distance(observation, path, visual_map))))
    assert jumps_hard.max() > 20 * jumps_smooth.max()
    assert jumps_smooth.max() < 0.02


@pytest.mark.slow
def test_true_pose_is_the_most_likely(scene, visual_map):
    """A query rendered at a reference place, turned by whole columns, is most likely at
    the true heading among 12 and at its own place among all references."""
    model = AppearanceModel.create(temperature=0.1)
    for r in (1, 4, 9):
        place = visual_map.poses[r].at[2].add(shift_heading(17))
        query = column_histograms(sim.render_panorama(scene.world, place, H, W), BINS)
        offsets = np.arange(12) * TWO_PI / 12
        x, y, theta = (float(v) for v in place)
        headings = np.column_stack([np.full(12, x), np.full(12, y), theta + offsets])
        assert int(np.argmax(model.log_likelihood(query, headings, visual_map))) == 0
        everywhere = jnp.concatenate(
            [visual_map.poses[:, :2], jnp.full((visual_map.num_references, 1), place[2])], 1
        )
        assert int(np.argmax(model.log_likelihood(query, everywhere, visual_map))) == r


@pytest.mark.slow
def test_gradients_match_finite_differences(references, panorama):
    poses, panoramas = references
    with jax.enable_x64(True):
        histograms = jax.jit(jax.vmap(lambda p: column_histograms(p, BINS)))
        world = VisualMap.create(
            jnp.asarray(poses, jnp.float64),
            histograms(jnp.asarray(panoramas, jnp.float64)),
            BINS,
            S,
        )
        observation = jax.jit(column_histograms, static_argnums=1)(
            jnp.asarray(panorama, jnp.float64), BINS
        )
        # Headings with fractional column shifts (the features are piecewise linear).
        particles = jnp.array([[9.3, 14.2, 0.7123], [30.6, 7.9, -2.2871], [44.1, 21.7, 1.9]])
        for interpolate in (False, True):
            model = AppearanceModel.create(
                temperature=0.3, k=3, segments=S, interpolate=interpolate, bandwidth=1.5,
                segment_weights=[1.0, 0.7, 0.4],
            )  # fmt: skip

            @jax.jit
            def total(m, p):
                return jnp.sum(m.log_likelihood(observation, p, world) * jnp.array([1.0, -2, 3]))

            grad_model, grad_pose = jax.jit(jax.grad(total, argnums=(0, 1)))(model, particles)
            eps = 1e-6
            for name in ("log_temperature", "segment_logits"):
                value = getattr(model, name)
                flat = value.reshape(-1)
                for i in range(flat.shape[0]):
                    bump = jnp.zeros_like(flat).at[i].set(eps).reshape(value.shape)
                    up = total(model.replace(**{name: value + bump}), particles)
                    down = total(model.replace(**{name: value - bump}), particles)
                    numeric = (up - down) / (2 * eps)
                    analytic = getattr(grad_model, name).reshape(-1)[i]
                    np.testing.assert_allclose(analytic, numeric, rtol=1e-6, atol=1e-8)
            columns = (2,) if not interpolate else (0, 1, 2)
            for n in range(particles.shape[0]):
                for c in columns:
                    bump = jnp.zeros_like(particles).at[n, c].set(eps)
                    numeric = (total(model, particles + bump) - total(model, particles - bump)) / (
                        2 * eps
                    )
                    np.testing.assert_allclose(grad_pose[n, c], numeric, rtol=1e-5, atol=1e-7)
            assert bool(jnp.all(grad_pose[:, 2] != 0))
            if not interpolate:  # the nearest node does not move with the particle
                np.testing.assert_array_equal(grad_pose[:, :2], 0.0)
            else:
                assert bool(jnp.all(grad_pose[:, :2] != 0))


@pytest.mark.slow
def test_jit_vmap_and_filter_step(references, visual_map):
    poses, panoramas = references
    observations = jax.jit(jax.vmap(lambda p: column_histograms(p, BINS)))(panoramas[:4])
    particles = jnp.concatenate(
        [jax.random.uniform(jax.random.key(6), (64, 2), minval=0, maxval=60.0),
         jax.random.uniform(jax.random.key(7), (64, 1), minval=-3, maxval=3)], axis=1
    )  # fmt: skip
    for model in (AppearanceModel.create(0.1), AppearanceModel.create(0.1, interpolate=True)):
        eager = np.stack([model.log_likelihood(o, particles, visual_map) for o in observations[:2]])
        jitted = jax.jit(model.log_likelihood)(observations[0], particles, visual_map)
        np.testing.assert_allclose(jitted, eager[0], rtol=1e-5, atol=1e-5)
        batched = jax.jit(jax.vmap(model.log_likelihood, in_axes=(0, None, None)))(
            observations, particles, visual_map
        )
        assert batched.shape == (4, 64)
        np.testing.assert_allclose(batched[:2], eager, rtol=1e-5, atol=1e-5)
        assert np.all(np.isfinite(eager))
    pf = particle_filter(OdometryMotionModel.create(), AppearanceModel.create(0.1), "systematic")
    start = jnp.tile(poses[0][None], (64, 1))
    state, info = jax.jit(pf.step)(
        jax.random.key(8), pf.init(None, start), jnp.array([0.3, 0.0, 0.05]),
        observations[0], visual_map,
    )  # fmt: skip
    assert bool(jnp.isfinite(info.log_evidence_increment)) and not bool(info.degenerate)
    assert state.particles.shape == (64, 3)


# --------------------------------------------------------------------------- rotation


@pytest.mark.slow
@pytest.mark.parametrize("method", ["chi_square", "correlation"])
def test_estimate_rotation_recovers_a_known_rotation(scene, references, panorama, method):
    reference = column_histograms(panorama, BINS)

    @jax.jit
    def both(angle):
        query = column_histograms(rotate_panorama(panorama, angle), BINS)
        hard = estimate_rotation(query, reference, method)
        return hard, soft_estimate_rotation(query, reference, 1e-3, method)

    for shift in (0, 5, 30, 48, 80):
        angle = shift_heading(shift)
        hard, soft = (float(v) for v in both(angle))
        assert abs(math.remainder(hard - angle, TWO_PI)) < 1e-5
        assert abs(math.remainder(soft - angle, TWO_PI)) < 1e-3
    # Rendered at a new heading, under another light and with noise: within a column.
    place = references[0][3]
    turn = 1.0
    view = sim.render_panorama(scene.world, place.at[2].add(turn), H, W)
    view = sim.add_noise(
        jax.random.key(9), sim.random_lighting(jax.random.key(10), view, 0.5), 0.01
    )
    estimate = jax.jit(
        lambda v: estimate_rotation(column_histograms(v, BINS), reference, method, 3)
    )
    got = float(estimate(view))
    assert abs(math.remainder(got - turn, TWO_PI)) <= TWO_PI / W


@pytest.mark.slow
def test_soft_rotation_is_differentiable(panorama):
    reference = column_histograms(panorama, BINS)
    query = column_histograms(rotate_panorama(panorama, shift_heading(10)), BINS)
    grad = jax.jit(jax.grad(lambda t, q: soft_estimate_rotation(q, reference, t), argnums=(0, 1)))(
        0.05, query
    )
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in grad)
    assert float(jnp.max(jnp.abs(grad[1]))) > 0
    scores = rotation_scores(query, reference)
    assert scores.shape == (W,) and int(jnp.argmin(scores)) == 10


# --------------------------------------------------------------------------- checks


def test_bad_inputs_raise_naming_the_problem(references, visual_map, panorama):
    poses, panoramas = references
    columns = visual_map.column_histograms
    cases = [
        (lambda: VisualMap.create(poses[:, :2], panoramas), "shape \\[R, 3\\]"),
        (lambda: VisualMap.create(poses[:3], panoramas), "3 poses"),
        (lambda: VisualMap.create(poses, columns[..., :8]), "bins=16"),
        (lambda: VisualMap.create(poses, panoramas[..., 0]), "bins=16"),
        (lambda: VisualMap.create(poses.at[0, 0].set(jnp.nan), panoramas), "finite"),
        (lambda: VisualMap.create(poses, -columns), "non-negative"),
        (lambda: VisualMap.create(poses, columns[:, :, 0]), "panoramas \\[R, H, W, 3\\]"),
        (lambda: VisualMap.create(poses, columns[:, :4], segments=6), "exceeds"),
        (lambda: AppearanceModel.create(temperature=0.0), "temperature"),
        (lambda: AppearanceModel.create(k=7, segments=6), "k=7"),
        (lambda: AppearanceModel.create(k=0), "k must"),
        (lambda: AppearanceModel.create(bandwidth=-1.0), "bandwidth"),
        (lambda: AppearanceModel.create(segment_weights=[1.0, 2.0]), "segment_weights"),
        (lambda: AppearanceModel.create(segment_weights=[1.0, 0.0, 2.0]), "positive"),
        (lambda: estimate_rotation(columns[0], columns[0, :50]), "same shape"),
        (lambda: estimate_rotation(columns[0], columns[1], "l1"), "method"),
        (lambda: estimate_rotation(columns[0], columns[1], window=0), "window"),
        (lambda: soft_estimate_rotation(columns[0], columns[1], -1.0), "temperature"),
        (lambda: world_segment_histograms(columns[0], 0.0, segments=200), "exceeds"),
    ]
    model = AppearanceModel.create()
    particles = poses[:5]
    observation = columns[0]
    cases += [
        (lambda: model.log_likelihood(panorama, particles, visual_map), "column histograms"),
        (lambda: model.log_likelihood(observation, particles[:, :2], visual_map), "\\[N, 3\\]"),
        (lambda: model.log_likelihood(observation, particles, {"poses": poses}), "VisualMap"),
        (
            lambda: AppearanceModel.create(k=3, segments=8).log_likelihood(
                observation, particles, visual_map
            ),
            "segments=8",
        ),
    ]
    for call, match in cases:
        with pytest.raises(ValueError, match=match) as info:
            call()
        assert "\n" not in str(info.value)
