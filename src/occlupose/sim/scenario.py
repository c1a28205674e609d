"""Scenario files: a room, furniture, cameras and people with motion segments, in TOML.

See the README's "Scenario files" section for the schema and an example. Parsing is strict: an
unknown key, a wrong type, an object outside the room or a camera that looks at nothing is an error
naming the file, the table and the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._validate import read_toml
from ..errors import OcclusionPoseError
from .furniture import DEFAULT_SIZES, Furniture, Move
from .sensor_models import SENSOR_PRESETS

__all__ = ["ScenarioError", "CameraSpec", "Segment", "Person", "Scenario", "load_scenario", "parse_scenario"]


class ScenarioError(OcclusionPoseError, ValueError):
    """A scenario file or dictionary does not follow the schema."""


@dataclass(frozen=True)
class CameraSpec:
    name: str
    sensor: str = "kinect_v1"
    position_m: tuple[float, float, float] | None = None
    look_at_m: tuple[float, float, float] | None = None
    T_world_camera: tuple | None = None
    intrinsics: dict | None = None  # fx, fy, cx, cy, width, height overriding the sensor's


@dataclass(frozen=True)
class Segment:
    """One motion of a person, placed in the room.

    ``motion`` is a procedural motion name (``walk``, ``sit_down``, ...) or ``file``; ``params`` go
    to the procedural motion; ``file`` with optional ``clip`` (``[start_s, end_s]`` in the file) and
    ``speed`` for recorded motion. ``seat`` names a couch or chair: the segment is then placed on
    its seat (position and yaw ignored).
    """

    motion: str
    start_s: float = 0.0
    position_m: tuple[float, float] = (0.0, 0.0)
    yaw_deg: float = 0.0
    params: dict = field(default_factory=dict)
    file: str | None = None
    clip_s: tuple[float, float] | None = None
    speed: float = 1.0
    seat: str | None = None
    fallback: dict | None = None  # a procedural segment used when ``file`` is not found (suites)
    part: str | None = None  # UTKinect takes: sit_down, seated, stand_up or sit


@dataclass(frozen=True)
class Person:
    id: int
    segments: tuple[Segment, ...]
    height_m: float = 1.75
    girth: float = 1.0
    enter_s: float = 0.0
    leave_s: float | None = None
    dark_clothing: str | None = None  # "top" or "trousers": that clothing returns (almost) no depth


@dataclass(frozen=True)
class Scenario:
    name: str
    duration_s: float
    room_size_m: tuple[float, float, float]
    cameras: tuple[CameraSpec, ...]
    people: tuple[Person, ...] = ()
    furniture: tuple[Furniture, ...] = ()
    fps: float = 30.0
    seed: int = 0
    grid_resolution_m: float = 0.05
    description: str = ""
    base_dir: str = "."  # motion files are relative to the scenario file's folder
    open_sides: tuple[str, ...] = ()  # walls not there: "x-", "x+", "y-", "y+" (the room goes on beyond any sensor's range)
    tags: tuple[str, ...] = ()  # situations the scene shows (the varied suite's tags), free text

    @property
    def n_frames(self) -> int:
        return int(round(self.duration_s * self.fps))

    def furniture_named(self, name: str) -> Furniture:
        for item in self.furniture:
            if item.name == name:
                return item
        raise ScenarioError(f"scenario {self.name!r}: no furniture named {name!r} (names: {[f.name for f in self.furniture]})")


# --------------------------------------------------------------------------------- the schema
_NUM = (int, float)


class _Table:
    """Reads one TOML table against a schema: ``{key: (types, required)}``; errors name the place."""

    def __init__(self, data, where: str, schema: dict):
        if not isinstance(data, dict):
            raise ScenarioError(f"{where}: expected a table, got {type(data).__name__}")
        unknown = sorted(set(data) - set(schema))
        if unknown:
            raise ScenarioError(f"{where}: unknown key {unknown[0]!r} (expected one of: {', '.join(sorted(schema))})")
        for key, (types, required) in schema.items():
            if required and key not in data:
                raise ScenarioError(f"{where}: missing key {key!r}")
            if key in data:
                value = data[key]
                if isinstance(value, bool) and bool not in (types if isinstance(types, tuple) else (types,)):
                    raise ScenarioError(f"{where}: {key!r} must be {_names(types)}, got a boolean")
                if not isinstance(value, types):
                    raise ScenarioError(f"{where}: {key!r} must be {_names(types)}, got {type(value).__name__} {value!r}")
                if isinstance(value, float) and not math.isfinite(value):
                    raise ScenarioError(f"{where}: {key!r} must be finite, got {value}")
        self.data, self.where = data, where

    def get(self, key, default=None):
        return self.data.get(key, default)

    def vector(self, key, n, default=None):
        value = self.data.get(key, default)
        if value is None:
            return None
        if not (isinstance(value, (list, tuple)) and len(value) == n and all(isinstance(v, _NUM) and not isinstance(v, bool) for v in value)):
            raise ScenarioError(f"{self.where}: {key!r} must be {n} numbers, got {value!r}")
        if not all(math.isfinite(v) for v in value):
            raise ScenarioError(f"{self.where}: {key!r} must be finite, got {value!r}")
        return tuple(float(v) for v in value)

    def positive(self, key, default=None):
        value = self.data.get(key, default)
        if value is not None and not value > 0:
            raise ScenarioError(f"{self.where}: {key!r} must be > 0, got {value!r}")
        return None if value is None else float(value)


def _names(types) -> str:
    types = types if isinstance(types, tuple) else (types,)
    return " or ".join({"int": "an integer", "float": "a number", "str": "a string", "list": "a list", "dict": "a table"}.get(t.__name__, t.__name__) for t in types)


_TOP = {"name": (str, False), "description": (str, False), "duration_s": (_NUM, True), "fps": (_NUM, False), "seed": (int, False),
        "grid_resolution_m": (_NUM, False), "room": (dict, True), "furniture": (list, False), "cameras": (list, True),
        "people": (list, False), "tags": (list, False)}
_ROOM = {"size_m": (list, True), "open_sides": (list, False)}
OPEN_SIDES = ("x-", "x+", "y-", "y+")
CLOTHING = ("top", "trousers")
_FURNITURE = {"type": (str, True), "name": (str, False), "position_m": (list, True), "yaw_deg": (_NUM, False),
              "size_m": (list, False), "seat_height_m": (_NUM, False), "moves": (list, False)}
_MOVE = {"at_s": (_NUM, True), "duration_s": (_NUM, False), "to_position_m": (list, False), "to_yaw_deg": (_NUM, False)}
_CAMERA = {"name": (str, False), "sensor": (str, False), "position_m": (list, False), "look_at_m": (list, False),
           "T_world_camera": (list, False), "fx": (_NUM, False), "fy": (_NUM, False), "cx": (_NUM, False), "cy": (_NUM, False),
           "width": (int, False), "height": (int, False)}
_PERSON = {"id": (int, False), "height_m": (_NUM, False), "girth": (_NUM, False), "enter_s": (_NUM, False),
           "leave_s": (_NUM, False), "segments": (list, True),
           "dark_clothing": (str, False)}
_SEGMENT = {"motion": (str, True), "start_s": (_NUM, False), "position_m": (list, False), "yaw_deg": (_NUM, False),
            "params": (dict, False), "file": (str, False), "clip_s": (list, False), "speed": (_NUM, False),
            "seat": (str, False), "fallback": (dict, False), "part": (str, False)}
SENSORS = tuple(SENSOR_PRESETS)  # the names a camera's 'sensor' may take


def _parse_furniture(data, index, room) -> Furniture:
    t = _Table(data, f"[[furniture]] {index}", _FURNITURE)
    kind = t.get("type")
    if kind not in DEFAULT_SIZES:
        raise ScenarioError(f"{t.where}: 'type' must be one of {', '.join(DEFAULT_SIZES)}, got {kind!r}")
    moves = []
    for j, m in enumerate(t.get("moves", [])):
        mt = _Table(m, f"{t.where} move {j}", _MOVE)
        moves.append(Move(float(mt.get("at_s")), float(mt.get("duration_s", 1.0)),
                          mt.vector("to_position_m", 2, t.vector("position_m", 2)), float(mt.get("to_yaw_deg", t.get("yaw_deg", 0.0)))))
    size = t.vector("size_m", 3)
    if size is not None and min(size) <= 0:
        raise ScenarioError(f"{t.where}: 'size_m' must be positive, got {size}")
    item = Furniture(kind, t.vector("position_m", 2), float(t.get("yaw_deg", 0.0)), size, t.positive("seat_height_m"),
                     tuple(moves), t.get("name", f"{kind}{index}"))
    for when in [0.0] + [m.at_s + m.duration_s for m in moves]:
        corners = item.footprint_corners(when + 1e-6)
        if (corners < -1e-6).any() or (corners[:, 0] > room[0] + 1e-6).any() or (corners[:, 1] > room[1] + 1e-6).any():
            raise ScenarioError(f"{t.where}: {item.name!r} ({kind}) lies outside the room "
                                f"(footprint x {corners[:, 0].min():.2f}..{corners[:, 0].max():.2f}, y {corners[:, 1].min():.2f}..{corners[:, 1].max():.2f}; "
                                f"room 0..{room[0]} x 0..{room[1]} m) at t = {when:g} s")
    if item.size[2] > room[2]:
        raise ScenarioError(f"{t.where}: {item.name!r} is taller ({item.size[2]} m) than the room ({room[2]} m)")
    return item


def _parse_camera(data, index, room) -> CameraSpec:
    t = _Table(data, f"[[cameras]] {index}", _CAMERA)
    sensor = t.get("sensor", "kinect_v1")
    if sensor not in SENSORS:
        raise ScenarioError(f"{t.where}: 'sensor' must be one of {', '.join(SENSORS)}, got {sensor!r}")
    position, look_at, pose = t.vector("position_m", 3), t.vector("look_at_m", 3), t.get("T_world_camera")
    if pose is None and (position is None or look_at is None):
        raise ScenarioError(f"{t.where}: give either 'position_m' and 'look_at_m', or 'T_world_camera'")
    if pose is not None:
        array = np.asarray(pose, dtype=float) if all(isinstance(r, list) for r in pose) else None
        if array is None or array.shape != (4, 4):
            raise ScenarioError(f"{t.where}: 'T_world_camera' must be a 4x4 list of lists, got {pose!r}")
        position = tuple(array[:3, 3])
    if not all(0 < position[k] < room[k] for k in range(3)):
        raise ScenarioError(f"{t.where}: camera at {list(position)} is outside the room (0..{room[0]}, 0..{room[1]}, 0..{room[2]} m)")
    if look_at is not None and np.linalg.norm(np.subtract(look_at, position)) < 0.1:
        raise ScenarioError(f"{t.where}: 'look_at_m' {list(look_at)} must be at least 0.1 m from the camera position")
    keys = ("fx", "fy", "cx", "cy", "width", "height")
    given = {k: t.get(k) for k in keys if t.get(k) is not None}
    if given and len(given) != len(keys):
        raise ScenarioError(f"{t.where}: explicit intrinsics need all of {', '.join(keys)}, got {', '.join(given)}")
    return CameraSpec(t.get("name", f"cam{index}"), sensor, position, look_at,
                      None if pose is None else tuple(map(tuple, pose)), given or None)


def _parse_segment(data, where) -> Segment:
    t = _Table(data, where, _SEGMENT)
    motion = t.get("motion")
    if motion == "file" and t.get("file") is None:
        raise ScenarioError(f"{where}: motion = 'file' needs a 'file' key")
    if motion != "file" and t.get("file") is not None:
        raise ScenarioError(f"{where}: 'file' is only for motion = 'file', got motion = {motion!r}")
    clip = t.vector("clip_s", 2)
    if clip is not None and not 0 <= clip[0] < clip[1]:
        raise ScenarioError(f"{where}: 'clip_s' must be [start, end] with 0 <= start < end, got {list(clip)}")
    start = float(t.get("start_s", 0.0))
    if start < 0:
        raise ScenarioError(f"{where}: 'start_s' must be >= 0, got {start}")
    return Segment(motion, start, t.vector("position_m", 2, (0.0, 0.0)), float(t.get("yaw_deg", 0.0)), dict(t.get("params", {})),
                   t.get("file"), clip, t.positive("speed", 1.0), t.get("seat"), t.get("fallback"), t.get("part"))


def _parse_person(data, index, room, furniture) -> Person:
    t = _Table(data, f"[[people]] {index}", _PERSON)
    segments = tuple(_parse_segment(s, f"{t.where} segment {j}") for j, s in enumerate(t.get("segments")))
    if not segments:
        raise ScenarioError(f"{t.where}: 'segments' must list at least one motion")
    names = {f.name for f in furniture}
    for j, seg in enumerate(segments):
        if seg.seat is not None and seg.seat not in names:
            raise ScenarioError(f"{t.where} segment {j}: 'seat' names {seg.seat!r}, which is not a furniture name ({sorted(names)})")
        x, y = seg.position_m
        if seg.seat is None and not (0 <= x <= room[0] and 0 <= y <= room[1]):
            raise ScenarioError(f"{t.where} segment {j}: position {list(seg.position_m)} is outside the room (0..{room[0]} x 0..{room[1]} m)")
    height, girth = float(t.get("height_m", 1.75)), float(t.get("girth", 1.0))
    if not 1.0 <= height <= 2.3 or not 0.6 <= girth <= 1.8:
        raise ScenarioError(f"{t.where}: height_m must be in 1.0..2.3 and girth in 0.6..1.8, got {height} and {girth}")
    clothing = t.get("dark_clothing")
    if clothing is not None and clothing not in CLOTHING:
        raise ScenarioError(f"{t.where}: 'dark_clothing' must be one of {', '.join(CLOTHING)}, got {clothing!r}")
    return Person(int(t.get("id", index + 1)), segments, height, girth, float(t.get("enter_s", 0.0)),
                  None if t.get("leave_s") is None else float(t.get("leave_s")), clothing)


def parse_scenario(data: dict, source: str = "scenario", base_dir: str = ".") -> Scenario:
    """Validate a scenario dictionary (as read from TOML) and build a :class:`Scenario`."""
    try:
        t = _Table(data, source, _TOP)
        room_table = _Table(t.get("room"), f"{source} [room]", _ROOM)
        room = room_table.vector("size_m", 3)
        open_sides = room_table.get("open_sides", [])
        if not all(isinstance(v, str) and v in OPEN_SIDES for v in open_sides) or len(set(open_sides)) != len(open_sides):
            raise ScenarioError(f"{source} [room]: 'open_sides' must list distinct sides among {', '.join(OPEN_SIDES)}, got {open_sides!r}")
        tags = t.get("tags", [])
        if not all(isinstance(v, str) and v for v in tags):
            raise ScenarioError(f"{source}: 'tags' must be a list of non-empty strings, got {tags!r}")
        if min(room) < 1.0 or max(room) > 50:
            raise ScenarioError(f"{source} [room]: 'size_m' must be between 1 and 50 m per axis, got {list(room)}")
        furniture = tuple(_parse_furniture(f, i, room) for i, f in enumerate(t.get("furniture", [])))
        if len({f.name for f in furniture}) != len(furniture):
            raise ScenarioError(f"{source}: furniture names must be distinct, got {[f.name for f in furniture]}")
        cameras = tuple(_parse_camera(c, i, room) for i, c in enumerate(t.get("cameras")))
        if not cameras or len({c.name for c in cameras}) != len(cameras):
            raise ScenarioError(f"{source}: 'cameras' must list at least one camera, with distinct names")
        people = tuple(_parse_person(p, i, room, furniture) for i, p in enumerate(t.get("people", [])))
        if len({p.id for p in people}) != len(people):
            raise ScenarioError(f"{source}: person ids must be distinct, got {[p.id for p in people]}")
        duration = t.positive("duration_s")
        fps = t.positive("fps", 30.0)
        scenario = Scenario(t.get("name", Path(source).stem), duration, room, cameras, people, furniture, fps,
                            int(t.get("seed", 0)), t.positive("grid_resolution_m", 0.05), t.get("description", ""), str(base_dir),
                            tuple(open_sides), tuple(tags))
    except ScenarioError:
        raise
    except (TypeError, ValueError) as exc:  # from the dataclasses' own checks
        raise ScenarioError(f"{source}: {exc}") from None
    return scenario


def load_scenario(path) -> Scenario:
    """Read and validate a scenario TOML file."""
    path = Path(path)
    data = read_toml(path, ScenarioError, "scenario file")
    return parse_scenario(data, str(path), str(path.parent))
