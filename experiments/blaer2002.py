"""``experiment=blaer2002``: topological localization by colour histograms of omni images.

A simulated reproduction of Blaer & Allen, "Topological mobile robot localization using
fast vision techniques" (ICRA 2002; ALGORITHMS.md section 2; papers/blaer2002/README.md).
Two worlds: **indoor** (:func:`jaxloc.sim.room_world`, rooms painted from ``wall_hues``
shared hues and, with ``uniform_decor``, decorated alike per hue; map and queries differ
by camera noise only) and **outdoor** (:func:`jaxloc.sim.building_world`, blocks of
coloured buildings; the queries are taken later, :func:`jaxloc.sim.random_revisit_views`:
the sun moved by ``sun_shift_deg``, a per-query exposure gain, colour cast and shadows of
``lighting_strength``, and with probability ``people_rate`` people hiding
``U(people_fraction)`` of the bearings). With ``ablation`` the same queries (same poses
and draws) are also matched with parts of the change off (``no_change``, ``sun_moved``,
``sun_gain_shadows``, ``sun_and_lighting``, ``full``); ``strength_sweep`` adds the full
change at other strengths. References and queries lie all over each region
(:func:`jaxloc.sim.sample_region_poses`). Each panorama becomes a masked 8-bit omni
image and gives raw and chromaticity R, G, B histograms
(:mod:`jaxloc.features.omni_colour`: mask inside the mirror, outside an inner circle
that outdoors hides the sky above ``inner_mask_elevation_deg``, off the
``superstructure_wedges``); a query's region is that of its nearest reference under the
summed L1 distance, its candidate set the regions within ``margin`` of the best
(:func:`jaxloc.sensors.localize_regions`); chi-square and Jeffrey divergence are extra rows.

``metrics.json``: ``{indoor,outdoor}_{raw,normalized}_success``, ``candidate_set_hit_rate``
and ``candidate_set_mean_size`` (outdoor, normalised, L1), their Wilson 95 % intervals
(``*_ci95``), and per world the ``table`` (a row per feature and distance; per-region
success and confusion matrix for L1), the ``ablation`` rows (L1), sizes, the
perturbations drawn and wall times. Plot ``blaer2002.png``.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import jax
import numpy as np
from omegaconf import MISSING, DictConfig

from experiments.common import Outputs
from experiments.config import (
    ConfigError,
    ExperimentConfig,
    Rule,
    key_path,
    register_experiment,
    rule,
)
from jaxloc import features, metrics, sim
from jaxloc.batching import map_batched, progress_bar
from jaxloc.sensors import (
    ReferenceDatabase,
    localize_regions,
    summed_chi_square_distance,
    summed_jeffrey_divergence,
    summed_l1_distance,
)
from jaxloc.vision import OmniCamera, panorama_to_omni_uint8, superstructure_bitmap

__all__ = ["Blaer2002Experiment", "blaer2002_experiment", "omni_features"]

WORLDS = ("indoor", "outdoor")
FEATURES = ("raw", "normalized")
DISTANCES = {
    "l1": summed_l1_distance,
    "chi_square": summed_chi_square_distance,
    "jeffrey": summed_jeffrey_divergence,
}
PAPER = {
    "indoor_raw_success": 0.78,
    "indoor_normalized_success": 0.80,
    "outdoor_raw_success": 0.34,
    "outdoor_normalized_success": 0.65,
    "candidate_set_hit_rate": 0.80,
    "candidate_set_mean_size": "2-3",
}


# ------------------------------------------------------------------ schema


@dataclass
class CameraConfig:
    """The omni camera: a square image with the mirror circle (``outer_radius``) inside
    it, the camera body as inner circle; ``superstructure_wedges``: ``[bearing_deg,
    width_deg]`` pairs in the robot frame."""

    image_size: int = rule(ge=1)
    outer_radius: float = rule(gt=0)
    body_radius: float = rule(ge=0)
    panorama_height: int = rule(ge=1)
    panorama_width: int = rule(ge=1)
    elevation_max_deg: float = rule(gt=0, le=89)
    elevation_min_deg: float = rule(gt=0, le=89)
    superstructure_wedges: list[list[float]] = MISSING

    @staticmethod
    def validate(cfg: DictConfig, path: str) -> None:
        if cfg.outer_radius > 0.5 * cfg.image_size:
            raise ConfigError(
                f"{key_path(path, 'outer_radius')} must be <= image_size / 2 = "
                f"{0.5 * cfg.image_size} (the mirror fits in the image), got {cfg.outer_radius}"
            )
        if cfg.body_radius >= cfg.outer_radius:
            raise ConfigError(
                f"{key_path(path, 'body_radius')} must be < outer_radius ({cfg.outer_radius}), "
                f"got {cfg.body_radius}"
            )
        for index, wedge in enumerate(cfg.superstructure_wedges):
            where = f"{key_path(path, 'superstructure_wedges')}[{index}]"
            if len(wedge) != 2:
                raise ConfigError(f"{where} must be [bearing_deg, width_deg], got {list(wedge)}")
            Rule(ge=-360, le=360).check(wedge[0], f"{where}[0] (bearing_deg)")
            Rule(gt=0, le=180).check(wedge[1], f"{where}[1] (width_deg)")


@dataclass
class WorldConfig:
    num_regions: int = rule(ge=2)
    regions_per_row: int = rule(ge=1)
    references_per_region: int = rule(ge=1)
    queries_per_region: int = rule(ge=1)
    clearance: float = rule(gt=0)
    noise_std: float = rule(ge=0, le=0.5)
    inner_mask_elevation_deg: float = rule()  # within the camera's elevations (see below)


@dataclass
class IndoorConfig(WorldConfig):
    wall_hues: int | None = rule(ge=1)
    uniform_decor: bool = MISSING

    @staticmethod
    def validate(cfg: DictConfig, path: str) -> None:
        if cfg.uniform_decor and cfg.wall_hues is None:
            raise ConfigError(
                f"{key_path(path, 'uniform_decor')} needs {key_path(path, 'wall_hues')} "
                "(the decor is shared per hue), got wall_hues null"
            )


@dataclass
class OutdoorConfig(WorldConfig):
    sun_shift_deg: float = rule(ge=-360, le=360)
    lighting_strength: float = rule(ge=0, le=4)
    num_shadows: int = rule(ge=0)
    people_rate: float = rule(ge=0, le=1)
    people_fraction: list[float] = rule(ge=0, le=1, length=2)

    @staticmethod
    def validate(cfg: DictConfig, path: str) -> None:
        low, high = cfg.people_fraction
        if high < low:
            raise ConfigError(
                f"{key_path(path, 'people_fraction')} must be [min, max] with min <= max, "
                f"got {[low, high]}"
            )


@dataclass
class Blaer2002Experiment(ExperimentConfig):
    """``experiment=blaer2002``: ``bins`` per band (8-bit levels at most), the candidate
    ``margin``, chunk sizes, the two worlds and the outdoor ablation and sweep."""

    camera: CameraConfig = MISSING
    bins: int = rule(ge=1, le=256)
    margin: float = rule(ge=0, le=10)
    render_batch_size: int = rule(ge=1)
    feature_batch_size: int = rule(ge=1)
    match_batch_size: int = rule(ge=1)
    indoor: IndoorConfig = MISSING
    outdoor: OutdoorConfig = MISSING
    ablation: bool = MISSING
    strength_sweep: list[float] = rule(ge=0, le=4)

    @staticmethod
    def validate(cfg: DictConfig, path: str) -> None:
        elevations = Rule(ge=-cfg.camera.elevation_min_deg, le=cfg.camera.elevation_max_deg)
        for name in WORLDS:
            where = key_path(path, f"{name}.inner_mask_elevation_deg")
            elevations.check(cfg[name].inner_mask_elevation_deg, where)


# ------------------------------------------------------------------ camera and images


def _cameras(camera):
    """The optics (panorama <-> omni image) and the ``[H, W]`` superstructure bitmap."""
    centre = 0.5 * (camera.image_size - 1)
    try:
        optics = OmniCamera.create(
            cx=centre,
            cy=centre,
            inner_radius=camera.body_radius,
            outer_radius=camera.outer_radius,
            image_height=camera.image_size,
            image_width=camera.image_size,
            panorama_height=camera.panorama_height,
            panorama_width=camera.panorama_width,
        )
    except ValueError as error:
        raise ConfigError(f"experiment.camera: {error}") from None
    wedges = [tuple(wedge) for wedge in camera.superstructure_wedges]
    return optics, superstructure_bitmap(optics, wedges)


def _inner_radius(camera, elevation_deg: float) -> float:
    """The inner mask circle that hides the elevations above ``elevation_deg``."""
    return features.elevation_radius(
        elevation_deg,
        camera.body_radius,
        camera.outer_radius,
        camera.elevation_max_deg,
        camera.elevation_min_deg,
    )


def _render(world, poses, exp):
    """Panoramas ``[P, H, W, 3]`` at poses ``[P, 3]``, ``render_batch_size`` at a time."""
    camera = exp.camera
    render = functools.partial(
        sim.render_panoramas,
        world,
        height=camera.panorama_height,
        width=camera.panorama_width,
        elevation_max_deg=camera.elevation_max_deg,
        elevation_min_deg=camera.elevation_min_deg,
    )
    return map_batched(
        render, poses, batch_size=exp.render_batch_size, method="loop", vectorized=True, jit=False
    )


_match = jax.jit(localize_regions, static_argnames=("distance", "batch_size"))
omni_features = features.omni_colour_features  # raw and chromaticity histograms [P, 3, bins]


# ------------------------------------------------------------------ the worlds


def _scene_and_poses(name: str, key_scene, key_refs, key_queries, world):
    """The world's scene and its reference and query poses (``[P, 3]``, with regions)."""
    try:
        if name == "indoor":
            scene = sim.room_world(
                key_scene,
                num_rooms=world.num_regions,
                rooms_per_row=world.regions_per_row,
                num_hues=world.wall_hues,
                uniform_decor=world.uniform_decor,
            )
        else:
            scene = sim.building_world(
                key_scene, num_regions=world.num_regions, regions_per_row=world.regions_per_row
            )
    except ValueError as error:
        raise ConfigError(f"experiment.{name}: {error}") from None
    try:
        references = sim.sample_region_poses(
            key_refs, scene, world.references_per_region, world.clearance
        )
        queries = sim.sample_region_poses(
            key_queries, scene, world.queries_per_region, world.clearance
        )
    except ValueError as error:
        raise ConfigError(f"experiment.{name}.clearance: {error}") from None
    return scene, references, queries


def _outdoor_conditions(world, ablation: bool, strengths) -> dict:
    """The query conditions: the configured one ("full"); for the ablation the same with
    parts switched off; for the sweep the same with other lighting strengths. All use the
    same query poses and random draws (paired comparisons)."""
    full = {
        "sun_shift_deg": world.sun_shift_deg,
        "lighting_strength": world.lighting_strength,
        "colour_cast": True,
        "people_rate": world.people_rate,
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


def _queries(name: str, key, scene, poses, exp, condition: dict, cache: dict):
    """Query images under ``condition``, what was drawn, and the hidden bearing fractions."""
    world = exp[name]
    if name == "indoor":
        images = _render(scene.world, poses, exp)
        images = sim.noisy_views(key, images, world.noise_std, exp.render_batch_size)
        return images, condition, np.zeros(poses.shape[0])
    shift = condition["sun_shift_deg"]
    if shift not in cache:
        cache[shift] = _render(sim.turn_sun(scene.world, shift), poses, exp)
    views = sim.random_revisit_views(
        key,
        cache[shift],
        condition["lighting_strength"],
        condition["colour_cast"],
        condition["people_rate"],
        tuple(world.people_fraction),
        world.noise_std,
        world.num_shadows,
        exp.render_batch_size,
    )
    drawn = {
        **condition,
        "noise_std": world.noise_std,
        "num_shadows": world.num_shadows if condition["lighting_strength"] > 0 else 0,
        "people_fraction": list(world.people_fraction),
        **sim.revisit_summary(views),
    }
    return views.image, drawn, np.asarray(views.hidden_fraction)


def _match_rows(databases, query_features, query_regions, exp, distances, condition):
    """One row per feature and distance: success, interval, candidate-set statistics, and
    for L1 the per-region success and the confusion matrix."""
    rows = []
    for index, feature in enumerate(FEATURES):
        database = databases[feature]
        for label in distances:
            estimate = _match(
                query_features[index],
                database,
                distance=DISTANCES[label],
                margin=exp.margin,
                batch_size=exp.match_batch_size,
            )
            predicted = np.asarray(estimate.region)
            row = {"condition": condition, "feature": feature, "distance": label}
            row |= metrics.region_success_summary(
                predicted, estimate.candidates, query_regions, database.num_regions
            )
            if label == "l1":
                row["per_region_success"] = metrics.per_class_success(
                    query_regions, predicted, database.num_regions
                )
                confusion = metrics.confusion_matrix(query_regions, predicted, database.num_regions)
                row["confusion"] = confusion.tolist()
            rows.append(row)
    return rows


def _row(rows, feature: str, distance: str = "l1", condition: str | None = None) -> dict:
    for row in rows:
        if row["feature"] == feature and row["distance"] == distance:
            if condition is None or row["condition"] == condition:
                return row
    raise KeyError((feature, distance, condition))


def run_world(name: str, key, exp, optics, superstructure, bar):
    """Build one world, render and perturb its images, match: its metrics and plot material."""
    world, timings = exp[name], {}
    start = time.perf_counter()
    key_scene, key_refs, key_queries, key_ref_noise, key_changes = jax.random.split(key, 5)
    scene, (reference_poses, reference_regions), (query_poses, query_regions) = _scene_and_poses(
        name, key_scene, key_refs, key_queries, world
    )
    timings["world_s"] = time.perf_counter() - start
    bar.update()

    inner_radius = _inner_radius(exp.camera, world.inner_mask_elevation_deg)
    mask = features.omni_mask(optics, superstructure, inner_radius)
    if not mask.any():
        raise ConfigError("experiment.camera: the mask leaves no pixel to histogram")

    def histograms(images):
        found = features.omni_colour_features(
            images, optics, mask, exp.bins, exp.feature_batch_size
        )
        return jax.block_until_ready(found)

    start = time.perf_counter()
    references = _render(scene.world, reference_poses, exp)
    references = sim.noisy_views(key_ref_noise, references, world.noise_std, exp.render_batch_size)
    jax.block_until_ready(references)
    timings["render_s"] = time.perf_counter() - start
    start = time.perf_counter()
    reference_features = histograms(references)
    timings["features_s"] = time.perf_counter() - start
    if name == "indoor":
        main, conditions = "stable", {"stable": {"noise_std": world.noise_std}}
    else:
        main = "full"
        conditions = _outdoor_conditions(world, exp.ablation, exp.strength_sweep)
    # Query images are histogrammed condition by condition; only the main condition's
    # images are kept (for the plot).
    query_features, cache = {}, {}
    for label, condition in conditions.items():
        start = time.perf_counter()
        images, conditions[label], hidden = _queries(
            name, key_changes, scene, query_poses, exp, condition, cache
        )
        jax.block_until_ready(images)
        timings["render_s"] += time.perf_counter() - start
        start = time.perf_counter()
        query_features[label] = histograms(images)
        timings["features_s"] += time.perf_counter() - start
        if label == main:
            queries, main_hidden = images, hidden
    del cache
    bar.update(2)

    start = time.perf_counter()
    databases = {
        feature: ReferenceDatabase.create(
            reference_features[index], reference_regions, reference_poses, world.num_regions
        )
        for index, feature in enumerate(FEATURES)
    }
    table = _match_rows(databases, query_features[main], query_regions, exp, DISTANCES, main)
    ablation = []
    for label in (label for label in conditions if label != main):
        ablation += _match_rows(
            databases, query_features[label], query_regions, exp, ("l1",), label
        )
    if ablation:
        ablation += [row for row in table if row["distance"] == "l1"]
        tables = ("per_region_success", "confusion")
        ablation = [{k: v for k, v in row.items() if k not in tables} for row in ablation]
    timings["match_s"] = time.perf_counter() - start
    bar.update()

    result = {
        "num_regions": world.num_regions,
        "num_references": int(reference_poses.shape[0]),
        "num_queries": int(query_poses.shape[0]),
        "references_per_region": world.references_per_region,
        "queries_per_region": world.queries_per_region,
        "clearance_m": world.clearance,
        "mask_pixels": int(mask.sum()),
        "inner_mask_radius_px": inner_radius,
        "inner_mask_elevation_deg": world.inner_mask_elevation_deg,
        "perturbation": conditions[main],
        "table": table,
        "wall_time_s": timings,
    }
    if ablation:
        result["ablation"] = ablation
        result["ablation_perturbations"] = [{"condition": c, **conditions[c]} for c in conditions]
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
    return result, material


# ------------------------------------------------------------------ plot

_CONDITION_LABELS = {
    "no_change": "no change",
    "sun_moved": "sun moved",
    "sun_gain_shadows": "+ gain,\nshadows",
    "sun_and_lighting": "+ colour\ncast",
    "full": "+ people\n(full)",
}


def _plot(path: str, result: dict, material: dict, optics: OmniCamera) -> None:
    """Success bars (L1, indoor and the outdoor conditions), an outdoor reference / query
    pair with its raw and normalised histograms, and the outdoor candidate-set sizes."""
    from jaxloc import plotting  # noqa: I001 (sets the Agg backend first)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(16, 9.5))
    outdoor_rows = result["outdoor"].get("ablation") or result["outdoor"]["table"]
    present = {row["condition"] for row in outdoor_rows}
    groups = [("indoor", result["indoor"]["table"], "stable")] + [
        (f"outdoor\n{label}", outdoor_rows, c)
        for c, label in _CONDITION_LABELS.items()
        if c in present
    ]
    series = {}
    for feature, colour in zip(FEATURES, ("tab:gray", "tab:blue"), strict=True):
        rows = [_row(rows, feature, "l1", condition) for _, rows, condition in groups]
        series[feature] = ([r["success"] for r in rows], [r["success_ci95"] for r in rows], colour)
    chance = ", ".join(f"{1 / result[n]['num_regions']:.0%} {n}" for n in WORLDS)
    plotting.success_bars(
        axes[0, 0],
        [label for label, _, _ in groups],
        series,
        reference={0: (0.78, 0.80), len(groups) - 1: (0.34, 0.65)},
        ylabel="queries in the right region (95 % Wilson CI)",
        title=f"success, L1 (dashed: the paper; chance {chance})",
    )

    outdoor = material["outdoor"]
    with_people = np.flatnonzero(outdoor["hidden"] > 0)
    query = int(with_people[0]) if with_people.size else 0
    region = int(outdoor["query_regions"][query])
    same = np.flatnonzero(outdoor["reference_regions"] == region)
    gaps = np.linalg.norm(
        outdoor["reference_poses"][same, :2] - outdoor["query_poses"][query, :2], axis=1
    )
    reference = int(same[np.argmin(gaps)])
    for axis, panorama, title in (
        (axes[0, 1], outdoor["references"][reference], f"outdoor reference {reference}"),
        (axes[0, 2], outdoor["queries"][query], f"query {query}, {gaps.min():.1f} m away"),
    ):
        image = panorama_to_omni_uint8(panorama, optics)
        title = f"{title} (region {region}; grey = masked)"
        plotting.show_masked_image(axis, image, outdoor["mask"], title)
    for index, (feature, axis) in enumerate(zip(FEATURES, axes[1, :2], strict=True)):
        pair = {
            "reference": (outdoor["reference_features"][index][reference], 0.35),
            "query": (outdoor["query_features"][index][query], 1.0),
        }
        xlabel = "bin" + (" (chromaticity x 256)" if feature == "normalized" else "")
        title = f"{feature} R, G, B histograms of the pair (faint: reference)"
        plotting.band_histograms(axis, pair, xlabel, title)

    axis, headline = axes[1, 2], _row(result["outdoor"]["table"], "normalized")
    counts = np.asarray(headline["candidate_set_size_counts"])
    axis.bar(np.arange(counts.size), counts / counts.sum(), color="tab:blue")
    num_regions = result["outdoor"]["num_regions"]
    axis.set_xlabel(f"regions within {result['margin']:.0%} of the best (of {num_regions})")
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
    exp = cfg.experiment
    optics, superstructure = _cameras(exp.camera)
    key = jax.random.key(cfg.seed)
    bar = progress_bar(4 * len(WORLDS), "blaer2002", bool(cfg.progress))
    worlds, material = {}, {}
    for index, name in enumerate(WORLDS):
        bar.set_postfix(world=name)
        worlds[name], material[name] = run_world(
            name, jax.random.fold_in(key, index), exp, optics, superstructure, bar
        )
    bar.close()
    worlds["margin"] = exp.margin

    result = {}
    for name in WORLDS:
        for feature in FEATURES:
            row = _row(worlds[name]["table"], feature)
            result[f"{name}_{feature}_success"] = row["success"]
            result[f"{name}_{feature}_success_ci95"] = row["success_ci95"]
    headline = _row(worlds["outdoor"]["table"], "normalized")
    raw_outdoor = result["outdoor_raw_success"]
    camera = {key: exp.camera[key] for key in exp.camera if key != "superstructure_wedges"}
    result.update(
        candidate_set_hit_rate=headline["candidate_set_hit_rate"],
        candidate_set_hit_rate_ci95=headline["candidate_set_hit_rate_ci95"],
        candidate_set_mean_size=headline["candidate_set_mean_size"],
        outdoor_normalized_over_raw=(
            result["outdoor_normalized_success"] / raw_outdoor if raw_outdoor > 0 else None
        ),
        bins=exp.bins,
        camera={
            **camera,
            "superstructure_wedges": [list(wedge) for wedge in exp.camera.superstructure_wedges],
            "superstructure_pixels": int(superstructure.sum()),
        },
        paper=PAPER,
        wall_time_s=sum(sum(worlds[name]["wall_time_s"].values()) for name in WORLDS),
        **worlds,
    )
    if "ablation" in worlds["outdoor"]:
        for feature in FEATURES:
            row = _row(worlds["outdoor"]["ablation"], feature, "l1", "no_change")
            result[f"outdoor_no_change_{feature}_success"] = row["success"]
    _plot(out.path("blaer2002.png"), worlds, material, optics)
    return result


register_experiment("blaer2002", Blaer2002Experiment, blaer2002_experiment)
