"""Stage 1 (paper III-A): a 3D occupancy grid whose cells are 3-state hidden Markov models.

Each cell holds the posterior ``Q_t = (p(O), p(M), p(E))`` over the states static-occupied (O),
moving-occupied (M) and empty (E). Per frame and camera the cell centre is projected into the depth
image, ``epsilon = d - l`` (measured depth minus the cell's depth, both along the optical axis) gives
the observation ``f(epsilon)``, and the normalised forward update ``Q_t = Q_{t-1}^T A B_t`` runs.
The same pass classifies each cell by MAP and records whether each camera sees it.

``f`` (the paper's missing Fig. 3) is documented in ``docs/decisions.md``:

* ``|epsilon| <= tau``: the measured surface lies in the cell, ``f = f_occupied``;
* ``epsilon > tau + ramp``: the ray passes through the cell to a farther surface, ``f = f_free``;
* ``epsilon < -tau - ramp`` (the cell is behind the surface), no reading, or outside the image:
  ``f = f_unknown`` (0.5, uninformative);
* linear ramps between, so ``f`` is continuous.

``tau = band_cells * resolution + noise_sigmas * sigma_z(d)`` with the Kinect axial noise of
Nguyen et al. (2012), ``sigma_z(d) = a + b (d - z0)^2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._jit import njit_parallel, njit_serial, prange
from ._validate import check_float_depth
from .camera import Camera

__all__ = [
    "GridBox",
    "HMMParams",
    "ObservationParams",
    "GridConfig",
    "OccupancyGrid",
    "STATIC",
    "MOVING",
    "EMPTY",
    "UNKNOWN",
    "VISIBLE",
    "HIDDEN",
]

#: Cell states, in the order of the posterior's last axis (paper: O, M, E).
STATIC, MOVING, EMPTY = 0, 1, 2
#: Per-cell visibility codes.
UNKNOWN, VISIBLE, HIDDEN = 0, 1, 2
#: ``blank`` of a cell never seen that a measured surface has hidden (see GridConfig.far_after_frames).
BLANK_HIDDEN = 255


def _vector3(value, what: str) -> tuple[float, float, float]:
    array = np.asarray(value, dtype=np.float64) if not isinstance(value, str) else None
    if array is None or array.shape != (3,) or not np.all(np.isfinite(array)):
        raise ValueError(f"Expected {what} as 3 finite numbers (x, y, z metres), got {value!r}")
    return tuple(float(v) for v in array)


@dataclass(frozen=True)
class GridBox:
    """An axis-aligned box in the world frame cut into cubic cells of ``resolution_m``."""

    min_m: tuple[float, float, float]
    max_m: tuple[float, float, float]
    resolution_m: float = 0.05

    def __post_init__(self):
        object.__setattr__(self, "min_m", _vector3(self.min_m, "grid min_m"))
        object.__setattr__(self, "max_m", _vector3(self.max_m, "grid max_m"))
        res = self.resolution_m
        if isinstance(res, bool) or not isinstance(res, (int, float)) or not np.isfinite(res) or not 0.001 <= res <= 10:
            raise ValueError(f"Expected resolution_m between 0.001 and 10 metres, got {res!r}")
        object.__setattr__(self, "resolution_m", float(res))
        if any(hi <= lo for lo, hi in zip(self.min_m, self.max_m)):
            raise ValueError(f"Expected grid max_m > min_m on every axis, got min_m {self.min_m} and max_m {self.max_m}")
        cells = int(np.prod(self.shape, dtype=np.int64))
        if cells > 200_000_000:
            raise ValueError(f"Expected at most 200 million cells, got {cells} (box {self.min_m}..{self.max_m} at {res} m)")

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(nx, ny, nz)``: number of cells per axis (the box is rounded up to whole cells)."""
        extent = np.subtract(self.max_m, self.min_m) / self.resolution_m
        return tuple(int(n) for n in np.maximum(1, np.ceil(extent - 1e-9)))

    @property
    def n_cells(self) -> int:
        return int(np.prod(self.shape))

    def cell_centres(self, index) -> np.ndarray:
        """Integer cell indices ``(..., 3)`` to world coordinates of their centres ``(..., 3)``."""
        return np.asarray(self.min_m) + (np.asarray(index, dtype=np.float64) + 0.5) * self.resolution_m

    def index_of(self, points_world) -> np.ndarray:
        """World points ``(..., 3)`` to cell indices ``(..., 3)`` int64; -1 on every axis when outside."""
        index = np.floor((np.asarray(points_world, dtype=np.float64) - self.min_m) / self.resolution_m)
        inside = np.all((index >= 0) & (index < self.shape), axis=-1)
        index = np.where(inside[..., None], index, -1)
        return index.astype(np.int64)


@dataclass(frozen=True)
class HMMParams:
    """Transition probabilities of paper III-A (Fig. 4), with the paper's values (section IV).

    ``alpha``: O -> E, ``beta``: E -> M, ``gamma``: M -> E, ``psi``: M -> O.
    """

    alpha: float = 0.01
    beta: float = 0.1
    gamma: float = 0.4
    psi: float = math.exp(-38.0)

    def __post_init__(self):
        for name in ("alpha", "beta", "gamma", "psi"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 < value < 1.0:
                raise ValueError(f"Expected {name} a probability strictly between 0 and 1, got {value!r}")
        if self.gamma + self.psi >= 1.0:
            raise ValueError(f"Expected gamma + psi < 1 (row M of A), got {self.gamma + self.psi}")

    @property
    def transition_matrix(self) -> np.ndarray:
        """``A[i, j] = p(c_t = j | c_{t-1} = i)`` over (O, M, E); each row sums to 1."""
        a, b, g, p = self.alpha, self.beta, self.gamma, self.psi
        return np.array([[1.0 - a, 0.0, a], [p, 1.0 - g - p, g], [0.0, b, 1.0 - b]])

    @property
    def stationary(self) -> np.ndarray:
        """The stationary distribution of A over (O, M, E): where a cell goes with no evidence at all."""
        values, vectors = np.linalg.eig(self.transition_matrix.T)
        pi = np.abs(np.real(vectors[:, np.argmin(np.abs(values - 1.0))]))
        return pi / pi.sum()


@dataclass(frozen=True)
class ObservationParams:
    """The observation function ``f(epsilon)`` (our reading of the paper's Fig. 3)."""

    f_occupied: float = 0.95
    f_free: float = 0.05
    f_unknown: float = 0.5
    band_cells: float = 0.75
    ramp_cells: float = 0.5
    noise_sigmas: float = 2.0
    noise_a_m: float = 0.0012
    noise_b_per_m: float = 0.0019
    noise_z0_m: float = 0.4
    ramp_sigmas: float = 3.0
    quantisation_per_m: float = 2.85e-3

    def __post_init__(self):
        for name in ("f_occupied", "f_free", "f_unknown"):
            value = getattr(self, name)
            if not 0.0 < value < 1.0:
                raise ValueError(f"Expected {name} strictly between 0 and 1, got {value!r}")
        if not self.f_free < self.f_unknown < self.f_occupied:
            raise ValueError(
                "Expected f_free < f_unknown < f_occupied, got "
                f"{self.f_free}, {self.f_unknown}, {self.f_occupied}"
            )
        for name in ("band_cells", "ramp_cells", "noise_sigmas", "noise_a_m", "noise_b_per_m", "noise_z0_m", "ramp_sigmas",
                     "quantisation_per_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"Expected {name} >= 0, got {getattr(self, name)!r}")

    def as_array(self, resolution_m: float) -> np.ndarray:
        """Packed for the kernel: f_occ, f_free, f_unk, band (m), ramp (m), sigmas, a, b, z0, ramp sigmas, quantisation."""
        return np.array(
            [self.f_occupied, self.f_free, self.f_unknown, self.band_cells * resolution_m,
             max(self.ramp_cells * resolution_m, 1e-6), self.noise_sigmas, self.noise_a_m,
             self.noise_b_per_m, self.noise_z0_m, self.ramp_sigmas, self.quantisation_per_m],
            dtype=np.float64,
        )


@dataclass(frozen=True)
class GridConfig:
    """Everything stage 1 needs besides the box and the cameras.

    ``floor`` keeps every probability above a tiny value so that hours of frames never produce
    denormals or zeros (both are slow, and zero would make a state unreachable).

    ``far_after_frames``: a cell that no camera has seen yet keeps ``initial`` (anything occupied when
    first seen is then STATIC: the background needs no learning), except a cell whose pixel read
    nothing in at least this many frames before it was first seen, and that no measured surface ever
    hid: nothing was within the sensor's range along its ray, so it starts from where the paper's
    update takes a never-observed cell, the stationary mix of A (E 0.8, M 0.2), and a person walking
    into it is MOVING at once (docs/decisions.md, "Never-seen space"). 0 turns this off.
    """

    hmm: HMMParams = field(default_factory=HMMParams)
    observation: ObservationParams = field(default_factory=ObservationParams)
    floor: float = 1e-30
    initial: tuple[float, float, float] = (1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0)
    far_after_frames: int = 15

    def __post_init__(self):
        if not 0.0 < self.floor < 1e-6:
            raise ValueError(f"Expected floor between 0 and 1e-6, got {self.floor!r}")
        value = self.far_after_frames
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < BLANK_HIDDEN:
            raise ValueError(f"Expected far_after_frames an integer from 0 to {BLANK_HIDDEN - 1} (frames; 0: off), got {value!r}")
        initial = np.asarray(self.initial, dtype=np.float64)
        if initial.shape != (3,) or (initial < 0).any() or abs(initial.sum() - 1.0) > 1e-6:
            raise ValueError(f"Expected initial as 3 probabilities (O, M, E) summing to 1, got {self.initial!r}")


def pack_cameras(cameras) -> np.ndarray:
    """``(n_cameras, 21)`` float64 rows: R_camera_world (9), t (3), fx, fy, cx, cy, k1, k2, p1, p2, k3."""
    rows = []
    for camera in cameras:
        k = camera.intrinsics
        t_cw = camera.T_camera_world
        rows.append(np.concatenate([t_cw[:3, :3].ravel(), t_cw[:3, 3], [k.fx, k.fy, k.cx, k.cy], k.distortion]))
    return np.array(rows, dtype=np.float64).reshape(len(rows), 21)


@njit_parallel
def _update_kernel(q, state, seen, blank, vis_cam, vis, origin, res, cams, sizes, depths, trans, obs, floor, m_stats,
                   blank_frames, far_prior):
    """One forward step of every cell's HMM; see the module docstring. Also fills ``m_stats``.

    q : (nx, ny, nz, 3) float32, updated in place; state, vis : (nx, ny, nz) uint8;
    vis_cam : (n_cam, nx, ny, nz) uint8; cams : (n_cam, 21); sizes : (n_cam, 2) int64 (W, H);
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
        for k in range(16, 21):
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
                        if distorted[c]:
                            r2 = xn * xn + yn * yn
                            radial = 1.0 + r2 * (cams[c, 16] + r2 * (cams[c, 17] + r2 * cams[c, 20]))
                            xd = xn * radial + 2.0 * cams[c, 18] * xn * yn + cams[c, 19] * (r2 + 2.0 * xn * xn)
                            yd = yn * radial + cams[c, 18] * (r2 + 2.0 * yn * yn) + 2.0 * cams[c, 19] * xn * yn
                            xn = xd
                            yn = yd
                        u = cams[c, 12] * xn + cams[c, 14] + 0.5
                        v = cams[c, 13] * yn + cams[c, 15] + 0.5
                        if u >= 0.0 and v >= 0.0 and u < sizes[c, 0] and v < sizes[c, 1]:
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


class OccupancyGrid:
    """The occupancy grid of stage 1, observed by one or more fixed cameras.

    Parameters
    ----------
    box : GridBox
    cameras : sequence of Camera
        Every camera's depth image updates the grid (its likelihoods multiply).
    config : GridConfig
    """

    def __init__(self, box: GridBox, cameras, config: GridConfig = GridConfig()):
        cameras = list(cameras)
        if not cameras or not all(isinstance(c, Camera) for c in cameras):
            raise ValueError(f"Expected one or more Camera objects, got {cameras!r}")
        if len({c.name for c in cameras}) != len(cameras):
            raise ValueError(f"Expected distinct camera names, got {[c.name for c in cameras]}")
        self.box, self.cameras, self.config = box, cameras, config
        shape = box.shape
        self._q = np.empty(shape + (3,), dtype=np.float32)
        self._q[...] = np.asarray(config.initial, dtype=np.float32)
        self._seen = np.zeros(shape, dtype=np.uint8)  # 1 once any camera has seen the cell
        self._blank = np.zeros(shape, dtype=np.uint8)  # before that: frames read as nothing, or BLANK_HIDDEN
        self._state = np.full(shape, EMPTY, dtype=np.uint8)
        self._vis_cam = np.zeros((len(cameras),) + shape, dtype=np.uint8)
        # With one camera the combined visibility is that camera's: the kernel skips the copy.
        self._vis = self._vis_cam[0] if len(cameras) == 1 else np.zeros(shape, dtype=np.uint8)
        self._m_stats = np.zeros((shape[0], 5), dtype=np.int64)
        self._cams = pack_cameras(cameras)
        self._sizes = np.array([[c.intrinsics.width, c.intrinsics.height] for c in cameras], dtype=np.int64)
        h = max(c.intrinsics.height for c in cameras)
        w = max(c.intrinsics.width for c in cameras)
        self._depths = np.zeros((len(cameras), h, w), dtype=np.float32) if len(cameras) > 1 else None
        self._origin = np.asarray(box.min_m, dtype=np.float64)
        self._trans = config.hmm.transition_matrix
        self._far_prior = config.hmm.stationary
        self._obs = config.observation.as_array(box.resolution_m)
        self.frames_seen = 0

    def update(self, depth_m) -> None:
        """Run one HMM step of every cell from one depth image per camera (metres, 0 = no reading).

        ``depth_m`` is a mapping camera name -> ``(H, W)`` float array, or a list in camera order.
        """
        images = self._images_in_camera_order(depth_m)
        if len(images) == 1:
            depths = np.ascontiguousarray(images[0], dtype=np.float32)[None]
        else:
            depths = self._depths
            for c, (camera, image) in enumerate(zip(self.cameras, images)):
                h, w = camera.shape
                depths[c, :h, :w] = image
        _update_kernel(self._q, self._state, self._seen, self._blank, self._vis_cam, self._vis, self._origin, self.box.resolution_m,
                       self._cams, self._sizes, depths, self._trans, self._obs, self.config.floor, self._m_stats,
                       int(self.config.far_after_frames), self._far_prior)
        self.frames_seen += 1

    def _images_in_camera_order(self, depth_m) -> list[np.ndarray]:
        if isinstance(depth_m, dict):
            missing = [c.name for c in self.cameras if c.name not in depth_m]
            if missing:
                raise ValueError(f"Expected a depth image for every camera {[c.name for c in self.cameras]}, missing {missing}")
            depth_m = [depth_m[c.name] for c in self.cameras]
        elif isinstance(depth_m, np.ndarray) and len(self.cameras) == 1 and depth_m.ndim == 2:
            depth_m = [depth_m]
        depth_m = list(depth_m)
        if len(depth_m) != len(self.cameras):
            raise ValueError(f"Expected {len(self.cameras)} depth images, got {len(depth_m)}")
        images = []
        for camera, image in zip(self.cameras, depth_m):
            image = np.asarray(image)
            if image.shape != camera.shape:
                raise ValueError(f"Expected a depth image of shape {camera.shape} for camera {camera.name!r}, got {image.shape}")
            if not np.issubdtype(image.dtype, np.floating):
                raise ValueError(f"Expected depth in metres as a float array for camera {camera.name!r}, got dtype {image.dtype}")
            check_float_depth(image, f"depth of camera {camera.name!r}")
            images.append(image)
        return images

    def wake(self, cells: np.ndarray) -> int:
        """Stage 3 -> stage 1: the occupied cells of ``cells`` ((nx, ny, nz) bool) are MOVING from now on
        (their static mass moves to M), so stage 2 labels them; the tracker's search for still people
        does this for a person-shaped cluster of static cells. Returns the number of cells woken."""
        return self._move_mass(cells, STATIC, MOVING)

    def settle(self, cells: np.ndarray) -> int:
        """The inverse of :meth:`wake`: the occupied cells of ``cells`` ((nx, ny, nz) bool) are STATIC
        from now on (their moving mass moves to O); the tracker settles a woken cluster the body did
        not explain, so that its label goes at once instead of living on for psi's ~2.5 s (and taking
        in a person who walks into it). Returns the number of cells settled."""
        return self._move_mass(cells, MOVING, STATIC)

    def _move_mass(self, cells: np.ndarray, source: int, target: int) -> int:
        """Move the ``source`` state's mass of the occupied cells of ``cells`` to ``target`` (O or M)."""
        cells = np.asarray(cells)
        if cells.shape != self.box.shape or cells.dtype != bool:
            raise ValueError(f"Expected cells a bool array of shape {self.box.shape}, got {cells.dtype} {cells.shape}")
        q = self._q[cells]
        occupied = q[:, 0] + q[:, 1] > q[:, 2]
        fl = np.float32(self.config.floor)
        q[occupied, target] += q[occupied, source] - fl
        q[occupied, source] = fl
        self._q[cells] = q
        index = tuple(i[occupied] for i in np.nonzero(cells))
        self._state[index] = target
        return int(occupied.sum())

    def hold_moving(self, centres_m: np.ndarray, radii_m: np.ndarray) -> int:
        """Stage 3 -> stage 1 feedback: occupied cells inside the given spheres stay MOVING.

        A person the tracker explains (its body's spheres, ``centres_m : (K, 3)``, ``radii_m : (K,)``)
        would otherwise turn static after psi's ~2.5 s of keeping still. For each cell inside a
        sphere that is occupied (p(O) + p(M) > p(E)) and still more moving than static
        (p(M) > p(O)), the static mass moves to M. Cells that are already static (the couch the
        person sits on, a wall an arm of the model strays into) are left alone: holding them would
        turn background into "moving" cells, seed a phantom label, and a phantom tracked person
        would hold its own cells for ever. Returns the number of cells whose static mass moved
        (tests/naive.py holds the kernel's NumPy twin).
        """
        centres = np.ascontiguousarray(np.asarray(centres_m, dtype=np.float64).reshape(-1, 3))
        radii = np.ascontiguousarray(np.asarray(radii_m, dtype=np.float64).reshape(-1))
        if radii.shape[0] != centres.shape[0] or not (np.isfinite(centres).all() and np.isfinite(radii).all()):
            raise ValueError(f"Expected finite centres_m (K, 3) and radii_m (K,), got shapes {np.shape(centres_m)} and {np.shape(radii_m)}")
        return int(_hold_kernel(self._q, self._state, np.asarray(self.box.min_m), self.box.resolution_m, centres, radii,
                                self.config.floor))

    @property
    def posterior(self) -> np.ndarray:
        """``(nx, ny, nz, 3)`` float32 read-only view of ``p(O), p(M), p(E)`` per cell."""
        view = self._q.view()
        view.setflags(write=False)
        return view

    @property
    def state(self) -> np.ndarray:
        """``(nx, ny, nz)`` uint8 MAP state per cell: STATIC, MOVING or EMPTY (read-only view)."""
        view = self._state.view()
        view.setflags(write=False)
        return view

    @property
    def visibility(self) -> np.ndarray:
        """``(nx, ny, nz)`` uint8: VISIBLE if any camera sees the cell, else HIDDEN if any camera's
        measured surface is in front of it, else UNKNOWN (outside every image or no reading)."""
        view = self._vis.view()
        view.setflags(write=False)
        return view

    def visibility_of(self, camera_name: str) -> np.ndarray:
        """``(nx, ny, nz)`` uint8 visibility codes as seen by one camera."""
        names = [c.name for c in self.cameras]
        if camera_name not in names:
            raise ValueError(f"Expected a camera name among {names}, got {camera_name!r}")
        view = self._vis_cam[names.index(camera_name)].view()
        view.setflags(write=False)
        return view

    @property
    def moving_count(self) -> int:
        return int(self._m_stats[:, 0].sum())

    def moving_bounds(self) -> tuple[slice, slice, slice] | None:
        """The smallest index box holding every MOVING cell, or None when there is none."""
        stats = self._m_stats
        rows = np.flatnonzero(stats[:, 0] > 0)
        if rows.size == 0:
            return None
        sel = stats[rows]
        return (slice(int(rows[0]), int(rows[-1]) + 1), slice(int(sel[:, 1].min()), int(sel[:, 2].max()) + 1),
                slice(int(sel[:, 3].min()), int(sel[:, 4].max()) + 1))
