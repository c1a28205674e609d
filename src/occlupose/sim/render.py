"""Exact ray-cast depth of rooms, furniture and bodies (numba), with per-pixel object IDs and normals.

Primitives, all in world metres:

* the room: the inside of an axis-aligned box (floor, walls, ceiling) — one exit test per pixel;
* oriented boxes (furniture parts): centre, half-extents, yaw about z;
* capsules (limbs): segment a-b and radius;
* ellipsoids (head, chest, pelvis, hands, feet): centre, rotation (columns = axes), radii.

Each primitive carries an integer object ID (0 is the room). The image is rendered by culling: each
primitive's exact range of normalised image coordinates (x/z, y/z) is found (box corners, the two
end spheres of a capsule, tangent planes of an ellipsoid), turned into a pixel rectangle through the
camera's ray map (so lens distortion is included), and only the rays inside it are tested; the cost
is about one test per pixel for the room plus the pixels of each object's rectangle. The images are
the same, bit for bit, as testing every primitive at every pixel (tests/test_render.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._jit import njit_parallel, njit_serial, prange
from ..camera import Camera

__all__ = ["Primitives", "RenderResult", "render", "ROOM_ID"]

ROOM_ID = 0
_FAR = 1e30  # "no hit": finite because the kernels are compiled with fastmath


@dataclass(frozen=True, eq=False)
class Primitives:
    """Everything to draw in one frame.

    room : (6,) min xyz, max xyz of the room box (or empty for no room);
    boxes : (n, 7) centre, half-extents, yaw (rad); box_ids : (n,) int32;
    capsules : (m, 7) a, b, radius; capsule_ids : (m,);
    ellipsoids : (k, 15) centre, rotation row-major (columns are the local axes), radii; ellipsoid_ids : (k,).
    """

    room: np.ndarray
    boxes: np.ndarray
    box_ids: np.ndarray
    capsules: np.ndarray
    capsule_ids: np.ndarray
    ellipsoids: np.ndarray
    ellipsoid_ids: np.ndarray

    @staticmethod
    def build(room=None, boxes=(), box_ids=(), capsules=(), capsule_ids=(), ellipsoids=(), ellipsoid_ids=()):
        as2d = lambda a, n: np.asarray(a, dtype=np.float64).reshape(-1, n)
        return Primitives(np.asarray(room if room is not None else [], dtype=np.float64).reshape(-1),
                          as2d(boxes, 7), np.asarray(box_ids, dtype=np.int32).reshape(-1),
                          as2d(capsules, 7), np.asarray(capsule_ids, dtype=np.int32).reshape(-1),
                          as2d(ellipsoids, 15), np.asarray(ellipsoid_ids, dtype=np.int32).reshape(-1))


@dataclass(frozen=True, eq=False)
class RenderResult:
    """``depth_m : (H, W)`` float32 z-depth (0 = nothing hit), ``object_id : (H, W)`` int32 (-1 = none),
    ``normal_camera : (H, W, 3)`` float32 unit normals facing the camera, in camera coordinates."""

    depth_m: np.ndarray
    object_id: np.ndarray
    normal_camera: np.ndarray


@njit_serial
def _hit_box(ox, oy, oz, dx, dy, dz, box):
    """Ray parameter of the first hit with an oriented box and its world normal; t = _FAR if none."""
    c, s = np.cos(box[6]), np.sin(box[6])
    px, py, pz = ox - box[0], oy - box[1], oz - box[2]
    lo = (c * px + s * py, -s * px + c * py, pz)
    ld = (c * dx + s * dy, -s * dx + c * dy, dz)
    t0, t1, axis, sign = 0.0, _FAR, -1, 0.0
    for k in range(3):
        half = box[3 + k]
        if abs(ld[k]) < 1e-12:
            if abs(lo[k]) > half:
                return _FAR, 0.0, 0.0, 0.0
        else:
            ta, tb = (-half - lo[k]) / ld[k], (half - lo[k]) / ld[k]
            near, sgn = (ta, -1.0) if ta < tb else (tb, 1.0)
            if near > t0:
                t0, axis, sign = near, k, sgn
            t1 = min(t1, max(ta, tb))
    if t0 > t1 or axis < 0 or t0 <= 1e-6:
        return _FAR, 0.0, 0.0, 0.0
    nl = [0.0, 0.0, 0.0]
    nl[axis] = sign
    return t0, c * nl[0] - s * nl[1], s * nl[0] + c * nl[1], nl[2]


@njit_serial
def _hit_sphere(px, py, pz, dx, dy, dz, r):
    qa = dx * dx + dy * dy + dz * dz
    qb = 2.0 * (px * dx + py * dy + pz * dz)
    qc = px * px + py * py + pz * pz - r * r
    disc = qb * qb - 4.0 * qa * qc
    if disc < 0.0:
        return _FAR
    t = (-qb - np.sqrt(disc)) / (2.0 * qa)
    return t if t > 1e-6 else _FAR


@njit_serial
def _hit_capsule(ox, oy, oz, dx, dy, dz, cap):
    ax, ay, az, bx, by, bz, r = cap[0], cap[1], cap[2], cap[3], cap[4], cap[5], cap[6]
    ux, uy, uz = bx - ax, by - ay, bz - az
    length = np.sqrt(ux * ux + uy * uy + uz * uz)
    best, cx, cy, cz = _FAR, 0.0, 0.0, 0.0  # best t and the axis point nearest the hit
    if length > 1e-9:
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
            if t > 1e-6 and 0.0 <= h <= length:
                best, cx, cy, cz = t, ax + h * ux, ay + h * uy, az + h * uz
    for end in range(2):
        ex, ey, ez = (ax, ay, az) if end == 0 else (bx, by, bz)
        t = _hit_sphere(ox - ex, oy - ey, oz - ez, dx, dy, dz, r)
        if t < best:
            best, cx, cy, cz = t, ex, ey, ez
    if best >= _FAR:
        return _FAR, 0.0, 0.0, 0.0
    nx, ny, nz = ox + best * dx - cx, oy + best * dy - cy, oz + best * dz - cz
    norm = np.sqrt(nx * nx + ny * ny + nz * nz) + 1e-12
    return best, nx / norm, ny / norm, nz / norm


@njit_serial
def _hit_ellipsoid(ox, oy, oz, dx, dy, dz, e):
    # local coordinates scaled to the unit sphere: q = diag(1/r) R^T (p - c)
    px, py, pz = ox - e[0], oy - e[1], oz - e[2]
    lo = np.empty(3)
    ld = np.empty(3)
    for k in range(3):
        rk = e[12 + k]
        lo[k] = (e[3 + k] * px + e[6 + k] * py + e[9 + k] * pz) / rk
        ld[k] = (e[3 + k] * dx + e[6 + k] * dy + e[9 + k] * dz) / rk
    t = _hit_sphere(lo[0], lo[1], lo[2], ld[0], ld[1], ld[2], 1.0)
    if t >= _FAR:
        return _FAR, 0.0, 0.0, 0.0
    # normal: R diag(1/r) q_hit, with q_hit on the unit sphere
    g = np.empty(3)
    for k in range(3):
        g[k] = (lo[k] + t * ld[k]) / e[12 + k]
    nx = e[3] * g[0] + e[4] * g[1] + e[5] * g[2]
    ny = e[6] * g[0] + e[7] * g[1] + e[8] * g[2]
    nz = e[9] * g[0] + e[10] * g[1] + e[11] * g[2]
    norm = np.sqrt(nx * nx + ny * ny + nz * nz) + 1e-12
    return t, nx / norm, ny / norm, nz / norm


@njit_serial
def _room_exit(ox, oy, oz, dx, dy, dz, room):
    """The ray leaving the inside of the room box: distance and inward normal."""
    best, nx, ny, nz = _FAR, 0.0, 0.0, 0.0
    o = (ox, oy, oz)
    d = (dx, dy, dz)
    for k in range(3):
        if d[k] > 1e-12:
            t, sign = (room[3 + k] - o[k]) / d[k], -1.0
        elif d[k] < -1e-12:
            t, sign = (room[k] - o[k]) / d[k], 1.0
        else:
            continue
        if 1e-6 < t < best:
            best = t
            nx, ny, nz = (sign, 0.0, 0.0) if k == 0 else ((0.0, sign, 0.0) if k == 1 else (0.0, 0.0, sign))
    return best, nx, ny, nz


@njit_parallel
def _render_kernel(rays, t_wc, room, boxes, box_ids, box_rect, caps, cap_ids, cap_rect, ells, ell_ids, ell_rect,
                   depth, ids, normals):
    height, width = depth.shape
    ox, oy, oz = t_wc[0, 3], t_wc[1, 3], t_wc[2, 3]
    for v in prange(height):
        best = np.full(width, _FAR)
        nbuf = np.zeros((width, 3))
        ibuf = np.full(width, -1, dtype=np.int32)
        for u in range(width):  # world direction per unit of camera z
            xc, yc = rays[v, u, 0], rays[v, u, 1]
            dx = t_wc[0, 0] * xc + t_wc[0, 1] * yc + t_wc[0, 2]
            dy = t_wc[1, 0] * xc + t_wc[1, 1] * yc + t_wc[1, 2]
            dz = t_wc[2, 0] * xc + t_wc[2, 1] * yc + t_wc[2, 2]
            if room.shape[0] == 6:
                t, nx, ny, nz = _room_exit(ox, oy, oz, dx, dy, dz, room)
                if t < best[u]:
                    best[u], ibuf[u] = t, 0
                    nbuf[u, 0], nbuf[u, 1], nbuf[u, 2] = nx, ny, nz
        for kind in range(3):
            n = boxes.shape[0] if kind == 0 else (caps.shape[0] if kind == 1 else ells.shape[0])
            for p in range(n):
                rect = box_rect[p] if kind == 0 else (cap_rect[p] if kind == 1 else ell_rect[p])
                if v < rect[2] or v > rect[3]:
                    continue
                for u in range(rect[0], rect[1] + 1):
                    xc, yc = rays[v, u, 0], rays[v, u, 1]
                    dx = t_wc[0, 0] * xc + t_wc[0, 1] * yc + t_wc[0, 2]
                    dy = t_wc[1, 0] * xc + t_wc[1, 1] * yc + t_wc[1, 2]
                    dz = t_wc[2, 0] * xc + t_wc[2, 1] * yc + t_wc[2, 2]
                    if kind == 0:
                        t, nx, ny, nz = _hit_box(ox, oy, oz, dx, dy, dz, boxes[p])
                        oid = box_ids[p]
                    elif kind == 1:
                        t, nx, ny, nz = _hit_capsule(ox, oy, oz, dx, dy, dz, caps[p])
                        oid = cap_ids[p]
                    else:
                        t, nx, ny, nz = _hit_ellipsoid(ox, oy, oz, dx, dy, dz, ells[p])
                        oid = ell_ids[p]
                    if t < best[u]:
                        best[u], ibuf[u] = t, oid
                        nbuf[u, 0], nbuf[u, 1], nbuf[u, 2] = nx, ny, nz
        for u in range(width):
            if best[u] < 1e29:
                depth[v, u] = best[u]  # t is per unit of camera z: it is the z-depth
                ids[v, u] = ibuf[u]
                # world normal -> camera normal (R^T n), flipped to face the camera
                for r in range(3):
                    normals[v, u, r] = t_wc[0, r] * nbuf[u, 0] + t_wc[1, r] * nbuf[u, 1] + t_wc[2, r] * nbuf[u, 2]
                xc, yc = rays[v, u, 0], rays[v, u, 1]
                if normals[v, u, 0] * xc + normals[v, u, 1] * yc + normals[v, u, 2] > 0.0:
                    for r in range(3):
                        normals[v, u, r] = -normals[v, u, r]
            else:
                depth[v, u] = 0.0
                ids[v, u] = -1
                normals[v, u, 0], normals[v, u, 1], normals[v, u, 2] = 0.0, 0.0, -1.0


def _pixel_rects(camera: Camera, bounds: np.ndarray) -> np.ndarray:
    """Normalised-coordinate bounds ``(n, 4)`` (x0, x1, y0, y1; infinite where unbounded, NaN for
    nothing in front of the camera) to pixel rectangles ``(n, 4)`` int64 (u0, u1, v0, v1): every pixel
    whose ray lies inside the bounds is inside its rectangle (empty rectangle: u0 > u1)."""
    col_lo, col_hi, row_lo, row_hi = camera.ray_extents
    rects = np.empty((len(bounds), 4), dtype=np.int64)
    eps = 1e-6  # the ray map is float32
    for i, (x0, x1, y0, y1) in enumerate(bounds):
        if np.isnan(x0):
            rects[i] = (1, 0, 1, 0)
            continue
        cols = np.flatnonzero((col_hi >= x0 - eps) & (col_lo <= x1 + eps))
        rows = np.flatnonzero((row_hi >= y0 - eps) & (row_lo <= y1 + eps))
        if len(cols) == 0 or len(rows) == 0:
            rects[i] = (1, 0, 1, 0)
        else:
            rects[i] = (cols[0], cols[-1], rows[0], rows[-1])
    return rects


def _ellipsoid_bounds(centres: np.ndarray, shapes: np.ndarray) -> np.ndarray:
    """Exact range of x/z and y/z over ellipsoids ``{c + M s : |s| <= 1}`` in camera coordinates
    (``centres (n, 3)``, ``shapes (n, 3, 3)``): the planes through the camera's y (x) axis tangent to
    the ellipsoid, a quadratic in the slope. Unbounded where the ellipsoid reaches the camera plane,
    NaN where it lies wholly behind it."""
    out = np.full((len(centres), 4), np.nan)
    if len(centres) == 0:
        return out
    cz = centres[:, 2]
    b = shapes[:, 2, :]
    bb = np.einsum("ij,ij->i", b, b)
    front = cz * cz - bb  # > 0: the whole ellipsoid on one side of the camera plane
    for axis in range(2):
        a = shapes[:, axis, :]
        ca = centres[:, axis]
        big_a = front
        big_b = ca * cz - np.einsum("ij,ij->i", a, b)
        big_c = ca * ca - np.einsum("ij,ij->i", a, a)
        disc = np.sqrt(np.maximum(big_b * big_b - big_a * big_c, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            lo, hi = (big_b - disc) / big_a, (big_b + disc) / big_a
        crossing = big_a <= 1e-9
        out[:, 2 * axis] = np.where(crossing, -np.inf, lo)
        out[:, 2 * axis + 1] = np.where(crossing, np.inf, hi)
    out[(front > 1e-9) & (cz < 0)] = np.nan
    return out


def _union(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    out = np.empty_like(first)
    for k in range(4):
        pick = np.fmin if k % 2 == 0 else np.fmax  # NaN (behind the camera) gives way to the other
        out[:, k] = pick(first[:, k], second[:, k])
    return out


def _primitive_rects(camera: Camera, prims: Primitives):
    """Pixel rectangles of every box, capsule and ellipsoid: the exact normalised-coordinate bounds of
    the primitive (boxes: their corners; capsules: the union of the two end spheres, whose convex hull
    they are; ellipsoids: tangent planes), through the ray map to pixels. x/z and y/z are
    linear-fractional, so over a convex body they are extreme where its hull's extreme points are."""
    rot = camera.T_camera_world[:3, :3]
    b = prims.boxes
    if len(b):
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        c, s = np.cos(b[:, 6]), np.sin(b[:, 6])
        local = signs[None, :, :] * b[:, None, 3:6]  # (n, 8, 3)
        world = np.stack([b[:, None, 0] + c[:, None] * local[..., 0] - s[:, None] * local[..., 1],
                          b[:, None, 1] + s[:, None] * local[..., 0] + c[:, None] * local[..., 1],
                          b[:, None, 2] + local[..., 2]], axis=-1)
        pc = camera.camera_from_world(world.reshape(-1, 3)).reshape(-1, 8, 3)
        z = pc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y = pc[..., 0] / z, pc[..., 1] / z
        box_bounds = np.stack([x.min(axis=1), x.max(axis=1), y.min(axis=1), y.max(axis=1)], axis=1)
        box_bounds[(z <= 1e-9).any(axis=1)] = (-np.inf, np.inf, -np.inf, np.inf)
        box_bounds[(z <= 1e-9).all(axis=1)] = np.nan
    else:
        box_bounds = np.zeros((0, 4))
    cap = prims.capsules
    eye = np.eye(3)[None]
    ends = [_ellipsoid_bounds(camera.camera_from_world(cap[:, k:k + 3]), eye * cap[:, 6, None, None]) for k in (0, 3)]
    e = prims.ellipsoids
    shapes = rot[None] @ (e[:, 3:12].reshape(-1, 3, 3) * e[:, None, 12:15])  # R_cw R_e diag(r)
    ell_bounds = _ellipsoid_bounds(camera.camera_from_world(e[:, :3]), shapes)
    return _pixel_rects(camera, box_bounds), _pixel_rects(camera, _union(*ends)), _pixel_rects(camera, ell_bounds)


def render(camera: Camera, prims: Primitives) -> RenderResult:
    """Ray-cast one camera's view of ``prims``: z-depth, object IDs and camera-frame normals."""
    h, w = camera.shape
    depth = np.empty((h, w), dtype=np.float32)
    ids = np.empty((h, w), dtype=np.int32)
    normals = np.empty((h, w, 3), dtype=np.float32)
    box_rect, cap_rect, ell_rect = _primitive_rects(camera, prims)
    _render_kernel(camera.ray_map, np.asarray(camera.T_world_camera), prims.room, prims.boxes, prims.box_ids, box_rect,
                   prims.capsules, prims.capsule_ids, cap_rect, prims.ellipsoids, prims.ellipsoid_ids, ell_rect,
                   depth, ids, normals)
    return RenderResult(depth, ids, normals)
