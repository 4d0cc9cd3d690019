"""Calibrating a twisted device's antenna pair on simulated twists with known AoA.

The calibration study of Kumar, Gil, Katabi, Rus, "Ubicarse" (MobiCom 2014): the SAR
pair's separation and antenna 2's hardware phase offset are learned by Adam on the
coherent matched-filter loss of :mod:`jaxloc.calibration.antenna_pair`, from twists of a
simulated :class:`~jaxloc.sim.TwistScene` (no gyroscope drift, true AoAs known:
:func:`jaxloc.sim.twist_trials.calibration_twists`), and judged on other, held-out
twists by the SAR's AoA error and the static pair's phase residual
(:func:`~jaxloc.calibration.antenna_pair.pair_error_medians`) with the start, learned
and true values.

Example:
    >>> import math
    >>> from jaxloc.features import azimuth_grid
    >>> from jaxloc.sim import TwistScene
    >>> access_points = [[2.0, 2.0], [20.0, 0.5], [38.0, 3.0], [20.0, 24.0]]
    >>> scene = TwistScene.create(access_points, phase_offset=0.7)     # 6 cm apart
    >>> report = calibrate_twisted_pair(jax.random.key(0), scene, math.radians(270.0), 4, 8,
    ...                                 8, 200, 0.02, 0.08, 0.0, azimuth_grid(1.0))
    >>> {name: round(value, 2) for name, value in report["learned"].items()}   # from 8 cm, 0
    {'separation_m': 0.06, 'phase_offset_rad': 0.64}
    >>> held_out = report["held_out"]                   # median SAR AoA error (degrees)
    >>> [round(held_out[s]["sar_median_aoa_error_deg"], 1) for s in ("start", "learned")]
    [27.1, 1.6]
"""

from __future__ import annotations

import jax
from jaxtyping import Array, Float, PRNGKeyArray

from jaxloc.calibration import antenna_pair
from jaxloc.sim.twist_trials import calibration_twists
from jaxloc.sim.twisted_device import TwistScene

__all__ = ["calibrate_twisted_pair"]


def calibrate_twisted_pair(
    key: PRNGKeyArray,
    scene: TwistScene,
    rotation_extent: float,
    num_paths: int,
    num_trials: int,
    num_eval_trials: int,
    steps: int,
    learning_rate: float,
    separation_start: float,
    phase_offset_start: float,
    azimuths: Float[Array, "A"],
    history_points: int = 50,
) -> dict:
    """Learn the separation (metres) and phase offset (radians) of ``scene``'s SAR pair.

    ``num_trials`` training and ``num_eval_trials`` held-out twists (keys from
    ``split(key)``) of ``rotation_extent`` radians with ``num_paths`` paths; ``steps``
    Adam updates at ``learning_rate`` from ``separation_start`` and
    ``phase_offset_start`` (:func:`~jaxloc.calibration.antenna_pair.fit_antenna_pair`);
    held-out SAR spectra on the grid ``azimuths [A]``.

    Returns a dict: ``start``, ``learned`` and ``true`` (each ``{"separation_m",
    "phase_offset_rad"}``), ``loss_start``, ``loss_final``, ``loss_at_true`` (the
    training loss), ``loss_history`` (about ``history_points`` losses, every
    ``max(1, steps // history_points)``-th step), ``held_out`` (per value set: the
    medians of :func:`~jaxloc.calibration.antenna_pair.pair_error_medians`), and the
    counts ``steps``, ``num_trials``, ``num_eval_trials``.
    """
    k_train, k_eval = jax.random.split(key)
    relative, gyro, true_aoa, _ = calibration_twists(
        k_train, scene, num_trials, rotation_extent, num_paths
    )
    held_out = calibration_twists(k_eval, scene, num_eval_trials, rotation_extent, num_paths)
    data = antenna_pair.PairData(relative, gyro, true_aoa, scene.wavelength)
    fitted = antenna_pair.fit_antenna_pair(
        data, separation_start, phase_offset_start, steps, learning_rate
    )
    values = {
        "start": {"separation_m": separation_start, "phase_offset_rad": phase_offset_start},
        "learned": antenna_pair.pair_parameters(fitted.params),
        "true": {"separation_m": scene.separation, "phase_offset_rad": scene.phase_offset},
    }
    true_params = antenna_pair.pair_params(scene.separation, scene.phase_offset)
    every = max(1, steps // history_points)
    return {
        **values,
        "loss_start": float(fitted.losses[0]),
        "loss_final": fitted.final_loss,
        "loss_at_true": float(antenna_pair.coherent_pair_loss(true_params, data)),
        "loss_history": [float(v) for v in fitted.losses[::every]],
        "held_out": {
            name: antenna_pair.pair_error_medians(
                *held_out, v["separation_m"], v["phase_offset_rad"], azimuths, scene.wavelength
            )
            for name, v in values.items()
        },
        "steps": steps,
        "num_trials": num_trials,
        "num_eval_trials": num_eval_trials,
    }
