"""Localization metrics: position / heading errors against a reference trajectory.

All functions are plain ``jnp`` (jit- and vmap-able over runs) on trajectories
``[T, 3]`` of ``(x, y, theta)``; heading errors are wrapped to ``[-pi, pi]``.

* ``position_rmse_m = sqrt(mean ||p_est - p_ref||^2)``
* ``heading_rmse_deg = sqrt(mean wrap(t_est - t_ref)^2)`` in degrees
* ``position_p95_m``: the 95th percentile of the position error
* ``diverged_fraction``: fraction of steps with position error > 0.5 m
* ``convergence_step``: the first step from which the error stays within
  (0.5 m, 10 deg) to the end; ``-1`` if it is not within them at the end.
* ``agreement_step``: without ground truth, the first step from which several
  independent runs agree within 0.5 m to the end.
* ``wilson_interval``: a confidence interval for a success rate over independent runs.
* ``axis_errors`` / ``axis_error_summary``: signed ``x`` / ``y`` / heading errors (along
  and across a corridor) and their RMS over runs; ``accepted_error_summary``: the errors
  of an estimator that may refuse (host side, NumPy).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxloc import geometry
from jaxloc._validation import check_shape, static_number

__all__ = [
    "position_errors",
    "heading_errors",
    "tracking_summary",
    "convergence_step",
    "agreement_step",
    "first_step_staying",
    "wilson_interval",
    "angle_errors",
    "fix_errors",
    "error_percentile",
    "finite_or_none",
    "error_quantiles",
    "circular_median",
    "circular_mean_difference",
    "region_success_summary",
    "confusion_matrix",
    "per_class_success",
    "host_pose_errors",
    "run_error_statistics",
    "axis_errors",
    "axis_error_summary",
    "accepted_error_summary",
    "seed_summary",
    "logs_summary",
    "DIVERGED_THRESHOLD_M",
]

DIVERGED_THRESHOLD_M = 0.5
CONVERGED_HEADING_DEG = 10.0


def position_errors(
    estimate: Float[Array, "T 3"], reference: Float[Array, "T 3"]
) -> Float[Array, "T"]:
    """Euclidean position error per step, metres."""
    return jnp.linalg.norm(
        jnp.asarray(estimate)[..., :2] - jnp.asarray(reference)[..., :2], axis=-1
    )


def heading_errors(
    estimate: Float[Array, "T 3"], reference: Float[Array, "T 3"]
) -> Float[Array, "T"]:
    """Absolute wrapped heading error per step, radians."""
    return jnp.abs(
        geometry.angle_difference(jnp.asarray(estimate)[..., 2], jnp.asarray(reference)[..., 2])
    )


def tracking_summary(
    estimate: Float[Array, "T 3"], reference: Float[Array, "T 3"]
) -> dict[str, Float[Array, ""]]:
    """``position_rmse_m``, ``heading_rmse_deg``, ``position_p95_m``, ``diverged_fraction``."""
    pos = position_errors(estimate, reference)
    head = heading_errors(estimate, reference)
    return {
        "position_rmse_m": jnp.sqrt(jnp.mean(pos**2)),
        "heading_rmse_deg": jnp.degrees(jnp.sqrt(jnp.mean(head**2))),
        "position_p95_m": jnp.percentile(pos, 95.0),
        "diverged_fraction": jnp.mean(pos > DIVERGED_THRESHOLD_M),
    }


def converged_mask(
    estimate: Float[Array, "T 3"],
    reference: Float[Array, "T 3"],
    position_tolerance: float = DIVERGED_THRESHOLD_M,
    heading_tolerance_deg: float = CONVERGED_HEADING_DEG,
) -> Bool[Array, "T"]:
    """Steps whose error is within both tolerances."""
    return (position_errors(estimate, reference) <= position_tolerance) & (
        heading_errors(estimate, reference) <= math.radians(heading_tolerance_deg)
    )


def convergence_step(
    estimate: Float[Array, "T 3"],
    reference: Float[Array, "T 3"],
    position_tolerance: float = DIVERGED_THRESHOLD_M,
    heading_tolerance_deg: float = CONVERGED_HEADING_DEG,
) -> Int[Array, ""]:
    """First step from which the estimate stays within tolerance to the end, else ``-1``."""
    return first_step_staying(
        converged_mask(estimate, reference, position_tolerance, heading_tolerance_deg)
    )


def first_step_staying(ok: Bool[Array, "T"]) -> Int[Array, ""]:
    """First index from which ``ok`` holds to the end, ``-1`` if it fails at the end."""
    stays = jnp.flip(jnp.cumprod(jnp.flip(jnp.asarray(ok)).astype(jnp.int32))).astype(bool)
    return jnp.where(stays[-1], jnp.argmax(stays), -1).astype(jnp.int32)


def agreement_step(
    estimates: Float[Array, "B T 3"], position_tolerance: float = DIVERGED_THRESHOLD_M
) -> Int[Array, ""]:
    """Consistency without ground truth: the first step from which the estimates of
    ``B`` independent runs all lie within ``position_tolerance`` of each other (largest
    pairwise distance) to the end; ``-1`` if they disagree at the end."""
    xy = jnp.asarray(estimates)[..., :2]
    pairwise = jnp.linalg.norm(xy[:, None, :, :] - xy[None, :, :, :], axis=-1)  # [B, B, T]
    return first_step_staying(jnp.max(pairwise, axis=(0, 1)) <= position_tolerance)


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval ``(low, high)`` for a binomial proportion ``successes / trials``.

    With ``p = successes / n`` and ``z`` the ``(1 + confidence) / 2`` normal quantile
    (Wilson 1927; no continuity correction)::

        centre = (p + z^2 / 2n) / (1 + z^2 / n)
        half   = z sqrt(p (1 - p) / n + z^2 / 4n^2) / (1 + z^2 / n)

    and the interval is ``centre -+ half``, clipped to ``[0, 1]``, with the exact ends
    ``0`` at ``successes = 0`` and ``1`` at ``successes = trials``. It always contains
    ``p``; it equals ``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")``.
    Plain Python (host side, not traceable).

    Example:
        >>> wilson_interval(37, 1024)          # a success rate of 3.6 %
        (0.0263..., 0.0494...)

    Raises:
        ValueError: ``trials`` not a positive integer, ``successes`` not an integer in
            ``[0, trials]``, or ``confidence`` outside ``(0, 1)``.
    """
    if isinstance(trials, bool) or not isinstance(trials, int | np.integer) or trials < 1:
        raise ValueError(f"trials must be a positive integer, got {trials!r}")
    if isinstance(successes, bool) or not isinstance(successes, int | np.integer):
        raise ValueError(f"successes must be an integer, got {successes!r}")
    if not 0 <= successes <= trials:
        raise ValueError(f"successes must be in [0, trials={trials}], got {successes}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    z = statistics.NormalDist().inv_cdf(0.5 + 0.5 * confidence)
    n = float(trials)
    p = successes / n
    z2 = z * z
    denominator = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / denominator
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / denominator
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high


def angle_errors(estimate: Float[Array, "..."], truth: Float[Array, "..."]) -> Float[Array, "..."]:
    """Absolute wrapped angle error ``|wrap(estimate - truth)|`` in ``[0, pi]``, radians
    (azimuths, bearings, headings; broadcasts)."""
    return jnp.abs(geometry.angle_difference(estimate, truth))


def fix_errors(
    pose: Float[Array, "3"],
    valid: Bool[Array, ""],
    position: Float[Array, "2"],
    heading: Float[Array, ""],
) -> tuple[Float[Array, ""], Float[Array, ""]]:
    """Position (metres) and heading (radians) error of one pose fix ``(x, y, theta)``
    against the true ``position`` and ``heading``; both ``inf`` when the fix is not
    ``valid``, so that a failed fix counts as the worst error in percentiles and CDFs.

    Example:
        >>> pose = jnp.array([3.0, 2.1, 0.5])                  # a fix of the pose (3, 2, 0.4)
        >>> [round(float(e), 3) for e in fix_errors(pose, True, jnp.array([3.0, 2.0]), 0.4)]
        [0.1, 0.1]
        >>> [float(e) for e in fix_errors(pose, False, jnp.array([3.0, 2.0]), 0.4)]
        [inf, inf]
    """
    pose = jnp.asarray(pose)
    position_error = jnp.where(valid, jnp.linalg.norm(pose[:2] - jnp.asarray(position)), jnp.inf)
    heading_error = jnp.where(valid, angle_errors(pose[2], heading), jnp.inf)
    return position_error, heading_error


def error_percentile(values, q: float) -> float:
    """The ``q``-th percentile (``0 <= q <= 100``) of ``values`` (any shape, flattened,
    float64, NumPy's linear interpolation), NaN for no values. A percentile that reaches
    an ``inf`` entry (a failed estimate) is not finite (``inf`` or NaN, as NumPy
    interpolates): :func:`finite_or_none` reports it as ``None``. Host side, for
    summaries."""
    values = np.asarray(values, np.float64).ravel()
    return float(np.percentile(values, q)) if values.size else float("nan")


def finite_or_none(value: float) -> float | None:
    """``value``, or ``None`` if it is NaN or infinite (a JSON ``null`` in metrics files)."""
    return value if math.isfinite(value) else None


def error_quantiles(
    values, quantiles: tuple[float, ...] = (10, 25, 50, 75, 90, 95, 99)
) -> dict[str, float | None]:
    """Points of the empirical error CDF: ``{str(q): percentile q}`` per quantile
    (:func:`error_percentile`; ``None`` where it is not finite).

    Example:
        >>> error_quantiles([0.1, 0.2, 0.4, float("inf")], (50, 90))
        {'50': 0.30000000000000004, '90': None}
    """
    values = np.asarray(values, np.float64).ravel()
    with np.errstate(invalid="ignore"):  # interpolating towards an inf error: NaN, then None
        return {str(q): finite_or_none(float(np.percentile(values, q))) for q in quantiles}


def region_success_summary(
    predicted: Int[Array, " Q"],
    candidates: Bool[Array, "Q R"],
    truth: Int[Array, " Q"],
    num_regions: int,
    confidence: float = 0.95,
) -> dict:
    """Topological (region-level) localization of ``Q`` queries among ``R`` regions.

    ``predicted`` is each query's answer, ``candidates`` the regions still in its
    candidate set (e.g. :func:`jaxloc.sensors.localize_regions`: within a margin of the
    best match), ``truth`` the true regions. Host side (NumPy). Returns
    ``success`` (fraction right), ``successes``, ``queries``, ``success_ci95``
    (:func:`wilson_interval`), ``candidate_set_hit_rate`` (fraction of candidate sets
    holding the true region) and its ``_ci95``, ``candidate_set_mean_size`` and
    ``candidate_set_size_counts`` (how many sets hold ``0 .. R`` regions).

    Example:
        >>> region_success_summary([0, 1, 1], [[1, 0], [0, 1], [1, 1]], [0, 1, 0], 2)
        {'success': 0.666..., 'successes': 2, 'queries': 3, ..., 'candidate_set_hit_rate':
         1.0, ..., 'candidate_set_mean_size': 1.333..., 'candidate_set_size_counts': [0, 2, 1]}
    """
    predicted, truth = np.asarray(predicted), np.asarray(truth)
    candidates = np.asarray(candidates).astype(bool)
    successes, trials = int((predicted == truth).sum()), int(truth.size)
    hits = candidates[np.arange(trials), truth]
    sizes = candidates.sum(axis=1)
    return {
        "success": successes / trials,
        "successes": successes,
        "queries": trials,
        "success_ci95": list(wilson_interval(successes, trials, confidence)),
        "candidate_set_hit_rate": float(hits.mean()),
        "candidate_set_hit_rate_ci95": list(wilson_interval(int(hits.sum()), trials, confidence)),
        "candidate_set_mean_size": float(sizes.mean()),
        "candidate_set_size_counts": np.bincount(sizes, minlength=num_regions + 1).tolist(),
    }


def confusion_matrix(
    truth: Int[Array, " Q"], predicted: Int[Array, " Q"], num_classes: int
) -> Int[np.ndarray, "C C"]:
    """Counts ``[C, C]``: row = true class, column = answer (host side, NumPy int64).

    Example:
        >>> confusion_matrix([0, 0, 1], [0, 1, 1], 2).tolist()
        [[1, 1], [0, 1]]
    """
    truth, predicted = np.asarray(truth), np.asarray(predicted)
    counts = np.zeros((num_classes, num_classes), np.int64)
    np.add.at(counts, (truth, predicted), 1)
    return counts


def per_class_success(
    truth: Int[Array, " Q"], predicted: Int[Array, " Q"], num_classes: int
) -> list[float]:
    """Fraction of the queries of each true class answered right, ``C`` floats (NaN for a
    class without queries). Host side."""
    truth, predicted = np.asarray(truth), np.asarray(predicted)
    correct = predicted == truth
    return [
        float(correct[truth == c].mean()) if np.any(truth == c) else float("nan")
        for c in range(num_classes)
    ]


def host_pose_errors(
    estimate: Float[Array, "... 3"], reference: Float[Array, "... 3"]
) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and absolute wrapped heading error (degrees, in ``[0, 180]``)
    per pose, ``[...]`` each, in float64 on the host (NumPy): the inputs are widened
    to float64 first, so a report's numbers do not depend on float32 rounding of the
    differences. :func:`position_errors` / :func:`heading_errors` are the traceable
    float32 forms."""
    estimate, reference = np.asarray(estimate, np.float64), np.asarray(reference, np.float64)
    position = np.linalg.norm(estimate[..., :2] - reference[..., :2], axis=-1)
    difference = estimate[..., 2] - reference[..., 2]
    heading = np.degrees(np.abs(np.remainder(difference + np.pi, 2 * np.pi) - np.pi))
    return position, heading


def run_error_statistics(errors: Float[Array, "B T"]) -> dict:
    """Statistics of per-step errors ``[B, T]`` of ``B`` independent runs (host side):
    ``mean`` (over runs and steps), ``final_mean`` (of the last step), ``p95`` (of all
    steps), ``sem`` (standard error of the mean over runs: the sample standard deviation
    of the run means over ``sqrt(B)``, 0 for one run) and ``per_run`` (the ``B`` run
    means).

    Example:
        >>> run_error_statistics([[1.0, 3.0], [2.0, 2.0]])["sem"]   # run means 2, 2
        0.0
    """
    errors = np.asarray(errors, np.float64)
    per_run = errors.mean(axis=1)
    runs = errors.shape[0]
    return {
        "mean": float(errors.mean()),
        "final_mean": float(errors[:, -1].mean()),
        "p95": float(np.percentile(errors, 95)),
        "sem": float(per_run.std(ddof=1) / math.sqrt(runs) if runs > 1 else 0.0),
        "per_run": [float(v) for v in per_run],
    }


def axis_errors(
    estimate: Float[Array, "... 3"], reference: Float[Array, "... 3"]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed errors ``estimate - reference`` along ``x``, along ``y`` and of the heading
    (wrapped as ``atan2(sin d, cos d)``, radians), ``[...]`` each, on the host (NumPy) in
    the inputs' dtype. For a corridor along ``x``: the along-corridor error, the
    lateral error and the heading error.

    Example:
        >>> truth = np.array([[0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])             # [T, 3]
        >>> estimates = np.array([[[0.1, 1.0, 0.1], [1.3, 0.9, 0.0]],
        ...                       [[-0.1, 1.0, 0.0], [0.9, 1.1, -0.1]]])     # [R, T, 3]
        >>> along, lateral, heading = axis_errors(estimates, truth)          # [R, T] each
        >>> along.round(3).tolist(), lateral.round(3).tolist()
        ([[0.1, 0.3], [-0.1, -0.1]], [[0.0, -0.1], [0.0, 0.1]])
    """
    estimate, reference = np.asarray(estimate), np.asarray(reference)
    along = estimate[..., 0] - reference[..., 0]
    lateral = estimate[..., 1] - reference[..., 1]
    difference = estimate[..., 2] - reference[..., 2]
    return along, lateral, np.arctan2(np.sin(difference), np.cos(difference))


def axis_error_summary(estimates: Float[Array, "R T 3"], reference: Float[Array, "T 3"]) -> dict:
    """RMS errors of ``R`` runs against one reference (:func:`axis_errors`, host side):
    ``along_rmse_m`` (``x``, over runs and steps), ``final_along_error_m`` (RMS over runs
    of the last step), ``max_along_error_m`` (largest ``|x|`` error), ``lateral_rmse_m``
    (``y``), ``heading_rmse_deg`` and ``along_rmse_m_per_run`` (``R`` values).

    Example:
        >>> truth = np.array([[0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])             # [T, 3]
        >>> estimates = np.array([[[0.1, 1.0, 0.1], [1.3, 0.9, 0.0]],
        ...                       [[-0.1, 1.0, 0.0], [0.9, 1.1, -0.1]]])     # [R, T, 3]
        >>> summary = axis_error_summary(estimates, truth)
        >>> round(summary["along_rmse_m"], 4), round(summary["max_along_error_m"], 4)
        (0.1732, 0.3)
    """
    along, lateral, heading = axis_errors(np.asarray(estimates), np.asarray(reference)[None])
    return {
        "along_rmse_m": float(np.sqrt(np.mean(along**2))),
        "final_along_error_m": float(np.sqrt(np.mean(along[:, -1] ** 2))),
        "max_along_error_m": float(np.max(np.abs(along))),
        "lateral_rmse_m": float(np.sqrt(np.mean(lateral**2))),
        "heading_rmse_deg": float(np.degrees(np.sqrt(np.mean(heading**2)))),
        "along_rmse_m_per_run": [float(np.sqrt(np.mean(x**2))) for x in along],
    }


def accepted_error_summary(
    errors: Float[Array, " N"], accepted: Bool[Array, " N"], unit: str = ""
) -> dict:
    """Errors of an estimator that may refuse (a matcher's validity flag), host side:
    ``rms_accepted`` (RMS over the accepted estimates, ``None`` if none is), the
    ``accepted_fraction``, and over every estimate, refused ones included, ``rms_raw``
    and ``median_abs_raw``; the last two show a failure that the first one hides.
    ``unit`` is appended to the names of the errors (``"_m"``: ``rms_accepted_m``).

    Example:
        >>> accepted_error_summary([0.1, -0.1, 2.0], [True, True, False])["rms_accepted"]
        0.1
    """
    errors, accepted = np.asarray(errors), np.asarray(accepted, bool)
    rms = float(np.sqrt(np.mean(errors[accepted] ** 2))) if accepted.any() else None
    return {
        f"rms_accepted{unit}": rms,
        "accepted_fraction": float(accepted.mean()),
        f"rms_raw{unit}": float(np.sqrt(np.mean(errors**2))),
        f"median_abs_raw{unit}": float(np.median(np.abs(errors))),
    }


def seed_summary(runs, tracked_below: float = 0.05) -> dict:
    """Several seeds of one tracking run, combined (host side).

    ``runs`` holds one dict per seed: :func:`tracking_summary` as floats and any other
    numbers (e.g. degenerate steps). The result has the median ``position_rmse_m``
    (one lost seed does not swamp it), the mean of every other key (the mean
    ``diverged_fraction`` does count a lost seed), each seed's ``position_rmse_m`` and
    ``diverged_fraction`` (``*_per_seed``), and ``tracked_seeds``: how many seeds have
    ``diverged_fraction < tracked_below``.

    Example:
        >>> runs = [{"position_rmse_m": 0.1, "diverged_fraction": 0.0},
        ...         {"position_rmse_m": 0.2, "diverged_fraction": 0.0},
        ...         {"position_rmse_m": 9.0, "diverged_fraction": 0.8}]
        >>> seed_summary(runs)["position_rmse_m"], seed_summary(runs)["tracked_seeds"]
        (0.2, 2)
    """
    if not runs:
        raise ValueError("seed_summary: runs must hold at least one seed, got none")
    values = {key: [run[key] for run in runs] for key in runs[0]}
    result = {key: float(np.mean(v)) for key, v in values.items() if key != "position_rmse_m"}
    result.update(
        position_rmse_m=float(np.median(values["position_rmse_m"])),
        position_rmse_m_per_seed=values["position_rmse_m"],
        diverged_fraction_per_seed=values["diverged_fraction"],
        tracked_seeds=int(sum(d < tracked_below for d in values["diverged_fraction"])),
    )
    return result


def logs_summary(per_log: dict, methods, tracked_below: float = 0.05) -> dict:
    """Several methods (parameter sets, filters) compared over several logs (host side).

    ``per_log[log][method]`` is a :func:`seed_summary` with ``seeds``, the number of
    seeds. A log counts as tracked by a method when its ``diverged_fraction`` is below
    ``tracked_below``. Per method the result has ``logs``, ``tracked_logs``, ``runs`` and
    ``tracked_runs`` (seeds, summed over the logs), ``mean_rmse_tracked_m`` (the mean
    ``position_rmse_m`` over the logs it tracks), ``median_rmse_m`` (over every log),
    ``mean_rmse_tracked_by_all_m`` (over the logs that every method tracks: a
    like-for-like comparison) and ``mean_diverged_fraction``; a mean over no log is
    ``None``. ``tracked_by_all`` lists those logs.

    Example:
        >>> a = {**seed_summary([{"position_rmse_m": 0.1, "diverged_fraction": 0.0}]), "seeds": 1}
        >>> b = {**seed_summary([{"position_rmse_m": 2.0, "diverged_fraction": 0.5}]), "seeds": 1}
        >>> table = logs_summary({"orebro": {"a": a, "b": b}}, ["a", "b"])
        >>> table["methods"]["a"]["tracked_logs"], table["methods"]["b"]["tracked_logs"]
        (1, 0)
        >>> table["methods"]["b"]["median_rmse_m"], table["tracked_by_all"]
        (2.0, [])
    """
    logs = list(per_log)
    tracked = {
        m: np.array([per_log[n][m]["diverged_fraction"] < tracked_below for n in logs])
        for m in methods
    }
    by_all = [n for i, n in enumerate(logs) if all(tracked[m][i] for m in methods)]
    table = {}
    for m in methods:
        rmse, ok = np.array([per_log[n][m]["position_rmse_m"] for n in logs]), tracked[m]
        common = np.array([per_log[n][m]["position_rmse_m"] for n in by_all])
        table[m] = {
            "logs": len(logs),
            "tracked_runs": int(sum(per_log[n][m]["tracked_seeds"] for n in logs)),
            "runs": int(sum(per_log[n][m]["seeds"] for n in logs)),
            "tracked_logs": int(ok.sum()),
            "mean_rmse_tracked_m": float(rmse[ok].mean()) if ok.any() else None,
            "median_rmse_m": float(np.median(rmse)),
            "mean_rmse_tracked_by_all_m": float(common.mean()) if common.size else None,
            "mean_diverged_fraction": float(
                np.mean([per_log[n][m]["diverged_fraction"] for n in logs])
            ),
        }
    return {"methods": table, "tracked_by_all": by_all}


def circular_median(angles) -> float:
    """A circular median of ``angles`` (radians, any shape): the sample minimising the sum
    of absolute wrapped differences to all the others (the first one on a tie). Host side
    (NumPy, float64), ``O(n^2)`` memory: for up to a few thousand angles.

    Example:
        >>> circular_median([3.1, -3.1, 3.0])      # the median across the +-pi seam
        3.1
    """
    angles = np.asarray(angles, np.float64).ravel()
    differences = angles[:, None] - angles[None, :]
    cost = np.sum(np.abs((differences + np.pi) % (2.0 * np.pi) - np.pi), axis=1)
    return float(angles[int(np.argmin(cost))])


def circular_mean_difference(a, b) -> float:
    """The circular mean of ``a - b`` (radians, broadcast together, flattened):
    ``arg mean exp(j (a - b))``, e.g. the heading offset between true and measured
    bearings. Host side (NumPy, float64)."""
    differences = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    return float(np.angle(np.mean(np.exp(1j * np.ravel(differences)))))


def finite_or_none_tree(value):
    """``value`` with every NaN or infinite float replaced by ``None`` (strict JSON in
    metrics files), recursively through dicts, lists and tuples (tuples become lists).

    Example:
        >>> finite_or_none_tree({"rmse": float("nan"), "per_seed": [0.1, float("inf")]})
        {'rmse': None, 'per_seed': [0.1, None]}
    """
    if isinstance(value, dict):
        return {key: finite_or_none_tree(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_none_tree(item) for item in value]
    return None if isinstance(value, float) and not math.isfinite(value) else value


__all__ += ["finite_or_none_tree"]


def region_recognition_summary(
    predicted: Int[Array, " Q"],
    candidates: Bool[Array, "Q R"],
    truth: Int[Array, " Q"],
    num_regions: int,
    per_region: bool = True,
    confidence: float = 0.95,
) -> dict:
    """One table row of a topological (region-level) localizer: the
    :func:`region_success_summary` of ``Q`` queries among ``R`` regions and, with
    ``per_region``, ``per_region_success`` (:func:`per_class_success`, ``R`` floats),
    ``confusion`` (:func:`confusion_matrix` as nested lists, rows the true regions),
    ``worst_region_success`` and ``best_region_success`` (their extremes), and the
    region answered most often (``most_answered_region``, lowest index on ties) with
    its count (``most_answered_count``). Host side (NumPy).

    Example:
        >>> row = region_recognition_summary([0, 1, 1], [[1, 0], [0, 1], [1, 1]], [0, 1, 0], 2)
        >>> row["success"], row["per_region_success"], row["confusion"]
        (0.666..., [0.5, 1.0], [[1, 1], [0, 1]])
        >>> row["most_answered_region"], row["most_answered_count"]
        (1, 2)
    """
    predicted = np.asarray(predicted)
    row = region_success_summary(predicted, candidates, truth, num_regions, confidence)
    if per_region:
        confusion = confusion_matrix(truth, predicted, num_regions)
        answers = confusion.sum(axis=0)  # per answered region
        row["per_region_success"] = per_class_success(truth, predicted, num_regions)
        row["confusion"] = confusion.tolist()
        row |= {
            "worst_region_success": min(row["per_region_success"]),
            "best_region_success": max(row["per_region_success"]),
            "most_answered_region": int(np.argmax(answers)),
            "most_answered_count": int(answers.max()),
        }
    return row


def find_row(rows: Sequence[dict], **fields) -> dict:
    """The first row of a table (a list of dicts) whose entries equal ``fields``.

    Example:
        >>> find_row([{"feature": "raw", "success": 0.3}, {"feature": "hue", "success": 0.6}],
        ...          feature="hue")["success"]
        0.6

    Raises:
        KeyError: no row matches (the error names ``fields``).
    """
    for row in rows:
        if all(row.get(name) == value for name, value in fields.items()):
            return row
    raise KeyError(f"no row with {fields}")


def rows_by_key(rows: Sequence[dict], keys: Sequence[str], drop: Sequence[str] = ()) -> dict:
    """A table's rows as nested dicts ``[row[keys[0]]][row[keys[1]]]...``, each holding
    the row without its key fields and without the fields in ``drop``, so one number
    can be looked up by name (``table["full"]["raw"]["l1"]["success"]``).

    Example:
        >>> rows_by_key([{"world": "in", "feature": "raw", "success": 0.5}], ["world", "feature"])
        {'in': {'raw': {'success': 0.5}}}
    """
    keyed: dict = {}
    for row in rows:
        node = keyed
        for name in keys[:-1]:
            node = node.setdefault(row[name], {})
        node[row[keys[-1]]] = {k: v for k, v in row.items() if k not in (*keys, *drop)}
    return keyed


__all__ += ["region_recognition_summary", "find_row", "rows_by_key"]


def distance_travelled(poses: Float[Array, "T 3"]) -> np.ndarray:
    """Path length ``[T]`` from the first pose to each pose, over the positions:
    ``s_0 = 0``, ``s_t = s_(t-1) + ||p_t - p_(t-1)||`` (``p = (x, y)``). Host side (NumPy;
    the steps and their sum in the poses' dtype, returned as float64), for plotting errors
    against the distance driven.

    Example:
        >>> distance_travelled([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [3.0, 5.0, 1.0]])
        array([0., 5., 6.])
    """
    positions = np.asarray(poses)[:, :2]
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


__all__ += ["distance_travelled"]


def run_pose_statistics(
    estimate: Float[Array, "B T 3"],
    reference: Float[Array, "B T 3"],
    lost_above: float | None = None,
) -> dict:
    """Pose-error statistics of ``B`` independent runs of ``T`` steps (host side, float64):
    the :func:`run_error_statistics` of the position errors of :func:`host_pose_errors`
    as ``position_error_m`` (mean over runs and steps), ``final_position_error_m``,
    ``position_error_p95_m``, ``position_error_m_sem`` and ``position_error_m_per_run``;
    ``median_run_position_error_m``, the median of the run means; ``heading_error_deg``,
    the mean absolute wrapped heading error; and with ``lost_above`` (m), ``lost_runs``,
    the number of runs whose mean position error is above it.

    Example:
        >>> truth = np.zeros((2, 3, 3))                                # [B, T, 3]
        >>> estimates = truth + np.array([[[0.3, 0.4, 0.0]], [[0.6, 0.8, 0.0]]])  # 0.5, 1 m
        >>> stats = run_pose_statistics(estimates, truth)
        >>> stats["position_error_m"], round(stats["position_error_m_sem"], 4)
        (0.75, 0.25)
    """
    position, heading = host_pose_errors(estimate, reference)
    stats = run_error_statistics(position)
    summary = {
        "position_error_m": stats["mean"],
        "heading_error_deg": float(heading.mean()),
        "final_position_error_m": stats["final_mean"],
        "position_error_p95_m": stats["p95"],
        "position_error_m_sem": stats["sem"],
        "position_error_m_per_run": stats["per_run"],
        "median_run_position_error_m": float(np.median(stats["per_run"])),
    }
    if lost_above is not None:
        summary["lost_runs"] = int(np.sum(np.asarray(stats["per_run"]) > lost_above))
    return summary


def pose_statistics_by_level(
    levels: Sequence[float],
    estimates: Float[Array, "L B T 3"],
    reference: Float[Array, "B T 3"],
    baseline: Float[Array, "B T 3"],
    lost_above: float | None = None,
    names: tuple[str, str] = ("mcl", "odometry"),
) -> dict:
    """A filter's :func:`run_pose_statistics` at each level of a condition (occlusion,
    noise, ...) beside a baseline that does not depend on it (dead reckoning).

    ``estimates[l]`` are the filter's runs at ``levels[l]``. Returns ``{str(level):
    row}``; a row holds the baseline's mean position and heading errors
    (``{names[1]}_position_error_m``, ``{names[1]}_heading_error_deg``) and the filter's
    statistics, each key prefixed ``{names[0]}_``.

    Example:
        >>> truth = np.zeros((1, 2, 3))                                # [B, T, 3]
        >>> odometry = truth + np.array([0.0, 0.3, 0.0])              # 0.3 m off in y
        >>> estimates = np.stack([truth + 0.1, truth + 0.2])         # [L, B, T, 3], 2 levels
        >>> table = pose_statistics_by_level([0.0, 0.5], estimates, truth, odometry)
        >>> row = table["0.5"]
        >>> round(row["mcl_position_error_m"], 4), row["odometry_position_error_m"]
        (0.2828, 0.3)
    """
    if len(levels) != len(estimates):
        raise ValueError(
            f"estimates must have one entry per level ({len(levels)}), got {len(estimates)}"
        )
    position, heading = host_pose_errors(baseline, reference)
    row = {
        f"{names[1]}_position_error_m": float(position.mean()),
        f"{names[1]}_heading_error_deg": float(heading.mean()),
    }
    return {
        str(float(level)): row
        | {
            f"{names[0]}_{key}": value
            for key, value in run_pose_statistics(estimate, reference, lost_above).items()
        }
        for level, estimate in zip(levels, estimates, strict=True)
    }


def paired_runs_below(
    table: dict, reference: dict, key: str = "mcl_position_error_m_per_run"
) -> dict[str, int]:
    """Per level of two :func:`pose_statistics_by_level` tables of paired runs (the same
    drives, noise and filter keys), how many runs have a lower per-run error ``key`` in
    ``table`` than in ``reference``.

    Example:
        >>> paired_runs_below({"0.0": {"e": [1.0, 3.0]}}, {"0.0": {"e": [2.0, 2.0]}}, "e")
        {'0.0': 1}
    """
    return {
        level: int(np.sum(np.asarray(row[key]) < np.asarray(reference[level][key])))
        for level, row in table.items()
    }


__all__ += ["run_pose_statistics", "pose_statistics_by_level", "paired_runs_below"]


# ------------------------------------------------------------------ runs of global localization


def _check_runs(estimates, reference, name: str = "reference", shape: str = "T 3") -> None:
    """``estimates [B, T, 3]`` (``B >= 1``) and ``reference`` of ``shape`` with the same
    ``B`` and ``T``; a one-line ``ValueError`` otherwise."""
    sizes: dict = {}
    runs = check_shape("estimates", estimates, "B T 3", dtype="real", sizes=sizes)[0]
    if runs < 1:
        raise ValueError(f"estimates must hold at least one run, got shape {np.shape(estimates)}")
    check_shape(name, reference, shape, dtype="real", sizes=sizes)


def success_summary(steps) -> dict:
    """Success statistics of ``B`` runs from their convergence steps ``steps [B]``
    (:func:`convergence_step`, ``-1``: not converged at the end).

    Returns ``successes`` (runs with ``steps >= 0``), ``success_rate``,
    ``success_rate_ci95`` (the :func:`wilson_interval` as ``[low, high]``), and
    ``median_steps_to_converge`` / ``mean_steps_to_converge`` over the successful runs
    (``None`` when there are none). Host side (NumPy).

    Example:
        >>> summary = success_summary(np.array([3, -1, 5, 4]))
        >>> summary["successes"], summary["success_rate"], summary["median_steps_to_converge"]
        (3, 0.75, 4.0)
    """
    steps = np.asarray(steps)
    if steps.ndim != 1 or steps.size == 0:
        raise ValueError(f"steps must be [B] with at least one run, got shape {steps.shape}")
    success = steps >= 0
    count, runs = int(success.sum()), int(steps.shape[0])
    low, high = wilson_interval(count, runs)
    return {
        "successes": count,
        "success_rate": count / runs,
        "success_rate_ci95": [low, high],
        "median_steps_to_converge": float(np.median(steps[success])) if count else None,
        "mean_steps_to_converge": float(np.mean(steps[success])) if count else None,
    }


def global_localization_summary(
    estimates: Float[Array, "B T 3"], reference: Float[Array, "T 3"]
) -> dict:
    """Global localization of ``B`` runs (seeds) of one trajectory ``reference``.

    ``success_rate`` (runs converged by the end and staying, :func:`convergence_step`
    with the default tolerances), ``median_steps_to_converge`` over the successful runs
    (``None`` if none), ``steps_to_converge_per_seed`` and
    ``final_position_error_m_per_seed`` (plain Python numbers).

    Example:
        >>> reference = jnp.zeros((5, 3))
        >>> estimates = jnp.stack([reference, reference.at[:, 0].set(2.0)])   # B = 2
        >>> summary = global_localization_summary(estimates, reference)
        >>> summary["success_rate"], summary["steps_to_converge_per_seed"]
        (0.5, [0, -1])
    """
    _check_runs(estimates, reference)
    steps = np.asarray(jax.vmap(convergence_step, in_axes=(0, None))(estimates, reference))
    outcome = success_summary(steps)
    final = position_errors(estimates[:, -1], reference[-1][None])
    return {
        "success_rate": outcome["success_rate"],
        "median_steps_to_converge": outcome["median_steps_to_converge"],
        "steps_to_converge_per_seed": [int(s) for s in steps],
        "final_position_error_m_per_seed": [float(e) for e in np.asarray(final)],
    }


def convergence_outcomes(
    estimates: Float[Array, "B T 3"],
    truth: Float[Array, "B T 3"],
    position_tolerance: float = DIVERGED_THRESHOLD_M,
    heading_tolerance_deg: float = CONVERGED_HEADING_DEG,
) -> dict[str, np.ndarray]:
    """Per-run outcomes of ``B`` runs, each against its own ``truth`` (NumPy ``[B]``).

    ``steps_to_converge`` (:func:`convergence_step`, ``-1``: failed), ``success``
    (``steps_to_converge >= 0``), ``final_position_error_m``,
    ``final_heading_error_deg`` (after the last step) and ``ever_converged`` (within
    both tolerances at some step, whether or not it stayed).

    Example:
        >>> truth = jnp.zeros((2, 4, 3))
        >>> estimates = truth.at[1, :2, 0].set(1.0)          # run 1 converges at step 2
        >>> convergence_outcomes(estimates, truth)["steps_to_converge"].tolist()
        [0, 2]
    """
    _check_runs(estimates, truth, "truth", "B T 3")
    estimates, truth = jnp.asarray(estimates), jnp.asarray(truth)

    def steps(e, r):
        return convergence_step(e, r, position_tolerance, heading_tolerance_deg)

    def ever(e, r):
        return converged_mask(e, r, position_tolerance, heading_tolerance_deg).any()

    steps_to_converge = np.asarray(jax.vmap(steps)(estimates, truth))
    final_position = position_errors(estimates[:, -1], truth[:, -1])
    final_heading = jnp.degrees(heading_errors(estimates[:, -1], truth[:, -1]))
    return {
        "steps_to_converge": steps_to_converge,
        "success": steps_to_converge >= 0,
        "final_position_error_m": np.asarray(final_position),
        "final_heading_error_deg": np.asarray(final_heading),
        "ever_converged": np.asarray(jax.vmap(ever)(estimates, truth)),
    }


def per_run_errors(
    estimates: Float[Array, "B T 3"], reference: Float[Array, "T 3"]
) -> tuple[np.ndarray, np.ndarray]:
    """Position errors ``[B, T]`` (m) and heading errors ``[B, T]`` (degrees, absolute)
    of ``B`` runs against one ``reference`` trajectory (NumPy)."""
    _check_runs(estimates, reference)
    positions = jax.vmap(position_errors, in_axes=(0, None))(estimates, reference)
    headings = jax.vmap(heading_errors, in_axes=(0, None))(estimates, reference)
    return np.asarray(positions), np.degrees(np.asarray(headings))


def position_spread(covariances: Float[Array, "... 3 3"]) -> np.ndarray:
    """The particle spread ``sqrt(var_x + var_y)`` (m) of pose covariances ``[..., 3, 3]``."""
    check_shape("covariances", covariances, "... 3 3", dtype="real")
    covariances = np.asarray(covariances)
    return np.sqrt(np.trace(covariances[..., :2, :2], axis1=-2, axis2=-1))


def agreement_summary(
    estimates: Float[Array, "B T 3"], spreads: Float[Array, "B T"], converged_spread: float
) -> dict:
    """Convergence of ``B`` global-localization runs of one log without ground truth.

    The runs agree (:func:`agreement_step`) and each run's particle spread
    (:func:`position_spread`) falls below ``converged_spread`` and stays there
    (:func:`first_step_staying`). Returns ``steps_to_agreement`` (within 0.5 m),
    ``steps_to_agreement_1m``, ``converged_fraction``, ``median_steps_to_converge``
    (over the converged runs, ``None`` if none), ``steps_to_converge_per_seed``,
    ``final_spread_m_per_seed`` and ``final_seed_disagreement_m`` (the largest distance
    between two runs' final positions).

    Example:
        >>> estimates = jnp.zeros((2, 3, 3))
        >>> spreads = jnp.array([[2.0, 0.1, 0.1], [2.0, 2.0, 0.1]])
        >>> summary = agreement_summary(estimates, spreads, 0.5)
        >>> summary["steps_to_converge_per_seed"], summary["median_steps_to_converge"]
        ([1, 2], 1.5)
    """
    _check_runs(estimates, spreads, "spreads", "B T")
    converged_spread = static_number("converged_spread", converged_spread, low=0.0)
    spreads = np.asarray(spreads)
    converged = spreads <= converged_spread
    steps = np.asarray(jax.vmap(first_step_staying)(jnp.asarray(converged)))
    outcome = success_summary(steps)
    final = np.asarray(estimates)[:, -1]
    agree = np.linalg.norm(final[:, None, :2] - final[None, :, :2], axis=-1)
    return {
        "steps_to_agreement": int(agreement_step(jnp.asarray(estimates))),
        "steps_to_agreement_1m": int(agreement_step(jnp.asarray(estimates), 1.0)),
        "converged_fraction": outcome["success_rate"],
        "median_steps_to_converge": outcome["median_steps_to_converge"],
        "steps_to_converge_per_seed": [int(s) for s in steps],
        "final_spread_m_per_seed": [float(s) for s in spreads[:, -1]],
        "final_seed_disagreement_m": float(agree.max()),
    }


__all__ += [
    "agreement_summary",
    "convergence_outcomes",
    "global_localization_summary",
    "per_run_errors",
    "position_spread",
    "success_summary",
]


# The fields region_recognition_summary adds with per_region=True.
PER_REGION_FIELDS = (
    "per_region_success",
    "confusion",
    "worst_region_success",
    "best_region_success",
    "most_answered_region",
    "most_answered_count",
)


def ablation_rows(
    tables: dict[str, list[dict]], main: str, distance: str = "l1", drop=PER_REGION_FIELDS
) -> list[dict]:
    """The rows of a paired ablation as one table: the rows of every condition of
    ``tables`` (``{condition: rows}``) but ``main``, then the ``main`` condition's rows
    at ``distance`` without the fields in ``drop`` (its per-region tables), so that every
    condition is read at the same distance and with the same fields. ``[]`` when
    ``tables`` holds ``main`` alone (no ablation).

    Example:
        >>> tables = {"full": [{"distance": "l1", "success": 0.6, "confusion": [[3]]},
        ...                    {"distance": "jeffrey", "success": 0.7}],
        ...           "no_change": [{"distance": "l1", "success": 0.9}]}
        >>> ablation_rows(tables, "full")
        [{'distance': 'l1', 'success': 0.9}, {'distance': 'l1', 'success': 0.6}]
        >>> ablation_rows({"full": tables["full"]}, "full")
        []
    """
    rows = [row for condition, found in tables.items() if condition != main for row in found]
    if not rows:
        return []
    kept = [row for row in tables[main] if row["distance"] == distance]
    return rows + [{key: value for key, value in row.items() if key not in drop} for row in kept]


__all__ += ["PER_REGION_FIELDS", "ablation_rows"]


def mean_over_levels(
    table: dict, keys: Sequence[str] = ("mcl_position_error_m", "mcl_heading_error_deg")
) -> dict[str, float]:
    """The mean over the levels of a :func:`pose_statistics_by_level` table (``{level:
    row}``) of each of ``keys``, one number for a whole study.

    Example:
        >>> mean_over_levels({"0.0": {"e": 1.0}, "0.5": {"e": 2.0}}, ["e"])
        {'e': 1.5}

    Raises:
        ValueError: ``table`` without a level, or a key missing from a level's row.
    """
    if not table:
        raise ValueError("table must hold at least one level, got none")
    for level, row in table.items():
        missing = [key for key in keys if key not in row]
        if missing:
            raise ValueError(f"keys {missing} are not in the row of level {level!r} of table")
    return {key: float(np.mean([row[key] for row in table.values()])) for key in keys}


__all__ += ["mean_over_levels"]


def mean_seed_summary(estimates: Float[Array, "S T 3"], reference: Float[Array, "T 3"]) -> dict:
    """Several seeds of one tracking run, averaged (host side): the mean over the seeds of
    every :func:`tracking_summary` value, and each seed's ``position_rmse_m``
    (``position_rmse_m_per_seed``). Unlike :func:`seed_summary`, the RMSE is the mean.

    Example:
        >>> truth = jnp.zeros((4, 3))
        >>> estimates = jnp.stack([truth + jnp.array([[0.1, 0.0, 0.0]]), truth + 0.3])
        >>> summary = mean_seed_summary(estimates, truth)
        >>> [round(r, 3) for r in summary["position_rmse_m_per_seed"]]
        [0.1, 0.424]
        >>> round(summary["position_rmse_m"], 3)
        0.262
    """
    _check_runs(estimates, reference)
    runs = [
        {name: float(value) for name, value in tracking_summary(e, reference).items()}
        for e in estimates
    ]
    summary = {name: float(np.mean([run[name] for run in runs])) for name in runs[0]}
    summary["position_rmse_m_per_seed"] = [run["position_rmse_m"] for run in runs]
    return summary


__all__ += ["mean_seed_summary"]


def network_error_summary(errors: Float[Array, "B N"], localized: Bool[Array, "B N"]) -> dict:
    """Statistics of ``B`` localized networks of ``N`` nodes (host side): per network,
    ``sigma_p = sqrt(mean e_i^2)`` over its localized nodes and the fraction localized;
    ``sigma_p`` (the mean over the networks that localized a node), ``sigma_p_median``,
    ``sigma_p_std`` (their sample standard deviation, 0 for one), ``localized_fraction``
    (the mean over all networks), ``networks_without_fix`` and the per-network lists
    ``per_network_sigma_p`` (None: nothing localized) and ``per_network_localized``.

    Example:
        >>> s = network_error_summary([[3.0, 4.0, 0.0]], [[True, True, False]])
        >>> round(s["sigma_p"], 3), round(s["localized_fraction"], 3)
        (3.536, 0.667)
    """
    errors, done = np.asarray(errors, np.float64), np.asarray(localized, bool)
    if errors.ndim != 2 or errors.shape != done.shape or errors.size == 0:
        raise ValueError(
            f"errors and localized must be non-empty [B, N] of one shape, got "
            f"{errors.shape} and {done.shape}"
        )
    count = done.sum(1)
    squared = np.where(done, errors**2, 0.0).sum(1)
    sigma = np.sqrt(squared / np.maximum(count, 1))
    fixed = sigma[count > 0]
    return {
        "sigma_p": float(fixed.mean()) if fixed.size else None,
        "sigma_p_median": float(np.median(fixed)) if fixed.size else None,
        "sigma_p_std": float(fixed.std(ddof=1)) if fixed.size > 1 else 0.0,
        "localized_fraction": float(done.mean()),
        "networks_without_fix": int((count == 0).sum()),
        "per_network_sigma_p": [float(v) if c else None for v, c in zip(sigma, count, strict=True)],
        "per_network_localized": [float(v) for v in done.mean(1)],
    }


__all__ += ["network_error_summary"]


def position_error_summary(estimates, truth) -> dict:
    """RMSE, median and 90th percentile of the planar position errors
    ``||p^_t - p_t||`` over the epochs with a truth (finite ``truth``) and an estimate
    (finite ``estimates``; the others are counted as ``num_missing``), host side.

    Args:
        estimates: ``[T, D]``, ``D >= 2`` (poses or positions); NaN: no estimate.
        truth: ``[T, 2]`` (NaN rows: no truth at that epoch).

    Returns:
        ``{"position_rmse_m", "position_median_m", "position_p90_m", "num_epochs",
        "num_missing"}``; the statistics are ``None`` when no epoch has both.

    Example:
        >>> summary = position_error_summary([[0.0, 0.0], [0.0, 0.3], [9.0, 9.0], [np.nan] * 2],
        ...                                  [[0.0, 0.4], [0.0, 0.0], [np.nan] * 2, [1.0, 1.0]])
        >>> [round(value, 4) for value in summary.values()]   # RMSE, median, p90, counts
        [0.3536, 0.35, 0.39, 2, 1]
    """
    estimates, truth = np.asarray(estimates, np.float64), np.asarray(truth, np.float64)
    if estimates.ndim != 2 or estimates.shape[1] < 2 or truth.shape != (len(estimates), 2):
        raise ValueError(
            f"estimates must be [T, D >= 2] and truth [T, 2], got {estimates.shape} and "
            f"{truth.shape}"
        )
    has_truth = np.all(np.isfinite(truth), axis=1)
    has_estimate = np.all(np.isfinite(estimates[:, :2]), axis=1)
    scored = has_truth & has_estimate
    errors = np.linalg.norm(estimates[scored, :2] - truth[scored], axis=1)
    statistics = [float(np.sqrt(np.mean(errors**2))), float(np.median(errors)),
                  error_percentile(errors, 90)] if errors.size else [math.nan] * 3  # fmt: skip
    return {
        **dict(
            zip(
                ("position_rmse_m", "position_median_m", "position_p90_m"),
                map(finite_or_none, statistics),
                strict=True,
            )
        ),  # fmt: skip
        "num_epochs": int(errors.size),
        "num_missing": int(np.sum(has_truth & ~has_estimate)),
    }


__all__ += ["position_error_summary"]
