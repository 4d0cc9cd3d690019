"""Exact Kalman filter for the linear-Gaussian state-space model, with its log-evidence.

Model (the one of :class:`jaxloc.motion.linear.LinearGaussianMotionModel` and
:class:`jaxloc.sensors.linear.LinearGaussianSensor`):

    x_0 ~ N(m0, P0),
    x_t = A x_{t-1} + b_t + w_t,   w_t ~ N(0, Q),     t = 1..T,
    z_t = H x_t + v_t,             v_t ~ N(0, R).

Convention (the one of :func:`jaxloc.filters.particle_filter`, whose step first moves
the particles with the motion model and then weights them with the observation,
starting from the initial particles): ``m0, P0`` describe ``x_0``, *before* the first
motion, and there is no observation of ``x_0``. Every step ``t = 1..T`` is
predict-then-update:

    predict:  m- = A m_{t-1} + b_t,            P- = A P_{t-1} A^T + Q
    update:   S = H P- H^T + R,  K = P- H^T S^-1,
              m_t = m- + K (z_t - H m-),       P_t = (I - K H) P- (I - K H)^T + K R K^T

(Joseph form, symmetric and positive semi-definite in floating point). The
log-evidence is the sum of the predictive log-densities

    log p(z_1:T) = sum_t log N(z_t; H m-, S),

computed with a Cholesky factor of ``S`` (``S = L L^T``):
``log N = -1/2 |L^-1 r|^2 - sum log diag L - K/2 log 2 pi``. Everything is pure
``jnp`` inside a ``lax.scan``: jit-able, vmap-able and differentiable
(``jax.grad`` of the log-evidence w.r.t. any parameter).

Example:
    >>> zs = jnp.array([[0.5], [0.3], [-0.2]])                      # [T, K], T = 3, K = 1
    >>> A, Q, H, R = jnp.array([[0.9]]), jnp.array([[0.25]]), jnp.eye(1), jnp.array([[0.49]])
    >>> means, covs, log_z = kalman_filter(A, None, Q, H, R, jnp.zeros(1), jnp.eye(1), zs)
    >>> means.shape, covs.shape, round(float(log_z), 4)
    ((3, 1), (3, 1, 1), -3.1524)
    >>> from jaxloc.motion.linear import LinearGaussianMotionModel
    >>> from jaxloc.sensors.linear import LinearGaussianSensor
    >>> motion = LinearGaussianMotionModel.create(A, noise_std=0.5)     # Q = 0.5^2
    >>> sensor = LinearGaussianSensor.create(H, noise_std=0.7)          # R = 0.7^2
    >>> _, _, log_z = kalman_filter_from_models(motion, sensor, jnp.zeros(1), jnp.eye(1), zs)
    >>> round(float(log_z), 4)
    -3.1524
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
from jax.scipy.linalg import cho_solve, solve_triangular
from jaxtyping import Array, Float

__all__ = ["kalman_filter", "kalman_filter_from_models"]

_LOG_2PI = math.log(2.0 * math.pi)


def _symmetrize(matrix):
    return 0.5 * (matrix + matrix.T)


def kalman_filter(
    A: Float[Array, "D D"],
    b_seq: Float[Array, "T D"] | None,
    Q: Float[Array, "D D"],
    H: Float[Array, "K D"],
    R: Float[Array, "K K"],
    m0: Float[Array, "D"],
    P0: Float[Array, "D D"],
    observations: Float[Array, "T K"],
) -> tuple[Float[Array, "T D"], Float[Array, "T D D"], Float[Array, ""]]:
    """Filter ``observations`` ``z_1..z_T`` (predict-then-update from ``x_0 ~ N(m0, P0)``).

    Args:
        A: transition ``[D, D]``.
        b_seq: per-step offsets ``b_t`` ``[T, D]`` (e.g. ``B u_t``) or ``None`` (zero).
        Q: motion noise covariance ``[D, D]``.
        H: observation matrix ``[K, D]``.
        R: observation noise covariance ``[K, K]``.
        m0, P0: mean ``[D]`` and covariance ``[D, D]`` of ``x_0``, before the first motion.
        observations: ``[T, K]``.

    Returns:
        ``(means [T, D], covariances [T, D, D], log_evidence)``: the filtered moments of
        ``p(x_t | z_1:t)`` for ``t = 1..T`` and ``log p(z_1:T)``.

    Raises:
        ValueError: inconsistent shapes (checked when tracing).
    """
    A, Q, H, R, m0, P0, observations = (jnp.asarray(x) for x in (A, Q, H, R, m0, P0, observations))
    dtype = jnp.result_type(A, Q, H, R, m0, P0, observations)
    A, Q, H, R, m0, P0, observations = (x.astype(dtype) for x in (A, Q, H, R, m0, P0, observations))
    dim = A.shape[0]
    if A.shape != (dim, dim) or Q.shape != (dim, dim) or P0.shape != (dim, dim):
        raise ValueError(
            f"kalman_filter: A, Q and P0 must be [D, D] and agree, got {A.shape}, {Q.shape}, "
            f"{P0.shape}"
        )
    if m0.shape != (dim,):
        raise ValueError(f"kalman_filter: m0 must be [{dim}], got {m0.shape}")
    if H.ndim != 2 or H.shape[1] != dim:
        raise ValueError(f"kalman_filter: H must be [K, {dim}], got {H.shape}")
    obs_dim = H.shape[0]
    if R.shape != (obs_dim, obs_dim):
        raise ValueError(f"kalman_filter: R must be [{obs_dim}, {obs_dim}], got {R.shape}")
    if observations.ndim != 2 or observations.shape[1] != obs_dim:
        raise ValueError(
            f"kalman_filter: observations must be [T, {obs_dim}], got {observations.shape}"
        )
    num_steps = observations.shape[0]
    if b_seq is None:
        b_seq = jnp.zeros((num_steps, dim), dtype)
    b_seq = jnp.asarray(b_seq, dtype)
    if b_seq.shape != (num_steps, dim):
        raise ValueError(f"kalman_filter: b_seq must be [{num_steps}, {dim}], got {b_seq.shape}")
    eye = jnp.eye(dim, dtype=dtype)

    def step(carry, inputs):
        mean, cov = carry
        b, z = inputs
        # Predict x_t from x_{t-1}.
        mean_pred = A @ mean + b
        cov_pred = _symmetrize(A @ cov @ A.T + Q)
        # Predictive density of z_t and update.
        z_pred = H @ mean_pred
        innovation = z - z_pred
        cross = cov_pred @ H.T  # [D, K]
        s = _symmetrize(H @ cross + R)
        chol = jnp.linalg.cholesky(s)
        whitened = solve_triangular(chol, innovation, lower=True)
        log_density = (
            -0.5 * jnp.sum(whitened * whitened)
            - jnp.sum(jnp.log(jnp.diagonal(chol)))
            - 0.5 * obs_dim * _LOG_2PI
        )
        gain = cho_solve((chol, True), cross.T).T  # P- H^T S^-1, [D, K]
        mean_new = mean_pred + gain @ innovation
        joseph = eye - gain @ H
        cov_new = _symmetrize(joseph @ cov_pred @ joseph.T + gain @ R @ gain.T)
        return (mean_new, cov_new), (mean_new, cov_new, log_density)

    _, (means, covariances, log_densities) = jax.lax.scan(step, (m0, P0), (b_seq, observations))
    return means, covariances, jnp.sum(log_densities)


def kalman_filter_from_models(
    motion: Any,
    sensor: Any,
    m0: Float[Array, "D"],
    P0: Float[Array, "D D"],
    observations: Float[Array, "T K"],
    controls: Float[Array, "T C"] | None = None,
) -> tuple[Float[Array, "T D"], Float[Array, "T D D"], Float[Array, ""]]:
    """:func:`kalman_filter` with ``A, Q, b_t`` of a ``LinearGaussianMotionModel`` and
    ``H, R`` of a ``LinearGaussianSensor`` (``b_t = motion.offset(controls[t])``).

    Differentiable w.r.t. the models' fields (e.g. ``log_noise_std``)."""
    b_seq = None if controls is None else jax.vmap(motion.offset)(controls)
    return kalman_filter(
        motion.transition,
        b_seq,
        motion.noise_covariance,
        sensor.observation_matrix,
        sensor.noise_covariance,
        m0,
        P0,
        observations,
    )
