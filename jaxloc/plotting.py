"""Figures for experiments (the only module that imports matplotlib; experiments import it)."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_trajectories", "plot_errors", "plot_kidnapping", "save_figure"]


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


_LINE_STYLES = ("-", "--", "-.", ":")


def _run_styles(count: int) -> list[dict]:
    """Distinct line styles for ``count`` runs: a colour each (tab10), the dash cycling
    as well, so runs stay apart in grey print and past ten colours."""
    colours = plt.cm.tab10(np.arange(count) % 10)
    return [
        {"color": colours[i], "ls": _LINE_STYLES[(i + i // 10) % len(_LINE_STYLES)]}
        for i in range(count)
    ]


def _chosen_snapshots(snapshots, count: int) -> list:
    """At most ``count`` snapshots, evenly spread, the first and last included."""
    snapshots = list(snapshots)
    if len(snapshots) <= count:
        return snapshots
    picks = np.unique(np.round(np.linspace(0, len(snapshots) - 1, count)).astype(int))
    return [snapshots[i] for i in picks]


def _live_particles(particles, log_weights, most: int = 2000):
    """The particles with finite log-weight, thinned to at most ``most``."""
    particles = np.asarray(particles)
    live = particles[np.isfinite(np.asarray(log_weights))]
    return live[:: max(1, len(live) // most)]


def plot_trajectories(
    grid,
    path,
    truth=None,
    estimates=None,
    odometry=None,
    snapshots=(),
    title="",
    labels=None,
    zoom_snapshots: int = 4,
):
    """Map with the reference, estimate(s) and odometry tracks, and particle snapshots.

    Args:
        grid: the :class:`~jaxloc.maps.OccupancyGrid` drawn underneath.
        path: the PNG to write.
        truth, odometry: ``[T, 3]`` tracks (optional).
        estimates: ``[T, 3]`` or ``[B, T, 3]`` (several runs, e.g. seeds).
        snapshots: ``(step, particles [N, 3], log_weights [N])`` tuples (those of
            :func:`jaxloc.filters.run_chunked`): each cloud is drawn on the map in its
            own colour, and up to ``zoom_snapshots`` of them (evenly spread) get a
            zoomed panel under the map, where a tracking cloud of a few centimetres is
            visible, with the true pose at that step (``truth[step - 1]``).
        title: the map's title.
        labels: one legend label per estimate; given, each estimate gets its own
            colour and dash (:func:`_run_styles`) and a dot at its start. ``None``:
            all estimates in one style, labelled ``estimate``.
        zoom_snapshots: most zoomed panels (0: none).

    Example:
        >>> import os
        >>> from jaxloc import sim
        >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                    # a 10 x 4 m room
        >>> truth = np.stack([np.linspace(1, 9, 30), np.full(30, 2.0), np.zeros(30)], axis=1)
        >>> per_seed = np.stack([truth + 0.1, truth - 0.1])             # [B, T, 3]
        >>> plot_trajectories(grid, "global.png", truth=truth, estimates=per_seed,
        ...                   labels=[f"seed {i}" for i in range(len(per_seed))])
        >>> os.path.exists("global.png")
        True
    """
    zoomed = _chosen_snapshots(snapshots, zoom_snapshots) if zoom_snapshots else []
    if zoomed:
        fig = plt.figure(figsize=(9, 11.5))
        layout = fig.add_gridspec(2, len(zoomed), height_ratios=(4, 1.3), hspace=0.25)
        ax = fig.add_subplot(layout[0, :])
        zoom_axes = [fig.add_subplot(layout[1, i]) for i in range(len(zoomed))]
    else:
        fig, ax = plt.subplots(figsize=(9, 8))
        zoom_axes = []
    _show_map(ax, grid)
    colour_of = {}
    for index, (step, particles, log_weights) in enumerate(snapshots):
        shown = _live_particles(particles, log_weights)
        colour = colour_of[step] = _SNAPSHOT_COLOURS[index % len(_SNAPSHOT_COLOURS)]
        ax.scatter(
            shown[:, 0], shown[:, 1], s=4, color=colour, alpha=0.6, lw=0,
            label=f"particles t={step}", zorder=3,
        )  # fmt: skip
    if odometry is not None:
        ax.plot(odometry[:, 0], odometry[:, 1], color="tab:orange", lw=0.8, label="odometry")
    if truth is not None:
        ax.plot(truth[:, 0], truth[:, 1], color="tab:green", lw=1.4, label="reference")
    if estimates is not None:
        estimates = np.asarray(estimates)
        if estimates.ndim == 2:
            estimates = estimates[None]
        if labels is None:
            for i, est in enumerate(estimates):
                label = "estimate" if i == 0 else None
                ax.plot(est[:, 0], est[:, 1], color="tab:red", lw=0.8, ls="--", label=label)
        else:
            if len(labels) != len(estimates):
                raise ValueError(
                    f"labels must have one entry per estimate ({len(estimates)}), got {len(labels)}"
                )
            for est, label, style in zip(
                estimates, labels, _run_styles(len(estimates)), strict=True
            ):
                ax.plot(est[:, 0], est[:, 1], lw=1.0, label=label, **style)
                ax.plot(est[0, 0], est[0, 1], "o", ms=4, color=style["color"])
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, markerscale=3)
    for zoom, (step, particles, log_weights) in zip(zoom_axes, zoomed, strict=True):
        _zoom_on_cloud(zoom, grid, step, particles, log_weights, colour_of[step], ax.lines)
        if truth is not None and 0 < step <= len(truth):
            pose = np.asarray(truth)[step - 1]
            zoom.plot(pose[0], pose[1], "+", color="tab:green", ms=12, mew=2, zorder=4)
    if zoom_axes:
        zoom_axes[0].set_ylabel("zoomed; + true pose", fontsize=8)
    save_figure(fig, path)


_SNAPSHOT_COLOURS = ("tab:blue", "tab:purple", "tab:brown", "tab:pink", "tab:cyan", "tab:olive")


def _zoom_on_cloud(ax, grid, step, particles, log_weights, colour, lines) -> None:
    """One particle snapshot, zoomed on the cloud (a window of at least 0.5 m), over the
    map and the tracks ``lines`` of the main panel."""
    shown = _live_particles(particles, log_weights)
    centre = np.median(shown[:, :2], axis=0)
    spread = np.sqrt(np.mean(np.sum((shown[:, :2] - centre) ** 2, axis=1)))
    half = max(0.25, 4.0 * float(spread))
    _show_map(ax, grid)
    for line in lines:
        x, y = line.get_data()
        ax.plot(
            x,
            y,
            color=line.get_color(),
            ls=line.get_linestyle(),
            lw=line.get_linewidth(),
            marker=line.get_marker(),
        )
    ax.scatter(shown[:, 0], shown[:, 1], s=6, color=colour, alpha=0.6, lw=0, zorder=3)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    ax.set_title(f"t={step}: spread {100 * spread:.0f} cm", fontsize=8)


def plot_errors(
    position_errors,
    heading_errors_deg,
    path,
    title="",
    labels=None,
    position_threshold: float | None = 0.5,
    heading_threshold: float | None = None,
    threshold_label: str = "",
):
    """Position and heading error against the step, one line per run.

    The position error is on a log axis (errors below 1 mm are drawn at 1 mm), the
    absolute heading error on a linear one from 0 (degrees, to 180 when it passes 90).

    Args:
        position_errors: ``[T]`` or ``[B, T]`` metres.
        heading_errors_deg: the same shape, degrees.
        path: the PNG to write.
        title: the figure's title.
        labels: one legend label per run (e.g. ``seed 0``); each run gets its own
            colour and dash. ``None``: no run legend.
        position_threshold, heading_threshold: dotted lines at these errors (``None``:
            none), labelled ``"{threshold_label} 0.5 m"`` and the like (e.g.
            ``threshold_label="success:"``).

    Example:
        >>> import os
        >>> errors = np.stack([np.geomspace(5.0, 0.05, 40), np.full(40, 3.0)])   # [B, T] m
        >>> headings = np.stack([np.linspace(90.0, 2.0, 40), np.full(40, 120.0)])  # degrees
        >>> plot_errors(errors, headings, "global_errors.png", labels=["seed 0", "seed 1"],
        ...             position_threshold=0.5, heading_threshold=10.0,
        ...             threshold_label="success within")
        >>> os.path.exists("global_errors.png")
        True
    """
    position_errors = np.atleast_2d(np.asarray(position_errors, np.float64))
    heading_errors_deg = np.atleast_2d(np.asarray(heading_errors_deg, np.float64))
    if labels is not None and len(labels) != len(position_errors):
        raise ValueError(
            f"labels must have one entry per run ({len(position_errors)}), got {len(labels)}"
        )
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    styles = _run_styles(len(position_errors)) if labels is not None else None
    for i, (p, h) in enumerate(zip(position_errors, heading_errors_deg, strict=True)):
        style = {} if styles is None else styles[i]
        label = None if labels is None else labels[i]
        axes[0].plot(np.maximum(p, 1e-3), lw=0.9, label=label, **style)
        axes[1].plot(np.abs(h), lw=0.9, **style)
    lead = f"{threshold_label} " if threshold_label else ""
    if position_threshold is not None:
        axes[0].axhline(
            position_threshold, color="k", ls=":", lw=1.0, label=f"{lead}{position_threshold:g} m"
        )
    if heading_threshold is not None:
        axes[1].axhline(
            heading_threshold, color="k", ls=":", lw=1.0, label=f"{lead}{heading_threshold:g} deg"
        )
        axes[1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("position error [m]")
    axes[0].grid(True, which="major", alpha=0.3)
    if labels is not None or position_threshold is not None:
        axes[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    if np.nanmax(np.abs(heading_errors_deg), initial=0.0) > 90:
        axes[1].set_ylim(0, 185)
        axes[1].set_yticks([0, 45, 90, 135, 180])
    else:
        axes[1].set_ylim(bottom=0)
    axes[1].set_ylabel("heading error [deg]")
    axes[1].grid(True, alpha=0.3)
    axes[1].set_xlabel("step")
    axes[0].set_title(title)
    save_figure(fig, path)


def plot_kidnapping(
    grid,
    path,
    truth,
    runs: dict,
    start,
    threshold: float,
    title: str = "",
) -> None:
    """A kidnapped robot: filters started at a wrong pose, with and without recovery.

    Left, the map: the true track, each run's estimate, the true start and the wrong
    pose the filters were told. Right, per run: the position error against the step
    (log axis), a dotted line at ``threshold`` and a vertical one at the step from which
    the run stays recovered (e.g. :func:`jaxloc.metrics.convergence_step`); below, the
    particles injected per step (augmented MCL, :class:`jaxloc.filters.AugmentedMCL`).

    Args:
        grid: the map.
        path: the PNG to write.
        truth: ``[T, 3]`` true poses.
        runs: ``{label: (estimates [T, 3], injected [T] or None, recovered_step)}``,
            ``recovered_step`` ``None`` (or negative) when the run never recovers.
        start: ``[3]`` the wrong starting pose.
        threshold: the position error (m) a recovered run stays within.
        title: the figure's title.

    Example:
        >>> import os
        >>> from jaxloc import sim
        >>> grid = sim.corridor_grid(10.0, 4.0, 0.1)                    # a 10 x 4 m room
        >>> truth = np.stack([np.linspace(1, 9, 60), np.full(60, 2.0), np.zeros(60)], axis=1)
        >>> est = truth.copy(); est[:42, :2] = [7.0, 1.0]               # found at step 42
        >>> inj = np.where(np.arange(60) < 42, 20, 0)                   # particles injected
        >>> plot_kidnapping(grid, "kidnap.png", truth, {"with recovery": (est, inj, 42)},
        ...                 truth[len(truth) // 2], threshold=0.5)
        >>> os.path.exists("kidnap.png")
        True
    """
    truth = np.asarray(truth)
    start = np.asarray(start)
    fig = plt.figure(figsize=(14, 6.5))
    layout = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.3), height_ratios=(2, 1), wspace=0.25)
    ax_map = fig.add_subplot(layout[:, 0])
    ax_error = fig.add_subplot(layout[0, 1])
    ax_injected = fig.add_subplot(layout[1, 1], sharex=ax_error)
    _show_map(ax_map, grid)
    ax_map.plot(truth[:, 0], truth[:, 1], color="tab:green", lw=1.4, label="reference")
    styles = _run_styles(len(runs))
    steps = np.arange(len(truth))
    for (label, (estimate, injected, recovered)), style in zip(runs.items(), styles, strict=True):
        estimate = np.asarray(estimate)
        ax_map.plot(estimate[:, 0], estimate[:, 1], lw=1.0, label=label, **style)
        error = np.hypot(*(estimate[:, :2] - truth[:, :2]).T)
        shown = (
            f"{label}: recovered at step {recovered}"
            if recovered is not None and recovered >= 0
            else f"{label}: not recovered"
        )
        ax_error.plot(steps, np.maximum(error, 1e-3), lw=1.0, label=shown, **style)
        if recovered is not None and recovered >= 0:
            ax_error.axvline(recovered, color=style["color"], lw=0.8, alpha=0.7)
        if injected is not None:
            ax_injected.plot(steps, np.asarray(injected), lw=1.0, label=label, **style)
    ax_map.plot(*truth[0, :2], "o", color="tab:green", ms=7, label="true start")
    ax_map.plot(*start[:2], "X", color="k", ms=9, label="start the filters were told")
    ax_map.set_xlabel("x [m]")
    ax_map.set_ylabel("y [m]")
    ax_map.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, fontsize=8)
    ax_error.axhline(threshold, color="k", ls=":", lw=1.0, label=f"{threshold:g} m")
    ax_error.set_yscale("log")
    ax_error.set_ylabel("position error [m]")
    ax_error.grid(True, alpha=0.3)
    ax_error.legend(loc="lower left", fontsize=8)
    ax_injected.set_ylabel("particles injected")
    ax_injected.set_xlabel("step")
    ax_injected.grid(True, alpha=0.3)
    if ax_injected.lines:
        ax_injected.legend(loc="upper left", fontsize=8)
    fig.suptitle(title)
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


def plot_error_cdfs(path: str, panels, title: str = "", log_x: bool = True) -> None:
    """Empirical error CDFs, one panel per error kind, several methods per panel.

    ``panels`` is a list of ``(xlabel, {label: errors})``. Each curve is
    ``F(e) = #{errors <= e} / #errors`` over the finite errors, the total counting the
    non-finite ones too (a failed estimate stored as ``inf``), so a curve that ends
    below 1 shows the failure rate.

    Example:
        >>> import os
        >>> sar, base = np.array([1.0, 2.0, 3.5, np.inf]), np.array([5.0, 10.0, 20.0, 40.0])
        >>> plot_error_cdfs("cdf.png", [("AoA error (deg)", {"SAR": sar, "baseline": base})])
        >>> os.path.exists("cdf.png")        # the SAR curve ends at 3/4: one failed estimate
        True
    """
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4), squeeze=False)
    for ax, (xlabel, series) in zip(axes[0], panels, strict=True):
        for label, values in series.items():
            values = np.sort(np.asarray(values, np.float64).ravel())
            finite = values[np.isfinite(values)]
            ax.plot(finite, np.arange(1, finite.size + 1) / max(values.size, 1), label=label)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("CDF")
        if log_x:
            ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    save_figure(fig, path)


def plot_line_panels(path: str, panels) -> None:
    """Side-by-side line plots, e.g. error statistics against a swept setting.

    ``panels`` is a list of dicts: ``x`` (values, or ``None`` for ``0, 1, ...``),
    ``series`` (``{label: y}``, or ``{label: (y, matplotlib format)}``), and optionally
    ``xlabel``, ``ylabel``, ``log_y`` (bool) and ``hline`` (``(y, label)``: a dotted
    reference line). ``None`` values in ``y`` are drawn as gaps.

    Example:
        >>> plot_line_panels("sweep.png", [{"x": [1, 2, 4], "series": {"median": [3, 2, 1]},
        ...                                 "xlabel": "paths", "log_y": True}])
    """
    fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels), 4), squeeze=False)
    for ax, panel in zip(axes[0], panels, strict=True):
        for label, line in panel["series"].items():
            y, style = line if isinstance(line, tuple) else (line, "-")
            y = np.asarray([np.nan if v is None else v for v in y], np.float64)
            x = np.arange(y.size) if panel.get("x") is None else np.asarray(panel["x"], float)
            ax.plot(x, y, style, label=label)
        if panel.get("hline") is not None:
            value, label = panel["hline"]
            ax.axhline(value, color="k", ls=":", label=label)
        ax.set_xlabel(panel.get("xlabel", ""))
        ax.set_ylabel(panel.get("ylabel", ""))
        if panel.get("log_y"):
            ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    save_figure(fig, path)


def plot_scene_trajectories(
    path: str, scene, truth, odometry=None, estimates=None, references=None, title: str = ""
) -> None:
    """Trajectories over a panorama scene (:class:`jaxloc.sim.PanoramaScene`) seen from
    above: obstacles (grey), region boxes (outlines), reference places (dots), the true
    track, odometry and estimates (``{label: poses [T, 3]}``, dashed).

    Example:
        >>> import os
        >>> from jaxloc import sim
        >>> scene = sim.building_world(jax.random.key(0))
        >>> truth = np.stack([np.linspace(2, 12, 20), np.full(20, 2.0), np.zeros(20)], axis=1)
        >>> odometry = truth + np.linspace(0, 1, 20)[:, None] * np.array([0.0, 0.5, 0.0])
        >>> plot_scene_trajectories("run.png", scene, truth, odometry, {"MCL": truth + 0.1})
        >>> os.path.exists("run.png")
        True
    """
    from matplotlib.patches import Rectangle

    fig, ax = plt.subplots(figsize=(10, 5.5))
    for x0, y0, x1, y1 in np.asarray(scene.obstacles):
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.6"))
    for x0, y0, x1, y1 in np.asarray(scene.region_boxes):
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="0.3", lw=0.6))
    if references is not None:
        references = np.asarray(references)
        ax.scatter(references[:, 0], references[:, 1], s=3, color="0.35", label="references")
    truth = np.asarray(truth)
    ax.plot(truth[:, 0], truth[:, 1], color="tab:green", lw=1.5, label="truth")
    if odometry is not None:
        odometry = np.asarray(odometry)
        ax.plot(odometry[:, 0], odometry[:, 1], color="tab:orange", lw=1.0, label="odometry")
    colours = ("tab:blue", "tab:red", "tab:purple", "tab:brown")
    for (label, estimate), colour in zip((estimates or {}).items(), colours, strict=False):
        estimate = np.asarray(estimate)
        ax.plot(estimate[:, 0], estimate[:, 1], color=colour, lw=0.9, ls="--", label=label)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(fontsize=7, loc="upper right")
    save_figure(fig, path)


def success_bars(
    ax, labels, series: dict, reference: dict | None = None, ylabel: str = "", title: str = ""
) -> None:
    """Grouped bars of success rates with their confidence intervals, on ``ax``.

    One group per entry of ``labels``; ``series`` is ``{name: (rates, intervals,
    colour)}`` with ``rates`` ``[G]`` in ``[0, 1]`` and ``intervals`` ``[G, 2]`` (e.g.
    :func:`jaxloc.metrics.wilson_interval`), one bar per series in each group, labelled
    with its percentage. ``reference`` ``{group index: [value per series]}`` draws
    dashed reference levels (e.g. a paper's numbers) over the bars.

    Example:
        >>> from jaxloc.metrics import wilson_interval
        >>> cis = [wilson_interval(40, 50), wilson_interval(20, 50)]   # [G, 2]
        >>> fig, ax = plt.subplots()
        >>> success_bars(ax, ["indoor", "outdoor"], {"raw": ([0.8, 0.4], cis, "tab:gray")},
        ...              reference={0: [0.78]})
        >>> [round(float(patch.get_height()), 2) for patch in ax.patches]   # a bar per group
        [0.8, 0.4]
    """
    width = 0.76 / len(series)
    centre = (len(series) - 1) / 2
    for offset, (name, (rates, intervals, colour)) in enumerate(series.items()):
        rates = np.asarray(rates, np.float64)
        intervals = np.asarray(intervals, np.float64).reshape(-1, 2)
        errors = np.stack([rates - intervals[:, 0], intervals[:, 1] - rates])
        positions = np.arange(len(labels)) + (offset - centre) * width
        ax.bar(positions, rates, width, yerr=errors, capsize=3, color=colour, label=name)
        for x, rate in zip(positions, rates, strict=True):
            ax.text(x, min(rate + 0.07, 1.04), f"{rate:.0%}", ha="center", fontsize=7)
    for index, values in (reference or {}).items():
        for offset, value in enumerate(values):
            x = index + (offset - centre) * width
            ax.plot([x - width / 2, x + width / 2], [value, value], "k--", lw=1)
    ax.set_xticks(np.arange(len(labels)))
    ax.set_xticklabels(labels, fontsize=8)
    ax.set_ylim(0, 1.1)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.legend(loc="upper right", fontsize=8)


def show_masked_image(ax, image, mask, title: str = "") -> None:
    """An RGB image ``[H, W, 3]`` (``uint8`` or floats in ``[0, 1]``) on ``ax`` with the
    pixels outside ``mask`` ``[H, W]`` greyed out (e.g. an omni image and the mask of
    :func:`jaxloc.vision.image_mask`)."""
    image = np.asarray(image)
    image = image.astype(np.float64) / 255.0 if image.dtype == np.uint8 else image.astype(float)
    mask = np.asarray(mask, bool)
    image[~mask] = 0.4 * image[~mask] + 0.3
    ax.imshow(image)
    ax.set_title(title, fontsize=9)
    ax.axis("off")


def band_histograms(ax, histograms: dict, xlabel: str = "bin", title: str = "") -> None:
    """R, G, B histograms ``[3, bins]`` on ``ax``: ``histograms`` is ``{label: (bands,
    alpha)}`` (several images, told apart by their opacity); the x axis is cut to the
    bins that any of them uses (with a margin of 5)."""
    used = None
    for label, (bands, alpha) in histograms.items():
        bands = np.asarray(bands)
        levels = np.arange(bands.shape[-1])
        for band, colour in enumerate(("red", "green", "blue")):
            shown = label if band == 0 else None
            ax.plot(levels, bands[band], color=colour, alpha=alpha, lw=0.8, label=shown)
        used = bands.sum(0) if used is None else used + bands.sum(0)
    nonzero = np.flatnonzero(used)
    ax.set_xlim(max(nonzero.min() - 5, 0), min(nonzero.max() + 5, used.size - 1))
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of masked pixels")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)


def error_traces(ax, x, traces: dict, xlabel: str = "", ylabel: str = "", title: str = "") -> None:
    """Signed errors of several estimators along a run, on ``ax``: ``traces`` is
    ``{label: [errors [T], ...]}`` (one array per run, drawn in the label's colour, the
    colours ``C0, C1, ...`` in the dict's order) against ``x`` ``[T]``; a line at 0.

    Example:
        >>> travelled = np.linspace(0.0, 10.0, 50)                      # [T] metres
        >>> drift, fixed = 0.02 * travelled, 0.01 * np.sin(travelled)   # two runs' errors
        >>> fig, ax = plt.subplots()
        >>> error_traces(ax, travelled, {"laser": [drift, -drift], "laser + texture": [fixed]})
        >>> [line.get_color() for line in ax.lines]          # one colour per label; the 0 line
        ['C0', 'C0', 'C1', 'k']
    """
    for colour, (label, runs) in enumerate(traces.items()):
        for index, errors in enumerate(runs):
            shown = label if index == 0 else None
            ax.plot(x, errors, color=f"C{colour}", alpha=0.8, label=shown)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    ax.legend()


def accepted_error_sweep(
    ax, values, summaries, xlabel: str = "", title: str = "", unit: str = "_m", fraction=False
) -> None:
    """An estimator that may refuse, against a swept setting, on ``ax``: the RMS error of
    the accepted estimates and of all of them (``summaries``: one
    :func:`jaxloc.metrics.accepted_error_summary` dict per value, ``unit`` as there; no
    accepted estimate leaves a gap); with ``fraction``, the accepted fraction on a
    second axis.

    Example:
        >>> from jaxloc.metrics import accepted_error_summary
        >>> contrasts = [0.1, 0.3, 1.0]
        >>> rows = [accepted_error_summary([0.3, -0.2, 0.5], [False, False, False], "_m"),
        ...         accepted_error_summary([0.1, -0.2, 0.4], [True, False, False], "_m"),
        ...         accepted_error_summary([0.02, -0.03, 0.04], [True, True, True], "_m")]
        >>> fig, ax = plt.subplots()
        >>> accepted_error_sweep(ax, contrasts, rows, "texture contrast", fraction=True)
        >>> [line.get_label() for line in ax.lines], len(fig.axes)   # + the fraction's axis
        (['accepted', 'all (raw)'], 2)
        >>> bool(np.isnan(ax.lines[0].get_ydata()[0]))   # nothing accepted at 0.1: a gap
        True
    """
    accepted = [np.nan if s[f"rms_accepted{unit}"] is None else s[f"rms_accepted{unit}"]
                for s in summaries]  # fmt: skip
    ax.plot(values, accepted, "o-", label="accepted")
    ax.plot(values, [s[f"rms_raw{unit}"] for s in summaries], "s--", label="all (raw)")
    ax.set(xlabel=xlabel, ylabel="RMS error" + (f" ({unit[1:]})" if unit else ""), title=title)
    if fraction:
        twin = ax.twinx()
        twin.plot(values, [s["accepted_fraction"] for s in summaries], "^:", color="C3")
        twin.set_ylabel("accepted fraction", color="C3")
        twin.set_ylim(0, 1.05)
    ax.legend(loc="center right" if fraction else "best")


def sweep_panel(rows: dict, lines: dict, xlabel: str = "", ylabel: str = "", log_y=False) -> dict:
    """A :func:`plot_line_panels` panel of summary statistics against a swept setting.

    ``rows`` maps each setting (a number as a string, e.g. ``"0.05"``) to its summary, a
    nested dict; ``lines`` maps a label to ``(keys, format)``: the keys lead into each
    summary to the plotted number (``None`` for a gap).

    Example:
        >>> sweep_panel({"1": {"sar": {"median": 3.0}}, "2": {"sar": {"median": 1.5}}},
        ...             {"SAR median": (("sar", "median"), "o-")}, xlabel="paths")["x"]
        [1.0, 2.0]
    """

    def value(summary, keys):
        for key in keys:
            summary = summary[key]
        return summary

    series = {
        label: ([value(rows[k], keys) for k in rows], style)
        for label, (keys, style) in lines.items()
    }
    x = [float(k) for k in rows]
    return {"x": x, "series": series, "xlabel": xlabel, "ylabel": ylabel, "log_y": log_y}


def plot_region_recognition(
    path: str,
    groups: dict,
    images,
    mask,
    histograms: dict,
    candidates: dict,
    margin: float,
    reference: dict | None = None,
    colours=("tab:gray", "tab:blue"),
    success_title: str = "success",
    candidate_title: str = "candidate sets",
    title: str = "",
) -> None:
    """A topological (region-level) localizer's results, in one 2 x 3 figure saved to ``path``.

    * top left: success rates with their intervals (:func:`success_bars`): ``groups``
      ``{group label: {series: row}}``, the rows :func:`jaxloc.metrics.region_success_summary`
      dicts (``success``, ``success_ci95``), one colour of ``colours`` per series;
      ``reference`` as there (e.g. a paper's numbers);
    * top middle and right: ``images``, a reference and a query image, two
      ``(image [H, W, 3], title)``, the pixels outside ``mask`` ``[H, W]`` greyed
      (:func:`show_masked_image`);
    * bottom left and middle: their features, ``histograms`` ``{kind: (reference [3,
      bins], query [3, bins], xlabel)}`` for two kinds (:func:`band_histograms`, the
      reference faint);
    * bottom right: the fraction of queries whose candidate set (within ``margin`` of
      the best) holds ``k`` regions, its mean size and how often it holds the true
      region, from ``candidates``, a :func:`jaxloc.metrics.region_success_summary`.

    Example:
        >>> import os
        >>> from jaxloc.metrics import region_success_summary
        >>> row = region_success_summary([0, 1, 1], [[1, 0], [0, 1], [1, 1]], [0, 1, 0], 2)
        >>> rng = np.random.default_rng(0)
        >>> reference, query = rng.uniform(size=(2, 8, 32, 3))          # two images [H, W, 3]
        >>> mask = np.ones((8, 32), bool); mask[:2] = False
        >>> raw_ref, raw_query = rng.uniform(size=(2, 3, 16))           # [3, bins] features
        >>> plot_region_recognition("out.png", {"indoor": {"raw": row, "normalized": row}},
        ...     [(reference, "reference"), (query, "query")], mask,
        ...     {"raw": (raw_ref, raw_query, "bin"), "normalized": (raw_ref, raw_query, "bin")},
        ...     row, margin=0.1)
        >>> os.path.exists("out.png")
        True
    """
    fig, axes = plt.subplots(2, 3, figsize=(16, 9.5))
    names = list(next(iter(groups.values())))
    series = {
        name: (
            [rows[name]["success"] for rows in groups.values()],
            [rows[name]["success_ci95"] for rows in groups.values()],
            colour,
        )
        for name, colour in zip(names, colours, strict=False)
    }
    ylabel = "queries in the right region (95 % Wilson CI)"
    success_bars(axes[0, 0], list(groups), series, reference, ylabel, success_title)
    for axis, (image, caption) in zip(axes[0, 1:], images, strict=True):
        show_masked_image(axis, image, mask, caption)
    for axis, (kind, (reference_bands, query_bands, xlabel)) in zip(
        axes[1, :2], histograms.items(), strict=True
    ):
        pair = {"reference": (reference_bands, 0.35), "query": (query_bands, 1.0)}
        caption = f"{kind} R, G, B histograms of the pair (faint: reference)"
        band_histograms(axis, pair, xlabel, caption)
    counts = np.asarray(candidates["candidate_set_size_counts"], np.float64)
    axis = axes[1, 2]
    axis.bar(np.arange(counts.size), counts / counts.sum(), color="tab:blue")
    axis.set_xlabel(f"regions within {margin:.0%} of the best (of {counts.size - 1})")
    axis.set_ylabel("fraction of queries")
    axis.set_title(
        f"{candidate_title}: mean size {candidates['candidate_set_mean_size']:.2f}, "
        f"hold the true region {candidates['candidate_set_hit_rate']:.0%}",
        fontsize=9,
    )
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)


def plot_along_corridor_errors(
    path: str, travelled, along: dict, distances, distance_rows, contrasts, contrast_rows
) -> None:
    """A laser + camera corridor study in one figure of three panels (Olszewski et al.):

    1. each filter's along-corridor error against the distance travelled
       (:func:`error_traces`; ``along`` is ``{label: [errors [T], ...]}``, ``travelled``
       ``[T]`` metres);
    2. the texture matcher against the distance to the wall, and
    3. against the texture contrast, with the accepted fraction (:func:`accepted_error_sweep`;
       ``distance_rows`` and ``contrast_rows``: one
       :func:`jaxloc.metrics.accepted_error_summary` dict, unit ``"_m"``, per value of
       ``distances`` and ``contrasts``).

    Example:
        >>> import os
        >>> from jaxloc.metrics import accepted_error_summary
        >>> travelled = np.linspace(0.0, 10.0, 50)
        >>> row = accepted_error_summary([0.02, -0.03, 0.2], [True, True, False], "_m")
        >>> none = accepted_error_summary([0.3, -0.4], [False, False], "_m")   # none accepted
        >>> plot_along_corridor_errors("corridor.png", travelled, {"laser": [0.02 * travelled]},
        ...                            [0.5, 1.0], [row, row], [0.0, 1.0], [none, row])
        >>> os.path.exists("corridor.png")
        True
    """
    figure, axes = plt.subplots(1, 3, figsize=(15, 4))
    error_traces(
        axes[0], travelled, along, "distance travelled (m)", "along-corridor error (m)",
        "Corridor run: estimate - truth",
    )  # fmt: skip
    accepted_error_sweep(
        axes[1], distances, distance_rows, "distance to the wall (m)", "Texture matcher vs distance"
    )
    accepted_error_sweep(
        axes[2], contrasts, contrast_rows, "texture contrast",
        "Texture matcher vs contrast (0 = plain walls)", fraction=True,
    )  # fmt: skip
    figure.tight_layout()
    save_figure(figure, path)


__all__ += ["plot_along_corridor_errors"]


def plot_global_errors(estimates, reference, path: str, title: str = "") -> None:
    """:func:`plot_errors` of ``B`` global-localization runs (``seed 0`` ... ``seed B-1``):
    the position and heading errors of ``estimates [B, T, 3]`` against one ``reference
    [T, 3]`` (:func:`jaxloc.metrics.per_run_errors`), with dotted lines at the success
    tolerances of :func:`jaxloc.metrics.convergence_step` (0.5 m, 10 deg).

    Example:
        >>> import os
        >>> reference = np.zeros((20, 3))
        >>> estimates = np.stack([reference + 0.1, reference + 2.0])    # [B, T, 3]
        >>> plot_global_errors(estimates, reference, "seeds.png", "two seeds")
        >>> os.path.exists("seeds.png")
        True
    """
    from jaxloc import metrics

    errors, headings = metrics.per_run_errors(estimates, reference)
    plot_errors(
        errors,
        headings,
        path,
        title,
        labels=[f"seed {i}" for i in range(len(errors))],
        position_threshold=metrics.DIVERGED_THRESHOLD_M,
        heading_threshold=metrics.CONVERGED_HEADING_DEG,
        threshold_label="success within",
    )


__all__ += ["plot_global_errors"]


# Short bar labels for the conditions of jaxloc.sim.revisit_ablation (its order).
REVISIT_CONDITION_LABELS = {
    "no_change": "no change",
    "sun_moved": "sun moved",
    "sun_gain_shadows": "+ gain,\nshadows",
    "sun_and_lighting": "+ colour\ncast",
    "full": "+ people\n(full)",
}


def region_success_groups(rows, conditions: dict, features, distance: str = "l1") -> dict:
    """The ``groups`` of :func:`plot_region_recognition` from a region-recognition table.

    ``rows`` are dicts with ``condition``, ``feature`` and ``distance`` fields (e.g. the
    rows of :func:`jaxloc.sensors.region_recognition_table`, each with its condition
    added); ``conditions`` is ``{condition: group label}`` (e.g.
    :data:`REVISIT_CONDITION_LABELS`). Returns ``{group label: {feature: row}}``, a
    group for each condition that ``rows`` holds, in the order of ``conditions``, with
    the first row of each of ``features`` at ``distance``.

    Example:
        >>> rows = [{"condition": c, "feature": f, "distance": "l1", "success": s}
        ...         for c, f, s in [("full", "raw", 0.3), ("full", "hue", 0.6)]]
        >>> region_success_groups(rows, {"no_change": "none", "full": "all"}, ["raw", "hue"])
        {'all': {'raw': {...'success': 0.3}, 'hue': {...'success': 0.6}}}
    """
    from jaxloc.metrics import find_row

    present = {row["condition"] for row in rows}
    return {
        label: {
            feature: find_row(rows, condition=condition, feature=feature, distance=distance)
            for feature in features
        }
        for condition, label in conditions.items()
        if condition in present
    }


__all__ += ["REVISIT_CONDITION_LABELS", "region_success_groups"]


def plot_level_error_curves(
    path: str,
    times,
    truth,
    estimates: dict,
    xlabels,
    styles=None,
    hline=None,
    ylabel: str = "mean position error over runs [m]",
    log_y: bool = True,
) -> None:
    """Mean position error over runs against time, one panel per level of a study (e.g.
    occlusion levels) and one curve per estimator (:func:`plot_line_panels`).

    ``truth`` is ``[B, T, 3]`` (``B`` runs of ``T`` steps at ``times`` ``[T]``);
    ``estimates`` is ``{label: poses}`` with poses ``[L, B, T, 3]`` (one set per level)
    or ``[B, T, 3]`` (the same at every level, e.g. odometry alone). The errors are
    :func:`jaxloc.metrics.host_pose_errors`. ``xlabels`` names the ``L`` panels,
    ``styles`` gives one matplotlib format per estimator (default ``C0-``, ``C1-``, ...)
    and ``hline`` an optional ``(y, label)`` reference line.

    Raises:
        ValueError: no panel, poses of neither shape, or fewer styles than estimators.

    Example:
        >>> truth = np.zeros((2, 5, 3))
        >>> levels = 0.1 * np.arange(1, 3)[:, None, None, None] * np.ones((2, 2, 5, 3))
        >>> plot_level_error_curves("errors.png", np.arange(5), truth,
        ...                         {"filter": levels, "odometry": truth + 0.5},
        ...                         ["level 1", "level 2"], hline=(0.3, "paper"))
    """
    from jaxloc.metrics import host_pose_errors

    if len(xlabels) == 0:
        raise ValueError("xlabels must name at least one level, got none")
    truth, curves = np.asarray(truth), {}
    for label, poses in estimates.items():
        poses = np.asarray(poses)
        if poses.shape not in (truth.shape, (len(xlabels), *truth.shape)):
            raise ValueError(
                f"estimates[{label!r}] must be [L, B, T, 3] with L = {len(xlabels)} (the "
                f"xlabels) or [B, T, 3] as truth {truth.shape}, got shape {poses.shape}"
            )
        errors = host_pose_errors(poses, truth)[0]
        curves[label] = errors.mean(-2) if errors.ndim == 3 else errors.mean(0)[None]
    styles = list(styles or [f"C{i}-" for i in range(len(curves))])
    if len(styles) < len(curves):
        raise ValueError(f"styles must give a format per estimator ({len(curves)}), got {styles}")
    panels = [
        {
            "x": times,
            "series": {
                label: (curve[min(level, len(curve) - 1)], style)
                for (label, curve), style in zip(curves.items(), styles, strict=False)
            },
            "xlabel": xlabel,
            "ylabel": ylabel,
            "log_y": log_y,
            "hline": hline,
        }
        for level, xlabel in enumerate(xlabels)
    ]
    plot_line_panels(path, panels)


__all__ += ["plot_level_error_curves"]


# Ubicarse twist trials (jaxloc.sim.run_twist_trials): error CDFs, sweeps, calibration loss.
_TWIST_SWEEP_LINES = {
    "SAR median position (m)": (("sar", "median_position_error_m"), "o-"),
    "SAR p90 position (m)": (("sar", "p90_position_error_m"), "s--"),
    "SAR median AoA (deg)": (("sar", "median_aoa_error_deg"), "^-"),
    "baseline median AoA (deg)": (("baseline", "median_aoa_error_deg"), "v:"),
}
_TWIST_DRIFT_LINES = {
    f"{label}: median {what} (deg)": ((method, f"median_{what}_error_deg"), style)
    for method, style, label in (("sar", "o-", "compensated"), ("sar_uncompensated", "s--", "raw"))
    for what in ("heading", "aoa")
}


def plot_twist_trial_cdfs(path: str, trials: dict, title: str = "") -> None:
    """AoA and position error CDFs (:func:`plot_error_cdfs`) of the SAR estimator, with
    and without drift compensation, against the 2-antenna baseline.

    ``trials`` is :func:`jaxloc.sim.run_twist_trials`' result: per method (``sar``,
    ``sar_uncompensated``, ``baseline``) the per-trial ``aoa_error`` (radians, drawn in
    degrees) and ``position_error`` (metres; ``top_position_error`` for SAR's top-peak
    fix).
    """
    sar, raw, base = trials["sar"], trials["sar_uncompensated"], trials["baseline"]
    aoa = {
        "SAR (twist), top peak": np.degrees(sar["aoa_error"]),
        "SAR, no drift compensation": np.degrees(raw["aoa_error"]),
        "2-antenna phase difference": np.degrees(base["aoa_error"]),
    }
    position = {
        "SAR, peak candidates": sar["position_error"],
        "SAR, top peaks only": sar["top_position_error"],
        "2-antenna baseline (mirror candidates)": base["position_error"],
    }
    panels = [("AoA error (deg)", aoa), ("position error (m)", position)]
    plot_error_cdfs(path, panels, title=title)


def plot_twist_sweeps(path: str, sweeps: dict, calibration: dict) -> None:
    """Four :func:`plot_line_panels` panels: the SAR and baseline errors against the
    rotation extent and the number of paths (log scale), the heading and AoA errors
    against the gyroscope drift, and the calibration loss per step.

    ``sweeps`` maps ``rotation_extent_deg``, ``num_paths`` and ``gyro_drift_rad_per_s``
    each to ``{setting: summarise_twist_trials(...)}`` (:func:`sweep_panel`'s rows);
    ``calibration`` is :func:`jaxloc.calibration.twisted_pair.calibrate_twisted_pair`'s
    result (``loss_history``, ``loss_at_true``).
    """
    panels = [
        sweep_panel(sweeps[name], _TWIST_SWEEP_LINES, label, log_y=True)
        for name, label in (
            ("rotation_extent_deg", "rotation extent (deg)"),
            ("num_paths", "paths (direct + reflections)"),
        )
    ]
    panels.append(
        sweep_panel(sweeps["gyro_drift_rad_per_s"], _TWIST_DRIFT_LINES, "gyro drift (rad/s)")
    )
    panels.append(
        {
            "x": None,
            "series": {"loss": calibration["loss_history"]},
            "hline": (calibration["loss_at_true"], "loss at true values"),
            "xlabel": "Adam step (subsampled)",
            "ylabel": "calibration loss",
        }
    )
    plot_line_panels(path, panels)


__all__ += ["plot_twist_sweeps", "plot_twist_trial_cdfs"]


def region_pair_panels(camera, views, features: dict, captions, region: int, xlabels=None):
    """The ``images`` and ``histograms`` of :func:`plot_region_recognition` for a reference
    and a query of ``region``.

    ``views`` are their two panoramas ``[Hp, Wp, 3]``, shown as the omni images of
    ``camera`` (:func:`jaxloc.vision.panorama_to_omni_uint8`) under their two
    ``captions`` (each followed by the region); ``features`` is ``{kind: (reference [3,
    bins], query [3, bins])}``, ``xlabels`` an optional ``{kind: x axis label}``
    (``"bin"`` otherwise).

    Example:
        >>> from jaxloc.vision import OmniCamera
        >>> camera = OmniCamera.create(7.5, 7.5, 2.0, 7.0, 16, 16, 4, 32)
        >>> views = np.random.default_rng(0).uniform(size=(2, 4, 32, 3))   # two panoramas
        >>> bands = np.ones((3, 8)) / 8                                    # [3, bins]
        >>> images, histograms = region_pair_panels(
        ...     camera, views, {"raw": (bands, bands)}, ("reference 3", "query 0"), 1)
        >>> images[1][0].shape, images[1][1], histograms["raw"][2]
        ((16, 16, 3), 'query 0 (region 1; grey = masked)', 'bin')
    """
    from jaxloc.vision import panorama_to_omni_uint8

    images = [
        (panorama_to_omni_uint8(view, camera), f"{caption} (region {region}; grey = masked)")
        for view, caption in zip(views, captions, strict=True)
    ]
    labels = xlabels or {}
    histograms = {kind: (*pair, labels.get(kind, "bin")) for kind, pair in features.items()}
    return images, histograms


__all__ += ["region_pair_panels"]


def plot_odometry_paths(path: str, truth, paths: dict, grid=None, title: str = "") -> None:
    """Odometry paths (e.g. composed laser-odometry increments and wheel odometry) against
    the reference poses, on the map when ``grid`` is given.

    Args:
        path: the PNG to write.
        truth: ``[T, 3]`` reference poses (drawn black, its start as a dot).
        paths: ``{label: [T, 3] poses}``, each in its own colour.
        grid: an optional :class:`~jaxloc.maps.OccupancyGrid` drawn underneath.
        title: the figure's title.

    Example:
        >>> import os
        >>> truth = np.stack([np.linspace(0, 5, 20), np.zeros(20), np.zeros(20)], axis=1)
        >>> plot_odometry_paths("paths.png", truth, {"laser": truth + 0.05, "wheel": truth * 1.1})
        >>> os.path.exists("paths.png")
        True
    """
    truth = np.asarray(truth)
    fig, ax = plt.subplots(figsize=(9, 8))
    if grid is not None:
        _show_map(ax, grid)
    ax.plot(truth[:, 0], truth[:, 1], color="black", lw=1.2, label="corrected poses")
    ax.plot(truth[:1, 0], truth[:1, 1], "o", color="black", ms=5)
    colours = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")
    for index, (label, poses) in enumerate(paths.items()):
        poses = np.asarray(poses)
        colour = colours[index % len(colours)]
        ax.plot(poses[:, 0], poses[:, 1], color=colour, lw=0.9, label=label)
    if grid is None:
        ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=9)
    ax.legend(loc="best", fontsize=8)
    save_figure(fig, path)


__all__ += ["plot_odometry_paths"]


def plot_network_fixes(path: str, panels: dict, unit: str = "cm") -> None:
    """Network localization side by side: per panel (``title -> (truth [N, 2], aligned
    estimates [N, 2], localized [N])``), the true positions (circles) joined to the
    estimates of the localized nodes (crosses), and the nodes not localized (grey
    dots)."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 5), squeeze=False)
    for ax, (title, (truth, estimate, localized)) in zip(axes[0], panels.items(), strict=True):
        truth, estimate = np.asarray(truth, np.float64), np.asarray(estimate, np.float64)
        done = np.asarray(localized, bool)
        ax.scatter(*truth[done].T, facecolors="none", edgecolors="k", s=30, label="truth")
        ax.scatter(*estimate[done].T, marker="x", c="tab:blue", s=25, label="estimate")
        for t, p in zip(truth[done], estimate[done], strict=True):
            ax.plot([t[0], p[0]], [t[1], p[1]], c="tab:red", lw=0.8)
        ax.scatter(*truth[~done].T, c="0.6", s=12, label="not localized")
        ax.set_aspect("equal")
        ax.set_xlabel(f"x [{unit}]")
        ax.set_ylabel(f"y [{unit}]")
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, fontsize=8)
    save_figure(fig, path)


__all__ += ["plot_network_fixes"]


def plot_range_run(path: str, truth, estimates: dict, anchors, title: str = "") -> None:
    """A ranging run: the estimated paths over the true one and the anchors (left), and
    each method's CDF of the position error over the epochs with a truth (right; epochs
    without an estimate, NaN, count in the total, so such a curve ends below 1).

    Args:
        path: the PNG to write.
        truth: ``[T, 2]`` true positions (NaN where none).
        estimates: ``{label: [T, D >= 2]}``.
        anchors: ``[L, D >= 2]`` drawn as triangles.
        title: the figure's title.

    Example:
        >>> import os
        >>> truth = np.stack([np.linspace(0, 2, 30), np.sin(np.linspace(0, 3, 30))], 1)
        >>> anchors = np.array([[0.0, -1.0], [2.0, -1.0], [2.0, 2.0], [0.0, 2.0]])
        >>> plot_range_run("range_run.png", truth, {"fix": truth + 0.05}, anchors)
        >>> os.path.exists("range_run.png")
        True
    """
    truth, anchors = np.asarray(truth, np.float64), np.asarray(anchors, np.float64)
    fig, (ax, cdf) = plt.subplots(1, 2, figsize=(12, 5))
    ax.plot(anchors[:, 0], anchors[:, 1], "k^", ms=8, label="anchors")
    ax.plot(truth[:, 0], truth[:, 1], "k.-", lw=1.0, ms=2, label="truth")
    has_truth = np.all(np.isfinite(truth), axis=1)
    for label, poses in estimates.items():
        poses = np.asarray(poses, np.float64)
        (line,) = ax.plot(poses[:, 0], poses[:, 1], lw=0.8, label=label)
        errors = np.linalg.norm(poses[has_truth, :2] - truth[has_truth], axis=1)
        finite = np.sort(errors[np.isfinite(errors)])  # no estimate: the curve ends below 1
        share = np.arange(1, finite.size + 1) / max(errors.size, 1)
        median = f"{np.median(finite):.3f} m" if finite.size else "-"
        cdf.plot(finite, share, color=line.get_color(), label=f"{label} (median {median})")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8)
    cdf.set_xscale("log")
    cdf.set_xlabel("position error (m)")
    cdf.set_ylabel("CDF over epochs")
    cdf.grid(True, which="both", alpha=0.3)
    cdf.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    save_figure(fig, path)


__all__ += ["plot_range_run"]
