"""When a label is a person (our additions to paper III-B/III-C, which build a body on every label).

A label's recent observations (:func:`observe`: centre, top, width, cells, time) tell whether it has
formed (:func:`formed`), where it walks (:func:`walking_heading`, :func:`velocity`) and, in
:mod:`.sizing`, how big the body is. :class:`StillPeople` finds people the paper cannot: standing or
seated still from the first frame, so part of the background.
"""

from __future__ import annotations

import numpy as np

from ..grid import STATIC, VISIBLE
from ..labelling import Label, LabelFrame
from .sizing import MAX_HEIGHT_M

__all__ = ["HISTORY_FRAMES", "HEADING_FRAMES", "observe", "velocity", "formed", "walking_heading", "StillPeople",
           "has_head", "label_cells"]

#: Frames of label observations kept (the top's range over them tells sitting down from walking).
HISTORY_FRAMES = 15
#: Frames of label centres used to tell a walking direction.
HEADING_FRAMES = 6
#: Our addition, still people (see StillPeople.wake): a cluster of static cells above the
#: floor (the lowest STILL_FLOOR_GAP_M left out) is taken for a person standing or seated still when
#: it reaches down to within STILL_BOTTOM_M of the floor, its top is between STILL_TOP_M and
#: MAX_HEIGHT_M (the tallest body, :mod:`.sizing`; + a cell and a half), and neither
#: horizontal side is longer than STILL_SIDE_M; a body built on it is dropped when its median
#: agreement over its first second of frames not paused is under STILL_AGREEMENT: it does not
#: explain the majority of the pixels of its silhouette and its label's.
STILL_FLOOR_GAP_M, STILL_BOTTOM_M, STILL_TOP_M, STILL_SIDE_M, STILL_AGREEMENT = 0.1, 0.3, 1.0, 1.0, 0.5
#: ... and it must have a head (has_head): its top STILL_HEAD_M (an adult's head, crown to chin, is
#: 0.21-0.25 m) at most STILL_HEAD_RATIO as wide as its widest layer, across the line of sight. A head
#: is 0.15-0.16 m broad and the shoulders 0.36-0.41 m (adults), about 0.6 with a cell added on each
#: side; a cupboard, a shelf or an armchair's back is as wide at the top as below (1). Halfway: 0.8.
STILL_HEAD_M, STILL_HEAD_RATIO = 0.2, 0.8
#: A person's own extent along the line of sight (m): a torso's depth with the arms in front.
STILL_DEPTH_M = 0.5


# ------------------------------------------------------------------ a label's recent frames
def observe(label: Label, cameras, timestamp_s: float) -> np.ndarray:
    """What a frame tells of a label: ``(6,)`` (x, y) centre, top height, width across the cameras'
    view, cells, and the frame's timestamp."""
    eye = np.mean([c.T_world_camera[:2, 3] for c in cameras], axis=0)
    view = label.centre_m[:2] - eye
    view /= max(np.linalg.norm(view), 1e-9)
    extent = label.bbox_max_m[:2] - label.bbox_min_m[:2]
    across = abs(extent[0] * view[1]) + abs(extent[1] * view[0])  # the box's extent across the line of sight
    return np.array([label.centre_m[0], label.centre_m[1], label.bbox_max_m[2], across, label.n_cells, timestamp_s])


def velocity(rows, fps: float) -> np.ndarray:
    """(x, y) m/s of the label's centre from the first of ``rows`` (:func:`observe`) to the last: over
    their timestamps, so frames a live source dropped count as the time they took; over the frame
    count at ``fps`` when the timestamps do not increase (a caller that gives none)."""
    if len(rows) < 2:
        return np.zeros(2)
    moved, elapsed = rows[-1][:2] - rows[0][:2], rows[-1][5] - rows[0][5]
    return moved / elapsed if elapsed > 0 else moved / (len(rows) - 1) * fps


def formed(history, min_cells: int) -> bool:
    """A label is taken for a person once it has held at least ``min_cells`` cells for HEADING_FRAMES
    frames without growing by more than 15 % over them: a label still forming (a person who stood
    in the first frame turns "moving" cell by cell as they leave) has a centre and a walking
    direction that mislead the start."""
    cells = [row[4] for row in history[-HEADING_FRAMES:]]
    return len(cells) >= HEADING_FRAMES and min(cells) >= min_cells and cells[-1] <= 1.15 * cells[0]


def walking_heading(history, min_cells: int, fps: float) -> float | None:
    """Walking direction (yaw, rad) of a label over the last frames, or None below 0.3 m/s or
    when the label's top has moved by more than a cell and a half over the last HISTORY_FRAMES
    (people sit down backwards)."""
    rows = [row for row in history if row[4] >= min_cells]  # a label still forming moves oddly
    if len(rows) < HEADING_FRAMES:
        return None
    tops = [row[2] for row in rows]
    if max(tops) - min(tops) > 0.075:  # the head goes down or up by 2 cells: sitting down (backwards) or standing up
        return None
    rows = rows[-HEADING_FRAMES:]
    step = (rows[-1][:2] - rows[0][:2]) / (len(rows) - 1)
    return float(np.arctan2(step[1], step[0])) if np.linalg.norm(velocity(rows, fps)) > 0.3 else None


def label_cells(labels: LabelFrame, label_id: int, box) -> np.ndarray:
    """(nx, ny, nz) bool: the cells of one label."""
    cells = np.zeros(box.shape, dtype=bool)
    if labels.volume.size:
        o = labels.offset
        a, b, c = labels.volume.shape
        cells[o[0]:o[0] + a, o[1]:o[1] + b, o[2]:o[2] + c] = labels.volume == label_id
    return cells


# ------------------------------------------------------------------ people still from the start
def _hidden_below(mine: np.ndarray, where: tuple, visible: np.ndarray) -> bool:
    """Whether the space under a cluster (``mine``, bool, in the box ``where`` of ``visible``, the
    grid's VISIBLE cells from the lowest layer searched up) is mostly out of the cameras' sight: a
    person whose legs a counter, a bed or a couch hides shows a cluster that stops above the floor,
    and the cells of their legs are hidden behind that furniture; a cluster over space the cameras
    see (a lamp, a coat on a hook) does not stand there. The columns of the cluster's footprint,
    from the lowest layer to the layer under the cluster: at most half of those cells are VISIBLE."""
    footprint = mine.any(axis=2)
    below = visible[where[0], where[1], :where[2].start][footprint]
    return below.size > 0 and np.count_nonzero(below) <= 0.5 * below.size


def _fits_a_person(cells: np.ndarray, lo: np.ndarray, res: float, eye: np.ndarray, spread_m: float) -> bool:
    """Whether a cluster of cells ``(n, 3)`` (indices from the corner ``lo``, metres) is no wider than a
    person with arms out: at most STILL_SIDE_M across the line of sight from ``eye`` (x, y), and along
    it STILL_SIDE_M, or a person's own depth (STILL_DEPTH_M, arms in front) plus twice ``spread_m``,
    how far a still surface's cells spread each way along the line of sight at that range, where that
    is more (a person 6.5 m from a Kinect v1 spans about 1.1 m along it)."""
    xy = lo[:2] + (cells[:, :2] + 0.5) * res
    view = xy.mean(axis=0) - eye
    view /= max(float(np.linalg.norm(view)), 1e-9)
    along, across = xy @ view, xy @ np.array([-view[1], view[0]])
    deep = max(STILL_SIDE_M, STILL_DEPTH_M + 2 * spread_m)
    return float(np.ptp(across)) + res <= STILL_SIDE_M and float(np.ptp(along)) + res <= deep


def has_head(cells: np.ndarray, lo: np.ndarray, res: float, eye: np.ndarray) -> bool:
    """Whether a cluster of cells ``(n, 3)`` (indices from the corner ``lo``, metres) has a head: its
    top STILL_HEAD_M is at most STILL_HEAD_RATIO as wide as its widest layer. Widths are measured
    across the line of sight from ``eye`` (x, y): along it the cells spread by the sensor's noise band."""
    xy = lo[:2] + (cells[:, :2] + 0.5) * res
    view = xy.mean(axis=0) - eye
    across = xy @ (np.array([-view[1], view[0]]) / max(float(np.linalg.norm(view)), 1e-9))
    layer = cells[:, 2] - cells[:, 2].min()
    n = int(layer.max()) + 1
    low, high = np.full(n, np.inf), np.full(n, -np.inf)
    np.minimum.at(low, layer, across)
    np.maximum.at(high, layer, across)
    widths = np.where(np.isfinite(low), high - low + res, 0.0)
    top = layer >= n - int(round(STILL_HEAD_M / res))
    head = float(across[top].max() - across[top].min()) + res
    return head <= STILL_HEAD_RATIO * float(widths.max())


class StillPeople:
    """The paper finds people by motion only, so a person standing or seated still from the first
    frame is background. :meth:`wake` (every second) turns person-shaped clusters of static cells
    MOVING so that stage 2 labels them; a person formed on one is on probation (:meth:`claim`) and
    dropped if its body does not explain it (:meth:`judge`).

    ``seeds``: (x, y) centre and time of clusters woken, not yet a person; ``not_people``: labels of
    woken clusters a body did not explain, and when (s); ``rejected``: where they were (x, y), not
    woken again."""

    def __init__(self, min_person_cells: int, floor_z_m: float, fps: float):
        self.min_person_cells, self.floor_z_m, self.fps = min_person_cells, floor_z_m, fps
        self.seeds: list = []
        self.not_people: dict[int, float] = {}
        self.rejected: list[np.ndarray] = []
        self._lift = None

    def holds_back(self, label_id: int, timestamp_s: float) -> bool:
        """Whether a label is not (yet) to be taken for a person: a woken cluster a body did not
        explain, less than a second ago (settled, and still moving a second later: motion makes it
        a candidate again)."""
        if label_id in self.not_people and timestamp_s - self.not_people[label_id] > 1.0:
            del self.not_people[label_id]
        return label_id in self.not_people

    def wake(self, grid, labels: LabelFrame, people: dict, timestamp_s: float) -> int:
        """The static cells above the floor, away from every label, in connected clusters (26
        neighbours), of cells some camera has seen (the space behind a still person, never seen, would
        join them to the wall behind); a cluster shaped like a person standing or seated (see the STILL_* constants: it
        reaches the floor, or what is under it is hidden from the cameras (legs behind furniture,
        :func:`_hidden_below`), its top is at a person's height, it is no wider than a person with
        arms out, it has a head) is woken (its cells turn MOVING) so that stage 2 labels it and a
        body is built on it (a small label of a few moving cells on the person, a hand, joins it);
        the body must then explain it (:meth:`judge`). ``people``: label ID -> person. Returns the
        number of clusters woken."""
        from scipy import ndimage

        box = grid.box
        res, origin = box.resolution_m, np.asarray(box.min_m)
        k_lo = max(0, int(np.ceil((self.floor_z_m + STILL_FLOOR_GAP_M - origin[2]) / res)))
        k_hi = min(box.shape[2], int(np.floor((self.floor_z_m + MAX_HEIGHT_M + 0.3 - origin[2]) / res)))
        if k_hi <= k_lo:
            return 0
        # cells no camera has ever seen keep their prior, STATIC by the MAP's tie: not evidence of anything,
        # and the space hidden behind a person standing still would join them to the wall behind
        static = (np.asarray(grid.state)[:, :, k_lo:k_hi] == STATIC) & np.asarray(grid.seen)[:, :, k_lo:k_hi]
        visible = np.asarray(grid.visibility)[:, :, k_lo:k_hi] == VISIBLE
        # far from the camera the floor's STATIC cells rise with the sensor's noise (a slab that joins everyone
        # standing on it to the walls): each column leaves out the cells mostly inside its floor's noise band, and
        # (k_lo) at least the lowest STILL_FLOOR_GAP_M (near the camera the band is thinner than that)
        if self._lift is None or self._lift[0] is not grid:
            self._lift = (grid, self.floor_lift(grid))  # the cameras do not move
        lift = self._lift[1]
        bottoms = origin[2] + np.arange(k_lo, k_hi) * res - self.floor_z_m
        static &= bottoms[None, None, :] + 0.5 * res >= lift[:, :, None]  # a cell mostly in the band is the floor's
        for label in labels.labels:  # a person's label, or one big enough to become one: theirs
            if label.id not in people and label.n_cells < self.min_person_cells:
                continue  # a small label (a still person's hand moving) joins the woken cluster
            i0 = np.floor((label.bbox_min_m[:2] - 0.3 - origin[:2]) / res).astype(int).clip(0)
            i1 = np.ceil((label.bbox_max_m[:2] + 0.3 - origin[:2]) / res).astype(int).clip(0)
            static[i0[0]:i1[0], i0[1]:i1[1]] = False
        components, n = ndimage.label(static, structure=np.ones((3, 3, 3), dtype=bool))
        if n == 0:
            return 0
        sizes = np.bincount(components.ravel())
        woken = 0
        eye = np.mean([c.T_world_camera[:2, 3] for c in grid.cameras], axis=0)
        for index, where in enumerate(ndimage.find_objects(components), start=1):
            if where is None or sizes[index] < self.min_person_cells:
                continue
            lo = origin + np.array([where[0].start, where[1].start, where[2].start + k_lo]) * res
            hi = origin + np.array([where[0].stop, where[1].stop, where[2].stop + k_lo]) * res
            bottom, top = lo[2] - self.floor_z_m, hi[2] - self.floor_z_m
            if not STILL_TOP_M <= top <= MAX_HEIGHT_M + 1.5 * res:
                continue
            mine = components[where] == index
            cells, centre = np.argwhere(mine), 0.5 * (lo[:2] + hi[:2])
            if not _fits_a_person(cells, lo, res, eye, self.spread_m(grid, centre)):
                continue
            column = tuple(min(int((centre[k] - origin[k]) / res), box.shape[k] - 1) for k in (0, 1))
            if bottom > STILL_BOTTOM_M + max(0.0, lift[column] - STILL_FLOOR_GAP_M) and \
                    not _hidden_below(mine, where, visible):
                continue  # it floats over space the cameras see: not standing or seated there
            if not has_head(cells, lo, res, eye):
                continue
            if any(np.linalg.norm(centre - spot) < 0.5 for spot in self.rejected):
                continue
            cells = np.zeros(box.shape, dtype=bool)
            cells[:, :, k_lo:k_hi][where] = mine
            grid.wake(cells)
            self.seeds.append((centre, timestamp_s))
            woken += 1
        return woken

    def floor_lift(self, grid) -> np.ndarray:
        """``(nx, ny)`` metres: how high above the floor the STATIC cells of the floor may reach in each
        column, the grid's occupied band along the ray (:meth:`~occlupose.grid.ObservationParams.band_m`)
        times the ray's slope down to it, for the camera that sees the column's floor best (the lowest;
        0 where none sees it)."""
        box = grid.box
        res, origin = box.resolution_m, np.asarray(box.min_m)
        xs, ys = (origin[k] + (np.arange(box.shape[k]) + 0.5) * res for k in (0, 1))
        floor = np.stack(np.broadcast_arrays(xs[:, None], ys[None, :], np.full((1, 1), self.floor_z_m)), axis=-1)
        best = np.full(box.shape[:2], np.inf)
        for camera in grid.cameras:
            uv, z = camera.project(floor)
            k = camera.intrinsics
            seen = np.isfinite(uv).all(axis=-1) & (z > 0) & (uv[..., 0] >= -0.5) & (uv[..., 1] >= -0.5) & \
                (uv[..., 0] < k.width - 0.5) & (uv[..., 1] < k.height - 0.5)
            eye = camera.T_world_camera[:3, 3]
            distance = np.linalg.norm(floor - eye, axis=-1)
            slope = (eye[2] - self.floor_z_m) / np.maximum(distance, 1e-6)
            lift = grid.config.observation.band_m(np.where(seen, z, 0.0), res) * np.clip(slope, 0.0, 1.0)
            best = np.where(seen, np.minimum(best, lift), best)
        return np.where(np.isfinite(best), best, 0.0)

    def spread_m(self, grid, xy) -> float:
        """How far (m, horizontally) a still surface at ``xy`` spreads along the line of sight of the
        nearest camera: its occupied evidence's reach at that range (:meth:`~occlupose.grid.
        ObservationParams.reach_m`, the reading's noise included: a person's cells, not the floor's)."""
        eyes = np.array([c.T_world_camera[:3, 3] for c in grid.cameras])
        horizontal = np.linalg.norm(eyes[:, :2] - np.asarray(xy)[None], axis=1)
        nearest = int(np.argmin(horizontal))
        distance = float(np.hypot(horizontal[nearest], eyes[nearest, 2] - self.floor_z_m - 1.0))  # to a torso
        return float(grid.config.observation.reach_m(distance, grid.box.resolution_m)) * horizontal[nearest] / max(distance, 1e-6)

    def claim(self, person, label: Label, timestamp_s: float) -> None:
        """A person just formed on a woken cluster is on probation (:meth:`judge`)."""
        self.seeds = [(c, t) for c, t in self.seeds if timestamp_s - t <= 2.0]
        for k, (centre, _) in enumerate(self.seeds):
            if np.linalg.norm(label.centre_m[:2] - centre) < 0.5:
                person.probation = []
                person.probation_xy = centre
                del self.seeds[k]
                return

    def judge(self, person, label: Label, estimate, timestamp_s: float = 0.0) -> bool:
        """A body built on a woken cluster that does not explain it as a person over its first second
        of frames not paused (median agreement under STILL_AGREEMENT: a cupboard, a lamp) is to be
        dropped: its label is not taken for a person for a second (:meth:`holds_back`) and the place
        is not woken again. Returns whether to drop it (the tracker drops it and settles its cells)."""
        if person.probation is None or estimate.paused:  # paused: nothing estimated, nothing to judge
            return False
        person.probation.append(estimate.confidence)
        if len(person.probation) < max(1, int(round(self.fps))):
            return False
        keep = float(np.median(person.probation)) >= STILL_AGREEMENT
        if not keep:
            self.not_people[label.id] = timestamp_s
            self.rejected.append(np.asarray(person.probation_xy))
        person.probation = None
        return not keep
