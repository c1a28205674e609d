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

from ._validate import check_float_depth
from .camera import Camera
from .grid_kernels import (BLANK_HIDDEN, EMPTY, HIDDEN, MOVING, STATIC, UNKNOWN, VISIBLE, _hold_kernel, _update_kernel,
                           pack_cameras)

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

    def _sigma_m(self, depth_m) -> np.ndarray:
        """The sensor noise's standard deviation at ``depth_m`` (m), as the kernel computes it."""
        d = np.asarray(depth_m, dtype=np.float64)
        return self.noise_a_m + self.noise_b_per_m * (d - self.noise_z0_m) ** 2

    def error_m(self, depth_m) -> np.ndarray:
        """The depth error a reading at ``depth_m`` may have (m): ``noise_sigmas`` sigma plus half a
        quantisation step, the part of the kernel's band that is the sensor's, not the grid's."""
        d = np.asarray(depth_m, dtype=np.float64)
        return self.noise_sigmas * self._sigma_m(d) + 0.5 * self.quantisation_per_m * d * d

    def band_m(self, depth_m, resolution_m: float) -> np.ndarray:
        """How far (m of z-depth) from a reading at ``depth_m`` along the ray the cells take it as
        occupied: the kernel's occupied band ``tau`` and half the ramp after it (where f has fallen
        halfway to f_free). What a still surface's STATIC cells span on each side of it."""
        d = np.asarray(depth_m, dtype=np.float64)
        sigma, step = self._sigma_m(d), self.quantisation_per_m * d * d
        tau = self.band_cells * resolution_m + self.noise_sigmas * sigma + 0.5 * step
        ramp = max(self.ramp_cells * resolution_m, 1e-6) + self.ramp_sigmas * sigma + step
        return tau + 0.5 * ramp

    def reach_m(self, depth_m, resolution_m: float) -> np.ndarray:
        """:meth:`band_m` plus the reading's own noise (``noise_sigmas`` sigma): how far from the true
        surface its occupied evidence may reach, towards and away from the camera."""
        return self.band_m(depth_m, resolution_m) + self.noise_sigmas * self._sigma_m(depth_m)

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
    def seen(self) -> np.ndarray:
        """``(nx, ny, nz)`` bool: the cells some camera has seen (VISIBLE) at least once; the others keep
        their initial distribution (and its MAP state)."""
        view = self._seen.view(np.bool_)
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
