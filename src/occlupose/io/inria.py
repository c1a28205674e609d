"""The paper's own dataset layout (Inria Larsen "Synchronized RGB-D and motion capture dataset").

The layout is inferred from the dataset's viewer code (see ``shared/data/INRIA_DATASET_FORMAT.md``).
A sequence is a folder::

    rgb_depth_pos.txt   one line per frame (TUM RGB-D style, whitespace separated):
                        t_depth depth/<file> t_rgb rgb/<file> t_pos tx ty tz qx qy qz qw
    depth/<file>        640x480 uint16 depth PNG, 0 = no reading
    rgb/<file>          640x480 colour images (not read here)
    groundTruth.txt     optional: index timeSec, then 15 points x (x y z) in Qualisys millimetres

Choices made where the layout does not say:

* **Depth scale.** The metric scale of the depth PNGs is not visible in the viewer code (millimetres
  and TUM's 1/5000 m are both possible). The dataset was recorded with a Kinect through OpenNI,
  which delivers millimetres, so ``depth_scale`` defaults to 0.001 m per unit; pass 0.0002 for
  TUM-style files.
* **Frames.** The world frame is the Qualisys frame in metres (z up). The viewer maps Qualisys
  millimetres into the Kinect camera with a hard-coded affine :data:`QUALISYS_TO_KINECT_MM` whose
  3x3 block includes a scale of about 1.04, so it is not a rigid pose. The camera pose
  ``T_world_camera`` is the inverse of the nearest rigid transform (rotation from the polar
  decomposition of the 3x3 block, translation in metres). Ground-truth points are mapped exactly as
  the viewer draws them, through the full affine into the camera, then into the world with
  ``T_world_camera``, so they line up with the depth.
* **Ground-truth rows.** Row ``i`` of ``groundTruth.txt`` belongs to frame ``i`` (line order; the
  ``index`` and ``timeSec`` columns are checked as numbers only). When the row count differs from
  the frame count, the ground truth covers the first ``min`` of the two, and the difference is
  logged. A point is missing when any coordinate is <= 0 (the viewer's ``exists()`` test) or not
  finite: NaN position, not visible. The dataset has no per-joint visibility, so every present point
  is visible.
* **Timestamps.** ``timestamps_s`` are the ``t_depth`` values as stored (seconds, strictly
  increasing); ``fps`` is ``1 / median(diff(t_depth))`` unless given (30 Hz, the Kinect rate, when
  the sequence has fewer than two frames).

Nothing is ever written into the folder.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import numpy as np

from ..camera import Camera, Intrinsics, as_transform
from ..errors import SequenceFormatError
from ..joints import JOINT_INDEX, N_JOINTS
from .recording import DepthRecording, GroundTruth, SequenceInfo

__all__ = ["InriaSequenceReader", "SyncTable", "read_sync_file", "read_inria_groundtruth",
           "world_from_qualisys_mm", "rigid_from_affine", "QUALISYS_TO_KINECT_MM", "KINECT_INTRINSICS",
           "T_WORLD_KINECT", "INRIA_JOINT_ORDER", "SYNC_FILE", "GROUNDTRUTH_FILE"]

log = logging.getLogger(__name__)

SYNC_FILE = "rgb_depth_pos.txt"
GROUNDTRUTH_FILE = "groundTruth.txt"
CAMERA_NAME = "kinect"
_DEFAULT_FPS = 30.0
_SYNC_FIELDS = "t_depth depth/<file> t_rgb rgb/<file> t_pos tx ty tz qx qy qz qw"


def _read_only(array) -> np.ndarray:
    array = np.array(array, dtype=np.float64)
    array.setflags(write=False)
    return array


QUALISYS_TO_KINECT_MM: np.ndarray = _read_only([
    [0.8954580151977138, 0.5103237861353643, -0.0508805743920705, -4507.420151100658],
    [-0.02123062193180733, -0.04180508717005156, -1.052294108532836, 1019.225762091929],
    [-0.5224123887620519, 0.8888625338840541, -0.08742371986806169, 3469.696756240115],
    [0.0, 0.0, 0.0, 1.0],
])
"""``(4, 4)`` affine from Qualisys millimetres to Kinect-camera millimetres (OpenCV axes), as
hard-coded in the viewer's ``GetTransformationBetweenKinectAndGroundTruth()``; not rigid."""

KINECT_INTRINSICS = Intrinsics(
    fx=521.179233, fy=493.033034, cx=322.515987, cy=259.055966, width=640, height=480,
    distortion=(5.858325e-02, 3.856792e-02, 0.0, 0.0, 0.0),
)
"""The viewer's projection intrinsics of the Kinect (640x480, Brown-Conrady k1, k2)."""

INRIA_JOINT_ORDER: tuple[str, ...] = (
    "head", "left_shoulder", "left_elbow", "left_hand", "right_shoulder", "right_elbow", "right_hand",
    "neck", "torso", "left_hip", "left_knee", "left_foot", "right_hip", "right_knee", "right_foot",
)
"""The 15 points of ``groundTruth.txt`` in file order, named as in :data:`occlupose.joints.JOINT_NAMES`."""
_OUR_INDEX_OF_FILE_POINT = np.array([JOINT_INDEX[name] for name in INRIA_JOINT_ORDER])


def rigid_from_affine(affine_mm) -> np.ndarray:
    """Nearest rigid transform ``(4, 4)`` in metres to an affine ``(4, 4)`` whose translation is in mm.

    The rotation is the orthogonal factor of the polar decomposition of the 3x3 block
    (``U @ Vt`` from its SVD); the translation is kept and converted to metres.
    """
    affine = np.asarray(affine_mm, dtype=np.float64)
    if affine.shape != (4, 4):
        raise ValueError(f"Expected an affine with shape (4, 4), got shape {affine.shape}")
    u, _, vt = np.linalg.svd(affine[:3, :3])
    if np.linalg.det(u @ vt) < 0:
        raise ValueError("Expected an affine without reflection (3x3 determinant > 0), got a negative determinant")
    rigid = np.eye(4)
    rigid[:3, :3] = u @ vt
    rigid[:3, 3] = affine[:3, 3] / 1000.0
    return as_transform(rigid, "the rigid part of the affine")


def _inverse_rigid(transform: np.ndarray) -> np.ndarray:
    inverse = np.eye(4)
    inverse[:3, :3] = transform[:3, :3].T
    inverse[:3, 3] = -transform[:3, :3].T @ transform[:3, 3]
    return as_transform(inverse)


T_WORLD_KINECT: np.ndarray = _inverse_rigid(rigid_from_affine(QUALISYS_TO_KINECT_MM))
"""``(4, 4)`` rigid pose of the Kinect in the world (Qualisys frame, metres)."""


def world_from_qualisys_mm(points_mm) -> np.ndarray:
    """Qualisys points ``(..., 3)`` in mm to world points ``(..., 3)`` in metres, as the viewer aligns them.

    ``p_camera = QUALISYS_TO_KINECT_MM @ p`` (full affine, mm -> m), then ``T_WORLD_KINECT @ p_camera``.
    """
    points = np.asarray(points_mm, dtype=np.float64)
    camera_m = (points @ QUALISYS_TO_KINECT_MM[:3, :3].T + QUALISYS_TO_KINECT_MM[:3, 3]) / 1000.0
    return camera_m @ T_WORLD_KINECT[:3, :3].T + T_WORLD_KINECT[:3, 3]


# ----------------------------------------------------------------------------------- parsing
def _data_lines(path: Path):
    """Yield ``(line number, fields)`` for each line that is neither blank nor a '#' comment."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SequenceFormatError(f"{path}: cannot be read as UTF-8 text ({exc})") from None
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            yield number, stripped.split()


def _finite_numbers(tokens, path: Path, number: int, what: str) -> list[float]:
    try:
        values = [float(token) for token in tokens]
    except ValueError:
        raise SequenceFormatError(f"{path}: line {number}: expected numbers for {what}, got {' '.join(tokens)!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise SequenceFormatError(f"{path}: line {number}: expected finite numbers for {what}, got {' '.join(tokens)!r}")
    return values


def _relative_file(token: str, path: Path, number: int, what: str) -> str:
    parts = PurePosixPath(token.replace("\\", "/"))
    if parts.is_absolute() or ".." in parts.parts or token.startswith(("/", "\\")):
        raise SequenceFormatError(f"{path}: line {number}: expected {what} as a path inside the sequence folder, got {token!r}")
    return str(parts)


@dataclass(frozen=True, eq=False)
class SyncTable:
    """``rgb_depth_pos.txt``: per frame, times in seconds ``(F,)``, files relative to the folder,
    and the stored camera pose ``pose : (F, 7)`` as ``tx ty tz qx qy qz qw`` (as stored, unused)."""

    depth_time_s: np.ndarray
    depth_files: tuple[str, ...]
    rgb_time_s: np.ndarray
    rgb_files: tuple[str, ...]
    pose_time_s: np.ndarray
    pose: np.ndarray


def read_sync_file(path) -> SyncTable:
    """Parse ``rgb_depth_pos.txt``; raises :class:`SequenceFormatError` naming the file and line."""
    path = Path(path)
    if not path.is_file():
        raise SequenceFormatError(f"{path}: missing; an Inria sequence folder needs a {SYNC_FILE}")
    rows, lines = [], []
    for number, tokens in _data_lines(path):
        if len(tokens) != 12:
            raise SequenceFormatError(f"{path}: line {number}: expected 12 fields '{_SYNC_FIELDS}', got {len(tokens)}")
        times = _finite_numbers([tokens[0], tokens[2], tokens[4]], path, number, "t_depth, t_rgb, t_pos")
        pose = _finite_numbers(tokens[5:], path, number, "tx ty tz qx qy qz qw")
        depth_file = _relative_file(tokens[1], path, number, "the depth file")
        rgb_file = _relative_file(tokens[3], path, number, "the rgb file")
        rows.append((times, depth_file, rgb_file, pose))
        lines.append(number)
    depth_time = np.array([r[0][0] for r in rows], dtype=np.float64)
    steps = np.diff(depth_time)
    if (steps <= 0).any():
        bad = int(np.flatnonzero(steps <= 0)[0])
        raise SequenceFormatError(
            f"{path}: line {lines[bad + 1]}: t_depth must be strictly increasing, "
            f"got {depth_time[bad + 1]!r} after {depth_time[bad]!r} (line {lines[bad]})"
        )
    return SyncTable(
        depth_time_s=depth_time,
        depth_files=tuple(r[1] for r in rows),
        rgb_time_s=np.array([r[0][1] for r in rows], dtype=np.float64),
        rgb_files=tuple(r[2] for r in rows),
        pose_time_s=np.array([r[0][2] for r in rows], dtype=np.float64),
        pose=np.array([r[3] for r in rows], dtype=np.float64).reshape(len(rows), 7),
    )


def read_inria_groundtruth(path, frame_count: int) -> GroundTruth:
    """Parse ``groundTruth.txt`` into a one-person :class:`GroundTruth` in world metres.

    Returns ``positions_m : (F, 1, 15, 3)`` and ``visible : (F, 1, 15)`` in ``JOINT_NAMES`` order,
    with ``F = min(rows, frame_count)``; missing points (a coordinate <= 0 or not finite) are NaN
    and not visible.
    """
    path = Path(path)
    points = []
    for number, tokens in _data_lines(path):
        if len(tokens) != 2 + 3 * N_JOINTS:
            raise SequenceFormatError(
                f"{path}: line {number}: expected {2 + 3 * N_JOINTS} fields (index, timeSec, "
                f"{N_JOINTS} points x 3 in mm), got {len(tokens)}"
            )
        _finite_numbers(tokens[:2], path, number, "index and timeSec")
        try:
            points.append([float(token) for token in tokens[2:]])
        except ValueError:
            raise SequenceFormatError(f"{path}: line {number}: expected numbers for the {N_JOINTS} points (mm)") from None
    if len(points) != frame_count:
        log.warning("%s: %d ground-truth rows for %d frames; using the first %d",
                    path, len(points), frame_count, min(len(points), frame_count))
    count = min(len(points), frame_count)
    file_mm = np.array(points[:count], dtype=np.float64).reshape(count, N_JOINTS, 3)
    with np.errstate(invalid="ignore"):
        present = np.isfinite(file_mm).all(axis=-1) & (file_mm > 0).all(axis=-1)
    world = world_from_qualisys_mm(np.where(present[..., None], file_mm, np.nan))
    positions = np.full((count, 1, N_JOINTS, 3), np.nan)
    visible = np.zeros((count, 1, N_JOINTS), dtype=bool)
    positions[:, 0, _OUR_INDEX_OF_FILE_POINT] = world
    visible[:, 0, _OUR_INDEX_OF_FILE_POINT] = present
    return GroundTruth((0,), positions, visible)


# ----------------------------------------------------------------------------------- reading
def _check_fps(fps, stamps: np.ndarray) -> float:
    if fps is None:
        return float(1.0 / np.median(np.diff(stamps))) if len(stamps) >= 2 else _DEFAULT_FPS
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (math.isfinite(fps) and 0 < fps <= 10000):
        raise ValueError(f"Expected fps in (0, 10000] (frames per second) or None, got {fps!r}")
    return float(fps)


class InriaSequenceReader(DepthRecording):
    """Lazy reader of an Inria dataset folder, with the interface of :class:`SequenceReader`.

    Parameters
    ----------
    folder : path
        The sequence folder (holding ``rgb_depth_pos.txt``).
    strict : bool
        Raise on a bad depth image while iterating instead of skipping it.
    depth_scale : float
        Metres per stored depth unit (0.001: millimetres, see the module docstring).
    intrinsics : Intrinsics or None
        Defaults to :data:`KINECT_INTRINSICS`.
    fps : float or None
        Defaults to ``1 / median(diff(t_depth))``.

    ``skipped`` lists ``(frame index, reason)`` for every frame skipped so far; ``sync`` holds the
    parsed ``rgb_depth_pos.txt``.
    """

    def __init__(self, folder, strict: bool = False, depth_scale: float = 0.001,
                 intrinsics: Intrinsics | None = None, fps: float | None = None):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise SequenceFormatError(f"{self.folder}: expected a sequence folder, it does not exist or is not a folder")
        if intrinsics is not None and not isinstance(intrinsics, Intrinsics):
            raise ValueError(f"Expected intrinsics of type Intrinsics or None, got {type(intrinsics).__name__}")
        camera = Camera(CAMERA_NAME, intrinsics or KINECT_INTRINSICS, T_WORLD_KINECT, depth_scale)
        self.sync = read_sync_file(self.folder / SYNC_FILE)
        self.timestamps_s = self.sync.depth_time_s
        self.info = SequenceInfo(_check_fps(fps, self.timestamps_s), len(self.timestamps_s), (camera,), None)
        self.strict = strict
        self.skipped: list[tuple[int, str]] = []
        self._check_depth_files()

    def depth_path(self, camera: str, index: int) -> Path:
        if camera != CAMERA_NAME:
            raise ValueError(f"Expected camera {CAMERA_NAME!r}, got {camera!r}")
        return self.folder / self.sync.depth_files[index]

    def groundtruth(self) -> GroundTruth | None:
        """The mocap joints of ``groundTruth.txt`` in world metres, or None when the file is absent."""
        path = self.folder / GROUNDTRUTH_FILE
        return read_inria_groundtruth(path, self.info.frame_count) if path.exists() else None
