"""Anchor-free network localization with robust quads (jaxloc.solvers.network) and random
range networks (jaxloc.sim.networks): exact ranges against the truth, the plan against a
brute-force robust-quad search with jaxloc.solvers.quads, refinement against
scipy.optimize.least_squares, alignment against scipy.linalg.orthogonal_procrustes."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.linalg import orthogonal_procrustes
from scipy.optimize import least_squares
from scipy.sparse.csgraph import connected_components

from jaxloc import sim, solvers
from jaxloc.solvers import network, quads

NODES = 24


@pytest.fixture(scope="module")
def localize():
    return jax.jit(network.localize_network, static_argnames=("iterations", "refine_iterations"))


@pytest.fixture(scope="module")
def errors_of():
    return jax.jit(network.aligned_errors)


def _network(seed: int, noise: float, side: float = 8.0, max_range: float = 5.0):
    net = sim.random_network(jax.random.key(seed), NODES, side, max_range, noise)
    return tuple(np.asarray(a, np.float64) for a in net[:2]) + (np.asarray(net.measured),)


@pytest.fixture(scope="module")
def exact_network():
    return _network(0, 0.0)


@pytest.mark.slow
def test_exact_ranges_localize_every_node_to_the_truth(exact_network, localize, errors_of):
    truth, distances, measured = exact_network
    plan = network.plan_network(distances, measured, d_min=0.05)
    fix = localize(plan)
    assert bool(fix.localized.all())
    errors = np.asarray(errors_of(fix.positions, truth, fix.localized))
    np.testing.assert_allclose(errors, 0.0, atol=2e-4)


@pytest.mark.slow
def test_every_cluster_frame_is_registered_with_reflections_among_them(exact_network, localize):
    truth, distances, measured = exact_network
    plan = network.plan_network(distances, measured, d_min=0.05)
    cluster_positions = np.asarray(localize(plan).cluster_positions, np.float64)
    # Each cluster's local frame is the truth moved rigidly, some of them mirrored.
    mirrored = []
    for i in range(NODES):
        slots = np.flatnonzero(plan.localized[i])
        local = cluster_positions[i, slots]
        rotation, _ = orthogonal_procrustes(
            local - local.mean(0),
            truth[plan.members[i, slots]] - truth[plan.members[i, slots]].mean(0),
        )
        moved = (local - local.mean(0)) @ rotation + truth[plan.members[i, slots]].mean(0)
        np.testing.assert_allclose(moved, truth[plan.members[i, slots]], atol=2e-4)
        mirrored.append(np.linalg.det(rotation) < 0)
    assert any(mirrored) and not all(mirrored)


def _brute_force_robust_quads(clusters, distances, measured, d_min):
    """The robust quads among each cluster's members, by one call of
    :func:`jaxloc.solvers.quads.robust_quad` on every 4-combination whose six ranges
    are measured."""
    candidates = [
        [
            quad
            for quad in itertools.combinations(members.tolist(), 4)
            if all(measured[a, b] for a, b in itertools.combinations(quad, 2))
        ]
        for members in clusters
    ]
    flat = [quad for found in candidates for quad in found]
    blocks = np.stack([distances[np.ix_(quad, quad)] for quad in flat])
    robust = iter(np.asarray(quads.robust_quad(jnp.asarray(blocks, jnp.float32), d_min)))
    return [{frozenset(q) for q in found if next(robust)} for found in candidates]


def test_the_search_steps_through_robust_quads_linked_by_three_nodes():
    truth, distances, measured = _network(3, 0.05, side=7.0)
    d_min = 0.15
    plan = network.plan_network(distances, measured, d_min)
    checked = 0
    clusters = [plan.members[i][plan.members[i] >= 0] for i in range(0, NODES, 6)]
    brute = _brute_force_robust_quads(clusters, distances, measured, d_min)
    for i, robust in zip(range(0, NODES, 6), brute, strict=True):
        seed = frozenset(plan.members[i, plan.seed[i]].tolist())
        if not plan.localized[i].any():
            assert not robust
            continue
        assert seed in robust
        known = set(seed)
        for new, a, b, c in plan.steps[i][plan.step_valid[i]]:
            triple = {plan.members[i, s] for s in (a, b, c)}
            assert frozenset(triple | {plan.members[i, new]}) in robust
            assert plan.members[i, new] not in known
            # Fixed from three nodes of a robust quad localized before it.
            assert any(triple <= quad <= known for quad in robust)
            known.add(plan.members[i, new])
        # The search reaches exactly the seed's component of robust quads linked by
        # three shared nodes (scipy's connected components of the overlap graph).
        listed = sorted(robust, key=sorted)
        incidence = np.zeros((len(listed), NODES), int)
        for q, quad in enumerate(listed):
            incidence[q, list(quad)] = 1
        _, label = connected_components(incidence @ incidence.T == 3, directed=False)
        component = [
            q for q, lab in zip(listed, label, strict=True) if lab == label[listed.index(seed)]
        ]
        assert known == set().union(*component)
        assert known == set(plan.members[i, plan.localized[i]].tolist())
        checked += int(plan.step_valid[i].sum() >= 5)
    assert checked >= 3


def test_plain_trilateration_accepts_quads_the_robustness_test_rejects():
    truth, distances, measured = _network(5, 0.05)
    robust = network.plan_network(distances, measured, d_min=0.5)
    plain = network.plan_network(distances, measured, d_min=0.0)
    assert plain.node_localized.sum() > robust.node_localized.sum()
    members = [plain.members[0][plain.members[0] >= 0]]
    (robust,) = _brute_force_robust_quads(members, distances, measured, 0.5)
    (every,) = _brute_force_robust_quads(members, distances, measured, 0.0)
    assert robust < every


@pytest.mark.slow
def test_stacked_plans_under_vmap_equal_each_network_alone(exact_network, localize):
    truth, distances, measured = exact_network
    alone = network.plan_network(distances, measured, d_min=0.05)
    _, noisy_d, noisy_m = _network(10, 0.03, side=6.0)  # denser: larger clusters, more steps
    other = network.plan_network(noisy_d, noisy_m, d_min=0.09)
    assert other.members.shape[1] > alone.members.shape[1]
    stacked = network.stack_plans([alone, other])
    both = jax.jit(jax.vmap(network.localize_network))(stacked)
    fix = localize(alone)  # the exact network's plan unpadded, alone
    np.testing.assert_array_equal(both.localized[0], fix.localized)
    np.testing.assert_allclose(both.positions[0], fix.positions, atol=1e-4)
    assert bool(both.localized[1].any())


def test_refinement_reaches_the_least_squares_solution_of_scipy():
    rng = np.random.default_rng(0)
    truth = rng.uniform(0.0, 6.0, (8, 2))
    distances = np.linalg.norm(truth[:, None] - truth[None], axis=-1)
    distances = distances + np.triu(rng.normal(0.0, 0.05, distances.shape), 1)
    distances = np.triu(distances, 1) + np.triu(distances, 1).T
    measured = ~np.eye(8, dtype=bool)
    measured[0, 7] = measured[7, 0] = False
    start = truth + rng.normal(0.0, 0.2, truth.shape)
    movable = np.ones(8, bool)
    refined = jax.jit(network.refine_positions, static_argnames="iterations")(
        jnp.asarray(start, jnp.float32), jnp.asarray(distances, jnp.float32), measured, movable, 30
    )
    pairs = [(a, b) for a, b in itertools.combinations(range(8), 2) if measured[a, b]]

    def residuals(flat):
        p = flat.reshape(8, 2)
        return [np.linalg.norm(p[a] - p[b]) - distances[a, b] for a, b in pairs]

    reference = least_squares(residuals, start.ravel(), xtol=1e-12, ftol=1e-12).x.reshape(8, 2)
    assert np.sum(np.square(residuals(np.asarray(refined, np.float64).ravel()))) == pytest.approx(
        np.sum(np.square(residuals(reference.ravel()))), rel=1e-3
    )
    errors = network.aligned_errors(refined, reference, np.ones(8, bool))
    np.testing.assert_allclose(errors, 0.0, atol=1e-3)


def test_refinement_leaves_fixed_nodes_in_place():
    start = jnp.asarray([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.2, 1.1]])
    distances = jnp.ones((4, 4)) - jnp.eye(4)
    movable = jnp.asarray([True, True, False, False])
    refined = network.refine_positions(start, distances, ~jnp.eye(4, dtype=bool), movable, 5)
    np.testing.assert_array_equal(refined[2:], start[2:])
    # The movable pair moves to range 1 of each other.
    assert float(jnp.linalg.norm(refined[0] - refined[1])) == pytest.approx(1.0, abs=1e-3)


def test_aligned_errors_match_orthogonal_procrustes(errors_of):
    rng = np.random.default_rng(1)
    truth = rng.uniform(0.0, 10.0, (12, 2))
    mirror = np.array([[0.6, 0.8], [0.8, -0.6]])  # a reflection
    estimate = truth @ mirror.T + np.array([3.0, -1.0]) + rng.normal(0.0, 0.1, truth.shape)
    mask = np.ones(12, bool)
    mask[[2, 7]] = False
    estimate[2] += 50.0  # not in the mask: must not move the alignment
    found = np.asarray(errors_of(estimate, truth, mask))
    src, dst = estimate[mask], truth[mask]
    rotation, _ = orthogonal_procrustes(src - src.mean(0), dst - dst.mean(0))
    expected = np.linalg.norm((src - src.mean(0)) @ rotation + dst.mean(0) - dst, axis=-1)
    np.testing.assert_allclose(found[mask], expected, atol=1e-4)
    np.testing.assert_array_equal(found[~mask], 0.0)


@pytest.mark.slow
def test_a_network_without_robust_quads_localizes_nothing_and_stays_finite(localize):
    truth, distances, measured = _network(2, 0.05, side=30.0, max_range=4.0)
    plan = network.plan_network(distances, measured, d_min=5.0)
    fix = localize(plan)
    assert not bool(fix.localized.any())
    assert bool(jnp.all(jnp.isfinite(fix.positions)))
    assert bool(jnp.all(jnp.isfinite(fix.cluster_positions)))


def test_random_network_ranges_are_noisy_truth_within_range():
    net = sim.random_network(jax.random.key(4), 40, side=10.0, max_range=3.0, noise_std=0.02)
    truth = np.linalg.norm(net.positions[:, None] - net.positions[None], axis=-1)
    expected = (truth <= 3.0) & ~np.eye(40, dtype=bool)
    np.testing.assert_array_equal(net.measured, expected)
    np.testing.assert_array_equal(net.distances, net.distances.T)
    noise = np.asarray(net.distances - truth)[expected]
    assert abs(noise.std() - 0.02) < 0.004 and abs(noise.mean()) < 0.004
    np.testing.assert_array_equal(np.asarray(net.distances)[~expected], 0.0)
    # Two nodes closer than the noise measure no negative range.
    close = sim.random_network(jax.random.key(4), 40, side=0.1, max_range=3.0, noise_std=0.5)
    assert float(close.distances.min()) == 0.0 and bool(close.measured[0, 1])


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: network.plan_network(np.zeros((5, 4)), np.zeros((5, 4), bool), 0.1), "square"),
        (lambda: network.plan_network(np.zeros((5, 5)), np.zeros((4, 4), bool), 0.1), "measured"),
        (lambda: network.plan_network(np.zeros((5, 5)), np.zeros((5, 5), bool), -1.0), "d_min"),
        (
            lambda: network.plan_network(np.full((5, 5), np.nan), ~np.eye(5, dtype=bool), 0.1),
            r"distances\[0, 1\] is measured but not a finite range",
        ),
        (
            lambda: network.plan_network(
                np.triu(np.ones((5, 5)), 1) + 2 * np.tril(np.ones((5, 5)), -1),
                ~np.eye(5, dtype=bool),
                0.1,
            ),
            "symmetric",
        ),
        (lambda: network.stack_plans([]), "at least one plan"),
        (lambda: sim.random_network(jax.random.key(0), 3, 1.0, 1.0, 0.0), "num_nodes"),
        (lambda: sim.random_network(jax.random.key(0), 9, 1.0, 0.0, 0.0), "max_range"),
        (lambda: sim.random_network(jax.random.key(0), 9, 1.0, 1.0, -0.1), "noise_std"),
    ],
)
def test_bad_input_names_what_is_wrong(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_public_names():
    assert solvers.plan_network is network.plan_network
    assert sim.random_network is sim.networks.random_network
