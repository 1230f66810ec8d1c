"""The road: a circular arc (or a straight line) and the road-aligned coordinates ``(s, l)``.

Scene coordinates follow the camera axes of docs/conventions.md at the start of the road: ``X`` right, ``Y``
down (the ground is ``Y = 0``), ``Z`` forward. A point of the road frame is given by its arc
length ``s`` along the centreline and its lateral offset ``l`` (positive to the right). With a
signed curvature ``kappa`` (positive turns right) and heading ``theta = kappa s``::

    centre(s) = ((1 - cos theta) / kappa, 0, sin theta / kappa)       (straight: (0, 0, s))
    forward(s) = (sin theta, 0, cos theta),  right(s) = (cos theta, 0, -sin theta)
    point(s, l) = centre(s) + l right(s)

Lines of constant ``l`` are concentric circles about ``(1 / kappa, 0, 0)``, so facades that
follow the road are vertical cylinders and can be ray-cast in closed form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Road:
    """A road of constant signed curvature ``curvature`` (1/m, 0 = straight)."""

    curvature: float

    @property
    def is_straight(self) -> bool:
        return abs(self.curvature) < 1e-9

    @property
    def radius(self) -> float:
        """Signed radius ``1 / kappa`` of the centreline (metres); only for curved roads."""
        return 1.0 / self.curvature

    def heading(self, s):
        """Heading ``theta(s)`` (radians, rotation about the down axis ``Y``)."""
        return self.curvature * np.asarray(s, dtype=np.float64)

    def to_scene(self, s, l):
        """Scene ``(X, Z)`` of road coordinates ``(s, l)`` (arrays broadcast; float64)."""
        s = np.asarray(s, dtype=np.float64)
        l = np.asarray(l, dtype=np.float64)
        if self.is_straight:
            return l + 0.0 * s, s + 0.0 * l
        theta = self.curvature * s
        cos_t, sin_t = np.cos(theta), np.sin(theta)
        return (1.0 - cos_t) / self.curvature + l * cos_t, sin_t / self.curvature - l * sin_t

    def to_road(self, x, z, s_reference: float = 0.0):
        """Road coordinates ``(s, l)`` of scene points ``(X, Z)`` (float64).

        ``s`` is unwrapped to lie within half a turn of ``s_reference``, so a ring road keeps a
        continuous ``s`` around the camera.
        """
        x = np.asarray(x, dtype=np.float64)
        z = np.asarray(z, dtype=np.float64)
        if self.is_straight:
            return z, x
        rho = self.radius
        dx, dz = x - rho, z
        # P - C = (rho - l) (-cos a, sin a) with sign(rho - l) = sign(rho) since |l| << |rho|.
        sign = math.copysign(1.0, rho)
        angle = np.arctan2(dz * sign, -dx * sign)
        reference = self.curvature * s_reference
        angle = reference + np.mod(angle - reference + math.pi, 2.0 * math.pi) - math.pi
        distance = np.hypot(dx, dz)
        return angle * rho, rho - sign * distance

    def wall_arc_length(self, s, wall_offset: float):
        """Arc length (metres) along the line ``l = wall_offset`` up to the point at ``s``."""
        s = np.asarray(s, dtype=np.float64)
        return s if self.is_straight else s * (1.0 - self.curvature * wall_offset)


def rotation_about_down(angle):
    """``(..., 3, 3)`` rotation about the scene ``Y`` axis mapping the camera axes to heading ``angle``."""
    angle = np.asarray(angle, dtype=np.float64)
    cos_a, sin_a = np.cos(angle), np.sin(angle)
    zero, one = np.zeros_like(angle), np.ones_like(angle)
    return np.stack(
        [
            np.stack([cos_a, zero, sin_a], -1),
            np.stack([zero, one, zero], -1),
            np.stack([-sin_a, zero, cos_a], -1),
        ],
        -2,
    )
