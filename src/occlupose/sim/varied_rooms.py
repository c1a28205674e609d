"""The varied suite's distribution and the first half of each draw: the room, its furniture and cameras.

:class:`VariedDistribution` is what :mod:`.varied` draws its scenes from (docs/varied.md lists it).
:class:`_RoomDraw` holds the state of one attempt at a scene and draws its room (with an open side,
when the situation says so), its cameras and its furniture (seats, leg occluders, chairs around tables,
furniture that moves), on a floor raster of ``_CELL`` metres, and writes the scenario dictionary;
:class:`.varied_people._Draw` adds the people.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .scenario import ScenarioError
from .sensor_models import SENSOR_PRESETS

__all__ = ["VariedDistribution"]

#: Furniture that hides a standing person's legs when they walk behind it (solid below its top).
LEG_OCCLUDERS = ("desk", "counter", "couch", "armchair", "bed")
SEATS = ("chair", "couch", "armchair")
_CELL = 0.1  # floor raster for placing furniture and people (metres)


@dataclass(frozen=True)
class VariedDistribution:
    """What the varied suite draws from (ranges are uniform; probabilities per scene unless said).

    Defaults are the dev suite's; docs/varied.md explains each and gives the tags' measured shares.
    """

    room_x_m: tuple[float, float] = (3.0, 9.0)
    room_y_m: tuple[float, float] = (3.0, 7.0)
    room_z_m: tuple[float, float] = (2.4, 3.0)
    p_open_side: float = 0.3  # the wall facing the camera is missing: far (beyond any range), a doorway or a corridor
    p_corner: float = 0.35  # the camera high in a corner, else on the wall
    wall_height_m: tuple[float, float] = (0.5, 2.7)
    corner_height_m: tuple[float, float] = (2.0, 2.7)
    pitch_deg: tuple[float, float] = (0.0, 50.0)  # down; limited so the optical axis meets the floor >= 1.2 m away
    p_two_cameras: float = 0.25
    sensors: tuple[str, ...] = tuple(SENSOR_PRESETS)  # drawn with equal weights
    furniture_per_10m2: float = 1.0  # plus 0-2 more, at least 1
    p_moved_furniture: float = 0.15
    p_dropout: float = 0.2  # one person in dark trousers or a dark top
    people_weights: tuple[float, float, float] = (0.6, 0.3, 0.1)  # 1, 2 or 3 people
    height_m: tuple[float, float] = (1.50, 1.95)
    girth: tuple[float, float] = (0.8, 1.3)
    p_present_at_start: float = 0.45  # the first person is in view at frame 0 ...
    p_seated_given_present: float = 0.35  # ... seated (when a seat is in view), else standing still or moving from frame 0
    p_moving_given_present: float = 0.4
    p_legs_hidden: float = 0.35  # the first person's path goes behind furniture that hides the legs
    p_still_and_passer: float = 0.6  # with two or more people: one stands still while another passes in front or behind

    def __post_init__(self):
        unknown = [s for s in self.sensors if s not in SENSOR_PRESETS]
        if not self.sensors or unknown:
            raise ValueError(f"Expected sensors among {', '.join(SENSOR_PRESETS)}, got {', '.join(self.sensors) or 'none'}")


def _footprint(kind_size_pose, pad: float, xs, ys) -> np.ndarray:
    """Raster mask of a rectangle ``(w, d, x, y, yaw_rad)`` grown by ``pad`` metres."""
    w, d, x, y, yaw = kind_size_pose
    c, s = math.cos(yaw), math.sin(yaw)
    gx, gy = xs[None, :] - x, ys[:, None] - y
    lx, ly = c * gx + s * gy, -s * gx + c * gy
    return (np.abs(lx) <= w / 2 + pad) & (np.abs(ly) <= d / 2 + pad)


def _r(value, digits=3):
    return round(float(value), digits)


class _RoomDraw:
    """The first half of :class:`.varied_people._Draw`: a room, its furniture and cameras."""

    def __init__(self, rng, dist: VariedDistribution, situation: dict, name: str, duration_s: float, seed: int, motion_dir):
        self.rng, self.dist, self.name, self.duration, self.motion_dir = rng, dist, name, duration_s, motion_dir
        self.situation = situation
        self.strip = None  # (cells,) bool: the floor a person's plan keeps to, None: anywhere
        self.seed = seed
        self.intent: set[str] = set()

    def uniform(self, pair):
        return float(self.rng.uniform(*pair))

    def room(self):
        x, y, z = (_r(self.uniform(p), 2) for p in (self.dist.room_x_m, self.dist.room_y_m, self.dist.room_z_m))
        self.size = (x, y, z)
        self.xs, self.ys = np.arange(_CELL / 2, x, _CELL), np.arange(_CELL / 2, y, _CELL)
        self.taken = np.zeros((len(self.ys), len(self.xs)), dtype=bool)  # furniture footprints
        self.furniture: list[dict] = []
        self.open_sides, self.open_kind = [], None
        if self.situation["open_kind"] is not None:  # the wall facing the camera
            self.open_kind = self.situation["open_kind"]
            self.open_sides = ["y+"]
            if self.open_kind != "far":
                gap = self.uniform((0.8, 1.0) if self.open_kind == "doorway" else (1.3, 2.0))
                centre = self.uniform((0.3 * x, 0.7 * x))
                left, right = centre - gap / 2, x - (centre + gap / 2)
                for k, (w, cx) in enumerate(((left, left / 2), (right, x - right / 2))):
                    if w > 0.1:
                        self._put({"type": "wall", "name": f"wall{k}", "position_m": [_r(cx), _r(y - 0.05)], "yaw_deg": 0.0,
                                   "size_m": [_r(w - 0.001), 0.1, z]}, pad=0.0)

    def cameras(self):
        x, y, z = self.size
        d = self.dist
        sensor = self.situation["sensor"]
        if self.situation["corner"]:
            side = self.rng.choice([0.12, x - 0.12])
            eye = np.array([side, 0.12, min(self.uniform(d.corner_height_m), z - 0.1)])
        else:
            eye = np.array([self.uniform((0.3 * x, 0.7 * x)), 0.08, min(self.uniform(d.wall_height_m), z - 0.1)])
        target_xy = np.array([x / 2 + self.uniform((-0.15, 0.15)) * x, y * self.uniform((0.45, 0.7))])
        specs = [self._camera("cam0", sensor, eye, target_xy)]
        if self.situation["two_cameras"]:
            wall = self.rng.choice([0.08, x - 0.08])
            eye2 = np.array([wall, self.uniform((0.35 * y, 0.75 * y)), min(self.uniform((1.0, 2.7)), z - 0.1)])
            specs.append(self._camera("cam1", sensor, eye2, np.array([x / 2, y / 2])))
        self.camera_specs = specs
        for spec in specs:  # keep a metre around each camera free
            ex, ey = spec["position_m"][:2]
            self.taken |= (self.xs[None, :] - ex) ** 2 + (self.ys[:, None] - ey) ** 2 < 1.0

    def _camera(self, name, sensor, eye, target_xy) -> dict:
        heading = target_xy - eye[:2]
        heading /= np.linalg.norm(heading)
        max_pitch = math.degrees(math.atan2(eye[2], 1.2))
        pitch = math.radians(min(self.uniform(self.dist.pitch_deg), max_pitch))
        look = eye + 2.0 * np.array([math.cos(pitch) * heading[0], math.cos(pitch) * heading[1], -math.sin(pitch)])
        return {"name": name, "sensor": sensor, "position_m": [_r(v) for v in eye], "look_at_m": [_r(v) for v in look]}

    # furniture ---------------------------------------------------------------------------------
    def _fits(self, w, dep, x, y, yaw, pad) -> bool:
        corners = np.array([[-w / 2, -dep / 2], [w / 2, -dep / 2], [w / 2, dep / 2], [-w / 2, dep / 2]])
        c, s = math.cos(yaw), math.sin(yaw)
        world = corners @ np.array([[c, s], [-s, c]]) + [x, y]
        if (world < 0.02).any() or (world[:, 0] > self.size[0] - 0.02).any() or (world[:, 1] > self.size[1] - 0.02).any():
            return False
        return not (_footprint((w, dep, x, y, yaw), pad, self.xs, self.ys) & self.taken).any()

    def _put(self, item: dict, pad: float = 0.0) -> dict:
        from .furniture import DEFAULT_SIZES

        w, dep, _ = item.get("size_m", DEFAULT_SIZES[item["type"]])
        x, y = item["position_m"]
        self.taken |= _footprint((w, dep, x, y, math.radians(item["yaw_deg"])), pad, self.xs, self.ys)
        self.furniture.append(item)
        return item

    def _size(self, kind):
        u = self.uniform
        return {"table": [u((0.8, 1.8)), u((0.6, 0.9)), u((0.72, 0.78))], "desk": [u((1.0, 1.6)), u((0.6, 0.8)), u((0.72, 0.78))],
                "couch": [u((1.6, 2.4)), u((0.85, 1.0)), u((0.8, 0.95))], "chair": [0.45, 0.5, u((0.85, 1.0))],
                "box": [u((0.4, 1.0)), u((0.4, 0.7)), u((0.4, 1.0))], "shelf": [u((0.8, 1.2)), 0.35, u((1.2, 2.0))],
                "counter": [u((1.2, 2.6)), u((0.6, 0.65)), u((0.9, 1.1))], "bed": [u((1.4, 1.8)), u((1.95, 2.1)), u((0.45, 0.6))],
                "armchair": [u((0.8, 1.0)), u((0.8, 0.95)), u((0.8, 0.95))], "bookshelf": [u((0.8, 1.2)), u((0.28, 0.38)), u((1.6, 2.1))]}[kind]

    def _place(self, kind, against_wall: bool, near=None, facing=None) -> dict | None:
        x, y, _ = self.size
        size = [_r(v) for v in self._size(kind)]
        w, dep = size[0], size[1]
        for _ in range(60):
            if against_wall:  # back to the side or far wall, front into the room
                wall = self.rng.choice(["x-", "x+"] + ([] if "y+" in self.open_sides else ["y+"]))
                yaw = {"x-": -90.0, "x+": 90.0, "y+": 0.0}[wall]
                if wall == "y+":
                    px, py = self.uniform((w / 2 + 0.03, x - w / 2 - 0.03)), y - dep / 2 - 0.03
                else:
                    py = self.uniform((w / 2 + 0.03, y - w / 2 - 0.03)) if y - w > 0.1 else y / 2
                    px = dep / 2 + 0.03 if wall == "x-" else x - dep / 2 - 0.03
            else:
                yaw = float(self.rng.uniform(0, 360)) if kind in ("couch", "armchair", "chair") else float(self.rng.choice([0.0, 90.0])) + self.uniform((-15, 15))
                if near is not None:
                    px, py = near[0] + self.uniform((-0.6, 0.6)), near[1] + self.uniform((-0.6, 0.6))
                if facing is not None:  # the front (-y of its frame) towards ``facing`` (x, y), give or take 40 deg
                    yaw = math.degrees(math.atan2(facing[1] - py, facing[0] - px)) + 90.0 + self.uniform((-40, 40))
                else:
                    px, py = self.uniform((0.5, x - 0.5)), self.uniform((1.2, y - 0.5))
            if self._fits(w, dep, px, py, math.radians(yaw), 0.6):
                item = {"type": kind, "name": f"{kind}{len(self.furniture)}", "position_m": [_r(px), _r(py)], "yaw_deg": _r(yaw, 1),
                        "size_m": size}
                if kind in SEATS:
                    item["seat_height_m"] = _r(self.uniform((0.40, 0.48)))
                return self._put(item)
        return None

    def furnish(self):
        x, y, _ = self.size
        n = max(1, int(round(x * y / 10.0 * self.dist.furniture_per_10m2)) + int(self.rng.integers(0, 3)))
        self.legs_intent = self.situation["legs_hidden"]
        eye = np.array(self.camera_specs[0]["position_m"][:2])
        look = np.array(self.camera_specs[0]["look_at_m"][:2]) - eye
        look /= np.linalg.norm(look) + 1e-9
        if self.legs_intent:  # a leg occluder in the open, 1.6-4 m in front of the camera
            kind = str(self.rng.choice(["desk", "counter", "couch", "armchair", "bed"], p=[0.25, 0.3, 0.3, 0.05, 0.1]))
            self._place(kind, False, near=eye + look * self.uniform((1.6, min(4.0, max(1.7, 0.7 * y)))))
            n -= 1
        if self.situation["seated_at_start"]:  # a seat in view, 1.5-3.5 m in front of the camera
            kind = str(self.rng.choice(["chair", "couch", "armchair"]))
            self._place(kind, False, near=eye + look * self.uniform((1.5, min(3.5, max(1.6, 0.7 * y)))), facing=eye)
            n -= 1
        kinds = ["table", "desk", "couch", "chair", "box", "shelf", "counter", "bed", "armchair", "bookshelf"]
        weights = np.array([1.2, 0.6, 1.0, 1.4, 0.8, 0.5, 0.7, 0.4, 0.7, 0.6])
        for _ in range(n):
            kind = str(self.rng.choice(kinds, p=weights / weights.sum()))
            wall = kind in ("counter", "bookshelf", "shelf", "bed") or (kind == "couch" and self.rng.random() < 0.4)
            item = self._place(kind, wall)
            if item is not None and kind == "table" and self.rng.random() < 0.6:  # chairs around a table
                for _ in range(int(self.rng.integers(1, 3))):
                    self._chair_at(item)
        self.moved = False
        if self.situation["moved_furniture"]:
            self._move_something()
            if not self.moved:
                raise ScenarioError("no free place to move furniture to")

    def _chair_at(self, table):
        tx, ty = table["position_m"]
        yaw_t = math.radians(table["yaw_deg"])
        side = float(self.rng.choice([-1.0, 1.0]))
        off = side * (table["size_m"][1] / 2 + 0.35)
        px, py = tx - math.sin(yaw_t) * off, ty + math.cos(yaw_t) * off
        yaw = table["yaw_deg"] + (0.0 if side > 0 else 180.0)  # the chair's front faces the table
        if self._fits(0.45, 0.5, px, py, math.radians(yaw), 0.05):
            self._put({"type": "chair", "name": f"chair{len(self.furniture)}", "position_m": [_r(px), _r(py)], "yaw_deg": _r(yaw, 1),
                       "size_m": [0.45, 0.5, 0.9], "seat_height_m": 0.45})

    def _move_something(self):
        movable = [f for f in self.furniture if f["type"] in ("chair", "box", "armchair")]
        item = movable[0] if movable else self._place(str(self.rng.choice(["chair", "box"])), False)
        if item is None:
            return
        w, dep = item["size_m"][:2]
        for _ in range(40):
            x2, y2 = self.uniform((0.5, self.size[0] - 0.5)), self.uniform((1.2, self.size[1] - 0.5))
            yaw2 = item["yaw_deg"] + self.uniform((-60, 60))
            if self._fits(w, dep, x2, y2, math.radians(yaw2), 0.5):
                at = _r(self.duration * self.uniform((0.25, 0.6)), 2)
                item["moves"] = [{"at_s": at, "duration_s": 1.5, "to_position_m": [_r(x2), _r(y2)], "to_yaw_deg": _r(yaw2, 1)}]
                self.taken |= _footprint((w, dep, x2, y2, math.radians(yaw2)), 0.0, self.xs, self.ys)
                self.moved = True
                return

    def scene_dict(self, people) -> dict:
        return {"name": self.name, "description": "a scene of the varied suite (occlupose.sim.varied)", "duration_s": self.duration,
                "fps": 30.0, "seed": self.seed, "room": {"size_m": list(self.size), **({"open_sides": self.open_sides} if self.open_sides else {})},
                "furniture": [dict(f) for f in self.furniture], "cameras": [dict(c) for c in self.camera_specs],
                "people": [{k: v for k, v in p.items() if not k.startswith("_")} for p in people]}
