"""jaxloc.calibration.fit_laser_at_poses / fit_field_at_poses and the records of
FitResult and BeamFits, against the fits and losses called by hand:

- ``fit_field_at_poses``: ``fit`` from the uncached, untempered start on
  ``pooled_measurement_nll`` (same parameters and losses), its start NLL evaluated
  directly, the NLL per beam over the mean mask count in NumPy;
- ``fit_laser_at_poses``: ``fit_beam_intrinsics`` by hand (same models), the beam NLLs
  of ``beam_nlls``, EM's finite history, and the field record of ``fit_field_at_poses``;
- ``FitResult.record`` and ``BeamFits.timings``: the fields they copy.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxloc import calibration, maps, sim
from jaxloc.sensors import BeamModel, LaserScan, LikelihoodFieldModel


@pytest.fixture(scope="module")
def logs():
    """Two short "logs" in a 10 x 4 m room: noisy scans at known poses, 31 beams."""
    grid = sim.corridor_grid(10.0, 4.0, 0.1)
    angles = jnp.linspace(-jnp.pi / 2, jnp.pi / 2, 31)
    out = []
    for index, count in enumerate((12, 8)):
        poses = jnp.stack(
            [jnp.linspace(1.0, 9.0, count), jnp.full(count, 1.5 + index), jnp.zeros(count)], 1
        )
        noise = 0.05 * jax.random.normal(jax.random.key(index), (count, 31))
        ranges = maps.raycast(grid, poses, angles, 8.0) + noise
        mask = (ranges < 8.0) & (jnp.arange(31) % (2 + index) != 0)[None, :]  # per log
        out.append((LaserScan(ranges, jnp.broadcast_to(angles, ranges.shape), mask), poses, grid))
    return out


@pytest.mark.slow
def test_fit_field_at_poses_is_fit_from_the_untempered_start(logs):
    field = LikelihoodFieldModel.create(sigma=0.3, max_range=8.0, temperature=0.4)
    result, record = calibration.fit_field_at_poses(field, logs, optax.adam(0.02), 15)
    start = calibration.uncached(field).replace(temperature=1.0)
    by_hand = calibration.fit(start, calibration.pooled_measurement_nll, logs, optax.adam(0.02), 15)
    np.testing.assert_array_equal(result.losses, by_hand.losses)
    assert float(result.params.sigma) == float(by_hand.params.sigma)
    assert float(result.params.temperature) == 1.0
    start_nll = float(calibration.pooled_measurement_nll(start, logs))
    assert record["start_nll_per_scan"] == pytest.approx(start_nll, rel=1e-6)
    assert record["start_nll_per_scan"] == pytest.approx(float(result.losses[0]), rel=1e-6)
    beams = np.mean([np.asarray(s.mask).sum() / s.mask.shape[0] for s, _, _ in logs])
    assert record["final_nll_per_scan"] == float(result.final_loss)
    assert record["final_nll_per_beam"] == pytest.approx(result.final_loss / beams, rel=1e-6)
    assert record["final_nll_per_scan"] < record["start_nll_per_scan"]
    assert (record["iterations"], record["skipped_steps"]) == (15, 0)


@pytest.mark.slow
def test_fit_laser_at_poses_is_both_fits_by_hand(logs):
    start = BeamModel.create(max_range=8.0)
    beam_data = calibration.beam_training_data(start, logs)
    field = LikelihoodFieldModel.create(sigma=0.3, max_range=8.0)
    fits = calibration.fit_laser_at_poses(
        start, beam_data, field, logs, optax.adam(0.05), 20, em_iterations=6, em_tol=0.0
    )
    by_hand = calibration.fit_beam_intrinsics(
        start, beam_data, optax.adam(0.05), 20, em_iterations=6, em_tol=0.0
    )
    np.testing.assert_array_equal(fits.beam.gd.losses, by_hand.gd.losses)
    assert calibration.beam_parameters(fits.beam.em.model) == calibration.beam_parameters(
        by_hand.em.model
    )
    record = fits.record
    nll = calibration.beam_nlls({"start": start, "em": by_hand.em.model}, beam_data)
    assert (record["start_nll"], record["em_final_nll"]) == (nll["start"], nll["em"])
    assert record["gd_final_nll"] == float(fits.beam.gd.final_loss)
    assert record["gd_beats_em"] == (record["gd_final_nll"] <= record["em_final_nll"])
    assert len(record["em_nll_history"]) == record["em_iterations"] == 6
    assert record["em_nll_history"][-1] == pytest.approx(record["em_final_nll"], rel=1e-5)
    assert record["gd_iterations"] == 20 and record["gd_skipped_steps"] == 0
    _, field_record = calibration.fit_field_at_poses(field, logs, optax.adam(0.05), 20)
    times = ("wall_time_s", "compile_time_s")
    drop = lambda r: {k: v for k, v in r.items() if k not in times}  # noqa: E731
    assert drop(record["gd_likelihood_field"]) == drop(field_record)
    assert float(fits.field.params.temperature) == 1.0


@pytest.mark.slow
def test_records_copy_the_fit_results(logs):
    field = LikelihoodFieldModel.create(sigma=0.3, max_range=8.0)
    start = calibration.uncached(field)
    result = calibration.fit(start, calibration.pooled_measurement_nll, logs, optax.adam(0.02), 5)
    assert result.record() == {
        "start_loss": float(result.losses[0]),
        "final_loss": float(result.final_loss),
        "loss_history": [float(v) for v in result.losses],
        "wall_time_s": result.wall_time_s,
        "compile_time_s": result.compile_time_s,
        "skipped_steps": result.skipped,
    }
    assert len(result.record()["loss_history"]) == 5
    beam = BeamModel.create(max_range=8.0)
    data = calibration.beam_training_data(beam, logs)
    fits = calibration.fit_beam_intrinsics(
        beam, data, optax.adam(0.05), 7, em_iterations=3, em_tol=0.0
    )
    assert fits.timings() == {
        "em_iterations": int(fits.em.iterations),
        "em_wall_time_s": fits.em_wall_time_s,
        "em_compile_time_s": fits.em_compile_time_s,
        "gd_iterations": 7,
        "gd_wall_time_s": fits.gd.wall_time_s,
        "gd_compile_time_s": fits.gd.compile_time_s,
    }
