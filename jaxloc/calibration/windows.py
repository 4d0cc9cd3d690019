"""Learning through the particle filter on random windows of several recorded logs.

A recorded log gives controls ``u_0..u_{T-1}``, observations ``z_0..z_{T-1}`` and
reference (e.g. SLAM-corrected) poses ``x*_0..x*_{T-1}``, aligned so that ``u_t`` moves
the robot from ``x*_{t-1}`` to ``x*_t`` and ``z_t`` is seen at ``x*_t`` (``u_0``, the
move into the first pose, is never used). :func:`windowed_filter_loss` evaluates, for
log ``l`` with key ``k_l = fold_in(key, l)``:

1. a window start ``s ~ U{0, ..., T_l - W - 2}`` (``randint(k_l)``), so the window
   ``s+1..s+W`` ends before the log's last step;
2. ``N`` particles ``x*_s + e_i``, ``e_i ~ N(0, diag(init_std^2))`` (drawn with ``k_l``);
3. for each corruption level ``c``, the window's controls ``u_{s+1..s+W}`` as recorded
   (``None``) or redrawn from a motion model, ``u'_t ~ p(u' | 0, u_t)``
   (:func:`corrupt_controls`, keys from ``fold_in(k_l, 1 + 100 c)``), so that the
   windows carry at least the odometry error that model describes;
4. the filter run over the window from those particles with key ``k_l``, scored by
   ``objective="evidence"``: ``-(1/W) log Z_hat``
   (:func:`~jaxloc.calibration.negative_log_evidence`; no ground truth beyond the
   start) or ``"tracking"``: the mean squared pose error against ``x*_{s+1..s+W}``
   (:func:`~jaxloc.calibration.tracking_loss`).

The loss is the mean over every (log, level) pair or, with ``worst_log=True``, the
largest per-log mean over the levels, ``max_l mean_c L_{l,c}``: a worst-group objective
as in group distributionally robust optimisation (Sagawa et al., "Distributionally
robust neural networks for group shifts", ICLR 2020), so that the parameters must suit
the hardest training log rather than the average one.

Example:
    >>> import optax
    >>> from jaxloc import maps, sim
    >>> from jaxloc.motion import OdometryMotionModel
    >>> from jaxloc.sensors import LaserScan, LikelihoodFieldModel
    >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                    # a 10 x 4 m room
    >>> start, step = jnp.array([2.0, 2.0, 0.0]), jnp.array([0.2, 0.0, 0.0])
    >>> poses = start[None] + step[None] * jnp.arange(12.0)[:, None]  # [T, 3] reference
    >>> angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 19)
    >>> noise = 0.05 * jax.random.normal(jax.random.key(0), (12, 19))
    >>> ranges = maps.raycast(grid, poses, angles, 8.0) + noise      # [T, 19]
    >>> scans = LaserScan(ranges, jnp.broadcast_to(angles, ranges.shape), ranges < 8.0)
    >>> increments = jnp.tile(step, (12, 1))                         # odometry [T, 3]
    >>> motion = OdometryMotionModel.create()
    >>> field = LikelihoodFieldModel.create(sigma=0.3, max_range=8.0, temperature=0.5,
    ...                                     interpolation="bilinear")
    >>> from jaxloc.calibration import fit, uncached
    >>> from jaxloc.filters import Soft
    >>> logs = (TrainingLog(increments, scans, poses, grid),)   # [T, 3], LaserScan [T, M], [T, 3]
    >>> windows = filter_windows(logs, motion, uncached(field), init_std=(0.1, 0.1, 0.05),
    ...                          window=6, num_particles=32, objective="tracking",
    ...                          resampler=Soft(0.5), odometry_noise=(0.0, 1.0))
    >>> result = fit(uncached(field), windowed_filter_loss, windows, optax.adam(0.05), 10,
    ...              key=jax.random.key(0), trainable=("mixture_logits", "log_sigma"))
    >>> round(float(result.params.sigma), 3)                        # from 0.3
    0.282
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Float, PRNGKeyArray, Scalar

from jaxloc.calibration.losses import negative_log_evidence, tracking_loss
from jaxloc.motion import OdometryMotionModel

__all__ = [
    "FilterWindows",
    "TrainingLog",
    "corrupt_controls",
    "filter_windows",
    "windowed_filter_loss",
]

OBJECTIVES = ("evidence", "tracking")
TRAINED = ("sensor", "motion")


class TrainingLog(NamedTuple):
    """One recorded log: ``controls`` and ``observations`` (pytrees with a leading axis
    ``T``), reference ``poses [T, 3]`` aligned with them, and the ``world`` (map)."""

    controls: Any
    observations: Any
    poses: Float[Array, "T 3"]
    world: Any = None


class _Frozen:
    """A frozen model as a static field: hashed and compared by identity (a model with
    array fields is not hashable), its arrays compile-time constants of the loss."""

    __slots__ = ("model",)

    def __init__(self, model: Any):
        self.model = model

    def __repr__(self) -> str:
        return f"_Frozen({type(self.model).__name__})"


@struct.dataclass
class FilterWindows:
    """The data of :func:`windowed_filter_loss`; build it with :func:`filter_windows`.

    A pytree whose leaves are the logs, ``init_std`` and the corruption models (traced
    under ``jit``, e.g. as the ``data`` of :func:`~jaxloc.calibration.fit`). The model
    that does not train (``frozen``) is static, like the window length and the
    objective: its few parameters are constants of the compiled loss, which XLA folds
    (a traced copy would give the same loss up to the last bits of those folded values).
    """

    logs: tuple[TrainingLog, ...]
    init_std: Float[Array, "3"]
    corruptions: tuple[Any, ...]
    frozen: _Frozen = struct.field(pytree_node=False)
    window: int = struct.field(pytree_node=False)
    num_particles: int = struct.field(pytree_node=False)
    objective: str = struct.field(pytree_node=False)
    resampler: Any = struct.field(pytree_node=False)
    train: str = struct.field(pytree_node=False)
    worst_log: bool = struct.field(pytree_node=False)


def filter_windows(
    logs: Sequence[TrainingLog],
    motion: Any,
    sensor: Any,
    init_std,
    window: int,
    num_particles: int,
    objective: str = "evidence",
    *,
    resampler: Any = None,
    train: str = "sensor",
    odometry_noise: float | Sequence[float] = 0.0,
    worst_log: bool = False,
) -> FilterWindows:
    """Check and collect the setting of :func:`windowed_filter_loss`.

    Args:
        logs: the :class:`TrainingLog` s, each with ``T >= window + 2`` steps.
        motion: the filter's motion model: frozen, unless ``train="motion"`` (then it is
            only the reference of ``odometry_noise``; the loss's ``params`` replace it).
        sensor: the sensor model, uncached: frozen when ``train="motion"``, else unused
            (``None`` will do).
        init_std: ``[3]`` spread of the starting particles around the reference pose.
        window: ``W``, steps per window.
        num_particles: ``N``.
        objective: ``"evidence"`` or ``"tracking"``.
        resampler: the filter's resampler (e.g. ``StopGradient()`` for the evidence,
            ``Soft(alpha)`` for the tracking error); ``None``: the loss's default.
        train: which model the loss's ``params`` are, ``"sensor"`` or ``"motion"``.
        odometry_noise: the corruption levels, one number or several: ``0`` keeps the
            recorded controls, ``k > 0`` redraws them from an
            :class:`~jaxloc.motion.OdometryMotionModel` with ``k`` times the alphas of
            ``motion`` (which must then be one) and the default minimum deviations.
        worst_log: the largest per-log loss instead of the mean over logs.

    Raises:
        ValueError: a bad value, one line naming it.
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    if train not in TRAINED:
        raise ValueError(f"train must be one of {', '.join(TRAINED)}, got {train!r}")
    for name, value in (("window", window), ("num_particles", num_particles)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    logs = tuple(logs)
    if not logs:
        raise ValueError("logs must hold at least one TrainingLog, got none")
    for index, log in enumerate(logs):
        length = int(log.poses.shape[0])
        if length < window + 2:
            raise ValueError(
                f"window must be <= {length - 2} (log {index} has {length} steps), got {window}"
            )
    levels = tuple(odometry_noise) if isinstance(odometry_noise, Sequence) else (odometry_noise,)
    if not levels or not all(np.isfinite(float(k)) and float(k) >= 0.0 for k in levels):
        raise ValueError(f"odometry_noise must be numbers >= 0, got {odometry_noise!r}")
    if any(float(k) > 0.0 for k in levels) and not isinstance(motion, OdometryMotionModel):
        raise ValueError(
            f"odometry_noise > 0 needs an OdometryMotionModel, got {type(motion).__name__}"
        )
    alphas = [float(a) for a in np.asarray(motion.alphas)] if any(levels) else []
    corruptions = tuple(
        OdometryMotionModel.create(alphas=[float(k) * a for a in alphas]) if k > 0.0 else None
        for k in levels
    )
    init_std = jnp.asarray(list(init_std), jnp.float32)
    if init_std.shape != (3,):
        raise ValueError(f"init_std must have 3 entries, got shape {init_std.shape}")
    return FilterWindows(
        logs=logs,
        init_std=init_std,
        corruptions=corruptions,
        frozen=_Frozen(sensor if train == "motion" else motion),
        window=window,
        num_particles=num_particles,
        objective=objective,
        resampler=resampler,
        train=train,
        worst_log=bool(worst_log),
    )


def corrupt_controls(
    key: PRNGKeyArray, motion: Any, controls: Float[Array, "W 3"]
) -> Float[Array, "W 3"]:
    """Each control redrawn from ``motion``: ``u'_t ~ p(u' | 0, u_t)``, the pose that the
    motion model reaches from the origin, with one key of ``split(key, W)`` per step.

    Args:
        key: the randomness (the same key gives the same draws).
        motion: a model with ``sample(key, poses [1, 3], control) -> [1, 3]`` (e.g. an
            :class:`~jaxloc.motion.OdometryMotionModel` with inflated alphas).
        controls: ``[W, 3]`` odometry increments.
    """
    keys = jax.random.split(key, controls.shape[0])
    return jax.vmap(lambda k, u: motion.sample(k, jnp.zeros((1, 3), u.dtype), u)[0])(keys, controls)


def windowed_filter_loss(
    params: Any, windows: FilterWindows, key: PRNGKeyArray
) -> Float[Scalar, ""]:
    """The filter's loss on one random window of every log (see the module docstring).

    Args:
        params: the model being learned: the sensor (``windows.train == "sensor"``) or
            the motion model (``"motion"``); the other one comes from ``windows``.
        windows: :func:`filter_windows`.
        key: draws the windows, the starting particles, the corruptions and the
            filter's randomness (``fit`` passes a fresh one per step).

    Returns:
        The scalar loss, differentiable in ``params``.
    """
    window, frozen = windows.window, windows.frozen.model
    motion, sensor = (params, frozen) if windows.train == "motion" else (frozen, params)
    # The mean keeps one running sum over every (log, level) in order (summing the
    # per-log means instead would round differently).
    total, per_log = jnp.float32(0.0), []
    for index, log in enumerate(windows.logs):
        log_key = jax.random.fold_in(key, index)
        start = jax.random.randint(log_key, (), 0, log.poses.shape[0] - window - 1)

        def window_of(x, start=start):
            return jax.lax.dynamic_slice_in_dim(x[1:], start, window)

        pose0 = jax.lax.dynamic_index_in_dim(log.poses, start, keepdims=False)
        noise = jax.random.normal(log_key, (windows.num_particles, 3)) * windows.init_std[None, :]
        particles = pose0[None, :] + noise
        observations = jax.tree_util.tree_map(window_of, log.observations)
        log_total = jnp.float32(0.0)
        for level, corruption in enumerate(windows.corruptions):
            controls = window_of(log.controls)
            if corruption is not None:
                noise_key = jax.random.fold_in(log_key, 1 + 100 * level)
                controls = corrupt_controls(noise_key, corruption, controls)
            run = (motion, sensor, log_key, particles, controls, observations)
            if windows.objective == "evidence":
                resampler = windows.resampler or "stop_gradient"
                value = negative_log_evidence(*run, log.world, resampler)
            else:
                reference = window_of(log.poses)
                value = tracking_loss(*run, reference, log.world, windows.resampler)
            total, log_total = total + value, log_total + value
        per_log.append(log_total / len(windows.corruptions))
    if windows.worst_log:
        return jnp.max(jnp.stack(per_log))
    return total / (len(windows.logs) * len(windows.corruptions))
