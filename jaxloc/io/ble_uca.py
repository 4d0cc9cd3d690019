"""Bluetooth 5.1 direction-finding phase samples from an 8-antenna circular array.

The ``ble_uca_aoa`` dataset (``../shared/data/ble_uca_aoa``; Paulino et al., CSNDSP
2022): a Nordic nRF52811 receiver with an 8-element uniform circular array (UCA) at
21 grid positions of a 12 x 12 m outdoor area, four fixed beacons at the corners.

Format: ``mapSmall_x<i>y<j>.csv``, one packet per row, 113 comma-separated numbers::

    t[s], beaconID, code_1 .. code_111

The 111 phase codes are 37 switch slots x 3 samples; slot ``s`` uses antenna
``s mod 8`` (A1..A8 circularly), slots are 4 us apart, samples 0.5 us apart. A code is
the nRF "MagPhase" phase, ``phase_rad = code / 64`` (true range ``[-201, 201]``).

Conventions (stated once, used everywhere here):

* **Map**: metres, ``x = 3 i``, ``y = 3 j`` for grid cell ``x<i>y<j>``.
* **Compass azimuth** (the dataset's convention): 0 along map ``+y``, increasing
  **clockwise**; the bearing from ``p`` to ``q`` is ``atan2(qx - px, qy - py)``.
* **Device frame**: device ``+y`` is its "0 deg" axis, device ``+x`` its 90 deg
  (clockwise) axis. An azimuth measured by the receiver is a compass angle in this
  frame; with the device's heading ``h`` (compass angle of its 0-deg axis in the map),
  ``bearing = measured + h``. The shared spectra in :mod:`jaxloc.sensors.aoa` use the
  math convention (counter-clockwise from device ``+x``): ``math = pi/2 - compass``
  (:func:`compass_to_math`, :func:`math_to_compass`).

Two traps this module handles (found by an independent analysis, verified here):

* **Sign-extension logging bug**: codes in ``[128, 201]`` were logged as
  ``code - 256``, so each logged code in ``[-128, -55]`` is ``v`` or ``v + 256``.
  :func:`resolve_codes` picks, per sample, the candidate closer to a tone model
  (antenna phase + tone rotation).
* **Tone aliasing**: the phase advance between revisits of one antenna (32 us) gives the
  tone frequency only modulo 31.25 kHz; the true tone (~257-269 kHz, fixed per beacon)
  is picked by how well the compensated snapshots fit the array manifold
  (:func:`beacon_snapshots`).

Example:
    >>> files = dev_files("../shared/data/ble_uca_aoa")  # doctest: +SKIP
    >>> packets = load_ble_uca(files[0])  # doctest: +SKIP
    >>> packets.codes.shape, sorted(set(packets.beacon_ids))  # doctest: +SKIP
    ((600, 111), [1, 2, 4, 5])
"""

from __future__ import annotations

import dataclasses
import math
import os
import re

import jax.numpy as jnp
import numpy as np

from jaxloc import geometric

__all__ = [
    "BEACON_CELLS",
    "BleUcaPackets",
    "GRID_SPACING_M",
    "NUM_ANTENNAS",
    "NUM_CODES",
    "UCA_RADIUS_M",
    "WAVELENGTH_M",
    "ALIAS_STEP_HZ",
    "load_ble_uca",
    "parse_cell",
    "beacon_position",
    "beacon_positions",
    "bearing",
    "true_azimuths",
    "dev_files",
    "eval_files",
    "sample_times",
    "sample_antennas",
    "sample_mask",
    "code_phases",
    "resolve_codes",
    "revisit_frequency",
    "compensate",
    "antenna_snapshots",
    "rotation_snapshots",
    "uca_positions",
    "compass_to_math",
    "math_to_compass",
    "wrap",
    "manifold_fit",
    "wrap_frequency",
    "circular_mean_frequency",
    "beacon_snapshots",
    "solve_pose",
]

NUM_CODES = 111
NUM_SLOTS = 37
SAMPLES_PER_SLOT = 3
NUM_ANTENNAS = 8
SLOT_PERIOD_S = 4e-6
SAMPLE_PERIOD_S = 0.5e-6
CODES_PER_RADIAN = 64.0
REVISIT_PERIOD_S = NUM_ANTENNAS * SLOT_PERIOD_S
ALIAS_STEP_HZ = 1.0 / REVISIT_PERIOD_S
"""31.25 kHz: the tone frequency is known only modulo this from the revisits."""
AMBIGUOUS_CODES = (-128, -55)
"""Logged codes in this closed range are ``v`` or ``v + 256`` (sign-extension bug)."""

GRID_SPACING_M = 3.0
BEACON_CELLS: dict[int, tuple[int, int]] = {1: (4, 4), 2: (0, 0), 4: (0, 4), 5: (4, 0)}
"""Beacon board ID -> grid cell ``(i, j)`` (position ``(3 i, 3 j)`` metres)."""
UCA_RADIUS_M = 0.0456 / (2.0 * math.sin(math.pi / NUM_ANTENNAS))
"""0.0596 m: 4.56 cm between neighbouring antennas of the 8-element circle."""
WAVELENGTH_M = 0.123
"""~2.44 GHz (the BLE channel is not logged)."""

DEV_PREFIXES = ("mapSmall_x0", "mapSmall_x2", "mapSmall_x4")
EVAL_PREFIXES = ("mapSmall_x1", "mapSmall_x3")
_NAME = re.compile(r"^mapSmall_x(\d+)y(\d+)\.csv$")
_FORMAT = "t, beaconID, 111 phase codes"


# ------------------------------------------------------------------ files and geometry


@dataclasses.dataclass(frozen=True)
class BleUcaPackets:
    """The packets of one ``mapSmall_x<i>y<j>.csv`` file (``N`` rows).

    Attributes:
        times: ``[N]`` float64 seconds from the start of the packet's run (it restarts
            at each of the three runs, see :attr:`run_index`).
        beacon_ids: ``[N]`` int32 beacon board IDs (1, 2, 4, 5).
        codes: ``[N, 111]`` int32 logged phase codes (sign-extension bug not resolved).
        cell: grid cell ``(i, j)`` of the receiver, from the file name.
        position: ``(x, y)`` metres of the receiver (``3 i, 3 j``).
        path: the file that was read.
    """

    times: np.ndarray
    beacon_ids: np.ndarray
    codes: np.ndarray
    cell: tuple[int, int]
    position: tuple[float, float]
    path: str = ""

    @property
    def run_index(self) -> np.ndarray:
        """``[N]`` int: the recording run of each packet (a file holds three runs of 200
        packets at one position; the time restarts at each run)."""
        return np.concatenate([[0], np.cumsum(np.diff(self.times) < 0)]).astype(np.int32)

    @property
    def name(self) -> str:
        """``x<i>y<j>``."""
        return f"x{self.cell[0]}y{self.cell[1]}"


def parse_cell(path: str) -> tuple[int, int]:
    """Grid cell ``(i, j)`` from a file name ``mapSmall_x<i>y<j>.csv``."""
    match = _NAME.match(os.path.basename(path))
    if match is None:
        raise ValueError(f"{path}: file name is not mapSmall_x<i>y<j>.csv")
    return int(match.group(1)), int(match.group(2))


def load_ble_uca(path: str) -> BleUcaPackets:
    """Read one ``mapSmall_x<i>y<j>.csv`` file (see the module docstring)."""
    cell = parse_cell(path)
    if not os.path.isfile(path):
        raise ValueError(f"ble_uca file not found: {path}")
    times, ids, codes = [], [], []
    with open(path) as handle:
        for line_number, line in enumerate(handle, start=1):
            text = line.strip()
            if not text:
                continue
            fields = text.split(",")
            if len(fields) != NUM_CODES + 2:
                raise ValueError(
                    f"{path}:{line_number}: expected {NUM_CODES + 2} fields ({_FORMAT}), "
                    f"got {len(fields)}"
                )
            try:
                t = float(fields[0])
            except ValueError:
                raise ValueError(
                    f"{path}:{line_number}: time {fields[0]!r} is not a number"
                ) from None
            try:
                beacon = int(fields[1])
            except ValueError:
                raise ValueError(
                    f"{path}:{line_number}: beaconID {fields[1]!r} is not an integer"
                ) from None
            if beacon not in BEACON_CELLS:
                raise ValueError(
                    f"{path}:{line_number}: unknown beaconID {beacon} "
                    f"(known: {sorted(BEACON_CELLS)})"
                )
            try:
                row = [int(v) for v in fields[2:]]
            except ValueError:
                bad = next(i for i, v in enumerate(fields[2:]) if not _is_int(v))
                raise ValueError(
                    f"{path}:{line_number}: phase code {bad + 1} {fields[bad + 2]!r} "
                    "is not an integer"
                ) from None
            bad = [i for i, v in enumerate(row) if not -256 < v < 256]
            if bad:
                raise ValueError(
                    f"{path}:{line_number}: phase code {bad[0] + 1} = {row[bad[0]]} is outside "
                    "(-256, 256)"
                )
            if not math.isfinite(t):
                raise ValueError(f"{path}:{line_number}: time {fields[0]!r} is not finite")
            times.append(t)
            ids.append(beacon)
            codes.append(row)
    if not times:
        raise ValueError(f"{path}: no packets")
    return BleUcaPackets(
        times=np.asarray(times, np.float64),
        beacon_ids=np.asarray(ids, np.int32),
        codes=np.asarray(codes, np.int32),
        cell=cell,
        position=(GRID_SPACING_M * cell[0], GRID_SPACING_M * cell[1]),
        path=path,
    )


def _is_int(text: str) -> bool:
    try:
        int(text)
    except ValueError:
        return False
    return True


def beacon_position(beacon_id: int) -> tuple[float, float]:
    """Map position ``(x, y)`` metres of a beacon board ID."""
    if int(beacon_id) not in BEACON_CELLS:
        raise ValueError(f"unknown beaconID {beacon_id} (known: {sorted(BEACON_CELLS)})")
    i, j = BEACON_CELLS[int(beacon_id)]
    return GRID_SPACING_M * i, GRID_SPACING_M * j


def beacon_positions(beacon_ids) -> np.ndarray:
    """``[K, 2]`` float64 map positions of the beacon IDs ``[K]``."""
    return np.asarray([beacon_position(b) for b in np.asarray(beacon_ids).ravel()], np.float64)


def bearing(origin, target) -> np.ndarray:
    """Compass bearing (radians; 0 along map ``+y``, clockwise) from ``origin [..., 2]`` to
    ``target [..., 2]``: ``atan2(dx, dy)``."""
    delta = np.asarray(target, np.float64) - np.asarray(origin, np.float64)
    return np.arctan2(delta[..., 0], delta[..., 1])


def true_azimuths(position, beacon_ids) -> np.ndarray:
    """Documented-truth compass azimuth (radians) from the receiver at ``position`` to
    each beacon ``[K]``: the receiver's 0-deg axis is taken as map ``+y`` (as documented;
    the real headings differ, see :func:`solve_pose`)."""
    return bearing(np.asarray(position, np.float64)[None, :], beacon_positions(beacon_ids))


def _files(root: str, prefixes: tuple[str, ...]) -> list[str]:
    if not os.path.isdir(root):
        raise ValueError(f"ble_uca_aoa folder not found: {root}")
    names = sorted(n for n in os.listdir(root) if _NAME.match(n) and n.startswith(prefixes))
    return [os.path.join(root, n) for n in names]


def dev_files(root: str) -> list[str]:
    """Development files (``mapSmall_x0*``, ``x2*``, ``x4*``) in the dataset folder ``root``."""
    return _files(root, DEV_PREFIXES)


def eval_files(root: str) -> list[str]:
    """Held-out evaluation files (``mapSmall_x1*``, ``x3*``) in the dataset folder ``root``."""
    return _files(root, EVAL_PREFIXES)


# ------------------------------------------------------------------ sample layout


def sample_times() -> np.ndarray:
    """``[111]`` float64 seconds of each sample from the first one (slot s, sample k:
    ``4 us s + 0.5 us k``)."""
    index = np.arange(NUM_CODES)
    return SLOT_PERIOD_S * (index // SAMPLES_PER_SLOT) + SAMPLE_PERIOD_S * (
        index % SAMPLES_PER_SLOT
    )


def sample_antennas() -> np.ndarray:
    """``[111]`` int antenna index (0..7) of each sample: slot ``s`` uses ``s mod 8``."""
    return (np.arange(NUM_CODES) // SAMPLES_PER_SLOT) % NUM_ANTENNAS


def sample_mask(drop_edge_slots: int = 1, samples: tuple[int, ...] = (0, 1)) -> np.ndarray:
    """``[111]`` bool: the samples kept for snapshots (not in the first/last
    ``drop_edge_slots`` slots, sample index within the slot in ``samples``)."""
    index = np.arange(NUM_CODES)
    slot = index // SAMPLES_PER_SLOT
    keep = (slot >= drop_edge_slots) & (slot < NUM_SLOTS - drop_edge_slots)
    keep &= np.isin(index % SAMPLES_PER_SLOT, np.asarray(samples))
    if not keep.any():
        raise ValueError("sample_mask: no sample kept")
    return keep


# ------------------------------------------------------------------ signal processing


def wrap(angle):
    """Angle(s) wrapped to ``[-pi, pi)``."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def code_phases(codes) -> tuple[np.ndarray, np.ndarray]:
    """Phases ``code / 64`` (radians, ``[N, 111]``) and the mask of ambiguous samples
    (logged codes in ``[-128, -55]``, which may really be ``code + 256``)."""
    codes = np.asarray(codes)
    ambiguous = (codes >= AMBIGUOUS_CODES[0]) & (codes <= AMBIGUOUS_CODES[1])
    return codes / CODES_PER_RADIAN, ambiguous


def _antenna_sum(phasors, weights) -> np.ndarray:
    """``[N, 8]`` sum over the samples of each antenna of ``phasors * weights``."""
    one_hot = np.eye(NUM_ANTENNAS)[sample_antennas()]  # [111, 8]
    return (phasors * weights) @ one_hot


def revisit_frequency(phases, valid) -> np.ndarray:
    """Per packet tone frequency (Hz) in ``[-15.625, 15.625)`` kHz, i.e. modulo 31.25 kHz,
    from the phase advance between revisits of the same antenna sample (32 us apart),
    using only the pairs where both samples are ``valid``."""
    phases = np.asarray(phases)
    step = NUM_ANTENNAS * SAMPLES_PER_SLOT
    pair = valid[:, step:] & valid[:, :-step]
    total = np.sum(pair * np.exp(1j * (phases[:, step:] - phases[:, :-step])), axis=1)
    return np.angle(total) / (2.0 * np.pi * REVISIT_PERIOD_S)


def compensate(phases, frequency) -> np.ndarray:
    """Phasors ``exp(j (phase - 2 pi f t))`` ``[N, 111]`` with the tone rotation of each
    packet's frequency ``f`` ``[N]`` (Hz) removed."""
    rotation = 2.0 * np.pi * np.asarray(frequency)[:, None] * sample_times()[None, :]
    return np.exp(1j * (np.asarray(phases) - rotation))


def antenna_snapshots(phasors, mask) -> np.ndarray:
    """``[N, 8]`` complex snapshot: the mean of each antenna's compensated samples kept by
    ``mask`` (``[111]`` or ``[N, 111]`` bool)."""
    weights = np.broadcast_to(np.asarray(mask, np.float64), phasors.shape)
    count = _antenna_sum(np.ones_like(phasors), weights).real
    return _antenna_sum(phasors, weights) / np.maximum(count, 1.0)


def rotation_snapshots(phasors, mask) -> np.ndarray:
    """``[N, R, 8]`` complex snapshots, one per full rotation of the switch (R = 4: slots
    ``8r .. 8r + 7``), the mean of the kept samples of each antenna in it (for MUSIC)."""
    mask = np.broadcast_to(np.asarray(mask, bool), phasors.shape)
    rotation_of = np.arange(NUM_CODES) // (SAMPLES_PER_SLOT * NUM_ANTENNAS)
    out = []
    for r in range(NUM_SLOTS // NUM_ANTENNAS):
        in_r = mask & (rotation_of == r)[None, :]
        out.append(antenna_snapshots(phasors, in_r))
    return np.stack(out, axis=1)


def resolve_codes(codes, frequency=None, mask=None, iterations: int = 3):
    """Resolve the sign-extension ambiguity of each sample against the tone model.

    Each ambiguous sample (logged code in ``[-128, -55]``) is ``code`` or ``code + 256``;
    the model of sample ``n`` is ``antenna phase + 2 pi f t_n``, fitted per packet from the
    unambiguous samples first and then from the resolved ones (``iterations`` rounds).
    ``frequency`` ``[N]`` (Hz, any 31.25 kHz alias) is estimated from the revisits when
    ``None``. Returns ``(phases [N, 111] radians, frequency [N] Hz mod 31.25 kHz,
    flipped [N, 111] bool: samples taken as code + 256)``.
    """
    phases, ambiguous = code_phases(codes)
    alternative = phases + 256.0 / CODES_PER_RADIAN
    if mask is None:
        mask = np.ones(NUM_CODES, bool)
    mask = np.broadcast_to(np.asarray(mask, bool), phases.shape)
    valid = ~ambiguous
    freq = revisit_frequency(phases, valid) if frequency is None else np.asarray(frequency)
    current = phases
    flipped = np.zeros(phases.shape, bool)
    antennas = sample_antennas()
    rotation = 2.0 * np.pi * sample_times()[None, :]
    for _ in range(max(int(iterations), 1)):
        phasors = compensate(current, freq)
        snapshot = antenna_snapshots(phasors, mask & valid)  # [N, 8]
        model = np.angle(snapshot)[:, antennas] + rotation * freq[:, None]
        near_logged = np.abs(wrap(phases - model))
        near_alt = np.abs(wrap(alternative - model))
        flipped = ambiguous & (near_alt < near_logged)
        current = np.where(flipped, alternative, phases)
        valid = np.ones_like(valid)
        if frequency is None:
            freq = revisit_frequency(current, valid)
    return current, freq, flipped


def uca_positions(phi0: float = 0.0, radius: float = UCA_RADIUS_M, clockwise: bool = False):
    """``[8, 2]`` antenna positions (metres) in the device frame's math axes (``x`` = device
    90-deg axis, ``y`` = device 0-deg axis): antenna ``k`` at compass angle
    ``c_k = phi0 - 45 deg k`` (``clockwise=True``: ``phi0 + 45 deg k``), i.e.
    ``(r sin c_k, r cos c_k)``.

    The default order is the one the development files select with the steering vectors
    ``exp(+j 2 pi / lambda <p, u>)`` of :mod:`jaxloc.sensors.aoa` and the logged phase
    taken as is (positive tone ~263 kHz): heading-free median AoA error 4.5 deg for the
    pooled per-position azimuths, vs ~72 deg with the other order (conjugating the phases
    instead only flips the azimuth by 180 deg). The dataset README's "clockwise" presumably
    refers to the opposite phase or angle sign convention."""
    sign = 1.0 if clockwise else -1.0
    c = phi0 + sign * 2.0 * np.pi * np.arange(NUM_ANTENNAS) / NUM_ANTENNAS
    return np.stack([radius * np.sin(c), radius * np.cos(c)], axis=1)


def compass_to_math(angle):
    """Compass (0 along ``+y``, clockwise) -> math (0 along ``+x``, counter-clockwise)."""
    return wrap(np.pi / 2.0 - np.asarray(angle))


def math_to_compass(angle):
    """Math (0 along ``+x``, counter-clockwise) -> compass (0 along ``+y``, clockwise)."""
    return wrap(np.pi / 2.0 - np.asarray(angle))


def manifold_fit(snapshots, antenna_positions, wavelength: float, azimuths) -> np.ndarray:
    """``[N]`` in ``[0, 1]``: how well each snapshot ``[N, M]`` fits the array manifold,
    ``max_alpha |a(alpha)^H y|^2 / (M ||y||^2)`` over the (math-convention) ``azimuths``
    with the steering vectors of :func:`jaxloc.sensors.aoa.steering_vectors` (1: a
    noise-free single plane wave on the grid)."""
    from jaxloc.sensors.aoa import steering_vectors

    steering = np.asarray(
        steering_vectors(
            np.asarray(antenna_positions, np.float32),
            float(wavelength),
            np.asarray(azimuths, np.float32),
        )
    )  # [A, M]
    snapshots = np.asarray(snapshots)
    beams = np.abs(snapshots @ np.conj(steering).T) ** 2  # [N, A]
    energy = steering.shape[1] * np.sum(np.abs(snapshots) ** 2, axis=1)
    return np.max(beams, axis=1) / np.maximum(energy, 1e-30)


def wrap_frequency(frequency, centre) -> np.ndarray:
    """Revisit frequencies (Hz, modulo 31.25 kHz) moved to the alias nearest ``centre``, so
    that one alias ``k 31.25 kHz`` added to all of them keeps them together."""
    offset = np.asarray(frequency) - centre
    return centre + (offset + ALIAS_STEP_HZ / 2.0) % ALIAS_STEP_HZ - ALIAS_STEP_HZ / 2.0


def circular_mean_frequency(frequency) -> float:
    """Mean of revisit frequencies (Hz) modulo 31.25 kHz, in ``[-15.625, 15.625)`` kHz."""
    phase = 2.0 * np.pi * np.asarray(frequency) * REVISIT_PERIOD_S
    return float(np.angle(np.mean(np.exp(1j * phase))) / (2.0 * np.pi * REVISIT_PERIOD_S))


def beacon_snapshots(
    packets: BleUcaPackets,
    beacon_id: int,
    antenna_positions,
    wavelength: float = WAVELENGTH_M,
    mask=None,
    aliases=(7, 8, 9),
    alias: int | None = None,
    per_packet_frequency: bool = True,
    azimuths=None,
) -> dict:
    """Tone-compensated snapshots of one beacon's packets in a file.

    Resolves the sign-extension bug (:func:`resolve_codes`), estimates each packet's tone
    frequency modulo 31.25 kHz from the revisits (wrapped around the beacon's circular
    mean; ``per_packet_frequency=False`` uses that mean for every packet), and picks the
    alias ``k`` (tone ``f + k 31.25 kHz``) among ``aliases`` by the mean
    :func:`manifold_fit` of the snapshots, unless ``alias`` is given.

    Returns ``{"snapshots" [n, 8], "rotation_snapshots" [n, 4, 8] (complex), "frequency"
    [n] Hz, "alias" k, "scores" {k: mean fit}, "fit" [n], "flipped_fraction"}``.
    """
    if mask is None:
        mask = sample_mask()
    if azimuths is None:
        azimuths = np.linspace(-np.pi, np.pi, 360, endpoint=False)
    select = packets.beacon_ids == int(beacon_id)
    if not select.any():
        raise ValueError(f"{packets.path}: no packets of beaconID {beacon_id}")
    phases, frequency, flipped = resolve_codes(packets.codes[select], mask=mask)
    centre = circular_mean_frequency(frequency)
    frequency = (
        wrap_frequency(frequency, centre)
        if per_packet_frequency
        else np.full(frequency.shape, centre)
    )
    candidates = (int(alias),) if alias is not None else tuple(int(k) for k in aliases)
    scores, fits = {}, {}
    for k in candidates:
        shots = antenna_snapshots(compensate(phases, frequency + k * ALIAS_STEP_HZ), mask)
        fits[k] = manifold_fit(shots, antenna_positions, wavelength, azimuths)
        scores[k] = float(np.mean(fits[k]))
    best = max(scores, key=scores.get)
    phasors = compensate(phases, frequency + best * ALIAS_STEP_HZ)
    return {
        "snapshots": antenna_snapshots(phasors, mask),
        "rotation_snapshots": rotation_snapshots(phasors, mask),
        "frequency": frequency + best * ALIAS_STEP_HZ,
        "alias": best,
        "scores": scores,
        "fit": fits[best],
        "flipped_fraction": float(np.mean(flipped)),
    }


# ------------------------------------------------------------------ pose from AoAs


def solve_pose(measured, beacon_xy, weights=None, min_beacons: int = 3) -> dict:
    """Receiver ``(x, y, heading)`` from the compass azimuths ``measured [K]`` (radians,
    device frame, clockwise from the receiver's 0-deg axis) of beacons at
    ``beacon_xy [K, 2]``: :func:`jaxloc.geometric.bearing_pose_fix` (least squares over
    the wrapped residuals ``wrap(measured + heading - bearing((x, y) -> beacon))``) after
    converting to its math convention (device-frame azimuth ``-measured``, heading
    ``pi/2 - heading``). ``heading`` is the compass angle of the receiver's 0-deg axis.
    Beacons with a non-finite azimuth or a weight ``<= 0`` are left out; fewer than
    ``min_beacons`` (>= 3) left: a ``ValueError``.

    Returns ``{"x", "y", "heading", "rms_residual", "residuals" [K]}`` (residuals NaN
    for beacons left out).
    """
    measured = np.asarray(measured, np.float64).ravel()
    beacon_xy = np.asarray(beacon_xy, np.float64).reshape(-1, 2)
    if measured.shape[0] != beacon_xy.shape[0]:
        raise ValueError(
            f"solve_pose: {measured.shape[0]} azimuths for {beacon_xy.shape[0]} beacons"
        )
    w = np.ones_like(measured) if weights is None else np.asarray(weights, np.float64).ravel()
    ok = np.isfinite(measured) & np.isfinite(w) & (w > 0)
    if int(ok.sum()) < max(3, min_beacons):
        raise ValueError(
            f"solve_pose: {int(ok.sum())} usable beacon azimuths, need at least "
            f"{max(3, min_beacons)}"
        )
    m, b = measured[ok], beacon_xy[ok]
    fix = geometric.bearing_pose_fix(jnp.asarray(-m, jnp.float32), jnp.asarray(b, jnp.float32))
    if not bool(fix.valid):
        raise ValueError("solve_pose: the beacons' bearings give no well-posed fix")
    x, y, theta = (float(v) for v in np.asarray(fix.pose, np.float64))
    heading = float(wrap(np.pi / 2 - theta))
    residual = wrap(m + heading - bearing(np.array([x, y]), b))
    full = np.full(measured.shape, np.nan)
    full[ok] = residual
    return {
        "x": x,
        "y": y,
        "heading": heading,
        "rms_residual": float(np.sqrt(np.mean(residual**2))),
        "residuals": full,
    }
