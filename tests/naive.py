"""Naive twins of the numba kernels (STYLE: every kernel has one). Slow, obvious, NumPy or Python."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from occlupose.grid import EMPTY, HIDDEN, MOVING, STATIC, UNKNOWN, VISIBLE


def observation(eps, d, obs, res):
    """f(epsilon) and visibility codes, written as the documented piecewise function."""
    sigma = obs.noise_a_m + obs.noise_b_per_m * (d - obs.noise_z0_m) ** 2
    step = obs.quantisation_per_m * d * d
    band = obs.band_cells * res + obs.noise_sigmas * sigma + 0.5 * step
    ramp = max(obs.ramp_cells * res, 1e-6) + obs.ramp_sigmas * sigma + step
    f = np.full(eps.shape, obs.f_unknown)
    code = np.full(eps.shape, UNKNOWN, dtype=np.uint8)
    front = eps > band
    f[front] = obs.f_occupied + (obs.f_free - obs.f_occupied) * np.clip((eps[front] - band[front]) / ramp[front], 0, 1)
    on = np.abs(eps) <= band
    f[on] = obs.f_occupied
    behind = eps < -band
    f[behind] = obs.f_occupied + (obs.f_unknown - obs.f_occupied) * np.clip((-eps[behind] - band[behind]) / ramp[behind], 0, 1)
    code[front | on] = VISIBLE
    code[behind] = HIDDEN
    return f, code


def grid_update(q, box, cameras, depths, config, seen=None, previous_state=None, blank=None):
    """Dense NumPy forward step Q_t = Q_{t-1}^T A B_t for every cell; returns (q, state, vis, vis_per_camera).

    ``seen`` (shape) bool, updated in place: a cell no camera has seen yet keeps its posterior and
    its ``previous_state`` (None: every cell counts as seen). ``blank`` (shape) int, updated in place
    (with ``seen``): per unseen cell, frames in which a camera's pixel of it read nothing (254 at
    most), 255 once a surface hid it; a cell first seen after ``config.far_after_frames`` such
    frames, never hidden, is updated from the stationary mix of A instead of its posterior."""
    shape = box.shape
    centres = box.cell_centres(np.indices(shape).reshape(3, -1).T)
    n = centres.shape[0]
    like_occ, like_emp = np.ones(n), np.ones(n)
    codes = []
    no_reading = np.zeros(n, dtype=bool)
    for camera, depth in zip(cameras, depths):
        f = np.full(n, config.observation.f_unknown)
        code = np.full(n, UNKNOWN, dtype=np.uint8)
        points = camera.camera_from_world(centres)
        z = points[:, 2]
        ok = z > 1e-6
        uv = camera.intrinsics.pixels_from_normalised(points[ok, :2] / z[ok, None])
        ui, vi = np.floor(uv[:, 0] + 0.5), np.floor(uv[:, 1] + 0.5)
        inside = (ui >= 0) & (vi >= 0) & (ui < camera.intrinsics.width) & (vi < camera.intrinsics.height)
        idx = np.flatnonzero(ok)[inside]
        d = depth[vi[inside].astype(int), ui[inside].astype(int)].astype(np.float64)
        reading = d > 0
        no_reading[idx[~reading]] = True
        idx, d = idx[reading], d[reading]
        f[idx], code[idx] = observation(d - z[idx], d, config.observation, box.resolution_m)
        like_occ *= f
        like_emp *= 1 - f
        codes.append(code.reshape(shape))
    codes = np.stack(codes)
    vis = np.where((codes == VISIBLE).any(0), VISIBLE, np.where((codes == HIDDEN).any(0), HIDDEN, UNKNOWN)).astype(np.uint8)
    prior = q.reshape(-1, 3).astype(np.float64)
    if blank is not None:
        flat = blank.reshape(-1)
        unseen = ~seen.reshape(-1)
        first = unseen & (vis.reshape(-1) == VISIBLE)
        if config.far_after_frames > 0:
            prior[first & (flat != 255) & (flat >= config.far_after_frames)] = config.hmm.stationary
        still = unseen & ~first
        hidden = still & (vis.reshape(-1) == HIDDEN)
        counted = still & ~hidden & no_reading & (flat < 254)
        flat[hidden] = 255
        flat[counted] += 1
    predicted = prior @ config.hmm.transition_matrix
    new = predicted * np.stack([like_occ, like_occ, like_emp], axis=1)
    new = np.maximum(new, config.floor)
    new /= new.sum(axis=1, keepdims=True)
    state = np.array([STATIC, MOVING, EMPTY], dtype=np.uint8)[np.argmax(new, axis=1)]
    if seen is not None:
        seen |= vis == VISIBLE
        keep = ~seen.ravel()
        new[keep] = q.reshape(-1, 3)[keep]
        state[keep] = previous_state.ravel()[keep]
    return new.reshape(shape + (3,)), state.reshape(shape), vis, codes


def connected_components(moving, connectivity=26, min_cells=1):
    """scipy.ndimage.label with the small components removed: the reference labelling."""
    rank = {6: 1, 18: 2, 26: 3}[connectivity]
    labels, n = ndimage.label(moving, structure=ndimage.generate_binary_structure(3, rank))
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    labels[sizes[labels] < min_cells] = 0
    return labels


def connected_components_stacked(moving, gap_cells, connectivity=26, min_cells=1):
    """The reference labelling with stacked components joined: per pair of scipy components, their
    cell bounding boxes by argwhere, (x, y) overlap >= half the smaller footprint and at most
    ``gap_cells`` between their height ranges; joined pairs relabelled until none is left, then
    the small ones removed."""
    rank = {6: 1, 18: 2, 26: 3}[connectivity]
    labels, n = ndimage.label(moving, structure=ndimage.generate_binary_structure(3, rank))
    boxes = {}
    for i in range(1, n + 1):
        cells = np.argwhere(labels == i)
        boxes[i] = (cells.min(0), cells.max(0) + 1)
    joined = []
    for i in range(1, n + 1):
        for j in range(i + 1, n + 1):
            (lo_i, hi_i), (lo_j, hi_j) = boxes[i], boxes[j]
            dx = max(0, min(hi_i[0], hi_j[0]) - max(lo_i[0], lo_j[0]))
            dy = max(0, min(hi_i[1], hi_j[1]) - max(lo_i[1], lo_j[1]))
            smaller = min((hi_i[0] - lo_i[0]) * (hi_i[1] - lo_i[1]), (hi_j[0] - lo_j[0]) * (hi_j[1] - lo_j[1]))
            gap = max(lo_i[2], lo_j[2]) - min(hi_i[2], hi_j[2])
            if 2 * dx * dy >= smaller and gap <= gap_cells:
                joined.append((i, j))
    return _relabel_joined(labels, n, joined, min_cells)


def _relabel_joined(labels, n, joined, min_cells):
    """Give each group of joined components the smallest label of the group, by repeated sweeps."""
    group = list(range(n + 1))
    changed = True
    while changed:
        changed = False
        for i, j in joined:
            low = min(group[i], group[j])
            if group[i] != low or group[j] != low:
                group[i] = group[j] = low
                changed = True
    out = np.zeros_like(labels)
    for i in range(1, n + 1):
        out[labels == i] = group[i]
    sizes = np.bincount(out.ravel(), minlength=n + 1)
    out[sizes[out] < min_cells] = 0
    return out


def label_image(camera, depth, box, volume, offset, stride=1, outside=0):
    """Per-pixel loop: back-project each pixel (every ``stride``-th row and column), look its cell up in the label volume."""
    out = np.full(camera.shape, outside, dtype=np.int32)
    height, width = camera.shape
    for v in range(0, height, stride):
        for u in range(0, width, stride):
            d = float(depth[v, u])
            if d <= 0:
                continue
            point = camera.backproject(np.array([u, v], dtype=float), d)
            cell = np.floor((point - np.asarray(box.min_m)) / box.resolution_m).astype(int) - np.asarray(offset)
            if np.all(cell >= 0) and np.all(cell < volume.shape):
                out[v, u] = volume[tuple(cell)]
    return out


def anneal_beta(log_weights, survival=0.5, n_iter=60):
    """Twin of filters.anneal_beta: the same bisection on NumPy's weights."""
    lw = np.asarray(log_weights, dtype=float)
    finite = lw[np.isfinite(lw)]
    if finite.size == 0 or finite.max() == finite.min():
        return 1.0

    def rate(beta):
        w = np.where(np.isfinite(lw), np.exp(beta * (np.where(np.isfinite(lw), lw, 0.0) - finite.max())), 0.0)
        w = w / w.sum()
        return 1.0 / (w.size * np.square(w).sum())

    if rate(0.0) <= survival:
        return 0.0
    lo, hi = 0.0, 1.0 / (finite.max() - finite.min())
    while rate(hi) > survival and hi < 1e12:
        lo, hi = hi, 4.0 * hi
    for _ in range(n_iter):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if rate(mid) > survival else (lo, mid)
    return 0.5 * (lo + hi)


def hold_moving(q, state, box, centres, radii, floor, moving, static, empty):
    """Twin of OccupancyGrid.hold_moving on arrays q (nx, ny, nz, 3) and state (nx, ny, nz), in place."""
    res, shape = box.resolution_m, np.array(box.shape)
    cells = []
    for centre, radius in zip(np.asarray(centres, float).reshape(-1, 3), np.asarray(radii, float).reshape(-1)):
        reach = radius + 0.5 * res
        lo = np.maximum(np.floor((centre - reach - box.min_m) / res).astype(int), 0)
        hi = np.minimum(np.floor((centre + reach - box.min_m) / res).astype(int) + 1, shape)
        if np.any(hi <= lo):
            continue
        grid = np.stack(np.meshgrid(*[np.arange(a, b) for a, b in zip(lo, hi)], indexing="ij"), axis=-1).reshape(-1, 3)
        near = np.linalg.norm(box.cell_centres(grid) - centre, axis=1) <= reach
        cells.append(grid[near])
    if not cells:
        return 0
    cells = np.unique(np.concatenate(cells), axis=0)
    v = q[cells[:, 0], cells[:, 1], cells[:, 2]]
    held = (v[:, static] + v[:, moving] > v[:, empty]) & (v[:, moving] > v[:, static])
    cells, v = cells[held], v[held]
    changed = int(np.count_nonzero(v[:, static] > floor))
    v[:, moving] += v[:, static] - floor
    v[:, static] = floor
    q[cells[:, 0], cells[:, 1], cells[:, 2]] = v
    state[cells[:, 0], cells[:, 1], cells[:, 2]] = moving
    return changed
