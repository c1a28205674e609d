"""Stage 2 (paper III-B): connected components of the moving cells, tracked by centre of mass.

Per frame:

1. the MOVING cells of the grid are labelled by 3D connected components (26-connectivity by
   default) on the smallest index box that holds them all: a union-find over the list of moving
   cells (a numba kernel; a few hundred cells in a box of a few hundred thousand, which a few
   noise cells far apart make wide), numbered as ``scipy.ndimage.label`` numbers them, in the
   raster order of each component's first cell; components with fewer than ``min_cells`` cells
   are dropped as noise;
2. each component's centre of mass and bounding box are computed in world metres;
3. :class:`LabelTracker` matches the components to the labels of the previous frames by nearest
   centre of mass under ``match_distance_m`` (one-to-one, closest pairs first), so IDs persist;
   unmatched components get new IDs; a label unmatched for more than ``max_missed_frames``
   frames is dropped;
4. :func:`label_image` back-projects every pixel of a camera's depth image into the grid and keeps
   it when its cell belongs to a label: the per-label depth images of the paper's Fig. 2(d).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._jit import njit_parallel, njit_serial, prange
from .camera import Camera
from .grid import MOVING, GridBox, OccupancyGrid

__all__ = ["LabellingParams", "Component", "Label", "LabelFrame", "LabelTracker", "Labeller",
           "find_components", "label_image"]

_STRUCTURES = {6: 1, 18: 2, 26: 3}


@dataclass(frozen=True)
class LabellingParams:
    """Parameters of stage 2. ``connectivity`` is 6, 18 or 26 (face, edge, corner neighbours)."""

    connectivity: int = 26
    min_cells: int = 20
    match_distance_m: float = 0.5
    max_missed_frames: int = 15
    #: Components stacked one above the other (vertical gap at most this, footprints overlapping by at
    #: least half of the smaller one's) are one label: a person cut in two by cells that cannot be
    #: moving (see docs/decisions.md, "Stacked components are one label"). 0 turns it off (the paper).
    stack_gap_m: float = 0.3

    def __post_init__(self):
        if self.connectivity not in _STRUCTURES:
            raise ValueError(f"Expected connectivity 6, 18 or 26, got {self.connectivity!r}")
        if not isinstance(self.min_cells, int) or self.min_cells < 1:
            raise ValueError(f"Expected min_cells an integer >= 1, got {self.min_cells!r}")
        if not self.match_distance_m > 0:
            raise ValueError(f"Expected match_distance_m > 0 (metres), got {self.match_distance_m!r}")
        if not isinstance(self.max_missed_frames, int) or self.max_missed_frames < 0:
            raise ValueError(f"Expected max_missed_frames an integer >= 0, got {self.max_missed_frames!r}")
        if isinstance(self.stack_gap_m, bool) or not isinstance(self.stack_gap_m, (int, float)) or not 0 <= self.stack_gap_m <= 2:
            raise ValueError(f"Expected stack_gap_m between 0 and 2 metres (0: off), got {self.stack_gap_m!r}")


@dataclass(frozen=True, eq=False)
class Component:
    """One connected component of MOVING cells in one frame (world metres)."""

    index: int  # its value in the component volume, 1..n
    n_cells: int
    centre_m: np.ndarray  # (3,)
    bbox_min_m: np.ndarray  # (3,) lower corner of the lowest cell
    bbox_max_m: np.ndarray  # (3,) upper corner of the highest cell


@dataclass(frozen=True, eq=False)
class Label:
    """A tracked label: a component with a persistent ``id``."""

    id: int
    n_cells: int
    centre_m: np.ndarray
    bbox_min_m: np.ndarray
    bbox_max_m: np.ndarray
    age_frames: int  # frames since the label was first seen


@dataclass(frozen=True, eq=False)
class LabelFrame:
    """Stage 2's output for one frame.

    ``volume`` holds, for the cells in the index box ``offset .. offset + volume.shape`` (the
    smallest one that holds every label's cells; empty when there is no label), the label ID (0 =
    no label); ``masks`` maps camera name to a ``(H, W)`` int32 image of label IDs.
    """

    labels: tuple[Label, ...]
    volume: np.ndarray
    offset: tuple[int, int, int]
    masks: dict = field(default_factory=dict)

    def mask(self, label_id: int, camera_name: str) -> np.ndarray:
        """``(H, W)`` bool: the pixels of ``camera_name`` that belong to label ``label_id``."""
        return self.masks[camera_name] == label_id


def _neighbour_offsets(connectivity: int) -> np.ndarray:
    """``(k, 3) int64``: the neighbours of a cell that come before it in raster (C) order, for
    ``connectivity`` 6, 18 or 26 (as ``ndimage.generate_binary_structure(3, rank)`` has them)."""
    rank = _STRUCTURES[connectivity]
    offsets = [(a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)
               if 0 < abs(a) + abs(b) + abs(c) <= rank and (a, b, c) < (0, 0, 0)]
    return np.array(offsets, dtype=np.int64)


@njit_serial
def _label_cells_kernel(cells, shape, offsets):
    """Connected components of the cells ``cells`` ((k,) int64 flat C-order indices into a volume of
    ``shape``, increasing): union-find over each cell's earlier neighbours (``offsets``), looked up
    in a dense index of the volume. Returns ``(k,) int32`` labels 1..n, numbered in the order of
    each component's first cell, and n."""
    k = cells.size
    na, nb, nc = shape[0], shape[1], shape[2]
    where = np.full(na * nb * nc, -1, dtype=np.int32)
    for i in range(k):
        where[cells[i]] = i
    parent = np.arange(k)
    for i in range(k):
        flat = cells[i]
        a, rest = flat // (nb * nc), flat % (nb * nc)
        b, c = rest // nc, rest % nc
        for o in range(offsets.shape[0]):
            a2, b2, c2 = a + offsets[o, 0], b + offsets[o, 1], c + offsets[o, 2]
            if a2 < 0 or b2 < 0 or c2 < 0 or a2 >= na or b2 >= nb or c2 >= nc:
                continue
            j = where[(a2 * nb + b2) * nc + c2]
            if j < 0:
                continue
            ri, rj = i, j  # union, roots found with path halving; the smaller index is the root
            while parent[ri] != ri:
                parent[ri] = parent[parent[ri]]
                ri = parent[ri]
            while parent[rj] != rj:
                parent[rj] = parent[parent[rj]]
                rj = parent[rj]
            if ri < rj:
                parent[rj] = ri
            elif rj < ri:
                parent[ri] = rj
    labels = np.zeros(k, dtype=np.int32)
    n = 0
    for i in range(k):  # roots are each component's first cell: number them in order
        r = i
        while parent[r] != r:
            r = parent[r]
        if r == i:
            n += 1
            labels[i] = n
        else:
            labels[i] = labels[r]
    return labels, n


def _boxes(coords: np.ndarray, labels: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per label 1..n, the cell index box ``lo`` (n, 3) and ``hi`` (n, 3) (exclusive), as ``find_objects``."""
    lo = np.full((n + 1, 3), np.iinfo(np.int64).max, dtype=np.int64)
    hi = np.full((n + 1, 3), -1, dtype=np.int64)
    np.minimum.at(lo, labels, coords)
    np.maximum.at(hi, labels, coords)
    return lo[1:], hi[1:] + 1


def find_components(moving: np.ndarray, box: GridBox, offset=(0, 0, 0), params: LabellingParams = LabellingParams()):
    """Label the connected components of a boolean cell volume.

    ``moving : (a, b, c) bool`` is the part of the grid starting at cell ``offset``. Returns the
    component volume ``(a, b, c) int32`` (components below ``min_cells`` removed, the others
    numbered 1..n) and the list of :class:`Component`.
    """
    volume, components, _, _ = _find_components(moving, box, offset, params)
    return volume, components


def _find_components(moving, box: GridBox, offset, params: LabellingParams):
    """:func:`find_components`, and the kept components' cell index boxes in ``moving``: ``lows``,
    ``highs`` (m, 3) int64, highs exclusive (empty when none is kept)."""
    none = np.empty((0, 3), dtype=np.int64)
    moving = np.asarray(moving, dtype=bool)
    cells = np.flatnonzero(moving).astype(np.int64)
    volume = np.zeros(moving.shape, dtype=np.int32)
    if cells.size == 0:
        return volume, [], none, none
    raw, n = _label_cells_kernel(cells, np.array(moving.shape, dtype=np.int64), _neighbour_offsets(params.connectivity))
    coords = np.stack(np.unravel_index(cells, moving.shape), axis=1)
    sizes = np.bincount(raw, minlength=n + 1)
    merged = np.arange(n + 1)  # raw component -> joined component
    if params.stack_gap_m > 0 and n > 1:
        merged = _merge_stacked(*_boxes(coords, raw, n), int(np.floor(params.stack_gap_m / box.resolution_m + 1e-9)))
        sizes = np.bincount(merged, weights=sizes).astype(np.int64)
    keep = sizes >= params.min_cells
    keep[0] = False
    remap = np.zeros(len(sizes), dtype=np.int32)
    remap[keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
    final = remap[merged][raw]  # both renumberings in one
    volume.ravel()[cells] = final
    if not keep.any():
        return volume, [], none, none
    kept = final > 0
    values, index = final[kept], coords[kept]
    m = int(keep.sum())
    counts = np.bincount(values, minlength=m + 1)[1:]
    res, origin = box.resolution_m, np.asarray(box.min_m)
    centres = np.stack([np.bincount(values, weights=index[:, a], minlength=m + 1)[1:] for a in range(3)], axis=1)
    centres = origin + (centres / counts[:, None] + np.asarray(offset) + 0.5) * res
    lows, highs = _boxes(index, values, m)
    components = []
    for i in range(m):
        low, high = lows[i] + offset, highs[i] + offset
        components.append(Component(i + 1, int(counts[i]), centres[i], origin + low * res, origin + high * res))
    return volume, components, lows, highs


def _merge_stacked(lo: np.ndarray, hi: np.ndarray, gap_cells: int) -> np.ndarray:
    """Join components that lie one above the other: their (x, y) bounding boxes overlapping by at
    least half the area of the smaller, and at most ``gap_cells`` empty cells between their height
    ranges (overlapping ranges count as no gap). ``lo``, ``hi``: (n, 3) the components' cell index
    boxes (hi exclusive). Returns ``(n + 1,)``: each component's joined number, 1..m (0 stays 0)."""
    n = lo.shape[0]
    overlap = np.prod(np.clip(np.minimum(hi[:, None, :2], hi[None, :, :2]) - np.maximum(lo[:, None, :2], lo[None, :, :2]),
                              0, None), axis=2)
    area = np.prod(hi[:, :2] - lo[:, :2], axis=1)
    gap = np.maximum(lo[:, None, 2], lo[None, :, 2]) - np.minimum(hi[:, None, 2], hi[None, :, 2])  # < 0: overlapping
    stacked = (gap <= gap_cells) & (2 * overlap >= np.minimum(area[:, None], area[None, :]))
    np.fill_diagonal(stacked, False)
    if not stacked.any():
        return np.arange(n + 1)
    # joined groups (union-find, the smallest member the root) numbered in the order of their
    # first component, as the components are
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(*np.nonzero(np.triu(stacked))):
        ri, rj = root(int(i)), root(int(j))
        parent[max(ri, rj)] = min(ri, rj)
    roots = [root(i) for i in range(n)]
    number = {r: k + 1 for k, r in enumerate(sorted(set(roots)))}
    return np.array([0] + [number[r] for r in roots])


@dataclass
class _Track:
    id: int
    centre_m: np.ndarray
    first_frame: int
    missed: int = 0


class LabelTracker:
    """Keeps label IDs across frames by nearest centre of mass (paper III-B)."""

    def __init__(self, params: LabellingParams = LabellingParams()):
        self.params = params
        self._tracks: list[_Track] = []
        self._next_id = 1
        self._frame = -1

    @property
    def active_ids(self) -> tuple[int, ...]:
        """IDs of every label still kept, seen this frame or missed for at most ``max_missed_frames``."""
        return tuple(t.id for t in self._tracks)

    def update(self, components: list[Component]) -> dict[int, int]:
        """Match this frame's components; returns ``{component.index: label id}``."""
        self._frame += 1
        pairs = []
        for ci, comp in enumerate(components):
            for ti, track in enumerate(self._tracks):
                dist = float(np.linalg.norm(comp.centre_m - track.centre_m))
                if dist <= self.params.match_distance_m:
                    pairs.append((dist, ci, ti))
        pairs.sort()
        assigned: dict[int, int] = {}
        used_tracks: set[int] = set()
        for _, ci, ti in pairs:
            if ci in assigned or ti in used_tracks:
                continue
            assigned[ci] = ti
            used_tracks.add(ti)
        for ci, comp in enumerate(components):
            if ci in assigned:
                track = self._tracks[assigned[ci]]
                track.centre_m, track.missed = comp.centre_m, 0
            else:
                self._tracks.append(_Track(self._next_id, comp.centre_m, self._frame))
                assigned[ci] = len(self._tracks) - 1
                self._next_id += 1
        ids = {comp.index: self._tracks[assigned[ci]].id for ci, comp in enumerate(components)}
        seen = set(ids.values())
        for track in self._tracks:
            if track.id not in seen:
                track.missed += 1
        self._tracks = [t for t in self._tracks if t.missed <= self.params.max_missed_frames]
        return ids

    def age_of(self, label_id: int) -> int:
        for track in self._tracks:
            if track.id == label_id:
                return self._frame - track.first_frame
        raise ValueError(f"Expected an active label id among {self.active_ids}, got {label_id!r}")


@njit_parallel
def _label_image_kernel(depth, rays, t_wc, origin, res, volume, offset, stride, outside, out):
    height, width = depth.shape
    sa, sb, sc = volume.shape
    out[:, :] = outside
    for row in prange((height + stride - 1) // stride):
        v = row * stride
        for u in range(0, width, stride):
            d = depth[v, u]
            if d > 0.0:
                xc = rays[v, u, 0] * d
                yc = rays[v, u, 1] * d
                i = int(np.floor((t_wc[0, 0] * xc + t_wc[0, 1] * yc + t_wc[0, 2] * d + t_wc[0, 3] - origin[0]) / res)) - offset[0]
                j = int(np.floor((t_wc[1, 0] * xc + t_wc[1, 1] * yc + t_wc[1, 2] * d + t_wc[1, 3] - origin[1]) / res)) - offset[1]
                k = int(np.floor((t_wc[2, 0] * xc + t_wc[2, 1] * yc + t_wc[2, 2] * d + t_wc[2, 3] - origin[2]) / res)) - offset[2]
                if 0 <= i < sa and 0 <= j < sb and 0 <= k < sc:
                    out[v, u] = volume[i, j, k]


def label_image(camera: Camera, depth_m: np.ndarray, box: GridBox, volume: np.ndarray, offset=(0, 0, 0),
                stride: int = 1, outside: int = 0) -> np.ndarray:
    """Per-pixel label of a depth image (paper Fig. 2d).

    Each pixel with a reading is back-projected to 3D (``camera.ray_map`` times depth), looked up in
    the grid, and given the value of ``volume`` (``(a, b, c)`` int32 or uint8 covering cells from
    ``offset``) at that cell; ``outside`` (0) where there is no reading or the cell is outside the
    volume. With ``stride`` > 1 only the pixels at rows and columns ``0, stride, 2 stride, ...`` are
    looked up (those a likelihood sampled at that stride reads), the others are ``outside``.
    Returns ``(H, W)`` int32.
    """
    depth = np.ascontiguousarray(depth_m, dtype=np.float32)
    if depth.shape != camera.shape:
        raise ValueError(f"Expected a depth image of shape {camera.shape} for camera {camera.name!r}, got {depth.shape}")
    volume = np.asarray(volume)
    if volume.dtype not in (np.int32, np.uint8):
        volume = volume.astype(np.int32)
    volume = np.ascontiguousarray(volume)
    if volume.ndim != 3:
        raise ValueError(f"Expected a 3D label volume, got shape {volume.shape}")
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ValueError(f"Expected stride an integer >= 1 (pixels), got {stride!r}")
    out = np.empty(camera.shape, dtype=np.int32)
    _label_image_kernel(depth, camera.ray_map, np.asarray(camera.T_world_camera), np.asarray(box.min_m, dtype=np.float64),
                        box.resolution_m, volume, np.asarray(offset, dtype=np.int64), int(stride), np.int32(outside), out)
    return out


class Labeller:
    """Stage 2 end to end: components of the grid's MOVING cells, tracked IDs and per-camera masks."""

    def __init__(self, params: LabellingParams = LabellingParams()):
        self.params = params
        self.tracker = LabelTracker(params)

    def step(self, grid: OccupancyGrid, depth_m: dict | None = None) -> LabelFrame:
        """Label ``grid``'s current MOVING cells; with ``depth_m`` (camera name -> image) also the masks."""
        bounds = grid.moving_bounds()
        volume, offset, components = np.zeros((0, 0, 0), dtype=np.int32), (0, 0, 0), []
        if bounds is not None:
            start = tuple(s.start for s in bounds)
            volume, components, lows, highs = _find_components(grid.state[bounds] == MOVING, grid.box, start, self.params)
            if components:  # the volume cropped to the kept components (noise cells far apart widen the moving box)
                low, high = lows.min(axis=0), highs.max(axis=0)
                volume = volume[low[0]:high[0], low[1]:high[1], low[2]:high[2]]
                offset = tuple(int(s + l) for s, l in zip(start, low))
            else:
                volume = np.zeros((0, 0, 0), dtype=np.int32)
        ids = self.tracker.update(components)
        id_volume = np.zeros(len(components) + 1, dtype=np.int32)
        for index, label_id in ids.items():
            id_volume[index] = label_id
        volume = id_volume[volume]
        labels = tuple(
            Label(ids[c.index], c.n_cells, c.centre_m, c.bbox_min_m, c.bbox_max_m, self.tracker.age_of(ids[c.index]))
            for c in components
        )
        masks = {}
        if depth_m is not None:
            for camera in grid.cameras:
                if volume.size == 0:
                    masks[camera.name] = np.zeros(camera.shape, dtype=np.int32)
                else:
                    masks[camera.name] = label_image(camera, depth_m[camera.name], grid.box, volume, offset)
        return LabelFrame(labels, volume, offset, masks)
