"""The particle filter as an ``(init, step)`` pair, and ``run`` over a sequence with ``lax.scan``.

One step of sequential importance resampling (Dellaert et al. 1999; Prob. Rob. table 8.2):

1. predict: ``x_i ~ p(x | x_i, u)`` (the motion model);
2. weight: ``log w_i += log p(z | x_i, world)`` (the sensor model);
   the log-evidence increment is ``log sum_i w_i p(z | x_i)`` with the previous
   weights normalised, so the sum of increments estimates ``log p(z_1:T | u_1:T)``;
3. estimate: weighted mean and covariance of the weighted set (before resampling);
4. resample when ``ESS = 1 / sum w_i^2`` drops below ``ess_threshold * N_live``
   (``ess_threshold = 1`` resamples every step), optionally injecting free-space
   particles (augmented MCL) and adapting the live count (KLD sampling).

Bad values never reach the state; each case is flagged in ``info``
(:class:`ParticleFilterInfo`):

* A control with a NaN or an infinity anywhere (odometry dropped by a driver, say):
  that step leaves the particles where they are (as if the robot stood still),
  weighs them with the step's observation as usual, and is flagged
  ``invalid_control``.
* A log-likelihood that is NaN or ``+inf`` is not a value to weigh with (every
  sensor model's density is bounded): that particle gets zero weight. When no
  particle has a usable value (typically a NaN in the observation itself, which
  makes every particle's log-likelihood NaN), the step skips the weight update: the
  particles keep their previous weights, the evidence increment is 0, and the step
  is flagged ``invalid_observation``.
* A step whose log-weights all become ``-inf`` (no particle explains the
  measurement, or none has a usable likelihood besides the ``-inf`` ones) keeps the
  predicted particles with their previous weights and is flagged ``degenerate``;
  its evidence increment is ``-inf``.

Sensor models may already absorb some bad readings themselves (the laser models
score a masked-out beam as nothing; see :mod:`jaxloc.sensors`); the filter only sees
the log-likelihoods they return. Finite input is not affected by any of this, bit for
bit.

Shapes are checked when a function is traced (no cost inside ``jit``): particles
``[N, D]``, log-weights ``[N]`` with the same ``N``, keys that are PRNG keys, the
models' outputs (``[N, D]`` from ``sample``, ``[N]`` from ``log_likelihood``), and in
:func:`run` a common leading time axis ``T`` of every control and observation array.
A mismatch raises a one-line ``ValueError`` naming the argument. Under ``vmap`` (as in
:func:`batch_filter`) the checks see one member's shapes.

The filter is a pytree (a ``flax.struct`` dataclass) that carries its models: their
arrays (parameters, a sensor's precomputed table) are leaves, the resampler, the ESS
threshold and the estimator are static. So a filter can be passed to ``jax.jit`` as an
argument (``jax.jit(run)(pf, ...)``), and a new model of the same shape reuses the
compiled program (``pf.replace(sensor_model=fitted)``). The host-side runner in chunks
with a progress bar is :func:`jaxloc.filters.runner.run_chunked`.

Example:
    >>> from jaxloc import maps, sim
    >>> from jaxloc.motion import OdometryMotionModel
    >>> from jaxloc.sensors import LaserScan, LikelihoodFieldModel
    >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                    # a 10 x 4 m room
    >>> start, step = jnp.array([2.0, 2.0, 0.0]), jnp.array([0.2, 0.0, 0.0])
    >>> truth = start[None] + step[None] * jnp.arange(1.0, 7.0)[:, None]  # [T, 3], each step
    >>> angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 19)
    >>> ranges = maps.raycast(grid, truth, angles, 8.0)              # [T, 19], noise-free
    >>> scans = LaserScan(ranges, jnp.broadcast_to(angles, ranges.shape), ranges < 8.0)
    >>> increments = jnp.tile(step, (6, 1))                          # odometry [T, 3]
    >>> pf = particle_filter(OdometryMotionModel.create(),
    ...                      LikelihoodFieldModel.create(max_range=8.0))
    >>> particles = start[None] + 0.1 * jax.random.normal(jax.random.key(0), (200, 3))  # [N, 3]
    >>> state = pf.init(jax.random.key(0), particles)
    >>> scan = jax.tree_util.tree_map(lambda x: x[0], scans)         # one LaserScan [19]
    >>> _, info = jax.jit(pf.step)(jax.random.key(1), state, increments[0], scan, grid)
    >>> info.mean.shape, info.covariance.shape
    ((3,), (3, 3))
    >>> final, infos, _ = jax.jit(run)(pf, jax.random.key(2), state, increments, scans, grid)
    >>> infos.mean.shape                                             # stacked over T
    (6, 3)
    >>> round(float(jnp.linalg.norm(infos.mean[-1, :2] - truth[-1, :2])), 2)   # metres
    0.05
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxtyping import Array, Bool, Float, Int, PRNGKeyArray

from jaxloc import geometry
from jaxloc._validation import check_key, check_shape
from jaxloc.filters import differentiable
from jaxloc.filters import resampling as resampling_lib
from jaxloc.filters.estimates import covariance_about, weighted_covariance, weighted_mean
from jaxloc.filters.kld import KLDSampling
from jaxloc.filters.recovery import AugmentedMCL, RecoveryState

__all__ = [
    "BatchedParticleFilter",
    "ParticleFilter",
    "ParticleFilterInfo",
    "ParticleFilterState",
    "batch_filter",
    "particle_filter",
    "run",
    "run_with_keys",
]


class ParticleFilterState(NamedTuple):
    """What the recursion needs: particles, normalised log-weights, the running
    log-evidence and the augmented-MCL averages."""

    particles: Float[Array, "N D"]
    log_weights: Float[Array, "N"]
    log_evidence: Float[Array, ""]
    recovery: RecoveryState


class ParticleFilterInfo(NamedTuple):
    """Per-step diagnostics (``lax.scan`` stacks them over time).

    Fields:
        ess: effective sample size ``1 / sum w_i^2`` of the weighted set, before
            resampling.
        log_evidence_increment: ``log sum_i w_i p(z | x_i)``; ``-inf`` on a
            ``degenerate`` step, 0 on an ``invalid_observation`` step.
        resampled: whether the step resampled.
        ancestors: ``[N]`` the index each particle was copied from (the identity
            when the step did not resample).
        degenerate: no particle had weight after the update (every log-weight
            ``-inf``): the step kept the previous weights and did not resample. This
            is the flag for "no valid weight"; the resamplers treat such weights as
            uniform (:func:`jaxloc.filters.resampling.sanitize_log_weights`).
        invalid_control: the control held a NaN or an infinity: the particles were
            not moved.
        invalid_observation: no particle had a usable log-likelihood (all NaN or
            ``+inf``): the weight update was skipped. A NaN or ``+inf`` for some
            particles only gives those zero weight and is not flagged here.
        num_live: particles with finite log-weight after the step (KLD sampling
            keeps fewer than ``N`` live).
        num_injected: free-space particles injected by augmented MCL.
        mean, covariance: the estimate ``[D]``, ``[D, D]`` of the weighted set,
            before resampling.
    """

    ess: Float[Array, ""]
    log_evidence_increment: Float[Array, ""]
    resampled: Bool[Array, ""]
    ancestors: Int[Array, "N"]
    degenerate: Bool[Array, ""]
    invalid_control: Bool[Array, ""]
    invalid_observation: Bool[Array, ""]
    num_live: Int[Array, ""]
    num_injected: Int[Array, ""]
    mean: Float[Array, "D"]
    covariance: Float[Array, "D D"]


def _pose_estimator(particles, log_weights):
    """The default SE(2) estimate: :func:`weighted_mean` and :func:`weighted_covariance`."""
    return weighted_mean(particles, log_weights), weighted_covariance(particles, log_weights)


def _describe(value) -> str:
    """A short description of what an estimator returned, for an error message."""
    if hasattr(value, "shape"):
        return f"an array of shape {tuple(value.shape)}"
    if isinstance(value, tuple | list):
        return f"a {type(value).__name__} of {len(value)}: ({', '.join(map(_describe, value))})"
    return type(value).__name__


def _estimate(estimator, particles, log_weights, weights):
    """``(mean [D], covariance [D, D])`` from a user's ``estimator``, which may return
    both or the mean only (the covariance is then taken about that mean)."""
    dim = particles.shape[1]
    result = estimator(particles, log_weights)
    if isinstance(result, tuple | list) and len(result) == 2:
        mean, covariance = result
        if np.shape(mean) == (dim,) and np.shape(covariance) == (dim, dim):
            return mean, covariance
    elif hasattr(result, "shape") and tuple(result.shape) == (dim,):
        return result, covariance_about(particles, weights, result.astype(particles.dtype))
    raise ValueError(
        f"estimator must return (mean [D], covariance [D, D]) or a mean [D], with D = {dim} "
        f"(as particles), got {_describe(result)}"
    )


def _check_state(state) -> tuple[int, int]:
    """``(N, D)`` of a :class:`ParticleFilterState`, its shapes checked."""
    if not all(hasattr(state, field) for field in ("particles", "log_weights", "log_evidence")):
        raise ValueError(
            f"state must be a ParticleFilterState (from pf.init), got {type(state).__name__}"
        )
    sizes: dict = {}
    shape = check_shape(
        "state.particles",
        state.particles,
        "N D",
        sizes=sizes,
        note="(one particle set; batch_filter runs a batch)",
    )
    check_shape("state.log_weights", state.log_weights, "N", sizes=sizes)
    check_shape("state.log_evidence", state.log_evidence, "")
    return shape


def _num_steps(controls, observations) -> int:
    """The common leading axis ``T`` of every array in ``controls`` and ``observations``."""
    leaves = [
        (f"{name}{jax.tree_util.keystr(path)}", leaf)
        for name, tree in (("controls", controls), ("observations", observations))
        for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]
    ]
    if not leaves:
        raise ValueError("controls and observations hold no arrays; run needs a time axis T")
    first_name, first = leaves[0]
    if np.ndim(first) == 0:
        raise ValueError(f"{first_name} must have a leading time axis T, got a scalar")
    num_steps = np.shape(first)[0]
    for name, leaf in leaves[1:]:
        shape = np.shape(leaf)
        if len(shape) == 0 or shape[0] != num_steps:
            raise ValueError(
                f"{name} must have a leading time axis T = {num_steps} (as {first_name}), "
                f"got shape {shape}"
            )
    return num_steps


def _inexact(x) -> bool:
    return jnp.issubdtype(jnp.result_type(x), jnp.inexact)


def _finite(tree) -> Bool[Array, ""]:
    """Whether every floating-point number of ``tree`` is finite (other leaves pass)."""
    checks = [jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree) if _inexact(x)]
    return jnp.all(jnp.stack(checks)) if checks else jnp.asarray(True)


def _normalise(log_weights):
    """Normalised log-weights and log-normaliser; NaN counts as zero weight (see
    :func:`~jaxloc.filters.resampling.normalize_log_weights`)."""
    return resampling_lib.normalize_log_weights(log_weights)


@struct.dataclass
class ParticleFilter:
    """A particle filter over its motion and sensor models; build with :func:`particle_filter`.

    ``init(key, particles)`` and ``step(key, state, control, observation, world)`` are
    pure; the models' arrays are leaves of this pytree, the rest of the configuration
    is static (see the module docstring).
    """

    motion_model: Any
    sensor_model: Any
    recovery: AugmentedMCL | None = None
    kld: KLDSampling | None = None
    resampler: Any = struct.field(pytree_node=False, default=None)
    ess_threshold: float = struct.field(pytree_node=False, default=0.5)
    estimator: Callable | None = struct.field(pytree_node=False, default=None)

    def init(
        self,
        key: PRNGKeyArray,
        particles: Float[Array, "N D"],
        log_weights: Float[Array, "N"] | None = None,
    ) -> ParticleFilterState:
        """Initial state from particles (uniform weights unless given). ``key`` is unused
        and kept for the ``init(key, ...)`` convention (``None`` is accepted).

        Raises:
            ValueError: ``particles`` not a floating-point ``[N, D]`` array with
                ``N >= 1``, ``log_weights`` not ``[N]``, or ``key`` not a PRNG key.
        """
        if key is not None:
            check_key("key", key)
        particles = jnp.asarray(particles)
        sizes: dict = {}
        check_shape("particles", particles, "N D", sizes=sizes)
        if particles.shape[0] < 1:
            raise ValueError(f"particles must be [N, D] with N >= 1, got shape {particles.shape}")
        n = particles.shape[0]
        if log_weights is None:
            log_weights = jnp.full((n,), -jnp.log(n), particles.dtype)
        else:
            check_shape("log_weights", log_weights, "N", sizes=sizes)
        log_weights, _ = _normalise(jnp.asarray(log_weights, particles.dtype))
        return ParticleFilterState(
            particles,
            log_weights,
            jnp.zeros((), particles.dtype),
            RecoveryState.initial(particles.dtype),
        )

    def step(
        self,
        key: PRNGKeyArray,
        state: ParticleFilterState,
        control: Any,
        observation: Any,
        world: Any = None,
    ) -> tuple[ParticleFilterState, ParticleFilterInfo]:
        """One predict-weight-resample step; see the module docstring.

        Raises:
            ValueError: at trace time, for a ``key`` that is not a PRNG key, a
                ``state`` whose shapes do not match ``[N, D]`` / ``[N]``, a motion
                model that does not return ``[N, D]``, a sensor model that does not
                return ``[N]``, or an estimator's result of the wrong form.
        """
        resampler, recovery, kld = self.resampler, self.recovery, self.kld
        ess_threshold = self.ess_threshold
        check_key("key", key)
        n, dim = _check_state(state)
        if self.estimator is None and dim != 3:
            raise ValueError(
                f"state.particles must have shape [N, 3] (x, y, theta) for the default SE(2) "
                f"estimate, got {(n, dim)}; pass estimator= for other states"
            )
        key_motion, key_resample, key_inject, key_order = jax.random.split(key, 4)
        index = jnp.arange(n)

        # A control with a NaN or an infinity never reaches the state: the step is taken
        # with the particles unmoved (the control zeroed, so no NaN enters the motion
        # model or its gradient) and flagged.
        control_ok = _finite(control)
        control = jax.tree_util.tree_map(
            lambda x: jnp.where(control_ok, x, jnp.zeros_like(x)) if _inexact(x) else x, control
        )
        particles = self.motion_model.sample(key_motion, state.particles, control)
        if tuple(np.shape(particles)) != (n, dim):
            raise ValueError(
                f"motion_model.sample must return particles of shape {(n, dim)} (as "
                f"state.particles), got {tuple(np.shape(particles))}"
            )
        particles = jnp.where(control_ok, particles, state.particles)
        log_likelihood = self.sensor_model.log_likelihood(observation, particles, world)
        check_shape(
            "sensor_model.log_likelihood",
            log_likelihood,
            "N",
            sizes={"N": (n, "state.particles")},
        )
        # NaN or +inf is no value to weigh with: zero weight; none usable: no update.
        usable = ~jnp.isnan(log_likelihood) & (log_likelihood < jnp.inf)
        observation_ok = jnp.any(usable)
        log_likelihood = jnp.where(usable, log_likelihood, -jnp.inf)
        log_weights, increment = _normalise(state.log_weights + log_likelihood)
        increment = jnp.where(observation_ok, increment, jnp.zeros_like(increment))
        degenerate = ~jnp.isfinite(increment)
        log_weights = jnp.where(degenerate | ~observation_ok, state.log_weights, log_weights)

        live = jnp.isfinite(log_weights)
        num_live = jnp.sum(live).astype(jnp.int32)
        # The log-weights are normalised here (logsumexp = 0), so the weights are a plain
        # exp (no second max/logsumexp pass), ESS = 1 / sum w^2 (the value of
        # effective_sample_size up to rounding) and the default estimate reuses them.
        weights = jnp.exp(log_weights)
        ess = 1.0 / jnp.sum(weights * weights)
        if self.estimator is None:
            mean, covariance = geometry.weighted_pose_moments(particles, weights)
        else:
            mean, covariance = _estimate(self.estimator, particles, log_weights, weights)

        recovery_state = state.recovery
        if recovery is not None:
            recovery_state = recovery.update(recovery_state, increment)

        if ess_threshold >= 1.0:
            do_resample = ~degenerate
        else:
            do_resample = (ess < ess_threshold * num_live) & ~degenerate
        resampled = resampler.resample(key_resample, particles, log_weights, n)
        new_particles, ancestors = resampled.particles, resampled.ancestors
        num_injected = jnp.zeros((), jnp.int32)
        if recovery is not None:
            key_coin, key_pose = jax.random.split(key_inject)
            probability = recovery.injection_probability(recovery_state)
            inject = jax.random.uniform(key_coin, (n,)) < probability
            fresh = recovery.sample(key_pose, world, n).astype(particles.dtype)
            new_particles = jnp.where(inject[:, None], fresh, new_particles)
            num_injected = jnp.where(do_resample, jnp.sum(inject), 0).astype(jnp.int32)
        if kld is not None:
            # A random order makes every prefix of the resampled set a fair sample.
            order = jax.random.permutation(key_order, n)
            new_particles = new_particles[order]
            ancestors = ancestors[order]
            new_live = kld.live_count(new_particles)
            if resampler.uniform_weights:
                # Exactly -log(live) in value; the stop-gradient term (zero in value)
                # rides along, so the score survives KLD sampling.
                carried = resampled.log_weights[order] + jnp.log(n).astype(log_weights.dtype)
                new_log_weights = jnp.where(index < new_live, carried - jnp.log(new_live), -jnp.inf)
            else:
                masked = jnp.where(index < new_live, resampled.log_weights[order], -jnp.inf)
                new_log_weights, _ = _normalise(masked)
        else:
            new_live = jnp.asarray(n, jnp.int32)
            new_log_weights = resampled.log_weights

        particles = jnp.where(do_resample, new_particles, particles)
        log_weights = jnp.where(do_resample, new_log_weights.astype(log_weights.dtype), log_weights)
        ancestors = jnp.where(do_resample, ancestors, index).astype(jnp.int32)
        num_live = jnp.where(do_resample, new_live, num_live).astype(jnp.int32)

        new_state = ParticleFilterState(
            particles, log_weights, state.log_evidence + increment, recovery_state
        )
        info = ParticleFilterInfo(
            ess=ess,
            log_evidence_increment=increment,
            resampled=do_resample,
            ancestors=ancestors,
            degenerate=degenerate,
            invalid_control=~control_ok,
            invalid_observation=~observation_ok,
            num_live=num_live,
            num_injected=num_injected,
            mean=mean,
            covariance=covariance,
        )
        return new_state, info


def particle_filter(
    motion_model: Any,
    sensor_model: Any,
    resampler: Any = "systematic",
    ess_threshold: float = 0.5,
    recovery: AugmentedMCL | None = None,
    kld: KLDSampling | None = None,
    estimator: Callable | None = None,
) -> ParticleFilter:
    """Build a particle filter.

    Args:
        motion_model: has ``sample(key, particles [N, D], control) -> [N, D]``.
        sensor_model: has ``log_likelihood(observation, particles [N, D], world) -> [N]``.
        resampler: a :class:`jaxloc.filters.differentiable.ParticleResampler` (e.g.
            ``StopGradient()``, ``Soft(0.5)``, ``OptimalTransport()``), a name that
            :func:`~jaxloc.filters.differentiable.as_resampler` knows, or an index
            function ``(key, log_weights [N], num_samples) -> ancestors [num_samples]``.
        ess_threshold: resample when ``ESS < ess_threshold * N_live``; in ``(0, 1]``.
        recovery: augmented-MCL injection of free-space particles (needs SE(2)
            particles and a world its sampler understands).
        kld: adapt the number of live particles by KLD sampling (fixed maximum ``N``).
        estimator: ``(particles, log_weights) -> (mean [D], covariance [D, D])``, or
            ``-> mean [D]``, in which case the covariance is the weighted covariance
            of the particles about that mean
            (:func:`~jaxloc.filters.estimates.covariance_about`: heading residual
            wrapped for ``[N, 3]`` poses). Defaults to the SE(2) weighted mean with
            circular heading and the covariance about it; for multi-modal sets pass
            :func:`~jaxloc.filters.heaviest_cluster_estimator`. Another result raises
            a ``ValueError`` when the step is traced.

    Returns:
        A :class:`ParticleFilter`, whose ``init`` and ``step`` are pure functions.

    Raises:
        ValueError: an unknown resampler, ``ess_threshold`` outside ``(0, 1]`` or an
            ``estimator`` that is not callable.
    """
    resampler = differentiable.as_resampler(resampler)
    if estimator is not None and not callable(estimator):
        raise ValueError(f"estimator must be a function or None, got {estimator!r}")
    if not 0.0 < float(ess_threshold) <= 1.0:
        raise ValueError(f"ess_threshold must be in (0, 1], got {ess_threshold}")
    return ParticleFilter(
        motion_model=motion_model,
        sensor_model=sensor_model,
        recovery=recovery,
        kld=kld,
        resampler=resampler,
        ess_threshold=ess_threshold,
        estimator=estimator,
    )


@struct.dataclass
class BatchedParticleFilter:
    """``B`` independent particle sets of one filter sharing controls, observations and
    world; build with :func:`batch_filter`."""

    base: ParticleFilter

    def init(self, keys, particles, log_weights=None):
        """``init(keys [B], particles [B, N, D])``: ``vmap`` of the base filter's ``init``."""
        sizes: dict = {}
        batch = check_shape("particles", particles, "B N D", sizes=sizes)[:1]
        check_key("keys", keys, batch=batch)
        if log_weights is not None:
            check_shape("log_weights", log_weights, "B N", sizes=sizes)
        if log_weights is None:
            return jax.vmap(lambda k, p: self.base.init(k, p))(keys, particles)
        return jax.vmap(self.base.init)(keys, particles, log_weights)

    def step(self, key, states, control, observation, world=None):
        """One step of every member: ``key`` is split into ``B`` keys, one per member."""
        check_key("key", key)
        check_shape("states.particles", states.particles, "B N D", note="(a batch from init)")
        num = states.particles.shape[0]
        return jax.vmap(self.base.step, in_axes=(0, 0, None, None, None))(
            jax.random.split(key, num), states, control, observation, world
        )


def batch_filter(pf: ParticleFilter) -> BatchedParticleFilter:
    """A filter over a batch of ``B`` independent particle sets sharing controls,
    observations and world (e.g. seeds of a global localization run).

    ``init(keys [B], particles [B, N, D])`` and ``step(key, states, control,
    observation, world)``: both are ``jax.vmap`` of the single-instance functions, so
    ``run`` and ``run_chunked`` work unchanged and ``info`` fields get a ``B`` axis.
    """
    return BatchedParticleFilter(pf)


def run_with_keys(
    pf: Any,
    keys: PRNGKeyArray,
    state: ParticleFilterState,
    controls: Any,
    observations: Any,
    world: Any = None,
    valid: Bool[Array, "T"] | None = None,
    return_states: bool = False,
):
    """:func:`run` with the per-step keys given: ``keys [T]``, one per step.

    ``run(pf, key, ...)`` is ``run_with_keys(pf, jax.random.split(key, T), ...)``, so a
    run split into consecutive pieces, each given its slice of the same ``T`` keys,
    computes the same steps as one run (this is how
    :func:`jaxloc.filters.runner.run_chunked` equals :func:`run`).

    Raises:
        ValueError: ``keys``, ``valid``, the controls and the observations do not share
            one leading axis ``T``, or ``keys`` are not PRNG keys.
    """
    num_steps = _num_steps(controls, observations)
    check_key("keys", keys, batch=(num_steps,))
    if valid is None:
        valid = jnp.ones((num_steps,), bool)
    else:
        sizes = {"T": (num_steps, "controls and observations")}
        check_shape("valid", valid, "T", dtype="bool", sizes=sizes)

    def body(carry, inputs):
        step_key, control, observation, is_valid = inputs
        new_state, info = pf.step(step_key, carry, control, observation, world)
        new_state = jax.tree_util.tree_map(
            lambda new, old: jnp.where(is_valid, new, old), new_state, carry
        )
        return new_state, (info, new_state if return_states else None)

    final_state, (infos, states) = jax.lax.scan(body, state, (keys, controls, observations, valid))
    return final_state, infos, states


def run(
    pf: Any,
    key: PRNGKeyArray,
    state: ParticleFilterState,
    controls: Any,
    observations: Any,
    world: Any = None,
    valid: Bool[Array, "T"] | None = None,
    return_states: bool = False,
):
    """Run ``pf.step`` over ``T`` steps with ``lax.scan``, step ``t`` with the key
    ``jax.random.split(key, T)[t]``.

    Args:
        pf: a :class:`ParticleFilter` (or anything with its ``step``, e.g.
            :func:`batch_filter`'s result).
        controls, observations: pytrees with a leading time axis ``T``.
        valid: optional ``[T]`` mask; a step with ``valid=False`` leaves the state
            unchanged (used to pad the last chunk in
            :func:`~jaxloc.filters.runner.run_chunked`).
        return_states: also stack the state after every step.

    Returns:
        ``(final_state, infos, states)``; ``infos`` fields have a leading ``T`` axis;
        ``states`` is ``None`` unless ``return_states``.

    Raises:
        ValueError: at trace time, when the arrays of ``controls`` and
            ``observations`` do not share one leading axis ``T`` (the message names
            the first that differs, e.g. ``observations.ranges``), ``valid`` is not
            ``[T]`` booleans, ``key`` is not a PRNG key, or a step's check fails (see
            :meth:`ParticleFilter.step`).
    """
    num_steps = _num_steps(controls, observations)
    check_key("key", key)
    keys = jax.random.split(key, num_steps)
    return run_with_keys(pf, keys, state, controls, observations, world, valid, return_states)
