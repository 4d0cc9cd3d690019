"""Pieces shared by the laser sensor models (readable-to-unconstrained parameters)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float

from jaxloc import geometry


def mixture_logits(name: str, weights, components: tuple[str, ...]) -> jnp.ndarray:
    """Validate mixture weights (non-negative, sum to 1 within 1e-3) and return logits.

    Zero weights become a large negative logit (-30): the component is off but
    its gradient stays finite.
    """
    values = [float(w) for w in weights]
    if len(values) != len(components):
        raise ValueError(
            f"{name}: expected {len(components)} mixture weights ({', '.join(components)}), "
            f"got {len(values)}"
        )
    if any((not math.isfinite(w)) or w < 0.0 for w in values):
        raise ValueError(f"{name}: mixture weights must be non-negative, got {values}")
    total = sum(values)
    if abs(total - 1.0) > 1e-3:
        raise ValueError(
            f"{name}: mixture weights ({', '.join(components)}) must sum to 1, got {values} "
            f"(sum {total:.4f})"
        )
    return jnp.asarray([math.log(w) if w > 0 else -30.0 for w in values], dtype=jnp.float32)


def laser_poses(poses: Float[Array, "N 3"], laser_pose: tuple[float, float, float]):
    """Poses of the laser for robot poses ``[N, 3]`` (a fixed mounting offset)."""
    if laser_pose == (0.0, 0.0, 0.0):
        return poses
    return geometry.compose(poses, jnp.asarray(laser_pose, dtype=poses.dtype))


def check_laser_pose(laser_pose) -> tuple[float, float, float]:
    values = tuple(float(v) for v in laser_pose)
    if len(values) != 3:
        raise ValueError(f"laser_pose: expected (x, y, theta), got {laser_pose}")
    return values


def is_symbolic_zero(tangent) -> bool:
    """Whether a ``custom_jvp`` rule (``symbolic_zeros=True``) got no tangent here."""
    return type(tangent) is jax.custom_derivatives.SymbolicZero


def sum_columns(*arrays: Array) -> tuple[Array, ...]:
    """``sum over axis 1`` of several ``[N, L]`` arrays as one variadic reduction.

    XLA then evaluates the elementwise expressions of all the arrays in one pass
    (shared intermediates such as the distances once); separate ``jnp.sum`` calls give
    one fused loop each, every one recomputing what it shares with the others.
    """
    zeros = tuple(jnp.zeros((), a.dtype) for a in arrays)

    def add(left, right):
        return tuple(x + y for x, y in zip(left, right, strict=True))

    return lax.reduce(arrays, zeros, add, (1,))
