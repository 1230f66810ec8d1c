"""Surface colours of the street: procedural, deterministic, filtered to the pixel footprint.

Every regular pattern (paving tiles, bricks, windows, lane markings) is modulated by noise (per
tile / per brick tones, wear, weathering), so no two patches look alike and the photometric
loss has a unique answer at every scale the motion spans. ``footprint`` arguments are the major
axis of a pixel's footprint on the surface (metres: ``t |d| / (f cos incidence)``), used for
noise and for patterns that vary along the viewing direction; the ``*_across`` footprints are the
minor axis (``t |d| / f``), used for edges that run along the viewing direction (lane lines on
the road, horizontal edges on a facade seen at a grazing angle); see :mod:`.noise`.

All functions return float32 ``(N, 3)`` colours in [0, 1] for ``N`` hit samples.
"""

from __future__ import annotations

import numpy as np

from .layout import FACADE_OFFSET, LANE_WIDTH, ROAD_HALF_WIDTH, CarShape, StreetLayout
from .noise import NoiseBank, filtered_band, filtered_grid_lines, hash_cells, smoothstep

ASPHALT_TINT = np.array([0.95, 0.97, 1.0], np.float32)
PAVING_TINT = np.array([1.0, 0.95, 0.88], np.float32)
MARKING_COLOUR = np.array([0.86, 0.86, 0.80], np.float32)
GLASS_COLOUR = np.array([0.10, 0.12, 0.16], np.float32)
TYRE_COLOUR = np.array([0.05, 0.05, 0.055], np.float32)
SKY_HORIZON = np.array([0.80, 0.85, 0.92], np.float32)
SKY_ZENITH = np.array([0.33, 0.52, 0.84], np.float32)
CLOUD_COLOUR = np.array([0.96, 0.96, 0.98], np.float32)


def _mix(a: np.ndarray, b: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """``a + (b - a) * weight`` with ``weight (N,)`` broadcast over colour channels."""
    return a + (b - a) * weight[:, None]


def _detail_fade(period: float, footprint: np.ndarray) -> np.ndarray:
    """1 where a pattern of ``period`` metres is resolved, fading to 0 as it nears the Nyquist limit."""
    return smoothstep(2.0, 4.0, period / np.maximum(footprint, 1e-6))


class StreetShader:
    """Colours of the ground, facades, poles, cars and sky of one sequence."""

    def __init__(self, layout: StreetLayout, noise: NoiseBank) -> None:
        self.layout = layout
        self.noise = noise
        buildings = layout.buildings
        self._building_colour = np.array([b.colour for b in buildings], np.float32).reshape(-1, 3)
        self._brick = np.array([b.brick_size for b in buildings], np.float64).reshape(-1, 2)
        self._floor = np.array([b.floor_height for b in buildings], np.float64)
        self._spacing = np.array([b.window_spacing for b in buildings], np.float64)
        self._salt = np.array([b.salt for b in buildings], np.int64)
        self._arc_start = np.array(
            [float(layout.road.wall_arc_length(b.s_start, b.side * FACADE_OFFSET)) for b in buildings], np.float64
        )

    def lighting(self, normals: np.ndarray) -> np.ndarray:
        """Diffuse light ``(N,)``: ambient 0.55 plus 0.45 of the sun's cosine (``normals (N, 3)``, unit)."""
        cosine = normals @ self.layout.sun_direction
        return (0.55 + 0.45 * np.clip(cosine, 0.0, 1.0)).astype(np.float32)

    def ground(self, s: np.ndarray, l: np.ndarray, footprint: np.ndarray, footprint_across: np.ndarray) -> np.ndarray:
        noise = self.noise
        asphalt = (
            0.30
            + 0.07 * noise.fbm(s, l, 11, 3.0, 0.006, footprint, gain=0.72)  # grain at every scale
            + 0.035 * noise.fbm(s, l, 12, 24.0, 3.0, footprint)  # repaired patches
            + 0.06 * noise.fbm(s, l, 14, 0.25, 0.006, footprint, gain=0.85)  # gravel grain
        )
        colour = asphalt[:, None] * ASPHALT_TINT

        # Lane markings: solid centre and edge lines (0 and 2 lane widths out), dashed lane dividers
        # (1 lane width out), worn by noise.
        distance = np.abs(l)
        dash_phase = np.mod(s, 9.0)
        dashes = (
            filtered_band(dash_phase, 1.5, 1.5, footprint) * filtered_band(distance, LANE_WIDTH, 0.06, footprint_across)
        )
        solid = (
            filtered_band(distance, 0.12, 0.06, footprint_across)
            + filtered_band(distance, 2.0 * LANE_WIDTH, 0.08, footprint_across)
        )
        marked = np.flatnonzero(dashes + solid)
        if marked.size:
            wear = np.clip(0.7 + 0.6 * noise.fbm(s[marked], l[marked], 13, 1.5, 0.03, footprint[marked]), 0.0, 1.0)
            marking = np.clip(dashes[marked] + solid[marked], 0.0, 1.0) * wear
            colour[marked] = _mix(colour[marked], MARKING_COLOUR, marking)

        # Sidewalk: paving tiles with per-tile tone and grout, on a noisy base.
        sidewalk = (distance > ROAD_HALF_WIDTH) & (distance < FACADE_OFFSET + 0.01)
        if np.any(sidewalk):
            ss, ll, fp, fp_across = s[sidewalk], l[sidewalk], footprint[sidewalk], footprint_across[sidewalk]
            tile = 0.5
            tone = hash_cells(np.floor(ss / tile), np.floor(ll / tile), 21)
            tone = 1.0 + 0.25 * (tone - 0.5) * _detail_fade(tile, fp)
            grout = np.maximum(
                filtered_grid_lines(ss, tile, 0.012, fp), filtered_grid_lines(ll, tile, 0.012, fp_across)
            )
            base = 0.52 + 0.06 * noise.fbm(ss, ll, 22, 1.0, 0.006, fp)
            value = base * tone * (1.0 - 0.45 * grout)
            curb = filtered_band(np.abs(ll), ROAD_HALF_WIDTH + 0.08, 0.08, fp_across)
            value = value + (0.72 - value) * curb
            colour[sidewalk] = value[:, None] * PAVING_TINT
        return np.clip(colour, 0.0, 1.0)

    def facade(
        self, building: np.ndarray, arc: np.ndarray, height: np.ndarray, footprint: np.ndarray,
        footprint_across: np.ndarray,
    ) -> np.ndarray:
        """Brick walls with windows; ``arc`` is the arc length along the wall, ``height`` above ground."""
        noise = self.noise
        local = arc - self._arc_start[building]
        brick_w, brick_h = self._brick[building, 0], self._brick[building, 1]
        salt = self._salt[building]
        row = np.floor(height / brick_h)
        shifted = local + 0.5 * brick_w * np.mod(row, 2.0)
        column = np.floor(shifted / brick_w)
        fade = _detail_fade(0.07, footprint)
        brick_tone = 1.0 + 0.3 * (hash_cells(row, column, salt) - 0.5) * fade
        mortar = np.maximum(
            _grid_lines_varying(height, brick_h, 0.005, footprint_across),
            _grid_lines_varying(shifted, brick_w, 0.005, footprint),
        )
        weathering = 1.0 + 0.22 * noise.fbm(arc, height, 31, 4.0, 0.01, footprint)
        grime = 0.8 + 0.2 * smoothstep(0.0, 0.8, height)
        wall_value = (brick_tone * (1.0 - 0.4 * mortar) * weathering * grime).astype(np.float32)
        colour = self._building_colour[building] * wall_value[:, None]

        floor = self._floor[building]
        spacing = self._spacing[building]
        storey = np.floor((height - 1.0) / floor)
        in_storey = height - 1.0 - storey * floor
        across = np.mod(local - 0.6, spacing)
        window = (
            _band_varying(in_storey, 0.55 * floor, 0.27 * floor, footprint_across)
            * _band_varying(across, 0.5 * spacing, 0.22 * spacing, footprint)
            * (storey >= 0)
        ).astype(np.float32)
        glazed = np.flatnonzero(window)
        if glazed.size:
            reflection = noise.fbm(arc[glazed], height[glazed], 32, 3.0, 0.05, footprint[glazed])
            glass = GLASS_COLOUR * (1.0 + 0.9 * np.clip(reflection, -1.0, 2.0))[:, None]
            colour[glazed] = _mix(colour[glazed], glass, window[glazed])
        return np.clip(colour, 0.0, 1.0)

    def pole(self, around: np.ndarray, height: np.ndarray, footprint: np.ndarray, salt: int) -> np.ndarray:
        """Painted metal: vertical streaks, rust patches and a dark foot."""
        noise = self.noise
        value = (
            0.42
            + 0.05 * noise.fbm(height, around, salt, 0.6, 0.004, footprint, stretch=4.0)
            + 0.06 * noise.fbm(height, around, salt + 1, 1.5, 0.05, footprint)
        )
        value = value * (0.6 + 0.4 * smoothstep(0.0, 0.4, height))
        return np.clip(value[:, None] * np.array([0.95, 1.0, 0.97], np.float32), 0.0, 1.0)

    def cars(
        self,
        shapes: list[CarShape],
        car: np.ndarray,
        local: np.ndarray,
        axis: np.ndarray,
        sign: np.ndarray,
        is_cabin: np.ndarray,
        footprint: np.ndarray,
    ) -> np.ndarray:
        """Car paint with dirt and reflections, tyres on the sides, lights, glass on the cabin.

        All visible cars are shaded in one call; each car's texture is a different window of the
        same noise fields (offset by its salt).

        Args:
            shapes: the cars' shapes.
            car: ``(N,)`` index into ``shapes`` per sample.
            local: ``(N, 3)`` hit points in the car frame (x right, y down, z forward, metres).
            axis, sign: ``(N,)`` the face hit: normal along car axis ``axis`` with sign ``sign``.
            is_cabin: ``(N,)`` True for the cabin box.
        """
        noise = self.noise
        body_colour = np.array([shape.colour for shape in shapes], np.float32)[car]
        length = np.array([shape.length for shape in shapes])[car]
        width = np.array([shape.width for shape in shapes])[car]
        body_height = np.array([shape.body_height for shape in shapes])[car]
        offset = np.array([float(shape.salt % 4096) * 53.0 for shape in shapes])[car]
        x, y, z = local[:, 0], local[:, 1], local[:, 2]
        # Face coordinates: along the face's horizontal direction, then y (or z on the roof).
        face_a = np.where(axis == 0, z, x) + 7.0 * axis + 3.0 * sign + offset
        face_b = np.where(axis == 1, z, y)
        paint = 0.92 + 0.10 * noise.fbm(face_a, face_b, 51, 1.2, 0.006, footprint)
        reflection = 0.18 * smoothstep(0.2, 1.2, noise.fbm(face_a, face_b, 52, 2.5, 0.2, footprint, stretch=3.0))
        colour = body_colour * paint[:, None] + reflection[:, None]

        side = (axis == 0) & ~is_cabin
        wheel_z = 0.34 * length
        radius = 0.33
        distance = np.minimum(np.hypot(z - wheel_z, y + radius), np.hypot(z + wheel_z, y + radius))
        tyre = (filtered_band(distance, 0.0, radius, footprint) * side).astype(np.float32)
        hub = 0.25 + 0.2 * filtered_band(distance, 0.0, 0.16, footprint)
        colour = _mix(colour, TYRE_COLOUR * (1.0 + 4.0 * hub)[:, None], tyre)

        ends = (axis == 2) & ~is_cabin
        lamp_y = filtered_band(y, -0.72 * body_height, 0.08, footprint)
        lamp_x = filtered_band(np.abs(x), 0.36 * width, 0.11, footprint)
        lamp = (lamp_y * lamp_x * ends).astype(np.float32)
        lamp_colour = np.where((sign > 0)[:, None], np.array([0.95, 0.93, 0.8], np.float32),
                               np.array([0.75, 0.06, 0.05], np.float32))
        colour = _mix(colour, lamp_colour, lamp)

        glazed = np.flatnonzero(is_cabin & (axis != 1))
        if glazed.size:
            reflection = noise.fbm(face_a[glazed], face_b[glazed], 53, 1.0, 0.03, footprint[glazed])
            colour[glazed] = GLASS_COLOUR * (1.0 + 1.2 * np.clip(reflection, -0.8, 2.0))[:, None]
        return np.clip(colour, 0.0, 1.0).astype(np.float32)

    def sky(self, directions: np.ndarray, focal: float) -> np.ndarray:
        """Sky at infinity: a vertical gradient and clouds on a plane 1.5 km up (``directions (N, 3)``)."""
        unit = directions / np.linalg.norm(directions, axis=-1, keepdims=True)
        elevation = -unit[:, 1]
        colour = _mix(np.broadcast_to(SKY_HORIZON, unit.shape), SKY_ZENITH, smoothstep(0.0, 0.6, elevation))
        up = np.maximum(elevation, 0.02)
        plane_x, plane_z = 1500.0 * unit[:, 0] / up, 1500.0 * unit[:, 2] / up
        footprint = 1500.0 / (up * up * focal)
        cloud = smoothstep(-0.1, 1.3, self.noise.fbm(plane_x, plane_z, 41, 900.0, 15.0, footprint))
        cloud = cloud * smoothstep(0.02, 0.12, elevation)
        return _mix(colour, CLOUD_COLOUR, cloud).astype(np.float32)


def _band_varying(x, centre, half_width, footprint):
    """:func:`filtered_band` with per-sample ``centre`` and ``half_width``."""
    footprint = np.maximum(footprint, 1e-6)
    low, high = centre - half_width, centre + half_width
    return np.clip((x - low) / footprint + 0.5, 0.0, 1.0) - np.clip((x - high) / footprint + 0.5, 0.0, 1.0)


def _grid_lines_varying(x, period, half_width, footprint):
    """:func:`filtered_grid_lines` with a per-sample ``period``."""
    phase = x - np.floor(x / period + 0.5) * period
    near = _band_varying(phase, 0.0, half_width, footprint)
    mean = 2.0 * half_width / period
    blend = smoothstep(0.25, 0.5, footprint / period)
    return (near + (mean - near) * blend).astype(np.float32)
