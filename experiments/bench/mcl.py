"""Benchmark area ``mcl``: jitted jaxloc laser localization against vectorised NumPy
implementations of the same computations (:mod:`experiments.bench.baselines`), on the
same seeded float32 inputs from the real intel map and log (:mod:`experiments.bench.intel`).

What is measured (each time is the median of ``>= 7`` repetitions after warm-up, JAX and
NumPy timed alternately by :func:`~experiments.bench.harness.paired_times`; compile time
is the wall time of ``jax.jit(f).lower(...).compile()``):

1. ``likelihood_field``: :meth:`LikelihoodFieldModel.log_likelihood` (nearest cell),
   ``N`` particles x 180 beams of a real scan, computed directly and, as
   ``likelihood_field_cached``, with the per-cell table cached on both sides
   (:meth:`LikelihoodFieldModel.precompute`). Throughput: beam evaluations ``N * B``
   per second; target ``>= 2e8`` evals/s for JAX. JAX is also timed alone (interleaving
   with NumPy evicts the map from the caches).
2. ``beam_raycast``: :meth:`BeamModel.log_likelihood` with the exact ray caster,
   ``N`` particles x 60 beams, ``max_range`` 30 m. Throughput: rays per second;
   target JAX ``>= 5x`` NumPy. The NumPy ray caster is the *same algorithm* as
   :func:`jaxloc.maps.raycast`, vectorised over rays: an Amanatides-Woo traversal
   with distance-field clearance jumps, all live rays advanced together one step
   per iteration, finished rays compacted away each iteration (so it stops as soon
   as the last ray is done). That is the strongest fair baseline: a fixed-step
   march or a DDA without the clearance jumps would take many more steps.
3. ``mcl_step``: :func:`jaxloc.filters.particle_filter` (odometry motion model,
   likelihood field with its cached table, systematic resampling every step, weighted
   mean and covariance estimate) over ``T`` scans of the intel log inside
   :func:`jaxloc.filters.run` (``lax.scan``); time per step = total / ``T``.
   The NumPy MCL (:func:`~experiments.bench.baselines.np_mcl_run`) does the same
   computation per step: ``np.random`` normal draws, the same odometry-model equations,
   likelihood field by a gather in the per-cell table, log-weight normalisation, ESS,
   weighted mean and covariance, systematic resampling by ``np.searchsorted``. Target
   JAX ``>= 10x`` NumPy.
4. ``systematic_resampling``: :func:`jaxloc.filters.resampling.systematic` of ``M``
   weights vs ``np.searchsorted(np.cumsum(w), (np.arange(M) + u) / M)`` with
   ``w = exp(lw - logsumexp(lw))`` (the JAX resampler normalises internally: max
   shift, exp, exact fixed-point prefix sum; the NumPy cumulative sum is float64 so
   that it, too, is accurate at 1e6 weights). Target ``>= 5x``.
5. ``breakdown``: where the time of one MCL step goes. Each piece (motion sampling,
   likelihood field, resampling with the particle gather, estimate) is jitted alone
   at the MCL sizes and run inside a ``lax.scan`` over the same ``T`` steps (so,
   like the full step, it pays no per-call dispatch); the NumPy pieces likewise.
   Also the motion sampling (and the full step) with ``rbg`` / ``unsafe_rbg`` keys
   instead of the default threefry.

Everything is float32. Sizes: :data:`experiments.bench.intel.FULL` (``QUICK`` with
``--quick``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from experiments.bench.baselines import (
    F32,
    BeamParams,
    GridArrays,
    LFParams,
    MotionParams,
    np_beam_log_likelihood,
    np_estimate,
    np_likelihood_field,
    np_likelihood_table,
    np_mcl_run,
    np_motion_sample,
    np_normalise_log_weights,
    np_odometry_noise_params,
    np_raycast,
    np_systematic,
)
from experiments.bench.harness import (
    compile_jit,
    format_seconds,
    markdown_table,
    median_time,
    paired_times,
    register,
)
from experiments.bench.intel import (
    FULL,
    QUICK,
    Sizes,
    cached_inputs,
    mcl_inputs,
    particles_around,
    scan_of,
    scan_to_numpy,
)
from jaxloc import filters, maps
from jaxloc.filters import resampling
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import BeamModel, LikelihoodFieldModel

# Targets: ("throughput", evals/s of JAX) or ("ratio", numpy_time / jax_time).
TARGETS = {
    "likelihood_field": ("throughput", 2e8),
    "likelihood_field_cached": ("throughput", 2e8),
    "beam_raycast": ("ratio", 5.0),
    "mcl_step": ("ratio", 10.0),
    "systematic_resampling": ("ratio", 5.0),
}


# ============================================================ JAX side


def jax_mcl_filter(motion: OdometryMotionModel, lf: LikelihoodFieldModel):
    """The filter the experiments run (the likelihood field's table may be cached)."""
    return filters.particle_filter(motion, lf, "systematic", ess_threshold=1.0)


def jax_mcl_run_fn(pf):
    """``(key, state, controls, scans, grid) -> (final_state, infos)`` for ``jax.jit``."""

    def run(key, state, controls, scans, grid):
        return filters.run(pf, key, state, controls, scans, grid)[:2]

    return run


def jax_step_randomness(key, num_steps: int, num_particles: int):
    """The filter's own draws in :func:`jaxloc.filters.run` with ``particle_filter``:
    ``(noise [T, N, 3], uniforms [T])``. Mirrors the key use of ``run`` (split into
    ``T``) and ``step`` (split into 4: motion, resample, inject, order), the motion
    model's ``normal(key, (N, 3))`` and ``systematic``'s ``uniform(key, ())``."""
    keys = jax.random.split(key, num_steps)
    noise, uniforms = [], []
    for step_key in keys:
        key_motion, key_resample, _, _ = jax.random.split(step_key, 4)
        noise.append(np.asarray(jax.random.normal(key_motion, (num_particles, 3), jnp.float32)))
        uniforms.append(float(jax.random.uniform(key_resample, (), jnp.float32)))
    return np.stack(noise), np.asarray(uniforms)


# ============================================================ benchmarks


def _result(
    name, jax_s, numpy_s, work, unit, compile_s, sizes, jax_times, numpy_times, note=""
) -> dict:
    kind, value = TARGETS[name]
    ratio = numpy_s / jax_s
    throughput = work / jax_s
    met = throughput >= value if kind == "throughput" else ratio >= value
    return {
        "jax_median_s": jax_s,
        "numpy_median_s": numpy_s,
        "ratio": ratio,
        "throughput": {"jax": throughput, "numpy": work / numpy_s, "unit": unit},
        "target": {"kind": kind, "value": value},
        "met": bool(met),
        "compile_s": compile_s,
        "sizes": sizes,
        "jax_min_s": min(jax_times),
        "numpy_min_s": min(numpy_times),
        "jax_times_s": jax_times,
        "numpy_times_s": numpy_times,
        "note": note,
    }


def _score(model, scan, poses, grid):
    """What the sensor benchmarks time: one model's log-likelihood of a particle set."""
    return model.log_likelihood(scan, poses, grid)


def bench_likelihood_field(grid, log, sizes: Sizes, say) -> tuple[dict, dict]:
    """The likelihood field computed directly and with its per-cell table cached."""
    model = LikelihoodFieldModel.create(max_range=30.0)
    index = 300
    scan = scan_of(log, index, sizes.lf_beams, model.max_range, keep_no_return=False)
    particles = particles_around(log.poses[index], sizes.lf_particles, seed=1)
    g = GridArrays.from_grid(grid)
    p = LFParams.from_model(model)
    ranges, angles, mask = scan_to_numpy(scan)
    jparticles = jnp.asarray(particles)
    work = sizes.lf_particles * sizes.lf_beams
    run_sizes = {
        "particles": sizes.lf_particles,
        "beams": sizes.lf_beams,
        "scored": int(mask.sum()),
    }

    def measure(name, jax_model, table, note):
        compiled, compile_s = compile_jit(_score, jax_model, scan, jparticles, grid)
        jax_s, jax_times, np_s, np_times = paired_times(
            lambda: compiled(jax_model, scan, jparticles, grid),
            lambda: np_likelihood_field(p, g, ranges, angles, mask, particles, table=table),
            sizes.repetitions,
            sizes.warmup,
        )
        # Interleaving with NumPy evicts the map from the caches; also time JAX alone.
        alone_s, _ = median_time(
            lambda: compiled(jax_model, scan, jparticles, grid), sizes.repetitions, sizes.warmup
        )
        say(
            f"  {name}: jax {jax_s * 1e3:.3f} ms (alone {alone_s * 1e3:.3f}), "
            f"numpy {np_s * 1e3:.3f} ms"
        )
        result = _result(
            name, jax_s, np_s, work, "beam evals/s", compile_s, run_sizes, jax_times, np_times, note
        )
        result["jax_alone_median_s"] = alone_s
        result["throughput"]["jax_alone"] = work / alone_s
        result["met_alone"] = bool(work / alone_s >= TARGETS[name][1])
        return result

    direct = measure("likelihood_field", model, None, "")
    cached = measure(
        "likelihood_field_cached",
        model.precompute(grid),
        np_likelihood_table(p, g),
        "per-cell log-density table cached on both sides (LikelihoodFieldModel.precompute)",
    )
    return direct, cached


def bench_beam(grid, log, sizes: Sizes, say) -> dict:
    model = BeamModel.create(max_range=sizes.beam_max_range, raycaster="exact")
    index = 300
    scan = scan_of(log, index, sizes.beam_beams, model.max_range, keep_no_return=True)
    particles = particles_around(log.poses[index], sizes.beam_particles, seed=2)
    g = GridArrays.from_grid(grid)
    p = BeamParams.from_model(model)
    ranges, angles, mask = scan_to_numpy(scan)
    jparticles = jnp.asarray(particles)
    compiled, compile_s = compile_jit(_score, model, scan, jparticles, grid)
    jax_s, jax_times, np_s, np_times = paired_times(
        lambda: compiled(model, scan, jparticles, grid),
        lambda: np_beam_log_likelihood(p, g, ranges, angles, mask, particles),
        sizes.repetitions,
        sizes.warmup,
    )
    work = sizes.beam_particles * sizes.beam_beams
    say(f"  beam model: jax {jax_s * 1e3:.3f} ms, numpy {np_s * 1e3:.3f} ms")
    result = _result(
        "beam_raycast",
        jax_s,
        np_s,
        work,
        "rays/s",
        compile_s,
        {
            "particles": sizes.beam_particles,
            "beams": sizes.beam_beams,
            "max_range_m": sizes.beam_max_range,
        },
        jax_times,
        np_times,
        note="NumPy caster: the same Amanatides-Woo traversal with distance-field clearance "
        "jumps, vectorised over live rays, compacted every step, exit when all are done",
    )
    if sizes.diagnostics:
        # The ray casting alone, on both sides (for the diagnosis).
        cast = lambda grid, poses, angles: maps.raycast(grid, poses, angles, model.max_range)
        jangles = jnp.asarray(angles)
        cast_compiled, cast_compile_s = compile_jit(cast, grid, jparticles, jangles)
        cast_jax_s, _, cast_np_s, _ = paired_times(
            lambda: cast_compiled(grid, jparticles, jangles),
            lambda: np_raycast(g, particles, angles, model.max_range),
            sizes.repetitions,
            sizes.warmup,
        )
        result["raycast_only"] = {
            "jax_median_s": cast_jax_s,
            "numpy_median_s": cast_np_s,
            "ratio": cast_np_s / cast_jax_s,
            "compile_s": cast_compile_s,
        }
        say(f"  ray casting alone: jax {cast_jax_s * 1e3:.3f} ms, numpy {cast_np_s * 1e3:.3f} ms")
    return result


def bench_mcl(grid, log, sizes: Sizes, say) -> dict:
    motion, lf, controls, scans, particles = mcl_inputs(log, sizes)
    # As in the experiments: the likelihood field's per-cell table is cached on both sides.
    pf = jax_mcl_filter(motion, lf.precompute(grid))
    key = jax.random.key(0)
    state = pf.init(key, jnp.asarray(particles))
    compiled, compile_s = compile_jit(jax_mcl_run_fn(pf), key, state, controls, scans, grid)
    g = GridArrays.from_grid(grid)
    m, p = MotionParams.from_model(motion), LFParams.from_model(lf)
    np_controls = np.asarray(controls, F32)
    np_scans = tuple(np.asarray(a) for a in (scans.ranges, scans.beam_angles, scans.mask))
    np_table = np_likelihood_table(p, g)

    def numpy_run():
        rng = np.random.default_rng(0)
        return np_mcl_run(m, p, g, particles, np_controls, np_scans, rng=rng, table=np_table)

    jax_total, jax_times, np_total, np_times = paired_times(
        lambda: compiled(key, state, controls, scans, grid),
        numpy_run,
        sizes.repetitions,
        sizes.warmup,
    )
    steps = sizes.mcl_steps
    jax_s, np_s = jax_total / steps, np_total / steps
    work = sizes.mcl_particles * sizes.mcl_beams
    say(f"  MCL step: jax {jax_s * 1e3:.3f} ms, numpy {np_s * 1e3:.3f} ms")

    # Both filters should track the log: distance of the mean from the corrected poses.
    _, infos = compiled(key, state, controls, scans, grid)
    reference = log.poses[1 : 1 + steps, :2]
    _, np_means, _ = numpy_run()
    result = _result(
        "mcl_step",
        jax_s,
        np_s,
        work,
        "particle-beams/s",
        compile_s,
        {"particles": sizes.mcl_particles, "beams": sizes.mcl_beams, "steps": steps},
        [t / steps for t in jax_times],
        [t / steps for t in np_times],
        note="per step = total over the scanned steps / steps",
    )
    result["ms_per_step"] = {"jax": jax_s * 1e3, "numpy": np_s * 1e3}
    result["mean_position_error_m"] = {
        "jax": float(np.mean(np.linalg.norm(np.asarray(infos.mean)[:, :2] - reference, axis=1))),
        "numpy": float(np.mean(np.linalg.norm(np_means[:, :2] - reference, axis=1))),
    }
    return result


def bench_resampling(sizes: Sizes, say) -> dict:
    num = sizes.resample_size
    rng = np.random.default_rng(4)
    log_weights = (rng.standard_normal(num) * 3.0).astype(F32)
    jlog_weights = jnp.asarray(log_weights)
    key = jax.random.key(5)
    compiled, compile_s = compile_jit(
        resampling.systematic, key, jlog_weights, num, static_argnums=2
    )
    uniform = float(jax.random.uniform(key, (), jnp.float32))
    jax_s, jax_times, np_s, np_times = paired_times(
        lambda: compiled(key, jlog_weights),
        lambda: np_systematic(log_weights, num, uniform),
        sizes.repetitions,
        sizes.warmup,
    )
    say(f"  resampling: jax {jax_s * 1e3:.3f} ms, numpy {np_s * 1e3:.3f} ms")
    return _result(
        "systematic_resampling",
        jax_s,
        np_s,
        num,
        "samples/s",
        compile_s,
        {"weights": num, "samples": num},
        jax_times,
        np_times,
        note="NumPy: exp(lw - logsumexp) + float64 cumsum + searchsorted; "
        "JAX: resampling.systematic (normalises internally)",
    )


def bench_breakdown(grid, log, sizes: Sizes, full_step_s: float, np_full_step_s: float, say):
    """Per-step cost of each part of the MCL step, each jitted alone and scanned over
    the same steps, plus the motion sampling under other PRNG implementations."""
    motion, lf, controls, scans, particles = mcl_inputs(log, sizes)
    steps, num = sizes.mcl_steps, sizes.mcl_particles
    jparticles = jnp.asarray(particles)
    rng = np.random.default_rng(6)
    # Per-step weighted particle sets: the initial cloud, jittered, with random weights.
    clouds = jparticles[None] + jnp.asarray(
        rng.standard_normal((steps, num, 3)).astype(F32) * F32(0.05)
    )
    log_weights = jnp.asarray((rng.standard_normal((steps, num)) * 2.0).astype(F32))

    def motion_part(key, particles, controls):
        def body(poses, inputs):
            step_key, control = inputs
            new = motion.sample(step_key, poses, control)
            return new, new[0]

        keys = jax.random.split(key, controls.shape[0])
        return jax.lax.scan(body, particles, (keys, controls))

    def likelihood_part(clouds, scans, grid):
        def body(_, inputs):
            cloud, scan = inputs
            return None, lf.log_likelihood(scan, cloud, grid)

        return jax.lax.scan(body, None, (clouds, scans))[1]

    def resample_part(key, clouds, log_weights):
        def body(_, inputs):
            step_key, cloud, lw = inputs
            ancestors = resampling.systematic(step_key, lw, num)
            return None, cloud[ancestors][0]

        keys = jax.random.split(key, clouds.shape[0])
        return jax.lax.scan(body, None, (keys, clouds, log_weights))[1]

    def estimate_part(clouds, log_weights):
        def body(_, inputs):
            cloud, lw = inputs
            return None, (
                filters.weighted_mean(cloud, lw),
                filters.weighted_covariance(cloud, lw),
            )

        return jax.lax.scan(body, None, (clouds, log_weights))[1]

    key = jax.random.key(7)
    parts = {
        "motion_sampling": (motion_part, (key, jparticles, controls)),
        "likelihood_field": (likelihood_part, (clouds, scans, grid)),
        "resampling": (resample_part, (key, clouds, log_weights)),
        "estimate": (estimate_part, (clouds, log_weights)),
    }
    # NumPy pieces, same inputs.
    g = GridArrays.from_grid(grid)
    m, p = MotionParams.from_model(motion), LFParams.from_model(lf)
    np_controls = np.asarray(controls, F32)
    np_scans = tuple(np.asarray(a) for a in (scans.ranges, scans.beam_angles, scans.mask))
    np_clouds, np_lw = np.asarray(clouds), np.asarray(log_weights)

    def np_motion():
        generator = np.random.default_rng(0)
        params = np_odometry_noise_params(m, np_controls)
        poses = particles
        for t in range(steps):
            noise = generator.standard_normal((num, 3), dtype=F32)
            poses = np_motion_sample(poses, noise, tuple(a[t] for a in params))
        return poses

    def np_likelihood():
        return [
            np_likelihood_field(p, g, np_scans[0][t], np_scans[1][t], np_scans[2][t], np_clouds[t])
            for t in range(steps)
        ]

    def np_resample():
        generator = np.random.default_rng(0)
        return [
            np_clouds[t][np_systematic(np_lw[t], num, generator.random())] for t in range(steps)
        ]

    def np_est():
        out = []
        for t in range(steps):
            w = np.exp(np_normalise_log_weights(np_lw[t]))
            out.append(np_estimate(np_clouds[t], w))
        return out

    numpy_fns = {
        "motion_sampling": np_motion,
        "likelihood_field": np_likelihood,
        "resampling": np_resample,
        "estimate": np_est,
    }
    jax_parts, numpy_parts = {}, {}
    for name, (fn, args) in parts.items():
        compiled, compile_s = compile_jit(fn, *args)
        jax_total, _, np_total, _ = paired_times(
            lambda c=compiled, a=args: c(*a), numpy_fns[name], sizes.repetitions, 1
        )
        jax_parts[name] = {"per_step_s": jax_total / steps, "compile_s": compile_s}
        numpy_parts[name] = {"per_step_s": np_total / steps}
        say(
            f"  breakdown {name}: jax {jax_total / steps * 1e6:.1f} us/step, "
            f"numpy {np_total / steps * 1e6:.1f} us/step"
        )

    jax_sum = sum(v["per_step_s"] for v in jax_parts.values())
    np_sum = sum(v["per_step_s"] for v in numpy_parts.values())
    for name in jax_parts:
        jax_parts[name]["fraction_of_parts"] = jax_parts[name]["per_step_s"] / jax_sum
        jax_parts[name]["fraction_of_step"] = jax_parts[name]["per_step_s"] / full_step_s
        numpy_parts[name]["fraction_of_parts"] = numpy_parts[name]["per_step_s"] / np_sum
        numpy_parts[name]["fraction_of_step"] = numpy_parts[name]["per_step_s"] / np_full_step_s

    # PRNG implementations: motion sampling alone, and the full MCL step.
    rng_results = {}
    pf = jax_mcl_filter(motion, lf)
    run_fn = jax_mcl_run_fn(pf)
    for impl in ("threefry2x32", "rbg", "unsafe_rbg"):
        impl_key = jax.random.key(0, impl=impl)
        args = (impl_key, jparticles, controls)
        compiled, _ = compile_jit(motion_part, *args)
        motion_total, _ = median_time(lambda c=compiled, a=args: c(*a), sizes.repetitions, 1)
        rng_results[impl] = {"motion_sampling_per_step_s": motion_total / steps}
        if sizes.diagnostics:
            state = pf.init(impl_key, jparticles)
            run_args = (impl_key, state, controls, scans, grid)
            compiled_run, _ = compile_jit(run_fn, *run_args)
            run_total, _ = median_time(
                lambda c=compiled_run, a=run_args: c(*a), sizes.repetitions, 1
            )
            rng_results[impl]["mcl_step_s"] = run_total / steps
        say(f"  prng {impl}: {rng_results[impl]}")
    return {
        "jax": jax_parts,
        "numpy": numpy_parts,
        "jax_parts_sum_s": jax_sum,
        "numpy_parts_sum_s": np_sum,
        "jax_full_step_s": full_step_s,
        "numpy_full_step_s": np_full_step_s,
        "prng": rng_results,
        "note": "each JAX part jitted alone inside a lax.scan over the MCL steps; the rest "
        "of the step (normalisation, ESS, selects, key splits) is full step - sum of parts",
    }


# ============================================================ report


def format_table(results: dict) -> str:
    """Markdown table of the benchmarks (``likelihood_field`` ... ``systematic_resampling``)
    with their targets, and the likelihood-field times of JAX alone."""
    rows = []
    for name, r in results.items():
        kind, value = r["target"]["kind"], r["target"]["value"]
        target = f">= {value:.0e}/s" if kind == "throughput" else f">= {value:g}x NumPy"
        throughput = f"{r['throughput']['jax']:.3g} {r['throughput']['unit'].split('/')[0]}/s"
        rows.append(
            [
                name,
                format_seconds(r["jax_median_s"]),
                format_seconds(r["numpy_median_s"]),
                f"{r['ratio']:.2f}x",
                throughput,
                target,
                "yes" if r["met"] else "no",
                f"{r['compile_s']:.2f} s",
            ]
        )
    header = ["benchmark", "JAX", "NumPy", "NumPy / JAX", "JAX throughput", "target", "met"]
    lines = [markdown_table([*header, "compile"], rows, "lrrrrllr")]
    alone = [
        f"{name}, JAX timed alone (no NumPy run in between): "
        f"{format_seconds(r['jax_alone_median_s'])}, "
        f"{r['throughput']['jax_alone']:.3g} evals/s, "
        f"target {'met' if r['met_alone'] else 'not met'}."
        for name, r in results.items()
        if "jax_alone_median_s" in r
    ]
    if alone:
        lines += ["", " ".join(alone)]
    return "\n".join(lines)


def format_breakdown(b: dict) -> str:
    """Markdown tables of :func:`bench_breakdown`: per-step time and share of each part,
    and the PRNG implementations."""
    rows = []
    for name, part in b["jax"].items():
        n = b["numpy"][name]
        rows.append(
            [
                name,
                format_seconds(part["per_step_s"]),
                f"{part['fraction_of_parts']:.1%}",
                format_seconds(n["per_step_s"]),
                f"{n['fraction_of_parts']:.1%}",
            ]
        )
    rows.append(
        ["sum of parts", format_seconds(b["jax_parts_sum_s"]), "",
         format_seconds(b["numpy_parts_sum_s"]), ""]
    )  # fmt: skip
    rows.append(
        ["full step", format_seconds(b["jax_full_step_s"]), "",
         format_seconds(b["numpy_full_step_s"]), ""]
    )  # fmt: skip
    parts = markdown_table(
        ["MCL step part", "JAX / step", "share", "NumPy / step", "share"], rows, "lrrrr"
    )
    prng = markdown_table(
        ["PRNG implementation", "motion sampling / step", "MCL step"],
        [
            [
                impl,
                format_seconds(r["motion_sampling_per_step_s"]),
                format_seconds(r["mcl_step_s"]) if "mcl_step_s" in r else "",
            ]
            for impl, r in b["prng"].items()
        ],
        "lrr",
    )
    return "\n".join([parts, "", prng])


# ============================================================ area


def run(quick: bool, options, say) -> dict:
    """The ``mcl`` area: its entries of the JSON report (``sizes``, ``benchmarks``,
    ``breakdown``, ``compile_s``)."""
    del options
    sizes = QUICK if quick else FULL
    grid, log = cached_inputs(say)
    direct, cached = bench_likelihood_field(grid, log, sizes, say)
    results = {
        "likelihood_field": direct,
        "likelihood_field_cached": cached,
        "beam_raycast": bench_beam(grid, log, sizes, say),
        "mcl_step": bench_mcl(grid, log, sizes, say),
        "systematic_resampling": bench_resampling(sizes, say),
    }
    breakdown = bench_breakdown(
        grid,
        log,
        sizes,
        results["mcl_step"]["jax_median_s"],
        results["mcl_step"]["numpy_median_s"],
        say,
    )
    return {
        "sizes": dataclasses.asdict(sizes),
        "benchmarks": results,
        "breakdown": breakdown,
        "compile_s": {name: r["compile_s"] for name, r in results.items()},
    }


def tables(entries: dict) -> str:
    """The markdown tables of :func:`run`'s entries."""
    return format_table(entries["benchmarks"]) + "\n\n" + format_breakdown(entries["breakdown"])


register("mcl", "Laser localization on the intel map and log (`mcl`)", run, tables)
