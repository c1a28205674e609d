"""Exports of ``poses.jsonl`` (``occlupose track``'s output) to CSV, BVH and C3D (issue 6).

:func:`read_poses` reads the JSON lines back; :func:`export_poses` writes one format:

- **CSV**, one row per frame, person and joint: ``frame,timestamp_s,person,joint,x_m,y_m,z_m,
  visible,confidence,paused`` (world metres, z up, joint names of :data:`occlupose.joints.JOINT_NAMES`;
  ``visible`` and ``paused`` are 0 or 1). Only the people a frame holds, paused ones included (their
  pose is held while the torso is hidden; ``paused`` = 1 tells them apart).
- **BVH**, one skeleton per person, Y up, metres: see :mod:`occlupose.io.bvh`. With several people,
  one file per person: ``OUT`` stem + ``_person{id}``, e.g. ``poses_person1.bvh``.
- **C3D** (needs ezc3d: ``pip install 'occlupose[c3d]'``): one point per person and joint, labelled
  ``P{id}_{joint}`` (e.g. ``P1_left_elbow``), world frame (z up) in millimetres (``POINT:UNITS`` "mm"),
  ``POINT:RATE`` = fps, first frame 1. A person absent from a frame, or paused in it (the tracker
  holds the pose of a person it lost), is an invalid point there (residual -1, NaN coordinates).

BVH and C3D need a constant frame rate: they hold one frame per frame number from the file's first
to its last (a frame the tracker skipped is a gap in the numbers, filled as an absent frame), and
the rate is the median of ``(t[i+1] - t[i]) / (frame[i+1] - frame[i])`` unless ``fps`` is given.
"""

from __future__ import annotations

import csv
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..body import N_DOF
from ..errors import OcclusionPoseError
from ..joints import JOINT_NAMES, N_JOINTS
from ..pose import PersonPose
from ..pose import number as _number

__all__ = ["FORMATS", "ExportError", "IncompleteLineWarning", "PersonPose", "PoseFrame", "Poses", "PersonTrack",
           "read_poses", "check_format", "export_path", "export_poses", "write_csv", "write_c3d"]

#: The formats and their file suffixes.
FORMATS: dict[str, str] = {"csv": ".csv", "bvh": ".bvh", "c3d": ".c3d"}
CSV_HEADER = ("frame", "timestamp_s", "person", "joint", "x_m", "y_m", "z_m", "visible", "confidence", "paused")


class ExportError(OcclusionPoseError, ValueError):
    """A poses file that cannot be read or exported, or an export that cannot be written."""


class IncompleteLineWarning(UserWarning):
    """The last line of a poses file was cut short (a killed run) and was skipped."""


@dataclass(frozen=True, eq=False)
class PoseFrame:
    index: int
    timestamp_s: float
    people: tuple[PersonPose, ...]


@dataclass(frozen=True, eq=False)
class PersonTrack:
    """One person over the frame numbers ``frames (F,)`` (first to last of the file, see the module
    docstring): ``present (F,)`` in the file, ``paused (F,)``, ``joints_m (F, 15, 3)`` and ``pose (F, 25)``
    (NaN where absent)."""

    id: int
    frames: np.ndarray
    present: np.ndarray
    paused: np.ndarray
    joints_m: np.ndarray
    pose: np.ndarray


@dataclass(frozen=True, eq=False)
class Poses:
    """The frames of a poses file; ``skipped_line`` is the number of an incomplete last line that was
    skipped (None when the file was complete)."""

    path: Path
    frames: tuple[PoseFrame, ...]
    skipped_line: int | None = None

    def person_ids(self) -> tuple[int, ...]:
        """The ids of every person in any frame, sorted."""
        return tuple(sorted({p.id for f in self.frames for p in f.people}))

    def frame_numbers(self) -> np.ndarray:
        """``(F,)`` every frame number from the first frame's to the last's."""
        return np.arange(self.frames[0].index, self.frames[-1].index + 1)

    def frame_rate(self) -> float:
        """Frames per second: the median of the timestamp steps per frame number (Hz)."""
        if len(self.frames) < 2:
            raise ExportError(f"cannot tell the frame rate of {self.path} from a single frame: pass --fps")
        numbers = np.array([f.index for f in self.frames], dtype=np.float64)
        times = np.array([f.timestamp_s for f in self.frames])
        step = float(np.median(np.diff(times) / np.diff(numbers)))
        if not (math.isfinite(step) and step > 0):
            raise ExportError(f"cannot tell the frame rate of {self.path}: the timestamps do not increase "
                              f"(median step {step!r} s per frame); pass --fps")
        return 1.0 / step

    def track(self, person_id: int) -> PersonTrack:
        """The dense :class:`PersonTrack` of ``person_id``."""
        numbers = self.frame_numbers()
        n = len(numbers)
        present, paused = np.zeros(n, bool), np.zeros(n, bool)
        joints, pose = np.full((n, N_JOINTS, 3), np.nan), np.full((n, N_DOF), np.nan)
        for frame in self.frames:
            for person in frame.people:
                if person.id == person_id:
                    i = frame.index - numbers[0]
                    present[i], paused[i], joints[i], pose[i] = True, person.paused, person.joints_m, person.pose
        if not present.any():
            raise ExportError(f"{self.path} holds no person {person_id}; it holds {list(self.person_ids())}")
        return PersonTrack(person_id, numbers, present, paused, joints, pose)


# ---- reading ---------------------------------------------------------------------------------

def _frame(text: str) -> PoseFrame:
    data = json.loads(text)
    if not isinstance(data, dict) or not isinstance(data.get("people"), list):
        raise ValueError("expected a JSON object with 'frame', 'timestamp_s' and a list 'people'")
    index = _number(data, "frame", int)
    if index < 0:
        raise ValueError(f"expected 'frame' >= 0, got {index}")
    people = tuple(PersonPose.from_dict(p) for p in data["people"])
    if len({p.id for p in people}) != len(people):
        raise ValueError(f"expected distinct person ids, got {[p.id for p in people]}")
    return PoseFrame(index, float(_number(data, "timestamp_s")), people)


def read_poses(path) -> Poses:
    """Read ``poses.jsonl`` (see :mod:`occlupose.io.results`). An incomplete last line (no newline
    and not valid JSON: a run killed while writing) is skipped with an :class:`IncompleteLineWarning`;
    any other bad line raises :class:`ExportError` naming the file and the line. Frame numbers must
    increase."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ExportError(f"cannot read {path}: {getattr(exc, 'strerror', None) or exc}") from None
    lines = text.split("\n")
    frames, skipped = [], None
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            frame = _frame(line)
        except json.JSONDecodeError as exc:
            if number == len(lines):  # the text after the last newline: a line cut short
                skipped = number
                warnings.warn(f"{path}: skipped the incomplete last line {number} (a killed run?)", IncompleteLineWarning, 2)
                break
            raise ExportError(f"{path}, line {number}: expected a JSON object, got invalid JSON ({exc.msg})") from None
        except ValueError as exc:
            raise ExportError(f"{path}, line {number}: {exc}") from None
        if frames and frame.index <= frames[-1].index:
            raise ExportError(f"{path}, line {number}: expected frame numbers to increase, got {frame.index} after {frames[-1].index}")
        frames.append(frame)
    if not frames:
        raise ExportError(f"{path} holds no frames: expected one JSON line per frame, as `occlupose track` writes")
    return Poses(path, tuple(frames), skipped)


# ---- writing ---------------------------------------------------------------------------------

def check_format(to: str) -> str:
    """``to`` lower-cased if it is one of :data:`FORMATS`, else :class:`ExportError`."""
    name = str(to).lower()
    if name not in FORMATS:
        raise ExportError(f"expected an export format among {', '.join(FORMATS)}, got {to!r}")
    return name


def export_path(out, to: str, person_id: int | None = None) -> Path:
    """The file a format writes: ``out`` itself, or for one person of several (BVH) its stem + ``_person{id}``."""
    out = Path(out)
    return out if person_id is None else out.with_name(f"{out.stem}_person{person_id}{out.suffix or FORMATS[to]}")


def write_csv(poses: Poses, out) -> Path:
    """One row per frame, person and joint (see the module docstring); values as read."""
    out = Path(out)
    with out.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_HEADER)
        for frame in poses.frames:
            for person in frame.people:
                for j, name in enumerate(JOINT_NAMES):
                    writer.writerow([frame.index, frame.timestamp_s, person.id, name, *person.joints_m[j].tolist(),
                                     int(person.joints_visible[j]), person.confidence, int(person.paused)])
    return out


def _import_ezc3d():
    try:
        import ezc3d
    except ImportError:
        raise ExportError("the C3D export needs ezc3d: pip install 'occlupose[c3d]'") from None
    return ezc3d


def write_c3d(poses: Poses, out, fps: float) -> Path:
    """Points ``P{id}_{joint}`` in millimetres at ``fps`` (see the module docstring)."""
    ezc3d = _import_ezc3d()
    ids = poses.person_ids()
    n_frames = len(poses.frame_numbers())
    points = np.full((4, len(ids) * N_JOINTS, n_frames), np.nan)
    points[3] = 1.0
    residuals = np.full((1, len(ids) * N_JOINTS, n_frames), -1.0)
    for k, person_id in enumerate(ids):
        track = poses.track(person_id)
        valid = track.present & ~track.paused
        rows = slice(k * N_JOINTS, (k + 1) * N_JOINTS)
        points[:3, rows][:, :, valid] = 1000.0 * track.joints_m[valid].transpose(2, 1, 0)
        residuals[0, rows][:, valid] = 0.0
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float(fps)]
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = [f"P{i}_{name}" for i in ids for name in JOINT_NAMES]
    c3d["data"]["points"] = points
    c3d["data"]["meta_points"]["residuals"] = residuals
    out = Path(out)
    c3d.write(str(out))
    return out


def _outputs(poses: Poses, to: str, out) -> list[tuple[Path, int | None]]:
    ids = poses.person_ids()
    if to == "bvh" and len(ids) > 1:
        return [(export_path(out, to, i), i) for i in ids]
    return [(Path(out), ids[0] if to == "bvh" else None)]


def export_poses(poses: Poses, to: str, out, fps: float | None = None, force: bool = False) -> list[Path]:
    """Write ``poses`` (from :func:`read_poses`) as ``to`` (csv, bvh, c3d) to ``out``; returns the files.

    ``fps`` (Hz) overrides the rate read from the timestamps (BVH, C3D). A file that exists is replaced
    only with ``force``. A file in which nobody was ever tracked is an error."""
    to = check_format(to)
    if not poses.person_ids():
        raise ExportError(f"{poses.path} holds no person in its {len(poses.frames)} frames: nothing to export")
    if fps is not None and not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise ExportError(f"expected a positive frame rate in Hz, got {fps!r}")
    outputs = _outputs(poses, to, out)
    existing = [str(path) for path, _ in outputs if path.exists()]
    if existing and not force:
        raise ExportError(f"{', '.join(existing)} exists; pass --force to replace it")
    if to == "csv":
        return [write_csv(poses, outputs[0][0])]
    rate = float(fps) if fps is not None else poses.frame_rate()
    if to == "c3d":
        return [write_c3d(poses, outputs[0][0], rate)]
    from .bvh import write_bvh

    return [write_bvh(poses.track(person_id), path, rate) for path, person_id in outputs]
