"""Recovery from localization failure: augmented MCL (Prob. Rob. table 8.3).

Two exponential averages of the measurement likelihood, a slow and a fast one,

    w_slow <- w_slow + a_slow (w_avg - w_slow),   w_fast <- w_fast + a_fast (w_avg - w_fast),

and at every resampling each particle is replaced, with probability
``max(0, 1 - w_fast / w_slow)``, by a pose drawn uniformly from free space. A
sudden drop of the likelihood (kidnapping, a wrong global hypothesis) makes
``w_fast`` fall below ``w_slow`` and injects fresh hypotheses.

Laser likelihoods of a whole scan are tiny (``exp(-100)`` is common), so both
averages are kept in log space.

Deviation from table 8.3: the injected fraction is capped at ``max_injection``
(default 0.2). A scan's log-likelihood swings by tens of nats between places, so
one badly explained scan can push ``w_fast / w_slow`` to ~0 and replace the whole
posterior of a well-localized filter; with the cap, recovery from kidnapping
still proceeds (a fifth of the particles explore at each resampling) while a
transient drop costs at most that fifth. ``max_injection=1`` restores the textbook rule.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp
from flax import struct
from jaxtyping import Array, Float

__all__ = ["AugmentedMCL", "RecoveryState"]


class RecoveryState(NamedTuple):
    """``log w_slow`` and ``log w_fast`` (``-inf`` until the first update)."""

    log_w_slow: Float[Array, ""]
    log_w_fast: Float[Array, ""]

    @classmethod
    def initial(cls, dtype=jnp.float32) -> RecoveryState:
        """No average yet (``-inf``), in ``dtype`` (the particles' float type)."""
        return cls(jnp.asarray(-jnp.inf, dtype), jnp.asarray(-jnp.inf, dtype))


def _log_average(log_old, log_new, rate: float):
    """log((1 - rate) exp(log_old) + rate exp(log_new)); the first update takes log_new."""
    mixed = jnp.logaddexp(jnp.log1p(-rate) + log_old, jnp.log(rate) + log_new)
    return jnp.where(jnp.isneginf(log_old), log_new, mixed)


@struct.dataclass
class AugmentedMCL:
    """Augmented-MCL injection; ``sampler(key, world, num) -> [num, 3]`` draws free poses
    (defaults to :func:`jaxloc.maps.sample_free_poses`).

    ``alpha_slow < alpha_fast`` (ROS AMCL suggests 0.001 and 0.1).
    """

    alpha_slow: float = struct.field(pytree_node=False, default=0.001)
    alpha_fast: float = struct.field(pytree_node=False, default=0.1)
    max_injection: float = struct.field(pytree_node=False, default=0.2)
    sampler: Callable | None = struct.field(pytree_node=False, default=None)

    def __post_init__(self):
        if not 0.0 < self.alpha_slow < self.alpha_fast <= 1.0:
            raise ValueError(
                "augmented MCL needs 0 < alpha_slow < alpha_fast <= 1, got "
                f"alpha_slow={self.alpha_slow}, alpha_fast={self.alpha_fast}"
            )
        if not 0.0 < self.max_injection <= 1.0:
            raise ValueError(
                f"augmented MCL max_injection must be in (0, 1], got {self.max_injection}"
            )

    def update(self, state: RecoveryState, log_mean_likelihood: Float[Array, ""]) -> RecoveryState:
        """Update both averages with this step's ``log w_avg`` (ignored if not finite)."""
        finite = jnp.isfinite(log_mean_likelihood)
        slow = _log_average(state.log_w_slow, log_mean_likelihood, self.alpha_slow)
        fast = _log_average(state.log_w_fast, log_mean_likelihood, self.alpha_fast)
        return RecoveryState(
            jnp.where(finite, slow, state.log_w_slow), jnp.where(finite, fast, state.log_w_fast)
        )

    def injection_probability(self, state: RecoveryState) -> Float[Array, ""]:
        """``min(max_injection, max(0, 1 - w_fast / w_slow))``; 0 before the first update."""
        ratio = jnp.exp(state.log_w_fast - state.log_w_slow)
        probability = jnp.clip(1.0 - ratio, 0.0, self.max_injection)
        return jnp.where(jnp.isfinite(state.log_w_slow), probability, 0.0)

    def sample(self, key, world, num: int):
        if self.sampler is not None:
            return self.sampler(key, world, num)
        from jaxloc import maps

        return maps.sample_free_poses(key, world, num)
