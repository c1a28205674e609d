"""First accuracy check of the tracker on the quick paper suite (issue 4; the full Table I is issue 5).

Run: ``cd benchmarks && ../.venv/bin/python quick_accuracy.py [--sequences ...] [--seeds 1]``. It
renders the chosen quick (5 s) sequences into a temporary folder, tracks each with OURS, APF and PS
and prints the mean joint error (all 15 joints, frames with a tracked person) and the share of
frames under 20 cm.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from occlupose.io import open_sequence
from occlupose.sim.simulate import simulate
from occlupose.sim.suite import suite_scenarios
from occlupose.tracker import Tracker, TrackerConfig


def errors(folder: Path, method: str, seed: int) -> np.ndarray:
    reader = open_sequence(folder)
    truth = reader.groundtruth()
    tracker = Tracker(reader.cameras, reader.info.grid, TrackerConfig(method=method), seed=seed, fps=reader.info.fps)
    out = []
    for frame in reader:
        estimate = tracker.step(frame.depth_m, frame.index, frame.timestamp_s)
        joints = truth.positions_m[frame.index, 0]
        if estimate.people and np.isfinite(joints).all():
            best = min(estimate.people, key=lambda p: np.linalg.norm(p.joints_m[2] - joints[2]))
            out.append(np.linalg.norm(best.joints_m - joints, axis=1).mean())
    return np.array(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", nargs="+", default=["seq12_no_occlusion", "seq02_walk_behind_couch",
                                                           "seq01_couch_behind_table", "seq04_reach_behind_table"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1])
    parser.add_argument("--methods", nargs="+", default=["ours", "apf", "ps"])
    args = parser.parse_args()
    scenarios = {s.name: s for s in suite_scenarios("paper", quick=True)}
    root = Path(tempfile.mkdtemp())
    print("| sequence | method | mean error | < 20 cm | frames |")
    print("|---|---|---|---|---|")
    for name in args.sequences:
        folder = simulate(scenarios[name], root / name, progress=False)
        for method in args.methods:
            e = np.concatenate([errors(folder, method, seed) for seed in args.seeds])
            print(f"| {name} | {method} | {100 * e.mean():.1f} cm | {100 * (e < 0.2).mean():.0f} % | {len(e)} |")


if __name__ == "__main__":
    main()
