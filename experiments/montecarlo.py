"""``experiment=montecarlo``: a batched Monte Carlo study of global localization.

``runs`` (B) independent global-localization runs in the simulated rooms-and-corridor
world of the default experiment, all in one jitted ``vmap`` whose batch axis is
sharded over the local devices (:mod:`jaxloc.sharding`). Each run has its own

* start pose and trajectory: ``experiment.steps`` poses of the world's waypoint tour
  (driven as a loop, forwards or backwards), from a random point of the loop;
* odometry noise and simulated laser scans (``experiment.true_*`` models);
* initial particles, uniform over the free space, and filter randomness.

The filter is the one of the default experiment's global localization: the core
particle filter with augmented-MCL recovery and the heaviest-mode estimate. A run
succeeds when its estimate is within ``experiment.success.position_m`` and
``experiment.success.heading_deg`` of the truth by the last step and stays there
from some step on (:func:`jaxloc.metrics.convergence_step`); that step is its
"steps to converge".

Reproducibility: run ``r`` draws everything from ``jax.random.fold_in(key, r)``
(its filter step ``t`` from ``fold_in(run_key, t)``), so a run's numbers depend on
neither the batch size nor the device count; a batch that does not divide over the
devices is padded with extra runs whose results are dropped. Checked in
``tests/test_montecarlo.py``: on 1 and on 4 (forced CPU) devices the simulations, the
final particle sets and the outcomes are bitwise equal; the reported estimates agree
to a few ulp (a reduction's summation order follows the per-device batch shape).

``metrics.json``: ``runs``, ``success_rate``, ``success_rate_ci95`` (Wilson score
interval), ``median_steps_to_converge`` (over successful runs, ``null`` if none),
``wall_time_s`` (the filter after compilation), ``compile_time_s``,
``simulation_time_s``, sizes, the device count, a SHA-256 fingerprint of the final
particle sets, and final-error percentiles. Per-run arrays in ``runs.npz`` (truth and
estimates ``[B, T, 3]``, ``steps_to_converge [B]`` (-1: failed), ``success [B]``, final
errors ``[B]``, start index and direction on the loop). Plots: ``convergence_hist.png``
and ``final_error_cdf.png``; run 0's trajectories as TUM files.
"""

from __future__ import annotations

import hashlib
import math
import statistics
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import DictConfig, OmegaConf

from experiments.run import (
    ConfigError,
    Outputs,
    build_filter,
    build_models,
    positive_int,
    prepare_sensor,
)
from jaxloc import io, maps, metrics, sharding, sim  # noqa: E402
from jaxloc.motion import OdometryMotionModel  # noqa: E402
from jaxloc.sensors import BeamModel, select_beams  # noqa: E402

__all__ = [
    "MonteCarloResult",
    "montecarlo_experiment",
    "run_batch",
    "wilson_interval",
]


# ------------------------------------------------------------------ statistics


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval ``(low, high)`` for a binomial proportion ``successes / trials``.

    ``p +- z sqrt(p (1 - p) / n + z^2 / (4 n^2))``, centred at ``(p + z^2 / 2n) / (1 + z^2 / n)``
    and divided by ``1 + z^2 / n``, with ``z`` the ``(1 + confidence) / 2`` normal quantile
    (no continuity correction; ``scipy.stats.binomtest(k, n).proportion_ci("wilson")``).
    Always inside ``[0, 1]`` and containing ``successes / trials``.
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
    # The exact ends at p = 0 and p = 1 (the formula gives them up to rounding).
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high


# ------------------------------------------------------------------ the batch


class MonteCarloResult(NamedTuple):
    """Per-run results of :func:`run_batch` (NumPy, ``B`` runs, ``T`` steps)."""

    truth: np.ndarray  # [B, T, 3]
    estimates: np.ndarray  # [B, T, 3] heaviest-mode estimates
    injected: np.ndarray  # [B, T] particles injected by augmented MCL
    degenerate: np.ndarray  # [B, T] steps no particle explained
    final_particles: np.ndarray  # [B, N, 3] the particle sets after the last step
    start_index: np.ndarray  # [B] where on the loop each run starts
    direction: np.ndarray  # [B] 0 forwards, 1 backwards around the loop
    compile_time_s: float
    simulation_time_s: float
    wall_time_s: float
    num_devices: int
    sharded_devices: int  # devices holding the sharded batch


def loop_trajectories(waypoints, laps: int, speed: float, dt: float):
    """The waypoint tour driven ``laps`` times, forwards and backwards.

    Args:
        waypoints: ``[K, 2]`` closed tour (first point = last point).

    Returns:
        ``(trajectories [2, S, 3], steps_per_lap)``: row 0 forwards, row 1 backwards.
    """
    waypoints = jnp.asarray(waypoints, jnp.float32)
    lap_length = float(jnp.sum(jnp.linalg.norm(jnp.diff(waypoints, axis=0), axis=1)))
    steps_per_lap = max(1, int(lap_length / (speed * dt)))
    rows = []
    for tour in (waypoints, waypoints[::-1]):
        looped = jnp.concatenate([tour] + [tour[1:]] * (laps - 1), axis=0)
        rows.append(sim.waypoint_trajectory(looped, laps * steps_per_lap + 1, speed, dt))
    return jnp.stack(rows), steps_per_lap


def build_world(cfg: DictConfig):
    """The simulated world (key ``fold_in(key(seed), 0)``) and its tour looped enough
    times for ``experiment.steps`` from any start: ``(grid, trajectories [2, S, 3],
    steps_per_lap)`` (see :func:`loop_trajectories`)."""
    exp = cfg.experiment
    num_steps = positive_int(exp.get("steps"), "experiment.steps")
    speed, dt = float(exp.speed), float(exp.dt)
    if not (speed > 0 and dt > 0):
        raise ConfigError(f"experiment.speed and experiment.dt must be positive, got {speed}, {dt}")
    key_world = jax.random.fold_in(jax.random.key(cfg.seed), 0)
    world = jax.jit(lambda k: sim.indoor_world(k, **OmegaConf.to_container(exp.world)))(key_world)
    lap_length = float(jnp.sum(jnp.linalg.norm(jnp.diff(world.waypoints, axis=0), axis=1)))
    laps = 1 + -(-num_steps // max(1, int(lap_length / (speed * dt))))
    trajectories, steps_per_lap = loop_trajectories(world.waypoints, laps, speed, dt)
    return world.grid, trajectories, steps_per_lap


def _simulator(
    grid,
    trajectories,
    steps_per_lap: int,
    num_steps: int,
    true_motion,
    true_beam,
    beam_angles,
    sensor,
    max_beams: int,
    num_particles: int,
):
    """``simulate(run_key) -> (truth, increments, scans, particles, filter_key, start, dir)``
    for one run; vmap it over run keys."""
    keep_no_return = isinstance(sensor, BeamModel)

    def simulate(run_key):
        k_start, k_dir, k_odom, k_scan, k_init, k_filter = jax.random.split(run_key, 6)
        start = jax.random.randint(k_start, (), 0, steps_per_lap)
        direction = jax.random.randint(k_dir, (), 0, 2)
        path = trajectories[direction]
        truth = jax.lax.dynamic_slice_in_dim(path, start, num_steps, axis=0)  # [T, 3]
        increments = sim.noisy_odometry(k_odom, truth, true_motion)  # [T, 3]
        ranges = sim.simulate_scans(k_scan, truth, grid, beam_angles, true_beam)  # [T, R]
        scans = jax.vmap(
            lambda r: select_beams(
                r, beam_angles, max_beams, sensor.min_range, sensor.max_range, keep_no_return
            )
        )(ranges)  # LaserScan [T, M]
        particles = maps.sample_free_poses(k_init, grid, num_particles)  # [N, 3]
        return truth, increments, scans, particles, k_filter, start, direction

    return simulate


def _chunk_runner(pf, num_steps: int, chunk_size: int):
    """``chunk(states, keys, controls [B, T', 3], scans [B, T', M], grid, first_step)``:
    ``chunk_size`` filter steps of every run from ``first_step`` (``T'`` is ``T`` padded
    to whole chunks; steps ``>= T`` leave the state alone). Returns the new states and
    ``(means [B, K, 3], injected [B, K], degenerate [B, K])``."""

    def one_run(state, key, controls, scans, grid, first_step):
        window = jax.tree_util.tree_map(
            lambda x: jax.lax.dynamic_slice_in_dim(x, first_step, chunk_size, axis=0),
            (controls, scans),
        )
        steps = first_step + jnp.arange(chunk_size, dtype=jnp.int32)

        def body(carry, inputs):
            step, control, scan = inputs
            new, info = pf.step(jax.random.fold_in(key, step), carry, control, scan, grid)
            valid = step < num_steps
            new = jax.tree_util.tree_map(lambda a, b: jnp.where(valid, a, b), new, carry)
            return new, (info.mean, info.num_injected, info.degenerate)

        return jax.lax.scan(body, state, (steps, *window))

    def chunk(states, keys, controls, scans, grid, first_step):
        return jax.vmap(one_run, in_axes=(0, 0, 0, 0, None, None))(
            states, keys, controls, scans, grid, first_step
        )

    return chunk


def run_batch(cfg: DictConfig, grid, trajectories, steps_per_lap: int) -> MonteCarloResult:
    """Simulate and filter ``cfg.runs`` runs (see the module docstring), sharded over the
    local devices. ``trajectories [2, S, 3]`` from :func:`loop_trajectories`."""
    from tqdm.auto import tqdm

    exp = cfg.experiment
    runs = positive_int(cfg.get("runs"), "runs")
    num_steps = positive_int(exp.get("steps"), "experiment.steps")
    num_beams = positive_int(exp.get("num_beams"), "experiment.num_beams")
    num_particles = int(cfg.num_particles)
    chunk_size = min(int(cfg.chunk_size), num_steps)
    if num_steps > trajectories.shape[1] - steps_per_lap:
        raise ConfigError(f"experiment.steps={num_steps} is longer than the looped tour")

    try:
        true_motion = OdometryMotionModel.create(alphas=list(exp.true_motion_alphas))
    except ValueError as error:
        raise ConfigError(f"experiment.true_motion_alphas: {error}") from None
    try:
        true_beam = BeamModel.create(**OmegaConf.to_container(exp.true_beam))
    except ValueError as error:
        raise ConfigError(f"experiment.true_beam: {error}") from None
    motion, sensor = build_models(cfg)
    global_cfg = OmegaConf.merge(cfg, {"recovery": {"enabled": True}})
    pf = build_filter(global_cfg, motion, prepare_sensor(sensor, grid), global_localization=True)

    # Every run's randomness from its index alone: independent of B and of the devices.
    padded = sharding.padded_size(runs)
    key_runs = jax.random.fold_in(jax.random.key(cfg.seed), 1)
    run_keys = jax.vmap(lambda i: jax.random.fold_in(key_runs, i))(jnp.arange(padded))
    run_keys = sharding.shard_batch(run_keys)

    simulate = _simulator(
        grid,
        trajectories,
        steps_per_lap,
        num_steps,
        true_motion,
        true_beam,
        sim.laser_beam_angles(num_beams),
        sensor,
        int(cfg.max_beams),
        num_particles,
    )
    start = time.perf_counter()
    truth, increments, scans, particles, filter_keys, start_index, direction = jax.jit(
        jax.vmap(simulate)
    )(run_keys)
    states = jax.vmap(pf.init)(filter_keys, particles)
    jax.block_until_ready(states)
    simulation_time = time.perf_counter() - start

    # Pad the time axis to whole chunks; the padded steps are masked in the scan.
    num_chunks = -(-num_steps // chunk_size)
    pad_steps = num_chunks * chunk_size - num_steps

    def pad_time(x):
        return jnp.pad(x, [(0, 0), (0, pad_steps)] + [(0, 0)] * (x.ndim - 2), mode="edge")

    controls = pad_time(increments)
    scans = jax.tree_util.tree_map(pad_time, scans)
    # The batch (keys, initial states, per-run observations) split over the devices.
    states, filter_keys, controls, scans = sharding.shard_batch(
        (states, filter_keys, controls, scans)
    )

    chunk = _chunk_runner(pf, num_steps, chunk_size)
    start = time.perf_counter()
    compiled = (
        jax.jit(chunk).lower(states, filter_keys, controls, scans, grid, jnp.int32(0)).compile()
    )
    compile_time = time.perf_counter() - start

    means, injected, degenerate = [], [], []
    bar = tqdm(
        total=num_chunks,
        desc=f"montecarlo ({runs} runs x {num_particles} particles)",
        unit="chunk",
        disable=not bool(cfg.progress),
        leave=False,
    )
    start = time.perf_counter()
    for c in range(num_chunks):
        states, (mean, inj, deg) = compiled(
            states, filter_keys, controls, scans, grid, jnp.int32(c * chunk_size)
        )
        means.append(np.asarray(mean))
        injected.append(np.asarray(inj))
        degenerate.append(np.asarray(deg))
        bar.update(1)
    jax.block_until_ready(states)
    wall_time = time.perf_counter() - start
    bar.close()

    def gather(parts):
        return np.concatenate(parts, axis=1)[:runs, :num_steps]

    return MonteCarloResult(
        truth=np.asarray(truth)[:runs],
        estimates=gather(means),
        injected=gather(injected),
        degenerate=gather(degenerate),
        final_particles=np.asarray(states.particles)[:runs],
        start_index=np.asarray(start_index)[:runs],
        direction=np.asarray(direction)[:runs],
        compile_time_s=compile_time,
        simulation_time_s=simulation_time,
        wall_time_s=wall_time,
        num_devices=sharding.device_count(),
        sharded_devices=len(states.particles.sharding.device_set),
    )


def convergence(result: MonteCarloResult, position_m: float, heading_deg: float):
    """``(steps [B], final_position_error [B], final_heading_error_deg [B])``; ``steps`` is
    the first step from which a run stays within tolerance to the end, ``-1`` if never."""
    estimates, truth = jnp.asarray(result.estimates), jnp.asarray(result.truth)
    steps = jax.vmap(lambda e, r: metrics.convergence_step(e, r, position_m, heading_deg))(
        estimates, truth
    )
    final_position = metrics.position_errors(estimates[:, -1], truth[:, -1])
    final_heading = jnp.degrees(metrics.heading_errors(estimates[:, -1], truth[:, -1]))
    return np.asarray(steps), np.asarray(final_position), np.asarray(final_heading)


def montecarlo_experiment(cfg: DictConfig, out: Outputs) -> dict:
    from jaxloc import plotting

    exp = cfg.experiment
    runs = positive_int(cfg.get("runs"), "runs")
    position_m = float(exp.success.position_m)
    heading_deg = float(exp.success.heading_deg)
    if not (position_m > 0 and heading_deg > 0):
        raise ConfigError(
            f"experiment.success tolerances must be positive, got {position_m} m, {heading_deg} deg"
        )
    num_steps = positive_int(exp.get("steps"), "experiment.steps")

    dt = float(exp.dt)
    grid, trajectories, steps_per_lap = build_world(cfg)
    result = run_batch(cfg, grid, trajectories, steps_per_lap)
    steps, final_position, final_heading = convergence(result, position_m, heading_deg)
    ever = jax.vmap(lambda e, r: metrics.converged_mask(e, r, position_m, heading_deg).any())(
        jnp.asarray(result.estimates), jnp.asarray(result.truth)
    )
    success = steps >= 0
    num_success = int(success.sum())
    low, high = wilson_interval(num_success, runs)
    percentiles = {
        f"final_position_error_p{q}_m": float(np.percentile(final_position, q))
        for q in (50, 90, 95)
    }
    summary = {
        "runs": runs,
        "successes": num_success,
        "success_rate": num_success / runs,
        "success_rate_ci95": [low, high],
        "median_steps_to_converge": float(np.median(steps[success])) if num_success else None,
        # Within tolerance at some step, whether or not it stayed (>= success_rate).
        "ever_converged_rate": float(np.mean(np.asarray(ever))),
        "mean_steps_to_converge": float(np.mean(steps[success])) if num_success else None,
        "wall_time_s": result.wall_time_s,
        "compile_time_s": result.compile_time_s,
        "simulation_time_s": result.simulation_time_s,
        "num_particles": int(cfg.num_particles),
        "max_beams": int(cfg.max_beams),
        "steps": num_steps,
        "num_devices": result.num_devices,
        "success_position_m": position_m,
        "success_heading_deg": heading_deg,
        "final_heading_error_p50_deg": float(np.percentile(final_heading, 50)),
        "degenerate_steps": int(result.degenerate.sum()),
        "sharded_devices": result.sharded_devices,
        # A fingerprint of every run's final particle set: equal across device counts.
        "final_particles_sha256": hashlib.sha256(
            np.ascontiguousarray(result.final_particles).tobytes()
        ).hexdigest(),
        **percentiles,
    }

    with open(out.path("runs.npz"), "wb") as handle:
        np.savez_compressed(
            handle,
            truth=result.truth,
            estimates=result.estimates,
            injected=result.injected,
            start_index=result.start_index,
            direction=result.direction,
            steps_to_converge=steps,
            success=success,
            final_position_error_m=final_position,
            final_heading_error_deg=final_heading,
        )

    times = np.arange(num_steps) * dt
    io.write_tum(out.path("trajectory_estimate.tum"), times, result.estimates[0])
    io.write_tum(out.path("trajectory_truth.tum"), times, result.truth[0])
    plotting.plot_convergence_histogram(
        steps,
        num_steps,
        out.path("convergence_hist.png"),
        f"steps to converge: {num_success}/{runs} runs succeeded (CI95 {low:.3f}-{high:.3f})",
    )
    plotting.plot_error_cdf(
        final_position,
        out.path("final_error_cdf.png"),
        position_m,
        f"final position error over {runs} runs",
    )
    return summary
