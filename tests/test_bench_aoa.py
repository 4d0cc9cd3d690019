"""Smoke test of experiments/bench/aoa.py at its quick size: the result structure (each
median, throughput and ratio recomputed from the times it reports, the table showing
them), and its NumPy baselines computing the same normalised spectra as the JAX functions
it times (no assertion on how fast anything is)."""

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


def _check_timing(entry, repetitions, work):
    """The entry's medians, throughputs and ratio are those of the times it lists."""
    assert len(entry["jax_times_s"]) == len(entry["numpy_times_s"]) == repetitions
    jax_s, numpy_s = np.median(entry["jax_times_s"]), np.median(entry["numpy_times_s"])
    assert entry["jax_median_s"] == jax_s and entry["numpy_median_s"] == numpy_s
    assert entry["jax_throughput"] == pytest.approx(work / jax_s, rel=1e-12)
    assert entry["numpy_throughput"] == pytest.approx(work / numpy_s, rel=1e-12)
    assert entry["ratio_numpy_over_jax"] == pytest.approx(numpy_s / jax_s, rel=1e-12)


def _check_row(row, entry):
    """A table row shows the entry's throughputs (3 significant digits) and ratio."""
    assert float(row["JAX"]) == pytest.approx(entry["jax_throughput"], rel=5e-3)
    assert float(row["NumPy"]) == pytest.approx(entry["numpy_throughput"], rel=5e-3)
    ratio = row["NumPy time / JAX time"]
    assert ratio.endswith("x") and float(ratio[:-1]) == pytest.approx(
        entry["ratio_numpy_over_jax"], abs=0.005
    )


def test_quick_run_structure(quick_results, markdown_rows):
    r = quick_results
    assert r["mode"] == "quick"
    assert r["sizes"] == dataclasses.asdict(bench.QUICK)
    json.dumps(r)  # serialisable as a JSON report
    reps = bench.QUICK.repetitions
    q = bench.QUICK
    sar = r["sar"]
    assert sar["work_per_call"] == q.access_points * q.snapshots * q.azimuths
    assert set(sar["jax"]) == {"vmap", f"map_chunk{bench.QUICK.chunk}", "loop"}
    for entry in [*sar["jax"].values(), sar["numpy_complex_exp"]]:
        _check_timing(entry, reps, sar["work_per_call"])
    best = min(sar["jax"], key=lambda name: sar["jax"][name]["jax_median_s"])
    assert sar["best_jax_variant"] == best
    assert sar["ratio_numpy_over_best_jax"] == sar["jax"][best]["ratio_numpy_over_jax"]
    bartlett = r["bartlett"]
    assert bartlett["work_per_call"] == q.access_points * q.packets * q.azimuths
    assert set(bartlett["jax"]) == {"vmap", "loop"}
    for entry in [*bartlett["jax"].values(), bartlett["numpy_beams"]]:
        _check_timing(entry, reps, bartlett["work_per_call"])
    assert r["music"]["work_per_call"] == q.access_points
    _check_timing(r["music"], reps, q.access_points)
    # The table shows each entry's numbers, in this order.
    rows = markdown_rows(bench.format_aoa_table(r))
    entries = [
        *sar["jax"].values(),
        sar["numpy_complex_exp"],
        *bartlett["jax"].values(),
        bartlett["numpy_beams"],
        r["music"],
    ]
    assert len(rows) == len(entries) == 8
    for row, entry in zip(rows, entries, strict=True):
        _check_row(row, entry)
    assert [row["benchmark"].split(",")[0] for row in rows] == ["SAR"] * 4 + ["Bartlett"] * 3 + [
        "MUSIC (K=1)"
    ]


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
