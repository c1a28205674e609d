"""Accuracy of OURS, APF and PS on the quick paper suite, several seeds (issue 4; the full Table I is issue 5).

Run: ``cd benchmarks && ../.venv/bin/python quick_accuracy.py [--sequences ...] [--seeds 1 2 3] [--jobs 2]``.

It renders the chosen quick (5 s) sequences of the paper suite, plus ``seq01_seated``: the full
``seq01_couch_behind_table`` cut to its first ``--seated-s`` seconds (20 s: the person walks in,
sits down on the couch behind the desk and stays seated; the quick seq01 ends before they sit).
Rendered sequences are kept in ``--cache`` (default ``/tmp/occlupose-quick-suite``) and reused.
Each (sequence, method, seed) is tracked in a worker process with one numba thread, so ``--jobs 2``
uses both cores. Per frame, the error is the mean over the 15 joints of the Euclidean distance
(paper IV), for the tracked person nearest to the true one, on frames where the person is present
and tracked; frames where the person is present but not tracked are counted separately.

Prints a Markdown table (mean over seeds, spread as min-max of the seeds' means) and writes
``--csv`` (one row per run).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

METHODS = ("ours", "apf", "ps")
ONE_PERSON = ("seq01_couch_behind_table", "seq02_walk_behind_couch", "seq03_enter_leave_occlusion", "seq04_reach_behind_table",
              "seq05_bend_behind_boxes", "seq06_walk_among_chairs", "seq07_jogging", "seq08_gestures_behind_table",
              "seq09_sit_on_chair_behind_table", "seq10_couch_enter_exit", "seq11_walk_past_low_box", "seq12_no_occlusion",
              "seq13_chair_moved", "seq15_two_cameras_behind_couch")


def render(name: str, cache: Path, seated_s: float) -> Path:
    from occlupose.sim.simulate import simulate
    from occlupose.sim.suite import suite_scenarios

    folder = cache / name
    if (folder / "sequence.toml").exists():
        return folder
    if name == "seq01_seated":
        full = {s.name: s for s in suite_scenarios("paper", quick=False)}["seq01_couch_behind_table"]
        scenario = dataclasses.replace(full, name=name, duration_s=seated_s)
    else:
        scenario = {s.name: s for s in suite_scenarios("paper", quick=True)}[name]
    return simulate(scenario, folder, progress=False)


def track(folder: str, method: str, seed: int, config_file: str | None = None) -> dict:
    import numba

    numba.set_num_threads(1)
    from occlupose.io import open_recording
    from occlupose.config import load_config
    from occlupose.tracker import Tracker, TrackerConfig

    reader = open_recording(Path(folder))
    truth = reader.groundtruth()
    config = dataclasses.replace(load_config(config_file) if config_file else TrackerConfig(), method=method)
    tracker = Tracker(reader.cameras, reader.info.grid, config, seed=seed, fps=reader.info.fps)
    errors, untracked, t0 = [], 0, time.perf_counter()
    for frame in reader:
        estimate = tracker.step(frame.depth_m, frame.index, frame.timestamp_s)
        joints = truth.positions_m[frame.index, 0]
        if not np.isfinite(joints).all():
            continue
        live = [p for p in estimate.people if not p.paused]
        if not live:
            untracked += 1
            continue
        best = min(live, key=lambda p: np.linalg.norm(p.joints_m[2] - joints[2]))
        errors.append(np.linalg.norm(best.joints_m - joints, axis=1).mean())
    e = np.array(errors)
    return {"sequence": Path(folder).name, "method": method, "seed": seed, "frames": len(e), "untracked": untracked,
            "mean_cm": 100 * e.mean() if e.size else float("nan"), "under20": 100 * (e < 0.2).mean() if e.size else 0.0,
            "seconds": time.perf_counter() - t0, "frames_total": reader.info.frame_count}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", nargs="+", default=list(ONE_PERSON) + ["seq01_seated"])
    parser.add_argument("--methods", nargs="+", default=list(METHODS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--seated-s", type=float, default=20.0)
    parser.add_argument("--cache", type=Path, default=Path("/tmp/occlupose-quick-suite"))
    parser.add_argument("--csv", type=Path, default=Path("quick_accuracy.csv"))
    parser.add_argument("--config", help="a TOML configuration (occlupose config --defaults); its method is overridden")
    args = parser.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as pool:
        folders = dict(zip(args.sequences, pool.map(render, args.sequences, [args.cache] * len(args.sequences),
                                                    [args.seated_s] * len(args.sequences))))
        jobs = [(str(folders[s]), m, seed, args.config) for s in args.sequences for m in args.methods for seed in args.seeds]
        rows = list(pool.map(track, *zip(*jobs)))
    with open(args.csv, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"{len(rows)} runs, {len(args.seeds)} seeds {args.seeds}, {time.perf_counter() - t0:.0f} s with {args.jobs} jobs")
    print("| sequence | " + " | ".join(f"{m.upper()} mean cm (seeds min-max) / < 20 cm" for m in args.methods) + " |")
    print("|---" * (len(args.methods) + 1) + "|")
    for s in args.sequences:
        cells = []
        for m in args.methods:
            runs = [r for r in rows if r["sequence"] == s and r["method"] == m]
            means = np.array([r["mean_cm"] for r in runs])
            cell = f"{means.mean():.1f} ({means.min():.1f}-{means.max():.1f}) / {np.mean([r['under20'] for r in runs]):.0f} %"
            untracked = sum(r["untracked"] for r in runs)
            cells.append(cell + (f", {untracked} untracked" if untracked else ""))
        print(f"| {s} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
