"""A small analytic scene, built in code, for the demo and the tests of stages 1-2.

A room (floor and walls as boxes), furniture as axis-aligned boxes that can be moved at a given
frame, and person-sized blobs (vertical capsules) that walk along straight paths. Depth images are
exact ray casts (numba), no sensor noise: the realistic simulator is ``occlupose.simulate``'s job.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._jit import njit_parallel, njit_serial, prange
from .camera import Camera, Intrinsics

__all__ = ["Box", "Blob", "Scene", "demo_scene", "KINECT_V1"]

# "no hit" sentinel: finite, because the kernels are compiled with fastmath (which assumes no inf)
_FAR = 1e30

#: Kinect v1 depth camera with the ROS/TUM default intrinsics (see ../shared/data/NOISE_MODELS.md).
KINECT_V1 = Intrinsics(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box (world metres) at ``min_m..max_m``; from ``move_frame`` on it is shifted by ``move_by_m``."""

    min_m: tuple[float, float, float]
    max_m: tuple[float, float, float]
    name: str = "box"
    move_frame: int | None = None
    move_by_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def at(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        shift = np.asarray(self.move_by_m) if self.move_frame is not None and frame >= self.move_frame else np.zeros(3)
        return np.asarray(self.min_m) + shift, np.asarray(self.max_m) + shift


@dataclass(frozen=True)
class Blob:
    """A person-sized vertical capsule walking from ``start_m`` to ``end_m`` (floor points, metres)
    between ``start_frame`` and ``end_frame``, absent outside ``[appear_frame, vanish_frame)``."""

    start_m: tuple[float, float]
    end_m: tuple[float, float]
    start_frame: int
    end_frame: int
    height_m: float = 1.75
    radius_m: float = 0.2
    appear_frame: int = 0
    vanish_frame: int = 1 << 30
    name: str = "person"

    def present(self, frame: int) -> bool:
        return self.appear_frame <= frame < self.vanish_frame

    def centre_at(self, frame: int) -> np.ndarray:
        """World position of the capsule's centre at ``frame``."""
        span = max(self.end_frame - self.start_frame, 1)
        s = float(np.clip((frame - self.start_frame) / span, 0.0, 1.0))
        xy = (1 - s) * np.asarray(self.start_m) + s * np.asarray(self.end_m)
        return np.array([xy[0], xy[1], self.height_m / 2])

    def segment_at(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        centre = self.centre_at(frame)
        half = self.height_m / 2 - self.radius_m
        return centre - [0, 0, half], centre + [0, 0, half]


@njit_serial
def _ray_capsule(ox, oy, oz, dx, dy, dz, cap):
    """Smallest positive ray parameter hitting the capsule (segment a-b, radius r), inf if none."""
    ax, ay, az, bx, by, bz, r = cap[0], cap[1], cap[2], cap[3], cap[4], cap[5], cap[6]
    best = _FAR
    # two end spheres
    for s in range(2):
        cx, cy, cz = (ax, ay, az) if s == 0 else (bx, by, bz)
        px, py, pz = ox - cx, oy - cy, oz - cz
        qa = dx * dx + dy * dy + dz * dz
        qb = 2.0 * (px * dx + py * dy + pz * dz)
        qc = px * px + py * py + pz * pz - r * r
        disc = qb * qb - 4.0 * qa * qc
        if disc >= 0.0:
            t = (-qb - np.sqrt(disc)) / (2.0 * qa)
            if 1e-6 < t < best:
                best = t
    # the cylinder between them
    ux, uy, uz = bx - ax, by - ay, bz - az
    length = np.sqrt(ux * ux + uy * uy + uz * uz)
    if length > 0.0:
        ux, uy, uz = ux / length, uy / length, uz / length
        px, py, pz = ox - ax, oy - ay, oz - az
        dd = dx * ux + dy * uy + dz * uz
        pd = px * ux + py * uy + pz * uz
        wx, wy, wz = dx - dd * ux, dy - dd * uy, dz - dd * uz
        qx, qy, qz = px - pd * ux, py - pd * uy, pz - pd * uz
        qa = wx * wx + wy * wy + wz * wz
        qb = 2.0 * (wx * qx + wy * qy + wz * qz)
        qc = qx * qx + qy * qy + qz * qz - r * r
        disc = qb * qb - 4.0 * qa * qc
        if qa > 1e-12 and disc >= 0.0:
            t = (-qb - np.sqrt(disc)) / (2.0 * qa)
            h = pd + t * dd
            if 1e-6 < t < best and 0.0 <= h <= length:
                best = t
    return best


@njit_parallel
def _raycast_kernel(rays, t_wc, boxes, capsules, out):
    """z-depth of the first hit of each pixel's ray; 0 where nothing is hit.

    rays : (H, W, 2) normalised; boxes : (n, 6) min/max; capsules : (m, 7) a, b, radius.
    """
    height, width = out.shape
    ox, oy, oz = t_wc[0, 3], t_wc[1, 3], t_wc[2, 3]
    for v in prange(height):
        for u in range(width):
            xc, yc = rays[v, u, 0], rays[v, u, 1]
            # world direction of the ray for one unit of camera z
            dx = t_wc[0, 0] * xc + t_wc[0, 1] * yc + t_wc[0, 2]
            dy = t_wc[1, 0] * xc + t_wc[1, 1] * yc + t_wc[1, 2]
            dz = t_wc[2, 0] * xc + t_wc[2, 1] * yc + t_wc[2, 2]
            best = _FAR
            for b in range(boxes.shape[0]):
                t0, t1 = 0.0, _FAR
                for axis in range(3):
                    o = (ox, oy, oz)[axis]
                    d = (dx, dy, dz)[axis]
                    lo, hi = boxes[b, axis], boxes[b, axis + 3]
                    if abs(d) < 1e-12:
                        if o < lo or o > hi:
                            t0, t1 = 1.0, 0.0
                    else:
                        ta, tb = (lo - o) / d, (hi - o) / d
                        t0 = max(t0, min(ta, tb))
                        t1 = min(t1, max(ta, tb))
                if t0 <= t1 and t0 > 1e-6 and t0 < best:
                    best = t0
            for c in range(capsules.shape[0]):
                t = _ray_capsule(ox, oy, oz, dx, dy, dz, capsules[c])
                if t < best:
                    best = t
            out[v, u] = best if best < 1e29 else 0.0


@dataclass(frozen=True)
class Scene:
    """A room with boxes and blobs seen by cameras; ``render(frame)`` gives one depth image per camera."""

    cameras: tuple[Camera, ...]
    boxes: tuple[Box, ...]
    blobs: tuple[Blob, ...] = ()
    grid_min_m: tuple[float, float, float] = (-3.0, -3.0, 0.0)
    grid_max_m: tuple[float, float, float] = (3.0, 3.0, 3.0)
    fps: float = 30.0
    n_frames: int = 150
    names: tuple[str, ...] = field(default=())

    def render(self, frame: int) -> dict[str, np.ndarray]:
        """``{camera name: (H, W) float32 z-depth in metres}`` at ``frame``; 0 = nothing hit."""
        boxes = np.array([np.concatenate(b.at(frame)) for b in self.boxes], dtype=np.float64).reshape(-1, 6)
        caps = [np.concatenate([*blob.segment_at(frame), [blob.radius_m]]) for blob in self.blobs if blob.present(frame)]
        caps = np.array(caps, dtype=np.float64).reshape(-1, 7)
        out = {}
        for camera in self.cameras:
            depth = np.empty(camera.shape, dtype=np.float32)
            _raycast_kernel(camera.ray_map, np.asarray(camera.T_world_camera), boxes, caps, depth)
            out[camera.name] = depth
        return out


def demo_scene(n_frames: int = 150, fps: float = 30.0) -> Scene:
    """The built-in scene: a 6 m x 6 m x 3 m room, a table, a box moved at 1/3 of the sequence,
    and a person-sized blob walking across the room during the second half."""
    room = [
        Box((-3.0, -3.0, -0.1), (3.0, 3.0, 0.0), "floor"),
        Box((-3.0, 3.0, 0.0), (3.0, 3.1, 3.0), "wall_north"),
        Box((3.0, -3.0, 0.0), (3.1, 3.0, 3.0), "wall_east"),
        Box((-3.1, -3.0, 0.0), (-3.0, 3.0, 3.0), "wall_west"),
    ]
    furniture = [
        Box((0.8, 1.5, 0.0), (2.0, 2.3, 0.75), "table"),
        Box((-1.6, 1.0, 0.0), (-1.1, 1.5, 0.5), "box", move_frame=n_frames // 3, move_by_m=(3.4, -0.3, 0.0)),
    ]
    person = Blob((-2.0, -0.5), (2.0, 0.5), start_frame=n_frames // 2, end_frame=n_frames - 1,
                  appear_frame=n_frames // 2)
    camera = Camera.look_at("kinect", KINECT_V1, eye=(0.0, -2.9, 2.2), target=(0.0, 1.0, 0.6))
    return Scene((camera,), tuple(room + furniture), (person,), fps=fps, n_frames=n_frames)
