"""Where the camera and the moving cars are at each frame (all smooth, deterministic functions).

The camera drives in lane ``+1.75`` at about 1 m/frame with a slowly varying speed, weaves
gently inside its lane (so the heading, and the ego-motion's rotation, varies), and carries small
pitch and roll jitter and a 1 cm height jitter around 1.65 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .layout import CAMERA_LANE, Mover, StreetLayout
from .road import Road, rotation_about_down

CAMERA_HEIGHT = 1.65
#: Moving cars live in this window of road length around the camera (metres, relative).
MOVER_WINDOW = (-30.0, 110.0)
#: A crossing car has left the road when the camera is still this far from its side street (metres).
CROSSING_CLEARANCE = 20.0
#: Crossing cars drive between these lateral offsets (metres), hidden by the facades at both ends.
CROSSING_RANGE = (-28.0, 28.0)


def _rotation_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rotation_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Wiggle:
    """A smooth random signal: a sum of three sinusoids with random periods and phases."""

    amplitudes: tuple[float, ...]
    periods: tuple[float, ...]
    phases: tuple[float, ...]

    @staticmethod
    def draw(rng: np.random.Generator, amplitude: float, shortest: float, longest: float) -> "Wiggle":
        periods = tuple(float(p) for p in rng.uniform(shortest, longest, size=3))
        phases = tuple(float(p) for p in rng.uniform(0.0, 2.0 * math.pi, size=3))
        return Wiggle((amplitude * 0.6, amplitude * 0.3, amplitude * 0.1), periods, phases)

    def __call__(self, x):
        return sum(a * np.sin(2.0 * math.pi * np.asarray(x, dtype=np.float64) / p + f)
                   for a, p, f in zip(self.amplitudes, self.periods, self.phases))

    def derivative(self, x):
        return sum(a * 2.0 * math.pi / p * np.cos(2.0 * math.pi * np.asarray(x, dtype=np.float64) / p + f)
                   for a, p, f in zip(self.amplitudes, self.periods, self.phases))


@dataclass(frozen=True)
class ObjectPose:
    """Rigid pose of an object: ``X_scene = rotation @ X_object + translation``."""

    rotation: np.ndarray
    translation: np.ndarray


class CameraPath:
    """The camera trajectory of one sequence (``scene_T_camera`` per frame)."""

    def __init__(self, rng: np.random.Generator, road: Road, frames: int) -> None:
        self.road = road
        speed = 1.0 + Wiggle.draw(rng, 0.12, 40.0, 160.0)(np.arange(frames))
        self.arc_length = np.concatenate([[0.0], np.cumsum(speed[:-1])])
        self._weave = Wiggle.draw(rng, 0.35, 60.0, 180.0)
        self._pitch = Wiggle.draw(rng, math.radians(0.4), 6.0, 40.0)
        self._roll = Wiggle.draw(rng, math.radians(0.3), 8.0, 50.0)
        self._height = Wiggle.draw(rng, 0.01, 5.0, 30.0)

    def __len__(self) -> int:
        return len(self.arc_length)

    def lateral(self, s):
        return CAMERA_LANE + self._weave(s)

    def pose(self, frame: int) -> ObjectPose:
        """``scene_T_camera`` of ``frame`` (camera axes of docs/conventions.md)."""
        s = float(self.arc_length[frame])
        lateral = float(self.lateral(s))
        x, z = self.road.to_scene(s, lateral)
        # Heading of the path: d/ds point = (1 - kappa l) forward + l'(s) right.
        drift = math.atan2(float(self._weave.derivative(s)), 1.0 - self.road.curvature * lateral)
        yaw = float(self.road.heading(s)) + drift
        rotation = rotation_about_down(yaw) @ _rotation_x(float(self._pitch(frame))) @ _rotation_z(
            float(self._roll(frame))
        )
        height = CAMERA_HEIGHT + float(self._height(frame))
        return ObjectPose(rotation, np.array([float(x), -height, float(z)]))


def _wrap(value: float, low: float, high: float) -> float:
    return low + (value - low) % (high - low)


def mover_pose(layout: StreetLayout, mover: Mover, frame: int, camera_s: float) -> Optional[ObjectPose]:
    """Pose of a moving car at ``frame``, or None when it is out of play (no side street ahead).

    Same-direction and oncoming cars move at constant speed relative to the nominal camera
    (1 m/frame) and wrap around :data:`MOVER_WINDOW` (re-entering far ahead or behind the
    camera). A crossing car serves one side street at a time (skipping those too close after the
    previous one), the first one the camera is still more than :data:`CROSSING_CLEARANCE` metres
    from: it waits hidden in the side street, then
    crosses :data:`CROSSING_RANGE` at about ``|speed|`` m per metre the camera drives, timed to be
    off the road when the camera is :data:`CROSSING_CLEARANCE` metres away, then waits on the
    other side; so it never pops up near the camera.
    """
    road = layout.road
    low, high = MOVER_WINDOW
    nominal_s = float(frame)
    if mover.kind in ("same", "oncoming"):
        direction = 1.0 if mover.kind == "same" else -1.0
        relative_speed = direction * mover.speed - 1.0
        s = nominal_s + _wrap(low + mover.phase * (high - low) + relative_speed * frame, low, high)
        lateral = mover.lane
        heading = float(road.heading(s)) + (0.0 if direction > 0 else math.pi)
    elif mover.kind == "crossing":
        low_l, high_l = CROSSING_RANGE
        duration = (high_l - low_l) / abs(mover.speed)  # metres of camera travel to cross
        ahead = [gap for gap in _served_side_streets(layout.side_streets, duration)
                 if gap > camera_s + CROSSING_CLEARANCE]
        if not ahead:
            return None
        s = ahead[0]
        distance = s - camera_s
        progress = min(1.0, max(0.0, (CROSSING_CLEARANCE + duration - distance) / duration))
        start, end = (low_l, high_l) if mover.speed > 0 else (high_l, low_l)
        lateral = start + (end - start) * progress
        heading = float(road.heading(s)) + math.copysign(0.5 * math.pi, mover.speed)
    else:
        raise ValueError(f"mover.kind must be 'same', 'oncoming' or 'crossing', got {mover.kind!r}")
    x, z = road.to_scene(s, lateral)
    return ObjectPose(rotation_about_down(heading), np.array([float(x), 0.0, float(z)]))


def _served_side_streets(side_streets: list[float], duration: float) -> list[float]:
    """The side streets a crossing car can serve one after the other: each at least ``duration``
    metres after the previous, so a crossing starts only once the previous one is done."""
    served: list[float] = []
    for gap in side_streets:
        if not served or gap - served[-1] >= duration:
            served.append(gap)
    return served


def parked_pose(road: Road, s: float, lateral: float, heading_offset: float) -> ObjectPose:
    x, z = road.to_scene(s, lateral)
    heading = float(road.heading(s)) + heading_offset
    return ObjectPose(rotation_about_down(heading), np.array([float(x), 0.0, float(z)]))
