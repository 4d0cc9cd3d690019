"""Benchmark area ``calibration``: gradient against forward pass of the MCL filter's
log-evidence, and the time of one beam-model calibration iteration.

1. ``mcl_gradient``: ``-log Z_hat`` of the MCL filter of :mod:`experiments.bench.mcl`
   (odometry motion, likelihood field scored without its table so the gradient reaches
   ``sigma`` and the weights, systematic resampling every step) over the same ``T``
   intel scans, by :func:`jaxloc.calibration.negative_log_evidence`, and its gradient
   w.r.t. the motion alphas and the sensor parameters with the stop-gradient resampler
   (Scibior & Wood 2021). Target: gradient ``<= 2x`` forward.
2. ``beam_gd_iteration`` / ``beam_em_iteration``: one Adam step on the beam model's exact
   NLL (:func:`jaxloc.calibration.beam_nll`) and one EM iteration
   (:func:`jaxloc.calibration.em_beam_intrinsics`, Prob. Rob. table 6.2), both on the same
   ``50,000`` simulated beams (``5,000`` with ``--quick``).

Times are medians of the repetitions of :class:`experiments.bench.intel.Sizes`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax

from experiments.bench.harness import compile_jit, markdown_table, median_time, register
from experiments.bench.intel import FULL, QUICK, Sizes, cached_inputs, mcl_inputs
from jaxloc import calibration
from jaxloc.filters.differentiable import StopGradient
from jaxloc.sensors import BeamModel


def bench_calibration(grid, log, sizes: Sizes, say) -> dict:
    """Gradient vs forward of the full MCL filter, and time per calibration iteration
    (the module docstring); a JSON-serialisable dict."""
    motion, lf, controls, scans, particles = mcl_inputs(log, sizes)
    particles = jnp.asarray(particles)
    key = jax.random.key(0)

    def neg_log_evidence(models):
        return calibration.negative_log_evidence(
            models[0], models[1], key, particles, controls, scans, grid, StopGradient()
        )

    forward, forward_compile = compile_jit(neg_log_evidence, (motion, lf))
    gradient, gradient_compile = compile_jit(jax.grad(neg_log_evidence), (motion, lf))
    forward_s, forward_times = median_time(lambda: forward((motion, lf)), sizes.repetitions, 1)
    gradient_s, gradient_times = median_time(lambda: gradient((motion, lf)), sizes.repetitions, 1)
    steps = sizes.mcl_steps
    ratio = gradient_s / forward_s
    say(
        f"  MCL log-evidence: forward {forward_s / steps * 1e3:.3f} ms/step, gradient "
        f"{gradient_s / steps * 1e3:.3f} ms/step ({ratio:.2f}x)"
    )
    mcl = {
        "forward_ms_per_step": forward_s / steps * 1e3,
        "gradient_ms_per_step": gradient_s / steps * 1e3,
        "gradient_over_forward": ratio,
        "target": {"kind": "at most", "value": 2.0},
        "met": bool(ratio <= 2.0),
        "compile_s": {"forward": forward_compile, "gradient": gradient_compile},
        "sizes": {"particles": sizes.mcl_particles, "beams": sizes.mcl_beams, "steps": steps},
        "forward_times_s": forward_times,
        "gradient_times_s": gradient_times,
    }

    num_beams = 50_000 if sizes.diagnostics else 5_000
    rng = np.random.default_rng(7)
    true = BeamModel.create(0.75, 0.12, 0.05, 0.08, sigma_hit=0.1, lambda_short=1.0, max_range=15.0)
    z_star = jnp.asarray(rng.uniform(0.5, 14.0, num_beams), jnp.float32)
    z = true.sample_ranges(jax.random.key(1), z_star)
    start = BeamModel.create(0.4, 0.2, 0.2, 0.2, sigma_hit=0.4, lambda_short=3.0, max_range=15.0)
    optimizer = optax.adam(0.05)

    def gd_step(model, opt_state):
        loss, grads = jax.value_and_grad(calibration.beam_nll)(model, z, z_star)
        updates, opt_state = optimizer.update(grads, opt_state, model)
        return optax.apply_updates(model, updates), opt_state, loss

    opt_state = optimizer.init(start)
    gd, gd_compile = compile_jit(gd_step, start, opt_state)
    iterations = 20

    def em_run(model):
        return calibration.em_beam_intrinsics(model, z, z_star, num_iterations=iterations, tol=0.0)

    em, em_compile = compile_jit(em_run, start)
    gd_s, gd_times = median_time(lambda: gd(start, opt_state), sizes.repetitions, 1)
    em_s, em_times = median_time(lambda: em(start), sizes.repetitions, 1)
    em_s /= iterations
    say(
        f"  beam calibration, {num_beams} beams: Adam step {gd_s * 1e3:.3f} ms, EM iteration "
        f"{em_s * 1e3:.3f} ms"
    )
    return {
        "mcl_gradient": mcl,
        "beam_gd_iteration": {
            "ms": gd_s * 1e3,
            "compile_s": gd_compile,
            "beams": num_beams,
            "times_s": gd_times,
        },
        "beam_em_iteration": {
            "ms": em_s * 1e3,
            "compile_s": em_compile,
            "beams": num_beams,
            "times_s": [t / iterations for t in em_times],
        },
    }


def format_calibration(c: dict) -> str:
    """Markdown table of :func:`bench_calibration`'s results."""
    mcl = c["mcl_gradient"]
    gd, em = c["beam_gd_iteration"], c["beam_em_iteration"]
    rows = [
        ["MCL -log Z forward (ms/step)", f"{mcl['forward_ms_per_step']:.3f}", ""],
        ["MCL gradient, stop-gradient (ms/step)", f"{mcl['gradient_ms_per_step']:.3f}", ""],
        [
            "gradient / forward",
            f"{mcl['gradient_over_forward']:.2f}x",
            f"<= 2x ({'met' if mcl['met'] else 'not met'})",
        ],
        [f"beam-model Adam step (ms, {gd['beams']} beams)", f"{gd['ms']:.3f}", ""],
        [f"beam-model EM iteration (ms, {em['beams']} beams)", f"{em['ms']:.3f}", ""],
    ]
    return markdown_table(["calibration", "value", "target"], rows, "lrl")


def run(quick: bool, options, say) -> dict:
    """The ``calibration`` area: its entry of the JSON report (``calibration``)."""
    del options
    grid, log = cached_inputs(say)
    return {"calibration": bench_calibration(grid, log, QUICK if quick else FULL, say)}


def tables(entries: dict) -> str:
    """The markdown table of :func:`run`'s entries."""
    return format_calibration(entries["calibration"])


register("calibration", "Gradients and calibration (`calibration`)", run, tables)
