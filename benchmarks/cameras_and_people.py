"""One camera against two, and two people crossing (issue 6, "Several cameras and several people").

Run: ``cd benchmarks && ../.venv/bin/python cameras_and_people.py [--suite /tmp/occlupose-quick-suite]
[--seeds 1 2 3] [--jobs 2]``.

* **Cameras**: the suite's two-camera sequence (``seq15_two_cameras_behind_couch``: a person walks
  behind a couch seen by a front and a side Kinect) is tracked with OURS with both cameras and with
  each camera alone. A one-camera copy of the sequence is a folder whose ``sequence.toml`` keeps
  that camera only and whose depth images and ground truth are links to the original's. Per run:
  the mean joint error (paper IV) over the frames where the person is tracked and in view of either
  camera, the share of those frames under 20 cm, the untracked share of the frames in view of either
  camera (so a camera alone is charged for what it cannot see), and the share of tracked frames
  in which the tracker holds each leg visible (a part hidden from one camera but seen by the other
  stays tracked: with both cameras the legs behind the couch should be visible more often).
* **People**: the two-person sequence (``seq14_two_people_crossing``) is tracked with OURS; true and
  estimated people are matched one to one per frame by torso distance within 1 m (as ``occlupose
  evaluate``). Per run: each person's mean error and share of frames tracked, and the **ID
  switches**: the times a true person's matched estimate changes its ID between two frames in which
  the person is matched (a track that is lost and comes back under a new ID counts once).

The sequences are rendered with ``occlupose simulate --suite paper --quick`` into ``--suite`` when
missing. Prints two Markdown tables.
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from occlupose.body import LEG_PARTS

TWO_CAMERAS = "seq15_two_cameras_behind_couch"
TWO_PEOPLE = "seq14_two_people_crossing"


def one_camera_copy(sequence: Path, camera: str, out: Path) -> Path:
    """A view of ``sequence`` with camera ``camera`` only (links to its depth images and ground truth)."""
    import tomllib

    from occlupose.io.sequence import _dump_toml

    doc = tomllib.loads((sequence / "sequence.toml").read_text())
    doc["cameras"] = [c for c in doc["cameras"] if c["name"] == camera]
    if not doc["cameras"]:
        raise ValueError(f"{sequence}: expected a camera named {camera!r}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "depth").mkdir(exist_ok=True)
    for link, target in ((out / "depth" / camera, sequence / "depth" / camera), (out / "groundtruth", sequence / "groundtruth")):
        if not link.exists():
            link.symlink_to(target.resolve(), target_is_directory=True)
    (out / "sequence.toml").write_text(_dump_toml(doc))
    return out


def track(sequence: str, seed: int, reference: str) -> dict:
    """Track ``sequence`` with OURS (one numba thread); per frame and true person: error, estimate ID, legs
    seen. A person is scored where in view of ``reference``'s cameras (the two-camera original)."""
    import numba

    from occlupose.evaluation.runner import in_view, match_people
    from occlupose.io import open_recording
    from occlupose.joints import N_JOINTS
    from occlupose.pipeline import grid_box_from_depth
    from occlupose.tracker import Tracker, TrackerConfig

    numba.set_num_threads(1)
    reader = open_recording(sequence)
    truth = reader.groundtruth().positions_m
    frames, people = truth.shape[:2]
    present = np.isfinite(truth).all(axis=-1).any(axis=-1) & in_view(open_recording(reference).cameras, truth)
    error = np.full((frames, people), np.nan)
    ids = np.full((frames, people), -1)
    legs = np.full((frames, people, len(LEG_PARTS)), np.nan)
    box = reader.info.grid or grid_box_from_depth(reader.cameras, reader.frame(0).depth_m)
    tracker = Tracker(reader.cameras, box, TrackerConfig(method="ours"), seed=seed, fps=reader.info.fps)
    started = time.perf_counter()
    for frame in reader:
        estimate = tracker.step(frame.depth_m, frame.index, frame.timestamp_s)
        live = [p for p in estimate.people if not p.paused]
        joints = np.array([p.joints_m for p in live]).reshape(-1, N_JOINTS, 3)
        here = np.flatnonzero(present[frame.index])
        for p, k in match_people(joints, truth[frame.index, here]).items():
            error[frame.index, here[p]] = np.nanmean(np.linalg.norm(joints[k] - truth[frame.index, here[p]], axis=1))
            ids[frame.index, here[p]] = live[k].id
            legs[frame.index, here[p]] = live[k].parts_visible[list(LEG_PARTS)]
    return {"sequence": sequence, "seed": seed, "error": error, "ids": ids, "legs": legs, "present": present,
            "seconds": time.perf_counter() - started}


def id_switches(ids: np.ndarray) -> int:
    """Changes of the matched estimate's ID between consecutive matched frames, summed over people. ids : (F, P), -1 unmatched."""
    total = 0
    for column in ids.T:
        seen = column[column >= 0]
        total += int(np.count_nonzero(seen[1:] != seen[:-1]))
    return total


def _summary(run: dict, person: int) -> tuple[float, float, float, float]:
    present = run["present"][:, person]
    err = run["error"][present, person]
    tracked = np.isfinite(err)
    legs = run["legs"][present, person][tracked]
    return (100 * float(np.mean(err[tracked])) if tracked.any() else float("nan"),
            100 * float(np.mean(err[tracked] < 0.2)) if tracked.any() else 0.0,
            100 * float(1 - tracked.mean()) if present.any() else float("nan"),
            100 * float(np.nanmean(legs)) if legs.size else float("nan"))


def _spread(values) -> str:
    values = np.asarray(values, float)
    return f"{np.mean(values):.1f} ({np.min(values):.1f}-{np.max(values):.1f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", type=Path, default=Path("/tmp/occlupose-quick-suite"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--views", type=Path, default=Path("/tmp/occlupose-camera-views"))
    args = parser.parse_args()
    if not (args.suite / TWO_CAMERAS).exists() or not (args.suite / TWO_PEOPLE).exists():
        from occlupose.sim.suite import render_suite

        render_suite("paper", args.suite, quick=True, progress=True)
    two = args.suite / TWO_CAMERAS
    import tomllib

    names = [c["name"] for c in tomllib.loads((two / "sequence.toml").read_text())["cameras"]]
    variants = {"both (" + " + ".join(names) + ")": two}
    variants.update({f"{name} only": one_camera_copy(two, name, args.views / f"{TWO_CAMERAS}__{name}") for name in names})
    jobs = [(str(path), seed, str(two)) for path in variants.values() for seed in args.seeds]
    jobs += [(str(args.suite / TWO_PEOPLE), seed, str(args.suite / TWO_PEOPLE)) for seed in args.seeds]
    started = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as pool:
        runs = list(pool.map(track, *zip(*jobs)))
    by_sequence = {}
    for run in runs:
        by_sequence.setdefault(run["sequence"], []).append(run)
    print(f"## One camera against two: {TWO_CAMERAS}, OURS, seeds {args.seeds}\n")
    print("| cameras | mean cm | % < 20 cm | untracked % | legs held visible % |\n|---|---|---|---|---|")
    for name, path in variants.items():
        rows = [_summary(run, 0) for run in by_sequence[str(path)]]
        print(f"| {name} | " + " | ".join(_spread(col) for col in zip(*rows)) + " |")
    print(f"\n## Two people: {TWO_PEOPLE}, OURS, seeds {args.seeds}\n")
    print("| seed | person 1 mean cm | person 1 tracked % | person 2 mean cm | person 2 tracked % | ID switches | IDs used |\n"
          "|---|---|---|---|---|---|---|")
    for run in by_sequence[str(args.suite / TWO_PEOPLE)]:
        cells = []
        for person in range(run["ids"].shape[1]):
            mean, _, untracked, _ = _summary(run, person)
            cells += [f"{mean:.1f}", f"{100 - untracked:.0f}"]
        used = sorted(set(run["ids"][run["ids"] >= 0].tolist()))
        print(f"| {run['seed']} | " + " | ".join(cells) + f" | {id_switches(run['ids'])} | {used} |")
    print(f"\n{len(jobs)} runs in {time.perf_counter() - started:.0f} s with {args.jobs} worker(s)")


if __name__ == "__main__":
    main()
