"""jaxloc.sim.rig_drives: each drive is drifting_odometry plus the rig's observations at
the true poses, with the keys split from fold_in(key, r) by hand; drives differ, and the
same key gives the same drives."""

import jax
import numpy as np
import pytest

from jaxloc import sim
from jaxloc.motion import OdometryMotionModel
from jaxloc.sensors import WallWindow

WINDOW = WallWindow(width_m=1.6, num_columns=32)
MOTION = OdometryMotionModel.create(alphas=(0.02, 0.02, 0.02, 0.02))


@pytest.fixture(scope="module")
def setting():
    scene = sim.corridor_world(jax.random.key(1), length=8.0, width=2.0)
    rig = sim.corridor_rig(
        scene.world, 8.0, 2.0, 0.02, num_beams=121, image_height=24, image_width=256
    )
    poses = sim.weaving_drive(1.5, 4.3, (0.6, 1.4), num_weaves=1, speed=0.5, dt=0.4)
    return rig, poses


@pytest.mark.slow
def test_each_drive_is_drifting_odometry_and_the_rig_observations(setting):
    rig, poses = setting
    key = jax.random.key(7)
    drives, keys = sim.rig_drives(
        key, rig, poses, MOTION, 2, scale_error=0.05, heading_drift_rad_per_m=0.01,
        window=WINDOW, num_texture_walls=2, max_texture_distance=2.0,
    )  # fmt: skip
    assert len(drives) == len(keys) == 2
    for index, (drive, key_filter) in enumerate(zip(drives, keys, strict=True)):
        key_odometry, key_observe, expected_key = jax.random.split(
            jax.random.fold_in(key, index), 3
        )
        controls = sim.drifting_odometry(key_odometry, poses, MOTION, 0.05, 0.01)
        observations = rig.observe(key_observe, poses, WINDOW, 2, 2.0)
        np.testing.assert_array_equal(np.asarray(drive.controls), np.asarray(controls))
        for got, want in zip(drive.observations, observations, strict=True):
            np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
        np.testing.assert_array_equal(
            jax.random.key_data(key_filter), jax.random.key_data(expected_key)
        )
        assert drive.controls.shape == (poses.shape[0], 3)
    assert not np.array_equal(np.asarray(drives[0].controls), np.asarray(drives[1].controls))
    # The scale error shows in the odometry: the drive's distance grows by about 5 %.
    travelled = np.hypot(*np.asarray(drives[0].controls)[:, :2].T).sum()
    truth = np.hypot(*np.diff(np.asarray(poses)[:, :2], axis=0).T).sum()
    assert 1.0 < travelled / truth < 1.12


def test_num_drives_below_one_raises_one_line(setting):
    rig, poses = setting
    for bad in (0, 2.0):
        with pytest.raises(ValueError, match=rf"num_drives must be an int >= 1 .*got {bad}"):
            sim.rig_drives(jax.random.key(0), rig, poses, MOTION, bad, window=WINDOW)
