"""The ble_aoa pieces in the library: leave-one-out heading offsets and AoA errors
(jaxloc.features.ble_snapshots) against brute-force loops, the pose fix summary
(jaxloc.solvers.compass_pose) against solve_pose, and the split and cell file choice
(jaxloc.io.ble_uca) on a folder of empty files; bad input (a missing beacon, azimuths that
do not pair with the beacons) is a ValueError, not "no fix"."""

import math

import numpy as np
import pytest

from jaxloc.features.ble_snapshots import aoa_errors, leave_one_out_headings, wrap
from jaxloc.io import ble_uca
from jaxloc.solvers.compass_pose import bearing, pose_fix_summary, solve_pose

RNG = np.random.default_rng(0)
TRUTH = {1: 0.4, 2: -2.9, 4: 3.0, 5: 1.2}
FOUND = {
    b: {
        "bartlett": wrap(t - 0.3 + RNG.normal(0, 0.1, 5 + b)),
        "music": wrap(t - 0.3 + RNG.normal(0, 0.2, 5 + b)),
        "pooled": float(wrap(t - 0.3 + RNG.normal(0, 0.05))),
        "pooled_music": float(wrap(t - 0.3 + RNG.normal(0, 0.05))),
    }
    for b, t in TRUTH.items()
}


def test_leave_one_out_headings_against_a_loop_over_packets():
    headings = leave_one_out_headings(FOUND, TRUTH)
    assert sorted(headings) == [1, 2, 4, 5]
    for b, heading in headings.items():
        total = 0j
        for o in TRUTH:
            if o != b:
                for azimuth in FOUND[o]["bartlett"]:
                    total += complex(math.cos(TRUTH[o] - azimuth), math.sin(TRUTH[o] - azimuth))
        assert heading == pytest.approx(math.atan2(total.imag, total.real), abs=1e-12)
        assert abs(heading - 0.3) < 0.1  # the receiver's offset, from the other beacons
    assert leave_one_out_headings({1: FOUND[1]}, TRUTH) == {1: 0.0}


def test_aoa_errors_are_wrapped_differences_to_the_truth():
    headings = {b: 0.3 for b in TRUTH}
    errors = aoa_errors(FOUND, TRUTH, headings)
    for b, t in TRUTH.items():
        for name, azimuths, shift in (
            ("bartlett", FOUND[b]["bartlett"], 0.0),
            ("music", FOUND[b]["music"], 0.0),
            ("heading_free", FOUND[b]["bartlett"], 0.3),
        ):
            expected = [math.remainder(a + shift - t, 2 * math.pi) for a in azimuths]
            np.testing.assert_allclose(errors[b][name], expected, atol=1e-12)
        assert errors[b]["pooled"] == pytest.approx(
            math.remainder(FOUND[b]["pooled"] - t, 2 * math.pi)
        )
        assert errors[b]["heading_free_pooled"] == pytest.approx(
            math.remainder(FOUND[b]["pooled"] + 0.3 - t, 2 * math.pi)
        )
        assert np.all(np.abs(errors[b]["heading_free"]) < 0.5)  # the offset removed
        assert np.all(np.abs(errors[b]["bartlett"]) > 0.0)


@pytest.mark.slow
def test_pose_fix_summary_reports_solve_pose_against_the_truth():
    beacons = ble_uca.beacon_positions([1, 2, 4, 5])
    measured = wrap(bearing(np.array([[4.0, 7.0]]), beacons) - 0.4)
    summary = pose_fix_summary(measured, beacons, (4.5, 7.0))
    pose = solve_pose(measured, beacons)
    assert summary["x"] == pose["x"] and summary["y"] == pose["y"]
    assert summary["heading_deg"] == pytest.approx(math.degrees(0.4), abs=1e-3)
    assert summary["position_error_m"] == pytest.approx(0.5, abs=1e-3)
    assert summary["rms_residual_deg"] == pytest.approx(0.0, abs=1e-3)
    assert pose_fix_summary(measured[:2], beacons[:2], (4.5, 7.0)) is None
    # Noisy azimuths: every field is solve_pose's, in degrees, with a non-zero residual.
    noisy = measured + np.array([0.02, -0.03, 0.01, 0.04])
    summary, pose = pose_fix_summary(noisy, beacons, (4.5, 7.0)), solve_pose(noisy, beacons)
    assert summary == {
        "x": pose["x"],
        "y": pose["y"],
        "heading_deg": math.degrees(pose["heading"]),
        "rms_residual_deg": math.degrees(pose["rms_residual"]),
        "position_error_m": math.hypot(pose["x"] - 4.5, pose["y"] - 7.0),
    }
    assert summary["rms_residual_deg"] > 0.5


def test_bad_input_is_not_no_fix():
    beacons = ble_uca.beacon_positions([1, 2, 4, 5])
    with pytest.raises(
        ValueError, match=r"^measured \[K\] and beacon_xy \[K, 2\] must hold one azimuth per "
        r"beacon, got shapes \(3,\) and \(4, 2\)$",
    ):  # fmt: skip
        pose_fix_summary(np.zeros(3), beacons, (1.0, 1.0))
    with pytest.raises(ValueError, match=r"^true_position must be \(x, y\), got \(1.0,\)$"):
        pose_fix_summary(np.zeros(4), beacons, (1.0,))
    with pytest.raises(ValueError, match=r"^truth must hold every beacon of found \[1, 2, 4, 5\], "
                       r"missing \[2, 5\]$"):  # fmt: skip
        leave_one_out_headings(FOUND, {1: 0.4, 4: 3.0})
    with pytest.raises(
        ValueError, match=r"^headings must hold every beacon of found .*, missing \[1\]$"
    ):
        aoa_errors(FOUND, TRUTH, {2: 0.0, 4: 0.0, 5: 0.0})


def test_split_and_cell_files(tmp_path):
    for name in ("mapSmall_x0y1.csv", "mapSmall_x2y2.csv", "mapSmall_x1y1.csv", "notes.txt"):
        (tmp_path / name).write_text("")
    dev = ble_uca.split_files(str(tmp_path), "dev")
    assert [p.split("/")[-1] for p in dev] == ["mapSmall_x0y1.csv", "mapSmall_x2y2.csv"]
    assert ble_uca.split_files(str(tmp_path), "eval") == [str(tmp_path / "mapSmall_x1y1.csv")]
    assert ble_uca.cell_files(dev, ["x2y2", "x0y1"]) == [dev[1], dev[0]]
    with pytest.raises(ValueError, match=r"^cells must be among x0y1, x2y2, got \['x1y1'\]$"):
        ble_uca.cell_files(dev, ["x1y1"])
    with pytest.raises(ValueError, match="cells must be among"):
        ble_uca.cell_files(dev, [])
    with pytest.raises(ValueError, match="split must be dev or eval, got 'test'"):
        ble_uca.split_files(str(tmp_path), "test")
    (tmp_path / "mapSmall_x1y1.csv").unlink()
    with pytest.raises(ValueError, match="no eval files in"):
        ble_uca.split_files(str(tmp_path), "eval")
    with pytest.raises(ValueError, match="^ble_uca_aoa folder not found: "):
        ble_uca.split_files(str(tmp_path / "missing"), "dev")
