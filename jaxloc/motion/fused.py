"""A motion prior from the laser: scan-matched increments, alone or fused with the wheels.

Wheel odometry fails in ways the laser does not: readings go missing, or drift and
reverse along a stretch. A scan matcher (:mod:`jaxloc.solvers.scan_matching`) gives an
independent increment ``l`` with a covariance ``S_l``. :func:`motion_priors` turns the
two sources into one control per step, :class:`MotionPrior`, and
:class:`FusedMotionModel` moves particles with it, behind the usual motion-model
interface (``sample(key, poses, control)``, ``log_prob(new_poses, poses, control)``), so
the filter, calibration and Monte Carlo code take it unchanged.

A Gaussian step (``gaussian`` true) moves each particle by the increment plus
robot-frame noise,

    x' = x (+) (u + e),   e ~ N(0, k S + diag(floor^2)),

(``k`` = ``inflation``, ``floor`` = ``floor_std``); otherwise the ``base`` model moves it
with the wheel control ``(increment, missing)``, e.g. a
:class:`~jaxloc.motion.MissingOdometryMotionModel`.

The wheel increment's covariance is the odometry model's noise propagated to first order
(:func:`odometry_covariance`): with ``u = (t cos r1, t sin r1, r1 + r2)``,

    S_w = J diag(s_rot1^2, s_trans^2, s_rot2^2) J^T,
    J = [[-t sin r1, cos r1, 0], [t cos r1, sin r1, 0], [1, 0, 1]].

``source="fused"``, where both increments exist and they agree (the Mahalanobis
distance ``d^T (S_w + S_l)^-1 d`` of ``d = l - w`` at most ``gate``), takes the
information-weighted mean ``S = (S_w^-1 + S_l^-1)^-1``, ``u = w + S S_l^-1 d``
(``agreed="fuse"``) or keeps the wheel step (``agreed="wheel"``: the laser then only
stands in for wheels that are missing or disagree, :func:`agreeing_steps`); where they
disagree it trusts the laser.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Bool, Float, PRNGKeyArray

from jaxloc import geometry
from jaxloc._validation import check_shape, static_number
from jaxloc.motion.odometry import OdometryMotionModel, check_move, check_poses, decompose_odometry

__all__ = [
    "AGREED_STEPS",
    "MOTION_SOURCES",
    "FusedMotionModel",
    "MotionPrior",
    "agreeing_steps",
    "motion_priors",
    "odometry_covariance",
]

MOTION_SOURCES = ("wheel", "laser", "fused")
AGREED_STEPS = ("fuse", "wheel")
# The 99 % point of the chi-square distribution with 3 degrees of freedom.
CHI2_3DOF_99 = 11.344866730144373


class MotionPrior(NamedTuple):
    """One step's control for :class:`FusedMotionModel` (``[T, ...]`` for a log).

    Attributes:
        increment: ``[3]`` ``(dx, dy, dtheta)`` in the frame of the previous pose.
        covariance: ``[3, 3]`` the increment's covariance (used where ``gaussian``).
        gaussian: ``[]`` move by ``N(increment, covariance)``; else by the base model.
        missing: ``[]`` no wheel reading (for the base model's ``(increment, missing)``).
    """

    increment: Float[Array, "3"]
    covariance: Float[Array, "3 3"]
    gaussian: Bool[Array, ""]
    missing: Bool[Array, ""]


def _check_prior(control) -> None:
    if not isinstance(control, MotionPrior):
        raise ValueError(
            f"control must be a MotionPrior (see jaxloc.motion.motion_priors), "
            f"got {type(control).__name__}"
        )
    check_shape("control increment", control.increment, "3", note="(dx, dy, dtheta)")
    check_shape("control covariance", control.covariance, "3 3")
    check_shape("control gaussian", control.gaussian, "", dtype="bool")
    check_shape("control missing", control.missing, "", dtype="bool")


def odometry_covariance(
    model: OdometryMotionModel, increments: Float[Array, "... 3"]
) -> Float[Array, "... 3 3"]:
    """First-order covariance ``J diag(s^2) J^T`` of the odometry model's increment.

    ``s`` are the model's noise standard deviations of ``(rot1, trans, rot2)`` for each
    increment (:meth:`OdometryMotionModel.noise_std`), ``J`` the Jacobian of
    ``(t cos r1, t sin r1, r1 + r2)`` (module docstring).

    Example:
        >>> model = OdometryMotionModel.create(alphas=(0.01, 0.01, 0.01, 0.01))
        >>> cov = odometry_covariance(model, jnp.array([1.0, 0.0, 0.0]))
        >>> [round(float(v), 4) for v in jnp.diag(cov)]    # along, across, heading
        [0.01, 0.01, 0.02]
    """
    check_shape("increments", increments, "... 3", note="(dx, dy, dtheta)")
    rot1, trans, rot2 = decompose_odometry(increments, model.min_translation)
    s_rot1, s_trans, s_rot2 = model.noise_std(rot1, trans, rot2)
    c, s = jnp.cos(rot1), jnp.sin(rot1)
    zero, one = jnp.zeros_like(c), jnp.ones_like(c)
    jacobian = jnp.stack(
        [
            jnp.stack([-trans * s, c, zero], axis=-1),
            jnp.stack([trans * c, s, zero], axis=-1),
            jnp.stack([one, zero, one], axis=-1),
        ],
        axis=-2,
    )
    variances = jnp.stack([s_rot1**2, s_trans**2, s_rot2**2], axis=-1)
    return jnp.einsum("...ik,...k,...jk->...ij", jacobian, variances, jacobian)


def motion_priors(
    wheel_increments: Float[Array, "T 3"],
    wheel_missing: Bool[Array, "T"],
    laser_increments: Float[Array, "T 3"],
    laser_covariances: Float[Array, "T 3 3"],
    laser_no_match: Bool[Array, "T"],
    wheel_model: OdometryMotionModel,
    source: str = "fused",
    gate: float = CHI2_3DOF_99,
    agreed: str = "fuse",
) -> MotionPrior:
    """Per-step controls for :class:`FusedMotionModel` from wheel and laser increments.

    - ``"wheel"``: the wheel control everywhere (the base model moves the particles).
    - ``"laser"``: the scan-matched increment where it matched, else the wheel control.
    - ``"fused"``: where both exist and agree within ``gate`` (Mahalanobis distance
      squared), their information-weighted mean; where they disagree, or the wheel
      reading is missing, the laser; where the laser found no match, the wheel control.

    Args:
        wheel_increments: ``[T, 3]`` odometry increments (guesses where missing).
        wheel_missing: ``[T]`` no odometry reading in that step.
        laser_increments: ``[T, 3]`` scan-matched increments.
        laser_covariances: ``[T, 3, 3]`` their covariances.
        laser_no_match: ``[T]`` the scan matcher found no match.
        wheel_model: the odometry model that gives the wheels' covariance
            (:func:`odometry_covariance`).
        source: one of ``"wheel"``, ``"laser"``, ``"fused"``.
        gate: the largest squared Mahalanobis distance at which the two are fused.
        agreed: ``source="fused"`` where the two agree: ``"fuse"``, the
            information-weighted step ``N(u, S)``; ``"wheel"``, the wheel control, moved
            by the base model as with ``source="wheel"`` (the laser then only replaces
            wheels that disagree with it or are missing).

    Returns:
        A :class:`MotionPrior` with ``[T, ...]`` fields.
    """
    if source not in MOTION_SOURCES:
        raise ValueError(
            f"motion source must be one of {', '.join(MOTION_SOURCES)}, got {source!r}"
        )
    if agreed not in AGREED_STEPS:
        raise ValueError(f"agreed must be one of {', '.join(AGREED_STEPS)}, got {agreed!r}")
    wheel, missing, laser, laser_cov, no_match, wheel_cov = _inputs(
        wheel_increments,
        wheel_missing,
        laser_increments,
        laser_covariances,
        laser_no_match,
        wheel_model,
        gate,
    )
    if source == "wheel":
        return MotionPrior(wheel, wheel_cov, jnp.zeros_like(missing), missing)
    matched = ~no_match
    if source == "laser":
        increment = jnp.where(matched[:, None], laser, wheel)
        covariance = jnp.where(matched[:, None, None], laser_cov, wheel_cov)
        return MotionPrior(increment, covariance, matched, missing)
    combined, solved, fuse = _agreement(wheel, missing, laser, laser_cov, no_match, wheel_cov, gate)
    # S = S_w (S_w + S_l)^-1 S_l and S S_l^-1 d = S_w (S_w + S_l)^-1 d: one solve each,
    # no inverse of a near-singular laser covariance.
    fused_cov = wheel_cov @ jnp.linalg.solve(combined, laser_cov)
    fused_cov = 0.5 * (fused_cov + jnp.swapaxes(fused_cov, -1, -2))
    fused = wheel + jnp.einsum("tij,tj->ti", wheel_cov, solved)
    fused = fused.at[:, 2].set(geometry.wrap_angle(fused[:, 2]))
    increment = jnp.where(fuse[:, None], fused, jnp.where(matched[:, None], laser, wheel))
    covariance = jnp.where(
        fuse[:, None, None], fused_cov, jnp.where(matched[:, None, None], laser_cov, wheel_cov)
    )
    if agreed == "wheel":
        increment = jnp.where(fuse[:, None], wheel, increment)
        covariance = jnp.where(fuse[:, None, None], wheel_cov, covariance)
        return MotionPrior(increment, covariance, matched & ~fuse, missing)
    return MotionPrior(increment, covariance, matched, missing)


def _inputs(wheel, missing, laser, laser_cov, no_match, wheel_model, gate):
    """The checked arguments of :func:`motion_priors` as arrays of the wheels' dtype, and
    the wheels' covariance."""
    static_number("gate", gate, low=0.0, low_open=True)
    sizes = {}
    check_shape("wheel_increments", wheel, "T 3", sizes=sizes, dtype="float")
    check_shape("wheel_missing", missing, "T", sizes=sizes, dtype="bool")
    check_shape("laser_increments", laser, "T 3", sizes=sizes, dtype="float")
    check_shape("laser_covariances", laser_cov, "T 3 3", sizes=sizes, dtype="float")
    check_shape("laser_no_match", no_match, "T", sizes=sizes, dtype="bool")
    wheel = jnp.asarray(wheel)
    return (
        wheel,
        jnp.asarray(missing),
        jnp.asarray(laser, wheel.dtype),
        jnp.asarray(laser_cov, wheel.dtype),
        jnp.asarray(no_match),
        odometry_covariance(wheel_model, wheel),
    )


def _agreement(wheel, missing, laser, laser_cov, no_match, wheel_cov, gate):
    """``S_w + S_l``, ``(S_w + S_l)^-1 d`` with ``d = l - w`` (heading wrapped), and the
    steps where both increments exist and ``d^T (S_w + S_l)^-1 d <= gate``."""
    difference = laser - wheel
    difference = difference.at[:, 2].set(geometry.wrap_angle(difference[:, 2]))
    combined = wheel_cov + laser_cov
    solved = jnp.linalg.solve(combined, difference[..., None])[..., 0]
    distance = jnp.einsum("ti,ti->t", difference, solved)
    return combined, solved, ~no_match & ~missing & (distance <= gate)


def agreeing_steps(
    wheel_increments: Float[Array, "T 3"],
    wheel_missing: Bool[Array, "T"],
    laser_increments: Float[Array, "T 3"],
    laser_covariances: Float[Array, "T 3 3"],
    laser_no_match: Bool[Array, "T"],
    wheel_model: OdometryMotionModel,
    gate: float = CHI2_3DOF_99,
) -> Bool[Array, "T"]:
    """``[T]`` the steps where both increments exist and agree within ``gate`` (the squared
    Mahalanobis distance of module doc): where :func:`motion_priors` with
    ``source="fused"`` applies ``agreed``. Arguments as :func:`motion_priors`."""
    wheel, missing, laser, laser_cov, no_match, wheel_cov = _inputs(
        wheel_increments,
        wheel_missing,
        laser_increments,
        laser_covariances,
        laser_no_match,
        wheel_model,
        gate,
    )
    return _agreement(wheel, missing, laser, laser_cov, no_match, wheel_cov, gate)[2]


@struct.dataclass
class FusedMotionModel:
    """Gaussian robot-frame steps where the control says so, the ``base`` model elsewhere.

    ``base`` takes the control ``(increment, missing)``
    (:class:`~jaxloc.motion.MissingOdometryMotionModel`); ``inflation`` scales the
    control's covariance and ``floor_std`` ``[3]`` is added in quadrature (module
    docstring), so a sharp scan match still spreads the particles.

    ``base_fraction`` ``a`` makes a Gaussian step a mixture: each particle moves by the base
    model with probability ``a`` (independently per particle), so a wrong scan match does
    not drag every particle along, ``p(x' | x) = (1 - a) N(...) + a p_base(x' | x)``.

    Example:
        >>> from jaxloc.motion import MissingOdometryMotionModel
        >>> model = FusedMotionModel.create(
        ...     MissingOdometryMotionModel.create(OdometryMotionModel.create()))
        >>> step = MotionPrior(jnp.array([0.5, 0.0, 0.0]), 0.01 * jnp.eye(3),
        ...                    jnp.bool_(True), jnp.bool_(False))
        >>> moved = model.sample(jax.random.key(0), jnp.zeros((2000, 3)), step)
        >>> [round(float(v), 1) for v in moved.mean(axis=0)], round(float(moved[:, 0].std()), 2)
        ([0.5, 0.0, 0.0], 0.1)
    """

    base: Any
    inflation: float = struct.field(pytree_node=False, default=1.0)
    floor_std: tuple[float, float, float] = struct.field(
        pytree_node=False, default=(0.01, 0.01, 0.005)
    )
    base_fraction: float = struct.field(pytree_node=False, default=0.0)

    @classmethod
    def create(cls, base, inflation: float = 1.0, floor_std=(0.01, 0.01, 0.005), base_fraction=0.0):
        """Check and build; ``inflation > 0``, ``floor_std`` three positive numbers,
        ``base_fraction`` in ``[0, 1)``."""
        if not (isinstance(base_fraction, int | float) and 0 <= base_fraction < 1):
            raise ValueError(f"fused motion base_fraction must be in [0, 1), got {base_fraction!r}")
        if not (isinstance(inflation, int | float) and math.isfinite(inflation) and inflation > 0):
            raise ValueError(f"fused motion inflation must be a positive number, got {inflation!r}")
        values = tuple(float(v) for v in floor_std)
        if len(values) != 3 or any(not math.isfinite(v) or v <= 0 for v in values):
            raise ValueError(f"fused motion floor_std must be 3 positive numbers, got {floor_std}")
        return cls(base, float(inflation), values, float(base_fraction))

    def step_covariance(self, control: MotionPrior) -> Float[Array, "3 3"]:
        """``k S + diag(floor^2)``: the covariance of a Gaussian step's noise ``e``."""
        floor = jnp.asarray(self.floor_std, control.covariance.dtype)
        return self.inflation * control.covariance + jnp.diag(floor * floor)

    def sample(
        self, key: PRNGKeyArray, poses: Float[Array, "N 3"], control: MotionPrior
    ) -> Float[Array, "N 3"]:
        """``x' = x (+) (u + e)`` where ``control.gaussian``, else the base model's draw."""
        check_poses(poses)
        _check_prior(control)
        key_base, key_step = jax.random.split(key)
        moved = self.base.sample(key_base, poses, (control.increment, control.missing))
        chol = jnp.linalg.cholesky(self.step_covariance(control).astype(poses.dtype))
        noise = jax.random.normal(key_step, poses.shape, poses.dtype) @ chol.T
        stepped = geometry.compose(poses, control.increment[None, :] + noise)
        if self.base_fraction > 0:
            key_pick = jax.random.fold_in(key, 1)
            to_base = jax.random.uniform(key_pick, poses.shape[:1]) < self.base_fraction
            stepped = jnp.where(to_base[:, None], moved, stepped)
        return jnp.where(control.gaussian, stepped, moved)

    def log_prob(
        self, new_poses: Float[Array, "N 3"], poses: Float[Array, "N 3"], control: MotionPrior
    ) -> Float[Array, "N"]:
        """``log N(relative_pose(x, x') - u; 0, k S + diag(floor^2))`` (the heading
        difference wrapped) where ``control.gaussian``, else the base model's."""
        check_move(new_poses, poses)
        _check_prior(control)
        error = geometry.relative_pose(poses, new_poses) - control.increment[None, :]
        error = error.at[:, 2].set(geometry.wrap_angle(error[:, 2]))
        chol = jnp.linalg.cholesky(self.step_covariance(control).astype(poses.dtype))
        white = jax.scipy.linalg.solve_triangular(chol, error.T, lower=True).T
        gaussian = (
            -0.5 * jnp.sum(white * white, axis=-1)
            - jnp.sum(jnp.log(jnp.diag(chol)))
            - 1.5 * math.log(2 * math.pi)
        )
        base = self.base.log_prob(new_poses, poses, (control.increment, control.missing))
        if self.base_fraction > 0:
            gaussian = jnp.logaddexp(
                math.log1p(-self.base_fraction) + gaussian, math.log(self.base_fraction) + base
            )
        return jnp.where(control.gaussian, gaussian, base)
