"""Closed-form ray intersections with the primitives of the street (vectorised numpy, float64).

Rays are ``origin + t * direction`` with ``direction = scene_R_camera @ K^-1 (u, v, 1)``, whose
camera-z component is 1, so the ray parameter ``t`` of a hit *is* its depth (docs/conventions.md, depth). Every
function returns ``t`` with ``inf`` where the ray misses.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from .road import Road

#: Hits closer than this (metres) are ignored (the camera is never inside an object).
NEAR_LIMIT = 0.05


def ground_hit(origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Hits of the ground plane ``Y = 0`` (``Y`` points down). ``directions`` is ``(..., 3)``."""
    down = directions[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -origin[1] / down
    return np.where((down > 1e-12) & (t > NEAR_LIMIT), t, np.inf)


def facade_hit(road: Road, wall_offset: float, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Hits of the vertical surface ``l = wall_offset`` that follows the road (a plane or a cylinder)."""
    dx, dz = directions[..., 0], directions[..., 2]
    if road.is_straight:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (wall_offset - origin[0]) / dx
        return np.where(np.isfinite(t) & (t > NEAR_LIMIT), t, np.inf)
    rho = road.radius
    radius = abs(rho - wall_offset)
    ox, oz = origin[0] - rho, origin[2]
    return _circle_hit(ox, oz, dx, dz, radius)


def _circle_hit(ox: float, oz: float, dx: np.ndarray, dz: np.ndarray, radius: float) -> np.ndarray:
    """Nearest positive root of ``|(ox, oz) + t (dx, dz)| = radius`` (2-D, the horizontal plane)."""
    a = dx * dx + dz * dz
    half_b = ox * dx + oz * dz
    c = ox * ox + oz * oz - radius * radius
    discriminant = half_b * half_b - a * c
    hit = (discriminant >= 0) & (a > 1e-18)
    root = np.sqrt(np.where(hit, discriminant, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        near = (-half_b - root) / a
        far = (-half_b + root) / a
    t = np.where(near > NEAR_LIMIT, near, far)
    return np.where(hit & (t > NEAR_LIMIT), t, np.inf)


def vertical_cylinder_hit(
    origin: np.ndarray, directions: np.ndarray, centre: np.ndarray, radius: float, height: float
) -> np.ndarray:
    """Hits of the side of a vertical cylinder standing on the ground (``-height <= Y <= 0``)."""
    t = _circle_hit(origin[0] - centre[0], origin[2] - centre[2], directions[..., 0], directions[..., 2], radius)
    y = origin[1] + np.where(np.isfinite(t), t, 0.0) * directions[..., 1]
    return np.where(np.isfinite(t) & (y >= -height) & (y <= 0.0), t, np.inf)


def box_hit(origin: np.ndarray, directions: np.ndarray, box_min: np.ndarray, box_max: np.ndarray) -> np.ndarray:
    """Entry hits of an axis-aligned box (slab method); the origin must be outside the box."""
    t_enter = np.full(directions.shape[:-1], -np.inf)
    t_exit = np.full(directions.shape[:-1], np.inf)
    for axis in range(3):
        component = directions[..., axis]
        # A zero component becomes a tiny one: the slab is then (-inf, inf) inside it, empty outside.
        inverse = 1.0 / np.where(np.abs(component) < 1e-15, 1e-15, component)
        t_low = (box_min[axis] - origin[axis]) * inverse
        t_high = (box_max[axis] - origin[axis]) * inverse
        np.maximum(t_enter, np.minimum(t_low, t_high), out=t_enter)
        np.minimum(t_exit, np.maximum(t_low, t_high), out=t_exit)
    return np.where((t_enter <= t_exit) & (t_enter > NEAR_LIMIT), t_enter, np.inf)


def screen_bounds(
    corners_scene: np.ndarray,
    scene_R_camera: np.ndarray,
    camera_position: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    max_distance: float,
) -> Optional[tuple[slice, slice]]:
    """Pixel rectangle ``(rows, columns)`` that contains the projection of a convex object.

    Args:
        corners_scene: ``(N, 3)`` corners of a bounding box of the object, scene coordinates.

    Returns:
        None when the object is behind the camera, farther than ``max_distance`` or off-screen;
        the whole image when it straddles the image plane.
    """
    points = (corners_scene - camera_position) @ scene_R_camera  # camera coordinates
    z = points[:, 2]
    if np.all(z <= NEAR_LIMIT) or z.min() > max_distance:
        return None
    if np.any(z <= NEAR_LIMIT):
        # Clip to the near plane: the segments between corners on both sides cross it inside the
        # object's convex hull, so their crossings bound the visible part.
        front, behind = points[z > NEAR_LIMIT], points[z <= NEAR_LIMIT]
        fraction = (NEAR_LIMIT - behind[None, :, 2]) / (front[:, None, 2] - behind[None, :, 2])
        crossings = behind[None] + fraction[..., None] * (front[:, None] - behind[None])
        points = np.concatenate([front, crossings.reshape(-1, 3)])
        z = points[:, 2]
    u = K[0, 0] * points[:, 0] / z + K[0, 2]
    v = K[1, 1] * points[:, 1] / z + K[1, 2]
    u0, u1 = max(0, math.floor(u.min()) - 1), min(width, math.ceil(u.max()) + 2)
    v0, v1 = max(0, math.floor(v.min()) - 1), min(height, math.ceil(v.max()) + 2)
    if u0 >= u1 or v0 >= v1:
        return None
    return slice(v0, v1), slice(u0, u1)


def box_corners(box_min: np.ndarray, box_max: np.ndarray) -> np.ndarray:
    """``(8, 3)`` corners of an axis-aligned box."""
    return np.array(
        [[x, y, z]
         for x in (box_min[0], box_max[0]) for y in (box_min[1], box_max[1]) for z in (box_min[2], box_max[2])]
    )
