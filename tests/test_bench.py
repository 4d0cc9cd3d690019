"""Smoke test of the benchmark harness and its laser area (experiments/bench/): at tiny
sizes, the NumPy baselines and the JAX functions the ``mcl`` area times compute the same
numbers, and the harness writes its JSON and markdown reports, the markdown showing the
JSON's numbers (no assertion on how fast anything is)."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.bench import baselines, harness, intel, mcl
from jaxloc import maps
from jaxloc.filters import resampling
from jaxloc.sensors import BeamModel, LikelihoodFieldModel


@pytest.fixture(scope="module")
def inputs(data_dir):
    return intel.load_inputs()


@pytest.mark.slow
def test_bench_baselines_match_jax(inputs, tmp_path):
    grid, log = inputs
    g = baselines.GridArrays.from_grid(grid)
    index = 300

    # 1. Likelihood field: same log-likelihoods.
    lf = LikelihoodFieldModel.create(max_range=30.0)
    scan = intel.scan_of(log, index, 180, lf.max_range, keep_no_return=False)
    particles = intel.particles_around(log.poses[index], 64, seed=1)
    ranges, angles, mask = intel.scan_to_numpy(scan)
    expected = np.asarray(jax.jit(lf.log_likelihood)(scan, jnp.asarray(particles), grid))
    actual = baselines.np_likelihood_field(
        baselines.LFParams.from_model(lf), g, ranges, angles, mask, particles
    )
    assert actual.dtype == np.float32
    np.testing.assert_allclose(actual, expected, rtol=1e-4, atol=1e-2)

    # 2. Ray casting: within one cell of maps.raycast; beam log-likelihood on equal ranges.
    beam = BeamModel.create(max_range=30.0, raycaster="exact")
    bscan = intel.scan_of(log, index, 60, beam.max_range, keep_no_return=True)
    branges, bangles, bmask = intel.scan_to_numpy(bscan)
    bparticles = intel.particles_around(log.poses[index], 32, seed=2)
    cast = jax.jit(maps.raycast, static_argnums=3)
    jax_ranges = np.asarray(cast(grid, jnp.asarray(bparticles), jnp.asarray(bangles), 30.0))
    np_ranges = baselines.np_raycast(g, bparticles, bangles, 30.0)
    assert np.all(np.abs(np_ranges - jax_ranges) <= grid.resolution + 1e-4)
    assert np.mean(np.abs(np_ranges - jax_ranges) < 1e-4) > 0.99
    assert np.mean(jax_ranges < 30.0) > 0.5  # the scan pose sees walls
    params = baselines.BeamParams.from_model(beam)
    expected = np.asarray(jax.jit(beam.log_likelihood)(bscan, jnp.asarray(bparticles), grid))
    on_jax_ranges = baselines.np_beam_log_likelihood(
        params, g, branges, bangles, bmask, bparticles, z_star=jax_ranges
    )
    np.testing.assert_allclose(on_jax_ranges, expected, rtol=1e-4, atol=1e-2)
    same = np.all(np.abs(np_ranges - jax_ranges) < 1e-4, axis=1)
    full = baselines.np_beam_log_likelihood(params, g, branges, bangles, bmask, bparticles)
    np.testing.assert_allclose(full[same], expected[same], rtol=1e-4, atol=1e-2)

    # 4. Systematic resampling: same ancestors for the same uniform.
    rng = np.random.default_rng(0)
    log_weights = (rng.standard_normal(1000) * 3.0).astype(np.float32)
    log_weights[::7] = -np.inf
    key = jax.random.key(3)
    uniform = float(jax.random.uniform(key, (), jnp.float32))
    jax_ancestors = np.asarray(resampling.systematic(key, jnp.asarray(log_weights), 1000))
    np_ancestors = baselines.np_systematic(log_weights, 1000, uniform)
    np.testing.assert_array_equal(np_ancestors, jax_ancestors)

    # 3. MCL: the NumPy filter fed the JAX filter's own draws follows the same particles.
    sizes = intel.Sizes(mcl_particles=200, mcl_beams=60, mcl_steps=6)
    motion, lf, controls, scans, init = intel.mcl_inputs(log, sizes)
    pf = mcl.jax_mcl_filter(motion, lf)
    key = jax.random.key(11)
    state = pf.init(key, jnp.asarray(init))
    final, infos = jax.jit(mcl.jax_mcl_run_fn(pf))(key, state, controls, scans, grid)
    randomness = mcl.jax_step_randomness(key, sizes.mcl_steps, sizes.mcl_particles)
    np_particles, np_means, np_ess = baselines.np_mcl_run(
        baselines.MotionParams.from_model(motion),
        baselines.LFParams.from_model(lf),
        g,
        init,
        np.asarray(controls),
        tuple(np.asarray(a) for a in (scans.ranges, scans.beam_angles, scans.mask)),
        randomness=randomness,
    )
    assert bool(np.all(np.asarray(infos.resampled)))
    np.testing.assert_allclose(np_means, np.asarray(infos.mean), atol=1e-3)
    np.testing.assert_allclose(np_ess, np.asarray(infos.ess), rtol=1e-3)
    np.testing.assert_allclose(np_particles, np.asarray(final.particles), atol=1e-3)


def test_bench_report_helpers(tmp_path, markdown_rows):
    result = mcl._result("mcl_step", 1e-3, 1e-2, 100, "x/s", 0.5, {}, [1e-3], [1e-2])
    assert result["ratio"] == pytest.approx(10.0) and result["met"]  # the target is 10x
    assert result["throughput"] == {"jax": pytest.approx(1e5), "numpy": pytest.approx(1e4),
                                    "unit": "x/s"}  # fmt: skip
    slower = mcl._result("beam_raycast", 2e-3, 8e-3, 100, "x/s", 0.25, {}, [2e-3], [8e-3])
    assert slower["ratio"] == pytest.approx(4.0) and not slower["met"]  # the target is 5x
    rows = markdown_rows(mcl.format_table({"mcl_step": result, "beam_raycast": slower}))
    assert rows == [
        {"benchmark": "mcl_step", "JAX": "1.000 ms", "NumPy": "10.000 ms", "NumPy / JAX": "10.00x",
         "JAX throughput": "1e+05 x/s", "target": ">= 10x NumPy", "met": "yes",
         "compile": "0.50 s"},
        {"benchmark": "beam_raycast", "JAX": "2.000 ms", "NumPy": "8.000 ms",
         "NumPy / JAX": "4.00x", "JAX throughput": "5e+04 x/s", "target": ">= 5x NumPy",
         "met": "no", "compile": "0.25 s"},
    ]  # fmt: skip
    path = tmp_path / "bench.json"
    harness.write_json(str(path), {"benchmarks": {"mcl_step": result}})
    assert json.loads(path.read_text())["benchmarks"]["mcl_step"]["met"] is True
    assert [p.name for p in tmp_path.iterdir()] == ["bench.json"]


def test_markdown_table_and_registry():
    table = harness.markdown_table(["name", "value"], [["a", "1"]], "lr")
    assert table.splitlines() == ["| name | value |", "|---|---:|", "| a | 1 |"]
    with pytest.raises(ValueError, match="align"):
        harness.markdown_table(["name"], [], "c")
    with pytest.raises(ValueError, match="cells"):
        harness.markdown_table(["name"], [["a", "b"]], "l")
    assert harness.registered()["mcl"].run is mcl.run
    with pytest.raises(ValueError, match="registered already"):
        harness.register("mcl", "again", mcl.run, mcl.tables)


def test_main_writes_json_and_markdown(tmp_path, markdown_rows):
    from experiments.bench.__main__ import main

    json_path, markdown_path = tmp_path / "out" / "bench.json", tmp_path / "bench.md"
    argv = ["--quick", "--only", "texture", "--output", str(json_path)]
    payload = main([*argv, "--markdown", str(markdown_path)])
    report = json.loads(json_path.read_text())
    assert report == json.loads(json.dumps(payload))
    assert set(report) == {"mode", "texture", "machine", "dtype", "wall_time_s"}
    assert report["mode"] == "quick" and report["texture"]["energies_agree"]
    machine = report["machine"]
    assert machine["cpu_count"] >= 1 and machine["date"] and machine["cpu_model"]
    assert len(machine["load_average_at_start"]) == 3
    # The markdown shows the JSON's numbers: the date, and the texture table's rates.
    text = markdown_path.read_text()
    assert machine["date"] in text
    texture = report["texture"]
    rows = markdown_rows(text[text.index("| benchmark |") :])
    assert [float(row["JAX pairs/s"]) for row in rows] == [
        round(texture["jax_pairs_per_s"]),
        round(texture["jax_map_pairs_per_s"]),
    ]
    assert [float(row["NumPy time / JAX time"].rstrip("x")) for row in rows] == [
        round(texture["ratio_numpy_over_jax"], 2),
        round(texture["ratio_numpy_over_jax_map"], 2),
    ]
