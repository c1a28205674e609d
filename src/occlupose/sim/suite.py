"""The built-in ``paper`` suite: 12 sequences mirroring the paper's dataset, plus three extras.

The paper's 12 sequences (IV) show one person doing everyday actions in a room with obstacles, 50 s
each, from one Kinect. Ours (``SEQUENCES``) keep that setting and name what each one tests. Motions
come from the dev clips in ``../shared/data/motion`` where present (Bandai-Namco gestures, CMU and
HDM05 bending and jogging, UTKinect's real sit-down) and from the built-in procedural motions;
where a clip is absent (a user's machine) its procedural fallback is used, with a warning.

Each sequence is written by a :class:`Choreography`: it chains segments, generating each motion to
learn its duration and where it ends, so the next one starts there. It draws the procedural
motions from the same seeded generator, in the same order, as the simulation will, so the
simulation reproduces exactly the motions the choreography planned.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .scenario import Scenario, Segment, parse_scenario
from .simulate import Simulation, _placement, segment_motion, simulate_many
from .skeleton import BodyDimensions, facing_of, pelvis_of

__all__ = ["Choreography", "SEQUENCES", "suite_scenarios", "render_suite", "suite_pictures", "default_motion_dir"]

ROOM = [6.0, 5.0, 2.8]
KINECT = {"name": "kinect", "sensor": "kinect_v1", "position_m": [3.0, 0.25, 1.9], "look_at_m": [3.0, 3.4, 0.8]}
SIDE_KINECT = {"name": "side", "sensor": "kinect_v1", "position_m": [5.75, 2.6, 1.9], "look_at_m": [2.5, 3.4, 0.8]}


def default_motion_dir() -> Path | None:
    """``../shared/data/motion`` beside the working directory or the package's checkout, if present."""
    for base in (Path.cwd(), Path(__file__).resolve().parents[3]):
        candidate = base.parent / "shared" / "data" / "motion"
        if candidate.is_dir():
            return candidate
    return None


class Choreography:
    """Chains one person's segments: each starts where and when the previous one ends."""

    def __init__(self, draft: Scenario, body: BodyDimensions, rng, start_xy, start_yaw_deg: float, start_s: float = 0.0):
        self.draft, self.body, self.rng = draft, body, rng
        self.xy, self.yaw, self.t = np.asarray(start_xy, dtype=float), math.radians(start_yaw_deg), float(start_s)
        self.segments: list[dict] = []
        self.keep_fallback = False  # write each clip's procedural fallback into its segment
        self.motions: list = []  # each segment's motion, in order (what the simulation will generate again)

    def _add(self, entry: dict) -> "Choreography":
        fields = {k: v for k, v in entry.items() if k in Segment.__dataclass_fields__}
        seg = Segment(**{**fields, "start_s": self.t, "position_m": tuple(self.xy), "yaw_deg": math.degrees(self.yaw)})
        if seg.file is not None and not (Path(self.draft.base_dir) / seg.file).exists() and seg.fallback is not None:
            seg = Segment(seg.fallback["motion"], seg.start_s, seg.position_m, seg.yaw_deg, dict(seg.fallback.get("params", {})), seat=seg.seat)
            warnings.warn(f"suite clip {entry['file']} not found under {self.draft.base_dir}; using its procedural fallback")
        motion = segment_motion(seg, self.body, self.draft, self.rng)
        self.motions.append(motion)
        yaw, shift = _placement(seg, self.draft, motion)
        rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        end = motion.positions_m[-1]
        self.xy = pelvis_of(end)[:2] @ rot.T + shift[:2]
        facing = facing_of(end)[:2] @ rot.T
        self.yaw = math.atan2(facing[1], facing[0])
        out = {"motion": seg.motion, "start_s": round(seg.start_s, 6), "params": seg.params}
        if seg.seat is None:
            out.update(position_m=[float(v) for v in seg.position_m], yaw_deg=float(seg.yaw_deg))
        else:
            out["seat"] = seg.seat
        for key in ("file", "clip_s", "part"):
            if getattr(seg, key) is not None:
                out[key] = list(getattr(seg, key)) if key == "clip_s" else getattr(seg, key)
        if self.keep_fallback and seg.fallback is not None:
            out["fallback"] = seg.fallback  # a scenario file that re-renders where the clip is absent
        self.segments.append(out)
        self.t += motion.duration_s / seg.speed
        return self

    def _local(self, points) -> list:
        c, s = math.cos(-self.yaw), math.sin(-self.yaw)
        rel = np.asarray(points, dtype=float) - self.xy
        return [[0.0, 0.0]] + [[round(c * x - s * y, 4), round(s * x + c * y, 4)] for x, y in rel]

    def walk(self, *points, speed=1.1, jog=False):
        return self._add({"motion": "jog" if jog else "walk", "params": {"path_m": self._local(points), "speed_m_s": speed}})

    def turn_to(self, yaw_deg: float):
        delta = (yaw_deg - math.degrees(self.yaw) + 180.0) % 360.0 - 180.0
        return self if abs(delta) < 10 else self._add({"motion": "turn", "params": {"angle_deg": round(delta, 3)}})

    def idle(self, duration_s: float):
        return self._add({"motion": "idle", "params": {"duration_s": duration_s}})

    def _seat_front(self, seat: str):
        """Where to stand (x, y) and face (yaw, rad) to sit down on ``seat``."""
        from .procedural import seated_ankle_x_m

        furniture = self.draft.furniture_named(seat)
        height = furniture.seat_height
        probe = segment_motion(Segment("sit_still", params={"seat_height_m": height, "duration_s": 0.5}), self.body, self.draft,
                               np.random.default_rng(0))  # only its placement is used: no draw from self.rng
        yaw, shift = _placement(Segment("sit_still", seat=seat, start_s=self.t), self.draft, probe)
        front = np.array([seated_ankle_x_m(self.body, height), 0.0])
        stand_xy = shift[:2] + np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]) @ front
        return stand_xy, yaw

    def _approach(self, seat: str, via):
        stand_xy, yaw = self._seat_front(seat)
        if np.linalg.norm(stand_xy - self.xy) > 0.15:
            self.walk(*via, stand_xy)
        return self.turn_to(math.degrees(yaw))

    def sit(self, seat: str, hold_s: float, via=()):
        """Walk (through ``via``) in front of ``seat``, turn, sit down, sit still for ``hold_s``, stand up."""
        height = self.draft.furniture_named(seat).seat_height
        self._approach(seat, via)
        for motion, extra in (("sit_down", {}), ("sit_still", {"duration_s": hold_s}), ("stand_up", {})):
            self._add({"motion": motion, "seat": seat, "params": {"seat_height_m": height, **extra}})
        return self

    def sit_clip(self, file: str, seat: str, hold_s: float = 3.0, via=()):
        """A recorded sit-down, seated hold and stand-up (UTKinect ``part = "sit"``) on ``seat``."""
        height = self.draft.furniture_named(seat).seat_height
        self._approach(seat, via)
        fallback = {"motion": "sit_still", "params": {"seat_height_m": height, "duration_s": hold_s}}
        return self.clip(file, fallback, part="sit", seat=seat)

    def reach(self, target_world, hand="right", duration_s=3.0):
        c, s = math.cos(-self.yaw), math.sin(-self.yaw)
        x, y = np.asarray(target_world[:2]) - self.xy
        return self._add({"motion": "reach", "params": {"target_m": [c * x - s * y, s * x + c * y, target_world[2]], "hand": hand,
                                                        "duration_s": duration_s}})

    def bend(self, distance_m=0.4, height_m=0.1, duration_s=3.0):
        return self._add({"motion": "bend", "params": {"distance_m": distance_m, "height_m": height_m, "duration_s": duration_s}})

    def clip(self, file: str, fallback: dict, clip_s=None, part=None, seat=None):
        entry = {"motion": "file", "file": file, "fallback": fallback, "clip_s": clip_s, "part": part, "seat": seat}
        return self._add({k: v for k, v in entry.items() if v is not None})


@dataclass(frozen=True)
class SequenceSpec:
    name: str
    tests: str  # what the sequence tests, in one line
    furniture: tuple
    choreograph: object  # (Choreography, quick: bool) -> None
    start_xy: tuple = (0.8, 2.6)
    start_yaw_deg: float = 0.0
    cameras: tuple = (KINECT,)
    extra_people: tuple = ()  # (start_xy, yaw, choreograph) for more people
    picture_s: float = 20.0  # the moment shown in docs/suite.md


def _couch(x=3.0, y=4.45, name="couch"):
    return {"type": "couch", "name": name, "position_m": [x, y], "yaw_deg": 0.0}


def _table(x=3.0, y=3.3, w=1.4, name="table", kind="table"):
    return {"type": kind, "name": name, "position_m": [x, y], "size_m": [w, 0.7, 0.75]}


BANDAI1, BANDAI2 = "bandai_namco_ds1/dataset-1_", "bandai_namco_ds2/dataset-2_"
IDLE = lambda s: {"motion": "idle", "params": {"duration_s": s}}


def _hold(quick, full_s):
    return 0.5 if quick else full_s


def _seq01(c: Choreography, quick):
    c.sit("couch", _hold(quick, 34.0), via=[(1.9, 3.9)]).walk((4.3, 3.85), (5.3, 2.6))


def _seq02(c, quick):
    for _ in range(1 if quick else 4):
        c.walk((4.7, 3.7)).walk((1.3, 3.7))


def _seq03(c, quick):
    for _ in range(1 if quick else 2):
        c.walk((1.35, 3.0), (1.3, 3.9), (2.2, 3.9)).idle(_hold(quick, 4.0)).walk((4.3, 3.9)).idle(_hold(quick, 3.0))
        c.walk((1.3, 3.9), (1.35, 3.0), (2.0, 2.4))


def _seq04(c, quick):
    c.walk((3.0, 4.1)).turn_to(-90.0)
    for _ in range(1 if quick else 4):
        c.reach((3.25, 3.6, 0.8), "right").reach((2.7, 3.6, 0.8), "left").bend(0.3, 0.15)


def _seq05(c, quick):
    c.walk((2.3, 4.3)).turn_to(-90.0)
    for _ in range(1 if quick else 2):
        c.clip("hdm05_asfamc/HDM_bd_depositFloorR_001_120.amc", {"motion": "bend", "params": {"distance_m": 0.3, "height_m": 0.05}})
        c.walk((3.8, 4.3)).turn_to(-90.0)
        c.clip("cmu_iclone_retarget/002_06.bvh", {"motion": "bend", "params": {"distance_m": 0.3, "height_m": 0.1}}, clip_s=(0.0, 6.0))
        c.bend(0.3, 0.1).walk((2.3, 4.3)).turn_to(-90.0)


def _seq06(c, quick):
    for _ in range(1 if quick else 4):
        c.walk((1.95, 2.7), (1.3, 3.5), (1.6, 4.4), (4.4, 4.4), (4.7, 3.5), (4.05, 2.7), (3.0, 2.5))


def _seq07(c, quick):
    for _ in range(1 if quick else 6):
        c.walk((4.0, 2.4), (4.8, 3.3), (4.0, 4.3), (2.0, 4.3), (1.2, 3.3), (2.0, 2.4), jog=True, speed=2.4)
    c.walk((1.3, 4.3)).turn_to(0.0).clip("cmu_iclone_retarget/002_03.bvh", {"motion": "idle", "params": {"duration_s": 1.5}})


def _seq08(c, quick):
    c.walk((3.0, 4.0)).turn_to(-90.0)
    clips = ["wave-both-hands_normal_001", "wave-right-hand_normal_001", "raise-up-both-hands_normal_001"]
    clips1 = ["bye_normal_001", "call_normal_001", "respond_normal_001", "guide_normal_001", "bow_normal_001"]
    files = [BANDAI2 + n + ".bvh" for n in clips] + [BANDAI1 + n + ".bvh" for n in clips1]
    for name in files[:2] if quick else files:
        c.clip(name, IDLE(3.0)).turn_to(-90.0)


def _seq09(c, quick):
    for take in (["s01_e01"] if quick else ["s01_e01", "s03_e01", "s05_e01"]):
        c.sit_clip(f"skeleton_kinect/joints_{take}.txt", "chair")
        if not quick:
            c.walk((4.0, 3.7), (4.0, 2.4), (2.0, 2.4), (2.0, 3.7))


def _seq10(c, quick):
    c.sit("couch", _hold(quick, 12.0), via=[(1.9, 3.9)]).walk((4.3, 3.85), (4.2, 2.6), (1.8, 2.6))
    c.sit("couch", _hold(quick, 10.0), via=[(1.9, 3.9)]).walk((4.2, 3.85), (5.2, 2.6))


def _seq11(c, quick):
    for _ in range(1 if quick else 4):
        c.walk((4.6, 3.2)).idle(_hold(quick, 2.0)).walk((1.4, 3.2))


def _seq12(c, quick):
    c.walk((3.0, 3.5)).turn_to(-90.0).clip(BANDAI2 + "wave-both-hands_normal_001.bvh", IDLE(3.0))
    for _ in range(0 if quick else 2):
        c.walk((4.3, 3.0)).walk((1.7, 3.0)).turn_to(-90.0).bend(0.4, 0.1).clip(BANDAI1 + "bye_normal_001.bvh", IDLE(3.0))


def _seq13(c, quick):
    for _ in range(1 if quick else 4):
        c.walk((4.7, 3.6)).walk((1.3, 3.6))


def _crossing_a(c, quick):
    for _ in range(1 if quick else 4):
        c.walk((4.4, 3.0)).walk((1.6, 3.0))


def _crossing_b(c, quick):
    for _ in range(1 if quick else 4):
        c.walk((1.1, 3.8)).walk((4.9, 3.8))


SEQUENCES: tuple[SequenceSpec, ...] = (
    SequenceSpec("seq01_couch_behind_table", "seated on a couch behind a table for most of the sequence: legs hidden (paper seq 1)",
                 (_couch(), _table(kind="desk")), _seq01, picture_s=25.0),
    SequenceSpec("seq02_walk_behind_couch", "walking back and forth behind a couch: the legs disappear", (_couch(3.0, 2.9),), _seq02,
                 start_xy=(1.3, 3.7)),
    SequenceSpec("seq03_enter_leave_occlusion", "entering and leaving the occlusion of a shelf and a tall box",
                 ({"type": "shelf", "position_m": [2.2, 3.3], "size_m": [1.0, 0.35, 1.2]}, {"type": "box", "position_m": [4.3, 3.3], "size_m": [0.8, 0.5, 1.0]}),
                 _seq03, start_xy=(2.0, 2.4), start_yaw_deg=120.0),
    SequenceSpec("seq04_reach_behind_table", "reaching and bending behind a table: hands and legs partly hidden",
                 (_table(3.0, 3.4, 1.4),), _seq04, start_xy=(1.0, 4.1)),
    SequenceSpec("seq05_bend_behind_boxes", "bending to the floor behind boxes (HDM05 and CMU bend clips)",
                 ({"type": "box", "position_m": [2.3, 3.2], "size_m": [0.9, 0.5, 0.7]}, {"type": "box", "position_m": [3.8, 3.2], "size_m": [0.9, 0.5, 0.7]}),
                 _seq05, start_xy=(1.0, 3.9)),
    SequenceSpec("seq06_walk_among_chairs", "walking a loop among chairs and a table: legs hidden part of the time",
                 (_table(3.1, 3.3, 1.2), {"type": "chair", "position_m": [2.3, 3.3], "yaw_deg": 90}, {"type": "chair", "position_m": [3.9, 3.3], "yaw_deg": -90}),
                 _seq06, start_xy=(3.0, 2.5), start_yaw_deg=170.0),
    SequenceSpec("seq07_jogging", "jogging laps around a table (procedural jog, CMU jog clip)", (_table(3.0, 3.25, 1.6),), _seq07,
                 start_xy=(2.0, 2.4), start_yaw_deg=0.0),
    SequenceSpec("seq08_gestures_behind_table", "arm gestures standing behind a table (Bandai-Namco clips): only the upper body is seen",
                 (_table(3.0, 3.4, 1.6),), _seq08, start_xy=(1.0, 4.0)),
    SequenceSpec("seq09_sit_on_chair_behind_table", "real sit-down and stand-up (UTKinect) on a chair behind a table",
                 ({"type": "chair", "name": "chair", "position_m": [3.0, 4.1], "yaw_deg": 0.0, "seat_height_m": 0.38}, _table(3.0, 3.0, 1.2)),
                 _seq09, start_xy=(3.0, 3.75), start_yaw_deg=-90.0),
    SequenceSpec("seq10_couch_enter_exit", "sitting on a couch behind a table, leaving and coming back (paper seq 10)",
                 (_couch(), _table(kind="desk")), _seq10),
    SequenceSpec("seq11_walk_past_low_box", "walking past a low box: a small, brief occlusion of the feet",
                 ({"type": "box", "position_m": [3.0, 2.8], "size_m": [1.0, 0.4, 0.45]},), _seq11, start_xy=(1.4, 3.2)),
    SequenceSpec("seq12_no_occlusion", "no occluding object: walking, gestures, bending (paper seq 12)", (), _seq12, start_xy=(1.7, 3.0)),
    SequenceSpec("seq13_chair_moved", "a chair moved mid-sequence: the background must update while a person walks",
                 ({"type": "chair", "position_m": [2.3, 2.3], "yaw_deg": 30.0,
                   "moves": [{"at_s": 20.0, "duration_s": 1.5, "to_position_m": [3.9, 2.4], "to_yaw_deg": -20.0}]},), _seq13,
                 start_xy=(1.3, 3.6), picture_s=24.0),
    SequenceSpec("seq14_two_people_crossing", "two people crossing in front of each other: label merge and split, stable IDs",
                 ({"type": "box", "position_m": [5.4, 4.6], "size_m": [0.6, 0.5, 0.5]},), _crossing_a, start_xy=(1.6, 3.0),
                 extra_people=(((4.9, 3.8), 180.0, _crossing_b),)),
    SequenceSpec("seq15_two_cameras_behind_couch", "seq02 seen by two cameras: the side camera sees the legs the front one cannot",
                 (_couch(3.0, 2.9),), _seq02, start_xy=(1.3, 3.7), cameras=(KINECT, SIDE_KINECT)),
)


def _scenario(spec: SequenceSpec, quick: bool, motion_dir: Path | None, seed: int) -> Scenario:
    furniture = [dict(f) for f in spec.furniture]
    if quick:  # furniture moves happen at the same fraction of the shorter sequence
        furniture = [{**f, "moves": [{**m, "at_s": m["at_s"] * 0.1} for m in f["moves"]]} if "moves" in f else f for f in furniture]
    base = {"name": spec.name, "description": spec.tests, "duration_s": 50.0, "fps": 30.0, "seed": seed,
            "room": {"size_m": ROOM}, "furniture": furniture, "cameras": [dict(c) for c in spec.cameras]}
    draft = parse_scenario(base, spec.name, str(motion_dir or "."))
    rng = np.random.default_rng([seed, 0])
    people = []
    heights = (1.75, 1.62)
    for pid, (xy, yaw, write) in enumerate([(spec.start_xy, spec.start_yaw_deg, spec.choreograph), *spec.extra_people], start=1):
        body = BodyDimensions(heights[pid - 1], 1.0 if pid == 1 else 0.9)
        c = Choreography(draft, body, rng, xy, yaw)
        write(c, quick)
        people.append({"id": pid, "height_m": body.height_m, "girth": body.girth, "segments": c.segments})
    duration = 5.0 if quick else 50.0
    return parse_scenario({**base, "duration_s": duration, "people": people}, spec.name, str(motion_dir or "."))


def suite_scenarios(name: str = "paper", quick: bool = False, motion_dir=None, seed: int = 2015) -> list[Scenario]:
    """The scenarios of a built-in suite (only ``paper`` for now)."""
    if name != "paper":
        raise ValueError(f"Expected a suite name among ['paper'], got {name!r}")
    motion_dir = Path(motion_dir) if motion_dir is not None else default_motion_dir()
    return [_scenario(spec, quick, motion_dir, seed + i) for i, spec in enumerate(SEQUENCES)]


def suite_pictures(out_dir, name: str = "paper", motion_dir=None) -> list[Path]:
    """One picture per sequence of the full suite (depth with the ground-truth skeleton, hidden
    joints hollow red), rendered directly from the simulation: ``out_dir/<sequence>.jpg``."""
    from .preview import draw_skeletons
    import cv2

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    specs = {spec.name: spec for spec in SEQUENCES}
    for scenario in suite_scenarios(name, False, motion_dir):
        sim = Simulation(scenario)
        frame = min(int(specs[scenario.name].picture_s * scenario.fps), scenario.n_frames - 1)
        truth = sim.render_frame(frame)
        camera = sim.cameras[0]
        positions = sim.positions[frame, :, :15].copy()
        positions[~sim.present[frame]] = np.nan
        image = draw_skeletons(truth.depth_m[camera.name], camera, positions, truth.joints_visible[0, :, :15],
                               f"{scenario.name}  t = {frame / scenario.fps:.0f} s")
        path = out_dir / f"{scenario.name}.jpg"
        cv2.imwrite(str(path), image, [cv2.IMWRITE_JPEG_QUALITY, 85])
        written.append(path)
    return written


def render_suite(name: str, out_dir: Path, quick: bool = False, progress: bool = True, motion_dir=None, only=None,
                 jobs: int = 1) -> list[Path]:
    """Render every sequence of a suite into ``out_dir/<sequence name>`` (``jobs`` worker processes
    side by side; the files do not depend on it); returns the folders."""
    out_dir = Path(out_dir)
    chosen = [s for s in suite_scenarios(name, quick, motion_dir) if only is None or s.name in only]
    return simulate_many([(s, out_dir / s.name, {}) for s in chosen], jobs, progress)
