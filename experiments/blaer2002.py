"""``experiment=blaer2002``: topological localization by colour histograms of omni images.

A simulated reproduction of Blaer & Allen, "Topological mobile robot localization using
fast vision techniques" (ICRA 2002): rooms indoors (camera noise
only between map and queries) and a campus outdoors (queries seen again under a
:class:`jaxloc.sim.RevisitChange`, and under its parts for the ``ablation``), raw and
chromaticity R, G, B histograms of masked omni images, each query answered with the
region of its nearest reference (L1, chi-square, Jeffrey). Setup, numbers and discussion:
papers/blaer2002/README.md. Run ``python -m experiments.run experiment=blaer2002``.

``metrics.json``: ``{indoor,outdoor}_{raw,normalized}_success``, ``candidate_set_hit_rate``
and ``candidate_set_mean_size`` (outdoor, normalised, L1), their Wilson 95 % intervals
(``*_ci95``), and per world the ``table`` (a row per feature and distance; per-region
success and confusion matrix for L1, its worst and best region and the region answered
most often), the ``ablation`` rows (L1), ``by_condition`` (every row keyed
``[condition][feature][distance]``, e.g. ``outdoor.by_condition.full.normalized.l1.success``),
sizes, the perturbations drawn and wall times. Plot ``blaer2002.png``.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import numpy as np
from omegaconf import MISSING, DictConfig, OmegaConf

from experiments.common import Outputs
from experiments.config import (
    ConfigError,
    ExperimentConfig,
    Rule,
    config_errors,
    key_path,
    register_experiment,
    require,
    rule,
)
from jaxloc import features, metrics, sensors, sim
from jaxloc.batching import Stages, progress_bar

__all__ = ["Blaer2002Experiment", "blaer2002_experiment", "omni_features"]

WORLDS = ("indoor", "outdoor")
FEATURES = ("raw", "normalized")
DISTANCES = {
    "l1": sensors.summed_l1_distance,
    "chi_square": sensors.summed_chi_square_distance,
    "jeffrey": sensors.summed_jeffrey_divergence,
}
CANDIDATE_SET = ("candidate_set_hit_rate", "candidate_set_hit_rate_ci95", "candidate_set_mean_size")
PAPER = {
    "indoor_raw_success": 0.78,
    "indoor_normalized_success": 0.80,
    "outdoor_raw_success": 0.34,
    "outdoor_normalized_success": 0.65,
    "candidate_set_hit_rate": 0.80,
    "candidate_set_mean_size": "2-3",
}
omni_features = features.omni_colour_features  # raw and chromaticity histograms [P, 3, bins]

# ------------------------------------------------------------------ schema


@dataclass
class CameraConfig:
    """The omni camera: a square image with the mirror circle (``outer_radius``) inside
    it, the camera body as inner circle; ``superstructure_wedges``: ``[bearing_deg,
    width_deg]`` pairs in the robot frame (:meth:`jaxloc.sim.OmniRig.create` checks them)."""

    image_size: int = rule(ge=1)
    outer_radius: float = rule(gt=0)
    body_radius: float = rule(ge=0)
    panorama_height: int = rule(ge=1)
    panorama_width: int = rule(ge=1)
    elevation_max_deg: float = rule(gt=0, le=89)
    elevation_min_deg: float = rule(gt=0, le=89)
    superstructure_wedges: list[list[float]] = MISSING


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
    uniform_decor: bool = MISSING  # needs wall_hues (sim.room_world checks)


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
        require(low <= high, path, "people_fraction", "[min, max] with min <= max", [low, high])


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


# ------------------------------------------------------------------ one world


def _scene_and_poses(name: str, key_scene, key_refs, key_queries, world):
    """The world's scene and its reference and query poses (``[P, 3]``, with regions)."""
    with config_errors(f"experiment.{name}"):
        if name == "indoor":
            scene = sim.room_world(
                key_scene, num_rooms=world.num_regions, rooms_per_row=world.regions_per_row,
                num_hues=world.wall_hues, uniform_decor=world.uniform_decor,
            )  # fmt: skip
        else:
            scene = sim.building_world(
                key_scene, num_regions=world.num_regions, regions_per_row=world.regions_per_row
            )
    per_region, clearance = world.references_per_region, world.clearance
    with config_errors(f"experiment.{name}.clearance"):
        references = sim.sample_region_poses(key_refs, scene, per_region, clearance)
        queries = sim.sample_region_poses(key_queries, scene, world.queries_per_region, clearance)
    return scene, references, queries


def _query_views(name: str, key, scene, poses, exp, rig):
    """``(condition, images, what was drawn, hidden bearing fractions)`` per query
    condition: indoors ``stable`` (camera noise only); outdoors the ``full`` revisit
    change and, for the ablation and the sweep, its parts and other strengths."""
    world = exp[name]
    if name == "indoor":
        images = rig.noisy_views(key, scene.world, poses, world.noise_std, exp.render_batch_size)
        images = jax.block_until_ready(images)
        yield "stable", images, {"noise_std": world.noise_std}, np.zeros(poses.shape[0])
        return
    full = sim.RevisitChange(world.sun_shift_deg, world.lighting_strength, True, world.people_rate)
    changes = sim.revisit_ablation(full, exp.ablation, exp.strength_sweep)
    for label, views, drawn in rig.revisit_views(
        key, scene.world, poses, changes, world.people_fraction, world.noise_std,
        world.num_shadows, exp.render_batch_size,
    ):  # fmt: skip
        yield label, jax.block_until_ready(views.image), drawn, np.asarray(views.hidden_fraction)


def _row(rows, feature: str, **fields) -> dict:  # the L1 row of a feature, unless told
    return metrics.find_row(rows, feature=feature, **({"distance": "l1"} | fields))


def run_world(name: str, key, exp, rig, bar):
    """Build one world, render and perturb its images, match: its metrics and plot material."""
    world, timed = exp[name], Stages(bar)
    key_scene, key_refs, key_queries, key_ref_noise, key_changes = jax.random.split(key, 5)
    with timed("world_s"):
        scene, (reference_poses, reference_regions), (query_poses, query_regions) = (
            _scene_and_poses(name, key_scene, key_refs, key_queries, world)
        )

    mask = rig.mask(world.inner_mask_elevation_deg)
    if not mask.any():
        raise ConfigError("experiment.camera: the mask leaves no pixel to histogram")

    def histograms(images):  # raw and chromaticity, [P, 3, bins] each
        with timed("features_s", ticks=0):
            found = omni_features(images, rig.camera, mask, exp.bins, exp.feature_batch_size)
            return dict(zip(FEATURES, jax.block_until_ready(found), strict=True))

    with timed("render_s", ticks=0):
        references = rig.noisy_views(
            key_ref_noise, scene.world, reference_poses, world.noise_std, exp.render_batch_size
        )
        jax.block_until_ready(references)
    reference_features = histograms(references)
    # Query images are histogrammed condition by condition; only the main condition's
    # images are kept (for the plot).
    main = "stable" if name == "indoor" else "full"
    query_features, conditions = {}, {}
    views = _query_views(name, key_changes, scene, query_poses, exp, rig)
    for label, images, drawn, hidden in timed.iterate("render_s", views):
        conditions[label], query_features[label] = drawn, histograms(images)
        if label == main:
            queries, main_hidden = images, hidden
    bar.update(2)

    with timed("match_s"):
        databases = {
            feature: sensors.ReferenceDatabase.create(
                reference_features[feature], reference_regions, reference_poses, world.num_regions
            )
            for feature in FEATURES
        }
        # Every distance for the main condition, L1 alone for the ablation's others.
        tables = sensors.region_recognition_ablation(
            query_features, databases, query_regions, DISTANCES, main, exp.margin,
            exp.match_batch_size,
        )  # fmt: skip
        by_condition = metrics.rows_by_key(
            [row for rows in tables.values() for row in rows],
            ("condition", "feature", "distance"),
            drop=("per_region_success", "confusion", "candidate_set_size_counts"),
        )
        table, ablation = tables[main], metrics.ablation_rows(tables, main)

    result = {
        "num_regions": world.num_regions,
        "num_references": int(reference_poses.shape[0]),
        "num_queries": int(query_poses.shape[0]),
        "references_per_region": world.references_per_region,
        "queries_per_region": world.queries_per_region,
        "clearance_m": world.clearance,
        "mask_pixels": int(mask.sum()),
        "inner_mask_radius_px": rig.inner_radius(world.inner_mask_elevation_deg),
        "inner_mask_elevation_deg": world.inner_mask_elevation_deg,
        "perturbation": conditions[main],
        "table": table,
        "by_condition": by_condition,
        "wall_time_s": timed.times,
    }
    if ablation:
        result["ablation"] = ablation
        result["ablation_perturbations"] = [{"condition": c, **conditions[c]} for c in conditions]
    # The figure's pair: the first query with people (else query 0) and the nearest
    # reference of its region, with their histograms.
    query = int(np.argmax(main_hidden > 0))
    region = int(query_regions[query])
    reference, gap = sim.nearest_reference(
        reference_poses, reference_regions, query_poses[query], region
    )
    pair = {f: (reference_features[f][reference], query_features[main][f][query]) for f in FEATURES}
    captions = (f"{name} reference {reference}", f"query {query}, {gap:.1f} m away")
    return result, (mask, (references[reference], queries[query]), pair, captions, region)


# ------------------------------------------------------------------ plot


def _plot(path: str, result: dict, material: dict, camera) -> None:
    """Success bars (L1, indoor and the outdoor conditions), an outdoor reference / query
    pair with its raw and normalised histograms, and the outdoor candidate-set sizes."""
    from jaxloc import plotting

    mask, *pair = material["outdoor"]
    xlabels = {"normalized": "bin (chromaticity x 256)"}
    images, histograms = plotting.region_pair_panels(camera, *pair, xlabels)

    outdoor = result["outdoor"].get("ablation") or result["outdoor"]["table"]
    labels = {key: f"outdoor\n{label}" for key, label in plotting.REVISIT_CONDITION_LABELS.items()}
    groups = plotting.region_success_groups(
        result["indoor"]["table"], {"stable": "indoor"}, FEATURES
    ) | plotting.region_success_groups(outdoor, labels, FEATURES)
    chance = ", ".join(f"{1 / result[n]['num_regions']:.0%} {n}" for n in WORLDS)
    plotting.plot_region_recognition(
        path,
        groups,
        images,
        mask,
        histograms,
        _row(result["outdoor"]["table"], "normalized"),
        result["margin"],
        reference={
            index: tuple(PAPER[f"{world}_{feature}_success"] for feature in FEATURES)
            for index, world in ((0, "indoor"), (len(groups) - 1, "outdoor"))
        },
        success_title=f"success, L1 (dashed: the paper; chance {chance})",
        candidate_title="candidate sets (normalised, L1)",
        title="Blaer & Allen 2002 in simulation: colour-histogram topological localization",
    )


# ------------------------------------------------------------------ the experiment


def blaer2002_experiment(cfg: DictConfig, out: Outputs) -> dict:
    exp = cfg.experiment
    with config_errors("experiment.camera"):
        rig = sim.OmniRig.create(**OmegaConf.to_container(exp.camera))
    key = jax.random.key(cfg.seed)
    bar = progress_bar(4 * len(WORLDS), "blaer2002", bool(cfg.progress))
    worlds, material = {}, {}
    for index, name in enumerate(WORLDS):
        bar.set_postfix(world=name)
        worlds[name], material[name] = run_world(
            name, jax.random.fold_in(key, index), exp, rig, bar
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
    result |= {field: headline[field] for field in CANDIDATE_SET}
    raw_outdoor = result["outdoor_raw_success"]
    result.update(
        outdoor_normalized_over_raw=(
            result["outdoor_normalized_success"] / raw_outdoor if raw_outdoor > 0 else None
        ),
        bins=exp.bins,
        camera={
            **OmegaConf.to_container(exp.camera),
            "superstructure_pixels": int(rig.superstructure.sum()),
        },
        paper=PAPER,
        wall_time_s=sum(sum(worlds[name]["wall_time_s"].values()) for name in WORLDS),
        **worlds,
    )
    if "ablation" in worlds["outdoor"]:
        for feature in FEATURES:
            row = _row(worlds["outdoor"]["ablation"], feature, condition="no_change")
            result[f"outdoor_no_change_{feature}_success"] = row["success"]
    _plot(out.path("blaer2002.png"), worlds, material, rig.camera)
    return result


register_experiment("blaer2002", Blaer2002Experiment, blaer2002_experiment)
