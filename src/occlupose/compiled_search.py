"""Stage 3 as one compiled call per stage (paper III-C; issue 20): diffuse, render, score, weigh, resample.

:func:`occlupose.filters.ParticleFilter.step` runs a plan of stages (APF: one, PS and OURS: one per
partition); each stage is ``n_layers`` layers of *diffuse -> weigh -> anneal -> resample*. Run in
Python, every layer costs a dozen NumPy calls and the scorer's bookkeeping (a third of stage 3 at the
paper's settings). Here a whole stage is one numba call, :func:`_stage_kernel`, for the tracker's own
log-weight (:class:`occlupose.scoring.Scorer`: ``-sigma`` of III-C.2 minus the priors):

* the random numbers are drawn first, in the order the Python engine draws them (per layer the
  diffusion's normals, then the resampling's uniform), so the same generator gives the same frame;
* the arithmetic outside the renderer is NumPy's, operation for operation (the kernel is compiled
  without fastmath; sums use NumPy's pairwise summation, :func:`_pairwise`), and the renderer and the
  scorer are the very kernels of :mod:`occlupose.hypotheses`: the compiled stage gives the particles,
  weights and poses of the Python engine bit for bit (tests/test_compiled_search.py runs both);
* partitioned stages draw the parts they do not move once per distinct particle (the bases of
  :meth:`~occlupose.hypotheses.Likelihood.render_bases`), found by hashing the particles' rows, and again
  only when a layer changes them.

The Python engine (:func:`occlupose.filters._search` with any ``log_weight`` callable) stays the
reference and the naive twin.
"""

from __future__ import annotations

import numpy as np

from . import _jit, body, filters, hypotheses, raycast
from ._jit import drop_stale_cache, njit_strict_parallel, njit_strict_serial, prange
from .body import _fk_one
from .filters import _anneal_kernel
from .hypotheses import _over_one, _score, _sigma_one
from .raycast import _COLUMNS, _FAR, _grow, _prepare, _zbuffer

__all__ = ["CompiledViews", "search_stage"]

# the stage kernel inlines kernels of these modules: its cached code is dropped when one of them changes
drop_stale_cache(__file__, [m.__file__ for m in (_jit, body, filters, hypotheses, raycast)])


# ---------------------------------------------------------------------------------------------
# NumPy's arithmetic, in numba


@njit_strict_serial
def _block(a, lo, n):
    """NumPy's pairwise sum of ``a[lo:lo + n]`` for ``n <= 128``: eight running sums, then the rest."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit_strict_serial
def _pairwise(a, lo, n):
    """``a[lo:lo + n].sum()`` as NumPy computes it: blocks of at most 128 (:func:`_block`), halves (rounded to 8)
    added pairwise. Written with its own stack: numba's cache does not load a recursive function safely."""
    if n <= 128:
        return _block(a, lo, n)
    starts, sizes = np.empty(64, dtype=np.int64), np.empty(64, dtype=np.int64)
    state, left = np.zeros(64, dtype=np.int64), np.empty(64)
    top, starts[0], sizes[0], state[0] = 0, lo, n, 0
    value = 0.0
    while True:
        if state[top] == 0 and sizes[top] > 128:  # go down the left half
            half = sizes[top] // 2
            half -= half % 8
            state[top] = 1
            starts[top + 1], sizes[top + 1], state[top + 1] = starts[top], half, 0
            top += 1
            continue
        if state[top] == 0:  # a block
            value = _block(a, starts[top], sizes[top])
        else:  # both halves done
            value = left[top] + value
        top -= 1
        if top < 0:
            return value
        if state[top] == 1:  # the left half is done: its right half next
            left[top] = value
            half = sizes[top] // 2
            half -= half % 8
            state[top] = 2
            starts[top + 1], sizes[top + 1], state[top + 1] = starts[top] + half, sizes[top] - half, 0
            top += 1


@njit_strict_serial
def _limit(row, lower, upper, periodic):
    """:meth:`occlupose.filters.StateModel.limit` of one state, in place."""
    for d in range(row.size):
        v = row[d]
        if periodic[d]:
            row[d] = (v + np.pi) % (2.0 * np.pi) - np.pi
        else:
            row[d] = min(max(v, lower[d]), upper[d])


@njit_strict_serial
def _log_weight(fit, p, seg, radii, squares, limb0, prior, yaw, yaw_target, yaw_prior, floor_z, floor_prior, crown_z,
                crown_prior, crown_margin):
    """:meth:`occlupose.scoring.Scorer.__call__` of one particle ``p`` (segments ``seg``) from its ``fit`` (sigma)."""
    limbs = 0.0  # NumPy sums the (N, k) squares of a fancy index, laid out by column, one column after the other
    for d in range(limb0, p.size):
        limbs += p[d] * p[d]
    lw = -fit - prior * limbs
    if yaw_prior > 0:
        lw = lw - yaw_prior * (1.0 - np.cos(p[yaw] - yaw_target))
    n_parts = seg.shape[0]
    if floor_prior > 0:
        for q in range(n_parts):
            lowest = min(seg[q, 0, 2] - radii[q, 0], seg[q, 1, 2] - radii[q, 1])
            under = max(floor_z - lowest, 0.0) / 0.1
            squares[q] = under * under
        lw = lw - floor_prior * _pairwise(squares, 0, n_parts)
    if crown_prior > 0:
        highest = -np.inf
        for q in range(n_parts):
            highest = max(highest, max(seg[q, 0, 2] + radii[q, 0], seg[q, 1, 2] + radii[q, 1]))
        short = max(crown_z - crown_margin - highest, 0.0) / 0.1
        lw = lw - crown_prior * (short * short)
    return lw


@njit_strict_serial
def _weights(lw, beta, w):
    """:func:`occlupose.filters._normalised` of finite log weights into ``w``."""
    top = lw.max()
    for n in range(lw.size):
        w[n] = np.exp(beta * (lw[n] - top))
    total = _pairwise(w, 0, w.size)
    for n in range(w.size):
        w[n] = w[n] / total


@njit_strict_serial
def _survival(w, scratch):
    """:func:`occlupose.filters.survival_rate`."""
    for n in range(w.size):
        scratch[n] = w[n] * w[n]
    return 1.0 / (w.size * _pairwise(scratch, 0, w.size))


@njit_strict_serial
def _systematic(w, u, scratch, index):
    """:func:`occlupose.filters.systematic_resample` with its uniform ``u`` into ``index``."""
    n = w.size
    total = _pairwise(w, 0, n)
    running = 0.0
    for i in range(n):  # cumsum
        running += w[i] / total
        scratch[i] = running
    scratch[n - 1] = 1.0
    k = 0
    for i in range(n):
        target = (u + i) / n
        while k < n and scratch[k] <= target:  # searchsorted(..., side="right")
            k += 1
        index[i] = k


@njit_strict_serial
def _hash_rows(x, own, hashes):
    """FNV-1a of the bytes of each row ``x[n, own]``."""
    bits = x.view(np.int64)
    for n in range(x.shape[0]):
        h = np.uint64(14695981039346656037)
        for d in own:
            h = (h ^ np.uint64(bits[n, d])) * np.uint64(1099511628211)
        hashes[n] = h


@njit_strict_serial
def _same_row(bits, a, b, own):
    for d in own:
        if bits[a, d] != bits[b, d]:
            return False
    return True


@njit_strict_serial
def _distinct(x, own, ids):
    """The particles whose rows ``x[:, own]`` are distinct, each the first with its row (byte equality), and
    every particle's index among them (``ids``); returns the representatives ``(B,) int64``."""
    n = x.shape[0]
    hashes = np.empty(n, dtype=np.uint64)
    _hash_rows(x, own, hashes)
    order = np.argsort(hashes, kind="mergesort")  # stable: a group lists its particles in order
    bits = x.view(np.int64)
    reps = np.empty(n, dtype=np.int64)
    count, i = 0, 0
    while i < n:
        j = i
        while j < n and hashes[order[j]] == hashes[order[i]]:
            j += 1
        first = count
        for t in range(i, j):
            p = order[t]
            found = -1
            for b in range(first, count):
                if _same_row(bits, p, reps[b], own):
                    found = b
                    break
            if found < 0:
                reps[count] = p
                found = count
                count += 1
            ids[p] = found
        i = j
    return reps[:count]  # in hash order: how the bases are numbered changes no value


@njit_strict_serial
def _rows_kept(x, own, ids, rows):
    """True when every particle's row ``x[n, own]`` is still, byte for byte, the row its base was drawn from
    (``rows[ids[n]]``)."""
    bits = x.view(np.int64)
    rep_bits = rows.view(np.int64)
    for n in range(x.shape[0]):
        b = ids[n]
        for k in range(own.size):
            if bits[n, own[k]] != rep_bits[b, k]:
                return False
    return True


# ---------------------------------------------------------------------------------------------
# the stage


@njit_strict_parallel
def _stage_kernel(x, dofs, moving, std, lower, upper, periodic, noise, uniforms, survival, geom, radii, visible, moved, fixed,
                  own, use_base, limb0, prior, yaw, yaw_target, yaw_prior, floor_z, floor_prior, crown_z, crown_prior,
                  crown_margin, n_cams, Ts, shapes, rays, x_bounds, y_bounds, depth, silhouette, soft_ok, roi_boxes,
                  offsets, inv_d, mismatch, soft, occl, xw, w, lw):
    """Every layer of one stage on the particles ``x : (N, dim)`` (in place: the resampled set on return); the last
    layer's weighted set into ``xw``, ``w``, ``lw``. Cameras come flattened: camera c's grid of ``shapes[c]`` starts at
    ``offsets[c, 0]`` pixels in ``depth``, ``silhouette``, ``soft_ok`` (and twice that in ``rays``), its columns at
    ``offsets[c, 1]`` in ``x_bounds``, its rows at ``offsets[c, 2]`` in ``y_bounds``."""
    n = x.shape[0]
    n_parts = radii.shape[0]
    segs = np.empty((n, n_parts, 2, 3))
    ids = np.zeros(n, dtype=np.int64)
    index = np.empty(n, dtype=np.int64)
    scratch = np.empty(n)
    ids_old = np.empty_like(ids)
    base_rows = np.empty((n, own.size))
    # the bases of each camera c: its box (4,), its z-buffers (B, h, w) flattened from base_at[c] in base_z, its
    # sigmas (B,) in base_sigma[c] (flat arrays: no list is touched by the threads)
    base_boxes = np.zeros((n_cams, 4), dtype=np.int64)
    base_at = np.zeros(n_cams, dtype=np.int64)
    base_z = np.empty(0)
    base_sigma = np.empty((n_cams, n))
    n_bases = 0
    have_bases = False
    scale = 1.0
    for m in range(noise.shape[0]):
        for p in prange(n):  # diffuse, then the body's segments
            for j in range(dofs.size):
                d = dofs[j]
                x[p, d] = x[p, d] + noise[m, p, j] * (scale * std[d])
            _limit(x[p], lower, upper, periodic)
            scratch33 = np.empty((2, 3, 3))
            joints = np.empty((15, 3))
            _fk_one(x[p], geom, scratch33[0], scratch33[1], segs[p], joints)
        if use_base and not (have_bases and _rows_kept(x, own, ids, base_rows)):
            reps = _distinct(x, own, ids)
            for b in range(reps.size):
                for k in range(own.size):
                    base_rows[b, k] = x[reps[b], own[k]]
            rep_segs = np.empty((reps.size, n_parts, 2, 3))
            for b in range(reps.size):
                rep_segs[b] = segs[reps[b]]
            n_bases = reps.size
            tables = np.zeros((n_bases, n_parts, _COLUMNS))
            rects = np.zeros((n_bases, n_parts, 4), dtype=np.int64)
            size = 0
            for c in range(n_cams):  # what hypotheses.render_bases does, camera by camera
                nv, nu = shapes[c, 0], shapes[c, 1]
                o, ox, oy = offsets[c, 0], offsets[c, 1], offsets[c, 2]
                for b in prange(n_bases):
                    _prepare(rep_segs[b], Ts[c], radii, fixed, x_bounds[ox:ox + nu], y_bounds[oy:oy + nv], tables[b], rects[b])
                box = roi_boxes[c].copy()
                for b in range(n_bases):
                    _grow(box, rects[b])
                h, wd = max(box[1] - box[0], 0), max(box[3] - box[2], 0)
                if base_z.size < size + n_bases * h * wd:
                    grown = np.empty(2 * (size + n_bases * h * wd))
                    for t in range(size):  # (a slice copy here trips numba's parallel size analysis)
                        grown[t] = base_z[t]
                    base_z = grown
                zb = base_z[size:size + n_bases * h * wd].reshape((n_bases, h, wd))
                zb[:] = _FAR
                for b in prange(n_bases):
                    _zbuffer(tables[b], rects[b], rays[2 * o:2 * (o + nv * nu)].reshape((nv, nu, 2)), x_bounds[ox:ox + nu],
                             y_bounds[oy:oy + nv], box[0], box[2], zb[b])
                    base_sigma[c, b] = _score(zb[b], box[0], box[2], depth[o:o + nv * nu].reshape((nv, nu)),
                                              silhouette[o:o + nv * nu].reshape((nv, nu)), soft_ok[o:o + nv * nu].reshape((nv, nu)),
                                              inv_d, mismatch, soft, occl)
                base_boxes[c] = box
                base_at[c] = size
                size += n_bases * h * wd
            have_bases = True
        for p in prange(n):  # weigh
            fit = 0.0
            for c in range(n_cams):
                nv, nu = shapes[c, 0], shapes[c, 1]
                o, ox, oy = offsets[c, 0], offsets[c, 1], offsets[c, 2]
                cam_rays = rays[2 * o:2 * (o + nv * nu)].reshape((nv, nu, 2))
                cam_depth = depth[o:o + nv * nu].reshape((nv, nu))
                cam_sil = silhouette[o:o + nv * nu].reshape((nv, nu))
                cam_soft = soft_ok[o:o + nv * nu].reshape((nv, nu))
                if use_base:
                    h, wd = base_boxes[c, 1] - base_boxes[c, 0], base_boxes[c, 3] - base_boxes[c, 2]
                    zbufs = base_z[base_at[c]:base_at[c] + n_bases * max(h, 0) * max(wd, 0)].reshape((n_bases, max(h, 0), max(wd, 0)))
                    fit += _over_one(segs[p], Ts[c], radii, moved, ids[p], base_boxes[c], zbufs, base_sigma[c], cam_rays,
                                     x_bounds[ox:ox + nu], y_bounds[oy:oy + nv], cam_depth, cam_sil, cam_soft, inv_d, mismatch,
                                     soft, occl)
                else:
                    fit += _sigma_one(segs[p], Ts[c], radii, visible, cam_rays, x_bounds[ox:ox + nu], y_bounds[oy:oy + nv],
                                      cam_depth, cam_sil, cam_soft, roi_boxes[c], inv_d, mismatch, soft, occl)
            squares = np.empty(n_parts)
            lw[p] = _log_weight(fit, x[p], segs[p], radii, squares, limb0, prior, yaw, yaw_target, yaw_prior, floor_z,
                                floor_prior, crown_z, crown_prior, crown_margin)
        if survival < 0 or lw.max() == lw.min():  # anneal_beta: 1 when every weight is equal
            beta = 1.0
        else:
            top = lw.max()
            for p in range(n):
                scratch[p] = lw[p] - top
            beta = _anneal_kernel(scratch, n, survival, 60)
        _weights(lw, beta, w)
        alpha = _survival(w, scratch)
        xw[:, :] = x  # the weighted set, and what the resampling copies from
        _systematic(w, uniforms[m], scratch, index)
        ids_old[:] = ids
        for p in range(n):  # resample the moving columns, and each particle's base with them
            for d in moving:
                x[p, d] = xw[index[p], d]
            ids[p] = ids_old[index[p]]
        scale *= np.sqrt(alpha)


# ---------------------------------------------------------------------------------------------
# front


class CompiledViews:
    """A likelihood's cameras flattened for :func:`_stage_kernel` (built once per likelihood)."""

    def __init__(self, rois):
        self.n_cams = len(rois)
        self.Ts = np.ascontiguousarray(np.stack([roi.camera.T_camera_world for roi in rois]), dtype=np.float64)
        self.shapes = np.array([roi.shape for roi in rois], dtype=np.int64)
        sizes = self.shapes.prod(axis=1)
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        cols = np.concatenate([[0], np.cumsum(self.shapes[:, 1])[:-1]])
        rows = np.concatenate([[0], np.cumsum(self.shapes[:, 0])[:-1]])
        self.offsets = np.ascontiguousarray(np.stack([starts, cols, rows], axis=1), dtype=np.int64)
        self.rays = np.concatenate([roi.rays.ravel() for roi in rois])
        self.x_bounds = np.ascontiguousarray(np.concatenate([roi.x_bounds for roi in rois]))
        self.y_bounds = np.ascontiguousarray(np.concatenate([roi.y_bounds for roi in rois]))
        self.depth = np.concatenate([roi.depth_m.ravel() for roi in rois])
        self.silhouette = np.concatenate([roi.silhouette.ravel() for roi in rois])
        self.soft_ok = np.concatenate([roi.soft_ok.ravel() for roi in rois])
        self.roi_boxes = np.ascontiguousarray(np.stack([roi.box for roi in rois]), dtype=np.int64)


def search_stage(x, stage, model, std, moving, rng, *, views: CompiledViews, params, geometry, radii, visible, moved, fixed,
                 own, limb0, prior, yaw, yaw_target, yaw_prior, floor_z, floor_prior, crown_z, crown_prior, crown_margin):
    """One stage of :func:`occlupose.filters._search` in one call: returns ``(x, (xw, w, lw))`` as it does."""
    n, k = x.shape[0], stage.dofs.size
    noise = np.empty((stage.n_layers, n, k))
    uniforms = np.empty(stage.n_layers)
    for m in range(stage.n_layers):  # the Python engine's order: the diffusion's normals, then the resampling's uniform
        noise[m] = rng.standard_normal((n, k))
        uniforms[m] = rng.random()
    out = np.array(x, dtype=np.float64, order="C")
    xw, w, lw = np.empty_like(out), np.empty(n), np.empty(n)
    periodic = np.zeros(model.dim, dtype=np.bool_)
    periodic[list(model.periodic)] = True
    use_base = bool(fixed.any() and moved.any())
    _stage_kernel(out, np.ascontiguousarray(stage.dofs, dtype=np.int64), np.ascontiguousarray(moving, dtype=np.int64),
                  np.ascontiguousarray(std, dtype=np.float64), model.lower, model.upper, periodic, noise, uniforms,
                  -1.0 if stage.survival is None else float(stage.survival), geometry, radii, visible, moved, fixed,
                  np.ascontiguousarray(own, dtype=np.int64), use_base, int(limb0), float(prior), int(yaw), float(yaw_target),
                  float(yaw_prior), float(floor_z), float(floor_prior), float(crown_z), float(crown_prior), float(crown_margin),
                  views.n_cams, views.Ts, views.shapes, views.rays, views.x_bounds, views.y_bounds, views.depth,
                  views.silhouette, views.soft_ok, views.roi_boxes, views.offsets, 1.0 / params.D_m, params.f_mismatch ** 2,
                  bool(params.soft_silhouette), bool(params.occlusion_aware), xw, w, lw)
    return out, (xw, w, lw)
