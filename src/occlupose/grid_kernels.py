"""Stage 1's compiled update (paper III-A): one forward step of every cell's HMM with its
observation and visibility, and the hold on a tracked body's cells; behind the validating front
:class:`occlupose.grid.OccupancyGrid`, which documents the model. The cell states and visibility codes
are defined here, where the kernels use them, and exported by :mod:`occlupose.grid`.
"""

from __future__ import annotations

import numpy as np

from ._jit import njit_parallel, njit_serial, prange

__all__ = ["STATIC", "MOVING", "EMPTY", "UNKNOWN", "VISIBLE", "HIDDEN", "BLANK_HIDDEN", "pack_cameras"]

#: Cell states, in the order of the posterior's last axis (paper: O, M, E).
STATIC, MOVING, EMPTY = 0, 1, 2
#: Per-cell visibility codes.
UNKNOWN, VISIBLE, HIDDEN = 0, 1, 2
#: ``blank`` of a cell never seen that a measured surface has hidden (see GridConfig.far_after_frames).
BLANK_HIDDEN = 255


def pack_cameras(cameras) -> np.ndarray:
    """``(n_cameras, 25)`` float64 rows: R_camera_world (9), t (3), fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6
    (OpenCV's rational model; Brown-Conrady's has k4 = k5 = k6 = 0) and the squared normalised radius beyond
    which the lens model folds back (``Intrinsics.domain_radius`` squared; inf for Brown-Conrady)."""
    rows = []
    for camera in cameras:
        k = camera.intrinsics
        t_cw = camera.T_camera_world
        distortion = tuple(k.distortion) + (0.0,) * (8 - len(k.distortion))
        rows.append(np.concatenate([t_cw[:3, :3].ravel(), t_cw[:3, 3], [k.fx, k.fy, k.cx, k.cy], distortion,
                                    [k.domain_radius ** 2]]))
    return np.array(rows, dtype=np.float64).reshape(len(rows), 25)


@njit_parallel
def _update_kernel(q, state, seen, blank, vis_cam, vis, origin, res, cams, sizes, depths, trans, obs, floor, m_stats,
                   blank_frames, far_prior):
    """One forward step of every cell's HMM; see the module docstring. Also fills ``m_stats``.

    q : (nx, ny, nz, 3) float32, updated in place; state, vis : (nx, ny, nz) uint8;
    vis_cam : (n_cam, nx, ny, nz) uint8; cams : (n_cam, 25); sizes : (n_cam, 2) int64 (W, H);
    depths : (n_cam, H, W) float32 metres; trans : (3, 3); obs : (9,); m_stats : (nx, 5) int64
    (count of M cells, min y, max y, min z, max z) per x slab. ``blank`` (nx, ny, nz) uint8, for cells
    never seen: frames in which some camera's pixel of the cell read nothing (254 at most), or
    BLANK_HIDDEN once a measured surface was in front of it; a cell first seen after ``blank_frames``
    (> 0) such frames, never hidden, starts from ``far_prior`` instead of its prior.
    """
    nx, ny, nz = state.shape
    n_cam = cams.shape[0]
    f_occ, f_free, f_unk, band, ramp = obs[0], obs[1], obs[2], obs[3], obs[4]
    n_sig, na, nb, nz0 = obs[5], obs[6], obs[7], obs[8]
    a00, a02 = trans[0, 0], trans[0, 2]
    a10, a11, a12 = trans[1, 0], trans[1, 1], trans[1, 2]
    a21, a22 = trans[2, 1], trans[2, 2]
    distorted = np.zeros(n_cam, dtype=np.bool_)
    for c in range(n_cam):
        for k in range(16, 24):
            if cams[c, k] != 0.0:
                distorted[c] = True
    ramp_sig, quant = obs[9], obs[10]
    for ix in prange(nx):
        count, ymin, ymax, zmin, zmax = 0, ny, -1, nz, -1
        wx = origin[0] + (ix + 0.5) * res
        base = np.empty((n_cam, 3))
        for iy in range(ny):
            wy = origin[1] + (iy + 0.5) * res
            wz0 = origin[2] + 0.5 * res
            for c in range(n_cam):
                for r in range(3):
                    base[c, r] = cams[c, 3 * r] * wx + cams[c, 3 * r + 1] * wy + cams[c, 3 * r + 2] * wz0 + cams[c, 9 + r]
            for iz in range(nz):
                like_occ = 1.0
                like_emp = 1.0
                any_visible = False
                any_hidden = False
                any_blank = False
                for c in range(n_cam):
                    step = iz * res
                    x = base[c, 0] + cams[c, 2] * step
                    y = base[c, 1] + cams[c, 5] * step
                    z = base[c, 2] + cams[c, 8] * step
                    f = f_unk
                    code = UNKNOWN
                    if z > 1e-6:
                        inv_z = 1.0 / z
                        xn = x * inv_z
                        yn = y * inv_z
                        in_lens = True
                        if distorted[c]:
                            r2 = xn * xn + yn * yn
                            in_lens = r2 < cams[c, 24]  # beyond, a wide lens's model folds back into the image
                            radial = (1.0 + r2 * (cams[c, 16] + r2 * (cams[c, 17] + r2 * cams[c, 20]))) \
                                / (1.0 + r2 * (cams[c, 21] + r2 * (cams[c, 22] + r2 * cams[c, 23])))
                            xd = xn * radial + 2.0 * cams[c, 18] * xn * yn + cams[c, 19] * (r2 + 2.0 * xn * xn)
                            yd = yn * radial + cams[c, 18] * (r2 + 2.0 * yn * yn) + 2.0 * cams[c, 19] * xn * yn
                            xn = xd
                            yn = yd
                        u = cams[c, 12] * xn + cams[c, 14] + 0.5
                        v = cams[c, 13] * yn + cams[c, 15] + 0.5
                        if in_lens and u >= 0.0 and v >= 0.0 and u < sizes[c, 0] and v < sizes[c, 1]:
                            d = depths[c, int(v), int(u)]
                            any_blank = any_blank or d <= 0.0
                            if d > 0.0:
                                eps = d - z
                                sigma = na + nb * (d - nz0) * (d - nz0)
                                step = quant * d * d
                                tau = band + n_sig * sigma + 0.5 * step
                                ramp_d = ramp + ramp_sig * sigma + step
                                inv_ramp = 1.0 / ramp_d
                                if eps > tau:
                                    code = VISIBLE
                                    f = f_free if eps >= tau + ramp_d else f_occ + (f_free - f_occ) * (eps - tau) * inv_ramp
                                elif eps >= -tau:
                                    code = VISIBLE
                                    f = f_occ
                                else:
                                    code = HIDDEN
                                    f = f_unk if eps <= -tau - ramp_d else f_occ + (f_unk - f_occ) * (-eps - tau) * inv_ramp
                    vis_cam[c, ix, iy, iz] = code
                    any_visible = any_visible or code == VISIBLE
                    any_hidden = any_hidden or code == HIDDEN
                    like_occ *= f
                    like_emp *= 1.0 - f
                if n_cam > 1:
                    vis[ix, iy, iz] = VISIBLE if any_visible else (HIDDEN if any_hidden else UNKNOWN)
                po = q[ix, iy, iz, 0]
                pm = q[ix, iy, iz, 1]
                pe = q[ix, iy, iz, 2]
                if seen[ix, iy, iz] == 0:
                    b = blank[ix, iy, iz]
                    if not any_visible:  # never observed yet: keep the prior (there is nothing to forget)
                        if any_hidden:
                            blank[ix, iy, iz] = BLANK_HIDDEN
                        elif any_blank and b < BLANK_HIDDEN - 1:
                            blank[ix, iy, iz] = b + 1
                        continue
                    seen[ix, iy, iz] = 1
                    if blank_frames > 0 and b != BLANK_HIDDEN and b >= blank_frames:
                        po, pm, pe = far_prior[0], far_prior[1], far_prior[2]  # its rays read nothing: far space
                no = max((po * a00 + pm * a10) * like_occ, floor)
                nm = max((pm * a11 + pe * a21) * like_occ, floor)
                ne = max((po * a02 + pm * a12 + pe * a22) * like_emp, floor)
                norm = 1.0 / (no + nm + ne)
                q[ix, iy, iz, 0] = no * norm
                q[ix, iy, iz, 1] = nm * norm
                q[ix, iy, iz, 2] = ne * norm
                if nm > no and nm >= ne:
                    state[ix, iy, iz] = MOVING
                    count += 1
                    ymin = min(ymin, iy)
                    ymax = max(ymax, iy)
                    zmin = min(zmin, iz)
                    zmax = max(zmax, iz)
                elif no >= ne:
                    state[ix, iy, iz] = STATIC
                else:
                    state[ix, iy, iz] = EMPTY
        m_stats[ix, 0] = count
        m_stats[ix, 1] = ymin
        m_stats[ix, 2] = ymax
        m_stats[ix, 3] = zmin
        m_stats[ix, 4] = zmax


@njit_serial
def _hold_kernel(q, state, origin, res, centres, radii, floor):
    """OccupancyGrid.hold_moving: cells within ``radius + res/2`` of a centre (cell centres)."""
    nx, ny, nz = state.shape
    changed = 0
    fl = q.dtype.type(floor)  # compare and store in q's precision, so a second visit changes nothing
    for s in range(centres.shape[0]):
        reach = radii[s] + 0.5 * res
        lo = np.empty(3, dtype=np.int64)
        hi = np.empty(3, dtype=np.int64)
        for a, n in ((0, nx), (1, ny), (2, nz)):
            lo[a] = max(int(np.floor((centres[s, a] - reach - origin[a]) / res)), 0)
            hi[a] = min(int(np.floor((centres[s, a] + reach - origin[a]) / res)) + 1, n)
        for i in range(lo[0], hi[0]):
            dx = origin[0] + (i + 0.5) * res - centres[s, 0]
            for j in range(lo[1], hi[1]):
                dy = origin[1] + (j + 0.5) * res - centres[s, 1]
                for k in range(lo[2], hi[2]):
                    dz = origin[2] + (k + 0.5) * res - centres[s, 2]
                    if dx * dx + dy * dy + dz * dz > reach * reach:
                        continue
                    po, pm, pe = q[i, j, k, 0], q[i, j, k, 1], q[i, j, k, 2]
                    if po + pm > pe and pm > po:
                        if po > fl:
                            changed += 1
                        q[i, j, k, 1] = pm + (po - fl)
                        q[i, j, k, 0] = fl
                        state[i, j, k] = MOVING
    return changed
