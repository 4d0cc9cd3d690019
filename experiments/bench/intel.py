"""The real inputs of the laser benchmarks: the intel occupancy map (with its distance
field) and the corrected intel CARMEN log, and the seeded scans, particle sets and MCL
inputs built from them. Shared by :mod:`experiments.bench.mcl` and
:mod:`experiments.bench.calibration`, which also share their sizes (:class:`Sizes`).

The data are read from ``../shared/data/carmen`` beside the checkout.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from jaxloc import maps
from jaxloc.io import load_carmen
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import LaserScan, LikelihoodFieldModel, select_beams

PROJECT_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
MAP_PATH = os.path.join(PROJECT_ROOT, "..", "shared", "data", "carmen", "maps", "intel.yaml")
LOG_PATH = os.path.join(PROJECT_ROOT, "..", "shared", "data", "carmen", "intel-corrected.log.gz")


@dataclasses.dataclass(frozen=True)
class Sizes:
    """Sizes of the laser benchmarks: particles and beams of each sensor-model benchmark,
    the MCL run (particles, beams, steps), the resampled weights, repetitions and warm-up
    runs; ``diagnostics`` adds measurements (ray casting alone, the full step per PRNG,
    50,000 calibration beams instead of 5,000)."""

    lf_particles: int = 4000
    lf_beams: int = 180
    beam_particles: int = 1000
    beam_beams: int = 60
    beam_max_range: float = 30.0
    mcl_particles: int = 2000
    mcl_beams: int = 60
    mcl_steps: int = 200
    resample_size: int = 1_000_000
    repetitions: int = 7
    warmup: int = 2
    diagnostics: bool = True


FULL = Sizes()
QUICK = Sizes(
    lf_particles=500,
    beam_particles=100,
    mcl_particles=500,
    mcl_steps=20,
    resample_size=20_000,
    repetitions=7,
    warmup=1,
    diagnostics=False,
)


def load_inputs():
    """``(grid, log)``: the intel map (with its distance field) and log."""
    grid = maps.OccupancyGrid.from_ros_yaml(MAP_PATH)
    log = load_carmen(LOG_PATH)
    return grid, log


_LOADED: dict[str, tuple] = {}


def cached_inputs(say: Callable[[str], None]):
    """:func:`load_inputs`, read once per process (the areas of one run share it)."""
    if "intel" not in _LOADED:
        start = time.perf_counter()
        _LOADED["intel"] = load_inputs()
        grid, log = _LOADED["intel"]
        say(
            f"loaded intel map {grid.shape} and log {log.ranges.shape} in "
            f"{time.perf_counter() - start:.1f} s"
        )
    return _LOADED["intel"]


def scan_of(log, index: int, num_beams: int, max_range: float, keep_no_return: bool) -> LaserScan:
    """Scan ``index`` of the log through :func:`select_beams` (as float32 arrays)."""
    return select_beams(
        jnp.asarray(log.ranges[index]),
        jnp.asarray(log.beam_angles),
        num_beams,
        min_range=0.0,
        max_range=max_range,
        keep_no_return=keep_no_return,
    )


def scans_of(log, start: int, count: int, num_beams: int, max_range: float) -> LaserScan:
    """Scans ``start .. start + count - 1`` stacked on a leading time axis."""
    angles = jnp.asarray(log.beam_angles)
    select = jax.vmap(lambda r: select_beams(r, angles, num_beams, 0.0, max_range, False))
    return select(jnp.asarray(log.ranges[start : start + count]))


def particles_around(pose, num: int, seed: int, spread=(0.3, 0.3, 0.1)) -> np.ndarray:
    """``num`` float32 poses Gaussian around ``pose`` (seeded)."""
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((num, 3)) * np.asarray(spread)[None, :]
    particles = np.asarray(pose, np.float64)[None, :] + noise
    particles[:, 2] = np.arctan2(np.sin(particles[:, 2]), np.cos(particles[:, 2]))
    return particles.astype(np.float32)


def scan_to_numpy(scan: LaserScan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ranges, beam_angles, mask)`` of a scan as NumPy arrays (float32, float32, bool)."""
    return (
        np.asarray(scan.ranges, np.float32),
        np.asarray(scan.beam_angles, np.float32),
        np.asarray(scan.mask),
    )


def mcl_inputs(log, sizes: Sizes, start: int = 1):
    """``(motion, likelihood_field, controls [T, 3], scans [T], particles [N, 3])`` of the
    MCL benchmark: default odometry motion model, likelihood field (``max_range`` 30 m),
    ``T = sizes.mcl_steps`` odometry increments and scans from index ``start``, and
    ``sizes.mcl_particles`` particles around the pose before them."""
    motion = OdometryMotionModel.create()
    lf = LikelihoodFieldModel.create(max_range=30.0)
    steps = sizes.mcl_steps
    controls = jnp.asarray(log.odometry_increments[start : start + steps])
    scans = scans_of(log, start, steps, sizes.mcl_beams, lf.max_range)
    particles = particles_around(log.poses[start - 1], sizes.mcl_particles, seed=3)
    return motion, lf, controls, scans, particles
