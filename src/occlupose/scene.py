"""A small analytic scene, built in code, for the tests of stages 1-2 (the demo uses the simulator).

A room (floor and walls as boxes), furniture as axis-aligned boxes that can be moved at a given
frame, and person-sized blobs (vertical capsules) that walk along straight paths. Depth images are
exact ray casts (the simulator's ray caster, :mod:`occlupose.sim.render`), without sensor noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Camera, Intrinsics

__all__ = ["Box", "Blob", "Scene", "demo_scene", "KINECT_V1"]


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

    def render(self, frame: int) -> dict[str, np.ndarray]:
        """``{camera name: (H, W) float32 z-depth in metres}`` at ``frame``; 0 = nothing hit."""
        from .sim.render import Primitives, render

        boxes = [[*(lo + hi) / 2, *(hi - lo) / 2, 0.0] for lo, hi in (b.at(frame) for b in self.boxes)]
        caps = [np.concatenate([*blob.segment_at(frame), [blob.radius_m]]) for blob in self.blobs if blob.present(frame)]
        prims = Primitives.build(None, boxes, np.arange(len(boxes)), caps, np.full(len(caps), 1000))
        return {camera.name: render(camera, prims).depth_m for camera in self.cameras}


def demo_scene(n_frames: int = 150, fps: float = 30.0) -> Scene:
    """The analytic test scene (issue 2's demo): a 6 m x 6 m x 3 m room, a table, a box moved at 1/3
    of the sequence, and a person-sized blob walking across the room during the second half."""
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
