"""Lane lattices, random tours and drifting odometry (jaxloc.sim.tours), against
brute-force references: point-by-point free-space checks, a walk that re-checks every
edge, and the drift written out by hand."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc import sim
from jaxloc.motion import OdometryMotionModel

MOTION = OdometryMotionModel.create(alphas=[0.005, 0.002, 0.005, 0.002])


@pytest.fixture(scope="module")
def scene():
    return sim.building_world(
        jax.random.key(3),
        num_regions=2,
        regions_per_row=2,
        region_size=20.0,
        buildings_per_region=2,
    )


@pytest.fixture(scope="module")
def lanes(scene):
    return sim.lane_lattice(scene, spacing=2.0, clearance=1.0)


def _free(scene, point, clearance=1.0):
    return bool(np.asarray(sim.free_space_mask(scene, np.asarray([point]), clearance))[0])


def test_lattice_nodes_and_edges_match_point_by_point_checks(scene, lanes):
    nodes = lanes.nodes
    boxes = np.asarray(scene.region_boxes)
    assert nodes.shape[-1] == 2 and lanes.spacing == 2.0
    np.testing.assert_allclose(nodes[0, 0], boxes[:, :2].min(axis=0) + 2.0)
    np.testing.assert_allclose(np.diff(nodes[:, 0, 0]), 2.0)
    np.testing.assert_allclose(np.diff(nodes[0, :, 1]), 2.0)
    nx, ny = nodes.shape[:2]
    for i in range(nx):
        for j in range(ny):
            assert lanes.node_free[i, j] == _free(scene, nodes[i, j])
            for (di, dj), table in (((1, 0), lanes.right), ((0, 1), lanes.up)):
                if i + di >= nx or j + dj >= ny:
                    continue
                a, b = nodes[i, j], nodes[i + di, j + dj]
                points = [a, b] + [a + f * (b - a) for f in (0.25, 0.5, 0.75)]
                assert table[i, j] == all(_free(scene, p) for p in points), (i, j, di, dj)
    assert lanes.node_free.any() and lanes.right.any() and lanes.up.any()


def test_usable_moves_follow_the_edge_tables(lanes):
    nx, ny = lanes.nodes.shape[:2]
    for i in range(nx):
        for j in range(ny):
            expected = []
            if i < nx - 1 and lanes.right[i, j]:
                expected.append((1, 0))
            if j < ny - 1 and lanes.up[i, j]:
                expected.append((0, 1))
            if i > 0 and lanes.right[i - 1, j]:
                expected.append((-1, 0))
            if j > 0 and lanes.up[i, j - 1]:
                expected.append((0, -1))
            assert sim.usable_moves(lanes, i, j) == expected


def test_random_tour_walks_usable_edges_and_turns_back_only_at_dead_ends(lanes):
    for seed in range(5):
        waypoints = sim.random_tour(np.random.default_rng(seed), lanes, 40.0, 0.6)
        steps = np.diff(waypoints, axis=0)
        assert len(waypoints) - 1 >= 21  # at least length + one spacing
        np.testing.assert_allclose(np.abs(steps).sum(axis=1), 2.0, atol=1e-9)
        index = np.rint((waypoints - lanes.nodes[0, 0]) / 2.0).astype(int)
        for (i, j), (k, m) in zip(index[:-1], index[1:], strict=True):
            assert (k - i, m - j) in sim.usable_moves(lanes, i, j)
        for n in range(1, len(index) - 1):
            back = np.array_equal(index[n - 1], index[n + 1])
            if back:  # a U-turn: only where nothing but the way back is usable
                assert len(sim.usable_moves(lanes, *index[n])) == 1
    again = sim.random_tour(np.random.default_rng(0), lanes, 40.0, 0.6)
    np.testing.assert_array_equal(
        again, sim.random_tour(np.random.default_rng(0), lanes, 40.0, 0.6)
    )


def test_random_tour_without_a_crossing_raises(scene):
    blocked = sim.lane_lattice(scene, spacing=2.0, clearance=50.0)
    with pytest.raises(ValueError, match="no crossing"):
        sim.random_tour(np.random.default_rng(0), blocked, 10.0, 0.5)


@pytest.mark.slow
def test_drifting_odometry_is_the_noise_then_the_drift():
    truth = sim.waypoint_trajectory(jnp.array([[0.0, 0.0], [6.0, 0.0], [6.0, 4.0]]), 40, 1.0, 0.5)
    key = jax.random.key(7)
    noisy = np.asarray(sim.noisy_odometry(key, truth, MOTION), np.float64)
    np.testing.assert_array_equal(sim.drifting_odometry(key, truth, MOTION, 0.0, 0.0), noisy)
    drifted = np.asarray(sim.drifting_odometry(key, truth, MOTION, 0.02, math.radians(0.3)))
    np.testing.assert_allclose(drifted[:, :2], 1.02 * noisy[:, :2], rtol=1e-6)
    expected = noisy[:, 2] + math.radians(0.3) * np.hypot(noisy[:, 0], noisy[:, 1])
    np.testing.assert_allclose(drifted[:, 2], expected, atol=1e-7)


@pytest.mark.slow
def test_lane_drives_stack_independent_seeded_drives(lanes):
    key = jax.random.key(1)
    truth, increments = sim.lane_drives(key, (5, 0), lanes, 3, 30, 1.0, 0.5, 0.6, MOTION, 0.02)
    assert truth.shape == increments.shape == (3, 30, 3)
    one_truth, one_increments = sim.lane_drive(
        np.random.default_rng((5, 0, 2)),
        jax.random.fold_in(key, 2),
        lanes,
        30,
        1.0,
        0.5,
        0.6,
        MOTION,
        0.02,
    )
    np.testing.assert_array_equal(truth[2], one_truth)
    np.testing.assert_array_equal(increments[2], one_increments)
    fewer, _ = sim.lane_drives(key, (5, 0), lanes, 2, 30, 1.0, 0.5, 0.6, MOTION, 0.02)
    np.testing.assert_array_equal(fewer, truth[:2])  # a drive does not depend on the count
    # 0.5 m along the tour per step (a chord across a corner is shorter).
    moved = np.linalg.norm(np.diff(np.asarray(truth[0, :, :2]), axis=0), axis=1)
    assert moved.max() == pytest.approx(0.5, abs=1e-4) and np.all(moved <= 0.5 + 1e-4)
