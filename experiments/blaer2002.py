"""``experiment=blaer2002``: topological localization by colour histograms of omni images.

A simulated reproduction of Blaer & Allen, "Topological mobile robot localization using
fast vision techniques" (ICRA 2002; ALGORITHMS.md section 2). Two worlds:

* **indoor**: :func:`jaxloc.sim.room_world`, 12 rooms (regions) painted from
  ``wall_hues`` shared hues (null: each room its own hue); with ``uniform_decor`` the
  rooms of a hue share one wall shade, wallpaper, furniture colour and picture (they
  differ by layout only), otherwise each room has its own. The lighting does not change
  between the map and the queries: both only get camera noise (``noise_std``).
* **outdoor**: :func:`jaxloc.sim.building_world`, 8 blocks of coloured buildings
  (regions) under a sky. The reference images are the "map day": the renderer's sun and
  shading plus camera noise. The queries are taken later: the sun has moved
  (``sun_shift_deg``, so other facades are lit and shaded), and each query has its own
  exposure gain, colour cast and shadows (:func:`jaxloc.sim.sample_lighting` /
  :func:`jaxloc.sim.apply_lighting` with ``lighting_strength`` ``s = 1``: gain
  ``2^U(-s, s)``, up to one stop either way left over by auto-exposure; per-channel
  cast ``exp(0.3 s U(-1, 1))`` about a neutral mean, daylight's changing colour without
  white balance; two shadows darkening ``0.6 s U(0.5, 1)``, 30-60 %), and with
  probability ``people_rate`` people stand around the robot hiding a fraction
  ``U(people_fraction)`` of the bearings (:func:`jaxloc.sim.occlude`), before camera
  noise. With ``ablation`` the same queries (same poses and random draws) are also
  matched with parts of the change switched off: ``no_change`` (noise only),
  ``sun_moved``, ``sun_gain_shadows`` (no colour cast), ``sun_and_lighting`` (no
  people) and ``full``; ``strength_sweep`` adds the full change at other lighting
  strengths (a sensitivity check, not a fit).

References are sampled uniformly over each region's free space (the paper's zigzag
drive: positions all over the region; outdoors ~120 per region as in the paper), queries
at other random positions in every region, all with random headings.

**The image pipeline is the paper's.** A rendered panorama (elevations
``+elevation_max_deg`` .. ``-elevation_min_deg``) becomes an omni image with
:func:`jaxloc.vision.warp_to_omni` through an :class:`jaxloc.vision.OmniCamera` whose
inner circle (``body_radius``) is the camera itself. As on AVENUE (the paper's Fig. 2)
the elevation rises towards the centre: the camera sits at the centre of the mirror
image with the sky around it, the ground at the rim. jaxloc's camera convention maps
panorama row 0 to the outer circle, so the panorama is flipped upside down before the
warp. The image is quantised to 8 bits (3 bytes per pixel), and the histograms count
only the pixels of :func:`jaxloc.vision.image_mask`: inside the mirror circle
(``outer_radius``), outside an inner circle and off a fixed superstructure bitmap
(``superstructure_wedges``: a mast behind the robot and a thin strut, fixed to the
robot, so they hide different parts of the world at different headings). Outdoors the
inner circle is enlarged to hide the sky above ``inner_mask_elevation_deg``; indoors
it covers the camera only. Histogramming the panorama instead would weight the
elevations differently: an omni image has ``2 pi r`` pixels per ring of radius ``r``,
so the low elevations at the rim (ground, lower walls, people) count several times
more than those near the centre, whereas a panorama weights every row equally.

**Features and matching.** Each masked 8-bit image gives three 256-bin histograms (R,
G, B), raw or of the chromaticity ``(R, G, B) / (R + G + B)`` ("normalised"), each
band normalised to sum 1. A query's region is the region of its nearest reference
under the L1 distance summed over the bands (the paper); the candidate set holds the
regions whose best distance is within ``margin`` (10 %) of the minimum
(:func:`jaxloc.sensors.localize_regions`). Chi-square and Jeffrey divergence (Ulrich &
Nourbakhsh 2000) are reported as extra rows.

``metrics.json``: ``indoor_raw_success``, ``indoor_normalized_success``,
``outdoor_raw_success``, ``outdoor_normalized_success`` (fraction of queries whose
region is right), ``candidate_set_hit_rate`` and ``candidate_set_mean_size`` (outdoor,
normalised, L1, 10 % margin), their Wilson 95 % intervals (``*_ci95``), and under
``indoor`` / ``outdoor``: per feature and distance the success rate, interval and
candidate-set statistics, per-region success and confusion matrices (L1; rows = true
region, columns = answer), sizes, what the perturbations were, and wall times.
Tables are lists of rows (``table``: the main condition, every feature and distance;
``outdoor.ablation``: every condition, L1), one dict per row.
Plot ``blaer2002.png``: success rates with 95 % intervals (indoor and the outdoor
conditions), an outdoor reference and query omni image pair, their raw and normalised
histograms, and the sizes of the outdoor candidate sets.
"""

from __future__ import annotations

import functools
import math
import time

import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import DictConfig, ListConfig

from experiments.montecarlo import wilson_interval
from experiments.run import ConfigError, Outputs, bounded_number, positive_int
from jaxloc import sim
from jaxloc.sensors import (
    ReferenceDatabase,
    color_histogram,
    localize_regions,
    normalize_counts,
    summed_chi_square_distance,
    summed_jeffrey_divergence,
    summed_l1_distance,
)
from jaxloc.vision import (
    OmniCamera,
    image_mask,
    panorama_to_omni_uint8,
    superstructure_bitmap,
)

__all__ = ["blaer2002_experiment", "omni_features"]

WORLDS = ("indoor", "outdoor")
FEATURES = ("raw", "normalized")
DISTANCES = {
    "l1": summed_l1_distance,
    "chi_square": summed_chi_square_distance,
    "jeffrey": summed_jeffrey_divergence,
}


# ------------------------------------------------------------------ config checks


def _number(node, name: str, path: str, low=None, high=None, low_open=False) -> float:
    return bounded_number(node.get(name), f"{path}.{name}", low, high, low_open)


def _count(node, name: str, path: str, minimum: int = 1) -> int:
    value = node.get(name)
    if minimum >= 1:
        return positive_int(value, f"{path}.{name}")
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{path}.{name} must be an integer >= {minimum}, got {value!r}")
    return value


def _pair(node, name: str, path: str, low: float, high: float) -> tuple[float, float]:
    value = node.get(name)
    if not isinstance(value, list | tuple | ListConfig) or len(value) != 2:
        raise ConfigError(f"{path}.{name} must be a [min, max] pair, got {value!r}")
    a = bounded_number(value[0], f"{path}.{name}[0]", low, high)
    b = bounded_number(value[1], f"{path}.{name}[1]", low, high)
    if b < a:
        raise ConfigError(f"{path}.{name} must be [min, max] with min <= max, got {list(value)}")
    return a, b


def _check_camera(node) -> dict:
    path = "experiment.camera"
    if node is None:
        raise ConfigError(f"{path} is missing")
    camera = {
        "image_size": _count(node, "image_size", path),
        "outer_radius": _number(node, "outer_radius", path, 0.0, low_open=True),
        "body_radius": _number(node, "body_radius", path, 0.0),
        "panorama_height": _count(node, "panorama_height", path),
        "panorama_width": _count(node, "panorama_width", path),
        "elevation_max_deg": _number(node, "elevation_max_deg", path, 0.0, 89.0, low_open=True),
        "elevation_min_deg": _number(node, "elevation_min_deg", path, 0.0, 89.0, low_open=True),
    }
    if camera["outer_radius"] > 0.5 * camera["image_size"]:
        raise ConfigError(
            f"{path}.outer_radius ({camera['outer_radius']}) must fit in the image: at most "
            f"image_size / 2 = {0.5 * camera['image_size']}"
        )
    if camera["body_radius"] >= camera["outer_radius"]:
        raise ConfigError(
            f"{path}.body_radius ({camera['body_radius']}) must be below outer_radius "
            f"({camera['outer_radius']})"
        )
    wedges = node.get("superstructure_wedges")
    if not isinstance(wedges, list | tuple | ListConfig):
        raise ConfigError(
            f"{path}.superstructure_wedges must be a list of [bearing_deg, width_deg], got "
            f"{wedges!r}"
        )
    checked = []
    for index, wedge in enumerate(wedges):
        where = f"{path}.superstructure_wedges[{index}]"
        if not isinstance(wedge, list | tuple | ListConfig) or len(wedge) != 2:
            raise ConfigError(f"{where} must be [bearing_deg, width_deg], got {wedge!r}")
        checked.append(
            (
                bounded_number(wedge[0], f"{where} bearing_deg", -360.0, 360.0),
                bounded_number(wedge[1], f"{where} width_deg", 0.0, 180.0, low_open=True),
            )
        )
    camera["superstructure_wedges"] = checked
    return camera


def _check_world(node, name: str, camera: dict) -> dict:
    path = f"experiment.{name}"
    if node is None:
        raise ConfigError(f"{path} is missing")
    world = {
        "num_regions": _count(node, "num_regions", path),
        "regions_per_row": _count(node, "regions_per_row", path),
        "references_per_region": _count(node, "references_per_region", path),
        "queries_per_region": _count(node, "queries_per_region", path),
        "clearance": _number(node, "clearance", path, 0.0, low_open=True),
        "noise_std": _number(node, "noise_std", path, 0.0, 0.5),
        "inner_mask_elevation_deg": _number(
            node,
            "inner_mask_elevation_deg",
            path,
            -camera["elevation_min_deg"],
            camera["elevation_max_deg"],
        ),
    }
    if world["num_regions"] < 2:
        raise ConfigError(f"{path}.num_regions must be at least 2, got {world['num_regions']}")
    if name == "indoor":
        hues = node.get("wall_hues")
        if hues is not None and (isinstance(hues, bool) or not isinstance(hues, int) or hues < 1):
            raise ConfigError(f"{path}.wall_hues must be null or an integer >= 1, got {hues!r}")
        world["wall_hues"] = hues
        decor = node.get("uniform_decor", False)
        if not isinstance(decor, bool):
            raise ConfigError(f"{path}.uniform_decor must be true or false, got {decor!r}")
        if decor and hues is None:
            raise ConfigError(f"{path}.uniform_decor needs wall_hues (the decor is shared per hue)")
        world["uniform_decor"] = decor
    if name == "outdoor":
        world.update(
            sun_shift_deg=_number(node, "sun_shift_deg", path, -360.0, 360.0),
            lighting_strength=_number(node, "lighting_strength", path, 0.0, 4.0),
            num_shadows=_count(node, "num_shadows", path, minimum=0),
            people_rate=_number(node, "people_rate", path, 0.0, 1.0),
            people_fraction=_pair(node, "people_fraction", path, 0.0, 1.0),
        )
    return world


def check_config(exp: DictConfig) -> dict:
    """Every field of ``experiment``, checked up front (one-line ConfigError messages)."""
    camera = _check_camera(exp.get("camera"))
    settings = {
        "camera": camera,
        "bins": _count(exp, "bins", "experiment"),
        "margin": _number(exp, "margin", "experiment", 0.0, 10.0),
        "render_batch_size": _count(exp, "render_batch_size", "experiment"),
        "feature_batch_size": _count(exp, "feature_batch_size", "experiment"),
        "match_batch_size": _count(exp, "match_batch_size", "experiment"),
        "ablation": exp.get("ablation"),
    }
    if not isinstance(settings["ablation"], bool):
        raise ConfigError(
            f"experiment.ablation must be true or false, got {settings['ablation']!r}"
        )
    sweep = exp.get("strength_sweep")
    if not isinstance(sweep, list | tuple | ListConfig):
        raise ConfigError(
            f"experiment.strength_sweep must be a list of lighting strengths, got {sweep!r}"
        )
    settings["strength_sweep"] = [
        bounded_number(value, f"experiment.strength_sweep[{index}]", 0.0, 4.0)
        for index, value in enumerate(sweep)
    ]
    if settings["bins"] > 256:
        raise ConfigError(
            f"experiment.bins must be at most 256 (8-bit levels), got {settings['bins']}"
        )
    for name in WORLDS:
        settings[name] = _check_world(exp.get(name), name, camera)
    return settings


# ------------------------------------------------------------------ the camera


def _radius_of_elevation(camera: dict, elevation_deg: float) -> float:
    """Omni-image radius of an elevation (linear: ``+e_max`` at the body, ``-e_min`` at the rim)."""
    top, bottom = camera["elevation_max_deg"], camera["elevation_min_deg"]
    body, outer = camera["body_radius"], camera["outer_radius"]
    return body + (outer - body) * (top - elevation_deg) / (top + bottom)


def _cameras(camera: dict):
    """The optics (panorama <-> omni image) and the ``[H, W]`` superstructure bitmap."""
    size = camera["image_size"]
    centre = 0.5 * (size - 1)
    try:
        optics = OmniCamera.create(
            cx=centre,
            cy=centre,
            inner_radius=camera["body_radius"],
            outer_radius=camera["outer_radius"],
            image_height=size,
            image_width=size,
            panorama_height=camera["panorama_height"],
            panorama_width=camera["panorama_width"],
        )
    except ValueError as error:
        raise ConfigError(f"experiment.camera: {error}") from None
    return optics, superstructure_bitmap(optics, camera["superstructure_wedges"])


def _mask(optics: OmniCamera, superstructure, camera: dict, elevation_deg: float):
    """The paper's mask: inside the mirror, outside the inner circle, off the superstructure."""
    inner = max(_radius_of_elevation(camera, elevation_deg), float(optics.inner_radius))
    masking = OmniCamera.create(
        cx=float(optics.cx),
        cy=float(optics.cy),
        inner_radius=inner,
        outer_radius=float(optics.outer_radius),
        image_height=optics.image_height,
        image_width=optics.image_width,
    )
    mask = np.asarray(image_mask(masking, superstructure))
    if not mask.any():
        raise ConfigError("experiment.camera: the mask leaves no pixel to histogram")
    return mask


# ------------------------------------------------------------------ batched image work


def _in_chunks(function, size: int, *arrays):
    """``function`` over chunks of ``size`` along the leading axis, results concatenated.

    The last chunk is padded by repeating its final item (and the padding dropped), so a
    jitted ``function`` compiles once whatever the count.
    """
    count = arrays[0].shape[0]
    padded = -(-count // size) * size

    def pad(array):
        array = jnp.asarray(array)
        if padded == count:
            return array
        return jnp.concatenate([array, jnp.repeat(array[-1:], padded - count, axis=0)])

    arrays = [pad(array) for array in arrays]
    parts = [function(*(a[i : i + size] for a in arrays)) for i in range(0, padded, size)]
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs)[:count], *parts)


@jax.jit
def _noisy_chunk(keys, panoramas, std):
    return jax.vmap(lambda k, p: sim.add_noise(k, p, std))(keys, panoramas)


@functools.partial(jax.jit, static_argnames="num_shadows")
def _changes_chunk(keys, panoramas, strength, use_cast, people_rate, low, high, std, num_shadows):
    """Per query: lighting (gain, cast, shadows), people, camera noise; and what was drawn."""

    def one(query_key, panorama):
        keys = jax.random.split(query_key, 6)
        condition = sim.sample_lighting(keys[0], strength)
        condition = condition._replace(cast=jnp.where(use_cast, condition.cast, 1.0))
        image = sim.apply_lighting(keys[1], panorama, *condition, num_shadows=num_shadows)
        has_people = jax.random.bernoulli(keys[2], people_rate)
        fraction = jnp.where(has_people, jax.random.uniform(keys[3], minval=low, maxval=high), 0.0)
        image, occluded = sim.occlude(keys[4], image, fraction)
        image = sim.add_noise(keys[5], image, std)
        hidden_bearings = jnp.mean(jnp.any(occluded, axis=0))
        return image, condition.gain, condition.cast, condition.shadow_strength, hidden_bearings

    return jax.vmap(one)(keys, panoramas)


@functools.partial(jax.jit, static_argnames="bins")
def _features_chunk(panoramas, optics, mask, bins):
    def one(panorama):
        image = panorama_to_omni_uint8(panorama, optics)
        raw = color_histogram(image, mask, bins)
        normalized = color_histogram(image, mask, bins, normalize=True)
        return normalize_counts(raw), normalize_counts(normalized)

    return jax.vmap(one)(panoramas)


def omni_features(panoramas, optics: OmniCamera, mask, bins: int, batch_size: int):
    """Raw and chromaticity histograms, ``[P, 3, bins]`` each (every band sums to 1), of
    the masked 8-bit omni images of ``panoramas`` ``[P, H, W, 3]``."""
    mask = jnp.asarray(mask)
    return _in_chunks(lambda p: _features_chunk(p, optics, mask, bins), batch_size, panoramas)


_match = jax.jit(localize_regions, static_argnames=("distance", "batch_size"))


# ------------------------------------------------------------------ the worlds


def _build_scene(name: str, key, world: dict):
    try:
        if name == "indoor":
            return sim.room_world(
                key,
                num_rooms=world["num_regions"],
                rooms_per_row=world["regions_per_row"],
                num_hues=world["wall_hues"],
                uniform_decor=world["uniform_decor"],
            )
        return sim.building_world(
            key, num_regions=world["num_regions"], regions_per_row=world["regions_per_row"]
        )
    except ValueError as error:
        raise ConfigError(f"experiment.{name}: {error}") from None


def _poses_per_region(key, scene, per_region: int, clearance: float, name: str):
    """``per_region`` free poses in every region (random headings), and their regions."""
    num_regions = int(scene.region_boxes.shape[0])
    position_key, heading_key = jax.random.split(key)
    try:
        positions = [
            sim.sample_free_positions(
                jax.random.fold_in(position_key, region), scene, per_region, clearance, region
            )
            for region in range(num_regions)
        ]
    except ValueError as error:
        raise ConfigError(f"experiment.{name}.clearance: {error}") from None
    positions = jnp.concatenate(positions)
    headings = jax.random.uniform(heading_key, (positions.shape[0], 1), maxval=2.0 * math.pi)
    regions = np.repeat(np.arange(num_regions), per_region)
    return jnp.concatenate([positions, headings], axis=1), regions


def _render(world, poses, settings: dict):
    camera = settings["camera"]

    def chunk(pose_chunk):
        return sim.render_panoramas(
            world,
            pose_chunk,
            height=camera["panorama_height"],
            width=camera["panorama_width"],
            elevation_max_deg=camera["elevation_max_deg"],
            elevation_min_deg=camera["elevation_min_deg"],
        )

    return _in_chunks(chunk, settings["render_batch_size"], poses)


def _with_noise(key, panoramas, std: float, settings: dict):
    keys = jax.random.split(key, panoramas.shape[0])
    chunk = lambda k, p: _noisy_chunk(k, p, std)
    return _in_chunks(chunk, settings["render_batch_size"], keys, panoramas)


def _later_world(world, sun_shift_deg: float):
    """The world with its sun turned by ``sun_shift_deg`` about the vertical."""
    shift = math.radians(sun_shift_deg)
    rotation = np.array([[math.cos(shift), -math.sin(shift)], [math.sin(shift), math.cos(shift)]])
    sun = rotation @ np.asarray(world.sun_direction, np.float64)
    return world.replace(sun_direction=jnp.asarray(sun, jnp.float32))


def _outdoor_conditions(world: dict, ablation: bool, strengths) -> dict:
    """The query conditions: the configured one ("full"); for the ablation the same with
    parts switched off; for the sweep the same with other lighting strengths. All use the
    same query poses and random draws (paired comparisons)."""
    full = {
        "sun_shift_deg": world["sun_shift_deg"],
        "lighting_strength": world["lighting_strength"],
        "colour_cast": True,
        "people_rate": world["people_rate"],
    }
    conditions = {}
    if ablation:
        calm = {"lighting_strength": 0.0, "colour_cast": False, "people_rate": 0.0}
        conditions = {
            "no_change": {**full, **calm, "sun_shift_deg": 0.0},
            "sun_moved": {**full, **calm},
            "sun_gain_shadows": {**full, "colour_cast": False, "people_rate": 0.0},
            "sun_and_lighting": {**full, "people_rate": 0.0},
        }
    conditions["full"] = full
    for strength in strengths:
        conditions[f"strength_{strength:g}"] = {**full, "lighting_strength": strength}
    return conditions


def _outdoor_queries(key, scene, poses, world: dict, condition: dict, settings: dict, cache):
    """Query images under ``condition`` and what was drawn (the perturbation summary)."""
    shift = condition["sun_shift_deg"]
    if shift not in cache:
        cache[shift] = _render(_later_world(scene.world, shift), poses, settings)
    keys = jax.random.split(key, poses.shape[0])
    low, high = world["people_fraction"]

    def chunk(k, p):
        return _changes_chunk(
            k,
            p,
            condition["lighting_strength"],
            condition["colour_cast"],
            condition["people_rate"],
            low,
            high,
            world["noise_std"],
            num_shadows=world["num_shadows"],
        )

    images, gain, cast, shadow, hidden = _in_chunks(
        chunk, settings["render_batch_size"], keys, cache[shift]
    )
    gain, cast, hidden = np.asarray(gain), np.asarray(cast), np.asarray(hidden)
    drawn = {
        **condition,
        "noise_std": world["noise_std"],
        "num_shadows": world["num_shadows"] if condition["lighting_strength"] > 0 else 0,
        "gain_range": [float(gain.min()), float(gain.max())],
        "mean_abs_log2_gain": float(np.mean(np.abs(np.log2(gain)))),
        "mean_max_channel_ratio": float(np.mean(cast.max(axis=1) / cast.min(axis=1))),
        "mean_shadow_strength": float(np.mean(np.asarray(shadow))),
        "people_fraction": list(world["people_fraction"]),
        "queries_with_people": float(np.mean(hidden > 0)),
        "mean_hidden_bearing_fraction": float(np.mean(hidden)),
    }
    return images, drawn, hidden


def _summary(predicted, candidates, truth, num_regions: int, tables: bool) -> dict:
    predicted, candidates = np.asarray(predicted), np.asarray(candidates)
    correct = predicted == truth
    successes, trials = int(correct.sum()), int(truth.size)
    hits = candidates[np.arange(trials), truth]
    summary = {
        "success": successes / trials,
        "successes": successes,
        "queries": trials,
        "success_ci95": list(wilson_interval(successes, trials)),
        "candidate_set_hit_rate": float(hits.mean()),
        "candidate_set_hit_rate_ci95": list(wilson_interval(int(hits.sum()), trials)),
        "candidate_set_mean_size": float(candidates.sum(axis=1).mean()),
        "candidate_set_size_counts": np.bincount(
            candidates.sum(axis=1), minlength=num_regions + 1
        ).tolist(),
    }
    if tables:
        confusion = np.zeros((num_regions, num_regions), np.int64)
        np.add.at(confusion, (truth, predicted), 1)
        summary["per_region_success"] = [
            float(correct[truth == g].mean()) for g in range(num_regions)
        ]
        summary["confusion"] = confusion.tolist()
    return summary


def _match_rows(databases, query_features, query_regions, settings, distances, condition):
    """One row per feature and distance: success, interval, candidate-set statistics."""
    rows = []
    for index, feature in enumerate(FEATURES):
        for label in distances:
            estimate = _match(
                query_features[index],
                databases[feature],
                distance=DISTANCES[label],
                margin=settings["margin"],
                batch_size=settings["match_batch_size"],
            )
            summary = _summary(
                estimate.region,
                estimate.candidates,
                query_regions,
                databases[feature].num_regions,
                tables=label == "l1",
            )
            rows.append({"condition": condition, "feature": feature, "distance": label, **summary})
    return rows


def _row(rows, feature: str, distance: str = "l1", condition: str | None = None) -> dict:
    for row in rows:
        if row["feature"] == feature and row["distance"] == distance:
            if condition is None or row["condition"] == condition:
                return row
    raise KeyError((feature, distance, condition))


def run_world(name: str, key, settings: dict, optics, superstructure, bar):
    """Build one world, render and perturb its images, match: its metrics and plot material."""
    world, camera = settings[name], settings["camera"]
    timings = {}
    start = time.perf_counter()
    key_scene, key_refs, key_queries, key_ref_noise, key_changes = jax.random.split(key, 5)
    scene = _build_scene(name, key_scene, world)
    reference_poses, reference_regions = _poses_per_region(
        key_refs, scene, world["references_per_region"], world["clearance"], name
    )
    query_poses, query_regions = _poses_per_region(
        key_queries, scene, world["queries_per_region"], world["clearance"], name
    )
    timings["world_s"] = time.perf_counter() - start
    bar.update()

    # Query images are histogrammed condition by condition; only the main condition's
    # images are kept (for the plot).
    mask = _mask(optics, superstructure, camera, world["inner_mask_elevation_deg"])
    bins, batch = settings["bins"], settings["feature_batch_size"]
    start = time.perf_counter()
    references = _render(scene.world, reference_poses, settings)
    references = _with_noise(key_ref_noise, references, world["noise_std"], settings)
    jax.block_until_ready(references)
    timings["render_s"] = time.perf_counter() - start
    start = time.perf_counter()
    reference_features = jax.block_until_ready(omni_features(references, optics, mask, bins, batch))
    timings["features_s"] = time.perf_counter() - start
    if name == "indoor":
        main, conditions = "stable", {"stable": {"noise_std": world["noise_std"]}}
    else:
        main = "full"
        conditions = _outdoor_conditions(world, settings["ablation"], settings["strength_sweep"])
    query_features, cache = {}, {}
    for label, condition in conditions.items():
        start = time.perf_counter()
        if name == "indoor":
            images = _render(scene.world, query_poses, settings)
            images = _with_noise(key_changes, images, world["noise_std"], settings)
            hidden = np.zeros(query_poses.shape[0])
        else:
            images, conditions[label], hidden = _outdoor_queries(
                key_changes, scene, query_poses, world, condition, settings, cache
            )
        jax.block_until_ready(images)
        timings["render_s"] += time.perf_counter() - start
        start = time.perf_counter()
        query_features[label] = jax.block_until_ready(
            omni_features(images, optics, mask, bins, batch)
        )
        timings["features_s"] += time.perf_counter() - start
        if label == main:
            queries, main_hidden = images, hidden
    del cache
    bar.update(2)

    start = time.perf_counter()
    num_regions = world["num_regions"]
    databases = {
        feature: ReferenceDatabase.create(
            reference_features[index], reference_regions, reference_poses, num_regions
        )
        for index, feature in enumerate(FEATURES)
    }
    table = _match_rows(
        databases, query_features[main], query_regions, settings, tuple(DISTANCES), main
    )
    ablation = []
    for label in conditions:
        if label != main:
            ablation += _match_rows(
                databases, query_features[label], query_regions, settings, ("l1",), label
            )
    if ablation:
        ablation += [row for row in table if row["distance"] == "l1"]
        tables = ("per_region_success", "confusion")
        ablation = [{k: v for k, v in row.items() if k not in tables} for row in ablation]
    timings["match_s"] = time.perf_counter() - start
    bar.update()

    metrics = {
        "num_regions": num_regions,
        "num_references": int(reference_poses.shape[0]),
        "num_queries": int(query_poses.shape[0]),
        "references_per_region": world["references_per_region"],
        "queries_per_region": world["queries_per_region"],
        "clearance_m": world["clearance"],
        "mask_pixels": int(mask.sum()),
        "inner_mask_radius_px": _radius_of_elevation(camera, world["inner_mask_elevation_deg"]),
        "inner_mask_elevation_deg": world["inner_mask_elevation_deg"],
        "perturbation": conditions[main],
        "table": table,
        "wall_time_s": timings,
    }
    if ablation:
        metrics["ablation"] = ablation
        metrics["ablation_perturbations"] = [
            {"condition": label, **conditions[label]} for label in conditions
        ]
    material = {
        "references": references,
        "queries": queries,
        "reference_poses": np.asarray(reference_poses),
        "query_poses": np.asarray(query_poses),
        "reference_regions": reference_regions,
        "query_regions": query_regions,
        "mask": mask,
        "reference_features": reference_features,
        "query_features": query_features[main],
        "hidden": main_hidden,
    }
    return metrics, material


# ------------------------------------------------------------------ plots

_CONDITION_LABELS = {
    "no_change": "no change",
    "sun_moved": "sun moved",
    "sun_gain_shadows": "+ gain,\nshadows",
    "sun_and_lighting": "+ colour\ncast",
    "full": "+ people\n(full)",
}


def _bars(ax, metrics: dict) -> None:
    """Success rates (L1) with 95 % intervals: indoor, then the outdoor conditions."""
    groups = [("indoor", metrics["indoor"]["table"], "stable")]
    outdoor_rows = metrics["outdoor"].get("ablation") or metrics["outdoor"]["table"]
    present = {row["condition"] for row in outdoor_rows}
    for condition, label in _CONDITION_LABELS.items():
        if condition in present:
            groups.append((f"outdoor\n{label}", outdoor_rows, condition))
    width = 0.38
    for offset, (feature, colour) in enumerate(
        zip(FEATURES, ("tab:gray", "tab:blue"), strict=True)
    ):
        rows = [_row(rows, feature, "l1", condition) for _, rows, condition in groups]
        rates = np.array([row["success"] for row in rows])
        errors = np.array(
            [
                [r["success"] - r["success_ci95"][0], r["success_ci95"][1] - r["success"]]
                for r in rows
            ]
        ).T
        positions = np.arange(len(groups)) + (offset - 0.5) * width
        ax.bar(positions, rates, width, yerr=errors, capsize=3, color=colour, label=feature)
        for x, rate in zip(positions, rates, strict=True):
            ax.text(x, min(rate + 0.07, 1.04), f"{rate:.0%}", ha="center", fontsize=7)
    paper = {0: (0.78, 0.80), len(groups) - 1: (0.34, 0.65)}
    for index, values in paper.items():
        for offset, value in enumerate(values):
            x = index + (offset - 0.5) * width
            ax.plot([x - width / 2, x + width / 2], [value, value], "k--", lw=1)
    ax.set_xticks(np.arange(len(groups)))
    ax.set_xticklabels([label for label, _, _ in groups], fontsize=8)
    ax.set_ylim(0, 1.1)
    ax.set_ylabel("queries in the right region (95 % Wilson CI)")
    chance = ", ".join(f"{1 / metrics[n]['num_regions']:.0%} {n}" for n in WORLDS)
    ax.set_title(f"success, L1 (dashed: the paper; chance {chance})", fontsize=9)
    ax.legend(loc="upper right", fontsize=8)


def _plot(path: str, metrics: dict, material: dict, optics: OmniCamera) -> None:
    """Success bars, an outdoor reference / query pair and its histograms, candidate sets."""
    from jaxloc import plotting  # noqa: I001 (sets the Agg backend first)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(16, 9.5))
    _bars(axes[0, 0], metrics)

    outdoor = material["outdoor"]
    with_people = np.flatnonzero(outdoor["hidden"] > 0)
    query = int(with_people[0]) if with_people.size else 0
    region = int(outdoor["query_regions"][query])
    same = np.flatnonzero(outdoor["reference_regions"] == region)
    gaps = np.linalg.norm(
        outdoor["reference_poses"][same, :2] - outdoor["query_poses"][query, :2], axis=1
    )
    reference = int(same[np.argmin(gaps)])
    mask = outdoor["mask"]
    for axis, panorama, title in (
        (axes[0, 1], outdoor["references"][reference], f"outdoor reference {reference}"),
        (axes[0, 2], outdoor["queries"][query], f"query {query}, {gaps.min():.1f} m away"),
    ):
        image = np.asarray(panorama_to_omni_uint8(panorama, optics)).astype(np.float64) / 255.0
        image[~mask] = 0.4 * image[~mask] + 0.3  # masked pixels greyed out
        axis.imshow(image)
        axis.set_title(f"{title} (region {region}; grey = masked)", fontsize=9)
        axis.axis("off")

    levels = np.arange(outdoor["reference_features"][0].shape[-1])
    for index, (feature, axis) in enumerate(zip(FEATURES, axes[1, :2], strict=True)):
        for band, colour in enumerate(("red", "green", "blue")):
            for which, alpha in (("reference", 0.35), ("query", 1.0)):
                row = reference if which == "reference" else query
                values = np.asarray(outdoor[f"{which}_features"][index][row, band])
                label = f"{which}" if band == 0 else None
                axis.plot(levels, values, color=colour, alpha=alpha, lw=0.8, label=label)
        used = np.flatnonzero(
            np.asarray(outdoor["reference_features"][index][reference]).sum(0)
            + np.asarray(outdoor["query_features"][index][query]).sum(0)
        )
        axis.set_xlim(max(used.min() - 5, 0), min(used.max() + 5, levels.size - 1))
        axis.set_xlabel("bin" + (" (chromaticity x 256)" if feature == "normalized" else ""))
        axis.set_ylabel("fraction of masked pixels")
        axis.set_title(f"{feature} R, G, B histograms of the pair (faint: reference)", fontsize=9)
        axis.legend(fontsize=8)

    axis = axes[1, 2]
    headline = _row(metrics["outdoor"]["table"], "normalized")
    counts = np.asarray(headline["candidate_set_size_counts"])
    axis.bar(np.arange(counts.size), counts / counts.sum(), color="tab:blue")
    num_regions = metrics["outdoor"]["num_regions"]
    axis.set_xlabel(f"regions within {metrics['margin']:.0%} of the best (of {num_regions})")
    axis.set_ylabel("fraction of outdoor queries")
    axis.set_title(
        f"candidate sets (normalised, L1): mean size {headline['candidate_set_mean_size']:.2f}, "
        f"hold the true region {headline['candidate_set_hit_rate']:.0%}",
        fontsize=9,
    )
    fig.suptitle("Blaer & Allen 2002 in simulation: colour-histogram topological localization")
    fig.tight_layout()
    plotting.save_figure(fig, path)


# ------------------------------------------------------------------ the experiment


def blaer2002_experiment(cfg: DictConfig, out: Outputs) -> dict:
    from tqdm.auto import tqdm

    settings = check_config(cfg.experiment)
    optics, superstructure = _cameras(settings["camera"])
    key = jax.random.key(int(cfg.seed))
    bar = tqdm(total=4 * len(WORLDS), desc="blaer2002", disable=not bool(cfg.progress), leave=False)
    metrics, material = {}, {}
    for index, name in enumerate(WORLDS):
        bar.set_description(f"blaer2002 {name}")
        metrics[name], material[name] = run_world(
            name, jax.random.fold_in(key, index), settings, optics, superstructure, bar
        )
    bar.close()
    metrics["margin"] = settings["margin"]

    result = {}
    for name in WORLDS:
        for feature in FEATURES:
            row = _row(metrics[name]["table"], feature)
            result[f"{name}_{feature}_success"] = row["success"]
            result[f"{name}_{feature}_success_ci95"] = row["success_ci95"]
    headline = _row(metrics["outdoor"]["table"], "normalized")
    raw_outdoor = result["outdoor_raw_success"]
    result.update(
        candidate_set_hit_rate=headline["candidate_set_hit_rate"],
        candidate_set_hit_rate_ci95=headline["candidate_set_hit_rate_ci95"],
        candidate_set_mean_size=headline["candidate_set_mean_size"],
        outdoor_normalized_over_raw=(
            result["outdoor_normalized_success"] / raw_outdoor if raw_outdoor > 0 else None
        ),
        bins=settings["bins"],
        camera={
            **{k: v for k, v in settings["camera"].items() if k != "superstructure_wedges"},
            "superstructure_wedges": [list(w) for w in settings["camera"]["superstructure_wedges"]],
            "superstructure_pixels": int(superstructure.sum()),
        },
        paper={
            "indoor_raw_success": 0.78,
            "indoor_normalized_success": 0.80,
            "outdoor_raw_success": 0.34,
            "outdoor_normalized_success": 0.65,
            "candidate_set_hit_rate": 0.80,
            "candidate_set_mean_size": "2-3",
        },
        wall_time_s=sum(sum(metrics[name]["wall_time_s"].values()) for name in WORLDS),
        **metrics,
    )
    if "ablation" in metrics["outdoor"]:
        for feature in FEATURES:
            row = _row(metrics["outdoor"]["ablation"], feature, "l1", "no_change")
            result[f"outdoor_no_change_{feature}_success"] = row["success"]
    _plot(out.path("blaer2002.png"), metrics, material, optics)
    return result
