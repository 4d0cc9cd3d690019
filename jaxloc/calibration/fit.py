"""``fit``: minimise a loss over a model's unconstrained parameters with optax.

Models in jaxloc are pytrees whose array fields are unconstrained parameters
(log standard deviations, mixture logits, inverse-softplus alphas; DESIGN.md
convention 7), so a plain optax update keeps every constraint without
projection. ``fit`` runs ``steps`` updates

    g_k = grad_theta L(theta_k, data[, key_k]),   (u_k, s_k) = optimizer.update(g_k, s_k, theta_k),
    theta_{k+1} = theta_k + u_k,

with ``key_k = fold_in(key, k)`` for stochastic losses (a particle-filter
log-evidence), records ``L(theta_k)`` before each update, and leaves frozen
leaves untouched (``optax.multi_transform`` with ``set_to_zero``). A step whose
gradient is not finite is skipped (``optax.apply_if_finite``), so one NaN never
ruins a run; ``FitResult.skipped`` counts them.

Example:
    >>> result = fit(model, lambda m, d: beam_nll(m, *d), (ranges, expected), optax.adam(0.05), 300)
    >>> result.params, result.losses[-1]
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import PRNGKeyArray

__all__ = ["FitResult", "fit", "trainable_labels"]


class FitResult(NamedTuple):
    """Fitted parameters and the optimisation record.

    ``losses [steps]`` is the loss at the parameters *before* each update (so
    ``losses[0]`` is the starting loss); ``final_loss`` is the loss of the
    returned parameters (one extra evaluation, same key as the last step).
    """

    params: Any
    losses: np.ndarray
    final_loss: float
    skipped: int
    wall_time_s: float
    compile_time_s: float


def _path_names(path) -> tuple[str, ...]:
    names = []
    for entry in path:
        for attribute in ("name", "key", "idx"):
            if hasattr(entry, attribute):
                names.append(str(getattr(entry, attribute)))
                break
    return tuple(names)


def trainable_labels(params: Any, trainable=None) -> Any:
    """A pytree like ``params`` with ``"train"`` or ``"freeze"`` at each leaf.

    Args:
        params: the parameter pytree.
        trainable: ``None`` (every floating-point leaf trains); a sequence of
            field names (a leaf trains if any name on its path is listed, e.g.
            ``("mixture_logits", "log_sigma_hit")`` or ``("sensor",)``); a pytree
            of bools with the structure of ``params``; or a function
            ``(path_names: tuple[str, ...], leaf) -> bool``.

    Raises:
        ValueError: a listed name matches no leaf, or nothing is trainable.
    """
    leaves_with_paths, treedef = jax.tree_util.tree_flatten_with_path(params)
    floating = [
        jnp.issubdtype(jnp.asarray(leaf).dtype, jnp.inexact) for _, leaf in leaves_with_paths
    ]
    if trainable is None:
        flags = floating
    elif callable(trainable):
        flags = [bool(trainable(_path_names(p), leaf)) for p, leaf in leaves_with_paths]
    elif isinstance(trainable, Sequence) and all(isinstance(t, str) for t in trainable):
        names = [set(_path_names(p)) for p, _ in leaves_with_paths]
        unknown = [t for t in trainable if not any(t in n for n in names)]
        if unknown:
            known = sorted(set().union(*names)) if names else []
            raise ValueError(f"trainable: no parameter named {unknown}; known names: {known}")
        flags = [any(t in n for t in trainable) for n in names]
    else:
        bools = jax.tree_util.tree_leaves(trainable)
        if len(bools) != len(leaves_with_paths):
            raise ValueError(
                f"trainable: a pytree of bools must match params ({len(leaves_with_paths)} "
                f"leaves), got {len(bools)} leaves"
            )
        flags = [bool(b) for b in bools]
    flags = [f and fl for f, fl in zip(flags, floating, strict=True)]
    if not any(flags):
        raise ValueError("trainable: nothing to train (no floating-point leaf selected)")
    return jax.tree_util.tree_unflatten(treedef, ["train" if f else "freeze" for f in flags])


def fit(
    params: Any,
    loss_fn: Callable[..., jax.Array],
    data: Any,
    optimizer: optax.GradientTransformation,
    steps: int,
    *,
    key: PRNGKeyArray | None = None,
    trainable=None,
    progress: bool = False,
    description: str = "fit",
) -> FitResult:
    """Minimise ``loss_fn`` over ``params`` with ``optimizer`` for ``steps`` updates.

    Args:
        params: a pytree of unconstrained parameters (a jaxloc model, a tuple of
            models, a dict ...).
        loss_fn: ``loss_fn(params, data) -> scalar``, or ``loss_fn(params, data, key)``
            when ``key`` is given (a fresh ``fold_in(key, step)`` each step).
        data: a pytree passed to ``loss_fn`` unchanged. It is closed over by the
            jitted update, so XLA sees it as constants: compile time grows with its
            size (tens of MB compile slowly); pass large per-step arrays inside
            ``params`` as frozen leaves (``trainable=``) to keep them traced.
        optimizer: any optax transformation (e.g. ``optax.adam(1e-2)``).
        steps: number of updates, ``>= 1``.
        key: makes the loss stochastic (see above).
        trainable: which leaves train; see :func:`trainable_labels`.
        progress: show a tqdm progress bar with the current loss.

    Returns:
        :class:`FitResult` (parameters after the last update, loss history,
        skipped non-finite steps, wall and compile time in seconds).
    """
    if not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    labels = trainable_labels(params, trainable)
    transform = optax.apply_if_finite(
        optax.multi_transform({"train": optimizer, "freeze": optax.set_to_zero()}, labels),
        max_consecutive_errors=steps,
    )
    stochastic = key is not None

    def loss_at(p, step_key):
        return loss_fn(p, data, step_key) if stochastic else loss_fn(p, data)

    @jax.jit
    def update(p, opt_state, step):
        step_key = jax.random.fold_in(key, step) if stochastic else None
        loss, grads = jax.value_and_grad(loss_at)(p, step_key)
        updates, opt_state = transform.update(grads, opt_state, p)
        return optax.apply_updates(p, updates), opt_state, loss

    @jax.jit
    def evaluate(p, step):
        return loss_at(p, jax.random.fold_in(key, step) if stochastic else None)

    opt_state = transform.init(params)
    start = time.perf_counter()
    compiled = update.lower(params, opt_state, 0).compile()
    compile_time = time.perf_counter() - start

    from tqdm.auto import tqdm

    losses = np.empty(steps, np.float64)
    bar = tqdm(range(steps), desc=description, disable=not progress, leave=False)
    start = time.perf_counter()
    for step in bar:
        params, opt_state, loss = compiled(params, opt_state, step)
        losses[step] = float(loss)
        if progress and (step % 10 == 0 or step == steps - 1):
            bar.set_postfix(loss=f"{losses[step]:.5g}")
    final_loss = float(evaluate(params, steps - 1))
    wall_time = time.perf_counter() - start
    skipped = int(opt_state.total_notfinite)
    return FitResult(params, losses, final_loss, skipped, wall_time, compile_time)
