"""Trajectories and odometry: waypoint tours at constant speed, noisy odometry increments."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc import geometry

__all__ = ["waypoint_trajectory", "true_increments", "noisy_odometry"]


def _point_at(waypoints, cumulative, s):
    """Position at arc length ``s`` along the polyline (clamped to its ends)."""
    s = jnp.clip(s, 0.0, cumulative[-1])
    segment = jnp.clip(jnp.searchsorted(cumulative, s, side="right") - 1, 0, waypoints.shape[0] - 2)
    length = jnp.maximum(cumulative[segment + 1] - cumulative[segment], 1e-9)
    t = (s - cumulative[segment]) / length
    return waypoints[segment] + t[..., None] * (waypoints[segment + 1] - waypoints[segment])


def waypoint_trajectory(
    waypoints: Float[Array, "K 2"],
    num_steps: int,
    speed: float = 0.5,
    dt: float = 0.2,
    smoothing: float = 0.3,
) -> Float[Array, "T 3"]:
    """Poses ``[T, 3]`` along a polyline at constant ``speed`` (m/s), one every ``dt`` s.

    The heading is the direction of the chord ``p(s + smoothing) - p(s - smoothing)``,
    which rounds the corners; at a reversal the robot turns on the spot. After the
    end of the polyline the robot stands still.
    """
    waypoints = jnp.asarray(waypoints)
    lengths = jnp.linalg.norm(jnp.diff(waypoints, axis=0), axis=1)
    cumulative = jnp.concatenate([jnp.zeros(1, waypoints.dtype), jnp.cumsum(lengths)])
    s = jnp.arange(num_steps, dtype=waypoints.dtype) * speed * dt
    position = _point_at(waypoints, cumulative, s)
    ahead = _point_at(waypoints, cumulative, s + smoothing)
    behind = _point_at(waypoints, cumulative, s - smoothing)
    chord = ahead - behind
    norm = jnp.linalg.norm(chord, axis=1)
    heading = jnp.arctan2(chord[:, 1], jnp.where(norm > 1e-6, chord[:, 0], 1.0))

    # Where the chord vanishes (a reversal, or the end), keep the last good heading.
    def carry_heading(previous, inputs):
        value, good = inputs
        current = jnp.where(good, value, previous)
        return current, current

    _, heading = jax.lax.scan(carry_heading, heading[0], (heading, norm > 1e-3))
    return jnp.concatenate([position, heading[:, None]], axis=1)


def true_increments(poses: Float[Array, "T 3"]) -> Float[Array, "T 3"]:
    """Odometry increments between consecutive poses, row 0 zero."""
    poses = jnp.asarray(poses)
    increments = geometry.relative_pose(poses[:-1], poses[1:])
    return jnp.concatenate([jnp.zeros((1, 3), poses.dtype), increments], axis=0)


def noisy_odometry(
    key: PRNGKeyArray, poses: Float[Array, "T 3"], motion_model
) -> Float[Array, "T 3"]:
    """Odometry increments corrupted with ``motion_model``'s noise, ``[T, 3]``.

    Each true increment ``u_t`` is replaced by a draw of ``motion_model.sample`` from
    the origin with control ``u_t``; the filter then sees odometry whose error has
    exactly the model's statistics (a filter with the same model is well specified).
    """
    increments = true_increments(poses)
    keys = jax.random.split(key, increments.shape[0])
    origin = jnp.zeros((1, 3), increments.dtype)
    noisy = jax.vmap(lambda k, u: motion_model.sample(k, origin, u)[0])(keys, increments)
    return noisy.at[0].set(0.0)
