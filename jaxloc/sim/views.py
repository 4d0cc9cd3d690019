"""Map and query views of a panorama scene, for appearance-based (place) localization.

A place-recognition data set has reference views (the map, taken one day) and query
views of the same places taken later, when the light has changed and people stand
around the robot. The helpers here build one from a :class:`PanoramaScene`:

* :func:`sample_region_poses`: ``P`` free poses in every region, random headings (the
  reference or query poses of a region-level map, as Blaer & Allen 2002 drove all over
  each region);
* :func:`turn_sun`: the scene hours later, its sun turned about the vertical (other
  facades lit);
* :func:`revisit_view`: one view seen again under a given lighting condition, with
  people hiding a given fraction of the bearings and camera noise (Schenderlein et al.
  2007: one condition per drive, a fixed occlusion level);
* :func:`revisit_features`: a sensor's features of drives ``[B, T]`` of views seen
  again, one condition per drive, in bounded memory;
* :func:`random_revisit_view`: the same with the condition and the people drawn per
  view (:func:`sample_lighting` of a ``strength``; people with probability
  ``people_rate`` hiding a fraction ``U(people_fraction)``), and what was drawn;
  :func:`random_revisit_views` for a batch, in chunks, and :func:`revisit_summary` of
  what a batch drew;
* :func:`noisy_views`: camera noise only (the map day's own images).

The views are functions of one panorama ``[H, W, 3]``; batch them with ``jax.vmap``
(keys from ``jax.random.split``).

Example:
    >>> from jaxloc import sim
    >>> scene = sim.building_world(jax.random.key(0), num_regions=4)
    >>> poses, regions = sim.sample_region_poses(jax.random.key(1), scene, 2, 1.0)  # 2 each
    >>> later = sim.turn_sun(scene.world, 90.0)
    >>> panoramas = sim.render_panoramas(later, poses, height=16, width=64)
    >>> keys = jax.random.split(jax.random.key(2), poses.shape[0])
    >>> views = jax.jit(jax.vmap(lambda k, p: sim.random_revisit_view(
    ...     k, p, 1.0, True, 0.5, (0.05, 0.2), 0.01)))(keys, panoramas)
    >>> views.image.shape, views.hidden_fraction.shape
    ((8, 16, 64, 3), (8,))
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int, PRNGKeyArray

from jaxloc.batching import map_batched
from jaxloc.sim.panorama import (
    LightingCondition,
    PanoramaScene,
    PanoramaWorld,
    add_noise,
    apply_lighting,
    occlude,
    sample_free_positions,
    sample_lighting,
)

__all__ = [
    "RevisitView",
    "noisy_views",
    "random_revisit_view",
    "random_revisit_views",
    "revisit_features",
    "revisit_summary",
    "revisit_view",
    "sample_region_poses",
    "turn_sun",
]


def sample_region_poses(
    key: PRNGKeyArray, scene: PanoramaScene, per_region: int, clearance: float
) -> tuple[Float[Array, "P 3"], Int[np.ndarray, " P"]]:
    """``per_region`` poses in the free space of every region of ``scene`` (positions from
    :func:`sample_free_positions` with ``clearance``, headings uniform in ``[0, 2 pi)``).

    Returns:
        ``(poses [R * per_region, 3], regions [R * per_region])``, region by region
        (NumPy region indices).

    Raises:
        ValueError: a region has no free position at that clearance.
    """
    num_regions = int(scene.region_boxes.shape[0])
    position_key, heading_key = jax.random.split(key)
    positions = jnp.concatenate(
        [
            sample_free_positions(
                jax.random.fold_in(position_key, region), scene, per_region, clearance, region
            )
            for region in range(num_regions)
        ]
    )
    headings = jax.random.uniform(heading_key, (positions.shape[0], 1), maxval=2.0 * math.pi)
    regions = np.repeat(np.arange(num_regions), per_region)
    return jnp.concatenate([positions, headings], axis=1), regions


def turn_sun(world: PanoramaWorld, angle_deg: float) -> PanoramaWorld:
    """``world`` with its ``sun_direction`` turned by ``angle_deg`` counter-clockwise
    about the vertical (rotated in float64 on the host, stored as float32)."""
    angle = math.radians(angle_deg)
    sun = np.asarray(world.sun_direction, np.float64)
    turned = np.array(
        [
            math.cos(angle) * sun[0] - math.sin(angle) * sun[1],
            math.sin(angle) * sun[0] + math.cos(angle) * sun[1],
        ]
    )
    return world.replace(sun_direction=jnp.asarray(turned, jnp.float32))


def revisit_view(
    key: PRNGKeyArray,
    panorama: Float[Array, "H W 3"],
    condition: LightingCondition,
    occlusion: Float[Array, ""] | float,
    noise_std: float,
    num_shadows: int = 2,
) -> Float[Array, "H W 3"]:
    """``panorama`` seen again: :func:`apply_lighting` of ``condition`` (with
    ``num_shadows`` shadows; gain 1, no cast and no shadow leave it unchanged), people
    hiding the fraction ``occlusion`` of the bearings (:func:`occlude`), then camera
    noise of ``noise_std`` (:func:`add_noise`). ``key`` is split into three, one each."""
    key_light, key_people, key_noise = jax.random.split(key, 3)
    view = apply_lighting(key_light, panorama, *condition, num_shadows=num_shadows)
    view, _ = occlude(key_people, view, occlusion)
    return add_noise(key_noise, view, noise_std)


class RevisitView(NamedTuple):
    """A :func:`random_revisit_view`: the ``image`` ``[H, W, 3]``, the lighting
    ``condition`` drawn, and the fraction of the bearings people hide ``[]``."""

    image: Float[Array, "H W 3"]
    condition: LightingCondition
    hidden_fraction: Float[Array, ""]


def random_revisit_view(
    key: PRNGKeyArray,
    panorama: Float[Array, "H W 3"],
    strength: Float[Array, ""] | float,
    colour_cast: Bool[Array, ""] | bool,
    people_rate: Float[Array, ""] | float,
    people_fraction: tuple[float, float],
    noise_std: Float[Array, ""] | float,
    num_shadows: int = 2,
) -> RevisitView:
    """``panorama`` seen again under a lighting change and people drawn for this view.

    1. a condition of :func:`sample_lighting` ``(strength)``, its colour cast replaced by
       1 unless ``colour_cast``, applied with ``num_shadows`` shadows;
    2. with probability ``people_rate``, people hiding a fraction
       ``U(people_fraction[0], people_fraction[1])`` of the bearings (:func:`occlude`);
    3. camera noise of ``noise_std``.

    ``strength = 0``, ``people_rate = 0`` leave only the noise. ``key`` is split into
    six (condition, shadows, whether people, how many, where, noise), so two calls with
    the same key and different settings draw the same random numbers (paired
    comparisons of the parts of the change).
    """
    keys = jax.random.split(key, 6)
    condition = sample_lighting(keys[0], strength)
    condition = condition._replace(cast=jnp.where(colour_cast, condition.cast, 1.0))
    image = apply_lighting(keys[1], panorama, *condition, num_shadows=num_shadows)
    low, high = people_fraction
    has_people = jax.random.bernoulli(keys[2], people_rate)
    fraction = jnp.where(has_people, jax.random.uniform(keys[3], minval=low, maxval=high), 0.0)
    image, occluded = occlude(keys[4], image, fraction)
    image = add_noise(keys[5], image, noise_std)
    return RevisitView(image, condition, jnp.mean(jnp.any(occluded, axis=0)))


@functools.partial(jax.jit, static_argnames=("feature", "noise_std", "num_shadows"))
def _revisit_features(
    keys, panoramas, gain, cast, shadow, occlusion, *, feature, noise_std, num_shadows
):
    def one(key, panorama, gain, cast, shadow, occlusion):
        condition = LightingCondition(gain, cast, shadow)
        return feature(revisit_view(key, panorama, condition, occlusion, noise_std, num_shadows))

    return jax.vmap(one)(keys, panoramas, gain, cast, shadow, occlusion)


def revisit_features(
    keys: PRNGKeyArray,
    panoramas: Float[Array, "B T H W 3"],
    conditions: LightingCondition,
    occlusion: Float[Array, " B"] | float,
    noise_std: float,
    feature: Callable,
    num_shadows: int = 2,
    batch_size: int = 100,
):
    """``feature(revisit_view(...))`` of every frame of ``B`` drives of ``T`` frames.

    Frame ``(b, t)`` is seen under the drive's condition ``conditions[b]`` (fields
    ``[B]``, ``[B, 3]``, ``[B]``) with the fraction ``occlusion`` (one for all drives,
    or ``[B]``, one per drive) hidden by people and
    camera noise of ``noise_std`` (:func:`revisit_view` with ``keys[b, t]``), then
    ``feature`` (a hashable function of one view, e.g.
    ``functools.partial(column_histograms, bins=16)``) turns it into what the sensor
    keeps. ``feature``, ``noise_std`` and ``num_shadows`` are static: one compilation
    per value (build the ``feature`` function once and reuse it). The views are made
    and reduced ``batch_size`` frames at a time (:func:`jaxloc.batching.map_batched`),
    so only the features of all frames are held.

    Returns:
        The features with leading axes ``[B, T]`` (e.g. ``[B, T, W, bins]``).

    Example:
        >>> import functools
        >>> from jaxloc.sensors import column_histograms
        >>> from jaxloc.sim import building_world, render_panoramas, unchanged_lighting
        >>> scene = building_world(jax.random.key(0))
        >>> poses = jnp.array([[2.0, 2.0, 0.0], [2.5, 2.0, 0.0], [3.0, 2.0, 0.0]])
        >>> frames = render_panoramas(scene.world, poses, height=16, width=64)
        >>> panoramas = jnp.stack([frames, frames])              # B = 2 drives of T = 3 frames
        >>> histograms = revisit_features(
        ...     jax.random.split(jax.random.key(1), (2, 3)), panoramas, unchanged_lighting(2),
        ...     0.25, 0.01, functools.partial(column_histograms, bins=16))
        >>> histograms.shape                                     # [B, T, W, bins]
        (2, 3, 64, 16)
    """
    runs, steps = panoramas.shape[:2]
    count = runs * steps
    frames = functools.partial(
        _revisit_features, feature=feature, noise_std=noise_std, num_shadows=num_shadows
    )
    features = map_batched(
        frames,
        keys.reshape(count),
        panoramas.reshape((count,) + panoramas.shape[2:]),
        jnp.repeat(conditions.gain, steps),
        jnp.repeat(conditions.cast, steps, axis=0),
        jnp.repeat(conditions.shadow_strength, steps),
        jnp.repeat(jnp.broadcast_to(jnp.asarray(occlusion, jnp.float32), (runs,)), steps),
        batch_size=batch_size,
        method="loop",
        vectorized=True,
        jit=False,
    )
    return jax.tree_util.tree_map(lambda x: x.reshape((runs, steps) + x.shape[1:]), features)


@jax.jit
def _noisy_views(keys, panoramas, noise_std):
    return jax.vmap(lambda k, p: add_noise(k, p, noise_std))(keys, panoramas)


@functools.partial(jax.jit, static_argnames="num_shadows")
def _random_revisit_views(
    keys, panoramas, strength, colour_cast, people_rate, people_fraction, noise_std, num_shadows
):
    def one(key, panorama):
        return random_revisit_view(
            key, panorama, strength, colour_cast, people_rate, people_fraction, noise_std,
            num_shadows,
        )  # fmt: skip

    return jax.vmap(one)(keys, panoramas)


def _in_chunks(chunk_fn, batch_size, mapped, *shared):
    in_axes = (0,) * len(mapped) + (None,) * len(shared)
    return map_batched(
        chunk_fn, *mapped, *shared, batch_size=batch_size, in_axes=in_axes, method="loop",
        vectorized=True, jit=False,
    )  # fmt: skip


def noisy_views(
    key: PRNGKeyArray, panoramas: Float[Array, "P H W 3"], noise_std: float, batch_size: int = 64
) -> Float[Array, "P H W 3"]:
    """Camera noise on every panorama (:func:`add_noise` with ``jax.random.split(key, P)``),
    ``batch_size`` at a time."""
    keys = jax.random.split(key, panoramas.shape[0])
    return _in_chunks(_noisy_views, batch_size, (keys, panoramas), noise_std)


def random_revisit_views(
    key: PRNGKeyArray,
    panoramas: Float[Array, "P H W 3"],
    strength: float,
    colour_cast: bool,
    people_rate: float,
    people_fraction: tuple[float, float],
    noise_std: float,
    num_shadows: int = 2,
    batch_size: int = 64,
) -> RevisitView:
    """:func:`random_revisit_view` of every panorama (keys ``jax.random.split(key, P)``),
    ``batch_size`` at a time: a :class:`RevisitView` with leading axis ``P``. The same
    ``key`` with other settings draws the same random numbers (paired comparisons)."""
    keys = jax.random.split(key, panoramas.shape[0])
    return _in_chunks(
        _random_revisit_views, batch_size, (keys, panoramas), strength, colour_cast,
        people_rate, tuple(people_fraction), noise_std, num_shadows,
    )  # fmt: skip


def revisit_summary(views: RevisitView) -> dict:
    """What a batch of :func:`random_revisit_view` s drew (host side): ``gain_range``,
    ``mean_abs_log2_gain``, ``mean_max_channel_ratio`` (of the colour cast),
    ``mean_shadow_strength``, ``queries_with_people`` (fraction of views with people) and
    ``mean_hidden_bearing_fraction``."""
    gain, cast = np.asarray(views.condition.gain), np.asarray(views.condition.cast)
    hidden = np.asarray(views.hidden_fraction)
    return {
        "gain_range": [float(gain.min()), float(gain.max())],
        "mean_abs_log2_gain": float(np.mean(np.abs(np.log2(gain)))),
        "mean_max_channel_ratio": float(np.mean(cast.max(axis=1) / cast.min(axis=1))),
        "mean_shadow_strength": float(np.mean(np.asarray(views.condition.shadow_strength))),
        "queries_with_people": float(np.mean(hidden > 0)),
        "mean_hidden_bearing_fraction": float(np.mean(hidden)),
    }
