"""Surveying a panorama scene: a topological visual map, and drives seen again later.

A topological visual map (Schenderlein et al. 2007: reference places at least 2 m
apart) keeps reference panoramas at known poses; the drives localized against it are
seen later, under another light and with people hiding part of the view:

* :func:`lattice_reference_poses`: one reference pose at every free point of a square
  lattice (:func:`free_grid_positions`), at a random heading (render them with
  :func:`render_views`);
* :func:`paired_revisit_features`: a sensor's features of every frame of ``B`` drives
  seen again (:func:`revisit_features`) at several occlusion levels, with the same
  random draws at every level;
* :func:`render_drive_views`: the panoramas at the poses of drives (any leading axes,
  e.g. ``[B, T]``), rendered a batch at a time;
* :func:`drive_lighting`: one random lighting condition per drive
  (:func:`sample_lighting`);
* :func:`unchanged_lighting`: lighting conditions that leave a view as it is (gain 1, no
  colour cast, no shadow), the "same light" control of a lighting study.

Example:
    >>> import functools
    >>> from jaxloc import sim
    >>> from jaxloc.sensors import column_histograms
    >>> scene = sim.building_world(jax.random.key(0))
    >>> references = sim.lattice_reference_poses(jax.random.key(1), scene, 4.0, 0.5)  # [R, 3]
    >>> panoramas = sim.render_views(scene.world, references, 16, 60)    # [R, 16, 60, 3]
    >>> panoramas.shape
    (355, 16, 60, 3)
    >>> truth = jnp.array([[[2.0, 2.0, 0.0], [2.5, 2.0, 0.0], [3.0, 2.0, 0.0]]] * 2)  # [B, T, 3]
    >>> views = sim.render_drive_views(scene.world, truth, 16, 60)   # [B, T, 16, 60, 3]
    >>> features = sim.paired_revisit_features(
    ...     jax.random.key(2), views, sim.unchanged_lighting(2), [0.0, 0.5], 0.01,
    ...     functools.partial(column_histograms, bins=16))
    >>> features.shape                                              # [levels, B, T, W, bins]
    (2, 2, 3, 60, 16)
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc._validation import check_shape, static_int
from jaxloc.sim.panorama import (
    LightingCondition,
    PanoramaScene,
    PanoramaWorld,
    free_grid_positions,
    sample_lighting,
)
from jaxloc.sim.place_recognition import render_views
from jaxloc.sim.views import revisit_features

__all__ = [
    "drive_lighting",
    "lattice_reference_poses",
    "paired_revisit_features",
    "render_drive_views",
    "unchanged_lighting",
]


def lattice_reference_poses(
    key: PRNGKeyArray, scene: PanoramaScene, spacing: float, clearance: float
) -> Float[Array, "R 3"]:
    """Reference poses ``[R, 3]``: the ``R`` free points of :func:`free_grid_positions`
    ``(scene, spacing, clearance)`` (a lattice of ``spacing`` metres, points at least
    ``clearance`` metres from walls), each at a heading drawn uniformly in
    ``[-pi, pi)`` with ``key``.

    Raises:
        ValueError: ``spacing`` not a positive number (from :func:`free_grid_positions`).
    """
    positions = free_grid_positions(scene, spacing, clearance)
    headings = jax.random.uniform(key, (positions.shape[0], 1), minval=-math.pi, maxval=math.pi)
    return jnp.concatenate([positions, headings], axis=1)


def paired_revisit_features(
    key: PRNGKeyArray,
    panoramas: Float[Array, "B T H W 3"],
    conditions: LightingCondition,
    occlusions: Sequence[float | Float[Array, " B"]],
    noise_std: float,
    feature: Callable,
    num_shadows: int = 2,
    batch_size: int = 100,
):
    """``feature`` of every frame of ``B`` drives seen again, once per occlusion level.

    For each level of ``occlusions`` (a fraction for all drives, or ``[B]``, one per
    drive), :func:`revisit_features` (which documents the other arguments) with the keys
    ``jax.random.split(key, (B, T))``: frame ``(b, t)`` is seen under ``conditions[b]``
    with the same shadows, people and camera noise at every level, which differ only in
    how much the people hide (a paired comparison of the levels).

    Returns:
        The features with leading axes ``[L, B, T]`` (``L = len(occlusions)``).
    """
    keys = jax.random.split(key, panoramas.shape[:2])
    levels = [
        revisit_features(
            keys, panoramas, conditions, level, noise_std, feature, num_shadows, batch_size
        )
        for level in occlusions
    ]
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *levels)


def render_drive_views(
    world: PanoramaWorld,
    poses: Float[Array, "*P 3"],
    height: int,
    width: int,
    batch_size: int = 100,
) -> Float[Array, "*P H W 3"]:
    """The ``height x width`` panoramas of ``world`` at poses ``[*P, 3]`` with any leading
    axes (``[B, T, 3]``: ``B`` drives of ``T`` frames), for
    :func:`paired_revisit_features`: :func:`render_views` of the flattened poses,
    ``batch_size`` at a time (one compiled shape whatever ``P``); the module's example
    renders two drives.

    Raises:
        ValueError: ``poses`` is not ``[*P, 3]``.
    """
    check_shape("poses", poses, "... 3", note="(x, y, theta)")
    views = render_views(world, poses.reshape(-1, 3), height, width, batch_size=batch_size)
    return views.reshape(poses.shape[:-1] + views.shape[1:])


def drive_lighting(key: PRNGKeyArray, num: int, strength: float = 1.0) -> LightingCondition:
    """``num`` random lighting conditions, one per drive: :func:`sample_lighting` with
    ``strength`` and the keys ``jax.random.split(key, num)`` (fields ``[num]``,
    ``[num, 3]``, ``[num]``).

    Raises:
        ValueError: ``num`` is not a positive int.
    """
    num = static_int("num", num)
    sample = functools.partial(sample_lighting, strength=strength)
    return jax.vmap(sample)(jax.random.split(key, num))


def unchanged_lighting(num: int) -> LightingCondition:
    """``num`` lighting conditions that change nothing: gain 1 ``[num]``, colour cast 1
    ``[num, 3]`` and shadow strength 0 ``[num]`` (float32)."""
    return LightingCondition(jnp.ones((num,)), jnp.ones((num, 3)), jnp.zeros((num,)))
