"""Pinhole depth cameras: intrinsics, Brown-Conrady and rational distortion, pose, projection.

Frames (see ``docs/decisions.md``):

* world: metres, z up;
* camera: OpenCV, x right, y down, z forward (the optical axis), metres.

``T_world_camera`` maps camera coordinates into the world:
``p_world = R @ p_camera + t`` with ``T_world_camera = [[R, t], [0, 1]]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

__all__ = ["Intrinsics", "Camera", "as_transform", "look_at_transform"]

_UNDISTORT_ITERATIONS = 20
#: Rational model: bisections of the radius, then Newton steps; how far its one-to-one domain is searched.
_BISECTIONS, _NEWTON_STEPS, _DOMAIN_SEARCH = 40, 4, 10.0


def _as_float_array(value, shape, what: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"Expected {what} as numbers with shape {shape}, got {value!r}") from exc
    if array.shape != shape:
        raise ValueError(f"Expected {what} with shape {shape}, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"Expected finite values in {what}, got {array.tolist()}")
    return array


def _distortion(value) -> tuple[float, ...]:
    """Validate distortion coefficients: 5 (Brown-Conrady) or 8 (rational); 8 without k4..k6 become 5."""
    what = "distortion with shape (5,) (k1, k2, p1, p2, k3) or (8,) (k1, k2, p1, p2, k3, k4, k5, k6)"
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"Expected {what}, got {value!r}") from exc
    if array.shape not in ((5,), (8,)):
        raise ValueError(f"Expected {what}, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"Expected finite values in distortion, got {array.tolist()}")
    if len(array) == 8 and not array[5:].any():
        array = array[:5]
    return tuple(float(v) for v in array)


def as_transform(value, what: str = "T_world_camera") -> np.ndarray:
    """Validate a rigid 4x4 transform and return it as a read-only float64 array."""
    matrix = _as_float_array(value, (4, 4), what)
    if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise ValueError(f"Expected the last row of {what} to be [0, 0, 0, 1], got {matrix[3].tolist()}")
    rotation = matrix[:3, :3]
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-5) or np.linalg.det(rotation) < 0:
        raise ValueError(
            f"Expected the upper-left 3x3 block of {what} to be a rotation matrix "
            f"(orthonormal, determinant +1), got determinant {np.linalg.det(rotation):.6f}"
        )
    matrix = matrix.copy()
    matrix.setflags(write=False)
    return matrix


def look_at_transform(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``T_world_camera`` of a camera at ``eye`` (world, m) whose optical axis points at ``target``."""
    eye = _as_float_array(eye, (3,), "eye")
    target = _as_float_array(target, (3,), "target")
    up = _as_float_array(up, (3,), "up")
    forward = target - eye
    if np.linalg.norm(forward) < 1e-9:
        raise ValueError(f"Expected target different from eye, got both at {eye.tolist()}")
    z_axis = forward / np.linalg.norm(forward)
    x_axis = np.cross(z_axis, up)
    if np.linalg.norm(x_axis) < 1e-9:
        raise ValueError(f"Expected up {up.tolist()} not parallel to the viewing direction {z_axis.tolist()}")
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    transform = np.eye(4)
    transform[:3, 0], transform[:3, 1], transform[:3, 2], transform[:3, 3] = x_axis, y_axis, z_axis, eye
    return transform


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels, with optional lens distortion in OpenCV's model and order.

    ``distortion`` is Brown-Conrady's ``(k1, k2, p1, p2, k3)``, or OpenCV's rational model
    ``(k1, k2, p1, p2, k3, k4, k5, k6)`` (the Azure Kinect's), whose radial factor is
    ``(1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)``. All zero means an ideal
    pinhole. Eight coefficients with ``k4 = k5 = k6 = 0`` are the Brown-Conrady model and are kept
    as its five.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self):
        for name in ("fx", "fy"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"Expected {name} > 0 (pixels), got {value!r}")
        for name in ("cx", "cy"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value)):
                raise ValueError(f"Expected {name} a finite number (pixels), got {value!r}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 < value <= 16384:
                raise ValueError(f"Expected {name} an integer in 1..16384 (pixels), got {value!r}")
        object.__setattr__(self, "distortion", _distortion(self.distortion))
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))

    @property
    def has_distortion(self) -> bool:
        return any(v != 0.0 for v in self.distortion)

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(height, width)``."""
        return (self.height, self.width)

    @property
    def is_rational(self) -> bool:
        """Whether the distortion has the rational model's denominator (k4, k5, k6)."""
        return len(self.distortion) == 8

    def _radial(self, r2: np.ndarray) -> np.ndarray:
        """The radial factor at squared radius ``r2`` (normalised coordinates)."""
        k1, k2, _, _, k3 = self.distortion[:5]
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        if self.is_rational:
            k4, k5, k6 = self.distortion[5:]
            radial = radial / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        return radial

    @cached_property
    def domain_radius(self) -> float:
        """Normalised radius (``tan`` of the angle off the axis) up to which the rational model is
        one-to-one: where the distorted radius ``r * radial(r^2)`` stops growing (a wide-angle lens
        folds back beyond it) or its denominator reaches zero; searched up to ``_DOMAIN_SEARCH``.
        Infinite for the Brown-Conrady model (no limit applied)."""
        if not self.is_rational:
            return math.inf
        r = np.linspace(0.0, _DOMAIN_SEARCH, 100_001)[1:]
        k4, k5, k6 = self.distortion[5:]
        with np.errstate(all="ignore"):
            distorted = r * self._radial(r * r)
            bad = (1.0 + r * r * (k4 + r * r * (k5 + r * r * k6)) <= 0) | ~np.isfinite(distorted)
            bad[1:] |= np.diff(distorted) <= 0
        return float(r[np.argmax(bad)]) if bad.any() else _DOMAIN_SEARCH

    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Apply distortion to normalised image coordinates ``xy : (N, 2)`` (x/z, y/z)."""
        if not self.has_distortion:
            return xy
        p1, p2 = self.distortion[2:4]
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = self._radial(r2)
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def undistort(self, xy_distorted: np.ndarray) -> np.ndarray:
        """Invert :meth:`distort`. Brown-Conrady: fixed-point iteration (OpenCV's ``undistortPoints``
        scheme). Rational: the radius by bisection inside :attr:`domain_radius`, then Newton steps
        on the full model (the Azure Kinect SDK's unprojection is Newton's; the fixed point does not
        converge over a wide-angle lens); a point beyond the domain (a fisheye's image corners, which
        read nothing) gets the ray at its edge, in its direction."""
        if not self.has_distortion:
            return xy_distorted
        if self.is_rational:
            return self._undistort_rational(np.asarray(xy_distorted, dtype=np.float64))
        p1, p2 = self.distortion[2:4]
        xd, yd = xy_distorted[..., 0], xy_distorted[..., 1]
        x, y = xd.copy(), yd.copy()
        for _ in range(_UNDISTORT_ITERATIONS):
            r2 = x * x + y * y
            radial = self._radial(r2)
            dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            x = (xd - dx) / radial
            y = (yd - dy) / radial
        return np.stack([x, y], axis=-1)

    def _undistort_rational(self, xy_distorted: np.ndarray) -> np.ndarray:
        radius_d = np.hypot(xy_distorted[..., 0], xy_distorted[..., 1])
        low, high = np.zeros_like(radius_d), np.full_like(radius_d, self.domain_radius)
        for _ in range(_BISECTIONS):  # the radial part alone: r * radial(r^2) grows over the domain
            mid = 0.5 * (low + high)
            beyond = mid * self._radial(mid * mid) > radius_d
            high, low = np.where(beyond, mid, high), np.where(beyond, low, mid)
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(radius_d > 0, 0.5 * (low + high) / radius_d, 1.0)
        xy = xy_distorted * scale[..., None]
        error = self.distort(xy) - xy_distorted
        for _ in range(_NEWTON_STEPS):  # the tangential terms, kept only where they reduce the error
            (a, b), (c, d) = np.moveaxis(self._jacobian(xy), (-2, -1), (0, 1))
            with np.errstate(invalid="ignore", divide="ignore"):  # a singular step is never better
                det = a * d - b * c
                step = np.stack([d * error[..., 0] - b * error[..., 1], a * error[..., 1] - c * error[..., 0]], -1)
                moved = xy - step / det[..., None]
                moved_error = self.distort(moved) - xy_distorted
                smaller = np.hypot(moved_error[..., 0], moved_error[..., 1]) < np.hypot(error[..., 0], error[..., 1])
                better = smaller & (np.hypot(moved[..., 0], moved[..., 1]) < self.domain_radius)
            xy = np.where(better[..., None], moved, xy)
            error = np.where(better[..., None], moved_error, error)
        return xy

    def _jacobian(self, xy: np.ndarray) -> np.ndarray:
        """``(..., 2, 2)``: derivatives of :meth:`distort` (rows xd, yd; columns x, y)."""
        k1, k2, p1, p2, k3, k4, k5, k6 = self.distortion
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        a, b = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)), 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
        da, db = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2), k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
        radial, dradial = a / b, (da * b - a * db) / (b * b)  # d radial / d r^2
        jacobian = np.empty(xy.shape[:-1] + (2, 2))
        jacobian[..., 0, 0] = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x
        jacobian[..., 0, 1] = jacobian[..., 1, 0] = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
        jacobian[..., 1, 1] = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x
        return jacobian

    def pixels_from_normalised(self, xy: np.ndarray) -> np.ndarray:
        """Undistorted normalised coordinates ``(N, 2)`` to pixel coordinates ``(N, 2)`` (u, v)."""
        xy = self.distort(xy)
        return np.stack([self.fx * xy[..., 0] + self.cx, self.fy * xy[..., 1] + self.cy], axis=-1)

    def normalised_from_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Pixel coordinates ``(N, 2)`` to undistorted normalised coordinates ``(N, 2)``."""
        xy = np.stack([(uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy], axis=-1)
        return self.undistort(xy)


@dataclass(frozen=True, eq=False)
class Camera:
    """A calibrated depth camera.

    Parameters
    ----------
    name : str
        Used as the folder name under ``depth/`` in a sequence.
    intrinsics : Intrinsics
    T_world_camera : (4, 4) array
        Rigid transform from camera to world coordinates (metres).
    depth_scale : float
        Metres per stored depth unit (0.001 for millimetre PNGs).
    """

    name: str
    intrinsics: Intrinsics
    T_world_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    depth_scale: float = 0.001

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name or any(c in self.name for c in "/\\") or self.name in (".", ".."):
            raise ValueError(f"Expected a camera name usable as a folder name, got {self.name!r}")
        if not isinstance(self.intrinsics, Intrinsics):
            raise ValueError(f"Expected intrinsics of type Intrinsics, got {type(self.intrinsics).__name__}")
        object.__setattr__(self, "T_world_camera", as_transform(self.T_world_camera))
        scale = self.depth_scale
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not np.isfinite(scale) or scale <= 0:
            raise ValueError(f"Expected depth_scale > 0 (metres per unit), got {scale!r}")
        object.__setattr__(self, "depth_scale", float(scale))

    @classmethod
    def look_at(cls, name: str, intrinsics: Intrinsics, eye, target, up=(0.0, 0.0, 1.0), depth_scale: float = 0.001):
        return cls(name, intrinsics, look_at_transform(eye, target, up), depth_scale)

    @cached_property
    def T_camera_world(self) -> np.ndarray:
        inverse = np.eye(4)
        rotation = self.T_world_camera[:3, :3]
        inverse[:3, :3] = rotation.T
        inverse[:3, 3] = -rotation.T @ self.T_world_camera[:3, 3]
        inverse.setflags(write=False)
        return inverse

    @property
    def shape(self) -> tuple[int, int]:
        return self.intrinsics.shape

    def camera_from_world(self, points_world) -> np.ndarray:
        """``points_world : (..., 3)`` to camera coordinates ``(..., 3)``."""
        points = np.asarray(points_world, dtype=np.float64)
        return points @ self.T_camera_world[:3, :3].T + self.T_camera_world[:3, 3]

    def world_from_camera(self, points_camera) -> np.ndarray:
        points = np.asarray(points_camera, dtype=np.float64)
        return points @ self.T_world_camera[:3, :3].T + self.T_world_camera[:3, 3]

    def project(self, points_world) -> tuple[np.ndarray, np.ndarray]:
        """Project world points.

        Returns ``uv : (..., 2)`` pixel coordinates (pixel centres at integers) and
        ``z : (...)`` depth along the optical axis in metres; points with ``z <= 0``, or beyond a
        rational lens model's :attr:`~Intrinsics.domain_radius`, get NaN ``uv``.
        """
        points_camera = self.camera_from_world(points_world)
        z = points_camera[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = points_camera[..., :2] / z[..., None]
        xy[z <= 0] = np.nan
        if self.intrinsics.is_rational:  # beyond the lens model's domain a point would fold back into the image
            xy[np.hypot(xy[..., 0], xy[..., 1]) >= self.intrinsics.domain_radius] = np.nan
        return self.intrinsics.pixels_from_normalised(xy), z

    def backproject(self, uv, depth_m) -> np.ndarray:
        """Pixels ``uv : (..., 2)`` with z-depth ``depth_m : (...)`` (metres) to world points ``(..., 3)``."""
        uv = np.asarray(uv, dtype=np.float64)
        depth = np.asarray(depth_m, dtype=np.float64)
        xy = self.intrinsics.normalised_from_pixels(uv)
        points_camera = np.concatenate([xy * depth[..., None], depth[..., None]], axis=-1)
        return self.world_from_camera(points_camera)

    @cached_property
    def ray_map(self) -> np.ndarray:
        """``(H, W, 2)`` float32: undistorted normalised coordinates of every pixel centre."""
        v, u = np.mgrid[0 : self.intrinsics.height, 0 : self.intrinsics.width]
        rays = self.intrinsics.normalised_from_pixels(np.stack([u, v], axis=-1).astype(np.float64))
        rays = rays.astype(np.float32)
        rays.setflags(write=False)
        return rays

    @cached_property
    def ray_extents(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per pixel column the min and max of its rays' normalised x, per row of their y (from
        :attr:`ray_map`, so distortion is included): ``(x_lo (W,), x_hi (W,), y_lo (H,), y_hi (H,))``."""
        rays = self.ray_map
        return rays[..., 0].min(axis=0), rays[..., 0].max(axis=0), rays[..., 1].min(axis=1), rays[..., 1].max(axis=1)

    def backproject_image(self, depth_m: np.ndarray) -> np.ndarray:
        """A depth image ``(H, W)`` in metres to world points ``(H, W, 3)``; 0 stays a point at the camera centre."""
        depth = np.asarray(depth_m, dtype=np.float64)
        if depth.shape != self.shape:
            raise ValueError(f"Expected a depth image of shape {self.shape} for camera {self.name!r}, got {depth.shape}")
        points_camera = np.concatenate([self.ray_map * depth[..., None], depth[..., None]], axis=-1)
        return self.world_from_camera(points_camera)
