"""Entropy-regularised optimal-transport resampling.

Corenflos, Thornton, Deligiannidis & Doucet, "Differentiable particle filtering
via entropy-regularized optimal transport" (ICML 2021). Instead of copying
ancestors, the weighted cloud ``(x_i, w_i)`` is *transported* onto the uniform
cloud ``(x_j, 1/N)`` and every new particle is the barycentre of the mass it
receives. The map is deterministic and differentiable in ``x`` and ``w``.

The problem (``a_i = w_i`` the source masses, ``b_j = 1/N`` the target masses)::

    P* = argmin_{P 1 = a, P^T 1 = b}  sum_ij P_ij C_ij + eps KL(P | a b^T),
    C_ij = || z(x_i) - z(x_j) ||^2.

Its solution is ``P_ij = a_i b_j exp((f_i + g_j - C_ij) / eps)`` for the dual
potentials ``f, g``, the fixed point of the log-space Sinkhorn updates::

    f_i = -eps log sum_j b_j exp((g_j - C_ij) / eps)
    g_j = -eps log sum_i a_i exp((f_i - C_ij) / eps)

A logsumexp over ``N x N`` per half-update is expensive (about 13x a
matrix-vector product on a CPU), so the updates are run as *log-domain
stabilised scaling* (Schmitzer 2019): with the stabilised kernel
``K_ij = exp((f_i + g_j - C_ij) / eps)`` and scalings ``u, v`` (start at 1)::

    u_i = 1 / sum_j K_ij b_j v_j,        v_j = 1 / sum_i K_ij a_i u_i,
    P_ij = a_i u_i K_ij v_j b_j,

and ``log u, log v`` are absorbed into the potentials (``f += eps log u``,
``g += eps log v``, i.e. ``K_ij <- u_i K_ij v_j``) before they can over- or
underflow. Epsilon scaling anneals ``eps_k = eps / scaling^k``, ``k = S..0``;
halving ``eps`` after an absorption is ``K <- (u K v)^2`` (``1/scaling``-th
power in general), an elementwise product instead of a new ``exp``. The
kernel is only computed with ``exp`` once, at ``eps_S``, from potentials
``f = 0`` and the hard c-transform ``g_j = min_i (C_ij - eps_S log a_i)``
(so ``max_i a_i K_ij = 1``: no column underflows, however far a particle is).

The new particles are the barycentric projection of the plan::

    y_j = N sum_i P_ij x_i = sum_i P_ij x_i / sum_i P_ij      (exact column sums),

with a circular mean ``atan2(sum_i P_ij sin x_i, sum_i P_ij cos x_i)`` for the
heading dimensions ``angle_dims`` (this is :func:`~jaxloc.filters.differentiable.
convex_combination` with mixing ``N P^T``, computed without forming that
matrix). Output log-weights are ``-log N``; ``ancestors_j = argmax_i P_ij``.

Cost geometry: coordinates are standardised so one ``epsilon`` suits clouds of
any size: every linear dimension is centred and divided by its standard
deviation, and every heading is embedded as the chord ``(cos t, sin t)`` (so
``+pi`` and ``-pi`` are close: ``|e_i - e_j|^2 = 2 - 2 cos(t_i - t_j)``) and
divided by the root of the total variance of that embedding. Mean and spread
are taken under the mixture ``(a + b) / 2`` of the source and the target, so
both clouds are O(1) wide; they are held under ``stop_gradient`` (the scale
is a conditioning choice, not part of the model), so the gradient is that of
the map at a fixed metric. Particles with ``-inf`` or ``NaN`` log-weight get
exactly zero source mass; as targets they are moved to the weighted mean before the
cost is formed (their values are never used, so NaN there is harmless). Entries at
``+inf`` share all the source mass, and with no valid entry the masses are uniform
(:func:`jaxloc.filters.resampling.sanitize_log_weights`).

Gradients: reverse mode through the unrolled, fixed-count iterations
(``lax.fori_loop`` with a static trip count) and the single ``exp``. The
gradient is that of the computed (truncated) map; it approaches the implicit
gradient of the exact entropic map as the iterations converge.

Shapes: ``particles [N, D]``, ``log_weights [N]``; the plan is dense
``N x N`` (O(N^2) memory and time per step, ``[B, N, N]`` under ``vmap``).

Defaults and their cost: ``epsilon=0.2`` (blur about ``sqrt(0.2) = 0.45``
standard deviations: the resampled cloud is some 5-15 % narrower than the
weighted one), one annealing stage (``eps = 0.4``, 2 iterations) and 10
iterations at ``eps = 0.2``. The column marginals (``1/N``) are exact to
float32 rounding (the last update is a ``v`` update); the L1 error of the row
marginals (``sum_i |sum_j P_ij - w_i|``) was 0.03-0.06 on N = 1000 SE(2)
clouds (0.05-0.25 on sparse N = 24-256 clouds); ``num_scales=3`` brings it to
0.002-0.035 and ``num_iterations`` in the hundreds to 1e-6. Per step and
particle set the work is one ``exp`` pass and one ``min`` pass over ``N x N``,
one elementwise pass per annealing stage, two matrix-vector products per
iteration, one ``[N, N] x [N, D + 3]`` product and one ``max`` pass for the
ancestors: ``num_scales=0`` and ``num_scales=3`` are one pass cheaper and two
dearer. The forward pass is dominated by the passes that write an ``N x N`` array
(each about as costly as the ``exp``), not by the Sinkhorn iterations; ``make bench``
times it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float, Int32, PRNGKeyArray

from jaxloc._validation import static_number
from jaxloc.filters import resampling as resampling_lib
from jaxloc.filters.resampler_protocol import (
    Resampled,
    check_angle_dims,
    check_resample_arguments,
)

__all__ = ["OptimalTransport", "TransportPlan"]


class TransportPlan(NamedTuple):
    """A solved plan in factored, target-major form.

    ``P_ij = source_i * kernel_ji * target_j``: ``kernel`` is the stabilised
    kernel transposed, ``[N_target, N_source]``; ``source = a * u`` and
    ``target = b * v``.
    """

    kernel: Float[Array, "N N"]
    source: Float[Array, "N"]
    target: Float[Array, "N"]

    def matrix(self) -> Float[Array, "N N"]:
        """``P`` as ``[N_source, N_target]``: rows sum to ``w``, columns to ``1/N``."""
        return (self.target[:, None] * self.kernel * self.source[None, :]).T


def _source_weights(
    log_weights: Float[Array, "N"],
) -> tuple[Float[Array, "N"], Float[Array, "N"], Array]:
    """Source masses ``a`` (sum 1, exactly 0 where the log-weight is ``-inf`` or
    NaN), ``log a`` with dead entries a large negative finite number, and the
    live mask. All entries dead falls back to uniform masses."""
    dtype = log_weights.dtype
    finite = jnp.isfinite(log_weights)
    live = finite | ~jnp.any(finite)
    safe = jnp.where(finite, log_weights, 0.0)
    top = lax.stop_gradient(jnp.max(jnp.where(live, safe, -jnp.inf)))
    shifted = jnp.where(live, safe - top, 0.0)
    unnormalised = jnp.where(live, jnp.exp(shifted), 0.0)
    total = jnp.sum(unnormalised)
    big = jnp.asarray(0.01 * float(jnp.finfo(dtype).max), dtype)
    return unnormalised / total, jnp.where(live, shifted - jnp.log(total), -big), live


def _argmax_last(values: Float[Array, "M N"]) -> Int32[Array, "M"]:
    """``argmax`` over the last axis of non-negative values in one ``max`` reduction.

    The index is packed into the low ``ceil(log2 N)`` mantissa bits of the float32
    bit pattern (monotone for non-negative floats), which is several times faster
    than a variadic ``argmax`` reduction on the CPU; values closer than a relative
    ``2^(ceil(log2 N) - 23)`` count as ties and the smallest index wins.
    """
    n = values.shape[-1]
    bits = max(1, math.ceil(math.log2(n)))
    mask = (1 << bits) - 1
    as_int = lax.bitcast_convert_type(values.astype(jnp.float32), jnp.int32)
    index = lax.broadcasted_iota(jnp.int32, values.shape, values.ndim - 1)
    packed = (as_int & ~mask) | (mask - index)
    return mask - (jnp.max(packed, axis=-1) & mask)


class OptimalTransport:
    """Entropy-regularised optimal-transport resampling (see the module docstring).

    Args:
        epsilon: entropic regularisation ``eps`` on the standardised squared
            distances (> 0). Smaller is closer to the exact (monotone) transport
            and less shrinkage of the cloud, but slower to converge; the blur radius
            of each new particle is about ``sqrt(eps)`` standard deviations.
        num_iterations: Sinkhorn iterations (one ``u`` and one ``v`` update) at the
            final ``epsilon``.
        scaling: epsilon-scaling factor per annealing stage, ``1/k`` for an integer
            ``k >= 2`` (the kernel of the next stage is the ``k``-th power of the
            absorbed one).
        num_scales: annealing stages before the final one (0: none); the first
            stage runs at ``epsilon / scaling**num_scales``.
        scale_iterations: Sinkhorn iterations in each annealing stage.
        absorb_every: also absorb the scalings every this many final-stage
            iterations, so long runs at small ``epsilon`` cannot over- or underflow
            (``None``: only between stages). Each absorption is one elementwise
            pass over the ``N x N`` kernel; none happens when
            ``num_iterations <= absorb_every``.
        angle_dims: heading dimensions (chord cost, circular barycentre);
            ``(2,)`` for SE(2) poses ``(x, y, theta)``, ``()`` for none.
        standardise: standardise the coordinates before forming the cost
            (recommended); ``False`` uses raw coordinates (chord for headings).

    Raises:
        ValueError: a bad argument (the message names it).

    Example:
        >>> rng = np.random.default_rng(0)
        >>> particles = jnp.asarray(rng.normal(size=(64, 3)), jnp.float32)      # [N, 3]
        >>> log_weights = jax.nn.log_softmax(jnp.asarray(rng.normal(size=64), jnp.float32))
        >>> ot = OptimalTransport(epsilon=0.1)
        >>> resample = jax.jit(ot.resample, static_argnums=3)
        >>> out = resample(jax.random.key(0), particles, log_weights, 64)
        >>> out.particles.shape, bool(jnp.allclose(out.log_weights, -jnp.log(64.0)))  # uniform
        ((64, 3), True)
    """

    uniform_weights = True

    def __init__(
        self,
        epsilon: float = 0.2,
        num_iterations: int = 10,
        scaling: float = 0.5,
        num_scales: int = 1,
        scale_iterations: int = 2,
        absorb_every: int | None = 50,
        angle_dims: tuple[int, ...] = (2,),
        standardise: bool = True,
    ):
        try:
            epsilon = float(epsilon)
        except (TypeError, ValueError):
            raise ValueError(f"epsilon must be a number > 0, got {epsilon!r}") from None
        if not (epsilon > 0.0 and math.isfinite(epsilon)):
            raise ValueError(f"epsilon must be a finite number > 0, got {epsilon!r}")
        try:
            scaling = float(scaling)
        except (TypeError, ValueError):
            raise ValueError(
                f"scaling must be 1/k for an integer k >= 2, got {scaling!r}"
            ) from None
        power = 1.0 / scaling if 0.0 < scaling < 1.0 else float("nan")
        if not abs(power - round(power)) < 1e-6:
            raise ValueError(
                f"scaling must be 1/k for an integer k >= 2 (e.g. 0.5), got {scaling!r}"
            )
        self.epsilon = epsilon
        self.num_iterations = static_number("num_iterations", num_iterations, low=1, integer=True)
        self.scaling = scaling
        self._power = int(round(power))
        self.num_scales = static_number("num_scales", num_scales, low=0, integer=True)
        self.scale_iterations = static_number(
            "scale_iterations", scale_iterations, low=1, integer=True
        )
        self.absorb_every = (
            None
            if absorb_every is None
            else static_number("absorb_every", absorb_every, low=1, integer=True)
        )
        self.angle_dims = check_angle_dims(angle_dims)
        self.standardise = bool(standardise)

    def __repr__(self):
        return (
            f"OptimalTransport(epsilon={self.epsilon}, num_iterations={self.num_iterations}, "
            f"scaling={self.scaling}, num_scales={self.num_scales}, "
            f"scale_iterations={self.scale_iterations}, absorb_every={self.absorb_every}, "
            f"angle_dims={self.angle_dims}, standardise={self.standardise})"
        )

    # ------------------------------------------------------------------ geometry
    def _embed(self, x: Float[Array, "N D"], mixture: Float[Array, "N"]) -> Float[Array, "N E"]:
        """Standardised cost coordinates: linear dims, then a chord pair per heading."""
        dim = x.shape[1]
        linear = [d for d in range(dim) if d not in self.angle_dims]
        parts = []
        if linear:
            xl = x[:, jnp.asarray(linear)]
            mean = lax.stop_gradient(mixture @ xl)
            centred = xl - mean[None, :]
            if self.standardise:
                var = lax.stop_gradient(mixture @ (centred * centred))
                floor = 1e-5 * (1.0 + jnp.abs(mean))
                centred = centred / jnp.maximum(jnp.sqrt(var), floor)[None, :]
            parts.append(centred)
        for d in self.angle_dims:
            chord = jnp.stack([jnp.cos(x[:, d]), jnp.sin(x[:, d])], axis=1)
            mean = lax.stop_gradient(mixture @ chord)
            centred = chord - mean[None, :]
            if self.standardise:
                var = lax.stop_gradient(jnp.sum(mixture @ (centred * centred)))
                centred = centred / jnp.maximum(jnp.sqrt(var), 1e-5)
            parts.append(centred)
        return jnp.concatenate(parts, axis=1)

    # ------------------------------------------------------------------ solver
    def _solve(
        self, particles: Float[Array, "N D"], log_weights: Float[Array, "N"]
    ) -> tuple[Float[Array, "N D"], TransportPlan]:
        particles, log_weights, _ = check_resample_arguments(
            None, particles, log_weights, 1, needs_key=False
        )
        n, dim = particles.shape
        if any(d >= dim for d in self.angle_dims):
            raise ValueError(f"angle_dims {self.angle_dims} out of range for {dim}-D particles")
        dtype = particles.dtype
        log_weights, _ = resampling_lib.sanitize_log_weights(log_weights.astype(dtype))
        a, log_a, live = _source_weights(log_weights)
        centre = lax.stop_gradient(a @ jnp.where(live[:, None], particles, 0.0))
        x = jnp.where(live[:, None], particles, centre[None, :])
        b = jnp.full((n,), 1.0 / n, dtype)
        z = self._embed(x, lax.stop_gradient(0.5 * (a + b)))
        # Target-major cost[j, i] = |z_j - z_i|^2, elementwise so that it fuses into
        # its two consumers below instead of being stored.
        cost = sum(jnp.square(z[:, None, e] - z[None, :, e]) for e in range(z.shape[1]))
        finfo = jnp.finfo(dtype)
        tiny = finfo.tiny
        cap = jnp.asarray(0.7 * math.log(float(finfo.max)), dtype)
        ceiling = jnp.asarray(float(finfo.max) ** (1.0 / self._power) / n, dtype)
        eps0 = self.epsilon / self.scaling**self.num_scales
        # f = 0 and the hard c-transform g: max_i a_i K[j, i] = 1 for every column j.
        g = jnp.min(cost - eps0 * log_a[None, :], axis=1)
        kernel = jnp.exp(jnp.minimum((g[:, None] - cost) / eps0, cap))

        def iterate(kernel, count, u, v):
            def body(_, uv):
                u, v = uv
                u = 1.0 / jnp.maximum((b * v) @ kernel, tiny)
                v = 1.0 / jnp.maximum(kernel @ (a * u), tiny)
                return u, v

            return lax.fori_loop(0, count, body, (u, v))

        def absorb(kernel, u, v):
            return jnp.minimum(v[:, None] * kernel * u[None, :], ceiling)

        ones = jnp.ones((n,), dtype)
        for _ in range(self.num_scales):
            u, v = iterate(kernel, self.scale_iterations, ones, ones)
            kernel = absorb(kernel, u, v) ** self._power
        u, v = ones, ones
        segment = self.absorb_every
        if segment is None or self.num_iterations <= segment:
            u, v = iterate(kernel, self.num_iterations, u, v)
        else:
            # Blocks of `segment` iterations, each absorbed (one compiled body).
            def block(_, kernel):
                u, v = iterate(kernel, segment, ones, ones)
                return absorb(kernel, u, v)

            blocks, rest = divmod(self.num_iterations, segment)
            if rest == 0:
                blocks, rest = blocks - 1, segment
            kernel = lax.fori_loop(0, blocks, block, kernel)
            u, v = iterate(kernel, rest, u, v)
        return x, TransportPlan(kernel, a * u, b * v)

    def transport_plan(
        self, particles: Float[Array, "N D"], log_weights: Float[Array, "N"]
    ) -> TransportPlan:
        """The solved plan (factored; ``.matrix()`` gives ``P [N_source, N_target]``)."""
        return self._solve(particles, log_weights)[1]

    def resample(
        self,
        key: PRNGKeyArray,
        particles: Float[Array, "N D"],
        log_weights: Float[Array, "N"],
        num_samples: int,
    ) -> Resampled:
        """Transport ``(particles, exp(log_weights))`` onto the uniform cloud.

        Args:
            key: unused (the map is deterministic); kept for the protocol.
            particles: ``[N, D]``.
            log_weights: ``[N]`` normalised log-weights; entries may be ``-inf``.
            num_samples: must equal ``N``.

        Returns:
            ``Resampled(particles [N, D], log_weights [N] = -log N, ancestors [N])``.

        Raises:
            ValueError: ``num_samples != N`` or ``angle_dims`` out of range (at trace time).
        """
        particles, log_weights, num_samples = check_resample_arguments(
            key, particles, log_weights, num_samples, needs_key=False
        )
        del key
        n, dim = particles.shape
        if num_samples != n:
            raise ValueError(
                f"optimal transport resampling needs num_samples == N = {n}, got {num_samples}"
            )
        dtype = particles.dtype
        tiny = jnp.finfo(dtype).tiny
        x, plan = self._solve(particles, log_weights)
        features = [x]
        if self.angle_dims:
            dims = jnp.asarray(self.angle_dims)
            features += [jnp.cos(x[:, dims]), jnp.sin(x[:, dims])]
        features.append(jnp.ones((n, 1), dtype))
        # sums[j] = sum_i P_ij [x_i, cos, sin, 1] / b_j v_j: one [N, N] x [N, F] product.
        sums = plan.kernel @ (plan.source[:, None] * jnp.concatenate(features, axis=1))
        new = sums[:, :dim] / jnp.maximum(sums[:, -1], tiny)[:, None]
        if self.angle_dims:
            k = len(self.angle_dims)
            cosines = sums[:, dim : dim + k]
            sines = sums[:, dim + k : dim + 2 * k]
            degenerate = (jnp.abs(sines) < tiny) & (jnp.abs(cosines) < tiny)
            heading = jnp.arctan2(
                jnp.where(degenerate, 0.0, sines), jnp.where(degenerate, 1.0, cosines)
            )
            new = new.at[:, dims].set(heading)
        ancestors = _argmax_last(lax.stop_gradient(plan.kernel * plan.source[None, :]))
        uniform = jnp.full((n,), -math.log(n), dtype)
        return Resampled(new, uniform, ancestors.astype(jnp.int32))
