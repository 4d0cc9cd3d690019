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
