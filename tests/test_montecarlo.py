"""experiment=montecarlo: device-count invariance of the sharded batch, the end-to-end
run through hydra, config errors, and jaxloc.sharding."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import montecarlo as mc
from experiments.config import ConfigError, compose_config
from jaxloc import sharding

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))

# A tiny study: 2 x 2 rooms at 0.1 m, 64 particles, 12 steps in chunks of 5 (the last
# chunk padded), 15 of 31 simulated beams.
TINY = [
    "experiment=montecarlo",
    "num_particles=64",
    "max_beams=15",
    "experiment.num_beams=31",
    "experiment.steps=12",
    "chunk_size=5",
    "experiment.world.rooms_per_side=2",
    "experiment.world.resolution=0.1",
    "progress=false",
]

# Only the sharding helpers, on 4 forced host devices (a fresh process: the device
# count is fixed when JAX starts).
SHARDING_CHILD = """
import json
import jax, numpy as np
from jaxloc import sharding
try:
    sharding.shard_batch(np.zeros((6, 2), np.float32))
    indivisible = "accepted"
except ValueError as error:
    indivisible = str(error)
padded = sharding.shard_batch({"x": np.arange(6.0), "k": jax.random.split(jax.random.key(0), 6)},
                              pad=True)
print("RESULT " + json.dumps({
    "devices": len(jax.devices()),
    "indivisible": indivisible,
    "padded_shape": list(padded["x"].shape),
    "padded_devices": len(padded["x"].sharding.device_set),
    "key_devices": len(padded["k"].sharding.device_set),
    "tail": padded["x"][-2:].tolist(),
}))
"""


def _env(devices: int) -> dict:
    env = dict(os.environ)
    env["JAX_PLATFORMS"] = "cpu"
    env["JAX_NUMPY_RANK_PROMOTION"] = "raise"  # as tests/conftest.py sets in-process
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _finish(process, timeout=300) -> str:
    stdout, stderr = process.communicate(timeout=timeout)
    assert process.returncode == 0, stderr[-3000:]
    return stdout


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """The tiny study (6 runs) through the command line, on 4 and on 1 CPU devices at
    once; on 4 devices the batch is padded to 8 (2 per device), on 1 it is not.
    Returns ``{devices: run folder}``."""
    root = tmp_path_factory.mktemp("montecarlo")
    processes = {}
    for devices in (4, 1):
        command = [
            sys.executable,
            "-m",
            "experiments.run",
            *TINY,
            "runs=6",
            "seed=3",
            f"hydra.run.dir={root / f'devices{devices}'}",
        ]
        processes[devices] = subprocess.Popen(
            command,
            cwd=ROOT,
            env=_env(devices),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
    for process in processes.values():
        _finish(process)
    return {devices: root / f"devices{devices}" for devices in processes}


@pytest.mark.slow
def test_results_do_not_depend_on_the_device_count(study):
    four, one = (json.load(open(study[d] / "metrics.json")) for d in (4, 1))
    assert four["num_devices"] == 4 and four["sharded_devices"] == 4
    assert one["num_devices"] == 1 and one["sharded_devices"] == 1
    # Bitwise-equal final particle sets of every run (a SHA-256 over all of them).
    assert four["final_particles_sha256"] == one["final_particles_sha256"]
    for key in ("success_rate", "success_rate_ci95", "median_steps_to_converge"):
        assert four[key] == one[key], key
    a, b = np.load(study[4] / "runs.npz"), np.load(study[1] / "runs.npz")
    assert a["estimates"].shape == (6, 12, 3)
    # The simulation, the filter's injections and the outcomes are bitwise identical ...
    for name in ("truth", "injected", "start_index", "direction", "steps_to_converge", "success"):
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    # ... the reported estimates up to the summation order of a reduction (a few ulp).
    np.testing.assert_allclose(a["estimates"], b["estimates"], rtol=0, atol=1e-5)
    assert np.isfinite(a["estimates"]).all()
    # The runs really are different runs.
    assert len({tuple(t[0]) for t in a["truth"]}) == 6


@pytest.mark.slow
def test_montecarlo_experiment_end_to_end(study):
    run_dir = study[1]
    files = set(os.listdir(run_dir))
    assert {"metrics.json", "config.yaml", "runs.npz", "convergence_hist.png"} <= files
    assert "final_error_cdf.png" in files
    assert not [f for f in files if f.startswith(".staging")]
    metrics = json.load(open(run_dir / "metrics.json"))
    assert {
        "runs",
        "success_rate",
        "success_rate_ci95",
        "median_steps_to_converge",
        "wall_time_s",
        "compile_time_s",
        "total_time_s",
    } <= set(metrics)
    assert metrics["runs"] == 6 and metrics["steps"] == 12 and metrics["seed"] == 3
    assert metrics["experiment"] == "montecarlo"
    low, high = metrics["success_rate_ci95"]
    assert 0.0 <= low <= metrics["success_rate"] <= high <= 1.0
    per_run = np.load(run_dir / "runs.npz")
    steps = per_run["steps_to_converge"]
    assert steps.shape == (6,)
    assert metrics["success_rate"] == pytest.approx(np.mean(steps >= 0))
    if (steps >= 0).any():
        assert metrics["median_steps_to_converge"] == pytest.approx(np.median(steps[steps >= 0]))
    else:
        assert metrics["median_steps_to_converge"] is None
    assert np.isfinite(per_run["final_position_error_m"]).all()


def test_shard_batch_on_four_devices():
    process = subprocess.Popen(
        [sys.executable, "-c", SHARDING_CHILD],
        cwd=ROOT,
        env=_env(4),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    line = [ln for ln in _finish(process, 120).splitlines() if ln.startswith("RESULT ")][-1]
    info = json.loads(line[len("RESULT ") :])
    assert info["devices"] == 4
    assert "num_items=6 is not divisible by the 4 local devices" in info["indivisible"]
    assert info["padded_shape"] == [8]
    assert info["padded_devices"] == 4 and info["key_devices"] == 4
    assert info["tail"] == [5.0, 5.0]


@pytest.mark.parametrize(
    "override, message",
    [
        ("runs=0", "runs must be >= 1, got 0"),
        ("runs=-3", "runs must be >= 1, got -3"),
        ("runs=2.5", "runs must be an integer, got 2.5"),
        ("runs=many", "runs must be an integer, got 'many'"),
        ("experiment.steps=0", "experiment.steps must be >= 1, got 0"),
        ("experiment.dt=0", "experiment.dt must be > 0, got 0.0"),
        ("experiment.success.position_m=-1", "experiment.success.position_m must be > 0, got -1.0"),
        ("experiment.success.heading_deg=0", "experiment.success.heading_deg must be > 0, got 0.0"),
        ("+stray=1", "unknown top-level key 'stray' for experiment 'montecarlo'"),
    ],
)
def test_bad_values_raise_one_line(override, message):
    with pytest.raises(ConfigError) as info:
        compose_config(["experiment=montecarlo", override])
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


@pytest.mark.slow
def test_bad_models_raise_one_line(tmp_path):
    from experiments.common import Outputs

    cfg = compose_config([*TINY, "runs=2", "experiment.true_motion_alphas=[0.1,0.1,-0.1,0.1]"])
    out = Outputs(str(tmp_path))
    with pytest.raises(ConfigError) as info:
        mc.montecarlo_experiment(cfg, out)
    assert str(info.value) == (
        "experiment.true_motion_alphas: odometry alpha3 must be a positive number, got -0.1"
    )
    out.discard()


@pytest.mark.slow
def test_runs_zero_from_the_command_line_is_one_line(tmp_path):
    process = subprocess.run(
        [
            sys.executable,
            "-m",
            "experiments.run",
            "experiment=montecarlo",
            "runs=0",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
        cwd=ROOT,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert process.returncode != 0
    errors = [ln for ln in process.stderr.splitlines() if ln.startswith("jaxloc: error:")]
    assert errors == ["jaxloc: error: runs must be >= 1, got 0"]
    assert not os.path.exists(tmp_path / "run" / "metrics.json")


def test_shard_batch_on_the_local_devices():
    tree = {"x": jnp.arange(12.0).reshape(4, 3), "k": jax.random.split(jax.random.key(0), 4)}
    placed = sharding.shard_batch(tree)
    assert placed["x"].sharding == sharding.batch_sharding(4)
    np.testing.assert_array_equal(placed["x"], tree["x"])
    assert sharding.padded_size(5) % sharding.device_count() == 0
    padded = sharding.pad_batch(jnp.arange(3.0), 5)
    np.testing.assert_array_equal(padded, [0.0, 1.0, 2.0, 2.0, 2.0])
    with pytest.raises(ValueError, match="leading batch axis"):
        sharding.shard_batch({"a": jnp.zeros(3), "b": jnp.zeros(4)})
    with pytest.raises(ValueError, match="num_items"):
        sharding.batch_sharding(0)
