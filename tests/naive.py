"""Naive twins of the numba kernels (STYLE: every kernel has one). Slow, obvious, NumPy or Python."""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage
from scipy.special import ndtri

from occlupose.body import PART_NAMES
from occlupose.camera import Intrinsics
from occlupose.grid import EMPTY, HIDDEN, MOVING, STATIC, UNKNOWN, VISIBLE
from occlupose.joints import JOINT_NAMES
from occlupose.sim.sensor_models import SensorModel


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
        xy = np.where(ok[:, None], points[:, :2] / np.where(ok, z, 1.0)[:, None], 0.0)
        ok &= np.sum(xy ** 2, axis=1) < camera.intrinsics.domain_radius ** 2  # a wide lens folds back beyond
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


# ---- the hypothesis renderer and sigma (occlupose.raycast, occlupose.hypotheses): in the world frame, per
# part, every ray of the grid (no culling), each surface's quadratic in the part's own frame


def _first_root(qa, qb, qc, valid):
    """Smallest root t > 1e-6 of qa t^2 + qb t + qc = 0 that satisfies ``valid(t)``; inf where none."""
    best = np.full(qa.shape, np.inf)
    disc = qb * qb - 4 * qa * qc
    ok = (disc >= 0) & (np.abs(qa) > 1e-15)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    for sign in (-1.0, 1.0):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (-qb + sign * sq) / (2 * qa)
        good = ok & (t > 1e-6) & valid(t)
        best = np.where(good & (t < best), t, best)
    return best


def naive_part(origin, dirs, a, b, r0, r1):
    """Ray parameter (per unit of camera z) of the first hit with one part, inf if none.

    origin : (3,) world; dirs : (M, 3) world directions with unit camera-z component.
    """
    best = np.full(len(dirs), np.inf)
    for centre, r in ((a, r0), (b, r1)):
        m = origin - centre
        best = np.minimum(best, _first_root((dirs * dirs).sum(1), 2 * dirs @ m, np.full(len(dirs), m @ m - r * r),
                                            lambda t: np.ones(t.shape, bool)))
    length = np.linalg.norm(b - a)
    if length > 1e-9:
        e3 = (b - a) / length
        helper = np.eye(3)[np.argmin(np.abs(e3))]
        e1 = np.cross(e3, helper)
        e1 /= np.linalg.norm(e1)
        frame = np.stack([e1, np.cross(e3, e1), e3])  # rows: local axes
        o, d = frame @ (origin - a), dirs @ frame.T
        k = (r1 - r0) / length
        rz = r0 + k * o[2]  # (ox + t dx)^2 + (oy + t dy)^2 = (r0 + k (oz + t dz))^2
        qa = d[:, 0] ** 2 + d[:, 1] ** 2 - (k * d[:, 2]) ** 2
        qb = 2 * (o[0] * d[:, 0] + o[1] * d[:, 1] - k * rz * d[:, 2])
        qc = np.full(len(d), o[0] ** 2 + o[1] ** 2 - rz ** 2)
        best = np.minimum(best, _first_root(qa, qb, qc, lambda t: (o[2] + t * d[:, 2] >= 0) & (o[2] + t * d[:, 2] <= length)))
    return best


def naive_render(camera, stride, segments, radii, active=None):
    """z-buffer of every active part over the grid of pixels sampled every ``stride``; 0 = no part."""
    rays = camera.ray_map[::stride, ::stride].astype(np.float64)
    shape = rays.shape[:2]
    rays = np.concatenate([rays.reshape(-1, 2), np.ones((rays.shape[0] * rays.shape[1], 1))], axis=1)
    dirs = rays @ camera.T_world_camera[:3, :3].T
    origin = camera.T_world_camera[:3, 3]
    zbuf = np.full(len(dirs), np.inf)
    for p in range(len(segments)):
        if active is None or active[p]:
            zbuf = np.minimum(zbuf, naive_part(origin, dirs, segments[p, 0], segments[p, 1], radii[p, 0], radii[p, 1]))
    return np.where(np.isfinite(zbuf), zbuf, 0.0).reshape(shape)


def naive_sigma(rendered, depth_m, mask, stride, D_m=0.10, f_mismatch=1.0):
    """The written-out observation function on the sampled grid."""
    d_r = depth_m[::stride, ::stride].astype(np.float64)
    observed = mask[::stride, ::stride] & (d_r > 0)
    drawn = rendered > 0
    f = np.zeros(rendered.shape)
    both = drawn & observed
    f[both] = np.minimum(np.abs(rendered[both] - d_r[both]) / D_m, 1.0)
    f[drawn ^ observed] = f_mismatch
    return float((f ** 2).sum())


# ---- forward kinematics (occlupose.body): explicit rotation matrices, one pose at a time

def rx(a):
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def ry(a):
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def rz(a):
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def naive_fk(p, shape):
    """(segments (10, 2, 3), joints (15, 3)) of one pose, written from the module docstring."""
    joints, seg = {}, {}
    r_torso = rz(p[3]) @ ry(p[4]) @ rx(p[5])
    pelvis = p[:3]
    neck = pelvis + r_torso @ [0, 0, shape.torso.length_m]
    joints["neck"], joints["torso"] = neck, (neck + pelvis) / 2
    seg["torso"] = (pelvis, neck - shape.torso.distal_radius_m * r_torso[:, 2])  # its cap tops out at the neck
    r_head = r_torso @ rz(p[6]) @ ry(p[7]) @ rx(p[8])
    base = shape.neck_length_m
    # the head's axis is inset by its radii so its caps span head.length_m, chin to crown
    start, end = base + shape.head.proximal_radius_m, base + shape.head.length_m - shape.head.distal_radius_m
    seg["head"] = (neck + r_head @ [0, 0, start], neck + r_head @ [0, 0, end])
    joints["head"] = neck + r_head @ [0, 0, base + shape.head.length_m / 2]
    for side, s in (("left", 1), ("right", -1)):
        d = 9 if side == "left" else 13
        shoulder = neck + r_torso @ [0, s * shape.shoulder_half_width_m, 0]
        r_upper = r_torso @ ry(-p[d]) @ rx(s * p[d + 1]) @ rz(-s * p[d + 2])
        elbow = shoulder + r_upper @ [0, 0, -shape.upper_arm.length_m]
        wrist = elbow + r_upper @ ry(-p[d + 3]) @ [0, 0, -shape.forearm.length_m]
        joints.update({f"{side}_shoulder": shoulder, f"{side}_elbow": elbow, f"{side}_hand": wrist})
        seg[f"{side}_upper_arm"], seg[f"{side}_forearm"] = (shoulder, elbow), (elbow, wrist)
        d = 17 if side == "left" else 21
        hip = pelvis + r_torso @ [0, s * shape.hip_half_width_m, 0]
        r_thigh = r_torso @ ry(-p[d]) @ rx(s * p[d + 1]) @ rz(-s * p[d + 2])
        knee = hip + r_thigh @ [0, 0, -shape.thigh.length_m]
        ankle = knee + r_thigh @ ry(p[d + 3]) @ [0, 0, -shape.shin.length_m]
        joints.update({f"{side}_hip": hip, f"{side}_knee": knee, f"{side}_foot": ankle})
        seg[f"{side}_thigh"], seg[f"{side}_shin"] = (hip, knee), (knee, ankle)
    return np.array([seg[n] for n in PART_NAMES]), np.array([joints[n] for n in JOINT_NAMES])


# ---- the depth-sensor model (occlupose.sim.sensor)


def rays(k: Intrinsics) -> np.ndarray:
    """(H, W, 3) camera rays (x/z, y/z, 1) of the pixel centres."""
    v, u = np.mgrid[0 : k.height, 0 : k.width].astype(np.float64)
    return np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=-1)




def naive_deviates(raw: np.ndarray) -> np.ndarray:
    """Three 21-bit uniforms per 64-bit word; the first four become normals by inverse-CDF table."""
    fields = [(raw[j // 3] >> np.uint64(21 * (j % 3))) & np.uint64(2**21 - 1) for j in range(6)]
    uniforms = [(f.astype(np.float64) + 0.5) / 2**21 for f in fields]
    points = (np.arange(2**14) + 0.5) / 2**14
    normals = [np.interp(u, points, ndtri(points)) for u in uniforms[:4]]
    return np.stack(normals + uniforms[4:])


def naive_theta_from_depth(depth: np.ndarray, k: Intrinsics, jump_fraction: float) -> np.ndarray:
    d = depth.astype(np.float64)
    r = rays(k)
    points = r * d[..., None]
    tangents = []
    for axis, default in ((1, np.array([1.0 / k.fx, 0, 0])), (0, np.array([0, 1.0 / k.fy, 0]))):
        fwd, bwd = np.zeros_like(d), np.zeros_like(d)
        p_fwd, p_bwd = np.zeros_like(points), np.zeros_like(points)
        ahead, behind = [slice(None)] * 2, [slice(None)] * 2
        ahead[axis], behind[axis] = slice(1, None), slice(None, -1)
        fwd[tuple(behind)], p_fwd[tuple(behind)] = d[tuple(ahead)], points[tuple(ahead)]
        bwd[tuple(ahead)], p_bwd[tuple(ahead)] = d[tuple(behind)], points[tuple(behind)]
        jump_f, jump_b = np.abs(fwd - d), np.abs(bwd - d)
        ok_f = (fwd > 0) & (jump_f <= jump_fraction * np.minimum(fwd, d))
        ok_b = (bwd > 0) & (jump_b <= jump_fraction * np.minimum(bwd, d))
        use_f = ok_f & (~ok_b | (jump_f <= jump_b))
        use_b = ok_b & ~use_f
        t = d[..., None] * default
        t[use_f] = (p_fwd - points)[use_f]
        t[use_b] = (points - p_bwd)[use_b]
        tangents.append(t)
    n = np.cross(tangents[0], tangents[1])
    return naive_theta_from_normals(depth, n, k)


def naive_theta_from_normals(depth: np.ndarray, normals: np.ndarray, k: Intrinsics) -> np.ndarray:
    r = rays(k)
    norms = np.linalg.norm(normals, axis=-1) * np.linalg.norm(r, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(norms > 0, np.abs(np.sum(normals * r, axis=-1)) / norms, 1.0)
    theta = np.arccos(np.clip(c, 0.0, 1.0))
    return np.where(depth > 0, theta, 0.0)


def naive_lateral(depth, theta, n_u, n_v, model: SensorModel):
    h, w = depth.shape
    sigma = model.lateral_sigma_px(theta)
    v, u = np.mgrid[0:h, 0:w]
    su = np.clip(np.floor(u + sigma * n_u.astype(np.float64) + 0.5), 0, w - 1).astype(int)
    sv = np.clip(np.floor(v + sigma * n_v.astype(np.float64) + 0.5), 0, h - 1).astype(int)
    return depth[sv, su], theta[sv, su]


def naive_edges(depth: np.ndarray, radius: int, jump_fraction: float):
    h, w = depth.shape
    edge, partner = np.zeros((h, w), dtype=bool), np.zeros((h, w))
    for v in range(h):
        for u in range(w):
            z = float(depth[v, u])
            if z <= 0:
                continue
            window = depth[max(v - radius, 0) : v + radius + 1, max(u - radius, 0) : u + radius + 1].astype(np.float64).ravel()
            jumps = np.abs(window - z)
            jumping = (window > 0) & (jumps > jump_fraction * np.minimum(window, z))
            edge[v, u] = (window <= 0).any() or jumping.any()
            if jumping.any():
                partner[v, u] = window[jumping][np.argmax(jumps[jumping])]
    return edge, partner


def naive_shadow(depth: np.ndarray, f_baseline: float, tolerance_m: float, supersample: int) -> np.ndarray:
    """Brute force: is the projector cell at my centre covered by a nearer pixel's one-pixel footprint?"""
    shadow = np.zeros(depth.shape, dtype=bool)
    s = supersample
    for v in range(depth.shape[0]):
        z = depth[v].astype(np.float64)
        u = np.arange(z.size)[z > 0]
        z = z[z > 0]
        up = u - f_baseline / z
        centre_cell = np.floor(up * s + 0.5)
        first, last = np.ceil((up - 0.5) * s), np.ceil((up + 0.5) * s) - 1
        covered = (first[None, :] <= centre_cell[:, None]) & (centre_cell[:, None] <= last[None, :])
        nearer = z[None, :] < z[:, None] - tolerance_m
        shadow[v, u] = (covered & nearer).any(axis=1)
    return shadow


def naive_measure(depth, theta, edge, partner, shadow, n_z, n_d, u_edge, u_drop, model: SensorModel):
    z = depth.astype(np.float64)
    drop_p, fly_p = model.edges.dropout_prob, model.edges.flying_prob
    dropped = edge & (u_edge < drop_p)
    flying = edge & ~dropped & (partner > 0) & (u_edge < drop_p + fly_p)
    if fly_p > 0:
        z = np.where(flying, z + (u_edge - drop_p) / fly_p * (partner - z), z)
    z[dropped] = 0.0
    valid = z > 0
    z = np.where(valid, z + model.axial_sigma_m(np.where(valid, z, 1.0), theta) * n_z, 0.0)
    if model.disparity is not None:
        q = model.disparity
        with np.errstate(divide="ignore"):
            d = np.floor(q.offset - q.scale_m / z + q.sigma_d * n_d + 0.5)
            z = np.where((z > 0) & (q.offset - d > 0), q.scale_m / (q.offset - d), 0.0)
    z = np.maximum(z, 0.0)
    if model.storage_step_m > 0:
        z = np.floor(z / model.storage_step_m + 0.5) * model.storage_step_m
    lost = shadow | (u_drop < model.dropout.probability(theta)) | (z < model.near_m) | (z > model.far_m)
    return np.where(lost, 0.0, z)


def naive_apply_sensor(depth, model: SensorModel, rng, normals=None):
    k = model.intrinsics
    raw = rng.bit_generator.random_raw(2 * depth.size).reshape((2,) + depth.shape)
    n_u, n_v, n_z, n_d, u_edge, u_drop = naive_deviates(raw)
    if normals is None:
        theta = naive_theta_from_depth(depth, k, model.edges.jump_fraction)
    else:
        theta = naive_theta_from_normals(depth, normals, k)
    depth_j, theta_j = naive_lateral(depth, theta.astype(np.float32), n_u, n_v, model)
    edge, partner = naive_edges(depth_j, model.edges.radius_px, model.edges.jump_fraction)
    shadow = np.zeros(depth.shape, dtype=bool)
    if model.shadow is not None:
        shadow = naive_shadow(depth_j, k.fx * model.shadow.baseline_m, model.shadow.tolerance_m, model.shadow.supersample)
    return naive_measure(depth_j, theta_j, edge, partner, shadow, n_z, n_d, u_edge, u_drop, model)


# ---- the simulator's ray caster (occlupose.sim.render): its culling against none


def render_every_pixel(camera, prims):
    """The simulator's ray caster (occlupose.sim.render) without its culling: every primitive tested at every pixel."""
    from occlupose.sim.render import RenderResult, _render_kernel

    h, w = camera.shape
    depth, ids, normals = np.empty((h, w), np.float32), np.empty((h, w), np.int32), np.empty((h, w, 3), np.float32)
    full = lambda n: np.tile(np.array([[0, w - 1, 0, h - 1]], dtype=np.int64), (n, 1))
    _render_kernel(camera.ray_map, np.asarray(camera.T_world_camera), prims.room, prims.boxes, prims.box_ids, full(len(prims.boxes)),
                   prims.capsules, prims.capsule_ids, full(len(prims.capsules)), prims.ellipsoids, prims.ellipsoid_ids,
                   full(len(prims.ellipsoids)), depth, ids, normals)
    return RenderResult(depth, ids, normals)
