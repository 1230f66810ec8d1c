"""What a synthetic street contains, drawn once per sequence from its seed.

Cross-section (lateral offset ``l`` in metres, positive to the right; traffic drives on the
right): two lanes each way of ``LANE_WIDTH`` = 3.5 m, centred at ``±1.75`` and ``±5.25``, parking
strips out to ``±8.5``, sidewalks out to the facades at ``±FACADE_OFFSET``. The camera car drives
in lane ``+1.75``; cars in the same direction use lane ``+5.25`` (so nobody runs into the camera),
oncoming cars the lanes at ``-1.75`` / ``-5.25``, and crossing cars drive through the side streets
(gaps between buildings).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .road import Road

#: Width of a lane, metres; lane centres sit at odd multiples of half of it.
LANE_WIDTH = 3.5
CAMERA_LANE = 0.5 * LANE_WIDTH  # 1.75: inner lane on the right
SAME_DIRECTION_LANE = 1.5 * LANE_WIDTH  # 5.25: outer lane on the right
ONCOMING_LANES = (-CAMERA_LANE, -SAME_DIRECTION_LANE)
ROAD_HALF_WIDTH = 8.5
PARKING_OFFSET = 7.65
POLE_OFFSET = 9.3
FACADE_OFFSET = 11.5

#: Body colours of cars (linear RGB in [0, 1]).
CAR_PALETTE = np.array(
    [
        [0.62, 0.08, 0.07], [0.10, 0.18, 0.50], [0.80, 0.80, 0.78], [0.07, 0.07, 0.08],
        [0.52, 0.54, 0.56], [0.12, 0.36, 0.18], [0.80, 0.56, 0.12], [0.36, 0.22, 0.14],
        [0.25, 0.45, 0.62], [0.70, 0.68, 0.55],
    ],
    dtype=np.float32,
)


@dataclass(frozen=True)
class Building:
    """A facade segment ``s_start <= s < s_end`` on one side (``side`` = -1 left, +1 right)."""

    side: int
    s_start: float
    s_end: float
    height: float
    colour: tuple[float, float, float]
    brick_size: tuple[float, float]
    floor_height: float
    window_spacing: float
    salt: int


@dataclass(frozen=True)
class Pole:
    """A vertical cylinder standing on the ground at road coordinates ``(s, l)``."""

    s: float
    l: float
    radius: float
    height: float
    salt: int


@dataclass(frozen=True)
class CarShape:
    """Size (metres) and look of a car: a body box and a cabin box (car frame: x right, y down, z forward)."""

    length: float
    width: float
    body_height: float
    cabin_height: float
    colour: tuple[float, float, float]
    salt: int

    def boxes(self) -> np.ndarray:
        """``(2, 2, 3)`` axis-aligned boxes ``[[min xyz], [max xyz]]`` of body and cabin, car frame."""
        half_w, half_l = 0.5 * self.width, 0.5 * self.length
        body = [[-half_w, -self.body_height, -half_l], [half_w, -0.12, half_l]]
        cabin_top = -(self.body_height + self.cabin_height)
        cabin = [
            [-0.46 * self.width, cabin_top, -0.30 * self.length],
            [0.46 * self.width, -self.body_height, 0.20 * self.length],
        ]
        return np.array([body, cabin], dtype=np.float64)


@dataclass(frozen=True)
class ParkedCar:
    s: float
    l: float
    heading_offset: float
    shape: CarShape


@dataclass(frozen=True)
class Mover:
    """A car that moves on its own.

    ``kind`` is ``"same"`` (lane ``+5.25``, speed ``speed`` m/frame along the road),
    ``"oncoming"`` (a left lane, driving towards the camera) or ``"crossing"`` (through a side
    street, ``speed`` m/frame across the road). Cars that leave the window around the camera
    re-enter at its other end (``phase`` sets where a car starts in its cycle).
    """

    kind: str
    lane: float
    speed: float
    phase: float
    shape: CarShape


@dataclass
class StreetLayout:
    """Everything static and moving in one sequence's street."""

    road: Road
    buildings: list[Building]
    side_streets: list[float]
    poles: list[Pole]
    parked_cars: list[ParkedCar]
    movers: list[Mover]
    sun_direction: np.ndarray
    building_starts: dict[int, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for side in (-1, 1):
            starts = [b.s_start for b in self.buildings if b.side == side]
            self.building_starts[side] = np.asarray(starts, dtype=np.float64)

    def buildings_on(self, side: int) -> list[Building]:
        return [b for b in self.buildings if b.side == side]


def _random_car_shape(rng: np.random.Generator, salt: int) -> CarShape:
    colour = CAR_PALETTE[rng.integers(len(CAR_PALETTE))] * rng.uniform(0.85, 1.1)
    return CarShape(
        length=float(rng.uniform(3.8, 4.8)),
        width=float(rng.uniform(1.7, 1.9)),
        body_height=float(rng.uniform(0.85, 1.0)),
        cabin_height=float(rng.uniform(0.45, 0.6)),
        colour=tuple(float(c) for c in np.clip(colour, 0.0, 1.0)),
        salt=salt,
    )


def _buildings_and_side_streets(rng, side, s_begin, s_end, salt_base):
    """Facade segments on one side, with side streets (gaps of 9-12 m) every 60-160 m."""
    buildings, gaps = [], []
    s = s_begin
    next_gap = s_begin + rng.uniform(40.0, 120.0)
    index = 0
    while s < s_end:
        if s >= next_gap:
            width = float(rng.uniform(9.0, 12.0))
            gaps.append(s + 0.5 * width)
            s += width
            next_gap = s + rng.uniform(60.0, 160.0)
            continue
        width = float(rng.uniform(8.0, 26.0))
        hue = rng.uniform(0.0, 1.0)
        base = np.array([0.55 + 0.25 * math.cos(2 * math.pi * (hue + k / 3.0)) for k in range(3)])
        colour = np.clip(base * rng.uniform(0.55, 1.0) * 0.6 + 0.25 * rng.uniform(0.5, 1.0), 0.05, 0.95)
        buildings.append(
            Building(
                side=side,
                s_start=float(s),
                s_end=float(s + width),
                height=float(rng.uniform(6.0, 22.0)),
                colour=tuple(float(c) for c in colour),
                brick_size=(float(rng.uniform(0.22, 0.32)), float(rng.uniform(0.065, 0.09))),
                floor_height=float(rng.uniform(2.8, 3.4)),
                window_spacing=float(rng.uniform(2.2, 3.6)),
                salt=salt_base + index,
            )
        )
        s += width
        index += 1
    return buildings, gaps


def generate_layout(rng: np.random.Generator, street_length: float, movers: int) -> StreetLayout:
    """Draws a street of ``street_length`` metres (plus margins) with ``movers`` moving cars."""
    s_begin, s_end = -60.0, street_length + 200.0
    curvature = 0.0 if rng.random() < 0.25 else float(rng.choice([-1, 1]) * rng.uniform(1 / 900, 1 / 250))
    # At most half a turn over the whole street, so a ring road never comes back on itself
    # (which would give one place two different looks).
    curvature = math.copysign(min(abs(curvature), math.pi / (s_end - s_begin)), curvature)
    road = Road(curvature)
    buildings, side_streets = [], []
    for side, salt in ((-1, 1000), (1, 5000)):
        side_buildings, gaps = _buildings_and_side_streets(rng, side, s_begin, s_end, salt)
        buildings += side_buildings
        side_streets += gaps
    side_streets.sort()

    poles = []
    for side in (-1, 1):
        s = s_begin + rng.uniform(0.0, 20.0)
        while s < s_end:
            if all(abs(s - gap) > 8.0 for gap in side_streets):
                poles.append(Pole(s=float(s), l=side * POLE_OFFSET, radius=float(rng.uniform(0.09, 0.16)),
                                  height=float(rng.uniform(4.5, 7.5)), salt=int(rng.integers(1 << 30))))
            s += rng.uniform(14.0, 32.0)

    parked = []
    for side in (-1, 1):
        s = s_begin + rng.uniform(0.0, 10.0)
        while s < s_end:
            if rng.random() < 0.6 and all(abs(s - gap) > 9.0 for gap in side_streets):
                parked.append(ParkedCar(
                    s=float(s), l=side * PARKING_OFFSET + rng.uniform(-0.15, 0.15),
                    heading_offset=float(rng.uniform(-0.04, 0.04) + (math.pi if rng.random() < 0.3 else 0.0)),
                    shape=_random_car_shape(rng, int(rng.integers(1 << 30))),
                ))
            s += rng.uniform(5.5, 9.0)

    kinds = ("same", "oncoming", "crossing")
    mover_list = []
    for index in range(movers):
        kind = kinds[index % 3]
        if kind == "same":
            speed = float(rng.uniform(0.25, 0.6) if rng.random() < 0.5 else rng.uniform(1.6, 2.3))
            lane = SAME_DIRECTION_LANE
        elif kind == "oncoming":
            speed = float(rng.uniform(0.6, 1.4))
            lane = float(ONCOMING_LANES[int(rng.integers(2))])
        else:
            speed = float(rng.uniform(0.35, 0.8)) * float(rng.choice([-1, 1]))
            lane = 0.0
        mover_list.append(Mover(kind=kind, lane=lane, speed=speed, phase=float(rng.random()),
                                shape=_random_car_shape(rng, int(rng.integers(1 << 30)))))

    sun = np.array([rng.uniform(-0.6, 0.6), -1.0, rng.uniform(-0.6, 0.6)])
    return StreetLayout(road=road, buildings=buildings, side_streets=side_streets, poles=poles,
                        parked_cars=parked, movers=mover_list, sun_direction=sun / np.linalg.norm(sun))
