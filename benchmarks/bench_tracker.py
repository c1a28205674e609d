"""Tracker speed end to end (issue 4's target: OURS at the paper's settings >= 30 fps for one person).

Run: ``cd benchmarks && ../.venv/bin/python bench_tracker.py [SEQUENCE_DIR]``. Without a sequence it
renders the quick ``seq12_no_occlusion`` of the paper suite into a temporary folder first. It reads
all frames into memory, then times ``Tracker.step`` per frame (stages 1, 2 and 3 separately) for
each method, after a warm-up that compiles the kernels.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from occlupose.io import open_sequence
from occlupose.tracker import Tracker, TrackerConfig

from bench_stages12 import cpu_name


def sequence_dir(arg: str | None) -> Path:
    if arg:
        return Path(arg)
    from occlupose.sim.simulate import simulate
    from occlupose.sim.suite import suite_scenarios

    scenario = {s.name: s for s in suite_scenarios("paper", quick=True)}["seq12_no_occlusion"]
    return simulate(scenario, Path(tempfile.mkdtemp()) / scenario.name, progress=False)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sequence", nargs="?")
    parser.add_argument("--methods", nargs="+", default=["ours", "apf", "ps"])
    args = parser.parse_args()
    reader = open_sequence(sequence_dir(args.sequence))
    frames = list(reader)
    print(f"machine: {cpu_name()}, {os.cpu_count()} cores, numba {numba.__version__} with {numba.get_num_threads()} threads; "
          f"{len(frames)} frames of {reader.folder.name}")
    print("| method | stage 1 | stage 2 | stage 3 | total | fps |")
    print("|---|---|---|---|---|---|")
    for method in args.methods:
        warm = Tracker(reader.cameras, reader.info.grid, TrackerConfig(method=method), seed=0, fps=reader.info.fps)
        for frame in frames[:20]:
            warm.step(frame.depth_m, frame.index)
        tracker = Tracker(reader.cameras, reader.info.grid, TrackerConfig(method=method), seed=0, fps=reader.info.fps)
        stages, totals = [], []
        for frame in frames:
            t0 = time.perf_counter()
            out = tracker.step(frame.depth_m, frame.index)
            totals.append(time.perf_counter() - t0)
            if out.people:
                stages.append([out.seconds["stage1"], out.seconds["stage2"], out.seconds["stage3"]])
        s = np.median(np.array(stages), axis=0) * 1e3
        tracked = np.array(totals)[-len(stages):]
        total = np.median(tracked) * 1e3
        print(f"| {method} | {s[0]:.1f} ms | {s[1]:.1f} ms | {s[2]:.1f} ms | {total:.1f} ms | {1000 / total:.1f} |")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory {peak:.0f} MB; medians over the frames with a tracked person")


if __name__ == "__main__":
    main()
