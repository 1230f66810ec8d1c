"""Ray-casts one frame of a synthetic street: colour, exact depth and the moving-object mask.

Two passes per set of rays: *visibility* finds, per pixel, the nearest hit among the ground,
the two facades, the poles and the cars (objects only inside their projected screen rectangle),
then *shading* colours each surface class with :class:`~.shading.StreetShader`. Depth and mask
come from rays through the pixel centres (docs/conventions.md: the pixel centre is at integer coordinates),
so they are exact for the warp; colour may average ``supersample x supersample`` rays per pixel
(textures are always filtered to the pixel footprint, and a 0.5-pixel Gaussian point-spread
softens geometric edges).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import cv2
import numpy as np

from .layout import FACADE_OFFSET, CarShape, Mover, Pole, StreetLayout
from .raycast import box_corners, box_hit, facade_hit, ground_hit, screen_bounds, vertical_cylinder_hit
from .shading import StreetShader
from .trajectory import CameraPath, ObjectPose, mover_pose, parked_pose

SKY, GROUND, FACADE, FIRST_OBJECT = 0, 1, 2, 3
#: Objects farther than this from the camera (metres) are not drawn.
MAX_OBJECT_DISTANCE = 200.0
#: Standard deviation (pixels) of the Gaussian point-spread function applied to the colour image.
PSF_SIGMA = 0.5


@dataclass(frozen=True)
class RenderedFrame:
    """One rendered frame.

    Attributes:
        image: ``(H, W, 3)`` float32 RGB in [0, 1].
        depth: ``(H, W)`` float64 camera-z depth in metres at the pixel centres; 0 on the sky.
        dynamic_mask: ``(H, W)`` bool, True where the pixel centre sees a moving car.
    """

    image: np.ndarray
    depth: np.ndarray
    dynamic_mask: np.ndarray


@dataclass(frozen=True)
class _Instance:
    pose: ObjectPose
    moving: bool
    car: Optional[CarShape] = None
    pole: Optional[Pole] = None
    mover: Optional[Mover] = None  # the moving car this instance is (None for static objects)

    def corners(self) -> np.ndarray:
        """``(8, 3)`` scene corners of a box around the object."""
        if self.car is not None:
            boxes = self.car.boxes()
            local = box_corners(boxes[:, 0].min(0), boxes[:, 1].max(0))
        else:
            r, h = self.pole.radius, self.pole.height
            local = box_corners(np.array([-r, -h, -r]), np.array([r, 0.0, r]))
        return local @ self.pose.rotation.T + self.pose.translation


@dataclass
class _Hits:
    depth: np.ndarray  # (H, W) ray parameter = camera depth, inf on the sky
    surface: np.ndarray  # (H, W) int32: SKY, GROUND, FACADE or FIRST_OBJECT + instance index
    building: np.ndarray  # (H, W) int32 index into layout.buildings where surface == FACADE
    bounds: dict  # instance index -> (rows, columns) screen rectangle


class FrameRenderer:
    """Renders frames of one sequence.

    Args:
        layout: the street.
        path: the camera trajectory.
        K: ``(3, 3)`` intrinsics of the output images (pixels).
        width, height: image size in pixels.
        shader: colours of the street.
        brightness: ``(frames,)`` per-frame exposure gain (about 1).
        supersample: colour rays per pixel along each axis (1 = the pixel centre only).
    """

    def __init__(
        self,
        layout: StreetLayout,
        path: CameraPath,
        K: np.ndarray,
        width: int,
        height: int,
        shader: StreetShader,
        brightness: np.ndarray,
        supersample: int = 1,
    ) -> None:
        self.layout, self.path, self.shader = layout, path, shader
        self.K = np.asarray(K, dtype=np.float64)
        self.width, self.height = int(width), int(height)
        self.brightness = brightness
        self.supersample = int(supersample)
        self.focal = 0.5 * (self.K[0, 0] + self.K[1, 1])
        self._pole_s = np.array([p.s for p in layout.poles])
        self._parked_s = np.array([c.s for c in layout.parked_cars])
        self._building_side = np.array([b.side for b in layout.buildings], np.float64)

    # -- scene content of a frame ---------------------------------------------------------------

    def instances(self, frame: int) -> list[_Instance]:
        """Poles, parked and moving cars that may be visible at ``frame``."""
        camera_s = float(self.path.arc_length[frame])
        road = self.layout.road

        def near(s: np.ndarray) -> np.ndarray:
            return (s > camera_s - 15.0) & (s < camera_s + MAX_OBJECT_DISTANCE)

        result = []
        for index in np.flatnonzero(near(self._pole_s)):
            pole = self.layout.poles[index]
            x, z = road.to_scene(pole.s, pole.l)
            result.append(_Instance(ObjectPose(np.eye(3), np.array([float(x), 0.0, float(z)])), False, pole=pole))
        for index in np.flatnonzero(near(self._parked_s)):
            car = self.layout.parked_cars[index]
            result.append(_Instance(parked_pose(road, car.s, car.l, car.heading_offset), False, car=car.shape))
        for mover in self.layout.movers:
            pose = mover_pose(self.layout, mover, frame, camera_s)
            if pose is not None:
                result.append(_Instance(pose, True, car=mover.shape, mover=mover))
        return result

    # -- rays ----------------------------------------------------------------------------------

    def _rays(self, rotation: np.ndarray, offset_u: float, offset_v: float) -> np.ndarray:
        """``(H, W, 3)`` scene directions through ``(u + offset_u, v + offset_v)``, camera z = 1."""
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        u = (np.arange(self.width, dtype=np.float64) + offset_u - cx) / fx
        v = (np.arange(self.height, dtype=np.float64) + offset_v - cy) / fy
        camera = np.empty((self.height, self.width, 3))
        camera[..., 0] = u[None, :]
        camera[..., 1] = v[:, None]
        camera[..., 2] = 1.0
        return camera @ rotation.T

    def _trace(self, origin: np.ndarray, rotation: np.ndarray, rays: np.ndarray,
               instances: list[_Instance], camera_s: float) -> _Hits:
        road = self.layout.road
        depth = ground_hit(origin, rays)
        surface = np.where(np.isfinite(depth), GROUND, SKY).astype(np.int32)
        building = np.full(depth.shape, -1, np.int32)
        for side in (-1, 1):
            t = facade_hit(road, side * FACADE_OFFSET, origin, rays)
            candidate = np.isfinite(t) & (t < depth)
            if not np.any(candidate):
                continue
            hit_t = t[candidate]
            points = origin + hit_t[:, None] * rays[candidate]
            s, _ = road.to_road(points[:, 0], points[:, 2], camera_s)
            index, present = self._building_at(side, s, -points[:, 1])
            rows, columns = np.nonzero(candidate)
            rows, columns = rows[present], columns[present]
            depth[rows, columns] = hit_t[present]
            surface[rows, columns] = FACADE
            building[rows, columns] = index[present]

        bounds = {}
        for number, instance in enumerate(instances):
            window = screen_bounds(instance.corners(), rotation, origin, self.K, self.width, self.height,
                                   MAX_OBJECT_DISTANCE)
            if window is None:
                continue
            bounds[number] = window
            t = self._instance_hit(instance, origin, rays[window])[0]
            depth_window, surface_window = depth[window], surface[window]
            closer = t < depth_window
            depth_window[closer] = t[closer]
            surface_window[closer] = FIRST_OBJECT + number
        return _Hits(depth, surface, building, bounds)

    def _building_at(self, side: int, s: np.ndarray, height: np.ndarray):
        """Global building index per sample and whether a facade exists there (gaps, roof line)."""
        starts = self.layout.building_starts[side]
        local = np.searchsorted(starts, s, side="right") - 1
        buildings = self.layout.buildings_on(side)
        ends = np.array([b.s_end for b in buildings])
        tops = np.array([b.height for b in buildings])
        first = self.layout.buildings.index(buildings[0])
        clipped = np.clip(local, 0, len(buildings) - 1)
        present = (local >= 0) & (s < ends[clipped]) & (height < tops[clipped]) & (height >= 0.0)
        return first + clipped, present

    @staticmethod
    def _instance_hit(instance: _Instance, origin: np.ndarray, rays: np.ndarray):
        """Ray parameters ``t`` of the rays ``(..., 3)`` against one object, and the hit box (cars)."""
        if instance.pole is not None:
            t = vertical_cylinder_hit(origin, rays, instance.pose.translation, instance.pole.radius,
                                      instance.pole.height)
            return t, None
        rotation = instance.pose.rotation
        local_origin = rotation.T @ (origin - instance.pose.translation)
        local_rays = rays @ rotation  # R^T d for each ray
        boxes = instance.car.boxes()
        t_body = box_hit(local_origin, local_rays, boxes[0, 0], boxes[0, 1])
        t_cabin = box_hit(local_origin, local_rays, boxes[1, 0], boxes[1, 1])
        return np.minimum(t_body, t_cabin), t_cabin < t_body

    # -- shading -------------------------------------------------------------------------------

    def _footprints(self, t: np.ndarray, rays: np.ndarray, normals: np.ndarray):
        """Major and minor axes (metres) of a pixel's footprint on the surface:
        ``t |d| / (f cos incidence)`` and ``t |d| / f``."""
        length = np.linalg.norm(rays, axis=-1)
        cosine = np.abs(np.einsum("ni,ni->n", rays, normals)) / length
        minor = (t * length / self.focal).astype(np.float32)
        return minor / np.maximum(cosine, 0.05).astype(np.float32), minor

    def _footprint(self, t: np.ndarray, rays: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Major axis of the footprint (see :meth:`_footprints`)."""
        return self._footprints(t, rays, normals)[0]

    def _shade(self, origin: np.ndarray, rays: np.ndarray, hits: _Hits, instances: list[_Instance],
               camera_s: float) -> np.ndarray:
        road, shader = self.layout.road, self.shader
        colour = np.zeros(rays.shape, np.float32)
        surface, depth = hits.surface, hits.depth

        sky = surface == SKY
        if np.any(sky):
            colour[sky] = shader.sky(rays[sky], self.focal)

        ground = surface == GROUND
        if np.any(ground):
            d, t = rays[ground], depth[ground]
            points = origin + t[:, None] * d
            s, l = road.to_road(points[:, 0], points[:, 2], camera_s)
            normal = np.broadcast_to(np.array([0.0, -1.0, 0.0]), d.shape)
            footprint, across = self._footprints(t, d, normal)
            colour[ground] = shader.ground(s, l, footprint, across) * shader.lighting(normal[:1])[0]

        facade = surface == FACADE
        if np.any(facade):
            d, t, index = rays[facade], depth[facade], hits.building[facade]
            points = origin + t[:, None] * d
            s, _ = road.to_road(points[:, 0], points[:, 2], camera_s)
            side = self._building_side[index]
            heading = road.heading(s)
            normal = -side[:, None] * np.stack([np.cos(heading), np.zeros_like(heading), -np.sin(heading)], -1)
            footprint, across = self._footprints(t, d, normal)
            arc = s * (1.0 - road.curvature * side * FACADE_OFFSET)  # arc length along the wall
            colour[facade] = (
                shader.facade(index, arc, -points[:, 1], footprint, across) * shader.lighting(normal)[:, None]
            )

        self._shade_objects(colour, origin, rays, hits, instances)
        return colour

    def _shade_objects(self, colour: np.ndarray, origin: np.ndarray, rays: np.ndarray, hits: _Hits,
                       instances: list[_Instance]) -> None:
        """Shades the pixels of every object hit (poles one by one, the cars together) into ``colour``."""
        shader, surface, depth = self.shader, hits.surface, hits.depth
        car_parts = []
        for number, window in hits.bounds.items():
            mine = surface[window] == FIRST_OBJECT + number
            if not np.any(mine):
                continue
            instance = instances[number]
            d, t = rays[window][mine], depth[window][mine]
            points = origin + t[:, None] * d
            rows, columns = np.nonzero(mine)
            pixels = (rows + window[0].start, columns + window[1].start)
            if instance.pole is not None:
                radial = points - instance.pose.translation
                radial[:, 1] = 0.0
                normal = radial / np.linalg.norm(radial, axis=-1, keepdims=True)
                around = np.arctan2(normal[:, 0], normal[:, 2]) * instance.pole.radius
                footprint = self._footprint(t, d, normal)
                shaded = shader.pole(around, -points[:, 1], footprint, instance.pole.salt)
                colour[pixels] = shaded * shader.lighting(normal)[:, None]
            else:
                car_parts.append((pixels, instance.car) + self._car_faces(instance, origin, d, t, points))
        if car_parts:
            shapes = [part[1] for part in car_parts]
            car = np.concatenate([np.full(len(part[2]), k) for k, part in enumerate(car_parts)])
            local, axis, sign, cabin, normal, footprint = (
                np.concatenate([part[i] for part in car_parts]) for i in range(2, 8)
            )
            shaded = shader.cars(shapes, car, local, axis, sign, cabin, footprint)
            rows = np.concatenate([part[0][0] for part in car_parts])
            columns = np.concatenate([part[0][1] for part in car_parts])
            colour[rows, columns] = shaded * shader.lighting(normal)[:, None]

    def _car_faces(self, instance: _Instance, origin, d, t, points):
        """Car-frame hit points, the face hit (axis, sign), cabin flags, scene normals, footprints."""
        rotation = instance.pose.rotation
        local = (points - instance.pose.translation) @ rotation
        _, cabin = self._instance_hit(instance, origin, d)
        boxes = instance.car.boxes()
        box_min = np.where(cabin[:, None], boxes[1, 0], boxes[0, 0])
        box_max = np.where(cabin[:, None], boxes[1, 1], boxes[0, 1])
        to_min, to_max = np.abs(local - box_min), np.abs(local - box_max)
        axis = np.argmin(np.minimum(to_min, to_max), axis=1)
        rows = np.arange(len(axis))
        sign = np.where(to_max[rows, axis] < to_min[rows, axis], 1.0, -1.0)
        local_normal = np.zeros_like(local)
        local_normal[rows, axis] = sign
        normal = local_normal @ rotation.T
        return local, axis, sign, cabin, normal, self._footprint(t, d, normal)

    # -- public --------------------------------------------------------------------------------

    def render(self, frame: int) -> RenderedFrame:
        """Renders ``frame`` (0-based) of the sequence."""
        pose = self.path.pose(frame)
        origin, rotation = pose.translation, pose.rotation
        camera_s = float(self.path.arc_length[frame])
        instances = self.instances(frame)

        factor = self.supersample
        offsets = (np.arange(factor) + 0.5) / factor - 0.5
        centre_rays = self._rays(rotation, 0.0, 0.0)
        centre_hits = self._trace(origin, rotation, centre_rays, instances, camera_s)
        if factor == 1:
            image = self._shade(origin, centre_rays, centre_hits, instances, camera_s)
        else:
            image = np.zeros((self.height, self.width, 3), np.float32)
            for offset_v in offsets:
                for offset_u in offsets:
                    if offset_u == 0.0 and offset_v == 0.0:
                        rays, hits = centre_rays, centre_hits
                    else:
                        rays = self._rays(rotation, offset_u, offset_v)
                        hits = self._trace(origin, rotation, rays, instances, camera_s)
                    image += self._shade(origin, rays, hits, instances, camera_s)
            image /= factor * factor

        image = cv2.GaussianBlur(image, (3, 3), PSF_SIGMA, borderType=cv2.BORDER_REFLECT)
        image = np.clip(image * np.float32(self.brightness[frame]), 0.0, 1.0)
        surface = centre_hits.surface
        moving_ids = [FIRST_OBJECT + n for n, inst in enumerate(instances) if inst.moving]
        dynamic = np.isin(surface, moving_ids)
        depth = np.where(surface == SKY, 0.0, centre_hits.depth)
        return RenderedFrame(image=image, depth=depth, dynamic_mask=dynamic)

    def mover_correspondence(self, frame: int, other: int) -> np.ndarray:
        """Where each pixel of ``frame`` that sees a moving car lands in frame ``other``.

        The point seen at the pixel centre moves with its car (the car's pose at ``frame``, then at
        ``other``) and is projected into the camera of ``other``: the true correspondence that a
        motion field has to find, occlusions ignored.

        Returns:
            ``(H, W, 2)`` float64 pixel coordinates ``(u, v)`` in ``other``; NaN where ``frame``
            does not see a moving car, where the car is out of play at ``other``, or where the point
            is behind that camera.
        """
        pose = self.path.pose(frame)
        instances = self.instances(frame)
        rays = self._rays(pose.rotation, 0.0, 0.0)  # camera z = 1, so depth is the distance along them
        hits = self._trace(pose.translation, pose.rotation, rays, instances, float(self.path.arc_length[frame]))
        other_camera = self.path.pose(other)
        result = np.full((self.height, self.width, 2), np.nan)
        for number, instance in enumerate(instances):
            rows, columns = np.nonzero(hits.surface == FIRST_OBJECT + number)
            if instance.mover is None or rows.size == 0:
                continue
            later = mover_pose(self.layout, instance.mover, other, float(self.path.arc_length[other]))
            if later is None:
                continue
            points = pose.translation + rays[rows, columns] * hits.depth[rows, columns, None]
            on_car = (points - instance.pose.translation) @ instance.pose.rotation
            moved = on_car @ later.rotation.T + later.translation
            in_camera = (moved - other_camera.translation) @ other_camera.rotation
            ahead = in_camera[:, 2] > 1e-6
            projected = in_camera[ahead] @ self.K.T
            result[rows[ahead], columns[ahead]] = projected[:, :2] / projected[:, 2:]
        return result
