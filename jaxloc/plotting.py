"""Figures for experiments (the only module that imports matplotlib; experiments import it)."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_trajectories", "plot_errors", "save_figure"]


def save_figure(fig, path: str) -> None:
    """Save atomically (temp file + rename) and close."""
    tmp = f"{path}.tmp.png"
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    os.replace(tmp, path)


def _show_map(ax, grid):
    data = np.asarray(grid.data)
    image = np.full(data.shape, 0.75)
    image[data == 0] = 1.0
    image[data == 100] = 0.0
    x0, x1, y0, y1 = (float(v) for v in np.asarray(grid.extent))
    ax.imshow(image, origin="lower", extent=(x0, x1, y0, y1), cmap="gray", vmin=0, vmax=1)


def plot_trajectories(
    grid, path, truth=None, estimates=None, odometry=None, snapshots=(), title=""
):
    """Map with reference, estimate and odometry tracks and particle snapshots."""
    fig, ax = plt.subplots(figsize=(8, 8))
    _show_map(ax, grid)
    colours = plt.cm.viridis(np.linspace(0, 1, max(len(snapshots), 1)))
    for (step, particles, log_weights), colour in zip(snapshots, colours, strict=False):
        particles = np.asarray(particles)
        live = np.isfinite(np.asarray(log_weights))
        shown = particles[live][:: max(1, live.sum() // 500)]
        ax.scatter(
            shown[:, 0], shown[:, 1], s=1, color=colour, alpha=0.5, label=f"particles t={step}"
        )
    if odometry is not None:
        ax.plot(odometry[:, 0], odometry[:, 1], color="tab:orange", lw=0.8, label="odometry")
    if truth is not None:
        ax.plot(truth[:, 0], truth[:, 1], color="tab:green", lw=1.2, label="reference")
    if estimates is not None:
        estimates = np.asarray(estimates)
        if estimates.ndim == 2:
            estimates = estimates[None]
        for i, est in enumerate(estimates):
            ax.plot(
                est[:, 0],
                est[:, 1],
                color="tab:red",
                lw=0.8,
                ls="--",
                label="estimate" if i == 0 else None,
            )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="upper right", fontsize=7, markerscale=5)
    save_figure(fig, path)


def plot_errors(position_errors, heading_errors_deg, path, title=""):
    """Position and heading error against the step, one line per run."""
    position_errors = np.atleast_2d(position_errors)
    heading_errors_deg = np.atleast_2d(heading_errors_deg)
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for p, h in zip(position_errors, heading_errors_deg, strict=True):
        axes[0].plot(p, lw=0.8)
        axes[1].plot(h, lw=0.8)
    axes[0].axhline(0.5, color="k", ls=":", lw=0.8)
    axes[0].set_ylabel("position error [m]")
    axes[0].set_yscale("symlog", linthresh=0.1)
    axes[1].set_ylabel("heading error [deg]")
    axes[1].set_xlabel("step")
    axes[0].set_title(title)
    save_figure(fig, path)


def plot_convergence_histogram(steps, num_steps: int, path: str, title: str = "") -> None:
    """Histogram of the steps to converge of the successful runs (``steps >= 0``)."""
    steps = np.asarray(steps)
    done = steps[steps >= 0]
    fig, ax = plt.subplots(figsize=(7, 4))
    bins = np.linspace(0, num_steps, min(num_steps, 50) + 1)
    ax.hist(done, bins=bins, color="tab:blue", edgecolor="white")
    if done.size:
        ax.axvline(np.median(done), color="k", ls="--", lw=1, label=f"median {np.median(done):g}")
        ax.legend()
    ax.set_xlabel("steps to converge (successful runs)")
    ax.set_ylabel("runs")
    ax.set_xlim(0, num_steps)
    ax.set_title(title or f"{done.size} of {steps.size} runs converged")
    save_figure(fig, path)


def plot_error_cdf(final_errors, path: str, threshold: float, title: str = "") -> None:
    """Empirical CDF of the final position error over the runs (log x axis)."""
    errors = np.sort(np.asarray(final_errors, np.float64))
    fraction = np.arange(1, errors.size + 1) / max(errors.size, 1)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.step(np.maximum(errors, 1e-3), fraction, where="post", color="tab:red")
    ax.axvline(threshold, color="k", ls=":", lw=1, label=f"{threshold:g} m")
    ax.set_xscale("log")
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("final position error [m]")
    ax.set_ylabel("fraction of runs")
    ax.set_title(title)
    ax.legend(loc="lower right")
    ax.grid(True, which="both", alpha=0.3)
    save_figure(fig, path)


# ------------------------------------------------------------------ the experiment


def plot_calibration_curves(path, gd_losses, em_history, true_nll) -> None:
    """NLL per beam against iteration for gradient descent and EM (log-scaled gap)."""
    em_history = em_history[np.isfinite(em_history)]
    best = min(float(np.min(gd_losses)), float(np.min(em_history)), true_nll)
    fig, axis = plt.subplots(figsize=(6, 4))
    axis.semilogy(
        np.arange(1, len(gd_losses) + 1), gd_losses - best + 1e-6, label="gradient descent (Adam)"
    )
    axis.semilogy(
        np.arange(1, len(em_history) + 1), em_history - best + 1e-6, label="EM (table 6.2)"
    )
    axis.axhline(true_nll - best + 1e-6, color="k", ls=":", label="true parameters")
    axis.set_xlabel("iteration")
    axis.set_ylabel("NLL per beam - best (nats)")
    axis.set_title("beam-model intrinsics at known poses")
    axis.legend()
    save_figure(fig, path)


def plot_heldout_rmse(heldout: dict, sets, path: str) -> None:
    """Grouped bar chart of held-out position RMSE per log and set (log scale)."""
    logs = list(heldout)
    width = 0.8 / len(sets)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(logs)), 4.5))
    for k, set_name in enumerate(sets):
        values = [max(heldout[n][set_name]["position_rmse_m"], 1e-3) for n in logs]
        ax.bar(
            np.arange(len(logs)) + (k - (len(sets) - 1) / 2) * width, values, width, label=set_name
        )
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(logs)))
    ax.set_xticklabels(logs, rotation=30, ha="right")
    ax.set_ylabel("position RMSE (m, log scale)")
    ax.set_title("held-out CARMEN logs: pose tracking RMSE per parameter set")
    ax.axhline(0.5, color="grey", linewidth=0.8, linestyle="--")
    ax.legend(fontsize=8)
    save_figure(fig, path)


def plot_bearing_fixes(
    path: str,
    anchors,
    true_positions,
    estimated_poses,
    error_series: dict,
    heading_convention: str = "compass",
    title: str = "",
) -> None:
    """Pose fixes from bearings: a map and error CDFs side by side.

    Left: anchors (stars), true positions (circles) joined to the estimates (crosses, an
    arrow along the estimated heading). ``estimated_poses`` rows are ``(x, y, heading)``
    (NaN rows: no fix); headings in radians, compass (0 along +y, clockwise) or math
    (``heading_convention="math"``). Right: the empirical CDF of each error series
    (``label -> values`` in degrees).
    """
    anchors = np.asarray(anchors, np.float64)
    truth = np.asarray(true_positions, np.float64)
    poses = np.asarray(estimated_poses, np.float64)
    fig, (ax_map, ax_cdf) = plt.subplots(1, 2, figsize=(12, 5))
    ax_map.scatter(anchors[:, 0], anchors[:, 1], marker="*", s=160, c="tab:orange", label="anchors")
    ax_map.scatter(truth[:, 0], truth[:, 1], facecolors="none", edgecolors="k", s=50, label="truth")
    fixed = np.all(np.isfinite(poses), axis=1)
    est = poses[fixed]
    ax_map.scatter(est[:, 0], est[:, 1], marker="x", c="tab:blue", s=40, label="estimate")
    for t, p in zip(truth[fixed], est, strict=True):
        ax_map.plot([t[0], p[0]], [t[1], p[1]], c="tab:blue", lw=0.8, alpha=0.6)
    if heading_convention == "compass":
        u, v = np.sin(est[:, 2]), np.cos(est[:, 2])
    else:
        u, v = np.cos(est[:, 2]), np.sin(est[:, 2])
    ax_map.quiver(est[:, 0], est[:, 1], u, v, color="tab:blue", scale=25, width=0.004)
    ax_map.set_aspect("equal")
    ax_map.set_xlabel("x [m]")
    ax_map.set_ylabel("y [m]")
    ax_map.legend(loc="center", fontsize=8, framealpha=0.6)
    ax_map.grid(True, alpha=0.3)
    ax_map.set_title(title)
    for label, values in error_series.items():
        values = np.sort(np.abs(np.asarray(values, np.float64)))
        fraction = np.arange(1, values.size + 1) / max(values.size, 1)
        ax_cdf.step(values, fraction, where="post", label=label)
    ax_cdf.set_xlabel("error [deg]")
    ax_cdf.set_ylabel("fraction")
    ax_cdf.set_ylim(0, 1.02)
    ax_cdf.legend(loc="lower right", fontsize=8)
    ax_cdf.grid(True, alpha=0.3)
    save_figure(fig, path)
