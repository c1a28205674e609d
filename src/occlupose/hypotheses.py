"""Rendering pose hypotheses and scoring them against a depth image (paper III-C.2).

The body is ``P`` parts (10 in the paper); each is a truncated cone given by its axis end points
and the radii there. Hypotheses come as ``segments : (N, P, 2, 3)`` float64, world metres (the
proximal and distal axis end points of every part), with ``radii : (P, 2)`` metres (proximal,
distal), shared by all N hypotheses, and an optional ``active_parts : (P,)`` bool: hidden parts are
neither rendered nor scored, as the paper estimates visible parts only.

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

The hypotheses are drawn by :mod:`occlupose.raycast` (the renderer: ray-cast truncated cones, a
z-buffer, the sampled pixel grid :class:`~occlupose.raycast.RegionOfInterest`); this module scores them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import _jit, raycast
from ._jit import drop_stale_cache, njit_strict_parallel, njit_strict_serial, prange
from .camera import Camera
from .raycast import _COLUMNS, _FAR, _HIT, RegionOfInterest, _check_hypotheses, _grow, _prepare, _world, _zbuffer, check_stride, render

__all__ = ["LikelihoodParams", "Likelihood", "RenderedBase", "sigma", "render_bases", "sigma_over_base", "log_likelihood"]

# the likelihood's kernels inline the renderer's: their cached code is dropped when it changes
drop_stale_cache(__file__, [_jit.__file__, raycast.__file__])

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
    occlusion_aware : our extension (off = the paper): a rendered pixel outside the mask whose
        measured surface lies more than D in front of the rendered one (a couch before the legs)
        costs nothing: the model is hidden there, the pixel cannot tell. Part-level occlusion
        handling (III-D) drops parts the grid says are hidden; this covers the pixels of parts it
        keeps, and the model's errors in depth it cannot see. It is occlusion handling too: the
        tracker sets it from :attr:`~occlupose.tracker.TrackerConfig.handles_occlusion` (on for
        OURS, off for the baselines, as in the paper).
    """

    D_m: float = 0.10
    f_mismatch: float = 1.0
    subsample: int = 4
    soft_silhouette: bool = False
    occlusion_aware: bool = False

    def __post_init__(self):
        for name in ("soft_silhouette", "occlusion_aware"):
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"Expected {name} true or false, got {value!r}")
        for name in ("D_m", "f_mismatch"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
                raise ValueError(f"Expected {name} a finite number >= 0, got {value!r}")
        if self.D_m <= 0:
            raise ValueError(f"Expected D_m > 0 (metres), got {self.D_m!r}")
        check_stride(self.subsample)


@njit_strict_serial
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


@njit_strict_serial
def _score(zbuf, row0, col0, depth, silhouette, soft_ok, inv_d, mismatch, soft, occl):
    """Sum of f^2 over the box; ``mismatch`` = f_mismatch^2."""
    total = 0.0
    for j in range(zbuf.shape[0]):
        for i in range(zbuf.shape[1]):
            total += _pixel_score(zbuf[j, i], silhouette[j + row0, i + col0], depth[j + row0, i + col0], inv_d, mismatch,
                                  soft and soft_ok[j + row0, i + col0], occl)
    return total


@njit_strict_serial
def _sigma_one(seg, T, radii, active, rays, x_bounds, y_bounds, depth, silhouette, soft_ok, roi_box, inv_d, mismatch, soft, occl):
    """sigma of one hypothesis ``seg : (P, 2, 3)`` (world, ``T`` = T_camera_world) on one camera."""
    n_parts = seg.shape[0]
    table = np.zeros((n_parts, _COLUMNS))
    rects = np.zeros((n_parts, 4), dtype=np.int64)
    _prepare(seg, T, radii, active, x_bounds, y_bounds, table, rects)
    box = roi_box.copy()
    _grow(box, rects)  # the box holding the observed silhouette and every part's rectangle
    zbuf = np.full((box[1] - box[0], box[3] - box[2]), _FAR)
    _zbuffer(table, rects, rays, x_bounds, y_bounds, box[0], box[2], zbuf)
    return _score(zbuf, box[0], box[2], depth, silhouette, soft_ok, inv_d, mismatch, soft, occl)


@njit_strict_parallel
def _sigma_kernel(segs, T, radii, active, rays, x_bounds, y_bounds, depth, silhouette, soft_ok, roi_box, inv_d, mismatch, soft, occl, out):
    """sigma of each hypothesis ``segs : (N, P, 2, 3)`` (world, ``T`` = T_camera_world) into ``out : (N,)``."""
    for n in prange(segs.shape[0]):
        out[n] = _sigma_one(segs[n], T, radii, active, rays, x_bounds, y_bounds, depth, silhouette, soft_ok, roi_box, inv_d,
                            mismatch, soft, occl)


@njit_strict_parallel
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
        _zbuffer(tables[b], rects[b], rays, x_bounds, y_bounds, box[0], box[2], zbuf[b])
        totals[b] = _score(zbuf[b], box[0], box[2], depth, silhouette, soft_ok, inv_d, mismatch, soft, occl)
    return box, zbuf, totals


@njit_strict_serial
def _over_one(seg, T, radii, moved, b, base_box, base_z, base_sigma, rays, x_bounds, y_bounds, depth, silhouette, soft_ok,
              inv_d, mismatch, soft, occl):
    """sigma of one hypothesis whose ``moved`` parts are drawn over base ``b`` (see :func:`sigma_over_base`)."""
    n_parts = seg.shape[0]
    table = np.zeros((n_parts, _COLUMNS))
    rects = np.zeros((n_parts, 4), dtype=np.int64)
    _prepare(seg, T, radii, moved, x_bounds, y_bounds, table, rects)
    rect = np.zeros(4, dtype=np.int64)
    _grow(rect, rects)
    total = base_sigma[b]
    if rect[1] > rect[0]:
        zloc = np.full((rect[1] - rect[0], rect[3] - rect[2]), _FAR)
        _zbuffer(table, rects, rays, x_bounds, y_bounds, rect[0], rect[2], zloc)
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
    return total


@njit_strict_parallel
def _over_base_kernel(segs, T, radii, moved, base_index, base_box, base_z, base_sigma, rays, x_bounds, y_bounds, depth,
                      silhouette, soft_ok, inv_d, mismatch, soft, occl, out):
    """sigma of hypotheses whose ``moved`` parts are drawn over base ``base_index[n]`` (see :func:`sigma_over_base`)."""
    for n in prange(segs.shape[0]):
        out[n] = _over_one(segs[n], T, radii, moved, base_index[n], base_box, base_z, base_sigma, rays, x_bounds, y_bounds,
                           depth, silhouette, soft_ok, inv_d, mismatch, soft, occl)


# ---------------------------------------------------------------------------------------------
# fronts


def _check_params(params) -> None:
    if not isinstance(params, LikelihoodParams):
        raise ValueError(f"Expected params of type LikelihoodParams, got {type(params).__name__}")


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
        self._judged = None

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
        self.rois = tuple(RegionOfInterest.from_observation(c, d, m, params.subsample, k, u)
                          for c, d, m, k, u in zip(cameras, depths_m, masks, soft_ok, unknown))
        self.params = params
        self._judged = None
        return self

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

    def agreement(self, segments, radii, active_parts=None, tolerance_m: float = 0.0) -> float:
        """How well one hypothesis ``segments : (P, 2, 3)`` (world metres) explains the observation, in
        [0, 1]: ``1 - sigma / (n * max(1, f_mismatch**2))``, with n the sampled pixels in the union of its
        rendered silhouette (less its pixels without a reading: they cannot tell) and the observed one over the cameras (no pixel costs more than the
        denominator's share). 1: every pixel matches in depth; 0: nothing does, or nothing to compare.
        ``tolerance_m``: the depth error the sensor makes there (metres): depth differences are judged
        against ``max(D_m, tolerance_m)``, so a body a noisy far reading cannot confirm better is not
        judged worse than the sensor allows (``sigma`` itself keeps the paper's D)."""
        segs = np.asarray(segments, dtype=np.float64)
        if self._judged is None:  # every pixel without a reading cannot tell here: nothing to compare there
            self._judged = tuple(replace(roi, depth_m=np.where(roi.depth_m > 0, roi.depth_m, -1.0)) for roi in self.rois)
        params = replace(self.params, D_m=max(self.params.D_m, float(tolerance_m)))
        total = float(sum(sigma(roi, segs[None], radii, active_parts, params)[0] for roi in self._judged))
        n = sum(int(np.count_nonzero(((render(roi, segs, radii, active_parts) > 0) & (roi.depth_m >= 0)) | roi.silhouette))
                for roi in self._judged)
        if n == 0:
            return 0.0
        return float(np.clip(1.0 - total / (n * max(1.0, self.params.f_mismatch ** 2)), 0.0, 1.0))

    def log_likelihood(self, segments, radii, active_parts=None, beta: float = 1.0) -> np.ndarray:
        """``(N,)`` ``-beta * sigma``."""
        return log_likelihood(self.sigma(segments, radii, active_parts), beta)
