"""Azure Kinect and Orbbec MKV recordings (the k4arecorder format), read like a sequence folder.

One ``.mkv`` file: its depth track (the video track titled ``DEPTH`` or tagged ``K4A_DEPTH_TRACK``;
16-bit pixels in millimetres, 0 = no reading, raw ``gray16be`` as k4arecorder writes, or any codec
decoding to ``gray16be``/``gray16le``), the depth camera's intrinsics and lens distortion from the
``calibration.json`` attachment (converted to the track's depth mode as the Azure Kinect SDK does),
and the frame times (the packets' timestamps, in seconds from the first depth frame; ``info.fps``
is one over their mean step, dropped frames left out). A file has no world pose for its camera: it
comes from a :class:`CameraPose` (``--camera-pose``), or else from the floor (:func:`place_camera`).

Several files recorded by synchronised devices (``k4arecorder --external-sync``) are one recording:
a folder holding them and a ``cameras.toml`` that names each camera, its file and its world pose
(:data:`CAMERAS_TOML_EXAMPLE`). Their frames are matched by device time (the file's time plus its
``K4A_START_OFFSET_NS``, minus a subordinate's ``K4A_SUBORDINATE_DELAY_NS``): a camera's frame
belongs to the master's frame nearest in time, within half the master's frame period; master frames
some camera has no frame for are left out and counted (``unmatched``).

PyAV (``av``) is imported only here, when a file is opened; no Azure Kinect SDK is needed.
"""

from __future__ import annotations

import logging
import tomllib
import warnings
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from ..camera import Camera, Intrinsics
from .k4a import (DEPTH_MODES, DEPTH_SCALE, DepthMode, MkvDevice, MkvError, depth_intrinsics, intrinsics_from_k4a,
                  k4a_from_intrinsics, write_mkv)
from .mkv_track import _Cursor, _DepthTrack
from .placement import CameraPose, place_camera
from .recording import DepthRecording, Frame, SequenceInfo, SkippedFrameWarning

__all__ = ["MkvReader", "MkvRigReader", "MkvError", "MkvDevice", "RigCamera", "DepthMode", "DEPTH_MODES", "is_mkv",
           "is_mkv_rig", "intrinsics_from_k4a", "k4a_from_intrinsics", "depth_intrinsics", "read_cameras_toml",
           "write_mkv", "CAMERAS_TOML", "CAMERAS_TOML_EXAMPLE"]

log = logging.getLogger(__name__)

#: The folder file naming the cameras of a synchronised recording, and an example of it.
CAMERAS_TOML = "cameras.toml"
CAMERAS_TOML_EXAMPLE = """\
[[cameras]]
name = "master"                             # a camera name (a folder name: no '/')
file = "master.mkv"                         # relative to this folder
pose = [3.0, 0.25, 1.9, 90.0, 19.25, 0.0]   # x, y, z (m), yaw, pitch, roll (deg), as --camera-pose

[[cameras]]
name = "side"
file = "subordinate.mkv"
T_world_camera = [[0, 0, -1, 5.75], [1, 0, 0, 3.2], [0, -1, 0, 1.9], [0, 0, 0, 1]]  # or the 4x4 transform
"""


def is_mkv(path) -> bool:
    """Whether ``path`` is a ``.mkv`` file."""
    path = Path(path)
    return path.is_file() and path.suffix.lower() == ".mkv"


def is_mkv_rig(path) -> bool:
    """Whether ``path`` is a folder of synchronised MKV files: it holds ``cameras.toml`` (and no ``sequence.toml``)."""
    path = Path(path)
    return path.is_dir() and (path / CAMERAS_TOML).is_file() and not (path / "sequence.toml").exists()


def _camera_name(path: Path) -> str:
    name = path.stem
    return name if name and name not in (".", "..") and not any(c in name for c in "/\\") else "depth"


# ----------------------------------------------------------------------------------- the readers
class MkvReader(DepthRecording):
    """The depth track of one MKV file, with :class:`SequenceReader`'s interface.

    ``cameras`` holds one :class:`Camera` (named after the file) placed by ``camera_pose`` or by
    the floor seen in the first frame (``placement`` says how); ``device`` what the file says about
    its device; ``groundtruth()`` is None. Frames are read lazily; a bad frame is skipped and
    counted (``skipped``), or raises with ``strict=True``. ``folder`` is the file.
    """

    def __init__(self, path, camera_pose: CameraPose | None = None, strict: bool = False, seed: int = 0):
        self.folder = Path(path)
        if not is_mkv(self.folder):
            raise MkvError(f"{self.folder}: expected an existing .mkv file")
        self.strict = strict
        self.skipped: list[tuple[int, str]] = []
        self._track = _DepthTrack(self.folder, _camera_name(self.folder))
        self.device = self._track.device
        self.timestamps_s = self._track.times_s
        try:
            camera, self.placement = place_camera(self._track.camera, self._first_depth(), camera_pose, seed=seed)
        except BaseException:
            self._track.close()
            raise
        self.info = SequenceInfo(self._track.fps, len(self._track), (camera,), None)

    def _first_depth(self) -> np.ndarray:
        depth = self._first_readable(self._track.read, len(self._track))
        if depth is None:
            raise MkvError(f"{self.folder}: none of the first depth frames could be decoded")
        return depth

    def frame(self, index: int) -> Frame:
        """Read frame ``index``; raises :class:`DepthImageError` when it is not a readable depth image."""
        if not 0 <= index < len(self._track):
            raise IndexError(f"Expected a frame index in 0..{len(self._track) - 1}, got {index}")
        return Frame(index, float(self.timestamps_s[index]), {self._track.camera.name: self._track.read(index)})

    def __iter__(self):
        """Frames in order, in one pass over the file (bad frames skipped, see the class)."""
        cursor = _Cursor(self._track)

        def read(index):
            return Frame(index, float(self.timestamps_s[index]), {self._track.camera.name: cursor.depth(index)})
        try:
            yield from self._counted((index, partial(read, index)) for index in range(len(self._track)))
        finally:
            cursor.close()

    def groundtruth(self):
        return None

    def close(self) -> None:
        self._track.close()


@dataclass(frozen=True, eq=False)
class RigCamera:
    """One ``[[cameras]]`` entry of ``cameras.toml``: a camera's name, its file and its world pose."""

    name: str
    file: Path
    T_world_camera: np.ndarray


_RIG_KEYS = {"name", "file", "pose", "T_world_camera"}


def _rig_camera(entry, index: int, folder: Path, path: Path) -> RigCamera:
    where = f"[[cameras]] entry {index}"
    if not isinstance(entry, dict):
        raise MkvError(f"{path}: {where} must be a table, got {type(entry).__name__}")
    unknown = sorted(set(entry) - _RIG_KEYS)
    if unknown:
        raise MkvError(f"{path}: {where}: unknown key(s) {', '.join(unknown)} "
                       f"(expected {', '.join(sorted(_RIG_KEYS))})")
    name, file = entry.get("name"), entry.get("file")
    if not isinstance(name, str) or not name:
        raise MkvError(f"{path}: {where}: expected 'name' a camera name, got {name!r}")
    if not isinstance(file, str) or not file.lower().endswith(".mkv"):
        raise MkvError(f"{path}: camera {name!r}: expected 'file' an .mkv file name, got {file!r}")
    if ("pose" in entry) == ("T_world_camera" in entry):
        raise MkvError(f"{path}: camera {name!r}: expected its world pose, as 'pose' = [x, y, z, yaw, pitch, roll] "
                       "(metres, degrees, as --camera-pose) or as 'T_world_camera' (4x4), exactly one of them")
    try:
        if "pose" in entry:
            pose = entry["pose"]
            if not isinstance(pose, list) or len(pose) != 6:
                raise ValueError(f"Expected 'pose' as 6 numbers [x, y, z, yaw, pitch, roll], got {pose!r}")
            transform = CameraPose(*pose).T_world_camera()
        else:
            transform = np.asarray(entry["T_world_camera"], dtype=np.float64)
        camera = Camera(name, Intrinsics(1.0, 1.0, 0.0, 0.0, 1, 1), transform)  # validates the name and the pose
    except (ValueError, TypeError) as exc:
        raise MkvError(f"{path}: camera {name!r}: {exc}") from None
    file_path = folder / file
    if not file_path.is_file():
        raise MkvError(f"{path}: camera {name!r}: its file {file_path} does not exist")
    return RigCamera(name, file_path, camera.T_world_camera)


def read_cameras_toml(folder) -> tuple[RigCamera, ...]:
    """Parse and validate ``folder/cameras.toml`` (see :data:`CAMERAS_TOML_EXAMPLE`)."""
    folder = Path(folder)
    path = folder / CAMERAS_TOML
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise MkvError(f"{path}: cannot be read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise MkvError(f"{path}: not valid TOML ({exc})") from None
    entries = document.get("cameras")
    if set(document) - {"cameras"} or not isinstance(entries, list) or not entries:
        raise MkvError(f"{path}: expected [[cameras]] tables (name, file, pose or T_world_camera) and nothing else, "
                       f"got keys {sorted(document)}")
    cameras = tuple(_rig_camera(entry, i, folder, path) for i, entry in enumerate(entries))
    for what, values in (("camera names", [c.name for c in cameras]), ("files", [c.file.resolve() for c in cameras])):
        repeated = sorted({str(v) for v in values if values.count(v) > 1})
        if repeated:
            raise MkvError(f"{path}: expected distinct {what}, got {', '.join(repeated)} more than once")
    return cameras


class MkvRigReader(DepthRecording):
    """The MKV files of synchronised devices, listed in ``folder/cameras.toml``, as one recording.

    Frame ``i`` is the master's ``i``-th frame with a partner in every other file (the master: the
    file tagged ``K4A_WIRED_SYNC_MODE`` MASTER, else the first camera listed); its times are the
    master's. ``unmatched`` counts, per camera, the master frames it had no frame for (left out).
    """

    def __init__(self, folder, strict: bool = False):
        self.folder = Path(folder)
        self.strict = strict
        self.skipped: list[tuple[int, str]] = []
        self.rig = read_cameras_toml(self.folder)
        self._tracks: list[_DepthTrack] = []
        try:
            for entry in self.rig:
                self._tracks.append(_DepthTrack(entry.file, entry.name))
            self._match()
        except BaseException:
            self.close()
            raise
        cameras = tuple(Camera(e.name, t.camera.intrinsics, e.T_world_camera, DEPTH_SCALE)
                        for e, t in zip(self.rig, self._tracks))
        self.devices = {t.camera.name: t.device for t in self._tracks}
        self.info = SequenceInfo(self._tracks[self._master].fps, len(self._rows), cameras, None)

    def _match(self) -> None:
        masters = [i for i, t in enumerate(self._tracks) if t.device.sync_mode == "MASTER"]
        if len(masters) > 1:
            raise MkvError(f"{self.folder}: expected one master, got {', '.join(self.rig[i].name for i in masters)} "
                           "(K4A_WIRED_SYNC_MODE MASTER)")
        self._master = masters[0] if masters else 0
        master = self._tracks[self._master]
        half_period_s = 0.5 / master.fps
        columns, self.unmatched = [], {}
        for track in self._tracks:
            nearest = _nearest(track.device_times_s, master.device_times_s)
            matched = np.abs(track.device_times_s[nearest] - master.device_times_s) < half_period_s
            columns.append(np.where(matched, nearest, -1))
            if track is not master:
                self.unmatched[track.camera.name] = int((~matched).sum())
        rows = np.stack(columns, axis=1)
        keep = (rows >= 0).all(axis=1)
        if not keep.any():
            raise MkvError(f"{self.folder}: no frame of {master.camera.name} has a frame of every other camera within "
                           f"half a frame period ({1e3 * half_period_s:.1f} ms): are the files of one "
                           "synchronised recording?")
        lost = {name: n for name, n in self.unmatched.items() if n}
        if lost:
            cameras = ", ".join(f"{name} ({count})" for name, count in lost.items())
            message = (f"{self.folder}: {int((~keep).sum())} of the {len(keep)} frames of {master.camera.name} left "
                       f"out, without a frame within {1e3 * half_period_s:.1f} ms from {cameras}")
            log.warning("%s", message)
            warnings.warn(message, SkippedFrameWarning, stacklevel=3)
        self._rows = rows[keep]
        self.timestamps_s = master.times_s[self._rows[:, self._master]] - master.times_s[self._rows[0, self._master]]

    def frame(self, index: int) -> Frame:
        """Read frame ``index`` of every camera; raises :class:`DepthImageError` when one is not readable."""
        if not 0 <= index < len(self._rows):
            raise IndexError(f"Expected a frame index in 0..{len(self._rows) - 1}, got {index}")
        depth = {t.camera.name: t.read(int(row)) for t, row in zip(self._tracks, self._rows[index])}
        return Frame(index, float(self.timestamps_s[index]), depth)

    def __iter__(self):
        """Frames in order, one pass over each file (bad frames skipped, see :class:`MkvReader`)."""
        cursors = [_Cursor(t) for t in self._tracks]

        def read(index, row):
            depth = {t.camera.name: c.depth(int(i)) for t, c, i in zip(self._tracks, cursors, row)}
            return Frame(index, float(self.timestamps_s[index]), depth)
        try:
            yield from self._counted((index, partial(read, index, row)) for index, row in enumerate(self._rows))
        finally:
            for cursor in cursors:
                cursor.close()

    def groundtruth(self):
        return None

    def close(self) -> None:
        for track in self._tracks:
            track.close()


def _nearest(times: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Per target, the index of the nearest of the increasing ``times``."""
    right = np.clip(np.searchsorted(times, targets), 1, max(len(times) - 1, 1))
    left = right - 1
    if len(times) == 1:
        return np.zeros(len(targets), dtype=np.int64)
    return np.where(np.abs(times[left] - targets) <= np.abs(times[right] - targets), left, right)


