"""Depth-sensor models: an exact ray-cast depth image in, a realistic depth frame out.

:func:`apply_sensor` runs, per frame (each step one numba kernel with a naive twin in
``tests/test_sensor.py``):

1. the incidence angle ``theta`` (surface normal vs camera ray) of every pixel, from given normals
   or estimated from the depth image (``_theta_from_normals`` / ``_theta_from_depth``);
2. lateral noise: every pixel reads the clean image at a pixel jittered by ``N(0, sigma_L)``,
   nearest neighbour, so edges move instead of blurring (``_lateral_kernel``);
3. depth discontinuities (``_edge_kernel``) and the IR-projector shadow (``_shadow_kernel``; for a
   stereo camera, what the second imager cannot see), both found on the jittered, still noise-free image;
4. per pixel (``_measure_kernel``): edge dropout or flying pixels, axial Gaussian noise, disparity
   quantisation (Kinect v1), storage rounding, shadow, random and grazing dropout, near/far limits.

Sources of the constants are collected in ``shared/data/NOISE_MODELS.md`` (developer notes): Kinect v1 disparity mapping of
the NYU Depth v2 toolbox ``Z = 351.3 / (1092.5 - d)`` (step ``~2.85e-3 Z^2``, checked on real
frames); axial and lateral noise of Nguyen, Izadi & Lovell (3DIMPVT 2012); Kinect v2 axial noise
of Fankhauser et al. (ICAR 2015); ROS default Kinect v1 intrinsics. The presets, their numbers and
sources are tabled in ``docs/sensors.md``; :data:`SENSOR_PRESETS` holds them by name.

Choices made here (no published value, or a judgement call):

* Kinect v1 disparity noise ``sigma_d`` defaults to 0: Nguyen's ``sigma_z`` is already the total
  measured noise, and Khoshelham's ``sigma_d ~ 0.5`` describes the same noise, so both would count
  it twice. The option is kept (:class:`DisparityQuantisation`).
* Noise is added to the z-depth (the optical-axis coordinate), not to the range along the ray.
* ``theta`` is clipped at ``max_incidence_rad`` (85 deg) in the noise formulas, which diverge at
  90 deg. When estimating ``theta`` from depth, each pixel uses the neighbour (left/right,
  up/down) with the smaller depth change and ignores neighbours across a discontinuity (a jump
  larger than ``edges.jump_fraction`` of the nearer depth); with no usable neighbour on an axis
  the surface is taken as fronto-parallel along it.
* Edges: a valid pixel is an edge when a pixel within ``edges.radius_px`` (square window) has no
  reading or differs by more than ``jump_fraction`` of the nearer depth. Edge pixels drop with
  ``edges.dropout_prob``; otherwise, with ``edges.flying_prob``, they become flying pixels at a
  uniform mix of their depth and the most different neighbour's (before the axial noise).
* Shadow: every pixel is a fronto-parallel patch one pixel wide; the projector (same intrinsics,
  rectified, offset ``baseline_m`` along camera +x) sees a row through a z-buffer with
  ``supersample`` cells per pixel; a pixel is in shadow when the z-buffer cell at its centre holds
  a surface nearer by more than ``tolerance_m``. Columns beyond 4 image widths outside the image
  are not buffered (such pixels are never shadowed).
* Dropout: ``prob`` everywhere, rising linearly to 1 between ``grazing_start_rad`` (70 deg) and
  90 deg. The probabilities of edge and random dropout, the Kinect v2 lateral noise (0.5 px, ToF
  measures per pixel; the notes' "1-2 px" is unverified) and the flying-pixel rate are ours.
* Output is rounded to ``storage_step_m`` (1 mm: OpenNI and libfreenect2 deliver millimetres).
* Randomness: ``2 H W`` words of ``rng.bit_generator.random_raw``, three 21-bit uniforms per word
  (``_deviates_kernel``); normal deviates by the tabulated inverse normal CDF (2^14 points, linear
  interpolation: variance 0.99995, tails cut at 4.1 sigma). Without SVML, ``numpy``'s sampler or
  Box-Muller in the kernels would take most of the 25 ms frame budget; the whole function takes
  about 15 ms per 640x480 frame on 2 cores (9 ms for 512x424).
* The image shape must equal the model's intrinsics, which must be undistorted (pinhole).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtri

from .._jit import njit_parallel, njit_serial, prange
from .._validate import check_float_depth
from ..camera import Intrinsics
from .sensor_models import _HALF_PI, DisparityQuantisation, SensorModel, _check_number

__all__ = ["apply_sensor", "incidence_angle_rad"]

_TWO_PI = 2.0 * math.pi
_BIG = 1.0e30  # stands in for +inf: fastmath kernels must not rely on inf
_BUFFER_MARGIN_WIDTHS = 4  # projector columns buffered beyond each side of the image, in widths


# ----------------------------------------------------------------------------------------------
# Kernels. Arrays: depth (H, W) float32 metres (0 = nothing), theta (H, W) float32 radians.

#: Bits per uniform: each 64-bit word of the bit generator gives three.
_UNIFORM_BITS = 21
#: Inverse normal CDF at 2^14 equal-probability points; linear interpolation between them gives
#: deviates with variance 0.99995 and tails cut at +-4.14 sigma.
_NORMAL_TABLE = ndtri((np.arange(2**14) + 0.5) / 2**14)
_NORMAL_TABLE.setflags(write=False)


@njit_parallel
def _deviates_kernel(raw, table, out):
    """``raw : (2, H, W) uint64`` to ``out : (6, H, W) float32``: 4 normal deviates, then 2 uniforms in (0, 1)."""
    _, h, w = raw.shape
    n = table.shape[0]
    mask = np.uint64((1 << _UNIFORM_BITS) - 1)
    for v in prange(h):
        for u in range(w):
            for j in range(6):
                word = raw[j // 3, v, u]
                bits = (word >> np.uint64(_UNIFORM_BITS * (j % 3))) & mask
                uniform = (float(bits) + 0.5) * (1.0 / (1 << _UNIFORM_BITS))
                if j >= 4:
                    out[j, v, u] = uniform
                    continue
                x = uniform * n - 0.5
                i = min(max(int(math.floor(x)), 0), n - 2)
                out[j, v, u] = table[i] + (x - i) * (table[i + 1] - table[i])


@njit_serial
def _tangent(depth, v, u, dv, du, fx, fy, cx, cy, jump_fraction):
    """Surface step from pixel (v, u) along (dv, du) = (0, 1) or (1, 0), camera metres.

    Uses the neighbour (forward, else backward) with the smaller depth change, ignoring
    neighbours without depth or across a jump; with none, a fronto-parallel step.
    """
    h, w = depth.shape
    z = depth[v, u]
    z_next = depth[v + dv, u + du] if v + dv < h and u + du < w else 0.0
    z_prev = depth[v - dv, u - du] if v - dv >= 0 and u - du >= 0 else 0.0
    jump_next, jump_prev = abs(z_next - z), abs(z_prev - z)
    ok_next = z_next > 0.0 and jump_next <= jump_fraction * min(z_next, z)
    ok_prev = z_prev > 0.0 and jump_prev <= jump_fraction * min(z_prev, z)
    if ok_next and (not ok_prev or jump_next <= jump_prev):
        side, zn = 1, z_next
    elif ok_prev:
        side, zn = -1, z_prev
    else:
        return du * z / fx, dv * z / fy, 0.0
    vn, un = v + side * dv, u + side * du
    tx = ((un - cx) * zn - (u - cx) * z) / fx
    ty = ((vn - cy) * zn - (v - cy) * z) / fy
    return side * tx, side * ty, side * (zn - z)


@njit_serial
def _angle_to_ray(nx, ny, nz, u, v, fx, fy, cx, cy):
    px, py = (u - cx) / fx, (v - cy) / fy
    norms = math.sqrt((nx * nx + ny * ny + nz * nz) * (px * px + py * py + 1.0))
    c = abs(nx * px + ny * py + nz) / norms if norms > 0.0 else 1.0
    return math.acos(min(c, 1.0))


@njit_parallel
def _theta_from_depth(depth, fx, fy, cx, cy, jump_fraction, theta):
    h, w = depth.shape
    for v in prange(h):
        for u in range(w):
            if depth[v, u] <= 0.0:
                theta[v, u] = 0.0
                continue
            ax, ay, az = _tangent(depth, v, u, 0, 1, fx, fy, cx, cy, jump_fraction)
            bx, by, bz = _tangent(depth, v, u, 1, 0, fx, fy, cx, cy, jump_fraction)
            theta[v, u] = _angle_to_ray(ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx, u, v, fx, fy, cx, cy)


@njit_parallel
def _theta_from_normals(depth, normals, fx, fy, cx, cy, theta):
    h, w = depth.shape
    for v in prange(h):
        for u in range(w):
            if depth[v, u] <= 0.0:
                theta[v, u] = 0.0
            else:
                theta[v, u] = _angle_to_ray(normals[v, u, 0], normals[v, u, 1], normals[v, u, 2], u, v, fx, fy, cx, cy)


@njit_parallel
def _lateral_kernel(depth, theta, n_u, n_v, sigma0_px, gain_px, theta_max, depth_out, theta_out):
    h, w = depth.shape
    for v in prange(h):
        for u in range(w):
            t = min(theta[v, u], theta_max)
            sigma = sigma0_px + gain_px * t / (_HALF_PI - t)
            su = min(max(int(math.floor(u + sigma * n_u[v, u] + 0.5)), 0), w - 1)
            sv = min(max(int(math.floor(v + sigma * n_v[v, u] + 0.5)), 0), h - 1)
            depth_out[v, u] = depth[sv, su]
            theta_out[v, u] = theta[sv, su]


@njit_parallel
def _edge_kernel(depth, radius, jump_fraction, edge, partner):
    h, w = depth.shape
    for v in prange(h):
        for u in range(w):
            z = depth[v, u]
            is_edge, best, other = 0, 0.0, 0.0
            if z > 0.0:
                for vn in range(max(v - radius, 0), min(v + radius + 1, h)):
                    for un in range(max(u - radius, 0), min(u + radius + 1, w)):
                        zn = depth[vn, un]
                        jump = abs(zn - z)
                        if zn <= 0.0:
                            is_edge = 1
                        elif jump > jump_fraction * min(z, zn):
                            is_edge = 1
                            if jump > best:
                                best, other = jump, zn
            edge[v, u] = is_edge
            partner[v, u] = other


@njit_parallel
def _shadow_kernel(depth, f_baseline, tolerance_m, supersample, shadow):
    h, w = depth.shape
    s = supersample
    k_low, k_high = -_BUFFER_MARGIN_WIDTHS * w * s, (_BUFFER_MARGIN_WIDTHS + 1) * w * s
    for v in prange(h):
        lo, hi = k_high, k_low
        for u in range(w):
            shadow[v, u] = 0
            if depth[v, u] > 0.0:
                kc = int(math.floor((u - f_baseline / depth[v, u]) * s + 0.5))
                lo, hi = min(lo, kc), max(hi, kc)
        lo, hi = max(lo - s, k_low), min(hi + s, k_high)
        if lo > hi:
            continue
        zbuf = np.full(hi - lo + 1, _BIG)
        for u in range(w):
            z = depth[v, u]
            if z > 0.0:
                up = u - f_baseline / z
                for k in range(max(int(math.ceil((up - 0.5) * s)), lo), min(int(math.ceil((up + 0.5) * s)) - 1, hi) + 1):
                    zbuf[k - lo] = min(zbuf[k - lo], z)
        for u in range(w):
            z = depth[v, u]
            if z > 0.0:
                kc = int(math.floor((u - f_baseline / z) * s + 0.5))
                if lo <= kc <= hi and zbuf[kc - lo] < z - tolerance_m:
                    shadow[v, u] = 1


@njit_parallel
def _measure_kernel(depth, theta, edge, partner, shadow, n_z, n_d, u_edge, u_drop,
                    c0, c1, c2, z0, angle_gain, angle_power, theta_max,
                    quantise, disp_scale, disp_offset, sigma_d, storage_step,
                    edge_drop, flying, drop, grazing_start, near, far, out):
    h, w = depth.shape
    for v in prange(h):
        for u in range(w):
            z = float(depth[v, u])
            if edge[v, u] and u_edge[v, u] < edge_drop:
                z = 0.0
            elif edge[v, u] and partner[v, u] > 0.0 and u_edge[v, u] < edge_drop + flying:
                z += (u_edge[v, u] - edge_drop) / flying * (partner[v, u] - z)
            if z > 0.0:
                t = min(theta[v, u], theta_max)
                ratio = t / (_HALF_PI - t)
                dz = z - z0
                z += (c0 + c1 * dz + c2 * dz * dz + angle_gain * z**angle_power * ratio * ratio) * n_z[v, u]
            if quantise and z > 0.0:
                d = math.floor(disp_offset - disp_scale / z + sigma_d * n_d[v, u] + 0.5)
                z = disp_scale / (disp_offset - d) if disp_offset - d > 0.0 else 0.0
            if storage_step > 0.0 and z > 0.0:
                z = math.floor(z / storage_step + 0.5) * storage_step
            if z > 0.0:
                ramp = min(max((theta[v, u] - grazing_start) / (_HALF_PI - grazing_start), 0.0), 1.0)
                if shadow[v, u] or u_drop[v, u] < drop + (1.0 - drop) * ramp or z < near or z > far:
                    z = 0.0
            out[v, u] = max(z, 0.0)


# ----------------------------------------------------------------------------------------------
# Fronts.


def _as_depth(depth_m, shape, what: str) -> np.ndarray:
    array = np.asarray(depth_m)
    if array.dtype == bool or not (np.issubdtype(array.dtype, np.floating) or np.issubdtype(array.dtype, np.integer)):
        raise ValueError(f"Expected {what} a real-valued (H, W) array in metres, got dtype {array.dtype}")
    if array.shape != shape:
        raise ValueError(f"Expected {what} with shape {shape} (H, W), got shape {array.shape}")
    check_float_depth(array, what)
    return np.ascontiguousarray(array, dtype=np.float32)


def _as_normals(normals_camera, depth: np.ndarray) -> np.ndarray:
    normals = np.asarray(normals_camera)
    if normals.shape != depth.shape + (3,) or not np.issubdtype(normals.dtype, np.number) or normals.dtype == bool:
        raise ValueError(f"Expected normals_camera with shape {depth.shape + (3,)} (H, W, 3) numbers, got shape {normals.shape} dtype {normals.dtype}")
    normals = np.ascontiguousarray(normals, dtype=np.float32)
    squared = np.einsum("hwc,hwc->hw", normals, normals)
    with np.errstate(invalid="ignore"):
        bad = (depth > 0) & ~(np.abs(squared - 1.0) <= 2e-2)  # NaN fails the comparison too
    if bad.any():
        if not np.isfinite(squared[bad]).all():
            raise ValueError("Expected finite normals_camera where depth > 0, got NaN or infinite values")
        norms = np.sqrt(squared[depth > 0])
        raise ValueError(f"Expected unit normals_camera where depth > 0, got norms from {norms.min():.4g} to {norms.max():.4g}")
    return normals


def _incidence(depth: np.ndarray, k: Intrinsics, normals_camera, jump_fraction: float) -> np.ndarray:
    theta = np.empty(depth.shape, dtype=np.float32)
    if normals_camera is None:
        _theta_from_depth(depth, k.fx, k.fy, k.cx, k.cy, float(jump_fraction), theta)
    else:
        _theta_from_normals(depth, _as_normals(normals_camera, depth), k.fx, k.fy, k.cx, k.cy, theta)
    return theta


def incidence_angle_rad(depth_m, intrinsics: Intrinsics, normals_camera=None, jump_fraction: float = 0.05) -> np.ndarray:
    """Angle between surface normal and camera ray, ``(H, W) float32`` radians in ``[0, pi/2]`` (0 where no depth).

    From ``normals_camera : (H, W, 3)`` (camera frame) if given, else estimated from ``depth_m : (H, W)``
    by the one-sided neighbour differences described in the module docstring.
    """
    if not isinstance(intrinsics, Intrinsics):
        raise ValueError(f"Expected intrinsics an Intrinsics, got {type(intrinsics).__name__}")
    _check_number("incidence_angle_rad", "jump_fraction", jump_fraction, 0.0, low_open=True)
    return _incidence(_as_depth(depth_m, intrinsics.shape, "depth_m"), intrinsics, normals_camera, jump_fraction)


def apply_sensor(depth_clean_m, model: SensorModel, rng: np.random.Generator, normals_camera=None) -> np.ndarray:
    """Turn an exact depth image into what ``model`` would measure.

    Parameters
    ----------
    depth_clean_m : (H, W) float
        Ray-cast z-depth in metres, 0 where nothing was hit; ``(H, W)`` is ``model.intrinsics.shape``.
    model : SensorModel
        For example one of :data:`SENSOR_PRESETS` (:data:`KINECT_V1`, :data:`REALSENSE_D435`, ...).
    rng : numpy.random.Generator
    normals_camera : (H, W, 3) float, optional
        Unit surface normals in the camera frame; without them the incidence angle is estimated
        from the depth image.

    Returns
    -------
    (H, W) float32 : measured depth in metres, 0 = no reading. The input is not modified.
    """
    if not isinstance(model, SensorModel):
        raise ValueError(f"Expected model a SensorModel, got {type(model).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"Expected rng a numpy.random.Generator, got {type(rng).__name__}")
    k, edges = model.intrinsics, model.edges
    depth = _as_depth(depth_clean_m, k.shape, "depth_clean_m")
    theta_clean = _incidence(depth, k, normals_camera, edges.jump_fraction)
    deviates = np.empty((6,) + k.shape, dtype=np.float32)
    _deviates_kernel(rng.bit_generator.random_raw(2 * depth.size).reshape((2,) + k.shape), _NORMAL_TABLE, deviates)
    n_u, n_v, n_z, n_d, u_edge, u_drop = deviates
    depth_j, theta_j = np.empty_like(depth), np.empty_like(theta_clean)
    _lateral_kernel(depth, theta_clean, n_u, n_v, float(model.lateral.sigma0_px),
                    float(model.lateral.angle_gain_px), float(model.max_incidence_rad), depth_j, theta_j)
    edge, partner = np.empty(k.shape, dtype=np.uint8), np.empty(k.shape, dtype=np.float32)
    _edge_kernel(depth_j, edges.radius_px, float(edges.jump_fraction), edge, partner)
    shadow = np.zeros(k.shape, dtype=np.uint8)
    if model.shadow is not None:
        _shadow_kernel(depth_j, k.fx * model.shadow.baseline_m, float(model.shadow.tolerance_m), model.shadow.supersample, shadow)
    a, q = model.axial, model.disparity or DisparityQuantisation()
    out = np.empty(k.shape, dtype=np.float32)
    _measure_kernel(depth_j, theta_j, edge, partner, shadow, n_z, n_d, u_edge, u_drop,
                    float(a.c0_m), float(a.c1), float(a.c2_per_m), float(a.z0_m), float(a.angle_gain), float(a.angle_power),
                    float(model.max_incidence_rad), model.disparity is not None, float(q.scale_m), float(q.offset),
                    float(q.sigma_d), float(model.storage_step_m), float(edges.dropout_prob), float(edges.flying_prob),
                    float(model.dropout.prob), float(model.dropout.grazing_start_rad), float(model.near_m), float(model.far_m), out)
    return out
