"""Robust quadrilaterals against plain trilateration: the error-propagation study of Moore,
Leonard, Rus and Teller (SenSys 2004).

``num_networks`` random networks of ``num_nodes`` nodes in a ``side_cm`` square, ranges
between nodes at most ``max_range_cm`` apart with Gaussian noise ``sigma_d`` (each of
``noise_cm``), localized anchor-free with robust quads (``d_min = d_min_sigmas *
sigma_d``; :mod:`jaxloc.solvers.network`), and, at ``plain_noise_cm``, by the same search
without the robustness test (``d_min = 0``: plain chained trilateration). Every noise level
uses the same node layouts and the same unit noise draws, scaled: the conditions are
paired. Errors are measured after the least-squares rigid motion and reflection onto the
truth.

Run ``python -m experiments.run experiment=moore2004`` (``experiment.num_networks``,
``experiment.noise_cm``, ``experiment.refine_iterations`` for Phase II, ...).
``metrics.json``: ``sigma_p_cm`` and ``localized_fraction``, each a mapping from the
noise level (``"1"``, ``"3"``, ``"5"``) to the mean over the networks of each network's
RMS position error (cm) and of its fraction of nodes localized; ``plain_sigma_p_cm`` and
``plain_localized_fraction``; per condition under ``conditions.NAME`` the whole
:func:`jaxloc.metrics.network_error_summary` (``sigma_p_median``, ``sigma_p_std``, the
per-network values); ``mean_degree``, ``paper`` and ``reference`` (the numbers compared
with), and the stage times ``plan_s`` (the host-side searches) and ``localize_s``.
Figure ``moore2004.png``: the first network at the plain condition's noise, with robust
quads and without.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import jax
import numpy as np
from omegaconf import DictConfig

from experiments.common import Outputs
from experiments.config import ExperimentConfig, register_experiment, rule
from jaxloc import metrics, plotting, sim
from jaxloc.batching import progress_bar
from jaxloc.solvers import network

PAPER = {
    "sigma_p_cm": {"1": 4.43, "3": 14.39, "5": 16.22},
    "localized_fraction": {"1": 0.91, "3": 0.85, "5": 0.79},
    "plain_sigma_p_cm": 54.87,
}
"""Moore et al. 2004, simulation of 100 nodes with a 350 cm range."""

REFERENCE = {
    "sigma_p_cm": {"1": 4.7, "3": 13.9, "5": 19.2},
    "localized_fraction": {"1": 0.97, "3": 0.85, "5": 0.68},
}
"""An independent reimplementation (NumPy; mean degree about 17, the median over 30
networks after a three-node alignment)."""


@dataclass
class Moore2004Experiment(ExperimentConfig):
    """``experiment=moore2004`` (module doc)."""

    num_networks: int = rule(ge=1)
    num_nodes: int = rule(ge=4)
    side_cm: float = rule(gt=0)
    max_range_cm: float = rule(gt=0)
    noise_cm: list[float] = rule(gt=0, min_length=1)
    plain_noise_cm: float = rule(gt=0)
    d_min_sigmas: float = rule(gt=0)
    iterations: int = rule(ge=1)
    refine_iterations: int = rule(ge=0)


@functools.cache
def _localizer(iterations: int, refine_iterations: int):
    """One program per setting: the vmapped localization and its aligned errors."""

    def run(plans, truth):
        fix = network.localize_network(plans, iterations, refine_iterations)
        aligned = network.aligned_positions(fix.positions, truth, fix.localized)
        errors = network.aligned_errors(fix.positions, truth, fix.localized)
        return aligned, errors, fix.localized

    return jax.jit(jax.vmap(run))


def _networks(key, exp, noise_cm: float):
    """The study's networks at one noise level: numpy positions, ranges and pairs."""
    draw = functools.partial(
        sim.random_network,
        num_nodes=int(exp.num_nodes),
        side=float(exp.side_cm),
        max_range=float(exp.max_range_cm),
        noise_std=float(noise_cm),
    )
    nets = jax.vmap(draw)(jax.random.split(key, int(exp.num_networks)))
    return tuple(np.asarray(a) for a in nets)


def moore2004_experiment(cfg: DictConfig, out: Outputs) -> dict:
    exp = cfg.experiment
    key = jax.random.key(int(cfg.seed))
    conditions = {f"{s:g}": (float(s), float(exp.d_min_sigmas) * s) for s in exp.noise_cm}
    conditions["plain"] = (float(exp.plain_noise_cm), 0.0)
    localize = _localizer(int(exp.iterations), int(exp.refine_iterations))
    bar = progress_bar(len(conditions) * int(exp.num_networks), "moore2004", bool(cfg.progress))
    plans, truths, degree = [], [], None
    start = time.perf_counter()
    for name, (noise, d_min) in conditions.items():
        truth, distances, measured = _networks(key, exp, noise)
        degree = float(measured.sum(-1).mean())
        bar.set_postfix(condition=name)
        for d, m in zip(distances, measured, strict=True):
            plans.append(network.plan_network(d.astype(np.float64), m, d_min))
            bar.update(1)
        truths.append(truth)
    times = {"plan_s": time.perf_counter() - start}
    start = time.perf_counter()  # every condition in one call: one program
    results = jax.block_until_ready(localize(network.stack_plans(plans), np.concatenate(truths)))
    times["localize_s"] = time.perf_counter() - start
    summaries, panels = {}, {}
    for index, (name, (noise, _)) in enumerate(conditions.items()):
        rows = slice(index * int(exp.num_networks), (index + 1) * int(exp.num_networks))
        aligned, errors, localized = (np.asarray(r[rows]) for r in results)
        summaries[name] = metrics.network_error_summary(errors, localized)
        if noise == float(exp.plain_noise_cm):  # the figure's pair of conditions
            title = "without robust quads" if name == "plain" else "robust quads"
            panels[f"{title}, sigma_d = {noise:g} cm"] = (
                truths[index][0],
                aligned[0],
                localized[0],
            )
    bar.close()
    if len(panels) == 2:
        plotting.plot_network_fixes(out.path("moore2004.png"), panels)
    robust = [name for name in conditions if name != "plain"]
    return {
        "sigma_p_cm": {name: summaries[name]["sigma_p"] for name in robust},
        "localized_fraction": {name: summaries[name]["localized_fraction"] for name in robust},
        "plain_sigma_p_cm": summaries["plain"]["sigma_p"],
        "plain_localized_fraction": summaries["plain"]["localized_fraction"],
        "conditions": summaries,
        "mean_degree": degree,
        "num_networks": int(exp.num_networks),
        "paper": PAPER,
        "reference": REFERENCE,
        **times,
    }


register_experiment("moore2004", Moore2004Experiment, moore2004_experiment)
