"""``experiment=moore2004``: a small study end to end (its numbers against the library's
calls on one network), and its config errors."""

import json
import os

import jax
import numpy as np
import pytest

from experiments.config import ConfigError, compose_config
from experiments.run import run_experiment
from jaxloc import sim
from jaxloc.solvers import network

SMALL = [
    "experiment=moore2004",
    "experiment.num_networks=1",
    "experiment.num_nodes=30",
    "experiment.side_cm=700",
    "experiment.noise_cm=[1,5]",
]


@pytest.mark.slow
def test_a_small_study_writes_metrics_and_the_figure(tmp_path):
    cfg = compose_config(SMALL)
    result = run_experiment(cfg, str(tmp_path))
    assert {"metrics.json", "moore2004.png"} <= set(os.listdir(tmp_path))
    metrics = json.load(open(tmp_path / "metrics.json"))
    assert metrics == json.loads(json.dumps(result))
    assert set(metrics["sigma_p_cm"]) == set(metrics["localized_fraction"]) == {"1", "5"}
    assert set(metrics["conditions"]) == {"1", "5", "plain"}
    # The 5 cm numbers are the library's: the same network, planned and localized alone.
    keys = jax.random.split(jax.random.key(cfg.seed), 1)
    sigmas, fractions = [], []
    for key in keys:
        net = sim.random_network(key, 30, side=700.0, max_range=350.0, noise_std=5.0)
        plan = network.plan_network(
            np.asarray(net.distances, np.float64), np.asarray(net.measured), d_min=15.0
        )
        fix = jax.jit(network.localize_network)(plan)
        errors = np.asarray(network.aligned_errors(fix.positions, net.positions, fix.localized))
        done = np.asarray(fix.localized)
        sigmas.append(np.sqrt(np.mean(errors[done] ** 2)))
        fractions.append(done.mean())
    np.testing.assert_allclose(metrics["sigma_p_cm"]["5"], np.mean(sigmas), rtol=1e-3)
    np.testing.assert_allclose(metrics["localized_fraction"]["5"], np.mean(fractions))
    assert metrics["plain_localized_fraction"] >= metrics["localized_fraction"]["5"]


@pytest.mark.parametrize(
    "override, message",
    [
        ("experiment.num_networks=0", "experiment.num_networks must be"),
        ("experiment.noise_cm=[]", "experiment.noise_cm"),
        ("experiment.noise_cm=[0]", "experiment.noise_cm"),
        ("experiment.d_min_sigmas=-1", "experiment.d_min_sigmas must be"),
        ("experiment.refine_iterations=-1", "experiment.refine_iterations must be"),
    ],
)
def test_bad_config_names_the_key(override, message):
    with pytest.raises(ConfigError, match=message):
        compose_config([*SMALL, override])
