"""Velocity motion model (Thrun, Burgard, Fox, *Probabilistic Robotics*, tables 5.3 and 5.4).

The control is ``u = (v, omega, dt)``: translational and rotational velocity
held for ``dt`` seconds. Noisy velocities

    v^ = v + N(0, a1 v^2 + a2 w^2),  w^ = w + N(0, a3 v^2 + a4 w^2),
    g^ = N(0, a5 v^2 + a6 w^2)

move the robot along a circular arc, followed by a final rotation ``g^ dt``:

    x' = x + v^ dt cos(theta + w^ dt / 2) sinc(w^ dt / 2)
    y' = y + v^ dt sin(theta + w^ dt / 2) sinc(w^ dt / 2)
    theta' = theta + w^ dt + g^ dt,

which equals the textbook ``-v/w sin(theta) + v/w sin(theta + w dt)`` form but
stays finite (with finite gradients) for straight motion, ``w -> 0``.

``log_prob`` inverts the arc exactly: the chord of an arc that starts with
heading ``theta`` points at ``theta + w dt / 2``, so the move determines
``(v^, w^, g^)`` in closed form (for ``|w^ dt| < pi``); the density is the
Gaussian over those three quantities.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc import geometry
from jaxloc._validation import check_shape
from jaxloc.motion.odometry import check_move, check_poses, softplus_inverse

__all__ = ["VelocityMotionModel"]

_LOG_2PI = math.log(2.0 * math.pi)


def _sinc(x: Float[Array, "..."]) -> Float[Array, "..."]:
    """sin(x) / x with value 1 and finite gradient at 0 (double where)."""
    small = jnp.abs(x) < 1e-4
    x_safe = jnp.where(small, 1.0, x)
    return jnp.where(small, 1.0 - x * x / 6.0, jnp.sin(x_safe) / x_safe)


@struct.dataclass
class VelocityMotionModel:
    """Velocity motion model with noise parameters ``alpha1..alpha6``."""

    raw_alphas: Float[Array, "6"]
    min_std: float = struct.field(pytree_node=False, default=1e-3)

    @classmethod
    def create(cls, alphas=(0.05, 0.01, 0.01, 0.05, 0.01, 0.01), min_std: float = 1e-3):
        values = [float(a) for a in alphas]
        if len(values) != 6:
            raise ValueError(f"velocity alphas: expected 6 values (a1..a6), got {len(values)}")
        for i, a in enumerate(values):
            if not math.isfinite(a) or a <= 0.0:
                raise ValueError(f"velocity alpha{i + 1} must be a positive number, got {a}")
        if not min_std > 0.0:
            raise ValueError(f"velocity min_std must be > 0, got {min_std}")
        return cls(softplus_inverse(jnp.asarray(values, dtype=jnp.float32)), float(min_std))

    @property
    def alphas(self) -> Float[Array, "6"]:
        return jax.nn.softplus(self.raw_alphas)

    def noise_std(self, v, w):
        a = self.alphas
        v2, w2 = v * v, w * w
        floor = self.min_std**2
        return (
            jnp.sqrt(a[0] * v2 + a[1] * w2 + floor),
            jnp.sqrt(a[2] * v2 + a[3] * w2 + floor),
            jnp.sqrt(a[4] * v2 + a[5] * w2 + floor),
        )

    def sample(
        self, key: PRNGKeyArray, poses: Float[Array, "N 3"], control: Float[Array, "3"]
    ) -> Float[Array, "N 3"]:
        """Draw ``x' ~ p(x' | x, u)`` for each particle (table 5.3); ``control = (v, w, dt)``.

        Raises:
            ValueError: at trace time, ``poses`` not ``[N, 3]`` floats or ``control``
                not ``[3]`` floats.
        """
        check_poses(poses)
        check_shape("control", control, "3", note="(v, omega, dt)")
        v, w, dt = control[0], control[1], control[2]
        s_v, s_w, s_g = self.noise_std(v, w)
        noise = jax.random.normal(key, (poses.shape[0], 3), dtype=poses.dtype)
        v_hat = v + s_v * noise[:, 0]
        w_hat = w + s_w * noise[:, 1]
        g_hat = s_g * noise[:, 2]
        half = 0.5 * w_hat * dt
        chord = v_hat * dt * _sinc(half)
        heading = poses[:, 2] + half
        return jnp.stack(
            [
                poses[:, 0] + chord * jnp.cos(heading),
                poses[:, 1] + chord * jnp.sin(heading),
                geometry.wrap_angle(poses[:, 2] + w_hat * dt + g_hat * dt),
            ],
            axis=-1,
        )

    def log_prob(
        self,
        new_poses: Float[Array, "N 3"],
        poses: Float[Array, "N 3"],
        control: Float[Array, "3"],
    ) -> Float[Array, "N"]:
        """``log p(x' | x, u)``: Gaussian density of the (v^, w^, g^) that produce the move."""
        check_move(new_poses, poses)
        check_shape("control", control, "3", note="(v, omega, dt)")
        v, w, dt = control[0], control[1], control[2]
        s_v, s_w, s_g = self.noise_std(v, w)
        move = geometry.relative_pose(poses, new_poses)
        dx, dy = move[:, 0], move[:, 1]
        sign = jnp.where(dx >= 0.0, 1.0, -1.0)
        # Chord direction relative to the start heading is w^ dt / 2, in (-pi/2, pi/2).
        half = jnp.arctan2(sign * dy, jnp.where(jnp.abs(dx) > 1e-30, sign * dx, 1e-30))
        chord = sign * jnp.sqrt(dx * dx + dy * dy + 1e-30)
        w_hat = 2.0 * half / dt
        v_hat = chord / (dt * _sinc(half))
        g_hat = geometry.wrap_angle(move[:, 2] - w_hat * dt) / dt
        e_v = (v_hat - v) / s_v
        e_w = (w_hat - w) / s_w
        e_g = g_hat / s_g
        return -0.5 * (e_v**2 + e_w**2 + e_g**2) - jnp.log(s_v * s_w * s_g) - 1.5 * _LOG_2PI
