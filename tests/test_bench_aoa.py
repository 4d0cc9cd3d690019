"""Smoke test of experiments/bench/aoa.py at its quick size: the result structure, and its
NumPy baselines computing the same normalised spectra as the JAX functions it times (no
timing assertions)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from experiments.bench import aoa as bench
from experiments.bench import baselines


@pytest.fixture(scope="module")
def quick_results():
    return bench.run_aoa_benchmarks(quick=True, say=lambda text: None)


def _check_timing(entry, repetitions):
    assert len(entry["jax_times_s"]) == len(entry["numpy_times_s"]) == repetitions
    assert entry["jax_throughput"] > 0 and entry["numpy_throughput"] > 0
    assert entry["ratio_numpy_over_jax"] == pytest.approx(
        entry["numpy_median_s"] / entry["jax_median_s"]
    )


def test_quick_run_structure(quick_results):
    r = quick_results
    assert r["mode"] == "quick"
    assert r["sizes"] == dataclasses.asdict(bench.QUICK)
    json.dumps(r)  # serialisable as a JSON report
    reps = bench.QUICK.repetitions
    sar = r["sar"]
    assert set(sar["jax"]) == {"vmap", f"map_chunk{bench.QUICK.chunk}", "loop"}
    for entry in [*sar["jax"].values(), sar["numpy_complex_exp"]]:
        _check_timing(entry, reps)
    assert sar["best_jax_variant"] in sar["jax"]
    q = bench.QUICK
    assert sar["work_per_call"] == q.access_points * q.snapshots * q.azimuths
    bartlett = r["bartlett"]
    assert set(bartlett["jax"]) == {"vmap", "loop"}
    for entry in [*bartlett["jax"].values(), bartlett["numpy_beams"]]:
        _check_timing(entry, reps)
    assert bartlett["work_per_call"] == q.access_points * q.packets * q.azimuths
    _check_timing(r["music"], reps)
    table = bench.format_aoa_table(r)
    header = table.splitlines()[0]
    assert header.startswith("| benchmark |") and header.endswith("| NumPy time / JAX time |")
    assert table.count("\n| SAR, ") == 4 and table.count("\n| Bartlett, ") == 3
    assert "\n| MUSIC" in table


def test_quick_run_spectra_agree(quick_results):
    r = quick_results
    assert r["agree"] == {"sar": True, "bartlett": True, "music": True}
    differences = [
        *r["sar"]["max_abs_difference_vs_jax_vmap"].values(),
        *r["bartlett"]["max_abs_difference_vs_jax_vmap"].values(),
        *r["music"]["max_abs_difference"].values(),
    ]
    assert len(differences) == 4 + 3 + 1
    assert all(0 <= d < bench.TOLERANCE for d in differences)
    for name in ("sar", "bartlett", "music"):
        assert r[name]["true_azimuth_recovered_fraction"] == 1.0


def test_numpy_baselines_match_jax_at_tiny_size():
    sizes = bench.AoaSizes(access_points=3, snapshots=40, azimuths=90, packets=20)
    channels, orientations, _ = bench.sar_inputs(sizes, seed=5)
    azimuths = bench.azimuth_grid(sizes)
    expected = np.asarray(bench.jax_sar_fn()(channels, orientations, azimuths))
    radius, wavelength = bench.SAR_RADIUS, bench.WAVELENGTH
    np.testing.assert_allclose(
        baselines.np_sar(channels, orientations, radius, wavelength, azimuths), expected, atol=1e-5
    )
    np.testing.assert_allclose(
        baselines.np_sar_complex_exp(channels, orientations, radius, wavelength, azimuths),
        expected,
        atol=1e-5,
    )
    snapshots, positions, _ = bench.array_inputs(sizes, seed=6)
    bartlett = np.asarray(bench.jax_bartlett_fn()(snapshots, positions, azimuths))
    np.testing.assert_allclose(
        baselines.np_bartlett_beams(snapshots, positions, wavelength, azimuths),
        bartlett,
        atol=1e-5,
    )
    np.testing.assert_allclose(
        baselines.np_bartlett_covariance(snapshots, positions, wavelength, azimuths),
        bartlett,
        atol=1e-5,
    )
    music = np.asarray(bench.jax_music_fn(1)(snapshots, positions, azimuths))
    np.testing.assert_allclose(
        baselines.np_music(snapshots, positions, wavelength, azimuths, 1), music, atol=1e-4
    )
