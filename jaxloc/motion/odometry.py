"""Odometry motion model (Thrun, Burgard, Fox, *Probabilistic Robotics*, tables 5.5 and 5.6).

The control is the odometry increment ``u = (dx, dy, dtheta)`` between two
consecutive odometry poses, expressed in the frame of the first one (see
:func:`jaxloc.geometry.relative_pose`). It is decomposed into

    rot1 = atan2(dy, dx),  trans = hypot(dx, dy),  rot2 = dtheta - rot1,

and each part is perturbed by zero-mean Gaussian noise with standard deviations

    s_rot1  = sqrt(a1 rot1^2 + a2 trans^2)
    s_trans = sqrt(a3 trans^2 + a4 (rot1^2 + rot2^2))
    s_rot2  = sqrt(a1 rot2^2 + a2 trans^2).

Two robustness details, both from ROS AMCL: for a translation shorter than
``min_translation`` the first rotation is taken as 0 (an in-place turn has no
direction of travel), and the rotation magnitudes that scale the noise use the
smaller of ``|rot|`` and ``|rot - pi|`` so that driving backwards is not
mistaken for a half-turn. Small floors ``min_rot_std`` / ``min_trans_std``
keep ``log_prob`` finite for a stationary robot.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc import geometry
from jaxloc._validation import check_shape
from jaxloc.random import normal

__all__ = ["OdometryMotionModel", "decompose_odometry"]

_LOG_2PI = math.log(2.0 * math.pi)


def decompose_odometry(
    increment: Float[Array, "... 3"], min_translation: float = 0.01
) -> tuple[Float[Array, "..."], Float[Array, "..."], Float[Array, "..."]]:
    """Split an increment ``(dx, dy, dtheta)`` into ``(rot1, trans, rot2)``."""
    check_shape("increment", increment, "... 3", note="(dx, dy, dtheta)")
    increment = jnp.asarray(increment)
    dx, dy, dtheta = increment[..., 0], increment[..., 1], increment[..., 2]
    trans_sq = dx * dx + dy * dy
    moving = trans_sq > min_translation**2
    # Double where: hypot and atan2 have singular gradients at the origin.
    trans = jnp.sqrt(jnp.where(moving, trans_sq, 1.0))
    trans = jnp.where(moving, trans, jnp.sqrt(trans_sq + 1e-30))
    rot1 = jnp.where(
        moving, jnp.arctan2(jnp.where(moving, dy, 0.0), jnp.where(moving, dx, 1.0)), 0.0
    )
    rot2 = geometry.wrap_angle(dtheta - rot1)
    return rot1, trans, rot2


def _noise_magnitude(rot: Float[Array, "..."]) -> Float[Array, "..."]:
    """min(|rot|, |rot - pi|): backwards motion is not a half-turn (ROS AMCL)."""
    return jnp.minimum(jnp.abs(rot), jnp.abs(geometry.wrap_angle(rot - jnp.pi)))


def _flat_normal(key: PRNGKeyArray, rows: int, columns: int, dtype) -> Float[Array, "R C"]:
    """``jax.random.normal(key, (rows, columns))``, bit for bit, drawn as ``[rows * columns]``
    by :func:`jaxloc.random.normal` (the hash unrolled and the normals stored once)."""
    return normal(key, (rows * columns,), dtype=dtype).reshape(rows, columns)


def check_poses(poses, name: str = "poses") -> None:
    """``poses`` must be a particle set ``[N, 3]`` of floats (at trace time)."""
    check_shape(name, poses, "N 3", note="(x, y, theta)")


def check_move(new_poses, poses) -> None:
    """``new_poses [N, 3]`` and ``poses`` ``[N, 3]`` (or ``[1, 3]``: one start pose for
    all), as ``log_prob`` takes them."""
    shape = check_shape("new_poses", new_poses, "N 3", note="(x, y, theta)")
    start = check_shape("poses", poses, "N 3", note="(x, y, theta)")
    if start not in (shape, (1, 3)):
        raise ValueError(
            f"poses must have shape [N, 3] with N = {shape[0]} (as new_poses), or [1, 3] for "
            f"one start pose, got {start}"
        )


def softplus_inverse(x: Float[Array, "..."]) -> Float[Array, "..."]:
    """The unconstrained value whose softplus is ``x > 0``."""
    return x + jnp.log(-jnp.expm1(-x))


@struct.dataclass
class OdometryMotionModel:
    """Odometry motion model with noise parameters ``alpha1..alpha4``.

    Parameters live unconstrained (``raw_alphas`` through softplus) so optax can
    step them freely; build it with :meth:`create` from readable values.

    Example:
        >>> model = OdometryMotionModel.create(alphas=(0.05, 0.05, 0.05, 0.05))
        >>> poses = jnp.zeros((100, 3))
        >>> moved = model.sample(jax.random.key(0), poses, jnp.array([0.5, 0.0, 0.1]))
        >>> model.log_prob(moved, poses, jnp.array([0.5, 0.0, 0.1])).shape
        (100,)
    """

    raw_alphas: Float[Array, "4"]
    min_rot_std: float = struct.field(pytree_node=False, default=1e-3)
    min_trans_std: float = struct.field(pytree_node=False, default=1e-3)
    min_translation: float = struct.field(pytree_node=False, default=0.01)

    @classmethod
    def create(
        cls,
        alphas=(0.05, 0.05, 0.05, 0.05),
        min_rot_std: float = 1e-3,
        min_trans_std: float = 1e-3,
        min_translation: float = 0.01,
    ) -> OdometryMotionModel:
        """Build from readable ``alphas = (a1, a2, a3, a4)`` (each > 0)."""
        values = [float(a) for a in alphas]
        if len(values) != 4:
            raise ValueError(f"odometry alphas: expected 4 values (a1..a4), got {len(values)}")
        for i, a in enumerate(values):
            if not math.isfinite(a) or a <= 0.0:
                raise ValueError(f"odometry alpha{i + 1} must be a positive number, got {a}")
        for name, value in (("min_rot_std", min_rot_std), ("min_trans_std", min_trans_std)):
            if not value > 0.0:
                raise ValueError(f"odometry {name} must be > 0, got {value}")
        raw = softplus_inverse(jnp.asarray(values, dtype=jnp.float32))
        return cls(raw, float(min_rot_std), float(min_trans_std), float(min_translation))

    @property
    def alphas(self) -> Float[Array, "4"]:
        return jax.nn.softplus(self.raw_alphas)

    def noise_std(
        self, rot1: Float[Array, "..."], trans: Float[Array, "..."], rot2: Float[Array, "..."]
    ) -> tuple[Float[Array, "..."], Float[Array, "..."], Float[Array, "..."]]:
        """Standard deviations of (rot1, trans, rot2) for a decomposed increment."""
        a1, a2, a3, a4 = self.alphas
        r1, r2 = _noise_magnitude(rot1), _noise_magnitude(rot2)
        t2 = trans * trans
        s_rot1 = jnp.sqrt(a1 * r1 * r1 + a2 * t2 + self.min_rot_std**2)
        s_trans = jnp.sqrt(a3 * t2 + a4 * (r1 * r1 + r2 * r2) + self.min_trans_std**2)
        s_rot2 = jnp.sqrt(a1 * r2 * r2 + a2 * t2 + self.min_rot_std**2)
        return s_rot1, s_trans, s_rot2

    def sample(
        self, key: PRNGKeyArray, poses: Float[Array, "N 3"], control: Float[Array, "3"]
    ) -> Float[Array, "N 3"]:
        """Draw ``x' ~ p(x' | x, u)`` for every particle (table 5.6).

        Raises:
            ValueError: at trace time, ``poses`` not ``[N, 3]`` floats or ``control``
                not ``[3]`` floats.
        """
        check_poses(poses)
        check_shape("control", control, "3", note="(dx, dy, dtheta)")
        rot1, trans, rot2 = decompose_odometry(control, self.min_translation)
        s_rot1, s_trans, s_rot2 = self.noise_std(rot1, trans, rot2)
        # Drawn flat and reshaped: the same numbers as a [N, 3] draw (JAX hashes the flat
        # element index either way), faster on the CPU, where a trailing axis of 3 keeps
        # XLA from vectorising the hash; the draws are those of jax.random.normal to
        # the last bit (see jaxloc.random).
        noise = _flat_normal(key, poses.shape[0], 3, poses.dtype)
        rot1_hat = rot1 + s_rot1 * noise[:, 0]
        trans_hat = trans + s_trans * noise[:, 1]
        rot2_hat = rot2 + s_rot2 * noise[:, 2]
        heading = poses[:, 2] + rot1_hat
        return jnp.stack(
            [
                poses[:, 0] + trans_hat * jnp.cos(heading),
                poses[:, 1] + trans_hat * jnp.sin(heading),
                geometry.wrap_angle(heading + rot2_hat),
            ],
            axis=-1,
        )

    def log_prob(
        self,
        new_poses: Float[Array, "N 3"],
        poses: Float[Array, "N 3"],
        control: Float[Array, "3"],
    ) -> Float[Array, "N"]:
        """``log p(x' | x, u)`` as in table 5.5: a Gaussian density over the
        (rot1, trans, rot2) decomposition of the move ``x -> x'``.

        The noise scales are those of the commanded increment ``u``, so this is
        exactly the density :meth:`sample` draws from, in those coordinates.
        """
        check_move(new_poses, poses)
        check_shape("control", control, "3", note="(dx, dy, dtheta)")
        rot1, trans, rot2 = decompose_odometry(control, self.min_translation)
        s_rot1, s_trans, s_rot2 = self.noise_std(rot1, trans, rot2)
        # Decompose the hypothesised move with the same rot1 convention as the control:
        # an in-place turn in the control means the move's rot1 is 0 as well.
        move = geometry.relative_pose(poses, new_poses)
        moving = trans > self.min_translation
        dx, dy = move[:, 0], move[:, 1]
        # Rotate the move into the commanded direction of travel so its
        # translation keeps a sign (backward moves are not a half-turn).
        c, s = jnp.cos(rot1), jnp.sin(rot1)
        along = c * dx + s * dy
        across = -s * dx + c * dy
        rot1_hat = jnp.where(
            moving,
            rot1
            + jnp.arctan2(across, jnp.where(moving, jnp.abs(along) + 1e-30, 1.0))
            * jnp.sign(along + 1e-30),
            0.0,
        )
        trans_hat = jnp.where(
            moving,
            jnp.sign(along + 1e-30) * jnp.sqrt(along * along + across * across + 1e-30),
            jnp.sqrt(dx * dx + dy * dy + 1e-30),
        )
        rot2_hat = geometry.wrap_angle(move[:, 2] - rot1_hat)
        e1 = geometry.angle_difference(rot1_hat, rot1) / s_rot1
        e2 = (trans_hat - trans) / s_trans
        e3 = geometry.angle_difference(rot2_hat, rot2) / s_rot2
        return (
            -0.5 * (e1 * e1 + e2 * e2 + e3 * e3)
            - jnp.log(s_rot1 * s_trans * s_rot2)
            - 1.5 * _LOG_2PI
        )
