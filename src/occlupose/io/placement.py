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

__all__ = ["CameraPose", "FloorFit", "FloorEstimate", "Placement", "fit_floor", "estimate_floor", "floor_problem",
           "T_world_camera_from_floor", "place_camera"]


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
    """Parameters of the floor estimate of :func:`place_camera` (RANSAC plane fit, metres).

    A plane is accepted as the floor only when it is plausible (:func:`floor_problem`): below the
    camera, the camera's roll within ``max_roll_deg``, its readings covering ``min_area_share`` of
    the image, and almost nothing seen under it (``max_under_share`` of the readings more than
    ``under_floor_m`` below it: a depth camera cannot see through the floor).
    """

    inlier_m: float = 0.03
    iterations: int = 300
    max_tilt_deg: float = 70.0  # between the floor's normal and the camera's up (-y): the camera is roughly upright
    min_inlier_share: float = 0.05  # of the valid readings
    lowest_share: float = 0.7  # a plane with this share of the best plane's inliers, lower down, is the floor
    refinements: int = 3
    heights_m: tuple[float, float] = (0.1, 5.0)
    max_points: int = 20_000
    max_roll_deg: float = 20.0  # a camera on a wall, a tripod or a robot's head stands upright; a rolled one needs a pose
    min_area_share: float = 0.05  # of the image's 20 x 20 tiles holding floor readings
    under_floor_m: float = 0.10  # a reading this far under the plane (plus under_floor_per_m2 z^2, for the noise
    under_floor_per_m2: float = 0.02  # of depth sensors, at most about 0.003 z^2 sigma) is seen through the floor ...
    max_under_share: float = 0.01  # ... and a plane with more than this share of the readings so is no floor
    fallback_height_m: float = 1.0  # where an unknown camera is put (level, this high) so it can be shown


def fit_floor(points_camera: np.ndarray, fit: FloorFit, rng: np.random.Generator):
    """The floor under a camera from ``points_camera : (N, 3)`` (camera frame, metres).

    Returns ``(up : (3,) unit vector in the camera frame, height_m, n_inliers)``, or None when no
    plane facing the camera's up direction holds ``min_inlier_share`` of the points. Among the
    planes holding at least ``lowest_share`` of the best plane's inliers, the lowest wins (the
    floor, not a table top). Whether the plane is plausible is :func:`floor_problem`'s question.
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
        normal, height = _plane(inliers)
    if not fit.heights_m[0] <= height <= fit.heights_m[1] or -normal[1] <= math.cos(math.radians(fit.max_tilt_deg)):
        return None  # (the refined plane may have turned to a wall seen from close by)
    return normal, height, len(inliers)


def _plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane through ``points : (N, 3)``: its normal along the camera's up (-y) and its height."""
    centre = points.mean(axis=0)
    normal = np.linalg.svd(points - centre, full_matrices=False)[2][2]
    normal = -normal if normal[1] > 0 else normal
    return normal, -float(normal @ centre)


def _pitch_roll_deg(up_camera: np.ndarray) -> tuple[float, float]:
    """The camera's pitch (down > 0) and roll (left side up > 0) from the world's up in camera coordinates."""
    return math.degrees(-math.asin(float(np.clip(up_camera[2], -1, 1)))), \
        math.degrees(math.atan2(-up_camera[0], -up_camera[1]))


@dataclass(frozen=True, eq=False)
class FloorEstimate:
    """A plane fitted as the floor of one depth image, with what says whether it is one.

    ``up_camera : (3,)`` the floor's normal in camera coordinates, ``height_m`` the camera's height
    above it; ``pitch_deg`` / ``roll_deg`` the camera's angles it implies; ``n_inliers`` readings on
    it; ``area_share`` the share of the image's 20 x 20 tiles holding them; ``under_share`` the
    share of all readings seen under it (see :class:`FloorFit`); ``spread`` the largest
    change of (height_m, pitch_deg, roll_deg) when the plane is fitted to one half of its readings
    only (left, right, near or far half): the fit's uncertainty, systematic errors included.
    """

    up_camera: np.ndarray
    height_m: float
    pitch_deg: float
    roll_deg: float
    n_inliers: int
    area_share: float
    under_share: float
    spread: tuple[float, float, float]


def estimate_floor(camera: Camera, depth_m: np.ndarray, fit: FloorFit = FloorFit(), seed: int = 0) -> FloorEstimate | None:
    """The floor in ``depth_m : (H, W)`` (metres, 0 = no reading) seen by ``camera``, or None when no
    plane facing up holds ``fit.min_inlier_share`` of the readings (see :func:`fit_floor`)."""
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.shape != camera.shape:
        raise ValueError(f"Expected a depth image of shape {camera.shape} for camera {camera.name!r}, got {depth.shape}")
    valid = depth > 0
    rows, cols = np.nonzero(valid)
    points = np.concatenate([camera.ray_map[valid] * depth[valid, None], depth[valid, None]], axis=1)
    rng = np.random.default_rng(seed)
    sample = points if len(points) <= fit.max_points else points[rng.choice(len(points), fit.max_points, replace=False)]
    found = fit_floor(sample, fit, rng)
    if found is None:
        return None
    up, height, _ = found
    above = points @ up + height
    on = np.abs(above) < fit.inlier_m
    height_tiles, width_tiles = (rows[on] * 20) // depth.shape[0], (cols[on] * 20) // depth.shape[1]
    area = len(np.unique(height_tiles * 20 + width_tiles)) / 400.0
    pitch, roll = _pitch_roll_deg(up)
    halves = (cols[on] < depth.shape[1] / 2, points[on, 2] < np.median(points[on, 2]))
    spread = np.zeros(3)
    for half in (h for mask in halves for h in (mask, ~mask)):
        if half.sum() >= 3:
            sub_up, sub_height = _plane(points[on][half])
            spread = np.maximum(spread, np.abs(np.array([sub_height, *_pitch_roll_deg(sub_up)]) - (height, pitch, roll)))
    return FloorEstimate(up, float(height), pitch, roll, int(on.sum()), float(area),
                         float((above < -(fit.under_floor_m + fit.under_floor_per_m2 * points[:, 2] ** 2)).mean()),
                         tuple(float(v) for v in spread))


def floor_problem(estimate: FloorEstimate | None, fit: FloorFit = FloorFit()) -> str | None:
    """Why ``estimate`` is not the floor (a sentence), or None when it is plausible (see :class:`FloorFit`)."""
    if estimate is None:
        return (f"no plane facing up (within {fit.max_tilt_deg:g} deg of the camera's up), {fit.heights_m[0]:g}-"
                f"{fit.heights_m[1]:g} m under the camera, holds {fit.min_inlier_share:.0%} of the readings")
    if abs(estimate.roll_deg) > fit.max_roll_deg:
        return (f"the best plane would roll the camera {estimate.roll_deg:.0f} deg, more than the "
                f"{fit.max_roll_deg:g} deg an upright camera allows")
    if estimate.under_share > fit.max_under_share:
        return (f"the best plane has {estimate.under_share:.1%} of the readings well under it (at most "
                f"{fit.max_under_share:.0%}: nothing is seen through a floor)")
    if estimate.area_share < fit.min_area_share:
        return f"the best plane covers {estimate.area_share:.0%} of the image (at least {fit.min_area_share:.0%})"
    return None


@dataclass(frozen=True, eq=False)
class Placement:
    """How a camera got its world pose: ``source`` "given" (``--camera-pose``), "floor" (fitted,
    ``floor`` holds the fit) or "unknown" (no plausible floor in view: the camera is put level,
    ``FloorFit.fallback_height_m`` high, only so that it can be shown); ``text`` says it in a sentence."""

    source: str
    text: str
    floor: FloorEstimate | None = None

    @property
    def known(self) -> bool:
        return self.source != "unknown"

    def __str__(self) -> str:
        return self.text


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
                 seed: int = 0) -> tuple[Camera, Placement]:
    """``camera`` with a world pose, and the :class:`Placement` that says where it came from.

    With ``pose``, that pose. Without, the floor is fitted to the readings of ``depth_m : (H, W)``
    (metres; :func:`estimate_floor`) and, when it is plausible (:func:`floor_problem`), the camera
    is put above the world origin at the fitted height, its optical axis along +x seen from above
    (the floor is z = 0). With no plausible floor in view the pose is unknown (``placement.known``
    is False, with a warning): the camera is put level, ``fit.fallback_height_m`` high, and
    tracking refuses it until a pose is given.
    """
    if pose is not None:
        return _with_pose(camera, pose.T_world_camera()), Placement("given", f"given: {pose}")
    estimate = estimate_floor(camera, depth_m, fit, seed)
    problem = floor_problem(estimate, fit)
    if problem is not None:
        warnings.warn(f"camera {camera.name!r}: no floor in view of the first frame ({problem}); its pose is "
                      "unknown: pass --camera-pose X,Y,Z,YAW,PITCH,ROLL", stacklevel=2)
        return _with_pose(camera, CameraPose(0.0, 0.0, fit.fallback_height_m).T_world_camera()), \
            Placement("unknown", f"unknown: no floor in view of the first frame ({problem}); "
                      "pass --camera-pose X,Y,Z,YAW,PITCH,ROLL", estimate)
    e = estimate
    spread_h, spread_pitch, spread_roll = e.spread
    return _with_pose(camera, T_world_camera_from_floor(e.up_camera, e.height_m)), Placement(
        "floor", f"from the floor ({e.n_inliers} readings of the first frame, {e.area_share:.0%} of the image): "
        f"{e.height_m:.3f} m high (+-{spread_h:.3f}), pitched {e.pitch_deg:.1f} deg down (+-{spread_pitch:.1f}), "
        f"roll {e.roll_deg:.1f} deg (+-{spread_roll:.1f}); as --camera-pose 0,0,{e.height_m:.3f},0,"
        f"{e.pitch_deg:.2f},{e.roll_deg:.2f}", e)


def _with_pose(camera: Camera, T_world_camera: np.ndarray) -> Camera:
    return Camera(camera.name, camera.intrinsics, T_world_camera, camera.depth_scale)
