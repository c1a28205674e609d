"""Rendering pose hypotheses and scoring them against a depth image (paper III-C.2).

The body is ``P`` parts (10 in the paper); each is a truncated cone given by its axis end points
and the radii there. Hypotheses come as ``segments : (N, P, 2, 3)`` float64, world metres (the
proximal and distal axis end points of every part), with ``radii : (P, 2)`` metres (proximal,
distal), shared by all N hypotheses, and an optional ``active_parts : (P,)`` bool: hidden parts are
neither rendered nor scored, as the paper estimates visible parts only.

**The shape of a part** is a truncated cone with spherical caps: the union of the conical frustum
between the two end points (radius interpolated linearly along the axis), a sphere of radius
``r0`` at the proximal end and one of radius ``r1`` at the distal end. The flat ends of the frustum
lie inside the spheres, so joints look round and two parts meeting at a joint leave no gap. (It is
not the convex hull of the two spheres: where ``r0 != r1`` the cone meets the spheres at a slight
crease; for limbs' tapers that is far below a pixel.)

**The observation function** (III-C.2), per camera::

    sigma = sum over pixels p of f(p)^2, with
    f = min(|d_s - d_r| / D, 1)   where the rendered silhouette S and the observed silhouette R both hold p (f1),
    f = f_mismatch (= 1)          where exactly one of them holds p (the union minus the intersection),
    f = 0                         elsewhere.

``d_s`` is the rendered z-depth, ``d_r`` the observed one; the observed silhouette is the person's
mask from stage 2 where the depth has a reading. Readings of the paper, all in ``LikelihoodParams``:

* **D = 100** is read as millimetres, ``D_m = 0.10`` m: their depth differences are in mm.
* The paper writes ``D`` for pixels outside the intersection; after the normalisation by D that is
  ``f = 1`` (the value a clipped f1 takes), so ``f_mismatch = 1.0`` and each such pixel costs 1.
  Read literally ("not in the intersection", all pixels) it would also charge the pixels in
  neither silhouette, a constant per frame that drops out of the weights, and it would reward a
  hypothesis for covering more of the image; we charge the union minus the intersection.
* **Pixels**: the image is sampled every ``subsample`` pixels in both directions (pixels
  ``u = 0, s, 2s, ...``); sigma is the sum over the sampled pixels, so it is about the full
  resolution sum divided by ``s**2``. The sum is over the whole sampled image, as in the paper
  ("N is the set of all pixels"): the :class:`RegionOfInterest` box (the mask's bounding box on the
  grid) holds every observed pixel, and each hypothesis adds the rectangles of its parts wherever
  they fall, so a hypothesis that strays out of the box is charged for all its pixels. That is why
  there is no ROI margin: a margin would only matter if pixels outside it were dropped.
* **Several cameras**: sigma is the sum of the cameras' sigmas (independent observations).
* The weight is ``w = exp(-beta * sigma)``, ``beta = 1`` in the paper (:func:`log_likelihood`).

**The kernel** works in the camera frame (each part's end points are moved there as it is prepared, rays are
``(x, y, 1)`` per unit of z, so the ray parameter is the z-depth), in parallel over hypotheses.
Each part is culled: the two end spheres are projected exactly to normalised image bounds (the
projection of the part is the convex hull of theirs), mapped to the grid's rows and columns by the
rays' own bounds (so distortion is handled), and only the rays inside are tested.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ._jit import njit_parallel, njit_serial, prange
from ._validate import check_float_depth
from .camera import Camera

__all__ = ["LikelihoodParams", "RegionOfInterest", "Likelihood", "RenderedBase", "sigma", "render", "render_bases",
           "sigma_over_base", "log_likelihood"]

_FAR = 1e30  # "no hit": finite, kernels are compiled with fastmath
_HIT = 1e29  # anything below is a hit
_T_MIN = 1e-6  # the nearest z-depth that counts as a hit (m)
_NEAR_PLANE = 1e-3  # an end sphere closer than this to the camera plane: test the whole image


@dataclass(frozen=True)
class LikelihoodParams:
    """Parameters of the observation function (III-C.2).

    D_m : the normalisation D in metres (the paper's D = 100, read as millimetres).
    f_mismatch : f on pixels in exactly one of the two silhouettes (the paper's "D", i.e. 1 after
        normalising by D: the same as a clipped f1). Each such pixel adds ``f_mismatch**2`` to sigma.
    subsample : pixel stride of the sampled grid (1 = every pixel).
    soft_silhouette : our extension (off = the paper): a rendered pixel outside the label's mask whose
        measured depth lies within D of the rendered surface scores f1 instead of the mismatch
        penalty, so a label that lost the cells of a still body part does not push the body away.
    coarse_subsample : our extension for speed: the pixel stride of :meth:`Likelihood.coarse_sigma`,
        which the tracker uses for searches that move the whole body at once (the torso partition),
        where large parts decide; its sigma is scaled by ``(coarse_subsample / subsample)**2`` so it
        stays comparable. Equal to ``subsample``: off.
    occlusion_aware : our extension (off = the paper): a rendered pixel outside the mask whose
        measured surface lies more than D in front of the rendered one (a couch before the legs)
        costs nothing: the model is hidden there, the pixel cannot tell. Part-level occlusion
        handling (III-D) drops parts the grid says are hidden; this covers the pixels of parts it
        keeps, and the model's errors in depth it cannot see. It is occlusion handling too, so
        ``None`` (unset) lets :class:`~occlupose.tracker.TrackerConfig` decide: on where the method
        handles occlusion (OURS), off for the baselines, as in the paper; read here, None is off.
    """

    D_m: float = 0.10
    f_mismatch: float = 1.0
    subsample: int = 4
    soft_silhouette: bool = False
    coarse_subsample: int = 4
    occlusion_aware: bool | None = False

    def __post_init__(self):
        for name in ("soft_silhouette", "occlusion_aware"):
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)) and not (name == "occlusion_aware" and value is None):
                raise ValueError(f"Expected {name} true or false{' (or unset)' if name == 'occlusion_aware' else ''}, got {value!r}")
        for name in ("D_m", "f_mismatch"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
                raise ValueError(f"Expected {name} a finite number >= 0, got {value!r}")
        if self.D_m <= 0:
            raise ValueError(f"Expected D_m > 0 (metres), got {self.D_m!r}")
        for name in ("subsample", "coarse_subsample"):
            s = getattr(self, name)
            if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or not 1 <= s <= 64:
                raise ValueError(f"Expected {name} an integer in 1..64 (pixels), got {s!r}")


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
        a reading there cannot tell, see :class:`LikelihoodParams`) every ``subsample`` pixels."""
        if not isinstance(camera, Camera):
            raise ValueError(f"Expected camera of type Camera, got {type(camera).__name__}")
        LikelihoodParams(subsample=subsample)  # validates the stride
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
        x_bounds = np.stack([rays[:, :, 0].min(axis=0) - pad, rays[:, :, 0].max(axis=0) + pad], axis=1)
        y_bounds = np.stack([rays[:, :, 1].min(axis=1) - pad, rays[:, :, 1].max(axis=1) + pad], axis=1)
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
# term, 1 + k^2 (everything that does not depend on the ray).
_COLUMNS = 19


@njit_serial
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


@njit_serial
def _ray_part(x, y, table, p, best):
    """Nearer of ``best`` and the z-depth at which the ray (x, y, 1) first meets part ``p``."""
    dd = x * x + y * y + 1.0
    ad = table[p, 0] * x + table[p, 1] * y + table[p, 2]
    best = _sphere_t(ad, dd, table[p, 13], best)
    best = _sphere_t(table[p, 3] * x + table[p, 4] * y + table[p, 5], dd, table[p, 14], best)
    length = table[p, 11]
    if length <= 0.0:
        return best
    # the camera centre m = -a; h = axial coordinate; |m + t d|^2 - h(t)^2 = r(h(t))^2
    hd = x * table[p, 8] + y * table[p, 9] + table[p, 10]
    hm, rm, k = table[p, 15], table[p, 16], table[p, 12]
    qa = dd - table[p, 18] * hd * hd
    qb = -ad - hm * hd - k * hd * rm
    qc = table[p, 17]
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


@njit_serial
def _sphere_range(c, cz, r):
    """Exact bounds of c'/z' (c' = x or y) over the sphere, which lies in front of the camera."""
    den = cz * cz - r * r
    sq = r * np.sqrt(c * c + den)
    return (c * cz - sq) / den, (c * cz + sq) / den


@njit_serial
def _index_range(bounds, lo, hi):
    """Half-open range of the indices whose ray bounds meet [lo, hi]; (0, 0) when none do."""
    first, last = -1, -1
    for i in range(bounds.shape[0]):
        if bounds[i, 1] >= lo and bounds[i, 0] <= hi:
            if first < 0:
                first = i
            last = i
    if first < 0:
        return 0, 0
    return first, last + 1


@njit_serial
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


@njit_serial
def _zbuffer(table, rects, rays, row0, col0, zbuf):
    """Render every part's rectangle into ``zbuf`` (grid box at row0, col0; _FAR = empty)."""
    for p in range(table.shape[0]):
        for j in range(rects[p, 0], rects[p, 1]):
            for i in range(rects[p, 2], rects[p, 3]):
                zbuf[j - row0, i - col0] = _ray_part(rays[j, i, 0], rays[j, i, 1], table, p, zbuf[j - row0, i - col0])


@njit_serial
def _pixel_score(z, observed, d, inv_d, mismatch, soft, occl):
    """f^2 of one pixel: rendered z-depth ``z`` (_FAR = no part), observed silhouette flag, measured depth ``d``."""
    if z < _HIT:
        if d < 0.0:
            return 0.0  # no reading where a surface was measured before: something unreadable may be here
        if not observed and occl and d > 0.0 and (z - d) * inv_d > 1.0:
            return 0.0  # something stands in front of the model here: this pixel cannot tell
        if not observed and soft:
            observed = d > 0.0 and abs(z - d) * inv_d < 1.0
        if observed:
            f = min(abs(z - d) * inv_d, 1.0)
            return f * f
        return mismatch
    return mismatch if observed else 0.0


@njit_serial
def _score(zbuf, row0, col0, depth, silhouette, soft_ok, inv_d, mismatch, soft, occl):
    """Sum of f^2 over the box; ``mismatch`` = f_mismatch^2."""
    total = 0.0
    for j in range(zbuf.shape[0]):
        for i in range(zbuf.shape[1]):
            total += _pixel_score(zbuf[j, i], silhouette[j + row0, i + col0], depth[j + row0, i + col0], inv_d, mismatch,
                                  soft and soft_ok[j + row0, i + col0], occl)
    return total


@njit_serial
def _grow(box, rects):
    """Grow the half-open box ``(row0, row1, col0, col1)`` (empty when row1 <= row0) over the non-empty rects."""
    for p in range(rects.shape[0]):
        if rects[p, 1] > rects[p, 0]:
            if box[1] <= box[0]:
                box[:] = rects[p]
            else:
                box[0], box[1] = min(box[0], rects[p, 0]), max(box[1], rects[p, 1])
                box[2], box[3] = min(box[2], rects[p, 2]), max(box[3], rects[p, 3])


@njit_parallel
def _sigma_kernel(segs, T, radii, active, rays, x_bounds, y_bounds, depth, silhouette, soft_ok, roi_box, inv_d, mismatch, soft, occl, out):
    """sigma of each hypothesis ``segs : (N, P, 2, 3)`` (world, ``T`` = T_camera_world) into ``out : (N,)``."""
    n_parts = segs.shape[1]
    for n in prange(segs.shape[0]):
        table = np.zeros((n_parts, _COLUMNS))
        rects = np.zeros((n_parts, 4), dtype=np.int64)
        _prepare(segs[n], T, radii, active, x_bounds, y_bounds, table, rects)
        box = roi_box.copy()
        _grow(box, rects)  # the box holding the observed silhouette and every part's rectangle
        zbuf = np.full((box[1] - box[0], box[3] - box[2]), _FAR)
        _zbuffer(table, rects, rays, box[0], box[2], zbuf)
        out[n] = _score(zbuf, box[0], box[2], depth, silhouette, soft_ok, inv_d, mismatch, soft, occl)


@njit_parallel
def _base_kernel(segs, T, radii, active, rays, x_bounds, y_bounds, depth, silhouette, soft_ok, roi_box, inv_d, mismatch, soft, occl):
    """Render the ``active`` parts of each ``segs[b] : (P, 2, 3)`` (world, ``T`` = T_camera_world) into one box holding
    the observed silhouette and every part; returns ``(box, zbuf (B, h, w), sigma (B,))``."""
    n_base, n_parts = segs.shape[0], segs.shape[1]
    tables = np.zeros((n_base, n_parts, _COLUMNS))
    rects = np.zeros((n_base, n_parts, 4), dtype=np.int64)
    for b in prange(n_base):
        _prepare(segs[b], T, radii, active, x_bounds, y_bounds, tables[b], rects[b])
    box = roi_box.copy()
    for b in range(n_base):
        _grow(box, rects[b])
    zbuf = np.full((n_base, max(box[1] - box[0], 0), max(box[3] - box[2], 0)), _FAR)
    totals = np.zeros(n_base)
    for b in prange(n_base):
        _zbuffer(tables[b], rects[b], rays, box[0], box[2], zbuf[b])
        totals[b] = _score(zbuf[b], box[0], box[2], depth, silhouette, soft_ok, inv_d, mismatch, soft, occl)
    return box, zbuf, totals


@njit_parallel
def _over_base_kernel(segs, T, radii, moved, base_index, base_box, base_z, base_sigma, rays, x_bounds, y_bounds, depth,
                      silhouette, soft_ok, inv_d, mismatch, soft, occl, out):
    """sigma of hypotheses whose ``moved`` parts are drawn over base ``base_index[n]`` (see :func:`sigma_over_base`)."""
    n_parts = segs.shape[1]
    for n in prange(segs.shape[0]):
        table = np.zeros((n_parts, _COLUMNS))
        rects = np.zeros((n_parts, 4), dtype=np.int64)
        _prepare(segs[n], T, radii, moved, x_bounds, y_bounds, table, rects)
        b = base_index[n]
        rect = np.zeros(4, dtype=np.int64)
        _grow(rect, rects)
        total = base_sigma[b]
        if rect[1] > rect[0]:
            zloc = np.full((rect[1] - rect[0], rect[3] - rect[2]), _FAR)
            _zbuffer(table, rects, rays, rect[0], rect[2], zloc)
            for j in range(rect[0], rect[1]):
                inside_rows = base_box[0] <= j < base_box[1]
                for i in range(rect[2], rect[3]):
                    z = zloc[j - rect[0], i - rect[2]]
                    if z >= _HIT:
                        continue
                    zb = _FAR
                    if inside_rows and base_box[2] <= i < base_box[3]:
                        zb = base_z[b, j - base_box[0], i - base_box[2]]
                    if z < zb:  # the moved part is in front: this pixel's f changes
                        soft_here = soft and soft_ok[j, i]
                        total += (_pixel_score(z, silhouette[j, i], depth[j, i], inv_d, mismatch, soft_here, occl)
                                  - _pixel_score(zb, silhouette[j, i], depth[j, i], inv_d, mismatch, soft_here, occl))
        out[n] = total


@njit_serial
def _render_kernel(seg, T, radii, active, rays, x_bounds, y_bounds, out):
    """z-depth of one hypothesis ``seg : (P, 2, 3)`` (world, ``T`` = T_camera_world) on the whole grid; 0 = no hit."""
    table = np.zeros((seg.shape[0], _COLUMNS))
    rects = np.zeros((seg.shape[0], 4), dtype=np.int64)
    _prepare(seg, T, radii, active, x_bounds, y_bounds, table, rects)
    out[:, :] = _FAR
    _zbuffer(table, rects, rays, 0, 0, out)
    for j in range(out.shape[0]):
        for i in range(out.shape[1]):
            if out[j, i] >= _HIT:
                out[j, i] = 0.0


# ---------------------------------------------------------------------------------------------
# fronts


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


def _check_params(params) -> None:
    if not isinstance(params, LikelihoodParams):
        raise ValueError(f"Expected params of type LikelihoodParams, got {type(params).__name__}")


def _world(segs: np.ndarray) -> np.ndarray:
    """Segments as the kernels take them (world metres; each kernel moves them to the camera frame)."""
    return np.ascontiguousarray(segs, dtype=np.float64)


def sigma(roi: RegionOfInterest, segments, radii, active_parts=None, params: LikelihoodParams = LikelihoodParams()) -> np.ndarray:
    """sigma of III-C.2 for every hypothesis on one camera (lower is better, 0 is a perfect match).

    roi : the observation (its stride is the one used; ``params.subsample`` is not read here).
    segments : (N, P, 2, 3) world metres; radii : (P, 2) metres; active_parts : (P,) bool or None (all).
    Returns ``(N,)`` float64: sum over the sampled pixels of f^2.
    """
    if not isinstance(roi, RegionOfInterest):
        raise ValueError(f"Expected roi of type RegionOfInterest, got {type(roi).__name__}")
    _check_params(params)
    segs, rad, active = _check_hypotheses(segments, radii, active_parts, batched=True)
    out = np.empty(segs.shape[0])
    _sigma_kernel(_world(segs), roi.camera.T_camera_world, rad, active, roi.rays, roi.x_bounds, roi.y_bounds, roi.depth_m,
                  roi.silhouette, roi.soft_ok, roi.box, 1.0 / params.D_m, params.f_mismatch ** 2, bool(params.soft_silhouette), bool(params.occlusion_aware), out)
    return out


@dataclass(frozen=True, eq=False)
class RenderedBase:
    """The z-buffers of the parts that stay fixed while others are searched, for B hypotheses on one camera.

    box : (4,) int64 ``(row0, row1, col0, col1)`` grid box (it holds the observed silhouette and
    every base part); zbuf : (B, h, w) float64 z-depth (_FAR = none); sigma : (B,) sigma of the bases
    alone; parts : (P,) bool, the parts drawn.
    """

    box: np.ndarray
    zbuf: np.ndarray
    sigma: np.ndarray
    parts: np.ndarray


def render_bases(roi: RegionOfInterest, segments, radii, base_parts, params: LikelihoodParams = LikelihoodParams()) -> RenderedBase:
    """Render the ``base_parts`` of each of the B hypotheses ``segments : (B, P, 2, 3)`` (world metres).

    Partitioned sampling searches a few parts at a time while the others keep each particle's
    values: drawn once here, they are shared by every layer of the partition's search
    (:func:`sigma_over_base`), which then draws only the parts that move.
    """
    if not isinstance(roi, RegionOfInterest):
        raise ValueError(f"Expected roi of type RegionOfInterest, got {type(roi).__name__}")
    _check_params(params)
    segs, rad, parts = _check_hypotheses(segments, radii, base_parts, batched=True)
    box, zbuf, totals = _base_kernel(_world(segs), roi.camera.T_camera_world, rad, parts, roi.rays, roi.x_bounds, roi.y_bounds, roi.depth_m,
                                     roi.silhouette, roi.soft_ok, roi.box, 1.0 / params.D_m, params.f_mismatch ** 2, bool(params.soft_silhouette), bool(params.occlusion_aware))
    return RenderedBase(box, zbuf, totals, parts)


def sigma_over_base(roi: RegionOfInterest, base: RenderedBase, base_index, segments, radii, moved_parts,
                    params: LikelihoodParams = LikelihoodParams()) -> np.ndarray:
    """sigma of N hypotheses made of base ``base_index[n]`` plus their own ``moved_parts``.

    segments : (N, P, 2, 3) world metres (only the moved parts are read); moved_parts : (P,) bool,
    disjoint from ``base.parts``. Equal to :func:`sigma` with ``active_parts = base.parts | moved_parts``
    (up to rounding), at the cost of drawing the moved parts only.
    """
    if not isinstance(roi, RegionOfInterest) or not isinstance(base, RenderedBase):
        raise ValueError(f"Expected a RegionOfInterest and a RenderedBase, got {type(roi).__name__} and {type(base).__name__}")
    _check_params(params)
    segs, rad, moved = _check_hypotheses(segments, radii, moved_parts, batched=True)
    if moved.shape != base.parts.shape or (moved & base.parts).any():
        raise ValueError(f"Expected moved_parts disjoint from the base's parts {np.flatnonzero(base.parts).tolist()}, "
                         f"got {np.flatnonzero(moved).tolist()}")
    index = np.asarray(base_index)
    if index.shape != (segs.shape[0],) or not np.issubdtype(index.dtype, np.integer) or \
            (index.size and not 0 <= index.min() <= index.max() < base.sigma.size):
        raise ValueError(f"Expected base_index (N,) = ({segs.shape[0]},) integers in 0..{base.sigma.size - 1}, got {index!r}")
    out = np.empty(segs.shape[0])
    _over_base_kernel(_world(segs), roi.camera.T_camera_world, rad, moved, np.ascontiguousarray(index, dtype=np.int64), base.box, base.zbuf,
                      base.sigma, roi.rays, roi.x_bounds, roi.y_bounds, roi.depth_m, roi.silhouette, roi.soft_ok, 1.0 / params.D_m,
                      params.f_mismatch ** 2, bool(params.soft_silhouette), bool(params.occlusion_aware), out)
    return out


def render(roi: RegionOfInterest, segments, radii, active_parts=None) -> np.ndarray:
    """z-depth ``(nv, nu)`` float64 (metres, 0 = no part) of one hypothesis ``segments : (P, 2, 3)`` on the roi's grid."""
    if not isinstance(roi, RegionOfInterest):
        raise ValueError(f"Expected roi of type RegionOfInterest, got {type(roi).__name__}")
    segs, rad, active = _check_hypotheses(segments, radii, active_parts, batched=False)
    out = np.empty(roi.shape)
    _render_kernel(_world(segs), roi.camera.T_camera_world, rad, active, roi.rays, roi.x_bounds, roi.y_bounds, out)
    return out


def log_likelihood(sigma_value, beta: float = 1.0) -> np.ndarray:
    """``log w = -beta * sigma`` (the paper: ``w ~ exp(-sigma)``, beta = 1; annealing layers raise beta)."""
    return -float(beta) * np.asarray(sigma_value, dtype=np.float64)


class Likelihood:
    """The observation function of one person in one frame, over one or several cameras.

    ``Likelihood(camera, depth_m, mask, params)`` for one camera; :meth:`from_cameras` for several,
    whose sigmas are summed.
    """

    def __init__(self, camera: Camera, depth_m, mask, params: LikelihoodParams = LikelihoodParams()):
        _check_params(params)
        self.rois = (RegionOfInterest.from_observation(camera, depth_m, mask, params.subsample),)
        self.params = params
        self._views, self._coarse, self._judged = ((camera, depth_m, mask, None, None),), None, None

    @classmethod
    def from_cameras(cls, cameras, depths_m, masks, params: LikelihoodParams = LikelihoodParams(), soft_ok=None,
                     unknown=None) -> "Likelihood":
        """One view per camera: ``depths_m[k] : (H_k, W_k)`` metres, ``masks[k] : (H_k, W_k) bool`` and
        optional ``soft_ok[k]`` and ``unknown[k] : (H_k, W_k) bool`` (see :class:`RegionOfInterest`)."""
        cameras, depths_m, masks = list(cameras), list(depths_m), list(masks)
        soft_ok = [None] * len(cameras) if soft_ok is None else list(soft_ok)
        unknown = [None] * len(cameras) if unknown is None else list(unknown)
        if len(unknown) != len(cameras):
            raise ValueError(f"Expected one unknown mask per camera ({len(cameras)}), got {len(unknown)}")
        if not cameras or not len(cameras) == len(depths_m) == len(masks):
            raise ValueError(f"Expected as many depth images and masks as cameras (at least one), got "
                             f"{len(cameras)} cameras, {len(depths_m)} depth images, {len(masks)} masks")
        _check_params(params)
        self = cls.__new__(cls)
        if len(soft_ok) != len(cameras):
            raise ValueError(f"Expected one soft_ok mask per camera ({len(cameras)}), got {len(soft_ok)}")
        self._views = tuple(zip(cameras, depths_m, masks, soft_ok, unknown))
        self.rois = tuple(RegionOfInterest.from_observation(c, d, m, params.subsample, k, u) for c, d, m, k, u in self._views)
        self.params = params
        self._coarse = self._judged = None
        return self

    def coarse_sigma(self, segments, radii, active_parts=None) -> np.ndarray:
        """``(N,)`` sigma on the grid of ``params.coarse_subsample``, times ``(coarse / subsample)**2``."""
        coarse, fine = self.params.coarse_subsample, self.params.subsample
        if coarse == fine:
            return self.sigma(segments, radii, active_parts)
        if self._coarse is None:
            self._coarse = tuple(RegionOfInterest.from_observation(c, d, m, coarse, k, u) for c, d, m, k, u in self._views)
        return (coarse / fine) ** 2 * sum(sigma(roi, segments, radii, active_parts, self.params) for roi in self._coarse)

    def sigma(self, segments, radii, active_parts=None) -> np.ndarray:
        """``(N,)`` sigma summed over the cameras, for ``segments : (N, P, 2, 3)`` world metres."""
        return sum(sigma(roi, segments, radii, active_parts, self.params) for roi in self.rois)

    def render_bases(self, segments, radii, base_parts) -> tuple[RenderedBase, ...]:
        """:func:`render_bases` on every camera."""
        return tuple(render_bases(roi, segments, radii, base_parts, self.params) for roi in self.rois)

    def sigma_over(self, bases, base_index, segments, radii, moved_parts) -> np.ndarray:
        """``(N,)`` :func:`sigma_over_base` summed over the cameras (``bases`` from :meth:`render_bases`)."""
        return sum(sigma_over_base(roi, base, base_index, segments, radii, moved_parts, self.params)
                   for roi, base in zip(self.rois, bases))

    def agreement(self, segments, radii, active_parts=None) -> float:
        """How well one hypothesis ``segments : (P, 2, 3)`` (world metres) explains the observation, in
        [0, 1]: ``1 - sigma / (n * max(1, f_mismatch**2))``, with n the sampled pixels in the union of its
        rendered silhouette (less its pixels without a reading: they cannot tell) and the observed one over the cameras (no pixel costs more than the
        denominator's share). 1: every pixel matches in depth; 0: nothing does, or nothing to compare."""
        segs = np.asarray(segments, dtype=np.float64)
        if self._judged is None:  # every pixel without a reading cannot tell here: nothing to compare there
            self._judged = tuple(replace(roi, depth_m=np.where(roi.depth_m > 0, roi.depth_m, -1.0)) for roi in self.rois)
        total = float(sum(sigma(roi, segs[None], radii, active_parts, self.params)[0] for roi in self._judged))
        n = sum(int(np.count_nonzero(((render(roi, segs, radii, active_parts) > 0) & (roi.depth_m >= 0)) | roi.silhouette))
                for roi in self._judged)
        if n == 0:
            return 0.0
        return float(np.clip(1.0 - total / (n * max(1.0, self.params.f_mismatch ** 2)), 0.0, 1.0))

    def log_likelihood(self, segments, radii, active_parts=None, beta: float = 1.0) -> np.ndarray:
        """``(N,)`` ``-beta * sigma``."""
        return log_likelihood(self.sigma(segments, radii, active_parts), beta)
