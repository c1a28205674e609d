"""What every recording reader shares: the records a reader yields (:class:`SequenceInfo`,
:class:`Frame`, :class:`GroundTruth`) and :class:`DepthRecording`, the lazy frame loop that skips
and counts bad frames.

The readers (``sequence``, ``inria``, ``rosbag``) import this module and never each other;
:func:`occlupose.io.open_recording` is the one place that chooses between them.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from ..camera import Camera
from ..errors import SequenceFormatError
from ..grid import GridBox
from ..joints import N_JOINTS
from .depth_png import metres_from_depth_units, read_depth_png

log = logging.getLogger(__name__)


class SkippedFrameWarning(UserWarning):
    """A bad frame was skipped while iterating over a sequence."""


@dataclass(frozen=True, eq=False)
class SequenceInfo:
    """What ``sequence.toml`` says."""

    fps: float
    frame_count: int
    cameras: tuple[Camera, ...]
    grid: GridBox | None = None

    def camera(self, name: str) -> Camera:
        for camera in self.cameras:
            if camera.name == name:
                return camera
        raise ValueError(f"Expected a camera name among {[c.name for c in self.cameras]}, got {name!r}")


@dataclass(frozen=True, eq=False)
class Frame:
    """One frame: ``depth_m`` maps camera name to ``(H, W)`` float32 z-depth in metres (0 = no reading)."""

    index: int
    timestamp_s: float
    depth_m: dict


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """Ground-truth joints: ``positions_m : (F, P, 15, 3)`` world metres, NaN where absent;
    ``visible : (F, P, 15)`` bool; ``person_ids`` gives the P person IDs in order."""

    person_ids: tuple[int, ...]
    positions_m: np.ndarray
    visible: np.ndarray

    def __post_init__(self):
        frames = self.positions_m.shape[0]
        expected = (frames, len(self.person_ids), N_JOINTS, 3)
        if self.positions_m.shape != expected:
            raise ValueError(f"Expected positions_m with shape {expected}, got {self.positions_m.shape}")
        if self.visible.shape != expected[:3]:
            raise ValueError(f"Expected visible with shape {expected[:3]}, got {self.visible.shape}")




class DepthRecording:
    """What every recording reader shares: lazy frames, skipping and counting bad ones.

    Subclasses set ``folder``, ``info``, ``strict``, ``skipped`` and ``timestamps_s`` and say where a
    frame's depth image is (:meth:`depth_path`) and where the ground truth is (:meth:`groundtruth`).
    """

    folder: Path
    info: SequenceInfo
    strict: bool
    skipped: list
    timestamps_s: np.ndarray

    @property
    def cameras(self) -> tuple[Camera, ...]:
        return self.info.cameras

    def __len__(self) -> int:
        return self.info.frame_count

    def depth_path(self, camera: str, index: int) -> Path:
        raise NotImplementedError

    def groundtruth(self) -> GroundTruth | None:
        raise NotImplementedError

    def frame(self, index: int) -> Frame:
        """Read frame ``index``; raises :class:`SequenceFormatError` when a depth image is bad."""
        if not 0 <= index < self.info.frame_count:
            raise IndexError(f"Expected a frame index in 0..{self.info.frame_count - 1}, got {index}")
        depth = {}
        for camera in self.info.cameras:
            units = read_depth_png(self.depth_path(camera.name, index), camera.shape)
            depth[camera.name] = metres_from_depth_units(units, camera.depth_scale)
        return Frame(index, float(self.timestamps_s[index]), depth)

    def __iter__(self):
        return self._counted((index, partial(self.frame, index)) for index in range(self.info.frame_count))

    def _counted(self, attempts):
        """The frames of one pass: ``attempts`` yields ``(index, read)``, ``read()`` returning the
        :class:`Frame` or raising :class:`SequenceFormatError`; a bad frame is skipped and counted
        (:meth:`_skip`), and a pass whose every frame was bad raises at its end."""
        read = 0
        for index, attempt in attempts:
            try:
                frame = attempt()
            except SequenceFormatError as exc:
                self._skip(index, exc)
                continue
            read += 1
            yield frame
        self._check_some_read(read)

    @staticmethod
    def _first_readable(read, count: int, limit: int = 30):
        """``read(i)`` for the first ``i`` of the first ``limit`` of ``count`` frames that does not raise
        :class:`SequenceFormatError` (what a reader places its camera by), or None when none can be read."""
        for index in range(min(count, limit)):
            try:
                return read(index)
            except SequenceFormatError:
                continue
        return None

    def _check_some_read(self, read: int) -> None:
        """After a pass: raise when frames were expected and every one was bad (a recording of nothing)."""
        if read == 0 and self.skipped:
            index, reason = self.skipped[0]
            raise SequenceFormatError(f"{self.folder}: none of the {len(self.skipped)} frames could be read "
                                      f"(frame {index}: {reason})")

    def _check_depth_files(self) -> None:
        """At opening: raise when a recording has no frames, or a camera none of its depth images."""
        if self.info.frame_count == 0:
            raise SequenceFormatError(f"{self.folder}: the recording has no depth frames (frame_count 0)")
        for camera in self.info.cameras:
            first = self.depth_path(camera.name, 0)
            if not first.parent.is_dir():
                raise SequenceFormatError(f"{self.folder}: the depth images of camera {camera.name!r} are missing: "
                                          f"expected a folder {first.parent} with one image per frame ({first.name}, ...)")
            if not any(self.depth_path(camera.name, i).is_file() for i in range(self.info.frame_count)):
                raise SequenceFormatError(f"{self.folder}: none of the {self.info.frame_count} depth images of camera "
                                          f"{camera.name!r} is in {first.parent} (expected {first.name}, ...)")

    def _skip(self, index: int, exc: SequenceFormatError) -> None:
        """A bad frame: raise when ``strict``, else count it in ``skipped``, log it and warn."""
        if self.strict:
            raise exc
        self.skipped.append((index, str(exc)))
        log.warning("skipping frame %d: %s", index, exc)
        warnings.warn(f"skipping frame {index}: {exc}", SkippedFrameWarning, stacklevel=3)
