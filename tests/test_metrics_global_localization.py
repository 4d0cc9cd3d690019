"""jaxloc.metrics for runs of global localization (success_summary,
global_localization_summary, convergence_outcomes, per_run_errors, position_spread,
agreement_summary) against brute-force NumPy loops over runs and steps."""

import math

import numpy as np
import pytest

from jaxloc import metrics

B, T = 5, 12


def wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


def runs(seed=0):
    """Estimates [B, T, 3] that approach a reference [T, 3] at run-specific steps, with
    one run that never does and one that converges and leaves again."""
    rng = np.random.default_rng(seed)
    reference = np.cumsum(rng.normal(0.0, 0.3, (T, 3)), axis=0).astype(np.float32)
    scale = np.ones((B, T, 1), np.float32)
    for b in range(B):
        scale[b, 2 + b :] = 0.01
    scale[3] = 3.0  # never converges
    scale[4, -2:] = 3.0  # converged, then lost
    estimates = reference[None] + scale * rng.normal(0.0, 1.0, (B, T, 3)).astype(np.float32)
    return estimates.astype(np.float32), reference


def first_staying(ok):
    """First index from which ``ok`` holds to the end, by a loop; -1 if it fails at the end."""
    if not ok[-1]:
        return -1
    t = len(ok) - 1
    while t > 0 and ok[t - 1]:
        t -= 1
    return t


def brute_within(estimate, reference, position_m, heading_deg):
    position = np.hypot(*(estimate[:, :2] - reference[:, :2]).T)
    heading = np.abs(wrap(estimate[:, 2] - reference[:, 2]))
    return (position <= position_m) & (heading <= math.radians(heading_deg))


def test_success_summary_counts_and_wilson_interval():
    steps = np.array([4, -1, 2, 7, -1, 3])
    summary = metrics.success_summary(steps)
    assert summary["successes"] == 4 and summary["success_rate"] == 4 / 6
    assert summary["median_steps_to_converge"] == 3.5
    assert summary["mean_steps_to_converge"] == 4.0
    assert summary["success_rate_ci95"] == list(metrics.wilson_interval(4, 6))
    none = metrics.success_summary(np.array([-1, -1]))
    assert none["successes"] == 0 and none["median_steps_to_converge"] is None


def test_global_localization_summary_equals_the_loop():
    estimates, reference = runs()
    summary = metrics.global_localization_summary(estimates, reference)
    steps = [first_staying(brute_within(e, reference, 0.5, 10.0)) for e in estimates]
    assert summary["steps_to_converge_per_seed"] == steps
    assert -1 in steps and any(s > 0 for s in steps)
    succeeded = [s for s in steps if s >= 0]
    assert summary["success_rate"] == pytest.approx(len(succeeded) / B)
    assert summary["median_steps_to_converge"] == float(np.median(succeeded))
    final = [float(np.hypot(*(e[-1, :2] - reference[-1, :2]))) for e in estimates]
    np.testing.assert_allclose(summary["final_position_error_m_per_seed"], final, rtol=1e-6)


def test_convergence_outcomes_per_run_truth():
    estimates, reference = runs(1)
    truth = np.stack([reference + 0.5 * b for b in range(B)]).astype(np.float32)
    estimates = estimates + (truth - reference[None])
    outcomes = metrics.convergence_outcomes(estimates, truth, 0.3, 15.0)
    for b in range(B):
        within = brute_within(estimates[b], truth[b], 0.3, 15.0)
        assert outcomes["steps_to_converge"][b] == first_staying(within)
        assert outcomes["success"][b] == (first_staying(within) >= 0)
        assert outcomes["ever_converged"][b] == within.any()
        error = estimates[b, -1] - truth[b, -1]
        assert outcomes["final_position_error_m"][b] == pytest.approx(np.hypot(*error[:2]), 1e-5)
        heading = math.degrees(abs(wrap(error[2])))
        assert outcomes["final_heading_error_deg"][b] == pytest.approx(heading, abs=1e-3)
    assert outcomes["ever_converged"][4] and not outcomes["success"][4]


def test_per_run_errors_and_position_spread():
    estimates, reference = runs(2)
    positions, headings = metrics.per_run_errors(estimates, reference)
    assert positions.shape == headings.shape == (B, T)
    delta = estimates - reference[None]
    np.testing.assert_allclose(positions, np.hypot(delta[..., 0], delta[..., 1]), rtol=1e-5)
    np.testing.assert_allclose(headings, np.degrees(np.abs(wrap(delta[..., 2]))), atol=1e-3)
    rng = np.random.default_rng(3)
    factors = rng.normal(size=(B, T, 3, 3))
    covariances = factors @ np.swapaxes(factors, -1, -2)
    spreads = metrics.position_spread(covariances)
    np.testing.assert_allclose(
        spreads, np.sqrt(covariances[..., 0, 0] + covariances[..., 1, 1]), rtol=1e-12
    )


def test_agreement_summary_equals_the_loop():
    estimates, _ = runs(4)
    estimates[:, 6:, :2] = estimates[0, 6:, :2] + 0.05 * np.arange(B)[:, None, None]  # agree
    spreads = np.linspace(3.0, 0.1, T)[None] * np.arange(1, B + 1)[:, None]
    summary = metrics.agreement_summary(estimates, spreads, 0.5)
    steps = [first_staying(s <= 0.5) for s in spreads]
    assert summary["steps_to_converge_per_seed"] == steps
    converged = [s for s in steps if s >= 0]
    assert summary["converged_fraction"] == len(converged) / B
    assert summary["median_steps_to_converge"] == float(np.median(converged))
    worst = [
        max(
            np.hypot(*(estimates[i, t, :2] - estimates[j, t, :2]))
            for i in range(B)
            for j in range(B)
        )
        for t in range(T)
    ]
    assert summary["steps_to_agreement"] == first_staying(np.array(worst) <= 0.5)
    assert summary["steps_to_agreement_1m"] == first_staying(np.array(worst) <= 1.0)
    assert summary["steps_to_agreement"] == 6
    assert summary["final_seed_disagreement_m"] == pytest.approx(worst[-1], rel=1e-5)
    assert summary["final_spread_m_per_seed"] == pytest.approx(list(spreads[:, -1]))


def test_bad_shapes_raise_one_line():
    estimates, reference = runs()
    spreads = np.ones((B, T))
    cases = [
        (metrics.global_localization_summary, (estimates, reference[:-1]), r"reference .*T = 12"),
        (
            metrics.global_localization_summary,
            (estimates[0], reference),
            r"estimates .*\[B, T, 3\]",
        ),
        (metrics.per_run_errors, (estimates[:0], reference), r"estimates must hold at least one"),
        (
            metrics.convergence_outcomes,
            (estimates, reference),
            r"truth must have shape \[B, T, 3\]",
        ),
        (metrics.agreement_summary, (estimates, spreads[:, 1:], 0.5), r"spreads .*T = 12"),
        (metrics.agreement_summary, (estimates, spreads, -1.0), r"converged_spread must be a non-"),
        (metrics.position_spread, (np.eye(2),), r"covariances must have shape \[\.\.\., 3, 3\]"),
        (metrics.success_summary, (np.array([], int),), r"steps must be \[B\] with at least one"),
    ]
    for function, args, message in cases:
        with pytest.raises(ValueError, match=message):
            function(*args)
