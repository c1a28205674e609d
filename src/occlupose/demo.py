"""``occlupose demo``: the three stages on a built-in occlusion scene, scored against its ground truth.

The scene (:func:`demo_scenario`, procedural motion only, nothing read from disk): a 6 m x 5 m room
with a couch against the back wall and a desk in front of it; one person walks in from the left
edge of the view, turns and sits down on the couch, behind the desk, whose front panel hides the
legs (the paper's sequence 1), then sits nearly still. It is rendered by the simulator (one Kinect
v1, 640x480, 30 fps, sensor noise) into ``scene/``, read back like any recording, tracked with
OURS, and scored like ``benchmarks/quick_accuracy.py``: per frame, the mean over the 15 joints of
the distance between the true joints and the estimated person nearest to them. Results:
``poses.jsonl`` (exactly as ``occlupose track`` writes it) and ``summary.json``.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path

import numpy as np

from .io import open_recording
from .io.results import PosesWriter
from .joints import JOINT_NAMES
from .progress import progress as progress_bar
from .sim.scenario import Scenario, parse_scenario
from .sim.simulate import simulate
from .sim.skeleton import BodyDimensions
from .sim.suite import Choreography
from .tracker import Tracker, TrackerConfig

__all__ = ["demo_scenario", "frame_joint_error", "run_demo", "print_summary", "SCENE_SECONDS", "MIN_SECONDS", "MAX_SECONDS"]

#: Length of the demo scene (seconds): walk 0-4.2 s, turn 4.2-7.1 s, sit down 7.1-9.2 s, then sit still.
SCENE_SECONDS = 10.0
#: Shortest and longest scene ``--seconds`` accepts (a longer scene sits still for the rest of it).
MIN_SECONDS, MAX_SECONDS = 0.1, 60.0
#: Frames with a mean joint error under this count as well tracked (metres).
GOOD_M = 0.20

_MARKER = ".occlupose-demo"
_TORSO = JOINT_NAMES.index("torso")


def _fresh_output(out: Path) -> Path:
    """The demo's own folder: replaced when it holds an earlier demo's output, refused otherwise."""
    if out.exists() and any(out.iterdir()):
        if not (out / _MARKER).exists():
            raise FileExistsError(f"{out}: not empty and not an earlier demo's output; choose another --out")
        shutil.rmtree(out)
    out.mkdir(parents=True)
    (out / _MARKER).write_text("written by occlupose demo; replaced by the next run\n")
    return out


def demo_scenario(duration_s: float = SCENE_SECONDS, seed: int = 2015) -> Scenario:
    """The demo's scene: walk in from the left edge of the view (1.65 m, 0-4.2 s), turn to face the
    camera (4.2-7.1 s), sit down on the couch behind the desk (7.1-9.2 s), sit still until
    ``duration_s`` (0.1 to 60 s)."""
    if isinstance(duration_s, bool) or not (isinstance(duration_s, (int, float)) and MIN_SECONDS <= duration_s <= MAX_SECONDS):
        raise ValueError(f"Expected duration_s in [{MIN_SECONDS:g}, {MAX_SECONDS:g}] seconds, got {duration_s!r}")
    base = {"name": "demo_sit_behind_desk", "description": "a person walks in and sits down on a couch behind a desk",
            "duration_s": float(duration_s), "fps": 30.0, "seed": seed, "room": {"size_m": [6.0, 5.0, 2.8]},
            "furniture": [{"type": "couch", "name": "couch", "position_m": [2.0, 4.45]},
                          {"type": "desk", "name": "desk", "position_m": [2.0, 3.3], "size_m": [1.4, 0.7, 0.75]}],
            "cameras": [{"name": "kinect", "sensor": "kinect_v1", "position_m": [3.0, 0.25, 1.9], "look_at_m": [3.0, 3.4, 0.8]}]}
    draft = parse_scenario(base, base["name"])
    body = BodyDimensions(1.75, 1.0)
    walk = Choreography(draft, body, np.random.default_rng([seed, 0]), (0.35, 3.85), 0.0)  # the simulation's generator
    walk.walk((2.0, 3.85)).sit("couch", hold_s=MAX_SECONDS)  # its stand-up starts after the end of the scene
    person = {"id": 1, "height_m": body.height_m, "girth": body.girth, "segments": walk.segments}
    return parse_scenario({**base, "people": [person]}, base["name"])


def frame_joint_error(estimated_joints_m, true_joints_m) -> float:
    """Mean joint error (metres) of one frame: the estimated person nearest (by the torso joint) to
    the true one, mean over the 15 joints of the Euclidean distance.

    estimated_joints_m : (K, 15, 3) world metres, the tracked people (K may be 0)
    true_joints_m : (15, 3) world metres, NaN where the person is absent
    Returns NaN when nobody is tracked or the person is absent.
    """
    estimated = np.asarray(estimated_joints_m, dtype=float).reshape(-1, len(JOINT_NAMES), 3)
    truth = np.asarray(true_joints_m, dtype=float)
    if truth.shape != (len(JOINT_NAMES), 3):
        raise ValueError(f"Expected true_joints_m with shape ({len(JOINT_NAMES)}, 3), got {truth.shape}")
    if len(estimated) == 0 or not np.isfinite(truth).all():
        return math.nan
    best = estimated[np.argmin(np.linalg.norm(estimated[:, _TORSO] - truth[_TORSO], axis=1))]
    return float(np.linalg.norm(best - truth, axis=1).mean())


def _scores(errors: np.ndarray) -> dict:
    scored = errors[np.isfinite(errors)]
    if scored.size == 0:
        return {"frames_scored": 0, "mean_joint_error_cm": None, "share_under_20cm": None}
    return {"frames_scored": int(scored.size), "mean_joint_error_cm": round(100 * float(scored.mean()), 2),
            "share_under_20cm": round(float((scored < GOOD_M).mean()), 4)}


def _phases(scenario: Scenario, errors: np.ndarray) -> dict:
    """Scores per motion segment of the person (walk, turn, sit_down, sit_still) within the scene."""
    times = np.arange(len(errors)) / scenario.fps
    segments = sorted(scenario.people[0].segments, key=lambda s: s.start_s)
    out = {}
    for i, seg in enumerate(segments):
        end = segments[i + 1].start_s if i + 1 < len(segments) else math.inf
        inside = (times >= seg.start_s) & (times < end)
        if inside.any():
            out[seg.motion] = {"from_s": round(seg.start_s, 2), **_scores(errors[inside])}
    return out


def run_demo(out_dir="demo_output", duration_s: float = SCENE_SECONDS, progress: bool = True, seed: int = 0) -> dict:
    """Render the demo scene into ``out_dir/scene``, track it with OURS (tracker seed ``seed``), write
    ``out_dir/poses.jsonl`` and ``out_dir/summary.json``; returns the summary."""
    scenario = demo_scenario(duration_s)
    out = _fresh_output(Path(out_dir))
    started = time.perf_counter()
    simulate(scenario, out / "scene", progress=progress)
    render_s = time.perf_counter() - started
    reader = open_recording(out / "scene")
    truth = reader.groundtruth().positions_m[:, 0]
    config = TrackerConfig(method="ours")
    tracker = Tracker(reader.cameras, reader.info.grid, config, seed=seed, fps=reader.info.fps)
    errors, walls, stages, tracked = [], [], [], 0
    with PosesWriter(out / "poses.jsonl") as poses:
        for frame in progress_bar(reader, total=len(reader), desc=f"tracking ({config.method})", enabled=progress, unit="frame"):
            t0 = time.perf_counter()
            estimate = tracker.step(frame.depth_m, frame.index, frame.timestamp_s)
            walls.append(time.perf_counter() - t0)
            poses.write(estimate)
            stages.append(estimate.seconds)
            tracked += bool(estimate.people)
            errors.append(frame_joint_error([p.joints_m for p in estimate.people], truth[frame.index]))
    errors = np.array(errors)
    summary = {"scene": scenario.name, "description": scenario.description, "seconds": scenario.duration_s,
               "frames": len(errors), "skipped_frames": len(reader.skipped), "method": config.method, "seed": seed,
               "frames_tracked": tracked, **_scores(errors), "by_phase": _phases(scenario, errors),
               "mean_stage_ms": {k: round(1e3 * float(np.mean([s[k] for s in stages])), 2) for k in stages[0]},
               "tracking_fps": round(len(walls) / sum(walls), 2), "tracking_wall_s": round(sum(walls), 2),
               "render_wall_s": round(render_s, 2)}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def print_summary(summary: dict, out_dir) -> None:
    stage = summary["mean_stage_ms"]
    print(f"occlupose demo: {summary['description']} ({summary['seconds']:g} s, {summary['frames']} frames, "
          f"one Kinect v1 640x480); tracked with {summary['method'].upper()} in {summary['frames_tracked']} frames")
    if summary["frames_scored"]:
        print(f"mean joint error against the ground truth: {summary['mean_joint_error_cm']:.1f} cm "
              f"(15 joints, {summary['frames_scored']} frames); frames under 20 cm: {100 * summary['share_under_20cm']:.0f} %")
        for motion, phase in summary["by_phase"].items():
            if phase["frames_scored"]:
                print(f"  {motion:>9} from {phase['from_s']:4.1f} s: {phase['mean_joint_error_cm']:5.1f} cm, "
                      f"{100 * phase['share_under_20cm']:3.0f} % under 20 cm ({phase['frames_scored']} frames)")
    else:
        print("nobody was tracked: no joint error to report")
    print(f"speed: {summary['tracking_fps']:.1f} fps (mean per frame: stage 1 {stage['stage1']:.1f} ms, "
          f"stage 2 {stage['stage2']:.1f} ms, stage 3 {stage['stage3']:.1f} ms)")
    print(f"written: {out_dir}/poses.jsonl, {out_dir}/summary.json; the rendered sequence is in {out_dir}/scene")
