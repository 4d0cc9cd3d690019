"""Region (topological) localization against a brute-force NumPy reference, under jit and
vmap, the soft-min against the hard one and finite differences, and boundary errors."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc.features import chi_square_distance
from jaxloc.sensors import (
    ReferenceDatabase,
    TopologicalEstimate,
    localize_region,
    localize_regions,
    region_distances,
    soft_region_distances,
    summed_chi_square_distance,
    summed_jeffrey_divergence,
    summed_l1_distance,
    summed_over_bands,
)

NUM_REFERENCES, NUM_REGIONS, BANDS, BINS = 40, 6, 3, 16


@pytest.fixture(scope="module")
def data():
    """Histogram-like features ``[R, 3, 16]`` (each band sums to 1), ids covering every region."""
    rng = np.random.default_rng(0)
    features = rng.gamma(0.7, size=(NUM_REFERENCES, BANDS, BINS))
    features /= features.sum(-1, keepdims=True)
    regions = np.concatenate(
        [np.arange(NUM_REGIONS), rng.integers(0, NUM_REGIONS, NUM_REFERENCES - NUM_REGIONS)]
    )
    rng.shuffle(regions)
    queries = rng.gamma(0.7, size=(9, BANDS, BINS))
    queries /= queries.sum(-1, keepdims=True)
    poses = rng.normal(size=(NUM_REFERENCES, 3))
    return features.astype(np.float32), regions, queries.astype(np.float32), poses


@pytest.fixture(scope="module")
def database(data):
    features, regions, _, poses = data
    return ReferenceDatabase.create(features, regions, poses)


def brute_force(query, features, regions, num_regions, pair=None, margin=0.1):
    """Loops in float64: every region's best distance, the argmin and the candidate set."""
    pair = pair or (lambda m, n: np.abs(m - n).sum())
    best = np.full(num_regions, np.inf)
    for feature, region in zip(features, regions, strict=True):
        best[region] = min(best[region], pair(np.float64(query), np.float64(feature)))
    region = int(np.argmin(best))
    return best, region, best <= (1.0 + margin) * best[region]


def numpy_chi_square(m, n):
    total = m + n
    safe = np.where(total > 0, total, 1.0)
    return np.where(total > 0, (m - n) ** 2 / safe, 0.0).sum()


def test_database_create_stores_readable_values(data, database):
    features, regions, _, poses = data
    assert database.num_regions == NUM_REGIONS
    assert database.num_references == NUM_REFERENCES
    assert database.feature_shape == (BANDS, BINS)
    assert database.regions.dtype == jnp.int32
    np.testing.assert_array_equal(database.regions, regions)
    np.testing.assert_allclose(database.poses, poses, rtol=1e-6)
    np.testing.assert_array_equal(
        database.region_sizes(), np.bincount(regions, minlength=NUM_REGIONS)
    )
    # Integer features become float32; no poses is allowed; num_regions may be explicit.
    plain = ReferenceDatabase.create(np.ones((3, 4), np.int64), [0, 1, 1], num_regions=2)
    assert plain.features.dtype == jnp.float32 and plain.poses is None


def test_database_is_a_pytree_with_static_num_regions(database):
    leaves = jax.tree_util.tree_leaves(database)
    assert len(leaves) == 3  # features, regions, poses
    doubled = jax.jit(lambda db: db.replace(features=2 * db.features))(database)
    assert doubled.num_regions == NUM_REGIONS
    np.testing.assert_allclose(doubled.features, 2 * database.features)


@pytest.mark.parametrize(
    "distance, pair",
    [
        (summed_l1_distance, None),
        (summed_chi_square_distance, numpy_chi_square),
    ],
)
def test_matches_brute_force(data, database, distance, pair):
    features, regions, queries, _ = data
    for query in queries:
        best, region, candidates = brute_force(query, features, regions, NUM_REGIONS, pair)
        np.testing.assert_allclose(
            region_distances(query, database, distance), best, rtol=1e-5, atol=1e-6
        )
        estimate = localize_region(query, database, distance)
        assert isinstance(estimate, TopologicalEstimate)
        assert estimate.region.dtype == jnp.int32 and estimate.region.shape == ()
        assert int(estimate.region) == region
        np.testing.assert_array_equal(estimate.candidates, candidates)
        assert bool(estimate.candidates[region])


def test_jeffrey_divergence_matches_brute_force(data, database):
    features, regions, queries, _ = data

    def numpy_jeffrey(m, n):
        total = m + n
        terms = lambda x: np.where(x > 0, x * np.log(2 * np.where(x > 0, x, 1) / total), 0.0)
        return (terms(m) + terms(n)).sum()

    best, region, _ = brute_force(queries[0], features, regions, NUM_REGIONS, numpy_jeffrey)
    np.testing.assert_allclose(
        region_distances(queries[0], database, summed_jeffrey_divergence), best, rtol=1e-5
    )
    assert int(localize_region(queries[0], database, summed_jeffrey_divergence).region) == region


def test_margin_controls_the_candidate_set(data, database):
    features, regions, queries, _ = data
    for margin in (0.0, 0.05, 0.3, 10.0):
        best, _, candidates = brute_force(queries[1], features, regions, NUM_REGIONS, margin=margin)
        estimate = localize_region(queries[1], database, margin=margin)
        np.testing.assert_array_equal(estimate.candidates, candidates)
    assert int(localize_region(queries[1], database, margin=0.0).candidates.sum()) == 1
    assert bool(localize_region(queries[1], database, margin=10.0).candidates.all())


def test_exact_match_and_ties_go_to_the_lowest_region():
    features = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.5, 0.5]], np.float32)
    database = ReferenceDatabase.create(features, [2, 0, 1, 1])
    estimate = localize_region(jnp.array([1.0, 0.0]), database)
    # References 0 (region 2) and 2 (region 1) are both at distance 0.
    np.testing.assert_allclose(estimate.region_distances, [2.0, 0.0, 0.0])
    assert int(estimate.region) == 1
    np.testing.assert_array_equal(estimate.candidates, [False, True, True])


def test_summed_over_bands_sums_every_band(data):
    _, _, queries, _ = data
    per_band = chi_square_distance(queries[0], queries[1])
    assert per_band.shape == (BANDS,)
    np.testing.assert_allclose(summed_chi_square_distance(queries[0], queries[1]), per_band.sum())
    assert summed_l1_distance.__name__ == "summed_l1_distance"
    assert summed_over_bands(chi_square_distance)(queries[0], queries[0]) == 0.0


def test_jit_and_vmap_agree_with_single_queries(data, database):
    _, _, queries, _ = data
    singles = [localize_region(q, database) for q in queries]
    jitted = jax.jit(localize_region, static_argnames="distance")
    mapped = jax.jit(jax.vmap(lambda q, db: localize_region(q, db), in_axes=(0, None)))(
        jnp.asarray(queries), database
    )
    for index, single in enumerate(singles):
        again = jitted(queries[index], database, distance=summed_l1_distance, margin=0.1)
        for got in (again, jax.tree_util.tree_map(lambda x, i=index: x[i], mapped)):
            assert int(got.region) == int(single.region)
            np.testing.assert_allclose(got.region_distances, single.region_distances, rtol=1e-6)
            np.testing.assert_array_equal(got.candidates, single.candidates)
    # The margin may be traced (e.g. swept with vmap).
    margins = jnp.array([0.0, 0.1, 10.0])
    swept = jax.vmap(lambda m: localize_region(queries[0], database, margin=m))(margins)
    assert swept.candidates.sum(-1)[0] == 1 and bool(swept.candidates[2].all())


@pytest.mark.parametrize("batch_size", [None, 1, 4, 100])
def test_localize_regions_batches(data, database, batch_size):
    _, _, queries, _ = data
    reference = jax.vmap(lambda q: localize_region(q, database, summed_chi_square_distance))(
        jnp.asarray(queries)
    )
    run = jax.jit(
        functools.partial(
            localize_regions, distance=summed_chi_square_distance, batch_size=batch_size
        )
    )
    batch = run(jnp.asarray(queries), database)
    assert batch.region.shape == (len(queries),)
    assert batch.region_distances.shape == batch.candidates.shape == (len(queries), NUM_REGIONS)
    np.testing.assert_array_equal(batch.region, reference.region)
    np.testing.assert_allclose(batch.region_distances, reference.region_distances, rtol=1e-6)
    np.testing.assert_array_equal(batch.candidates, reference.candidates)


@pytest.mark.slow
def test_soft_region_distances_bounds_limit_and_gradients(data, database):
    features, regions, queries, _ = data
    hard = np.asarray(region_distances(queries[2], database))
    sizes = np.bincount(regions, minlength=NUM_REGIONS)
    for temperature in (1.0, 0.1, 0.01):
        soft = np.asarray(soft_region_distances(queries[2], database, temperature))
        assert np.all(soft <= hard + 1e-5)
        assert np.all(soft >= hard - temperature * np.log(sizes) - 1e-5)
    np.testing.assert_allclose(
        soft_region_distances(queries[2], database, 1e-4), hard, rtol=1e-4, atol=1e-4
    )
    # Brute force in float64: -tau log sum exp(-d / tau) per region.
    tau = 0.3
    per_ref = np.abs(np.float64(queries[2])[None] - np.float64(features)).sum((1, 2))
    expected = [
        -tau * np.log(np.exp(-per_ref[regions == g] / tau).sum()) for g in range(NUM_REGIONS)
    ]
    np.testing.assert_allclose(
        soft_region_distances(queries[2], database, tau), expected, rtol=1e-5
    )

    # Gradients w.r.t. the query and the temperature against central differences
    # (chi-square: smooth where every bin is non-empty).
    def loss(query, temperature):
        return jnp.sum(
            soft_region_distances(query, database, temperature, summed_chi_square_distance)
        )

    query = jnp.asarray(queries[3], jnp.float32) + 0.05
    grad_query, grad_tau = jax.grad(loss, argnums=(0, 1))(query, 0.5)
    direction = np.random.default_rng(5).normal(size=query.shape).astype(np.float32)
    step = 1e-3
    numeric = (loss(query + step * direction, 0.5) - loss(query - step * direction, 0.5)) / (
        2 * step
    )
    np.testing.assert_allclose(np.sum(grad_query * direction), numeric, rtol=2e-2)
    numeric_tau = (loss(query, 0.5 + step) - loss(query, 0.5 - step)) / (2 * step)
    np.testing.assert_allclose(grad_tau, numeric_tau, rtol=2e-2)
    assert np.all(np.isfinite(jax.grad(loss)(query, 0.5)))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"features": np.zeros((0, 3))}, "empty: a database needs at least 1"),
        ({"regions": [0, 1, 3, 3]}, "empty region: region\\(s\\) \\[2\\]"),
        ({"regions": [0, 1, 2, 2], "num_regions": 5}, "empty region: region\\(s\\) \\[3, 4\\]"),
        ({"regions": [0, -1, 1, 1]}, "must be >= 0"),
        ({"regions": [0, 1, 2, 4], "num_regions": 4}, "must be < num_regions = 4"),
        ({"regions": [0, 1, 2]}, "regions must have shape \\[R\\] = \\[4\\]"),
        ({"regions": [0.0, 1.5, 2.0, 2.0]}, "integer region ids"),
        ({"regions": [True, False, True, True]}, "integer region ids"),
        ({"num_regions": 0}, "num_regions must be a positive integer"),
        ({"poses": np.zeros((3, 3))}, "poses must have shape \\[R, 3\\] = \\[4, 3\\]"),
        ({"poses": np.full((4, 3), np.nan)}, "poses must be finite"),
        ({"features": np.array([[0.0, 1.0, np.inf]] * 4)}, "must be finite: reference"),
        ({"features": np.array([["a", "b", "c"]] * 4)}, "must be numeric"),
    ],
)
def test_bad_databases_raise(kwargs, match):
    arguments = {"features": np.ones((4, 3)), "regions": [0, 1, 2, 2]} | kwargs
    with pytest.raises(ValueError, match=match) as info:
        ReferenceDatabase.create(**arguments)
    assert "\n" not in str(info.value)


def test_non_finite_feature_names_the_reference():
    features = np.ones((5, 2))
    features[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"reference\(s\) \[3\]"):
        ReferenceDatabase.create(features, [0, 1, 2, 0, 1])


def test_mismatched_feature_sizes_raise(database, data):
    _, _, queries, _ = data
    with pytest.raises(ValueError, match="query must have shape \\[3, 16\\].*got \\[3, 8\\]"):
        localize_region(queries[0][:, :8], database)
    with pytest.raises(ValueError, match="query must have shape"):
        region_distances(queries[0].reshape(-1), database)
    with pytest.raises(ValueError, match="queries must have shape \\[Q, 3, 16\\]"):
        localize_regions(queries[0], database)
    with pytest.raises(ValueError, match="query must have shape"):
        jax.jit(localize_region)(queries[0][:2], database)  # checked at trace time too
    with pytest.raises(ValueError, match="must return a scalar"):
        localize_region(queries[0], database, distance=chi_square_distance)  # per band


def test_bad_arguments_raise(database, data):
    _, _, queries, _ = data
    with pytest.raises(ValueError, match="margin must be a finite scalar >= 0"):
        localize_region(queries[0], database, margin=-0.1)
    with pytest.raises(ValueError, match="margin"):
        localize_regions(queries, database, margin=float("nan"))
    with pytest.raises(ValueError, match="temperature must be a finite scalar > 0"):
        soft_region_distances(queries[0], database, 0.0)
    with pytest.raises(ValueError, match="batch_size"):
        localize_regions(queries, database, batch_size=0)
    with pytest.raises(ValueError, match="database must be a ReferenceDatabase"):
        localize_region(queries[0], {"features": queries})
