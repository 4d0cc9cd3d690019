"""Calibrating a two-antenna pair (separation and phase offset) from twists with known AoA.

A device with two antennas ``separation`` apart, antenna 2 with an unknown hardware
phase offset ``delta``, is twisted in front of access points at known azimuths
``alpha_0`` (device frame). Its relative channel ``h^_i = h_2i conj(h_1i)``
(:func:`jaxloc.features.aoa.relative_channels`) at orientation ``phi_i`` is, without
noise or multipath, ``|g|^2 exp(j (delta + k r cos(alpha_0 - phi_i)))``, with
``k = 2 pi / lambda`` (the twist of Kumar et al., Ubicarse, MobiCom 2014). The loss is
one minus the *coherent* matched-filter response at the known azimuth, averaged over
the twists and access points:

    L(r, delta) = 1 - mean_{t, a} Re[e^{-j delta} (1/n) sum_i h^_i e^{-j k r cos(alpha_0 - phi_i)}]
                      / ((1/n) sum_i |h^_i|)

Its modulus is the (unnormalised) SAR spectrum value at the true azimuth, which fixes
``r``; its phase fixes ``delta`` (the SAR spectrum itself is blind to ``delta``). The
parameters are stored unconstrained, ``{"log_separation", "phase_offset"}``, and fitted
by Adam (:func:`fit_antenna_pair`).

Shapes: ``T`` twists, ``K`` access points, ``N`` snapshots; relative channels
``[T, K, N]``, orientations ``[T, N]``, true azimuths ``[T, K]``.

Example:
    >>> true_aoa = jnp.array([[0.3, -1.2, 2.0], [1.0, -2.5, 0.1]])          # [T, K]
    >>> orientations = jnp.stack([jnp.linspace(0.0, 1.5 * jnp.pi, 100)] * 2)  # [T, N]
    >>> k_r = 2 * jnp.pi / 0.06 * 0.06              # 5 GHz, a pair 6 cm apart: k r = 2 pi
    >>> phase = k_r * jnp.cos(true_aoa[..., None] - orientations[:, None, :])
    >>> relative = jnp.exp(1j * (phase + 0.7))      # noise-free, phase offset 0.7 rad
    >>> data = PairData(relative, orientations, true_aoa, wavelength=0.06)
    >>> result = fit_antenna_pair(data, separation=0.08, phase_offset=0.0, steps=200,
    ...                           learning_rate=0.02)
    >>> {name: round(value, 3) for name, value in pair_parameters(result.params).items()}
    {'separation_m': 0.06, 'phase_offset_rad': 0.7}
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Complex, Float

from jaxloc._validation import static_int, static_number
from jaxloc.features.aoa import sar_spectrum
from jaxloc.geometry import wrap_angle
from jaxloc.metrics import angle_errors

__all__ = [
    "PairData",
    "PairFit",
    "coherent_pair_loss",
    "fit_antenna_pair",
    "pair_error_medians",
    "pair_errors",
    "pair_parameters",
    "pair_params",
]


class PairData(NamedTuple):
    """Twists with known AoA: relative channels, gyroscope orientations, true azimuths and
    the wavelength (metres, static)."""

    relative: Complex[Array, "T K N"]
    orientations: Float[Array, "T N"]
    true_aoa: Float[Array, "T K"]
    wavelength: float


def pair_params(separation: float, phase_offset: float) -> dict[str, Array]:
    """Unconstrained parameters ``{"log_separation", "phase_offset"}`` (float32)."""
    return {
        "log_separation": jnp.log(jnp.float32(separation)),
        "phase_offset": jnp.float32(phase_offset),
    }


def pair_parameters(params: dict) -> dict[str, float]:
    """Readable values of :func:`pair_params`: ``separation_m`` and ``phase_offset_rad``
    (wrapped to ``[-pi, pi]``)."""
    return {
        "separation_m": float(np.exp(np.asarray(params["log_separation"]))),
        "phase_offset_rad": float(wrap_angle(params["phase_offset"])),
    }


def coherent_pair_loss(params: dict, data: PairData) -> Float[Array, ""]:
    """The coherent matched-filter loss ``L(r, delta)`` of the module docstring."""
    separation = jnp.exp(params["log_separation"])
    delta = params["phase_offset"]
    phase = (2.0 * math.pi / data.wavelength) * separation * jnp.cos(
        data.true_aoa[..., None] - data.orientations[:, None, :]
    ) + delta  # [T, K, N]
    h_re, h_im = jnp.real(data.relative), jnp.imag(data.relative)
    response = jnp.mean(h_re * jnp.cos(phase) + h_im * jnp.sin(phase), axis=-1)
    energy = jnp.mean(jnp.abs(data.relative), axis=-1)
    return 1.0 - jnp.mean(response / jnp.maximum(energy, 1e-12))


class PairFit(NamedTuple):
    """Fitted :func:`pair_params` and the record: ``losses [steps]`` before each update
    (``losses[0]`` is the starting loss) and the loss of the returned parameters."""

    params: dict
    losses: np.ndarray
    final_loss: float


@functools.partial(jax.jit, static_argnames=("wavelength", "steps", "learning_rate"))
def _adam(params, relative, orientations, true_aoa, wavelength, steps, learning_rate):
    data = PairData(relative, orientations, true_aoa, wavelength)
    optimizer = optax.adam(learning_rate)

    def step(carry, _):
        params, state = carry
        value, grads = jax.value_and_grad(coherent_pair_loss)(params, data)
        updates, state = optimizer.update(grads, state, params)
        return (optax.apply_updates(params, updates), state), value

    (params, _), losses = jax.lax.scan(step, (params, optimizer.init(params)), None, steps)
    return params, losses


def fit_antenna_pair(
    data: PairData,
    separation: float,
    phase_offset: float,
    steps: int,
    learning_rate: float,
) -> PairFit:
    """``steps`` Adam updates (optax, ``learning_rate``) of :func:`coherent_pair_loss` from
    the start values ``separation`` (metres) and ``phase_offset`` (radians), in one
    compiled ``lax.scan`` (the data are its arguments; compiled once per shapes,
    ``steps``, ``learning_rate`` and wavelength). :func:`pair_parameters` of
    ``result.params`` gives the learned values.

    Raises:
        ValueError: ``steps`` not a positive integer, ``learning_rate`` not positive.
    """
    steps = static_int("fit_antenna_pair steps", steps)
    learning_rate = static_number(
        "fit_antenna_pair learning_rate", learning_rate, low=0.0, low_open=True
    )
    params, losses = _adam(
        pair_params(separation, phase_offset), data.relative, data.orientations,
        data.true_aoa, float(data.wavelength), steps, float(learning_rate),
    )  # fmt: skip
    return PairFit(params, np.asarray(losses), float(coherent_pair_loss(params, data)))


@functools.partial(jax.jit, static_argnames=("wavelength",))
def pair_errors(
    relative: Complex[Array, "T K N"],
    orientations: Float[Array, "T N"],
    true_aoa: Float[Array, "T K"],
    still: Complex[Array, "T K"],
    separation: Float[Array, ""],
    phase_offset: Float[Array, ""],
    azimuths: Float[Array, "A"],
    wavelength: float,
) -> tuple[Float[Array, "T K"], Float[Array, "T K"]]:
    """What a calibration buys, per twist and access point (radians):

    - the AoA error of the SAR spectrum's top grid azimuth
      (:func:`~jaxloc.features.aoa.sar_spectrum` with ``radius = separation``);
    - the phase-model residual of the pair held *still*,
      ``|wrap(arg(sum_i h^_i) - delta - k r cos(alpha_0))|`` (``still`` the sum of its
      relative channels): what a phase-difference AoA of the pair relies on.
    """

    def sar_one(h, orientation, truth):
        spectrum = sar_spectrum(h, orientation, separation, wavelength, azimuths)
        return angle_errors(azimuths[jnp.argmax(spectrum)], truth)

    sar = jax.vmap(jax.vmap(sar_one, in_axes=(0, None, 0)))(relative, orientations, true_aoa)
    measured = jnp.arctan2(jnp.imag(still), jnp.real(still))
    model = phase_offset + (2.0 * math.pi / wavelength) * separation * jnp.cos(true_aoa)
    return sar, jnp.abs(wrap_angle(measured - model))


def pair_error_medians(
    relative: Complex[Array, "T K N"],
    orientations: Float[Array, "T N"],
    true_aoa: Float[Array, "T K"],
    still: Complex[Array, "T K"],
    separation: float,
    phase_offset: float,
    azimuths: Float[Array, "A"],
    wavelength: float,
) -> dict[str, float]:
    """The medians of :func:`pair_errors` over twists and access points, in degrees:
    ``sar_median_aoa_error_deg`` and ``static_pair_median_phase_residual_deg``."""
    sar, phase = pair_errors(
        relative, orientations, true_aoa, still, jnp.float32(separation),
        jnp.float32(phase_offset), azimuths, wavelength=float(wavelength),
    )  # fmt: skip
    return {
        "sar_median_aoa_error_deg": float(np.degrees(np.median(np.asarray(sar)))),
        "static_pair_median_phase_residual_deg": float(np.degrees(np.median(np.asarray(phase)))),
    }
