"""Ultra-wideband ranging: a range model with bias, scale and outliers, and pseudoranges.

**Ranges** (:class:`UwbRangeModel`). A robot at pose ``x = (p, theta)`` carries ``K``
tags at body-frame offsets ``t_k = (t_x, t_y, t_z)`` and ranges to ``L`` anchors
``a_l`` (``[L, 2]`` on the floor plane, or ``[L, 3]`` with their heights). The tag's
distance to the anchor is

    d_lk(x) = || (p + R(theta) t_k[:2] - a_l[:2], a_l[2] - t_k[2]) ||

(one tag at the origin by default; positions ``[N, 2]`` need no heading). Two-way UWB
ranges read long, by an amount that grows with the distance and differs per link, and
now and then by far more (a blocked direct path). The measurement model is a mixture of
a Gaussian around a scaled, offset distance and a uniform outlier over ``[0, r_max]``:

    p(z_lk | x) = (1 - w) N(z_lk; s_lk d_lk(x) + b_lk, sigma^2) + w / r_max,

with offset ``b`` and scale ``s`` either shared (scalars) or per link (``[L, K]``, or
``[L]`` per anchor), ``sigma = exp(log_std)`` and ``w = sigmoid(outlier_logit)``. The
log-likelihood of an epoch sums the observed links (``mask`` true and the range finite):
one range per epoch, cycling through the anchors, is a mask with one true entry.
Every parameter is a pytree leaf, so :func:`jaxloc.calibration.fit` learns them by
gradient descent (the distance has a zero, not NaN, gradient on an anchor).

**Pseudoranges** (:class:`PseudorangeModel`). Ranges that share one unknown clock
offset per epoch, ``z_j = d_j(x) + c + v_j``, ``v_j ~ N(0, sigma^2)`` (time-difference
or GNSS-like ranging). With a flat prior on ``c`` the offset integrates out in closed
form: with residuals ``r_j = z_j - d_j(x)`` over the ``n`` observed ranges and their
mean ``r_bar``,

    log p(z | x) = -sum_j (r_j - r_bar)^2 / (2 sigma^2) - (n - 1) log sigma
                   - (n - 1)/2 log 2 pi - 1/2 log n,

so a particle is scored by how well the ranges' *differences* fit, whatever the clock
(``0`` for ``n <= 1``: one pseudorange says nothing about the position). The value does
not change when a constant is added to an epoch's pseudoranges, so subtract a large
common part (the epoch's first pseudorange, say) before the ranges become float32.

Example:
    >>> anchors = jnp.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
    >>> model = UwbRangeModel.create(range_std=0.05, offset=0.1, outlier_weight=0.02)
    >>> z = model.sample(jax.random.key(0), jnp.array([1.0, 2.0, 0.0]), anchors)  # [4, 1]
    >>> model.log_likelihood(z, jnp.zeros((100, 3)), anchors).shape
    (100,)
    >>> pseudo = PseudorangeModel.create(range_std=0.1)
    >>> clock = 250.0                    # the same unknown offset on every range
    >>> truth = jnp.array([[1.0, 2.0]])
    >>> ranges = jnp.linalg.norm(anchors - truth, axis=1) + clock
    >>> scores = pseudo.log_likelihood(ranges, jnp.array([[1.0, 2.0], [2.0, 2.0]]), anchors)
    >>> bool(scores[0] > scores[1])
    True
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Bool, Float, PRNGKeyArray

from jaxloc._validation import check_shape, static_number

__all__ = ["PseudorangeModel", "UwbRangeModel", "UwbRanges", "tag_anchor_distances"]

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


class UwbRanges(NamedTuple):
    """Ranges ``[L, K]`` (anchor, tag) and which of them were measured."""

    ranges: Float[Array, "L K"]
    mask: Bool[Array, "L K"]


def _safe_norm(squared):
    positive = squared > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, squared, 1.0)), 0.0)


def tag_anchor_distances(
    particles: Float[Array, "N D"], anchors: Float[Array, "L A"], tags: Float[Array, "K 3"]
) -> Float[Array, "N L K"]:
    """``d_lk`` of the module docstring for every particle, ``[N, L, K]``.

    Args:
        particles: poses ``[N, 3]`` ``(x, y, theta)``, or positions ``[N, 2]`` (then
            every tag must sit at the body origin in x and y).
        anchors: ``[L, 2]`` or ``[L, 3]`` (with heights).
        tags: ``[K, 3]`` body-frame tag offsets ``(t_x, t_y, t_z)``.
    """
    x, y = particles[:, 0, None], particles[:, 1, None]  # [N, 1]
    if particles.shape[1] >= 3:
        cos, sin = jnp.cos(particles[:, 2, None]), jnp.sin(particles[:, 2, None])
        tx = x + cos * tags[None, :, 0] - sin * tags[None, :, 1]  # [N, K]
        ty = y + sin * tags[None, :, 0] + cos * tags[None, :, 1]
    else:
        tx = jnp.broadcast_to(x, (x.shape[0], tags.shape[0]))
        ty = jnp.broadcast_to(y, tx.shape)
    dx = tx[:, None, :] - anchors[None, :, 0, None]  # [N, L, K]
    dy = ty[:, None, :] - anchors[None, :, 1, None]
    height = anchors[:, 2] if anchors.shape[1] == 3 else jnp.zeros(anchors.shape[0], tx.dtype)
    dz = height[:, None] - tags[None, :, 2]  # [L, K]
    return _safe_norm(dx * dx + dy * dy + (dz * dz)[None])


def _observed(observation, shape, dtype):
    """``(ranges, mask)`` of an observation: ``[L, K]`` / ``[L]`` ranges (NaN: missing)
    or :class:`UwbRanges`, checked against ``shape = (L, K)``."""
    if isinstance(observation, UwbRanges):
        ranges, mask = jnp.asarray(observation.ranges, dtype), jnp.asarray(observation.mask, bool)
    else:
        ranges = jnp.asarray(observation, dtype)
        mask = jnp.ones(ranges.shape, bool)
    if ranges.ndim == 1 and shape[1] == 1:
        ranges, mask = ranges[:, None], mask[:, None]
    if ranges.shape != shape or mask.shape != shape:
        raise ValueError(
            f"UWB ranges (and mask) must have shape [L, K] = {list(shape)} (anchors, tags), "
            f"got {ranges.shape} and {mask.shape}"
        )
    mask = mask & jnp.isfinite(ranges)
    return jnp.where(mask, ranges, 0.0), mask


def _anchors(stored, world):
    anchors = stored if world is None else world
    if anchors is None:
        raise ValueError("UWB models need anchor positions: pass world=[L, 2 or 3] or anchors=")
    anchors = jnp.asarray(anchors)
    if anchors.ndim != 2 or anchors.shape[1] not in (2, 3) or anchors.shape[0] < 1:
        raise ValueError(f"anchors must have shape [L, 2] or [L, 3], got {anchors.shape}")
    return anchors


def _check_particles(particles, tags):
    check_shape("particles", particles, "N D", dtype="real")
    if particles.shape[1] < 2:
        raise ValueError(
            f"particles must be [N, 2] positions or [N, 3] poses, got {particles.shape}"
        )
    if tags is not None and particles.shape[1] == 2 and np.any(np.asarray(tags)[:, :2] != 0):
        raise ValueError("tags off the body origin need poses [N, 3] with a heading, got positions")


def _link_array(name, value):
    array = np.asarray(value, np.float64)
    if not np.all(np.isfinite(array)) or array.ndim > 2:
        raise ValueError(f"UWB {name} must be a finite scalar, [L] or [L, K], got {value!r}")
    return array


@struct.dataclass
class UwbRangeModel:
    """The UWB range mixture of the module docstring; build with :meth:`create`.

    Fields (learnable pytree leaves): ``offset`` ``b`` and ``log_scale`` ``log s``
    (scalars, ``[L]`` per anchor or ``[L, K]`` per link), ``log_std`` and
    ``outlier_logit`` (scalars), optional ``anchors``. Static: ``tags`` (the body-frame
    offsets as a ``K``-tuple of ``(t_x, t_y, t_z)``, geometry, not parameters) and
    ``max_range`` (the outlier's support, metres).
    """

    offset: Float[Array, "..."]
    log_scale: Float[Array, "..."]
    log_std: Float[Array, ""]
    outlier_logit: Float[Array, ""]
    anchors: Float[Array, "L A"] | None = None
    tags: tuple = struct.field(pytree_node=False, default=((0.0, 0.0, 0.0),))
    max_range: float = struct.field(pytree_node=False, default=30.0)

    @classmethod
    def create(
        cls,
        range_std: float = 0.1,
        offset=0.0,
        scale=1.0,
        outlier_weight: float = 0.05,
        max_range: float = 30.0,
        tags=None,
        anchors=None,
        dtype=jnp.float32,
    ) -> UwbRangeModel:
        """Build from readable values.

        Args:
            range_std: ``sigma > 0`` (metres).
            offset: ``b`` (metres): a scalar, ``[L]`` or ``[L, K]``.
            scale: ``s > 0``, shaped like ``offset``'s options.
            outlier_weight: ``w`` in ``(0, 1)``.
            max_range: ``r_max > 0``: outliers are uniform on ``[0, r_max]``.
            tags: ``[K, 3]`` (or ``[K, 2]``, height 0) body-frame offsets; default one
                tag at the origin.
            anchors: optional ``[L, 2]`` or ``[L, 3]``, used when ``log_likelihood``
                gets no ``world``.

        Raises:
            ValueError: a value out of range or of the wrong shape (one line naming it).
        """
        std = static_number("UWB range_std", range_std, low=0.0, low_open=True)
        w = static_number("UWB outlier_weight", outlier_weight, low=0.0, high=1.0, low_open=True)
        if w == 1.0:
            raise ValueError("UWB outlier_weight must be in (0, 1), got 1.0")
        r_max = static_number("UWB max_range", max_range, low=0.0, low_open=True)
        offsets, scales = _link_array("offset", offset), _link_array("scale", scale)
        if np.any(scales <= 0):
            raise ValueError(f"UWB scale must be > 0, got {scale!r}")
        tag_array = np.zeros((1, 3)) if tags is None else np.asarray(tags, np.float64)
        if tag_array.ndim != 2 or tag_array.shape[1] not in (2, 3) or len(tag_array) < 1:
            raise ValueError(f"UWB tags must have shape [K, 2] or [K, 3], got {tag_array.shape}")
        if tag_array.shape[1] == 2:
            tag_array = np.concatenate([tag_array, np.zeros((len(tag_array), 1))], axis=1)
        stored = (
            None if anchors is None else jnp.asarray(_anchors(np.asarray(anchors), None), dtype)
        )
        return cls(
            jnp.asarray(offsets, dtype), jnp.asarray(np.log(scales), dtype),
            jnp.asarray(math.log(std), dtype), jnp.asarray(math.log(w / (1 - w)), dtype),
            stored, tuple(tuple(float(v) for v in row) for row in tag_array), r_max,
        )  # fmt: skip

    @property
    def range_std(self) -> Float[Array, ""]:
        return jnp.exp(self.log_std)

    @property
    def scale(self) -> Float[Array, "..."]:
        return jnp.exp(self.log_scale)

    @property
    def outlier_weight(self) -> Float[Array, ""]:
        return jax.nn.sigmoid(self.outlier_logit)

    def _links(self, value, shape, dtype):
        """``value`` (scalar, ``[L]`` or ``[L, K]``) as ``[]`` or ``[1, L, K or 1]``."""
        value = jnp.asarray(value, dtype)
        if value.ndim == 1:
            value = value[:, None]
        if value.ndim and (value.shape[0] != shape[0] or value.shape[1] not in (1, shape[1])):
            raise ValueError(
                f"UWB offset / scale of shape {value.shape} does not fit {shape[0]} anchors "
                f"x {shape[1]} tags"
            )
        return value[None] if value.ndim else value

    def expected_ranges(
        self, particles: Float[Array, "N D"], world: Float[Array, "L A"] | None = None
    ) -> Float[Array, "N L K"]:
        """``s_lk d_lk(x) + b_lk`` for every particle, ``[N, L, K]``."""
        particles = jnp.asarray(particles)
        _check_particles(particles, self.tags)
        anchors = _anchors(self.anchors, world).astype(particles.dtype)
        tags = jnp.asarray(self.tags, particles.dtype)
        distances = tag_anchor_distances(particles, anchors, tags)
        shape = distances.shape[1:]
        scale = self._links(jnp.exp(self.log_scale), shape, particles.dtype)
        offset = self._links(self.offset, shape, particles.dtype)
        return scale * distances + offset

    def correct(self, ranges: Float[Array, "... L K"]) -> Float[Array, "... L K"]:
        """``(z - b) / s``: ranges with the model's offset and scale taken out, for a
        solver that models neither (``[..., L, K]``, ``[L]`` or ``[L, K]`` offsets)."""
        ranges = jnp.asarray(ranges)
        shape = ranges.shape[-2:]
        offset = self._links(self.offset, shape, ranges.dtype)
        scale = self._links(jnp.exp(self.log_scale), shape, ranges.dtype)
        if offset.ndim:  # [1, L, K or 1] -> one leading 1 per leading axis of the ranges
            lead = (1,) * (ranges.ndim - 2)
            offset = offset.reshape(lead + offset.shape[1:])
            scale = scale.reshape(lead + scale.shape[1:])
        return (ranges - offset) / scale

    def _components(self, observation, particles, world):
        """``(log (1 - w) N(z; s d + b, sigma^2), log w / r_max, mask)`` per particle and
        link, ``[N, L, K]`` (the mask ``[1, L, K]``)."""
        expected = self.expected_ranges(particles, world)
        dtype = expected.dtype
        ranges, mask = _observed(observation, expected.shape[1:], dtype)
        log_std, logit = jnp.asarray(self.log_std, dtype), jnp.asarray(self.outlier_logit, dtype)
        residual = (ranges[None] - expected) * jnp.exp(-log_std)
        inlier = jax.nn.log_sigmoid(-logit) - 0.5 * residual * residual - log_std - _HALF_LOG_2PI
        return inlier, jax.nn.log_sigmoid(logit) - math.log(self.max_range), mask[None]

    def link_log_likelihood(
        self, observation, particles: Float[Array, "N D"], world=None
    ) -> Float[Array, "N L K"]:
        """``log p(z_lk | x)`` per particle and link, ``0`` where a range is missing."""
        inlier, outlier, mask = self._components(observation, particles, world)
        return jnp.where(mask, jnp.logaddexp(inlier, outlier), 0.0)

    def log_likelihood(
        self,
        observation: Float[Array, "L K"] | UwbRanges,
        particles: Float[Array, "N D"],
        world: Float[Array, "L A"] | None = None,
    ) -> Float[Array, "N"]:
        """``sum_lk observed log p(z_lk | x_i)`` for every particle, ``[N]``.

        Args:
            observation: ranges ``[L, K]`` (``[L]`` with one tag; NaN: missing) or
                :class:`UwbRanges`.
            particles: poses ``[N, 3]`` or positions ``[N, 2]``.
            world: anchors ``[L, 2 or 3]``; ``None`` uses the model's ``anchors``.
        """
        return jnp.sum(self.link_log_likelihood(observation, particles, world), axis=(1, 2))

    def inlier_probability(self, observation, particles, world=None) -> Float[Array, "N L K"]:
        """The posterior probability that each observed range is not an outlier (0 where
        a range is missing), ``[N, L, K]``."""
        inlier, outlier, mask = self._components(observation, particles, world)
        return jnp.where(mask, jax.nn.sigmoid(inlier - outlier), 0.0)

    def sample(
        self, key: PRNGKeyArray, pose: Float[Array, "D"], world: Float[Array, "L A"] | None = None
    ) -> Float[Array, "L K"]:
        """One epoch of ranges ``[L, K]`` from ``pose`` (``[3]`` or ``[2]``)."""
        pose = jnp.asarray(pose, jnp.result_type(float))
        expected = self.expected_ranges(pose[None], world)[0]
        k_noise, k_out, k_uniform = jax.random.split(key, 3)
        noise = self.range_std * jax.random.normal(k_noise, expected.shape, expected.dtype)
        outlier = jax.random.bernoulli(k_out, self.outlier_weight, expected.shape)
        uniform = jax.random.uniform(k_uniform, expected.shape, expected.dtype, 0.0, self.max_range)
        return jnp.where(outlier, uniform, expected + noise)


@struct.dataclass
class PseudorangeModel:
    """Pseudoranges with one unknown clock offset per epoch, integrated out (module
    docstring); build with :meth:`create`. Field: ``log_std`` (learnable); optional
    ``anchors [L, 2 or 3]`` used when ``log_likelihood`` gets no ``world``."""

    log_std: Float[Array, ""]
    anchors: Float[Array, "L A"] | None = None

    @classmethod
    def create(cls, range_std: float = 0.1, anchors=None, dtype=jnp.float32) -> PseudorangeModel:
        """Build from ``range_std > 0`` (metres) and optional anchors.

        Raises:
            ValueError: ``range_std`` not a positive number, anchors of the wrong shape.
        """
        std = static_number("pseudorange range_std", range_std, low=0.0, low_open=True)
        stored = (
            None if anchors is None else jnp.asarray(_anchors(np.asarray(anchors), None), dtype)
        )
        return cls(jnp.asarray(math.log(std), dtype), stored)

    @property
    def range_std(self) -> Float[Array, ""]:
        return jnp.exp(self.log_std)

    def log_likelihood(
        self,
        observation: Float[Array, "L"] | UwbRanges,
        particles: Float[Array, "N D"],
        world: Float[Array, "L A"] | None = None,
    ) -> Float[Array, "N"]:
        """The clock-marginal log-likelihood of the module docstring, ``[N]``.

        Args:
            observation: pseudoranges ``[L]`` (NaN: missing) or :class:`UwbRanges` with
                ``[L, 1]`` ranges and mask.
            particles: positions ``[N, 2]`` or poses ``[N, 3]`` (the heading is unused).
            world: anchors; ``None`` uses the model's ``anchors``.
        """
        particles = jnp.asarray(particles)
        _check_particles(particles, None)
        anchors = _anchors(self.anchors, world).astype(particles.dtype)
        tag = jnp.zeros((1, 3), particles.dtype)
        distances = tag_anchor_distances(particles[:, :2], anchors, tag)[..., 0]  # [N, L]
        ranges, mask = _observed(observation, (anchors.shape[0], 1), particles.dtype)
        ranges, mask = ranges[:, 0], mask[:, 0]
        n = jnp.sum(mask).astype(particles.dtype)
        residual = jnp.where(mask[None], ranges[None] - distances, 0.0)
        mean = jnp.sum(residual, axis=1, keepdims=True) / jnp.maximum(n, 1.0)
        centred = jnp.where(mask[None], residual - mean, 0.0)
        log_std = jnp.asarray(self.log_std, particles.dtype)
        spread = jnp.sum(centred * centred, axis=1) * jnp.exp(-2.0 * log_std)
        dof = jnp.maximum(n - 1.0, 0.0)
        value = -0.5 * spread - dof * (log_std + _HALF_LOG_2PI) - 0.5 * jnp.log(jnp.maximum(n, 1.0))
        return jnp.where(n > 1, value, 0.0)


def range_residuals(
    ranges: Float[Array, "T L K"],
    poses: Float[Array, "T D"],
    anchors: Float[Array, "L A"],
    tags: Float[Array, "K 3"] | None = None,
    clock: bool = False,
) -> Float[Array, "T L K"]:
    """``z_tlk - d_lk(x_t)``: how far each range is from the geometry at known poses
    (NaN where a range is missing). With ``clock`` (pseudoranges) each epoch's mean
    residual is taken out: what is left is what no common clock offset explains.

    Example:
        >>> anchors = jnp.array([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0]])
        >>> z = jnp.array([[[5.1], [3.0], [4.0]]]) + 100.0     # a 100 m clock offset
        >>> r = range_residuals(z, jnp.array([[4.0, 3.0]]), anchors, clock=True)
        >>> [round(float(v), 3) for v in r.ravel()]
        [0.067, -0.033, -0.033]
    """
    poses = jnp.asarray(poses)
    tags = jnp.zeros((1, 3), poses.dtype) if tags is None else jnp.asarray(tags, poses.dtype)
    _check_particles(poses, tags)
    distances = tag_anchor_distances(poses, jnp.asarray(anchors, poses.dtype), tags)
    ranges = jnp.asarray(ranges, poses.dtype)
    if ranges.shape != distances.shape:
        raise ValueError(
            f"ranges must have shape [T, L, K] = {list(distances.shape)} (poses, anchors, "
            f"tags), got {ranges.shape}"
        )
    residuals = ranges - distances
    if clock:
        residuals = residuals - jnp.nanmean(residuals, axis=(1, 2), keepdims=True)
    return residuals


__all__ += ["range_residuals"]
