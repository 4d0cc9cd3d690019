"""jaxloc.solvers.quads: the robust-triangle measure against the angles NumPy computes
from coordinates, robust quads as their four sub-triangles, a quad's local coordinates
against the truth in the canonical frame, and registration against a known rigid
motion (with and without a reflection); jit, vmap and bad input."""

import itertools

import jax
import numpy as np
import pytest

from jaxloc.solvers import quads


def _distances(points):
    return np.linalg.norm(points[:, None] - points[None], axis=-1)


def _robustness_numpy(points):
    """b sin^2(theta) from the coordinates: the shortest side and the smallest angle."""
    sides, angles = [], []
    for i in range(3):
        a, b, c = points[i], points[(i + 1) % 3], points[(i + 2) % 3]
        u, v = b - a, c - a
        angles.append(np.arccos(np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v))))
        sides.append(np.linalg.norm(c - b))  # the side opposite the angle at a
    return min(sides) * np.sin(min(angles)) ** 2


def test_triangle_robustness_is_the_shortest_side_times_sin2_of_the_smallest_angle():
    rng = np.random.default_rng(0)
    triangles = rng.uniform(0, 5, (50, 3, 2))
    d = np.stack([_distances(t) for t in triangles])
    got = jax.jit(quads.triangle_robustness)(d[:, 0, 1], d[:, 1, 2], d[:, 2, 0])
    want = [_robustness_numpy(t) for t in triangles]
    np.testing.assert_allclose(got, want, rtol=2e-3, atol=1e-5)
    # Sides that break the triangle inequality, and a zero side: not a triangle.
    np.testing.assert_array_equal(quads.triangle_robustness(1.0, 1.0, 3.0), 0.0)
    np.testing.assert_array_equal(quads.triangle_robustness(0.0, 1.0, 1.0), 0.0)


def test_a_quad_is_robust_when_its_four_sub_triangles_are():
    rng = np.random.default_rng(1)
    points = rng.uniform(0, 10, (40, 4, 2))
    d = np.stack([_distances(p) for p in points])
    d_min = 0.5
    got = np.asarray(jax.vmap(lambda m: quads.robust_quad(m, d_min))(d))
    want = [
        all(_robustness_numpy(p[list(t)]) > d_min for t in itertools.combinations(range(4), 3))
        for p in points
    ]
    np.testing.assert_array_equal(got, want)
    assert 0 < got.sum() < len(got)  # both kinds occur in the sample
    flat = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.05], [1.0, 2.0]])  # a near-collinear triple
    assert not bool(quads.robust_quad(_distances(flat), d_min))
    # Nodes 1, 2, 3 nearly on a line, node 0 well off it: only the last sub-triangle fails.
    last = np.array([[2.0, 3.0], [0.0, 0.0], [2.0, 0.05], [4.0, 0.0]])
    others = [_robustness_numpy(last[list(t)]) > d_min for t in [(0, 1, 2), (0, 1, 3), (0, 2, 3)]]
    assert all(others) and _robustness_numpy(last[[1, 2, 3]]) < d_min
    assert not bool(quads.robust_quad(_distances(last), d_min))


def _canonical(points):
    """The points in the quad frame: node 0 at the origin, node 1 on +x, node 2 above."""
    shifted = points - points[0]
    angle = np.arctan2(shifted[1, 1], shifted[1, 0])
    rotation = np.array([[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]])
    local = shifted @ rotation.T
    if local[2, 1] < 0:
        local[:, 1] *= -1
    return local


@pytest.mark.slow
def test_quad_coordinates_are_the_quad_in_its_own_frame():
    rng = np.random.default_rng(2)
    coordinates = jax.jit(quads.quad_coordinates)
    for _ in range(5):
        points = rng.uniform(0, 4, (4, 2))
        while not bool(quads.robust_quad(_distances(points), 0.3)):
            points = rng.uniform(0, 4, (4, 2))
        np.testing.assert_allclose(coordinates(_distances(points)), _canonical(points), atol=2e-4)


@pytest.mark.parametrize("reflect", [False, True])
def test_registration_recovers_a_known_rigid_motion(reflect):
    rng = np.random.default_rng(3)
    source = rng.uniform(-3, 3, (6, 2))
    angle = 0.7
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    if reflect:
        rotation = rotation @ np.diag([1.0, -1.0])
    translation = np.array([2.0, -1.5])
    target = source @ rotation.T + translation
    found = jax.jit(quads.register_points)(source, target)
    np.testing.assert_allclose(found.rotation, rotation, atol=1e-5)
    np.testing.assert_allclose(found.translation, translation, atol=1e-5)
    assert bool(found.reflected) == reflect and float(found.rms_error) < 1e-5
    proper = quads.register_points(source, target, allow_reflection=False)
    assert np.linalg.det(np.asarray(proper.rotation)) > 0
    assert (float(proper.rms_error) > 0.5) == reflect  # a reflection needs det -1


def test_registration_vmaps_over_networks():
    rng = np.random.default_rng(4)
    source = rng.uniform(-3, 3, (8, 5, 3))
    angles = rng.uniform(-np.pi, np.pi, 8)
    rotations = np.stack(
        [
            [[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]]
            for a in angles
        ]
    )
    target = np.einsum("bij,bkj->bki", rotations, source) + 1.0
    found = jax.vmap(quads.register_points)(source, target)
    np.testing.assert_allclose(found.rotation, rotations, atol=1e-4)
    np.testing.assert_allclose(found.translation, np.ones((8, 3)), atol=1e-4)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: quads.robust_quad(np.zeros((3, 3)), 0.1), "distances"),
        (lambda: quads.quad_coordinates(np.zeros((4, 3))), "distances"),
        (lambda: quads.register_points(np.zeros((4, 2)), np.zeros((5, 2))), "target"),
        (lambda: quads.register_points(np.zeros((2, 2)), np.zeros((2, 2))), "at least 3"),
    ],
)
def test_bad_input_raises_one_line(call, match):
    with pytest.raises(ValueError, match=match) as info:
        call()
    assert "\n" not in str(info.value)
