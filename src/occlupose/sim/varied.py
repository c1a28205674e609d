"""The ``varied`` suite: scenes drawn at random from a documented distribution (issue 18).

The ``paper`` suite's fifteen scenes were designed by hand and the tracker was tuned on them. This
suite draws rooms, furniture, cameras, sensors, people and their motions from the distribution of
:class:`VariedDistribution` (docs/varied.md lists it with the tags' expected shares), so that a
figure measured on it is a measurement, not a fit. Scene ``i`` of seed ``s`` is drawn from
``numpy.random.default_rng([s, i, attempt])``: the same seed gives the same scenes, byte for byte.

Every drawn scene is checked (:func:`check_scene`): nobody inside furniture, a wall or another
person, feet on the floor or on a seat, everyone inside the room, and everyone in view of some
camera for most of the time they are there. A scene that fails is drawn again (next ``attempt``);
what was rejected, and why, is kept (:class:`DrawnScene.rejected`) and written to ``suite.json``.

Its tags (:func:`measure_tags`) are measured on the drawn scene, not taken from what was intended:
``present_at_start`` (a person in view at frame 0), ``seated_at_start``, ``legs_hidden`` (for 1 s or
more a person's torso is seen while both knees and both ankles are seen by no camera: furniture in
the way or out of the image), ``background_out_of_range`` (over 10 % of some camera's image has
nothing within its sensor's range), ``camera_high`` (a camera 2 m or more above the floor),
``two_people`` (two or more), ``three_people``, ``two_cameras``, ``moved_furniture``, ``dropout``
(someone wears clothing the sensor cannot read), ``still_and_passer``, ``open_side`` and the
sensor (``sensor:<name>``).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .checks import TAGS, check_scene, in_image, measure_tags, seen_by_cameras, tracks
from .scenario import Scenario, ScenarioError, parse_scenario
from .sensor import SENSOR_PRESETS
from .simulate import build_cameras
from .skeleton import BodyDimensions
from .suite import Choreography

__all__ = ["VariedDistribution", "DrawnScene", "draw_scene", "varied_scenes", "check_scene", "measure_tags", "render_varied",
           "scenario_toml", "TAGS"]

#: Furniture that hides a standing person's legs when they walk behind it (solid below its top).
LEG_OCCLUDERS = ("desk", "counter", "couch", "armchair", "bed")
SEATS = ("chair", "couch", "armchair")
_CELL = 0.1  # floor raster for placing furniture and people (metres)
_BODY_R = 0.3  # a standing person's radius for clearances (metres)
_MAX_ATTEMPTS = 100
_SITUATION_ROUNDS = 5

_M = "bandai_namco_ds1/dataset-1_", "bandai_namco_ds2/dataset-2_"
GESTURE_CLIPS = tuple(_M[1] + n + ".bvh" for n in ("wave-both-hands_normal_001", "wave-right-hand_normal_001", "raise-up-both-hands_normal_001",
                                                 "raise-up-left-hand_normal_001")) + \
    tuple(_M[0] + n + ".bvh" for n in ("bow_normal_001", "bye_normal_001", "guide_normal_001", "respond_normal_001", "call_normal_001"))
BEND_CLIPS = ("hdm05_asfamc/HDM_bd_depositFloorR_001_120.amc", "hdm05_asfamc/HDM_bk_depositFloorR_007_120.amc",
              "hdm05_asfamc/HDM_dg_depositFloorR_013_120.amc")
REACH_CLIPS = ("hdm05_asfamc/HDM_bd_grabHighR_001_120.amc", "hdm05_asfamc/HDM_bk_grabHighR_005_120.amc",
               "hdm05_asfamc/HDM_dg_grabHighR_011_120.amc")
SQUAT_CLIPS = ("hdm05_asfamc/HDM_bd_squat1Reps_001_120.amc", "hdm05_asfamc/HDM_bk_squat1Reps_013_120.amc",
               "hdm05_asfamc/HDM_dg_squat1Reps_025_120.amc")
SIT_CLIPS = tuple(f"skeleton_kinect/joints_s0{k}_e01.txt" for k in range(1, 8))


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


@dataclass(frozen=True, eq=False)
class DrawnScene:
    """A valid scene: its scenario dictionary (as written to ``scenario.toml``), the parsed scenario,
    its measured tags and the attempts rejected before it (``(attempt, reason)``)."""

    data: dict
    scenario: Scenario
    tags: tuple[str, ...]
    rejected: tuple[tuple[int, str], ...] = field(default=())


def _footprint(kind_size_pose, pad: float, xs, ys) -> np.ndarray:
    """Raster mask of a rectangle ``(w, d, x, y, yaw_rad)`` grown by ``pad`` metres."""
    w, d, x, y, yaw = kind_size_pose
    c, s = math.cos(yaw), math.sin(yaw)
    gx, gy = xs[None, :] - x, ys[:, None] - y
    lx, ly = c * gx + s * gy, -s * gx + c * gy
    return (np.abs(lx) <= w / 2 + pad) & (np.abs(ly) <= d / 2 + pad)


def _r(value, digits=3):
    return round(float(value), digits)


# ------------------------------------------------------------------------------ the draw
def draw_situation(rng, dist: VariedDistribution) -> dict:
    """What a scene shows, drawn once per scene (its geometry is drawn again until valid, so a
    situation that is hard to build is not drawn less often than the distribution says)."""
    u = lambda: float(rng.random())
    count = int(rng.choice([1, 2, 3], p=np.array(dist.people_weights) / sum(dist.people_weights)))
    present = u() < dist.p_present_at_start
    seated = present and u() < dist.p_seated_given_present
    situation = {
        "sensor": str(rng.choice(list(dist.sensors))),
        "open_kind": str(rng.choice(["far", "doorway", "corridor"])) if u() < dist.p_open_side else None,
        "corner": u() < dist.p_corner,
        "two_cameras": u() < dist.p_two_cameras,
        "people": count,
        "still_and_passer": count >= 2 and u() < dist.p_still_and_passer,
        "present_at_start": present,
        "seated_at_start": seated,
        "moving_at_start": present and not seated and u() < dist.p_moving_given_present,
        "legs_hidden": u() < dist.p_legs_hidden,
        "moved_furniture": u() < dist.p_moved_furniture,
        "dropout": str(rng.choice(["top", "trousers"])) if u() < dist.p_dropout else None,
    }
    situation["dropout_person"] = int(rng.integers(1, count + 1))
    return situation


class _Draw:
    """One attempt at a scene: a room, its furniture and cameras, then its people."""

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

    # people ------------------------------------------------------------------------------------
    def _draft(self) -> Scenario:
        data = self.scene_dict([])
        return parse_scenario(data, self.name, str(self.motion_dir or "."))

    def _free(self):
        """Raster of where a standing person fits (furniture, walls and the room's edge kept clear)."""
        grow = int(math.ceil(_BODY_R / _CELL))
        from scipy.ndimage import binary_dilation

        free = ~binary_dilation(self.taken & ~self._camera_keepout(), iterations=grow)
        margin = int(math.ceil(0.35 / _CELL))
        free[:margin], free[-margin:], free[:, :margin], free[:, -margin:] = False, False, False, False
        for spec in self.camera_specs:  # nobody stands in front of a camera's lens
            ex, ey, ez = spec["position_m"]
            if ez < 2.1:
                free &= (self.xs[None, :] - ex) ** 2 + (self.ys[:, None] - ey) ** 2 >= 0.7**2
        return free

    def _camera_keepout(self):
        out = np.zeros_like(self.taken)
        for spec in self.camera_specs:
            ex, ey = spec["position_m"][:2]
            out |= (self.xs[None, :] - ex) ** 2 + (self.ys[:, None] - ey) ** 2 < 1.0
        return out

    def _segment_free(self, a, b) -> bool:
        n = max(2, int(np.linalg.norm(np.subtract(b, a)) / 0.05))
        pts = np.linspace(a, b, n)
        ix, iy = (pts[:, 0] / _CELL).astype(int), (pts[:, 1] / _CELL).astype(int)
        ok = (ix >= 0) & (ix < len(self.xs)) & (iy >= 0) & (iy < len(self.ys))
        return bool(ok.all() and self.free[iy, ix].all())

    def people(self):
        self.motion_rng = np.random.default_rng([self.seed, 0])  # as :class:`.simulate.Simulation` draws them
        self.draft = self._draft()
        self.cams, self.sensors = build_cameras(self.draft)
        self.boxes = np.concatenate([f.boxes_at(0.0) for f in self.draft.furniture]) if self.draft.furniture else np.zeros((0, 7))
        self.free = self._free()
        cells = np.argwhere(self.free)
        if len(cells) < 10:
            raise ScenarioError("no free floor for a person")
        self.cells_xy = np.column_stack([self.xs[cells[:, 1]], self.ys[cells[:, 0]]])
        torso = np.column_stack([self.cells_xy, np.full(len(cells), 1.1)])
        head = np.column_stack([self.cells_xy, np.full(len(cells), 1.5)])
        self.visible_cell = seen_by_cameras(self.cams, self.sensors, torso, self.boxes) & seen_by_cameras(self.cams, self.sensors, head, np.zeros((0, 7)))
        imaged = np.zeros(self.free.shape, dtype=bool)  # a standing torso there is in some image: grown by 0.3 m
        imaged[cells[:, 0], cells[:, 1]] = np.any([in_image(c, s, torso) for c, s in zip(self.cams, self.sensors)], axis=0)
        from scipy.ndimage import binary_dilation

        self.outside_cell = ~binary_dilation(imaged, iterations=3)[cells[:, 0], cells[:, 1]]
        if self.visible_cell.sum() < 5:
            raise ScenarioError("the cameras see almost no free floor")
        d = self.dist
        count = self.situation["people"]
        self.plans = []
        self.blocked = np.zeros(len(self.cells_xy), dtype=bool)  # cells kept clear of people's plans
        self.other_side = None
        still_passer = self.situation["still_and_passer"]
        bodies = [BodyDimensions(_r(self.uniform(d.height_m), 2), _r(self.uniform(d.girth), 2)) for _ in range(count)]
        if still_passer:
            pair = self._still_and_passer(bodies[0], bodies[1])
            if pair is None:
                raise ScenarioError("no free path passing the person standing still")
            self.plans += pair
            self.intent.add("still_and_passer")
        wanderers = range(len(self.plans) + 1, count + 1)
        edges = np.quantile(self.cells_xy[:, 0], np.linspace(0, 1, len(wanderers) + 1)) if len(wanderers) > 1 else None
        for k, pid in enumerate(wanderers):  # with several, each keeps to its own strip of the floor (no collisions)
            # strips 0.5 m apart
            self.strip = None if edges is None else (self.cells_xy[:, 0] >= edges[k] + (0.25 if k > 0 else -1.0)) & \
                (self.cells_xy[:, 0] <= edges[k + 1] - (0.25 if k < len(wanderers) - 1 else -1.0))
            if self.other_side is not None:  # beside a still person and a passer: the passer's other side
                self.strip = self.other_side
            self.plans.append(self._wanderer(pid, bodies[pid - 1], first=pid == 1))
        self.strip = None
        if self.situation["dropout"] is not None:
            self.plans[self.situation["dropout_person"] - 1]["dark_clothing"] = self.situation["dropout"]

    def _cell(self, where, near=None, far_from=()):
        """A free cell's centre (x, y): ``where`` True = seen by a camera, None = anywhere, or a mask."""
        if where is None:
            mask = np.ones(len(self.cells_xy), dtype=bool)
        elif isinstance(where, np.ndarray):
            mask = where.copy()
        else:
            mask = self.visible_cell.copy()
        if self.strip is not None:
            mask &= self.strip
        mask &= ~self.blocked
        for other in far_from:
            mask &= np.linalg.norm(self.cells_xy - other, axis=1) > 1.0
        if not mask.any():
            raise ScenarioError("no free floor to start on")
        idx = np.flatnonzero(mask)
        if near is not None:  # among the closest few to ``near``
            dist = np.linalg.norm(self.cells_xy[idx] - near, axis=1)
            idx = idx[np.argsort(dist)[:8]]
        return self.cells_xy[int(self.rng.choice(idx))].copy()

    def _starts_taken(self):
        return [p["_start"] for p in self.plans]

    def _choreo(self, body, xy, yaw_deg) -> Choreography:
        # procedural motions from the generator the simulation will use, in its order (person by
        # person, segment by segment), so the rendered motions are the planned ones
        c = Choreography(self.draft, body, self.motion_rng, xy, yaw_deg)
        c.keep_fallback = True
        return c

    def _face_camera_yaw(self, xy) -> float:
        eye = self.cams[0].T_world_camera[:2, 3]
        return math.degrees(math.atan2(eye[1] - xy[1], eye[0] - xy[0])) + self.uniform((-60, 60))

    def _plan(self, pid, body, c: Choreography, start) -> dict:
        return {"id": pid, "height_m": body.height_m, "girth": body.girth, "segments": c.segments, "_start": start, "_motions": c.motions}

    def _still_and_passer(self, still_body, passer_body):
        """Person 1 stands still in view; person 2 walks past in front of or behind them (seen from
        camera 0), 0.7-1.4 m away along the line of sight; ``None`` when no such path is free."""
        eye = self.cams[0].T_world_camera[:2, 3]
        seats = self._seat_in_view() if self.situation["seated_at_start"] else []
        if self.situation["seated_at_start"] and not seats:
            raise ScenarioError("no seat in view to start seated on")
        for _ in range(40):
            seat = seats[int(self.rng.integers(len(seats)))] if seats else None
            xy = seat.seat_point(0.0)[0][:2] if seat is not None else self._cell(True)
            u = (xy - eye) / np.linalg.norm(xy - eye)
            n = np.array([-u[1], u[0]])
            q = xy + u * float(self.rng.choice([-1.0, 1.0])) * self.uniform((0.7, 1.4))
            if not self._inside_free(q):
                continue
            reach = []  # how far the free floor goes from q along -n and +n (at most 2 m)
            for sign in (-1.0, 1.0):
                steps = 0
                while steps < 20 and self._inside_free(q + sign * n * _CELL * (steps + 1)):
                    steps += 1
                reach.append(steps * _CELL)
            if min(reach) < 0.6:
                continue
            a, b = q - n * self.uniform((0.6, reach[0])), q + n * self.uniform((0.6, reach[1]))
            if self.rng.random() < 0.5:
                a, b = b, a
            if not self._segment_free(a, b):
                continue
            still = self._choreo(still_body, xy, self._face_camera_yaw(xy))
            if seat is not None:  # seated still the whole time
                still._add({"motion": "sit_still", "seat": seat.name, "params": {"seat_height_m": seat.seat_height,
                                                                               "duration_s": self.duration + 1.0}})
                self.intent.add("seated_at_start")
            else:
                still.idle(self.duration + 1.0)
            # nobody comes within 0.6 m of the still person later; the passer stays on its side of the
            # line of sight through them, anyone else on the other side
            self.blocked |= np.linalg.norm(self.cells_xy - xy, axis=1) < 0.6
            near_x, near_y = np.meshgrid(self.xs, self.ys)
            self.free &= (near_x - xy[0]) ** 2 + (near_y - xy[1]) ** 2 >= 0.6**2
            side = (self.cells_xy - xy) @ n
            self.strip = side * float(np.dot(b - xy, n)) > 0
            self.other_side = ~self.strip
            passer = self._choreo(passer_body, a, math.degrees(math.atan2(*(b - a)[::-1])))
            passer.walk(b, speed=_r(self.uniform((0.9, 1.3)), 2))
            self._activities(passer, passer_body)
            self.strip = None
            return [self._plan(1, still_body, still, xy), self._plan(2, passer_body, passer, a)]
        return None

    def _inside_free(self, xy) -> bool:
        ix, iy = int(xy[0] / _CELL), int(xy[1] / _CELL)
        return 0 <= ix < len(self.xs) and 0 <= iy < len(self.ys) and bool(self.free[iy, ix])

    def _seat_in_view(self):
        seats = []
        for f in self.draft.furniture:
            if f.kind in SEATS and not f.moves:
                point, _ = f.seat_point(0.0)
                if seen_by_cameras(self.cams, self.sensors, [point + [0, 0, 0.6]], np.zeros((0, 7)))[0]:
                    seats.append(f)
        return seats

    def _wanderer(self, pid, body, first: bool) -> dict:
        c = None
        if first and self.situation["present_at_start"]:
            seats = self._seat_in_view()
            if self.situation["seated_at_start"] and not seats:
                raise ScenarioError("no seat in view to start seated on")
            if self.situation["seated_at_start"]:
                seat = seats[int(self.rng.integers(len(seats)))]
                c = self._choreo(body, seat.position_m, 0.0)
                c._add({"motion": "sit_still", "seat": seat.name, "params": {"seat_height_m": seat.seat_height,
                                                                           "duration_s": _r(self.uniform((2.0, 0.8 * self.duration)), 2)}})
                c._add({"motion": "stand_up", "seat": seat.name, "params": {"seat_height_m": seat.seat_height}})
                self.intent.add("seated_at_start")
                start = np.array(seat.position_m)
            else:
                start = self._cell(True, far_from=self._starts_taken())
                c = self._choreo(body, start, self._face_camera_yaw(start))
                if not self.situation["moving_at_start"]:
                    c.idle(_r(self.uniform((1.5, 0.6 * self.duration)), 2))
        else:  # outside every image, near its edge (anywhere when the cameras see the whole floor)
            visible = self.visible_cell if self.strip is None or not (self.visible_cell & self.strip).any() \
                else self.visible_cell & self.strip
            target = self.cells_xy[visible][int(self.rng.integers(visible.sum()))]
            try:
                start = self._cell(self.outside_cell, near=target, far_from=self._starts_taken())
            except ScenarioError:
                start = self._cell(None, far_from=self._starts_taken())
            c = self._choreo(body, start, math.degrees(math.atan2(target[1] - start[1], target[0] - start[0])) + self.uniform((-30, 30)))
            if not (first and self.legs_intent):  # walk into view first (the legs-hidden path does that itself)
                self._walk_into_view(c, visible)
        if first and self.legs_intent:
            self._behind_occluder(c)
        self._activities(c, body)
        return self._plan(pid, body, c, start)

    def _walk_into_view(self, c: Choreography, visible: np.ndarray) -> None:
        """Walk from outside the images to the nearest of a few cells seen by a camera, 1-4 m away."""
        idx = np.flatnonzero(visible & ~self.blocked)
        dist = np.linalg.norm(self.cells_xy[idx] - c.xy, axis=1)
        for k in idx[np.argsort(dist)][:60]:
            target = self.cells_xy[k]
            if np.linalg.norm(target - c.xy) > 0.8 and self._segment_free(c.xy, target):
                beyond = target + (target - c.xy) / np.linalg.norm(target - c.xy) * self.uniform((0.5, 1.5))
                end = beyond if self._inside_free(beyond) and self._segment_free(target, beyond) else target
                c.walk(end, speed=_r(self.uniform((0.9, 1.3)), 2))
                return

    def _behind_occluder(self, c: Choreography):
        eye = self.cams[0].T_world_camera[:2, 3]
        for f in self.draft.furniture:
            if f.kind not in LEG_OCCLUDERS:
                continue
            centre = np.array(f.position_m)
            u = (centre - eye) / np.linalg.norm(centre - eye)
            n = np.array([-u[1], u[0]])
            extent = 0.5 * max(f.size[0], f.size[1])
            for back in (0.45, 0.6, 0.8):
                a = centre + u * (extent * 0.8 + back) - n * extent * 0.5
                b = centre + u * (extent * 0.8 + back) + n * extent * 0.5
                if self.rng.random() < 0.5:
                    a, b = b, a
                if self._inside_free(a) and self._inside_free(b) and self._segment_free(a, b) and self._segment_free(c.xy, a):
                    c.walk(a, b, speed=_r(self.uniform((0.8, 1.2)), 2))
                    if self.rng.random() < 0.5:
                        self._gesture(c)
                    return
        return

    def _gesture(self, c: Choreography):
        c.clip(str(self.rng.choice(GESTURE_CLIPS)), {"motion": "idle", "params": {"duration_s": 3.0}})

    def _walk_target(self, c: Choreography, jog=False):
        for _ in range(40):
            prefer_visible = self.rng.random() < 0.85
            mask = self.visible_cell.copy() if prefer_visible else np.ones(len(self.cells_xy), bool)
            if self.strip is not None:
                mask &= self.strip
            idx = np.flatnonzero(mask & ~self.blocked)
            if len(idx) == 0:
                return None
            target = self.cells_xy[int(self.rng.choice(idx))]
            dist = np.linalg.norm(target - c.xy)
            if (1.5 if jog else 0.8) < dist < 5.0 and self._segment_free(c.xy, target):
                return target
        return None

    def _activities(self, c: Choreography, body):
        seated = False
        while c.t < self.duration:
            choice = self.rng.choice(["walk", "gesture", "idle", "bend", "reach", "squat", "jog", "sit"],
                                     p=[0.34, 0.16, 0.1, 0.1, 0.08, 0.05, 0.07, 0.1])
            if choice in ("walk", "jog"):
                target = self._walk_target(c, jog=choice == "jog")
                if target is None:
                    c.idle(2.0)
                elif choice == "jog":
                    c.walk(target, jog=True, speed=_r(self.uniform((1.9, 2.6)), 2))
                else:
                    c.walk(target, speed=_r(self.uniform((0.9, 1.4)), 2))
            elif choice == "gesture":
                self._gesture(c)
            elif choice == "idle":
                c.idle(_r(self.uniform((1.0, 4.0)), 2))
            elif choice == "bend":
                if self.rng.random() < 0.5:
                    c.clip(str(self.rng.choice(BEND_CLIPS)), {"motion": "bend", "params": {"distance_m": 0.3, "height_m": 0.05}})
                else:
                    c.bend(_r(self.uniform((0.25, 0.45)), 2), _r(self.uniform((0.05, 0.4)), 2))
            elif choice == "reach":
                if self.rng.random() < 0.5:
                    c.clip(str(self.rng.choice(REACH_CLIPS)), {"motion": "idle", "params": {"duration_s": 2.0}})
                else:
                    yaw = c.yaw + self.uniform((-0.5, 0.5))
                    target = [*(c.xy + 0.55 * np.array([math.cos(yaw), math.sin(yaw)])), self.uniform((0.9, 1.8))]
                    c.reach(target, str(self.rng.choice(["left", "right"])))
            elif choice == "squat":
                c.clip(str(self.rng.choice(SQUAT_CLIPS)), {"motion": "bend", "params": {"distance_m": 0.3, "height_m": 0.3}})
            elif choice == "sit" and not seated:
                seats = [f for f in self.draft.furniture if f.kind in SEATS and not f.moves]
                if seats:
                    seat = seats[int(self.rng.integers(len(seats)))]
                    stand, _ = c._seat_front(seat.name)
                    if self._inside_free(stand) and self._segment_free(c.xy, stand):
                        seated = True
                        if seat.kind == "chair" and self.rng.random() < 0.5:
                            c.sit_clip(str(self.rng.choice(SIT_CLIPS)), seat.name, hold_s=3.0)
                        else:
                            c.sit(seat.name, _r(self.uniform((1.0, 5.0)), 2))

    def scene_dict(self, people) -> dict:
        return {"name": self.name, "description": "a scene of the varied suite (occlupose.sim.varied)", "duration_s": self.duration,
                "fps": 30.0, "seed": self.seed, "room": {"size_m": list(self.size), **({"open_sides": self.open_sides} if self.open_sides else {})},
                "furniture": [dict(f) for f in self.furniture], "cameras": [dict(c) for c in self.camera_specs],
                "people": [{k: v for k, v in p.items() if not k.startswith("_")} for p in people]}


def _clean(value):
    """JSON/TOML-safe copy: numpy scalars to Python, floats rounded, None dropped."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return round(float(value), 4)
    return value


# ------------------------------------------------------------------------------ the suite
def draw_scene(index: int, seed: int, quick: bool = False, motion_dir=None, dist: VariedDistribution = VariedDistribution()) -> DrawnScene:
    """Scene ``index`` of the varied suite of ``seed``: its situation drawn from ``default_rng([seed, index])``,
    its geometry from ``default_rng([seed, index, attempt])`` for attempt 1, 2, ... until valid (at most
    100). A situation that no geometry realises in 100 attempts is drawn again (``default_rng([seed,
    index, 0, round])``, at most 5 rounds); every rejected attempt is kept with its reason."""
    name = f"varied{index:03d}"
    duration = 5.0 if quick else 20.0
    rejected = []
    for round_ in range(_SITUATION_ROUNDS):
        situation = draw_situation(np.random.default_rng([seed, index] if round_ == 0 else [seed, index, 0, round_]), dist)
        for attempt in range(_MAX_ATTEMPTS):
            rng = np.random.default_rng([seed, index, attempt + 1] if round_ == 0 else [seed, index, attempt + 1, round_])
            draw = _Draw(rng, dist, situation, name, duration, int(rng.integers(0, 2**31)), motion_dir)
            try:
                draw.room()
                draw.cameras()
                draw.furnish()
                draw.people()
                data = _clean(draw.scene_dict(draw.plans))
                scenario = parse_scenario(data, name, str(motion_dir or "."))
                positions, present = tracks(scenario, [plan["_motions"] for plan in draw.plans])
                problems = check_scene(scenario, positions, present)
            except ValueError as exc:  # ScenarioError, or a motion that cannot be made (a path turning back on itself)
                problems = [str(exc)]
            if problems:
                rejected.append((round_ * _MAX_ATTEMPTS + attempt, problems[0]))
                continue
            tags = measure_tags(scenario, positions, present, draw.intent)
            data["tags"] = list(tags)
            return DrawnScene(data, parse_scenario(data, name, str(motion_dir or ".")), tags, tuple(rejected))
    raise ScenarioError(f"{name} (seed {seed}): no valid scene in {_SITUATION_ROUNDS} situations of {_MAX_ATTEMPTS} attempts; "
                        f"last: {rejected[-1][1]}")


def varied_scenes(count: int, seed: int, quick: bool = False, motion_dir=None, dist: VariedDistribution = VariedDistribution()) -> list[DrawnScene]:
    """The ``count`` scenes of the varied suite of ``seed`` (drawing and checking only, no rendering)."""
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"Expected count an integer >= 1, got {count!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"Expected seed an integer >= 0, got {seed!r}")
    return [draw_scene(i, int(seed), quick, motion_dir, dist) for i in range(int(count))]


def scenario_toml(scene: DrawnScene) -> str:
    import tomli_w

    return tomli_w.dumps(scene.data)


def render_varied(out_dir, count: int, seed: int, quick: bool = False, motion_dir=None, progress: bool = True,
                  dist: VariedDistribution = VariedDistribution(), jobs: int = 1) -> list[Path]:
    """Draw and render the varied suite into ``out_dir/<scene>`` (each with its ``scenario.toml``), and
    ``out_dir/suite.json`` (the distribution, every scene's tags and the rejected draws). ``jobs``:
    worker processes rendering scenes side by side (the files do not depend on it)."""
    from .simulate import simulate_many
    from ..io.sequence import _atomic_write_text

    out = Path(out_dir)
    scenes = varied_scenes(count, seed, quick, motion_dir, dist)
    out.mkdir(parents=True, exist_ok=True)
    folders = simulate_many([(s.scenario, out / s.scenario.name, {"scenario.toml": scenario_toml(s)}) for s in scenes],
                            jobs, progress)
    reasons: dict[str, int] = {}
    for scene in scenes:
        for _, reason in scene.rejected:
            key = re.sub(r"\[[-\d., ]+\]", "[...]", reason.split(" at ")[0].split(" (")[0])  # numbers and lists of them
            key = re.sub(r"-?\d+(\.\d+)?", "N", key)
            reasons[key] = reasons.get(key, 0) + 1
    summary = {"suite": "varied", "seed": int(seed), "count": int(count), "quick": bool(quick), "distribution": _clean(asdict(dist)),
               "scenes": [{"name": s.scenario.name, "tags": list(s.tags), "rejected": [list(r) for r in s.rejected]} for s in scenes],
               "rejected": sum(len(s.rejected) for s in scenes), "rejected_by_reason": dict(sorted(reasons.items()))}
    _atomic_write_text(out / "suite.json", json.dumps(summary, indent=1) + "\n")
    return folders
