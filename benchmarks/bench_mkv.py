"""Tracking an Azure Kinect MKV against the same frames in a sequence folder (the MKV issue's target: an
MKV of 30 s tracks at the same speed as the sequence folder, within 10 %).

Run: ``cd benchmarks && ../.venv/bin/python bench_mkv.py [--seconds 30] [--mode NFOV_UNBINNED]``.
It renders a person walking an oval (2.8 x 0.6 m, at 1 m/s) 2-3 m in front of the camera for
``--seconds`` at 30 fps through an Azure Kinect of ``--mode``'s size (the pinhole of a real factory
calibration: the simulator has no lens model), and writes it twice into ``--cache`` (reused): as an MKV in
k4arecorder's layout (raw big-endian millimetres, calibration.json) and as a sequence folder (16-bit
PNGs). After a warm-up that compiles the kernels, each is tracked as ``occlupose track`` does (the
reader's frames into ``Tracker.step``, OURS at the paper's settings, the same grid box and camera
pose for both), ``--repeats`` times in turn; then each is read alone. It prints the frames per
second of each (median over the repeats) and their ratio (the target: at least 0.9, the MKV no more
than 10 % slower).

``NUMBA_NUM_THREADS=1`` runs it on one thread.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import numba
import numpy as np

from occlupose.io import SequenceWriter, open_recording
from occlupose.io.mkv import DEPTH_MODES, intrinsics_from_k4a, write_mkv
from occlupose.io.placement import CameraPose
from occlupose.pipeline import grid_box_from_depth
from occlupose.sim.scenario import parse_scenario
from occlupose.sim.simulate import Simulation
from occlupose.tracker import Tracker, TrackerConfig

from bench_stages12 import cpu_name

#: A real Azure Kinect's depth calibration (pyk4a's test recording), without its lens distortion.
PINHOLE = (0.5129697918891907, 0.5169235467910767, 0.4927808940410614, 0.49290284514427185) + (0.0,) * 10


def scenario(seconds: float, mode: str):
    """A person walking an oval in front of an Azure Kinect (the demo's camera place) for ``seconds``."""
    k = intrinsics_from_k4a(PINHOLE, DEPTH_MODES[mode])
    oval = [[2.4, 0], [2.6, -0.3], [2.4, -0.6], [0, -0.6], [-0.2, -0.3], [0, 0]]  # 6.2 m
    camera = {"name": "azure", "sensor": "azure_kinect_nfov_unbinned", "position_m": [3.0, 0.25, 1.9],
              "look_at_m": [3.0, 3.4, 0.8], "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width,
              "height": k.height}
    walk = {"motion": "walk", "position_m": [1.8, 3.0],
            "params": {"path_m": [[0, 0]] + oval * math.ceil(seconds / 6.2 + 1), "speed_m_s": 1.0}}
    return parse_scenario({"name": "oval", "duration_s": seconds, "fps": 30.0, "seed": 5, "cameras": [camera],
                           "room": {"size_m": [6.0, 5.0, 2.8]}, "people": [{"id": 1, "segments": [walk]}]})


def render(folder: Path, seconds: float, mode: str) -> tuple[Path, Path, CameraPose]:
    """:func:`scenario` as ``folder/scene.mkv`` and as ``folder/scene`` (a sequence folder)."""
    scene = scenario(seconds, mode)
    (x, y, z), (tx, ty, tz) = scene.cameras[0].position_m, scene.cameras[0].look_at_m
    pose = CameraPose(x, y, z, math.degrees(math.atan2(ty - y, tx - x)),
                      math.degrees(math.atan2(z - tz, math.hypot(tx - x, ty - y))), 0.0)
    mkv, sequence = folder / "scene.mkv", folder / "scene"
    if mkv.exists() and (sequence / "sequence.toml").exists():
        return mkv, sequence, pose
    folder.mkdir(parents=True, exist_ok=True)
    sim = Simulation(scene)
    camera = sim.cameras[0]
    started = time.perf_counter()
    with SequenceWriter(sequence, scene.fps, (camera,)) as writer:
        def frames():
            for index in range(scene.n_frames):
                depth = sim.render_frame(index).depth_m[camera.name]
                writer.write_frame({camera.name: depth})
                yield depth
        write_mkv(mkv, frames(), camera.intrinsics, scene.fps)
    print(f"rendered {scene.n_frames} frames of {camera.intrinsics.width}x{camera.intrinsics.height} "
          f"in {time.perf_counter() - started:.0f} s")
    return mkv, sequence, pose


def track(reader, box, config: TrackerConfig) -> tuple[float, int]:
    """Frames per second of reading and tracking every frame (as ``occlupose track``), and the frames with a person."""
    tracker = Tracker(reader.cameras, box, config, seed=0, fps=reader.info.fps)
    started, tracked, n = time.perf_counter(), 0, 0
    for frame in reader:
        tracked += bool(tracker.step(frame.depth_m, frame.index, frame.timestamp_s).people)
        n += 1
    return n / (time.perf_counter() - started), tracked


def read(reader) -> float:
    started = time.perf_counter()
    n = sum(1 for _ in reader)
    return n / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="length of the recording (default 30 s)")
    parser.add_argument("--mode", choices=list(DEPTH_MODES), default="NFOV_UNBINNED",
                        help="the depth mode (image size)")
    parser.add_argument("--repeats", type=int, default=1, help="timed runs of each, in turn (default 1)")
    parser.add_argument("--cache", type=Path, default=Path("/tmp/occlupose-bench-mkv"))
    args = parser.parse_args()
    mkv_path, sequence_path, pose = render(args.cache / f"oval_{args.mode}_{args.seconds:g}s", args.seconds, args.mode)
    mkv, sequence = open_recording(mkv_path, camera_pose=pose), open_recording(sequence_path)
    box = grid_box_from_depth(sequence.cameras, sequence.frame(0).depth_m)
    config = TrackerConfig()
    print(f"machine: {cpu_name()}, {os.cpu_count()} cores, numba {numba.__version__} with {numba.get_num_threads()} "
          f"threads; {len(mkv)} frames of {mkv.cameras[0].intrinsics.width}x{mkv.cameras[0].intrinsics.height} "
          f"({args.mode}), {mkv_path.stat().st_size / 2**20:.0f} MB MKV, "
          f"{sum(p.stat().st_size for p in sequence_path.rglob('*.png')) / 2**20:.0f} MB of PNGs")
    warm = Tracker(sequence.cameras, box, config, seed=0, fps=sequence.info.fps)  # compiles the kernels
    for index in range(min(60, len(sequence))):
        warm.step(sequence.frame(index).depth_m, index)
    runs = {"sequence folder": [], "MKV": []}
    for _ in range(args.repeats):
        for name, reader in (("sequence folder", sequence), ("MKV", mkv)):
            runs[name].append(track(reader, box, config))
    fps = {name: float(np.median([r[0] for r in rows])) for name, rows in runs.items()}
    reading = {name: read(reader) for name, reader in (("sequence folder", sequence), ("MKV", mkv))}
    print("| recording | tracking fps | frames with a person | reading alone, fps |\n|---|---|---|---|")
    for name in runs:
        print(f"| {name} | {fps[name]:.1f} | {runs[name][-1][1]} | {reading[name]:.0f} |")
    ratio = fps["MKV"] / fps["sequence folder"]
    print(f"MKV / sequence folder: {ratio:.3f} (target >= 0.9: {'met' if ratio >= 0.9 else 'missed'})")


if __name__ == "__main__":
    main()
