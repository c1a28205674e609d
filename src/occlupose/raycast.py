"""The hypothesis renderer (paper III-C): pose hypotheses drawn into depth images by ray casting.

The body is ``P`` parts (10 in the paper); each is a truncated cone given by its axis end points
and the radii there. Hypotheses come as ``segments : (N, P, 2, 3)`` float64, world metres (the
proximal and distal axis end points of every part), with ``radii : (P, 2)`` metres (proximal,
distal), shared by all N hypotheses, and an optional ``active_parts : (P,)`` bool: hidden parts are
not drawn, as the paper estimates visible parts only.

**The shape of a part** is a truncated cone with spherical caps: the union of the conical frustum
between the two end points (radius interpolated linearly along the axis), a sphere of radius
``r0`` at the proximal end and one of radius ``r1`` at the distal end. The flat ends of the frustum
lie inside the spheres, so joints look round and two parts meeting at a joint leave no gap. (It is
not the convex hull of the two spheres: where ``r0 != r1`` the cone meets the spheres at a slight
crease; for limbs' tapers that is far below a pixel.)

**The kernel** works in the camera frame (each part's end points are moved there as it is prepared, rays are
``(x, y, 1)`` per unit of z, so the ray parameter is the z-depth), in parallel over hypotheses.
Each part is culled: the two end spheres are projected exactly to normalised image bounds (the
projection of the part is the convex hull of theirs), mapped to the grid's rows and columns by the
rays' own bounds (so distortion is handled), and only the rays inside are tested.

:class:`RegionOfInterest` is one camera's sampled pixel grid (its rays) and what it observes there;
:func:`render` draws one hypothesis on it. The likelihood (:mod:`occlupose.hypotheses`) runs the
same kernels (:func:`_prepare`, :func:`_zbuffer`) inside its scoring loops.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._jit import njit_strict_serial
from ._validate import check_float_depth
from .camera import Camera

__all__ = ["RegionOfInterest", "render", "check_stride"]

_FAR = 1e30  # "no hit": a finite number (kernels elsewhere are compiled with fastmath, which assumes no infinities)
_HIT = 1e29  # anything below is a hit
_T_MIN = 1e-6  # the nearest z-depth that counts as a hit (m)
_NEAR_PLANE = 1e-3  # an end sphere closer than this to the camera plane: test the whole image
_FRONT_MARGIN = 1e-9  # m: a pixel is skipped for a part only when its surface is this much nearer than the part's front


def check_stride(subsample) -> None:
    """A pixel stride: an integer in 1..64."""
    if isinstance(subsample, bool) or not isinstance(subsample, (int, np.integer)) or not 1 <= subsample <= 64:
        raise ValueError(f"Expected subsample an integer in 1..64 (pixels), got {subsample!r}")


@dataclass(frozen=True, eq=False)
class RegionOfInterest:
    """One camera's observation of one person, on the grid of pixels sampled every ``stride``.

    The grid covers the whole image (pixels ``0, stride, 2 stride, ...`` in u and v); ``box`` is the
    region of interest proper, the grid box of the observed silhouette, outside which the observation
    is empty.

    camera : the camera; ``T_camera_world`` moves hypotheses into its frame.
    u_px : (nu,) int64 and v_px : (nv,) int64, the sampled columns and rows (pixels).
    rays : (nv, nu, 2) float64, undistorted normalised coordinates (x/z, y/z) of the sampled pixels.
    depth_m : (nv, nu) float64 observed z-depth (metres, 0 = no reading; -1 = no reading where
        ``unknown`` holds: the pixel cannot tell, a part rendered there costs nothing).
    silhouette : (nv, nu) bool, the mask where the depth has a reading.
    soft_ok : (nv, nu) bool, where ``soft_silhouette`` may count a depth match outside the mask
        (the tracker excludes the static background: a body must not be rewarded for lying on the couch).
    box : (4,) int64 ``(row0, row1, col0, col1)``, half-open grid box of the silhouette (all 0 if empty).
    x_bounds : (nu, 2) and y_bounds : (nv, 2), min and max of the rays' x per column and y per row
        (used to cull parts).
    """

    camera: Camera
    stride: int
    u_px: np.ndarray
    v_px: np.ndarray
    rays: np.ndarray
    depth_m: np.ndarray
    silhouette: np.ndarray
    soft_ok: np.ndarray
    box: np.ndarray
    x_bounds: np.ndarray
    y_bounds: np.ndarray

    @classmethod
    def from_observation(cls, camera: Camera, depth_m, mask, subsample: int = 4, soft_ok=None,
                         unknown=None) -> "RegionOfInterest":
        """Sample ``depth_m : (H, W)`` (metres, 0 = no reading), ``mask : (H, W) bool``, ``soft_ok :
        (H, W) bool`` (None: everywhere) and ``unknown : (H, W) bool`` (None: nowhere; pixels without
        a reading there cannot tell, see :class:`~occlupose.hypotheses.LikelihoodParams`) every ``subsample`` pixels."""
        if not isinstance(camera, Camera):
            raise ValueError(f"Expected camera of type Camera, got {type(camera).__name__}")
        check_stride(subsample)
        depth = np.asarray(depth_m)
        if depth.shape != camera.shape or depth.dtype.kind != "f":
            raise ValueError(f"Expected depth_m as a float array of shape {camera.shape} for camera {camera.name!r}, "
                             f"got {depth.dtype} with shape {depth.shape}")
        check_float_depth(depth, "depth_m")
        mask = np.asarray(mask)
        if mask.shape != camera.shape or mask.dtype != np.bool_:
            raise ValueError(f"Expected mask as a bool array of shape {camera.shape} for camera {camera.name!r}, "
                             f"got {mask.dtype} with shape {mask.shape}")
        if soft_ok is None:
            soft_ok = np.ones(camera.shape, dtype=np.bool_)
        soft_ok = np.asarray(soft_ok)
        if soft_ok.shape != camera.shape or soft_ok.dtype != np.bool_:
            raise ValueError(f"Expected soft_ok as a bool array of shape {camera.shape} for camera {camera.name!r}, "
                             f"got {soft_ok.dtype} with shape {soft_ok.shape}")
        if unknown is not None:
            unknown = np.asarray(unknown)
            if unknown.shape != camera.shape or unknown.dtype != np.bool_:
                raise ValueError(f"Expected unknown as a bool array of shape {camera.shape} for camera {camera.name!r}, "
                                 f"got {unknown.dtype} with shape {unknown.shape}")
        s = int(subsample)
        soft_ok = np.ascontiguousarray(soft_ok[::s, ::s])
        rays = np.ascontiguousarray(camera.ray_map[::s, ::s], dtype=np.float64)
        depth = np.array(depth[::s, ::s], dtype=np.float64)
        silhouette = np.ascontiguousarray(mask[::s, ::s] & (depth > 0))
        if unknown is not None:
            depth[(depth <= 0) & unknown[::s, ::s]] = -1.0
        rows, cols = np.flatnonzero(silhouette.any(axis=1)), np.flatnonzero(silhouette.any(axis=0))
        box = np.array([rows[0], rows[-1] + 1, cols[0], cols[-1] + 1] if rows.size else [0, 0, 0, 0], dtype=np.int64)
        pad = 1e-12
        x_bounds = _monotone(np.stack([rays[:, :, 0].min(axis=0) - pad, rays[:, :, 0].max(axis=0) + pad], axis=1))
        y_bounds = _monotone(np.stack([rays[:, :, 1].min(axis=1) - pad, rays[:, :, 1].max(axis=1) + pad], axis=1))
        grid = (np.arange(0, camera.shape[1], s, dtype=np.int64), np.arange(0, camera.shape[0], s, dtype=np.int64))
        arrays = (rays, depth, silhouette, soft_ok, box, x_bounds, y_bounds) + grid
        for array in arrays:
            array.setflags(write=False)
        return cls(camera, s, grid[0], grid[1], rays, depth, silhouette, soft_ok, box, x_bounds, y_bounds)

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape ``(nv, nu)``."""
        return self.silhouette.shape


# ---------------------------------------------------------------------------------------------
# kernels, in the camera frame. A part's row in the table: a xyz, b xyz, r0, r1, unit axis xyz,
# length, k = dr/dh, |a|^2 - r0^2, |b|^2 - r1^2, h of the camera centre, r there, the cone's constant
# term, 1 + k^2 (everything that does not depend on the ray); then the normalised image bounds of its
# two end spheres (x0, x1, y0, y1 of a, then of b) and 1 where they bound the part's rows (see _zbuffer).
_COLUMNS = 28
_SPAN_MARGIN = 1e-9  # normalised image units: the margin of a row's span of a part (see _zbuffer)


@njit_strict_serial
def _sphere_t(cd, dd, cc, best):
    """Nearer of ``best`` and the first root t > _T_MIN of dd t^2 - 2 cd t + cc = 0 (a ray on a sphere)."""
    disc = cd * cd - dd * cc
    if disc < 0.0:
        return best
    sq = np.sqrt(disc)
    t = (cd - sq) / dd
    if t <= _T_MIN:
        t = (cd + sq) / dd
    return t if _T_MIN < t < best else best


@njit_strict_serial
def _ray_part(x, y, ax, ay, az, bx, by, bz, ca, cb, ux, uy, uz, length, k, hm, rm, qc, k2, best):
    """Nearer of ``best`` and the z-depth at which the ray (x, y, 1) first meets a part (its table row's values)."""
    dd = x * x + y * y + 1.0
    ad = ax * x + ay * y + az
    best = _sphere_t(ad, dd, ca, best)
    best = _sphere_t(bx * x + by * y + bz, dd, cb, best)
    if length <= 0.0:
        return best
    # the camera centre m = -a; h = axial coordinate; |m + t d|^2 - h(t)^2 = r(h(t))^2
    hd = x * ux + y * uy + uz
    qa = dd - k2 * hd * hd
    qb = -ad - hm * hd - k * hd * rm
    if abs(qa) > 1e-12 * dd:
        disc = qb * qb - qa * qc
        if disc >= 0.0:
            sq = np.sqrt(disc)
            t = (-qb - sq) / qa
            h = hm + t * hd
            if _T_MIN < t < best and 0.0 <= h <= length:
                best = t
            t = (-qb + sq) / qa  # from outside, the root above is the entry; this one serves a camera inside
            h = hm + t * hd
            if _T_MIN < t < best and 0.0 <= h <= length:
                best = t
    elif abs(qb) > 1e-300:
        t = -qc / (2.0 * qb)
        h = hm + t * hd
        if _T_MIN < t < best and 0.0 <= h <= length:
            best = t
    return best


@njit_strict_serial
def _sphere_range(c, cz, r):
    """Exact bounds of c'/z' (c' = x or y) over the sphere, which lies in front of the camera."""
    den = cz * cz - r * r
    sq = r * np.sqrt(c * c + den)
    return (c * cz - sq) / den, (c * cz + sq) / den


@njit_strict_serial
def _index_range(bounds, lo, hi):
    """Half-open range of the indices whose ray bounds meet [lo, hi]; (0, 0) when none do. The bounds are
    non-decreasing (:func:`_monotone`): those with an upper bound >= lo follow one another to the end, those with a
    lower bound <= hi from the start, so two bisections find the range."""
    n = bounds.shape[0]
    a, b = 0, n  # the first index whose upper bound reaches lo
    while a < b:
        m = (a + b) // 2
        if bounds[m, 1] >= lo:
            b = m
        else:
            a = m + 1
    first = a
    a, b = 0, n  # one past the last index whose lower bound is <= hi
    while a < b:
        m = (a + b) // 2
        if bounds[m, 0] <= hi:
            a = m + 1
        else:
            b = m
    if first >= a:
        return 0, 0
    return first, a


def _monotone(bounds: np.ndarray) -> np.ndarray:
    """Per-column (or per-row) ray bounds ``(n, 2)`` widened to non-decreasing ones: each lower bound the least of
    those from it on, each upper bound the greatest of those up to it. A lens that keeps the image's order (any
    real one) leaves them as they are; otherwise they only grow, and a part's rectangle with them."""
    out = np.empty_like(bounds)
    out[:, 0] = np.minimum.accumulate(bounds[::-1, 0])[::-1]
    out[:, 1] = np.maximum.accumulate(bounds[:, 1])
    return out


@njit_strict_serial
def _prepare(seg, T, radii, active, x_bounds, y_bounds, table, rects):
    """Fill each part's row (``seg`` world metres, moved into the camera frame by ``T`` = T_camera_world)
    and its grid rectangle (row0, row1, col0, col1), empty when inactive."""
    nv, nu = y_bounds.shape[0], x_bounds.shape[0]
    for p in range(seg.shape[0]):
        row = table[p]
        for c in range(3):
            row[c] = T[c, 0] * seg[p, 0, 0] + T[c, 1] * seg[p, 0, 1] + T[c, 2] * seg[p, 0, 2] + T[c, 3]
            row[3 + c] = T[c, 0] * seg[p, 1, 0] + T[c, 1] * seg[p, 1, 1] + T[c, 2] * seg[p, 1, 2] + T[c, 3]
        row[6], row[7] = radii[p, 0], radii[p, 1]
        ux, uy, uz = row[3] - row[0], row[4] - row[1], row[5] - row[2]
        length = np.sqrt(ux * ux + uy * uy + uz * uz)
        row[11] = length if length > 1e-9 else 0.0
        if length > 1e-9:
            row[8], row[9], row[10], row[12] = ux / length, uy / length, uz / length, (row[7] - row[6]) / length
        row[13] = row[0] * row[0] + row[1] * row[1] + row[2] * row[2] - row[6] * row[6]
        row[14] = row[3] * row[3] + row[4] * row[4] + row[5] * row[5] - row[7] * row[7]
        row[15] = -(row[0] * row[8] + row[1] * row[9] + row[2] * row[10])  # h of the camera centre
        row[16] = row[6] + row[12] * row[15]  # r at that h
        row[17] = row[13] + row[6] * row[6] - row[15] * row[15] - row[16] * row[16]
        row[18] = 1.0 + row[12] * row[12]
        rects[p, 0], rects[p, 1], rects[p, 2], rects[p, 3] = 0, 0, 0, 0
        row[27] = 0.0
        if not active[p] or (row[2] + row[6] <= _T_MIN and row[5] + row[7] <= _T_MIN):
            continue  # inactive, or wholly behind the camera
        if row[2] - row[6] <= _NEAR_PLANE or row[5] - row[7] <= _NEAR_PLANE:
            rects[p, 0], rects[p, 1], rects[p, 2], rects[p, 3] = 0, nv, 0, nu
            continue
        xa0, xa1 = _sphere_range(row[0], row[2], row[6])
        xb0, xb1 = _sphere_range(row[3], row[5], row[7])
        ya0, ya1 = _sphere_range(row[1], row[2], row[6])
        yb0, yb1 = _sphere_range(row[4], row[5], row[7])
        r0, r1 = _index_range(y_bounds, min(ya0, yb0), max(ya1, yb1))
        c0, c1 = _index_range(x_bounds, min(xa0, xb0), max(xa1, xb1))
        if r1 > r0 and c1 > c0:
            rects[p, 0], rects[p, 1], rects[p, 2], rects[p, 3] = r0, r1, c0, c1
            row[19], row[20], row[21], row[22] = xa0, xa1, ya0, ya1
            row[23], row[24], row[25], row[26] = xb0, xb1, yb0, yb1
            row[27] = 1.0


@njit_strict_serial
def _row_span(row, y0, y1):
    """The normalised x range ``(lo, hi)`` that the part of table row ``row`` can cover on an image row whose rays'
    y lie in [y0, y1] (lo > hi: none). The part lies in the convex hull of its end spheres, whose image is in the
    hull of their bounding rectangles A and B: the union over l in [0, 1] of the rectangles (1 - l) A + l B.
    The l whose y range meets [y0, y1] form an interval, and x is bounded by the rectangles at its ends."""
    xa0, xa1, ya0, ya1 = row[19], row[20], row[21], row[22]
    xb0, xb1, yb0, yb1 = row[23], row[24], row[25], row[26]
    lo, hi = 0.0, 1.0
    d = yb0 - ya0  # the rectangles' bottom: ya0 + l d <= y1
    if d > 0.0:
        hi = min(hi, (y1 - ya0) / d)
    elif d < 0.0:
        lo = max(lo, (y1 - ya0) / d)
    elif ya0 > y1:
        return 1.0, -1.0
    d = yb1 - ya1  # their top: ya1 + l d >= y0
    if d > 0.0:
        lo = max(lo, (y0 - ya1) / d)
    elif d < 0.0:
        hi = min(hi, (y0 - ya1) / d)
    elif ya1 < y0:
        return 1.0, -1.0
    lo, hi = max(lo - _SPAN_MARGIN, 0.0), min(hi + _SPAN_MARGIN, 1.0)
    if lo > hi:
        return 1.0, -1.0
    left = min(xa0 + lo * (xb0 - xa0), xa0 + hi * (xb0 - xa0)) - _SPAN_MARGIN
    right = max(xa1 + lo * (xb1 - xa1), xa1 + hi * (xb1 - xa1)) + _SPAN_MARGIN
    return left, right


@njit_strict_serial
def _zbuffer(table, rects, rays, x_bounds, y_bounds, row0, col0, zbuf):
    """Render every part's rectangle into ``zbuf`` (grid box at row0, col0; _FAR = empty). Two cullings that change
    no pixel: on each row only the columns the part can cover (:func:`_row_span`) are tested; and a pixel whose
    z-buffer already holds a surface nearer than the nearest point a part can have (its end spheres' fronts: the
    cone between them lies behind the nearer) is not tested against that part (the z-buffer, the minimum over
    the parts, is the same; parts are drawn nearest first so that this skips most of the overlaps)."""
    n_parts = table.shape[0]
    order = np.empty(n_parts, dtype=np.int64)
    fronts = np.empty(n_parts)
    for p in range(n_parts):  # nearest first (insertion sort of the parts' fronts)
        front = min(table[p, 2] - table[p, 6], table[p, 5] - table[p, 7])
        q = p
        while q > 0 and fronts[q - 1] > front:
            fronts[q], order[q] = fronts[q - 1], order[q - 1]
            q -= 1
        fronts[q], order[q] = front, p
    for q in range(n_parts):
        p = order[q]
        front = fronts[q] - _FRONT_MARGIN
        ax, ay, az, bx, by, bz = table[p, 0], table[p, 1], table[p, 2], table[p, 3], table[p, 4], table[p, 5]
        ux, uy, uz, length, k = table[p, 8], table[p, 9], table[p, 10], table[p, 11], table[p, 12]
        ca, cb, hm, rm, qc, k2 = table[p, 13], table[p, 14], table[p, 15], table[p, 16], table[p, 17], table[p, 18]
        spans = table[p, 27] > 0.0
        for j in range(rects[p, 0], rects[p, 1]):
            c0, c1 = rects[p, 2], rects[p, 3]
            if spans:
                left, right = _row_span(table[p], y_bounds[j, 0], y_bounds[j, 1])
                while c0 < c1 and x_bounds[c0, 1] < left:
                    c0 += 1
                while c1 > c0 and x_bounds[c1 - 1, 0] > right:
                    c1 -= 1
            for i in range(c0, c1):
                best = zbuf[j - row0, i - col0]
                if best > front:
                    zbuf[j - row0, i - col0] = _ray_part(rays[j, i, 0], rays[j, i, 1], ax, ay, az, bx, by, bz, ca, cb, ux, uy, uz,
                                                         length, k, hm, rm, qc, k2, best)


@njit_strict_serial
def _grow(box, rects):
    """Grow the half-open box ``(row0, row1, col0, col1)`` (empty when row1 <= row0) over the non-empty rects."""
    for p in range(rects.shape[0]):
        if rects[p, 1] > rects[p, 0]:
            if box[1] <= box[0]:
                box[:] = rects[p]
            else:
                box[0], box[1] = min(box[0], rects[p, 0]), max(box[1], rects[p, 1])
                box[2], box[3] = min(box[2], rects[p, 2]), max(box[3], rects[p, 3])


@njit_strict_serial
def _render_kernel(seg, T, radii, active, rays, x_bounds, y_bounds, out):
    """z-depth of one hypothesis ``seg : (P, 2, 3)`` (world, ``T`` = T_camera_world) on the whole grid; 0 = no hit."""
    table = np.zeros((seg.shape[0], _COLUMNS))
    rects = np.zeros((seg.shape[0], 4), dtype=np.int64)
    _prepare(seg, T, radii, active, x_bounds, y_bounds, table, rects)
    out[:, :] = _FAR
    _zbuffer(table, rects, rays, x_bounds, y_bounds, 0, 0, out)
    for j in range(out.shape[0]):
        for i in range(out.shape[1]):
            if out[j, i] >= _HIT:
                out[j, i] = 0.0


# ---------------------------------------------------------------------------------------------
# front


def _check_hypotheses(segments, radii, active_parts, batched: bool):
    expected = "(N, P, 2, 3)" if batched else "(P, 2, 3)"
    try:
        segs = np.asarray(segments, dtype=np.float64)
        rad = np.asarray(radii, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"Expected segments {expected} and radii (P, 2) as numbers, got {exc}") from exc
    if segs.ndim != (4 if batched else 3) or segs.shape[-2:] != (2, 3):
        raise ValueError(f"Expected segments with shape {expected} (world metres), got shape {segs.shape}")
    n_parts = segs.shape[-3]
    if rad.shape != (n_parts, 2):
        raise ValueError(f"Expected radii with shape ({n_parts}, 2) for {n_parts} parts, got shape {rad.shape}")
    if not np.isfinite(segs).all():
        raise ValueError(f"Expected finite segments, got {np.count_nonzero(~np.isfinite(segs))} NaN or infinite values")
    if not (np.isfinite(rad).all() and (rad > 0).all()):
        raise ValueError(f"Expected finite radii > 0 (metres), got {rad.tolist()}")
    if active_parts is None:
        active = np.ones(n_parts, dtype=np.bool_)
    else:
        active = np.asarray(active_parts)
        if active.shape != (n_parts,) or active.dtype != np.bool_:
            raise ValueError(f"Expected active_parts as a bool array with shape ({n_parts},), "
                             f"got {active.dtype} with shape {active.shape}")
    return segs, np.ascontiguousarray(rad), np.ascontiguousarray(active)


def _world(segs: np.ndarray) -> np.ndarray:
    """Segments as the kernels take them (world metres; each kernel moves them to the camera frame)."""
    return np.ascontiguousarray(segs, dtype=np.float64)


def render(roi: RegionOfInterest, segments, radii, active_parts=None) -> np.ndarray:
    """z-depth ``(nv, nu)`` float64 (metres, 0 = no part) of one hypothesis ``segments : (P, 2, 3)`` on the roi's grid."""
    if not isinstance(roi, RegionOfInterest):
        raise ValueError(f"Expected roi of type RegionOfInterest, got {type(roi).__name__}")
    segs, rad, active = _check_hypotheses(segments, radii, active_parts, batched=False)
    out = np.empty(roi.shape)
    _render_kernel(_world(segs), roi.camera.T_camera_world, rad, active, roi.rays, roi.x_bounds, roi.y_bounds, out)
    return out
