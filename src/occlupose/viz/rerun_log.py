"""The 3D viewer: the three stages of a recording logged to rerun (the ``viz`` extra, rerun-sdk 0.41).

Timelines ``frame`` (the frame index) and ``time`` (seconds). Entity paths, world metres, z up:

* ``world/cameras/NAME``: the camera at its pose (``T_world_camera``) with its pinhole, and under it
  ``depth`` (the depth image, stored units with ``meter = 1 / depth_scale``) and ``mask`` (stage 2's
  per-pixel label IDs, coloured like the labels);
* ``world/grid/static``, ``world/grid/moving``: the occupancy grid's MAP states as points (paper
  Fig. 2b), ``world/grid/hidden``: the cells some camera's measured surface hides (III-D's occluded
  volume), on its own path to toggle it; ``world/grid/box``: the grid's bounds;
* ``world/labels``: stage 2's labels as boxes with their IDs;
* ``world/people/ID/{joints, skeleton, name, parts, hidden_parts}``: the fitted body, its 15 joints
  (hidden joints grey) and skeleton; the visible parts as cylinders in the person's colour, the
  hidden ones (``parts_visible`` 0) faded grey;
* ``world/truth/ID/{joints, skeleton}``: the ground truth, in white.

rerun is imported here only; without it :class:`~occlupose.viz.ViewerError` says what to install.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..grid import HIDDEN, MOVING, STATIC
from . import BONE_INDEX, HIDDEN_COLOUR, TRUTH_COLOUR, PersonPose, ViewerError, label_colour, people_of, read_poses

__all__ = ["ViewOptions", "RerunLogger", "view_sequence"]

#: Label IDs given a colour (and a name) in the annotation context; higher IDs get the viewer's.
COLOURED_IDS = 1024
STATIC_RGB, MOVING_RGB, HIDDEN_RGBA = (120, 140, 170), (255, 70, 30), (170, 90, 230, 60)
HIDDEN_PART_RGBA = (*HIDDEN_COLOUR, 70)


@dataclass(frozen=True)
class ViewOptions:
    """What the viewer logs. ``background_every``: the static and hidden cells (tens of thousands of
    points that change slowly) are logged every this many frames, the moving cells every frame;
    ``hidden_cells``: log the hidden cells at all; ``image_plane_m``: where the viewer draws each
    camera's image plane (metres in front of it)."""

    background_every: int = 10
    hidden_cells: bool = True
    image_plane_m: float = 0.5

    def __post_init__(self):
        if isinstance(self.background_every, bool) or not isinstance(self.background_every, int) or self.background_every < 1:
            raise ValueError(f"Expected background_every an integer >= 1 (frames), got {self.background_every!r}")
        if not isinstance(self.image_plane_m, (int, float)) or not 0 < self.image_plane_m <= 100:
            raise ValueError(f"Expected image_plane_m in (0, 100] metres, got {self.image_plane_m!r}")


def _rerun():
    try:
        import rerun
    except ImportError:
        raise ViewerError("the 3D viewer needs rerun-sdk: pip install 'occlupose[viz]'") from None
    return rerun


def _quaternions_from_z(directions: np.ndarray) -> np.ndarray:
    """``(N, 4)`` xyzw quaternions turning +z onto the unit ``directions : (N, 3)``."""
    d = directions / np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-12)
    q = np.column_stack([-d[:, 1], d[:, 0], np.zeros(len(d)), 1.0 + d[:, 2]])
    flipped = q[:, 3] < 1e-9  # pointing down -z: half a turn about x
    q[flipped] = (1.0, 0.0, 0.0, 0.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


class RerunLogger:
    """Logs frames of a recording to a rerun viewer (spawned) or, with ``save``, to an ``.rrd`` file.

    cameras : the recording's cameras; box : the grid's :class:`~occlupose.grid.GridBox`;
    truth : the recording's :class:`~occlupose.io.GroundTruth` or None. Use as a context manager.
    """

    def __init__(self, cameras, box, save=None, truth=None, options: ViewOptions = ViewOptions(), application_id: str = "occlupose"):
        self.rr = _rerun()
        if save is not None and not Path(save).parent.is_dir():
            raise ViewerError(f"Expected the .rrd file in an existing folder, got {save}: no folder {Path(save).parent}")
        self.cameras, self.box, self.truth, self.options = tuple(cameras), box, truth, options
        self.rec = self.rr.RecordingStream(application_id)
        if save is None:
            self.rec.spawn()  # the viewer, in its own process (rerun's documented default)
        else:
            self.rec.save(str(save))
        self.n_frames = 0
        self._people: set[int] = set()
        self._true_people: set[int] = set()
        self._log_static()

    def _log_static(self) -> None:
        rr, rec = self.rr, self.rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        classes = [(0, "no label", (0, 0, 0, 0))] + [(i, f"label {i}", label_colour(i)) for i in range(1, COLOURED_IDS)]
        rec.log("world", rr.AnnotationContext(classes), static=True)
        low, high = np.asarray(self.box.min_m), np.asarray(self.box.max_m)
        rec.log("world/grid/box", rr.Boxes3D(mins=[low], sizes=[high - low], colors=[(200, 200, 200)]), static=True)
        for camera in self.cameras:
            k, pose = camera.intrinsics, camera.T_world_camera
            path = f"world/cameras/{camera.name}"
            rec.log(path, rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]), static=True)
            rec.log(path, rr.Pinhole(image_from_camera=[[k.fx, 0, k.cx], [0, k.fy, k.cy], [0, 0, 1]], resolution=[k.width, k.height],
                                     camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=self.options.image_plane_m), static=True)

    def log_frame(self, index: int, timestamp_s: float, depth_m: dict, grid=None, labels=None, people=()) -> None:
        """Log one frame: ``depth_m`` (camera name -> (H, W) metres), the
        :class:`~occlupose.grid.OccupancyGrid` after the frame's update, stage 2's
        :class:`~occlupose.labelling.LabelFrame`, the :class:`~occlupose.viz.PersonPose` list, and the
        ground truth of frame ``index`` when there is one."""
        self.rec.set_time("frame", sequence=int(index))
        self.rec.set_time("time", duration=float(timestamp_s))
        masks = labels.masks if labels is not None else {}
        for camera in self.cameras:
            self._log_camera(camera, depth_m[camera.name], masks.get(camera.name))
        if grid is not None:
            self._log_grid(grid)
        if labels is not None:
            self._log_labels(labels)
        self._log_people(people)
        self._log_truth(index)
        self.n_frames += 1

    def _log_camera(self, camera, depth_m: np.ndarray, mask) -> None:
        rr, path = self.rr, f"world/cameras/{camera.name}"
        units = np.clip(np.round(np.asarray(depth_m, dtype=np.float64) / camera.depth_scale), 0, 65535).astype(np.uint16)
        self.rec.log(f"{path}/depth", rr.DepthImage(units, meter=1.0 / camera.depth_scale))
        if mask is not None:
            self.rec.log(f"{path}/mask", rr.SegmentationImage(np.clip(mask, 0, 65535).astype(np.uint16), opacity=0.5))

    def _log_grid(self, grid) -> None:
        rr, state, radius = self.rr, grid.state, 0.4 * self.box.resolution_m
        cells = {"moving": (state == MOVING, MOVING_RGB)}
        if self.n_frames % self.options.background_every == 0:
            cells["static"] = (state == STATIC, STATIC_RGB)
            if self.options.hidden_cells:
                cells["hidden"] = (grid.visibility == HIDDEN, HIDDEN_RGBA)
        for name, (pick, colour) in cells.items():
            centres = self.box.cell_centres(np.argwhere(pick))
            self.rec.log(f"world/grid/{name}", rr.Points3D(centres, radii=radius, colors=colour))

    def _log_labels(self, labels) -> None:
        rr = self.rr
        if not labels.labels:
            self.rec.log("world/labels", rr.Clear(recursive=False))
            return
        mins = [label.bbox_min_m for label in labels.labels]
        sizes = [label.bbox_max_m - label.bbox_min_m for label in labels.labels]
        names = [f"label {label.id} ({label.n_cells} cells)" for label in labels.labels]
        self.rec.log("world/labels", rr.Boxes3D(mins=mins, sizes=sizes, class_ids=[label.id for label in labels.labels],
                                                labels=names, show_labels=True))

    def _log_people(self, people) -> None:
        present = {person.id for person in people}
        for gone in self._people - present:
            self.rec.log(f"world/people/{gone}", self.rr.Clear(recursive=True))
        self._people = present
        for person in people:
            colour = label_colour(person.id)
            path = f"world/people/{person.id}"
            self._log_skeleton(path, person.joints_m, person.joints_visible, colour)
            self.rec.log(f"{path}/name", self.rr.Points3D([person.joints_m[0] + (0.0, 0.0, 0.25)], radii=0.001, colors=[colour],
                                                         labels=[f"person {person.id}"], show_labels=True))
            if person.segments_m is not None and person.radii_m is not None:
                seen = np.ones(len(person.radii_m), bool) if person.parts_visible is None else person.parts_visible
                self._log_parts(f"{path}/parts", person, seen, colour)
                self._log_parts(f"{path}/hidden_parts", person, ~seen, HIDDEN_PART_RGBA)

    def _log_skeleton(self, path: str, joints_m: np.ndarray, visible: np.ndarray, colour) -> None:
        rr = self.rr
        colours = np.where(np.asarray(visible, dtype=bool)[:, None], colour[:3], HIDDEN_COLOUR)
        self.rec.log(f"{path}/joints", rr.Points3D(joints_m, radii=0.025, colors=colours.astype(np.uint8)))
        bones = [[joints_m[a], joints_m[b]] for a, b in BONE_INDEX]
        self.rec.log(f"{path}/skeleton", rr.LineStrips3D(bones, radii=0.01, colors=[colour]))

    def _log_parts(self, path: str, person: PersonPose, pick: np.ndarray, colour) -> None:
        """The parts ``pick`` (10,) bool of ``person`` as cylinders along their axes (mean of the two radii)."""
        if not pick.any():
            self.rec.log(path, self.rr.Clear(recursive=False))
            return
        a, b = person.segments_m[pick, 0], person.segments_m[pick, 1]
        self.rec.log(path, self.rr.Cylinders3D(lengths=np.linalg.norm(b - a, axis=1), radii=person.radii_m[pick].mean(axis=1),
                                               centers=(a + b) / 2, quaternions=_quaternions_from_z(b - a), colors=[colour]))

    def _log_truth(self, index: int) -> None:
        truth = self.truth
        present = set()
        if truth is not None and 0 <= index < truth.positions_m.shape[0]:
            for p, person_id in enumerate(truth.person_ids):
                joints = truth.positions_m[index, p]
                if np.isfinite(joints).all():
                    present.add(person_id)
                    self._log_skeleton(f"world/truth/{person_id}", joints, np.ones(len(joints), dtype=bool), TRUTH_COLOUR)
        for gone in self._true_people - present:
            self.rec.log(f"world/truth/{gone}", self.rr.Clear(recursive=True))
        self._true_people = present

    def log_tracked(self, frame, tracker, estimate) -> None:
        """Log ``frame`` (a :class:`~occlupose.io.Frame`) as ``tracker`` (a
        :class:`~occlupose.tracker.Tracker`) just tracked it: its grid (after the still-person
        feedback), its labels and masks, and the people of ``estimate`` (the ``FrameEstimate``)."""
        self.log_frame(frame.index, frame.timestamp_s, frame.depth_m, tracker.segmenter.grid, tracker.last_labels,
                       people_of(estimate))

    def close(self) -> None:
        """Flush what is logged (the ``.rrd`` file is complete after this)."""
        self.rec.flush()
        self.rec.disconnect()

    def __enter__(self) -> "RerunLogger":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def view_sequence(sequence_dir, poses=None, save=None, config=None, options: ViewOptions = ViewOptions(),
                  progress: bool = False) -> int:
    """Replay stages 1-2 of a recording (grid, labels, masks) and log them with the poses of
    ``poses`` (a ``poses.jsonl``, or None: stages 1-2 only) and the ground truth; returns the frames logged.

    config : a :class:`~occlupose.tracker.TrackerConfig` whose grid and labelling parameters are used
    (None: the defaults). Stages 1-2 run without the tracker's still-person feedback, so a person who
    keeps still fades into the background here sooner than during tracking.
    """
    from ..progress import progress as progress_bar

    from ..io import open_recording
    from ..pipeline import Segmenter, grid_box_from_depth
    from ..tracker import TrackerConfig

    people = read_poses(poses) if poses is not None else {}
    reader = open_recording(sequence_dir)
    config = config or TrackerConfig()
    box = reader.info.grid or grid_box_from_depth(reader.cameras, reader.frame(0).depth_m)
    segmenter = Segmenter(reader.cameras, box, config.grid, config.labelling)
    with RerunLogger(reader.cameras, box, save, reader.groundtruth(), options) as logger:
        for frame in progress_bar(reader, total=len(reader), desc="stages 1-2 to rerun", enabled=progress, unit="frame"):
            seg = segmenter.step(frame.depth_m, frame.index, frame.timestamp_s)
            logger.log_frame(frame.index, frame.timestamp_s, frame.depth_m, segmenter.grid, seg.labels, people.get(frame.index, ()))
        return logger.n_frames
