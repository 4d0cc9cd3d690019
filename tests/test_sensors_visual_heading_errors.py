"""jaxloc.sensors.nearest_reference_heading_errors against a NumPy brute force: the
nearest reference by distance to every reference, every circular column shift scored by
the chi-square distance, the best shift's heading compared with the truth."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from jaxloc.sensors import VisualMap, nearest_reference_heading_errors

W, BINS, WINDOW = 24, 8, 3


def brute_force_errors(reference_poses, reference_columns, queries, truth, window):
    """Degrees ``[F]``, float64, one query at a time."""

    def normalised(columns):
        summed = sum(np.roll(columns, -k, axis=0) for k in range(window))  # circular window
        return summed / summed.sum()

    errors = []
    for query, pose in zip(queries, truth, strict=True):
        nearest = np.argmin(np.sum((reference_poses[:, :2] - pose[:2]) ** 2, axis=1))
        q, r = normalised(query), normalised(reference_columns[nearest])
        scores = [np.sum((np.roll(q, s, 0) - r) ** 2 / (np.roll(q, s, 0) + r)) for s in range(W)]
        heading = reference_poses[nearest, 2] + 2 * math.pi * np.argmin(scores) / W
        difference = np.remainder(heading - pose[2] + math.pi, 2 * math.pi) - math.pi
        errors.append(math.degrees(abs(difference)))
    return np.asarray(errors)


@pytest.mark.slow
def test_heading_errors_equal_a_brute_force_search():
    rng = np.random.default_rng(0)
    xy = np.stack(np.meshgrid(np.arange(4) * 2.0, np.arange(3) * 2.0), -1).reshape(-1, 2)
    reference_poses = np.column_stack([xy, rng.uniform(-math.pi, math.pi, len(xy))])
    columns = rng.uniform(0.1, 1.0, (len(xy), W, BINS))
    visual_map = VisualMap.create(
        jnp.asarray(reference_poses, jnp.float32), jnp.asarray(columns, jnp.float32), BINS, 6
    )
    # 2 runs of 10 frames: noisy turned copies of some reference (often not the nearest
    # one, so that the errors spread over [0, 180]) at random poses over the map.
    frames = 20
    sources, shifts = rng.integers(0, len(xy), frames), rng.integers(0, W, frames)
    queries = np.stack(
        [np.roll(columns[i], s, axis=0) for i, s in zip(sources, shifts, strict=True)]
    )
    queries = queries * rng.uniform(0.9, 1.1, queries.shape)
    truth = np.column_stack(
        [rng.uniform(-0.9, 6.9, frames), rng.uniform(-0.9, 4.9, frames), rng.uniform(-3, 3, frames)]
    )
    queries, truth = queries.astype(np.float32), truth.astype(np.float32)

    errors = nearest_reference_heading_errors(
        visual_map,
        jnp.asarray(queries.reshape(2, 10, W, BINS)),
        jnp.asarray(truth.reshape(2, 10, 3)),
    )
    assert errors.shape == (2, 10)
    expected = brute_force_errors(reference_poses, columns, queries, truth, WINDOW)
    np.testing.assert_allclose(np.asarray(errors).reshape(-1), expected, atol=1e-3)
    assert expected.max() > 30 and expected.min() < 10  # errors of both kinds are covered
    flat = nearest_reference_heading_errors(visual_map, jnp.asarray(queries), jnp.asarray(truth))
    np.testing.assert_array_equal(np.asarray(errors).reshape(-1), np.asarray(flat))


def test_poses_and_columns_must_pair_up():
    columns = jnp.ones((2, W, BINS))
    visual_map = VisualMap.create(jnp.zeros((2, 3)), columns, BINS, 6)
    cases = [
        (columns[None], jnp.zeros((1, 3, 3)),
         r"^query_columns must have the leading axes of poses \(1, 3\) \(one histogram set per "
         r"pose\), got shape \(1, 2, 24, 8\)"),
        (columns, jnp.zeros((2, 2)), r"^poses must have shape \[\.\.\., 3\] \(x, y, theta\), got"),
        (columns[0, 0], jnp.zeros(3), r"^query_columns must have shape \[\.\.\., W, B\], got"),
    ]  # fmt: skip
    for queries, poses, message in cases:
        with pytest.raises(ValueError, match=message):
            nearest_reference_heading_errors(visual_map, queries, poses)
