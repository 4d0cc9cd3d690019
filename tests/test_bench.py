"""Smoke test of experiments/bench.py: at tiny sizes, its NumPy baselines and the JAX
functions it times compute the same numbers (no timing assertions)."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import bench
from jaxloc import maps
from jaxloc.filters import resampling
from jaxloc.sensors import BeamModel, LikelihoodFieldModel


@pytest.fixture(scope="module")
def inputs(data_dir):
    return bench.load_inputs()


def test_bench_baselines_match_jax(inputs, tmp_path):
    grid, log = inputs
    g = bench.GridArrays.from_grid(grid)
    index = 300

    # 1. Likelihood field: same log-likelihoods.
    lf = LikelihoodFieldModel.create(max_range=30.0)
    scan = bench.scan_of(log, index, 180, lf.max_range, keep_no_return=False)
    particles = bench.particles_around(log.poses[index], 64, seed=1)
    ranges, angles, mask = bench.scan_to_numpy(scan)
    expected = np.asarray(jax.jit(lf.log_likelihood)(scan, jnp.asarray(particles), grid))
    actual = bench.np_likelihood_field(
        bench.LFParams.from_model(lf), g, ranges, angles, mask, particles
    )
    assert actual.dtype == np.float32
    np.testing.assert_allclose(actual, expected, rtol=1e-4, atol=1e-2)

    # 2. Ray casting: within one cell of maps.raycast; beam log-likelihood on equal ranges.
    beam = BeamModel.create(max_range=30.0, raycaster="exact")
    bscan = bench.scan_of(log, index, 60, beam.max_range, keep_no_return=True)
    branges, bangles, bmask = bench.scan_to_numpy(bscan)
    bparticles = bench.particles_around(log.poses[index], 32, seed=2)
    cast = jax.jit(maps.raycast, static_argnums=3)
    jax_ranges = np.asarray(cast(grid, jnp.asarray(bparticles), jnp.asarray(bangles), 30.0))
    np_ranges = bench.np_raycast(g, bparticles, bangles, 30.0)
    assert np.all(np.abs(np_ranges - jax_ranges) <= grid.resolution + 1e-4)
    assert np.mean(np.abs(np_ranges - jax_ranges) < 1e-4) > 0.99
    assert np.mean(jax_ranges < 30.0) > 0.5  # the scan pose sees walls
    params = bench.BeamParams.from_model(beam)
    expected = np.asarray(jax.jit(beam.log_likelihood)(bscan, jnp.asarray(bparticles), grid))
    on_jax_ranges = bench.np_beam_log_likelihood(
        params, g, branges, bangles, bmask, bparticles, z_star=jax_ranges
    )
    np.testing.assert_allclose(on_jax_ranges, expected, rtol=1e-4, atol=1e-2)
    same = np.all(np.abs(np_ranges - jax_ranges) < 1e-4, axis=1)
    full = bench.np_beam_log_likelihood(params, g, branges, bangles, bmask, bparticles)
    np.testing.assert_allclose(full[same], expected[same], rtol=1e-4, atol=1e-2)

    # 4. Systematic resampling: same ancestors for the same uniform.
    rng = np.random.default_rng(0)
    log_weights = (rng.standard_normal(1000) * 3.0).astype(np.float32)
    log_weights[::7] = -np.inf
    key = jax.random.key(3)
    uniform = float(jax.random.uniform(key, (), jnp.float32))
    jax_ancestors = np.asarray(resampling.systematic(key, jnp.asarray(log_weights), 1000))
    np_ancestors = bench.np_systematic(log_weights, 1000, uniform)
    np.testing.assert_array_equal(np_ancestors, jax_ancestors)

    # 3. MCL: the NumPy filter fed the JAX filter's own draws follows the same particles.
    sizes = bench.Sizes(mcl_particles=200, mcl_beams=60, mcl_steps=6)
    motion, lf, controls, scans, init = bench._mcl_inputs(grid, log, sizes)
    pf = bench.jax_mcl_filter(motion, lf)
    key = jax.random.key(11)
    state = pf.init(key, jnp.asarray(init))
    final, infos = jax.jit(bench.jax_mcl_run_fn(pf))(key, state, controls, scans, grid)
    randomness = bench.jax_step_randomness(key, sizes.mcl_steps, sizes.mcl_particles)
    np_particles, np_means, np_ess = bench.np_mcl_run(
        bench.MotionParams.from_model(motion),
        bench.LFParams.from_model(lf),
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


def test_bench_report_helpers(tmp_path):
    result = bench._result("mcl_step", 1e-3, 1e-2, 100, "x/s", 0.5, {}, [1e-3], [1e-2])
    assert result["ratio"] == pytest.approx(10.0) and result["met"]
    table = bench.format_table({"mcl_step": result})
    assert "mcl_step" in table and "yes" in table
    path = tmp_path / "bench.json"
    bench.write_json(str(path), {"benchmarks": {"mcl_step": result}})
    assert json.loads(path.read_text())["benchmarks"]["mcl_step"]["met"] is True
    assert [p.name for p in tmp_path.iterdir()] == ["bench.json"]
