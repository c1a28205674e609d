"""Tracker speed end to end (issue 4's target: OURS at the paper's settings >= 30 fps for one person).

Run: ``cd benchmarks && ../.venv/bin/python bench_tracker.py [--quick]``. It renders the quick
``seq12_no_occlusion`` (one person, 640x480) and ``seq14_two_people_crossing`` (two people) of the
paper suite into ``--cache`` (reused), reads all frames into memory, and times ``Tracker.step``
per frame (stages 1, 2 and 3 separately) after a warm-up that compiles the kernels:

1. each method at the paper's settings (OURS 200 x 5, APF 200 x 10, PS 2000), one person;
2. OURS with 50 to 400 particles, one person;
3. OURS with one person and with two;
4. with ``--strides F ...``: OURS with the likelihood's pixels sampled every F pixels
   (``[likelihood] subsample``; the default is 4).

``NUMBA_NUM_THREADS=1`` runs it on one thread.

Times are medians over the frames in which every person of the scene is tracked.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import resource
import time
from pathlib import Path

import numba
import numpy as np

from occlupose.io import open_recording
from occlupose.tracker import Tracker, TrackerConfig

from bench_stages12 import cpu_name


def sequence(name: str, cache: Path) -> Path:
    from occlupose.sim.simulate import simulate
    from occlupose.sim.suite import suite_scenarios

    folder = cache / name
    if not (folder / "sequence.toml").exists():
        scenario = {s.name: s for s in suite_scenarios("paper", quick=True)}[name]
        simulate(scenario, folder, progress=False)
    return folder


def timed(reader, frames, config: TrackerConfig, people: int) -> tuple[np.ndarray, int]:
    """Median (stage 1, stage 2, stage 3, total) ms over the frames with ``people`` tracked, and their count."""
    warm = Tracker(reader.cameras, reader.info.grid, config, seed=0, fps=reader.info.fps)
    for frame in frames[:40]:
        warm.step(frame.depth_m, frame.index)
    tracker = Tracker(reader.cameras, reader.info.grid, config, seed=0, fps=reader.info.fps)
    rows = []
    for frame in frames:
        t0 = time.perf_counter()
        out = tracker.step(frame.depth_m, frame.index)
        total = time.perf_counter() - t0
        if len(out.people) >= people:
            rows.append([out.seconds["stage1"], out.seconds["stage2"], out.seconds["stage3"], total])
    return np.median(np.array(rows), axis=0) * 1e3, len(rows)


def row(label: str, ms: np.ndarray, n: int) -> str:
    return f"| {label} | {ms[0]:.1f} | {ms[1]:.1f} | {ms[2]:.1f} | {ms[3]:.1f} | {1000 / ms[3]:.1f} | {n} |"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, default=Path("/tmp/occlupose-quick-suite"))
    parser.add_argument("--quick", action="store_true", help="the paper settings of each method only")
    parser.add_argument("--methods", nargs="+", default=["ours", "apf", "ps"])
    parser.add_argument("--config", help="a TOML configuration (occlupose config --defaults); its method is overridden")
    parser.add_argument("--strides", nargs="*", default=[], metavar="F", type=int,
                        help="OURS with the likelihood's pixels every F (subsample), e.g. 8")
    args = parser.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    one = open_recording(sequence("seq12_no_occlusion", args.cache))
    one_frames = list(one)
    print(f"machine: {cpu_name()}, {os.cpu_count()} cores, numba {numba.__version__} with {numba.get_num_threads()} threads; "
          f"640x480, {len(one_frames)} frames")
    header = "| run | stage 1 ms | stage 2 ms | stage 3 ms | total ms | fps | frames |\n|---|---|---|---|---|---|---|"
    print(header)
    base = TrackerConfig()
    if args.config:
        from occlupose.config import load_config

        base = load_config(args.config)
        print(f"configuration: {args.config}")
    for method in args.methods:
        ms, n = timed(one, one_frames, dataclasses.replace(base, method=method), 1)
        print(row(f"{method}, paper settings, 1 person", ms, n), flush=True)
    for stride in args.strides:
        likelihood = dataclasses.replace(base.likelihood, subsample=stride)
        ms, n = timed(one, one_frames, dataclasses.replace(base, method="ours", likelihood=likelihood), 1)
        print(row(f"ours, paper settings, pixels every {stride}, 1 person", ms, n), flush=True)
    if not args.quick:
        for particles in (50, 100, 400):
            ms, n = timed(one, one_frames, dataclasses.replace(base, n_particles=particles), 1)
            print(row(f"ours, {particles} particles x 5 layers, 1 person", ms, n), flush=True)
        two = open_recording(sequence("seq14_two_people_crossing", args.cache))
        ms, n = timed(two, list(two), base, 2)
        print(row("ours, paper settings, 2 people (seq14)", ms, n), flush=True)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory (resident, whole run) {peak:.0f} MB")


if __name__ == "__main__":
    main()
