"""Judging a calibration: readable beam-model values, recovery errors against known
values, and pose tracking with several parameter sets in one compiled program.

* :func:`beam_parameters`: a :class:`~jaxloc.sensors.BeamModel`'s constrained values
  (the four mixture weights of Prob. Rob. eq. 6.12, ``sigma_hit``, ``lambda_short``);
* :func:`recovery_errors`: per parameter, ``|learned - true|`` (absolute) or
  ``|learned - true| / |true|`` (relative); :func:`beam_recovery` applies it to two
  beam models (weights absolute, scales relative) against tolerances;
* :func:`track_parameter_sets`: ``M`` parameter sets of one sensor model tracking the
  same run from the same ``S`` seeds (a paired comparison), ``vmap`` over models and
  seeds, compiled once per configuration.

Example:
    >>> from jaxloc.sensors import BeamModel
    >>> true_beam = BeamModel.create(sigma_hit=0.1, lambda_short=0.5)
    >>> fitted = BeamModel.create(sigma_hit=0.11, lambda_short=0.5)
    >>> errors = recovery_errors(beam_parameters(fitted), beam_parameters(true_beam),
    ...                          relative=("sigma_hit", "lambda_short"))
    >>> round(errors["sigma_hit"], 3), round(errors["z_hit"], 3)    # 10 % off; weights equal
    (0.1, 0.0)
    >>> from jaxloc import maps, sim
    >>> from jaxloc.motion import OdometryMotionModel
    >>> from jaxloc.sensors import LaserScan, LikelihoodFieldModel
    >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                    # a 10 x 4 m room
    >>> start, step = jnp.array([2.0, 2.0, 0.0]), jnp.array([0.2, 0.0, 0.0])
    >>> truth = start[None] + step[None] * jnp.arange(1.0, 7.0)[:, None]  # [T, 3], each step
    >>> angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 19)
    >>> ranges = maps.raycast(grid, truth, angles, 8.0)              # [T, 19], noise-free
    >>> scans = LaserScan(ranges, jnp.broadcast_to(angles, ranges.shape), ranges < 8.0)
    >>> increments = jnp.tile(step, (6, 1))                          # odometry [T, 3]
    >>> fields = [LikelihoodFieldModel.create(sigma=s, max_range=8.0) for s in (0.5, 0.1)]
    >>> keys = jax.random.split(jax.random.key(0), 3)                # S = 3 seeds
    >>> estimates = track_parameter_sets(keys, OdometryMotionModel.create(), fields, start,
    ...                                  (0.1, 0.1, 0.05), 200, increments, scans, grid)
    >>> estimates.shape                                              # [M, S, T, 3]
    (2, 3, 6, 3)
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc.batching import merge_static, split_static
from jaxloc.filters import gaussian_pose_particles, particle_filter, run

__all__ = [
    "BEAM_SCALES",
    "BEAM_WEIGHTS",
    "BeamRecovery",
    "beam_parameters",
    "beam_recovery",
    "recovery_errors",
    "track_parameter_sets",
]

BEAM_WEIGHTS = ("z_hit", "z_short", "z_max", "z_rand")


def beam_parameters(model) -> dict[str, float]:
    """The readable values of a :class:`~jaxloc.sensors.BeamModel`: ``z_hit``,
    ``z_short``, ``z_max``, ``z_rand`` (summing to 1), ``sigma_hit`` (m) and
    ``lambda_short`` (1/m), as Python floats."""
    weights = np.asarray(model.weights, np.float64)
    values = {name: float(w) for name, w in zip(BEAM_WEIGHTS, weights, strict=True)}
    values.update(sigma_hit=float(model.sigma_hit), lambda_short=float(model.lambda_short))
    return values


def recovery_errors(
    learned: Mapping[str, float], true: Mapping[str, float], relative: Sequence[str] = ()
) -> dict[str, float]:
    """Per key of ``true``: ``|learned - true| / |true|`` for the keys in ``relative``,
    ``|learned - true|`` for the others (e.g. mixture weights, already on ``[0, 1]``).

    Raises:
        ValueError: a key of ``true`` or of ``relative`` missing from ``learned``, or a
            relative error against a true value of 0.
    """
    missing = sorted((set(true) | set(relative)) - set(learned))
    if missing:
        raise ValueError(f"learned has no value for {missing[0]!r}; it has {sorted(learned)}")
    errors = {}
    for name, value in true.items():
        error = abs(learned[name] - value)
        if name in relative:
            if value == 0:
                raise ValueError(f"relative error of {name!r} against a true value of 0")
            error /= abs(value)
        errors[name] = error
    return errors


BEAM_SCALES = ("sigma_hit", "lambda_short")


class BeamRecovery(NamedTuple):
    """How close a fitted beam model came to the true one (:func:`beam_recovery`)."""

    errors: dict[str, float]  # per parameter: absolute for the weights, relative for scales
    max_scale_error: float  # the worst relative error of sigma_hit and lambda_short
    max_weight_error: float  # the worst absolute error of the four mixture weights
    recovered: bool  # both within their tolerances


def beam_recovery(learned, true, scale_tolerance: float, weight_tolerance: float) -> BeamRecovery:
    """Recovery of a :class:`~jaxloc.sensors.BeamModel`'s values from data drawn by ``true``.

    The mixture weights are compared by absolute error (they live on ``[0, 1]``), the
    scales ``sigma_hit`` and ``lambda_short`` by relative error
    (:func:`recovery_errors` of :func:`beam_parameters`); the model counts as
    recovered when every scale is within ``scale_tolerance`` and every weight within
    ``weight_tolerance``.

    Example:
        >>> from jaxloc.sensors import BeamModel
        >>> true_beam = BeamModel.create(z_hit=0.7, z_short=0.15, z_max=0.05, z_rand=0.1,
        ...                              sigma_hit=0.1, lambda_short=0.5)
        >>> fitted = BeamModel.create(z_hit=0.702, z_short=0.148, z_max=0.05, z_rand=0.1,
        ...                           sigma_hit=0.103, lambda_short=0.52)
        >>> recovery = beam_recovery(fitted, true_beam, 0.05, 0.01)   # 5 %, 0.01
        >>> recovery.recovered, round(recovery.max_scale_error, 3)    # lambda_short: 4 %
        (True, 0.04)
    """
    errors = recovery_errors(beam_parameters(learned), beam_parameters(true), BEAM_SCALES)
    scales = max(errors[name] for name in BEAM_SCALES)
    weights = max(errors[name] for name in BEAM_WEIGHTS)
    recovered = all(errors[name] <= scale_tolerance for name in BEAM_SCALES) and all(
        errors[name] <= weight_tolerance for name in BEAM_WEIGHTS
    )
    return BeamRecovery(errors, scales, weights, bool(recovered))


def _track(motion, sensors, keys, start_pose, controls, observations, world, settings):
    std, num_particles, resampler, ess_threshold = settings

    def one(sensor, seed_key):
        pf = particle_filter(motion, sensor, resampler, ess_threshold)
        particles = gaussian_pose_particles(seed_key, start_pose, num_particles, std)
        _, infos, _ = run(pf, seed_key, pf.init(seed_key, particles), controls, observations, world)
        return infos.mean

    return jax.vmap(jax.vmap(one, in_axes=(None, 0)), in_axes=(0, None))(sensors, keys)


@functools.partial(jax.jit, static_argnums=0)
def _track_jit(static, arrays):
    return _track(*merge_static(arrays, static))


def track_parameter_sets(
    keys: PRNGKeyArray,
    motion: Any,
    sensors: Sequence[Any],
    start_pose: Float[Array, "3"],
    init_std: Sequence[float],
    num_particles: int,
    controls: Any,
    observations: Any,
    world: Any = None,
    resampler: str = "systematic",
    ess_threshold: float = 0.5,
) -> Float[Array, "M S T 3"]:
    """Pose tracking with each of ``M`` parameter sets of one sensor model, from ``S`` seeds.

    The sensors are stacked into one batched pytree and the whole filter
    (:func:`~jaxloc.filters.particle_filter` + :func:`~jaxloc.filters.run`) is
    vmapped over them and over the seeds: every model sees the same seeds, so
    differences between models are not resampling noise. Seed ``s`` starts from
    :func:`~jaxloc.filters.gaussian_pose_particles` ``(keys[s], start_pose, num_particles,
    init_std)`` and filters with ``keys[s]``. Everything with arrays (models, keys,
    inputs, world) is an argument of one program compiled per configuration (shapes,
    sizes, resampler, the models' static fields).

    Args:
        keys: ``[S]`` seed keys.
        motion: the motion model, shared by every run.
        sensors: ``M`` sensor models of one type and static configuration.
        start_pose: ``[3]`` the true start pose.
        init_std: ``[3]`` spread of the initial particles (m, m, rad).
        num_particles: particles per run.
        controls, observations: pytrees with a leading time axis ``T``.
        world: the map, passed to the sensor model.
        resampler, ess_threshold: as for :func:`~jaxloc.filters.particle_filter`.

    Returns:
        The filter's mean estimates ``[M, S, T, 3]``.
    """
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *sensors)
    settings = (tuple(float(s) for s in init_std), int(num_particles), resampler, ess_threshold)
    arrays, static = split_static(
        (motion, stacked, keys, start_pose, controls, observations, world, settings)
    )
    return _track_jit(static, arrays)
