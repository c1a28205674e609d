"""The native sequence format: what the simulator writes and the tracker reads.

A sequence is a folder::

    sequence.toml                  fps, frame_count, cameras, optional grid box
    depth/<camera>/<frame:06d>.png uint16 depth in stored units (millimetres), 0 = no reading
    timestamps.csv                 optional: frame,timestamp_s (strictly increasing)
    groundtruth/joints.csv         optional: frame,person,joint,x,y,z,visible (world metres)

Frames are read lazily, one at a time. A frame whose depth image is bad is skipped with a warning
and counted (``SequenceReader.skipped``); with ``strict=True`` it raises instead.
"""

from __future__ import annotations

import csv
import json
import math
import os
import tempfile
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..camera import Camera, Intrinsics
from ..errors import SequenceFormatError
from ..grid import GridBox
from ..joints import JOINT_INDEX, JOINT_NAMES, N_JOINTS
from .depth_png import depth_units_from_metres, write_depth_png
from .recording import DepthRecording, GroundTruth, SequenceInfo

__all__ = ["SequenceReader", "SequenceWriter", "read_sequence_info", "read_groundtruth", "FORMAT_NAME", "FORMAT_VERSION"]

FORMAT_NAME = "occlupose-sequence"
FORMAT_VERSION = 1
#: Upper bound on ``frame_count``: about 38 days at 30 fps; keeps a corrupt header from allocating wildly.
MAX_FRAMES = 100_000_000
_GT_HEADER = ["frame", "person", "joint", "x", "y", "z", "visible"]


# ----------------------------------------------------------------------------------- parsing
def _field(table: dict, key: str, kinds, path: Path, where: str):
    if key not in table:
        raise SequenceFormatError(f"{path}: missing field '{key}' in {where}")
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, kinds):
        names = " or ".join(k.__name__ for k in (kinds if isinstance(kinds, tuple) else (kinds,)))
        raise SequenceFormatError(f"{path}: field '{key}' in {where} must be {names}, got {type(value).__name__} {value!r}")
    if isinstance(value, int) and float in (kinds if isinstance(kinds, tuple) else (kinds,)):
        try:
            float(value)
        except OverflowError:
            raise SequenceFormatError(f"{path}: field '{key}' in {where} must be a number within float range, got {value!r}") from None
    return value


def _numbers(value, shape, key: str, path: Path, where: str) -> np.ndarray:
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise SequenceFormatError(f"{path}: field '{key}' in {where} must be numbers with shape {shape}, got {value!r}") from None
    if array.shape != shape or not np.all(np.isfinite(array)):
        raise SequenceFormatError(f"{path}: field '{key}' in {where} must be finite numbers with shape {shape}, got {value!r}")
    return array


def _distortion(value, path: Path, where: str) -> tuple[float, ...]:
    """5 (Brown-Conrady: k1 k2 p1 p2 k3) or 8 (rational: ... k4 k5 k6) coefficients, OpenCV's order."""
    shape = (8,) if isinstance(value, list) and len(value) == 8 else (5,)
    return tuple(_numbers(value, shape, "distortion", path, where))


def _parse_camera(table, index: int, path: Path) -> Camera:
    where = f"[[cameras]] entry {index}"
    if not isinstance(table, dict):
        raise SequenceFormatError(f"{path}: {where} must be a table, got {type(table).__name__}")
    number = (int, float)
    try:
        intrinsics = Intrinsics(
            fx=float(_field(table, "fx", number, path, where)),
            fy=float(_field(table, "fy", number, path, where)),
            cx=float(_field(table, "cx", number, path, where)),
            cy=float(_field(table, "cy", number, path, where)),
            width=_field(table, "width", int, path, where),
            height=_field(table, "height", int, path, where),
            distortion=_distortion(table.get("distortion", [0.0] * 5), path, where),
        )
        transform = _numbers(_field(table, "T_world_camera", list, path, where), (4, 4), "T_world_camera", path, where)
        return Camera(
            name=_field(table, "name", str, path, where),
            intrinsics=intrinsics,
            T_world_camera=transform,
            depth_scale=float(_field(table, "depth_scale", number, path, where)),
        )
    except SequenceFormatError:
        raise
    except ValueError as exc:
        raise SequenceFormatError(f"{path}: {where}: {exc}") from None


def read_sequence_info(folder) -> SequenceInfo:
    """Parse and validate ``folder/sequence.toml``."""
    path = Path(folder) / "sequence.toml"
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SequenceFormatError(f"{path}: missing; a sequence folder needs a sequence.toml") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SequenceFormatError(f"{path}: cannot be read as UTF-8 text ({exc})") from None
    try:
        doc = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer beyond Python's int-string digit limit
        raise SequenceFormatError(f"{path}: not valid TOML ({exc})") from None
    if doc.get("format", FORMAT_NAME) != FORMAT_NAME:
        raise SequenceFormatError(f"{path}: field 'format' must be {FORMAT_NAME!r}, got {doc.get('format')!r}")
    version = doc.get("version", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise SequenceFormatError(f"{path}: field 'version' must be {FORMAT_VERSION}, got {version!r}")
    fps = float(_field(doc, "fps", (int, float), path, "the top level"))
    if not (math.isfinite(fps) and 0 < fps <= 10000):
        raise SequenceFormatError(f"{path}: field 'fps' must be in (0, 10000], got {fps}")
    frame_count = _field(doc, "frame_count", int, path, "the top level")
    if not 0 <= frame_count <= MAX_FRAMES:
        raise SequenceFormatError(f"{path}: field 'frame_count' must be in 0..{MAX_FRAMES:,}, got {frame_count}")
    cameras_doc = _field(doc, "cameras", list, path, "the top level")
    if not cameras_doc:
        raise SequenceFormatError(f"{path}: field 'cameras' must list at least one camera")
    cameras = tuple(_parse_camera(table, i, path) for i, table in enumerate(cameras_doc))
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise SequenceFormatError(f"{path}: camera names must be distinct, got {names}")
    grid = None
    if "grid" in doc:
        table = _field(doc, "grid", dict, path, "the top level")
        try:
            grid = GridBox(
                tuple(_numbers(_field(table, "min_m", list, path, "[grid]"), (3,), "min_m", path, "[grid]")),
                tuple(_numbers(_field(table, "max_m", list, path, "[grid]"), (3,), "max_m", path, "[grid]")),
                float(_field(table, "resolution_m", (int, float), path, "[grid]")),
            )
        except SequenceFormatError:
            raise
        except ValueError as exc:
            raise SequenceFormatError(f"{path}: [grid]: {exc}") from None
    return SequenceInfo(fps, frame_count, cameras, grid)


def _read_timestamps(path: Path, frame_count: int) -> np.ndarray:
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise SequenceFormatError(f"{path}: cannot be read as CSV ({exc})") from None
    if not rows or [c.strip() for c in rows[0]] != ["frame", "timestamp_s"]:
        raise SequenceFormatError(f"{path}: first line must be 'frame,timestamp_s', got {rows[0] if rows else 'an empty file'}")
    stamps = np.full(frame_count, np.nan)
    for line, row in enumerate(rows[1:], start=2):
        try:
            frame, stamp = int(row[0]), float(row[1])
        except (IndexError, ValueError):
            raise SequenceFormatError(f"{path}: line {line}: expected 'frame,timestamp_s' as an integer and a number, got {row}") from None
        if not 0 <= frame < frame_count or not math.isfinite(stamp):
            raise SequenceFormatError(f"{path}: line {line}: expected a frame in 0..{frame_count - 1} and a finite time, got {row}")
        stamps[frame] = stamp
    if np.isnan(stamps).any():
        missing = int(np.flatnonzero(np.isnan(stamps))[0])
        raise SequenceFormatError(f"{path}: expected a timestamp for each of the {frame_count} frames, frame {missing} has none")
    steps = np.diff(stamps)
    if (steps <= 0).any():
        bad = int(np.flatnonzero(steps <= 0)[0])
        raise SequenceFormatError(
            f"{path}: timestamps must be strictly increasing, frame {bad + 1} has {stamps[bad + 1]} after {stamps[bad]}"
        )
    return stamps


def read_groundtruth(path, frame_count: int) -> GroundTruth:
    """Parse ``groundtruth/joints.csv`` into a :class:`GroundTruth` over ``frame_count`` frames."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise SequenceFormatError(f"{path}: cannot be read as CSV ({exc})") from None
    if not rows or [c.strip() for c in rows[0]] != _GT_HEADER:
        raise SequenceFormatError(f"{path}: first line must be '{','.join(_GT_HEADER)}', got {rows[0] if rows else 'an empty file'}")
    parsed = []
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != 7:
            raise SequenceFormatError(f"{path}: line {line}: expected 7 fields, got {len(row)}")
        try:
            frame, person, joint = int(row[0]), int(row[1]), row[2].strip()
            xyz = [float(v) for v in row[3:6]]
            visible = int(row[6])
        except ValueError:
            raise SequenceFormatError(f"{path}: line {line}: expected integers frame, person, visible and numbers x, y, z, got {row}") from None
        if joint not in JOINT_INDEX:
            raise SequenceFormatError(f"{path}: line {line}: unknown joint {joint!r}, expected one of {', '.join(JOINT_NAMES)}")
        if not 0 <= frame < frame_count:
            raise SequenceFormatError(f"{path}: line {line}: frame {frame} outside 0..{frame_count - 1}")
        if visible not in (0, 1) or not all(math.isfinite(v) for v in xyz):
            raise SequenceFormatError(f"{path}: line {line}: expected finite x, y, z and visible 0 or 1, got {row}")
        parsed.append((frame, person, JOINT_INDEX[joint], xyz, visible))
    person_ids = tuple(sorted({p for _, p, _, _, _ in parsed}))
    column = {p: i for i, p in enumerate(person_ids)}
    positions = np.full((frame_count, len(person_ids), N_JOINTS, 3), np.nan)
    visible = np.zeros((frame_count, len(person_ids), N_JOINTS), dtype=bool)
    for frame, person, joint, xyz, vis in parsed:
        positions[frame, column[person], joint] = xyz
        visible[frame, column[person], joint] = bool(vis)
    return GroundTruth(person_ids, positions, visible)


# ----------------------------------------------------------------------------------- reading
class SequenceReader(DepthRecording):
    """Lazy reader of a native sequence folder. Iterating yields :class:`Frame` objects.

    ``skipped`` lists ``(frame index, reason)`` for every frame skipped so far.
    """

    def __init__(self, folder, strict: bool = False):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise SequenceFormatError(f"{self.folder}: expected a sequence folder, it does not exist or is not a folder")
        self.info = read_sequence_info(self.folder)
        self.strict = strict
        self.skipped: list[tuple[int, str]] = []
        stamps_path = self.folder / "timestamps.csv"
        if stamps_path.exists():
            self.timestamps_s = _read_timestamps(stamps_path, self.info.frame_count)
        else:
            self.timestamps_s = np.arange(self.info.frame_count) / self.info.fps
        self._check_depth_files()

    def depth_path(self, camera: str, index: int) -> Path:
        return self.folder / "depth" / camera / f"{index:06d}.png"

    def groundtruth(self) -> GroundTruth | None:
        path = self.folder / "groundtruth" / "joints.csv"
        return read_groundtruth(path, self.info.frame_count) if path.exists() else None


# ----------------------------------------------------------------------------------- writing
def _atomic_write_text(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as handle:
            handle.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _toml_value(value) -> str:
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # JSON's string escapes are all valid TOML
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)  # int, or float written so that it reads back exactly


def _dump_toml(doc: dict) -> str:
    """``sequence.toml`` as a person would write it: scalars first, then ``[grid]``, then ``[[cameras]]``
    (matrices inline, one row per line)."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, (dict, list))]
    if "grid" in doc:
        lines += ["", "[grid]"] + [f"{k} = {_toml_value(v)}" for k, v in doc["grid"].items()]
    for camera in doc.get("cameras", []):
        lines += ["", "[[cameras]]"]
        for key, value in camera.items():
            if key == "T_world_camera":
                rows = ",\n    ".join(_toml_value(row) for row in value)
                lines.append(f"{key} = [\n    {rows},\n]")
            else:
                lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def _camera_table(camera: Camera) -> dict:
    k = camera.intrinsics
    table = {"name": camera.name, "width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy,
             "depth_scale": camera.depth_scale, "T_world_camera": camera.T_world_camera.tolist()}
    if k.has_distortion:
        table["distortion"] = list(k.distortion)
    return table


@dataclass
class SequenceWriter:
    """Write a native sequence folder frame by frame; ``sequence.toml`` is written on :meth:`close`.

    The folder must be new or empty: nothing is ever written over an existing recording.
    """

    folder: Path
    fps: float
    cameras: tuple[Camera, ...]
    grid: GridBox | None = None
    _count: int = field(default=0, init=False)
    _stamps: list = field(default_factory=list, init=False)

    def __post_init__(self):
        self.folder = Path(self.folder)
        self.cameras = tuple(self.cameras)
        if not self.cameras:
            raise ValueError("Expected at least one camera")
        names = [camera.name for camera in self.cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"Expected distinct camera names, got {names}")
        if not (isinstance(self.fps, (int, float)) and 0 < self.fps <= 10000):
            raise ValueError(f"Expected fps in (0, 10000], got {self.fps!r}")
        if self.folder.exists() and any(self.folder.iterdir()):
            raise FileExistsError(f"{self.folder}: refusing to write a sequence into a folder that is not empty")
        for camera in self.cameras:
            (self.folder / "depth" / camera.name).mkdir(parents=True, exist_ok=True)

    def write_frame(self, depth_m, timestamp_s: float | None = None) -> int:
        """Append a frame (camera name -> ``(H, W)`` float metres, 0 = no reading); returns its index."""
        if isinstance(depth_m, np.ndarray) and len(self.cameras) == 1:
            depth_m = {self.cameras[0].name: depth_m}
        if not isinstance(depth_m, Mapping):
            raise ValueError(f"Expected a dict of camera name -> depth image, got {type(depth_m).__name__}")
        stamp = self._count / self.fps if timestamp_s is None else float(timestamp_s)
        if not math.isfinite(stamp):
            raise ValueError(f"Expected a finite timestamp in seconds, got {stamp}")
        if self._stamps and not stamp > self._stamps[-1]:
            raise ValueError(f"Expected timestamps to increase, got {stamp} after {self._stamps[-1]}")
        all_units = {}  # validate every image before writing any, so a rejected frame leaves nothing behind
        for camera in self.cameras:
            if camera.name not in depth_m:
                raise ValueError(f"Expected a depth image for camera {camera.name!r}, got images for {sorted(depth_m)}")
            image = np.asarray(depth_m[camera.name])
            if image.shape != camera.shape:
                raise ValueError(f"Expected depth of shape {camera.shape} for camera {camera.name!r}, got {image.shape}")
            all_units[camera.name] = depth_units_from_metres(image, camera.depth_scale, f"depth of camera {camera.name!r}")
        for name, units in all_units.items():
            write_depth_png(self.folder / "depth" / name / f"{self._count:06d}.png", units)
        self._stamps.append(stamp)
        self._count += 1
        return self._count - 1

    def write_groundtruth(self, groundtruth: GroundTruth) -> None:
        path = self.folder / "groundtruth" / "joints.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        lines = [",".join(_GT_HEADER)]
        frames, _, joints, _ = groundtruth.positions_m.shape
        for f in range(frames):
            for p, person in enumerate(groundtruth.person_ids):
                for j in range(joints):
                    x, y, z = groundtruth.positions_m[f, p, j]
                    if not np.all(np.isfinite((x, y, z))):
                        continue  # absent (or partly absent) joints are not written
                    lines.append(f"{f},{person},{JOINT_NAMES[j]},{x:.6f},{y:.6f},{z:.6f},{int(groundtruth.visible[f, p, j])}")
        _atomic_write_text(path, "\n".join(lines) + "\n")

    def close(self) -> None:
        """Write ``sequence.toml`` (and ``timestamps.csv`` when the times are not ``index / fps``)."""
        truth = self.folder / "groundtruth" / "joints.csv"
        if truth.exists():
            read_groundtruth(truth, self._count)  # ground truth must fit the frames written
        doc = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "fps": float(self.fps), "frame_count": self._count,
               "cameras": [_camera_table(c) for c in self.cameras]}
        if self.grid is not None:
            doc["grid"] = {"min_m": list(self.grid.min_m), "max_m": list(self.grid.max_m), "resolution_m": self.grid.resolution_m}
        regular = np.allclose(self._stamps, np.arange(self._count) / self.fps, rtol=0, atol=1e-9)
        if not regular:
            rows = ["frame,timestamp_s"] + [f"{i},{t:.9f}" for i, t in enumerate(self._stamps)]
            _atomic_write_text(self.folder / "timestamps.csv", "\n".join(rows) + "\n")
        _atomic_write_text(self.folder / "sequence.toml", _dump_toml(doc))

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
