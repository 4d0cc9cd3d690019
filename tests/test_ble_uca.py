"""The BLE UCA loader and signal processing (jaxloc.io.ble_uca,
jaxloc.features.ble_snapshots) and the ble_aoa experiment's pieces: the parser on a real
development file, one-line errors for malformed files, the sign-extension resolution and
the tone-rotation removal on synthetic packets, the end-to-end azimuth on one development
file, and the position + heading solver."""

import math
import os

import numpy as np
import pytest
from omegaconf import OmegaConf

from experiments import ble_aoa
from experiments.common import Outputs
from experiments.config import ConfigError, compose_config
from jaxloc.features import ble_snapshots
from jaxloc.io import ble_uca
from jaxloc.metrics import circular_mean_difference


@pytest.fixture(scope="module")
def ble_dir(data_subdir):
    return data_subdir("ble_uca_aoa")


def config(*overrides):
    return compose_config(["experiment=ble_aoa", *overrides])


# ------------------------------------------------------------------ files


def test_split_and_parser_on_a_development_file(ble_dir):
    dev, held_out = ble_uca.dev_files(ble_dir), ble_uca.eval_files(ble_dir)
    assert len(dev) == 11 and len(held_out) == 10
    assert not set(dev) & set(held_out)
    assert all(os.path.basename(p)[10] in "024" for p in dev)
    packets = ble_uca.load_ble_uca(os.path.join(ble_dir, "mapSmall_x2y2.csv"))
    assert packets.codes.shape == (600, 111) and packets.times.shape == (600,)
    assert set(np.unique(packets.beacon_ids)) == {1, 2, 4, 5}
    assert packets.cell == (2, 2) and packets.position == (6.0, 6.0)
    assert packets.name == "x2y2"
    # The logging bug: no code in [128, 201] survives.
    assert packets.codes.max() <= 127 and packets.codes.min() >= -201
    # Three runs of 200 packets; the time restarts at each.
    np.testing.assert_array_equal(np.bincount(packets.run_index), [200, 200, 200])


def test_geometry_and_truth():
    assert ble_uca.beacon_position(1) == (12.0, 12.0)
    assert ble_uca.beacon_position(2) == (0.0, 0.0)
    # Compass: 0 along +y, clockwise. From x0y1 (0, 3) to beacon 1 (12, 12): atan2(12, 9).
    assert math.isclose(ble_uca.true_azimuths((0.0, 3.0), [1])[0], math.atan2(12, 9))
    assert math.isclose(ble_uca.true_azimuths((6.0, 6.0), [5])[0], math.radians(135))
    positions = ble_uca.uca_positions()
    spacing = np.linalg.norm(positions - np.roll(positions, 1, axis=0), axis=1)
    np.testing.assert_allclose(spacing, 0.0456, atol=1e-4)
    c = np.linspace(-3.0, 3.0, 7)
    np.testing.assert_allclose(ble_uca.math_to_compass(ble_uca.compass_to_math(c)), c, atol=1e-12)
    with pytest.raises(ValueError, match="unknown beaconID 3"):
        ble_uca.beacon_position(3)


def _row(beacon="2", codes=None):
    codes = ["0"] * 111 if codes is None else codes
    return ",".join(["0.1", beacon, *codes]) + "\n"


@pytest.mark.parametrize(
    "text, match",
    [
        (_row() + "0.2,2,1,2,3\n", r"mapSmall_x1y2\.csv:2: expected 113 fields"),
        (_row(beacon="3"), r":1: unknown beaconID 3"),
        (_row(beacon="b"), r":1: beaconID 'b' is not an integer"),
        (_row(codes=["0"] * 5 + ["x"] + ["0"] * 105), r":1: phase code 6 'x' is not an integer"),
        (_row(codes=["0"] * 110 + ["300"]), r":1: phase code 111 = 300 is outside"),
        ("abc" + _row()[3:], r":1: time 'abc' is not a number"),
        ("\n", r"mapSmall_x1y2\.csv: no packets"),
    ],
)
def test_malformed_files_give_one_line_errors(tmp_path, text, match):
    path = tmp_path / "mapSmall_x1y2.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        ble_uca.load_ble_uca(str(path))
    assert "\n" not in str(info.value)


def test_bad_file_name_and_missing_file(tmp_path):
    with pytest.raises(ValueError, match="not mapSmall_x<i>y<j>.csv"):
        ble_uca.load_ble_uca(str(tmp_path / "other.csv"))
    with pytest.raises(ValueError, match="not found"):
        ble_uca.load_ble_uca(str(tmp_path / "mapSmall_x0y0.csv"))


# ------------------------------------------------------------------ signal processing


def _synthetic_codes(rng, num, frequency, antenna_phases, noise=0.02):
    """True phases ``antenna phase + 2 pi f t + c`` as codes in [-201, 201], then the
    logging bug applied: codes >= 128 stored as code - 256."""
    t = ble_uca.sample_times()
    antennas = ble_uca.sample_antennas()
    common = rng.uniform(-np.pi, np.pi, (num, 1))
    phase = antenna_phases[antennas][None, :] + 2 * np.pi * frequency * t[None, :] + common
    phase = phase + noise * rng.standard_normal(phase.shape)
    true_codes = np.round(ble_uca.wrap(phase) * 64).astype(int)
    true_codes = np.clip(true_codes, -201, 201)
    logged = np.where(true_codes >= 128, true_codes - 256, true_codes)
    return true_codes, logged


def test_sign_extension_is_resolved_against_the_tone_model():
    rng = np.random.default_rng(0)
    antenna_phases = rng.uniform(-np.pi, np.pi, 8)
    true_codes, logged = _synthetic_codes(rng, 50, 263e3, antenna_phases)
    corrupted = true_codes != logged
    assert corrupted.mean() > 0.1  # the bug hits many samples
    naive = np.abs(ble_uca.wrap(logged / 64 - true_codes / 64))
    assert np.mean(naive > 1.0) == pytest.approx(corrupted.mean())
    phases, frequency, flipped = ble_uca.resolve_codes(logged)
    error = np.abs(ble_uca.wrap(phases - true_codes / 64))
    assert np.all(error < 1e-9)  # every sample recovered exactly
    np.testing.assert_array_equal(flipped, corrupted)
    # The revisit frequency is the tone modulo 31.25 kHz.
    alias = 263e3 - 8 * ble_uca.ALIAS_STEP_HZ
    np.testing.assert_allclose(frequency, alias, atol=300.0)


def test_tone_rotation_removal_gives_the_antenna_phases():
    rng = np.random.default_rng(1)
    antenna_phases = rng.uniform(-np.pi, np.pi, 8)
    true_codes, logged = _synthetic_codes(rng, 4, 257e3, antenna_phases, noise=0.0)
    phases, frequency, _ = ble_uca.resolve_codes(logged)
    mask = ble_uca.sample_mask(1, (0, 1))
    right = ble_uca.antenna_snapshots(ble_uca.compensate(phases, frequency + 8 * 31250.0), mask)
    # Coherent and equal to the antenna phases up to the packet's common phase.
    np.testing.assert_allclose(np.abs(right), 1.0, atol=2e-3)
    relative = np.angle(right * np.conj(right[:, :1]))
    expected = ble_uca.wrap(antenna_phases - antenna_phases[0])
    np.testing.assert_allclose(ble_uca.wrap(relative - expected[None, :]), 0.0, atol=0.02)
    # The wrong 31.25 kHz alias leaves 45 deg per antenna (plus 5.6 deg per sample).
    wrong = ble_uca.antenna_snapshots(ble_uca.compensate(phases, frequency + 7 * 31250.0), mask)
    step = ble_uca.wrap(np.angle(wrong * np.conj(right)))
    drift = ble_uca.wrap(np.diff(step, axis=1))
    np.testing.assert_allclose(np.abs(drift), np.pi / 4, atol=0.02)


def test_alias_is_chosen_by_the_manifold_fit():
    """A plane wave on the UCA, tone 268 kHz (alias 9): the fit prefers k = 9."""
    from jaxloc.features.aoa import steering_vectors

    rng = np.random.default_rng(2)
    positions = ble_uca.uca_positions(0.0, clockwise=False)
    steer = np.asarray(steering_vectors(positions, ble_uca.WAVELENGTH_M, np.array([0.7])))[0]
    _, logged = _synthetic_codes(rng, 40, 268e3, np.angle(steer), noise=0.05)
    packets = ble_uca.BleUcaPackets(
        times=np.zeros(40),
        beacon_ids=np.full(40, 4),
        codes=logged,
        cell=(0, 1),
        position=(0.0, 3.0),
    )
    shots = ble_uca.beacon_snapshots(packets, 4, positions, aliases=(7, 8, 9, 10))
    assert shots["alias"] == 9
    assert shots["scores"][9] > 0.95 > max(shots["scores"][k] for k in (7, 8, 10))
    np.testing.assert_allclose(np.median(shots["frequency"]), 268e3, atol=300.0)


# ------------------------------------------------------------------ end to end


@pytest.mark.slow
def test_azimuth_end_to_end_on_a_development_file(ble_dir):
    settings = ble_aoa.settings_from_config(config().experiment)
    packets = ble_uca.load_ble_uca(os.path.join(ble_dir, "mapSmall_x2y2.csv"))
    found = ble_snapshots.analyse_file(packets, settings)
    assert sorted(found) == [1, 2, 4, 5]
    assert found[4]["alias"] == 9 and found[1]["alias"] == 8
    # Aliases fixed from outside (choose_aliases over this file alone) give the same result.
    chosen = ble_snapshots.choose_aliases([packets], settings)
    assert chosen == {b: found[b]["alias"] for b in found}
    again = ble_snapshots.analyse_file(packets, settings, chosen)
    np.testing.assert_array_equal(again[1]["bartlett"], found[1]["bartlett"])
    pooled = {b: found[b]["pooled"] for b in found}
    truth = {b: float(ble_uca.true_azimuths(packets.position, [b])[0]) for b in found}
    for b in found:
        # The packets agree with each other (a few degrees) ...
        spread = np.median(np.abs(ble_uca.wrap(found[b]["bartlett"] - pooled[b])))
        assert spread < math.radians(5)
        # ... and, with the heading taken from the other three beacons, with the truth.
        others = [o for o in found if o != b]
        heading = circular_mean_difference([truth[o] for o in others], [pooled[o] for o in others])
        assert abs(ble_uca.wrap(pooled[b] + heading - truth[b])) < math.radians(20)
    pose = ble_uca.solve_pose(
        [pooled[b] for b in sorted(found)], ble_uca.beacon_positions(sorted(found))
    )
    assert math.hypot(pose["x"] - 6.0, pose["y"] - 6.0) < 1.5


def test_the_config_is_typed_by_its_schemas():
    cfg = config("split=eval", "experiment.pooling=median")
    assert OmegaConf.get_type(cfg) is ble_aoa.BleAoaConfig
    assert OmegaConf.get_type(cfg.experiment) is ble_aoa.BleAoaExperiment
    assert cfg.split.value == "eval"
    settings = ble_aoa.settings_from_config(cfg.experiment)
    assert settings.pooling == "median" and settings.aliases == (7, 8, 9)
    radius = cfg.experiment.radius_m
    np.testing.assert_array_equal(settings.antenna_positions, ble_uca.uca_positions(0.0, radius))
    np.testing.assert_allclose(
        settings.azimuths, np.linspace(-np.pi, np.pi, 360, endpoint=False), atol=1e-12
    )
    assert config("experiment.files=[x0y1,x2y2]").experiment.files == ["x0y1", "x2y2"]


@pytest.mark.parametrize(
    "override, message",
    [
        ("split=test", "split must be one of dev, eval, got 'test'"),
        (
            "experiment.pooling=mean",
            "experiment.pooling must be one of spectrum, median, got 'mean'",
        ),
        ("experiment.samples=[3]", "experiment.samples[0] must be in [0, 2], got 3"),
        ("experiment.samples=[]", "experiment.samples must have at least 1 entries, got []"),
        ("experiment.drop_edge_slots=9", "experiment.drop_edge_slots must be in [0, 8], got 9"),
        ("experiment.aliases=[]", "experiment.aliases must have at least 1 entries, got []"),
        ("experiment.wavelength_m=0", "experiment.wavelength_m must be > 0, got 0.0"),
        ("experiment.phi0_deg=200", "experiment.phi0_deg must be in [-180, 180], got 200.0"),
        (
            "experiment.azimuth_step_deg=abc",
            "experiment.azimuth_step_deg must be a number, got 'abc'",
        ),
        ("experiment.clockwise=maybe", "experiment.clockwise must be true or false, got 'maybe'"),
        ("experiment.dataset=null", "experiment.dataset must not be null"),
        ("+runs=3", "unknown top-level key 'runs' for experiment 'ble_aoa'"),
    ],
)
def test_bad_config_values_give_one_line(override, message):
    with pytest.raises(ConfigError) as info:
        config(override)
    assert str(info.value).startswith(message), str(info.value)
    assert "\n" not in str(info.value)


# ------------------------------------------------------------------ pose


@pytest.mark.slow
@pytest.mark.parametrize("pose", [(4.2, 7.1, 0.3), (10.5, 2.0, -0.55), (6.0, 6.0, 3.0)])
def test_pose_solver_recovers_an_exact_pose(pose):
    x, y, heading = pose
    beacons = ble_uca.beacon_positions([1, 2, 4, 5])
    measured = ble_uca.wrap(ble_uca.bearing(np.array([x, y])[None, :], beacons) - heading)
    found = ble_uca.solve_pose(measured, beacons)
    # (The fix is float32: jaxloc.solvers.bearing_pose_fix.)
    assert found["x"] == pytest.approx(x, abs=1e-4)
    assert found["y"] == pytest.approx(y, abs=1e-4)
    assert abs(ble_uca.wrap(found["heading"] - heading)) < 1e-5
    assert found["rms_residual"] < 1e-5
    # Three beacons are enough.
    three = ble_uca.solve_pose(measured[:3], beacons[:3])
    assert math.hypot(three["x"] - x, three["y"] - y) < 1e-4


def test_pose_solver_needs_three_beacons():
    beacons = ble_uca.beacon_positions([1, 2, 4, 5])
    with pytest.raises(ValueError, match="2 usable beacon azimuths, need at least 3"):
        ble_uca.solve_pose([0.1, 0.2], beacons[:2])
    with pytest.raises(ValueError, match="need at least 3"):
        ble_uca.solve_pose([0.1, np.nan, 0.3, np.nan], beacons)
    with pytest.raises(ValueError, match="3 azimuths for 4 beacons"):
        ble_uca.solve_pose([0.1, 0.2, 0.3], beacons)


# ------------------------------------------------------------------ the experiment


@pytest.mark.slow
def test_experiment_end_to_end_on_two_development_files(tmp_path, ble_dir):
    cfg = config(
        f"data_root={os.path.dirname(ble_dir)}",
        "experiment.files=[x0y1,x2y2]",
        "progress=false",
    )
    out = Outputs(str(tmp_path / "run"))
    metrics = ble_aoa.ble_aoa_experiment(cfg, out)
    for key in (
        "median_aoa_error_deg",
        "p90_aoa_error_deg",
        "music_median_aoa_error_deg",
        "heading_free_median_aoa_error_deg",
        "median_position_error_m",
    ):
        assert np.isfinite(metrics[key]), key
    assert metrics["num_files"] == 2 and metrics["fix_fraction"] == 1.0
    # Heading offsets removed, the AoAs are far closer to the truth; the fixes are metres-good.
    assert metrics["heading_free_median_aoa_error_deg"] < metrics["median_aoa_error_deg"]
    assert metrics["median_position_error_m"] < 2.0
    assert os.path.exists(out.path("ble_aoa.png"))
    # A cell of the other split is refused with one line.
    bad = config(f"data_root={os.path.dirname(ble_dir)}", "experiment.files=[x1y1]")
    with pytest.raises(ConfigError) as info:
        ble_aoa.ble_aoa_experiment(bad, Outputs(str(tmp_path / "bad")))
    assert str(info.value) == (
        "experiment.files: cells must be among x0y1, x0y2, x0y3, x2y0, x2y1, x2y2, x2y3, "
        "x2y4, x4y1, x4y2, x4y3, got ['x1y1']"
    )
