"""Place-recognition studies on a panorama scene: revisit changes, paired ablations.

A place-recognition study matches query views, taken after the world has changed,
against reference (map) views taken before (:mod:`jaxloc.sim.views`). A
:class:`RevisitChange` names what changed: the sun turned by ``sun_shift_deg`` about
the vertical (hours later, :func:`~jaxloc.sim.turn_sun`), a lighting change of strength
``lighting_strength`` (:func:`~jaxloc.sim.sample_lighting`: exposure gain and shadows,
and a per-channel colour cast if ``colour_cast``), and people in view with probability
``people_rate``.

* :func:`revisit_ablation`: a change, the same change with its parts switched on one
  at a time (the outdoor conditions of Blaer & Allen 2002 taken apart), and the change
  at other lighting strengths;
* :func:`revisit_query_views`: the query views under each change of such a family,
  all with the same key, so every change sees the same poses and the same random
  draws (paired comparisons); each distinct sun position is rendered once;
* :func:`revisit_record`: what the views of a change were made with and drew;
* :func:`render_views`: panoramas of many poses, a fixed number at a time;
* :func:`nearest_reference`: the reference of a region nearest a pose (e.g. to show a
  query beside the map view it should match).

Example:
    >>> from jaxloc import sim
    >>> scene = sim.building_world(jax.random.key(0), num_regions=4)
    >>> poses, regions = sim.sample_region_poses(jax.random.key(1), scene, 2, 1.0)  # 2 each
    >>> changes = revisit_ablation(RevisitChange(90.0, 1.0, True, 0.5), strengths=(0.5,))
    >>> list(changes)
    ['no_change', 'sun_moved', 'sun_gain_shadows', 'sun_and_lighting', 'full', 'strength_0.5']
    >>> queries = revisit_query_views(jax.random.key(2), scene.world, poses, changes,
    ...                               (0.05, 0.2), 0.01, height=16, width=64)
    >>> {views.image.shape for label, views in queries}         # the same for every change
    {(8, 16, 64, 3)}
"""

from __future__ import annotations

import functools
from collections.abc import Iterator, Sequence
from typing import NamedTuple

import numpy as np
from jaxtyping import Array, Float, Int, PRNGKeyArray

from jaxloc.batching import map_batched
from jaxloc.sim.panorama import PanoramaWorld, render_panoramas
from jaxloc.sim.panorama.render import (
    DEFAULT_ELEVATION_MAX_DEG,
    DEFAULT_ELEVATION_MIN_DEG,
    DEFAULT_HEIGHT,
    DEFAULT_WIDTH,
)
from jaxloc.sim.views import RevisitView, random_revisit_views, revisit_summary, turn_sun

__all__ = [
    "RevisitChange",
    "nearest_reference",
    "render_views",
    "revisit_ablation",
    "revisit_query_views",
    "revisit_record",
]


class RevisitChange(NamedTuple):
    """What differs between the map and a revisit: the sun turned by ``sun_shift_deg``
    (degrees, counter-clockwise), a :func:`~jaxloc.sim.sample_lighting` change of
    ``lighting_strength`` (0: none) with its colour cast if ``colour_cast``, and people
    in a view with probability ``people_rate``. ``_asdict()`` gives a JSON-ready dict."""

    sun_shift_deg: float
    lighting_strength: float
    colour_cast: bool
    people_rate: float


def revisit_ablation(
    change: RevisitChange, parts: bool = True, strengths: Sequence[float] = ()
) -> dict[str, RevisitChange]:
    """A family of changes around ``change``, by label, in this order:

    * with ``parts``: ``no_change`` (nothing: camera noise only), ``sun_moved`` (only
      the sun turned), ``sun_gain_shadows`` (+ the lighting change without its colour
      cast), ``sun_and_lighting`` (+ the cast, no people);
    * ``full``: ``change`` itself;
    * ``strength_<s>`` for each ``s`` of ``strengths`` (formatted with ``:g``):
      ``change`` with ``lighting_strength = s``.

    Example:
        >>> revisit_ablation(RevisitChange(90.0, 1.0, True, 0.5))["sun_moved"]
        RevisitChange(sun_shift_deg=90.0, lighting_strength=0.0, colour_cast=False, people_rate=0.0)
    """
    changes = {}
    if parts:
        calm = change._replace(lighting_strength=0.0, colour_cast=False, people_rate=0.0)
        changes = {
            "no_change": calm._replace(sun_shift_deg=0.0),
            "sun_moved": calm,
            "sun_gain_shadows": change._replace(colour_cast=False, people_rate=0.0),
            "sun_and_lighting": change._replace(people_rate=0.0),
        }
    changes["full"] = change
    for strength in strengths:
        changes[f"strength_{strength:g}"] = change._replace(lighting_strength=strength)
    return changes


def render_views(
    world: PanoramaWorld,
    poses: Float[Array, "P 3"],
    height: int = DEFAULT_HEIGHT,
    width: int = DEFAULT_WIDTH,
    elevation_max_deg: float = DEFAULT_ELEVATION_MAX_DEG,
    elevation_min_deg: float = DEFAULT_ELEVATION_MIN_DEG,
    batch_size: int = 100,
) -> Float[Array, "P H W 3"]:
    """Panoramas ``[P, height, width, 3]`` of ``world`` at ``poses`` ``[P, 3]``
    (:func:`~jaxloc.sim.render_panoramas`), ``batch_size`` poses per call: memory
    bounded by ``batch_size`` renders, and one compiled shape whatever ``P`` (the last
    chunk is padded)."""
    render = functools.partial(
        render_panoramas,
        world,
        height=height,
        width=width,
        elevation_max_deg=elevation_max_deg,
        elevation_min_deg=elevation_min_deg,
    )
    return map_batched(
        render, poses, batch_size=batch_size, method="loop", vectorized=True, jit=False
    )


def revisit_query_views(
    key: PRNGKeyArray,
    world: PanoramaWorld,
    poses: Float[Array, "P 3"],
    changes: dict[str, RevisitChange],
    people_fraction: tuple[float, float],
    noise_std: float,
    num_shadows: int = 2,
    height: int = DEFAULT_HEIGHT,
    width: int = DEFAULT_WIDTH,
    elevation_max_deg: float = DEFAULT_ELEVATION_MAX_DEG,
    elevation_min_deg: float = DEFAULT_ELEVATION_MIN_DEG,
    batch_size: int = 100,
) -> Iterator[tuple[str, RevisitView]]:
    """``(label, views)`` for each change of ``changes``, in its order.

    The views of a change are the panoramas of ``world`` with its sun turned by
    ``sun_shift_deg`` (:func:`render_views`), seen again under a lighting change of
    ``lighting_strength``, the colour cast if ``colour_cast``, people with probability
    ``people_rate`` hiding ``U(people_fraction)`` of the bearings, and camera noise of
    ``noise_std`` (:func:`~jaxloc.sim.random_revisit_views` with ``num_shadows``
    shadows): a :class:`~jaxloc.sim.RevisitView` with leading axis ``P``. Every change
    uses ``key``, so the changes differ only by their settings. A generator: the views
    of one change are made when asked for, and the panoramas of each distinct sun
    position are rendered once and kept until the generator is done. ``batch_size``
    bounds both the renders and the views made at a time.
    """
    rendered = {}
    for label, change in changes.items():
        shift = change.sun_shift_deg
        if shift not in rendered:
            rendered[shift] = render_views(
                turn_sun(world, shift), poses, height, width, elevation_max_deg,
                elevation_min_deg, batch_size,
            )  # fmt: skip
        views = random_revisit_views(
            key,
            rendered[shift],
            change.lighting_strength,
            change.colour_cast,
            change.people_rate,
            tuple(people_fraction),
            noise_std,
            num_shadows,
            batch_size,
        )
        yield label, views


def revisit_record(
    change: RevisitChange,
    views: RevisitView,
    people_fraction: tuple[float, float],
    noise_std: float,
    num_shadows: int = 2,
) -> dict:
    """What the views of :func:`revisit_query_views` under ``change`` were made with and
    drew, JSON-ready: the fields of ``change``, ``noise_std``, ``num_shadows`` (0 when
    ``lighting_strength`` is 0: the shadows then darken nothing), ``people_fraction``
    and :func:`~jaxloc.sim.revisit_summary` of ``views``."""
    return {
        **change._asdict(),
        "noise_std": noise_std,
        "num_shadows": num_shadows if change.lighting_strength > 0 else 0,
        "people_fraction": list(people_fraction),
        **revisit_summary(views),
    }


def nearest_reference(
    reference_poses: Float[Array, "P 3"],
    reference_regions: Int[Array, " P"],
    pose: Float[Array, "3"],
    region: int,
) -> tuple[int, float]:
    """The reference of ``region`` nearest ``pose`` (by position): its index into
    ``reference_poses`` and its distance in metres. Host side (NumPy); ties go to the
    lowest index.

    Raises:
        ValueError: ``region`` has no reference.
    """
    same = np.flatnonzero(np.asarray(reference_regions) == region)
    if same.size == 0:
        known = np.unique(np.asarray(reference_regions)).tolist()
        raise ValueError(f"region must be one of the reference regions {known}, got {region}")
    gaps = np.linalg.norm(np.asarray(reference_poses)[same, :2] - np.asarray(pose)[:2], axis=1)
    best = int(np.argmin(gaps))
    return int(same[best]), float(gaps[best])
