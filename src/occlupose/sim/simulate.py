"""Render a :class:`~occlupose.sim.scenario.Scenario` into a native sequence with exact ground truth.

Per frame: furniture poses, each person's 17 points (their motion segments, placed and blended),
the rich body (:mod:`.body`), an exact ray cast per camera (:mod:`.render`), the sensor model
(:mod:`.sensor`), the person masks and the per-joint visibility, all written in the native format:
``depth/``, ``masks/<camera>/<frame>.png`` (uint16 person ID, 0 = nobody), ``groundtruth/joints.csv``
(visible = seen by at least one camera) and ``groundtruth/joint_visibility.csv`` (per camera).
"""

from __future__ import annotations

import json
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from ..camera import Camera, Intrinsics, look_at_transform
from ..grid import GridBox
from ..io.depth_png import write_depth_png
from ..io.sequence import GroundTruth, SequenceWriter, _atomic_write_text
from ..joints import JOINT_NAMES, N_JOINTS
from ..progress import progress as progress_bar
from .body import body_primitives, joint_radii
from .render import Primitives, render
from .scenario import Scenario, ScenarioError, Segment
from .skeleton import SIM_JOINTS, BodyDimensions, Motion, pelvis_of

__all__ = ["Simulation", "simulate", "simulate_many", "build_cameras", "render_room", "person_track", "seat_placement", "segment_motion", "BLEND_S"]

#: Cross-fade between consecutive segments of a person (seconds).
BLEND_S = 0.4
#: Tolerance of the joint visibility test (metres along the view direction).
VISIBILITY_TOLERANCE_M = 0.04
FURNITURE_ID_BASE, PERSON_ID_BASE = 1, 1000
#: How far the room goes on beyond an open side (metres): further than any sensor reads.
OPEN_SIDE_EXTENT_M = 40.0
#: Body parts (:data:`.body.PART_NAMES`) that dark clothing covers, and the share of their pixels
#: that read nothing (dark or shiny fabric returns too little infrared: patches, not speckle).
CLOTHING_PARTS = {"top": ("left_shoulder_cap", "right_shoulder_cap", "left_upper_arm", "left_upper_arm_low", "right_upper_arm",
                          "right_upper_arm_low", "chest", "abdomen"),
                  "trousers": ("left_thigh", "left_thigh_low", "right_thigh", "right_thigh_low", "left_shin", "right_shin", "pelvis")}
CLOTHING_DROPOUT = 0.9


def _sensor_models():
    from .sensor_models import SENSOR_PRESETS

    return SENSOR_PRESETS


def build_cameras(scenario: Scenario):
    """Cameras and their sensor models; raises :class:`ScenarioError` for a camera looking at nothing."""
    models = _sensor_models()
    cameras, sensors = [], []
    for spec in scenario.cameras:
        model = models[spec.sensor]
        k = model.intrinsics if spec.intrinsics is None else Intrinsics(**{key: spec.intrinsics[key] for key in ("fx", "fy", "cx", "cy", "width", "height")})
        if spec.T_world_camera is not None:
            try:
                camera = Camera(spec.name, k, np.asarray(spec.T_world_camera, dtype=float))
            except ValueError as exc:
                raise ScenarioError(f"camera {spec.name!r}: {exc}") from None
        else:
            camera = Camera(spec.name, k, look_at_transform(spec.position_m, spec.look_at_m))
        _check_looks_at_something(scenario, camera)
        cameras.append(camera)
        sensors.append(model if k == model.intrinsics else replace(model, intrinsics=k))  # the noise model on the camera's own image
    return cameras, sensors


def _check_looks_at_something(scenario: Scenario, camera: Camera) -> None:
    targets = [np.array([*f.position_m, f.size[2] / 2]) for f in scenario.furniture]
    for person in scenario.people:
        for seg in person.segments:
            if seg.seat is None:
                targets.append(np.array([*seg.position_m, 1.0]))
            else:
                targets.append(np.array([*scenario.furniture_named(seg.seat).position_m, 0.8]))
    if not targets:
        return
    uv, z = camera.project(np.array(targets))
    h, w = camera.shape
    seen = (z > 0.3) & (uv[:, 0] >= -0.25 * w) & (uv[:, 0] < 1.25 * w) & (uv[:, 1] >= -0.25 * h) & (uv[:, 1] < 1.25 * h)
    if not seen.any():
        raise ScenarioError(f"camera {camera.name!r} looks at nothing: no furniture and no person start position is in or near its field of view")


# ----------------------------------------------------------------------------------- people
def segment_motion(seg: Segment, body: BodyDimensions, scenario: Scenario, rng) -> Motion:
    if seg.motion != "file":
        from .procedural import make_procedural

        params = dict(seg.params)
        params.pop("seat_offset_m", None)
        if seg.seat is not None and seg.motion in ("sit_down", "sit_still", "stand_up"):
            params.setdefault("seat_height_m", scenario.furniture_named(seg.seat).seat_height)
        return make_procedural(seg.motion, body, params, scenario.fps, rng)
    from .motion_library import load_motion_file

    path = Path(seg.file)
    if not path.is_absolute():
        path = Path(scenario.base_dir) / path
    if not path.exists() and seg.fallback is not None:
        warnings.warn(f"motion file {path} not found; using the segment's procedural fallback {seg.fallback.get('motion')!r}")
        from .procedural import make_procedural

        return make_procedural(seg.fallback["motion"], body, seg.fallback.get("params", {}), scenario.fps, rng)
    try:
        return load_motion_file(path, body, scenario.fps, clip_s=seg.clip_s, part=seg.part)
    except FileNotFoundError:
        raise ScenarioError(f"motion file {path} not found") from None


def seat_placement(furniture, t_s: float, motion: Motion, seat_offset_m: float = 0.0):
    """Yaw (rad) and translation (3,) putting a sitting motion onto ``furniture``'s seat: the
    motion's seated pelvis (its frames with the pelvis lowest) lands on the seat point."""
    seat, yaw = furniture.seat_point(t_s, seat_offset_m)
    pelvis = pelvis_of(motion.positions_m)
    seated = pelvis[:, 2] <= pelvis[:, 2].min() + 0.03
    ox, oy = pelvis[seated, :2].mean(axis=0)
    c, s = np.cos(yaw), np.sin(yaw)
    return yaw, np.array([seat[0] - (c * ox - s * oy), seat[1] - (s * ox + c * oy), 0.0])


def _placement(seg: Segment, scenario: Scenario, motion: Motion):
    """Rotation (yaw, rad) and translation (3,) putting the motion's frame into the room."""
    if seg.seat is None:
        return np.radians(seg.yaw_deg), np.array([*seg.position_m, 0.0])
    return seat_placement(scenario.furniture_named(seg.seat), seg.start_s, motion, seg.params.get("seat_offset_m", 0.0))


def person_track(person, scenario: Scenario, rng, motions=None) -> tuple[np.ndarray, np.ndarray]:
    """World positions ``(F, 17, 3)`` and presence ``(F,)`` bool of one person over the scenario.

    ``motions``: the segments' motions (in start order) if already generated from ``rng``'s state."""
    body = BodyDimensions(person.height_m, person.girth)
    times = np.arange(scenario.n_frames) / scenario.fps
    segments = sorted(person.segments, key=lambda s: s.start_s)
    placed = []
    for k, seg in enumerate(segments):
        motion = segment_motion(seg, body, scenario, rng) if motions is None else motions[k]
        yaw, shift = _placement(seg, scenario, motion)
        rot = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
        placed.append((seg, motion, rot, shift))
    positions = np.zeros((len(times), len(SIM_JOINTS), 3))
    for i, (seg, motion, rot, shift) in enumerate(placed):
        local = motion.at_time((times - seg.start_s) * seg.speed)
        world = local @ rot.T + shift
        if i == 0:
            positions[:] = world
            continue
        w = np.clip((times - seg.start_s) / BLEND_S, 0.0, 1.0)[:, None, None]
        w = w * w * (3 - 2 * w)
        positions = (1 - w) * positions + w * world
    present = times >= person.enter_s
    if person.leave_s is not None:
        present &= times < person.leave_s
    return positions, present


def render_room(scenario: Scenario) -> np.ndarray:
    """The room box drawn (min xyz, max xyz): the scenario's room, going on ``OPEN_SIDE_EXTENT_M``
    beyond each open side (further than any sensor reads)."""
    room = np.array([0.0, 0.0, 0.0, *scenario.room_size_m])
    for side in scenario.open_sides:
        axis = "xy".index(side[0])
        if side[1] == "-":
            room[axis] -= OPEN_SIDE_EXTENT_M
        else:
            room[3 + axis] += OPEN_SIDE_EXTENT_M
    return room


# ----------------------------------------------------------------------------------- frames
@dataclass(frozen=True, eq=False)
class FrameTruth:
    depth_m: dict  # camera -> noisy depth
    masks: dict  # camera -> (H, W) uint16 person id
    joints_visible: np.ndarray  # (n_cameras, P, 17) bool


class Simulation:
    """Everything needed to render any frame of a scenario, independently (seeded per frame)."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.cameras, self.sensors = build_cameras(scenario)
        rng = np.random.default_rng([scenario.seed, 0])
        self.people = scenario.people
        self.bodies = [BodyDimensions(p.height_m, p.girth) for p in self.people]
        tracks = [person_track(p, scenario, rng) for p in self.people]
        self.positions = np.stack([t[0] for t in tracks], axis=1) if tracks else np.zeros((scenario.n_frames, 0, 17, 3))
        self.present = np.stack([t[1] for t in tracks], axis=1) if tracks else np.zeros((scenario.n_frames, 0), bool)
        self.room = render_room(scenario)

    def primitives(self, frame: int) -> Primitives:
        t = frame / self.scenario.fps
        boxes, box_ids = [], []
        for i, item in enumerate(self.scenario.furniture):
            b = item.boxes_at(t)
            boxes.append(b)
            box_ids += [FURNITURE_ID_BASE + i] * len(b)
        caps, cap_ids, ells, ell_ids = [], [], [], []
        for p, person in enumerate(self.people):
            if not self.present[frame, p]:
                continue
            c, e = body_primitives(self.positions[frame, p], self.bodies[p])
            caps.append(c)
            ells.append(e)
            # one ID per body part: PERSON_ID_BASE * id + part index (PART_NAMES: capsules, then ellipsoids)
            cap_ids += [PERSON_ID_BASE * person.id + k for k in range(len(c))]
            ell_ids += [PERSON_ID_BASE * person.id + len(c) + k for k in range(len(e))]
        cat = lambda arrays, n: np.concatenate(arrays) if arrays else np.zeros((0, n))
        return Primitives.build(self.room, cat(boxes, 7), box_ids, cat(caps, 7), cap_ids, cat(ells, 15), ell_ids)

    def render_frame(self, frame: int) -> FrameTruth:
        prims = self.primitives(frame)
        depth, masks = {}, {}
        visible = np.zeros((len(self.cameras), len(self.people), len(SIM_JOINTS)), dtype=bool)
        for c, (camera, sensor) in enumerate(zip(self.cameras, self.sensors)):
            from .sensor import apply_sensor

            clean = render(camera, prims)
            rng = np.random.default_rng([self.scenario.seed, frame + 1, c])
            noisy = apply_sensor(clean.depth_m, sensor, rng, normals_camera=clean.normal_camera)
            self._dark_clothing(clean.object_id, noisy, rng)
            mask = np.zeros(camera.shape, dtype=np.uint16)
            owner = np.where(clean.object_id >= PERSON_ID_BASE, clean.object_id // PERSON_ID_BASE, 0)
            for p, person in enumerate(self.people):
                mask[(owner == person.id) & (noisy > 0)] = person.id
                if self.present[frame, p]:
                    visible[c, p] = self._joints_visible(camera, clean, self.positions[frame, p], self.bodies[p])
            depth[camera.name], masks[camera.name] = noisy, mask
        return FrameTruth(depth, masks, visible)

    def _dark_clothing(self, object_id: np.ndarray, noisy: np.ndarray, rng) -> None:
        """No reading on ``CLOTHING_DROPOUT`` of the pixels of each person's dark clothing (in place)."""
        from .body import PART_NAMES

        for person in self.people:
            if person.dark_clothing is None:
                continue
            parts = [PERSON_ID_BASE * person.id + PART_NAMES.index(name) for name in CLOTHING_PARTS[person.dark_clothing]]
            covered = np.isin(object_id, parts)
            if covered.any():
                noisy[covered & (rng.random(noisy.shape) < CLOTHING_DROPOUT)] = 0.0

    @staticmethod
    def _joints_visible(camera, clean, points, body) -> np.ndarray:
        """A joint is visible when the body surface around it, on the camera's side, is what the
        camera sees at that pixel (nothing else, the person's own other limbs included, in front)."""
        eye = camera.T_world_camera[:3, 3]
        towards = eye - points
        towards /= np.linalg.norm(towards, axis=1, keepdims=True)
        surface = points + 0.8 * joint_radii(body)[:, None] * towards
        uv, z = camera.project(surface)
        h, w = camera.shape
        visible = np.zeros(len(points), dtype=bool)
        for j in range(len(points)):
            if not (z[j] > 0 and 0 <= uv[j, 0] < w - 0.5 and 0 <= uv[j, 1] < h - 0.5):
                continue
            u, v = int(uv[j, 0] + 0.5), int(uv[j, 1] + 0.5)
            visible[j] = clean.depth_m[v, u] >= z[j] - VISIBILITY_TOLERANCE_M
        return visible


def _write_visibility(path: Path, sim: Simulation, visible: np.ndarray) -> None:
    rows = ["frame,person,joint,camera,visible"]

    for f in range(visible.shape[0]):
        for p, person in enumerate(sim.people):
            if not sim.present[f, p]:
                continue
            for c, camera in enumerate(sim.cameras):
                for j, name in enumerate(JOINT_NAMES):
                    rows.append(f"{f},{person.id},{name},{camera.name},{int(visible[f, c, p, j])}")
    _atomic_write_text(path, "\n".join(rows) + "\n")


def simulate(scenario: Scenario, out_dir, progress: bool = True, max_frames: int | None = None) -> Path:
    """Render ``scenario`` into the native sequence folder ``out_dir`` (which must be new or empty)."""
    sim = Simulation(scenario)
    out = Path(out_dir)
    n = scenario.n_frames if max_frames is None else min(max_frames, scenario.n_frames)
    box = GridBox((0.0, 0.0, 0.0), scenario.room_size_m, scenario.grid_resolution_m)
    visible = np.zeros((n, len(sim.cameras), len(sim.people), len(SIM_JOINTS)), dtype=bool)
    with SequenceWriter(out, scenario.fps, sim.cameras, box) as writer:
        for frame in progress_bar(range(n), desc=f"simulating {scenario.name}", enabled=progress, unit="frame"):
            truth = sim.render_frame(frame)
            writer.write_frame(truth.depth_m)
            for name, mask in truth.masks.items():
                write_depth_png(out / "masks" / name / f"{frame:06d}.png", mask)
            visible[frame] = truth.joints_visible
        positions = sim.positions[:n, :, :N_JOINTS].copy()
        positions[~sim.present[:n]] = np.nan
        writer.write_groundtruth(GroundTruth(tuple(p.id for p in sim.people), positions, visible[..., :N_JOINTS].any(axis=1)))
        _write_visibility(out / "groundtruth" / "joint_visibility.csv", sim, visible[..., :N_JOINTS])
        _atomic_write_text(out / "scenario.json", json.dumps(asdict(scenario), indent=1, default=str) + "\n")
    return out


def _simulate_job(job) -> str:
    """One scene in a worker process, with one numba thread (the images do not depend on it)."""
    import numba

    numba.set_num_threads(1)
    return str(_simulate_with_files(*job, progress=False))


def _simulate_with_files(scenario: Scenario, out_dir: Path, extra: dict, progress: bool) -> Path:
    """:func:`simulate`, then ``extra`` (file name -> text) written into the sequence folder."""
    folder = simulate(scenario, out_dir, progress=progress)
    for name, text in extra.items():
        _atomic_write_text(folder / name, text)
    return folder


def simulate_many(jobs, n_jobs: int = 1, progress: bool = True) -> list[Path]:
    """Render several scenes: ``jobs`` is a list of ``(scenario, out_dir, {file name: text})`` (the
    texts are written into the sequence folder next to it, e.g. ``scenario.toml``). With
    ``n_jobs > 1`` the scenes are rendered by that many worker processes, one scene each at a time;
    every scene's files are the same whatever ``n_jobs``. Returns the folders, in the order given."""
    jobs = [(scenario, Path(out_dir), dict(extra)) for scenario, out_dir, extra in jobs]
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, (int, np.integer)) or n_jobs < 1:
        raise ValueError(f"Expected n_jobs an integer >= 1, got {n_jobs!r}")
    if n_jobs == 1 or len(jobs) <= 1:
        return [_simulate_with_files(*job, progress=progress) for job in jobs]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(min(int(n_jobs), len(jobs)), mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(_simulate_job, job) for job in jobs]
        folders = []
        for future in progress_bar(futures, desc="simulating", enabled=progress, unit="scene"):
            folders.append(Path(future.result()))
    return folders
