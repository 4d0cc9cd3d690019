"""Batch least squares over a whole trajectory from ranges and odometry (a smoother).

The unknowns are the poses ``x_t = (p_t, theta_t)``, ``t = 0..T-1``, and, as asked, the
range offset ``b`` and scale ``s`` (shared, or one per anchor). Each epoch has ranges
``z_tlk`` from tag ``k`` (body-frame offset, :func:`jaxloc.sensors.tag_anchor_distances`)
to anchor ``l``; each step has an odometry increment ``u_t`` (the pose ``x_t`` in the
frame of ``x_(t-1)``; :func:`arc_increments` makes them from velocities). The cost is

    sum_tlk m_tlk rho((s_l d_lk(x_t) + b_l - z_tlk) / sigma_r)
      + 1/2 sum_t || (x_(t-1)^-1 x_t  -  u_t) / sigma_u ||^2

(the heading difference wrapped; with ``clock``, each epoch's range residuals are taken
about their mean, for pseudoranges), with ``rho`` the squared, Huber or Cauchy loss of
:func:`jaxloc.solvers.range_fix` (``c = loss_scale / sigma_r`` on the normalised
residual). Without odometry (``increments=None``) the second term is a random-walk prior,
``u_t = 0``: ``sigma_u`` is then how far the robot may move in a step.

It is minimised by Levenberg-Marquardt on the normal equations, iteratively reweighted
for the robust loss, with a dense Jacobian (``jax.jacfwd``) and a dense solve: the cost
grows as ``(3 T)^3``, which suits runs up to a few hundred epochs (libRSF's Indoor_UWB
log, 233) or single epochs batched with ``vmap`` (``T = 1``: a snapshot pose fix from
several tags). ``jit``-able, ``vmap``-able over trajectories, and a fixed number of
iterations (a step that would raise the cost is not taken).

Example:
    >>> anchors = jnp.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
    >>> truth = jnp.array([[1.0, 1.0, 0.0], [1.2, 1.0, 0.1], [1.4, 1.02, 0.2]])
    >>> d = jnp.linalg.norm(truth[:, None, :2] - anchors[None], axis=-1)[..., None]  # [T, L, 1]
    >>> increments = geometry.relative_pose(truth[:-1], truth[1:])
    >>> start = truth + jnp.array([[0.3, -0.2, 0.4]])
    >>> fit = range_trajectory(start, d + 0.1, anchors, increments, bias="offset")
    >>> bool(jnp.max(jnp.abs(fit.poses - truth)) < 1e-3), round(float(fit.offset[0]), 3)
    (True, 0.1)
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from jaxloc import geometry
from jaxloc._validation import check_shape, concrete, static_int, static_number
from jaxloc.sensors.uwb import tag_anchor_distances
from jaxloc.solvers.quads import register_points
from jaxloc.solvers.ranges import (
    LOSSES,
    RANGE_BIASES,
    _cost,
    _irls_weights,
    _spd_solve,
    range_fix,
)

__all__ = [
    "RangeTrajectory",
    "arc_increments",
    "latest_ranges",
    "range_trajectory",
    "snapshot_fixes",
    "tag_pose_fix",
    "windowed_range_trajectory",
]


class RangeTrajectory(NamedTuple):
    """A :func:`range_trajectory` solution.

    Fields:
        poses: ``[T, 3]``.
        offset: ``[B]`` range offsets (``B`` 1, or ``L`` per anchor; 0 unless solved).
        scale: ``[B]`` range scales (1 unless solved).
        inlier_weights: ``[T, L, K]`` the robust loss's weights at the solution (1 for a
            range the loss takes whole, near 0 for an outlier, 0 where missing).
        range_rms: ``[]`` RMS range residual over the ranges, metres.
        cost: ``[]`` the cost at the solution.
    """

    poses: Float[Array, "T 3"]
    offset: Float[Array, " B"]
    scale: Float[Array, " B"]
    inlier_weights: Float[Array, "T L K"]
    range_rms: Float[Array, ""]
    cost: Float[Array, ""]


def arc_increments(twists: Float[Array, "T 2"], dt: Float[Array, " T"]) -> Float[Array, "T 3"]:
    """Pose increments of constant velocities ``(v, omega)`` held for ``dt``: the arc

        u = (v dt sinc(phi / 2) cos(phi / 2), v dt sinc(phi / 2) sin(phi / 2), phi),
        phi = omega dt,

    in the frame of the pose it starts from (finite as ``omega -> 0``)."""
    twists, dt = jnp.asarray(twists), jnp.asarray(dt)
    check_shape("twists", twists, "T 2", dtype="real")
    check_shape("dt", dt, f"{twists.shape[0]}", dtype="real")
    phi = twists[:, 1] * dt
    half = 0.5 * phi
    small = jnp.abs(half) < 1e-4
    safe = jnp.where(small, 1.0, half)
    sinc = jnp.where(small, 1.0 - half * half / 6.0, jnp.sin(safe) / safe)
    chord = twists[:, 0] * dt * sinc
    return jnp.stack([chord * jnp.cos(half), chord * jnp.sin(half), phi], axis=-1)


def _step_std(odometry_std, num_steps: int, dtype) -> Array:
    """``sigma_u`` as ``[1, 3]`` (three numbers: every step) or ``[T - 1, 3]`` (per step)."""
    if isinstance(odometry_std, tuple | list):
        values = [float(v) for v in odometry_std]
        if len(values) != 3 or min(values) <= 0:
            raise ValueError(
                f"odometry_std must be 3 positive numbers (x, y, theta), got {odometry_std}"
            )
        return jnp.asarray(values, dtype)[None]
    steps = jnp.asarray(odometry_std, dtype)
    if steps.shape != (max(num_steps - 1, 0), 3):
        raise ValueError(
            f"odometry_std must be (x, y, theta) or [T - 1, 3] = [{num_steps - 1}, 3], "
            f"got shape {steps.shape}"
        )
    known = concrete(steps)
    if known is not None and not np.all(known > 0):
        raise ValueError("odometry_std must be > 0 at every step")
    return steps


def _solve(a, b):
    if a.shape[-1] <= 8:
        return _spd_solve(a, b)
    return jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(a), b)


def range_trajectory(
    initial_poses: Float[Array, "T 3"],
    ranges: Float[Array, "T L K"],
    anchors: Float[Array, "L A"],
    increments: Float[Array, "T-1 3"] | None = None,
    *,
    mask: Bool[Array, "T L K"] | None = None,
    tags: Float[Array, "K 3"] | None = None,
    range_std: float = 0.1,
    odometry_std=(0.02, 0.02, 0.02),
    loss: str = "huber",
    loss_scale: float = 0.1,
    bias: str = "none",
    per_anchor: bool = False,
    clock: bool = False,
    iterations: int = 30,
) -> RangeTrajectory:
    """Minimise the module docstring's cost from ``initial_poses``.

    Args:
        initial_poses: ``[T, 3]`` start (a filter's estimates, say).
        ranges: ``[T, L, K]`` metres; non-finite or ``mask``-false ranges are missing.
        anchors: ``[L, 2]`` or ``[L, 3]`` (with heights).
        increments: ``[T - 1, 3]`` odometry; ``None``: a random-walk prior.
        mask: ``[T, L, K]`` the ranges to use.
        tags: ``[K, 3]`` body-frame tag offsets; default one tag at the origin.
        range_std: ``sigma_r`` (metres).
        odometry_std: ``sigma_u``: ``(x, y, theta)`` for every step, or ``[T - 1, 3]``
            one per step (a random walk over irregular epochs: a speed times ``dt``).
        loss: one of :data:`jaxloc.solvers.LOSSES`; ``loss_scale`` its ``c`` (metres).
        bias: one of :data:`jaxloc.solvers.RANGE_BIASES`; ``per_anchor`` solves one
            offset / scale per anchor instead of one for all.
        clock: pseudoranges: every epoch has an unknown offset of its own, eliminated
            by centring the epoch's range residuals on their mean (variable projection:
            the least-squares clock for the current poses).
        iterations: Levenberg-Marquardt steps.

    Raises:
        ValueError: shapes, or a setting out of range (one line naming it).
    """
    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
    if bias not in RANGE_BIASES:
        raise ValueError(f"bias must be one of {', '.join(RANGE_BIASES)}, got {bias!r}")
    if clock and bias in ("offset", "both"):
        raise ValueError("clock=True solves every epoch's offset: use bias='none' or 'scale'")
    sigma_r = static_number("range_std", range_std, low=0.0, low_open=True)
    c = static_number("loss_scale", loss_scale, low=0.0, low_open=True) / sigma_r
    iterations = static_int("iterations", iterations)
    poses0 = jnp.asarray(initial_poses)
    num_steps = check_shape("initial_poses", poses0, "T 3", dtype="real")[0]
    dtype = poses0.dtype
    anchors = jnp.asarray(anchors, dtype)
    if anchors.ndim != 2 or anchors.shape[1] not in (2, 3):
        raise ValueError(f"anchors must have shape [L, 2] or [L, 3], got {anchors.shape}")
    tags = jnp.zeros((1, 3), dtype) if tags is None else jnp.asarray(tags, dtype)
    check_shape("tags", tags, "K 3", dtype="real")
    shape = (num_steps, anchors.shape[0], tags.shape[0])
    z = jnp.asarray(ranges, dtype)
    if z.shape != shape:
        raise ValueError(f"ranges must have shape [T, L, K] = {list(shape)}, got {z.shape}")
    usable = jnp.isfinite(z) if mask is None else jnp.asarray(mask, bool) & jnp.isfinite(z)
    z = jnp.where(usable, z, 0.0)
    weights = usable.astype(dtype)
    if increments is None:
        u = jnp.zeros((max(num_steps - 1, 0), 3), dtype)
    else:
        u = jnp.asarray(increments, dtype)
        if u.shape != (num_steps - 1, 3):
            raise ValueError(
                f"increments must have shape [T - 1, 3] = [{num_steps - 1}, 3], got {u.shape}"
            )
    inv_sigma_u = 1.0 / _step_std(odometry_std, num_steps, dtype)  # [1 or T - 1, 3]
    nb = anchors.shape[0] if per_anchor else 1
    n_offset = nb * (bias in ("offset", "both"))
    n_scale = nb * (bias in ("scale", "both"))

    def unpack(params):
        poses = params[: 3 * num_steps].reshape(num_steps, 3)
        rest = params[3 * num_steps :]
        offset = rest[:n_offset] if n_offset else jnp.zeros(nb, dtype)
        scale = rest[n_offset:] if n_scale else jnp.ones(nb, dtype)
        return poses, offset, scale

    def residuals(params):
        poses, offset, scale = unpack(params)
        d = tag_anchor_distances(poses, anchors, tags)  # [T, L, K]
        predicted = scale[None, :, None] * d + offset[None, :, None]
        ranged = (predicted - z) / sigma_r
        if clock:  # the epoch's least-squares offset taken out
            count = jnp.maximum(jnp.sum(weights, axis=(1, 2), keepdims=True), 1.0)
            ranged = ranged - jnp.sum(weights * ranged, axis=(1, 2), keepdims=True) / count
        ranged = ranged.reshape(-1)
        if num_steps < 2:
            return ranged, jnp.zeros(0, dtype)
        moved = geometry.relative_pose(poses[:-1], poses[1:]) - u
        moved = moved.at[:, 2].set(geometry.wrap_angle(moved[:, 2]))
        return ranged, (moved * inv_sigma_u).reshape(-1)

    flat_weights = weights.reshape(-1)

    def total_cost(params):
        ranged, moved = residuals(params)
        return _cost(ranged, flat_weights, loss, c) + 0.5 * jnp.sum(moved * moved)

    def step(state, _):
        params, damping = state
        ranged, moved = residuals(params)
        j_ranged, j_moved = jax.jacfwd(residuals)(params)
        w = flat_weights * _irls_weights(ranged, loss, c)
        normal = (j_ranged * w[:, None]).T @ j_ranged + j_moved.T @ j_moved
        gradient = j_ranged.T @ (w * ranged) + j_moved.T @ moved
        eye = jnp.eye(normal.shape[0], dtype=dtype)
        damped = normal + damping * (jnp.diag(jnp.diag(normal)) + 1e-9 * eye)
        candidate = params - _solve(damped, gradient)
        better = jnp.all(jnp.isfinite(candidate)) & (total_cost(candidate) <= total_cost(params))
        params = jnp.where(better, candidate, params)
        damping = jnp.where(better, damping / 3.0, damping * 3.0)
        return (params, jnp.clip(damping, 1e-9, 1e9)), None

    extras = [jnp.zeros(n_offset, dtype), jnp.ones(n_scale, dtype)]
    params = jnp.concatenate([poses0.reshape(-1), *extras])
    (params, _), _ = jax.lax.scan(step, (params, jnp.asarray(1e-3, dtype)), None, iterations)
    ranged, _ = residuals(params)
    inliers = flat_weights * _irls_weights(ranged, loss, c)
    poses, offset, scale = unpack(params)
    count = jnp.maximum(jnp.sum(flat_weights), 1.0)
    rms = sigma_r * jnp.sqrt(jnp.sum(flat_weights * ranged * ranged) / count)
    poses = poses.at[:, 2].set(geometry.wrap_angle(poses[:, 2]))
    return RangeTrajectory(poses, offset, scale, inliers.reshape(shape), rms, total_cost(params))


def latest_ranges(ranges: Float[Array, "T L K"], max_age: int) -> Float[Array, "T L K"]:
    """Each link's latest range at most ``max_age`` epochs old (NaN when none is): a
    snapshot of every anchor from ranges that arrive one at a time (``max_age = 0`` keeps
    each epoch's own ranges)."""
    ranges = jnp.asarray(ranges)
    max_age = static_int("max_age", max_age, minimum=0)

    def carry_forward(state, z):
        value, age = state
        fresh = jnp.isfinite(z)
        value = jnp.where(fresh, z, value)
        age = jnp.where(fresh, 0, age + 1)
        return (value, age), jnp.where(age <= max_age, value, jnp.nan)

    start = (jnp.full(ranges.shape[1:], jnp.nan, ranges.dtype),
             jnp.full(ranges.shape[1:], max_age + 1, jnp.int32))  # fmt: skip
    return jax.lax.scan(carry_forward, start, ranges)[1]


def tag_pose_fix(
    ranges: Float[Array, "L K"],
    anchors: Float[Array, "L 3"],
    tags: Float[Array, "K 3"],
    *,
    range_std: float = 0.05,
    loss: str = "huber",
    loss_scale: float = 0.1,
    iterations: int = 10,
) -> tuple[Float[Array, "3"], Bool[Array, ""]]:
    """A pose ``(x, y, theta)`` from one epoch of ranges to ``K >= 2`` tags on the body.

    Each tag is fixed alone (:func:`jaxloc.solvers.range_fix` on the planar ranges
    ``sqrt(z^2 - (a_z - t_z)^2)``, robust ``loss``); the body pose that carries the tags'
    offsets onto those fixes (:func:`jaxloc.solvers.register_points`, no reflection)
    starts :func:`range_trajectory` over the one epoch, all ``L K`` ranges at once.

    Returns:
        ``(pose [3], valid [])``: valid when at least two tags had a fix; the pose is
        then finite.
    """
    anchors, tags = jnp.asarray(anchors), jnp.asarray(tags, jnp.asarray(anchors).dtype)
    if anchors.ndim != 2 or anchors.shape[1] != 3:
        raise ValueError(f"anchors must be [L, 3] (with heights), got {anchors.shape}")
    check_shape("tags", tags, "K 3", dtype="real")
    if tags.shape[0] < 2:
        raise ValueError(f"tag_pose_fix needs at least 2 tags, got {tags.shape[0]}")
    z = jnp.asarray(ranges, anchors.dtype)
    height = anchors[:, 2, None] - tags[None, :, 2]  # [L, K]
    planar = jnp.sqrt(jnp.maximum(z * z - height * height, 0.0))

    def one_tag(rho):
        fix = range_fix(anchors[:, :2], rho, loss=loss, loss_scale=loss_scale)
        return fix.position, fix.valid

    positions, valid = jax.vmap(one_tag, in_axes=1)(planar)  # [K, 2], [K]
    motion = register_points(tags[:, :2], positions, allow_reflection=False,
                             weights=valid.astype(anchors.dtype))  # fmt: skip
    heading = jnp.arctan2(motion.rotation[1, 0], motion.rotation[0, 0])
    start = jnp.concatenate([motion.translation, heading[None]])
    refined = range_trajectory(start[None], z[None], anchors, tags=tags, range_std=range_std,
                               loss=loss, loss_scale=loss_scale, iterations=iterations)  # fmt: skip
    ok = jnp.sum(valid) >= 2
    pose = jnp.where(ok & jnp.all(jnp.isfinite(refined.poses[0])), refined.poses[0], start)
    return jnp.where(ok, pose, 0.0), ok


def windowed_range_trajectory(
    initial_poses: Float[Array, "T 3"],
    ranges: Float[Array, "T L K"],
    anchors: Float[Array, "L A"],
    increments: Float[Array, "T-1 3"] | None = None,
    *,
    window: int = 50,
    **options,
) -> Float[Array, "T 3"]:
    """:func:`range_trajectory` over overlapping windows of ``window`` epochs (half a
    window apart, batched with ``vmap``); each epoch takes the estimate of the window
    whose centre is nearest. A fixed-lag smoother for runs too long for one dense
    solve; ``options`` are :func:`range_trajectory`'s keywords (``mask`` excepted)."""
    poses = jnp.asarray(initial_poses)
    num_steps = check_shape("initial_poses", poses, "T 3", dtype="real")[0]
    window = min(static_int("window", window), num_steps)
    stride = max(window // 2, 1)
    starts = np.unique(np.minimum(np.arange(0, num_steps, stride), num_steps - window))
    index = starts[:, None] + np.arange(window)[None]  # [W, window]
    z = jnp.asarray(ranges)[index]
    u = None if increments is None else jnp.asarray(increments)[index[:, :-1]]
    steps = options.pop("odometry_std", (0.02, 0.02, 0.02))
    per_step = not isinstance(steps, tuple | list)
    if per_step:
        steps = jnp.asarray(steps)[index[:, :-1]]

    def solve(p, zw, uw, sw=steps):
        return range_trajectory(p, zw, anchors, uw, odometry_std=sw, **options).poses

    mapped = (poses[index], z, u, steps) if per_step else (poses[index], z, u)
    axes = (0, 0, None if u is None else 0, 0)[: len(mapped)]
    solved = jax.vmap(solve, in_axes=axes)(*mapped)
    centres = starts + (window - 1) / 2.0
    epochs = np.arange(num_steps)
    covering = (epochs[:, None] >= starts[None]) & (epochs[:, None] < starts[None] + window)
    distance = np.where(covering, np.abs(epochs[:, None] - centres[None]), np.inf)
    chosen = np.argmin(distance, axis=1)
    return solved[chosen, epochs - starts[chosen]]


def snapshot_fixes(
    ranges: Float[Array, "T L K"],
    anchors: Float[Array, "L A"],
    tags: Float[Array, "K 3"] | None = None,
    *,
    pseudoranges: bool = False,
    max_age: int = 0,
    loss: str = "huber",
    loss_scale: float = 0.1,
    range_std: float = 0.05,
) -> tuple[Float[Array, "T 3"], Bool[Array, " T"]]:
    """One fix per epoch from that epoch's ranges alone (batched with ``vmap``).

    With one tag: :func:`jaxloc.solvers.range_fix` (position; heading 0) on each link's
    :func:`latest_ranges` at most ``max_age`` epochs old (planar ranges from anchors with
    heights), the offset solved for too with ``pseudoranges`` (the epoch's clock). With
    several tags: :func:`tag_pose_fix` (position and heading).

    Returns:
        ``(poses [T, 3], valid [T])``; an epoch without a fix repeats the last valid one
        (NaN before the first).
    """
    ranges = jnp.asarray(ranges)
    anchors = jnp.asarray(anchors, ranges.dtype)
    tags = jnp.zeros((1, 3), ranges.dtype) if tags is None else jnp.asarray(tags, ranges.dtype)
    if tags.shape[0] > 1:
        if pseudoranges:
            raise ValueError("snapshot_fixes: pseudoranges need a single tag")
        fix = functools.partial(tag_pose_fix, anchors=anchors, tags=tags, range_std=range_std,
                                loss=loss, loss_scale=loss_scale)  # fmt: skip
        poses, valid = jax.vmap(fix)(ranges)
    else:
        z = latest_ranges(ranges, max_age)[..., 0]  # [T, L]
        if anchors.shape[1] == 3:
            height = anchors[:, 2] - tags[0, 2]
            z = jnp.sqrt(jnp.maximum(z * z - height[None] ** 2, 0.0))
        bias = "offset" if pseudoranges else "none"
        solve = functools.partial(range_fix, anchors[:, :2], loss=loss, loss_scale=loss_scale,
                                  bias=bias)  # fmt: skip
        fixes = jax.vmap(solve)(z)
        valid = fixes.valid
        poses = jnp.concatenate([fixes.position, jnp.zeros_like(fixes.position[:, :1])], 1)

    def hold(last, item):
        pose, ok = item
        last = jnp.where(ok, pose, last)
        return last, last

    return jax.lax.scan(hold, jnp.full(3, jnp.nan, ranges.dtype), (poses, valid))[1], valid
