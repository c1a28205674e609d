"""Stage 1 against OpenCV's MOG2 and KNN on the quick paper suite (issue 5), printed as Markdown.

Run: ``NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_background.py``. It takes the quick
suite's sequences from ``--suite-dir`` (rendering those missing there into ``--cache``), searches
the MOG2 and KNN settings of ``SEARCH_SPACE`` on ``TUNING_SEQUENCES`` (``--no-tune``: use the
module's ``TUNED``), scores every method on every sequence (precision, recall, F1 of the person
pixels; ms per frame, PNG reading excluded; OpenCV given as many threads as numba), then renders
the chair scenario (an empty room, the chair moved at 20 s of 30 s) into ``--cache`` and measures
the two behaviours.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import cv2
import numba

from occlupose.evaluation.background import (TUNED, SubtractorParams, TUNING_SEQUENCES, background_table_markdown, compare_background,
                                             tune_subtractor)
from occlupose.evaluation.behaviours import background_behaviours, behaviour_table_markdown, chair_scenario
from occlupose.io import open_recording
from occlupose.sim.simulate import simulate
from occlupose.sim.suite import suite_scenarios

from bench_stages12 import cpu_name


def rendered(folder: Path, scenario) -> bool:
    try:
        return len(open_recording(folder)) == scenario.n_frames and (folder / "masks").is_dir()
    except ValueError:
        return False


def sequence_dirs(suite_dir: Path, cache: Path) -> list[Path]:
    dirs = []
    for scenario in suite_scenarios("paper", quick=True):
        folder = suite_dir / scenario.name
        if not rendered(folder, scenario):
            folder = cache / "quick-suite" / scenario.name
            if not rendered(folder, scenario):
                print(f"rendering {scenario.name} into {folder}")
                simulate(scenario, folder, progress=False)
        dirs.append(folder)
    return dirs


def tune(dirs: list[Path]) -> dict:
    tuning = [d for d in dirs if d.name in TUNING_SEQUENCES]
    found = {}
    for kind in ("mog2", "knn"):
        t0 = time.perf_counter()
        result = tune_subtractor(kind, tuning)
        ranked = sorted(result.trials, key=lambda t: -t[1])
        default = next(f1 for p, f1 in result.trials if p.describe() == SubtractorParams(kind).describe())
        print(f"\n{kind}: {len(result.trials)} settings on {', '.join(d.name for d in tuning)} in {time.perf_counter() - t0:.0f} s; "
              f"OpenCV's defaults F1 {default:.3f}")
        for params, f1 in ranked[:5]:
            print(f"  F1 {f1:.3f}  {params.describe()}")
        found[kind] = result.best
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite-dir", type=Path, default=Path("/tmp/occlupose-quick-suite"))
    parser.add_argument("--cache", type=Path, default=Path("/tmp/occlupose-bench-background"))
    parser.add_argument("--no-tune", action="store_true", help="use the module's TUNED settings instead of searching")
    parser.add_argument("--only", nargs="+", help="score only these sequences")
    args = parser.parse_args()
    cv2.setNumThreads(numba.get_num_threads())
    started = time.perf_counter()
    print(f"machine: {cpu_name()}, {os.cpu_count()} cores, numba {numba.__version__} with {numba.get_num_threads()} threads, "
          f"OpenCV {cv2.__version__} with {cv2.getNumThreads()} threads")
    dirs = sequence_dirs(args.suite_dir, args.cache)
    tuned = TUNED if args.no_tune else tune(dirs)
    for kind, params in tuned.items():
        print(f"{kind}_tuned: {params.describe()}")
    t0 = time.perf_counter()
    scored = [d for d in dirs if args.only is None or d.name in args.only]
    rows = compare_background(scored, tuned=tuned)
    print(f"\n{len(scored)} sequences scored in {time.perf_counter() - t0:.0f} s\n")
    print(background_table_markdown(rows))
    scenario = chair_scenario()
    folder = args.cache / scenario.name
    if not rendered(folder, scenario):
        t0 = time.perf_counter()
        simulate(scenario, folder, progress=False)
        print(f"rendered {scenario.name} ({scenario.n_frames} frames) in {time.perf_counter() - t0:.0f} s")
    t0 = time.perf_counter()
    behaviours = background_behaviours(folder, scenario, tuned=tuned)
    print(f"\nchair scenario (empty room, 30 s, the chair moved at 20 s over 1.5 s: 255 frames after; empty room = frames 30-599), "
          f"{time.perf_counter() - t0:.0f} s\n")
    print(behaviour_table_markdown(behaviours, scenario.fps))
    print(f"total {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
