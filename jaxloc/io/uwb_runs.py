"""UWB datasets as runs on one epoch grid: ranges, anchors, tags, odometry and truth.

A :class:`UwbRun` is what the range models, filters and smoothers take: ranges
``[T, L, K]`` (epoch, anchor, tag; NaN where a link was not ranged), the anchors, the
tags' body-frame offsets (their ``z`` the height above the anchors' frame), wheel
velocities where the robot has odometry, and the true planar position at each epoch
(NaN where the truth has no sample). :func:`load_uwb_runs` reads a dataset's split:

* ``librsf``, ``dev``: the Indoor_UWB log (4 anchors, one range per epoch, wheel
  odometry, truth at every epoch);
* ``librsf``, ``eval``: Ranging_UWB, pseudoranges to 11 modules with a clock offset
  per epoch, no odometry (the truth matched to the epochs by time);
* ``lias``, ``dev``: the five static poses of 2022-08-14, one run each (8 anchors x 3
  tags, the pose from the dataset's table);
* ``lias``, ``eval``: the dynamic (fast) run, the motion capture interpolated to the UWB
  times (positions linearly; the heading of the body x axis, unwrapped).

Example:
    >>> from jaxloc.io import default_data_root
    >>> runs = load_uwb_runs("librsf", "dev", default_data_root())  # doctest: +SKIP
    >>> runs["Indoor_UWB"].ranges.shape  # doctest: +SKIP
    (233, 4, 1)
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np
from jaxtyping import Float

from jaxloc.io import lias, librsf

__all__ = ["UWB_DATASETS", "UWB_SPLITS", "UwbRun", "lias_static_poses", "load_uwb_runs"]

UWB_DATASETS = ("librsf", "lias")
UWB_SPLITS = ("dev", "eval")


class UwbRun(NamedTuple):
    """One UWB run (module docstring).

    Attributes:
        times: ``[T]`` float64 seconds.
        ranges: ``[T, L, K]`` float32 metres (pseudoranges less each epoch's smallest).
        anchors: ``[L, 2]`` or ``[L, 3]`` float32.
        tags: ``[K, 3]`` float32 body-frame offsets, ``z`` the tag's height.
        twists: ``[T, 2]`` float32 ``(v, omega)``, or ``None`` without odometry.
        truth: ``[T, 2]`` float32 true positions, NaN where there is none.
        kind: ``"range"`` or ``"pseudorange"``.
        headings: ``[T]`` float32 true headings (radians), or ``None`` where the truth
            has none; with several tags a range model needs them to place the tags.
    """

    times: Float[np.ndarray, " T"]
    ranges: Float[np.ndarray, "T L K"]
    anchors: Float[np.ndarray, "L A"]
    tags: Float[np.ndarray, "K 3"]
    twists: Float[np.ndarray, "T 2"] | None
    truth: Float[np.ndarray, "T 2"]
    kind: str
    headings: Float[np.ndarray, " T"] | None = None

    @property
    def truth_poses(self) -> np.ndarray:
        """``[T, 3]`` true poses where the headings are known, else ``truth`` ``[T, 2]``."""
        if self.headings is None:
            return self.truth
        return np.concatenate([self.truth, self.headings[:, None]], axis=1)


def _truth_at(times, truth_times, truth, tolerance: float) -> np.ndarray:
    """``truth`` at ``times`` where a truth sample lies within ``tolerance`` s, else NaN."""
    index = librsf.nearest_times(truth_times, times)
    out = np.asarray(truth, np.float32)[index].copy()
    out[np.abs(truth_times[index] - times) > tolerance] = np.nan
    return out


def _librsf(root: str, split: str) -> dict[str, UwbRun]:
    folder = os.path.join(root, "uwb_librsf")
    if split == "dev":
        name, stem, kind = "Indoor_UWB", "Indoor_UWB/Indoor_UWB", "range"
        inputs, truth_file = f"{stem}_Input.txt", f"{stem}_GT.txt"
    else:
        name, kind = "Ranging_UWB", "pseudorange"
        inputs = "Ranging_UWB/230905_pseudoranges_real_timestamps_input.txt"
        truth_file = "Ranging_UWB/230905_GT.txt"
    epochs = librsf.librsf_epochs(librsf.load_librsf(os.path.join(folder, inputs)), kind)
    truth_times, truth = librsf.load_librsf_truth(os.path.join(folder, truth_file))
    twists = epochs.twists if kind == "range" else None
    positions = _truth_at(epochs.times, truth_times, truth, tolerance=1e-3)
    run = UwbRun(epochs.times, epochs.ranges, epochs.anchors, np.zeros((1, 3), np.float32),
                 twists, positions, kind)  # fmt: skip
    return {name: run}


def _lias_tags() -> np.ndarray:
    tags = np.array(lias.LIAS_TAGS, np.float32)
    tags[:, 2] += lias.LIAS_TAG_HEIGHT
    return tags


def _lias(root: str, split: str, stride: int) -> dict[str, UwbRun]:
    paths = lias.lias_paths(split, root)
    anchors, tags = np.asarray(lias.LIAS_ANCHORS, np.float32), _lias_tags()
    if split == "dev":
        runs = {}
        for name, path in paths.items():
            data = lias.load_lias_ranges(path)
            x, y, yaw = lias.LIAS_STATIC_POSES[name]
            count = len(data.times[::stride])
            truth = np.tile(np.float32([x, y]), (count, 1))
            runs[name] = UwbRun(data.times[::stride], data.ranges[::stride], anchors, tags,
                                None, truth, "range", np.full(count, yaw, np.float32))  # fmt: skip
        return runs
    data, mocap = lias.load_lias_ranges(paths["ranges"]), lias.load_lias_mocap(paths["mocap"])
    times = data.times[::stride]
    inside = (times >= mocap.times[0]) & (times <= mocap.times[-1])
    truth = np.stack([np.interp(times, mocap.times, mocap.positions[:, i]) for i in (0, 1)], 1)
    heading = np.interp(times, mocap.times, np.unwrap(mocap.yaw.astype(np.float64)))
    truth[~inside], heading[~inside] = np.nan, np.nan
    return {"Dynamic": UwbRun(times, data.ranges[::stride], anchors, tags, None,
                              truth.astype(np.float32), "range",
                              np.angle(np.exp(1j * heading)).astype(np.float32))}  # fmt: skip


def lias_static_poses(names) -> np.ndarray:
    """The table poses ``[R, 3]`` of LIAS static runs ``names`` (``pos1`` ...)."""
    return np.array([lias.LIAS_STATIC_POSES[name] for name in names], np.float32)


def load_uwb_runs(dataset: str, split: str, root: str, stride: int = 1) -> dict[str, UwbRun]:
    """The runs of ``dataset``'s ``split`` (module docstring), by name.

    Args:
        dataset: one of :data:`UWB_DATASETS`.
        split: one of :data:`UWB_SPLITS`.
        root: the shared data folder (holding ``uwb_librsf/`` and ``uwb_lias/``).
        stride: keep every ``stride``-th epoch of the LIAS runs (100 Hz).

    Raises:
        ValueError: an unknown dataset or split, a missing or malformed file.
    """
    if dataset not in UWB_DATASETS:
        raise ValueError(f"unknown UWB dataset {dataset!r}; allowed: {', '.join(UWB_DATASETS)}")
    if split not in UWB_SPLITS:
        raise ValueError(f"unknown split {split!r}; allowed: {', '.join(UWB_SPLITS)}")
    if not isinstance(stride, int) or stride < 1:
        raise ValueError(f"stride must be a positive integer, got {stride!r}")
    if dataset == "librsf":
        return _librsf(os.fspath(root), split)
    return _lias(os.fspath(root), split, stride)
