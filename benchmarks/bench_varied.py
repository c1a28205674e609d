"""Varied suite render time (issue 18's targets: 40 scenes of 20 s in <= 30 min, ``--quick`` in <= 5 min,
on this 2-core machine).

Run: ``.venv/bin/python benchmarks/bench_varied.py [--quick] [--count 40] [--seed 1] [--jobs N] [--out DIR]``.
It draws and renders the suite exactly as ``occlupose simulate --suite varied`` does (``--jobs``
worker processes, default the number of CPUs, as the command), into a temporary folder unless
``--out``, and prints the wall time of the draw and of the rendering, the frames rendered per second
and whether the target is met.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import warnings
from pathlib import Path

import numba

from occlupose.sim.simulate import simulate_many
from occlupose.sim.suite import default_motion_dir
from occlupose.sim.varied import scenario_toml, varied_scenes

from bench_stages12 import cpu_name


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--count", type=int, default=40)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: the number of CPUs)")
    parser.add_argument("--out", default=None, help="keep the rendered suite here (default: a temporary folder, removed)")
    args = parser.parse_args()
    print(f"machine: {cpu_name()}, {os.cpu_count()} cores, numba {numba.__version__}; "
          + (f"{args.jobs} worker processes, one numba thread each" if args.jobs > 1 else f"one process, {numba.get_num_threads()} numba threads"))
    warnings.simplefilter("ignore")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.out or tmp)
        t0 = time.perf_counter()
        scenes = varied_scenes(args.count, args.seed, args.quick, default_motion_dir())
        t1 = time.perf_counter()
        simulate_many([(s.scenario, out / s.scenario.name, {"scenario.toml": scenario_toml(s)}) for s in scenes], args.jobs, progress=False)
        frames = sum(s.scenario.n_frames * len(s.scenario.cameras) for s in scenes)
        t2 = time.perf_counter()
    target_min = 5.0 if args.quick else 30.0 * args.count / 40
    total = (t2 - t0) / 60
    print("| scenes | seconds each | jobs | draw | render | camera frames | frames/s | total | target |")
    print("|---|---|---|---|---|---|---|---|---|")
    print(f"| {args.count} | {scenes[0].scenario.duration_s:g} | {args.jobs} | {t1 - t0:.0f} s | {(t2 - t1) / 60:.1f} min | {frames} | "
          f"{frames / (t2 - t1):.1f} | {total:.1f} min | <= {target_min:g} min: {'met' if total <= target_min else 'NOT met'} |")


if __name__ == "__main__":
    main()
