"""Deterministic procedural noise for the synthetic scenes, band-limited to the pixel footprint.

Textures are functions of a surface coordinate ``(a, b)`` in metres, so they are fixed on the
world and move exactly with the geometry. Each octave of the fractal sum is cubic-interpolated
value noise read from one large random lattice (``1024 x 1024``, drawn from the seed) with its own
rotation, offset and scale, so no pattern repeats: the lattice period of the coarsest octave is
kilometres and the octaves are mutually rotated.

Anti-aliasing is done by filtering, as a mip-map would: an octave fades out linearly as its
lattice cell shrinks from 4 to 2 pixel footprints (its mean is 0, so fading it gives the
filtered value), and hard pattern edges (mortar, tiles, lane markings) are drawn with
:func:`filtered_band`, the exact box filter of a 1-D step over the footprint.
"""

from __future__ import annotations

import math
from typing import Optional

import cv2
import numpy as np

#: Side of the random lattice, in cells.
LATTICE_SIZE = 1024
#: ``cv2.remap`` requires map dimensions below 32767: 1-D inputs are read in chunks of this.
_REMAP_CHUNK = 32000
#: An octave is fully present when its cell spans this many footprints, absent below half of it.
_LOD_FULL_CELLS = 4.0


def smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    """Hermite ramp from 0 at ``edge0`` to 1 at ``edge1`` (float32)."""
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0).astype(np.float32)
    return t * t * (3.0 - 2.0 * t)


def filtered_band(x: np.ndarray, centre: float, half_width: float, footprint: np.ndarray) -> np.ndarray:
    """Coverage in [0, 1] of the band ``|x - centre| < half_width`` over a box of size ``footprint``.

    This is the band's indicator convolved with a box of width ``footprint`` (metres, per sample),
    i.e. the anti-aliased value of a hard-edged line at that sample.
    """
    footprint = np.maximum(footprint, 1e-6)

    def integral(y):  # integral of the box filter's cumulative: clamp((y + f/2) / f, 0, 1)
        return np.clip(y / footprint + 0.5, 0.0, 1.0)

    low, high = centre - half_width, centre + half_width
    return (integral(x - low) - integral(x - high)).astype(np.float32)


def filtered_grid_lines(x: np.ndarray, period: float, half_width: float, footprint: np.ndarray) -> np.ndarray:
    """Coverage of lines of half-width ``half_width`` at every multiple of ``period`` (box-filtered).

    Where the footprint approaches the period the coverage tends to its mean ``2 half_width /
    period``, so distant grids turn into a flat tint instead of aliasing.
    """
    phase = x - np.floor(x / period + 0.5) * period  # distance to the nearest line, in [-p/2, p/2)
    near = filtered_band(phase, 0.0, half_width, footprint)
    mean = np.float32(2.0 * half_width / period)
    blend = smoothstep(0.25 * period, 0.5 * period, footprint)
    return near + (mean - near) * blend


def hash_cells(i: np.ndarray, j: np.ndarray, salt) -> np.ndarray:
    """A deterministic uniform value in [0, 1) per integer cell ``(i, j)`` (integer avalanche hash).

    ``salt`` (an int or an integer array broadcasting with ``i``) selects independent values.
    """
    h = (np.asarray(i, dtype=np.int64).astype(np.uint32) * np.uint32(0x9E3779B1)) ^ (
        np.asarray(j, dtype=np.int64).astype(np.uint32) * np.uint32(0x85EBCA77)
    )
    h ^= (np.asarray(salt, dtype=np.int64) & 0xFFFFFFFF).astype(np.uint32)
    h ^= h >> np.uint32(15)
    h *= np.uint32(0x2C1B3C6D)
    h ^= h >> np.uint32(12)
    h *= np.uint32(0x297A2D39)
    h ^= h >> np.uint32(15)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


class NoiseBank:
    """Fractal value noise with per-sample octave fading, deterministic given ``seed``.

    Args:
        seed: any non-negative integer; the same seed gives the same textures bit for bit.
    """

    def __init__(self, seed: int) -> None:
        rng = np.random.default_rng([int(seed), 0x5EED])
        lattice = rng.random((LATTICE_SIZE, LATTICE_SIZE), dtype=np.float32)
        self._lattice = (lattice - lattice.mean()) / lattice.std()  # zero mean, unit variance
        self._seed = int(seed)
        self._octave_frames: dict[tuple[int, int], tuple[float, float, float, float]] = {}

    def _octave_frame(self, salt: int, octave: int) -> tuple[float, float, float, float]:
        key = (salt, octave)
        if key not in self._octave_frames:
            rng = np.random.default_rng([self._seed, salt & 0xFFFFFFFF, octave])
            angle = rng.uniform(0.0, 2.0 * math.pi)
            offset_x, offset_y = rng.uniform(0.0, LATTICE_SIZE, size=2)
            self._octave_frames[key] = (math.cos(angle), math.sin(angle), offset_x, offset_y)
        return self._octave_frames[key]

    def _sample(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Cubic interpolation of the (wrapping) lattice at float32 lattice coordinates ``(N,)``."""
        count = x.size
        values = np.empty(count, np.float32)
        for start in range(0, count, _REMAP_CHUNK):
            stop = min(count, start + _REMAP_CHUNK)
            values[start:stop] = cv2.remap(
                self._lattice, x[None, start:stop], y[None, start:stop], cv2.INTER_CUBIC,
                borderMode=cv2.BORDER_WRAP,
            )[0]
        return values

    def fbm(
        self,
        a: np.ndarray,
        b: np.ndarray,
        salt: int,
        largest_cell: float,
        smallest_cell: float,
        footprint: Optional[np.ndarray] = None,
        gain: float = 0.55,
        stretch: float = 1.0,
    ) -> np.ndarray:
        """Fractal sum of value-noise octaves, roughly zero mean and unit standard deviation.

        Args:
            a, b: ``(N,)`` surface coordinates in metres (float64 for large values).
            salt: selects an independent field.
            largest_cell, smallest_cell: lattice cell sizes (metres) of the first and last octave;
                cells halve from one octave to the next.
            footprint: ``(N,)`` pixel footprint (metres) per sample; an octave fades linearly from
                full strength at 4 footprints per cell to nothing at 2. None keeps every octave.
            gain: amplitude ratio between successive octaves.
            stretch: anisotropy, cells are ``stretch`` times longer along ``a`` (streaks).

        Returns:
            float32 array ``(N,)``.
        """
        a = np.asarray(a, dtype=np.float64).ravel()
        b = np.asarray(b, dtype=np.float64).ravel()
        total = np.zeros(a.shape, np.float32)
        if a.size == 0:
            return total
        # Lattice coordinates relative to a reference sample stay small enough for float32;
        # the reference's own (large) offset is folded into a float64 scalar per octave.
        a0, b0 = math.floor(a[0]), math.floor(b[0])
        local_a = (a - a0).astype(np.float32)
        local_b = (b - b0).astype(np.float32)
        if footprint is not None:
            inverse_footprint = 1.0 / np.maximum(np.asarray(footprint, np.float32).ravel(), 1e-6)
            finest, coarsest = float(inverse_footprint.max()), float(inverse_footprint.min())
        norm = 0.0
        amplitude = 1.0
        cell = largest_cell
        octave = 0
        full, empty = _LOD_FULL_CELLS, 0.5 * _LOD_FULL_CELLS
        while cell >= smallest_cell * 0.999:
            norm += amplitude * amplitude
            weight = None
            if footprint is not None:
                if cell * finest <= empty:  # too fine everywhere: filtered away
                    amplitude *= gain
                    cell *= 0.5
                    octave += 1
                    continue
                if cell * coarsest < full:
                    weight = np.clip(inverse_footprint * np.float32(cell / empty) - 1.0, 0.0, 1.0)
            self._add_octave(total, (local_a, local_b), (a0, b0), (salt, octave), cell, stretch, amplitude, weight)
            amplitude *= gain
            cell *= 0.5
            octave += 1
        return total * np.float32(1.0 / math.sqrt(norm))

    def _add_octave(self, total: np.ndarray, local: tuple, origin: tuple, field: tuple, cell: float, stretch: float,
                    amplitude: float, weight: Optional[np.ndarray]) -> None:
        """Adds one octave of :meth:`fbm` (cells of ``cell`` metres, ``stretch`` times longer
        along ``a``) to ``total``, times ``weight`` where the footprint fades it.

        ``local`` are the float32 coordinates relative to the integer ``origin`` ``(a0, b0)``;
        ``field`` is ``(salt, octave)``, which picks the octave's rotation and offset.
        """
        local_a, local_b = local
        a0, b0 = origin
        cos_a, sin_a, offset_x, offset_y = self._octave_frame(*field)
        scale_a, scale_b = 1.0 / (cell * stretch), 1.0 / cell
        shift_x = math.fmod(cos_a * a0 * scale_a - sin_a * b0 * scale_b + offset_x, LATTICE_SIZE)
        shift_y = math.fmod(sin_a * a0 * scale_a + cos_a * b0 * scale_b + offset_y, LATTICE_SIZE)
        subset = None
        if weight is not None:
            subset = np.flatnonzero(weight)
            if 2 * subset.size > weight.size:
                subset = None  # cheaper to evaluate everywhere than to gather
        part_a = local_a if subset is None else local_a[subset]
        part_b = local_b if subset is None else local_b[subset]
        x = part_a * np.float32(cos_a * scale_a) - part_b * np.float32(sin_a * scale_b) + np.float32(shift_x)
        y = part_a * np.float32(sin_a * scale_a) + part_b * np.float32(cos_a * scale_b) + np.float32(shift_y)
        values = self._sample(x, y) * np.float32(amplitude)
        if weight is None:
            total += values
        elif subset is None:
            total += weight * values
        else:
            total[subset] += weight[subset] * values
