"""Procedural texture tiles for the world builders (``[size, size, 3]`` NumPy, values in
``[0, 1]``; they multiply a wall's base colour)."""

from __future__ import annotations

import math

import numpy as np


def _plain(size: int) -> np.ndarray:
    return np.ones((size, size, 3))


def _speckle(rng: np.random.Generator, size: int, depth: float) -> np.ndarray:
    """Fine random texture (stucco, asphalt): values in ``[1 - depth, 1]``, grey."""
    return np.repeat(1.0 - depth * rng.uniform(size=(size, size, 1)), 3, axis=2)


def _window_bay(rng: np.random.Generator, size: int) -> np.ndarray:
    """One facade bay: plain wall around a dark, bluish window (tile = bay x storey)."""
    tile = _speckle(rng, size, 0.08)
    width = rng.uniform(0.35, 0.6)
    top, bottom = rng.uniform(0.15, 0.3), rng.uniform(0.65, 0.8)
    c0, c1 = int(size * (0.5 - width / 2)), int(math.ceil(size * (0.5 + width / 2)))
    r0, r1 = int(size * top), int(math.ceil(size * bottom))
    glass = np.array([0.35, 0.42, 0.55]) * rng.uniform(0.7, 1.2)
    tile[r0:r1, c0:c1] = glass
    tile[r0:r1, (c0 + c1) // 2] = 0.9  # mullion
    return tile


def _wallpaper(rng: np.random.Generator, size: int) -> np.ndarray:
    """Vertical stripes of two tones."""
    period = int(rng.integers(3, 8))
    stripes = (np.arange(size) // period) % 2
    tone = 1.0 - rng.uniform(0.1, 0.3) * stripes
    return np.broadcast_to(tone[None, :, None], (size, size, 3)).copy()


def _floor_tiles(size: int) -> np.ndarray:
    tile = np.full((size, size, 3), 0.95)
    tile[0, :] = tile[:, 0] = 0.6
    return tile


def _door(size: int) -> np.ndarray:
    """A panelled door (the tile is the whole door): frame, two panels, a handle."""
    rows, cols = np.mgrid[0:size, 0:size] / size
    tone = 0.95 - 0.05 * np.sin(40 * cols + 3 * np.sin(8 * rows))  # wood grain
    frame = (cols < 0.08) | (cols > 0.92) | (rows < 0.05)
    panel = (cols > 0.2) & (cols < 0.8) & (((rows > 0.12) & (rows < 0.45)) | (rows > 0.55))
    panel &= rows < 0.92
    tone = np.where(frame, 0.55, np.where(panel, 0.8, tone))
    handle = (np.abs(cols - 0.82) < 0.05) & (np.abs(rows - 0.5) < 0.03)
    tone = np.where(handle, 0.25, tone)
    return np.repeat(tone[..., None], 3, axis=2)


def _poster(rng: np.random.Generator, size: int) -> np.ndarray:
    """A poster: light paper, a few coloured blocks and lines of 'text'."""
    tile = np.ones((size, size, 3)) * rng.uniform(0.85, 1.0, size=3)
    for _ in range(int(rng.integers(2, 5))):
        r0, c0 = rng.integers(0, size - 4, size=2)
        r1, c1 = r0 + rng.integers(3, size // 2), c0 + rng.integers(3, size // 2)
        tile[r0:r1, c0:c1] = rng.uniform(0.05, 0.95, size=3)
    text = np.arange(size) % 4 == 0
    tile[(np.arange(size) > int(0.75 * size)) & text, size // 8 : 7 * size // 8] = 0.2
    return tile


def _soften(textures: np.ndarray, contrast: float) -> np.ndarray:
    """Blend textures towards plain: ``1 - contrast (1 - t)``."""
    return 1.0 - contrast * (1.0 - textures)
