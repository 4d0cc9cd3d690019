"""Learning a sensor model on drives with known poses: two losses, a fit, held-out scores.

A batch of ``B`` drives of ``T`` steps (controls, observations, true poses) is enough to
learn a sensor model's parameters (a likelihood's temperature, rank weights) with
:func:`jaxloc.calibration.fit`, by one of two losses:

* :func:`frames_candidate_nll` (deterministic, full batch): on every frame ``t`` of every
  drive, :func:`~jaxloc.calibration.candidate_nll`, the likelihood of the true pose
  ``x_t`` normalised over ``C`` candidates ``x_tc = x_t (+) e_tc``,
  ``e_tc ~ N(0, diag(std^2))`` in the pose's frame (:func:`sample_candidate_poses`);
  the data is a :class:`CandidateFrames`;
* :func:`drives_tracking_loss` (stochastic, one key per call): the mean over the drives of
  :func:`~jaxloc.calibration.tracking_loss`, the filter's squared pose error through a
  differentiable resampler; the data is a :class:`TrackingDrives`.

:func:`evaluate_loss` scores one loss at given parameters (compiled once per loss and data
structure), :func:`loss_over_keys` a stochastic loss over fixed keys with its standard
error, and :func:`fit_on_drives` runs the whole recipe: candidates, the fit by either
loss, and both losses of the start and the learned model, the tracking loss on keys not
used in training. The data tuples are pytrees: their arrays are traced arguments of the
compiled programs, their other fields (sizes, the resampler) static.

Example:
    >>> import optax
    >>> from jaxloc.filters import Soft
    >>> from jaxloc.motion import OdometryMotionModel
    >>> from jaxloc import maps, sim
    >>> from jaxloc.sensors import LaserScan, LikelihoodFieldModel
    >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                    # a 10 x 4 m room
    >>> start, step = jnp.array([2.0, 2.0, 0.0]), jnp.array([0.2, 0.0, 0.0])
    >>> truth = start[None] + step[None] * jnp.arange(1.0, 7.0)[:, None]  # [T, 3], each step
    >>> angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 19)
    >>> noise = 0.05 * jax.random.normal(jax.random.key(0), (6, 19))
    >>> ranges = maps.raycast(grid, truth, angles, 8.0) + noise      # [T, 19]
    >>> scans = LaserScan(ranges, jnp.broadcast_to(angles, ranges.shape), ranges < 8.0)
    >>> field = LikelihoodFieldModel.create(sigma=0.3, max_range=8.0, interpolation="bilinear")
    >>> increments = jnp.tile(step, (6, 1))                          # odometry [T, 3]
    >>> batch = lambda tree: jax.tree_util.tree_map(lambda x: jnp.stack([x] * 2), tree)
    >>> drives = TrackingDrives(grid, OdometryMotionModel.create(), Soft(0.5), 32,
    ...                         (0.1, 0.1, 0.05), jnp.stack([start] * 2), batch(increments),
    ...                         batch(scans), batch(truth))          # B = 2 drives
    >>> result = fit_on_drives(field, drives, "likelihood", optax.adam(0.05), 20,
    ...                        jax.random.key(2), num_candidates=16,
    ...                        candidate_std=(0.5, 0.5, 0.2), trainable=("log_sigma",),
    ...                        num_eval_keys=2)
    >>> round(float(result.fit.params.sigma), 3)                    # from 0.3
    0.148
    >>> losses = result.losses                                      # both losses, both models
    >>> losses["learned"]["likelihood_nll"] < losses["start"]["likelihood_nll"]
    True
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float, PRNGKeyArray, Scalar

from jaxloc import geometry
from jaxloc.batching import merge_static, split_static
from jaxloc.calibration.fit import FitResult, fit
from jaxloc.calibration.losses import candidate_nll, tracking_loss
from jaxloc.filters import gaussian_pose_particles

__all__ = [
    "CandidateFrames",
    "DriveFit",
    "TrackingDrives",
    "drives_tracking_loss",
    "evaluate_loss",
    "fit_on_drives",
    "frames_candidate_nll",
    "loss_over_keys",
    "sample_candidate_poses",
]

#: The losses :func:`fit_on_drives` learns by, with what each measures.
DRIVE_LOSSES = {
    "likelihood": "measurement likelihood at the known poses of the training drives, "
    "normalised over candidate poses around them",
    "tracking": "tracking loss through the filter (soft resampling) on the training drives",
}


def sample_candidate_poses(
    key: PRNGKeyArray, poses: Float[Array, "F 3"], num: int, std: Sequence[float]
) -> Float[Array, "F C 3"]:
    """``num`` candidate poses ``[F, num, 3]`` around each pose of ``poses`` ``[F, 3]``:
    ``poses[f] (+) e_fc`` (:func:`jaxloc.geometry.compose`, noise in the pose's frame) with
    ``e_fc ~ N(0, diag(std^2))``, ``std`` ``(along, across, heading)`` in m, m, rad."""
    noise = jax.random.normal(key, (poses.shape[0], num, 3))
    scale = jnp.asarray(list(std), noise.dtype).reshape(1, 1, 3)
    return geometry.compose(poses[:, None, :], noise * scale)


class CandidateFrames(NamedTuple):
    """Frames with known poses for :func:`frames_candidate_nll`: the ``world`` the sensor
    scores against, ``observations`` (leading axis ``F``), true ``poses`` ``[F, 3]`` and
    ``candidates`` ``[F, C, 3]`` (e.g. :func:`sample_candidate_poses`)."""

    world: Any
    observations: Any
    poses: Float[Array, "F 3"]
    candidates: Float[Array, "F C 3"]


def frames_candidate_nll(sensor: Any, frames: CandidateFrames) -> Float[Scalar, ""]:
    """:func:`~jaxloc.calibration.candidate_nll` of ``sensor`` on ``frames``, as a
    ``loss_fn(params, data)`` for :func:`~jaxloc.calibration.fit`."""
    return candidate_nll(sensor, frames.observations, frames.poses, frames.candidates, frames.world)


class TrackingDrives(NamedTuple):
    """``B`` drives for :func:`drives_tracking_loss` and :func:`fit_on_drives`.

    Fields: the ``world``; the ``motion`` model and the differentiable ``resampler`` of the
    filter; ``num_particles`` per drive and the ``init_std`` ``[3]`` of the initial cloud
    around the start (m, m, rad); the ``starts`` ``[B, 3]``; ``controls`` and
    ``observations`` with leading axes ``[B, T]``; the ``reference`` poses ``[B, T, 3]``.
    """

    world: Any
    motion: Any
    resampler: Any
    num_particles: int
    init_std: tuple[float, ...]
    starts: Float[Array, "B 3"]
    controls: Any
    observations: Any
    reference: Float[Array, "B T 3"]


def drives_tracking_loss(
    sensor: Any, drives: TrackingDrives, key: PRNGKeyArray
) -> Float[Scalar, ""]:
    """The mean over the drives of :func:`~jaxloc.calibration.tracking_loss`.

    Drive ``b`` uses ``k_b = jax.random.split(key, B)[b]`` for its initial particles
    (:func:`~jaxloc.filters.gaussian_pose_particles` around ``starts[b]``) and for its
    filter, which resamples with ``drives.resampler`` at every step. A
    ``loss_fn(params, data, key)`` for :func:`~jaxloc.calibration.fit`.
    """

    def one(run_key, start, controls, observations, reference):
        particles = gaussian_pose_particles(run_key, start, drives.num_particles, drives.init_std)
        return tracking_loss(
            drives.motion,
            sensor,
            run_key,
            particles,
            controls,
            observations,
            reference,
            drives.world,
            drives.resampler,
        )

    keys = jax.random.split(key, drives.starts.shape[0])
    losses = jax.vmap(one)(
        keys, drives.starts, drives.controls, drives.observations, drives.reference
    )
    return jnp.mean(losses)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _evaluate(loss_fn, static, params, arrays, *key):
    return loss_fn(params, merge_static(arrays, static), *key)


def evaluate_loss(
    loss_fn: Callable[..., jax.Array], params: Any, data: Any, key: PRNGKeyArray | None = None
) -> float:
    """``loss_fn(params, data[, key])`` as a float, jitted once per ``loss_fn`` and static
    part of ``data`` (its arrays are arguments, as in :func:`~jaxloc.calibration.fit`)."""
    arrays, static = split_static(data)
    return float(_evaluate(loss_fn, static, params, arrays, *(() if key is None else (key,))))


def loss_over_keys(
    loss_fn: Callable[..., jax.Array], params: Any, data: Any, keys: Sequence[PRNGKeyArray]
) -> tuple[float, float]:
    """The mean of a stochastic loss over ``keys`` and its standard error (the sample
    standard deviation over ``sqrt(len(keys))``; 0 for one key).

    Example:
        >>> noisy = lambda params, data, key: params + data * jax.random.normal(key)
        >>> keys = [jax.random.fold_in(jax.random.key(0), i) for i in range(16)]
        >>> mean, sem = loss_over_keys(noisy, 1.0, 0.1, keys)   # e.g. drives_tracking_loss
        >>> round(mean, 3), round(sem, 3)                      # 1 +- 0.1 / 4
        (0.985, 0.024)
    """
    losses = [evaluate_loss(loss_fn, params, data, key) for key in keys]
    sem = float(np.std(losses, ddof=1) / math.sqrt(len(losses))) if len(losses) > 1 else 0.0
    return float(np.mean(losses)), sem


class DriveFit(NamedTuple):
    """The result of :func:`fit_on_drives`: the :class:`~jaxloc.calibration.FitResult`
    and ``losses``, ``{"start": scores, "learned": scores}`` with ``scores`` the
    ``likelihood_nll`` (:func:`frames_candidate_nll`), ``tracking_loss_m2`` and
    ``tracking_loss_m2_sem`` (:func:`loss_over_keys` of :func:`drives_tracking_loss`)."""

    fit: FitResult
    losses: dict[str, dict[str, float]]

    def summary(self, start_label: str = "start", window: int = 5) -> dict:
        """The fit's record for a report: ``training_losses`` (``losses``, with
        ``"start"`` renamed ``start_label``), the mean
        training loss over the first and last ``window`` iterations (``loss_history``),
        ``iterations`` and ``skipped_steps`` (updates skipped for a non-finite loss or
        gradient)."""
        history = np.asarray(self.fit.losses)
        return {
            "training_losses": {
                start_label: self.losses["start"],
                "learned": self.losses["learned"],
            },
            "loss_history": {
                f"first_{window}_iterations_mean": float(np.mean(history[:window])),
                f"last_{window}_iterations_mean": float(np.mean(history[-window:])),
            },
            "iterations": int(history.size),
            "skipped_steps": int(self.fit.skipped),
        }


def fit_on_drives(
    sensor: Any,
    drives: TrackingDrives,
    loss: str,
    optimizer: optax.GradientTransformation,
    steps: int,
    key: PRNGKeyArray,
    *,
    num_candidates: int,
    candidate_std: Sequence[float],
    trainable=None,
    num_eval_keys: int = 16,
    progress: bool = False,
    description: str = "fit on drives",
) -> DriveFit:
    """Learn ``sensor``'s parameters on ``drives`` by ``loss`` and score both losses.

    ``key`` is split into three: the ``num_candidates`` candidate poses of every frame
    (:func:`sample_candidate_poses` with ``candidate_std``), the fit (a fresh
    ``fold_in(key, step)`` per step for the tracking loss) and ``num_eval_keys``
    evaluation keys ``fold_in(key, i)`` of the tracking loss, not used in training.

    Args:
        sensor: the start model (a pytree of unconstrained parameters).
        drives: the training drives; their frames, flattened over ``[B, T]``, are the
            :class:`CandidateFrames` of the likelihood loss.
        loss: ``"likelihood"`` (:func:`frames_candidate_nll`) or ``"tracking"``
            (:func:`drives_tracking_loss`).
        optimizer, steps, trainable, progress, description: as for
            :func:`~jaxloc.calibration.fit`.
        num_eval_keys: filter keys the tracking loss is averaged over, ``>= 1``.

    Raises:
        ValueError: an unknown ``loss`` or ``num_eval_keys`` below 1.
    """
    if loss not in DRIVE_LOSSES:
        raise ValueError(f"loss must be one of {', '.join(DRIVE_LOSSES)}, got {loss!r}")
    if int(num_eval_keys) < 1:
        raise ValueError(f"num_eval_keys must be >= 1, got {num_eval_keys}")
    key_candidates, key_fit, key_evaluate = jax.random.split(key, 3)
    poses = drives.reference.reshape(-1, 3)
    candidates = sample_candidate_poses(key_candidates, poses, num_candidates, candidate_std)
    observations = jax.tree_util.tree_map(
        lambda x: x.reshape((-1,) + x.shape[2:]), drives.observations
    )
    frames = CandidateFrames(drives.world, observations, poses, candidates)
    loss_fn, data = {
        "likelihood": (frames_candidate_nll, frames),
        "tracking": (drives_tracking_loss, drives),
    }[loss]
    fitted = fit(
        sensor,
        loss_fn,
        data,
        optimizer,
        steps,
        key=key_fit if loss == "tracking" else None,
        trainable=trainable,
        progress=progress,
        description=description,
    )
    keys = [jax.random.fold_in(key_evaluate, i) for i in range(int(num_eval_keys))]
    losses = {}
    for name, params in (("start", sensor), ("learned", fitted.params)):
        mean, sem = loss_over_keys(drives_tracking_loss, params, drives, keys)
        losses[name] = {
            "likelihood_nll": evaluate_loss(frames_candidate_nll, params, frames),
            "tracking_loss_m2": mean,
            "tracking_loss_m2_sem": sem,
        }
    return DriveFit(fitted, losses)
