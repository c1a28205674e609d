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


def grid_update(q, box, cameras, depths, config):
    """Dense NumPy forward step Q_t = Q_{t-1}^T A B_t for every cell; returns (q, state, vis, vis_per_camera)."""
    shape = box.shape
    centres = box.cell_centres(np.indices(shape).reshape(3, -1).T)
    n = centres.shape[0]
    like_occ, like_emp = np.ones(n), np.ones(n)
    codes = []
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
        idx, d = idx[reading], d[reading]
        f[idx], code[idx] = observation(d - z[idx], d, config.observation, box.resolution_m)
        like_occ *= f
        like_emp *= 1 - f
        codes.append(code.reshape(shape))
    predicted = q.reshape(-1, 3).astype(np.float64) @ config.hmm.transition_matrix
    new = predicted * np.stack([like_occ, like_occ, like_emp], axis=1)
    new = np.maximum(new, config.floor)
    new /= new.sum(axis=1, keepdims=True)
    state = np.array([STATIC, MOVING, EMPTY], dtype=np.uint8)[np.argmax(new, axis=1)]
    codes = np.stack(codes)
    vis = np.where((codes == VISIBLE).any(0), VISIBLE, np.where((codes == HIDDEN).any(0), HIDDEN, UNKNOWN)).astype(np.uint8)
    return new.reshape(shape + (3,)), state.reshape(shape), vis, codes


def connected_components(moving, connectivity=26, min_cells=1):
    """scipy.ndimage.label with the small components removed: the reference labelling."""
    rank = {6: 1, 18: 2, 26: 3}[connectivity]
    labels, n = ndimage.label(moving, structure=ndimage.generate_binary_structure(3, rank))
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    labels[sizes[labels] < min_cells] = 0
    return labels


def label_image(camera, depth, box, volume, offset):
    """Per-pixel loop: back-project each pixel, look its cell up in the label volume."""
    out = np.zeros(camera.shape, dtype=np.int32)
    height, width = camera.shape
    for v in range(height):
        for u in range(width):
            d = float(depth[v, u])
            if d <= 0:
                continue
            point = camera.backproject(np.array([u, v], dtype=float), d)
            cell = np.floor((point - np.asarray(box.min_m)) / box.resolution_m).astype(int) - np.asarray(offset)
            if np.all(cell >= 0) and np.all(cell < volume.shape):
                out[v, u] = volume[tuple(cell)]
    return out
