"""Placing a camera in the world: a pose given by hand, or fitted to the floor in a depth image.

A ROS bag or a live camera does not say where the camera is; occlupose's world has z up and the
floor at z = 0. :class:`CameraPose` is a pose given as ``x,y,z,yaw,pitch,roll`` (metres, degrees,
REP 103 body frame); :func:`place_camera` fits the floor (RANSAC, :class:`FloorFit`) when none is given.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from ..camera import Camera

__all__ = ["CameraPose", "FloorFit", "fit_floor", "T_world_camera_from_floor", "place_camera"]


#: The camera's body frame (REP 103: x forward, y left, z up) in its optical frame's terms: the columns
#: of this matrix are the optical z (forward), -x (left) and -y (up) axes.
_R_BODY_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _rotation(axis: int, angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    rotation = np.eye(3)
    rotation[i, i], rotation[i, j], rotation[j, i], rotation[j, j] = c, -s, s, c
    return rotation


@dataclass(frozen=True)
class CameraPose:
    """A camera's place in the world (``--camera-pose x,y,z,yaw,pitch,roll``).

    Position in metres (world z up, floor z = 0). Angles in degrees of the camera's body frame
    (REP 103: x forward along the optical axis, y left, z up): ``yaw`` about the world z axis from
    +x, anticlockwise seen from above; ``pitch`` tilts the optical axis down when positive; ``roll``
    turns the camera about its optical axis, raising its left side when positive. All zero: a
    level camera looking along world +x.
    """

    x_m: float
    y_m: float
    z_m: float
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0

    def __post_init__(self):
        for name, value in vars(self).items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"Expected {name} a finite number, got {value!r}")

    @classmethod
    def from_text(cls, text: str) -> "CameraPose":
        """Parse ``"x,y,z,yaw,pitch,roll"`` (metres, degrees)."""
        try:
            values = [float(v) for v in text.split(",")]
        except ValueError:
            values = []
        if len(values) != 6 or not all(math.isfinite(v) for v in values):
            raise ValueError(f"Expected the camera pose as x,y,z,yaw,pitch,roll (6 numbers: metres, degrees), got {text!r}")
        return cls(*values)

    def T_world_camera(self) -> np.ndarray:
        """``(4, 4)``: optical camera frame (x right, y down, z forward) to world."""
        yaw, pitch, roll = (math.radians(a) for a in (self.yaw_deg, self.pitch_deg, self.roll_deg))
        transform = np.eye(4)
        transform[:3, :3] = _rotation(2, yaw) @ _rotation(1, pitch) @ _rotation(0, roll) @ _R_BODY_OPTICAL
        transform[:3, 3] = (self.x_m, self.y_m, self.z_m)
        return transform


@dataclass(frozen=True)
class FloorFit:
    """Parameters of the floor estimate of :func:`place_camera` (RANSAC plane fit, metres)."""

    inlier_m: float = 0.03
    iterations: int = 300
    max_tilt_deg: float = 70.0  # between the floor's normal and the camera's up (-y): the camera is roughly upright
    min_inlier_share: float = 0.05  # of the valid readings
    lowest_share: float = 0.7  # a plane with this share of the best plane's inliers, lower down, is the floor
    refinements: int = 3
    heights_m: tuple[float, float] = (0.1, 5.0)
    max_points: int = 20_000
    fallback_height_m: float = 1.0  # a level camera this high when no floor is found


def fit_floor(points_camera: np.ndarray, fit: FloorFit, rng: np.random.Generator):
    """The floor under a camera from ``points_camera : (N, 3)`` (camera frame, metres).

    Returns ``(up : (3,) unit vector in the camera frame, height_m, n_inliers)``, or None when no
    plane facing the camera's up direction holds ``min_inlier_share`` of the points. Among the
    planes holding at least ``lowest_share`` of the best plane's inliers, the lowest wins (the
    floor, not a table top).
    """
    n = len(points_camera)
    if n < 3:
        return None
    a, b, c = (points_camera[rng.integers(0, n, fit.iterations)] for _ in range(3))
    normals = np.cross(b - a, c - a)
    lengths = np.linalg.norm(normals, axis=1)
    up = normals / np.maximum(lengths, 1e-12)[:, None]
    up *= np.where(up[:, 1] > 0, -1.0, 1.0)[:, None]  # up points along the camera's -y
    heights = -np.einsum("ij,ij->i", up, a)
    ok = (lengths > 1e-9) & (-up[:, 1] > math.cos(math.radians(fit.max_tilt_deg))) & (heights > 0)
    counts = (np.abs(points_camera @ up[ok].T + heights[ok]) < fit.inlier_m).sum(axis=0)
    if not len(counts) or counts.max() < fit.min_inlier_share * n:
        return None
    best = np.flatnonzero(ok)[np.argmax(np.where(counts >= fit.lowest_share * counts.max(), heights[ok], -np.inf))]
    normal, height = up[best], heights[best]
    for _ in range(fit.refinements):  # least squares on the inliers, which are then chosen again
        inliers = points_camera[np.abs(points_camera @ normal + height) < fit.inlier_m]
        if len(inliers) < 3:
            return None
        centre = inliers.mean(axis=0)
        normal = np.linalg.svd(inliers - centre, full_matrices=False)[2][2]
        normal = -normal if normal[1] > 0 else normal
        height = -float(normal @ centre)
    if not fit.heights_m[0] <= height <= fit.heights_m[1]:
        return None
    return normal, height, len(inliers)


def T_world_camera_from_floor(up_camera: np.ndarray, height_m: float) -> np.ndarray:
    """``(4, 4)``: the camera ``height_m`` above the floor at the world origin, the world x axis
    along the optical axis's horizontal direction; ``up_camera : (3,)`` is the world z axis in
    camera coordinates."""
    z_axis = np.asarray(up_camera, dtype=np.float64) / np.linalg.norm(up_camera)
    forward = np.array([0.0, 0.0, 1.0]) if abs(z_axis[2]) < 0.99 else np.array([0.0, -1.0, 0.0])  # looking straight down
    x_axis = forward - (forward @ z_axis) * z_axis
    x_axis /= np.linalg.norm(x_axis)
    transform = np.eye(4)
    transform[:3, :3] = np.stack([x_axis, np.cross(z_axis, x_axis), z_axis])  # rows: world axes in camera coordinates
    transform[2, 3] = height_m
    return transform


def place_camera(camera: Camera, depth_m: np.ndarray, pose: CameraPose | None = None, fit: FloorFit = FloorFit(),
                 seed: int = 0) -> tuple[Camera, str]:
    """``camera`` with a world pose, and a sentence saying where it came from.

    With ``pose``, that pose. Without, the floor is fitted to the readings of ``depth_m : (H, W)``
    (metres) and the camera put above the world origin at the fitted height, its optical axis
    along +x seen from above (the floor is z = 0). With no floor in view (see :func:`fit_floor`),
    a level camera ``fit.fallback_height_m`` high, with a warning.
    """
    if pose is not None:
        return _with_pose(camera, pose.T_world_camera()), f"given: {pose}"
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.shape != camera.shape:
        raise ValueError(f"Expected a depth image of shape {camera.shape} for camera {camera.name!r}, got {depth.shape}")
    valid = depth > 0
    points = np.concatenate([camera.ray_map[valid] * depth[valid, None], depth[valid, None]], axis=1)
    rng = np.random.default_rng(seed)
    if len(points) > fit.max_points:
        points = points[rng.choice(len(points), fit.max_points, replace=False)]
    found = fit_floor(points, fit, rng)
    if found is None:
        warnings.warn(f"camera {camera.name!r}: no floor found in the first frame; a level camera "
                      f"{fit.fallback_height_m:g} m high is assumed (pass --camera-pose)", stacklevel=2)
        return _with_pose(camera, CameraPose(0.0, 0.0, fit.fallback_height_m).T_world_camera()), \
            f"assumed: level, {fit.fallback_height_m:g} m high (no floor found in the first frame)"
    up, height, n_inliers = found
    pitch, roll = math.degrees(-math.asin(up[2])), math.degrees(math.atan2(-up[0], -up[1]))
    return _with_pose(camera, T_world_camera_from_floor(up, height)), \
        (f"from the floor ({n_inliers} points of the first frame): {height:.3f} m high, pitched {pitch:.1f} deg down, "
         f"roll {roll:.1f} deg; as --camera-pose 0,0,{height:.3f},0,{pitch:.2f},{roll:.2f}")


def _with_pose(camera: Camera, T_world_camera: np.ndarray) -> Camera:
    return Camera(camera.name, camera.intrinsics, T_world_camera, camera.depth_scale)
