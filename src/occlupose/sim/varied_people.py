"""Drawing the people of a varied scene: where they start, their paths and what they do.

:class:`_Draw` completes :class:`.varied_rooms._RoomDraw`: on the free floor left by the furniture
it places one to three people (in view or seated from the first frame, walking in from outside
every image, passing behind a leg occluder or past a person standing still, each on a strip of the
floor of their own), plans their motions with :class:`.suite.Choreography` (walks, jogs, gestures,
bends, reaches, squats, sitting down, recorded clips with procedural fallbacks) from the generator
the simulation will use, and marks the dark clothing the sensor cannot read.
"""

from __future__ import annotations

import math

import numpy as np

from .checks import in_image, seen_by_cameras
from .scenario import Scenario, ScenarioError, parse_scenario
from .simulate import build_cameras
from .skeleton import BodyDimensions
from .suite import Choreography
from .varied_rooms import _CELL, LEG_OCCLUDERS, SEATS, _r, _RoomDraw

_BODY_R = 0.3  # a standing person's radius for clearances (metres)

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


class _Draw(_RoomDraw):
    """One attempt at a scene: a room, its furniture and cameras, then its people."""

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
