"""Snapshots from the phase samples of a Bluetooth 5.1 direction-finding circular array.

The signal processing of the ``ble_uca_aoa`` dataset (:mod:`jaxloc.io.ble_uca` reads the
files; its docstring states the map, compass and device-frame conventions): a Nordic
nRF52811 receiver switches among the 8 antennas of a uniform circular array (UCA) while
it samples a beacon's constant tone. The 111 phase codes of a packet are 37 switch slots
x 3 samples; slot ``s`` uses antenna ``s mod 8``, slots are 4 us apart, samples 0.5 us
apart; ``phase_rad = code / 64``. From them this module builds one complex snapshot
``[8]`` per packet (or ``[4, 8]``, one per switch rotation, for MUSIC), ready for the
spectra of :mod:`jaxloc.features.aoa`.

Two traps of the logged data are handled here:

* **Sign-extension logging bug**: codes in ``[128, 201]`` were logged as
  ``code - 256``, so each logged code in ``[-128, -55]`` is ``v`` or ``v + 256``.
  :func:`resolve_codes` picks, per sample, the candidate closer to a tone model
  (antenna phase + tone rotation).
* **Tone aliasing**: the phase advance between revisits of one antenna (32 us) gives the
  tone frequency only modulo 31.25 kHz; the true tone (~257-269 kHz, fixed per beacon)
  is picked by how well the compensated snapshots fit the array manifold
  (:func:`beacon_snapshots`).

:func:`analyse_file` runs the whole chain on one file: the snapshots of every beacon, the
Bartlett (:func:`jaxloc.features.aoa.array_spectrum`) and MUSIC
(:func:`jaxloc.features.aoa.music_spectrum`) azimuths per packet and pooled over the
file, in the dataset's compass convention (:func:`math_to_compass`); its settings are a
:class:`SnapshotSettings`. :func:`choose_aliases` picks each beacon's tone alias over
several files (the alias is fixed per beacon).

Example:
    >>> import os
    >>> from jaxloc.io import default_data_root
    >>> from jaxloc.io.ble_uca import load_ble_uca
    >>> path = os.path.join(default_data_root(), "ble_uca_aoa", "mapSmall_x2y2.csv")
    >>> packets = load_ble_uca(path)  # doctest: +SKIP
    >>> shots = beacon_snapshots(packets, 1, uca_positions())["snapshots"]  # doctest: +SKIP
    >>> shots.shape                 # [n, 8]: n snapshots of the 8 antennas  # doctest: +SKIP
    (51, 8)
    >>> settings = SnapshotSettings.create()
    >>> aliases = choose_aliases([packets], settings)  # doctest: +SKIP
    >>> found = analyse_file(packets, settings, aliases)  # doctest: +SKIP
    >>> round(found[1]["pooled"], 3)  # compass azimuth of beacon 1, device frame  # doctest: +SKIP
    1.117
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from jaxloc.features.aoa import array_spectrum, music_spectrum, steering_vectors
from jaxloc.metrics import circular_mean_difference, circular_median

__all__ = [
    "NUM_CODES",
    "NUM_SLOTS",
    "SAMPLES_PER_SLOT",
    "SLOT_PERIOD_S",
    "SAMPLE_PERIOD_S",
    "CODES_PER_RADIAN",
    "REVISIT_PERIOD_S",
    "AMBIGUOUS_CODES",
    "NUM_ANTENNAS",
    "ALIAS_STEP_HZ",
    "UCA_RADIUS_M",
    "WAVELENGTH_M",
    "sample_times",
    "sample_antennas",
    "sample_mask",
    "wrap",
    "code_phases",
    "revisit_frequency",
    "compensate",
    "antenna_snapshots",
    "rotation_snapshots",
    "resolve_codes",
    "uca_positions",
    "manifold_fit",
    "wrap_frequency",
    "circular_mean_frequency",
    "beacon_snapshots",
    "compass_to_math",
    "math_to_compass",
    "POOLING",
    "SnapshotSettings",
    "analyse_file",
    "choose_aliases",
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
UCA_RADIUS_M = 0.0456 / (2.0 * math.sin(math.pi / NUM_ANTENNAS))
"""0.0596 m: 4.56 cm between neighbouring antennas of the 8-element circle."""
WAVELENGTH_M = 0.123
"""~2.44 GHz (the BLE channel is not logged)."""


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


def wrap(angle):
    """Angle(s) wrapped to ``[-pi, pi)``: ``(a + pi) mod 2 pi - pi`` (NumPy, float64).

    The dataset's phase and azimuth residuals use this form; it agrees with
    :func:`jaxloc.geometry.wrap_angle_np` (``[-pi, pi]``) up to the last bits of float64,
    except at ``+pi``, which it maps to ``-pi``.
    """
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
    ``exp(+j 2 pi / lambda <p, u>)`` of :mod:`jaxloc.features.aoa` and the logged phase
    taken as is (positive tone ~263 kHz): heading-free median AoA error 4.5 deg for the
    pooled per-position azimuths, vs ~72 deg with the other order (conjugating the phases
    instead only flips the azimuth by 180 deg). The dataset README's "clockwise" presumably
    refers to the opposite phase or angle sign convention."""
    sign = 1.0 if clockwise else -1.0
    c = phi0 + sign * 2.0 * np.pi * np.arange(NUM_ANTENNAS) / NUM_ANTENNAS
    return np.stack([radius * np.sin(c), radius * np.cos(c)], axis=1)


def manifold_fit(snapshots, antenna_positions, wavelength: float, azimuths) -> np.ndarray:
    """``[N]`` in ``[0, 1]``: how well each snapshot ``[N, M]`` fits the array manifold,
    ``max_alpha |a(alpha)^H y|^2 / (M ||y||^2)`` over the (math-convention) ``azimuths``
    with the steering vectors of :func:`jaxloc.features.aoa.steering_vectors` (1: a
    noise-free single plane wave on the grid)."""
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
    packets,
    beacon_id: int,
    antenna_positions,
    wavelength: float = WAVELENGTH_M,
    mask=None,
    aliases=(7, 8, 9),
    alias: int | None = None,
    per_packet_frequency: bool = True,
    azimuths=None,
) -> dict:
    """Tone-compensated snapshots of one beacon's packets in a file (``packets``: a
    :class:`jaxloc.io.ble_uca.BleUcaPackets`; its ``codes``, ``beacon_ids`` and ``path``).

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


# ------------------------------------------------------------------ azimuths of a file


def compass_to_math(angle):
    """Compass (0 along ``+y``, clockwise) -> math (0 along ``+x``, counter-clockwise)."""
    return wrap(np.pi / 2.0 - np.asarray(angle))


def math_to_compass(angle):
    """Math (0 along ``+x``, counter-clockwise) -> compass (0 along ``+y``, clockwise)."""
    return wrap(np.pi / 2.0 - np.asarray(angle))


POOLING = ("spectrum", "median")
"""How :func:`analyse_file` pools a beacon's packets: the peak of one spectrum of all its
snapshots, or the circular median of the per packet peaks."""


@dataclass(frozen=True)
class SnapshotSettings:
    """The processing settings of :func:`analyse_file` and :func:`choose_aliases`.

    Fields:
        antenna_positions: ``[8, 2]`` metres, device frame (:func:`uca_positions`).
        wavelength: metres.
        mask: ``[111]`` bool, the samples kept (:func:`sample_mask`).
        azimuths: ``[A]`` math-convention spectrum grid (radians, float64).
        aliases: the tone aliases ``k`` a beacon may have (:func:`beacon_snapshots`).
        per_packet_frequency: each packet's own tone estimate (else the beacon's mean).
        pooling: one of :data:`POOLING`.
    """

    antenna_positions: np.ndarray
    wavelength: float
    mask: np.ndarray
    azimuths: np.ndarray
    aliases: tuple[int, ...]
    per_packet_frequency: bool
    pooling: str

    @classmethod
    def create(
        cls,
        phi0: float = 0.0,
        radius: float = UCA_RADIUS_M,
        clockwise: bool = False,
        wavelength: float = WAVELENGTH_M,
        drop_edge_slots: int = 1,
        samples: Sequence[int] = (0, 1),
        aliases: Sequence[int] = (7, 8, 9),
        per_packet_frequency: bool = True,
        azimuth_step: float = math.pi / 180.0,
        pooling: str = "spectrum",
    ) -> SnapshotSettings:
        """Settings from readable values: the array's :func:`uca_positions` (``phi0``
        radians, ``radius`` metres, ``clockwise``), the :func:`sample_mask`, and an evenly
        spaced grid of ``round(2 pi / azimuth_step)`` azimuths over ``[-pi, pi)``.

        Raises:
            ValueError: ``pooling`` not in :data:`POOLING`, ``azimuth_step`` not positive,
            no alias, or no sample kept.
        """
        if pooling not in POOLING:
            raise ValueError(f"SnapshotSettings pooling must be one of {POOLING}, got {pooling!r}")
        if not azimuth_step > 0:
            raise ValueError(f"SnapshotSettings azimuth_step must be > 0, got {azimuth_step}")
        if not aliases:
            raise ValueError("SnapshotSettings aliases must list at least one alias")
        count = int(round(2.0 * math.pi / azimuth_step))
        return cls(
            antenna_positions=uca_positions(phi0, radius, clockwise),
            wavelength=float(wavelength),
            mask=sample_mask(int(drop_edge_slots), tuple(int(s) for s in samples)),
            azimuths=np.linspace(-math.pi, math.pi, count, endpoint=False),
            aliases=tuple(int(k) for k in aliases),
            per_packet_frequency=bool(per_packet_frequency),
            pooling=pooling,
        )

    def snapshot_options(self) -> dict:
        """The keyword arguments of :func:`beacon_snapshots` in these settings."""
        return {
            "wavelength": self.wavelength,
            "mask": self.mask,
            "aliases": self.aliases,
            "per_packet_frequency": self.per_packet_frequency,
            "azimuths": self.azimuths,
        }


_bartlett_batch = jax.jit(jax.vmap(array_spectrum, in_axes=(0, None, None, None)))
_music_batch = jax.jit(jax.vmap(music_spectrum, in_axes=(0, None, None, None)))
_bartlett_pooled = jax.jit(array_spectrum)
_music_pooled = jax.jit(music_spectrum)


def _peak_compass(spectra, azimuths) -> np.ndarray:
    """Compass azimuth (radians) of the maximum of each spectrum ``[..., A]``."""
    return math_to_compass(azimuths[np.argmax(np.asarray(spectra), axis=-1)])


def _beacons_of(all_packets) -> list[int]:
    return sorted({int(b) for packets in all_packets for b in np.unique(packets.beacon_ids)})


def analyse_file(
    packets,
    settings: SnapshotSettings,
    aliases: Mapping[int, int] | None = None,
    beacons: Sequence[int] | None = None,
) -> dict:
    """Per beacon of one file (``packets``: a :class:`jaxloc.io.ble_uca.BleUcaPackets`):
    the compass azimuths (radians, device frame) of the per packet Bartlett and MUSIC
    peaks and of the pooled spectra, and the tone.

    ``aliases`` (``{beacon: k}``) fixes the tone alias per beacon (e.g. from
    :func:`choose_aliases`); ``None`` chooses it within this file. ``beacons``: the IDs
    to analyse (default: those in the file); IDs without packets are left out.

    Bartlett runs on one snapshot per packet, MUSIC on its 4 rotation snapshots. The
    spectra run once per file on all its packets (and the pooled ones on zero-padded
    ``[N, 8]`` snapshots: a zero snapshot adds nothing to a Bartlett mean or a
    covariance), so ``jit`` compiles once per file size, not once per beacon count.

    Returns ``{beacon: {"bartlett" [n], "music" [n], "pooled", "pooled_music",
    "frequency_hz" (median tone), "alias", "scores" {k: mean fit}, "fit" (mean manifold
    fit), "flipped_fraction"}}``.
    """
    positions = np.asarray(settings.antenna_positions)
    positions32 = jnp.asarray(positions, jnp.float32)
    azimuths = np.asarray(settings.azimuths)
    grid32 = jnp.asarray(azimuths, jnp.float32)
    wavelength = jnp.float32(settings.wavelength)
    num = packets.codes.shape[0]
    snapshots = np.zeros((num, NUM_ANTENNAS), np.complex64)
    rotations = np.zeros((num, NUM_SLOTS // 8, NUM_ANTENNAS), np.complex64)
    shots = {}
    for beacon in _beacons_of([packets]) if beacons is None else beacons:
        select = packets.beacon_ids == beacon
        if not np.any(select):
            continue
        alias = None if aliases is None else aliases[beacon]
        shots[beacon] = beacon_snapshots(
            packets, beacon, positions, alias=alias, **settings.snapshot_options()
        )
        snapshots[select] = shots[beacon]["snapshots"]
        rotations[select] = shots[beacon]["rotation_snapshots"]

    def peaks(spectrum, shots):  # compass azimuths of the spectra's maxima
        return _peak_compass(
            spectrum(jnp.asarray(shots), positions32, wavelength, grid32), azimuths
        )

    bartlett = peaks(_bartlett_batch, snapshots[:, None, :])
    music = peaks(_music_batch, rotations)
    result = {}
    for beacon, shot in shots.items():
        select = packets.beacon_ids == beacon
        if settings.pooling == "spectrum":
            pooled = float(peaks(_bartlett_pooled, np.where(select[:, None], snapshots, 0.0)))
            padded = np.where(select[:, None, None], rotations, 0.0).reshape(-1, 8)
            pooled_music = float(peaks(_music_pooled, padded))
        else:
            pooled = circular_median(bartlett[select])
            pooled_music = circular_median(music[select])
        result[beacon] = {
            "bartlett": bartlett[select],
            "music": music[select],
            "pooled": pooled,
            "pooled_music": pooled_music,
            "frequency_hz": float(np.median(shot["frequency"])),
            "alias": int(shot["alias"]),
            "scores": shot["scores"],
            "fit": float(np.mean(shot["fit"])),
            "flipped_fraction": shot["flipped_fraction"],
        }
    return result


def choose_aliases(
    all_packets, settings: SnapshotSettings, beacons: Sequence[int] | None = None
) -> dict[int, int]:
    """``{beacon: k}``: the tone alias per beacon (among ``settings.aliases``) maximising
    the mean manifold fit (:func:`beacon_snapshots`) summed over the files ``all_packets``,
    unsupervised. ``beacons``: the IDs (default: those in any file; an ID in no file gets
    the first alias)."""
    positions = np.asarray(settings.antenna_positions)
    beacons = _beacons_of(all_packets) if beacons is None else beacons
    totals = {b: dict.fromkeys(settings.aliases, 0.0) for b in beacons}
    for packets in all_packets:
        for beacon in beacons:
            if not np.any(packets.beacon_ids == beacon):
                continue
            options = settings.snapshot_options()
            shots = beacon_snapshots(packets, beacon, positions, **options)
            for k, score in shots["scores"].items():
                totals[beacon][k] += score
    return {b: max(scores, key=scores.get) for b, scores in totals.items()}


def _check_beacons(name: str, values: Mapping[int, float], found: Mapping[int, dict]) -> None:
    """A ValueError naming ``name`` unless it has a value for every beacon of ``found``."""
    missing = sorted(set(found) - set(values))
    if missing:
        raise ValueError(
            f"{name} must hold every beacon of found {sorted(found)}, missing {missing}"
        )


def leave_one_out_headings(
    found: Mapping[int, dict], truth: Mapping[int, float]
) -> dict[int, float]:
    """Per beacon ``b`` of ``found`` (:func:`analyse_file`): the receiver's heading offset
    (compass, radians) estimated from every packet of the OTHER beacons,

        h_b = arg mean_{o != b, packets i of o} exp(j (truth_o - bartlett_{o,i})),

    each packet weighing the same (:func:`jaxloc.metrics.circular_mean_difference`);
    0 where ``b`` is the only beacon. ``truth``: ``{beacon: true compass azimuth}``.
    ``bartlett_b + h_b`` is then beacon ``b``'s azimuth with the heading removed, by an
    estimate that never saw ``b``'s truth.

    Example:
        >>> found = {1: {"bartlett": np.array([0.1, 0.3])}, 2: {"bartlett": np.array([1.0])}}
        >>> headings = leave_one_out_headings(found, {1: 0.5, 2: 1.5})
        >>> {b: round(h, 3) for b, h in headings.items()}  # 1.5 - 1.0; mean of 0.4 and 0.2
        {1: 0.5, 2: 0.3}

    Raises:
        ValueError: ``truth`` lacks a beacon of ``found``.
    """
    _check_beacons("truth", truth, found)
    beacons = sorted(found)
    headings = {}
    for beacon in beacons:
        others = [o for o in beacons if o != beacon]
        if not others:
            headings[beacon] = 0.0
            continue
        offsets = np.concatenate([truth[o] - found[o]["bartlett"] for o in others])
        headings[beacon] = circular_mean_difference(offsets, 0.0)
    return headings


def aoa_errors(
    found: Mapping[int, dict], truth: Mapping[int, float], headings: Mapping[int, float]
) -> dict[int, dict]:
    """Per beacon of ``found`` (:func:`analyse_file`): its azimuths' errors against the
    true compass azimuths ``truth``, ``wrap(azimuth - truth_b)`` (radians): per packet
    ``bartlett``, ``music`` and ``heading_free`` (``bartlett_b + headings[b]``, e.g.
    :func:`leave_one_out_headings`), ``[n]`` each; and of the pooled azimuths
    ``pooled``, ``pooled_music`` and ``heading_free_pooled``.

    Example:
        >>> found = {1: {"bartlett": np.array([0.1, 0.3]), "music": np.array([0.2, 0.2]),
        ...              "pooled": 0.2, "pooled_music": 0.2}}
        >>> errors = aoa_errors(found, {1: 0.5}, {1: 0.25})
        >>> [round(float(e), 2) for e in errors[1]["heading_free"]], round(errors[1]["pooled"], 2)
        ([-0.15, 0.05], -0.3)

    Raises:
        ValueError: ``truth`` or ``headings`` lacks a beacon of ``found``.
    """
    _check_beacons("truth", truth, found)
    _check_beacons("headings", headings, found)
    errors = {}
    for beacon, item in found.items():
        true, heading = truth[beacon], headings[beacon]
        errors[beacon] = {
            "bartlett": wrap(item["bartlett"] - true),
            "music": wrap(item["music"] - true),
            "heading_free": wrap(item["bartlett"] + heading - true),
            "pooled": float(wrap(item["pooled"] - true)),
            "pooled_music": float(wrap(item["pooled_music"] - true)),
            "heading_free_pooled": float(wrap(item["pooled"] + heading - true)),
        }
    return errors


__all__ += ["aoa_errors", "leave_one_out_headings"]
